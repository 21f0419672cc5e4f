"""Logging set-up: a terminal format, or a journald-friendly one under systemd.

On a terminal (or a file) each record is ``time level name: message``. When stderr is
connected to the journal (systemd sets ``JOURNAL_STREAM=device:inode`` to the stream it
gave the service; it must match stderr, or stderr was redirected since), records carry no
timestamp (the journal adds its own) and start with the ``<N>`` syslog priority prefix that
journald parses, so ``journalctl -p warning -u foveate`` filters by level: ``<2>`` critical,
``<3>`` error, ``<4>`` warning, ``<6>`` info, ``<7>`` debug. Every line of a multi-line
record (a traceback) gets the prefix, so it is not split across priorities.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Mapping
from typing import TextIO

TERMINAL_FORMAT = "%(asctime)s.%(msecs)03d %(levelname)s %(name)s: %(message)s"
TERMINAL_DATEFMT = "%Y-%m-%d %H:%M:%S"


def syslog_priority(levelno: int) -> int:
    """The syslog priority of a logging level (levels between named ones round down)."""
    if levelno >= logging.CRITICAL:
        return 2
    if levelno >= logging.ERROR:
        return 3
    if levelno >= logging.WARNING:
        return 4
    if levelno >= logging.INFO:
        return 6
    return 7


class JournalFormatter(logging.Formatter):
    """``<N>name: message``, the prefix repeated on every line of the record."""

    def __init__(self) -> None:
        super().__init__("%(name)s: %(message)s")

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        prefix = f"<{syslog_priority(record.levelno)}>"
        return "\n".join(prefix + line for line in text.splitlines() or [""])


def under_journald(stream: TextIO | None = None, env: Mapping[str, str] | None = None) -> bool:
    """True when ``stream`` (default stderr) is the journal stream systemd connected."""
    environ = os.environ if env is None else env
    value = environ.get("JOURNAL_STREAM", "")
    dev, sep, ino = value.partition(":")
    if not sep:
        return False
    s = sys.stderr if stream is None else stream
    try:
        st = os.fstat(s.fileno())
        return (st.st_dev, st.st_ino) == (int(dev), int(ino))
    except (OSError, ValueError, AttributeError):
        return False


def level_for(verbosity: int, journald: bool = False) -> int:
    """Logging level for ``-v`` counts: WARNING, INFO, DEBUG (INFO at 0 under journald,
    where the journal filters by priority and start-up messages belong in it)."""
    base = logging.INFO if journald else logging.WARNING
    return max(logging.DEBUG, base - 10 * max(0, verbosity))


def setup_logging(
    verbosity: int = 0,
    *,
    stream: TextIO | None = None,
    journald: bool | None = None,
) -> bool:
    """Configure the root logger to write to ``stream`` (default stderr).

    Replaces any handlers already installed on the root logger. ``journald`` forces the
    format (default: detected with :func:`under_journald`). Returns whether the journald
    format is used.
    """
    out = sys.stderr if stream is None else stream
    use_journal = under_journald(out) if journald is None else journald
    handler = logging.StreamHandler(out)
    if use_journal:
        handler.setFormatter(JournalFormatter())
    else:
        handler.setFormatter(logging.Formatter(TERMINAL_FORMAT, TERMINAL_DATEFMT))
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level_for(verbosity, use_journal))
    return use_journal
