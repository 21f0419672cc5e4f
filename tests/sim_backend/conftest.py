"""Shared helpers of the tests that drive the emulator with the unmodified dynamixel-sdk."""

from __future__ import annotations

import bisect
import threading
import time
from dataclasses import dataclass
from typing import Any

import dynamixel_sdk as sdk
import serial

from foveate.sim_backend.bus import Bus
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.wire_faults import Reply

#: Floor of the SDK's packet timeout. Its own (2 x 16 ms latency timer + 2 ms) is too
#: tight for a machine shared with other jobs; a lost reply still costs tens of ms.
PACKET_TIMEOUT_MS = 80.0


class SlackPortHandler(sdk.PortHandler):
    """The SDK's PortHandler with a packet timeout of at least PACKET_TIMEOUT_MS."""

    packet_timeout: float

    def setPacketTimeout(self, packet_length: int) -> None:
        super().setPacketTimeout(packet_length)
        self.packet_timeout = max(self.packet_timeout, PACKET_TIMEOUT_MS)


class InProcessPortHandler(SlackPortHandler):
    """The same, opening a pyserial URL (``foveate-sim://NAME``) instead of a device."""

    is_open: bool

    def setupPort(self, cflag_baud: int) -> bool:
        if self.is_open:
            self.closePort()
        self.ser = serial.serial_for_url(self.port_name, baudrate=self.baudrate, timeout=0)
        self.is_open = True
        self.ser.reset_input_buffer()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True


@dataclass
class Rig:
    clock: SimClock
    bus: Bus
    port: Any
    ph: Any

    def s(self, sid: int) -> Any:
        """The emulated servo with id ``sid``."""
        return self.bus.servo(sid)


# A simulated-clock rig over a pty: the servos run on a SimClock, but the emulator answers
# on its own thread, in real time, and the SDK declares a reply lost by the wall clock. On a
# loaded host that thread can be off the CPU for longer than the packet timeout, and a reply
# the emulator did send would count as lost. With a ReplyLedger of the exchange, the port's
# timeout only runs out once the emulator has taken in every request byte and the client has
# read every reply the emulator produced in time; a reply that is never sent (a dropped or
# offline servo, another id, a status return level of 0) still costs the ordinary timeout.

#: How long a port waits for a reply the emulator owes before it gives up all the same
#: (the emulator's thread stuck), ms.
OWED_REPLY_WAIT_MS = 10_000.0


class ReplyLedger:
    """The bus as the pty transport sees it (``feed``, on the transport's thread), counting
    the request bytes the client sent and the emulator took in, and the replies the
    emulator produced that the client has not read yet: bytes left and when each is due
    (monotonic time; a reply's ``delay_s`` counts from the one before it in the same feed,
    as :class:`PtyBus` adds them up), in the order the transport writes them (by due time)."""

    def __init__(self, bus: Bus) -> None:
        self._bus = bus
        self._lock = threading.Lock()
        self._sent = 0
        self._fed = 0
        self._seq = 0
        self._unread: list[list[float]] = []  # [due_s, seq, bytes left], sorted

    def feed(self, data: bytes) -> list[Reply]:
        t = time.monotonic()
        replies = self._bus.feed(data)
        with self._lock:
            self._fed += len(data)
            for r in replies:
                t += r.delay_s
                if r.data:
                    bisect.insort(self._unread, [t, self._seq, len(r.data)])
                    self._seq += 1
        return replies

    def sent(self, n: int) -> None:
        with self._lock:
            self._sent += n

    def read(self, n: int) -> None:
        with self._lock:
            while n > 0 and self._unread:
                first = self._unread[0]
                take = min(n, int(first[2]))
                n -= take
                first[2] -= take
                if not first[2]:
                    self._unread.pop(0)

    def owes(self, by_s: float) -> bool:
        """A request not taken in yet, or a reply due by ``by_s`` (monotonic) not read yet."""
        with self._lock:
            return self._fed < self._sent or any(due <= by_s for due, _, _ in self._unread)


class LedgerPortHandler(SlackPortHandler):
    """The tests' port handler whose packet timeout runs out only when ``ledger`` says the
    emulator owes nothing (or after OWED_REPLY_WAIT_MS all the same)."""

    def __init__(self, port_name: str, ledger: ReplyLedger) -> None:
        super().__init__(port_name)
        self.ledger = ledger

    def writePort(self, packet: list[int] | bytes) -> int:
        n = int(super().writePort(packet))
        self.ledger.sent(n)
        return n

    def readPort(self, length: int) -> bytes:
        data = bytes(super().readPort(length))
        if data:
            self.ledger.read(len(data))
        return data

    def clearPort(self) -> None:
        # what has arrived is read and dropped (counted), as reset_input_buffer drops it
        waiting = self.ser.in_waiting
        if waiting:
            self.ledger.read(len(self.ser.read(waiting)))

    def isPacketTimeout(self) -> bool:
        waited_ms = self.getTimeSinceStart()
        if waited_ms <= self.packet_timeout:
            return False  # the SDK's own test, first: the ledger only once that has run out
        # owed: due before this packet's own timeout ran out (the packet's start, monotonic)
        by_s = time.monotonic() + (self.packet_timeout - waited_ms) / 1000.0
        if waited_ms < OWED_REPLY_WAIT_MS and self.ledger.owes(by_s):
            return False
        return bool(super().isPacketTimeout())
