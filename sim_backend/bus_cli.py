"""``foveate sim-bus`` (run an emulated Dynamixel bus on a pty) and ``foveate sim-fault``.

``foveate sim-bus --model XM430-W350 --ids 1,2 [--model AX-12A --ids 3 ...]`` starts a bus
on the real clock, prints the pty device path as the first line of stdout, keeps an
optional symlink (``--link``), serves an optional control socket (``--control``) and
stops cleanly (exit 0, symlink and socket removed) on SIGINT / SIGTERM. ``--config FILE``
reads the same settings from a TOML file (keys in ``docs/emulator.md``).

``foveate sim-fault --control PATH COMMAND ...`` sends one control request to a running
emulator (``list``, ``state``, ``faults``, ``inject``, ``wire``, ``clear``, ``set-env``)
and prints the JSON reply.

Exit status: 0 on success, 2 for bad arguments (argparse), 78 (EX_CONFIG) for a bad
config file, 69 (EX_UNAVAILABLE) when the control server cannot be reached or refuses.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from foveate.control.errors import FoveateError
from foveate.drivers import control_tables as ct
from foveate.sim_backend.payload import Payload, PayloadError
from foveate.sim_backend.plant import Dynamics

logger = logging.getLogger(__name__)

__all__ = [
    "EX_CONFIG",
    "EX_UNAVAILABLE",
    "BusConfig",
    "SimBusConfigError",
    "ServoGroup",
    "add_parser",
    "load_config",
    "run_sim_bus",
    "run_sim_fault",
]

EX_CONFIG = 78
EX_UNAVAILABLE = 69
MAX_ID = 252
#: Supply voltages sim-bus accepts (``--volts``, ``volts``).
VOLTS_RANGE = (0.0, 30.0)
VALID_BAUDS = (
    9600,
    57600,
    115200,
    1_000_000,
    2_000_000,
    3_000_000,
    4_000_000,
    4_500_000,
    10_500_000,
)


class SimBusConfigError(FoveateError, ValueError):
    """A bad sim-bus setting (config file key or command-line value); names it."""


@dataclass(frozen=True)
class ServoGroup:
    """Servos of one model: ``model`` name and their ``ids``."""

    model: str
    ids: tuple[int, ...]


@dataclass
class BusConfig:
    """Everything ``sim-bus`` needs to start a bus."""

    servos: list[ServoGroup] = field(default_factory=list)
    protocol: int | None = None
    baud: int = 1_000_000
    link: str | None = None
    wire_model: bool = False
    usb_latency_ms: float = 0.0
    control: str | None = None
    seed: int = 0
    dynamics: Dynamics = Dynamics.PHYSICAL
    volts: float | None = None
    payloads: dict[int, Payload] = field(default_factory=dict)

    def validate(self) -> int:
        """Check models, ids and protocol; return the bus protocol. Raises SimBusConfigError."""
        if not self.servos:
            raise SimBusConfigError(
                "no servos: give --model NAME --ids 1,2 (or [[servos]] in config)"
            )
        seen: set[int] = set()
        protocols: set[int] = set()
        for group in self.servos:
            spec = _model(group.model)
            protocols.add(spec.protocol)
            if not group.ids:
                raise SimBusConfigError(f"no ids for model {group.model}")
            for sid in group.ids:
                if not 0 <= sid <= MAX_ID:
                    raise SimBusConfigError(f"servo id {sid} not allowed: ids are 0..{MAX_ID}")
                if sid in seen:
                    raise SimBusConfigError(f"servo id {sid} given twice")
                seen.add(sid)
            if self.protocol is not None and spec.protocol != self.protocol:
                raise SimBusConfigError(
                    f"model {spec.name} speaks protocol {spec.protocol}, not protocol "
                    f"{self.protocol}; protocol {self.protocol} models: "
                    f"{_models_of(self.protocol)}"
                )
        if len(protocols) > 1:
            raise SimBusConfigError(
                f"models of protocols {sorted(protocols)} cannot share one bus; "
                f"protocol 1: {_models_of(1)}, protocol 2: {_models_of(2)}"
            )
        if self.baud not in VALID_BAUDS:
            raise SimBusConfigError(
                f"baud rate {self.baud} not allowed; allowed: {list(VALID_BAUDS)}"
            )
        if self.usb_latency_ms < 0:
            raise SimBusConfigError(f"usb_latency_ms {self.usb_latency_ms} must be >= 0")
        if self.volts is not None:
            check_volts(self.volts, "volts")
        for sid in self.payloads:
            if sid not in seen:
                raise SimBusConfigError(f"payload for servo id {sid}, which is not on the bus")
        return self.protocol if self.protocol is not None else protocols.pop()


def check_volts(volts: float, name: str) -> float:
    """``volts`` if it is a supply voltage in :data:`VOLTS_RANGE` (0 excluded), else an error."""
    lo, hi = VOLTS_RANGE
    if not lo < volts <= hi:
        raise SimBusConfigError(f"{name} {volts!r} not allowed: a supply voltage in ({lo}, {hi}] V")
    return volts


def parse_payload(text: str, name: str = "--payload") -> tuple[int, Payload]:
    """``ID:MASS_KG:ARM_M`` → (id, pendulum payload); :class:`SimBusConfigError` names it."""
    parts = text.split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        sid, mass, arm = int(parts[0]), float(parts[1]), float(parts[2])
    except ValueError:
        raise SimBusConfigError(
            f"{name} {text!r} not allowed: use ID:MASS_KG:ARM_M, e.g. 1:0.49:0.1"
        ) from None
    return sid, _payload(sid, mass, arm, f"{name} {text!r}")


def _payload(sid: int, mass: float, arm: float, what: str) -> Payload:
    if not 0 <= sid <= MAX_ID:
        raise SimBusConfigError(f"{what}: servo id {sid} not allowed: ids are 0..{MAX_ID}")
    try:
        return Payload.pendulum(mass, arm)
    except PayloadError as exc:
        raise SimBusConfigError(f"{what} not allowed: {exc} (mass >= 0 kg, arm > 0 m)") from None


def _models_of(protocol: int) -> list[str]:
    return sorted(name for name, spec in ct.MODELS.items() if spec.protocol == protocol)


def _model(name: str) -> ct.ModelSpec:
    try:
        return ct.get_model(name)
    except KeyError:
        raise SimBusConfigError(
            f"unknown model {name!r}; known models: {sorted(ct.MODELS)}"
        ) from None


def _parse_ids(text: str) -> tuple[int, ...]:
    ids: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part:
            lo_s, hi_s = part.split("-", 1)
            lo, hi = int(lo_s), int(hi_s)
            ids.extend(range(lo, hi + 1))
        else:
            ids.append(int(part))
    return tuple(ids)


def _ids_type(text: str) -> tuple[int, ...]:
    try:
        ids = _parse_ids(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"bad id list {text!r}: use comma-separated integers 0..{MAX_ID}, e.g. 1,2"
        ) from None
    for sid in ids:
        if not 0 <= sid <= MAX_ID:
            raise argparse.ArgumentTypeError(f"servo id {sid} not allowed: ids are 0..{MAX_ID}")
    if not ids:
        raise argparse.ArgumentTypeError(f"empty id list {text!r}")
    return ids


def _model_type(text: str) -> str:
    try:
        return _model(text).name
    except SimBusConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


_CONFIG_KEYS = {
    "servos",
    "protocol",
    "baud",
    "link",
    "wire_model",
    "usb_latency_ms",
    "control",
    "seed",
    "dynamics",
    "volts",
    "payload",
}


def load_config(path: str | Path) -> BusConfig:
    """Read a sim-bus TOML config file; :class:`SimBusConfigError` names the bad key."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise SimBusConfigError(f"cannot read config file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SimBusConfigError(f"config file {path} is not valid TOML: {exc}") from None
    return config_from_mapping(data, source=str(path))


