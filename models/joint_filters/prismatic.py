"""The prismatic joint filter: an EKF over the axis, the joint value and its rate."""

from __future__ import annotations

import numpy as np

from omip_py.models.joint_filters.base import (
    FilterSettings,
    JointFilter,
    Measurement,
    _frame_dt,
    _rate_block,
)
from omip_py.models.joint_models import (
    PRISMATIC,
    fit_line,
    perturb_axis,
    prismatic_twist,
    prismatic_twist_jacobian,
    tangent_basis,
    transport_basis,
)

__all__ = ["PrismaticFilter"]


class PrismaticFilter(JointFilter):
    """EKF of a prismatic joint: model state ``[delta (2), q, q_dot]``, axis ``a`` (parent)."""

    geometry = PRISMATIC
    n_model = 4

    def __init__(self, settings: FilterSettings, T_ref: np.ndarray, cov_ref: np.ndarray) -> None:
        super().__init__(settings, T_ref, cov_ref)
        self.axis = np.array([1.0, 0.0, 0.0])
        self.B = tangent_basis(self.axis)
        self._fit_travel = 0.0

    def _try_initialize(self, m: Measurement, history: list[Measurement]) -> None:
        # Two measurements in a row beyond the threshold: a lone outlier starts nothing.
        if len(history) < 2 or min(self._travel(h) for h in history[-2:]) < self._init_travel(m):
            return
        pts = np.vstack([np.zeros(3), np.array([h.x for h in history]) - self.T_ref0[:3, 3]])
        a, _, _ = fit_line(pts)
        q_now = float(np.dot(pts[-1], a))
        dt = _frame_dt(history)
        rate = float(np.dot(pts[-1] - pts[-2], a)) / dt if len(history) >= 2 else 0.0
        sp = self._d_pos_noise(m)
        rate_var = (2.0 * sp / dt) ** 2
        if self.initialized and self.ekf is not None:
            # A refit while tracking: the fit renews the axis, the filter keeps the rate it
            # has learnt (restarting it would cost the model its predictions for a few frames).
            rate, rate_var = float(self.ekf.x[3]), float(self.ekf.P[3, 3])
        self.axis, self.B = a, tangent_basis(a)
        ang_std = min(1.0, 2.0 * sp / max(abs(q_now), 1e-6))
        self._new_ekf(
            np.array([0.0, 0.0, q_now, rate]),
            np.diag([ang_std**2, ang_std**2, sp**2, rate_var]),
        )
        self._fit_travel = self._travel(m)
        self._extend_range(pts @ a)

    def _after_correct(self, m: Measurement, history: list[Measurement]) -> None:
        # An axis from the first few centimetres is rough: refit the line over the whole
        # history whenever the travel has doubled (a handful of times per motion).
        if min(self._travel(h) for h in history[-2:]) > 2.0 * self._fit_travel:
            self._try_initialize(m, history)

    def _model_transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        F = np.eye(4)
        F[2, 3] = dt
        Q = np.zeros((4, 4))
        Q[0, 0] = Q[1, 1] = self.settings.axis_walk**2 * dt
        Q[2:, 2:] = _rate_block(self.settings.acc_lin, dt)
        return F, Q

    def _model_twist(self) -> tuple[np.ndarray, np.ndarray]:
        assert self.ekf is not None
        q = float(self.ekf.x[2])
        Xi = np.zeros((6, 4))
        Xi[:, :3] = prismatic_twist_jacobian(self.axis, self.B, q)
        return prismatic_twist(self.axis, q), Xi

    def _fold_model(self) -> None:
        assert self.ekf is not None
        x = self.ekf.x
        a_new = perturb_axis(self.axis, self.B, x[:2])
        self.B = transport_basis(self.B, self.axis, a_new)
        self.axis = a_new
        x[:2] = 0.0

    def _jump_covariance(self) -> np.ndarray | None:
        return self._value_jump(2, self.settings.jump_lin)

    @property
    def value(self) -> float:
        return float(self.ekf.x[2]) if self.initialized and self.ekf is not None else 0.0

    @property
    def rate(self) -> float:
        return float(self.ekf.x[3]) if self.initialized and self.ekf is not None else 0.0

    @property
    def rate_var(self) -> float:
        return float(self.ekf.P[3, 3]) if self.initialized and self.ekf is not None else 0.0

    def axis_std(self) -> float:
        """1-sigma axis direction uncertainty (rad)."""
        if self.ekf is None:
            return float("nan")
        return float(np.sqrt(max(np.linalg.eigvalsh(self.ekf.P[:2, :2]).max(), 0.0)))
