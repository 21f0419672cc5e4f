"""Cost of recording: CPU and loop lateness with and without it, file sizes, replay speed.

Interleaved rounds of real-clock runs of the simulated rig at 200 Hz (camera 60 fps,
frames recorded at 15 fps), with the daemon's interpreter switch interval: each round runs
once without recording and once with each variant of the recorder settings (in a rotating
order); the CPU added and the lateness-p99 ratio are medians over the rounds of
(with - without) and (with / without). The top-level keys are those of the default
settings.

Beside them, figures that depend less on other load on the machine, per variant: the
recorder threads' own CPU (``writer_cpu_pct_median``: writer and JPEG encoder,
``time.thread_time``), the writer's CPU by kind of step with the longest step
(``writer_steps_us``) and its CPU in steps that hold the interpreter lock
(``writer_lock_ms_per_s``); how often the loop thread woke while the writer was draining
its queue (``wakes_in_drain_pct``: it may then wait for the lock) and the drains' length;
the loop thread's run-queue wait, blocking waits beyond its one sleep and preemptions per
tick (``/proc/thread-self``).

    python benchmarks/bench_record.py [PAIRS [RUN_S [SCHED_FIFO [VARIANTS]]]]

``SCHED_FIFO`` > 0 runs the loop thread at that SCHED_FIFO priority (other processes on a
busy machine then no longer delay it); ``VARIANTS`` is a comma-separated list of the names
in ``VARIANTS`` and ``MORE_VARIANTS`` (``default`` and ``no_frames`` needed). Last line:
one JSON object.
"""

from __future__ import annotations

import dataclasses
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from foveate.daemon.app.replay import replay
from foveate.daemon.app.rig import build
from foveate.daemon.app.service import config_dict
from foveate.daemon.config.schema import ChunkCompression, load_default
from foveate.daemon.core.loop_state import snapshot
from foveate.daemon.io.recorder import Recorder, recorder_options
from foveate.daemon.io.recording import read
from foveate.drivers.dynamixel_head import BusError

PAIRS = int(sys.argv[1]) if len(sys.argv) > 1 else 5
RUN_S = float(sys.argv[2]) if len(sys.argv) > 2 else 4.0
#: ``loop.sched_fifo_priority`` of every run (third argument; 0: the default, none). With
#: the loop thread at SCHED_FIFO the other processes on a busy machine no longer delay it,
#: and what is left of the difference is this process's own threads (the interpreter lock).
FIFO = int(sys.argv[3]) if len(sys.argv) > 3 else 0


#: Recorder settings measured against no recording: name -> [record] overrides.
VARIANTS: dict[str, dict[str, object]] = {
    "default": {},
    "no_frames": {"frames": False},
    "timer_wake": {"tick_wake": False},
    "encoder_nice0": {"encoder_nice": 0},
}
#: Measured once (see docs/recording.md); add them back to compare again.
MORE_VARIANTS: dict[str, dict[str, object]] = {
    "lz4": {"compression": ChunkCompression.LZ4},
    "width320": {"frame_max_width_px": 320},
    "q50": {"jpeg_quality": 50},
    "wake_per_message": {"batch_s": 0.0},
    "writer_nice10": {"writer_nice": 10},
}
ALL_VARIANTS = {**VARIANTS, **MORE_VARIANTS}
#: The variants measured (fourth argument, comma-separated; must include ``default`` and
#: ``no_frames``, whose figures are the top-level keys).
SELECTED = sys.argv[4].split(",") if len(sys.argv) > 4 else list(VARIANTS)
VARIANTS = {n: ALL_VARIANTS[n] for n in SELECTED}
#: The loop thread's scheduling figures per tick (see ``one_run``).
PROXIES = ("run_wait_us_per_tick", "extra_waits_per_tick", "preemptions_per_tick")
#: How the loop's wake-ups met the writer's work (see ``wake_overlap``).
OVERLAP = ("wakes_in_drain_pct", "drain_ms_mean", "late_in_drain_p50_us", "writer_lock_ms_per_s")
#: Variant keys that are Recorder arguments rather than [record] keys.
RECORDER_ONLY = ("batch_s", "writer_nice", "tick_wake")


