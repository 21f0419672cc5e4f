"""The firmware's profile generator: registers → setpoint trajectory.

Given the goal and profile registers and the shaft's present position and velocity,
:func:`plan_protocol2` and :func:`plan_protocol1` choose the motion profile the firmware
would run (see :mod:`foveate.sim_backend.motion` for the profiles themselves and the
e-manual's profile rules). Units: the register units of the model; results in rad, rad/s.
"""

from __future__ import annotations

import logging
import math

from foveate.drivers.control_tables import OperatingMode
from foveate.sim_backend.encoder import RPM_TO_RAD_S, Encoder
from foveate.sim_backend.modes import JointMode, protocol1_mode
from foveate.sim_backend.motion import (
    ProfileType,
    Trajectory,
    plan_position,
    plan_time_based,
    plan_velocity,
)
from foveate.sim_backend.plant import MotorParams
from foveate.sim_backend.registers import RegisterFile, unit_value

logger = logging.getLogger(__name__)

__all__ = [
    "OPEN_LOOP_ACCELERATION_RAD_S2",
    "STEP_ACCELERATION_RAD_S2",
    "plan_protocol1",
    "plan_protocol2",
    "velocity_limit_rad_s",
]

#: Acceleration used where the e-manual says "infinite" (profile acceleration 0, steps).
STEP_ACCELERATION_RAD_S2 = 400.0
#: Acceleration of the Current/PWM control modes towards their target speed.
OPEN_LOOP_ACCELERATION_RAD_S2 = 100.0

_REV_MIN2_TO_RAD_S2 = 2.0 * math.pi / 3600.0
_GOAL_ACCELERATION_UNIT_RAD_S2 = math.radians(8.583)


def velocity_limit_rad_s(regs: RegisterFile, encoder: Encoder, motor: MotorParams) -> float:
    """Velocity Limit (2.0, when set) or the motor's no-load speed."""
    if regs.model.protocol == 2:
        lim = regs.get_or("velocity_limit", 0)
        if lim > 0:
            return lim * encoder.velocity_unit_rad_s
    return motor.no_load_speed_rpm * RPM_TO_RAD_S


def _profile_accel_rad_s2(regs: RegisterFile, reg: int) -> float:
    """The acceleration of Profile Acceleration register value ``reg`` (0: a step)."""
    if reg == 0:
        return STEP_ACCELERATION_RAD_S2
    return reg * unit_value(regs.fields.get("profile_acceleration"), 214.577) * _REV_MIN2_TO_RAD_S2


def plan_protocol2(
    regs: RegisterFile,
    encoder: Encoder,
    motor: MotorParams,
    t: float,
    p: float,
    v: float,
) -> tuple[Trajectory, ProfileType]:
    """The profile of a Protocol 2.0 servo with torque on, from position ``p``, velocity ``v``.

    Returns the trajectory and the profile type Moving Status reports.
    """
    mode = regs.get_or("operating_mode", OperatingMode.POSITION)
    time_based = bool(regs.get_or("drive_mode", 0) & 0x04)
    v_lim = velocity_limit_rad_s(regs, encoder, motor)
    prof_v = regs.get_or("profile_velocity", 0)
    prof_a = regs.get_or("profile_acceleration", 0)
    if mode == OperatingMode.VELOCITY:
        goal_v = encoder.reverse() * regs.get("goal_velocity") * encoder.velocity_unit_rad_s
        if time_based and prof_a > 0:
            a = max(abs(goal_v - v) / (prof_a / 1000.0), 1e-6)
        else:
            a = _profile_accel_rad_s2(regs, prof_a)
        traj = plan_velocity(t, p, v, goal_v, a)
        return traj, ProfileType.STEP if prof_a == 0 else traj.profile_type
    if mode in (OperatingMode.CURRENT, OperatingMode.PWM):
        if mode == OperatingMode.CURRENT:
            lim = max(1, regs.get_or("current_limit", 1))
            frac = regs.get_or("goal_current", 0) / lim
        else:
            lim = max(1, regs.get_or("pwm_limit", 885))
            frac = regs.get_or("goal_pwm", 0) / lim
        goal_v = encoder.reverse() * max(-1.0, min(1.0, frac)) * v_lim
        return plan_velocity(t, p, v, goal_v, OPEN_LOOP_ACCELERATION_RAD_S2), ProfileType.STEP
    bounds: tuple[float, float] | None = None
    if mode == OperatingMode.POSITION:
        goal, a1, a2 = encoder.angles_of(
            regs.get("goal_position"),
            regs.get_or("min_position_limit", 0),
            regs.get_or("max_position_limit", 4095),
        )
        bounds = (min(a1, a2), max(a1, a2))
    else:
        goal = encoder.angle_of(regs.get("goal_position"))
    if time_based and prof_v > 0:
        traj = plan_time_based(
            t, p, v, goal, prof_v / 1000.0, prof_a / 1000.0, v_lim, STEP_ACCELERATION_RAD_S2
        )
        lo, hi = traj.position_range()
        if bounds is not None and (lo < bounds[0] - 1e-9 or hi > bounds[1] + 1e-9):
            traj = plan_position(t, p, v, goal, v_lim, STEP_ACCELERATION_RAD_S2, bounds_rad=bounds)
        return traj, traj.profile_type
    v_max = v_lim if prof_v == 0 else min(v_lim, prof_v * encoder.velocity_unit_rad_s)
    accel = _profile_accel_rad_s2(regs, prof_a)
    traj = plan_position(t, p, v, goal, v_max, accel, bounds_rad=bounds)
    if prof_v == 0:
        return traj, ProfileType.STEP
    if prof_a == 0:
        return traj, ProfileType.RECTANGULAR
    return traj, traj.profile_type


def plan_protocol1(
    regs: RegisterFile,
    encoder: Encoder,
    motor: MotorParams,
    t: float,
    p: float,
    v: float,
    *,
    multi_turn_capable: bool,
) -> Trajectory:
    """The profile of a Protocol 1.0 servo with torque on, from position ``p``, velocity ``v``."""
    cw, ccw = regs.get("cw_angle_limit"), regs.get("ccw_angle_limit")
    mode = protocol1_mode(cw, ccw, multi_turn_capable=multi_turn_capable)
    acc_reg = regs.get_or("goal_acceleration", 0)
    accel = acc_reg * _GOAL_ACCELERATION_UNIT_RAD_S2 if acc_reg > 0 else STEP_ACCELERATION_RAD_S2
    speed = regs.get_or("moving_speed", 0)
    if mode is JointMode.WHEEL:
        mag = (speed & 0x3FF) * encoder.velocity_unit_rad_s
        goal_v = -mag if speed & 0x400 else mag
        return plan_velocity(t, p, v, goal_v, accel)
    v_max = (speed & 0x3FF) * encoder.velocity_unit_rad_s
    if v_max <= 0.0:
        v_max = motor.no_load_speed_rpm * RPM_TO_RAD_S
    goal = encoder.angle_of(regs.get("goal_position"))
    bounds = None
    if mode is JointMode.JOINT:
        a1, a2 = encoder.angle_of(cw), encoder.angle_of(ccw)
        bounds = (min(a1, a2), max(a1, a2))
    return plan_position(t, p, v, goal, v_max, accel, bounds_rad=bounds)
