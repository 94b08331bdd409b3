"""The scenes that do not flatter: the random family, the random look, the camera sweep and the
arm that crosses the view."""

from __future__ import annotations

import re

import numpy as np
import pytest

from omip_py.synth import OCCLUDER_LABEL, SynthOptions, scene_truth
from omip_py.synth.render import TEXTURE_KINDS, TILE, Renderer
from omip_py.synth.scenes import RANDOM_KINDS, get_scene

SMALL = {"width": 160, "height": 120, "fx": 131.25, "fy": 131.25}


def _drawn(seed: int) -> tuple[str, float, float]:
    """Kind, image share and distance a random scene says it has drawn."""
    m = re.match(r"seed \d+: (.+), (\d+) % of the image, ([\d.]+) m away",
                 get_scene("random", seed).description)
    assert m is not None
    return m.group(1), float(m.group(2)) / 100, float(m.group(3))


def test_random_family_draws_every_kind_size_and_distance():
    drawn = [_drawn(s) for s in range(40)]
    assert {k for k, _, _ in drawn} == set(RANDOM_KINDS)
    shares = np.array([a for _, a, _ in drawn])
    distances = np.array([d for _, _, d in drawn])
    assert shares.min() >= 0.03 - 0.005 and shares.max() <= 0.20 + 0.005
    assert shares.max() - shares.min() > 0.1
    assert distances.min() >= 0.8 and distances.max() <= 3.0
    assert distances.max() - distances.min() > 1.2
    # A family member is a function of its seed.
    assert get_scene("random", 5) == get_scene("random", 5)
    assert get_scene("random", 5) != get_scene("random", 6)


@pytest.mark.parametrize("seed", range(6))
def test_random_scene_shows_its_part_at_the_drawn_size_and_moves_it_as_the_truth_says(seed):
    kind, share, distance = _drawn(seed)
    opts = SynthOptions(frames=40, seed=seed, noise="none", **SMALL)
    r = Renderer(get_scene("random", seed), opts)
    truth = r.truth()
    frame, ft = r.render(0)
    seen = (ft.labels == 1).mean()
    # Square on, the front covers the drawn share; a slanted view shows less of it.
    assert 0.3 * share <= seen <= 1.2 * share, (kind, share, seen)
    centre = truth.centers[1]
    assert abs(np.linalg.norm(centre) - distance) < 0.35 * distance
    # The labelled pixels of the moving part at the last frame, carried back by the true
    # motion, lie on the part's boxes at rest.
    last, ft_last = r.render(39)
    v, u = np.nonzero((ft_last.labels == 1) & np.isfinite(last.depth))
    assert len(u) > 20
    X = last.intrinsics.backproject(np.stack([u, v], 1), last.depth[v, u])
    T = r.motion.T_w_c0 @ np.linalg.inv(truth.T_c0_part[1, 39])
    Xw = X @ T[:3, :3].T + T[:3, 3]
    boxes = get_scene("random", seed).parts[1].boxes
    q = np.stack([np.abs(Xw - b.center) - b.half for b in boxes])
    dist = np.min(np.linalg.norm(np.maximum(q, 0.0), axis=2), axis=0)
    assert np.median(dist) < 1e-3 and np.quantile(dist, 0.95) < 5e-3
    j = truth.joint_of(1)
    assert j.values[-1] > 0 and 0 < j.onset < 40


def test_random_look_draws_moving_and_static_surfaces_from_one_distribution():
    """No texture advantage: over seeds, the moving parts wear every kind of texture, as the
    static scene does, and their contrast is no stronger on average."""
    kinds = {0: set(), 1: set()}
    gain = {0: [], 1: []}
    for seed in range(12):
        r = Renderer(get_scene("random", seed), SynthOptions(frames=2, seed=seed, **SMALL))
        assert r.appearance == "random"
        for part in (0, 1):
            tris = np.nonzero(r.tri_owner == part)[0]
            kinds[part] |= set((r._tri_row[tris] // TILE).astype(int).tolist())
            gain[part].append(float(np.mean(r._tri_colour[tris, 3:6])))
    assert kinds[0] == kinds[1] == set(range(len(TEXTURE_KINDS)))
    assert np.mean(gain[1]) < 1.3 * np.mean(gain[0])


def test_even_look_gives_moving_parts_the_carcass_pattern_and_classic_is_unchanged():
    opts = SynthOptions(frames=2, **SMALL)
    classic = Renderer(get_scene("drawer"), opts)
    even = Renderer(get_scene("drawer"), SynthOptions(frames=2, appearance="even", **SMALL))
    moving = classic.tri_owner == 1
    # Classic: the moving part's texels are larger (a coarser pattern) and its contrast stronger.
    span = lambda r, m: np.abs(r._tri_tex[2:6, :-1][:, m]).max()  # noqa: E731
    assert span(classic, moving) < span(even, moving)
    assert np.mean(classic._tri_colour[:-1][moving, 3:6]) > np.mean(
        even._tri_colour[:-1][moving, 3:6])
    a, _ = classic.render(1)
    b, _ = Renderer(get_scene("drawer"), opts).render(1)
    assert a.rgb.tobytes() == b.rgb.tobytes()


def test_camera_sweep_moves_15_cm_and_turns_10_degrees():
    truth = scene_truth("door", SynthOptions(frames=90, camera="sweep", seed=3))
    T = truth.T_c0_ck
    assert np.allclose(T[0], np.eye(4), atol=1e-12)
    turn = np.degrees(np.arccos(np.clip((np.trace(T[-1, :3, :3]) - 1) / 2, -1, 1)))
    assert abs(np.linalg.norm(T[-1, :3, 3]) - 0.15) < 0.01
    assert abs(turn - 10.0) < 0.5
    steps = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 0.01  # smooth: under 1 cm a frame


def test_crossing_arm_passes_in_front_of_the_door_while_it_opens():
    opts = SynthOptions(frames=100, noise="none", **SMALL)
    r = Renderer(get_scene("crossing"), opts)
    shares = []
    for k in range(0, 100, 2):
        _, ft = r.render(k)
        shares.append((ft.labels == OCCLUDER_LABEL).mean())
    shares = np.array(shares)
    assert shares[:10].max() == 0 and shares[-20:].max() == 0
    assert shares.max() > 0.05
    door = r.truth().joint_of("door")
    seen = np.nonzero(shares > 0)[0] * 2
    # The arm is in view while the door is swinging.
    assert np.any(np.diff(door.values)[seen[seen < 99]] > 0)


def test_motion_blur_smears_only_what_moves():
    o = dict(frames=60, noise="none", width=320, height=240, fx=262.5, fy=262.5)
    sharp = Renderer(get_scene("drawer"), SynthOptions(**o))
    blurred = Renderer(get_scene("drawer"), SynthOptions(motion_blur=1.0, **o))

    def detail(frame, mask):
        grey = frame.rgb.astype(float).mean(axis=2)
        return np.abs(np.diff(grey, axis=1))[mask[:, 1:]].mean()

    at_rest_a, _ = sharp.render(0)
    at_rest_b, _ = blurred.render(0)
    assert at_rest_a.rgb.tobytes() == at_rest_b.rgb.tobytes()
    fa, ta = sharp.render(20)  # the drawer is being pulled
    fb, tb = blurred.render(20)
    assert np.array_equal(ta.labels, tb.labels)
    drawer, room = ta.labels == 1, ta.labels == 0
    assert detail(fb, drawer) < 0.92 * detail(fa, drawer)
    assert detail(fb, room) == pytest.approx(detail(fa, room), rel=0.01)
