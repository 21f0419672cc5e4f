"""A thread's scheduler slice (``foveate.drivers.scheduling``): asked, read back, kept to
the thread that asked, refused out of range."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import pytest

from foveate.drivers import scheduling as S


def in_thread(fn: Callable[[], Any]) -> Any:
    out: list[Any] = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join(10)
    return out[0]


def _kernel_keeps_slices() -> bool:
    return bool(in_thread(lambda: S.set_thread_slice_us(200).outcome is S.SliceOutcome.APPLIED))


def test_nothing_asked_is_the_default() -> None:
    res = S.set_thread_slice_us(0)
    assert res.outcome is S.SliceOutcome.DEFAULT and res.slice_us == 0


@pytest.mark.parametrize(("asked", "held"), [(50.0, 100.0), (99.9, 100.0), (2e5, 100_000.0)])
def test_a_slice_outside_the_kernels_range_is_kept_within_it(asked: float, held: float) -> None:
    if not _kernel_keeps_slices():
        pytest.skip("this kernel keeps no slice for normal threads (Linux < 6.12)")
    res = in_thread(lambda: S.set_thread_slice_us(asked))
    assert res.outcome is S.SliceOutcome.APPLIED and res.slice_us == pytest.approx(held)


def test_a_thread_started_by_a_sliced_thread_gets_the_default() -> None:
    if not _kernel_keeps_slices():
        pytest.skip("this kernel keeps no slice for normal threads (Linux < 6.12)")
    default = in_thread(S.thread_slice_us)

    def sliced_then_child() -> tuple[float | None, float | None]:
        S.set_thread_slice_us(150)
        return S.thread_slice_us(), in_thread(S.thread_slice_us)

    own, child = in_thread(sliced_then_child)
    assert own == pytest.approx(150)
    assert child == default and child != pytest.approx(150)


def test_the_slice_is_read_back_and_kept_to_its_thread() -> None:
    if not _kernel_keeps_slices():
        pytest.skip("this kernel keeps no slice for normal threads (Linux < 6.12)")
    before = S.thread_slice_us()

    def ask() -> tuple[S.SliceResult, float | None]:
        return S.set_thread_slice_us(250), S.thread_slice_us()

    res, held = in_thread(ask)
    assert res.outcome is S.SliceOutcome.APPLIED
    assert res.slice_us == pytest.approx(250) and held == pytest.approx(250)
    assert S.thread_slice_us() == before  # the asking thread's own, not the process's


def test_a_real_time_thread_is_left_alone() -> None:
    import os

    def ask() -> S.SliceResult | None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except PermissionError:
            return None
        return S.set_thread_slice_us(300)

    res = in_thread(ask)
    if res is None:
        pytest.skip("no CAP_SYS_NICE for a SCHED_FIFO thread")
    assert res.outcome is S.SliceOutcome.IGNORED


def test_the_timer_slack_is_set_for_the_thread() -> None:
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        pytest.skip("timer slack is Linux's")

    def ask() -> tuple[bool, int]:
        ok = S.set_thread_timer_slack_ns(1000)
        pr_get_timerslack = 30
        return ok, ctypes.CDLL(None).prctl(pr_get_timerslack, 0, 0, 0, 0)

    assert in_thread(ask) == (True, 1000)
