"""Configuration: one frozen dataclass per level, with documented defaults, and TOML loading.

A TOML file has one table per level, named like the fields of ``Config``::

    [features]
    max_features = 500

    [joints]
    refine = false

Unknown tables or keys are an error (a typo must not be silently ignored).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omip_py.errors import ConfigError

__all__ = [
    "FeaturesConfig",
    "RigidBodiesConfig",
    "AvpedConfig",
    "LleConfig",
    "SubspaceConfig",
    "DelaunayConfig",
    "SegmentationConfig",
    "SEGMENTATION_METHODS",
    "JointsConfig",
    "PipelineConfig",
    "Config",
    "load_config",
    "config_to_dict",
    "config_markdown",
]


# ---------------------------------------------------------------------------------------------
# Level 1: features (levels/features.py)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FeaturesConfig:
    """Level 1: Shi-Tomasi detection and pyramidal LK tracking with 3D predictions.

    Allocation policy, in order: (1) coverage -- every image cell (``grid_columns`` x
    ``grid_rows``) is topped up to its quota, its share of the trackable area, with corners above
    a threshold relative to the cell (``quality_level``) and to the image noise
    (``corner_noise_factor``), the cells
    furthest under their quota first; (2) density -- within a cell, the candidates with the
    fewest existing features around them in 3D come first, and over-dense features and
    candidates are culled or skipped (``density_*``), density being measured against the
    existing features only; (3) attention -- where motion shows, the quota is raised above the
    budget (``attention_*``).
    """

    max_features: int = 300
    """Number of features kept alive (detection tops up to it; attention to motion may exceed it
    by ``attention_extra_fraction``)."""
    max_jump_m: float = 0.04
    """A tracked feature whose 3D position is further than this from its prediction (or from its
    previous position when there is none, or when it was re-tracked off its prediction) is
    rejected."""
    jump_noise_sigmas: float = 3.0
    """Far away the depth noise of two measurements alone exceeds ``max_jump_m``: the jump limit is
    never below this many standard deviations of their difference (sqrt(2) sigma_z; 4 cm up to
    about 2.5 m with the default noise model, 10 cm at 4 m)."""

    # Detection (Shi-Tomasi corners, allocated per image cell)
    grid_columns: int = 16
    """Detection cuts the image into ``grid_columns`` x ``grid_rows`` cells. Coverage comes first:
    every cell's quota of ``max_features`` is its share of the trackable (valid-depth) area, and
    each frame tops up first the cells furthest under their quota, so that every textured surface
    in view gets its share whatever the texture elsewhere (a plain ``goodFeaturesToTrack`` over
    the whole image gives the busiest texture every slot). Slots that bare cells cannot use go to
    the cells with texture. Cells small enough that one rarely holds two surfaces: within a cell
    the strongest corners win, and a front sharing its cells with a busier wall loses them
    (measured on textured planes: a front of 2 % of the image got 0 of its 6 features with 8 x 6
    cells, 5 with 16 x 12)."""
    grid_rows: int = 12
    """See ``grid_columns``."""
    quality_level: float = 0.01
    """Shi-Tomasi quality level, relative to the CELL: a corner weaker than this fraction of the
    strongest corner on its cell's trackable pixels is ignored, so that a weakly textured door
    beside a busy wall still gets corners."""
    corner_noise_factor: float = 3.0
    """A corner is kept only where the image is textured this many times above the strongest
    corner that its own grey-level noise makes, at the detector's ``block_size`` (fine texture)
    or over the tracker's window ``lk_window_px`` (blurred or faint texture, whose small-block
    corners are weak but whose windows are well conditioned: Shi and Tomasi's criterion). The
    noise is measured on every frame: the smaller of the image's flattest blocks' Laplacian
    response (``features_allocation.image_noise_sigma``) and the median LK residual of the
    previous frame's tracks; both only overstate it (fine texture, interpolation)."""
    max_corner_eigen: float = 4e-4
    """The noise-relative floor at ``block_size`` is never above this (nor the window's above
    its noise-scaled equivalent): a corner this strong is texture for any sensor noise up to a
    sigma of 3 grey levels, whose strongest corner on a flat 640x480 image is 3.3e-4, however
    much fine texture makes the noise look larger. Full-contrast texture reaches 0.02-0.06."""
    min_corner_eigen: float = 1e-5
    """Absolute floor of a corner's strength (OpenCV's normalised minimum eigenvalue of the
    structure tensor, ``cv2.cornerMinEigenVal``) for images without noise."""
    min_eigen_ratio: float = 0.1
    """A corner is kept only where the smaller eigenvalue of the structure tensor over the
    tracker's window (``lk_window_px``) is at least this fraction of the larger. A point on an
    edge -- a block's border, a groove, a stripe -- is textured across the edge and barely along
    it: along it the track follows whatever fine structure holds it (texels, aliasing), which
    need not move with the surface. Measured on a drawer drawn by another renderer, 0.8 m away:
    corners of ratio 0.05 on the border between two texture blocks slid 2.5 px a frame along it,
    against the drawer's motion, and its body was born with 27 mm of false travel in 8 frames
    (its axis then 6 degrees off for good). 0 keeps every corner."""
    min_distance_px: float = 8.0
    """Minimum pixel distance between features, new ones and existing ones alike."""
    block_size: int = 5
    """Shi-Tomasi block size (pixels) of the structure tensor."""
    detect_min_free_fraction: float = 0.02
    """Detection runs only when at least this fraction of max_features (and at least one slot) is
    free, or a cell where motion shows is under its quota: it saves the corner detector, the
    costliest step, on frames that lost almost nothing."""

    # Attention to motion
    attention_factor: float = 3.0
    """Where motion shows, the quota is this many times the usual share of the area, so that a
    part that starts to move soon carries the features a body needs (``rigid_bodies.min_features``)
    even when it covers only a few percent of the image (2 % of 300 features is 6)."""
    attention_radius: float = 0.04
    """Motion shows within this fraction of the image width (a square of half side 26 px at 640
    px) around a feature whose motion evidence reaches ``attention_min_evidence``."""
    attention_extra_fraction: float = 0.3
    """While motion shows, up to this fraction of ``max_features`` more features may be alive (the
    attended pixels' extra quota goes above the budget); they are not culled for density."""
    attention_min_evidence: float = 1.5
    """A feature's motion evidence counts, with ``attention_decay``, the frames in which it was
    found off its prediction or named by level 2 as moving against the static body. Above 1, so
    that one stray track draws no features: a feature off its prediction once and then freed
    from the static body (or off twice) does."""
    attention_decay: float = 0.8
    """Per-frame decay of a feature's motion evidence (0.8: about five frames of memory)."""

    # Tracking (pyramidal Lucas-Kanade, cv2.calcOpticalFlowPyrLK)
    lk_window_px: int = 15
    """LK window side (pixels, odd)."""
    lk_pyramid_levels: int = 3
    """Highest pyramid level (0 = no pyramid)."""
    lk_max_iterations: int = 30
    """LK iterations per pyramid level."""
    lk_epsilon: float = 0.01
    """LK stops when the update is smaller than this (pixels)."""
    lk_min_eigen: float = 1e-4
    """LK fails a feature whose spatial gradient matrix has a smaller normalised minimum
    eigenvalue (untextured patch)."""
    fb_pyramid_levels: int = 1
    """Highest pyramid level of the backward (checking) track: it starts at the feature's
    previous position, where a good track ends, so it needs no coarse levels (halves its cost
    against ``lk_pyramid_levels`` = 3)."""
    fb_max_error_px: float = 1.0
    """A track whose backward track misses its start by more than this (pixels) is rejected."""
    residual_factor: float = 3.0
    """A track whose LK residual (mean absolute grey-level difference over the window) exceeds
    this many times the frame's median residual is rejected (a forward-backward-consistent false
    match on repetitive texture or an occluder; measured on the plane tests: true matches <= 7,
    false ones >= 21 grey levels)."""
    residual_floor: float = 10.0
    """The residual threshold is never below this (grey levels), so that noise-free frames, whose
    median residual is 0, do not reject good tracks."""
    appearance_min_similarity: float = 0.5
    """A track whose patch now correlates with its patch at detection by less than this (a
    Gaussian-weighted zero-mean normalised cross-correlation, ``features_appearance``) has slid
    over its surface and is dropped: frame-to-frame LK follows the moiré of aliased fine texture
    or a repetitive pattern, every step a good match, and a band of such features moves together
    like a body. -1 turns the test off."""
    appearance_radius_px: int = 7
    """Half side of the compared patches (7 -> 15x15, the LK window)."""
    gate_sigma: float = 3.0
    """Gate of a prediction: this many standard deviations of the projected prediction covariance
    (plus pixel noise); a feature found outside it is re-tracked without the prediction."""
    gate_min_px: float = 3.0
    """The gate radius is never smaller than this (pixels)."""
    border_px: int = 4
    """Features closer than this to the image border are dropped (their LK window is clipped)."""

    # Depth (masks, robust depth, covariance)
    depth_min_m: float = 0.1
    """Depths below this are treated as invalid (range of interest)."""
    depth_max_m: float = 10.0
    """Depths above this are treated as invalid (range of interest)."""
    depth_edge_abs_m: float = 0.02
    """A pixel is on a depth edge when the depth range of its 3x3 neighbourhood exceeds
    ``depth_edge_abs_m + depth_edge_sigmas * depth_noise_coeff * z**2``; isolated dropouts are
    filled from their neighbours first, and the boundary of a wider hole is an edge. The same
    limit tells a feature's depth-window inliers from its outliers."""
    depth_edge_sigmas: float = 6.0
    """Depth-noise standard deviations added to the depth-edge threshold, so that noise, which
    grows with z**2, is not taken for edges far away (the range of 9 noisy samples is about
    3 sigma, rarely above 5)."""
    detect_margin_px: int = 3
    """New features keep this many pixels more than ``depth_edge_dilate_px`` from depth edges and
    holes, so that the flicker of noisy edges does not drop them at once (hysteresis)."""
    depth_edge_dilate_px: int = 7
    """Depth edges and invalid depth are dilated by this many pixels before masking features.
    Keep it at least half the LK window: a window that straddles an edge whose far side moves
    differently drags the feature along (measured on the plane tests: 0.6 px drift at 5 px for a
    15 px window, none at 7 px)."""
    edge_tracking: bool = True
    """A tracked feature that lands within that band, its depth window clean, is refined over the
    pixels of its own surface (its depth in the previous frame) and kept where that succeeds
    (``levels/features_edges.py``): where a part leaves its carcass, a depth edge opens along its
    border, and the corners of its texture that meet the border are otherwise dropped as it starts
    to move. New features are still detected away from the band."""
    edge_min_own_share: float = 0.4
    """A feature beside a depth edge is kept when at least this share of its LK window lies on its
    own surface."""
    edge_min_texture: float = 4.0
    """A feature beside a depth edge is kept when its own pixels' texture (the smaller eigenvalue
    of their mean gradient outer product) is at least this many times the gradient noise variance:
    the own side alone must fix the feature in both directions."""
    depth_window_px: int = 2
    """Half side of the window whose median valid depth is a feature's depth (2 -> 5x5)."""
    depth_min_valid_fraction: float = 0.5
    """A feature whose depth window has fewer valid pixels than this fraction is rejected."""
    depth_inlier_fraction: float = 0.8
    """A feature's depth window straddles an edge, and the feature is rejected, when fewer than
    this fraction of its valid depths lie within the depth-edge threshold of their median. (The
    window's range would reject slanted surfaces: a floor seen at 1.5 m spans 2-5 cm in 5x5
    pixels.)"""
    depth_noise_coeff: float = 1.5e-3
    """Depth noise model of structured-light sensors: sigma_z = depth_noise_coeff * z**2 (m)."""
    pixel_sigma_px: float = 0.5
    """Pixel noise (standard deviation, pixels) of a tracked feature's position."""

    # Density policy (AVPED section 3.6, in 3D)
    density_radius_m: float = 0.05
    """Radius r of the sphere in which a feature's neighbours are counted (its density); at 1 m
    when ``density_depth_scaled``."""
    density_depth_scaled: bool = True
    """Scale the sphere with the feature's depth (radius r * z / 1 m, counted in the coordinates
    (x/z, y/z, ln z)), so that density measures crowding relative to what the camera resolves at
    that depth. With a fixed radius (the paper's), near
    surfaces -- the parts being manipulated -- count as crowded against the far background and
    are culled in its favour (on the plane test: 5 of 300 features on a rectangle covering 16 %
    of the image at half the background's depth)."""
    density_threshold_factor: float = 2.0
    """A feature is over-dense when its neighbour count exceeds ceil(factor / N * sum of counts);
    the paper's threshold is factor 2. Over-dense features are culled (``max_cull_fraction``); a
    candidate corner is over-dense, and never taken, when its count of EXISTING features exceeds
    the same threshold, and within a cell the candidates with the fewest existing neighbours are
    taken first. Candidates are never counted against each other: that would fill the finely
    textured, fronto-parallel fronts users point the camera at last (measured on a wardrobe door
    covering 14.5 % of the image: 3 of 300 features, against 156 for plain Shi-Tomasi)."""
    max_cull_fraction: float = 0.02
    """At most this fraction of max_features is culled for density per frame, so that level 2
    never loses a large share of its support at once. Coverage comes first: a feature is culled
    only from a cell holding more than its quota (rounded up), so that a static scene keeps its
    features and their ids."""


