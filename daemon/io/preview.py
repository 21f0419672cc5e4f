"""The preview stream: decimated camera frames as JPEG, for the dashboard.

ZMQ XPUB on ``preview.endpoint`` (default ``tcp://127.0.0.1:7712``; loopback or ``ipc://``
unless CURVE, like the status stream). Messages are three frames
``[b"preview", meta_json, jpeg]``; ``meta`` (schema ``foveate.preview/1``) carries the
frame's sequence number and capture time, the size of the JPEG and of the captured frame
(``scale`` = JPEG width / captured width), the detection (centre, size and box, captured
pixels), the predicted target point and the desired point (captured pixels), and the
loop's state.

It costs the loop nothing while nobody watches: :meth:`PreviewPublisher.offer` (called by
the perception thread with every detected frame) returns at once unless a subscriber is
there and a preview frame is due; it then leaves the frame in a one-slot mailbox (a frame
not yet encoded is replaced, and counted as dropped — never queued). Encoding and sending
run on the publisher's own thread, which also owns the socket and reads the subscriptions
(XPUB, verbose), so that it knows whether anyone is subscribed. That thread runs at a lower
priority (``thread_nice``, Linux per-thread nice) so that it yields the CPU to the loop; the
JPEG encoding (OpenCV) releases the interpreter lock, and what holds it (the meta, the
overlay, the send) is a fraction of a millisecond per frame.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import zmq

from foveate.daemon.config.schema import ConfigError
from foveate.daemon.io.security import CurveServer, check_bind, is_loopback
from foveate.daemon.io.status import _renice
from foveate.drivers.interfaces import Frame, Observation

log = logging.getLogger(__name__)

PREVIEW_SCHEMA_ID = "foveate.preview/1"
TOPIC = b"preview"
#: How often the publisher thread wakes to read subscriptions when idle, seconds.
WAKE_S = 0.02
#: The publisher thread's nice value (it yields the CPU to the loop thread).
THREAD_NICE = 10


class PreviewPublisher:
    """See the module docstring. ``overlay()`` (called on the publisher thread) returns the
    extra meta fields of the moment: ``predicted_px``, ``desired_px``, ``state``."""

    def __init__(
        self,
        endpoint: str,
        *,
        fps: float,
        jpeg_quality: int,
        max_width_px: int,
        context: zmq.Context[Any] | None = None,
        curve: CurveServer | None = None,
        overlay: Callable[[], dict[str, Any]] | None = None,
        clock: Callable[[], float] = time.monotonic,
        thread_nice: int = THREAD_NICE,
        after_ticks: bool = False,
    ) -> None:
        check_bind("preview.endpoint", endpoint, curve)
        if context is None and curve is not None:
            context = curve.context
        self._own_context = context is None
        self.context = context or zmq.Context()
        self.period_s = 1.0 / float(fps)
        self.jpeg_quality = int(jpeg_quality)
        self.max_width_px = int(max_width_px)
        self.overlay = overlay
        self._clock = clock
        self.thread_nice = int(thread_nice)
        #: A frame offered is encoded after the loop's next tick (:meth:`after_tick`), or
        #: within :data:`WAKE_S` if no tick comes; else at once.
        self.after_ticks = bool(after_ticks)
        sock = self.context.socket(zmq.XPUB)
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.SNDHWM, 2)
        sock.setsockopt(zmq.XPUB_VERBOSE, 1)
        if hasattr(zmq, "XPUB_VERBOSER"):
            sock.setsockopt(zmq.XPUB_VERBOSER, 1)
        try:
            if curve is not None and not is_loopback(endpoint):
                curve.apply(sock)
            sock.bind(endpoint)
        except zmq.ZMQError as exc:
            sock.close(linger=0)
            if self._own_context:
                self.context.term()
            raise ConfigError("preview.endpoint", f"cannot bind {endpoint!r}: {exc}") from exc
        self.socket = sock
        self.endpoint = sock.getsockopt_string(zmq.LAST_ENDPOINT)
        self.subscribers = 0
        self.offered = 0  # frames handed to the encoder
        self.sent = 0
        self.dropped = 0  # replaced in the mailbox, or refused by the socket
        self.encode_s_total = 0.0
        self._next_s = -float("inf")
        self._slot: tuple[Frame, Observation | None] | None = None
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="foveate-preview", daemon=True)
        self._thread.start()

    # -- the perception side: never blocks -----------------------------------------------

    def offer(self, frame: Frame, obs: Observation | None) -> None:
        """A new frame: kept for encoding if someone watches and a preview is due."""
        if self.subscribers <= 0:
            return
        now = self._clock()
        if now < self._next_s:
            return
        self._next_s = max(self._next_s + self.period_s, now)
        with self._lock:
            if self._slot is not None:
                self.dropped += 1
            self._slot = (frame, obs)
        self.offered += 1
        if not self.after_ticks:
            self._wake.set()

    def after_tick(self) -> None:
        """The loop finished a tick: a frame waiting is encoded now, while the loop sleeps
        (with ``after_ticks``; a frame's arrival also brings the loop's tick forward, and
        the encoder's Python would otherwise run beside that tick)."""
        if self._slot is not None:
            self._wake.set()

    # -- the publisher thread -------------------------------------------------------------

    def _run(self) -> None:
        if self.thread_nice > 0:
            _renice(threading.get_native_id(), self.thread_nice)
        while not self._stop.is_set():
            self._wake.wait(WAKE_S)
            self._wake.clear()
            try:
                self._read_subscriptions()
                with self._lock:
                    item, self._slot = self._slot, None
                if item is not None and self.subscribers > 0:
                    self._send(*item)
            except zmq.ZMQError as exc:
                if self._stop.is_set() or exc.errno == zmq.ETERM:
                    return
                log.warning("preview stream: %s", exc)
            except Exception:  # noqa: BLE001 - the preview must keep going
                log.exception("preview frame failed")

    def _read_subscriptions(self) -> None:
        while True:
            try:
                msg = self.socket.recv(flags=zmq.NOBLOCK)
            except zmq.Again:
                return
            if not msg:
                continue
            if msg[0] == 1:
                self.subscribers += 1
            elif msg[0] == 0:
                self.subscribers = max(0, self.subscribers - 1)

    def _send(self, frame: Frame, obs: Observation | None) -> None:
        t0 = time.perf_counter()
        jpeg, meta = encode(frame, obs, self.jpeg_quality, self.max_width_px)
        if self.overlay is not None:
            meta.update(self.overlay())
        self.encode_s_total += time.perf_counter() - t0
        data = json.dumps(meta, separators=(",", ":"), allow_nan=False).encode()
        try:
            self.socket.send_multipart([TOPIC, data, jpeg], flags=zmq.NOBLOCK, copy=False)
        except zmq.Again:
            self.dropped += 1
            return
        self.sent += 1

    def close(self) -> None:
        """Stop the thread and close the socket (linger 0). Idempotent."""
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if not self.socket.closed:
            self.socket.close(linger=0)
            if self._own_context:
                self.context.term()


def encode(
    frame: Frame, obs: Observation | None, jpeg_quality: int, max_width_px: int
) -> tuple[bytes, dict[str, Any]]:
    """One frame as JPEG (scaled down to ``max_width_px``) and its meta (captured pixels)."""
    img = frame.image
    h, w = img.shape[:2]
    scale = 1.0
    if w > max_width_px:
        scale = max_width_px / w
        img = cv2.resize(
            img, (max_width_px, max(1, round(h * scale))), interpolation=cv2.INTER_AREA
        )
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    if not ok:
        raise ValueError(f"JPEG encoding failed for frame {frame.seq}")
    detection = None
    if obs is not None:
        c = np.asarray(obs.centroid_px, dtype=float)
        r = float(obs.size_px) / 2.0
        detection = {
            "centre_px": [float(c[0]), float(c[1])],
            "size_px": float(obs.size_px),
            "box_px": [float(c[0] - r), float(c[1] - r), float(c[0] + r), float(c[1] + r)],
            "confidence": float(obs.confidence),
        }
    meta: dict[str, Any] = {
        "schema": PREVIEW_SCHEMA_ID,
        "seq": int(frame.seq),
        "t_capture_ns": int(frame.t_capture_s * 1e9),
        "width_px": int(img.shape[1]),
        "height_px": int(img.shape[0]),
        "full_width_px": int(w),
        "full_height_px": int(h),
        "scale": scale,
        "detection": detection,
    }
    return buf.tobytes(), meta
