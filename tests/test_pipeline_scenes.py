"""The acceptance bar, end to end on the synthetic scenes: kinect noise, 640x480, every scene of
`omip-py synth --list` (and a moving camera for the drawer and the door).

Short versions of the scenes (120 frames at 30 Hz, the motions of the full 300-frame scenes played
2.5 times faster); `omip-py bench` runs the full ones. Each scene must meet the bar of
`SceneReport.passed`: every true joint found with the right type and in the tree, refined and
online axis direction within 2 degrees, revolute axis position within 1 cm, latency within 40
frames, no spurious body or tree joint; `static` no moving body; `free` a disconnected body.

The recordings carry no TF: with a static camera the run is told so (`--static-camera`); with a
moving one the camera is estimated.
"""

from __future__ import annotations

import pytest

from omip_py.benchmark import evaluate_scene, format_reports, with_pipeline
from omip_py.config import Config
from omip_py.synth import SynthOptions, list_scenes

FRAMES = 120
CASES = [(name, "static") for name in list_scenes()] + [("drawer", "moving"), ("door", "moving")]


@pytest.mark.parametrize(("scene", "camera"), CASES, ids=[f"{s}-{c}" for s, c in CASES])
def test_scene_meets_the_acceptance_bar(scene: str, camera: str) -> None:
    config = with_pipeline(Config(), static_camera=camera == "static")
    report = evaluate_scene(scene, SynthOptions(frames=FRAMES, seed=1, camera=camera), config)
    assert report.camera_source == ("declared static" if camera == "static" else "estimated")
    assert report.passed, format_reports([report])
    if scene == "free":
        assert [j.est_type for j in report.joints] == ["disconnected"]
    if scene == "static":
        assert report.moving_bodies == 0 and report.spurious == 0
