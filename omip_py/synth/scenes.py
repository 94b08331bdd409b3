"""The synthetic scenes: textured boxes in a room, their joints and motion profiles.

Every scene is described in a world frame W (x right, y away from the camera, z up, floor at
z = 0, back wall at y = 0.75) at rest: each part is a set of axis-aligned boxes, and every part
other than part 0 (the static environment: floor, wall and the object's carcass) hangs on a parent
part by a joint whose axis and point are given in the parent's frame, which coincides with W at
rest. A joint's value follows a profile over normalised time u in [0, 1] (0 at the first frame, 1 at
the last), made of keyframes joined by smooth (zero-velocity at the keys) segments, so that flat
stretches are pauses. All profiles are 0 at u = 0: every part is at rest at the first frame.

The ``free`` scene's box follows a pose profile (three translations and three angles with
staggered keyframes, so its twist changes direction along the way) instead of a joint.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Box",
    "Profile",
    "PoseProfile",
    "JointSpec",
    "PartSpec",
    "SceneSpec",
    "Crosser",
    "list_scenes",
    "scene_families",
    "random_scene",
    "get_scene",
    "ROOM_BOXES",
]


@dataclass(frozen=True)
class Box:
    """An axis-aligned box of a part at rest, in W.

    Attributes:
        lo, hi: opposite corners (3,) in metres, lo < hi componentwise.
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    @property
    def center(self) -> np.ndarray:
        return (np.asarray(self.lo) + np.asarray(self.hi)) / 2.0

    @property
    def half(self) -> np.ndarray:
        return (np.asarray(self.hi) - np.asarray(self.lo)) / 2.0


def _box(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float]) -> Box:
    return Box((x[0], y[0], z[0]), (x[1], y[1], z[1]))


