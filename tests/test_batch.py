"""`omip-py batch` on a local Dask cluster: the results of `omip-py run`, a broken recording that
fails alone, summary.json/csv, resume, Ctrl-C, finding recordings and the missing extra."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import omip_py
from omip_py.batch import (
    BatchError,
    BatchTask,
    RunOptions,
    connect,
    find_recordings,
    run_recording,
)
from omip_py.cli import main
from omip_py.config import Config

SCENES = ("drawer", "door", "lid")
SMALL = ["--frames", "30", "--width", "160", "--height", "120"]
RUN_OPTIONS = ["--no-plots"]


def _quiet_main(argv: list[str]) -> tuple[int, str]:
    """``main(argv)``; returns the exit code and what it printed (stdout, then stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue() + err.getvalue()


def _same(a: Any, b: Any, where: str = "") -> None:
    """Assert two JSON documents are equal, floats to 1e-9 relative."""
    if isinstance(a, float) or isinstance(b, float):
        assert isinstance(a, (int, float)) and isinstance(b, (int, float)), where
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), f"{where}: {a} != {b}"
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{where}: keys differ"
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{where}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _result(folder: Path) -> dict[str, Any]:
    doc = json.loads((folder / "result.json").read_text())
    doc.pop("timing")  # wall time and frame rate differ from run to run
    return doc


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Three small rendered scenes and a bag cut after its first 3000 bytes."""
    root = tmp_path_factory.mktemp("recordings")
    paths = []
    for scene in SCENES:
        path = root / f"{scene}.bag"
        assert _quiet_main(["synth", scene, "--out", str(path), *SMALL])[0] == 0
        paths.append(path)
    broken = root / "broken.bag"
    broken.write_bytes(paths[0].read_bytes()[:3000])
    return [*paths, broken]


@pytest.fixture(scope="module")
def direct(recordings: list[Path],
           tmp_path_factory: pytest.TempPathFactory) -> dict[Path, tuple[int, str, Path]]:
    """`omip-py run` on each recording: exit code, what it printed on stderr, output folder."""
    root = tmp_path_factory.mktemp("direct")
    runs = {}
    for path in recordings:
        out = root / path.stem
        code, err = _quiet_main(["run", str(path), "--out", str(out), "--quiet", *RUN_OPTIONS])
        runs[path] = (code, err, out)
    return runs


@pytest.fixture(scope="module")
def cluster() -> Iterator[Any]:
    """A local Dask cluster of 2 worker processes of one thread each."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.ERROR) as c:
        yield c


