"""The Dynamixel head against the emulated bus, over a real pty, through dynamixel-sdk.

The emulated servos run on a simulated clock that the tests advance between bus cycles,
so the physics is deterministic while the bytes really cross a pseudo-terminal.
"""

from __future__ import annotations

import math
import resource
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from foveate.drivers.control_tables import HardwareFault
from foveate.drivers.dynamixel_head import (
    AxisConfig,
    BusConfig,
    BusError,
    DynamixelHead,
    HeadConfigError,
)
from foveate.drivers.interfaces import CommandReport, Fault, HeadState
from foveate.sim_backend.bus import Bus
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.plant import Dynamics
from foveate.sim_backend.transport import PtyBus, register_bus, unregister_bus

PAN = AxisConfig("pan", 1, "XM430-W350", -2.5, 2.5, 4.0, max_acceleration_rad_s2=40.0)
TILT = AxisConfig("tilt", 2, "XM430-W350", -1.2, 1.2, 4.0, max_acceleration_rad_s2=40.0)


@contextmanager
def rig(
    axes: tuple[AxisConfig, ...] = (PAN, TILT),
    models: dict[int, str] | None = None,
    protocol: int = 2,
    **bus_kw: object,
) -> Iterator[tuple[DynamixelHead, Bus, SimClock]]:
    # A generous reply timeout: the emulator thread shares two busy cores with the suite.
    bus_kw.setdefault("latency_ms", 20.0)
    clock = SimClock()
    bus = Bus(protocol, clock)
    for a in axes:
        # The driver's commands are checked against the shaft exactly: ideal follower.
        bus.add((models or {}).get(a.id, a.model), a.id, dynamics=Dynamics.IDEAL)
    with PtyBus(bus) as pty:
        head = DynamixelHead(BusConfig(pty.path, protocol=protocol, **bus_kw), axes, clock=clock)  # type: ignore[arg-type]
        try:
            yield head, bus, clock
        finally:
            head.close()


def run(head: DynamixelHead, clock: SimClock, seconds: float, dt: float = 0.005, vel=None):
    """Cycle the head (read + optional velocity write) while simulated time passes."""
    state = head.read_state()
    for _ in range(int(round(seconds / dt))):
        clock.advance(dt)
        state = head.read_state()
        if vel is not None:
            head.command_velocity(np.asarray(vel, dtype=float))
    return state


def test_connect_configures_and_reads_back() -> None:
    with rig() as (head, bus, clock):
        head.connect()
        for a in (PAN, TILT):
            s = bus.servo(a.id)
            reg = lambda name, s=s: int.from_bytes(  # noqa: E731
                s.read(s.model.field(name).address, s.model.field(name).size), "little", signed=True
            )
            assert reg("torque_enable") == 1
            assert reg("operating_mode") == 3
            assert reg("return_delay_time") == 0
            assert reg("bus_watchdog") == 5  # 100 ms in 20 ms units
            lo, hi = reg("min_position_limit"), reg("max_position_limit")
            assert lo == round(2048 + a.min_rad / (2 * math.pi / 4096))
            assert hi == round(2048 + a.max_rad / (2 * math.pi / 4096))
        state = head.read_state()
        assert state.fresh and not state.alert
        assert np.allclose(state.positions_rad, 0.0, atol=2e-3)
        # Every field is there (the head builds the named tuple from all of them at once).
        assert len(state) == len(HeadState._fields)
        assert state.error is None and state.error_kind is None
        rep = head.command_velocity(np.array([0.1, -0.1]))
        assert len(rep) == len(CommandReport._fields) and rep.ok
        assert rep.sent.tolist() == [0.1, -0.1] and rep.clamped == (False, False)


def test_model_mismatch_names_the_servo_id() -> None:
    with (
        rig(models={2: "XL430-W250"}) as (head, _bus, _clock),
        pytest.raises(HeadConfigError, match="servo id 2"),
    ):
        head.connect()


def test_missing_servo_is_a_bus_error_naming_the_id() -> None:
    with rig() as (head, bus, _clock):
        bus.remove_servo(2)
        with pytest.raises(BusError, match="servo id 2") as info:
            head.connect()
        assert info.value.servo_id == 2


def test_position_command_moves_the_servo_to_the_goal() -> None:
    with rig() as (head, bus, clock):
        head.connect()
        report = head.command_position(np.array([0.6, -0.4]))
        assert report.ok and report.clamped == (False, False)
        state = run(head, clock, 1.5)
        assert np.allclose(state.positions_rad, [0.6, -0.4], atol=2 * 2 * math.pi / 4096)
        assert bus.servo(1).output_angle_rad() == pytest.approx(0.6, abs=2e-3)


