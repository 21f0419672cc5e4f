"""The tracking state machine (``foveate.daemon.core.behaviour``), tick by tick.

Times are exact binary fractions (0.125 s, 0.25 s, ...) so that the boundaries are
exact: every threshold is checked just below, at, and just above.
"""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.daemon.core.behaviour import (
    Action,
    Behaviour,
    BehaviourConfig,
    Event,
    LostAction,
    State,
)

THRESHOLD = 0.0625  # rad
HYSTERESIS = 0.015625
INHIBIT = 0.125  # s
SETTLE = 0.25
LOST_AFTER = 0.125
COAST = 0.25
LOST_TIMEOUT = 2.0
EPS = 1e-6  # "just below / just above", in s or rad

T0 = 10.0
SMALL = 0.01  # an error well below the threshold
BIG = 0.5  # an error well above threshold + hysteresis


def config(**overrides: Any) -> BehaviourConfig:
    values: dict[str, Any] = {
        "saccade_threshold_rad": THRESHOLD,
        "hysteresis_rad": HYSTERESIS,
        "inhibit_s": INHIBIT,
        "settle_s": SETTLE,
        "lost_after_s": LOST_AFTER,
        "coast_s": COAST,
        "lost_timeout_s": LOST_TIMEOUT,
        "lost_action": LostAction.HOLD,
        "saccades": True,
    }
    values.update(overrides)
    return BehaviourConfig(**values)


def machine(**overrides: Any) -> tuple[Behaviour, list[Event]]:
    seen: list[Event] = []
    return Behaviour(config(**overrides), on_event=seen.append), seen


def state(b: Behaviour) -> State:
    """The machine's state (a call, so that a type checker does not narrow it)."""
    return b.state


def in_pursuit(b: Behaviour, t: float = T0) -> None:
    assert b.step(t, True, SMALL, False) is Action.PURSUIT
    assert b.state is State.PURSUIT


def in_lost(b: Behaviour, t_seen: float = T0) -> float:
    """PURSUIT with the last detection at ``t_seen``, then LOST; returns the LOST time."""
    in_pursuit(b, t_seen)
    t_lost = t_seen + LOST_AFTER
    assert b.step(t_lost, False, SMALL, False) is Action.COAST
    assert b.state is State.LOST
    return t_lost


# --- IDLE -----------------------------------------------------------------------------


def test_starts_idle_and_stays_idle_without_a_target() -> None:
    b, events = machine()
    assert b.state is State.IDLE
    for k in range(5):
        assert b.step(T0 + k * 0.01, False, None, False) is Action.NONE
    assert b.state is State.IDLE and events == []


def test_idle_needs_an_error_estimate_as_well_as_a_detection() -> None:
    b, events = machine()
    assert b.step(T0, True, None, False) is Action.NONE
    assert b.state is State.IDLE and events == []


def test_idle_to_saccade_when_the_error_is_above_the_threshold() -> None:
    b, events = machine()
    assert b.step(T0, True, THRESHOLD + EPS, False) is Action.SACCADE
    assert b.state is State.SACCADE
    assert b.saccade_count == 1
    assert [(e.old, e.new, e.t_s) for e in events] == [(State.IDLE, State.SACCADE, T0)]


def test_idle_to_pursuit_when_the_error_is_at_or_below_the_threshold() -> None:
    for err in (THRESHOLD - EPS, THRESHOLD, 0.0):
        b, events = machine()
        assert b.step(T0, True, err, False) is Action.PURSUIT
        assert b.state is State.PURSUIT
        assert b.saccade_count == 0
        assert [(e.old, e.new) for e in events] == [(State.IDLE, State.PURSUIT)]


def test_idle_uses_the_plain_threshold_not_the_hysteresis() -> None:
    b, _ = machine()
    assert b.step(T0, True, THRESHOLD + HYSTERESIS / 2, False) is Action.SACCADE


# --- SACCADE --------------------------------------------------------------------------


def test_saccade_sends_nothing_until_it_is_done() -> None:
    b, _ = machine()
    b.step(T0, True, BIG, False)
    for k in range(1, 5):
        assert b.step(T0 + k * 0.01, True, BIG, False) is Action.NONE
        assert b.state is State.SACCADE
    assert b.saccade_count == 1


def test_saccade_to_pursuit_as_soon_as_the_head_is_at_its_goal() -> None:
    b, events = machine()
    b.step(T0, True, BIG, False)
    assert b.step(T0 + 0.01, True, SMALL, True) is Action.PURSUIT
    assert b.state is State.PURSUIT
    assert [(e.old, e.new) for e in events][-1] == (State.SACCADE, State.PURSUIT)


