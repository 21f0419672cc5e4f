"""The command channel against a real ROUTER socket: protocol, validation, idempotency,
malformed input, timeouts, the real daemon on the simulated rig, and ``foveate cmd``."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zmq
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from foveate.daemon.app.service import CommandError
from foveate.daemon.config.schema import ConfigError
from foveate.daemon.io import commands as commands_mod
from foveate.daemon.io.commands import COMMANDS, CommandServer, help_result

from .conftest import sim_config

MAX_BYTES = 4096
RECV_MS = 5000


class FakeDaemon:
    """The operations of :class:`Daemon`, recording their calls. ``delay_s`` delays the
    start of an operation (a busy loop thread); ``op_sleep_s`` makes it slow."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []
        self.delay_s = 0.0
        self.op_sleep_s = 0.0
        self.lock = threading.Lock()

    def call(self, fn: Callable[[], Any], timeout_s: float = 1.0) -> Any:
        if self.delay_s == 0.0 and self.op_sleep_s == 0.0:
            return fn()
        box: dict[str, Any] = {}
        done = threading.Event()

        def run() -> None:
            time.sleep(self.delay_s)
            try:
                box["result"] = fn()
            except Exception as exc:  # noqa: BLE001 - handed to the caller
                box["error"] = exc
            done.set()

        threading.Thread(target=run, daemon=True).start()
        if not done.wait(timeout_s):
            raise TimeoutError
        if "error" in box:
            raise box["error"]
        return box["result"]

    def _rec(self, *call: Any) -> None:
        if self.op_sleep_s:
            time.sleep(self.op_sleep_s)
        with self.lock:
            self.calls.append(call)

    def status(self) -> dict[str, Any]:
        self._rec("status")
        return {"state": "PURSUIT", "theta_rad": np.array([0.1, 0.2]), "error_px": float("nan")}

    def pause(self) -> dict[str, Any]:
        self._rec("pause")
        return {"paused": True}

    def resume(self) -> dict[str, Any]:
        self._rec("resume")
        return {"paused": False}

    def set_controller(self, name: str) -> dict[str, Any]:
        if name not in ("exact", "decoupled"):
            raise CommandError(f"unknown controller {name!r}")
        self._rec("set_controller", name)
        return {"controller": name}

    def set_desired(
        self,
        u_px: float | None = None,
        v_px: float | None = None,
        x: float | None = None,
        y: float | None = None,
    ) -> dict[str, Any]:
        self._rec("set_desired", u_px, v_px, x, y)
        return {"desired_px": [u_px, v_px]}

    def home(self) -> dict[str, Any]:
        self._rec("home")
        return {"paused": True}

    def torque_off(self) -> dict[str, Any]:
        self._rec("torque_off")
        return {"torque": False}

    def reboot_servo(self, servo_id: int) -> dict[str, Any]:
        if servo_id == 13:
            raise RuntimeError("bus exploded")
        if servo_id not in (1, 2):
            raise CommandError(f"servo id {servo_id} is not part of this head")
        self._rec("reboot_servo", servo_id)
        return {"rebooted": servo_id}

    def reload(self, path: str | None = None) -> dict[str, Any]:
        self._rec("reload", path)
        return {"reloaded": path}

    def set_limits(
        self,
        axis: str,
        min_deg: float | None = None,
        max_deg: float | None = None,
        max_velocity_deg_s: float | None = None,
    ) -> dict[str, Any]:
        self._rec("set_limits", axis, min_deg, max_deg, max_velocity_deg_s)
        return {"axis": axis}


