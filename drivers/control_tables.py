"""Dynamixel control tables as data, transcribed from the ROBOTIS e-manual: the one table.

Register addresses, sizes, access, areas, factory defaults and ranges are hardware facts;
this module is their only home. The head driver (:mod:`foveate.drivers.dynamixel_registers`
derives its small register map from it), ``foveate scan`` and the emulator
(``foveate.sim_backend``) all read it.

Each supported model is a :class:`ModelSpec`: the ordered tuple of :class:`Field` entries of
its control table (address, size, access, EEPROM/RAM area, factory default, documented
range, unit, signedness) plus the few model constants the firmware model needs (model
number, a plausible firmware version, encoder resolution, velocity unit).

Sources, the second source each table was checked against and every discrepancy found are
listed in ``docs/control_tables.md``. Conventions used throughout:

* ``default`` is ``None`` where the e-manual gives "-" (present values, goal values that the
  firmware initialises from the present state, model information, firmware version).
* ``minimum``/``maximum`` hold the documented *static* bounds. Where the e-manual gives a
  bound that is another register (``Goal Velocity``: ``-Velocity Limit(44) ~ Velocity
  Limit(44)``), the static bound stored is the documented maximum of that register and the
  ``unit`` text names the register that bounds the value at run time.
* ``signed`` is ``True`` for registers that hold a two's complement value. The Protocol 1.0
  speed/load registers use a direction bit (bit 10), not two's complement, so they are
  unsigned here.

The status error bits are hardware facts too: :class:`HardwareFault` (the Protocol 2.0
Hardware Error Status register), :class:`ErrorNumber` and :data:`ALERT_BIT` (the Protocol
2.0 status packet's error byte) and :class:`Protocol1ErrorBit` (the Protocol 1.0 status
packet's error byte); so are the values of the registers the scanner and the emulator
decode (:class:`OperatingMode`, the Baud Rate register's rates: :func:`baud_rate_bps`) and
the broadcast ID (:data:`BROADCAST_ID`).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import logging
import operator
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from foveate.control.errors import FoveateError

logger = logging.getLogger(__name__)

__all__ = [
    "ALERT_BIT",
    "BROADCAST_ID",
    "EEPROM",
    "ERROR_NUMBER_MASK",
    "MODELS",
    "P1_BAUD_RATES_HIGH",
    "P1_HARDWARE_BITS",
    "P1_REFUSAL_BITS",
    "P2_BAUD_RATES",
    "PROTOCOL1_FAULT_BITS",
    "RAM",
    "Access",
    "Area",
    "ErrorNumber",
    "Field",
    "HardwareFault",
    "MessageKeyError",
    "ModelSpec",
    "OperatingMode",
    "Protocol1ErrorBit",
    "UnknownFieldError",
    "UnknownModelError",
    "baud_rate_bps",
    "get_model",
    "model_by_number",
    "shared_field",
]


class Access(enum.StrEnum):
    """Who may write a field: read only, or read and write."""

    R = "R"
    RW = "RW"


class Area(enum.StrEnum):
    """Where a field lives: non-volatile EEPROM or RAM (reset at power-on / REBOOT)."""

    EEPROM = "EEPROM"
    RAM = "RAM"


EEPROM = Area.EEPROM
RAM = Area.RAM
_R, _RW = Access.R, Access.RW
_ACCESS_VALUES = tuple(Access)
_AREA_VALUES = tuple(Area)
_SIZES = (1, 2, 4)


class HardwareFault(enum.Enum):
    """Hardware errors; values are the Hardware Error Status bits (Protocol 2.0)."""

    INPUT_VOLTAGE = 0x01
    OVERHEATING = 0x04
    MOTOR_ENCODER = 0x08
    ELECTRICAL_SHOCK = 0x10
    OVERLOAD = 0x20


class Protocol1ErrorBit(enum.IntFlag):
    """Bits of the Protocol 1.0 status packet's error byte (bit 7 is always 0)."""

    INPUT_VOLTAGE = 0x01
    ANGLE_LIMIT = 0x02
    OVERHEATING = 0x04
    RANGE = 0x08
    CHECKSUM = 0x10
    OVERLOAD = 0x20
    INSTRUCTION = 0x40


