"""A fresh detection brings the loop's next tick forward (``loop.wake_on_detection``):
the perception's wake descriptor, :class:`TickWait`, and the loop on the real clock.

Real time is involved; every bound is generous (seconds against milliseconds).
"""

from __future__ import annotations

import select
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from foveate.control.estimators import ConstantVelocityKalman
from foveate.control.kinematics import PanTiltKinematics
from foveate.daemon.core.behaviour import Behaviour
from foveate.daemon.core.controllers import ExactController
from foveate.daemon.core.loop import TrackingLoop
from foveate.daemon.core.perception import Perception
from foveate.daemon.core.tick_wait import MIN_GAIN_S, TickWait
from foveate.drivers.interfaces import MonotonicClock

from .conftest import (
    FakeClock,
    FakeDetector,
    FakeFrameSource,
    FakeHead,
    behaviour_config,
    frame_of,
    loop_settings,
)

X = np.array([0.02, -0.01])


def _readable(fd: int, timeout_s: float = 0.0) -> bool:
    return bool(select.select((fd,), (), (), timeout_s)[0])


Running = tuple[Perception, FakeFrameSource]


def _threaded() -> Running:
    source = FakeFrameSource()
    p = Perception(source, FakeDetector(), threaded=True)
    p.start()
    return p, source


@pytest.fixture
def running() -> Iterator[Running]:
    """A threaded perception on a fake camera, closed after the test."""
    p, source = _threaded()
    yield p, source
    p.close()


def test_a_posted_result_makes_the_wake_fd_readable_until_it_is_taken(running: Running) -> None:
    p, source = running
    fd = p.wake_fd()
    assert p.wake_fd() == fd  # made once
    assert not _readable(fd)
    t_push = time.monotonic()
    source.push(frame_of(X, 1.0, 1))
    assert _readable(fd, 5.0)
    assert t_push <= p.posted_s <= time.monotonic()
    assert _readable(fd)  # still: nothing took it
    source.push(frame_of(X, 1.1, 2))  # a second result before the loop looks
    assert source.wait_consumed(2)
    res = p.take()
    assert res is not None and res.seq == 2
    assert not _readable(fd)  # one take clears it, however many were posted
    assert p.take() is None


def test_a_wake_fd_made_after_a_result_was_posted_is_readable(running: Running) -> None:
    p, source = running
    source.push(frame_of(X, 1.0, 1))
    assert source.wait_consumed(1)
    assert _readable(p.wake_fd())
    assert p.take() is not None
    assert not _readable(p.wake_fd())


def test_tick_wait_sleeps_to_the_deadline_when_no_detection_comes(running: Running) -> None:
    p, _ = running
    wait = TickWait(MonotonicClock(), p, period_s=100.0, early=True)
    assert wait.early
    deadline = time.monotonic() + 0.05
    assert wait.wait(deadline) == deadline
    assert time.monotonic() >= deadline
    past = time.monotonic() - 1.0
    assert wait.wait(past) == past  # a deadline already gone: no sleep


def test_tick_wait_ends_when_a_detection_is_posted(running: Running) -> None:
    p, source = running
    timer = threading.Timer(0.05, lambda: source.push(frame_of(X, 1.0, 1)))
    try:
        wait = TickWait(MonotonicClock(), p, period_s=20.0, early=True)
        t0 = time.monotonic()
        deadline = t0 + 10.0
        timer.start()
        due = wait.wait(deadline)
        woke = time.monotonic()
        assert woke - t0 < 5.0  # not the deadline's 10 s
        assert t0 < due == p.posted_s <= woke  # due when the result was posted
        res = p.take()
        assert res is not None and res.seq == 1
        # Posted while nobody waited (during a tick): the next wait returns at once, due
        # when that wait began.
        source.push(frame_of(X, 1.1, 2))
        assert source.wait_consumed(2)
        fresh = TickWait(MonotonicClock(), p, period_s=20.0, early=True)
        t1 = time.monotonic()
        due = fresh.wait(time.monotonic() + 10.0)
        assert time.monotonic() - t1 < 5.0 and t1 <= due
    finally:
        timer.cancel()


def test_a_tick_is_never_brought_within_half_a_period_of_the_last(running: Running) -> None:
    p, source = running
    wait = TickWait(MonotonicClock(), p, period_s=0.4, early=True)
    t0 = time.monotonic()
    assert wait.wait(t0 + 0.01) == t0 + 0.01  # a tick at its deadline (not before)
    source.push(frame_of(X, 1.0, 1))  # at once after it
    assert source.wait_consumed(1)
    due = wait.wait(t0 + 0.41)  # the next deadline, a period on
    woke = time.monotonic()
    assert t0 + 0.01 + 0.2 <= due <= woke < t0 + 0.41  # forward, but half a period on


def test_a_wake_up_past_the_deadline_is_due_at_the_deadline(running: Running) -> None:
    """A result posted while the loop thread could not run, after its deadline: the tick
    is as late as any other (not measured from the post)."""
    p, source = running
    wait = TickWait(MonotonicClock(), p, period_s=1.0, early=True)
    source.push(frame_of(X, 1.0, 1))
    assert source.wait_consumed(1)
    deadline = time.monotonic() - 0.01  # already gone
    assert wait.wait(deadline) == deadline
    p.posted_s = time.monotonic() + 5.0  # even if the post's stamp is later
    deadline = time.monotonic() + 0.5
    due = wait.wait(deadline)
    assert due <= deadline


