"""Synthetic scenes as real sensors see them: a depth camera apart from the colour camera, and a
distorting lens.

``render_two_cameras`` renders the colour camera and, from the same scene at the same moments, a
depth camera of its own (another pose, focal length and size), as a RealSense or a Kinect records
them before registration; the colour camera's own depth rendering is the registered reference.
``render_distorted`` renders a scene through a lens with distortion: a wider pinhole rendering
resampled at the distorted pixel positions (colour bilinear, depth nearest: a depth along the
optical axis does not change when its ray is only renamed).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from omip_py.estimator import CameraIntrinsics, Frame
from omip_py.synth.options import SynthOptions
from omip_py.synth.render import FrameTruth, Renderer
from omip_py.synth.scenes import get_scene

__all__ = ["render_two_cameras", "render_distorted"]


def render_two_cameras(name: str, options: SynthOptions, depth_size: tuple[int, int],
                       depth_focal: float, T_colour_depth: np.ndarray
                       ) -> Iterator[tuple[Frame, Frame, FrameTruth]]:
    """Render a scene from a colour camera and a separate depth camera.

    Args:
        name: a scene of ``omip_py.synth.list_scenes()``.
        options: the colour camera's rendering (its noise, seed, motion).
        depth_size: (width, height) of the depth camera; its principal point is the centre.
        depth_focal: the depth camera's focal length (pixels).
        T_colour_depth: (4, 4) pose of the depth camera in the colour camera.

    Yields:
        (colour frame, depth frame, truth) per frame: the colour frame carries the colour image
        and the colour camera's own (registered) depth rendering; the depth frame carries the
        depth camera's depth image and intrinsics.
    """
    scene = get_scene(name, options.seed)
    colour = Renderer(scene, options)
    depth_options = replace(options, width=depth_size[0], height=depth_size[1], fx=depth_focal,
                            fy=depth_focal, seed=options.seed + 1)
    motion = replace(colour.motion, T_w_ck=colour.motion.T_w_ck @ np.asarray(T_colour_depth))
    depth = Renderer(scene, depth_options, motion=motion)
    for k in range(colour.n_frames):
        frame, truth = colour.render(k)
        depth_frame, _ = depth.render(k)
        yield frame, depth_frame, truth


def render_distorted(name: str, options: SynthOptions, model: str, coeffs: list[float],
                     margin: float = 0.35) -> Iterator[tuple[Frame, FrameTruth]]:
    """Render a scene through a distorting lens of the camera of ``options``.

    Args:
        name: a scene of ``omip_py.synth.list_scenes()``.
        options: the camera (focal length, size) and rendering.
        model, coeffs: the lens (see ``omip_py.io.camera_model``).
        margin: how much wider (share of the size) the pinhole rendering is, so that the
            distorted image's corners stay inside it.

    Yields:
        (frame, truth): the distorted colour and depth images with ``DistortedIntrinsics``;
        truth holds the pinhole rendering's labels and depth resampled the same way.
    """
    import cv2

    from omip_py.io.camera_model import with_distortion

    W, H = options.width, options.height
    Wb, Hb = int(round(W * (1 + margin))) // 2 * 2, int(round(H * (1 + margin))) // 2 * 2
    wide = replace(options, width=Wb, height=Hb)
    lens = with_distortion(options.intrinsics, model, coeffs)
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    if hasattr(lens, "undistort_normalised"):
        xn = lens.undistort_normalised(np.stack([u.ravel(), v.ravel()], axis=1))
    else:
        xn = np.stack([(u.ravel() - lens.cx) / lens.fx, (v.ravel() - lens.cy) / lens.fy], 1)
    pin: CameraIntrinsics = wide.intrinsics
    map_x = (pin.fx * xn[:, 0] + pin.cx).reshape(H, W).astype(np.float32)
    map_y = (pin.fy * xn[:, 1] + pin.cy).reshape(H, W).astype(np.float32)
    map_x[~np.isfinite(map_x)] = -1
    map_y[~np.isfinite(map_y)] = -1
    for frame, truth in Renderer(get_scene(name, options.seed), wide):
        rgb = cv2.remap(frame.rgb, map_x, map_y, cv2.INTER_LINEAR, borderValue=(0, 0, 0))
        depth = cv2.remap(frame.depth, map_x, map_y, cv2.INTER_NEAREST, borderValue=np.nan)
        labels = cv2.remap(truth.labels, map_x, map_y, cv2.INTER_NEAREST, borderValue=-1)
        depth_true = cv2.remap(truth.depth, map_x, map_y, cv2.INTER_NEAREST,
                               borderValue=np.nan)
        yield (replace(frame, rgb=rgb, depth=depth, intrinsics=lens),
               replace(truth, labels=labels, depth=depth_true))
