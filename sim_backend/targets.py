"""Rendering of tracking targets into camera images, with known sub-pixel ground truth.

Pixel convention (OpenCV's): the centre of pixel ``(u, v)`` (column, row) is the point
``(u, v)``; pixel ``(u, v)`` covers ``[u - 0.5, u + 0.5] x [v - 0.5, v + 0.5]``.

Both renderers anti-alias by supersampling: each output pixel is the mean of
``supersample x supersample`` sub-pixel samples, which is what rendering at ``supersample``
times the resolution followed by ``cv2.resize(..., INTER_AREA)`` gives. They draw only inside
the bounding box of the target, so that they are cheap enough to run per simulated frame.
"""

from __future__ import annotations

import logging
import math

import cv2
import numpy as np
from numpy.typing import ArrayLike

from foveate.control.errors import FoveateError

logger = logging.getLogger(__name__)

#: Dictionaries for :func:`render_marker` and the marker detector, by name.
DICTIONARY_NAMES: tuple[str, ...] = tuple(
    sorted(name for name in dir(cv2.aruco) if name.startswith("DICT_") and name.upper() == name)
)


class TargetRenderError(FoveateError, ValueError):
    """Invalid arguments for a target renderer."""


def aruco_dictionary(dictionary: str | cv2.aruco.Dictionary) -> cv2.aruco.Dictionary:
    """The OpenCV dictionary named ``dictionary`` (e.g. ``"DICT_4X4_50"``,
    ``"DICT_APRILTAG_36h11"``; case of the family suffix does not matter), or ``dictionary``
    itself when it already is one."""
    if isinstance(dictionary, cv2.aruco.Dictionary):
        return dictionary
    if not isinstance(dictionary, str):
        raise TargetRenderError(
            f"dictionary must be a name or a cv2.aruco.Dictionary, got {dictionary!r}"
        )
    key = dictionary.strip().upper()
    if not key.startswith("DICT_"):
        key = "DICT_" + key
    if key not in DICTIONARY_NAMES:
        raise TargetRenderError(
            f"unknown marker dictionary {dictionary!r}; known: {', '.join(DICTIONARY_NAMES)}"
        )
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key))


def _check_image(image: np.ndarray) -> None:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise TargetRenderError("image must be a uint8 numpy array")
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3)):
        raise TargetRenderError(f"image must be HxW or HxWx3, got shape {image.shape}")


def _check_supersample(supersample: int) -> int:
    if isinstance(supersample, bool) or not isinstance(supersample, int | np.integer):
        raise TargetRenderError(f"supersample must be an integer >= 1, got {supersample!r}")
    if not 1 <= int(supersample) <= 32:
        raise TargetRenderError(f"supersample must be in [1, 32], got {supersample!r}")
    return int(supersample)


def _colour(image: np.ndarray, value: ArrayLike) -> np.ndarray:
    """The colour ``value`` as float channels matching ``image``."""
    c = np.asarray(value, dtype=float).ravel()
    channels = 1 if image.ndim == 2 else image.shape[2]
    if c.size == 1:
        c = np.repeat(c, channels)
    if c.size != channels or not np.all(np.isfinite(c)) or np.any(c < 0) or np.any(c > 255):
        raise TargetRenderError(
            f"colour must be {channels} value(s) in [0, 255] for this image, got {value!r}"
        )
    return c


def _blend(image: np.ndarray, rows: slice, cols: slice, alpha: np.ndarray, src: np.ndarray) -> None:
    """``image[rows, cols] = alpha * src + (1 - alpha) * image`` with rounding; ``src`` is
    an image of the region or one colour (a vector of the image's channels)."""
    region = image[rows, cols].astype(float)
    if image.ndim == 3:
        a = alpha[..., None]
        src = src if src.ndim in (1, 3) else src[..., None]
    else:
        a = alpha
    out = a * src + (1.0 - a) * region
    image[rows, cols] = np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _run_length(d2: np.ndarray, rr: float, ascending: np.ndarray) -> np.ndarray:
    """For each ``d2``: how many leading entries ``a`` of ``ascending`` have
    ``fl(d2 + a) <= rr`` (a prefix, as ``fl(d2 + a)`` does not fall as ``a`` grows)."""
    n = ascending.size
    if n == 0:
        return np.zeros(d2.shape, np.intp)
    count = np.searchsorted(ascending, rr - d2, side="right")
    while True:  # the subtraction rounds: settle on the exact comparison
        over = (count > 0) & (d2 + ascending[np.maximum(count - 1, 0)] > rr)
        under = (count < n) & (d2 + ascending[np.minimum(count, n - 1)] <= rr)
        if not (over.any() or under.any()):
            return count
        count = count - over + under


