"""The daemon on the real clock detects in a process of its own and sets the interpreter's
switch interval while it runs; on a simulated clock the detector stays in the loop thread."""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

import pytest

from foveate.daemon.app.service import Daemon
from foveate.daemon.config import schema as config_mod
from foveate.daemon.core.detection_process import ProcessDetector

from .conftest import sim_config


def realtime_config(tmp_path: Path, **loop: float) -> config_mod.Config:
    base = config_mod.load_default()  # the simulated rig in real time
    return dataclasses.replace(
        base,
        loop=dataclasses.replace(base.loop, **loop),
        bus=dataclasses.replace(base.bus, latency_ms=50.0, retries=3),  # a loaded machine
        status=dataclasses.replace(base.status, endpoint=f"ipc://{tmp_path}/status"),
        commands=dataclasses.replace(base.commands, endpoint=f"ipc://{tmp_path}/commands"),
        preview=dataclasses.replace(base.preview, endpoint=f"ipc://{tmp_path}/preview"),
    )


def shm_names() -> set[str]:
    return set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()


def test_a_real_clock_daemon_detects_in_a_child_and_cleans_up(tmp_path: Path) -> None:
    before_switch = sys.getswitchinterval()
    daemon = Daemon(realtime_config(tmp_path, gil_switch_interval_us=300.0))
    daemon.start()
    try:
        det = daemon.rig.perception.detector
        assert isinstance(det, ProcessDetector)
        pid = det.pid
        assert pid is not None and pid != os.getpid()
        assert sys.getswitchinterval() == pytest.approx(300e-6)
        seen: list[int] = []
        daemon.rig.perception.frame_hooks.append(lambda f, obs: seen.append(f.seq))
        daemon.run(duration_s=1.5)
        frames = daemon.rig.perception.frames
        assert frames >= 20 and daemon.rig.perception.detector_errors == 0  # 60 fps camera
        assert daemon.rig.loop.stats.frames_used >= 10  # its observations drive the loop
        assert len(seen) >= 20  # the preview's and recorder's hooks still see each frame
        seq = daemon.rig.perception.seq_span()[1]
        assert daemon.rig.perception.capture_time(seq) is not None  # look_at frame_seq
        segments = set(det.segments)
        assert segments and {s.lstrip("/") for s in segments} <= shm_names()
    finally:
        daemon.shutdown()
    assert sys.getswitchinterval() == before_switch
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert not {s.lstrip("/") for s in segments} & shm_names()  # unlinked


def test_a_simulated_clock_keeps_the_detector_in_the_loop_thread(sim_rig: object) -> None:
    rig, _ = sim_rig(sim_config())  # type: ignore[operator]
    assert not isinstance(rig.perception.detector, ProcessDetector)
    assert not rig.perception.threaded
