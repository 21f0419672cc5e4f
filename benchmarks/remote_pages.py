"""Pages that render elsewhere: WebSocket clients of ``foveate dashboard`` that take every
message and acknowledge every preview frame on receipt, as a page on another machine does
once it has drawn it, without drawing anything here.

``bench_dashboard.py --remote-pages`` runs this in a process of its own instead of the
headless Chromium, so that the dashboard's cost on the daemon's machine (its server, the
preview's encoding, the WebSocket traffic) is measured without the pages' rendering. The
clients themselves still run here (at nice 19, so that they yield to everything else):
what that measures is an upper bound of the dashboard's own cost.

Run: ``python benchmarks/remote_pages.py URL [--pages N]`` (the URL as ``foveate
dashboard`` prints it, with its ``?token=`` if it has one). It prints ``ready`` once every
page has its first frame; then each line ``count`` on its standard input is answered with
one JSON line, ``{"frames": [...]}`` (the frames each page took so far); it exits when its
standard input closes, non-zero if a page's connection failed.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import struct
import sys

import aiohttp


async def _page(
    session: aiohttp.ClientSession, url: str, frames: list[int], i: int, first: asyncio.Event
) -> None:
    async with session.ws_connect(url, compress=0, max_msg_size=0) as ws:
        async for msg in ws:
            if msg.type is aiohttp.WSMsgType.BINARY:
                try:
                    (n,) = struct.unpack_from(">I", msg.data)
                    seq = int(json.loads(msg.data[4 : 4 + n])["seq"])
                except (struct.error, ValueError, KeyError, TypeError):
                    seq = 0  # as the page: the server sends the next frame whatever the number
                frames[i] += 1
                first.set()
                await ws.send_str(f'{{"ack":{seq}}}')
            elif msg.type in (aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR):
                break
    raise ConnectionError(f"page {i}: the dashboard closed the connection")


def ws_url(url: str) -> str:
    """The dashboard's WebSocket address for a page URL (its query, a token, kept)."""
    base, _, query = url.partition("?")
    out = base.rstrip("/").replace("http://", "ws://", 1).replace("https://", "wss://", 1) + "/ws"
    return f"{out}?{query}" if query else out


async def _main(url: str, pages: int) -> int:
    frames = [0] * pages
    firsts = [asyncio.Event() for _ in range(pages)]
    loop = asyncio.get_running_loop()
    async with aiohttp.ClientSession() as session:
        tasks = [
            asyncio.create_task(_page(session, ws_url(url), frames, i, firsts[i]))
            for i in range(pages)
        ]
        try:
            await asyncio.wait_for(asyncio.gather(*(f.wait() for f in firsts)), 30.0)
            print("ready", flush=True)
            while True:
                line = await loop.run_in_executor(None, sys.stdin.readline)
                if not line:
                    break
                if line.strip() == "count":
                    print(json.dumps({"frames": frames}), flush=True)
                if any(t.done() for t in tasks):
                    break  # a page's connection ended: reported below
        finally:
            for t in tasks:
                t.cancel()
            results = await asyncio.gather(*tasks, return_exceptions=True)
    errors = [r for r in results if isinstance(r, Exception)]  # not the cancellations
    for e in errors:
        print(f"remote_pages: {e}", file=sys.stderr)
    return 1 if errors else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("url")
    ap.add_argument("--pages", type=int, default=3)
    args = ap.parse_args()
    os.nice(19)  # pages elsewhere cost this machine nothing: the stand-in yields to all
    sys.exit(asyncio.run(_main(args.url, args.pages)))


if __name__ == "__main__":
    main()
