"""Scene folders in the gt.json / labels.npz layout and the scoring of a run against them.

The folders are made here from a small synthetic render, and the run outputs by hand, so that
every score is known exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from omip_py.cli import main
from omip_py.errors import InputError
from omip_py.external_scenes import find_scene_folders, load_scene, score_run, write_scene_folder
from omip_py.synth import load_truth

TINY = ["--frames", "12", "--width", "64", "--height", "48"]


@pytest.fixture(scope="module")
def door_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("scenes")
    rec = root / "renders" / "door.bag"
    rec.parent.mkdir()
    assert main(["synth", "door", "--out", str(rec), "--noise", "none", *TINY]) == 0
    return write_scene_folder(rec, root / "suite" / "door")


def test_scene_folder_holds_the_synthetic_truth(door_folder: Path) -> None:
    scene = load_scene(door_folder)
    truth = load_truth(scene.recording.resolve())
    assert scene.part_names == ("static", "door")
    assert list(scene.label_frames) == [0, 10, 11]
    assert scene.labels.shape == (3, 48, 64) and scene.labels.dtype == np.uint8
    (j,) = scene.joints
    t = truth.joint_of("door")
    assert (j.parent, j.child, j.type, j.onset) == (0, 1, "revolute", t.onset)
    np.testing.assert_allclose(j.axis, t.axis, atol=1e-12)
    np.testing.assert_allclose(j.values, t.values, atol=1e-12)
    assert find_scene_folders(door_folder.parent) == [door_folder]
    with pytest.raises(InputError, match="no scene folder"):
        find_scene_folders(door_folder.parent.parent / "renders")


def _rotate(v: np.ndarray, about: np.ndarray, deg: float) -> np.ndarray:
    about = about / np.linalg.norm(about)
    a = np.radians(deg)
    return (v * np.cos(a) + np.cross(about, v) * np.sin(a)
            + about * (about @ v) * (1 - np.cos(a)))


def _fake_run(out: Path, scene, *, tilt_deg=0.0, shift_m=0.0, value_off=0.0, free_share=0.0,
              right_from: int | None = None) -> None:
    """An output folder as `omip-py run` writes it, built from the truth with known errors."""
    out.mkdir(parents=True, exist_ok=True)
    j = scene.joints[0]
    other = np.cross(j.axis, [1.0, 0.0, 0.0])
    other /= np.linalg.norm(other)
    axis = _rotate(j.axis, other, tilt_deg)
    point = j.point + shift_m * other
    value = float(j.values[-1] - j.values[0]) + value_off
    joint = {"parent": 0, "child": 1, "type": j.type, "axis": axis.tolist(),
             "point": point.tolist(), "value": value, "in_tree": True,
             "probabilities": {j.type: 0.9, "rigid": 0.1},
             "online": {"axis": axis.tolist(), "point": point.tolist(), "value": value}}
    labels = scene.labels[-1]
    rows = ["id,u,v,x,y,z,body"]
    fid = 0
    door_ids = []
    for v in range(1, labels.shape[0], 2):
        for u in range(1, labels.shape[1], 2):
            lab = int(labels[v, u])
            if lab > 1:
                continue
            if lab == 1:
                door_ids.append(fid)
            rows.append(f"{fid},{u:.2f},{v:.2f},0,0,1,{lab}")
            fid += 1
    n_free = int(round(free_share * len(door_ids)))
    free = set(door_ids[:n_free])
    rows = [r if i == 0 or (i - 1) not in free else r.rsplit(",", 1)[0] + ",-1"
            for i, r in enumerate(rows)]
    (out / "features.csv").write_text("\n".join(rows) + "\n")
    n = len(j.values)
    right_from = j.onset if right_from is None else right_from
    lines = []
    for k in range(n):
        wrong = dict(joint, type="rigid") if k < right_from else joint
        lines.append(json.dumps({"frame": k, "joints": [wrong]}))
    (out / "timeline.jsonl").write_text("\n".join(lines) + "\n")
    (out / "result.json").write_text(json.dumps({
        "frames_processed": n, "joints": [joint], "timing": {"fps": 20.0},
        "bodies": [{"id": 0, "static": True}, {"id": 1, "static": False}]}))
    return len(door_ids), n_free


def test_a_run_that_is_the_truth_scores_perfectly(door_folder: Path, tmp_path: Path) -> None:
    scene = load_scene(door_folder)
    _fake_run(tmp_path, scene)
    report = score_run(scene, tmp_path)
    (j,) = report.joints
    assert j.found and j.in_tree and j.est_type == "revolute"
    assert j.axis_err_deg == pytest.approx(0.0, abs=1e-5)
    assert j.axis_pos_err_mm == pytest.approx(0.0, abs=1e-6)
    assert j.value_err == pytest.approx(0.0, abs=1e-9)
    assert j.latency_frames == 0
    assert report.f_measure == pytest.approx(1.0)
    assert report.passed


def test_errors_and_free_features_are_scored_as_documented(door_folder: Path,
                                                           tmp_path: Path) -> None:
    scene = load_scene(door_folder)
    onset = scene.joints[0].onset
    n_door, n_free = _fake_run(tmp_path, scene, tilt_deg=3.0, shift_m=0.005, value_off=0.02,
                               free_share=0.25, right_from=onset + 7)
    report = score_run(scene, tmp_path)
    (j,) = report.joints
    assert j.axis_err_deg == pytest.approx(3.0, abs=1e-4)
    assert j.axis_err_online_deg == pytest.approx(3.0, abs=1e-4)
    # The hinge point lies 5 mm off the estimated line, which is tilted about that offset's
    # direction through the shifted point: the distance stays 5 mm.
    assert j.axis_pos_err_mm == pytest.approx(5.0, abs=1e-3)
    assert j.value_err == pytest.approx(0.02, abs=1e-9)
    assert j.latency_frames == 7
    # Free features on the door are misses: recall (n_door - n_free) / n_door, precision 1.
    recall = (n_door - n_free) / n_door
    assert report.f_per_part["door"] == pytest.approx(2 * recall / (1 + recall))
    assert report.f_per_part["static"] == pytest.approx(1.0)
    assert report.f_measure == pytest.approx((1.0 + 2 * recall / (1 + recall)) / 2)
    assert not report.passed  # 3 degrees off


def test_a_joint_of_the_wrong_type_is_not_found(door_folder: Path, tmp_path: Path) -> None:
    scene = load_scene(door_folder)
    _fake_run(tmp_path, scene)
    result = json.loads((tmp_path / "result.json").read_text())
    result["joints"][0]["type"] = "prismatic"
    (tmp_path / "result.json").write_text(json.dumps(result))
    (j,) = score_run(scene, tmp_path).joints
    assert not j.found and j.est_type == "prismatic" and j.axis_err_deg is None


def test_bench_external_runs_and_scores_every_folder(door_folder: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str],
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    # One-thread BLAS already: the command does not re-execute itself.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "1")
    assert main(["bench", "--no-named", "--external", str(door_folder.parent),
                 "--keep", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "door" in printed and "of 1 scenes meet the bar" in printed
    assert (tmp_path / "external" / "door" / "features.csv").is_file()
