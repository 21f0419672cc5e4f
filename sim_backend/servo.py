"""The per-servo firmware model: register memory, instruction semantics, physics, protections.

:class:`EmulatedServo` behaves like the firmware of one Dynamixel behind the bus: it keeps
the control table of its :class:`~foveate.sim_backend.control_tables.ModelSpec`, answers
READ / WRITE / REG_WRITE / ACTION / FACTORY_RESET / REBOOT / CLEAR with the firmware's
errors (:class:`ServoError` carrying a protocol-neutral :class:`ErrorKind`), and moves a
simulated shaft with the profile generator of :mod:`foveate.sim_backend.motion`. The
physics is advanced lazily to ``clock.now_s()`` on every call, in closed form (events such
as a watchdog expiry or an overheating shutdown are found exactly between calls).

Semantics chosen, following the ROBOTIS e-manual (X series control tables, Protocol 2.0
and 1.0 pages); where the manual is silent the choice is marked *(model)*:

Memory
    * Registers start at the table defaults; model number and firmware version come from
      the :class:`ModelSpec`.
    * READ of any range inside the table succeeds; bytes of reserved gaps read as 0 (as
      real X servos do), a part of a multi-byte field reads those bytes. A range that runs
      past the end of the table (or has length 0) is refused with ACCESS (Protocol 2.0
      "Access Error: read from an address that is not defined").
    * WRITE: a byte that belongs to no field, or a read-only field → ACCESS; an EEPROM
      field while Torque Enable is 1 (2.0) or while Lock is 1 (1.0) → ACCESS; a write that
      covers only part of a multi-byte field → DATA_LENGTH (the e-manual's "Data Length
      Error: ... attempt to only use 2 bytes of an item that has been defined as 4
      bytes"); a value outside the documented range → DATA_RANGE; a goal outside its limit
      register (Goal Position outside Min/Max Position Limit in Position Control Mode,
      \\|Goal Velocity\\| > Velocity Limit, \\|Goal Current\\| > Current Limit, \\|Goal PWM\\| >
      PWM Limit; 1.0: Goal Position outside the CW/CCW Angle Limits in joint mode) →
      DATA_LIMIT (the bus maps it to the Angle Limit bit in 1.0). A block write covering
      several fields is atomic: it is validated as a whole (limits against the values of
      the same block) and nothing is written if any field fails.
    * Writing Torque Enable = 1 while a shutdown error is latched → RESULT_FAIL *(model;
      the manual only says REBOOT is the only way back)*.
    * Profile Velocity above Velocity Limit is accepted and clipped to it *(model)*.
    * Indirect Address/Data: READ and WRITE of Indirect Data n act on the byte at the
      address held by Indirect Address n (writes are validated like direct writes).
Operating modes (2.0)
    Velocity (1), Position (3), Extended Position (4), Current-based Position (5, moves like
    4; the current limit is not modelled), Current (0) and PWM (16). Current and PWM modes
    accelerate (motor acceleration) toward a speed proportional to Goal Current / Current
    Limit resp. Goal PWM / PWM Limit, times the Velocity Limit *(model)*. Changing the
    operating mode to Position Control resets the multi-turn count so Present Position is
    within one turn. Drive Mode bit 0 (reverse): registers count the other way (Present
    Position = 2048 − (raw − 2048)); bit 2 (time-based profile); bit 3 (torque on by goal
    update) turns the torque on when a goal is written with torque off. Startup
    Configuration bit 0 turns the torque on after a reboot (bit 1, backup restore, is not
    modelled). MX-28(2.0): Profile Acceleration above Acceleration Limit → DATA_LIMIT.
Physics
    The shaft follows the profile exactly (ideal tracking; the Following Error bit is
    never set). Present Position = round(raw ticks) + Homing Offset, 4096 ticks/rev (AX:
    1024 over 300°); Position/Velocity Trajectory equal the present values. Profile
    acceleration 0 ("infinite") means :data:`STEP_ACCELERATION_RAD_S2`; profile velocity 0
    means the Velocity Limit. On Torque Enable → 1 in a position mode, Goal Position is
    set to Present Position (the shaft holds). Torque off: goals are accepted but do not
    move the shaft, which coasts to rest at :data:`COAST_DECELERATION_RAD_S2`. Present
    Current = (J·α + load torque)/Kt while torque is on (0 off), with ±1 LSB seeded noise;
    Present Load (models without current sensing) is the same torque in 0.1 % of stall
    torque. Temperature is first-order toward ambient + K·I² (time constant
    :data:`THERMAL_TIME_CONSTANT_S`); crossing Temperature Limit latches Overheating.
    Input voltage outside Min/Max Voltage Limit latches Input Voltage; a load torque above
    the stall torque for :data:`OVERLOAD_DETECT_S` with torque on latches Overload.
    Moving = \\|Present Velocity\\| > Moving Threshold; Moving Status bit 0 in-position
    (profile finished and \\|goal − present\\| ≤ 1 tick in position modes, velocity reached in
    velocity mode), bit 1 profile ongoing, bit 3 following error (never), bits 4-5 profile
    type. Realtime Tick counts ms since boot, wrapping at 32767.
Bus Watchdog (2.0)
    Active with Torque Enable = 1 and a value ≥ 1 (units of 20 ms); every packet addressed
    to the servo (unicast to its ID or broadcast; the bus reports each one through
    :meth:`EmulatedServo.note_packet`) restarts it, as does a write to it or to Torque
    Enable. On expiry the servo stops with Profile Velocity/Acceleration taken as 0 (fast
    stop, holds position; the goal registers keep their values), the register reads −1,
    and writes of Goal PWM, Goal Current, Goal Velocity or Goal Position are refused with
    DATA_RANGE until 0 is written to Bus Watchdog (writing another value while in error
    leaves the error).
Hardware errors
    A fault sets its bit in Hardware Error Status (1.0: the status error byte); if the same
    bit is set in Shutdown, torque goes off. :attr:`EmulatedServo.alert` is True while any
    bit is latched. Only :meth:`EmulatedServo.reboot` (or a factory reset) clears them.
    Protocol 1.0 has no bits for Motor Encoder and Electrical Shock: injecting them raises
    :class:`UnsupportedFaultError`.
REBOOT / FACTORY_RESET / CLEAR / REG_WRITE
    REBOOT restores the RAM area to defaults (EEPROM kept), clears latched errors and the
    multi-turn count, cuts the torque (the shaft coasts) and keeps the servo busy for
    :data:`REBOOT_DURATION_S` *(model: the manual gives no figure)*; the bus must stay
    silent while ``clock.now_s() < busy_until_s``. FACTORY_RESET 0xFF resets everything,
    0x01 all but ID, 0x02 all but ID and Baud Rate, then reboots; other modes →
    DATA_RANGE. CLEAR with parameters ``01 44 58 4C 22`` resets the multi-turn count
    (Present Position within one turn); refused with RESULT_FAIL while moving, other
    parameters → DATA_RANGE. REG_WRITE validates like WRITE, stores the block and sets
    Registered Instruction to 1; ACTION applies it (validated again) and clears it; ACTION
    with nothing registered → INSTRUCTION.
Protocol 1.0 (AX-12A, MX-28)
    Joint mode unless both angle limits are 0 (wheel mode: Moving Speed bits 0-9
    magnitude, bit 10 = CW); MX-28 with both limits 4095 is multi-turn (Goal Position
    −28672…28672, Multi Turn Offset added like a homing offset; Resolution Divider is not
    modelled). Moving Speed 0 in joint mode means the motor's no-load speed. Writing Goal
    Position (or Moving Speed in wheel mode) turns the torque on *(model, as AX servos
    are observed to do)*. Speed unit from the model (AX 0.111 rpm, MX 0.114 rpm); Goal
    Acceleration (MX) 8.583 °/s², 0 = motor acceleration. EEPROM writes are refused only
    while Lock is 1 (Lock is RAM, so a reboot clears it). Present Position in wheel mode
    reads within one turn.
"""