# ---------------------------------------------------------------------------------------------
# Level 2: rigid bodies (levels/rigid_bodies.py)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RigidBodiesConfig:
    """Level 2: one EKF per rigid body, RANSAC fallback, static environment, body birth."""

    min_features: int = 15
    """A segment needs at least this many features to become a body (seed 003)."""
    keep_features: int = 6
    """A body whose joint the joint level knows (a prismatic or revolute child of the static body)
    is measured freely (six degrees of freedom) while at least this many of its features are in
    view and they determine its rotation to ``birth_max_rotation_std_deg`` (not all on a line);
    otherwise it is corrected along its joint only (the joint displacement from level 3's
    prediction that its features fit). A part whose face turns away (a door dropping open, a lid
    lifted past vertical) loses most of its features before new ones on its other faces join it.
    Such a body is retired only once none of its features in view fixes it along its joint
    (``coast_frames``, ``along_joint_max_std_m``); any
    other body below ``min_features``, after ``retire_after_frames``, and it is reported until
    then while at least this many of its features follow it."""
    ransac_error_m: float = 0.02
    """Mean corrected feature error above which the RANSAC fallback re-estimates the motion."""
    seed: int = 0
    """Seed of every random choice of the level (RANSAC)."""
    use_ransac_fallback: bool = True
    """Re-estimate a body by RANSAC when its EKF correction fails (off only for ablations)."""
    ransac_iterations: int = 100
    """Number of 3-point samples of every RANSAC fit (body fallback, birth, camera motion)."""
    ransac_threshold_m: float = 0.01
    """Inlier distance of the body-fallback and birth RANSAC fits."""
    gate_chi2: float = 11.34
    """Squared Mahalanobis gate of a feature against a predicted body (chi-square, 3 dof, 99 %)."""
    hypothesis_tie_fraction: float = 0.02
    """Motion hypotheses whose inlier counts differ by at most this fraction of the body's features
    are ranked by likelihood instead."""
    accel_noise_rot: float = 1.0
    """Process noise: white angular-acceleration density of a body, rad/s^2 per sqrt(Hz)."""
    accel_noise_lin: float = 0.3
    """Process noise: white linear-acceleration density of a body, m/s^2 per sqrt(Hz)."""
    feature_model_std_m: float = 0.003
    """Model error added to every feature's covariance (tracking drift, body-coordinate error)."""
    max_independent_features: int = 30
    """Features are correlated, not independent exact measurements: a body's update carries at most
    the information of this many features."""
    huber_sigma: float = 2.0
    """Features whose residual exceeds this many standard deviations are down-weighted (Huber) in
    a body's update; 0 turns the robust weighting off."""
    pose_cov_floor_m: float = 0.003
    """Floor (1 sigma, m) added to every reported body-pose translation variance."""
    pose_cov_floor_deg: float = 1.0
    """Floor (1 sigma, degrees) added to every reported body-pose rotation variance."""
    reset_pose_std_m: float = 0.01
    """Translation std (m) of a body's pose covariance after birth or a RANSAC reset."""
    reset_pose_std_deg: float = 3.0
    """Rotation std (degrees) of a body's pose covariance after birth or a RANSAC reset."""
    reset_twist_std_lin: float = 0.3
    """Linear-velocity std (m/s) of a body's twist covariance after birth or a RANSAC reset."""
    reset_twist_std_rot: float = 1.0
    """Angular-velocity std (rad/s) of a body's twist covariance after birth or a RANSAC reset."""
    retire_after_frames: int = 10
    """A body of unknown joint below ``min_features`` in view for this many consecutive frames is
    retired, its features freed (a body with a known joint: ``coast_frames``); it may come back
    where it was last seen (a segment on its surface). Until then it is reported while it is
    measured from at least ``keep_features``, so that the joint level can learn its joint
    (which keeps it): a newborn part whose weak corners level 1 drops right after its birth
    would otherwise go unseen by the joint level and be retired."""
    coast_frames: int = 30
    """A body whose joint the joint level knows and of which no feature in view fixes it along
    that joint (none in view, or only features by its hinge: ``along_joint_max_std_m``) is
    coasted along the joint for up to this many frames before it is retired (and kept in the
    model out of view: ``report_lost``): a part hidden while it moves -- edge-on, behind a hand
    -- keeps its body, and the features that come into view on it join it where the joint has
    carried it. While features in view fix it, it is kept (a door at rest after turning away
    shows a few)."""
    along_joint_max_std_m: float = 0.01
    """A body corrected along a hinge only (too few features in view to fix its pose) counts
    as measured when those features fix the motion of its centre along the joint to this std
    (m); otherwise it is coasted, as with none in view (a slide: any feature measures it).
    Features by a door's hinge barely move as it turns: one 3 cm from the hinge with 3 mm of
    noise leaves the angle 6 degrees open, and followed, it reports the door still while it
    closes."""
    report_lost: bool = True
    """Keep a body retired after ``coast_frames`` in the model: it is reported (``in_view``
    false) at the pose it was last seen, its joint as it was last measured, while it is out of
    view. A door that ends edge-on, or whose face ends at a grazing angle where the sensor returns
    no depth, is still a door of the scene. Off: only the bodies level 2 tracks are reported."""
    max_feature_misses: int = 2
    """A feature outside its body's gate for more than this many consecutive frames is freed; a
    segment founding a body keeps a feature off its motion for no more than as many frames of
    its window (those frames count neither in the trajectory nor in its body coordinates)."""
    body_coordinate_memory: int = 5
    """Body-frame coordinates of a feature are the mean of its first this-many observations
    inside the gate (fixed afterwards, so that a body is not dragged by a feature leaving it)."""
    assign_window: int = 5
    """Frames of track a free feature needs before it can join a body. A feature detected on a
    part during a birth's window and tracked this long counts towards founding the body when it
    follows the trajectory that the older features fit."""
    assign_max_window: int = 20
    """Longest track (frames) over which a body's motion is tested against a free feature."""
    assign_confidence: float = 0.99
    """Chi-square confidence of the gate a free feature's track must pass to join a body."""
    assign_margin: float = 2.0
    """A free feature joins the best-explaining body only if the second best has a track
    chi-square at least this many times larger (else it stays free: ambiguous)."""
    history_frames: int = 30
    """Frames of feature history kept (the longest window a birth trajectory can span)."""
    segment_every: int = 5
    """Frames between two segmentations (AVPED) of the free and static features."""
    birth_min_translation_m: float = 0.03
    """A segment must have moved at least this far (centroid) or rotated ``birth_min_rotation_deg``
    over the window to become a body."""
    birth_min_rotation_deg: float = 6.0
    """See ``birth_min_translation_m``."""
    birth_max_rotation_std_deg: float = 1.0
    """A segment founds a body only when its features determine its rotation to this (deg, 1
    sigma, from their noise and their spread about their principal axis): features along a line
    (a door's edge) leave the rotation about it free, and the errors a newborn starts with stay
    in its members' coordinates. Such a segment waits for more features. A body with a known
    joint whose features in view do not meet it is corrected along its joint only
    (``keep_features``)."""
    link_m: float = 0.08
    """Features of one body are connected at this spacing (m), or at ``link_spacing`` times their
    median nearest-neighbour distance if larger: a newborn body keeps the largest group of its
    consensus in which every feature lies this near another (a neighbouring part moving alike for
    a few frames is left out), and a free feature joins a moving body only this near one of its
    features or of the surface it has held."""
    link_spacing: float = 3.0
    """See ``link_m``: the link in units of the features' median nearest-neighbour distance."""
    birth_max_per_segment: int = 3
    """Rigid groups tried within one segment (a segment may hold static points and moving parts)."""
    birth_velocity_frames: int = 3
    """A newborn body's twist is the mean over its last this-many frames of trajectory."""
    camera_threshold_m: float = 0.02
    """Inlier distance of the camera-motion RANSAC over the static features."""
    camera_min_features: int = 12
    """Fewer static inliers than this and the camera pose is extrapolated (constant velocity)."""
    camera_predicted_share: float = 0.95
    """When the extrapolated camera pose puts at least this share of the static features' weight
    within their gates, the camera's refinement starts from it and its RANSAC is skipped (a
    static or smoothly moving camera, most frames); above 1, RANSAC runs every frame."""
    camera_coverage_cell: float = 0.1
    """The camera's consensus is the largest share of the VIEW, not of the features: each static
    feature weighs 1 / the features in its cell of viewing directions, cells this wide in x/z and
    y/z (0.1: about 50 px at fx = 525). A finely textured part holding most features in front
    of plain walls then cannot carry the camera with it when it moves; 0 counts features."""
    camera_coverage_depth: bool = True
    """The share of the view is measured on the depth image too: a cell of the view that holds
    no feature but sees a surface is counted for the occupied cell nearest to it in space, so
    that a few features on plain walls weigh as much of the view as the walls cover (a
    textured part in a bare room holds most features, not most of the view)."""
    camera_depth: bool = True
    """Refine the estimated camera pose on the depth image (``levels/camera_depth.py``): every
    ``camera_depth_step``-th pixel aligned point to plane onto a reference depth image, with the
    static features' residuals. The planes of bare walls and floors fix the camera's turn that
    features crowded into one part of the view leave loose."""
    camera_depth_step: int = 8
    """Pixels between the depth samples of the camera's refinement (8: 80 x 60 at 640 x 480)."""
    camera_depth_samples: float = 500.0
    """The depth samples carry at most the information of this many independent ones (their
    errors are correlated over a surface; about one in ten of 4,800 samples)."""
    camera_depth_gate_sigmas: float = 3.0
    """Tukey limit of a depth sample's distance to the reference's plane, in its noise (depth
    noise plus ``feature_model_std_m``): samples on moving parts and disocclusions drop out."""
    camera_depth_noise_coeff: float = 1.5e-3
    """Depth noise of the camera's refinement: sigma_z = camera_depth_noise_coeff * z**2 (m), as
    level 1's ``depth_noise_coeff``."""
    camera_depth_keyframe_share: float = 0.5
    """When fewer than this share of a frame's depth samples land on the reference's valid
    samples (the camera moved on), the frame, its pose measured by the features and refined,
    becomes the reference."""
    free_space: bool = True
    """A free feature in front of the static scene's first surface (the first frame's depth, by
    more than ``free_space_margin_m`` and ``free_space_sigmas``) does not join the static body:
    it lies in space that was seen empty, so it is on something that moved there -- a part that
    has stopped, whose features' motion cannot tell it from the static scene
    (``levels/free_space.py``)."""
    free_space_window_px: int = 2
    """Half side of the window the first surface is read over: a window with an invalid pixel,
    or whose depths span more than the margin (a depth edge of the first view), decides nothing,
    so that a static point by such an edge, projected a pixel or two off by the camera's error
    (2 px: 0.2 degrees at 525 px focal length), is not taken for one in front. A wider window
    decides less near the first view's edges: 4 px lost two of the tiny scenes' bars (a lid's
    other face rising in front of its box's edges joined the static body)."""
    free_space_margin_m: float = 0.03
    """A point is in front of the first surface by at least this much (and a window of the
    first view is one surface when its depths span less)..."""
    free_space_sigmas: float = 6.0
    """... plus this many depth-noise standard deviations (``camera_depth_noise_coeff``)."""
    depth_faces: bool = True
    """Found and track bodies on their depth where their texture gives too few features
    (``levels/depth_faces.py``): a region of depth samples in front of the first surface
    (``free_space``) that no body claims and that lies on planes is a moving part; each frame
    the planes of its region measure its pose, the least motion that lays its faces on them."""
    face_step_px: int = 4
    """Pixels between the depth samples the faces are sought and measured on (4: 160 x 120 at
    640 x 480)."""
    face_min_samples: int = 150
    """A region of at least this many samples in front founds a body (150 at 4 px: 2,400
    pixels, 0.8 % of a 640 x 480 image)."""
    face_keep_samples: int = 30
    """A body's region measures its pose with at least this many samples on its planes, and a
    plane holds at least this many."""
    face_plane_share: float = 0.7
    """At least this share of a region's samples lies on its planes (up to three: a box's front
    and sides); a hand or a crumpled cloth does not make a face."""
    face_plane_sigmas: float = 3.0
    """A sample is on a plane within this many of its depth noise (``camera_depth_noise_coeff``
    and ``feature_model_std_m``)."""
    face_fit_sigmas: float = 2.0
    """A plane is fitted on its samples within this many of the depth noise alone (without
    ``feature_model_std_m``): what stands a centimetre or two proud of a face (a handle, the
    frame a door is set in) does not tilt it."""
    face_curved_ratio: float = 0.8
    """... and they are not curved: a quadratic surface leaves at least this share of the RMS
    of their distances to the plane (noise leaves nearly all of it, whatever its level; a ball's
    cap cut by the tolerance leaves a third)."""
    face_birth_normal_deg: float = 1.0
    """A region founds a body only when its largest plane's normal is known to this (one sigma,
    from the samples' noise and the plane's narrowest spread): a strip along a part's edge
    a few millimetres wide has a tilt across it that is noise."""
    face_search_samples: int = 4
    """A body's region is sought among the regions in front that overlap its last footprint
    widened by this many samples (16 px at 4 px: a part turning or sliding fast)."""
    face_match_deg: float = 8.0
    """A face is found again in a plane within this angle of where the prediction puts it (a
    door turning 90 degrees a second turns 3 degrees a frame)..."""
    face_match_m: float = 0.05
    """... among the samples within this distance (plus their noise) of the predicted plane."""
    face_rest_max_deg: float = 60.0
    """A body founded on its depth starts at rest, on the first surface behind its samples
    (its motion until then, the least one from that plane to its own), when that surface is one
    plane within this angle of its own; else at its founding."""
    face_rest_max_m: float = 0.3
    """... and when that motion moves none of its samples further than this: a part is founded a
    few frames after it came in front (a door 1 m wide turned 15 degrees moves its free edge
    26 cm); one that moved further came from elsewhere."""
    face_max_features: int = 15
    """A region holding this many features (of any body, free or static) is left to them: the
    segmenter founds the part from their motion. With 8, a 160 x 120 lid whose region held 13
    kept its revolute joint (its depth body, founded first, is typed disconnected), but the
    randomised suite's seeds 0 and 7 (8 or more features on their regions) were not found."""
    face_claim_features: int = 3
    """A region in front holding this many features of a body is that body's: no new body is
    founded on it."""


