"""A recording opened for reading: the common interface, and its implementation for bags."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from omip_py.errors import InputError
from omip_py.estimator import CameraIntrinsics, Frame
from omip_py.io import messages as m
from omip_py.io import realsense as rs
from omip_py.io.camera_model import (
    describe_distortion,
    distortion_of_camera_info,
    with_distortion,
)
from omip_py.io.depth_camera import (
    DepthCamera,
    camera_of_info,
    depth_units,
    extrinsic_from_realsense,
    extrinsic_from_tf,
)
from omip_py.io.registration import is_identity, register_depth
from omip_py.io.sources import BagSource
from omip_py.io.stream import StampPairer, TfBuffer
from omip_py.io.topics import TopicChoice, choose_topics

__all__ = ["Recording", "BagRecording", "TopicChoiceError", "DEPTH_CHECK_FRAMES", "check_sizes"]

DEPTH_CHECK_FRAMES = 10
"""Depth images inspected at open time: if none has a valid pixel, the input is refused."""

_K_RTOL = 0.02
"""Relative tolerance when comparing two camera matrices for 'the same camera'."""


class Recording(ABC):
    """An RGB-D recording open for reading (a context manager).

    Attributes:
        path: the input as given.
        format: ``ros1``, ``ros2`` or ``tum``.
        warnings: what was fixed, dropped or found broken while opening and reading.
        complete: False once a truncated or corrupt part was met.
        intrinsics: the camera of the frames' colour and depth images.
        rgb_topic, depth_topic, info_topic: what is read (file lists for TUM).
    """

    format: str = ""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.warnings: list[str] = []
        self.complete = True
        self.intrinsics: CameraIntrinsics | None = None
        self.rgb_topic: str | None = None
        self.depth_topic: str | None = None
        self.info_topic: str | None = None

    @abstractmethod
    def frames(self, start: float | None = None, duration: float | None = None,
               max_frames: int | None = None) -> Iterator[Frame]:
        """The RGB-D frames, streamed in stamp order.

        Args:
            start: skip the first ``start`` seconds of the recording.
            duration: stop ``duration`` seconds after ``start``.
            max_frames: stop after this many frames.

        Yields:
            Frames with ``index`` counting from 0.

        Raises:
            InputError: nothing could be paired, or no image of the stream decodes.
        """

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """Topics, types, counts, rates, resolution and the chosen topics, as a JSON-able dict."""

    def close(self) -> None:  # noqa: B027 - nothing to release unless a subclass holds a file
        """Release the files."""

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _warn(self, text: str) -> None:
        if text not in self.warnings:
            self.warnings.append(text)


def same_camera(K_a: np.ndarray, size_a: tuple[int, int], K_b: np.ndarray,
                size_b: tuple[int, int]) -> bool:
    """True when camera b is camera a seen at b's resolution (scaled intrinsics agree)."""
    a = CameraIntrinsics(K_a[0, 0], K_a[1, 1], K_a[0, 2], K_a[1, 2], *size_a).scaled(*size_b)
    got = np.array([K_b[0, 0], K_b[1, 1], K_b[0, 2], K_b[1, 2]])
    want = np.array([a.fx, a.fy, a.cx, a.cy])
    return bool(np.all(np.abs(got - want) <= _K_RTOL * np.maximum(want, 1.0)))


def check_sizes(colour_size: tuple[int, int], depth_size: tuple[int, int],
                colour_K: np.ndarray, depth_K: np.ndarray | None, where: str) -> bool:
    """Whether depth must be resized to the colour size.

    Returns:
        False when the sizes agree, True when the depth camera is the colour camera at another
        resolution.

    Raises:
        InputError: the sizes differ and nothing shows the two are one camera.
    """
    if colour_size == depth_size:
        return False
    cw, ch = colour_size
    dw, dh = depth_size
    if depth_K is None:
        raise InputError(
            f"{where}: colour images are {cw}x{ch} but depth images are {dw}x{dh}, and there is "
            "no CameraInfo beside the depth images to show they are the same camera; use a "
            "registered depth topic (--depth-topic) of the colour size"
        )
    if not same_camera(colour_K, colour_size, depth_K, depth_size):
        raise InputError(
            f"{where}: colour images are {cw}x{ch} but depth images are {dw}x{dh}, and the "
            f"depth camera (fx={depth_K[0, 0]:.1f}, cx={depth_K[0, 2]:.1f}) is not the colour "
            "camera at another resolution (the depth is not registered to the colour image); "
            "use a registered depth topic (--depth-topic)"
        )
    return True