#: The Protocol 1.0 error bit that reports each hardware fault it can report.
PROTOCOL1_FAULT_BITS: Mapping[HardwareFault, Protocol1ErrorBit] = MappingProxyType(
    {
        HardwareFault.INPUT_VOLTAGE: Protocol1ErrorBit.INPUT_VOLTAGE,
        HardwareFault.OVERHEATING: Protocol1ErrorBit.OVERHEATING,
        HardwareFault.OVERLOAD: Protocol1ErrorBit.OVERLOAD,
    }
)
#: Protocol 1.0 error bits that report a hardware state (input voltage, overheating,
#: overload) rather than a refused instruction.
P1_HARDWARE_BITS = functools.reduce(
    operator.or_, PROTOCOL1_FAULT_BITS.values(), Protocol1ErrorBit(0)
)
#: Protocol 1.0 error bits that mean "instruction refused" (the others of the error byte).
P1_REFUSAL_BITS = functools.reduce(operator.or_, Protocol1ErrorBit) & ~P1_HARDWARE_BITS


class ErrorNumber(enum.IntEnum):
    """Protocol 2.0 status error numbers (bits 0-6 of the error byte): why an instruction failed.

    The emulator's firmware refuses instructions with these numbers on either protocol
    (on Protocol 1.0 they map to :class:`Protocol1ErrorBit`).
    """

    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


#: Bits 0-6 of a Protocol 2.0 status packet's error byte: the :class:`ErrorNumber`.
ERROR_NUMBER_MASK = 0x7F
#: Bit 7 of a Protocol 2.0 status packet's error byte: a hardware error is latched.
ALERT_BIT = 0x80
#: The broadcast ID (both protocols): every servo executes the instruction.
BROADCAST_ID = 0xFE


class OperatingMode(enum.IntEnum):
    """Values of the Protocol 2.0 Operating Mode register."""

    CURRENT = 0
    VELOCITY = 1
    POSITION = 3
    EXTENDED_POSITION = 4
    CURRENT_BASED_POSITION = 5
    PWM = 16

    @property
    def label(self) -> str:
        """The mode as the e-manual names it, in lower case (``"current-based position"``)."""
        return self.name.lower().replace("current_based", "current-based").replace("_", " ")


#: Protocol 2.0 Baud Rate register values (X series, MX(2.0)) -> bps.
P2_BAUD_RATES: Mapping[int, int] = MappingProxyType(
    {
        0: 9600,
        1: 57600,
        2: 115200,
        3: 1_000_000,
        4: 2_000_000,
        5: 3_000_000,
        6: 4_000_000,
        7: 4_500_000,
    }
)
#: Protocol 1.0 Baud Rate register values above 249 (MX series) -> bps; values 0-249
#: select ``2 Mbps / (value + 1)``.
P1_BAUD_RATES_HIGH: Mapping[int, int] = MappingProxyType(
    {250: 2_250_000, 251: 2_500_000, 252: 3_000_000}
)


def baud_rate_bps(protocol: int, value: int) -> int | None:
    """The rate a Baud Rate register ``value`` selects on ``protocol``, or None if unknown."""
    if protocol == 2:
        return P2_BAUD_RATES.get(value)
    if 0 <= value <= 249:
        return round(2_000_000 / (value + 1))
    return P1_BAUD_RATES_HIGH.get(value)


class MessageKeyError(FoveateError, KeyError):
    """Base of our ``KeyError`` subclasses: ``str()`` is the message, not its quoted repr."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class UnknownModelError(MessageKeyError):
    """No control table is known for the requested model name or model number."""


class UnknownFieldError(MessageKeyError):
    """The model's control table has no field with the requested name."""


@dataclass(frozen=True)
class Field:
    """One entry of a control table.

    Attributes:
        name: canonical snake_case name, e.g. ``"goal_position"``.
        address: first byte of the field in the control table.
        size: width in bytes (1, 2 or 4); multi-byte values are little endian.
        access: :class:`Access` (``"R"`` read only or ``"RW"``).
        area: :class:`Area` (``"EEPROM"`` non-volatile or ``"RAM"``).
        default: factory default / power-on value, ``None`` where the e-manual gives "-".
        minimum: documented lower bound, ``None`` where no range is documented.
        maximum: documented upper bound, ``None`` where no range is documented.
        unit: human-readable unit, e.g. ``"0.229 rpm"``.
        signed: ``True`` where the register holds a two's complement value.
    """

    name: str
    address: int
    size: int
    access: Access
    area: Area
    default: int | None
    minimum: int | None
    maximum: int | None
    unit: str | None
    signed: bool


