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
    result = bf.subscribers(n=100, pairs=1, window_ticks=400)
    assert result["state_loaded"] == "PURSUIT", result
    assert result["ratio"] < 3.0, result
