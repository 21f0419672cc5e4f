"""Clamping commands to the head's limits (shared by the Dynamixel and the replay head)."""

from __future__ import annotations

import math

import numpy as np

from foveate.drivers.limits import (
    clamp_position_axes,
    clamp_positions,
    clamp_velocity,
    clamp_velocity_axes,
)

LO, HI, VMAX = [-1.0, -0.5], [1.0, 0.5], [2.0, 3.0]


def test_velocity_clipped_to_the_speed_limit_and_stopped_at_a_joint_limit() -> None:
    sent, goal, clamped, bad = clamp_velocity_axes([5.0, -1.0], [0.0, 0.49], VMAX, LO, HI, 0.02)
    # Pan: 5 rad/s clipped to 2; tilt: 0.49 - 0.02 stays inside, unclamped.
    assert sent == [2.0, -1.0] and clamped == [True, False] and not bad
    assert goal == [0.04, 0.49 - 0.02]
    sent, goal, clamped, _ = clamp_velocity_axes([1.0, 1.0], [0.99, 0.0], VMAX, LO, HI, 0.02)
    # Pan's goal 1.01 passes its limit: held at the limit with zero velocity.
    assert sent == [0.0, 1.0] and goal == [1.0, 0.02] and clamped == [True, False]


def test_non_finite_velocity_becomes_zero_and_is_reported() -> None:
    sent, goal, clamped, bad = clamp_velocity_axes(
        [math.nan, math.inf], [0.1, 0.2], VMAX, LO, HI, 0.02
    )
    assert bad and sent == [0.0, 0.0] and goal == [0.1, 0.2] and clamped == [False, False]


def test_positions_clipped_per_axis() -> None:
    assert clamp_position_axes([2.0, -0.1], LO, HI) == ([1.0, -0.1], [True, False])
    out, clamped = clamp_positions(np.array([-3.0, 0.7]), np.array(LO), np.array(HI))
    assert out.tolist() == [-1.0, 0.5] and clamped == [True, True]


def test_array_form_matches_a_vectorised_clip_on_random_commands() -> None:
    rng = np.random.default_rng(7)
    lo, hi, vmax = np.array(LO), np.array(HI), np.array(VMAX)
    for _ in range(500):
        v = rng.normal(0.0, 3.0, 2)
        q = rng.uniform(lo, hi)
        sent, goal, clamped, bad = clamp_velocity(v, q, vmax, lo, hi, 0.05)
        vc = np.clip(v, -vmax, vmax)
        g = q + vc * 0.05
        gc = np.clip(g, lo, hi)
        assert np.array_equal(goal, gc)
        assert np.array_equal(sent, np.where(gc != g, 0.0, vc))
        assert clamped == [bool(c) for c in (vc != v) | (gc != g)] and not bad