# ---------------------------------------------------------------------------------------------
# AVPED segmentation (levels/segmentation/avped.py)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AvpedConfig:
    """AVPED online motion segmentation; defaults from the paper unless noted."""

    mu: float = 0.75
    """Label-spreading weight (eq. 10): how much the graph overrides the previous labels."""
    alpha: float = 50.0
    """Neighbour weight decay (1/m) for initialising a new point's row (eq. 13)."""
    rank: int = 3
    """Least rank l of the spectrum folded back into the AVPED matrix (section 3.7); the rank used
    is max(rank, number of segments), since l dimensions separate at most l + 1 segments."""
    tau: float = 0.6
    """Normalised-cut cost below which a segment is split (section 3.4)."""
    beta: float = 0.275
    """Weight of AVPED against biharmonic distance in the structure MST (eq. 11)."""
    gamma_scale: float = 0.1353352832366127
    """RBF width factor: gamma = gamma_scale / N^2 * sum(AVPED) (paper: e^-2)."""
    gamma_floor_m: float = 0.001
    """Least RBF width gamma (m of accumulated motion), so that a static scene, whose AVPED is only
    residual noise, does not make every tiny difference a cut (not in the paper)."""
    gamma_max_m: float = 0.002
    """Cap of gamma (m; 0: no cap)."""
    sample_period_s: float = 1.0
    """Sampling period t_s dividing the increments (eq. 2); a constant scale of the AVPED, 1 keeps
    it in metres of accumulated relative motion."""
    smoothing: float = 0.2
    """Weight of the newest distance in the per-pair exponential average that the accumulation
    runs on (1 = raw distances as in the paper); averaging shrinks the noise by
    sqrt(smoothing / (2 - smoothing)) (not in the paper)."""
    deadband_sigmas: float = 3.0
    """Half-width of the per-pair dead-band, in standard deviations of the change of the averaged
    distance: changes inside it are taken as noise and not accumulated (not in the paper)."""
    depth_noise: float = 1.5e-3
    """k of the depth noise model sigma_z = k z^2 (m^-1), z the points' third coordinate, used
    when ``update`` is given no per-point noise (structured-light sensors)."""
    lateral_noise: float = 1e-3
    """Lateral noise per metre of depth, sigma_xy = lateral_noise * z (about half a pixel at
    f = 525 px), plus ``noise_floor_m``."""
    noise_floor_m: float = 1e-3
    """Tracking noise added to every point's sigma whatever its depth (m)."""
    adapt_noise: bool = True
    """Measure the distance noise online and widen the dead-band when it exceeds the model (not
    in the paper)."""
    warmup_frames: int = 10
    """Frames a new point is averaged before its pairs start to accumulate (not in the paper)."""
    inherit_frames: int = 0
    """When positive, a new point's inherited row (eq. 13) fades out linearly over its first
    frames, leaving its own accumulation (not in the paper); 0 keeps it for good, as the paper.
    Fading over 30 frames lost every part of the synthetic scenes whose points were all replaced
    after the part had stopped (1 segment instead of 2 on drawer, door and lid at 1 % loss)."""
    init_neighbours: int = 8
    """Nearest existing points whose rows initialise a new point's row (eq. 13)."""
    min_segment_points: int = 10
    """A normalised cut that leaves fewer points on one side is not made."""
    max_segments: int = 24
    """No more segments than this are created."""
    similarity: str = "avped"
    """What the RBF similarity (eq. 8) is taken of: "embedding" (the paper: distances in the MDS
    embedding Z) or "avped" (the AVPED d~_ij itself, the soft form of eq. 4)."""
    cut_search: bool = True
    """Split a label's second eigenvector where the normalised cut costs least (Shi and Malik)
    rather than at its mean (the paper)."""
    respread: int = 0
    """Label-spreading passes run again after the cuts, with the cut labels as prior."""
    merge_avped_m: float = 0.003
    """Segments whose mean AVPED to each other is below this (m) are merged after the cuts: they
    did not move relative to each other beyond the noise (not in the paper; 0 disables)."""
    fold_back: bool = False
    """Replace the AVPED matrix by its rank-l reconstruction at every clustering (section 3.7)."""
    biharmonic_neighbours: int = 8
    """Neighbours per point of the graph the biharmonic distance is computed on."""
    biharmonic_modes: int = 30
    """Lowest non-zero Laplacian eigenpairs spanning the biharmonic distance."""
    seed: int = 0
    """Seed of the eigen-solvers' start vectors (the only random choice of the segmenter)."""