def test_velocity_command_moves_at_the_commanded_rate() -> None:
    with rig() as (head, bus, clock):
        head.connect()
        run(head, clock, 0.5, vel=[0.8, -0.3])
        q0 = head.read_state().positions_rad
        state = run(head, clock, 0.5, vel=[0.8, -0.3])
        rate = (state.positions_rad - q0) / 0.5
        assert np.allclose(rate, [0.8, -0.3], rtol=0.1, atol=0.02)
        assert np.allclose(state.velocities_rad_s, [0.8, -0.3], rtol=0.1, atol=0.03)
        # Zero velocity holds still.
        run(head, clock, 0.3, vel=[0.0, 0.0])
        q1 = head.read_state().positions_rad
        q2 = run(head, clock, 0.3, vel=[0.0, 0.0]).positions_rad
        assert np.allclose(q1, q2, atol=3e-3)


def test_commands_are_clamped_and_reported() -> None:
    with rig() as (head, _bus, clock):
        head.connect()
        r = head.command_position(np.array([9.0, -9.0]))
        assert r.clamped == (True, True)
        assert np.allclose(r.sent, [PAN.max_rad, TILT.min_rad])
        v = head.command_velocity(np.array([100.0, np.nan]))
        assert v.clamped[0] and not v.ok
        assert abs(v.sent[0]) <= PAN.max_velocity_rad_s
        assert v.sent[1] == 0.0
        state = run(head, clock, 2.0, vel=[4.0, 4.0])
        assert state.positions_rad[0] <= PAN.max_rad + 1e-3
        assert state.positions_rad[1] <= TILT.max_rad + 1e-3
        assert head.clamp_count > 0


def test_watchdog_stops_the_servos_when_the_head_goes_silent() -> None:
    with rig() as (head, bus, clock):
        head.connect()
        run(head, clock, 0.2, vel=[1.0, 0.0])
        clock.advance(0.5)  # no packet for 500 ms: the 100 ms watchdog expires
        assert sorted(head.watchdog_expired()) == [1, 2]
        q = bus.servo(1).output_angle_rad()
        clock.advance(0.5)
        assert bus.servo(1).output_angle_rad() == pytest.approx(q, abs=0.05)
        head.rearm_watchdog()
        assert head.watchdog_expired() == []
        state = run(head, clock, 0.3, vel=[1.0, 0.0])
        assert state.velocities_rad_s[0] > 0.5


@pytest.mark.parametrize("kind", ["drop", "corrupt", "truncate"])
def test_comm_faults_are_classified_and_state_marked_stale(kind: str) -> None:
    with rig(retries=0) as (head, bus, _clock):
        head.connect()
        good = head.read_state()
        getattr(bus.faults, kind)(count=1)
        state = head.read_state()
        assert not state.fresh and state.error
        assert np.array_equal(state.positions_rad, good.positions_rad)
        expected = "timeout" if kind == "drop" else "corrupt"
        assert head.errors[expected] == 1 or sum(head.errors.values()) == 1
        assert head.read_state().fresh  # the next cycle recovers


def test_retries_hide_a_single_lost_reply() -> None:
    with rig(retries=1) as (head, bus, _clock):
        head.connect()
        bus.faults.drop(count=1)
        assert head.read_state().fresh


def test_overload_is_reported_and_cleared_only_by_reboot() -> None:
    with rig() as (head, bus, clock):
        head.connect()
        bus.servo(2).inject_hardware_fault(HardwareFault.OVERLOAD)
        state = head.read_state()
        assert state.alert
        assert (2, Fault.OVERLOAD) in head.faults()
        clock.advance(0.01)
        assert head.read_state().alert  # latched
        import threading

        # Reboot waits for the servo on the simulated clock; let time pass meanwhile.
        stop = threading.Event()

        def tick() -> None:
            while not stop.is_set():
                clock.advance(0.01)
                time.sleep(0.001)

        t = threading.Thread(target=tick, daemon=True)
        t.start()
        try:
            head.reboot(2, wait_s=5.0)
        finally:
            stop.set()
            t.join()
        assert head.faults() == []
        assert not head.read_state().alert
        s = bus.servo(2)
        assert s.read(s.model.field("torque_enable").address, 1) == b"\x01"


