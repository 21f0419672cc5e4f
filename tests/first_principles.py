"""Rotations and projections written from their definitions, for the tests to check the
project's math against (they share no code with ``foveate.control``).

Camera frame: x right, y down, z along the optical axis. The Fick head pans about the
vertical (y) axis, then tilts about the camera's x axis (tilt up positive).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Arr = NDArray[np.float64]


def rot_x(a: float) -> Arr:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> Arr:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> Arr:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def fick(theta: ArrayLike) -> Arr:
    """World → camera rotation of the Fick head at joint angles ``(pan, tilt)``."""
    th = np.asarray(theta, dtype=float)
    return rot_x(-float(th[1])) @ rot_y(-float(th[0]))


def direction(omega: ArrayLike) -> Arr:
    """Unit world direction of world angles ``(φ, ψ)`` (φ right positive, ψ up positive)."""
    om = np.asarray(omega, dtype=float)
    return rot_y(float(om[0])) @ rot_x(float(om[1])) @ np.array([0.0, 0.0, 1.0])
