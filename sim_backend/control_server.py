"""Control interface of a running emulator: JSON requests over a Unix socket.

Tests, benchmarks and the ``foveate sim-fault`` command script faults in an emulator
running in another process. The protocol is one JSON object per line (UTF-8,
``\\n``-terminated) in each direction, one request per connection or several in a row:

====================  ==============================================================
request               reply (``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``)
====================  ==============================================================
``{"cmd": "list"}``   ``servos``: ``[{"id", "model", "protocol", "torque", "position",
                      "hardware_error"}]`` (register values)
``{"cmd": "inject",   hardware fault latched on the servo (``input_voltage``,
"id": 1, "fault":     ``overheating``, ``motor_encoder``, ``electrical_shock``,
"overload"}``         ``overload``)
``{"cmd": "wire",     ``fault``: the wire fault as stored (see
"fault": {...}}``     :meth:`~foveate.sim_backend.wire_faults.WireFault.from_dict`)
``{"cmd": "clear"}``  ``removed``: number of wire faults removed (optional ``id``,
                      ``kind``)
``{"cmd": "faults"}`` ``faults``: the active wire faults
``{"cmd":             environment of one servo (``id``) or all: ``input_voltage_v``,
"set_env", ...}``     ``ambient_temperature_c``, ``load_torque_nm``
``{"cmd": "state"}``  ``servos``: ``[{"id", "angle_rad", "velocity_rad_s"}]`` (true
                      output shaft angles)
``{"cmd":             supply of servo ``id`` at ``volts`` for ``for_s`` seconds, then
"brownout", ...}``    back (the firmware's Input Voltage Error and Shutdown behaviour)
``{"cmd":             servo ``id`` loses power: RAM to defaults (torque off, watchdog
"power_cycle",        0), EEPROM kept, silent while it boots
"id": 1}``
``{"cmd":             (``foveate sim`` only) the bus adapter pulled out for ``for_s``:
"unplug_bus", ...}``  the pty closes, the link reappears on a new pty afterwards
``{"cmd":             (``foveate sim`` only) no frames and no frame endpoint for
"camera_unplug",...}`` ``for_s`` seconds
``{"cmd": "ping"}``   ``{"ok": true}``
====================  ==============================================================

Every socket operation has a timeout; the server runs in a daemon thread and
:meth:`ControlServer.close` joins it and removes the socket file.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from foveate.control.errors import FoveateError
from foveate.drivers.control_tables import HardwareFault
from foveate.sim_backend.bus import Bus
from foveate.sim_backend.servo import EmulatedServo
from foveate.sim_backend.wire_faults import WireFaultError

logger = logging.getLogger(__name__)

__all__ = [
    "ControlError",
    "ControlServer",
    "Handler",
    "control_request",
    "handle_request",
    "request_duration_s",
]

_MAX_LINE = 65536


class ControlError(FoveateError, ConnectionError):
    """The control server could not be reached, or answered with an error."""


def _register(servo: EmulatedServo, name: str) -> int | None:
    try:
        field = servo.model.field(name)
    except KeyError:
        return None
    raw = bytes(servo.read(field.address, field.size))
    return int.from_bytes(raw, "little", signed=field.signed)


def _hardware_error(servo: EmulatedServo) -> int:
    if servo.protocol == 1:
        return int(servo.protocol1_error_bits())
    value = _register(servo, "hardware_error_status")
    return 0 if value is None else value


def _servos_for(bus: Bus, request: Mapping[str, Any]) -> list[EmulatedServo]:
    if request.get("id") is None:
        return bus.servos
    return [bus.servo(int(request["id"]))]


#: A control command served outside the bus (``unplug_bus``, ``camera_unplug``): the
#: request in, the reply out; raises ValueError for a bad request.
Handler = Callable[[Mapping[str, Any]], dict[str, Any]]


def request_duration_s(request: Mapping[str, Any]) -> float:
    """The request's ``for_s`` (seconds, within [0, 3600]); ValueError otherwise."""
    value = request.get("for_s")
    if value is None:
        raise ValueError(f"{request.get('cmd')} needs 'for_s' (seconds)")
    for_s = float(value)
    if not 0.0 <= for_s <= 3600.0:
        raise ValueError(f"'for_s' must be within [0, 3600] s, got {for_s}")
    return for_s


