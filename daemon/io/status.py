"""The status stream: ZMQ PUB, two-frame messages ``[topic, json]``.

Topics: ``status`` (at ``status.rate_hz``), ``event`` (state changes, faults, config
reloads) and ``snapshot`` (a full status at least once a second, for late joiners).
Sending never blocks the loop: the socket has a small high-water mark and sends with
``NOBLOCK``; a message that does not fit is dropped and counted. The message schema is
``status.schema.json`` beside this module.
"""

from __future__ import annotations

import json
import logging
from importlib import resources
from typing import Any

import zmq

from foveate.daemon.config.schema import ConfigError
from foveate.daemon.io.json_values import plain
from foveate.daemon.io.security import CurveServer, check_bind, is_loopback

log = logging.getLogger(__name__)

SCHEMA_ID = "foveate.status/1"


def schema() -> dict[str, Any]:
    """The JSON Schema of ``status`` and ``snapshot`` messages."""
    text = resources.files("foveate.daemon.io").joinpath("status.schema.json").read_text("utf-8")
    data: dict[str, Any] = json.loads(text)
    return data


class StatusPublisher:
    """Non-blocking ZMQ PUB socket for the status stream."""

    def __init__(
        self,
        endpoint: str,
        *,
        hwm: int = 100,
        context: zmq.Context[Any] | None = None,
        curve: CurveServer | None = None,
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

    def publish(self, topic: str, payload: dict[str, Any]) -> bool:
        """Send one message; False (and counted) if it had to be dropped."""
        data = json.dumps(plain(payload), separators=(",", ":"), allow_nan=False)
        try:
            self.socket.send_multipart([topic.encode(), data.encode()], flags=zmq.NOBLOCK)
        except zmq.Again:
            self.dropped += 1
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        self.socket.close(linger=0)
        if self._own_context:
            self.context.term()
