"""Level 3 on tracks as real loggers record them: shared outliers, orientation flips, the suite."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.levels.joints import estimate_track
from omip_py.models.joint_filters import outlier_log_density, robust_log_likelihood
from omip_py.models.joint_models import path_spikes
from omip_py.models.joint_tracks import (
    LoggedTrackSpec,
    axis_error_deg,
    logged_track,
    poses_to_track,
    track_suite,
)


def test_a_gross_pose_costs_a_tight_and_a_wide_model_alike():
    # A joint predicts tightly, the free motion widely: under one shared outlier density, a
    # pose 20 deg and 15 cm off costs both the same, and neither takes it as an inlier.
    y = np.array([0.2, -0.25, 0.1, 0.1, -0.08, 0.07])
    tight = np.diag([np.deg2rad(1.0) ** 2] * 3 + [0.004**2] * 3)
    wide = np.diag([np.deg2rad(4.0) ** 2] * 3 + [0.02**2] * 3)
    log_out = outlier_log_density(6, np.deg2rad(30.0), 0.1)
    ll_tight, c_tight = robust_log_likelihood(y, tight, 0.03, log_out)
    ll_wide, c_wide = robust_log_likelihood(y, wide, 0.03, log_out)
    assert c_tight == c_wide == "outlier"
    assert ll_tight == pytest.approx(ll_wide, abs=0.05)
    # An inlier still favours the model that predicted it tightly.
    small = np.full(6, 1e-3)
    assert robust_log_likelihood(small, tight, 0.03, log_out)[0] > (
        robust_log_likelihood(small, wide, 0.03, log_out)[0] + 5.0
    )


def test_an_orientation_flip_keeps_its_position():
    y = np.array([np.pi, 0.0, 0.0, 0.001, -0.002, 0.001])
    S = np.diag([np.deg2rad(1.0) ** 2] * 3 + [0.004**2] * 3)
    log_out = outlier_log_density(6, np.deg2rad(30.0), 0.1)
    _, component = robust_log_likelihood(y, S, 0.03, log_out, flip_prob=0.03)
    assert component == "rotation_outlier"


@pytest.mark.parametrize("kind", ["prismatic", "revolute"])
def test_six_dof_track_with_flips_and_outliers_keeps_type_and_axis(kind):
    spec = LoggedTrackSpec(
        kind=kind, positions_only=False, n=150, extent=0.3 if kind == "prismatic" else 1.2,
        radius=0.4, horizontal=False, rot_noise_deg=1.0, pos_noise_m=0.004,
        outlier_rate=0.03, flip_rate=0.03, stops=1, reversal=True, irregular=False, seed=11,
    )
    g = logged_track(spec)
    est = estimate_track(poses_to_track(g.poses), g.stamps)
    assert est.online.type == kind
    assert est.refined is not None and axis_error_deg(est.refined.axis, g.axis) < 1.0


def test_generated_suite_subset_types_right():
    # The first 40 tracks of the suite (balanced: ten of each kind, half 3-DoF); the full
    # suite runs in bench/joints.py. A guard against regressions: at least 90 % right overall
    # and on the 3-DoF tracks.
    rows = []
    for spec in track_suite(40):
        g = logged_track(spec)
        stamps = None if spec.irregular else g.stamps
        est = estimate_track(poses_to_track(g.poses, spec.positions_only), stamps, refine=False)
        rows.append((spec, est.online.type == spec.joint_type))
    wrong = [s.label for s, ok in rows if not ok]
    three = [ok for s, ok in rows if s.positions_only]
    assert len(wrong) <= 4, f"wrong: {wrong}"
    assert np.mean(three) >= 0.9, f"wrong: {wrong}"


def test_one_gross_position_early_in_a_slide_does_not_turn_its_axis():
    # A 3-DoF slide of 13 cm in 58 samples with a stop, whose 8th sample, still at rest, is 12 cm
    # off: the line that starts and refits the prismatic filter is fitted after the first 2-5 cm,
    # and a least-squares line through that outlier points at it. The path's spikes are left out
    # of the fits, and a refit keeps the rate the filter has learnt; without both the slide ends
    # disconnected.
    spec = LoggedTrackSpec(
        kind="prismatic", positions_only=True, n=58, extent=0.128, radius=0.34,
        horizontal=False, rot_noise_deg=1.5, pos_noise_m=0.0024, outlier_rate=0.01,
        flip_rate=0.0, stops=1, reversal=False, irregular=False, seed=579553631,
    )
    g = logged_track(spec)
    assert g.outliers[7]
    est = estimate_track(poses_to_track(g.poses, positions_only=True), g.stamps)
    assert est.online.type == "prismatic"
    assert est.refined is not None and axis_error_deg(est.refined.axis, g.axis) < 2.0


def test_path_spikes_are_the_gross_samples_only():
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 80)
    # A fast arc (4 cm a sample) with 3 mm of noise and a stop in the middle.
    ang = 1.5 * np.clip(np.where(t < 0.5, 2 * t, np.where(t < 0.6, 1.0, 2 * t - 0.2)), 0, 1.6)
    path = np.stack([0.4 * np.cos(ang), 0.4 * np.sin(ang), np.zeros_like(ang)], axis=1)
    path += rng.normal(0.0, 0.003, path.shape)
    # A genuine sample may be flagged now and then (a noisy one at rest; on a fast path, the
    # neighbours of a gross one, whose windows it shifts): it is only left out of a fit. Gross
    # samples never stay in.
    assert path_spikes(path).sum() <= 1
    gross = [5, 30, 31, 60]
    path[gross] += rng.normal(0.0, 0.1, (4, 3))
    found = set(np.nonzero(path_spikes(path))[0].tolist())
    assert set(gross) <= found
    elsewhere = [k for k in found if min(abs(k - g) for g in gross) > 2]
    assert len(elsewhere) <= 1


def _suite_track(**fields: object) -> tuple[str, str]:
    """(estimated, true) type of a logged track of the suite's generator."""
    spec = LoggedTrackSpec(**fields)  # type: ignore[arg-type]
    g = logged_track(spec)
    stamps = None if spec.irregular else g.stamps
    est = estimate_track(poses_to_track(g.poses, spec.positions_only), stamps, refine=False)
    return est.online.type, spec.joint_type


