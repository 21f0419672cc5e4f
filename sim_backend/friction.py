"""Gearbox friction: BAM's friction budget (Duclusaud et al., ICRA 2025, models M1–M6).

The friction is a *budget*: the largest torque it can oppose, at shaft speed ``ω`` with
motor torque ``τ_m`` and external (gravity/load) torque ``τ_e``::

    s      = exp(−|ω / ω_s|^α)                              (Stribeck factor, 1 at rest)
    τ_g    = |τ_e·k_le − τ_m·k_lm|                          (gearbox load, directional)
    τ_gs   = |τ_e·k_les − τ_m·k_lms|
    τ_f    = τ_c + s·τ_s + τ_g + s·τ_gs + s·q                (Coulomb-like budget)
    q      = k_q,e·τ_e² if |τ_e| < |τ_m| else k_q,m·τ_m²    (only when τ_e, τ_m oppose)
    budget = τ_f + b·|ω|                                    (b: viscous)

and the friction torque applied is the torque that would stop the shaft within one step,
clipped to the budget (:func:`friction_torque_nm`), so a shaft at rest stays at rest while
the net torque is inside the budget. With the load and Stribeck terms at zero this is
plain Coulomb + viscous friction (BAM's M1).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

logger = logging.getLogger(__name__)

__all__ = ["Friction", "friction_torque_nm"]


@dataclass(frozen=True)
class Friction:
    """BAM M6 friction parameters (names as in ``bam/params/*/m6.json``; SI units)."""

    friction_base: float = 0.0
    friction_viscous: float = 0.0
    friction_stribeck: float = 0.0
    load_friction_motor: float = 0.0
    load_friction_external: float = 0.0
    load_friction_motor_stribeck: float = 0.0
    load_friction_external_stribeck: float = 0.0
    load_friction_motor_quad: float = 0.0
    load_friction_external_quad: float = 0.0
    dtheta_stribeck: float = 1.0
    alpha: float = 1.0

    def scaled(self, torque_factor: float) -> Friction:
        """The same friction for a motor ``torque_factor`` times as strong (torque terms scaled)."""
        k = torque_factor
        return Friction(
            friction_base=self.friction_base * k,
            friction_viscous=self.friction_viscous * k,
            friction_stribeck=self.friction_stribeck * k,
            load_friction_motor=self.load_friction_motor,
            load_friction_external=self.load_friction_external,
            load_friction_motor_stribeck=self.load_friction_motor_stribeck,
            load_friction_external_stribeck=self.load_friction_external_stribeck,
            load_friction_motor_quad=self.load_friction_motor_quad / k,
            load_friction_external_quad=self.load_friction_external_quad / k,
            dtheta_stribeck=self.dtheta_stribeck,
            alpha=self.alpha,
        )

    def budget_nm(self, motor_nm: float, external_nm: float, velocity_rad_s: float) -> float:
        """The largest torque the friction can oppose (see the module docstring)."""
        w = abs(velocity_rad_s)
        s = math.exp(-((w / self.dtheta_stribeck) ** self.alpha))
        tau_g = abs(external_nm * self.load_friction_external - motor_nm * self.load_friction_motor)
        tau_gs = abs(
            external_nm * self.load_friction_external_stribeck
            - motor_nm * self.load_friction_motor_stribeck
        )
        budget = self.friction_base + tau_g + s * (self.friction_stribeck + tau_gs)
        if (external_nm > 0.0) != (motor_nm > 0.0) and external_nm != 0.0 and motor_nm != 0.0:
            if abs(external_nm) < abs(motor_nm):
                budget += s * self.load_friction_external_quad * external_nm * external_nm
            elif abs(external_nm) > abs(motor_nm):
                budget += s * self.load_friction_motor_quad * motor_nm * motor_nm
        return budget + self.friction_viscous * w


def friction_torque_nm(stop_nm: float, budget_nm: float) -> float:
    """−sign(τ_stop)·min(|τ_stop|, budget): oppose the torque that would stop the shaft."""
    if stop_nm > budget_nm:
        return -budget_nm
    if stop_nm < -budget_nm:
        return budget_nm
    return -stop_nm
