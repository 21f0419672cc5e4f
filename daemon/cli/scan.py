"""``foveate scan``: find the Dynamixel servos on a bus, across protocols and baud rates.

The command line of :mod:`foveate.drivers.dynamixel_scan`, which holds the scan (what is
pinged and read, how long it takes, how a servo seen at several rates is reported): argument
parsing, the table or JSON output and the exit status.

Exit status: 0 if servos were found, 1 if none, 69 if the port cannot be opened, 2 for
bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from foveate.drivers.dynamixel_port import PortError
from foveate.drivers.dynamixel_scan import (
    DEFAULT_BAUDS,
    DEFAULT_PROTOCOLS,
    MAX_ID,
    ServoInfo,
    scan,
)

__all__ = [
    "EX_NOT_FOUND",
    "EX_UNAVAILABLE",
    "add_parser",
    "cmd_scan",
    "format_table",
    "parse_bauds",
    "parse_ids",
]

EX_UNAVAILABLE = 69
EX_NOT_FOUND = 1


# --------------------------------------------------------------------------- parsing


def parse_ids(text: str) -> list[int]:
    """``"0-252"``, ``"1,2,10-12"`` → sorted unique IDs; ``ValueError`` naming the bad part."""
    ids: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo_text, sep, hi_text = part.partition("-")
        try:
            lo = int(lo_text)
            hi = int(hi_text) if sep else lo
        except ValueError:
            raise ValueError(f"bad servo id range {part!r} (expected N or N-M)") from None
        if not 0 <= lo <= hi <= MAX_ID:
            raise ValueError(f"servo id range {part!r} is not within 0-{MAX_ID}")
        ids.update(range(lo, hi + 1))
    if not ids:
        raise ValueError(f"no servo ids in {text!r}")
    return sorted(ids)


def parse_bauds(text: str) -> list[int]:
    """``"57600,1000000"`` → baud rates in the order given (duplicates dropped)."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            baud = int(part)
        except ValueError:
            raise ValueError(f"bad baud rate {part!r}") from None
        if baud <= 0:
            raise ValueError(f"baud rate must be positive, got {part!r}")
        if baud not in out:
            out.append(baud)
    if not out:
        raise ValueError(f"no baud rates in {text!r}")
    return out


def format_table(servos: Sequence[ServoInfo]) -> str:
    """The servos as an aligned text table (header line first)."""
    header = ("PROTOCOL", "BAUD", "ID", "MODEL", "NUMBER", "FIRMWARE", "MODE", "ERRORS")
    rows = [header]
    for s in servos:
        rows.append(
            (
                f"{s.protocol}.0",
                str(s.baud),
                str(s.id),
                s.model,
                str(s.model_number),
                "?" if s.firmware is None else str(s.firmware),
                s.mode or "?",
                ", ".join(s.errors) if s.errors else ("?" if s.hardware_error is None else "-"),
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    return "\n".join(
        "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
        for row in rows
    )


# --------------------------------------------------------------------------- CLI


def _ids_arg(text: str) -> list[int]:
    try:
        return parse_ids(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _bauds_arg(text: str) -> list[int]:
    try:
        return parse_bauds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_parser(subparsers: Any) -> None:
    """Register ``scan`` on the ``foveate`` subcommand parsers."""
    p = subparsers.add_parser(
        "scan",
        help="find the Dynamixel servos on a bus",
        description="Ping every ID across protocols and baud rates and list the servos found.",
    )
    p.add_argument("port", metavar="PORT", help="serial device or pyserial URL")
    p.add_argument(
        "--protocol",
        choices=("1", "2", "both"),
        default="both",
        help="protocol to scan (default both: 2.0 then 1.0)",
    )
    p.add_argument(
        "--baud",
        type=_bauds_arg,
        default=list(DEFAULT_BAUDS),
        metavar="LIST",
        help="comma-separated baud rates (default " + ",".join(map(str, DEFAULT_BAUDS)) + ")",
    )
    p.add_argument(
        "--ids",
        type=_ids_arg,
        default=list(range(MAX_ID + 1)),
        metavar="RANGES",
        help=f"ids to ping, e.g. 1-20,100 (default 0-{MAX_ID})",
    )
    p.add_argument(
        "--latency-ms",
        type=float,
        metavar="MS",
        help="USB latency allowance per packet (default: FTDI latency timer, else 1)",
    )
    p.add_argument("--json", action="store_true", help="write the result as JSON")
    p.set_defaults(func=cmd_scan)


def cmd_scan(args: argparse.Namespace) -> int:
    """Run ``foveate scan`` with parsed arguments."""
    protocols = DEFAULT_PROTOCOLS if args.protocol == "both" else (int(args.protocol),)

    def progress(protocol: int, baud: int) -> None:
        sys.stderr.write(f"\rscanning protocol {protocol}.0 at {baud} bps\x1b[K")
        sys.stderr.flush()

    show = sys.stderr.isatty()
    try:
        servos = scan(
            args.port,
            protocols=protocols,
            bauds=args.baud,
            ids=args.ids,
            latency_ms=args.latency_ms,
            progress=progress if show else None,
        )
    except PortError as exc:
        sys.stderr.write(("\r\x1b[K" if show else "") + f"foveate scan: {exc}\n")
        return EX_UNAVAILABLE
    if show:
        sys.stderr.write("\r\x1b[K")
    if args.json:
        doc = {
            "port": args.port,
            "protocols": list(protocols),
            "bauds": list(args.baud),
            "servos": [s.to_dict() for s in servos],
        }
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    elif servos:
        sys.stdout.write(format_table(servos) + "\n")
    if not servos:
        rates = ",".join(map(str, args.baud))
        sys.stderr.write(
            f"foveate scan: no servos found on {args.port} "
            f"(protocol {args.protocol}, {rates} bps)\n"
        )
        return EX_NOT_FOUND
    return 0
