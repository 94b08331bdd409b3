"""Motion segmentation of 3D point tracks: AVPED and baselines."""
