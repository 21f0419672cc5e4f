"""The unmodified ROBOTIS dynamixel-sdk (Protocol 2.0) against the emulator.

Most tests run over the real pseudo-terminal; those marked with the ``transport``
fixture also over the in-process pyserial port. Simulated time (a SimClock) moves only
where a test advances it between SDK calls. A lost reply costs the SDK's packet timeout
(its own is about 34 ms: 2 x its 16 ms latency timer + 2 ms; the tests' PortHandler
raises it to PACKET_TIMEOUT_MS, and over the pty lets it run out only once the emulator
owes no reply: ``ReplyLedger`` in ``conftest``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import dynamixel_sdk as sdk
import pytest

from foveate.drivers import control_tables as ct
from foveate.drivers.interfaces import MonotonicClock
from foveate.sim_backend import protocol2 as p2
from foveate.sim_backend.bus import Bus, WireTiming, transaction_time_s
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.instructions import Opcode
from foveate.sim_backend.plant import Dynamics
from foveate.sim_backend.servo import REBOOT_DURATION_S
from foveate.sim_backend.transport import PtyBus, register_bus, unregister_bus

from .conftest import (
    InProcessPortHandler,
    LedgerPortHandler,
    ReplyLedger,
    Rig,
    SlackPortHandler,
)

P2_MODELS = ["XM430-W350", "XL430-W250", "XM540-W270", "XL330-M288", "MX-28(2.0)"]
XM = ct.get_model("XM430-W350")


def A(name: str, model: ct.ModelSpec = XM) -> int:
    return model.field(name).address


MakeRig = Callable[..., Rig]


@pytest.fixture
def make_rig(request: pytest.FixtureRequest) -> Iterator[MakeRig]:
    closers: list[Callable[[], None]] = []
    counter = [0]

    def make(
        *servos: tuple[str, int],
        transport: str = "pty",
        timing: WireTiming | None = None,
        baud: int = 1_000_000,
        dynamics: Dynamics = Dynamics.PHYSICAL,
    ) -> Rig:
        clock = SimClock()
        bus = Bus(2, clock, timing=timing)
        for model, sid in servos:
            bus.add(model, sid, dynamics=dynamics)
        port: SlackPortHandler
        if transport == "pty":
            ledger = ReplyLedger(bus)
            pty = PtyBus(ledger)
            closers.append(pty.close)
            port = LedgerPortHandler(pty.path, ledger)
        else:
            counter[0] += 1
            name = f"sdk2-{request.node.name}-{counter[0]}"
            url = register_bus(name, bus)
            closers.append(lambda: unregister_bus(name))
            port = InProcessPortHandler(url)
        port.baudrate = baud
        assert port.openPort()
        closers.append(port.closePort)
        return Rig(clock, bus, port, sdk.PacketHandler(2.0))

    yield make
    for close in reversed(closers):
        close()


@pytest.fixture(params=["pty", "inproc"])
def transport(request: pytest.FixtureRequest) -> str:
    return str(request.param)


# ------------------------------------------------------------------ ping / read / write


@pytest.mark.parametrize("model", P2_MODELS)
def test_ping_read_write_every_model(make_rig: MakeRig, model: str) -> None:
    spec = ct.get_model(model)
    rig = make_rig((model, 3))
    number, result, error = rig.ph.ping(rig.port, 3)
    assert (number, result, error) == (spec.model_number, sdk.COMM_SUCCESS, 0)
    value, result, error = rig.ph.read2ByteTxRx(rig.port, 3, A("model_number", spec))
    assert (value, result, error) == (spec.model_number, sdk.COMM_SUCCESS, 0)
    fw, result, _ = rig.ph.read1ByteTxRx(rig.port, 3, A("firmware_version", spec))
    assert fw == spec.firmware_version
    assert rig.ph.write1ByteTxRx(rig.port, 3, A("led", spec), 1) == (sdk.COMM_SUCCESS, 0)
    assert rig.ph.read1ByteTxRx(rig.port, 3, A("led", spec)) == (1, sdk.COMM_SUCCESS, 0)
    goal = A("goal_position", spec)
    assert rig.ph.write4ByteTxRx(rig.port, 3, goal, 1000) == (sdk.COMM_SUCCESS, 0)
    assert rig.ph.read4ByteTxRx(rig.port, 3, goal) == (1000, sdk.COMM_SUCCESS, 0)
    velocity = A("profile_velocity", spec)
    assert rig.ph.write4ByteTxRx(rig.port, 3, velocity, 77) == (sdk.COMM_SUCCESS, 0)
    assert rig.ph.read4ByteTxRx(rig.port, 3, velocity)[0] == 77


def test_basic_exchange_on_both_transports(make_rig: MakeRig, transport: str) -> None:
    rig = make_rig(("XM430-W350", 1), ("XL330-M288", 2), transport=transport)
    assert rig.ph.ping(rig.port, 2)[:2] == (1200, sdk.COMM_SUCCESS)
    assert rig.ph.ping(rig.port, 9)[1] == sdk.COMM_RX_TIMEOUT
    assert rig.ph.write4ByteTxRx(rig.port, 1, A("goal_position"), 2100) == (sdk.COMM_SUCCESS, 0)
    assert rig.ph.read4ByteTxRx(rig.port, 1, A("goal_position"))[0] == 2100


def test_broadcast_ping_mixed_models(make_rig: MakeRig) -> None:
    rig = make_rig(("MX-28(2.0)", 7), ("XM430-W350", 1), ("XL330-M288", 4))
    t0 = time.monotonic()
    found, result = rig.ph.broadcastPing(rig.port)
    elapsed = time.monotonic() - t0
    assert result == sdk.COMM_SUCCESS
    assert found == {
        1: [XM.model_number, XM.firmware_version],
        4: [1200, ct.get_model("XL330-M288").firmware_version],
        7: [30, ct.get_model("MX-28(2.0)").firmware_version],
    }
    # SDK defect (docs/emulator.md): broadcastPing always waits its whole timeout
    # (3528 bytes at 1 Mbps + 3 ms x 252 + 16 ms ~ 0.81 s), however few servos answer.
    assert elapsed > 0.7


# ------------------------------------------------------------------ firmware rules


def test_eeprom_lock_and_limits(make_rig: MakeRig) -> None:
    rig = make_rig(("XM430-W350", 1))
    ph, port = rig.ph, rig.port
    assert ph.write4ByteTxRx(port, 1, A("max_position_limit"), 3000) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, A("torque_enable"), 1) == (sdk.COMM_SUCCESS, 0)
    result, error = ph.write1ByteTxRx(port, 1, A("operating_mode"), 4)
    assert (result, error) == (sdk.COMM_SUCCESS, ct.ErrorNumber.ACCESS)
    assert "not available" in ph.getRxPacketError(error)
    result, error = ph.write4ByteTxRx(port, 1, A("goal_position"), 3500)
    assert error == ct.ErrorNumber.DATA_LIMIT
    assert ph.read4ByteTxRx(port, 1, A("goal_position"))[0] == 2048  # unchanged (holds)
    assert ph.write1ByteTxRx(port, 1, A("led"), 9) == (sdk.COMM_SUCCESS, ct.ErrorNumber.DATA_RANGE)
    result, error = ph.write2ByteTxRx(port, 1, A("goal_position"), 100)
    assert (result, error) == (sdk.COMM_SUCCESS, ct.ErrorNumber.DATA_LENGTH)
    assert ph.write1ByteTxRx(port, 1, A("torque_enable"), 0) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, A("operating_mode"), 4) == (sdk.COMM_SUCCESS, 0)


def test_profile_moves_the_servo_in_simulated_time(make_rig: MakeRig) -> None:
    # Ideal: the shaft is the profile, so the arrival is checked to the tick.
    rig = make_rig(("XM430-W350", 1), dynamics=Dynamics.IDEAL)
    ph, port = rig.ph, rig.port
    ph.write4ByteTxRx(port, 1, A("profile_velocity"), 100)  # 22.9 rpm
    ph.write4ByteTxRx(port, 1, A("profile_acceleration"), 20)
    ph.write1ByteTxRx(port, 1, A("torque_enable"), 1)
    assert ph.write4ByteTxRx(port, 1, A("goal_position"), 3072) == (sdk.COMM_SUCCESS, 0)
    time.sleep(0.02)  # real time does not move a SimClock servo
    assert ph.read4ByteTxRx(port, 1, A("present_position"))[0] == 2048
    positions, moving = [], []
    for _ in range(20):
        rig.clock.advance(0.1)
        positions.append(ph.read4ByteTxRx(port, 1, A("present_position"))[0])
        moving.append(ph.read1ByteTxRx(port, 1, A("moving"))[0])
    assert positions == sorted(positions)
    assert 2048 < positions[2] < 3072
    assert moving[2] == 1
    assert abs(positions[-1] - 3072) <= 1 and moving[-1] == 0
    # 22.9 rpm = 2.40 rad/s; 90 degrees need > 0.65 s
    assert positions[5] < 3072
    angle = rig.s(1).output_angle_rad()
    assert angle == pytest.approx(3.14159265 / 2, abs=0.01)


def test_watchdog_over_the_wire(make_rig: MakeRig) -> None:
    rig = make_rig(("XM430-W350", 1))
    ph, port = rig.ph, rig.port
    ph.write1ByteTxRx(port, 1, A("torque_enable"), 1)
    ph.write1ByteTxRx(port, 1, A("bus_watchdog"), 5)  # 100 ms
    for _ in range(5):
        rig.clock.advance(0.08)
        assert ph.read1ByteTxRx(port, 1, A("bus_watchdog"))[0] == 5
    rig.clock.advance(0.15)
    assert ph.read1ByteTxRx(port, 1, A("bus_watchdog"))[0] == 0xFF  # -1: expired
    assert ph.write4ByteTxRx(port, 1, A("goal_position"), 2500)[1] == ct.ErrorNumber.DATA_RANGE
    assert ph.write1ByteTxRx(port, 1, A("bus_watchdog"), 0) == (sdk.COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 1, A("goal_position"), 2500) == (sdk.COMM_SUCCESS, 0)


def test_hardware_fault_alert_and_reboot(make_rig: MakeRig) -> None:
    rig = make_rig(("XM430-W350", 1))
    ph, port = rig.ph, rig.port
    ph.write1ByteTxRx(port, 1, A("torque_enable"), 1)
    rig.s(1).inject_hardware_fault(ct.HardwareFault.OVERLOAD)
    value, result, error = ph.read1ByteTxRx(port, 1, A("hardware_error_status"))
    assert result == sdk.COMM_SUCCESS
    assert error & sdk.ERRBIT_ALERT
    assert value == ct.HardwareFault.OVERLOAD.value
    assert "Hardware error" in ph.getRxPacketError(error)
    assert ph.read1ByteTxRx(port, 1, A("torque_enable"))[0] == 0  # shutdown
    assert ph.reboot(port, 1) == (sdk.COMM_SUCCESS, sdk.ERRBIT_ALERT)
    assert ph.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT  # still rebooting
    rig.clock.advance(REBOOT_DURATION_S)
    assert ph.read1ByteTxRx(port, 1, A("hardware_error_status")) == (0, sdk.COMM_SUCCESS, 0)


def test_status_return_level_seen_by_sdk(make_rig: MakeRig) -> None:
    rig = make_rig(("XM430-W350", 1))
    ph, port = rig.ph, rig.port
    # the level in force after the write decides whether it is answered
    assert ph.write1ByteTxRx(port, 1, A("status_return_level"), 1)[0] == sdk.COMM_RX_TIMEOUT
    assert ph.write1ByteTxRx(port, 1, A("led"), 1)[0] == sdk.COMM_RX_TIMEOUT
    assert ph.read1ByteTxRx(port, 1, A("led")) == (1, sdk.COMM_SUCCESS, 0)
    ph.write1ByteTxOnly(port, 1, A("status_return_level"), 0)
    assert ph.read1ByteTxRx(port, 1, A("led"))[1] == sdk.COMM_RX_TIMEOUT
    assert ph.ping(port, 1)[1] == sdk.COMM_SUCCESS


def test_reg_write_action_factory_reset_clear(make_rig: MakeRig) -> None:
    rig = make_rig(("XM430-W350", 1), ("XM430-W350", 2))
    ph, port = rig.ph, rig.port
    for sid in (1, 2):
        assert ph.regWriteTxRx(port, sid, A("led"), 1, [1]) == (sdk.COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 1, A("led"))[0] == 0
    assert ph.action(port, sdk.BROADCAST_ID) == sdk.COMM_SUCCESS
    assert [ph.read1ByteTxRx(port, sid, A("led"))[0] for sid in (1, 2)] == [1, 1]
    assert ph.clearMultiTurn(port, 1) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 2, A("return_delay_time"), 3) == (sdk.COMM_SUCCESS, 0)
    assert ph.factoryReset(port, 2, 0x02) == (sdk.COMM_SUCCESS, 0)
    rig.clock.advance(REBOOT_DURATION_S)
    assert ph.read1ByteTxRx(port, 2, A("return_delay_time"))[0] == 250


def test_crc_unknown_instruction_and_length_errors(make_rig: MakeRig) -> None:
    rig = make_rig(("XM430-W350", 1))
    ph, port = rig.ph, rig.port
    good = p2.encode_instruction(1, Opcode.READ, p2.make_read_params(132, 4))
    port.clearPort()
    port.writePort(good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]]))
    port.setPacketTimeout(11)
    rx, result = ph.rxPacket(port, False)
    assert result == sdk.COMM_SUCCESS and rx[sdk.protocol2_packet_handler.PKT_ERROR] == 3
    unknown = [0] * 10
    unknown[4], unknown[5], unknown[7] = 1, 3, 0x77
    _, result, error = ph.txRxPacket(port, unknown)
    assert (result, error) == (sdk.COMM_SUCCESS, ct.ErrorNumber.INSTRUCTION)
    short_read = [0] * 13
    short_read[4], short_read[5], short_read[7] = 1, 6, sdk.INST_READ
    short_read[8:11] = [132, 0, 4]
    _, result, error = ph.txRxPacket(port, short_read)
    assert (result, error) == (sdk.COMM_SUCCESS, ct.ErrorNumber.DATA_LENGTH)


# ------------------------------------------------------------------ group reads / writes


def test_sync_read_write_and_fast_sync_read(make_rig: MakeRig, transport: str) -> None:
    rig = make_rig(("XM430-W350", 1), ("XL430-W250", 2), ("XL330-M288", 3), transport=transport)
    ph, port = rig.ph, rig.port
    for sid in (1, 2, 3):
        ph.write1ByteTxRx(port, sid, A("torque_enable"), 1)
    writer = sdk.GroupSyncWrite(port, ph, A("goal_position"), 4)
    for sid, goal in ((1, 1000), (2, 2000), (3, 3000)):
        assert writer.addParam(sid, list(goal.to_bytes(4, "little")))
    assert writer.txPacket() == sdk.COMM_SUCCESS
    reader = sdk.GroupSyncRead(port, ph, A("goal_position"), 4)
    for sid in (1, 2, 3):
        reader.addParam(sid)
    assert reader.txRxPacket() == sdk.COMM_SUCCESS
    assert [reader.getData(s, A("goal_position"), 4) for s in (1, 2, 3)] == [1000, 2000, 3000]
    fast = sdk.GroupSyncRead(port, ph, 128, 8)
    for sid in (3, 1, 2):
        fast.addParam(sid)
    rig.clock.advance(0.5)
    assert fast.fastSyncRead() == sdk.COMM_SUCCESS
    for sid in (1, 2, 3):
        expected = int.from_bytes(rig.s(sid).read(132, 4), "little", signed=True)
        assert fast.getData(sid, 132, 4) == expected
        assert expected != 2048  # they moved toward their goals


def test_bulk_read_write_and_fast_bulk_read(make_rig: MakeRig) -> None:
    rig = make_rig(("XM430-W350", 1), ("XL330-M288", 2), ("MX-28(2.0)", 3))
    ph, port = rig.ph, rig.port
    writer = sdk.GroupBulkWrite(port, ph)
    assert writer.addParam(1, A("led"), 1, [1])
    assert writer.addParam(2, A("goal_position"), 4, list((1234).to_bytes(4, "little")))
    assert writer.addParam(3, A("profile_velocity"), 4, list((55).to_bytes(4, "little")))
    assert writer.txPacket() == sdk.COMM_SUCCESS
    reader = sdk.GroupBulkRead(port, ph)
    reader.addParam(1, A("led"), 1)
    reader.addParam(2, A("goal_position"), 4)
    reader.addParam(3, A("profile_velocity"), 4)
    assert reader.txRxPacket() == sdk.COMM_SUCCESS
    got = (
        reader.getData(1, A("led"), 1),
        reader.getData(2, A("goal_position"), 4),
        reader.getData(3, A("profile_velocity"), 4),
    )
    assert got == (1, 1234, 55)
    fast = sdk.GroupBulkRead(port, ph)
    fast.addParam(2, A("goal_position"), 4)
    fast.addParam(1, A("model_number"), 2)
    assert fast.fastBulkRead() == sdk.COMM_SUCCESS
    assert fast.getData(2, A("goal_position"), 4) == 1234
    assert fast.getData(1, A("model_number"), 2) == XM.model_number


# ------------------------------------------------------------------ wire faults


def test_wire_faults_as_the_sdk_sees_them(make_rig: MakeRig, transport: str) -> None:
    rig = make_rig(("XM430-W350", 1), transport=transport)
    ph, port, faults = rig.ph, rig.port, rig.bus.faults
    addr = A("present_position")

    faults.drop(1, count=1)
    t0 = time.monotonic()
    assert ph.read4ByteTxRx(port, 1, addr)[1] == sdk.COMM_RX_TIMEOUT
    assert time.monotonic() - t0 < 0.5  # tens of ms, not seconds
    assert ph.read4ByteTxRx(port, 1, addr) == (2048, sdk.COMM_SUCCESS, 0)

    faults.corrupt(1, count=1)
    assert ph.read4ByteTxRx(port, 1, addr)[1] == sdk.COMM_RX_CORRUPT
    faults.truncate(1, count=1)
    assert ph.read4ByteTxRx(port, 1, addr)[1] == sdk.COMM_RX_CORRUPT
    faults.duplicate(1, count=1)
    assert ph.read4ByteTxRx(port, 1, addr) == (2048, sdk.COMM_SUCCESS, 0)
    # The copy may land after the SDK's next clearPort() and be taken as the next reply,
    # which then arrives one transaction late: let the stray bytes land and be flushed.
    time.sleep(0.02)
    assert ph.read4ByteTxRx(port, 1, addr) == (2048, sdk.COMM_SUCCESS, 0)
    time.sleep(0.02)

    faults.delay(1, delay_s=0.005, count=1)
    t0 = time.monotonic()
    assert ph.read4ByteTxRx(port, 1, addr) == (2048, sdk.COMM_SUCCESS, 0)
    assert time.monotonic() - t0 >= 0.004
    faults.delay(1, delay_s=0.2, count=1)
    assert ph.read4ByteTxRx(port, 1, addr)[1] == sdk.COMM_RX_TIMEOUT
    time.sleep(0.25)  # let the late reply land; the SDK flushes it before the next request

    faults.offline(1, count=2)
    assert ph.write1ByteTxRx(port, 1, A("led"), 1)[0] == sdk.COMM_RX_TIMEOUT
    assert ph.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT
    assert ph.read1ByteTxRx(port, 1, A("led")) == (0, sdk.COMM_SUCCESS, 0)  # never arrived


def test_offline_servo_silences_later_ids_in_sync_reads(make_rig: MakeRig) -> None:
    rig = make_rig(("XM430-W350", 1), ("XM430-W350", 2), ("XM430-W350", 3))
    ph, port = rig.ph, rig.port
    reader = sdk.GroupSyncRead(port, ph, 132, 4)
    for sid in (1, 2, 3):
        reader.addParam(sid)
    rig.bus.faults.offline(2)
    assert reader.txRxPacket() == sdk.COMM_RX_TIMEOUT
    assert port.getBytesAvailable() == 0  # servo 3 stayed silent too
    assert reader.fastSyncRead() == sdk.COMM_RX_CORRUPT  # cut after servo 1's segment
    rig.bus.faults.clear()
    assert reader.txRxPacket() == sdk.COMM_SUCCESS
    assert reader.fastSyncRead() == sdk.COMM_SUCCESS


def test_sdk_ignores_errors_in_group_reads(make_rig: MakeRig) -> None:
    # SDK defect (docs/emulator.md): GroupSyncRead drops each status' error byte, and the
    # fast variant does not look at the per-servo error bytes either.
    rig = make_rig(("XM430-W350", 1), ("XL330-M288", 2))
    ph, port = rig.ph, rig.port
    rig.s(1).inject_hardware_fault(ct.HardwareFault.OVERHEATING)
    reader = sdk.GroupSyncRead(port, ph, 132, 4)
    reader.addParam(1)
    reader.addParam(2)
    assert reader.txRxPacket() == sdk.COMM_SUCCESS  # the alert bit is not reported
    beyond = sdk.GroupSyncRead(port, ph, 600, 4)  # inside XM430's table, beyond XL330's
    beyond.addParam(1)
    beyond.addParam(2)
    assert beyond.fastSyncRead() == sdk.COMM_SUCCESS  # servo 2 answered ERR_ACCESS
    assert beyond.getData(2, 600, 4) == 0
    (status,) = p2.Parser().feed(
        rig.bus.handle(
            p2.encode_instruction(
                0xFE, Opcode.FAST_SYNC_READ, p2.make_sync_read_params(600, 4, [1, 2])
            )
        )[0].data
    )
    assert isinstance(status, p2.Status)
    segments = p2.decode_fast_read_status(status, [4, 4])
    assert [s.error for s in segments] == [ct.ALERT_BIT, ct.ErrorNumber.ACCESS]


def test_wire_model_delays_replies(make_rig: MakeRig) -> None:
    rig = make_rig(
        ("XM430-W350", 1),
        timing=WireTiming(True, 57_600, usb_latency_s=0.002),
        baud=57_600,
    )
    ph, port = rig.ph, rig.port
    request = len(p2.encode_instruction(1, Opcode.PING))
    reply = len(p2.encode_status(1, 0, bytes(3)))
    limit = transaction_time_s(request, [reply], 57_600, return_delay_s=500e-6, usb_latency_s=2e-3)
    samples = []
    for _ in range(5):
        t0 = time.monotonic()
        assert ph.ping(port, 1)[1] == sdk.COMM_SUCCESS
        samples.append(time.monotonic() - t0)
    assert min(samples) >= limit * 0.95
    assert min(samples) < limit + 0.05


@pytest.mark.parametrize("fault", list(ct.HardwareFault))
def test_each_hardware_fault_as_the_sdk_sees_it(make_rig: MakeRig, fault: ct.HardwareFault) -> None:
    rig = make_rig(("XM430-W350", 1))
    ph, port = rig.ph, rig.port
    shutdown, _, _ = ph.read1ByteTxRx(port, 1, A("shutdown"))
    ph.write1ByteTxRx(port, 1, A("torque_enable"), 1)
    assert ph.ping(port, 1)[2] == 0
    rig.s(1).inject_hardware_fault(fault)
    status, result, error = ph.read1ByteTxRx(port, 1, A("hardware_error_status"))
    assert (status, result, error) == (fault.value, sdk.COMM_SUCCESS, sdk.ERRBIT_ALERT)
    torque = ph.read1ByteTxRx(port, 1, A("torque_enable"))[0]
    assert torque == (0 if shutdown & fault.value else 1)
    assert ph.write1ByteTxRx(port, 1, A("led"), 1) == (sdk.COMM_SUCCESS, sdk.ERRBIT_ALERT)


def test_real_clock_moves_the_servo_in_real_time() -> None:
    bus = Bus(2, MonotonicClock())
    bus.add("XM430-W350", 1)
    ledger = ReplyLedger(bus)
    with PtyBus(ledger) as pty:
        port = LedgerPortHandler(pty.path, ledger)
        assert port.openPort()
        ph = sdk.PacketHandler(2.0)
        try:
            ph.write1ByteTxRx(port, 1, A("torque_enable"), 1)
            ph.write4ByteTxRx(port, 1, A("profile_velocity"), 50)
            ph.write4ByteTxRx(port, 1, A("goal_position"), 4000)
            first = ph.read4ByteTxRx(port, 1, A("present_position"))[0]
            time.sleep(0.3)
            later = ph.read4ByteTxRx(port, 1, A("present_position"))[0]
        finally:
            port.closePort()
    assert first < later < 4000
