"""The unmodified ROBOTIS dynamixel-sdk (Protocol 1.0) against emulated AX-12A and MX-28.

The servos run on a simulated clock, but over the pty the emulator answers on its own
thread, in real time, and the SDK declares a reply lost by the wall clock (its packet
timeout, raised to PACKET_TIMEOUT_MS). On a loaded host that thread can be off the CPU
for longer than that, and a reply the emulator did send would count as lost. The pty
rigs therefore keep a ``ReplyLedger`` of the exchange (``conftest``): the port's timeout
only runs out once the emulator owes no reply.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import dynamixel_sdk as sdk
import pytest

from foveate.drivers import control_tables as ct
from foveate.sim_backend import protocol1 as p1
from foveate.sim_backend.bus import Bus
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.instructions import Opcode
from foveate.sim_backend.servo import REBOOT_DURATION_S
from foveate.sim_backend.transport import PtyBus, register_bus, unregister_bus

from .conftest import InProcessPortHandler, LedgerPortHandler, ReplyLedger, Rig, SlackPortHandler

AX = ct.get_model("AX-12A")
MX = ct.get_model("MX-28")


def A(name: str, model: ct.ModelSpec = AX) -> int:
    return model.field(name).address


MakeRig = Callable[..., Rig]


@pytest.fixture
def make_rig(request: pytest.FixtureRequest) -> Iterator[MakeRig]:
    closers: list[Callable[[], None]] = []

    def make(*servos: tuple[str, int], transport: str = "pty") -> Rig:
        clock = SimClock()
        bus = Bus(1, clock)
        for model, sid in servos:
            bus.add(model, sid)
        if transport == "pty":
            ledger = ReplyLedger(bus)
            pty = PtyBus(ledger)
            closers.append(pty.close)
            port: SlackPortHandler = LedgerPortHandler(pty.path, ledger)
        else:
            name = f"sdk1-{request.node.name}"
            url = register_bus(name, bus)
            closers.append(lambda: unregister_bus(name))
            port = InProcessPortHandler(url)
        assert port.openPort()
        closers.append(port.closePort)
        return Rig(clock, bus, port, sdk.PacketHandler(1.0))

    yield make
    for close in reversed(closers):
        close()


@pytest.mark.parametrize("transport", ["pty", "inproc"])
@pytest.mark.parametrize("model", ["AX-12A", "MX-28"])
def test_ping_read_write(make_rig: MakeRig, model: str, transport: str) -> None:
    spec = ct.get_model(model)
    rig = make_rig((model, 5), transport=transport)
    ph, port = rig.ph, rig.port
    assert ph.ping(port, 5) == (spec.model_number, sdk.COMM_SUCCESS, 0)
    assert ph.ping(port, 6)[1] == sdk.COMM_RX_TIMEOUT
    assert ph.read1ByteTxRx(port, 5, A("firmware_version", spec))[0] == spec.firmware_version
    assert ph.write1ByteTxRx(port, 5, A("led", spec), 1) == (sdk.COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 5, A("led", spec)) == (1, sdk.COMM_SUCCESS, 0)
    assert ph.write2ByteTxRx(port, 5, A("moving_speed", spec), 300) == (sdk.COMM_SUCCESS, 0)
    assert ph.read2ByteTxRx(port, 5, A("moving_speed", spec))[0] == 300


def test_goal_moves_servo_and_angle_limit_bit(make_rig: MakeRig) -> None:
    rig = make_rig(("AX-12A", 1))
    ph, port = rig.ph, rig.port
    start = ph.read2ByteTxRx(port, 1, A("present_position"))[0]
    assert start == 512
    ph.write2ByteTxRx(port, 1, A("moving_speed"), 200)
    assert ph.write2ByteTxRx(port, 1, A("goal_position"), 700) == (sdk.COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 1, A("torque_enable"))[0] == 1  # goal turns torque on
    seen = []
    for _ in range(15):
        rig.clock.advance(0.1)
        seen.append(ph.read2ByteTxRx(port, 1, A("present_position"))[0])
    assert seen == sorted(seen) and 512 < seen[1] < 700
    assert abs(seen[-1] - 700) <= 1
    assert ph.write1ByteTxRx(port, 1, A("torque_enable"), 0) == (sdk.COMM_SUCCESS, 0)
    assert ph.write2ByteTxRx(port, 1, A("cw_angle_limit"), 300) == (sdk.COMM_SUCCESS, 0)
    result, error = ph.write2ByteTxRx(port, 1, A("goal_position"), 100)
    assert result == sdk.COMM_SUCCESS and error & sdk.protocol1_packet_handler.ERRBIT_ANGLE
    assert (
        "Goal position" in ph.getRxPacketError(error) or error == ct.Protocol1ErrorBit.ANGLE_LIMIT
    )


def test_range_instruction_and_checksum_bits(make_rig: MakeRig) -> None:
    rig = make_rig(("AX-12A", 1))
    ph, port = rig.ph, rig.port
    assert ph.write1ByteTxRx(port, 1, A("led"), 7)[1] == ct.Protocol1ErrorBit.RANGE
    assert ph.action(port, 1) == sdk.COMM_SUCCESS
    # the SDK does not return the ACTION error; read the status itself
    pkt = p1.encode_instruction(1, Opcode.ACTION)
    port.clearPort()
    port.writePort(pkt)
    port.setPacketTimeout(6)
    rx, result = ph.rxPacket(port)
    assert result == sdk.COMM_SUCCESS and rx[4] == ct.Protocol1ErrorBit.INSTRUCTION
    bad = p1.encode_instruction(1, Opcode.READ, bytes([36, 2]))
    port.clearPort()
    port.writePort(bad[:-1] + bytes([bad[-1] ^ 0x0F]))
    port.setPacketTimeout(6)
    rx, result = ph.rxPacket(port)
    assert result == sdk.COMM_SUCCESS and rx[4] == sdk.protocol1_packet_handler.ERRBIT_CHECKSUM


def test_eeprom_lock(make_rig: MakeRig) -> None:
    rig = make_rig(("MX-28", 1))
    ph, port = rig.ph, rig.port
    rdt = A("return_delay_time", MX)
    assert ph.write1ByteTxRx(port, 1, rdt, 10) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, A("lock", MX), 1) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, rdt, 20)[1] == ct.Protocol1ErrorBit.RANGE
    assert ph.read1ByteTxRx(port, 1, rdt)[0] == 10


def test_hardware_error_bits_in_status(make_rig: MakeRig) -> None:
    rig = make_rig(("AX-12A", 1))
    ph, port = rig.ph, rig.port
    rig.bus.servo(1).inject_hardware_fault(ct.HardwareFault.OVERLOAD)
    _, result, error = ph.read1ByteTxRx(port, 1, A("led"))
    assert result == sdk.COMM_SUCCESS
    assert error == sdk.protocol1_packet_handler.ERRBIT_OVERLOAD
    assert "Overload" in ph.getRxPacketError(error) or error & 0x20


def test_reg_write_action_reset_sync_write(make_rig: MakeRig) -> None:
    rig = make_rig(("AX-12A", 1), ("AX-12A", 2))
    ph, port = rig.ph, rig.port
    assert ph.regWriteTxRx(port, 1, A("led"), 1, [1]) == (sdk.COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 1, A("registered"))[0] == 1
    assert ph.action(port, sdk.BROADCAST_ID) == sdk.COMM_SUCCESS
    assert ph.read1ByteTxRx(port, 1, A("led"))[0] == 1
    writer = sdk.GroupSyncWrite(port, ph, A("moving_speed"), 2)
    writer.addParam(1, [100, 0])
    writer.addParam(2, [200, 0])
    assert writer.txPacket() == sdk.COMM_SUCCESS
    assert [ph.read2ByteTxRx(port, s, A("moving_speed"))[0] for s in (1, 2)] == [100, 200]
    assert ph.write1ByteTxRx(port, 2, A("id"), 9) == (sdk.COMM_SUCCESS, 0)
    assert ph.ping(port, 9)[1] == sdk.COMM_SUCCESS
    assert ph.factoryReset(port, 9) == (sdk.COMM_SUCCESS, 0)
    rig.clock.advance(REBOOT_DURATION_S)
    assert ph.ping(port, 9)[1] == sdk.COMM_RX_TIMEOUT  # RESET restored ID 1
    assert ph.reboot(port, 1)[0] == sdk.COMM_NOT_AVAILABLE  # 1.0 has no REBOOT


def test_bulk_read_mx(make_rig: MakeRig) -> None:
    rig = make_rig(("MX-28", 1), ("MX-28", 2))
    ph, port = rig.ph, rig.port
    ph.write2ByteTxRx(port, 2, A("goal_position", MX), 1500)
    reader = sdk.GroupBulkRead(port, ph)
    reader.addParam(1, A("model_number", MX), 2)
    reader.addParam(2, A("goal_position", MX), 2)
    # SDK defect (docs/emulator.md): GroupBulkRead passes 4 arguments to
    # Protocol1PacketHandler.bulkReadTx, which takes 3.
    with pytest.raises(TypeError):
        reader.txRxPacket()
    port.is_using = False
    params = [2, 1, A("model_number", MX), 2, 2, A("goal_position", MX)]
    assert ph.bulkReadTx(port, params, len(params)) == sdk.COMM_SUCCESS
    data1, result1, _ = ph.readRx(port, 1, 2)
    data2, result2, _ = ph.readRx(port, 2, 2)
    assert (result1, result2) == (sdk.COMM_SUCCESS, sdk.COMM_SUCCESS)
    assert int.from_bytes(bytes(data1), "little") == MX.model_number
    assert int.from_bytes(bytes(data2), "little") == 1500


def test_sdk_ping_needs_read_replies(make_rig: MakeRig) -> None:
    # SDK behaviour (docs/emulator.md): Protocol 1.0 ping() sends PING and then a READ of
    # the model number, so with Status Return Level 0 it fails although PING is answered.
    rig = make_rig(("AX-12A", 1))
    ph, port = rig.ph, rig.port
    ph.write1ByteTxOnly(port, 1, A("status_return_level"), 0)
    assert ph.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT
    _, result, error = ph.txRxPacket(port, [0, 0, 1, 2, Opcode.PING, 0])
    assert (result, error) == (sdk.COMM_SUCCESS, 0)
    assert ph.broadcastPing(port)[1] == sdk.COMM_NOT_AVAILABLE


def test_wire_faults_protocol1(make_rig: MakeRig) -> None:
    rig = make_rig(("AX-12A", 1))
    ph, port, faults = rig.ph, rig.port, rig.bus.faults
    faults.drop(1, count=1)
    t0 = time.monotonic()
    assert ph.read2ByteTxRx(port, 1, A("present_position"))[1] == sdk.COMM_RX_TIMEOUT
    assert time.monotonic() - t0 < 0.5
    faults.corrupt(1, count=1)
    assert ph.read2ByteTxRx(port, 1, A("present_position"))[1] == sdk.COMM_RX_CORRUPT
    faults.offline(1, count=1)
    assert ph.write1ByteTxRx(port, 1, A("led"), 1)[0] == sdk.COMM_RX_TIMEOUT
    assert ph.read1ByteTxRx(port, 1, A("led")) == (0, sdk.COMM_SUCCESS, 0)
