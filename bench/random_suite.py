"""The randomised suite (the ``random`` scene family) rendered in memory, several seeds at once:
per seed the part, its features and where the run failed, then the suite's summary.

``omip-py bench --seeds N`` runs the same scenes through recordings written to disk (about
460 MB each at 640x480 x 300 frames); this script skips the recordings, so it is the quick way
to measure the suite while changing the estimator. The camera is estimated (no TF).

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/random_suite.py [--seeds 20] [--first-seed 0] \
        [--jobs 2] [--frames 300] [--camera static]
"""

from __future__ import annotations

import argparse
import os
from multiprocessing import Pool

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


def _run(job: tuple[int, int, str]):
    from omip_py.benchmark import evaluate_scene
    from omip_py.synth import SynthOptions

    seed, frames, camera = job
    return evaluate_scene("random", SynthOptions(frames=frames, seed=seed, camera=camera))


def main(argv: list[str] | None = None) -> int:
    from omip_py.benchmark import format_reports
    from omip_py.commands.bench import summary_table
    from omip_py.synth.scenes import get_scene

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--camera", choices=("static", "moving", "sweep"), default="static")
    args = parser.parse_args(argv)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    jobs = [(s, args.frames, args.camera) for s in seeds]
    with Pool(max(1, args.jobs)) as pool:
        reports = pool.map(_run, jobs, chunksize=1)
    for seed, report in zip(seeds, reports, strict=True):
        print(f"{get_scene('random', seed).description}")
        print(format_reports([report]))
    print(summary_table(reports, f"randomised suite in memory, seeds {seeds[0]}-{seeds[-1]}, "
                                 f"camera {args.camera}, estimated"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
