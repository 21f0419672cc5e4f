"""``foveate bench --soak SECONDS``: the daemon as a process against ``foveate sim`` (wire
model on) for that long, with a fault from the hot-plug list injected periodically.

Measured from outside, as an operator would: the daemon's RSS, open descriptors and
threads (``/proc/<pid>``), every status and snapshot message (sequence gaps; the loop's
lateness p99 they carry), and one ``status`` command a second on the command channel
(sent, answered). Memory, descriptors and threads are compared from the end of the first
bucket (warmed up) to the end. Time is cut into buckets (a minute; a sixth of the run when it is
shorter than five minutes); buckets with a fault are marked and left out of the
first-versus-last lateness comparison. The result is the bench JSON's ``soak`` object.
"""

from __future__ import annotations

import math
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from foveate.daemon.bench.faults import _free_port, _Plant, _wait_state
from foveate.daemon.bench.hotplug import _command, _Observer
from foveate.daemon.bench.processes import stop_process
from foveate.sim_backend.control_server import control_request

#: The faults injected in turn: (name, control request or None, command after it).
FAULTS: tuple[tuple[str, dict[str, Any], dict[str, Any] | None, float], ...] = (
    ("bus-unplug", {"cmd": "unplug_bus", "for_s": 2.0}, None, 0.0),
    ("camera-unplug", {"cmd": "camera_unplug", "for_s": 2.0}, None, 0.0),
    ("power-cycle", {"cmd": "power_cycle", "id": 1}, None, 0.0),
    # The servo's supply sags for 1 s; resume (as an operator would) 1.5 s after it.
    ("brownout", {"cmd": "brownout", "id": 2, "volts": 7.0, "for_s": 1.0}, {"cmd": "resume"}, 2.5),
)


def _proc(pid: int) -> tuple[float, int, int]:
    """RSS (MB), open descriptors and threads of process ``pid``."""
    rss_kb = threads = 0
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            rss_kb = int(line.split()[1])
        elif line.startswith("Threads:"):
            threads = int(line.split()[1])
    return rss_kb / 1024.0, len(os.listdir(f"/proc/{pid}/fd")), threads


def run(seconds: float, *, fault_every_s: float | None = None) -> dict[str, Any]:
    """Soak for ``seconds``; a fault every ``fault_every_s`` (default: 300 s, or a third
    of a run shorter than 15 minutes)."""
    if fault_every_s is None:
        fault_every_s = 300.0 if seconds >= 900 else seconds / 3.0
    bucket_s = 60.0 if seconds >= 300 else seconds / 6.0
    with tempfile.TemporaryDirectory(prefix="foveate-soak-") as d:
        plant = _Plant(Path(d), wire_model=True)
        daemon = None
        obs = None
        try:
            port = _free_port()
            daemon = plant.daemon(port)
            obs = _Observer(port)
            if not _wait_state(port, "PURSUIT", 30.0):
                raise RuntimeError("the daemon did not start tracking")
            return _soak(plant, daemon.pid, obs, seconds, fault_every_s, bucket_s)
        finally:
            if obs is not None:
                obs.close()
            if daemon is not None:
                stop_process(daemon)
            plant.close()


