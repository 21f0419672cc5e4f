"""The firmware's protections: latched hardware errors, overload detection, bus watchdog.

Each is a small state machine that knows nothing of registers or physics; the servo feeds
it times and readings and acts on what it reports.
"""

from __future__ import annotations

import logging

from foveate.drivers.control_tables import PROTOCOL1_FAULT_BITS, HardwareFault

logger = logging.getLogger(__name__)

__all__ = [
    "OVERLOAD_DETECT_S",
    "WATCHDOG_UNIT_S",
    "BusWatchdog",
    "ErrorLatch",
    "OverloadDetector",
]

#: Time a load above the stall torque must persist before Overload latches.
OVERLOAD_DETECT_S = 1.0
#: Unit of the Bus Watchdog register.
WATCHDOG_UNIT_S = 0.020


class ErrorLatch:
    """Latched hardware errors (Hardware Error Status layout); only a reboot clears them."""

    def __init__(self) -> None:
        self.bits = 0

    def latch(self, fault: HardwareFault) -> None:
        """Set the fault's bit."""
        self.bits |= fault.value

    def has(self, fault: HardwareFault) -> bool:
        """Whether ``fault`` is latched."""
        return bool(self.bits & fault.value)

    def clear(self) -> None:
        """Clear every bit (REBOOT, FACTORY_RESET)."""
        self.bits = 0

    def shutdown_latched(self, shutdown_mask: int) -> bool:
        """Whether a latched error is one the Shutdown register turns the torque off for."""
        return (self.bits & shutdown_mask) != 0

    def protocol1_bits(self) -> int:
        """The latched errors as Protocol 1.0 status error bits."""
        out = 0
        for fault, bit in PROTOCOL1_FAULT_BITS.items():
            if self.bits & fault.value:
                out |= bit
        return out


class OverloadDetector:
    """Overload latches when the load exceeds the stall torque for :data:`OVERLOAD_DETECT_S`."""

    def __init__(self) -> None:
        self.since_s: float | None = None

    def update(self, t_s: float, overloaded: bool) -> None:
        """Record whether the load is above the stall torque (with torque on) at ``t_s``."""
        if not overloaded:
            self.since_s = None
        elif self.since_s is None:
            self.since_s = t_s

    def due_s(self) -> float | None:
        """When Overload latches if nothing changes, or ``None``."""
        return None if self.since_s is None else self.since_s + OVERLOAD_DETECT_S

    def reset(self) -> None:
        """Forget the overload (reboot)."""
        self.since_s = None


class BusWatchdog:
    """Protocol 2.0 Bus Watchdog: expires ``value`` × 20 ms after the last packet.

    Active only with torque on and a register value ≥ 1; once expired it stays in error
    until :meth:`clear` (a write of 0 to Bus Watchdog) or a reboot.
    """

    def __init__(self, now_s: float) -> None:
        self.last_s = now_s
        self.error = False

    def restart(self, t_s: float) -> None:
        """A packet (or a write to Bus Watchdog / Torque Enable) arrived at ``t_s``."""
        self.last_s = t_s

    def expiry_s(self, value: int, torque_on: bool) -> float | None:
        """When the watchdog expires with register ``value``, or ``None`` if inactive."""
        if self.error or value < 1 or not torque_on:
            return None
        return self.last_s + value * WATCHDOG_UNIT_S

    def expire(self) -> None:
        """Enter the watchdog error."""
        self.error = True

    def clear(self) -> None:
        """Leave the watchdog error."""
        self.error = False
