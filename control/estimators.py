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
        self.x = np.zeros(4)
        self.P = np.eye(4)
        self.t_s: float | None = None
        self.rejected = 0
        self.rejections_total = 0

    @property
    def initialized(self) -> bool:
        return self.t_s is not None

    def reset(self, omega: ArrayLike, t_s: float, sigma_rad: float | None = None) -> None:
        """Start from a measurement with unknown rate."""
        z = np.asarray(omega, dtype=float)
        s = self.r if sigma_rad is None else sigma_rad
        self.x = np.array([z[0], z[1], 0.0, 0.0])
        self.P = np.diag([s * s, s * s, self.p_rate**2, self.p_rate**2])
        self.t_s = float(t_s)
        self.rejected = 0

    def _propagate(self, dt: float) -> tuple[FloatArray, FloatArray]:
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        q = self.q
        a, b, c = q * dt**3 / 3.0, q * dt**2 / 2.0, q * dt
        Q = np.array([[a, 0.0, b, 0.0], [0.0, a, 0.0, b], [b, 0.0, c, 0.0], [0.0, b, 0.0, c]])
        return F @ self.x, F @ self.P @ F.T + Q

    def predict(self, t_s: float) -> Estimate:
        """The state predicted to ``t_s`` (the filter itself is not changed)."""
        if self.t_s is None:
            raise RuntimeError("the filter has no measurement yet")
        x, P = self._propagate(t_s - self.t_s)
        return Estimate(float(t_s), x[:2].copy(), x[2:].copy(), P)

    def update(self, omega: ArrayLike, t_s: float, sigma_rad: float | None = None) -> bool:
        """Fuse a measurement taken at ``t_s``; False if it was rejected.

        Measurements older than the filter's time are rejected (they would need a
        re-run of the history); the first measurement initialises the filter.
        """
        z = np.asarray(omega, dtype=float)
        if not np.all(np.isfinite(z)):
            return False
        if self.t_s is None:
            self.reset(z, t_s, sigma_rad)
            return True
        if t_s < self.t_s:
            return False
        x, P = self._propagate(t_s - self.t_s)
        s = self.r if sigma_rad is None else sigma_rad
        S = P[:2, :2] + np.eye(2) * s * s
        nu = z - x[:2]
        d2 = float(nu @ np.linalg.solve(S, nu))
        if d2 > self.gate**2:
            self.rejected += 1
            self.rejections_total += 1
            if self.rejected >= self.max_rejections:
                self.reset(z, t_s, sigma_rad)
                return True
            return False
        K = P[:, :2] @ np.linalg.inv(S)
        self.x = x + K @ nu
        I_KH = np.eye(4)
        I_KH[:, :2] -= K
        # Joseph form: stays symmetric positive definite.
        self.P = I_KH @ P @ I_KH.T + K @ (np.eye(2) * s * s) @ K.T
        self.t_s = float(t_s)
        self.rejected = 0
        return True
