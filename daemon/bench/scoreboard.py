"""The tracking scoreboard on the simulated rig (``foveate bench``).

Scenarios × controllers, each run through the full production path — the daemon's loop,
the Dynamixel head driver and ``dynamixel-sdk``, the emulator on a pty, rendered frames,
the real detector — in deterministic simulated time (``--seed``), faster than real time
where the machine allows. Metrics come from the simulation's ground truth: the distance of
the target from the desired image point on every frame while the target is visible.

Output: a table on stdout, ``--json FILE`` in the ``foveate.bench/1`` shape, and
``--report DIR`` (Markdown with PNG plots).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from foveate.control.kinematics import RigKind
from foveate.daemon.config import schema as config_mod
from foveate.daemon.config.schema import Config
from foveate.daemon.core.behaviour import State
from foveate.daemon.core.controllers import ControllerKind
from foveate.daemon.io.reporter import image_error_px

log = logging.getLogger(__name__)

CONTROLLERS = tuple(k.value for k in ControllerKind)
ON_TARGET_PX = 5.0


@dataclass(frozen=True)
class Scenario:
    """A named simulated situation: config overrides, a duration, and sub-runs."""

    name: str
    duration_s: float
    sections: dict[str, dict[str, Any]]
    rig: RigKind = RigKind.PAN_TILT
    base: str | None = None  # a config file under config/ instead of the default
    variants: tuple[dict[str, dict[str, Any]], ...] = ({},)


def _saccade_variants() -> tuple[dict[str, dict[str, Any]], ...]:
    out: list[dict[str, dict[str, Any]]] = []
    for tilt in (23.0, 0.0, -23.0):
        for dp in (-60.0, -30.0, 30.0, 60.0):
            for dt in (-60.0, 0.0, 60.0):
                out.append(
                    {
                        "axes_home": {"tilt": tilt},
                        "sim": {
                            "trajectory": "saccade_targets",
                            "trajectory_params": {
                                "times_s": [0.3],
                                "angles_deg": [[dp, tilt + dt]],
                                "distance_m": 3.0,
                            },
                        },
                    }
                )
    return tuple(out)


WIDE = {"width_px": 1024, "height_px": 1024, "focal_px": 225.0, "disc_radius_m": 0.08}

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("saccade-grid", 1.3, {"camera": WIDE}, variants=_saccade_variants()),
        Scenario(
            "sine-pan",
            6.0,
            {
                "sim": {
                    "trajectory": "sinusoid",
                    "trajectory_params": {"pan_amplitude_deg": 25.0, "frequency_hz": 0.25},
                }
            },
        ),
        Scenario(
            "figure-eight", 6.0, {"sim": {"trajectory": "figure_eight", "trajectory_params": {}}}
        ),
        Scenario(
            "fast-crossing",
            2.5,
            {
                "camera": WIDE,
                "axes_home": {"pan": -50.0, "tilt": 35.0},
                "sim": {
                    "trajectory": "fast_crossing",
                    "trajectory_params": {
                        "rate_deg_s": 60.0,
                        "tilt_deg": 35.0,
                        "start_pan_deg": -50.0,
                        "end_pan_deg": 50.0,
                        "t_start_s": 0.3,
                        "visible_outside": True,
                    },
                },
            },
        ),
        Scenario(
            "high-tilt",
            6.0,
            {
                "axes_home": {"tilt": 55.0},
                "sim": {
                    "trajectory": "sinusoid",
                    "trajectory_params": {
                        "pan_amplitude_deg": 30.0,
                        "frequency_hz": 0.25,
                        "tilt_deg": 55.0,
                    },
                },
            },
        ),
        Scenario(
            "occlusion",
            4.0,
            {
                "sim": {
                    "trajectory": "occlusion",
                    "trajectory_params": {
                        "inner": {
                            "kind": "sinusoid",
                            "pan_amplitude_deg": 15.0,
                            "frequency_hz": 0.25,
                        },
                        "hidden_s": [[2.0, 2.5]],
                    },
                }
            },
        ),
        Scenario(
            "noisy-detector",
            5.0,
            {
                "camera": {"noise_sigma": 6.0},
                "sim": {"trajectory": "figure_eight", "trajectory_params": {}},
            },
        ),
        Scenario(
            "camera-30fps",
            5.0,
            {
                "camera": {"fps": 30.0, "latency_s": 0.02},
                "sim": {"trajectory": "figure_eight", "trajectory_params": {}},
            },
        ),
        Scenario(
            "camera-120fps",
            5.0,
            {
                "camera": {"fps": 120.0, "exposure_s": 0.002, "latency_s": 0.006},
                "sim": {"trajectory": "figure_eight", "trajectory_params": {}},
            },
        ),
        Scenario("omni-rotation", 5.0, {}, rig=RigKind.OMNI, base="sim-omni.toml"),
    )
}


#: The pan-tilt pursuit scenarios (the ones the tracking goals are judged on).
PURSUIT_SCENARIOS = (
    "sine-pan",
    "figure-eight",
    "fast-crossing",
    "high-tilt",
    "occlusion",
    "noisy-detector",
    "camera-30fps",
    "camera-120fps",
)


#: Keys the bench sets for every run, whatever a ``--config`` file says.
BENCH_KEYS = {"tracking": {"controller"}, "sim": {"realtime", "seed"}}


def file_keys(path: Path) -> dict[str, Any]:
    """The keys a config file sets (its parsed TOML), to let them win over a scenario's."""
    import tomllib

    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise config_mod.ConfigError(str(path), f"cannot read the config file: {exc}") from exc


