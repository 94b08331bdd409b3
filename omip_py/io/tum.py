"""TUM RGB-D folders: writing and reading.

Layout (as in the TUM RGB-D benchmark): ``rgb/<stamp>.png`` colour, ``depth/<stamp>.png`` 16-bit
depth where a pixel value of 5000 is one metre (0 invalid; 0.2 mm steps, up to 13.1 m),
``rgb.txt`` and ``depth.txt`` (``stamp path`` a line, ``#`` comments), ``associations.txt``
(``rgb_stamp rgb_path depth_stamp depth_path``), and ``groundtruth.txt`` (``stamp tx ty tz qx qy
qz qw``: the camera's pose in the world). omip-py adds ``camera.json`` (``fx fy cx cy width height
depth_scale``); ``camera.txt`` (``fx fy cx cy`` on one line) is read too.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from omip_py.errors import InputError
from omip_py.estimator import CameraIntrinsics, Frame
from omip_py.io.recording import Recording
from omip_py.io.stream import TfBuffer

__all__ = ["TUM_DEPTH_SCALE", "write_tum", "TumRecording", "is_tum_folder"]

TUM_DEPTH_SCALE = 5000.0
"""Depth PNG value of one metre in TUM folders."""

_GT_MAX_GAP = 0.1
"""Largest time (s) between ground-truth poses interpolated to a frame's stamp."""


def write_tum(path: Path, frames: Iterable[Frame], *, compressed: bool = False,
              rgb_format: str = "jpeg") -> None:
    """Write frames as a TUM RGB-D folder, one frame at a time.

    Args:
        path: the folder to create (must not exist or be empty).
        frames: the frames; the first one's intrinsics go to camera.json.
        compressed: colour as ``rgb_format`` (``jpeg`` or ``png``) instead of PNG.

    Raises:
        FileExistsError: the folder exists and is not empty.
    """
    import cv2

    if path.exists() and any(path.iterdir()):
        raise FileExistsError(f"{path} exists and is not empty, not overwriting")
    (path / "rgb").mkdir(parents=True, exist_ok=True)
    (path / "depth").mkdir(exist_ok=True)
    if rgb_format not in ("jpeg", "jpg", "png"):
        raise ValueError(f"rgb_format must be 'jpeg' or 'png', not {rgb_format!r}")
    ext = ".jpg" if compressed and rgb_format != "png" else ".png"
    header = "# timestamp filename\n"
    with (path / "rgb.txt").open("w") as rgb_txt, (path / "depth.txt").open("w") as depth_txt, \
            (path / "associations.txt").open("w") as assoc, \
            (path / "groundtruth.txt").open("w") as gt:
        rgb_txt.write("# color images\n" + header)
        depth_txt.write(f"# depth maps ({TUM_DEPTH_SCALE:g} per metre, 0 invalid)\n" + header)
        gt.write("# timestamp tx ty tz qx qy qz qw\n")
        n_poses = 0
        wrote_camera = False
        for frame in frames:
            if not wrote_camera:
                _write_camera(path / "camera.json", frame.intrinsics)
                wrote_camera = True
            name = f"{frame.stamp:.6f}"
            if (path / "rgb" / f"{name}{ext}").exists():
                name = f"{name}_{frame.index}"
            rgb_rel, depth_rel = f"rgb/{name}{ext}", f"depth/{name}.png"
            bgr = cv2.cvtColor(np.ascontiguousarray(frame.rgb), cv2.COLOR_RGB2BGR)
            if not cv2.imwrite(str(path / rgb_rel), bgr):
                raise OSError(f"could not write {path / rgb_rel}")
            d = np.nan_to_num(np.asarray(frame.depth, np.float64) * TUM_DEPTH_SCALE, nan=0.0,
                              posinf=0.0)
            d16 = np.clip(np.round(d), 0, 65535).astype(np.uint16)
            if not cv2.imwrite(str(path / depth_rel), d16):
                raise OSError(f"could not write {path / depth_rel}")
            rgb_txt.write(f"{frame.stamp:.6f} {rgb_rel}\n")
            depth_txt.write(f"{frame.stamp:.6f} {depth_rel}\n")
            assoc.write(f"{frame.stamp:.6f} {rgb_rel} {frame.stamp:.6f} {depth_rel}\n")
            if frame.T_world_camera is not None:
                gt.write(f"{frame.stamp:.6f} {_pose_line(frame.T_world_camera)}\n")
                n_poses += 1
    if n_poses == 0:
        (path / "groundtruth.txt").unlink()


