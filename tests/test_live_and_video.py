"""``omip-py live`` with a fake camera that plays a recording, its error without a camera, and
``run --video``: overlay.mp4's frames, size and rate."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from omip_py.cli import main
from omip_py.io import open_recording, write_recording
from omip_py.io.live import RecordingSensor
from omip_py.live import run_live
from omip_py.pipeline import run
from omip_py.synth import SynthOptions, render_scene

FRAMES = 12


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("live") / "drawer.bag"
    options = SynthOptions(frames=FRAMES, seed=2, width=320, height=240, fx=262.5, fy=262.5)
    write_recording(path, (f for f, _ in render_scene("drawer", options)), "ros1")
    return path


def test_live_loop_on_a_fake_camera_is_the_run_of_its_recording(recording: Path,
                                                                tmp_path: Path) -> None:
    with open_recording(recording) as rec:
        sensor = RecordingSensor(rec)
        live = run_live(sensor, out_dir=tmp_path / "live")
    assert sensor.started and sensor.stopped
    offline = run(recording)
    assert live.frames_processed == offline.frames_processed == FRAMES
    assert [len(b.feature_ids) for b in live.bodies] == [len(b.feature_ids)
                                                        for b in offline.bodies]
    live_doc = json.loads((tmp_path / "live" / "result.json").read_text())
    assert live_doc["complete"] and live_doc["frames_processed"] == FRAMES
    assert live_doc["input"].startswith("recording ")


class _InterruptedCamera(RecordingSensor):
    """Ctrl-C arrives while the camera waits for its fifth frame."""

    def read(self):  # type: ignore[no-untyped-def]
        if self._count == 4:
            raise KeyboardInterrupt
        self._count += 1
        return super().read()

    def start(self) -> None:
        self._count = 0
        super().start()


def test_ctrl_c_ends_a_live_run_with_its_outputs(recording: Path, tmp_path: Path) -> None:
    with open_recording(recording) as rec:
        sensor = _InterruptedCamera(rec)
        result = run_live(sensor, out_dir=tmp_path / "out")
    assert sensor.stopped and result.frames_processed == 4 and result.complete
    doc = json.loads((tmp_path / "out" / "result.json").read_text())
    assert doc["frames_processed"] == 4
    assert len((tmp_path / "out" / "timeline.jsonl").read_text().splitlines()) == 4


def test_live_command_with_a_camera(recording: Path, tmp_path: Path,
                                    monkeypatch: pytest.MonkeyPatch,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    import omip_py.io.live as live_io

    opened = []

    def fake_open(device: str | None) -> RecordingSensor:
        opened.append(device)
        rec = open_recording(recording)
        return RecordingSensor(rec)

    monkeypatch.setattr(live_io, "open_sensor", fake_open)
    out = tmp_path / "cli"
    assert main(["live", "--device", "123", "--out", str(out), "--max-frames", "5",
                 "--static-camera"]) == 0
    assert opened == ["123"]
    doc = json.loads((out / "result.json").read_text())
    assert doc["frames_processed"] == 5 and doc["config"]["pipeline"]["static_camera"]
    assert "5 frames" in capsys.readouterr().out


def test_live_without_a_camera_exits_2_naming_what_is_missing(
        capsys: pytest.CaptureFixture[str]) -> None:
    from omip_py.errors import InputError
    from omip_py.io.live import open_sensor

    try:
        open_sensor().stop()
    except InputError:
        pass
    else:
        pytest.skip("a RealSense camera is connected here")
    assert main(["live", "--max-frames", "1"]) == 2
    err = capsys.readouterr().err
    assert "RealSense" in err and ("no RealSense camera" in err or "pyrealsense2" in err)
    assert "Traceback" not in err
    assert main(["live", "--start", "3"]) == 2
    assert "--start" in capsys.readouterr().err


def test_video_has_every_frame_at_the_recording_size_and_rate(recording: Path,
                                                               tmp_path: Path) -> None:
    import cv2

    out = tmp_path / "video"
    assert main(["run", str(recording), "--out", str(out), "--video", "--quiet"]) == 0
    video = out / "overlay.mp4"
    assert video.is_file() and not list(out.glob(".overlay*"))
    cap = cv2.VideoCapture(str(video))
    assert cap.isOpened()
    assert (cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (320, 240)
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(30.0, rel=0.05)
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    cap.release()
    assert len(frames) == FRAMES
    with open_recording(recording) as rec:
        raw = list(rec.frames())[-1].rgb.astype(float)
    last = frames[-1].astype(float)
    # The tree panel darkens the bottom-right corner; features are drawn over the image.
    assert last[-100:, -100:].mean() < 0.6 * raw[-100:, -100:].mean()
    features = np.loadtxt(out / "features.csv", delimiter=",", skiprows=1)
    u, v = features[:, 1].round().astype(int), features[:, 2].round().astype(int)
    inside = (u < 200) | (v < 130)  # away from the panel
    drawn = np.abs(last[v[inside], u[inside]] - raw[v[inside], u[inside]]).sum(axis=1)
    assert np.median(drawn) > 30

