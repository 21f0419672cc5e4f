"""The port handler: the FTDI latency timer check, and its reads on a descriptor."""

from __future__ import annotations

import logging
import os
import termios
import threading
import time
import tty
from collections.abc import Iterator
from pathlib import Path

import pytest
from dynamixel_sdk import PacketHandler as SdkPacketHandler
from dynamixel_sdk.protocol2_packet_handler import Protocol2PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.drivers.dynamixel_port import (
    FastProtocol2PacketHandler,
    PortError,
    PortHandler,
    ftdi_latency_ms,
    packet_handler,
    warn_if_slow_latency,
)


def _fake_sysfs(tmp_path: Path, value: str) -> tuple[Path, Path]:
    dev = tmp_path / "dev"
    dev.mkdir()
    (dev / "ttyUSB3").touch()
    link = dev / "dynamixel0"
    link.symlink_to(dev / "ttyUSB3")
    sysfs = tmp_path / "sys"
    (sysfs / "ttyUSB3").mkdir(parents=True)
    (sysfs / "ttyUSB3" / "latency_timer").write_text(value)
    return link, sysfs


def test_latency_timer_read_through_symlinks(tmp_path: Path) -> None:
    link, sysfs = _fake_sysfs(tmp_path, "16\n")
    assert ftdi_latency_ms(str(link), sysfs) == 16
    assert ftdi_latency_ms("socket://127.0.0.1:9", sysfs) is None
    assert ftdi_latency_ms("/dev/pts/3", sysfs) is None


