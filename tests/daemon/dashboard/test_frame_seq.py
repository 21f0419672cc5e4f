"""The page's preview frames in a real browser (headless Chromium), from a fake daemon's
preview stream: frames numbered again from 1 (the daemon or its camera restarted) are shown
and acknowledged, not dropped as old; a duplicate is dropped and acknowledged; a click
refers to the frame on screen; a failing ``ImageDecoder`` falls back to
``createImageBitmap``, and a JPEG neither can decode is dropped and acknowledged.

The server waits :data:`FRAME_ACK_TIMEOUT_S` (here 30 s) for an acknowledgement before it
sends a page its next frame, so a frame shown within a few seconds of the last one proves
that the page acknowledged the last one."""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np
import pytest
import zmq

import foveate.daemon.dashboard.server as server

from .conftest import fake_stream, serving, wait_js

WIDTH_PX, HEIGHT_PX = 320, 240
#: How long a frame may take from the publisher to the page's canvas on a loaded machine;
#: far below the acknowledgement timeout.
SHOWN_WITHIN_S = 5.0


def _jpeg() -> bytes:
    import cv2

    img = np.zeros((HEIGHT_PX, WIDTH_PX, 3), np.uint8)
    img[:, : WIDTH_PX // 2] = (40, 160, 220)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return bytes(buf.tobytes())


class Preview:
    """The fake daemon's preview stream and the page that shows it."""

    def __init__(self, pub: Any, dash: server.Dashboard, browser: Any) -> None:
        self.pub, self.dash, self.browser = pub, dash, browser
        self.jpeg = _jpeg()

    def publish(self, seq: int, jpeg: bytes | None = None) -> None:
        meta = {
            "schema": "foveate.preview/1",
            "seq": seq,
            "t_capture_ns": time.monotonic_ns(),
            "width_px": WIDTH_PX,
            "height_px": HEIGHT_PX,
            "full_width_px": WIDTH_PX,
            "full_height_px": HEIGHT_PX,
            "scale": 1.0,
            "detection": None,
        }
        self.pub.send_multipart(
            [b"preview", json.dumps(meta).encode(), self.jpeg if jpeg is None else jpeg]
        )

    def js(self, expr: str) -> Any:
        return self.browser.execute_script(f"return {expr};")

    def sent(self) -> int:
        """Frames the server has sent the page."""
        return sum(p.sent_frames for p in list(self.dash.pages))

    def start(self, seq: int) -> int:
        """Publish ``seq``, ``seq + 1``, … until the page shows one (the subscription
        takes a moment to reach the publisher), then until it shows the last one
        published; that seq."""
        deadline = time.monotonic() + 15.0
        while self.js("window.foveate.frameSeq") is None:
            assert time.monotonic() < deadline, "no preview frame reached the page"
            self.publish(seq)
            seq += 1
            time.sleep(0.05)
        wait_js(self.browser, f"window.foveate.frameSeq === {seq - 1}", SHOWN_WITHIN_S)
        return seq - 1

    def show_each(self, seqs: Iterable[int]) -> None:
        """Publish each frame once it is there, and wait until the page shows it."""
        for seq in seqs:
            self.publish(seq)
            wait_js(self.browser, f"window.foveate.frameSeq === {seq}", SHOWN_WITHIN_S)

    def wait_sent(self, n: int) -> None:
        """Until the server has sent the page ``n`` frames."""
        deadline = time.monotonic() + SHOWN_WITHIN_S
        while self.sent() < n:
            assert time.monotonic() < deadline, f"{self.sent()} frames sent, not {n}"
            time.sleep(0.02)


@pytest.fixture
def preview(browser: Any, monkeypatch: pytest.MonkeyPatch) -> Iterator[Preview]:
    """A page open on a dashboard whose preview comes from a fake daemon, no frame yet."""
    monkeypatch.setattr(server, "FRAME_ACK_TIMEOUT_S", 30.0)
    ctx = zmq.Context()
    pub, dash = fake_stream(ctx, "preview")
    try:
        with serving(dash) as url:
            browser.get(url)
            wait_js(browser, "window.foveate && window.foveate.info")
            assert browser.execute_script("return window.foveate.frameSeq") is None
            yield Preview(pub, dash, browser)
    finally:
        pub.close(linger=0)
        ctx.term()


def test_frames_numbered_again_after_a_restart_are_shown(preview: Preview) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    first = preview.start(100)
    preview.show_each(range(first + 1, first + 20))
    # The daemon (or its camera) starts again: its frames are numbered from 1. Each is
    # shown in turn, each acknowledged (else the next would wait 30 s).
    frames = preview.js("window.foveate.frames")
    preview.show_each(range(1, 21))
    assert preview.js("window.foveate.frames") == frames + 20
    assert preview.js("window.foveate.meta.seq") == 20
    # A click refers to the frame on screen.
    ActionChains(preview.browser).move_to_element(
        preview.browser.find_element("id", "view")
    ).click().perform()
    sent = wait_js(preview.browser, "window.foveate.lastLookAt")
    assert sent["cmd"] == "look_at" and sent["frame_seq"] == 20
    # The same frame number again is a duplicate: not shown, but acknowledged.
    n = preview.sent()
    preview.publish(20)
    preview.wait_sent(n + 1)
    time.sleep(0.5)
    assert preview.js("window.foveate.frames") == frames + 20
    preview.show_each([21])
    assert preview.js("window.foveate.frames") == frames + 21


BROKEN_DECODERS = {
    "constructor": """class {
        constructor() { window.decoderCalls += 1; throw new TypeError('no'); }
    }""",
    "decode": """class {
        constructor() { window.decoderCalls += 1; }
        decode() { return Promise.reject(new DOMException('no', 'EncodingError')); }
        close() {}
    }""",
}


@pytest.mark.parametrize("fails_in", sorted(BROKEN_DECODERS))
def test_a_failing_image_decoder_falls_back_to_create_image_bitmap(
    preview: Preview, fails_in: str
) -> None:
    if not preview.js("typeof ImageDecoder === 'function'"):
        pytest.skip("this browser has no ImageDecoder: the page never uses it")
    preview.js(f"(window.decoderCalls = 0, window.ImageDecoder = {BROKEN_DECODERS[fails_in]})")
    first = preview.start(1)
    preview.show_each(range(first + 1, first + 10))
    # ImageDecoder failed once; that frame and the following ones went to createImageBitmap.
    assert preview.js("window.decoderCalls") == 1
    errors = preview.js("window.foveate.errors")
    assert len(errors) == 1 and "ImageDecoder failed" in errors[0], errors


def test_a_jpeg_that_cannot_be_decoded_is_dropped_and_acknowledged(preview: Preview) -> None:
    if not preview.js("typeof ImageDecoder === 'function'"):
        pytest.skip("this browser has no ImageDecoder")
    preview.js(
        "(window.decoderCalls = 0, window.ImageDecoder = class extends ImageDecoder {"
        " constructor(init) { super(init); window.decoderCalls += 1; } })"
    )
    first = preview.start(1)
    preview.show_each(range(first + 1, first + 5))
    frames, calls = preview.js("window.foveate.frames"), preview.js("window.decoderCalls")
    n = preview.sent()
    preview.publish(first + 5, b"\xff\xd8\xff\xe0 not a JPEG")
    preview.wait_sent(n + 1)
    time.sleep(0.5)
    assert preview.js("window.foveate.frames") == frames  # not shown ...
    preview.show_each(range(first + 6, first + 10))  # ... but acknowledged
    assert preview.js("window.foveate.frames") == frames + 4
    # A bad JPEG is not a failure of ImageDecoder: the page still decodes with it.
    assert preview.js("window.decoderCalls") == calls + 5


def test_a_click_refers_to_the_frame_on_screen_not_one_decoded_since(preview: Preview) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    first = preview.start(1)
    # Animation frames held: the next frame is decoded but not drawn.
    preview.js(
        "(window.heldFrames = [], window.realRaf = window.requestAnimationFrame,"
        " window.requestAnimationFrame = (f) => window.heldFrames.push(f))"
    )
    preview.publish(first + 1)
    wait_js(preview.browser, "window.heldFrames.length === 1", SHOWN_WITHIN_S)  # decoded
    view = preview.browser.find_element("id", "view")
    ActionChains(preview.browser).move_to_element(view).click().perform()
    sent = wait_js(preview.browser, "window.foveate.lastLookAt")
    assert sent["frame_seq"] == first == preview.js("window.foveate.frameSeq")
    # Drawn: from now on a click refers to it.
    preview.js(
        "(window.requestAnimationFrame = window.realRaf,"
        " window.heldFrames.forEach((f) => f(performance.now())))"
    )
    assert preview.js("window.foveate.frameSeq") == first + 1
    ActionChains(preview.browser).move_to_element(view).click().perform()
    last = "window.foveate.lastLookAt"
    sent = wait_js(preview.browser, f"{last}.id > {sent['id']} && {last}")
    assert sent["frame_seq"] == first + 1
    preview.show_each([first + 2])  # the drawn frame was acknowledged