@dataclass(frozen=True)
class LleConfig:
    """LLE k-wise spectral segmentation (levels/segmentation/lle.py, seed "robust spectral 3D
    body-part segmentation along time"); defaults from the paper unless noted."""

    neighbours: int = 10
    """Neighbours k of the locally linear embedding (the paper's example: k = 10, d = 3)."""
    dimensions: int = 3
    """Least dimension d of the embedding; it grows to the number of segments (section 5.2:
    d close to the expected number of clusters works best)."""
    regularisation: float = 1e-3
    """Tikhonov term of the local Gram matrices, relative to their trace (LLE's usual choice
    when k exceeds the input dimension)."""
    window_frames: int = 60
    """Frames of trajectory each point's LLE input spans (not in the paper, which embeds one
    frame's shape: a window of 1 frame is the paper's input)."""
    samples: int = 12
    """Frames sampled evenly in the window for the input vectors."""
    motion_weight: float = 3.0
    """Weight of a point's displacements over the window against its current position in the
    LLE input: x(t) and motion_weight * (x(s) - x(t)) for the sampled s (not in the paper,
    whose voxel shapes carry no motion)."""
    triads_per_pair: int = 12
    """Third points sampled per pair for the clique averaging of the 3-wise hypergraph (the
    paper approximates it by least squares over all triads; sampling is Agarwal et al.'s)."""
    max_segments: int = 12
    """No more clusters than this."""
    min_segment_points: int = 10
    """A cluster with fewer points is absorbed by the segment whose motion explains its points
    best."""
    merge_sigmas: float = 3.0
    """Two segments merge when one rigid motion explains both over the window: the 90th
    percentile of their points' rms residual stays below this many noise standard deviations
    (not in the paper: its clusters follow the shape, a rigid part may span several)."""
    depth_noise: float = 1.5e-3
    """k of the depth noise model sigma_z = k z^2 (m^-1) of the points' third coordinate."""
    lateral_noise: float = 1e-3
    """Lateral noise per metre of depth."""
    noise_floor_m: float = 1e-3
    """Tracking noise added to every point's sigma whatever its depth (m)."""
    seed: int = 0
    """Seed of the triad sampling (the only random choice of the segmenter)."""