def config_from_mapping(data: Mapping[str, Any], *, source: str = "config") -> BusConfig:
    """Build a :class:`BusConfig` from parsed TOML (see :func:`load_config`)."""
    unknown = set(data) - _CONFIG_KEYS
    if unknown:
        raise SimBusConfigError(
            f"{source}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_CONFIG_KEYS)}"
        )
    cfg = BusConfig()
    servos = data.get("servos", [])
    if not isinstance(servos, list):
        raise SimBusConfigError(f"{source}: 'servos' must be an array of tables ([[servos]])")
    for i, entry in enumerate(servos):
        if not isinstance(entry, Mapping) or set(entry) - {"model", "ids"}:
            raise SimBusConfigError(
                f"{source}: servos[{i}] needs exactly the keys 'model' and 'ids'"
            )
        model, ids = entry.get("model"), entry.get("ids")
        if not isinstance(model, str):
            raise SimBusConfigError(f"{source}: servos[{i}].model must be a string")
        if isinstance(ids, int):
            ids = [ids]
        if not isinstance(ids, list) or not all(isinstance(x, int) for x in ids):
            raise SimBusConfigError(f"{source}: servos[{i}].ids must be a list of integers")
        cfg.servos.append(ServoGroup(model, tuple(ids)))

    def typed(key: str, kind: type | tuple[type, ...]) -> Any:
        value = data[key]
        if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
            raise SimBusConfigError(f"{source}: {key} has the wrong type ({type(value).__name__})")
        return value

    if "protocol" in data:
        cfg.protocol = typed("protocol", int)
        if cfg.protocol not in (1, 2):
            raise SimBusConfigError(f"{source}: protocol {cfg.protocol} not allowed; allowed: 1, 2")
    if "baud" in data:
        cfg.baud = typed("baud", int)
    if "link" in data:
        cfg.link = typed("link", str)
    if "wire_model" in data:
        cfg.wire_model = typed("wire_model", bool)
    if "usb_latency_ms" in data:
        cfg.usb_latency_ms = float(typed("usb_latency_ms", (int, float)))
    if "control" in data:
        cfg.control = typed("control", str)
    if "seed" in data:
        cfg.seed = typed("seed", int)
    if "dynamics" in data:
        name = typed("dynamics", str)
        allowed = [d.value for d in Dynamics]
        if name not in allowed:
            raise SimBusConfigError(f"{source}: dynamics {name!r} not allowed; allowed: {allowed}")
        cfg.dynamics = Dynamics(name)
    if "volts" in data:
        cfg.volts = check_volts(float(typed("volts", (int, float))), f"{source}: volts")
    payloads = data.get("payload", [])
    if not isinstance(payloads, list):
        raise SimBusConfigError(f"{source}: 'payload' must be an array of tables ([[payload]])")
    for i, entry in enumerate(payloads):
        keys = {"id", "mass_kg", "arm_m"}
        if not isinstance(entry, Mapping) or set(entry) != keys:
            raise SimBusConfigError(f"{source}: payload[{i}] needs exactly the keys {sorted(keys)}")
        sid, mass, arm = entry["id"], entry["mass_kg"], entry["arm_m"]
        if not isinstance(sid, int) or not all(isinstance(x, int | float) for x in (mass, arm)):
            raise SimBusConfigError(f"{source}: payload[{i}] needs an integer id and numbers")
        cfg.payloads[sid] = _payload(sid, float(mass), float(arm), f"{source}: payload[{i}]")
    return cfg


