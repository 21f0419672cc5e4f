"""Protocol 2.0 codec and parser: e-manual golden packets, round trips, SDK cross-checks, fuzz.

Golden packets are copied from the ROBOTIS e-manual, "DYNAMIXEL Protocol 2.0",
https://emanual.robotis.com/docs/en/dxl/protocol2/ (section named in each case).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import pytest
from dynamixel_sdk import (
    COMM_SUCCESS,
    GroupBulkRead,
    GroupBulkWrite,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
)
from dynamixel_sdk.protocol2_packet_handler import Protocol2PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.drivers import control_tables as ct
from foveate.sim_backend import protocol2 as p2
from foveate.sim_backend.instructions import Opcode


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# ----------------------------------------------------------------------- golden packets

# (e-manual section, packet id, instruction, params, wire bytes)
GOLDEN_INSTRUCTIONS: list[tuple[str, int, int, bytes, bytes]] = [
    ("#ping-0x01 example 1", 1, Opcode.PING, b"", h("FFFFFD00 01 0300 01 194E")),
    ("#ping-0x01 example 2", 0xFE, Opcode.PING, b"", h("FFFFFD00 FE 0300 01 3142")),
    (
        "#read-0x02",
        1,
        Opcode.READ,
        h("84000400"),
        h("FFFFFD00 01 0700 02 84000400 1D15"),
    ),
    (
        "#write-0x03",
        1,
        Opcode.WRITE,
        h("7400 00020000"),
        h("FFFFFD00 01 0900 03 7400 00020000 CA89"),
    ),
    (
        "#reg-write-0x04",
        1,
        Opcode.REG_WRITE,
        h("6800 C8000000"),
        h("FFFFFD00 01 0900 04 6800 C8000000 AE8E"),
    ),
    ("#action-0x05", 1, Opcode.ACTION, b"", h("FFFFFD00 01 0300 05 02CE")),
    ("#factory-reset-0x06", 1, Opcode.FACTORY_RESET, h("01"), h("FFFFFD00 01 0400 06 01 A1E6")),
    ("#reboot-0x08", 1, Opcode.REBOOT, b"", h("FFFFFD00 01 0300 08 2F4E")),
    (
        "#clear-0x10",
        1,
        Opcode.CLEAR,
        h("01 44584C22"),
        h("FFFFFD00 01 0800 10 01 44584C22 B1DC"),
    ),
    (
        "#control-table-backup-0x20",
        1,
        Opcode.CONTROL_TABLE_BACKUP,
        h("01 4354524C"),
        h("FFFFFD00 01 0800 20 01 4354524C 16F5"),
    ),
    (
        "#sync-read-0x82",
        0xFE,
        Opcode.SYNC_READ,
        h("8400 0400 01 02"),
        h("FFFFFD00 FE 0900 82 8400 0400 01 02 CEFA"),
    ),
    (
        "#sync-write-0x83",
        0xFE,
        Opcode.SYNC_WRITE,
        h("7400 0400 01 96000000 02 AA000000"),
        h("FFFFFD00 FE 1100 83 7400 0400 01 96000000 02 AA000000 8287"),
    ),
    (
        "#fast-sync-read-0x8a",
        0xFE,
        Opcode.FAST_SYNC_READ,
        h("8400 0400 03 07 04"),
        h("FFFFFD00 FE 0A00 8A 8400 0400 03 07 04 20F2"),
    ),
    (
        "#bulk-read-0x92",
        0xFE,
        Opcode.BULK_READ,
        h("01 9000 0200 02 9200 0100"),
        h("FFFFFD00 FE 0D00 92 01 9000 0200 02 9200 0100 1A05"),
    ),
    (
        "#bulk-write-0x93",
        0xFE,
        Opcode.BULK_WRITE,
        h("01 2000 0200 A000 02 1F00 0100 50"),
        h("FFFFFD00 FE 1000 93 01 2000 0200 A000 02 1F00 0100 50 B768"),
    ),
]

# (e-manual section, packet id, error, params, wire bytes)
GOLDEN_STATUSES: list[tuple[str, int, int, bytes, bytes]] = [
    ("#ping-0x01 ID 1", 1, 0, h("060426"), h("FFFFFD00 01 0700 55 00 060426 655D")),
    ("#ping-0x01 ID 2", 2, 0, h("060426"), h("FFFFFD00 02 0700 55 00 060426 6F6D")),
    ("#read-0x02", 1, 0, h("A6000000"), h("FFFFFD00 01 0800 55 00 A6000000 8CC0")),
    ("#write-0x03", 1, 0, b"", h("FFFFFD00 01 0400 55 00 A10C")),
    ("#sync-read-0x82 ID 2", 2, 0, h("1F080000"), h("FFFFFD00 02 0800 55 00 1F080000 BABE")),
    ("#bulk-read-0x92 ID 1", 1, 0, h("7700"), h("FFFFFD00 01 0600 55 00 7700 C369")),
    ("#bulk-read-0x92 ID 2", 2, 0, h("24"), h("FFFFFD00 02 0500 55 00 24 8BA9")),
]

# e-manual #fast-sync-read-0x8a: ID3, ID7, ID4 present positions 166, 2079, 1023.
FAST_SYNC_SEGMENTS = [(0, 3, h("A6000000")), (0, 7, h("1F080000")), (0, 4, h("FF030000"))]
FAST_SYNC_REPLY = h(
    "FFFFFD00 FE 1900 55"
    " 00 03 A6000000 8408"  # ID 3 status packet (header + first segment)
    " 00 07 1F080000 16CA"  # ID 7 segment
    " 00 04 FF030000 D19E"  # ID 4 segment
)
# e-manual #fast-bulk-read-0x9a: ID3 position 166 (4 bytes), ID7 PWM 421 (2), ID4 temp 31 (1).
FAST_BULK_SEGMENTS = [(0, 3, h("A6000000")), (0, 7, h("A501")), (0, 4, h("1F"))]
FAST_BULK_REPLY = h("FFFFFD00 FE 1400 55 00 03 A6000000 67A4 00 07 A501 2474 00 04 1F D9C1")
FAST_BULK_PARAMS = h("03 8400 0400 07 7C00 0200 04 9200 0100")


@pytest.mark.parametrize(
    ("section", "packet_id", "instruction", "params", "wire"),
    GOLDEN_INSTRUCTIONS,
    ids=[g[0] for g in GOLDEN_INSTRUCTIONS],
)
def test_golden_instruction(
    section: str, packet_id: int, instruction: int, params: bytes, wire: bytes
) -> None:
    assert p2.encode_instruction(packet_id, instruction, params) == wire
    assert p2.Parser().feed(wire) == [p2.Instruction(packet_id, instruction, params)]


@pytest.mark.parametrize(
    ("section", "packet_id", "error", "params", "wire"),
    GOLDEN_STATUSES,
    ids=[g[0] for g in GOLDEN_STATUSES],
)
def test_golden_status(
    section: str, packet_id: int, error: int, params: bytes, wire: bytes
) -> None:
    assert p2.encode_status(packet_id, error, params) == wire
    assert p2.Parser().feed(wire) == [p2.Status(packet_id, error, params)]


def test_golden_fast_sync_read_reply() -> None:
    assert p2.encode_fast_read_status(FAST_SYNC_SEGMENTS) == FAST_SYNC_REPLY
    chunks = p2.fast_read_chunks(FAST_SYNC_SEGMENTS)
    # Each servo's part as printed in the e-manual: ID 3 sends the header, then 7, then 4.
    assert [len(c) for c in chunks] == [16, 8, 8]
    assert b"".join(chunks) == FAST_SYNC_REPLY
    (status,) = p2.Parser().feed(FAST_SYNC_REPLY)
    assert isinstance(status, p2.Status)
    assert status.id == ct.BROADCAST_ID
    assert status.error == 0
    assert status.params == FAST_SYNC_REPLY[9:-2]
    segments = p2.decode_fast_read_status(status, [4, 4, 4])
    assert segments == [p2.FastReadSegment(*s) for s in FAST_SYNC_SEGMENTS]


def test_golden_fast_bulk_read_reply() -> None:
    assert p2.encode_fast_read_status(FAST_BULK_SEGMENTS) == FAST_BULK_REPLY
    (status,) = p2.Parser().feed(FAST_BULK_REPLY)
    assert isinstance(status, p2.Status)
    lengths = [e.length for e in p2.parse_bulk_read(FAST_BULK_PARAMS)]
    assert lengths == [4, 2, 1]
    assert p2.decode_fast_read_status(status, lengths) == [
        p2.FastReadSegment(*s) for s in FAST_BULK_SEGMENTS
    ]


def test_fast_bulk_read_instruction_matches_sdk() -> None:
    # The e-manual's Fast Bulk Read instruction example prints CRC 20 F2, copied from the Fast
    # Sync Read example; the real CRC of those bytes is DA 2D (dynamixel_sdk agrees, see
    # test_sdk_fast_bulk_read_accepts_our_reply). Only the body is taken from the manual.
    wire = p2.encode_instruction(ct.BROADCAST_ID, Opcode.FAST_BULK_READ, FAST_BULK_PARAMS)
    assert wire[:-2] == h("FFFFFD00 FE 1200 9A") + FAST_BULK_PARAMS
    assert wire[-2:] == h("DA2D")


# -------------------------------------------------------------------------------- CRC


def test_crc16_check_value() -> None:
    # CRC-16/BUYPASS catalogue check value.
    assert p2.crc16(b"123456789") == 0xFEE8
    assert p2.crc16(b"") == 0


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.binary(max_size=300), st.binary(max_size=50))
def test_crc16_matches_sdk_and_is_incremental(a: bytes, b: bytes) -> None:
    sdk = Protocol2PacketHandler()
    data = a + b
    assert p2.crc16(data) == sdk.updateCRC(0, list(data), len(data))
    assert p2.crc16(b, p2.crc16(a)) == p2.crc16(data)
    assert p2.crc16(bytearray(data)) == p2.crc16(memoryview(data))


# --------------------------------------------------------------------------- stuffing


def test_stuffing_spans_instruction_error_and_params() -> None:
    # The stuffed region starts at the instruction byte, so FF FF FD may straddle fields.
    wire = p2.encode_instruction(1, 0xFF, h("FFFD01"))
    assert wire[7:-2] == h("FF FFFDFD 01")
    assert p2.Parser().feed(wire) == [p2.Instruction(1, 0xFF, h("FFFD01"))]
    wire = p2.encode_status(2, 0xFF, h("FFFD02"))
    assert wire[7:-2] == h("55 FF FFFDFD 02")
    assert p2.Parser().feed(wire) == [p2.Status(2, 0xFF, h("FFFD02"))]
    wire = p2.encode_status(2, 0x80, h("FFFFFD"))
    assert wire[7:-2] == h("55 80 FFFFFDFD")
    assert p2.Parser().feed(wire) == [p2.Status(2, 0x80, h("FFFFFD"))]


def test_stuffing_examples() -> None:
    assert p2.stuff(h("55 00 FFFFFD 01")) == h("55 00 FFFFFDFD 01")
    assert p2.stuff(h("FFFFFD FFFFFD")) == h("FFFFFDFD FFFFFDFD")
    assert p2.stuff(h("FFFFFFFD")) == h("FFFFFFFDFD")
    assert p2.stuff(h("FFFFFDFD")) == h("FFFFFDFDFD")
    assert p2.stuff(h("FFFDFF")) == h("FFFDFF")
    assert p2.unstuff(h("FFFFFDFDFD")) == h("FFFFFDFD")


stuffy_bytes = st.lists(
    st.one_of(
        st.binary(max_size=6),
        st.sampled_from([h("FFFFFD"), h("FFFFFDFD"), h("FFFFFD00"), h("FFFD"), h("FF"), h("FD")]),
    ),
    max_size=10,
).map(b"".join)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(stuffy_bytes)
def test_stuffing_round_trip_and_matches_sdk(body: bytes) -> None:
    stuffed = p2.stuff(body)
    assert p2.unstuff(stuffed) == body
    # No header can appear in a stuffed body: every FF FF FD is followed by FD.
    at = stuffed.find(h("FFFFFD"))
    while at >= 0:
        assert stuffed[at + 3 : at + 4] == h("FD")
        at = stuffed.find(h("FFFFFD"), at + 1)
    # dynamixel_sdk's addStuffing / removeStuffing on a whole packet list.
    sdk = Protocol2PacketHandler()
    length = len(body) + 2
    packet = list(p2.HEADER) + [1, length & 0xFF, length >> 8] + list(body) + [0, 0]
    sdk_stuffed = sdk.addStuffing(list(packet))
    assert bytes(sdk_stuffed[7:-2]) == stuffed
    # removeStuffing (4.1.0) compacts in place while it scans, so once it has removed one
    # FD it also removes the second FD of any later "FF FD FD"; compare only outside that.
    first = stuffed.find(h("FFFFFDFD"))
    if first < 0 or stuffed.find(h("FFFDFD"), first + 2) < 0:
        assert bytes(sdk.removeStuffing(list(sdk_stuffed))[7 : 7 + len(body)]) == body


# ------------------------------------------------------------------------ round trips


def split(stream: bytes, sizes: Sequence[int]) -> Iterator[bytes]:
    """Cut ``stream`` into chunks whose sizes cycle through ``sizes``."""
    pos = 0
    k = 0
    while pos < len(stream):
        size = sizes[k % len(sizes)] if sizes else len(stream)
        yield stream[pos : pos + size]
        pos += size
        k += 1


# 0xFF is drawn often: stuffing may straddle the instruction / error byte and the params.
instruction_codes = st.one_of(
    st.just(0xFF), st.integers(0, 255).filter(lambda c: c != Opcode.STATUS)
)
error_bytes = st.one_of(st.just(0xFF), st.integers(0, 255))
servo_ids = st.integers(0, p2.MAX_ID)
any_ids = st.one_of(servo_ids, st.just(ct.BROADCAST_ID))


@st.composite
def packets(draw: st.DrawFn) -> tuple[bytes, p2.Packet]:
    """A valid packet's wire bytes and what the parser must return for it."""
    kind = draw(st.sampled_from(["instruction", "status", "fast"]))
    if kind == "instruction":
        pid, code, params = draw(any_ids), draw(instruction_codes), draw(stuffy_bytes)
        return p2.encode_instruction(pid, code, params), p2.Instruction(pid, code, params)
    if kind == "status":
        pid, err, params = draw(servo_ids), draw(error_bytes), draw(stuffy_bytes)
        return p2.encode_status(pid, err, params), p2.Status(pid, err, params)
    segments = draw(
        st.lists(
            st.tuples(st.integers(0, 255), servo_ids, st.binary(max_size=8)),
            min_size=1,
            max_size=4,
        )
    )
    wire = p2.encode_fast_read_status(segments)
    return wire, p2.Status(ct.BROADCAST_ID, segments[0][0], wire[9:-2])


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(packets(), min_size=1, max_size=6), st.lists(st.integers(1, 40), max_size=5))
def test_round_trip_any_chunking(items: list[tuple[bytes, p2.Packet]], sizes: list[int]) -> None:
    stream = b"".join(wire for wire, _ in items)
    parser = p2.Parser()
    got: list[p2.Packet] = []
    for chunk in split(stream, sizes):
        got += parser.feed(chunk)
    assert got == [packet for _, packet in items]
    assert parser.pending() == 0


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.integers(0, 255), servo_ids, st.binary(max_size=8)), min_size=1))
def test_fast_read_decode_round_trip(segments: list[tuple[int, int, bytes]]) -> None:
    (status,) = p2.Parser().feed(p2.encode_fast_read_status(segments))
    assert isinstance(status, p2.Status)
    decoded = p2.decode_fast_read_status(status, [len(d) for _, _, d in segments])
    assert decoded == [p2.FastReadSegment(*s) for s in segments]


