"""Bringing a vanished bus back: a small state machine of its own, stepped between ticks.

The head closes its port's descriptor the moment the port fails, and the loop enters
FAULT (motion stops first; on a vanished bus the servos' own Bus Watchdog stops them).
:class:`Reconnector` then watches for the device path to come back — cheaply, at most
every ``poll_s`` — and, when it is there, asks the head to reconnect (open, ping and check
every id, configure). The states:

``CONNECTED``
    the link works; a lost link moves to ``WAITING`` (event ``LOST``).
``WAITING``
    the link is gone; when the device path exists and the attempt deadline has passed,
    one attempt: ``RESTORED`` (back to ``CONNECTED``) or ``FAILED`` (``BACKOFF``).
``BACKOFF``
    the last attempt failed; the next one not before an absolute deadline that doubles
    with every failure, up to ``max_backoff_s``.

A link lost again soon after it came back (a flapping cable) also delays the first
attempt, doubling per recent loss up to ``max_backoff_s``; a single unplug is retried as
soon as the device is back. Every deadline is absolute on the caller's monotonic clock.
"""

from __future__ import annotations

import enum
import logging
from collections import deque
from dataclasses import dataclass

from foveate.drivers.interfaces import Reconnectable

log = logging.getLogger(__name__)


class LinkState(enum.StrEnum):
    """Where the reconnect state machine is (the status's ``bus.link``)."""

    CONNECTED = "connected"
    WAITING = "waiting"  # gone: waiting for the device path and the attempt deadline
    BACKOFF = "backoff"  # the last attempt failed: waiting for the next deadline


class LinkEvent(enum.StrEnum):
    """What one :meth:`Reconnector.step` did (its return value, if anything)."""

    LOST = "bus_lost"
    RESTORED = "bus_restored"
    FAILED = "bus_reconnect_failed"


@dataclass(frozen=True)
class ReconnectPolicy:
    """Timings of the reconnect attempts, seconds."""

    poll_s: float = 0.05  # how often the device path is looked at
    first_backoff_s: float = 0.2  # after the first failed attempt (then doubling)
    max_backoff_s: float = 5.0
    flap_window_s: float = 60.0  # losses within this window count as flapping


class Reconnector:
    """See the module docstring. ``step(now_s)`` between ticks; read :attr:`state`,
    :attr:`message` (why the last attempt failed) and :attr:`torque_on`."""

    def __init__(self, link: Reconnectable, policy: ReconnectPolicy | None = None) -> None:
        self.link = link
        self.policy = policy or ReconnectPolicy()
        self.state = LinkState.CONNECTED if link.connected else LinkState.WAITING
        self.message: str | None = None
        self.torque_on = True  # what the reconnect restores
        self.attempts = 0
        self.losses = 0
        self._failures = 0
        self._next_attempt_s = 0.0
        self._next_poll_s = 0.0
        self._recent_losses: deque[float] = deque()

    def backoff_s(self) -> float:
        """The delay before the next attempt after the failures and losses so far."""
        p = self.policy
        n = max(self._failures, len(self._recent_losses) - 1)
        if n <= 0:
            return 0.0
        return float(min(p.max_backoff_s, p.first_backoff_s * 2.0 ** (n - 1)))

    def step(self, now_s: float) -> LinkEvent | None:
        """Advance the state machine; the event of this step, if any."""
        if self.state is LinkState.CONNECTED:
            if self.link.connected:
                return None
            return self._lost(now_s)
        if now_s < self._next_poll_s or now_s < self._next_attempt_s:
            return None
        self._next_poll_s = now_s + self.policy.poll_s
        if not self.link.device_present():
            return None
        return self._attempt(now_s)

    def _lost(self, now_s: float) -> LinkEvent:
        self.losses += 1
        self._recent_losses.append(now_s)
        while self._recent_losses and now_s - self._recent_losses[0] > self.policy.flap_window_s:
            self._recent_losses.popleft()
        self._failures = 0
        self.state = LinkState.WAITING
        self._next_attempt_s = now_s + self.backoff_s()
        self._next_poll_s = now_s
        self.message = None
        log.warning("bus link lost; waiting for the device to return")
        return LinkEvent.LOST

    def _attempt(self, now_s: float) -> LinkEvent:
        self.attempts += 1
        try:
            self.link.reconnect(self.torque_on)
        except (ConnectionError, ValueError, OSError) as exc:
            self._failures += 1
            self.state = LinkState.BACKOFF
            self.message = str(exc)
            self._next_attempt_s = now_s + self.backoff_s()
            log.warning(
                "bus reconnect attempt %d failed (%s); next in %.2f s",
                self.attempts,
                exc,
                self._next_attempt_s - now_s,
            )
            return LinkEvent.FAILED
        self._failures = 0
        self.state = LinkState.CONNECTED
        self.message = None
        log.info("bus link restored")
        return LinkEvent.RESTORED
