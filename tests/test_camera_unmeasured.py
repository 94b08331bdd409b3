"""A camera whose pose the static scene stops determining is reported, frame by frame and in the
result's warnings, instead of being carried on in silence."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from omip_py.benchmark import with_pipeline
from omip_py.config import Config
from omip_py.output.writer import OutputWriter
from omip_py.pipeline import Tracker, frame_runs
from omip_py.synth import SynthOptions, render_scene


def test_frames_without_depth_are_named_as_frames_whose_camera_pose_was_not_measured(tmp_path):
    # A moving camera, estimated (no TF); from frame 12 to 19 the depth camera returns nothing
    # (a window, the sun, a cable pulled), so no feature has a 3D position and the static
    # scene cannot give the camera's pose; from frame 20 it is back.
    options = SynthOptions(frames=26, seed=0, camera="moving")
    tracker = Tracker(with_pipeline(Config(), use_tf=False))
    writer = OutputWriter(tmp_path, plots=False)
    measured = []
    for frame, _ in render_scene("drawer", options):
        if 12 <= frame.index < 20:
            frame = dataclasses.replace(frame, depth=np.full_like(frame.depth, np.nan))
        est = tracker.step(frame)
        writer.add_frame(est, frame)
        measured.append(est.bodies.camera_measured)
    result = tracker.finish(refine=False)
    writer.finish(result, tracker)

    assert all(measured[:12]), measured
    assert not any(measured[12:20]), measured
    warning = [w for w in result.warnings if "camera's pose could not be measured" in w]
    assert len(warning) == 1, result.warnings
    assert "(12-" in warning[0] and "after frame 12" in warning[0], warning[0]
    lines = [json.loads(x) for x in (tmp_path / "timeline.jsonl").read_text().splitlines()]
    assert [x["camera_measured"] for x in lines] == measured
    saved = json.loads((tmp_path / "result.json").read_text())
    assert any("camera's pose could not be measured" in w for w in saved["warnings"])


def test_a_static_scene_in_view_gives_no_camera_warning():
    options = SynthOptions(frames=12, seed=0, camera="moving")
    tracker = Tracker(with_pipeline(Config(), use_tf=False))
    for frame, _ in render_scene("drawer", options):
        assert tracker.step(frame).bodies.camera_measured
    assert not any("camera" in w for w in tracker.finish(refine=False).warnings)


def test_frame_runs_names_each_run_once():
    assert frame_runs([3, 4, 5, 9, 12, 13]) == "3-5, 9, 12-13"
    assert frame_runs([7]) == "7"
