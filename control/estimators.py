"""Estimators for the tracking loop: a constant-velocity Kalman filter on world angles.

The loop measures the target's world angles ``Ω̂ = (φ, ψ)`` (Eq. 49, with the head pose at
the frame's exposure time), so the camera's own motion is already removed; the filter
smooths them, estimates ``Ω̇`` and predicts both to the time a command takes effect.
The model is the continuous white-noise-acceleration one: state ``(φ, ψ, φ̇, ψ̇)``,
acceleration noise of spectral density ``accel_psd`` (rad²/s³).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.types import FloatArray


@dataclass(frozen=True)
class Estimate:
    """Filter output at time ``t_s``: angles, rates and their covariances."""

    t_s: float
    omega: FloatArray
    omega_dot: FloatArray
    cov: FloatArray  # (4, 4), state order (φ, ψ, φ̇, ψ̇)


class ConstantVelocityKalman:
    """Kalman filter of ``(φ, ψ, φ̇, ψ̇)`` with a constant-velocity motion model.

    ``meas_sigma_rad`` is the default measurement standard deviation, ``gate`` the
    Mahalanobis distance beyond which a measurement is rejected as an outlier (after
    ``max_rejections`` consecutive rejections the filter restarts from the measurement, so
    that a target that really jumped is picked up again).

    With independent noise on both angles the model is two independent ``(angle, rate)``
    filters, and the covariance stays block diagonal: each axis keeps its own 2×2
    covariance, computed on Python floats (the loop's per-tick cost; a 4×4 numpy filter
    costs several times more). :attr:`x` and :attr:`P` give the full state and covariance.
    """

    def __init__(
        self,
        accel_psd: float = 4.0,
        meas_sigma_rad: float = 2e-3,
        init_rate_sigma_rad_s: float = 1.0,
        gate: float = 5.0,
        max_rejections: int = 3,
    ) -> None:
        for name, v in (
            ("accel_psd", accel_psd),
            ("meas_sigma_rad", meas_sigma_rad),
            ("init_rate_sigma_rad_s", init_rate_sigma_rad_s),
            ("gate", gate),
        ):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        self.q = float(accel_psd)
        self.r = float(meas_sigma_rad)
        self.p_rate = float(init_rate_sigma_rad_s)
        self.gate = float(gate)
        self.max_rejections = int(max_rejections)
        # per axis: angle, rate, and the covariance entries (p00, p01, p11)
        self._pos = [0.0, 0.0]
        self._vel = [0.0, 0.0]
        self._p = [(1.0, 0.0, 1.0), (1.0, 0.0, 1.0)]
        self.t_s: float | None = None
        self.rejected = 0
        self.rejections_total = 0

    @property
    def initialized(self) -> bool:
        return self.t_s is not None

    @property
    def x(self) -> FloatArray:
        """The state ``(φ, ψ, φ̇, ψ̇)`` at :attr:`t_s`."""
        return np.array([*self._pos, *self._vel])

    @x.setter
    def x(self, value: ArrayLike) -> None:
        v = np.asarray(value, dtype=float).ravel()
        self._pos, self._vel = [float(v[0]), float(v[1])], [float(v[2]), float(v[3])]

    @property
    def P(self) -> FloatArray:
        """The state covariance (4×4, state order ``(φ, ψ, φ̇, ψ̇)``) at :attr:`t_s`.

        Set it to restore a saved filter; the model keeps the axes independent, so only
        the per-axis blocks (angle, rate) of a given matrix are used.
        """
        return _covariance(self._p)

    @P.setter
    def P(self, value: ArrayLike) -> None:
        m = np.asarray(value, dtype=float).reshape(4, 4)
        self._p = [
            (float(m[0, 0]), float(m[0, 2]), float(m[2, 2])),
            (float(m[1, 1]), float(m[1, 3]), float(m[3, 3])),
        ]

    def reset(self, omega: ArrayLike, t_s: float, sigma_rad: float | None = None) -> None:
        """Start from a measurement with unknown rate."""
        z = np.asarray(omega, dtype=float)
        s = self.r if sigma_rad is None else sigma_rad
        self._pos = [float(z[0]), float(z[1])]
        self._vel = [0.0, 0.0]
        cov = (s * s, 0.0, self.p_rate**2)
        self._p = [cov, cov]
        self.t_s = float(t_s)
        self.rejected = 0

    def _propagate(
        self, dt: float
    ) -> tuple[list[float], list[float], list[tuple[float, float, float]]]:
        """``x' = F x``, ``P' = F P Fᵀ + Q`` per axis, ``F = [[1, dt], [0, 1]]`` and the
        white-noise-acceleration ``Q = q [[dt³/3, dt²/2], [dt²/2, dt]]``."""
        q = self.q
        qa, qb, qc = q * dt**3 / 3.0, q * dt * dt / 2.0, q * dt
        pos = [p + dt * v for p, v in zip(self._pos, self._vel, strict=True)]
        cov = [
            (p00 + dt * (2.0 * p01 + dt * p11) + qa, p01 + dt * p11 + qb, p11 + qc)
            for p00, p01, p11 in self._p
        ]
        return pos, list(self._vel), cov

    def predict(self, t_s: float) -> Estimate:
        """The state predicted to ``t_s`` (the filter itself is not changed)."""
        if self.t_s is None:
            raise RuntimeError("the filter has no measurement yet")
        pos, vel, cov = self._propagate(t_s - self.t_s)
        return Estimate(float(t_s), np.array(pos), np.array(vel), _covariance(cov))

    def update(self, omega: ArrayLike, t_s: float, sigma_rad: float | None = None) -> bool:
        """Fuse a measurement taken at ``t_s``; False if it was rejected.

        Measurements older than the filter's time are rejected (they would need a
        re-run of the history); the first measurement initialises the filter.
        """
        z0, z1 = (float(v) for v in np.asarray(omega, dtype=float).ravel()[:2])
        if not (math.isfinite(z0) and math.isfinite(z1)):
            return False
        if self.t_s is None:
            self.reset((z0, z1), t_s, sigma_rad)
            return True
        if t_s < self.t_s:
            return False
        pos, vel, cov = self._propagate(t_s - self.t_s)
        s = self.r if sigma_rad is None else sigma_rad
        r = s * s
        nu = (z0 - pos[0], z1 - pos[1])
        # Mahalanobis distance of the innovation (S is diagonal: independent axes)
        d2 = nu[0] * nu[0] / (cov[0][0] + r) + nu[1] * nu[1] / (cov[1][0] + r)
        if d2 > self.gate**2:
            self.rejected += 1
            self.rejections_total += 1
            if self.rejected >= self.max_rejections:
                self.reset((z0, z1), t_s, sigma_rad)
                return True
            return False
        for i in (0, 1):
            p00, p01, p11 = cov[i]
            S = p00 + r
            k0, k1 = p00 / S, p01 / S
            pos[i] += k0 * nu[i]
            vel[i] += k1 * nu[i]
            # Joseph form (I − KH) P (I − KH)ᵀ + K R Kᵀ with H = [1, 0]: stays positive
            a, b = 1.0 - k0, -k1
            cov[i] = (
                a * a * p00 + r * k0 * k0,
                a * (b * p00 + p01) + r * k0 * k1,
                b * b * p00 + 2.0 * b * p01 + p11 + r * k1 * k1,
            )
        self._pos, self._vel, self._p = pos, vel, cov
        self.t_s = float(t_s)
        self.rejected = 0
        return True


def _covariance(per_axis: list[tuple[float, float, float]]) -> FloatArray:
    """The 4×4 covariance in state order ``(φ, ψ, φ̇, ψ̇)`` from the per-axis 2×2 blocks."""
    (a00, a01, a11), (b00, b01, b11) = per_axis
    return np.array(
        [
            [a00, 0.0, a01, 0.0],
            [0.0, b00, 0.0, b01],
            [a01, 0.0, a11, 0.0],
            [0.0, b01, 0.0, b11],
        ]
    )
