"""Accuracy and speed of level 3: generated pose tracks, the real articulation logs, 45 pairs.

Tables:
  1. generated 6-DoF tracks (prismatic, revolute with vertical and horizontal axes, rigid, free
     motion) of 100 poses at noise 0 to 1 deg / 5 mm with 1-5 % outliers: the share of frames
     with the right type once the motion is significant (5 cm or 10 deg), the axis direction
     error and the axis-point error (revolute) of the online and the refined estimate, and the
     microseconds per pose of the four filters of the pair;
  2. the logged-track suite (``track_suite``: 3-DoF and 6-DoF, 20-400 samples, 1-10 mm and
     0.5-3 deg of noise, 0-5 % outliers, orientation flips, stops, reversals, irregular
     sampling, rigid and free controls): final types right per kind, per DoF and per outlier
     rate;
  3. the real logs of data/articulation_logs (types, radius, swept angle, line residual), and
     leave-one-category-out: for each category (drawer, left_door, right_door, dishwasher,
     door.txt, drawer.txt) the candidate setting that does best on the other categories is
     tested on it;
  4. the cost of one frame for 10 bodies (45 pairs).

Run::

    OPENBLAS_NUM_THREADS=1 python bench/joints.py [--seeds 2] [--suite 320] [--suite-seed 0]
        [--suite-dof 3|6] [--no-logs]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from omip_py.config import JointsConfig  # noqa: E402
from omip_py.estimator import BodySet, BodyState  # noqa: E402
from omip_py.joint_logs import evaluate_log, format_logs, list_logs  # noqa: E402
from omip_py.levels.joints import JointLevel, estimate_track  # noqa: E402
from omip_py.models import se3  # noqa: E402
from omip_py.models.joint_tracks import (  # noqa: E402
    axis_error_deg,
    generate_track,
    line_distance,
    logged_track,
    poses_to_track,
    significant_frame,
    track_suite,
)

KINDS = ("prismatic", "revolute_vertical", "revolute_horizontal", "rigid", "free")
NOISE = (  # (deg, m, outlier rate)
    (0.0, 0.0, 0.0),
    (0.5, 0.0025, 0.01),
    (1.0, 0.005, 0.01),
    (1.0, 0.005, 0.05),
)


def _track_row(kind: str, noise: tuple[float, float, float], seeds: int) -> str:
    right, ax_on, ax_ref, pt_on, pt_ref, us = [], [], [], [], [], []
    for seed in range(seeds):
        g = generate_track(kind, 100, rot_noise_deg=noise[0], pos_noise_m=noise[1],
                           outlier_rate=noise[2], seed=100 + seed)
        track = poses_to_track(g.poses)
        t0 = time.perf_counter()
        est = estimate_track(track, g.stamps, refine=False)
        us.append(1e6 * (time.perf_counter() - t0) / len(track))
        types = [js.joints[0].type for js in est.joint_sets]
        start = significant_frame(g.true_poses) or 0
        right.append(np.mean([t == g.joint_type for t in types[start:]]))
        if g.axis is None or est.online.type != g.joint_type:
            continue
        ref = estimate_track(track, g.stamps, refine=True).refined
        ax_on.append(axis_error_deg(est.online.axis, g.axis))
        if ref is not None:
            ax_ref.append(axis_error_deg(ref.axis, g.axis))
        if g.joint_type == "revolute":
            pt_on.append(1000 * line_distance(est.online.point, g.point, g.axis))
            if ref is not None:
                pt_ref.append(1000 * line_distance(ref.point, g.point, g.axis))

    def m(v: list[float], fmt: str = ".2f") -> str:
        return "-" if not v else f"{np.mean(v):{fmt}}/{np.max(v):{fmt}}"

    label = f"{noise[0]:.1f}deg {1000 * noise[1]:.1f}mm {100 * noise[2]:.0f}%"
    return (f"{kind:20s} {label:17s} {100 * np.mean(right):6.1f}% {m(ax_on):>11s} "
            f"{m(ax_ref):>11s} {m(pt_on):>11s} {m(pt_ref):>11s} {np.mean(us):7.0f}")


def suite_results(
    count: int, config: JointsConfig | None = None, seed: int = 0, dof: int | None = None
) -> list[tuple]:
    """(spec, estimated type) of every track of ``track_suite(count, seed)``; with ``dof`` 3 or
    6, of its 3-DoF (positions) or its 6-DoF (poses) tracks only."""
    out = []
    for spec in track_suite(count, seed):
        if dof is not None and spec.positions_only != (dof == 3):
            continue
        g = logged_track(spec)
        stamps = None if spec.irregular else g.stamps
        est = estimate_track(poses_to_track(g.poses, spec.positions_only), stamps, config,
                             refine=False)
        out.append((spec, est.online.type))
    return out


def _share(rows: list[tuple]) -> str:
    ok = sum(t == s.joint_type for s, t in rows)
    return f"{ok}/{len(rows)} ({100 * ok / max(len(rows), 1):.1f}%)"


def print_suite(results: list[tuple]) -> None:
    """Tables of the suite: per kind and DoF, per outlier rate and DoF, and the wrong tracks."""
    print(f"{'kind':12s} {'3-DoF':>16s} {'6-DoF':>16s} {'all':>16s}")
    for kind in ("prismatic", "revolute", "rigid", "free", None):
        rows = [r for r in results if kind is None or r[0].kind == kind]
        print(f"{kind or 'all':12s} "
              f"{_share([r for r in rows if r[0].positions_only]):>16s} "
              f"{_share([r for r in rows if not r[0].positions_only]):>16s} {_share(rows):>16s}")
    print(f"\n{'outliers':12s} {'3-DoF':>16s} {'6-DoF':>16s}")
    for rate in sorted({r[0].outlier_rate for r in results}):
        rows = [r for r in results if r[0].outlier_rate == rate]
        print(f"{100 * rate:10.0f} % "
              f"{_share([r for r in rows if r[0].positions_only]):>16s} "
              f"{_share([r for r in rows if not r[0].positions_only]):>16s}")
    flips = [r for r in results if r[0].flip_rate > 0]
    print(f"6-DoF with orientation flips: {_share(flips)}")
    for spec, t in results:
        if t != spec.joint_type:
            print(f"  wrong: {spec.label} -> {t}")


# Candidate settings for leave-one-category-out (each a JointsConfig override).
LOCO_CANDIDATES = {
    "default": {},
    "no flips": {"flip_prob": 0.0},
    "wide outliers": {"outlier_rot_deg": 60.0, "outlier_pos_m": 0.3},
}


def _category(name: str) -> str:
    return name.split("/")[0] if "/" in name else name


def print_leave_one_category_out() -> None:
    """Each category judged with the candidate setting that does best on the other ones."""
    logs = list_logs()
    right: dict[str, dict[str, bool]] = {}
    for label, override in LOCO_CANDIDATES.items():
        cfg = JointsConfig(**override)
        right[label] = {}
        for path in logs:
            r = evaluate_log(path, refine=False, config=cfg)
            right[label][r.name] = r.online == r.expected
    names = list(right["default"])
    cats = sorted({_category(n) for n in names})
    print(f"{'held out':12s} {'chosen':>14s} {'right':>7s}   per candidate (all logs): " +
          ", ".join(f"{k} {sum(v.values())}/{len(v)}" for k, v in right.items()))
    total = 0
    for cat in cats:
        def score(label: str, cat: str = cat) -> int:
            return sum(ok for n, ok in right[label].items() if _category(n) != cat)
        chosen = max(LOCO_CANDIDATES, key=score)  # dict order: ties keep the default
        held = [ok for n, ok in right[chosen].items() if _category(n) == cat]
        total += sum(held)
        print(f"{cat:12s} {chosen:>14s} {sum(held):3d}/{len(held):<3d}")
    print(f"leave-one-category-out: {total}/{len(names)} right")


def _ten_bodies(frames: int = 40) -> tuple[float, float]:
    """(ms per frame, us per pair per frame) of the level with 10 bodies (45 pairs) moving."""
    rng = np.random.default_rng(0)
    twists = rng.normal(0, [0.3, 0.3, 0.3, 0.05, 0.05, 0.05], size=(10, 6))
    cov = np.diag([np.deg2rad(0.5) ** 2] * 3 + [0.003**2] * 3)
    level = JointLevel(JointsConfig())
    t = 0.0
    for k in range(frames):
        bodies = []
        for i in range(10):
            pose = np.eye(4) if i == 0 else se3.exp(twists[i] * k / 30.0)
            noise = np.r_[rng.normal(0, np.deg2rad(0.5), 3), rng.normal(0, 0.003, 3)]
            bodies.append(BodyState(
                id=i, pose=pose @ se3.exp(noise) if i else pose, twist=np.zeros(6),
                pose_cov=cov if i else np.zeros((6, 6)), twist_cov=np.eye(6) * 1e-4,
                feature_ids=np.arange(30), centroid=pose[:3, 3] + np.array([0.0, 0.0, 1.0]),
                first_frame=0, static=i == 0))
        bs = BodySet(k, k / 30.0, np.eye(4), tuple(bodies))
        t0 = time.perf_counter()
        level.correct(bs)
        level.predict((k + 1) / 30.0)
        if k >= 5:
            t += time.perf_counter() - t0
    ms = 1000 * t / (frames - 5)
    return ms, 1000 * ms / 45


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=2, help="generated tracks per cell")
    parser.add_argument("--no-logs", action="store_true", help="skip the real logs")
    parser.add_argument("--suite-dof", type=int, choices=(3, 6), default=None,
                        help="run only the suite's 3-DoF (positions) or 6-DoF (poses) tracks")
    parser.add_argument("--suite", type=int, default=320,
                        help="tracks of the logged-track suite (0 skips it)")
    parser.add_argument("--suite-seed", type=int, default=0,
                        help="seed of the logged-track suite (another seed, other tracks)")
    args = parser.parse_args()
    print("Generated 6-DoF tracks, 100 poses; errors mean/max over seeds; "
          "axis deg, point mm (revolute); us per pose for the pair's four filters")
    print(f"{'kind':20s} {'noise':17s} {'right':>7s} {'axis onl':>11s} {'axis ref':>11s} "
          f"{'point onl':>11s} {'point ref':>11s} {'us/pose':>7s}")
    for kind in KINDS:
        for noise in NOISE:
            print(_track_row(kind, noise, args.seeds), flush=True)
    if args.suite:
        print(f"\nLogged-track suite, {args.suite} tracks, seed {args.suite_seed} "
              "(final type of each track)")
        print_suite(suite_results(args.suite, seed=args.suite_seed, dof=args.suite_dof))
    if not args.no_logs:
        print("\nReal articulation logs (refined estimates; right@ = frame from which the type "
              "stays right; ax-fit = axis vs fitted line/circle normal, deg)")
        print(format_logs([evaluate_log(p, refine=True) for p in list_logs()]), flush=True)
        print("\nLeave-one-category-out on the real logs")
        print_leave_one_category_out()
    ms, us = _ten_bodies()
    print(f"\n10 bodies (45 pairs): {ms:.1f} ms per frame, {us:.0f} us per pair per frame")


if __name__ == "__main__":
    main()
