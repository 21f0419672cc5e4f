"""Fiducial-marker target detector (ArUco and AprilTag dictionaries of ``cv2.aruco``).

Uses the ``cv2.aruco.ArucoDetector`` API (OpenCV >= 4.7) with sub-pixel corner refinement
(``CORNER_REFINE_SUBPIX`` by default), then, unless ``edge_refinement=False``, re-derives the
corners from straight lines fitted to the four outer edges of the marker
(:func:`refine_quad_edges`): on rendered markers that takes the centre error from about
0.1 px to about 0.01 px. The target is the marker with ``marker_id``; when the
same id is seen more than once the largest wins. The centroid is the intersection of the
diagonals of the refined corners: the image of the marker's centre under the perspective
map (exact for a planar square, unlike the mean of the corners). ``size_px`` is the mean side
length; ``confidence`` is OpenCV's detection confidence (``detectMarkersWithConfidence``,
OpenCV >= 5: one minus the fraction of wrongly coloured pixels of the bits) where the
installed OpenCV provides it, else 1.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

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

#: Names of the predefined dictionaries of the installed OpenCV.
DICTIONARY_NAMES: tuple[str, ...] = tuple(
    sorted(name for name in dir(cv2.aruco) if name.startswith("DICT_") and name.upper() == name)
)

_MIN_MARKER_DISTANCE_RATE = 0.05
#: Line fits of the edges whose points scatter more than this (plus 5 % of a cell) fail.
_MAX_EDGE_RMS_PX = 0.5

CORNER_REFINEMENTS: dict[str, int] = {
    "none": int(cv2.aruco.CORNER_REFINE_NONE),
    "subpix": int(cv2.aruco.CORNER_REFINE_SUBPIX),
    "contour": int(cv2.aruco.CORNER_REFINE_CONTOUR),
    "apriltag": int(cv2.aruco.CORNER_REFINE_APRILTAG),
}


def predefined_dictionary(name: str) -> cv2.aruco.Dictionary:
    """The predefined dictionary ``name`` (``"DICT_4X4_50"``, ``"DICT_APRILTAG_36h11"``, ...;
    the ``DICT_`` prefix is optional and case does not matter)."""
    if isinstance(name, cv2.aruco.Dictionary):
        return name
    key = name.strip().upper() if isinstance(name, str) else ""
    if key and not key.startswith("DICT_"):
        key = "DICT_" + key
    if key not in DICTIONARY_NAMES:
        raise bad("dictionary", name, f"one of {', '.join(DICTIONARY_NAMES)}")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key))


def refine_quad_edges(gray: np.ndarray, quad_px: FloatArray, cells: int) -> FloatArray | None:
    """Corners of the marker from straight lines fitted to its four outer edges.

    Along the middle 60 % of each side of ``quad_px`` (corners ``(4, 2)``, in order), the
    intensity profile across the side (0.6 cell either way, 0.25 px steps, bilinear) locates
    the dark-to-light edge at the centroid of its positive gradient; a total-least-squares
    line through those points is the side, and adjacent lines meet at the refined corners.
    ``cells`` is the marker's width in cells (bits plus the two border cells). Returns None
    when an edge cannot be measured or its points do not lie on a line.
    """
    q = np.asarray(quad_px, dtype=float).reshape(4, 2)
    # work on a float copy of the marker's bounding box only
    reach = 2.0 + 0.6 * float(np.max(np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1))) / cells
    x0 = max(0, int(np.floor(q[:, 0].min() - reach)))
    y0 = max(0, int(np.floor(q[:, 1].min() - reach)))
    x1 = min(gray.shape[1], int(np.ceil(q[:, 0].max() + reach)) + 1)
    y1 = min(gray.shape[0], int(np.ceil(q[:, 1].max() + reach)) + 1)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    g = gray[y0:y1, x0:x1].astype(np.float32)
    origin = np.array([x0, y0], dtype=float)
    q = q - origin
    centre = q.mean(axis=0)
    lines = []
    for k in range(4):
        a, b = q[k], q[(k + 1) % 4]
        length = float(np.linalg.norm(b - a))
        if length < 4.0:
            return None
        tangent = (b - a) / length
        normal = np.array([-tangent[1], tangent[0]])
        if float(normal @ (0.5 * (a + b) - centre)) < 0:
            normal = -normal
        half = max(1.5, 0.6 * length / cells)
        ts = np.linspace(0.2, 0.8, max(8, int(0.6 * length)))
        ss = np.arange(-half, half + 1e-9, 0.25)
        pts = (
            a[None, None, :]
            + ts[:, None, None] * (b - a)[None, None, :]
            + ss[None, :, None] * normal[None, None, :]
        )
        profile = cv2.remap(
            g,
            pts[..., 0].astype(np.float32),
            pts[..., 1].astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        grad = np.clip(np.diff(profile.astype(float), axis=1), 0.0, None)
        total = grad.sum(axis=1)
        ok = total > 1.0
        if int(ok.sum()) < 4:
            return None
        mid = 0.5 * (ss[1:] + ss[:-1])
        offset = (grad[ok] * mid).sum(axis=1) / total[ok]
        edge = a + ts[ok, None] * (b - a) + offset[:, None] * normal
        mean = edge.mean(axis=0)
        dev = edge - mean
        cxx, cyy = float(dev[:, 0] @ dev[:, 0]), float(dev[:, 1] @ dev[:, 1])
        cxy = float(dev[:, 0] @ dev[:, 1])
        theta = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)  # direction of the fitted line
        n = np.array([-math.sin(theta), math.cos(theta)])
        rms_px = math.sqrt(float(np.mean((dev @ n) ** 2)))
        if rms_px > _MAX_EDGE_RMS_PX + 0.05 * length / cells:
            return None  # not a straight edge: something else crosses the profiles
        lines.append(np.array([n[0], n[1], -float(n @ mean)]))
    out = np.array([np.cross(lines[k - 1], lines[k]) for k in range(4)])
    if np.any(np.abs(out[:, 2]) < 1e-12):
        return None
    refined: FloatArray = out[:, :2] / out[:, 2:] + origin
    return refined


def diagonal_intersection(corners_px: FloatArray) -> FloatArray:
    """Intersection of the diagonals ``c0-c2`` and ``c1-c3`` of a quadrilateral ``(4, 2)``."""
    c = np.asarray(corners_px, dtype=float).reshape(4, 2)
    h = np.c_[c, np.ones(4)]
    p = np.cross(np.cross(h[0], h[2]), np.cross(h[1], h[3]))
    if abs(p[2]) < 1e-12:
        out: FloatArray = c.mean(axis=0)
        return out
    centre: FloatArray = p[:2] / p[2]
    return centre


class MarkerDetector:
    """Detects the fiducial marker ``marker_id`` of ``dictionary`` (see the module docstring).

    ``dictionary`` is an OpenCV name, e.g. ``"DICT_4X4_50"`` or ``"DICT_APRILTAG_36h11"``;
    ``corner_refinement`` one of ``"subpix"``, ``"contour"``, ``"apriltag"``, ``"none"``;
    ``roi`` ``(x, y, width, height)`` restricts the search. ``parameters`` replaces the
    ``cv2.aruco.DetectorParameters`` (its corner refinement is then overridden).

    With ``track_window > 0`` a detection is first searched in the window around the
    previous one (its bounding box grown by ``track_window`` marker sizes on every side),
    and in the whole frame (or ``roi``) only when it is not found there: the same result,
    several times faster while tracking. ``track_window=0`` always searches the whole frame;
    :meth:`reset` forgets the previous detection.
    """

    def __init__(
        self,
        camera: PixelCameraModel,
        dictionary: str = "DICT_4X4_50",
        marker_id: int = 0,
        *,
        corner_refinement: str = "subpix",
        corner_window_px: int = 5,
        edge_refinement: bool = True,
        track_window: float = 1.0,
        roi: Sequence[int] | None = None,
        parameters: cv2.aruco.DetectorParameters | None = None,
    ) -> None:
        self.camera = check_camera(camera)
        self._dictionary = predefined_dictionary(dictionary)
        self.dictionary = dictionary
        n_ids = int(self._dictionary.bytesList.shape[0])
        self.marker_id = check_int("marker_id", marker_id, low=0, high=n_ids - 1)
        if corner_refinement not in CORNER_REFINEMENTS:
            raise bad(
                "corner_refinement", corner_refinement, f"one of {', '.join(CORNER_REFINEMENTS)}"
            )
        self.corner_refinement = corner_refinement
        self.corner_window_px = check_int("corner_window_px", corner_window_px, low=1, high=50)
        if not isinstance(edge_refinement, bool):
            raise bad("edge_refinement", edge_refinement, "True or False")
        self.edge_refinement = edge_refinement
        self._cells = int(self._dictionary.markerSize) + 2
        self.track_window = check_number("track_window", track_window, low=0.0, high=100.0)
        self._last_quad: FloatArray | None = None
        self.roi = check_roi("roi", roi)
        if parameters is not None and not isinstance(parameters, cv2.aruco.DetectorParameters):
            raise bad("parameters", parameters, "None or a cv2.aruco.DetectorParameters")
        if parameters is None:
            params = cv2.aruco.DetectorParameters()
            # OpenCV's default (0.125) merges the outline of a one-cell white quiet zone with
            # the marker's own border into one group and may keep the quiet zone's quad,
            # which does not decode: on a darker background the marker is then missed.
            params.minMarkerDistanceRate = _MIN_MARKER_DISTANCE_RATE
        else:
            params = parameters
        params.cornerRefinementMethod = CORNER_REFINEMENTS[corner_refinement]
        params.cornerRefinementWinSize = self.corner_window_px
        self._detector = cv2.aruco.ArucoDetector(self._dictionary, params)
        self._with_confidence = hasattr(self._detector, "detectMarkersWithConfidence")

    def reset(self) -> None:
        """Forget the previous detection (the next search covers the whole frame)."""
        self._last_quad = None

    def detect(self, frame: Frame) -> Observation | None:
        """The marker in ``frame``, or None when it is not found."""
        image = image_of(frame, colour=False)
        h_img, w_img = image.shape[:2]
        bounds = (0, 0, w_img, h_img)
        if self.roi is not None:
            x, y, w, h = self.roi
            bounds = (min(x, w_img), min(y, h_img), min(x + w, w_img), min(y + h, h_img))
        windows = [bounds]
        if self.track_window > 0 and self._last_quad is not None:
            q = self._last_quad
            grow = self.track_window * float(np.ptp(q, axis=0).max())
            window = (
                max(bounds[0], int(q[:, 0].min() - grow)),
                max(bounds[1], int(q[:, 1].min() - grow)),
                min(bounds[2], int(q[:, 0].max() + grow) + 1),
                min(bounds[3], int(q[:, 1].max() + grow) + 1),
            )
            if window[2] - window[0] >= 16 and window[3] - window[1] >= 16 and window != bounds:
                windows.insert(0, window)
        for x0, y0, x1, y1 in windows:
            if x1 - x0 < 1 or y1 - y0 < 1:
                continue
            found = self._find(image[y0:y1, x0:x1], frame.seq)
            if found is not None:
                quad, confidence = found
                quad = quad + np.array([x0, y0], dtype=float)
                self._last_quad = quad
                centroid = diagonal_intersection(quad)
                sides = np.linalg.norm(quad - np.roll(quad, -1, axis=0), axis=1)
                return observation(self.camera, frame, centroid, float(sides.mean()), confidence)
        self._last_quad = None
        return None

    def _find(self, image: np.ndarray, seq: int) -> tuple[FloatArray, float] | None:
        """Refined corners (in ``image`` pixels) and confidence of the marker, or None."""
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if self._with_confidence:
            corners, ids, confidences, _ = self._detector.detectMarkersWithConfidence(gray)
        else:  # pragma: no cover - OpenCV < 5
            corners, ids, _ = self._detector.detectMarkers(gray)
            confidences = None
        if ids is None or len(ids) == 0:
            return None
        flat_ids = np.asarray(ids).ravel()
        best: tuple[float, int] | None = None
        for i in np.flatnonzero(flat_ids == self.marker_id):
            c = np.asarray(corners[int(i)], dtype=float).reshape(4, 2)
            d02, d13 = c[2] - c[0], c[3] - c[1]
            area = 0.5 * abs(float(d02[0] * d13[1] - d02[1] * d13[0]))
            if best is None or area > best[0]:
                best = (area, int(i))
        if best is None:
            logger.debug("frame %d: marker %d not among %s", seq, self.marker_id, flat_ids.tolist())
            return None
        index = best[1]
        quad = np.asarray(corners[index], dtype=float).reshape(4, 2)
        if self.edge_refinement:
            refined = refine_quad_edges(gray, quad, self._cells)
            # accept the line fit only where it stays within half a cell of the detector's
            # corners (which, on small markers, can be off by more than a pixel)
            limit_px = max(2.0, 0.5 * float(np.linalg.norm(quad[0] - quad[1])) / self._cells)
            if refined is not None and np.all(np.linalg.norm(refined - quad, axis=1) < limit_px):
                quad = refined
            else:
                logger.debug("frame %d: edge refinement rejected, keeping corners", seq)
        confidence = 1.0
        if confidences is not None and len(confidences) > index:
            value = float(np.asarray(confidences).ravel()[index])
            confidence = value if math.isfinite(value) else 0.0
        return quad, confidence