def disc_coverage(
    shape: tuple[int, int], center_px: ArrayLike, radius_px: float, supersample: int = 8
) -> tuple[slice, slice, np.ndarray]:
    """Fractional coverage of the disc over the pixels of an image of ``shape`` (rows, cols).

    Returns ``(rows, cols, alpha)``: ``alpha`` (float, in [0, 1]) covers ``image[rows, cols]``,
    the disc's bounding box clipped to the image (possibly empty).
    """
    s = _check_supersample(supersample)
    cx, cy = (float(v) for v in np.asarray(center_px, dtype=float).ravel()[:2])
    r = float(radius_px)
    if not (math.isfinite(cx) and math.isfinite(cy) and math.isfinite(r) and r > 0):
        raise TargetRenderError(
            f"disc needs a finite centre and a positive radius, got centre={center_px!r}, "
            f"radius_px={radius_px!r}"
        )
    h, w = int(shape[0]), int(shape[1])
    u0 = max(0, math.floor(cx - r - 1))
    u1 = min(w, math.ceil(cx + r + 2))
    v0 = max(0, math.floor(cy - r - 1))
    v1 = min(h, math.ceil(cy + r + 2))
    if u0 >= u1 or v0 >= v1:
        return slice(0, 0), slice(0, 0), np.zeros((0, 0))
    offsets = (np.arange(s) + 0.5) / s - 0.5
    xs = (np.arange(u0, u1)[:, None] + offsets[None, :]).ravel() - cx
    ys = (np.arange(v0, v1)[:, None] + offsets[None, :]).ravel() - cy
    # Sample (j, i) is inside when fl(ys[j]² + xs[i]²) <= r². Along a row of samples xs
    # ascends, so xs² falls to the centre column and then rises, and fl(a + b) is monotone
    # in b: the inside samples of a row are one run, found from both halves by bisection
    # (the same comparisons as testing every sample, without the grid of them).
    rr = r * r
    xs2, ys2 = xs**2, ys**2
    m = int(np.searchsorted(xs, 0.0))
    first = m - _run_length(ys2, rr, xs2[:m][::-1])
    end = m + _run_length(ys2, rr, xs2[m:])
    starts = np.arange(0, xs.size, s)
    overlap = np.minimum(end[:, None], starts + s) - np.maximum(first[:, None], starts)
    counts = np.maximum(overlap, 0).reshape(v1 - v0, s, u1 - u0).sum(axis=1)
    alpha = counts / (s * s)
    return slice(v0, v1), slice(u0, u1), alpha


def render_disc(
    image: np.ndarray,
    center_px: ArrayLike,
    radius_px: float,
    bgr: ArrayLike,
    supersample: int = 8,
) -> np.ndarray:
    """Draw an anti-aliased filled disc of colour ``bgr`` into ``image`` (in place).

    ``center_px`` is ``(u, v)`` in the pixel convention of this module, sub-pixel. Each pixel
    is blended with the fraction of its ``supersample**2`` samples inside the disc. Returns
    ``image``.
    """
    _check_image(image)
    colour = _colour(image, bgr)
    rows, cols, alpha = disc_coverage(image.shape[:2], center_px, radius_px, supersample)
    if alpha.size:
        _blend(image, rows, cols, alpha, colour)
    return image


def marker_texture(
    marker_id: int,
    dictionary: str | cv2.aruco.Dictionary,
    module_px: int = 16,
    quiet_zone_modules: float = 1.0,
) -> tuple[np.ndarray, float]:
    """The marker image (black border included) with a white quiet zone around it.

    Returns ``(texture, pad_px)``: the uint8 texture and the width of the quiet zone in
    texture pixels; the marker proper covers ``[pad_px, pad_px + side)`` on both axes.
    """
    d = aruco_dictionary(dictionary)
    n_ids = int(d.bytesList.shape[0])
    if isinstance(marker_id, bool) or not isinstance(marker_id, int | np.integer):
        raise TargetRenderError(f"marker_id must be an integer, got {marker_id!r}")
    if not 0 <= int(marker_id) < n_ids:
        raise TargetRenderError(
            f"marker_id {marker_id} is outside the dictionary's ids 0..{n_ids - 1}"
        )
    if not (math.isfinite(quiet_zone_modules) and quiet_zone_modules >= 0):
        raise TargetRenderError(
            f"quiet_zone_modules must be a non-negative number, got {quiet_zone_modules!r}"
        )
    side = (int(d.markerSize) + 2) * int(module_px)
    marker = cv2.aruco.generateImageMarker(d, int(marker_id), side)
    pad = round(quiet_zone_modules * module_px)
    texture = cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    return texture, float(pad)