def test_fast_read_decode_rejects_bad_layout() -> None:
    (status,) = p2.Parser().feed(FAST_SYNC_REPLY)
    assert isinstance(status, p2.Status)
    with pytest.raises(p2.PacketFormatError, match="expected"):
        p2.decode_fast_read_status(status, [4, 4])
    with pytest.raises(p2.PacketFormatError, match="ID 3"):
        # Damage the first intermediate CRC: the final CRC (what a host checks) still holds
        # in this hand-made Status, but the segment CRC does not.
        bad = bytearray(status.params)
        bad[5] ^= 0x01
        p2.decode_fast_read_status(p2.Status(status.id, status.error, bytes(bad)), [4, 4, 4])
    with pytest.raises(p2.PacketFormatError, match="0xFE"):
        p2.decode_fast_read_status(p2.Status(1, 0, status.params), [4, 4, 4])


def test_encoders_reject_bad_arguments() -> None:
    with pytest.raises(ValueError, match="253"):
        p2.encode_instruction(0xFD, Opcode.PING)
    with pytest.raises(ValueError, match="ID 1"):
        p2.encode_instruction(1, 0x100)
    with pytest.raises(ValueError, match="ID 7"):
        p2.encode_status(7, 256)
    with pytest.raises(ValueError, match="too long"):
        p2.encode_status(1, 0, bytes(1100))
    with pytest.raises(ValueError, match="254"):
        p2.encode_fast_read_status([(0, ct.BROADCAST_ID, b"")])
    with pytest.raises(ValueError, match="at least one"):
        p2.encode_fast_read_status([])


