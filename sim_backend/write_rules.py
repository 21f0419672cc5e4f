"""WRITE semantics of the firmware: which values a write may store, per protocol.

:func:`validate_write` checks a decoded write block (field name → new value) against the
control table's access rules and the protocol's limit rules, seeing the *new* values of
the same block (a block write is validated as a whole). It raises
:class:`~foveate.sim_backend.firmware_errors.ServoError` and stores nothing.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

from foveate.drivers.control_tables import ErrorNumber, OperatingMode
from foveate.sim_backend.modes import JointMode, protocol1_mode
from foveate.sim_backend.registers import RegisterFile

logger = logging.getLogger(__name__)

__all__ = ["GOAL_FIELDS_2", "WriteContext", "validate_write"]

#: The Protocol 2.0 goal registers (refused after a bus watchdog error).
GOAL_FIELDS_2 = ("goal_pwm", "goal_current", "goal_velocity", "goal_position")


@dataclass(frozen=True)
class WriteContext:
    """Firmware state a write is validated against, besides the registers."""

    watchdog_error: bool
    hardware_error_bits: int
    shutdown_latched: bool
    multi_turn_capable: bool


def validate_write(regs: RegisterFile, values: dict[str, int], ctx: WriteContext) -> None:
    """Refuse the write block ``values`` if the firmware would (see the module docstring)."""

    def new(name: str, default: int = 0) -> int:
        if name in values:
            return values[name]
        return regs.get(name) if name in regs.fields else default

    protocol2 = regs.model.protocol == 2
    if protocol2:
        locked = regs.get_or("torque_enable", 0) == 1
        why = "torque is on"
    else:
        locked = regs.get_or("lock", 0) == 1
        why = "Lock is set"
    regs.check_access(values, why if locked else None)
    if not protocol2 and values.get("lock", 1) == 0 and regs.get("lock") == 1:
        raise regs.error(ErrorNumber.ACCESS, "Lock can only be cleared by power off")
    if protocol2:
        _validate2(regs, values, new, ctx)
    else:
        _validate1(regs, values, new, ctx)


def _valid_modes(regs: RegisterFile) -> set[int]:
    modes = {
        OperatingMode.VELOCITY,
        OperatingMode.POSITION,
        OperatingMode.EXTENDED_POSITION,
        OperatingMode.PWM,
    }
    if regs.has("goal_current"):
        modes |= {OperatingMode.CURRENT, OperatingMode.CURRENT_BASED_POSITION}
    return set(modes)


def _check_torque_enable(regs: RegisterFile, value: int, ctx: WriteContext) -> None:
    if value not in (0, 1):
        raise regs.error(ErrorNumber.DATA_RANGE, f"torque_enable={value}")
    if value == 1 and ctx.shutdown_latched:
        bits = ctx.hardware_error_bits
        text = (
            f"hardware error 0x{bits:02X} latched (REBOOT needed)"
            if regs.model.protocol == 2
            else f"error 0x{bits:02X} latched"
        )
        raise regs.error(ErrorNumber.RESULT_FAIL, f"torque_enable=1 refused: {text}")


def _check_limit(regs: RegisterFile, name: str, value: int, lim: int, limit_name: str) -> None:
    if abs(value) > lim:
        raise regs.error(ErrorNumber.DATA_LIMIT, f"{name}={value} beyond {limit_name} {lim}")


def _validate2(
    regs: RegisterFile, values: dict[str, int], new: Callable[..., int], ctx: WriteContext
) -> None:
    if ctx.watchdog_error:
        for name in values:
            if name in GOAL_FIELDS_2:
                raise regs.error(
                    ErrorNumber.DATA_RANGE, f"{name} is read-only after a bus watchdog error"
                )
    time_based = bool(new("drive_mode") & 0x04)
    for name, value in values.items():
        if name == "goal_position":
            mode = new("operating_mode", OperatingMode.POSITION)
            if mode == OperatingMode.POSITION:
                lo, hi = new("min_position_limit"), new("max_position_limit", 4095)
                if not lo <= value <= hi:
                    raise regs.error(
                        ErrorNumber.DATA_LIMIT,
                        f"goal_position={value} outside position limits [{lo}, {hi}]",
                    )
            elif abs(value) > 1_048_575:
                raise regs.error(ErrorNumber.DATA_RANGE, f"goal_position={value}")
        elif name == "goal_velocity":
            _check_limit(regs, name, value, new("velocity_limit", 1023), "velocity_limit")
        elif name == "goal_current":
            _check_limit(regs, name, value, new("current_limit", 1 << 15), "current_limit")
        elif name == "goal_pwm":
            _check_limit(regs, name, value, new("pwm_limit", 885), "pwm_limit")
        elif name == "profile_acceleration" and regs.has("acceleration_limit"):
            regs.check_range(name, value)
            lim = new("acceleration_limit")
            if not time_based and value > lim:
                raise regs.error(
                    ErrorNumber.DATA_LIMIT,
                    f"profile_acceleration={value} beyond acceleration_limit {lim}",
                )
        elif name == "operating_mode":
            if value not in _valid_modes(regs):
                raise regs.error(ErrorNumber.DATA_RANGE, f"operating_mode={value}")
        elif name == "bus_watchdog":
            if not 0 <= value <= 127:
                raise regs.error(ErrorNumber.DATA_RANGE, f"bus_watchdog={value}")
        elif name == "torque_enable":
            _check_torque_enable(regs, value, ctx)
        else:
            regs.check_range(name, value)


def _validate1(
    regs: RegisterFile, values: dict[str, int], new: Callable[..., int], ctx: WriteContext
) -> None:
    mode = protocol1_mode(
        new("cw_angle_limit"), new("ccw_angle_limit"), multi_turn_capable=ctx.multi_turn_capable
    )
    max_tick = regs.model.ticks_per_rev - 1
    for name, value in values.items():
        if name == "goal_position":
            if mode is JointMode.MULTI_TURN:
                if abs(value) > 28672:
                    raise regs.error(ErrorNumber.DATA_RANGE, f"goal_position={value}")
                continue
            if not 0 <= value <= max_tick:
                raise regs.error(ErrorNumber.DATA_RANGE, f"goal_position={value}")
            lo, hi = new("cw_angle_limit"), new("ccw_angle_limit")
            if mode is JointMode.JOINT and not lo <= value <= hi:
                raise regs.error(
                    ErrorNumber.DATA_LIMIT,
                    f"goal_position={value} outside angle limits [{lo}, {hi}]",
                )
        elif name == "moving_speed":
            top = 2047 if mode is JointMode.WHEEL else 1023
            if not 0 <= value <= top:
                raise regs.error(
                    ErrorNumber.DATA_RANGE, f"moving_speed={value} ({mode.value} mode)"
                )
        elif name == "torque_enable":
            _check_torque_enable(regs, value, ctx)
        elif name in ("cw_angle_limit", "ccw_angle_limit"):
            if not 0 <= value <= max_tick:
                raise regs.error(ErrorNumber.DATA_RANGE, f"{name}={value}")
        else:
            regs.check_range(name, value)
