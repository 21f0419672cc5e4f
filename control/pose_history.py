"""Joint angles over time, interpolated: the head's pose at a frame's exposure time.

The image point of a frame must be combined with the head pose *when the frame was
exposed*, not with the latest encoder reading: at 1 rad/s a 20 ms frame latency is a
20 mrad (≈ 4.5 px at f = 225 px) error otherwise. The loop keeps the encoder readings
here; the simulated camera keeps the servos' true angles the same way, to render a frame
at its exposure time.
"""

from __future__ import annotations

import threading
from collections import deque

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.errors import FoveateError
from foveate.control.types import FloatArray


class EmptyHistoryError(FoveateError, LookupError):
    """A pose was asked of a history that has no samples yet."""


class PoseHistory:
    """Ring buffer of ``(t_s, q, q_dot)`` samples, linearly interpolated in time.

    Samples older than ``horizon_s`` before the newest are forgotten; a sample not newer
    than the last one is ignored. Safe to share between one writer and readers on other
    threads.
    """

    def __init__(self, horizon_s: float = 1.0, max_extrapolation_s: float = 0.05) -> None:
        if not horizon_s > 0:
            raise ValueError(f"PoseHistory horizon_s must be > 0 s, got {horizon_s!r}")
        if not max_extrapolation_s >= 0:
            raise ValueError(
                f"PoseHistory max_extrapolation_s must be >= 0 s, got {max_extrapolation_s!r}"
            )
        self.horizon_s = float(horizon_s)
        self.max_extrapolation_s = float(max_extrapolation_s)
        self._t: deque[float] = deque()
        self._q: deque[FloatArray] = deque()
        self._v: deque[FloatArray] = deque()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._t)

    @property
    def oldest_s(self) -> float | None:
        """Time of the oldest sample kept (None when empty)."""
        with self._lock:
            return self._t[0] if self._t else None

    @property
    def newest_s(self) -> float | None:
        """Time of the newest sample (None when empty)."""
        with self._lock:
            return self._t[-1] if self._t else None

    def add(
        self, t_s: float, positions_rad: ArrayLike, velocities_rad_s: ArrayLike | None = None
    ) -> None:
        """Record the pose (and rate, default zero) at ``t_s``; older times are ignored."""
        q = np.array(positions_rad, dtype=float)
        if q.ndim != 1:
            q = q.ravel()
        if velocities_rad_s is None:
            v = np.zeros_like(q)
        else:
            v = np.array(velocities_rad_s, dtype=float)
            if v.ndim != 1:
                v = v.ravel()
        self._append(t_s, q, v)

    def _append(self, t_s: float, q: FloatArray, v: FloatArray) -> None:
        """Keep ``(t_s, q, v)`` (the caller's own 1-D arrays) if newer than the newest
        sample, and forget what fell out of the horizon."""
        with self._lock:
            ts = self._t
            if ts and t_s <= ts[-1]:
                return
            ts.append(float(t_s))
            self._q.append(q)
            self._v.append(v)
            oldest = t_s - self.horizon_s
            while ts[0] < oldest:
                ts.popleft()
                self._q.popleft()
                self._v.popleft()

    def samples(self) -> list[tuple[float, FloatArray, FloatArray]]:
        """Every sample kept, oldest first, as ``(t_s, positions_rad, velocities_rad_s)``."""
        with self._lock:
            return list(zip(self._t, self._q, self._v, strict=True))

    def _bracket(self, t_s: float) -> tuple[int, int, float]:
        """Indices ``lo, hi`` of the samples around ``t_s`` (inside the span) and the weight."""
        ts = self._t
        lo, hi = 0, len(ts) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if ts[mid] <= t_s:
                lo = mid
            else:
                hi = mid
        return lo, hi, (t_s - ts[lo]) / (ts[hi] - ts[lo])

    def at(self, t_s: float) -> tuple[FloatArray, FloatArray] | None:
        """Pose and rate at ``t_s``; None if ``t_s`` is outside what is known.

        Linear interpolation between the bracketing samples; beyond the newest sample a
        short extrapolation with its rate (at most ``max_extrapolation_s``); None before
        the oldest sample.
        """
        with self._lock:
            if not self._t:
                return None
            if t_s >= self._t[-1]:
                dt = t_s - self._t[-1]
                if dt > self.max_extrapolation_s:
                    return None
                q1, v1 = self._q[-1], self._v[-1]
                if q1.shape != v1.shape:
                    return q1 + v1 * dt, v1.copy()
                v = v1.tolist()
                return np.array(
                    [q + r * dt for q, r in zip(q1.tolist(), v, strict=True)]
                ), np.array(v)
            if t_s < self._t[0]:
                return None
            lo, hi, w = self._bracket(t_s)
            return _lerp(self._q[lo], self._q[hi], w), _lerp(self._v[lo], self._v[hi], w)

    def held(self, t_s: float) -> FloatArray:
        """Pose at ``t_s``, interpolated inside the span and held constant beyond it.

        Raises :class:`EmptyHistoryError` when nothing has been recorded yet.
        """
        with self._lock:
            if not self._t:
                raise EmptyHistoryError("PoseHistory has no samples yet: record a pose first")
            if t_s >= self._t[-1]:
                return self._q[-1].copy()
            if t_s <= self._t[0]:
                return self._q[0].copy()
            lo, hi, w = self._bracket(t_s)
            return _lerp(self._q[lo], self._q[hi], w)


def _lerp(a: FloatArray, b: FloatArray, w: float) -> FloatArray:
    """``(1 - w) a + w b`` element by element on the few axes' floats (the same operations
    as on the arrays, at a fraction of the cost of numpy's on two elements)."""
    u = 1.0 - w
    if a.shape != b.shape:
        out: FloatArray = u * a + w * b
        return out
    return np.array([u * x + w * y for x, y in zip(a.tolist(), b.tolist(), strict=True)])
