"""The dashboard server's preview flow control, against a fake daemon's preview stream: a
page gets its next frame only once it acknowledged the last (or the wait timed out); the
frames published meanwhile are dropped, never queued, and the newest is the one sent; an
acknowledgement is not a command (no reply, nothing forwarded)."""

from __future__ import annotations

import asyncio
import json
import struct
import time
from typing import Any

import pytest
import zmq
import zmq.asyncio
from aiohttp import ClientSession, ClientWebSocketResponse, WSMsgType

import foveate.daemon.dashboard.server as server
from foveate.daemon.dashboard.server import Dashboard

from .conftest import fake_stream


def _seq(data: bytes) -> int:
    (n,) = struct.unpack(">I", data[:4])
    return int(json.loads(data[4 : 4 + n])["seq"])


async def _frames(ws: ClientWebSocketResponse, within_s: float) -> list[int]:
    """The sequence numbers of the preview frames received within ``within_s``."""
    seqs: list[int] = []
    end = time.monotonic() + within_s
    while (left := end - time.monotonic()) > 0:
        try:
            msg = await ws.receive(timeout=left)
        except TimeoutError:
            break
        if msg.type is WSMsgType.BINARY:
            seqs.append(_seq(msg.data))
        else:
            assert msg.type is WSMsgType.TEXT
            assert json.loads(msg.data)["type"] != "reply"  # the ack is answered by nothing
    return seqs


def _run_with_preview(body: Any) -> None:
    async def main() -> None:
        ctx = zmq.asyncio.Context()
        pub, dash = fake_stream(ctx, "preview")
        await dash.start()
        seq = 0

        async def publish(n: int, *, from_seq: int | None = None) -> int:
            """Publish ``n`` frames, numbered on (or from ``from_seq``); the last seq."""
            nonlocal seq
            if from_seq is not None:
                seq = from_seq - 1
            for _ in range(n):
                seq += 1
                meta = json.dumps({"seq": seq}).encode()
                await pub.send_multipart([b"preview", meta, b"\xff\xd8jpeg"])
                await asyncio.sleep(0.01)
            return seq

        try:
            async with ClientSession() as s:
                ws = await s.ws_connect(dash.url() + "ws")
                # Until the subscription reaches the fake daemon: the first frame.
                deadline = time.monotonic() + 10
                first: list[int] = []
                while not first and time.monotonic() < deadline:
                    await publish(1)
                    first = await _frames(ws, 0.05)
                assert first, "no preview frame reached the page"
                await body(ws, publish, dash)
                await ws.close()
        finally:
            await dash.close()
            pub.close(linger=0)
            ctx.term()

    asyncio.run(main())


def test_a_page_gets_the_next_frame_only_after_its_ack_and_the_newest_one(monkeypatch) -> None:
    monkeypatch.setattr(server, "FRAME_ACK_TIMEOUT_S", 30.0)

    async def body(ws: ClientWebSocketResponse, publish: Any, dash: Dashboard) -> None:
        # The page got a frame and did not acknowledge it: 30 frames published, none sent.
        newest = await publish(30)
        assert await _frames(ws, 0.5) == []
        page = next(iter(dash.pages))
        assert page.dropped >= 28  # replaced in the one-frame slot, not queued
        # Acknowledged: the newest frame only, then nothing until the next ack.
        await ws.send_str(f'{{"ack":{newest - 31}}}')
        assert await _frames(ws, 0.5) == [newest]
        newest = await publish(5)
        assert await _frames(ws, 0.3) == []
        await ws.send_str(f'{{"ack":{newest - 5}}}')
        assert await _frames(ws, 0.5) == [newest]
        # Acknowledged with no frame waiting: the next one goes at once, as it comes.
        await ws.send_str(f'{{"ack":{newest}}}')
        await asyncio.sleep(0.1)
        newest = await publish(3)
        assert await _frames(ws, 0.5) == [newest - 2]
        assert dash.forwarded == 0  # an ack is not a command for the daemon

    _run_with_preview(body)


def test_a_page_that_does_not_ack_still_gets_a_frame_per_timeout(monkeypatch) -> None:
    monkeypatch.setattr(server, "FRAME_ACK_TIMEOUT_S", 0.5)

    async def body(ws: ClientWebSocketResponse, publish: Any, dash: Dashboard) -> None:
        async def publish_for(duration_s: float) -> None:
            end = time.monotonic() + duration_s
            while time.monotonic() < end:
                await publish(1)

        # 2 s of frames at ~100 Hz, never acknowledged: about one every 0.5 s.
        pub_task = asyncio.create_task(publish_for(2.0))
        got = await _frames(ws, 2.0)
        await pub_task
        assert 2 <= len(got) <= 6, got
        assert got == sorted(got)

    _run_with_preview(body)


def test_only_an_exact_ack_is_an_ack(monkeypatch) -> None:
    """``{"ack": n}`` with any spacing acknowledges; a message that also carries a command
    is a command (forwarded to the daemon), not swallowed as an acknowledgement."""
    monkeypatch.setattr(server, "FRAME_ACK_TIMEOUT_S", 30.0)

    async def body(ws: ClientWebSocketResponse, publish: Any, dash: Dashboard) -> None:
        newest = await publish(3)
        assert await _frames(ws, 0.3) == []
        await ws.send_str('{"ack":1,"cmd":"help","id":9}')
        reply = None
        deadline = time.monotonic() + 8.0
        while reply is None and time.monotonic() < deadline:
            msg = await ws.receive(timeout=deadline - time.monotonic())
            assert msg.type is WSMsgType.TEXT  # no frame: nothing was acknowledged
            data = json.loads(msg.data)
            if data.get("type") == "reply" and data.get("id") == 9:
                reply = data
        assert reply is not None  # answered as a command (here: no daemon to send it to)
        assert await _frames(ws, 0.3) == []
        await ws.send_str(f'{{ "ack" : {newest} }}')
        assert await _frames(ws, 0.5) == [newest]

    _run_with_preview(body)


def test_frames_numbered_again_from_1_flow_as_before(monkeypatch: pytest.MonkeyPatch) -> None:
    """The daemon (or its camera) restarted: the server forwards the frames numbered from 1
    again as any other, the newest waiting one after an ack, whatever number it carries."""
    monkeypatch.setattr(server, "FRAME_ACK_TIMEOUT_S", 30.0)

    async def body(ws: ClientWebSocketResponse, publish: Any, dash: Dashboard) -> None:
        newest = await publish(50, from_seq=100)
        await ws.send_str('{"ack":1}')
        assert await _frames(ws, 0.5) == [newest]
        await ws.send_str(f'{{"ack":{newest}}}')
        await asyncio.sleep(0.1)
        assert await publish(1, from_seq=1) == 1
        assert await _frames(ws, 0.5) == [1]
        newest = await publish(5)
        await ws.send_str('{"ack":1}')
        assert await _frames(ws, 0.5) == [newest]

    _run_with_preview(body)
