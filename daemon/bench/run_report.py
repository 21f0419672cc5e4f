"""The report of one recording (``foveate report``): PNG plots and a Markdown summary.

Plots: the image error over time, the joint angles and rates with the commands, the
state timeline and the loop's lateness histogram. Needs matplotlib (the ``plots`` extra).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from foveate.daemon.io.recording import Recording
from foveate.daemon.io.reporter import image_error_px

log = logging.getLogger(__name__)

STATES = ("IDLE", "SACCADE", "PURSUIT", "LOST", "FAULT", "STOPPED")


def _desired_px(cfg: dict[str, Any]) -> np.ndarray:
    t, c = cfg["tracking"], cfg["camera"]
    if t.get("desired_px"):
        return np.asarray(t["desired_px"], dtype=float)
    return np.array([(c["width_px"] - 1) / 2.0, (c["height_px"] - 1) / 2.0])


def figures(rec: Recording) -> dict[str, Any]:
    """The series the plots show, as arrays (also the summary's source)."""
    cfg = rec.config
    t0 = float(rec.ticks[0]["t_s"])
    t = np.array([k["t_s"] for k in rec.ticks]) - t0
    q = np.array([k["head"]["positions_rad"] for k in rec.ticks])
    qd = np.array([k["head"]["velocities_rad_s"] for k in rec.ticks])
    cmd = np.array(
        [k["command"].get("q_dot_rad_s", [np.nan] * q.shape[1]) for k in rec.ticks], dtype=float
    )
    late_us = np.array([k["lateness_s"] for k in rec.ticks]) * 1e6
    desired = _desired_px(cfg)
    rig = cfg["rig"]["kind"]
    et, ev = [], []
    for d in rec.detections:
        obs = d.get("observation")
        if obs is not None:
            et.append(d["t_capture_s"] - t0)
            ev.append(image_error_px(rig, np.asarray(obs["centroid_px"]), desired))
    states = [k["state"] for k in rec.ticks]
    return {
        "t_s": t,
        "q_rad": q,
        "q_dot_rad_s": qd,
        "command_rad_s": cmd,
        "lateness_us": late_us,
        "error_t_s": np.array(et),
        "error_px": np.array(ev),
        "states": states,
    }


def write_run_report(rec: Recording, out: Path) -> str:
    """Write the PNGs and ``report.md`` into ``out``; returns the Markdown."""
    from matplotlib.figure import Figure

    out.mkdir(parents=True, exist_ok=True)
    f = figures(rec)
    t = f["t_s"]
    names = [a["name"] for a in rec.config["axes"]]

    fig = Figure(figsize=(9, 3.5), layout="constrained")
    ax = fig.subplots()
    ax.plot(f["error_t_s"], f["error_px"], ".-", lw=0.8, ms=2)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("image error (px)")
    ax.set_title("target distance from the desired point (detections)")
    fig.savefig(out / "image_error.png", dpi=90)

    fig = Figure(figsize=(9, 6), layout="constrained")
    a1, a2 = fig.subplots(2, 1, sharex=True)
    for i, n in enumerate(names):
        a1.plot(t, np.degrees(f["q_rad"][:, i]), lw=1, label=n)
        a2.plot(t, np.degrees(f["q_dot_rad_s"][:, i]), lw=1, label=f"{n} (read)")
        a2.plot(t, np.degrees(f["command_rad_s"][:, i]), lw=0.8, ls="--", label=f"{n} (command)")
    a1.set_ylabel("joint angle (deg)")
    a1.legend()
    a2.set_ylabel("joint rate (deg/s)")
    a2.set_xlabel("time (s)")
    a2.legend(fontsize=7)
    fig.savefig(out / "joints.png", dpi=90)

    fig = Figure(figsize=(9, 2.5), layout="constrained")
    ax = fig.subplots()
    ax.step(t, [STATES.index(s) if s in STATES else -1 for s in f["states"]], where="post")
    ax.set_yticks(range(len(STATES)), STATES)
    ax.set_xlabel("time (s)")
    ax.set_title("behaviour state")
    fig.savefig(out / "states.png", dpi=90)

    fig = Figure(figsize=(6, 3.5), layout="constrained")
    ax = fig.subplots()
    ax.hist(f["lateness_us"], bins=50)
    ax.set_yscale("log")
    ax.set_xlabel("tick lateness (µs)")
    ax.set_ylabel("ticks")
    fig.savefig(out / "lateness.png", dpi=90)

    err = f["error_px"]
    late = f["lateness_us"]
    counts = {s: f["states"].count(s) for s in STATES if s in f["states"]}
    lines = [
        f"# Recording {rec.path.name}",
        "",
        f"- duration: {rec.duration_s:.2f} s, {len(rec.ticks)} ticks, "
        f"{len(rec.detections)} detection results",
        f"- rig: {rec.config['rig']['kind']}, controller: {rec.config['tracking']['controller']}",
        f"- image error: rms {np.sqrt(np.mean(err**2)):.2f} px, p95 "
        f"{np.percentile(err, 95):.2f} px, max {err.max():.2f} px"
        if err.size
        else "- image error: the target was never detected",
        f"- loop lateness: median {np.median(late):.0f} µs, p99 {np.percentile(late, 99):.0f} µs",
        f"- ticks per state: {counts}",
        f"- events: {len(rec.events)}, commands: {len(rec.commands)}",
        f"- file complete: {'no (' + str(rec.truncation) + ')' if rec.truncated else 'yes'}",
        "",
        "![image error](image_error.png)",
        "",
        "![joints](joints.png)",
        "",
        "![states](states.png)",
        "",
        "![lateness](lateness.png)",
        "",
    ]
    md = "\n".join(lines)
    (out / "report.md").write_text(md)
    return md
