"""The disconnected model: a constant-velocity filter of the free relative motion."""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from omip_py.models import se3
from omip_py.models.joint_filters.base import (
    FilterSettings,
    JointFilter,
    Measurement,
    _rate_block,
)
from omip_py.models.joint_models import DISCONNECTED

__all__ = ["FreeMotionFilter"]


class FreeMotionFilter(JointFilter):
    """Constant-velocity filter of an unconstrained relative motion (the disconnected model).

    6-DoF: nominal relative pose ``T`` and error state ``[delta (6), w (6)]`` with
    ``T(t + dt) = T Exp(w dt)`` (body-frame velocity). 3-DoF: state ``[x (3), v (3)]``. It starts
    at the reference, with the reference's uncertainty and an uncertain velocity. (Its reference
    perturbation is its pose error itself, so it has no separate reference state.)
    """

    geometry = DISCONNECTED

    def __init__(self, settings: FilterSettings, T_ref: np.ndarray, cov_ref: np.ndarray) -> None:
        super().__init__(settings, T_ref, cov_ref)
        self.n_model = 12 if self.pose else 6
        self.n_ref = 0
        ekf = ExtendedKalmanFilter(dim_x=self.n_model, dim_z=6 if self.pose else 3)
        n = self.n_model // 2
        P = np.zeros((self.n_model, self.n_model))
        P[:n, :n] = self.P_ref0
        if self.pose:
            ekf.x = np.zeros(12)
            P[6:9, 6:9] = np.eye(3) * settings.free_ang_speed**2
            P[9:, 9:] = np.eye(3) * settings.free_lin_speed**2
        else:
            ekf.x = np.concatenate([self.T_ref0[:3, 3], np.zeros(3)])
            P[3:, 3:] = np.eye(3) * settings.free_lin_speed**2
        ekf.P = P
        self.ekf = ekf
        self.T = self.T_ref0.copy()
        self.initialized = True

    def _model_transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        s = self.settings
        assert self.ekf is not None
        n = self.n_model // 2
        F = np.eye(self.n_model)
        Q = np.zeros((self.n_model, self.n_model))
        if self.pose:
            step = self.ekf.x[6:] * dt
            F[:6, :6] = se3.adjoint(se3.exp(-step))
            F[:6, 6:] = se3.right_jacobian(step) * dt
        else:
            F[:3, 3:] = np.eye(3) * dt
        for k in range(n):
            acc = s.acc_ang if (self.pose and k < 3) else s.acc_lin
            blk = _rate_block(acc, dt)
            Q[k, k], Q[k, n + k], Q[n + k, k], Q[n + k, n + k] = (
                blk[0, 0],
                blk[0, 1],
                blk[1, 0],
                blk[1, 1],
            )
        return F, Q

    def predict(self, dt: float) -> None:
        if dt <= 0:
            return
        assert self.ekf is not None
        F, Q = self._model_transition(dt)
        step = self.ekf.x[6:] * dt
        self.ekf.F, self.ekf.Q = F, Q
        self.ekf.predict()
        if self.pose:
            # The nominal pose carries the mean; the error state stays zero.
            self.T = self.T @ se3.exp(step)
            self.ekf.x[:6] = 0.0

    def _residual(self, m: Measurement) -> tuple[np.ndarray, np.ndarray]:
        assert self.ekf is not None
        n = self.n_model // 2
        H = np.hstack([np.eye(n), np.zeros((n, n))])
        if self.pose:
            return se3.log(se3.inverse(self.T) @ m.T), H
        return m.x - self.ekf.x[:3], H

    def _fold(self) -> None:
        if self.pose:
            assert self.ekf is not None
            self.T = self.T @ se3.exp(self.ekf.x[:6])
            self.ekf.x[:6] = 0.0

    def _restart(self, m: Measurement, history: list[Measurement]) -> None:
        # Re-anchor on the measurement after a run of outliers (a jump of the free motion).
        assert self.ekf is not None
        if self.pose:
            self.T = m.T.copy()
            self.ekf.x[:6] = 0.0
        else:
            self.ekf.x[:3] = m.x