def one_run(path: Path | None, overrides: dict[str, object] | None = None) -> dict[str, Any]:
    """One run, started again (up to twice) when the emulated servos do not answer at
    start-up, as happens on a machine loaded to several times its cores."""
    for attempt in range(3):
        if path is not None and path.exists():
            path.unlink()
        try:
            return _one_run(path, overrides)
        except BusError as exc:
            if attempt == 2:
                raise
            print(f"run not started ({exc}); again", file=sys.stderr)
    raise AssertionError("unreachable")


def _one_run(path: Path | None, overrides: dict[str, object] | None = None) -> dict[str, Any]:
    cfg = load_default()
    extra = {k: v for k, v in (overrides or {}).items() if k in RECORDER_ONLY}
    keys = {k: v for k, v in (overrides or {}).items() if k not in RECORDER_ONLY}
    cfg = dataclasses.replace(
        cfg,
        record=dataclasses.replace(cfg.record, **keys),  # type: ignore[arg-type]
        loop=dataclasses.replace(cfg.loop, sched_fifo_priority=FIFO),
    )
    rig = build(cfg)
    sys.setswitchinterval(cfg.loop.gil_switch_interval_us * 1e-6)  # as the daemon does
    rec = None
    if path is not None:
        opts = recorder_options(cfg.record)
        opts.update(rotate_mb=0.0, rotate_s=0.0, min_free_mb=0.0, **extra)
        rec = Recorder(
            path,
            snapshot_fn=lambda: snapshot(rig.loop),
            config_fn=lambda: config_dict(cfg),
            **opts,  # type: ignore[arg-type]
        )
        rig.perception.frame_hooks.append(rec.frame)

        def on_tick(r: object) -> None:
            fr = r.frame  # type: ignore[attr-defined]
            pose = None if fr is None else rig.loop.history.at(fr.t_capture_s)
            rec.tick(r, pose)  # type: ignore[arg-type]

        rig.loop.on_tick = on_tick
        rec.drain_log = []
        rec.start(rig.clock.now_s())
    wakes: list[float] = []
    sleep_until = rig.clock.sleep_until

    def traced_sleep_until(t_s: float) -> None:
        sleep_until(t_s)
        wakes.append(time.monotonic())

    rig.clock.sleep_until = traced_sleep_until  # type: ignore[method-assign]
    try:
        s0 = thread_sched()
        c0, w0, l0 = time.process_time(), time.monotonic(), time.thread_time()
        rig.loop.run(lambda: False, duration_s=RUN_S)
        wall = time.monotonic() - w0
        s1 = thread_sched()
        ticks = max(1, len(rig.loop.stats.lateness_s))
        cpu = 100.0 * (time.process_time() - c0) / wall
        loop_cpu = 100.0 * (time.thread_time() - l0) / wall
        late = np.fromiter(rig.loop.stats.lateness_s, float)
        p99 = float(np.percentile(late, 99) * 1e6) if late.size else 0.0
    finally:
        out: dict[str, Any] = {"dropped": 0, "writer_pct": 0.0, "by_kind": {}}
        if rec is not None:
            rec.stop()
            out["dropped"] = rec.dropped
            # The recorder's threads: the writer and the JPEG encoder.
            out["writer_pct"] = 100.0 * (rec.writer_cpu_s + rec.encoder_cpu_s) / wall
            out["by_kind"] = rec.cpu_by_kind
            # The writer's CPU in steps that hold the interpreter lock (all but the JPEG
            # encoding; closing a chunk releases it while compressing: an upper bound).
            held_s = sum(v[1] for k, v in rec.cpu_by_kind.items() if k != "frame_encode")
            out["writer_lock_ms_per_s"] = 1e3 * held_s / wall
            out.update(wake_overlap(wakes, rec.drain_log or [], rig.loop.stats.lateness_s))
            out.update(child_stats(rec, wall))
        rig.close()
        sys.setswitchinterval(0.005)
        if FIFO:  # back to normal: the next run's threads would inherit SCHED_FIFO
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    out.update(
        # The loop thread: waits for a core (µs per tick), blocking waits beyond its one
        # sleep per tick (for the interpreter lock, mostly) and preemptions, per tick.
        run_wait_us_per_tick=1e6 * (s1[0] - s0[0]) / ticks,
        extra_waits_per_tick=(s1[1] - s0[1]) / ticks - 1.0,
        preemptions_per_tick=(s1[2] - s0[2]) / ticks,
        cpu=cpu,
        p99=p99,
        loop_cpu=loop_cpu,
        size_mb=path.stat().st_size / 1e6 if path is not None else 0.0,
    )
    return out


