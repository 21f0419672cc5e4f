"""The fixed-rate tracking loop.

Each tick: read the head state into a timestamped history; take the newest detection;
combine it with the head pose *at the frame's exposure time*; update the world-frame
estimate ``Ω̂ = (φ, ψ)`` (egomotion removed by construction); predict it to the time the
command takes effect; let the behaviour pick an action and the controller compute it;
clamp (the head does) and write. Stale frames never drive motion; a fault stops the head
before anything else happens.

Timing: absolute deadlines ``t0 + k / rate`` on the loop's clock (real or simulated);
an overrun is counted and the loop skips to the next deadline in the future, never
bursting catch-up ticks. On the real clock a fresh detection may bring the next tick
forward (``loop.wake_on_detection``, :mod:`foveate.daemon.core.tick_wait`). Garbage
collection is frozen after start-up and run only in slack time.
"""

from __future__ import annotations

import enum
import gc
import logging
import math
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from foveate.control.estimators import ConstantVelocityKalman, Estimate
from foveate.control.kinematics import Kinematics
from foveate.control.mount import RangeSource, SizeRange
from foveate.control.pose_history import PoseHistory
from foveate.control.types import FloatArray
from foveate.daemon.core.behaviour import (
    A_COAST,
    A_HOLD,
    A_HOME,
    A_NONE,
    A_PURSUIT,
    A_SACCADE,
    A_SEARCH,
    FAULT,
    SACCADE,
    Action,
    Behaviour,
    Event,
    State,
)
from foveate.daemon.core.controllers import Controller, TickInput
from foveate.daemon.core.perception import FrameResult, Perception
from foveate.daemon.core.stiction import StictionCompensation, StictionSettings
from foveate.daemon.core.tick_wait import TickWait
from foveate.drivers.interfaces import BusErrorKind, Clock, CommandReport, Head, HeadState
from foveate.drivers.scheduling import (
    SliceOutcome,
    set_thread_slice_us,
    set_thread_timer_slack_ns,
)

log = logging.getLogger(__name__)


class CommandMode(enum.StrEnum):
    """The kind of the last command written to the head (the status's ``command.mode``)."""

    NONE = "none"  # nothing sent yet
    POSITION = "position"  # a saccade or home goal
    VELOCITY = "velocity"  # pursuit, coast, hold or search
    STOP = "stop"  # stopped by a fault


#: Members the tick compares with, as globals (see the note in daemon/core/behaviour.py).
_VELOCITY = CommandMode.VELOCITY
_HOLD_OR_HOME = (A_HOLD, A_HOME)
#: A named tuple made from all its fields at once (``tuple.__new__(cls, values)``).
_new_tuple = tuple.__new__

#: A bus silence at least this long may hide a servo's power cycle: the daemon then
#: reads the servos' Torque Enable and Bus Watchdog back (seconds; a lost reply or two
#: is shorter, a servo's boot is longer).
SILENCE_CHECK_S = 0.1

#: The FAULT reason of a servo alert (the daemon then names the servo and the error).
ALERT_REASON = "servo hardware error (alert)"


class FaultCause(enum.StrEnum):
    """Why the loop entered FAULT (its :attr:`TrackingLoop.fault_kind`)."""

    ALERT = "alert"  # a servo reports a latched hardware error
    PORT_GONE = "port_gone"  # the bus adapter vanished
    READ_FAILURES = "read_failures"  # consecutive failed bus reads
    WRITE_FAILED = "write_failed"  # a command could not be written
    INTERNAL = "internal"  # a tick raised


def _position_command(rep: CommandReport) -> dict[str, Any]:
    """The status's ``command`` for a position goal as the head sent it."""
    return {"mode": CommandMode.POSITION, "q_rad": rep.sent.tolist(), "clamped": list(rep.clamped)}


