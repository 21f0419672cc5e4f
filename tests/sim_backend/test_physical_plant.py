"""The physical plant: recorded XL330 behaviour, gravity with the torque off, bad payloads."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

import pytest

from foveate.drivers.control_tables import ErrorNumber, HardwareFault
from foveate.sim_backend.bus import Bus
from foveate.sim_backend.bus_cli import SimBusConfigError, parse_payload
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.firmware_errors import ServoError
from foveate.sim_backend.payload import Payload
from foveate.sim_backend.plant import Dynamics

LOG = Path(__file__).parents[2] / "benchmarks" / "data" / "bam_xl330" / "2026-01-15_10h28m10.json"
TPR = 4096 / (2 * math.pi)


def _xl330() -> tuple[SimClock, object]:
    clock = SimClock()
    bus = Bus(2, clock)
    servo = bus.add(
        "XL330-M288", 1, dynamics=Dynamics.PHYSICAL, payload=Payload.pendulum(0.49, 0.1)
    )
    servo.set_environment(input_voltage_v=7.4)
    return clock, servo


def test_replay_of_a_real_xl330_recording_beats_the_ideal_follower() -> None:
    log = json.loads(LOG.read_text())
    entries = [e for e in log["entries"] if e["timestamp"] <= 2.0]
    clock, servo = _xl330()
    assert servo.hardware_error_bits == 0  # 7.4 V: the real servo kept its torque
    servo.write_field("position_p_gain", log["kp"])
    servo.write_field("torque_enable", 1)
    errors, ideal = [], []
    for e in entries:
        clock.advance(e["timestamp"] - clock.now_s())
        servo.write_field("goal_position", 2048 + round(e["goal_position"] * TPR))
        pos = (servo.read_field("present_position") - 2048) / TPR
        errors.append(abs(pos - e["position"]))
        ideal.append(abs(e["goal_position"] - e["position"]))
    assert statistics.fmean(errors) < 0.1
    assert statistics.fmean(errors) < statistics.fmean(ideal) / 4


def test_loaded_arm_falls_when_the_torque_is_released() -> None:
    clock, servo = _xl330()
    servo.write_field("torque_enable", 1)
    for _ in range(100):
        clock.advance(0.01)
        servo.write_field("goal_position", 2048 + 400)
    lifted = servo.read_field("present_position") - 2048
    assert lifted > 100
    servo.write_field("torque_enable", 0)
    clock.advance(3.0)
    assert abs(servo.read_field("present_position") - 2048) < lifted / 2


@pytest.mark.parametrize("text", ["1:0.5:0", "1:-0.1:0.1", "1:0.5", "x:1:1", "1:0.5:-1"])
def test_unphysical_payload_is_refused_naming_the_flag(text: str) -> None:
    with pytest.raises(SimBusConfigError, match="--payload"):
        parse_payload(text)


def test_a_load_the_motor_cannot_hold_sags_then_trips_the_overload() -> None:
    # 1.5 kg on 0.1 m: m·g·l = 1.47 N·m against the XL330's stall torque at its 7.4 V
    # drive (k_t·0.8·V/R = 0.366·5.92/2.81 = 0.77 N·m): it can lift the arm only to
    # asin(0.77/1.47) ≈ 32° of the 90° asked.
    clock = SimClock()
    servo = Bus(2, clock).add(
        "XL330-M288", 1, dynamics=Dynamics.PHYSICAL, payload=Payload.pendulum(1.5, 0.1)
    )
    servo.set_environment(input_voltage_v=7.4)
    servo.write_field("torque_enable", 1)
    servo.write_field("goal_position", 2048 + 1024)
    for _ in range(50):  # 0.5 s: sagging, still under torque
        clock.advance(0.01)
        servo.read_field("present_position")
    sag_deg = (servo.read_field("present_position") - 2048) * 360 / 4096
    assert 20.0 < sag_deg < 40.0
    assert servo.hardware_error_bits == 0 and servo.torque_enabled
    for _ in range(100):  # held at the stall torque for longer than the detection time
        clock.advance(0.01)
        servo.read_field("present_position")
    assert servo.hardware_error_bits & HardwareFault.OVERLOAD.value
    assert not servo.torque_enabled  # Overload is in the Shutdown default: the arm drops
    clock.advance(3.0)
    assert abs(servo.read_field("present_position") - 2048) < 100


def test_a_load_it_can_hold_does_not_trip() -> None:
    clock, servo = _xl330()  # 0.49 kg on 0.1 m: 0.48 N·m, within the stall torque
    servo.write_field("torque_enable", 1)
    servo.write_field("goal_position", 2048 + 1024)
    for _ in range(300):
        clock.advance(0.01)
        servo.read_field("present_position")
    assert servo.hardware_error_bits == 0 and servo.torque_enabled
    # P only (400/256 PWM units per tick): it holds the arm short of the goal, where the
    # P term's duty plus the gearbox friction balance gravity, above 45° of the 90° asked.
    assert 2048 + 512 < servo.read_field("present_position") < 2048 + 1024


@pytest.mark.parametrize("name", ["position_p_gain", "position_i_gain", "feedforward_1st_gain"])
def test_a_gain_out_of_range_is_a_data_range_error(name: str) -> None:
    _, servo = _xl330()
    with pytest.raises(ServoError) as info:
        servo.write_field(name, 16384)
    assert info.value.kind is ErrorNumber.DATA_RANGE
    servo.write_field(name, 16383)
    assert servo.read_field(name) == 16383


def test_a_load_change_wakes_a_shaft_at_rest() -> None:
    clock, servo = _xl330()  # torque off, the arm hanging at rest: steps are skipped
    clock.advance(1.0)
    rest = servo.read_field("present_position")
    servo.set_environment(load_torque_nm=0.3)  # ≈ m·g·l·sin(39°) for 0.49 kg on 0.1 m
    clock.advance(2.0)
    swung = servo.read_field("present_position") - rest
    # The arm settles where gravity balances the load, within the gearbox friction:
    # |Δθ| ≤ asin(0.3/0.48) = 39° (444 ticks), and it did move.
    assert 100 < abs(swung) < 460


def test_a_voltage_change_wakes_a_held_shaft() -> None:
    clock, servo = _xl330()
    servo.write_field("torque_enable", 1)
    servo.write_field("goal_position", 2048 + 1024)
    clock.advance(3.0)
    held = servo.read_field("present_position")
    servo.set_environment(input_voltage_v=4.0)  # less torque: the arm sags
    clock.advance(2.0)
    assert servo.read_field("present_position") < held - 20


@pytest.mark.parametrize(
    ("payload", "load_nm"),
    [(Payload(), 0.0), (Payload.pendulum(0.49, 0.1), 0.0), (Payload.pendulum(0.3, 0.05), 0.05)],
)
def test_position_law_fast_integration_is_bit_identical_to_the_reference_step(
    payload: Payload, load_nm: float
) -> None:
    """The hoisted Position Control loop equals :meth:`PhysicalPlant._step`, bit for bit,
    through moves, reversals, stiction at rest and the PWM limit."""
    from foveate.sim_backend.firmware_control import DriveInputs, DriveLaw
    from foveate.sim_backend.motion import plan_position
    from foveate.sim_backend.physical_plant import PhysicalPlant
    from foveate.sim_backend.plant import motor_for
    from foveate.sim_backend.servo_physics import physics_for

    def plant() -> PhysicalPlant:
        p = PhysicalPlant(
            motor_for("XL330-M288"), physics_for("XL330-M288"), 0.0, 0.0,
            ticks_per_rad=TPR, payload=payload,
        )  # fmt: skip
        p.load_nm = load_nm
        p.voltage_v = 7.4
        p.drive(
            DriveInputs(
                law=DriveLaw.POSITION, p_gain=400, i_gain=300, d_gain=80, ff1_gain=20,
                ff2_gain=10, p_divisor=256.0, pwm_limit=0.6,
            )
        )  # fmt: skip
        return p

    fast, ref = plant(), plant()
    t = 0.0
    for k, goal_rad in enumerate((1.0, -0.5, -0.5, 0.2, 2.5, 0.0)):
        for p in (fast, ref):
            p.command(plan_position(t, p.position_rad, p.velocity_rad_s, goal_rad, 6.0, 40.0))
        t += 0.25 + 0.05 * k
        n = fast.steps
        fast.advance(t)
        for _ in range(fast.steps - n):
            ref._step(1e-3)
        for name in (
            "position_rad", "velocity_rad_s", "acceleration_rad_s2", "duty", "current_a",
            "motor_torque_nm", "_i2_integral", "_t", "_stuck", "steps",
        ):  # fmt: skip
            assert getattr(fast, name) == getattr(ref, name), name
        assert fast.controller.integral == ref.controller.integral
        assert fast.controller.last_error == ref.controller.last_error
