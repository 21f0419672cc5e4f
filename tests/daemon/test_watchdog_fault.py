"""The systemd watchdog keeps being fed while the daemon is in FAULT: the process is alive
and doing its job (holding the head, reporting, waiting for ``resume``), so systemd must
not kill it. The daemon runs as a process against ``foveate sim`` with ``NOTIFY_SOCKET``
pointing at a real AF_UNIX datagram socket bound by the test and ``WATCHDOG_USEC`` set."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from foveate.daemon.bench.faults import _free_port, _Plant
from foveate.daemon.bench.hotplug import _Observer, _until
from foveate.daemon.bench.processes import stop_process
from foveate.sim_backend.control_server import control_request

WATCHDOG_S = 2.0  # WATCHDOG_USEC; the daemon pings every half of it
FAULT_WINDOW_S = 6.0


def test_watchdog_pings_keep_coming_in_fault() -> None:
    with tempfile.TemporaryDirectory(prefix="fv-wd-", dir="/tmp") as d:  # short AF_UNIX path
        tmp = Path(d)
        notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        notify.bind(str(tmp / "notify"))
        notify.settimeout(0.05)
        plant = _Plant(tmp)
        port = _free_port()
        cfg = tmp / "hw.toml"
        cfg.write_text(
            f"[rig]\nsimulated = false\n[bus]\nport = '{plant.link}'\nlatency_ms = 20.0\n"
            f"[camera]\nsource = 'zmq+{plant.frames}'\n"
            f"[status]\nendpoint = 'tcp://127.0.0.1:{port}'\n"
            f"[commands]\nendpoint = 'ipc://{tmp}/commands'\n"
            "[preview]\nendpoint = 'tcp://127.0.0.1:*'\n"
        )
        env = dict(os.environ, NOTIFY_SOCKET=str(tmp / "notify"))
        env["WATCHDOG_USEC"] = str(int(WATCHDOG_S * 1e6))
        env.pop("WATCHDOG_PID", None)
        log = open(tmp / "daemon.log", "w")  # noqa: SIM115 - closed below
        daemon = subprocess.Popen(
            [sys.executable, "-m", "foveate.daemon", "run", "--config", str(cfg), "--quiet"],
            env=env, stderr=log,
        )  # fmt: skip
        obs = _Observer(port)
        received: list[tuple[float, str]] = []

        def drain(until_s: float) -> None:
            while True:
                try:
                    received.append((time.monotonic(), notify.recv(4096).decode()))
                except TimeoutError:
                    if time.monotonic() >= until_s:
                        return

        try:
            t_start = time.monotonic()
            deadline = t_start + 60.0
            while not any(m.startswith("READY=1") for _, m in received):
                why = (tmp / "daemon.log").read_text()[-2000:]
                assert daemon.poll() is None, f"the daemon exited at start-up: {why}"
                assert time.monotonic() < deadline, f"no READY=1: {received} {why}"
                drain(time.monotonic() + 0.2)
            assert _until(lambda: obs.first_state("PURSUIT", t_start) is not None, 30.0, 0.05)
            control_request(plant.control, {"cmd": "inject", "id": 2, "fault": "overload"})
            t_inject = time.monotonic()
            assert _until(lambda: obs.first_state("FAULT", t_inject) is not None, 15.0, 0.05)
            t_fault = time.monotonic()
            drain(t_fault + FAULT_WINDOW_S)
            t_end = time.monotonic()
            statuses = obs.statuses(t_fault, t_end)
            assert statuses and all(m["state"] == "FAULT" for m in statuses)  # FAULT throughout
            pings = [t for t, m in received if t >= t_fault and "WATCHDOG=1" in m.split("\n")]
            # Nominally one per WATCHDOG_S / 2 (12 here); every gap well inside the timeout.
            assert len(pings) >= FAULT_WINDOW_S / WATCHDOG_S + 1, received[-20:]
            gaps = [b - a for a, b in zip([t_fault, *pings], [*pings, t_end], strict=True)]
            assert max(gaps) < WATCHDOG_S, gaps
            assert not any("stalled" in m for t, m in received if t >= t_fault)
            assert daemon.poll() is None
        finally:
            obs.close()
            stop_process(daemon)
            plant.close()
            notify.close()
            log.close()
