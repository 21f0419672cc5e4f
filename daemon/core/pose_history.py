"""A short history of head states, to know the pose at a frame's exposure time.

The image point of a frame must be combined with the head pose *when the frame was
exposed*, not with the latest encoder reading: at 1 rad/s a 20 ms frame latency is a
20 mrad (≈ 4.5 px at f = 225 px) error otherwise.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from foveate.control.types import FloatArray
from foveate.drivers.interfaces import HeadState


class PoseHistory:
    """Ring buffer of fresh head states with interpolation in time."""

    def __init__(self, horizon_s: float = 1.0, max_extrapolation_s: float = 0.05) -> None:
        self.horizon_s = horizon_s
        self.max_extrapolation_s = max_extrapolation_s
        self._t: deque[float] = deque()
        self._q: deque[FloatArray] = deque()
        self._v: deque[FloatArray] = deque()

    def __len__(self) -> int:
        return len(self._t)

    def add(self, state: HeadState) -> None:
        """Record a state (stale or out-of-order states are ignored)."""
        if not state.fresh or (self._t and state.t_s <= self._t[-1]):
            return
        self._t.append(state.t_s)
        self._q.append(np.asarray(state.positions_rad, dtype=float))
        self._v.append(np.asarray(state.velocities_rad_s, dtype=float))
        while self._t and self._t[0] < state.t_s - self.horizon_s:
            self._t.popleft()
            self._q.popleft()
            self._v.popleft()

    def at(self, t_s: float) -> tuple[FloatArray, FloatArray] | None:
        """Pose and velocity at ``t_s``; None if ``t_s`` is outside what is known.

        Linear interpolation between the bracketing samples; a short extrapolation with
        the last velocity beyond the newest sample (at most ``max_extrapolation_s``).
        """
        if not self._t:
            return None
        ts = self._t
        if t_s >= ts[-1]:
            dt = t_s - ts[-1]
            if dt > self.max_extrapolation_s:
                return None
            return self._q[-1] + self._v[-1] * dt, self._v[-1].copy()
        if t_s < ts[0]:
            return None
        # Binary search on the deque (random access is O(n) only near the middle: fine
        # for a ~200-entry buffer).
        lo, hi = 0, len(ts) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if ts[mid] <= t_s:
                lo = mid
            else:
                hi = mid
        w = (t_s - ts[lo]) / (ts[hi] - ts[lo])
        q = (1.0 - w) * self._q[lo] + w * self._q[hi]
        v = (1.0 - w) * self._v[lo] + w * self._v[hi]
        return q, v
