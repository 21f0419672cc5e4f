"""Dynamixel Protocol 2.0 packet codec and streaming parser (pure Python, no I/O).

Packet layout (ROBOTIS e-manual, https://emanual.robotis.com/docs/en/dxl/protocol2/)::

    instruction:  FF FF FD 00 | ID | LEN_L LEN_H | INST  | PARAM... | CRC_L CRC_H
    status:       FF FF FD 00 | ID | LEN_L LEN_H | 0x55  | ERR | PARAM... | CRC_L CRC_H

``LEN`` counts everything after itself: instruction (+ error) + parameters + the two CRC
bytes. The CRC is CRC-16/BUYPASS (polynomial 0x8005, initial value 0, no reflection) over
every byte from the first header byte up to the byte before the CRC, *after* byte
stuffing. Byte stuffing covers the instruction, error and parameter fields: every
occurrence of ``FF FF FD`` is followed by an extra ``FD`` so that a header can never appear
inside a packet; the receiver removes it again after checking the CRC.

Fast Sync Read (0x8A) and Fast Bulk Read (0x9A)
-----------------------------------------------
The instruction packets have the same parameters as Sync Read / Bulk Read. The reply is
*one* status packet for all addressed servos, built cooperatively on the bus: the first
servo sends the header, then every servo appends its own segment. With ``n`` segments::

    FF FF FD 00 | FE | LEN_L LEN_H | 55 |
        ERR_1 ID_1 DATA_1... CRC_1     <- sent by the first servo, together with the header
        ERR_2 ID_2 DATA_2... CRC_2     <- appended by the second servo
        ...
        ERR_n ID_n DATA_n... CRC_n     <- CRC_n is the ordinary CRC of the whole packet

* The packet ID is the broadcast ID 0xFE, the instruction byte 0x55.
* ``LEN = 1 + sum(len(DATA_i) + 4)`` (instruction byte + n segments of error, id, data and
  two CRC bytes; the last segment's CRC is the packet CRC).
* ``CRC_i`` is the *running* CRC-16 of every byte sent so far, from the first header byte
  up to and including ``DATA_i`` (so it covers the earlier segments' CRC bytes too). The
  last one is therefore the normal packet CRC; a host only needs to check that one. This
  reproduces the e-manual examples byte for byte.
* There is **no byte stuffing** in a fast read reply (e-manual note), and dynamixel_sdk
  4.1.0 reads it without unstuffing (``rxPacket(port, fast_option=True)``). Accordingly,
  :class:`Parser` does not unstuff status packets from ID 0xFE.
* Seen as an ordinary :class:`Status`, the reply has ``error = ERR_1`` and
  ``params = ID_1 DATA_1 CRC_1 ERR_2 ID_2 ... ERR_n ID_n DATA_n`` (the packet CRC is
  stripped); :func:`decode_fast_read_status` splits it back into segments.

How dynamixel_sdk 4.1.0 consumes it: ``GroupSyncRead.fastSyncRead`` takes
``(data_length + 4) * n`` bytes starting at the ERR_1 position and reads ``ID_i`` at offset
``1`` and the data at offset ``2`` of every ``data_length + 4`` byte stride;
``GroupFastBulkRead`` (``GroupBulkRead.fastBulkRead``) walks the same strides using the
lengths it requested. Neither checks the intermediate CRCs, but both require the packet
ID 0xFE and a valid final CRC.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from typing import NamedTuple

from fastcrc.crc16 import umts as _crc16_umts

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
from foveate.sim_backend.instructions import PROTOCOL2, Opcode, instruction_names

logger = logging.getLogger(__name__)

__all__ = [
    "HEADER",
    "INSTRUCTION_NAMES",
    "MAX_ID",
    "MAX_LENGTH",
    "BulkWriteEntry",
    "FastReadSegment",
    "Parser",
    "ReadParams",
    "SyncReadParams",
    "WriteParams",
    "crc16",
    "decode_fast_read_status",
    "encode_fast_read_status",
    "encode_instruction",
    "encode_status",
    "fast_read_chunks",
    "instruction_length",
    "make_bulk_read_params",
    "make_bulk_write_params",
    "make_read_params",
    "make_sync_read_params",
    "make_sync_write_params",
    "make_write_params",
    "parse_bulk_read",
    "parse_bulk_write",
    "parse_read",
    "parse_sync_read",
    "parse_sync_write",
    "parse_write",
    "stuff",
    "unstuff",
]

# --------------------------------------------------------------------------- constants

HEADER = b"\xff\xff\xfd\x00"
"""The four header bytes (three header bytes and the reserved 0x00)."""

MAX_ID = 0xFC
"""Largest ID a single servo may have (0xFD and 0xFF are never used as IDs)."""

MAX_LENGTH = 1024
"""Default limit on the LEN field (dynamixel_sdk's ``RXPACKET_MAX_LEN``)."""

INSTRUCTION_NAMES = instruction_names(PROTOCOL2, 2)
"""Instruction code -> name, for log messages."""


_HEADER3 = b"\xff\xff\xfd"
_STATUS = int(Opcode.STATUS)  # compared per packet: as a plain int
_STUFFED = b"\xff\xff\xfd\xfd"


# ------------------------------------------------------------------------------- CRC-16


def crc16(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16/BUYPASS (polynomial 0x8005, no reflection) of ``data``, continuing from ``crc``.

    ``crc16(a + b) == crc16(b, crc16(a))``. This is dynamixel_sdk's ``updateCRC``, computed
    by ``fastcrc`` (CRC-16/UMTS: the catalogues' other name for CRC-16/BUYPASS).
    """
    return _crc16_umts(data, crc & 0xFFFF)


# ------------------------------------------------------------------------ byte stuffing


def stuff(body: bytes) -> bytes:
    """Add byte stuffing: every ``FF FF FD`` in ``body`` gets an extra ``FD`` after it.

    ``body`` is the stuffed region of a packet: instruction (+ error) + parameters.
    """
    return body.replace(_HEADER3, _STUFFED)


def unstuff(body: bytes) -> bytes:
    """Remove byte stuffing (``FF FF FD FD`` -> ``FF FF FD``); inverse of :func:`stuff`."""
    return body.replace(_STUFFED, _HEADER3)


# -------------------------------------------------------------------------- packets


def _check_id(packet_id: int, *, allow_broadcast: bool = True) -> None:
    if not 0 <= packet_id <= MAX_ID and not (allow_broadcast and packet_id == BROADCAST_ID):
        raise ValueError(f"invalid Dynamixel ID {packet_id} (0..{MAX_ID} or 0xFE broadcast)")


def _frame(packet_id: int, body: bytes, max_length: int) -> bytes:
    stuffed = stuff(body)
    length = len(stuffed) + 2
    if length > max_length:
        raise ValueError(
            f"packet for ID {packet_id} too long: LEN={length} exceeds {max_length} bytes"
        )
    head = HEADER + bytes((packet_id, length & 0xFF, length >> 8))
    frame = head + stuffed
    crc = crc16(frame)
    return frame + bytes((crc & 0xFF, crc >> 8))


def encode_instruction(
    id: int, instruction: int, params: bytes = b"", *, max_length: int = MAX_LENGTH
) -> bytes:
    """The wire bytes of an instruction packet (stuffed, with LEN and CRC).

    ``id`` is 0..252 or 0xFE (broadcast). Raises ``ValueError`` for an invalid ID or
    instruction code, or when LEN would exceed ``max_length``.
    """
    _check_id(id)
    if not 0 <= instruction <= 0xFF:
        raise ValueError(f"invalid instruction code {instruction} for ID {id}")
    return _frame(id, bytes((instruction,)) + bytes(params), max_length)


def instruction_length(instruction: int, params: bytes) -> int:
    """Length on the wire of the instruction packet :func:`encode_instruction` would build
    (header, ID, LEN, the stuffed instruction and parameters, CRC)."""
    return 9 + len(stuff(bytes((instruction,)) + bytes(params)))


def encode_status(
    id: int, error: int, params: bytes = b"", *, max_length: int = MAX_LENGTH
) -> bytes:
    """The wire bytes of a status packet (instruction 0x55, stuffed, with LEN and CRC)."""
    _check_id(id)
    if not 0 <= error <= 0xFF:
        raise ValueError(f"invalid error byte {error} in status of ID {id}")
    return _frame(id, bytes((Opcode.STATUS, error)) + bytes(params), max_length)


def fast_read_chunks(
    segments: Sequence[tuple[int, int, bytes]], *, max_length: int = MAX_LENGTH
) -> list[bytes]:
    """The Fast Sync/Bulk Read reply split into what each servo puts on the bus.

    ``segments`` are ``(error, id, data)`` in reply order. Chunk 0 is the header plus the
    first segment; chunk ``i`` is segment ``i``. ``b"".join(chunks)`` is
    :func:`encode_fast_read_status`. See the module docstring for the layout.
    """
    if not segments:
        raise ValueError("a fast read reply needs at least one segment")
    length = 1
    for segment in segments:
        length += len(segment[2]) + 4
    if length > max_length:
        raise ValueError(f"fast read reply too long: LEN={length} exceeds {max_length} bytes")
    chunks: list[bytes] = []
    # ``head`` is what the running CRC has not covered yet: the header before the first
    # segment, the previous segment's CRC bytes before the others (one crc16 call each).
    head = HEADER + bytes((BROADCAST_ID, length & 0xFF, length >> 8, _STATUS))
    prefix = head
    crc = 0
    for error, servo_id, data in segments:
        if not 0 <= servo_id <= MAX_ID:
            _check_id(servo_id, allow_broadcast=False)
        if not 0 <= error <= 0xFF:
            raise ValueError(f"invalid error byte {error} in fast read segment of ID {servo_id}")
        piece = bytes((error, servo_id)) + (data if type(data) is bytes else bytes(data))
        crc = crc16(head + piece, crc)
        head = bytes((crc & 0xFF, crc >> 8))
        chunks.append(prefix + piece + head)
        prefix = b""
    return chunks


def encode_fast_read_status(
    segments: Sequence[tuple[int, int, bytes]], *, max_length: int = MAX_LENGTH
) -> bytes:
    """The whole Fast Sync Read / Fast Bulk Read reply, byte-exact (see module docstring).

    ``segments`` are ``(error, id, data)`` in the order of the IDs in the request.
    """
    return b"".join(fast_read_chunks(segments, max_length=max_length))


class FastReadSegment(NamedTuple):
    """One servo's part of a fast read reply."""

    error: int
    id: int
    data: bytes


def decode_fast_read_status(status: Status, lengths: Sequence[int]) -> list[FastReadSegment]:
    """Split a parsed fast read reply into its segments, checking the intermediate CRCs.

    ``lengths`` are the data lengths of the segments in reply order (all equal for Fast
    Sync Read). Raises :class:`PacketFormatError` if the reply does not have that layout.
    """
    if status.id != BROADCAST_ID:
        raise PacketFormatError(f"fast read reply must come from ID 0xFE, not ID {status.id}")
    if not lengths:
        raise PacketFormatError("fast read reply decoding needs at least one segment length")
    params = status.params
    expected = sum(n + 4 for n in lengths) - 3
    if len(params) != expected:
        raise PacketFormatError(
            f"fast read reply has {len(params)} parameter bytes, expected {expected} "
            f"for segment lengths {list(lengths)}"
        )
    length = expected + 4  # instruction + error + params + CRC
    crc = crc16(HEADER + bytes((BROADCAST_ID, length & 0xFF, length >> 8, Opcode.STATUS)))
    segments: list[FastReadSegment] = []
    stream = bytes((status.error,)) + params
    pos = 0
    last = len(lengths) - 1
    for k, n in enumerate(lengths):
        piece = stream[pos : pos + 2 + n]
        error, servo_id = piece[0], piece[1]
        crc = crc16(piece, crc)
        pos += 2 + n
        if k != last:
            got = stream[pos] | (stream[pos + 1] << 8)
            if got != crc:
                raise PacketFormatError(
                    f"fast read segment of ID {servo_id} has CRC 0x{got:04X}, expected 0x{crc:04X}"
                )
            crc = crc16(stream[pos : pos + 2], crc)
            pos += 2
        segments.append(FastReadSegment(error, servo_id, bytes(piece[2:])))
    return segments


# ------------------------------------------------------------------------------ parser


class Parser(StreamParser):
    """Streaming Protocol 2.0 parser: feed bus bytes in any chunking, get packets back.

    * Bytes before a header are skipped.
    * A framed packet whose CRC fails is reported as :class:`Corrupt` (reason ``"crc"``)
      and the parser resynchronises on the next header *after the first header byte*, so
      valid packets swallowed by a damaged length field are still found.
    * A reserved byte other than 0x00, an ID of 0xFD/0xFF or a LEN field below 3 or above
      ``max_length`` is not a packet at all: one byte is skipped and the search goes on.
    * Instruction packets become :class:`Instruction`, status packets (instruction 0x55)
      :class:`Status`; parameters are unstuffed except for status packets from ID 0xFE
      (fast read replies, which are not stuffed). A status packet too short to hold its
      error byte is :class:`Corrupt` with reason ``"malformed"``.

    A packet whose tail never arrives stays buffered until more bytes come; call
    :meth:`idle` when the bus has been silent long enough (the firmware's inter-byte
    timeout) to give up on it.
    """

    def __init__(self, max_length: int = MAX_LENGTH) -> None:
        if max_length < 3:
            raise ValueError(f"max_length must be at least 3, not {max_length}")
        # FF FF FD 00 | ID | LEN_L LEN_H
        super().__init__(HEADER, 7)
        self._max_length = max_length

    def _frame_end(self, buf: bytearray, i: int) -> int:
        packet_id = buf[i + 4]
        length = buf[i + 5] | (buf[i + 6] << 8)
        if packet_id == 0xFD or packet_id == 0xFF or length < 3 or length > self._max_length:
            return -1
        return i + 7 + length

    def _intact(self, buf: bytearray, i: int, end: int) -> bool:
        return crc16(memoryview(buf)[i : end - 2]) == buf[end - 2] | (buf[end - 1] << 8)

    def _corrupt(self, buf: bytearray, i: int, end: int) -> Corrupt:
        packet_id, instruction = buf[i + 4], buf[i + 7]
        logger.debug("CRC error in packet for ID %d, instruction 0x%02X", packet_id, instruction)
        return Corrupt(CorruptReason.CRC, packet_id, instruction)

    def _decode(self, buf: bytearray, i: int, end: int) -> Packet:
        packet_id, instruction = buf[i + 4], buf[i + 7]
        raw = bytes(buf[i + 7 : end - 2])
        if instruction == _STATUS:
            if packet_id != BROADCAST_ID:
                raw = raw.replace(_STUFFED, _HEADER3)
            if len(raw) < 2:
                return Corrupt(CorruptReason.MALFORMED, packet_id, instruction)
            return Status(packet_id, raw[1], raw[2:])
        raw = raw.replace(_STUFFED, _HEADER3)
        return Instruction(packet_id, instruction, raw[1:])


# ------------------------------------------------------------------- parameter blocks


class ReadParams(NamedTuple):
    """Parameters of READ: start address and byte count."""

    address: int
    length: int


class WriteParams(NamedTuple):
    """Parameters of WRITE / REG_WRITE: start address and the bytes to write."""

    address: int
    data: bytes


class SyncReadParams(NamedTuple):
    """Parameters of SYNC_READ / FAST_SYNC_READ."""

    address: int
    length: int
    ids: list[int]


class BulkWriteEntry(NamedTuple):
    """One servo's part of a BULK_WRITE."""

    id: int
    address: int
    data: bytes


def _u16(params: bytes, at: int) -> int:
    return params[at] | (params[at + 1] << 8)


def _le16(value: int, what: str) -> bytes:
    if not 0 <= value <= 0xFFFF:
        raise ValueError(f"{what} {value} does not fit in 16 bits")
    return bytes((value & 0xFF, value >> 8))


def parse_read(params: bytes) -> ReadParams:
    """Decode READ parameters ``ADDR_L ADDR_H LEN_L LEN_H``."""
    if len(params) != 4:
        raise PacketFormatError(f"READ needs 4 parameter bytes, got {len(params)}")
    return ReadParams(_u16(params, 0), _u16(params, 2))


def parse_write(params: bytes) -> WriteParams:
    """Decode WRITE / REG_WRITE parameters ``ADDR_L ADDR_H DATA...`` (at least 1 data byte)."""
    if len(params) < 3:
        raise PacketFormatError(
            f"WRITE needs an address and at least one data byte, got {len(params)} bytes"
        )
    return WriteParams(_u16(params, 0), bytes(params[2:]))


def parse_sync_read(params: bytes) -> SyncReadParams:
    """Decode SYNC_READ / FAST_SYNC_READ parameters ``ADDR(2) LEN(2) ID...``."""
    if len(params) < 5:
        raise PacketFormatError(
            f"SYNC_READ needs an address, a length and at least one ID, got {len(params)} bytes"
        )
    return SyncReadParams(_u16(params, 0), _u16(params, 2), list(params[4:]))


def parse_sync_write(params: bytes) -> SyncWriteParams:
    """Decode SYNC_WRITE parameters ``ADDR(2) LEN(2) [ID DATA(LEN)]...``."""
    if len(params) < 4:
        raise PacketFormatError(f"SYNC_WRITE needs at least 4 parameter bytes, got {len(params)}")
    return split_sync_write(_u16(params, 0), _u16(params, 2), params[4:])


def parse_bulk_read(params: bytes) -> list[BulkReadEntry]:
    """Decode BULK_READ / FAST_BULK_READ parameters ``[ID ADDR(2) LEN(2)]...``."""
    if not params or len(params) % 5:
        raise PacketFormatError(
            f"BULK_READ needs a positive multiple of 5 parameter bytes, got {len(params)}"
        )
    return [
        BulkReadEntry(params[k], _u16(params, k + 1), _u16(params, k + 3))
        for k in range(0, len(params), 5)
    ]


def parse_bulk_write(params: bytes) -> list[BulkWriteEntry]:
    """Decode BULK_WRITE parameters ``[ID ADDR(2) LEN(2) DATA(LEN)]...``."""
    entries: list[BulkWriteEntry] = []
    k = 0
    n = len(params)
    if n == 0:
        raise PacketFormatError("BULK_WRITE needs at least one entry, got 0 bytes")
    while k < n:
        if n - k < 5:
            raise PacketFormatError(
                f"BULK_WRITE entry at byte {k} is truncated ({n - k} bytes left, need 5)"
            )
        servo_id, address, length = params[k], _u16(params, k + 1), _u16(params, k + 3)
        if length == 0 or k + 5 + length > n:
            raise PacketFormatError(
                f"BULK_WRITE entry for ID {servo_id}: {length} data bytes at address "
                f"{address} do not fit in the remaining {n - k - 5} bytes"
            )
        entries.append(BulkWriteEntry(servo_id, address, bytes(params[k + 5 : k + 5 + length])))
        k += 5 + length
    return entries


def make_read_params(address: int, length: int) -> bytes:
    """Encode READ parameters; inverse of :func:`parse_read`."""
    return _le16(address, "address") + _le16(length, "length")


def make_write_params(address: int, data: bytes) -> bytes:
    """Encode WRITE / REG_WRITE parameters; inverse of :func:`parse_write`."""
    return _le16(address, "address") + bytes(data)


def make_sync_read_params(address: int, length: int, ids: Iterable[int]) -> bytes:
    """Encode SYNC_READ / FAST_SYNC_READ parameters; inverse of :func:`parse_sync_read`."""
    return _le16(address, "address") + _le16(length, "length") + bytes(ids)


def make_sync_write_params(address: int, length: int, items: Iterable[tuple[int, bytes]]) -> bytes:
    """Encode SYNC_WRITE parameters; every ``data`` must be ``length`` bytes long."""
    return join_sync_write(_le16(address, "address") + _le16(length, "length"), length, items)


def make_bulk_read_params(entries: Iterable[tuple[int, int, int]]) -> bytes:
    """Encode BULK_READ / FAST_BULK_READ parameters from ``(id, address, length)``."""
    out = bytearray()
    for servo_id, address, length in entries:
        out.append(servo_id)
        out += _le16(address, "address") + _le16(length, "length")
    return bytes(out)


def make_bulk_write_params(entries: Iterable[tuple[int, int, bytes]]) -> bytes:
    """Encode BULK_WRITE parameters from ``(id, address, data)``."""
    out = bytearray()
    for servo_id, address, data in entries:
        out.append(servo_id)
        out += _le16(address, "address") + _le16(len(data), "length") + bytes(data)
    return bytes(out)
