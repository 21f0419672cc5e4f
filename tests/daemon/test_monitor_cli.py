"""``foveate monitor`` against a real PUB socket, and its panel as a pure function."""

from __future__ import annotations

import io
import json
import math
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import zmq

from foveate.daemon.cli import main as cli
from foveate.daemon.cli import monitor as monitor_cli
from foveate.daemon.cli.monitor import MonitorState, ReceivedEvent, render_panel
from foveate.daemon.io.reporter import one_line
from foveate.daemon.io.status import schema

GARBAGE: list[list[bytes]] = [
    [b"status", b"{not json"],
    [b"status", b"[1, 2]"],
    [b"status", json.dumps({"schema": "foveate.status/1", "seq": 1}).encode()],
    [b"status", b"\xff\xfe"],
    [b"status"],
    [b"event", b'{"no": "kind"}'],
    [b"status", b"{}", b"extra"],
]


def status_msg(
    seq: int, *, state: str = "PURSUIT", faults: list[str] | None = None
) -> dict[str, Any]:
    """A complete status message (valid against ``status.schema.json``)."""
    return {
        "schema": "foveate.status/1",
        "seq": seq,
        "t_mono_ns": 1_000_000 * seq,
        "state": state,
        "controller": "exact",
        "rig": "pan_tilt",
        "theta_rad": [0.1 + 0.01 * seq, -0.2],
        "theta_dot_rad_s": [0.5, -0.25],
        "target_px": [330.0, 250.5],
        "desired_px": [320.0, 240.0],
        "error_px": 14.5 + seq,
        "delta_rad": [0.01, -0.02],
        "command": {"mode": "position", "q_rad": [0.1, -0.2]},
        "loop": {
            "hz": 199.5,
            "lateness_p99_us": 130.0,
            "compute_p99_us": 80.0,
            "overruns": 2,
            "ticks": 1000 + seq,
        },
        "bus": {"errors": 3, "by_kind": {"timeout": 3}},
        "faults": faults or [],
        "camera": {"frames": 10, "stale_frames": 0, "repeated_frames": 0},
        "status_dropped": 0,
    }


EVENT = {
    "schema": "foveate.event/1",
    "kind": "state",
    "t_mono_ns": 5,
    "old": "SACCADE",
    "new": "PURSUIT",
    "reason": "converged",
}