class Client:
    """A DEALER (or REQ) client of the command channel."""

    def __init__(self, ctx: zmq.Context[Any], endpoint: str, kind: int = zmq.DEALER) -> None:
        self.sock = ctx.socket(kind)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.connect(endpoint)
        self.kind = kind

    def send_frames(self, frames: list[bytes]) -> None:
        self.sock.send_multipart(frames)

    def recv(self, timeout_ms: int = RECV_MS) -> list[bytes]:
        assert self.sock.poll(timeout_ms, zmq.POLLIN), "no reply"
        return self.sock.recv_multipart()

    def raw(self, payload: bytes) -> dict[str, Any]:
        self.sock.send(payload)
        frames = self.recv()
        assert len(frames) == 1, frames
        reply: dict[str, Any] = json.loads(frames[0])
        return reply

    def request(self, cmd: str, rid: Any = None, **args: Any) -> dict[str, Any]:
        req = {"id": uuid.uuid4().hex if rid is None else rid, "cmd": cmd, **args}
        reply = self.raw(json.dumps(req).encode())
        assert reply["id"] == req["id"]
        return reply

    def close(self) -> None:
        self.sock.close(linger=0)


@pytest.fixture
def ctx() -> Iterator[zmq.Context[Any]]:
    c: zmq.Context[Any] = zmq.Context()
    yield c
    c.term()


@pytest.fixture
def fake() -> FakeDaemon:
    return FakeDaemon()


@pytest.fixture
def server(fake: FakeDaemon) -> Iterator[CommandServer]:
    srv = CommandServer(fake, "tcp://127.0.0.1:*", max_request_bytes=MAX_BYTES, reply_timeout_s=2.0)
    srv.start()
    yield srv
    srv.close()


@pytest.fixture
def client(ctx: zmq.Context[Any], server: CommandServer) -> Iterator[Client]:
    c = Client(ctx, server.endpoint)
    yield c
    c.close()


def _assert_alive(client: Client, fake: FakeDaemon) -> None:
    n = len(fake.calls)
    assert client.request("pause")["ok"] is True
    assert fake.calls[n:] == [("pause",)]


# --- every command ---------------------------------------------------------------------

CASES: list[tuple[str, dict[str, Any], tuple[Any, ...]]] = [
    ("status", {}, ("status",)),
    ("pause", {}, ("pause",)),
    ("resume", {}, ("resume",)),
    ("stop", {}, ("pause",)),
    ("set_controller", {"controller": "decoupled"}, ("set_controller", "decoupled")),
    ("set_desired", {"u_px": 420, "v_px": 300.5}, ("set_desired", 420.0, 300.5, None, None)),
    ("set_desired", {"x": -0.1, "y": 0.2}, ("set_desired", None, None, -0.1, 0.2)),
    ("home", {}, ("home",)),
    ("torque_off", {}, ("torque_off",)),
    ("reboot_servo", {"servo_id": 2}, ("reboot_servo", 2)),
    ("reload", {}, ("reload", None)),
    ("reload", {"path": "/etc/foveate.toml"}, ("reload", "/etc/foveate.toml")),
    ("set_limits", {"axis": "pan", "max_deg": 90}, ("set_limits", "pan", None, 90.0, None)),
    (
        "set_limits",
        {"axis": "tilt", "min_deg": -10, "max_deg": 10.5, "max_velocity_deg_s": 100},
        ("set_limits", "tilt", -10.0, 10.5, 100.0),
    ),
]


@pytest.mark.parametrize(("cmd", "args", "expected"), CASES)
def test_every_command_runs_its_operation_once(
    client: Client, fake: FakeDaemon, cmd: str, args: dict[str, Any], expected: tuple[Any, ...]
) -> None:
    reply = client.request(cmd, **args)
    assert reply["ok"] is True, reply
    assert set(reply) == {"id", "ok", "result"}
    assert fake.calls == [expected]


def test_results_are_plain_json(client: Client) -> None:
    reply = client.request("status")
    assert reply["result"] == {"state": "PURSUIT", "theta_rad": [0.1, 0.2], "error_px": None}


