"""``foveate report PATH.mcap --out DIR``: plots and a Markdown summary of a recording.

The work is :mod:`foveate.daemon.bench.run_report` (matplotlib, the ``plots`` extra).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

EX_DATAERR = 65


def add_parser(sub: Any) -> None:
    p = sub.add_parser("report", help="PNG plots and a Markdown summary of a recording")
    p.add_argument("file", metavar="PATH.mcap")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from foveate.daemon.bench.run_report import write_run_report
    from foveate.daemon.io.recording import RecordingError, read

    try:
        rec = read(args.file)
    except RecordingError as exc:
        print(f"foveate report: {exc}", file=sys.stderr)
        return EX_DATAERR
    try:
        md = write_run_report(rec, Path(args.out))
    except ImportError as exc:
        print(f"foveate report: needs matplotlib (pip install foveate[plots]): {exc}")
        return 1
    except OSError as exc:
        print(f"foveate report: {args.out}: {exc}", file=sys.stderr)
        return 73
    print(md)
    return 0
