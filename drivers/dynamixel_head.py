"""A Dynamixel pan-tilt (or N-axis) head over the ROBOTIS ``dynamixel-sdk``.

Operating mode: **position control** for both behaviours (docs/drivers.md explains why).
A saccade is a goal position reached by the servo's own profile generator; smooth pursuit
streams goal positions a short lead ahead of the present position together with a
Profile Velocity equal to the commanded speed, so that the servo moves at the commanded
velocity while its position loop keeps it exactly where the daemon wants it. Switching
between velocity and position mode would need torque off (an EEPROM write) in the middle
of tracking; one mode avoids that, and a servo left alone holds its last goal.

Each control cycle is one bus read (fast sync read of Present Velocity + Present Position
on Protocol 2.0; sync read where fast sync read is not supported; one read per servo on
Protocol 1.0, which has no sync read) and one sync write of (Profile Velocity, Goal
Position) — or (Goal Position, Moving Speed) on Protocol 1.0.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import struct
import termios
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    COMM_TX_FAIL,
    DXL_MAKEWORD,
    GroupSyncWrite,
)
from dynamixel_sdk.protocol2_packet_handler import (
    PKT_ID,
    PKT_INSTRUCTION,
    PKT_LENGTH_H,
    PKT_LENGTH_L,
    PKT_PARAMETER0,
)
from dynamixel_sdk.robotis_def import INST_FAST_SYNC_READ, INST_SYNC_WRITE

from foveate.control.errors import FoveateError
from foveate.control.types import FloatArray
from foveate.drivers.control_tables import (
    ALERT_BIT,
    BROADCAST_ID,
    ERROR_NUMBER_MASK,
    P1_HARDWARE_BITS,
    P1_REFUSAL_BITS,
    OperatingMode,
)
from foveate.drivers.dynamixel_port import (
    PortError,
    PortHandler,
    packet_handler,
    warn_if_slow_latency,
)
from foveate.drivers.dynamixel_registers import (
    HW_ERROR_BITS,
    P1_ERROR_BITS,
    Family,
    family_of,
)
from foveate.drivers.interfaces import (
    BusErrorKind,
    Clock,
    CommandReport,
    Fault,
    HeadState,
    MonotonicClock,
)
from foveate.drivers.limits import clamp_position_axes, clamp_velocity_axes

log = logging.getLogger(__name__)

_PROFILE_ACCEL_RAD_S2 = 214.577 * 2.0 * math.pi / 3600.0  # one Profile Acceleration unit

#: One servo's part of a fast sync read reply of Present Velocity + Present Position:
#: error, id, velocity (int32), position (int32).
_FAST_SEGMENT = struct.Struct("<BBii")
#: One axis's data of the sync write: Profile Velocity, Goal Position (unsigned 32-bit).
_WRITE_DATA = struct.Struct("<II")
_READ_LENGTH = 8  # Present Velocity (4) + Present Position (4), adjacent on Protocol 2.0
_F64 = np.dtype(np.float64)
#: A named tuple made from all its fields at once (``tuple.__new__(cls, values)``).
_new_tuple = tuple.__new__


class BusError(FoveateError, ConnectionError):
    """A bus transaction failed; ``kind`` says how, ``servo_id`` which servo (if one)."""

    def __init__(self, message: str, kind: BusErrorKind, servo_id: int | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.servo_id = servo_id


class HeadConfigError(FoveateError, ValueError):
    """The head's configuration does not match the servos found on the bus."""


@dataclass(frozen=True)
class AxisConfig:
    """One joint: a servo and the map between its ticks and the joint angle.

    ``joint = zero_offset_rad + direction * servo_angle / gear_ratio`` where ``servo_angle``
    is the horn angle from the centre tick. Limits are joint limits.
    """

    name: str
    id: int
    model: str
    min_rad: float
    max_rad: float
    max_velocity_rad_s: float
    max_acceleration_rad_s2: float = 30.0
    zero_offset_rad: float = 0.0
    direction: int = 1
    gear_ratio: float = 1.0
    #: Feedforward 1st Gain written at start-up (Protocol 2.0; None: left as the servo has it).
    velocity_feedforward_gain: int | None = None
    #: Position I Gain written at start-up (Protocol 2.0; None: left as the servo has it).
    position_i_gain: int | None = None


@dataclass(frozen=True)
class BusConfig:
    """The serial bus: port (path or pyserial URL), baud rate and protocol settings."""

    port: str
    baudrate: int = 1_000_000
    protocol: int = 2
    return_delay_time_us: int = 0
    status_return_level: int = 2
    watchdog_ms: int = 100
    latency_ms: float = 1.0
    retries: int = 1
    pursuit_lead_s: float = 0.02


