"""The detector in a process of its own (``foveate.daemon.core.detection_process``): the
same observations as in the daemon's process, failures reported, a dead or hung child
replaced, the shared memory unlinked, and perception's hooks and frame times kept."""

from __future__ import annotations

import functools
import os
import signal
import threading
import time
from multiprocessing import shared_memory
from pathlib import Path

import numpy as np
import pytest

from foveate.control.cameras import Perspective
from foveate.daemon.core import detection_process
from foveate.daemon.core.detection_process import DetectorProcessError, ProcessDetector
from foveate.daemon.core.perception import Perception
from foveate.drivers.blob_detector import ColorBlobDetector
from foveate.drivers.interfaces import Frame, Observation
from foveate.sim_backend.targets import render_disc

from .conftest import FakeFrameSource

W, H = 320, 240
RED_BGR = (30, 30, 220)


def blob_detector() -> ColorBlobDetector:
    cam = Perspective.from_focal(300.0, W / 2, H / 2)
    return ColorBlobDetector(cam, (0, 120, 80), (10, 255, 255))


def disc_frame(centre: tuple[float, float], seq: int, t_s: float | None = None) -> Frame:
    image = np.full((H, W, 3), 120, np.uint8)
    render_disc(image, centre, 12.0, RED_BGR)
    return Frame(image=image, t_capture_s=float(seq) if t_s is None else t_s, seq=seq)


class Moody:
    """A detector that fails on frame 2, exits its process on 3 and hangs on 4."""

    def detect(self, frame: Frame) -> Observation | None:
        if frame.seq == 2:
            raise ValueError("no target model for frame 2")
        if frame.seq == 3:
            os._exit(3)
        if frame.seq == 4:
            time.sleep(60.0)
        return Observation(
            centroid_px=np.array([float(frame.image.sum()), 0.0]),
            x_norm=np.zeros(2),
            size_px=float(frame.image.size),
            confidence=1.0,
            t_capture_s=frame.t_capture_s,
            seq=frame.seq,
        )


def broken_factory() -> Moody:
    raise ValueError("detector.marker_id: no such marker")


def numbers(seq: int, n: int = 16) -> Frame:
    return Frame(image=np.arange(n, dtype=np.uint8), t_capture_s=float(seq), seq=seq)


@pytest.fixture
def moody(monkeypatch: pytest.MonkeyPatch) -> ProcessDetector:
    monkeypatch.setattr(detection_process, "RESTART_BACKOFF_S", 0.0)
    det = ProcessDetector(Moody, detect_timeout_s=1.0)
    det.start()
    yield det
    det.close()


def test_the_child_sees_what_the_daemon_would() -> None:
    det = ProcessDetector(blob_detector)
    det.start()
    try:
        assert det.pid is not None and det.pid != os.getpid()
        here = blob_detector()
        for seq, centre in enumerate([(100.0, 80.0), (104.5, 83.25), (230.0, 150.0)], 1):
            frame = disc_frame(centre, seq)
            got, want = det.detect(frame), here.detect(frame)
            assert got is not None and want is not None
            np.testing.assert_allclose(got.centroid_px, centre, atol=0.3)
            np.testing.assert_array_equal(got.centroid_px, want.centroid_px)
            np.testing.assert_array_equal(got.x_norm, want.x_norm)
            assert (got.seq, got.t_capture_s) == (seq, float(seq))
        assert det.detect(Frame(np.full((H, W, 3), 120, np.uint8), 9.0, 9)) is None
    finally:
        det.close()
    assert det.pid is None


def test_a_failure_on_a_frame_is_raised_with_the_childs_message(moody: ProcessDetector) -> None:
    assert moody.detect(numbers(1)) is not None
    with pytest.raises(DetectorProcessError, match="ValueError: no target model for frame 2"):
        moody.detect(numbers(2))
    pid = moody.pid
    obs = moody.detect(numbers(5))
    assert obs is not None and obs.centroid_px[0] == sum(range(16))
    assert moody.pid == pid and moody.restarts == 0  # the same child goes on


def test_a_child_that_dies_is_replaced_on_the_next_frame(moody: ProcessDetector) -> None:
    first = moody.pid
    with pytest.raises(DetectorProcessError, match="died on frame 3"):
        moody.detect(numbers(3))
    assert moody.pid is None
    obs = moody.detect(numbers(5))
    assert obs is not None and moody.restarts == 1 and moody.pid not in (None, first)


def test_a_child_killed_from_outside_is_replaced(moody: ProcessDetector) -> None:
    first = moody.pid
    assert first is not None
    os.kill(first, signal.SIGKILL)
    with pytest.raises(DetectorProcessError):
        moody.detect(numbers(5))
    assert moody.detect(numbers(6)) is not None and moody.restarts == 1


def test_a_hung_child_is_killed_after_the_timeout(moody: ProcessDetector) -> None:
    first = moody.pid
    t0 = time.monotonic()
    with pytest.raises(DetectorProcessError, match="hung"):
        moody.detect(numbers(4))
    assert 0.9 <= time.monotonic() - t0 < 5.0
    assert moody.detect(numbers(5)) is not None and moody.pid != first


