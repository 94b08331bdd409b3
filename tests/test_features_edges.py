"""Level 1 beside depth edges: a part that leaves its carcass keeps the features of its border."""

from __future__ import annotations

import numpy as np
import pytest
from test_features import Track, _distance_to_box
from test_features_planes import Planes

from omip_py.config import FeaturesConfig
from omip_py.levels.features_edges import own_surface_lk


def _drawer(noise: float = 1.0) -> Planes:
    # A front flush with its carcass (no depth edge) that is pulled out towards the camera from
    # frame 2, 2 cm a frame: a depth edge opens along its border at frame 4 (the edge threshold
    # is 4 cm at 1.5 m). From frame 5 it also slides 0.5 px a frame in the image.
    return Planes(
        z_bg=1.5, z_fg=1.5,
        fg_depth=lambda k: 1.5 - 0.02 * max(0, k - 2),
        fg_shift=lambda k: (0.5 * max(0, k - 5), 0.0),
        noise=noise,
    )


def _border_features(edge_tracking: bool, frames: int = 12):
    # many features, so that the border's band (the depth-edge dilation) holds dozens
    config = FeaturesConfig(max_features=1200, edge_tracking=edge_tracking)
    planes = _drawer()
    run = Track(planes, config)
    first = run.step(0)
    near = _distance_to_box(first.pixels, planes.fg_rect) <= config.depth_edge_dilate_px
    ids = {int(i): lab for i, lab in zip(first.ids[near], planes.labels(0)[
        np.rint(first.pixels[near, 1]).astype(int), np.rint(first.pixels[near, 0]).astype(int)],
        strict=True)}
    for k in range(1, frames):
        fs = run.step(k)
    err, part, now = run.errors(fs, frames - 1)
    alive = np.array([int(i) in ids for i in fs.ids])
    return planes, ids, fs, err[alive], part[alive], now[alive]


def test_a_front_leaving_its_carcass_keeps_the_features_of_its_border():
    planes, ids, fs, err, part, now = _border_features(True)
    on_front = sum(1 for lab in ids.values() if lab == 1)
    assert on_front >= 20  # the border really held features before the edge opened
    kept_front = int(np.sum(part == 1))
    assert kept_front >= 0.6 * on_front, f"{kept_front} of {on_front} border features kept"
    # kept features follow their own surface: none dragged by the other side
    assert np.all(part == now)
    # (a feature dragged by the static side would lag 0.5 px a frame: 3 px by the last frame)
    assert np.percentile(err, 90) < 0.1 and err.max() < 0.2


def test_without_own_surface_tracking_the_border_features_are_dropped():
    planes, ids, fs, err, part, now = _border_features(False)
    on_front = sum(1 for lab in ids.values() if lab == 1)
    assert int(np.sum(part == 1)) <= 0.2 * on_front


@pytest.mark.parametrize("shift", [(0.7, 0.0), (-0.4, 0.9)])
def test_own_surface_lk_ignores_the_far_side_of_the_window(shift):
    # A textured front over a differently moving, textured background: the window of a feature
    # 3 px inside the front's border has 4 of its 15 columns on the background. Over the own
    # pixels only, the shift is found to a few hundredths of a pixel.
    planes = Planes(fg_shift=lambda k: shift if k else (0.0, 0.0),
                    bg_shift=lambda k: (-1.5, 1.0) if k else (0.0, 0.0))
    f0, f1 = planes.frame(0), planes.frame(1)
    x0, y0, x1, y1 = planes.fg_rect
    start = np.array([[x0 + 3.0, 240.0], [x1 - 4.0, 200.0], [300.0, y0 + 3.0]])
    z0 = np.full(3, planes.z_fg)
    res = own_surface_lk(
        f0.rgb[..., 0], f1.rgb[..., 0], f0.depth, start, start.copy(), z0, f1.depth, z0,
        half_window=7,
        edge_abs_m=0.02, edge_scale=9e-3, noise_sigma=1.0, max_residual=10.0,
        min_own_share=0.4, min_texture=4.0)
    assert res.ok.all()
    np.testing.assert_allclose(res.own_share, 11 / 15)
    np.testing.assert_allclose(res.pixels, start + np.array(shift), atol=0.05)
