"""Level 3 on logged tracks: a tie, a lost orientation and a noisy first pose, each of which used
to decide a generated track wrongly."""

from __future__ import annotations

import numpy as np

from omip_py.levels.joints import estimate_track
from omip_py.models import se3
from omip_py.models.joint_tracks import LoggedTrackSpec, logged_track, poses_to_track


def _spec(**kw) -> LoggedTrackSpec:
    base = dict(
        kind="free", positions_only=False, n=60, extent=1.0, radius=0.4, horizontal=False,
        rot_noise_deg=1.0, pos_noise_m=0.003, outlier_rate=0.0, flip_rate=0.0, stops=0,
        reversal=False, irregular=False, seed=0,
    )
    base.update(kw)
    return LoggedTrackSpec(**base)  # type: ignore[arg-type]


def _final_type(spec: LoggedTrackSpec) -> str:
    g = logged_track(spec)
    stamps = None if spec.irregular else g.stamps
    track = poses_to_track(g.poses, spec.positions_only)
    return estimate_track(track, stamps, refine=False).online.type


def test_a_joint_started_level_with_the_free_motion_does_not_take_the_type():
    # A 25-sample free path of positions whose revolute filter restarts on its last sample: a
    # new joint starts level with the best model, and a tie was handed to the joint by the
    # order of the types.
    spec = _spec(positions_only=True, n=25, extent=2.05, radius=0.255, rot_noise_deg=0.58,
                 pos_noise_m=0.00255, outlier_rate=0.02, stops=2, seed=1055650967)
    assert _final_type(spec) == "disconnected"


def test_a_fast_free_turn_is_not_lost_to_a_run_of_orientation_flips():
    # A free motion turning up to 0.2 rad a sample: once the free filter lagged in rotation,
    # every orientation was explained as a flip, only positions were taken, and the filter
    # never found the rotation again (a revolute fitted to the end of the path won). A run of
    # rejected orientations now restarts the filter.
    spec = _spec(n=33, extent=0.76, radius=0.5, rot_noise_deg=0.52, pos_noise_m=0.0028,
                 outlier_rate=0.02, seed=579222239)
    assert _final_type(spec) == "disconnected"


def test_a_slide_whose_first_pose_is_degrees_off_stays_a_slide():
    # The first pose (the reference) of this slide is 5 deg off the true one at 1.2 deg of
    # noise. The slide's no-rotation check must measure from the filter's estimate of the
    # reference, not from that one sample.
    spec = _spec(kind="prismatic", n=68, extent=0.38, radius=0.43, rot_noise_deg=1.15,
                 pos_noise_m=0.0072, seed=1375368936)
    g = logged_track(spec)
    first_err = se3.rotation_angle(se3.inverse(g.true_poses[0]) @ g.poses[0])
    assert np.rad2deg(first_err) > 4.0
    assert _final_type(spec) == "prismatic"

