"""The rigid joint filter: D = I."""

from __future__ import annotations

import numpy as np

from omip_py.models.joint_filters.base import FilterSettings, JointFilter, Measurement
from omip_py.models.joint_models import RIGID

__all__ = ["RigidFilter"]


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
