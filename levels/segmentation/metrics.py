"""Scores of a motion segmentation against ground truth: precision, recall, F-measure per segment.

The evaluation of the AVPED paper (eq. 15, after Ochs et al.): every ground-truth segment is
allocated at most one estimated segment by the Hungarian method maximising the summed F-measure;
a ground-truth segment left without one (fewer segments estimated) scores recall 0 and precision 1.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = ["segmentation_scores"]


def segmentation_scores(true_labels: np.ndarray, predicted_labels: np.ndarray) -> dict[str, Any]:
    """Precision, recall and F-measure per ground-truth segment, with Hungarian allocation.

    Args:
        true_labels: (N,) ground-truth segment of each point.
        predicted_labels: (N,) estimated segment of each point; -1 marks a point left unassigned,
            which counts against recall and belongs to no estimated segment.

    Returns:
        dict with ``true_segments`` (sorted ground-truth labels, list), ``matched`` (the estimated
        label allocated to each, or None), ``precision``, ``recall``, ``f_measure`` (lists in the
        order of ``true_segments``), ``mean_precision``, ``mean_recall``, ``mean_f_measure``,
        ``n_segments`` (distinct estimated labels >= 0) and ``n_true_segments``.

    Raises:
        ValueError: the arrays differ in length or are empty.
    """
    t = np.asarray(true_labels).ravel()
    p = np.asarray(predicted_labels).ravel()
    if t.size != p.size:
        raise ValueError(f"true_labels has {t.size} points, predicted_labels {p.size}")
    if t.size == 0:
        raise ValueError("no points to score")
    truths = np.unique(t)
    preds = np.unique(p[p >= 0])
    # inter[j, i] = |S_i  intersect  S_j^GT|
    inter = np.zeros((truths.size, preds.size))
    if preds.size:
        ti = np.searchsorted(truths, t)
        valid = p >= 0
        pi = np.searchsorted(preds, p[valid])
        np.add.at(inter, (ti[valid], pi), 1.0)
    size_true = np.array([np.sum(t == g) for g in truths], dtype=np.float64)
    size_pred = np.array([np.sum(p == g) for g in preds], dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        P = np.where(size_pred[None, :] > 0, inter / size_pred[None, :], 0.0)
        R = inter / size_true[:, None]
        F = np.where(P + R > 0, 2.0 * P * R / (P + R), 0.0)
    precision = np.ones(truths.size)
    recall = np.zeros(truths.size)
    f_measure = np.zeros(truths.size)
    matched: list[int | None] = [None] * truths.size
    if preds.size:
        rows, cols = linear_sum_assignment(F, maximize=True)
        for j, i in zip(rows, cols, strict=True):
            precision[j], recall[j], f_measure[j] = P[j, i], R[j, i], F[j, i]
            matched[j] = int(preds[i])
    return {
        "true_segments": truths.tolist(),
        "matched": matched,
        "precision": precision.tolist(),
        "recall": recall.tolist(),
        "f_measure": f_measure.tolist(),
        "mean_precision": float(precision.mean()),
        "mean_recall": float(recall.mean()),
        "mean_f_measure": float(f_measure.mean()),
        "n_segments": int(preds.size),
        "n_true_segments": int(truths.size),
    }
