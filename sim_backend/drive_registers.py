"""The control registers the firmware's loop reads, as :class:`DriveInputs`.

Read from the register file after every write (and every re-plan), so a gain written
takes effect at the next 1 ms step, as on the servo.
"""

from __future__ import annotations

import logging

from foveate.sim_backend.encoder import Encoder
from foveate.sim_backend.firmware_control import PWM_FULL_SCALE, DriveInputs, DriveLaw
from foveate.sim_backend.modes import JointMode, OperatingMode
from foveate.sim_backend.registers import RegisterFile, unit_value

logger = logging.getLogger(__name__)

__all__ = ["drive_inputs"]

_MODE_LAW = {
    OperatingMode.POSITION: DriveLaw.POSITION,
    OperatingMode.EXTENDED_POSITION: DriveLaw.POSITION,
    OperatingMode.CURRENT_BASED_POSITION: DriveLaw.CURRENT_POSITION,
    OperatingMode.VELOCITY: DriveLaw.VELOCITY,
    OperatingMode.CURRENT: DriveLaw.CURRENT,
    OperatingMode.PWM: DriveLaw.PWM,
}


def _current_a(regs: RegisterFile, name: str) -> float:
    field = regs.fields.get(name)
    if field is None:
        return 0.0
    return regs.get(name) * unit_value(field, 2.69) / 1000.0


def drive_inputs(
    regs: RegisterFile,
    encoder: Encoder,
    *,
    torque_on: bool,
    p_divisor: float,
    joint_mode: JointMode | None,
) -> DriveInputs:
    """The :class:`DriveInputs` of the registers now (``joint_mode``: Protocol 1.0 only)."""
    if not torque_on:
        return DriveInputs()
    g = regs.get_or
    rev = encoder.reverse()
    if regs.model.protocol == 2:
        law = _MODE_LAW.get(OperatingMode(g("operating_mode", 3)), DriveLaw.POSITION)
        lim = max(1, g("pwm_limit", 885))
        return DriveInputs(
            law=law,
            p_gain=g("position_p_gain", 0),
            i_gain=g("position_i_gain", 0),
            d_gain=g("position_d_gain", 0),
            ff1_gain=g("feedforward_1st_gain", 0),
            ff2_gain=g("feedforward_2nd_gain", 0),
            velocity_p_gain=g("velocity_p_gain", 0),
            velocity_i_gain=g("velocity_i_gain", 0),
            p_divisor=p_divisor,
            pwm_limit=lim / PWM_FULL_SCALE,
            goal_current_a=rev * _current_a(regs, "goal_current"),
            goal_pwm=rev * g("goal_pwm", 0) / PWM_FULL_SCALE,
            velocity_unit_rad_s=encoder.velocity_unit_rad_s,
        )
    torque_limit = g("torque_limit", 1023) / 1023.0
    if joint_mode is JointMode.WHEEL:
        speed = g("moving_speed", 0)
        frac = (speed & 0x3FF) / 1023.0
        return DriveInputs(
            law=DriveLaw.PWM,
            goal_pwm=-frac if speed & 0x400 else frac,
            pwm_limit=torque_limit,
        )
    if regs.has("cw_compliance_margin"):
        return DriveInputs(
            law=DriveLaw.COMPLIANCE,
            margin_ticks=(
                float(g("cw_compliance_margin", 1)),
                float(g("ccw_compliance_margin", 1)),
            ),
            slope_ticks=(float(g("cw_compliance_slope", 32)), float(g("ccw_compliance_slope", 32))),
            punch=g("punch", 0) / 1023.0,
            pwm_limit=torque_limit,
        )
    return DriveInputs(
        law=DriveLaw.MX_PID,
        p_gain=g("p_gain", 32),
        i_gain=g("i_gain", 0),
        d_gain=g("d_gain", 0),
        pwm_limit=torque_limit,
    )
