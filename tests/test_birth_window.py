"""A part seen moving draws new features (attention to motion); they are most of its features but
have tracked only the end of its motion, and the older ones must still found its body."""

from __future__ import annotations

import numpy as np

from omip_py.config import RigidBodiesConfig
from omip_py.levels.rigid_bodies_birth import find_births
from omip_py.levels.rigid_bodies_tracks import FeatureHistory
from omip_py.levels.segmentation.base import Segmentation

AXIS = np.array([0.2, -0.1, -0.97]) / np.linalg.norm([0.2, -0.1, -0.97])


def _drawer_tracks(n_old: int, n_young: int, young_from: int, frames: int = 30, *,
                   step: float = 0.002, z: float = 1.2, noise: float = 0.001,
                   cov_std: float = 0.002, seed: int = 5):
    """A drawer front at ``z`` m pulled ``step`` m a frame along AXIS for ``frames`` frames:
    ``n_old`` features tracked throughout, ``n_young`` detected at frame ``young_from``; noise of
    ``noise`` m, reported as ``cov_std``. Returns ids, history, stamps, segmentation and the
    front's points at rest."""
    rng = np.random.default_rng(seed)
    front = np.column_stack([rng.uniform(-0.2, 0.2, n_old + n_young),
                             rng.uniform(-0.1, 0.1, n_old + n_young),
                             np.full(n_old + n_young, z)])
    ids = np.arange(n_old + n_young, dtype=np.int64)
    history = FeatureHistory(frames)
    cov = np.tile(np.eye(3) * cov_std**2, (len(ids), 1, 1))
    for k in range(frames):
        alive = ids < n_old if k < young_from else np.ones(len(ids), bool)
        pts = front + AXIS * step * k + rng.normal(0, noise, front.shape)
        history.add(k, ids[alive], pts[alive], cov[alive])
    stamps = {k: k / 30.0 for k in range(frames)}
    segmentation = Segmentation(ids, np.zeros(len(ids), np.int64), 1)
    return ids, history, stamps, segmentation, front


def _travel(birth, front: np.ndarray) -> float:
    """How far a newborn's last pose carried the front's centre."""
    centre = front.mean(axis=0)
    moved = birth.poses[-1][:3, :3] @ centre + birth.poses[-1][:3, 3] - centre
    return float(np.linalg.norm(moved))


def test_the_older_features_found_the_body_when_the_young_ones_have_moved_too_little():
    # 58 mm over the old features' 29 frames, 8 mm over the young ones' last 4: only the older
    # features' window shows the 3 cm a birth needs.
    config = RigidBodiesConfig()
    ids, history, stamps, segmentation, _ = _drawer_tracks(40, 160, young_from=26)
    births = find_births(segmentation, ids, history, stamps, config, np.random.default_rng(0))
    assert len(births) == 1
    birth = births[0]
    assert birth.first_frame == 0 and len(birth.ids) >= 30
    assert np.all(birth.ids < 40)  # the young features join later, by their own tracks
    travel = birth.poses[-1][:3, 3] + (birth.poses[-1][:3, :3] - np.eye(3)) @ np.array([0, 0, 1.2])
    assert abs(np.linalg.norm(travel) - 0.058) < 0.005


def test_too_few_older_features_found_nothing():
    # 10 old features (fewer than a body's minimum) and the young ones' short window: no body.
    config = RigidBodiesConfig()
    ids, history, stamps, segmentation, _ = _drawer_tracks(10, 160, young_from=26)
    assert find_births(segmentation, ids, history, stamps, config, np.random.default_rng(0)) == []


