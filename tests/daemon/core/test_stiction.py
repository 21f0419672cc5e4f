"""The pursuit's stiction compensation (``foveate.daemon.core.stiction``): which axes it
changes, by how much, and when it leaves a command alone."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.daemon.core.stiction import STUCK_READINGS, StictionCompensation, StictionSettings

TICK_RAD = 2.0 * math.pi / 4096
LEAD_S = 0.02
S = StictionSettings(max_rad=4 * TICK_RAD, lead_s=LEAD_S)


def _stuck(comp: StictionCompensation, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Send ``v`` from ``q`` (passed through: no goal yet), again from the same reading at
    rest (passed through: the servo may not have started), and a third time: that command
    as adjusted."""
    zero = np.zeros_like(q)
    for _ in range(STUCK_READINGS):
        first = comp.adjust(q, zero, v)
        assert first is v
        comp.sent(q, first)
    out = comp.adjust(q, zero, v)
    comp.sent(q, out)
    return out


def test_an_axis_at_rest_short_of_its_goal_is_aimed_past_by_the_offset() -> None:
    comp = StictionCompensation(2, S)
    q = np.array([0.1, 0.6])
    v = np.array([0.0, 2.2 * TICK_RAD / LEAD_S])  # tilt asked 2.2 ticks on, pan nothing
    out = _stuck(comp, q, v)
    assert out[0] == 0.0
    # The goal q + out·lead is the correction's goal plus the four ticks of the offset.
    assert math.isclose((out[1] - v[1]) * LEAD_S, 4 * TICK_RAD, rel_tol=1e-9)
    assert comp.boosts == 1


def test_the_offset_holds_while_the_axis_stays_stuck() -> None:
    comp = StictionCompensation(1, S)
    q = np.array([0.3])
    v = np.array([-1.5 * TICK_RAD / LEAD_S])
    offsets = []
    for _ in range(6):  # the same reading at rest every tick
        out = comp.adjust(q, np.zeros(1), v)
        comp.sent(q, out)
        offsets.append((v[0] - out[0]) * LEAD_S / TICK_RAD)  # ticks past, downwards
    # No goal yet, then one reading's grace, then the offset on every command (the
    # shortfall seen grows with it, the offset does not).
    assert np.allclose(offsets, [0.0, 0.0, 4.0, 4.0, 4.0, 4.0])


def _left_alone(
    comp: StictionCompensation, q: float, w: float, v: float, goal_ticks: float
) -> None:
    """On several readings in a row, with the last goal ``goal_ticks`` from ``q``, the
    command ``v`` is passed through unchanged."""
    qa, wa, va = np.array([q]), np.array([w]), np.array([v])
    for _ in range(STUCK_READINGS + 2):
        comp.sent(qa, np.array([goal_ticks * TICK_RAD / LEAD_S]))
        assert comp.adjust(qa, wa, va) is va


def test_a_moving_axis_is_left_alone() -> None:
    # Present Velocity over the rest threshold, three ticks short of its goal.
    _left_alone(StictionCompensation(1, S), 0.0, 0.05, 3.0 * TICK_RAD / LEAD_S, 3.0)


def test_an_axis_at_its_goal_is_left_alone() -> None:
    # The last goal 0.4 ticks away: an ideal follower's rounding to the tick.
    _left_alone(StictionCompensation(1, S), 0.0, 0.0, 2.0 * TICK_RAD / LEAD_S, 0.4)


def test_a_correction_under_half_a_tick_is_left_alone() -> None:
    _left_alone(StictionCompensation(1, S), 0.0, 0.0, 0.4 * TICK_RAD / LEAD_S, 3.0)


def test_an_axis_asked_to_turn_back_is_left_alone() -> None:
    _left_alone(StictionCompensation(1, S), 0.0, 0.0, -2.0 * TICK_RAD / LEAD_S, 3.0)


def test_off_first_command_and_after_a_reset_it_passes_the_command_through() -> None:
    q, v = np.array([0.0]), np.array([2.0 * TICK_RAD / LEAD_S])
    off = StictionCompensation(1, StictionSettings(max_rad=0.0, lead_s=LEAD_S))
    assert _stuck(off, q, v) is v
    comp = StictionCompensation(1, S)
    for _ in range(STUCK_READINGS):
        comp.sent(q, comp.adjust(q, np.zeros(1), v))
    comp.reset()  # e.g. a saccade's position goal came in between
    for _ in range(STUCK_READINGS):
        out = comp.adjust(q, np.zeros(1), v)
        assert out is v  # no goal, then the grace reading again
        comp.sent(q, out)
    assert comp.boosts == 0
    assert comp.adjust(q, np.zeros(1), v) is not v  # and then it is stuck


def test_the_goal_recorded_is_the_one_the_head_sent() -> None:
    # At a joint limit the head sends zero velocity (its goal is the limit): the axis at
    # rest there has no shortfall, whatever the controller asked.
    comp = StictionCompensation(1, S)
    q, v = np.array([1.3]), np.array([0.3])
    for _ in range(STUCK_READINGS + 2):
        assert comp.adjust(q, np.zeros(1), v) is v
        comp.sent(q, np.zeros(1))


@settings(max_examples=300, deadline=None)
@given(
    q=st.lists(st.floats(-2, 2), min_size=2, max_size=2),
    w=st.lists(st.floats(-0.05, 0.05), min_size=2, max_size=2),
    v=st.lists(st.floats(-1, 1), min_size=2, max_size=2),
    goal_off=st.lists(st.floats(-0.02, 0.02), min_size=2, max_size=2),
)
def test_property_changes_only_stuck_axes_in_the_commands_direction_by_the_offset(
    q: list[float], w: list[float], v: list[float], goal_off: list[float]
) -> None:
    comp = StictionCompensation(2, S)
    qa, wa, va = np.array(q), np.array(w), np.array(v)
    for _ in range(STUCK_READINGS):  # the same reading on every tick, the same goal
        comp.sent(qa, np.array(goal_off) / LEAD_S)  # the last goal: q + goal_off
        out = comp.adjust(qa, wa, va)
    for i in range(2):
        d = float(out[i] - va[i])
        shortfall = (q[i] + goal_off[i] / LEAD_S * LEAD_S) - q[i]  # as the goal was kept
        stuck = (
            abs(w[i]) < S.rest_rad_s  # at rest
            and abs(shortfall) >= S.min_rad  # short of the goal by half a tick or more
            and abs(v[i]) * LEAD_S >= S.min_rad  # asked for half a tick or more
            and shortfall * v[i] > 0.0  # onwards, the way it fell short
        )
        assert (d != 0.0) == stuck  # every stuck axis is kicked, no other one
        if not stuck:
            continue
        assert d * v[i] > 0.0 and d * shortfall > 0.0
        assert math.isclose(abs(d) * LEAD_S, S.max_rad, rel_tol=1e-9)  # the offset