# ---------------------------------------------------------------------------- parser


def test_parser_skips_garbage_and_keeps_only_a_header_prefix() -> None:
    parser = p2.Parser()
    assert parser.feed(h("00 12 FD FF 34 FF FF")) == []
    assert parser.pending() == 2  # "FF FF" may start a header
    assert parser.feed(h("FD")) == []
    assert parser.pending() == 3
    assert parser.feed(h("00 01 03 00 01 19 4E")) == [p2.Instruction(1, Opcode.PING, b"")]
    assert parser.pending() == 0
    assert parser.feed(h("0102030405")) == []
    assert parser.pending() == 0


def test_parser_reports_crc_error_and_resyncs() -> None:
    good = p2.encode_instruction(1, Opcode.READ, p2.make_read_params(132, 4))
    bad = bytearray(p2.encode_instruction(2, Opcode.WRITE, p2.make_write_params(116, b"\x00\x02")))
    bad[-1] ^= 0x40
    got = p2.Parser().feed(bytes(bad) + good)
    assert got == [
        p2.Corrupt("crc", 2, Opcode.WRITE),
        p2.Instruction(1, Opcode.READ, p2.make_read_params(132, 4)),
    ]


def test_parser_oversized_length_is_garbage_not_a_wait() -> None:
    good = p2.encode_instruction(1, Opcode.PING)
    parser = p2.Parser()
    # LEN = 0x0500 > 1024: skipped at once, the following packet is found without waiting.
    assert parser.feed(h("FFFFFD00 01 0005 02") + good) == [p2.Instruction(1, Opcode.PING, b"")]
    small = p2.Parser(max_length=16)
    long_write = p2.encode_instruction(1, Opcode.WRITE, p2.make_write_params(0, bytes(20)))
    assert small.feed(long_write + good) == [p2.Instruction(1, Opcode.PING, b"")]
    assert small.pending() == 0


