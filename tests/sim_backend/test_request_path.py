"""The emulator's short paths give what the general ones give, byte for byte and bit for bit.

The control loop's two packets (a Fast Sync Read of Present Velocity + Position, a Sync
Write of Goal Position) take short paths: a WRITE of exactly Goal Position skips the
general decoding and dispatch, a repeated request is parsed once, the position law keeps
its constants until the inputs change. Each test runs the same sequence through both
paths and compares every reply and the servos' whole state.
"""

from __future__ import annotations

import dataclasses
import math
import random
from typing import Any

import pytest

from foveate.drivers.control_tables import BROADCAST_ID, ErrorNumber
from foveate.sim_backend import protocol2 as p2
from foveate.sim_backend.bus import Bus
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.framing import Corrupt, Instruction
from foveate.sim_backend.instructions import Opcode
from foveate.sim_backend.motion import Segment, State, plan_position
from foveate.sim_backend.plant import Dynamics

_IDS = (1, 2)
_FAST_READ = p2.encode_instruction(
    BROADCAST_ID, Opcode.FAST_SYNC_READ, p2.make_sync_read_params(128, 8, _IDS)
)


def _write(sid: int, address: int, data: bytes) -> bytes:
    return p2.encode_instruction(sid, Opcode.WRITE, p2.make_write_params(address, data))


def _sync_goal(goals: list[int]) -> bytes:
    items = [
        (sid, g.to_bytes(4, "little", signed=True)) for sid, g in zip(_IDS, goals, strict=True)
    ]
    return p2.encode_instruction(
        BROADCAST_ID, Opcode.SYNC_WRITE, p2.make_sync_write_params(116, 4, items)
    )


def _requests(seed: int) -> list[tuple[float, bytes]]:
    """(clock step, bytes) of a control loop with the things that change its path mixed in:
    goals outside the limits, profile and gain writes, torque off and on, Extended
    Position mode, a bus watchdog that expires, set-point reads of every kind."""
    rng = random.Random(seed)
    out: list[tuple[float, bytes]] = []
    for sid in _IDS:
        out += [(0.0, _write(sid, 9, b"\x00")), (0.0, _write(sid, 64, b"\x01"))]
    for _ in range(1500):
        dt = rng.choice((0.0, 2e-4, 1e-3, 2.5e-3, 0.01, 0.03))
        x = rng.random()
        if x < 0.7:
            goals = [rng.randint(1200, 2900) for _ in _IDS]
            if rng.random() < 0.05:
                goals[0] = rng.choice((-20, 4100, 5000))  # outside the position limits
            out += [(dt, _FAST_READ), (0.0, _sync_goal(goals))]
        elif x < 0.78:
            sid = rng.choice(_IDS)
            addr, data = rng.choice(
                [
                    (112, rng.randint(0, 300).to_bytes(4, "little")),  # profile velocity
                    (108, rng.randint(0, 100).to_bytes(4, "little")),  # profile acceleration
                    (84, rng.randint(0, 1500).to_bytes(2, "little")),  # position P gain
                    (98, bytes([rng.choice((0, 0, 2))])),  # bus watchdog (20 ms units)
                    (116, rng.randint(0, 4095).to_bytes(4, "little")),  # WRITE of the goal
                ]
            )
            out.append((dt, _write(sid, addr, data)))
        elif x < 0.82:
            out.append((dt, _write(rng.choice(_IDS), 64, bytes([rng.choice((0, 1))]))))
        elif x < 0.84:
            sid = rng.choice(_IDS)
            mode = rng.choice((3, 4))  # Position, Extended Position
            out += [(dt, _write(sid, 64, b"\x00")), (0.0, _write(sid, 11, bytes([mode])))]
            out.append((0.0, _write(sid, 64, b"\x01")))
        else:
            addr, length = rng.choice(((0, 147), (124, 16), (128, 8), (132, 4)))
            read = p2.make_sync_read_params(addr, length, _IDS)
            out.append((dt, p2.encode_instruction(BROADCAST_ID, Opcode.SYNC_READ, read)))
    return out


def _run(requests: list[tuple[float, bytes]], *, short_path: bool) -> tuple[list[Any], int]:
    clock = SimClock()
    bus = Bus(2, clock)
    servos = [bus.add("XM430-W350", sid, seed=sid, dynamics=Dynamics.PHYSICAL) for sid in _IDS]
    taken = [0]
    for servo in servos:
        if short_path:
            inner = servo._write_goal_position

            def counted(data: bytes, inner: Any = inner) -> None:
                taken[0] += 1
                inner(data)

            servo._write_goal_position = counted  # type: ignore[method-assign]
        else:
            servo._goal_addr = -1  # every write through _write_block
    trace: list[Any] = []
    for dt, request in requests:
        clock.advance(dt)
        trace.append([(r.data, r.delay_s, r.source_id) for r in bus.feed(request)])
    for servo in servos:
        plant = servo._plant
        trace.append(
            (
                bytes(servo._regs.mem),
                plant.position_rad,
                plant.velocity_rad_s,
                plant.current_a,
                plant.temperature_c,
                plant.steps,
                servo.watchdog_error,
            )
        )
    return trace, taken[0]


