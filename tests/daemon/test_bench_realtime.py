"""`foveate bench --realtime`: one short configuration, for the shape and sanity of the
figures (the figures themselves are benchmark results, not assertions)."""

from __future__ import annotations

from foveate.daemon.bench.realtime import TABLE_COLUMNS, cycle_limit_s, median_row, run_all

KEYS = {
    "loop_hz_target",
    "loop_hz",
    "baud",
    "lateness_p50_us",
    "lateness_p99_us",
    "lateness_max_us",
    "compute_p50_us",
    "compute_p99_us",
    "latency_p50_ms",
    "latency_p99_ms",
    "latency_arrival_p99_ms",
    "detections_per_s",
    "cpu_pct",
    "bus_cycle_us",
    "wire_limit_us",
}


def test_a_realtime_entry_has_the_documented_figures() -> None:
    (entry,) = run_all(2.0, ((200.0, 1_000_000),), runs=1)
    assert set(entry) >= KEYS and set(TABLE_COLUMNS) <= set(entry)
    assert entry["loop_hz"] > 100.0  # 200 Hz target; generous on a shared machine
    assert entry["bus_cycle_us"] >= entry["wire_limit_us"] * 0.9
    assert entry["latency_p50_ms"] > 0 and set(entry["cpu_pct"]) == {"daemon", "detector", "sim"}
    # The camera runs at 60 fps and every frame reaches the detector, in its own process.
    assert entry["detector_process"] and entry["cpu_pct"]["detector"] > 0
    assert 30.0 < entry["detections_per_s"] <= 61.0
    # Arrival in the daemon comes after exposure (the simulated camera's 8 ms latency).
    assert 0 < entry["latency_arrival_p50_ms"] < entry["latency_p50_ms"] - 5.0


def test_rows_are_the_medians_of_their_runs() -> None:
    runs = [
        {"lateness_p99_us": v, "cpu_pct": {"daemon": c}, "baud": 1, "detector_process": True}
        for v, c in ((900.0, 30.0), (4000.0, 10.0), (700.0, 20.0))
    ]
    row = median_row(runs)
    assert row["lateness_p99_us"] == 900.0 and row["cpu_pct"] == {"daemon": 20.0}
    assert row["runs"] == 3 and row["lateness_p99_us_runs"] == [900.0, 4000.0, 700.0]
    assert row["baud"] == 1 and row["detector_process"] is True


def test_wire_limit_scales_with_the_baud_rate() -> None:
    assert cycle_limit_s(4_000_000) * 4 == __import__("pytest").approx(cycle_limit_s(1_000_000))
