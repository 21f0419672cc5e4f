"""A simulated camera: frames of a target rendered from the head's *true* pose.

:class:`SimCamera` looks at a :class:`~foveate.sim_backend.world.Trajectory` through a
camera model of :mod:`foveate.control.cameras`, mounted on one of two rigs:

* ``"pan_tilt"``: a Fick head with the optical centre at the origin on both axes;
  ``pose = (α_p, α_t)`` and world → camera ``R(Θ) = fick_rotation(Θ)``;
* ``"omni"``: a catadioptric camera whose effective viewpoint is the origin, on a platform
  rotating about z; ``pose = (α,)`` and world → camera ``Rz(-α)``.

``pose_at(t_s)`` returns the true joint angles at ``t_s`` (build it from the emulated servos,
e.g. with :class:`TruePose`). A frame exposed from ``t_k = k / fps`` for ``exposure_s`` is
rendered with the pose and target position at mid-exposure (or, with ``motion_blur``, as the
mean of ``blur_samples`` renders spread over the exposure), stamped ``t_capture_s`` =
mid-exposure, ``seq = k``, and becomes available at ``t_k + latency_s``. Frames are rendered
lazily, when :meth:`SimCamera.latest` hands them out, so a simulated-time run renders only
the frames its loop consumes; frames that became available but were superseded before being
asked for count in :attr:`SimCamera.dropped`.

Images are uint8 BGR: a seeded, smooth, low-saturation texture, the target (an anti-aliased
disc of the projected size of a sphere of radius ``disc_radius_m``, or a fiducial marker, a
planar square of side ``marker_size_m`` facing the camera), and Gaussian noise. Everything is
seeded by ``background_seed`` and the frame index, so the same configuration gives
bit-identical frames. To stay cheap (a 640×480 disc frame: 0.3–0.6 ms of CPU back to back,
0.9–1.3 ms paced at 60 fps on a 2-core host: `benchmarks/bench_sim_camera.py`) the noisy
background is taken from a small bank of pre-noised copies, and only the target's bounding
box is rendered and noised afresh per frame.

Through a distorting lens or a mirror the image of a square is not exactly projective; the
marker is drawn with the homography of its four projected corners, shifted so that its
centre falls on the projection of the marker's centre (the ground truth).

The sign conventions of the angles in :class:`Truth` follow the rig: Eq. 47 (pan-tilt world
angles) for ``"pan_tilt"``, Eq. 58 for ``"omni"``.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from foveate.control.cameras import Catadioptric, Perspective
from foveate.control.errors import FoveateError
from foveate.control.mount import CameraMount
from foveate.control.pose_history import PoseHistory
from foveate.control.rotations import Rz, fick_rotation
from foveate.control.types import FloatArray
from foveate.drivers.interfaces import Clock, Frame
from foveate.sim_backend.targets import (
    aruco_dictionary,
    homography_from_corners,
    render_disc,
    render_marker,
)
from foveate.sim_backend.world import Trajectory, world_angles

logger = logging.getLogger(__name__)

__all__ = [
    "INJECTIONS",
    "OLD_TIMESTAMP_OFFSET_S",
    "RIGS",
    "TARGETS",
    "TruePose",
    "SimCamera",
    "SimCameraConfig",
    "SimCameraError",
    "Truth",
]

RIGS = ("pan_tilt", "omni")
TARGETS = ("disc", "marker")
INJECTIONS = ("freeze", "repeat", "old_timestamps")
#: How far in the past ``"old_timestamps"`` frames are stamped.
OLD_TIMESTAMP_OFFSET_S = 0.5
#: Pre-noised background copies in the bank.
_BACKGROUND_BANK = 4
_EPS_FRAME = 1e-9
_M64 = (1 << 64) - 1
#: The step of the finite differences of the disc's projected size, in normalized units.
_STEP = 1e-6
#: The offsets :meth:`SimCamera._project` projects: the point itself, or with its stencil.
_CENTRE = np.zeros((1, 2))
_STENCIL = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]) * _STEP


class SimCameraError(FoveateError, ValueError):
    """An invalid simulated-camera configuration, argument or injection."""


def _bad(name: str, value: object, allowed: str) -> SimCameraError:
    return SimCameraError(f"sim camera: {name}={value!r} is invalid; allowed: {allowed}")


def _is_number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | float | np.integer | np.floating)


def _is_int(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | np.integer)


@dataclass(frozen=True)
class SimCameraConfig:
    """Parameters of a :class:`SimCamera`.

    ``latency_s`` runs from the start of exposure to the frame being available (so it is at
    least ``exposure_s``); ``noise_sigma`` is in grey levels; ``target`` is ``"disc"`` (a
    sphere of radius ``disc_radius_m`` drawn in ``disc_bgr``) or ``"marker"`` (marker
    ``marker_id`` of ``dictionary``, side ``marker_size_m``, its black border included);
    ``dropout_probability`` is the chance that a frame shows no target (seeded per frame);
    ``background_contrast`` the peak-to-peak amplitude of the texture in grey levels;
    ``mount_rpy_rad`` / ``mount_offset_m`` the camera's true mount on the tilt link
    (:class:`~foveate.control.mount.CameraMount`; pan-tilt rig only).
    """

    width_px: int = 640
    height_px: int = 480
    fps: float = 30.0
    exposure_s: float = 0.01
    latency_s: float = 0.03
    noise_sigma: float = 2.0
    target: str = "disc"
    disc_radius_m: float = 0.05
    disc_bgr: tuple[int, int, int] = (0, 0, 255)
    marker_size_m: float = 0.15
    marker_id: int = 0
    dictionary: str = "DICT_4X4_50"
    background_seed: int = 0
    dropout_probability: float = 0.0
    motion_blur: bool = False
    blur_samples: int = 5
    background_contrast: float = 40.0
    marker_quiet_zone_modules: float = 1.0
    mount_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px"):
            v = getattr(self, name)
            if not _is_int(v) or not 16 <= v <= 8192:
                raise _bad(name, v, "an integer in [16, 8192]")
        if not _is_number(self.fps) or not 0 < self.fps <= 10_000:
            raise _bad("fps", self.fps, "a number in (0, 10000]")
        if not _is_number(self.exposure_s) or not 0 <= self.exposure_s <= 1.0 / self.fps:
            raise _bad("exposure_s", self.exposure_s, f"a number in [0, 1/fps = {1 / self.fps}]")
        if (
            not _is_number(self.latency_s)
            or not math.isfinite(self.latency_s)
            or self.latency_s < self.exposure_s
        ):
            raise _bad("latency_s", self.latency_s, f"a number >= exposure_s={self.exposure_s}")
        if not _is_number(self.noise_sigma) or not 0 <= self.noise_sigma <= 64:
            raise _bad("noise_sigma", self.noise_sigma, "a number of grey levels in [0, 64]")
        if self.target not in TARGETS:
            raise _bad("target", self.target, " or ".join(TARGETS))
        if not _is_number(self.disc_radius_m) or not 0 < self.disc_radius_m < math.inf:
            raise _bad("disc_radius_m", self.disc_radius_m, "a positive number of metres")
        bgr = self.disc_bgr
        if (
            not isinstance(bgr, tuple | list)
            or len(bgr) != 3
            or not all(_is_number(c) and 0 <= c <= 255 for c in bgr)
        ):
            raise _bad("disc_bgr", bgr, "three values in [0, 255] (blue, green, red)")
        if not _is_number(self.marker_size_m) or not 0 < self.marker_size_m < math.inf:
            raise _bad("marker_size_m", self.marker_size_m, "a positive number of metres")
        try:
            d = aruco_dictionary(self.dictionary)
        except ValueError as exc:
            raise _bad("dictionary", self.dictionary, "an OpenCV dictionary name") from exc
        n_ids = int(d.bytesList.shape[0])
        if not _is_int(self.marker_id) or not 0 <= self.marker_id < n_ids:
            raise _bad("marker_id", self.marker_id, f"an id in 0..{n_ids - 1} of {self.dictionary}")
        if not _is_int(self.background_seed) or self.background_seed < 0:
            raise _bad("background_seed", self.background_seed, "a non-negative integer")
        p = self.dropout_probability
        if not _is_number(p) or not 0 <= p <= 1:
            raise _bad("dropout_probability", p, "a probability in [0, 1]")
        if not isinstance(self.motion_blur, bool):
            raise _bad("motion_blur", self.motion_blur, "True or False")
        if not _is_int(self.blur_samples) or not 1 <= self.blur_samples <= 64:
            raise _bad("blur_samples", self.blur_samples, "an integer in [1, 64]")
        c = self.background_contrast
        if not _is_number(c) or not 0 <= c <= 200:
            raise _bad("background_contrast", c, "a number of grey levels in [0, 200]")
        q = self.marker_quiet_zone_modules
        if not _is_number(q) or not 0 <= q <= 8:
            raise _bad("marker_quiet_zone_modules", q, "a number of marker cells in [0, 8]")
        for name in ("mount_rpy_rad", "mount_offset_m"):
            v = getattr(self, name)
            if len(v) != 3 or not all(_is_number(c) and math.isfinite(c) for c in v):
                raise _bad(name, v, "three finite numbers")
        if any(abs(a) >= math.pi / 4 for a in self.mount_rpy_rad):
            raise _bad("mount_rpy_rad", self.mount_rpy_rad, "angles within ±45° (in radians)")


@dataclass(frozen=True)
class Truth:
    """The ground truth at one instant.

    ``visible``: the target exists at ``t_s`` and its centre projects inside the image.
    ``target_px`` (pixels, distortion applied) and ``x_norm`` (ideal normalized image
    coordinates of the camera model) are None only when the centre does not project at all
    (behind the camera); they may lie outside the image. ``omega`` / ``omega_dot`` are the
    target's world angles and their rates in the rig's convention (Eq. 47 for
    ``"pan_tilt"``, Eq. 58 for ``"omni"``); ``theta`` the true joint angles. A frame that
    a ``dropout_probability`` emptied is not reflected here (truth is about the world).
    """

    t_s: float
    visible: bool
    target_px: FloatArray | None
    x_norm: FloatArray | None
    omega: FloatArray
    omega_dot: FloatArray
    theta: FloatArray
    distance_m: float


class TruePose:
    """The plant's true joint angles over time: the ``pose_at`` of a :class:`SimCamera`.

    ``sample()`` returns the joint angles now (e.g. from the emulated servos' output
    shafts); call :meth:`record` whenever the plant advances. :meth:`at` interpolates the
    recorded samples and answers the present pose for times at or after the newest.
    """

    def __init__(self, sample: Callable[[], ArrayLike], horizon_s: float = 5.0) -> None:
        self._sample = sample
        self._history = PoseHistory(horizon_s=horizon_s, max_extrapolation_s=0.0)

    def record(self, t_s: float) -> None:
        """Sample the plant at ``t_s`` (a time not after the last one is ignored)."""
        self._history.add(t_s, self._sample())

    def at(self, t_s: float) -> FloatArray:
        """The true joint angles at ``t_s`` (held at the oldest sample before it)."""
        newest_s = self._history.newest_s
        if newest_s is None or t_s >= newest_s:
            return np.array(self._sample(), dtype=float).ravel()
        return self._history.held(t_s)


@dataclass(frozen=True)
class _Placement:
    """The target as drawn: centre and radius (disc) or corners (marker), bounding box."""

    centre_px: FloatArray
    radius_px: float
    corners_px: FloatArray | None
    lo_px: FloatArray
    hi_px: FloatArray


@dataclass
class _Injection:
    kind: str
    start_s: float
    end_s: float


def _texture(height: int, width: int, seed: int, contrast: float) -> np.ndarray:
    """A smooth, seeded, nearly grey uint8 BGR texture."""
    rng = np.random.default_rng([seed, 0xB6])
    base = np.zeros((height, width), np.float32)
    for cell_px, weight in ((120, 1.0), (40, 0.6), (12, 0.3)):
        small = rng.standard_normal((height // cell_px + 3, width // cell_px + 3))
        big = cv2.resize(
            small.astype(np.float32),
            (width + 2 * cell_px, height + 2 * cell_px),
            interpolation=cv2.INTER_CUBIC,
        )
        base += weight * big[cell_px : cell_px + height, cell_px : cell_px + width]
    span = float(base.max() - base.min())
    grey = 125.0 + contrast * (base - base.mean()) / (span if span > 0 else 1.0)
    tint = rng.uniform(-3.0, 3.0, 3)
    bgr = np.clip(np.rint(grey[..., None] + tint), 0, 255).astype(np.uint8)
    return bgr


class SimCamera:
    r"""A :class:`FrameSource` of rendered frames (see the module docstring).

    ``camera_model`` is a :class:`~foveate.control.cameras.Perspective` or
    :class:`~foveate.control.cameras.Catadioptric`; ``rig`` ``"pan_tilt"`` or ``"omni"``;
    ``pose_at(t_s)`` the true joint angles at ``t_s``; ``clock`` the time base
    (:class:`~foveate.sim_backend.clock.SimClock` or ``MonotonicClock``). Frames are
    :class:`~foveate.drivers.interfaces.Frame`\ s. The trajectory runs on world time
    ``clock time - world_t0_s`` (default: the clock time at construction, so that a scenario
    starts with the camera even on a monotonic clock); frame stamps, ``pose_at`` and
    :meth:`truth` use clock time.
    """

    def __init__(
        self,
        camera_model: Perspective | Catadioptric,
        rig: str,
        pose_at: Callable[[float], ArrayLike],
        trajectory: Trajectory,
        clock: Clock,
        config: SimCameraConfig | None = None,
        *,
        world_t0_s: float | None = None,
    ) -> None:
        if not isinstance(camera_model, Perspective | Catadioptric):
            raise _bad("camera_model", camera_model, "a Perspective or Catadioptric model")
        if rig not in RIGS:
            raise _bad("rig", rig, " or ".join(RIGS))
        if not callable(pose_at):
            raise _bad("pose_at", pose_at, "a function of time returning joint angles")
        if not isinstance(trajectory, Trajectory):
            raise _bad("trajectory", trajectory, "a foveate.sim_backend.world.Trajectory")
        if not hasattr(clock, "now_s"):
            raise _bad("clock", clock, "a clock with now_s() (SimClock, MonotonicClock)")
        self.camera = camera_model
        self.rig = rig
        self.pose_at = pose_at
        self.trajectory = trajectory
        t0 = clock.now_s() if world_t0_s is None else world_t0_s
        if not _is_number(t0) or not math.isfinite(t0):
            raise _bad("world_t0_s", world_t0_s, "None or a finite clock time in seconds")
        self.world_t0_s = float(t0)
        self.clock = clock
        self.config = config if config is not None else SimCameraConfig()
        if not isinstance(self.config, SimCameraConfig):
            raise _bad("config", config, "a SimCameraConfig")
        cfg = self.config
        self._mount = CameraMount(np.array(cfg.mount_rpy_rad), np.array(cfg.mount_offset_m))
        # p_cam = R_cl (R(Θ) p - o) = (R_cl R(Θ)) p + t_cam
        self._t_cam = -self._mount.R_cl @ self._mount.offset_m
        self._shape = (cfg.height_px, cfg.width_px)
        self._background = _texture(
            cfg.height_px, cfg.width_px, cfg.background_seed, cfg.background_contrast
        )
        self._build_noise()
        cells = int(aruco_dictionary(cfg.dictionary).markerSize) + 2
        # the quiet zone's corners, seen from the centre, relative to the marker's (+ margin)
        self._marker_extent = 1.0 + 2.0 * cfg.marker_quiet_zone_modules / cells + 0.15
        self._lock = threading.Lock()
        self._started = False
        self._closed = False
        self._k_first = 0
        self._last_k: int | None = None
        self._last_frame: Frame | None = None
        self._dropped = 0
        self._injections: list[_Injection] = []

    # --- noise ------------------------------------------------------------------------

    def _build_noise(self) -> None:
        cfg = self.config
        h, w = self._shape
        rng = np.random.default_rng([cfg.background_seed, 0x401])
        self._noisy = cfg.noise_sigma != 0
        if not self._noisy:
            self._bank = [self._background]
            self._noise_pos = self._noise_neg = np.zeros((h, w, 3), np.uint8)
            return
        # one noise field, shifted differently (rows and columns) for each use
        noise = rng.standard_normal((h, w, 3), dtype=np.float32)
        noise = np.rint(noise * np.float32(cfg.noise_sigma)).astype(np.int16)
        base = self._background.astype(np.int16)
        bank = []
        for i in range(_BACKGROUND_BANK):
            shifted = np.roll(noise, (i * (h // _BACKGROUND_BANK + 7), i * 131), axis=(0, 1))
            bank.append(np.clip(base + shifted, 0, 255).astype(np.uint8))
        self._bank = bank
        n = np.roll(noise, (h // 2 + 3, w // 3), axis=(0, 1))[:, ::-1]
        self._noise_pos = np.ascontiguousarray(np.clip(n, 0, 255).astype(np.uint8))
        self._noise_neg = np.ascontiguousarray(np.clip(-n, 0, 255).astype(np.uint8))

    # --- geometry ---------------------------------------------------------------------

    def _pose(self, t_s: float) -> FloatArray:
        pose = np.asarray(self.pose_at(t_s), dtype=float).ravel()
        need = 2 if self.rig == "pan_tilt" else 1
        if pose.size < need or not np.all(np.isfinite(pose[:need])):
            raise SimCameraError(
                f"sim camera ({self.rig}): pose_at({t_s!r}) returned {pose!r}; "
                f"expected {need} finite joint angle(s) in radians"
            )
        return pose[:need].copy()

    def world_to_camera(self, pose: ArrayLike) -> FloatArray:
        """The world → camera rotation of the rig at joint angles ``pose``."""
        p = np.asarray(pose, dtype=float).ravel()
        if self.rig == "pan_tilt":
            return self._mount.R_cl @ fick_rotation(p[:2])
        return Rz(-p[0])

    def to_camera(self, pose: ArrayLike, p_world: ArrayLike) -> FloatArray:
        """A world point in the camera frame at joint angles ``pose`` (mount included)."""
        p = np.asarray(p_world, dtype=float)
        if self.rig != "pan_tilt":
            return self.world_to_camera(pose) @ p
        return self.world_to_camera(pose) @ p + self._t_cam

    def _pixel(self, p_cam: FloatArray) -> tuple[FloatArray, FloatArray] | None:
        """``(pixels, normalized)`` of a camera-frame point, or None if it does not project."""
        projected = self._project(p_cam, _CENTRE)
        return None if projected is None else (projected[0][0], projected[1])

    def _project(
        self, p_cam: FloatArray, offsets: FloatArray
    ) -> tuple[FloatArray, FloatArray] | None:
        """``(pixels of x + offsets, x)`` for the normalized image point ``x`` of a camera-
        frame point (one pass through the lens model for all of them), or None if the point
        does not project; the first offset is ``(0, 0)``."""
        if not bool(self.camera.visible(p_cam)):
            return None
        x = np.asarray(self.camera.project(p_cam), dtype=float)
        if not np.all(np.isfinite(x)):
            return None
        px = np.asarray(self.camera.to_pixels(x + offsets), dtype=float)
        if not np.all(np.isfinite(px[0])):
            return None
        return px, x

    def _disc_radius_px(self, p_cam: FloatArray, stencil_px: FloatArray) -> float | None:
        """Projected radius of the sphere of radius ``disc_radius_m`` centred at ``p_cam``;
        ``stencil_px``: the pixels of its image point and of that point ± ``_STEP`` along
        each axis (:meth:`_project` with ``_STENCIL``; used by a perspective camera)."""
        r = self.config.disc_radius_m
        d = float(np.linalg.norm(p_cam))
        if d <= r * (1.0 + 1e-9):
            return None
        tan_half = r / math.sqrt(d * d - r * r)
        step = _STEP
        if isinstance(self.camera, Perspective):
            # f·r/sqrt(d² - r²), f the local pixel scale (lens distortion included)
            q = stencil_px  # rows: the point, then ± step along u, ± step along v
            cols = [(q[1] - q[2]) / (2 * step), (q[3] - q[4]) / (2 * step)]
        else:
            # the local scale of the projection on the viewing sphere
            n = p_cam / d
            e1 = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(n, e1)
            cols = []
            for e in (e1, e2):
                a = self._pixel(n + step * e)
                b = self._pixel(n - step * e)
                if a is None or b is None:
                    return None
                cols.append((a[0] - b[0]) / (2 * step))
        jac = np.column_stack(cols)
        scale = math.sqrt(abs(float(np.linalg.det(jac))))
        radius = scale * tan_half
        return radius if math.isfinite(radius) and radius > 0 else None

    def _marker_corners_px(self, p_world: FloatArray, R: FloatArray) -> FloatArray | None:
        """Pixels of the marker's corners (unit square order) for a marker at ``p_world``."""
        n = p_world / np.linalg.norm(p_world)
        ref = np.array([0.0, 1.0, 0.0]) if self.rig == "pan_tilt" else np.array([0.0, 0.0, 1.0])
        ex = np.cross(ref, n)
        if np.linalg.norm(ex) < 1e-9:
            ex = np.cross([1.0, 0.0, 0.0], n)
        ex /= np.linalg.norm(ex)
        ey = np.cross(n, ex)
        half = 0.5 * self.config.marker_size_m
        t = self._t_cam if self.rig == "pan_tilt" else np.zeros(3)
        for sign in (1.0, -1.0):  # the second pass mirrors a marker that reads mirrored
            corners = []
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                q = self._pixel(R @ (p_world + half * (sign * a * ex + b * ey)) + t)
                if q is None:
                    return None
                corners.append(q[0])
            c = np.array(corners)
            area = float(np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1]))
            if area > 0:
                return c
        return None

    # --- rendering --------------------------------------------------------------------

    def _placement(self, t_s: float) -> _Placement | None:
        """Where and how big the target is drawn at ``t_s`` (None: nothing to draw)."""
        tw = t_s - self.world_t0_s
        if not self.trajectory.visible(tw):
            return None
        p_world = np.asarray(self.trajectory.position(tw), dtype=float)
        R = self.world_to_camera(self._pose(t_s))
        p_cam = R @ p_world + self._t_cam if self.rig == "pan_tilt" else R @ p_world
        disc = self.config.target == "disc"
        projected = self._project(p_cam, _STENCIL if disc else _CENTRE)
        if projected is None:
            return None
        px = projected[0][0]
        if disc:
            radius = self._disc_radius_px(p_cam, projected[0])
            if radius is None:
                return None
            lo, hi = px - radius - 3, px + radius + 3
            return _Placement(px, radius, None, lo, hi)
        corners = self._marker_corners_px(p_world, R)
        if corners is None:
            return None
        centre = corners.mean(axis=0)
        # the quiet zone reaches one cell beyond the border: grow generously
        grown = centre + (corners - centre) * self._marker_extent
        return _Placement(px, 0.0, corners, grown.min(axis=0) - 3, grown.max(axis=0) + 3)

    def _draw(self, place: _Placement, patch: np.ndarray, offset_px: FloatArray) -> None:
        """Draw the target into ``patch``, whose pixel (0, 0) is image pixel ``offset_px``."""
        if place.corners_px is None:
            r = place.radius_px
            s = 8 if r <= 12 else 4 if r <= 40 else 2
            render_disc(patch, place.centre_px - offset_px, r, self.config.disc_bgr, s)
        else:
            H = homography_from_corners(place.corners_px - offset_px)
            # Through a lens with distortion, or a mirror, the image of the square is not
            # exactly projective: shift the drawn marker so its centre lands on the image
            # of the marker's centre (exact already for an undistorted perspective camera).
            centre = H @ np.array([0.5, 0.5, 1.0])
            shift = place.centre_px - offset_px - centre[:2] / centre[2]
            H = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]], [0.0, 0.0, 1.0]]) @ H
            render_marker(
                patch,
                H,
                self.config.marker_id,
                self.config.dictionary,
                quiet_zone_modules=self.config.marker_quiet_zone_modules,
            )

    def _sample_times(self, t_exposure_s: float) -> list[float]:
        cfg = self.config
        mid = t_exposure_s + 0.5 * cfg.exposure_s
        if not cfg.motion_blur or cfg.blur_samples == 1 or cfg.exposure_s == 0:
            return [mid]
        n = cfg.blur_samples
        return [t_exposure_s + cfg.exposure_s * (i + 0.5) / n for i in range(n)]

    def _hash(self, seq: int, salt: int) -> int:
        """A 64-bit hash of (seed, frame index, salt) (splitmix64): the frame's randomness."""
        z = (self.config.background_seed * 0x9E3779B97F4A7C15 + seq * 0xBF58476D1CE4E5B9) & _M64
        z = (z + salt * 0x94D049BB133111EB + 0x9E3779B97F4A7C15) & _M64
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
        return z ^ (z >> 31)

    def render_image(self, t_exposure_s: float, seq: int) -> np.ndarray:
        """The image of the frame exposed from ``t_exposure_s`` with index ``seq``."""
        cfg = self.config
        image = self._bank[self._hash(seq, 1) % len(self._bank)].copy()
        if self._hash(seq, 2) / 2.0**64 < cfg.dropout_probability:
            logger.debug("sim camera: frame %d drops the target", seq)
            return image
        places = [(t, self._placement(t)) for t in self._sample_times(t_exposure_s)]
        drawn = [p for _, p in places if p is not None]
        if not drawn:
            return image
        h, w = self._shape
        lo = np.min([p.lo_px for p in drawn], axis=0)
        hi = np.max([p.hi_px for p in drawn], axis=0)
        u0, v0 = max(0, math.floor(lo[0])), max(0, math.floor(lo[1]))
        u1, v1 = min(w, math.ceil(hi[0]) + 1), min(h, math.ceil(hi[1]) + 1)
        if u0 >= u1 or v0 >= v1:
            return image
        rows, cols = slice(v0, v1), slice(u0, u1)
        offset = np.array([u0, v0], dtype=float)
        clean = self._background[rows, cols]
        if len(places) == 1:
            patch = clean.copy()
            if places[0][1] is not None:
                self._draw(places[0][1], patch, offset)
        else:
            acc = np.zeros(clean.shape, np.float32)
            for _, place in places:
                sub = clean.copy()
                if place is not None:
                    self._draw(place, sub, offset)
                acc += sub
            patch = np.clip(np.rint(acc / len(places)), 0, 255).astype(np.uint8)
        if self._noisy:
            ny = self._hash(seq, 3) % (h - (v1 - v0) + 1)
            nx = self._hash(seq, 4) % (w - (u1 - u0) + 1)
            noise_rows, noise_cols = slice(ny, ny + v1 - v0), slice(nx, nx + u1 - u0)
            cv2.add(patch, self._noise_pos[noise_rows, noise_cols], dst=patch)
            cv2.subtract(patch, self._noise_neg[noise_rows, noise_cols], dst=patch)
        image[rows, cols] = patch
        return image

    def render(self, t_exposure_s: float, seq: int | None = None) -> Frame:
        """The frame exposed from ``t_exposure_s`` (``seq`` defaults to its frame index).

        ``t_capture_s`` is mid-exposure; with ``"old_timestamps"`` injected at the current
        clock time it is :data:`OLD_TIMESTAMP_OFFSET_S` earlier.
        """
        if not _is_number(t_exposure_s) or not math.isfinite(t_exposure_s):
            raise _bad("t_exposure_s", t_exposure_s, "a finite time in seconds")
        k = round(t_exposure_s * self.config.fps) if seq is None else int(seq)
        image = self.render_image(float(t_exposure_s), k)
        t_capture = float(t_exposure_s) + 0.5 * self.config.exposure_s
        if self._active("old_timestamps", self.clock.now_s()):
            t_capture -= OLD_TIMESTAMP_OFFSET_S
        return Frame(image, t_capture, k)

    # --- FrameSource ------------------------------------------------------------------

    def start(self) -> None:
        """Start producing frames: the first is the first exposure at or after now.

        Idempotent; after :meth:`close` it starts afresh. :meth:`latest` starts a camera that
        was never started; a closed one returns None.
        """
        with self._lock:
            if self._started:
                return
            self._started = True
            self._closed = False
            self._k_first = math.ceil(self.clock.now_s() * self.config.fps - _EPS_FRAME)
            self._last_k = None
            logger.debug("sim camera started at frame %d", self._k_first)

    def close(self) -> None:
        """Stop producing frames (idempotent)."""
        with self._lock:
            self._closed = True
            self._started = False

    @property
    def dropped(self) -> int:
        """Frames that became available but were superseded before :meth:`latest`."""
        return self._dropped

    def frame_time_s(self, seq: int) -> float:
        """Start of the exposure of frame ``seq``."""
        return seq / self.config.fps

    def available_s(self, seq: int) -> float:
        """When frame ``seq`` becomes available."""
        return seq / self.config.fps + self.config.latency_s

    def _newest_index(self, now_s: float) -> int:
        cfg = self.config
        return math.floor((now_s - cfg.latency_s) * cfg.fps + _EPS_FRAME)

    def latest(self, timeout_s: float = 0.0) -> Frame | None:
        """The newest available frame not returned before, else None.

        With ``timeout_s > 0`` and no new frame, waits (``clock.sleep_until``; with a
        ``SimClock`` this advances simulated time) until the next frame or the timeout.
        """
        if not _is_number(timeout_s) or not timeout_s >= 0:
            raise _bad("timeout_s", timeout_s, "a non-negative number of seconds")
        if not self._started and not self._closed:
            self.start()  # a FrameSource is used without start() by some callers
        frame = self._poll()
        if frame is not None or timeout_s <= 0:
            return frame
        now = self.clock.now_s()
        deadline = now + float(timeout_s)
        next_k = (self._last_k + 1) if self._last_k is not None else self._k_first
        target = min(deadline, max(now, self.available_s(next_k)))
        sleep_until = getattr(self.clock, "sleep_until", None)
        while sleep_until is not None:
            sleep_until(target)
            frame = self._poll()
            now = self.clock.now_s()
            if frame is not None or now >= deadline:
                return frame
            target = min(deadline, now + 0.5 / self.config.fps)
        return None

    def _poll(self) -> Frame | None:
        with self._lock:
            if self._closed or not self._started:
                return None
            now = self.clock.now_s()
            if self._active("freeze", now):
                return None
            k = self._newest_index(now)
            first_new = self._k_first if self._last_k is None else self._last_k + 1
            if k < first_new:
                return None
            skipped = k - first_new - self._frozen_between(first_new, k)
            if self._active("repeat", now) and self._last_frame is not None:
                self._dropped += skipped + 1
                self._last_k = k
                logger.debug("sim camera: frame %d replaced by a repeat of the last", k)
                return self._last_frame
            self._dropped += skipped
            frame = self.render(self.frame_time_s(k), k)
            self._last_k = k
            self._last_frame = frame
            return frame

    def _frozen_between(self, k0: int, k1: int) -> int:
        """Frames in ``[k0, k1)`` whose availability fell in a freeze (never produced)."""
        count = 0
        for inj in self._injections:
            if inj.kind != "freeze":
                continue
            a = max(k0, math.ceil((inj.start_s - self.config.latency_s) * self.config.fps))
            b = min(k1, math.ceil((inj.end_s - self.config.latency_s) * self.config.fps))
            count += max(0, b - a)
        return count

    # --- faults -----------------------------------------------------------------------

    def inject(self, kind: str, duration_s: float, start_s: float | None = None) -> None:
        """Misbehave for ``duration_s`` from ``start_s`` (default: now).

        ``"freeze"``: no new frames (frames due then are never produced); ``"repeat"``:
        each new frame is replaced by the last one returned, same ``seq`` and stamp (the
        replaced frames count as dropped);
        ``"old_timestamps"``: frames stamped :data:`OLD_TIMESTAMP_OFFSET_S` in the past.
        """
        if kind not in INJECTIONS:
            raise _bad("inject kind", kind, ", ".join(INJECTIONS))
        if not _is_number(duration_s) or not 0 < duration_s < math.inf:
            raise _bad("duration_s", duration_s, "a positive finite number of seconds")
        t0 = self.clock.now_s() if start_s is None else start_s
        if not _is_number(t0) or not math.isfinite(t0):
            raise _bad("start_s", start_s, "None or a finite time in seconds")
        with self._lock:
            self._injections.append(_Injection(kind, float(t0), float(t0) + float(duration_s)))
        logger.info("sim camera: %s from %.3f s for %.3f s", kind, t0, duration_s)

    def clear_injections(self) -> None:
        """Cancel every injected fault."""
        with self._lock:
            self._injections.clear()

    def _active(self, kind: str, t_s: float) -> bool:
        return any(i.kind == kind and i.start_s <= t_s < i.end_s for i in self._injections)

    # --- ground truth -----------------------------------------------------------------

    def _omega(self, p_world: FloatArray) -> FloatArray:
        if self.rig == "pan_tilt":
            return world_angles(p_world)
        x, y, z = (float(v) for v in p_world)
        r = math.sqrt(x * x + y * y + z * z)
        return np.array((math.atan2(-x, y), math.atan2(-y, z + self.camera.l * r)))

    def truth(self, t_s: float) -> Truth:
        """The ground truth at ``t_s`` (see :class:`Truth`)."""
        tw = t_s - self.world_t0_s
        p_world = np.asarray(self.trajectory.position(tw), dtype=float)
        theta = self._pose(t_s)
        p_cam = self.to_camera(theta, p_world)
        projected = self._pixel(p_cam)
        omega = self._omega(p_world)
        if self.rig == "pan_tilt":
            omega_dot = np.asarray(self.trajectory.angular_velocity(tw), dtype=float)
        else:
            h = 1e-4
            a = self._omega(np.asarray(self.trajectory.position(tw - h), dtype=float))
            b = self._omega(np.asarray(self.trajectory.position(tw + h), dtype=float))
            omega_dot = (b - a) / (2 * h)
        h_px, w_px = self._shape
        visible = False
        px = xn = None
        if projected is not None:
            px, xn = projected
            inside = -0.5 <= px[0] <= w_px - 0.5 and -0.5 <= px[1] <= h_px - 0.5
            visible = bool(inside and self.trajectory.visible(tw))
        return Truth(
            t_s=float(t_s),
            visible=visible,
            target_px=px,
            x_norm=xn,
            omega=omega,
            omega_dot=omega_dot,
            theta=theta,
            distance_m=float(np.linalg.norm(p_world)),
        )

    def __repr__(self) -> str:
        return (
            f"SimCamera(rig={self.rig!r}, target={self.config.target!r}, "
            f"{self.config.width_px}x{self.config.height_px}@{self.config.fps:g} fps)"
        )
