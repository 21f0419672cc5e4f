"""CPU of the controller's and the estimator's work per tick, outside the loop (not a test).

What the loop's ``control`` and ``estimate`` stages spend in ``foveate.daemon.core.controllers``
and ``foveate.control.estimators`` on one pursuit tick of the default rig: the controller's
angular error and pursuit command (exact law) on one :class:`TickInput`, the Kalman
prediction every tick and an update every 10/3 ticks (60 fps camera, 200 Hz loop), for the
constant-velocity filter and (``estimate_imm_*``, where the checkout has it) the default
IMM filter. Timed
with :func:`time.thread_time_ns` (CPU of this thread only), median and p99 over ``--reps``
ticks. ``bench_tick.py`` measures the whole tick against the emulator; this isolates the
laws' share, so a change to them is seen without the bus's noise.

``--compare ROOT`` also runs the same measurement on another checkout (a directory with a
``foveate`` package, e.g. made from ``git archive``), in interleaved subprocess pairs
(``--pairs``), and reports the median ratio new/old of each figure.

Run: ``python benchmarks/bench_law_cpu.py [--reps N] [--compare ROOT --pairs 5]``. Last
line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

import numpy as np


def measure(reps: int) -> dict[str, float]:
    from foveate.control.estimators import ConstantVelocityKalman
    from foveate.control.kinematics import PanTiltKinematics
    from foveate.daemon.core.controllers import TickInput, make_controller

    kin = PanTiltKinematics()
    kf = ConstantVelocityKalman(accel_psd=20.0, meas_sigma_rad=0.5 / 400.0)
    ctrl = make_controller("exact", kin, position_gain=48.0, deadband_rad=0.3 / 400.0)
    x_d = np.zeros(2)
    law: list[int] = []
    est: list[int] = []
    now = time.thread_time_ns
    t = 0.0
    for k in range(reps + 200):
        t = k * 0.005
        omega = np.array([0.3 * np.sin(t), 0.1 * np.cos(0.7 * t)])
        q = omega - 0.004
        t0 = now()
        if k % 10 in (0, 3, 6):  # 3 frames per 10 ticks
            kf.update(omega, t - 0.012)
        e = kf.predict(t)
        t1 = now()
        inp = TickInput(
            t_s=t,
            t_cmd_s=t,
            q=q,
            q_dot=np.array([0.3, 0.0]),
            estimate=e,
            x=np.array([0.004, -0.004]),
            q_at_x=q,
            x_dot=None,
            x_d=x_d,
            dt_s=0.005,
            new_measurement=k % 3 == 0,
        )
        t2 = now()
        ctrl.angular_error(inp)
        ctrl.pursuit(inp)
        t3 = now()
        if k >= 200:
            est.append(t1 - t0)
            law.append(t3 - t2)
    out = {
        "control_law_median_us": statistics.median(law) / 1e3,
        "control_law_p99_us": float(np.percentile(law, 99)) / 1e3,
        "estimate_median_us": statistics.median(est) / 1e3,
        "estimate_p99_us": float(np.percentile(est, 99)) / 1e3,
    }
    try:  # the default filter, where this checkout has it
        from foveate.control.estimators import make_estimator
    except ImportError:
        return out
    imm = make_estimator("imm", accel_psd=5.0, jerk_psd=100.0, meas_sigma_rad=0.5 / 400.0)
    est = []
    for k in range(reps + 200):
        t = k * 0.005
        omega = np.array([0.3 * np.sin(t), 0.1 * np.cos(0.7 * t)])
        t0 = now()
        if k % 10 in (0, 3, 6):
            imm.update(omega, t - 0.012)
        imm.predict(t)
        if k >= 200:
            est.append(now() - t0)
    out["estimate_imm_median_us"] = statistics.median(est) / 1e3
    out["estimate_imm_p99_us"] = float(np.percentile(est, 99)) / 1e3
    return out


def _run(root: str | None, reps: int) -> dict[str, float]:
    env = dict(os.environ)
    if root is not None:
        env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run(
        [sys.executable, __file__, "--reps", str(reps)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd="/" if root is not None else None,
    )
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=20000)
    ap.add_argument("--compare", help="another checkout's package root")
    ap.add_argument("--pairs", type=int, default=5)
    args = ap.parse_args()
    if args.compare is None:
        print(json.dumps({k: round(v, 2) for k, v in measure(args.reps).items()}))
        return
    new_runs, old_runs = [], []
    for _ in range(args.pairs):
        new_runs.append(_run(None, args.reps))
        old_runs.append(_run(args.compare, args.reps))
    out: dict[str, Any] = {"pairs": args.pairs, "load_avg_1min": os.getloadavg()[0]}
    for k in new_runs[0]:
        out[k] = round(statistics.median(r[k] for r in new_runs), 2)
        if k not in old_runs[0]:
            continue
        out[f"{k}_old"] = round(statistics.median(r[k] for r in old_runs), 2)
        out[f"{k}_ratio"] = round(
            statistics.median(n[k] / o[k] for n, o in zip(new_runs, old_runs, strict=True)), 3
        )
    for k in ("control_law_median_us", "estimate_median_us"):
        print(f"{k}: {out[k]} µs (old {out[k + '_old']} µs, ratio {out[k + '_ratio']})")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
