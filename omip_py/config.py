"""Configuration: one frozen dataclass per level, with documented defaults, and TOML loading.

A TOML file has one table per level, named like the fields of ``Config``::

    [features]
    max_features = 500

    [joints]
    refine = false

Unknown tables or keys are an error (a typo must not be silently ignored).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omip_py.errors import ConfigError

__all__ = [
    "FeaturesConfig",
    "RigidBodiesConfig",
    "AvpedConfig",
    "JointsConfig",
    "PipelineConfig",
    "Config",
    "load_config",
    "config_to_dict",
]


# ---------------------------------------------------------------------------------------------
# Level 1: features (levels/features.py)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FeaturesConfig:
    """Level 1: Shi-Tomasi detection and pyramidal LK tracking with 3D predictions."""

    max_features: int = 300
    """Number of features kept alive (detection tops up to it)."""
    max_jump_m: float = 0.04
    """A tracked feature whose 3D position is further than this from its prediction (or from its
    previous position when there is none) is rejected."""


# ---------------------------------------------------------------------------------------------
# Level 2: rigid bodies (levels/rigid_bodies.py)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RigidBodiesConfig:
    """Level 2: one EKF per rigid body, RANSAC fallback, static environment, body birth."""

    min_features: int = 15
    """A body is valid while at least this many features support it."""
    ransac_error_m: float = 0.02
    """Mean corrected feature error above which the RANSAC fallback re-estimates the motion."""
    seed: int = 0
    """Seed of every random choice of the level (RANSAC)."""


# ---------------------------------------------------------------------------------------------
# AVPED segmentation (levels/segmentation/avped.py)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AvpedConfig:
    """AVPED online motion segmentation; defaults from the paper unless noted."""

    mu: float = 0.75
    """Label-spreading weight (eq. 10): how much the graph overrides the previous labels."""
    alpha: float = 50.0
    """Neighbour weight decay (1/m) for initialising a new point's row (eq. 13)."""
    rank: int = 3
    """Least rank l of the spectrum folded back into the AVPED matrix (section 3.7); the rank used
    is max(rank, number of segments), since l dimensions separate at most l + 1 segments."""
    tau: float = 0.6
    """Normalised-cut cost below which a segment is split (section 3.4)."""
    beta: float = 0.275
    """Weight of AVPED against biharmonic distance in the structure MST (eq. 11)."""
    gamma_scale: float = 0.1353352832366127
    """RBF width factor: gamma = gamma_scale / N^2 * sum(AVPED) (paper: e^-2)."""
    gamma_floor_m: float = 0.001
    """Least RBF width gamma (m of accumulated motion), so that a static scene, whose AVPED is only
    residual noise, does not make every tiny difference a cut (not in the paper)."""
    gamma_max_m: float = 0.002
    """Cap of gamma (m; 0: no cap)."""
    sample_period_s: float = 1.0
    """Sampling period t_s dividing the increments (eq. 2); a constant scale of the AVPED, 1 keeps
    it in metres of accumulated relative motion."""
    smoothing: float = 0.2
    """Weight of the newest distance in the per-pair exponential average that the accumulation
    runs on (1 = raw distances as in the paper); averaging shrinks the noise by
    sqrt(smoothing / (2 - smoothing)) (not in the paper)."""
    deadband_sigmas: float = 3.0
    """Half-width of the per-pair dead-band, in standard deviations of the change of the averaged
    distance: changes inside it are taken as noise and not accumulated (not in the paper)."""
    depth_noise: float = 1.5e-3
    """k of the depth noise model sigma_z = k z^2 (m^-1), z the points' third coordinate, used
    when ``update`` is given no per-point noise (structured-light sensors)."""
    lateral_noise: float = 1e-3
    """Lateral noise per metre of depth, sigma_xy = lateral_noise * z (about half a pixel at
    f = 525 px), plus ``noise_floor_m``."""
    noise_floor_m: float = 1e-3
    """Tracking noise added to every point's sigma whatever its depth (m)."""
    warmup_frames: int = 10
    """Frames a new point is averaged before its pairs start to accumulate (not in the paper)."""
    init_neighbours: int = 8
    """Nearest existing points whose rows initialise a new point's row (eq. 13)."""
    min_segment_points: int = 10
    """A normalised cut that leaves fewer points on one side is not made."""
    max_segments: int = 24
    """No more segments than this are created."""
    similarity: str = "avped"
    """What the RBF similarity (eq. 8) is taken of: "embedding" (the paper: distances in the MDS
    embedding Z) or "avped" (the AVPED d~_ij itself, the soft form of eq. 4)."""
    cut_search: bool = True
    """Split a label's second eigenvector where the normalised cut costs least (Shi and Malik)
    rather than at its mean (the paper)."""
    respread: int = 0
    """Label-spreading passes run again after the cuts, with the cut labels as prior."""
    merge_avped_m: float = 0.003
    """Segments whose mean AVPED to each other is below this (m) are merged after the cuts: they
    did not move relative to each other beyond the noise (not in the paper; 0 disables)."""
    fold_back: bool = False
    """Replace the AVPED matrix by its rank-l reconstruction at every clustering (section 3.7)."""
    biharmonic_neighbours: int = 8
    """Neighbours per point of the graph the biharmonic distance is computed on."""
    biharmonic_modes: int = 30
    """Lowest non-zero Laplacian eigenpairs spanning the biharmonic distance."""
    seed: int = 0
    """Seed of the eigen-solvers' start vectors (the only random choice of the segmenter)."""


