"""The camera's mount on the tilt link: rotation, offset, and the parallax of a range.

The paper's laws (Sec. 3.4–3.5) assume the camera frame *is* the tilt link's frame (the
head frame): both axes through the optical centre and no rotation between them. A real
bracket is off by a degree or two and the optical centre sits some millimetres from the
axes. This module maps between the real camera's normalized image points and the image
points of the ideal camera of the paper (the *link* camera: at the axes' intersection,
aligned with the link), so that the laws stay exact on a real rig.

Conventions. The link frame is the paper's camera frame at the head pose (x right, y down,
z forward). The camera's orientation relative to the link is given by ``rpy = (roll,
pitch, yaw)``: starting from the link's axes, the camera is turned about its z axis
(optical axis) by ``roll``, then about its (new) x axis by ``pitch``, then about its (new)
y axis by ``yaw`` (right-handed). The camera's axes in link coordinates are the columns of
``C = Rz(roll) Rx(pitch) Ry(yaw)``; a link-frame point ``p`` is ``C.T @ (p - o)`` in the
camera frame, where ``o`` is the optical centre in the link frame (metres).

A point of the world is seen along the ray from the optical centre; the ideal link camera
sees it along the ray from the axes' intersection. With ``o != 0`` the two differ by a
parallax that depends on the target's range ``D`` (its distance from the axes'
intersection, the distance the world frame measures); without a range only the rotation is
removed (the parallax is left). All functions broadcast over leading dimensions.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.errors import FoveateError
from foveate.control.rotations import Rx, Ry, Rz
from foveate.control.types import FloatArray


class MountError(FoveateError, ValueError):
    """An invalid camera mount (non-finite angles, offset or range)."""


def camera_axes(rpy_rad: ArrayLike) -> FloatArray:
    """``C = Rz(roll) Rx(pitch) Ry(yaw)``: the camera's axes (columns) in link coordinates."""
    r = np.asarray(rpy_rad, dtype=float)
    return Rz(r[..., 0]) @ Rx(r[..., 1]) @ Ry(r[..., 2])


def link_to_camera_rotation(rpy_rad: ArrayLike) -> FloatArray:
    """The rotation taking link-frame vectors to camera-frame vectors, ``C.T``."""
    return np.swapaxes(camera_axes(rpy_rad), -1, -2)


def rpy_of(C: ArrayLike) -> FloatArray:
    """``(roll, pitch, yaw)`` of camera axes ``C`` (the inverse of :func:`camera_axes`).

    ``C = Rz(r) Rx(p) Ry(y)`` has ``C[2, 1] = sin p``, ``C[2, 0] = -cos p sin y``,
    ``C[2, 2] = cos p cos y``, ``C[0, 1] = -sin r cos p``, ``C[1, 1] = cos r cos p``.
    """
    C = np.asarray(C, dtype=float)
    p = np.arcsin(np.clip(C[..., 2, 1], -1.0, 1.0))
    y = np.arctan2(-C[..., 2, 0], C[..., 2, 2])
    r = np.arctan2(-C[..., 0, 1], C[..., 1, 1])
    return np.stack((r, p, y), axis=-1)


def absorb_pitch(rpy_rad: ArrayLike) -> tuple[FloatArray, float]:
    """The same mount written with pitch 0 and a tilt zero shift ``τ``.

    A camera pitch and a tilt zero error are rotations about the same axis only when the
    pitch is next to the tilt joint; with roll and yaw present they agree to first order.
    Exactly: find ``(roll', yaw')`` and ``τ`` with
    ``C(roll, pitch, yaw) = Rx(τ) C(roll', 0, yaw')`` — the camera seen from a link tilted
    by ``τ`` more (``Rx(−(α_t + τ))`` in ``R(Θ)``). Returns ``((roll', 0, yaw'), τ)``.
    ``Rx(−τ) C = Rz(r') Ry(y')`` fixes ``τ`` by its (2, 1) entry being 0; for a pure pitch
    ``τ = pitch``.
    """
    C = camera_axes(rpy_rad)
    # row 2 of Rx(-τ) is (0, -sin τ, cos τ): zero entry (2, 1) ⇔ tan τ = C[2, 1] / C[1, 1]
    tau = math.atan2(float(C[2, 1]), float(C[1, 1]))
    M = Rx(-tau) @ C  # = Rz(r') Ry(y') = [[cr cy, -sr, cr sy], [sr cy, cr, sr sy], [-sy, 0, cy]]
    r = math.atan2(-float(M[0, 1]), float(M[1, 1]))
    y = math.atan2(-float(M[2, 0]), float(M[2, 2]))
    return np.array([r, 0.0, y]), tau


def range_from_size(size_px: float, size_m: float, f_px: float) -> float | None:
    """Distance from the optical centre of a target of known size seen ``size_px`` across.

    A sphere of diameter ``size_m`` subtends a half-angle ``a`` with ``sin a = size_m / 2 / d``
    and images (near the axis) ``2 f tan a`` pixels across; a square facing the camera
    images ``f size_m / d``, the same to within ``a²``. None for a non-positive size.
    """
    if not size_px > 0 or not size_m > 0 or not f_px > 0:
        return None
    half = math.atan(0.5 * size_px / f_px)
    return 0.5 * size_m / math.sin(half)


