"""Regenerate ``docs/benchmarks.md`` and the README's figures table from fresh runs.

Run: ``python benchmarks/report.py`` (all parts: an hour or more on 2 cores). Each part is one
benchmark (:data:`PARTS`): ``control``, ``plant``, ``camera`` (the plant's simulated camera),
``drivers``, ``bench`` (``foveate bench``: the scoreboard, ``--realtime`` and ``--faults``),
``calibration``, ``tick``,
``plant_fidelity``, ``status``, ``record``, ``dashboard``, ``dashboard_elsewhere`` and
``dashboard_load`` (its variants ``--remote-pages`` and ``--synthetic-load``), ``slice``; each
script's last line is one JSON object. ``--only NAME[,NAME]`` runs those parts alone;
``--from FILE`` starts from the JSON line an earlier run printed, so ``--from OLD --only
tick`` re-measures one part and keeps the others (``--from FILE`` alone re-renders, no new
measurement). A part never measured is shown as "—". The report rewrites
``docs/benchmarks.md`` and the table between ``<!-- figures:start -->`` and
``<!-- figures:end -->`` in ``README.md``, naming the machine it ran on (``--no-write``:
neither). Last line: one JSON object with every part.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from foveate.daemon.bench.realtime import TABLE_COLUMNS
from foveate.daemon.bench.scoreboard import PURSUIT_SCENARIOS, table

ROOT = Path(__file__).resolve().parents[1]
DASH = "—"
#: The real-time table: the bench's own columns, then the ones a newer bench adds.
REALTIME_COLUMNS = (
    *TABLE_COLUMNS,
    *(c for c in ("detections_per_s", "latency_arrival_p99_ms") if c not in TABLE_COLUMNS),
)
Doc = dict[str, Any]
#: ``dashboard_load``'s size, per cent of a core: the three tabs' browser as measured.
SYNTHETIC_LOAD_PCT = 21


def _script(name: str, *args: str) -> Doc:
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / name), *args],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    figures: Doc = json.loads(out.strip().splitlines()[-1])
    return figures


def _bench() -> Doc:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.json"
        foveate = [sys.executable, "-m", "foveate.daemon", "bench", "--json", str(path)]
        subprocess.run(foveate, check=True, capture_output=True)
        runs = json.loads(path.read_text())["runs"]
        subprocess.run([*foveate, "--realtime", "--faults-only"], check=True, capture_output=True)
        doc: Doc = json.loads(path.read_text())
    doc["runs"] = runs
    return doc


def _runner(script: str) -> Callable[[], Doc]:
    return lambda: _script(script)


#: Every part of the report, in the order of its sections: how to measure it.
PARTS: dict[str, Callable[[], Doc]] = {
    "control": _runner("bench_control.py"),
    "plant": _runner("bench_plant.py"),
    "camera": _runner("bench_sim_camera.py"),
    "drivers": _runner("bench_drivers.py"),
    "bench": _bench,
    "calibration": _runner("bench_calibration.py"),
    "tick": _runner("bench_tick.py"),
    "plant_fidelity": _runner("bench_plant_fidelity.py"),
    "status": _runner("bench_status.py"),
    "record": _runner("bench_record.py"),
    "dashboard": _runner("bench_dashboard.py"),
    # What the dashboard's ratio is made of: its pages rendering elsewhere, and a load of the
    # browser's size (19-23 % of a core) that is nobody's dashboard.
    "dashboard_elsewhere": lambda: _script("bench_dashboard.py", "--remote-pages"),
    "dashboard_load": lambda: _script(
        "bench_dashboard.py", "--synthetic-load", str(SYNTHETIC_LOAD_PCT)
    ),
    "slice": _runner("bench_slice.py"),
}


def parts_arg(text: str) -> list[str]:
    """``--only``'s value: known part names, comma-separated."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in PARTS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"--only {text!r}: unknown part {', '.join(unknown) or '(none given)'}; "
            f"the parts are {', '.join(PARTS)}"
        )
    return names


def load_saved(path: Path) -> Doc:
    """The parts of a report's JSON line (its last line)."""
    saved: Doc = json.loads(path.read_text().strip().splitlines()[-1])
    return {k: v for k, v in saved.items() if k in PARTS}


# -- formatting --------------------------------------------------------------------------


def get(d: Doc | None, *path: str) -> Any:
    """``d[path[0]][path[1]]…``, or None where any step is missing."""
    v: Any = d
    for k in path:
        if not isinstance(v, dict) or v.get(k) is None:
            return None
        v = v[k]
    return v


def fmt(v: Any, unit: str = "", what: str = "") -> str:
    """A measured value as shown: ``—`` when absent, large numbers to 3 digits, with its
    unit and ``what`` it is (``"median"``: only when there is a value)."""
    if v is None:
        return DASH
    if what:
        return f"{fmt(v, unit)} {what}"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        s = str(v) if abs(v) < 1e5 else f"{v:.3g}"
    elif isinstance(v, (list, tuple)):
        s = " / ".join(fmt(x) for x in v)
    elif isinstance(v, dict):
        s = ", ".join(f"{k} {fmt(x)}" for k, x in v.items())
    else:
        s = str(v)
    return s + unit if unit == "°" else f"{s} {unit}".rstrip()


def _row(*cells: str) -> str:
    return "| " + " | ".join(cells) + " |"


@dataclass(frozen=True)
class Goal:
    """One goal as its issue states it, the figure that judges it and whether it is met."""

    text: str
    measured: str
    met: bool | None  # None: not measured

    def line(self) -> str:
        verdict = {True: "met", False: "**missed**", None: "not measured"}[self.met]
        return _row(self.text, self.measured, verdict)


