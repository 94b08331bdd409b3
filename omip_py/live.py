"""The live loop: frames from a camera through the ``Tracker`` until Ctrl-C (or a frame or time
limit), then the result and the output folder as ``omip-py run`` writes them.

Ctrl-C is how a live run ends: it stops the camera and finishes normally (refinement, outputs,
``"complete": true``). A second Ctrl-C while finishing aborts.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from omip_py.config import Config

if TYPE_CHECKING:
    from omip_py.io.live import Sensor
    from omip_py.pipeline import FrameEstimate, Result

__all__ = ["run_live"]


def run_live(sensor: Sensor, config: Config | None = None, *, out_dir: str | Path | None = None,
             plots: bool = True, video: bool = False, refine: bool | None = None,
             max_frames: int | None = None, duration: float | None = None,
             on_frame: Callable[[FrameEstimate], None] | None = None) -> Result:
    """Track a live camera until Ctrl-C, the end of its stream, ``max_frames`` or ``duration``.

    Args:
        sensor: the camera (``omip_py.io.live.open_sensor``), started and stopped here.
        config: the configuration (defaults when None).
        out_dir: where to write the outputs of ``omip-py run`` (none when None).
        plots, video: write overlay.png/joints.png, overlay.mp4.
        refine: batch-refine the tree joints (default: ``config.joints.refine``).
        max_frames: stop after this many frames.
        duration: stop after this many seconds of wall-clock time.
        on_frame: called with every frame's estimate.

    Returns:
        The final Result.

    Raises:
        InputError: the camera could not be started.
    """
    from omip_py.output.writer import OutputWriter
    from omip_py.pipeline import Tracker

    config = config or Config()
    tracker = Tracker(config)
    warnings: list[str] = []
    t_start = time.perf_counter()
    writer: OutputWriter | None = None
    sensor.start()
    try:
        # The output folder is made once the camera has started: a missing camera leaves nothing.
        writer = OutputWriter(out_dir, plots=plots, video=video) if out_dir is not None else None
        while max_frames is None or tracker.frames_processed < max_frames:
            if duration is not None and time.perf_counter() - t_start >= duration:
                break
            frame = sensor.read()
            if frame is None:
                warnings.append(f"{sensor.name}: the stream ended")
                break
            est = tracker.step(frame)
            if writer:
                writer.add_frame(est, frame)
            if on_frame:
                on_frame(est)
    except KeyboardInterrupt:
        pass
    finally:
        sensor.stop()
    result = tracker.finish(refine=refine, input_path=sensor.name, complete=True,
                            wall_s=time.perf_counter() - t_start, warnings=warnings)
    if writer:
        writer.finish(result, tracker)
    return result