def test_parser_rejects_reserved_ids_and_short_length() -> None:
    good = p2.encode_instruction(3, Opcode.ACTION)
    for junk in (h("FFFFFD00 FD 0300"), h("FFFFFD00 FF 0300"), h("FFFFFD00 01 0200")):
        assert p2.Parser().feed(junk + good) == [p2.Instruction(3, Opcode.ACTION, b"")]


def test_parser_malformed_status() -> None:
    frame = p2.HEADER + h("05 0300 55")
    crc = p2.crc16(frame)
    wire = frame + bytes((crc & 0xFF, crc >> 8))
    assert p2.Parser().feed(wire) == [p2.Corrupt("malformed", 5, Opcode.STATUS)]


def test_parser_waits_for_a_damaged_length_then_finds_what_it_swallowed() -> None:
    damaged = bytearray(p2.encode_instruction(1, Opcode.PING))
    damaged[5] = 0x40  # LEN 3 -> 64: the parser waits for 64 bytes
    good = p2.encode_status(1, 0, h("060426"))
    parser = p2.Parser()
    assert parser.feed(bytes(damaged) + good) == []
    assert parser.pending() == len(damaged) + len(good)
    # More traffic completes the bogus frame: CRC error, then the swallowed packet.
    got = parser.feed(good * 5)
    assert got[0] == p2.Corrupt("crc", 1, Opcode.PING)
    assert got[1:] == [p2.Status(1, 0, h("060426"))] * 6
    # Or: the bus goes idle and the partial frame is abandoned.
    parser.reset()
    assert parser.feed(bytes(damaged) + good) == []
    assert parser.idle() == [p2.Status(1, 0, h("060426"))]
    assert parser.pending() == 0