def test_help_lists_every_command_and_its_arguments(client: Client, fake: FakeDaemon) -> None:
    reply = client.request("help")
    assert reply["ok"] is True
    listed = reply["result"]["commands"]
    assert set(listed) == set(COMMANDS) >= {c for c, _, _ in CASES} | {"help"}
    assert listed["reboot_servo"]["args"]["servo_id"] == {
        "type": "integer",
        "required": True,
        "doc": COMMANDS["reboot_servo"].args["servo_id"].doc,
    }
    assert set(listed["set_limits"]["args"]) == {"axis", "min_deg", "max_deg", "max_velocity_deg_s"}
    assert listed == help_result()["commands"]
    assert fake.calls == []  # help does not touch the loop


@pytest.mark.parametrize(
    ("request_", "names"),
    [
        ({"cmd": "pause", "now": True}, "'now'"),
        ({"cmd": "status", "verbose": 1}, "'verbose'"),
        ({"cmd": "set_controller"}, "'controller'"),
        ({"cmd": "set_controller", "controller": 3}, "'controller'"),
        ({"cmd": "set_controller", "controller": "exact", "gain": 2}, "'gain'"),
        ({"cmd": "reboot_servo"}, "'servo_id'"),
        ({"cmd": "reboot_servo", "servo_id": "2"}, "'servo_id'"),
        ({"cmd": "reboot_servo", "servo_id": 2.0}, "'servo_id'"),
        ({"cmd": "reboot_servo", "servo_id": True}, "'servo_id'"),
        ({"cmd": "reboot_servo", "id_servo": 2}, "'id_servo'"),
        ({"cmd": "set_desired", "u_px": "420", "v_px": 300}, "'u_px'"),
        ({"cmd": "set_desired", "u_px": 420}, "u_px and v_px"),
        ({"cmd": "set_desired", "u_px": 1, "v_px": 2, "x": 0.0, "y": 0.0}, "x and y"),
        ({"cmd": "set_desired"}, "u_px and v_px"),
        ({"cmd": "set_desired", "u_px": [1], "v_px": 2}, "'u_px'"),
        ({"cmd": "set_limits", "max_deg": 90}, "'axis'"),
        ({"cmd": "set_limits", "axis": "pan", "max_deg": "90"}, "'max_deg'"),
        ({"cmd": "set_limits", "axis": "pan", "min_deg": None}, "'min_deg'"),
        ({"cmd": "reload", "path": 7}, "'path'"),
        ({"cmd": "reload", "file": "x.toml"}, "'file'"),
    ],
)
def test_argument_errors_name_the_argument_and_run_nothing(
    client: Client, fake: FakeDaemon, server: CommandServer, request_: dict[str, Any], names: str
) -> None:
    reply = client.request(rid="a1", **request_)
    assert reply["ok"] is False
    assert set(reply) == {"id", "ok", "error"}
    assert names in reply["error"], reply["error"]
    assert fake.calls == []
    assert server.stats["invalid"] == 1
    _assert_alive(client, fake)


def test_refusals_from_the_daemon_are_error_replies(
    client: Client, fake: FakeDaemon, server: CommandServer
) -> None:
    reply = client.request("set_controller", controller="fastest")
    assert reply == {"id": reply["id"], "ok": False, "error": "unknown controller 'fastest'"}
    reply = client.request("reboot_servo", servo_id=7)
    assert reply["ok"] is False and "servo id 7" in reply["error"]
    reply = client.request("reboot_servo", servo_id=13)  # an unexpected exception
    assert reply["ok"] is False and "RuntimeError" in reply["error"]
    assert "bus exploded" in reply["error"]
    assert server.stats["refused"] == 3
    _assert_alive(client, fake)


# --- idempotency -----------------------------------------------------------------------


