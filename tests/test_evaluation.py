"""The accuracy measures of the acceptance bar."""

from __future__ import annotations

import numpy as np
import pytest

from omip_py.evaluation import axis_error_deg, axis_position_error, match_bodies


def test_axis_error_is_sign_invariant():
    assert axis_error_deg([0, 0, 1], [0, 0, -1]) == pytest.approx(0.0, abs=1e-6)
    tilted = [np.sin(np.radians(3)), 0, np.cos(np.radians(3))]
    assert axis_error_deg(tilted, [0, 0, -1]) == pytest.approx(3.0, abs=1e-6)


def test_axis_position_error_measures_at_the_child():
    # true vertical axis through x=0; the estimated one tilted about the point near the child,
    # so the error at the child's height is zero although the lines differ far away
    true_p, true_a = np.array([0.0, 5.0, 1.0]), np.array([0.0, 1.0, 0.0])
    child = np.array([0.3, 0.2, 1.0])
    tilt = np.array([np.sin(0.1), np.cos(0.1), 0.0])
    assert axis_position_error(true_p, true_a, child, np.array([0.0, 0.2, 1.0]), tilt) \
        == pytest.approx(0.0, abs=1e-9)
    shifted = np.array([0.01, 0.0, 1.0])
    assert axis_position_error(true_p, true_a, child, shifted, true_a) == pytest.approx(0.01)


def test_bodies_match_the_part_most_of_their_features_lie_on():
    feature_body = {1: 0, 2: 0, 3: 1, 4: 1, 5: 1, 6: 2}
    feature_label = {1: 0, 2: 0, 3: 2, 4: 2, 5: 9, 6: 9}  # 9: the occluder
    m = match_bodies(feature_body, feature_label, ignore_labels=[9])
    assert m[0].part == 0 and m[0].fraction == 1.0
    assert m[1].part == 2 and m[1].fraction == pytest.approx(2 / 3)
    assert m[2].part == -1
