"""Control laws the loop can run, selectable by config, on the same loop and plant.

- ``exact`` (default): the paper's exact laws on the world-frame estimate — saccades with
  the exact position command (Table 6 / Eq. 33, Eq. 62 on the omni rig), pursuit with the
  exact velocity law (Eq. 55) as feedforward plus a position correction toward the exact
  pose.
- ``decoupled``: the classical approximation (Eq. 53, 56): ``Δ̄ = (atan x, -atan y)`` and
  ``Θ̇ = (ẋ / cos α_t, -ẏ)``, on image measurements.
- ``pixel-pid``: PID on the image error, what typical hobby trackers do; no saccades.
- ``oracle`` (simulation only): the exact laws on the *true* target angles and rates — the
  limit any controller reaches on this plant.

A controller turns a :class:`TickInput` into a position command (saccade) or a velocity
command (pursuit); the loop clamps and sends it.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from operator import add, sub
from typing import Any, NamedTuple

import numpy as np

from foveate.control.errors import FoveateError
from foveate.control.estimators import Estimate
from foveate.control.kinematics import Kinematics, is_pair
from foveate.control.types import FloatArray


class TickInput(NamedTuple):
    """What a controller sees on one tick (immutable; a named tuple rather than a frozen
    dataclass, whose ``__init__`` costs several times as much: one is made every tick).

    ``q``/``q_dot`` are the joint state now; ``estimate`` the world-frame estimate predicted
    to ``t_cmd_s`` (None without a target); ``x`` the newest fresh measurement (normalized)
    and ``q_at_x`` the pose when it was exposed; ``x_dot`` its image velocity;
    ``x_d`` the desired image point; ``dt_s`` the tick period; ``q_dot_at_x`` the joint
    velocity when the measurement was exposed; ``x_t_s`` its exposure time.
    """

    t_s: float
    t_cmd_s: float
    q: FloatArray
    q_dot: FloatArray
    estimate: Estimate | None
    x: FloatArray | None
    q_at_x: FloatArray | None
    x_dot: FloatArray | None
    x_d: FloatArray
    dt_s: float
    new_measurement: bool
    q_dot_at_x: FloatArray | None = None
    x_t_s: float | None = None


#: (t_s) -> (omega, omega_dot) of the true target, or None when it is not visible.
Truth = Callable[[float], tuple[FloatArray, FloatArray] | None]


class Controller:
    """Base class: subclasses implement :meth:`saccade` and :meth:`pursuit`."""

    name = "base"
    saccades = True

    def __init__(self, kin: Kinematics, position_gain: float, deadband_rad: float = 0.0) -> None:
        self.kin = kin
        self.k = position_gain
        self.deadband_rad = deadband_rad
        self._goal_for: tuple[TickInput, FloatArray | None] | None = None

    def correction(self, goal: FloatArray, q: FloatArray) -> FloatArray:
        """Position correction toward ``goal``, zero inside the deadband."""
        return np.array(self._correction(goal.tolist(), q.tolist()))

    def _correction(self, goal: list[float], q: list[float]) -> list[float]:
        """:meth:`correction` on Python floats (the loop's per-tick path: numpy on two
        elements costs several times more)."""
        if len(goal) != len(q):
            raise ValueError(f"goal has {len(goal)} axes, the pose {len(q)}")
        err = list(map(sub, goal, q))  # g - x per axis, without a Python frame per axis
        if max(map(abs, err)) < self.deadband_rad:
            return [0.0] * len(err)
        k = self.k
        return [k * e for e in err]

    def reset(self) -> None:
        """Forget internal state (integrators, filters)."""

    def state_dict(self) -> dict[str, Any]:
        """The internal state (JSON-ready), for a recording's ``/foveate/state``."""
        return {}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""

    def angular_error(self, inp: TickInput) -> float | None:
        """Size of the tracking error (rad) that the behaviour compares with thresholds."""
        goal = self.goal(inp)
        if goal is None:
            return None
        g, q = goal.tolist(), inp.q.tolist()
        if len(g) != len(q):
            raise ValueError(f"goal has {len(g)} axes, the pose {len(q)}")
        return max(map(abs, map(sub, g, q)))  # max |g - q| over the axes

    def goal(self, inp: TickInput) -> FloatArray | None:
        """The pose that would put the target at the desired point.

        Computed once per tick: the error, the saccade and the pursuit of one tick share
        it (the same ``inp``).
        """
        cached = self._goal_for
        if cached is not None and cached[0] is inp:
            return cached[1]
        goal = self._compute_goal(inp)
        self._goal_for = (inp, goal)
        return goal

    def _compute_goal(self, inp: TickInput) -> FloatArray | None:
        if inp.estimate is None:
            return None
        return self.kin.pose_for(inp.estimate.omega, inp.q, inp.x_d)

    def saccade(self, inp: TickInput) -> FloatArray | None:
        """Position command for a saccade, or None to skip it."""
        return self.goal(inp)

    def pursuit(self, inp: TickInput) -> FloatArray:
        """Velocity command for smooth pursuit."""
        raise NotImplementedError


