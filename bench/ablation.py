"""End-to-end ablation of the predictions fed down, on scenes where they should matter.

Three runs of the whole pipeline on the same rendered frames (static camera, its pose from the
renderer's TF, so that the camera estimate plays no part):

- ``full``: level 3's kinematic prediction reaches level 2 (one of its motion hypotheses, and the
  pose from which the features of a body it wins for are predicted) and level 2's feature
  predictions reach level 1 (the initial guess of Lucas-Kanade, the gate, the jump test);
- ``const-vel``: no kinematic prediction: level 2 predicts the features from its constant-velocity
  and stop hypotheses only;
- ``none``: no prediction reaches level 1 (plain pyramidal LK from the previous position).

The scenes, variants of ``drawer`` (and ``door``) rendered with the synthetic renderer:

- ``yank``: the drawer creeps 8 cm in 63 frames, then is pulled 18 cm in 11 frames (up to 3.1 cm
  a frame); ``yank-fast`` the same pull in 6 frames (up to 5.4 cm a frame);
- ``occluded``: a flat, textureless occluder (a hand) covers the moving part for 15 frames in the
  middle of its motion;
- ``texture``: the moving part wears a 3D checker of 2.5 cm period (corners that all look alike),
  the motion played fast enough that a frame's step exceeds half a period;
- ``dropped``: 30 % of the frames dropped (gaps in the stamps).

Reported per run: the tracks lost on the moving part (features on it in one frame, lost in the
next), all tracks lost, the body-frames in which the kinematic hypothesis won level 2's update,
the joint type, refined and online axis error, axis position error (revolute), value error at
the last frame, latency (frames from onset until the type is right and the online axis within 5
degrees) and the acceptance bar.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/ablation.py [--seeds 0 1] [--scenes yank ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from omip_py.benchmark import evaluate_run, with_pipeline
from omip_py.config import Config
from omip_py.estimator import Frame
from omip_py.pipeline import FrameEstimate, Tracker
from omip_py.synth import OCCLUDER_LABEL, FrameTruth, SynthOptions
from omip_py.synth.kinematics import scene_motion
from omip_py.synth.render import Renderer
from omip_py.synth.scenes import Profile, SceneSpec, get_scene
from omip_py.synth.truth import SceneTruth, truth_from_motion

MODES: dict[str, dict[str, bool]] = {
    "full": {},
    "const-vel": {"use_joint_prediction": False},
    "none": {"use_joint_prediction": False, "use_feature_prediction": False},
}

OCCLUSION_FRAMES = 15
CHECKER_PERIOD_M = 0.025


@dataclass(frozen=True)
class Variant:
    """A rendered scene variant: its spec, options and a per-frame image edit."""

    name: str
    spec: SceneSpec
    options: SynthOptions
    edit: Callable[[Frame, FrameTruth, int], tuple[Frame, FrameTruth]] | None = None


def _with_profile(spec: SceneSpec, part: int, profile: Profile) -> SceneSpec:
    parts = list(spec.parts)
    joint = parts[part].joint
    assert joint is not None
    parts[part] = dataclasses.replace(parts[part], joint=dataclasses.replace(joint,
                                                                          profile=profile))
    return dataclasses.replace(spec, parts=tuple(parts))


def variants(seed: int) -> dict[str, Callable[[], Variant]]:
    """The scene variants of the ablation, by name (built on demand)."""

    def yank(name: str, fast_u: float) -> Variant:
        # 8 cm slowly (2.4 mm a frame at most: the body is born and its velocity known), then
        # 18 cm in fast_u * 180 frames
        profile = Profile(((0.0, 0.0), (0.1, 0.0), (0.45, 0.08), (0.45 + fast_u, 0.26),
                           (1.0, 0.26)))
        spec = _with_profile(get_scene("drawer"), 1, profile)
        return Variant(name, spec, SynthOptions(frames=180, seed=seed))

    def occluded() -> Variant:
        opts = SynthOptions(frames=150, seed=seed)
        spec = get_scene("drawer")
        truth = truth_from_motion(spec, opts, scene_motion(spec, opts))
        onset = truth.joints[0].onset
        # in the middle of the first pull, once the body has had time to be found
        start = onset + 30
        return Variant("occluded", spec, opts, _occluder(1, start, start + OCCLUSION_FRAMES))

    def texture() -> Variant:
        opts = SynthOptions(frames=120, seed=seed)
        spec = get_scene("drawer")
        motion = scene_motion(spec, opts)
        return Variant("texture", spec, opts, _checker(1, motion))

    def dropped() -> Variant:
        return Variant("dropped", get_scene("drawer"),
                       SynthOptions(frames=120, seed=seed, drop_frames=0.3))

    def door_occluded() -> Variant:
        opts = SynthOptions(frames=150, seed=seed)
        spec = get_scene("door")
        truth = truth_from_motion(spec, opts, scene_motion(spec, opts))
        start = truth.joints[0].onset + 30
        return Variant("door-occluded", spec, opts, _occluder(1, start, start + OCCLUSION_FRAMES))

    return {"yank": lambda: yank("yank", 0.06), "yank-fast": lambda: yank("yank-fast", 0.035),
            "occluded": occluded, "texture": texture, "dropped": dropped,
            "door-occluded": door_occluded}


def _occluder(part: int, first: int, end: int):
    """An edit that hides the part behind a flat, textureless plate 12 cm in front of it, over
    the part's bounding box (plus 12 px), for frames ``first <= k < end``."""

    def edit(frame: Frame, ft: FrameTruth, k: int) -> tuple[Frame, FrameTruth]:
        if not first <= k < end:
            return frame, ft
        v, u = np.nonzero(ft.labels == part)
        if len(u) == 0:
            return frame, ft
        h, w = ft.labels.shape
        u0, u1 = max(int(u.min()) - 12, 0), min(int(u.max()) + 13, w)
        v0, v1 = max(int(v.min()) - 12, 0), min(int(v.max()) + 13, h)
        rgb, depth, labels = frame.rgb.copy(), frame.depth.copy(), ft.labels.copy()
        z = float(np.nanmin(ft.depth[v0:v1, u0:u1])) - 0.12
        rng = np.random.default_rng(k)
        skin = np.array([196.0, 150.0, 122.0])
        patch = skin + rng.normal(0.0, 2.0, (v1 - v0, u1 - u0, 3))
        rgb[v0:v1, u0:u1] = np.clip(patch, 0, 255).astype(np.uint8)
        depth[v0:v1, u0:u1] = z
        labels[v0:v1, u0:u1] = OCCLUDER_LABEL
        return (dataclasses.replace(frame, rgb=rgb, depth=depth),
                FrameTruth(ft.index, labels, np.where(labels == OCCLUDER_LABEL, z, ft.depth)))

    return edit