def test_parser_reset() -> None:
    parser = p2.Parser()
    wire = p2.encode_instruction(1, Opcode.PING)
    parser.feed(wire[:5])
    assert parser.pending() == 5
    parser.reset()
    assert parser.pending() == 0
    assert parser.feed(wire[5:]) == []
    assert parser.feed(wire) == [p2.Instruction(1, Opcode.PING, b"")]


def test_parser_throughput_is_reasonable() -> None:
    # 3000 status packets (about 45 kB of bus traffic) in small chunks: far below a second
    # on any machine; the bound is generous because the test machine is shared.
    import time

    wire = p2.encode_status(1, 0, h("A6000000"))
    stream = wire * 3000
    parser = p2.Parser()
    start = time.perf_counter()
    count = sum(len(parser.feed(chunk)) for chunk in split(stream, [7, 13, 64]))
    elapsed_s = time.perf_counter() - start
    assert count == 3000
    assert elapsed_s < 5.0


# ----------------------------------------------------------------------------- fuzz


@st.composite
def damaged_streams(draw: st.DrawFn) -> tuple[bytes, list[p2.Packet], int]:
    """Valid packets with garbage, truncations and byte flips interleaved.

    Returns the stream, the packets that are intact (in order), and how many packets were
    damaged.
    """
    items = draw(st.lists(packets(), min_size=1, max_size=8))
    stream = bytearray()
    intact: list[p2.Packet] = []
    damaged = 0
    for wire, packet in items:
        stream += draw(st.one_of(st.just(b""), st.binary(max_size=12), stuffy_bytes))
        action = draw(st.sampled_from(["keep", "keep", "flip", "truncate"]))
        if action == "keep":
            stream += wire
            intact.append(packet)
        elif action == "flip":
            at = draw(st.integers(0, len(wire) - 1))
            mask = draw(st.integers(1, 255))
            flipped = bytearray(wire)
            flipped[at] ^= mask
            stream += flipped
            damaged += 1
        else:
            stream += wire[: draw(st.integers(0, len(wire) - 1))]
            damaged += 1
    stream += draw(st.binary(max_size=12))
    return bytes(stream), intact, damaged


@settings(max_examples=200, deadline=None, derandomize=True)
@given(damaged_streams(), st.lists(st.integers(1, 40), max_size=5))
def test_fuzz_damage_never_yields_a_wrong_packet(
    case: tuple[bytes, list[p2.Packet], int], sizes: list[int]
) -> None:
    stream, intact, _ = case
    parser = p2.Parser()
    got: list[p2.Packet] = []
    for chunk in split(stream, sizes):
        got += parser.feed(chunk)
        assert parser.pending() <= 7 + p2.MAX_LENGTH
    got += parser.idle()
    assert parser.pending() == 0
    valid = [g for g in got if not isinstance(g, p2.Corrupt)]
    # Every intact packet is found, in order. Anything else that passes as valid is a frame
    # that really is on the wire with a matching CRC (the bytes after a truncated packet
    # may complete it by chance): never a wrong decoding of damaged bytes.
    rest = iter(valid)
    assert all(any(g == want for g in rest) for want in intact)
    for g in valid:
        assert _wire_of(g) in stream


