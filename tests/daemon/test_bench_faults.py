"""The fault-injection suite of `foveate bench --faults`, in its short form."""

from __future__ import annotations

import pytest

from foveate.daemon.bench import faults as bf


@pytest.mark.parametrize(
    "case",
    [
        lambda: bf.bus_noise(6.0),
        bf.servo_overload,
        lambda: bf.camera_fault("camera-freeze"),
        lambda: bf.camera_fault("camera-repeat"),
        lambda: bf.camera_fault("camera-old-timestamps"),
        lambda: bf.command_fuzz(500),
        bf.config_fuzz,
    ],
    ids=[
        "bus-noise",
        "servo-overload",
        "camera-freeze",
        "camera-repeat",
        "camera-old-timestamps",
        "command-fuzz",
        "config-fuzz",
    ],
)
def test_fault_case_passes(case) -> None:
    result = case()
    assert result["passed"], result
    assert set(result) >= {"name", "passed"}


def test_the_bench_json_carries_the_fault_entries(tmp_path) -> None:
    import json

    from foveate.daemon.cli.main import main

    out = tmp_path / "faults.json"
    assert main(["bench", "--faults-only", "--short", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    names = [f["name"] for f in doc["faults"]]
    assert names == [
        "bus-noise",
        "servo-overload",
        "camera-freeze",
        "camera-repeat",
        "camera-old-timestamps",
        "command-fuzz",
        "config-fuzz",
    ]
    failed = [f for f in doc["faults"] if not f["passed"]]
    assert not failed, failed
    assert doc["runs"] == []


def test_status_subscribers_do_not_disturb_the_loop() -> None:
    """100 subscribers and a stalled one (the bench asks for p99 lateness within 10 %; on a
    shared machine the test only bounds it generously)."""
    result = bf.subscribers(n=100, pairs=2, window_ticks=300)
    assert result["state_loaded"] == "PURSUIT", result
    assert result["ratio"] < 3.0, result
    assert result["pairs"] == 2 and result["phase_ticks"] >= 300, result
    # Loaded phases have the 100 subscribers and the stalled one, never twice as many
    # (the second pair starts loaded, after a loaded phase); alone phases have none.
    assert result["subscribers_connected"] == {"alone": [0, 0], "loaded": [101, 101]}, result


def _phase(p99_us: float, cpu_us: float) -> dict[str, object]:
    return {
        "loop": {"lateness_p99_us": p99_us},
        "loop_cpu_us_per_tick": cpu_us,
        "loop_run_wait_us_per_tick": 2.0,
        "loop_extra_waits_per_tick": 0.5,
        "zmq_io_cpu_pct": 1.0,
        "other_threads_cpu_pct": 3.0,
        "phase_ticks": 2000,
    }


def test_subscriber_pairs_are_summarised_by_the_median_ratio() -> None:
    runs = [
        {"alone": _phase(a, 400.0), "loaded": _phase(b, c)}
        for a, b, c in ((1000, 1100, 400.0), (1000, 3000, 440.0), (2000, 1800, 400.0))
    ]
    runs.append({"alone": {}, "loaded": _phase(900, 400.0)})  # a phase without a status
    s = bf.summarise_pairs(runs)
    assert s["pairs"] == 4 and s["valid_pairs"] == 3
    assert s["ratios"] == [1.1, 3.0, 0.9, None]
    assert s["ratio"] == 1.1  # the median of the three valid pairs
    assert s["loop_thread_cpu_ratio"] == 1.0
    assert s["proxies"]["loaded"]["loop_cpu_us_per_tick"] == 400.0
    assert s["proxies"]["alone"]["zmq_io_cpu_pct"] == 1.0
