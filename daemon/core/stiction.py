"""Breaking the servos' static friction during pursuit.

A pursuit command reaches a position-controlled servo as a goal ``q + v·lead`` (the
driver's ``bus.pursuit_lead_s``). Against the gearbox's static friction the firmware's
P-only position loop does not move the shaft while its error is under a few encoder ticks,
so a small correction from rest is not followed at all: the axis sits where it stopped
(docs/controllers.md, "Friction on an axis at rest").

:class:`StictionCompensation` watches each axis: when it is at rest (its Present Velocity
below ``rest_rad_s``) short of the goal the previous pursuit command set it, by at least
``min_rad`` (half a tick: an axis that follows its goal never is) on two readings in a
row (the first one after a goal from rest may come before the servo started), and the new
correction still asks to move that way, the new goal is aimed ``max_rad`` past the
correction's, beyond what breaks the shaft free (on the emulated XM430-W350 about 3.4
ticks of error). It is a short kick: the firmware's setpoint runs toward that goal at the
command's speed (the Profile Velocity) only until the next command, a tick period later,
which is aimed at the correction again once the axis moves. An axis that moves, reached
its goal or is asked to turn back gets the controller's command unchanged; anything but
pursuit on a fresh frame (a saccade, a hold, coasting, a pause, a stop) or a failed write
forgets the goals (:meth:`reset`). The command still
goes through the head's clamps (joint limits, velocity limit).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from foveate.control.types import FloatArray

log = logging.getLogger(__name__)

__all__ = ["STUCK_READINGS", "StictionCompensation", "StictionSettings"]

#: Readings in a row at rest short of the goal before an axis counts as stuck: the first
#: reading after a goal from rest may come before any servo has started to move.
STUCK_READINGS = 2


@dataclass(frozen=True)
class StictionSettings:
    """The compensation's parameters (radians, seconds; ``max_rad = 0``: off)."""

    max_rad: float = 0.0  # how far past the correction's goal a stuck axis is aimed
    lead_s: float = 0.02  # the driver's pursuit lead: goal = q + v·lead
    rest_rad_s: float = 0.02  # below one XM Present Velocity unit (0.024 rad/s): at rest
    min_rad: float = 0.0008  # about half a 4096-tick encoder tick: nothing to correct below


class StictionCompensation:
    """Per-axis stiction compensation of pursuit velocity commands (module docstring)."""

    def __init__(self, n_axes: int, settings: StictionSettings) -> None:
        self.s = settings
        self._goal: list[float] | None = None  # the goal each axis was last sent to
        self.n_axes = n_axes
        self._stuck = [0] * n_axes  # consecutive readings at rest short of the goal
        self.boosts = 0  # commands changed (for benches and tests)

    @property
    def enabled(self) -> bool:
        return self.s.max_rad > 0.0 and self.s.lead_s > 0.0

    def reset(self) -> None:
        """Forget the goals (the next pursuit command is passed through unchanged)."""
        self._goal = None
        self._stuck = [0] * self.n_axes

    def adjust(self, q: FloatArray, q_dot: FloatArray, v: FloatArray) -> FloatArray:
        """The velocity command to send for the controller's ``v`` at the reading
        ``(q, q_dot)``: ``v`` itself, or on a stuck axis ``v`` plus the offset / lead."""
        prev = self._goal
        if prev is None or not self.enabled:
            return v
        s = self.s
        vs = v.tolist()
        out = list(vs)
        changed = False
        for i, (qi, wi, vi, gi) in enumerate(
            zip(q.tolist(), q_dot.tolist(), vs, prev, strict=True)
        ):
            shortfall = gi - qi
            if abs(wi) >= s.rest_rad_s or abs(shortfall) < s.min_rad:
                self._stuck[i] = 0  # moving (the firmware follows), or at its goal
                continue
            self._stuck[i] += 1
            if self._stuck[i] < STUCK_READINGS or not math.isfinite(vi):
                continue  # a servo that follows may not have started yet
            if abs(vi) * s.lead_s < s.min_rad:
                continue  # asked for less than half a tick
            if shortfall * vi <= 0.0:
                continue  # asked to turn back: the friction helps
            offset = self._offset_rad(i, shortfall)
            out[i] = vi + math.copysign(offset, vi) / s.lead_s
            changed = True
        if not changed:
            return v
        self.boosts += 1
        return np.array(out)

    def _offset_rad(self, axis: int, shortfall_rad: float) -> float:
        """How far past the correction a stuck axis's goal goes (``max_rad``)."""
        return self.s.max_rad

    def sent(self, q: FloatArray, v_sent: FloatArray) -> None:
        """Record the command as the head sent it (``v_sent`` after its clamps): the goal
        ``q + v·lead`` the next reading is compared with."""
        if not self.enabled:
            return
        lead = self.s.lead_s
        self._goal = [a + b * lead for a, b in zip(q.tolist(), v_sent.tolist(), strict=True)]
