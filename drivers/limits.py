"""How a head clamps commands to its limits, as pure functions.

The Dynamixel head and the replay head share them, so that a replay clamps exactly as
the rig did.
"""

from __future__ import annotations

import numpy as np

from foveate.control.types import FloatArray


def clamp_positions(q: FloatArray, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, list[bool]]:
    """``q`` clipped to ``[lo, hi]`` per axis, and which axes were clipped."""
    out = np.clip(q, lo, hi)
    return out, [bool(c) for c in out != q]


def clamp_velocity(
    velocities_rad_s: FloatArray,
    q_now_rad: FloatArray,
    vmax_rad_s: FloatArray,
    lo_rad: FloatArray,
    hi_rad: FloatArray,
    lead_s: float,
) -> tuple[FloatArray, FloatArray, list[bool], bool]:
    """A pursuit command clamped: ``(velocity sent, goal sent, clamped per axis, any
    non-finite input)``. Non-finite values become zero; speeds are clipped to
    ``vmax_rad_s``; the goal ``q_now + v·lead`` is clipped to the joint limits, and an axis
    whose goal hit a limit gets zero velocity."""
    v = np.asarray(velocities_rad_s, dtype=float)
    bad = ~np.isfinite(v)
    v = np.where(bad, 0.0, v)
    vc = np.clip(v, -vmax_rad_s, vmax_rad_s)
    clamped = [bool(c) for c in vc != v]
    goal = q_now_rad + vc * lead_s
    goal_c, at_limit = clamp_positions(goal, lo_rad, hi_rad)
    clamped = [c or lim for c, lim in zip(clamped, at_limit, strict=True)]
    vc = np.where(at_limit, 0.0, vc)
    return vc, goal_c, clamped, bool(np.any(bad))
