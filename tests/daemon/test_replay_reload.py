"""A run of the daemon recorded with rotation and a mid-run ``reload``: the files replay as
one run, the reload takes effect at the tick it was made, and the replay reproduces every
recorded command exactly."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from foveate.daemon.app.replay import replay
from foveate.daemon.io.recording import RecordingError, read, read_run

ROOT = Path(__file__).resolve().parents[2]
RUN_S = 2.4
RELOAD_AT_S = 1.1  # after the start, in the loop's slack time
ROTATE_S = 0.7


def _config(tmp: Path, extra: str = "") -> str:
    base = (ROOT / "config" / "default.toml").read_text()
    return (
        base.replace("realtime = true", "realtime = false").replace(
            'endpoint = "tcp://127.0.0.1:7710"', 'endpoint = "tcp://127.0.0.1:*"'
        )
        + "\n[commands]\nendpoint = 'tcp://127.0.0.1:*'\n"
        + "\n[preview]\nendpoint = 'tcp://127.0.0.1:*'\n"
        + f"\n[record]\nframes = false\nrotate_s = {ROTATE_S}\nmin_free_mb = 0\n"
        + extra
    )


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The daemon on a simulated clock, recording with rotation; at RELOAD_AT_S its config
    file gains other pursuit gains and is reloaded (what the ``reload`` command and SIGHUP
    do, on the loop thread between two ticks)."""
    from foveate.daemon.app.service import Daemon
    from foveate.daemon.config import schema as config_mod

    tmp = tmp_path_factory.mktemp("reload-run")
    path = tmp / "rig.toml"
    text = _config(tmp)
    path.write_text(text)
    daemon = Daemon(config_mod.load(path), config_path=str(path), record_path=str(tmp / "run.mcap"))
    daemon.start()
    reloaded: list[Any] = []
    try:
        t0 = daemon.rig.clock.now_s()

        def slack(_s: float) -> None:
            now = daemon.rig.clock.now_s()
            if not reloaded and now - t0 >= RELOAD_AT_S:
                path.write_text(
                    text.replace(
                        'controller = "exact"',
                        'controller = "exact"\npursuit_position_gain = 2.5',
                    )
                )
                daemon.reload()
                reloaded.append(now)

        daemon.run(duration_s=RUN_S, on_slack=slack)
        files = list(daemon.recorder.files)
    finally:
        daemon.shutdown()
    assert reloaded, "the reload did not happen"
    assert len(files) >= 3, files
    return {"files": files, "t_reload": reloaded[0], "config": path}


def test_rotated_files_replay_as_one_run(run: dict[str, Any]) -> None:
    files: list[Path] = run["files"]
    parts = [read(f) for f in files]
    joined = read_run(list(reversed(files)))  # the order given does not matter
    assert joined.files == files
    assert len(joined.ticks) == sum(len(p.ticks) for p in parts)
    times = [t["t_s"] for t in joined.ticks]
    assert times == sorted(times) and len(set(times)) == len(times)
    assert len(joined.states) == len(files)  # each file starts with the loop's state ...
    out = replay(joined).summary()  # ... but one run continues through the boundaries
    assert out["ticks"] == len(joined.ticks)
    assert out["mode_mismatches"] == 0
    assert out["command_diff_max_rad_s"] is not None
    assert out["command_diff_max_rad_s"] <= 1e-9
    assert out["position_diff_max_rad"] is None or out["position_diff_max_rad"] <= 1e-9


def test_a_later_file_replays_from_its_own_state(run: dict[str, Any]) -> None:
    last = read(run["files"][-1])
    assert last.ticks[0]["t_s"] > run["t_reload"]  # after the reload: its config is the new one
    assert last.config["tracking"]["pursuit_position_gain"] == 2.5
    out = replay(last).summary()
    assert out["mode_mismatches"] == 0 and out["command_diff_max_rad_s"] <= 1e-9


def test_a_reload_is_replayed_at_its_tick(run: dict[str, Any]) -> None:
    rec = read_run(run["files"])
    assert len(rec.reloads) == 1
    t_reload, cfg = rec.reloads[0]
    assert t_reload == pytest.approx(run["t_reload"], abs=1e-9)
    assert cfg["tracking"]["pursuit_position_gain"] == 2.5
    got = replay(rec)
    assert got.changes_applied == [f"reload@{t_reload:.3f}"]
    s = got.summary()
    assert s["mode_mismatches"] == 0 and s["command_diff_max_rad_s"] <= 1e-9
    # Without the reload the replay agrees up to the reload's tick and not after it:
    # the reload really changed the commands, and at that tick, not one before or after.
    # A tick whose head reading was lost (a reply the emulator got out too late for the
    # driver's real-time timeout, on a busy host) sends no command and keeps the last
    # one, in the run as in its replays: the reload's tick is the first tick after it
    # with a fresh reading, the first to compute a command.
    without = replay(dataclasses.replace(rec, reloads=[]))
    assert got.t_s == [tk["t_s"] for tk in rec.ticks]
    k = next(
        i
        for i, (t, tk) in enumerate(zip(got.t_s, rec.ticks, strict=True))
        if t > t_reload and tk["head"]["fresh"]
    )
    assert without.commands[:k] == got.commands[:k]
    assert without.commands[k] != got.commands[k]
    assert without.summary()["command_diff_max_rad_s"] > 1e-6
    # A replay with its own gains keeps them over the reload's: --set wins.
    kept = replay(rec, sets={"tracking.pursuit_position_gain": 7.0})
    later = [c for t, c in zip(kept.t_s, kept.commands, strict=True) if t > t_reload]
    other = replay(
        dataclasses.replace(rec, reloads=[]), sets={"tracking.pursuit_position_gain": 7.0}
    )
    assert later == [c for t, c in zip(other.t_s, other.commands, strict=True) if t > t_reload]


def test_cli_replays_the_files_of_a_rotated_run(run: dict[str, Any], tmp_path: Path) -> None:
    out = tmp_path / "replay.json"
    files = [str(f) for f in run["files"]]
    proc = subprocess.run(
        [sys.executable, "-m", "foveate.daemon", "replay", *files, "--json", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["files"] == files and doc["ticks"] == len(read_run(files).ticks)
    assert doc["command_diff_max_rad_s"] <= 1e-9
    assert any(c.startswith("reload@") for c in doc["changes_applied"])


def test_overlapping_files_or_a_missing_file_are_refused(
    run: dict[str, Any], tmp_path: Path
) -> None:
    files: list[Path] = run["files"]
    with pytest.raises(RecordingError, match="missing"):
        read_run([files[0], files[2]])
    with pytest.raises(RecordingError, match="not consecutive"):
        read_run([files[0], files[0]])  # overlapping times: not one run
    with pytest.raises(RecordingError, match="no recording files"):
        read_run([])