def test_same_id_twice_executes_once_and_replies_the_same(
    client: Client, fake: FakeDaemon, server: CommandServer
) -> None:
    req = json.dumps({"id": "7", "cmd": "set_controller", "controller": "decoupled"}).encode()
    first = client.raw(req)
    again = client.raw(req)
    assert first == again == {"id": "7", "ok": True, "result": {"controller": "decoupled"}}
    assert fake.calls == [("set_controller", "decoupled")]
    assert server.stats["duplicates"] == 1
    # The number 7 is another id than the string "7"; so is a new id.
    assert client.request("set_controller", rid=7, controller="decoupled")["ok"]
    assert client.request("set_controller", rid="8", controller="decoupled")["ok"]
    assert len(fake.calls) == 3
    # An error reply is remembered too.
    bad = client.request("set_controller", rid="9", controller="fastest")
    assert client.request("set_controller", rid="9", controller="fastest") == bad


def test_ids_are_per_client(
    ctx: zmq.Context[Any], client: Client, fake: FakeDaemon, server: CommandServer
) -> None:
    other = Client(ctx, server.endpoint)
    try:
        assert client.request("pause", rid=1)["ok"]
        assert other.request("pause", rid=1)["ok"]
    finally:
        other.close()
    assert fake.calls == [("pause",), ("pause",)]


def test_remembered_ids_are_bounded(
    client: Client, fake: FakeDaemon, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(commands_mod, "IDS_PER_CLIENT", 4)
    for i in range(6):
        assert client.request("pause", rid=i)["ok"]
    assert client.request("pause", rid=5)["ok"]  # recent: not executed again
    assert len(fake.calls) == 6
    assert client.request("pause", rid=0)["ok"]  # forgotten: executed again
    assert len(fake.calls) == 7


# --- timeouts --------------------------------------------------------------------------


def _short_timeout_server(fake: FakeDaemon) -> CommandServer:
    srv = CommandServer(fake, "tcp://127.0.0.1:*", max_request_bytes=MAX_BYTES, reply_timeout_s=0.1)
    srv.start()
    return srv


def test_a_command_the_loop_did_not_start_in_time_times_out_and_never_runs(
    ctx: zmq.Context[Any], fake: FakeDaemon
) -> None:
    srv = _short_timeout_server(fake)
    c = Client(ctx, srv.endpoint)
    try:
        fake.delay_s = 0.4
        t0 = time.monotonic()
        reply = c.request("pause", rid="p1")
        assert time.monotonic() - t0 < 0.4 + 0.1
        assert reply["ok"] is False and reply["error"].startswith("timed out")
        assert "not executed" in reply["error"]
        time.sleep(0.6)  # the delayed operation comes up: it must not run any more
        assert fake.calls == []
        assert srv.stats["timeouts"] == 1
        # It never ran, so the same id may be retried, and now it runs.
        fake.delay_s = 0.0
        assert c.request("pause", rid="p1")["ok"] is True
        assert fake.calls == [("pause",)]
    finally:
        c.close()
        srv.close()


def test_a_command_that_runs_too_long_times_out_and_is_not_rerun(
    ctx: zmq.Context[Any], fake: FakeDaemon
) -> None:
    srv = _short_timeout_server(fake)
    c = Client(ctx, srv.endpoint)
    try:
        fake.op_sleep_s = 0.4
        reply = c.request("home", rid="h1")
        assert reply["ok"] is False and reply["error"].startswith("timed out")
        assert "may have taken effect" in reply["error"]
        time.sleep(0.6)
        assert fake.calls == [("home",)]
        fake.op_sleep_s = 0.0
        assert c.request("home", rid="h1") == reply  # same id: same reply, not re-run
        assert fake.calls == [("home",)]
    finally:
        c.close()
        srv.close()


def test_reboot_servo_gets_more_time(ctx: zmq.Context[Any], fake: FakeDaemon) -> None:
    srv = _short_timeout_server(fake)
    c = Client(ctx, srv.endpoint)
    try:
        fake.op_sleep_s = 0.3  # longer than reply_timeout_s, shorter than the reboot allowance
        assert c.request("reboot_servo", servo_id=1)["ok"] is True
        assert c.request("resume")["ok"] is False
        assert fake.calls[0] == ("reboot_servo", 1)
    finally:
        c.close()
        srv.close()


# --- malformed requests ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("payload", "rid", "says"),
    [
        (b"\xff\xfe{}", None, "UTF-8"),
        (b"not json", None, "not JSON"),
        (b'{"id": 1, "cmd": "pause"', None, "not JSON"),
        (b"[" * 3000, None, "not JSON"),
        (b'{"id": NaN, "cmd": "pause"}', None, "not JSON"),
        (b"[1, 2]", None, "JSON object"),
        (b'"pause"', None, "JSON object"),
        (b"null", None, "JSON object"),
        (b"", None, "empty"),
        (b'{"cmd": "pause"}', None, "'id'"),
        (b'{"id": true, "cmd": "pause"}', None, "'id'"),
        (b'{"id": null, "cmd": "pause"}', None, "'id'"),
        (b'{"id": [1], "cmd": "pause"}', None, "'id'"),
        (b'{"id": {"a": 1}, "cmd": "pause"}', None, "'id'"),
        (b'{"id": "x"}', "x", "'cmd'"),
        (b'{"id": "x", "cmd": 5}', "x", "'cmd'"),
        (b'{"id": "x", "cmd": null}', "x", "'cmd'"),
        (b'{"id": 3.5, "cmd": "dance"}', 3.5, "unknown command 'dance'"),
        (b'{"id": -2, "cmd": "PAUSE"}', -2, "unknown command"),
    ],
)
def test_malformed_requests_get_an_error_reply(
    client: Client,
    fake: FakeDaemon,
    server: CommandServer,
    payload: bytes,
    rid: Any,
    says: str,
) -> None:
    reply = client.raw(payload)
    assert reply["ok"] is False
    assert reply["id"] == rid
    assert says in reply["error"], reply["error"]
    assert server.stats["invalid"] == 1
    assert fake.calls == []
    _assert_alive(client, fake)


