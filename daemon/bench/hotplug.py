"""Bench faults from outside a healthy setup, with the daemon as a process against
``foveate sim``: ``bus-unplug`` (the USB adapter pulled out and put back),
``camera-unplug`` (the camera gone and back), ``brownout`` (one servo's supply sags),
``power-cycle`` (one servo loses power), ``restart-after-sigkill`` (the daemon killed
and started again).

Each case returns one entry of the bench JSON's ``faults``: ``{"name", "passed", ...}``.
The observer is a ZMQ SUB of the daemon's status stream (all topics), collected on a
thread with the monotonic arrival time of every message.
"""

from __future__ import annotations

import itertools
import json
import signal
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from foveate.daemon.bench.faults import _free_port, _ms, _Plant, _wait_state
from foveate.daemon.bench.processes import stop_process
from foveate.sim_backend.control_server import control_request
from foveate.sim_backend.servo import REBOOT_DURATION_S


class _Observer:
    """Every message of the status stream at ``port``, as ``(t_mono_s, topic, msg)``."""

    def __init__(self, port: int) -> None:
        import zmq

        self.messages: list[tuple[float, str, dict[str, Any]]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ctx = zmq.Context()
        self._sub = self._ctx.socket(zmq.SUB)
        self._sub.setsockopt(zmq.LINGER, 0)
        self._sub.setsockopt(zmq.SUBSCRIBE, b"")
        self._sub.connect(f"tcp://127.0.0.1:{port}")
        self._thread = threading.Thread(target=self._run, name="bench-observer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._sub.poll(50):
                topic, data = self._sub.recv_multipart()
                with self._lock:
                    self.messages.append((time.monotonic(), topic.decode(), json.loads(data)))

    def events(self) -> list[tuple[float, dict[str, Any]]]:
        with self._lock:
            return [(t, m) for t, topic, m in self.messages if topic == "event"]

    def first_state(self, state: str, after_s: float) -> float | None:
        """Arrival time of the first status in ``state`` after ``after_s``."""
        with self._lock:
            for t, topic, m in self.messages:
                if topic == "status" and t >= after_s and m.get("state") == state:
                    return t
        return None

    def statuses(self, t0: float, t1: float) -> list[dict[str, Any]]:
        with self._lock:
            return [m for t, topic, m in self.messages if topic == "status" and t0 <= t < t1]

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self._sub.close(linger=0)
        self._ctx.term()


def _until(pred: Any, timeout_s: float, step_s: float = 0.005) -> float | None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return time.monotonic()
        time.sleep(step_s)
    return None


def _run_case(body: Any) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="foveate-hotplug-") as d:
        plant = _Plant(Path(d))
        daemon = None
        obs = None
        try:
            port = _free_port()
            daemon = plant.daemon(port)
            obs = _Observer(port)
            tracking = _wait_state(port, "PURSUIT", 30.0)
            result: dict[str, Any] = body(plant, daemon, obs, tracking)
            return result
        finally:
            if obs is not None:
                obs.close()
            if daemon is not None:
                stop_process(daemon)
            plant.close()


def bus_unplug(stable_s: float = 30.0, away_s: float = 2.0) -> dict[str, Any]:
    """``bus-unplug``: after ``stable_s`` of tracking, the adapter away for ``away_s``.
    Passes if the servos were stopped (by their bus watchdog) while it was away, the daemon
    is back in PURSUIT ≤ 1.5 s after the port returned, without a restart, and its events
    came in order: FAULT, ``bus_lost``, ``bus_restored``, then tracking again."""

    def body(plant: _Plant, daemon: Any, obs: _Observer, tracking: bool) -> dict[str, Any]:
        time.sleep(stable_s)
        pid = daemon.pid
        t_unplug = time.monotonic()
        control_request(plant.control, {"cmd": "unplug_bus", "for_s": away_s})
        time.sleep(min(0.5, away_s / 2))
        speeds = plant.speeds()  # the plant's own control socket still answers
        stopped = max(speeds) < 0.01
        t_back = _until(lambda: Path(plant.link).exists(), away_s + 5.0)
        t_pursuit = None
        if t_back is not None:
            _until(lambda: obs.first_state("PURSUIT", t_back) is not None, 10.0, 0.02)
            t_pursuit = obs.first_state("PURSUIT", t_back)
        kinds = [
            m.get("kind") if m.get("kind") != "state" else f"state:{m.get('new')}"
            for t, m in obs.events()
            if t >= t_unplug
        ]
        wanted = ["state:FAULT", "bus_lost", "bus_restored"]
        order = [k for k in kinds if k in wanted]
        in_order = order[:3] == wanted
        back_s = None if t_back is None or t_pursuit is None else t_pursuit - t_back
        alive = daemon.poll() is None and daemon.pid == pid
        passed = bool(
            tracking and stopped and alive and in_order and back_s is not None and back_s <= 1.5
        )
        return {
            "name": "bus-unplug",
            "passed": passed,
            "stable_s": stable_s,
            "away_s": away_s,
            "stopped_while_away": stopped,
            "pursuit_after_return_ms": _ms(back_s),
            "restarted": not alive,
            "events": kinds[:8],
        }

    return _run_case(body)


def camera_unplug(away_s: float = 2.0) -> dict[str, Any]:
    """``camera-unplug``: frames stop and the endpoint vanishes for ``away_s``. Passes if
    no status in that time shows pursuit (nothing driven by stale frames), the camera
    state went ``stale`` or ``reconnecting``, and PURSUIT is back ≤ 1 s after frames
    return."""

    def body(plant: _Plant, daemon: Any, obs: _Observer, tracking: bool) -> dict[str, Any]:
        time.sleep(2.0)
        control_request(plant.control, {"cmd": "camera_unplug", "for_s": away_s})
        t_off = time.monotonic()
        t_back = t_off + away_s
        time.sleep(away_s)
        _until(lambda: obs.first_state("PURSUIT", t_back) is not None, 10.0, 0.02)
        t_pursuit = obs.first_state("PURSUIT", t_back)
        # Frames already in flight may still drive a few ticks; stale ones may not.
        away = obs.statuses(t_off + 0.3, t_back)
        chased = [m for m in away if m.get("state") in ("PURSUIT", "SACCADE")]
        cam_states = sorted({m.get("camera", {}).get("state") for m in away} - {None})
        back_s = None if t_pursuit is None else t_pursuit - t_back
        passed = bool(
            tracking
            and away
            and not chased
            and set(cam_states) & {"stale", "reconnecting"}
            and back_s is not None
            and back_s <= 1.0
        )
        return {
            "name": "camera-unplug",
            "passed": passed,
            "away_s": away_s,
            "statuses_while_away": len(away),
            "pursuit_while_away": len(chased),
            "camera_states": cam_states,
            "pursuit_after_return_ms": _ms(back_s),
        }

    return _run_case(body)


def power_cycle(servo_id: int = 1) -> dict[str, Any]:
    """``power-cycle``: servo ``servo_id`` loses its RAM (torque off, watchdog 0). Passes
    if the daemon has it reconfigured (torque back on, observed by polling the emulator
    every 10 ms) ≤ 100 ms after the servo answers again (its boot time after the power
    cycle), reported the event, and is back in PURSUIT."""

    def body(plant: _Plant, daemon: Any, obs: _Observer, tracking: bool) -> dict[str, Any]:
        time.sleep(2.0)
        t0 = time.monotonic()
        control_request(plant.control, {"cmd": "power_cycle", "id": servo_id})

        def torque_back() -> bool:
            servos = control_request(plant.control, {"cmd": "list"})["servos"]
            return all(s["torque"] for s in servos)

        t_torque = _until(torque_back, 5.0, 0.01)
        t_answers = t0 + REBOOT_DURATION_S  # the emulated servo is silent while it boots
        detected = [t for t, m in obs.events() if t >= t0 and m.get("kind") == "servo_power_cycled"]
        t_pursuit = None
        if t_torque is not None:
            _until(lambda: obs.first_state("PURSUIT", t_torque) is not None, 5.0, 0.02)
            t_pursuit = obs.first_state("PURSUIT", t_torque)
        reconf_s = None if t_torque is None else t_torque - t_answers
        passed = bool(
            tracking
            and reconf_s is not None
            and reconf_s <= 0.1
            and detected
            and t_pursuit is not None
        )
        return {
            "name": "power-cycle",
            "passed": passed,
            "id": servo_id,
            "reconfigured_after_answer_ms": _ms(reconf_s),
            "detected_event": bool(detected),
            "pursuit": t_pursuit is not None,
        }

    return _run_case(body)


_ids = itertools.count(1)  # request ids of the command channel


def _command(plant: _Plant, request: dict[str, Any], timeout_s: float = 3.0) -> dict[str, Any]:
    """One request on the daemon's command channel (``ipc://<tmp>/commands``)."""
    from foveate.daemon.io.commands import send_request

    request = {"id": str(next(_ids)), **request}
    reply = send_request(
        f"ipc://{plant.tmp}/commands", json.dumps(request).encode(), timeout_s=timeout_s
    )
    return reply if reply is not None else {"ok": False, "error": "no reply"}


def brownout(servo_id: int = 1, volts: float = 7.0, for_s: float = 1.0) -> dict[str, Any]:
    """``brownout``: servo ``servo_id``'s supply at ``volts`` for ``for_s``. Passes if the
    daemon enters FAULT naming the servo and the voltage with the head stopped, refuses
    ``resume`` while the voltage is low, and resumes tracking on ``resume`` after."""

    def body(plant: _Plant, daemon: Any, obs: _Observer, tracking: bool) -> dict[str, Any]:
        time.sleep(2.0)
        t0 = time.monotonic()
        control_request(
            plant.control, {"cmd": "brownout", "id": servo_id, "volts": volts, "for_s": for_s}
        )
        _until(lambda: obs.first_state("FAULT", t0) is not None, 3.0, 0.01)
        t_fault = obs.first_state("FAULT", t0)
        early = _command(plant, {"cmd": "resume"})
        time.sleep(0.3)
        stopped = max(plant.speeds()) < 0.01
        reasons: list[str] = []
        _until(lambda: bool(obs.statuses(t0, time.monotonic())), 1.0)
        for m in obs.statuses(t0, time.monotonic()):
            reasons += m.get("faults", [])
        named = any(f"servo id {servo_id}" in r and " V" in r for r in reasons)
        time.sleep(max(0.0, t0 + for_s + 0.2 - time.monotonic()))
        late = _command(plant, {"cmd": "resume"})
        t_resume = time.monotonic()
        _until(lambda: obs.first_state("PURSUIT", t_resume) is not None, 5.0, 0.02)
        back = obs.first_state("PURSUIT", t_resume) is not None
        passed = bool(
            tracking
            and t_fault is not None
            and stopped
            and named
            and not early.get("ok", False)
            and late.get("ok", False)
            and back
        )
        return {
            "name": "brownout",
            "passed": passed,
            "id": servo_id,
            "volts": volts,
            "fault_ms": _ms(None if t_fault is None else t_fault - t0),
            "reason": next((r for r in reasons if "servo id" in r), reasons[:1]),
            "stopped": stopped,
            "resume_while_low": early,
            "resume_after": late,
            "pursuit_after_resume": back,
        }

    return _run_case(body)


def restart_after_sigkill() -> dict[str, Any]:
    """``restart-after-sigkill``: the daemon killed with SIGKILL while tracking (the plant
    in its own process survives) and started again, as ``Restart=on-failure`` would.
    Passes if the new process re-acquires the target (PURSUIT) ≤ 2 s after it starts."""

    def body(plant: _Plant, daemon: Any, obs: _Observer, tracking: bool) -> dict[str, Any]:
        time.sleep(1.0)
        daemon.send_signal(signal.SIGKILL)
        daemon.wait(timeout=10)
        port = _free_port()
        obs2 = _Observer(port)
        t_start = time.monotonic()
        second = plant.daemon(port)
        try:
            _until(lambda: obs2.first_state("PURSUIT", t_start) is not None, 30.0, 0.02)
            t_pursuit = obs2.first_state("PURSUIT", t_start)
        finally:
            stop_process(second)
            obs2.close()
        reacquired_s = None if t_pursuit is None else t_pursuit - t_start
        return {
            "name": "restart-after-sigkill",
            "passed": bool(tracking and reacquired_s is not None and reacquired_s <= 2.0),
            "reacquired_ms": _ms(reacquired_s),
        }

    return _run_case(body)


def run_all(short: bool = False) -> list[dict[str, Any]]:
    """Every case of this module (``short``: 5 s of stable running instead of 30)."""
    return [
        bus_unplug(5.0 if short else 30.0),
        camera_unplug(),
        brownout(),
        power_cycle(),
        restart_after_sigkill(),
    ]
