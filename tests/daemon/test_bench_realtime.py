"""`foveate bench --realtime`: one short configuration, for the shape and sanity of the
figures (the figures themselves are benchmark results, not assertions)."""

from __future__ import annotations

from foveate.daemon.bench.realtime import cycle_limit_s, run_all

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
    "cpu_pct",
    "bus_cycle_us",
    "wire_limit_us",
}


def test_a_realtime_entry_has_the_documented_figures() -> None:
    (entry,) = run_all(2.0, ((200.0, 1_000_000),))
    assert set(entry) >= KEYS
    assert entry["loop_hz"] > 100.0  # 200 Hz target; generous on a shared machine
    assert entry["bus_cycle_us"] >= entry["wire_limit_us"] * 0.9
    assert entry["latency_p50_ms"] > 0 and set(entry["cpu_pct"]) == {"daemon", "sim"}


def test_wire_limit_scales_with_the_baud_rate() -> None:
    assert cycle_limit_s(4_000_000) * 4 == __import__("pytest").approx(cycle_limit_s(1_000_000))
