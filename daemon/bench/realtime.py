"""``foveate bench --realtime``: the loop on the real clock against the emulator.

For each loop rate and baud rate, ``foveate sim`` runs the plant in its own process — the
emulated bus with its wire-time model (Return Delay Time 0) and the camera at 60 fps —
and the daemon's loop runs in this one, connected to it as to hardware (pty + ZMQ frames).
Each configuration gives one ``realtime`` entry of the bench JSON: the median, key by key,
of ``runs`` runs (three by default; the runs of the configurations interleaved, so that
a change in the machine's load falls on all of them alike).

Latency is measured to the command on the bus (the head's write returned): from the
frame's exposure (``latency_*``) and from its arrival in the daemon
(``latency_arrival_*``: the part the daemon owns). ``detections_per_s`` is the rate of
frames run through the detector; ``brought_forward_per_s`` the rate of ticks a detection
brought forward (``loop.wake_on_detection``, :mod:`foveate.daemon.core.tick_wait`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from foveate.daemon.bench.processes import stop_process
from foveate.daemon.config import schema as config_mod
from foveate.daemon.config.schema import Config

CONFIGS = ((200.0, 1_000_000), (200.0, 4_000_000), (500.0, 1_000_000), (500.0, 4_000_000))


#: The columns of the real-time table in ``docs/benchmarks.md`` (keys of each row).
TABLE_COLUMNS = (
    "loop_hz_target",
    "loop_hz",
    "baud",
    "lateness_p50_us",
    "lateness_p99_us",
    "lateness_max_us",
    "compute_p50_us",
    "compute_p99_us",
    "latency_p50_ms",
    "latency_p99_ms",
    "latency_arrival_p99_ms",
    "detections_per_s",
    "brought_forward_per_s",
    "cpu_pct",
    "bus_cycle_us",
    "wire_limit_us",
)


def cycle_limit_s(baud: int, n_servos: int = 2) -> float:
    """Wire time of one head cycle: fast sync read of 8 bytes per servo + sync write."""
    from foveate.drivers.control_tables import BROADCAST_ID
    from foveate.sim_backend import protocol2 as p2
    from foveate.sim_backend.bus import transaction_time_s
    from foveate.sim_backend.instructions import Opcode

    ids = list(range(1, n_servos + 1))
    read_req = p2.encode_instruction(
        BROADCAST_ID, Opcode.FAST_SYNC_READ, bytes([128, 0, 8, 0, *ids])
    )
    reply = p2.encode_fast_read_status([(0, i, bytes(8)) for i in ids])
    write_params = bytes([112, 0, 8, 0]) + b"".join(bytes([i]) + bytes(8) for i in ids)
    write_req = p2.encode_instruction(BROADCAST_ID, Opcode.SYNC_WRITE, write_params)
    return transaction_time_s(len(read_req), [len(reply)], baud) + transaction_time_s(
        len(write_req), [], baud
    )


def _proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


def _pct(data: list[float], p: float) -> float:
    return float(np.percentile(np.asarray(data), p)) if data else float("nan")


def start_sim(
    tmp: Path,
    tag: str,
    baud: int,
    *,
    wire_model: bool,
    target: str = "disc",
    fps: float = 60.0,
    bus_slice_us: float | None = None,
) -> tuple[subprocess.Popen[str], Path, str]:
    """``foveate sim`` in its own process (bus on a pty link, frames over ZMQ ipc) under
    ``tmp``, its camera showing ``target`` (``camera.target``); returns once it is ready,
    with its link and frame endpoint."""
    link = tmp / f"bus-{tag}"
    frames = f"ipc://{tmp}/frames-{tag}"
    sim_cfg = tmp / f"sim-{tag}.toml"
    sim_cfg.write_text(
        f"[bus]\nbaudrate = {baud}\nwire_model = {str(wire_model).lower()}\n"
        f"[camera]\nfps = {fps}\ntarget = '{target}'\n[sim]\ntrajectory = 'figure_eight'\n"
        + ("" if bus_slice_us is None else f"bus_slice_us = {bus_slice_us}\n")
    )
    cmd = [sys.executable, "-m", "foveate.daemon", "sim", "--config", str(sim_cfg)]
    sim = subprocess.Popen(
        [*cmd, "--link", str(link), "--frames", frames],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert sim.stdout is not None
    sim.stdout.readline()
    return sim, link, frames


def hardware_config(
    tmp: Path,
    link: Path,
    frames: str,
    rate_hz: float,
    baud: int,
    *,
    detector_process: bool = True,
    switch_interval_us: float | None = None,
    detector_kind: str = "blob",
    fps: float = 60.0,
    sched_slice_us: float | None = None,
    detector_slice_us: float | None = None,
    wake_on_detection: bool | None = None,
) -> Config:
    """The default config as on hardware, on ``foveate sim``'s link and frames, its
    sockets on ipc endpoints under ``tmp``."""
    base = config_mod.load_default()
    return dataclasses.replace(
        base,
        rig=dataclasses.replace(base.rig, simulated=False),
        bus=dataclasses.replace(base.bus, port=str(link), baudrate=baud, latency_ms=5.0),
        camera=dataclasses.replace(
            base.camera,
            source=f"zmq+{frames}",
            fps=fps,
            target="marker" if detector_kind == "marker" else base.camera.target,
        ),
        loop=dataclasses.replace(
            base.loop,
            rate_hz=rate_hz,
            gil_switch_interval_us=switch_interval_us or base.loop.gil_switch_interval_us,
            sched_slice_us=(base.loop.sched_slice_us if sched_slice_us is None else sched_slice_us),
            wake_on_detection=(
                base.loop.wake_on_detection if wake_on_detection is None else wake_on_detection
            ),
        ),
        detector=dataclasses.replace(
            base.detector,
            kind=detector_kind,
            process=detector_process,
            sched_slice_us=(
                base.detector.sched_slice_us if detector_slice_us is None else detector_slice_us
            ),
        ),
        status=dataclasses.replace(base.status, endpoint=f"ipc://{tmp}/status"),
        commands=dataclasses.replace(base.commands, endpoint=f"ipc://{tmp}/commands"),
        preview=dataclasses.replace(base.preview, endpoint=f"ipc://{tmp}/preview"),
    )


def run_config(
    rate_hz: float,
    baud: int,
    duration_s: float,
    tmp: Path,
    *,
    detector_process: bool = True,
    switch_interval_us: float | None = None,
    detector_kind: str = "blob",
    fps: float = 60.0,
    sched_slice_us: float | None = None,
    detector_slice_us: float | None = None,
    wake_on_detection: bool | None = None,
) -> dict[str, Any]:
    """One run of one configuration (a row of the table); ``detector_process``,
    ``switch_interval_us`` and ``detector_kind`` override the config's
    ``detector.process``, ``loop.gil_switch_interval_us`` and ``detector.kind`` (a
    ``"marker"`` detector gets a marker to see); ``fps`` is the camera's rate;
    ``sched_slice_us`` overrides both ``loop.sched_slice_us`` and the emulator's
    ``sim.bus_slice_us``, ``detector_slice_us`` the config's ``detector.sched_slice_us``,
    ``wake_on_detection`` the config's ``loop.wake_on_detection``."""
    from foveate.daemon.app.service import Daemon

    target = "marker" if detector_kind == "marker" else "disc"
    sim, link, frames = start_sim(
        tmp,
        f"{int(rate_hz)}-{baud}",
        baud,
        wire_model=True,
        target=target,
        fps=fps,
        bus_slice_us=sched_slice_us,
    )
    try:
        cfg = hardware_config(
            tmp,
            link,
            frames,
            rate_hz,
            baud,
            detector_process=detector_process,
            switch_interval_us=switch_interval_us,
            detector_kind=detector_kind,
            fps=fps,
            sched_slice_us=sched_slice_us,
            detector_slice_us=detector_slice_us,
            wake_on_detection=wake_on_detection,
        )
        daemon = Daemon(cfg)
        daemon.start()
        head = daemon.rig.head
        bus_s: list[float] = []
        latency_s: list[float] = []
        arrival_s: list[float] = []
        detect_s: list[float] = []
        sent_s = [-math.inf]  # when the newest command's write returned
        read, send = head.read_state, head._send

        def timed_read() -> Any:
            t = time.perf_counter()
            out = read()
            bus_s.append(time.perf_counter() - t)
            return out

        def timed_send(*a: Any, **k: Any) -> Any:
            t = time.perf_counter()
            out = send(*a, **k)
            sent_s[0] = time.monotonic()
            bus_s[-1] += time.perf_counter() - t if bus_s else 0.0
            return out

        head.read_state, head._send = timed_read, timed_send
        reporter_tick = daemon.rig.loop.on_tick

        def on_tick(rec: Any) -> None:
            frame = rec.frame
            if frame is not None:
                detect_s.append(frame.detect_s)
            if frame is not None and frame.observation is not None and sent_s[0] >= rec.t_s:
                latency_s.append(sent_s[0] - frame.t_capture_s)  # this tick's command
                arrival_s.append(sent_s[0] - frame.t_arrival_s)
            if reporter_tick is not None:
                reporter_tick(rec)

        daemon.rig.loop.on_tick = on_tick
        perception = daemon.rig.perception
        det_pid = getattr(perception.detector, "pid", None)
        cpu0, sim_cpu0 = resource.getrusage(resource.RUSAGE_SELF), _proc_cpu_s(sim.pid)
        det_cpu0 = _proc_cpu_s(det_pid) if det_pid else 0.0
        frames0 = perception.frames
        wall0 = time.monotonic()
        daemon.run(duration_s=duration_s)
        wall = time.monotonic() - wall0
        cpu1, sim_cpu1 = resource.getrusage(resource.RUSAGE_SELF), _proc_cpu_s(sim.pid)
        det_cpu = _proc_cpu_s(det_pid) - det_cpu0 if det_pid else 0.0
        detections = perception.frames - frames0
        stats = daemon.rig.loop.stats
        ticks = stats.ticks
        lateness = list(stats.lateness_s)
        compute = list(stats.compute_s)
        slice_us = stats.sched_slice_us
        brought_forward = stats.brought_forward
        wake = cfg.loop.wake_on_detection
        daemon.shutdown()
    finally:
        stop_process(sim)
    own = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime) + det_cpu
    return {
        "loop_hz_target": rate_hz,
        "loop_hz": round(ticks / wall, 1),
        "baud": baud,
        "lateness_p50_us": round(_pct(lateness, 50) * 1e6, 1),
        "lateness_p99_us": round(_pct(lateness, 99) * 1e6, 1),
        "lateness_p999_us": round(_pct(lateness, 99.9) * 1e6, 1),
        "lateness_max_us": round(max(lateness) * 1e6, 1) if lateness else None,
        "compute_p50_us": round(_pct(compute, 50) * 1e6, 1),
        "compute_p99_us": round(_pct(compute, 99) * 1e6, 1),
        "latency_p50_ms": round(_pct(latency_s, 50) * 1e3, 2),
        "latency_p99_ms": round(_pct(latency_s, 99) * 1e3, 2),
        "latency_arrival_p50_ms": round(_pct(arrival_s, 50) * 1e3, 2),
        "latency_arrival_p99_ms": round(_pct(arrival_s, 99) * 1e3, 2),
        "detections_per_s": round(detections / wall, 1),
        "wake_on_detection": wake,
        "brought_forward_per_s": round(brought_forward / wall, 1),
        "sched_slice_us": slice_us,  # the loop thread's, as the kernel holds it (0: default)
        "detect_p99_ms": round(_pct(detect_s, 99) * 1e3, 2),  # hand-over to a process included
        "detector_process": detector_process,
        "gil_switch_interval_us": cfg.loop.gil_switch_interval_us,
        "detector": detector_kind,
        "cpu_pct": {
            "daemon": round(100 * own / wall, 1),  # its detector process included
            "detector": round(100 * det_cpu / wall, 1),
            "sim": round(100 * (sim_cpu1 - sim_cpu0) / wall, 1),
        },
        "bus_cycle_us": round(statistics.median(bus_s) * 1e6, 1) if bus_s else None,
        "wire_limit_us": round(cycle_limit_s(baud) * 1e6, 1),
    }