class ExactController(Controller):
    """The paper's exact laws on the Kalman estimate of the world angles."""

    name = "exact"

    def pursuit(self, inp: TickInput) -> FloatArray:
        est = inp.estimate
        goal = self.goal(inp)
        if est is None or goal is None:
            return np.zeros_like(inp.q)
        floats = getattr(self.kin, "pursuit_floats", None)
        if floats is not None and is_pair(est.omega) and is_pair(est.omega_dot) and is_pair(goal):
            ff = floats(est.omega, est.omega_dot, goal)  # one point: no array in between
        else:
            ff = self.kin.pursuit(est.omega, est.omega_dot, goal).tolist()
        corr = self._correction(goal.tolist(), inp.q.tolist())
        if len(ff) != len(corr):
            raise ValueError(f"feedforward has {len(ff)} axes, the correction {len(corr)}")
        return np.array(list(map(add, ff, corr)))  # f + c per axis


class OracleController(ExactController):
    """Exact laws on the true target state (simulation only)."""

    name = "oracle"

    def __init__(
        self, kin: Kinematics, position_gain: float, truth: Truth, deadband_rad: float = 0.0
    ) -> None:
        super().__init__(kin, position_gain, deadband_rad)
        self.truth = truth

    def _true(self, inp: TickInput) -> TickInput:
        t = self.truth(inp.t_cmd_s)
        if t is None:
            return inp
        omega, omega_dot = t
        est = Estimate(inp.t_cmd_s, omega, omega_dot, np.zeros((4, 4)))
        return inp._replace(estimate=est)

    def goal(self, inp: TickInput) -> FloatArray | None:
        return super().goal(self._true(inp))

    def pursuit(self, inp: TickInput) -> FloatArray:
        return super().pursuit(self._true(inp))


class DecoupledController(Controller):
    """Classical decoupled approximation (Eq. 53, 56) on image measurements."""

    name = "decoupled"

    def _compute_goal(self, inp: TickInput) -> FloatArray | None:
        if inp.x is None or inp.q_at_x is None:
            return None
        return inp.q_at_x + self.kin.decoupled_error(inp.x, inp.x_d, inp.q_at_x)

    def pursuit(self, inp: TickInput) -> FloatArray:
        if inp.x is None or inp.q_at_x is None:
            return np.zeros_like(inp.q)
        goal = self.goal(inp)
        assert goal is not None
        corr = self._correction(goal.tolist(), inp.q.tolist())
        if inp.x_dot is None or inp.q_dot_at_x is None:
            return np.array(corr)
        # Eq. 56: the target's world rate ≈ camera rate + (ẋ / cos α_t, -ẏ).
        rate = self.kin.decoupled_rate(inp.x_dot, inp.q_at_x).tolist()
        return np.array(
            [r + w + c for r, w, c in zip(rate, inp.q_dot_at_x.tolist(), corr, strict=True)]
        )


