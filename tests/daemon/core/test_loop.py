"""The fixed-rate tracking loop (``foveate.daemon.core.loop``) on a fake head, camera and
clock: stale frames, the pose at exposure, overruns and absolute deadlines, the fault
path, pausing, and what is sent to the head."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from foveate.control.kinematics import PanTiltKinematics
from foveate.daemon.core.behaviour import LostAction, State
from foveate.daemon.core.controllers import Controller, PixelPidController, TickInput
from foveate.daemon.core.loop import CommandMode, TickRecord, event_dict
from foveate.drivers.interfaces import Clock, Head

from .conftest import (
    PERIOD_S,
    Arr,
    FakeClock,
    FakeHead,
    LoopRig,
    behaviour_config,
    loop_settings,
    make_loop,
    project,
)

KIN = PanTiltKinematics()
NEAR = np.array([0.01, -0.005])  # a target near the image centre: pursuit, no saccade
STALE_S = 0.05


def warmed(rig: LoopRig, ticks: int = 10) -> None:
    """Tick with no frames, so that the pose history covers the last ``ticks`` periods."""
    rig.loop.tick()
    for _ in range(ticks - 1):
        rig.step()


def pursuing(**kwargs: Any) -> LoopRig:
    rig = make_loop(**kwargs)
    warmed(rig)
    rec = rig.step(NEAR, age_s=0.01)
    assert rec.state is State.PURSUIT
    assert rig.head.commands()
    return rig


class FixedController(Controller):
    """Commands given values, whatever the input (to test what the loop does with them)."""

    name = "fixed"

    def __init__(self, velocity: Arr, goal: Arr | None = None, error: float = 0.0) -> None:
        super().__init__(KIN, 0.0)
        self.velocity = np.asarray(velocity, dtype=float)
        self.fixed_goal = goal
        self.error = error

    def angular_error(self, inp: TickInput) -> float | None:
        return None if inp.x is None else self.error

    def goal(self, inp: TickInput) -> Arr | None:
        return self.fixed_goal

    def pursuit(self, inp: TickInput) -> Arr:
        return self.velocity.copy()


def test_the_fakes_implement_the_protocols() -> None:
    clock = FakeClock()
    assert isinstance(clock, Clock) and clock.simulated
    head: Head = FakeHead(clock)
    assert head.n_axes == 2


# --- frames ---------------------------------------------------------------------------


def test_a_stale_frame_never_drives_motion() -> None:
    rig = make_loop(settings=loop_settings(stale_s=STALE_S))
    warmed(rig)
    rec = rig.step(NEAR, age_s=STALE_S + 1e-6)
    assert rig.loop.stats.stale_frames == 1 and rig.loop.stats.frames_used == 0
    assert not rig.loop.kf.initialized and rec.estimate is None and rec.x_norm is None
    assert rec.state is State.IDLE
    assert rig.head.commands() == []
    # The same frame just inside the limit is used and moves the head.
    rec = rig.step(NEAR, age_s=STALE_S - 1e-6)
    assert rig.loop.stats.frames_used == 1 and rig.loop.stats.stale_frames == 1
    assert rec.state is State.PURSUIT
    assert rig.head.calls("command_velocity")


def test_a_stale_frame_does_not_change_an_ongoing_pursuit() -> None:
    a, b = pursuing(), pursuing()
    for _ in range(6):  # 60 ms without frames, still in pursuit
        a.step()
        b.step()
    far = np.array([0.5, 0.3])
    rec_a = a.step(far, age_s=STALE_S + 1e-3)  # newer than the last frame, but stale
    rec_b = b.step()  # no frame at all
    assert a.loop.stats.stale_frames == 1 and a.perception.out_of_order == 0
    assert rec_a.state is rec_b.state is State.PURSUIT
    np.testing.assert_array_equal(a.loop.kf.x, b.loop.kf.x)
    assert rec_a.command == rec_b.command
    np.testing.assert_array_equal(rec_a.x_norm, NEAR)  # the last used measurement


def test_a_frame_exposed_before_the_pose_history_is_not_used() -> None:
    rig = make_loop()
    rig.show(NEAR, age_s=0.01)  # exposed before the first encoder reading
    rec = rig.loop.tick()
    assert rig.loop.stats.no_pose_frames == 1 and rig.loop.stats.frames_used == 0
    assert not rig.loop.kf.initialized and rec.state is State.IDLE
    assert rig.head.commands() == []


def test_a_frame_exposed_beyond_the_extrapolation_limit_is_not_used() -> None:
    rig = make_loop()
    warmed(rig)
    rig.step(NEAR, age_s=-0.06)  # stamped 60 ms in the future (bad camera clock)
    assert rig.loop.stats.no_pose_frames == 1 and not rig.loop.kf.initialized
    assert rig.head.commands() == []


def test_a_frame_older_than_the_pose_horizon_is_not_used() -> None:
    rig = make_loop(settings=loop_settings(stale_s=5.0))
    warmed(rig, ticks=150)  # 1.5 s of history; the loop keeps 1 s
    rig.step(NEAR, age_s=1.2)
    assert rig.loop.stats.no_pose_frames == 1 and rig.loop.stats.stale_frames == 0
    assert not rig.loop.kf.initialized


def test_the_pose_at_exposure_not_the_latest_reading_is_used() -> None:
    rig = make_loop()
    rate = np.array([0.5, -0.2])
    q0 = np.array([0.1, 0.05])
    rig.head.motion = lambda t: (q0 + rate * (t - 100.0), rate.copy())
    warmed(rig)
    omega = np.array([0.2, 0.1])
    latency = 0.023  # between encoder samples
    t_exp = rig.clock.now_s() + PERIOD_S - latency
    x = project(omega, q0 + rate * (t_exp - 100.0))
    rig.step(x, age_s=latency)
    assert rig.loop.stats.frames_used == 1
    np.testing.assert_allclose(rig.loop.kf.x[:2], omega, atol=1e-9)
    # With the latest reading instead the error would have been ~rate * latency.
    assert np.max(np.abs(rate * latency)) > 1e-2


# --- timing ---------------------------------------------------------------------------


def run_with_stall(stall_periods: float, stall_tick: int = 3, duration_ticks: int = 10) -> Any:
    rig = make_loop()
    rig.head.read_cost_s = {stall_tick: stall_periods * PERIOD_S}
    starts: list[float] = []

    def on_tick(rec: TickRecord) -> None:
        starts.append(rec.t_s)

    rig.loop.on_tick = on_tick
    t0 = rig.clock.now_s()
    rig.loop.run(lambda: False, duration_s=duration_ticks * PERIOD_S + PERIOD_S / 2)
    ks = [(t - t0) / PERIOD_S for t in starts]
    return rig, t0, ks


def test_ticks_run_on_absolute_deadlines() -> None:
    rig, t0, ks = run_with_stall(0.0)
    assert ks == pytest.approx(list(range(11)), abs=1e-9)
    assert rig.loop.stats.overruns == 0
    assert rig.clock.sleeps == pytest.approx([t0 + k * PERIOD_S for k in range(12)], abs=1e-12)


@pytest.mark.parametrize(
    ("stall", "overruns", "expected"),
    [
        # tick 3 takes `stall` periods; the next one starts (stall - 1) periods late
        (1.9, 0, [0, 1, 2, 3, 4.9, 5, 6, 7, 8, 9, 10]),
        (2.1, 1, [0, 1, 2, 3, 5.1, 6, 7, 8, 9, 10]),
        (2.5, 1, [0, 1, 2, 3, 5.5, 6, 7, 8, 9, 10]),
        (4.5, 1, [0, 1, 2, 3, 7.5, 8, 9, 10]),  # no burst of catch-up ticks
    ],
)
def test_an_overrun_is_counted_and_the_schedule_does_not_drift(
    stall: float, overruns: int, expected: list[float]
) -> None:
    rig, t0, ks = run_with_stall(stall)
    assert rig.loop.stats.overruns == overruns
    assert ks == pytest.approx(expected, abs=1e-9)
    # Every deadline slept to is on the original grid t0 + k / rate.
    for t in rig.clock.sleeps:
        k = (t - t0) / PERIOD_S
        assert k == pytest.approx(round(k), abs=1e-9)
    assert rig.loop.stats.ticks == len(expected)


def test_a_long_stall_rearms_the_head() -> None:
    rig, _t0, _ks = run_with_stall(7.0)  # 60 ms late: beyond rearm_after_late_s
    arms = [i for i, c in enumerate(rig.log) if c[0] == "arm"]
    assert len(arms) == 2
    # The first arm comes before the first read, right before the first tick.
    assert arms[0] < rig.log.index(("read_state", 0))
    rig2, _t0, _ks = run_with_stall(2.5)  # 15 ms late: no need
    assert len(rig2.head.calls("arm")) == 1


def test_run_stops_when_asked() -> None:
    rig = make_loop()
    n = 0

    def should_stop() -> bool:
        nonlocal n
        n += 1
        return n > 4

    rig.loop.run(should_stop)
    assert rig.loop.stats.ticks == 4


def test_loop_hz_is_the_tick_rate() -> None:
    rig = make_loop()
    rig.loop.run(lambda: False, duration_s=2.0)
    assert rig.loop.stats.ticks == pytest.approx(200, abs=1)
    assert rig.loop.loop_hz() == pytest.approx(100.0, rel=0.01)


# --- faults ---------------------------------------------------------------------------


def assert_stopped_before_fault(rig: LoopRig) -> None:
    fault_at = next(i for i, c in enumerate(rig.log) if c[0] == "event" and c[1].new is State.FAULT)
    stops = [i for i, c in enumerate(rig.log) if c[0] in ("stop", "torque")]
    assert stops and stops[0] < fault_at
    assert rig.log[fault_at][1].old is not State.FAULT
    # Nothing is commanded between the stop and the state change.
    assert not any(c[0].startswith("command") for c in rig.log[stops[0] : fault_at])


def test_consecutive_read_failures_end_in_fault_with_the_head_stopped_first() -> None:
    rig = pursuing()
    n = rig.loop.s.fault_after_failures
    rig.head.fail_reads = n
    for _ in range(n - 1):
        rec = rig.step(NEAR)
        assert rec.state is not State.FAULT
    rec = rig.step(NEAR)
    assert rec.state is State.FAULT and rig.behaviour.state is State.FAULT
    assert rec.command == {"mode": CommandMode.STOP}
    assert rig.loop.fault_reason is not None and f"{n} consecutive" in rig.loop.fault_reason
    assert_stopped_before_fault(rig)
    assert rig.loop.stats.bus_read_failures == n


def test_failures_must_be_consecutive_to_fault() -> None:
    rig = pursuing()
    n = rig.loop.s.fault_after_failures
    for _ in range(3):
        rig.head.fail_reads = n - 1
        for _ in range(n):  # n - 1 failures, then a good read
            rig.step(NEAR)
    assert rig.behaviour.state is not State.FAULT
    assert rig.head.calls("stop") == []


def test_a_bus_recovered_after_several_failures_is_rearmed() -> None:
    rig = pursuing()
    n = rig.loop.s.fault_after_failures  # 5: re-arm after 5 // 2 + 1 = 3 failures
    rig.head.fail_reads = 2
    for _ in range(3):
        rig.step(NEAR)
    assert rig.head.calls("arm") == []
    rig.head.fail_reads = n // 2 + 1
    for _ in range(n // 2 + 2):
        rig.step(NEAR)
    assert len(rig.head.calls("arm")) == 1
    assert rig.behaviour.state is State.PURSUIT


def test_a_failed_command_ends_in_fault_with_the_head_stopped_first() -> None:
    rig = pursuing()
    rig.head.command_error = ConnectionError("port gone")
    rec = rig.step(NEAR)
    assert rec.state is State.FAULT
    assert rec.command["mode"] is CommandMode.STOP
    assert rig.loop.fault_reason is not None and "port gone" in rig.loop.fault_reason
    assert_stopped_before_fault(rig)


def test_a_servo_alert_faults_at_once() -> None:
    rig = pursuing()
    rig.head.alert = True
    rec = rig.step(NEAR)
    assert rec.state is State.FAULT and rec.command["mode"] is CommandMode.STOP
    assert rig.loop.fault_reason == "servo hardware error (alert)"
    assert_stopped_before_fault(rig)


def test_when_stop_fails_the_torque_goes_off_before_the_fault() -> None:
    rig = pursuing()
    rig.head.stop_error = ConnectionError("no reply")
    rig.head.command_error = ConnectionError("port gone")
    rig.step(NEAR)
    assert rig.behaviour.state is State.FAULT
    assert ("torque", False) in rig.log
    assert_stopped_before_fault(rig)


def test_fault_sends_nothing_until_cleared_then_returns_to_idle() -> None:
    pid = PixelPidController(KIN, 2.0, 1.0, 0.0)
    rig = pursuing(controller=pid)
    assert pid.integral is not None
    rig.head.alert = True
    rig.step(NEAR)
    rig.head.alert = False
    n_log = len(rig.head.commands())
    for _ in range(30):
        rec = rig.step(NEAR)
        assert rec.state is State.FAULT
    assert len(rig.head.commands()) == n_log
    assert rig.head.calls("stop") == [("stop", None)]  # stopped once
    rig.loop.clear_fault()
    assert rig.behaviour.state is State.IDLE and rig.loop.fault_reason is None
    assert pid.integral is None  # the controller was reset
    ev = rig.events[-1]
    assert (ev.old, ev.new, ev.reason, ev.t_s) == (
        State.FAULT,
        State.IDLE,
        "fault cleared",
        rig.clock.now_s(),
    )
    rec = rig.step(NEAR)
    assert rec.state is State.PURSUIT
    assert len(rig.head.commands()) == n_log + 1


def test_an_error_inside_a_tick_faults_the_running_loop() -> None:
    rig = make_loop()
    rig.source.error = RuntimeError("camera driver bug")
    rig.loop.run(lambda: False, duration_s=3 * PERIOD_S)
    assert rig.behaviour.state is State.FAULT
    assert rig.loop.fault_reason is not None and "camera driver bug" in rig.loop.fault_reason
    assert_stopped_before_fault(rig)


def test_stop_enters_stopped() -> None:
    rig = pursuing()
    rig.loop.stop()
    assert rig.behaviour.state is State.STOPPED and rig.head.calls("stop")
    rig2 = pursuing()
    rig2.loop.stop(torque_off=True)
    assert rig2.behaviour.state is State.STOPPED and ("torque", False) in rig2.log
    n = len(rig.head.commands())
    for _ in range(5):
        rig.step(NEAR)
    assert len(rig.head.commands()) == n


def test_event_dict_is_json_ready() -> None:
    rig = pursuing()
    d = event_dict(rig.events[-1])
    assert d["old"] == "IDLE" and d["new"] == "PURSUIT"
    assert d["t_mono_ns"] == int(rig.events[-1].t_s * 1e9)


# --- commands -------------------------------------------------------------------------


def test_a_paused_loop_sends_nothing() -> None:
    rig = make_loop()
    warmed(rig)
    rig.loop.paused = True
    for _ in range(20):
        rec = rig.step(NEAR, age_s=0.01)
        assert rec.state is State.IDLE
    assert rig.head.commands() == []
    assert rig.loop.stats.frames_used == 20  # it keeps watching
    rig.loop.paused = False
    rec = rig.step(NEAR, age_s=0.01)
    assert rec.state is State.PURSUIT and len(rig.head.commands()) == 1


def test_a_saccade_goal_is_what_the_head_sent_after_clamping() -> None:
    rig = make_loop(head_kwargs={"limits_rad": (-0.5, 0.5)})
    warmed(rig)
    omega = np.array([1.2, 0.1])  # beyond the pan limit
    rec = rig.step(project(omega, np.zeros(2)), age_s=0.01)
    assert rec.state is State.SACCADE
    assert rec.command["mode"] is CommandMode.POSITION
    raw = rig.head.received[-1][1]
    np.testing.assert_allclose(raw, omega, atol=1e-6)  # the exact command, unclamped
    assert rec.command["q_rad"] == pytest.approx([0.5, raw[1]])
    assert rec.command["clamped"] == [True, False]
    # The head reaches the clamped goal: the saccade ends there, not after settle_s.
    rec = rig.step()
    assert rec.state is State.PURSUIT
    assert rig.events[-1].t_s == pytest.approx(rig.events[-2].t_s + PERIOD_S)


def test_velocity_commands_are_reported_as_the_head_sent_them() -> None:
    ctrl = FixedController(np.array([9.0, -0.5]))
    rig = make_loop(controller=ctrl, head_kwargs={"max_velocity_rad_s": 4.0})
    warmed(rig)
    rec = rig.step(NEAR, age_s=0.01)
    assert rec.command["mode"] is CommandMode.VELOCITY
    assert rec.command["q_dot_rad_s"] == [4.0, -0.5]
    assert rec.command["clamped"] == [True, False]
    assert rec.command["q_dot_rad_s"] == rig.head.reports[-1].sent.tolist()


def test_a_non_finite_saccade_goal_is_not_sent() -> None:
    for bad in (np.array([np.nan, 0.0]), np.array([0.0, np.inf])):
        rig = make_loop(controller=FixedController(np.zeros(2), goal=bad, error=1.0))
        warmed(rig)
        rec = rig.step(NEAR, age_s=0.01)
        assert rec.state is State.SACCADE
        assert rig.head.commands() == []


def test_a_non_finite_velocity_is_never_sent() -> None:
    rig = make_loop(controller=FixedController(np.array([np.nan, 0.1])))
    warmed(rig)
    for _ in range(5):
        rig.step(NEAR, age_s=0.01)
    assert rig.behaviour.state is State.PURSUIT
    for _kind, values in rig.head.received:
        assert np.all(np.isfinite(values)), values


def test_pursuit_is_not_sent_on_a_failed_read() -> None:
    rig = pursuing()
    n = len(rig.head.commands())
    rig.head.fail_reads = 1
    rec = rig.step(NEAR)
    assert rec.state is State.PURSUIT
    assert len(rig.head.commands()) == n


def test_hold_and_home_are_sent_even_on_a_failed_read() -> None:
    cfg = behaviour_config(lost_after_s=0.05, coast_s=0.0, lost_timeout_s=0.0)
    home = np.array([0.3, -0.1])
    rig = pursuing(behaviour_cfg=cfg, settings=loop_settings(home_rad=home))
    for _ in range(5):
        rec = rig.step()
    assert rec.state is State.LOST
    rig.head.fail_reads = 1
    rec = rig.step()
    assert rec.state is State.IDLE
    kind, values = rig.head.received[-1]
    assert kind == "position"
    np.testing.assert_array_equal(values, home)
    assert rec.command["mode"] is CommandMode.POSITION
    # Going home forgets the target.
    assert not rig.loop.kf.initialized
    assert rig.step().estimate is None


def test_the_lost_sequence_coasts_holds_then_homes() -> None:
    cfg = behaviour_config(lost_after_s=0.05, coast_s=0.1, lost_timeout_s=0.2)
    rig = pursuing(behaviour_cfg=cfg)
    actions: list[tuple[str, str]] = []
    for _ in range(60):
        rec = rig.step()
        actions.append((rec.state.value, rec.action.value))
    names = [a for _s, a in actions]
    first = {a: names.index(a) for a in ("coast", "hold", "home")}
    assert first["coast"] < first["hold"] < first["home"]
    assert names.count("home") == 1
    assert actions[first["home"]][0] == "IDLE"
    # HOLD is a zero velocity.
    hold_cmds = [v for k, v in rig.head.received if k == "velocity" and not np.any(v)]
    assert hold_cmds


def test_the_search_sweeps_around_where_the_target_was_lost() -> None:
    amp, rate = 0.06, 0.3
    cfg = behaviour_config(
        lost_after_s=0.05, coast_s=0.0, lost_timeout_s=0.0, lost_action=LostAction.SEARCH
    )
    rig = pursuing(
        behaviour_cfg=cfg,
        settings=loop_settings(search_rate_rad_s=rate, search_amplitude_rad=amp),
    )
    for _ in range(6):
        rec = rig.step()
    assert rec.state is State.LOST
    start = None
    pans: list[float] = []
    for _ in range(150):  # 1.5 s: almost two full sweeps of 4A / rate = 0.8 s
        rec = rig.step()
        if rec.action.value == "search":
            if start is None:
                start = float(rig.head.q[0])
            pans.append(float(rig.head.q[0]) - start)
            v = rec.command["q_dot_rad_s"]
            assert abs(v[0]) == pytest.approx(rate) and v[1] == 0.0
    assert start is not None and len(pans) > 100
    slack = rate * PERIOD_S * 1.5
    assert max(pans) <= amp + slack and min(pans) >= -amp - slack
    assert max(pans) >= amp - slack and min(pans) <= -amp + slack


def test_the_estimate_is_predicted_to_the_command_time() -> None:
    rig = make_loop(settings=loop_settings(command_lead_s=0.004))
    warmed(rig)
    rec = rig.step(NEAR, age_s=0.0)
    assert rec.estimate is not None
    assert rec.estimate.t_s == pytest.approx(rec.t_s + 0.004)
    assert rec.frame_t_s == pytest.approx(rec.t_s)
    np.testing.assert_allclose(rec.observation_px, 400.0 * NEAR + np.array([319.5, 239.5]))


def test_closed_loop_pursuit_centres_a_moving_target() -> None:
    """The whole core on a fake plant: a target crossing at 0.3 rad/s ends up centred."""
    rig = make_loop(head_kwargs={"max_velocity_rad_s": 6.0})
    warmed(rig)
    omega0, omega_dot = np.array([0.25, 0.05]), np.array([0.3, -0.1])
    t_start = rig.clock.now_s()
    latency = 0.015
    for k in range(200):
        if k % 2 == 0:  # a 50 fps camera on a 100 Hz loop
            t_exp = rig.clock.now_s() + PERIOD_S - latency
            q_exp = rig.loop.history.held(t_exp)
            x = project(omega0 + omega_dot * (t_exp - t_start), q_exp)
            rec = rig.step(x, age_s=latency)
        else:
            rec = rig.step()
    assert rig.loop.behaviour.saccade_count >= 1
    assert rec.state is State.PURSUIT
    omega_now = omega0 + omega_dot * (rig.clock.now_s() - t_start)
    err = project(omega_now, rig.head.q)
    assert np.linalg.norm(err) < 2e-3
    assert math.isfinite(float(np.linalg.norm(err)))


# -- the saccade's landing correction ------------------------------------------------------

TICK_RAD = 2.0 * math.pi / 4096


def _landing_offsets(readings: list[tuple[float, float]], goal: float = 0.5) -> Arr | None:
    """Feed one axis's (position, velocity) readings, a period apart, to a landing
    correction; the offset it asks for (None if it never asks)."""
    from foveate.daemon.core.loop import _Landing

    s = loop_settings()
    lnd = _Landing(np.array([goal]))
    out = None
    for k, (q, v) in enumerate(readings):
        if lnd.update(k * PERIOD_S, np.array([q]), np.array([v]), s):
            assert out is None, "asked twice for the same axis"
            out = lnd.offset_rad.copy()
    return out


def test_landing_aims_past_the_goal_by_the_predicted_shortfall_bounded() -> None:
    s = loop_settings()
    goal = 0.5
    # Slowing from 0.2 to 0.1 rad/s in a period: stops v²/2a further on; 5 ticks short
    # now, so the shortfall is 5 ticks less that travel.
    v0, v1 = 0.2, 0.1
    decel = (v0 - v1) / PERIOD_S
    travel = v1 * v1 / (2 * decel)
    q1 = goal - 5 * TICK_RAD
    off = _landing_offsets([(q1 - 0.002, v0), (q1, v1)], goal)
    assert off is not None
    assert off[0] == pytest.approx(min(5 * TICK_RAD - travel, s.landing_max_rad))
    assert 0.0 < off[0] <= s.landing_max_rad
    # Stopped seven ticks short: the correction is clamped to its bound, never more.
    far = goal - 7 * TICK_RAD
    off = _landing_offsets([(far, 0.0), (far, 0.0)], goal)
    assert off is not None and off[0] == pytest.approx(s.landing_max_rad)
    # The same from the other side: the offset has the other sign.
    off = _landing_offsets([(goal + 3 * TICK_RAD, 0.0)] * 2, goal)
    assert off is not None and off[0] == pytest.approx(-3 * TICK_RAD)


def test_landing_leaves_a_head_that_lands_moves_fast_or_is_past_the_goal_alone() -> None:
    goal = 0.5
    assert _landing_offsets([(goal, 0.0)] * 5, goal) is None  # landed (the ideal follower)
    stuck = [(goal - 20 * TICK_RAD, 0.0)] * 3
    assert _landing_offsets(stuck, goal) is None  # far off: not a landing, left to pursuit
    fast = [(goal - 3 * TICK_RAD, 1.0), (goal - 2 * TICK_RAD, 1.0)]
    assert _landing_offsets(fast, goal) is None  # still moving: no stopping point yet
    past = [(goal + 3 * TICK_RAD, 0.05), (goal + 3.5 * TICK_RAD, 0.04)]
    assert _landing_offsets(past, goal) is None  # overshooting: never pushed further
    coasting = [(goal - 3 * TICK_RAD, 0.1), (goal - 2.9 * TICK_RAD, 0.1)]
    assert _landing_offsets(coasting, goal) is None  # not slowing: no prediction


def test_the_loop_thread_asks_for_a_short_slice_on_the_real_clock() -> None:
    import threading

    from foveate.drivers import scheduling

    probe: list[float | None] = []

    def kernel_keeps_slices() -> None:
        probe.append(scheduling.set_thread_slice_us(200).slice_us or None)

    t = threading.Thread(target=kernel_keeps_slices)
    t.start()
    t.join()
    if probe[0] is None:
        pytest.skip("this kernel keeps no slice for normal threads (Linux < 6.12)")

    def held_after_run(simulated: bool) -> tuple[float, float | None]:
        rig = make_loop(settings=loop_settings(sched_slice_us=150.0))
        rig.clock.simulated = simulated  # type: ignore[misc]
        out: list[tuple[float, float | None]] = []

        def run() -> None:
            rig.loop.run(lambda: rig.loop.stats.ticks >= 3)
            out.append((rig.loop.stats.sched_slice_us, scheduling.thread_slice_us()))

        th = threading.Thread(target=run)
        th.start()
        th.join(10)
        return out[0]

    assert held_after_run(False) == (150.0, 150.0)
    stats_slice, held = held_after_run(True)  # simulated time: the thread is left as it is
    assert stats_slice == 0.0 and held != 150.0


def test_stiction_goals_are_forgotten_on_pause_and_stop() -> None:
    from foveate.daemon.core.stiction import StictionSettings

    rig = pursuing(settings=loop_settings(stiction=StictionSettings(max_rad=0.009)))
    rig.step(NEAR, age_s=0.01)
    assert rig.loop.stiction._goal is not None  # pursuit remembered what it sent
    rig.loop.paused = True
    rig.step(NEAR, age_s=0.01)  # paused: nothing sent, nothing kept
    assert rig.loop.stiction._goal is None
    rig.loop.paused = False
    rig.step(NEAR, age_s=0.01)
    assert rig.loop.stiction._goal is not None
    rig.loop.stop()
    assert rig.loop.stiction._goal is None


def test_a_ticks_record_and_input_have_every_field() -> None:
    # The tick builds both named tuples from all their fields at once: none may be missing
    # (a field added with a default would be left out of the tuple).
    rig = pursuing()
    seen: list[TickInput] = []
    pursuit = rig.loop.controller.pursuit

    def spy(inp: TickInput) -> Any:
        seen.append(inp)
        return pursuit(inp)

    rig.loop.controller.pursuit = spy  # type: ignore[method-assign]
    rec = rig.step(NEAR)
    assert isinstance(rec, TickRecord) and len(rec) == len(TickRecord._fields)
    assert rec.t_s == rig.loop.clock.now_s() and rec.head is rig.loop._last_state
    assert seen and len(seen[-1]) == len(TickInput._fields)
    assert seen[-1].t_cmd_s == seen[-1].t_s + rig.loop.s.command_lead_s
    assert seen[-1].x_t_s == rig.loop._x_t
