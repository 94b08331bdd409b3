"""The common cycle of the joint filters: settings, measurements, the robust likelihood and the
base class ``JointFilter`` (see the package docstring for the models)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from filterpy.kalman import ExtendedKalmanFilter

from omip_py.compiled import compiled
from omip_py.models import se3
from omip_py.models.joint_models import (
    RIGID,
    JointGeometry,
    pose_residual,
    position_residual,
)
from omip_py.models.small_arrays import norm

__all__ = [
    "FilterSettings",
    "Measurement",
    "outlier_log_density",
    "robust_log_likelihood",
    "JointFilter",
    "warm_up",
]

_LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class FilterSettings:
    """Noise and initialisation settings shared by a pair's filters (from ``JointsConfig``).

    Attributes:
        kind: ``"pose"`` (relative poses measured) or ``"position"`` (positions only).
        acc_lin: spectral density sqrt of the random linear acceleration, m/s^1.5.
        acc_ang: spectral density sqrt of the random angular acceleration, rad/s^1.5.
        axis_walk: random walk of a joint axis direction, rad/sqrt(s).
        point_walk: random walk of a revolute axis point, m/sqrt(s).
        free_lin_speed: prior std of the free motion's initial linear velocity, m/s.
        free_ang_speed: prior std of the free motion's initial angular velocity, rad/s.
        init_sigmas: a joint filter starts once its motion exceeds this many noise sigmas.
        min_init_travel: ... and at least this translation (m).
        min_init_angle: ... and (revolute, 6-DoF) this rotation (rad).
        outlier_prob: weight of the shared outlier density in the likelihood.
        outlier_rot: full width (rad) per rotation axis of the uniform outlier density.
        outlier_pos: full width (m) per translation axis of the uniform outlier density.
        flip_prob: weight of a pose whose orientation alone is an outlier (its position is
            then used alone).
        reinit_rejections: consecutive outliers after which a joint filter is re-initialised.
        jump_prob: weight of the jump component of the likelihood (a sudden change of the joint
            value, or of the free motion's pose, between sparse or jerky samples).
        jump_lin: std of a translation jump (m); jump_ang: of a rotation jump (rad).
        curvature_sigmas: with positions only, a circle is fitted once it beats a line at the
            confidence of this many sigmas (``chi2_threshold(curvature_sigmas, 2)``).
        process_scales: the scales of ``acc_lin`` / ``acc_ang`` among which a model's process
            noise is learned (``FilterBank``; one filter per scale).
        process_switch: share of a bank's weight redistributed uniformly every measurement.
    """

    kind: str = "pose"
    acc_lin: float = 1.0
    acc_ang: float = 3.0
    axis_walk: float = 0.0005
    point_walk: float = 0.0005
    free_lin_speed: float = 0.3
    free_ang_speed: float = 1.0
    init_sigmas: float = 3.0
    min_init_travel: float = 0.01
    min_init_angle: float = 0.05
    outlier_prob: float = 0.03
    outlier_rot: float = 0.785
    outlier_pos: float = 0.3
    flip_prob: float = 0.03
    reinit_rejections: int = 6
    curvature_sigmas: float = 2.0
    jump_prob: float = 0.02
    jump_lin: float = 0.2
    jump_ang: float = 0.5
    process_scales: tuple[float, ...] = (1.0,)
    process_switch: float = 0.01


@dataclass(frozen=True)
class Measurement:
    """One relative motion measurement of a pair.

    Attributes:
        stamp: time (s).
        T: measured relative pose ``T_p_c(t)`` (4, 4) (positions only: identity rotation).
        R: its covariance, (6, 6) right perturbation (pose) or (3, 3) of the position.
        D: the relative motion since the reference, ``T inv(T_p_c(t_ref))`` (4, 4), used to
            initialise the joint filters.
    """

    stamp: float
    T: np.ndarray
    R: np.ndarray
    D: np.ndarray

    @property
    def x(self) -> np.ndarray:
        """The child's position in the parent (3,)."""
        return self.T[:3, 3]


def _log_gauss(y: np.ndarray, S: np.ndarray) -> tuple[float, float, float]:
    """(log N(y; 0, S), squared Mahalanobis distance, log det S)."""
    maha, logdet = _cholesky_terms(np.ascontiguousarray(y, dtype=float),
                                   np.ascontiguousarray(S, dtype=float))
    if not np.isfinite(logdet):
        raise np.linalg.LinAlgError("Matrix is not positive definite")
    return -0.5 * (maha + logdet + y.shape[0] * _LOG_2PI), maha, logdet


@compiled()
def _cholesky_terms(y: np.ndarray, S: np.ndarray) -> tuple[float, float]:
    """y^T S^-1 y and log det S by the Cholesky factor of S (d, d) (log det NaN where S is not
    positive definite)."""
    d = y.size
    L = np.zeros((d, d))
    z = np.empty(d)
    logdet = 0.0
    for j in range(d):
        acc = S[j, j]
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        if not acc > 0.0:
            return np.nan, np.nan
        L[j, j] = np.sqrt(acc)
        logdet += np.log(L[j, j])
        for i in range(j + 1, d):
            acc = S[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    maha = 0.0
    for i in range(d):
        acc = y[i]
        for k in range(i):
            acc -= L[i, k] * z[k]
        z[i] = acc / L[i, i]
        maha += z[i] * z[i]
    return maha, 2.0 * logdet


def _ekf_update(ekf: ExtendedKalmanFilter, y: np.ndarray, H: np.ndarray, R: np.ndarray) -> None:
    """The EKF update with the innovation y (the measurement of a zero prediction), Jacobian H
    and noise R: filterpy's ``ExtendedKalmanFilter.update``, operation for operation (Joseph
    form), without its bookkeeping copies."""
    PHT = np.dot(ekf.P, H.T)
    S = np.dot(H, PHT) + R
    K = PHT.dot(scipy.linalg.inv(S))
    ekf.x = ekf.x + np.dot(K, y)
    I_KH = np.eye(ekf.x.shape[0]) - np.dot(K, H)
    ekf.P = np.dot(I_KH, ekf.P).dot(I_KH.T) + np.dot(K, R).dot(K.T)


def outlier_log_density(d: int, outlier_rot: float, outlier_pos: float) -> float:
    """Log density of the shared outlier model for a residual of dimension d (6 or 3).

    Uniform over ``outlier_rot`` rad per rotation axis and ``outlier_pos`` m per translation
    axis (the last three components of a pose residual, all three of a position residual): it
    does not depend on any model's prediction, so a gross measurement costs every model alike.
    """
    n_rot = d - 3
    return -float(n_rot * np.log(outlier_rot) + 3 * np.log(outlier_pos))


def robust_log_likelihood(
    y: np.ndarray,
    S: np.ndarray,
    outlier_prob: float,
    log_outlier_density: float,
    S_jump: np.ndarray | None = None,
    jump_prob: float = 0.0,
    flip_prob: float = 0.0,
) -> tuple[float, str]:
    """Log density of an innovation under the heavy-tailed predictive density.

    A mixture of the predictive Gaussian ``N(0, S)``, a jump along the model's own degrees of
    freedom ``N(0, S_jump)`` (sparse or jerky samples; weight ``jump_prob``) and the shared
    outlier density (weight ``outlier_prob``, see ``outlier_log_density``).

    Args:
        y: innovation (d,); S: its covariance (d, d).
        outlier_prob: weight of the outlier density; log_outlier_density: its log value.
        S_jump: covariance (d, d) of the jump component, or None for none.
        jump_prob: its weight.
        flip_prob: weight of a pose (d = 6) whose orientation alone is an outlier.

    Returns:
        (log likelihood, the most responsible component: "inlier", "jump", "outlier" or, for
        a pose (d = 6), "rotation_outlier": the orientation is an outlier, the position not).
    """
    l_in = _log_gauss(y, S)[0]
    parts = {"outlier": np.log(outlier_prob) + log_outlier_density}
    w_in = 1.0 - outlier_prob
    if y.shape[0] == 6 and flip_prob > 0:
        # An orientation alone gone wrong (a marker read from its wrong side) with the position
        # right: the rotation from the outlier density, the position from the model.
        l_rot_out = log_outlier_density - outlier_log_density(3, 1.0, 1.0)
        l_pos = _log_gauss(y[3:], S[3:, 3:])[0]
        if S_jump is not None and jump_prob > 0:
            l_pos = np.logaddexp(
                np.log(1.0 - jump_prob) + l_pos,
                np.log(jump_prob) + _log_gauss(y[3:], S_jump[3:, 3:])[0],
            )
        parts["rotation_outlier"] = np.log(flip_prob) + l_rot_out + l_pos
        w_in -= flip_prob
    if S_jump is not None and jump_prob > 0:
        parts["jump"] = np.log(jump_prob) + _log_gauss(y, S_jump)[0]
        w_in -= jump_prob
    parts["inlier"] = np.log(w_in) + l_in
    top = max(parts.values())
    ll = top + float(np.log(sum(np.exp(v - top) for v in parts.values())))
    return ll, max(parts, key=lambda name: parts[name])


def _position_noise(R: np.ndarray) -> float:
    """A scalar translation std (m) of a measurement covariance."""
    block = R[3:, 3:] if R.shape[0] == 6 else R
    return float(np.sqrt(np.trace(block) / 3.0))


def _rotation_noise(R: np.ndarray) -> float:
    """A scalar rotation std (rad) of a pose measurement covariance."""
    return float(np.sqrt(np.trace(R[:3, :3]) / 3.0))


def _rate_block(acc: float, dt: float) -> np.ndarray:
    """Discrete white-acceleration process noise (2, 2) of (value, rate) over dt."""
    qc = acc**2
    return qc * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])