# ------------------------------------------------------------------------ parsers


def add_parser(subparsers: Any) -> None:
    """Register ``sim-bus`` and ``sim-fault`` (each only once) on ``subparsers``."""
    choices = getattr(subparsers, "choices", {}) or {}
    if "sim-bus" not in choices:
        _add_sim_bus(subparsers)
    if "sim-fault" not in choices:
        _add_sim_fault(subparsers)


def _add_sim_bus(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sim-bus",
        help="run an emulated Dynamixel bus on a pseudo-terminal",
        description="Run emulated Dynamixel servos behind a pty (prints its path first).",
    )
    p.add_argument(
        "--model",
        action="append",
        type=_model_type,
        default=[],
        help=f"servo model (repeat with --ids for mixed buses); one of {sorted(ct.MODELS)}",
    )
    p.add_argument(
        "--ids",
        action="append",
        type=_ids_type,
        default=[],
        help=f"comma-separated ids 0..{MAX_ID} of the preceding --model",
    )
    p.add_argument("--protocol", type=int, choices=(1, 2), help="bus protocol (default: models')")
    p.add_argument("--baud", type=int, help="baud rate for the wire-time model (default 1000000)")
    p.add_argument("--link", help="keep a symlink to the pty device at this path")
    p.add_argument(
        "--wire-model",
        action="store_true",
        default=None,
        help="delay replies by their wire time (10 bits per byte), RDT and USB latency",
    )
    p.add_argument("--usb-latency-ms", type=float, help="USB latency added per transaction")
    p.add_argument("--control", help="serve the JSON control interface on this Unix socket")
    p.add_argument("--seed", type=int, help="seed of the servos' and wire faults' randomness")
    p.add_argument(
        "--dynamics",
        choices=[d.value for d in Dynamics],
        help="physical: firmware loop, motor, friction, payload (default); ideal: exact tracking",
    )
    p.add_argument(
        "--payload",
        action="append",
        default=[],
        metavar="ID:MASS_KG:ARM_M",
        help="a point mass on a light arm of servo ID, hanging down at the centre (repeatable)",
    )
    p.add_argument("--volts", type=float, help="supply voltage at start (V, as set-env --voltage)")
    p.add_argument("--config", help="TOML file with the same settings (see docs/emulator.md)")
    p.set_defaults(func=run_sim_bus, _parser=p)