class _Landing:
    """One saccade's landing correction: each axis gets at most one goal aimed past the
    saccade's goal by the shortfall friction will leave it with (see :meth:`offset`)."""

    def __init__(self, goal_rad: FloatArray) -> None:
        self.goal_rad = np.asarray(goal_rad, dtype=float)
        self.offset_rad = np.zeros_like(self.goal_rad)
        self.done = [False] * len(self.goal_rad)
        self._v_prev: FloatArray | None = None
        self._t_prev = 0.0

    def update(self, t_s: float, q: FloatArray, q_dot: FloatArray, s: LoopSettings) -> bool:
        """Feed one fresh reading; True when :attr:`offset_rad` changed (send it)."""
        v_prev, dt = self._v_prev, t_s - self._t_prev
        self._v_prev, self._t_prev = np.array(q_dot, dtype=float), t_s
        if v_prev is None or dt <= 0.0:
            return False
        changed = False
        for i, done in enumerate(self.done):
            if done:
                continue
            v = float(q_dot[i])
            e = float(self.goal_rad[i] - q[i])
            if abs(v) >= s.landing_slow_rad_s or abs(e) > 2.0 * s.landing_max_rad:
                continue
            if v * e < 0.0:  # moving away from the goal: past it already, leave it
                self.done[i] = True
                continue
            decel = (abs(float(v_prev[i])) - abs(v)) / dt
            if v != 0.0 and decel <= 0.0:
                continue  # not slowing yet: the stopping point is unknown
            travel = 0.0 if v == 0.0 else v * abs(v) / (2.0 * decel)
            shortfall = e - travel
            self.done[i] = True
            if abs(shortfall) < s.landing_min_rad or shortfall * e < 0.0:
                continue  # lands, or would stop past the goal: no correction
            self.offset_rad[i] = max(-s.landing_max_rad, min(s.landing_max_rad, shortfall))
            changed = True
        return changed


@dataclass(frozen=True)
class LoopSettings:
    """The loop's parameters (radians and seconds; built from the config)."""

    rate_hz: float
    stale_s: float
    command_lead_s: float
    x_d: FloatArray  # desired image point, normalized
    home_rad: FloatArray
    meas_sigma_rad: float
    saccade_tolerance_rad: float = 0.004
    # The saccade's landing correction (see docs/controllers.md, "The saccade's landing"):
    # at most this far past the goal, sent once per axis when it is slower than this.
    landing_max_rad: float = 0.006  # four 4096-tick encoder ticks
    landing_slow_rad_s: float = 0.15
    landing_min_rad: float = 0.0008  # about half a tick: nothing to correct below this
    # A pursuit goal kicked past the correction on an axis friction holds short of its
    # last goal (daemon/core/stiction.py; off unless loop.stiction_max_deg is set).
    stiction: StictionSettings = field(default_factory=StictionSettings)
    fault_after_failures: int = 5
    search_rate_rad_s: float = 0.3
    search_amplitude_rad: float = 0.8
    sched_fifo_priority: int = 0
    sched_slice_us: float = 0.0  # 0: the kernel's default
    rearm_after_late_s: float = 0.04  # below half the servos' bus watchdog time
    # A fresh detection brings the next tick forward (daemon/core/tick_wait.py); the
    # config's default is on, a loop built directly ticks on deadlines only.
    wake_on_detection: bool = False


@dataclass
class LoopStats:
    """Counters and recent timings of the loop."""

    ticks: int = 0
    overruns: int = 0
    stale_frames: int = 0
    frames_used: int = 0
    no_pose_frames: int = 0
    bus_read_failures: int = 0
    singular: int = 0
    lateness_s: deque[float] = field(default_factory=lambda: deque(maxlen=2000))
    compute_s: deque[float] = field(default_factory=lambda: deque(maxlen=2000))
    t_start_s: float = 0.0
    sched_slice_us: float = 0.0  # the loop thread's slice as the kernel holds it (0: default)
    brought_forward: int = 0  # ticks a detection brought forward (loop.wake_on_detection)

    def percentile_us(self, which: str, p: float) -> float:
        data = self.lateness_s if which == "lateness" else self.compute_s
        if not data:
            return 0.0
        return float(np.percentile(np.fromiter(data, float), p) * 1e6)