def test_saccade_to_pursuit_after_the_settle_time() -> None:
    b, _ = machine()
    b.step(T0, True, BIG, False)
    assert b.step(T0 + SETTLE - EPS, True, SMALL, False) is Action.NONE
    assert b.state is State.SACCADE
    assert b.step(T0 + SETTLE, True, SMALL, False) is Action.PURSUIT
    assert state(b) is State.PURSUIT


def test_saccade_that_ends_without_a_target_coasts() -> None:
    b, _ = machine()
    b.step(T0, True, BIG, False)
    # The target was last seen at T0; by the end of the settle time it is gone.
    assert b.step(T0 + SETTLE, False, SMALL, False) is Action.COAST
    assert b.state is State.PURSUIT
    assert b.step(T0 + SETTLE + 0.01, False, SMALL, False) is Action.COAST
    assert state(b) is State.LOST


# --- PURSUIT, hysteresis and inhibition -------------------------------------------------


def test_pursuit_continues_up_to_threshold_plus_hysteresis() -> None:
    b, _ = machine()
    in_pursuit(b)
    t = T0 + 1.0  # long after any saccade
    for err in (THRESHOLD, THRESHOLD + EPS, THRESHOLD + HYSTERESIS - EPS, THRESHOLD + HYSTERESIS):
        t += 0.01
        assert b.step(t, True, err, False) is Action.PURSUIT
        assert b.state is State.PURSUIT
    assert b.saccade_count == 0


def test_pursuit_saccades_above_threshold_plus_hysteresis() -> None:
    b, events = machine()
    in_pursuit(b)
    t = T0 + 1.0
    assert b.step(t, True, THRESHOLD + HYSTERESIS + EPS, False) is Action.SACCADE
    assert b.state is State.SACCADE
    assert (events[-1].old, events[-1].new, events[-1].t_s) == (
        State.PURSUIT,
        State.SACCADE,
        t,
    )


def test_no_new_saccade_within_the_inhibit_time() -> None:
    b, _ = machine()
    b.step(T0, True, BIG, False)  # saccade at T0
    b.step(T0 + 0.01, True, SMALL, True)  # done: PURSUIT
    assert b.step(T0 + INHIBIT - EPS, True, BIG, False) is Action.PURSUIT
    assert b.state is State.PURSUIT and b.saccade_count == 1
    assert b.step(T0 + INHIBIT, True, BIG, False) is Action.SACCADE
    assert b.saccade_count == 2


def test_inhibit_time_applies_to_a_target_acquired_from_idle() -> None:
    for dt, expected in ((INHIBIT - EPS, Action.PURSUIT), (INHIBIT, Action.SACCADE)):
        b, _ = machine()
        b.step(T0, True, BIG, False)  # a saccade at T0
        b.reset(T0 + 0.01, "test")  # back to IDLE while the inhibition runs
        assert b.step(T0 + dt, True, BIG, False) is expected


def test_saccades_disabled_never_saccade() -> None:
    b, events = machine(saccades=False)
    assert b.step(T0, True, BIG, False) is Action.PURSUIT
    for k in range(1, 50):
        assert b.step(T0 + k * 0.05, True, 10.0, False) is Action.PURSUIT
    assert b.saccade_count == 0
    assert all(e.new is not State.SACCADE for e in events)


# --- LOST -----------------------------------------------------------------------------


def test_pursuit_to_lost_after_lost_after_s_without_detection() -> None:
    b, events = machine()
    in_pursuit(b, T0)
    assert b.step(T0 + LOST_AFTER - EPS, False, SMALL, False) is Action.PURSUIT
    assert b.state is State.PURSUIT
    assert b.step(T0 + LOST_AFTER, False, SMALL, False) is Action.COAST
    assert state(b) is State.LOST
    assert (events[-1].old, events[-1].new, events[-1].t_s) == (
        State.PURSUIT,
        State.LOST,
        T0 + LOST_AFTER,
    )


def test_a_detection_restarts_the_lost_timer() -> None:
    b, _ = machine()
    in_pursuit(b, T0)
    b.step(T0 + 0.1, True, SMALL, False)
    assert b.step(T0 + 0.1 + LOST_AFTER - EPS, False, SMALL, False) is Action.PURSUIT
    assert b.step(T0 + 0.1 + LOST_AFTER + EPS, False, SMALL, False) is Action.COAST
    assert b.state is State.LOST


