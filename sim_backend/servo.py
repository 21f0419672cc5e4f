"""The per-servo firmware model: instruction semantics over registers, plant and protections.

:class:`EmulatedServo` behaves like the firmware of one Dynamixel behind the bus: it keeps
the control table of its :class:`~foveate.drivers.control_tables.ModelSpec`
(:class:`~foveate.sim_backend.registers.RegisterFile`), answers
READ / WRITE / REG_WRITE / ACTION / FACTORY_RESET / REBOOT / CLEAR with the firmware's
errors (:class:`ServoError` carrying a protocol-neutral :class:`ErrorNumber`), validates
writes with :mod:`foveate.sim_backend.write_rules`, plans the setpoint with
:mod:`foveate.sim_backend.planning`, and lets the plant (:mod:`foveate.sim_backend.plant`)
move the shaft; the protections (latched errors, overload, bus watchdog) are the small
state machines of :mod:`foveate.sim_backend.protections`. This class composes them: it
owns the time, the lock and the order in which the parts act. The physics is advanced
lazily to ``clock.now_s()`` on every call, in closed form (events such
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
    ``dynamics=Dynamics.PHYSICAL`` (the default): the profile is the firmware's setpoint,
    followed by :class:`~foveate.sim_backend.physical_plant.PhysicalPlant` (control loop on
    the gain registers, DC motor, friction, payload; docs/emulator.md, "Physical plant");
    Moving Status bit 3 is set while the shaft is more than :data:`FOLLOWING_ERROR_TICKS`
    behind it. ``Dynamics.IDEAL``: the shaft follows the profile exactly (the Following
    Error bit is never set); the rest of this paragraph describes the ideal follower.
    Present Position = round(raw ticks) + Homing Offset, 4096 ticks/rev (AX: 1024 over
    300°); Position/Velocity Trajectory equal the present values. Profile acceleration 0
    ("infinite") means :data:`~foveate.sim_backend.planning.STEP_ACCELERATION_RAD_S2`;
    profile velocity 0 means the Velocity Limit. On Torque Enable → 1 in a position mode,
    Goal Position is set to Present Position (the shaft holds). Torque off: goals are
    accepted but do not move the shaft, which coasts to rest at
    :data:`~foveate.sim_backend.plant.COAST_DECELERATION_RAD_S2`. Present Current = (J·α +
    load torque)/Kt while torque is on (0 off), with ±1 LSB seeded noise; Present Load
    (models without current sensing) is the same torque in 0.1 % of stall torque.
    Temperature is first-order toward ambient + K·I² (time constant
    :data:`~foveate.sim_backend.plant.THERMAL_TIME_CONSTANT_S`); crossing Temperature Limit
    latches Overheating. Input voltage outside Min/Max Voltage Limit latches Input Voltage;
    a load torque above the stall torque for
    :data:`~foveate.sim_backend.protections.OVERLOAD_DETECT_S` with torque on latches
    Overload. Moving = \\|Present Velocity\\| > Moving Threshold; Moving Status bit 0
    in-position (profile finished and \\|goal − present\\| ≤ 1 tick in position modes,
    velocity reached in velocity mode), bit 1 profile ongoing, bit 3 following error
    (never), bits 4-5 profile type. Realtime Tick counts ms since boot, wrapping at 32767.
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
import struct
import threading
from collections.abc import Callable

from foveate.drivers.control_tables import (
    PROTOCOL1_FAULT_BITS,
    Access,
    Area,
    ErrorNumber,
    Field,
    HardwareFault,
    ModelSpec,
    OperatingMode,
)
from foveate.drivers.interfaces import Clock
from foveate.sim_backend.drive_registers import drive_inputs
from foveate.sim_backend.encoder import RPM_TO_RAD_S, Encoder
from foveate.sim_backend.firmware_errors import ServoError, UnsupportedFaultError
from foveate.sim_backend.modes import POSITION_MODES, JointMode, protocol1_mode
from foveate.sim_backend.motion import ProfileType, State, hold, plan_velocity
from foveate.sim_backend.payload import Payload
from foveate.sim_backend.physical_plant import PhysicalPlant
from foveate.sim_backend.planning import (
    STEP_ACCELERATION_RAD_S2,
    plan_protocol1,
    plan_protocol2,
)
from foveate.sim_backend.plant import (
    COAST_DECELERATION_RAD_S2,
    Dynamics,
    IdealFollower,
    Plant,
    motor_current_a,
    motor_for,
)
from foveate.sim_backend.protections import (
    OVERLOAD_DETECT_S,
    WATCHDOG_UNIT_S,
    BusWatchdog,
    ErrorLatch,
    OverloadDetector,
)
from foveate.sim_backend.registers import RegisterFile, unit_value
from foveate.sim_backend.servo_physics import physics_for
from foveate.sim_backend.write_rules import GOAL_FIELDS_2, WriteContext, validate_write

logger = logging.getLogger(__name__)

__all__ = ["FOLLOWING_ERROR_TICKS", "REBOOT_DURATION_S", "EmulatedServo"]

#: How long the servo is silent after REBOOT / FACTORY_RESET.
REBOOT_DURATION_S = 0.5
#: |Position Trajectory − Present Position| above which Moving Status reports a following
#: error (bit 3) in the position modes *(model: the e-manual gives no threshold)*.
FOLLOWING_ERROR_TICKS = 128

_TICK_WRAP = 32768
_OVERLOAD_BIT = HardwareFault.OVERLOAD.value
_OVERHEATING_BIT = HardwareFault.OVERHEATING.value
_CLEAR_MULTI_TURN = bytes((0x01, 0x44, 0x58, 0x4C, 0x22))
_P1_GOAL_FIELDS = ("goal_position", "moving_speed", "goal_acceleration")
_REPLAN_FIELDS = ("operating_mode", "cw_angle_limit", "ccw_angle_limit", "drive_mode")
#: Fields that change the profile but none of the control loop's inputs (drive_registers):
#: a write of only these re-plans without handing the loop its registers again.
_PROFILE_ONLY_FIELDS = frozenset(("goal_position", "profile_velocity", "profile_acceleration"))


class _Event(enum.Enum):
    """A firmware event found between two calls."""

    WATCHDOG = "watchdog"
    OVERLOAD = "overload"


def _round(x: float) -> int:
    return math.floor(x + 0.5)


def _adjacent_span(fields: dict[str, Field], names: tuple[str, ...]) -> tuple[int, int]:
    """[first, end) byte span of the named fields if they exist and are adjacent, else empty."""
    found = [fields[n] for n in names if n in fields]
    if len(found) != len(names):
        return (0, 0)
    lo = min(f.address for f in found)
    hi = max(f.address + f.size for f in found)
    return (lo, hi) if hi - lo == sum(f.size for f in found) else (0, 0)


def _goal_write_layout(
    model: ModelSpec, regs: RegisterFile
) -> tuple[int, Callable[[bytes], tuple[int]]]:
    """(address, decoder) of Goal Position when a 4-byte WRITE there may take the short path
    (Protocol 2.0, a signed 4-byte RAM field of its own, no Indirect Data); (-1, ...) if not."""
    f = regs.fields.get("goal_position")
    unpack = struct.Struct("<i").unpack
    if (
        model.protocol != 2
        or f is None
        or f.size != 4
        or not f.signed
        or f.access != Access.RW
        or f.area != Area.RAM
        or any(model.covering(a) is not f for a in range(f.address, f.address + 4))
        or regs.touches_indirect(f.address, 4)
    ):
        return -1, unpack
    return f.address, unpack


class EmulatedServo:
    """The firmware model of one Dynamixel servo (see the module docstring for semantics).

    ``seed`` fixes the measurement noise; with a :class:`~foveate.sim_backend.clock.SimClock`
    the whole behaviour is reproducible. ``initial_angle_rad`` is the shaft angle at power
    on (0 = centre tick). ``plant`` replaces the plant ``dynamics`` chooses (it must
    start at ``initial_angle_rad`` at the clock's present time).
    """

    def __init__(
        self,
        model: ModelSpec,
        servo_id: int,
        clock: Clock,
        *,
        seed: int = 0,
        initial_angle_rad: float = 0.0,
        plant: Plant | None = None,
        dynamics: Dynamics = Dynamics.PHYSICAL,
        payload: Payload | None = None,
    ) -> None:
        id_field = {f.name: f for f in model.fields}.get("id")
        top = id_field.maximum if id_field is not None and id_field.maximum is not None else 252
        if not 0 <= servo_id <= top:
            raise ValueError(f"servo id {servo_id} out of range 0..{top} for {model.name}")
        self.model = model
        self._clock = clock
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self._protocol2 = model.protocol == 2
        self._multi_turn_capable = model.name.startswith("MX")
        regs = RegisterFile(model)
        self._regs = regs
        self._fields = regs.fields
        self._get: Callable[[str], int] = regs.get
        self._get_or: Callable[[str, int], int] = regs.get_or
        self._set: Callable[[str, int], None] = regs.set
        self._set_if: Callable[[str, int], None] = regs.set_if
        self._has: Callable[[str], bool] = regs.has
        # the one-byte registers read on every request, by index (RegisterFile.byte_reader)
        self._id_reg = regs.byte_reader("id", 0)
        self._torque_reg = regs.byte_reader("torque_enable", 0)
        self._srl_reg = regs.byte_reader("status_return_level", 2)
        self._rdt_reg = regs.byte_reader("return_delay_time", 0)
        self._temp_limit_reg = regs.byte_reader("temperature_limit", 1000)
        self._set_present_position = regs.setter("present_position")
        self._set_present_velocity = regs.setter("present_velocity")
        self._watchdog_reg: Callable[[], int] | None = (
            regs.byte_reader("bus_watchdog", 0)
            if self._protocol2 and "bus_watchdog" in self._fields
            else None
        )
        if "id" in self._fields:
            self._set("id", servo_id)
        self._initial_servo_id = servo_id
        now = clock.now_s()
        self._t = now
        self._boot_s = now
        self.busy_until_s = now
        self._physics = physics_for(model.name)
        if plant is None:
            if dynamics is Dynamics.PHYSICAL:
                plant = PhysicalPlant(
                    motor_for(model.name),
                    self._physics,
                    now,
                    initial_angle_rad,
                    ticks_per_rad=model.ticks_per_rev / math.radians(model.position_span_deg),
                    payload=payload,
                )
            else:
                plant = IdealFollower(motor_for(model.name), now, initial_angle_rad)
        self._plant: Plant = plant
        self._physical = isinstance(plant, PhysicalPlant)
        current_field = self._fields.get("present_current")
        self._current_unit_a = unit_value(current_field, 2.69) / 1000.0 if current_field else 0.0
        self._motor = self._plant.motor
        self._encoder = Encoder(regs)
        self._profile_type = ProfileType.STEP
        self._errors = ErrorLatch()
        self._overload = OverloadDetector()
        self._watchdog = BusWatchdog(now)
        self._pending: tuple[int, bytes] | None = None
        self._torque_on_s: float | None = None
        self._setpoint_live = False
        self._dirty = True
        self._refresh_t = now
        # Present Position/Velocity alone are refreshed for a READ of just them (the
        # control loop's read); ``_pv_t`` is the time they were last written.
        self._pv_t = -math.inf
        self._pv = (0.0, 0)  # (position in float ticks with its noise, velocity register)
        self._pv_lo, self._pv_hi = _adjacent_span(
            self._fields, ("present_velocity", "present_position")
        )
        # A WRITE of exactly Goal Position (the control loop's command) takes a short path
        # with the checks and effects the general one has for it (Protocol 2.0, torque on).
        self._goal_addr, self._goal_unpack = _goal_write_layout(model, regs)
        self._reset_turns()
        self._refresh()
        self._goal_from_present()

    # ------------------------------------------------------------------ properties

    @property
    def id(self) -> int:
        """Current ID (from the ID register)."""
        return self._id_reg()

    @property
    def protocol(self) -> int:
        """Protocol version of the firmware (1 or 2)."""
        return self.model.protocol

    @property
    def status_return_level(self) -> int:
        """Status Return Level register (0 PING only, 1 also READ, 2 all)."""
        return self._srl_reg()

    @property
    def return_delay_s(self) -> float:
        """Return Delay Time in seconds (register in 2 µs units)."""
        return 2e-6 * self._rdt_reg() if self._has("return_delay_time") else 0.0

    @property
    def alert(self) -> bool:
        """True while any hardware error is latched (the 2.0 status Alert bit)."""
        with self._lock:
            self._advance()
            return self._errors.bits != 0

    @property
    def hardware_error_bits(self) -> int:
        """Latched hardware error bits (Hardware Error Status layout)."""
        with self._lock:
            self._advance()
            return self._errors.bits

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
            return self._watchdog.error

    @property
    def temperature_c(self) -> float:
        """Internal temperature (unrounded)."""
        with self._lock:
            self._advance()
            return self._plant.temperature_c

    def protocol1_error_bits(self) -> int:
        """Protocol 1.0 status error bits from the latched state (voltage, heat, overload)."""
        with self._lock:
            self._advance()
            return self._errors.protocol1_bits()

    # ------------------------------------------------------------------ instructions

    def note_packet(self) -> None:
        """An instruction packet addressed to this servo arrived: restart the bus watchdog."""
        with self._lock:
            self._advance()
            self._watchdog.last_s = self._t

    def ping(self) -> tuple[int, int]:
        """(model number, firmware version) as PING reports them."""
        with self._lock:
            self._advance()
            return self.model.model_number, self.model.firmware_version

    def read(self, address: int, length: int) -> bytes:
        """READ ``length`` bytes from ``address`` (see module docstring for the rules)."""
        with self._lock:
            self._advance()
            self._regs.check_read(address, length)
            self._refresh_for(address, length)
            return self._regs.read(address, length)

    def packet_read(
        self, address: int, length: int
    ) -> tuple[bytes | None, ErrorNumber | None, bool, float]:
        """A read instruction for this servo as the bus hands it over, at one instant:
        :meth:`note_packet`, then :meth:`read`. Returns the data (None if refused), the
        refusal's error, :attr:`alert` and :attr:`return_delay_s` for the status packet."""
        with self._lock:
            self._advance()
            self._watchdog.last_s = self._t
            regs = self._regs
            try:
                regs.check_read(address, length)
                self._refresh_for(address, length)
                data: bytes | None = regs.read_checked(address, length)
                kind = None
            except ServoError as exc:
                data, kind = None, exc.kind
            return data, kind, self._errors.bits != 0, self.return_delay_s

    def packet_write(self, address: int, data: bytes) -> None:
        """A write instruction for this servo as the bus hands it over, at one instant:
        :meth:`note_packet`, then :meth:`write` (raises :class:`ServoError` if refused)."""
        with self._lock:
            self._advance()
            self._watchdog.last_s = self._t
            if (
                address == self._goal_addr
                and len(data) == 4
                and not self._watchdog.error
                and self._torque()
            ):
                self._write_goal_position(data)
            else:
                self._write_block(address, bytes(data), apply=True)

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
                    ErrorNumber.INSTRUCTION, f"servo {self.id}: ACTION without a REG_WRITE"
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
                    ErrorNumber.DATA_RANGE, f"servo {self.id}: factory reset mode 0x{mode:02X}"
                )
            logger.info("servo %d (%s): factory reset 0x%02X", self.id, self.model.name, mode)
            self._regs.fill_defaults(keep=keep)
            self._do_reboot()

    def reboot(self) -> None:
        """REBOOT: RAM to defaults, errors cleared, silent for :data:`REBOOT_DURATION_S`."""
        with self._lock:
            self._advance()
            logger.info("servo %d (%s): reboot", self.id, self.model.name)
            saved = self._regs.values_in(Area.EEPROM)
            self._regs.fill_defaults(keep=())
            for name, value in saved.items():
                self._set(name, value)
            self._do_reboot()

    def clear(self, params: bytes) -> None:
        """CLEAR: ``01 44 58 4C 22`` resets the multi-turn count (refused while moving)."""
        with self._lock:
            self._advance()
            if bytes(params) != _CLEAR_MULTI_TURN:
                raise ServoError(
                    ErrorNumber.DATA_RANGE, f"servo {self.id}: CLEAR parameters {params.hex()}"
                )
            if self._plant.ongoing(self._t) or abs(self._state().velocity_rad_s) > 1e-6:
                raise ServoError(ErrorNumber.RESULT_FAIL, f"servo {self.id}: CLEAR while moving")
            self._reset_turns()
            if self._torque() and self._mode() in POSITION_MODES:
                self._replan_hold_here()
            self._refresh()

    def inject_hardware_fault(self, fault: HardwareFault) -> None:
        """Latch a hardware error as if the firmware had detected it now."""
        with self._lock:
            self._advance()
            if self.protocol == 1 and fault not in PROTOCOL1_FAULT_BITS:
                raise UnsupportedFaultError(
                    f"servo {self.id} ({self.model.name}): Protocol 1.0 cannot report {fault.name}"
                )
            self._latch(fault)

    @property
    def input_voltage_v(self) -> float:
        """The supply voltage at the servo's input."""
        return float(self._plant.voltage_v)

    def power_cycle(self) -> None:
        """Power lost and back: like REBOOT, the RAM area to its defaults (torque off, Bus
        Watchdog 0, latched errors cleared) with the EEPROM kept, silent while it boots."""
        with self._lock:
            self._advance()
            logger.info("servo %d (%s): power cycle", self.id, self.model.name)
            saved = self._regs.values_in(Area.EEPROM)
            self._regs.fill_defaults(keep=())
            for name, value in saved.items():
                self._set(name, value)
            self._do_reboot()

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
                self._plant.voltage_v = float(input_voltage_v)
                self._check_voltage()
            if ambient_temperature_c is not None:
                self._plant.ambient_c = float(ambient_temperature_c)
            if load_torque_nm is not None:
                self._plant.load_nm = float(load_torque_nm)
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

    # ------------------------------------------------------------------ write path

    def _write_block(self, address: int, data: bytes, *, apply: bool) -> None:
        values = self._regs.decode_write(address, data)
        ctx = WriteContext(
            watchdog_error=self._watchdog.error,
            hardware_error_bits=self._errors.bits,
            shutdown_latched=self._shutdown_latched(),
            multi_turn_capable=self._multi_turn_capable,
        )
        validate_write(self._regs, values, ctx)
        if not apply:
            return
        old = {n: self._get(n) for n in values}
        for name, value in values.items():
            self._set(name, value)
        self._after_write(values, old)

    def _write_goal_position(self, data: bytes) -> None:
        """:meth:`_write_block` of a write of exactly Goal Position with the torque on and no
        watchdog error (Protocol 2.0): the same checks (the position limits in Position
        Control Mode, else the range) and errors, the same store and re-plan, without the
        general decoding and dispatch (tests compare both paths)."""
        value: int = self._goal_unpack(data)[0]
        get_or = self._get_or
        if get_or("operating_mode", OperatingMode.POSITION) == OperatingMode.POSITION:
            lo, hi = get_or("min_position_limit", 0), get_or("max_position_limit", 4095)
            if not lo <= value <= hi:
                raise self._regs.error(
                    ErrorNumber.DATA_LIMIT,
                    f"goal_position={value} outside position limits [{lo}, {hi}]",
                )
        elif abs(value) > 1_048_575:
            raise self._regs.error(ErrorNumber.DATA_RANGE, f"goal_position={value}")
        self._set("goal_position", value)
        # _after_write of {"goal_position"} with the torque on: a re-plan of the profile only
        self._replan(sync_drive=False)
        self._stale()

    def _after_write(self, values: dict[str, int], old: dict[str, int]) -> None:
        t = self._t
        goal_names = GOAL_FIELDS_2 if self.protocol == 2 else _P1_GOAL_FIELDS
        goal_written = any(n in values for n in goal_names)
        if self.protocol == 2:
            if "bus_watchdog" in values:
                if values["bus_watchdog"] == 0 and self._watchdog.error:
                    logger.info("servo %d: bus watchdog error cleared", self.id)
                    self._watchdog.error = False
                if self._watchdog.error:
                    self._set("bus_watchdog", -1)
                self._watchdog.last_s = t
            mode_changed = values.get("operating_mode", old.get("operating_mode")) != old.get(
                "operating_mode"
            )
            if mode_changed and values["operating_mode"] == OperatingMode.POSITION:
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
            wheel = mode is JointMode.WHEEL
            auto_on = "goal_position" in values or (wheel and "moving_speed" in values)
            if auto_on and not self._torque() and not self._shutdown_latched():
                self._set("torque_enable", 1)
                values = {**values, "torque_enable": 1}
        torque_change = "torque_enable" in values and values["torque_enable"] != old.get(
            "torque_enable", values["torque_enable"] ^ 1
        )
        if torque_change:
            if self._torque():
                self._torque_on_s = t
                self._watchdog.last_s = t
                if (
                    self.protocol == 2
                    and self._mode() in POSITION_MODES
                    and "goal_position" not in values
                ):
                    self._refresh()
                    self._set("goal_position", self._get("present_position"))
            else:
                self._torque_on_s = None
            self._update_overload_watch()
            self._replan()
        elif goal_written or any(n in values for n in _REPLAN_FIELDS):
            self._replan(sync_drive=not values.keys() <= _PROFILE_ONLY_FIELDS)
        else:
            self._sync_drive()
        # the present values are written into the register image at the next READ
        self._stale()

    # ------------------------------------------------------------------ state helpers

    def _torque(self) -> bool:
        return self._torque_reg() == 1

    def _mode(self) -> int:
        return self._get_or("operating_mode", OperatingMode.POSITION)

    def _shutdown_latched(self) -> bool:
        return self._errors.shutdown_latched(self._get_or("shutdown", 0))

    def _state(self) -> State:
        return self._plant.state_at(self._t)

    def _p1_mode(self, cw: int, ccw: int) -> JointMode:
        return protocol1_mode(cw, ccw, multi_turn_capable=self._multi_turn_capable)

    def _reset_turns(self) -> None:
        self._encoder.reset_turns(self._plant.state_at(self._t).position_rad)

    # ------------------------------------------------------------------ planning

    def _replan_hold_here(self) -> None:
        s = self._state()
        self._plant.command(hold(self._t, s.position_rad))
        self._refresh()
        if self._has("goal_position") and self.protocol == 2:
            self._set("goal_position", self._get("present_position"))

    def _replan(self, *, sync_drive: bool = True) -> None:
        """Hand the plant the setpoint the firmware runs now (from the present state).

        ``sync_drive=False``: the control loop's registers are known unchanged since they
        were last handed over (only profile registers were written)."""
        self._stale()
        t = self._t
        # The profile continues from the firmware's own setpoint while the loop runs; it
        # starts from the shaft when the torque comes on (equal for an ideal plant).
        torque = self._torque()
        s = self._plant.setpoint_state(t) if self._setpoint_live and torque else self._state()
        self._setpoint_live = torque
        p, v = s.position_rad, s.velocity_rad_s
        if not torque:
            self._plant.command(plan_velocity(t, p, v, 0.0, COAST_DECELERATION_RAD_S2))
            self._sync_drive()
            return
        if self._watchdog.error:
            self._plant.command(plan_velocity(t, p, v, 0.0, STEP_ACCELERATION_RAD_S2))
            self._profile_type = ProfileType.STEP
            self._sync_drive()
            return
        if self._protocol2:
            traj, self._profile_type = plan_protocol2(
                self._regs, self._encoder, self._motor, t, p, v
            )
        else:
            traj = plan_protocol1(
                self._regs,
                self._encoder,
                self._motor,
                t,
                p,
                v,
                multi_turn_capable=self._multi_turn_capable,
            )
        self._plant.command(traj)
        if sync_drive:
            self._sync_drive()

    def _sync_drive(self) -> None:
        """Hand the plant's control loop the registers in force now."""
        mode = None
        if not self._protocol2:
            mode = self._p1_mode(self._get("cw_angle_limit"), self._get("ccw_angle_limit"))
        self._plant.drive(
            drive_inputs(
                self._regs,
                self._encoder,
                torque_on=self._torque(),
                p_divisor=self._physics.p_divisor,
                joint_mode=mode,
            )
        )

    # ------------------------------------------------------------------ time evolution

    def _advance(self) -> None:
        target = self._clock.now_s()
        guard = 0
        watchdog = self._watchdog
        overload = self._overload
        wd_reg = self._watchdog_reg
        while self._t < target:
            guard += 1
            if guard > 10_000:  # pragma: no cover - defensive
                logger.error("servo %d: event loop did not converge", self.id)
                self._t = target
                break
            t_next = target
            event: _Event | None = None
            torque = self._torque()
            # BusWatchdog.expiry_s, written out (active with the torque on and a value >= 1)
            if wd_reg is not None and torque and not watchdog.error:
                value = wd_reg()
                if value >= 1:
                    wd = watchdog.last_s + value * WATCHDOG_UNIT_S
                    if wd <= t_next:
                        t_next, event = max(wd, self._t), _Event.WATCHDOG
            bits = self._errors.bits
            since = overload.since_s  # OverloadDetector.due_s, written out
            if since is not None and not bits & _OVERLOAD_BIT:
                t_ol = since + OVERLOAD_DETECT_S
                if t_ol <= t_next:
                    t_next, event = max(t_ol, self._t), _Event.OVERLOAD
            limit = None if bits & _OVERHEATING_BIT else float(self._temp_limit_reg())
            t_cross = self._plant.advance_temperature(self._t, t_next, torque, limit)
            if t_cross is not None:
                self._t = t_cross
                logger.warning("servo %d: temperature limit reached", self.id)
                self._latch(HardwareFault.OVERHEATING)
                continue
            self._t = t_next
            if event is _Event.WATCHDOG:
                self._expire_watchdog()
            elif event is _Event.OVERLOAD:
                logger.warning("servo %d: persistent overload", self.id)
                self._latch(HardwareFault.OVERLOAD)
        if self._physical:
            # The motor's own torque: sampled at every access, as the firmware watches its
            # current (a load it cannot hold keeps it at the stall torque while it sags).
            self._update_overload_watch()

    def _expire_watchdog(self) -> None:
        logger.warning("servo %d (%s): bus watchdog expired", self.id, self.model.name)
        self._watchdog.error = True
        self._stale()
        self._set("bus_watchdog", -1)
        self._replan()

    def _latch(self, fault: HardwareFault) -> None:
        self._stale()
        self._errors.latch(fault)
        self._set_if("hardware_error_status", self._errors.bits)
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
        tolerated = self._physics.overvoltage_tolerated_v
        field = self._fields.get("max_voltage_limit")
        if tolerated is not None and field is not None and self._get(field.name) == field.default:
            # Measured: a real XL330 at its default limits keeps its torque at 7.4 V (BAM).
            hi = max(hi, tolerated)
        if not lo <= self._plant.voltage_v <= hi:
            self._latch(HardwareFault.INPUT_VOLTAGE)

    def _update_overload_watch(self) -> None:
        torque = self._torque()
        over = torque and abs(self._plant.load_nm) > self._motor.stall_torque_nm
        if torque and not over and self._physical:
            over = self._plant.at_stall()  # type: ignore[attr-defined]
        overload = self._overload  # OverloadDetector.update, written out
        if not over:
            overload.since_s = None
        elif overload.since_s is None:
            overload.since_s = self._t

    def _do_reboot(self) -> None:
        self._errors.clear()
        self._watchdog.clear()
        self._pending = None
        self._torque_on_s = None
        self._overload.reset()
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
            self._watchdog.last_s = self._t
            self._replan()
            self._refresh()

    def _goal_from_present(self) -> None:
        """At boot the firmware initialises Goal Position from Present Position."""
        if not (self._has("goal_position") and self._has("present_position")):
            return
        pos = self._get("present_position")
        if self.protocol == 1:
            cw, ccw = self._get_or("cw_angle_limit", 0), self._get_or("ccw_angle_limit", 0)
            if self._p1_mode(cw, ccw) is JointMode.JOINT:
                pos = max(cw, min(ccw, pos))
        else:
            lo, hi = self._get_or("min_position_limit", 0), self._get_or("max_position_limit", 0)
            if self._mode() == OperatingMode.POSITION and lo <= hi:
                pos = max(lo, min(hi, pos))
        self._set("goal_position", pos)

    # ------------------------------------------------------------------ present values

    def _stale(self) -> None:
        """The register image no longer matches the state: refresh at the next READ."""
        self._dirty = True
        self._pv_t = -math.inf

    def _refresh_for(self, address: int, length: int) -> None:
        """Bring the registers a READ of ``length`` bytes at ``address`` sees up to date."""
        if not self._dirty and self._t == self._refresh_t:
            return
        if self._pv_lo <= address and address + length <= self._pv_hi:
            if self._pv_t != self._t:
                self._refresh_pv()
        else:
            self._refresh(reuse_pv=True)

    def _refresh_pv(self) -> None:
        """Present Position and Present Velocity (Protocol 2.0: written to the registers)."""
        self._pv_t = self._t
        plant = self._plant
        encoder = self._encoder
        s = plant.state_at(self._t)
        rev = encoder.reverse()
        pos_f = encoder.raw_ticks(s.position_rad, rev)
        measured = plant.measured()
        if measured is not None and measured.position_noise_ticks > 0.0:
            pos_f += self._rng.gauss(0.0, measured.position_noise_ticks)
        vel_reg = _round(rev * s.velocity_rad_s / encoder.velocity_unit_rad_s)
        self._pv = (pos_f, vel_reg)
        if self._protocol2:
            self._set_present_position(_round(pos_f))
            self._set_present_velocity(vel_reg)

    def _refresh(self, *, reuse_pv: bool = False) -> None:
        """Write the measured/derived values into the register image (``reuse_pv``: keep
        Present Position/Velocity if they were refreshed at this instant)."""
        if not (reuse_pv and self._pv_t == self._t):
            self._refresh_pv()
        self._dirty = False
        self._refresh_t = self._t
        plant = self._plant
        s = plant.state_at(self._t)
        rev = self._encoder.reverse()
        torque_on = self._torque()
        torque_nm = plant.torque_nm(s.acceleration_rad_s2, torque_on)
        measured = plant.measured()
        if measured is None:
            current_a = motor_current_a(self._motor, torque_nm)
        else:
            current_a = measured.current_a if torque_on else 0.0
        pos_f, vel_reg = self._pv
        if self._protocol2:
            self._refresh2(s, pos_f, vel_reg, torque_nm, current_a, rev, torque_on)
            if measured is not None:
                self._refresh_measured2(measured.duty if torque_on else 0.0, rev, torque_on)
        else:
            self._refresh1(s, pos_f, torque_nm)
        self._set_if("present_temperature", _round(plant.temperature_c))

    def _refresh_measured2(self, duty: float, rev: int, torque_on: bool) -> None:
        """Present PWM and the trajectory registers of a physical plant; the following error."""
        set_if = self._set_if
        encoder = self._encoder
        sp = self._plant.setpoint_state(self._t)
        traj_pos = _round(encoder.raw_ticks(sp.position_rad))
        set_if("position_trajectory", traj_pos)
        vel_unit = encoder.velocity_unit_rad_s
        set_if("velocity_trajectory", _round(rev * sp.velocity_rad_s / vel_unit))
        set_if("present_pwm", _round(rev * duty * 885.0))
        if (
            torque_on
            and self._mode() in POSITION_MODES
            and self._has("present_position")
            and abs(traj_pos - self._get("present_position")) > FOLLOWING_ERROR_TICKS
        ):
            set_if("moving_status", self._get_or("moving_status", 0) | 0x08)

    def _refresh2(
        self,
        s: State,
        pos_f: float,
        vel_reg: int,
        torque_nm: float,
        current_a: float,
        rev: int,
        torque_on: bool,
    ) -> None:
        set_if, get_or, has = self._set_if, self._get_or, self._has
        motor = self._motor
        pos = _round(pos_f)  # Present Position/Velocity are written by _refresh_pv
        set_if("position_trajectory", pos)
        set_if("velocity_trajectory", vel_reg)
        if has("present_current"):
            noise = self._rng.choice((-1, 0, 1)) if torque_on else 0
            reg = _round(rev * current_a / self._current_unit_a) + noise
            lim = get_or("current_limit", 0)
            if lim > 0:
                reg = max(-lim, min(lim, reg))
            self._set("present_current", reg)
        if has("present_load"):
            pct = rev * torque_nm / motor.stall_torque_nm * 100.0
            noise = self._rng.choice((-1, 0, 1)) if torque_on else 0
            self._set("present_load", max(-1000, min(1000, _round(pct * 10.0) + noise)))
        pwm_lim = get_or("pwm_limit", 885)
        frac = s.velocity_rad_s / (motor.no_load_speed_rpm * RPM_TO_RAD_S)
        frac += current_a / motor.stall_current_a
        frac = max(-1.0, min(1.0, frac)) if torque_on else 0.0
        set_if("present_pwm", _round(rev * frac * pwm_lim))
        set_if("present_input_voltage", _round(self._plant.voltage_v * 10.0))
        set_if("realtime_tick", int((self._t - self._boot_s) * 1000.0) % _TICK_WRAP)
        set_if("hardware_error_status", self._errors.bits)
        set_if("registered_instruction", 1 if self._pending is not None else 0)
        moving = abs(vel_reg) > get_or("moving_threshold", 10)
        set_if("moving", 1 if moving else 0)
        if self._watchdog.error:
            set_if("bus_watchdog", -1)
        status = 0
        if torque_on:
            ongoing = self._plant.ongoing(self._t)
            if ongoing:
                status |= 0x02
            elif self._mode() in POSITION_MODES:
                if has("goal_position") and abs(self._get("goal_position") - pos) <= 1:
                    status |= 0x01
            else:
                status |= 0x01
            status |= int(self._profile_type) << 4
        set_if("moving_status", status)

    def _refresh1(self, s: State, pos_f: float, torque_nm: float) -> None:
        cw, ccw = self._get_or("cw_angle_limit", 0), self._get_or("ccw_angle_limit", 0)
        mode = self._p1_mode(cw, ccw)
        top = self.model.ticks_per_rev - 1
        if mode is JointMode.MULTI_TURN:
            pos = _round(pos_f)
        elif mode is JointMode.WHEEL:
            full = self._encoder.ticks_per_rad * 2.0 * math.pi
            pos = min(top, _round(pos_f % full))
        else:
            pos = max(0, min(top, _round(pos_f)))
        self._set_if("present_position", pos)
        mag = min(1023, _round(abs(s.velocity_rad_s) / self._encoder.velocity_unit_rad_s))
        self._set_if("present_speed", mag | (0x400 if s.velocity_rad_s < 0 and mag else 0))
        load = min(1023, _round(abs(torque_nm) / self._motor.stall_torque_nm * 1023))
        self._set_if("present_load", load | (0x400 if torque_nm < 0 and load else 0))
        self._set_if("present_voltage", _round(self._plant.voltage_v * 10.0))
        self._set_if("registered", 1 if self._pending is not None else 0)
        moving = self._plant.ongoing(self._t) or abs(s.velocity_rad_s) > 1e-3
        self._set_if("moving", 1 if moving else 0)