@dataclass(frozen=True)
class SubspaceConfig:
    """Trajectory-subspace segmentation by Local Subspace Affinity (levels/segmentation/
    subspace.py; Yan and Pollefeys' LSA, the best of the three methods of the multi-view stereo
    seed); defaults from LSA unless noted."""

    neighbours: int = 8
    """Nearest trajectories (by angle) spanning each point's local subspace."""
    max_local_rank: int = 4
    """Largest local subspace dimension: the trajectories of one rigid body span rank 4
    ([R_t t_t] [p; 1]); smaller ranks are chosen by the noise level (planar patches: 3)."""
    window_frames: int = 60
    """Frames of trajectory in the trajectory matrix (the paper keeps every frame; a sliding
    window makes the segmenter online)."""
    samples: int = 15
    """Frames sampled evenly in the window (rows of the trajectory matrix: 3 per frame)."""
    homogeneous_m: float = 0.4
    """Constant coordinate (m) appended to every trajectory row. With a static camera the static
    body's trajectories span rank 3, nested in the span of any body that only translates; the
    constant makes every rigid body rank 4 (not in LSA)."""
    groups: int = 10
    """Groups of the spectral clustering, more than the parts expected: groups of one rigid
    body are merged again by their common motion (LSA takes the number as known)."""
    min_segment_points: int = 10
    """A group with fewer points is absorbed by the segment whose motion explains it best."""
    merge_sigmas: float = 3.0
    """Two segments merge when one rigid motion explains both over the window (as in
    ``[segmentation.lle]``): local subspaces of planar patches on different planes of one body
    differ, so the spectral groups can split a rigid body (not in LSA)."""
    depth_noise: float = 1.5e-3
    """k of the depth noise model sigma_z = k z^2 (m^-1) of the points' third coordinate."""
    lateral_noise: float = 1e-3
    """Lateral noise per metre of depth."""
    noise_floor_m: float = 1e-3
    """Tracking noise added to every point's sigma whatever its depth (m)."""