def _config(
    scen: Scenario,
    variant: dict[str, Any],
    controller: str,
    seed: int,
    rig_file: Path | None = None,
) -> Config:
    """The config of one run: the scenario's overrides on its base (or on ``rig_file``,
    whose own keys win over the scenario's, except :data:`BENCH_KEYS`)."""
    root = Path(__file__).resolve().parents[2] / "config"  # the repository's config/
    if rig_file is not None:
        cfg = config_mod.load(rig_file)
        fixed = file_keys(rig_file)
    else:
        cfg = config_mod.load(root / scen.base) if scen.base else config_mod.load_default()
        fixed = {}
    merged: dict[str, dict[str, Any]] = {k: dict(v) for k, v in scen.sections.items()}
    for k, v in variant.items():
        merged.setdefault(k, {}).update(v)
    for name, values in merged.items():
        own = fixed.get(name, {})
        if isinstance(own, dict):
            for k in [k for k in values if k in own and k not in BENCH_KEYS.get(name, set())]:
                del values[k]
    home = merged.pop("axes_home", None)
    merged.setdefault("sim", {}).update({"realtime": False, "seed": seed})
    merged.setdefault("tracking", {})["controller"] = controller
    merged.setdefault("loop", {}).setdefault("command_lead_s", 0.0)
    # Reply timeouts are real time while the physics is simulated: be generous, so that a
    # busy machine does not turn into lost replies.
    merged.setdefault("bus", {}).setdefault("latency_ms", 50.0)
    for name, values in merged.items():
        cfg = dataclasses.replace(cfg, **{name: dataclasses.replace(getattr(cfg, name), **values)})
    if home:
        own_axes = fixed.get("axes", [])
        axes = []
        for i, a in enumerate(cfg.axes):
            own = own_axes[i] if i < len(own_axes) and isinstance(own_axes[i], dict) else {}
            scen_axis = {
                "home_deg": home.get(a.name, a.home_deg),
                "min_deg": -89.0 if a.name == "tilt" else a.min_deg,
                "max_deg": 89.0 if a.name == "tilt" else a.max_deg,
            }
            axes.append(
                dataclasses.replace(a, **{k: v for k, v in scen_axis.items() if k not in own})
            )
        cfg = dataclasses.replace(cfg, axes=tuple(axes))
    return cfg


@dataclass
class RunResult:
    errors_px: list[float] = field(default_factory=list)
    times_s: list[float] = field(default_factory=list)
    traj_px: list[tuple[float, float]] = field(default_factory=list)
    saccade_residual_px: float | None = None
    settle_ms: float | None = None
    lost_events: int = 0
    bus_errors: int = 0


#: How long the bench waits (real time) for the emulator to take in what the driver wrote.
SETTLE_TIMEOUT_S = 2.0


