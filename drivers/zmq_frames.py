"""Frames over ZeroMQ: a PUB-side :class:`ZmqFramePublisher` and a SUB-side
:class:`ZmqFrameSource` (a :class:`~foveate.drivers.interfaces.FrameSource`).

Each frame is one multipart message ``[topic, header_json, payload]``. The header is a
JSON object ``{"seq": int, "t_capture_s": float, "shape": [h, w(, c)], "dtype": str,
"encoding": "raw" | "jpeg"}``; the payload is the C-order image bytes (``raw``) or a JPEG
(``jpeg``, decoded back to ``shape``/``dtype``, which must be ``uint8``).

``t_capture_s`` is the publisher's ``time.monotonic()`` (or simulated) time; the monotonic
clock is shared by the processes of one machine, not across machines.

Endpoints are ZeroMQ addresses such as ``tcp://127.0.0.1:5555`` or ``ipc:///tmp/cam.ipc``;
a bound ``tcp://127.0.0.1:*`` picks a free port, readable afterwards as ``endpoint``.

The publisher never blocks: its high-water mark is small and a frame a subscriber cannot
take right now is refused and counted in :attr:`ZmqFramePublisher.dropped`. The source
receives in a thread that keeps only the newest frame; malformed messages are dropped and
counted (:attr:`ZmqFrameSource.malformed`), never raised into the caller. With
``expect_size_px`` set, a valid frame of another size (a camera that came back in another
mode) is refused before it is decoded and reported in :attr:`ZmqFrameSource.size_error`
(:class:`~foveate.drivers.camera.FrameSizeCheck`).

A source follows its connection with a ZeroMQ socket monitor: :attr:`ZmqFrameSource.is_open`
is true while a publisher is connected. When the publisher goes away (its process ends, its
endpoint is gone) the source is *reconnecting*: ZeroMQ retries the endpoint every 0.1 s,
backing off to 0.5 s, and frames flow again as soon as a publisher is back.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import threading
import time
from collections import deque
from typing import Any, Literal

import cv2
import numpy as np
import zmq
from zmq.utils.monitor import recv_monitor_message

from foveate.control.errors import FoveateError
from foveate.drivers.camera import FrameSizeCheck, SizeCheckedSource
from foveate.drivers.interfaces import Frame

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_TOPIC",
    "FrameTransportError",
    "ZmqFramePublisher",
    "ZmqFrameSource",
    "decode_frame",
    "encode_frame",
]

DEFAULT_TOPIC = b"frames"
_MAX_DIMS = 3
_MAX_DRAIN = 1000
_RECONNECT_IVL_MS = 100  # ZeroMQ's first retry after a lost connection
_RECONNECT_IVL_MAX_MS = 500  # backing off to this: a returning camera is seen within 0.5 s
_UP_EVENTS = zmq.EVENT_CONNECTED | zmq.EVENT_ACCEPTED
_DOWN_EVENTS = zmq.EVENT_DISCONNECTED
_MAX_BYTES = 256 * 1024 * 1024
_DTYPES = frozenset(
    {"uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64", "bool"}
)


class FrameTransportError(FoveateError, ConnectionError):
    """A ZeroMQ socket that could not be bound or connected (names the endpoint)."""


class _MalformedError(FoveateError, ValueError):
    """A message that is not a valid frame (internal: counted, never raised to callers)."""


def encode_frame(
    frame: Frame,
    encoding: Literal["raw", "jpeg"] = "raw",
    jpeg_quality: int = 90,
) -> tuple[bytes, Any]:
    """``(header_json, payload)`` of a frame; the payload is a buffer (raw) or bytes."""
    image = np.ascontiguousarray(frame.image)
    if not image.dtype.isnative:
        image = image.astype(image.dtype.newbyteorder("="))
    if image.ndim not in (2, 3) or image.dtype.name not in _DTYPES:
        raise ValueError(
            f"frame {frame.seq}: cannot send an image of shape {image.shape} and dtype "
            f"{image.dtype}"
        )
    payload: Any
    if encoding == "raw":
        payload = image.reshape(-1).view(np.uint8)
    elif encoding == "jpeg":
        if image.dtype != np.uint8 or (image.ndim == 3 and image.shape[2] not in (1, 3)):
            raise ValueError(
                f"frame {frame.seq}: jpeg needs uint8 gray or BGR, got {image.shape} {image.dtype}"
            )
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise ValueError(f"frame {frame.seq}: jpeg encoding failed")
        payload = buf.tobytes()
    else:
        raise ValueError(f"unknown encoding {encoding!r} (use 'raw' or 'jpeg')")
    header = {
        "seq": int(frame.seq),
        "t_capture_s": float(frame.t_capture_s),
        "shape": list(image.shape),
        "dtype": image.dtype.name,
        "encoding": encoding,
    }
    return json.dumps(header).encode(), payload


def _parse_header(raw: bytes) -> dict[str, Any]:
    try:
        header = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise _MalformedError(f"header is not JSON ({exc})") from exc
    if not isinstance(header, dict):
        raise _MalformedError("header is not a JSON object")
    seq, t_s = header.get("seq"), header.get("t_capture_s")
    if not isinstance(seq, int) or isinstance(seq, bool) or seq < 0:
        raise _MalformedError(f"bad seq {seq!r}")
    if not isinstance(t_s, int | float) or isinstance(t_s, bool) or not math.isfinite(t_s):
        raise _MalformedError(f"bad t_capture_s {t_s!r}")
    shape = header.get("shape")
    if (
        not isinstance(shape, list)
        or not 2 <= len(shape) <= _MAX_DIMS
        or not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in shape)
    ):
        raise _MalformedError(f"bad shape {shape!r}")
    dtype = header.get("dtype")
    if dtype not in _DTYPES:
        raise _MalformedError(f"bad dtype {dtype!r}")
    encoding = header.get("encoding")
    if encoding not in ("raw", "jpeg"):
        raise _MalformedError(f"bad encoding {encoding!r}")
    if encoding == "jpeg" and dtype != "uint8":
        raise _MalformedError("jpeg frames must be uint8")
    if math.prod(shape) * np.dtype(dtype).itemsize > _MAX_BYTES:
        raise _MalformedError(f"frame of shape {shape} is too large")
    return header


def _check_payload(header: dict[str, Any], payload: bytes | memoryview) -> None:
    if header["encoding"] == "raw":
        expected = math.prod(header["shape"]) * np.dtype(header["dtype"]).itemsize
        if len(payload) != expected:
            raise _MalformedError(f"payload has {len(payload)} bytes, shape needs {expected}")
    elif bytes(payload[:2]) != b"\xff\xd8":
        raise _MalformedError("jpeg payload does not start with a JPEG marker")


def _decode_image(header: dict[str, Any], payload: bytes | memoryview) -> np.ndarray:
    """The image of a checked message: a raw one read-only, where the payload lies (no
    copy), a JPEG one decoded."""
    shape = tuple(header["shape"])
    if header["encoding"] == "raw":
        view = np.frombuffer(payload, dtype=np.dtype(header["dtype"])).reshape(shape)
        view.flags.writeable = False
        return view
    flag = cv2.IMREAD_GRAYSCALE if len(shape) == 2 else cv2.IMREAD_COLOR
    image = cv2.imdecode(np.frombuffer(payload, dtype=np.uint8), flag)
    if image is None:
        raise _MalformedError("jpeg payload does not decode")
    if image.shape != shape:
        if image.size == math.prod(shape):
            image = image.reshape(shape)
        else:
            raise _MalformedError(f"jpeg decodes to shape {image.shape}, header says {shape}")
    return np.asarray(image)


def decode_frame(header_json: bytes, payload: bytes | memoryview) -> Frame:
    """The frame in ``(header_json, payload)``; ``ValueError`` when it is malformed.

    A raw image is a read-only view of ``payload`` (which it keeps alive), not a copy.
    """
    header = _parse_header(header_json)
    _check_payload(header, payload)
    return Frame(
        image=_decode_image(header, payload),
        t_capture_s=float(header["t_capture_s"]),
        seq=int(header["seq"]),
    )


def _attach(sock: Any, endpoint: str, bind: bool) -> str:
    try:
        if bind:
            sock.bind(endpoint)
            last = sock.getsockopt(zmq.LAST_ENDPOINT)
            return last.decode() if isinstance(last, bytes) else str(last)
        sock.connect(endpoint)
        return endpoint
    except zmq.ZMQError as exc:
        verb = "bind" if bind else "connect"
        raise FrameTransportError(f"cannot {verb} ZeroMQ endpoint {endpoint!r}: {exc}") from exc


class ZmqFramePublisher:
    """Publishes frames on a PUB socket as ``[topic, header_json, payload]``.

    Parameters:
        endpoint: ``tcp://HOST:PORT`` (``*`` as port picks a free one when binding) or
            ``ipc://PATH``.
        bind: bind (default) or connect the socket.
        topic: first message part; subscribers filter on it.
        encoding: ``"raw"`` (exact bytes) or ``"jpeg"`` (``uint8`` images only).
        jpeg_quality: 0..100.
        sndhwm: send high-water mark in messages; frames beyond it are refused.
        context: a shared ``zmq.Context`` (not terminated by :meth:`close`); by default the
            publisher owns one.
    """

    def __init__(
        self,
        endpoint: str,
        *,
        bind: bool = True,
        topic: bytes = DEFAULT_TOPIC,
        encoding: Literal["raw", "jpeg"] = "raw",
        jpeg_quality: int = 90,
        sndhwm: int = 2,
        context: zmq.Context[Any] | None = None,
    ) -> None:
        if encoding not in ("raw", "jpeg"):
            raise ValueError(f"unknown encoding {encoding!r} (use 'raw' or 'jpeg')")
        if not 0 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 0..100, got {jpeg_quality}")
        if sndhwm < 1:
            raise ValueError(f"sndhwm must be >= 1, got {sndhwm}")
        self._encoding: Literal["raw", "jpeg"] = encoding
        self._jpeg_quality = jpeg_quality
        self._topic = bytes(topic)
        self._owns_context = context is None
        self._context: zmq.Context[Any] = zmq.Context() if context is None else context
        self._lock = threading.Lock()
        self._sent = 0
        self._dropped = 0
        self._closed = False
        self._socket: Any = self._context.socket(zmq.PUB)
        try:
            self._socket.setsockopt(zmq.LINGER, 0)
            self._socket.setsockopt(zmq.SNDHWM, sndhwm)
            # Refuse (EAGAIN) instead of silently discarding at the HWM, so drops are seen.
            self._socket.setsockopt(zmq.XPUB_NODROP, 1)
            self._endpoint = _attach(self._socket, endpoint, bind)
        except BaseException:
            self._socket.close(linger=0)
            if self._owns_context:
                self._context.term()
            raise
        logger.info("frame publisher %s on %s", "bound" if bind else "connected", self._endpoint)

    @property
    def endpoint(self) -> str:
        """The endpoint actually bound or connected (with the chosen port)."""
        return self._endpoint

    @property
    def sent(self) -> int:
        """Frames handed to ZeroMQ."""
        with self._lock:
            return self._sent

    @property
    def dropped(self) -> int:
        """Frames refused because a subscriber's queue was full."""
        with self._lock:
            return self._dropped

    def send(self, frame: Frame) -> bool:
        """Publish ``frame`` without blocking; False (and counted) when it was refused.

        With no subscriber connected ZeroMQ discards the message and this returns True.
        """
        header, payload = encode_frame(frame, self._encoding, self._jpeg_quality)
        with self._lock:
            if self._closed:
                raise ValueError(f"publisher on {self._endpoint!r} is closed")
            parts = [self._topic, header, payload]
            try:
                self._socket.send_multipart(parts, flags=zmq.NOBLOCK)
            except zmq.Again:
                # The queue's fill level is refreshed from the I/O thread only now and then
                # (libzmq throttles command processing in send); reading ZMQ_EVENTS applies
                # pending updates, so retry once before calling the frame dropped.
                self._socket.getsockopt(zmq.EVENTS)
                try:
                    self._socket.send_multipart(parts, flags=zmq.NOBLOCK)
                except zmq.Again:
                    self._dropped += 1
                    return False
            self._sent += 1
            return True

    def close(self) -> None:
        """Close the socket (linger 0) and the owned context (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._socket.close(linger=0)
            if self._owns_context:
                self._context.term()

    def __enter__(self) -> ZmqFramePublisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ZmqFrameSource(SizeCheckedSource):
    """A :class:`FrameSource` fed by a :class:`ZmqFramePublisher` over a SUB socket.

    A receive thread polls the socket with a timeout, drains every message waiting,
    validates each one and keeps only the newest valid frame (only that one is decoded).

    Parameters:
        endpoint: ``tcp://HOST:PORT`` or ``ipc://PATH``.
        bind: connect (default) or bind the socket.
        topic: subscription (only messages whose first part equals it are accepted).
        rcvhwm: receive high-water mark in messages.
        poll_interval_s: how often the thread checks for :meth:`close`.
        context: a shared ``zmq.Context`` (not terminated by :meth:`close`).
        expect_size_px: ``(width, height)`` every frame must have; frames of another size
            are refused (see :class:`~foveate.drivers.camera.FrameSizeCheck`).
    """

    def __init__(
        self,
        endpoint: str,
        *,
        expect_size_px: tuple[int, int] | None = None,
        bind: bool = False,
        topic: bytes = DEFAULT_TOPIC,
        rcvhwm: int = 2,
        poll_interval_s: float = 0.05,
        context: zmq.Context[Any] | None = None,
        join_timeout_s: float = 5.0,
    ) -> None:
        if rcvhwm < 1:
            raise ValueError(f"rcvhwm must be >= 1, got {rcvhwm}")
        if not (math.isfinite(poll_interval_s) and poll_interval_s > 0):
            raise ValueError(f"poll_interval_s must be positive, got {poll_interval_s!r}")
        self._requested_endpoint = endpoint
        self._endpoint = endpoint
        self._bind = bind
        self._topic = bytes(topic)
        self._rcvhwm = rcvhwm
        self._poll_ms = max(1, round(poll_interval_s * 1000.0))
        self._shared_context = context
        self._join_timeout_s = join_timeout_s
        self._size = FrameSizeCheck(endpoint, expect_size_px)
        self._lifecycle = threading.Lock()
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # guarded by _cond
        self._pending: Frame | None = None
        self._arrivals: deque[tuple[int, float]] = deque(maxlen=8)
        self._last_seq: int | None = None
        self._received = 0
        self._superseded = 0
        self._gaps = 0
        self._malformed = 0
        self._running = False
        self._peers = 0  # publishers connected now (from the socket monitor)
        self._disconnects = 0

    @property
    def endpoint(self) -> str:
        """The endpoint (after :meth:`start` with ``bind=True``: the one actually bound)."""
        return self._endpoint

    @property
    def received(self) -> int:
        """Valid frames received."""
        with self._cond:
            return self._received

    @property
    def malformed(self) -> int:
        """Messages dropped because they were not valid frames."""
        with self._cond:
            return self._malformed

    @property
    def dropped(self) -> int:
        """Frames never returned by :meth:`latest`: replaced by a newer one here, or
        missing from the sequence numbers received (lost upstream or in transit)."""
        with self._cond:
            return self._superseded + self._gaps

    @property
    def is_open(self) -> bool:
        """True while a publisher is connected; false before the first connection and
        while the source is reconnecting to a publisher that went away."""
        with self._cond:
            return self._peers > 0

    @property
    def disconnects(self) -> int:
        """How many times a connected publisher went away."""
        with self._cond:
            return self._disconnects

    def arrival_s(self, seq: int) -> float | None:
        """When frame ``seq`` was received (``time.monotonic()``), for recent frames."""
        with self._cond:
            for s, t in reversed(self._arrivals):
                if s == seq:
                    return t
        return None

    def start(self) -> None:
        """Create, connect (or bind) the socket and start the receive thread (idempotent).

        Raises :class:`FrameTransportError` naming the endpoint when it cannot be used.
        """
        with self._lifecycle:
            if self._thread is not None and self._thread.is_alive():
                return
            owns = self._shared_context is None
            context: zmq.Context[Any] = (
                zmq.Context() if self._shared_context is None else self._shared_context
            )
            sock: Any = context.socket(zmq.SUB)
            monitor: Any = None
            try:
                sock.setsockopt(zmq.LINGER, 0)
                sock.setsockopt(zmq.RCVHWM, self._rcvhwm)
                sock.setsockopt(zmq.SUBSCRIBE, self._topic)
                sock.setsockopt(zmq.RECONNECT_IVL, _RECONNECT_IVL_MS)
                sock.setsockopt(zmq.RECONNECT_IVL_MAX, _RECONNECT_IVL_MAX_MS)
                monitor = sock.get_monitor_socket(_UP_EVENTS | _DOWN_EVENTS)
                self._endpoint = _attach(sock, self._requested_endpoint, self._bind)
            except BaseException:
                if monitor is not None:
                    monitor.close(linger=0)
                sock.close(linger=0)
                if owns:
                    context.term()
                raise
            self._stop.clear()
            with self._cond:
                self._running = True
                self._peers = 0
            self._thread = threading.Thread(
                target=self._run,
                args=(sock, monitor, context if owns else None),
                name=f"zmq-frames[{self._endpoint}]",
                daemon=True,
            )
            self._thread.start()

    def latest(self, timeout_s: float = 0.0) -> Frame | None:
        """The newest frame not returned before, waiting at most ``timeout_s``; else None."""
        with self._cond:
            if self._pending is None and timeout_s > 0 and self._running:
                self._cond.wait_for(
                    lambda: self._pending is not None or not self._running, timeout_s
                )
            frame, self._pending = self._pending, None
            return frame

    def close(self) -> None:
        """Stop the receive thread; it closes the socket (linger 0) and owned context."""
        with self._lifecycle:
            self._stop.set()
            thread, self._thread = self._thread, None
            if thread is not None:
                thread.join(self._join_timeout_s)
                if thread.is_alive():
                    logger.warning("frame source %s: receive thread did not stop", self._endpoint)

    def __enter__(self) -> ZmqFrameSource:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- receive thread ----------------------------------------------------------------

    def _run(self, sock: Any, monitor: Any, owned_context: zmq.Context[Any] | None) -> None:
        poller = zmq.Poller()
        poller.register(sock, zmq.POLLIN)
        poller.register(monitor, zmq.POLLIN)
        try:
            while not self._stop.is_set():
                ready = dict(poller.poll(self._poll_ms))
                if monitor in ready:
                    self._on_monitor(monitor)
                if sock not in ready:
                    continue
                newest: tuple[dict[str, Any], memoryview] | None = None
                t_arrival_s = 0.0
                for _ in range(_MAX_DRAIN):
                    try:
                        # Not copied into bytes: a frame's payload is read where
                        # ZeroMQ received it (one copy fewer, ~0.3 ms a VGA frame).
                        parts = sock.recv_multipart(flags=zmq.NOBLOCK, copy=False)
                    except zmq.Again:
                        break
                    t_received_s = time.monotonic()
                    checked = self._check(parts)
                    if checked is not None:
                        newest, t_arrival_s = checked, t_received_s
                        with self._cond:
                            self._received += 1
                if newest is not None:
                    self._deliver(*newest, t_arrival_s)
        except zmq.ZMQError as exc:
            if not self._stop.is_set():
                logger.error("frame source %s: receive failed: %s", self._endpoint, exc)
        except Exception:
            logger.exception("frame source %s: receive thread failed", self._endpoint)
        finally:
            with contextlib.suppress(zmq.ZMQError):
                sock.disable_monitor()
            monitor.close(linger=0)
            sock.close(linger=0)
            if owned_context is not None:
                owned_context.term()
            with self._cond:
                self._running = False
                self._peers = 0
                self._cond.notify_all()

    def _on_monitor(self, monitor: Any) -> None:
        """Count the publishers connected from the monitor's events."""
        for _ in range(_MAX_DRAIN):
            try:
                event = recv_monitor_message(monitor, flags=zmq.NOBLOCK)
            except zmq.Again:
                return
            kind = int(event["event"])
            with self._cond:
                before = self._peers
                if kind & _UP_EVENTS:
                    self._peers += 1
                elif kind & _DOWN_EVENTS:
                    self._peers = max(0, self._peers - 1)
                    self._disconnects += 1
                after = self._peers
            if before == 0 and after > 0:
                logger.info("frame source %s: publisher connected", self._endpoint)
            elif before > 0 and after == 0:
                logger.warning(
                    "frame source %s: publisher gone; reconnecting (every %.1f-%.1f s)",
                    self._endpoint,
                    _RECONNECT_IVL_MS / 1000.0,
                    _RECONNECT_IVL_MAX_MS / 1000.0,
                )

    def _reject(self, why: str) -> None:
        with self._cond:
            self._malformed += 1
            count = self._malformed
        log = logger.warning if count == 1 or count % 100 == 0 else logger.debug
        log("frame source %s: dropped malformed message #%d: %s", self._endpoint, count, why)

    def _check(self, parts: list[zmq.Frame]) -> tuple[dict[str, Any], memoryview] | None:
        if len(parts) != 3:
            self._reject(f"{len(parts)} message parts, expected 3")
            return None
        topic, raw_header = parts[0].bytes, parts[1].bytes
        payload = parts[2].buffer
        if topic != self._topic:
            logger.debug("frame source %s: ignored topic %r", self._endpoint, topic[:32])
            return None
        try:
            header = _parse_header(raw_header)
            _check_payload(header, payload)
        except _MalformedError as exc:
            self._reject(str(exc))
            return None
        shape = header["shape"]
        if not self._size.accept(int(shape[1]), int(shape[0])):
            return None
        return header, payload

    def _deliver(self, header: dict[str, Any], payload: memoryview, t_arrival_s: float) -> None:
        try:
            image = _decode_image(header, payload)
        except _MalformedError as exc:
            self._reject(str(exc))
            return
        frame = Frame(image=image, t_capture_s=float(header["t_capture_s"]), seq=header["seq"])
        with self._cond:
            if self._last_seq is not None and frame.seq > self._last_seq + 1:
                self._gaps += frame.seq - self._last_seq - 1
            self._last_seq = frame.seq
            if self._pending is not None:
                self._superseded += 1
            self._pending = frame
            self._arrivals.append((frame.seq, t_arrival_s))
            self._cond.notify_all()
