"""``foveate cmd``: send one command to a running daemon and print its reply.

::

    foveate cmd status
    foveate cmd set_controller controller=decoupled
    foveate cmd set_desired u_px=420 v_px=300
    foveate cmd reboot_servo servo_id=2
    foveate cmd --endpoint ipc:///run/foveate/cmd.sock pause
    foveate cmd --json '{"cmd": "set_limits", "axis": "pan", "max_deg": 90}'

Arguments are ``key=value``; a value is parsed as JSON when it parses (``2`` is a number,
``true`` a boolean, ``"2"`` a string) and taken as a string otherwise. The request gets a
fresh id. ``--json`` sends a raw request: a JSON object without an ``id`` gets a fresh
one, anything else is sent exactly as given. The protocol is described in
:mod:`foveate.daemon.io.commands`.

Exit status: 0 when the daemon answered ``ok``, 1 when it refused the command, 69
(EX_UNAVAILABLE) when no reply came within ``--timeout``, 64 (EX_USAGE) for a bad
``key=value`` argument, 78 (EX_CONFIG) for an unreadable ``--config``.
"""

from __future__ import annotations

import argparse
import json
import sys
import uuid
from typing import Any

import zmq

from foveate.daemon.config.schema import EX_CONFIG, ConfigError, load
from foveate.daemon.io.commands import send_request

#: The default ``commands.endpoint``.
DEFAULT_ENDPOINT = "tcp://127.0.0.1:7711"
#: No reply (EX_UNAVAILABLE from sysexits.h).
EX_UNAVAILABLE = 69
#: Bad command line (EX_USAGE from sysexits.h).
EX_USAGE = 64


def add_parser(sub: Any) -> None:
    """Register ``foveate cmd``."""
    p = sub.add_parser(
        "cmd",
        help="send one command to the running daemon (foveate cmd help lists them)",
        description="Send one command to the running daemon over its command channel and "
        "print the JSON reply. Exit 0 if ok, 1 if refused, 69 if no reply.",
    )
    p.add_argument(
        "--endpoint",
        metavar="E",
        help=f"command channel endpoint (default: commands.endpoint of --config, "
        f"else {DEFAULT_ENDPOINT})",
    )
    p.add_argument("--config", metavar="FILE", help="take the endpoint from this config")
    p.add_argument(
        "--timeout", type=float, default=5.0, metavar="S", help="wait this long for the reply"
    )
    p.add_argument("--json", metavar="REQUEST", help="send this raw JSON request instead")
    p.add_argument("cmd_name", nargs="?", metavar="CMD", help="command name (see: help)")
    p.add_argument("cmd_args", nargs="*", metavar="key=value", help="command arguments")
    p.set_defaults(func=cmd_cmd)


def parse_value(text: str) -> Any:
    """A ``key=value`` value: JSON when it parses, else the string itself."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def build_request(command: str, pairs: list[str]) -> dict[str, Any]:
    """The request for ``CMD key=value ...`` with a fresh id. Raises ValueError."""
    request: dict[str, Any] = {"id": uuid.uuid4().hex, "cmd": command}
    for pair in pairs:
        k, sep, v = pair.partition("=")
        if not sep or not k:
            raise ValueError(f"argument {pair!r} is not key=value")
        if k in ("id", "cmd"):
            raise ValueError(f"argument {k!r} is reserved")
        request[k] = parse_value(v)
    return request


def _err(message: str) -> None:
    sys.stderr.write(message + "\n")


def cmd_cmd(args: argparse.Namespace) -> int:
    """Run ``foveate cmd``."""
    endpoint = args.endpoint
    if endpoint is None and args.config:
        try:
            endpoint = load(args.config).commands.endpoint
        except ConfigError as exc:
            _err(f"foveate: {args.config}: {exc}")
            return EX_CONFIG
    endpoint = endpoint or DEFAULT_ENDPOINT
    expect_id: Any = None
    if args.json is not None:
        if args.cmd_name is not None or args.cmd_args:
            _err("foveate cmd: give either --json or CMD [key=value ...]")
            return EX_USAGE
        raw = args.json
        try:
            parsed = json.loads(raw)
        except ValueError:
            parsed = None
        if isinstance(parsed, dict):
            if "id" not in parsed:
                parsed = {"id": uuid.uuid4().hex, **parsed}
                raw = json.dumps(parsed)
            expect_id = parsed["id"]
        payload = raw.encode("utf-8")
    else:
        if args.cmd_name is None:
            _err("foveate cmd: no command given (try: foveate cmd help)")
            return EX_USAGE
        try:
            request = build_request(args.cmd_name, args.cmd_args)
        except ValueError as exc:
            _err(f"foveate cmd: {exc}")
            return EX_USAGE
        expect_id = request["id"]
        payload = json.dumps(request).encode("utf-8")
    try:
        reply = send_request(endpoint, payload, expect_id=expect_id, timeout_s=args.timeout)
    except zmq.ZMQError as exc:
        _err(f"foveate cmd: {endpoint}: {exc}")
        return EX_UNAVAILABLE
    if reply is None:
        _err(
            f"foveate cmd: no reply from {endpoint} within {args.timeout} s "
            "(is the daemon running?)"
        )
        return EX_UNAVAILABLE
    sys.stdout.write(json.dumps(reply, indent=2) + "\n")
    return 0 if reply.get("ok") is True else 1


def main(argv: list[str] | None = None) -> int:
    """``python -m foveate.daemon.cli.cmd ARGS`` is ``foveate cmd ARGS``."""
    parser = argparse.ArgumentParser(prog="foveate")
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["cmd", *(sys.argv[1:] if argv is None else argv)])
    status: int = args.func(args)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
