"""The plant: what the servo's shaft, motor and housing do, given the firmware's setpoint.

The firmware (:mod:`foveate.sim_backend.servo`) turns goal and profile registers into a
setpoint :class:`~foveate.sim_backend.motion.Trajectory`; the plant turns that setpoint and
time into the present position, velocity, current and temperature. :class:`IdealFollower`
is the plant used today: the shaft tracks the setpoint exactly. Another plant (a firmware
PID driving a DC motor with friction) implements the same :class:`Plant` protocol.

Physics, at the output shaft, in SI units:

* torque        τ = J·α + τ_load                          (:func:`shaft_torque_nm`)
* current       I = τ / K_t,  K_t = τ_stall / I_stall     (:func:`motor_current_a`)
* temperature   dT/dt = (T_∞ − T) / τ_th,
                T_∞ = T_amb + ΔT_stall · (I / I_stall)²   (:func:`thermal_equilibrium_c`)
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass
from typing import Protocol

from foveate.sim_backend.firmware_control import DriveInputs
from foveate.sim_backend.motion import (
    State,
    Trajectory,
    first_order_crossing_s,
    first_order_value,
    hold,
)

logger = logging.getLogger(__name__)

__all__ = [
    "AMBIENT_C",
    "COAST_DECELERATION_RAD_S2",
    "Dynamics",
    "SUPPLY_V",
    "THERMAL_RISE_AT_STALL_C",
    "THERMAL_TIME_CONSTANT_S",
    "IdealFollower",
    "Measured",
    "MotorParams",
    "Plant",
    "motor_current_a",
    "motor_for",
    "shaft_torque_nm",
    "thermal_equilibrium_c",
]

#: Deceleration of the free shaft after torque off (friction of the gear train).
COAST_DECELERATION_RAD_S2 = 60.0
#: Thermal time constant of the motor/housing.
THERMAL_TIME_CONSTANT_S = 120.0
#: Steady-state temperature rise at the stall current.
THERMAL_RISE_AT_STALL_C = 60.0
#: Power-on supply voltage and ambient temperature.
SUPPLY_V = 12.0
AMBIENT_C = 25.0


class Dynamics(enum.Enum):
    """Which plant a servo gets: the ideal follower or the physical model."""

    IDEAL = "ideal"
    PHYSICAL = "physical"


@dataclass(frozen=True)
class MotorParams:
    """Physical constants of a model at 12 V (datasheet-like figures, output shaft)."""

    stall_torque_nm: float
    stall_current_a: float
    no_load_speed_rpm: float
    inertia_kg_m2: float

    @property
    def torque_constant_nm_a(self) -> float:
        """Kt: torque per ampere at the output shaft."""
        return self.stall_torque_nm / self.stall_current_a


_MOTORS: dict[str, MotorParams] = {
    "XM430-W350": MotorParams(4.1, 2.3, 46.0, 0.012),
    "XL430-W250": MotorParams(1.5, 1.4, 57.0, 0.006),
    "XM540-W270": MotorParams(10.6, 4.4, 30.0, 0.03),
    "XL330-M288": MotorParams(0.52, 1.47, 103.0, 0.001),
    "MX-28(2.0)": MotorParams(2.5, 1.4, 55.0, 0.006),
    "MX-28": MotorParams(2.5, 1.4, 55.0, 0.006),
    "AX-12A": MotorParams(1.5, 1.5, 59.0, 0.005),
}
_DEFAULT_MOTOR = MotorParams(3.0, 2.0, 50.0, 0.01)


def motor_for(model_name: str) -> MotorParams:
    """The motor constants of a model (a generic motor for a model without figures)."""
    return _MOTORS.get(model_name, _DEFAULT_MOTOR)


def shaft_torque_nm(motor: MotorParams, accel_rad_s2: float, load_nm: float) -> float:
    """τ = J·α + τ_load: the torque the motor delivers to accelerate the shaft and load."""
    return motor.inertia_kg_m2 * accel_rad_s2 + load_nm


def motor_current_a(motor: MotorParams, torque_nm: float) -> float:
    """I = τ / K_t."""
    return torque_nm / motor.torque_constant_nm_a


def thermal_equilibrium_c(motor: MotorParams, ambient_c: float, current_a: float) -> float:
    """T_∞ = T_amb + ΔT_stall · (I / I_stall)²: where the temperature settles at ``current_a``."""
    k = THERMAL_RISE_AT_STALL_C / (motor.stall_current_a**2)
    return ambient_c + k * current_a * current_a


class Plant(Protocol):
    """What the firmware needs of a plant."""

    motor: MotorParams
    temperature_c: float
    ambient_c: float
    load_nm: float
    voltage_v: float

    def command(self, setpoint: Trajectory) -> None:
        """Follow ``setpoint`` from now on."""

    def state_at(self, t_s: float) -> State:
        """Shaft position, velocity and acceleration at ``t_s``."""

    def ongoing(self, t_s: float) -> bool:
        """Whether the commanded profile is still running at ``t_s``."""

    def torque_nm(self, accel_rad_s2: float, torque_on: bool) -> float:
        """Motor torque at that shaft acceleration (0 with the torque off)."""

    def drive(self, inputs: DriveInputs) -> None:
        """The firmware's control registers in force from now on."""

    def setpoint_state(self, t_s: float) -> State:
        """The firmware's profile at ``t_s`` (Position / Velocity Trajectory)."""

    def measured(self) -> Measured | None:
        """Duty, current and encoder noise of a simulated motor (None: derive them)."""

    def advance_temperature(
        self, t_a_s: float, t_b_s: float, torque_on: bool, limit_c: float | None
    ) -> float | None:
        """Advance the temperature over [t_a, t_b]; the time it crosses ``limit_c``, if it does."""