def test_oversized_requests_are_refused_unparsed(
    client: Client, fake: FakeDaemon, server: CommandServer
) -> None:
    valid = json.dumps({"id": "big", "cmd": "pause"}).encode()
    exact = valid + b" " * (MAX_BYTES - len(valid))
    assert len(exact) == MAX_BYTES
    assert client.raw(exact)["ok"] is True
    reply = client.raw(valid + b" " * (MAX_BYTES - len(valid) + 1))
    assert reply["ok"] is False and reply["id"] is None
    assert "max_request_bytes" in reply["error"] and str(MAX_BYTES + 1) in reply["error"]
    reply = client.raw(b"x" * (10 * MAX_BYTES))
    assert reply["ok"] is False and "max_request_bytes" in reply["error"]
    assert server.stats["oversized"] == 2
    assert fake.calls == [("pause",)]
    _assert_alive(client, fake)


def test_wrongly_framed_requests_get_an_error_reply(
    client: Client, fake: FakeDaemon, server: CommandServer
) -> None:
    pause = json.dumps({"id": "f", "cmd": "pause"}).encode()
    client.send_frames([pause, pause])  # two payload frames
    (reply,) = client.recv()
    assert json.loads(reply)["ok"] is False and "2 frames" in json.loads(reply)["error"]
    client.send_frames([b"", pause, pause])  # REQ-style envelope, two payload frames
    delim, reply = client.recv()
    assert delim == b"" and json.loads(reply)["id"] is None
    client.send_frames([b"", b""])  # REQ-style envelope, empty payload
    delim, reply = client.recv()
    assert "empty" in json.loads(reply)["error"]
    client.send_frames([b"", pause])  # a DEALER speaking REQ framing is answered in kind
    delim, reply = client.recv()
    assert delim == b"" and json.loads(reply)["ok"] is True
    assert server.stats["bad_frames"] == 2
    assert fake.calls == [("pause",)]
    _assert_alive(client, fake)


