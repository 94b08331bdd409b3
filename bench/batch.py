"""Scaling of ``omip-py batch``: a shell loop of ``omip-py run`` against Dask with 1 and 2 workers.

Renders the scenes (or takes the recordings given), then measures, one after the other:

- ``run loop``: ``omip-py run`` on each recording, one process after the other (a shell loop);
- ``batch -w N``: ``omip-py batch --workers N`` on all of them (cluster start and stop included);
- the Dask round trip of one task on a warm local cluster of one worker: from ``submit`` to the
  row back, less the time the task itself took on the worker; and that time against the same
  run in the calling process (interleaved, so both see the same machine load).

Prints wall times and the overhead per recording. Every command gets ``--no-plots``.

Usage:
    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/batch.py [--frames 90] [--size 320x240]
        [--scenes drawer,door,lid,cabinet] [--workers 1,2] [RECORDING...]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

OMIP = [sys.executable, "-m", "omip_py"]


def timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def round_trips(recordings: list[str], out: Path) -> tuple[list[float], list[float]]:
    """Per recording, on a warm local cluster of one worker and in this process, interleaved:
    the Dask overhead (submit to result, less the task's time on the worker) and the ratio of the
    task's time on the worker to the same run in this process."""
    from omip_py.batch import RunOptions, find_recordings, run_recording
    from omip_py.config import Config

    tasks = find_recordings(recordings, out)
    local = find_recordings(recordings, out / "local")
    options = RunOptions(plots=False)
    from omip_py.batch import _cluster, import_distributed

    with _cluster(import_distributed(), None, 1) as client:
        client.submit(run_recording, tasks[0], Config(), options, pure=False).result()  # warm
        run_recording(local[0], Config(), options)
        overheads, ratios = [], []
        for task, here in zip(tasks, local, strict=True):
            t0 = time.perf_counter()
            row = client.submit(run_recording, task, Config(), options, pure=False).result()
            overheads.append(time.perf_counter() - t0 - row["task_s"])
            ratios.append(row["task_s"] / run_recording(here, Config(), options)["task_s"])
    return overheads, ratios


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recordings", nargs="*")
    parser.add_argument("--scenes", default="drawer,door,lid,cabinet")
    parser.add_argument("--frames", type=int, default=90)
    parser.add_argument("--size", default="320x240")
    parser.add_argument("--workers", default="1,2")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="omip-bench-batch-"))
    recordings = list(args.recordings)
    if not recordings:
        w, h = args.size.split("x")
        for scene in args.scenes.split(","):
            path = tmp / f"{scene}.bag"
            subprocess.run([*OMIP, "synth", scene, "--out", str(path), "--frames",
                            str(args.frames), "--width", w, "--height", h], check=True,
                           stderr=subprocess.DEVNULL)
            recordings.append(str(path))
    n = len(recordings)
    print(f"{n} recordings ({args.frames} frames, {args.size})" if not args.recordings
          else f"{n} recordings")

    loop = [timed([*OMIP, "run", r, "--out", str(tmp / "loop" / Path(r).stem), "--no-plots",
                   "--quiet"]) for r in recordings]
    print(f"run loop      {sum(loop):7.1f} s   ({statistics.mean(loop):.1f} s a recording)")
    pipeline_s = [json.loads((tmp / "loop" / Path(r).stem / "result.json").read_text())
                  ["timing"]["wall_s"] for r in recordings]
    print(f"  of which in the pipeline {sum(pipeline_s):.1f} s; process start and imports "
          f"{statistics.mean(a - b for a, b in zip(loop, pipeline_s, strict=True)):.1f} s "
          "a recording")
    for workers in (int(x) for x in args.workers.split(",")):
        out = tmp / f"batch{workers}"
        wall = timed([*OMIP, "batch", *recordings, "--out", str(out), "--workers",
                      str(workers), "--no-plots", "--quiet"])
        rows = json.loads((out / "summary.json").read_text())["recordings"]
        ok = sum(r["status"] == "ok" for r in rows)
        tasks = sum(r["task_s"] or 0 for r in rows)
        print(f"batch -w {workers}    {wall:7.1f} s   ({ok}/{n} ok; tasks {tasks:.1f} s on the "
              f"workers; speed-up {sum(loop) / wall:.2f} against the loop)")
    trips, ratios = round_trips(recordings, tmp / "trips")
    print(f"Dask round trip of a task, warm cluster: median {statistics.median(trips) * 1e3:.0f} ms"
          f" (min {min(trips) * 1e3:.0f}, max {max(trips) * 1e3:.0f}); a task on the worker takes "
          f"{statistics.median(ratios):.2f} x the same run in this process (median)")
    print(f"(outputs in {tmp})")


if __name__ == "__main__":
    main()
