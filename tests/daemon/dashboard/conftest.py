"""Fixtures of the dashboard tests: a simulated plant and a daemon in their own processes,
a dashboard process, and headless Chromium driven by Selenium.

Without Chromium and its driver (Debian: ``apt-get install chromium chromium-driver``, which
``scripts/test`` does) the browser tests skip with that hint — except under ``CI=true``,
where a missing browser fails them.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zmq

FOVEATE = [sys.executable, "-m", "foveate.daemon"]
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
CHROME_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--window-size=1400,1000",
)  # fmt: skip
HOW = (
    "the dashboard's browser tests need Chromium and its driver: "
    "apt-get install -y chromium chromium-driver (scripts/test does it), "
    "and pip install selenium"
)

SIM_CONFIG = """
[sim]
trajectory = "figure_eight"
realtime = true
[camera]
fps = 30.0
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fake_stream(ctx: Any, stream: str) -> tuple[Any, Any]:
    """A PUB socket standing in for the daemon's ``stream`` (``"status"`` or ``"preview"``),
    bound on a free port, and a dashboard (not started) subscribed to it; its other
    endpoints lead nowhere."""
    from foveate.daemon.dashboard.server import Dashboard, DashboardSettings

    pub = ctx.socket(zmq.PUB)
    pub.setsockopt(zmq.LINGER, 0)
    ends = {k: f"tcp://127.0.0.1:{free_port()}" for k in ("status", "commands", "preview")}
    pub.bind(ends[stream])
    settings = DashboardSettings(
        port=0,
        status_endpoint=ends["status"],
        commands_endpoint=ends["commands"],
        preview_endpoint=ends["preview"],
    )
    return pub, Dashboard(settings)