def _add_sim_fault(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sim-fault",
        help="script faults in a running emulator through its control socket",
        description="Send one request to a sim-bus control socket and print the reply.",
    )
    p.add_argument("--control", required=True, help="the emulator's control socket path")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for the reply")
    sub = p.add_subparsers(dest="fault_command", metavar="COMMAND", required=True)
    sub.add_parser("list", help="servos with model, torque, position, hardware error")
    sub.add_parser("state", help="true output angles")
    sub.add_parser("faults", help="active wire faults")
    inj = sub.add_parser("inject", help="latch a hardware fault on a servo")
    inj.add_argument("id", type=int)
    inj.add_argument(
        "fault",
        choices=["input_voltage", "overheating", "motor_encoder", "electrical_shock", "overload"],
    )
    wire = sub.add_parser("wire", help="add a wire fault")
    wire.add_argument(
        "kind", choices=["drop", "corrupt", "truncate", "delay", "duplicate", "offline"]
    )
    wire.add_argument("--id", type=int, help="servo id (default: the whole bus)")
    wire.add_argument("--count", type=int, help="fire on the next N replies only")
    wire.add_argument("--probability", type=float, default=1.0)
    wire.add_argument("--delay-ms", type=float, default=0.0)
    wire.add_argument("--truncate-to", type=int)
    clr = sub.add_parser("clear", help="remove wire faults")
    clr.add_argument("--id", type=int)
    clr.add_argument("--kind")
    env = sub.add_parser("set-env", help="set supply voltage, ambient temperature, load")
    env.add_argument("--id", type=int, help="servo id (default: all)")
    env.add_argument("--voltage", type=float, dest="input_voltage_v")
    env.add_argument("--temperature", type=float, dest="ambient_temperature_c")
    env.add_argument("--load", type=float, dest="load_torque_nm")
    unplug = sub.add_parser(
        "unplug-bus", help="(foveate sim) pull the bus adapter out for S seconds"
    )
    unplug.add_argument("--for", type=float, dest="for_s", required=True, metavar="S")
    cam = sub.add_parser(
        "camera-unplug", help="(foveate sim) no frames and no frame endpoint for S seconds"
    )
    cam.add_argument("--for", type=float, dest="for_s", required=True, metavar="S")
    cam.add_argument(
        "--width-px", type=int, metavar="W", help="the camera comes back at this width"
    )
    cam.add_argument(
        "--height-px", type=int, metavar="H", help="the camera comes back at this height"
    )
    brown = sub.add_parser("brownout", help="supply voltage of one servo at V for S seconds")
    brown.add_argument("--id", type=int, required=True)
    brown.add_argument("--volts", type=float, required=True, metavar="V")
    brown.add_argument("--for", type=float, dest="for_s", required=True, metavar="S")
    cyc = sub.add_parser("power-cycle", help="one servo loses power: RAM defaults, EEPROM kept")
    cyc.add_argument("--id", type=int, required=True)
    p.set_defaults(func=run_sim_fault, _parser=p)


# ------------------------------------------------------------------------ commands


def _merge_args(cfg: BusConfig, args: argparse.Namespace) -> None:
    """Add the command line's servos to ``cfg`` and let its options override."""
    if args.model or args.ids:
        if len(args.model) != len(args.ids):
            raise SimBusConfigError(
                f"{len(args.model)} --model but {len(args.ids)} --ids: give one --ids per --model"
            )
        cfg.servos.extend(ServoGroup(m, i) for m, i in zip(args.model, args.ids, strict=True))
    for key in ("protocol", "baud", "link", "wire_model", "usb_latency_ms", "control", "seed"):
        value = getattr(args, key)
        if value is not None:
            setattr(cfg, key, value)
    if args.dynamics is not None:
        cfg.dynamics = Dynamics(args.dynamics)


def _merge_physical_args(cfg: BusConfig, args: argparse.Namespace) -> None:
    """--volts and --payload (bad values: exit 78, naming the flag)."""
    if args.volts is not None:
        cfg.volts = check_volts(args.volts, "--volts")
    for text in args.payload:
        sid, payload = parse_payload(text)
        cfg.payloads[sid] = payload


