"""Turning loop ticks into status-stream messages and a one-line terminal summary."""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from foveate.control.kinematics import RigKind
from foveate.daemon.core.behaviour import Event
from foveate.daemon.core.loop import TickRecord, TrackingLoop, event_dict
from foveate.daemon.io.status import SCHEMA_ID, StatusPublisher

log = logging.getLogger(__name__)

#: How often the status's loop percentiles (over the last 2000 ticks) are recomputed, s:
#: a percentile of a window that long changes slowly, and computing one costs the loop
#: thread tens of microseconds.
PERCENTILE_REFRESH_S = 1.0


class StatusReporter:
    """Publishes ``status`` at a fixed rate, ``snapshot`` periodically and ``event``s.

    Hooked into the loop as its ``on_tick`` callback; never blocks (the publisher drops).
    """

    def __init__(
        self,
        loop: TrackingLoop,
        publisher: StatusPublisher | None,
        *,
        controller: str,
        rig: RigKind,
        desired_px: Any,
        rate_hz: float,
        snapshot_s: float,
        rig_name: str = "",
    ) -> None:
        self.loop = loop
        self.publisher = publisher
        self.controller = controller
        self.rig = rig
        self.rig_name = rig_name
        self.desired_px = np.asarray(desired_px, dtype=float)
        self.period_s = 1.0 / rate_hz
        self.snapshot_s = snapshot_s
        self.seq = 0
        self._next_status = -math.inf
        self._next_snapshot = -math.inf
        self.last: dict[str, Any] | None = None
        #: Called with ``(topic, message)`` for every status and event message (the
        #: recorder's feed); must not block.
        self.tap: Callable[[str, dict[str, Any]], None] | None = None
        #: The recording's part of the status (``record``), when a recorder is attached.
        self.record_status: Callable[[], dict[str, Any]] | None = None
        self.link: Any = None  # the daemon's bus Reconnector, if any
        self._p99_us = (0.0, 0.0)  # lateness, compute
        self._next_p99 = -math.inf

    def _loop_p99_us(self, t_s: float) -> tuple[float, float]:
        if t_s >= self._next_p99:
            stats = self.loop.stats
            self._p99_us = (
                round(stats.percentile_us("lateness", 99), 1),
                round(stats.percentile_us("compute", 99), 1),
            )
            self._next_p99 = t_s + PERCENTILE_REFRESH_S
        return self._p99_us

    def message(self, rec: TickRecord) -> dict[str, Any]:
        loop = self.loop
        head = loop.head
        errors = getattr(head, "errors", {})
        target_px = None if rec.observation_px is None else rec.observation_px.tolist()
        recent = rec.frame_t_s is not None or (
            loop.kf.t_s is not None and rec.t_s - loop.kf.t_s < 3 * loop.s.stale_s
        )
        if not recent:
            target_px = None
        error_px = None
        if target_px is not None:
            error_px = image_error_px(self.rig, np.asarray(target_px), self.desired_px)
        delta = None
        if rec.estimate is not None:
            try:
                goal = loop.kin.pose_for(rec.estimate.omega, rec.q, loop.x_d)
                delta = (np.asarray(goal) - rec.q).tolist()
            except ValueError:
                delta = None
        faults = [] if loop.fault_reason is None else [loop.fault_reason]
        lateness_p99_us, compute_p99_us = self._loop_p99_us(rec.t_s)
        return {
            "schema": SCHEMA_ID,
            "seq": self.seq,
            "t_mono_ns": int(rec.t_s * 1e9),
            "state": rec.state.value,
            "controller": self.controller,
            "rig": self.rig,
            "rig_name": self.rig_name,
            "paused": bool(loop.paused),
            "theta_rad": rec.q.tolist(),
            "theta_dot_rad_s": rec.q_dot.tolist(),
            "target_px": target_px,
            "desired_px": self.desired_px.tolist(),
            "error_px": error_px,
            "delta_rad": delta,
            "command": rec.command,
            "loop": {
                "hz": round(loop.loop_hz(), 2),
                "lateness_p99_us": lateness_p99_us,
                "compute_p99_us": compute_p99_us,
                "overruns": loop.stats.overruns,
                "ticks": loop.stats.ticks,
            },
            "bus": {
                "errors": int(sum(errors.values())),
                "by_kind": dict(errors),
                "link": "connected" if self.link is None else self.link.state.value,
            },
            "faults": faults,
            "camera": {
                "frames": loop.perception.frames,
                "stale_frames": loop.stats.stale_frames,
                "repeated_frames": loop.perception.repeated + loop.perception.out_of_order,
                "state": camera_state(loop, rec.t_s).value,
                "error": getattr(loop.perception.source, "size_error", None),
            },
            "status_dropped": 0 if self.publisher is None else self.publisher.dropped,
            "record": None if self.record_status is None else self.record_status(),
            "range_m": None if loop.kin.range_m is None else round(float(loop.kin.range_m), 4),
            "range_source": loop.range_source.value,
        }

    def on_tick(self, rec: TickRecord) -> None:
        if rec.t_s < self._next_status and rec.t_s < self._next_snapshot:
            return
        msg = self.message(rec)
        self.last = msg
        self.seq += 1
        if self.tap is not None:
            self.tap("status", msg)
        if self.publisher is None:
            self._next_status = rec.t_s + self.period_s
            return
        if rec.t_s >= self._next_status:
            self.publisher.publish("status", msg)
            self._next_status = rec.t_s + self.period_s
        if rec.t_s >= self._next_snapshot:
            self.publisher.publish("snapshot", msg)
            self._next_snapshot = rec.t_s + self.snapshot_s

    def on_event(self, ev: Event) -> None:
        self._event({"schema": "foveate.event/1", "kind": "state", **event_dict(ev)})

    def publish_event(self, kind: str, **fields: Any) -> None:
        self._event({"schema": "foveate.event/1", "kind": kind, **fields})

    def _event(self, msg: dict[str, Any]) -> None:
        if self.tap is not None:
            self.tap("event", msg)
        if self.publisher is not None:
            self.publisher.publish("event", msg)