class _Axis:
    """Unit conversion for one axis."""

    def __init__(self, cfg: AxisConfig, fam: Family) -> None:
        self.cfg = cfg
        self.fam = fam
        self.k = cfg.direction * cfg.gear_ratio  # servo rad per joint rad
        self.id = cfg.id
        self.min_rad = cfg.min_rad
        self.max_rad = cfg.max_rad
        self.max_velocity_rad_s = cfg.max_velocity_rad_s
        self._zero = cfg.zero_offset_rad
        self._center = fam.center_tick
        self._rad_per_tick = fam.rad_per_tick
        self._rad_s_per_unit = fam.rad_s_per_velocity_unit

    def to_ticks(self, q: float) -> int:
        servo = self.k * (q - self._zero)
        return round(self._center + servo / self._rad_per_tick)

    def from_ticks(self, ticks: int) -> float:
        servo = (ticks - self._center) * self._rad_per_tick
        return self._zero + servo / self.k

    def speed_units(self, qdot_abs: float) -> int:
        return math.ceil(abs(self.k) * qdot_abs / self._rad_s_per_unit)

    def from_velocity_units(self, units: int) -> float:
        return units * self._rad_s_per_unit / self.k


def _signed(data: Sequence[int], size: int) -> int:
    v = int.from_bytes(bytes(data[:size]), "little", signed=False)
    if v >= 1 << (8 * size - 1):
        v -= 1 << (8 * size)
    return v


def _p1_speed(raw: int) -> int:
    """Protocol 1.0 present speed: bits 0-9 magnitude, bit 10 direction (CW negative)."""
    mag = raw & 0x3FF
    return -mag if raw & 0x400 else mag