def _stop(proc: subprocess.Popen[Any]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def browser_available() -> str | None:
    """None when a browser can be driven, else why not."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed"
    for path in (CHROMIUM, CHROMEDRIVER):
        if not (os.path.exists(path) or shutil.which(os.path.basename(path))):
            return f"{path} is missing"
    return None


def need_browser() -> None:
    why = browser_available()
    if why is None:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI=true and no browser: {why}; {HOW}")
    pytest.skip(f"{why}; {HOW}")


class Daemon:
    """A plant process and a daemon process connected to it like hardware."""

    def __init__(self, tmp: Path, extra: str = "") -> None:
        self.tmp = tmp
        self.status_port, self.cmd_port, self.preview_port = free_port(), free_port(), free_port()
        self.control = str(tmp / "control.sock")
        self.frames = f"ipc://{tmp}/frames"
        self.link = tmp / "bus"
        self.extra = extra
        self.sim: subprocess.Popen[str] | None = None
        self.proc: subprocess.Popen[str] | None = None

    @property
    def endpoints(self) -> dict[str, str]:
        return {
            "status": f"tcp://127.0.0.1:{self.status_port}",
            "commands": f"tcp://127.0.0.1:{self.cmd_port}",
            "preview": f"tcp://127.0.0.1:{self.preview_port}",
        }

    def start_sim(self) -> None:
        cfg = self.tmp / "sim.toml"
        cfg.write_text(SIM_CONFIG)
        self.sim = subprocess.Popen(
            [*FOVEATE, "sim", "--config", str(cfg), "--link", str(self.link),
             "--frames", self.frames, "--control", self.control],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert self.sim.stdout is not None
        first = self.sim.stdout.readline().strip()
        assert first.startswith("/"), first

    def start(self) -> None:
        e = self.endpoints
        cfg = self.tmp / "daemon.toml"
        cfg.write_text(
            f"""
[rig]
simulated = false
name = "bench-rig-7"
[bus]
port = "{self.link}"
latency_ms = 20.0
[camera]
source = "zmq+{self.frames}"
fps = 30.0
[status]
endpoint = "{e["status"]}"
rate_hz = 50.0
[commands]
endpoint = "{e["commands"]}"
reply_timeout_s = 5.0
[preview]
endpoint = "{e["preview"]}"
{self.extra}
"""
        )
        self.config = cfg
        self.proc = subprocess.Popen(
            [*FOVEATE, "run", "--config", str(cfg), "--quiet"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip

    def stop(self) -> None:
        if self.proc is not None:
            _stop(self.proc)
        if self.sim is not None:
            _stop(self.sim)

    def fault(self, servo_id: int = 2, fault: str = "overload") -> Any:
        from foveate.sim_backend.control_server import control_request

        return control_request(self.control, {"cmd": "inject", "id": servo_id, "fault": fault})


class Stream:
    """The daemon's status stream (status and event topics) as seen by a test."""

    def __init__(self, endpoint: str) -> None:
        self.ctx = zmq.Context()
        self.sub = self.ctx.socket(zmq.SUB)
        self.sub.setsockopt(zmq.LINGER, 0)
        for t in (b"status", b"event"):
            self.sub.setsockopt(zmq.SUBSCRIBE, t)
        self.sub.connect(endpoint)
        self.last: dict[str, Any] = {}

    def wait(self, pred: Callable[[str, dict[str, Any]], bool], timeout_s: float = 20.0) -> Any:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.sub.poll(100):
                topic, data = self.sub.recv_multipart()
                msg = json.loads(data)
                if topic == b"status":
                    self.last = msg
                if pred(topic.decode(), msg):
                    return msg
        raise AssertionError(f"timed out; last status {self.last}")

    def close(self) -> None:
        self.sub.close(linger=0)
        self.ctx.term()


def start_dashboard(endpoints: dict[str, str], *extra: str) -> tuple[subprocess.Popen[str], str]:
    port = free_port()
    proc = subprocess.Popen(
        [*FOVEATE, "dashboard", "--bind", f"127.0.0.1:{port}", "--status", endpoints["status"],
         "--commands", endpoints["commands"], "--preview", endpoints["preview"], *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert "dashboard on" in line, line + (proc.stderr.read() if proc.stderr else "")
    return proc, line.split("dashboard on", 1)[1].strip()


@pytest.fixture(scope="module")
def rig() -> Iterator[Daemon]:
    """A running simulated daemon (plant + daemon processes), shared by a module."""
    tmp = Path(tempfile.mkdtemp(prefix="foveate-dash-"))
    d = Daemon(tmp)
    try:
        d.start_sim()
        d.start()
        s = Stream(d.endpoints["status"])
        try:
            s.wait(lambda t, m: t == "status", 30.0)
        finally:
            s.close()
        yield d
    finally:
        d.stop()
        shutil.rmtree(tmp, ignore_errors=True)


@pytest.fixture(scope="module")
def dashboard(rig: Daemon) -> Iterator[str]:
    proc, url = start_dashboard(rig.endpoints)
    try:
        yield url
    finally:
        _stop(proc)


def _driver(tmp: Path, sys_nice: bool) -> str:
    """The chromedriver to start. Chromium raises its display threads (the browser's main
    and IO threads, each renderer's compositor and IO threads, the GPU process's viz
    compositor) to nice -8 when it may: run as root, it may (CAP_SYS_NICE), a user's
    browser may not. Unless ``sys_nice``, a root process starts it without that
    capability (``setpriv``), so that the browser runs as a user's would."""
    if sys_nice or os.geteuid() != 0 or shutil.which("setpriv") is None:
        return CHROMEDRIVER
    tmp.mkdir(parents=True, exist_ok=True)
    wrapper = tmp / "chromedriver-without-sys-nice"
    wrapper.write_text(f'#!/bin/sh\nexec setpriv --bounding-set=-sys_nice -- {CHROMEDRIVER} "$@"\n')
    wrapper.chmod(0o755)
    return str(wrapper)


def make_browser(tmp: Path, *, sys_nice: bool = False) -> Any:
    """Headless Chromium driven by Selenium, its profile in ``tmp`` (see :func:`_driver`
    for ``sys_nice``)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in CHROME_FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={tmp}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(executable_path=_driver(tmp, sys_nice)), options=opts)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    need_browser()
    tmp = Path(tempfile.mkdtemp(prefix="foveate-chromium-"))
    drv = make_browser(tmp)
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(tmp, ignore_errors=True)


def wait_js(drv: Any, expr: str, timeout_s: float = 15.0) -> Any:
    """Poll a JavaScript expression until it is truthy; return its value."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        val = drv.execute_script(f"return {expr};")
        if val:
            return val
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {expr}")


@contextlib.contextmanager
def serving(dash: Any) -> Iterator[str]:
    """Run ``dash`` (a :class:`Dashboard` not started, e.g. from :func:`fake_stream`) on an
    event loop of its own thread, for a synchronous test (a browser's); yields its URL."""
    import asyncio
    import threading

    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, name="dashboard", daemon=True)
    thread.start()
    try:
        asyncio.run_coroutine_threadsafe(dash.start(), loop).result(timeout=10)
        try:
            yield dash.url()
        finally:
            asyncio.run_coroutine_threadsafe(dash.close(), loop).result(timeout=10)
    finally:
        loop.call_soon_threadsafe(loop.stop)
        thread.join(timeout=10)
        loop.close()
