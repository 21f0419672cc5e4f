"""Tune the pursuit controllers (``exact``, ``decoupled``) on scenarios off the scoreboard.

The scoreboard (``foveate bench``) judges the controllers on its own scenarios; their
gains and the estimator's settings are chosen here, on other trajectories, seeds and camera
rates, so that the scoreboard is not fitted. Each run is the scoreboard's own run (full
production path, simulated time, the ground truth's image error on every visible frame),
see :func:`foveate.daemon.bench.scoreboard.run_once`.

Tuning scenarios (none of them is on the scoreboard): two seeded random walks, a
constant-velocity crossing at low tilt, a two-axis sinusoid at 40° tilt, a faster,
smaller figure eight at 45 fps, a random walk at 30 fps; each starts with the target at
the image centre, so that the score is the pursuit's (the saccade-grid scenario judges
acquisition).

Run: ``python benchmarks/tune_pursuit.py --controller exact --set tracking.pursuit_position_gain=32
--set estimator.accel_psd=10`` (``--set`` repeatable; several values separated by ``|``
give a grid). ``--jobs N`` runs N simulations in parallel (each is deterministic). Last
line: one JSON object with every grid point's mean rms and per-scenario rms.

Diagnostics (``DIAG`` in the environment, ``;``-separated, for finding where an error
comes from; not settings): ``truepose`` gives the loop the servos' true pose at each
frame's exposure instead of the encoder readings, ``truemeas`` feeds the filter the
target's true world angles, ``truerate`` / ``trueangle`` replace the estimate's rate /
angles by the truth (both: the oracle), with ``after2`` only once two frames were used
(what any estimator could know: the acquisition's share of the error),
``lead:SECONDS`` predicts the estimate further ahead, ``ffsmooth:SECONDS`` low-passes the
feedforward rate across ticks, ``posefilter:GAIN`` swaps in a sub-tick pose filter of
that gain, ``stiction:MAX_RAD[,shortfall][,hold][,rest=R][,min=M]`` the stiction
compensation of pursuit (``loop.stiction_max_deg``) at that bound or a variant of it,
``ca:JERK_PSD`` and ``imm:ACCEL_PSD,JERK_PSD[,SWITCH_TIME_S]`` another motion model.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from foveate.daemon.bench.scoreboard import (
    PURSUIT_SCENARIOS,
    SCENARIOS,
    Scenario,
    _config,
    run_once,
)

TUNING: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "walk-11",
            5.0,
            {
                "sim": {
                    "trajectory": "random_walk",
                    "trajectory_params": {"seed": 11, "speed_deg_s": 25.0},
                }
            },
        ),
        Scenario(
            "walk-12",
            5.0,
            {
                "sim": {
                    "trajectory": "random_walk",
                    "trajectory_params": {"seed": 12, "speed_deg_s": 25.0},
                }
            },
        ),
        Scenario(
            "crossing-low",
            4.0,
            {
                "axes_home": {"pan": -10.0, "tilt": 5.0},
                "sim": {
                    "trajectory": "constant_velocity",
                    "trajectory_params": {
                        "velocity_m_s": [0.4, 0.0, 0.0],
                        "pan_deg": -10.0,
                        "tilt_deg": 5.0,
                    },
                },
            },
        ),
        Scenario(
            "sine-2axis-tilt40",
            5.0,
            {
                "axes_home": {"tilt": 40.0},
                "sim": {
                    "trajectory": "sinusoid",
                    "trajectory_params": {
                        "pan_amplitude_deg": 20.0,
                        "tilt_amplitude_deg": 8.0,
                        "frequency_hz": 0.35,
                        "tilt_deg": 40.0,
                        "tilt_phase_deg": 180.0,
                    },
                },
            },
        ),
        Scenario(
            "eight-45fps",
            5.0,
            {
                "camera": {"fps": 45.0, "latency_s": 0.012},
                "sim": {
                    "trajectory": "figure_eight",
                    "trajectory_params": {
                        "pan_amplitude_deg": 15.0,
                        "tilt_amplitude_deg": 8.0,
                        "frequency_hz": 0.35,
                    },
                },
            },
        ),
        Scenario(
            "walk-13-30fps",
            5.0,
            {
                "camera": {"fps": 30.0, "latency_s": 0.02},
                "sim": {
                    "trajectory": "random_walk",
                    "trajectory_params": {"seed": 13, "speed_deg_s": 20.0},
                },
            },
        ),
    )
}


def parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _stiction(spec: str, n_axes: int, lead_s: float) -> Any:
    """``DIAG=stiction:MAX_RAD[,shortfall][,hold][,rest=R][,min=M]``: the loop's stiction
    compensation at that offset, or one of the variants measured against it:
    ``shortfall`` aims past by the shortfall seen (which holds the previous offset, so it
    grows while the axis stays stuck), at most ``MAX_RAD``; ``hold`` keeps the offset while
    the axis moves on in the command's direction (a Coulomb-friction feedforward)."""
    from foveate.daemon.core.stiction import StictionCompensation, StictionSettings

    items = spec.split(",")
    opts: dict[str, float] = {"max_rad": float(items[0]), "lead_s": lead_s}
    names = {"rest": "rest_rad_s", "min": "min_rad"}
    for item in items[1:]:
        k, _, val = item.partition("=")
        if k in names:
            opts[names[k]] = float(val)
    by_shortfall, hold = "shortfall" in items, "hold" in items

    class Variant(StictionCompensation):
        def __init__(self) -> None:
            super().__init__(n_axes, StictionSettings(**opts))
            self.off = [0.0] * n_axes

        def reset(self) -> None:
            super().reset()
            self.off = [0.0] * n_axes

        def _offset_rad(self, axis: int, shortfall_rad: float) -> float:
            off = min(self.s.max_rad, abs(shortfall_rad)) if by_shortfall else self.s.max_rad
            self.off[axis] = math.copysign(off, shortfall_rad)
            return off

        def adjust(self, q: Any, q_dot: Any, v: Any) -> Any:
            out = np.array(super().adjust(q, q_dot, v), dtype=float)
            if hold:
                for i, (w, vi) in enumerate(zip(q_dot.tolist(), v.tolist(), strict=True)):
                    if abs(w) < self.s.rest_rad_s:
                        continue
                    if self.off[i] != 0.0 and w * vi > 0.0 and self.off[i] * vi > 0.0:
                        out[i] = vi + self.off[i] / self.s.lead_s
                    else:
                        self.off[i] = 0.0
            return out

    return Variant()