def smoothstep(s: np.ndarray) -> np.ndarray:
    """Zero-velocity, zero-acceleration blend on [0, 1] (quintic smootherstep)."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (s * (6.0 * s - 15.0) + 10.0)


@dataclass(frozen=True)
class Profile:
    """A scalar motion profile over normalised time: keyframes (u, value) joined smoothly.

    Before the first key the value is the first value, after the last key the last value.
    """

    keys: tuple[tuple[float, float], ...]

    def __call__(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        ku = np.array([k[0] for k in self.keys])
        kv = np.array([k[1] for k in self.keys])
        out = np.full(u.shape, kv[0])
        for i in range(len(ku) - 1):
            s = smoothstep((u - ku[i]) / max(ku[i + 1] - ku[i], 1e-12))
            seg = (u >= ku[i]) & (u <= ku[i + 1]) if i == 0 else (u > ku[i]) & (u <= ku[i + 1])
            out = np.where(seg, kv[i] + (kv[i + 1] - kv[i]) * s, out)
        return np.where(u > ku[-1], kv[-1], out)

    def moving_intervals(self) -> list[tuple[float, float]]:
        """The (u_start, u_end) stretches between keys where the value changes."""
        out = []
        for (u0, v0), (u1, v1) in zip(self.keys[:-1], self.keys[1:], strict=True):
            if v0 != v1:
                if out and abs(out[-1][1] - u0) < 1e-9:
                    out[-1] = (out[-1][0], u1)
                else:
                    out.append((u0, u1))
        return out


@dataclass(frozen=True)
class PoseProfile:
    """A free motion of a part about a centre c (3,) in W: translation and roll/pitch/yaw profiles.

    The part's pose in W is ``[R, c + t - R c]`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
    """

    center: tuple[float, float, float]
    tx: Profile
    ty: Profile
    tz: Profile
    roll: Profile
    pitch: Profile
    yaw: Profile

    def moving_intervals(self) -> list[tuple[float, float]]:
        spans = [
            iv
            for p in (self.tx, self.ty, self.tz, self.roll, self.pitch, self.yaw)
            for iv in p.moving_intervals()
        ]
        return [(min(a for a, _ in spans), max(b for _, b in spans))] if spans else []


@dataclass(frozen=True)
class JointSpec:
    """The joint of a part on its parent, in the parent's frame at rest (= W at rest).

    Attributes:
        type: 'prismatic', 'revolute' or 'disconnected' (a free motion given by ``pose_profile``).
        axis: unit axis (3,) oriented so that the profile's values are >= 0 (None if free).
        point: a point (3,) on the axis (revolute), None otherwise.
        profile: the joint value over normalised time (m or rad), None if free.
        pose_profile: the free motion, for 'disconnected' only.
    """

    type: str
    axis: tuple[float, float, float] | None = None
    point: tuple[float, float, float] | None = None
    profile: Profile | None = None
    pose_profile: PoseProfile | None = None

    def moving_intervals(self) -> list[tuple[float, float]]:
        if self.pose_profile is not None:
            return self.pose_profile.moving_intervals()
        return self.profile.moving_intervals() if self.profile is not None else []


@dataclass(frozen=True)
class PartSpec:
    """A rigid part: its boxes at rest and, except for the static part, its joint.

    Attributes:
        name: the part's name.
        boxes: its boxes at rest, in W.
        parent: index of the parent part (None for the static part 0).
        joint: the joint on the parent (None for the static part).
        handle: the point (3,) in W at rest where a hand grasps the part (None: not grasped).
    """

    name: str
    boxes: tuple[Box, ...]
    parent: int | None = None
    joint: JointSpec | None = None
    handle: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Crosser:
    """An occluder (a person's hand and arm) that crosses the view, whatever the parts do.

    Its boxes are given in its own frame, W-aligned; the frame's origin moves from ``start`` to
    ``end`` (W) between normalised times ``u0`` and ``u1`` (smoothly), and is out of the scene
    before and after. It is rendered (labelled as the occluder) but does not hide the ideal
    point tracks of ``point_tracks``.
    """

    boxes: tuple[Box, ...]
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    u0: float
    u1: float


@dataclass(frozen=True)
class SceneSpec:
    """A whole scene: parts (part 0 static, parents before children) and the camera at rest.

    Attributes:
        name: the scene's name.
        description: one line.
        parts: the parts, part 0 the static environment.
        eye, target: camera position and the point it looks at (3,) in W at the first frame.
    """

    name: str
    description: str
    parts: tuple[PartSpec, ...]
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    hand_boxes: tuple[Box, ...] = field(default=())
    crossers: tuple[Crosser, ...] = field(default=())
    randomised: bool = False
    """Drawn by a scene family: the renderer then randomises every surface's look too."""

    @property
    def part_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parts)


# The room: floor and back wall, the first boxes of every scene's static part.
ROOM_BOXES = _ROOM = (
    _box((-2.5, 2.5), (-2.5, 0.8), (-0.05, 0.0)),
    _box((-2.5, 2.5), (0.75, 0.8), (0.0, 2.6)),
)

# The hand in its own frame: origin at the grasped handle, W-aligned at rest; a palm in front of
# the handle and a forearm reaching back towards the camera and down.
_HAND = (
    _box((-0.045, 0.045), (-0.07, -0.025), (-0.05, 0.05)),
    _box((-0.035, 0.035), (-0.40, -0.07), (-0.09, -0.02)),
)

_DEG = np.pi / 180.0


def _camera(target: tuple[float, float, float], distance: float, azimuth_deg: float,
            elevation_deg: float) -> dict:
    """Eye and target of a camera looking at ``target`` from ``distance`` metres, from the front
    (-y) turned by ``azimuth_deg`` towards +x and raised by ``elevation_deg``."""
    az, el = azimuth_deg * _DEG, elevation_deg * _DEG
    t = np.asarray(target, dtype=float)
    eye = t + distance * np.array([np.sin(az) * np.cos(el), -np.cos(az) * np.cos(el), np.sin(el)])
    return {"eye": tuple(eye.tolist()), "target": tuple(t.tolist())}


