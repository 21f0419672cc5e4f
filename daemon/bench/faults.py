"""``foveate bench --faults``: the fault-injection suite on the simulated rig.

Each case injects one failure and checks what the daemon must do about it; the result is
one entry of ``faults`` in the bench JSON: ``{"name", "passed", ...figures}``. The same
cases run in the test suite, shorter (``tests/daemon/test_bench_faults.py``).

Cases: ``bus-noise`` (5 % of replies corrupted or dropped), ``servo-overload``,
``camera-freeze``, ``camera-repeat``, ``camera-old-timestamps``, ``command-fuzz``,
``config-fuzz``, and, with the daemon as a process against ``foveate sim``,
``daemon-sigkill``, ``daemon-sigterm`` and ``subscribers`` (the short suite leaves these
three out: ``tests/daemon/test_process.py`` covers the signals).
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
import typing
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from foveate.control.kinematics import RigKind
from foveate.daemon.bench.processes import stop_process
from foveate.daemon.config import schema as config_mod
from foveate.daemon.config.schema import Config, ConfigError
from foveate.daemon.core.behaviour import State
from foveate.daemon.core.loop import LoopStats
from foveate.daemon.io.reporter import image_error_px

PURSUIT = {
    "trajectory": "sinusoid",
    "trajectory_params": {"pan_amplitude_deg": 15.0, "frequency_hz": 0.3},
}


def _cfg(**sections: dict[str, Any]) -> Config:
    cfg = config_mod.load_default()
    merged: dict[str, dict[str, Any]] = {
        "sim": {**PURSUIT, "realtime": False, "seed": 1},
        "bus": {"latency_ms": 20.0},
        "loop": {"command_lead_s": 0.0},
    }
    for k, v in sections.items():
        merged.setdefault(k, {}).update(v)
    for name, values in merged.items():
        cfg = dataclasses.replace(cfg, **{name: dataclasses.replace(getattr(cfg, name), **values)})
    return cfg


class _Run:
    """A simulated rig with the ground-truth error of every tick recorded."""

    def __init__(self, cfg: Config) -> None:
        from foveate.daemon.app.rig import build

        self.rig = build(cfg)
        assert self.rig.sim is not None
        self.sim = self.rig.sim
        self.records: list[Any] = []
        self.errors: list[tuple[float, float]] = []
        self.rig.loop.on_tick = self._on_tick

    def _on_tick(self, rec: Any) -> None:
        self.records.append(rec)
        tr = self.sim.camera.truth(rec.t_s)
        if tr.visible and tr.target_px is not None:
            self.errors.append(
                (rec.t_s, image_error_px(RigKind.PAN_TILT, tr.target_px, self.rig.desired_px))
            )

    def run(self, seconds: float) -> None:
        self.rig.loop.run(lambda: False, duration_s=seconds)

    def rms(self, since_s: float) -> float:
        e = np.array([v for t, v in self.errors if t >= since_s])
        return float(np.sqrt(np.mean(e**2))) if e.size else math.inf

    def close(self) -> None:
        self.rig.close()


def bus_noise(duration_s: float = 60.0) -> dict[str, Any]:
    clean = _Run(_cfg())
    try:
        clean.run(duration_s)
        rms_clean = clean.rms(1.0)
    finally:
        clean.close()
    noisy = _Run(_cfg())
    try:
        noisy.sim.bus.faults.corrupt(probability=0.025)
        noisy.sim.bus.faults.drop(probability=0.025)
        noisy.run(duration_s)
        rms_noisy = noisy.rms(1.0)
        errors = int(sum(noisy.rig.head.errors.values()))
        state = noisy.rig.behaviour.state.value
    finally:
        noisy.close()
    return {
        "name": "bus-noise",
        "passed": state != "FAULT" and errors > 0 and rms_noisy < 3.0 * rms_clean + 1.0,
        "sim_duration_s": duration_s,
        "bus_errors": errors,
        "rms_px_clean": round(rms_clean, 3),
        "rms_px": round(rms_noisy, 3),
        "rms_ratio": round(rms_noisy / rms_clean, 3) if rms_clean > 0 else None,
        "final_state": state,
    }


def servo_overload() -> dict[str, Any]:
    from foveate.drivers.control_tables import HardwareFault

    r = _Run(_cfg())
    try:
        r.run(0.9)
        q0 = r.sim.bus.servo(1).output_angle_rad()
        r.run(0.1)
        moving = abs(r.sim.bus.servo(1).output_angle_rad() - q0) > 0.003  # tracking
        t_inject = r.rig.clock.now_s()
        r.sim.bus.servo(2).inject_hardware_fault(HardwareFault.OVERLOAD)
        r.run(0.3)
        fault_events = [e for e in r.rig.events if e.new is State.FAULT]
        detect_ms = 1000.0 * (fault_events[0].t_s - t_inject) if fault_events else None
        stopped = abs(r.sim.bus.servo(1).output_velocity_rad_s()) < 0.01
        r.run(1.0)
        still_fault = r.rig.behaviour.state is State.FAULT
        r.rig.head.reboot(2, wait_s=3.0)  # recovery only on request
        r.rig.loop.clear_fault()
        r.run(1.0)
        recovered = r.rig.behaviour.state.value in ("SACCADE", "PURSUIT")
    finally:
        r.close()
    passed = moving and bool(fault_events) and stopped and still_fault and recovered
    return {
        "name": "servo-overload",
        "passed": passed,
        "was_moving": moving,
        "fault_detect_ms": detect_ms,
        "stopped": stopped,
        "latched_until_reboot": still_fault,
        "recovered": recovered,
    }


def camera_fault(kind: str) -> dict[str, Any]:
    r = _Run(_cfg(tracking={"lost_action": "hold", "coast_s": 0.1}))
    try:
        r.run(1.0)
        t0 = r.rig.clock.now_s()
        r.sim.camera.inject(kind.removeprefix("camera-").replace("-", "_"), 2.0)
        r.run(1.5)
        late = [x for x in r.records if x.t_s > t0 + 0.5]
        moved = max((float(np.max(np.abs(x.q_dot))) for x in late), default=0.0)
        lost = any(e.new is State.LOST and e.t_s > t0 for e in r.rig.events)
        stale = r.rig.loop.stats.stale_frames
        repeated = r.rig.perception.repeated + r.rig.perception.out_of_order
    finally:
        r.close()
    return {
        "name": kind,
        "passed": lost and moved < 0.03,
        "lost_reached": lost,
        "max_joint_rate_rad_s_after": round(moved, 4),
        "stale_frames": stale,
        "rejected_frames": repeated,
    }


def command_fuzz(n: int = 10_000, seed: int = 1) -> dict[str, Any]:
    import zmq

    from foveate.daemon.io.commands import CommandServer

    class Stub:
        def call(self, fn: Callable[[], Any], timeout_s: float = 1.0) -> Any:
            return fn()

        def status(self) -> dict[str, Any]:
            return {"state": "PURSUIT"}

        def __getattr__(self, name: str) -> Any:
            def op(*a: Any, **k: Any) -> dict[str, Any]:
                return {"op": name}

            return op

    rng = random.Random(seed)
    ctx = zmq.Context()
    server = CommandServer(
        Stub(), "tcp://127.0.0.1:*", max_request_bytes=4096, reply_timeout_s=0.5, context=ctx
    )
    server.start()
    client = ctx.socket(zmq.DEALER)
    client.setsockopt(zmq.LINGER, 0)
    client.connect(server.endpoint)
    answered = 0
    kinds = [
        lambda: bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 64))),
        lambda: json.dumps(rng.choice([[], 1, "x", None, {"cmd": 3}, {"id": [1]}])).encode(),
        lambda: json.dumps(
            {"id": rng.random(), "cmd": rng.choice(["nope", "set_desired"]), "x": "y"}
        ).encode(),
        lambda: b"{" * rng.randrange(1, 5000),
    ]
    try:
        for _ in range(n):
            client.send(rng.choice(kinds)())
            if client.poll(2000):
                client.recv()
                answered += 1
        client.send(json.dumps({"id": "last", "cmd": "status"}).encode())
        ok_after = bool(client.poll(2000)) and json.loads(client.recv())["ok"]
        stats = dict(server.stats)
    finally:
        client.close(linger=0)
        server.close()
        ctx.term()
    return {
        "name": "command-fuzz",
        "passed": answered == n and ok_after,
        "sent": n,
        "answered": answered,
        "valid_request_answered_after": ok_after,
        "server_stats": stats,
    }


def bad_documents() -> Iterator[tuple[str, Any, dict[str, Any]]]:
    """``(key, value, document)`` for every invalid value of every key (tables aside),
    nested sections (``[camera.mount]``, ``[sim.lens]``, …) included."""

    def keys(cls: Any, path: list[str]) -> Iterator[tuple[list[str], dataclasses.Field[Any], Any]]:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            typ = hints[f.name]
            if dataclasses.is_dataclass(typ):
                yield from keys(typ, [*path, f.name])
            elif typing.get_origin(typ) is not dict:
                yield path, f, typ

    def nest(path: list[str], leaf: dict[str, Any]) -> dict[str, Any]:
        for name in reversed(path):
            leaf = {name: leaf}
        return leaf

    for section, cls in [*config_mod.SECTIONS.items(), ("axes", config_mod.AxisSection)]:
        for path, f, typ in keys(cls, []):
            for value in bad_values(f, typ):
                if section == "axes":
                    doc: dict[str, Any] = {
                        "axes": [{"name": "pan", f.name: value}, {"name": "tilt", "id": 2}]
                    }
                    yield f"axes[0].{f.name}", value, doc
                else:
                    dotted = ".".join([section, *path, f.name])
                    yield dotted, value, {section: nest(path, {f.name: value})}


def config_fuzz() -> dict[str, Any]:
    cases = 0
    named = 0
    for key, _value, doc in bad_documents():
        cases += 1
        try:
            config_mod.from_dict(doc)
        except ConfigError as exc:
            named += exc.key == key and key in str(exc)
    return {
        "name": "config-fuzz",
        "passed": cases > 0 and named == cases,
        "cases": cases,
        "named_the_key": named,
    }


def bad_values(f: dataclasses.Field[Any], typ: Any) -> list[Any]:
    """Invalid values for a config key of type ``typ``: each must be refused naming it."""
    meta = f.metadata
    out: list[Any] = [{"nested": 1}]
    if meta.get("choices") is not None:
        out.append("definitely-not-allowed" if typ is str else 12345)
    if meta.get("min") is not None:
        out.append(meta["min"] - 1)
    if meta.get("max") is not None:
        out.append(meta["max"] * 2 + 1)
    if typ is bool:
        out.append("yes")
    if typ in (int, float):
        out.append("fast")
    return out


# --- process-level cases: the daemon as a process against `foveate sim` -------------------


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Plant:
    """`foveate sim` in a subprocess, with its control socket, and a daemon to run on it."""

    def __init__(self, tmp: Any, *, wire_model: bool = False) -> None:
        import subprocess
        import sys

        self.tmp = tmp
        self.link = f"{tmp}/bus"
        self.frames = f"ipc://{tmp}/frames"
        self.control = f"{tmp}/control.sock"
        (tmp / "sim.toml").write_text(
            ("[bus]\nwire_model = true\n" if wire_model else "")
            + "[sim]\ntrajectory = 'sinusoid'\n"
            "trajectory_params = {pan_amplitude_deg = 10.0, frequency_hz = 0.2}\n"
        )
        self.python = sys.executable
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "foveate.daemon",
                "sim",
                "--config",
                f"{tmp}/sim.toml",
                "--link",
                self.link,
                "--frames",
                self.frames,
                "--control",
                self.control,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        assert self.proc.stdout is not None
        self.proc.stdout.readline()

    def daemon(self, status_port: int, *, status_extra: str = "") -> Any:
        import subprocess

        cfg = self.tmp / "hw.toml"
        cfg.write_text(
            f"[rig]\nsimulated = false\n[bus]\nport = '{self.link}'\nlatency_ms = 20.0\n"
            f"[camera]\nsource = 'zmq+{self.frames}'\n"
            f"[status]\nendpoint = 'tcp://127.0.0.1:{status_port}'\n{status_extra}"
            f"[commands]\nendpoint = 'ipc://{self.tmp}/commands'\n"
            "reply_timeout_s = 3.0\n"  # a resume may reboot a servo (0.5 s of boot)
            "[preview]\nendpoint = 'tcp://127.0.0.1:*'\n"  # not the default port: may be taken
        )
        return subprocess.Popen(
            [self.python, "-m", "foveate.daemon", "run", "--config", str(cfg), "--quiet"],
            stderr=subprocess.DEVNULL,
        )

    def speeds(self) -> list[float]:
        from foveate.sim_backend.control_server import control_request

        state = control_request(self.control, {"cmd": "state"})
        return [abs(s["velocity_rad_s"]) for s in state["servos"]]

    def close(self) -> None:

        stop_process(self.proc)


def _wait_state(port: int, state: str, timeout_s: float) -> bool:
    import time

    import zmq

    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, b"status")
    sub.connect(f"tcp://127.0.0.1:{port}")
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end:
            if sub.poll(200) and json.loads(sub.recv_multipart()[1])["state"] == state:
                return True
        return False
    finally:
        sub.close(linger=0)
        ctx.term()


def _stop_time_s(plant: _Plant, t0: float, timeout_s: float = 3.0) -> float | None:
    import time

    while time.monotonic() - t0 < timeout_s:
        if max(plant.speeds()) < 1e-3:
            return time.monotonic() - t0
        time.sleep(0.002)
    return None


def daemon_signal(kind: str) -> dict[str, Any]:
    """``daemon-sigkill``: time until the emulated servos stop by their own watchdog;
    ``daemon-sigterm``: time to stopped servos and to exit, and the exit status."""
    import signal
    import tempfile
    import time
    from pathlib import Path

    with tempfile.TemporaryDirectory(prefix="foveate-fault-") as d:
        plant = _Plant(Path(d))
        daemon = None
        try:
            port = _free_port()
            daemon = plant.daemon(port)
            tracking = _wait_state(port, "PURSUIT", 30.0) and max(plant.speeds()) > 0.01
            t0 = time.monotonic()
            daemon.send_signal(signal.SIGKILL if kind == "daemon-sigkill" else signal.SIGTERM)
            stopped_s = _stop_time_s(plant, t0)
            rc = daemon.wait(timeout=10)
            exit_s = time.monotonic() - t0
        finally:
            if daemon is not None and daemon.poll() is None:
                daemon.kill()
            plant.close()
    watchdog_s = config_mod.load_default().bus.watchdog_ms / 1000.0
    if kind == "daemon-sigkill":
        limit = watchdog_s + 0.05  # watchdog + one cycle of the check, generously
        passed = tracking and stopped_s is not None and stopped_s <= limit + 0.1
        return {
            "name": kind,
            "passed": passed,
            "stopped_ms": _ms(stopped_s),
            "watchdog_ms": watchdog_s * 1000.0,
        }
    passed = tracking and rc == 0 and stopped_s is not None and exit_s <= 0.5
    return {
        "name": kind,
        "passed": passed,
        "stopped_ms": _ms(stopped_s),
        "exit_ms": _ms(exit_s),
        "exit_status": rc,
    }


def _ms(v: float | None) -> float | None:
    return None if v is None else round(1000.0 * v, 1)


def _last_status(port: int, seconds: float) -> dict[str, Any]:
    import time

    import zmq

    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, b"status")
    sub.connect(f"tcp://127.0.0.1:{port}")
    last: dict[str, Any] = {}
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            if sub.poll(100):
                last = json.loads(sub.recv_multipart()[1])
        return last
    finally:
        sub.close(linger=0)
        ctx.term()


class _Task(typing.NamedTuple):
    """One thread's scheduling counters (``/proc/<pid>/task/<tid>/schedstat``, ``status``)."""

    name: str
    run_ns: int
    wait_ns: int  # runnable, waiting for a core
    voluntary: int  # blocking waits (sleeps, locks, I/O)


