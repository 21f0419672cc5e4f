"""Benchmark of the per-tick pan-tilt control computation (not a test).

One tracking-loop tick evaluates, for the single tracked point, the target's world angles
(:func:`pan_tilt.target_angles`), the exact saccade command
(:func:`pan_tilt.position_command`) and the exact velocity command
(:func:`pan_tilt.velocity_command`). This script reports

- the median and 99th percentile of one tick (the three calls on one point, as numpy
  arrays of shape ``(2,)``, as the loop passes them), each tick timed with
  :func:`time.perf_counter_ns` over ``--reps`` repetitions after a warm-up, plus the
  median of each call alone;
- the throughput of the same three calls vectorised over ``--points`` points (points/s,
  median of ``--runs`` runs).

Targets: tick median <= 30 us, throughput >= 5e6 points/s. When the tick target is
missed, a cProfile summary of the ticks is printed to show the dominant cost.

The last line of the output is one JSON object
``{"tick_median_us": ..., "tick_p99_us": ..., "vector_points_per_s": ...}``.

Run: ``python benchmarks/bench_control.py [--reps N] [--points N] [--runs N]``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import statistics
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from foveate.control import pan_tilt
from foveate.control.types import FloatArray

TICK_TARGET_US = 30.0
THROUGHPUT_TARGET_POINTS_PER_S = 5e6
WARMUP_REPS = 2000
#: Block size of the cache-blocked diagnostic run (32768 points = 256 KiB per component).
BLOCK_POINTS = 32_768


def _tick_inputs() -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    x = np.array([0.12, -0.07])
    x_dot = np.array([0.30, 0.10])
    theta = np.array([0.25, 0.15])
    theta_dot = np.array([0.50, -0.20])
    return x, x_dot, theta, theta_dot


def tick(x: FloatArray, x_dot: FloatArray, theta: FloatArray, theta_dot: FloatArray) -> None:
    """One control tick: angles, position command, velocity command."""
    pan_tilt.target_angles(x, theta)
    pan_tilt.position_command(x, theta)
    pan_tilt.velocity_command(x, x_dot, theta, theta_dot)


def _time_ns(fn: Callable[[], object], reps: int) -> NDArray[np.int64]:
    """Per-call durations (ns) of ``fn`` over ``reps`` calls, after a warm-up."""
    for _ in range(WARMUP_REPS):
        fn()
    out = np.empty(reps, dtype=np.int64)
    clock = time.perf_counter_ns
    for i in range(reps):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out


def bench_tick(reps: int) -> tuple[float, float, dict[str, float]]:
    """(median us, p99 us, per-call median us) of one tick on one point."""
    x, x_dot, theta, theta_dot = _tick_inputs()
    ticks = _time_ns(lambda: tick(x, x_dot, theta, theta_dot), reps)
    per_call = {
        "target_angles": _time_ns(lambda: pan_tilt.target_angles(x, theta), reps),
        "position_command": _time_ns(lambda: pan_tilt.position_command(x, theta), reps),
        "velocity_command": _time_ns(
            lambda: pan_tilt.velocity_command(x, x_dot, theta, theta_dot), reps
        ),
    }
    medians = {k: float(np.median(v)) / 1e3 for k, v in per_call.items()}
    return float(np.median(ticks)) / 1e3, float(np.percentile(ticks, 99)) / 1e3, medians


def _vector_inputs(points: int, seed: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.8, 0.8, (points, 2))
    x_dot = rng.normal(0.0, 0.5, (points, 2))
    theta = np.column_stack([rng.uniform(-1.5, 1.5, points), rng.uniform(-0.6, 0.6, points)])
    theta_dot = rng.normal(0.0, 1.0, (points, 2))
    return x, x_dot, theta, theta_dot


def _median_s(fn: Callable[[], object], runs: int) -> tuple[float, list[float], float]:
    """(median wall time, wall times, median process CPU time) of ``runs`` calls, in s."""
    fn()  # warm-up
    times_s: list[float] = []
    cpu_s: list[float] = []
    for _ in range(runs):
        c0 = time.process_time_ns()
        t0 = time.perf_counter_ns()
        fn()
        times_s.append((time.perf_counter_ns() - t0) / 1e9)
        cpu_s.append((time.process_time_ns() - c0) / 1e9)
    return statistics.median(times_s), times_s, statistics.median(cpu_s)


def bench_vector(points: int, runs: int, seed: int = 7) -> tuple[float, list[float], float]:
    """One tick vectorised over ``points`` points: (median points/s by wall time, run
    times in s, median points/s by process CPU time)."""
    x, x_dot, theta, theta_dot = _vector_inputs(points, seed)
    median_s, times_s, cpu_s = _median_s(lambda: tick(x, x_dot, theta, theta_dot), runs)
    return points / median_s, times_s, points / cpu_s


def vector_breakdown(points: int, runs: int, seed: int = 7) -> dict[str, float]:
    """Diagnostics of the vectorised tick: median ms of each call, and points/s when the
    same points are fed in cache-sized blocks of :data:`BLOCK_POINTS`."""
    x, x_dot, theta, theta_dot = _vector_inputs(points, seed)
    out = {
        "target_angles_ms": _median_s(lambda: pan_tilt.target_angles(x, theta), runs)[0] * 1e3,
        "position_command_ms": _median_s(lambda: pan_tilt.position_command(x, theta), runs)[0]
        * 1e3,
        "velocity_command_ms": _median_s(
            lambda: pan_tilt.velocity_command(x, x_dot, theta, theta_dot), runs
        )[0]
        * 1e3,
    }

    def blocked() -> None:
        for i in range(0, points, BLOCK_POINTS):
            s = slice(i, i + BLOCK_POINTS)
            tick(x[s], x_dot[s], theta[s], theta_dot[s])

    out["blocked_points_per_s"] = points / _median_s(blocked, runs)[0]
    return out


def profile_ticks(reps: int) -> str:
    """cProfile summary (top functions by own time) of ``reps`` ticks."""
    x, x_dot, theta, theta_dot = _tick_inputs()
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(reps):
        tick(x, x_dot, theta, theta_dot)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(15)
    return buf.getvalue()


def main() -> None:
    """Run the benchmark and print the summary; the last line is JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--reps", type=int, default=20_000, help="timed ticks (>= 1e4)")
    parser.add_argument("--points", type=int, default=1_000_000, help="vectorised points")
    parser.add_argument("--runs", type=int, default=7, help="vectorised runs (median)")
    parser.add_argument("--profile", action="store_true", help="always print the profile")
    args = parser.parse_args()

    median_us, p99_us, per_call = bench_tick(args.reps)
    rate, times_s, cpu_rate = bench_vector(args.points, args.runs)

    ok_tick = median_us <= TICK_TARGET_US
    ok_rate = rate >= THROUGHPUT_TARGET_POINTS_PER_S
    print(f"per tick (one point, {args.reps} reps after {WARMUP_REPS} warm-up):")
    print(f"  median {median_us:8.2f} us   p99 {p99_us:8.2f} us   target <= {TICK_TARGET_US} us")
    print(f"  -> {'OK' if ok_tick else 'MISSED'}")
    for name, us in per_call.items():
        print(f"  {name:<18} median {us:7.2f} us")
    print(f"vectorised over {args.points} points ({args.runs} runs):")
    runs = ", ".join(f"{t * 1e3:.0f}" for t in times_s)
    print(f"  run times [ms]: {runs}")
    print(
        f"  median {rate:.3g} points/s   target >= {THROUGHPUT_TARGET_POINTS_PER_S:.0e} "
        f"-> {'OK' if ok_rate else 'MISSED'}"
    )
    print(f"  by process CPU time: {cpu_rate:.3g} points/s (wall - CPU = time lost to other jobs)")
    if args.profile or not ok_rate:
        diag = vector_breakdown(args.points, args.runs)
        print("  breakdown (median of each call over all points):")
        for name in ("target_angles", "position_command", "velocity_command"):
            print(f"    {name:<18} {diag[name + '_ms']:8.1f} ms")
        print(
            f"  same tick fed in blocks of {BLOCK_POINTS} points: "
            f"{diag['blocked_points_per_s']:.3g} points/s (temporaries stay in cache)"
        )
    if args.profile or not ok_tick:
        print("profile of the single-point ticks (by own time):")
        print(profile_ticks(min(args.reps, 10_000)))
    print(
        json.dumps(
            {
                "tick_median_us": round(median_us, 3),
                "tick_p99_us": round(p99_us, 3),
                "vector_points_per_s": round(rate),
            }
        )
    )


if __name__ == "__main__":
    main()
