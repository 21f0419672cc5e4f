"""The dashboard server without a browser: tokens, read-only, no daemon, bad messages;
and the preview stream encodes only while someone subscribes."""

from __future__ import annotations

import asyncio
import itertools
import json
import time
import urllib.error
import urllib.request
from typing import Any

import numpy as np
import pytest
import zmq
import zmq.asyncio
from aiohttp import ClientSession, CookieJar

from foveate.daemon.dashboard.server import (
    COOKIE,
    Dashboard,
    DashboardBindError,
    DashboardSettings,
    check_dashboard_bind,
)
from foveate.daemon.io.preview import PreviewPublisher
from foveate.drivers.interfaces import Frame

from .conftest import free_port, start_dashboard


def test_non_loopback_bind_needs_a_token() -> None:
    with pytest.raises(DashboardBindError, match="--token-file"):
        check_dashboard_bind("0.0.0.0", None)
    check_dashboard_bind("0.0.0.0", "x" * 24)
    check_dashboard_bind("127.0.0.1", None)
    check_dashboard_bind("::1", None)


def _nowhere() -> dict[str, str]:
    return {k: f"tcp://127.0.0.1:{free_port()}" for k in ("status", "commands", "preview")}


def _settings(e: dict[str, str], **kw: object) -> DashboardSettings:
    """A dashboard on a free port, on the daemon endpoints ``e``."""
    return DashboardSettings(
        port=0,
        status_endpoint=e["status"],
        commands_endpoint=e["commands"],
        preview_endpoint=e["preview"],
        **kw,  # type: ignore[arg-type]
    )


def _run(coro):  # type: ignore[no-untyped-def]
    return asyncio.run(coro)


def test_token_is_checked_on_http_and_websocket_and_set_as_httponly_cookie() -> None:
    async def main() -> None:
        e = _nowhere()
        dash = Dashboard(_settings(e, token="s3cret-token-0123456789"))
        await dash.start()
        try:
            base = dash.url()
            # unsafe: keep cookies of an IP-address host, as browsers do
            async with ClientSession(cookie_jar=CookieJar(unsafe=True)) as s:
                r = await s.get(base)
                assert r.status == 401 and "token" in await r.text()
                r = await s.get(base + "static/app.js")
                assert r.status == 401
                r = await s.get(base + "?token=wrong")
                assert r.status == 401
                r = await s.get(base + "?token=s3cret-token-0123456789")
                assert r.status == 200
                assert "HttpOnly" in r.headers["Set-Cookie"] and COOKIE in r.headers["Set-Cookie"]
                # The cookie now carries the token: the WebSocket upgrade succeeds.
                ws = await s.ws_connect(base + "ws")
                info = json.loads((await ws.receive()).data)
                assert info["type"] == "info" and info["connected"] is False
                await ws.close()
            async with ClientSession() as s:
                with pytest.raises(Exception, match="401"):
                    await s.ws_connect(base + "ws")
        finally:
            await dash.close()

    _run(main())


def test_read_only_refuses_commands_and_bad_messages_are_answered() -> None:
    async def main() -> None:
        e = _nowhere()
        ro = Dashboard(_settings(e, read_only=True))
        await ro.start()
        try:
            async with ClientSession() as s:
                ws = await s.ws_connect(ro.url() + "ws")
                info = json.loads((await ws.receive()).data)
                assert info["read_only"] is True
                for bad, why in [
                    ("not json", "not JSON"),
                    ("[1, 2]", "JSON object"),
                    ('{"id": 3}', "'cmd'"),
                    ('{"id": 4, "cmd": "pause"}', "read-only"),
                ]:
                    await ws.send_str(bad)
                    while True:
                        m = json.loads((await ws.receive(timeout=5)).data)
                        if m["type"] == "reply":
                            break
                    assert m["ok"] is False and why in m["error"], (bad, m)
                await ws.send_bytes(b"\x00\x01")
                m = json.loads((await ws.receive(timeout=5)).data)
                assert m["ok"] is False
                await ws.close()
        finally:
            await ro.close()
        assert ro.forwarded == 0  # nothing reached a command channel

    _run(main())


def test_cli_without_a_daemon_serves_the_page_saying_so() -> None:
    e = _nowhere()
    proc, url = start_dashboard(e)
    try:
        page = urllib.request.urlopen(url, timeout=5).read().decode()
        assert "<canvas" in page and "app.js" in page
        info = json.loads(urllib.request.urlopen(url + "api/info", timeout=5).read())
        assert info["connected"] is False and info["status_endpoint"] == e["status"]
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(url + "static/../../etc/passwd", timeout=5)
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_cli_refuses_a_bad_bind() -> None:
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "foveate.daemon", "dashboard", "--bind", "nonsense"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "HOST:PORT" in proc.stderr


def _frame(seq: int) -> Frame:
    img = np.zeros((480, 640, 3), np.uint8)
    img[200:260, 300:360] = (0, 0, 255)
    return Frame(img, time.monotonic(), seq)