def _drawer_parts(
    carcass_x: tuple[float, float], carcass_z: tuple[float, float], drawer_z: tuple[float, float]
) -> tuple[Box, Box, Box]:
    """Carcass, drawer body and drawer handle of a cabinet with its front at y = 0.25."""
    carcass = _box(carcass_x, (0.25, 0.70), carcass_z)
    x0, x1 = carcass_x[0] + 0.04, carcass_x[1] - 0.04
    # The drawer's front stands 5 mm proud of the carcass so that no surfaces coincide.
    drawer = _box((x0, x1), (0.245, 0.65), drawer_z)
    zc = (drawer_z[0] + drawer_z[1]) / 2.0
    handle = _box((-0.07, 0.07), (0.222, 0.245), (zc - 0.012, zc + 0.012))
    return carcass, drawer, handle


def _scene_drawer() -> SceneSpec:
    carcass, drawer, handle = _drawer_parts((-0.35, 0.35), (0.0, 0.8), (0.46, 0.76))
    zc = handle.center[2]
    profile = Profile(((0.0, 0.0), (0.15, 0.0), (0.45, 0.26), (0.55, 0.26), (0.75, 0.12),
                       (0.82, 0.12), (0.95, 0.22), (1.0, 0.22)))
    return SceneSpec(
        "drawer",
        "a drawer pulled out of a cabinet (prismatic), pushed half back, pulled again",
        (
            PartSpec("static", _ROOM + (carcass,)),
            PartSpec("drawer", (drawer, handle), 0, JointSpec("prismatic", (0.0, -1.0, 0.0),
                                                             None, profile),
                     handle=(0.0, 0.222, zc)),
        ),
        **_camera((0.0, 0.1, 0.55), 0.9, 20.0, 35.0),
        hand_boxes=_HAND,
    )


def _door_boxes(
    x: tuple[float, float], z: tuple[float, float], hinge_left: bool = True
) -> tuple[Box, Box, tuple[float, float, float], tuple[float, float, float], tuple]:
    """Door panel 2 mm in front of a carcass front at y = 0.25, its handle, hinge point and axis."""
    panel = _box(x, (0.228, 0.248), z)
    zc = (z[0] + z[1]) / 2.0
    # The hinge runs along the panel's front edge on the hinge side: turning about it swings the
    # free edge out while the back edge clears the carcass.
    if hinge_left:
        hx = x[1] - 0.06
        handle = _box((hx - 0.012, hx + 0.012), (0.205, 0.228), (zc - 0.09, zc + 0.09))
        return panel, handle, (x[0], 0.228, zc), (0.0, 0.0, -1.0), (hx, 0.205, zc)
    hx = x[0] + 0.06
    handle = _box((hx - 0.012, hx + 0.012), (0.205, 0.228), (zc - 0.09, zc + 0.09))
    return panel, handle, (x[1], 0.228, zc), (0.0, 0.0, 1.0), (hx, 0.205, zc)


def _scene_door() -> SceneSpec:
    carcass = _box((-0.3, 0.3), (0.25, 0.70), (0.0, 1.1))
    panel, handle, point, axis, grip = _door_boxes((-0.28, 0.28), (0.03, 1.07))
    profile = Profile(((0.0, 0.0), (0.18, 0.0), (0.48, 80 * _DEG), (0.58, 80 * _DEG),
                       (0.78, 35 * _DEG), (0.85, 35 * _DEG), (0.97, 60 * _DEG), (1.0, 60 * _DEG)))
    return SceneSpec(
        "door",
        "a cabinet door swung open about a vertical hinge (revolute), half closed, opened again",
        (
            PartSpec("static", _ROOM + (carcass,)),
            PartSpec("door", (panel, handle), 0, JointSpec("revolute", axis, point, profile),
                     handle=grip),
        ),
        **_camera((0.0, 0.1, 0.55), 1.35, -25.0, 25.0),
        hand_boxes=_HAND,
    )