def test_lost_coasts_for_coast_s_then_holds() -> None:
    b, _ = machine(lost_action=LostAction.HOLD)
    t_lost = in_lost(b)
    assert b.step(t_lost + COAST - EPS, False, None, False) is Action.COAST
    assert b.step(t_lost + COAST, False, None, False) is Action.HOLD
    assert b.step(t_lost + COAST + LOST_TIMEOUT + 100.0, False, None, False) is Action.HOLD
    assert b.state is State.LOST


@pytest.mark.parametrize(
    ("lost_action", "final_action", "final_state"),
    [
        (LostAction.HOLD, Action.HOLD, State.LOST),
        (LostAction.HOME, Action.HOME, State.IDLE),
        (LostAction.SEARCH, Action.SEARCH, State.LOST),
    ],
)
def test_lost_action_after_the_timeout(
    lost_action: LostAction, final_action: Action, final_state: State
) -> None:
    b, events = machine(lost_action=lost_action)
    t_lost = in_lost(b)
    t_end = t_lost + COAST + LOST_TIMEOUT
    assert b.step(t_end - EPS, False, None, False) is Action.HOLD
    assert b.state is State.LOST
    assert b.step(t_end, False, None, False) is final_action
    assert b.state is final_state
    if lost_action is LostAction.HOME:
        assert (events[-1].old, events[-1].new) == (State.LOST, State.IDLE)
        # Home once; IDLE then waits for the target.
        assert b.step(t_end + 0.01, False, None, False) is Action.NONE
    else:
        assert b.step(t_end + 0.5, False, None, False) is final_action


def test_lost_to_pursuit_when_found_again_near_the_desired_point() -> None:
    b, events = machine()
    t_lost = in_lost(b)
    assert b.step(t_lost + 0.05, True, SMALL, False) is Action.PURSUIT
    assert b.state is State.PURSUIT
    assert (events[-1].old, events[-1].new) == (State.LOST, State.PURSUIT)


def test_lost_to_saccade_when_found_again_far_away() -> None:
    b, events = machine()
    t_lost = in_lost(b)
    assert b.step(t_lost + COAST + 0.5, True, BIG, False) is Action.SACCADE
    assert b.state is State.SACCADE
    assert (events[-1].old, events[-1].new) == (State.LOST, State.SACCADE)


def test_a_detection_without_an_estimate_does_not_leave_lost() -> None:
    b, _ = machine()
    t_lost = in_lost(b)
    assert b.step(t_lost + 0.01, True, None, False) is Action.COAST
    assert b.state is State.LOST


# --- FAULT, STOPPED, reset --------------------------------------------------------------


@pytest.mark.parametrize("absorbing", [State.FAULT, State.STOPPED])
@pytest.mark.parametrize("start", [State.IDLE, State.SACCADE, State.PURSUIT, State.LOST])
def test_fault_and_stopped_absorb_every_step_until_reset(absorbing: State, start: State) -> None:
    b, events = machine()
    if start is State.SACCADE:
        b.step(T0, True, BIG, False)
    elif start is State.PURSUIT:
        in_pursuit(b)
    elif start is State.LOST:
        in_lost(b)
    assert b.state is start
    t = T0 + 1.0
    if absorbing is State.FAULT:
        b.fault(t, "servo alert")
    else:
        b.stop(t)
    assert (events[-1].old, events[-1].new, events[-1].t_s) == (start, absorbing, t)
    n_events, n_saccades = len(events), b.saccade_count
    for k in range(1, 40):
        tk = t + k * 0.05
        for seen, err, at_goal in ((True, BIG, False), (True, SMALL, True), (False, None, False)):
            assert b.step(tk, seen, err, at_goal) is Action.NONE
            assert b.state is absorbing
    assert len(events) == n_events and b.saccade_count == n_saccades

    b.reset(t + 5.0, "cleared")
    assert b.state is State.IDLE
    assert (events[-1].old, events[-1].new, events[-1].reason) == (
        absorbing,
        State.IDLE,
        "cleared",
    )
    # The target seen before the fault does not count: IDLE needs a new detection.
    assert b.step(t + 5.01, False, SMALL, False) is Action.NONE
    assert b.step(t + 5.02, True, SMALL, False) is Action.PURSUIT


