"""The feature history of level 2 (fixed-capacity slots) and the one-pass track chi-square."""

from __future__ import annotations

import numpy as np

from omip_py.levels.rigid_bodies_tracks import (
    FeatureHistory,
    information,
    track_chi2,
    window_chi2,
)
from omip_py.models import se3


def _stream(rng: np.random.Generator, frames: int, births: int = 3, survival: float = 0.8):
    """Frames of (ids, points, covariances): features die at random and new ids appear."""
    alive, next_id = list(range(10)), 10
    for k in range(frames):
        alive = [i for i in alive if rng.random() < survival]
        alive += list(range(next_id, next_id + births))
        next_id += births
        ids = rng.permutation(np.array(alive, np.int64))
        yield k, ids, rng.normal(size=(ids.size, 3)), rng.normal(size=(ids.size, 3, 3)), next_id


def test_history_gathers_exactly_what_was_recorded_over_the_last_frames():
    rng = np.random.default_rng(0)
    history, kept = FeatureHistory(5), []
    for k, ids, pts, covs, next_id in _stream(rng, 40):
        history.add(k, ids, pts, covs)
        kept = (kept + [(k, ids, pts, covs)])[-5:]
        query = rng.integers(0, next_id + 2, 15)
        frames, P, C = history.tracks(query)
        assert frames == [f for f, *_ in kept]
        for w, (_, ids_w, pts_w, covs_w) in enumerate(kept):
            for m, i in enumerate(query):
                hit = np.flatnonzero(ids_w == i)
                if hit.size:
                    assert np.array_equal(P[w, m], pts_w[hit[0]])
                    assert np.array_equal(C[w, m], covs_w[hit[0]])
                else:
                    assert np.isnan(P[w, m]).all() and np.array_equal(C[w, m], np.eye(3))
        some, _, _ = history.tracks(query, frames=frames[1:3])
        assert some == frames[1:3]


def test_history_memory_stays_bounded_over_a_long_stream():
    """Ids are never reused, yet the slots are: a long stream holds only the features alive
    within the window."""
    rng = np.random.default_rng(1)
    history = FeatureHistory(30)
    capacities = []
    for k, ids, pts, covs, _ in _stream(rng, 3000, births=20, survival=0.93):
        history.add(k, ids, pts, covs)
        capacities.append(history.capacity)
    assert capacities[-1] == capacities[1000], "capacity grew after the stream settled"
    assert capacities[-1] < 2000  # about 600 ids pass through a 30-frame window


def test_window_chi2_equals_the_chi2_of_each_window_on_its_own():
    rng = np.random.default_rng(2)
    W, M = 20, 40
    poses = np.stack([se3.exp(rng.normal(0.0, 0.3, 6)) for _ in range(W)])
    q = rng.normal(0.0, 1.0, (M, 3)) + [0.0, 0.0, 2.0]
    pts = np.einsum("wij,mj->wmi", poses[:, :3, :3], q) + poses[:, None, :3, 3]
    pts += rng.normal(0.0, 2e-3, pts.shape)
    A = rng.normal(0.0, 1e-3, (W, M, 3, 3))
    covs = A @ np.swapaxes(A, -1, -2) + 1e-6 * np.eye(3)
    lengths = rng.integers(2, W + 1, M)
    chi = window_chi2(poses, pts, information(covs, 3e-3), lengths)
    one_by_one = [
        track_chi2(poses[-n:], pts[-n:, [m]], covs[-n:, [m]], 3e-3)[0]
        for m, n in enumerate(lengths.tolist())
    ]
    np.testing.assert_allclose(chi, one_by_one, rtol=1e-9)
    np.testing.assert_allclose(
        information(covs, 3e-3), np.linalg.inv(covs + 9e-6 * np.eye(3)), rtol=1e-9
    )