@dataclass(frozen=True)
class DelaunayConfig:
    """Delaunay edge-deviation baseline (levels/segmentation/delaunay.py, seed 002)."""

    threshold_m: float = 0.02
    """Std of an edge's 3D length (m) from which it is non-rigid (the paper: 20 mm)."""
    min_history: int = 10
    """Frames both ends of an edge must have been seen together for it to be judged."""


SEGMENTATION_METHODS = ("avped", "lle", "subspace", "delaunay")
"""The segmenters that can seed bodies (``[segmentation] method``)."""


@dataclass(frozen=True)
class SegmentationConfig(AvpedConfig):
    """The segmentation that seeds new bodies: the method, AVPED's settings (in the table
    itself) and the other methods' settings (sub-tables)."""

    method: str = "avped"
    """Segmenter of the free and static features: "avped" (seed 000, the default), "lle" (LLE
    k-wise spectral clustering), "subspace" (local subspace affinity of trajectories) or
    "delaunay" (the Delaunay edge baseline); the settings above are AVPED's."""
    lle: LleConfig = field(default_factory=LleConfig)
    """Settings of method "lle"."""
    subspace: SubspaceConfig = field(default_factory=SubspaceConfig)
    """Settings of method "subspace"."""
    delaunay: DelaunayConfig = field(default_factory=DelaunayConfig)
    """Settings of method "delaunay"."""

    def __post_init__(self) -> None:
        if self.method not in SEGMENTATION_METHODS:
            raise ConfigError(
                f"[segmentation] method must be one of {', '.join(SEGMENTATION_METHODS)}, "
                f"got {self.method!r}"
            )