def _write_camera(path: Path, intr: CameraIntrinsics) -> None:
    path.write_text(json.dumps({
        "fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
        "width": intr.width, "height": intr.height, "depth_scale": TUM_DEPTH_SCALE,
    }, indent=2) + "\n")


def _pose_line(T: np.ndarray) -> str:
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, dtype=float)
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    return " ".join(f"{v:.9g}" for v in (*T[:3, 3], *q))


def is_tum_folder(path: Path) -> bool:
    """True for a folder with rgb.txt and depth.txt (or associations.txt)."""
    return path.is_dir() and (
        ((path / "rgb.txt").is_file() and (path / "depth.txt").is_file())
        or (path / "associations.txt").is_file()
    )


def _read_list(path: Path) -> list[list[str]]:
    rows = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            rows.append(line.replace(",", " ").split())
    return rows


# Intrinsics of the TUM benchmark's Kinects, by the folder name's prefix (their website).
_FREIBURG = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3),
    "freiburg2": (520.9, 521.0, 325.1, 249.7),
    "freiburg3": (535.4, 539.2, 320.1, 247.6),
}


class TumRecording(Recording):
    """A TUM RGB-D folder.

    Args:
        path: the folder.
        intrinsics: overrides camera.json/camera.txt.
        pair_tolerance: the largest colour/depth stamp difference (s) when there is no
            associations.txt.
    """

    format = "tum"

    def __init__(self, path: Path, *, intrinsics: CameraIntrinsics | None = None,
                 pair_tolerance: float = 0.02) -> None:
        super().__init__(path)
        self.pair_tolerance = pair_tolerance
        self.rgb_topic, self.depth_topic = "rgb.txt", "depth.txt"
        self.depth_scale = TUM_DEPTH_SCALE
        camera = self._camera()
        self.pairs = self._pairs()
        if not self.pairs:
            raise InputError(f"{path}: no colour/depth pair (empty recording: the lists have no "
                             "entries, or no stamps within "
                             f"{pair_tolerance * 1e3:.0f} ms of each other)")
        first = self._load(self.pairs[0], check=True)
        h, w = first[0].shape[:2]
        self._size = (w, h)
        if intrinsics is not None:
            if intrinsics.width == 0 or intrinsics.height == 0:
                intrinsics = CameraIntrinsics(intrinsics.fx, intrinsics.fy, intrinsics.cx,
                                              intrinsics.cy, w, h)
            self.intrinsics = intrinsics
        elif camera is not None:
            fx, fy, cx, cy, cw, ch = camera
            intr = CameraIntrinsics(fx, fy, cx, cy, cw or w, ch or h)
            self.intrinsics = intr if (intr.width, intr.height) == (w, h) else intr.scaled(w, h)
        else:
            raise InputError(f"{path}: no camera.json or camera.txt with the intrinsics; give "
                             "them with --intrinsics fx,fy,cx,cy")
        self._check_depth()
        self.poses = self._groundtruth()

    def _camera(self) -> tuple[float, float, float, float, int, int] | None:
        js, txt = self.path / "camera.json", self.path / "camera.txt"
        try:
            if js.is_file():
                d = json.loads(js.read_text())
                self.depth_scale = float(d.get("depth_scale", TUM_DEPTH_SCALE))
                self.info_topic = js.name
                return (float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]),
                        int(d.get("width", 0)), int(d.get("height", 0)))
            if txt.is_file():
                rows = _read_list(txt)
                vals = [float(v) for v in rows[0][:4]] if rows else []
                if len(vals) != 4:
                    raise ValueError("expected 'fx fy cx cy' on its first line")
                self.info_topic = txt.name
                return (*vals, 0, 0)
        except (ValueError, KeyError, json.JSONDecodeError, IndexError) as err:
            raise InputError(f"{self.path}: cannot read the camera file: {err}") from err
        for prefix, vals in _FREIBURG.items():
            if prefix in self.path.name:
                self._warn(f"no camera file; using the TUM {prefix} intrinsics")
                self.info_topic = f"TUM {prefix} defaults"
                return (*vals, 640, 480)
        return None

    def _pairs(self) -> list[tuple[float, str, float, str]]:
        assoc = self.path / "associations.txt"
        try:
            if assoc.is_file():
                rows = _read_list(assoc)
                pairs = self._ordered([(float(r[0]), r[1], float(r[2]), r[3]) for r in rows
                                       if len(r) >= 4], assoc.name)
                self.rgb_topic = self.depth_topic = assoc.name
                return pairs
            rgb = self._ordered([(float(r[0]), r[1]) for r in _read_list(self.path / "rgb.txt")
                                 if len(r) >= 2], "rgb.txt")
            depth = self._ordered([(float(r[0]), r[1])
                                   for r in _read_list(self.path / "depth.txt") if len(r) >= 2],
                                  "depth.txt")
        except (ValueError, OSError) as err:
            raise InputError(f"{self.path}: cannot read the image lists: {err}") from err
        return self._associate(rgb, depth)

    def _ordered(self, rows: list[Any], name: str) -> list[Any]:
        """``rows`` sorted by stamp without repeated stamps, with a warning for each fix."""
        ordered = sorted(rows, key=lambda r: r[0])
        if ordered != rows:
            self._warn(f"{name}: entries out of stamp order were reordered")
        out: list[Any] = []
        for r in ordered:
            if out and r[0] == out[-1][0]:
                continue
            out.append(r)
        if len(out) < len(ordered):
            self._warn(f"{name}: {len(ordered) - len(out)} entries repeated an earlier stamp "
                       "and were dropped")
        return out

    def _associate(self, rgb: list[tuple[float, str]], depth: list[tuple[float, str]]
                   ) -> list[tuple[float, str, float, str]]:
        if not depth:
            return []
        stamps = np.array([d[0] for d in depth])
        pairs = []
        used: set[int] = set()
        for t, f in rgb:
            j = int(np.argmin(np.abs(stamps - t)))
            if abs(stamps[j] - t) <= self.pair_tolerance and j not in used:
                used.add(j)
                pairs.append((t, f, depth[j][0], depth[j][1]))
        if len(pairs) < len(rgb):
            self._warn(f"{len(rgb) - len(pairs)} colour images had no depth image within "
                       f"{self.pair_tolerance * 1e3:.0f} ms and were skipped")
        return pairs

    def _load(self, pair: tuple[float, str, float, str], check: bool = False
              ) -> tuple[np.ndarray, np.ndarray] | None:
        import cv2

        _, rgb_rel, _, depth_rel = pair
        bgr = cv2.imread(str(self.path / rgb_rel), cv2.IMREAD_COLOR)
        raw = cv2.imread(str(self.path / depth_rel), cv2.IMREAD_UNCHANGED)
        bad = [rel for rel, img in ((rgb_rel, bgr), (depth_rel, raw)) if img is None]
        if not bad and raw.ndim != 2:
            raise InputError(f"{self.path / depth_rel}: depth image has {raw.shape[2]} channels; "
                             "TUM depth is a single-channel 16-bit PNG")
        if not bad and raw.dtype != np.uint16:
            raise InputError(f"{self.path / depth_rel}: depth image is {raw.dtype}; TUM depth is "
                             f"16-bit ({self.depth_scale:g} per metre)")
        if bad:
            if check:
                raise InputError(f"{self.path}: cannot read {', '.join(bad)} (missing or not an "
                                 "image)")
            self.complete = False
            self._warn(f"unreadable images skipped (first: {bad[0]})")
            return None
        depth = raw.astype(np.float32) / np.float32(self.depth_scale)
        depth[raw == 0] = np.nan
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), depth

    def _check_depth(self) -> None:
        import cv2

        for pair in self.pairs[:10]:
            raw = cv2.imread(str(self.path / pair[3]), cv2.IMREAD_UNCHANGED)
            if raw is not None and np.any(raw):
                return
        raise InputError(f"{self.path}: the depth images have no valid pixel in the first "
                         f"{min(10, len(self.pairs))} frames (all zero)")

    def _groundtruth(self) -> TfBuffer | None:
        from scipy.spatial.transform import Rotation

        gt = self.path / "groundtruth.txt"
        if not gt.is_file():
            return None
        buf = TfBuffer(history=10**9, max_gap=_GT_MAX_GAP)
        try:
            for r in _read_list(gt):
                if len(r) < 8:
                    continue
                vals = [float(v) for v in r[:8]]
                T = np.eye(4)
                T[:3, :3] = Rotation.from_quat(vals[4:8]).as_matrix()
                T[:3, 3] = vals[1:4]
                buf.add(vals[0], "world", "camera", T, static=False)
        except ValueError as err:
            raise InputError(f"{gt}: cannot read the poses: {err}") from err
        return buf if buf else None

    def frames(self, start: float | None = None, duration: float | None = None,
               max_frames: int | None = None) -> Iterator[Frame]:
        t0 = self.pairs[0][0] + (start or 0.0)
        t1 = None if duration is None else t0 + duration
        count = 0
        for pair in self.pairs:
            if pair[0] < t0:
                continue
            if t1 is not None and pair[0] >= t1:
                break
            images = self._load(pair)
            if images is None:
                continue
            rgb, depth = images
            if rgb.shape[:2] != depth.shape:
                raise InputError(f"{self.path}: {pair[1]} and {pair[3]} differ in size")
            if rgb.shape[:2] != (self.intrinsics.height, self.intrinsics.width):
                raise InputError(f"{self.path}: {pair[1]} is {rgb.shape[1]}x{rgb.shape[0]}, "
                                 f"the camera {self.intrinsics.width}x{self.intrinsics.height}")
            pose = self.poses.lookup("camera", pair[0]) if self.poses else None
            yield Frame(count, pair[0], rgb, depth, self.intrinsics, pose)
            count += 1
            if max_frames is not None and count >= max_frames:
                return

    def describe(self) -> dict[str, Any]:
        stamps = [p[0] for p in self.pairs]
        span = stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
        intr = self.intrinsics
        files = [{"name": n, "type": "TUM list", "count": len(_read_list(self.path / n)),
                  "rate_hz": None}
                 for n in ("rgb.txt", "depth.txt", "associations.txt", "groundtruth.txt")
                 if (self.path / n).is_file()]
        for f in files:
            if f["count"] > 1 and span > 0:
                f["rate_hz"] = round((f["count"] - 1) / span, 2)
        return {
            "input": str(self.path),
            "format": "tum",
            "complete": self.complete,
            "duration_s": round(span, 3),
            "topics": files,
            "chosen": {"rgb": self.rgb_topic, "depth": self.depth_topic,
                       "info": self.info_topic, "tf": ["groundtruth.txt"] if self.poses else []},
            "frames": len(self.pairs),
            "resolution": list(self._size),
            "intrinsics": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
                           "width": intr.width, "height": intr.height},
            "depth_scale": self.depth_scale,
            "notes": [],
            "warnings": list(self.warnings),
        }
