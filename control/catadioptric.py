"""Static catadioptric applications (Sec. 2.4.3): perspective views, bearings and floor
range from a parabolic omnidirectional camera.

Image points are normalized catadioptric coordinates of a parabolic mirror with parameter
``p`` (``l = 1``, ``m - l = 2p``; Eq. 18 and Table 3, including Eq. 18's y sign).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.cameras import Catadioptric, Perspective
from foveate.control.types import FloatArray


def _split(x: ArrayLike, p: float) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    if not p > 0:
        raise ValueError(f"mirror parameter p must be positive, got {p!r}")
    a = np.asarray(x, dtype=float)
    if a.ndim == 0 or a.shape[-1] != 2:
        raise ValueError(f"expected image points of shape (..., 2), got shape {a.shape}")
    xi, yi = a[..., 0], a[..., 1]
    return xi, yi, xi * xi + yi * yi, 4.0 * p * p


def to_perspective(x: ArrayLike, p: float) -> FloatArray:
    """Catadioptric → perspective image point ``f_p`` (Eq. 24): ``(X/Z, Y/Z)``.

    Defined in front of the viewpoint (``x_i² + y_i² < 4p²``, i.e. ``Z > 0``); NaN beyond.
    """
    xi, yi, r2, q = _split(x, p)
    den = np.where(q - r2 > 0, q - r2, np.nan)
    return np.stack((4.0 * p * xi / den, -4.0 * p * yi / den), axis=-1)


def bearing(x: ArrayLike, p: float) -> FloatArray:
    """Spherical bearing ``(φ_s, ψ_s)`` of an image point (Eq. 25, corrected).

    ``φ_s = atan2(X, Z)``, ``ψ_s = atan(Y / sqrt(X² + Z²))`` of the world ray, with the
    camera frame's Y axis (down in a forward-looking camera). The printed ψ_s denominator
    is wrong; the correct one is ``sqrt((4p² - x_i² - y_i²)² + 16 p² x_i²)``.
    """
    xi, yi, r2, q = _split(x, p)
    phi = np.arctan2(4.0 * p * xi, q - r2)
    psi = np.arctan2(-4.0 * p * yi, np.sqrt((q - r2) ** 2 + 16.0 * p * p * xi * xi))
    return np.stack((phi, psi), axis=-1)


def floor_range(x: ArrayLike, p: float, h: float) -> Any:
    """Distance from the viewpoint to a floor point imaged at ``x`` (Sec. 2.4.3, corrected).

    For a camera on the ceiling looking down (its Z axis vertical) at height ``h`` above the
    floor: ``ρ_s = h (4p² + x_i² + y_i²) / (4p² - x_i² - y_i²)``; NaN at or beyond the
    horizon (``x_i² + y_i² >= 4p²``), which no floor point reaches.
    """
    if not h > 0:
        raise ValueError(f"height h must be positive, got {h!r}")
    _xi, _yi, r2, q = _split(x, p)
    den = np.where(q - r2 > 0, q - r2, np.nan)
    return h * (q + r2) / den


def perspective_maps(
    cata: Catadioptric, persp: Perspective, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps that render a perspective view from a catadioptric image.

    Both cameras share the effective viewpoint and axes. ``size`` is the output
    ``(width, height)`` in pixels. For each output pixel the perspective ray is projected
    through the catadioptric model (pixels of ``cata.K``); pixels whose ray the mirror does
    not see map to ``-1`` (outside the source image).
    """
    w, h = size
    if w <= 0 or h <= 0:
        raise ValueError(f"size must be a positive (width, height), got {size!r}")
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    rays = persp.lift(persp.to_normalized(np.stack((u, v), axis=-1)))
    uv = cata.to_pixels(cata.project(rays))
    uv = np.where(np.isfinite(uv), uv, -1.0)
    return uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32)


def warp_to_perspective(
    image: np.ndarray, cata: Catadioptric, persp: Perspective, size: tuple[int, int]
) -> np.ndarray:
    """A geometrically correct perspective view of a catadioptric image (``cv2.remap``)."""
    import cv2  # local import: the rest of foveate.control is pure numpy

    map_x, map_y = perspective_maps(cata, persp, size)
    out: np.ndarray = cv2.remap(
        image, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
    )
    return out
