"""Target trajectories of the simulated world, in 3D world coordinates (metres).

World frame = the head's base frame: x right, y **down**, z forward at the zero pose; the
pan-tilt camera's optical centre (and the omni rig's effective viewpoint) is the origin.
A trajectory is an object with ``position(t_s) -> (3,)`` and ``visible(t_s) -> bool``, plus
the pan-tilt world angles of its position (``φ = atan2(X, Z)``, right positive;
``ψ = atan(-Y / sqrt(X² + Z²))``, up positive) and their rates:

* :meth:`Trajectory.angles` ``(φ, ψ)`` in radians;
* :meth:`Trajectory.angular_velocity` ``(φ̇, ψ̇)`` in rad/s, analytic for every kind here
  (from the analytic Cartesian velocity, or directly for trajectories defined in angles);
  the base class falls back to a central difference.

Kinds (:func:`make_trajectory`): ``still``, ``constant_velocity``, ``sinusoid``,
``figure_eight``, ``random_walk``, ``appear_disappear`` (alias ``occlusion``),
``fast_crossing`` and ``saccade_targets``. Constructor arguments in degrees carry ``_deg``;
everything a trajectory returns is in radians and metres.
"""

from __future__ import annotations

import bisect
import inspect
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.errors import FoveateError
from foveate.control.types import FloatArray

logger = logging.getLogger(__name__)

__all__ = [
    "AppearDisappear",
    "ConstantVelocity",
    "FastCrossing",
    "FigureEight",
    "RandomWalk",
    "SaccadeTargets",
    "Sinusoid",
    "Still",
    "Trajectory",
    "TrajectoryError",
    "angular_rates",
    "make_trajectory",
    "point_at",
    "trajectory_kinds",
    "world_angles",
]

#: Step of the central difference of :meth:`Trajectory.angular_velocity` (seconds).
DIFF_STEP_S = 1e-4


class TrajectoryError(FoveateError, ValueError):
    """An unknown trajectory kind or an invalid trajectory parameter."""


def _bad(kind: str, name: str, value: object, allowed: str) -> TrajectoryError:
    return TrajectoryError(
        f"trajectory {kind!r}: parameter {name}={value!r} is invalid; allowed: {allowed}"
    )


def _oscillation(
    kind: str,
    pan_deg: float,
    tilt_deg: float,
    pan_amplitude_deg: float,
    tilt_amplitude_deg: float,
    frequency_hz: float,
) -> tuple[float, float, float, float, float]:
    """Checked centre, amplitudes (rad) and angular frequency (rad/s) of an oscillation."""
    pan_rad = math.radians(_number(kind, "pan_deg", pan_deg, low=-180, high=180))
    tilt_rad = math.radians(_number(kind, "tilt_deg", tilt_deg, low=-89, high=89))
    pan_amplitude_rad = math.radians(
        _number(kind, "pan_amplitude_deg", pan_amplitude_deg, low=0, high=180)
    )
    tilt_amplitude_rad = math.radians(
        _number(kind, "tilt_amplitude_deg", tilt_amplitude_deg, low=0, high=89)
    )
    if abs(math.degrees(tilt_rad)) + tilt_amplitude_deg > 89.0:
        raise _bad(kind, "tilt_amplitude_deg", tilt_amplitude_deg, "|tilt_deg| + it <= 89")
    omega_rad_s = 2.0 * math.pi * _number(kind, "frequency_hz", frequency_hz, low=0)
    return pan_rad, tilt_rad, pan_amplitude_rad, tilt_amplitude_rad, omega_rad_s