def _watch(ctx: zmq.Context[Any], pub: PreviewPublisher) -> Any:
    """A preview subscriber, once the publisher has seen its subscription."""
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, b"preview")
    sub.connect(pub.endpoint)
    end = time.monotonic() + 5
    while pub.subscribers == 0 and time.monotonic() < end:
        time.sleep(0.01)
    assert pub.subscribers == 1
    return sub


def test_preview_encodes_only_while_subscribed_and_drops_instead_of_queueing() -> None:
    ctx = zmq.Context()
    ticks = itertools.count()
    # a clock that moves 2 ms per look: every offer of the burst is due (fps = 1000)
    pub = PreviewPublisher("tcp://127.0.0.1:*", fps=1000, jpeg_quality=70, max_width_px=320,
                           context=ctx, clock=lambda: 0.002 * next(ticks))  # fmt: skip
    try:
        for i in range(20):
            pub.offer(_frame(i), None)
        time.sleep(0.1)
        assert pub.offered == 0 and pub.sent == 0  # nobody watches: nothing encoded
        sub = _watch(ctx, pub)
        # A burst faster than the encoder: the mailbox keeps only the newest.
        for i in range(100, 400):
            pub.offer(_frame(i), None)
        assert sub.poll(3000)
        topic, meta, jpeg = sub.recv_multipart()
        m = json.loads(meta)
        assert topic == b"preview" and jpeg[:2] == b"\xff\xd8"
        assert (m["width_px"], m["full_width_px"], m["scale"]) == (320, 640, 0.5)
        assert pub.dropped > 0 and pub.offered == 300
        sub.close(linger=0)
        end = time.monotonic() + 5
        while pub.subscribers != 0 and time.monotonic() < end:
            time.sleep(0.01)
        assert pub.subscribers == 0
    finally:
        pub.close()
        ctx.destroy(linger=0)  # closes a socket a failed assertion left open


def test_a_reply_after_the_timeout_still_reaches_the_page_marked_late(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from foveate.daemon.dashboard import server

    monkeypatch.setattr(server, "COMMAND_TIMEOUT_S", 0.3)

    async def main() -> None:
        e = _nowhere()
        ctx = zmq.asyncio.Context()
        slow = ctx.socket(zmq.ROUTER)  # a daemon that answers 0.8 s late
        slow.setsockopt(zmq.LINGER, 0)
        slow.bind(e["commands"])
        dash = Dashboard(_settings(e))
        await dash.start()
        try:

            async def answer_late() -> None:
                envelope_and_data = await asyncio.wait_for(slow.recv_multipart(), 10)
                *envelope, data = envelope_and_data
                request = json.loads(data)
                await asyncio.sleep(0.8)
                reply = {"id": request["id"], "ok": True, "result": {"paused": True}}
                await slow.send_multipart([*envelope, json.dumps(reply).encode()])

            async with ClientSession() as s:
                ws = await s.ws_connect(dash.url() + "ws")
                await ws.receive(timeout=5)  # info
                await asyncio.sleep(0.5)  # the dealer connects to the daemon (IMMEDIATE)
                task = asyncio.create_task(answer_late())
                await ws.send_str('{"id": 7, "cmd": "pause"}')
                replies = []
                while len(replies) < 2:
                    m = json.loads((await ws.receive(timeout=10)).data)
                    if m["type"] == "reply":
                        replies.append(m)
                await task
                first, second = replies
                assert first["id"] == 7 and first["ok"] is False and "within" in first["error"]
                assert "late" not in first
                assert second == {
                    "type": "reply",
                    "id": 7,
                    "ok": True,
                    "result": {"paused": True},
                    "late": True,
                }
                await ws.close()
        finally:
            await dash.close()
            slow.close(linger=0)
            ctx.term()

    _run(main())


def test_a_preview_after_ticks_is_encoded_after_the_loops_tick(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """With ``after_ticks`` (as the daemon runs it) an offered frame waits for the loop's
    next tick to end, so that its encoding runs while the loop sleeps."""
    from foveate.daemon.io import preview as preview_mod

    ctx = zmq.Context()
    pub = PreviewPublisher("tcp://127.0.0.1:*", fps=1000, jpeg_quality=70, max_width_px=320,
                           context=ctx, after_ticks=True)  # fmt: skip
    try:
        sub = _watch(ctx, pub)
        monkeypatch.setattr(preview_mod, "WAKE_S", 30.0)  # no idle wake-up to fall back on
        time.sleep(0.1)  # the thread's current idle wait ends
        pub.after_tick()  # nothing waiting: nothing sent
        pub.offer(_frame(1), None)
        assert not sub.poll(500)  # offered, but no tick has ended since
        pub.after_tick()
        assert sub.poll(3000)
        topic, meta, _jpeg = sub.recv_multipart()
        assert topic == b"preview" and json.loads(meta)["seq"] == 1
        sub.close(linger=0)
    finally:
        monkeypatch.setattr(preview_mod, "WAKE_S", 0.02)
        pub.close()
        ctx.destroy(linger=0)
