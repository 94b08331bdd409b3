"""`omip-py run` end to end: the bundled sample, the output folder, bad input, interruption."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from omip_py.cli import main
from omip_py.evaluation import axis_error_deg
from omip_py.pipeline import sample_path
from omip_py.synth import load_truth

OUTPUTS = ("result.json", "timeline.jsonl", "features.csv", "model.urdf", "overlay.png",
           "joints.png")


@pytest.fixture(scope="module")
def sample_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """`omip-py run` with no input: the bundled sample, written to a fresh folder."""
    out = tmp_path_factory.mktemp("sample") / "out"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["run", "--out", str(out)])
    assert code == 0
    return out, buf.getvalue()


def test_sample_run_writes_every_output(sample_run: tuple[Path, str]) -> None:
    out, _ = sample_run
    for name in OUTPUTS:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not list(out.glob("*.tmp*")), "no temporary files are left behind"
    doc = json.loads((out / "result.json").read_text())
    assert doc["schema"] == "omip-py/result/1" and doc["frame"] == "camera0"
    assert doc["complete"] is True
    truth = load_truth(sample_path())
    assert doc["frames_processed"] == truth.n_frames
    timeline = [json.loads(line) for line in (out / "timeline.jsonl").read_text().splitlines()]
    assert len(timeline) == doc["frames_processed"]
    assert [t["frame"] for t in timeline] == sorted(t["frame"] for t in timeline)
    with open(out / "features.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows and set(rows[0]) == {"id", "u", "v", "x", "y", "z", "body"}
    body_ids = {b["id"] for b in doc["bodies"]}
    assert {int(r["body"]) for r in rows} <= body_ids | {-1}


def test_sample_run_finds_the_cabinet_joints(sample_run: tuple[Path, str]) -> None:
    """The sample's drawer and door: a prismatic and a revolute joint in the tree, on the true
    axes, and the summary printed says so."""
    out, printed = sample_run
    doc = json.loads((out / "result.json").read_text())
    truth = load_truth(sample_path())
    tree = [j for j in doc["joints"] if j["in_tree"]]
    assert sorted(j["type"] for j in tree) == ["prismatic", "revolute"], tree
    for jt in truth.joints:
        candidates = [j for j in tree if j["type"] == jt.type]
        assert candidates, f"no {jt.type} joint"
        err = min(axis_error_deg(np.array(j["axis"]), jt.axis) for j in candidates)
        assert err <= 2.0, f"{jt.type} axis off by {err:.2f} deg"
    assert "prismatic" in printed and "revolute" in printed


def test_sample_urdf_holds_the_estimated_joints(sample_run: tuple[Path, str]) -> None:
    yourdfpy = pytest.importorskip("yourdfpy")
    out, _ = sample_run
    doc = json.loads((out / "result.json").read_text())
    robot = yourdfpy.URDF.load(str(out / "model.urdf"), load_meshes=False,
                               build_scene_graph=False)
    urdf_types = sorted(j.type for j in robot.robot.joints)
    tree_types = sorted(j["type"] for j in doc["joints"] if j["in_tree"])
    assert urdf_types == tree_types


def test_missing_input_exits_2_naming_it(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nowhere.bag"
    assert main(["run", str(missing), "--out", str(tmp_path / "out")]) == 2
    assert "nowhere.bag" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_unreadable_input_exits_2_and_leaves_no_output_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "broken.bag"
    bad.write_bytes(b"not a bag at all")
    assert main(["run", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "broken.bag" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_unknown_setting_exits_2_naming_it(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[features]\nmax_featurez = 10\n")
    assert main(["run", "--config", str(cfg), "--out", str(tmp_path / "out")]) == 2
    assert "max_featurez" in capsys.readouterr().err


def test_printed_config_is_a_valid_config_file(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--print-config"]) == 0
    cfg = tmp_path / "defaults.toml"
    cfg.write_text(capsys.readouterr().out)
    from omip_py.config import Config, load_config

    assert load_config(cfg) == Config()


def test_ctrl_c_writes_partial_results_and_exits_130(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """An interrupt at frame 12: exit 130, and the outputs of the frames before it, marked
    incomplete."""
    from omip_py.commands import run as run_command

    real_frame = run_command.Progress.frame

    def frame(self, est):  # type: ignore[no-untyped-def]
        real_frame(self, est)
        if self.n == 12:
            raise KeyboardInterrupt

    monkeypatch.setattr(run_command.Progress, "frame", frame)
    out = tmp_path / "out"
    assert main(["run", "--out", str(out), "--no-plots"]) == 130
    doc = json.loads((out / "result.json").read_text())
    assert doc["complete"] is False and doc["frames_processed"] == 12
    assert any("interrupted" in w for w in doc["warnings"])
    assert len((out / "timeline.jsonl").read_text().splitlines()) == 12
    assert "interrupted" in capsys.readouterr().err


def test_truncated_sample_runs_on_its_readable_part(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    src = sample_path()
    bag = tmp_path / "cut.bag"
    data = src.read_bytes()
    bag.write_bytes(data[: len(data) // 5])
    shutil.copytree(src.with_name(src.name + ".truth"), tmp_path / "cut.bag.truth")
    out = tmp_path / "out"
    assert main(["run", str(bag), "--out", str(out), "--no-plots", "--no-refine"]) == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["complete"] is False
    assert 0 < doc["frames_processed"] < load_truth(src).n_frames
    assert any("truncated" in w for w in doc["warnings"])
    assert "truncated" in capsys.readouterr().err
