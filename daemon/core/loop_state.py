"""The loop's full internal state as a JSON-ready dict, and back.

A recording starts every file with this snapshot (``/foveate/state``), so that a replay
can begin at any file: the estimator, the behaviour, the controller's internal state, the
loop's memory of the last sighting and command, the pose history and the perception's
de-duplication marks. :func:`restore` puts a snapshot into a freshly built loop; a loop
restored from a snapshot taken between two ticks behaves on the next tick exactly as the
original did.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from foveate.control.errors import FoveateError
from foveate.daemon.core.behaviour import State
from foveate.daemon.core.loop import CommandMode, TrackingLoop

#: The ``format`` of a snapshot; a reader refuses others.
STATE_FORMAT = "foveate.loop_state/1"


class LoopStateError(FoveateError, ValueError):
    """A state snapshot that cannot be restored (wrong format or shape)."""


def _arr(v: Any) -> list[float] | None:
    return None if v is None else [float(x) for x in np.asarray(v, dtype=float).ravel()]


def _np(v: Any) -> Any:
    return None if v is None else np.asarray(v, dtype=float)


def _finite(v: float) -> float | None:
    return v if np.isfinite(v) else None


def snapshot(loop: TrackingLoop) -> dict[str, Any]:
    """The state of ``loop`` between two ticks (call it on the loop thread)."""
    kf, beh = loop.kf, loop.behaviour
    cmd = dict(loop._last_command)
    cmd["mode"] = CommandMode(cmd["mode"]).value
    return {
        "format": STATE_FORMAT,
        "estimator": {
            "x": _arr(kf.x),
            "P": [_arr(row) for row in kf.P],
            "t_s": kf.t_s,
            "rejected": kf.rejected,
        },
        "behaviour": {
            "state": beh.state.value,
            "since_s": beh.since_s,
            "last_seen_s": beh.last_seen_s,
            "last_saccade_s": beh.last_saccade_s,
            "saccade_count": beh.saccade_count,
        },
        "controller": {"name": loop.controller.name, **loop.controller.state_dict()},
        "loop": {
            "x": _arr(loop._x),
            "q_at_x": _arr(loop._q_at_x),
            "q_dot_at_x": _arr(loop._q_dot_at_x),
            "x_dot": _arr(loop._x_dot),
            "x_t_s": loop._x_t,
            "px": _arr(loop._px),
            "saccade_goal": _arr(loop._saccade_goal),
            "search_t0_s": loop._search_t0,
            "last_command": cmd,
            "failures": loop._failures,
            "paused": loop.paused,
            "x_d": _arr(loop.x_d),
            "fault_reason": loop.fault_reason,
        },
        "history": [[t, _arr(q), _arr(v)] for t, q, v in loop.history.samples()],
        "perception": {
            "last_seq": loop.perception._last_seq,
            "last_t_s": _finite(loop.perception._last_t),
        },
    }


def restore(loop: TrackingLoop, state: dict[str, Any]) -> None:
    """Put ``state`` (from :func:`snapshot`) into ``loop``; raises :class:`LoopStateError`."""
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise LoopStateError(f"not a {STATE_FORMAT} snapshot")
    try:
        e, b, lp = state["estimator"], state["behaviour"], state["loop"]
        kf = loop.kf
        kf.x = np.asarray(e["x"], dtype=float)
        kf.P = np.asarray(e["P"], dtype=float)
        kf.t_s = e["t_s"]
        kf.rejected = int(e["rejected"])
        beh = loop.behaviour
        beh.state = State(b["state"])
        beh.since_s = float(b["since_s"])
        beh.last_seen_s = b["last_seen_s"]
        beh.last_saccade_s = float(b["last_saccade_s"])
        beh.saccade_count = int(b["saccade_count"])
        if state["controller"].get("name") == loop.controller.name:
            loop.controller.load_state(state["controller"])
        loop._x = _np(lp["x"])
        loop._q_at_x = _np(lp["q_at_x"])
        loop._q_dot_at_x = _np(lp["q_dot_at_x"])
        loop._x_dot = _np(lp["x_dot"])
        loop._x_t = lp["x_t_s"]
        loop._px = _np(lp["px"])
        loop._saccade_goal = _np(lp["saccade_goal"])
        loop._search_t0 = lp["search_t0_s"]
        cmd = dict(lp["last_command"])
        cmd["mode"] = CommandMode(cmd["mode"])
        loop._last_command = cmd
        loop._failures = int(lp["failures"])
        loop.paused = bool(lp["paused"])
        loop.x_d = np.asarray(lp["x_d"], dtype=float)
        loop.fault_reason = lp["fault_reason"]
        put = getattr(loop.history, "restore", loop.history.add)  # a filtered history
        for t, q, v in state["history"]:
            put(float(t), q, v)
        loop.perception._last_seq = int(state["perception"]["last_seq"])
        last_t = state["perception"]["last_t_s"]
        loop.perception._last_t = float("-inf") if last_t is None else float(last_t)
    except (KeyError, TypeError, ValueError) as exc:
        raise LoopStateError(f"malformed state snapshot: {exc!r}") from exc
