"""Fakes shared by the unit tests of the real-time core (``foveate.daemon.core``).

No emulator, no pty, no rendering: a :class:`FakeClock` that moves only when told to, a
:class:`FakeHead` implementing the ``Head`` protocol that records every call in a log
(shared with the behaviour's events, so the order of "stop" and "state change" can be
checked), a :class:`FakeFrameSource` (newest-frame semantics) whose frames carry the
target's normalized image point as their "image", and a :class:`FakeDetector` reading it
back. :func:`make_loop` composes them with the real loop, behaviour, estimator and
perception, and :func:`project` is the first-principles pinhole projection of the Fick
head (``R(Θ) = Rx(-α_t) Ry(-α_p)``, target direction ``Ry(φ) Rx(ψ) e_z``).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from first_principles import direction
from first_principles import fick as head_rotation
from numpy.typing import ArrayLike, NDArray

from foveate.control.estimators import ConstantVelocityKalman
from foveate.control.kinematics import PanTiltKinematics
from foveate.daemon.core.behaviour import Behaviour, BehaviourConfig, Event, LostAction
from foveate.daemon.core.controllers import Controller, ExactController
from foveate.daemon.core.loop import LoopSettings, TrackingLoop
from foveate.daemon.core.perception import Perception
from foveate.drivers.interfaces import CommandReport, Frame, HeadState, Observation

Arr = NDArray[np.float64]

FOCAL_PX = 400.0
CENTRE_PX = np.array([319.5, 239.5])

# --- first principles -----------------------------------------------------------------


def world_angles(X: ArrayLike) -> Arr:
    """Eq. 47 world angles of a world direction."""
    p = np.asarray(X, dtype=float)
    return np.array([math.atan2(p[0], p[2]), math.atan(-p[1] / math.hypot(p[0], p[2]))])


def project(omega: ArrayLike, theta: ArrayLike) -> Arr:
    """Pinhole image (normalized) of a target at ``omega`` seen from pose ``theta``."""
    c = head_rotation(theta) @ direction(omega)
    if c[2] <= 0:
        return np.array([np.nan, np.nan])
    return np.array([c[0] / c[2], c[1] / c[2]])


def back_project(x: ArrayLike, theta: ArrayLike) -> Arr:
    """World angles of the target seen at normalized ``x`` from pose ``theta``."""
    xx = np.asarray(x, dtype=float)
    ray = np.array([xx[0], xx[1], 1.0])
    return world_angles(head_rotation(theta).T @ ray)


# --- clock ----------------------------------------------------------------------------


class FakeClock:
    """Simulated time: moves only through :meth:`advance` and :meth:`sleep_until`.

    Every ``sleep_until`` deadline is recorded, so a test can check the loop's schedule.
    """

    simulated = True

    def __init__(self, start_s: float = 100.0) -> None:
        self.t_s = float(start_s)
        self.sleeps: list[float] = []

    def now_s(self) -> float:
        return self.t_s

    def sleep_until(self, t_s: float) -> None:
        self.sleeps.append(t_s)
        if t_s > self.t_s:
            self.t_s = t_s

    def advance(self, dt_s: float) -> float:
        assert dt_s >= 0
        self.t_s += dt_s
        return self.t_s


# --- head -----------------------------------------------------------------------------


class FakeHead:
    """A head of ``n_axes`` joints implementing the ``Head`` protocol.

    Velocity commands are integrated on the clock; a position command puts the head at
    the (clamped) goal on the next read (``instant_saccade``) or leaves it where it is.
    Commands are clamped to ``±max_velocity_rad_s`` and to ``[lo, hi]``, and the report
    says what was sent. Every call goes to ``log`` as ``(name, payload)``; the raw values
    the loop passed are in ``received``.

    Failure injection: ``fail_reads`` (the next reads are not fresh), ``alert``,
    ``command_error`` (raised by the next command), ``stop_error`` (raised by ``stop``),
    ``read_cost_s`` (a read that takes this long on the clock, keyed by read index).
    ``motion``, if set, overrides the integration: ``t -> (q, q_dot)``.
    """

    def __init__(
        self,
        clock: FakeClock,
        *,
        n_axes: int = 2,
        q0: ArrayLike | None = None,
        max_velocity_rad_s: float = 4.0,
        limits_rad: tuple[float, float] = (-2.5, 2.5),
        instant_saccade: bool = True,
        log: list[tuple[str, Any]] | None = None,
    ) -> None:
        self.clock = clock
        self._n = n_axes
        self.q = np.zeros(n_axes) if q0 is None else np.array(q0, dtype=float)
        self.v = np.zeros(n_axes)
        self.t_s = clock.now_s()
        self.max_velocity_rad_s = max_velocity_rad_s
        self.lo, self.hi = limits_rad
        self.instant_saccade = instant_saccade
        self.goal: Arr | None = None
        self.log: list[tuple[str, Any]] = [] if log is None else log
        self.received: list[tuple[str, Arr]] = []
        self.reports: list[CommandReport] = []
        self.reads = 0
        self.fail_reads = 0
        self.alert = False
        self.command_error: Exception | None = None
        self.stop_error: Exception | None = None
        self.read_cost_s: dict[int, float] = {}
        self.motion: Callable[[float], tuple[Arr, Arr]] | None = None

    @property
    def n_axes(self) -> int:
        return self._n

    # -- the plant ---------------------------------------------------------------------

    def _advance(self) -> None:
        t = self.clock.now_s()
        if self.motion is not None:
            self.q, self.v = self.motion(t)
        else:
            if self.goal is not None and self.instant_saccade:
                self.q, self.v, self.goal = self.goal.copy(), np.zeros(self._n), None
            self.q = np.clip(self.q + self.v * (t - self.t_s), self.lo, self.hi)
        self.t_s = t

    def read_state(self) -> HeadState:
        index = self.reads
        self.reads += 1
        self.log.append(("read_state", index))
        if index in self.read_cost_s:
            self.clock.advance(self.read_cost_s[index])
        if self.fail_reads > 0:
            self.fail_reads -= 1
            return HeadState(self.q.copy(), self.v.copy(), self.t_s, fresh=False, error="timeout")
        self._advance()
        return HeadState(self.q.copy(), self.v.copy(), self.t_s, fresh=True, alert=self.alert)

    # -- commands ----------------------------------------------------------------------

    def _maybe_fail(self) -> None:
        if self.command_error is not None:
            exc, self.command_error = self.command_error, None
            raise exc

    def command_velocity(self, velocities_rad_s: Arr) -> CommandReport:
        raw = np.array(velocities_rad_s, dtype=float)
        self.log.append(("command_velocity", raw))
        self.received.append(("velocity", raw))
        self._maybe_fail()
        self._advance()
        m = self.max_velocity_rad_s
        sent = np.clip(raw, -m, m)
        self.v, self.goal = sent.copy(), None
        return self._report(sent, raw)

    def command_position(
        self, positions_rad: Arr, max_velocity_rad_s: float | None = None
    ) -> CommandReport:
        raw = np.array(positions_rad, dtype=float)
        self.log.append(("command_position", raw))
        self.received.append(("position", raw))
        self._maybe_fail()
        self._advance()
        sent = np.clip(raw, self.lo, self.hi)
        self.goal, self.v = sent.copy(), np.zeros(self._n)
        return self._report(sent, raw)

    def _report(self, sent: Arr, raw: Arr) -> CommandReport:
        rep = CommandReport(sent.copy(), tuple(bool(b) for b in sent != raw), ok=True)
        self.reports.append(rep)
        return rep

    def arm(self) -> None:
        self.log.append(("arm", None))

    def stop(self) -> None:
        self.log.append(("stop", None))
        if self.stop_error is not None:
            raise self.stop_error
        self._advance()
        self.v, self.goal = np.zeros(self._n), None

    def wait_stopped(self, timeout_s: float = 0.3) -> bool:
        return bool(np.all(self.v == 0))

    def torque(self, enabled: bool) -> None:
        self.log.append(("torque", enabled))

    def close(self) -> None:
        self.log.append(("close", None))

    # -- for assertions ----------------------------------------------------------------

    def calls(self, *names: str) -> list[tuple[str, Any]]:
        return [c for c in self.log if c[0] in names]

    def commands(self) -> list[tuple[str, Any]]:
        return self.calls("command_velocity", "command_position")


# --- camera and detector --------------------------------------------------------------

NO_TARGET = np.empty(0)


def frame_of(x_norm: ArrayLike | None, t_capture_s: float, seq: int) -> Frame:
    """A frame whose "image" is the target's normalized image point (empty: no target)."""
    image = NO_TARGET if x_norm is None else np.array(x_norm, dtype=float)
    return Frame(image=image, t_capture_s=t_capture_s, seq=seq)