def run_sim_bus(args: argparse.Namespace) -> int:
    """Run the emulator until SIGINT / SIGTERM; see the module documentation."""
    from foveate.drivers.interfaces import MonotonicClock
    from foveate.sim_backend.bus import Bus, WireTiming
    from foveate.sim_backend.control_server import ControlServer
    from foveate.sim_backend.transport import PtyBus
    from foveate.sim_backend.wire_faults import WireFaults

    parser: argparse.ArgumentParser = args._parser
    try:
        cfg = load_config(args.config) if args.config else BusConfig()
    except SimBusConfigError as exc:
        print(f"foveate sim-bus: bad config: {exc}", file=sys.stderr)  # noqa: T201
        return EX_CONFIG
    try:
        _merge_args(cfg, args)
    except SimBusConfigError as exc:
        parser.error(str(exc))  # exits with status 2
    try:
        _merge_physical_args(cfg, args)
    except SimBusConfigError as exc:
        print(f"foveate sim-bus: {exc}", file=sys.stderr)  # noqa: T201
        return EX_CONFIG
    try:
        protocol = cfg.validate()
    except SimBusConfigError as exc:
        if args.config:
            print(f"foveate sim-bus: bad config {args.config}: {exc}", file=sys.stderr)  # noqa: T201
            return EX_CONFIG
        parser.error(str(exc))  # exits with status 2

    timing = WireTiming(cfg.wire_model, cfg.baud, cfg.usb_latency_ms / 1000.0)
    bus = Bus(protocol, MonotonicClock(), timing=timing, faults=WireFaults(cfg.seed))
    for group in cfg.servos:
        for sid in group.ids:
            servo = bus.add(
                group.model,
                sid,
                seed=cfg.seed + sid,
                dynamics=cfg.dynamics,
                payload=cfg.payloads.get(sid),
            )
            if cfg.volts is not None:
                servo.set_environment(input_voltage_v=cfg.volts)

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        logger.info("signal %d: stopping", signum)
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    pty: PtyBus | None = None
    control: ControlServer | None = None
    try:
        try:
            pty = PtyBus(bus, link=cfg.link)
            if cfg.control:
                control = ControlServer(bus, cfg.control)
        except OSError as exc:
            print(f"foveate sim-bus: {exc}", file=sys.stderr)  # noqa: T201
            return EX_UNAVAILABLE
        print(pty.path, flush=True)  # noqa: T201
        logger.warning(
            "emulating %s on %s (protocol %d%s%s)",
            ", ".join(f"{s.model.name}#{s.id}" for s in bus.servos),
            pty.path,
            protocol,
            f", link {cfg.link}" if cfg.link else "",
            f", control {cfg.control}" if cfg.control else "",
        )
        while not stop.wait(0.1):
            if not pty.running:
                logger.error("transport stopped: %s", pty.error)
                return 1
        return 0
    finally:
        if control is not None:
            control.close()
        if pty is not None:
            pty.close()
        for s, handler in old.items():
            signal.signal(s, handler)


def run_sim_fault(args: argparse.Namespace) -> int:
    """Send one control request; print the JSON reply (exit 69 if it fails)."""
    from foveate.sim_backend.control_server import ControlError, control_request

    request: dict[str, Any]
    cmd = args.fault_command
    if cmd in ("list", "state", "faults"):
        request = {"cmd": cmd}
    elif cmd == "inject":
        request = {"cmd": "inject", "id": args.id, "fault": args.fault}
    elif cmd == "wire":
        fault = {
            "kind": args.kind,
            "id": args.id,
            "count": args.count,
            "probability": args.probability,
            "delay_s": args.delay_ms / 1000.0,
            "truncate_to": args.truncate_to,
        }
        request = {"cmd": "wire", "fault": fault}
    elif cmd == "clear":
        request = {"cmd": "clear", "id": args.id, "kind": args.kind}
    elif cmd == "unplug-bus":
        request = {"cmd": "unplug_bus", "for_s": args.for_s}
    elif cmd == "camera-unplug":
        request = {"cmd": "camera_unplug", "for_s": args.for_s}
        for key in ("width_px", "height_px"):  # the sim refuses one without the other
            if getattr(args, key) is not None:
                request[key] = getattr(args, key)
    elif cmd == "brownout":
        request = {"cmd": "brownout", "id": args.id, "volts": args.volts, "for_s": args.for_s}
    elif cmd == "power-cycle":
        request = {"cmd": "power_cycle", "id": args.id}
    else:  # set-env
        request = {
            "cmd": "set_env",
            "id": args.id,
            "input_voltage_v": args.input_voltage_v,
            "ambient_temperature_c": args.ambient_temperature_c,
            "load_torque_nm": args.load_torque_nm,
        }
    try:
        reply = control_request(args.control, request, timeout_s=args.timeout)
    except ControlError as exc:
        print(f"foveate sim-fault: {exc}", file=sys.stderr)  # noqa: T201
        return EX_UNAVAILABLE
    print(json.dumps(reply, indent=2))  # noqa: T201
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``sim-bus`` / ``sim-fault`` without the top-level ``foveate`` command."""
    parser = argparse.ArgumentParser(prog="foveate")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    status: int = args.func(args)
    return status