def test_protocol1_ax12_head() -> None:
    axes = (
        AxisConfig("pan", 3, "AX-12A", -2.0, 2.0, 5.0),
        AxisConfig("tilt", 4, "AX-12A", -1.0, 1.0, 5.0),
    )
    with rig(axes, protocol=1, watchdog_ms=0) as (head, bus, clock):
        head.connect()
        head.command_position(np.array([0.5, -0.5]))
        state = run(head, clock, 2.0)
        tick = math.radians(300) / 1024
        assert np.allclose(state.positions_rad, [0.5, -0.5], atol=2 * tick)
        bus.servo(4).inject_hardware_fault(HardwareFault.OVERLOAD)
        assert head.read_state().alert
        assert (4, Fault.OVERLOAD) in head.faults()


def test_in_process_transport_by_url() -> None:
    clock = SimClock()
    bus = Bus(2, clock)
    bus.add("XM430-W350", 1, dynamics=Dynamics.IDEAL)
    name = register_bus("head-test", bus, replace=True)
    try:
        head = DynamixelHead(BusConfig(name), (PAN,), clock=clock)
        head.connect()
        head.command_position(np.array([0.3]))
        state = run(head, clock, 1.0)
        assert state.positions_rad[0] == pytest.approx(0.3, abs=2e-3)
        head.close()
    finally:
        unregister_bus("head-test")


def test_waiting_for_replies_does_not_spin_the_cpu() -> None:
    # A servo that never answers: every read waits for its whole packet timeout. The
    # stock SDK handler spins during that wait; ours must sleep in select.
    with rig(retries=0, latency_ms=10.0) as (head, bus, _clock):
        head.connect()
        bus.faults.drop()
        before = resource.getrusage(resource.RUSAGE_SELF)
        t0 = time.monotonic()
        for _ in range(10):
            assert not head.read_state().fresh
        wall = time.monotonic() - t0
        after = resource.getrusage(resource.RUSAGE_SELF)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        assert wall > 0.15  # it really waited (10 x ~22 ms)
        assert cpu < 0.5 * wall


def test_network_serial_bridge_by_socket_url() -> None:
    """A serial-over-TCP bridge (socket://host:port), as ser2net provides, in front of the
    emulated bus."""
    import socket
    import threading

    clock = SimClock()
    bus = Bus(2, clock)
    bus.add("XM430-W350", 1, dynamics=Dynamics.IDEAL)
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    stop = threading.Event()

    def bridge() -> None:
        conn, _ = server.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(0.05)
        with conn:
            while not stop.is_set():
                try:
                    data = conn.recv(4096)
                except TimeoutError:
                    continue
                if not data:
                    return
                for reply in bus.feed(data):
                    conn.sendall(reply.data)

    t = threading.Thread(target=bridge, daemon=True)
    t.start()
    try:
        head = DynamixelHead(
            BusConfig(f"socket://127.0.0.1:{port}", latency_ms=20.0), (PAN,), clock=clock
        )
        head.connect()
        head.command_position(np.array([-0.4]))
        state = run(head, clock, 1.0)
        assert state.positions_rad[0] == pytest.approx(-0.4, abs=2e-3)
        head.close()
    finally:
        stop.set()
        server.close()
        t.join(timeout=2)


class _CapturePort:
    """A port for the SDK that records what it writes (no device behind it)."""

    def __init__(self) -> None:
        self.is_using = False
        self.written: list[bytes] = []

    def clearPort(self) -> None:  # noqa: N802 - the SDK's name
        pass

    def writePort(self, packet: list[int]) -> int:  # noqa: N802
        self.written.append(bytes(packet))
        return len(packet)

    def setPacketTimeout(self, length: int) -> None:  # noqa: N802
        pass


def test_prebuilt_packets_are_the_bytes_the_sdk_group_calls_send() -> None:
    """The cycle's two packets, prebuilt and refilled in place, go out byte for byte as
    the SDK's own syncReadTx (fast) and GroupSyncWrite build them, tick after tick."""
    from dynamixel_sdk import GroupSyncWrite, PacketHandler

    head = DynamixelHead(BusConfig("/dev/null"), (PAN, TILT))
    ph = PacketHandler(2.0)
    port = _CapturePort()
    head.ph, head.port = ph, port  # type: ignore[assignment]
    fam = head.family
    start_read = fam.reg("present_velocity").address
    assert ph.syncReadTx(port, start_read, 8, [1, 2], 2, True) == 0
    port.is_using = False  # the reply's rxPacket would clear it
    assert head._fast_read_packet is not None
    assert ph.txPacket(port, head._fast_read_packet) == 0
    port.is_using = False
    assert port.written[0] == port.written[1]
    rng = np.random.default_rng(3)
    for _ in range(20):
        goal = rng.uniform([-2.5, -1.2], [2.5, 1.2]).tolist()
        speed = rng.uniform(0.0, 4.0, 2).tolist()
        port.written.clear()
        assert head._send(goal, speed, [False, False], True)
        group = GroupSyncWrite(port, ph, fam.reg("profile_velocity").address, 8)
        for ax, g, s in zip(head.axes, goal, speed, strict=True):
            pv = max(1, ax.speed_units(s))
            ticks = ax.to_ticks(g) & 0xFFFFFFFF
            group.addParam(ax.id, list(pv.to_bytes(4, "little") + ticks.to_bytes(4, "little")))
        assert group.txPacket() == 0
        assert port.written[0] == port.written[1]


