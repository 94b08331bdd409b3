"""Level 1 keeps each feature on its surface point: frame-to-frame LK that slides over aliased
fine texture (a far wall under a moving camera) drops the feature instead of carrying it along."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_features_scenes import Origins, Scene

from omip_py.config import FeaturesConfig
from omip_py.levels.features import FeatureTracker
from omip_py.synth import SynthOptions

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def moving_door() -> Scene:
    # The door scene seen by a hand-held camera: the far wall's fine texture is point-sampled at
    # 2.2 m, so its image is a moiré that shifts with every few millimetres of camera motion.
    return Scene("door", SynthOptions(frames=60, seed=2, camera="moving"))


def _worst_static_slide(scene: Scene, config: FeaturesConfig) -> tuple[float, int]:
    """The largest pixel error of a static-scene feature against the true projection of the point
    it started on, over the scene, and how many static features were tracked."""
    tracker, origins = FeatureTracker(config), Origins(scene)
    worst, n_static = 0.0, set()
    for k in range(scene.truth.T_c0_ck.shape[0]):
        fs = tracker.correct(scene[k][0], None)
        origins.record(k, fs)
        err, parts = origins.errors(k, fs)
        static = (parts == 0) & np.isfinite(err)
        n_static.update(fs.ids[static].tolist())
        if static.any():
            worst = max(worst, float(err[static].max()))
    return worst, len(n_static)


def test_features_on_aliased_texture_do_not_slide(moving_door):
    worst, n = _worst_static_slide(moving_door, FeaturesConfig())
    # A body founded on a band of sliding features needs them some 10 px off; a feature may
    # stray a few pixels before its patch stops matching.
    assert n > 250
    assert worst < 4.0, f"a static feature slid {worst:.1f} px over its surface"
    # the scene does slide features: without the check some end far from their point
    unchecked, _ = _worst_static_slide(
        moving_door, dataclasses.replace(FeaturesConfig(), appearance_min_similarity=-1.0)
    )
    assert unchecked > 6.0


def test_the_check_leaves_good_tracks_alone(moving_door):
    # The same scene without the check keeps about as many features alive: the check drops the
    # sliding ones only (whose replacements are detected in their place).
    config = FeaturesConfig()
    off = dataclasses.replace(config, appearance_min_similarity=-1.0)
    tracker_on, tracker_off = FeatureTracker(config), FeatureTracker(off)
    lost_on = lost_off = 0
    for k in range(moving_door.truth.T_c0_ck.shape[0]):
        frame = moving_door[k][0]
        lost_on += tracker_on.correct(frame, None).lost_ids.size
        lost_off += tracker_off.correct(frame, None).lost_ids.size
    assert lost_on <= 1.15 * lost_off + 10
