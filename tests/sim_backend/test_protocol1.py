"""Protocol 1.0 codec and parser: e-manual golden packets, round trips, SDK cross-checks, fuzz.

Golden packets are copied from the ROBOTIS e-manual, "Protocol 1.0",
https://emanual.robotis.com/docs/en/dxl/protocol1/ (section named in each case).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import pytest
from dynamixel_sdk import COMM_SUCCESS, GroupBulkRead, GroupSyncWrite, PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.drivers import control_tables as ct
from foveate.sim_backend import protocol1 as p1
from foveate.sim_backend.instructions import Opcode


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# (e-manual section, id, instruction, params, wire)
GOLDEN_INSTRUCTIONS: list[tuple[str, int, int, bytes, bytes]] = [
    ("#instruction-checksum", 1, Opcode.WRITE, h("0C64AA"), h("FFFF 01 05 03 0C64AA DC")),
    ("#ping", 1, Opcode.PING, b"", h("FFFF 01 02 01 FB")),
    ("#read", 1, Opcode.READ, h("2B01"), h("FFFF 01 04 02 2B01 CC")),
    ("#write", 0xFE, Opcode.WRITE, h("0301"), h("FFFF FE 04 03 0301 F6")),
    ("#reg-write", 1, Opcode.REG_WRITE, h("1EF401"), h("FFFF 01 05 04 1EF401 E2")),
    ("#action", 0xFE, Opcode.ACTION, b"", h("FFFF FE 02 05 FA")),
    ("#factory-reset", 0, Opcode.FACTORY_RESET, b"", h("FFFF 00 02 06 F7")),
    (
        "#sync-write",
        0xFE,
        Opcode.SYNC_WRITE,
        h("1E04 00 10005001 01 20026003"),
        h("FFFF FE 0E 83 1E04 00 10005001 01 20026003 67"),
    ),
    (
        "#bulk-read",
        0xFE,
        Opcode.BULK_READ,
        h("00 02011E 020224"),
        h("FFFF FE 09 92 00 02011E 020224 1D"),
    ),
]

# (e-manual section, id, error, params, wire)
GOLDEN_STATUSES: list[tuple[str, int, int, bytes, bytes]] = [
    (
        "#error",
        1,
        ct.Protocol1ErrorBit.OVERLOAD | ct.Protocol1ErrorBit.OVERHEATING,
        b"",
        h("FFFF 01 02 24 D8"),
    ),
    ("#ping", 1, 0, b"", h("FFFF 01 02 00 FC")),
    ("#read", 1, 0, h("20"), h("FFFF 01 03 00 20 DB")),
    ("#factory-reset", 0, 0, b"", h("FFFF 00 02 00 FD")),
    ("#bulk-read ID 1", 1, 0, h("0080"), h("FFFF 01 04 00 0080 7A")),
    ("#bulk-read ID 2", 2, 0, h("0080"), h("FFFF 02 04 00 0080 79")),
]


@pytest.mark.parametrize(
    ("section", "packet_id", "instruction", "params", "wire"),
    GOLDEN_INSTRUCTIONS,
    ids=[g[0] for g in GOLDEN_INSTRUCTIONS],
)
def test_golden_instruction(
    section: str, packet_id: int, instruction: int, params: bytes, wire: bytes
) -> None:
    assert p1.encode_instruction(packet_id, instruction, params) == wire
    assert p1.Parser().feed(wire) == [p1.Instruction(packet_id, instruction, params)]


@pytest.mark.parametrize(
    ("section", "packet_id", "error", "params", "wire"),
    GOLDEN_STATUSES,
    ids=[g[0] for g in GOLDEN_STATUSES],
)
def test_golden_status(
    section: str, packet_id: int, error: int, params: bytes, wire: bytes
) -> None:
    assert p1.encode_status(packet_id, error, params) == wire
    assert p1.Parser("status").feed(wire) == [p1.Status(packet_id, error, params)]


def test_checksum_example() -> None:
    # "#instruction-checksum": ~(0x01 + 0x05 + 0x03 + 0x0C + 0x64 + 0xAA) = ~0x123 -> 0xDC
    assert p1.checksum(h("0105030C64AA")) == 0xDC
    assert p1.checksum(b"") == 0xFF


def test_parse_golden_parameter_blocks() -> None:
    params = {g[0]: g[3] for g in GOLDEN_INSTRUCTIONS}
    assert p1.parse_read(params["#read"]) == (0x2B, 1)
    assert p1.parse_write(params["#write"]) == p1.WriteParams(3, h("01"))
    sync = p1.parse_sync_write(params["#sync-write"])
    assert (sync.address, sync.length) == (30, 4)
    assert sync.items == [(0, h("10005001")), (1, h("20026003"))]
    assert p1.parse_bulk_read(params["#bulk-read"]) == [(1, 30, 2), (2, 36, 2)]
    assert p1.parse_bulk_read(params["#bulk-read"])[0].address == 30


@pytest.mark.parametrize(
    ("parse", "params"),
    [
        (p1.parse_read, h("2B")),
        (p1.parse_read, h("2B0100")),
        (p1.parse_write, h("03")),
        (p1.parse_sync_write, h("1E")),
        (p1.parse_sync_write, h("1E04")),
        (p1.parse_sync_write, h("1E04 00 100050")),
        (p1.parse_sync_write, h("1E00 00 01")),
        (p1.parse_bulk_read, h("00")),
        (p1.parse_bulk_read, h("00 0201")),
    ],
)
def test_parse_rejects_malformed_blocks(parse: object, params: bytes) -> None:
    assert callable(parse)
    with pytest.raises(p1.PacketFormatError):
        parse(params)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(
    st.integers(0, 255),
    st.integers(1, 8),
    st.lists(st.integers(0, p1.MAX_ID), min_size=1, max_size=6),
    st.data(),
)
def test_parameter_block_round_trips(
    address: int, length: int, ids: list[int], data: st.DataObject
) -> None:
    blobs = [data.draw(st.binary(min_size=length, max_size=length)) for _ in ids]
    assert p1.parse_read(p1.make_read_params(address, length)) == (address, length)
    assert p1.parse_write(p1.make_write_params(address, blobs[0])) == (address, blobs[0])
    items = list(zip(ids, blobs, strict=True))
    assert p1.parse_sync_write(p1.make_sync_write_params(address, length, items)) == (
        address,
        length,
        items,
    )
    reads = [(i, (address + k) & 0xFF, length + k) for k, i in enumerate(ids)]
    assert p1.parse_bulk_read(p1.make_bulk_read_params(reads)) == reads


def test_encoders_reject_bad_arguments() -> None:
    with pytest.raises(ValueError, match="255"):
        p1.encode_instruction(0xFF, Opcode.PING)
    with pytest.raises(ValueError, match="ID 254"):
        p1.encode_status(0xFE, 0)
    with pytest.raises(ValueError, match="ID 1"):
        p1.encode_status(1, 0x80)
    with pytest.raises(ValueError, match="too long"):
        p1.encode_instruction(1, Opcode.WRITE, bytes(250))
    with pytest.raises(ValueError, match="ID 2"):
        p1.make_sync_write_params(30, 2, [(2, b"\x00")])


# --------------------------------------------------------------------------- parser


def split(stream: bytes, sizes: Sequence[int]) -> Iterator[bytes]:
    """Cut ``stream`` into chunks whose sizes cycle through ``sizes``."""
    pos = 0
    k = 0
    while pos < len(stream):
        size = sizes[k % len(sizes)] if sizes else len(stream)
        yield stream[pos : pos + size]
        pos += size
        k += 1


def test_parser_skips_garbage_and_extra_header_bytes() -> None:
    parser = p1.Parser()
    assert parser.feed(h("00 12 FF 34 FF")) == []
    assert parser.pending() == 1
    assert parser.feed(h("FF FF 01 02 01 FB")) == [p1.Instruction(1, Opcode.PING, b"")]
    assert parser.pending() == 0


def test_parser_reports_checksum_error_and_resyncs() -> None:
    bad = bytearray(p1.encode_instruction(3, Opcode.READ, h("2402")))
    bad[5] ^= 0x10
    good = p1.encode_instruction(1, Opcode.PING)
    assert p1.Parser().feed(bytes(bad) + good) == [
        p1.Corrupt("checksum", 3, Opcode.READ),
        p1.Instruction(1, Opcode.PING, b""),
    ]


def test_parser_modes_and_limits() -> None:
    status = p1.encode_status(1, 0, h("20"))
    # The same bytes are an instruction to one side and a status to the other.
    assert p1.Parser().feed(status) == [p1.Instruction(1, 0, h("20"))]
    assert p1.Parser("status").feed(status) == [p1.Status(1, 0, h("20"))]
    # A status parser rejects error bytes with bit 7 set and the broadcast ID.
    for junk in (h("FFFF 01 02 80 7C"), h("FFFF FE 02 00 FF")):
        assert p1.Parser("status").feed(junk + status) == [p1.Status(1, 0, h("20"))]
    # LEN above max_length (or below 2) is garbage: no waiting.
    small = p1.Parser(max_length=8)
    long_write = p1.encode_instruction(1, Opcode.WRITE, bytes(10))
    ping = p1.encode_instruction(1, Opcode.PING)
    assert small.feed(long_write + ping) == [p1.Instruction(1, Opcode.PING, b"")]
    assert p1.Parser().feed(h("FFFF 01 01") + ping) == [p1.Instruction(1, Opcode.PING, b"")]
    with pytest.raises(ValueError, match="mode"):
        p1.Parser("both")  # type: ignore[arg-type]


def test_parser_idle_and_reset() -> None:
    ping = p1.encode_instruction(1, Opcode.PING)
    damaged = bytearray(p1.encode_instruction(2, Opcode.READ, h("2402")))
    damaged[3] = 0x30  # LEN 4 -> 48
    parser = p1.Parser()
    assert parser.feed(bytes(damaged) + ping) == []
    assert parser.pending() == len(damaged) + len(ping)
    assert parser.idle() == [p1.Instruction(1, Opcode.PING, b"")]
    assert parser.pending() == 0
    parser.feed(ping[:3])
    parser.reset()
    assert parser.pending() == 0
    assert parser.feed(ping[3:]) == []


param_bytes = st.binary(max_size=20)


@st.composite
def packets(draw: st.DrawFn, no_ff: bool = False) -> tuple[bytes, p1.Instruction]:
    pid = draw(st.integers(0, 0xFE))
    code = draw(st.integers(0, 0xFE if no_ff else 0xFF))
    params = draw(param_bytes)
    if no_ff:
        params = params.replace(b"\xff", b"\x7f")
    return p1.encode_instruction(pid, code, params), p1.Instruction(pid, code, params)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(packets(), min_size=1, max_size=6), st.lists(st.integers(1, 20), max_size=5))
def test_round_trip_any_chunking(
    items: list[tuple[bytes, p1.Instruction]], sizes: list[int]
) -> None:
    stream = b"".join(wire for wire, _ in items)
    parser = p1.Parser()
    got: list[p1.Packet] = []
    for chunk in split(stream, sizes):
        got += parser.feed(chunk)
    assert got == [packet for _, packet in items]
    assert parser.pending() == 0


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.integers(0, p1.MAX_ID), st.integers(0, 0x7F), param_bytes)
def test_status_round_trip(pid: int, error: int, params: bytes) -> None:
    assert p1.Parser("status").feed(p1.encode_status(pid, error, params)) == [
        p1.Status(pid, error, params)
    ]


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    st.lists(
        st.tuples(
            packets(no_ff=True),
            st.binary(max_size=8).map(lambda b: b.replace(b"\xff", b"\x00")),
            st.booleans(),
            st.integers(0, 255),
            st.integers(1, 254),
        ),
        min_size=1,
        max_size=8,
    ),
    st.lists(st.integers(1, 20), max_size=5),
)
def test_fuzz_single_byte_damage(
    items: list[tuple[tuple[bytes, p1.Instruction], bytes, bool, int, int]], sizes: list[int]
) -> None:
    # Protocol 1.0 has no byte stuffing and an 8-bit checksum, so the guarantees are weaker
    # than for 2.0 (see the module docstring). With no 0xFF inside parameters or garbage and
    # damage that neither hits the LEN byte nor creates a 0xFF, they are exact: a damaged
    # packet is never returned as valid and every intact packet is found.
    stream = bytearray()
    intact: list[p1.Instruction] = []
    for (wire, packet), garbage, damage, at, mask in items:
        stream += garbage
        if not damage:
            stream += wire
            intact.append(packet)
            continue
        flipped = bytearray(wire)
        at %= len(wire)
        if at == 3:  # the LEN byte
            at = 4
        flipped[at] ^= mask
        if flipped[at] == 0xFF:
            flipped[at] ^= 0x01
        if flipped == wire:
            flipped[at] ^= 0x02
        stream += flipped
    parser = p1.Parser()
    got: list[p1.Packet] = []
    for chunk in split(bytes(stream), sizes):
        got += parser.feed(chunk)
    got += parser.idle()
    assert [g for g in got if not isinstance(g, p1.Corrupt)] == intact


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.binary(max_size=600), st.lists(st.integers(1, 64), max_size=5), st.booleans())
def test_fuzz_random_bytes(noise: bytes, sizes: list[int], status: bool) -> None:
    parser = p1.Parser("status" if status else "instruction")
    for chunk in split(noise, sizes):
        for packet in parser.feed(chunk):
            assert isinstance(packet, p1.Instruction | p1.Status | p1.Corrupt)
        assert parser.pending() <= 4 + p1.MAX_LENGTH
    parser.idle()
    assert parser.pending() == 0


# ------------------------------------------------------- cross-check with dynamixel_sdk


class FakePort:
    """The part of dynamixel_sdk's PortHandler the packet handler uses, without a port."""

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

    def isPacketTimeout(self) -> bool:
        return not self.rx


