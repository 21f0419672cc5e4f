"""Tracking with a perspective camera translating in its XY plane (Sec. 3.3).

The camera at ``t = (t_x, t_y)`` sees a target at ``(X, Y, Z)`` at
``x_i = ((X - t_x) / Z, (Y - t_y) / Z)`` (Eq. 42). Section 3.3 shows that no world
coordinate system makes this mapping compact: the image depends on the target depth,
so these laws **need the depth** ``Z`` of the target along the optical axis (from a
range sensor, stereo, or a known plane). Without it there is no exact law.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.types import FloatArray


def _depth(depth: ArrayLike) -> FloatArray:
    z = np.asarray(depth, dtype=float)
    if np.any(~(z > 0)):
        raise ValueError("the target depth Z must be positive (in front of the camera)")
    return z[..., None]


def position_command(x: ArrayLike, t: ArrayLike, depth: ArrayLike) -> FloatArray:
    """Camera position that puts the target on the optical axis: ``t + Z x_i``."""
    return np.asarray(t, dtype=float) + _depth(depth) * np.asarray(x, dtype=float)


def velocity_command(x_dot: ArrayLike, t_dot: ArrayLike, depth: ArrayLike) -> FloatArray:
    """Camera velocity that holds the image point still: ``ṫ + Z ẋ_i``.

    With ``ẋ_i = (Ẋ - ṫ) / Z - x_i Ż / Z`` the image velocity under the command is
    ``ẋ_i - (ṫ_c - ṫ) / Z``, zero for this ``ṫ_c``.
    """
    return np.asarray(t_dot, dtype=float) + _depth(depth) * np.asarray(x_dot, dtype=float)
