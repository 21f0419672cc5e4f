"""The status stream: ZMQ PUB, two-frame messages ``[topic, json]``.

Topics: ``status`` (at ``status.rate_hz``), ``event`` (state changes, faults, config
reloads) and ``snapshot`` (a full status at least once a second, for late joiners).
Sending never blocks the loop. With ``threaded=True`` (the daemon's default,
``status.send_thread``) the loop thread only appends the message to a bounded queue; a
publisher thread serializes it (once, even when the same message goes out as ``status``
and ``snapshot``) and hands it to ZMQ, whose PUB socket copies it to every subscriber's
pipe — work that grows with the number of subscribers and so stays off the loop thread.
Either way the socket has a small high-water mark and sends with ``NOBLOCK``; a message
that does not fit the queue or the socket is dropped and counted. The message schema is
``status.schema.json`` beside this module.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections import deque
from importlib import resources
from typing import Any

import orjson
import zmq

from foveate.daemon.config.schema import ConfigError
from foveate.daemon.io.json_values import plain
from foveate.daemon.io.security import CurveServer, check_bind, is_loopback

log = logging.getLogger(__name__)

SCHEMA_ID = "foveate.status/1"
_ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def schema() -> dict[str, Any]:
    """The JSON Schema of ``status`` and ``snapshot`` messages."""
    text = resources.files("foveate.daemon.io").joinpath("status.schema.json").read_text("utf-8")
    data: dict[str, Any] = json.loads(text)
    return data


def encode(payload: dict[str, Any]) -> bytes:
    """Compact JSON of a message: numpy values as lists and numbers, non-finite floats as
    null (orjson, in a twentieth of the time of :func:`plain` with ``json.dumps``: 2
    against 43 µs for a status, so the interpreter lock is held that much shorter on the
    sending thread; ``plain`` is the fallback for what orjson refuses, such as a
    non-contiguous array)."""
    try:
        return orjson.dumps(payload, option=_ORJSON_OPTIONS)
    except TypeError:
        return json.dumps(plain(payload), separators=(",", ":"), allow_nan=False).encode()


def _renice(tid: int, nice: int) -> None:
    try:
        os.setpriority(os.PRIO_PROCESS, tid, nice)
    except OSError as exc:
        log.debug("could not renice thread %d: %s", tid, exc)


def _renice_zmq_io_threads(nice: int) -> int:
    """Lower the priority of this process's ZMQ I/O threads (named ``ZMQbg/IO/<n>``);
    how many were found."""
    tasks = "/proc/self/task"
    try:
        tids = os.listdir(tasks)
    except OSError:
        return 0
    found = 0
    for tid in tids:
        try:
            with open(f"{tasks}/{tid}/comm", encoding="ascii", errors="replace") as f:
                name = f.read().strip()
        except OSError:
            continue
        if name.startswith("ZMQbg/IO"):
            _renice(int(tid), nice)
            found += 1
    return found


class StatusPublisher:
    """Non-blocking ZMQ PUB socket for the status stream (see the module docstring).

    ``threaded``: send from a publisher thread through a queue of ``queue_len`` messages;
    otherwise serialize and send on the caller's thread. ``thread_nice`` > 0 lowers the
    scheduling priority (Linux per-thread nice) of the publisher thread and of the ZMQ I/O
    threads running when it starts (the daemon creates it before the camera), so that
    they yield the CPU to the loop.
    """

    def __init__(
        self,
        endpoint: str,
        *,
        hwm: int = 100,
        context: zmq.Context[Any] | None = None,
        curve: CurveServer | None = None,
        threaded: bool = False,
        queue_len: int = 64,
        thread_nice: int = 0,
    ):

        check_bind("status.endpoint", endpoint, curve)
        if context is None and curve is not None:
            context = curve.context
        self._own_context = context is None
        self.context = context or zmq.Context()
        self.socket = self.context.socket(zmq.PUB)
        self.socket.setsockopt(zmq.SNDHWM, hwm)
        self.socket.setsockopt(zmq.LINGER, 0)
        try:
            if curve is not None and not is_loopback(endpoint):
                curve.apply(self.socket)
            self.socket.bind(endpoint)
        except zmq.ZMQError as exc:
            self.socket.close(linger=0)
            if self._own_context:
                self.context.term()
            raise ConfigError("status.endpoint", f"cannot bind {endpoint!r}: {exc}") from exc
        self.endpoint = self.socket.getsockopt_string(zmq.LAST_ENDPOINT)
        self.sent = 0
        self.dropped = 0
        self._queue: deque[tuple[str, dict[str, Any]]] = deque()
        self._queue_len = queue_len
        self._wake = threading.Condition(threading.Lock())
        self._closing = False
        self._last: tuple[dict[str, Any], bytes] | None = None
        self._thread: threading.Thread | None = None
        self._nice = thread_nice
        if thread_nice > 0 and not threaded:
            _renice_zmq_io_threads(thread_nice)
        if threaded:
            self._thread = threading.Thread(target=self._run, name="foveate-status", daemon=True)
            self._thread.start()

    @property
    def threaded(self) -> bool:
        """Whether a publisher thread sends the messages."""
        return self._thread is not None

    def publish(self, topic: str, payload: dict[str, Any]) -> bool:
        """Send (or queue) one message; False (and counted) if it had to be dropped.

        A queued payload must not be changed afterwards: the publisher thread reads it.
        """
        if self._closing:
            self.dropped += 1
            return False
        if self._thread is None:
            return self._send(topic, payload)
        with self._wake:
            if self._closing or len(self._queue) >= self._queue_len:
                self.dropped += 1
                return False
            self._queue.append((topic, payload))
            self._wake.notify()
        return True

    def _encode(self, payload: dict[str, Any]) -> bytes:
        # The same dict sent again (status and snapshot of one tick) is serialized once; the
        # reference held here keeps its identity from being reused by another dict.
        if self._last is not None and self._last[0] is payload:
            return self._last[1]
        data = encode(payload)
        self._last = (payload, data)
        return data

    def _send(self, topic: str, payload: dict[str, Any]) -> bool:
        data = self._encode(payload)
        try:
            self.socket.send_multipart([topic.encode(), data], flags=zmq.NOBLOCK)
        except zmq.Again:
            self.dropped += 1
            return False
        self.sent += 1
        return True

    def _run(self) -> None:
        if self._nice > 0:
            _renice(threading.get_native_id(), self._nice)
            # An I/O thread names itself once running: look again for a moment if needed.
            for _ in range(50):
                if _renice_zmq_io_threads(self._nice) or self._closing:
                    break
                time.sleep(0.01)
        while True:
            with self._wake:
                while not self._queue and not self._closing:
                    self._wake.wait(0.5)
                if not self._queue:  # closing, and everything queued went out
                    return
                batch = list(self._queue)
                self._queue.clear()
            for topic, payload in batch:
                try:
                    self._send(topic, payload)
                except (TypeError, ValueError, zmq.ZMQError) as exc:
                    self.dropped += 1
                    log.warning("status message not sent: %s", exc)

    def flush(self, timeout_s: float = 1.0) -> bool:
        """Wait until the queue is empty (True) or ``timeout_s`` has passed (False)."""
        deadline = time.monotonic() + timeout_s
        while self._thread is not None and self._queue:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.001)
        return True

    def close(self) -> None:
        """Send what is queued (briefly), stop the thread, close the socket. Idempotent;
        later messages are dropped."""
        if self._closing and self._thread is None:
            return
        with self._wake:
            self._closing = True
            self._wake.notify()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.socket.close(linger=0)
        if self._own_context:
            self.context.term()