def _tasks(pid: int) -> dict[int, _Task]:
    """Every thread of process ``pid``, by thread id."""
    import os

    out: dict[int, _Task] = {}
    base = f"/proc/{pid}/task"
    for name in os.listdir(base):
        try:
            with open(f"{base}/{name}/schedstat", encoding="ascii") as f:
                run_ns, wait_ns = (int(x) for x in f.read().split()[:2])
            with open(f"{base}/{name}/status", encoding="ascii", errors="replace") as f:
                fields = dict(line.split(":", 1) for line in f if ":" in line)
        except (OSError, ValueError):
            continue  # the thread ended meanwhile
        comm = fields.get("Name", "?").strip()
        out[int(name)] = _Task(comm, run_ns, wait_ns, int(fields.get("voluntary_ctxt_switches", 0)))
    return out


#: Ticks in the loop's lateness window: the status's ``lateness_p99_us`` is over these.
WINDOW_TICKS = LoopStats().lateness_s.maxlen or 2000


def _phase(sub: Any, pid: int, window_ticks: int, timeout_s: float) -> dict[str, Any]:
    """Read ``sub`` (status messages of the daemon ``pid``) until the loop has ticked
    ``window_ticks`` times and its lateness percentile has been refreshed since: the
    lateness p99 of the last status is then that of these ticks only. With it, what the
    daemon's threads did meanwhile: the loop (main) thread's CPU, run-queue wait and
    blocking waits beyond its one sleep per tick (mostly for the interpreter lock), per
    tick; the CPU share of the ZMQ I/O threads and of the other threads."""
    import time

    from foveate.daemon.io.reporter import PERCENTILE_REFRESH_S

    def latest(deadline: float) -> dict[str, Any]:
        msg: dict[str, Any] = {}
        while time.monotonic() < deadline and not msg:
            if sub.poll(200):
                msg = json.loads(sub.recv_multipart()[1])
        while sub.poll(0):  # the newest one
            msg = json.loads(sub.recv_multipart()[1])
        return msg

    end = time.monotonic() + timeout_s
    first = latest(min(end, time.monotonic() + 10.0))  # a daemon that publishes nothing
    t0, tasks0 = time.monotonic(), _tasks(pid)
    if not first:
        return {}
    ticks0 = int(first["loop"]["ticks"])
    hz = max(1.0, float(first["loop"]["hz"]))
    need = ticks0 + window_ticks + int(PERCENTILE_REFRESH_S * hz) + 1
    last = first
    while time.monotonic() < end and int(last["loop"]["ticks"]) < need:
        last = latest(end) or last
    wall_s, tasks1 = time.monotonic() - t0, _tasks(pid)
    ticks = max(1, int(last["loop"]["ticks"]) - ticks0)

    def delta(pick: Callable[[int, str], bool], field: str) -> float:
        return float(
            sum(
                getattr(v, field) - getattr(tasks0[t], field)
                for t, v in tasks1.items()
                if t in tasks0 and pick(t, v.name)
            )
        )

    def loop(t: int, _name: str) -> bool:
        return t == pid  # the daemon's loop runs on its main thread

    def zmq_io(t: int, name: str) -> bool:
        return t != pid and name.startswith("ZMQbg")

    def other(t: int, name: str) -> bool:
        return t != pid and not name.startswith("ZMQbg")

    return {
        **last,
        "phase_ticks": ticks,
        "phase_s": round(wall_s, 2),
        "loop_cpu_us_per_tick": round(delta(loop, "run_ns") / 1e3 / ticks, 1),
        "loop_run_wait_us_per_tick": round(delta(loop, "wait_ns") / 1e3 / ticks, 1),
        "loop_extra_waits_per_tick": round(delta(loop, "voluntary") / ticks - 1.0, 3),
        "loop_thread_cpu_pct": round(100.0 * delta(loop, "run_ns") / 1e9 / wall_s, 2),
        "zmq_io_cpu_pct": round(100.0 * delta(zmq_io, "run_ns") / 1e9 / wall_s, 2),
        "other_threads_cpu_pct": round(100.0 * delta(other, "run_ns") / 1e9 / wall_s, 2),
    }