def _checker(part: int, motion):
    """An edit that paints the part with a 3D checker of ``CHECKER_PERIOD_M`` fixed to it."""

    def edit(frame: Frame, ft: FrameTruth, k: int) -> tuple[Frame, FrameTruth]:
        v, u = np.nonzero((ft.labels == part) & np.isfinite(ft.depth))
        if len(u) == 0:
            return frame, ft
        z = ft.depth[v, u].astype(float)
        X_ck = frame.intrinsics.backproject(np.stack([u, v], axis=1).astype(float), z)
        T = np.linalg.inv(motion.T_w_part[part, k]) @ motion.T_w_ck[k]
        X = X_ck @ T[:3, :3].T + T[:3, 3]
        # offset by a quarter period: the faces of the part's boxes lie on multiples of mm
        cell = np.floor(X / (0.5 * CHECKER_PERIOD_M) + 0.25).astype(np.int64)
        on = (cell.sum(axis=1) % 2).astype(float)
        rgb = frame.rgb.copy()
        base = np.array([60.0, 70.0, 150.0]) + on[:, None] * np.array([170.0, 160.0, 90.0])
        rgb[v, u] = np.clip(base + np.random.default_rng(k).normal(0, 2.0, base.shape),
                            0, 255).astype(np.uint8)
        return dataclasses.replace(frame, rgb=rgb), ft

    return edit


