"""Simulated time that tests and the scoreboard drive.

Every time-dependent part of the mock plant reads time through the project's one
:class:`~foveate.drivers.interfaces.Clock` protocol, so that the same code runs against
wall-clock time (:class:`~foveate.drivers.interfaces.MonotonicClock`) or against a
simulated time that only moves when told to (:class:`SimClock`). With a :class:`SimClock`
a jump of 10 s costs nothing and the result is exactly reproducible.
"""

from __future__ import annotations

import logging
import math
import threading

from foveate.control.errors import FoveateError

logger = logging.getLogger(__name__)

__all__ = ["ClockError", "SimClock"]


class ClockError(FoveateError, ValueError):
    """An invalid clock operation (a time that is not finite, or going backwards)."""


class SimClock:
    """Simulated time: starts at ``start_s`` and moves only through :meth:`advance`/:meth:`set`.

    Time never goes backwards. The clock is thread-safe (a lock guards the value), so a
    transport thread and a test thread can share it.
    """

    simulated = True

    def __init__(self, start_s: float = 0.0) -> None:
        if not math.isfinite(start_s):
            raise ClockError(f"SimClock start time must be finite, got {start_s!r}")
        self._t_s = float(start_s)
        self._lock = threading.Lock()

    def now_s(self) -> float:
        """Current simulated time in seconds."""
        with self._lock:
            return self._t_s

    def advance(self, dt_s: float) -> float:
        """Move time forward by ``dt_s`` (≥ 0) seconds; returns the new time."""
        if not math.isfinite(dt_s) or dt_s < 0.0:
            raise ClockError(f"SimClock.advance needs a finite dt_s >= 0, got {dt_s!r}")
        with self._lock:
            self._t_s += dt_s
            return self._t_s

    def set(self, t_s: float) -> None:
        """Jump to absolute time ``t_s``, which must not be earlier than the current time."""
        if not math.isfinite(t_s):
            raise ClockError(f"SimClock.set needs a finite time, got {t_s!r}")
        with self._lock:
            if t_s < self._t_s:
                raise ClockError(
                    f"SimClock cannot go backwards: now {self._t_s!r} s, asked {t_s!r} s"
                )
            self._t_s = float(t_s)

    def sleep_until(self, t_s: float) -> None:
        """Advance immediately to ``t_s`` if it is in the future (never blocks)."""
        if not math.isfinite(t_s):
            raise ClockError(f"SimClock.sleep_until needs a finite time, got {t_s!r}")
        with self._lock:
            if t_s > self._t_s:
                self._t_s = float(t_s)

    def __repr__(self) -> str:
        return f"SimClock(t_s={self.now_s()!r})"