def subscriber_pairs(
    plant: _Plant,
    n: int,
    pairs: int,
    send_thread: bool,
    send_nice: int = 0,
    window_ticks: int = WINDOW_TICKS,
    settle_s: float = 1.0,
    sched_fifo_priority: int = 0,
) -> list[dict[str, Any]]:
    """``pairs`` pairs of phases of one daemon on ``plant``: alone, and with ``n``
    subscribers plus a stalled one (alone first in even pairs, loaded first in odd ones,
    so that a drift over the run cancels). Each phase lasts ``window_ticks`` ticks after
    ``settle_s`` (the subscribers connect, or go), so that its lateness p99 is that of its
    own ticks only (see :func:`_phase`); ``[{"alone": ..., "loaded": ...}, ...]``.
    ``sched_fifo_priority`` is the daemon's ``loop.sched_fifo_priority``: with the loop at
    SCHED_FIFO, other processes on a busy machine no longer delay it, and what is left of
    the difference is the daemon's own threads (the interpreter lock)."""
    import signal
    import time

    import zmq

    extra = f"send_thread = {'true' if send_thread else 'false'}\nsend_nice = {send_nice}\n"
    if sched_fifo_priority:
        extra += f"[loop]\nsched_fifo_priority = {sched_fifo_priority}\n"
    port = _free_port()
    daemon = plant.daemon(port, status_extra=extra)
    ctx = zmq.Context()
    monitor = ctx.socket(zmq.SUB)
    monitor.setsockopt(zmq.LINGER, 0)
    monitor.setsockopt(zmq.SUBSCRIBE, b"status")
    monitor.connect(f"tcp://127.0.0.1:{port}")
    socks: list[Any] = []
    out: list[dict[str, Any]] = []
    timeout_s = 3.0 * window_ticks / 100.0 + 30.0  # a loop at half its 200 Hz, generously

    def connect() -> None:
        if socks:  # connected already (the pair before ended loaded)
            return
        for i in range(n + 1):
            s = ctx.socket(zmq.SUB)
            s.setsockopt(zmq.LINGER, 0)
            s.setsockopt(zmq.RCVHWM, 1)
            s.setsockopt(zmq.SUBSCRIBE, b"" if i < n else b"status")
            s.connect(f"tcp://127.0.0.1:{port}")
            socks.append(s)  # the last one never reads: stalled

    def disconnect() -> None:
        while socks:
            socks.pop().close(linger=0)

    try:
        _wait_state(port, "PURSUIT", 30.0)
        time.sleep(settle_s)
        for i in range(pairs):
            if daemon.poll() is not None:  # it died (on a loaded machine: a bus time-out)
                break
            pair: dict[str, Any] = {}
            for label in ("alone", "loaded") if i % 2 == 0 else ("loaded", "alone"):
                if label == "loaded":
                    connect()
                else:
                    disconnect()
                time.sleep(settle_s)
                pair[label] = _phase(monitor, daemon.pid, window_ticks, timeout_s)
                pair[label]["subscribers_connected"] = len(socks)
            out.append(pair)
    finally:
        disconnect()
        monitor.close(linger=0)
        ctx.term()
        daemon.send_signal(signal.SIGTERM)
        daemon.wait(timeout=10)
    return out