# ---------------------------------------------------------------------------------------------
# Level 3: joints (levels/joints.py)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JointsConfig:
    """Level 3: joint filters per body pair, model selection, tree, batch refinement."""

    refine: bool = True
    """Batch-refine every non-rigid tree joint with gtsam at the end of a run."""
    max_history: int = 3000
    """Most relative-pose measurements a pair keeps for its fits and the batch refinement
    (100 s at 30 frames/s); beyond it the older half is thinned to every other measurement, so
    a long stream runs in bounded memory and the whole motion stays represented."""
    rot_floor_deg: float = 1.0
    """Rotation std (deg) added to every relative-pose covariance: a pose fitted to many features
    has a sub-millimetre covariance that would make every innovation look like an outlier."""
    pos_floor_m: float = 0.003
    """Translation std (m) added to every relative-pose covariance (see ``rot_floor_deg``)."""
    memory_frames: float = 60.0
    """Bounded memory of model selection: scores decay by ``1 - 1/memory_frames`` per frame, so a
    pair can change its mind. The kinematic tree uses the undecayed whole-history scores."""
    disconnected_prior_nats: float = 3.0
    """Prior log odds of a connected pair against a disconnected one when a pair is first seen
    (a pair at rest is rigid until its motion says otherwise); it fades with the memory."""
    occam_nats: float = 0.05
    """Occam penalty per static joint parameter per frame (nats); prismatic has 2, revolute 4."""
    outlier_prob: float = 0.03
    """Weight of the outlier density in every model's likelihood (expected outlier rate)."""
    outlier_rot_deg: float = 45.0
    """Full width (deg) per rotation axis of the outlier density: one uniform density shared by
    all four models, so that a gross pose costs each of them the same."""
    outlier_pos_m: float = 0.3
    """Full width (m) per translation axis of the shared outlier density (relative poses)."""
    flip_prob: float = 0.03
    """Weight, in a pose's likelihood, of an orientation alone gone wrong (a marker read from its
    wrong side for a frame): the rotation then comes from the shared outlier density and the
    position alone from the model, which it updates (0 turns this off)."""
    acc_lin_m_s2: float = 1.0
    """Random linear acceleration (spectral density sqrt, m/s^1.5) of joint values and of the free
    motion: the same for both, so a joint with fewer free directions predicts better."""
    acc_ang_rad_s2: float = 3.0
    """Random angular acceleration (spectral density sqrt, rad/s^1.5), as ``acc_lin_m_s2``."""
    axis_walk_rad: float = 0.0005
    """Random walk of a joint axis direction (rad/sqrt(s)). Small: an axis is fixed in its parent,
    and a larger walk lets a prismatic filter pivot about its start to follow an arc."""
    point_walk_m: float = 0.0005
    """Random walk of a revolute axis point (m/sqrt(s))."""
    free_lin_speed_m_s: float = 0.3
    """Prior std of the free motion's initial linear velocity (m/s)."""
    free_ang_speed_rad_s: float = 1.0
    """Prior std of the free motion's initial angular velocity (rad/s)."""
    init_sigmas: float = 3.0
    """A joint filter starts once two measurements in a row move beyond this many noise sigmas."""
    min_init_travel_m: float = 0.01
    """... and above this translation (m)."""
    min_init_angle_deg: float = 3.0
    """... and, for a revolute filter on relative poses, above this rotation (deg)."""
    curvature_sigmas: float = 2.0
    """With positions only, a revolute filter starts once a circle fits the path better than a
    line at the confidence of this many sigmas (before that its centre is undefined), and a path
    curves (for ``min_arc_deg``) past the same test. The circle adds two parameters to the line
    (a curvature and the orientation of its plane), so the gain is held to the two-parameter
    chi-square threshold of that confidence (6.18 at 2 sigmas, passed by 4.6 % of straight
    paths), not to ``sigmas^2``. Only a gate: the swept angle decides between a slide and a swing
    (an arc of 35 cm radius under 2 mm of noise passes it after about 16 deg)."""
    reinit_rejections: int = 6
    """A joint filter that rejects this many measurements in a row as outliers restarts."""
    restart_margin_nats: float = 3.0
    """A joint filter restarted after a run of rejections resumes this far below the free motion's
    score (a newly started one resumes level with it: until its motion was identifiable only the
    free motion could describe it)."""
    jump_prob: float = 0.02
    """Weight of the jump component of the likelihood: a sudden change of a joint value (or of the
    free motion's pose) between sparse or jerky samples, predicted along the model's own freedom,
    so a joint explains a jump along its axis far better than a free motion does."""
    jump_lin_m: float = 0.2
    """Std of a translation jump (m)."""
    jump_ang_deg: float = 30.0
    """Std of a rotation jump (deg)."""
    min_travel_m: float = 0.015
    """Prismatic may beat rigid only once its observed travel range exceeds this (m) and
    ``eligible_sigmas`` position sigmas: tiny motions keep a pair rigid."""
    min_angle_deg: float = 3.0
    """On relative poses, revolute may beat the simpler models only once its swept angle exceeds
    this (deg) and ``eligible_sigmas`` rotation sigmas: a small rotation is not a slide."""
    min_arc_deg: float = 12.0
    """With positions only, revolute may beat prismatic only once its arc sweeps this (deg): a
    real drawer bends by several noise sigmas over its travel (circles of 4-15 m radius sweeping
    under 7 deg) while doors sweep 58-84 deg: the swept angle separates them, not the residual."""
    eligible_sigmas: float = 3.0
    """Noise sigmas a joint's range must exceed before it may beat the simpler models."""
    ineligible_margin_nats: float = 3.0
    """A model not yet eligible scores at most this far below the best simpler model."""
    tree_tie_nats: float = 0.5
    """Edge costs within this of each other are ties, resolved towards the shallower tree."""
    track_rot_floor_deg: float = 0.3
    """``rot_floor_deg`` for pose tracks, whose noise is estimated from the track itself (the
    larger of the two is used). Lower than the body floor: an estimated noise needs no margin
    against over-confident covariances, and a 1 deg floor on a track with 0.5 deg of noise hides
    a rotation of 4 deg (a small swing would be called a slide)."""
    track_pos_floor_m: float = 0.003
    """``pos_floor_m`` for pose tracks (see ``track_rot_floor_deg``)."""
    track_rate_hz: float = 30.0
    """Frame rate assumed for pose tracks without timestamps."""
    process_scales: tuple[float, ...] = (1.0, 8.0)
    """Scales of ``acc_lin_m_s2`` / ``acc_ang_rad_s2`` among which every model's process noise is
    learned from the track (one filter per scale; the model predicts with their mixture,
    weighted by their posterior): how hard a part is pushed is not known beforehand, and a
    single setting would decide between a fast free motion and a joint."""
    process_switch: float = 0.01
    """Share of the scales' weight redistributed uniformly every measurement, so that a part at
    rest that starts moving is not held to the scale of its rest."""
    refine_huber_k: float = 1.345
    """Huber threshold (in sigmas per residual component) of the batch refinement's robust loss;
    a d-dimensional residual is down-weighted once its whitened norm exceeds ``k sqrt(d)``."""
    refine_max_iterations: int = 50
    """Levenberg-Marquardt iteration limit of the batch refinement."""


