"""Choosing the colour, depth and CameraInfo topics of a bag.

Colour: an ``Image`` in a colour encoding or a jpeg/png ``CompressedImage``, preferring names with
rgb/color, rectified images and raw transport. Depth: an ``Image`` in ``16UC1``/``32FC1`` or a
``compressedDepth`` image; a registered/aligned one matching the colour camera (frame id, size) is
preferred. Topics of one image stream (``image_raw``, ``image_raw/compressed``, ``image``) form
one group; only several groups scoring the same is an ambiguity. CameraInfo: the one beside the
colour topic.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from omip_py.errors import InputError
from omip_py.io import messages as m
from omip_py.io.sources import TopicMeta

__all__ = ["TopicChoice", "ImageTopic", "group_of", "choose_topics"]

_TRANSPORT_SUFFIX = re.compile(r"/(compressed|compressedDepth|theora|zstd)$")
_REGISTERED = ("depth_registered", "aligned_depth_to_color", "aligned_depth_to_rgb", "registered",
               "aligned")


@dataclass
class ImageTopic:
    """An image topic with what its first message shows.

    Attributes:
        name, msgtype, count: the topic.
        encoding: see ``messages.image_encoding``.
        frame_id: header frame id of the first message.
        size: (width, height) for raw images, None for compressed ones until decoded.
    """

    name: str
    msgtype: str
    count: int
    encoding: str
    frame_id: str
    size: tuple[int, int] | None

    @property
    def is_colour(self) -> bool:
        return self.encoding in m.COLOUR_ENCODINGS or self.encoding in ("jpeg", "png")

    @property
    def is_depth(self) -> bool:
        return self.encoding in m.DEPTH_ENCODINGS or self.encoding == "compressedDepth"


@dataclass
class TopicChoice:
    """The topics a reader uses.

    Attributes:
        rgb, depth: the chosen image topics.
        info: CameraInfo of the colour camera, or None.
        depth_info: CameraInfo beside the depth topic, or None.
        tf: the TF topics present (``/tf``, ``/tf_static``).
        images: every image topic inspected.
        notes: why each topic was chosen, for ``omip-py info``.
    """

    rgb: ImageTopic
    depth: ImageTopic
    info: str | None
    depth_info: str | None
    tf: list[str]
    images: list[ImageTopic] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def group_of(topic: str) -> str:
    """The image stream a topic belongs to: its namespace without transport and image name."""
    base = _TRANSPORT_SUFFIX.sub("", topic)
    return base.rsplit("/", 1)[0] if "/" in base.strip("/") else base


def _namespace(topic: str) -> str:
    parts = topic.strip("/").split("/")
    return parts[0] if len(parts) > 1 else ""


def inspect_images(topics: dict[str, TopicMeta], peek: Callable[[str], Any]) -> list[ImageTopic]:
    """The image topics of a bag with the encoding, frame id and size of their first message."""
    out = []
    for meta in topics.values():
        if meta.msgtype not in (m.IMAGE, m.COMPRESSED):
            continue
        msg = peek(meta.name) if meta.count else None
        if msg is None:
            out.append(ImageTopic(meta.name, meta.msgtype, 0, "empty", "", None))
            continue
        size = (int(msg.width), int(msg.height)) if meta.msgtype == m.IMAGE else None
        out.append(ImageTopic(meta.name, meta.msgtype, meta.count, m.image_encoding(meta.msgtype,
                                                                                  msg),
                              msg.header.frame_id.lstrip("/"), size))
    return out


def _colour_score(t: ImageTopic) -> int:
    name = t.name.lower()
    score = 0
    if any(k in name for k in ("rgb", "color", "colour")):
        score += 4
    if any(k in name for k in ("/ir", "infra", "depth", "mono", "/left", "/right")):
        score -= 3
    if t.encoding != "mono8":
        score += 2
    return score


def _within_group_rank(t: ImageTopic) -> tuple[int, int, int, str]:
    """Order of preference inside one stream: raw Image before compressed, millimetre depth
    (exact as recorded) before float metres, rectified before not."""
    name = t.name.lower()
    return (0 if t.msgtype == m.IMAGE else 1,
            {"16UC1": 0, "mono16": 0, "32FC1": 1}.get(t.encoding, 0),
            0 if "rect" in name else 1,
            t.name)


def _pick(candidates: list[ImageTopic], score: Callable[[ImageTopic], int], what: str,
          flag: str) -> tuple[ImageTopic, str]:
    best = max(score(t) for t in candidates)
    top = [t for t in candidates if score(t) == best]
    groups = sorted({group_of(t.name) for t in top})
    if len(groups) > 1:
        names = ", ".join(t.name for t in sorted(top, key=lambda t: t.name))
        raise InputError(
            f"several {what} topics fit equally well: {names}; choose one with {flag} TOPIC"
        )
    chosen = min(top, key=_within_group_rank)
    others = [t.name for t in candidates if t is not chosen]
    why = f"{what}: {chosen.name} ({chosen.encoding})"
    if others:
        why += f", preferred over {', '.join(others)}"
    return chosen, why


def _find(images: list[ImageTopic], name: str, flag: str, topics: dict[str, TopicMeta]
          ) -> ImageTopic:
    for t in images:
        if t.name == name:
            return t
    if name in topics:
        raise InputError(f"topic {name!r} given with {flag} is a {topics[name].msgtype}, not an "
                         "Image or CompressedImage")
    raise InputError(f"topic {name!r} given with {flag} is not in the recording; its topics "
                     f"are: {', '.join(sorted(topics))}")


def choose_topics(topics: dict[str, TopicMeta], peek: Callable[[str], Any], *,
                  rgb_topic: str | None = None, depth_topic: str | None = None,
                  info_topic: str | None = None) -> TopicChoice:
    """Choose the colour, depth and CameraInfo topics (the given ones win).

    Args:
        topics: the bag's topics.
        peek: topic -> its first message (or None).
        rgb_topic, depth_topic, info_topic: overrides.

    Returns:
        The choice, with notes explaining it.

    Raises:
        InputError: no colour or depth topic, an override that does not exist, or a real
            ambiguity (lists the candidates and names the flag).
    """
    images = inspect_images(topics, peek)
    notes: list[str] = []
    if rgb_topic:
        rgb = _find(images, rgb_topic, "--rgb-topic", topics)
        if not rgb.is_colour:
            raise InputError(f"--rgb-topic {rgb_topic!r} has encoding {rgb.encoding!r}, not a "
                             f"colour encoding ({', '.join(m.COLOUR_ENCODINGS)}, jpeg, png)")
        notes.append(f"colour: {rgb.name} (given)")
    else:
        colour = [t for t in images if t.is_colour and t.count]
        if not colour:
            raise InputError(_missing("colour", images, topics, "--rgb-topic"))
        rgb, why = _pick(colour, _colour_score, "colour", "--rgb-topic")
        notes.append(why)

    if depth_topic:
        depth = _find(images, depth_topic, "--depth-topic", topics)
        if depth.count == 0:
            raise InputError(f"depth topic {depth_topic!r} has no messages")
        if not depth.is_depth:
            raise InputError(
                f"--depth-topic {depth_topic!r} has encoding {depth.encoding!r}; supported are "
                "16UC1 (millimetres), 32FC1 (metres) and compressedDepth"
            )
        notes.append(f"depth: {depth.name} (given)")
    else:
        cands = [t for t in images if t.is_depth and t.count]
        if not cands:
            raise InputError(_missing("depth", images, topics, "--depth-topic"))

        def depth_score(t: ImageTopic) -> int:
            score = 0
            name = t.name.lower()
            if any(k in name for k in _REGISTERED):
                score += 4
            if "depth" in name:
                score += 2
            if any(k in name for k in ("/ir", "infra")):
                score -= 3
            if t.frame_id and t.frame_id == rgb.frame_id:
                score += 2
            if t.size is not None and rgb.size is not None and t.size == rgb.size:
                score += 1
            if _namespace(t.name) == _namespace(rgb.name):
                score += 1
            return score

        depth, why = _pick(cands, depth_score, "depth", "--depth-topic")
        notes.append(why)

    infos = sorted(t for t, meta in topics.items() if meta.msgtype == m.CAMERA_INFO and meta.count)
    if info_topic:
        if info_topic not in topics:
            raise InputError(f"topic {info_topic!r} given with --info-topic is not in the "
                             f"recording; CameraInfo topics: {', '.join(infos) or 'none'}")
        if topics[info_topic].msgtype != m.CAMERA_INFO:
            raise InputError(f"--info-topic {info_topic!r} is a {topics[info_topic].msgtype}, "
                             "not a sensor_msgs/CameraInfo")
        info: str | None = info_topic
        notes.append(f"camera info: {info} (given)")
    else:
        info = _beside(rgb.name, infos)
        registered = any(k in depth.name.lower() for k in _REGISTERED) or (
            bool(depth.frame_id) and depth.frame_id == rgb.frame_id)
        if info is None and registered:
            # A registered depth image is in the colour camera's geometry, so its CameraInfo
            # describes the colour camera too (the sizes are checked when frames are paired).
            info = _beside(depth.name, infos)
        if info:
            notes.append(f"camera info: {info}")
        else:
            notes.append("camera info: none found beside " + rgb.name)
    depth_info = _beside(depth.name, infos)
    tf = [t for t in ("/tf", "/tf_static") if t in topics and topics[t].msgtype == m.TF]
    return TopicChoice(rgb, depth, info, depth_info, tf, images, notes)


def _beside(image_topic: str, infos: list[str]) -> str | None:
    from omip_py.io.realsense import stream_root

    group = group_of(image_topic)
    for info in infos:
        if group_of(info) == group:
            return info
    # The RealSense SDK keeps a stream's CameraInfo under <stream>/info/camera_info.
    root = stream_root(image_topic)
    if root is not None:
        for info in infos:
            if stream_root(info) == root:
                return info
    return None


def _known(t: ImageTopic) -> str:
    if t.is_colour or t.is_depth or t.encoding == "empty":
        return t.encoding
    return f"encoding {t.encoding!r} is not supported"


def _missing(what: str, images: list[ImageTopic], topics: dict[str, TopicMeta],
             flag: str) -> str:
    if not any(meta.count for meta in topics.values()):
        return "the recording has no messages (empty recording)"
    seen = ", ".join(f"{t.name} ({_known(t)})" for t in images) or "none"
    kinds = ("16UC1, 32FC1 or compressedDepth" if what == "depth"
             else f"{', '.join(m.COLOUR_ENCODINGS)}, jpeg or png")
    return (f"no {what} image topic found (looked for {kinds}); image topics: {seen}. "
            f"Name one with {flag} TOPIC")
