"""sd_notify against a real AF_UNIX datagram socket, the loop watchdog, journald logging."""

from __future__ import annotations

import io
import itertools
import logging
import os
import re
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from foveate.daemon.io.logs import JournalFormatter, setup_logging, syslog_priority, under_journald
from foveate.daemon.io.systemd import LoopWatchdog, Notifier, watchdog_interval_s

_counter = itertools.count()


class FakeSystemd:
    """The receiving end of ``NOTIFY_SOCKET``: a bound AF_UNIX SOCK_DGRAM socket."""

    def __init__(self, address: str) -> None:
        self.address = address
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind("\0" + address[1:] if address.startswith("@") else address)
        self.sock.settimeout(0.05)
        self.received: list[tuple[float, str]] = []

    def drain(self, duration_s: float = 0.0) -> list[str]:
        """Collect datagrams for ``duration_s`` (at least what is already queued)."""
        end = time.monotonic() + duration_s
        out: list[str] = []
        while True:
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                if time.monotonic() >= end:
                    return out
                continue
            msg = data.decode()
            self.received.append((time.monotonic(), msg))
            out.append(msg)

    def wait_for(self, predicate: str, timeout_s: float = 5.0) -> list[str]:
        """Collect until a datagram containing ``predicate`` arrives."""
        end = time.monotonic() + timeout_s
        out: list[str] = []
        while time.monotonic() < end:
            got = self.drain(0.0)
            out += got
            if any(predicate in m for m in got):
                return out
        raise AssertionError(f"no {predicate!r} within {timeout_s} s; got {out}")

    def close(self) -> None:
        self.sock.close()


@pytest.fixture(params=["path", "abstract"])
def fake_systemd(request: pytest.FixtureRequest) -> Iterator[FakeSystemd]:
    if request.param == "path":
        d = tempfile.mkdtemp(prefix="fv-notify-", dir="/tmp")  # AF_UNIX paths are short
        address = os.path.join(d, "notify")
    else:
        d = None
        address = f"@foveate-test-{os.getpid()}-{next(_counter)}"
    fake = FakeSystemd(address)
    yield fake
    fake.close()
    if d is not None:
        os.unlink(address)
        os.rmdir(d)


def test_notify_sequence(fake_systemd: FakeSystemd) -> None:
    n = Notifier.from_env({"NOTIFY_SOCKET": fake_systemd.address})
    assert n.enabled
    assert n.ready(status="connecting the head")
    assert n.status("tracking\n 2 axes")
    assert n.watchdog()
    assert n.stopping()
    got = fake_systemd.drain(0.2)
    assert got == [
        "READY=1\nSTATUS=connecting the head",
        "STATUS=tracking 2 axes",
        "WATCHDOG=1",
        "STOPPING=1",
    ]
    assert n.reloading()
    (reload_msg,) = fake_systemd.drain(0.2)
    lines = reload_msg.split("\n")
    assert lines[0] == "RELOADING=1"
    usec = int(lines[1].removeprefix("MONOTONIC_USEC="))
    assert abs(usec / 1e6 - time.monotonic()) < 5.0
    n.close()
    assert not n.status("after close")


def test_notifier_is_a_no_op_without_notify_socket() -> None:
    n = Notifier.from_env({})
    assert not n.enabled
    assert not n.ready() and not n.watchdog() and not n.stopping() and not n.status("x")
    assert not Notifier.from_env({"NOTIFY_SOCKET": "/tmp/x"}, enabled=False).enabled
    # Not an address systemd would give: disabled rather than failing later.
    assert not Notifier("relative/path").enabled


def test_unreachable_socket_fails_quietly(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    n = Notifier(str(tmp_path / "nobody-listens"))
    with caplog.at_level(logging.WARNING, logger="foveate.daemon.io.systemd"):
        assert not any([n.watchdog() for _ in range(5)])
    assert len([r for r in caplog.records if "cannot notify" in r.getMessage()]) == 1


def test_watchdog_interval_parsing() -> None:
    me = os.getpid()
    assert watchdog_interval_s({}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000"}) == pytest.approx(2.0)
    assert watchdog_interval_s({"WATCHDOG_USEC": "1500", "WATCHDOG_PID": str(me)}) == (
        pytest.approx(0.0015)
    )
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(me + 1)}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "12"}, pid=12) == (
        pytest.approx(2.0)
    )
    for bad in ("", "0", "-5", "2s", "1e6"):
        assert watchdog_interval_s({"WATCHDOG_USEC": bad}) is None, bad
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "x"}) is None