def wake_overlap(
    wakes: list[float], drains: list[tuple[float, float]], lateness_s: Any
) -> dict[str, float]:
    """How often the loop thread woke while the writer thread was draining its queue
    (running Python: the loop then waits for the interpreter), and the lateness p99 of
    those ticks."""
    w = np.asarray(wakes)
    if not drains or w.size == 0:
        return {"wakes_in_drain_pct": 0.0}
    d = np.asarray(drains)
    i = np.searchsorted(d[:, 0], w, side="right") - 1
    inside = (i >= 0) & (w <= d[np.clip(i, 0, None), 1])
    late = np.fromiter(lateness_s, float)
    n = min(late.size, inside.size)
    late_in = late[-n:][inside[-n:]] if n else late[:0]
    return {
        "wakes_in_drain_pct": 100.0 * float(inside.mean()),
        "drain_ms_mean": 1e3 * float(np.mean(d[:, 1] - d[:, 0])),
        "late_in_drain_p50_us": float(np.median(late_in) * 1e6) if late_in.size else 0.0,
    }


def thread_sched() -> tuple[float, int, int]:
    """The calling thread's run-queue wait (s), voluntary and involuntary switches."""
    wait_ns = int(Path("/proc/thread-self/schedstat").read_text().split()[1])
    fields = dict(
        line.split(":", 1) for line in Path("/proc/thread-self/status").read_text().splitlines()
    )
    return (
        wait_ns * 1e-9,
        int(fields["voluntary_ctxt_switches"]),
        int(fields["nonvoluntary_ctxt_switches"]),
    )


