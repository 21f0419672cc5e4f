"""Colour-blob target detector: HSV threshold, shape gates and a sub-pixel centroid.

Pipeline of :meth:`ColorBlobDetector.detect`:

1. *Search* on the image (or its ``roi``) shrunk by ``downscale`` (``INTER_AREA``): HSV
   threshold (two ranges when the hue range wraps past 179, as red does), morphological
   opening with an elliptic ``open_kernel_px`` kernel (in shrunk pixels; 0 disables), then
   ``cv2.connectedComponentsWithStats``. Components whose scaled area is far outside
   ``[min_area_px, max_area_px]`` are dropped; the ``max_candidates`` largest remain.
2. *Gate* each candidate at full resolution, on a window around it: the HSV mask of the
   window restricted to the (grown) component is its *core*; its pixel area must lie in
   ``[min_area_px, max_area_px]``, its circularity ``4 pi A / P^2`` (``A`` and ``P`` from the
   outer contour: ``cv2.contourArea``, ``cv2.arcLength``) must reach ``min_circularity``, and
   its aspect ratio (the square root of the ratio of the eigenvalues of the second moments, so
   that it does not depend on the orientation) must not exceed ``max_aspect``. A digital disc
   measures a circularity of about 0.75 (radius 4 px) to 0.9 (radius 50 px), a square 0.79,
   a 5:1 bar 0.44.
3. *Select* among the candidates that pass: the largest core (``select="largest"``), or the
   one nearest to the previous detection of this detector (``select="nearest"``; the largest
   when there is no previous detection; :meth:`ColorBlobDetector.reset` forgets it).
4. *Centroid*: intensity-weighted moments over the core grown by two pixels. A pixel's
   weight is its soft membership: how far its colour lies on the way from the local
   background colour to the target colour (mean over the eroded core), clipped to [0, 1];
   the eroded core weighs 1. The background is a plane per channel fitted to a ring around
   the core, and colours are compared in the chroma plane (grey component removed), so that
   brightness texture, shading and gradients of the background hardly leak into the
   weights. For an anti-aliased edge the weight is the pixel's coverage, so the centroid is
   sub-pixel (mean error about 0.015 px on rendered discs of radius 4-30 px on a textured
   background, against about 0.07 px, up to 0.2 px, for the plain mask centroid).
   ``size_px`` is the equivalent diameter of the total weight;
   ``confidence = min(1, circularity / 0.85) / aspect``.

Cost at 640x480 with ``downscale=2``: about 1-1.5 ms (the search dominates; the per-candidate
work is on small windows). The opening removes targets thinner than about
``downscale * open_kernel_px`` pixels; lower either for very small targets.

Hue is OpenCV's 8-bit scale ``[0, 179]``; saturation and value ``[0, 255]``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from foveate.control.types import FloatArray
from foveate.drivers._detector_common import (
    PixelCameraModel,
    bad,
    check_camera,
    check_int,
    check_number,
    check_roi,
    image_of,
    observation,
)
from foveate.drivers.interfaces import Frame, Observation

logger = logging.getLogger(__name__)

#: Circularity that a typical digital disc measures; ``confidence`` is 1 at or above it.
_DISC_CIRCULARITY = 0.85
#: Smallest colour difference (BGR distance) between target and background for soft weights.
_MIN_CONTRAST = 8.0

SELECTIONS = ("largest", "nearest")


@dataclass(frozen=True)
class _Candidate:
    label: int
    area_px: float
    circularity: float
    aspect: float
    window: tuple[int, int, int, int]  # x0, y0, x1, y1 in the searched image
    core: np.ndarray  # uint8 mask of the window
    centre_px: FloatArray  # binary centroid in the searched image


def _check_hsv(name: str, value: object) -> tuple[int, int, int]:
    if not isinstance(value, Sequence | np.ndarray) or len(value) != 3:
        raise bad(name, value, "three values (H in [0, 179], S and V in [0, 255])")
    h = check_int(f"{name}[0] (hue)", value[0], low=0, high=179)
    s = check_int(f"{name}[1] (saturation)", value[1], low=0, high=255)
    v = check_int(f"{name}[2] (value)", value[2], low=0, high=255)
    return h, s, v


class ColorBlobDetector:
    """Detects the target as a blob of colour within an HSV box (see the module docstring).

    ``hsv_low`` / ``hsv_high`` bound H, S and V; when ``hsv_low[0] > hsv_high[0]`` the hue
    range wraps around (``[hsv_low[0], 179]`` and ``[0, hsv_high[0]]``, for red). Areas are in
    full-resolution pixels; ``roi`` ``(x, y, width, height)`` restricts the search.
    """

    def __init__(
        self,
        camera: PixelCameraModel,
        hsv_low: Sequence[int],
        hsv_high: Sequence[int],
        *,
        min_area_px: float = 20.0,
        max_area_px: float = math.inf,
        min_circularity: float = 0.6,
        max_aspect: float = 2.0,
        roi: Sequence[int] | None = None,
        open_kernel_px: int = 3,
        downscale: int = 2,
        select: Literal["largest", "nearest"] = "largest",
        max_candidates: int = 8,
    ) -> None:
        self.camera = check_camera(camera)
        self.hsv_low = _check_hsv("hsv_low", hsv_low)
        self.hsv_high = _check_hsv("hsv_high", hsv_high)
        for i, channel in ((1, "saturation"), (2, "value")):
            if self.hsv_low[i] > self.hsv_high[i]:
                raise bad(
                    "hsv_low",
                    tuple(hsv_low),
                    f"{channel} low {self.hsv_low[i]} must not exceed high {self.hsv_high[i]}"
                    " (only hue may wrap around)",
                )
        self.min_area_px = check_number("min_area_px", min_area_px, low=1.0)
        self.max_area_px = check_number("max_area_px", max_area_px, low=1.0, allow_inf=True)
        if self.max_area_px < self.min_area_px:
            raise bad("max_area_px", max_area_px, f"a number >= min_area_px={min_area_px!r}")
        self.min_circularity = check_number("min_circularity", min_circularity, low=0.0, high=1.0)
        self.max_aspect = check_number("max_aspect", max_aspect, low=1.0, allow_inf=True)
        self.roi = check_roi("roi", roi)
        self.open_kernel_px = check_int("open_kernel_px", open_kernel_px, low=0, high=31)
        self.downscale = check_int("downscale", downscale, low=1, high=8)
        if select not in SELECTIONS:
            raise bad("select", select, f"one of {', '.join(SELECTIONS)}")
        self.select: Literal["largest", "nearest"] = select
        self.max_candidates = check_int("max_candidates", max_candidates, low=1)
        self._kernel = (
            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (self.open_kernel_px,) * 2)
            if self.open_kernel_px > 1
            else None
        )
        self._wraps = self.hsv_low[0] > self.hsv_high[0]
        self._last_px: FloatArray | None = None

    def reset(self) -> None:
        """Forget the previous detection (used by ``select="nearest"``)."""
        self._last_px = None

    # --- thresholding -------------------------------------------------------------------

    def _mask(self, bgr: np.ndarray) -> np.ndarray:
        hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
        lo, hi = self.hsv_low, self.hsv_high
        if not self._wraps:
            mask: np.ndarray = cv2.inRange(hsv, lo, hi)
            return mask
        a = cv2.inRange(hsv, (lo[0], lo[1], lo[2]), (179, hi[1], hi[2]))
        b = cv2.inRange(hsv, (0, lo[1], lo[2]), (hi[0], hi[1], hi[2]))
        both: np.ndarray = cv2.bitwise_or(a, b)
        return both

    # --- detection ----------------------------------------------------------------------

    def detect(self, frame: Frame) -> Observation | None:
        """The target in ``frame``, or None when no blob passes the gates."""
        image = image_of(frame, colour=True)
        ox, oy = 0, 0
        if self.roi is not None:
            x, y, w, h = self.roi
            image = image[y : y + h, x : x + w]
            ox, oy = x, y
            if image.size == 0:
                logger.debug("frame %d: roi %s lies outside the image", frame.seq, self.roi)
                return None
        candidates = self._candidates(image)
        if not candidates:
            return None
        chosen = self._choose(candidates, np.array([ox, oy], dtype=float))
        centroid, weight = self._refine(image, chosen)
        centroid_px = centroid + np.array([ox, oy], dtype=float)
        self._last_px = centroid_px
        size_px = 2.0 * math.sqrt(weight / math.pi)
        confidence = min(1.0, chosen.circularity / _DISC_CIRCULARITY) / chosen.aspect
        return observation(self.camera, frame, centroid_px, size_px, confidence)

    def _candidates(self, image: np.ndarray) -> list[_Candidate]:
        ds = self.downscale
        full_h, full_w = image.shape[:2]
        small = image
        if ds > 1:
            size = (max(1, full_w // ds), max(1, full_h // ds))
            small = cv2.resize(
                image[: size[1] * ds, : size[0] * ds], size, interpolation=cv2.INTER_AREA
            )
        mask = self._mask(small)
        if self._kernel is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel)
        # 16-bit labels are several times faster; 8-connected labels of an h x w image number
        # at most ceil(h/2) * ceil(w/2)
        h, w = mask.shape
        ltype = cv2.CV_16U if ((h + 1) // 2) * ((w + 1) // 2) < 65535 else cv2.CV_32S
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=ltype)
        if n <= 1:
            return []
        areas = stats[1:, cv2.CC_STAT_AREA].astype(float) * ds * ds
        keep = np.flatnonzero((areas >= 0.25 * self.min_area_px) & (areas <= 4 * self.max_area_px))
        if keep.size == 0:
            return []
        keep = keep[np.argsort(-areas[keep], kind="stable")][: self.max_candidates]
        out = []
        for k in keep:
            c = self._gate(image, labels, stats, int(k) + 1)
            if c is not None:
                out.append(c)
        return out

    def _gate(
        self, image: np.ndarray, labels: np.ndarray, stats: np.ndarray, label: int
    ) -> _Candidate | None:
        ds = self.downscale
        full_h, full_w = image.shape[:2]
        bx, by, bw, bh = (int(v) for v in stats[label, :4])
        pad = ds + 6
        x0, y0 = max(0, bx * ds - pad), max(0, by * ds - pad)
        x1, y1 = min(full_w, (bx + bw) * ds + pad), min(full_h, (by + bh) * ds + pad)
        # support: the component, back at full resolution, grown by a shrunk pixel and one
        sx0, sy0 = max(0, bx - 1), max(0, by - 1)
        sx1, sy1 = min(labels.shape[1], bx + bw + 1), min(labels.shape[0], by + bh + 1)
        comp = (labels[sy0:sy1, sx0:sx1] == label).astype(np.uint8)
        if ds > 1:
            comp = cv2.resize(
                comp, (comp.shape[1] * ds, comp.shape[0] * ds), interpolation=cv2.INTER_NEAREST
            )
        comp = cv2.dilate(comp, np.ones((3, 3), np.uint8), iterations=ds)
        support = np.zeros((y1 - y0, x1 - x0), np.uint8)
        ty0, tx0 = sy0 * ds - y0, sx0 * ds - x0
        ch, cw = comp.shape
        # clip the component tile to the window
        a0, b0 = max(0, -ty0), max(0, -tx0)
        a1, b1 = min(ch, support.shape[0] - ty0), min(cw, support.shape[1] - tx0)
        support[ty0 + a0 : ty0 + a1, tx0 + b0 : tx0 + b1] = comp[a0:a1, b0:b1]
        core = cv2.bitwise_and(self._mask(image[y0:y1, x0:x1]), support * 255)
        core = (core > 0).astype(np.uint8)
        area = float(core.sum())
        if not self.min_area_px <= area <= self.max_area_px:
            return None
        contours, _ = cv2.findContours(core, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        outer = max(contours, key=cv2.contourArea)
        perimeter = cv2.arcLength(outer, True)
        circularity = (
            min(1.0, 4.0 * math.pi * cv2.contourArea(outer) / perimeter**2)
            if perimeter > 0
            else 0.0
        )
        m = cv2.moments(core, binaryImage=True)
        if m["m00"] <= 0:
            return None
        mu20, mu02, mu11 = m["mu20"] / m["m00"], m["mu02"] / m["m00"], m["mu11"] / m["m00"]
        root = math.hypot(0.5 * (mu20 - mu02), mu11)
        lam1 = 0.5 * (mu20 + mu02) + root
        lam2 = 0.5 * (mu20 + mu02) - root
        # the 1/12 px^2 of a pixel's own extent keeps one-pixel-thin shapes finite
        aspect = math.sqrt((lam1 + 1.0 / 12.0) / (lam2 + 1.0 / 12.0))
        if circularity < self.min_circularity or aspect > self.max_aspect:
            logger.debug(
                "blob rejected: area %.0f px, circularity %.2f, aspect %.2f",
                area,
                circularity,
                aspect,
            )
            return None
        centre = np.array([x0 + m["m10"] / m["m00"], y0 + m["m01"] / m["m00"]])
        return _Candidate(label, area, circularity, aspect, (x0, y0, x1, y1), core, centre)

    def _choose(self, candidates: list[_Candidate], offset_px: FloatArray) -> _Candidate:
        if self.select == "nearest" and self._last_px is not None and len(candidates) > 1:
            last = self._last_px - offset_px
            return min(candidates, key=lambda c: float(np.sum((c.centre_px - last) ** 2)))
        return max(candidates, key=lambda c: c.area_px)

    @staticmethod
    def _soft_map(patch: np.ndarray, interior: np.ndarray, ring: np.ndarray) -> np.ndarray | None:
        """Coverage estimate of every pixel of ``patch`` (float32, unclipped), or None when
        the target does not stand out from its background.

        Colours are compared in the chroma plane (the component along grey removed) so that
        brightness texture and shading of the background do not leak into the weights; the
        background is a plane fitted per channel to the ``ring`` pixels, so that a gradient
        across the target does not bias the centroid. Both maps are linear in the colour,
        so the estimate is ``w . colour - (a + b u + c v)`` for one weight vector ``w``.
        """
        ring_v, ring_u = np.nonzero(ring)
        if ring_v.size < 12:
            return None
        # least-squares plane per channel: normal equations from sums (no BLAS/LAPACK call,
        # whose thread start-up costs more than the arithmetic here)
        u = ring_u.astype(np.float64)
        v = ring_v.astype(np.float64)
        colours = patch[ring_v, ring_u].astype(np.float64)
        su, sv = float(u.sum()), float(v.sum())
        normal = np.array(
            [
                [float(u.size), su, sv],
                [su, float((u * u).sum()), float((u * v).sum())],
                [sv, float((u * v).sum()), float((v * v).sum())],
            ]
        )
        rhs = np.stack(
            [
                colours.sum(axis=0),
                (u[:, None] * colours).sum(axis=0),
                (v[:, None] * colours).sum(axis=0),
            ]
        )
        ok, coef = cv2.solve(normal, rhs, flags=cv2.DECOMP_CHOLESKY)
        if not ok:
            return None
        target = np.asarray(cv2.mean(patch, mask=interior)[:3], dtype=float)
        iv, iu = np.nonzero(interior)
        d = target - (coef[0] + coef[1] * iu.mean() + coef[2] * iv.mean())
        grey = np.full(3, 1.0 / math.sqrt(3.0))
        dp = d - (d @ grey) * grey
        if float(np.linalg.norm(dp)) < 0.5 * float(np.linalg.norm(d)):
            dp = d  # a greyish target against grey: keep the brightness
        contrast2 = float(dp @ d)
        if float(np.linalg.norm(dp)) < _MIN_CONTRAST or contrast2 <= 0:
            return None
        w = dp / contrast2  # (colour - bg) . w is 0 on background, 1 on target
        plane = [float(coef[i] @ w) for i in range(3)]  # background's weight: a + b u + c v
        soft: np.ndarray = np.asarray(
            cv2.transform(patch.astype(np.float32), w[None, :].astype(np.float32)), np.float32
        )
        h, wd = patch.shape[:2]
        soft -= (plane[0] + plane[1] * np.arange(wd, dtype=np.float32))[None, :]
        soft -= (plane[2] * np.arange(h, dtype=np.float32))[:, None]
        return soft

    def _refine(self, image: np.ndarray, c: _Candidate) -> tuple[FloatArray, float]:
        """Sub-pixel centroid (searched-image pixels) and total weight of candidate ``c``."""
        x0, y0, x1, y1 = c.window
        patch = image[y0:y1, x0:x1]
        core = c.core
        k3 = np.ones((3, 3), np.uint8)
        interior = cv2.erode(core, k3)
        if not interior.any():
            interior = core
        band = cv2.dilate(core, k3, iterations=2)
        ring = cv2.dilate(core, k3, iterations=5) - cv2.dilate(core, k3, iterations=3)
        soft = self._soft_map(patch, interior, ring)
        if soft is None:
            weights = core.astype(np.float32)
        else:
            np.clip(soft, 0.0, 1.0, out=soft)
            soft[band == 0] = 0.0
            soft[interior > 0] = 1.0
            weights = soft
        m = cv2.moments(weights, binaryImage=False)
        total = float(m["m00"])
        if total <= 0:
            return c.centre_px, float(c.area_px)
        centroid = np.array([x0 + m["m10"] / total, y0 + m["m01"] / total])
        return centroid, total
