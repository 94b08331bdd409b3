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
    """A body is valid while at least this many features support it (seed 003); a segment needs as
    many to become a body."""
    ransac_error_m: float = 0.02
    """Mean corrected feature error above which the RANSAC fallback re-estimates the motion."""
    seed: int = 0
    """Seed of every random choice of the level (RANSAC)."""
    use_ransac_fallback: bool = True
    """Re-estimate a body by RANSAC when its EKF correction fails (off only for ablations)."""
    ransac_iterations: int = 100
    """Number of 3-point samples of every RANSAC fit (body fallback, birth, camera motion)."""
    ransac_threshold_m: float = 0.01
    """Inlier distance of the body-fallback and birth RANSAC fits."""
    gate_chi2: float = 11.34
    """Squared Mahalanobis gate of a feature against a predicted body (chi-square, 3 dof, 99 %)."""
    hypothesis_tie_fraction: float = 0.02
    """Motion hypotheses whose inlier counts differ by at most this fraction of the body's features
    are ranked by likelihood instead."""
    accel_noise_rot: float = 1.0
    """Process noise: white angular-acceleration density of a body, rad/s^2 per sqrt(Hz)."""
    accel_noise_lin: float = 0.3
    """Process noise: white linear-acceleration density of a body, m/s^2 per sqrt(Hz)."""
    feature_model_std_m: float = 0.003
    """Model error added to every feature's covariance (tracking drift, body-coordinate error)."""
    max_independent_features: int = 30
    """Features are correlated, not independent exact measurements: a body's update carries at most
    the information of this many features."""
    pose_cov_floor_m: float = 0.003
    """Floor (1 sigma, m) added to every reported body-pose translation variance."""
    pose_cov_floor_deg: float = 1.0
    """Floor (1 sigma, degrees) added to every reported body-pose rotation variance."""
    reset_pose_std_m: float = 0.01
    """Translation std (m) of a body's pose covariance after birth or a RANSAC reset."""
    reset_pose_std_deg: float = 3.0
    """Rotation std (degrees) of a body's pose covariance after birth or a RANSAC reset."""
    reset_twist_std_lin: float = 0.3
    """Linear-velocity std (m/s) of a body's twist covariance after birth or a RANSAC reset."""
    reset_twist_std_rot: float = 1.0
    """Angular-velocity std (rad/s) of a body's twist covariance after birth or a RANSAC reset."""
    retire_after_frames: int = 3
    """A body below ``min_features`` for this many consecutive frames is retired, features freed."""
    max_feature_misses: int = 2
    """A feature outside its body's gate for more than this many consecutive frames is freed."""
    body_coordinate_memory: int = 5
    """Body-frame coordinates of a feature are the mean of its first this-many observations
    inside the gate (fixed afterwards, so that a body is not dragged by a feature leaving it)."""
    assign_window: int = 8
    """Frames of track a free feature needs before it can join a body."""
    assign_confidence: float = 0.99
    """Chi-square confidence of the gate a free feature's track must pass to join a body."""
    assign_margin: float = 2.0
    """A free feature joins the best-explaining body only if the second best has a track
    chi-square at least this many times larger (else it stays free: ambiguous)."""
    history_frames: int = 30
    """Frames of feature history kept (the longest window a birth trajectory can span)."""
    segment_every: int = 5
    """Frames between two segmentations (AVPED) of the free and static features."""
    birth_min_translation_m: float = 0.03
    """A segment must have moved at least this far (centroid) or rotated ``birth_min_rotation_deg``
    over the window to become a body."""
    birth_min_rotation_deg: float = 6.0
    """See ``birth_min_translation_m``."""
    birth_max_per_segment: int = 3
    """Rigid groups tried within one segment (a segment may hold static points and moving parts)."""
    birth_velocity_frames: int = 3
    """A newborn body's twist is the mean over its last this-many frames of trajectory."""
    camera_threshold_m: float = 0.02
    """Inlier distance of the camera-motion RANSAC over the static features."""
    camera_min_features: int = 12
    """Fewer static inliers than this and the camera pose is extrapolated (constant velocity)."""


# ---------------------------------------------------------------------------------------------
# AVPED segmentation (levels/segmentation/avped.py)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AvpedConfig:
    """AVPED online motion segmentation; defaults from the paper unless noted."""

    mu: float = 0.75
    """Label-spreading weight (eq. 9)."""
    alpha: float = 50.0
    """Neighbour weight decay (1/m) for initialising a new point's row (eq. 13)."""
    rank: int = 3
    """Rank l of the spectrum folded back into the AVPED matrix (section 3.7)."""
    tau: float = 0.025
    """Normalised-cut cost below which a segment is split (section 3.5)."""
    beta: float = 0.275
    """Weight of AVPED against biharmonic distance in the structure MST (eq. 11)."""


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
    use_tf: bool = True
    """Take the camera pose from the recording's TF when it has one (else it is estimated from
    the static environment)."""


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


def describe_fields() -> list[tuple[str, str, Any, str]]:
    """Every setting as (table, name, default, meaning), read from the field docstrings above.

    Used to document the configuration (README, ``omip-py run --print-config``).
    """
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(inspect.getmodule(Config)))
    docs: dict[tuple[str, str], str] = {}
    for node in tree.body:
        if not isinstance(node, ast.ClassDef):
            continue
        body = node.body
        for stmt, nxt in zip(body, body[1:] + [None], strict=True):
            if (
                isinstance(stmt, ast.AnnAssign)
                and isinstance(stmt.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(getattr(nxt, "value", None), ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[(node.name, stmt.target.id)] = " ".join(nxt.value.value.split())
    rows = []
    for table in dataclasses.fields(Config):
        cls = table.default_factory().__class__  # type: ignore[misc]
        for f in dataclasses.fields(cls):
            meaning = docs.get((cls.__name__, f.name), "")
            rows.append((table.name, f.name, getattr(cls(), f.name), meaning))
    return rows


def config_toml(config: Config | None = None) -> str:
    """A TOML file of every setting with its meaning as a comment (defaults when None)."""
    config = config or Config()
    values = config_to_dict(config)
    lines: list[str] = []
    current = None
    for table, name, _default, meaning in describe_fields():
        if table != current:
            lines.append(f"\n[{table}]")
            current = table
        value = values[table][name]
        lines.append(f"# {meaning}")
        if value is None:
            lines.append(f"# {name} = (not set)")
            continue
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, str):
            text = f'"{value}"'
        elif isinstance(value, (list, tuple)):
            text = "[" + ", ".join(str(v) for v in value) + "]"
        else:
            text = repr(value)
        lines.append(f"{name} = {text}")
    return "\n".join(lines).lstrip() + "\n"