def test_a_message_without_a_payload_frame_is_dropped(fake: FakeDaemon) -> None:
    sent: list[list[bytes]] = []

    class Sock:
        def send_multipart(self, frames: list[bytes], flags: int = 0) -> None:
            sent.append(frames)

    srv = CommandServer(fake, "tcp://127.0.0.1:*", max_request_bytes=64, reply_timeout_s=1.0)
    srv._handle(Sock(), [b"identity"])  # type: ignore[arg-type]
    assert sent == []
    assert srv.stats["dropped"] == 1 and srv.stats["bad_frames"] == 1


# --- sockets and endpoints -------------------------------------------------------------


def test_a_req_client_is_answered_in_req_framing(
    ctx: zmq.Context[Any], server: CommandServer, fake: FakeDaemon
) -> None:
    req = Client(ctx, server.endpoint, zmq.REQ)
    try:
        for i in range(3):  # REQ strictly alternates: each request got exactly one reply
            req.sock.send_json({"id": i, "cmd": "resume"})
            assert req.sock.poll(RECV_MS, zmq.POLLIN)
            assert req.sock.recv_json() == {"id": i, "ok": True, "result": {"paused": False}}
        req.sock.send(b"garbage")
        assert req.sock.poll(RECV_MS, zmq.POLLIN)
        assert req.sock.recv_json()["id"] is None
    finally:
        req.close()
    assert fake.calls == [("resume",)] * 3


def test_ipc_endpoint(ctx: zmq.Context[Any], fake: FakeDaemon, tmp_path: Path) -> None:
    path = tmp_path / "c.sock"
    if len(str(path)) > 100:  # pragma: no cover - sun_path is ~107 bytes
        pytest.skip("tmp_path too long for an ipc:// endpoint")
    with CommandServer(
        fake, f"ipc://{path}", max_request_bytes=MAX_BYTES, reply_timeout_s=1.0
    ) as srv:
        assert srv.endpoint == f"ipc://{path}"
        c = Client(ctx, srv.endpoint)
        try:
            assert c.request("status")["ok"] is True
        finally:
            c.close()


@pytest.mark.parametrize(
    "endpoint",
    ["tcp://0.0.0.0:7711", "tcp://192.168.1.20:7711", "tcp://*:7711", "udp://127.0.0.1:7711"],
)
def test_non_loopback_endpoints_are_refused_without_curve(fake: FakeDaemon, endpoint: str) -> None:
    srv = CommandServer(fake, endpoint, max_request_bytes=MAX_BYTES, reply_timeout_s=1.0)
    with pytest.raises(ConfigError) as info:
        srv.start()
    assert info.value.key == "commands.endpoint"
    assert endpoint in str(info.value)
    assert srv.socket is None
    srv.close()


class FakeCurve:
    """Records the sockets it secures; stops a non-loopback bind from happening."""

    class Stop(Exception):
        pass

    def __init__(self, context: zmq.Context[Any]) -> None:
        self.context = context
        self.applied: list[int] = []

    def apply(self, socket: zmq.Socket[Any]) -> None:
        assert socket.context.underlying == self.context.underlying
        self.applied.append(int(socket.getsockopt(zmq.TYPE)))
        raise self.Stop  # do not actually bind all interfaces in a test


def test_with_curve_a_non_loopback_endpoint_is_allowed_and_the_socket_secured(
    ctx: zmq.Context[Any], fake: FakeDaemon
) -> None:
    curve = FakeCurve(ctx)
    srv = CommandServer(
        fake, "tcp://0.0.0.0:7711", max_request_bytes=MAX_BYTES, reply_timeout_s=1.0, curve=curve
    )
    with pytest.raises(FakeCurve.Stop):
        srv.start()
    assert curve.applied == [zmq.ROUTER]
    assert srv.socket is None
    assert not ctx.closed  # the curve's context is not the server's to terminate


