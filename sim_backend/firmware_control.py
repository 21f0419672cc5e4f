"""The servo firmware's control loops: registers + setpoint + shaft → PWM duty.

One step of the loop every :data:`CONTROL_PERIOD_S` (1 ms, the plant's step). Errors are
in encoder ticks (``e = (θ_sp − θ)·ticks/rad``), the output a duty cycle in [−1, 1]
(Present PWM / 885), limited by PWM Limit. Gains are the raw register values, read
every step from the :class:`DriveInputs` the firmware hands over after every write.

X series (ROBOTIS e-manual, "Position / Velocity / Current-based position" control block
diagrams; K = register / divisor)::

    Position      u = K_P·e + K_I·Σe + K_D·Δe + K_FF1·v_sp + K_FF2·a_sp     [PWM units]
                  K_P = P/128 (XL330: P/256, measured), K_I = I/65536, K_D = D/16,
                  K_FF1 = FF1/4, K_FF2 = FF2/4; Δe per 1 ms step; v_sp, a_sp in ticks/ms, ticks/ms²
    Current-based u (mA) as above, limited to ±Goal Current, then an ideal current loop
    Velocity      u = K_VP·e_v + K_VI·Σe_v, K_VP = P/128, K_VI = I/65536, e_v (0.229 rpm)
                  against the velocity profile
    Current       ideal current loop to Goal Current (duty = (I·R + k_t·ω)/V)
    PWM           d = Goal PWM / 885
    duty          d = clip(u/885, ±PWM Limit/885)

Protocol 1.0 (e-manual AX-12A, MX-28)::

    AX-12A        |e| ≤ margin: d = 0; else d = sign(e)·min(1, p + (|e| − margin)/slope·(1 − p))
                  (p = Punch/1023, margin and slope in ticks, CW/CCW sides), × Torque Limit/1023
    MX-28         d = (P/8·e + I·1000/2048·Σe·Δt + D·4/1000·Δe/Δt)/515.6
                  (515.6 ticks of error per full duty at P/8 = 1: BAM's measured
                  MX error gain, 0.158 duty/(rad·P) at P = 32)
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass

from foveate.sim_backend.dc_motor import DcMotor

logger = logging.getLogger(__name__)

__all__ = ["CONTROL_PERIOD_S", "PWM_FULL_SCALE", "DriveInputs", "DriveLaw", "FirmwareController"]

#: Period of the firmware control loop and of the plant's integration step.
CONTROL_PERIOD_S = 1e-3
#: Present PWM / Goal PWM at 100 % duty.
PWM_FULL_SCALE = 885.0
_MX_TICKS_PER_DUTY = 515.6


class DriveLaw(enum.Enum):
    """Which control loop the firmware runs."""

    OFF = "off"
    POSITION = "position"
    CURRENT_POSITION = "current_position"
    VELOCITY = "velocity"
    CURRENT = "current"
    PWM = "pwm"
    COMPLIANCE = "compliance"
    MX_PID = "mx_pid"


@dataclass(frozen=True)
class DriveInputs:
    """The registers the control loop reads, in physical units where they have one."""

    law: DriveLaw = DriveLaw.OFF
    p_gain: int = 0
    i_gain: int = 0
    d_gain: int = 0
    ff1_gain: int = 0
    ff2_gain: int = 0
    velocity_p_gain: int = 0
    velocity_i_gain: int = 0
    p_divisor: float = 128.0
    pwm_limit: float = 1.0
    goal_current_a: float = 0.0
    goal_pwm: float = 0.0
    margin_ticks: tuple[float, float] = (1.0, 1.0)
    slope_ticks: tuple[float, float] = (32.0, 32.0)
    punch: float = 0.0
    velocity_unit_rad_s: float = 0.229 * 2.0 * math.pi / 60.0


class FirmwareController:
    """The control loop's state (integrators, last error) and one step of it."""

    def __init__(self, ticks_per_rad: float) -> None:
        self.ticks_per_rad = ticks_per_rad
        self.integral = 0.0
        self.last_error = 0.0
        self.velocity_integral = 0.0

    def reset(self) -> None:
        """Clear the integrators (torque off, mode change, reboot)."""
        self.integral = 0.0
        self.last_error = 0.0
        self.velocity_integral = 0.0

    def stationary(self, inputs: DriveInputs, error_ticks: float) -> bool:
        """True if a step with this error changes no controller state (no integral action)."""
        if inputs.law in (DriveLaw.POSITION, DriveLaw.CURRENT_POSITION, DriveLaw.MX_PID):
            return (inputs.i_gain == 0 or error_ticks == 0.0) and error_ticks == self.last_error
        if inputs.law is DriveLaw.VELOCITY:
            return inputs.velocity_i_gain == 0
        return True

    def duty(
        self,
        inputs: DriveInputs,
        sp_position_rad: float,
        sp_velocity_rad_s: float,
        sp_accel_rad_s2: float,
        position_rad: float,
        velocity_rad_s: float,
        motor: DcMotor,
        volts: float,
    ) -> float:
        """One control step: the duty cycle in [−PWM Limit, +PWM Limit]."""
        law = inputs.law
        lim = inputs.pwm_limit
        if law is DriveLaw.OFF:
            return 0.0
        k = self.ticks_per_rad
        dt_s = CONTROL_PERIOD_S
        if law is DriveLaw.POSITION or law is DriveLaw.CURRENT_POSITION:
            e = (sp_position_rad - position_rad) * k
            self.integral += e
            de = e - self.last_error
            self.last_error = e
            u = (
                inputs.p_gain / inputs.p_divisor * e
                + inputs.i_gain / 65536.0 * self.integral
                + inputs.d_gain / 16.0 * de
                + inputs.ff1_gain / 4.0 * sp_velocity_rad_s * k * dt_s
                + inputs.ff2_gain / 4.0 * sp_accel_rad_s2 * k * dt_s * dt_s
            )
            if law is DriveLaw.POSITION:
                d = u / PWM_FULL_SCALE
            else:
                cap = abs(inputs.goal_current_a)
                current = max(-cap, min(cap, u * 1e-3))
                d = motor.duty_for_current(current, volts, velocity_rad_s)
        elif law is DriveLaw.VELOCITY:
            unit = inputs.velocity_unit_rad_s
            ev = (sp_velocity_rad_s - velocity_rad_s) / unit
            self.velocity_integral += ev
            u = (
                inputs.velocity_p_gain / 128.0 * ev
                + inputs.velocity_i_gain / 65536.0 * self.velocity_integral
            )
            d = u / PWM_FULL_SCALE
        elif law is DriveLaw.CURRENT:
            d = motor.duty_for_current(inputs.goal_current_a, volts, velocity_rad_s)
        elif law is DriveLaw.PWM:
            d = inputs.goal_pwm
        elif law is DriveLaw.COMPLIANCE:
            e = (sp_position_rad - position_rad) * k
            side = 0 if e < 0 else 1
            margin, slope = inputs.margin_ticks[side], max(1.0, inputs.slope_ticks[side])
            if abs(e) <= margin:
                d = 0.0
            else:
                p = inputs.punch
                d = math.copysign(min(1.0, p + (abs(e) - margin) / slope * (1.0 - p)), e)
        else:  # MX_PID
            e = (sp_position_rad - position_rad) * k
            self.integral += e * CONTROL_PERIOD_S
            de = (e - self.last_error) / CONTROL_PERIOD_S
            self.last_error = e
            u = (
                inputs.p_gain / 8.0 * e
                + inputs.i_gain * 1000.0 / 2048.0 * self.integral
                + inputs.d_gain * 4.0 / 1000.0 * de
            )
            d = u / _MX_TICKS_PER_DUTY
        if d > lim:
            return lim
        if d < -lim:
            return -lim
        return d