def _diagnose() -> None:
    import os

    from foveate.daemon.app import rig as rig_mod

    diag = os.environ.get("DIAG", "")
    if not diag or getattr(rig_mod, "_diag", False):
        return
    orig = rig_mod.build

    def build(cfg, clock=None):  # type: ignore[no-untyped-def]
        r = orig(cfg, clock)
        sim = r.sim
        if "truepose" in diag:
            hat = r.loop.history.at

            def at(t, hat=hat):  # type: ignore[no-untyped-def]
                got = hat(t)
                return None if got is None else (sim.true_pose.at(t), got[1])

            r.loop.history.at = at
        if diag.startswith("ca:"):
            from foveate.control.estimators import ConstantAccelerationKalman

            kf = ConstantAccelerationKalman(float(diag[3:]), r.loop.kf.r)
            r.loop.kf = kf
        if diag.startswith("imm:"):
            from foveate.control.estimators import InteractingMultipleModelKalman

            qa, qj, *sw = diag[4:].split(",")
            r.loop.kf = InteractingMultipleModelKalman(
                float(qa), float(qj), r.loop.kf.r, *(float(v) for v in sw)
            )
        for part in diag.split(";"):
            if part.startswith("stiction:"):  # MAX_RAD[,shortfall][,hold][,rest=R][,min=M]
                r.loop.stiction = _stiction(part[9:], r.loop.kin.n_axes, cfg.bus.pursuit_lead_s)
            if part.startswith("posefilter:"):  # encoder positions fused with velocities
                from foveate.control.pose_filter import FilteredPoseHistory, QuantizedPoseFilter

                r.loop.history = FilteredPoseHistory(QuantizedPoseFilter(float(part[11:])))
            if part.startswith("lead:"):  # predict the estimate this much further ahead
                lead, pred = float(part[5:]), r.loop.kf.predict

                def predict(t, lead=lead, pred=pred):  # type: ignore[no-untyped-def]
                    return pred(t + lead)

                r.loop.kf.predict = predict
        if "truerate" in diag or "trueangle" in diag:  # one half of the estimate from the truth
            from foveate.control.estimators import Estimate

            est_fn = r.loop._estimate

            def estimate(t, est_fn=est_fn):  # type: ignore[no-untyped-def]
                e = est_fn(t)
                tr = sim.camera.truth(t)
                if e is None or not tr.visible:
                    return e
                if "after2" in diag and r.loop.stats.frames_used < 2:
                    return e  # the truth only once two frames could have told the rate
                om = tr.omega if "trueangle" in diag else e.omega
                omd = tr.omega_dot if "truerate" in diag else e.omega_dot
                return Estimate(e.t_s, np.asarray(om), np.asarray(omd), np.zeros((4, 4)))

            r.loop._estimate = estimate
        for part in diag.split(";"):
            if part.startswith("ffsmooth:"):  # the feedforward rate low-passed across ticks
                from foveate.control.estimators import Estimate

                tau, est_fn, st = float(part[9:]), r.loop._estimate, {}

                def smoothed(t, est_fn=est_fn, tau=tau, st=st):  # type: ignore[no-untyped-def]
                    e = est_fn(t)
                    if e is None:
                        st.clear()
                        return e
                    prev = st.get("v")
                    if prev is None:
                        v = e.omega_dot
                    else:
                        b = 1.0 - math.exp(-(t - st["t"]) / tau)
                        v = prev + b * (e.omega_dot - prev)
                    st["v"], st["t"] = v, t
                    return Estimate(e.t_s, e.omega, v, blocks=e._blocks)

                r.loop._estimate = smoothed
        if "truemeas" in diag:
            upd = r.loop.kf.update

            def update(omega, t, sigma=None, upd=upd):  # type: ignore[no-untyped-def]
                return upd(sim.camera.truth(t).omega, t, sigma)

            r.loop.kf.update = update
        return r

    rig_mod.build = build
    rig_mod._diag = True


