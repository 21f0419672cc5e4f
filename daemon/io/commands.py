"""The command channel: a ZMQ ROUTER socket taking one JSON request, giving one JSON reply.

The daemon binds ``commands.endpoint`` (default ``tcp://127.0.0.1:7711``). Only loopback
TCP addresses and ``ipc://`` are accepted unless the socket is secured with CURVE
(``[security]``). A client connects a DEALER or a REQ socket and sends one frame (a REQ
socket adds the empty delimiter frame itself): a UTF-8 JSON object with

- ``id``: a string or a number chosen by the client, echoed in the reply;
- ``cmd``: the command name;
- the command's arguments as further keys.

Every request gets exactly one reply, a JSON object, within ``commands.reply_timeout_s``
(``reboot_servo``: 2 s more, the servo takes that long to restart)::

    {"id": <the request's id>, "ok": true, "result": <command result>}
    {"id": <the request's id>, "ok": false, "error": "<why, for the operator>"}

``id`` is ``null`` in the reply when no id could be read from the request (not JSON, not an
object, missing or invalid id). Requests are idempotent by id: a request whose id this
client (this socket identity) used recently — the last 1024 ids — is answered with the
same reply again and is not executed a second time (the replies of the 256 most recently
seen identities are kept). The one exception is a command that
timed out before it started: it was certainly not executed, so its id may be retried.

Commands, their arguments and example exchanges (``->`` request, ``<-`` reply):

``help`` — the commands and their arguments::

    -> {"id": 1, "cmd": "help"}
    <- {"id": 1, "ok": true, "result": {"commands": {"status": {"doc": "...", "args": {}},
        ..., "set_desired": {"doc": "...", "args": {"u_px": {"type": "number",
        "required": false, "doc": "..."}, ...}}}}}

``status`` — the latest status message (the ``status`` topic of the status stream)::

    -> {"id": "1", "cmd": "status"}
    <- {"id": "1", "ok": true, "result": {"schema": "foveate.status/1", "state": "PURSUIT",
        "controller": "exact", "theta_rad": [0.33, 0.12], "error_px": 2.1, ...}}

``pause`` — hold still and stop tracking; ``resume`` — track again::

    -> {"id": "2", "cmd": "pause"}
    <- {"id": "2", "ok": true, "result": {"paused": true}}
    -> {"id": "3", "cmd": "resume"}
    <- {"id": "3", "ok": true, "result": {"paused": false}}

``stop`` — the same as ``pause`` (the head holds still, tracking stops; the daemon keeps
running; ``resume`` restarts tracking)::

    -> {"id": "4", "cmd": "stop"}
    <- {"id": "4", "ok": true, "result": {"paused": true}}

``set_controller`` — switch the control law (``controller``: ``exact``, ``decoupled``,
``pixel-pid``, or ``oracle`` on simulated rigs)::

    -> {"id": "5", "cmd": "set_controller", "controller": "decoupled"}
    <- {"id": "5", "ok": true, "result": {"controller": "decoupled"}}
    -> {"id": "6", "cmd": "set_controller", "controller": "fastest"}
    <- {"id": "6", "ok": false, "error": "unknown controller 'fastest'; ..."}

``set_desired`` — the image point to hold the target at: either ``u_px`` and ``v_px``
(pixels) or ``x`` and ``y`` (normalized image coordinates)::

    -> {"id": "7", "cmd": "set_desired", "u_px": 420, "v_px": 300}
    <- {"id": "7", "ok": true, "result": {"desired_px": [420.0, 300.0],
        "desired_norm": [0.447, 0.269]}}
    -> {"id": "8", "cmd": "set_desired", "x": 0.0, "y": 0.0}
    <- {"id": "8", "ok": true, "result": {"desired_px": [319.5, 239.5],
        "desired_norm": [0.0, 0.0]}}

``look_at`` — pause tracking and make the exact saccade (Table 6) that brings the ray of
pixel ``u_px, v_px`` (of the full-resolution frame as captured, distorted) onto the desired
point; ``frame_seq`` (optional) names the frame the pixel refers to, whose exposure-time
pose is used. SACCADE, then IDLE until ``resume``; refused in FAULT::

    -> {"id": "9a", "cmd": "look_at", "u_px": 500, "v_px": 120, "frame_seq": 812}
    <- {"id": "9a", "ok": true, "result": {"goal_rad": [0.61, 0.43], "q_rad": [0.61, 0.43],
        "clamped": [false, false], "paused": true, ...}}

``home`` — move to the home position and pause::

    -> {"id": "9", "cmd": "home"}
    <- {"id": "9", "ok": true, "result": {"q_rad": [0.0, 0.0], "paused": true}}

``torque_off`` — pause and switch the servos' torque off (the head goes limp)::

    -> {"id": "10", "cmd": "torque_off"}
    <- {"id": "10", "ok": true, "result": {"torque": false, "paused": true}}

``reboot_servo`` — reboot one servo (``servo_id``, an integer) and clear the loop's fault::

    -> {"id": "11", "cmd": "reboot_servo", "servo_id": 2}
    <- {"id": "11", "ok": true, "result": {"rebooted": 2, "faults": []}}

``reload`` — re-read the config file (or ``path``); only the live sections may change::

    -> {"id": "12", "cmd": "reload"}
    <- {"id": "12", "ok": true, "result": {"reloaded": "/etc/foveate/foveate.toml"}}
    -> {"id": "13", "cmd": "reload", "path": "/tmp/other.toml"}
    <- {"id": "13", "ok": false, "error": "config rejected, the old one keeps running: ..."}

``set_limits`` — narrow an axis's limits at run time (``axis`` and any of ``min_deg``,
``max_deg``, ``max_velocity_deg_s``; within the configured bounds)::

    -> {"id": "14", "cmd": "set_limits", "axis": "pan", "min_deg": -90, "max_deg": 90}
    <- {"id": "14", "ok": true, "result": {"axis": "pan", "min_deg": -90.0, "max_deg": 90.0,
        "max_velocity_deg_s": 360.0}}

Refused requests, all answered with ``"ok": false``::

    -> {"id": "15", "cmd": "pause", "now": true}
    <- {"id": "15", "ok": false, "error": "unknown argument 'now' for 'pause'; ..."}
    -> {"id": "16", "cmd": "set_controller"}
    <- {"id": "16", "ok": false, "error": "missing argument 'controller' for ..."}
    -> {"id": "17", "cmd": "reboot_servo", "servo_id": "2"}
    <- {"id": "17", "ok": false, "error": "argument 'servo_id' of 'reboot_servo' must be an
        integer, got '2'"}
    -> {"id": "18", "cmd": "dance"}
    <- {"id": "18", "ok": false, "error": "unknown command 'dance'; commands: ..."}
    -> not json
    <- {"id": null, "ok": false, "error": "request is not JSON: ..."}

A request larger than ``commands.max_request_bytes`` is refused without being parsed;
one larger than 16 times that (and than 1 MiB) makes ZMQ drop the connection instead. A message from
a DEALER must be exactly one frame, from a REQ socket the delimiter and one frame; any
other framing is answered with an error.

From the shell: ``foveate cmd status``, ``foveate cmd set_controller controller=decoupled``
(see :mod:`foveate.daemon.cli.cmd`).

Requests are served one at a time, in the order they arrive. Parsing, validation and
replies all happen on the server's own thread; only the
operation itself runs on the loop thread, between two ticks, through
:meth:`foveate.daemon.app.service.Daemon.call`.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, Protocol

import zmq

from foveate.control.errors import FoveateError
from foveate.daemon.config.schema import Config, ConfigError
from foveate.daemon.io.json_values import plain
from foveate.daemon.io.security import check_bind, is_loopback

log = logging.getLogger(__name__)

#: Replies remembered per client identity (idempotency by request id).
IDS_PER_CLIENT = 1024
#: Client identities whose replies are remembered (least recently seen forgotten first).
MAX_CLIENTS = 256
#: Extra reply time for ``reboot_servo``: the driver waits up to 1 s for the servo to
#: come back, then configures it again.
REBOOT_EXTRA_S = 2.0
#: How often the server thread wakes up to check for close(), milliseconds.
POLL_MS = 50


class Curve(Protocol):
    """What the security module provides: configures a server socket for CURVE."""

    def apply(self, socket: zmq.Socket[Any]) -> None:
        """Set the CURVE options (and ZAP) on ``socket`` before it is bound."""


class RequestError(FoveateError, ValueError):
    """A request was refused before it reached the daemon; the message says why."""


def check_command_endpoint(endpoint: str, *, authenticated: bool = False) -> None:
    """Raise :class:`ConfigError` for ``commands.endpoint`` unless it may be bound:
    tcp/ipc/inproc, and loopback unless ``authenticated`` (CURVE)."""

    check_bind("commands.endpoint", endpoint, authenticated)


# --- the command table ------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Arg:
    """One argument of a command."""

    type: str  # "string", "number" or "integer"
    required: bool
    doc: str


@dataclasses.dataclass(frozen=True)
class Command:
    """A command: its arguments and how it maps onto a :class:`Daemon` operation."""

    doc: str
    args: dict[str, Arg]
    #: Builds the zero-argument function run on the loop thread (``None``: no daemon call).
    bind: Callable[[Any, dict[str, Any]], Callable[[], Any]] | None
    #: Added to ``reply_timeout_s`` for operations that take long by nature.
    extra_s: float = 0.0


def _num(doc: str, required: bool = False) -> Arg:
    return Arg("number", required, doc)


COMMANDS: dict[str, Command] = {
    "help": Command("the commands and their arguments", {}, None),
    "status": Command("the latest status message", {}, lambda d, a: d.status),
    "pause": Command("hold still and stop tracking", {}, lambda d, a: d.pause),
    "resume": Command("track again after pause, stop or home", {}, lambda d, a: d.resume),
    "stop": Command("the same as pause: hold still, stop tracking", {}, lambda d, a: d.pause),
    "set_controller": Command(
        "switch the control law",
        {
            "controller": Arg(
                "string", True, "exact, decoupled, pixel-pid, or oracle (simulated rigs)"
            )
        },
        lambda d, a: lambda: d.set_controller(a["controller"]),
    ),
    "set_desired": Command(
        "the image point to hold the target at: u_px and v_px, or x and y",
        {
            "u_px": _num("desired column, pixels"),
            "v_px": _num("desired row, pixels"),
            "x": _num("desired point, normalized image x"),
            "y": _num("desired point, normalized image y"),
        },
        lambda d, a: lambda: d.set_desired(**a),
    ),
    "look_at": Command(
        "pause tracking and make the exact saccade that brings pixel (u_px, v_px) of the "
        "captured frame onto the desired point; holds in IDLE until resume",
        {
            "u_px": _num("column in the full-resolution captured (distorted) frame", True),
            "v_px": _num("row in the full-resolution captured (distorted) frame", True),
            "frame_seq": Arg(
                "integer",
                False,
                "the frame the pixel refers to: the head pose at its exposure is used",
            ),
        },
        lambda d, a: lambda: d.look_at(**a),
    ),
    "home": Command("move to the home position and pause", {}, lambda d, a: d.home),
    "torque_off": Command("pause and switch the servos' torque off", {}, lambda d, a: d.torque_off),
    "reboot_servo": Command(
        "reboot one servo and clear the loop's fault",
        {"servo_id": Arg("integer", True, "the servo's bus id")},
        lambda d, a: lambda: d.reboot_servo(a["servo_id"]),
        extra_s=REBOOT_EXTRA_S,
    ),
    "reload": Command(
        "re-read the config file (live sections only: tracking, estimator, status)",
        {"path": Arg("string", False, "another config file (default: the one started with)")},
        lambda d, a: lambda: d.reload(a.get("path")),
    ),
    "set_limits": Command(
        "narrow an axis's limits within the configured bounds",
        {
            "axis": Arg("string", True, "axis name (pan, tilt, rotation)"),
            "min_deg": _num("joint lower limit"),
            "max_deg": _num("joint upper limit"),
            "max_velocity_deg_s": _num("joint velocity limit"),
        },
        lambda d, a: lambda: d.set_limits(**a),
    ),
    "record_start": Command(
        "start recording (MCAP) into record.dir",
        {"name": Arg("string", False, "file name relative to record.dir (default record.name)")},
        lambda d, a: lambda: d.record_start(a.get("name")),
    ),
    "record_stop": Command(
        "stop recording and finish the file", {}, lambda d, a: d.record_stop, extra_s=10.0
    ),
}


def help_result() -> dict[str, Any]:
    """The result of the ``help`` command."""
    return {
        "commands": {
            name: {
                "doc": c.doc,
                "args": {k: dataclasses.asdict(v) for k, v in c.args.items()},
            }
            for name, c in COMMANDS.items()
        }
    }


_TYPE_ARTICLE = {"string": "a string", "number": "a number", "integer": "an integer"}


def _check_type(cmd: str, name: str, arg: Arg, value: Any) -> Any:
    ok: bool
    if arg.type == "string":
        ok = isinstance(value, str)
    elif arg.type == "integer":
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = (
            isinstance(value, int | float)
            and not isinstance(value, bool)
            and math.isfinite(float(value))
        )
        if ok:
            value = float(value)
    if not ok:
        raise RequestError(
            f"argument {name!r} of {cmd!r} must be {_TYPE_ARTICLE[arg.type]}, got {value!r}"
        )
    return value


def validate(cmd: str, request: dict[str, Any]) -> dict[str, Any]:
    """The arguments of ``request`` (all keys but ``id`` and ``cmd``), checked against
    the command's declaration. Raises :class:`RequestError` naming the argument."""
    spec = COMMANDS[cmd]
    given = {k: v for k, v in request.items() if k not in ("id", "cmd")}
    for k in given:
        if k not in spec.args:
            allowed = ", ".join(spec.args) or "none"
            raise RequestError(f"unknown argument {k!r} for {cmd!r}; arguments: {allowed}")
    for k, arg in spec.args.items():
        if arg.required and k not in given:
            raise RequestError(f"missing argument {k!r} for {cmd!r} ({arg.doc})")
    args = {k: _check_type(cmd, k, spec.args[k], v) for k, v in given.items()}
    if cmd == "set_desired":
        px = "u_px" in args and "v_px" in args and "x" not in args and "y" not in args
        norm = "x" in args and "y" in args and "u_px" not in args and "v_px" not in args
        if not (px or norm):
            raise RequestError(
                "set_desired needs either u_px and v_px (pixels) or x and y (normalized), "
                f"got {sorted(args) or 'no arguments'}"
            )
    return args