def _le(v: Any, limit: float) -> bool | None:
    return None if v is None else bool(v <= limit)


def _ge(v: Any, limit: float) -> bool | None:
    return None if v is None else bool(v >= limit)


def _all(*flags: bool | None) -> bool | None:
    if any(f is None for f in flags):
        return None
    return all(flags)


# -- the sections -------------------------------------------------------------------------


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    return (
        f"{os.cpu_count()} cores ({cpu}, {platform.machine()}), Python "
        f"{platform.python_version()}, load average {load} at the end"
    )


def _control(c: Doc | None) -> list[str]:
    return [
        "## Control laws (`bench_control.py`)",
        "",
        "| figure | measured | target |",
        "|---|---|---|",
        _row(
            "one tick (target angles + position + velocity command, one point)",
            f"{fmt(get(c, 'tick_median_us'), 'µs', 'median')}, "
            f"{fmt(get(c, 'tick_p99_us'), 'µs', 'p99')}",
            "≤ 30 µs median",
        ),
        _row(
            "vectorised over 10⁶ points",
            f"{fmt(get(c, 'vector_points_per_s'), 'points/s')}",
            "≥ 5·10⁶ points/s",
        ),
    ]


def _camera(m: Doc | None) -> list[str]:
    disc, marker = get(m, "disc"), get(m, "marker")
    paced = "paced at the camera's rate" if get(m, "paced") else "back to back"
    return [
        "",
        f"The plant's simulated camera (`bench_sim_camera.py`, 640×480, CPU per frame, {paced}):",
        "",
        "| figure | measured |",
        "|---|---|",
        _row(
            "render, disc",
            f"{fmt(get(disc, 'render_cpu_median_us'), 'µs', 'median')}, "
            f"{fmt(get(disc, 'render_cpu_p99_us'), 'µs')} p99",
        ),
        _row("render, marker", fmt(get(marker, "render_cpu_median_us"), "µs", "median")),
        _row(
            "render, disc, back to back",
            fmt(get(m, "disc_back_to_back", "render_cpu_median_us"), "µs", "median"),
        ),
        _row("publish to a subscriber", fmt(get(disc, "publish_cpu_median_us"), "µs", "median")),
        _row(
            "disc coverage by runs of samples / by testing every sample",
            fmt(get(m, "coverage_ratio"), "×"),
        ),
    ]


def _plant(p: Doc | None) -> list[str]:
    return [
        "## Mock plant (`bench_plant.py`, emulator in its own process)",
        "",
        "| figure | measured | target |",
        "|---|---|---|",
        _row(
            "2-servo cycle, wire model off",
            f"{fmt(get(p, 'cycle_median_us'), 'µs', 'median')}, {fmt(get(p, 'cycle_p99_us'), 'µs')}"
            " p99",
            "≤ 1 ms median",
        ),
        _row("emulator CPU per 2-servo cycle", fmt(get(p, "cpu_us_per_cycle"), "µs"), "≤ 150 µs"),
        _row(
            "cycle at 1 Mbps / wire-time limit",
            f"{fmt(get(p, 'wire_1M_cycle_us'))} / {fmt(get(p, 'wire_1M_limit_us'), 'µs')}",
            "≤ 1.25 × the limit",
        ),
        _row(
            "cycle at 4 Mbps / wire-time limit",
            f"{fmt(get(p, 'wire_4M_cycle_us'))} / {fmt(get(p, 'wire_4M_limit_us'), 'µs')}",
            "",
        ),
    ]


def _drivers(d: Doc | None) -> list[str]:
    return [
        "## Head and detectors (`bench_drivers.py`)",
        "",
        "| figure | measured |",
        "|---|---|",
        _row("head cycles/s, wire model off", fmt(get(d, "cycles_per_s_nowire"))),
        _row(
            "at 1 Mbps / limit",
            f"{fmt(get(d, 'cycles_per_s_1M'))} / {fmt(get(d, 'limit_per_s_1M'))}",
        ),
        _row(
            "at 4 Mbps / limit",
            f"{fmt(get(d, 'cycles_per_s_4M'))} / {fmt(get(d, 'limit_per_s_4M'))}",
        ),
        _row(
            "CPU of the head's thread at the 1 Mbps rate",
            fmt(get(d, "cpu_pct_per_cycle_rate"), "%"),
        ),
        _row(
            "colour blob at 640×480",
            f"{fmt(get(d, 'blob_median_ms'), 'ms', 'median')}, centroid error "
            f"{fmt(get(d, 'blob_centroid_err_px'), 'px')} (target ≤ 2 ms)",
        ),
        _row("ArUco at 640×480", f"{fmt(get(d, 'aruco_median_ms'), 'ms', 'median')}"),
    ]


def _bench_sections(b: Doc | None) -> list[str]:
    lines = [
        "## Tracking scoreboard (`foveate bench`)",
        "",
        "Every scenario × controller through the full production path in simulated time,",
        "seed 1; errors are the true distance of the target from the desired point on every",
        "frame while it is visible, acquisition included.",
        "",
        table(get(b, "runs") or []) if get(b, "runs") else "Not measured.",
        "",
        "## The loop on the real clock (`foveate bench --realtime`)",
        "",
        table(get(b, "realtime"), REALTIME_COLUMNS) if get(b, "realtime") else "Not measured.",
        "",
        "## Fault injection (`foveate bench --faults`)",
        "",
    ]
    faults = get(b, "faults") or []
    if faults:
        lines += ["| case | passed | figures |", "|---|---|---|"]
    else:
        lines.append("Not measured.")
    for f in faults:
        figures = ", ".join(f"{k} {fmt(v)}" for k, v in f.items() if k not in ("name", "passed"))
        lines.append(_row(f"`{f['name']}`", "yes" if f["passed"] else "**no**", figures))
    if get(b, "soak"):
        lines += ["", *soak_lines(b["soak"])]  # type: ignore[index]
    return lines


