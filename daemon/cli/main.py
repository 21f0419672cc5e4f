"""The ``foveate`` command line.

Each subcommand lives in its own module, which provides ``add_parser(subparsers)``
registering an ``argparse`` parser whose ``func`` default runs the command and
returns the process exit status. Modules are imported lazily so that ``foveate
--help`` stays fast and a broken optional dependency only affects its command.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

#: (subcommand, module providing ``add_parser``)
SUBCOMMANDS: tuple[tuple[str, str], ...] = (
    ("run", "foveate.daemon.cli.run"),
    ("sim", "foveate.daemon.cli.sim"),
    ("cmd", "foveate.daemon.cli.cmd"),
    ("bench", "foveate.daemon.cli.bench"),
    ("keys", "foveate.daemon.cli.keys"),
    ("monitor", "foveate.daemon.cli.monitor"),
    ("dashboard", "foveate.daemon.cli.dashboard"),
    ("scan", "foveate.daemon.cli.scan"),
    ("figures", "foveate.daemon.cli.figures"),
    ("replay", "foveate.daemon.cli.replay"),
    ("report", "foveate.daemon.cli.report"),
    ("calibrate", "foveate.daemon.cli.calibrate"),
    ("sim-bus", "foveate.sim_backend.bus_cli"),
)


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog="foveate",
        description="Tracking daemon for servo pan-tilt heads (Barreto & Araujo's exact laws).",
    )
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (repeatable)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in SUBCOMMANDS:
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:  # pragma: no cover - only on a broken install
            logging.getLogger(__name__).debug("subcommand %s unavailable: %s", name, exc)
            continue
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``foveate`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(
        level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    status: int = args.func(args)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
