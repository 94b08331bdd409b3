"""The acceptance bar, end to end on the synthetic scenes: kinect noise, 640x480, every scene of
`omip-py synth --list` (and a moving camera for the drawer and the door).

Short versions of the scenes (120 frames at 30 Hz, the motions of the full 300-frame scenes played
2.5 times faster); `omip-py bench` runs the full ones. Each scene must have every true joint found
with the right type and in the tree, axis direction within 2 degrees, revolute axis position within
1 cm, no spurious tree joint; `static` no moving body; `free` a disconnected body.
"""

from __future__ import annotations

import pytest

from omip_py.benchmark import evaluate_scene, format_reports
from omip_py.synth import SynthOptions, list_scenes

FRAMES = 120
CASES = [(name, "static") for name in list_scenes()] + [("drawer", "moving"), ("door", "moving")]


@pytest.mark.parametrize(("scene", "camera"), CASES, ids=[f"{s}-{c}" for s, c in CASES])
def test_scene_meets_the_acceptance_bar(scene: str, camera: str) -> None:
    report = evaluate_scene(scene, SynthOptions(frames=FRAMES, seed=1, camera=camera))
    assert report.passed, format_reports([report])
    if scene == "free":
        assert [j.est_type for j in report.joints] == ["disconnected"]
    if scene == "static":
        assert report.moving_bodies == 0 and report.spurious == 0