def _wire_of(packet: p2.Packet) -> bytes:
    """The wire bytes the parser decoded ``packet`` from."""
    if isinstance(packet, p2.Instruction):
        return p2.encode_instruction(packet.id, packet.instruction, packet.params)
    assert isinstance(packet, p2.Status)
    if packet.id == ct.BROADCAST_ID:  # a fast read reply: no byte stuffing
        length = len(packet.params) + 4
        head = p2.HEADER + bytes((packet.id, length & 0xFF, length >> 8, Opcode.STATUS))
        return head + bytes((packet.error,)) + packet.params
    return p2.encode_status(packet.id, packet.error, packet.params)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.binary(max_size=600), st.lists(st.integers(1, 64), max_size=5))
def test_fuzz_random_bytes(noise: bytes, sizes: list[int]) -> None:
    parser = p2.Parser()
    for chunk in split(noise, sizes):
        for packet in parser.feed(chunk):
            assert isinstance(packet, p2.Instruction | p2.Status | p2.Corrupt)
    parser.idle()
    assert parser.pending() == 0


# ------------------------------------------------------------------ parameter blocks


def test_parse_golden_parameter_blocks() -> None:
    params = {g[0]: g[3] for g in GOLDEN_INSTRUCTIONS}
    assert p2.parse_read(params["#read-0x02"]) == (132, 4)
    assert p2.parse_write(params["#write-0x03"]) == p2.WriteParams(116, h("00020000"))
    assert p2.parse_sync_read(params["#sync-read-0x82"]) == (132, 4, [1, 2])
    assert p2.parse_sync_read(params["#fast-sync-read-0x8a"]).ids == [3, 7, 4]
    sync_write = p2.parse_sync_write(params["#sync-write-0x83"])
    assert sync_write.address == 116
    assert sync_write.length == 4
    assert sync_write.items == [(1, h("96000000")), (2, h("AA000000"))]
    assert p2.parse_bulk_read(params["#bulk-read-0x92"]) == [(1, 144, 2), (2, 146, 1)]
    assert p2.parse_bulk_write(params["#bulk-write-0x93"]) == [
        p2.BulkWriteEntry(1, 32, h("A000")),
        p2.BulkWriteEntry(2, 31, h("50")),
    ]


@pytest.mark.parametrize(
    ("parse", "params"),
    [
        (p2.parse_read, h("840004")),
        (p2.parse_read, h("8400040000")),
        (p2.parse_write, h("7400")),
        (p2.parse_sync_read, h("84000400")),
        (p2.parse_sync_write, h("740004")),
        (p2.parse_sync_write, h("74000400")),
        (p2.parse_sync_write, h("74000400 01 960000")),
        (p2.parse_sync_write, h("74000000 01 02")),
        (p2.parse_bulk_read, b""),
        (p2.parse_bulk_read, h("0190000200 02")),
        (p2.parse_bulk_write, b""),
        (p2.parse_bulk_write, h("01200002")),
        (p2.parse_bulk_write, h("0120000200 A0")),
        (p2.parse_bulk_write, h("0120000000")),
    ],
)
def test_parse_rejects_malformed_blocks(parse: object, params: bytes) -> None:
    assert callable(parse)
    with pytest.raises(p2.PacketFormatError):
        parse(params)


u16 = st.integers(0, 0xFFFF)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(
    u16,
    st.integers(1, 8),
    st.lists(servo_ids, min_size=1, max_size=6),
    st.data(),
)
def test_parameter_block_round_trips(
    address: int, length: int, ids: list[int], data: st.DataObject
) -> None:
    blobs = [data.draw(st.binary(min_size=length, max_size=length)) for _ in ids]
    assert p2.parse_read(p2.make_read_params(address, length)) == (address, length)
    assert p2.parse_write(p2.make_write_params(address, blobs[0])) == (address, blobs[0])
    assert p2.parse_sync_read(p2.make_sync_read_params(address, length, ids)) == (
        address,
        length,
        ids,
    )
    items = list(zip(ids, blobs, strict=True))
    assert p2.parse_sync_write(p2.make_sync_write_params(address, length, items)) == (
        address,
        length,
        items,
    )
    reads = [(i, (address + k) & 0xFFFF, length + k) for k, i in enumerate(ids)]
    assert p2.parse_bulk_read(p2.make_bulk_read_params(reads)) == reads
    writes = [(i, address, blob) for i, blob in zip(ids, blobs, strict=True)]
    assert p2.parse_bulk_write(p2.make_bulk_write_params(writes)) == writes