def test_tick_wait_brings_a_tick_forward_by_at_most_one_period(running: Running) -> None:
    p, source = running
    wait = TickWait(MonotonicClock(), p, period_s=0.2, early=True)
    source.push(frame_of(X, 1.0, 1))
    assert source.wait_consumed(1)
    t0 = time.monotonic()
    deadline = t0 + 0.3  # the period before it ends at t0 + 0.1
    due = wait.wait(deadline)
    woke = time.monotonic()
    assert t0 + 0.1 <= due <= woke < deadline  # not at once: at the period's start


def test_tick_wait_falls_back_to_the_deadline_when_the_perception_closes(
    running: Running,
) -> None:
    p, _ = running
    wait = TickWait(MonotonicClock(), p, period_s=1.0, early=True)
    p.close()  # its wake descriptor is gone
    deadline = time.monotonic() + 0.05
    assert wait.wait(deadline) == deadline
    assert time.monotonic() >= deadline and not wait.early


def test_tick_wait_keeps_to_the_deadline_off_the_real_clock_or_when_off() -> None:
    clock = FakeClock(100.0)
    synchronous = Perception(FakeFrameSource(), FakeDetector(), threaded=False)
    threaded, source = _threaded()
    try:
        for wait in (
            TickWait(clock, threaded, period_s=1.0, early=True),  # simulated time: nothing may wait
            TickWait(clock, synchronous, period_s=1.0, early=True),
            TickWait(MonotonicClock(), threaded, period_s=1.0, early=False),
        ):
            assert not wait.early
        sim = TickWait(clock, threaded, period_s=1.0, early=True)
        source.push(frame_of(X, 1.0, 1))
        assert source.wait_consumed(1)
        assert sim.wait(101.0) == 101.0 and clock.sleeps == [101.0]
    finally:
        threaded.close()


def _real_clock_loop(wake: bool, rate_hz: float) -> tuple[TrackingLoop, FakeFrameSource]:
    clock = MonotonicClock()
    head = FakeHead(clock)  # type: ignore[arg-type] - integrates on any clock
    source = FakeFrameSource()
    perception = Perception(source, FakeDetector(), threaded=True)
    perception.start()
    kin = PanTiltKinematics()
    loop = TrackingLoop(
        head=head,
        perception=perception,
        kinematics=kin,
        controller=ExactController(kin, position_gain=20.0),
        behaviour=Behaviour(behaviour_config()),
        estimator=ConstantVelocityKalman(accel_psd=20.0, meas_sigma_rad=1.25e-3),
        clock=clock,
        settings=loop_settings(rate_hz=rate_hz, wake_on_detection=wake, stale_s=0.5),
    )
    return loop, source


def _run_with_frames(loop: TrackingLoop, source: FakeFrameSource, duration_s: float) -> None:
    stop = threading.Event()

    def camera() -> None:
        seq = 0
        while not stop.wait(0.013):  # a camera not in step with the loop
            seq += 1
            source.push(frame_of(X, time.monotonic(), seq))

    cam = threading.Thread(target=camera, daemon=True)
    cam.start()
    try:
        loop.run(lambda: False, duration_s=duration_s)
    finally:
        stop.set()
        cam.join(2.0)
        loop.perception.close()


def test_the_loop_brings_ticks_forward_and_keeps_its_rate() -> None:
    rate_hz, duration_s = 50.0, 1.0
    loop, source = _real_clock_loop(True, rate_hz)
    _run_with_frames(loop, source, duration_s)
    stats = loop.stats
    assert stats.frames_used > 10
    assert stats.brought_forward > 5  # detections land between deadlines
    # Brought forward, never added: no more ticks than the schedule has deadlines.
    assert stats.ticks <= rate_hz * duration_s + 1
    assert stats.ticks >= 0.5 * rate_hz * duration_s


def test_the_loop_keeps_to_its_deadlines_when_waking_is_off() -> None:
    loop, source = _real_clock_loop(False, 50.0)
    _run_with_frames(loop, source, 0.5)
    assert loop.stats.frames_used > 5
    assert loop.stats.brought_forward == 0


def test_a_tick_less_than_the_least_gain_from_its_deadline_keeps_it(running: Running) -> None:
    p, source = running
    wait = TickWait(MonotonicClock(), p, period_s=1.0, early=True)
    source.push(frame_of(X, 1.0, 1))
    assert source.wait_consumed(1)
    deadline = time.monotonic() + 0.5 * MIN_GAIN_S
    assert wait.wait(deadline) == deadline  # too little to gain: at the deadline
    assert time.monotonic() >= deadline


def test_a_detection_posted_in_the_last_least_gain_keeps_the_deadline(running: Running) -> None:
    """Posted while the loop waits, but less than :data:`MIN_GAIN_S` before the deadline
    (the post can only come later than asked, never earlier): the tick stays on it."""
    p, source = running
    wait = TickWait(MonotonicClock(), p, period_s=1.0, early=True)
    deadline = time.monotonic() + 0.3
    timer = threading.Timer(0.3 - 0.5 * MIN_GAIN_S, lambda: source.push(frame_of(X, 1.0, 1)))
    timer.start()
    try:
        assert wait.wait(deadline) == deadline
        assert time.monotonic() >= deadline
        assert source.wait_consumed(1)  # the detection came (and waits for that tick)
    finally:
        timer.cancel()