from __future__ import annotations

import enum
import logging
import math
import random
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass

from foveate.drivers.interfaces import Clock
from foveate.sim_backend.control_tables import Field, ModelSpec
from foveate.sim_backend.motion import (
    ProfileType,
    Segment,
    Trajectory,
    first_order_crossing_s,
    first_order_value,
    hold,
    plan_position,
    plan_time_based,
    plan_velocity,
)

logger = logging.getLogger(__name__)

__all__ = [
    "COAST_DECELERATION_RAD_S2",
    "OVERLOAD_DETECT_S",
    "REBOOT_DURATION_S",
    "STEP_ACCELERATION_RAD_S2",
    "THERMAL_TIME_CONSTANT_S",
    "EmulatedServo",
    "ErrorKind",
    "HardwareFault",
    "MotorParams",
    "ServoError",
    "UnsupportedFaultError",
    "protocol1_error_bit",
]

#: Acceleration used where the e-manual says "infinite" (profile acceleration 0, steps).
STEP_ACCELERATION_RAD_S2 = 400.0
#: Deceleration of the free shaft after torque off (friction of the gear train).
COAST_DECELERATION_RAD_S2 = 60.0
#: How long the servo is silent after REBOOT / FACTORY_RESET.
REBOOT_DURATION_S = 0.5
#: Thermal time constant of the motor/housing.
THERMAL_TIME_CONSTANT_S = 120.0
#: Steady-state temperature rise at the stall current.
THERMAL_RISE_AT_STALL_C = 60.0
#: Time a load above the stall torque must persist before Overload latches.
OVERLOAD_DETECT_S = 1.0
#: Acceleration of the Current/PWM control modes towards their target speed.
OPEN_LOOP_ACCELERATION_RAD_S2 = 100.0

_RPM_TO_RAD_S = 2.0 * math.pi / 60.0
_REV_MIN2_TO_RAD_S2 = 2.0 * math.pi / 3600.0
_TICK_WRAP = 32768
_CLEAR_MULTI_TURN = bytes((0x01, 0x44, 0x58, 0x4C, 0x22))
_GOAL_FIELDS_2 = ("goal_pwm", "goal_current", "goal_velocity", "goal_position")
_POSITION_MODES = frozenset({3, 4, 5})


class ErrorKind(enum.Enum):
    """Protocol-neutral instruction errors; values are the Protocol 2.0 error numbers."""

    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


class ServoError(Exception):
    """An instruction the firmware refuses; ``kind`` says which error the status carries."""

    def __init__(self, kind: ErrorKind, message: str) -> None:
        super().__init__(f"{kind.name}: {message}")
        self.kind = kind


class UnsupportedFaultError(ValueError):
    """A hardware fault that the servo's protocol cannot report."""


class HardwareFault(enum.Enum):
    """Hardware errors; values are the Hardware Error Status bits (2.0)."""

    INPUT_VOLTAGE = 0x01
    OVERHEATING = 0x04
    MOTOR_ENCODER = 0x08
    ELECTRICAL_SHOCK = 0x10
    OVERLOAD = 0x20


# Protocol 1.0 error byte bits for the faults it can report.
_P1_FAULT_BITS = {
    HardwareFault.INPUT_VOLTAGE: 0x01,
    HardwareFault.OVERHEATING: 0x04,
    HardwareFault.OVERLOAD: 0x20,
}

_P1_KIND_BITS = {
    ErrorKind.RESULT_FAIL: 0x40,
    ErrorKind.INSTRUCTION: 0x40,
    ErrorKind.CRC: 0x10,
    ErrorKind.DATA_RANGE: 0x08,
    ErrorKind.DATA_LENGTH: 0x08,
    ErrorKind.DATA_LIMIT: 0x02,
    ErrorKind.ACCESS: 0x08,
}


def protocol1_error_bit(kind: ErrorKind) -> int:
    """The Protocol 1.0 status error bit for a refused instruction of this kind."""
    return _P1_KIND_BITS[kind]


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

_FLOAT_RE = re.compile(r"[-+]?\d+(?:\.\d+)?")


def _unit_value(field: Field | None, default: float) -> float:
    """First number in the field's unit text (e.g. "2.69 mA" → 2.69), else ``default``."""
    if field is None or not field.unit:
        return default
    m = _FLOAT_RE.search(field.unit)
    if m is None:
        return default
    value = float(m.group(0))
    return value if value > 0 else default


def _round(x: float) -> int:
    return math.floor(x + 0.5)


