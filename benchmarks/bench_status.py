"""The status stream's cost to the loop: lateness p99 with 100 subscribers and a stalled
one over the unloaded run, for each way of publishing (``status.send_thread`` false: the
loop thread serializes and sends; true: it only queues, a publisher thread sends; and that
with ``status.send_nice = 10``: the publisher and ZMQ I/O threads at nice 10).

Each round starts one daemon per approach against one ``foveate sim`` (approaches in a
rotating order) and runs ``--pairs-per-daemon`` interleaved pairs of phases in it (alone,
loaded; then loaded, alone; ...). A phase is one full window of the loop's lateness
percentile (2,000 ticks, 10 s at 200 Hz) after the subscribers connect or go, so that its
p99 is that of its own ticks (:func:`foveate.daemon.bench.faults.subscriber_pairs`). Each
approach's ratio is the median over all its pairs. Beside it, figures that depend less on
other load on the machine: the loop thread's CPU per tick, its run-queue wait per tick, its
blocking waits beyond its one sleep per tick (for the interpreter lock, mostly), and the
CPU share of the ZMQ I/O threads and of the daemon's other threads. Last line: one JSON
object.

    python benchmarks/bench_status.py [--rounds 3] [--pairs-per-daemon 2]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from foveate.daemon.bench.faults import _Plant, lateness_p99_us, subscriber_pairs, summarise_pairs
from foveate.daemon.config.schema import StatusSection

APPROACHES = {
    "loop_thread_send": (False, 0),
    "publisher_thread": (True, 0),
    "publisher_thread_nice10": (True, 10),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--pairs-per-daemon", type=int, default=2)
    ap.add_argument("--subscribers", type=int, default=100)
    ap.add_argument("--approaches", default=",".join(APPROACHES))
    ap.add_argument(
        "--sched-fifo",
        type=int,
        default=0,
        help="the daemon's loop.sched_fifo_priority (0: none): on a busy machine, leaves "
        "what the daemon's own threads do to the loop",
    )
    args = ap.parse_args()
    names = args.approaches.split(",")
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in names}
    with tempfile.TemporaryDirectory(prefix="foveate-bench-status-") as d:
        plant = _Plant(Path(d))
        try:
            for i in range(args.rounds):
                for name in names[i % len(names) :] + names[: i % len(names)]:
                    threaded, nice = APPROACHES[name]
                    got = subscriber_pairs(
                        plant,
                        args.subscribers,
                        args.pairs_per_daemon,
                        threaded,
                        nice,
                        sched_fifo_priority=args.sched_fifo,
                    )
                    runs[name] += got
                    for r in got:
                        a, b = r["alone"], r["loaded"]
                        pa, pb = lateness_p99_us(a), lateness_p99_us(b)
                        print(
                            f"round {i + 1} {name}: lateness p99 alone {pa:.0f} µs, loaded "
                            f"{pb:.0f} µs, {pb / pa:.3f}; loop thread per tick: CPU "
                            f"{a.get('loop_cpu_us_per_tick')} -> {b.get('loop_cpu_us_per_tick')}"
                            f" µs, run-queue wait {a.get('loop_run_wait_us_per_tick')} -> "
                            f"{b.get('loop_run_wait_us_per_tick')} µs, extra waits "
                            f"{a.get('loop_extra_waits_per_tick')} -> "
                            f"{b.get('loop_extra_waits_per_tick')}; ZMQ I/O CPU "
                            f"{a.get('zmq_io_cpu_pct')} -> {b.get('zmq_io_cpu_pct')} %",
                            flush=True,
                        )
        finally:
            plant.close()

    default = StatusSection()
    default_name = next(
        (k for k, v in APPROACHES.items() if v == (default.send_thread, default.send_nice)), None
    )
    out: dict[str, Any] = {}
    for name in names:
        s = summarise_pairs(runs[name])
        out[name] = {
            "ratio_median": s["ratio"],
            "ratios": s["ratios"],
            "pairs": s["pairs"],
            "valid_pairs": s["valid_pairs"],
            "loop_thread_cpu_ratio_median": s["loop_thread_cpu_ratio"],
            "lateness_p99_us_alone_median": s["lateness_p99_us_alone"],
            "lateness_p99_us_loaded_median": s["lateness_p99_us_loaded"],
            "proxies": s["proxies"],
            "phase_ticks": s["phase_ticks"],
        }
    print(
        json.dumps(
            {
                "bench": "status_subscribers",
                "rounds": args.rounds,
                "pairs_per_daemon": args.pairs_per_daemon,
                "sched_fifo_priority": args.sched_fifo,
                # The configuration's defaults (status.send_thread, status.send_nice):
                "default_approach": default_name,
                "ratio_median": out.get(default_name or "", {}).get("ratio_median"),
                "loadavg": os.getloadavg(),
                **out,
            }
        )
    )


if __name__ == "__main__":
    main()