def _soak(
    plant: _Plant, pid: int, obs: _Observer, seconds: float, fault_every_s: float, bucket_s: float
) -> dict[str, Any]:
    t0 = time.monotonic()
    rss0, fds0, threads0 = _proc(pid)  # replaced after the first bucket (warmed up)
    rss_after_first: float | None = None
    sent = answered = 0
    injected: list[dict[str, Any]] = []
    next_cmd = t0 + 1.0
    next_fault = t0 + fault_every_s
    follow_up: tuple[float, dict[str, Any]] | None = None
    end = t0 + seconds
    while (now := time.monotonic()) < end:
        if rss_after_first is None and now - t0 >= min(60.0, bucket_s):
            # Start-up connections (the observers' own) have settled by now.
            rss_after_first, fds0, threads0 = _proc(pid)
        if now >= next_fault and now + 10.0 < end:
            name, request, after, after_s = FAULTS[len(injected) % len(FAULTS)]
            reply = control_request(plant.control, request)
            injected.append({"name": name, "t_s": round(now - t0, 1), "ok": reply.get("ok")})
            if after is not None:
                follow_up = (now + after_s, after)
            next_fault += fault_every_s
        if follow_up is not None and now >= follow_up[0]:
            _command(plant, follow_up[1])
            follow_up = None
        if now >= next_cmd:
            sent += 1
            if _command(plant, {"cmd": "status"}, timeout_s=2.0).get("ok"):
                answered += 1
            next_cmd += 1.0
        time.sleep(max(0.0, min(next_cmd, end) - time.monotonic()))
    rss1, fds1, threads1 = _proc(pid)
    return _report(
        obs,
        t0,
        seconds,
        bucket_s,
        rss1 - (rss_after_first if rss_after_first is not None else rss0),
        (fds0, fds1, threads0, threads1),
        sent,
        answered,
        injected,
    )


def _report(
    obs: _Observer,
    t0: float,
    seconds: float,
    bucket_s: float,
    rss_growth_mb: float,
    counts: tuple[int, int, int, int],
    sent: int,
    answered: int,
    injected: list[dict[str, Any]],
) -> dict[str, Any]:
    with obs._lock:
        messages = list(obs.messages)
    seqs = sorted({m["seq"] for _, topic, m in messages if topic in ("status", "snapshot")})
    gaps = sum(b - a - 1 for a, b in zip(seqs, seqs[1:], strict=False) if b > a + 1)
    n_buckets = max(1, int(math.ceil(seconds / bucket_s - 1e-9)))
    fault_buckets = {int(f["t_s"] // bucket_s) for f in injected}
    # A fault's effects last a few seconds: the bucket after it too when it is near its end.
    fault_buckets |= {
        int((f["t_s"] + 10.0) // bucket_s) for f in injected if (f["t_s"] + 10.0) < seconds
    }
    per_bucket: list[dict[str, Any]] = []
    for k in range(n_buckets):
        lo, hi = t0 + k * bucket_s, t0 + (k + 1) * bucket_s
        p99s = [
            m["loop"]["lateness_p99_us"]
            for t, topic, m in messages
            if topic == "status" and lo <= t < hi and "loop" in m
        ]
        per_bucket.append(
            {
                "bucket": k,
                "lateness_p99_us": round(statistics.median(p99s), 1) if p99s else None,
                "fault": k in fault_buckets,
            }
        )
    clean = [b for b in per_bucket if not b["fault"] and b["lateness_p99_us"] is not None]
    first, last = (clean[0], clean[-1]) if len(clean) >= 2 else (None, None)
    ratio = (
        round(last["lateness_p99_us"] / first["lateness_p99_us"], 3)
        if first is not None and last is not None and first["lateness_p99_us"] > 0
        else None
    )
    fds0, fds1, threads0, threads1 = counts
    return {
        "seconds": seconds,
        "bucket_s": round(bucket_s, 1),
        "rss_growth_mb": round(rss_growth_mb, 2),
        "fds_start": fds0,
        "fds_end": fds1,
        "threads_start": threads0,
        "threads_end": threads1,
        "lateness_p99_us_per_min": per_bucket,
        "lateness_last_over_first": ratio,
        "status_seq_gaps": gaps,
        "status_messages": len(seqs),
        "commands_sent": sent,
        "commands_answered": answered,
        "faults_injected": injected,
    }


def goals(soak: dict[str, Any]) -> dict[str, bool]:
    """The issue's soak goals, each True if met."""
    ratio = soak.get("lateness_last_over_first")
    return {
        "rss_growth_le_5mb": soak["rss_growth_mb"] <= 5.0,
        "fds_constant": soak["fds_start"] == soak["fds_end"],
        "threads_constant": soak["threads_start"] == soak["threads_end"],
        "lateness_last_within_20pct": ratio is not None and ratio <= 1.2,
        "zero_status_seq_gaps": soak["status_seq_gaps"] == 0,
        "every_command_answered": soak["commands_sent"] == soak["commands_answered"],
    }