@dataclass(frozen=True)
class ModelSpec:
    """A servo model: its control table and the constants the firmware model needs.

    Construction checks the table's structure (sorted, non-overlapping, unique names, valid
    sizes/access/area, EEPROM before RAM, defaults inside the documented range) and raises
    ``ValueError`` naming the model and the offending field.
    """

    name: str
    protocol: int
    model_number: int
    firmware_version: int
    fields: tuple[Field, ...]
    ticks_per_rev: int
    position_span_deg: float
    velocity_unit_rpm: float
    supports_fast_sync_read: bool
    _by_name: Mapping[str, Field] = dataclasses.field(
        init=False, repr=False, compare=False, hash=False
    )
    _by_start: Mapping[int, Field] = dataclasses.field(
        init=False, repr=False, compare=False, hash=False
    )
    _by_byte: Mapping[int, Field] = dataclasses.field(
        init=False, repr=False, compare=False, hash=False
    )

    def __post_init__(self) -> None:
        _validate(self.name, self.protocol, self.fields)
        by_byte: dict[int, Field] = {}
        for f in self.fields:
            for a in range(f.address, f.address + f.size):
                by_byte[a] = f
        object.__setattr__(self, "_by_name", MappingProxyType({f.name: f for f in self.fields}))
        object.__setattr__(self, "_by_start", MappingProxyType({f.address: f for f in self.fields}))
        object.__setattr__(self, "_by_byte", MappingProxyType(by_byte))

    def field(self, name: str) -> Field:
        """Return the field called ``name``; raise :class:`UnknownFieldError` if absent."""
        try:
            return self._by_name[name]
        except KeyError:
            raise UnknownFieldError(
                f"model {self.name!r} has no control-table field {name!r}"
            ) from None

    def field_at(self, address: int) -> Field | None:
        """Return the field that starts at ``address``, or ``None``."""
        return self._by_start.get(address)

    def covering(self, address: int) -> Field | None:
        """Return the field whose bytes include ``address``, or ``None`` (reserved byte)."""
        return self._by_byte.get(address)

    @property
    def table_size(self) -> int:
        """One past the last byte of the last field (last address + size)."""
        last = self.fields[-1]
        return last.address + last.size


def _validate(model: str, protocol: int, fields: tuple[Field, ...]) -> None:
    if protocol not in (1, 2):
        raise ValueError(f"model {model!r}: protocol must be 1 or 2, got {protocol}")
    if not fields:
        raise ValueError(f"model {model!r}: control table is empty")
    names: set[str] = set()
    end = 0
    seen_ram = False
    for f in fields:
        where = f"model {model!r} field {f.name!r} at {f.address}"
        if f.name in names:
            raise ValueError(f"{where}: duplicate name")
        names.add(f.name)
        if f.size not in _SIZES:
            raise ValueError(f"{where}: size {f.size} not in {_SIZES}")
        if f.access not in _ACCESS_VALUES:
            raise ValueError(f"{where}: access {f.access!r} not in {_ACCESS_VALUES}")
        if f.area not in _AREA_VALUES:
            raise ValueError(f"{where}: area {f.area!r} not in {_AREA_VALUES}")
        if f.address < end:
            raise ValueError(f"{where}: overlaps or is out of order (previous end {end})")
        end = f.address + f.size
        if f.area == RAM:
            seen_ram = True
        elif seen_ram:
            raise ValueError(f"{where}: EEPROM field after a RAM field")
        if f.minimum is not None and f.maximum is not None and f.minimum > f.maximum:
            raise ValueError(f"{where}: minimum {f.minimum} > maximum {f.maximum}")
        if f.default is not None:
            if f.minimum is not None and f.default < f.minimum:
                raise ValueError(f"{where}: default {f.default} < minimum {f.minimum}")
            if f.maximum is not None and f.default > f.maximum:
                raise ValueError(f"{where}: default {f.default} > maximum {f.maximum}")
        bits = 8 * f.size
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if f.signed else (0, (1 << bits) - 1)
        for bound in (f.default, f.minimum, f.maximum):
            if bound is not None and not lo <= bound <= hi:
                raise ValueError(f"{where}: value {bound} does not fit {f.size} byte(s)")


def _f(
    name: str,
    address: int,
    size: int,
    access: Access,
    area: Area,
    default: int | None = None,
    minimum: int | None = None,
    maximum: int | None = None,
    unit: str | None = None,
    *,
    signed: bool = False,
) -> Field:
    return Field(name, address, size, access, area, default, minimum, maximum, unit, signed)


# --------------------------------------------------------------------------------------
# Protocol 2.0 tables (X series, MX(2.0)). They share one layout; the per-model values are
# passed in explicitly below, each from that model's e-manual page.
# --------------------------------------------------------------------------------------

_PULSE = "1 pulse (0.088 deg)"
_RPM = "0.229 rpm"


