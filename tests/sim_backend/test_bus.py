"""Bus dispatch, driven with raw packets: replies, order, chaining, errors, timing, faults."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.drivers import control_tables as ct
from foveate.sim_backend import protocol1 as p1
from foveate.sim_backend import protocol2 as p2
from foveate.sim_backend.bus import (
    Bus,
    BusSetupError,
    Reply,
    UnknownServoError,
    WireTiming,
    byte_time_s,
    transaction_time_s,
)
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.instructions import Opcode
from foveate.sim_backend.servo import REBOOT_DURATION_S

XM = ct.get_model("XM430-W350")
AX = ct.get_model("AX-12A")
MX1 = ct.get_model("MX-28")


def addr(model: ct.ModelSpec, name: str) -> int:
    return model.field(name).address


def make_bus(*servos: tuple[str, int], protocol: int = 2, **kw: object) -> tuple[SimClock, Bus]:
    clock = SimClock()
    bus = Bus(protocol, clock, **kw)  # type: ignore[arg-type]
    for model, sid in servos:
        bus.add(model, sid)
    return clock, bus


def statuses(replies: list[Reply], protocol: int = 2) -> list[p2.Status | p1.Status]:
    codec = p2 if protocol == 2 else p1
    out = []
    for r in replies:
        parser = p2.Parser() if protocol == 2 else p1.Parser(mode="status")
        (pkt,) = parser.feed(r.data)
        assert isinstance(pkt, codec.Status), pkt
        out.append(pkt)
    return out


def req2(sid: int, inst: int, params: bytes = b"") -> bytes:
    return p2.encode_instruction(sid, inst, params)


def read2(bus: Bus, sid: int, name: str, model: ct.ModelSpec = XM) -> int:
    f = model.field(name)
    (st_,) = statuses(bus.handle(req2(sid, Opcode.READ, p2.make_read_params(f.address, f.size))))
    assert st_.error & 0x7F == 0
    return int.from_bytes(st_.params, "little", signed=f.signed)


# ------------------------------------------------------------------ servos on the bus


def test_add_lookup_remove() -> None:
    clock, bus = make_bus(("XM430-W350", 3), ("XL330-M288", 1))
    assert bus.ids == [1, 3]
    assert bus.servo(3).model.name == "XM430-W350"
    with pytest.raises(BusSetupError, match="servo id 3 is already on the bus"):
        bus.add("XL430-W250", 3)
    with pytest.raises(BusSetupError, match="AX-12A speaks protocol 1"):
        bus.add("AX-12A", 5)
    with pytest.raises(BusSetupError, match="not in 0..252"):
        bus.add("XM430-W350", 253)
    removed = bus.remove_servo(1)
    assert removed.model.name == "XL330-M288" and bus.ids == [3]
    with pytest.raises(UnknownServoError, match="no servo id 1"):
        bus.servo(1)
    assert bus.get(1) is None


def test_lookup_follows_id_register() -> None:
    _, bus = make_bus(("XM430-W350", 1))
    bus.handle(req2(1, Opcode.WRITE, p2.make_write_params(addr(XM, "id"), bytes([9]))))
    assert bus.ids == [9]
    assert bus.get(1) is None
    assert read2(bus, 9, "id") == 9


# ------------------------------------------------------------------ ping, read, write


def test_ping_reports_model_and_firmware() -> None:
    _, bus = make_bus(("XM430-W350", 1), ("XL330-M288", 2))
    for sid, name in ((1, "XM430-W350"), (2, "XL330-M288")):
        spec = ct.get_model(name)
        (st_,) = statuses(bus.handle(req2(sid, Opcode.PING)))
        assert st_.id == sid and st_.error == 0
        assert st_.params == spec.model_number.to_bytes(2, "little") + bytes(
            [spec.firmware_version]
        )
    assert bus.handle(req2(7, Opcode.PING)) == []


def test_broadcast_ping_answers_in_id_order_each_with_its_delay() -> None:
    _, bus = make_bus(
        ("XM430-W350", 5),
        ("XL330-M288", 2),
        ("MX-28(2.0)", 9),
        timing=WireTiming(True, 1_000_000),
    )
    bus.servo(9).write(addr(XM, "return_delay_time"), bytes([100]))  # 200 us
    replies = bus.handle(req2(ct.BROADCAST_ID, Opcode.PING))
    assert [s.id for s in statuses(replies)] == [2, 5, 9]
    bt = byte_time_s(1_000_000)
    assert replies[0].delay_s == pytest.approx((10 + 14) * bt + 500e-6)
    assert replies[1].delay_s == pytest.approx(14 * bt + 500e-6)
    assert replies[2].delay_s == pytest.approx(14 * bt + 200e-6)


@pytest.mark.parametrize("level", [0, 1, 2])
def test_status_return_level(level: int) -> None:
    _, bus = make_bus(("XM430-W350", 1))
    bus.servo(1).write(addr(XM, "status_return_level"), bytes([level]))
    assert len(bus.handle(req2(1, Opcode.PING))) == 1
    read = bus.handle(req2(1, Opcode.READ, p2.make_read_params(addr(XM, "led"), 1)))
    assert len(read) == (1 if level >= 1 else 0)
    write = bus.handle(req2(1, Opcode.WRITE, p2.make_write_params(addr(XM, "led"), b"\x01")))
    assert len(write) == (1 if level == 2 else 0)
    assert bus.servo(1).read(addr(XM, "led"), 1) == b"\x01"  # executed even when silent


def test_broadcast_write_is_executed_silently() -> None:
    _, bus = make_bus(("XM430-W350", 1), ("XL430-W250", 2))
    out = bus.handle(req2(ct.BROADCAST_ID, Opcode.WRITE, p2.make_write_params(65, b"\x01")))
    assert out == []
    assert all(s.read(65, 1) == b"\x01" for s in bus.servos)


def test_reg_write_and_broadcast_action() -> None:
    _, bus = make_bus(("XM430-W350", 1), ("XM430-W350", 2))
    for sid in (1, 2):
        (st_,) = statuses(
            bus.handle(req2(sid, Opcode.REG_WRITE, p2.make_write_params(65, b"\x01")))
        )
        assert st_.error == 0
    assert read2(bus, 1, "led") == 0
    assert read2(bus, 1, "registered_instruction") == 1
    assert bus.handle(req2(ct.BROADCAST_ID, Opcode.ACTION)) == []
    assert read2(bus, 1, "led") == 1 and read2(bus, 2, "led") == 1
    (st_,) = statuses(bus.handle(req2(1, Opcode.ACTION)))
    assert st_.error == ct.ErrorNumber.INSTRUCTION  # nothing registered any more


# ------------------------------------------------------------------ errors


def test_error_statuses() -> None:
    _, bus = make_bus(("XM430-W350", 1))
    cases = {
        req2(1, 0x77): ct.ErrorNumber.INSTRUCTION,
        req2(1, Opcode.READ, b"\x84\x00\x04"): ct.ErrorNumber.DATA_LENGTH,
        req2(1, Opcode.WRITE, b"\x41"): ct.ErrorNumber.DATA_LENGTH,
        req2(1, Opcode.WRITE, p2.make_write_params(addr(XM, "goal_position"), b"\x00\x08")): (
            ct.ErrorNumber.DATA_LENGTH
        ),
        req2(1, Opcode.WRITE, p2.make_write_params(addr(XM, "present_position"), bytes(4))): (
            ct.ErrorNumber.ACCESS
        ),
        req2(
            1, Opcode.WRITE, p2.make_write_params(addr(XM, "led"), b"\x05")
        ): ct.ErrorNumber.DATA_RANGE,
        req2(1, Opcode.READ, p2.make_read_params(XM.table_size - 1, 4)): ct.ErrorNumber.ACCESS,
        req2(1, Opcode.FACTORY_RESET, b"\x33"): ct.ErrorNumber.DATA_RANGE,
    }
    for packet, error in cases.items():
        (st_,) = statuses(bus.handle(packet))
        assert (st_.id, st_.error, st_.params) == (1, error, b""), packet.hex()


def test_corrupt_packet_gets_crc_error_only_if_addressed_to_a_servo() -> None:
    _, bus = make_bus(("XM430-W350", 1))
    good = req2(1, Opcode.READ, p2.make_read_params(132, 4))
    bad = good[:-1] + bytes([good[-1] ^ 0x5A])
    (st_,) = statuses(bus.handle(bad))
    assert (st_.id, st_.error) == (1, ct.ErrorNumber.CRC)
    bad_bcast = req2(ct.BROADCAST_ID, Opcode.PING)
    assert bus.handle(bad_bcast[:-1] + bytes([bad_bcast[-1] ^ 1])) == []
    other = req2(4, Opcode.PING)
    assert bus.handle(other[:-1] + bytes([other[-1] ^ 1])) == []


def test_alert_bit_while_hardware_error_latched_until_reboot() -> None:
    clock, bus = make_bus(("XM430-W350", 1))
    bus.handle(req2(1, Opcode.WRITE, p2.make_write_params(64, b"\x01")))
    bus.servo(1).inject_hardware_fault(ct.HardwareFault.OVERHEATING)
    (st_,) = statuses(bus.handle(req2(1, Opcode.PING)))
    assert st_.error == ct.ALERT_BIT
    (st_,) = statuses(bus.handle(req2(1, Opcode.READ, p2.make_read_params(70, 1))))
    assert st_.error == ct.ALERT_BIT and st_.params == bytes([ct.HardwareFault.OVERHEATING.value])
    assert bus.servo(1).read(64, 1) == b"\x00"  # shutdown cut the torque
    (st_,) = statuses(bus.handle(req2(1, Opcode.WRITE, p2.make_write_params(64, b"\x01"))))
    assert st_.error == ct.ALERT_BIT | ct.ErrorNumber.RESULT_FAIL
    (st_,) = statuses(bus.handle(req2(1, Opcode.REBOOT)))
    assert st_.error == ct.ALERT_BIT  # answered before the reboot
    assert bus.handle(req2(1, Opcode.PING)) == []  # busy rebooting
    clock.advance(REBOOT_DURATION_S + 0.01)
    (st_,) = statuses(bus.handle(req2(1, Opcode.PING)))
    assert st_.error == 0


def test_factory_reset_broadcast_all_is_ignored_unicast_works() -> None:
    clock, bus = make_bus(("XM430-W350", 4))
    rdt = addr(XM, "return_delay_time")
    bus.servo(4).write(rdt, bytes([7]))
    assert bus.handle(req2(ct.BROADCAST_ID, Opcode.FACTORY_RESET, b"\xff")) == []
    assert bus.servo(4).read(rdt, 1) == b"\x07"
    (st_,) = statuses(bus.handle(req2(4, Opcode.FACTORY_RESET, b"\x02")))
    assert (st_.id, st_.error) == (4, 0)
    clock.advance(REBOOT_DURATION_S + 0.01)
    assert bus.ids == [4]
    assert bus.servo(4).read(rdt, 1) == bytes([XM.field("return_delay_time").default or 0])


# ------------------------------------------------------------------ sync / bulk


def sync_read(bus: Bus, ids: list[int], fast: bool = False) -> list[Reply]:
    inst = Opcode.FAST_SYNC_READ if fast else Opcode.SYNC_READ
    return bus.handle(req2(ct.BROADCAST_ID, inst, p2.make_sync_read_params(128, 8, ids)))


def test_sync_read_answers_in_request_order() -> None:
    _, bus = make_bus(("XM430-W350", 1), ("XL430-W250", 2), ("XM540-W270", 3))
    out = statuses(sync_read(bus, [3, 1, 2]))
    assert [s.id for s in out] == [3, 1, 2]
    for s in out:
        assert len(s.params) == 8
        assert int.from_bytes(s.params[4:], "little") == bus.servo(s.id).read(132, 4)[0] | (
            bus.servo(s.id).read(133, 1)[0] << 8
        )


@pytest.mark.parametrize("silencer", ["absent", "offline", "srl0", "rebooting"])
def test_sync_read_chain_stops_at_a_silent_servo(silencer: str) -> None:
    _, bus = make_bus(("XM430-W350", 1), ("XM430-W350", 2), ("XM430-W350", 3))
    sid = 2
    if silencer == "absent":
        bus.remove_servo(2)
    elif silencer == "offline":
        bus.faults.offline(2, count=1)
    elif silencer == "srl0":
        bus.servo(2).write(addr(XM, "status_return_level"), b"\x00")
    else:
        bus.servo(2).reboot()
    assert [s.id for s in statuses(sync_read(bus, [1, sid, 3]))] == [1]
    assert [s.id for s in statuses(sync_read(bus, [3, 1]))] == [3, 1]


def test_fast_sync_read_single_packet_and_truncation() -> None:
    _, bus = make_bus(("XM430-W350", 1), ("XL330-M288", 2), ("XL430-W250", 3))
    (reply,) = sync_read(bus, [2, 1, 3], fast=True)
    (st_,) = statuses([reply])
    assert isinstance(st_, p2.Status) and st_.id == ct.BROADCAST_ID
    segs = p2.decode_fast_read_status(st_, [8, 8, 8])
    assert [s.id for s in segs] == [2, 1, 3]
    assert all(s.error == 0 and len(s.data) == 8 for s in segs)

    bus.faults.offline(1, count=1)
    (cut,) = sync_read(bus, [2, 1, 3], fast=True)
    assert cut.data == reply.data[: len(cut.data)]  # same header, servo 2's segment only
    assert len(cut.data) == 8 + 12  # header+instruction, one segment (8 data + 4)
    assert p2.Parser().feed(cut.data) == []  # incomplete: the host times out
    bus.faults.offline(2, count=1)
    assert sync_read(bus, [2, 1, 3], fast=True) == []


def test_fast_sync_read_unsupported_model_is_silent() -> None:
    _, bus = make_bus(("MX-28(2.0)", 1), ("XM430-W350", 2))
    assert not ct.get_model("MX-28(2.0)").supports_fast_sync_read
    assert sync_read(bus, [1, 2], fast=True) == []
    (only,) = sync_read(bus, [2, 1], fast=True)
    assert len(only.data) == 8 + 12


def test_bulk_read_and_fast_bulk_read() -> None:
    _, bus = make_bus(("XM430-W350", 1), ("XL330-M288", 2))
    entries = [(2, 132, 4), (1, 64, 1)]
    out = statuses(bus.handle(req2(0xFE, Opcode.BULK_READ, p2.make_bulk_read_params(entries))))
    assert [(s.id, len(s.params)) for s in out] == [(2, 4), (1, 1)]
    (fast,) = bus.handle(req2(0xFE, Opcode.FAST_BULK_READ, p2.make_bulk_read_params(entries)))
    (st_,) = statuses([fast])
    assert isinstance(st_, p2.Status)
    segs = p2.decode_fast_read_status(st_, [4, 1])
    assert [(s.id, s.data) for s in segs] == [(2, out[0].params), (1, out[1].params)]


def test_sync_write_and_bulk_write() -> None:
    _, bus = make_bus(("XM430-W350", 1), ("XM430-W350", 2))
    params = p2.make_sync_write_params(65, 1, [(1, b"\x01"), (2, b"\x01"), (7, b"\x01")])
    assert bus.handle(req2(0xFE, Opcode.SYNC_WRITE, params)) == []
    assert [s.read(65, 1) for s in bus.servos] == [b"\x01", b"\x01"]
    params = p2.make_bulk_write_params([(1, 65, b"\x00"), (2, 68, b"\x01")])
    assert bus.handle(req2(0xFE, Opcode.BULK_WRITE, params)) == []
    assert bus.servo(1).read(65, 1) == b"\x00"
    assert bus.servo(2).status_return_level == 1
    # a malformed sync write (data length does not divide the block) is ignored
    assert bus.handle(req2(0xFE, Opcode.SYNC_WRITE, b"\x41\x00\x01\x00\x01\x00\x00")) == []
    assert bus.servo(1).read(65, 1) == b"\x00"


def test_every_packet_restarts_the_bus_watchdog() -> None:
    clock, bus = make_bus(("XM430-W350", 1), ("XM430-W350", 2))
    for s in bus.servos:
        s.write(64, b"\x01")
        s.write(addr(XM, "bus_watchdog"), b"\x05")  # 100 ms
    for _ in range(10):
        clock.advance(0.06)
        sync_read(bus, [1])  # only servo 1 is addressed
    assert not bus.servo(1).watchdog_error
    assert bus.servo(2).watchdog_error


# ------------------------------------------------------------------ timing model


def test_timing_off_means_no_delay() -> None:
    _, bus = make_bus(("XM430-W350", 1), ("XM430-W350", 2))
    assert all(r.delay_s == 0.0 for r in sync_read(bus, [1, 2]))


@settings(max_examples=100, deadline=None)
@given(
    baud=st.sampled_from([57_600, 115_200, 1_000_000, 2_000_000, 4_000_000]),
    rdts=st.lists(st.integers(0, 254), min_size=1, max_size=4),
    usb_ms=st.floats(0.0, 16.0),
)
def test_reply_delays_add_up_to_the_transaction_limit(
    baud: int, rdts: list[int], usb_ms: float
) -> None:
    clock = SimClock()
    bus = Bus(2, clock, timing=WireTiming(True, baud, usb_ms / 1000.0))
    ids = list(range(1, len(rdts) + 1))
    for sid, rdt in zip(ids, rdts, strict=True):
        bus.add("XM430-W350", sid).write(addr(XM, "return_delay_time"), bytes([rdt]))
    request = req2(0xFE, Opcode.SYNC_READ, p2.make_sync_read_params(128, 8, ids))
    replies = bus.handle(request)
    expected = transaction_time_s(
        len(request),
        [len(r.data) for r in replies],
        baud,
        return_delay_s=[2e-6 * r for r in rdts],
        usb_latency_s=usb_ms / 1000.0,
    )
    assert sum(r.delay_s for r in replies) == pytest.approx(expected)
    assert expected >= (len(request) + 19 * len(ids)) * 10 / baud


def test_transaction_time_formula() -> None:
    assert transaction_time_s(14, [15, 15], 1_000_000) == pytest.approx(440e-6)
    assert transaction_time_s(14, [], 1_000_000, usb_latency_s=1e-3) == pytest.approx(140e-6)
    with pytest.raises(ValueError, match="2 return delays given for 1 replies"):
        transaction_time_s(10, [11], 9600, return_delay_s=[0.0, 0.0])


# ------------------------------------------------------------------ stream and faults


@settings(max_examples=100, deadline=None)
@given(cuts=st.lists(st.integers(1, 60), max_size=8))
def test_feed_is_independent_of_chunking(cuts: list[int]) -> None:
    stream = (
        b"\x00\x13"
        + req2(1, Opcode.PING)
        + req2(0xFE, Opcode.SYNC_READ, p2.make_sync_read_params(132, 4, [2, 1]))
        + req2(2, Opcode.READ, p2.make_read_params(0, 2))
    )
    _, whole_bus = make_bus(("XM430-W350", 1), ("XL330-M288", 2))
    whole = [r.data for r in whole_bus.feed(stream)]
    _, bus = make_bus(("XM430-W350", 1), ("XL330-M288", 2))
    pieces, pos = [], 0
    for c in sorted(set(cuts)):
        if c < len(stream):
            pieces.append(stream[pos:c])
            pos = c
    pieces.append(stream[pos:])
    chunked = [r.data for piece in pieces for r in bus.feed(piece)]
    assert chunked == whole and len(whole) == 4


def test_wire_faults_applied_to_replies() -> None:
    _, bus = make_bus(("XM430-W350", 1), ("XM430-W350", 2))
    bus.faults.drop(2, count=1)
    assert [s.id for s in statuses(sync_read(bus, [1, 2]))] == [1]
    bus.faults.duplicate(1, count=1)
    assert [s.id for s in statuses(sync_read(bus, [1, 2]))] == [1, 1, 2]
    bus.faults.offline(1, count=1)
    bus.handle(req2(1, Opcode.WRITE, p2.make_write_params(65, b"\x01")))
    assert bus.servo(1).read(65, 1) == b"\x00"  # off the bus: the write never arrived


# ------------------------------------------------------------------ Protocol 1.0


def req1(sid: int, inst: int, params: bytes = b"") -> bytes:
    return p1.encode_instruction(sid, inst, params)


def test_protocol1_ping_read_write_and_error_bits() -> None:
    _, bus = make_bus(("AX-12A", 1), ("MX-28", 2), protocol=1)
    (st_,) = statuses(bus.handle(req1(1, Opcode.PING)), 1)
    assert (st_.id, st_.error, st_.params) == (1, 0, b"")
    (st_,) = statuses(bus.handle(req1(2, Opcode.READ, bytes([0, 2]))), 1)
    assert int.from_bytes(st_.params, "little") == MX1.model_number
    assert bus.handle(req1(0xFE, Opcode.PING)) == []  # 1.0: broadcast ping is not answered
    (st_,) = statuses(bus.handle(req1(1, 0x77)), 1)
    assert st_.error == ct.Protocol1ErrorBit.INSTRUCTION
    (st_,) = statuses(bus.handle(req1(1, Opcode.ACTION)), 1)
    assert st_.error == ct.Protocol1ErrorBit.INSTRUCTION  # ACTION without REG_WRITE
    cw = addr(AX, "cw_angle_limit")
    bus.servo(1).write(cw, (200).to_bytes(2, "little"))
    (st_,) = statuses(
        bus.handle(req1(1, Opcode.WRITE, bytes([30]) + (100).to_bytes(2, "little"))), 1
    )
    assert st_.error == ct.Protocol1ErrorBit.ANGLE_LIMIT
    (st_,) = statuses(bus.handle(req1(1, Opcode.WRITE, bytes([25, 3]))), 1)
    assert st_.error == ct.Protocol1ErrorBit.RANGE
    good = req1(1, Opcode.READ, bytes([36, 2]))
    (st_,) = statuses(bus.handle(good[:-1] + bytes([good[-1] ^ 0xFF])), 1)
    assert st_.error == ct.Protocol1ErrorBit.CHECKSUM


def test_protocol1_overheating_bit_in_every_status() -> None:
    _, bus = make_bus(("AX-12A", 1), protocol=1)
    bus.servo(1).inject_hardware_fault(ct.HardwareFault.OVERHEATING)
    (st_,) = statuses(bus.handle(req1(1, Opcode.PING)), 1)
    assert st_.error == ct.Protocol1ErrorBit.OVERHEATING


def test_protocol1_bulk_read_mx_only_chain() -> None:
    _, bus = make_bus(("MX-28", 1), ("MX-28", 2), ("AX-12A", 3), protocol=1)
    params = p1.make_bulk_read_params([(2, 36, 2), (1, 0, 2)])
    out = statuses(bus.handle(req1(0xFE, Opcode.BULK_READ, params)), 1)
    assert [(s.id, len(s.params)) for s in out] == [(2, 2), (1, 2)]
    params = p1.make_bulk_read_params([(1, 36, 2), (3, 36, 2), (2, 36, 2)])
    out = statuses(bus.handle(req1(0xFE, Opcode.BULK_READ, params)), 1)
    assert [s.id for s in out] == [1]  # the AX does not know BULK_READ: the chain stops


def test_protocol1_sync_write_reg_write_action_reset() -> None:
    clock, bus = make_bus(("AX-12A", 1), ("AX-12A", 2), protocol=1)
    params = p1.make_sync_write_params(25, 1, [(1, b"\x01"), (2, b"\x01")])
    assert bus.handle(req1(0xFE, Opcode.SYNC_WRITE, params)) == []
    assert [s.read(25, 1) for s in bus.servos] == [b"\x01", b"\x01"]
    (st_,) = statuses(bus.handle(req1(2, Opcode.REG_WRITE, bytes([25, 0]))), 1)
    assert st_.error == 0 and bus.servo(2).read(25, 1) == b"\x01"
    assert bus.handle(req1(0xFE, Opcode.ACTION)) == []
    assert bus.servo(2).read(25, 1) == b"\x00"
    bus.servo(2).write(addr(AX, "return_delay_time"), b"\x05")
    (st_,) = statuses(bus.handle(req1(2, Opcode.FACTORY_RESET)), 1)
    assert st_.id == 2
    clock.advance(1.0)
    assert sorted(s.id for s in bus.servos) == [1, 1]  # RESET restores ID 1
    assert bus.servo(1).read(addr(AX, "return_delay_time"), 1) == bytes(
        [AX.field("return_delay_time").default or 0]
    )


def test_wire_model_tracks_bus_occupancy() -> None:
    now = [10.0]
    clock = SimClock()
    bus = Bus(2, clock, timing=WireTiming(True, 1_000_000), wire_clock=lambda: now[0])
    bus.add("XM430-W350", 1).write(addr(XM, "return_delay_time"), b"\x00")
    bt = byte_time_s(1_000_000)
    write = req2(0xFE, Opcode.SYNC_WRITE, p2.make_sync_write_params(65, 1, [(1, b"\x01")]))
    ping = req2(1, Opcode.PING)
    assert bus.handle(write) == []
    (reply,) = bus.handle(ping)  # sent at once: waits for the sync write to be on the wire
    assert reply.delay_s == pytest.approx((len(write) + len(ping) + len(reply.data)) * bt)
    now[0] += 1.0  # the bus has long been idle
    (reply,) = bus.handle(ping)
    assert reply.delay_s == pytest.approx((len(ping) + len(reply.data)) * bt)
    bus.faults.drop(1, count=1)  # a lost reply's wire time still passes
    replies = bus.handle(req2(0xFE, Opcode.SYNC_READ, p2.make_sync_read_params(132, 4, [1])) + ping)
    assert len(replies) == 1
    assert replies[0].delay_s > (len(ping) + len(replies[0].data)) * bt