class BagRecording(Recording):
    """A ROS1 or ROS2 bag.

    Args:
        path: the bag.
        source: its opened message source (closed by this object).
        rgb_topic, depth_topic, info_topic, intrinsics: overrides (see ``open_recording``).
        pair_tolerance: the largest colour/depth stamp difference of a frame (s).
    """

    def __init__(self, path: Path, source: BagSource, *, rgb_topic: str | None = None,
                 depth_topic: str | None = None, info_topic: str | None = None,
                 intrinsics: CameraIntrinsics | None = None,
                 pair_tolerance: float = 0.02) -> None:
        super().__init__(path)
        self.source = source
        self.format = source.kind
        self.realsense = rs.is_realsense(source.topics)
        if self.realsense:
            self.format = "realsense"
        self.pair_tolerance = pair_tolerance
        self._first: dict[str, Any] = {}
        self.depth_camera: DepthCamera | None = None
        """The depth camera when depth is registered into the colour camera here, else None."""
        self._depth_scale = 1.0
        self._stream_fps: dict[str, float] = {}
        try:
            self.choice: TopicChoice = choose_topics(
                source.topics, self._peek, rgb_topic=rgb_topic, depth_topic=depth_topic,
                info_topic=info_topic)
        except InputError as err:
            raise TopicChoiceError(f"{path}: {err}", self._listing()) from err
        self.rgb_topic = self.choice.rgb.name
        self.depth_topic = self.choice.depth.name
        self.info_topic = self.choice.info
        rgb_msg = self._peek(self.rgb_topic)
        self._colour_size = _size_of(self.choice.rgb.msgtype, rgb_msg, self.rgb_topic, True)
        self.intrinsics = self._intrinsics(intrinsics)
        if self.realsense:
            self._realsense_streams()
        self._check_depth()
        self._warn_source()

    # -- opening ----------------------------------------------------------------------------
    def _peek(self, topic: str) -> Any:
        if topic not in self._first:
            first = self.source.first(topic)
            self._first[topic] = first[0] if first else None
        return self._first[topic]

    def _intrinsics(self, given: CameraIntrinsics | None) -> CameraIntrinsics:
        w, h = self._colour_size
        if given is not None:
            if given.width == 0 or given.height == 0:
                given = CameraIntrinsics(given.fx, given.fy, given.cx, given.cy, w, h)
            elif (given.width, given.height) != (w, h):
                given = given.scaled(w, h)
            return given
        info = self._peek(self.info_topic) if self.info_topic else None
        K = m.camera_info_matrix(info) if info is not None else None
        if K is None or not (K[0, 0] > 0 and K[1, 1] > 0):
            where = (f"CameraInfo topic {self.info_topic!r} has no calibration (K is zero)"
                     if info is not None else "the recording has no CameraInfo")
            raise InputError(
                f"{self.path}: {where} for colour topic {self.rgb_topic!r}; give the camera "
                "with --intrinsics fx,fy,cx,cy (or name a CameraInfo topic with --info-topic)"
            )
        size = m.camera_info_size(info)
        if size[0] == 0 or size[1] == 0:
            size = (w, h)
        intr = CameraIntrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                                *size)
        if size != (w, h):
            if abs(size[0] * h - size[1] * w) > max(w, h):  # another aspect: another camera
                raise InputError(
                    f"{self.path}: CameraInfo {self.info_topic!r} is for {size[0]}x{size[1]} "
                    f"images but colour images are {w}x{h}; give --intrinsics fx,fy,cx,cy"
                )
            self._warn(f"CameraInfo {self.info_topic!r} is for {size[0]}x{size[1]}; scaled to "
                       f"the colour images' {w}x{h}")
            intr = intr.scaled(w, h)
        lens = distortion_of_camera_info(info, str(self.info_topic))
        return with_distortion(intr, *lens) if lens else intr

    def _realsense_streams(self) -> None:
        """Frame rates of the SDK's streams, and the pairing tolerance they allow: the SDK's
        colour and depth sensors run unsynchronised, so a pair may be up to a frame apart."""
        for stream in rs.streams_of(self.source.topics):
            msgs = (self.source.first(stream.stream_info_topic)
                    if stream.stream_info_topic in self.source.topics else [])
            fps = float(getattr(msgs[0], "fps", 0) or 0) if msgs else 0.0
            if fps > 0:
                self._stream_fps[stream.image_topic] = fps
        rates = [self._stream_fps.get(t) for t in (self.rgb_topic, self.depth_topic)]
        if all(rates):
            tolerance = 1.0 / min(r for r in rates if r)
            if tolerance > self.pair_tolerance:
                self.pair_tolerance = tolerance
                self.choice.notes.append(
                    f"pairing: colour and depth are paired within {tolerance * 1e3:.0f} ms "
                    f"(one frame at {min(r for r in rates if r):g} fps; the RealSense sensors "
                    "are not synchronised)")

    def _check_depth(self) -> None:
        msgs = self.source.first(self.depth_topic, DEPTH_CHECK_FRAMES)
        if not msgs:
            raise InputError(f"{self.path}: depth topic {self.depth_topic!r} has no readable "
                             "messages")
        depths, errors = [], []
        for msg in msgs:
            try:
                depths.append(m.decode_depth(self.choice.depth.msgtype, msg, self.depth_topic))
            except InputError as err:
                errors.append(err)
        if not depths:
            raise InputError(f"{self.path}: {errors[0]}") from errors[0]
        size = (depths[0].shape[1], depths[0].shape[0])
        self._depth_size = size
        units = depth_units(self.source, self.depth_topic) if self.realsense else None
        if units is not None and self.choice.depth.encoding in ("16UC1", "mono16"):
            self._depth_scale = units / 1e-3
            depths = [d * np.float32(self._depth_scale) for d in depths]
            self.choice.notes.append(f"depth units: {units:g} m per count (RealSense option)")
        depth_info = (self._peek(self.choice.depth_info) if self.choice.depth_info else None)
        depth_K = m.camera_info_matrix(depth_info) if depth_info is not None else None
        self.depth_camera = self._depth_camera(depth_info, size)
        if self.depth_camera is not None:
            self._resize_depth = False
            cam = self.depth_camera
            self.choice.notes.append(
                f"registration: depth {self.depth_topic} ({cam.intrinsics.width}x"
                f"{cam.intrinsics.height}, fx={cam.intrinsics.fx:.1f}) is registered into the "
                f"colour camera with the extrinsic from {cam.source}")
        else:
            self._resize_depth = check_sizes(self._colour_size, size, self.intrinsics.K,
                                             depth_K, str(self.path))
        if self._resize_depth:
            self._warn(f"depth images {size[0]}x{size[1]} resized to the colour images' "
                       f"{self._colour_size[0]}x{self._colour_size[1]}")
        if not any(np.isfinite(d).any() for d in depths):
            raise InputError(
                f"{self.path}: depth topic {self.depth_topic!r} ({self.choice.depth.encoding}) "
                f"has no valid pixel in its first {len(depths)} images (all zero or NaN); "
                "choose another depth topic with --depth-topic"
            )

    def _depth_camera(self, depth_info: Any, size: tuple[int, int]) -> DepthCamera | None:
        """The depth camera when depth is not registered to colour, else None.

        Raises:
            InputError: depth from another camera, and nothing gives the pose between the two.
        """
        if depth_info is None:
            return None
        K = m.camera_info_matrix(depth_info)
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            return None  # an uncalibrated CameraInfo shows nothing about the depth camera
        depth_intr = camera_of_info(depth_info, str(self.choice.depth_info), size)
        if (depth_intr.width, depth_intr.height) != size:
            depth_intr = depth_intr.scaled(*size)
        colour = self.intrinsics
        same = same_camera(colour.K, (colour.width, colour.height), depth_intr.K, size) and \
            type(depth_intr) is type(colour)
        rgb_frame, depth_frame = self.choice.rgb.frame_id, self.choice.depth.frame_id
        if self.realsense:
            found = extrinsic_from_realsense(self.source, self.rgb_topic, self.depth_topic)
        elif same and (rgb_frame == depth_frame or not rgb_frame or not depth_frame):
            return None
        else:
            found = extrinsic_from_tf(self.source, rgb_frame, depth_frame)
        if found is None:
            if same:
                return None
            where = ("the RealSense stream extrinsics (.../tf/0) are missing" if self.realsense
                     else f"there is no TF (/tf_static or /tf) from the depth frame "
                          f"{depth_frame!r} to the colour frame {rgb_frame!r}")
            (cw, ch), (dw, dh) = self._colour_size, size
            raise InputError(
                f"{self.path}: colour images are {cw}x{ch} and depth images {dw}x{dh} from "
                f"another camera (fx={depth_intr.fx:.1f} against {colour.fx:.1f}): the depth is "
                f"not registered to the colour image, and {where}, so it cannot be registered "
                "here; use a registered depth topic (--depth-topic) or record the camera's "
                "static transforms"
            )
        T_colour_depth, source = found
        if same and is_identity(T_colour_depth):
            return None
        return DepthCamera(depth_intr, T_colour_depth, source)

    def _listing(self) -> dict[str, Any]:
        """Every topic with its type and count, for ``omip-py info`` when no choice is made."""
        src = self.source
        span = max(src.end_ns - src.start_ns, 0) * 1e-9
        return {
            "input": str(self.path), "format": self.format, "complete": src.complete,
            "duration_s": round(span, 3),
            "topics": [{"name": n, "type": t.msgtype, "count": t.count,
                        "rate_hz": round((t.count - 1) / span, 2)
                        if span > 0 and t.count > 1 else None}
                       for n, t in sorted(src.topics.items())],
        }

    def _warn_source(self) -> None:
        # Counts of skipped messages grow while reading: keep only the latest line of each.
        self.warnings[:] = [w for w in self.warnings if " undecodable messages on " not in w]
        for w in self.source.all_warnings():
            self._warn(w)
        if not self.source.complete:
            self.complete = False

    # -- reading ----------------------------------------------------------------------------
    def frames(self, start: float | None = None, duration: float | None = None,
               max_frames: int | None = None) -> Iterator[Frame]:
        src = self.source
        begin_ns = src.start_ns + int(round((start or 0.0) * 1e9))
        end_ns = None if duration is None else begin_ns + int(round(duration * 1e9))
        topics = {self.rgb_topic, self.depth_topic, *self.choice.tf}
        pairer = StampPairer(self.pair_tolerance)
        tf = TfBuffer()
        camera_frame = self.choice.rgb.frame_id
        count = 0
        with_pose = 0
        if start and "/tf_static" in self.choice.tf:
            # Static transforms are latched at the start of a recording, before the seek point.
            for _, _, msg in src.messages({"/tf_static"}):
                for stamp, parent, child, T in m.transforms_of(msg):
                    tf.add(stamp, parent, child, T, True)
        bad = 0
        first_error: InputError | None = None
        stream = self._pairs(src.messages(topics, begin_ns if start else None), end_ns, pairer,
                             tf)
        try:
            for pair in stream:
                try:
                    frame = self._frame(count, pair, tf, camera_frame)
                except InputError as err:
                    # A broken image among good ones is skipped; only a stream that never
                    # decodes is refused.
                    bad += 1
                    if count == 0 and bad >= DEPTH_CHECK_FRAMES:
                        raise
                    first_error = first_error or err
                    continue
                with_pose += frame.T_world_camera is not None
                yield frame
                count += 1
                if max_frames is not None and count >= max_frames:
                    return
        finally:
            stream.close()
            for w in pairer.counts.warnings(self.pair_tolerance):
                self._warn(w)
            if bad:
                self._warn(f"{bad} frames could not be decoded and were skipped (first: "
                           f"{first_error})")
            self._warn_source()
            # A camera frame at the root of TF (parent of the depth camera's frame, say) has no
            # pose in it by design: nothing is missing.
            if tf and with_pose < count and not tf.is_root(camera_frame):
                self._warn(f"TF is present but {count - with_pose} of {count} frames have no "
                           f"transform to the camera frame {camera_frame!r}")
        if count == 0 and start is None and duration is None:
            raise InputError(
                f"{self.path}: no colour image on {self.rgb_topic!r} has a depth image on "
                f"{self.depth_topic!r} within {self.pair_tolerance * 1e3:.0f} ms of its stamp"
            )

    def _pairs(self, messages: Iterator[tuple[str, int, Any]], end_ns: int | None,
               pairer: StampPairer, tf: TfBuffer) -> Iterator[tuple[float, Any, float, Any]]:
        """Settled colour/depth pairs of a message stream; TF messages go into ``tf``."""
        for topic, t_ns, msg in messages:
            if end_ns is not None and t_ns >= end_ns:
                break
            if topic == self.rgb_topic:
                pairer.push("colour", self._stamp(msg, t_ns), msg)
            elif topic == self.depth_topic:
                pairer.push("depth", self._stamp(msg, t_ns), msg)
            else:
                for stamp, parent, child, T in m.transforms_of(msg):
                    tf.add(stamp, parent, child, T, topic == "/tf_static")
                continue
            yield from pairer.pop()
        yield from pairer.pop(final=True)

    @staticmethod
    def _stamp(msg: Any, t_ns: int) -> float:
        stamp = m.stamp_of(msg)
        return stamp if stamp > 0 else t_ns * 1e-9

    def _frame(self, index: int, pair: tuple[float, Any, float, Any], tf: TfBuffer,
               camera_frame: str) -> Frame:
        import cv2

        stamp, rgb_msg, _, depth_msg = pair
        rgb = m.decode_colour(self.choice.rgb.msgtype, rgb_msg, self.rgb_topic)
        depth = m.decode_depth(self.choice.depth.msgtype, depth_msg, self.depth_topic)
        if self._depth_scale != 1.0:
            depth *= np.float32(self._depth_scale)
        w, h = self._colour_size
        if self.depth_camera is not None:
            cam = self.depth_camera
            if depth.shape != (cam.intrinsics.height, cam.intrinsics.width):
                raise InputError(f"{self.path}: depth image at {stamp:.3f} s is "
                                 f"{depth.shape[1]}x{depth.shape[0]}, its CameraInfo "
                                 f"{cam.intrinsics.width}x{cam.intrinsics.height}")
            depth = register_depth(depth, cam.intrinsics, self.intrinsics, cam.T_colour_depth)
        if rgb.shape[:2] != (h, w):
            raise InputError(f"{self.path}: colour image at {stamp:.3f} s is "
                             f"{rgb.shape[1]}x{rgb.shape[0]}, earlier ones {w}x{h}")
        if depth.shape != (h, w):
            if not self._resize_depth:
                raise InputError(f"{self.path}: depth image at {stamp:.3f} s is "
                                 f"{depth.shape[1]}x{depth.shape[0]}, colour images {w}x{h}")
            depth = cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST)
        pose = tf.lookup(camera_frame, stamp) if tf and camera_frame else None
        return Frame(index, stamp, rgb, depth, self.intrinsics, pose)

    def describe(self) -> dict[str, Any]:
        src = self.source
        span = max(src.end_ns - src.start_ns, 0) * 1e-9
        images = {t.name: t for t in self.choice.images}
        topics = []
        for name, meta in sorted(src.topics.items()):
            row: dict[str, Any] = {"name": name, "type": meta.msgtype, "count": meta.count,
                                   "rate_hz": round((meta.count - 1) / span, 2)
                                   if span > 0 and meta.count > 1 else None}
            if name in images:
                img = images[name]
                row["encoding"] = img.encoding
                size = img.size
                if size is None and name == self.rgb_topic:
                    size = self._colour_size
                elif size is None and name == self.depth_topic:
                    size = self._depth_size
                row["resolution"] = list(size) if size else None
            topics.append(row)
        intr = self.intrinsics
        return {
            "input": str(self.path),
            "format": self.format,
            "complete": self.complete,
            "duration_s": round(span, 3),
            "topics": topics,
            "chosen": {"rgb": self.rgb_topic, "depth": self.depth_topic,
                       "info": self.info_topic, "tf": self.choice.tf},
            "resolution": list(self._colour_size),
            "intrinsics": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
                           "width": intr.width, "height": intr.height},
            "distortion": describe_distortion(intr),
            "depth_registration": (self.depth_camera.describe() if self.depth_camera
                                   else None),
            "streams": self._streams(),
            "notes": list(self.choice.notes),
            "warnings": list(self.warnings),
        }

    def _streams(self) -> list[dict[str, Any]]:
        """The RealSense SDK's streams (empty for other bags)."""
        if not self.realsense:
            return []
        out = []
        for stream in rs.streams_of(self.source.topics):
            img = next((t for t in self.choice.images if t.name == stream.image_topic), None)
            use = ("colour" if stream.image_topic == self.rgb_topic else
                   "depth" if stream.image_topic == self.depth_topic else None)
            out.append({"stream": stream.name, "topic": stream.image_topic,
                        "encoding": img.encoding if img else None,
                        "resolution": list(img.size) if img and img.size else None,
                        "fps": self._stream_fps.get(stream.image_topic), "used_as": use})
        return out

    def close(self) -> None:
        self.source.close()


class TopicChoiceError(InputError):
    """No colour/depth topics could be chosen; carries the recording's topic listing.

    Attributes:
        listing: input, format, duration and every topic (as in ``Recording.describe``).
    """

    def __init__(self, message: str, listing: dict[str, Any]) -> None:
        super().__init__(message)
        self.listing = listing


def _size_of(msgtype: str, msg: Any, topic: str, colour: bool) -> tuple[int, int]:
    if msgtype == m.IMAGE:
        return int(msg.width), int(msg.height)
    arr = m.decode_colour(msgtype, msg, topic) if colour else m.decode_depth(msgtype, msg, topic)
    return arr.shape[1], arr.shape[0]
