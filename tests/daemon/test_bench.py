"""`foveate bench`: the JSON shape other tools read, and the paper's saccade claim on the
full production path (a short version of the scoreboard)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from foveate.daemon.bench import scoreboard as bench
from foveate.daemon.cli.main import main

RUN_KEYS = {
    "scenario",
    "controller",
    "rig",
    "seed",
    "sim_duration_s",
    "rms_px",
    "p95_px",
    "max_px",
    "on_target_pct",
    "saccade_residual_px",
    "settle_ms",
    "lost_events",
    "bus_errors",
}


def test_json_has_exactly_the_documented_shape(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    rc = main(
        [
            "bench",
            "--scenario",
            "sine-pan",
            "--controller",
            "exact",
            "--seed",
            "3",
            "--json",
            str(out),
            "--report",
            str(tmp_path / "report"),
        ]
    )
    assert rc == 0
    doc = json.loads(out.read_text())
    assert set(doc) == {"schema", "runs", "realtime", "faults"}
    assert doc["schema"] == "foveate.bench/1"
    (run,) = doc["runs"]
    assert set(run) == RUN_KEYS
    assert run["scenario"] == "sine-pan" and run["controller"] == "exact" and run["seed"] == 3
    assert 0 < run["rms_px"] < 5.0 and run["on_target_pct"] > 80.0
    assert (tmp_path / "report" / "report.md").exists()


def test_exact_saccades_land_within_a_pixel_where_the_decoupled_law_misses() -> None:
    grid = bench.SCENARIOS["saccade-grid"]
    # Two corners of the paper's Fig. 11 at tilt 23 degrees (60 degrees of pan error).
    corners = tuple(
        v
        for v in grid.variants
        if v["axes_home"]["tilt"] == 23.0
        and v["sim"]["trajectory_params"]["angles_deg"][0][0] == 60.0
        and v["sim"]["trajectory_params"]["angles_deg"][0][1] in (83.0, -37.0)
    )
    assert len(corners) == 2
    short = dataclasses.replace(grid, variants=corners)
    exact, _ = bench.score(short, "exact", 1)
    decoupled, _ = bench.score(short, "decoupled", 1)
    assert exact["saccade_residual_px"] is not None and exact["saccade_residual_px"] <= 1.0
    assert decoupled["saccade_residual_px"] > 20.0


def test_a_simulated_run_is_reproducible_frame_by_frame() -> None:
    """Same scenario, seed and controller: the same image error on every frame (the
    emulator takes in each command before simulated time moves on)."""
    scen = bench.SCENARIOS["figure-eight"]
    cfg = bench._config(scen, {}, "exact", 5)
    a, b = bench.run_once(cfg, 0.8), bench.run_once(cfg, 0.8)
    assert len(a.errors_px) > 30
    assert a.errors_px == b.errors_px


def test_the_omni_scenario_finds_its_rig_file() -> None:
    cfg = bench._config(bench.SCENARIOS["omni-rotation"], {}, "exact", 1)
    assert cfg.rig.kind == "omni" and cfg.rig.simulated
