"""Driver benchmark: the Dynamixel head's read + write cycle, and the detectors.

Run ``python benchmarks/bench_drivers.py [--cycles N]``. For a 2-servo XM430 head against
the emulated bus on a pty (through dynamixel-sdk and the driver's port handler), with the
wire-time model off and at 1 Mbps and 4 Mbps (Return Delay Time 0): achieved cycles per
second beside the wire-time limit of one cycle (fast sync read of 8 bytes per servo + sync
write of 8 bytes per servo), and the CPU time the head's thread spends per cycle (the
busy-wait of the stock SDK port handler would make it equal to the cycle time). Then the
detector figures of ``bench_detectors.py``. Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from foveate.daemon.bench.realtime import cycle_limit_s
from foveate.drivers.dynamixel_head import AxisConfig, BusConfig, DynamixelHead
from foveate.drivers.interfaces import MonotonicClock
from foveate.sim_backend.bus import Bus, WireTiming
from foveate.sim_backend.transport import PtyBus

AXES = (
    AxisConfig("pan", 1, "XM430-W350", -2.5, 2.5, 4.0),
    AxisConfig("tilt", 2, "XM430-W350", -1.2, 1.2, 4.0),
)


def run_head(baud: int | None, cycles: int) -> dict[str, float]:
    timing = WireTiming(enabled=True, baud=baud) if baud else None
    bus = Bus(2, MonotonicClock(), timing=timing)
    for a in AXES:
        bus.add(a.model, a.id)
    with PtyBus(bus) as pty:
        head = DynamixelHead(BusConfig(pty.path, baudrate=baud or 1_000_000, latency_ms=5.0), AXES)
        head.connect()
        v = np.array([0.3, -0.2])
        for _ in range(50):
            head.read_state()
            head.command_velocity(v)
        times = []
        cpu0 = time.thread_time()
        wall0 = time.perf_counter()
        fails = 0
        for _ in range(cycles):
            t = time.perf_counter()
            fails += not head.read_state().fresh
            head.command_velocity(v)
            times.append(time.perf_counter() - t)
        wall = time.perf_counter() - wall0
        cpu = time.thread_time() - cpu0
        head.close()
    med = statistics.median(times)
    return {
        "cycles_per_s": cycles / wall,
        "median_us": med * 1e6,
        "p99_us": float(np.percentile(times, 99)) * 1e6,
        "cpu_us_per_cycle": cpu / cycles * 1e6,
        "cpu_pct": 100.0 * cpu / wall,
        "failures": float(fails),
    }


def detector_figures() -> dict[str, float]:
    """Run bench_detectors.py and read the JSON object on its last line."""
    path = Path(__file__).with_name("bench_detectors.py")
    proc = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, check=True)
    figures: dict[str, float] = json.loads(proc.stdout.strip().splitlines()[-1])
    return figures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=2000)
    args = ap.parse_args()
    out: dict[str, float] = {}
    print(
        f"{'wire model':<12} {'cycles/s':>9} {'limit/s':>9} {'median us':>10} {'p99 us':>9} "
        f"{'cpu us/cyc':>10} {'cpu %':>6}"
    )
    for label, baud, key in (
        ("off", None, "nowire"),
        ("1 Mbps", 1_000_000, "1M"),
        ("4 Mbps", 4_000_000, "4M"),
    ):
        r = run_head(baud, args.cycles)
        limit = 1.0 / cycle_limit_s(baud) if baud else float("nan")
        print(
            f"{label:<12} {r['cycles_per_s']:9.0f} {limit:9.0f} {r['median_us']:10.0f} "
            f"{r['p99_us']:9.0f} {r['cpu_us_per_cycle']:10.0f} {r['cpu_pct']:6.1f}"
        )
        out[f"cycles_per_s_{key}"] = round(r["cycles_per_s"], 1)
        if baud:
            out[f"limit_per_s_{key}"] = round(limit, 1)
        if key == "1M":
            out["cpu_pct_per_cycle_rate"] = round(r["cpu_pct"], 1)
    det = detector_figures()
    print(
        f"blob: {det['blob_median_ms']:.2f} ms median, centroid error "
        f"{det['blob_centroid_err_px']:.3f} px; ArUco: {det['aruco_median_ms']:.2f} ms median"
    )
    out["blob_median_ms"] = det["blob_median_ms"]
    out["aruco_median_ms"] = det["aruco_median_ms"]
    out["blob_centroid_err_px"] = det["blob_centroid_err_px"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