def render(variant: Variant) -> tuple[SceneTruth, list[tuple[Frame, FrameTruth]]]:
    """The variant's ground truth and its (edited) frames."""
    motion = scene_motion(variant.spec, variant.options)
    truth = truth_from_motion(variant.spec, variant.options, motion)
    renderer = Renderer(variant.spec, variant.options, motion)
    frames = []
    for k in range(renderer.n_frames):
        frame, ft = renderer.render(k)
        if variant.edit is not None:
            frame, ft = variant.edit(frame, ft, k)
        frames.append((frame, ft))
    return truth, frames


def _moving_labels(truth: SceneTruth) -> set[int]:
    return {j.child for j in truth.joints}


def run_mode(truth: SceneTruth, frames: list[tuple[Frame, FrameTruth]], mode: str) -> dict:
    """One pipeline run over the frames with the predictions of ``mode``; its measures."""
    config = with_pipeline(Config(), **MODES[mode])
    tracker = Tracker(config)
    estimates: list[FrameEstimate] = []
    moving = _moving_labels(truth)
    on_part: set[int] = set()
    part_lost = 0
    kinematic = 0
    t0 = time.perf_counter()
    for frame, ft in frames:
        est = tracker.step(frame)
        estimates.append(est)
        kinematic += sum(w == "kinematic" for w in tracker.rigid_bodies.winners().values())
        part_lost += len(on_part & set(est.features.lost_ids.tolist()))
        on_part = _features_on(est, ft, moving)
    result = tracker.finish(wall_s=time.perf_counter() - t0)
    wall = time.perf_counter() - t0
    report = evaluate_run(truth, estimates, result, frames[-1][1].labels, len(frames) / wall)
    j = report.joints[0]
    return {
        "part_lost": part_lost,
        "lost": report.lost_tracks,
        "type": j.est_type or "-",
        "axis": j.axis_err_deg,
        "axis_online": j.axis_err_online_deg,
        "pos_mm": j.axis_pos_err_mm,
        "value": j.value_err,
        "true_type": j.true_type,
        "latency": j.latency_frames,
        "passed": report.passed,
        "bodies": report.moving_bodies,
        "kinematic": kinematic,
    }


def _features_on(est: FrameEstimate, ft: FrameTruth, labels: set[int]) -> set[int]:
    uv = np.round(est.features.pixels).astype(int)
    h, w = ft.labels.shape
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    lab = np.full(len(uv), -1)
    lab[ok] = ft.labels[uv[ok, 1], uv[ok, 0]]
    return set(est.features.ids[np.isin(lab, list(labels))].tolist())


def _fmt(v: float | None, digits: int, scale: float = 1.0) -> str:
    return "-" if v is None else f"{v * scale:.{digits}f}"


def iter_rows(names: list[str], seeds: list[int]) -> Iterator[tuple[str, int, str, dict]]:
    for seed in seeds:
        table = variants(seed)
        for name in names:
            truth, frames = render(table[name]())
            for mode in MODES:
                yield name, seed, mode, run_mode(truth, frames, mode)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", nargs="+", default=["yank", "occluded", "texture", "dropped"],
                        help="variants: " + " ".join(variants(0)))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    args = parser.parse_args(argv)
    print("| scene | seed | predictions | part tracks lost | all lost | kinematic wins | type | "
          "axis deg (online) | pos mm | value err | latency | bar |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, seed, mode, r in iter_rows(args.scenes, args.seeds):
        unit = (1000.0, 1, " mm") if r["true_type"] == "prismatic" else (180 / np.pi, 2, " deg")
        value = _fmt(r["value"], unit[1], unit[0]) + (unit[2] if r["value"] is not None else "")
        print(f"| {name} | {seed} | {mode} | {r['part_lost']} | {r['lost']} | {r['kinematic']} | "
              f"{r['type']} | "
              f"{_fmt(r['axis'], 2)} ({_fmt(r['axis_online'], 2)}) | {_fmt(r['pos_mm'], 1)} | "
              f"{value} | {_fmt(r['latency'], 0)} | {'pass' if r['passed'] else 'FAIL'} |",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
