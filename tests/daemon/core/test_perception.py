"""Frames in, observations out (``foveate.daemon.core.perception``): newest-frame
semantics, discarded frames, threaded and synchronous modes, closing."""

from __future__ import annotations

import numpy as np
import pytest

from foveate.daemon.core.perception import FrameResult, Perception
from foveate.drivers.interfaces import Detector, FrameSource

from .conftest import FakeDetector, FakeFrameSource, frame_of

X = np.array([0.1, -0.05])


def synchronous() -> tuple[Perception, FakeFrameSource, FakeDetector]:
    source, detector = FakeFrameSource(), FakeDetector()
    p = Perception(source, detector, threaded=False)
    p.start()
    return p, source, detector


def test_the_fakes_implement_the_protocols() -> None:
    assert isinstance(FakeFrameSource(), FrameSource)
    assert isinstance(FakeDetector(), Detector)


def test_synchronous_take_polls_without_waiting() -> None:
    p, source, detector = synchronous()
    assert source.started == 1
    assert p.take() is None
    source.push(frame_of(X, 1.0, 1))
    res = p.take()
    assert isinstance(res, FrameResult)
    assert (res.t_capture_s, res.seq) == (1.0, 1)
    assert res.observation is not None
    np.testing.assert_array_equal(res.observation.x_norm, X)
    assert res.detect_s >= 0.0
    assert source.polls == [0.0, 0.0]  # the loop never blocks on the camera
    assert detector.seen == [1] and p.frames == 1


def test_a_frame_is_used_at_most_once() -> None:
    p, source, _ = synchronous()
    source.push(frame_of(X, 1.0, 1))
    assert p.take() is not None
    assert p.take() is None
    assert p.take() is None


def test_only_the_newest_frame_is_processed() -> None:
    p, source, detector = synchronous()
    for seq in (1, 2, 3):
        source.push(frame_of(X * seq, 1.0 + seq * 0.01, seq))
    res = p.take()
    assert res is not None and res.seq == 3
    assert detector.seen == [3]  # the older frames were never detected
    assert source.dropped == 2


def test_a_frame_without_the_target_is_a_result_without_observation() -> None:
    p, source, _ = synchronous()
    source.push(frame_of(None, 1.0, 1))
    res = p.take()
    assert res is not None and res.observation is None and res.seq == 1


def test_repeated_sequence_numbers_are_discarded() -> None:
    p, source, detector = synchronous()
    source.push(frame_of(X, 1.0, 5))
    assert p.take() is not None
    source.push(frame_of(X, 1.1, 5))  # a frozen camera repeating its frame number
    assert p.take() is None
    source.push(frame_of(X, 1.2, 4))  # or going back
    assert p.take() is None
    assert p.repeated == 2 and detector.seen == [5]
    source.push(frame_of(X, 1.3, 6))
    res = p.take()
    assert res is not None and res.seq == 6


def test_frames_stamped_before_a_used_one_are_discarded() -> None:
    p, source, detector = synchronous()
    source.push(frame_of(X, 2.0, 1))
    assert p.take() is not None
    source.push(frame_of(X, 1.5, 2))  # new number, older time
    assert p.take() is None
    source.push(frame_of(X, 2.0, 3))  # the same time is not newer either
    assert p.take() is None
    assert p.out_of_order == 2 and detector.seen == [1]
    source.push(frame_of(X, 2.01, 4))
    res = p.take()
    assert res is not None and res.seq == 4
    # A discarded frame's number still counts: seq 3 cannot come back.
    source.push(frame_of(X, 3.0, 3))
    assert p.take() is None and p.repeated == 1


def test_a_detector_failure_is_counted_and_does_not_raise() -> None:
    p, source, detector = synchronous()
    detector.fail_on = {2}
    source.push(frame_of(X, 1.0, 1))
    assert p.take() is not None
    source.push(frame_of(X, 1.1, 2))
    res = p.take()
    assert res is not None and res.seq == 2 and res.observation is None
    assert p.detector_errors == 1
    source.push(frame_of(X, 1.2, 3))
    res = p.take()
    assert res is not None and res.observation is not None


def test_synchronous_close_closes_the_source() -> None:
    p, source, _ = synchronous()
    p.close()
    assert source.closed == 1


def test_threaded_take_returns_the_newest_result_once() -> None:
    source, detector = FakeFrameSource(), FakeDetector()
    p = Perception(source, detector, threaded=True)
    p.start()
    try:
        assert p.take() is None
        source.push(frame_of(X, 1.0, 1))
        assert source.wait_consumed(1)
        res = p.take()
        assert res is not None and res.seq == 1 and res.observation is not None
        assert p.take() is None  # used once
        # Two frames processed before the loop looks: it gets the newer one only.
        source.push(frame_of(X, 1.1, 2))
        assert source.wait_consumed(2)
        source.push(frame_of(2 * X, 1.2, 3))
        assert source.wait_consumed(3)
        res = p.take()
        assert res is not None and res.seq == 3
        assert res.observation is not None
        np.testing.assert_array_equal(res.observation.x_norm, 2 * X)
        assert p.take() is None
        assert detector.seen == [1, 2, 3]
        # The camera thread waits for frames; the loop's take never touches the source.
        assert all(t > 0 for t in source.polls)
    finally:
        p.close()
    assert source.closed == 1


def test_threaded_start_is_idempotent_and_close_stops_the_thread() -> None:
    source, detector = FakeFrameSource(), FakeDetector()
    p = Perception(source, detector, threaded=True)
    p.start()
    thread = p._thread
    assert thread is not None and thread.is_alive()
    p.start()
    assert p._thread is thread  # no second thread
    p.close()
    assert not thread.is_alive() and p._thread is None
    assert source.closed == 1
    n_polls = len(source.polls)
    source.push(frame_of(X, 1.0, 1))
    assert p.take() is None and len(source.polls) == n_polls


def test_threaded_camera_errors_do_not_kill_the_thread() -> None:
    source, detector = FakeFrameSource(), FakeDetector()
    source.error = OSError("camera unplugged")
    p = Perception(source, detector, threaded=True)
    p.start()
    try:
        thread = p._thread
        assert thread is not None
        assert source.wait_polls(1)  # the first poll raised
        source.error = None
        source.push(frame_of(X, 1.0, 1))
        assert source.wait_consumed(1)
        assert thread.is_alive()
        res = p.take()
        assert res is not None and res.seq == 1
    finally:
        p.close()


def test_synchronous_camera_errors_reach_the_caller() -> None:
    """On a simulated clock the loop polls the camera itself; its errors propagate (the
    loop's run() turns them into a fault)."""
    p, source, _ = synchronous()
    source.error = OSError("camera unplugged")
    with pytest.raises(OSError, match="unplugged"):
        p.take()