class TickRecord(NamedTuple):
    """What happened on one tick (for the status stream and for benches).

    Immutable, and a named tuple rather than a frozen dataclass: one is made every tick,
    and a frozen dataclass's ``__init__`` costs several times as much. ``command`` is the
    loop's last command as it was sent; the loop replaces that dict, never changes it.
    """

    t_s: float
    state: State
    action: Action
    q: FloatArray
    q_dot: FloatArray
    command: dict[str, Any]
    observation_px: FloatArray | None
    x_norm: FloatArray | None
    frame_t_s: float | None
    estimate: Estimate | None
    head: HeadState | None = None  # the state as read this tick
    frame: FrameResult | None = None  # what perception handed out this tick
    paused: bool = False
    lateness_s: float = 0.0  # how late this tick started after it was due (tick_wait)


class TrackingLoop:
    """See the module docstring. Construct with its parts; call :meth:`run` or :meth:`tick`."""

    def __init__(
        self,
        *,
        head: Head,
        perception: Perception,
        kinematics: Kinematics,
        controller: Controller,
        behaviour: Behaviour,
        estimator: ConstantVelocityKalman,
        clock: Clock,
        settings: LoopSettings,
        on_tick: Callable[[TickRecord], None] | None = None,
        before_tick: Callable[[float], None] | None = None,
        size_range: SizeRange | None = None,
        range_source: RangeSource = RangeSource.NONE,
    ) -> None:
        self.head = head
        self.perception = perception
        self.kin = kinematics
        self.controller = controller
        self.behaviour = behaviour
        self.kf = estimator
        self.clock = clock
        self.s = settings
        self.on_tick = on_tick
        self.before_tick = before_tick
        self.size_range = size_range
        self.range_source = range_source
        self.history = PoseHistory()
        self.stats = LoopStats()
        self.period_s = 1.0 / settings.rate_hz
        self.x_d = np.asarray(settings.x_d, dtype=float)
        self.paused = False
        self._last_state: HeadState | None = None
        self._x: FloatArray | None = None
        self._q_at_x: FloatArray | None = None
        self._q_dot_at_x: FloatArray | None = None
        self._x_dot: FloatArray | None = None
        self._x_t: float | None = None
        self._px: FloatArray | None = None
        self._saccade_goal: FloatArray | None = None
        self._landing: _Landing | None = None
        self.stiction = StictionCompensation(kinematics.n_axes, settings.stiction)
        self._search_t0: float | None = None
        self._last_command: dict[str, Any] = {"mode": CommandMode.NONE}
        self._failures = 0
        self.fault_reason: str | None = None
        self.fault_kind: FaultCause | None = None
        self.last_record: TickRecord | None = None
        self._lateness_s = 0.0
        self._look_t0: float | None = None
        self.bus_recovered = False  # set when reads succeed again after a silence
        self._silent_since_s = 0.0

    # -- one tick ----------------------------------------------------------------------

    def tick(self) -> TickRecord:
        t = self.clock.now_s()
        t_wall0 = time.perf_counter()
        if self.before_tick is not None:
            self.before_tick(t)
        state = self.head.read_state()
        self._last_state = state
        if state.fresh:
            self.history.add(state.t_s, state.positions_rad, state.velocities_rad_s)
            if self._failures >= self.s.fault_after_failures // 2 + 1:
                self._rearm()  # long enough silent for the servos' watchdog to expire
            if self._failures and t - self._silent_since_s >= SILENCE_CHECK_S:
                self.bus_recovered = True  # long enough to have rebooted: checked in slack
            self._failures = 0
        else:
            if not self._failures:
                self._silent_since_s = t
            self._failures += 1
            self.stats.bus_read_failures += 1
        port_gone = not state.fresh and state.error_kind is BusErrorKind.PORT_GONE
        if self.behaviour.state is not FAULT and (
            state.alert or port_gone or self._failures >= self.s.fault_after_failures
        ):
            if state.alert:
                kind, reason = FaultCause.ALERT, ALERT_REASON
            elif port_gone:
                kind, reason = FaultCause.PORT_GONE, f"bus port gone: {state.error}"
            else:
                kind = FaultCause.READ_FAILURES
                reason = f"{self._failures} consecutive bus read failures: {state.error}"
            self._enter_fault(t, reason, kind)

        res = self.perception.take()
        seen = self._ingest(res, t)
        estimate = self._estimate(t)
        # Every field in TickInput's order (t_s, t_cmd_s, ...), built as the tuple it is
        # (the named tuple's own __new__ is a Python call of 13 arguments).
        inp = _new_tuple(
            TickInput,
            (
                t,
                t + self.s.command_lead_s,
                state.positions_rad,
                state.velocities_rad_s,
                estimate,
                self._x,
                self._q_at_x,
                self._x_dot,
                self.x_d,
                self.period_s,
                seen,
                self._q_dot_at_x,
                self._x_t,
            ),
        )
        try:
            error = self.controller.angular_error(inp)
        except ValueError:
            error = None
            self.stats.singular += 1
        at_goal = self._at_goal(state)
        if self._look_t0 is not None:
            self._end_look(t, at_goal)
        action = A_NONE if self.paused else self.behaviour.step(t, seen, error, at_goal)
        if state.fresh or action in _HOLD_OR_HOME:
            self._act(action, inp)
        if action is A_NONE and state.fresh:
            self._land(t, state)
        rec = _new_tuple(  # every field, in TickRecord's order
            TickRecord,
            (
                t,
                self.behaviour.state,
                action,
                state.positions_rad,
                state.velocities_rad_s,
                self._last_command,
                self._px,
                self._x,
                res.t_capture_s if res is not None else None,
                estimate,
                state,
                res,
                self.paused,
                self._lateness_s,
            ),
        )
        self.stats.ticks += 1
        self.stats.compute_s.append(time.perf_counter() - t_wall0)
        self.last_record = rec
        if self.on_tick is not None:
            self.on_tick(rec)
        return rec

    def _ingest(self, res: FrameResult | None, t: float) -> bool:
        if res is None or res.observation is None:
            return False
        obs = res.observation
        if t - obs.t_capture_s > self.s.stale_s:
            self.stats.stale_frames += 1
            return False
        pose = self.history.at(obs.t_capture_s)
        if pose is None:
            self.stats.no_pose_frames += 1
            return False
        q_exp = pose[0]
        x = np.asarray(obs.x_norm, dtype=float)
        if self.size_range is not None:
            self.kin.range_m = self.size_range.update(x, obs.size_px)
        try:
            omega = self.kin.target_angles(x, q_exp)
        except ValueError:
            self.stats.singular += 1
            return False
        if not all(map(math.isfinite, omega.tolist())):
            return False
        if not self.kf.update(omega, obs.t_capture_s, self.s.meas_sigma_rad):
            return False  # rejected as an outlier: not a sighting
        if self._x is not None and self._x_t is not None and obs.t_capture_s > self._x_t:
            # The image rate, smoothed; on the two floats (the same operations as on arrays).
            dt = obs.t_capture_s - self._x_t
            rate = [(a - b) / dt for a, b in zip(x.tolist(), self._x.tolist(), strict=True)]
            if self._x_dot is not None:
                rate = [0.5 * a + 0.5 * b for a, b in zip(self._x_dot.tolist(), rate, strict=True)]
            self._x_dot = np.array(rate)
        self._x, self._q_at_x, self._x_t = x, q_exp, obs.t_capture_s
        self._q_dot_at_x = pose[1]
        self._px = np.asarray(obs.centroid_px, dtype=float)
        self.stats.frames_used += 1
        return True

    def _estimate(self, t: float) -> Estimate | None:
        if not self.kf.initialized or self.kf.t_s is None:
            return None
        return self.kf.predict(t + self.s.command_lead_s)

    def _at_goal(self, state: HeadState) -> bool:
        if self._saccade_goal is None or not state.fresh:
            return False
        err = np.max(np.abs(state.positions_rad - self._saccade_goal))
        slow = np.max(np.abs(state.velocities_rad_s)) < 0.05
        return bool(err < self.s.saccade_tolerance_rad and slow)

    def _act(self, action: Action, inp: TickInput) -> None:
        try:
            if action is not A_PURSUIT:
                self.stiction.reset()  # anything but pursuit on a fresh frame: forget the goals
            if action is A_SACCADE:
                goal = self.controller.saccade(inp)
                if goal is None or not np.all(np.isfinite(goal)):
                    return
                rep = self.head.command_position(goal)
                self._saccade_goal = rep.sent
                self._landing = _Landing(rep.sent)
                self._last_command = _position_command(rep)
            elif action is A_PURSUIT or action is A_COAST:
                self._saccade_goal = None
                v = self.controller.pursuit(inp)
                if action is A_COAST:  # the prediction alone: no kick on top of it
                    self._velocity(v)
                else:
                    rep = self._velocity(self.stiction.adjust(inp.q, inp.q_dot, v))
                    if rep.ok:
                        self.stiction.sent(inp.q, rep.sent)
                    else:
                        self.stiction.reset()  # nothing reached the servos
            elif action is A_HOLD:
                self._saccade_goal = None
                self._velocity(np.zeros(self.kin.n_axes))
            elif action is A_HOME:
                rep = self.head.command_position(self.s.home_rad)
                self._saccade_goal = None
                self.kf.t_s = None  # forget the target
                self._x = self._q_at_x = self._x_dot = self._q_dot_at_x = None
                self._last_command = _position_command(rep)
            elif action is A_SEARCH:
                if self._search_t0 is None:
                    self._search_t0 = inp.t_s
                # Triangle sweep of ±amplitude around the pan where the search started:
                # +A, then -2A, +2A, ... (the sign of a cosine of the right period).
                rate, amp = self.s.search_rate_rad_s, max(self.s.search_amplitude_rad, 1e-6)
                phase = math.pi * (inp.t_s - self._search_t0) * rate / (2.0 * amp)
                v = np.zeros(self.kin.n_axes)
                v[0] = rate * (1.0 if math.cos(phase) >= 0 else -1.0)
                self._velocity(v)
            if action is not A_SEARCH:
                self._search_t0 = None
        except ConnectionError as exc:  # the bus failed while writing
            self._enter_fault(inp.t_s, f"bus write failed: {exc}", FaultCause.WRITE_FAILED)
        except ValueError as exc:  # a singular configuration: hold still
            self.stiction.reset()
            self.stats.singular += 1
            log.debug("control law refused: %s", exc)
            self._velocity(np.zeros(self.kin.n_axes))

    def _land(self, t: float, state: HeadState) -> None:
        """While a saccade runs, aim each slowing axis once past the goal by the shortfall
        friction will leave (bounded, clamped like every command; never in FAULT)."""
        lnd = self._landing
        if (
            lnd is None
            or self.s.landing_max_rad <= 0.0  # the correction switched off
            or self._saccade_goal is None
            or self.behaviour.state is not SACCADE
            or lnd.goal_rad is not self._saccade_goal
        ):
            return
        if not lnd.update(t, state.positions_rad, state.velocities_rad_s, self.s):
            return
        try:
            rep = self.head.command_position(lnd.goal_rad + lnd.offset_rad)
        except ConnectionError as exc:
            self._enter_fault(t, f"bus write failed: {exc}", FaultCause.WRITE_FAILED)
            return
        self._last_command = _position_command(rep)

    def _rearm(self) -> None:
        try:
            self.head.arm()
        except Exception as exc:  # noqa: BLE001 - the next tick's read reports the bus
            log.warning("could not re-arm the head after bus failures: %s", exc)

    def _velocity(self, v: FloatArray) -> CommandReport:
        # Never drive the head with a non-finite command (math on the few axes' floats
        # costs a fraction of numpy's reductions on so small an array).
        values = v.tolist() if type(v) is np.ndarray and v.ndim == 1 else np.ravel(v).tolist()
        if not all(map(math.isfinite, values)):
            self.stats.singular += 1
            v = np.zeros(self.kin.n_axes)
        rep = self.head.command_velocity(v)
        self._last_command = {
            "mode": _VELOCITY,
            "q_dot_rad_s": rep.sent.tolist(),
            "clamped": list(rep.clamped),
        }
        return rep

    # -- the operator's saccade (look_at) ----------------------------------------------

    def look_at(self, goal_rad: FloatArray) -> dict[str, Any]:
        """Pause tracking and send the head to ``goal_rad`` (clamped by the head): the state
        is SACCADE until the head is there (or the settle time passed), then IDLE, paused
        until :attr:`paused` is cleared. Returns the command as sent."""
        rep = self.head.command_position(np.asarray(goal_rad, dtype=float))
        t = self.clock.now_s()
        self.paused = True
        self._saccade_goal = rep.sent
        self._landing = _Landing(rep.sent)
        self.stiction.reset()
        self._look_t0 = t
        self._last_command = _position_command(rep)
        self.behaviour.look(t, "look_at")
        return dict(self._last_command)

    def _end_look(self, t: float, at_goal: bool) -> None:
        if self.behaviour.state is not State.SACCADE or not self.paused:
            self._look_t0 = None  # a fault, a stop or resume took over
            return
        assert self._look_t0 is not None
        if at_goal or t - self._look_t0 >= self.behaviour.cfg.settle_s:
            self._look_t0 = None
            self._saccade_goal = None
            self.behaviour.hold_idle(t, "look_at done: holding until resume")

    # -- faults and stopping -------------------------------------------------------------

    def _enter_fault(self, t: float, reason: str, kind: FaultCause = FaultCause.INTERNAL) -> None:
        # Motion stops first, then the state changes and the event goes out.
        try:
            self.head.stop()
        except Exception as exc:  # noqa: BLE001 - the bus may be gone: try torque off
            log.error("could not stop the head (%s); switching torque off", exc)
            try:
                self.head.torque(False)
            except Exception as exc2:  # noqa: BLE001
                log.error("torque off failed too: %s", exc2)
        self._saccade_goal = None
        self.stiction.reset()
        self._last_command = {"mode": CommandMode.STOP}
        self.fault_reason = reason
        self.fault_kind = kind
        self.behaviour.fault(t, reason)
        log.error("FAULT: %s", reason)

    def clear_fault(self) -> None:
        """Leave FAULT after the cause was dealt with (e.g. a servo rebooted)."""
        self._failures = 0
        self.fault_reason = None
        self.fault_kind = None
        self.controller.reset()
        self.behaviour.reset(self.clock.now_s(), "fault cleared")

    def stop(self, torque_off: bool = False) -> None:
        """Stop the head and enter STOPPED."""
        self.stiction.reset()
        try:
            if torque_off:
                self.head.torque(False)
            else:
                self.head.stop()
        finally:
            self.behaviour.stop(self.clock.now_s())

    # -- running -----------------------------------------------------------------------

    def run(
        self,
        should_stop: Callable[[], bool],
        *,
        duration_s: float | None = None,
        on_slack: Callable[[float], None] | None = None,
    ) -> None:
        """Tick at the configured rate until ``should_stop()`` (or ``duration_s``)."""
        self._set_priority()
        period = self.period_s
        t0 = self.clock.now_s()
        self.stats.t_start_s = t0
        end = None if duration_s is None else t0 + duration_s
        gc.collect()
        gc.freeze()
        gc.disable()
        k = 0
        waiter = TickWait(
            self.clock, self.perception, period_s=period, early=self.s.wake_on_detection
        )
        try:
            self._rearm()  # after the slow start-up, right before the first tick
            t0 = self.clock.now_s()
            self.stats.t_start_s = t0
            while not should_stop():
                deadline = t0 + k * period
                due = waiter.wait(deadline)
                now = self.clock.now_s()
                if end is not None and now >= end:
                    break
                late = now - due
                if due < deadline:
                    self.stats.brought_forward += 1
                self._lateness_s = max(0.0, late)
                self.stats.lateness_s.append(self._lateness_s)
                if late > period:
                    self.stats.overruns += 1
                    k = int(math.floor((now - t0) / period))
                    if late > self.s.rearm_after_late_s:
                        self._rearm()  # the servos' watchdog may have expired meanwhile
                try:
                    self.tick()
                except Exception as exc:  # noqa: BLE001 - never leave the loop moving
                    log.exception("tick failed")
                    if self.behaviour.state is not State.FAULT:
                        self._enter_fault(
                            self.clock.now_s(), f"internal error: {exc!r}", FaultCause.INTERNAL
                        )
                k += 1
                slack = t0 + k * period - self.clock.now_s()
                if slack > 0.002 and gc.get_count()[0] > 700:
                    gc.collect(0)
                if on_slack is not None:
                    on_slack(slack)
        finally:
            gc.enable()
            gc.unfreeze()

    def loop_hz(self) -> float:
        dt = self.clock.now_s() - self.stats.t_start_s
        return self.stats.ticks / dt if dt > 0 else 0.0

    def _set_priority(self) -> None:
        self._set_slice()
        prio = self.s.sched_fifo_priority
        if prio <= 0:
            return
        try:
            os.sched_setscheduler(  # threads it starts (a recorder) run as normal ones
                0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(prio)
            )
            log.info("loop running with SCHED_FIFO priority %d", prio)
        except (PermissionError, OSError, AttributeError) as exc:
            log.warning(
                "loop.sched_fifo_priority = %d not applied (%s): grant CAP_SYS_NICE "
                "(systemd: AmbientCapabilities=CAP_SYS_NICE, LimitRTPRIO=%d) or set it to 0",
                prio,
                exc,
                prio,
            )

    def _set_slice(self) -> None:
        """The latency requests for the thread that runs the loop, on the real clock."""
        if self.clock.simulated:
            return  # simulated time has no deadlines to wake at
        set_thread_timer_slack_ns(1000)  # wake at the deadline, not up to 50 µs after it
        if self.s.sched_slice_us <= 0:
            return
        res = set_thread_slice_us(self.s.sched_slice_us)
        self.stats.sched_slice_us = res.slice_us
        if res.outcome is SliceOutcome.APPLIED:
            log.info("loop thread's scheduler slice: %.0f µs", res.slice_us)
        elif res.outcome is SliceOutcome.IGNORED:
            log.info("loop.sched_slice_us = %g not used: %s", self.s.sched_slice_us, res.detail)
        else:
            log.warning(
                "loop.sched_slice_us = %g not applied (%s): the loop waits up to the "
                "kernel's default slice for the CPU when the machine is busy",
                self.s.sched_slice_us,
                res.detail,
            )


def event_dict(ev: Event) -> dict[str, Any]:
    """An event as a JSON-ready dict."""
    return {
        "t_mono_ns": int(ev.t_s * 1e9),
        "old": ev.old.value,
        "new": ev.new.value,
        "reason": ev.reason,
    }