def test_with_curve_a_loopback_endpoint_stays_unauthenticated(
    ctx: zmq.Context[Any], fake: FakeDaemon
) -> None:
    curve = FakeCurve(ctx)
    srv = CommandServer(
        fake, "tcp://127.0.0.1:*", max_request_bytes=MAX_BYTES, reply_timeout_s=1.0, curve=curve
    )
    with srv:
        assert srv.socket is not None and srv.socket.context.underlying == ctx.underlying
        c = Client(ctx, srv.endpoint)
        try:
            assert c.request("status")["ok"] is True
        finally:
            c.close()
    assert curve.applied == []
    assert not ctx.closed


def test_a_taken_endpoint_is_a_config_error(server: CommandServer, fake: FakeDaemon) -> None:
    other = CommandServer(fake, server.endpoint, max_request_bytes=MAX_BYTES, reply_timeout_s=1.0)
    with pytest.raises(ConfigError, match="cannot bind") as info:
        other.start()
    assert info.value.key == "commands.endpoint"


def test_close_stops_the_thread_and_is_idempotent(fake: FakeDaemon) -> None:
    srv = CommandServer(fake, "tcp://127.0.0.1:*", max_request_bytes=64, reply_timeout_s=1.0)
    srv.start()
    thread = srv._thread
    assert thread is not None and thread.is_alive()
    t0 = time.monotonic()
    srv.close()
    assert not thread.is_alive() and time.monotonic() - t0 < 2.0
    srv.close()


# --- fuzz ------------------------------------------------------------------------------

_json = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner),
    max_leaves=12,
)
_requests = st.fixed_dictionaries(
    {
        "id": st.one_of(st.text(max_size=8), st.integers(), _json),
        "cmd": st.sampled_from([*COMMANDS, "nope"]),
    },
    optional={
        k: _json
        for k in ("controller", "u_px", "v_px", "x", "y", "servo_id", "axis", "path", "min_deg")
    },
)
_payloads = st.one_of(
    st.binary(max_size=300),
    _json.map(lambda v: json.dumps(v).encode()),
    _requests.map(lambda v: json.dumps(v).encode()),
)