@dataclass(frozen=True)
class _P2Values:
    """Per-model values of a Protocol 2.0 table (see docs/control_tables.md)."""

    model_number: int
    baud_rate_max: int
    drive_mode_max: int
    protocol_type_min: int
    protocol_type_max: int
    temperature_limit: int
    max_voltage_limit: int
    min_voltage_limit: int
    voltage_min: int
    voltage_max: int
    current_limit: int | None  # None: the model has no current sensing (load instead)
    current_unit: str
    acceleration_limit: bool  # MX(2.0) keeps Acceleration Limit(40)
    velocity_limit: int
    velocity_limit_max: int
    external_ports: bool  # X540: External Port Mode/Data 1..3
    startup_configuration: bool
    pwm_slope: bool  # XL330: PWM Slope(62)
    shutdown: int
    velocity_i_gain: int
    velocity_p_gain: int
    position_d_gain: int
    position_i_gain: int
    position_p_gain: int
    present_load_range: int | None  # +-range of Present Load where the model has it
    backup_ready: bool
    indirect_count: int  # 28 or 56
    indirect_address_max: int


def _protocol2_fields(v: _P2Values) -> tuple[Field, ...]:
    e, r = EEPROM, RAM
    vmin, vmax = v.voltage_min, v.voltage_max
    vel = v.velocity_limit_max
    vel_unit = f"{_RPM} (bound: velocity_limit)"
    cur = v.current_limit or 0
    cur_unit = f"{v.current_unit} (bound: current_limit)"
    acc_unit = "214.577 rev/min^2 (velocity-based profile) or 1 ms (time-based profile)"
    pos_unit = f"{_PULSE} (position mode bound: min/max_position_limit)"
    out: list[Field] = [
        _f("model_number", 0, 2, _R, e, v.model_number),
        _f("model_information", 2, 4, _R, e),
        _f("firmware_version", 6, 1, _R, e),
        _f("id", 7, 1, _RW, e, 1, 0, 252),
        _f("baud_rate", 8, 1, _RW, e, 1, 0, v.baud_rate_max),
        _f("return_delay_time", 9, 1, _RW, e, 250, 0, 254, "2 us"),
        _f("drive_mode", 10, 1, _RW, e, 0, 0, v.drive_mode_max),
        _f("operating_mode", 11, 1, _RW, e, 3, 0, 16),
        # Range column says 0 ~ 252 with default 255; the description documents 253 ~ 255
        # as "secondary ID disabled", so the full 0 ~ 255 is stored.
        _f("secondary_id", 12, 1, _RW, e, 255, 0, 255),
        _f("protocol_type", 13, 1, _RW, e, 2, v.protocol_type_min, v.protocol_type_max),
        _f("homing_offset", 20, 4, _RW, e, 0, -1_044_479, 1_044_479, _PULSE, signed=True),
        _f("moving_threshold", 24, 4, _RW, e, 10, 0, 1023, _RPM),
        _f("temperature_limit", 31, 1, _RW, e, v.temperature_limit, 0, 100, "1 degC"),
        _f("max_voltage_limit", 32, 2, _RW, e, v.max_voltage_limit, vmin, vmax, "0.1 V"),
        _f("min_voltage_limit", 34, 2, _RW, e, v.min_voltage_limit, vmin, vmax, "0.1 V"),
        _f("pwm_limit", 36, 2, _RW, e, 885, 0, 885, "0.113 %"),
    ]
    if v.current_limit is not None:
        out.append(
            _f("current_limit", 38, 2, _RW, e, v.current_limit, 0, v.current_limit, v.current_unit)
        )
    if v.acceleration_limit:
        out.append(_f("acceleration_limit", 40, 4, _RW, e, 32767, 0, 32767, "214.577 rev/min^2"))
    out += [
        _f("velocity_limit", 44, 4, _RW, e, v.velocity_limit, 0, v.velocity_limit_max, _RPM),
        _f("max_position_limit", 48, 4, _RW, e, 4095, 0, 4095, _PULSE),
        _f("min_position_limit", 52, 4, _RW, e, 0, 0, 4095, _PULSE),
    ]
    if v.external_ports:
        out += [_f(f"external_port_mode_{i + 1}", 56 + i, 1, _RW, e, 3, 0, 3) for i in range(3)]
    if v.startup_configuration:
        out.append(_f("startup_configuration", 60, 1, _RW, e, 0, 0, 3))
    if v.pwm_slope:
        out.append(_f("pwm_slope", 62, 1, _RW, e, 140, 1, 255, "1.977 mV/ms"))
    out += [
        _f("shutdown", 63, 1, _RW, e, v.shutdown),
        _f("torque_enable", 64, 1, _RW, r, 0, 0, 1),
        _f("led", 65, 1, _RW, r, 0, 0, 1),
        _f("status_return_level", 68, 1, _RW, r, 2, 0, 2),
        _f("registered_instruction", 69, 1, _R, r, 0, 0, 1),
        _f("hardware_error_status", 70, 1, _R, r, 0),
        _f("velocity_i_gain", 76, 2, _RW, r, v.velocity_i_gain, 0, 16383),
        _f("velocity_p_gain", 78, 2, _RW, r, v.velocity_p_gain, 0, 16383),
        _f("position_d_gain", 80, 2, _RW, r, v.position_d_gain, 0, 16383),
        _f("position_i_gain", 82, 2, _RW, r, v.position_i_gain, 0, 16383),
        _f("position_p_gain", 84, 2, _RW, r, v.position_p_gain, 0, 16383),
        _f("feedforward_2nd_gain", 88, 2, _RW, r, 0, 0, 16383),
        _f("feedforward_1st_gain", 90, 2, _RW, r, 0, 0, 16383),
        # Range column: 1 ~ 127 (20 ms). 0 (documented as "disable, clear error") is stored
        # as the minimum so the default lies in range; the firmware itself writes -1 when
        # the watchdog expires.
        _f("bus_watchdog", 98, 1, _RW, r, 0, 0, 127, "20 ms (-1 = expired)", signed=True),
        _f("goal_pwm", 100, 2, _RW, r, None, -885, 885, "0.113 % (bound: pwm_limit)", signed=True),
    ]
    if v.current_limit is not None:
        out.append(_f("goal_current", 102, 2, _RW, r, None, -cur, cur, cur_unit, signed=True))
    out += [
        _f("goal_velocity", 104, 4, _RW, r, None, -vel, vel, vel_unit, signed=True),
        _f("profile_acceleration", 108, 4, _RW, r, 0, 0, 32767, acc_unit),
        _f("profile_velocity", 112, 4, _RW, r, 0, 0, 32767, f"{_RPM} or 1 ms (time-based)"),
        # Position mode: min_position_limit ~ max_position_limit (0 ~ 4,095).
        # Extended position mode: -1,048,575 ~ 1,048,575, the static bound stored here.
        _f("goal_position", 116, 4, _RW, r, None, -1_048_575, 1_048_575, pos_unit, signed=True),
        _f("realtime_tick", 120, 2, _R, r, None, 0, 32767, "1 ms"),
        _f("moving", 122, 1, _R, r, 0, 0, 1),
        _f("moving_status", 123, 1, _R, r, 0),
        _f("present_pwm", 124, 2, _R, r, None, None, None, "0.113 %", signed=True),
    ]
    if v.current_limit is not None:
        out.append(
            _f("present_current", 126, 2, _R, r, None, None, None, v.current_unit, signed=True)
        )
    else:
        lim = v.present_load_range
        lo = None if lim is None else -lim
        out.append(_f("present_load", 126, 2, _R, r, None, lo, lim, "0.1 %", signed=True))
    out += [
        _f("present_velocity", 128, 4, _R, r, None, None, None, _RPM, signed=True),
        _f("present_position", 132, 4, _R, r, None, None, None, _PULSE, signed=True),
        _f("velocity_trajectory", 136, 4, _R, r, None, None, None, _RPM, signed=True),
        _f("position_trajectory", 140, 4, _R, r, None, None, None, _PULSE, signed=True),
        _f("present_input_voltage", 144, 2, _R, r, None, None, None, "0.1 V"),
        _f("present_temperature", 146, 1, _R, r, None, None, None, "1 degC"),
    ]
    if v.backup_ready:
        out.append(_f("backup_ready", 147, 1, _R, r, None, 0, 1))
    if v.external_ports:
        out += [_f(f"external_port_data_{i + 1}", 152 + 2 * i, 2, _RW, r) for i in range(3)]
    out += _indirect(1, 28, 168, 224, v.indirect_address_max)
    if v.indirect_count == 56:
        out += _indirect(29, 56, 578, 634, v.indirect_address_max)
    elif v.indirect_count != 28:
        raise ValueError(f"unsupported indirect count {v.indirect_count}")
    return tuple(out)