def test_warns_above_one_ms_only(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    link, sysfs = _fake_sysfs(tmp_path, "16")
    with caplog.at_level(logging.WARNING):
        assert warn_if_slow_latency(str(link), sysfs) == 16
    assert "latency_timer is 16 ms" in caplog.text
    caplog.clear()
    (sysfs / "ttyUSB3" / "latency_timer").write_text("1")
    with caplog.at_level(logging.WARNING):
        assert warn_if_slow_latency(str(link), sysfs) == 1
    assert caplog.text == ""


def test_unopenable_port_names_the_port() -> None:
    port = PortHandler("/dev/does-not-exist-42")
    with pytest.raises(PortError, match="does-not-exist-42"):
        port.openPort()


# --- the descriptor path, over a real pty -----------------------------------------------


@pytest.fixture
def pty_port() -> Iterator[tuple[PortHandler, int]]:
    """A PortHandler opened on a pty's device side, and the master descriptor (the "bus")."""
    master, slave = os.openpty()
    tty.setraw(master)
    port = PortHandler(os.ttyname(slave), latency_ms=1.0)
    port.setBaudRate(1_000_000)
    assert port._fd is not None  # the descriptor fast path
    try:
        yield port, master
    finally:
        port.closePort()
        os.close(master)
        os.close(slave)


def _count_reads(port: PortHandler, monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The sizes of the reads the handler makes on its descriptor from now on."""
    calls: list[int] = []
    real = os.read

    def counting(fd: int, n: int) -> bytes:
        if fd == port._fd:
            calls.append(n)
        return real(fd, n)

    monkeypatch.setattr("foveate.drivers.dynamixel_port.os.read", counting)
    return calls


def test_a_reply_is_handed_out_as_asked_from_one_read(
    pty_port: tuple[PortHandler, int], monkeypatch: pytest.MonkeyPatch
) -> None:
    port, bus = pty_port
    reads = _count_reads(port, monkeypatch)
    port.writePort([1, 2, 3])
    assert os.read(bus, 3) == b"\x01\x02\x03"
    os.write(bus, bytes(range(29)))
    port.setPacketTimeout(29)
    assert port.readPort(11) == bytes(range(11))
    assert port.readPort(18) == bytes(range(11, 29))  # kept from the first read
    assert len(reads) == 1
    port.setPacketTimeout(1)
    assert port.readPort(4) == b""  # nothing more: the deadline passes


def test_the_first_read_after_a_request_waits_for_the_reply(
    pty_port: tuple[PortHandler, int], monkeypatch: pytest.MonkeyPatch
) -> None:
    port, bus = pty_port
    reads = _count_reads(port, monkeypatch)
    port.writePort([0xFF])
    os.read(bus, 1)
    timer = threading.Timer(0.02, os.write, (bus, b"\xaa\xbb"))
    timer.start()
    try:
        port.setPacketTimeout(2)
        port.packet_timeout = 2000.0  # ms: the reply comes late, in another thread
        assert port.readPort(2) == b"\xaa\xbb"
    finally:
        timer.join()
    assert len(reads) == 1  # no read before the reply could be there


def test_clear_port_discards_what_was_kept(pty_port: tuple[PortHandler, int]) -> None:
    port, bus = pty_port
    os.write(bus, b"abcdef")
    time.sleep(0.01)
    port.setPacketTimeout(6)
    assert port.readPort(2) == b"ab"
    os.write(bus, b"gh")
    time.sleep(0.01)
    port.clearPort()  # "cdef" kept and "gh" in the kernel: both stale
    os.write(bus, b"XY")
    port.setPacketTimeout(2)
    assert port.readPort(2) == b"XY"


def test_a_vouched_clean_input_skips_the_flush_once(
    pty_port: tuple[PortHandler, int], monkeypatch: pytest.MonkeyPatch
) -> None:
    port, bus = pty_port
    flushes: list[int] = []
    real = termios.tcflush
    monkeypatch.setattr(termios, "tcflush", lambda fd, q: (flushes.append(q), real(fd, q)))
    port.input_known_clean()
    port.clearPort()
    assert flushes == []  # vouched for, nothing kept: no system call
    port.clearPort()
    assert len(flushes) == 1  # one-shot
    os.write(bus, b"abcd")
    time.sleep(0.01)
    port.setPacketTimeout(4)
    assert port.readPort(2) == b"ab"
    port.input_known_clean()
    port.clearPort()  # "cd" is kept here: flushed whatever the caller said
    os.write(bus, b"XY")
    port.setPacketTimeout(2)
    assert port.readPort(2) == b"XY"


def test_a_timed_out_read_cancels_the_vouching(
    pty_port: tuple[PortHandler, int], monkeypatch: pytest.MonkeyPatch
) -> None:
    port, bus = pty_port
    port.input_known_clean()
    port.writePort([1])
    os.read(bus, 1)
    port.setPacketTimeout(1)
    port.packet_timeout = 5.0  # ms: no reply comes in time
    assert port.readPort(4) == b""
    os.write(bus, b"late")  # the reply that was given up on
    time.sleep(0.01)
    port.clearPort()  # must flush: the late reply is stale
    os.write(bus, b"OK")
    port.setPacketTimeout(2)
    assert port.readPort(2) == b"OK"


# --- the packet handler: the SDK's CRC and stuffing, computed faster -----------------

_SDK2 = Protocol2PacketHandler()
_FAST2 = FastProtocol2PacketHandler()


def _crc_or_error(ph: object, crc: int, data: list[int], size: int) -> object:
    try:
        return ph.updateCRC(crc, data, size)  # type: ignore[attr-defined]
    except Exception as exc:  # noqa: BLE001 - the same failure is part of "the same result"
        return type(exc)


@settings(max_examples=400, deadline=None)
@given(
    crc=st.one_of(st.just(0), st.integers(-(1 << 20), 1 << 20)),
    data=st.lists(st.integers(0, 255), max_size=64),
    extra=st.integers(-3, 3),
)
def test_crc_is_the_sdks(crc: int, data: list[int], extra: int) -> None:
    size = max(-2, len(data) + extra)  # past the end and non-positive sizes too
    assert _crc_or_error(_FAST2, crc, data, size) == _crc_or_error(_SDK2, crc, data, size)


@settings(max_examples=200, deadline=None)
@given(data=st.lists(st.integers(-300, 600), min_size=1, max_size=12))
def test_crc_of_values_that_are_not_bytes_is_the_sdks(data: list[int]) -> None:
    assert _crc_or_error(_FAST2, 0, data, len(data)) == _crc_or_error(_SDK2, 0, data, len(data))


@settings(max_examples=200, deadline=None)
@given(
    start=st.lists(st.integers(0, 255), min_size=10, max_size=10),
    tails=st.lists(st.lists(st.integers(0, 255), min_size=1, max_size=30), min_size=2, max_size=6),
)
def test_crc_of_packets_sharing_their_start_is_the_sdks(
    start: list[int], tails: list[list[int]]
) -> None:
    # One handler for all of them, on lists and on the bytearray a reply is gathered in.
    ph = FastProtocol2PacketHandler()
    for tail in tails:
        data = start + tail
        want = _SDK2.updateCRC(0, data, len(data))
        assert ph.updateCRC(0, data, len(data)) == want
        assert ph.updateCRC(0, bytearray(data + [0, 0]), len(data)) == want


def test_crc_of_a_known_packet() -> None:
    # The Protocol 2.0 manual's ping example: FF FF FD 00 01 03 00 01, CRC 0x4E19.
    ping = [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01]
    assert _FAST2.updateCRC(0, ping, len(ping)) == 0x4E19


def _packet(body: list[int]) -> list[int]:
    """A Protocol 2.0 instruction packet around ``body`` (instruction + parameters), CRC
    bytes left zero, as the SDK's txPacket hands it to addStuffing."""
    n = len(body) + 2
    return [0xFF, 0xFF, 0xFD, 0x00, 0xFE, n & 0xFF, n >> 8, *body, 0, 0]


@settings(max_examples=400, deadline=None)
@given(
    body=st.lists(
        st.one_of(st.integers(0, 255), st.sampled_from([0xFF, 0xFD])), min_size=1, max_size=40
    )
)
def test_stuffing_is_the_sdks(body: list[int]) -> None:
    a, b = _packet(body), _packet(body)
    out_fast, out_sdk = _FAST2.addStuffing(a), _SDK2.addStuffing(b)
    assert out_fast == out_sdk
    assert a == b  # the packet the caller holds is left as the SDK leaves it
    assert (out_fast is a) == (out_sdk is b)


def test_stuffing_needed_goes_through_the_sdks() -> None:
    body = [0x83, 0xFF, 0xFF, 0xFD, 0x01]  # FF FF FD inside the parameters: stuffed
    a, b = _packet(body), _packet(body)
    assert _FAST2.addStuffing(a) == _SDK2.addStuffing(b)
    assert a == b


def test_packet_handler_by_protocol() -> None:
    assert isinstance(packet_handler(2), FastProtocol2PacketHandler)
    p1 = packet_handler(1)
    assert type(p1) is type(SdkPacketHandler(1.0))


# --- the packet handler's transmit and receive, step for step the SDK's --------------


class _ScriptedPort:
    """A port that hands out ``stream`` in the chunk sizes given (at most what is asked)
    and times out at the ``timeout_at``-th check or once the stream is used up; it logs
    every call the packet handler makes."""

    def __init__(
        self, stream: bytes, chunks: list[int], timeout_at: int, written: int | None = None
    ) -> None:
        self.stream, self.chunks, self.timeout_at = stream, list(chunks), timeout_at
        self.pos, self.checks, self.written = 0, 0, written
        self.is_using = False
        self.log: list[tuple[object, ...]] = []

    def readPort(self, length: int) -> bytes:
        self.log.append(("read", length))
        assert len(self.log) < 5000, "the handler does not stop reading"
        size = self.chunks.pop(0) if self.chunks else 64
        data = self.stream[self.pos : self.pos + max(0, min(size, length))]
        self.pos += len(data)
        return data

    def isPacketTimeout(self) -> bool:
        self.checks += 1
        self.log.append(("timeout?", self.checks))
        return self.checks >= self.timeout_at or self.pos >= len(self.stream)

    def clearPort(self) -> None:
        self.log.append(("clear",))

    def writePort(self, packet: list[int]) -> int:
        self.log.append(("write", list(packet)))
        return len(packet) if self.written is None else self.written


def _status(sid: int, err: int, params: list[int], crc_ok: bool) -> bytes:
    """A Protocol 2.0 status packet, its CRC right or off by one."""
    n = len(params) + 4
    body = [0xFF, 0xFF, 0xFD, 0x00, sid, n & 0xFF, n >> 8, 0x55, err, *params]
    crc = _SDK2.updateCRC(0, body, len(body)) ^ (0 if crc_ok else 1)
    return bytes([*body, crc & 0xFF, crc >> 8])


_wire_bytes = st.lists(
    st.one_of(st.integers(0, 255), st.sampled_from([0xFF, 0xFD, 0x55, 0x00])), max_size=24
)


@st.composite
def _streams(draw: st.DrawFn) -> bytes:
    parts: list[bytes] = []
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(["packet", "garbage", "cut"]))
        if kind == "garbage":
            parts.append(bytes(draw(_wire_bytes)))
            continue
        pkt = _status(
            draw(st.sampled_from([1, 2, 0xFE, 0xFD, 0xFF])),
            draw(st.integers(0, 255)),
            draw(_wire_bytes),
            draw(st.booleans()),
        )
        if kind == "cut":
            pkt = pkt[: draw(st.integers(0, len(pkt)))]
        parts.append(pkt)
    return b"".join(parts)


def _rx(ph: Protocol2PacketHandler, port: _ScriptedPort, fast: bool) -> object:
    try:
        out = ph.rxPacket(port, fast)
    except Exception as exc:  # noqa: BLE001 - the same failure is part of "the same result"
        out = type(exc)
    return out, port.log, port.is_using, port.checks


@settings(max_examples=600, deadline=None)
@given(
    stream=_streams(),
    chunks=st.lists(st.integers(0, 40), max_size=12),
    timeout_at=st.integers(1, 8),
    fast=st.booleans(),
)
def test_rx_packet_is_the_sdks(
    stream: bytes, chunks: list[int], timeout_at: int, fast: bool
) -> None:
    def port() -> _ScriptedPort:
        p = _ScriptedPort(stream, chunks, timeout_at)
        p.is_using = True
        return p

    assert _rx(_FAST2, port(), fast) == _rx(_SDK2, port(), fast)


def test_rx_packet_of_the_heads_reply_in_two_reads() -> None:
    reply = _status(0xFE, 0, [0, 1, 8, 0, 0, 0, 0, 9, 0, 0, 7, 7], True)
    for ph in (_FAST2, _SDK2):
        port = _ScriptedPort(b"\x00\xff" + reply, [11, 64], 9)
        packet, result = ph.rxPacket(port, True)
        assert result == 0 and bytes(packet) == reply
        assert [c for c, *_ in port.log] == ["read", "read", "read"]


def _tx(ph: Protocol2PacketHandler, packet: list[int], using: bool, written: int | None) -> object:
    port = _ScriptedPort(b"", [], 1, written)
    port.is_using = using
    try:
        out: object = ph.txPacket(port, packet)
    except Exception as exc:  # noqa: BLE001 - the same failure is part of "the same result"
        out = type(exc)
    return out, packet, port.log, port.is_using


@settings(max_examples=400, deadline=None)
@given(
    body=st.lists(
        st.one_of(st.integers(0, 255), st.sampled_from([0xFF, 0xFD])), min_size=0, max_size=40
    ),
    length_off=st.sampled_from([0, 0, 0, -1, 1, 3, 2000]),
    using=st.booleans(),
    short_write=st.booleans(),
)
def test_tx_packet_is_the_sdks(
    body: list[int], length_off: int, using: bool, short_write: bool
) -> None:
    n = max(0, len(body) + 2 + length_off)  # instruction, parameters and CRC: + 2
    packet = [0, 0, 0, 0, 0xFE, n & 0xFF, (n >> 8) & 0xFF, *body, 0, 0]
    written = len(packet) - 1 if short_write else None
    assert _tx(_FAST2, list(packet), using, written) == _tx(_SDK2, list(packet), using, written)