# ---------------------------------------------------------------------------------------------
# Level 3: joints (levels/joints.py)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JointsConfig:
    """Level 3: joint filters per body pair, model selection, tree, batch refinement."""

    refine: bool = True
    """Batch-refine every non-rigid tree joint with gtsam at the end of a run."""


# ---------------------------------------------------------------------------------------------
# The pipeline (omip_py/pipeline.py)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PipelineConfig:
    """The per-frame loop that wires the levels."""

    static_camera: bool = False
    """Take the camera as static (skip the camera-motion estimate)."""
    use_joint_prediction: bool = True
    """Feed level 3's kinematic predictions down to level 2 (off only for ablations)."""
    use_feature_prediction: bool = True
    """Feed level 2's feature predictions down to level 1 (off only for ablations)."""


@dataclass(frozen=True)
class Config:
    """Every setting of a run, one table per level."""

    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    rigid_bodies: RigidBodiesConfig = field(default_factory=RigidBodiesConfig)
    segmentation: AvpedConfig = field(default_factory=AvpedConfig)
    joints: JointsConfig = field(default_factory=JointsConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)


def config_to_dict(config: Config) -> dict[str, Any]:
    """Plain dict of every setting (for result.json)."""
    return dataclasses.asdict(config)


def _build(cls: type, table: dict[str, Any], where: str) -> Any:
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise ConfigError(
            f"unknown setting(s) {', '.join(unknown)} in [{where}]; "
            f"known: {', '.join(sorted(names))}"
        )
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        default = getattr(cls(), key)
        if isinstance(default, bool) and not isinstance(value, bool):
            raise ConfigError(f"[{where}] {key} must be true or false, got {value!r}")
        if isinstance(default, (int, float)) and not isinstance(default, bool):
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ConfigError(f"[{where}] {key} must be a number, got {value!r}")
            value = type(default)(value)
        if isinstance(default, tuple) and isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    return cls(**kwargs)


def config_from_dict(data: dict[str, Any]) -> Config:
    """Config from nested dicts (unknown keys are an error)."""
    tables = {f.name: f for f in dataclasses.fields(Config)}
    unknown = sorted(set(data) - set(tables))
    if unknown:
        raise ConfigError(
            f"unknown table(s) {', '.join(unknown)}; known: {', '.join(sorted(tables))}"
        )
    parts = {}
    for name, f in tables.items():
        table = data.get(name, {})
        if not isinstance(table, dict):
            raise ConfigError(f"[{name}] must be a table")
        parts[name] = _build(f.default_factory().__class__, table, name)  # type: ignore[misc]
    return Config(**parts)


def load_config(path: str | Path) -> Config:
    """Load a TOML configuration file.

    Raises:
        ConfigError: the file is missing, is not TOML, or names unknown settings.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as err:
        raise ConfigError(f"config file {path} does not exist") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config file {path} is not valid TOML: {err}") from err
    return config_from_dict(data)
