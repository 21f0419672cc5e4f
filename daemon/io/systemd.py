"""systemd integration: the ``sd_notify`` protocol and a loop-progress watchdog.

:class:`Notifier` speaks the notify protocol without libsystemd: newline-separated
``KEY=VALUE`` assignments in one datagram, sent with ``sendto`` on an ``AF_UNIX``
``SOCK_DGRAM`` socket to the address in ``NOTIFY_SOCKET`` (a filesystem path, or
``@name`` for an abstract socket). When the variable is unset (not started by systemd, or
``Type=`` is not ``notify``) every call is a cheap no-op that returns ``False``.

:class:`LoopWatchdog` keeps systemd's watchdog (``WatchdogSec=``) fed **only while the
control loop makes progress**: the loop feeds it its tick count (:meth:`LoopWatchdog.feed`,
one integer store per tick); a background thread (or the loop's slack callback, through
:meth:`LoopWatchdog.poll`) sends ``WATCHDOG=1`` every half interval provided the count has
advanced since the previous ping. A hung loop stops the pings and systemd kills and
restarts the service. About once a second it also sends a one-line ``STATUS=`` summary
(shown by ``systemctl status``).
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Callable, Mapping

log = logging.getLogger(__name__)

#: The longest ``STATUS=`` text sent (systemd shows one line; keep datagrams small).
MAX_STATUS_CHARS = 400


def _address(value: str) -> str:
    """``NOTIFY_SOCKET`` as a ``sendto`` address (``@name`` -> abstract ``\\0name``)."""
    if value.startswith("@"):
        return "\0" + value[1:]
    return value


class Notifier:
    """A ``sd_notify`` client. ``socket_path`` ``None`` makes a disabled (no-op) notifier.

    Use :meth:`from_env` to read ``NOTIFY_SOCKET``. Sending is thread-safe and never
    raises: a failed send is logged once and reported as ``False``.
    """

    def __init__(self, socket_path: str | None) -> None:
        self.socket_path = socket_path or None
        self._sock: socket.socket | None = None
        self._warned = False
        self.sent = 0
        if self.socket_path is not None:
            if not (self.socket_path.startswith("/") or self.socket_path.startswith("@")):
                log.warning(
                    "NOTIFY_SOCKET=%r is neither a path nor an @abstract socket; "
                    "systemd notifications disabled",
                    self.socket_path,
                )
                self.socket_path = None
            else:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)

    @classmethod
    def from_env(
        cls, env: Mapping[str, str] | None = None, *, enabled: bool = True, unset: bool = False
    ) -> Notifier:
        """A notifier for ``NOTIFY_SOCKET`` (no-op when unset or ``enabled`` is False).

        ``unset=True`` removes the variable from ``os.environ`` so that child processes
        do not inherit it.
        """
        environ = os.environ if env is None else env
        path = environ.get("NOTIFY_SOCKET") if enabled else None
        if unset and env is None:
            os.environ.pop("NOTIFY_SOCKET", None)
        return cls(path)

    @property
    def enabled(self) -> bool:
        """True when notifications are actually sent."""
        return self._sock is not None

    def notify(self, *assignments: str) -> bool:
        """Send ``KEY=VALUE`` assignments in one datagram; True if it was sent."""
        if self._sock is None or self.socket_path is None:
            return False
        data = "\n".join(assignments).encode("utf-8", "replace")
        try:
            self._sock.sendto(data, _address(self.socket_path))
        except OSError as exc:
            if not self._warned:
                self._warned = True
                log.warning("cannot notify systemd on %s: %s", self.socket_path, exc)
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        """``READY=1``: start-up finished (optionally with a ``STATUS=`` text)."""
        extra = () if status is None else (_status_line(status),)
        return self.notify("READY=1", *extra)

    def status(self, text: str) -> bool:
        """``STATUS=text`` (one line, shown by ``systemctl status``)."""
        return self.notify(_status_line(text))

    def stopping(self, status: str | None = None) -> bool:
        """``STOPPING=1``: the service is shutting down."""
        extra = () if status is None else (_status_line(status),)
        return self.notify("STOPPING=1", *extra)

    def reloading(self) -> bool:
        """``RELOADING=1`` with the ``MONOTONIC_USEC`` timestamp; send :meth:`ready` after."""
        return self.notify("RELOADING=1", f"MONOTONIC_USEC={time.monotonic_ns() // 1000}")

    def watchdog(self) -> bool:
        """``WATCHDOG=1``: one keep-alive ping."""
        return self.notify("WATCHDOG=1")

    def extend_timeout(self, timeout_s: float) -> bool:
        """``EXTEND_TIMEOUT_USEC``: ask for more time to start or stop (slow hardware)."""
        return self.notify(f"EXTEND_TIMEOUT_USEC={max(1, round(timeout_s * 1e6))}")

    def close(self) -> None:
        """Release the socket (further calls are no-ops)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _status_line(text: str) -> str:
    one = " ".join(text.split())
    return "STATUS=" + one[:MAX_STATUS_CHARS]