class EmulatedServo:
    """The firmware model of one Dynamixel servo (see the module docstring for semantics).

    ``seed`` fixes the measurement noise; with a :class:`~foveate.sim_backend.clock.SimClock`
    the whole behaviour is reproducible. ``initial_angle_rad`` is the shaft angle at power
    on (0 = centre tick).
    """

    def __init__(
        self,
        model: ModelSpec,
        servo_id: int,
        clock: Clock,
        *,
        seed: int = 0,
        initial_angle_rad: float = 0.0,
    ) -> None:
        id_field = {f.name: f for f in model.fields}.get("id")
        top = id_field.maximum if id_field is not None and id_field.maximum is not None else 252
        if not 0 <= servo_id <= top:
            raise ValueError(f"servo id {servo_id} out of range 0..{top} for {model.name}")
        self.model = model
        self._clock = clock
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self._motor = _MOTORS.get(model.name, _DEFAULT_MOTOR)
        self._fields = {f.name: f for f in model.fields}
        self._indirect = self._build_indirect_map()
        self._mem = bytearray(model.table_size)
        self._fill_defaults(keep=())
        if "id" in self._fields:
            self._set("id", servo_id)
        self._initial_servo_id = servo_id
        now = clock.now_s()
        self._t = now
        self._boot_s = now
        self.busy_until_s = now
        self._traj: Trajectory = hold(now, initial_angle_rad)
        self._profile_type = ProfileType.STEP
        self._turn_offset_ticks = 0
        self._hw_bits = 0
        self._voltage_v = 12.0
        self._ambient_c = 25.0
        self._temp_c = 25.0
        self._load_nm = 0.0
        self._overload_since_s: float | None = None
        self._wd_last_s = now
        self._wd_error = False
        self._pending: tuple[int, bytes] | None = None
        self._torque_on_s: float | None = None
        self._dirty = True
        self._refresh_t = now
        self._reset_turns()
        self._refresh()
        self._goal_from_present()

    # ------------------------------------------------------------------ properties

    @property
    def id(self) -> int:
        """Current ID (from the ID register)."""
        with self._lock:
            return self._get("id")

    @property
    def protocol(self) -> int:
        """Protocol version of the firmware (1 or 2)."""
        return self.model.protocol

    @property
    def status_return_level(self) -> int:
        """Status Return Level register (0 PING only, 1 also READ, 2 all)."""
        with self._lock:
            return self._get("status_return_level") if self._has("status_return_level") else 2

    @property
    def return_delay_s(self) -> float:
        """Return Delay Time in seconds (register in 2 µs units)."""
        with self._lock:
            return 2e-6 * self._get("return_delay_time") if self._has("return_delay_time") else 0.0

    @property
    def alert(self) -> bool:
        """True while any hardware error is latched (the 2.0 status Alert bit)."""
        with self._lock:
            self._advance()
            return self._hw_bits != 0

    @property
    def hardware_error_bits(self) -> int:
        """Latched hardware error bits (Hardware Error Status layout)."""
        with self._lock:
            self._advance()
            return self._hw_bits

    @property
    def torque_enabled(self) -> bool:
        """Torque Enable register as a bool."""
        with self._lock:
            self._advance()
            return self._get("torque_enable") == 1

    @property
    def watchdog_error(self) -> bool:
        """True while the Bus Watchdog has expired and not been cleared."""
        with self._lock:
            self._advance()
            return self._wd_error

    @property
    def temperature_c(self) -> float:
        """Internal temperature (unrounded)."""
        with self._lock:
            self._advance()
            return self._temp_c

    def protocol1_error_bits(self) -> int:
        """Protocol 1.0 status error bits from the latched state (voltage, heat, overload)."""
        with self._lock:
            self._advance()
            bits = 0
            for fault, bit in _P1_FAULT_BITS.items():
                if self._hw_bits & fault.value:
                    bits |= bit
            return bits

    # ------------------------------------------------------------------ instructions

    def note_packet(self) -> None:
        """An instruction packet addressed to this servo arrived: restart the bus watchdog."""
        with self._lock:
            self._advance()
            self._wd_last_s = self._t

    def ping(self) -> tuple[int, int]:
        """(model number, firmware version) as PING reports them."""
        with self._lock:
            self._advance()
            return self.model.model_number, self.model.firmware_version

    def read(self, address: int, length: int) -> bytes:
        """READ ``length`` bytes from ``address`` (see module docstring for the rules)."""
        with self._lock:
            self._advance()
            if length <= 0 or address < 0 or address + length > len(self._mem):
                raise ServoError(
                    ErrorKind.ACCESS,
                    f"servo {self.id} ({self.model.name}): read {address}+{length} is outside "
                    f"the control table (size {len(self._mem)})",
                )
            if self._dirty or self._t != self._refresh_t:
                self._refresh()
            out = bytearray(self._mem[address : address + length])
            for i in range(length):
                target = self._indirect_target(address + i)
                if target is not None:
                    out[i] = self._mem[target] if 0 <= target < len(self._mem) else 0
            return bytes(out)

    def write(self, address: int, data: bytes) -> None:
        """WRITE ``data`` at ``address``; atomic; raises :class:`ServoError` if refused."""
        with self._lock:
            self._advance()
            self._write_block(address, bytes(data), apply=True)

    def read_field(self, name: str) -> int:
        """Value of one register by its canonical name (a READ of that field)."""
        f = self.model.field(name)
        return int.from_bytes(self.read(f.address, f.size), "little", signed=f.signed)

    def write_field(self, name: str, value: int) -> None:
        """WRITE one register by its canonical name (same checks as :meth:`write`)."""
        f = self.model.field(name)
        bits = 8 * f.size
        if f.signed:
            raw = int(value).to_bytes(f.size, "little", signed=True)
        else:
            raw = (int(value) & ((1 << bits) - 1)).to_bytes(f.size, "little")
        self.write(f.address, raw)

    def reg_write(self, address: int, data: bytes) -> None:
        """REG_WRITE: validate and store the write until ACTION."""
        with self._lock:
            self._advance()
            self._write_block(address, bytes(data), apply=False)
            self._pending = (address, bytes(data))
            self._set_if("registered_instruction", 1)
            self._set_if("registered", 1)

    def action(self) -> None:
        """ACTION: apply the registered write."""
        with self._lock:
            self._advance()
            if self._pending is None:
                raise ServoError(
                    ErrorKind.INSTRUCTION, f"servo {self.id}: ACTION without a REG_WRITE"
                )
            address, data = self._pending
            self._pending = None
            self._set_if("registered_instruction", 0)
            self._set_if("registered", 0)
            self._write_block(address, data, apply=True)

    def factory_reset(self, mode: int) -> None:
        """FACTORY_RESET: 0xFF all, 0x01 all but ID, 0x02 all but ID and baud rate."""
        with self._lock:
            self._advance()
            keep: tuple[str, ...]
            if mode == 0xFF:
                keep = ()
            elif mode == 0x01:
                keep = ("id",)
            elif mode == 0x02:
                keep = ("id", "baud_rate")
            else:
                raise ServoError(
                    ErrorKind.DATA_RANGE, f"servo {self.id}: factory reset mode 0x{mode:02X}"
                )
            logger.info("servo %d (%s): factory reset 0x%02X", self.id, self.model.name, mode)
            self._fill_defaults(keep=keep)
            self._do_reboot()

    def reboot(self) -> None:
        """REBOOT: RAM to defaults, errors cleared, silent for :data:`REBOOT_DURATION_S`."""
        with self._lock:
            self._advance()
            logger.info("servo %d (%s): reboot", self.id, self.model.name)
            eeprom = [f for f in self.model.fields if f.area == "EEPROM"]
            saved = {f.name: self._get(f.name) for f in eeprom}
            self._fill_defaults(keep=())
            for name, value in saved.items():
                self._set(name, value)
            self._do_reboot()

    def clear(self, params: bytes) -> None:
        """CLEAR: ``01 44 58 4C 22`` resets the multi-turn count (refused while moving)."""
        with self._lock:
            self._advance()
            if bytes(params) != _CLEAR_MULTI_TURN:
                raise ServoError(
                    ErrorKind.DATA_RANGE, f"servo {self.id}: CLEAR parameters {params.hex()}"
                )
            if self._traj.ongoing(self._t) or abs(self._state().velocity_rad_s) > 1e-6:
                raise ServoError(ErrorKind.RESULT_FAIL, f"servo {self.id}: CLEAR while moving")
            self._reset_turns()
            if self._torque() and self._mode() in _POSITION_MODES:
                self._replan_hold_here()
            self._refresh()

    def inject_hardware_fault(self, fault: HardwareFault) -> None:
        """Latch a hardware error as if the firmware had detected it now."""
        with self._lock:
            self._advance()
            if self.protocol == 1 and fault not in _P1_FAULT_BITS:
                raise UnsupportedFaultError(
                    f"servo {self.id} ({self.model.name}): Protocol 1.0 cannot report {fault.name}"
                )
            self._latch(fault)

    def set_environment(
        self,
        *,
        input_voltage_v: float | None = None,
        ambient_temperature_c: float | None = None,
        load_torque_nm: float | None = None,
    ) -> None:
        """Change supply voltage, ambient temperature or the external load torque."""
        with self._lock:
            self._advance()
            if input_voltage_v is not None:
                self._voltage_v = float(input_voltage_v)
                self._check_voltage()
            if ambient_temperature_c is not None:
                self._ambient_c = float(ambient_temperature_c)
            if load_torque_nm is not None:
                self._load_nm = float(load_torque_nm)
                self._update_overload_watch()
            self._refresh()

    def advance(self) -> None:
        """Bring the physics up to ``clock.now_s()`` (every other method does it too)."""
        with self._lock:
            self._advance()

    def output_angle_rad(self) -> float:
        """Physical shaft angle (0 = centre tick, increasing with ticks in normal mode)."""
        with self._lock:
            self._advance()
            return self._state().position_rad

    def output_velocity_rad_s(self) -> float:
        """Physical shaft angular velocity."""
        with self._lock:
            self._advance()
            return self._state().velocity_rad_s

    def __repr__(self) -> str:
        return f"EmulatedServo({self.model.name!r}, id={self._get('id')})"

    # ------------------------------------------------------------------ registers

    def _has(self, name: str) -> bool:
        return name in self._fields

    def _get(self, name: str) -> int:
        f = self._fields[name]
        raw = bytes(self._mem[f.address : f.address + f.size])
        return int.from_bytes(raw, "little", signed=f.signed)

    def _get_or(self, name: str, default: int) -> int:
        return self._get(name) if name in self._fields else default

    def _set(self, name: str, value: int) -> None:
        f = self._fields[name]
        self._mem[f.address : f.address + f.size] = self._encode(f, value)

    def _set_if(self, name: str, value: int) -> None:
        if name in self._fields:
            self._set(name, value)

    @staticmethod
    def _encode(f: Field, value: int) -> bytes:
        bits = 8 * f.size
        if f.signed:
            lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
        else:
            lo, hi = 0, (1 << bits) - 1
            if value < 0:  # two's complement bit pattern (e.g. -1 in an unsigned byte)
                value &= hi
        value = max(lo, min(hi, int(value)))
        return value.to_bytes(f.size, "little", signed=f.signed)

    def _fill_defaults(self, keep: tuple[str, ...]) -> None:
        saved = {n: self._get(n) for n in keep if n in self._fields}
        for f in self.model.fields:
            self._set(f.name, f.default if f.default is not None else 0)
        self._set_if("model_number", self.model.model_number)
        self._set_if("firmware_version", self.model.firmware_version)
        for n, v in saved.items():
            self._set(n, v)

    def _build_indirect_map(self) -> dict[int, Field]:
        """Byte address of each Indirect Data field → its Indirect Address field."""
        out: dict[int, Field] = {}
        for f in self.model.fields:
            if f.name.startswith("indirect_data_"):
                a = self._fields.get("indirect_address_" + f.name[len("indirect_data_") :])
                if a is not None:
                    for i in range(f.size):
                        out[f.address + i] = a
        return out

    def _indirect_target(self, address: int) -> int | None:
        a = self._indirect.get(address)
        if a is None:
            return None
        return self._get(a.name)

    # ------------------------------------------------------------------ write path

    def _err(self, kind: ErrorKind, text: str) -> ServoError:
        return ServoError(kind, f"servo {self._get('id')} ({self.model.name}): {text}")

    def _fields_of_block(self, address: int, length: int) -> list[Field]:
        end = address + length
        if length <= 0:
            raise self._err(ErrorKind.DATA_LENGTH, f"write of {length} bytes at {address}")
        if address < 0 or end > len(self._mem):
            raise self._err(
                ErrorKind.ACCESS,
                f"write {address}+{length} is outside the control table (size {len(self._mem)})",
            )
        fields: list[Field] = []
        a = address
        while a < end:
            f = self.model.covering(a)
            if f is None:
                raise self._err(ErrorKind.ACCESS, f"address {a} is not defined")
            if f.address < address or f.address + f.size > end:
                raise self._err(
                    ErrorKind.DATA_LENGTH,
                    f"write {address}+{length} covers only part of {f.name} ({f.address}+{f.size})",
                )
            fields.append(f)
            a = f.address + f.size
        return fields

    def _resolve_indirect(self, address: int, data: bytes) -> list[tuple[int, bytes]]:
        """Split a write into direct blocks, following Indirect Data redirections."""
        blocks: list[tuple[int, bytearray]] = []
        for i, byte in enumerate(data):
            a = address + i
            target = self._indirect_target(a)
            dest = target if target is not None else a
            if blocks and blocks[-1][0] + len(blocks[-1][1]) == dest:
                blocks[-1][1].append(byte)
            else:
                blocks.append((dest, bytearray((byte,))))
        return [(a, bytes(b)) for a, b in blocks]

    def _write_block(self, address: int, data: bytes, *, apply: bool) -> None:
        if not data:
            raise self._err(ErrorKind.DATA_LENGTH, f"empty write at {address}")
        if address < 0 or address + len(data) > len(self._mem):
            raise self._err(
                ErrorKind.ACCESS,
                f"write {address}+{len(data)} is outside the control table (size {len(self._mem)})",
            )
        blocks = self._resolve_indirect(address, data)
        values: dict[str, int] = {}
        for addr, chunk in blocks:
            for f in self._fields_of_block(addr, len(chunk)):
                off = f.address - addr
                raw = chunk[off : off + f.size]
                values[f.name] = int.from_bytes(raw, "little", signed=f.signed)
        self._validate(values)
        if not apply:
            return
        old = {n: self._get(n) for n in values}
        for name, value in values.items():
            self._set(name, value)
        self._after_write(values, old)

    def _eeprom_locked(self) -> bool:
        if self.protocol == 2:
            return self._get_or("torque_enable", 0) == 1
        return self._get_or("lock", 0) == 1

    def _validate(self, values: dict[str, int]) -> None:
        def new(name: str, default: int = 0) -> int:
            if name in values:
                return values[name]
            return self._get(name) if name in self._fields else default

        locked = self._eeprom_locked()
        for name, value in values.items():
            f = self._fields[name]
            if f.access != "RW":
                raise self._err(ErrorKind.ACCESS, f"{name} is read-only")
            if f.area == "EEPROM" and locked:
                why = "torque is on" if self.protocol == 2 else "Lock is set"
                raise self._err(ErrorKind.ACCESS, f"{name} is in EEPROM and {why}")
            if self.protocol == 1 and name == "lock" and value == 0 and self._get("lock") == 1:
                raise self._err(ErrorKind.ACCESS, "Lock can only be cleared by power off")
        if self.protocol == 2:
            self._validate2(values, new)
        else:
            self._validate1(values, new)

    def _static_range(self, name: str, value: int) -> None:
        f = self._fields[name]
        if f.minimum is not None and value < f.minimum:
            raise self._err(ErrorKind.DATA_RANGE, f"{name}={value} below {f.minimum}")
        if f.maximum is not None and value > f.maximum:
            raise self._err(ErrorKind.DATA_RANGE, f"{name}={value} above {f.maximum}")

    def _valid_modes(self) -> set[int]:
        modes = {1, 3, 4, 16}
        if self._has("goal_current"):
            modes |= {0, 5}
        return modes

    def _validate2(self, values: dict[str, int], new: Callable[..., int]) -> None:
        if self._wd_error:
            for name in values:
                if name in _GOAL_FIELDS_2:
                    raise self._err(
                        ErrorKind.DATA_RANGE, f"{name} is read-only after a bus watchdog error"
                    )
        time_based = bool(new("drive_mode") & 0x04)
        for name, value in values.items():
            if name == "goal_position":
                mode = new("operating_mode", 3)
                if mode == 3:
                    lo, hi = new("min_position_limit"), new("max_position_limit", 4095)
                    if not lo <= value <= hi:
                        raise self._err(
                            ErrorKind.DATA_LIMIT,
                            f"goal_position={value} outside position limits [{lo}, {hi}]",
                        )
                elif abs(value) > 1_048_575:
                    raise self._err(ErrorKind.DATA_RANGE, f"goal_position={value}")
            elif name == "goal_velocity":
                lim = new("velocity_limit", 1023)
                if abs(value) > lim:
                    raise self._err(
                        ErrorKind.DATA_LIMIT, f"goal_velocity={value} beyond velocity_limit {lim}"
                    )
            elif name == "goal_current":
                lim = new("current_limit", 1 << 15)
                if abs(value) > lim:
                    raise self._err(
                        ErrorKind.DATA_LIMIT, f"goal_current={value} beyond current_limit {lim}"
                    )
            elif name == "goal_pwm":
                lim = new("pwm_limit", 885)
                if abs(value) > lim:
                    raise self._err(
                        ErrorKind.DATA_LIMIT, f"goal_pwm={value} beyond pwm_limit {lim}"
                    )
            elif name == "profile_acceleration" and self._has("acceleration_limit"):
                self._static_range(name, value)
                lim = new("acceleration_limit")
                if not time_based and value > lim:
                    raise self._err(
                        ErrorKind.DATA_LIMIT,
                        f"profile_acceleration={value} beyond acceleration_limit {lim}",
                    )
            elif name == "operating_mode":
                if value not in self._valid_modes():
                    raise self._err(ErrorKind.DATA_RANGE, f"operating_mode={value}")
            elif name == "bus_watchdog":
                if not 0 <= value <= 127:
                    raise self._err(ErrorKind.DATA_RANGE, f"bus_watchdog={value}")
            elif name == "torque_enable":
                if value not in (0, 1):
                    raise self._err(ErrorKind.DATA_RANGE, f"torque_enable={value}")
                if value == 1 and self._shutdown_latched():
                    raise self._err(
                        ErrorKind.RESULT_FAIL,
                        f"torque_enable=1 refused: hardware error 0x{self._hw_bits:02X} "
                        "latched (REBOOT needed)",
                    )
            else:
                self._static_range(name, value)

    def _p1_mode(self, cw: int, ccw: int) -> str:
        if cw == 0 and ccw == 0:
            return "wheel"
        if self.model.name.startswith("MX") and cw == 4095 and ccw == 4095:
            return "multi"
        return "joint"

    def _validate1(self, values: dict[str, int], new: Callable[..., int]) -> None:
        mode = self._p1_mode(new("cw_angle_limit"), new("ccw_angle_limit"))
        max_tick = self.model.ticks_per_rev - 1
        for name, value in values.items():
            if name == "goal_position":
                if mode == "multi":
                    if abs(value) > 28672:
                        raise self._err(ErrorKind.DATA_RANGE, f"goal_position={value}")
                    continue
                if not 0 <= value <= max_tick:
                    raise self._err(ErrorKind.DATA_RANGE, f"goal_position={value}")
                lo, hi = new("cw_angle_limit"), new("ccw_angle_limit")
                if mode == "joint" and not lo <= value <= hi:
                    raise self._err(
                        ErrorKind.DATA_LIMIT,
                        f"goal_position={value} outside angle limits [{lo}, {hi}]",
                    )
            elif name == "moving_speed":
                top = 2047 if mode == "wheel" else 1023
                if not 0 <= value <= top:
                    raise self._err(ErrorKind.DATA_RANGE, f"moving_speed={value} ({mode} mode)")
            elif name == "torque_enable":
                if value not in (0, 1):
                    raise self._err(ErrorKind.DATA_RANGE, f"torque_enable={value}")
                if value == 1 and self._shutdown_latched():
                    raise self._err(
                        ErrorKind.RESULT_FAIL,
                        f"torque_enable=1 refused: error 0x{self._hw_bits:02X} latched",
                    )
            elif name in ("cw_angle_limit", "ccw_angle_limit"):
                if not 0 <= value <= max_tick:
                    raise self._err(ErrorKind.DATA_RANGE, f"{name}={value}")
            else:
                self._static_range(name, value)

    def _after_write(self, values: dict[str, int], old: dict[str, int]) -> None:
        t = self._t
        goal_names = (
            _GOAL_FIELDS_2
            if self.protocol == 2
            else ("goal_position", "moving_speed", "goal_acceleration")
        )
        goal_written = any(n in values for n in goal_names)
        if self.protocol == 2:
            if "bus_watchdog" in values:
                if values["bus_watchdog"] == 0 and self._wd_error:
                    logger.info("servo %d: bus watchdog error cleared", self.id)
                    self._wd_error = False
                if self._wd_error:
                    self._set("bus_watchdog", -1)
                self._wd_last_s = t
            mode_changed = values.get("operating_mode", old.get("operating_mode")) != old.get(
                "operating_mode"
            )
            if mode_changed and values["operating_mode"] == 3:
                self._reset_turns()
            if (
                goal_written
                and not self._torque()
                and self._get_or("drive_mode", 0) & 0x08
                and not self._shutdown_latched()
            ):
                self._set("torque_enable", 1)
                values = {**values, "torque_enable": 1}
        else:
            mode = self._p1_mode(self._get("cw_angle_limit"), self._get("ccw_angle_limit"))
            auto_on = "goal_position" in values or (mode == "wheel" and "moving_speed" in values)
            if auto_on and not self._torque() and not self._shutdown_latched():
                self._set("torque_enable", 1)
                values = {**values, "torque_enable": 1}
        torque_change = "torque_enable" in values and values["torque_enable"] != old.get(
            "torque_enable", values["torque_enable"] ^ 1
        )
        if torque_change:
            if self._torque():
                self._torque_on_s = t
                self._wd_last_s = t
                if (
                    self.protocol == 2
                    and self._mode() in _POSITION_MODES
                    and "goal_position" not in values
                ):
                    self._refresh()
                    self._set("goal_position", self._get("present_position"))
            else:
                self._torque_on_s = None
            self._update_overload_watch()
            self._replan()
        elif goal_written or any(
            n in values
            for n in ("operating_mode", "cw_angle_limit", "ccw_angle_limit", "drive_mode")
        ):
            self._replan()
        self._refresh()

    # ------------------------------------------------------------------ state helpers

    def _torque(self) -> bool:
        return self._get_or("torque_enable", 0) == 1

    def _mode(self) -> int:
        return self._get_or("operating_mode", 3)

    def _shutdown_latched(self) -> bool:
        return (self._hw_bits & self._get_or("shutdown", 0)) != 0

    def _state(self) -> _StateView:
        s = self._traj.state_at(self._t)
        return _StateView(s.position_rad, s.velocity_rad_s, s.acceleration_rad_s2)

    def _reverse(self) -> int:
        if self.protocol == 2 and self._get_or("drive_mode", 0) & 0x01:
            return -1
        return 1

    @property
    def _ticks_per_rad(self) -> float:
        return self.model.ticks_per_rev / math.radians(self.model.position_span_deg)

    @property
    def _centre(self) -> float:
        return self.model.ticks_per_rev / 2

    @property
    def _vel_unit_rad_s(self) -> float:
        return self.model.velocity_unit_rpm * _RPM_TO_RAD_S

    def _offset_ticks(self) -> int:
        if self.protocol == 2:
            return self._get_or("homing_offset", 0)
        return self._get_or("multi_turn_offset", 0)

    def _raw_ticks(self, angle_rad: float) -> float:
        """Register position (float, before rounding) of a physical angle."""
        return (
            self._centre
            + self._reverse() * angle_rad * self._ticks_per_rad
            - self._turn_offset_ticks
            + self._offset_ticks()
        )

    def _angle_of(self, reg_ticks: float) -> float:
        """Physical angle of a register position."""
        return (
            self._reverse()
            * (reg_ticks - self._offset_ticks() + self._turn_offset_ticks - self._centre)
            / self._ticks_per_rad
        )

    def _reset_turns(self) -> None:
        rev = self.model.ticks_per_rev if self.protocol == 2 else 0
        if rev == 0:
            self._turn_offset_ticks = 0
            return
        angle = self._traj.state_at(self._t).position_rad
        base = self._centre + self._reverse() * angle * self._ticks_per_rad
        self._turn_offset_ticks = math.floor(base / rev) * rev

    def _velocity_limit_rad_s(self) -> float:
        if self.protocol == 2:
            lim = self._get_or("velocity_limit", 0)
            if lim > 0:
                return lim * self._vel_unit_rad_s
        return self._motor.no_load_speed_rpm * _RPM_TO_RAD_S

    # ------------------------------------------------------------------ planning

    def _replan_hold_here(self) -> None:
        s = self._state()
        self._traj = hold(self._t, s.position_rad)
        self._refresh()
        if self._has("goal_position") and self.protocol == 2:
            self._set("goal_position", self._get("present_position"))

    def _replan(self) -> None:
        self._dirty = True
        t = self._t
        s = self._state()
        p, v = s.position_rad, s.velocity_rad_s
        if not self._torque():
            self._traj = plan_velocity(t, p, v, 0.0, COAST_DECELERATION_RAD_S2)
            return
        if self._wd_error:
            self._traj = plan_velocity(t, p, v, 0.0, STEP_ACCELERATION_RAD_S2)
            self._profile_type = ProfileType.STEP
            return
        if self.protocol == 2:
            self._replan2(t, p, v)
        else:
            self._replan1(t, p, v)

    def _profile_accel_rad_s2(self) -> float:
        f = self._fields.get("profile_acceleration")
        reg = self._get("profile_acceleration") if f is not None else 0
        if reg == 0:
            return STEP_ACCELERATION_RAD_S2
        return reg * _unit_value(f, 214.577) * _REV_MIN2_TO_RAD_S2

    def _replan2(self, t: float, p: float, v: float) -> None:
        mode = self._mode()
        time_based = bool(self._get_or("drive_mode", 0) & 0x04)
        v_lim = self._velocity_limit_rad_s()
        prof_v = self._get_or("profile_velocity", 0)
        prof_a = self._get_or("profile_acceleration", 0)
        if mode == 1:
            goal_v = self._reverse() * self._get("goal_velocity") * self._vel_unit_rad_s
            if time_based and prof_a > 0:
                a = max(abs(goal_v - v) / (prof_a / 1000.0), 1e-6)
            else:
                a = self._profile_accel_rad_s2()
            self._traj = plan_velocity(t, p, v, goal_v, a)
            self._profile_type = ProfileType.STEP if prof_a == 0 else self._traj.profile_type
            return
        if mode in (0, 16):
            if mode == 0:
                lim = max(1, self._get_or("current_limit", 1))
                frac = self._get_or("goal_current", 0) / lim
            else:
                lim = max(1, self._get_or("pwm_limit", 885))
                frac = self._get_or("goal_pwm", 0) / lim
            goal_v = self._reverse() * max(-1.0, min(1.0, frac)) * v_lim
            self._traj = plan_velocity(t, p, v, goal_v, OPEN_LOOP_ACCELERATION_RAD_S2)
            self._profile_type = ProfileType.STEP
            return
        goal = self._angle_of(self._get("goal_position"))
        bounds: tuple[float, float] | None = None
        if mode == 3:
            a1 = self._angle_of(self._get_or("min_position_limit", 0))
            a2 = self._angle_of(self._get_or("max_position_limit", 4095))
            bounds = (min(a1, a2), max(a1, a2))
        if time_based and prof_v > 0:
            traj = plan_time_based(
                t, p, v, goal, prof_v / 1000.0, prof_a / 1000.0, v_lim, STEP_ACCELERATION_RAD_S2
            )
            lo, hi = traj.position_range()
            if bounds is not None and (lo < bounds[0] - 1e-9 or hi > bounds[1] + 1e-9):
                traj = plan_position(
                    t, p, v, goal, v_lim, STEP_ACCELERATION_RAD_S2, bounds_rad=bounds
                )
            self._traj = traj
            self._profile_type = traj.profile_type
            return
        v_max = v_lim if prof_v == 0 else min(v_lim, prof_v * self._vel_unit_rad_s)
        self._traj = plan_position(
            t, p, v, goal, v_max, self._profile_accel_rad_s2(), bounds_rad=bounds
        )
        if prof_v == 0:
            self._profile_type = ProfileType.STEP
        elif prof_a == 0:
            self._profile_type = ProfileType.RECTANGULAR
        else:
            self._profile_type = self._traj.profile_type

    def _replan1(self, t: float, p: float, v: float) -> None:
        cw, ccw = self._get("cw_angle_limit"), self._get("ccw_angle_limit")
        mode = self._p1_mode(cw, ccw)
        acc_reg = self._get_or("goal_acceleration", 0)
        accel = acc_reg * math.radians(8.583) if acc_reg > 0 else STEP_ACCELERATION_RAD_S2
        speed = self._get_or("moving_speed", 0)
        if mode == "wheel":
            mag = (speed & 0x3FF) * self._vel_unit_rad_s
            goal_v = -mag if speed & 0x400 else mag
            self._traj = plan_velocity(t, p, v, goal_v, accel)
            return
        v_max = (speed & 0x3FF) * self._vel_unit_rad_s
        if v_max <= 0.0:
            v_max = self._motor.no_load_speed_rpm * _RPM_TO_RAD_S
        goal = self._angle_of(self._get("goal_position"))
        bounds = None
        if mode == "joint":
            a1, a2 = self._angle_of(cw), self._angle_of(ccw)
            bounds = (min(a1, a2), max(a1, a2))
        self._traj = plan_position(t, p, v, goal, v_max, accel, bounds_rad=bounds)

    # ------------------------------------------------------------------ time evolution

    def _current_for(self, seg: Segment) -> float:
        if not self._torque():
            return 0.0
        torque = self._motor.inertia_kg_m2 * seg.a_rad_s2 + self._load_nm
        return torque / self._motor.torque_constant_nm_a

    def _thermal_target(self, current_a: float) -> float:
        k = THERMAL_RISE_AT_STALL_C / (self._motor.stall_current_a**2)
        return self._ambient_c + k * current_a * current_a

    def _integrate_temperature(self, t_a: float, t_b: float) -> float | None:
        """Advance the temperature over [t_a, t_b]; stop at an overheating crossing."""
        limit = self._get_or("temperature_limit", 1000)
        watch = not (self._hw_bits & HardwareFault.OVERHEATING.value)
        for lo, hi, seg in self._traj.pieces(t_a, t_b):
            target = self._thermal_target(self._current_for(seg))
            if watch:
                dt_cross = first_order_crossing_s(
                    self._temp_c, target, THERMAL_TIME_CONSTANT_S, float(limit)
                )
                if dt_cross is not None and lo + dt_cross <= hi:
                    t_cross = lo + dt_cross
                    self._temp_c = max(self._temp_c, float(limit) + 1e-9)
                    return t_cross
            self._temp_c = first_order_value(self._temp_c, target, THERMAL_TIME_CONSTANT_S, hi - lo)
        return None

    def _watchdog_expiry_s(self) -> float | None:
        if self.protocol != 2 or self._wd_error or not self._has("bus_watchdog"):
            return None
        value = self._get("bus_watchdog")
        if value < 1 or not self._torque():
            return None
        return self._wd_last_s + value * 0.020

    def _advance(self) -> None:
        target = self._clock.now_s()
        guard = 0
        while self._t < target:
            guard += 1
            if guard > 10_000:  # pragma: no cover - defensive
                logger.error("servo %d: event loop did not converge", self.id)
                self._t = target
                break
            t_next = target
            event: str | None = None
            wd = self._watchdog_expiry_s()
            if wd is not None and wd <= t_next:
                t_next, event = max(wd, self._t), "watchdog"
            if self._overload_since_s is not None and not (
                self._hw_bits & HardwareFault.OVERLOAD.value
            ):
                t_ol = self._overload_since_s + OVERLOAD_DETECT_S
                if t_ol <= t_next:
                    t_next, event = max(t_ol, self._t), "overload"
            t_cross = self._integrate_temperature(self._t, t_next)
            if t_cross is not None:
                self._t = t_cross
                logger.warning("servo %d: temperature limit reached", self.id)
                self._latch(HardwareFault.OVERHEATING)
                continue
            self._t = t_next
            if event == "watchdog":
                self._expire_watchdog()
            elif event == "overload":
                logger.warning("servo %d: persistent overload", self.id)
                self._latch(HardwareFault.OVERLOAD)

    def _expire_watchdog(self) -> None:
        logger.warning("servo %d (%s): bus watchdog expired", self.id, self.model.name)
        self._wd_error = True
        self._dirty = True
        self._set("bus_watchdog", -1)
        self._replan()

    def _latch(self, fault: HardwareFault) -> None:
        self._dirty = True
        self._hw_bits |= fault.value
        self._set_if("hardware_error_status", self._hw_bits)
        shutdown = self._get_or("shutdown", 0)
        logger.warning(
            "servo %d (%s): hardware error %s latched", self.id, self.model.name, fault.name
        )
        if shutdown & fault.value and self._torque():
            self._set("torque_enable", 0)
            self._torque_on_s = None
            self._update_overload_watch()
            self._replan()

    def _check_voltage(self) -> None:
        lo = self._get_or("min_voltage_limit", 0) / 10.0
        hi = self._get_or("max_voltage_limit", 1000) / 10.0
        if not lo <= self._voltage_v <= hi:
            self._latch(HardwareFault.INPUT_VOLTAGE)

    def _update_overload_watch(self) -> None:
        over = self._torque() and abs(self._load_nm) > self._motor.stall_torque_nm
        if not over:
            self._overload_since_s = None
        elif self._overload_since_s is None:
            self._overload_since_s = self._t

    def _do_reboot(self) -> None:
        self._hw_bits = 0
        self._wd_error = False
        self._pending = None
        self._torque_on_s = None
        self._overload_since_s = None
        self._boot_s = self._t
        self.busy_until_s = self._t + REBOOT_DURATION_S
        self._set_if("hardware_error_status", 0)
        self._set_if("torque_enable", 0)
        self._reset_turns()
        self._replan()
        self._check_voltage()
        self._refresh()
        self._goal_from_present()
        if self._get_or("startup_configuration", 0) & 0x01 and not self._shutdown_latched():
            # Startup Configuration bit 0: torque on at boot, holding the present position.
            self._set("torque_enable", 1)
            self._torque_on_s = self._t
            self._wd_last_s = self._t
            self._replan()
            self._refresh()

    def _goal_from_present(self) -> None:
        """At boot the firmware initialises Goal Position from Present Position."""
        if not (self._has("goal_position") and self._has("present_position")):
            return
        pos = self._get("present_position")
        if self.protocol == 1:
            cw, ccw = self._get_or("cw_angle_limit", 0), self._get_or("ccw_angle_limit", 0)
            if self._p1_mode(cw, ccw) == "joint":
                pos = max(cw, min(ccw, pos))
        else:
            lo, hi = self._get_or("min_position_limit", 0), self._get_or("max_position_limit", 0)
            if self._mode() == 3 and lo <= hi:
                pos = max(lo, min(hi, pos))
        self._set("goal_position", pos)

    # ------------------------------------------------------------------ present values

    def _refresh(self) -> None:
        """Write the measured/derived values into the register image."""
        self._dirty = False
        self._refresh_t = self._t
        s = self._state()
        rev = self._reverse()
        torque_on = self._torque()
        torque_nm = (
            self._motor.inertia_kg_m2 * s.acceleration_rad_s2 + self._load_nm if torque_on else 0.0
        )
        current_a = torque_nm / self._motor.torque_constant_nm_a
        pos_f = self._raw_ticks(s.position_rad)
        vel_reg = _round(rev * s.velocity_rad_s / self._vel_unit_rad_s)
        if self.protocol == 2:
            self._refresh2(s, pos_f, vel_reg, torque_nm, current_a)
        else:
            self._refresh1(s, pos_f, torque_nm)
        self._set_if("present_temperature", _round(self._temp_c))

    def _refresh2(
        self, s: _StateView, pos_f: float, vel_reg: int, torque_nm: float, current_a: float
    ) -> None:
        rev = self._reverse()
        pos = _round(pos_f)
        self._set_if("present_position", pos)
        self._set_if("position_trajectory", pos)
        self._set_if("present_velocity", vel_reg)
        self._set_if("velocity_trajectory", vel_reg)
        if self._has("present_current"):
            unit_a = _unit_value(self._fields["present_current"], 2.69) / 1000.0
            noise = self._rng.choice((-1, 0, 1)) if self._torque() else 0
            reg = _round(rev * current_a / unit_a) + noise
            lim = self._get_or("current_limit", 0)
            if lim > 0:
                reg = max(-lim, min(lim, reg))
            self._set("present_current", reg)
        if self._has("present_load"):
            pct = rev * torque_nm / self._motor.stall_torque_nm * 100.0
            noise = self._rng.choice((-1, 0, 1)) if self._torque() else 0
            self._set("present_load", max(-1000, min(1000, _round(pct * 10.0) + noise)))
        pwm_lim = self._get_or("pwm_limit", 885)
        frac = s.velocity_rad_s / (self._motor.no_load_speed_rpm * _RPM_TO_RAD_S)
        frac += current_a / self._motor.stall_current_a
        frac = max(-1.0, min(1.0, frac)) if self._torque() else 0.0
        self._set_if("present_pwm", _round(rev * frac * pwm_lim))
        self._set_if("present_input_voltage", _round(self._voltage_v * 10.0))
        self._set_if("realtime_tick", int((self._t - self._boot_s) * 1000.0) % _TICK_WRAP)
        self._set_if("hardware_error_status", self._hw_bits)
        self._set_if("registered_instruction", 1 if self._pending is not None else 0)
        moving = abs(vel_reg) > self._get_or("moving_threshold", 10)
        self._set_if("moving", 1 if moving else 0)
        if self._wd_error:
            self._set_if("bus_watchdog", -1)
        status = 0
        if self._torque():
            ongoing = self._traj.ongoing(self._t)
            if ongoing:
                status |= 0x02
            elif self._mode() in _POSITION_MODES:
                if self._has("goal_position") and abs(self._get("goal_position") - pos) <= 1:
                    status |= 0x01
            else:
                status |= 0x01
            status |= int(self._profile_type) << 4
        self._set_if("moving_status", status)

    def _refresh1(self, s: _StateView, pos_f: float, torque_nm: float) -> None:
        cw, ccw = self._get_or("cw_angle_limit", 0), self._get_or("ccw_angle_limit", 0)
        mode = self._p1_mode(cw, ccw)
        top = self.model.ticks_per_rev - 1
        if mode == "multi":
            pos = _round(pos_f)
        elif mode == "wheel":
            full = self._ticks_per_rad * 2.0 * math.pi
            pos = min(top, _round(pos_f % full))
        else:
            pos = max(0, min(top, _round(pos_f)))
        self._set_if("present_position", pos)
        mag = min(1023, _round(abs(s.velocity_rad_s) / self._vel_unit_rad_s))
        self._set_if("present_speed", mag | (0x400 if s.velocity_rad_s < 0 and mag else 0))
        load = min(1023, _round(abs(torque_nm) / self._motor.stall_torque_nm * 1023))
        self._set_if("present_load", load | (0x400 if torque_nm < 0 and load else 0))
        self._set_if("present_voltage", _round(self._voltage_v * 10.0))
        self._set_if("registered", 1 if self._pending is not None else 0)
        moving = self._traj.ongoing(self._t) or abs(s.velocity_rad_s) > 1e-3
        self._set_if("moving", 1 if moving else 0)


@dataclass(frozen=True)
class _StateView:
    position_rad: float
    velocity_rad_s: float
    acceleration_rad_s2: float