def _widened(bounds: list[float], values: np.ndarray | float) -> list[float]:
    """[min, max] bounds widened to take in values (a scalar or an array, possibly empty)."""
    values = np.atleast_1d(values)
    if values.size == 0:
        return list(bounds)
    return [min(bounds[0], float(values.min())), max(bounds[1], float(values.max()))]


class JointFilter:
    """Base of the four filters: the common predict/correct cycle of one model of a pair.

    The state is ``[model states (n), reference perturbation (6 or 3)]``: the reference
    ``T_p_c(t_ref)`` (a pose track's first pose is a noisy measurement) is estimated along with
    the model, starting from its covariance (zero when it is exact by convention).

    Attributes:
        geometry: the joint type.
        settings: noise settings.
        initialized: False until the first significant motion (joint filters only); an
            uninitialised joint filter is the rigid model and ``correct`` returns None.
        n_rejected: consecutive measurements rejected as outliers.
        rejected: per measurement seen, whether the gate rejected it as an outlier (the batch
            refinement leaves those out, so that both judge a measurement alike).
        n_restarts: restarts after runs of rejected measurements.
        value_range: [min, max] of the joint value since the filter's geometry was last fitted
            (model selection weighs ``evidence_range``, the same until a restart from recent
            poses, which only the revolute filter makes).
        tracked_range: [min, max] of the joint value followed since a restart from recent
            measurements only (None before one).
        T_ref: the filter's estimate of the reference relative pose (4, 4).
        ekf: the filterpy ExtendedKalmanFilter (None before initialisation).
    """

    geometry: JointGeometry = RIGID
    n_model = 0

    def __init__(self, settings: FilterSettings, T_ref: np.ndarray, cov_ref: np.ndarray) -> None:
        self.settings = settings
        self.pose = settings.kind == "pose"
        self.n_ref = 6 if self.pose else 3
        self.T_ref0 = np.asarray(T_ref, dtype=float).copy()
        R0 = self.T_ref0[:3, :3]
        self.P_ref0 = (
            np.asarray(cov_ref, dtype=float)
            if self.pose
            else R0 @ np.asarray(cov_ref, dtype=float)[3:, 3:] @ R0.T
        ) + np.eye(self.n_ref) * 1e-12
        self.T_ref = self.T_ref0.copy()
        self.initialized = False
        self.n_rejected = 0
        self.n_restarts = 0
        self._restarted = False
        self._window_values = np.zeros(0)
        self.tracked_range: list[float] | None = None
        self.ekf: ExtendedKalmanFilter | None = None
        self.value_range = [0.0, 0.0]
        self.rejected: list[bool] = []

    @property
    def x_ref(self) -> np.ndarray:
        """The filter's estimate of the child's reference position in the parent (3,)."""
        return self.T_ref[:3, 3]

    def _new_ekf(self, x_model: np.ndarray, P_model: np.ndarray) -> None:
        n = self.n_model + self.n_ref
        ekf = ExtendedKalmanFilter(dim_x=n, dim_z=6 if self.pose else 3)
        ekf.x = np.concatenate([x_model, np.zeros(self.n_ref)])
        P = np.zeros((n, n))
        P[: self.n_model, : self.n_model] = P_model
        P[self.n_model :, self.n_model :] = self.P_ref0
        ekf.P = P
        self.T_ref = self.T_ref0.copy()
        self.ekf = ekf
        self.initialized = True
        self.value_range = [min(0.0, self.value), max(0.0, self.value)]

    def _replay(self, history: list[Measurement], index: int, value0: float,
                value_std: float, rate_std: float) -> None:
        """Run a filter just (re)started from a fit of the history through that history.

        A fit gives the joint's geometry and its value, not its rate, and bounds the geometry
        loosely: started from them, the filter would learn over its next frames what the free
        motion, which has followed the motion from its start, already knows, and a short fast
        swing would be lost to the free motion for that alone. The filter is set back to the
        first measurement (value ``value0``, its rate unknown: ``rate_std``), keeps the fit's
        geometry and its bounds as the prior, and runs through the history with its own
        process and gate (outliers are left out); the pair's score does not count these
        measurements again.

        Args:
            history: the measurements so far (this one last).
            index: the index of the joint value in the state (its rate follows).
            value0: the value at the first measurement; value_std: its std.
            rate_std: prior std of the rate.
        """
        assert self.ekf is not None
        ekf = self.ekf
        n = ekf.x.shape[0]
        ekf.x[index], ekf.x[index + 1] = value0, 0.0
        for i in (index, index + 1):
            ekf.P[i, :] = 0.0
            ekf.P[:, i] = 0.0
        ekf.P[index, index] = value_std**2
        ekf.P[index + 1, index + 1] = rate_std**2
        s = self.settings
        log_out = outlier_log_density(self.n_ref, s.outlier_rot, s.outlier_pos)
        for k, h in enumerate(history):
            dt = h.stamp - history[k - 1].stamp if k > 0 else 0.0
            if dt > 0:
                F, Q = np.eye(n), np.zeros((n, n))
                Fm, Qm = self._model_transition(dt)
                F[: self.n_model, : self.n_model], Q[: self.n_model, : self.n_model] = Fm, Qm
                ekf.F, ekf.Q = F, Q
                ekf.predict()
            y, H = self._residual(h)
            S = H @ ekf.P @ H.T + h.R
            _, component = robust_log_likelihood(
                y, S, s.outlier_prob, log_out, None, 0.0, s.flip_prob
            )
            if component == "outlier":
                continue
            R = h.R
            if component == "rotation_outlier":
                y, H, R = y[3:], H[3:], h.R[3:, 3:]
            _ekf_update(ekf, y, H, R)
            self._fold()

    def _extend_range(self, values: np.ndarray | float) -> None:
        self.value_range = _widened(self.value_range, values)

    # -- per frame -------------------------------------------------------------------------
    def predict(self, dt: float) -> None:
        """Propagate the state by dt seconds."""
        if not self.initialized or dt <= 0:
            return
        assert self.ekf is not None
        n = self.n_model + self.n_ref
        F, Q = np.eye(n), np.zeros((n, n))
        Fm, Qm = self._model_transition(dt)
        k = self.n_model
        F[:k, :k], Q[:k, :k] = Fm, Qm
        self.ekf.F, self.ekf.Q = F, Q
        self.ekf.predict()
        self._after_predict(dt)

    def correct(self, m: Measurement, history: list[Measurement]) -> float | None:
        """Fold in a measurement; returns its predictive log likelihood under this model.

        Args:
            m: this frame's measurement.
            history: every measurement of the pair so far (this one last), for initialisation.

        Returns:
            The log likelihood, or None while a joint filter is not initialised (it is then the
            rigid model, whose likelihood the caller uses).
        """
        if not self.initialized:
            self.rejected.append(False)
            self._try_initialize(m, history)
            self._after_start()
            return None
        assert self.ekf is not None
        y, H = self._residual(m)
        S = H @ self.ekf.P @ H.T + m.R
        J = self._jump_covariance()
        S_jump = None if J is None else S + H @ J @ H.T
        ll, component = robust_log_likelihood(
            y,
            S,
            self.settings.outlier_prob,
            outlier_log_density(
                y.shape[0], self.settings.outlier_rot, self.settings.outlier_pos
            ),
            S_jump,
            self.settings.jump_prob,
            self.settings.flip_prob,
        )
        self.rejected.append(component == "outlier")
        if component != "outlier":
            if component == "jump":
                assert J is not None
                self.ekf.P = self.ekf.P + J
            self.n_rejected = 0
            R = m.R
            if component == "rotation_outlier":
                y, H, R = y[3:], H[3:], m.R[3:, 3:]
            _ekf_update(self.ekf, y, H, R)
            self._fold()
        else:
            self.n_rejected += 1
            if self.n_rejected >= self.settings.reinit_rejections:
                self.n_rejected = 0
                self._restart(m, history)
                self._after_start()
        self._after_correct(m, history)
        if self.initialized:
            self._extend_range(self.value)
            if self.tracked_range is not None:
                self.tracked_range = _widened(self.tracked_range, self.value)
        return ll

    # -- hooks -----------------------------------------------------------------------------
    def _jump_covariance(self) -> np.ndarray | None:
        """State covariance (n, n) of a sudden jump along the model's freedom (None: no jumps)."""
        return None

    def _value_jump(self, index: int, std: float) -> np.ndarray:
        assert self.ekf is not None
        J = np.zeros_like(self.ekf.P)
        J[index, index] = std**2
        J[index + 1, index + 1] = (std / 0.1) ** 2  # the rate after a jump is unknown too
        return J

    def _model_transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        return np.eye(self.n_model), np.zeros((self.n_model, self.n_model))

    def _after_predict(self, dt: float) -> None:
        """Move nominal states after the prediction (free motion)."""

    def _try_initialize(self, m: Measurement, history: list[Measurement]) -> None:
        """Start the filter from the first significant motion (joint filters override)."""

    def _restart(self, m: Measurement, history: list[Measurement]) -> None:
        self.initialized = False
        self.n_restarts += 1
        self._restarted = True
        self._try_initialize(m, history)

    def _after_start(self) -> None:
        if self.initialized and self._restarted:
            self._restarted = False
            if not self._fits_whole_history():
                self.tracked_range = _widened([self.value, self.value], self._window_values)

    def _fits_whole_history(self) -> bool:
        """Whether (re)initialisation fits the pair's whole history (else recent measurements,
        the values of those it explains in ``_window_values``)."""
        return True

    @property
    def evidence_range(self) -> list[float]:
        """[min, max] of the joint value the filter has followed: ``value_range``, or after a
        restart from recent measurements only, the values of those the new fit explains and
        the values since.

        Such a restart puts the way from the reference into ``value_range`` without having
        followed it. Model selection weighs this range instead: any one displacement is a screw,
        and at rest a joint predicts better than a free motion, so a box carried freely and put
        down was otherwise, after a few frames at rest, a revolute joint with the angle of its
        whole path as its range. A door that restarts after an occlusion keeps the swing of the
        window it is refitted to. A restart that fits the whole history (the line of a slide,
        the circle of a path of positions) explains all of it.
        """
        return self.value_range if self.tracked_range is None else self.tracked_range

    def _model_twist(self) -> tuple[np.ndarray, np.ndarray]:
        """The model's twist (6,) and its Jacobian (6, n_model)."""
        return np.zeros(6), np.zeros((6, self.n_model))

    def _residual(self, m: Measurement) -> tuple[np.ndarray, np.ndarray]:
        xi, Xi = self._model_twist()
        if self.pose:
            return pose_residual(xi, Xi, self.T_ref, m.T)
        return position_residual(xi, Xi, self.x_ref, m.x)

    def _fold(self) -> None:
        """Fold the reference perturbation into the nominal reference."""
        assert self.ekf is not None
        x = self.ekf.x
        d = x[self.n_model :]
        if self.pose:
            self.T_ref = self.T_ref @ se3.exp(d)
        else:
            self.T_ref = self.T_ref.copy()
            self.T_ref[:3, 3] += d
        x[self.n_model :] = 0.0
        self._fold_model()

    def _fold_model(self) -> None:
        """Fold perturbation states into the nominal parameters."""

    def _after_correct(self, m: Measurement, history: list[Measurement]) -> None:
        """Per-frame bookkeeping after a correction."""

    def _travel(self, m: Measurement) -> float:
        # The child origin's displacement: unlike D's translation, it does not grow with the
        # rotation noise times the distance of the child from the parent's origin.
        return norm(m.x - self.T_ref0[:3, 3])

    def _init_travel(self, m: Measurement) -> float:
        return max(self.settings.min_init_travel, self.settings.init_sigmas * self._d_pos_noise(m))

    def _d_pos_noise(self, m: Measurement) -> float:
        """Translation std (m) of the relative motion D: measurement and reference noise."""
        P = self.P_ref0[3:, 3:] if self.pose else self.P_ref0
        return float(np.sqrt(_position_noise(m.R) ** 2 + np.trace(P) / 3.0))

    def _d_rot_noise(self, m: Measurement) -> float:
        """Rotation std (rad) of the relative motion D (relative poses only)."""
        return float(np.sqrt(_rotation_noise(m.R) ** 2 + np.trace(self.P_ref0[:3, :3]) / 3.0))

    # -- estimates -------------------------------------------------------------------------
    @property
    def value(self) -> float:
        """The joint value (m or rad); 0 for rigid and disconnected."""
        return 0.0

    @property
    def rate(self) -> float:
        """Its time derivative."""
        return 0.0

    @property
    def rate_var(self) -> float:
        """Variance of the rate."""
        return 0.0

def _block_std(P: np.ndarray) -> float:
    """The largest 1-sigma of a covariance block."""
    return float(np.sqrt(max(float(np.linalg.eigvalsh(P).max()), 0.0)))


def _frame_dt(history: list[Measurement]) -> float:
    if len(history) >= 2 and history[-1].stamp > history[-2].stamp:
        return history[-1].stamp - history[-2].stamp
    return 1.0 / 30.0



def warm_up() -> None:
    """Load (or compile) the compiled likelihood terms now rather than on a pair's first frames."""
    _log_gauss(np.zeros(3), np.eye(3))
