"""A servo's brown-out and power cycle, handled by the daemon between ticks (simulated
rig and time), and the process-level hot-plug bench cases, short."""

from __future__ import annotations

import pytest

from foveate.daemon.app.service import CommandError, Daemon
from foveate.daemon.bench import hotplug
from foveate.daemon.core.behaviour import State
from foveate.daemon.core.loop import FaultCause

from .conftest import sim_config


@pytest.fixture
def daemon():
    cfg = sim_config(
        status={"endpoint": "tcp://127.0.0.1:*"}, commands={"endpoint": "tcp://127.0.0.1:*"}
    )
    d = Daemon(cfg)
    d.start()
    yield d
    d.shutdown()


def test_brownout_faults_naming_the_servo_and_resumes_once_the_voltage_is_back(daemon) -> None:
    daemon.run(duration_s=1.5)
    assert daemon.rig.behaviour.state is State.PURSUIT
    servo = daemon.rig.sim.bus.servo(2)
    servo.set_environment(input_voltage_v=7.0)
    daemon.run(duration_s=0.3)
    loop = daemon.rig.loop
    assert daemon.rig.behaviour.state is State.FAULT and loop.fault_kind is FaultCause.ALERT
    assert "servo id 2" in loop.fault_reason and "7.0 V" in loop.fault_reason
    assert max(abs(daemon.rig.sim.bus.servo(i).output_velocity_rad_s()) for i in (1, 2)) < 0.05
    with pytest.raises(CommandError, match="servo id 2: input voltage 7.0 V"):
        daemon.resume()
    assert daemon.rig.behaviour.state is State.FAULT
    servo.set_environment(input_voltage_v=12.0)
    daemon.resume()
    daemon.run(duration_s=2.0)
    assert daemon.rig.behaviour.state is State.PURSUIT
    assert servo.hardware_error_bits == 0


def test_a_power_cycled_servo_is_reconfigured_and_tracking_goes_on(daemon) -> None:
    daemon.run(duration_s=1.5)
    servo = daemon.rig.sim.bus.servo(1)
    servo.power_cycle()
    assert servo.read_field("torque_enable") == 0 and servo.read_field("bus_watchdog") == 0
    daemon.run(duration_s=2.5)
    assert servo.read_field("torque_enable") == 1 and servo.read_field("bus_watchdog") > 0
    assert daemon.rig.behaviour.state is State.PURSUIT


def test_bus_unplug_case_short() -> None:
    result = hotplug.bus_unplug(stable_s=2.0, away_s=1.0)
    assert result["events"][:3] == ["state:FAULT", "bus_lost", "bus_restored"], result
    assert result["stopped_while_away"] and not result["restarted"], result
    # The bench's goal is 1.5 s; on a shared machine the test bounds it generously.
    assert result["pursuit_after_return_ms"] is not None, result
    assert result["pursuit_after_return_ms"] < 5000, result


def test_camera_unplug_case_short() -> None:
    result = hotplug.camera_unplug(away_s=1.0)
    assert result["statuses_while_away"] > 0 and result["pursuit_while_away"] == 0, result
    # The frame endpoint goes away: the source says it is reconnecting, not just stale.
    assert "reconnecting" in result["camera_states"], result
    assert result["pursuit_after_return_ms"] is not None, result


def _daemon(**bus: object) -> Daemon:
    # The ideal follower: these are tests of the link, and on the physical plant a
    # re-acquisition after a resume may still be in its saccade at the instant looked at.
    cfg = sim_config(
        ideal=True,
        status={"endpoint": "tcp://127.0.0.1:*"},
        commands={"endpoint": "tcp://127.0.0.1:*"},
        bus=bus,
    )
    d = Daemon(cfg)
    d.start()
    return d


@pytest.mark.parametrize("auto", [True, False])
def test_a_lost_port_faults_then_reconnects_per_bus_reconnect(auto: bool) -> None:
    d = _daemon(reconnect=auto)
    try:
        d.run(duration_s=1.5)
        assert d.rig.behaviour.state is State.PURSUIT
        d.rig.head.release_port()  # as the driver does when the adapter vanished
        events: list[str] = []
        d.reporter.publish_event = lambda kind, **f: events.append(kind)  # type: ignore[method-assign]
        d.run(duration_s=0.05)
        assert "bus_lost" in events and "bus_restored" in events  # the URL is always there
        assert events.index("bus_lost") < events.index("bus_restored")
        d.run(duration_s=2.0)
        if auto:
            assert d.rig.behaviour.state is State.PURSUIT
        else:
            assert d.rig.behaviour.state is State.FAULT
            assert "resume" in (d.rig.loop.fault_reason or "")
            d.resume()
            d.run(duration_s=2.0)
            assert d.rig.behaviour.state is State.PURSUIT
        assert d.link.state.value == "connected" and d.link.losses == 1
    finally:
        d.shutdown()
