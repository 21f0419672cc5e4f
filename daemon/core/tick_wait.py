"""Waiting for the next tick: its deadline, or a fresh detection if that comes first.

The loop ticks on a fixed schedule (``t0 + k · period``). A detection that lands between
two deadlines would wait up to a whole period for the next one (2.5 ms on average at
200 Hz) before its command goes out. With :class:`TickWait` built ``early=True`` (on the
real clock with threaded perception: ``loop.wake_on_detection``), the loop's sleep also
ends when :class:`~foveate.daemon.core.perception.Perception` posts a result: the tick the
loop was waiting for runs at once, and the schedule goes on from the deadline after it.
The tick is *brought forward*, never added, by at most one period (the wait for deadline
``t_k`` ends early only after ``t_(k-1)``), never to within half a period of the tick
before it, and only when that gains at least :data:`MIN_GAIN_S`: however fast detections
come, the loop keeps its rate, bus traffic and CPU, and two ticks are between half a
period and two periods apart.

:meth:`TickWait.wait` returns the time the tick was due: the deadline, or for a tick
brought forward the time the result was posted (or the wait could first end, when it was
posted before), never later than the deadline, so that the loop's lateness is measured
against what woke it.
"""

from __future__ import annotations

import logging
import math
import select
import time

from foveate.daemon.core.perception import Perception
from foveate.drivers.interfaces import Clock

log = logging.getLogger(__name__)

#: A tick is brought forward only by this much or more: a detection that lands later waits
#: for the deadline. At 500 Hz (half a period of spacing, 1 ms, and this) none is: there
#: the gain is small and the ticks it would bring forward run beside the frame's
#: hand-over (measured: lateness p99 ×1.3 at 500 Hz / 4 Mbps, no latency gained).
MIN_GAIN_S = 0.001


class TickWait:
    """Sleeps until a deadline, or (``early``) until a detection is posted."""

    def __init__(
        self, clock: Clock, perception: Perception, *, period_s: float, early: bool
    ) -> None:
        self.clock = clock
        self.period_s = period_s
        self.perception = perception
        self.early = early and perception.threaded and not clock.simulated
        self._fd = perception.wake_fd() if self.early else -1
        self._last_s = -math.inf  # when the last tick started

    def wait(self, deadline_s: float) -> float:
        """Return at ``deadline_s``, or earlier when a result is posted (``early``); the
        time the tick was due (see the module docstring)."""
        due_s = self._brought_forward(deadline_s) if self.early else None
        if due_s is None:
            self.clock.sleep_until(deadline_s)
            due_s = deadline_s
        if self.early:
            self._last_s = time.monotonic()  # the tick starts now
        return due_s

    def _brought_forward(self, deadline_s: float) -> float | None:
        """Wait for a result until it is too late to gain :data:`MIN_GAIN_S`; the time the
        tick is due if one came, else None. The real clock (``early`` is off on a simulated
        one): monotonic time directly."""
        # One tick per period, and never within half a period of the last one (two
        # readings of the servos that close apart say nothing about their acceleration).
        earliest_s = max(
            time.monotonic(), deadline_s - self.period_s, self._last_s + 0.5 * self.period_s
        )
        last_s = deadline_s - MIN_GAIN_S
        if earliest_s >= last_s:
            return None
        self.clock.sleep_until(earliest_s)
        remaining_s = last_s - time.monotonic()
        if remaining_s <= 0.0:
            return None
        try:
            ready, _, _ = select.select((self._fd,), (), (), remaining_s)
        except (OSError, ValueError) as exc:  # the perception closed under the loop
            log.warning("waking on detections stopped (%s): ticking on deadlines only", exc)
            self.early = False
            return None
        if not ready:
            return None
        # Due when the result was posted (or when the wait may first end), never after the
        # deadline: a wake-up late past it is late by as much as any other.
        return min(deadline_s, max(earliest_s, self.perception.posted_s))