def settle_writes(rig: Any) -> None:
    """Make a simulated run reproducible: simulated time moves on only once the emulator
    has taken in every byte the driver wrote.

    A command is a sync write, which has no reply: the loop does not wait for it, and the
    emulator's transport thread would otherwise apply it before or after the loop advanced
    the simulated clock, as the threads happen to be scheduled (on a loaded machine the
    scores then vary by a few per cent from run to run).
    """
    sim, port, clock = rig.sim, rig.head.port, rig.clock
    written, fed = [0], [0]
    bus_feed, port_write, clock_sleep = sim.bus.feed, port.writePort, clock.sleep_until

    def feed(data: bytes) -> Any:
        try:
            return bus_feed(data)
        finally:
            fed[0] += len(data)

    def write_port(packet: Any) -> Any:
        n = port_write(packet)
        written[0] += len(packet)
        return n

    def sleep_until(t_s: float) -> None:
        deadline = time.monotonic() + SETTLE_TIMEOUT_S
        while fed[0] < written[0] and time.monotonic() < deadline:
            time.sleep(0.0)
        clock_sleep(t_s)

    sim.bus.feed, port.writePort, clock.sleep_until = feed, write_port, sleep_until


def run_once(cfg: Config, duration_s: float, record_path: Path | None = None) -> RunResult:
    """One simulated run; metrics from the ground truth. ``record_path``: record it (MCAP)."""
    from foveate.daemon.app.rig import build
    from foveate.daemon.app.service import config_dict
    from foveate.daemon.core.loop_state import snapshot
    from foveate.daemon.io.recorder import Recorder, recorder_options

    rig = build(cfg)
    sim = rig.sim
    assert sim is not None, "the bench runs simulated rigs only"
    settle_writes(rig)
    out = RunResult()
    kind = cfg.rig.kind
    state = {"saccade_start": None, "after_saccade": None}
    home = rig.loop.s.home_rad
    if np.any(home):
        rig.head.command_position(home)
        t_end = rig.clock.now_s() + 0.6
        while rig.clock.now_s() < t_end:
            rig.clock.sleep_until(rig.clock.now_s() + 0.005)
            rig.head.read_state()
            sim.true_pose.record(rig.clock.now_s())
    t0 = rig.clock.now_s()
    sim.camera.world_t0_s = t0  # the scenario starts when the loop does (after homing)
    last_frame = [None]

    def on_tick(rec: Any) -> None:
        if rec.frame_t_s is None or rec.frame_t_s == last_frame[0]:
            return
        last_frame[0] = rec.frame_t_s
        tr = sim.camera.truth(rec.frame_t_s)
        if not tr.visible or tr.target_px is None:
            return
        e = image_error_px(kind, tr.target_px, rig.desired_px)
        out.errors_px.append(e)
        out.times_s.append(rec.t_s - t0)
        out.traj_px.append((float(tr.target_px[0]), float(tr.target_px[1])))
        if state["after_saccade"] is not None and out.saccade_residual_px is None:
            out.saccade_residual_px = e
            out.settle_ms = 1000.0 * (state["after_saccade"] - state["saccade_start"])

    def on_event(ev: Any) -> None:
        if ev.new is State.SACCADE and state["saccade_start"] is None:
            state["saccade_start"] = ev.t_s
        if ev.old is State.SACCADE and state["after_saccade"] is None:
            state["after_saccade"] = ev.t_s
        if ev.new is State.LOST:
            out.lost_events += 1

    recorder = None
    if record_path is not None:
        r = cfg.record
        recorder = Recorder(
            record_path,
            snapshot_fn=lambda: snapshot(rig.loop),
            config_fn=lambda: config_dict(cfg),
            block=True,  # simulated time: record everything
            **recorder_options(
                dataclasses.replace(r, rotate_mb=0.0, rotate_s=0.0, min_free_mb=0.0)
            ),
        )
        rig.perception.frame_hooks.append(recorder.frame)

    def on_tick_recorded(rec: Any) -> None:
        on_tick(rec)
        if recorder is not None:
            pose = None if rec.frame is None else rig.loop.history.at(rec.frame.t_capture_s)
            recorder.tick(rec, pose)

    rig.loop.on_tick = on_tick_recorded
    rig.behaviour.on_event = on_event
    try:
        if recorder is not None:
            recorder.start(rig.clock.now_s())
        rig.loop.run(lambda: False, duration_s=duration_s)
        out.bus_errors = int(sum(rig.head.errors.values()))
    finally:
        if recorder is not None:
            recorder.stop()
        rig.close()
    return out