class RecordingNotifier(Notifier):
    def __init__(self) -> None:
        super().__init__(None)
        self.messages: list[tuple[str, ...]] = []

    @property
    def enabled(self) -> bool:
        return True

    def notify(self, *assignments: str) -> bool:
        self.messages.append(assignments)
        return True


def test_watchdog_schedule_on_a_simulated_clock() -> None:
    """Pings every half interval without drift while ticks advance; none while stalled."""
    n = RecordingNotifier()
    now = [0.0]
    wd = LoopWatchdog(n, 2.0, status_fn=lambda: "ok", clock=lambda: now[0])
    ping_times: list[float] = []
    ticks = 0
    for step in range(2001):  # 20 s polled every 10 ms, ticking at 200 Hz until t = 10 s
        now[0] = step * 0.01
        if now[0] < 10.0:
            ticks += 2
            wd.feed(ticks)
        before = len(n.messages)
        wd.poll()
        if ("WATCHDOG=1",) in n.messages[before:]:
            ping_times.append(now[0])
    running = [t for t in ping_times if t < 10.0]
    assert running == pytest.approx([float(k) for k in range(10)], abs=0.011)
    # The loop stopped ticking at 10 s: at most the ping covering the last ticks, then none.
    assert [t for t in ping_times if t >= 10.0] in ([], [pytest.approx(10.0, abs=0.011)])
    stalled = [m for m in n.messages if m[0].startswith("STATUS=control loop stalled")]
    assert len(stalled) == 1
    assert wd.missed >= 9  # one withheld ping per second while stalled
    statuses = [m for m in n.messages if m == ("STATUS=ok",)]
    assert 9 <= len(statuses) <= 11  # ~1 Hz while running, none while stalled


def test_status_lines_without_a_watchdog() -> None:
    """No WATCHDOG_USEC: no pings, status lines only; a summary not ready yet is retried."""
    n = RecordingNotifier()
    now = [0.0]
    summary: list[str | None] = [None]
    wd = LoopWatchdog(n, None, status_fn=lambda: summary[0], clock=lambda: now[0])
    wd.poll()
    assert n.messages == []
    now[0], summary[0] = 0.1, "first"
    wd.poll()  # sent at once, not a period after the empty attempt
    now[0] = 0.5
    wd.poll()
    now[0], summary[0] = 1.1, "second"
    wd.poll()
    assert n.messages == [("STATUS=first",), ("STATUS=second",)]


def test_watchdog_rejects_a_bad_interval() -> None:
    with pytest.raises(ValueError, match="positive"):
        LoopWatchdog(RecordingNotifier(), 0.0)


def test_watchdog_thread_pings_only_while_the_loop_progresses(
    fake_systemd: FakeSystemd,
) -> None:
    n = Notifier(fake_systemd.address)
    interval_s = 0.2  # pings every 0.1 s
    wd = LoopWatchdog(n, interval_s, status_fn=lambda: "tracking", status_period_s=0.25)
    ticking = threading.Event()
    ticking.set()
    done = threading.Event()

    def loop() -> None:
        tick = 0
        while not done.is_set():
            if ticking.is_set():
                tick += 1
                wd.feed(tick)
            time.sleep(0.005)

    t = threading.Thread(target=loop, daemon=True)
    t.start()
    wd.start()
    try:
        got = fake_systemd.drain(1.0)
        pings = got.count("WATCHDOG=1")
        assert 5 <= pings <= 13, got  # nominally 10
        assert got.count("STATUS=tracking") >= 2
        # The loop hangs: after at most one ping in flight, the pings stop.
        ticking.clear()
        fake_systemd.drain(0.35)
        hung = fake_systemd.drain(0.6)
        assert "WATCHDOG=1" not in hung, hung
        assert any(m.startswith("STATUS=control loop stalled") for _, m in fake_systemd.received)
        assert wd.missed > 0
        # It recovers: pings resume.
        ticking.set()
        fake_systemd.wait_for("WATCHDOG=1", timeout_s=3.0)
    finally:
        wd.stop()
        done.set()
        t.join()
    assert n.stopping()
    assert fake_systemd.wait_for("STOPPING=1")


