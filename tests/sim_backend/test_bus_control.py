"""The JSON control interface of a running emulator (server thread + client function)."""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from foveate.drivers.control_tables import HardwareFault
from foveate.sim_backend.bus import Bus
from foveate.sim_backend.bus_cli import main as cli_main
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.control_server import (
    ControlError,
    ControlServer,
    control_request,
    handle_request,
)
from foveate.sim_backend.wire_faults import FaultKind


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[SimClock, Bus, Path]]:
    clock = SimClock()
    bus = Bus(2, clock)
    bus.add("XM430-W350", 1)
    bus.add("XL330-M288", 2)
    path = tmp_path / "ctl.sock"
    with ControlServer(bus, path, timeout_s=1.0):
        yield clock, bus, path
    assert not path.exists()


def test_list_inject_state(served: tuple[SimClock, Bus, Path]) -> None:
    clock, bus, path = served
    reply = control_request(path, {"cmd": "list"})
    assert [(s["id"], s["model"], s["torque"], s["position"]) for s in reply["servos"]] == [
        (1, "XM430-W350", False, 2048),
        (2, "XL330-M288", False, 2048),
    ]
    control_request(path, {"cmd": "inject", "id": 2, "fault": "overheating"})
    listed = control_request(path, {"cmd": "list"})["servos"]
    assert listed[1]["hardware_error"] == HardwareFault.OVERHEATING.value
    assert listed[0]["hardware_error"] == 0
    bus.servo(1).write(64, b"\x01")
    bus.servo(1).write(116, (3072).to_bytes(4, "little"))
    clock.advance(3.0)
    state = control_request(path, {"cmd": "state"})["servos"]
    assert state[0]["id"] == 1
    assert state[0]["angle_rad"] == pytest.approx(bus.servo(1).output_angle_rad())
    assert state[0]["angle_rad"] > 1.5


def test_wire_faults_and_clear(served: tuple[SimClock, Bus, Path]) -> None:
    _, bus, path = served
    reply = control_request(path, {"cmd": "wire", "fault": {"kind": "drop", "id": 1, "count": 2}})
    assert reply["fault"]["kind"] == "drop" and reply["fault"]["count"] == 2
    (fault,) = bus.faults.active()
    assert fault.kind is FaultKind.DROP and fault.servo_id == 1
    control_request(path, {"cmd": "wire", "fault": {"kind": "offline", "id": 2}})
    assert len(control_request(path, {"cmd": "faults"})["faults"]) == 2
    assert control_request(path, {"cmd": "clear", "id": 2})["removed"] == 1
    assert control_request(path, {"cmd": "clear"})["removed"] == 1
    assert not bus.faults


def test_set_env(served: tuple[SimClock, Bus, Path]) -> None:
    clock, bus, path = served
    control_request(path, {"cmd": "set_env", "id": 1, "input_voltage_v": 20.0})
    clock.advance(0.01)
    assert bus.servo(1).hardware_error_bits & HardwareFault.INPUT_VOLTAGE.value
    assert bus.servo(2).hardware_error_bits == 0


def test_errors_are_reported(served: tuple[SimClock, Bus, Path]) -> None:
    _, _, path = served
    with pytest.raises(ControlError, match="unknown hardware fault 'melt'"):
        control_request(path, {"cmd": "inject", "id": 1, "fault": "melt"})
    with pytest.raises(ControlError, match="no servo id 9"):
        control_request(path, {"cmd": "inject", "id": 9, "fault": "overload"})
    with pytest.raises(ControlError, match="unknown wire fault kind"):
        control_request(path, {"cmd": "wire", "fault": {"kind": "zap"}})
    with pytest.raises(ControlError, match="unknown control command 'fly'"):
        control_request(path, {"cmd": "fly"})
    # several requests on one connection, and a malformed line
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(2.0)
        sock.connect(str(path))
        sock.sendall(b'{"cmd": "ping"}\nnot json\n')
        buf = b""
        while buf.count(b"\n") < 2:
            buf += sock.recv(4096)
    first, second = (json.loads(line) for line in buf.splitlines()[:2])
    assert first == {"ok": True}
    assert second["ok"] is False and "bad request" in second["error"]


def test_unreachable_server(tmp_path: Path) -> None:
    with pytest.raises(ControlError, match="control server at"):
        control_request(tmp_path / "none.sock", {"cmd": "list"}, timeout_s=0.2)


