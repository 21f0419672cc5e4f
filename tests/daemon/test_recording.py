"""Recording as MCAP, reading it back, and replaying it through the loop."""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from foveate.daemon.app.replay import ReplayError, parse_sets, replay
from foveate.daemon.bench.scoreboard import SCENARIOS, _config, run_once
from foveate.daemon.io.recorder import Recorder, RecordPathError, Topic, resolve_name
from foveate.daemon.io.recording import RecordingError, read


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    scen = SCENARIOS["sine-pan"]
    cfg = _config(scen, scen.variants[0], "exact", 3)
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    run_once(cfg, 1.5, path)
    return path


def test_replay_with_recorded_controller_reproduces_commands(recording: Path) -> None:
    rec = read(recording, frames=True)
    assert not rec.truncated and len(rec.ticks) >= 290  # 1.5 s at 200 Hz
    assert rec.frames and rec.detections and rec.states
    out = replay(rec).summary()
    assert out["ticks"] == len(rec.ticks)
    assert out["mode_mismatches"] == 0
    assert out["command_diff_max_rad_s"] is not None
    assert out["command_diff_max_rad_s"] <= 1e-9
    assert out["prediction_frames"] > 50 and out["prediction_rms_px"] < 20.0


def test_replay_with_other_gains_differs(recording: Path) -> None:
    rec = read(recording)
    out = replay(rec, sets=parse_sets(["tracking.pursuit_position_gain=5"])).summary()
    assert out["command_diff_max_rad_s"] > 1e-3  # the replay really recomputes
    other = replay(rec, controller="decoupled").summary()
    assert other["controller"] == "decoupled" and other["recorded_controller"] == "exact"


def test_replay_refuses_rig_changes_and_oracle(recording: Path) -> None:
    with pytest.raises(ReplayError, match="rig.kind"):
        parse_sets(["rig.kind=omni"])
    with pytest.raises(ReplayError, match="oracle"):
        replay(read(recording), controller="oracle")


def test_truncated_file_reads_up_to_the_cut(recording: Path, tmp_path: Path) -> None:
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    full, part = read(recording), read(cut)
    assert part.truncated and 0 < len(part.ticks) < len(full.ticks)
    tiny = tmp_path / "tiny.mcap"
    tiny.write_bytes(data[:200])
    with pytest.raises(RecordingError, match="tiny.mcap"):
        read(tiny)


def test_foreign_and_non_mcap_files_are_refused(tmp_path: Path) -> None:
    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="x")
        w.finish()
    with pytest.raises(RecordingError, match="not a foveate recording"):
        read(other)
    text = tmp_path / "text.mcap"
    text.write_text("hello")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read(text)


def test_names_outside_the_directory_are_refused(tmp_path: Path) -> None:
    for bad in ("/etc/x.mcap", "../x.mcap", "a/../../x.mcap", ""):
        with pytest.raises(RecordPathError):
            resolve_name(tmp_path, bad)
    assert resolve_name(tmp_path, "run-%Y.mcap").parent == tmp_path
    rec = Recorder(tmp_path / "missing" / "x.mcap", snapshot_fn=dict, config_fn=dict)
    with pytest.raises(RecordPathError, match="missing"):
        rec.start(0.0)


def _recorder(path: Path, **kw: object) -> Recorder:
    return Recorder(path, snapshot_fn=lambda: {"format": "x"}, config_fn=dict, **kw)  # type: ignore[arg-type]


def test_full_queue_drops_and_counts(tmp_path: Path) -> None:
    rec = _recorder(tmp_path / "q.mcap", queue_size=16)
    rec.start(0.0)
    for i in range(5000):
        rec.message(Topic.EVENT, i * 1e-3, {"schema": "foveate.event/1", "kind": "x", "i": i})
    summary = rec.stop()
    assert summary["dropped"] > 0
    assert summary["written"] + summary["dropped"] == 5000 + 2  # + config and state


def test_low_disk_space_stops_recording_not_the_caller(tmp_path: Path) -> None:
    rec = _recorder(tmp_path / "d.mcap", min_free_mb=1e7)  # 10 TB: never there
    rec.start(0.0)
    deadline = time.monotonic() + 5.0
    while rec.active and time.monotonic() < deadline:
        rec.message(Topic.EVENT, 0.0, {"schema": "foveate.event/1", "kind": "x"})
        time.sleep(0.05)
    assert not rec.active
    reason = rec.take_stop_reason()
    assert reason is not None and "min_free_mb" in reason
    assert rec.take_stop_reason() is None  # reported once
    rec.message(Topic.EVENT, 0.0, {"kind": "after"})  # ignored, no error
    rec.stop()