@dataclass(frozen=True)
class Measured:
    """What a physical plant measures: PWM duty [−1, 1], winding current, noise std [ticks]."""

    duty: float
    current_a: float
    position_noise_ticks: float

    def __init__(self, duty: float, current_a: float, position_noise_ticks: float) -> None:
        # built on every read: fills the instance dictionary at once (see motion.State)
        self.__dict__.update(
            duty=duty, current_a=current_a, position_noise_ticks=position_noise_ticks
        )


class IdealFollower:
    """A shaft that follows the setpoint exactly (no following error), with a thermal model.

    The shaft starts at rest at ``angle_rad`` at ``t0_s``.
    """

    def __init__(self, motor: MotorParams, t0_s: float, angle_rad: float) -> None:
        self.motor = motor
        self.setpoint: Trajectory = hold(t0_s, angle_rad)
        self.temperature_c = AMBIENT_C
        self.ambient_c = AMBIENT_C
        self.load_nm = 0.0
        self.voltage_v = SUPPLY_V

    def command(self, setpoint: Trajectory) -> None:
        """Follow ``setpoint`` from now on."""
        self.setpoint = setpoint

    def state_at(self, t_s: float) -> State:
        """The setpoint's state: ideal tracking."""
        return self.setpoint.state_at(t_s)

    def ongoing(self, t_s: float) -> bool:
        """Whether the setpoint profile is still running at ``t_s``."""
        return self.setpoint.ongoing(t_s)

    def torque_nm(self, accel_rad_s2: float, torque_on: bool) -> float:
        """:func:`shaft_torque_nm` with the torque on, 0 with it off."""
        return shaft_torque_nm(self.motor, accel_rad_s2, self.load_nm) if torque_on else 0.0

    def drive(self, inputs: DriveInputs) -> None:
        """Ignored: the ideal shaft needs no control loop."""

    def setpoint_state(self, t_s: float) -> State:
        """The setpoint's state (equal to the shaft's)."""
        return self.setpoint.state_at(t_s)

    def measured(self) -> Measured | None:
        """None: the firmware derives current and PWM from the torque."""
        return None

    def advance_temperature(
        self, t_a_s: float, t_b_s: float, torque_on: bool, limit_c: float | None
    ) -> float | None:
        """First-order thermal model over [t_a, t_b], piecewise on the setpoint's segments.

        Returns the time the temperature reaches ``limit_c`` (the temperature is left just
        above it) or ``None`` if it does not within the interval (or ``limit_c`` is None).
        """
        motor = self.motor
        for lo, hi, seg in self.setpoint.pieces(t_a_s, t_b_s):
            current = motor_current_a(motor, self.torque_nm(seg.a_rad_s2, torque_on))
            target = thermal_equilibrium_c(motor, self.ambient_c, current)
            if limit_c is not None:
                dt_cross = first_order_crossing_s(
                    self.temperature_c, target, THERMAL_TIME_CONSTANT_S, limit_c
                )
                if dt_cross is not None and lo + dt_cross <= hi:
                    self.temperature_c = max(self.temperature_c, limit_c + 1e-9)
                    return lo + dt_cross
            self.temperature_c = first_order_value(
                self.temperature_c, target, THERMAL_TIME_CONSTANT_S, hi - lo
            )
        return None
