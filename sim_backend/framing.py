"""What both Dynamixel protocols share on the wire: the decoded packets and the parser shell.

A Dynamixel byte stream is a sequence of frames ``HEADER | ID | LEN | ... | CHECK``.
:class:`StreamParser` is the part both protocols run identically: find the header, wait for
the length field, skip what cannot be a packet one byte at a time, wait for the rest of the
frame, report a frame whose integrity check fails as :class:`Corrupt` and resume one byte
after its header, keep only a tail that may still become a header, and drop an incomplete
frame when the bus goes idle. A protocol supplies the small pieces that differ (header
bytes, where LEN is and what it counts, checksum or CRC, byte stuffing, field layout) as the
four hook methods.

The parameter blocks of SYNC_WRITE and BULK_READ have the same entries on both protocols
(only the width of the address and length fields differs): their types
(:class:`SyncWriteEntry`, :class:`SyncWriteParams`, :class:`BulkReadEntry`) and the
splitting and joining of the SYNC_WRITE entries (:func:`split_sync_write`,
:func:`join_sync_write`) live here.
"""

from __future__ import annotations

import abc
import enum
import logging
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

from foveate.control.errors import FoveateError

logger = logging.getLogger(__name__)

__all__ = [
    "BulkReadEntry",
    "Corrupt",
    "CorruptReason",
    "Instruction",
    "Packet",
    "PacketFormatError",
    "Status",
    "StreamParser",
    "SyncWriteEntry",
    "SyncWriteParams",
    "join_sync_write",
    "split_sync_write",
]


class PacketFormatError(FoveateError, ValueError):
    """A parameter block (or a fast-read reply) does not have the layout its instruction needs.

    The bus answers such an instruction with a Data Length or Instruction error status.
    """


class CorruptReason(enum.StrEnum):
    """Why a framed packet is unusable."""

    CHECKSUM = "checksum"
    """Protocol 1.0 checksum mismatch."""
    CRC = "crc"
    """Protocol 2.0 CRC mismatch."""
    MALFORMED = "malformed"
    """A Protocol 2.0 status packet too short to hold its error byte."""


@dataclass(frozen=True)
class Instruction:
    """A decoded instruction packet (parameters unstuffed)."""

    id: int
    instruction: int
    params: bytes

    def __init__(self, id: int, instruction: int, params: bytes) -> None:
        # built for every packet: fills the instance dictionary at once (the generated
        # __init__ of a frozen dataclass calls object.__setattr__ per field)
        self.__dict__.update(id=id, instruction=instruction, params=params)


@dataclass(frozen=True)
class Status:
    """A decoded status packet (parameters unstuffed, except for fast-read replies)."""

    id: int
    error: int
    params: bytes


@dataclass(frozen=True)
class Corrupt:
    """A packet that was framed (header and length read) but is not usable.

    A servo answers a checksum / CRC-corrupt packet addressed to it with a checksum / CRC
    error status. ``id`` and ``instruction`` are the (unverified) bytes at those positions;
    ``instruction`` holds the error byte for a Protocol 1.0 status parser.
    """

    reason: CorruptReason
    id: int | None
    instruction: int | None


Packet = Instruction | Status | Corrupt


#: Repeated request packets a parser remembers (see :meth:`StreamParser.feed`).
_MEMO_SIZE = 16


