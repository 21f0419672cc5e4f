"""What a detector costs the loop thread's wake-up: the interpreter lock, isolated.

A thread sleeps to absolute deadlines at ``--rate`` Hz (as the loop does) and records how
late it wakes, while a second thread runs a detector on rendered 640x480 frames at 60 fps
(as perception does): either the detector itself (``thread``) or a
:class:`~foveate.daemon.core.detection_process.ProcessDetector` (``process``: the thread
only hands frames over), each with the interpreter's switch interval at CPython's default
(5000 µs) or at ``-<N>us``; ``none`` runs no detector. Nothing else runs, so the
difference between the variants is what the detector's hold on the interpreter costs the
sleeper. Run it under ``chrt -f 10`` on a loaded machine, so that the scheduler's delays
do not drown that difference.

Run ``python benchmarks/bench_gil.py [--detector blob|marker] [--runs N] [--duration S]
[--variants none,thread,thread-500us,process,process-500us]``. The runs of the variants
are interleaved; each figure is the median over the runs. Prints one line per variant
and, last, one JSON object ``{"detector", "rows": [...], "load": [...]}``.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_detectors import H, W, blob_frames, marker_frames  # noqa: E402

from foveate.control.cameras import Perspective  # noqa: E402
from foveate.daemon.core.detection_process import ProcessDetector  # noqa: E402
from foveate.drivers.blob_detector import ColorBlobDetector  # noqa: E402
from foveate.drivers.interfaces import Detector, Frame  # noqa: E402
from foveate.drivers.marker_detector import MarkerDetector  # noqa: E402


def make_detector(kind: str) -> Detector:
    cam = Perspective.from_focal(500.0, W / 2, H / 2)
    if kind == "blob":
        return ColorBlobDetector(
            cam, (95, 120, 70), (120, 255, 255), min_area_px=40.0, max_aspect=1.6
        )
    return MarkerDetector(cam, "DICT_4X4_50", 7, track_window=0.0)


def feed(det: Detector, frames: list[np.ndarray], stop: threading.Event, fps: float) -> None:
    t0, k = time.monotonic(), 0
    while not stop.is_set():
        det.detect(Frame(frames[k % len(frames)], time.monotonic(), k))
        k += 1
        wait = t0 + k / fps - time.monotonic()
        if wait > 0:
            time.sleep(wait)


def sleeper(duration_s: float, rate_hz: float) -> list[float]:
    late, period = [], 1.0 / rate_hz
    t0, k = time.monotonic() + 0.05, 0
    while True:
        deadline = t0 + k * period
        wait = deadline - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        now = time.monotonic()
        if now - t0 > duration_s:
            return late
        late.append(max(0.0, now - deadline))
        k += 1


def run(variant: str, kind: str, frames: list[np.ndarray], args: argparse.Namespace) -> dict:
    place, _, switch = variant.partition("-")
    sys.setswitchinterval(float(switch[:-2]) * 1e-6 if switch else 0.005)
    stop = threading.Event()
    det: Detector | None = None
    if place == "thread":
        det = make_detector(kind)
    elif place == "process":
        det = ProcessDetector(functools.partial(make_detector, kind))
        det.start()
    feeder = None
    if det is not None:
        feeder = threading.Thread(target=feed, args=(det, frames, stop, 60.0), daemon=True)
        feeder.start()
    try:
        time.sleep(0.3)
        cpu0 = time.process_time()
        late = sleeper(args.duration, args.rate)
        cpu = time.process_time() - cpu0
    finally:
        stop.set()
        if feeder is not None:
            feeder.join()
        if isinstance(det, ProcessDetector):
            det.close()
        sys.setswitchinterval(0.005)
    p50, p99 = np.percentile(late, [50, 99]) * 1e6
    return {"p50_us": float(p50), "p99_us": float(p99), "cpu_pct": 100 * cpu / args.duration}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--detector", choices=("blob", "marker"), default="blob")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--variants", default="none,thread,thread-500us,process,process-500us")
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    make_frames = blob_frames if args.detector == "blob" else marker_frames
    frames = [f for f, _ in make_frames(rng, 20)]
    variants = args.variants.split(",")
    results: dict[str, list[dict]] = {v: [] for v in variants}
    for _ in range(args.runs):
        for v in variants:
            results[v].append(run(v, args.detector, frames, args))
    rows = []
    for v in variants:
        r = results[v]
        row = {
            "variant": v,
            "lateness_p50_us": round(statistics.median(x["p50_us"] for x in r), 1),
            "lateness_p99_us": round(statistics.median(x["p99_us"] for x in r), 1),
            "lateness_p99_us_runs": [round(x["p99_us"], 1) for x in r],
            "process_cpu_pct": round(statistics.median(x["cpu_pct"] for x in r), 1),
        }
        rows.append(row)
        print(f"{v:16s} {row}")
    print(json.dumps({"detector": args.detector, "rows": rows, "load": os.getloadavg()}))


if __name__ == "__main__":
    main()
