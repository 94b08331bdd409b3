"""Lens distortion: the three models of CameraInfo.D, round trips through project/backproject,
agreement with OpenCV's own projection, and how bags carry and report them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from omip_py.cli import main
from omip_py.estimator import CameraIntrinsics, Frame
from omip_py.io import open_recording, write_recording
from omip_py.io.camera_model import DistortedIntrinsics, with_distortion

PINHOLE = CameraIntrinsics(520.0, 515.0, 321.0, 238.5, 640, 480)
LENSES = {
    "plumb_bob": [-0.28, 0.09, 0.0012, -0.0008, -0.012],
    "rational_polynomial": [0.45, -0.02, 0.0009, 0.0004, 0.05, 0.78, 0.05, 0.01],
    "equidistant": [-0.02, 0.004, -0.003, 0.0005],
}


def pixels(n: int = 2000) -> np.ndarray:
    return np.random.default_rng(4).uniform([0, 0], [639, 479], (n, 2))


@pytest.mark.parametrize("model", list(LENSES))
def test_backproject_then_project_returns_the_pixel(model: str) -> None:
    lens = with_distortion(PINHOLE, model, LENSES[model])
    assert isinstance(lens, DistortedIntrinsics)
    uv = pixels()
    z = np.random.default_rng(5).uniform(0.5, 4.0, len(uv))
    points = lens.backproject(uv, z)
    np.testing.assert_allclose(points[:, 2], z)
    np.testing.assert_allclose(lens.project(points), uv, atol=1e-4)


@pytest.mark.parametrize("model", list(LENSES))
def test_projection_agrees_with_opencv(model: str) -> None:
    import cv2

    lens = with_distortion(PINHOLE, model, LENSES[model])
    points = lens.backproject(pixels(500), np.full(500, 2.0))
    D = np.asarray(LENSES[model])
    if model == "equidistant":
        want, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                            PINHOLE.K, D)
    else:
        want, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), PINHOLE.K, D)
    np.testing.assert_allclose(lens.project(points), want.reshape(-1, 2), atol=1e-6)


def test_distortion_moves_the_corners_not_the_centre() -> None:
    lens = with_distortion(PINHOLE, "plumb_bob", LENSES["plumb_bob"])
    centre = np.array([[PINHOLE.cx, PINHOLE.cy]])
    corner = np.array([[0.0, 0.0]])
    np.testing.assert_allclose(lens.backproject(centre, [1.0]), PINHOLE.backproject(centre, [1.0]),
                               atol=1e-9)
    shift = np.abs(lens.backproject(corner, [1.0]) - PINHOLE.backproject(corner, [1.0]))
    assert shift.max() > 0.05  # barrel distortion: the corner ray is well outside the pinhole's


def test_zero_coefficients_are_the_pinhole() -> None:
    assert type(with_distortion(PINHOLE, "plumb_bob", [0, 0, 0, 0, 0])) is CameraIntrinsics


def test_scaled_keeps_the_lens() -> None:
    lens = with_distortion(PINHOLE, "equidistant", LENSES["equidistant"])
    half = lens.scaled(320, 240)
    assert isinstance(half, DistortedIntrinsics) and half.coeffs == lens.coeffs
    uv = pixels(50)
    p = lens.backproject(uv, np.ones(50))
    np.testing.assert_allclose(half.project(p), (uv + 0.5) / 2 - 0.5, atol=1e-6)


def _frames(intrinsics: CameraIntrinsics, n: int = 3) -> list[Frame]:
    rng = np.random.default_rng(0)
    return [Frame(k, 1.0 + k / 30, rng.integers(0, 255, (480, 640, 3), np.uint8),
                  np.full((480, 640), 1.5, np.float32), intrinsics) for k in range(n)]


@pytest.mark.parametrize("model", list(LENSES))
def test_camera_info_carries_the_lens_through_a_bag(tmp_path: Path, model: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    lens = with_distortion(PINHOLE, model, LENSES[model])
    path = tmp_path / f"{model}.bag"
    write_recording(path, _frames(lens), "ros1")
    with open_recording(path) as rec:
        assert rec.intrinsics == lens
        frame = next(iter(rec.frames()))
    assert frame.intrinsics == lens
    assert main(["info", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["distortion"].startswith(model)
    assert main(["info", str(path)]) == 0
    assert f"distortion: {model}" in capsys.readouterr().out


def test_unsupported_distortion_model_exits_2(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    from dataclasses import replace

    lens = with_distortion(PINHOLE, "plumb_bob", LENSES["plumb_bob"])
    path = tmp_path / "odd.bag"
    write_recording(path, [replace(f, intrinsics=replace(lens, model="thin_prism"))
                           for f in _frames(lens)], "ros1")
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "thin_prism" in err and "plumb_bob" in err and "Traceback" not in err
