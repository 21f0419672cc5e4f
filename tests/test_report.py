"""benchmarks/report.py: rendering of docs/benchmarks.md and the README table from JSON."""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def report() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "foveate_report", ROOT / "benchmarks" / "report.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _realtime_row(hz: float, baud: int, late_us: float, **extra: Any) -> dict[str, Any]:
    return {
        "loop_hz_target": hz,
        "loop_hz": hz - 1,
        "baud": baud,
        "lateness_p99_us": late_us,
        "latency_p99_ms": 20.0,
        "bus_cycle_us": 800.0,
        "wire_limit_us": 720.0,
        **extra,
    }


def _goal(report: ModuleType, parts: dict[str, Any], start: str) -> Any:
    [g] = [g for g in report.goals(parts) if g.text.startswith(start)]
    return g


def test_nothing_measured_renders_dashes_and_judges_nothing(report: ModuleType) -> None:
    text = report.render({}, when="2026-01-01", where="a test machine")
    assert "parts measured: none" in text
    assert "Not measured." in text
    goals = report.goals({})
    assert goals and all(g.met is None for g in goals)
    assert all(report.DASH in g.measured for g in goals)
    assert "| not measured |" in text and "**missed**" not in text


def test_goal_verdicts_follow_the_figures(report: ModuleType) -> None:
    fast = {"tick": {"tick_cpu_median_us": 240.0}}
    slow = {"tick": {"tick_cpu_median_us": 251.0}}
    assert _goal(report, fast, "tick CPU ≤ 250 µs").met is True
    assert _goal(report, slow, "tick CPU ≤ 250 µs").met is False
    cal = {"saccade_residual_calibrated_px": 1.11, "saccade_residual_calibrated_max_px": 1.57}
    g = _goal(report, {"calibration": cal}, "calibrated imperfect rig")
    assert g.met is False and "1.11" in g.measured and "1.57" in g.measured
    cal["saccade_residual_calibrated_px"] = 0.4
    assert _goal(report, {"calibration": cal}, "calibrated imperfect rig").met is True
    plant = {"plant": {"wire_1M_cycle_us": 900.0, "wire_1M_limit_us": 720.0}}
    assert _goal(report, plant, "cycle at 1 Mbps").met is True  # 1.25 × exactly
    plant["plant"]["wire_1M_cycle_us"] = 901.0
    assert _goal(report, plant, "cycle at 1 Mbps").met is False


def test_realtime_goals_take_the_worst_row_and_new_keys_are_optional(report: ModuleType) -> None:
    rows = [
        _realtime_row(200.0, 1_000_000, 800.0, detections_per_s=59.8, latency_arrival_p99_ms=6.5),
        _realtime_row(200.0, 4_000_000, 1200.0),  # an older bench: no new keys
        _realtime_row(500.0, 1_000_000, 900.0, loop_hz=496.0),
    ]
    parts = {"bench": {"realtime": rows}}
    assert _goal(report, parts, "p99 lateness ≤ 1 ms at 200 Hz").met is False
    assert _goal(report, parts, "p99 lateness ≤ 1 ms at 500 Hz").met is True
    assert _goal(report, parts, "frame arrival → command").met is True  # 6.5 ≤ 5 + 2
    assert _goal(report, parts, "500 Hz at 1 Mbps").met is True
    text = report.render(parts, when="x", where="y")
    header = next(line for line in text.splitlines() if "loop_hz_target" in line)
    assert "detections_per_s" in header and "latency_arrival_p99_ms" in header
    body = [line for line in text.splitlines() if line.startswith("| 200.0 |")]
    assert len(body) == 2
    assert "59.8" in body[0] and "6.5" in body[0]
    assert body[1].count(report.DASH) >= 2