@settings(
    max_examples=200,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(payload=_payloads)
def test_fuzz_every_message_is_answered(
    client: Client, fake: FakeDaemon, server: CommandServer, payload: bytes
) -> None:
    reply = client.raw(payload)
    assert set(reply) in ({"id", "ok", "result"}, {"id", "ok", "error"})
    assert isinstance(reply["ok"], bool)
    try:
        sent = json.loads(payload)
    except ValueError:
        sent = None
    if isinstance(sent, dict) and "id" in sent and reply["id"] is not None:
        assert reply["id"] == sent["id"]
    _assert_alive(client, fake)


# --- the real daemon on the simulated rig ----------------------------------------------


def test_real_daemon_on_the_simulated_rig(ctx: zmq.Context[Any], tmp_path: Path) -> None:
    from foveate.daemon.app.service import Daemon

    cfg = sim_config(status={"endpoint": f"ipc://{tmp_path / 's.sock'}"})
    daemon = Daemon(cfg)
    daemon.start()
    srv = CommandServer(
        daemon, "tcp://127.0.0.1:*", max_request_bytes=MAX_BYTES, reply_timeout_s=10.0
    )
    loop = threading.Thread(target=daemon.run, daemon=True)
    c: Client | None = None
    try:
        srv.start()
        loop.start()
        c = Client(ctx, srv.endpoint)

        def wait_status(pred: Callable[[dict[str, Any]], bool]) -> dict[str, Any]:
            assert c is not None
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                reply = c.request("status")
                assert reply["ok"] is True, reply
                if pred(reply["result"]):
                    return reply["result"]
                time.sleep(0.01)
            raise AssertionError(f"status never satisfied the condition: {reply}")

        st0 = wait_status(lambda s: "controller" in s)
        assert st0["controller"] == "exact" and st0["schema"] == "foveate.status/1"

        reply = c.request("set_controller", controller="decoupled")
        assert reply["ok"] is True and reply["result"] == {"controller": "decoupled"}
        assert daemon.rig.loop.controller is not None
        wait_status(lambda s: s.get("controller") == "decoupled")
        bad = c.request("set_controller", controller="fastest")
        assert bad["ok"] is False and "fastest" in bad["error"]

        assert c.request("pause")["result"] == {"paused": True}
        assert daemon.rig.loop.paused is True
        assert c.request("resume")["result"] == {"paused": False}
        assert daemon.rig.loop.paused is False
        assert c.request("stop")["result"] == {"paused": True}
        assert daemon.rig.loop.paused is True

        reply = c.request("set_desired", u_px=420, v_px=300)
        assert reply["ok"] is True
        assert np.allclose(reply["result"]["desired_px"], [420.0, 300.0])
        assert np.allclose(daemon.rig.desired_px, [420.0, 300.0])
        wait_status(lambda s: np.allclose(s.get("desired_px", [0, 0]), [420.0, 300.0]))
        outside = c.request("set_desired", u_px=5000, v_px=300)
        assert outside["ok"] is False and "outside" in outside["error"]
        assert srv.stats["timeouts"] == 0
    finally:
        if c is not None:
            c.close()
        srv.close()
        daemon.stop_event.set()
        loop.join(timeout=10.0)
        daemon.shutdown()
    assert not loop.is_alive()


# --- foveate cmd -----------------------------------------------------------------------


def _cli(*args: str, timeout_s: float = 20.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "foveate.daemon.cli.cmd", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def test_cli_sends_a_command_and_prints_the_reply(server: CommandServer, fake: FakeDaemon) -> None:
    proc = _cli("--endpoint", server.endpoint, "set_controller", "controller=decoupled")
    assert proc.returncode == 0, proc.stderr
    reply = json.loads(proc.stdout)
    assert reply["ok"] is True and reply["result"] == {"controller": "decoupled"}
    assert fake.calls == [("set_controller", "decoupled")]

    proc = _cli("--endpoint", server.endpoint, "reboot_servo", "servo_id=9")
    assert proc.returncode == 1
    assert "servo id 9" in json.loads(proc.stdout)["error"]

    raw = json.dumps({"cmd": "set_desired", "x": 0.25, "y": -0.5})
    proc = _cli("--endpoint", server.endpoint, "--json", raw)
    assert proc.returncode == 0, proc.stderr
    assert fake.calls[-1] == ("set_desired", None, None, 0.25, -0.5)


def test_cli_without_a_daemon_exits_69(tmp_path: Path) -> None:
    proc = _cli("--endpoint", f"ipc://{tmp_path / 'none.sock'}", "--timeout", "0.3", "status")
    assert proc.returncode == 69
    assert "no reply" in proc.stderr and proc.stdout == ""


def test_cli_in_process(
    server: CommandServer, fake: FakeDaemon, capsys: pytest.CaptureFixture[str]
) -> None:
    from foveate.daemon.cli.cmd import build_request, main, parse_value

    assert parse_value("2") == 2 and parse_value('"2"') == "2" and parse_value("abc") == "abc"
    assert parse_value("[1, 2]") == [1, 2] and parse_value("true") is True
    req = build_request("set_limits", ["axis=pan", "max_deg=90", "name=a=b"])
    assert req["cmd"] == "set_limits" and req["max_deg"] == 90 and req["name"] == "a=b"
    assert isinstance(req["id"], str) and req["id"] != build_request("x", [])["id"]

    assert main(["--endpoint", server.endpoint, "set_limits", "axis=tilt", "min_deg=-5"]) == 0
    assert fake.calls == [("set_limits", "tilt", -5.0, None, None)]
    assert json.loads(capsys.readouterr().out)["ok"] is True
    assert main(["--endpoint", server.endpoint, "pause", "oops"]) == 64
    assert main(["--endpoint", server.endpoint, "--json", "not json"]) == 1
    assert json.loads(capsys.readouterr().out)["id"] is None
    assert main(["--endpoint", server.endpoint]) == 64
    assert fake.calls == [("set_limits", "tilt", -5.0, None, None)]
