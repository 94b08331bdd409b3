"""The four joint filters of a body pair: rigid, prismatic, revolute and disconnected (free motion).

Every filter turns the relative motion D of a child in its parent's frame (see
``omip_py.models.joint_models``) into a *predictive* log likelihood per frame, which is what model
selection accumulates, and into an estimate of its joint's parameters:

- ``RigidFilter``: D = I, no state; the predictive density is the measurement noise alone.
- ``PrismaticFilter``: extended Kalman filter (filterpy) over ``[delta (2), q, q_dot]``.
- ``RevoluteFilter``: extended Kalman filter over ``[delta (2), eta (2), theta, theta_dot]``.
- ``FreeMotionFilter``: a constant-velocity filter over the whole relative pose (6-DoF: error state
  ``[delta (6), w (6)]`` about a nominal pose, ``D(t + dt) = D(t) Exp(w dt)``; 3-DoF: position and
  velocity). Its predictive density is a real density, so a correct joint, which predicts as well
  with one degree of freedom instead of six, beats it, and a wrong joint loses to it.

The two joint EKFs keep their axis as a unit vector and a 2-D tangent perturbation that is folded
into the axis (and reset to zero) after each update, and the revolute axis point likewise. Joint
values are accumulated, not re-read from a logarithm, so they unwrap past +-pi by construction.

The likelihood is heavy-tailed: a mixture of the model's Gaussian predictive density and ONE
outlier density shared by all four models, uniform over a box of ``outlier_rot`` radians and
``outlier_pos`` metres about any prediction (weight ``outlier_prob``). A gross pose therefore costs
every model the same, ``log(outlier_prob * density)``, whatever its predictive covariance: with
an outlier component scaled to each model's own covariance, the model with the widest prediction
(the free motion) paid least for it. An innovation that the outlier density explains better than
the model is an outlier and does not update the filter (the gate). A joint filter that rejects
too many measurements in a row is re-initialised from the latest one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from omip_py.models import se3
from omip_py.models.joint_models import (
    DISCONNECTED,
    PRISMATIC,
    REVOLUTE,
    RIGID,
    JointGeometry,
    fit_circle,
    fit_line,
    nearest_point_on_line,
    perturb_axis,
    pose_residual,
    position_residual,
    prismatic_twist,
    prismatic_twist_jacobian,
    revolute_twist,
    revolute_twist_jacobian,
    tangent_basis,
    transport_basis,
)

__all__ = [
    "FilterSettings",
    "Measurement",
    "outlier_log_density",
    "robust_log_likelihood",
    "JointFilter",
    "RigidFilter",
    "PrismaticFilter",
    "RevoluteFilter",
    "FreeMotionFilter",
    "make_filters",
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
        curvature_sigmas: with positions only, a circle is fitted once it beats a line by this
            many sigmas.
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
    L = np.linalg.cholesky(S)
    z = np.linalg.solve(L, y)
    maha = float(z @ z)
    logdet = 2.0 * float(np.sum(np.log(np.diag(L))))
    return -0.5 * (maha + logdet + y.shape[0] * _LOG_2PI), maha, logdet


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
            zeros = np.zeros_like(y)
            self.ekf.update(y, lambda _x: H, lambda _x: zeros, R=R)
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
        return float(np.linalg.norm(m.x - self.T_ref0[:3, 3]))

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


class RigidFilter(JointFilter):
    """D = I: the relative pose stays at the (estimated) reference."""

    geometry = RIGID
    n_model = 0

    def __init__(self, settings: FilterSettings, T_ref: np.ndarray, cov_ref: np.ndarray) -> None:
        super().__init__(settings, T_ref, cov_ref)
        self._new_ekf(np.zeros(0), np.zeros((0, 0)))

    def _restart(self, m: Measurement, history: list[Measurement]) -> None:
        # A rigid pair that moved stays what it is: its likelihood is the outlier density.
        return


def _block_std(P: np.ndarray) -> float:
    """The largest 1-sigma of a covariance block."""
    return float(np.sqrt(max(float(np.linalg.eigvalsh(P).max()), 0.0)))


def _frame_dt(history: list[Measurement]) -> float:
    if len(history) >= 2 and history[-1].stamp > history[-2].stamp:
        return history[-1].stamp - history[-2].stamp
    return 1.0 / 30.0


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
        _, _, line_rms = fit_line(pts)
        n, centre, r, ang, circle_rms = fit_circle(pts)
        # A circle's centre is only defined once the path curves beyond the noise: the fit's
        # gain over a line must be significant (an F-test-like criterion on the residuals).
        gain = len(pts) * (line_rms**2 - circle_rms**2) / sp**2
        if gain < self.settings.curvature_sigmas**2:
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
        self._start(n, p, theta, rate, ang_std, pt_std, theta_std, dt, rate_var)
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


def make_filters(
    settings: FilterSettings, T_ref: np.ndarray, cov_ref: np.ndarray
) -> dict[str, JointFilter]:
    """The four filters of a pair, keyed by joint type name.

    Args:
        settings: noise settings.
        T_ref: the pair's reference relative pose ``T_p_c(t_ref)`` (4, 4).
        cov_ref: its covariance (6, 6), right perturbation (zero when exact by convention).
    """
    return {
        "rigid": RigidFilter(settings, T_ref, cov_ref),
        "prismatic": PrismaticFilter(settings, T_ref, cov_ref),
        "revolute": RevoluteFilter(settings, T_ref, cov_ref),
        "disconnected": FreeMotionFilter(settings, T_ref, cov_ref),
    }
