"""Long recordings are streamed: memory while reading does not grow with the number of frames."""

from __future__ import annotations

import tracemalloc
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from omip_py.estimator import CameraIntrinsics, Frame
from omip_py.io import open_recording, write_recording

N_FRAMES = 10_000
INTR = CameraIntrinsics(20.0, 20.0, 7.5, 5.5, 16, 12)


def tiny_frames(n: int) -> Iterator[Frame]:
    rgb = np.zeros((12, 16, 3), np.uint8)
    for i in range(n):
        rgb[0, 0, 0] = i % 256  # a frame number to check order
        depth = np.full((12, 16), 1.0 + (i % 1000) * 1e-3, np.float32)
        yield Frame(i, 100.0 + i / 30.0, rgb.copy(), depth, INTR)


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_reading_memory_stays_flat(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / ("long.bag" if fmt == "ros1" else "long")
    write_recording(path, tiny_frames(N_FRAMES), fmt)
    size = sum(f.stat().st_size for f in ([path] if path.is_file() else path.iterdir()))
    frame_bytes = 12 * 16 * 3 + 12 * 16 * 4
    tracemalloc.start()
    try:
        with open_recording(path) as rec:
            opened = tracemalloc.get_traced_memory()[0]
            peaks, held = [], []
            count = 0
            for f in rec.frames():
                assert f.index == count and f.rgb[0, 0, 0] == count % 256
                count += 1
                if count in (N_FRAMES // 10, N_FRAMES):
                    current, peak = tracemalloc.get_traced_memory()
                    peaks.append(peak - opened)
                    held.append(current - opened)
                    tracemalloc.reset_peak()
    finally:
        tracemalloc.stop()
    assert count == N_FRAMES
    # Holding every frame would take N * frame_bytes (13 MB) and the bag is 22 MB; what
    # streaming holds is a reorder buffer and one chunk of the file (1 MB) at a time.
    assert N_FRAMES * frame_bytes > 10e6 and size > 15e6
    assert max(peaks) < 6e6
    # What is held after the first 10 % of the frames does not grow over the other 90 %.
    assert held[1] < held[0] + 0.5e6
