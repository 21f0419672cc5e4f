"""A load of a given size that is nobody's dashboard: a process that works through a few
megabytes of memory in place (as an image decoder does) for ``--pct`` per cent of a core of
CPU time in each period of ``1 / --hz`` seconds and sleeps the rest, on absolute deadlines
(a burst missed while the process was held up is not made up).

``bench_dashboard.py --synthetic-load PCT`` runs it instead of the dashboard and its
browser, sized as the browser measured, to tell what the loop's lateness does beside any
load of that size on this machine from what the dashboard itself does.

Run: ``python benchmarks/cpu_load.py --pct 20 [--hz 45] [--mb 4]``; it prints ``ready``
and works until its standard input closes.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pct", type=float, required=True, help="per cent of one core")
    ap.add_argument("--hz", type=float, default=45.0, help="bursts per second")
    ap.add_argument("--mb", type=float, default=4.0, help="memory worked through, MB")
    args = ap.parse_args()
    if not 0.0 < args.pct <= 100.0:
        ap.error(f"--pct {args.pct}: a share of one core, in (0, 100]")
    rng = np.random.default_rng(1)
    buf = rng.integers(0, 255, size=int(args.mb * 1e6), dtype=np.uint8)
    chunk = 256 * 1024  # the clock is read between slices of this many bytes
    period_s = 1.0 / args.hz
    busy_s = period_s * args.pct / 100.0
    stop = threading.Event()

    def until_stdin_closes() -> None:
        sys.stdin.read()
        stop.set()

    threading.Thread(target=until_stdin_closes, daemon=True).start()
    print("ready", flush=True)
    deadline = time.monotonic()
    i = 0
    while not stop.is_set():
        # busy for busy_s of this thread's CPU time (time off the CPU does not count)
        end_cpu = time.thread_time() + busy_s
        while time.thread_time() < end_cpu:
            part = buf[i : i + chunk]
            np.add(part, 1, out=part)  # a pass over the buffer, in place
            i = (i + chunk) % len(buf)
        deadline = max(deadline + period_s, time.monotonic())  # missed bursts are not run
        time.sleep(max(0.0, deadline - time.monotonic()))


if __name__ == "__main__":
    main()
