"""The Dynamixel registers the head driver uses, per control-table family.

A small view of :mod:`foveate.drivers.control_tables` (the one register table): each
:class:`Family` lists the fields the driver touches by name, and their addresses, sizes,
model numbers, tick counts and velocity units are all taken from that table. Units are
the e-manual's: positions in ticks, velocities in ``velocity_unit_rpm``, profile
acceleration in 214.577 rev/min².
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

from foveate.drivers import control_tables as ct


@dataclass(frozen=True)
class Register:
    """Address and size of one control-table field."""

    address: int
    size: int


@dataclass(frozen=True, eq=False)
class Family:
    """A group of models sharing a control-table layout."""

    name: str
    protocol: int
    models: Mapping[str, int]  # model name -> model number
    ticks_per_rev: float  # ticks for one full revolution of the horn
    center_tick: int  # tick of the joint zero before offsets
    tick_min: int
    tick_max: int
    velocity_unit_rpm: float  # present velocity / profile velocity / moving speed unit
    registers: Mapping[str, Register]
    fast_sync_read_models: frozenset[str]  # models whose firmware has Fast Sync Read
    sync_read: bool
    bus_watchdog: bool

    @property
    def rad_per_tick(self) -> float:
        return 2.0 * math.pi / self.ticks_per_rev

    @property
    def rad_s_per_velocity_unit(self) -> float:
        return self.velocity_unit_rpm * 2.0 * math.pi / 60.0

    def reg(self, name: str) -> Register:
        try:
            return self.registers[name]
        except KeyError:
            raise KeyError(f"{self.name} servos have no register {name!r}") from None


def _family(
    name: str, models: Sequence[str], register_names: Sequence[str], *, bus_watchdog: bool
) -> Family:
    """The family of ``models`` (one layout), with the registers ``register_names``.

    Every model must have every register at the same address and size; anything else is
    a ``ValueError`` naming the model and the register.
    """
    specs = [ct.get_model(m) for m in models]
    first = specs[0]
    registers: dict[str, Register] = {}
    for reg_name in register_names:
        f = ct.shared_field(specs, reg_name)
        registers[reg_name] = Register(f.address, f.size)
    ticks = first.ticks_per_rev
    return Family(
        name=name,
        protocol=first.protocol,
        models=MappingProxyType({s.name: s.model_number for s in specs}),
        ticks_per_rev=ticks * 360.0 / first.position_span_deg,
        center_tick=ticks // 2,
        tick_min=0,
        tick_max=ticks - 1,
        velocity_unit_rpm=first.velocity_unit_rpm,
        registers=MappingProxyType(registers),
        fast_sync_read_models=frozenset(s.name for s in specs if s.supports_fast_sync_read),
        sync_read=first.protocol == 2,
        bus_watchdog=bus_watchdog,
    )


X_SERIES = _family(
    "X series / MX (2.0)",
    ("XM430-W350", "XL430-W250", "XM540-W270", "XL330-M288", "MX-28(2.0)"),
    (
        "model_number",
        "firmware_version",
        "return_delay_time",
        "drive_mode",
        "operating_mode",
        "homing_offset",
        "velocity_limit",
        "max_position_limit",
        "min_position_limit",
        "torque_enable",
        "status_return_level",
        "hardware_error_status",
        "bus_watchdog",
        "position_i_gain",
        "position_p_gain",
        "feedforward_1st_gain",
        "goal_velocity",
        "profile_acceleration",
        "profile_velocity",
        "goal_position",
        "moving",
        "present_velocity",
        "present_position",
        "max_voltage_limit",
        "min_voltage_limit",
        "present_input_voltage",
    ),
    bus_watchdog=True,
)

#: The Protocol 1.0 registers the driver uses, common to AX-12A and MX-28 (1.0).
_P1_REGISTERS = (
    "model_number",
    "firmware_version",
    "return_delay_time",
    "cw_angle_limit",
    "ccw_angle_limit",
    "status_return_level",
    "torque_enable",
    "goal_position",
    "moving_speed",
    "present_position",
    "present_speed",
    "moving",
    "min_voltage_limit",
    "max_voltage_limit",
    "present_voltage",
)

AX_12A = _family("AX-12A", ("AX-12A",), _P1_REGISTERS, bus_watchdog=False)
MX_28_P1 = _family(
    "MX-28 (1.0)", ("MX-28",), (*_P1_REGISTERS, "goal_acceleration"), bus_watchdog=False
)

FAMILIES: tuple[Family, ...] = (X_SERIES, AX_12A, MX_28_P1)


def family_of(model: str) -> Family:
    """The family of a model name; ``ValueError`` naming the known models otherwise."""
    for fam in FAMILIES:
        if model in fam.models:
            return fam
    known = sorted(m for fam in FAMILIES for m in fam.models)
    raise ValueError(f"unsupported servo model {model!r}; supported: {', '.join(known)}")


#: Hardware Error Status bits (Protocol 2.0): bit number -> name.
HW_ERROR_BITS: Mapping[int, str] = MappingProxyType(
    {f.value.bit_length() - 1: f.name.lower() for f in ct.HardwareFault}
)
#: Protocol 1.0 status error bits: bit number -> name.
P1_ERROR_BITS: Mapping[int, str] = MappingProxyType(
    {int(b).bit_length() - 1: str(b.name).lower() for b in ct.Protocol1ErrorBit}
)
