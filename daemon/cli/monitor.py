"""``foveate monitor``: watch a running daemon's status stream in the terminal.

Subscribes to the ``status``, ``snapshot`` and ``event`` topics of the status stream
(see :mod:`foveate.daemon.io.status`). On a terminal it draws a small panel that refreshes in
place (plain ANSI escapes: cursor home, clear to end of line / screen; no curses); without
one, or with ``--plain``, it writes one line per status message (:func:`one_line`) and one
line per event. ``--once`` writes the first status and exits, with exit status 69 if none
arrives within ``--timeout``; ``--json`` writes the payloads as JSON lines; ``--count N``
and ``--duration S`` end the watch after N status lines or S seconds. Malformed messages
are skipped and counted (the count is shown in the panel and on stderr at exit). A
status that is also published as a ``snapshot`` (same ``seq``) is shown once. Ctrl-C
exits 0.

The panel is :func:`render_panel`, a pure function of a :class:`MonitorState` and the
current time, so it can be checked without a terminal.
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TextIO

import zmq

from foveate.control.errors import FoveateError
from foveate.daemon.io.reporter import one_line
from foveate.daemon.io.status import SCHEMA_ID

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_ENDPOINT",
    "EX_UNAVAILABLE",
    "MalformedMessageError",
    "MonitorState",
    "ReceivedEvent",
    "add_parser",
    "cmd_monitor",
    "format_event",
    "monitor",
    "parse_message",
    "render_panel",
]

DEFAULT_ENDPOINT = "tcp://127.0.0.1:7710"
EX_UNAVAILABLE = 69
TOPICS = ("status", "snapshot", "event")
#: Events kept for the panel.
EVENTS_SHOWN = 5
#: How long each receive waits before the loop looks at the clock again, s.
POLL_S = 0.1
#: Minimum time between two panel redraws, s.
REDRAW_S = 0.1

_STATES = ("IDLE", "SACCADE", "PURSUIT", "LOST", "FAULT", "STOPPED")
_STATE_COLOUR = {
    "IDLE": "\x1b[36m",  # cyan
    "SACCADE": "\x1b[33m",  # yellow
    "PURSUIT": "\x1b[32m",  # green
    "LOST": "\x1b[35m",  # magenta
    "FAULT": "\x1b[1;31m",  # bold red
    "STOPPED": "\x1b[2m",  # dim
}
_RED = "\x1b[31m"
_YELLOW = "\x1b[33m"
_BOLD = "\x1b[1m"
_RESET = "\x1b[0m"
_CLEAR_EOL = "\x1b[K"
_CLEAR_EOS = "\x1b[J"
_HOME = "\x1b[H"
_CLEAR_SCREEN = "\x1b[2J"
_HIDE_CURSOR = "\x1b[?25l"
_SHOW_CURSOR = "\x1b[?25h"


class MalformedMessageError(FoveateError, ValueError):
    """A status-stream message that cannot be shown (bad framing, JSON or fields)."""


@dataclass(frozen=True)
class ReceivedEvent:
    """An ``event`` message and the local wall-clock time it was received at."""

    wall_s: float
    payload: dict[str, Any]


@dataclass
class MonitorState:
    """Everything the panel shows: the last status, recent events and counters.

    Times are on the monotonic clock (``last_status_mono_s``) except the events' receipt
    times, which are wall-clock (shown as ``HH:MM:SS``).
    """

    endpoint: str = DEFAULT_ENDPOINT
    started_mono_s: float = 0.0
    last_status: dict[str, Any] | None = None
    last_status_mono_s: float | None = None
    events: collections.deque[ReceivedEvent] = field(
        default_factory=lambda: collections.deque(maxlen=EVENTS_SHOWN)
    )
    received: int = 0
    malformed: int = 0
    #: Silence after which the panel warns "no status for N s".
    stale_s: float = 2.0

    def update(self, topic: str, payload: dict[str, Any], now_mono_s: float, wall_s: float) -> None:
        """Record one parsed message received at ``now_mono_s`` (``wall_s`` on the wall clock)."""
        self.received += 1
        if topic == "event":
            self.events.append(ReceivedEvent(wall_s, payload))
        else:
            self.last_status = payload
            self.last_status_mono_s = now_mono_s

    def quiet_s(self, now_mono_s: float) -> float:
        """Seconds since the last status (or since the start if none arrived yet)."""
        ref = self.last_status_mono_s
        return now_mono_s - (self.started_mono_s if ref is None else ref)


# --------------------------------------------------------------------------- parsing


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _numbers(v: Any, lo: int, hi: int) -> bool:
    return isinstance(v, list) and lo <= len(v) <= hi and all(_is_number(x) for x in v)


def _check_status(msg: dict[str, Any]) -> None:
    """Check the fields the monitor uses (a subset of ``status.schema.json``)."""
    if msg.get("schema") != SCHEMA_ID:
        raise MalformedMessageError(f"schema is {msg.get('schema')!r}, expected {SCHEMA_ID!r}")
    if msg.get("state") not in _STATES:
        raise MalformedMessageError(f"unknown state {msg.get('state')!r}")
    if not isinstance(msg.get("controller"), str):
        raise MalformedMessageError("key 'controller' is missing or not a string")
    if not isinstance(msg.get("seq"), int):
        raise MalformedMessageError("key 'seq' is missing or not an integer")
    for key in ("theta_rad", "theta_dot_rad_s"):
        if not _numbers(msg.get(key), 1, 2):
            raise MalformedMessageError(f"key {key!r} is not a list of 1 or 2 numbers")
    err = msg.get("error_px", "missing")
    if err is not None and not _is_number(err):
        raise MalformedMessageError("key 'error_px' is missing or not a number or null")
    loop = msg.get("loop")
    if not isinstance(loop, dict) or not all(
        _is_number(loop.get(k)) for k in ("hz", "lateness_p99_us", "overruns")
    ):
        raise MalformedMessageError("key 'loop' lacks hz / lateness_p99_us / overruns")
    bus = msg.get("bus")
    if not isinstance(bus, dict) or not _is_number(bus.get("errors")):
        raise MalformedMessageError("key 'bus' lacks errors")
    faults = msg.get("faults")
    if not isinstance(faults, list) or not all(isinstance(f, str) for f in faults):
        raise MalformedMessageError("key 'faults' is not a list of strings")
    for key in ("target_px", "desired_px"):
        v = msg.get(key)
        if v is not None and not _numbers(v, 2, 2):
            raise MalformedMessageError(f"key {key!r} is not a pair of numbers")


def parse_message(frames: Sequence[bytes]) -> tuple[str, dict[str, Any]]:
    """Decode one two-frame ``[topic, json]`` message into ``(topic, payload)``.

    Raises :class:`MalformedMessageError` for anything the monitor cannot show: wrong
    frame count, unknown topic, invalid UTF-8 / JSON, a payload that is not an object, a
    status missing the fields the display needs, an event without ``kind``.
    """
    if len(frames) != 2:
        raise MalformedMessageError(f"expected 2 frames, got {len(frames)}")
    try:
        topic = frames[0].decode("ascii")
        payload = json.loads(frames[1].decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise MalformedMessageError(f"undecodable message: {exc}") from exc
    if topic not in TOPICS:
        raise MalformedMessageError(f"unknown topic {topic!r}")
    if not isinstance(payload, dict):
        raise MalformedMessageError(f"{topic} payload is not a JSON object")
    if topic == "event":
        if not isinstance(payload.get("kind"), str):
            raise MalformedMessageError("event without a 'kind' string")
    else:
        _check_status(payload)
    return topic, payload


# --------------------------------------------------------------------------- formatting


def _clock(wall_s: float) -> str:
    return time.strftime("%H:%M:%S", time.localtime(wall_s))


def format_event(payload: dict[str, Any]) -> str:
    """An event as short text: ``IDLE → SACCADE (target seen)`` or ``reload path=x``."""
    kind = str(payload.get("kind", "?"))
    if kind == "state":
        text = f"{payload.get('old', '?')} → {payload.get('new', '?')}"
        reason = payload.get("reason")
        return f"{text} ({reason})" if reason else text
    extra = " ".join(
        f"{k}={v}" for k, v in payload.items() if k not in ("schema", "kind", "t_mono_ns")
    )
    return f"{kind} {extra}".rstrip()


def _joint_names(rig: Any, n: int) -> list[str]:
    if rig == "omni" and n == 1:
        return ["axis"]
    if n == 2:
        return ["pan", "tilt"]
    return [f"joint {i}" for i in range(n)]


def _paint(text: str, code: str, color: bool) -> str:
    return f"{code}{text}{_RESET}" if color and code else text


def render_panel(state: MonitorState, now_mono_s: float, *, color: bool = True) -> str:
    """The panel for ``state`` at ``now_mono_s``: lines separated by ``\\n``, no cursor moves.

    ``color``: wrap the state, faults and warnings in ANSI colour codes.
    """
    lines = [_paint(f"foveate monitor  {state.endpoint}", _BOLD, color)]
    msg = state.last_status
    quiet = state.quiet_s(now_mono_s)
    if msg is None:
        lines.append(_paint(f"waiting for status… (nothing for {quiet:.0f} s)", _YELLOW, color))
    else:
        st = str(msg["state"])
        lines.append(
            f"state      {_paint(f'{st:<8}', _STATE_COLOUR.get(st, ''), color)}"
            f"  controller {msg['controller']}  rig {msg.get('rig', '?')}  seq {msg['seq']}"
        )
        err = msg["error_px"]
        target = msg.get("target_px")
        target_text = "no target" if target is None else f"({target[0]:.1f}, {target[1]:.1f})"
        err_text = "  —  " if err is None else f"{err:7.2f} px"
        lines.append(f"error      {err_text}  target {target_text}")
        theta, rates = msg["theta_rad"], msg["theta_dot_rad_s"]
        joints = []
        for name, q, qd in zip(
            _joint_names(msg.get("rig"), len(theta)), theta, rates, strict=False
        ):
            joints.append(f"{name} {math.degrees(q):+8.2f}° ({math.degrees(qd):+7.1f}°/s)")
        lines.append("joints     " + "   ".join(joints))
        lp = msg["loop"]
        overruns = int(lp["overruns"])
        lines.append(
            f"loop       {lp['hz']:6.1f} Hz   p99 late {lp['lateness_p99_us']:7.0f} µs   "
            + _paint(f"overruns {overruns}", _YELLOW if overruns else "", color)
        )
        bus = msg["bus"]
        by_kind = bus.get("by_kind") or {}
        kinds = ", ".join(f"{k} {v}" for k, v in sorted(by_kind.items()) if v)
        bus_text = f"errors {int(bus['errors'])}" + (f" ({kinds})" if kinds else "")
        lines.append("bus        " + _paint(bus_text, _YELLOW if bus["errors"] else "", color))
        faults = msg["faults"]
        lines.append("faults     " + (_paint("; ".join(faults), _RED, color) if faults else "none"))
        if quiet >= state.stale_s:
            lines.append(_paint(f"no status for {quiet:.0f} s", _RED, color))
    if state.malformed:
        lines.append(_paint(f"skipped {state.malformed} malformed message(s)", _YELLOW, color))
    lines.append("events")
    if not state.events:
        lines.append("  (none yet)")
    for ev in state.events:
        lines.append(f"  {_clock(ev.wall_s)}  {format_event(ev.payload)}")
    return "\n".join(lines)


def _redraw(out: TextIO, panel: str) -> None:
    body = "".join(f"{line}{_CLEAR_EOL}\n" for line in panel.split("\n"))
    out.write(f"{_HOME}{body}{_CLEAR_EOS}")
    out.flush()


# --------------------------------------------------------------------------- the loop


def _open_sub(context: zmq.Context[Any], endpoint: str, topics: Sequence[str]) -> zmq.Socket[Any]:
    sock = context.socket(zmq.SUB)
    sock.setsockopt(zmq.LINGER, 0)
    sock.setsockopt(zmq.RCVTIMEO, int(POLL_S * 1000))
    for topic in topics:
        sock.setsockopt(zmq.SUBSCRIBE, topic.encode())
    try:
        sock.connect(endpoint)
    except zmq.ZMQError:
        sock.close(linger=0)
        raise
    return sock


def monitor(
    endpoint: str = DEFAULT_ENDPOINT,
    *,
    out: TextIO | None = None,
    plain: bool | None = None,
    once: bool = False,
    as_json: bool = False,
    timeout_s: float = 5.0,
    count: int | None = None,
    duration_s: float | None = None,
    stale_s: float = 2.0,
    clock: Callable[[], float] = time.monotonic,
    context: zmq.Context[Any] | None = None,
) -> int:
    """Watch the stream at ``endpoint`` until Ctrl-C; returns the exit status.

    ``plain``: one line per status / event (default: only when ``out`` is not a TTY).
    ``once``: write the first status and return 0, or 69 if none within ``timeout_s``.
    ``as_json``: write status and event payloads as JSON lines instead of text (plain and
    once modes). ``count``: return 0 after this many status lines; ``duration_s``: return 0
    after this long. ``stale_s``: silence after which the panel (or, in plain text mode,
    one line per silence) says "no status for N s". Malformed messages are skipped and
    counted (reported on stderr at the end); a status repeated as a ``snapshot`` (same
    ``seq``) is written once.
    """
    stream = sys.stdout if out is None else out
    if plain is None:
        plain = not stream.isatty()
    tty_panel = not plain and not once
    own_context = context is None
    ctx = zmq.Context() if context is None else context
    try:
        sock = _open_sub(ctx, endpoint, TOPICS if not once else ("status", "snapshot"))
    except zmq.ZMQError:
        if own_context:
            ctx.term()
        raise
    state = MonitorState(endpoint=endpoint, started_mono_s=clock(), stale_s=stale_s)
    warn_quiet = plain and not once and not as_json
    warned = False
    written = 0
    last_seq: int | None = None
    next_draw_s = -math.inf
    stop_s = None if duration_s is None else state.started_mono_s + duration_s
    if tty_panel:
        stream.write(_HIDE_CURSOR + _CLEAR_SCREEN)
    try:
        while True:
            now = clock()
            if once and now - state.started_mono_s >= timeout_s:
                sys.stderr.write(f"foveate monitor: no status from {endpoint} in {timeout_s:g} s\n")
                return EX_UNAVAILABLE
            if stop_s is not None and now >= stop_s:
                return 0
            if tty_panel and now >= next_draw_s:
                _redraw(stream, render_panel(state, now, color=True))
                next_draw_s = now + REDRAW_S
            if warn_quiet and not warned and state.quiet_s(now) >= stale_s:
                stream.write(f"{_clock(time.time())}  no status for {state.quiet_s(now):.0f} s\n")
                stream.flush()
                warned = True
            if not sock.poll(int(POLL_S * 1000)):
                continue
            try:
                frames = sock.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                continue
            try:
                topic, payload = parse_message(frames)
            except MalformedMessageError as exc:
                state.malformed += 1
                log.debug("skipping malformed message: %s", exc)
                continue
            state.update(topic, payload, clock(), time.time())
            if topic != "event":
                warned = False
            if tty_panel:
                continue
            if topic == "event":
                if as_json:
                    stream.write(json.dumps(payload) + "\n")
                else:
                    stream.write(f"{_clock(time.time())}  event {format_event(payload)}\n")
                stream.flush()
                continue
            if payload["seq"] == last_seq:
                continue
            last_seq = payload["seq"]
            stream.write((json.dumps(payload) if as_json else one_line(payload)) + "\n")
            stream.flush()
            written += 1
            if once or (count is not None and written >= count):
                return 0
    except (KeyboardInterrupt, BrokenPipeError):  # Ctrl-C, or ``| head`` closed the pipe
        return 0
    finally:
        if tty_panel:
            stream.write(_SHOW_CURSOR)
            stream.flush()
        if state.malformed:
            sys.stderr.write(f"foveate monitor: skipped {state.malformed} malformed message(s)\n")
        sock.close(linger=0)
        if own_context:
            ctx.term()


# --------------------------------------------------------------------------- CLI


def add_parser(subparsers: Any) -> None:
    """Register ``monitor`` on the ``foveate`` subcommand parsers."""
    p = subparsers.add_parser(
        "monitor",
        help="watch a running daemon's status stream",
        description="Show the status stream live: a refreshing panel on a terminal, one line "
        "per message otherwise.",
    )
    p.add_argument(
        "endpoint",
        nargs="?",
        default=DEFAULT_ENDPOINT,
        metavar="ENDPOINT",
        help=f"status stream endpoint (default {DEFAULT_ENDPOINT})",
    )
    p.add_argument("--plain", action="store_true", help="one line per message, even on a TTY")
    p.add_argument("--once", action="store_true", help="print the first status and exit")
    p.add_argument("--json", action="store_true", help="print messages as JSON lines")
    p.add_argument(
        "--timeout",
        type=_positive,
        default=5.0,
        metavar="S",
        help="with --once: give up (exit 69) after S seconds (default 5)",
    )
    p.add_argument("--count", type=int, metavar="N", help="exit after N status lines")
    p.add_argument("--duration", type=_positive, metavar="S", help="exit after S seconds")
    p.add_argument(
        "--stale",
        type=_positive,
        default=2.0,
        metavar="S",
        help='say "no status for N s" after S seconds of silence (default 2)',
    )
    p.set_defaults(func=cmd_monitor)


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def cmd_monitor(args: argparse.Namespace) -> int:
    """Run ``foveate monitor`` with parsed arguments."""
    try:
        return monitor(
            args.endpoint,
            plain=True if args.plain else None,
            once=args.once,
            as_json=args.json,
            timeout_s=args.timeout,
            count=args.count,
            duration_s=args.duration,
            stale_s=args.stale,
        )
    except zmq.ZMQError as exc:
        sys.stderr.write(f"foveate monitor: cannot connect to {args.endpoint!r}: {exc}\n")
        return EX_UNAVAILABLE
