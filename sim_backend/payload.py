"""What the servo carries: an inertia about its axis and a point mass on a light arm.

The arm swings in a vertical plane; at shaft angle ``θ`` (0 = the centre position) the
mass hangs at angle ``θ + φ₀`` from straight down, so gravity gives the shaft::

    τ_g = −m·g·l·sin(θ + φ₀)          (BAM's pendulum bench: φ₀ = 0, hanging at 2048)
    J   = J_axis + m·l²

A payload whose centre of mass is on the axis (``arm_m = 0``) has no gravity torque.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from foveate.control.errors import FoveateError

logger = logging.getLogger(__name__)

__all__ = ["GRAVITY_M_S2", "Payload", "PayloadError"]

GRAVITY_M_S2 = 9.80665


class PayloadError(FoveateError, ValueError):
    """A payload that is not physical (negative mass, arm or inertia; mass on a zero arm)."""


@dataclass(frozen=True)
class Payload:
    """Point mass ``mass_kg`` at ``arm_m`` from the axis, extra inertia, phase ``phase_rad``."""

    mass_kg: float = 0.0
    arm_m: float = 0.0
    inertia_kgm2: float = 0.0
    phase_rad: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mass_kg", "arm_m", "inertia_kgm2", "phase_rad"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise PayloadError(f"payload {name} must be finite, got {value!r}")
        for name in ("mass_kg", "arm_m", "inertia_kgm2"):
            value = getattr(self, name)
            if value < 0.0:
                raise PayloadError(f"payload {name} must be >= 0, got {value!r}")

    @classmethod
    def pendulum(cls, mass_kg: float, arm_m: float) -> Payload:
        """A point mass on a light arm hanging straight down at the centre (``arm_m > 0``)."""
        if mass_kg > 0.0 and arm_m <= 0.0:
            raise PayloadError(
                f"payload arm must be > 0 m for a mass of {mass_kg} kg, got {arm_m!r}"
            )
        return cls(mass_kg=mass_kg, arm_m=arm_m)

    def total_inertia_kgm2(self) -> float:
        """J = J_axis + m·l²."""
        return self.inertia_kgm2 + self.mass_kg * self.arm_m * self.arm_m

    def gravity_torque_nm(self, angle_rad: float) -> float:
        """τ_g = −m·g·l·sin(θ + φ₀)."""
        return -self.mass_kg * GRAVITY_M_S2 * self.arm_m * math.sin(angle_rad + self.phase_rad)