def watchdog_interval_s(
    env: Mapping[str, str] | None = None, pid: int | None = None
) -> float | None:
    """systemd's watchdog timeout from ``WATCHDOG_USEC``, in seconds; None if disabled.

    ``WATCHDOG_PID``, when set, must be this process (``pid``, default ``os.getpid()``):
    the variable was otherwise inherited from a parent that is the one being watched.
    An unparsable or non-positive value disables the watchdog (with a warning).
    """
    environ = os.environ if env is None else env
    raw = environ.get("WATCHDOG_USEC")
    if raw is None or raw == "":
        return None
    want_pid = environ.get("WATCHDOG_PID")
    if want_pid:
        try:
            if int(want_pid) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            log.warning("WATCHDOG_PID=%r is not a process id; watchdog disabled", want_pid)
            return None
    try:
        usec = int(raw)
    except ValueError:
        log.warning("WATCHDOG_USEC=%r is not an integer; watchdog disabled", raw)
        return None
    if usec <= 0:
        log.warning("WATCHDOG_USEC=%r is not positive; watchdog disabled", raw)
        return None
    return usec / 1e6


class LoopWatchdog:
    """Pings ``WATCHDOG=1`` while the loop progresses; ``STATUS=`` about once a second.

    ``interval_s`` is systemd's watchdog timeout (:func:`watchdog_interval_s`); pings go
    out every ``interval_s / 2``, each only if the tick count given to :meth:`feed` has
    advanced since the previous ping. ``None`` disables the pings (status lines are still
    sent). ``status_fn`` returns the current one-line summary (or None to skip); it is
    called from the thread that runs :meth:`poll` and must only read.

    Either call :meth:`start` (a daemon thread polls) or call :meth:`poll` yourself, for
    example from the loop's slack callback. ``clock`` is for tests.
    """

    def __init__(
        self,
        notifier: Notifier,
        interval_s: float | None,
        *,
        status_fn: Callable[[], str | None] | None = None,
        status_period_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if interval_s is not None and not interval_s > 0:
            raise ValueError(f"watchdog interval must be positive, got {interval_s!r} s")
        self.notifier = notifier
        self.interval_s = interval_s
        self.ping_period_s = None if interval_s is None else interval_s / 2.0
        self.status_fn = status_fn
        self.status_period_s = status_period_s
        self.clock = clock
        self._ticks = 0
        self._ticks_at_ping: int | None = None
        self._last_ping_s: float | None = None
        self._last_status_s: float | None = None
        self._stalled = False
        self.pings = 0
        self.missed = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @property
    def active(self) -> bool:
        """True when there is anything to send (an enabled notifier)."""
        return self.notifier.enabled

    def feed(self, ticks: int) -> None:
        """Record the loop's (monotonically increasing) tick count. Cheap: call every tick."""
        self._ticks = ticks

    def poll(self, now_s: float | None = None) -> None:
        """Send what is due: a ping if the loop progressed, a status line once a period."""
        with self._lock:
            now = self.clock() if now_s is None else now_s
            ticks = self._ticks
            period = self.ping_period_s
            last = self._last_ping_s
            if period is not None and (last is None or now - last >= period):
                # Keep the schedule (no drift from the polling granularity) unless far behind.
                self._last_ping_s = (
                    now if last is None or now - last > 2 * period else last + period
                )
                if self._ticks_at_ping is None or ticks > self._ticks_at_ping:
                    self._ticks_at_ping = ticks
                    if self._stalled:
                        self._stalled = False
                        log.warning("control loop progressing again (tick %d)", ticks)
                    if self.notifier.watchdog():
                        self.pings += 1
                else:
                    self.missed += 1
                    if not self._stalled:
                        self._stalled = True
                        log.error(
                            "control loop stalled at tick %d: withholding the systemd "
                            "watchdog ping",
                            ticks,
                        )
                        self.notifier.status(f"control loop stalled at tick {ticks}")
            last_status = self._last_status_s
            if (
                self.status_fn is not None
                and not self._stalled
                and (last_status is None or now - last_status >= self.status_period_s)
            ):
                try:
                    text = self.status_fn()
                except Exception as exc:  # noqa: BLE001 - a status line is best effort
                    log.debug("status line failed: %s", exc)
                    text = None
                if text:  # nothing yet: ask again at the next poll
                    self._last_status_s = now
                    self.notifier.status(text)

    def _period_s(self) -> float:
        periods = [self.status_period_s] if self.status_fn is not None else []
        if self.ping_period_s is not None:
            periods.append(self.ping_period_s)
        # Wake a few times per period so that jitter does not add up to a missed timeout.
        return max(0.005, min(periods, default=1.0) / 4.0)

    def start(self) -> None:
        """Poll from a daemon thread until :meth:`stop` (no thread if nothing is sent)."""
        if self._thread is not None or not self.active:
            return
        if self.ping_period_s is None and self.status_fn is None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sd-watchdog", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period = self._period_s()
        while not self._stop.wait(period):
            self.poll()

    def stop(self) -> None:
        """Stop the polling thread (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