# ------------------------------------------------------- cross-check with dynamixel_sdk


class FakePort:
    """The part of dynamixel_sdk's PortHandler the packet handler uses, without a port.

    ``writePort`` records what the SDK sends; ``readPort`` serves ``rx``. A read that finds
    ``rx`` empty counts as a timeout, so the SDK never spins.
    """

    def __init__(self) -> None:
        self.is_using = False
        self.rx = bytearray()
        self.tx: list[bytes] = []

    def writePort(self, packet: list[int]) -> int:
        self.tx.append(bytes(packet))
        return len(packet)

    def readPort(self, length: int) -> bytes:
        data = bytes(self.rx[:length])
        del self.rx[:length]
        return data

    def clearPort(self) -> None:
        pass

    def setPacketTimeout(self, packet_length: int) -> None:
        pass

    def setPacketTimeoutMillis(self, msec: float) -> None:
        pass

    def isPacketTimeout(self) -> bool:
        return not self.rx

    def getBaudRate(self) -> int:
        return 1_000_000


def only(packets: list[p2.Packet]) -> p2.Packet:
    assert len(packets) == 1, packets
    return packets[0]


def test_sdk_ping_read_write_agree_with_us() -> None:
    ph = PacketHandler(2.0)
    port = FakePort()
    port.rx += p2.encode_status(1, 0, h("060426"))
    model, result, error = ph.ping(port, 1)
    assert (model, result, error) == (1030, COMM_SUCCESS, 0)
    assert port.tx[-1] == p2.encode_instruction(1, Opcode.PING)

    port.rx += p2.encode_status(1, 0, (166).to_bytes(4, "little"))
    assert ph.read4ByteTxRx(port, 1, 132) == (166, COMM_SUCCESS, 0)
    assert only(p2.Parser().feed(port.tx[-1])) == p2.Instruction(
        1, Opcode.READ, p2.make_read_params(132, 4)
    )

    port.rx += p2.encode_status(1, ct.ErrorNumber.DATA_LIMIT | ct.ALERT_BIT)
    assert ph.write4ByteTxRx(port, 1, 116, 512) == (COMM_SUCCESS, 0x86)
    assert port.tx[-1] == p2.encode_instruction(
        1, Opcode.WRITE, p2.make_write_params(116, (512).to_bytes(4, "little"))
    )

    for call, code, params in [
        (lambda: ph.reboot(port, 1), Opcode.REBOOT, b""),
        (lambda: ph.factoryReset(port, 1, 0x01), Opcode.FACTORY_RESET, h("01")),
        (lambda: ph.clearMultiTurn(port, 1), Opcode.CLEAR, h("0144584C22")),
        (lambda: ph.regWriteTxRx(port, 1, 104, 4, [200, 0, 0, 0]), Opcode.REG_WRITE, None),
    ]:
        port.rx += p2.encode_status(1, 0)
        call()
        sent = only(p2.Parser().feed(port.tx[-1]))
        assert isinstance(sent, p2.Instruction)
        assert (sent.id, sent.instruction) == (1, code)
        if params is not None:
            assert sent.params == params
    assert port.rx == b""


def test_sdk_reads_our_stuffed_status() -> None:
    ph = PacketHandler(2.0)
    port = FakePort()
    value = 0xFDFFFF00  # little-endian bytes 00 FF FF FD: needs stuffing
    wire = p2.encode_status(1, 0, value.to_bytes(4, "little"))
    assert h("FFFFFDFD") in wire
    port.rx += wire
    assert ph.read4ByteTxRx(port, 1, 132) == (value, COMM_SUCCESS, 0)


def test_sdk_does_not_stuff_what_it_sends() -> None:
    # dynamixel_sdk 4.1.0 (Python) discards the result of addStuffing when stuffing changes
    # the length, so it sends FF FF FD unstuffed (LEN and CRC computed without stuffing).
    # Our parser still decodes it, since FF FF FD not followed by FD is left alone.
    ph = PacketHandler(2.0)
    port = FakePort()
    port.rx += p2.encode_status(1, 0)
    data = (0xFDFFFF00).to_bytes(4, "little")
    ph.write4ByteTxRx(port, 1, 116, 0xFDFFFF00)
    sent = port.tx[-1]
    assert sent != p2.encode_instruction(1, Opcode.WRITE, p2.make_write_params(116, data))
    assert h("FFFFFD") in sent and h("FFFFFDFD") not in sent
    assert only(p2.Parser().feed(sent)) == p2.Instruction(
        1, Opcode.WRITE, p2.make_write_params(116, data)
    )


