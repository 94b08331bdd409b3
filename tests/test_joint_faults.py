"""Level 3 on logged tracks: a tie that used to decide a generated track wrongly."""

from __future__ import annotations

from omip_py.levels.joints import estimate_track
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

