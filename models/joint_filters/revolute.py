"""The revolute joint filter: an EKF over the axis, a point on it, the angle and its rate."""

from __future__ import annotations

import numpy as np

from omip_py.models import se3
from omip_py.models.joint_filters.base import (
    FilterSettings,
    JointFilter,
    Measurement,
    _block_std,
    _frame_dt,
    _position_noise,
    _rate_block,
)
from omip_py.models.joint_models import (
    REVOLUTE,
    chi2_threshold,
    circle_gain,
    nearest_point_on_line,
    perturb_axis,
    revolute_twist,
    revolute_twist_jacobian,
    tangent_basis,
    transport_basis,
)

__all__ = ["RevoluteFilter"]


class RevoluteFilter(JointFilter):
    """EKF of a revolute joint: model state ``[delta (2), eta (2), theta, theta_dot]``.

    The axis ``a`` and its point ``p`` are in parent coordinates; ``p`` is kept as the point of
    the axis nearest the child's reference position.

    With positions only (3-DoF), the filter is (re-)initialised by a circle fit of the positions
    so far, again whenever the travel has grown by a quarter since the last fit: an early arc
    is too short for a linearised filter to find its centre.
    """

    geometry = REVOLUTE
    n_model = 6

    def __init__(self, settings: FilterSettings, T_ref: np.ndarray, cov_ref: np.ndarray) -> None:
        super().__init__(settings, T_ref, cov_ref)
        self.axis = np.array([0.0, 0.0, 1.0])
        self.B = tangent_basis(self.axis)
        self.point = np.zeros(3)
        self._fit_travel = 0.0
        self.n_refits = 0  # circles refitted to the whole path while tracking

    def _try_initialize(self, m: Measurement, history: list[Measurement]) -> None:
        if self.pose:
            self._initialize_from_pose(m, history)
        else:
            self._initialize_from_positions(m, history)

    def _fits_whole_history(self) -> bool:
        return not self.pose  # from poses: the last 30 rotated measurements

    def _initialize_from_pose(self, m: Measurement, history: list[Measurement]) -> None:
        sr, sp = self._d_rot_noise(m), self._d_pos_noise(m)
        threshold = max(self.settings.min_init_angle, self.settings.init_sigmas * sr)
        if len(history) < 2 or min(se3.rotation_angle(h.D) for h in history[-2:]) < threshold:
            return
        # Every recent rotated measurement shares the axis: average them, weighted by angle,
        # rather than trusting the one that crossed the threshold.
        recent = np.array([se3.log(h.D) for h in history[-30:]])
        recent = recent[np.linalg.norm(recent[:, :3], axis=1) > 2.0 * sr]
        # Outliers must not steer the average: keep the measurements whose rotation agrees
        # with the median of the last few.
        ref = np.median(recent[-5:, :3], axis=0)
        a = ref / np.linalg.norm(ref)
        th = recent[:, :3] @ a
        off = np.linalg.norm(recent[:, :3] - th[:, None] * a, axis=1)
        keep = (off < 3.0 * sr) & (th > 0) & (th < float(np.linalg.norm(ref)) + 3.0 * sr)
        W = recent[keep] if keep.sum() >= 2 else recent[-2:]
        a = W[:, :3].sum(axis=0)
        a /= np.linalg.norm(a)
        thetas = W[:, :3] @ a
        # v = theta (p x a) = -theta hat(a) p, stacked over the measurements.
        A = np.vstack([-t * se3.hat3(a) for t in thetas])
        p, *_ = np.linalg.lstsq(A, W[:, 3:].reshape(-1), rcond=None)
        p = nearest_point_on_line(p, a, self.T_ref0[:3, 3])
        theta = float(thetas[-1])
        dt = _frame_dt(history)
        rate = float(thetas[-1] - thetas[-2]) / dt if len(thetas) >= 2 else 0.0
        lever = float(np.linalg.norm(self.T_ref0[:3, 3] - p))
        # The measurements of the window that the fitted joint explains (a free motion that has
        # come to rest fits a screw through its rest pose, not the motion before it).
        resid = np.linalg.norm(W[:, 3:] - (A @ p).reshape(-1, 3), axis=1)
        explained = resid < 3.0 * (sp + lever * sr)
        self._window_values = thetas[explained] if explained.any() else thetas[-1:]
        spread = float(np.sqrt(np.sum(thetas**2)))
        ang_std = min(1.0, 2.0 * sr / spread)
        pt_std = min(2.0, 2.0 * (sp + lever * sr) / spread)
        self._start(a, p, theta, rate, ang_std, pt_std, sr, dt)

    def _initialize_from_positions(self, m: Measurement, history: list[Measurement]) -> None:
        travel = self._travel(m)
        if len(history) < 3 or min(travel, self._travel(history[-2])) < self._init_travel(m):
            return
        x0 = self.T_ref0[:3, 3]
        pts = np.vstack([x0, np.array([h.x for h in history])])
        sp = _position_noise(m.R)
        # A circle's centre is only defined once the path curves beyond the noise: the fit's
        # gain over a line must be significant (a chi-square test of the two parameters a circle
        # adds: its curvature and the orientation of its plane).
        gain, (n, centre, r, ang, _) = circle_gain(pts, sp**2)
        if gain < chi2_threshold(self.settings.curvature_sigmas, 2):
            return
        # A point's angle about a centre is defined only when the point is several noise sigmas
        # from it: a cloud of samples at rest fits a circle of a noise-sized radius better than
        # a line, and its angles wind at random (a filter started on one spins).
        if r < self.settings.init_sigmas * self._d_pos_noise(m):
            return
        p = nearest_point_on_line(centre, n, x0)
        theta = float(ang[-1])
        dt = _frame_dt(history)
        rate = float(ang[-1] - ang[-2]) / dt
        sp = self._d_pos_noise(m)
        span = max(abs(theta), 1e-3)
        ang_std = float(np.clip(4.0 * sp / (r * span), 0.01, 1.0))
        pt_std = float(np.clip(4.0 * sp / span, 0.005, 2.0))
        theta_std = sp / max(r, 1e-3)
        rate_var = None
        if self.initialized and self.ekf is not None:
            # A refit while tracking keeps the filter's rate (see the prismatic filter).
            rate, rate_var = float(self.ekf.x[5]), float(self.ekf.P[5, 5])
            if float(np.dot(n, self.axis)) < 0:
                rate = -rate
            # The fit's uncertainty is a bound for the first fit of a short arc; a filter that
            # has tracked the arc knows its geometry better, unless the refit moved it further.
            P = self.ekf.P
            ang_shift = float(np.arccos(min(abs(float(np.dot(n, self.axis))), 1.0)))
            pt_shift = float(np.linalg.norm(p - nearest_point_on_line(self.point, self.axis, x0)))
            ang_std = min(ang_std, max(_block_std(P[:2, :2]), ang_shift))
            pt_std = min(pt_std, max(_block_std(P[2:4, 2:4]), pt_shift))
        first = not self.initialized
        if not first:
            self.n_refits += 1
        self._start(n, p, theta, rate, ang_std, pt_std, theta_std, dt, rate_var)
        if first:
            self._replay(history, 4, float(ang[1]), theta_std, self.settings.free_ang_speed)
        self._fit_travel = travel
        self._extend_range(ang)

    def _start(
        self,
        a: np.ndarray,
        p: np.ndarray,
        theta: float,
        rate: float,
        ang_std: float,
        pt_std: float,
        theta_std: float,
        dt: float,
        rate_var: float | None = None,
    ) -> None:
        if rate_var is None:
            rate_var = (2.0 * theta_std / dt) ** 2
        self.axis, self.B, self.point = a, tangent_basis(a), p
        self._new_ekf(
            np.array([0.0, 0.0, 0.0, 0.0, theta, rate]),
            np.diag(
                [
                    ang_std**2,
                    ang_std**2,
                    pt_std**2,
                    pt_std**2,
                    theta_std**2,
                    rate_var,
                ]
            ),
        )

    def _model_transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        F = np.eye(6)
        F[4, 5] = dt
        Q = np.zeros((6, 6))
        Q[0, 0] = Q[1, 1] = self.settings.axis_walk**2 * dt
        Q[2, 2] = Q[3, 3] = self.settings.point_walk**2 * dt
        Q[4:, 4:] = _rate_block(self.settings.acc_ang, dt)
        return F, Q

    def _model_twist(self) -> tuple[np.ndarray, np.ndarray]:
        assert self.ekf is not None
        theta = float(self.ekf.x[4])
        Xi = np.zeros((6, 6))
        Xi[:, :5] = revolute_twist_jacobian(self.axis, self.B, self.point, theta)
        return revolute_twist(self.axis, self.point, theta), Xi

    def _fold_model(self) -> None:
        assert self.ekf is not None
        x = self.ekf.x
        p_new = self.point + self.B @ x[2:4]
        a_new = perturb_axis(self.axis, self.B, x[:2])
        self.B = transport_basis(self.B, self.axis, a_new)
        self.axis = a_new
        self.point = nearest_point_on_line(p_new, a_new, self.x_ref)
        x[:4] = 0.0

    def _after_correct(self, m: Measurement, history: list[Measurement]) -> None:
        if not self.pose and min(self._travel(h) for h in history[-2:]) > 1.25 * self._fit_travel:
            self._initialize_from_positions(m, history)

    def _jump_covariance(self) -> np.ndarray | None:
        return self._value_jump(4, self.settings.jump_ang)

    @property
    def value(self) -> float:
        return float(self.ekf.x[4]) if self.initialized and self.ekf is not None else 0.0

    @property
    def rate(self) -> float:
        return float(self.ekf.x[5]) if self.initialized and self.ekf is not None else 0.0

    @property
    def rate_var(self) -> float:
        return float(self.ekf.P[5, 5]) if self.initialized and self.ekf is not None else 0.0

    def axis_std(self) -> float:
        """1-sigma axis direction uncertainty (rad)."""
        if self.ekf is None:
            return float("nan")
        return float(np.sqrt(max(np.linalg.eigvalsh(self.ekf.P[:2, :2]).max(), 0.0)))

    def point_std(self) -> float:
        """1-sigma axis position uncertainty (m)."""
        if self.ekf is None:
            return float("nan")
        return float(np.sqrt(max(np.linalg.eigvalsh(self.ekf.P[2:4, 2:4]).max(), 0.0)))