def lateness_p99_us(status: dict[str, Any]) -> float:
    """The loop's lateness p99 a status message carries (NaN if none)."""
    return float(status.get("loop", {}).get("lateness_p99_us", math.nan))


#: The per-phase scheduling figures of :func:`_phase` that the results summarise.
PHASE_PROXIES = (
    "loop_cpu_us_per_tick",
    "loop_run_wait_us_per_tick",
    "loop_extra_waits_per_tick",
    "zmq_io_cpu_pct",
    "other_threads_cpu_pct",
)


def summarise_pairs(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Median ratio of lateness p99 (loaded / alone) over the pairs, every pair's ratio,
    and the medians of the scheduling figures of each kind of phase."""
    import statistics

    alone = [lateness_p99_us(r["alone"]) for r in runs]
    loaded = [lateness_p99_us(r["loaded"]) for r in runs]
    ratios = [b / a if a > 0 else math.nan for a, b in zip(alone, loaded, strict=True)]
    valid = [r for r in ratios if math.isfinite(r)]  # a phase without a status has no p99
    cpu = [
        r["loaded"]["loop_cpu_us_per_tick"] / r["alone"]["loop_cpu_us_per_tick"]
        for r in runs
        if r["alone"].get("loop_cpu_us_per_tick") and "loop_cpu_us_per_tick" in r["loaded"]
    ]

    def med(label: str, key: str) -> float | None:
        xs = [r[label][key] for r in runs if key in r[label]]
        return round(statistics.median(xs), 3) if xs else None

    def med_p99(xs: list[float]) -> float:
        finite = [x for x in xs if math.isfinite(x)]
        return statistics.median(finite) if finite else math.nan

    return {
        "pairs": len(runs),
        "valid_pairs": len(valid),
        "ratio": round(statistics.median(valid), 3) if valid else math.nan,
        "ratios": [round(r, 3) if math.isfinite(r) else None for r in ratios],
        "lateness_p99_us_alone": med_p99(alone),
        "lateness_p99_us_loaded": med_p99(loaded),
        "loop_thread_cpu_ratio": round(statistics.median(cpu), 3) if cpu else None,
        "proxies": {
            label: {k: med(label, k) for k in PHASE_PROXIES} for label in ("alone", "loaded")
        },
        "phase_ticks": med("loaded", "phase_ticks"),
    }


def subscribers(
    n: int = 100,
    pairs: int = 5,
    send_thread: bool = True,
    send_nice: int | None = None,
    window_ticks: int = WINDOW_TICKS,
) -> dict[str, Any]:
    """Loop lateness with ``n`` status subscribers and one stalled one, against none.

    ``pairs`` interleaved pairs of phases of one daemon process against ``foveate sim``
    (see :func:`subscriber_pairs`); the ratio is the median of the pairs' ratios of
    lateness p99. ``send_thread`` is the daemon's ``status.send_thread``; ``send_nice``
    its ``status.send_nice`` (None: the default).
    """
    import tempfile
    from pathlib import Path

    if send_nice is None:
        send_nice = config_mod.StatusSection().send_nice
    with tempfile.TemporaryDirectory(prefix="foveate-fault-") as d:
        plant = _Plant(Path(d))
        try:
            runs = subscriber_pairs(plant, n, pairs, send_thread, send_nice, window_ticks)
        finally:
            plant.close()
    summary = summarise_pairs(runs)
    return {
        "name": "subscribers",
        # the goal: a median over at least five pairs (or all asked for, if fewer)
        "passed": bool(summary["ratio"] <= 1.1) and summary["valid_pairs"] >= min(pairs, 5),
        "subscribers": n,
        "send_thread": send_thread,
        "send_nice": send_nice,
        **summary,
        "subscribers_connected": {
            label: [r[label].get("subscribers_connected") for r in runs]
            for label in ("alone", "loaded")
        },
        "status_dropped": runs[-1]["loaded"].get("status_dropped") if runs else None,
        "state_loaded": runs[-1]["loaded"].get("state") if runs else None,
    }


def run_all(short: bool = False) -> list[dict[str, Any]]:
    """Every case; ``short`` shortens the long ones and leaves out the process-level ones
    (which ``tests/daemon/test_process.py`` covers in the test suite)."""
    cases = [
        bus_noise(10.0 if short else 60.0),
        servo_overload(),
        camera_fault("camera-freeze"),
        camera_fault("camera-repeat"),
        camera_fault("camera-old-timestamps"),
        command_fuzz(500 if short else 10_000),
        config_fuzz(),
    ]
    if not short:
        cases += [daemon_signal("daemon-sigkill"), daemon_signal("daemon-sigterm"), subscribers()]
    return cases
