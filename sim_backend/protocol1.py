"""Dynamixel Protocol 1.0 packet codec and streaming parser (pure Python, no I/O).

Packet layout (ROBOTIS e-manual, https://emanual.robotis.com/docs/en/dxl/protocol1/)::

    instruction:  FF FF | ID | LEN | INST | PARAM... | CHECKSUM
    status:       FF FF | ID | LEN | ERR  | PARAM... | CHECKSUM

``LEN`` = number of parameters + 2 (the instruction/error byte and the checksum);
``CHECKSUM = ~(ID + LEN + INST/ERR + PARAM...) & 0xFF``. There is no byte stuffing, and an
instruction packet cannot be told from a status packet by its bytes alone, so a
:class:`Parser` is built for one direction (``mode="instruction"`` or ``"status"``). The
packet types and the parser shell are shared with Protocol 2.0
(:mod:`foveate.sim_backend.framing`); this module holds the Protocol 1.0 layout.

IDs are 0..253, 0xFE is the broadcast ID
(:data:`~foveate.drivers.control_tables.BROADCAST_ID`). Instruction codes are
:class:`~foveate.sim_backend.instructions.Opcode` (0x06, FACTORY_RESET, is called RESET in
Protocol 1.0), error bits :class:`~foveate.drivers.control_tables.Protocol1ErrorBit`.
BULK_READ (0x92, MX series) parameters are
``0x00`` followed by ``[LEN ID ADDR]`` triples (note the order); its replies are ordinary
status packets, one per servo.

Limitation: the 8-bit checksum is weak. A damaged LEN byte moves the checksum to another
position, where it matches by chance with probability 1/256 (dynamixel_sdk and the
firmware share this weakness).
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Iterable
from typing import Literal, NamedTuple

from foveate.drivers.control_tables import BROADCAST_ID
from foveate.sim_backend.framing import (
    BulkReadEntry,
    Corrupt,
    CorruptReason,
    Instruction,
    Packet,
    PacketFormatError,
    Status,
    StreamParser,
    SyncWriteParams,
    join_sync_write,
    split_sync_write,
)
from foveate.sim_backend.instructions import PROTOCOL1, instruction_names

logger = logging.getLogger(__name__)

__all__ = [
    "HEADER",
    "INSTRUCTION_NAMES",
    "MAX_ID",
    "MAX_LENGTH",
    "Parser",
    "ParserMode",
    "ReadParams",
    "WriteParams",
    "checksum",
    "encode_instruction",
    "instruction_length",
    "encode_status",
    "make_bulk_read_params",
    "make_read_params",
    "make_sync_write_params",
    "make_write_params",
    "parse_bulk_read",
    "parse_read",
    "parse_sync_write",
    "parse_write",
]

HEADER = b"\xff\xff"
MAX_ID = 0xFD
"""Largest ID a single servo may have."""

MAX_LENGTH = 250
"""Default limit on the LEN byte (dynamixel_sdk's ``RXPACKET_MAX_LEN`` for Protocol 1.0)."""

INSTRUCTION_NAMES = instruction_names(PROTOCOL1, 1)
"""Instruction code -> name, for log messages."""


def checksum(data: bytes | bytearray | memoryview) -> int:
    """``~sum(data) & 0xFF``; ``data`` is ID, LEN, instruction/error and parameters."""
    return ~sum(data) & 0xFF


def _frame(packet_id: int, second: int, params: bytes, max_length: int) -> bytes:
    length = len(params) + 2
    if length > max_length:
        raise ValueError(
            f"packet for ID {packet_id} too long: LEN={length} exceeds {max_length} bytes"
        )
    body = bytes((packet_id, length, second)) + bytes(params)
    return HEADER + body + bytes((checksum(body),))


def encode_instruction(
    id: int, instruction: int, params: bytes = b"", *, max_length: int = MAX_LENGTH
) -> bytes:
    """The wire bytes of an instruction packet; ``id`` is 0..253 or 0xFE (broadcast)."""
    if not 0 <= id <= BROADCAST_ID:
        raise ValueError(f"invalid Dynamixel ID {id} (0..{MAX_ID} or 0xFE broadcast)")
    if not 0 <= instruction <= 0xFF:
        raise ValueError(f"invalid instruction code {instruction} for ID {id}")
    return _frame(id, instruction, params, max_length)


def instruction_length(instruction: int, params: bytes) -> int:
    """Length on the wire of the instruction packet :func:`encode_instruction` would build."""
    return 6 + len(params)


def encode_status(
    id: int, error: int, params: bytes = b"", *, max_length: int = MAX_LENGTH
) -> bytes:
    """The wire bytes of a status packet; ``id`` is 0..253, ``error`` 0..127."""
    if not 0 <= id <= MAX_ID:
        raise ValueError(f"invalid Dynamixel ID {id} for a status packet (0..{MAX_ID})")
    if not 0 <= error <= 0x7F:
        raise ValueError(f"invalid error byte {error} in status of ID {id} (bit 7 must be 0)")
    return _frame(id, error, params, max_length)


class ParserMode(enum.StrEnum):
    """Which direction a Protocol 1.0 parser decodes (the bytes alone cannot tell)."""

    INSTRUCTION = "instruction"
    """Instruction packets: what a servo hears."""
    STATUS = "status"
    """Status packets: what the host hears."""


class Parser(StreamParser):
    """Streaming Protocol 1.0 parser: feed bus bytes in any chunking, get packets back.

    ``mode="instruction"`` yields :class:`Instruction` (what a servo hears),
    ``mode="status"`` yields :class:`Status` (what the host hears). Garbage before a header
    is skipped; an ID of 0xFF (or, for statuses, above 253), a LEN below 2 or above
    ``max_length``, or a status error byte with bit 7 set are not packets: one byte is
    skipped and the search goes on. A framed packet with a wrong checksum is reported as
    :class:`Corrupt` (reason ``"checksum"``) and the search resumes one byte after its
    header.

    Call :meth:`idle` when the bus has been silent long enough to give up on an
    incomplete packet.
    """

    def __init__(
        self,
        mode: ParserMode | Literal["instruction", "status"] = ParserMode.INSTRUCTION,
        max_length: int = MAX_LENGTH,
    ) -> None:
        try:
            direction = ParserMode(mode)
        except ValueError:
            raise ValueError(
                f"Parser mode must be 'instruction' or 'status', not {mode!r}"
            ) from None
        if not 2 <= max_length <= 0xFF:
            raise ValueError(f"max_length must be in 2..255, not {max_length}")
        # FF FF | ID | LEN | INST/ERR: the instruction byte is read with the length.
        super().__init__(HEADER, 5)
        self._status = direction is ParserMode.STATUS
        self._max_id = MAX_ID if self._status else BROADCAST_ID
        self._max_length = max_length

    def _frame_end(self, buf: bytearray, i: int) -> int:
        length = buf[i + 3]
        if (
            buf[i + 2] > self._max_id
            or length < 2
            or length > self._max_length
            or (self._status and buf[i + 4] & 0x80)
        ):
            return -1
        return i + 4 + length

    def _intact(self, buf: bytearray, i: int, end: int) -> bool:
        return ~sum(memoryview(buf)[i + 2 : end - 1]) & 0xFF == buf[end - 1]

    def _corrupt(self, buf: bytearray, i: int, end: int) -> Corrupt:
        logger.debug("checksum error in packet for ID %d", buf[i + 2])
        return Corrupt(CorruptReason.CHECKSUM, buf[i + 2], buf[i + 4])

    def _decode(self, buf: bytearray, i: int, end: int) -> Packet:
        params = bytes(buf[i + 5 : end - 1])
        if self._status:
            return Status(buf[i + 2], buf[i + 4], params)
        return Instruction(buf[i + 2], buf[i + 4], params)


# ------------------------------------------------------------------- parameter blocks


class ReadParams(NamedTuple):
    """Parameters of READ: start address and byte count."""

    address: int
    length: int


class WriteParams(NamedTuple):
    """Parameters of WRITE / REG_WRITE: start address and the bytes to write."""

    address: int
    data: bytes


def parse_read(params: bytes) -> ReadParams:
    """Decode READ parameters ``ADDR LEN``."""
    if len(params) != 2:
        raise PacketFormatError(f"READ needs 2 parameter bytes, got {len(params)}")
    return ReadParams(params[0], params[1])


def parse_write(params: bytes) -> WriteParams:
    """Decode WRITE / REG_WRITE parameters ``ADDR DATA...`` (at least one data byte)."""
    if len(params) < 2:
        raise PacketFormatError(
            f"WRITE needs an address and at least one data byte, got {len(params)} bytes"
        )
    return WriteParams(params[0], bytes(params[1:]))


def parse_sync_write(params: bytes) -> SyncWriteParams:
    """Decode SYNC_WRITE parameters ``ADDR LEN [ID DATA(LEN)]...``."""
    if len(params) < 2:
        raise PacketFormatError(f"SYNC_WRITE needs at least 2 parameter bytes, got {len(params)}")
    return split_sync_write(params[0], params[1], params[2:])


def parse_bulk_read(params: bytes) -> list[BulkReadEntry]:
    """Decode BULK_READ parameters ``00 [LEN ID ADDR]...`` into ``(id, address, length)``.

    The leading byte is not checked (the e-manual specifies 0x00).
    """
    if len(params) < 4 or (len(params) - 1) % 3:
        raise PacketFormatError(
            f"BULK_READ needs 1 + a positive multiple of 3 parameter bytes, got {len(params)}"
        )
    return [
        BulkReadEntry(params[k + 1], params[k + 2], params[k]) for k in range(1, len(params), 3)
    ]


def _u8(value: int, what: str) -> int:
    if not 0 <= value <= 0xFF:
        raise ValueError(f"{what} {value} does not fit in 8 bits")
    return value


def make_read_params(address: int, length: int) -> bytes:
    """Encode READ parameters; inverse of :func:`parse_read`."""
    return bytes((_u8(address, "address"), _u8(length, "length")))


def make_write_params(address: int, data: bytes) -> bytes:
    """Encode WRITE / REG_WRITE parameters; inverse of :func:`parse_write`."""
    return bytes((_u8(address, "address"),)) + bytes(data)


def make_sync_write_params(address: int, length: int, items: Iterable[tuple[int, bytes]]) -> bytes:
    """Encode SYNC_WRITE parameters; every ``data`` must be ``length`` bytes long."""
    return join_sync_write(bytes((_u8(address, "address"), _u8(length, "length"))), length, items)


def make_bulk_read_params(entries: Iterable[tuple[int, int, int]]) -> bytes:
    """Encode BULK_READ parameters from ``(id, address, length)``; inverse of the parser."""
    out = bytearray((0x00,))
    for servo_id, address, length in entries:
        out += bytes((_u8(length, "length"), _u8(servo_id, "id"), _u8(address, "address")))
    return bytes(out)