def _indirect(first: int, last: int, addr0: int, data0: int, addr_max: int) -> list[Field]:
    """Indirect Address first..last (2 bytes each) then Indirect Data first..last (1 byte)."""
    n = last - first + 1
    addresses = [
        _f(f"indirect_address_{first + i}", addr0 + 2 * i, 2, _RW, RAM, data0 + i, 64, addr_max)
        for i in range(n)
    ]
    data = [_f(f"indirect_data_{first + i}", data0 + i, 1, _RW, RAM, 0, 0, 255) for i in range(n)]
    return addresses + data


_XM430_W350 = _P2Values(
    model_number=1020,
    baud_rate_max=7,
    drive_mode_max=13,
    protocol_type_min=1,
    protocol_type_max=2,
    temperature_limit=80,
    max_voltage_limit=160,
    min_voltage_limit=95,
    voltage_min=95,
    voltage_max=160,
    current_limit=1193,
    current_unit="2.69 mA",
    acceleration_limit=False,
    velocity_limit=200,
    velocity_limit_max=1023,
    external_ports=False,
    startup_configuration=True,
    pwm_slope=False,
    shutdown=52,
    velocity_i_gain=1920,
    velocity_p_gain=100,
    position_d_gain=0,
    position_i_gain=0,
    position_p_gain=800,
    present_load_range=None,
    backup_ready=True,
    indirect_count=56,
    indirect_address_max=661,
)

