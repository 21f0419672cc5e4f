"""How the emulated firmware refuses an instruction, in protocol-neutral terms.

:class:`ServoError` carries an :class:`ErrorKind`; the bus turns it into the Protocol 2.0
error number (the kind's value) or the Protocol 1.0 error bit (:func:`protocol1_error_bit`).
"""

from __future__ import annotations

import enum
import logging

from foveate.control.errors import FoveateError
from foveate.drivers.control_tables import Protocol1ErrorBit

logger = logging.getLogger(__name__)

__all__ = ["ErrorKind", "ServoError", "UnsupportedFaultError", "protocol1_error_bit"]


class ErrorKind(enum.Enum):
    """Protocol-neutral instruction errors; values are the Protocol 2.0 error numbers."""

    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


class ServoError(FoveateError, ValueError):
    """An instruction the firmware refuses; ``kind`` says which error the status carries."""

    def __init__(self, kind: ErrorKind, message: str) -> None:
        super().__init__(f"{kind.name}: {message}")
        self.kind = kind


class UnsupportedFaultError(FoveateError, ValueError):
    """A hardware fault that the servo's protocol cannot report."""


_P1_KIND_BITS = {
    ErrorKind.RESULT_FAIL: Protocol1ErrorBit.INSTRUCTION,
    ErrorKind.INSTRUCTION: Protocol1ErrorBit.INSTRUCTION,
    ErrorKind.CRC: Protocol1ErrorBit.CHECKSUM,
    ErrorKind.DATA_RANGE: Protocol1ErrorBit.RANGE,
    ErrorKind.DATA_LENGTH: Protocol1ErrorBit.RANGE,
    ErrorKind.DATA_LIMIT: Protocol1ErrorBit.ANGLE_LIMIT,
    ErrorKind.ACCESS: Protocol1ErrorBit.RANGE,
}


def protocol1_error_bit(kind: ErrorKind) -> int:
    """The Protocol 1.0 status error bit for a refused instruction of this kind."""
    return int(_P1_KIND_BITS[kind])