# ---------------------------------------------------------------------------------------------
# The pipeline (omip_py/pipeline.py)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PipelineConfig:
    """The per-frame loop that wires the levels."""

    static_camera: bool = False
    """Take the camera as static (skip the camera-motion estimate)."""
    use_joint_prediction: bool = True
    """Feed level 3's kinematic predictions down to level 2 (off only for ablations)."""
    use_feature_prediction: bool = True
    """Feed level 2's feature predictions down to level 1 (off only for ablations)."""
    use_tf: bool = True
    """Take the camera pose from the recording's TF when it has one (else it is estimated from
    the static environment)."""


@dataclass(frozen=True)
class Config:
    """Every setting of a run, one table per level."""

    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    rigid_bodies: RigidBodiesConfig = field(default_factory=RigidBodiesConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    joints: JointsConfig = field(default_factory=JointsConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)


def config_to_dict(config: Config) -> dict[str, Any]:
    """Plain dict of every setting (for result.json)."""
    return dataclasses.asdict(config)


def _build(cls: type, table: dict[str, Any], where: str) -> Any:
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise ConfigError(
            f"unknown setting(s) {', '.join(unknown)} in [{where}]; "
            f"known: {', '.join(sorted(names))}"
        )
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        default = getattr(cls(), key)
        if dataclasses.is_dataclass(default):
            if not isinstance(value, dict):
                raise ConfigError(f"[{where}.{key}] must be a table")
            kwargs[key] = _build(type(default), value, f"{where}.{key}")
            continue
        if isinstance(default, str) and not isinstance(value, str):
            raise ConfigError(f"[{where}] {key} must be a string, got {value!r}")
        if isinstance(default, bool) and not isinstance(value, bool):
            raise ConfigError(f"[{where}] {key} must be true or false, got {value!r}")
        if isinstance(default, (int, float)) and not isinstance(default, bool):
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ConfigError(f"[{where}] {key} must be a number, got {value!r}")
            value = type(default)(value)
        if isinstance(default, tuple) and isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    return cls(**kwargs)


def config_from_dict(data: dict[str, Any]) -> Config:
    """Config from nested dicts (unknown keys are an error)."""
    tables = {f.name: f for f in dataclasses.fields(Config)}
    unknown = sorted(set(data) - set(tables))
    if unknown:
        raise ConfigError(
            f"unknown table(s) {', '.join(unknown)}; known: {', '.join(sorted(tables))}"
        )
    parts = {}
    for name, f in tables.items():
        table = data.get(name, {})
        if not isinstance(table, dict):
            raise ConfigError(f"[{name}] must be a table")
        parts[name] = _build(f.default_factory().__class__, table, name)  # type: ignore[misc]
    return Config(**parts)


def load_config(path: str | Path) -> Config:
    """Load a TOML configuration file.

    Raises:
        ConfigError: the file is missing, is not TOML, or names unknown settings.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as err:
        raise ConfigError(f"config file {path} does not exist") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config file {path} is not valid TOML: {err}") from err
    return config_from_dict(data)


def describe_fields() -> list[tuple[str, str, Any, str]]:
    """Every setting as (table, name, default, meaning), read from the field docstrings above.

    Used to document the configuration (README, ``omip-py run --print-config``).
    """
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(inspect.getmodule(Config)))
    docs: dict[tuple[str, str], str] = {}
    for node in tree.body:
        if not isinstance(node, ast.ClassDef):
            continue
        body = node.body
        for stmt, nxt in zip(body, body[1:] + [None], strict=True):
            if (
                isinstance(stmt, ast.AnnAssign)
                and isinstance(stmt.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(getattr(nxt, "value", None), ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[(node.name, stmt.target.id)] = " ".join(nxt.value.value.split())
    rows: list[tuple[str, str, Any, str]] = []

    def meaning_of(cls: type, name: str) -> str:
        # An inherited setting is documented in the class that declares it.
        for base in cls.__mro__:
            if (base.__name__, name) in docs:
                return docs[(base.__name__, name)]
        return ""

    def add(table: str, cls: type) -> None:
        nested = []
        for f in dataclasses.fields(cls):
            default = getattr(cls(), f.name)
            if dataclasses.is_dataclass(default):
                nested.append((f"{table}.{f.name}", type(default)))
                continue
            rows.append((table, f.name, default, meaning_of(cls, f.name)))
        for name, sub in nested:
            add(name, sub)

    for table in dataclasses.fields(Config):
        add(table.name, table.default_factory().__class__)  # type: ignore[misc]
    return rows


def config_toml(config: Config | None = None) -> str:
    """A TOML file of every setting with its meaning as a comment (defaults when None)."""
    config = config or Config()
    values = config_to_dict(config)
    lines: list[str] = []
    current = None
    for table, name, _default, meaning in describe_fields():
        if table != current:
            lines.append(f"\n[{table}]")
            current = table
        scope: Any = values
        for part in table.split("."):
            scope = scope[part]
        value = scope[name]
        lines.append(f"# {meaning}")
        if value is None:
            lines.append(f"# {name} = (not set)")
            continue
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, str):
            text = f'"{value}"'
        elif isinstance(value, (list, tuple)):
            text = "[" + ", ".join(str(v) for v in value) + "]"
        else:
            text = repr(value)
        lines.append(f"{name} = {text}")
    return "\n".join(lines).lstrip() + "\n"


def config_markdown() -> str:
    """docs/configuration.md: every setting, its default and meaning, one table per section."""
    titles = {
        "features": "Level 1, features",
        "rigid_bodies": "Level 2, rigid bodies",
        "segmentation": "segmentation (body birth): the method, and AVPED's settings",
        "segmentation.lle": "LLE k-wise spectral segmentation (method \"lle\")",
        "segmentation.subspace": "trajectory-subspace segmentation (method \"subspace\")",
        "segmentation.delaunay": "Delaunay edge baseline (method \"delaunay\")",
        "joints": "Level 3, joints",
        "pipeline": "Pipeline",
    }
    lines = [
        "# Configuration reference",
        "",
        "Every setting of `omip-py run --config FILE.toml`, with its default. "
        "`omip-py run --print-config` prints the same as a TOML file to start from. "
        "This file is generated from `omip_py/config.py` (`omip_py.config.config_markdown()`); "
        "a test keeps it in step.",
    ]
    current = None
    for table, name, default, meaning in describe_fields():
        if table != current:
            lines += ["", f"## `[{table}]` — {titles.get(table, table)}", "",
                      "| setting | default | meaning |", "| --- | --- | --- |"]
            current = table
        shown = "(not set)" if default is None else repr(default).replace("|", "\\|")
        lines.append(f"| `{name}` | `{shown}` | {meaning.replace('|', chr(92) + '|')} |")
    return "\n".join(lines) + "\n"