def test_restarts_wait_for_the_backoff(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(detection_process, "RESTART_BACKOFF_S", 60.0)
    det = ProcessDetector(Moody)
    det.start()
    try:
        with pytest.raises(DetectorProcessError):
            det.detect(numbers(3))
        with pytest.raises(DetectorProcessError, match="restarting"):
            det.detect(numbers(5))  # no new child within the backoff
        assert det.restarts == 0
    finally:
        det.close()


def test_a_factory_that_fails_is_reported_at_start() -> None:
    det = ProcessDetector(broken_factory)
    with pytest.raises(DetectorProcessError, match="no such marker"):
        det.start()
    assert det.pid is None


def test_any_layout_and_an_empty_image_reach_the_child(moody: ProcessDetector) -> None:
    image = np.arange(64, dtype=np.uint8).reshape(8, 8)[:, ::2]  # not contiguous
    obs = moody.detect(Frame(image=image, t_capture_s=1.0, seq=1))
    assert obs is not None and obs.centroid_px[0] == image.sum() and obs.size_px == 32
    obs = moody.detect(Frame(image=np.empty(0), t_capture_s=2.0, seq=5))
    assert obs is not None and obs.size_px == 0


def test_perception_falls_back_to_its_own_process_when_no_child_starts() -> None:
    fallback = Moody()
    p = Perception(
        FakeFrameSource(), ProcessDetector(broken_factory, fallback=fallback), threaded=False
    )
    p.start()
    assert p.detector is fallback
    p.close()
    with pytest.raises(DetectorProcessError, match="no such marker"):
        Perception(FakeFrameSource(), ProcessDetector(broken_factory), threaded=False).start()


def test_shared_memory_is_unlinked_on_a_new_shape_and_on_close(moody: ProcessDetector) -> None:
    moody.detect(numbers(1, 16))
    (first,) = moody.segments
    moody.detect(numbers(5, 64))  # another shape: a new ring, the old one released
    (second,) = moody.segments
    assert second != first
    with pytest.raises(FileNotFoundError):
        shared_memory.SharedMemory(name=first)
    moody.close()
    assert moody.segments == []
    with pytest.raises(FileNotFoundError):
        shared_memory.SharedMemory(name=second)


def test_close_ends_a_frame_in_flight(moody: ProcessDetector) -> None:
    errors: list[Exception] = []

    def hang() -> None:
        try:
            moody.detect(numbers(4))
        except DetectorProcessError as exc:
            errors.append(exc)

    thread = threading.Thread(target=hang)
    thread.start()
    time.sleep(0.2)
    t0 = time.monotonic()
    moody.close()
    thread.join(2.0)
    assert not thread.is_alive() and time.monotonic() - t0 < 0.9  # before the 1 s timeout
    assert errors and moody.pid is None and moody.segments == []


def test_perception_runs_a_detector_process_with_hooks_and_frame_times() -> None:
    source = FakeFrameSource()
    p = Perception(source, ProcessDetector(functools.partial(blob_detector)), threaded=True)
    seen: list[tuple[int, Observation | None]] = []
    p.frame_hooks.append(lambda frame, obs: seen.append((frame.seq, obs)))
    p.start()
    try:
        pid = p.detector.pid  # type: ignore[attr-defined]
        assert pid is not None
        t_push = time.monotonic()
        source.push(disc_frame((150.0, 100.0), 7, t_s=12.5))
        res = None
        deadline = time.monotonic() + 10.0
        while res is None and time.monotonic() < deadline:
            res = p.take()
            time.sleep(0.005)
        assert res is not None and res.seq == 7 and res.observation is not None
        np.testing.assert_allclose(res.observation.centroid_px, (150.0, 100.0), atol=0.3)
        assert t_push <= res.t_arrival_s <= time.monotonic()  # the source has no stamp
        assert p.capture_time(7) == 12.5
        assert [s for s, _ in seen] == [7] and seen[0][1] is not None
    finally:
        p.close()
    assert source.closed == 1
    assert p.detector.pid is None  # type: ignore[attr-defined]
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def _slice_ns(pid: int) -> int | None:
    try:
        text = Path(f"/proc/{pid}/sched").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("se.slice"):
            return int(line.split(":")[1])
    return None


def test_the_child_runs_with_the_slice_asked_for() -> None:
    if _slice_ns(os.getpid()) is None:
        pytest.skip("no se.slice in /proc/PID/sched (Linux < 6.12)")
    dets = [ProcessDetector(blob_detector, slice_us=s) for s in (250.0, 0.0)]
    try:
        for det in dets:
            det.start()
            assert det.detect(disc_frame((100.0, 80.0), 1)) is not None
        asked, default = (_slice_ns(d.pid) for d in dets if d.pid is not None)
        assert asked == 250_000
        assert default != 250_000 and default == _slice_ns(os.getpid())
    finally:
        for det in dets:
            det.close()