def test_goal_texts_are_the_current_ones(report: ModuleType) -> None:
    text = report.render({}, when="x", where="y")
    for goal in (
        "≤ 250 µs median",
        "p99 lateness ≤ 1 ms at 200 Hz",
        "p99 lateness ≤ 1 ms at 500 Hz",
        "≤ one tick + 2 ms",
        "≤ 150 µs per 2-servo cycle",
        "≤ 1.25 × the wire limit",
        "≥ 495 Hz",
    ):
        assert goal in text, goal
    assert "< 500 µs" not in text and "< 5 ms" not in text


def test_tick_section_renders_its_keys_when_present(report: ModuleType) -> None:
    tick = {
        "tick_cpu_median_us": 231.4,
        "tick_cpu_p99_us": 402.0,
        "stage_cpu_median_us": {"bus_read": 88.1, "bus_write": 61.0},
        "backend": "dynamixel-sdk",
        "process_cpu_per_tick_us": 390.5,
    }
    section = "\n".join(report._tick(tick))
    for s in ("231.4 µs median", "402.0 µs p99", "bus_read 88.1", "dynamixel-sdk", "390.5 µs"):
        assert s in section, s
    missing = "\n".join(report._tick({"tick_cpu_median_us": 231.4}))
    assert "| whole process's CPU per tick | — |" in missing
    assert "| bus backend | — |" in missing


def test_only_is_checked(report: ModuleType) -> None:
    assert report.parts_arg("tick,calibration") == ["tick", "calibration"]
    with pytest.raises(argparse.ArgumentTypeError, match="unknown part nope"):
        report.parts_arg("tick,nope")


def test_only_merges_with_a_previous_run(
    report: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    old = {"control": {"tick_median_us": 9.9}, "tick": {"tick_cpu_median_us": 400.0}}
    saved = tmp_path / "old.json"
    saved.write_text("some summary line\n" + json.dumps(old) + "\n")
    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text(
        "intro\n<!-- figures:start -->\nold table\n<!-- figures:end -->\nrest\n"
    )
    monkeypatch.setitem(report.PARTS, "tick", lambda: {"tick_cpu_median_us": 200.0})
    monkeypatch.setattr(report, "ROOT", tmp_path)
    report.main(["--from", str(saved), "--only", "tick"])
    readme = (tmp_path / "README.md").read_text()
    assert "old table" not in readme and readme.startswith("intro\n") and readme.endswith("rest\n")
    assert "| 200.0 µs median | ≤ 250 µs median |" in readme  # the new tick
    assert "9.9 µs median" in readme  # the kept control part
    doc = (tmp_path / "docs" / "benchmarks.md").read_text()
    assert "parts measured: control, tick" in doc


def _load_script(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"foveate_{name}", ROOT / "benchmarks" / name)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_pool_dashboard_takes_the_median_over_every_pair_of_a_group() -> None:
    pool = _load_script("pool_dashboard.py").pool
    runs = [
        {"group": "a", "label": "A", "ratios": [1.0, 9.0, 2.0]},
        {"group": "b", "label": "B", "ratios": [0.5]},
        {"group": "a", "label": "A", "ratios": [3.0, 4.0]},
    ]
    out = pool(runs)
    # group a's five pairs sorted: 1, 2, 3, 4, 9; its runs' own medians 2 and 3.5
    assert out["a"] == {"label": "A", "pooled_median": 3.0, "pairs": 5, "runs": [2.0, 3.5]}
    assert out["b"]["pooled_median"] == 0.5 and out["b"]["pairs"] == 1


def test_the_saved_dashboard_runs_pool() -> None:
    doc = json.loads((ROOT / "benchmarks" / "results" / "dashboard_variants.json").read_text())
    out = _load_script("pool_dashboard.py").pool(doc["runs"])
    assert {"chromium", "remote_pages"} <= set(out)
    assert all(g["pairs"] >= 5 for g in out.values())


def test_remote_pages_keeps_the_token_of_the_page_url() -> None:
    ws_url = _load_script("remote_pages.py").ws_url
    assert ws_url("http://127.0.0.1:7720/") == "ws://127.0.0.1:7720/ws"
    assert ws_url("http://10.0.0.2:7720/?token=abc") == "ws://10.0.0.2:7720/ws?token=abc"
