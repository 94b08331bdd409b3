"""At matched noise each true model wins: tracks drawn from the joint models' own processes.

Every model of a pair is a filter with a random-acceleration process (the joint value for rigid,
prismatic and revolute, the whole relative pose for the free motion) and the measurement noise.
Tracks drawn from exactly those processes, with the level's default accelerations and the
measurement noise the level estimates from the track, must be called what they are: no model
wins by its noise setting, neither the free motion over a joint nor a joint over a free motion.
"""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.config import JointsConfig
from omip_py.levels.joints import estimate_track
from omip_py.models import se3
from omip_py.models.joint_tracks import poses_to_track

_CFG = JointsConfig()
_DT = 1.0 / _CFG.track_rate_hz


def _random_acceleration(rng: np.random.Generator, n: int, acc: float, v0: float) -> np.ndarray:
    """Values (n,) of a random-acceleration process (spectral density sqrt ``acc``), exactly
    the discrete process the filters assume, from rest at 0 with velocity ``v0``."""
    F = np.array([[1.0, _DT], [0.0, 1.0]])
    Q = acc**2 * np.array([[_DT**3 / 3, _DT**2 / 2], [_DT**2 / 2, _DT]])
    L = np.linalg.cholesky(Q)
    x = np.array([0.0, v0])
    out = np.zeros(n)
    for k in range(1, n):
        x = F @ x + L @ rng.normal(size=2)
        out[k] = x[0]
    return out


def _process_track(kind: str, seed: int, n: int = 120) -> np.ndarray:
    """Noisy poses (n, 4, 4) drawn from the process of one model (1 deg, 5 mm of noise)."""
    rng = np.random.default_rng(seed)
    R0 = se3.exp(np.concatenate([rng.normal(0, 0.5, 3), np.zeros(3)]))[:3, :3]
    T0 = se3.make_pose(R0, np.array([0.1, -0.1, 1.2]))
    poses = np.repeat(T0[None], n, axis=0)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    sign = rng.choice([-1.0, 1.0])
    if kind == "prismatic":
        q = _random_acceleration(rng, n, _CFG.acc_lin_m_s2, sign * 0.3)
        for k in range(n):
            poses[k] = se3.exp(np.concatenate([np.zeros(3), q[k] * direction])) @ T0
    elif kind == "revolute":
        axis = direction
        u = np.cross(axis, rng.normal(size=3))
        point = T0[:3, 3] - 0.35 * u / np.linalg.norm(u)
        theta = _random_acceleration(rng, n, _CFG.acc_ang_rad_s2, sign * 1.0)
        g = np.concatenate([axis, np.cross(point, axis)])
        for k in range(n):
            poses[k] = se3.exp(theta[k] * g) @ T0
    elif kind == "disconnected":
        acc = np.array([_CFG.acc_ang_rad_s2] * 3 + [_CFG.acc_lin_m_s2] * 3)
        speed = np.array([_CFG.free_ang_speed_rad_s] * 3 + [_CFG.free_lin_speed_m_s] * 3)
        w = rng.normal(size=6) * speed
        T = T0.copy()
        for k in range(1, n):
            w = w + acc * np.sqrt(_DT) * rng.normal(size=6)
            T = T @ se3.exp(w * _DT)
            poses[k] = T
    noise_r, noise_p = np.deg2rad(1.0), 0.005
    for k in range(n):
        poses[k] = poses[k] @ se3.exp(
            np.concatenate([rng.normal(0, noise_r, 3), rng.normal(0, noise_p, 3)])
        )
    return poses


@pytest.mark.parametrize("positions_only", [False, True], ids=["6dof", "3dof"])
@pytest.mark.parametrize("kind", ["rigid", "prismatic", "revolute", "disconnected"])
def test_the_true_model_wins_at_matched_noise(kind, positions_only):
    right = []
    for seed in range(4):
        poses = _process_track(kind, seed)
        est = estimate_track(poses_to_track(poses, positions_only), refine=False)
        right.append(est.online.type == kind)
    assert all(right), f"{kind}: right per seed {right}"