def render_marker(
    image: np.ndarray,
    homography: ArrayLike,
    marker_id: int,
    dictionary: str | cv2.aruco.Dictionary,
    supersample: int = 4,
    *,
    quiet_zone_modules: float = 1.0,
) -> np.ndarray:
    """Draw a fiducial marker, seen through ``homography``, into ``image`` (in place).

    ``homography`` (3x3) maps the marker plane, where the marker's outer (black) border is the
    unit square ``(0, 0)``-``(1, 1)`` (x right, y down as in the marker image), to pixels
    ``(u, v)`` of ``image``. The marker centre is ``(0.5, 0.5)``, so its true image position is
    ``homography @ (0.5, 0.5, 1)``. A white quiet zone of ``quiet_zone_modules`` cells
    surrounds the marker (detectors need it). Returns ``image``.
    """
    _check_image(image)
    s = _check_supersample(supersample)
    H = np.asarray(homography, dtype=float)
    if H.shape != (3, 3) or not np.all(np.isfinite(H)):
        raise TargetRenderError(f"homography must be a finite 3x3 matrix, got {homography!r}")
    d = aruco_dictionary(dictionary)
    q = float(quiet_zone_modules)
    cells = int(d.markerSize) + 2
    extent = q / cells
    corners_unit = np.array(
        [[-extent, -extent], [1 + extent, -extent], [1 + extent, 1 + extent], [-extent, 1 + extent]]
    )
    hom = np.c_[corners_unit, np.ones(4)] @ H.T
    if np.any(hom[:, 2] <= 0):
        raise TargetRenderError("homography puts part of the marker behind the camera")
    corners_px = hom[:, :2] / hom[:, 2:]
    h, w = image.shape[:2]
    u0 = max(0, math.floor(corners_px[:, 0].min()) - 1)
    u1 = min(w, math.ceil(corners_px[:, 0].max()) + 2)
    v0 = max(0, math.floor(corners_px[:, 1].min()) - 1)
    v1 = min(h, math.ceil(corners_px[:, 1].max()) + 2)
    if u0 >= u1 or v0 >= v1:
        logger.debug("marker %d lies outside the image", marker_id)
        return image
    # Texture resolution: about two texels per supersampled pixel along the longest side.
    side_px = max(np.hypot(*(corners_px[i] - corners_px[(i + 1) % 4])) for i in range(4))
    module_px = int(np.clip(math.ceil(2 * s * side_px / (cells + 2 * q)), 2, 64))
    texture, pad = marker_texture(marker_id, d, module_px, q)
    marker_side = cells * module_px
    # texture pixel centre j -> unit coordinate (j + 0.5 - pad) / marker_side
    T = np.array(
        [
            [1.0 / marker_side, 0.0, (0.5 - pad) / marker_side],
            [0.0, 1.0 / marker_side, (0.5 - pad) / marker_side],
            [0.0, 0.0, 1.0],
        ]
    )
    # image pixel (u, v) -> supersampled pixel of the ROI: ((u - u0) + 0.5) * s - 0.5
    S = np.array([[s, 0.0, (0.5 - u0) * s - 0.5], [0.0, s, (0.5 - v0) * s - 0.5], [0.0, 0.0, 1.0]])
    M = S @ H @ T
    size = ((u1 - u0) * s, (v1 - v0) * s)
    warped = cv2.warpPerspective(
        texture.astype(np.float32), M, size, flags=cv2.INTER_LINEAR, borderValue=0.0
    )
    mask = cv2.warpPerspective(
        np.ones(texture.shape, np.float32), M, size, flags=cv2.INTER_LINEAR, borderValue=0.0
    )
    roi = (v1 - v0, u1 - u0)
    alpha = cv2.resize(mask, roi[::-1], interpolation=cv2.INTER_AREA).astype(float)
    # premultiplied: resize(warped * mask) / alpha is the colour where covered
    covered = cv2.resize(warped * mask, roi[::-1], interpolation=cv2.INTER_AREA).astype(float)
    colour = np.divide(covered, alpha, out=np.zeros_like(covered), where=alpha > 1e-6)
    alpha = np.clip(alpha, 0.0, 1.0)
    src = colour if image.ndim == 2 else np.repeat(colour[..., None], image.shape[2], axis=2)
    _blend(image, slice(v0, v1), slice(u0, u1), alpha, src)
    return image


def marker_center_px(homography: ArrayLike) -> np.ndarray:
    """True image position of the centre of a marker drawn with ``homography``."""
    H = np.asarray(homography, dtype=float)
    p = H @ np.array([0.5, 0.5, 1.0])
    out: np.ndarray = p[:2] / p[2]
    return out


def homography_from_corners(corners_px: ArrayLike) -> np.ndarray:
    """The homography mapping the unit square's corners ``(0,0), (1,0), (1,1), (0,1)`` to the
    four given pixel points (in that order)."""
    dst = np.asarray(corners_px, dtype=float).reshape(4, 2)
    src = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    A = np.zeros((8, 8))
    b = np.zeros(8)
    for i, ((x, y), (u, v)) in enumerate(zip(src, dst, strict=True)):
        A[2 * i] = [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y]
        A[2 * i + 1] = [0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y]
        b[2 * i], b[2 * i + 1] = u, v
    try:
        h = np.linalg.solve(A, b)
    except np.linalg.LinAlgError as exc:
        raise TargetRenderError(f"degenerate marker corners {dst.tolist()!r}") from exc
    H: np.ndarray = np.append(h, 1.0).reshape(3, 3)
    return H
