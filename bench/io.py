"""Recording I/O speed: frames per second written and read in every format, and bytes a frame.

Usage: OPENBLAS_NUM_THREADS=1 python bench/io.py [--frames N] [--size WxH]

Frames are random-textured colour with smooth depth (about what a renderer makes); reading
includes decoding to RGB uint8 and float32 metres, pairing and TF look-up, as ``omip-py run``
reads them.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np


def frames(n: int, w: int, h: int) -> Iterator[object]:
    from omip_py.estimator import CameraIntrinsics, Frame

    rng = np.random.default_rng(0)
    intr = CameraIntrinsics(525.0 * w / 640, 525.0 * w / 640, w / 2 - 0.5, h / 2 - 0.5, w, h)
    base = rng.integers(0, 256, (h, w, 3), np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]
    for i in range(n):
        depth = (1.0 + 0.5 * np.sin(xx / 40.0 + i * 0.05) + 0.2 * yy / h).astype(np.float32)
        T = np.eye(4)
        T[0, 3] = 0.01 * i
        yield Frame(i, 100.0 + i / 30.0, np.roll(base, i, axis=1), depth, intr, T)


def size_of(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def main() -> None:
    import cv2

    from omip_py.io import open_recording, write_recording

    cv2.setNumThreads(1)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--size", default="640x480")
    args = parser.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    n = args.frames
    print(f"{n} frames of {w}x{h}")
    print(f"{'format':<10}{'compressed':<12}{'write fps':>10}{'read fps':>10}{'kB/frame':>10}")
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in ("ros1", "mcap", "sqlite3", "tum"):
            for compressed in (False, True):
                path = Path(tmp) / (f"{fmt}{int(compressed)}" + (".bag" if fmt == "ros1" else ""))
                t0 = time.perf_counter()
                write_recording(path, frames(n, w, h), fmt, compressed=compressed)
                t_write = time.perf_counter() - t0
                t0 = time.perf_counter()
                with open_recording(path) as rec:
                    got = sum(1 for _ in rec.frames())
                t_read = time.perf_counter() - t0
                assert got == n, (fmt, compressed, got)
                print(f"{fmt:<10}{compressed!s:<12}{n / t_write:>10.1f}{n / t_read:>10.1f}"
                      f"{size_of(path) / n / 1e3:>10.1f}")


if __name__ == "__main__":
    main()
