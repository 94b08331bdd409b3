"""Output writers: result.json, timeline, features.csv, URDF, plots."""
