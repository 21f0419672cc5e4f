"""A short soak (the bench's ``--soak`` runs it for 30 minutes): the daemon process
against ``foveate sim`` with faults injected, measured from outside."""

from __future__ import annotations

from foveate.daemon.bench import soak


def test_short_soak_leaks_nothing_and_answers_every_command() -> None:
    result = soak.run(36.0, fault_every_s=12.0)
    names = [f["name"] for f in result["faults_injected"]]
    assert names == ["bus-unplug", "camera-unplug"], result
    assert all(f["ok"] for f in result["faults_injected"]), result
    assert result["fds_start"] == result["fds_end"], result
    assert result["threads_start"] == result["threads_end"], result
    assert result["rss_growth_mb"] <= 5.0, result
    assert result["status_seq_gaps"] == 0 and result["status_messages"] > 100, result
    assert result["commands_sent"] >= 30, result
    assert result["commands_answered"] == result["commands_sent"], result
    buckets = result["lateness_p99_us_per_min"]
    assert len(buckets) == 6 and any(b["fault"] for b in buckets), result
    assert soak.goals(result)["fds_constant"]
