"""ChArUco boards: their spec, a printable image, detection, and camera calibration.

Everything goes through OpenCV's own functions (``cv2.aruco.CharucoBoard``,
``cv2.aruco.CharucoDetector``, ``cv2.calibrateCameraExtended``): the same calibration a
user would get from OpenCV's tools, packaged with view selection (blurred and duplicate
views are rejected) and a result that :func:`foveate.drivers.calibration.save_camera`
writes as the file ``camera.calibration`` reads.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from foveate.control.cameras import Perspective
from foveate.control.errors import FoveateError
from foveate.control.types import FloatArray

log = logging.getLogger(__name__)

#: A view is blurred when the variance of its Laplacian around the board is below this.
BLUR_MIN_LAPLACIAN_VAR = 15.0
#: A view duplicates an earlier one when its corners moved less than this fraction of the
#: image diagonal on average.
DUPLICATE_FRACTION = 0.01
#: Corners a view needs to count.
MIN_CORNERS = 8


class BoardError(FoveateError, ValueError):
    """A bad board spec (a config error)."""


class BoardNotFoundError(FoveateError, LookupError):
    """No view showed the board (not in view, or a board of another spec)."""


class CameraCalibrationError(FoveateError, RuntimeError):
    """The views do not determine the camera (too few, degenerate, or solver failure)."""


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: ``squares_x`` × ``squares_y`` squares of ``square_m``, markers of
    ``marker_m`` from ``dictionary``."""

    squares_x: int = 7
    squares_y: int = 5
    square_m: float = 0.04
    marker_m: float = 0.03
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if not (self.squares_x >= 3 and self.squares_y >= 3):
            raise BoardError(f"board: {self.squares_x}x{self.squares_y} squares; need >= 3x3")
        if not 0 < self.marker_m < self.square_m:
            raise BoardError(
                f"board: marker_mm={self.marker_m * 1000:g} must be positive and below "
                f"square_mm={self.square_m * 1000:g}"
            )
        d = getattr(cv2.aruco, self.dictionary, None)
        if not self.dictionary.startswith("DICT_") or not isinstance(d, int):
            raise BoardError(f"board: dictionary={self.dictionary!r} is not an OpenCV dictionary")
        n = int(cv2.aruco.getPredefinedDictionary(d).bytesList.shape[0])
        need = (self.squares_x * self.squares_y) // 2
        if need > n:
            raise BoardError(f"board: {need} markers needed; {self.dictionary} has {n}")

    @classmethod
    def parse(cls, text: str, base: BoardSpec | None = None) -> BoardSpec:
        """``squares_x=7,squares_y=5,square_mm=40,marker_mm=30,dictionary=DICT_4X4_50``
        (keys of ``[calibration.board]``; those left out come from ``base``)."""
        b = base or cls()
        values: dict[str, object] = {
            "squares_x": b.squares_x,
            "squares_y": b.squares_y,
            "square_m": b.square_m,
            "marker_m": b.marker_m,
            "dictionary": b.dictionary,
        }
        for item in filter(None, (p.strip() for p in text.split(","))):
            name, sep, value = item.partition("=")
            name, value = name.strip(), value.strip()
            try:
                if not sep:
                    raise ValueError
                if name in ("squares_x", "squares_y"):
                    values[name] = int(value)
                elif name in ("square_mm", "marker_mm"):
                    values[name.replace("_mm", "_m")] = float(value) / 1000.0
                elif name == "dictionary":
                    values[name] = value
                else:
                    raise BoardError(
                        f"--board: unknown key {name!r}; allowed: squares_x, squares_y, "
                        "square_mm, marker_mm, dictionary"
                    )
            except ValueError as exc:
                if isinstance(exc, BoardError):
                    raise
                raise BoardError(f"--board: {item!r} is not key=number") from exc
        return cls(**values)  # type: ignore[arg-type]

    def board(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV board."""
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_m, self.marker_m, d
        )

    @property
    def size_m(self) -> tuple[float, float]:
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    def describe(self) -> str:
        return (
            f"ChArUco {self.squares_x}x{self.squares_y}, square {self.square_m * 1000:g} mm, "
            f"marker {self.marker_m * 1000:g} mm, {self.dictionary}"
        )


def board_image(spec: BoardSpec, px_per_m: float, margin_px: int = 0) -> np.ndarray:
    """The board drawn at ``px_per_m`` (grey uint8), white margin ``margin_px`` around."""
    w_m, h_m = spec.size_m
    size = (round(w_m * px_per_m), round(h_m * px_per_m))
    img = spec.board().generateImage(size, marginSize=0, borderBits=1)
    if margin_px:
        img = cv2.copyMakeBorder(
            img, margin_px, margin_px, margin_px, margin_px, cv2.BORDER_CONSTANT, value=255
        )
    return np.asarray(img)


def printable_board(spec: BoardSpec, dpi: int = 300) -> np.ndarray:
    """A printable page: the board at its true size at ``dpi``, with its spec written
    under it (print at 100 %, then measure a square)."""
    px_per_m = dpi / 0.0254
    margin = round(0.01 * px_per_m)
    img = board_image(spec, px_per_m, margin)
    band = max(40, round(0.012 * px_per_m))
    page = cv2.copyMakeBorder(img, 0, band, 0, 0, cv2.BORDER_CONSTANT, value=255)
    text = (
        f"{spec.describe()}  -  print at 100 %: a square must measure {spec.square_m * 1000:g} mm"
    )
    scale = band / 60.0
    cv2.putText(
        page,
        text,
        (margin, img.shape[0] + int(band * 0.65)),
        cv2.FONT_HERSHEY_SIMPLEX,
        scale,
        0,
        max(1, round(scale * 2)),
        cv2.LINE_AA,
    )
    return np.asarray(page)


@dataclass(frozen=True)
class BoardView:
    """The ChArUco corners found in one image: ``ids`` ``(N,)``, ``corners_px`` ``(N, 2)``,
    and their board coordinates ``object_m`` ``(N, 3)``."""

    ids: np.ndarray
    corners_px: FloatArray
    object_m: FloatArray
    sharpness: float = math.inf


def detect_board(image: np.ndarray, spec: BoardSpec) -> BoardView | None:
    """The board's interpolated chessboard corners in ``image``; None with too few."""
    board = spec.board()
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(grey)
    if ids is None or len(ids) < MIN_CORNERS:
        return None
    ids = ids.ravel().astype(int)
    px = corners.reshape(-1, 2).astype(float)
    obj = np.asarray(board.getChessboardCorners(), dtype=float)[ids]
    lo, hi = np.floor(px.min(axis=0)).astype(int), np.ceil(px.max(axis=0)).astype(int)
    roi = grey[max(0, lo[1]) : hi[1] + 1, max(0, lo[0]) : hi[0] + 1]
    sharp = float(cv2.Laplacian(roi, cv2.CV_64F).var()) if roi.size else 0.0
    return BoardView(ids, px, obj, sharp)


@dataclass
class ViewSelector:
    """Keeps the views worth calibrating from: sharp, and not duplicates of a kept one.

    ``coverage`` is the fraction of a ``grid`` × ``grid`` partition of the image that kept
    corners have fallen in (the progress display).
    """

    image_size: tuple[int, int]
    grid: int = 8
    views: list[BoardView] = field(default_factory=list)
    rejected_blurred: int = 0
    rejected_duplicate: int = 0

    def __post_init__(self) -> None:
        self._cells = np.zeros((self.grid, self.grid), bool)

    def offer(self, view: BoardView | None) -> bool:
        """Keep ``view`` if it is sharp and new; whether it was kept."""
        if view is None:
            return False
        if view.sharpness < BLUR_MIN_LAPLACIAN_VAR:
            self.rejected_blurred += 1
            return False
        diag = math.hypot(*self.image_size)
        for old in self.views:
            common, a, b = np.intersect1d(old.ids, view.ids, return_indices=True)
            if len(common) >= 0.8 * max(len(old.ids), len(view.ids)):
                moved = np.linalg.norm(old.corners_px[a] - view.corners_px[b], axis=1).mean()
                if moved < DUPLICATE_FRACTION * diag:
                    self.rejected_duplicate += 1
                    return False
        self.views.append(view)
        w, h = self.image_size
        cells = np.clip((view.corners_px / [w, h] * self.grid).astype(int), 0, self.grid - 1)
        self._cells[cells[:, 1], cells[:, 0]] = True
        return True

    @property
    def coverage(self) -> float:
        return float(self._cells.mean())


@dataclass(frozen=True)
class CameraFit:
    """A calibrated camera: the model, its RMS reprojection error (px), the standard
    deviations of ``fx, fy, cx, cy, k1, k2, p1, p2`` and the per-view RMS errors."""

    camera: Perspective
    image_size: tuple[int, int]
    rms_px: float
    std: dict[str, float]
    per_view_rms_px: list[float]
    views: int


def calibrate_camera(views: Sequence[BoardView], image_size: tuple[int, int]) -> CameraFit:
    """Intrinsics and distortion ``(k1, k2, p1, p2)`` from board views
    (``cv2.calibrateCameraExtended``; k3 fixed at 0)."""
    if len(views) < 4:
        raise CameraCalibrationError(
            f"{len(views)} usable board views; need at least 4 (move the board or the head "
            "so it is seen from several directions)"
        )
    obj = [v.object_m.astype(np.float32).reshape(-1, 1, 3) for v in views]
    img = [v.corners_px.astype(np.float32).reshape(-1, 1, 2) for v in views]
    w, h = image_size
    f0 = 0.5 * max(w, h)
    K0 = np.array([[f0, 0, (w - 1) / 2], [0, f0, (h - 1) / 2], [0, 0, 1]], dtype=float)
    flags = cv2.CALIB_FIX_K3 | cv2.CALIB_USE_INTRINSIC_GUESS
    try:
        rms, K, D, _r, _t, std_in, _std_ex, per_view = cv2.calibrateCameraExtended(
            obj, img, (w, h), K0, np.zeros(5), flags=flags
        )
    except cv2.error as exc:
        raise CameraCalibrationError(f"OpenCV could not calibrate: {exc}") from exc
    std = std_in.ravel()
    names = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")
    return CameraFit(
        camera=Perspective(K, D.ravel()[:5]),
        image_size=(w, h),
        rms_px=float(rms),
        std={n: float(s) for n, s in zip(names, std, strict=False)},
        per_view_rms_px=[float(e) for e in np.asarray(per_view).ravel()],
        views=len(views),
    )


def board_pose(view: BoardView, camera: Perspective) -> tuple[FloatArray, FloatArray] | None:
    """The board's pose in the camera frame, ``(rvec, tvec)`` (``cv2.solvePnP``)."""
    ok, rvec, tvec = cv2.solvePnP(
        view.object_m.astype(np.float64),
        view.corners_px.astype(np.float64),
        np.asarray(camera.K, dtype=float),
        np.asarray(camera.dist, dtype=float),
        flags=cv2.SOLVEPNP_ITERATIVE,
    )
    if not ok:
        return None
    return np.asarray(rvec, dtype=float).ravel(), np.asarray(tvec, dtype=float).ravel()