class CameraState(enum.StrEnum):
    """The status's ``camera.state``."""

    OK = "ok"  # frames newer than loop.stale_s
    STALE = "stale"  # the source is open but its newest frame is too old
    RECONNECTING = "reconnecting"  # the source is closed and being reopened
    WRONG_SIZE = "wrong_size"  # frames arrive at another size than configured: refused


def camera_state(loop: TrackingLoop, now_s: float) -> CameraState:
    """How the camera is doing at ``now_s``: see :class:`CameraState`."""
    if getattr(loop.perception.source, "size_error", None) is not None:
        return CameraState.WRONG_SIZE
    if getattr(loop.perception.source, "is_open", True) is False:
        return CameraState.RECONNECTING
    if now_s - loop.perception.last_capture_s > loop.s.stale_s:
        return CameraState.STALE
    return CameraState.OK


def image_error_px(rig: RigKind, target_px: Any, desired_px: Any) -> float:
    """Distance of the target from where the rig wants it, in pixels: from the desired
    point on the pan-tilt rig; from the image's vertical axis through it on the omni rig,
    whose one joint can only bring the target onto that axis (Sec. 3.6)."""
    d = np.asarray(target_px, dtype=float) - np.asarray(desired_px, dtype=float)
    return float(abs(d[0]) if rig is RigKind.OMNI else np.hypot(d[0], d[1]))


def one_line(msg: dict[str, Any]) -> str:
    """A status message as one terminal line."""
    q = ", ".join(f"{math.degrees(v):+7.2f}" for v in msg["theta_rad"])
    err = "   —   " if msg["error_px"] is None else f"{msg['error_px']:6.2f}px"
    faults = f"  FAULT: {msg['faults'][0]}" if msg["faults"] else ""
    return (
        f"{msg['state']:<8} {msg['controller']:<9} θ=({q})°  error {err}  "
        f"loop {msg['loop']['hz']:6.1f} Hz  p99 late {msg['loop']['lateness_p99_us']:7.0f} µs  "
        f"bus errors {msg['bus']['errors']}{faults}"
    )