def score(
    scen: Scenario,
    controller: str,
    seed: int,
    *,
    record_dir: Path | None = None,
    rig_file: Path | None = None,
) -> tuple[dict[str, Any], list[RunResult]]:
    """One scenario × controller (on ``rig_file``'s rig when given): the run's metrics;
    ``record_dir``: record each sub-run there as MCAP."""

    def path(i: int) -> Path | None:
        if record_dir is None:
            return None
        return record_dir / f"{scen.name}-{controller}-{i:02d}.mcap"

    results = [
        run_once(_config(scen, v, controller, seed, rig_file), scen.duration_s, path(i))
        for i, v in enumerate(scen.variants)
    ]
    errs = np.array([e for r in results for e in r.errors_px])
    residuals = [r.saccade_residual_px for r in results if r.saccade_residual_px is not None]
    settles = [r.settle_ms for r in results if r.settle_ms is not None]
    run = {
        "scenario": scen.name,
        "controller": controller,
        "rig": scen.rig,
        "seed": seed,
        "sim_duration_s": round(scen.duration_s * len(scen.variants), 3),
        "rms_px": _r(np.sqrt(np.mean(errs**2))) if errs.size else None,
        "p95_px": _r(np.percentile(errs, 95)) if errs.size else None,
        "max_px": _r(errs.max()) if errs.size else None,
        "on_target_pct": _r(100.0 * np.mean(errs <= ON_TARGET_PX)) if errs.size else None,
        "saccade_residual_px": _r(max(residuals)) if residuals else None,
        "settle_ms": _r(max(settles)) if settles else None,
        "lost_events": int(sum(r.lost_events for r in results)),
        "bus_errors": int(sum(r.bus_errors for r in results)),
    }
    return run, results


def _r(v: Any) -> float:
    return round(float(v), 3)


#: The columns of the scoreboard's table (a subset of each run's JSON keys).
TABLE_COLUMNS = (
    "scenario",
    "controller",
    "rms_px",
    "p95_px",
    "max_px",
    "on_target_pct",
    "saccade_residual_px",
    "settle_ms",
    "lost_events",
    "bus_errors",
)


def table(runs: Sequence[dict[str, Any]], cols: Sequence[str] = TABLE_COLUMNS) -> str:
    """A Markdown table of ``runs`` (dicts) in the columns ``cols``; ``—`` for None."""
    lines = [" | ".join(cols), " | ".join("---" for _ in cols)]
    for r in runs:
        lines.append(" | ".join("—" if r.get(c) is None else str(r.get(c)) for c in cols))
    return "\n".join("| " + line + " |" for line in lines)


def write_report(
    out: Path, doc: dict[str, Any], traces: dict[tuple[str, str], list[RunResult]]
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    lines = ["# foveate bench report", "", table(doc["runs"]), ""]
    try:
        from matplotlib.figure import Figure
    except ImportError:
        log.warning("matplotlib is missing (pip install foveate[plots]): no plots")
        Figure = None  # type: ignore[assignment,misc]  # noqa: N806
    scenarios = sorted({s for s, _ in traces})
    for s in scenarios:
        lines += [f"## {s}", ""]
        if Figure is None:
            continue
        fig = Figure(figsize=(11, 4), layout="constrained")
        ax1, ax2 = fig.subplots(1, 2)
        for (sc, ctrl), results in traces.items():
            if sc != s or not results:
                continue
            r = results[0]
            ax1.plot(r.times_s, r.errors_px, label=ctrl, lw=1)
            if r.traj_px:
                u, v = zip(*r.traj_px, strict=True)
                ax2.plot(u, v, label=ctrl, lw=1)
        ax1.set_xlabel("time (s)")
        ax1.set_ylabel("error (px)")
        ax1.set_yscale("symlog", linthresh=1.0)
        ax1.legend()
        ax2.set_xlabel("u (px)")
        ax2.set_ylabel("v (px)")
        ax2.invert_yaxis()
        ax2.set_title("target in the image")
        name = f"{s}.png"
        fig.savefig(out / name, dpi=90)
        lines += [f"![{s}]({name})", ""]
    (out / "report.md").write_text("\n".join(lines) + "\n")
