"""The emulated Dynamixel bus: instruction dispatch across servos, timing, wire faults.

A :class:`Bus` holds several :class:`~foveate.sim_backend.servo.EmulatedServo` (mixed
models, one protocol per bus) sharing one :class:`~foveate.sim_backend.clock.Clock`. Bytes
from the host go into :meth:`Bus.feed`, which frames them with the protocol's stream
parser and returns the status packets the servos' firmware would put on the wire, each
as a :class:`~foveate.sim_backend.wire_faults.Reply` with the delay after which it is
delivered. The wire faults of :attr:`Bus.faults` are applied on the way out.

Behaviour follows the ROBOTIS e-manual (Protocol 2.0 and 1.0 pages):

* a unicast instruction is answered by the addressed servo according to its Status
  Return Level (0: PING only, 1: PING and READ, 2: all); a broadcast instruction is never
  answered, except PING (every servo, in ID order) and the sync / bulk reads;
* SYNC_READ / BULK_READ answer with one status packet per ID in request order; each
  servo waits for its predecessor's packet, so a missing (or off-bus, or silent) ID
  silences all later IDs; FAST_SYNC_READ / FAST_BULK_READ answer with one packet from
  ID 0xFE made of per-servo segments, cut short at a missing servo;
* errors: a refused instruction gets a status packet with the firmware's error
  (Protocol 2.0 error number with the Alert bit 0x80 while a hardware error is latched;
  Protocol 1.0 error bitfield), a CRC / checksum-corrupt packet addressed to a servo gets
  a CRC error, an unknown instruction an Instruction error, a malformed parameter block
  a Data Length error (Protocol 1.0: Instruction / Range bits).

The optional wire-time model (:class:`WireTiming`) delays each reply by the bus's
transmission times at the configured baud rate, the servo's Return Delay Time and a USB
latency; :func:`transaction_time_s` computes the same limit for a whole transaction.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from types import ModuleType

from foveate.control.errors import FoveateError
from foveate.drivers import control_tables as ct
from foveate.drivers.control_tables import ALERT_BIT, BROADCAST_ID, ErrorNumber, MessageKeyError
from foveate.drivers.interfaces import Clock
from foveate.sim_backend import protocol1 as p1
from foveate.sim_backend import protocol2 as p2
from foveate.sim_backend.firmware_errors import ServoError, protocol1_error_bit
from foveate.sim_backend.framing import Corrupt, Instruction, PacketFormatError
from foveate.sim_backend.instructions import READ_CLASS, Opcode
from foveate.sim_backend.payload import Payload
from foveate.sim_backend.plant import Dynamics
from foveate.sim_backend.servo import EmulatedServo
from foveate.sim_backend.wire_faults import Reply, WireFaults

logger = logging.getLogger(__name__)

__all__ = [
    "MAX_ID",
    "Bus",
    "BusSetupError",
    "Reply",
    "UnknownServoError",
    "WireTiming",
    "byte_time_s",
    "transaction_time_s",
]

MAX_ID = 252


class _Op:
    """The instruction codes the dispatch compares, as plain ints (comparing an int with an
    ``IntEnum`` member costs three times as much, and the dispatch does it per packet)."""

    PING = int(Opcode.PING)
    READ = int(Opcode.READ)
    WRITE = int(Opcode.WRITE)
    REG_WRITE = int(Opcode.REG_WRITE)
    ACTION = int(Opcode.ACTION)
    FACTORY_RESET = int(Opcode.FACTORY_RESET)
    REBOOT = int(Opcode.REBOOT)
    CLEAR = int(Opcode.CLEAR)
    SYNC_READ = int(Opcode.SYNC_READ)
    FAST_SYNC_READ = int(Opcode.FAST_SYNC_READ)
    BULK_READ = int(Opcode.BULK_READ)
    FAST_BULK_READ = int(Opcode.FAST_BULK_READ)
    SYNC_WRITE = int(Opcode.SYNC_WRITE)
    BULK_WRITE = int(Opcode.BULK_WRITE)


_READ_CLASS = frozenset(int(op) for op in READ_CLASS)


class BusSetupError(FoveateError, ValueError):
    """A servo cannot be put on this bus (protocol mismatch, duplicate or invalid id)."""


class UnknownServoError(MessageKeyError):
    """No servo with that id on the bus."""


# --------------------------------------------------------------------------- timing


def byte_time_s(baud: int) -> float:
    """Time to send one byte: 10 bits (start, 8 data, stop) at ``baud``."""
    if baud <= 0:
        raise ValueError(f"baud rate must be positive, got {baud}")
    return 10.0 / baud


def transaction_time_s(
    request_len: int,
    reply_lens: Sequence[int],
    baud: int,
    *,
    return_delay_s: float | Sequence[float] = 0.0,
    usb_latency_s: float = 0.0,
) -> float:
    """Wire-time limit of one transaction.

    ``(request_len + sum(reply_lens)) * 10 / baud``, plus each replying servo's Return
    Delay Time (one value for all, or one per reply) and the USB latency.
    """
    rdts = (
        [float(return_delay_s)] * len(reply_lens)
        if isinstance(return_delay_s, int | float)
        else [float(x) for x in return_delay_s]
    )
    if len(rdts) != len(reply_lens):
        raise ValueError(f"{len(rdts)} return delays given for {len(reply_lens)} replies")
    bytes_total = request_len + sum(reply_lens)
    return bytes_total * byte_time_s(baud) + sum(rdts) + (usb_latency_s if reply_lens else 0.0)


@dataclass(frozen=True)
class WireTiming:
    """The wire-time model: off by default (replies are due at once).

    When ``enabled``, a request occupies the bus for its transmission time (10 bits per
    byte at ``baud``) from when it arrives or, if the bus is still busy with the previous
    request and its replies, from when the bus is free; each reply follows after its
    servo's Return Delay Time and takes its own transmission time; the host receives it
    ``usb_latency_s`` after its last byte.
    """

    enabled: bool = False
    baud: int = 1_000_000
    usb_latency_s: float = 0.0

    def __post_init__(self) -> None:
        byte_time_s(self.baud)
        if self.usb_latency_s < 0.0:
            raise ValueError(f"usb_latency_s must be >= 0, got {self.usb_latency_s}")


@dataclass
class _Out:
    """A status packet before timing and faults."""

    data: bytes
    source_id: int | None
    return_delay_s: float
    servo_ids: tuple[int, ...]


#: A unicast instruction handler: (servo, instruction, parameters) -> its status, if any.
_Unicast = Callable[[EmulatedServo, int, bytes], _Out | None]


# --------------------------------------------------------------------------- the bus


class Bus:
    """An emulated Dynamixel bus; see the module documentation.

    ``protocol``: 1 or 2 (every servo must speak it). ``timing``: the wire-time model
    (off by default). ``faults``: wire faults (a fresh, empty set by default).
    ``wire_clock``: the real time the wire-time model tracks bus occupancy with (the
    transports schedule replies on :func:`time.monotonic`; the servos' physics uses
    ``clock``). All public methods are thread-safe (one re-entrant :attr:`lock`).
    """

    def __init__(
        self,
        protocol: int,
        clock: Clock,
        *,
        timing: WireTiming | None = None,
        faults: WireFaults | None = None,
        wire_clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if protocol not in (1, 2):
            raise BusSetupError(f"protocol must be 1 or 2, got {protocol}")
        self.protocol = protocol
        self.clock = clock
        self.timing = timing or WireTiming()
        self.faults = faults if faults is not None else WireFaults()
        self.lock = threading.RLock()
        self._servos: list[EmulatedServo] = []
        self._codec: ModuleType = p2 if protocol == 2 else p1
        self._parser = self._codec.Parser()
        self.packets_in = 0
        self.replies_out = 0
        self._wire_clock = wire_clock
        self._wire_free_s = -math.inf  # wire time at which the bus is next idle
        self._sync_read_reqs: dict[bytes, tuple[tuple[int, int, int], ...]] = {}

    # -- servos --------------------------------------------------------------

    def add_servo(self, servo: EmulatedServo) -> EmulatedServo:
        """Put ``servo`` on the bus (its protocol must match; its id must be free)."""
        with self.lock:
            if servo.protocol != self.protocol:
                raise BusSetupError(
                    f"servo id {servo.id} ({servo.model.name}) speaks protocol "
                    f"{servo.protocol}, the bus protocol {self.protocol}"
                )
            if self.get(servo.id) is not None:
                raise BusSetupError(f"servo id {servo.id} is already on the bus")
            self._servos.append(servo)
            return servo

    def add(
        self,
        model: str | ct.ModelSpec,
        servo_id: int,
        *,
        seed: int = 0,
        dynamics: Dynamics = Dynamics.PHYSICAL,
        payload: Payload | None = None,
    ) -> EmulatedServo:
        """Create an :class:`EmulatedServo` of ``model`` with ``servo_id`` and add it.

        ``dynamics`` and ``payload`` choose its plant (see :class:`EmulatedServo`).
        """
        spec = ct.get_model(model) if isinstance(model, str) else model
        if not 0 <= servo_id <= MAX_ID:
            raise BusSetupError(f"servo id {servo_id} not in 0..{MAX_ID}")
        if spec.protocol != self.protocol:
            raise BusSetupError(
                f"model {spec.name} speaks protocol {spec.protocol}, "
                f"the bus protocol {self.protocol} (servo id {servo_id})"
            )
        return self.add_servo(
            EmulatedServo(spec, servo_id, self.clock, seed=seed, dynamics=dynamics, payload=payload)
        )

    def remove_servo(self, servo_id: int) -> EmulatedServo:
        """Take the servo with ``servo_id`` off the bus and return it."""
        with self.lock:
            servo = self.servo(servo_id)
            self._servos.remove(servo)
            return servo

    def get(self, servo_id: int) -> EmulatedServo | None:
        """The servo whose ID register is ``servo_id``, or None."""
        with self.lock:
            for s in self._servos:
                if s.id == servo_id:
                    return s
            return None

    def servo(self, servo_id: int) -> EmulatedServo:
        """The servo with ``servo_id``; :class:`UnknownServoError` listing the ids."""
        s = self.get(servo_id)
        if s is None:
            raise UnknownServoError(f"no servo id {servo_id} on the bus; ids: {self.ids}")
        return s

    @property
    def servos(self) -> list[EmulatedServo]:
        """The servos, by ascending id."""
        with self.lock:
            return sorted(self._servos, key=lambda s: s.id)

    @property
    def ids(self) -> list[int]:
        """The servo ids, ascending."""
        return [s.id for s in self.servos]

    # -- byte stream ---------------------------------------------------------

    def feed(self, data: bytes) -> list[Reply]:
        """Consume bytes from the host (any chunking); return the timed replies."""
        with self.lock:
            replies: list[Reply] = []
            now_s = self._wire_clock() if self.timing.enabled else 0.0
            # [delivery time of the previous reply (or the request's arrival),
            #  time of lost replies not yet handed on to the next reply]
            cursor = [now_s, 0.0]
            for pkt in self._parser.feed(bytes(data)):
                self.packets_in += 1
                outs, request_len = self._dispatch(pkt)
                replies.extend(self._finish(outs, request_len, now_s, cursor))
            self.replies_out += len(replies)
            return replies

    def handle(self, request: bytes) -> list[Reply]:
        """Same as :meth:`feed` for one complete instruction packet."""
        return self.feed(request)

    def reset_parser(self) -> None:
        """Drop partial packet bytes (as after a line break)."""
        with self.lock:
            self._parser = self._codec.Parser()

    # -- timing and faults -----------------------------------------------------

    def _finish(
        self, outs: list[_Out], request_len: int, now_s: float, cursor: list[float]
    ) -> list[Reply]:
        """Time the status packets of one request and pass them through the wire faults.

        With the wire-time model, the request starts when it arrived or when the bus is
        free (after the previous request and replies), takes ``request_len`` byte times,
        and each reply follows its servo's Return Delay Time and takes its own byte times;
        the host gets each reply ``usb_latency_s`` after its last byte. ``delay_s`` of a
        reply is its delivery time minus the previous delivery (``cursor``).
        """
        timing = self.timing
        result: list[Reply] = []
        if timing.enabled:
            bt = byte_time_s(timing.baud)
            t = max(now_s, self._wire_free_s) + request_len * bt
            deliveries = []
            for out in outs:
                t += out.return_delay_s + len(out.data) * bt
                deliveries.append(t + timing.usb_latency_s)
            self._wire_free_s = t
        else:
            deliveries = [cursor[0]] * len(outs)
        for out, delivery in zip(outs, deliveries, strict=True):
            delay = max(0.0, delivery - cursor[0]) + cursor[1]
            cursor[0] = max(cursor[0], delivery)
            reply = Reply(out.data, delay, out.source_id)
            passed = self.faults.apply(reply, out.servo_ids or (out.source_id,))
            # a lost reply's time still passes on the wire before the next one
            cursor[1] = delay if not passed else 0.0
            result.extend(passed)
        return result

    def _present(self, servo_ids: Iterable[int]) -> list[EmulatedServo]:
        """Servos with these ids that are on the bus now (not taken off by a fault)."""
        found = []
        for sid in servo_ids:
            s = self._reachable(sid)
            if s is not None:
                found.append(s)
        return found

    def _reachable(self, servo_id: int) -> EmulatedServo | None:
        s = self.get(servo_id)
        if s is None or self.faults.is_offline(servo_id):
            return None
        if self.clock.now_s() < getattr(s, "busy_until_s", 0.0):
            return None  # rebooting: deaf and silent
        return s

    @staticmethod
    def _note(servo: EmulatedServo) -> None:
        note = getattr(servo, "note_packet", None)
        if note is not None:
            note()

    @staticmethod
    def _answers(servo: EmulatedServo, instruction: int) -> bool:
        level = servo.status_return_level
        if instruction == _Op.PING:
            return True
        if instruction in _READ_CLASS:
            return level >= 1
        return level >= 2

    # -- dispatch --------------------------------------------------------------

    def _dispatch(self, pkt: object) -> tuple[list[_Out], int]:
        request_len = 10 if self.protocol == 2 else 6
        if isinstance(pkt, Corrupt):
            return self._corrupt(pkt.id, pkt.instruction), request_len
        if not isinstance(pkt, Instruction):
            return [], request_len  # another device's status packet: ignore
        sid, inst, params = pkt.id, pkt.instruction, bytes(pkt.params)
        if self.timing.enabled:
            request_len = self._codec.instruction_length(inst, params)
        if self.protocol == 2:
            return self._dispatch2(sid, inst, params), request_len
        return self._dispatch1(sid, inst, params), request_len

    def _corrupt(self, sid: int | None, inst: int | None) -> list[_Out]:
        """A packet whose CRC / checksum fails: an error status if addressed to a servo."""
        if sid is None or sid == BROADCAST_ID:
            return []
        servo = self._reachable(sid)
        if servo is None:
            return []
        self._note(servo)
        if inst is not None and not self._answers(servo, inst):
            return []
        logger.debug("corrupt packet for servo %d: CRC/checksum error status", sid)
        return [self._error_out(servo, ErrorNumber.CRC)]

    # -- status encoding ------------------------------------------------------

    def _status(
        self, servo: EmulatedServo, error: int, params: bytes = b"", reply_id: int | None = None
    ) -> _Out:
        sid = servo.id if reply_id is None else reply_id
        if self.protocol == 2:
            if servo.alert:
                error |= ALERT_BIT
            data = p2.encode_status(sid, error, params)
        else:
            error |= servo.protocol1_error_bits()
            data = p1.encode_status(sid, error, params)
        return _Out(bytes(data), sid, servo.return_delay_s, (sid,))

    def _error_code(self, kind: ErrorNumber) -> int:
        return kind.value if self.protocol == 2 else protocol1_error_bit(kind)

    def _error_out(self, servo: EmulatedServo, kind: ErrorNumber) -> _Out:
        return self._status(servo, self._error_code(kind))

    def _run(
        self, servo: EmulatedServo, inst: int, action: Callable[[], bytes | None]
    ) -> _Out | None:
        """Run ``action`` on ``servo``; its status packet if the servo answers ``inst``.

        The status carries the id the instruction was addressed to, also when the
        instruction changed the ID register *(model)*.
        """
        reply_id = servo.id
        try:
            params = action() or b""
            error = 0
        except ServoError as exc:
            params = b""
            error = self._error_code(exc.kind)
            logger.debug("servo %d refused instruction 0x%02X: %s", servo.id, inst, exc)
        if not self._answers(servo, inst):
            return None
        return self._status(servo, error, params, reply_id)

    # -- Protocol 2.0 ---------------------------------------------------------

    def _unicast(self, sid: int, inst: int, params: bytes, handler: _Unicast) -> list[_Out]:
        """Hand an instruction for one id to ``handler`` if that servo hears it."""
        servo = self._reachable(sid)
        if servo is None:
            return []
        self._note(servo)
        out = handler(servo, inst, params)
        return [] if out is None else [out]

    def _to_all(self, inst: int, params: bytes, handler: _Unicast) -> list[_Out]:
        """A broadcast instruction every servo on the bus executes; nobody answers."""
        for servo in self._present(self.ids):
            self._note(servo)
            handler(servo, inst, params)
        return []

    def _dispatch2(self, sid: int, inst: int, params: bytes) -> list[_Out]:
        if sid == BROADCAST_ID:
            return self._broadcast2(inst, params)
        return self._unicast(sid, inst, params, self._unicast2)

    def _unicast2(self, servo: EmulatedServo, inst: int, params: bytes) -> _Out | None:
        def length_error() -> bytes:
            raise ServoError(ErrorNumber.DATA_LENGTH, f"bad parameter length {len(params)}")

        if inst == _Op.PING:
            if params:
                return self._run(servo, inst, length_error)
            return self._run(servo, inst, lambda: _ping_params(servo))
        if inst in (_Op.READ, _Op.WRITE, _Op.REG_WRITE):
            return self._read_write(servo, inst, params, length_error)
        if inst == _Op.ACTION:
            if params:
                return self._run(servo, inst, length_error)
            return self._run(servo, inst, servo.action)
        if inst == _Op.FACTORY_RESET:
            if len(params) != 1:
                return self._run(servo, inst, length_error)
            return self._deferred(servo, inst, lambda: servo.factory_reset(params[0]))
        if inst == _Op.REBOOT:
            if params:
                return self._run(servo, inst, length_error)
            return self._deferred(servo, inst, servo.reboot)
        if inst == _Op.CLEAR:
            return self._run(servo, inst, lambda: servo.clear(params))
        # an unknown instruction, or a broadcast-only one (sync / bulk) sent to one id:
        # the firmware rejects it
        return self._error_or_none(servo, inst, ErrorNumber.INSTRUCTION)

    def _read_write(
        self, servo: EmulatedServo, inst: int, params: bytes, malformed: Callable[[], bytes]
    ) -> _Out | None:
        """READ / WRITE / REG_WRITE, the parameters decoded by the bus protocol's codec."""
        try:
            if inst == _Op.READ:
                addr, length = self._codec.parse_read(params)
                return self._run(servo, inst, lambda: bytes(servo.read(addr, length)))
            addr, data = self._codec.parse_write(params)
        except PacketFormatError:
            return self._run(servo, inst, malformed)
        if inst == _Op.WRITE:
            return self._run(servo, inst, lambda: servo.write(addr, data))
        return self._run(servo, inst, lambda: servo.reg_write(addr, data))

    def _error_or_none(self, servo: EmulatedServo, inst: int, kind: ErrorNumber) -> _Out | None:
        def fail() -> bytes:
            raise ServoError(kind, f"instruction 0x{inst:02X}")

        return self._run(servo, inst, fail)

    def _deferred(self, servo: EmulatedServo, inst: int, action: Callable[[], None]) -> _Out | None:
        """Answer first (with the current id / settings), then act (reset, reboot)."""
        answers = self._answers(servo, inst)
        out = self._status(servo, 0) if answers else None
        try:
            action()
        except ServoError as exc:
            return self._status(servo, self._error_code(exc.kind)) if answers else None
        return out

    def _broadcast2(self, inst: int, params: bytes) -> list[_Out]:
        if inst == _Op.PING:
            outs = []
            for servo in self._present(self.ids):
                self._note(servo)
                out = self._status(servo, 0, _ping_params(servo))
                outs.append(out)
            return outs
        if inst in (_Op.SYNC_READ, _Op.FAST_SYNC_READ):
            return self._sync_read2(params, fast=inst == _Op.FAST_SYNC_READ)
        if inst in (_Op.BULK_READ, _Op.FAST_BULK_READ):
            return self._bulk_read2(params, fast=inst == _Op.FAST_BULK_READ)
        if inst == _Op.SYNC_WRITE:
            self._sync_write(params)
            return []
        if inst == _Op.BULK_WRITE:
            self._bulk_write2(params)
            return []
        # WRITE / REG_WRITE / ACTION / REBOOT / CLEAR / FACTORY_RESET to everyone, no answer
        if inst == _Op.FACTORY_RESET and params[:1] == b"\xff":
            return []  # the e-manual: not executed when broadcast with option 0xFF
        return self._to_all(inst, params, self._unicast2)

    def _sync_read2(self, params: bytes, *, fast: bool) -> list[_Out]:
        reqs = self._sync_read_reqs.get(params)
        if reqs is None:  # a host repeats its sync reads: their requests are kept by bytes
            try:
                addr, length, ids = p2.parse_sync_read(params)
            except PacketFormatError:
                return []
            reqs = tuple((sid, addr, length) for sid in ids)
            if len(self._sync_read_reqs) >= 16:
                self._sync_read_reqs.clear()
            self._sync_read_reqs[params] = reqs
        return self._chained_reads(reqs, fast=fast)

    def _bulk_read2(self, params: bytes, *, fast: bool) -> list[_Out]:
        try:
            reqs = p2.parse_bulk_read(params)
        except PacketFormatError:
            return []
        return self._chained_reads(reqs, fast=fast)

    def _chained_reads(self, reqs: Sequence[tuple[int, int, int]], *, fast: bool) -> list[_Out]:
        """One status packet per request in order, stopping at the first silent servo."""
        outs: list[_Out] = []
        segments: list[tuple[int, int, bytes]] = []
        rdts: list[float] = []
        broken = False
        for sid, addr, length in reqs:
            servo = None if broken else self._reachable(sid)
            if servo is None:
                broken = True
                if fast:
                    segments.append((0, sid, bytes(length)))
                continue
            inst = _Op.FAST_SYNC_READ if fast else _Op.SYNC_READ
            if (fast and not servo.model.supports_fast_sync_read) or not self._answers(servo, inst):
                self._note(servo)
                broken = True
                if fast:
                    segments.append((0, sid, bytes(length)))
                continue
            # the packet restarts the watchdog, and the servo reads, at one instant
            read, refused, alert, return_delay_s = servo.packet_read(addr, length)
            if read is None:
                data = bytes(length) if fast else b""
                error = self._error_code(refused) if refused is not None else 0
            else:
                data, error = read, 0
            if self.protocol == 2 and alert:
                error |= ALERT_BIT
            if fast:
                segments.append((error, sid, data))
                rdts.append(return_delay_s)
            else:
                packet = bytes(p2.encode_status(sid, error, data))
                outs.append(_Out(packet, sid, return_delay_s, (sid,)))
        if not fast:
            return outs
        answered = len(rdts)
        if answered == 0:
            return []
        full = p2.encode_fast_read_status(segments)
        if answered < len(segments):
            cut = len(p2.encode_fast_read_status(segments[:answered]))
            full = full[:cut]
        ids = tuple([seg[1] for seg in segments[:answered]])
        return [_Out(full, BROADCAST_ID, sum(rdts), ids)]

    def _sync_write(self, params: bytes) -> None:
        try:
            addr, _length, items = self._codec.parse_sync_write(params)
        except PacketFormatError:
            logger.debug("sync write with a bad parameter length ignored")
            return
        for sid, data in items:
            self._write_quietly(sid, addr, data, "sync write")

    def _bulk_write2(self, params: bytes) -> None:
        i = 0
        while i + 5 <= len(params):
            sid, addr, length = params[i], _u16(params, i + 1), _u16(params, i + 3)
            data = params[i + 5 : i + 5 + length]
            i += 5 + length
            if len(data) != length:
                logger.debug("bulk write truncated for servo %d", sid)
                return
            self._write_quietly(sid, addr, data, "bulk write")

    def _write_quietly(self, sid: int, addr: int, data: bytes, what: str) -> None:
        """One servo's part of a sync / bulk write: executed if it hears it, never answered."""
        servo = self._reachable(sid)
        if servo is None:
            return
        try:
            servo.packet_write(addr, data)  # restarts the watchdog and writes, at one instant
        except ServoError as exc:
            logger.debug("%s to servo %d refused: %s", what, sid, exc)

    # -- Protocol 1.0 ---------------------------------------------------------

    def _dispatch1(self, sid: int, inst: int, params: bytes) -> list[_Out]:
        if sid == BROADCAST_ID:
            if inst == _Op.SYNC_WRITE:
                self._sync_write(params)
            elif inst == _Op.BULK_READ:
                return self._bulk_read1(params)
            elif inst in (_Op.WRITE, _Op.REG_WRITE, _Op.ACTION, _Op.FACTORY_RESET):
                return self._to_all(inst, params, self._unicast1)
            # broadcast PING is not answered in Protocol 1.0
            return []
        return self._unicast(sid, inst, params, self._unicast1)

    def _unicast1(self, servo: EmulatedServo, inst: int, params: bytes) -> _Out | None:
        def instruction_error() -> bytes:
            raise ServoError(ErrorNumber.INSTRUCTION, f"instruction 0x{inst:02X}")

        if inst == _Op.PING:
            return self._run(servo, inst, lambda: b"")
        if inst in (_Op.READ, _Op.WRITE, _Op.REG_WRITE):
            return self._read_write(servo, inst, params, instruction_error)
        if inst == _Op.ACTION:
            return self._run(servo, inst, servo.action)
        if inst == _Op.FACTORY_RESET:
            return self._deferred(servo, inst, lambda: servo.factory_reset(0xFF))
        return self._run(servo, inst, instruction_error)

    def _bulk_read1(self, params: bytes) -> list[_Out]:
        try:
            reqs = p1.parse_bulk_read(params)
        except PacketFormatError:
            return []
        outs: list[_Out] = []
        for sid, addr, length in reqs:
            servo = self._reachable(sid)
            if servo is None or not servo.model.name.startswith("MX"):
                break  # absent, off the bus, or an AX (no BULK_READ): later ids stay silent
            self._note(servo)
            if not self._answers(servo, _Op.BULK_READ):
                break
            out = self._run(servo, _Op.BULK_READ, functools.partial(servo.read, addr, length))
            if out is None:
                break
            outs.append(out)
        return outs


def _u16(buf: bytes, offset: int) -> int:
    return buf[offset] | (buf[offset + 1] << 8)


def _ping_params(servo: EmulatedServo) -> bytes:
    model_number, firmware = servo.ping()
    return bytes([model_number & 0xFF, (model_number >> 8) & 0xFF, firmware & 0xFF])