# --- JSON -------------------------------------------------------------------------------


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON")


def encode_reply(reply: dict[str, Any]) -> bytes:
    """One reply as compact UTF-8 JSON (numpy values converted, NaN as null)."""
    try:
        text = json.dumps(plain(reply), separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as exc:
        log.error("reply to %r is not JSON-serializable: %s", reply.get("id"), exc)
        text = json.dumps(
            {"id": reply.get("id"), "ok": False, "error": f"result is not JSON: {exc}"}
        )
    return text.encode("utf-8")


def _error(rid: Any, message: str) -> dict[str, Any]:
    return {"id": rid, "ok": False, "error": message}


# --- the server -------------------------------------------------------------------------


class _GuardState(enum.Enum):
    PENDING = "pending"  # queued for the loop thread
    RUNNING = "running"  # started: it will finish
    ABANDONED = "abandoned"  # the caller gave up before it started: it never runs


class _Guard:
    """Wraps an operation so that, once its caller gave up waiting, it no longer runs."""

    def __init__(self, fn: Callable[[], Any]) -> None:
        self.fn = fn
        self.lock = threading.Lock()
        self.state = _GuardState.PENDING

    def __call__(self) -> Any:
        with self.lock:
            if self.state is _GuardState.ABANDONED:
                raise RequestError("abandoned: the caller timed out")
            self.state = _GuardState.RUNNING
        return self.fn()

    def abandon(self) -> bool:
        """True if the operation had not started (and now never will)."""
        with self.lock:
            if self.state is _GuardState.PENDING:
                self.state = _GuardState.ABANDONED
                return True
            return False


STAT_KEYS = (
    "requests",  # messages received
    "ok",  # ok replies
    "refused",  # error replies from the operation (CommandError and the like)
    "invalid",  # malformed requests: not UTF-8/JSON/object, bad id/cmd, unknown cmd, bad args
    "oversized",  # larger than max_request_bytes
    "bad_frames",  # wrongly framed messages
    "dropped",  # messages that could not be answered
    "duplicates",  # answered from the idempotency cache
    "timeouts",  # commands the loop did not execute in time
    "send_errors",  # replies ZMQ could not send
)


class CommandServer:
    """The command channel of a running :class:`~foveate.daemon.app.service.Daemon`.

    ``start()`` binds the ROUTER socket and starts the server thread; ``close()`` stops
    it. ``curve`` (a :class:`foveate.daemon.io.security.CurveServer`, or anything with
    ``apply(socket)``) is needed for a non-loopback endpoint and applied only there
    (loopback and ``ipc://`` stay unauthenticated, as in the security module). Without
    ``context`` the server uses ``curve.context`` when there is one (ZAP works per
    context), else a context of its own, terminated by ``close()``.
    ``stats`` counts requests and outcomes (keys :data:`STAT_KEYS`).
    """

    def __init__(
        self,
        daemon: Any,
        endpoint: str,
        *,
        max_request_bytes: int,
        reply_timeout_s: float,
        context: zmq.Context[Any] | None = None,
        curve: Curve | None = None,
    ) -> None:
        self.daemon = daemon
        self.requested_endpoint = endpoint
        self.endpoint = endpoint
        self.max_request_bytes = int(max_request_bytes)
        self.reply_timeout_s = float(reply_timeout_s)
        self.curve = curve
        if context is None and curve is not None:
            # A CURVE server's ZAP handler serves one context: use the same one.
            context = getattr(curve, "context", None)
        self._own_context = context is None
        self._context = context
        self.socket: zmq.Socket[Any] | None = None
        self.stats: dict[str, int] = dict.fromkeys(STAT_KEYS, 0)
        self._replies: OrderedDict[bytes, OrderedDict[str, bytes]] = OrderedDict()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        #: Called with ``(request, reply)`` for every executed request (the recorder's
        #: feed); must not block.
        self.tap: Callable[[dict[str, Any], dict[str, Any]], None] | None = None

    @classmethod
    def from_config(
        cls,
        daemon: Any,
        cfg: Config,
        *,
        curve: Curve | None = None,
        context: zmq.Context[Any] | None = None,
    ) -> CommandServer:
        """A server configured from the ``[commands]`` section."""
        c = cfg.commands
        return cls(
            daemon,
            c.endpoint,
            max_request_bytes=c.max_request_bytes,
            reply_timeout_s=c.reply_timeout_s,
            context=context,
            curve=curve,
        )

    # -- life cycle ------------------------------------------------------------------------

    def start(self) -> None:
        """Bind the socket and start the server thread. Raises :class:`ConfigError`
        (key ``commands.endpoint``) for a refused endpoint or a failed bind."""
        if self._thread is not None:
            raise RuntimeError("CommandServer already started")
        endpoint = self.requested_endpoint
        check_command_endpoint(endpoint, authenticated=self.curve is not None)
        if self._context is None:
            self._context = zmq.Context()
        sock = self._context.socket(zmq.ROUTER)
        try:
            sock.setsockopt(zmq.LINGER, 0)
            sock.setsockopt(zmq.MAXMSGSIZE, max(16 * self.max_request_bytes, 1 << 20))
            sock.setsockopt(zmq.SNDHWM, 1000)
            sock.setsockopt(zmq.SNDTIMEO, 0)
            if self.curve is not None and not is_loopback(endpoint):
                self.curve.apply(sock)
            sock.bind(endpoint)
        except zmq.ZMQError as exc:
            self._close_socket(sock)
            raise ConfigError("commands.endpoint", f"cannot bind {endpoint!r}: {exc}") from exc
        except BaseException:
            self._close_socket(sock)
            raise
        self.socket = sock
        self.endpoint = sock.getsockopt_string(zmq.LAST_ENDPOINT)
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="foveate-commands", daemon=True)
        self._thread.start()
        log.info("command channel on %s", self.endpoint)

    def close(self) -> None:
        """Stop the server thread and close the socket (linger 0). Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.reply_timeout_s + 5.0)
            if self._thread.is_alive():  # pragma: no cover - a wedged operation
                log.error("command server thread did not stop")
            self._thread = None
        if self.socket is not None:
            self._close_socket(self.socket)
            self.socket = None

    def _close_socket(self, sock: zmq.Socket[Any]) -> None:
        sock.close(linger=0)
        if self._own_context and self._context is not None:
            self._context.term()
            self._context = None

    def __enter__(self) -> CommandServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the server thread ---------------------------------------------------------------

    def _serve(self) -> None:
        sock = self.socket
        assert sock is not None
        poller = zmq.Poller()
        poller.register(sock, zmq.POLLIN)
        while not self._stop.is_set():
            try:
                if not poller.poll(POLL_MS):
                    continue
                frames = sock.recv_multipart(flags=zmq.NOBLOCK, copy=True)
            except zmq.Again:
                continue
            except zmq.ZMQError as exc:
                if self._stop.is_set():
                    return
                if exc.errno == zmq.ETERM:
                    log.error("command channel closed: the ZMQ context was terminated")
                    sock.close(linger=0)
                    return
                log.error("command socket receive failed: %s", exc)
                continue
            try:
                self._handle(sock, frames)
            except Exception:  # noqa: BLE001 - the server thread must keep answering
                log.exception("command handling failed")
                self.stats["dropped"] += 1

    def _handle(self, sock: zmq.Socket[Any], frames: list[bytes]) -> None:
        self.stats["requests"] += 1
        if len(frames) < 2:
            # Only an identity (or nothing): nobody to answer.
            self.stats["bad_frames"] += 1
            self.stats["dropped"] += 1
            log.warning("dropped a command message of %d frame(s)", len(frames))
            return
        ident = frames[0]
        if len(frames) == 2:
            envelope: list[bytes] = [ident]
            payload = frames[1]
        elif len(frames) == 3 and frames[1] == b"":
            envelope = [ident, b""]
            payload = frames[2]
        else:
            envelope = [ident, b""] if frames[1] == b"" else [ident]
            self.stats["bad_frames"] += 1
            n = len(frames) - len(envelope)
            self._refuse(
                sock,
                envelope,
                f"a request is one JSON frame (after the REQ delimiter), got {n} frames",
            )
            return
        if len(payload) > self.max_request_bytes:
            self.stats["oversized"] += 1
            self._refuse(
                sock,
                envelope,
                f"request of {len(payload)} bytes exceeds commands.max_request_bytes "
                f"= {self.max_request_bytes}",
            )
            return
        try:
            request = self._parse(payload)
        except RequestError as exc:
            self.stats["invalid"] += 1
            self._refuse(sock, envelope, str(exc))
            return
        rid = request["id"]
        key = json.dumps(rid)
        seen = self._replies.get(ident)
        if seen is not None and key in seen:
            seen.move_to_end(key)
            self._replies.move_to_end(ident)
            self.stats["duplicates"] += 1
            self._send(sock, envelope, seen[key])
            return
        reply, cache = self._execute(request)
        if self.tap is not None:
            try:
                self.tap(request, reply)
            except Exception as exc:  # noqa: BLE001 - recording never blocks a reply
                log.warning("command tap failed: %s", exc)
        data = encode_reply(reply)
        if cache:
            self._remember(ident, key, data)
        self._send(sock, envelope, data)

    def _refuse(self, sock: zmq.Socket[Any], envelope: list[bytes], message: str) -> None:
        """Answer a request that could not be read (``"id": null``)."""
        self._send(sock, envelope, encode_reply(_error(None, message)))

    def _parse(self, payload: bytes) -> dict[str, Any]:
        if not payload:
            raise RequestError("empty request; expected a JSON object with id and cmd")
        try:
            text = payload.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise RequestError(f"request is not UTF-8: {exc}") from exc
        try:
            request = json.loads(text, parse_constant=_reject_constant)
        except (ValueError, RecursionError) as exc:
            raise RequestError(f"request is not JSON: {exc}") from exc
        if not isinstance(request, dict):
            raise RequestError(
                f"request must be a JSON object with id and cmd, got {type(request).__name__}"
            )
        if "id" not in request:
            raise RequestError("request has no 'id' (a string or a number)")
        rid = request["id"]
        valid_id = isinstance(rid, str) or (
            isinstance(rid, int | float) and not isinstance(rid, bool) and math.isfinite(rid)
        )
        if not valid_id:
            raise RequestError(f"'id' must be a string or a number, got {rid!r:.80}")
        return request

    def _execute(self, request: dict[str, Any]) -> tuple[dict[str, Any], bool]:
        """The reply to a well-formed request, and whether to remember it by id."""
        rid = request["id"]
        cmd = request.get("cmd")
        if not isinstance(cmd, str):
            self.stats["invalid"] += 1
            what = "no 'cmd'" if "cmd" not in request else f"'cmd' {cmd!r:.80} is not a string"
            return _error(rid, f"request has {what}; commands: {', '.join(COMMANDS)}"), True
        if cmd not in COMMANDS:
            self.stats["invalid"] += 1
            return _error(
                rid, f"unknown command {cmd!r:.80}; commands: {', '.join(COMMANDS)}"
            ), True
        try:
            args = validate(cmd, request)
        except RequestError as exc:
            self.stats["invalid"] += 1
            return _error(rid, str(exc)), True
        spec = COMMANDS[cmd]
        if spec.bind is None:
            self.stats["ok"] += 1
            return {"id": rid, "ok": True, "result": help_result()}, True
        guard = _Guard(spec.bind(self.daemon, args))
        timeout_s = self.reply_timeout_s + spec.extra_s
        try:
            result = self.daemon.call(guard, timeout_s=timeout_s)
        except TimeoutError:
            self.stats["timeouts"] += 1
            if guard.abandon():
                msg = (
                    f"timed out: {cmd!r} was not executed within {timeout_s} s "
                    "(commands.reply_timeout_s); it will not run, retry with the same id"
                )
                log.warning("command %s (id %r) timed out before it ran", cmd, rid)
                return _error(rid, msg), False
            msg = (
                f"timed out after {timeout_s} s while {cmd!r} was executing; "
                "it may have taken effect"
            )
            log.warning("command %s (id %r) timed out while running", cmd, rid)
            return _error(rid, msg), True
        except ValueError as exc:  # CommandError, and refusals from the operation
            self.stats["refused"] += 1
            log.info("command %s (id %r) refused: %s", cmd, rid, exc)
            return _error(rid, str(exc)), True
        except Exception as exc:  # noqa: BLE001 - reported to the client, logged here
            self.stats["refused"] += 1
            log.exception("command %s (id %r) failed", cmd, rid)
            return _error(rid, f"{cmd} failed: {type(exc).__name__}: {exc}"), True
        self.stats["ok"] += 1
        log.info("command %s (id %r) done", cmd, rid)
        return {"id": rid, "ok": True, "result": result}, True

    def _remember(self, ident: bytes, key: str, data: bytes) -> None:
        seen = self._replies.get(ident)
        if seen is None:
            seen = self._replies[ident] = OrderedDict()
            while len(self._replies) > MAX_CLIENTS:
                self._replies.popitem(last=False)
        self._replies.move_to_end(ident)
        seen[key] = data
        while len(seen) > IDS_PER_CLIENT:
            seen.popitem(last=False)

    def _send(self, sock: zmq.Socket[Any], envelope: list[bytes], data: bytes) -> None:
        try:
            sock.send_multipart([*envelope, data], flags=zmq.NOBLOCK)
        except zmq.ZMQError as exc:
            self.stats["send_errors"] += 1
            log.warning("reply could not be sent: %s", exc)


# --- the client side -------------------------------------------------------------------


def send_request(
    endpoint: str,
    payload: bytes,
    *,
    expect_id: Any = None,
    timeout_s: float = 2.0,
    context: zmq.Context[Any] | None = None,
) -> dict[str, Any] | None:
    """Send one request frame over a DEALER socket; the reply, or None on timeout.

    With ``expect_id`` set, replies with another id (stale ones) are skipped."""
    ctx = context or zmq.Context.instance()
    sock = ctx.socket(zmq.DEALER)
    try:
        sock.setsockopt(zmq.LINGER, 0)
        sock.connect(endpoint)
        sock.send(payload)
        deadline = time.monotonic() + timeout_s
        while True:
            left_ms = int((deadline - time.monotonic()) * 1000)
            if left_ms <= 0 or not sock.poll(left_ms, zmq.POLLIN):
                return None
            frames = sock.recv_multipart(flags=zmq.NOBLOCK)
            try:
                reply = json.loads(frames[-1].decode("utf-8"))
            except ValueError:
                continue
            if not isinstance(reply, dict):
                continue
            if expect_id is None or reply.get("id") in (expect_id, None):
                return reply
    finally:
        sock.close(linger=0)