_XL430_W250 = dataclasses.replace(
    _XM430_W350,
    model_number=1060,
    temperature_limit=72,
    max_voltage_limit=140,
    min_voltage_limit=60,
    voltage_min=60,
    voltage_max=140,
    current_limit=None,
    velocity_limit=265,
    velocity_i_gain=1000,
    position_d_gain=4000,
    position_p_gain=640,
    present_load_range=1000,
)

_XM540_W270 = dataclasses.replace(
    _XM430_W350,
    model_number=1120,
    drive_mode_max=15,
    current_limit=2047,
    velocity_limit=128,
    external_ports=True,
)

_XL330_M288 = dataclasses.replace(
    _XM430_W350,
    model_number=1200,
    baud_rate_max=6,
    protocol_type_min=2,
    protocol_type_max=22,
    temperature_limit=70,
    max_voltage_limit=70,
    min_voltage_limit=35,
    voltage_min=31,
    voltage_max=70,
    current_limit=1750,
    current_unit="1 mA",
    velocity_limit=445,
    velocity_limit_max=2047,
    pwm_slope=True,
    shutdown=53,
    velocity_i_gain=1600,
    velocity_p_gain=180,
    position_p_gain=400,
    indirect_count=28,
    indirect_address_max=251,
)

_MX28_2 = dataclasses.replace(
    _XM430_W350,
    model_number=30,
    drive_mode_max=5,
    current_limit=None,
    acceleration_limit=True,
    velocity_limit=230,
    startup_configuration=False,
    position_p_gain=850,
    present_load_range=1000,
    backup_ready=False,
)


# --------------------------------------------------------------------------------------
# Protocol 1.0 tables.
# --------------------------------------------------------------------------------------


def _ax12a_fields() -> tuple[Field, ...]:
    e, r = EEPROM, RAM
    deg = "0.29 deg"
    speed_unit = "0.111 rpm (joint mode 0~1023; wheel mode 0.1 %, bit 10 = CW)"
    return (
        _f("model_number", 0, 2, _R, e, 12),
        _f("firmware_version", 2, 1, _R, e),
        _f("id", 3, 1, _RW, e, 1, 0, 253),
        _f("baud_rate", 4, 1, _RW, e, 1, 0, 254),
        _f("return_delay_time", 5, 1, _RW, e, 250, 0, 254, "2 us"),
        _f("cw_angle_limit", 6, 2, _RW, e, 0, 0, 1023, deg),
        _f("ccw_angle_limit", 8, 2, _RW, e, 1023, 0, 1023, deg),
        _f("temperature_limit", 11, 1, _RW, e, 70, None, None, "1 degC"),
        _f("min_voltage_limit", 12, 1, _RW, e, 60, 50, 160, "0.1 V"),
        _f("max_voltage_limit", 13, 1, _RW, e, 140, 50, 160, "0.1 V"),
        _f("max_torque", 14, 2, _RW, e, 1023, 0, 1023, "0.1 %"),
        _f("status_return_level", 16, 1, _RW, e, 2, 0, 2),
        _f("alarm_led", 17, 1, _RW, e, 36),
        _f("shutdown", 18, 1, _RW, e, 36),
        _f("torque_enable", 24, 1, _RW, r, 0, 0, 1),
        _f("led", 25, 1, _RW, r, 0, 0, 1),
        _f("cw_compliance_margin", 26, 1, _RW, r, 1, 0, 255, deg),
        _f("ccw_compliance_margin", 27, 1, _RW, r, 1, 0, 255, deg),
        _f("cw_compliance_slope", 28, 1, _RW, r, 32, 0, 254),
        _f("ccw_compliance_slope", 29, 1, _RW, r, 32, 0, 254),
        _f("goal_position", 30, 2, _RW, r, None, 0, 1023, f"{deg} (bound: cw/ccw_angle_limit)"),
        _f("moving_speed", 32, 2, _RW, r, None, 0, 2047, speed_unit),
        # Initial value "ADD 14&15": copied from max_torque at power-on.
        _f("torque_limit", 34, 2, _RW, r, 1023, 0, 1023, "0.1 % (initialised from max_torque)"),
        _f("present_position", 36, 2, _R, r, None, None, None, deg),
        _f("present_speed", 38, 2, _R, r, None, None, None, "0.111 rpm, bit 10 = CW"),
        _f("present_load", 40, 2, _R, r, None, None, None, "0.1 %, bit 10 = CW"),
        _f("present_voltage", 42, 1, _R, r, None, None, None, "0.1 V"),
        _f("present_temperature", 43, 1, _R, r, None, None, None, "1 degC"),
        _f("registered", 44, 1, _R, r, 0, 0, 1),
        _f("moving", 46, 1, _R, r, 0, 0, 1),
        _f("lock", 47, 1, _RW, r, 0, 0, 1),
        # "Can choose values from 0x20 to 0x3FF."
        _f("punch", 48, 2, _RW, r, 32, 32, 1023),
    )


