"""What the short scheduler slice buys the loop: lateness with ``loop.sched_slice_us`` (and
the emulator's ``sim.bus_slice_us``) at the default against the kernel's own slice (0);
with ``--what detector``, the detection process's ``detector.sched_slice_us``
(``--slice-us``) against 0, the loop's and the emulator's at their defaults.

Each pair runs :func:`foveate.daemon.bench.realtime.run_config` twice — the real-time
bench's row: ``foveate sim`` with the wire model in its own process, the daemon on the
real clock, detection at 60 fps in its own process — once with each setting, the order
alternating from pair to pair. Optionally ``--burners N`` processes spin for the whole run
(a busy host: a browser, a compile). The ratio is the median over the pairs of
p99(short slice) / p99(kernel's slice).

    python benchmarks/bench_slice.py [--pairs 5] [--rate 200] [--baud 1000000]
        [--duration 8] [--burners 0] [--what loop|detector] [--slice-us 100]

Last line: one JSON object with ``lateness_p99_us_kernel_slice``,
``lateness_p99_us_short_slice`` (medians over the pairs), ``lateness_p99_ratio_median``,
``latency_arrival_p99_ms_*``, ``loop_hz_*``, ``sched_slice_us`` (as the kernel held it),
``pairs`` and ``ratios``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
import tempfile
from pathlib import Path
from typing import Any

from foveate.daemon.bench.realtime import run_config
from foveate.daemon.config.schema import LoopSection


def _burn(stop: Any) -> None:
    x = 0
    while not stop.is_set():
        for i in range(20_000):
            x += i


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--baud", type=int, default=1_000_000)
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--burners", type=int, default=0)
    ap.add_argument("--slice-us", type=float, default=LoopSection().sched_slice_us)
    ap.add_argument("--what", choices=("loop", "detector"), default="loop")
    args = ap.parse_args()
    settings = {"kernel": 0.0, "short": args.slice_us}
    rows: dict[str, list[dict[str, Any]]] = {"kernel": [], "short": []}
    stop = mp.Event()
    burners = [mp.Process(target=_burn, args=(stop,), daemon=True) for _ in range(args.burners)]
    for p in burners:
        p.start()
    try:
        for k in range(args.pairs):
            order = ("kernel", "short") if k % 2 == 0 else ("short", "kernel")
            for name in order:
                with tempfile.TemporaryDirectory() as tmp:
                    if args.what == "loop":
                        kw = {"sched_slice_us": settings[name]}
                    else:
                        kw = {"detector_slice_us": settings[name]}
                    row = run_config(args.rate, args.baud, args.duration, Path(tmp), **kw)
                rows[name].append(row)
                print(
                    json.dumps(
                        {
                            "pair": k,
                            "slice": name,
                            **{
                                key: row[key]
                                for key in (
                                    "lateness_p99_us",
                                    "latency_arrival_p99_ms",
                                    "loop_hz",
                                    "sched_slice_us",
                                    "detections_per_s",
                                )
                            },
                        }
                    ),
                    flush=True,
                )
    finally:
        stop.set()
        for p in burners:
            p.join(5)

    def med(name: str, key: str) -> float:
        return round(statistics.median(r[key] for r in rows[name]), 2)

    ratios = [
        round(s["lateness_p99_us"] / max(1e-9, c["lateness_p99_us"]), 3)
        for s, c in zip(rows["short"], rows["kernel"], strict=True)
    ]
    out = {
        "what": args.what,
        "rate_hz": args.rate,
        "baud": args.baud,
        "burners": args.burners,
        "pairs": args.pairs,
        # the loop thread's slice as the kernel held it; in detector mode, the one asked for
        "sched_slice_us": (
            rows["short"][0]["sched_slice_us"] if args.what == "loop" else args.slice_us
        ),
        "lateness_p99_us_kernel_slice": med("kernel", "lateness_p99_us"),
        "lateness_p99_us_short_slice": med("short", "lateness_p99_us"),
        "lateness_p99_ratio_median": round(statistics.median(ratios), 3),
        "latency_arrival_p99_ms_kernel_slice": med("kernel", "latency_arrival_p99_ms"),
        "latency_arrival_p99_ms_short_slice": med("short", "latency_arrival_p99_ms"),
        "loop_hz_kernel_slice": med("kernel", "loop_hz"),
        "loop_hz_short_slice": med("short", "loop_hz"),
        "ratios": ratios,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