def _lid_boxes(
    x: tuple[float, float], y: tuple[float, float], z0: float, thickness: float = 0.035
) -> tuple[Box, Box, tuple[float, float, float], tuple[float, float, float], tuple]:
    """A lid resting on a box top at height z0, hinged at the edge nearer the camera (-y).

    The camera sees the box from its hinge side, so that the lid's top turns towards the camera
    as it opens: hinged at the far edge, the top faces away and grazes out of view (no depth,
    no features) within the first 20 degrees, leaving nothing to estimate the joint from.

    Returns the lid, its handle (on the far edge), the hinge point and axis, and the grasp point.
    """
    xc = (x[0] + x[1]) / 2.0
    z1 = z0 + 0.002 + thickness
    lid = _box((x[0] - 0.01, x[1] + 0.01), (y[0], y[1] + 0.01), (z0 + 0.002, z1))
    handle = _box((xc - 0.05, xc + 0.05), (y[1] + 0.01, y[1] + 0.028), (z0 + 0.006, z1 - 0.004))
    grip = (xc, y[1] + 0.028, (z0 + z1) / 2.0)
    # Turning about +x through the near top edge lifts the far edge.
    return lid, handle, (xc, y[0], z1), (1.0, 0.0, 0.0), grip


def _scene_lid() -> SceneSpec:
    chest = _box((-0.3, 0.3), (0.15, 0.55), (0.0, 0.35))
    lid, handle, point, axis, grip = _lid_boxes((-0.3, 0.3), (0.15, 0.55), 0.35)
    profile = Profile(((0.0, 0.0), (0.15, 0.0), (0.45, 60 * _DEG), (0.58, 60 * _DEG),
                       (0.75, 40 * _DEG), (0.82, 40 * _DEG), (0.95, 55 * _DEG), (1.0, 55 * _DEG)))
    return SceneSpec(
        "lid",
        "the lid of a chest lifted about a horizontal hinge (revolute), lowered, lifted again",
        (
            PartSpec("static", _ROOM + (chest,)),
            PartSpec("lid", (lid, handle), 0, JointSpec("revolute", axis, point, profile),
                     handle=grip),
        ),
        **_camera((0.0, 0.3, 0.4), 0.95, 15.0, 25.0),
        hand_boxes=_HAND,
    )


def _cabinet_parts() -> tuple[Box, Box, Box, Box, Box, tuple, tuple, tuple, float]:
    carcass, drawer, dhandle = _drawer_parts((-0.35, 0.35), (0.0, 0.85), (0.56, 0.83))
    panel, handle, point, axis, grip = _door_boxes((-0.33, 0.33), (0.04, 0.53))
    return carcass, drawer, dhandle, panel, handle, point, axis, grip, dhandle.center[2]


def _scene_cabinet() -> SceneSpec:
    carcass, drawer, dhandle, panel, handle, point, axis, grip, zc = _cabinet_parts()
    drawer_profile = Profile(((0.0, 0.0), (0.08, 0.0), (0.26, 0.25), (0.32, 0.25),
                              (0.44, 0.08), (1.0, 0.08)))
    # The door opens to 60 degrees: further, seen from the camera's side at 320x240 (the bundled
    # sample), its face turns so oblique that level 1 keeps too few features on it.
    door_profile = Profile(((0.0, 0.0), (0.52, 0.0), (0.72, 60 * _DEG), (0.8, 60 * _DEG),
                            (0.92, 35 * _DEG), (1.0, 35 * _DEG)))
    return SceneSpec(
        "cabinet",
        "a cabinet whose top drawer is pulled and pushed back, then whose door is opened",
        (
            PartSpec("static", _ROOM + (carcass,)),
            PartSpec("drawer", (drawer, dhandle), 0,
                     JointSpec("prismatic", (0.0, -1.0, 0.0), None, drawer_profile),
                     handle=(0.0, 0.222, zc)),
            PartSpec("door", (panel, handle), 0, JointSpec("revolute", axis, point, door_profile),
                     handle=grip),
        ),
        **_camera((0.0, 0.1, 0.45), 1.15, -20.0, 30.0),
        hand_boxes=_HAND,
    )


def _scene_static() -> SceneSpec:
    carcass, drawer, dhandle, panel, handle, _, _, _, _ = _cabinet_parts()
    return SceneSpec(
        "static",
        "the cabinet, nothing moves",
        (PartSpec("static", _ROOM + (carcass, drawer, dhandle, panel, handle)),),
        **_camera((0.0, 0.1, 0.45), 1.15, -20.0, 30.0),
        hand_boxes=_HAND,
    )


