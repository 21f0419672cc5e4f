"""The dashboard's server: HTTP + WebSocket (aiohttp), bridging a daemon's ZMQ streams.

It subscribes to the status stream (topics ``status``, ``snapshot``, ``event``) and the
preview stream, and forwards them to every open page over a WebSocket: JSON text messages
``{"type": "status" | "snapshot" | "event", "msg": …}`` and ``{"type": "conn", …}`` (whether
a daemon is there), and binary preview messages (4 bytes big-endian meta length, the meta
JSON, the JPEG). Status samples are sent to a page at most every :data:`STATUS_BATCH_S`,
those that came in between as one ``{"type": "batch", "msgs": [...]}`` (every sample
reaches the page, in order); any other message goes at once (with the samples before it).
A slow page never holds anything up: each page has a small queue for text and a one-frame
slot for the preview; what does not fit is dropped. Preview frames are flow-controlled:
after a frame the next goes to that page only when it answers ``{"ack": seq}`` (it drew
the frame) or :data:`FRAME_ACK_TIMEOUT_S` passed; meanwhile the newest frame waits in the
slot, older ones are dropped — a page that cannot keep up (or a hidden tab, which draws
nothing) is sent fewer frames instead of frames it would throw away.

The page sends ``{"cmd": …, <args>, "id"?: …}``; the server forwards it to the daemon's
command channel (a DEALER; the daemon validates it like any other client's) and answers
``{"type": "reply", "id": …, "ok": …, "result" | "error": …}``. With ``read_only`` every
command is refused here. The dashboard never talks to the servos.

Security: a ``token`` (required for a non-loopback bind; see :func:`check_dashboard_bind`)
is checked on every HTTP and WebSocket request: ``/?token=…`` sets an HttpOnly cookie
that later requests (the WebSocket upgrade included) carry.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hmac
import ipaddress
import itertools
import json
import logging
import os
import re
import struct
import time
from collections.abc import Callable
from importlib import resources
from typing import Any

import zmq
import zmq.asyncio
from aiohttp import WSMsgType, web

from foveate.control.errors import FoveateError

log = logging.getLogger(__name__)

COOKIE = "foveate_dashboard_token"
#: No status message for this long: the page says there is no daemon.
NO_DAEMON_AFTER_S = 2.5
#: Text messages queued per page before newer ones are dropped.
PAGE_QUEUE = 256
#: Status samples go to a page at most this often (those in between batched): the page
#: draws its numbers at 10 Hz and its plots at 5 Hz, so a shorter interval would only cost
#: more messages (a change of state, an event, a reply is not held back by it).
STATUS_BATCH_S = 0.1
#: After a preview frame, the next goes to the page when it acknowledges the last one, or
#: after this long without an acknowledgement (a page that does not answer still gets a
#: frame this often).
FRAME_ACK_TIMEOUT_S = 1.0
#: A page's acknowledgement of a preview frame: ``{"ack": <seq>}`` and nothing else.
_ACK = re.compile(r'\{\s*"ack"\s*:\s*\d+\s*\}')
#: A command not answered by the daemon within this time gets an error reply.
COMMAND_TIMEOUT_S = 5.0
#: A reply that comes after the timeout still reaches the page (marked late) this long.
LATE_REPLY_S = 60.0
#: Largest WebSocket message accepted from a page.
MAX_WS_MESSAGE_BYTES = 16384
#: Status fields whose change is sent to the pages at once, not with the next batch.
_SHOWN_AT_ONCE = ("state", "paused", "controller", "faults")
STATIC_FILES = {
    "index.html": "text/html",
    "app.js": "text/javascript",
    "plots.js": "text/javascript",
    "style.css": "text/css",
}


class DashboardBindError(FoveateError, ValueError):
    """The dashboard may not listen where it was asked to; the message says how to."""


def is_loopback_host(host: str) -> bool:
    """True for ``localhost`` and loopback IP addresses."""
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_dashboard_bind(host: str, token: str | None) -> None:
    """Refuse a non-loopback bind without a token."""
    if not is_loopback_host(host) and not token:
        raise DashboardBindError(
            f"--bind {host}: a dashboard reachable from other hosts needs a token; "
            "pass --token-file FILE (the token is generated and printed once when the file "
            "does not exist), or bind 127.0.0.1"
        )


@dataclasses.dataclass(frozen=True)
class DashboardSettings:
    """Where the dashboard listens and which daemon it shows."""

    host: str = "127.0.0.1"
    port: int = 7720
    status_endpoint: str = "tcp://127.0.0.1:7710"
    commands_endpoint: str = "tcp://127.0.0.1:7711"
    preview_endpoint: str = "tcp://127.0.0.1:7712"
    token: str | None = None
    read_only: bool = False
    #: The server's scheduling priority (Linux nice, raised to this, never lowered): it
    #: yields the CPU to the daemon's loop on the same machine.
    nice: int = 10


class _Page:
    """One open WebSocket: a bounded text queue and a one-frame preview slot."""

    def __init__(self, ws: web.WebSocketResponse) -> None:
        self.ws = ws
        self.text: list[str] = []
        self.urgent = False  # a message other than a status sample is queued
        self.last_text_s = -float("inf")
        self.timer: asyncio.TimerHandle | None = None
        self.frame: bytes | None = None
        #: When the last frame was sent and not yet acknowledged (None: the page may get one).
        self.unacked_since_s: float | None = None
        self.frame_timer: asyncio.TimerHandle | None = None
        self.wake = asyncio.Event()
        self.dropped = 0
        self.sent_frames = 0
        self.sent_text = 0  # WebSocket text messages sent (a batch counts once)

    def send_text(self, data: str, *, batch: bool = False) -> None:
        """Queue a text message; ``batch`` ones (status samples) may wait for the next
        batch, any other goes out at once with what is queued before it."""
        if len(self.text) >= PAGE_QUEUE:
            self.dropped += 1
        else:
            self.text.append(data)
            self.urgent = self.urgent or not batch
        self.wake.set()

    def due(self) -> None:
        self.timer = None
        self.wake.set()

    def take_text(self) -> str:
        """What is queued, as one message."""
        texts, self.text, self.urgent = self.text, [], False
        return texts[0] if len(texts) == 1 else '{"type":"batch","msgs":[' + ",".join(texts) + "]}"

    def send_frame(self, data: bytes) -> None:
        """Keep the newest frame for the page (one not yet sent is dropped)."""
        if self.frame is not None:
            self.dropped += 1
        self.frame = data
        self.wake.set()

    def ack(self) -> None:
        """The page drew the last frame it got: it may have the next."""
        self.unacked_since_s = None
        if self.frame_timer is not None:
            self.frame_timer.cancel()
            self.frame_timer = None
        self.wake.set()

    def frame_due(self) -> None:
        self.frame_timer = None
        self.wake.set()

    def take_frame(self, now_s: float, loop: asyncio.AbstractEventLoop) -> bytes | None:
        """The frame to send now, if any and the page may have it; else, with a frame
        waiting for an acknowledgement, a wake-up when that waiting times out."""
        if self.frame is None:
            return None
        since = self.unacked_since_s
        if since is not None and now_s - since < FRAME_ACK_TIMEOUT_S:
            if self.frame_timer is None:
                self.frame_timer = loop.call_later(
                    since + FRAME_ACK_TIMEOUT_S - now_s, self.frame_due
                )
            return None
        frame, self.frame = self.frame, None
        self.unacked_since_s = now_s
        self.sent_frames += 1
        return frame

    def cancel_timers(self) -> None:
        for timer in (self.timer, self.frame_timer):
            if timer is not None:
                timer.cancel()
        self.timer = self.frame_timer = None


class Dashboard:
    """The server; :meth:`start` in a running event loop, :meth:`close` to stop."""

    def __init__(self, settings: DashboardSettings) -> None:
        self.s = settings
        self.pages: set[_Page] = set()
        self.context = zmq.asyncio.Context()
        self.last_status_s: float | None = None
        self.connected = False
        self.rig_name: str | None = None
        self._shown: tuple[str, ...] = ()
        self.forwarded = 0
        self._ids = itertools.count(1)
        self._pending: dict[str, asyncio.Future[dict[str, Any]]] = {}
        #: Commands past their timeout: where a late reply goes, and until when.
        self._late: dict[str, tuple[Callable[[dict[str, Any]], None], float]] = {}
        self._tasks: list[asyncio.Task[None]] = []
        self._dealer: zmq.asyncio.Socket | None = None
        self._runner: web.AppRunner | None = None
        self.port: int | None = None

    # -- the HTTP side ---------------------------------------------------------------------

    def app(self) -> web.Application:
        app = web.Application(middlewares=[self._auth], client_max_size=64 * 1024)
        app.router.add_get("/", self._index)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/api/info", self._info)
        app.router.add_get("/ws", self._ws)
        return app

    @web.middleware
    async def _auth(self, request: web.Request, handler: Any) -> web.StreamResponse:
        token = self.s.token
        if not token:
            return await handler(request)
        given = request.query.get("token") or request.cookies.get(COOKIE) or ""
        if not hmac.compare_digest(given.encode(), token.encode()):
            return web.Response(
                status=401,
                text="this dashboard needs its token: open it as /?token=<token> (printed when "
                "it started, or the contents of its --token-file)\n",
            )
        response = await handler(request)
        if request.query.get("token"):
            response.set_cookie(COOKIE, token, httponly=True, samesite="Strict")
        return response

    async def _index(self, request: web.Request) -> web.StreamResponse:
        return self._file("index.html")

    async def _static(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["name"]
        if name not in STATIC_FILES:
            raise web.HTTPNotFound(text=f"no such file: {name}")
        return self._file(name)

    def _file(self, name: str) -> web.Response:
        body = resources.files("foveate.daemon.dashboard").joinpath("static", name).read_bytes()
        return web.Response(
            body=body,
            content_type=STATIC_FILES[name],
            charset="utf-8",
            headers={"Cache-Control": "no-cache"},
        )

    async def _info(self, request: web.Request) -> web.StreamResponse:
        return web.json_response(self.info())

    def info(self) -> dict[str, Any]:
        """What the page shows about where it looks."""
        return {
            "type": "info",
            "status_endpoint": self.s.status_endpoint,
            "commands_endpoint": self.s.commands_endpoint,
            "preview_endpoint": self.s.preview_endpoint,
            "read_only": self.s.read_only,
            "connected": self.connected,
            "rig_name": self.rig_name,
        }

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        # No permessage-deflate: the JPEGs do not compress, and deflating (and the page
        # inflating) every message cost more CPU than anything else on either side.
        ws = web.WebSocketResponse(
            heartbeat=10.0, max_msg_size=MAX_WS_MESSAGE_BYTES, compress=False
        )
        await ws.prepare(request)
        page = _Page(ws)
        self.pages.add(page)
        page.send_text(json.dumps(self.info()))
        sender = asyncio.create_task(self._sender(page))
        try:
            async for msg in ws:
                if msg.type is WSMsgType.TEXT:
                    if _ACK.fullmatch(msg.data):
                        page.ack()  # the page drew a frame (not a command: no reply)
                        continue
                    asyncio.create_task(self._from_page(page, msg.data))
                elif msg.type is WSMsgType.BINARY:
                    page.send_text(_reply(None, False, error="binary messages are not accepted"))
                elif msg.type is WSMsgType.ERROR:
                    log.info("page connection error: %s", ws.exception())
        finally:
            self.pages.discard(page)
            page.cancel_timers()
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sender
        return ws

    async def _sender(self, page: _Page) -> None:
        ws = page.ws
        loop = asyncio.get_running_loop()
        clock = loop.time
        try:
            while not ws.closed:
                await page.wake.wait()
                page.wake.clear()
                frame = page.take_frame(clock(), loop)
                if frame is not None:
                    await ws.send_bytes(frame)
                if not page.text:
                    continue
                wait_s = page.last_text_s + STATUS_BATCH_S - clock()
                if wait_s > 0 and not page.urgent:
                    # Only samples: the batch fills until it is due (or something else
                    # comes: a frame, a reply, a change of state).
                    if page.timer is None:
                        page.timer = loop.call_later(wait_s, page.due)
                    continue
                if page.timer is not None:
                    page.timer.cancel()
                    page.timer = None
                page.last_text_s = clock()
                page.sent_text += 1
                await ws.send_str(page.take_text())
        except (ConnectionError, RuntimeError) as exc:
            log.debug("page gone: %s", exc)

    async def _from_page(self, page: _Page, data: str) -> None:
        try:
            request = json.loads(data)
        except ValueError as exc:
            page.send_text(_reply(None, False, error=f"message is not JSON: {exc}"))
            return
        if not isinstance(request, dict):
            page.send_text(_reply(None, False, error="a message must be a JSON object"))
            return
        rid = request.pop("id", None)
        if not isinstance(rid, str | int) or isinstance(rid, bool):
            rid = None
        if not isinstance(request.get("cmd"), str):
            page.send_text(_reply(rid, False, error="a message needs a 'cmd' (a string)"))
            return
        if self.s.read_only:
            page.send_text(_reply(rid, False, error="this dashboard is read-only (--read-only)"))
            return

        def late(reply: dict[str, Any]) -> None:
            page.send_text(
                _reply(rid, reply.get("ok", False), reply.get("result"), reply.get("error"), True)
            )

        reply = await self.command(request, on_late=late)
        page.send_text(_reply(rid, reply.get("ok", False), reply.get("result"), reply.get("error")))

    # -- the daemon side -------------------------------------------------------------------

    async def command(
        self,
        request: dict[str, Any],
        on_late: Callable[[dict[str, Any]], None] | None = None,
    ) -> dict[str, Any]:
        """Send one command to the daemon's command channel and wait for its reply.

        After :data:`COMMAND_TIMEOUT_S` the reply is an error (no reply in time); if the
        daemon's reply still comes within :data:`LATE_REPLY_S`, ``on_late`` gets it (the
        command may have been carried out after all)."""
        if self._dealer is None:
            return {"ok": False, "error": "the dashboard is not running"}
        cid = f"dashboard-{next(self._ids)}"
        fut: asyncio.Future[dict[str, Any]] = asyncio.get_running_loop().create_future()
        self._pending[cid] = fut
        try:
            # Never queued for later: with no daemon connected (IMMEDIATE) the send fails
            # now, and a daemon that comes back does not execute what was refused here.
            await self._dealer.send(json.dumps({**request, "id": cid}).encode(), zmq.NOBLOCK)
        except zmq.Again:
            self._pending.pop(cid, None)
            return {
                "ok": False,
                "error": f"no daemon at {self.s.commands_endpoint}: the command was not sent",
            }
        except (TypeError, ValueError) as exc:
            self._pending.pop(cid, None)
            return {"ok": False, "error": f"cannot send that command: {exc}"}
        try:
            self.forwarded += 1
            return await asyncio.wait_for(fut, COMMAND_TIMEOUT_S)
        except TimeoutError:
            if on_late is not None:
                self._drop_expired_late()
                self._late[cid] = (on_late, time.monotonic() + LATE_REPLY_S)
            return {
                "ok": False,
                "error": f"no reply from the daemon at {self.s.commands_endpoint} within "
                f"{COMMAND_TIMEOUT_S} s",
            }
        finally:
            self._pending.pop(cid, None)

    def _drop_expired_late(self) -> None:
        """Forget the commands whose late reply never came within :data:`LATE_REPLY_S`."""
        now = time.monotonic()
        for cid in [c for c, (_, until) in self._late.items() if until < now]:
            del self._late[cid]

    async def _replies(self) -> None:
        assert self._dealer is not None
        while True:
            data = await self._dealer.recv()
            try:
                reply = json.loads(data)
                fut = self._pending.get(reply.get("id"))
            except (ValueError, AttributeError):
                log.warning("unreadable reply from the command channel")
                continue
            if fut is not None and not fut.done():
                fut.set_result(reply)
                continue
            self._drop_expired_late()
            late = self._late.pop(str(reply.get("id")), None)
            if late is not None:
                log.info("late reply from the daemon to %s", reply.get("id"))
                late[0](reply)

    async def _status(self) -> None:
        sub = self.context.socket(zmq.SUB)
        sub.setsockopt(zmq.LINGER, 0)
        sub.setsockopt(zmq.RCVHWM, 200)
        for topic in (b"status", b"snapshot", b"event"):
            sub.setsockopt(zmq.SUBSCRIBE, topic)
        sub.connect(self.s.status_endpoint)
        try:
            while True:
                if not await sub.poll(500):
                    continue
                # Everything that is there, with one wake-up of the event loop.
                while True:
                    try:
                        frames = await sub.recv_multipart(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    self._on_status(frames)
        finally:
            sub.close(linger=0)

    def _on_status(self, frames: list[bytes]) -> None:
        """One message of the status stream, forwarded to every page as it came."""
        if len(frames) != 2:
            return
        name = frames[0].decode("ascii", "replace")
        try:
            msg = json.loads(frames[1])
            raw = frames[1].decode()
        except ValueError:
            log.warning("unreadable %s message from the daemon", name)
            return
        batch = False
        if name in ("status", "snapshot"):
            self.last_status_s = time.monotonic()
            if isinstance(msg, dict):
                self.rig_name = msg.get("rig_name", self.rig_name)
                # A sample that changes what the page shows as state goes at once.
                shown = tuple(repr(msg.get(k)) for k in _SHOWN_AT_ONCE)
                batch = name == "status" and shown == self._shown
                self._shown = shown
            if not self.connected:
                self.connected = True
                self._broadcast(json.dumps(self.info() | {"type": "conn"}))
        # The daemon's JSON as it came (it parsed above), not serialized again.
        self._broadcast(f'{{"type":{json.dumps(name)},"msg":{raw}}}', batch=batch)

    async def _preview(self) -> None:
        sub = self.context.socket(zmq.SUB)
        sub.setsockopt(zmq.LINGER, 0)
        sub.setsockopt(zmq.RCVHWM, 2)
        sub.setsockopt(zmq.SUBSCRIBE, b"preview")
        sub.connect(self.s.preview_endpoint)
        try:
            while True:
                if not await sub.poll(500):
                    continue
                frames = await sub.recv_multipart()
                if len(frames) != 3 or not self.pages:
                    continue
                meta, jpeg = frames[1], frames[2]
                data = struct.pack(">I", len(meta)) + meta + jpeg
                for page in list(self.pages):
                    page.send_frame(data)
        finally:
            sub.close(linger=0)

    async def _watch(self) -> None:
        while True:
            await asyncio.sleep(0.5)
            alive = (
                self.last_status_s is not None
                and time.monotonic() - self.last_status_s < NO_DAEMON_AFTER_S
            )
            if alive != self.connected:
                self.connected = alive
                self._broadcast(json.dumps(self.info() | {"type": "conn"}))

    def _broadcast(self, data: str, *, batch: bool = False) -> None:
        for page in list(self.pages):
            page.send_text(data, batch=batch)

    # -- life cycle ------------------------------------------------------------------------

    async def start(self) -> None:
        """Connect to the daemon's endpoints (ZMQ reconnects by itself) and listen."""
        check_dashboard_bind(self.s.host, self.s.token)
        dealer = self.context.socket(zmq.DEALER)
        dealer.setsockopt(zmq.LINGER, 0)
        dealer.setsockopt(zmq.SNDHWM, 100)
        dealer.setsockopt(zmq.IMMEDIATE, 1)  # queue only to a connected daemon
        dealer.connect(self.s.commands_endpoint)
        self._dealer = dealer
        for coro in (self._status(), self._preview(), self._watch(), self._replies()):
            self._tasks.append(asyncio.create_task(coro))
        self._runner = web.AppRunner(self.app(), access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.s.host, self.s.port)
        await site.start()
        server = getattr(site, "_server", None)
        sockets = getattr(server, "sockets", None) or []
        self.port = sockets[0].getsockname()[1] if sockets else self.s.port
        log.info("dashboard on http://%s:%s/", self.s.host, self.port)

    async def close(self) -> None:
        """Close the pages, stop the tasks, close the sockets (linger 0)."""
        for page in list(self.pages):
            await page.ws.close()
        if self._runner is not None:
            await self._runner.cleanup()
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, zmq.ZMQError):
                await task
        if self._dealer is not None:
            self._dealer.close(linger=0)
            self._dealer = None
        self.context.term()

    def url(self) -> str:
        host = self.s.host if ":" not in self.s.host else f"[{self.s.host}]"
        return f"http://{host}:{self.port or self.s.port}/"


def _reply(rid: Any, ok: bool, result: Any = None, error: Any = None, late: bool = False) -> str:
    out: dict[str, Any] = {"type": "reply", "id": rid, "ok": bool(ok)}
    if late:
        out["late"] = True  # after the error reply of the timeout
    if ok:
        out["result"] = result
    else:
        out["error"] = error if isinstance(error, str) else "refused"
    return json.dumps(out)


def lower_priority(nice: int) -> None:
    """Raise this thread's nice value to ``nice`` (never lower it); threads started
    afterwards (ZMQ's, the event loop's executor) inherit it."""
    try:
        current = os.getpriority(os.PRIO_PROCESS, 0)
        if nice > current:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
    except OSError as exc:
        log.debug("could not lower the dashboard's priority: %s", exc)


async def serve(settings: DashboardSettings, stop: asyncio.Event, ready: Any = None) -> None:
    """Run a dashboard until ``stop`` is set; ``ready(dashboard)`` once it listens."""
    lower_priority(settings.nice)
    dash = Dashboard(settings)
    await dash.start()
    try:
        if ready is not None:
            ready(dash)
        await stop.wait()
    finally:
        await dash.close()
