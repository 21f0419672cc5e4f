"""CPU of one loop tick, by stage, on the real clock against the emulator in its own process.

``foveate sim`` runs the mock plant (2 × XM430-W350 on a pty, wire model off, frames over
ZMQ); the daemon runs here, as on hardware (``rig.simulated = false``), at 200 Hz. Every
stage of the tick is wrapped to measure the loop thread's CPU time
(:func:`time.thread_time_ns`, which other threads and processes do not inflate):

- ``bus_read``: ``Head.read_state`` (one fast sync read through ``dynamixel-sdk``);
- ``perception``: taking the newest detection (detection itself runs on its own thread);
- ``estimate``: the measurement into world angles and the Kalman update and prediction;
- ``control``: error, state machine and control law (the tick less every other stage, so
  it also carries the stage meters' own calls: ``stage_meters_us``, the metered tick less
  the unmetered one);
- ``bus_write``: ``Head.command_velocity`` / ``command_position`` (one sync write);
- ``status``: the status reporter (``on_tick``).

``process_cpu_per_tick_us`` is the whole daemon process's CPU per tick (detection thread,
status publisher, command channel included).

The stage wrappers cost the tick what they measure (two ``thread_time_ns`` system calls
and a Python call each, ~12 % of a tick in interleaved runs here), so the tick's own figure
comes from runs without them: ``--runs N`` (default 3) runs of each kind, interleaved — the
tick alone (two clock reads per tick, ``tick_cpu_median_us``, ``tick_cpu_p99_us``,
``process_cpu_per_tick_us``) and the tick with its stages wrapped (``stage_cpu_median_us``,
and their tick's total as ``tick_cpu_with_stage_meters_median_us``), each a fresh plant and
daemon; every figure is the median over its runs (``runs`` lists each run's). The breakdown
of ``control`` (``--detail``: pose history, error, behaviour, control law) adds eight more
clock reads per tick and is off by default.

``--profile`` runs cProfile on the loop thread with the thread's CPU clock as its timer
(so that time asleep and other threads' work do not show; the profiler's own cost
inflates every figure of such a run).

Run: ``python benchmarks/bench_tick.py [--duration S] [--rate HZ] [--runs N] [--detail]
[--profile]``; last line one JSON object with ``tick_cpu_median_us``, ``tick_cpu_p99_us``,
``stage_cpu_median_us``, ``backend``, ``process_cpu_per_tick_us``.

Thread CPU time on a shared virtual machine moves with the host's load; instruction counts
do not. ``--callgrind N`` runs N ticks of the same loop on the simulated rig instead (the
scoreboard's path: emulator on a pty in this process, simulated clock, deterministic),
each tick inside :func:`sys.call_tracing` with the frame taken and the simulation stepped
before it, so that ::

    valgrind --tool=callgrind --collect-atstart=no --toggle-collect=sys_call_tracing \
        --separate-threads=yes python benchmarks/bench_tick.py --callgrind 500

counts the loop thread's instructions of those ticks only (the ``-01`` file's total / N:
bus read and write through the SDK, estimate, control, the command; not the rendering
nor the detection). ``--scenario``/``--controller`` pick the run (default figure-eight,
exact).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import resource
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from foveate.daemon.app.service import Daemon
from foveate.daemon.bench.processes import stop_process
from foveate.daemon.bench.realtime import hardware_config, start_sim

GOAL_TICK_CPU_US = 250.0
STAGES = ("bus_read", "perception", "estimate", "control", "bus_write", "status")
#: Parts of ``control`` measured separately (diagnostics; they stay inside ``control``).
DETAIL = ("history", "error", "behaviour", "law")


#: The loop thread's CPU time, ns (bound once: the meter's own cost is in every figure).
_cpu_ns = time.thread_time_ns


class _Meter:
    """Per-tick CPU time of the stages (the loop thread's only); with ``stages`` off, of
    the tick alone (:meth:`wrap` hands the function back as it is)."""

    def __init__(self, stages: bool = True) -> None:
        self.stages = stages
        self.current = dict.fromkeys(STAGES + DETAIL, 0)
        self.ticks: list[dict[str, int]] = []
        self.totals: list[int] = []

    def wrap(self, stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        if not self.stages:
            return fn

        def timed(*a: Any, **k: Any) -> Any:
            t0 = _cpu_ns()
            try:
                return fn(*a, **k)
            finally:
                self.current[stage] += _cpu_ns() - t0

        return timed

    def wrap_tick(self, fn: Callable[[], Any]) -> Callable[[], Any]:
        def timed() -> Any:
            self.current = dict.fromkeys(STAGES + DETAIL, 0)
            t0 = _cpu_ns()
            out = fn()
            total = _cpu_ns() - t0
            known = sum(v for k, v in self.current.items() if k in STAGES and k != "control")
            self.current["control"] = max(0, total - known)
            self.ticks.append(self.current)
            self.totals.append(total)
            return out

        return timed


def run(
    duration_s: float,
    rate_hz: float,
    profile: bool = False,
    detail: bool = False,
    profile_sort: str = "tottime",
    profile_lines: int = 30,
    stages: bool = True,
) -> dict[str, Any]:
    """One run: a fresh plant and daemon, ``duration_s`` measured after a 1 s warm-up.
    Without ``stages`` only the tick's total is measured (``stage_cpu_median_us`` is then
    None)."""
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        sim, _link, _frames = start_sim(tmp, "tick", 1_000_000, wire_model=False)
        try:
            cfg = hardware_config(tmp, _link, _frames, rate_hz, 1_000_000)
            daemon = Daemon(cfg)
            daemon.start()
            loop, head = daemon.rig.loop, daemon.rig.head
            meter = _Meter(stages)
            head.read_state = meter.wrap("bus_read", head.read_state)  # type: ignore[method-assign]
            head.command_velocity = meter.wrap("bus_write", head.command_velocity)  # type: ignore[method-assign]
            head.command_position = meter.wrap("bus_write", head.command_position)  # type: ignore[method-assign]
            loop.perception.take = meter.wrap("perception", loop.perception.take)  # type: ignore[method-assign]
            loop._ingest = meter.wrap("estimate", loop._ingest)  # type: ignore[method-assign]
            loop._estimate = meter.wrap("estimate", loop._estimate)  # type: ignore[method-assign]
            if loop.on_tick is not None:
                loop.on_tick = meter.wrap("status", loop.on_tick)
            loop.tick = meter.wrap_tick(loop.tick)  # type: ignore[method-assign]
            if detail:
                loop.history.add = meter.wrap("history", loop.history.add)  # type: ignore[method-assign]
                ctrl = loop.controller
                ctrl.angular_error = meter.wrap("error", ctrl.angular_error)  # type: ignore[method-assign]
                ctrl.pursuit = meter.wrap("law", ctrl.pursuit)  # type: ignore[method-assign]
                loop.behaviour.step = meter.wrap("behaviour", loop.behaviour.step)  # type: ignore[method-assign]
            daemon.run(duration_s=1.0)  # warm-up
            meter.ticks.clear()
            meter.totals.clear()
            prof = cProfile.Profile(time.thread_time) if profile else None
            r0 = resource.getrusage(resource.RUSAGE_SELF)
            if prof is not None:
                prof.enable()
            daemon.run(duration_s=duration_s)
            if prof is not None:
                prof.disable()
            r1 = resource.getrusage(resource.RUSAGE_SELF)
            fault, bus_errors = loop.fault_reason, dict(getattr(head, "errors", {}))
            daemon.shutdown()
            if prof is not None:
                stats = pstats.Stats(prof, stream=sys.stderr)
                stats.sort_stats(profile_sort).print_stats(profile_lines)
        finally:
            stop_process(sim)
    n = len(meter.totals)
    proc_s = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    totals_us = np.asarray(meter.totals) / 1e3
    return {
        "tick_cpu_median_us": round(float(np.median(totals_us)), 1),
        "tick_cpu_p99_us": round(float(np.percentile(totals_us, 99)), 1),
        "stage_cpu_median_us": {
            s: round(float(np.median([t[s] for t in meter.ticks])) / 1e3, 1) for s in STAGES
        }
        if stages
        else None,
        "control_detail_median_us": {
            s: round(float(np.median([t[s] for t in meter.ticks])) / 1e3, 1) for s in DETAIL
        }
        if detail and stages
        else None,
        "backend": cfg.bus.backend if hasattr(cfg.bus, "backend") else "dynamixel-sdk",
        "process_cpu_per_tick_us": round(proc_s / max(n, 1) * 1e6, 1),
        "ticks": n,
        "fault": fault,  # a run that ended in FAULT measured no bus writes: not comparable
        "bus_errors": {str(k): v for k, v in bus_errors.items()},
        "rate_hz": rate_hz,
        "goal_tick_cpu_median_us": GOAL_TICK_CPU_US,
    }


def callgrind_ticks(n: int, scenario: str, controller: str) -> dict[str, Any]:
    """``n`` ticks of the loop on the simulated rig, each inside ``sys.call_tracing``
    (module docstring); what the ticks did, for checking that two builds ran the same."""
    import gc

    from foveate.daemon.app.rig import build
    from foveate.daemon.bench import scoreboard as sb

    scen = sb.SCENARIOS[scenario]
    rig = build(sb._config(scen, scen.variants[0], controller, 1))
    sb.settle_writes(rig)
    loop = rig.loop
    take, before = loop.perception.take, loop.before_tick
    taken: list[Any] = [None]
    loop.perception.take = lambda: taken[0]
    loop.before_tick = None
    actions: dict[str, int] = {}
    warm_up, frames0 = 200, 0
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        t0, period = rig.clock.now_s(), loop.period_s
        for k in range(n + warm_up):
            rig.clock.sleep_until(t0 + k * period)
            if before is not None:
                before(rig.clock.now_s())
            taken[0] = take()
            if k < warm_up:
                loop.tick()
                frames0 = loop.stats.frames_used
                continue
            rec = sys.call_tracing(loop.tick, ())
            actions[rec.action.value] = actions.get(rec.action.value, 0) + 1
    finally:
        gc.enable()
        rig.close()
    return {
        "callgrind_ticks": n,
        "scenario": scenario,
        "controller": controller,
        "frames_used": loop.stats.frames_used - frames0,
        "actions": actions,
        "bus_errors": {str(k): v for k, v in rig.head.errors.items()},
    }


def measure(runs: int, duration_s: float, rate_hz: float, detail: bool = False) -> dict[str, Any]:
    """``runs`` runs of the tick alone and ``runs`` with its stages wrapped, interleaved;
    medians over the runs of each kind (module docstring). A run that ended in FAULT
    (no bus writes: not comparable) is listed but left out of the medians, unless every
    run of its kind did."""
    order: list[dict[str, Any]] = []
    for i in range(runs):
        for stages in (False, True) if i % 2 == 0 else (True, False):
            order.append(run(duration_s, rate_hz, detail=detail, stages=stages))

    def kind(stages: bool) -> list[dict[str, Any]]:
        rows = [r for r in order if (r["stage_cpu_median_us"] is not None) == stages]
        return [r for r in rows if not r["fault"]] or rows

    alone, staged = kind(False), kind(True)

    def med(rows: list[dict[str, Any]], *path: str) -> float:
        vals = []
        for row in rows:
            v: Any = row
            for k in path:
                v = v[k]
            vals.append(float(v))
        return round(float(np.median(vals)), 1)

    tick_us, with_meters = med(alone, "tick_cpu_median_us"), med(staged, "tick_cpu_median_us")
    out = dict(alone[0])
    out.update(
        tick_cpu_median_us=tick_us,
        tick_cpu_p99_us=med(alone, "tick_cpu_p99_us"),
        process_cpu_per_tick_us=med(alone, "process_cpu_per_tick_us"),
        ticks=sum(int(r["ticks"]) for r in alone),
        fault=next((r["fault"] for r in order if r["fault"]), None),
        bus_errors={
            k: sum(int(r["bus_errors"].get(k, 0)) for r in order) for k in order[0]["bus_errors"]
        },
        stage_cpu_median_us={s: med(staged, "stage_cpu_median_us", s) for s in STAGES},
        control_detail_median_us={s: med(staged, "control_detail_median_us", s) for s in DETAIL}
        if detail
        else None,
        tick_cpu_with_stage_meters_median_us=with_meters,
        # What the meters add to a tick (their calls fall in ``control``, the remainder).
        stage_meters_us=round(with_meters - tick_us, 1),
        runs=[  # in the order they ran
            {
                "stages": r["stage_cpu_median_us"] is not None,
                "tick_cpu_median_us": r["tick_cpu_median_us"],
                "tick_cpu_p99_us": r["tick_cpu_p99_us"],
                "process_cpu_per_tick_us": r["process_cpu_per_tick_us"],
                "fault": r["fault"],
                "bus_errors": r["bus_errors"],
            }
            for r in order
        ],
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="seconds measured")
    ap.add_argument("--rate", type=float, default=200.0, help="loop rate, Hz")
    ap.add_argument("--runs", type=int, default=3, help="runs of each kind (module docstring)")
    ap.add_argument("--profile", action="store_true", help="cProfile of the loop, on stderr")
    ap.add_argument("--detail", action="store_true", help="break the control stage down too")
    ap.add_argument("--profile-sort", default="tottime", help="pstats sort key of --profile")
    ap.add_argument("--profile-lines", type=int, default=30, help="functions --profile lists")
    ap.add_argument("--callgrind", type=int, default=0, help="N ticks for callgrind (see above)")
    ap.add_argument("--scenario", default="figure-eight", help="--callgrind's scenario")
    ap.add_argument("--controller", default="exact", help="--callgrind's controller")
    args = ap.parse_args()
    if args.callgrind > 0:
        print(json.dumps(callgrind_ticks(args.callgrind, args.scenario, args.controller)))
        return
    if args.profile:
        out = run(
            args.duration,
            args.rate,
            args.profile,
            args.detail,
            args.profile_sort,
            args.profile_lines,
        )
    else:
        out = measure(max(1, args.runs), args.duration, args.rate, args.detail)
    print(
        f"tick CPU {out['tick_cpu_median_us']} µs median, {out['tick_cpu_p99_us']} µs p99 "
        f"(goal ≤ {GOAL_TICK_CPU_US:.0f} µs median); stages {out['stage_cpu_median_us']}; "
        f"process {out['process_cpu_per_tick_us']} µs per tick"
    )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
