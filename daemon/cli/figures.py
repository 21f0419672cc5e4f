"""``foveate figures``: recompute the paper's Figs. 11-14 (CSV, and PNG with matplotlib)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from foveate.daemon.bench.figures import write_figures

logger = logging.getLogger(__name__)


def _run(args: argparse.Namespace) -> int:
    """Entry of ``foveate figures``: write the files, print one line per file."""
    out_dir = Path(args.out)
    try:
        written = write_figures(out_dir)
    except OSError as exc:
        logger.error("cannot write figures to %s: %s", out_dir, exc)
        return 1
    for path, rows in written:
        line = f"{path}" if rows is None else f"{path}: {rows} rows"
        print(line)
    return 0


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register the ``figures`` subcommand."""
    parser = subparsers.add_parser(
        "figures",
        help="recompute the paper's Figs. 11-14 (CSV, and PNG with the 'plots' extra)",
        description=__doc__,
    )
    parser.add_argument(
        "--out", default="figures", metavar="DIR", help="output folder (default: figures)"
    )
    parser.set_defaults(func=_run)
