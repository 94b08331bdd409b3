"""The whole pipeline with each segmenter seeding the bodies, on the named synthetic scenes.

``omip-py bench``'s named suite with ``[segmentation] method`` set to each of ``--methods``
(default avped, lle, subspace): the scenes are rendered once (static camera, and the moving
camera for drawer and door) and run with the camera estimated; one summary table per method,
as ``omip-py bench`` prints it. Results are reported, no bar is applied.

Usage:
    .venv/bin/python bench/segmenters_pipeline.py [--frames 150] [--scenes drawer door ...] \\
        [--methods avped lle subspace delaunay]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from omip_py.benchmark import evaluate_scene  # noqa: E402
from omip_py.cli import main as cli_main  # noqa: E402
from omip_py.commands.bench import summary_table  # noqa: E402
from omip_py.config import Config, SegmentationConfig  # noqa: E402
from omip_py.synth import list_scenes  # noqa: E402


def render(root: Path, scene: str, camera: str, frames: int) -> Path:
    """A recording of a named scene (rendered once)."""
    rec = root / f"{scene}-{camera}-{frames}.bag"
    if not rec.exists():
        code = cli_main(["synth", scene, "--out", str(rec), "--frames", str(frames),
                         "--camera", camera])
        if code:
            raise SystemExit(code)
    return rec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=150, help="frames per scene")
    parser.add_argument("--scenes", nargs="+", default=list_scenes(), help="named scenes")
    parser.add_argument("--methods", nargs="+", default=["avped", "lle", "subspace"],
                        help="segmentation methods")
    parser.add_argument("--no-moving", action="store_true",
                        help="skip the moving-camera drawer and door")
    args = parser.parse_args()
    import cv2

    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    cases = [(s, "static") for s in args.scenes]
    if not args.no_moving:
        cases += [(s, "moving") for s in ("drawer", "door") if s in args.scenes]
    with tempfile.TemporaryDirectory(prefix="omip-segmenters-") as tmp:
        for method in args.methods:
            config = Config(segmentation=SegmentationConfig(method=method))
            reports = []
            for scene, camera in cases:
                rec = render(Path(tmp), scene, camera, args.frames)
                reports.append(evaluate_scene(scene, config=config, recording=rec))
            print("\n" + summary_table(reports, f"[segmentation] method = \"{method}\", "
                                                f"{args.frames} frames"), flush=True)
    print(f"\nwall time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