@pytest.mark.parametrize("seed", [1, 2])
def test_goal_position_short_path_matches_the_general_write(seed: int) -> None:
    requests = _requests(seed)
    short, taken = _run(requests, short_path=True)
    general, none = _run(requests, short_path=False)
    assert none == 0
    assert taken > 1000  # the loop's writes did take the short path
    assert len(short) == len(general)
    for k, (a, b) in enumerate(zip(short, general, strict=True)):
        assert a == b, f"request {k} differs"


def test_a_refused_goal_is_refused_alike_on_both_paths() -> None:
    for short_path in (True, False):
        clock = SimClock()
        bus = Bus(2, clock)
        servo = bus.add("XM430-W350", 1)
        if not short_path:
            servo._goal_addr = -1
        servo.write_field("torque_enable", 1)
        status = bus.feed(_write(1, 116, (5000).to_bytes(4, "little")))[0].data
        assert status[8] == ErrorNumber.DATA_LIMIT
        assert servo.read_field("goal_position") == 2048


def test_a_repeated_request_parses_to_the_same_packet() -> None:
    parser = p2.Parser()
    first = parser.feed(_FAST_READ)
    again = parser.feed(_FAST_READ)
    assert first == again and len(first) == 1 and isinstance(first[0], Instruction)
    # split over two chunks, then with a leading byte of noise: the same packet again
    assert parser.feed(_FAST_READ[:5]) == [] and parser.feed(_FAST_READ[5:]) == first
    assert parser.feed(b"\x00" + _FAST_READ) == first
    assert parser.pending() == 0


def test_a_repeated_corrupt_packet_is_reported_every_time() -> None:
    bad = bytearray(_FAST_READ)
    bad[-1] ^= 0xFF
    parser = p2.Parser()
    for _ in range(3):
        (packet,) = parser.feed(bytes(bad))
        assert isinstance(packet, Corrupt)


def test_a_repeated_read_to_a_servo_with_a_crc_error_still_gets_the_crc_status() -> None:
    bus = Bus(2, SimClock())
    bus.add("XM430-W350", 1)
    bad = bytearray(p2.encode_instruction(1, Opcode.READ, p2.make_read_params(132, 4)))
    bad[-2] ^= 0x01
    for _ in range(3):
        (reply,) = bus.feed(bytes(bad))
        assert reply.data[8] == ErrorNumber.CRC


def test_position_law_constants_follow_load_supply_and_gains_changed_between_steps() -> None:
    from foveate.sim_backend.firmware_control import DriveInputs, DriveLaw
    from foveate.sim_backend.physical_plant import PhysicalPlant
    from foveate.sim_backend.plant import motor_for
    from foveate.sim_backend.servo_physics import physics_for

    def inputs(p_gain: int) -> DriveInputs:
        return DriveInputs(law=DriveLaw.POSITION, p_gain=p_gain, d_gain=40, pwm_limit=0.8)

    def plant() -> PhysicalPlant:
        p = PhysicalPlant(
            motor_for("XM430-W350"), physics_for("XM430-W350"), 0.0, 0.0, ticks_per_rad=652.0
        )
        p.drive(inputs(800))
        return p

    fast, ref = plant(), plant()
    t = 0.0
    changes = [("load_nm", 0.3), ("voltage_v", 9.0), ("drive", inputs(300)), ("load_nm", -0.2)]
    for k, (what, value) in enumerate(changes):
        for p in (fast, ref):
            p.command(plan_position(t, p.position_rad, p.velocity_rad_s, (-1) ** k, 5.0, 30.0))
            if what == "drive":
                p.drive(value)
            else:
                setattr(p, what, value)
        t += 0.2
        n = fast.steps
        fast.advance(t)
        assert fast.steps > n
        for _ in range(fast.steps - n):
            ref._step(1e-3)
        for name in ("position_rad", "velocity_rad_s", "current_a", "duty", "_i2_integral"):
            assert getattr(fast, name) == getattr(ref, name), (what, name)


def test_motion_values_keep_their_dataclass_semantics() -> None:
    seg = Segment(1.0, 0.5, 2.0, -1.0, 0.25)
    assert seg.t1_s == 1.25
    assert seg == Segment(1.0, 0.5, 2.0, -1.0, 0.25) != Segment(1.0, 0.5, 2.0, -1.0, 0.5)
    same = Segment(t0_s=1.0, p0_rad=0.5, v0_rad_s=2.0, a_rad_s2=-1.0, duration_s=0.25)
    assert hash(seg) == hash(same)
    assert "t1_s" not in repr(seg)
    assert [f.name for f in dataclasses.fields(seg)] == [
        "t0_s", "p0_rad", "v0_rad_s", "a_rad_s2", "duration_s",
    ]  # fmt: skip
    with pytest.raises(dataclasses.FrozenInstanceError):
        seg.t0_s = 2.0  # type: ignore[misc]
    forever = Segment(0.0, 1.0, 0.0, 0.0, math.inf)
    assert forever.t1_s == math.inf
    assert State(1.0, 2.0, 3.0) == State(
        position_rad=1.0, velocity_rad_s=2.0, acceleration_rad_s2=3.0
    )
    assert dataclasses.replace(State(1.0, 2.0, 3.0), velocity_rad_s=0.0) == State(1.0, 0.0, 3.0)
