"""Level 3 on the real articulation logs (data/articulation_logs): drawers, doors, a dishwasher."""

from __future__ import annotations

import json

import pytest

from omip_py.cli import main
from omip_py.joint_logs import LOGS_DIR, evaluate_log, expected_type, list_logs

LOGS = list_logs()


def test_every_log_is_there():
    assert len(LOGS) == 32
    assert {expected_type(p) for p in LOGS} == {"prismatic", "revolute"}


@pytest.mark.parametrize("path", LOGS, ids=[str(p.relative_to(LOGS_DIR)) for p in LOGS])
def test_real_log_type_and_geometry(path):
    r = evaluate_log(path, refine=False)
    assert r.online == r.expected, f"{r.name}: {r.online}, true {r.expected}"
    # The type is right well before the end of the opening (drawer.txt has only 19 poses).
    assert r.frames_to_right is not None
    if r.n >= 100:
        assert r.frames_to_right < 0.9 * r.n
    if r.name == "door.txt":
        return  # 6-DoF door: no geometry to compare with (see the report of the joints bench)
    # Geometry against fits of the whole path: the circle's radius and swept angle within 10 %,
    # the axis within 5 deg of the circle's normal or of the line.
    assert r.axis_vs_fit_deg < 5.0
    if r.expected == "revolute":
        assert r.radius_m == pytest.approx(r.fit_radius_m, rel=0.1)
        assert r.swept_deg == pytest.approx(r.fit_swept_deg, rel=0.1)
    else:
        assert r.travel_m == pytest.approx(r.fit_travel_m, rel=0.1)
        assert r.line_rms_m < 0.015


@pytest.mark.parametrize("name", ["drawer/001.log", "drawer.txt"])
def test_joints_command_writes_the_result(name, tmp_path, capsys):
    path = LOGS_DIR / name
    assert main(["joints", str(path), "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "result.json").read_text())
    assert doc["frame"] == "track" and doc["complete"] is True
    assert [b["id"] for b in doc["bodies"]] == [0, 1]
    (joint,) = doc["joints"]
    assert (joint["parent"], joint["child"]) == (0, 1)
    assert joint["type"] == "prismatic"
    if name.endswith(".log"):
        assert doc["tree"]["edges"] == [[0, 1]]
    assert "online" in joint and len(joint["online"]["axis"]) == 3
    assert doc["track"]["positions_only"] is (path.suffix == ".log")
    assert "prismatic" in capsys.readouterr().out