class DynamixelHead:
    """An N-axis head of Dynamixel servos on one bus (see the module docstring)."""

    def __init__(
        self, bus: BusConfig, axes: Sequence[AxisConfig], clock: Clock | None = None
    ) -> None:
        if not axes:
            raise HeadConfigError("a head needs at least one axis")
        fams = {family_of(a.model) for a in axes}
        if len(fams) != 1:
            raise HeadConfigError("all axes of a head must use one control-table family")
        self.family = fams.pop()
        if self.family.protocol != bus.protocol:
            raise HeadConfigError(
                f"bus protocol {bus.protocol} does not match {self.family.name} servos "
                f"(protocol {self.family.protocol})"
            )
        ids = [a.id for a in axes]
        if len(set(ids)) != len(ids):
            raise HeadConfigError(f"servo ids must be unique, got {ids}")
        for a in axes:
            if not a.min_rad < a.max_rad:
                raise HeadConfigError(f"axis {a.name} (id {a.id}): min_rad must be < max_rad")
            if a.direction not in (1, -1) or a.gear_ratio <= 0 or a.max_velocity_rad_s <= 0:
                raise HeadConfigError(
                    f"axis {a.name} (id {a.id}): direction must be ±1 and gear_ratio, "
                    "max_velocity_rad_s positive"
                )
        self.bus = bus
        self.clock: Clock = clock or MonotonicClock()
        self.axes = [_Axis(a, self.family) for a in axes]
        #: Per axis (zero offset, centre tick, rad per tick, k, rad/s per velocity unit):
        #: the conversions of every read, without a method call per value.
        self._read_units = [
            (a._zero, a._center, a._rad_per_tick, a.k, a._rad_s_per_unit) for a in self.axes
        ]
        self.ids = ids
        self.fast_sync_read = all(a.model in self.family.fast_sync_read_models for a in axes)
        self.port: PortHandler | None = None
        self.ph: Any = None
        self._last = np.zeros(len(axes)), np.zeros(len(axes))
        self._last_q: list[float] = [0.0] * len(axes)  # the last positions read, as floats
        self._last_t = 0.0
        self._lo = [a.min_rad for a in axes]
        self._hi = [a.max_rad for a in axes]
        self._vmax = [a.max_velocity_rad_s for a in axes]
        # The two packets of every cycle (Protocol 2.0), built once: the fast sync read
        # request never changes, and the sync write changes only in its data bytes. The
        # SDK frames them (header, CRC), writes and receives them as its own group calls
        # would (see _read_fast and _send).
        self._fast_read_packet: list[int] | None = None
        self._fast_read_framed: bytes | None = None  # the request as the SDK framed it
        self._bus_clean = False  # the last cycle's transaction ended cleanly
        self._write_packet: bytearray | None = None
        if self.family.protocol == 2:
            read_start = self.family.reg("present_velocity").address
            assert self.family.reg("present_position").address == read_start + 4
            write_start = self.family.reg("profile_velocity").address
            assert self.family.reg("goal_position").address == write_start + 4
            if self.fast_sync_read:
                self._fast_read_packet = self._sync_packet(
                    INST_FAST_SYNC_READ, read_start, _READ_LENGTH, list(ids)
                )
            params = [b for i in ids for b in (i, *[0] * 8)]
            # A bytearray: the CRC and the write take it as it is (a list would be turned
            # into bytes twice per cycle); the SDK indexes and slices it as its own list.
            self._write_packet = bytearray(
                self._sync_packet(INST_SYNC_WRITE, write_start, 8, params)
            )
        #: Where each axis's 8 data bytes sit in the sync write packet.
        self._write_offsets = [PKT_PARAMETER0 + 4 + 9 * i + 1 for i in range(len(ids))]
        self._rx_timeout_length = (11 + _READ_LENGTH) * len(ids)  # as the SDK's syncReadTx
        #: Per axis (offset in the packet, |k|, rad/s per velocity unit, k, zero offset,
        #: centre tick, rad per tick): the conversions of every write.
        self._write_units = [
            (off, abs(a.k), a._rad_s_per_unit, a.k, a._zero, a._center, a._rad_per_tick)
            for off, a in zip(self._write_offsets, self.axes, strict=True)
        ]
        self.errors = {
            BusErrorKind.TIMEOUT: 0,
            BusErrorKind.CORRUPT: 0,
            BusErrorKind.SERVO_ERROR: 0,
            BusErrorKind.PORT_GONE: 0,
        }
        self.clamp_count = 0
        self.latency_timer_ms: int | None = None
        # Error bits that mean "instruction refused" (not a latched hardware state).
        self._refusal_mask = ERROR_NUMBER_MASK if bus.protocol == 2 else int(P1_REFUSAL_BITS)

    @staticmethod
    def _sync_packet(instruction: int, start: int, length: int, params: list[int]) -> list[int]:
        """A Protocol 2.0 sync instruction to the broadcast id, as the SDK's syncReadTx
        and syncWriteTxOnly lay it out (header and CRC are filled in by its txPacket)."""
        packet = [0] * (len(params) + 14)
        packet[PKT_ID] = BROADCAST_ID
        packet[PKT_LENGTH_L] = (len(params) + 7) & 0xFF
        packet[PKT_LENGTH_H] = (len(params) + 7) >> 8
        packet[PKT_INSTRUCTION] = instruction
        packet[PKT_PARAMETER0 : PKT_PARAMETER0 + 4] = [
            start & 0xFF,
            start >> 8,
            length & 0xFF,
            length >> 8,
        ]
        packet[PKT_PARAMETER0 + 4 : PKT_PARAMETER0 + 4 + len(params)] = params
        return packet

    # -- properties --------------------------------------------------------------------

    @property
    def n_axes(self) -> int:
        return len(self.axes)

    # -- connection and setup ----------------------------------------------------------

    def connect(self, *, torque_on: bool = True, refuse_latched: bool = False) -> None:
        """Open the port, check every servo's model by ping, and configure the servos
        (``refuse_latched``: a servo with a latched hardware error is a HeadConfigError)."""
        self.latency_timer_ms = warn_if_slow_latency(self.bus.port)
        port = PortHandler(self.bus.port, latency_ms=self.bus.latency_ms)
        port.setBaudRate(self.bus.baudrate)  # opens the port (raises PortError)
        self.port = port
        self.ph = packet_handler(self.bus.protocol)
        for ax in self.axes:
            number = self._ping(ax.cfg.id)
            expected = self.family.models[ax.cfg.model]
            if number != expected:
                found = next(
                    (m for f in (self.family,) for m, n in f.models.items() if n == number),
                    f"model number {number}",
                )
                raise HeadConfigError(
                    f"servo id {ax.cfg.id} ({ax.cfg.name}): expected {ax.cfg.model} "
                    f"(model number {expected}), found {found}"
                )
        self._stop_if_moving()
        if refuse_latched:
            latched = self.faults()
            if latched:
                ids = sorted({sid for sid, _ in latched})
                what = ", ".join(f"id {sid}: {f.value}" for sid, f in latched)
                raise HeadConfigError(
                    f"servo id {ids[0]} has a latched hardware error ({what}): not driven"
                )
        self.configure(torque_on=torque_on)

    def _stop_if_moving(self) -> None:
        """Servos still moving when the daemon starts (a killed predecessor's last goal,
        before their watchdog fires) are held where they are before anything else."""
        state = self.read_state()
        if state.fresh and float(np.max(np.abs(state.velocities_rad_s))) > 0.02:
            log.warning("servos are moving at start-up (a previous daemon?): stopping them")
            self._hold(state.positions_rad)

    def _ping(self, servo_id: int) -> int:
        ph = self._ph()
        for attempt in range(self.bus.retries + 1):
            with self._port_errors(servo_id):
                number, result, error = ph.ping(self._port(), servo_id)
            if result == COMM_SUCCESS:
                return int(number)
            log.debug("ping id %d attempt %d: %s", servo_id, attempt, ph.getTxRxResult(result))
        raise BusError(
            f"servo id {servo_id} does not answer ping on {self.bus.port}: "
            f"{ph.getTxRxResult(result)}",
            BusErrorKind.TIMEOUT,
            servo_id,
        )

    @contextlib.contextmanager
    def _port_errors(self, servo_id: int | None = None) -> Iterator[None]:
        """Turn a failing serial port into a BusError, leaving the SDK usable."""
        try:
            yield
        except PortError as exc:
            self.errors[BusErrorKind.PORT_GONE] += 1
            self._release_if_gone()
            raise BusError(str(exc), BusErrorKind.PORT_GONE, servo_id) from exc

    # -- losing and regaining the port -------------------------------------------------

    @property
    def connected(self) -> bool:
        """False once the port failed (its descriptor is then closed) or was closed."""
        return self.port is not None

    def release_port(self) -> None:
        """Close the port's descriptor at once (idempotent). A descriptor held on a
        vanished adapter would make the kernel give the returning one another name."""
        port, self.port = self.port, None
        if port is None:
            return
        port.is_using = False
        try:
            port.closePort()
        except Exception as exc:  # noqa: BLE001 - the device is gone: closing must not raise
            log.debug("closing the failed port %s: %s", self.bus.port, exc)

    def _release_if_gone(self) -> None:
        """After a port error: close the port if the device vanished (its path is gone or
        its descriptor fails, as a hung-up tty does); a transient error keeps it open."""
        port = self.port
        if port is None:
            return
        port.is_using = False
        fd = getattr(port.ser, "fd", None)
        gone = not self.device_present()
        if not gone and isinstance(fd, int):
            try:
                termios.tcgetattr(fd)
            except (termios.error, OSError):
                gone = True
        if gone:
            self.release_port()

    def device_present(self) -> bool:
        """Whether the configured device path exists (URLs always count as present)."""
        return "://" in self.bus.port or os.path.exists(self.bus.port)

    def reconnect(self, torque_on: bool) -> None:
        """Reopen the port after it vanished: ping every id and check its model, refuse a
        servo with a latched hardware error, configure as at start-up (torque on only if
        ``torque_on``). On any failure the port is closed again and the error raised."""
        self.release_port()
        try:
            self.connect(torque_on=torque_on, refuse_latched=True)
        except BaseException:
            self.release_port()
            raise

    def _flush_late_replies(self) -> None:
        """Before a retry: let a late reply arrive and discard it, so that it cannot be
        taken for the reply to the retried instruction (setup paths only)."""
        time.sleep((2.0 * self.bus.latency_ms + 2.0) / 1000.0)
        self._port().clearPort()

    def _ph(self) -> Any:
        if self.ph is None:
            raise BusError("head is not connected", BusErrorKind.PORT_GONE)
        return self.ph

    def _port(self) -> PortHandler:
        if self.port is None:
            raise BusError("head is not connected", BusErrorKind.PORT_GONE)
        return self.port

    def _write(self, servo_id: int, name: str, value: int) -> None:
        reg = self.family.reg(name)
        ph = self._ph()
        fn = {1: ph.write1ByteTxRx, 2: ph.write2ByteTxRx, 4: ph.write4ByteTxRx}[reg.size]
        raw = value & ((1 << (8 * reg.size)) - 1)
        for _ in range(self.bus.retries + 1):
            with self._port_errors(servo_id):
                result, error = fn(self._port(), servo_id, reg.address, raw)
            if result == COMM_SUCCESS and not error & self._refusal_mask:
                return
            self._flush_late_replies()
        raise BusError(
            f"servo id {servo_id}: writing {name}={value} failed: "
            f"{ph.getTxRxResult(result)} {ph.getRxPacketError(error)}",
            BusErrorKind.SERVO_ERROR if result == COMM_SUCCESS else BusErrorKind.TIMEOUT,
            servo_id,
        )

    def _read(self, servo_id: int, name: str) -> int:
        reg = self.family.reg(name)
        ph = self._ph()
        for _ in range(self.bus.retries + 1):
            with self._port_errors(servo_id):
                data, result, error = ph.readTxRx(self._port(), servo_id, reg.address, reg.size)
            if result == COMM_SUCCESS:
                return _signed(data, reg.size)
            self._flush_late_replies()
        raise BusError(
            f"servo id {servo_id}: reading {name} failed: {ph.getTxRxResult(result)}",
            BusErrorKind.TIMEOUT,
            servo_id,
        )

    def _write_verified(self, servo_id: int, name: str, value: int) -> None:
        self._write(servo_id, name, value)
        back = self._read(servo_id, name)
        if back != value:
            # A late reply to an earlier, retried instruction can pass the SDK's checks as
            # this read's reply (it does not compare the status length with the request):
            # discard whatever is in flight and read once more before concluding.
            self._flush_late_replies()
            back = self._read(servo_id, name)
        if back != value:
            raise HeadConfigError(
                f"servo id {servo_id}: {name} reads back {back} after writing {value}"
            )

    def configure(self, servo_ids: Sequence[int] | None = None, *, torque_on: bool = True) -> None:
        """Write and read back the setup registers, then enable torque (unless
        ``torque_on`` is False) and the watchdog, on every axis or on the given servos
        only (the others keep running)."""
        fam = self.family
        for ax in self.axes:
            if servo_ids is not None and ax.cfg.id not in servo_ids:
                continue
            sid = ax.cfg.id
            self._write(sid, "torque_enable", 0)
            self._write_verified(sid, "return_delay_time", self.bus.return_delay_time_us // 2)
            lo, hi = sorted((ax.to_ticks(ax.cfg.min_rad), ax.to_ticks(ax.cfg.max_rad)))
            if lo < fam.tick_min or hi > fam.tick_max:
                raise HeadConfigError(
                    f"axis {ax.cfg.name} (id {sid}): limits [{ax.cfg.min_rad:.3f}, "
                    f"{ax.cfg.max_rad:.3f}] rad map to ticks [{lo}, {hi}], outside the "
                    f"servo's range [{fam.tick_min}, {fam.tick_max}]"
                )
            if fam.protocol == 2:
                if self.bus.watchdog_ms:
                    self._write(sid, "bus_watchdog", 0)
                self._write_verified(sid, "operating_mode", OperatingMode.POSITION)
                self._write_verified(sid, "drive_mode", 0)
                self._write_verified(sid, "homing_offset", 0)
                self._write_verified(sid, "min_position_limit", lo)
                self._write_verified(sid, "max_position_limit", hi)
                vlim = ax.speed_units(ax.cfg.max_velocity_rad_s)
                self._write_verified(sid, "velocity_limit", vlim)
                acc = int(
                    math.ceil(abs(ax.k) * ax.cfg.max_acceleration_rad_s2 / _PROFILE_ACCEL_RAD_S2)
                )
                self._write_verified(sid, "profile_acceleration", max(1, acc))
                if ax.cfg.velocity_feedforward_gain is not None:
                    self._write_verified(
                        sid, "feedforward_1st_gain", ax.cfg.velocity_feedforward_gain
                    )
                if ax.cfg.position_i_gain is not None:
                    self._write_verified(sid, "position_i_gain", ax.cfg.position_i_gain)
            else:
                self._write_verified(sid, "cw_angle_limit", lo)
                self._write_verified(sid, "ccw_angle_limit", hi)
            self._write_verified(sid, "status_return_level", self.bus.status_return_level)
            self._write(sid, "torque_enable", 1 if torque_on else 0)
        if not fam.bus_watchdog:
            log.warning(
                "%s servos have no bus watchdog: if the daemon dies they hold their last goal",
                fam.name,
            )
        state = self.read_state()
        if state.fresh:
            self._hold(state.positions_rad)
        self.arm()

    def arm(self) -> None:
        """Arm the Bus Watchdog (Protocol 2.0): from now on the servos stop by themselves
        if no packet reaches them for ``watchdog_ms``. The loop calls this again right
        before its first tick, so that a slow start-up cannot expire it unnoticed."""
        if not (self.family.bus_watchdog and self.bus.watchdog_ms):
            return
        units = max(1, min(127, int(round(self.bus.watchdog_ms / 20.0))))
        for sid in self.ids:
            if self._read(sid, "bus_watchdog") == -1:
                self._write(sid, "bus_watchdog", 0)
                self._hold_one(sid)
            self._write_verified(sid, "bus_watchdog", units)

    def _hold_one(self, servo_id: int) -> None:
        state = self.read_state()
        if state.fresh:
            self._hold(state.positions_rad)

    # -- state -------------------------------------------------------------------------

    def read_state(self) -> HeadState:
        """One bus read of every axis; on failure the last values with ``fresh=False``."""
        if self.port is None:  # the port is gone (counted once, when it failed)
            pos, v = self._last
            return HeadState(
                pos.copy(),
                v.copy(),
                self._last_t,
                False,
                False,
                f"bus port {self.bus.port} is not open",
                BusErrorKind.PORT_GONE,
            )
        t0 = self.clock.now_s()
        try:
            if self._fast_read_packet is not None:
                ticks, vel, alert = self._read_fast()
            elif self.family.protocol == 2:
                ticks, vel, alert = self._read_p2()
            else:
                ticks, vel, alert = self._read_p1()
        except BusError as exc:
            self.errors[exc.kind] += 1
            kind: BusErrorKind | None = exc.kind
            if exc.kind is BusErrorKind.PORT_GONE:
                self._release_if_gone()
                if self.port is not None:
                    kind = None  # a transient port error: the port stays open
            pos, v = self._last
            return HeadState(pos.copy(), v.copy(), self._last_t, False, False, str(exc), kind)
        t1 = self.clock.now_s()
        # _Axis.from_ticks and from_velocity_units, inlined (the same operations)
        q = [
            z + (t - c) * r / k for (z, c, r, k, _), t in zip(self._read_units, ticks, strict=True)
        ]
        pos = np.array(q)
        v = np.array([u * w / k for (_, _, _, k, w), u in zip(self._read_units, vel, strict=True)])
        self._last = pos, v
        self._last_q = q
        self._last_t = 0.5 * (t0 + t1)
        # Every field, in HeadState's order (the named tuple's __new__ is a Python call).
        return _new_tuple(HeadState, (pos, v, self._last_t, True, alert, None, None))

    def _read_fast(self) -> tuple[list[int], list[int], bool]:
        """Fast sync read of Present Velocity + Present Position (Protocol 2.0): the
        prebuilt request through the SDK's txPacket, the reply through its rxPacket,
        exactly as its syncReadTx + fastSyncReadRx send and receive them (on Protocol 2.0
        the packet handler's txPacket and rxPacket are the SDK's, computed faster: see
        dynamixel_port)."""
        ph = self._ph()
        port = self._port()
        packet = self._fast_read_packet
        assert packet is not None
        last = COMM_RX_TIMEOUT
        clean = self._bus_clean
        self._bus_clean = False
        try:
            for _ in range(self.bus.retries + 1):
                if clean:
                    port.input_known_clean()
                framed = self._fast_read_framed
                if framed is None:
                    result = ph.txPacket(port, packet)
                    if result != COMM_SUCCESS:
                        last = result
                        continue
                    # The request never changes: the bytes the SDK framed (header, CRC,
                    # stuffing) are sent as they are from now on.
                    total = DXL_MAKEWORD(packet[PKT_LENGTH_L], packet[PKT_LENGTH_H]) + 7
                    self._fast_read_framed = bytes(packet[:total])
                else:
                    port.clearPort()
                    if port.writePort(framed) != len(framed):
                        last = COMM_TX_FAIL
                        continue
                port.setPacketTimeout(self._rx_timeout_length)
                # The reply as the handler gathered it (a bytearray), where it can say so.
                rx_raw = getattr(ph, "rx_packet_raw", None)
                rx, result = (rx_raw or ph.rxPacket)(port, True)
                if result != COMM_SUCCESS:
                    last = result
                    clean = False
                    continue
                parsed = self._parse_fast(rx)
                self._bus_clean = True
                return parsed
        except PortError as exc:
            raise BusError(str(exc), BusErrorKind.PORT_GONE) from exc
        raise self._comm_error(last, "sync read")

    def _parse_fast(self, rx: Sequence[int]) -> tuple[list[int], list[int], bool]:
        """The servos' parts of a fast sync read status packet: per servo error, id,
        Present Velocity, Present Position and a CRC (checked by the SDK for the whole
        packet)."""
        seg = _READ_LENGTH + 4
        ids = self.ids
        raw = bytes(rx) if rx[PKT_ID] == BROADCAST_ID else b""
        if len(raw) >= PKT_PARAMETER0 + (len(ids) - 1) * seg + _FAST_SEGMENT.size:
            ticks, vel, alert = [], [], False
            unpack = _FAST_SEGMENT.unpack_from
            for i, sid in enumerate(ids):
                err, got, v, pos = unpack(raw, PKT_PARAMETER0 + i * seg)
                if got != sid:
                    break  # not in the order asked: sorted out below
                ticks.append(pos)
                vel.append(v)
                alert = alert or bool(err & ALERT_BIT)
            else:
                return ticks, vel, alert
        found: dict[int, tuple[int, int, int]] = {}
        for i in range(len(ids)):
            off = PKT_PARAMETER0 + i * seg
            if len(raw) < off + _FAST_SEGMENT.size:
                break
            err, sid, v, pos = _FAST_SEGMENT.unpack_from(raw, off)
            found[sid] = (err, v, pos)
        if len(found) != len(ids) or any(i not in found for i in ids):
            raise BusError(
                f"fast sync read answered ids {sorted(found)}, expected {self.ids}",
                BusErrorKind.CORRUPT,
            )
        parts = [found[i] for i in ids]
        return [p[2] for p in parts], [p[1] for p in parts], any(p[0] & ALERT_BIT for p in parts)

    def _read_p2(self) -> tuple[list[int], list[int], bool]:
        """Sync read (Protocol 2.0 servos without fast sync read): one reply per servo."""
        start = self.family.reg("present_velocity").address
        ph = self._ph()
        port = self._port()
        last = COMM_RX_TIMEOUT
        for _ in range(self.bus.retries + 1):
            try:
                result = ph.syncReadTx(
                    port, start, _READ_LENGTH, list(self.ids), len(self.ids), False
                )
                if result != COMM_SUCCESS:
                    last = result
                    continue
                out = []
                for sid in self.ids:
                    data, result, err = ph.readRx(port, sid, _READ_LENGTH)
                    if result != COMM_SUCCESS:
                        break
                    out.append((err, bytes(data)))
                if len(out) == len(self.ids):
                    return self._decode([e for e, _ in out], [d for _, d in out])
                last = result
            except PortError as exc:
                raise BusError(str(exc), BusErrorKind.PORT_GONE) from exc
        raise self._comm_error(last, "sync read")

    def _decode(self, errors: list[int], data: list[bytes]) -> tuple[list[int], list[int], bool]:
        vel = [_signed(d[0:4], 4) for d in data]
        ticks = [_signed(d[4:8], 4) for d in data]
        return ticks, vel, any(e & ALERT_BIT for e in errors)

    def _read_p1(self) -> tuple[list[int], list[int], bool]:
        ph = self._ph()
        port = self._port()
        start = self.family.reg("present_position").address
        ticks, vel, alert = [], [], False
        for sid in self.ids:
            for attempt in range(self.bus.retries + 1):
                try:
                    data, result, err = ph.readTxRx(port, sid, start, 4)
                except PortError as exc:
                    raise BusError(str(exc), BusErrorKind.PORT_GONE, sid) from exc
                if result == COMM_SUCCESS:
                    break
                if attempt == self.bus.retries:
                    raise self._comm_error(result, f"read of id {sid}", sid)
            ticks.append(_signed(data[0:2], 2))
            vel.append(_p1_speed(_signed(data[2:4], 2)))
            alert = alert or bool(err & P1_HARDWARE_BITS)
        return ticks, vel, alert

    def _comm_error(self, result: int, what: str, servo_id: int | None = None) -> BusError:
        kind = {COMM_RX_TIMEOUT: BusErrorKind.TIMEOUT, COMM_RX_CORRUPT: BusErrorKind.CORRUPT}.get(
            result, BusErrorKind.TIMEOUT
        )
        desc = self._ph().getTxRxResult(result)
        return BusError(f"{what} on {self.bus.port} failed: {desc}", kind, servo_id)

    # -- commands ----------------------------------------------------------------------

    def command_position(
        self, positions_rad: FloatArray, max_velocity_rad_s: float | None = None
    ) -> CommandReport:
        """Saccade: goal positions (clamped to the limits) at up to ``max_velocity_rad_s``."""
        q = np.asarray(positions_rad, dtype=float).tolist()
        ok = all(map(math.isfinite, q))
        if not ok:
            q = [x if math.isfinite(x) else last for x, last in zip(q, self._last_q, strict=True)]
        goal, clamped = clamp_position_axes(q, self._lo, self._hi)
        if max_velocity_rad_s is None:
            speeds = self._vmax
        else:
            speeds = [min(vmax, abs(max_velocity_rad_s)) for vmax in self._vmax]
        sent = self._send(goal, speeds, clamped, ok=ok)
        return CommandReport(np.array(goal), tuple(clamped), sent)

    def command_velocity(self, velocities_rad_s: FloatArray) -> CommandReport:
        """Pursuit: move at the given joint velocities (clamped to limits)."""
        v = velocities_rad_s
        if type(v) is not np.ndarray or v.dtype is not _F64 or v.ndim != 1:
            v = np.asarray(v, dtype=float)
        vc, goal, clamped, bad = clamp_velocity_axes(
            v.tolist(),
            self._last_q,
            self._vmax,
            self._lo,
            self._hi,
            self.bus.pursuit_lead_s,
        )
        sent = self._send(goal, list(map(abs, vc)), clamped, ok=not bad)
        return _new_tuple(CommandReport, (np.array(vc), tuple(clamped), sent))

    def _send(
        self, goal_rad: Sequence[float], speed_rad_s: Sequence[float], clamped: list[bool], ok: bool
    ) -> bool:
        """One sync write of (speed, goal) per axis; whether it went out and ``ok``."""
        if True in clamped:
            self.clamp_count += 1
            log.debug(
                "command clamped on axes %s",
                [a.cfg.name for a, c in zip(self.axes, clamped, strict=True) if c],
            )
        packet = self._write_packet
        if packet is not None:
            # Protocol 2.0: (Profile Velocity, Goal Position) per axis into the prebuilt
            # packet, sent through the SDK's txRxPacket as its syncWriteTxOnly does.
            # _Axis.speed_units and to_ticks, inlined (the same operations).
            pack_into, ceil = _WRITE_DATA.pack_into, math.ceil
            for (off, abs_k, w, k, z, c, r), g, sp in zip(
                self._write_units, goal_rad, speed_rad_s, strict=True
            ):
                pv = max(1, ceil(abs_k * sp / w))
                pack_into(packet, off, pv, round(c + k * (g - z) / r) & 0xFFFFFFFF)
            port = self._port()
            if self._bus_clean:
                port.input_known_clean()  # after a whole reply; the write gets none
            try:
                result = self._ph().txRxPacket(port, packet)[1]
            except PortError as exc:
                self._bus_clean = False
                self.errors[BusErrorKind.PORT_GONE] += 1
                self._release_if_gone()
                raise BusError(str(exc), BusErrorKind.PORT_GONE) from exc
        else:
            start = self.family.reg("goal_position").address
            group = GroupSyncWrite(self._port(), self._ph(), start, 4)
            for ax, g, sp in zip(self.axes, goal_rad, speed_rad_s, strict=True):
                ms = min(1023, max(1, ax.speed_units(sp)))
                payload = ax.to_ticks(g).to_bytes(2, "little") + ms.to_bytes(2, "little")
                group.addParam(ax.cfg.id, list(payload))
            with self._port_errors():
                result = group.txPacket()
        if result != COMM_SUCCESS:
            self._bus_clean = False
            self.errors[BusErrorKind.TIMEOUT] += 1
            return False
        return ok

    def _hold(self, q: FloatArray) -> None:
        self._send(
            np.asarray(q, dtype=float).tolist(), [1e-9] * self.n_axes, [False] * self.n_axes, True
        )

    def stop(self) -> None:
        """Hold the present position (zero velocity) on every axis."""
        state = self.read_state()
        self._hold(state.positions_rad)

    def wait_stopped(self, timeout_s: float = 0.3, threshold_rad_s: float = 0.02) -> bool:
        """Read the head until every axis is below ``threshold_rad_s`` (True), or
        ``timeout_s`` passes (False): the confirmation that a stop took effect."""
        deadline = self.clock.now_s() + timeout_s
        while True:
            state = self.read_state()
            if state.fresh and float(np.max(np.abs(state.velocities_rad_s))) < threshold_rad_s:
                return True
            if self.clock.now_s() >= deadline:
                return False
            self.clock.sleep_until(self.clock.now_s() + 0.005)

    def torque(self, enabled: bool) -> None:
        """Torque on or off on every axis."""
        for sid in self.ids:
            self._write(sid, "torque_enable", 1 if enabled else 0)

    # -- faults ------------------------------------------------------------------------

    def faults(self) -> list[tuple[int, Fault]]:
        """Decoded latched hardware errors of every servo (one read per servo)."""
        out: list[tuple[int, Fault]] = []
        for sid in self.ids:
            if self.family.protocol == 2:
                bits, table = self._read(sid, "hardware_error_status"), HW_ERROR_BITS
            else:
                _, result, err = self._ph().ping(self._port(), sid)
                bits, table = (err if result == COMM_SUCCESS else 0), P1_ERROR_BITS
            for bit, name in table.items():
                if bits & (1 << bit) and name in Fault._value2member_map_:
                    out.append((sid, Fault(name)))
        return out

    def lost_ram(self, torque_expected: bool = True) -> list[int]:
        """Ids of servos that lost their RAM area (a power cycle): Torque Enable reads 0
        although torque is expected on, or (Protocol 2.0, watchdog configured) the Bus
        Watchdog reads 0. One or two reads per servo."""
        out: list[int] = []
        dog = self.family.bus_watchdog and self.bus.watchdog_ms > 0
        for sid in self.ids:
            torque_lost = torque_expected and self._read(sid, "torque_enable") == 0
            if torque_lost or (dog and self._read(sid, "bus_watchdog") == 0):
                out.append(sid)
        return out

    def input_voltages_v(self) -> dict[int, tuple[float, float, float]]:
        """Per servo id: (present input voltage, min limit, max limit), volts."""
        name = "present_input_voltage" if self.family.protocol == 2 else "present_voltage"
        out: dict[int, tuple[float, float, float]] = {}
        for sid in self.ids:
            out[sid] = (
                self._read(sid, name) / 10.0,
                self._read(sid, "min_voltage_limit") / 10.0,
                self._read(sid, "max_voltage_limit") / 10.0,
            )
        return out

    def watchdog_expired(self) -> list[int]:
        """Ids of servos whose Bus Watchdog has expired (they refuse goals until re-armed)."""
        if not (self.family.bus_watchdog and self.bus.watchdog_ms):
            return []
        return [sid for sid in self.ids if self._read(sid, "bus_watchdog") == -1]

    def rearm_watchdog(self) -> None:
        """Clear an expired Bus Watchdog and arm it again (holding position)."""
        self.arm()

    def reboot(self, servo_id: int, wait_s: float = 1.0) -> None:
        """Reboot one servo (clears a latched hardware error) and configure it again."""
        if servo_id not in self.ids:
            raise ValueError(f"servo id {servo_id} is not part of this head ({self.ids})")
        ph = self._ph()
        result, error = ph.reboot(self._port(), servo_id)
        if result != COMM_SUCCESS:
            raise self._comm_error(result, f"reboot of id {servo_id}", servo_id)
        deadline = self.clock.now_s() + wait_s
        while True:
            self.clock.sleep_until(self.clock.now_s() + 0.02)
            for other in self.ids:  # keep the other servos' watchdogs fed meanwhile
                if other != servo_id:
                    ph.ping(self._port(), other)
            _, result, _ = ph.ping(self._port(), servo_id)
            if result == COMM_SUCCESS:
                break
            if self.clock.now_s() > deadline:
                raise BusError(
                    f"servo id {servo_id} did not come back after reboot",
                    BusErrorKind.TIMEOUT,
                    servo_id,
                )
        self.configure([servo_id])  # the other axes keep their torque and their goals

    def close(self, torque_off: bool = False) -> None:
        """Stop (or release) the servos and close the port (idempotent)."""
        if self.port is None:
            return
        try:
            if torque_off:
                self.torque(False)
            else:
                self.stop()
        except (BusError, HeadConfigError) as exc:
            log.warning("could not stop the head cleanly: %s", exc)
        finally:
            try:
                self.port.closePort()
            except Exception as exc:  # noqa: BLE001 - closing must not raise
                log.debug("closing %s: %s", self.bus.port, exc)
            self.port = None