def test_file_size_limit_stops_recording(tmp_path: Path) -> None:
    """A real write error (RLIMIT_FSIZE, like a full disk) ends the recording cleanly."""
    script = textwrap.dedent(
        f"""
        import os, resource, signal, time
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        from foveate.daemon.io.recorder import Recorder, Topic
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))
        rec = Recorder({str(tmp_path / "f.mcap")!r}, snapshot_fn=dict, config_fn=dict)
        rec.start(0.0)
        t_end = time.monotonic() + 10
        while rec.active and time.monotonic() < t_end:
            rec.message(Topic.EVENT, 0.0, {{"kind": "x", "pad": os.urandom(1000).hex()}})
            time.sleep(0.0005)
        print("REASON", rec.take_stop_reason())
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "REASON writing" in out.stdout and "f.mcap" in out.stdout


def test_sigkill_leaves_a_readable_file(tmp_path: Path) -> None:
    path = tmp_path / "k.mcap"
    script = textwrap.dedent(
        f"""
        import time
        from foveate.daemon.io.recorder import Recorder, Topic
        rec = Recorder({str(path)!r}, snapshot_fn=dict, config_fn=dict)
        rec.start(time.monotonic())
        print("started", flush=True)
        while True:
            rec.message(Topic.EVENT, time.monotonic(), {{"kind": "x"}})
            time.sleep(0.005)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "started"
        time.sleep(2.5)
        t_kill = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=10)
    from mcap.exceptions import EndOfFile
    from mcap.reader import NonSeekingReader

    times: list[float] = []
    with open(path, "rb") as f:
        try:
            for _s, _c, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                times.append(m.log_time / 1e9)
        except EndOfFile:
            pass  # no footer after a kill: the reader stops at the end of the last chunk
    assert times, "nothing readable"
    assert t_kill - max(times) <= 1.0


def test_tick_messages_carry_what_replay_needs(recording: Path) -> None:
    rec = read(recording)
    tick = next(t for t in rec.ticks if t["frame"] is not None)
    assert set(tick["head"]) >= {"positions_rad", "velocities_rad_s", "t_s", "fresh"}
    assert tick["command"]["mode"] in ("velocity", "position")
    det = rec.detections[0]
    assert det["pose_rad"] is None or len(det["pose_rad"]) == 2
    cfg = rec.config
    assert cfg["rig"]["kind"] == "pan_tilt" and cfg["tracking"]["controller"] == "exact"
    assert np.isfinite(rec.duration_s)
    assert dataclasses.is_dataclass(rec)


def test_redetect_finds_the_target_on_most_recorded_frames(recording: Path) -> None:
    """The recorded JPEG frames go through the configured detector again (hue box widened
    for JPEG's hue shift): the target is found on nearly all of them, and the replayed
    loop tracks with it (no state differs from the recorded run)."""
    rec = read(recording, frames=True)
    out = replay(rec, redetect=True).summary()
    assert out["frames_in"] == len(rec.frames) >= 15
    assert out["frames_detected"] >= 0.9 * out["frames_in"]
    assert out["mode_mismatches"] == 0
    assert out["prediction_rms_px"] is not None and out["prediction_rms_px"] < 20.0


def test_hue_box_widening_wraps_and_saturates() -> None:
    from foveate.daemon.app.replay import widen_hue

    assert widen_hue(0, 10, 8) == (172, 18)  # red: across the wrap
    assert widen_hue(170, 5, 8) == (162, 13)  # already wrapping
    assert widen_hue(50, 60, 8) == (42, 68)
    assert widen_hue(0, 170, 8) == (0, 179)  # the whole circle


def test_mid_run_changes_are_applied_at_their_tick(recording: Path) -> None:
    """A ``set_desired`` and a ``set_limits`` recorded on ``/foveate/command`` mid-run take
    effect in the replay from the first tick at or after them, not before; a controller
    switch is skipped when the replay was given its own controller."""
    rec = read(recording)
    base = replay(rec)
    t_mid = float(rec.ticks[len(rec.ticks) // 2]["t_s"])
    rec.commands.append(
        (
            t_mid - 1e-4,
            {
                "request": {"cmd": "set_desired", "u_px": 400.0, "v_px": 200.0},
                "reply": {"ok": True, "result": {"desired_norm": [0.2, -0.1]}},
            },
        )
    )
    rec.commands.append(
        (
            t_mid + 0.2,
            {
                "request": {"cmd": "set_limits", "axis": "pan"},
                "reply": {
                    "ok": True,
                    "result": {
                        "axis": "pan",
                        "min_deg": -90.0,
                        "max_deg": 90.0,
                        "max_velocity_deg_s": 1.0,
                    },
                },
            },
        )
    )
    rec.commands.append(
        (t_mid, {"request": {"cmd": "set_desired"}, "reply": {"ok": False, "error": "x"}})
    )
    changed = replay(rec)
    assert changed.changes_applied == [
        f"set_desired@{t_mid - 1e-4:.3f}",
        f"set_limits@{t_mid + 0.2:.3f}",
    ]
    k = len(rec.ticks) // 2
    assert changed.commands[:k] == base.commands[:k]
    assert changed.commands[k] != base.commands[k]
    late = [c for t, c in zip(changed.t_s, changed.commands, strict=True) if t >= t_mid + 0.2]
    assert late and all(
        abs(c["q_dot_rad_s"][0]) <= math.radians(1.0) + 1e-12 for c in late if "q_dot_rad_s" in c
    )
    rec.commands.append(
        (
            t_mid,
            {
                "request": {"cmd": "set_controller", "controller": "decoupled"},
                "reply": {"ok": True, "result": {"controller": "decoupled"}},
            },
        )
    )
    assert not any(
        c.startswith("set_controller") for c in replay(rec, controller="exact").changes_applied
    )
    assert any(c.startswith("set_controller") for c in replay(rec).changes_applied)