def _scene_chain() -> SceneSpec:
    sideboard = _box((-0.6, 0.6), (0.3, 0.7), (0.0, 0.45))
    body = _box((-0.40, 0.0), (0.36, 0.64), (0.45, 0.70))
    bhandle = _box((-0.24, -0.16), (0.338, 0.36), (0.56, 0.59))
    lid, lhandle, point, axis, lgrip = _lid_boxes((-0.40, 0.0), (0.36, 0.64), 0.70, 0.03)
    slide = Profile(((0.0, 0.0), (0.1, 0.0), (0.32, 0.25), (0.75, 0.25), (0.92, 0.12),
                     (1.0, 0.12)))
    lift = Profile(((0.0, 0.0), (0.42, 0.0), (0.6, 65 * _DEG), (0.66, 65 * _DEG),
                    (0.72, 50 * _DEG), (1.0, 50 * _DEG)))
    return SceneSpec(
        "chain",
        "a box slid along a sideboard (prismatic) whose lid is then lifted (revolute on the box), "
        "then slid back with the lid open",
        (
            PartSpec("static", _ROOM + (sideboard,)),
            PartSpec("box", (body, bhandle), 0,
                     JointSpec("prismatic", (1.0, 0.0, 0.0), None, slide),
                     handle=(-0.2, 0.338, 0.575)),
            PartSpec("lid", (lid, lhandle), 1, JointSpec("revolute", axis, point, lift),
                     handle=lgrip),
        ),
        **_camera((0.0, 0.45, 0.6), 0.85, 0.0, 35.0),
        hand_boxes=_HAND,
    )


def _scene_free() -> SceneSpec:
    table = _box((-0.45, 0.45), (0.2, 0.65), (0.0, 0.45))
    box = _box((-0.15, 0.15), (0.3, 0.55), (0.45, 0.70))
    c = tuple(box.center.tolist())
    motion = PoseProfile(
        c,
        tx=Profile(((0.0, 0.0), (0.25, 0.0), (0.5, 0.1), (0.7, -0.08), (0.9, 0.04), (1.0, 0.04))),
        ty=Profile(((0.0, 0.0), (0.3, 0.0), (0.55, -0.08), (0.8, 0.02), (1.0, 0.02))),
        tz=Profile(((0.0, 0.0), (0.12, 0.0), (0.3, 0.1), (0.6, 0.15), (0.85, 0.08), (1.0, 0.08))),
        roll=Profile(((0.0, 0.0), (0.35, 0.0), (0.55, 25 * _DEG), (0.8, -10 * _DEG),
                      (1.0, -10 * _DEG))),
        pitch=Profile(((0.0, 0.0), (0.5, 0.0), (0.7, 20 * _DEG), (0.9, 30 * _DEG),
                       (1.0, 30 * _DEG))),
        yaw=Profile(((0.0, 0.0), (0.2, 0.0), (0.45, 40 * _DEG), (0.75, -20 * _DEG),
                     (1.0, -20 * _DEG))),
    )
    return SceneSpec(
        "free",
        "a box lifted off a table and carried freely, turning about changing axes (disconnected)",
        (
            PartSpec("static", _ROOM + (table,)),
            PartSpec("box", (box,), 0, JointSpec("disconnected", pose_profile=motion),
                     handle=(0.0, 0.3, 0.575)),
        ),
        **_camera((0.0, 0.42, 0.65), 0.9, 15.0, 30.0),
        hand_boxes=_HAND,
    )


# A person's forearm and hand held across the view, in their own frame (origin at the palm):
# the arm reaches back towards -x, as an arm passing from the left would.
_ARM = (
    _box((-0.05, 0.05), (-0.03, 0.03), (-0.05, 0.05)),
    _box((-0.50, -0.05), (-0.04, 0.04), (-0.045, 0.035)),
)


