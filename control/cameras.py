"""Camera models: the perspective camera (Eq. 12) and the unified central catadioptric
model (Eq. 18, the unit-sphere model of Fig. 4) with the mirror parameters of Table 3.

Camera frame: x right, y down, z forward. ``project`` maps 3D points ``(..., 3)`` to
normalized image coordinates ``(..., 2)`` (the paper's ``x_i`` with ``K = I``); ``lift``
maps normalized image points back to unit rays; ``to_pixels`` / ``to_normalized`` apply the
intrinsics ``K`` (and, for the perspective camera, OpenCV's radial-tangential distortion).
Points outside a model's domain project to NaN: they are not visible, which ``visible``
reports without NaNs.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.types import FloatArray

_UNDISTORT_ITERATIONS = 20
_NEWTON_ITERATIONS = 12


def _intrinsics(K: ArrayLike | None) -> FloatArray:
    if K is None:
        return np.eye(3)
    K = np.array(K, dtype=float)
    if K.shape != (3, 3) or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise ValueError(f"K must be a 3x3 intrinsics matrix with last row (0, 0, 1), got {K!r}")
    if K[0, 0] == 0 or K[1, 1] == 0:
        raise ValueError("K must have non-zero focal lengths")
    return K


def _apply_K(K: FloatArray, x: ArrayLike) -> FloatArray:
    x = np.asarray(x, dtype=float)
    u = K[0, 0] * x[..., 0] + K[0, 1] * x[..., 1] + K[0, 2]
    v = K[1, 1] * x[..., 1] + K[1, 2]
    return np.stack((u, v), axis=-1)


def _invert_K(K: FloatArray, uv: ArrayLike) -> FloatArray:
    uv = np.asarray(uv, dtype=float)
    y = (uv[..., 1] - K[1, 2]) / K[1, 1]
    x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack((x, y), axis=-1)


def _unit(v: FloatArray) -> FloatArray:
    n: FloatArray = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return n


class CameraModel(enum.StrEnum):
    """The camera models (``camera.model``)."""

    PERSPECTIVE = "perspective"
    PARABOLIC = "parabolic"
    HYPERBOLIC = "hyperbolic"
    ELLIPTICAL = "elliptical"


@dataclass(frozen=True)
class Perspective:
    """Pinhole camera ``x_i = (X/Z, Y/Z)`` (Eq. 12) with intrinsics ``K``.

    ``dist`` holds OpenCV distortion coefficients ``(k1, k2, p1, p2[, k3])``; they act only
    between normalized coordinates and pixels (``to_pixels`` / ``to_normalized``), so that
    ``project`` and ``lift`` are the ideal model of the paper.
    """

    K: FloatArray = field(default_factory=lambda: np.eye(3))
    dist: FloatArray = field(default_factory=lambda: np.zeros(5))
    l: float = 0.0
    m: float = 1.0

    def __init__(self, K: ArrayLike | None = None, dist: ArrayLike | None = None) -> None:
        object.__setattr__(self, "K", _intrinsics(K))
        d = np.zeros(5)
        if dist is not None:
            given = np.asarray(dist, dtype=float).ravel()
            if given.size not in (4, 5, 8) or not np.all(np.isfinite(given)):
                raise ValueError(f"dist must hold 4, 5 or 8 finite coefficients, got {given!r}")
            if given.size == 8 and np.any(given[5:] != 0):
                raise ValueError("rational distortion (k4..k6) is not supported")
            d[: min(5, given.size)] = given[:5]
        object.__setattr__(self, "dist", d)
        object.__setattr__(self, "l", 0.0)
        object.__setattr__(self, "m", 1.0)

    @classmethod
    def from_focal(cls, f_px: float, cx_px: float = 0.0, cy_px: float = 0.0) -> Perspective:
        """A camera with square pixels of focal length ``f_px`` and principal point."""
        return cls(np.array([[f_px, 0.0, cx_px], [0.0, f_px, cy_px], [0.0, 0.0, 1.0]]))

    def visible(self, points: ArrayLike) -> np.ndarray:
        """``True`` where a point lies in front of the camera (``Z > 0``)."""
        p = np.asarray(points, dtype=float)
        return np.asarray(p[..., 2] > 0)

    def project(self, points: ArrayLike) -> FloatArray:
        """Normalized image coordinates of 3D points; NaN where ``Z <= 0``."""
        p = np.asarray(points, dtype=float)
        z = np.where(p[..., 2] > 0, p[..., 2], np.nan)
        return np.stack((p[..., 0] / z, p[..., 1] / z), axis=-1)

    def lift(self, x: ArrayLike) -> FloatArray:
        """Unit rays ``(X, Y, Z)`` through normalized image points."""
        x = np.asarray(x, dtype=float)
        return _unit(np.stack((x[..., 0], x[..., 1], np.ones_like(x[..., 0])), axis=-1))

    def distort(self, x: ArrayLike) -> FloatArray:
        """Apply the lens distortion to ideal normalized coordinates."""
        x = np.asarray(x, dtype=float)
        k1, k2, p1, p2, k3 = self.dist
        u, v = x[..., 0], x[..., 1]
        r2 = u * u + v * v
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        du = 2.0 * p1 * u * v + p2 * (r2 + 2.0 * u * u)
        dv = p1 * (r2 + 2.0 * v * v) + 2.0 * p2 * u * v
        return np.stack((u * radial + du, v * radial + dv), axis=-1)

    def undistort(self, xd: ArrayLike) -> FloatArray:
        """Invert :meth:`distort`.

        Fixed-point iteration, as OpenCV's undistortPoints, then damped Newton steps on
        ``distort(x) = xd`` from the better of that result and ``xd`` itself: the fixed
        point alone diverges where a strong barrel distortion flattens the image (a wide
        lens's periphery), Newton converges wherever the distortion is invertible.
        """
        xd = np.asarray(xd, dtype=float)
        if not np.any(self.dist):
            return xd.copy()
        k1, k2, p1, p2, k3 = self.dist
        u, v = xd[..., 0].copy(), xd[..., 1].copy()
        for _ in range(_UNDISTORT_ITERATIONS):
            r2 = u * u + v * v
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            du = 2.0 * p1 * u * v + p2 * (r2 + 2.0 * u * u)
            dv = p1 * (r2 + 2.0 * v * v) + 2.0 * p2 * u * v
            u = (xd[..., 0] - du) / radial
            v = (xd[..., 1] - dv) / radial
        return self._newton(xd, np.stack((u, v), axis=-1))

    def _newton(self, xd: FloatArray, x: FloatArray) -> FloatArray:
        def residual(p: FloatArray) -> FloatArray:
            e = self.distort(p) - xd
            return np.where(np.isfinite(e), e, np.inf)

        def norm(e: FloatArray) -> FloatArray:
            return np.asarray(np.hypot(e[..., 0], e[..., 1]))

        e_fp, e_id = residual(x), residual(xd)
        better = (norm(e_id) < norm(e_fp))[..., None]
        x = np.where(better, xd, x)
        e = np.where(better, e_id, e_fp)
        k1, k2, p1, p2, k3 = self.dist
        for _ in range(_NEWTON_ITERATIONS):
            n = norm(e)
            if not np.any(n > 1e-13):
                break
            u, v = x[..., 0], x[..., 1]
            r2 = u * u + v * v
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)  # d radial / d r2
            a = radial + 2.0 * u * u * dradial + 2.0 * p1 * v + 6.0 * p2 * u
            b = 2.0 * u * v * dradial + 2.0 * p1 * u + 2.0 * p2 * v
            c = 2.0 * u * v * dradial + 2.0 * p1 * u + 2.0 * p2 * v
            d = radial + 2.0 * v * v * dradial + 6.0 * p1 * v + 2.0 * p2 * u
            det = a * d - b * c
            safe = np.where(np.abs(det) > 1e-12, det, np.nan)
            step = np.stack(
                ((d * e[..., 0] - b * e[..., 1]) / safe, (a * e[..., 1] - c * e[..., 0]) / safe),
                axis=-1,
            )
            step = np.where(np.isfinite(step), step, 0.0)
            scale = np.ones(n.shape)
            for _ in range(8):  # halve the step until the residual falls
                trial = x - scale[..., None] * step
                e_trial = residual(trial)
                worse = norm(e_trial) > n
                if not np.any(worse):
                    break
                scale = np.where(worse, 0.5 * scale, scale)
            ok = (norm(e_trial) <= n)[..., None]
            x = np.where(ok, trial, x)
            e = np.where(ok, e_trial, e)
        return x

    def to_pixels(self, x: ArrayLike) -> FloatArray:
        """Pixels ``(u, v)`` of ideal normalized image points (distortion applied)."""
        return _apply_K(self.K, self.distort(x))

    def to_normalized(self, uv: ArrayLike) -> FloatArray:
        """Ideal normalized image points of pixels (distortion removed)."""
        return self.undistort(_invert_K(self.K, uv))


@dataclass(frozen=True)
class Catadioptric:
    """Unified central catadioptric camera (Eq. 18; Fig. 4's unit-sphere model).

    A point is projected onto the unit sphere about the effective viewpoint, then from
    ``(0, 0, -l)`` onto a plane perpendicular to z at distance ``m - l`` from that point
    (the paper's Fig. 4 text says "the plane z = m", which would scale the image by
    ``m + l``; Eq. 18, the mirrors' geometry and this class use ``m - l``):
    ``x_i = (m - l) X / (Z + l r)``, ``y_i = -(m - l) Y / (Z + l r)``, ``r = |(X, Y, Z)|``.
    The sign of ``y_i`` is the paper's (a mirror image, opposite to Eq. 12). OpenCV's
    ``omnidir`` (Mei) model is the same map with ``xi = l``, focal scaled by ``m - l``, and no
    flip. Visible points have ``Z + l r > 0``.
    """

    l: float
    m: float
    K: FloatArray = field(default_factory=lambda: np.eye(3))

    def __init__(self, l: float, m: float, K: ArrayLike | None = None) -> None:
        if not (math.isfinite(l) and math.isfinite(m)) or not 0.0 <= l <= 1.0:
            raise ValueError(f"mirror parameter l must be in [0, 1], got l={l!r}")
        if m - l == 0:
            raise ValueError(f"mirror parameters need m != l, got l={l!r}, m={m!r}")
        object.__setattr__(self, "l", float(l))
        object.__setattr__(self, "m", float(m))
        object.__setattr__(self, "K", _intrinsics(K))

    @classmethod
    def parabolic(cls, p: float, K: ArrayLike | None = None) -> Catadioptric:
        """Parabolic mirror with latus rectum ``4p`` and an orthographic camera (Table 3)."""
        _positive("p", p)
        return cls(1.0, 1.0 + 2.0 * p, K)

    @classmethod
    def hyperbolic(cls, d: float, p: float, K: ArrayLike | None = None) -> Catadioptric:
        """Hyperbolic mirror, foci distance ``d``, latus rectum ``4p`` (Table 3)."""
        _positive("d", d)
        _positive("p", p)
        n = math.sqrt(d * d + 4.0 * p * p)
        return cls(d / n, (d + 2.0 * p) / n, K)

    @classmethod
    def elliptical(cls, d: float, p: float, K: ArrayLike | None = None) -> Catadioptric:
        """Elliptical mirror, foci distance ``d``, latus rectum ``4p`` (Table 3)."""
        _positive("d", d)
        _positive("p", p)
        n = math.sqrt(d * d + 4.0 * p * p)
        return cls(d / n, (d - 2.0 * p) / n, K)

    @classmethod
    def planar(cls, K: ArrayLike | None = None) -> Catadioptric:
        """Planar mirror (``l = 0, m = 1``): a perspective view, mirrored in y."""
        return cls(0.0, 1.0, K)

    def _den(self, p: FloatArray) -> FloatArray:
        den: FloatArray = p[..., 2] + self.l * np.linalg.norm(p, axis=-1)
        return den

    def visible(self, points: ArrayLike) -> np.ndarray:
        """``True`` where a point projects into the image (``Z + l r > 0``)."""
        p = np.asarray(points, dtype=float)
        return np.asarray(self._den(p) > 1e-12 * np.linalg.norm(p, axis=-1))

    def project(self, points: ArrayLike) -> FloatArray:
        """Normalized catadioptric image coordinates (Eq. 18); NaN where not visible."""
        p = np.asarray(points, dtype=float)
        den = self._den(p)
        den = np.where(self.visible(p), den, np.nan)
        k = (self.m - self.l) / den
        return np.stack((k * p[..., 0], -k * p[..., 1]), axis=-1)

    def lift(self, x: ArrayLike) -> FloatArray:
        """Points on the unit sphere (unit rays from the viewpoint) of image points."""
        x = np.asarray(x, dtype=float)
        u = x[..., 0] / (self.m - self.l)
        v = -x[..., 1] / (self.m - self.l)
        rho2 = u * u + v * v
        lam = (self.l + np.sqrt(1.0 + (1.0 - self.l**2) * rho2)) / (1.0 + rho2)
        return np.stack((lam * u, lam * v, lam - self.l), axis=-1)

    def to_pixels(self, x: ArrayLike) -> FloatArray:
        """Pixels of normalized catadioptric image points."""
        return _apply_K(self.K, x)

    def to_normalized(self, uv: ArrayLike) -> FloatArray:
        """Normalized catadioptric image points of pixels."""
        return _invert_K(self.K, uv)


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"mirror parameter {name} must be a positive number, got {value!r}")


Camera = Perspective | Catadioptric