def test_sdk_broadcast_ping_reads_our_statuses() -> None:
    ph = PacketHandler(2.0)
    port = FakePort()
    port.rx += p2.encode_status(1, 0, h("060426")) + p2.encode_status(2, 0, h("4C0426"))
    found, result = ph.broadcastPing(port)
    assert result == COMM_SUCCESS
    assert found == {1: [1030, 0x26], 2: [1100, 0x26]}
    assert port.tx[-1] == p2.encode_instruction(ct.BROADCAST_ID, Opcode.PING)


def test_sdk_fast_sync_read_accepts_our_reply() -> None:
    ph = PacketHandler(2.0)
    port = FakePort()
    group = GroupSyncRead(port, ph, 132, 4)
    for servo_id in (3, 7, 4):
        assert group.addParam(servo_id)
    port.rx += p2.encode_fast_read_status(FAST_SYNC_SEGMENTS)
    assert group.fastSyncRead() == COMM_SUCCESS
    assert [group.getData(i, 132, 4) for i in (3, 7, 4)] == [166, 2079, 1023]
    sent = only(p2.Parser().feed(port.tx[-1]))
    assert sent == p2.Instruction(
        ct.BROADCAST_ID, Opcode.FAST_SYNC_READ, p2.make_sync_read_params(132, 4, [3, 7, 4])
    )
    assert port.tx[-1] == GOLDEN_INSTRUCTIONS[12][4]


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    st.lists(servo_ids, min_size=1, max_size=6, unique=True),
    st.integers(1, 8),
    st.data(),
)
def test_sdk_fast_sync_read_accepts_random_replies(
    ids: list[int], length: int, data: st.DataObject
) -> None:
    ph = PacketHandler(2.0)
    port = FakePort()
    group = GroupSyncRead(port, ph, 100, length)
    for servo_id in ids:
        group.addParam(servo_id)
    # Data may contain FF FF FD: fast replies are never stuffed, and the SDK does not unstuff.
    blobs = [data.draw(stuffy_bytes.map(lambda b: (b + bytes(8))[:length])) for _ in ids]
    port.rx += p2.encode_fast_read_status(
        [(0, i, blob) for i, blob in zip(ids, blobs, strict=True)]
    )
    assert group.fastSyncRead() == COMM_SUCCESS
    for servo_id, blob in zip(ids, blobs, strict=True):
        assert bytes(group.data_dict[servo_id]) == blob


def test_sdk_fast_bulk_read_accepts_our_reply() -> None:
    ph = PacketHandler(2.0)
    port = FakePort()
    group = GroupBulkRead(port, ph)
    group.addParam(3, 132, 4)
    group.addParam(7, 124, 2)
    group.addParam(4, 146, 1)
    port.rx += p2.encode_fast_read_status(FAST_BULK_SEGMENTS)
    assert group.fastBulkRead() == COMM_SUCCESS
    assert group.getData(3, 132, 4) == 166
    assert group.getData(7, 124, 2) == 421
    assert group.getData(4, 146, 1) == 31
    assert port.tx[-1] == p2.encode_instruction(
        ct.BROADCAST_ID, Opcode.FAST_BULK_READ, FAST_BULK_PARAMS
    )


def test_sdk_group_packets_decode_with_our_parsers() -> None:
    ph = PacketHandler(2.0)
    port = FakePort()
    sync_write = GroupSyncWrite(port, ph, 116, 4)
    sync_write.addParam(1, [0x96, 0, 0, 0])
    sync_write.addParam(2, [0xAA, 0, 0, 0])
    sync_write.txPacket()
    assert port.tx[-1] == GOLDEN_INSTRUCTIONS[11][4]

    bulk_write = GroupBulkWrite(port, ph)
    bulk_write.addParam(1, 32, 2, [0xA0, 0x00])
    bulk_write.addParam(2, 31, 1, [0x50])
    bulk_write.txPacket()
    assert port.tx[-1] == GOLDEN_INSTRUCTIONS[14][4]

    sync_read = GroupSyncRead(port, ph, 132, 4)
    sync_read.addParam(1)
    sync_read.addParam(2)
    sync_read.txPacket()
    sent = only(p2.Parser().feed(port.tx[-1]))
    assert isinstance(sent, p2.Instruction)
    assert sent.instruction == Opcode.SYNC_READ
    assert p2.parse_sync_read(sent.params) == (132, 4, [1, 2])
    # The plain Sync Read replies are one ordinary status per servo.
    port.rx += GOLDEN_STATUSES[2][4] + GOLDEN_STATUSES[4][4]
    assert sync_read.rxPacket() == COMM_SUCCESS
    assert [sync_read.getData(i, 132, 4) for i in (1, 2)] == [166, 2079]

    bulk_read = GroupBulkRead(port, ph)
    bulk_read.addParam(1, 144, 2)
    bulk_read.addParam(2, 146, 1)
    bulk_read.txPacket()
    assert port.tx[-1] == GOLDEN_INSTRUCTIONS[13][4]