def _scene_crossing() -> SceneSpec:
    door = _scene_door()
    # Between the camera and the cabinet, at about half the distance, while the door opens.
    eye, target = np.asarray(door.eye), np.asarray(door.target)
    mid = eye + 0.55 * (target - eye)
    across = np.cross(target - eye, [0.0, 0.0, 1.0])
    across /= np.linalg.norm(across)
    start, end = mid - 0.9 * across, mid + 0.9 * across
    arm = Crosser(_ARM, tuple(start.tolist()), tuple(end.tolist()), 0.30, 0.50)
    return SceneSpec(
        "crossing",
        "the cabinet door of 'door' swung open while a person's hand and arm pass across the view",
        door.parts, door.eye, door.target, hand_boxes=_HAND, crossers=(arm,),
    )


#: The joint kinds of the random scene family.
RANDOM_KINDS = ("drawer", "door", "lid", "sliding pane", "bottom-hinged door")


def random_scene(seed: int) -> SceneSpec:
    """A scene of the ``random`` family: one moving part of a random kind, size and pose.

    Per seed: the kind (``RANDOM_KINDS``), the part's front covering 3-20 % of a 640x480 image
    at fx = 525 (seen square on; the view's slant makes it less), its aspect, the camera 0.8-3 m
    from it at a random azimuth and elevation, and the motion (onset, travel, a partial return).
    The renderer randomises every surface's look (``SceneSpec.randomised``).
    """
    rng = np.random.default_rng([seed, 11])
    kind = RANDOM_KINDS[int(rng.integers(len(RANDOM_KINDS)))]
    distance = float(rng.uniform(0.8, 3.0))
    share = float(rng.uniform(0.03, 0.20))
    view_w, view_h = distance * 640 / 525, distance * 480 / 525
    area = share * view_w * view_h
    aspect = {"drawer": (1.3, 3.0), "door": (0.35, 0.8), "lid": (1.0, 2.0),
              "sliding pane": (0.6, 1.6), "bottom-hinged door": (1.0, 2.0)}[kind]
    r = float(rng.uniform(*aspect))
    w, h = float(np.sqrt(area * r)), float(np.sqrt(area / r))
    margin = max(0.03, 0.08 * max(w, h))
    base = float(rng.uniform(0.0, 0.5))  # the carcass stands on the floor or a plinth
    u0 = float(rng.uniform(0.08, 0.3))
    u1 = min(u0 + float(rng.uniform(0.25, 0.45)), 0.8)
    back = float(rng.uniform(0.3, 0.8))  # share of the travel that is undone
    tail = min(u1 + 0.1, 0.95)

    def profile(top: float) -> Profile:
        return Profile(((0.0, 0.0), (u0, 0.0), (u1, top), (min(u1 + 0.04, tail), top),
                        (tail, top * (1.0 - 0.5 * back)), (1.0, top * (1.0 - 0.5 * back))))

    y_front = 0.25
    if kind == "lid":
        depth = h
        chest_h = float(rng.uniform(0.3, 0.8)) * max(w, 0.4)
        x = (-w / 2, w / 2)
        chest = _box((x[0], x[1]), (y_front, y_front + depth), (0.0, chest_h))
        lid, handle, point, axis, grip = _lid_boxes(x, (y_front, y_front + depth), chest_h,
                                                    max(0.02, 0.06 * h))
        angle = float(rng.uniform(45, 80)) * _DEG
        static = _big_room(y_front + depth) + (chest,)
        moving = PartSpec("lid", (lid, handle), 0,
                          JointSpec("revolute", axis, point, profile(angle)), handle=grip)
        target = (0.0, y_front + depth / 2, chest_h)
        elevation = float(rng.uniform(25, 45))
    else:
        z = (base + margin, base + margin + h)
        x = (-w / 2, w / 2)
        carcass_depth = max(0.45, 0.6 * min(w, h))
        carcass = _box((x[0] - margin, x[1] + margin), (y_front, y_front + carcass_depth),
                       (base, z[1] + margin))
        static = _big_room(y_front + carcass_depth) + (carcass,)
        zc = (z[0] + z[1]) / 2.0
        elevation = float(rng.uniform(5, 35))
        target = (0.0, y_front, zc)
        if kind == "drawer":
            body_depth = 0.9 * carcass_depth
            drawer = _box(x, (y_front - 0.005, y_front - 0.005 + body_depth), z)
            hw = min(0.07, 0.3 * w)
            handle = _box((-hw, hw), (y_front - 0.028, y_front - 0.005),
                          (zc - 0.012, zc + 0.012))
            travel = float(rng.uniform(0.4, 0.8)) * body_depth
            moving = PartSpec("drawer", (drawer, handle), 0,
                              JointSpec("prismatic", (0.0, -1.0, 0.0), None, profile(travel)),
                              handle=(0.0, y_front - 0.028, zc))
        elif kind == "door":
            panel, handle, point, axis, grip = _door_boxes(x, z, bool(rng.integers(2)))
            angle = float(rng.uniform(50, 90)) * _DEG
            moving = PartSpec("door", (panel, handle), 0,
                              JointSpec("revolute", axis, point, profile(angle)), handle=grip)
        elif kind == "sliding pane":
            # A pane in front of the carcass's front sliding sideways or up, in its own plane.
            panel = _box(x, (0.228, 0.248), z)
            handle = _box((x[1] - 0.05, x[1] - 0.03), (0.205, 0.228), (zc - 0.06, zc + 0.06))
            if rng.integers(2):
                axis, extent = (1.0 if rng.integers(2) else -1.0, 0.0, 0.0), w
            else:
                axis, extent = (0.0, 0.0, 1.0), h
            travel = float(rng.uniform(0.3, 0.7)) * extent
            moving = PartSpec("pane", (panel, handle), 0,
                              JointSpec("prismatic", axis, None, profile(travel)),
                              handle=(x[1] - 0.04, 0.205, zc))
        else:
            # Hinged along its bottom front edge: turning about +x drops its top towards the
            # camera, and its face turns away from the camera as it opens.
            panel = _box(x, (0.228, 0.248), z)
            handle = _box((-min(0.1, 0.3 * w), min(0.1, 0.3 * w)), (0.205, 0.228),
                          (z[1] - 0.05, z[1] - 0.03))
            angle = float(rng.uniform(45, 85)) * _DEG
            moving = PartSpec("oven door", (panel, handle), 0,
                              JointSpec("revolute", (1.0, 0.0, 0.0), (0.0, 0.228, z[0]),
                                        profile(angle)),
                              handle=(0.0, 0.205, z[1] - 0.04))
    azimuth = float(rng.uniform(-30, 30))
    cam = _camera(target, distance, azimuth, elevation)
    return SceneSpec(
        "random",
        f"seed {seed}: {kind}, {100 * share:.0f} % of the image, {distance:.2f} m away",
        (PartSpec("static", static), moving),
        **cam,
        hand_boxes=_HAND,
        randomised=True,
    )


