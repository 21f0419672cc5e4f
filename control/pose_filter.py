"""A head pose finer than the encoders' quantum: positions fused with the servos' velocities.

An encoder reading is the shaft angle rounded to a tick (4096 per turn: 1.53 mrad, 0.6 px
at f = 400 px). The loop combines each frame's image point with the pose at its exposure
time, so the rounding error enters every world-angle measurement, and the estimator's rate
(a difference of successive measurements) amplifies it: at 60 fps a 0.15 px rms pose error
is ~13 px/s of rate noise in the feedforward.

Each reading also has the servo's Present Velocity, whose quantum (0.229 rpm,
0.024 rad/s) integrated over a 5 ms loop period is a displacement of ~0.1 mrad, a
fifteenth of a tick. :class:`QuantizedPoseFilter` integrates the velocities (trapezoidal
rule) and pulls the result toward the encoder readings with a gain ``g`` per reading:

    x̂ₖ = x̂ₖ₋₁ + ½ (vₖ₋₁ + vₖ) Δt             (prediction from the velocities)
    x̂ₖ ← x̂ₖ + g (zₖ − x̂ₖ)                     (the quantised position reading zₖ)

This is the steady-state Kalman filter of the model "position = previous position + the
integrated velocity + a random walk of variance ``σ_w²`` per reading; reading = position +
rounding error of variance ``Δ²/12``": its gain is the positive root of
``g² / (1 − g) = σ_w² / (Δ²/12)`` (:func:`steady_state_gain`). ``g = 1`` hands the
readings through unchanged. While the head moves the rounding error is close to white (the
shaft crosses a tick every few readings), and the filter averages it over ~``2/g − 1``
readings; at rest it is constant and nothing is gained, nor lost.

A reading further than ``reset_rad`` from the estimate (a gap, a reconnect, a velocity
reading that does not fit) or after a gap longer than ``max_gap_s`` restarts the filter at
the reading: the estimate never strays more than that from the encoders.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.pose_history import PoseHistory

_F64 = np.dtype(np.float64)

#: One tick of a 4096-tick encoder, rad.
TICK_RAD = 2.0 * math.pi / 4096.0


def steady_state_gain(walk_sigma_rad: float, quantum_rad: float = TICK_RAD) -> float:
    """The steady-state Kalman gain of a random walk (``walk_sigma_rad`` per step) read
    through a rounding of ``quantum_rad``: the positive root of ``g²/(1−g) = λ``,
    ``λ = walk_sigma² / (quantum²/12)``."""
    if not (math.isfinite(walk_sigma_rad) and walk_sigma_rad >= 0):
        raise ValueError(f"walk_sigma_rad must be a non-negative number, got {walk_sigma_rad!r}")
    if not (math.isfinite(quantum_rad) and quantum_rad > 0):
        raise ValueError(f"quantum_rad must be a positive number, got {quantum_rad!r}")
    lam = walk_sigma_rad**2 / (quantum_rad**2 / 12.0)
    return 0.5 * (-lam + math.sqrt(lam * lam + 4.0 * lam))


class QuantizedPoseFilter:
    """Per axis, encoder positions fused with the servos' velocities (module docstring).

    ``gain`` in (0, 1]: the weight of each position reading (1: the readings as they are).
    """

    def __init__(
        self, gain: float, reset_rad: float = 4.0 * TICK_RAD, max_gap_s: float = 0.05
    ) -> None:
        if not (math.isfinite(gain) and 0.0 < gain <= 1.0):
            raise ValueError(f"gain must be in (0, 1], got {gain!r}")
        if not (math.isfinite(reset_rad) and reset_rad > 0):
            raise ValueError(f"reset_rad must be a positive number, got {reset_rad!r}")
        if not (math.isfinite(max_gap_s) and max_gap_s > 0):
            raise ValueError(f"max_gap_s must be a positive number, got {max_gap_s!r}")
        self.gain = float(gain)
        self.reset_rad = float(reset_rad)
        self.max_gap_s = float(max_gap_s)
        self._t: float | None = None
        self._x: list[float] = []
        self._v: list[float] = []
        self.resets = 0

    def reset(self) -> None:
        """Forget the estimate: the next reading is taken as it is."""
        self._t = None

    def update(
        self, t_s: float, positions_rad: Sequence[float], velocities_rad_s: Sequence[float]
    ) -> list[float]:
        """Fuse one reading taken at ``t_s``; the filtered positions (rad)."""
        z = positions_rad if isinstance(positions_rad, list) else [float(p) for p in positions_rad]
        v = velocities_rad_s if isinstance(velocities_rad_s, list) else list(velocities_rad_s)
        t_prev = self._t
        dt = 0.0 if t_prev is None else t_s - t_prev
        if (
            t_prev is None
            or len(z) != len(self._x)
            or not 0.0 < dt <= self.max_gap_s
            or not all(map(math.isfinite, z))
            or not all(map(math.isfinite, v))
        ):
            if t_prev is not None:
                self.resets += 1
            return self._restart(t_s, z, v)
        g, reset_rad = self.gain, self.reset_rad
        h = 1.0 - g
        x = []
        for xi, vp, vi, zi in zip(self._x, self._v, v, z, strict=True):
            pred = xi + 0.5 * (vp + vi) * dt
            if abs(zi - pred) > reset_rad:
                self.resets += 1
                return self._restart(t_s, z, v)
            x.append(g * zi + h * pred)  # g = 1: exactly the reading
        self._t, self._x, self._v = float(t_s), x, list(v)
        return list(x)

    def resume(
        self, t_s: float, positions_rad: Sequence[float], velocities_rad_s: Sequence[float]
    ) -> None:
        """Continue from a known estimate (a restored state) instead of the next reading."""
        self._restart(t_s, [float(p) for p in positions_rad], [float(w) for w in velocities_rad_s])

    def _restart(self, t_s: float, z: list[float], v: list[float]) -> list[float]:
        self._t, self._x, self._v = float(t_s), list(z), list(v)
        return list(z)


class FilteredPoseHistory(PoseHistory):
    """A :class:`PoseHistory` that keeps the :class:`QuantizedPoseFilter`'s positions
    instead of the raw encoder readings (the velocities are kept as read)."""

    def __init__(
        self, pose_filter: QuantizedPoseFilter, horizon_s: float = 1.0, **kwargs: float
    ) -> None:
        super().__init__(horizon_s, **kwargs)
        self.pose_filter = pose_filter

    def add(
        self, t_s: float, positions_rad: ArrayLike, velocities_rad_s: ArrayLike | None = None
    ) -> None:
        """Record the filtered pose at ``t_s`` (see :meth:`PoseHistory.add`; without
        velocities the reading is kept as it is)."""
        ts = self._t
        if velocities_rad_s is None or (ts and t_s <= ts[-1]):
            super().add(t_s, positions_rad, velocities_rad_s)
            return
        q, v = _flat(positions_rad), _flat(velocities_rad_s)
        # The filtered positions and the velocities as read, each in an array of its own
        # (what PoseHistory.add would make of the two lists; a float64 row of velocities is
        # copied as it is, the same values at a third of the cost).
        w = velocities_rad_s
        rates = w.copy() if type(w) is np.ndarray and w.ndim == 1 and w.dtype is _F64 else None
        self._append(
            t_s,
            np.array(self.pose_filter.update(t_s, q, v)),
            np.array(v) if rates is None else rates,
        )

    def restore(self, t_s: float, positions_rad: ArrayLike, velocities_rad_s: ArrayLike) -> None:
        """Put back a sample that :meth:`samples` handed out (already filtered): kept as
        it is, and the filter continues from it, as it did when the sample was made."""
        q, v = _flat(positions_rad), _flat(velocities_rad_s)
        newest = self.newest_s
        super().add(t_s, q, v)
        if newest is None or t_s > newest:
            self.pose_filter.resume(t_s, q, v)


def _flat(values: ArrayLike) -> list[float]:
    if isinstance(values, np.ndarray) and values.ndim == 1:
        return values.tolist()
    return [float(v) for v in np.asarray(values, dtype=float).ravel().tolist()]