def median_row(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The key-by-key median of runs of one configuration (numbers, and the numbers of
    nested objects); ``runs`` and ``lateness_p99_us_runs`` say what it is the median of."""

    def med(values: list[Any]) -> Any:
        first = values[0]
        if isinstance(first, dict):
            return {k: med([v[k] for v in values]) for k in first}
        if isinstance(first, bool) or not isinstance(first, int | float):
            return first
        finite = [v for v in values if v is not None and math.isfinite(v)]
        return round(statistics.median(finite), 2) if finite else None

    out = {k: med([r[k] for r in rows]) for k in rows[0]}
    out["runs"] = len(rows)
    out["lateness_p99_us_runs"] = [r["lateness_p99_us"] for r in rows]
    return out


def run_all(
    duration_s: float = 10.0,
    configs: tuple[tuple[float, int], ...] = CONFIGS,
    *,
    runs: int = 3,
    detector_process: bool = True,
) -> list[dict[str, Any]]:
    """Each configuration ``runs`` times, interleaved; one median row per configuration."""
    rows: dict[tuple[float, int], list[dict[str, Any]]] = {c: [] for c in configs}
    with tempfile.TemporaryDirectory(prefix="foveate-rt-") as d:
        for _ in range(runs):
            for rate, baud in configs:
                row = run_config(rate, baud, duration_s, Path(d), detector_process=detector_process)
                rows[(rate, baud)].append(row)
    return [median_row(rows[c]) for c in configs]
