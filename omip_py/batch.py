"""Many recordings at once: ``run`` on each of them as one task of a Dask cluster.

``run_batch(paths, out_dir, config)`` finds the recordings, runs every one on a Dask cluster (a
local one of one process per core, or the caller's ``distributed.Client``), writes each into
``out_dir/<name>/`` exactly as ``omip-py run`` does, and keeps ``out_dir/summary.json`` and
``out_dir/summary.csv`` up to date as tasks finish. A broken recording fails its own task with the
message ``omip-py run`` would print; the others go on.

Workers read the recordings and write the outputs by path: every worker must see the same files
under the same paths (one machine, or shared storage such as NFS), and have omip-py installed.
Dask is an optional dependency: ``pip install 'omip-py[batch]'``.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import fnmatch
import hashlib
import io
import json
import os
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from omip_py.config import Config, config_to_dict
from omip_py.errors import OmipError

if TYPE_CHECKING:
    from distributed import Client

    from omip_py.estimator import CameraIntrinsics

__all__ = [
    "SUMMARY_SCHEMA",
    "BatchError",
    "BatchProgress",
    "BatchResult",
    "BatchTask",
    "RunOptions",
    "connect",
    "dask_setup",
    "find_recordings",
    "import_distributed",
    "is_recording",
    "run_batch",
    "run_recording",
    "summary_csv",
]

SUMMARY_SCHEMA = "omip-py/batch/1"
EXTRA_HINT = "pip install 'omip-py[batch]'"
_RECORDING_SUFFIXES = (".bag", ".mcap", ".db3")
_LIST_SUFFIXES = (".txt", ".list")
CSV_COLUMNS = (
    "input", "out", "status", "exit_code", "message", "frames_processed", "fps",
    "parent", "child", "type", "probability", "axis_x", "axis_y", "axis_z",
    "point_x", "point_y", "point_z", "value", "range_min", "range_max",
)


class BatchError(OmipError):
    """A batch cannot start: Dask is missing, the scheduler is unreachable, no recordings."""


@dataclass(frozen=True)
class RunOptions:
    """The settings of ``omip-py run`` other than the configuration, applied to every recording.

    Attributes:
        plots: write overlay.png and joints.png.
        video: write overlay.mp4.
        start, duration: skip the first ``start`` seconds, process ``duration`` seconds only.
        max_frames: process this many frames at most.
        rgb_topic, depth_topic, info_topic: topic overrides (bags).
        intrinsics: the camera, for recordings without CameraInfo.
    """

    plots: bool = True
    video: bool = False
    start: float | None = None
    duration: float | None = None
    max_frames: int | None = None
    rgb_topic: str | None = None
    depth_topic: str | None = None
    info_topic: str | None = None
    intrinsics: CameraIntrinsics | None = None


@dataclass(frozen=True)
class BatchTask:
    """One task of a batch: a recording and where its results go.

    Attributes:
        input: the recording's path as given (or as found in a folder or a list file).
        out: its output folder, ``<batch out>/<name>``.
    """

    input: str
    out: str


@dataclass(frozen=True)
class BatchProgress:
    """Where a batch is: counts of recordings and the throughput of this session.

    Attributes:
        total: recordings in the batch.
        ok, failed, skipped: finished recordings by status (skipped: done by an earlier batch).
        running: recordings submitted and not finished, at most the cluster's threads.
        elapsed_s: seconds since the tasks were submitted.
    """

    total: int
    ok: int
    failed: int
    skipped: int
    running: int
    elapsed_s: float

    @property
    def finished(self) -> int:
        """Recordings with a result (ok, failed or skipped)."""
        return self.ok + self.failed + self.skipped

    @property
    def per_minute(self) -> float:
        """Recordings run (ok or failed) per minute of this session."""
        return (self.ok + self.failed) * 60.0 / max(self.elapsed_s, 1e-9)


@dataclass
class BatchResult:
    """The outcome of a batch.

    Attributes:
        rows: one summary row per recording, in the order of the recordings (see summary.json).
        out_dir: the batch's output folder.
        wall_s: seconds from the start of the batch to its summary.
        counts: recordings by status (ok, failed, skipped).
    """

    rows: list[dict[str, Any]]
    out_dir: Path
    wall_s: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        """0 when every recording succeeded (or was skipped), 1 when at least one failed."""
        return 1 if any(r["status"] == "failed" for r in self.rows) else 0


# ---------------------------------------------------------------------------------------------
# Finding the recordings
# ---------------------------------------------------------------------------------------------
def find_recordings(inputs: Iterable[str | Path], out_dir: str | Path,
                    glob: str | None = None) -> list[BatchTask]:
    """The recordings named by ``inputs``, each with its output folder under ``out_dir``.

    Args:
        inputs: recordings (ROS1 ``.bag``, ROS2 bag folder, ``.mcap``, ``.db3``, TUM folder);
            folders, searched recursively for recordings (sorted; a recording folder is not
            searched inside); and text files (``.txt``, ``.list``) listing one path a line
            (``#`` comments; relative paths are relative to the list file's folder). A path
            that does not exist is kept: its task fails with the message of ``omip-py run``.
        out_dir: the batch's output folder.
        glob: narrows folder searches to recordings whose name or path relative to the searched
            folder matches this pattern (``fnmatch``: ``*drawer*``, ``kitchen/*.bag``).

    Returns:
        One BatchTask per distinct path, in the order found; output folders are named like the
        default output of ``omip-py run`` (the file name without its suffix), with ``-2``,
        ``-3`` appended when names collide.

    Raises:
        BatchError: a list file cannot be read.
    """
    paths: list[str] = []
    for item in inputs:
        paths.extend(_expand(str(item), glob))
    seen: set[str] = set()
    names: set[str] = set()
    recordings = []
    for p in paths:
        key = os.path.abspath(p)
        if key in seen:
            continue
        seen.add(key)
        name = _input_name(Path(p))
        unique, k = name, 1
        while unique in names:
            k += 1
            unique = f"{name}-{k}"
        names.add(unique)
        recordings.append(BatchTask(p, str(Path(out_dir) / unique)))
    return recordings


def _input_name(path: Path) -> str:
    from omip_py.commands.run import _input_name as run_input_name

    return run_input_name(path)


def is_recording(path: Path) -> bool:
    """True for a path ``omip-py run`` reads as a recording (by its name and layout)."""
    if path.is_dir():
        return ((path / "metadata.yaml").is_file() or (path / "associations.txt").is_file()
                or ((path / "rgb.txt").is_file() and (path / "depth.txt").is_file()))
    return path.suffix in _RECORDING_SUFFIXES


def _expand(item: str, glob: str | None) -> list[str]:
    path = Path(item)
    if path.is_file() and path.suffix in _LIST_SUFFIXES:
        return _read_list(path)
    if path.is_dir() and not is_recording(path):
        return [str(p) for p in _search(path, path, glob)]
    return [item]


def _read_list(path: Path) -> list[str]:
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise BatchError(f"{path}: cannot read the list of recordings: {err}") from err
    out = []
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if line:
            p = Path(line)
            out.append(str(p if p.is_absolute() else path.parent / p))
    return out


def _search(root: Path, folder: Path, glob: str | None) -> Iterator[Path]:
    try:
        entries = sorted(folder.iterdir())
    except OSError:
        return
    for entry in entries:
        if entry.name.startswith(".") or entry.name.endswith(".truth"):
            continue
        if is_recording(entry):
            rel = entry.relative_to(root).as_posix()
            if glob is None or fnmatch.fnmatch(rel, glob) or fnmatch.fnmatch(entry.name, glob):
                yield entry
        elif entry.is_dir():
            yield from _search(root, entry, glob)


# ---------------------------------------------------------------------------------------------
# One task
# ---------------------------------------------------------------------------------------------
def run_recording(recording: BatchTask, config: Config, options: RunOptions) -> dict[str, Any]:
    """Run one recording as ``omip-py run INPUT --out OUT`` does, on a worker.

    Never raises: a failure is a row with status ``failed``, the exit code of ``omip-py run``
    and the message it would print.

    Args:
        recording: the input and its output folder.
        config: the configuration.
        options: the other run settings.

    Returns:
        The recording's summary row (see ``summary.json``).
    """
    from omip_py.pipeline import run as run_pipeline

    t0 = time.perf_counter()
    out = Path(recording.out)
    try:
        run_pipeline(
            Path(recording.input), config, out_dir=out, plots=options.plots,
            video=options.video, start=options.start, duration=options.duration,
            max_frames=options.max_frames,
            rgb_topic=options.rgb_topic, depth_topic=options.depth_topic,
            info_topic=options.info_topic, intrinsics=options.intrinsics,
        )
    except OmipError as err:
        return _failed_row(recording, err.exit_code, f"omip-py run: error: {err}", t0)
    except KeyboardInterrupt:
        return _failed_row(recording, 130, "omip-py run: interrupted; partial results (marked "
                           f"incomplete) in {out}/", t0)
    except Exception as err:  # a defect: `omip-py run` would end with this traceback
        row = _failed_row(recording, 1, f"omip-py run: {type(err).__name__}: {err}", t0)
        row["traceback"] = traceback.format_exc()
        return row
    doc = json.loads((out / "result.json").read_text())
    row = _row_from_result(recording, "ok", doc)
    row["task_s"] = round(time.perf_counter() - t0, 3)
    return row


def _failed_row(recording: BatchTask, exit_code: int, message: str, t0: float) -> dict[str, Any]:
    return {
        "input": recording.input, "out": recording.out, "status": "failed",
        "exit_code": exit_code, "message": message, "frames_processed": 0, "fps": None,
        "joints": [], "complete": False, "warnings": [],
        "task_s": round(time.perf_counter() - t0, 3),
    }


def _row_from_result(recording: BatchTask, status: str, doc: dict[str, Any]) -> dict[str, Any]:
    warnings = list(doc.get("warnings") or [])
    return {
        "input": recording.input, "out": recording.out, "status": status, "exit_code": 0,
        "message": "; ".join(f"warning: {w}" for w in warnings),
        "frames_processed": doc.get("frames_processed", 0),
        "fps": (doc.get("timing") or {}).get("fps"),
        "joints": [j for j in doc.get("joints") or [] if j.get("in_tree")],
        "complete": bool(doc.get("complete")), "warnings": warnings,
    }


# ---------------------------------------------------------------------------------------------
# The batch
# ---------------------------------------------------------------------------------------------
def run_batch(
    paths: Sequence[str | Path],
    out_dir: str | Path,
    config: Config | None = None,
    client: Client | None = None,
    *,
    options: RunOptions | None = None,
    workers: int | None = None,
    resume: bool = False,
    glob: str | None = None,
    on_progress: Callable[[BatchProgress], None] | None = None,
) -> BatchResult:
    """Run every recording of ``paths`` on a Dask cluster; write their folders and the summary.

    Args:
        paths: recordings, folders to search and list files (see ``find_recordings``).
        out_dir: the batch's folder: ``<name>/`` per recording, ``summary.json``,
            ``summary.csv``.
        config: the configuration of every run (defaults when None).
        client: a ``distributed.Client`` to run on; None starts a local cluster of ``workers``
            processes of one thread each, closed at the end.
        options: the other run settings (defaults when None).
        workers: processes of the local cluster (default: the cores available).
        resume: skip recordings whose result.json is complete and was made with the same
            settings by an earlier batch into ``out_dir``.
        glob: narrows folder searches (see ``find_recordings``).
        on_progress: called at the start and after every finished recording.

    Returns:
        The rows of every recording. The summary is rewritten as each task finishes; a
        KeyboardInterrupt cancels what has not finished and is re-raised after the summary of
        the finished recordings is written (``"complete": false``).

    Raises:
        BatchError: Dask is not installed, no recording was found, ``workers`` < 1.
    """
    t_start = time.perf_counter()
    config = config or Config()
    options = options or RunOptions()
    out = Path(out_dir)
    recordings = find_recordings(paths, out, glob)
    if not recordings:
        raise BatchError(f"no recordings found in {', '.join(str(p) for p in paths)}"
                         + (f" matching --glob {glob!r}" if glob else ""))
    if workers is not None and workers < 1:
        raise BatchError(f"the number of workers must be at least 1, got {workers}")
    distributed = import_distributed()
    settings = _settings(config, options)
    digest = _digest(settings)
    previous = _previous_rows(out) if resume else {}
    out.mkdir(parents=True, exist_ok=True)

    rows: dict[int, dict[str, Any]] = {}
    todo: list[int] = []
    for i, rec in enumerate(recordings):
        doc = _finished_result(rec, previous.get(rec.input), settings, digest) if resume else None
        if doc is None:
            todo.append(i)
        else:
            row = _row_from_result(rec, "skipped", doc)
            row["message"] = "skipped (--resume): its result.json is complete, same settings"
            rows[i] = row
    summary = _Summary(out, recordings, settings, digest)
    counts = {"ok": 0, "failed": 0, "skipped": len(rows)}

    summary.write(rows, complete=not todo)
    if not todo:  # a resumed batch that is already done starts no cluster
        if on_progress:
            on_progress(BatchProgress(len(recordings), 0, 0, len(rows), 0, 0.0))
        return BatchResult([rows[i] for i in sorted(rows)], out,
                           time.perf_counter() - t_start, counts)
    with _cluster(distributed, client, workers) as cl:
        threads = sum(cl.nthreads().values())  # 0: a cluster whose workers have not come yet
        token = uuid.uuid4().hex[:8]
        futures = {
            cl.submit(run_recording, recordings[i], config, options, pure=False, retries=0,
                      key=f"omip-py-run-{Path(recordings[i].out).name}-{token}"): i
            for i in todo
        }
        t_submit = time.perf_counter()

        def progress() -> None:
            if on_progress:
                left = len(futures) - counts["ok"] - counts["failed"]
                on_progress(BatchProgress(len(recordings), counts["ok"], counts["failed"],
                                          counts["skipped"], min(left, threads),
                                          time.perf_counter() - t_submit))

        try:
            progress()
            for future in distributed.as_completed(list(futures)):
                i = futures[future]
                rows[i] = _task_row(future, recordings[i])
                rows[i]["settings_digest"] = digest
                counts[rows[i]["status"]] += 1
                summary.write(rows, complete=len(rows) == len(recordings))
                progress()
        except KeyboardInterrupt:
            pending = [f for f in futures if not f.done()]
            with contextlib.suppress(Exception):
                cl.cancel(pending)
            summary.write(rows, complete=False)
            raise
    return BatchResult([rows[i] for i in sorted(rows)], out, time.perf_counter() - t_start,
                       counts)


def import_distributed() -> Any:
    """The ``distributed`` module.

    Raises:
        BatchError: Dask is not installed, naming the extra that installs it.
    """
    try:
        import distributed
    except ImportError as err:
        raise BatchError(
            f"omip-py batch runs on Dask, which is not installed ({err}); install the batch "
            f"extra: {EXTRA_HINT}"
        ) from err
    return distributed


@contextlib.contextmanager
def _cluster(distributed: Any, client: Client | None, workers: int | None) -> Iterator[Client]:
    if client is not None:
        yield client
        return
    import logging

    import dask
    from dask.system import CPU_COUNT

    # Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536, which hands every freed
    # image buffer back to the system: runs took 1.3 to 1.7 times as long as in a plain process
    # (bench/batch.py). The thread limits it also sets are kept.
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
        cluster = distributed.LocalCluster(
            n_workers=workers or CPU_COUNT, threads_per_worker=1, processes=True,
            dashboard_address=":0", silence_logs=logging.ERROR, preload=[__name__],
        )
    try:
        with distributed.Client(cluster) as local:
            yield local
    finally:
        cluster.close()


def dask_setup(worker: Any) -> None:
    """Preload hook of the local cluster's workers (Dask calls it at their start).

    The worker processes are in the terminal's process group, so a Ctrl-C reaches them too; they
    ignore it, and the client cancels the tasks and closes the cluster.
    """
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def connect(address: str, timeout_s: float = 10.0) -> Client:
    """A client of the Dask scheduler at ``address`` (``tcp://host:8786``).

    Raises:
        BatchError: Dask is missing, or the scheduler does not answer within ``timeout_s``.
    """
    distributed = import_distributed()
    try:
        return distributed.Client(address, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as err:
        raise BatchError(f"cannot reach the Dask scheduler at {address}: {err}; start one with "
                         "`dask scheduler` (and `dask worker ADDRESS` on every machine) or "
                         "leave out --scheduler for a local cluster") from err


def _task_row(future: Any, recording: BatchTask) -> dict[str, Any]:
    try:
        return dict(future.result())
    except Exception as err:  # the task did not run to its end: a worker died or was lost
        row = _failed_row(recording, 1, f"omip-py batch: the task of {recording.input} did "
                          f"not finish ({type(err).__name__}: {err})", time.perf_counter())
        row["task_s"] = None
        return row


# ---------------------------------------------------------------------------------------------
# Resume
# ---------------------------------------------------------------------------------------------
def _settings(config: Config, options: RunOptions) -> dict[str, Any]:
    from omip_py import __version__
    from omip_py.output.result import to_jsonable

    return json.loads(json.dumps(to_jsonable({
        "version": __version__, "config": config_to_dict(config),
        "run": dataclasses.asdict(options),
    })))


def _digest(settings: dict[str, Any]) -> str:
    text = json.dumps(settings, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _previous_rows(out: Path) -> dict[str, dict[str, Any]]:
    try:
        doc = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(doc, dict) or doc.get("schema") != SUMMARY_SCHEMA:
        return {}
    return {r["input"]: r for r in doc.get("recordings", []) if isinstance(r, dict)
            and "input" in r}


def _finished_result(rec: BatchTask, previous: dict[str, Any] | None, settings: dict[str, Any],
                     digest: str) -> dict[str, Any] | None:
    """result.json of a recording an earlier batch finished with these settings, else None."""
    if (previous is None or previous.get("status") not in ("ok", "skipped")
            or previous.get("out") != rec.out or previous.get("settings_digest") != digest):
        return None
    try:
        doc = json.loads((Path(rec.out) / "result.json").read_text())
    except (OSError, ValueError):
        return None
    if (doc.get("complete") is not True or doc.get("input") != str(Path(rec.input))
            or doc.get("config") != settings["config"]
            or doc.get("version") != settings["version"]):
        return None
    return doc


# ---------------------------------------------------------------------------------------------
# summary.json and summary.csv
# ---------------------------------------------------------------------------------------------
class _Summary:
    """Writes summary.json and summary.csv (atomically) with the rows finished so far."""

    def __init__(self, out: Path, recordings: list[BatchTask], settings: dict[str, Any],
                 digest: str) -> None:
        self.out = out
        self.recordings = recordings
        self.settings = settings
        self.digest = digest

    def write(self, rows: dict[int, dict[str, Any]], complete: bool) -> None:
        from omip_py.output.result import write_json_atomic, write_text_atomic

        for row in rows.values():
            row.setdefault("settings_digest", self.digest)
        ordered = [rows[i] for i in sorted(rows)]
        write_json_atomic(self.out / "summary.json", {
            "schema": SUMMARY_SCHEMA,
            "complete": complete,
            "counts": {s: sum(r["status"] == s for r in ordered)
                       for s in ("ok", "failed", "skipped")},
            "pending": [r.input for i, r in enumerate(self.recordings) if i not in rows],
            "settings": self.settings,
            "recordings": ordered,
        })
        write_text_atomic(self.out / "summary.csv", summary_csv(ordered))


def summary_csv(rows: Sequence[dict[str, Any]]) -> str:
    """summary.csv: one line per recording and in-tree joint (one line for a recording without).

    Args:
        rows: summary rows (see ``summary.json``).

    Returns:
        The CSV text, with the header ``CSV_COLUMNS``.
    """
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in rows:
        head = [row["input"], row["out"], row["status"], row["exit_code"], row["message"],
                row["frames_processed"], _num(row["fps"])]
        for joint in row["joints"] or [None]:
            writer.writerow(head + _joint_cells(joint))
    return buf.getvalue()


def _joint_cells(joint: dict[str, Any] | None) -> list[Any]:
    if joint is None:
        return [""] * 13
    axis = joint.get("axis") or [None] * 3
    point = joint.get("point") or [None] * 3
    rng = joint.get("range") or [None] * 2
    prob = (joint.get("probabilities") or {}).get(joint["type"])
    return [joint["parent"], joint["child"], joint["type"], _num(prob), *map(_num, axis),
            *map(_num, point), _num(joint.get("value")), *map(_num, rng)]


def _num(value: Any) -> Any:
    return "" if value is None else value