def test_watchdog_thread_not_started_without_notify_socket() -> None:
    wd = LoopWatchdog(Notifier(None), 2.0)
    wd.start()
    assert wd._thread is None
    wd.stop()


# -- logging ----------------------------------------------------------------------------


@pytest.fixture
def restore_logging() -> Iterator[None]:
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for h in list(root.handlers):
        root.removeHandler(h)
    for h in handlers:
        root.addHandler(h)
    root.setLevel(level)


def _emit_all(name: str = "foveate.test") -> None:
    lg = logging.getLogger(name)
    lg.debug("debug %d", 7)
    lg.info("info")
    lg.warning("warn")
    lg.error("error")


@pytest.mark.usefixtures("restore_logging")
def test_journald_format_has_priorities_and_no_timestamps() -> None:
    out = io.StringIO()
    assert setup_logging(2, stream=out, journald=True)
    _emit_all()
    lines = out.getvalue().splitlines()
    assert lines == [
        "<7>foveate.test: debug 7",
        "<6>foveate.test: info",
        "<4>foveate.test: warn",
        "<3>foveate.test: error",
    ]


@pytest.mark.usefixtures("restore_logging")
def test_terminal_format_has_time_and_level() -> None:
    out = io.StringIO()
    assert not setup_logging(0, stream=out)  # a StringIO is not the journal
    _emit_all()
    lines = out.getvalue().splitlines()
    assert len(lines) == 2  # WARNING and above at verbosity 0
    stamp = r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d{3}"
    assert re.fullmatch(stamp + " WARNING foveate\\.test: warn", lines[0]), lines[0]
    assert re.fullmatch(stamp + " ERROR foveate\\.test: error", lines[1]), lines[1]


def test_multiline_records_keep_their_priority() -> None:
    fmt = JournalFormatter()
    try:
        raise RuntimeError("boom")
    except RuntimeError:
        rec = logging.LogRecord("x", logging.ERROR, __file__, 1, "failed\nsecond", None, None)
        rec.exc_info = sys.exc_info()
    lines = fmt.format(rec).splitlines()
    assert len(lines) > 3
    assert all(line.startswith("<3>") for line in lines)
    assert lines[0] == "<3>x: failed" and lines[-1] == "<3>RuntimeError: boom"
    assert [syslog_priority(lv) for lv in (50, 40, 35, 30, 20, 15, 10, 1)] == [
        2, 3, 4, 4, 6, 7, 7, 7,
    ]  # fmt: skip


def test_journal_stream_detection(tmp_path: Path) -> None:
    with open(tmp_path / "a", "w") as a, open(tmp_path / "b", "w") as b:
        st = os.fstat(a.fileno())
        env = {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"}
        assert under_journald(a, env)
        assert not under_journald(b, env)  # stderr redirected elsewhere since
        assert not under_journald(a, {})
        assert not under_journald(a, {"JOURNAL_STREAM": "garbage"})
        assert not under_journald(io.StringIO(), env)


@pytest.mark.usefixtures("restore_logging")
def test_setup_logging_detects_the_journal(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with open(tmp_path / "journal", "w") as f:
        st = os.fstat(f.fileno())
        monkeypatch.setenv("JOURNAL_STREAM", f"{st.st_dev}:{st.st_ino}")
        assert setup_logging(0, stream=f)
        _emit_all()
        f.flush()
        text = (tmp_path / "journal").read_text()
    # Under journald INFO is logged at verbosity 0.
    assert text.splitlines() == [
        "<6>foveate.test: info",
        "<4>foveate.test: warn",
        "<3>foveate.test: error",
    ]
