"""How a head clamps commands to its limits, as pure functions.

The Dynamixel head and the replay head share them, so that a replay clamps exactly as
the rig did. The ``*_axes`` forms work on plain floats, axis by axis (a head's few axes
are cheaper so than as arrays); the array forms return the same values as arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from foveate.control.types import FloatArray


def clamp_position_axes(
    q: Sequence[float], lo: Sequence[float], hi: Sequence[float]
) -> tuple[list[float], list[bool]]:
    """``q`` clipped to ``[lo, hi]`` per axis, and which axes were clipped."""
    out: list[float] = []
    clamped: list[bool] = []
    for x, a, b in zip(q, lo, hi, strict=True):
        y = b if x > b else (a if x < a else x)
        out.append(y)
        clamped.append(y != x)
    return out, clamped


def clamp_velocity_axes(
    velocities_rad_s: Sequence[float],
    q_now_rad: Sequence[float],
    vmax_rad_s: Sequence[float],
    lo_rad: Sequence[float],
    hi_rad: Sequence[float],
    lead_s: float,
) -> tuple[list[float], list[float], list[bool], bool]:
    """A pursuit command clamped: ``(velocity sent, goal sent, clamped per axis, any
    non-finite input)``. Non-finite values become zero; speeds are clipped to
    ``vmax_rad_s``; the goal ``q_now + v·lead`` is clipped to the joint limits, and an axis
    whose goal hit a limit gets zero velocity."""
    sent: list[float] = []
    goals: list[float] = []
    clamped: list[bool] = []
    bad = False
    for v, q, m, a, b in zip(velocities_rad_s, q_now_rad, vmax_rad_s, lo_rad, hi_rad, strict=True):
        if not math.isfinite(v):
            bad = True
            v = 0.0
        vc = m if v > m else (-m if v < -m else v)
        goal = q + vc * lead_s
        goal_c = b if goal > b else (a if goal < a else goal)
        at_limit = goal_c != goal
        sent.append(0.0 if at_limit else vc)
        goals.append(goal_c)
        clamped.append(vc != v or at_limit)
    return sent, goals, clamped, bad


def _floats(a: FloatArray) -> list[float]:
    out: list[float] = np.asarray(a, dtype=float).ravel().tolist()
    return out


def clamp_positions(q: FloatArray, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, list[bool]]:
    """``q`` clipped to ``[lo, hi]`` per axis, and which axes were clipped."""
    out, clamped = clamp_position_axes(_floats(q), _floats(lo), _floats(hi))
    return np.array(out), clamped


def clamp_velocity(
    velocities_rad_s: FloatArray,
    q_now_rad: FloatArray,
    vmax_rad_s: FloatArray,
    lo_rad: FloatArray,
    hi_rad: FloatArray,
    lead_s: float,
) -> tuple[FloatArray, FloatArray, list[bool], bool]:
    """:func:`clamp_velocity_axes` on arrays: ``(velocity sent, goal sent, clamped per axis,
    any non-finite input)``."""
    sent, goals, clamped, bad = clamp_velocity_axes(
        _floats(velocities_rad_s),
        _floats(q_now_rad),
        _floats(vmax_rad_s),
        _floats(lo_rad),
        _floats(hi_rad),
        lead_s,
    )
    return np.array(sent), np.array(goals), clamped, bad