def _brownout(bus: Bus, request: Mapping[str, Any]) -> dict[str, Any]:
    """Supply voltage of one servo at ``volts`` for ``for_s`` seconds, then back."""
    if request.get("id") is None or request.get("volts") is None:
        raise ValueError("brownout needs the servo 'id', 'volts' and 'for_s'")
    servo = bus.servo(int(request["id"]))
    volts, for_s = float(request["volts"]), request_duration_s(request)
    if not 0.0 <= volts <= 30.0:
        raise ValueError(f"'volts' must be within [0, 30], got {volts}")
    before = servo.input_voltage_v
    servo.set_environment(input_voltage_v=volts)

    def restore() -> None:
        with bus.lock:
            servo.set_environment(input_voltage_v=before)

    timer = threading.Timer(for_s, restore)
    timer.daemon = True
    timer.start()
    return {"ok": True, "id": servo.id, "volts": volts, "restore_volts": before}


def handle_request(
    bus: Bus, request: Mapping[str, Any], handlers: Mapping[str, Handler] | None = None
) -> dict[str, Any]:
    """Execute one control request on ``bus`` (or by one of ``handlers``, keyed by the
    command); the reply as a dict (never raises)."""
    try:
        cmd = request.get("cmd")
        if handlers and isinstance(cmd, str) and cmd in handlers:
            return handlers[cmd](request)
        with bus.lock:
            return _handle(bus, request)
    except (KeyError, ValueError, TypeError, WireFaultError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        return {"ok": False, "error": f"{type(exc).__name__}: {msg}"}


def _handle(bus: Bus, request: Mapping[str, Any]) -> dict[str, Any]:
    cmd = request.get("cmd")
    if cmd == "ping":
        return {"ok": True}
    if cmd == "list":
        servos = []
        for s in bus.servos:
            torque = _register(s, "torque_enable")
            servos.append(
                {
                    "id": s.id,
                    "model": s.model.name,
                    "protocol": s.protocol,
                    "torque": bool(torque),
                    "position": _register(s, "present_position"),
                    "hardware_error": _hardware_error(s),
                }
            )
        return {"ok": True, "servos": servos}
    if cmd == "inject":
        name = str(request.get("fault", "")).upper()
        try:
            fault = HardwareFault[name]
        except KeyError:
            allowed = [f.name.lower() for f in HardwareFault]
            raise ValueError(
                f"unknown hardware fault {request.get('fault')!r}; allowed: {allowed}"
            ) from None
        if request.get("id") is None:
            raise ValueError("inject needs the servo 'id'")
        bus.servo(int(request["id"])).inject_hardware_fault(fault)
        return {"ok": True}
    if cmd == "wire":
        spec = request.get("fault")
        if not isinstance(spec, Mapping):
            raise ValueError("wire needs a 'fault' object, e.g. {'kind': 'drop', 'id': 1}")
        return {"ok": True, "fault": bus.faults.add(spec).to_dict()}
    if cmd == "clear":
        sid = None if request.get("id") is None else int(request["id"])
        kind = request.get("kind")
        return {"ok": True, "removed": bus.faults.clear(sid, None if kind is None else str(kind))}
    if cmd == "faults":
        return {"ok": True, "faults": [f.to_dict() for f in bus.faults.active()]}
    if cmd == "set_env":
        env: dict[str, float | None] = {}
        for key in ("input_voltage_v", "ambient_temperature_c", "load_torque_nm"):
            if request.get(key) is not None:
                env[key] = float(request[key])
        if not env:
            raise ValueError(
                "set_env needs input_voltage_v, ambient_temperature_c and/or load_torque_nm"
            )
        for s in _servos_for(bus, request):
            s.set_environment(**env)
        return {"ok": True}
    if cmd == "brownout":
        return _brownout(bus, request)
    if cmd == "power_cycle":
        if request.get("id") is None:
            raise ValueError("power_cycle needs the servo 'id'")
        servo = bus.servo(int(request["id"]))
        servo.power_cycle()
        return {"ok": True, "id": servo.id}
    if cmd in ("unplug_bus", "camera_unplug"):
        raise ValueError(f"{cmd} is served by the `foveate sim` process only")
    if cmd == "state":
        return {
            "ok": True,
            "servos": [
                {
                    "id": s.id,
                    "angle_rad": s.output_angle_rad(),
                    "velocity_rad_s": s.output_velocity_rad_s(),
                }
                for s in bus.servos
            ],
        }
    allowed_cmds = [
        "list",
        "inject",
        "wire",
        "clear",
        "faults",
        "set_env",
        "brownout",
        "power_cycle",
        "state",
        "ping",
        "unplug_bus",
        "camera_unplug",
    ]
    raise ValueError(f"unknown control command {cmd!r}; allowed: {allowed_cmds}")


class ControlServer:
    """Serve :func:`handle_request` for ``bus`` on the Unix socket ``path``.

    A stale socket file at ``path`` is replaced; any other existing file is an error.
    """

    def __init__(
        self,
        bus: Bus,
        path: str | os.PathLike[str],
        *,
        timeout_s: float = 2.0,
        handlers: Mapping[str, Handler] | None = None,
    ):
        self.bus = bus
        self.handlers = dict(handlers or {})
        self.path = Path(path)
        self.timeout_s = timeout_s
        if self.path.exists() or self.path.is_symlink():
            if not self.path.is_socket():
                raise ControlError(f"control socket path {self.path} exists and is not a socket")
            self.path.unlink()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.bind(str(self.path))
        self._sock.listen(8)
        self._sock.settimeout(0.1)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="sim-control", daemon=True)
        self._thread.start()
        logger.info("control interface on %s", self.path)

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            with conn:
                conn.settimeout(self.timeout_s)
                try:
                    self._session(conn)
                except (OSError, ValueError) as exc:
                    logger.debug("control connection ended: %s", exc)

    def _session(self, conn: socket.socket) -> None:
        buf = b""
        while not self._stop.is_set():
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                return
            if not chunk:
                return
            buf += chunk
            if len(buf) > _MAX_LINE:
                raise ValueError("control request too long")
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                if not line.strip():
                    continue
                try:
                    request = json.loads(line)
                    if not isinstance(request, dict):
                        raise ValueError("a control request must be a JSON object")
                    reply = handle_request(self.bus, request, self.handlers)
                except ValueError as exc:
                    reply = {"ok": False, "error": f"bad request: {exc}"}
                conn.sendall(json.dumps(reply).encode() + b"\n")

    def close(self) -> None:
        """Stop serving, join the thread, remove the socket file. Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join()
        self._sock.close()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()

    def __enter__(self) -> ControlServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def control_request(
    path: str | os.PathLike[str], request: Mapping[str, Any], *, timeout_s: float = 2.0
) -> dict[str, Any]:
    """Send one request to the control server at ``path``; return its reply.

    Raises :class:`ControlError` if the server is unreachable, times out, or replies
    ``{"ok": false}`` (its message is in the exception).
    """
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
            sock.settimeout(timeout_s)
            sock.connect(str(path))
            sock.sendall(json.dumps(dict(request)).encode() + b"\n")
            buf = b""
            while b"\n" not in buf:
                chunk = sock.recv(4096)
                if not chunk:
                    break
                buf += chunk
    except OSError as exc:
        raise ControlError(f"control server at {path}: {exc}") from exc
    if b"\n" not in buf:
        raise ControlError(f"control server at {path} closed without a reply")
    reply: dict[str, Any] = json.loads(buf.split(b"\n", 1)[0])
    if not reply.get("ok"):
        raise ControlError(f"control server at {path}: {reply.get('error', 'error')}")
    return reply
