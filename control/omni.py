"""Active tracking with a catadioptric camera on a platform rotating about Z (Sec. 3.6).

The platform angle ``α`` rotates the camera about the axis through the effective viewpoint
(``P(α) = Rz(-α) [I | 0]``, Eq. 57). Target coordinates ``Ω = (φ, ψ)`` are those of Eq. 58
(``φ = atan(-X / Y)``, ``ψ = atan(-Y / (Z + l r))``, valid in front of the rig, ``Y > 0``).
The goal is to keep the target on the image's Y axis: ``x_i = 0``. The front of the rig is
the image half ``y_i < 0``, where the angular error is ``δ = φ - α = atan(x_i / y_i)``
(Eq. 59); the full-range form used here is ``δ = atan2(-x_i, -y_i)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from foveate.control._backend import M, pack
from foveate.control.cameras import Catadioptric
from foveate.control.pan_tilt import DEFAULT_EPS, SingularityError
from foveate.control.types import FloatArray


def _xy(x: ArrayLike) -> tuple[Any, Any, Any]:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0 or a.shape[-1] != 2:
        raise ValueError(f"expected image points of shape (..., 2), got shape {a.shape}")
    if a.ndim == 1:
        return M, float(a[0]), float(a[1])
    return np, a[..., 0], a[..., 1]


def image_point(omega: ArrayLike, alpha: ArrayLike, camera: Catadioptric) -> FloatArray:
    """Image point of a target at ``Ω = (φ, ψ)`` with the platform at ``α`` (Table 7 F).

    ``F = (m - l) cos α tan ψ (tan φ - tan α, 1 + tan φ tan α)``, written as
    ``(m - l) tan ψ (sin(φ - α), cos(φ - α)) / cos φ`` to stay finite at ``α = ±π/2``.
    """
    om = np.asarray(omega, dtype=float)
    a = np.asarray(alpha, dtype=float)
    k = (camera.m - camera.l) * np.tan(om[..., 1]) / np.cos(om[..., 0])
    d = om[..., 0] - a
    return np.stack(np.broadcast_arrays(k * np.sin(d), k * np.cos(d)), axis=-1)


def angular_error(x: ArrayLike) -> Any:
    """``δ = φ - α`` from the image point (Eq. 59), in ``(-π, π]``."""
    ns, xi, yi = _xy(x)
    d = np.arctan2(-np.asarray(xi), -np.asarray(yi))
    d = np.where(d == -np.pi, np.pi, d)  # (-π, π]: atan2(-0.0, ·) gives -π
    return np.float64(d) if ns is M else d


def position_command(x: ArrayLike, alpha: ArrayLike) -> Any:
    """Exact position command ``α_c = α + δ`` (Eq. 62)."""
    return np.asarray(alpha, dtype=float) + angular_error(x)


def velocity_command(
    x: ArrayLike,
    x_dot: ArrayLike,
    alpha: ArrayLike,
    alpha_dot: ArrayLike,
    *,
    eps: float = DEFAULT_EPS,
) -> Any:
    """Exact velocity command ``α̇_c = α̇ + ẋ_i / y_i`` (Eq. 62, with the sign corrected).

    The printed ``α̇ - ẋ_i / y_i`` is positive feedback: with ``∂x_i/∂α = -y_i`` (Eq. 61)
    the image velocity under the commanded rate is ``ẋ_i - y_i (α̇_c - α̇)``, zero only for
    the ``+`` sign. ``alpha`` is accepted for symmetry with the other laws. Raises
    :class:`SingularityError` where ``|y_i| < eps`` (the target on the rotation axis).
    """
    del alpha
    _, xi, yi = _xy(x)
    _, vx, _vy = _xy(x_dot)
    if bool(np.any(np.abs(yi) < eps)):
        raise SingularityError("image point on y_i = 0: the rotation rate is unbounded")
    return np.asarray(alpha_dot, dtype=float) + vx / yi


def jacobian_alpha(x: ArrayLike) -> FloatArray:
    """``∂x_i/∂α = (-y_i, x_i)`` (Eq. 61)."""
    ns, xi, yi = _xy(x)
    return pack(ns, -yi, xi)
