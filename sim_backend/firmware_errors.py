"""How the emulated firmware refuses an instruction, in protocol-neutral terms.

:class:`ServoError` carries an :class:`~foveate.drivers.control_tables.ErrorNumber` (the
Protocol 2.0 error numbers, a hardware fact kept with the control tables); the bus sends
it as is on Protocol 2.0 or as the Protocol 1.0 error bit (:func:`protocol1_error_bit`).
"""

from __future__ import annotations

import logging

from foveate.control.errors import FoveateError
from foveate.drivers.control_tables import ErrorNumber, Protocol1ErrorBit

logger = logging.getLogger(__name__)

__all__ = ["ServoError", "UnsupportedFaultError", "protocol1_error_bit"]


class ServoError(FoveateError, ValueError):
    """An instruction the firmware refuses; ``kind`` says which error the status carries."""

    def __init__(self, kind: ErrorNumber, message: str) -> None:
        super().__init__(f"{kind.name}: {message}")
        self.kind = kind


class UnsupportedFaultError(FoveateError, ValueError):
    """A hardware fault that the servo's protocol cannot report."""


_P1_KIND_BITS = {
    ErrorNumber.RESULT_FAIL: Protocol1ErrorBit.INSTRUCTION,
    ErrorNumber.INSTRUCTION: Protocol1ErrorBit.INSTRUCTION,
    ErrorNumber.CRC: Protocol1ErrorBit.CHECKSUM,
    ErrorNumber.DATA_RANGE: Protocol1ErrorBit.RANGE,
    ErrorNumber.DATA_LENGTH: Protocol1ErrorBit.RANGE,
    ErrorNumber.DATA_LIMIT: Protocol1ErrorBit.ANGLE_LIMIT,
    ErrorNumber.ACCESS: Protocol1ErrorBit.RANGE,
}


def protocol1_error_bit(kind: ErrorNumber) -> int:
    """The Protocol 1.0 status error bit for a refused instruction of this kind."""
    return int(_P1_KIND_BITS[kind])
