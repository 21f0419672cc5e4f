"""A ``dynamixel_sdk.PortHandler`` that does not burn a core while it waits.

The stock handler opens the port with ``timeout=0`` and the SDK's receive loop calls
``readPort`` until the packet timeout expires, so every wait for a reply spins a CPU at
100 %. It also measures its timeouts on the wall clock (``time.time``, which jumps with
NTP) and assumes a 16 ms USB latency timer in every timeout.

:class:`PortHandler` keeps the SDK's packet handling untouched and changes only the three
extension points: ``setupPort`` opens any pyserial URL (a device path, the emulator's pty,
``socket://host:port``, ``foveate-sim://NAME``); ``readPort`` blocks in pyserial (which
waits in ``select``) until at least one byte arrives or the packet deadline passes; and the
clock is ``time.monotonic`` with a configurable latency allowance.

On a local serial device or pty (a pyserial ``Serial`` with a file descriptor) the three
calls of every transaction go straight to the descriptor: ``clearPort`` is one
``tcflush``, ``writePort`` one ``write`` and ``readPort`` one non-blocking ``read``, with a
``select`` only while nothing has arrived yet. Right after a write the reply cannot be
there yet, so the first read of a transaction waits in ``select`` at once (no read that
would find nothing); and a read takes every byte that has arrived, keeping what the SDK
did not ask for yet for its next ``readPort`` (the SDK asks for a reply's header first,
then for its rest), as a driver's buffer would. ``clearPort`` discards that buffer with
the descriptor's input. pyserial's own ``read`` with a timeout
reconfigures the terminal (``tcgetattr`` + ``tcsetattr``) whenever the timeout changes and
adds a ``select`` and an ``ioctl`` around every read; the bytes and the failures are the
same either way (a vanished device is a :class:`PortError`). Other URLs (``socket://``,
``foveate-sim://``) go through pyserial.

:func:`packet_handler` is the SDK's ``PacketHandler`` with, on Protocol 2.0, four of its
methods computed faster and returning the same values: ``updateCRC`` (the SDK rebuilds
its 256-entry table on every call and indexes byte by byte in Python; here the CRC is
``fastcrc``'s CRC-16/UMTS, the same polynomial 0x8005 with no reflection, in compiled
code); ``addStuffing`` (the SDK copies every
packet through a fresh 1,024-entry list; here a packet with no 0xFD byte after its header,
which needs no stuffing, is handed back as it is, and any other goes through the SDK's
own); and ``txPacket`` and ``rxPacket``, the SDK's own steps in the same order (the same
port calls with the same arguments, the same checks and results) without its per-byte
function calls, the reply gathered in a ``bytearray`` and its header found with ``find``.
The SDK's packet format and its classes are kept; the tests compare every result and
every port call with the SDK's methods.
"""

from __future__ import annotations

import errno
import logging
import os
import re
import select
import socket
import termios
import time
from pathlib import Path
from typing import Any

import serial
from dynamixel_sdk import PacketHandler as _SdkPacketHandler
from dynamixel_sdk import PortHandler as _SdkPortHandler
from dynamixel_sdk.protocol2_packet_handler import (
    PKT_HEADER0,
    PKT_HEADER1,
    PKT_HEADER2,
    PKT_ID,
    PKT_INSTRUCTION,
    PKT_LENGTH_H,
    PKT_LENGTH_L,
    PKT_RESERVED,
    RXPACKET_MAX_LEN,
    TXPACKET_MAX_LEN,
    Protocol2PacketHandler,
)
from dynamixel_sdk.robotis_def import (
    BROADCAST_ID,
    COMM_PORT_BUSY,
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    COMM_TX_ERROR,
    COMM_TX_FAIL,
    MAX_ID,
)
from fastcrc.crc16 import umts as _crc16_umts

from foveate.control.errors import FoveateError

log = logging.getLogger(__name__)

#: Margin added to every packet timeout, ms (the SDK uses 2 ms).
DEFAULT_MARGIN_MS = 2.0

#: Bytes asked of the descriptor per read (more than any status packet the head reads).
_READ_CHUNK = 4096


class PortError(FoveateError, ConnectionError):
    """The serial port could not be opened or went away."""


