"""Register ticks ↔ shaft angle, as the servo's encoder and its offset registers define it.

Present Position (float ticks, before rounding) of a shaft angle θ::

    ticks = centre + r·θ·(ticks_per_rev / span) − turn_offset + offset

with ``centre = ticks_per_rev / 2``, ``r = −1`` with Drive Mode bit 0 (reverse, Protocol
2.0) else ``+1``, ``offset`` the Homing Offset (2.0) or Multi Turn Offset (1.0) register,
and ``turn_offset`` the whole turns removed by a multi-turn reset.
"""

from __future__ import annotations

import logging
import math

from foveate.sim_backend.registers import RegisterFile

logger = logging.getLogger(__name__)

__all__ = ["RPM_TO_RAD_S", "Encoder"]

RPM_TO_RAD_S = 2.0 * math.pi / 60.0


class Encoder:
    """The tick scale of one servo; reads the direction and offset registers live."""

    def __init__(self, regs: RegisterFile) -> None:
        model = regs.model
        self._regs = regs
        self._protocol2 = model.protocol == 2
        self.ticks_per_rev = model.ticks_per_rev
        self.ticks_per_rad = model.ticks_per_rev / math.radians(model.position_span_deg)
        self.centre = model.ticks_per_rev / 2
        self.velocity_unit_rad_s = model.velocity_unit_rpm * RPM_TO_RAD_S
        self.turn_offset_ticks = 0
        self._drive_mode = regs.byte_reader("drive_mode", 0)

    def reverse(self) -> int:
        """−1 in reverse mode (Drive Mode bit 0, Protocol 2.0), else +1."""
        if self._protocol2 and self._drive_mode() & 0x01:
            return -1
        return 1

    def offset_ticks(self) -> int:
        """Homing Offset (2.0) or Multi Turn Offset (1.0)."""
        if self._protocol2:
            return self._regs.get_or("homing_offset", 0)
        return self._regs.get_or("multi_turn_offset", 0)

    def raw_ticks(self, angle_rad: float, reverse: int | None = None) -> float:
        """Register position (float, before rounding) of a physical angle (``reverse``:
        :meth:`reverse` if the caller has just read it)."""
        return (
            self.centre
            + (self.reverse() if reverse is None else reverse) * angle_rad * self.ticks_per_rad
            - self.turn_offset_ticks
            + self.offset_ticks()
        )

    def angle_of(self, reg_ticks: float) -> float:
        """Physical angle of a register position."""
        return (
            self.reverse()
            * (reg_ticks - self.offset_ticks() + self.turn_offset_ticks - self.centre)
            / self.ticks_per_rad
        )

    def angles_of(self, *reg_ticks: float) -> list[float]:
        """:meth:`angle_of` of several register positions (the registers read once)."""
        rev = self.reverse()
        off = self.offset_ticks()
        turn, centre, k = self.turn_offset_ticks, self.centre, self.ticks_per_rad
        return [rev * (r - off + turn - centre) / k for r in reg_ticks]

    def reset_turns(self, angle_rad: float) -> None:
        """Drop whole turns so that the position of ``angle_rad`` is within one turn (2.0)."""
        if not self._protocol2:
            self.turn_offset_ticks = 0
            return
        rev = self.ticks_per_rev
        base = self.centre + self.reverse() * angle_rad * self.ticks_per_rad
        self.turn_offset_ticks = math.floor(base / rev) * rev