def _calibration(k: Doc | None) -> list[str]:
    def pair(med: str, mx: str) -> str:
        return f"{fmt(get(k, med), 'px', 'median')}, {fmt(get(k, mx), 'px', 'max')}"

    return [
        "## Rig bring-up on the imperfect simulated rig (`bench_calibration.py`)",
        "",
        "`foveate calibrate camera` and `calibrate head` on `config/sim-imperfect.toml` (pixel",
        "noise on), errors against the simulator's truth; saccade residuals on the scoreboard's",
        "saccade grid (exact controller), measured on the simulated camera's true pose.",
        "",
        "| figure | measured | target |",
        "|---|---|---|",
        _row("focal length error (worst axis)", fmt(get(k, "focal_err_pct"), "%"), "≤ 0.5 %"),
        _row("principal point error (worst axis)", fmt(get(k, "pp_err_px"), "px"), "≤ 2 px"),
        _row("camera reprojection RMS", fmt(get(k, "reproj_rms_px"), "px"), "≤ 0.5 px"),
        _row(
            "tilt offset error (tilt zero + camera pitch)",
            fmt(get(k, "tilt_offset_err_deg"), "°"),
            "≤ 0.05°",
        ),
        _row(
            "camera roll / yaw error",
            f"{fmt(get(k, 'roll_err_deg'))} / {fmt(get(k, 'yaw_err_deg'), '°')}",
            "≤ 0.1° each",
        ),
        _row("camera offset error (worst axis)", fmt(get(k, "offset_err_mm"), "mm"), ""),
        _row(
            "saccade residual, uncalibrated",
            pair("saccade_residual_uncalibrated_px", "saccade_residual_uncalibrated_max_px"),
            "(reported)",
        ),
        _row(
            "saccade residual, calibrated, range known",
            pair("saccade_residual_calibrated_px", "saccade_residual_calibrated_max_px"),
            "≤ 1 px median, ≤ 2 px max",
        ),
        _row(
            "saccade residual, calibrated, no range (parallax left)",
            pair(
                "saccade_residual_calibrated_no_range_px",
                "saccade_residual_calibrated_no_range_max_px",
            ),
            "(reported)",
        ),
        _row(
            "saccade residual, calibrated, range from the target's size",
            pair(
                "saccade_residual_calibrated_size_range_px",
                "saccade_residual_calibrated_size_range_max_px",
            ),
            "(reported)",
        ),
    ]