class StreamParser(abc.ABC):
    """Streaming parser shell: feed bus bytes in any chunking, get packets back.

    ``header`` is the protocol's header; ``head_len`` the number of bytes from the header's
    first byte through the length field (what :meth:`_frame_end` may read). A packet whose
    tail never arrives stays buffered until more bytes come; call :meth:`idle` when the bus
    has been silent long enough (the firmware's inter-byte timeout) to give up on it.
    """

    def __init__(self, header: bytes, head_len: int) -> None:
        self._header = header
        self._head_len = head_len
        self._buf = bytearray()
        # Chunks that were exactly one whole intact packet fed to an empty buffer, and that
        # packet (immutable): a host repeats its requests byte for byte (the control loop's
        # read), and the same bytes from an empty buffer parse the same.
        self._memo: dict[bytes, Packet] = {}

    def feed(self, data: bytes | bytearray | memoryview) -> list[Packet]:
        """Append ``data`` to the buffer and return every packet completed by it."""
        buf = self._buf
        if not buf:
            key = bytes(data)
            known = self._memo.get(key)
            if known is not None:
                return [known]
            buf += key
            out: list[Packet] = []
            self._parse(out)
            if len(out) == 1 and not buf and not isinstance(out[0], Corrupt):
                if len(self._memo) >= _MEMO_SIZE:
                    self._memo.clear()
                self._memo[key] = out[0]
            return out
        buf += data
        out = []
        self._parse(out)
        return out

    def idle(self) -> list[Packet]:
        """The bus went silent: drop any incomplete packet and parse what was behind it."""
        out: list[Packet] = []
        self._parse(out)
        while self._buf:
            # What is left is an incomplete packet or a partial header: drop its first byte
            # and look for packets behind it.
            logger.debug("bus idle: dropping an incomplete packet (%d bytes)", len(self._buf))
            del self._buf[:1]
            self._parse(out)
        return out

    def pending(self) -> int:
        """Number of bytes buffered (an incomplete packet, or a possible header start)."""
        return len(self._buf)

    def reset(self) -> None:
        """Discard all buffered bytes."""
        self._buf.clear()

    # -- the protocol's pieces ---------------------------------------------------------

    @abc.abstractmethod
    def _frame_end(self, buf: bytearray, i: int) -> int:
        """End index of the frame whose header starts at ``i``; -1 if it is not a packet.

        Only the first ``head_len`` bytes from ``i`` may be read.
        """

    @abc.abstractmethod
    def _intact(self, buf: bytearray, i: int, end: int) -> bool:
        """Whether the frame ``buf[i:end]`` passes the protocol's checksum / CRC."""

    @abc.abstractmethod
    def _corrupt(self, buf: bytearray, i: int, end: int) -> Corrupt:
        """The :class:`Corrupt` report of the frame ``buf[i:end]`` that failed the check."""

    @abc.abstractmethod
    def _decode(self, buf: bytearray, i: int, end: int) -> Packet:
        """The packet of the intact frame ``buf[i:end]``."""

    # -- the shell -----------------------------------------------------------------------

    def _parse(self, out: list[Packet]) -> None:
        buf = self._buf
        n = len(buf)
        header = self._header
        head_len = self._head_len
        pos = 0
        while True:
            i = buf.find(header, pos)
            if i < 0:
                # Keep only a tail that could be the start of a header.
                cut = max(pos, n - (len(header) - 1))
                while cut < n and not header.startswith(buf[cut:n]):
                    cut += 1
                pos = cut
                break
            if n - i < head_len:
                pos = i
                break
            end = self._frame_end(buf, i)
            if end < 0:
                pos = i + 1
                continue
            if end > n:
                pos = i
                break
            if not self._intact(buf, i, end):
                out.append(self._corrupt(buf, i, end))
                pos = i + 1
                continue
            out.append(self._decode(buf, i, end))
            pos = end
        if pos:
            del buf[:pos]


# ------------------------------------------------------------------- parameter blocks


class SyncWriteEntry(NamedTuple):
    """One servo's part of a SYNC_WRITE."""

    id: int
    data: bytes


class SyncWriteParams(NamedTuple):
    """Parameters of SYNC_WRITE."""

    address: int
    length: int
    items: list[SyncWriteEntry]


class BulkReadEntry(NamedTuple):
    """One servo's part of a BULK_READ / FAST_BULK_READ."""

    id: int
    address: int
    length: int


def split_sync_write(address: int, length: int, body: bytes) -> SyncWriteParams:
    """Split the entries ``[ID DATA(length)]...`` of a SYNC_WRITE writing ``address``.

    Raises :class:`PacketFormatError` unless ``body`` is a positive multiple of
    ``length + 1`` bytes (and ``length`` is positive).
    """
    stride = length + 1
    if length == 0 or not body or len(body) % stride:
        raise PacketFormatError(
            f"SYNC_WRITE of {length} bytes at address {address}: {len(body)} bytes of "
            f"entries is not a positive multiple of {stride}"
        )
    items = [
        SyncWriteEntry(body[k], bytes(body[k + 1 : k + stride]))
        for k in range(0, len(body), stride)
    ]
    return SyncWriteParams(address, length, items)


def join_sync_write(head: bytes, length: int, items: Iterable[tuple[int, bytes]]) -> bytes:
    """``head`` (the encoded address and length) then the entries ``[ID DATA(length)]...``.

    Raises ``ValueError`` for an entry whose data is not ``length`` bytes long.
    """
    out = bytearray(head)
    for servo_id, data in items:
        if len(data) != length:
            raise ValueError(
                f"SYNC_WRITE data for ID {servo_id} has {len(data)} bytes, expected {length}"
            )
        out.append(servo_id)
        out += data
    return bytes(out)
