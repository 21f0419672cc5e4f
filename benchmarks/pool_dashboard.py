"""Pool saved ``bench_dashboard.py`` runs: per group of runs (Chromium, the stand-ins of
``--remote-pages`` and ``--synthetic-load``), the median lateness ratio over every pair of
every run, beside each run's own median.

One run of 5–9 pairs on a shared machine moves with the host (single pairs range from 0.1
to 20 when the host stalls in one phase); the pairs of several runs at different hours
tell more. ``benchmarks/results/dashboard_variants.json`` holds one day's runs.

Run: ``python benchmarks/pool_dashboard.py [FILE]``; prints a Markdown table, then one JSON
object (group → pooled median, pairs, runs' medians).
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Any

DEFAULT = Path(__file__).resolve().parent / "results" / "dashboard_variants.json"


def pool(runs: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Group → pooled median ratio, number of pairs, each run's median (in run order)."""
    out: dict[str, dict[str, Any]] = {}
    for run in runs:
        g = out.setdefault(run["group"], {"ratios": [], "runs": [], "label": run["label"]})
        g["ratios"] += run["ratios"]
        g["runs"].append(round(statistics.median(run["ratios"]), 3))
    return {
        name: {
            "label": g["label"],
            "pooled_median": round(statistics.median(g["ratios"]), 3),
            "pairs": len(g["ratios"]),
            "runs": g["runs"],
        }
        for name, g in out.items()
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("file", nargs="?", type=Path, default=DEFAULT)
    args = ap.parse_args()
    doc = json.loads(args.file.read_text())
    pooled = pool(doc["runs"])
    print("| beside the loop | lateness p99 ratio, median of all pairs | pairs | each run |")
    print("|---|---|---|---|")
    for g in pooled.values():
        runs = ", ".join(f"{r:g}" for r in g["runs"])
        print(f"| {g['label']} | {g['pooled_median']:g} | {g['pairs']} | {runs} |")
    print(json.dumps(pooled))


if __name__ == "__main__":
    main()