def test_sdk_ping_read_write_agree_with_us() -> None:
    ph = PacketHandler(1.0)
    port = FakePort()
    # SDK ping = PING, then READ of the model number (address 0, 2 bytes).
    port.rx += p1.encode_status(1, 0) + p1.encode_status(1, 0, (12).to_bytes(2, "little"))
    assert ph.ping(port, 1) == (12, COMM_SUCCESS, 0)
    assert port.tx[0] == h("FFFF 01 02 01 FB")
    assert p1.Parser().feed(port.tx[1]) == [p1.Instruction(1, Opcode.READ, h("0002"))]

    port.rx += p1.encode_status(1, 0, h("20"))
    assert ph.read1ByteTxRx(port, 1, 0x2B) == (0x20, COMM_SUCCESS, 0)
    assert port.tx[-1] == h("FFFF 01 04 02 2B01 CC")

    port.rx += p1.encode_status(1, ct.Protocol1ErrorBit.ANGLE_LIMIT)
    assert ph.write2ByteTxRx(port, 1, 30, 0x1F4) == (COMM_SUCCESS, ct.Protocol1ErrorBit.ANGLE_LIMIT)
    assert port.tx[-1] == p1.encode_instruction(1, Opcode.WRITE, h("1EF401"))

    port.rx += p1.encode_status(1, 0)
    assert ph.regWriteTxRx(port, 1, 30, 2, [0xF4, 0x01]) == (COMM_SUCCESS, 0)
    assert port.tx[-1] == h("FFFF 01 05 04 1EF401 E2")
    assert port.rx == b""