@pytest.fixture(scope="module")
def batch(recordings: list[Path], cluster: Any,
          tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """`omip-py batch` over the four recordings on the cluster, and its summaries as written."""
    out = tmp_path_factory.mktemp("batch") / "out"
    code, printed = _quiet_main(["batch", *map(str, recordings), "--out", str(out),
                                 "--scheduler", cluster.scheduler_address, *RUN_OPTIONS])
    with open(out / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {"code": code, "printed": printed, "out": out, "csv": rows,
            "summary": json.loads((out / "summary.json").read_text())}


def test_each_result_is_that_of_run(recordings: list[Path], direct: dict, batch: dict) -> None:
    """Every good recording's folder holds what `omip-py run` writes for it."""
    for path in recordings[:3]:
        code, _, ref = direct[path]
        assert code == 0
        got = batch["out"] / path.stem
        assert sorted(p.name for p in got.iterdir()) == sorted(p.name for p in ref.iterdir())
        _same(_result(got), _result(ref), path.name)
        timeline = [json.loads(x) for x in (got / "timeline.jsonl").read_text().splitlines()]
        ref_timeline = [json.loads(x) for x in (ref / "timeline.jsonl").read_text().splitlines()]
        _same(timeline, ref_timeline, f"{path.name} timeline")
    assert any(j["in_tree"] for p in recordings[:3] for j in _result(direct[p][2])["joints"]), \
        "no scene found a joint: the summary's joint columns are not exercised"


def test_the_broken_recording_fails_alone_with_the_message_of_run(
        recordings: list[Path], direct: dict, batch: dict) -> None:
    broken = recordings[3]
    code, printed, _ = direct[broken]
    assert code == 2 and "broken.bag" in printed
    assert batch["code"] == 1, "some recording failed: exit code 1"
    summary = batch["summary"]
    assert summary["schema"] == "omip-py/batch/1" and summary["complete"] is True
    assert [r["input"] for r in summary["recordings"]] == [str(p) for p in recordings]
    statuses = {r["input"]: r["status"] for r in summary["recordings"]}
    assert statuses == {**{str(p): "ok" for p in recordings[:3]}, str(broken): "failed"}
    row = summary["recordings"][3]
    assert row["exit_code"] == 2 and row["message"] == printed.strip()
    assert row["message"] in batch["printed"], "the failure is reported at the end"


def test_summary_rows_hold_each_recording_and_its_tree_joints(
        recordings: list[Path], batch: dict) -> None:
    summary, rows = batch["summary"], batch["csv"]
    expected = 0
    for rec in summary["recordings"]:
        mine = [r for r in rows if r["input"] == rec["input"]]
        if rec["status"] == "ok":
            doc = json.loads((Path(rec["out"]) / "result.json").read_text())
            tree = [j for j in doc["joints"] if j["in_tree"]]
            assert rec["joints"] == tree and rec["frames_processed"] == doc["frames_processed"]
            assert rec["fps"] == doc["timing"]["fps"]
        else:
            tree = []
        assert len(mine) == max(1, len(tree))
        expected += len(mine)
        for line, joint in zip(mine, tree, strict=False):
            assert (int(line["parent"]), int(line["child"]), line["type"]) == \
                (joint["parent"], joint["child"], joint["type"])
            axis = [float(line[f"axis_{c}"]) for c in "xyz"]
            assert axis == pytest.approx(joint["axis"], abs=1e-9)
            assert float(line["value"]) == pytest.approx(joint["value"], abs=1e-9)
            assert [float(line["range_min"]), float(line["range_max"])] == \
                pytest.approx(joint["range"], abs=1e-9)
        assert {line["status"] for line in mine} == {rec["status"]}
        assert {int(line["exit_code"]) for line in mine} == {rec["exit_code"]}
    assert len(rows) == expected


def test_a_resumed_batch_does_no_work(recordings: list[Path], cluster: Any,
                                      batch: dict) -> None:
    """--resume skips the finished recordings (their files untouched) and retries the failed."""
    out = batch["out"]
    finished = [p for r in recordings[:3] for p in (out / r.stem).iterdir()]
    before = {p: p.stat().st_mtime_ns for p in finished}
    code, _ = _quiet_main(["batch", *map(str, recordings), "--out", str(out), "--resume",
                           "--scheduler", cluster.scheduler_address, *RUN_OPTIONS])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert [r["status"] for r in summary["recordings"]] == ["skipped"] * 3 + ["failed"]
    after = {p: p.stat().st_mtime_ns for p in finished}
    assert after == before, "no output file was rewritten"
    for old, new in zip(batch["summary"]["recordings"][:3], summary["recordings"][:3],
                        strict=True):
        assert new["joints"] == old["joints"]


def test_resume_reruns_a_recording_whose_settings_changed(
        recordings: list[Path], direct: dict, cluster: Any, tmp_path: Path) -> None:
    """A local cluster started by the command; then the API resumes on the test cluster: the
    same settings skip, other settings run again."""
    from distributed import Client

    lid = recordings[2]
    out = tmp_path / "out"
    code, _ = _quiet_main(["batch", str(lid), "--out", str(out), "--workers", "1",
                           "--max-frames", "10", *RUN_OPTIONS])
    assert code == 0
    assert _result(out / "lid")["frames_processed"] == 10
    with Client(cluster) as client:
        same = omip_py.run_batch([lid], out, Config(), client, resume=True,
                                 options=RunOptions(plots=False, max_frames=10))
        assert [r["status"] for r in same.rows] == ["skipped"] and same.exit_code == 0
        full = omip_py.run_batch([lid], out, Config(), client, resume=True,
                                 options=RunOptions(plots=False))
    assert [r["status"] for r in full.rows] == ["ok"]
    _same(_result(out / "lid"), _result(direct[lid][2]))


def test_ctrl_c_keeps_the_finished_results_and_exits_130(
        recordings: list[Path], cluster: Any, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    from omip_py.commands import batch as batch_command

    real_update = batch_command.ProgressLine.update

    def update(self, p):  # type: ignore[no-untyped-def]
        real_update(self, p)
        if p.finished >= 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(batch_command.ProgressLine, "update", update)
    out = tmp_path / "out"
    code, err = _quiet_main(["batch", *map(str, recordings), "--out", str(out),
                             "--scheduler", cluster.scheduler_address, *RUN_OPTIONS])
    assert code == 130 and "interrupted" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False
    assert len(summary["recordings"]) == 1
    done = summary["recordings"][0]
    assert sorted([done["input"], *summary["pending"]]) == sorted(map(str, recordings))


def test_a_task_never_raises(recordings: list[Path], tmp_path: Path) -> None:
    """A missing input fails with exit code 2 and the message of run; a defect (here a setting
    of the wrong type) with exit code 1, its exception and traceback."""
    missing = BatchTask(str(tmp_path / "gone.bag"), str(tmp_path / "gone"))
    row = run_recording(missing, Config(), RunOptions(plots=False))
    assert (row["status"], row["exit_code"]) == ("failed", 2)
    assert row["message"].startswith("omip-py run: error: ") and "gone.bag" in row["message"]
    task = BatchTask(str(recordings[2]), str(tmp_path / "lid"))
    row = run_recording(task, Config(), RunOptions(plots=False, max_frames="ten"))  # type: ignore[arg-type]
    assert (row["status"], row["exit_code"]) == ("failed", 1)
    assert "TypeError" in row["message"] and "Traceback" in row["traceback"]


def test_missing_dask_names_the_extra(recordings: list[Path], tmp_path: Path,
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` fails
    code, err = _quiet_main(["batch", str(recordings[0]), "--out", str(tmp_path / "out")])
    assert code == 2 and "omip-py[batch]" in err
    with pytest.raises(BatchError, match=r"omip-py\[batch\]"):
        omip_py.run_batch([recordings[0]], tmp_path / "out")


def test_bad_usage_exits_2(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    code, err = _quiet_main(["batch", str(empty), "--out", str(tmp_path / "out")])
    assert code == 2 and "no recordings found" in err and "empty" in err
    code, err = _quiet_main(["batch", str(empty), "--out", str(tmp_path / "out"),
                             "--workers", "0"])
    assert code == 2 and "--workers" in err
    code, err = _quiet_main(["batch", str(empty), "--out", str(tmp_path / "out"),
                             "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"])
    assert code == 2 and "--scheduler" in err
    with pytest.raises(BatchError, match="tcp://127.0.0.1:1"):
        connect("tcp://127.0.0.1:1", timeout_s=0.5)


def test_inputs_are_recordings_folders_and_lists(tmp_path: Path) -> None:
    """Folders are searched (not inside recordings or ground truth), lists are read, --glob
    narrows the search, and colliding names get a suffix."""
    root = tmp_path / "data"
    for name in ("kitchen/drawer.bag", "kitchen/door.mcap", "office/drawer.bag",
                 "kitchen/drawer.bag.truth/labels.bag", "notes/readme.md"):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_bytes(b"")
    ros2 = root / "office" / "lid_ros2"
    ros2.mkdir()
    (ros2 / "metadata.yaml").write_text("")
    (ros2 / "lid_ros2_0.mcap").write_bytes(b"")
    tum = root / "tum_seq"
    tum.mkdir()
    (tum / "rgb.txt").write_text("")
    (tum / "depth.txt").write_text("")
    listing = tmp_path / "list.txt"
    listing.write_text("# the lab's bags\ndata/office/drawer.bag\n\n/elsewhere/missing.bag\n")
    out = tmp_path / "out"

    found = find_recordings([root], out)
    assert [r.input for r in found] == [str(root / p) for p in (
        "kitchen/door.mcap", "kitchen/drawer.bag", "office/drawer.bag", "office/lid_ros2",
        "tum_seq")]
    assert [Path(r.out).name for r in found] == ["door", "drawer", "drawer-2", "lid_ros2",
                                                 "tum_seq"]
    assert all(Path(r.out).parent == out for r in found)
    assert [r.input for r in find_recordings([root], out, glob="kitchen/*")] == \
        [str(root / "kitchen/door.mcap"), str(root / "kitchen/drawer.bag")]
    assert [r.input for r in find_recordings([root], out, glob="*drawer*")] == \
        [str(root / "kitchen/drawer.bag"), str(root / "office/drawer.bag")]
    listed = find_recordings([listing, root / "office" / "drawer.bag"], out)
    assert [r.input for r in listed] == [str(tmp_path / "data/office/drawer.bag"),
                                         "/elsewhere/missing.bag"], "duplicates are dropped"


def test_batch_takes_every_option_of_run() -> None:
    """`[run options]` of the contract: each option of `omip-py run` reaches every recording."""
    import argparse

    from omip_py.commands import batch as batch_command
    from omip_py.commands import run as run_command

    def options(add: Any) -> set[str]:
        parser = argparse.ArgumentParser(add_help=False)
        add(parser)
        return {s for a in parser._actions for s in a.option_strings}

    run_only = options(run_command.add_arguments) - options(batch_command.add_arguments)
    assert run_only <= {"--print-config"}, f"omip-py batch lacks {sorted(run_only)}"