def test_a_slow_swing_of_positions_does_not_start_on_its_rest_cloud():
    # A 3-DoF swing of 32 deg, radius 0.62 m, 6 mm of noise, 5 % outliers, irregular sampling:
    # 45 samples at rest, then 3 cm of travel, fit a circle of 1 cm radius better than a line. A
    # revolute filter started on it spins (95 rad/s, half a turn a sample) and the swing ends
    # disconnected; a circle must lie several noise sigmas from its points to define angles.
    estimated, truth = _suite_track(
        kind="revolute", positions_only=True, n=231, extent=0.5649722505050577,
        radius=0.6239847150615792, horizontal=True, rot_noise_deg=1.1182118509708152,
        pos_noise_m=0.005924017739978801, outlier_rate=0.05, flip_rate=0.0, stops=0,
        reversal=False, irregular=True, seed=1626422536,
    )
    assert estimated == truth == "revolute"


def test_one_orientation_flip_among_the_last_poses_does_not_make_a_slide_rotate():
    # A 6-DoF slide of 11 cm with a reversal and orientation flips: one flip among its last five
    # poses lifted the median of their rotation angles above three sigmas, which ruled the slide
    # out and left it to revolute, though prismatic had the better score.
    estimated, truth = _suite_track(
        kind="prismatic", positions_only=False, n=57, extent=0.11450538601096513,
        radius=0.3642562535629631, horizontal=True, rot_noise_deg=0.9397644580109583,
        pos_noise_m=0.004474529276787676, outlier_rate=0.0, flip_rate=0.01747836756487525,
        stops=0, reversal=True, irregular=False, seed=1729917950,
    )
    assert estimated == truth == "prismatic"


def test_a_short_violent_free_path_of_positions_stays_free():
    # 23 positions of a free motion swinging 25 cm in 0.7 s (accelerations of tens of m/s^2):
    # with one process-noise setting the free motion's filter lost it and took 17 of its 23
    # positions as outliers, while the circles the revolute filter refitted along the path
    # followed it, and the path was called revolute. Each model's process noise is learned
    # from the track (a bank over the acceleration scale), so the free motion follows it.
    estimated, truth = _suite_track(
        kind="free", positions_only=True, n=23, extent=0.9823614147561115,
        radius=0.3378585660081268, horizontal=True, rot_noise_deg=2.1247681931017555,
        pos_noise_m=0.00673606905980716, outlier_rate=0.02, flip_rate=0.0, stops=0,
        reversal=False, irregular=False, seed=1663028840,
    )
    assert estimated == truth == "disconnected"


def test_a_free_path_sampled_irregularly_stays_free():
    # The same failure on 22 irregularly sampled positions, 8 mm of noise, one outlier.
    estimated, truth = _suite_track(
        kind="free", positions_only=True, n=22, extent=1.6043411585260923,
        radius=0.207995864761786, horizontal=False, rot_noise_deg=1.7818968081551951,
        pos_noise_m=0.008493842834882139, outlier_rate=0.03, flip_rate=0.0, stops=0,
        reversal=False, irregular=True, seed=141911080,
    )
    assert estimated == truth == "disconnected"


def test_a_short_fast_swing_of_positions_is_revolute():
    # 57 deg in 30 positions: the revolute filter starts from a circle fit at its eighth
    # position, when the free motion has followed the swing for several frames. Started from
    # the fit alone it learnt its rate and its centre over the next frames, lost about 10 nats
    # to the free motion there and the swing ended disconnected; it now runs through the
    # history before it predicts.
    estimated, truth = _suite_track(
        kind="revolute", positions_only=True, n=30, extent=0.9879965217008797,
        radius=0.3904507035404553, horizontal=True, rot_noise_deg=1.2359093938096994,
        pos_noise_m=0.0026297764458385474, outlier_rate=0.02, flip_rate=0.0, stops=0,
        reversal=False, irregular=False, seed=2066440609,
    )
    assert estimated == truth == "revolute"


def test_gaussian_terms_match_lapack_and_refuse_an_indefinite_covariance():
    """The compiled Cholesky terms of the likelihood equal numpy's (LAPACK) to round-off, for
    pose (6) and position (3) residuals; a covariance that is not positive definite raises as
    numpy's Cholesky does."""
    from omip_py.models.joint_filters.base import _log_gauss

    rng = np.random.default_rng(4)
    for d in (3, 6):
        A = rng.normal(size=(d, d))
        S = A @ A.T + 0.1 * np.eye(d)
        y = rng.normal(size=d)
        L = np.linalg.cholesky(S)
        z = np.linalg.solve(L, y)
        maha, logdet = float(z @ z), 2.0 * float(np.sum(np.log(np.diag(L))))
        ll, m, ld = _log_gauss(y, S)
        assert m == pytest.approx(maha, rel=1e-12)
        assert ld == pytest.approx(logdet, rel=1e-12, abs=1e-12)
        assert ll == pytest.approx(-0.5 * (maha + logdet + d * np.log(2 * np.pi)), rel=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        _log_gauss(np.ones(3), np.diag([1.0, -1.0, 1.0]))