class PortHandler(_SdkPortHandler):
    """SDK port handler with blocking reads, monotonic timeouts and URL support.

    ``latency_ms`` is the USB adapter's latency timer allowance used in timeouts (1 ms
    with the shipped udev rule); ``margin_ms`` the fixed margin.
    """

    def __init__(
        self, port_name: str, *, latency_ms: float = 1.0, margin_ms: float = DEFAULT_MARGIN_MS
    ) -> None:
        super().__init__(port_name)
        self.is_open: bool = False
        self.ser: Any = None
        self.latency_ms = float(latency_ms)
        self.margin_ms = float(margin_ms)
        self.read_calls = 0
        self._fd: int | None = None  # the descriptor of a local device, for the fast path
        self._rx = b""  # bytes read from the descriptor that the SDK has not asked for yet
        self._awaiting = False  # a request was written and nothing has been read since
        self._input_clean = False  # the caller vouched that no stale byte can be waiting

    # -- opening ---------------------------------------------------------------------

    def setupPort(self, cflag_baud: int) -> bool:
        if self.is_open:
            self.closePort()
        try:
            self.ser = serial.serial_for_url(
                self.port_name, baudrate=self.baudrate, bytesize=serial.EIGHTBITS, timeout=0
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise PortError(f"cannot open serial port {self.port_name!r}: {exc}") from exc
        self.is_open = True
        sock = getattr(self.ser, "_socket", None)
        if sock is not None:  # socket:// bridge: no Nagle delay on 10-byte packets
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.ser.reset_input_buffer()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        fd = getattr(self.ser, "fd", None)
        self._fd = fd if isinstance(self.ser, serial.Serial) and isinstance(fd, int) else None
        return True

    def closePort(self) -> None:
        self._fd = None
        self._rx = b""
        super().closePort()

    def input_known_clean(self) -> None:
        """The caller's last transaction ended with a whole, valid reply (or needed none)
        and nothing has timed out since: the next :meth:`clearPort` may skip the kernel
        flush (one system call) when no byte is kept here either. One-shot; a timed-out
        read cancels it."""
        self._input_clean = True

    def clearPort(self) -> None:
        """Discard unread input; a vanished device (``termios.error``) is a PortError."""
        if self._input_clean:
            self._input_clean = False
            if not self._rx and self._fd is not None:
                return
        self._rx = b""
        try:
            if self._fd is not None:
                termios.tcflush(self._fd, termios.TCIFLUSH)
            else:
                self.ser.reset_input_buffer()
        except (serial.SerialException, OSError, termios.error) as exc:
            raise self._failed(exc) from exc

    def _failed(self, exc: BaseException) -> PortError:
        """The port failed: mark it closed for the SDK and describe the failure."""
        self.is_open = False
        self.is_using = False  # the SDK clears it only on a normal return
        return PortError(f"serial port {self.port_name!r} failed: {exc}")

    def getCFlagBaud(self, baudrate: int) -> int:
        # Any positive rate: pyserial and the emulator take custom rates.
        return int(baudrate) if baudrate > 0 else -1

    # -- waiting -----------------------------------------------------------------------

    def getCurrentTime(self) -> float:
        """Milliseconds on the monotonic clock (the SDK's unit)."""
        return time.monotonic() * 1000.0

    def setPacketTimeout(self, packet_length: int) -> None:
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = (
            self.tx_time_per_byte * packet_length + 2.0 * self.latency_ms + self.margin_ms
        )

    def readPort(self, length: int) -> bytes:
        """Read up to ``length`` bytes, blocking until one arrives or the packet deadline."""
        self.read_calls += 1
        fd = self._fd
        if fd is not None:
            return self._read_fd(fd, length)
        try:
            waiting = self.ser.in_waiting
            if waiting:
                data: bytes = self.ser.read(min(length, waiting))
                return data
            remaining_ms = self.packet_timeout - (self.getCurrentTime() - self.packet_start_time)
            if remaining_ms <= 0:
                return b""
            self.ser.timeout = remaining_ms / 1000.0
            first: bytes = self.ser.read(1)
            self.ser.timeout = 0
            if first and length > 1:
                more = self.ser.in_waiting
                if more:
                    first += self.ser.read(min(length - 1, more))
            return first
        except (serial.SerialException, OSError) as exc:
            raise self._failed(exc) from exc

    def _read_fd(self, fd: int, length: int) -> bytes:
        # pyserial leaves the terminal with VMIN = VTIME = 0: a read returns at once with
        # what has arrived, or nothing. Only when nothing has arrived does the handler wait
        # in select; a device that is then "ready" but reads empty has hung up (as
        # pyserial's read concludes). Bytes beyond ``length`` wait in ``_rx``.
        rx = self._rx
        if rx:
            self._rx = rx[length:]
            return rx[:length]
        try:
            if not self._awaiting:
                try:
                    data = os.read(fd, _READ_CHUNK)
                    if data:
                        return self._take(data, length)
                except BlockingIOError:
                    pass
            self._awaiting = False
            now_ms = time.monotonic() * 1000.0
            remaining_ms = self.packet_timeout - (now_ms - self.packet_start_time)
            if remaining_ms <= 0:
                self._input_clean = False
                return b""
            ready, _, _ = select.select((fd,), (), (), remaining_ms / 1000.0)
            if not ready:
                self._input_clean = False  # a reply may still come late
                return b""
            data = os.read(fd, _READ_CHUNK)
        except BlockingIOError:
            return b""  # woken without data: the caller checks its deadline
        except OSError as exc:
            raise self._failed(exc) from exc
        if not data:
            raise self._failed(OSError(errno.EIO, "device reports readiness but returned no data"))
        return self._take(data, length)

    def _take(self, data: bytes, length: int) -> bytes:
        """``length`` bytes of ``data`` for the SDK, the rest kept for its next read."""
        if len(data) <= length:
            return data
        self._rx = data[length:]
        return data[:length]

    def writePort(self, packet: list[int] | bytes) -> int:
        fd = self._fd
        try:
            if fd is None:
                written: int = self.ser.write(bytes(packet))
                return written
            data = bytes(packet)
            n = os.write(fd, data)
            self._awaiting = True
            while n < len(data):  # the output buffer was full: wait for room (rare)
                select.select((), (fd,), (), 0.1)
                n += os.write(fd, data[n:])
            return n
        except BlockingIOError:
            return 0  # not written: the SDK reports COMM_TX_FAIL
        except (serial.SerialException, OSError) as exc:
            raise self._failed(exc) from exc


class FastProtocol2PacketHandler(Protocol2PacketHandler):
    """The SDK's Protocol 2.0 packet handler with ``updateCRC``, ``addStuffing``,
    ``txPacket`` and ``rxPacket`` computed faster, to the same results (module docstring)."""

    def updateCRC(self, crc_accum: int, data_blk_ptr: Any, data_blk_size: int) -> int:
        """The SDK's CRC-16 of the first ``data_blk_size`` bytes, continuing ``crc_accum``
        (CRC-16/UMTS in ``fastcrc``: the SDK's polynomial, 0x8005, with no reflection and
        nothing XORed out). Data that are not all bytes (0–255) take the SDK's own."""
        if data_blk_size <= 0:
            return crc_accum
        try:
            if data_blk_size > len(data_blk_ptr):
                raise IndexError(data_blk_size)
            data = bytes(data_blk_ptr[:data_blk_size])
        except (IndexError, TypeError, ValueError):
            crc: int = super().updateCRC(crc_accum, data_blk_ptr, data_blk_size)
            return crc
        # Only the accumulator's low 16 bits reach the result (the SDK's first step).
        return _crc16_umts(data, crc_accum & 0xFFFF)

    def addStuffing(self, packet: Any) -> Any:
        """The SDK's byte stuffing; a packet that needs none (no 0xFD after its length
        bytes, or none preceded by 0xFF 0xFF) is returned unchanged, as the SDK leaves it."""
        length = packet[PKT_LENGTH_L] | (packet[PKT_LENGTH_H] << 8)
        end = PKT_INSTRUCTION + length
        if (
            0 <= packet[PKT_LENGTH_L] <= 0xFF
            and 0 <= packet[PKT_LENGTH_H] <= 0xFF
            and len(packet) >= end
            and end <= TXPACKET_MAX_LEN
            and length >= 2
            and 0xFD not in packet[PKT_INSTRUCTION : end - 2]
        ):
            return packet
        return super().addStuffing(packet)

    def txPacket(self, port: Any, txpacket: Any) -> int:
        """The SDK's ``txPacket``, step for step (stuffing, header, CRC, clear, write), with
        its word and byte functions computed in place."""
        if port.is_using:
            return COMM_PORT_BUSY
        port.is_using = True
        self.addStuffing(txpacket)  # as the SDK: the packet is stuffed in place, if at all
        total = ((txpacket[PKT_LENGTH_L] & 0xFF) | ((txpacket[PKT_LENGTH_H] & 0xFF) << 8)) + 7
        if total > TXPACKET_MAX_LEN:
            port.is_using = False
            return COMM_TX_ERROR
        txpacket[PKT_HEADER0] = 0xFF
        txpacket[PKT_HEADER1] = 0xFF
        txpacket[PKT_HEADER2] = 0xFD
        txpacket[PKT_RESERVED] = 0x00
        crc = self.updateCRC(0, txpacket, total - 2)
        txpacket[total - 2] = crc & 0xFF
        txpacket[total - 1] = (crc >> 8) & 0xFF
        port.clearPort()
        if total != port.writePort(txpacket):
            port.is_using = False
            return COMM_TX_FAIL
        return COMM_SUCCESS

    def rxPacket(self, port: Any, fast_option: bool) -> tuple[list[int], int]:
        """The SDK's ``rxPacket``: the same reads of the port (same lengths asked, the same
        timeout checks at the same points), the same checks and the same packet (a list)
        and result (:meth:`rx_packet_raw`)."""
        rx, result = self.rx_packet_raw(port, fast_option)
        packet = list(rx)
        if result == COMM_SUCCESS and not fast_option:
            packet = self.removeStuffing(packet)
        return packet, result

    def rx_packet_raw(self, port: Any, fast_option: bool) -> tuple[bytearray, int]:
        """:meth:`rxPacket` up to its last step: the bytes received, before a normal
        read's unstuffing (a fast read's reply, which the SDK leaves stuffed, is then
        the packet ``rxPacket`` hands out). Worked on a ``bytearray`` (the port's reads
        are bytes, as pyserial's and :class:`PortHandler`'s are), the header found with
        ``find``."""
        rx = bytearray()
        packet_id = BROADCAST_ID if fast_option else MAX_ID
        result = COMM_TX_FAIL
        rx_length = 0
        wait_length = 11  # the shortest status packet
        read, timed_out = port.readPort, port.isPacketTimeout
        while True:
            rx.extend(read(wait_length - rx_length))
            rx_length = len(rx)
            if rx_length >= wait_length:
                # The first FF FF FD not followed by FD, at most at rx_length - 4 (where the
                # SDK's search ends when it finds none).
                idx = rx.find(_HEADER, 0, rx_length - 1)
                while idx >= 0 and rx[idx + 3] == 0xFD:
                    idx = rx.find(_HEADER, idx + 1, rx_length - 1)
                if idx < 0:
                    idx = rx_length - 4
                if idx == 0:
                    length = rx[PKT_LENGTH_L] | (rx[PKT_LENGTH_H] << 8)
                    if (
                        rx[PKT_RESERVED] != 0x00
                        or rx[PKT_ID] > packet_id
                        or length > RXPACKET_MAX_LEN
                        or rx[PKT_INSTRUCTION] != 0x55
                    ):
                        del rx[0]  # not a status packet's start: drop its first byte
                        rx_length -= 1
                        continue
                    if wait_length != length + PKT_LENGTH_H + 1:
                        wait_length = length + PKT_LENGTH_H + 1
                        continue
                    if rx_length < wait_length:
                        if timed_out():
                            result = COMM_RX_TIMEOUT if rx_length == 0 else COMM_RX_CORRUPT
                            break
                        continue
                    crc = rx[wait_length - 2] | (rx[wait_length - 1] << 8)
                    if self.updateCRC(0, rx, wait_length - 2) == crc:
                        result = COMM_SUCCESS
                    else:
                        result = COMM_RX_CORRUPT
                    break
                del rx[0:idx]  # bytes before a header
                rx_length -= idx
            elif timed_out():
                result = COMM_RX_TIMEOUT if rx_length == 0 else COMM_RX_CORRUPT
                break
        port.is_using = False
        return rx, result


#: A Protocol 2.0 packet's header (the SDK looks for it not followed by 0xFD).
_HEADER = b"\xff\xff\xfd"


def packet_handler(protocol: int) -> Any:
    """The packet handler of ``protocol`` (1 or 2): the SDK's, with the faster CRC and
    stuffing of :class:`FastProtocol2PacketHandler` on Protocol 2.0."""
    if float(protocol) == 2.0:
        return FastProtocol2PacketHandler()
    return _SdkPacketHandler(float(protocol))


_TTY_USB = re.compile(r"ttyUSB\d+$")


def ftdi_latency_ms(
    port_name: str, sysfs: Path = Path("/sys/bus/usb-serial/devices")
) -> int | None:
    """The FTDI latency timer (ms) of a ``/dev/ttyUSBn`` port, or None if not applicable."""
    if "://" in port_name:
        return None
    try:
        dev = os.path.basename(os.path.realpath(port_name))
    except OSError:
        return None
    if not _TTY_USB.match(dev):
        return None
    try:
        return int((sysfs / dev / "latency_timer").read_text().strip())
    except (OSError, ValueError):
        return None


def warn_if_slow_latency(
    port_name: str, sysfs: Path = Path("/sys/bus/usb-serial/devices")
) -> int | None:
    """Log a warning when the FTDI latency timer is above 1 ms; returns the value."""
    value = ftdi_latency_ms(port_name, sysfs)
    if value is not None and value > 1:
        log.warning(
            "%s: FTDI latency_timer is %d ms (1 ms recommended): every bus transaction waits "
            "for it. Install config/udev/99-foveate-ftdi.rules or write 1 to "
            "/sys/bus/usb-serial/devices/%s/latency_timer",
            port_name,
            value,
            os.path.basename(os.path.realpath(port_name)),
        )
    return value
