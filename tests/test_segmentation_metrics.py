"""Segmentation scores: Hungarian allocation, unmatched ground truth, F-measure by hand."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.levels.segmentation.metrics import segmentation_scores


def test_perfect_segmentation_with_other_label_names_scores_one():
    truth = np.array([0, 0, 0, 1, 1, 2, 2, 2])
    pred = np.array([7, 7, 7, 3, 3, 9, 9, 9])
    s = segmentation_scores(truth, pred)
    assert s["mean_f_measure"] == 1.0
    assert s["n_segments"] == 3
    assert s["matched"] == [7, 3, 9]


def test_fewer_segments_leave_ground_truth_unmatched_with_recall_zero_precision_one():
    truth = np.array([0, 0, 0, 0, 1, 1, 2, 2])
    pred = np.zeros(8, dtype=int)
    s = segmentation_scores(truth, pred)
    # One estimated segment goes to the largest part: P = 4/8, R = 1, F = 2/3.
    assert s["matched"] == [0, None, None]
    assert s["precision"] == pytest.approx([0.5, 1.0, 1.0])
    assert s["recall"] == pytest.approx([1.0, 0.0, 0.0])
    assert s["mean_f_measure"] == pytest.approx((2.0 / 3.0) / 3.0)


def test_hungarian_allocation_maximises_total_f_not_greedy():
    # Estimated segment 5 overlaps both parts; a greedy choice for part 0 would take it and leave
    # part 1 with the worse match.
    truth = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    pred = np.array([5, 5, 5, 6, 5, 5, 6, 6])
    s = segmentation_scores(truth, pred)
    P = {(0, 5): 3 / 5, (0, 6): 1 / 3, (1, 5): 2 / 5, (1, 6): 2 / 3}
    R = {(0, 5): 3 / 4, (0, 6): 1 / 4, (1, 5): 2 / 4, (1, 6): 2 / 4}

    def f(k):
        return 2 * P[k] * R[k] / (P[k] + R[k])

    best = max(f((0, 5)) + f((1, 6)), f((0, 6)) + f((1, 5)))
    assert s["mean_f_measure"] == pytest.approx(best / 2)
    assert s["matched"] == [5, 6]


def test_unassigned_points_count_against_recall():
    truth = np.array([0, 0, 0, 0])
    pred = np.array([1, 1, -1, -1])
    s = segmentation_scores(truth, pred)
    assert s["precision"] == [1.0]
    assert s["recall"] == [0.5]
    assert s["n_segments"] == 1


def test_mismatched_lengths_are_an_error():
    with pytest.raises(ValueError, match="points"):
        segmentation_scores(np.zeros(3), np.zeros(4))
