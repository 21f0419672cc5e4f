"""The physical plant: recorded XL330 behaviour, gravity with the torque off, bad payloads."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

import pytest

from foveate.sim_backend.bus import Bus
from foveate.sim_backend.bus_cli import SimBusConfigError, parse_payload
from foveate.sim_backend.clock import SimClock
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
