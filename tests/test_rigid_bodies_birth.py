"""Level 2's births: which segments found a body, and how segments of one part join it."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.config import RigidBodiesConfig
from omip_py.levels import rigid_bodies as rigid_bodies_module
from omip_py.levels.rigid_bodies import RigidBodyLevel
from omip_py.levels.rigid_bodies_birth import Birth, _births_in_segment
from omip_py.models import se3

END = 60  # the frame of the births


def _travel(f: int) -> np.ndarray:
    """A drawer pulled along x from frame 30: slowly for six frames, then 1 cm a frame."""
    d = 0.0025 * np.clip(f - 30, 0, 6) + 0.01 * max(f - 36, 0)
    return np.array([d, 0.0, 0.0])


def _front(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.2, 0.2, n), rng.uniform(-0.1, 0.1, n),
                            np.full(n, 1.2)])


def _segment_birth(ids: np.ndarray, rest: np.ndarray, first: int) -> Birth:
    """The exact Birth of a segment of the drawer whose trajectory starts at ``first``."""
    frames = list(range(first, END + 1))
    poses = np.array([se3.make_pose(t=_travel(f) - _travel(first)) for f in frames])
    return Birth(ids, rest + _travel(first), frames, poses, np.zeros(6))


def _two_segments():
    early = _segment_birth(np.arange(100, 122), _front(22, 0), first=31)
    late = _segment_birth(np.arange(200, 218), _front(18, 1), first=37)
    return early, late


def test_a_segment_joining_a_body_keeps_its_points_where_they_are():
    early, late = _two_segments()
    level = RigidBodyLevel(static_camera=True)
    level._birth(late, END)
    level._birth(early, END)
    assert len(level._bodies) == 1, "the early segment moved like the body: it joins it"
    body = level._bodies[0]
    now = se3.transform_points(body.pose_at(END), body.members.points_b)
    truth = {int(i): p + _travel(END) for i, p in zip(early.ids, _front(22, 0), strict=True)}
    truth |= {int(i): p + _travel(END) for i, p in zip(late.ids, _front(18, 1), strict=True)}
    err = [np.linalg.norm(p - truth[int(i)]) for i, p in zip(body.members.ids, now, strict=True)]
    assert max(err) < 1e-6, f"joined points off by {1e3 * max(err):.1f} mm"


@pytest.mark.parametrize("order", ["early first", "late first"])
def test_births_of_one_part_in_one_frame_keep_the_longest_trajectory(order, monkeypatch):
    early, late = _two_segments()
    births = [early, late] if order == "early first" else [late, early]
    monkeypatch.setattr(rigid_bodies_module, "find_births", lambda *a, **k: births)
    level = RigidBodyLevel(static_camera=True)
    ids = np.arange(300, 310)
    level._segment_and_birth(END, ids, _front(10, 2), np.tile(np.eye(3) * 1e-6, (10, 1, 1)))
    assert len(level._bodies) == 1
    body = level._bodies[0]
    assert body.first_frame == 31
    shift = body.pose_at(END)[:3, 3]
    kept = np.linalg.norm(shift - (_travel(END) - _travel(31)))
    assert kept < 1e-9, "the motion since frame 31 is kept"


def _segment_tracks(points: np.ndarray, seed: int, frames: int = 30, noise: float = 0.002):
    """Noisy tracks (W, K, 3) of points translated 1 cm and turned 0.4 degrees a frame."""
    rng = np.random.default_rng(seed)
    twist = np.concatenate([np.radians([0.0, 0.4, 0.0]), [0.01, 0.0, 0.0]])
    centre = points.mean(axis=0)
    T = [se3.make_pose(t=centre) @ se3.exp(twist * w) @ se3.make_pose(t=-centre)
         for w in range(frames)]
    pts = np.array([se3.transform_points(Tw, points) for Tw in T])
    pts += rng.normal(0.0, noise, pts.shape)
    covs = np.tile(np.eye(3) * noise**2, (frames, len(points), 1, 1))
    return list(range(frames)), pts, covs


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_features_along_a_line_wait_for_more_before_founding_a_body(seed):
    config = RigidBodiesConfig()
    rng = np.random.default_rng(seed)
    n = 18
    line = np.column_stack([rng.uniform(-0.08, 0.08, n), rng.uniform(-0.01, 0.01, n),
                            np.full(n, 1.4)])
    plane = np.column_stack([rng.uniform(-0.08, 0.08, n), rng.uniform(-0.06, 0.06, n),
                             np.full(n, 1.4)])
    ids = np.arange(n)
    for points, expected in ((line, 0), (plane, 1)):
        frames, pts, covs = _segment_tracks(points, seed)
        stamps = {f: f / 30.0 for f in frames}
        births = _births_in_segment(ids, frames, pts, covs, stamps, config,
                                    np.random.default_rng(0))
        assert len(births) == expected



def test_the_camera_does_not_depend_on_the_draws_of_the_births(monkeypatch):
    """The camera's pose at every frame is the same however many random samples the births
    drew before it: each consumer of the level's randomness (the camera, the births, each body)
    has its own stream spawned from the seed. With one shared stream, a birth that fitted one
    more segment moved every later camera RANSAC (and, through the camera, what was born)."""
    from rigid_helpers import make_scene, run_level

    def run(extra_draws: int):
        real = rigid_bodies_module.find_births

        def hungrier(*args, **kwargs):
            births = real(*args, **kwargs)
            args[5].integers(0, 1000, extra_draws)  # the births' generator drew more
            return births

        monkeypatch.setattr(rigid_bodies_module, "find_births", hungrier)
        scene = make_scene("three", frames=60, noise_scale=3.0)  # noisy: the samples matter
        return run_level(RigidBodyLevel(RigidBodiesConfig()), scene)

    plain, hungry = run(0), run(7)
    assert len(plain[-1].bodies) == 4  # the three parts were born
    for x, y in zip(plain, hungry, strict=True):
        np.testing.assert_allclose(x.T_c0_ck, y.T_c0_ck, atol=1e-12)


def test_a_segment_freed_from_a_retired_body_founds_its_own():
    """Features freed from a body that has since been retired vote for no carrier: the
    segment founds a body of its own (the vote once raised on an empty choice)."""
    level = RigidBodyLevel(RigidBodiesConfig())
    ids = np.arange(100, 120)
    for i in ids.tolist():
        level._freed_from[i] = (7, 40)  # body 7, freed at frame 40, no longer alive
    assert level._carrier(ids, first_frame=30) is None


def _part_and_glitches(seed: int, n: int = 17, frames: int = 30):
    """Tracks of ``n`` points of a part moving 1 cm a frame, seen 1.2 m away (2 mm noise)."""
    rng = np.random.default_rng(seed)
    points = np.column_stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.08, 0.08, n),
                              np.full(n, 1.2)])
    return points, *_segment_tracks(points, seed, frames)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_features_off_the_motion_for_two_frames_still_found_the_body(seed):
    """Features whose depth lands on a border for two frames (3 cm off) stay in the newborn body,
    as its tracking would keep them, and those frames do not bend its trajectory."""
    config = RigidBodiesConfig()
    points, frames, pts, covs = _part_and_glitches(seed)
    truth = _segment_tracks(points, seed, len(frames), noise=0.0)[1]
    glitched = [0, 3, 5, 9, 12]
    pts[14:16, glitched, 2] += 0.03  # five of the 17 features, in the same two frames
    births = _births_in_segment(np.arange(len(points)), frames, pts, covs,
                                {f: f / 30.0 for f in frames}, config, np.random.default_rng(0))
    assert len(births) == 1, "17 features moving as one: a body"
    birth = births[0]
    assert set(glitched) <= set(birth.ids.tolist()), "the features off for two frames stay"
    for f in (14, 15, len(frames) - 1):
        T = birth.poses[birth.frames.index(f)]
        err = np.linalg.norm(se3.transform_points(T, birth.points_b) - truth[f, birth.ids], axis=1)
        assert np.median(err) < 0.002, f"frame {f}: trajectory off by {1e3 * np.median(err):.1f} mm"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_features_detected_during_the_motion_count_towards_the_body(seed):
    """20 features tracked from the start, 6 of which leave the motion for five frames (more than
    a body's tracking forgives), and 4 detected on the part during the motion (tracked 10
    frames): the 18 that follow it found the body. A feature of the static surface next to the
    part, detected as late, and one sliding along its edge do not join it."""
    config = RigidBodiesConfig()
    points, frames, pts, covs = _part_and_glitches(seed, n=24)
    pts[10:15, :6, 2] += 0.025
    pts[:20, 20:] = np.nan  # the late ones, seen from frame 20
    still = pts[-1, :1] + [0.0, 0.05, 0.0]  # beside the part where it ends
    still_track = np.repeat(still[None], len(frames), axis=0)
    still_track += np.random.default_rng(seed).normal(0.0, 0.002, still_track.shape)
    still_track[:20] = np.nan
    # and one detected on the part's edge 6 frames before the end, sliding along it 1 cm a frame
    slide = np.clip(np.arange(len(frames)) - 24, 0, None) * 0.01
    slider = pts[:, 19:20].copy() + slide[:, None, None] * [0.0, 1.0, 0.0]
    slider[:24] = np.nan
    pts = np.concatenate([pts, still_track, slider], axis=1)
    covs = np.concatenate([covs, covs[:, :2]], axis=1)
    births = _births_in_segment(np.arange(pts.shape[1]), frames, pts, covs,
                                {f: f / 30.0 for f in frames}, config, np.random.default_rng(0))
    assert len(births) == 1, "14 of the first features and the 4 late ones follow the part"
    assert set(births[0].ids.tolist()) >= set(range(20, 24))
    assert 24 not in births[0].ids.tolist(), "the static point does not join"
    assert 25 not in births[0].ids.tolist(), "the sliding point does not join"