class Publisher:
    """Publishes garbage, an event and a fresh status every ``period_s`` until stopped."""

    def __init__(self, period_s: float = 0.02) -> None:
        self.ctx: zmq.Context[Any] = zmq.Context()
        self.sock = self.ctx.socket(zmq.PUB)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.bind("tcp://127.0.0.1:*")
        self.endpoint = self.sock.getsockopt_string(zmq.LAST_ENDPOINT)
        self.period_s = period_s
        self.paused = threading.Event()
        self.sent: dict[int, dict[str, Any]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        seq = 0
        while not self._stop.is_set():
            if self.paused.is_set():  # gone quiet, socket still open
                self._stop.wait(self.period_s)
                continue
            for frames in GARBAGE:
                self.sock.send_multipart(frames)
            self.sock.send_multipart([b"event", json.dumps(EVENT).encode()])
            msg = status_msg(seq)
            self.sent[seq] = msg
            data = json.dumps(msg).encode()
            self.sock.send_multipart([b"status", data])
            self.sock.send_multipart([b"snapshot", data])  # same seq: shown once
            seq += 1
            self._stop.wait(self.period_s)

    def __enter__(self) -> Publisher:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.sock.close(linger=0)
        self.ctx.term()


@pytest.fixture
def with_monitor(monkeypatch: pytest.MonkeyPatch) -> None:
    """``monitor`` is registered in the ``foveate`` command line."""
    assert ("monitor", "foveate.daemon.cli.monitor") in cli.SUBCOMMANDS


@pytest.fixture
def publisher() -> Iterator[Publisher]:
    with Publisher() as pub:
        yield pub


def test_test_messages_are_schema_valid() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    for seq in (0, 5):
        jsonschema.validate(status_msg(seq, faults=["bus"]), schema())


def test_plain_mode_prints_statuses_and_events_and_skips_garbage(
    publisher: Publisher, capsys: pytest.CaptureFixture[str]
) -> None:
    out = io.StringIO()
    code = monitor_cli.monitor(publisher.endpoint, out=out, plain=True, count=4)
    assert code == 0
    lines = out.getvalue().splitlines()
    status_lines = [ln for ln in lines if " event " not in ln]
    event_lines = [ln for ln in lines if " event " in ln]
    assert len(status_lines) == 4
    sent_lines = {one_line(m): seq for seq, m in list(publisher.sent.items())}
    seqs = [sent_lines[ln] for ln in status_lines]  # KeyError: a line no message produced
    assert seqs == sorted(set(seqs))  # each once, in order (snapshots not repeated)
    assert event_lines and all("SACCADE → PURSUIT (converged)" in ln for ln in event_lines)
    assert "malformed" in capsys.readouterr().err


def test_once_through_the_command_line(
    with_monitor: None, publisher: Publisher, capsys: pytest.CaptureFixture[str]
) -> None:
    code = cli.main(["monitor", publisher.endpoint, "--once", "--timeout", "10"])
    assert code == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1
    assert out[0] in {one_line(m) for m in list(publisher.sent.values())}


def test_once_json(
    with_monitor: None, publisher: Publisher, capsys: pytest.CaptureFixture[str]
) -> None:
    code = cli.main(["monitor", publisher.endpoint, "--once", "--json"])
    assert code == 0
    msg = json.loads(capsys.readouterr().out)
    assert msg == publisher.sent[msg["seq"]]


def test_once_exits_69_when_nothing_arrives(
    with_monitor: None, capsys: pytest.CaptureFixture[str]
) -> None:
    ctx: zmq.Context[Any] = zmq.Context()
    silent = ctx.socket(zmq.PUB)
    silent.setsockopt(zmq.LINGER, 0)
    silent.bind("tcp://127.0.0.1:*")
    endpoint = silent.getsockopt_string(zmq.LAST_ENDPOINT)
    try:
        t0 = time.monotonic()
        code = cli.main(["monitor", endpoint, "--once", "--timeout", "0.3"])
        elapsed = time.monotonic() - t0
    finally:
        silent.close(linger=0)
        ctx.term()
    assert code == monitor_cli.EX_UNAVAILABLE
    assert 0.25 <= elapsed < 5.0
    captured = capsys.readouterr()
    assert captured.out == ""
    assert endpoint in captured.err


def test_ctrl_c_exits_0_and_restores_the_cursor(publisher: Publisher) -> None:
    calls = 0

    def clock() -> float:
        nonlocal calls
        calls += 1
        if calls > 30:
            raise KeyboardInterrupt
        return time.monotonic()

    out = io.StringIO()
    code = monitor_cli.monitor(publisher.endpoint, out=out, plain=False, clock=clock)
    assert code == 0
    text = out.getvalue()
    assert text.startswith("\x1b[?25l") and text.endswith("\x1b[?25h")
    assert "\x1b[H" in text and "foveate monitor" in text


def test_parse_message_accepts_valid_and_rejects_garbage() -> None:
    topic, payload = monitor_cli.parse_message([b"status", json.dumps(status_msg(3)).encode()])
    assert (topic, payload["seq"]) == ("status", 3)
    assert monitor_cli.parse_message([b"event", json.dumps(EVENT).encode()])[1] == EVENT
    bad_state = dict(status_msg(1), state="DANCING")
    bad_theta = dict(status_msg(1), theta_rad=["a"])
    for frames in [
        *GARBAGE,
        [b"other", json.dumps(status_msg(1)).encode()],
        [b"status", json.dumps(bad_state).encode()],
        [b"status", json.dumps(bad_theta).encode()],
    ]:
        with pytest.raises(monitor_cli.MalformedMessageError):
            monitor_cli.parse_message(frames)


# --------------------------------------------------------------------------- the panel


def _state_with(msg: dict[str, Any] | None, *, at_s: float = 100.0) -> MonitorState:
    state = MonitorState(endpoint="tcp://127.0.0.1:1", started_mono_s=90.0)
    if msg is not None:
        state.update("status", msg, at_s, 0.0)
    return state


def test_panel_shows_the_status_fields() -> None:
    msg = status_msg(2)
    panel = render_panel(_state_with(msg), 100.2, color=False)
    assert "\x1b" not in panel
    assert "PURSUIT" in panel and "controller exact" in panel
    assert f"{msg['error_px']:.2f} px" in panel
    for q, qd in zip(msg["theta_rad"], msg["theta_dot_rad_s"], strict=True):
        assert f"{math.degrees(q):+.2f}°" in panel
        assert f"{math.degrees(qd):+.1f}°/s" in panel
    assert "199.5 Hz" in panel and "130 µs" in panel and "overruns 2" in panel
    assert "errors 3 (timeout 3)" in panel
    assert "faults     none" in panel
    assert "no status for" not in panel


def test_panel_colours_state_and_faults() -> None:
    ok = render_panel(_state_with(status_msg(1)), 100.0, color=True)
    assert "\x1b[32mPURSUIT" in ok
    bad = render_panel(
        _state_with(status_msg(1, state="FAULT", faults=["servo 2 overheating"])), 100.0
    )
    assert "\x1b[1;31mFAULT" in bad
    assert "\x1b[31mservo 2 overheating" in bad


def test_panel_reports_a_quiet_stream() -> None:
    state = _state_with(status_msg(1), at_s=100.0)
    assert "no status for 3 s" in render_panel(state, 103.2, color=False)
    waiting = render_panel(_state_with(None), 97.0, color=False)
    assert "waiting for status" in waiting and "7 s" in waiting


def test_panel_keeps_the_last_five_events_with_times() -> None:
    state = _state_with(status_msg(1))
    base_wall_s = time.mktime((2026, 1, 2, 10, 20, 0, 0, 0, -1))
    for i in range(7):
        ev = {"schema": "foveate.event/1", "kind": "controller", "controller": f"c{i}"}
        state.update("event", ev, 100.0, base_wall_s + i)
    state.malformed = 4
    panel = render_panel(state, 100.0, color=False)
    shown = [ln.strip() for ln in panel.splitlines() if "controller=" in ln]
    assert shown == [f"10:20:{i:02d}  controller controller=c{i}" for i in range(2, 7)]
    assert "skipped 4 malformed" in panel
    assert isinstance(state.events[0], ReceivedEvent)


def test_bad_endpoint_exits_69(with_monitor: None, capsys: pytest.CaptureFixture[str]) -> None:
    code = cli.main(["monitor", "nonsense://x", "--once", "--timeout", "0.2"])
    assert code == monitor_cli.EX_UNAVAILABLE
    assert "nonsense://x" in capsys.readouterr().err


def _wait_for(predicate: Any, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_plain_mode_says_once_when_the_stream_goes_quiet(publisher: Publisher) -> None:
    quit_ = threading.Event()

    def clock() -> float:
        if quit_.is_set():
            raise KeyboardInterrupt
        return time.monotonic()

    out = io.StringIO()
    codes: list[int] = []
    watcher = threading.Thread(
        target=lambda: codes.append(
            monitor_cli.monitor(publisher.endpoint, out=out, plain=True, stale_s=0.3, clock=clock)
        )
    )
    watcher.start()
    try:
        _wait_for(lambda: "θ=" in out.getvalue())
        publisher.paused.set()
        _wait_for(lambda: "no status for" in out.getvalue())
        time.sleep(0.5)  # a second silence warning would appear by now
    finally:
        quit_.set()
        watcher.join()
    assert codes == [0]
    lines = out.getvalue().splitlines()
    quiet = [i for i, ln in enumerate(lines) if "no status for" in ln]
    statuses = [i for i, ln in enumerate(lines) if "θ=" in ln]
    assert statuses
    # one warning for the silence after the last status (a slow connect may add one before)
    assert len([i for i in quiet if i > max(statuses)]) == 1
