"""Perception against the loop's lateness: the realtime rows with the detector in a thread
or in a process, and with CPython's switch interval at its default or shorter.

Run ``python benchmarks/bench_perception.py [--duration S] [--runs N] [--rates 200,500]
[--bauds 1000000] [--variants thread,thread-500us,process] [--detector blob|marker]``.
Each variant is one configuration of :func:`foveate.daemon.bench.realtime.run_config`
(``foveate sim`` in its own process, the daemon in this one, perception at 60 fps); the
runs of all variants are interleaved, and each figure is the median over the runs. A
variant is ``thread`` or ``process`` (``detector.process``), optionally followed by
``-<N>us``: the interpreter's switch interval for that run
(``loop.gil_switch_interval_us``; without it, CPython's default of 5000 µs). Prints one
line per variant and configuration and, last, one JSON object ``{"rows": [...],
"load": [...]}``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from foveate.daemon.bench.realtime import median_row, run_config

DEFAULT_SWITCH_US = 5000.0
KEYS = (
    "loop_hz",
    "lateness_p50_us",
    "lateness_p99_us",
    "latency_p99_ms",
    "latency_arrival_p99_ms",
    "detections_per_s",
    "detect_p99_ms",
    "cpu_pct",
)


def parse_variant(v: str) -> tuple[bool, float]:
    """``"process-200us"`` → (in a process, switch interval in µs)."""
    kind, _, switch = v.partition("-")
    if kind not in ("thread", "process") or (switch and not switch.endswith("us")):
        raise ValueError(f"bad variant {v!r}: thread or process, optionally -<N>us")
    return kind == "process", float(switch[:-2]) if switch else DEFAULT_SWITCH_US


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=5.0, help="seconds per run")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--rates", default="200,500")
    ap.add_argument("--bauds", default="1000000")
    ap.add_argument("--variants", default="thread,thread-500us,process,process-500us")
    ap.add_argument("--detector", choices=("blob", "marker"), default="blob")
    ap.add_argument(
        "--fps", type=float, default=60.0, help="camera rate (below 60: a diagnostic only)"
    )
    args = ap.parse_args()
    variants = args.variants.split(",")
    for v in variants:
        parse_variant(v)
    configs = [(float(r), int(b)) for r in args.rates.split(",") for b in args.bauds.split(",")]
    rows: dict[tuple[str, float, int], list[dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory(prefix="foveate-percep-") as d:
        for i in range(args.runs):
            for rate, baud in configs:
                for v in variants:
                    process, switch_us = parse_variant(v)
                    row = run_config(
                        rate,
                        baud,
                        args.duration,
                        Path(d),
                        detector_process=process,
                        switch_interval_us=switch_us,
                        detector_kind=args.detector,
                        fps=args.fps,
                    )
                    rows.setdefault((v, rate, baud), []).append(row)
                    brief = {k: row[k] for k in KEYS}
                    print(f"run {i + 1} {v} {rate:.0f} Hz {baud}: {brief}", file=sys.stderr)
    out = []
    for (v, rate, baud), runs in rows.items():
        m = median_row(runs)
        m["variant"] = v
        out.append(m)
        print(f"{v:16s} {rate:4.0f} Hz {baud:8d}: " + ", ".join(f"{k} {m[k]}" for k in KEYS))
    print(json.dumps({"rows": out, "load": os.getloadavg()}))


if __name__ == "__main__":
    main()