def _mx28_fields() -> tuple[Field, ...]:
    e, r = EEPROM, RAM
    deg = "0.088 deg"
    pos_unit = f"{deg} (joint mode bound: cw/ccw_angle_limit)"
    speed_unit = "0.114 rpm (joint mode 0~1023; wheel mode bit 10 = CW)"
    return (
        _f("model_number", 0, 2, _R, e, 29),
        _f("firmware_version", 2, 1, _R, e),
        _f("id", 3, 1, _RW, e, 1, 0, 253),
        _f("baud_rate", 4, 1, _RW, e, 34, 0, 254),
        _f("return_delay_time", 5, 1, _RW, e, 250, 0, 254, "2 us"),
        _f("cw_angle_limit", 6, 2, _RW, e, 0, 0, 4095, deg),
        _f("ccw_angle_limit", 8, 2, _RW, e, 4095, 0, 4095, deg),
        _f("temperature_limit", 11, 1, _RW, e, 80, None, None, "1 degC"),
        _f("min_voltage_limit", 12, 1, _RW, e, 60, 50, 160, "0.1 V"),
        _f("max_voltage_limit", 13, 1, _RW, e, 160, 50, 160, "0.1 V"),
        _f("max_torque", 14, 2, _RW, e, 1023, 0, 1023, "0.1 %"),
        _f("status_return_level", 16, 1, _RW, e, 2, 0, 2),
        _f("alarm_led", 17, 1, _RW, e, 36),
        _f("shutdown", 18, 1, _RW, e, 36),
        _f("multi_turn_offset", 20, 2, _RW, e, 0, -24576, 24576, deg, signed=True),
        _f("resolution_divider", 22, 1, _RW, e, 1, 1, 4),
        _f("torque_enable", 24, 1, _RW, r, 0, 0, 1),
        _f("led", 25, 1, _RW, r, 0, 0, 1),
        _f("d_gain", 26, 1, _RW, r, 0, 0, 254),
        _f("i_gain", 27, 1, _RW, r, 0, 0, 254),
        _f("p_gain", 28, 1, _RW, r, 32, 0, 254),
        # Joint mode 0 ~ 4,095 within cw/ccw_angle_limit; multi-turn mode -28,672 ~ 28,672
        # (the static bound stored here).
        _f("goal_position", 30, 2, _RW, r, None, -28672, 28672, pos_unit, signed=True),
        _f("moving_speed", 32, 2, _RW, r, None, 0, 2047, speed_unit),
        _f("torque_limit", 34, 2, _RW, r, 1023, 0, 1023, "0.1 % (initialised from max_torque)"),
        _f("present_position", 36, 2, _R, r, None, None, None, deg, signed=True),
        _f("present_speed", 38, 2, _R, r, None, None, None, "0.114 rpm, bit 10 = CW"),
        _f("present_load", 40, 2, _R, r, None, None, None, "0.1 %, bit 10 = CW"),
        _f("present_voltage", 42, 1, _R, r, None, None, None, "0.1 V"),
        _f("present_temperature", 43, 1, _R, r, None, None, None, "1 degC"),
        _f("registered", 44, 1, _R, r, 0, 0, 1),
        _f("moving", 46, 1, _R, r, 0, 0, 1),
        _f("lock", 47, 1, _RW, r, 0, 0, 1),
        _f("punch", 48, 2, _RW, r, 0, 0, 1023),
        _f("goal_acceleration", 73, 1, _RW, r, 0, 0, 254, "8.583 deg/s^2"),
    )


