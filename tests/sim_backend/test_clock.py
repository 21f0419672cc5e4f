"""Clocks: the simulated clock moves only when told, never backwards; the real one is monotonic."""

from __future__ import annotations

import math
import threading

import pytest

from foveate.drivers.interfaces import Clock, MonotonicClock
from foveate.sim_backend.clock import ClockError, SimClock


def test_sim_clock_advance_and_set() -> None:
    c = SimClock(5.0)
    assert c.now_s() == 5.0
    assert c.now_s() == 5.0  # does not move by itself
    assert c.advance(0.25) == 5.25
    c.set(10.0)
    assert c.now_s() == 10.0
    c.set(10.0)  # same time is allowed
    assert c.now_s() == 10.0


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
def test_sim_clock_rejects_bad_advance(bad: float) -> None:
    c = SimClock()
    with pytest.raises(ClockError):
        c.advance(bad)
    assert c.now_s() == 0.0


def test_sim_clock_never_goes_backwards() -> None:
    c = SimClock(3.0)
    with pytest.raises(ClockError, match="backwards"):
        c.set(2.0)
    with pytest.raises(ClockError):
        SimClock(math.nan)
    c.sleep_until(1.0)  # in the past: no effect
    assert c.now_s() == 3.0
    c.sleep_until(7.5)  # advances at once
    assert c.now_s() == 7.5


def test_sim_clock_thread_safe_advance() -> None:
    c = SimClock()

    def work() -> None:
        for _ in range(1000):
            c.advance(0.001)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert c.now_s() == pytest.approx(4.0, abs=1e-9)


def test_real_clock_monotonic_and_sleep() -> None:
    c = MonotonicClock()
    t0 = c.now_s()
    c.sleep_until(t0 + 0.02)
    t1 = c.now_s()
    assert t1 >= t0 + 0.02
    assert t1 - t0 < 2.0  # generous: a loaded machine
    c.sleep_until(t0)  # in the past: returns at once
    assert c.now_s() >= t1


def test_both_satisfy_the_protocol() -> None:
    assert isinstance(MonotonicClock(), Clock)
    assert isinstance(SimClock(), Clock)


def test_only_the_simulated_clock_says_so() -> None:
    assert SimClock().simulated and not MonotonicClock().simulated
