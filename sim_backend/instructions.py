"""The Dynamixel instruction set: one definition of every instruction code.

Both protocols use the same codes where an instruction exists in both (Protocol 1.0
calls 0x06 RESET, Protocol 2.0 FACTORY_RESET). :data:`PROTOCOL1` and :data:`PROTOCOL2`
list which instructions each protocol has.
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Mapping
from types import MappingProxyType

logger = logging.getLogger(__name__)

__all__ = ["PROTOCOL1", "PROTOCOL2", "READ_CLASS", "Opcode", "instruction_names"]


class Opcode(enum.IntEnum):
    """Instruction codes (the INST byte of an instruction packet)."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    CONTROL_TABLE_BACKUP = 0x20
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93
    FAST_BULK_READ = 0x9A


#: The instructions of Protocol 1.0 (0x06 is called RESET there).
PROTOCOL1: tuple[Opcode, ...] = (
    Opcode.PING,
    Opcode.READ,
    Opcode.WRITE,
    Opcode.REG_WRITE,
    Opcode.ACTION,
    Opcode.FACTORY_RESET,
    Opcode.SYNC_WRITE,
    Opcode.BULK_READ,
)
#: The instructions (and the status code 0x55) of Protocol 2.0.
PROTOCOL2: tuple[Opcode, ...] = tuple(Opcode)
#: Instructions that read: answered at Status Return Level 1 and above.
READ_CLASS: frozenset[int] = frozenset(
    {Opcode.READ, Opcode.SYNC_READ, Opcode.FAST_SYNC_READ, Opcode.BULK_READ, Opcode.FAST_BULK_READ}
)


def instruction_names(opcodes: tuple[Opcode, ...], protocol: int) -> Mapping[int, str]:
    """Instruction code -> name as the protocol's e-manual page spells it (for logs)."""
    names = {int(op): op.name for op in opcodes}
    if protocol == 1:
        names[Opcode.FACTORY_RESET] = "RESET"
    return MappingProxyType(names)