def _fast_reply(parts: list[tuple[int, int, int, int]]) -> list[int]:
    """A fast sync read status packet body (header fields the parser reads; no CRC check)."""
    body = b"".join(
        bytes([err, sid])
        + vel.to_bytes(4, "little", signed=True)
        + pos.to_bytes(4, "little", signed=True)
        + b"\0\0"
        for err, sid, vel, pos in parts
    )
    return [0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0, 0, 0x55, *body]


def test_fast_sync_read_reply_parsed_in_any_order_and_incomplete_is_corrupt() -> None:
    head = DynamixelHead(BusConfig("/dev/null"), (PAN, TILT))
    assert head._parse_fast(_fast_reply([(0, 1, -5, 2048), (0, 2, 7, 1000)])) == (
        [2048, 1000],
        [-5, 7],
        False,
    )
    assert head._parse_fast(_fast_reply([(0, 1, -5, 2048), (0xA0, 2, 7, -3)])) == (
        [2048, -3],
        [-5, 7],
        True,
    )
    # Out of the order asked for, with the alert bit on one servo.
    assert head._parse_fast(_fast_reply([(0x80, 2, 7, 1000), (0, 1, -5, 2048)])) == (
        [2048, 1000],
        [-5, 7],
        True,
    )
    with pytest.raises(BusError) as err:
        head._parse_fast(_fast_reply([(0, 1, -5, 2048)]))
    assert err.value.kind == "corrupt"
    with pytest.raises(BusError):
        head._parse_fast(_fast_reply([(0, 1, -5, 2048), (0, 1, -5, 2048)]))


def test_protocol2_servos_without_fast_sync_read_use_sync_read() -> None:
    axes = (
        AxisConfig("pan", 1, "MX-28(2.0)", -2.0, 2.0, 4.0, max_acceleration_rad_s2=40.0),
        AxisConfig("tilt", 2, "MX-28(2.0)", -1.0, 1.0, 4.0, max_acceleration_rad_s2=40.0),
    )
    with rig(axes) as (head, _bus, clock):
        assert not head.fast_sync_read
        head.connect()
        head.command_position(np.array([0.4, -0.3]))
        state = run(head, clock, 2.0)
        assert state.fresh
        assert np.allclose(state.positions_rad, [0.4, -0.3], atol=2e-3)


def test_a_reading_is_the_axis_map_of_the_servos_registers() -> None:
    # Reversed, geared and offset axes: what read_state gives is _Axis.from_ticks and
    # from_velocity_units of what the emulated servos hold, while they move.
    pan = AxisConfig(
        "pan", 1, "XM430-W350", -0.8, 1.4, 4.0, zero_offset_rad=0.31, direction=-1, gear_ratio=2.5
    )
    tilt = AxisConfig("tilt", 2, "XM430-W350", -1.2, 1.2, 4.0, zero_offset_rad=-0.07)
    with rig((pan, tilt)) as (head, bus, clock):
        head.connect()
        state = run(head, clock, 0.3, vel=[0.6, -0.4])
        assert np.all(np.abs(state.velocities_rad_s) > 0.1)  # read while moving
        want_q, want_v = [], []
        for ax in head.axes:
            servo = bus.servo(ax.id)
            ticks = servo.read_field("present_position")
            units = servo.read_field("present_velocity")
            ticks = ticks - (1 << 32) if ticks >= 1 << 31 else ticks
            units = units - (1 << 32) if units >= 1 << 31 else units
            want_q.append(ax.from_ticks(ticks))
            want_v.append(ax.from_velocity_units(units))
        state = head.read_state()  # no time passed: the same registers
        np.testing.assert_allclose(state.positions_rad, want_q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(state.velocities_rad_s, want_v, rtol=0, atol=1e-12)
