"""The recorder's threads: when the writer drains its queue, and the JPEG encoder thread."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from foveate.daemon.core.behaviour import Action, State
from foveate.daemon.core.loop import TickRecord
from foveate.daemon.io.recorder import Recorder, Topic
from foveate.daemon.io.recording import read
from foveate.drivers.interfaces import Frame


def _tick(t_s: float) -> TickRecord:
    z = np.zeros(2)
    return TickRecord(t_s, State.PURSUIT, Action.NONE, z, z, {}, None, None, None, None)


def _drains_in_pause(tmp_path: Path, name: str, **kw: object) -> tuple[int, int]:
    """Ticks at 200 Hz for 0.4 s, then 0.3 s with no ticks but other messages (events, as
    other threads send), then ticks for 0.2 s more: how many drains of the writer's queue
    began in the first part of the pause (before the writer's fallback wake-up, 4 batch
    periods after the last tick's), and how many in all."""
    rec = Recorder(tmp_path / name, snapshot_fn=dict, config_fn=dict, frames=False, **kw)  # type: ignore[arg-type]
    rec.drain_log = []
    rec.start(time.monotonic())
    pause: tuple[float, float] = (0.0, 0.0)
    try:
        for phase_s, then_pause in ((0.4, True), (0.2, False)):
            end = time.monotonic() + phase_s
            while time.monotonic() < end:
                rec.tick(_tick(time.monotonic()), None)
                time.sleep(0.005)
            if then_pause:
                t = time.monotonic()
                pause = (t + 0.06, t + 0.14)  # a drain started by the last tick may begin late
                while time.monotonic() < t + 0.3:
                    rec.message(Topic.EVENT, time.monotonic(), {"kind": "x"})
                    time.sleep(0.01)
    finally:
        rec.stop()
    starts = [a for a, _b in rec.drain_log]
    assert rec.dropped == 0
    return sum(pause[0] <= a <= pause[1] for a in starts), len(starts)


def test_writer_drains_after_ticks_not_on_a_timer(tmp_path: Path) -> None:
    """The drain is started by a tick, so its Python work runs while the loop thread
    sleeps; a timer would start drains at any moment (here: in a pause of the ticks)."""
    in_pause, total = _drains_in_pause(tmp_path, "tick.mcap", batch_s=0.05)
    assert total >= 6  # ~0.6 s of ticks, a drain every 50 ms
    assert in_pause == 0
    timed_in_pause, _ = _drains_in_pause(tmp_path, "timer.mcap", batch_s=0.05, tick_wake=False)
    assert timed_in_pause >= 1


def test_frames_are_encoded_on_a_lower_priority_thread_and_all_written(tmp_path: Path) -> None:
    path = tmp_path / "frames.mcap"
    rec = Recorder(
        path, snapshot_fn=dict, config_fn=dict, frame_fps=1000.0, encoder_nice=7, block=True
    )
    rec.start(0.0)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    try:
        enc = rec._encoder
        assert enc is not None and enc.native_id is not None
        assert os.getpriority(os.PRIO_PROCESS, enc.native_id) == 7
        for i in range(20):
            rec.tick(_tick(0.01 * i), None)
            rec.frame(Frame(image, 0.01 * i, i))
    finally:
        summary = rec.stop()
    assert summary["dropped"] == 0
    got = read(path, frames=True)
    assert [f[1] for f in got.frames] == [f"camera/{i}" for i in range(20)]
    assert got.frame_image(3).shape == image.shape
    assert rec.cpu_by_kind["frame_encode"][0] == 20