def _runs_of_each(t: Doc | None) -> str:
    runs = get(t, "runs")
    return str(len(runs) // 2) if isinstance(runs, list) and runs else DASH


def _tick(t: Doc | None) -> list[str]:
    stages = get(t, "stage_cpu_median_us")
    return [
        "## The loop thread's CPU per tick (`bench_tick.py`)",
        "",
        "The daemon on the real clock at 200 Hz against `foveate sim` in its own process (wire",
        "model off); CPU time of the loop thread (`time.thread_time`) per tick and by stage.",
        "The tick's figure comes from runs with only its own two clock reads; the stages from",
        "runs with each stage wrapped (two more reads each), whose ticks cost more by the",
        "meters' own work, which falls in `control` (the tick less the other stages). Medians",
        f"over {_runs_of_each(t)} runs of each kind, interleaved.",
        "",
        "| figure | measured | target |",
        "|---|---|---|",
        _row(
            "tick CPU",
            f"{fmt(get(t, 'tick_cpu_median_us'), 'µs', 'median')}, "
            f"{fmt(get(t, 'tick_cpu_p99_us'), 'µs', 'p99')}",
            "≤ 250 µs median",
        ),
        _row("by stage (median, µs)", fmt(stages) if stages else DASH, ""),
        _row(
            "tick CPU with the stages metered",
            f"{fmt(get(t, 'tick_cpu_with_stage_meters_median_us'), 'µs', 'median')} "
            f"(the meters: {fmt(get(t, 'stage_meters_us'), 'µs')})",
            "",
        ),
        _row("whole process's CPU per tick", fmt(get(t, "process_cpu_per_tick_us"), "µs"), ""),
        _row("bus backend", fmt(get(t, "backend")), ""),
    ]


def _fidelity(f: Doc | None) -> list[str]:
    return [
        "## Fidelity of the physical plant (`bench_plant_fidelity.py`)",
        "",
        "BAM's sixteen XL330 recordings replayed through `foveate sim-bus` in real time; mean",
        "absolute error between the emulated and the recorded positions.",
        "",
        "| figure | measured | target |",
        "|---|---|---|",
        _row(
            "MAE averaged over all sixteen logs", fmt(get(f, "mae_rad_mean"), "rad"), "≤ 0.10 rad"
        ),
        _row(
            "MAE averaged over the eight untuned logs",
            fmt(get(f, "mae_rad_mean_untuned"), "rad"),
            "≤ 0.10 rad",
        ),
        _row("MAE on the worst log", fmt(get(f, "mae_rad_max"), "rad"), "≤ 0.2 rad"),
        _row("an ideal follower's MAE", fmt(get(f, "ideal_follower_mae_rad_mean"), "rad"), ""),
    ]


def _status(s: Doc | None) -> list[str]:
    lines = [
        "## The status stream's cost (`bench_status.py`)",
        "",
        "Lateness p99 with 100 subscribers and a stalled one over the unloaded run, median over",
        "interleaved pairs, for each way of publishing.",
        "",
        "| approach | lateness p99 ratio | loop thread CPU ratio | p99 alone / loaded, µs |",
        "|---|---|---|---|",
    ]
    approaches = [k for k, v in (s or {}).items() if isinstance(v, dict)]
    for name in approaches or ["publisher_thread"]:
        lines.append(
            _row(
                f"`{name}`",
                fmt(get(s, name, "ratio_median")),
                fmt(get(s, name, "loop_thread_cpu_ratio_median")),
                f"{fmt(get(s, name, 'lateness_p99_us_alone_median'))} / "
                f"{fmt(get(s, name, 'lateness_p99_us_loaded_median'))}",
            )
        )
    return lines


def _record(r: Doc | None) -> list[str]:
    return [
        "## Recording (`bench_record.py`)",
        "",
        "| figure | measured | target |",
        "|---|---|---|",
        _row(
            "daemon CPU without / with recording (200 Hz, frames at 15 fps)",
            f"{fmt(get(r, 'cpu_pct_without'))} / {fmt(get(r, 'cpu_pct_with'), '%')} "
            f"(added {fmt(get(r, 'cpu_pp_added_median'), 'points')})",
            "≤ 5 points added",
        ),
        _row(
            "lateness p99 without / with",
            f"{fmt(get(r, 'lateness_p99_us_without'))} / "
            f"{fmt(get(r, 'lateness_p99_us_with'), 'µs')}"
            f" (ratio {fmt(get(r, 'lateness_p99_ratio_median'))})",
            "ratio ≤ 1.10",
        ),
        _row(
            "file size with / without frames",
            f"{fmt(get(r, 'mb_per_min_with_frames'))} / "
            f"{fmt(get(r, 'mb_per_min_without_frames'), 'MB/min')}",
            "",
        ),
        _row(
            "replay of one recorded minute", fmt(get(r, "replay_s_per_recorded_min"), "s"), "≤ 20 s"
        ),
        _row("messages dropped", fmt(get(r, "dropped")), ""),
    ]


def _dashboard(d: Doc | None, elsewhere: Doc | None, load: Doc | None) -> list[str]:
    return [
        "## The dashboard's cost (`bench_dashboard.py`)",
        "",
        "| figure | measured | target |",
        "|---|---|---|",
        _row(
            "lateness p99 alone / with three pages open",
            f"{fmt(get(d, 'lateness_p99_us_alone'))} / "
            f"{fmt(get(d, 'lateness_p99_us_with_dashboard'), 'µs')} (median ratio "
            f"{fmt(get(d, 'lateness_ratio_median'))} over {fmt(get(d, 'pairs'))} pairs)",
            "ratio ≤ 1.10",
        ),
        _row(
            "daemon CPU alone / with dashboard",
            f"{fmt(get(d, 'daemon_cpu_pct_alone'))} / "
            f"{fmt(get(d, 'daemon_cpu_pct_with_dashboard'), '%')}",
            "",
        ),
        _row("preview frames per second", fmt(get(d, "preview_fps")), ""),
        _row(
            "state change → pixels",
            fmt(get(d, "change_to_pixels_ms_median"), "ms"),
            "≤ 100 ms median",
        ),
        _row(
            "browser CPU (three tabs) / dashboard server CPU",
            f"{fmt(get(d, 'browser_cpu_pct'))} / {fmt(get(d, 'dashboard_cpu_pct'), '%')} of a core",
            "",
        ),
        _row(
            "loop thread runnable but waiting, alone / with dashboard",
            f"{fmt(get(d, 'loop_runqueue_wait_pct_alone'))} / "
            f"{fmt(get(d, 'loop_runqueue_wait_pct_with_dashboard'), '%')} of wall time",
            "",
        ),
        _row(
            "lateness p99 ratio, the three pages rendering elsewhere (`--remote-pages`)",
            f"{fmt(get(elsewhere, 'lateness_ratio_median'))} over "
            f"{fmt(get(elsewhere, 'pairs'))} pairs ({fmt(get(elsewhere, 'preview_fps'))} fps"
            f" a page; dashboard server {fmt(get(elsewhere, 'dashboard_cpu_pct'), '%')})",
            "",
        ),
        _row(
            "lateness p99 ratio beside a load of the browser's size that is nobody's "
            f"dashboard (`--synthetic-load {SYNTHETIC_LOAD_PCT}`)",
            f"{fmt(get(load, 'lateness_ratio_median'))} over {fmt(get(load, 'pairs'))} pairs "
            f"({fmt(get(load, 'synthetic_load_cpu_pct'), '%')} of a core)",
            "",
        ),
    ]


def _slice(s: Doc | None) -> list[str]:
    return [
        "## The loop's scheduler slice (`bench_slice.py`)",
        "",
        "The real-time bench's row (200 Hz, 1 Mbps, wire model, detection at 60 fps) with",
        "`loop.sched_slice_us` and `sim.bus_slice_us` at their default against the kernel's",
        "own slice (0), in interleaved pairs.",
        "",
        "| figure | kernel's slice | short slice |",
        "|---|---|---|",
        _row(
            "lateness p99 (median over pairs)",
            fmt(get(s, "lateness_p99_us_kernel_slice"), "µs"),
            f"{fmt(get(s, 'lateness_p99_us_short_slice'), 'µs')} (ratio "
            f"{fmt(get(s, 'lateness_p99_ratio_median'))} over {fmt(get(s, 'pairs'))} pairs)",
        ),
        _row(
            "frame arrival → command p99",
            fmt(get(s, "latency_arrival_p99_ms_kernel_slice"), "ms"),
            fmt(get(s, "latency_arrival_p99_ms_short_slice"), "ms"),
        ),
        _row("slice held (µs)", "kernel default", fmt(get(s, "sched_slice_us"))),
    ]


def render(parts: Doc, when: str | None = None, where: str | None = None) -> str:
    """docs/benchmarks.md from the parts' JSON (any part may be missing)."""
    when = when or datetime.date.today().isoformat()
    where = where or machine()
    measured = [n for n in PARTS if parts.get(n)]
    lines = [
        "# Benchmarks",
        "",
        "Every script in `benchmarks/` prints a readable summary and, as its last line, one",
        "JSON object. None of them is a test. This file and the README's figures table are",
        "regenerated by `python benchmarks/report.py` (`--only NAME` re-measures one part).",
        "",
        f"Rendered {when} on {where}; parts measured: {', '.join(measured) or 'none'}.",
        "",
    ]
    sections: list[list[str]] = [
        _control(parts.get("control")),
        _plant(parts.get("plant")) + _camera(parts.get("camera")),
        _drivers(parts.get("drivers")),
        _bench_sections(parts.get("bench")),
        _calibration(parts.get("calibration")),
        _tick(parts.get("tick")),
        _fidelity(parts.get("plant_fidelity")),
        _status(parts.get("status")),
        _record(parts.get("record")),
        _dashboard(
            parts.get("dashboard"), parts.get("dashboard_elsewhere"), parts.get("dashboard_load")
        ),
        _slice(parts.get("slice")),
    ]
    for s in sections:
        lines += [*s, ""]
    lines += ["## Against the goals", "", "| goal | measured | |", "|---|---|---|"]
    lines += [g.line() for g in goals(parts)]
    lines += ["", "## Why, where a goal is missed", "", *NOTES]
    return "\n".join(lines) + "\n"


def soak_lines(soak: Doc) -> list[str]:
    """The soak section, labelled with the run's duration."""
    minutes = soak["seconds"] / 60.0
    lines = [
        f"## Soak (`foveate bench --soak {soak['seconds']:.0f}`: a {minutes:.0f}-minute run)",
        "",
        f"RSS growth after the first bucket {soak['rss_growth_mb']} MB; descriptors "
        f"{soak['fds_start']} → {soak['fds_end']}; threads {soak['threads_start']} → "
        f"{soak['threads_end']}; status sequence gaps {soak['status_seq_gaps']} of "
        f"{soak['status_messages']} messages; commands answered {soak['commands_answered']} "
        f"of {soak['commands_sent']}; faults injected: "
        + ", ".join(f"{f['name']} at {f['t_s']} s" for f in soak["faults_injected"])
        + ".",
        "",
        f"| bucket ({soak['bucket_s']} s) | lateness p99 µs | fault |",
        "|---|---|---|",
    ]
    for row in soak["lateness_p99_us_per_min"]:
        fault = "yes" if row["fault"] else ""
        lines.append(f"| {row['bucket']} | {row['lateness_p99_us']} | {fault} |")
    return lines


NOTES = [
    "- **exact vs oracle:** the oracle knows the target from the first tick; exact knows its",
    "  rate only from the second frame, and the servo cannot act on it before the third. A",
    "  controller fed the true target from the second frame on scores what exact scores at",
    "  30 fps (1.65 × the oracle), so no estimator closes that gap at this gain",
    '  (`docs/controllers.md`, "Where exact\'s error comes from").',
    "- **tick CPU:** the loop thread runs ~325 K instructions per tick on the simulated rig",
    "  (figure-eight, exact; `bench_tick.py --callgrind`; 520 K three reports ago, then 417 K",
    "  and 360 K; the CRC is now compiled code, `fastcrc`), but its CPU time follows them only",
    "  weakly: the same ticks cost 116–188 µs run back to back and 307–393 µs 5 ms apart (each",
    "  tick wakes an idle virtual CPU with cold caches, plus the kernel's part of four bus",
    "  system calls), and the host's speed moves it by a third from hour to hour. The stage",
    "  meters cost the tick ~12 % (5 interleaved pairs, ratio 0.880 without them): the tick's",
    "  figure comes from runs without them. A tick a detection brings forward",
    "  (`loop.wake_on_detection`) costs 30–40 µs more than a scheduled one (it runs right",
    "  after the frame's hand-over): +25 µs at the median. Of the instructions, the",
    "  interpreter's own loop is 34 %, numpy's array creation 6 %, `zip(..., strict=True)`",
    "  4 % (its keyword parsing) and `tolist` 2 %; no function of ours is above ~6 %. Camera",
    "  frames at 2, 15 or 60 a second moved the tick by less than the runs' spread (207–244,",
    "  211–256, 252–253 µs, 3 runs each).",
    "- **fast-crossing ≤ ⅓ pixel-pid:** the oracle itself scores 1.381 px against the 0.979",
    "  allowed; breaking the tilt axis's static friction (`loop.stiction_max_deg`) takes",
    "  exact to 1.081 px but the oracle to 0.572 (exact/oracle 1.89), so it stays off",
    '  (`docs/controllers.md`, "Breaking the static friction in pursuit").',
    "- **frame arrival → command:** a detection no longer waits for the next deadline: it",
    "  brings the tick forward (`loop.wake_on_detection`; 42–56 ticks a second at 60 fps,",
    "  the rate unchanged). Quiet A/B at 200 Hz / 1 Mbps, 3 pairs: p99 6.29 / 6.12 / 5.20 ms",
    "  against 8.68 / 8.98 / 8.65 ms without. What is left is the hand-over to the detection",
    "  process and back (shared memory, a pipe each way, a child that slept 16 ms: p99 ~3 ms)",
    "  and the tick's bus read before the command. At 200 Hz this report has 7.77 ms at",
    "  1 Mbps and 5.89 ms at 4 Mbps; a run of the bench on the same day's code (the plant",
    "  then sending its frames without a copy) had 6.41 / 6.29 ms.",
    "- **the dashboard's ratio and the subscribers case:** the loop's ratio grows with any",
    "  load beside it, ours or not. Pooled over one day's runs (`benchmarks/pool_dashboard.py`):",
    "  a process that is nobody's dashboard gives 0.98 / 1.09 / 1.15 at 5 / 10 / 20 % of a",
    "  core (the last the browser's size alone), three Chromium tabs with the dashboard 1.26",
    "  (26 pairs), and with the loop at SCHED_FIFO (no involuntary switches) 1.18; the",
    "  dashboard with its pages drawn elsewhere (`dashboard_elsewhere`, an upper bound: the",
    "  stand-in clients run here) 1.11 (40 pairs). One run by the bench's rule (the median of",
    "  5–9 pairs) gave 0.93 to 3.02 for the same code in one day; single pairs range from 0.1",
    '  to 20 when the host stalls in one phase (`docs/dashboard.md`, "What the ratio is made',
    '  of"). The subscribers case of the fault suite is the same measurement as',
    "  `bench_status.py` (which meets it) over 5 pairs: 0.80 in the last report; 1.561 in this",
    "  one (pairs 0.49–1.59: failed), and on this day 1.168 (pairs 1.13–1.56) in another run",
    "  of the whole suite and 1.015 (pairs 0.61–5.05) run alone.",
    "- **500 Hz at 1 Mbps:** the late ticks are long bus reads (8 % of ticks over 1.9 ms, their",
    "  read 1.75 ms at the median against 0.81 ms), which wait while a camera frame is",
    "  rendered, sent, received and detected on the same two cores (with the plant's camera at",
    "  5 fps, 46–60 long ticks in 8 s instead of 284–430, lateness p99 618–841 µs). A frame",
    "  costs ~5 ms of CPU over all processes (plant 1.4, receiver 0.45, hand-over 0.55,",
    "  detector 2 ms). Its plant part was made cheaper (the camera section above) and the",
    "  receiver no longer copies it, but no effect on this row stands out of the host's noise:",
    "  identical code on both sides gave a ratio of 0.74 over 5 interleaved pairs, the code",
    "  before against this one 0.71 over 5 pairs and 1.14 over 10, and the variants tried",
    "  (frames pre-rendered, a zero-copy send, the plant's camera or the detector at nice 10,",
    "  the true pose sampled every 5 ms, glibc's malloc thresholds) 0.66–1.48, every run of",
    "  them in `benchmarks/results/realtime_500hz_1mbps.json`. Across the day the row straddles",
    "  1 ms for every variant. Measured before and not kept: the plant's camera in a process",
    "  of its own, its switch interval at 0.2 or 0.5 ms, its threads at SCHED_FIFO. Servos",
    "  answer on their own; the mock plant shares the cores.",
    "- **this host's speed:** a `time.monotonic()` loop took 111 ns on the day of this report's",
    "  `bench`, `tick` and `camera` parts (68–118 ns in earlier sessions); single tick runs of",
    "  one code ranged 207–291 µs in a day, and a bare 5 ms sleep loop's p99 from 0.24 to 2.1 ms",
    "  from one minute to the next. Measured for the tick and not kept: the plant's interpreter",
    "  switch interval at 0.5 ms instead of 5 ms (4 interleaved pairs at 500 Hz / 1 Mbps: p99",
    "  1.6–2.2 ms against 1.3–1.9 ms), the loop thread alone on one core and everything else",
    "  on the other (tick 214–233 against 220–245 µs, 3 pairs), a spin through the last 300 µs",
    "  before each deadline (tick 232–280 against 261–291 µs, process CPU +7–15 %).",
    "- **exposure → command latency:** the simulated camera delivers a frame 8 ms after its",
    "  exposure starts, and a frame waits up to one frame period for the next tick to use it;",
    "  the part the daemon owns is frame arrival → command (`latency_arrival_p99_ms`).",
    "- **wall-clock figures** (lateness, cycles, CPU shares) are from a machine shared with",
    "  other work: pairs of runs are interleaved and their ratio is the median over pairs;",
    "  simulated-clock figures (the scoreboard, the calibration) are deterministic.",
]


def _rms(b: Doc | None, scenario: str, controller: str) -> float | None:
    for r in get(b, "runs") or []:
        if r["scenario"] == scenario and r["controller"] == controller:
            v: float | None = r["rms_px"]
            return v
    return None


def _realtime(b: Doc | None, hz: float, baud: int | None = None) -> list[Doc]:
    return [
        r
        for r in get(b, "realtime") or []
        if r.get("loop_hz_target") == hz and (baud is None or r.get("baud") == baud)
    ]


def _worst(rows: Sequence[Doc], key: str) -> Any:
    vals = [r[key] for r in rows if r.get(key) is not None]
    return max(vals) if vals else None


def _at_most(text: str, d: Doc | None, key: str, limit: float, unit: str = "") -> Goal:
    """The goal ``d[key] ≤ limit``."""
    return Goal(text, fmt(get(d, key), unit), _le(get(d, key), limit))


def _at_least(text: str, d: Doc | None, key: str, limit: float, unit: str = "") -> Goal:
    """The goal ``d[key] ≥ limit``."""
    return Goal(text, fmt(get(d, key), unit), _ge(get(d, key), limit))


def goals(parts: Doc) -> list[Goal]:
    """Every goal the issues set, judged on the parts that were measured."""
    c, p, b = parts.get("control"), parts.get("plant"), parts.get("bench")
    k, t, f = parts.get("calibration"), parts.get("tick"), parts.get("plant_fidelity")
    s, r, d = parts.get("status"), parts.get("record"), parts.get("dashboard")
    out = [
        _at_most("control tick ≤ 30 µs median", c, "tick_median_us", 30, "µs"),
        _at_least("vectorised ≥ 5·10⁶ points/s", c, "vector_points_per_s", 5e6),
    ]
    # tracking (the scoreboard)
    ratios = [
        (sc, e / o)
        for sc in PURSUIT_SCENARIOS
        if (e := _rms(b, sc, "exact")) is not None and (o := _rms(b, sc, "oracle"))
    ]
    worst = max(ratios, key=lambda x: x[1]) if ratios else None
    out.append(
        Goal(
            "exact rms ≤ 1.5 × oracle on every pan-tilt pursuit scenario",
            f"worst {worst[0]}: {worst[1]:.2f} ×" if worst else DASH,
            all(x <= 1.5 for _, x in ratios) if ratios else None,
        )
    )
    for sc in ("fast-crossing", "high-tilt"):
        e, pid = _rms(b, sc, "exact"), _rms(b, sc, "pixel-pid")
        q = round(e / pid, 3) if e is not None and pid else None
        out.append(Goal(f"exact ≤ ⅓ pixel-pid on {sc}", fmt(q, "×"), _le(q, 1 / 3)))
    sg = {
        row["controller"]: row.get("saccade_residual_px")
        for row in get(b, "runs") or []
        if row["scenario"] == "saccade-grid"
    }
    out.append(
        Goal(
            "saccade residual over the grid (perfect rig), exact ≤ 1 px",
            f"exact {fmt(sg.get('exact'), 'px')}, decoupled {fmt(sg.get('decoupled'), 'px')}",
            _le(sg.get("exact"), 1.0),
        )
    )
    # rig bring-up
    med, mx = get(k, "saccade_residual_calibrated_px"), get(k, "saccade_residual_calibrated_max_px")
    out += [
        _at_most("camera: focal length within 0.5 %", k, "focal_err_pct", 0.5, "%"),
        _at_most("camera: principal point within 2 px", k, "pp_err_px", 2.0, "px"),
        _at_most("camera: reprojection RMS ≤ 0.5 px", k, "reproj_rms_px", 0.5, "px"),
        _at_most("head: tilt offset within 0.05°", k, "tilt_offset_err_deg", 0.05, "°"),
        Goal(
            "head: camera roll and yaw within 0.1° each",
            f"{fmt(get(k, 'roll_err_deg'))} / {fmt(get(k, 'yaw_err_deg'), '°')}",
            _all(_le(get(k, "roll_err_deg"), 0.1), _le(get(k, "yaw_err_deg"), 0.1)),
        ),
        Goal(
            "calibrated imperfect rig, range known: saccade residual ≤ 1 px median, ≤ 2 px max",
            f"{fmt(med)} / {fmt(mx, 'px')}",
            _all(_le(med, 1.0), _le(mx, 2.0)),
        ),
    ]
    # the plant
    w1, lim = get(p, "wire_1M_cycle_us"), get(p, "wire_1M_limit_us")
    wr = round(w1 / lim, 3) if w1 is not None and lim else None
    out += [
        _at_most("plant fidelity: MAE ≤ 0.10 rad over all sixteen logs", f, "mae_rad_mean",
                 0.10, "rad"),
        _at_most("plant fidelity: MAE ≤ 0.10 rad over the eight untuned logs", f,
                 "mae_rad_mean_untuned", 0.10, "rad"),
        _at_most("plant fidelity: MAE ≤ 0.2 rad on the worst log", f, "mae_rad_max", 0.2, "rad"),
        _at_most("emulator CPU ≤ 150 µs per 2-servo cycle", p, "cpu_us_per_cycle", 150, "µs"),
        Goal("cycle at 1 Mbps ≤ 1.25 × the wire limit", fmt(wr, "×"), _le(wr, 1.25)),
    ]  # fmt: skip
    # the loop on the real clock
    out.append(
        _at_most("tick CPU ≤ 250 µs median (loop thread)", t, "tick_cpu_median_us", 250, "µs")
    )
    for hz in (200.0, 500.0):
        late = _worst(_realtime(b, hz), "lateness_p99_us")
        text = f"p99 lateness ≤ 1 ms at {hz:.0f} Hz (worst row)"
        out.append(Goal(text, fmt(late, "µs"), _le(late, 1000)))
    arrival = _worst(_realtime(b, 200.0), "latency_arrival_p99_ms")
    out.append(
        Goal(
            "frame arrival → command p99 ≤ one tick + 2 ms at 200 Hz (7 ms)",
            fmt(arrival, "ms"),
            _le(arrival, 1000 / 200 + 2),
        )
    )
    hz500 = [x["loop_hz"] for x in _realtime(b, 500.0, 1_000_000) if x.get("loop_hz") is not None]
    achieved = min(hz500, default=None)
    out.append(Goal("500 Hz at 1 Mbps holds ≥ 495 Hz", fmt(achieved, "Hz"), _ge(achieved, 495)))
    # robustness and observability
    faults = get(b, "faults") or []
    failed = [x["name"] for x in faults if not x["passed"]]
    shown = f"{len(faults) - len(failed)} of {len(faults)}" + (
        f" (failed: {', '.join(failed)})" if failed else ""
    )
    out.append(
        Goal("every fault case passes", shown if faults else DASH, not failed if faults else None)
    )
    out += [
        Goal("100 subscribers: lateness p99 ratio ≤ 1.10 (default settings)",
             fmt(get(s, "ratio_median")), _le(get(s, "ratio_median"), 1.10)),
        _at_most("recording adds ≤ 5 points of a core", r, "cpu_pp_added_median", 5, "points"),
        _at_most("recording: lateness p99 ratio ≤ 1.10", r, "lateness_p99_ratio_median", 1.10),
        _at_most("replay of one recorded minute ≤ 20 s", r, "replay_s_per_recorded_min", 20, "s"),
        _at_most("dashboard: lateness p99 ratio ≤ 1.10", d, "lateness_ratio_median", 1.10),
        _at_most("dashboard: state change → pixels ≤ 100 ms median", d,
                 "change_to_pixels_ms_median", 100, "ms"),
    ]  # fmt: skip
    return out


def readme_table(parts: Doc) -> str:
    """The README's figures table (a digest of docs/benchmarks.md)."""
    c, p, d, b = (parts.get(n) for n in ("control", "plant", "drivers", "bench"))
    k, t = parts.get("calibration"), parts.get("tick")
    rows = [
        "| benchmark | measured | target |",
        "|---|---|---|",
        _row(
            "`bench_control.py`: per-tick control computation (one point)",
            f"{fmt(get(c, 'tick_median_us'), 'µs', 'median')}",
            "≤ 30 µs median",
        ),
        _row(
            "`bench_control.py`: vectorised over 10⁶ points",
            fmt(get(c, "vector_points_per_s"), "points/s"),
            "≥ 5·10⁶ points/s",
        ),
        _row(
            "`bench_plant.py`: 2-servo SDK cycle over the pty, wire model off",
            f"{fmt(get(p, 'cycle_median_us'), 'µs', 'median')}",
            "≤ 1 ms median",
        ),
        _row(
            "`bench_plant.py`: emulator CPU per 2-servo cycle",
            fmt(get(p, "cpu_us_per_cycle"), "µs"),
            "≤ 150 µs",
        ),
        _row(
            "`bench_tick.py`: the loop thread's CPU per tick",
            f"{fmt(get(t, 'tick_cpu_median_us'), 'µs', 'median')}",
            "≤ 250 µs median",
        ),
        _row(
            "`bench_drivers.py`: colour blob at 640×480",
            f"{fmt(get(d, 'blob_median_ms'), 'ms', 'median')}",
            "≤ 2 ms median",
        ),
    ]
    residual = {
        r["controller"]: r.get("saccade_residual_px")
        for r in get(b, "runs") or []
        if r["scenario"] == "saccade-grid"
    }
    rows.append(
        _row(
            "`foveate bench`: worst saccade residual over ±60° errors at tilts ±23°, 0° "
            "(k·f = 225 px)",
            f"exact {fmt(residual.get('exact'), 'px')}, decoupled "
            f"{fmt(residual.get('decoupled'), 'px')}",
            "exact ≤ 1 px",
        )
    )
    rows.append(
        _row(
            "`bench_calibration.py`: saccade residual on the calibrated imperfect rig, range known",
            f"{fmt(get(k, 'saccade_residual_calibrated_px'), 'px', 'median')}, "
            f"{fmt(get(k, 'saccade_residual_calibrated_max_px'), 'px', 'max')} (uncalibrated "
            f"{fmt(get(k, 'saccade_residual_uncalibrated_px'), 'px')})",
            "≤ 1 px median, ≤ 2 px max",
        )
    )
    for sc in ("high-tilt", "fast-crossing"):
        vals = {n: _rms(b, sc, n) for n in ("exact", "decoupled", "pixel-pid", "oracle")}
        shown = ", ".join(f"{n} {v} px" for n, v in vals.items() if v is not None)
        rows.append(_row(f"`foveate bench`: pursuit rms on `{sc}`", shown or DASH, ""))
    return "\n".join(rows) + "\n"


def write(parts: Doc, root: Path | None = None) -> None:
    """Rewrite ``docs/benchmarks.md`` and the README's figures table (under ``root``,
    default the repository)."""
    root = root or ROOT
    (root / "docs" / "benchmarks.md").write_text(render(parts))
    readme = (root / "README.md").read_text()
    start, end = "<!-- figures:start -->\n", "<!-- figures:end -->"
    i, j = readme.index(start) + len(start), readme.index(end)
    (root / "README.md").write_text(readme[:i] + readme_table(parts) + readme[j:])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="from_file", type=Path, help="a previous report's JSON line")
    ap.add_argument("--only", type=parts_arg, help=f"parts to run: {','.join(PARTS)}")
    ap.add_argument("--no-write", action="store_true", help="print the JSON only")
    args = ap.parse_args(argv)
    parts: Doc = load_saved(args.from_file) if args.from_file else {}
    run = args.only if args.only is not None else ([] if args.from_file else list(PARTS))
    for name in run:
        print(f"running {name} …", file=sys.stderr, flush=True)
        parts[name] = PARTS[name]()
    if not args.no_write:
        write(parts)
    print(json.dumps({n: parts[n] for n in PARTS if n in parts}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