class PixelPidController(Controller):
    """PID on the image error (normalized units), one independent loop per axis."""

    name = "pixel-pid"
    saccades = False

    #: Anti-windup bound of the integral term's output, rad/s.
    I_MAX_RAD_S = 8.0

    def __init__(self, kin: Kinematics, kp: float, ki: float, kd: float) -> None:
        super().__init__(kin, 0.0)
        self.kp, self.ki, self.kd = kp, ki, kd
        self.reset()

    def reset(self) -> None:
        self.integral: FloatArray | None = None
        self.prev: FloatArray | None = None
        self.prev_t_s: float | None = None
        self.out: FloatArray | None = None

    def state_dict(self) -> dict[str, Any]:
        def arr(v: FloatArray | None) -> list[float] | None:
            return None if v is None else [float(x) for x in v]

        return {
            "integral": arr(self.integral),
            "prev": arr(self.prev),
            "prev_t_s": self.prev_t_s,
            "out": arr(self.out),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        def arr(v: Any) -> FloatArray | None:
            return None if v is None else np.asarray(v, dtype=float)

        self.integral = arr(state.get("integral"))
        self.prev = arr(state.get("prev"))
        self.prev_t_s = state.get("prev_t_s")
        self.out = arr(state.get("out"))

    def _error(self, inp: TickInput) -> FloatArray | None:
        if inp.x is None:
            return None
        e = inp.x - inp.x_d
        if self.kin.n_axes == 2:
            return np.array([e[0], -e[1]])  # image y down, tilt up positive
        return np.array([-e[0]])  # omni: x_i = y_i tan δ with y_i < 0 in front

    def angular_error(self, inp: TickInput) -> float | None:
        e = self._error(inp)
        return None if e is None else max(abs(math.atan(v)) for v in e.tolist())

    def goal(self, inp: TickInput) -> FloatArray | None:
        return None

    def pursuit(self, inp: TickInput) -> FloatArray:
        e = self._error(inp)
        if e is None:
            self.reset()
            return np.zeros_like(inp.q)
        if not inp.new_measurement and self.out is not None:
            return self.out  # hold the last output between frames
        # The output is held between measurements: I and D act on the time between them
        # (the exposure times when known); the first measurement starts the integral.
        t_meas = inp.t_s if inp.x_t_s is None else inp.x_t_s
        if self.integral is None or self.prev is None or self.prev_t_s is None:
            self.integral = np.zeros_like(e)
            de = np.zeros_like(e)
        else:
            dt = max(t_meas - self.prev_t_s, 1e-3)
            self.integral = self.integral + e * dt
            if self.ki > 0:  # anti-windup: the integral term stays within ±I_MAX_RAD_S
                lim = self.I_MAX_RAD_S / self.ki
                self.integral = np.clip(self.integral, -lim, lim)
            de = (e - self.prev) / dt
        self.prev, self.prev_t_s = e, t_meas
        self.out = self.kp * e + self.ki * self.integral + self.kd * de
        return self.out


class UnknownControllerError(FoveateError, ValueError):
    """No controller of that name."""


class OracleUnavailableError(FoveateError, ValueError):
    """The oracle was asked for where the true target is not known (hardware)."""


class ControllerKind(enum.StrEnum):
    """The control laws (``tracking.controller``)."""

    EXACT = "exact"  # the paper's laws on the Kalman estimate
    DECOUPLED = "decoupled"  # the classical approximation (Eq. 56)
    PIXEL_PID = "pixel-pid"  # PID on the pixel error
    ORACLE = "oracle"  # the exact laws on the true target (simulation only)


def make_controller(
    name: ControllerKind | str,
    kin: Kinematics,
    *,
    position_gain: float,
    deadband_rad: float = 0.0,
    pid: tuple[float, float, float] = (64.0, 4.8, 0.333),
    truth: Truth | None = None,
    decoupled_gain: float | None = None,
) -> Controller:
    """Build a controller by its kind (or its config name)."""
    try:
        kind = ControllerKind(name)
    except ValueError:
        known = ", ".join(k.value for k in ControllerKind)
        raise UnknownControllerError(f"unknown controller {name!r}; known: {known}") from None
    if kind is ControllerKind.EXACT:
        return ExactController(kin, position_gain, deadband_rad)
    if kind is ControllerKind.DECOUPLED:
        return DecoupledController(
            kin, position_gain if decoupled_gain is None else decoupled_gain, deadband_rad
        )
    if kind is ControllerKind.PIXEL_PID:
        return PixelPidController(kin, *pid)
    if truth is None:
        raise OracleUnavailableError(
            "the oracle controller needs the true target (simulation only)"
        )
    return OracleController(kin, position_gain, truth, deadband_rad)