def _big_room(wall_y: float) -> tuple[Box, Box]:
    """Floor and back wall wide enough for a camera 3 m away, the wall behind ``wall_y``."""
    return (
        _box((-6.0, 6.0), (-4.5, wall_y + 0.1), (-0.05, 0.0)),
        _box((-6.0, 6.0), (wall_y + 0.05, wall_y + 0.1), (0.0, 4.0)),
    )


_SCENES = {
    "drawer": _scene_drawer,
    "door": _scene_door,
    "lid": _scene_lid,
    "cabinet": _scene_cabinet,
    "chain": _scene_chain,
    "free": _scene_free,
    "static": _scene_static,
    "crossing": _scene_crossing,
}

_FAMILIES = {"random": random_scene}


def list_scenes() -> list[str]:
    """Names of the named synthetic scenes."""
    return list(_SCENES)


def scene_families() -> list[str]:
    """Names of the scene families: a family's scene is drawn from the rendering's seed."""
    return list(_FAMILIES)


def get_scene(name: str, seed: int = 0) -> SceneSpec:
    """The scene definition of a name, or of a family's member for a seed.

    Raises:
        UsageError: unknown scene (the message lists the known ones).
    """
    from omip_py.errors import UsageError

    if name in _FAMILIES:
        return _FAMILIES[name](seed)
    try:
        return _SCENES[name]()
    except KeyError:
        raise UsageError(
            f"unknown scene {name!r}; the scenes are: {', '.join([*_SCENES, *_FAMILIES])}"
        ) from None
