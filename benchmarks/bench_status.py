"""The status stream's cost to the loop: lateness p99 with 100 subscribers and a stalled
one over the unloaded run, and the CPU share of the daemon's loop thread (less sensitive
to other load on the machine), for each way of publishing (``status.send_thread`` false: the
loop thread serializes and sends; true: it only queues, a publisher thread sends; and
that with ``status.send_nice = 10``: the publisher and ZMQ I/O threads at nice 10).

Pairs (alone, loaded) of fresh daemon processes against one ``foveate sim``, interleaved
across the approaches (A, B, A, B, …); each approach's ratio is the median over its
pairs. Last line: one JSON object.

    python benchmarks/bench_status.py [--pairs 5] [--seconds 6]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import tempfile
from pathlib import Path

from foveate.daemon.bench.faults import _Plant, lateness_p99_us, subscriber_pair


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--subscribers", type=int, default=100)
    args = ap.parse_args()
    approaches = {
        "loop_thread_send": (False, 0),
        "publisher_thread": (True, 0),
        "publisher_thread_nice10": (True, 10),
    }
    ratios: dict[str, list[float]] = {k: [] for k in approaches}
    cpu: dict[str, list[float]] = {k: [] for k in approaches}
    p99: dict[str, dict[str, list[float]]] = {k: {"alone": [], "loaded": []} for k in approaches}
    with tempfile.TemporaryDirectory(prefix="foveate-bench-status-") as d:
        plant = _Plant(Path(d))
        try:
            for i in range(args.pairs):
                for name, (threaded, nice) in approaches.items():
                    r = subscriber_pair(plant, args.subscribers, args.seconds, threaded, nice)
                    a, b = lateness_p99_us(r["alone"]), lateness_p99_us(r["loaded"])
                    ca = r["alone"].get("loop_thread_cpu_pct", math.nan)
                    cb = r["loaded"].get("loop_thread_cpu_pct", math.nan)
                    p99[name]["alone"].append(a)
                    p99[name]["loaded"].append(b)
                    ratios[name].append(b / a if a > 0 else math.nan)
                    cpu[name].append(cb / ca if ca > 0 else math.nan)
                    print(
                        f"pair {i + 1} {name}: lateness p99 alone {a:.0f} µs, loaded {b:.0f} µs,"
                        f" {b / a:.3f}; loop thread CPU {ca:.1f} % -> {cb:.1f} %",
                        flush=True,
                    )
        finally:
            plant.close()

    def median(xs: list[float]) -> float | None:
        finite = [x for x in xs if math.isfinite(x)]  # a run without a status has no p99
        return round(statistics.median(finite), 3) if finite else None

    out = {
        name: {
            "ratio_median": median(ratios[name]),
            "loop_thread_cpu_ratio_median": median(cpu[name]),
            "ratios": [round(x, 3) if math.isfinite(x) else None for x in ratios[name]],
            "lateness_p99_us_alone_median": median(p99[name]["alone"]),
            "lateness_p99_us_loaded_median": median(p99[name]["loaded"]),
        }
        for name in approaches
    }
    print(json.dumps({"bench": "status_subscribers", "pairs": args.pairs, **out}))


if __name__ == "__main__":
    main()