def child_stats(rec: Recorder, wall_s: float) -> dict[str, float]:
    """The CPU share of the recorder's child process, if it has one."""
    cpu_s = getattr(rec, "child_cpu_s", None)
    return {} if cpu_s is None else {"child_pct": 100.0 * cpu_s / wall_s}


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench_record_"))
    names = SELECTED
    cpu_wo: list[float] = []
    late_wo: list[float] = []
    loop_wo: list[float] = []
    proxies_wo: dict[str, list[float]] = {k: [] for k in PROXIES}
    keys = (
        ("cpu", "late", "added", "ratio", "size", "writer", "loop_cpu", "child") + PROXIES + OVERLAP
    )
    per: dict[str, dict[str, list[float]]] = {n: {k: [] for k in keys} for n in names}
    kinds: dict[str, dict[str, list[float]]] = {n: {} for n in names}
    dropped = 0
    for i in range(PAIRS):
        a = one_run(None)
        cpu_wo.append(a["cpu"])
        late_wo.append(a["p99"])
        loop_wo.append(a["loop_cpu"])
        for k in PROXIES:
            proxies_wo[k].append(a[k])
        order = names[i % len(names) :] + names[: i % len(names)]
        for n in order:
            b = one_run(tmp / f"{n}-{i}.mcap", VARIANTS[n])
            v = per[n]
            v["cpu"].append(b["cpu"])
            v["late"].append(b["p99"])
            v["added"].append(b["cpu"] - a["cpu"])
            v["ratio"].append(b["p99"] / a["p99"] if a["p99"] > 0 else float("nan"))
            v["size"].append(b["size_mb"])
            v["writer"].append(b["writer_pct"])
            v["loop_cpu"].append(b["loop_cpu"])
            v["child"].append(b.get("child_pct", 0.0))
            for k in PROXIES:
                v[k].append(b[k])
            for k in OVERLAP:
                v[k].append(b.get(k, 0.0))
            for kind, (count, total_s, max_s) in b["by_kind"].items():
                k = kinds[n].setdefault(kind, [0.0, 0.0, 0.0])
                k[0] += count
                k[1] += total_s
                k[2] = max(k[2], max_s)
            dropped += b["dropped"]
            print(
                f"round {i} {n}: cpu {a['cpu']:.1f}% -> {b['cpu']:.1f}% (writer "
                f"{b['writer_pct']:.1f}%, child {b.get('child_pct', 0.0):.1f}%, loop thread "
                f"{a['loop_cpu']:.1f}% -> {b['loop_cpu']:.1f}%), p99 late {a['p99']:.0f} -> "
                f"{b['p99']:.0f} µs ({b['p99'] / a['p99']:.3f}); per tick: run wait "
                f"{a['run_wait_us_per_tick']:.0f} -> {b['run_wait_us_per_tick']:.0f} µs, extra "
                f"waits {a['extra_waits_per_tick']:.3f} -> {b['extra_waits_per_tick']:.3f}; "
                f"wakes in a drain {b.get('wakes_in_drain_pct', 0):.2f} % (drain "
                f"{b.get('drain_ms_mean', 0):.2f} ms, their lateness p50 "
                f"{b.get('late_in_drain_p50_us', 0):.0f} µs)",
                flush=True,
            )
    rec = read(tmp / "default-0.mcap")
    t0 = time.perf_counter()
    replay(rec)
    replay_s = time.perf_counter() - t0
    per_min = 60.0 / RUN_S

    def med(n: str, k: str, nd: int = 2) -> float:
        return round(statistics.median(per[n][k]), nd)

    variants = {
        n: {
            "cpu_pp_added_median": med(n, "added"),
            "writer_cpu_pct_median": med(n, "writer"),
            "child_cpu_pct_median": med(n, "child"),
            "loop_thread_cpu_pct_median": med(n, "loop_cpu"),
            "lateness_p99_ratio_median": med(n, "ratio", 3),
            "lateness_p99_ratios": [round(r, 3) for r in per[n]["ratio"]],
            "loop_thread_per_tick": {k: med(n, k, 3) for k in PROXIES},
            "wake_overlap": {k: med(n, k, 3) for k in OVERLAP},
            "mb_per_min": round(statistics.median(per[n]["size"]) * per_min, 2),
            # The writer thread's CPU by kind of work: mean and longest step, µs. A step
            # that does not release the interpreter holds it that long.
            "writer_steps_us": {
                kind: {
                    "count": int(c),
                    "mean_us": round(1e6 * t / max(c, 1), 1),
                    "max_us": round(1e6 * m, 1),
                }
                for kind, (c, t, m) in sorted(kinds[n].items())
            },
        }
        for n in names
    }
    doc = {
        "cpu_pct_without": round(statistics.median(cpu_wo), 2),
        "cpu_pct_with": med("default", "cpu"),
        "cpu_pp_added_median": med("default", "added"),
        "writer_cpu_pct_median": med("default", "writer"),
        "lateness_p99_us_without": round(statistics.median(late_wo), 1),
        "lateness_p99_us_with": med("default", "late", 1),
        "lateness_p99_ratio_median": med("default", "ratio", 3),
        "lateness_p99_ratios": variants["default"]["lateness_p99_ratios"],
        "loop_thread_cpu_pct_without": round(statistics.median(loop_wo), 2),
        "loop_thread_per_tick_without": {
            k: round(statistics.median(v), 3) for k, v in proxies_wo.items()
        },
        "mb_per_min_with_frames": variants["default"]["mb_per_min"],
        "mb_per_min_without_frames": variants["no_frames"]["mb_per_min"],
        "replay_s_per_recorded_min": round(replay_s * 60.0 / max(rec.duration_s, 1e-9), 2),
        "dropped": dropped,
        "variants": variants,
        "pairs": PAIRS,
        "sched_fifo_priority": FIFO,
        "run_s": RUN_S,
        "loadavg": Path("/proc/loadavg").read_text().split()[:3],
    }
    print(json.dumps(doc))


if __name__ == "__main__":
    main()