def test_detections_during_a_fault_are_not_remembered() -> None:
    b, _ = machine()
    in_pursuit(b, T0)
    b.fault(T0 + 0.01, "bus")
    b.step(T0 + 0.02, True, SMALL, False)  # ignored
    b.reset(T0 + 0.03, "cleared")
    assert b.step(T0 + 0.04, False, SMALL, False) is Action.NONE
    assert b.state is State.IDLE


def test_repeated_fault_emits_one_event() -> None:
    b, events = machine()
    b.fault(T0, "a")
    b.fault(T0 + 0.1, "b")
    assert [(e.new, e.reason) for e in events] == [(State.FAULT, "a")]


# --- events ---------------------------------------------------------------------------


def test_a_whole_episode_emits_its_events_in_order() -> None:
    calls: list[Event] = []
    b = Behaviour(config(lost_action=LostAction.HOME), on_event=calls.append)
    b.step(T0, True, BIG, False)  # IDLE → SACCADE
    b.step(T0 + 0.05, True, SMALL, True)  # SACCADE → PURSUIT
    b.step(T0 + 0.10, True, SMALL, False)
    t_lost = T0 + 0.10 + LOST_AFTER
    b.step(t_lost, False, SMALL, False)  # PURSUIT → LOST
    b.step(t_lost + COAST + LOST_TIMEOUT, False, None, False)  # LOST → IDLE (home)
    b.step(t_lost + 3.0, True, SMALL, False)  # IDLE → PURSUIT
    b.fault(t_lost + 3.1, "bus")  # → FAULT
    b.reset(t_lost + 3.2, "cleared")  # → IDLE
    b.stop(t_lost + 3.3)  # → STOPPED
    expected = [
        (State.IDLE, State.SACCADE),
        (State.SACCADE, State.PURSUIT),
        (State.PURSUIT, State.LOST),
        (State.LOST, State.IDLE),
        (State.IDLE, State.PURSUIT),
        (State.PURSUIT, State.FAULT),
        (State.FAULT, State.IDLE),
        (State.IDLE, State.STOPPED),
    ]
    assert [(e.old, e.new) for e in calls] == expected
    assert calls == b.events  # on_event gets exactly the recorded events
    times = [e.t_s for e in calls]
    assert times == sorted(times)
    assert calls[0].t_s == T0 and calls[2].t_s == t_lost
    assert calls[-1].reason == "shutdown"
    # Each event starts where the previous one ended.
    assert all(a.new is b_.old for a, b_ in zip(calls, calls[1:], strict=False))


def test_no_event_without_a_change_of_state() -> None:
    b, events = machine()
    in_pursuit(b)
    for k in range(1, 10):
        b.step(T0 + k * 0.01, True, SMALL, False)
    assert len(events) == 1


def test_events_work_without_a_callback() -> None:
    b = Behaviour(config())
    b.step(T0, True, BIG, False)
    assert [(e.old, e.new) for e in b.events] == [(State.IDLE, State.SACCADE)]


def test_the_event_list_stays_bounded() -> None:
    b, events = machine()
    t = T0
    for _ in range(1500):
        b.fault(t, "x")
        t += 0.01
        b.reset(t, "y")
        t += 0.01
    assert len(events) == 3000  # the callback sees all of them
    assert 0 < len(b.events) <= 1000
    assert b.events[-1] == events[-1]


# --- a property over random tick sequences --------------------------------------------


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    st.lists(
        st.tuples(
            st.floats(0.001, 0.2),
            st.booleans(),
            st.one_of(st.none(), st.floats(0.0, 0.3)),
            st.booleans(),
        ),
        min_size=1,
        max_size=60,
    )
)
def test_saccades_respect_the_thresholds_and_the_inhibit_time(
    ticks: list[tuple[float, bool, float | None, bool]],
) -> None:
    b, events = machine()
    t = T0
    saccade_times: list[float] = []
    for dt, seen, err, at_goal in ticks:
        t += dt
        before = b.state
        action = b.step(t, seen, err, at_goal)
        if action is Action.SACCADE:
            assert err is not None and err > THRESHOLD
            if before is State.PURSUIT:
                assert err > THRESHOLD + HYSTERESIS
            saccade_times.append(t)
            assert b.state is State.SACCADE
        if before is State.SACCADE and action is not Action.NONE:
            assert b.state is State.PURSUIT
    assert all(b_ - a >= INHIBIT for a, b_ in zip(saccade_times, saccade_times[1:], strict=False))
    assert b.saccade_count == len(saccade_times)
    assert all(a.new is b_.old for a, b_ in zip(events, events[1:], strict=False))
