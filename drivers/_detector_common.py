"""Pieces shared by the detectors: the camera-model protocol, the parameter error and the
validation helpers that produce its messages."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.errors import FoveateError
from foveate.control.types import FloatArray
from foveate.drivers.interfaces import Frame, Observation


@runtime_checkable
class PixelCameraModel(Protocol):
    """What a detector needs of a camera model: pixels → undistorted normalized points.

    :class:`foveate.control.cameras.Perspective` and ``Catadioptric`` both qualify.
    """

    def to_normalized(self, uv: ArrayLike) -> FloatArray:
        """Ideal normalized image points of pixels ``(..., 2)``."""
        ...


class DetectorParameterError(FoveateError, ValueError):
    """A detector parameter has a value outside what is allowed.

    ``name`` is the parameter's name (e.g. ``"hsv_low"``; ``"kind"`` for an unknown kind),
    for callers that map it back to a configuration key.
    """

    def __init__(self, message: str, name: str = "") -> None:
        super().__init__(message)
        self.name = name


class DetectorFrameError(FoveateError, ValueError):
    """A frame's image cannot be processed by a detector (wrong shape or type)."""


def bad(name: str, value: object, allowed: str) -> DetectorParameterError:
    """The error for parameter ``name`` holding ``value``, saying what is ``allowed``."""
    key = name.split("[", 1)[0].split(" ", 1)[0]
    return DetectorParameterError(
        f"detector parameter {name}={value!r} is invalid: {allowed}", name=key
    )


def check_camera(camera: object) -> PixelCameraModel:
    """``camera`` if it has ``to_normalized``, else a :class:`DetectorParameterError`."""
    if not isinstance(camera, PixelCameraModel):
        raise bad("camera", camera, "a camera model with to_normalized(uv), e.g. Perspective")
    return camera


def check_number(
    name: str,
    value: object,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    allow_inf: bool = False,
) -> float:
    """``value`` as a float within ``[low, high]`` (``(low, high]`` when ``low_open``)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise bad(name, value, "a number")
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise bad(name, value, "a finite number")
    if low is not None and (v < low or (low_open and v == low)):
        raise bad(name, value, f"a number {'>' if low_open else '>='} {low}")
    if high is not None and v > high:
        raise bad(name, value, f"a number <= {high}")
    return v


def check_int(name: str, value: object, *, low: int, high: int | None = None) -> int:
    """``value`` as an int within ``[low, high]``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise bad(name, value, "an integer")
    v = int(value)
    if v < low or (high is not None and v > high):
        span = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise bad(name, value, f"an integer {span}")
    return v


def check_roi(name: str, value: object) -> tuple[int, int, int, int] | None:
    """``None`` or ``(x, y, width, height)`` in pixels with positive size."""
    if value is None:
        return None
    if not isinstance(value, Sequence | np.ndarray) or len(value) != 4:
        raise bad(name, value, "None or (x, y, width, height) in pixels")
    parts = []
    for item in value:
        if isinstance(item, bool) or not isinstance(item, int | np.integer):
            raise bad(name, value, "None or four integers (x, y, width, height)")
        parts.append(int(item))
    x, y, w, h = parts
    if x < 0 or y < 0 or w <= 0 or h <= 0:
        raise bad(name, value, "x, y >= 0 and width, height > 0")
    return x, y, w, h


def image_of(frame: Frame, *, colour: bool) -> np.ndarray:
    """The frame's image, checked: uint8, ``HxWx3`` (BGR) when ``colour``, else also ``HxW``."""
    image = frame.image
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        kind = type(image).__name__ if not isinstance(image, np.ndarray) else str(image.dtype)
        raise DetectorFrameError(f"frame {frame.seq}: image must be uint8, got {kind}")
    ok = image.ndim == 3 and image.shape[2] == 3
    if not colour:
        ok = ok or image.ndim == 2
    if not ok:
        want = "HxWx3 BGR" if colour else "HxW or HxWx3 BGR"
        raise DetectorFrameError(f"frame {frame.seq}: image must be {want}, got {image.shape}")
    return image


def observation(
    camera: PixelCameraModel,
    frame: Frame,
    centroid_px: FloatArray,
    size_px: float,
    confidence: float,
) -> Observation:
    """An :class:`Observation` with ``x_norm`` from the camera model."""
    c = np.asarray(centroid_px, dtype=float).reshape(2)
    x = np.asarray(camera.to_normalized(c), dtype=float).reshape(2)
    return Observation(
        centroid_px=c,
        x_norm=x,
        size_px=float(size_px),
        confidence=float(min(1.0, max(0.0, confidence))),
        t_capture_s=frame.t_capture_s,
        seq=frame.seq,
    )
