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
    rot_floor_deg: float = 1.0
    """Rotation std (deg) added to every relative-pose covariance: a pose fitted to many features
    has a sub-millimetre covariance that would make every innovation look like an outlier."""
    pos_floor_m: float = 0.003
    """Translation std (m) added to every relative-pose covariance (see ``rot_floor_deg``)."""
    memory_frames: float = 60.0
    """Bounded memory of model selection: scores decay by ``1 - 1/memory_frames`` per frame, so a
    pair can change its mind. The kinematic tree uses the undecayed whole-history scores."""
    disconnected_prior_nats: float = 3.0
    """Prior log odds of a connected pair against a disconnected one when a pair is first seen
    (a pair at rest is rigid until its motion says otherwise); it fades with the memory."""
    occam_nats: float = 0.05
    """Occam penalty per static joint parameter per frame (nats); prismatic has 2, revolute 4."""
    outlier_prob: float = 0.03
    """Weight of the wide component of the heavy-tailed likelihood (expected outlier rate)."""
    outlier_scale: float = 10.0
    """Std ratio of the wide (outlier) component to the predictive density."""
    acc_lin_m_s2: float = 1.0
    """Random linear acceleration (spectral density sqrt, m/s^1.5) of joint values and of the free
    motion: the same for both, so a joint with fewer free directions predicts better."""
    acc_ang_rad_s2: float = 3.0
    """Random angular acceleration (spectral density sqrt, rad/s^1.5), as ``acc_lin_m_s2``."""
    axis_walk_rad: float = 0.0005
    """Random walk of a joint axis direction (rad/sqrt(s)). Small: an axis is fixed in its parent,
    and a larger walk lets a prismatic filter pivot about its start to follow an arc."""
    point_walk_m: float = 0.0005
    """Random walk of a revolute axis point (m/sqrt(s))."""
    free_lin_speed_m_s: float = 0.3
    """Prior std of the free motion's initial linear velocity (m/s)."""
    free_ang_speed_rad_s: float = 1.0
    """Prior std of the free motion's initial angular velocity (rad/s)."""
    init_sigmas: float = 3.0
    """A joint filter starts once two measurements in a row move beyond this many noise sigmas."""
    min_init_travel_m: float = 0.01
    """... and above this translation (m)."""
    min_init_angle_deg: float = 3.0
    """... and, for a revolute filter on relative poses, above this rotation (deg)."""
    curvature_sigmas: float = 3.0
    """With positions only, a revolute filter starts once a circle fits the path better than a
    line by this many noise sigmas (before that its centre is undefined)."""
    reinit_rejections: int = 6
    """A joint filter that rejects this many measurements in a row as outliers restarts."""
    restart_margin_nats: float = 3.0
    """A joint filter restarted after a run of rejections resumes this far below the free motion's
    score (a newly started one resumes level with it: until its motion was identifiable only the
    free motion could describe it)."""
    jump_prob: float = 0.02
    """Weight of the jump component of the likelihood: a sudden change of a joint value (or of the
    free motion's pose) between sparse or jerky samples, predicted along the model's own freedom,
    so a joint explains a jump along its axis far better than a free motion does."""
    jump_lin_m: float = 0.2
    """Std of a translation jump (m)."""
    jump_ang_deg: float = 30.0
    """Std of a rotation jump (deg)."""
    min_travel_m: float = 0.015
    """Prismatic may beat rigid only once its observed travel range exceeds this (m) and
    ``eligible_sigmas`` position sigmas: tiny motions keep a pair rigid."""
    min_angle_deg: float = 3.0
    """On relative poses, revolute may beat the simpler models only once its swept angle exceeds
    this (deg) and ``eligible_sigmas`` rotation sigmas: a small rotation is not a slide."""
    min_arc_deg: float = 12.0
    """With positions only, revolute may beat prismatic only once its arc sweeps this (deg): a
    real drawer bends by several noise sigmas over its travel (circles of 4-15 m radius sweeping
    under 7 deg) while doors sweep 58-84 deg: the swept angle separates them, not the residual."""
    eligible_sigmas: float = 3.0
    """Noise sigmas a joint's range must exceed before it may beat the simpler models."""
    ineligible_margin_nats: float = 3.0
    """A model not yet eligible scores at most this far below the best simpler model."""
    tree_tie_nats: float = 0.5
    """Edge costs within this of each other are ties, resolved towards the shallower tree."""
    track_rot_floor_deg: float = 1.0
    """``rot_floor_deg`` for pose tracks, whose noise is estimated from the track itself (the
    larger of the two is used)."""
    track_pos_floor_m: float = 0.003
    """``pos_floor_m`` for pose tracks (see ``track_rot_floor_deg``)."""
    track_rate_hz: float = 30.0
    """Frame rate assumed for pose tracks without timestamps."""
    refine_huber_k: float = 1.345
    """Huber threshold (in sigmas) of the batch refinement's robust loss."""
    refine_max_iterations: int = 50
    """Levenberg-Marquardt iteration limit of the batch refinement."""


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