class FakeFrameSource:
    """A ``FrameSource`` that keeps only the newest pushed frame (thread-safe)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._frame: Frame | None = None
        self.started = 0
        self.closed = 0
        self._dropped = 0
        self.polls: list[float] = []
        self._served: dict[int, int] = {}  # seq -> index of the poll that returned it
        self.error: Exception | None = None

    def push(self, frame: Frame) -> None:
        with self._cond:
            if self._frame is not None:
                self._dropped += 1
            self._frame = frame
            self._cond.notify_all()

    def start(self) -> None:
        self.started += 1

    def latest(self, timeout_s: float = 0.0) -> Frame | None:
        with self._cond:
            self.polls.append(timeout_s)
            self._cond.notify_all()
            if self.error is not None:
                raise self.error
            if self._frame is None and timeout_s > 0:
                self._cond.wait(timeout_s)
            frame, self._frame = self._frame, None
            if frame is not None:
                self._served[frame.seq] = len(self.polls)
            return frame

    def wait_polls(self, n: int, timeout_s: float = 5.0) -> bool:
        """Wait until the reader has polled at least ``n`` times."""
        with self._cond:
            return self._cond.wait_for(lambda: len(self.polls) >= n, timeout_s)

    def wait_consumed(self, seq: int, timeout_s: float = 5.0) -> bool:
        """Wait until frame ``seq`` was returned and the reader came back for another
        (so a threaded reader has finished with it)."""
        with self._cond:
            return self._cond.wait_for(
                lambda: seq in self._served and len(self.polls) > self._served[seq], timeout_s
            )

    def close(self) -> None:
        self.closed += 1
        with self._cond:
            self._cond.notify_all()

    @property
    def dropped(self) -> int:
        return self._dropped


class FakeDetector:
    """Reads the target back from a :func:`frame_of` frame; optionally raises."""

    def __init__(self) -> None:
        self.seen: list[int] = []
        self.fail_on: set[int] = set()
        self.detected = threading.Event()

    def detect(self, frame: Frame) -> Observation | None:
        self.seen.append(frame.seq)
        try:
            if frame.seq in self.fail_on:
                raise RuntimeError(f"detector broke on frame {frame.seq}")
            if frame.image.size == 0:
                return None
            x = np.array(frame.image, dtype=float)
            return Observation(
                centroid_px=FOCAL_PX * x + CENTRE_PX,
                x_norm=x,
                size_px=12.0,
                confidence=1.0,
                t_capture_s=frame.t_capture_s,
                seq=frame.seq,
            )
        finally:
            self.detected.set()


# --- a composed loop ------------------------------------------------------------------

RATE_HZ = 100.0
PERIOD_S = 1.0 / RATE_HZ


def behaviour_config(**overrides: Any) -> BehaviourConfig:
    values: dict[str, Any] = {
        "saccade_threshold_rad": 0.07,
        "hysteresis_rad": 0.026,
        "inhibit_s": 0.12,
        "settle_s": 0.25,
        "lost_after_s": 0.15,
        "coast_s": 0.3,
        "lost_timeout_s": 2.0,
        "lost_action": LostAction.HOME,
        "saccades": True,
    }
    values.update(overrides)
    return BehaviourConfig(**values)


def loop_settings(**overrides: Any) -> LoopSettings:
    values: dict[str, Any] = {
        "rate_hz": RATE_HZ,
        "stale_s": 0.05,
        "command_lead_s": 0.002,
        "x_d": np.zeros(2),
        "home_rad": np.array([0.3, -0.1]),
        "meas_sigma_rad": 1.25e-3,
        "fault_after_failures": 5,
    }
    values.update(overrides)
    return LoopSettings(**values)


@dataclass
class LoopRig:
    """The real loop on fakes; ``log`` holds head calls and ``("event", Event)`` entries."""

    clock: FakeClock
    head: FakeHead
    source: FakeFrameSource
    detector: FakeDetector
    perception: Perception
    behaviour: Behaviour
    loop: TrackingLoop
    log: list[tuple[str, Any]]
    events: list[Event] = field(default_factory=list)
    seq: int = 0

    def show(self, x_norm: ArrayLike | None, age_s: float = 0.0) -> None:
        """Push a frame exposed ``age_s`` before now with the target at ``x_norm``."""
        self.seq += 1
        self.source.push(frame_of(x_norm, self.clock.now_s() - age_s, self.seq))

    def step(self, x_norm: ArrayLike | None = None, age_s: float = 0.0) -> Any:
        """Advance one period, optionally show a frame, tick."""
        self.clock.advance(PERIOD_S)
        if x_norm is not None:
            self.show(x_norm, age_s)
        return self.loop.tick()


def make_loop(
    *,
    controller: Controller | None = None,
    behaviour_cfg: BehaviourConfig | None = None,
    settings: LoopSettings | None = None,
    head_kwargs: dict[str, Any] | None = None,
    start_s: float = 100.0,
) -> LoopRig:
    """The real TrackingLoop, Behaviour, Kalman filter and (unthreaded) Perception on
    a fake clock, head, camera and detector (pan-tilt kinematics)."""
    clock = FakeClock(start_s)
    log: list[tuple[str, Any]] = []
    head = FakeHead(clock, log=log, **(head_kwargs or {}))
    source = FakeFrameSource()
    detector = FakeDetector()
    perception = Perception(source, detector, threaded=False)
    perception.start()
    kin = PanTiltKinematics()
    events: list[Event] = []

    def on_event(ev: Event) -> None:
        events.append(ev)
        log.append(("event", ev))

    behaviour = Behaviour(behaviour_cfg or behaviour_config(), on_event=on_event)
    loop = TrackingLoop(
        head=head,
        perception=perception,
        kinematics=kin,
        controller=controller or ExactController(kin, position_gain=20.0),
        behaviour=behaviour,
        estimator=ConstantVelocityKalman(accel_psd=20.0, meas_sigma_rad=1.25e-3),
        clock=clock,
        settings=settings or loop_settings(),
    )
    return LoopRig(clock, head, source, detector, perception, behaviour, loop, log, events)