def test_a_part_whose_features_are_all_young_founds_its_body_beside_a_still_majority():
    """One segment (the segmenter has not split it yet): a wall tracked all along, and a part
    whose 25 features were all detected at frame 18, where it was seen moving (or as its first
    features turned out of view). The wall is still over its window, so nothing there moved:
    it is set aside, and the part's features are weighed over their own window."""
    rng = np.random.default_rng(3)
    n_wall, n_part, young_from, frames = 300, 25, 18, 30
    wall = np.column_stack([rng.uniform(-0.9, 0.9, n_wall), rng.uniform(-0.6, 0.6, n_wall),
                            np.full(n_wall, 2.0)])
    part = np.column_stack([rng.uniform(-0.2, 0.2, n_part), rng.uniform(-0.1, 0.1, n_part),
                            np.full(n_part, 1.4)])
    ids = np.arange(n_wall + n_part, dtype=np.int64)
    history = FeatureHistory(frames)
    cov = np.tile(np.eye(3) * 0.002**2, (len(ids), 1, 1))
    for k in range(frames):
        moved = part + AXIS * 0.005 * max(k - young_from, 0)  # 5 mm a frame from frame 18
        pts = np.concatenate([wall, moved]) + rng.normal(0, 0.001, (len(ids), 3))
        alive = (ids < n_wall) | (k >= young_from)
        history.add(k, ids[alive], pts[alive], cov[alive])
    stamps = {k: k / 30.0 for k in range(frames)}
    segmentation = Segmentation(ids, np.zeros(len(ids), np.int64), 1)

    births = find_births(segmentation, ids, history, stamps, RigidBodiesConfig(),
                         np.random.default_rng(0))
    assert len(births) == 1
    birth = births[0]
    assert np.all(birth.ids >= n_wall) and len(birth.ids) >= 20  # the part, not the wall
    assert birth.first_frame == young_from
    centre = part.mean(axis=0)
    travel = birth.poses[-1][:3, :3] @ centre + birth.poses[-1][:3, 3] - centre
    assert abs(np.linalg.norm(travel) - 0.005 * (frames - 1 - young_from)) < 0.005


def test_a_part_whose_features_came_and_went_founds_its_body_over_the_window_that_holds_enough():
    # 13 features tracked all along, one more from frame 5 and three more from frame 15: the
    # window where most are present (14 from frame 5) holds fewer than the 15 a body needs; the
    # one from frame 15 holds 17 and has moved 42 mm (3 mm a frame).
    rng = np.random.default_rng(8)
    n, frames = 17, 30
    front = np.column_stack([rng.uniform(-0.2, 0.2, n), rng.uniform(-0.1, 0.1, n),
                             np.full(n, 1.2)])
    born = np.array([0] * 13 + [5] + [15] * 3)
    ids = np.arange(n, dtype=np.int64)
    history = FeatureHistory(frames)
    cov = np.tile(np.eye(3) * 0.002**2, (n, 1, 1))
    for k in range(frames):
        alive = born <= k
        pts = front + AXIS * 0.003 * k + rng.normal(0, 0.001, front.shape)
        history.add(k, ids[alive], pts[alive], cov[alive])
    stamps = {k: k / 30.0 for k in range(frames)}
    segmentation = Segmentation(ids, np.zeros(n, np.int64), 1)
    births = find_births(segmentation, ids, history, stamps, RigidBodiesConfig(),
                         np.random.default_rng(0))
    assert len(births) == 1
    assert len(births[0].ids) == 17


def test_the_motion_before_the_window_counts_when_its_older_features_carry_it_back():
    """A lid's face turning away: 20 of its 30 features were detected 9 frames ago, once their
    predecessors had turned out of view, and have moved 27 mm since, under the 3 cm a birth
    needs; the 10 older ones (too few to found a body) saw the motion from frame 0. The
    window's consensus carried back over them has moved 87 mm: the part is born, with its
    whole motion."""
    n_old, young_from, frames, step = 10, 20, 30, 0.003
    ids, history, stamps, segmentation, front = _drawer_tracks(
        n_old, 20, young_from, frames, step=step, seed=11)

    births = find_births(segmentation, ids, history, stamps, RigidBodiesConfig(),
                         np.random.default_rng(0))
    assert len(births) == 1
    birth = births[0]
    assert len(birth.ids) >= 25
    assert birth.first_frame == 0
    assert abs(_travel(birth, front) - step * (frames - 1)) < 0.005


def test_a_slow_part_whose_window_holds_less_than_a_centimetre_is_born_from_the_motion_before():
    """As above, slower: 1.2 mm a frame, so that the window of the 20 young features (frames
    22-29) holds 8 mm, under the centimetre a founding point must otherwise have moved, while the
    consensus carried back over the 10 older features has moved 35 mm. Its points are weighed
    against their noise (1 mm): the part is born, and its trajectory is the part's motion."""
    n_old, young_from, frames, step = 10, 22, 30, 0.0012
    ids, history, stamps, segmentation, front = _drawer_tracks(
        n_old, 20, young_from, frames, step=step, z=1.0, noise=0.0005, cov_std=0.001, seed=12)

    births = find_births(segmentation, ids, history, stamps, RigidBodiesConfig(),
                         np.random.default_rng(0))
    assert len(births) == 1
    birth = births[0]
    assert len(birth.ids) >= RigidBodiesConfig().min_features
    assert abs(_travel(birth, front) - step * (frames - 1 - birth.first_frame)) < 0.003