def one(job: tuple[str, bool, str, dict[str, dict[str, Any]], int, str]) -> float:
    """rms (px) of one scenario × controller with the section overrides ``sets`` (metric
    ``residual``: the largest saccade residual over the scenario's sub-runs, as the
    scoreboard reports it)."""
    name, on_board, controller, sets, seed, metric = job
    _diagnose()
    scen = SCENARIOS[name] if on_board else TUNING[name]
    errs: list[float] = []
    residuals: list[float] = []
    for variant in scen.variants:
        cfg = _config(scen, variant, controller, seed)
        for section, values in sets.items():
            if section == "axes":
                axes = tuple(dataclasses.replace(a, **values) for a in cfg.axes)
                cfg = dataclasses.replace(cfg, axes=axes)
            else:
                sec = dataclasses.replace(getattr(cfg, section), **values)
                cfg = dataclasses.replace(cfg, **{section: sec})
        # reply timeouts are real time: generous on a loaded machine (outside the key's
        # range: it allows for a USB adapter, here for a starved emulator thread); a run that lost a
        # reply anyway is run again (the simulated runs are deterministic otherwise)
        cfg = dataclasses.replace(cfg, bus=dataclasses.replace(cfg.bus, latency_ms=500.0))
        res = None
        failure: Exception | None = None
        for _ in range(4):
            try:
                res = run_once(cfg, scen.duration_s)
            except Exception as exc:  # noqa: BLE001 - a lost reply at set-up: again
                failure = exc
                continue
            if not res.bus_errors:
                break
        else:
            if res is not None:
                print(f"warning: {name} × {controller}: bus errors each time", file=sys.stderr)
        if res is None:
            print(f"warning: {name} × {controller}: no attempt ran: {failure}", file=sys.stderr)
            return math.inf
        if res.lost_events and not on_board:
            return math.inf
        errs += res.errors_px
        if res.saccade_residual_px is not None:
            residuals.append(res.saccade_residual_px)
    if metric == "residual":
        return max(residuals) if residuals else math.inf
    return float(np.sqrt(np.mean(np.square(errs)))) if errs else math.inf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", action="append", default=None)
    ap.add_argument("--set", action="append", default=[], help="section.key=v1|v2|...")
    ap.add_argument("--scoreboard", action="store_true", help="the judged scenarios instead")
    ap.add_argument("--scenario", action="append", default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--metric",
        choices=("rms", "residual"),
        default="rms",
        help="rms image error, or the largest saccade residual (saccade-grid)",
    )
    args = ap.parse_args()
    controllers = args.controller or ["exact"]
    names = args.scenario or (list(PURSUIT_SCENARIOS) if args.scoreboard else list(TUNING))
    axes: list[tuple[str, str, list[Any]]] = []
    for s in args.set:
        key, _, vals = s.partition("=")
        section, _, k = key.partition(".")
        axes.append((section, k, [parse_value(v) for v in vals.split("|")]))
    grid = list(itertools.product(*[a[2] for a in axes])) or [()]
    jobs = []
    for point in grid:
        sets: dict[str, dict[str, Any]] = {}
        for (section, k, _), v in zip(axes, point, strict=True):
            sets.setdefault(section, {})[k] = v
        for c in controllers:
            for n in names:
                jobs.append((n, args.scoreboard, c, sets, args.seed, args.metric))
    with ProcessPoolExecutor(args.jobs) as pool:
        futures = [pool.submit(one, j) for j in jobs]
        for job, fut in zip(jobs, futures, strict=True):
            fut.add_done_callback(
                lambda f, job=job: print(
                    f"  {job[2]} {job[0]} {job[3]}: {f.result():.3f}", file=sys.stderr, flush=True
                )
            )
        rms = [f.result() for f in futures]
    out = []
    i = 0
    for point in grid:
        label = ", ".join(f"{a[0]}.{a[1]}={v}" for a, v in zip(axes, point, strict=True))
        for c in controllers:
            per = dict(zip(names, rms[i : i + len(names)], strict=True))
            i += len(names)
            mean = float(np.mean(list(per.values())))
            cells = " ".join(f"{n}={v:.3f}" for n, v in per.items())
            print(f"{c:10s} {label:50s} mean={mean:.3f}  {cells}", flush=True)
            out.append(
                {
                    "controller": c,
                    "point": label,
                    "mean_rms_px": round(mean, 3),
                    **{n: round(v, 3) for n, v in per.items()},
                }
            )
    print(f"{len(out)} grid points", file=sys.stderr)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