def test_handle_request_without_socket() -> None:
    bus = Bus(1, SimClock())
    bus.add("AX-12A", 3)
    reply = handle_request(bus, {"cmd": "list"})
    assert reply["servos"][0]["model"] == "AX-12A" and reply["servos"][0]["position"] == 512
    bad = handle_request(bus, {"cmd": "inject", "id": 3, "fault": "motor_encoder"})
    assert bad["ok"] is False and "cannot report MOTOR_ENCODER" in bad["error"]


def test_sim_fault_command(
    served: tuple[SimClock, Bus, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    _, bus, path = served
    assert cli_main(["sim-fault", "--control", str(path), "wire", "corrupt", "--id", "2"]) == 0
    assert json.loads(capsys.readouterr().out)["fault"]["kind"] == "corrupt"
    assert bus.faults.active()[0].servo_id == 2
    assert cli_main(["sim-fault", "--control", str(path), "inject", "1", "overload"]) == 0
    assert bus.servo(1).hardware_error_bits == HardwareFault.OVERLOAD.value
    capsys.readouterr()
    assert cli_main(["sim-fault", "--control", str(path), "list"]) == 0
    assert len(json.loads(capsys.readouterr().out)["servos"]) == 2
    assert cli_main(["sim-fault", "--control", str(path), "set-env", "--load", "0.5"]) == 0
    assert cli_main(["sim-fault", "--control", str(path), "clear"]) == 0
    assert not bus.faults
    code = cli_main(["sim-fault", "--control", str(path) + ".x", "list"])
    assert code == 69 and "control server at" in capsys.readouterr().err


def test_brownout_latches_input_voltage_and_restores_the_supply(
    served: tuple[SimClock, Bus, Path],
) -> None:
    import time

    clock, bus, path = served
    before = bus.servo(1).input_voltage_v
    reply = control_request(path, {"cmd": "brownout", "id": 1, "volts": 7.0, "for_s": 0.2})
    assert reply["ok"] and reply["restore_volts"] == pytest.approx(before)
    assert bus.servo(1).input_voltage_v == pytest.approx(7.0)
    assert bus.servo(1).hardware_error_bits & HardwareFault.INPUT_VOLTAGE.value
    deadline = time.monotonic() + 5.0
    while bus.servo(1).input_voltage_v < 7.5 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert bus.servo(1).input_voltage_v == pytest.approx(reply["restore_volts"])
    # The firmware's latch stays until a reboot, whatever the supply does.
    assert bus.servo(1).hardware_error_bits & HardwareFault.INPUT_VOLTAGE.value
    with pytest.raises(ControlError, match="for_s"):
        control_request(path, {"cmd": "brownout", "id": 1, "volts": 7.0})


def test_power_cycle_loses_ram_and_keeps_eeprom(served: tuple[SimClock, Bus, Path]) -> None:
    clock, bus, path = served
    s = bus.servo(1)
    s.write_field("return_delay_time", 3)  # EEPROM
    s.write_field("torque_enable", 1)  # RAM
    s.write_field("bus_watchdog", 5)  # RAM
    assert control_request(path, {"cmd": "power_cycle", "id": 1})["ok"]
    clock.advance(1.0)
    assert s.read_field("torque_enable") == 0 and s.read_field("bus_watchdog") == 0
    assert s.read_field("return_delay_time") == 3


def test_unplug_and_camera_commands_need_the_sim_process(
    served: tuple[SimClock, Bus, Path],
) -> None:
    clock, bus, path = served
    with pytest.raises(ControlError, match="foveate sim"):
        control_request(path, {"cmd": "unplug_bus", "for_s": 1.0})


def test_sim_fault_power_cycle_and_brownout_commands(
    served: tuple[SimClock, Bus, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    clock, bus, path = served
    assert cli_main(["sim-fault", "--control", str(path), "power-cycle", "--id", "2"]) == 0
    assert json.loads(capsys.readouterr().out) == {"ok": True, "id": 2}
    argv = ["sim-fault", "--control", str(path), "brownout", "--id", "1", "--volts", "6.5"]
    assert cli_main([*argv, "--for", "0.1"]) == 0
    assert json.loads(capsys.readouterr().out)["volts"] == 6.5
    # Only `foveate sim` can unplug its pty: the emulator refuses, exit 69.
    assert cli_main(["sim-fault", "--control", str(path), "unplug-bus", "--for", "1"]) == 69