@dataclass(frozen=True)
class CameraMount:
    """The camera on the tilt link: ``rpy_rad`` (see the module docstring), ``offset_m``."""

    rpy_rad: FloatArray = field(default_factory=lambda: np.zeros(3))
    offset_m: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        rpy = np.asarray(self.rpy_rad, dtype=float).reshape(3)
        off = np.asarray(self.offset_m, dtype=float).reshape(3)
        if not (np.all(np.isfinite(rpy)) and np.all(np.isfinite(off))):
            raise MountError(f"camera mount: rpy {rpy} and offset {off} must be finite")
        if np.any(np.abs(rpy) > math.pi / 4 + 1e-12):
            raise MountError(f"camera mount: rpy {rpy} rad exceeds ±45°")
        object.__setattr__(self, "rpy_rad", rpy)
        object.__setattr__(self, "offset_m", off)
        object.__setattr__(self, "_R", link_to_camera_rotation(rpy))

    @property
    def R_cl(self) -> FloatArray:
        """Link → camera rotation."""
        return self._R  # type: ignore[attr-defined]

    @property
    def is_identity(self) -> bool:
        return not np.any(self.rpy_rad) and not np.any(self.offset_m)

    def _link_point(self, u: FloatArray, range_m: float | None) -> FloatArray:
        """The point on the link-frame ray ``o + s u`` (``u`` unit) at distance ``range_m``
        from the origin (``s`` the positive root of ``|o + s u| = D``); ``u`` without range."""
        o = self.offset_m
        if range_m is None or not np.any(o):
            return u
        D = float(range_m)
        if not float(np.linalg.norm(o)) < D:
            raise MountError(f"range {D} m is inside the camera offset {np.linalg.norm(o)} m")
        b = u @ o
        s = -b + np.sqrt(b * b - o @ o + D * D)
        return o + s[..., None] * u

    def camera_to_link(self, x: ArrayLike, range_m: float | None = None) -> FloatArray:
        """The link camera's image point of what the real camera sees at ``x``.

        NaN where the point is behind the link camera's image plane.
        """
        x = np.asarray(x, dtype=float)
        d = np.stack((x[..., 0], x[..., 1], np.ones_like(x[..., 0])), axis=-1)
        u = d @ self.R_cl  # R_cl.T @ d, row-wise
        u = u / np.linalg.norm(u, axis=-1, keepdims=True)
        p = self._link_point(u, range_m)
        z = np.where(p[..., 2] > 0, p[..., 2], np.nan)
        return np.stack((p[..., 0] / z, p[..., 1] / z), axis=-1)

    def link_to_camera(self, x_link: ArrayLike, range_m: float | None = None) -> FloatArray:
        """The real camera's image point of a target the link camera sees at ``x_link``
        (at ``range_m`` from the axes' intersection; without it, infinitely far)."""
        x = np.asarray(x_link, dtype=float)
        d = np.stack((x[..., 0], x[..., 1], np.ones_like(x[..., 0])), axis=-1)
        u = d / np.linalg.norm(d, axis=-1, keepdims=True)
        p = u if range_m is None else float(range_m) * u - self.offset_m
        c = p @ self.R_cl.T
        z = np.where(c[..., 2] > 0, c[..., 2], np.nan)
        return np.stack((c[..., 0] / z, c[..., 1] / z), axis=-1)

    def head_range(self, x: ArrayLike, camera_range_m: float) -> float:
        """Distance from the axes' intersection of the point seen at ``x`` at
        ``camera_range_m`` from the optical centre: ``|o + s C d̂|``."""
        x = np.asarray(x, dtype=float)
        d = np.array([x[0], x[1], 1.0])
        u = self.R_cl.T @ (d / np.linalg.norm(d))
        return float(np.linalg.norm(self.offset_m + camera_range_m * u))


class RangeSource(enum.StrEnum):
    """Where the loop's target range comes from (status ``range_source``)."""

    CONFIG = "config"  # tracking.target_distance_m
    SIZE = "size"  # the target's apparent size and detector.target_size_m
    NONE = "none"  # unknown: the parallax of an offset camera is left


class SizeRange:
    """The target's range from the axes' intersection, from its apparent size.

    ``size_m`` is the target's true size (the detector's knowledge), ``f_px`` the focal
    length; ranges are smoothed exponentially (``smoothing`` the weight of a new one).
    """

    def __init__(
        self, size_m: float, f_px: float, mount: CameraMount | None, smoothing: float = 0.3
    ) -> None:
        self.size_m = size_m
        self.f_px = f_px
        self.mount = mount
        self.smoothing = smoothing
        self.range_m: float | None = None

    def update(self, x: ArrayLike, size_px: float) -> float | None:
        """Fold in a target seen at ``x`` (normalized), ``size_px`` across; the range."""
        d = range_from_size(size_px, self.size_m, self.f_px)
        if d is None or not math.isfinite(d):
            return self.range_m
        if self.mount is not None:
            d = self.mount.head_range(x, d)
        a = self.smoothing
        self.range_m = d if self.range_m is None else (1 - a) * self.range_m + a * d
        return self.range_m
