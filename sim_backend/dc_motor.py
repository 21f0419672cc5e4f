"""The servo's DC motor and gearbox, seen at the output shaft.

A brushed DC motor driven by an H-bridge at duty cycle ``d`` of the supply voltage ``V``
(Present PWM / 885), with torque constant ``k_t`` (also the back-EMF constant), winding
resistance ``R`` and the rotor/armature inertia reflected through the gearbox,
all at the output shaft (gear ratio and efficiency folded in, as BAM identifies them)::

    I = (d·V − k_t·ω) / R          (winding current; inductance neglected)
    τ = k_t · I                    (motor torque at the output)

Stall torque at ``V`` is ``k_t·V/R``, no-load speed ``V/k_t``; a datasheet's stall torque
and no-load speed at one voltage give both constants (:meth:`DcMotor.from_datasheet`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

logger = logging.getLogger(__name__)

__all__ = ["DcMotor"]


@dataclass(frozen=True)
class DcMotor:
    """Torque constant [N·m/A], winding resistance [Ω], armature inertia [kg·m²] at the output."""

    kt_nm_a: float
    resistance_ohm: float
    armature_kgm2: float

    @classmethod
    def from_datasheet(
        cls, stall_torque_nm: float, no_load_speed_rad_s: float, volts: float, armature_kgm2: float
    ) -> DcMotor:
        """``k_t = V/ω₀`` (no-load speed), ``R = k_t·V/τ_stall`` (stall torque)."""
        kt = volts / no_load_speed_rad_s
        return cls(kt, kt * volts / stall_torque_nm, armature_kgm2)

    def current_a(self, duty: float, volts: float, velocity_rad_s: float) -> float:
        """I = (d·V − k_t·ω) / R."""
        return (duty * volts - self.kt_nm_a * velocity_rad_s) / self.resistance_ohm

    def torque_nm(self, duty: float, volts: float, velocity_rad_s: float) -> float:
        """τ = k_t·(d·V − k_t·ω) / R."""
        return self.kt_nm_a * self.current_a(duty, volts, velocity_rad_s)

    def stall_torque_nm(self, volts: float) -> float:
        """τ_stall = k_t·V/R: the most the motor holds at rest at full duty."""
        return self.kt_nm_a * volts / self.resistance_ohm

    def duty_for_current(self, current_a: float, volts: float, velocity_rad_s: float) -> float:
        """The duty of an ideal current loop driving ``current_a``: d = (I·R + k_t·ω)/V."""
        if volts <= 0.0:
            return 0.0
        return (current_a * self.resistance_ohm + self.kt_nm_a * velocity_rad_s) / volts
