"""Options of a synthetic scene rendering: length, seed, camera, noise, occluder, timing."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from omip_py.errors import UsageError
from omip_py.estimator import CameraIntrinsics

__all__ = ["SynthOptions", "CAMERA_MODES", "NOISE_MODES", "APPEARANCES"]

CAMERA_MODES = ("static", "moving", "sweep")
NOISE_MODES = ("kinect", "none")
APPEARANCES = ("classic", "even", "random")


@dataclass(frozen=True)
class SynthOptions:
    """How to render a synthetic scene. Every random choice follows ``seed``.

    The motion of a scene is defined over its whole duration, so a shorter sequence shows the same
    motions faster.

    Attributes:
        frames: number of frames produced (after dropping).
        seed: seed of the noise, the timestamp jitter, the dropped frames, the camera drift and the
            texture.
        width, height: image size in pixels.
        fx, fy: focal lengths in pixels; the principal point is the image centre
            ((width - 1) / 2, (height - 1) / 2), OpenCV convention.
        camera: 'static', 'moving' (a smooth drift of a few cm and degrees) or 'sweep' (a
            deliberate move: 15 cm across the view and a 10 degree turn over the recording).
        noise: 'kinect' (structured-light depth noise, quantisation, holes, colour noise) or 'none'.
        hand: add an occluding hand that reaches for the handle of the part being moved.
        drop_frames: fraction of the 30 Hz slots dropped (a gap in the timestamps), never the first.
        rate_hz: nominal frame rate.
        jitter_s: standard deviation of the timestamp jitter (clipped at 2.5 sigma).
        start_stamp: timestamp of the first frame, seconds.
        max_range_m: depth beyond this is invalid with 'kinect' noise.
        min_range_m: depth nearer than this is invalid with 'kinect' noise.
        appearance: the surfaces' look. 'classic': the named scenes' look, in which the moving
            parts wear a coarser, stronger pattern than the room (it favours them); 'even': the
            same pattern and contrast on every part; 'random': per surface a random texture kind
            (fine noise, coarse blocks, stripes, near-uniform with marks, wood grain), scale
            and contrast from one distribution for every part, and per rendering point-sampled
            or interpolated texels, a random camera blur, lighting and exposure drift. The
            ``random`` scene family always looks random.
        motion_blur: the share of the frame interval the shutter stays open (0: none, 1: the
            whole interval); the colour image is the mean of renderings over that time ending
            at the frame's stamp (depth and labels are those at the stamp).
    """

    frames: int = 300
    seed: int = 0
    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    camera: str = "static"
    noise: str = "kinect"
    hand: bool = False
    drop_frames: float = 0.0
    rate_hz: float = 30.0
    jitter_s: float = 0.002
    start_stamp: float = 1_700_000_000.0
    max_range_m: float = 4.5
    min_range_m: float = 0.4
    appearance: str = "classic"
    motion_blur: float = 0.0

    def __post_init__(self) -> None:
        if self.frames < 2:
            raise UsageError(f"frames must be at least 2, got {self.frames}")
        if self.width < 16 or self.height < 16:
            raise UsageError(f"image size {self.width}x{self.height} is too small (>= 16x16)")
        if self.fx <= 0 or self.fy <= 0:
            raise UsageError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.camera not in CAMERA_MODES:
            raise UsageError(
                f"camera must be one of {', '.join(CAMERA_MODES)}, got {self.camera!r}"
            )
        if not 0.0 <= self.motion_blur <= 1.0:
            raise UsageError(f"motion_blur is a share of the frame interval in [0, 1], "
                             f"got {self.motion_blur}")
        if self.appearance not in APPEARANCES:
            raise UsageError(
                f"appearance must be one of {', '.join(APPEARANCES)}, got {self.appearance!r}"
            )
        if self.noise not in NOISE_MODES:
            raise UsageError(f"noise must be one of {', '.join(NOISE_MODES)}, got {self.noise!r}")
        if not 0.0 <= self.drop_frames < 0.9:
            raise UsageError(f"drop_frames is a fraction in [0, 0.9), got {self.drop_frames}")
        if self.rate_hz <= 0 or self.jitter_s < 0:
            raise UsageError("rate_hz must be positive and jitter_s non-negative")

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The camera of every rendered frame."""
        return CameraIntrinsics(self.fx, self.fy, self.cx, self.cy, self.width, self.height)

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(data: dict) -> SynthOptions:
        return SynthOptions(**data)
