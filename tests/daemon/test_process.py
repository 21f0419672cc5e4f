"""The daemon as a process, against the simulated rig in another process.

``foveate sim`` runs the plant (emulated bus on a pty, camera frames over ZMQ) on the
real clock; ``foveate run`` connects to it exactly as to hardware. Signals must stop the
servos (checked at the emulator) and exit 0; a bad config exits 78 and sends nothing.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zmq
from polling import wait_until

from foveate.daemon.bench.processes import stop_process
from foveate.sim_backend.bus import Bus
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.control_server import control_request
from foveate.sim_backend.transport import PtyBus

FOVEATE = [sys.executable, "-m", "foveate.daemon"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# Ideal follower: the signal test needs the servos moving at the instant it checks; on the
# physical plant the pan is often in a stick phase (velocity 0) just after PURSUIT begins.
SIM_CONFIG = """
[sim]
trajectory = "sinusoid"
trajectory_params = {pan_amplitude_deg = 10.0, frequency_hz = 0.2}
realtime = true
dynamics = "ideal"
[camera]
focal_px = 400.0
fps = 30.0
"""


def _hw_config(bus: str, frames: str, status_port: int, extra: str = "") -> str:
    return f"""
[rig]
simulated = false
[bus]
port = "{bus}"
latency_ms = 20.0
[camera]
source = "zmq+{frames}"
focal_px = 400.0
fps = 30.0
[status]
endpoint = "tcp://127.0.0.1:{status_port}"
{extra}
"""


@pytest.fixture
def sim_process(tmp_path: Path) -> Iterator[dict[str, str]]:
    link = tmp_path / "bus"
    frames = f"ipc://{tmp_path}/frames"
    control = tmp_path / "control.sock"
    cfg = _write(tmp_path / "sim.toml", SIM_CONFIG)
    proc = subprocess.Popen(
        [
            *FOVEATE,
            "sim",
            "--config",
            str(cfg),
            "--link",
            str(link),
            "--frames",
            frames,
            "--control",
            str(control),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline().strip()
        assert first.startswith("/"), proc.stderr.read() if proc.stderr else first
        yield {"link": str(link), "frames": frames, "control": str(control), "device": first}
    finally:
        stop_process(proc)


def _status(port: int) -> Iterator[dict]:
    ctx = zmq.Context.instance()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, b"status")
    sub.connect(f"tcp://127.0.0.1:{port}")
    try:
        while True:
            if sub.poll(200):
                _topic, data = sub.recv_multipart()
                yield json.loads(data)
            else:
                yield {}
    finally:
        sub.close(linger=0)


def _wait_for(stream: Iterator[dict], pred, timeout_s: float) -> dict:
    end = time.monotonic() + timeout_s
    last: dict = {}
    for msg in stream:
        if msg:
            last = msg
            if pred(msg):
                return msg
        if time.monotonic() > end:
            raise AssertionError(f"condition not reached in {timeout_s} s; last status {last}")
    raise AssertionError("status stream ended")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_the_servos_and_exits_0(sim_process, tmp_path: Path, sig) -> None:
    port = _free_port()
    cfg = _write(tmp_path / "hw.toml", _hw_config(sim_process["link"], sim_process["frames"], port))
    daemon = subprocess.Popen(
        [*FOVEATE, "run", "--config", str(cfg), "--quiet"], stderr=subprocess.PIPE, text=True
    )
    try:
        stream = _status(port)
        _wait_for(stream, lambda m: m["state"] == "PURSUIT", 30.0)

        # the signal must find the head moving (PURSUIT may begin on a target still at rest)
        def moving() -> bool:
            state = control_request(sim_process["control"], {"cmd": "state"})
            return any(abs(s["velocity_rad_s"]) > 0.01 for s in state["servos"])

        assert wait_until(moving, 10.0), "the head never moved in PURSUIT"
        daemon.send_signal(sig)
        rc = daemon.wait(timeout=10)
        assert rc == 0, daemon.stderr.read() if daemon.stderr else rc
        time.sleep(0.2)
        state = control_request(sim_process["control"], {"cmd": "state"})
        assert all(abs(s["velocity_rad_s"]) < 1e-3 for s in state["servos"]), state
        servos = control_request(sim_process["control"], {"cmd": "list"})["servos"]
        assert all(s["torque"] for s in servos)  # holding, not dropped
    finally:
        if daemon.poll() is None:
            daemon.kill()


@pytest.mark.parametrize(
    "extra, key",
    [
        ("[tracking]\ncontroller = 'kalman'", "tracking.controller"),
        ("[loop]\nrate_hz = -5", "loop.rate_hz"),
        ("[loop]\nrate_hz = 200\nspeed = 3", "loop.speed"),
        ("[[axes]]\nname = 'pan'\nid = 999", "axes[0].id"),
    ],
)
def test_bad_config_exits_78_and_sends_nothing(tmp_path: Path, extra: str, key: str) -> None:
    bus = Bus(2, SimClock())
    bus.add("XM430-W350", 1)
    bus.add("XM430-W350", 2)
    with PtyBus(bus) as pty:
        cfg = _write(
            tmp_path / "bad.toml", _hw_config(pty.path, "ipc:///nonexistent", _free_port(), extra)
        )
        proc = subprocess.run(
            [*FOVEATE, "run", "--config", str(cfg), "--quiet"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 78, proc.stderr
        assert key in proc.stderr
        check = subprocess.run(
            [*FOVEATE, "check-config", str(cfg)], capture_output=True, text=True, timeout=60
        )
        assert check.returncode == 78 and key in check.stderr
        time.sleep(0.1)
        assert pty.bytes_in == 0
        assert bus.packets_in == 0


def test_check_config_accepts_the_shipped_configs() -> None:
    root = Path(__file__).resolve().parents[2] / "config"
    files = sorted(root.glob("*.toml"))
    assert files
    for f in files:
        proc = subprocess.run(
            [*FOVEATE, "check-config", str(f)], capture_output=True, text=True, timeout=60
        )
        assert proc.returncode == 0, (f, proc.stderr)


def test_sighup_reloads_a_good_config_and_keeps_the_old_one_on_a_bad_one(tmp_path: Path) -> None:
    port = _free_port()
    base = f"[status]\nendpoint = 'tcp://127.0.0.1:{port}'\n[bus]\nlatency_ms = 20.0\n"
    cfg = _write(tmp_path / "sim.toml", base + "[tracking]\ncontroller = 'exact'\n")
    daemon = subprocess.Popen(
        [*FOVEATE, "run", "--config", str(cfg), "--quiet"], stderr=subprocess.PIPE, text=True
    )
    try:
        stream = _status(port)
        _wait_for(stream, lambda m: m["controller"] == "exact", 30.0)
        _write(cfg, base + "[tracking]\ncontroller = 'decoupled'\n")
        daemon.send_signal(signal.SIGHUP)
        _wait_for(stream, lambda m: m["controller"] == "decoupled", 15.0)
        _write(cfg, base + "[tracking]\ncontroller = 'kalman'\n")
        daemon.send_signal(signal.SIGHUP)
        time.sleep(1.0)
        msg = _wait_for(stream, lambda m: True, 5.0)
        assert msg["controller"] == "decoupled" and daemon.poll() is None
        daemon.send_signal(signal.SIGTERM)
        assert daemon.wait(timeout=10) == 0
        err = daemon.stderr.read() if daemon.stderr else ""
        assert "tracking.controller" in err and "old one keeps running" in err
    finally:
        if daemon.poll() is None:
            daemon.kill()


def test_fault_then_reboot_through_the_command_channel(sim_process, tmp_path: Path) -> None:
    port, cmd_port = _free_port(), _free_port()
    extra = f"[commands]\nendpoint = 'tcp://127.0.0.1:{cmd_port}'\n"
    cfg = _write(
        tmp_path / "hw.toml", _hw_config(sim_process["link"], sim_process["frames"], port, extra)
    )
    daemon = subprocess.Popen(
        [*FOVEATE, "run", "--config", str(cfg), "--quiet"], stderr=subprocess.PIPE, text=True
    )
    endpoint = f"tcp://127.0.0.1:{cmd_port}"

    def cmd(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [*FOVEATE, "cmd", "--endpoint", endpoint, *args],
            capture_output=True,
            text=True,
            timeout=60,
        )

    try:
        stream = _status(port)
        _wait_for(stream, lambda m: m["state"] == "PURSUIT", 30.0)
        control_request(sim_process["control"], {"cmd": "inject", "id": 2, "fault": "overload"})
        _wait_for(stream, lambda m: m["state"] == "FAULT", 10.0)
        status = cmd("status")
        assert status.returncode == 0 and '"FAULT"' in status.stdout
        refused = cmd("reboot_servo", "servo_id=9")
        assert refused.returncode == 1 and "servo id 9" in refused.stdout
        ok = cmd("--timeout", "10", "reboot_servo", "servo_id=2")
        assert ok.returncode == 0, ok.stdout + ok.stderr
        _wait_for(stream, lambda m: m["state"] in ("SACCADE", "PURSUIT"), 20.0)
        servos = control_request(sim_process["control"], {"cmd": "list"})["servos"]
        assert all(s["hardware_error"] == 0 and s["torque"] for s in servos)
        daemon.send_signal(signal.SIGTERM)
        assert daemon.wait(timeout=10) == 0
    finally:
        if daemon.poll() is None:
            daemon.kill()


def test_sigkill_leaves_the_servos_to_their_watchdog(sim_process, tmp_path: Path) -> None:
    port = _free_port()
    cfg = _write(tmp_path / "hw.toml", _hw_config(sim_process["link"], sim_process["frames"], port))
    daemon = subprocess.Popen(
        [*FOVEATE, "run", "--config", str(cfg), "--quiet"], stderr=subprocess.DEVNULL
    )
    try:
        stream = _status(port)
        _wait_for(stream, lambda m: m["state"] == "PURSUIT", 30.0)
        daemon.kill()
        daemon.wait(timeout=10)
        # Watchdog 100 ms: poll the emulator until both servos stand still.
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            state = control_request(sim_process["control"], {"cmd": "state"})
            if all(abs(s["velocity_rad_s"]) < 1e-3 for s in state["servos"]):
                break
            time.sleep(0.02)
        assert all(abs(s["velocity_rad_s"]) < 1e-3 for s in state["servos"]), state
    finally:
        if daemon.poll() is None:
            daemon.kill()


def test_notify_protocol_from_ready_to_stopping(tmp_path: Path) -> None:
    import socket as socket_mod

    sock_path = tmp_path / "notify.sock"
    sock = socket_mod.socket(socket_mod.AF_UNIX, socket_mod.SOCK_DGRAM)
    sock.bind(str(sock_path))
    sock.settimeout(0.2)
    port = _free_port()
    cfg = _write(
        tmp_path / "sim.toml",
        f"[status]\nendpoint = 'tcp://127.0.0.1:{port}'\n[bus]\nlatency_ms = 20.0\n",
    )
    env = dict(os.environ, NOTIFY_SOCKET=str(sock_path), WATCHDOG_USEC="400000")
    daemon = subprocess.Popen(
        [*FOVEATE, "run", "--config", str(cfg), "--quiet"], env=env, stderr=subprocess.DEVNULL
    )
    messages: list[str] = []
    try:
        end = time.monotonic() + 40.0
        while time.monotonic() < end and sum("WATCHDOG=1" in m for m in messages) < 3:
            try:
                messages.append(sock.recv(4096).decode())
            except TimeoutError:
                continue
        daemon.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        assert daemon.wait(timeout=10) == 0
        stop_s = time.monotonic() - t0
        while True:
            try:
                messages.append(sock.recv(4096).decode())
            except TimeoutError:
                break
    finally:
        sock.close()
        if daemon.poll() is None:
            daemon.kill()
    ready = [i for i, m in enumerate(messages) if "READY=1" in m]
    pings = [i for i, m in enumerate(messages) if "WATCHDOG=1" in m]
    stopping = [i for i, m in enumerate(messages) if "STOPPING=1" in m]
    assert ready and pings and stopping, messages
    assert ready[0] < pings[0] and pings[-1] < stopping[-1]
    assert any(m.startswith("STATUS=") for m in messages)
    assert stop_s < 3.0  # the 0.5 s budget is measured by the fault bench, not asserted here