def _number(
    kind: str,
    name: str,
    value: object,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
) -> float:
    """``value`` as a finite float within ``[low, high]`` (``(low, high]`` if ``low_open``)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise _bad(kind, name, value, "a finite number")
    v = float(value)
    if not math.isfinite(v):
        raise _bad(kind, name, value, "a finite number")
    if low is not None and (v < low or (low_open and v == low)):
        raise _bad(kind, name, value, f"a number {'>' if low_open else '>='} {low:g}")
    if high is not None and v > high:
        raise _bad(kind, name, value, f"a number <= {high:g}")
    return v


def _distance(kind: str, value: object) -> float:
    return _number(kind, "distance_m", value, low=0.0, low_open=True)


# --- geometry ---------------------------------------------------------------------------


def point_at(phi_rad: float, psi_rad: float, distance_m: float) -> FloatArray:
    """The world point at pan-tilt world angles ``(φ, ψ)`` and range ``distance_m``.

    ``(d cos ψ sin φ, -d sin ψ, d cos ψ cos φ)``: the inverse of :func:`world_angles`.
    """
    c = math.cos(psi_rad)
    return np.array(
        (
            distance_m * c * math.sin(phi_rad),
            -distance_m * math.sin(psi_rad),
            distance_m * c * math.cos(phi_rad),
        )
    )


def world_angles(point: ArrayLike) -> FloatArray:
    """Pan-tilt world angles ``(φ, ψ)`` of a world point (``(..., 3)`` → ``(..., 2)``).

    ``φ = atan2(X, Z)``, ``ψ = atan(-Y / sqrt(X² + Z²))`` (Eq. 47).
    """
    p = np.asarray(point, dtype=float)
    rho = np.hypot(p[..., 0], p[..., 2])
    return np.stack((np.arctan2(p[..., 0], p[..., 2]), np.arctan2(-p[..., 1], rho)), axis=-1)


def angular_rates(point: ArrayLike, velocity: ArrayLike) -> FloatArray:
    """``(φ̇, ψ̇)`` of a point moving with Cartesian ``velocity`` (chain rule of
    :func:`world_angles`).

    ``φ̇ = (Z Ẋ - X Ż) / ρ²`` and ``ψ̇ = (Y ρ̇ - Ẏ ρ) / (ρ² + Y²)`` with
    ``ρ = sqrt(X² + Z²)``, ``ρ̇ = (X Ẋ + Z Ż) / ρ``.
    """
    p = np.asarray(point, dtype=float)
    v = np.asarray(velocity, dtype=float)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    rho2 = x * x + z * z
    rho = np.sqrt(rho2)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi_dot = (z * vx - x * vz) / rho2
        rho_dot = (x * vx + z * vz) / rho
        psi_dot = (y * rho_dot - vy * rho) / (rho2 + y * y)
    return np.stack((phi_dot, psi_dot), axis=-1)


# --- the base class ---------------------------------------------------------------------


class Trajectory:
    """A target's motion in the world frame (metres, seconds).

    Subclasses implement :meth:`position`; they may override :meth:`visible` (default:
    always visible), :meth:`velocity` (default: central difference of :meth:`position`)
    and :meth:`angular_velocity` (default: :func:`angular_rates` of the velocity).
    """

    kind: str = "trajectory"

    def position(self, t_s: float) -> FloatArray:
        """World position ``(X, Y, Z)`` in metres at time ``t_s``."""
        raise NotImplementedError

    def visible(self, t_s: float) -> bool:
        """Whether the target exists / is unoccluded at ``t_s``."""
        return True

    def velocity(self, t_s: float) -> FloatArray:
        """World velocity in m/s at ``t_s`` (central difference unless overridden)."""
        h = DIFF_STEP_S
        v: FloatArray = (self.position(t_s + h) - self.position(t_s - h)) / (2.0 * h)
        return v

    def angles(self, t_s: float) -> FloatArray:
        """Pan-tilt world angles ``(φ, ψ)`` in radians at ``t_s``."""
        return world_angles(self.position(t_s))

    def angular_velocity(self, t_s: float) -> FloatArray:
        """``(φ̇, ψ̇)`` in rad/s at ``t_s``."""
        return angular_rates(self.position(t_s), self.velocity(t_s))

    def distance_m(self, t_s: float) -> float:
        """Range of the target from the origin at ``t_s``."""
        return float(np.linalg.norm(self.position(t_s)))


class _AngularTrajectory(Trajectory):
    """A trajectory defined by world angles ``(φ(t), ψ(t))`` at a fixed range."""

    def __init__(self, distance_m: float) -> None:
        self._distance_m = _distance(self.kind, distance_m)

    def _angles(self, t_s: float) -> tuple[float, float]:
        raise NotImplementedError

    def _rates(self, t_s: float) -> tuple[float, float]:
        raise NotImplementedError

    def position(self, t_s: float) -> FloatArray:
        phi, psi = self._angles(t_s)
        return point_at(phi, psi, self._distance_m)

    def angles(self, t_s: float) -> FloatArray:
        return np.array(self._angles(t_s))

    def angular_velocity(self, t_s: float) -> FloatArray:
        return np.array(self._rates(t_s))

    def velocity(self, t_s: float) -> FloatArray:
        phi, psi = self._angles(t_s)
        phi_dot, psi_dot = self._rates(t_s)
        d = self._distance_m
        sp, cp = math.sin(phi), math.cos(phi)
        ss, cs = math.sin(psi), math.cos(psi)
        return d * np.array(
            (
                cs * cp * phi_dot - ss * sp * psi_dot,
                -cs * psi_dot,
                -cs * sp * phi_dot - ss * cp * psi_dot,
            )
        )

    def distance_m(self, t_s: float) -> float:
        return self._distance_m


# --- the kinds ----------------------------------------------------------------------------


class Still(_AngularTrajectory):
    """A target at rest at world angles ``(pan_deg, tilt_deg)`` and range ``distance_m``."""

    kind = "still"

    def __init__(
        self, pan_deg: float = 0.0, tilt_deg: float = 0.0, distance_m: float = 2.0
    ) -> None:
        super().__init__(distance_m)
        self.phi_rad = math.radians(_number(self.kind, "pan_deg", pan_deg, low=-180, high=180))
        self.psi_rad = math.radians(_number(self.kind, "tilt_deg", tilt_deg, low=-89, high=89))

    def _angles(self, t_s: float) -> tuple[float, float]:
        return self.phi_rad, self.psi_rad

    def _rates(self, t_s: float) -> tuple[float, float]:
        return 0.0, 0.0


class ConstantVelocity(Trajectory):
    """Straight-line motion at constant Cartesian velocity.

    At ``t0_s`` the target is at world angles ``(pan_deg, tilt_deg)``, range ``distance_m``;
    it moves with ``velocity_m_s = (Ẋ, Ẏ, Ż)`` (world frame, y down).
    """

    kind = "constant_velocity"

    def __init__(
        self,
        velocity_m_s: Sequence[float] = (0.5, 0.0, 0.0),
        pan_deg: float = 0.0,
        tilt_deg: float = 0.0,
        distance_m: float = 2.0,
        t0_s: float = 0.0,
    ) -> None:
        v = np.asarray(velocity_m_s, dtype=float) if _is_vector(velocity_m_s, 3) else None
        if v is None or not np.all(np.isfinite(v)):
            raise _bad(self.kind, "velocity_m_s", velocity_m_s, "three finite numbers (m/s)")
        self.velocity_m_s = v
        phi = math.radians(_number(self.kind, "pan_deg", pan_deg, low=-180, high=180))
        psi = math.radians(_number(self.kind, "tilt_deg", tilt_deg, low=-89, high=89))
        self.start_m = point_at(phi, psi, _distance(self.kind, distance_m))
        self.t0_s = _number(self.kind, "t0_s", t0_s)

    def position(self, t_s: float) -> FloatArray:
        p: FloatArray = self.start_m + self.velocity_m_s * (t_s - self.t0_s)
        return p

    def velocity(self, t_s: float) -> FloatArray:
        return self.velocity_m_s.copy()


class Sinusoid(_AngularTrajectory):
    """Angular sinusoids in pan and/or tilt at a fixed range.

    ``φ(t) = pan_deg + pan_amplitude_deg · sin(2π f t + pan_phase_deg)`` and likewise for
    ``ψ`` (the same frequency ``frequency_hz`` on both axes).
    """

    kind = "sinusoid"

    def __init__(
        self,
        pan_amplitude_deg: float = 20.0,
        tilt_amplitude_deg: float = 0.0,
        frequency_hz: float = 0.5,
        pan_deg: float = 0.0,
        tilt_deg: float = 0.0,
        pan_phase_deg: float = 0.0,
        tilt_phase_deg: float = 0.0,
        distance_m: float = 2.0,
    ) -> None:
        super().__init__(distance_m)
        (
            self.pan_rad,
            self.tilt_rad,
            self.pan_amplitude_rad,
            self.tilt_amplitude_rad,
            self.omega_rad_s,
        ) = _oscillation(
            self.kind, pan_deg, tilt_deg, pan_amplitude_deg, tilt_amplitude_deg, frequency_hz
        )
        self.pan_phase_rad = math.radians(_number(self.kind, "pan_phase_deg", pan_phase_deg))
        self.tilt_phase_rad = math.radians(_number(self.kind, "tilt_phase_deg", tilt_phase_deg))

    def _angles(self, t_s: float) -> tuple[float, float]:
        w = self.omega_rad_s
        return (
            self.pan_rad + self.pan_amplitude_rad * math.sin(w * t_s + self.pan_phase_rad),
            self.tilt_rad + self.tilt_amplitude_rad * math.sin(w * t_s + self.tilt_phase_rad),
        )

    def _rates(self, t_s: float) -> tuple[float, float]:
        w = self.omega_rad_s
        return (
            w * self.pan_amplitude_rad * math.cos(w * t_s + self.pan_phase_rad),
            w * self.tilt_amplitude_rad * math.cos(w * t_s + self.tilt_phase_rad),
        )


class FigureEight(_AngularTrajectory):
    """A 1:2 Lissajous figure in angle: ``φ = φ_c + A_p sin(ωt)``, ``ψ = ψ_c + A_t sin(2ωt)``.

    ``frequency_hz`` is that of the pan motion (the tilt runs at twice it).
    """

    kind = "figure_eight"

    def __init__(
        self,
        pan_amplitude_deg: float = 20.0,
        tilt_amplitude_deg: float = 10.0,
        frequency_hz: float = 0.25,
        pan_deg: float = 0.0,
        tilt_deg: float = 0.0,
        distance_m: float = 2.0,
    ) -> None:
        super().__init__(distance_m)
        (
            self.pan_rad,
            self.tilt_rad,
            self.pan_amplitude_rad,
            self.tilt_amplitude_rad,
            self.omega_rad_s,
        ) = _oscillation(
            self.kind, pan_deg, tilt_deg, pan_amplitude_deg, tilt_amplitude_deg, frequency_hz
        )

    def _angles(self, t_s: float) -> tuple[float, float]:
        w = self.omega_rad_s
        return (
            self.pan_rad + self.pan_amplitude_rad * math.sin(w * t_s),
            self.tilt_rad + self.tilt_amplitude_rad * math.sin(2.0 * w * t_s),
        )

    def _rates(self, t_s: float) -> tuple[float, float]:
        w = self.omega_rad_s
        return (
            w * self.pan_amplitude_rad * math.cos(w * t_s),
            2.0 * w * self.tilt_amplitude_rad * math.cos(2.0 * w * t_s),
        )


class RandomWalk(_AngularTrajectory):
    """A smooth, seeded, bounded random angular motion.

    On each axis an Ornstein–Uhlenbeck velocity (stationary RMS ``speed_deg_s``,
    correlation time ``correlation_time_s``, exact discretisation on a ``step_s`` grid) is
    integrated into a free coordinate ``u(t)`` (cubic Hermite between grid points, so the
    motion is C¹). The angle is ``centre + A sin(u / A)`` with ``A`` = ``pan_range_deg`` /
    ``tilt_range_deg``: it never leaves ``[centre - A, centre + A]`` and turns back smoothly
    at the bounds. The same seed gives the same motion, whatever the order of the queries
    (the grid is generated forward in chunks). Times before 0 give the state at 0.
    """

    kind = "random_walk"
    _CHUNK = 2048

    def __init__(
        self,
        seed: int = 0,
        speed_deg_s: float = 20.0,
        correlation_time_s: float = 0.5,
        pan_range_deg: float = 30.0,
        tilt_range_deg: float = 15.0,
        pan_deg: float = 0.0,
        tilt_deg: float = 0.0,
        distance_m: float = 2.0,
        step_s: float = 0.01,
    ) -> None:
        super().__init__(distance_m)
        k = self.kind
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise _bad(k, "seed", seed, "a non-negative integer")
        self.seed = int(seed)
        self.speed_rad_s = math.radians(_number(k, "speed_deg_s", speed_deg_s, low=0))
        self.correlation_time_s = _number(
            k, "correlation_time_s", correlation_time_s, low=0, low_open=True
        )
        self.pan_rad = math.radians(_number(k, "pan_deg", pan_deg, low=-180, high=180))
        self.tilt_rad = math.radians(_number(k, "tilt_deg", tilt_deg, low=-89, high=89))
        self.range_rad = np.radians(
            (
                _number(k, "pan_range_deg", pan_range_deg, low=0, high=180),
                _number(k, "tilt_range_deg", tilt_range_deg, low=0, high=89),
            )
        )
        if abs(tilt_deg) + tilt_range_deg > 89.0:
            raise _bad(k, "tilt_range_deg", tilt_range_deg, "|tilt_deg| + it <= 89")
        self.step_s = _number(k, "step_s", step_s, low=1e-4, high=1.0)
        self._rng = np.random.default_rng(self.seed)
        a = math.exp(-self.step_s / self.correlation_time_s)
        self._decay = a
        self._kick = self.speed_rad_s * math.sqrt(max(0.0, 1.0 - a * a))
        v0 = self.speed_rad_s * self._rng.standard_normal(2)
        self._u = np.zeros((1, 2))
        self._v = v0[None, :]

    def _extend(self, n_needed: int) -> None:
        while self._u.shape[0] < n_needed:
            n = self._CHUNK
            noise = self._rng.standard_normal((n, 2))
            v = np.empty((n + 1, 2))
            v[0] = self._v[-1]
            for i in range(n):
                v[i + 1] = self._decay * v[i] + self._kick * noise[i]
            u = self._u[-1] + np.cumsum(0.5 * (v[1:] + v[:-1]) * self.step_s, axis=0)
            self._u = np.concatenate((self._u, u))
            self._v = np.concatenate((self._v, v[1:]))

    def _free(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """``u(t)`` and ``u̇(t)`` (Hermite interpolation on the grid)."""
        t = max(0.0, float(t_s))
        h = self.step_s
        i = int(t // h)
        self._extend(i + 2)
        s = t / h - i
        u0, u1, v0, v1 = self._u[i], self._u[i + 1], self._v[i] * h, self._v[i + 1] * h
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        u = h00 * u0 + h10 * v0 + h01 * u1 + h11 * v1
        du = ((6 * s**2 - 6 * s) * u0 + (3 * s**2 - 4 * s + 1) * v0) + (
            (-6 * s**2 + 6 * s) * u1 + (3 * s**2 - 2 * s) * v1
        )
        if t_s < 0:
            return u, np.zeros(2)
        return u, du / h

    def _angles(self, t_s: float) -> tuple[float, float]:
        u, _ = self._free(t_s)
        a = self.range_rad
        off = np.where(a > 0, a * np.sin(u / np.where(a > 0, a, 1.0)), 0.0)
        return self.pan_rad + float(off[0]), self.tilt_rad + float(off[1])

    def _rates(self, t_s: float) -> tuple[float, float]:
        u, du = self._free(t_s)
        a = self.range_rad
        rate = np.where(a > 0, np.cos(u / np.where(a > 0, a, 1.0)) * du, 0.0)
        return float(rate[0]), float(rate[1])


def _intervals(kind: str, name: str, value: object) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, Sequence | np.ndarray):
        raise _bad(kind, name, value, "a sequence of (start_s, end_s) pairs")
    out = []
    for item in value:
        if not _is_vector(item, 2):
            raise _bad(kind, name, value, "a sequence of (start_s, end_s) pairs")
        a = _number(kind, f"{name} start", item[0])
        b = _number(kind, f"{name} end", item[1])
        if b < a:
            raise _bad(kind, name, value, "intervals with start_s <= end_s")
        out.append((a, b))
    return tuple(sorted(out))


class AppearDisappear(Trajectory):
    """Another trajectory, hidden (occluded, or absent) during given time intervals.

    ``hidden_s`` holds ``(start_s, end_s)`` pairs; the target is invisible for
    ``start_s <= t < end_s`` (and wherever ``inner`` itself is invisible). ``inner`` is a
    :class:`Trajectory` or a mapping ``{"kind": ..., **params}`` for :func:`make_trajectory`.
    The motion continues behind the occluder.
    """

    kind = "appear_disappear"

    def __init__(
        self,
        inner: Trajectory | Mapping[str, Any] | None = None,
        hidden_s: Sequence[Sequence[float]] = ((1.0, 2.0),),
    ) -> None:
        if inner is None:
            inner = Still()
        elif isinstance(inner, Mapping):
            params = dict(inner)
            inner_kind = params.pop("kind", None)
            if not isinstance(inner_kind, str):
                raise _bad(self.kind, "inner", inner, "a Trajectory or a mapping with a 'kind'")
            inner = make_trajectory(inner_kind, **params)
        elif not isinstance(inner, Trajectory):
            raise _bad(self.kind, "inner", inner, "a Trajectory or a mapping with a 'kind'")
        self.inner = inner
        self.hidden_s = _intervals(self.kind, "hidden_s", hidden_s)

    def hidden(self, t_s: float) -> bool:
        """Whether ``t_s`` lies in one of the hidden intervals."""
        return any(a <= t_s < b for a, b in self.hidden_s)

    def position(self, t_s: float) -> FloatArray:
        return self.inner.position(t_s)

    def visible(self, t_s: float) -> bool:
        return not self.hidden(t_s) and self.inner.visible(t_s)

    def velocity(self, t_s: float) -> FloatArray:
        return self.inner.velocity(t_s)

    def angles(self, t_s: float) -> FloatArray:
        return self.inner.angles(t_s)

    def angular_velocity(self, t_s: float) -> FloatArray:
        return self.inner.angular_velocity(t_s)

    def distance_m(self, t_s: float) -> float:
        return self.inner.distance_m(t_s)


class FastCrossing(_AngularTrajectory):
    """A target crossing the field at a constant pan rate, at a fixed tilt.

    From ``t_start_s`` it moves from ``start_pan_deg`` to ``end_pan_deg`` at
    ``rate_deg_s`` (``φ̇``, default 60°/s, the direction from the sign of the pan span) with
    ``ψ = tilt_deg``. Outside the crossing it rests at the end points and is visible only if
    ``visible_outside``.
    """

    kind = "fast_crossing"

    def __init__(
        self,
        rate_deg_s: float = 60.0,
        tilt_deg: float = 35.0,
        start_pan_deg: float = -40.0,
        end_pan_deg: float = 40.0,
        t_start_s: float = 0.0,
        distance_m: float = 3.0,
        visible_outside: bool = False,
    ) -> None:
        super().__init__(distance_m)
        k = self.kind
        rate = _number(k, "rate_deg_s", rate_deg_s, low=0, low_open=True)
        self.psi_rad = math.radians(_number(k, "tilt_deg", tilt_deg, low=-89, high=89))
        self.start_rad = math.radians(
            _number(k, "start_pan_deg", start_pan_deg, low=-180, high=180)
        )
        self.end_rad = math.radians(_number(k, "end_pan_deg", end_pan_deg, low=-180, high=180))
        if self.start_rad == self.end_rad:
            raise _bad(k, "end_pan_deg", end_pan_deg, f"a pan angle != start {start_pan_deg}")
        self.t_start_s = _number(k, "t_start_s", t_start_s)
        direction = 1.0 if self.end_rad > self.start_rad else -1.0
        self.rate_rad_s = direction * math.radians(rate)
        self.t_end_s = self.t_start_s + (self.end_rad - self.start_rad) / self.rate_rad_s
        if not isinstance(visible_outside, bool):
            raise _bad(k, "visible_outside", visible_outside, "True or False")
        self.visible_outside = visible_outside

    def crossing(self, t_s: float) -> bool:
        """Whether the target is on its way at ``t_s``."""
        return self.t_start_s <= t_s <= self.t_end_s

    def _angles(self, t_s: float) -> tuple[float, float]:
        t = min(max(t_s, self.t_start_s), self.t_end_s)
        return self.start_rad + self.rate_rad_s * (t - self.t_start_s), self.psi_rad

    def _rates(self, t_s: float) -> tuple[float, float]:
        return (self.rate_rad_s if self.crossing(t_s) else 0.0), 0.0

    def visible(self, t_s: float) -> bool:
        return self.visible_outside or self.crossing(t_s)


class SaccadeTargets(_AngularTrajectory):
    """A sequence of still targets: target ``i`` appears at ``times_s[i]`` at world angles
    ``angles_deg[i] = (pan, tilt)`` and stays until the next one appears.

    Nothing is visible before the first time, nor for ``blank_s`` after each switch; the
    last target stays for ``hold_s`` (default: for ever).
    """

    kind = "saccade_targets"

    def __init__(
        self,
        times_s: Sequence[float] = (0.0, 1.0, 2.0, 3.0),
        angles_deg: Sequence[Sequence[float]] = ((0, 0), (15, 10), (-15, 10), (0, -10)),
        distance_m: float = 2.0,
        blank_s: float = 0.0,
        hold_s: float = math.inf,
    ) -> None:
        super().__init__(distance_m)
        k = self.kind
        if not isinstance(times_s, Sequence | np.ndarray) or len(times_s) == 0:
            raise _bad(k, "times_s", times_s, "a non-empty sequence of increasing times")
        times = [_number(k, "times_s", t) for t in times_s]
        if any(b <= a for a, b in zip(times, times[1:], strict=False)):
            raise _bad(k, "times_s", times_s, "strictly increasing times")
        if not isinstance(angles_deg, Sequence | np.ndarray) or len(angles_deg) != len(times):
            raise _bad(k, "angles_deg", angles_deg, f"{len(times)} (pan_deg, tilt_deg) pairs")
        angles = []
        for a in angles_deg:
            if not _is_vector(a, 2):
                raise _bad(k, "angles_deg", angles_deg, "(pan_deg, tilt_deg) pairs")
            angles.append(
                (
                    math.radians(_number(k, "angles_deg pan", a[0], low=-180, high=180)),
                    math.radians(_number(k, "angles_deg tilt", a[1], low=-89, high=89)),
                )
            )
        self.times_s = tuple(times)
        self.angles_rad = tuple(angles)
        self.blank_s = _number(k, "blank_s", blank_s, low=0)
        if isinstance(hold_s, bool) or not isinstance(hold_s, int | float) or not hold_s > 0:
            raise _bad(k, "hold_s", hold_s, "a positive number of seconds (inf allowed)")
        self.hold_s = float(hold_s)

    @classmethod
    def grid(
        cls,
        pan_deg: Sequence[float],
        tilt_deg: Sequence[float],
        dwell_s: float = 1.0,
        t0_s: float = 0.0,
        distance_m: float = 2.0,
        blank_s: float = 0.0,
    ) -> SaccadeTargets:
        """Targets on the grid ``pan_deg × tilt_deg`` (row by row), one every ``dwell_s``."""
        dwell = _number(cls.kind, "dwell_s", dwell_s, low=0, low_open=True)
        points = [(float(p), float(t)) for t in tilt_deg for p in pan_deg]
        times = [t0_s + i * dwell for i in range(len(points))]
        return cls(times, points, distance_m, blank_s, hold_s=dwell)

    def index(self, t_s: float) -> int | None:
        """Index of the target shown (or being blanked) at ``t_s``; None before the first."""
        i = bisect.bisect_right(self.times_s, t_s) - 1
        return i if i >= 0 else None

    def _angles(self, t_s: float) -> tuple[float, float]:
        i = self.index(t_s)
        return self.angles_rad[0 if i is None else i]

    def _rates(self, t_s: float) -> tuple[float, float]:
        return 0.0, 0.0

    def visible(self, t_s: float) -> bool:
        i = self.index(t_s)
        if i is None:
            return False
        since = t_s - self.times_s[i]
        return since >= self.blank_s and (i < len(self.times_s) - 1 or since < self.hold_s)


def _is_vector(value: object, n: int) -> bool:
    if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray):
        return False
    try:
        return len(value) == n and all(
            not isinstance(v, bool) and isinstance(v, int | float | np.integer | np.floating)
            for v in value
        )
    except TypeError:
        return False


# --- the registry -------------------------------------------------------------------------


class Orbit(Trajectory):
    """A target circling the omni rig's rotation axis (z), for the rotating platform.

    The azimuth is the omni rig's ``φ`` (Eq. 58, ``φ = atan(-X / Y)``, 0 straight ahead at
    ``Y > 0``): ``φ(t) = azimuth_deg + amplitude_deg sin(2π f t) + rate_deg_s t``, at
    horizontal range ``radius_m`` and height ``height_m`` along the axis:
    ``(X, Y, Z) = (-R sin φ, R cos φ, h)``.
    """

    kind = "orbit"

    def __init__(
        self,
        azimuth_deg: float = 0.0,
        amplitude_deg: float = 0.0,
        frequency_hz: float = 0.2,
        rate_deg_s: float = 0.0,
        radius_m: float = 2.0,
        height_m: float = 0.3,
    ) -> None:
        self.phi0_rad = math.radians(
            _number(self.kind, "azimuth_deg", azimuth_deg, low=-180, high=180)
        )
        self.amp_rad = math.radians(
            _number(self.kind, "amplitude_deg", amplitude_deg, low=0, high=180)
        )
        self.freq_hz = _number(self.kind, "frequency_hz", frequency_hz, low=0, high=100)
        self.rate_rad_s = math.radians(
            _number(self.kind, "rate_deg_s", rate_deg_s, low=-3600, high=3600)
        )
        self.radius_m = _distance(self.kind, radius_m)
        self.height_m = _number(self.kind, "height_m", height_m, low=-100, high=100)

    def azimuth(self, t_s: float) -> tuple[float, float]:
        """``(φ, φ̇)`` at ``t_s``."""
        w = 2.0 * math.pi * self.freq_hz
        phi = self.phi0_rad + self.amp_rad * math.sin(w * t_s) + self.rate_rad_s * t_s
        return phi, self.amp_rad * w * math.cos(w * t_s) + self.rate_rad_s

    def position(self, t_s: float) -> FloatArray:
        phi, _ = self.azimuth(t_s)
        r = self.radius_m
        return np.array((-r * math.sin(phi), r * math.cos(phi), self.height_m))

    def velocity(self, t_s: float) -> FloatArray:
        phi, phi_dot = self.azimuth(t_s)
        r = self.radius_m
        return np.array((-r * math.cos(phi) * phi_dot, -r * math.sin(phi) * phi_dot, 0.0))


_REGISTRY: dict[str, Callable[..., Trajectory]] = {
    "still": Still,
    "constant_velocity": ConstantVelocity,
    "sinusoid": Sinusoid,
    "figure_eight": FigureEight,
    "random_walk": RandomWalk,
    "appear_disappear": AppearDisappear,
    "occlusion": AppearDisappear,
    "fast_crossing": FastCrossing,
    "saccade_targets": SaccadeTargets,
    "orbit": Orbit,
}


def trajectory_kinds() -> tuple[str, ...]:
    """The kinds :func:`make_trajectory` knows, sorted."""
    return tuple(sorted(_REGISTRY))


def make_trajectory(kind: str, **params: Any) -> Trajectory:
    """The trajectory of ``kind`` built from keyword ``params`` (the constructor's).

    Raises :class:`TrajectoryError` (a ``ValueError``) for an unknown kind (listing the
    known ones), an unknown or missing parameter (listing the accepted ones) or a bad value
    (naming the parameter, the value and what is allowed).
    """
    factory = _REGISTRY.get(kind) if isinstance(kind, str) else None
    if factory is None:
        raise TrajectoryError(
            f"unknown trajectory kind {kind!r}; known kinds: {', '.join(trajectory_kinds())}"
        )
    accepted = [
        name
        for name, p in inspect.signature(factory).parameters.items()
        if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    ]
    unknown = sorted(set(params) - set(accepted))
    if unknown:
        raise TrajectoryError(
            f"trajectory {kind!r} has no parameter(s) {', '.join(unknown)}; "
            f"accepted: {', '.join(accepted)}"
        )
    try:
        trajectory = factory(**params)
    except TypeError as exc:
        raise TrajectoryError(f"trajectory {kind!r}: {exc}") from exc
    logger.debug("made %s trajectory with %r", kind, params)
    return trajectory
