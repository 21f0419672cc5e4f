"""``foveate dashboard``: the live web dashboard of one daemon, in its own process.

Serves ``http://127.0.0.1:7720/`` by default; the daemon's endpoints come from the config
(``--config``, default the built-in one) unless given. A non-loopback ``--bind`` needs a
token: read from ``--token-file`` (created with a new token when it does not exist), or
generated and printed once.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import secrets
import signal
import sys
from pathlib import Path
from typing import Any

from foveate.daemon.config.schema import EX_CONFIG, ConfigError, load, load_default

DEFAULT_BIND = "127.0.0.1:7720"


def add_parser(sub: Any) -> None:
    p = sub.add_parser("dashboard", help="serve the live web dashboard of a running daemon")
    p.add_argument(
        "--bind",
        default=DEFAULT_BIND,
        metavar="HOST:PORT",
        help=f"where to listen (default {DEFAULT_BIND}; non-loopback needs a token)",
    )
    p.add_argument("--config", metavar="FILE", help="the daemon's config (for its endpoints)")
    p.add_argument("--status", metavar="ENDPOINT", help="the daemon's status stream")
    p.add_argument("--commands", metavar="ENDPOINT", help="the daemon's command channel")
    p.add_argument("--preview", metavar="ENDPOINT", help="the daemon's preview stream")
    p.add_argument(
        "--token-file", metavar="FILE", help="the access token (created with a new one if missing)"
    )
    p.add_argument(
        "--read-only",
        action="store_true",
        help="serve the page without the controls and refuse every command",
    )
    p.set_defaults(func=cmd_dashboard)  # fmt: skip


def parse_bind(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` for IPv6) → host, port; ValueError with the reason."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"--bind {text!r}: expected HOST:PORT, e.g. {DEFAULT_BIND}")
    return host.strip("[]"), int(port)


def read_token(path: str) -> tuple[str, bool]:
    """The token in ``path``, or a new one written there (mode 0600); and whether it is new."""
    p = Path(path)
    if p.exists():
        token = p.read_text().strip()
        if len(token) < 16:
            raise ValueError(f"--token-file {path}: the token must be at least 16 characters")
        return token, False
    token = secrets.token_urlsafe(24)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    return token, True


def cmd_dashboard(args: argparse.Namespace) -> int:
    from foveate.daemon.dashboard.server import DashboardSettings, is_loopback_host, serve

    try:
        cfg = load(args.config) if args.config else load_default()
    except ConfigError as exc:
        print(f"foveate dashboard: config error: {exc}", file=sys.stderr)
        return EX_CONFIG
    try:
        host, port = parse_bind(args.bind)
        token, new = read_token(args.token_file) if args.token_file else (None, False)
    except (ValueError, OSError) as exc:
        print(f"foveate dashboard: {exc}", file=sys.stderr)
        return 2
    if token is None and not is_loopback_host(host):
        token, new = secrets.token_urlsafe(24), True
    settings = DashboardSettings(
        host=host,
        port=port,
        status_endpoint=args.status or cfg.status.endpoint,
        commands_endpoint=args.commands or cfg.commands.endpoint,
        preview_endpoint=args.preview or cfg.preview.endpoint,
        token=token,
        read_only=args.read_only,
    )

    def ready(dash: Any) -> None:
        url = dash.url()
        if token is not None:
            shown = token if new else "<the token in " + str(args.token_file) + ">"
            print(f"dashboard on {url}?token={shown}", flush=True)
        else:
            print(f"dashboard on {url}", flush=True)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await serve(settings, stop, ready)

    try:
        asyncio.run(main())
    except OSError as exc:
        print(f"foveate dashboard: cannot listen on {args.bind}: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # DashboardBindError
        print(f"foveate dashboard: {exc}", file=sys.stderr)
        return 2
    return 0
