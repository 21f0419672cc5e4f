"""Tune the ``pixel-pid`` baseline honestly (not a test).

The pixel PID is the baseline the exact laws are compared with, so its gains must be as
good as this plant allows — found on scenarios it is **not** judged on. The procedure:

1. Tuning scenarios: a seeded random walk (two seeds) and a constant-velocity crossing at
   low tilt, none of which is in the scoreboard (``foveate bench``).
2. Grid search over ``kp`` × ``ki`` × ``kd`` on the simulated rig (full production path,
   simulated time), scoring each set by the mean over the tuning scenarios of the rms
   image error after the first second; a run that loses the target scores infinity.
3. The best set becomes the defaults of ``tracking.pid_kp/ki/kd`` (``daemon/config/schema.py``);
   the table printed here is copied to ``docs/controllers.md``.

Run: ``python benchmarks/tune_pixel_pid.py [--duration S] [--kp 16,32,48 --ki ... --kd ...]
[--jobs N]`` (the grids default to the full one; each simulation is deterministic, so
parallel runs give the same scores). Last line: one JSON object
with the best gains and their score.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from foveate.control.kinematics import RigKind
from foveate.daemon.app.rig import build
from foveate.daemon.bench.scoreboard import settle_writes
from foveate.daemon.config import schema as config_mod
from foveate.daemon.io.reporter import image_error_px

TUNING_SCENARIOS = (
    {"trajectory": "random_walk", "trajectory_params": {"seed": 11, "speed_deg_s": 25.0}},
    {"trajectory": "random_walk", "trajectory_params": {"seed": 12, "speed_deg_s": 25.0}},
    {
        "trajectory": "constant_velocity",
        "trajectory_params": {"velocity_m_s": [0.4, 0.0, 0.0], "pan_deg": -10.0, "tilt_deg": 5.0},
    },
)
KP = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 48.0, 64.0)
# I and D act on the time between measurements (1/60 s at the default camera rate): these
# are the earlier grid's (0, 4, 16) and (0, 0.05, 0.2) per tick, expressed per second.
KI = (0.0, 1.2, 4.8)
KD = (0.0, 0.167, 0.667)


def score(kp: float, ki: float, kd: float, duration_s: float) -> float:
    base = config_mod.load_default()
    rms = []
    for scen in TUNING_SCENARIOS:
        cfg = dataclasses.replace(
            base,
            sim=dataclasses.replace(base.sim, realtime=False, **scen),
            # reply timeouts are real time: generous, for a loaded machine (beyond the
            # key's range, which allows for a USB adapter)
            bus=dataclasses.replace(base.bus, latency_ms=500.0),
            tracking=dataclasses.replace(
                base.tracking, controller="pixel-pid", pid_kp=kp, pid_ki=ki, pid_kd=kd
            ),
        )
        try:
            rig = build(cfg)
        except ConnectionError:  # the emulator lost a reply at set-up on a busy machine
            rig = build(cfg)
        settle_writes(rig)  # reproducible, as the scoreboard's runs
        errs: list[float] = []
        lost = [0]

        def on_tick(rec, rig=rig, errs=errs, lost=lost) -> None:  # type: ignore[no-untyped-def]
            tr = rig.sim.camera.truth(rec.t_s)
            if rec.state.value == "LOST":
                lost[0] += 1
            if rec.t_s > 1.0 and tr.visible and tr.target_px is not None:
                errs.append(image_error_px(RigKind.PAN_TILT, tr.target_px, rig.desired_px))

        rig.loop.on_tick = on_tick
        try:
            rig.loop.run(lambda: False, duration_s=duration_s)
        finally:
            rig.close()
        if lost[0] or not errs:
            return math.inf
        rms.append(float(np.sqrt(np.mean(np.square(errs)))))
    return float(np.mean(rms))


def _score(point: tuple[float, float, float, float]) -> float:
    kp, ki, kd, duration_s = point
    return score(kp, ki, kd, duration_s)


def _floats(text: str | None, default: tuple[float, ...]) -> tuple[float, ...]:
    return default if text is None else tuple(float(v) for v in text.split(","))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--kp", help="comma-separated grid (default: the full grid)")
    ap.add_argument("--ki")
    ap.add_argument("--kd")
    ap.add_argument("--jobs", type=int, default=1, help="simulations in parallel")
    args = ap.parse_args()
    grid = list(itertools.product(_floats(args.kp, KP), _floats(args.ki, KI), _floats(args.kd, KD)))
    with ProcessPoolExecutor(args.jobs) as pool:
        scores = list(pool.map(_score, [(*g, args.duration) for g in grid]))
    results = []
    print(f"{'kp':>6} {'ki':>6} {'kd':>6} {'rms px':>9}")
    for (kp, ki, kd), s in zip(grid, scores, strict=True):
        results.append((s, kp, ki, kd))
        print(f"{kp:6.2f} {ki:6.2f} {kd:6.2f} {s:9.3f}", flush=True)
    best = min(results)
    print(
        f"best: kp={best[1]} ki={best[2]} kd={best[3]} (mean rms {best[0]:.3f} px)", file=sys.stderr
    )
    print(json.dumps({"kp": best[1], "ki": best[2], "kd": best[3], "rms_px": round(best[0], 3)}))


if __name__ == "__main__":
    main()