def test_sdk_group_sync_write_and_bulk_read() -> None:
    ph = PacketHandler(1.0)
    port = FakePort()
    sync = GroupSyncWrite(port, ph, 30, 4)
    sync.addParam(0, [0x10, 0x00, 0x50, 0x01])
    sync.addParam(1, [0x20, 0x02, 0x60, 0x03])
    assert sync.txPacket() == COMM_SUCCESS
    assert port.tx[-1] == GOLDEN_INSTRUCTIONS[7][4]

    bulk = GroupBulkRead(port, ph)
    bulk.addParam(1, 30, 2)
    bulk.addParam(2, 36, 2)
    # dynamixel_sdk 4.1.0: GroupBulkRead.txPacket() passes a fast-read flag that
    # Protocol1PacketHandler.bulkReadTx() does not take (TypeError), so send its parameters
    # the way txPacket() would.
    bulk.is_param_changed = True
    bulk.makeParam()
    assert ph.bulkReadTx(port, bulk.param, len(bulk.param)) == COMM_SUCCESS
    assert port.tx[-1] == GOLDEN_INSTRUCTIONS[8][4]
    (sent,) = p1.Parser().feed(port.tx[-1])
    assert isinstance(sent, p1.Instruction)
    assert p1.parse_bulk_read(sent.params) == [(1, 30, 2), (2, 36, 2)]
    port.rx += p1.encode_status(1, 0, h("0080")) + p1.encode_status(2, 0, h("3412"))
    assert bulk.rxPacket() == COMM_SUCCESS
    assert bulk.getData(1, 30, 2) == 0x8000
    assert bulk.getData(2, 36, 2) == 0x1234
