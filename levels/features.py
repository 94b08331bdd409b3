"""Level 1 of omip-py: Shi-Tomasi features tracked by pyramidal LK, guided by 3D predictions.

Each frame, ``FeatureTracker.correct``:

1. tracks every alive feature with one LK call, its initial position being the projection of
   level 2's predicted 3D position where one exists (the previous position otherwise), and checks
   it on its LK residual, on the trackable mask (valid depth, away from depth edges), on its
   robust depth and on its 3D jump from the prediction (or from the previous position);
2. re-tracks, in a second LK call from the previous position without the guess, every predicted
   feature found outside its prediction's gate or rejected: if that succeeds it is passed up
   flagged ``off_prediction`` (a part starting to move keeps its features this way); a guided
   track that passed its checks outside the gate is kept, flagged, when the re-track fails;
3. checks every surviving track backwards in a third LK call (forward-backward error);
4. culls over-dense features and tops up every image cell to its quota of ``max_features`` with
   Shi-Tomasi corners away from existing features, the threshold relative to the cell's strongest
   corner, least dense (against the existing features, in 3D) first (``features_allocation``,
   ``features_density``); cells where motion shows (features off their prediction, or named by
   level 2 as moving against the static body) get a raised quota, above the budget if need be.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from omip_py.config import FeaturesConfig
from omip_py.errors import ConfigError
from omip_py.estimator import CameraIntrinsics, FeaturePrediction, FeatureSet, Frame
from omip_py.levels.features_allocation import (
    Grid,
    allocate,
    cell_of,
    corner_candidates,
    image_noise_sigma,
    noise_eigen,
)
from omip_py.levels.features_allocation import warm_up as warm_up_cells
from omip_py.levels.features_appearance import patch_weights, patches, similarity
from omip_py.levels.features_appearance import warm_up as warm_up_appearance
from omip_py.levels.features_density import cull_over_dense, depth_normalised, existing_counts
from omip_py.levels.features_density import warm_up as warm_up_density
from omip_py.levels.features_depth import (
    backproject_covariance,
    pixel_gate_radius,
    pixel_indices,
    robust_depth,
    trackable_mask,
    window_depths,
)
from omip_py.levels.features_depth import warm_up as warm_up_depth
from omip_py.levels.features_edges import own_surface_lk
from omip_py.levels.features_gftt import warm_up as warm_up_corners
from omip_py.levels.ids import isin_ids
from omip_py.models import small_arrays
from omip_py.models.small_arrays import row_norms

__all__ = ["FeatureTracker"]


_NOISE_EVERY = 15
"""Frames between two measurements of the image noise on the image itself (it drifts slowly; the
LK residuals measure it on every frame)."""


def _check_config(config: FeaturesConfig) -> None:
    problems = []
    if config.max_features < 1:
        problems.append("max_features must be >= 1")
    if config.lk_window_px < 3 or config.lk_window_px % 2 == 0:
        problems.append("lk_window_px must be an odd number >= 3")
    if config.lk_pyramid_levels < 0 or config.fb_pyramid_levels < 0:
        problems.append("lk_pyramid_levels and fb_pyramid_levels must be >= 0")
    if config.appearance_radius_px < 1 or not -1.0 <= config.appearance_min_similarity <= 1.0:
        problems.append("appearance_radius_px must be >= 1, appearance_min_similarity in [-1, 1]")
    if config.max_jump_m <= 0 or config.fb_max_error_px <= 0:
        problems.append("max_jump_m and fb_max_error_px must be > 0")
    if not 0 < config.quality_level < 1:
        problems.append("quality_level must be in (0, 1)")
    if not 0 <= config.min_eigen_ratio <= 1:
        problems.append("min_eigen_ratio must be in [0, 1]")
    if config.depth_min_m >= config.depth_max_m:
        problems.append("depth_min_m must be below depth_max_m")
    if config.grid_columns < 1 or config.grid_rows < 1:
        problems.append("grid_columns and grid_rows must be >= 1")
    if config.attention_factor < 1 or config.attention_extra_fraction < 0:
        problems.append("attention_factor must be >= 1 and attention_extra_fraction >= 0")
    if not 0 <= config.attention_decay < 1:
        problems.append("attention_decay must be in [0, 1)")
    if problems:
        raise ConfigError("[features] " + "; ".join(problems))


class FeatureTracker:
    """Level 1: the tracked features of an RGB-D stream.

    Args:
        config: the level's settings (defaults when None).

    Raises:
        ConfigError: a setting is out of its range.
    """

    def __init__(self, config: FeaturesConfig | None = None) -> None:
        self.config = config or FeaturesConfig()
        _check_config(self.config)
        c = self.config
        self._win = (c.lk_window_px, c.lk_window_px)
        self._criteria = (
            cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
            c.lk_max_iterations,
            c.lk_epsilon,
        )
        self._next_id = 0
        self._patch_weights = patch_weights(c.appearance_radius_px)
        warm_up_corners()
        warm_up_cells()
        warm_up_depth()
        warm_up_appearance()
        warm_up_density()
        self.reset()

    def reset(self) -> None:
        """Forget every feature (the next frame starts afresh); ids are still never reused."""
        self._grey: np.ndarray | None = None
        self._depth: np.ndarray | None = None
        self._max_residual = math.inf
        self._shape: tuple[int, int] | None = None
        self._ids = np.zeros(0, np.int64)
        self._pixels = np.zeros((0, 2), np.float32)
        self._points = np.zeros((0, 3))
        self._ages = np.zeros(0, np.int64)
        side = 2 * self.config.appearance_radius_px + 1
        self._templates = np.zeros((0, side * side), np.uint8)
        self._evidence = np.zeros(0)
        self._residual_sigma = math.inf
        self._image_sigma: float | None = None
        self._sigma_frame = 0
        self._frames = 0

    # ------------------------------------------------------------------------------------------
    def correct(self, frame: Frame, prediction: FeaturePrediction | None) -> FeatureSet:
        """Track the features into ``frame`` and top them up.

        Args:
            frame: the new RGB-D frame.
            prediction: level 2's predicted 3D positions (camera frame of ``frame``) and
                covariances per feature id, or None.

        Returns:
            The features alive in ``frame``: survivors first (in their previous order), then the
            new ones.
        """
        c = self.config
        grey = frame.rgb if frame.rgb.ndim == 2 else cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY)
        mask = trackable_mask(frame.depth, c)
        intr = frame.intrinsics
        prev_ids = self._ids
        if self._grey is None or self._shape != grey.shape or prev_ids.size == 0:
            keep = np.zeros(prev_ids.size, bool)
            pixels = np.zeros((0, 2), np.float32)
            points = np.zeros((0, 3))
            off = np.zeros(0, bool)
        else:
            keep, pixels, points, off = self._track(grey, frame, mask, prediction)
        ids = prev_ids[keep]
        templates = self._templates[keep]
        ages = self._ages[keep] + 1
        evidence = self._motion_evidence(keep, off, ids, prediction)
        attention = self._attention_mask(mask, pixels[evidence >= c.attention_min_evidence])

        max_cull = int(math.floor(c.max_cull_fraction * c.max_features))
        dense_keep = cull_over_dense(
            self._density_space(points),
            ages,
            c.density_radius_m,
            c.density_threshold_factor,
            max_cull,
        )
        # Where motion shows, the extra features are wanted, however dense; and coverage comes
        # first: no feature is culled from a cell holding no more than its quota.
        dense_keep |= _at(attention, pixels) > 0
        area = self._grid(mask.shape).cell_area(mask)
        dense_keep |= self._within_quota(mask, area, pixels)
        alive = np.zeros(prev_ids.size, bool)
        alive[np.flatnonzero(keep)[dense_keep]] = True
        ids, pixels, points, ages, off, evidence, templates = (
            ids[dense_keep],
            pixels[dense_keep],
            points[dense_keep],
            ages[dense_keep],
            off[dense_keep],
            evidence[dense_keep],
            templates[dense_keep],
        )

        new_pixels, new_points = self._detect(
            grey, frame.depth, mask, area, attention, intr, pixels, points
        )
        new_ids = np.arange(self._next_id, self._next_id + new_pixels.shape[0], dtype=np.int64)
        self._next_id += new_ids.size

        ids = np.concatenate([ids, new_ids])
        templates = np.concatenate(
            [templates, patches(grey, new_pixels, c.appearance_radius_px)]
        )
        pixels = np.concatenate([pixels, new_pixels]).astype(np.float32)
        points = np.concatenate([points, new_points])
        ages = np.concatenate([ages, np.zeros(new_ids.size, np.int64)])
        off = np.concatenate([off, np.zeros(new_ids.size, bool)])
        # The depth's slope at each feature (a pixel error moves it along its surface).
        slopes = window_depths(frame.depth, pixels, c)[2]
        covariances = backproject_covariance(intr, pixels.astype(float), points[:, 2], c, slopes)
        lost_ids = np.sort(prev_ids[~alive])

        self._grey = grey
        self._depth = frame.depth
        self._frames += 1
        self._shape = grey.shape
        self._ids, self._pixels, self._points, self._ages = ids, pixels, points, ages
        self._templates = templates
        self._evidence = np.concatenate([evidence, np.zeros(new_ids.size)])
        return FeatureSet(
            frame_index=frame.index,
            stamp=frame.stamp,
            ids=ids,
            pixels=pixels.astype(float),
            points=points,
            covariances=covariances,
            ages=ages,
            off_prediction=off,
            new_ids=new_ids,
            lost_ids=lost_ids,
        )

    def predict(self, stamp: float, prediction: FeaturePrediction | None = None) -> None:
        """Level 1 is the bottom level: it hands no prediction down (the ``Level`` protocol)."""
        return None

    # ------------------------------------------------------------------------------------------
    def _density_space(self, points: np.ndarray) -> np.ndarray:
        """Coordinates (N, 3) in which density is counted with a fixed radius."""
        return depth_normalised(points) if self.config.density_depth_scaled else points

    def _lk(
        self, src: np.ndarray, dst: np.ndarray, start: np.ndarray, guess: np.ndarray, levels: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One LK call from ``src`` to ``dst``: found positions (N, 2), success (N,), residual
        (N,)."""
        found, status, residual = cv2.calcOpticalFlowPyrLK(
            src,
            dst,
            start.reshape(-1, 1, 2),
            guess.reshape(-1, 1, 2).copy(),
            winSize=self._win,
            maxLevel=levels,
            criteria=self._criteria,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
            minEigThreshold=self.config.lk_min_eigen,
        )
        return found.reshape(-1, 2), status.reshape(-1).astype(bool), residual.reshape(-1)

    def _check(
        self,
        frame: Frame,
        mask: np.ndarray,
        found: np.ndarray,
        ok: np.ndarray,
        reference: np.ndarray,
        grey: np.ndarray | None = None,
        start: np.ndarray | None = None,
        prev_z: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Check tracked pixels against the frame: inside the image and on the trackable mask,
        a robust depth, and a 3D jump from ``reference`` (N, 3) within ``max_jump_m`` (or the
        depth noise, ``jump_noise_sigmas``, where that is larger).

        A track that lands beside a depth edge (off the mask, its depth window clean) is refined
        over the pixels of its own surface from ``start`` (N, 2), its previous pixel at depth
        ``prev_z`` (N,), in ``grey`` (``features_edges``), and kept where that succeeds
        (``edge_tracking``).

        Returns:
            the pixels (N, 2) (zeros where non-finite), their 3D points (N, 3), ``ok`` (N,)
            with the failures removed, and (N,) the kept tracks refined on their own surface.
        """
        c = self.config
        h, w = mask.shape
        ok = ok & np.all(np.isfinite(found), axis=1)
        found = np.where(np.isfinite(found), found, 0.0).astype(np.float32)
        ok &= (found[:, 0] >= 0) & (found[:, 0] <= w - 1)
        ok &= (found[:, 1] >= 0) & (found[:, 1] <= h - 1)
        rows, cols = pixel_indices(found, h, w)
        on_mask = mask[rows, cols] > 0
        z, z_ok = robust_depth(frame.depth, found, c)
        refined = np.zeros(found.shape[0], bool)
        beside = np.flatnonzero(ok & ~on_mask & z_ok)
        if (c.edge_tracking and grey is not None and start is not None and prev_z is not None
                and self._depth is not None and self._grey is not None and beside.size):
            px, good = self._own_surface(self._grey, grey, self._depth, start[beside],
                                         found[beside], prev_z[beside], frame.depth, z[beside])
            idx = beside[good]
            if idx.size:
                found[idx] = px[good]
                z[idx], z_ok[idx] = robust_depth(frame.depth, found[idx], c)
                on_mask[idx] = refined[idx] = True
        ok &= on_mask & z_ok
        points = frame.intrinsics.backproject(found, np.nan_to_num(z, nan=1.0))
        noise = c.jump_noise_sigmas * math.sqrt(2.0) * c.depth_noise_coeff * points[:, 2] ** 2
        ok &= row_norms(points - reference) <= np.maximum(c.max_jump_m, noise)
        return found, points, ok, refined & ok

    def _own_surface(self, src: np.ndarray, dst: np.ndarray, src_depth: np.ndarray,
                     start: np.ndarray, guess: np.ndarray, z0: np.ndarray,
                     dst_depth: np.ndarray, z1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``own_surface_lk`` from ``src`` (its depth ``src_depth``) to ``dst`` with the level's
        settings: the refined pixels (M, 2) float32 and where they are kept (M,), inside the
        image's border."""
        c = self.config
        h, w = dst.shape
        res = own_surface_lk(
            src, dst, src_depth, start, guess, z0, dst_depth, z1,
            half_window=c.lk_window_px // 2, edge_abs_m=c.depth_edge_abs_m,
            edge_scale=c.depth_edge_sigmas * c.depth_noise_coeff,
            noise_sigma=self._image_sigma or 1.0, max_residual=self._max_residual,
            min_own_share=c.edge_min_own_share, min_texture=c.edge_min_texture,
        )
        px = res.pixels.astype(np.float32)
        good = res.ok & (px[:, 0] >= c.border_px) & (px[:, 0] <= w - 1 - c.border_px)
        good &= (px[:, 1] >= c.border_px) & (px[:, 1] <= h - 1 - c.border_px)
        return px, good

    def _track(
        self,
        grey: np.ndarray,
        frame: Frame,
        mask: np.ndarray,
        prediction: FeaturePrediction | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Track the alive features into the frame.

        Three LK calls at most: forward from the guesses (every feature), forward without them
        (the features found outside their gate or rejected), and one backward check of every
        surviving track, seeded at its previous position (mirroring the forward guess) and
        therefore short (``fb_pyramid_levels``). A survivor whose patch no longer looks like its
        patch at detection has slid over its surface and is dropped
        (``appearance_min_similarity``).

        Returns:
            keep: (N,) bool over the previous features; and for the kept ones their pixels
            (K, 2), 3D points (K, 3) and off-prediction flags (K,).
        """
        c = self.config
        prev_grey = self._grey
        assert prev_grey is not None
        n = self._ids.size
        start = self._pixels
        guess = start.copy()
        reference = self._points.copy()
        has_pred = np.zeros(n, bool)
        gate = np.zeros(n)
        unusable = np.zeros(n, bool)
        if prediction is not None and prediction.ids.size:
            order = np.argsort(prediction.ids)
            sorted_ids = prediction.ids[order]
            pos = np.minimum(np.searchsorted(sorted_ids, self._ids), sorted_ids.size - 1)
            matched = sorted_ids[pos] == self._ids
            rows = order[pos[matched]]
            pred_points = np.asarray(prediction.points, float)[rows]
            pred_cov = np.asarray(prediction.covariances, float)[rows]
            proj = frame.intrinsics.project(pred_points)
            h, w = mask.shape
            inside = np.all(np.isfinite(proj), axis=1)
            inside &= np.all(np.isfinite(pred_points), axis=1)
            proj = np.nan_to_num(proj, nan=-1.0)
            inside &= (proj[:, 0] >= 0) & (proj[:, 0] <= w - 1)
            inside &= (proj[:, 1] >= 0) & (proj[:, 1] <= h - 1)
            idx = np.flatnonzero(matched)
            good = idx[inside]
            has_pred[good] = True
            guess[good] = proj[inside]
            reference[good] = pred_points[inside]
            gate[good] = pixel_gate_radius(
                frame.intrinsics, pred_points[inside], pred_cov[inside], c
            )
            # A prediction out of view or behind the camera cannot guide LK; a feature still
            # found in view is away from its prediction.
            unusable[idx[~inside]] = True

        found, ok, residual = self._lk(prev_grey, grey, start, guess, c.lk_pyramid_levels)
        median = float(small_arrays.median(residual[ok])) if ok.any() else 0.0
        # The mean absolute difference of two noisy patches is 2 sigma / sqrt(pi) where they match.
        self._residual_sigma = median * math.sqrt(math.pi) / 2.0 if ok.any() else math.inf
        max_residual = max(c.residual_floor, c.residual_factor * median)
        self._max_residual = max_residual
        ok &= residual <= max_residual
        prev_z = self._points[:, 2]
        found, points, ok, refined = self._check(frame, mask, found, ok, reference, grey, start,
                                                 prev_z)
        in_gate = row_norms(found - guess) <= gate
        candidate = ok & (~has_pred | in_gate)
        off = unusable.copy()

        retrack = np.flatnonzero(has_pred & ~candidate)
        if retrack.size:
            s = start[retrack]
            f2, ok2, res2 = self._lk(prev_grey, grey, s, s, c.lk_pyramid_levels)
            ok2 &= res2 <= max_residual
            f2, p2, ok2, r2 = self._check(frame, mask, f2, ok2, self._points[retrack], grey,
                                          s, prev_z[retrack])
            good = retrack[ok2]
            found[good], points[good], refined[good] = f2[ok2], p2[ok2], r2[ok2]
            candidate[good] = True
            off[good] = row_norms(f2[ok2] - guess[good]) > gate[good]
            # A guided track that passed every check but left the gate is kept (flagged) when the
            # re-track fails: a fast part whose prediction is a few pixels off keeps its features.
            fallback = retrack[~ok2 & ok[retrack]]
            candidate[fallback] = True
            off[fallback] = True

        cand = np.flatnonzero(candidate & ~refined)
        if cand.size:
            back, ok_back, _ = self._lk(
                grey, prev_grey, found[cand], start[cand], c.fb_pyramid_levels
            )
            ok_back &= row_norms(back - start[cand]) <= c.fb_max_error_px
            candidate[cand[~ok_back]] = False
        # A track refined on its own surface is checked backwards on its own surface too (the
        # far side would drag the plain backward track as it dragged the forward one).
        cand = np.flatnonzero(candidate & refined)
        if cand.size and self._depth is not None:  # refined only where the last depth is held
            back, ok_back = self._own_surface(grey, prev_grey, frame.depth, found[cand],
                                              start[cand], points[cand, 2], self._depth,
                                              self._points[cand, 2])
            ok_back &= row_norms(back - start[cand]) <= c.fb_max_error_px
            candidate[cand[~ok_back]] = False
        cand = np.flatnonzero(candidate)
        if cand.size and c.appearance_min_similarity > -1.0:
            now = patches(grey, found[cand], c.appearance_radius_px)
            alike = similarity(now, self._templates[cand], self._patch_weights)
            candidate[cand[alike < c.appearance_min_similarity]] = False
        return candidate, found[candidate], points[candidate], off[candidate]

    def _corner_floors(self, grey: np.ndarray) -> tuple[float, float, float]:
        """The corner thresholds of ``corner_candidates`` for this image: the pre-filter at the
        detector's block, the floor over the tracker's window and the floor at the block (see
        ``corner_noise_factor``)."""
        c = self.config
        if self._image_sigma is None or self._frames - self._sigma_frame >= _NOISE_EVERY:
            self._image_sigma, self._sigma_frame = image_noise_sigma(grey), self._frames
        sigma = min(self._image_sigma, self._residual_sigma)
        window_cap = c.max_corner_eigen * noise_eigen(1.0, c.lk_window_px) / noise_eigen(
            1.0, c.block_size)
        block = min(c.corner_noise_factor * noise_eigen(sigma, c.block_size), c.max_corner_eigen)
        window = min(c.corner_noise_factor * noise_eigen(sigma, c.lk_window_px), window_cap)
        floor = c.min_corner_eigen
        return max(floor, 0.5 * noise_eigen(sigma, c.block_size)), max(floor, window), max(
            floor, block)

    def _grid(self, shape: tuple[int, int]) -> Grid:
        c = self.config
        return Grid(shape[0], shape[1], c.grid_rows, c.grid_columns)

    def _within_quota(self, mask: np.ndarray, area: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        """Mask (N,) of the features whose cell holds at most its quota (rounded up); ``area``
        (n_cells,) is the trackable area of each cell."""
        grid = self._grid(mask.shape)
        quota = np.ceil(self.config.max_features * area / max(float(area.sum()), 1.0))
        cells = cell_of(grid, pixels)
        held = np.bincount(cells, minlength=grid.n_cells)
        return held[cells] <= quota[cells]

    def _motion_evidence(
        self,
        keep: np.ndarray,
        off: np.ndarray,
        ids: np.ndarray,
        prediction: FeaturePrediction | None,
    ) -> np.ndarray:
        """Each kept feature's motion evidence (K,): a decaying count of the frames in which it
        was found off its prediction or named by level 2 as moving against the static body."""
        hit = off.astype(float)
        if prediction is not None and prediction.moving_ids.size:
            hit = np.maximum(hit, isin_ids(ids, prediction.moving_ids))
        return self.config.attention_decay * self._evidence[keep] + hit

    def _attention_mask(self, mask: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        """Trackable pixels (H, W) uint8 within ``attention_radius`` of features where motion
        shows (pixels (N, 2)); all zero when there are none."""
        out = np.zeros_like(mask)
        if pixels.shape[0] == 0:
            return out
        h, w = mask.shape
        rows, cols = pixel_indices(pixels, h, w)
        out[rows, cols] = 255
        r = max(1, int(round(self.config.attention_radius * w)))
        out = cv2.dilate(out, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
        return cv2.bitwise_and(out, mask)

    def _detect(
        self,
        grey: np.ndarray,
        depth: np.ndarray,
        mask: np.ndarray,
        area: np.ndarray,
        attention: np.ndarray,
        intrinsics: CameraIntrinsics,
        pixels: np.ndarray,
        points: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """New features: every cell topped up to its quota, where motion shows above the budget.

        The attended pixels of a cell (``attention``) count as a cell of their own whose quota is
        ``attention_factor`` times their share of the budget. ``area`` (n_cells,) is the
        trackable area of each cell (of ``mask``).

        Returns:
            pixels (M, 2) and 3D points (M, 3) of the new features.
        """
        c = self.config
        grid = self._grid(mask.shape)
        n = grid.n_cells
        empty = np.zeros((0, 2), np.float32), np.zeros((0, 3))
        if area.sum() <= 0:
            return empty
        # most frames attend to nothing: no pass over a blank image
        att_area = grid.cell_area(attention) if attention.any() else np.zeros(n, np.float32)
        share = c.max_features / area.sum()
        quota = np.concatenate([share * (area - att_area), c.attention_factor * share * att_area])
        attended = bool(att_area.sum() > 0)
        extra = int(math.floor(c.attention_extra_fraction * c.max_features)) if attended else 0
        budget = c.max_features + extra - pixels.shape[0]

        def virtual_cell(px: np.ndarray) -> np.ndarray:
            return cell_of(grid, px) + n * (_at(attention, px) > 0)

        existing = np.bincount(virtual_cell(pixels), minlength=2 * n).astype(float)
        wanted = int(np.floor(np.maximum(quota[n:] - existing[n:], 0.0).sum()))
        min_free = max(1, int(math.ceil(c.detect_min_free_fraction * c.max_features)))
        free = max(c.max_features - pixels.shape[0], 0)
        if budget <= 0 or (pixels.shape[0] > 0 and free < min_free and wanted < 1):
            return empty
        det_mask = mask
        if c.detect_margin_px > 0:
            side = 2 * c.detect_margin_px + 1
            det_mask = cv2.erode(
                mask,
                np.ones((side, side), np.uint8),
                borderType=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
        if pixels.shape[0]:
            h, w = mask.shape
            taken = np.zeros_like(mask)
            rows, cols = pixel_indices(pixels, h, w)
            taken[rows, cols] = 255
            # A square of side 2d+1 (separable, hence cheap) keeps every new corner at least d
            # pixels from every existing feature.
            d = int(math.ceil(c.min_distance_px))
            taken = cv2.dilate(taken, np.ones((2 * d + 1, 2 * d + 1), np.uint8))
            det_mask = cv2.bitwise_and(det_mask, cv2.bitwise_not(taken))
        corners, _ = corner_candidates(
            grey, mask, det_mask, grid, c.quality_level, *self._corner_floors(grey),
            c.min_distance_px, c.block_size, c.lk_window_px, c.min_eigen_ratio,
        )
        if corners.shape[0] == 0:
            return empty
        z, ok = robust_depth(depth, corners, c)
        corners, z = corners[ok], z[ok]
        cand_points = intrinsics.backproject(corners, z)
        counts, eligible = existing_counts(
            self._density_space(points),
            self._density_space(cand_points),
            c.density_radius_m,
            c.density_threshold_factor,
        )
        cells = virtual_cell(corners)
        # Where motion shows, density is what is wanted: no candidate there is over-dense.
        eligible |= cells >= n
        # Least dense first; among equals the candidates' order (strongest first).
        chosen = allocate(
            cells, counts, eligible, quota, existing,
            min(budget, free + wanted),
        )
        return corners[chosen], cand_points[chosen]


def _at(image: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Values (N,) of an image (H, W) at pixels (N, 2), rounded and clipped to the image."""
    h, w = image.shape
    rows, cols = pixel_indices(pixels, h, w)
    return image[rows, cols]