def _build(specs: Iterable[ModelSpec]) -> Mapping[str, ModelSpec]:
    return MappingProxyType({s.name: s for s in specs})


MODELS: Mapping[str, ModelSpec] = _build(
    (
        ModelSpec(
            name="XM430-W350",
            protocol=2,
            model_number=1020,
            firmware_version=48,
            fields=_protocol2_fields(_XM430_W350),
            ticks_per_rev=4096,
            position_span_deg=360.0,
            velocity_unit_rpm=0.229,
            supports_fast_sync_read=True,
        ),
        ModelSpec(
            name="XL430-W250",
            protocol=2,
            model_number=1060,
            firmware_version=48,
            fields=_protocol2_fields(_XL430_W250),
            ticks_per_rev=4096,
            position_span_deg=360.0,
            velocity_unit_rpm=0.229,
            supports_fast_sync_read=True,
        ),
        ModelSpec(
            name="XM540-W270",
            protocol=2,
            model_number=1120,
            firmware_version=48,
            fields=_protocol2_fields(_XM540_W270),
            ticks_per_rev=4096,
            position_span_deg=360.0,
            velocity_unit_rpm=0.229,
            supports_fast_sync_read=True,
        ),
        ModelSpec(
            name="XL330-M288",
            protocol=2,
            model_number=1200,
            firmware_version=53,
            fields=_protocol2_fields(_XL330_M288),
            ticks_per_rev=4096,
            position_span_deg=360.0,
            velocity_unit_rpm=0.229,
            supports_fast_sync_read=True,
        ),
        ModelSpec(
            name="MX-28(2.0)",
            protocol=2,
            model_number=30,
            firmware_version=45,
            fields=_protocol2_fields(_MX28_2),
            ticks_per_rev=4096,
            position_span_deg=360.0,
            velocity_unit_rpm=0.229,
            supports_fast_sync_read=False,
        ),
        ModelSpec(
            name="AX-12A",
            protocol=1,
            model_number=12,
            firmware_version=24,
            fields=_ax12a_fields(),
            ticks_per_rev=1024,
            position_span_deg=300.0,
            velocity_unit_rpm=0.111,
            supports_fast_sync_read=False,
        ),
        ModelSpec(
            name="MX-28",
            protocol=1,
            model_number=29,
            firmware_version=41,
            fields=_mx28_fields(),
            ticks_per_rev=4096,
            position_span_deg=360.0,
            velocity_unit_rpm=0.114,
            supports_fast_sync_read=False,
        ),
    )
)
"""All supported models by name."""

_BY_NUMBER: Mapping[tuple[int, int], ModelSpec] = MappingProxyType(
    {(s.protocol, s.model_number): s for s in MODELS.values()}
)


def get_model(name: str) -> ModelSpec:
    """Return the model called ``name``; raise :class:`UnknownModelError` listing known names."""
    try:
        return MODELS[name]
    except KeyError:
        known = ", ".join(MODELS)
        raise UnknownModelError(f"unknown servo model {name!r}; known models: {known}") from None


def model_by_number(protocol: int, model_number: int) -> ModelSpec:
    """Return the model that answers PING with ``model_number`` on ``protocol`` (1 or 2).

    Raises :class:`UnknownModelError` naming the protocol and number if none is known.
    """
    try:
        return _BY_NUMBER[(protocol, model_number)]
    except KeyError:
        known = ", ".join(f"{s.name} (protocol {p}, {n})" for (p, n), s in _BY_NUMBER.items())
        raise UnknownModelError(
            f"no servo model with model number {model_number} on protocol {protocol}; "
            f"known: {known}"
        ) from None


def shared_field(specs: Iterable[ModelSpec], name: str) -> Field:
    """The field ``name`` of the first of ``specs``, checked to be the same on all of them.

    Raises ``ValueError`` naming the model whose address or size differs (and
    :class:`UnknownFieldError` if a model lacks the field).
    """
    models = list(specs)
    if not models:
        raise ValueError(f"no models to take field {name!r} from")
    first = models[0].field(name)
    for spec in models[1:]:
        other = spec.field(name)
        if (other.address, other.size) != (first.address, first.size):
            raise ValueError(f"{spec.name}: {name} differs from {models[0].name}")
    return first
