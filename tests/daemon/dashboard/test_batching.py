"""The dashboard server's status batching, against a fake daemon's status stream: every
sample reaches the page, in order, in fewer WebSocket messages; a change of state is not
held back for the next batch; the WebSocket is not deflated."""

from __future__ import annotations

import asyncio
import json
import time
from typing import Any

import zmq
import zmq.asyncio
from aiohttp import ClientSession, WSMsgType

import foveate.daemon.dashboard.server as server

from .conftest import fake_stream


def _status(i: int, state: str) -> bytes:
    return json.dumps(
        {"t_mono_ns": i, "state": state, "paused": False, "controller": "exact", "faults": []}
    ).encode()


def _unpack(data: str) -> list[dict[str, Any]]:
    m = json.loads(data)
    return m["msgs"] if m["type"] == "batch" else [m]


#: A batch interval long enough that "at once" and "with the next batch" cannot be
#: confused on a loaded machine.
BATCH_S = 0.5


def test_samples_are_batched_in_order_and_a_change_of_state_goes_at_once(monkeypatch) -> None:
    monkeypatch.setattr(server, "STATUS_BATCH_S", BATCH_S)

    async def main() -> None:
        ctx = zmq.asyncio.Context()
        pub, dash = fake_stream(ctx, "status")
        await dash.start()
        try:
            async with ClientSession() as s:
                ws = await s.ws_connect(dash.url() + "ws")
                assert ws.compress == 0  # the client offered permessage-deflate: refused
                # Wait until the subscription reaches the fake daemon.
                deadline = time.monotonic() + 10
                while not dash.connected and time.monotonic() < deadline:
                    await pub.send_multipart([b"status", _status(-1, "IDLE")])
                    await asyncio.sleep(0.05)
                assert dash.connected
                await asyncio.sleep(0.2)
                while True:  # drain what came before
                    try:
                        await ws.receive(timeout=0.1)
                    except TimeoutError:
                        break
                # 200 samples at 1 kHz (20x the daemon's default rate), then one that
                # changes the state.
                n = 200
                for i in range(n):
                    await pub.send_multipart([b"status", _status(i, "IDLE")])
                    await asyncio.sleep(0.001)
                got: list[dict[str, Any]] = []
                messages = 0
                while len([m for m in got if m["type"] == "status"]) < n:
                    msg = await ws.receive(timeout=5)
                    assert msg.type is WSMsgType.TEXT
                    messages += 1
                    got.extend(_unpack(msg.data))
                seq = [m["msg"]["t_mono_ns"] for m in got if m["type"] == "status"]
                assert seq == list(range(n))  # every sample, in order
                assert messages < n / 10  # batched: 200 samples in 0.2+ s, 0.5 s batches
                # A change of state is sent at once, not after the batch interval.
                await asyncio.sleep(BATCH_S)
                await pub.send_multipart([b"status", _status(n, "IDLE")])  # goes at once
                await pub.send_multipart([b"status", _status(n + 1, "IDLE")])  # waits
                await asyncio.sleep(0.05)
                t0 = time.monotonic()
                await pub.send_multipart([b"status", _status(n + 2, "PURSUIT")])
                seen: list[int] = []
                while n + 2 not in seen:
                    msgs = _unpack((await ws.receive(timeout=5)).data)
                    seen += [m["msg"]["t_mono_ns"] for m in msgs if m["type"] == "status"]
                assert time.monotonic() - t0 < BATCH_S / 2
                assert seen == [n, n + 1, n + 2]  # the waiting sample went first, with it
                await ws.close()
        finally:
            await dash.close()
            pub.close(linger=0)
            ctx.term()

    asyncio.run(main())
