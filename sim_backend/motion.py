"""Closed-form motion profiles for the emulated servo (the firmware's profile generator).

Everything here is pure: a *trajectory* is a chain of constant-acceleration segments that
can be evaluated exactly at any time, so the servo model advances lazily to
``clock.now_s()`` without stepping (a simulated jump of 10 s is exact and costs as much as
a jump of 1 ms). Units are SI at the output shaft: rad, rad/s, rad/s².

Physics and semantics decisions (the ROBOTIS X-series e-manual, "Profile Velocity(112)"):

* **Profile types.** Moving Status bits 4-5 report the profile type: ``0`` step (Profile
  Velocity = 0: "profile not used"), ``1`` rectangular (Profile Acceleration = 0),
  ``2`` triangular, ``3`` trapezoidal (:class:`ProfileType`). A triangular profile is
  chosen when the peak velocity the distance allows, ``V_tri``, does not exceed the
  profile velocity; otherwise the motion cruises at the profile velocity (trapezoid).
* **Infinite values are finite here.** The e-manual reads 0 as "infinite" velocity or
  acceleration. A physical shaft cannot do that, and the renderer needs a continuous angle
  with bounded acceleration, so "infinite acceleration" is the motor's own acceleration
  (the servo passes a large constant, see ``servo.STEP_ACCELERATION_RAD_S2``) and
  "infinite velocity" is the Velocity Limit. The profile is therefore a fast trapezoid in
  those cases, but the reported profile type follows the register values.
* **Velocity override.** A new goal during a motion is planned from the *current*
  position and velocity: the velocity stays continuous. If the shaft moves away from the
  new goal, or is too fast to stop before it, the plan first brakes to rest (at the
  profile acceleration) and then moves from rest. If a position bound is given (Position
  Control Mode limits), the braking is made harder where needed so that the bound is
  never crossed.
* **Jerk.** The firmware adds jerk limiting (its note: "actual travel time could be longer
  than t3"); this model has none: the acceleration is piecewise constant and the travel
  time is the analytic t3.
* **Time-based profile** (Drive Mode bit 2): Profile Velocity is the total time t3 and
  Profile Acceleration the acceleration time t1 (both ms); t1 is limited to t3/2 (a
  triangle). From an initial velocity ``v0`` the plan accelerates linearly from ``v0`` to
  the cruise velocity in t1, cruises, and decelerates to rest in t1, arriving at exactly
  t3; if that cruise velocity would exceed the velocity limit, t3 is stretched.
* **Velocity Control Mode** ramps the velocity to the goal at the profile acceleration
  (or the motor's acceleration when it is 0) and keeps it; Profile Velocity is not used.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

from foveate.control.errors import FoveateError

logger = logging.getLogger(__name__)

__all__ = [
    "MotionError",
    "ProfileType",
    "Segment",
    "State",
    "Trajectory",
    "first_order_crossing_s",
    "first_order_value",
    "hold",
    "plan_position",
    "plan_time_based",
    "plan_velocity",
]

_EPS = 1e-12


class MotionError(FoveateError, ValueError):
    """Invalid profile parameters (negative or non-finite limits)."""


class ProfileType(enum.IntEnum):
    """Profile type as reported in Moving Status bits 4-5."""

    STEP = 0
    RECTANGULAR = 1
    TRIANGULAR = 2
    TRAPEZOIDAL = 3


# The frozen dataclasses below are built on every request of the emulator: their
# ``__init__`` fills the instance dictionary at once (the generated one of a frozen
# dataclass calls ``object.__setattr__`` per field, three times slower); equality, hash,
# repr and immutability are the dataclass's.


@dataclass(frozen=True)
class State:
    """Kinematic state at one instant."""

    position_rad: float
    velocity_rad_s: float
    acceleration_rad_s2: float

    def __init__(
        self, position_rad: float, velocity_rad_s: float, acceleration_rad_s2: float
    ) -> None:
        self.__dict__.update(
            position_rad=position_rad,
            velocity_rad_s=velocity_rad_s,
            acceleration_rad_s2=acceleration_rad_s2,
        )


@dataclass(frozen=True)
class Segment:
    """Constant acceleration from ``t0_s`` for ``duration_s`` (may be ``math.inf``)."""

    t0_s: float
    p0_rad: float
    v0_rad_s: float
    a_rad_s2: float
    duration_s: float

    def __init__(
        self, t0_s: float, p0_rad: float, v0_rad_s: float, a_rad_s2: float, duration_s: float
    ) -> None:
        self.__dict__.update(
            t0_s=t0_s,
            p0_rad=p0_rad,
            v0_rad_s=v0_rad_s,
            a_rad_s2=a_rad_s2,
            duration_s=duration_s,
            t1_s=t0_s + duration_s,  # the end time (not a field: computed once here)
        )

    if TYPE_CHECKING:
        t1_s: float  # the end time ``t0_s + duration_s``, set by ``__init__``

    def state_at(self, t_s: float) -> State:
        """State at ``t_s`` (clamped to the segment start)."""
        tau = max(0.0, t_s - self.t0_s)
        if math.isfinite(self.duration_s):
            tau = min(tau, self.duration_s)
        p = self.p0_rad + self.v0_rad_s * tau + 0.5 * self.a_rad_s2 * tau * tau
        v = self.v0_rad_s + self.a_rad_s2 * tau
        return State(p, v, self.a_rad_s2)


@dataclass(frozen=True)
class Trajectory:
    """A chain of segments; the last one lasts forever.

    ``end_s`` is when the profile is complete (the goal position or goal velocity is
    reached); ``goal_rad`` is the final position for position profiles (``None`` for a
    velocity ramp, where the position keeps changing).
    """

    segments: tuple[Segment, ...]
    profile_type: ProfileType
    end_s: float
    goal_rad: float | None

    def __init__(
        self,
        segments: tuple[Segment, ...],
        profile_type: ProfileType,
        end_s: float,
        goal_rad: float | None,
    ) -> None:
        self.__dict__.update(
            segments=segments, profile_type=profile_type, end_s=end_s, goal_rad=goal_rad
        )

    def _segment_at(self, t_s: float) -> Segment:
        for seg in self.segments:
            if t_s < seg.t1_s:
                return seg
        return self.segments[-1]

    def state_at(self, t_s: float) -> State:
        """State at ``t_s``; after ``end_s`` of a position profile, exactly the goal at rest."""
        if self.goal_rad is not None and t_s >= self.end_s:
            return State(self.goal_rad, 0.0, 0.0)
        return self._segment_at(t_s).state_at(t_s)

    def ongoing(self, t_s: float) -> bool:
        """True while the profile has not reached its end."""
        return t_s < self.end_s

    def position_range(self) -> tuple[float, float]:
        """Smallest and largest position the trajectory ever reaches (position profiles)."""
        lo = hi = self.segments[0].p0_rad
        for seg in self.segments:
            if not math.isfinite(seg.duration_s):
                if seg.v0_rad_s != 0.0 or seg.a_rad_s2 != 0.0:
                    return (-math.inf, math.inf)
                candidates = [seg.p0_rad]
            else:
                candidates = [seg.p0_rad, seg.state_at(seg.t1_s).position_rad]
                if seg.a_rad_s2 != 0.0:
                    tau = -seg.v0_rad_s / seg.a_rad_s2
                    if 0.0 < tau < seg.duration_s:
                        candidates.append(seg.state_at(seg.t0_s + tau).position_rad)
            lo = min(lo, *candidates)
            hi = max(hi, *candidates)
        return lo, hi

    def pieces(self, t_a_s: float, t_b_s: float) -> Iterator[tuple[float, float, Segment]]:
        """The segments that overlap ``[t_a_s, t_b_s]``, as ``(start, end, segment)``."""
        for seg in self.segments:
            lo = max(t_a_s, seg.t0_s)
            hi = min(t_b_s, seg.t1_s)
            if hi > lo:
                yield lo, hi, seg
        first = self.segments[0]
        if t_a_s < first.t0_s:
            # Before the plan started (never expected): treat as the first segment's start.
            yield t_a_s, min(t_b_s, first.t0_s), Segment(t_a_s, first.p0_rad, 0.0, 0.0, 0.0)


def _check_limit(name: str, value: float) -> None:
    if not math.isfinite(value) or value <= 0.0:
        raise MotionError(f"{name} must be finite and > 0, got {value!r}")


def hold(t0_s: float, position_rad: float) -> Trajectory:
    """Stay at rest at ``position_rad``."""
    seg = Segment(t0_s, position_rad, 0.0, 0.0, math.inf)
    return Trajectory((seg,), ProfileType.STEP, t0_s, position_rad)


def plan_velocity(
    t0_s: float, p0_rad: float, v0_rad_s: float, goal_velocity_rad_s: float, a_max_rad_s2: float
) -> Trajectory:
    """Ramp from ``v0`` to ``goal_velocity`` at ``a_max`` (trapezoidal ramp), then keep it."""
    _check_limit("a_max_rad_s2", a_max_rad_s2)
    dv = goal_velocity_rad_s - v0_rad_s
    t_ramp = abs(dv) / a_max_rad_s2
    segs: list[Segment] = []
    p, t = p0_rad, t0_s
    if t_ramp > _EPS:
        a = math.copysign(a_max_rad_s2, dv)
        segs.append(Segment(t, p, v0_rad_s, a, t_ramp))
        p = p + v0_rad_s * t_ramp + 0.5 * a * t_ramp * t_ramp
        t = t + t_ramp
    segs.append(Segment(t, p, goal_velocity_rad_s, 0.0, math.inf))
    kind = ProfileType.TRAPEZOIDAL if t_ramp > _EPS else ProfileType.STEP
    return Trajectory(tuple(segs), kind, t, None)


class _Builder:
    """Accumulates segments while tracking the end state exactly."""

    def __init__(self, t0_s: float, p0_rad: float, v0_rad_s: float) -> None:
        self.t = t0_s
        self.p = p0_rad
        self.v = v0_rad_s
        self.segments: list[Segment] = []

    def add(self, a_rad_s2: float, duration_s: float) -> None:
        if duration_s <= _EPS:
            return
        self.segments.append(Segment(self.t, self.p, self.v, a_rad_s2, duration_s))
        self.p += self.v * duration_s + 0.5 * a_rad_s2 * duration_s * duration_s
        self.v += a_rad_s2 * duration_s
        self.t += duration_s

    def finish(self, goal_rad: float, kind: ProfileType) -> Trajectory:
        end = self.t
        self.segments.append(Segment(end, goal_rad, 0.0, 0.0, math.inf))
        return Trajectory(tuple(self.segments), kind, end, goal_rad)


def _brake_accel(
    p_rad: float, v_rad_s: float, a_max: float, bounds: tuple[float, float] | None
) -> float:
    """Deceleration magnitude that stops from ``v`` without crossing ``bounds``."""
    if bounds is None or abs(v_rad_s) <= _EPS:
        return a_max
    lo, hi = bounds
    room = (hi - p_rad) if v_rad_s > 0 else (p_rad - lo)
    if room <= _EPS:
        return max(a_max, v_rad_s * v_rad_s / (2.0 * 1e-9))
    return max(a_max, v_rad_s * v_rad_s / (2.0 * room))


def plan_position(
    t0_s: float,
    p0_rad: float,
    v0_rad_s: float,
    goal_rad: float,
    v_max_rad_s: float,
    a_max_rad_s2: float,
    *,
    bounds_rad: tuple[float, float] | None = None,
) -> Trajectory:
    """Velocity-based profile from ``(p0, v0)`` to rest at ``goal`` (velocity override).

    The result respects ``|v| <= max(v_max, |v0|)`` (an initial velocity above ``v_max`` is
    first brought down to it) and ``|a| <= a_max`` except where braking harder is needed
    to stay inside ``bounds_rad``.
    """
    _check_limit("v_max_rad_s", v_max_rad_s)
    _check_limit("a_max_rad_s2", a_max_rad_s2)
    a = a_max_rad_s2
    b = _Builder(t0_s, p0_rad, v0_rad_s)
    d = goal_rad - p0_rad
    if abs(d) <= _EPS and abs(v0_rad_s) <= _EPS:
        return b.finish(goal_rad, ProfileType.STEP)
    direction = 1.0 if d > 0 else -1.0
    u0 = direction * v0_rad_s
    stop_dist = u0 * u0 / (2.0 * a)
    if u0 < -_EPS or (u0 > _EPS and stop_dist > abs(d) + 1e-12):
        # Moving away from the goal, or unable to stop before it: brake to rest first.
        a_brake = _brake_accel(b.p, b.v, a, bounds_rad)
        b.add(-math.copysign(a_brake, b.v), abs(b.v) / a_brake)
        b.v = 0.0
        d = goal_rad - b.p
        if abs(d) <= _EPS:
            return b.finish(goal_rad, ProfileType.TRIANGULAR)
        direction = 1.0 if d > 0 else -1.0
        u0 = 0.0
    u0 = max(0.0, u0)
    dist = abs(d)
    v_tri = math.sqrt(a * dist + 0.5 * u0 * u0)
    if v_tri <= v_max_rad_s:
        b.add(direction * a, (v_tri - u0) / a)
        b.add(-direction * a, v_tri / a)
        return b.finish(goal_rad, ProfileType.TRIANGULAR)
    vm = v_max_rad_s
    if u0 <= vm:
        d_first = (vm * vm - u0 * u0) / (2.0 * a)
        b.add(direction * a, (vm - u0) / a)
    else:
        d_first = (u0 * u0 - vm * vm) / (2.0 * a)
        b.add(-direction * a, (u0 - vm) / a)
    d_last = vm * vm / (2.0 * a)
    cruise = max(0.0, dist - d_first - d_last)
    b.add(0.0, cruise / vm)
    b.add(-direction * a, vm / a)
    return b.finish(goal_rad, ProfileType.TRAPEZOIDAL)


def plan_time_based(
    t0_s: float,
    p0_rad: float,
    v0_rad_s: float,
    goal_rad: float,
    total_s: float,
    accel_s: float,
    v_cap_rad_s: float,
    a_motor_rad_s2: float,
) -> Trajectory:
    """Time-based profile: arrive at rest at ``goal`` after ``total_s`` (t3), ramps of ``accel_s``.

    ``accel_s`` (t1) is limited to ``total_s / 2``; an ``accel_s`` of 0 (rectangular
    profile) uses ramps short enough for the motor acceleration ``a_motor``. If the cruise
    velocity would exceed ``v_cap``, the total time is stretched so that it does not.
    """
    _check_limit("total_s", total_s)
    _check_limit("v_cap_rad_s", v_cap_rad_s)
    _check_limit("a_motor_rad_s2", a_motor_rad_s2)
    d = goal_rad - p0_rad
    if accel_s <= 0.0:
        guess_v = max(abs(d) / total_s, abs(v0_rad_s), _EPS)
        accel_s = min(total_s / 2.0, max(1e-4, guess_v / a_motor_rad_s2))
        kind = ProfileType.RECTANGULAR
    else:
        accel_s = min(accel_s, total_s / 2.0)
        kind = ProfileType.TRIANGULAR if accel_s >= total_s / 2.0 else ProfileType.TRAPEZOIDAL
    t1 = accel_s
    t3 = total_s
    residual = d - 0.5 * v0_rad_s * t1
    vp = residual / (t3 - t1)
    if abs(vp) > v_cap_rad_s:
        t3 = t1 + abs(residual) / v_cap_rad_s
        vp = residual / (t3 - t1)
    b = _Builder(t0_s, p0_rad, v0_rad_s)
    b.add((vp - v0_rad_s) / t1, t1)
    b.add(0.0, t3 - 2.0 * t1)
    b.add(-vp / t1, t1)
    return b.finish(goal_rad, kind)


def first_order_value(x0: float, target: float, tau_s: float, dt_s: float) -> float:
    """Value of ``dx/dt = (target - x) / tau`` after ``dt_s`` from ``x0``."""
    if dt_s <= 0.0:
        return x0
    return target + (x0 - target) * math.exp(-dt_s / tau_s)


def first_order_crossing_s(x0: float, target: float, tau_s: float, level: float) -> float | None:
    """Time after which the first-order response from ``x0`` first exceeds ``level``.

    ``None`` if it never does (``level`` not strictly between ``x0`` and ``target``);
    ``0.0`` if ``x0`` is already above ``level``.
    """
    if x0 > level:
        return 0.0
    if target <= level:
        return None
    return tau_s * math.log((target - x0) / (target - level))
