"""Synthetic articulated RGB-D scenes with exact ground truth.

``list_scenes()`` names the scenes, ``scene_truth(name, options)`` gives their analytic
ground truth, ``point_tracks(name, options)`` ideal 3D point tracks and
``render_scene(name, options)`` the rendered RGB-D frames with their label images. Ground truth
lives beside a recording in ``<recording>.truth/`` (see ``omip_py.synth.truth``);
``load_truth(recording)`` reads it.
"""

from __future__ import annotations

from omip_py.synth.options import SynthOptions
from omip_py.synth.render import FrameTruth, render_scene
from omip_py.synth.scenes import list_scenes
from omip_py.synth.tracks import PointTracks, point_tracks
from omip_py.synth.truth import (
    NO_LABEL,
    OCCLUDER_LABEL,
    JointTruth,
    SceneTruth,
    load_truth,
    read_labels,
    scene_truth,
    truth_dir,
)

__all__ = [
    "SynthOptions",
    "SceneTruth",
    "JointTruth",
    "PointTracks",
    "FrameTruth",
    "list_scenes",
    "scene_truth",
    "point_tracks",
    "render_scene",
    "load_truth",
    "read_labels",
    "truth_dir",
    "NO_LABEL",
    "OCCLUDER_LABEL",
]
