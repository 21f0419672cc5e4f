"""Right-handed rotation matrices, vectorised over leading dimensions."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.types import FloatArray


def _rot(a: ArrayLike, axis: int) -> FloatArray:
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def Rx(a: ArrayLike) -> FloatArray:
    """Rotation by ``a`` radians about the x axis, shape ``(..., 3, 3)``."""
    return _rot(a, 0)


def Ry(a: ArrayLike) -> FloatArray:
    """Rotation by ``a`` radians about the y axis, shape ``(..., 3, 3)``."""
    return _rot(a, 1)


def Rz(a: ArrayLike) -> FloatArray:
    """Rotation by ``a`` radians about the z axis, shape ``(..., 3, 3)``."""
    return _rot(a, 2)


def fick_rotation(theta: ArrayLike) -> FloatArray:
    """World → camera rotation of a Fick pan-tilt head (Eq. 45).

    ``R(Θ) = Rx(-α_t) @ Ry(-α_p)`` for ``theta = (α_p, α_t)``: pan first, then tilt, both
    axes through the optical centre. Shape ``(..., 3, 3)``.
    """
    theta = np.asarray(theta, dtype=float)
    return Rx(-theta[..., 1]) @ Ry(-theta[..., 0])
