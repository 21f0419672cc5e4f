"""Estimators for the tracking loop: Kalman filters on world angles.

The loop measures the target's world angles ``Ω̂ = (φ, ψ)`` (Eq. 49, with the head pose at
the frame's exposure time), so the camera's own motion is already removed; the filter
smooths them, estimates ``Ω̇`` and predicts both to the time a command takes effect.
Three motion models (``estimator.model``, :func:`make_estimator`): constant velocity
(white-noise acceleration of spectral density ``accel_psd``, rad²/s³; state
``(φ, ψ, φ̇, ψ̇)``), constant acceleration (white-noise jerk ``jerk_psd``, rad²/s⁵), and
an interacting-multiple-model filter of the two. Every axis is filtered on its own, on
Python floats (the loop's per-tick cost).
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.types import FloatArray


def _check_positive(**values: float) -> None:
    """A filter's parameters are positive finite numbers (the message names the one that is not)."""
    for name, v in values.items():
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v!r}")


class Estimate:
    """Filter output at time ``t_s``: angles, rates and their covariances.

    ``cov`` is the (4, 4) covariance in state order ``(φ, ψ, φ̇, ψ̇)``. A filter may hand
    its per-axis 2×2 blocks instead (``blocks``, as :class:`ConstantVelocityKalman` keeps
    them): the matrix is then built only when asked for (the loop predicts every tick and
    rarely reads the covariance). Read-only.
    """

    __slots__ = ("t_s", "omega", "omega_dot", "_cov", "_blocks")

    t_s: float
    omega: FloatArray
    omega_dot: FloatArray
    _cov: FloatArray | None
    _blocks: list[tuple[float, float, float]] | None

    def __init__(
        self,
        t_s: float,
        omega: FloatArray,
        omega_dot: FloatArray,
        cov: FloatArray | None = None,
        *,
        blocks: list[tuple[float, float, float]] | None = None,
    ) -> None:
        if (cov is None) == (blocks is None):
            raise ValueError("an Estimate needs either cov or blocks")
        setattr_ = object.__setattr__
        setattr_(self, "t_s", t_s)
        setattr_(self, "omega", omega)
        setattr_(self, "omega_dot", omega_dot)
        setattr_(self, "_cov", cov)
        setattr_(self, "_blocks", blocks)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"Estimate is read-only ({name})")

    @property
    def cov(self) -> FloatArray:
        """The (4, 4) covariance, state order ``(φ, ψ, φ̇, ψ̇)``."""
        if self._cov is None:
            assert self._blocks is not None
            object.__setattr__(self, "_cov", _covariance(self._blocks))
        assert self._cov is not None
        return self._cov

    def __repr__(self) -> str:
        return f"Estimate(t_s={self.t_s!r}, omega={self.omega!r}, omega_dot={self.omega_dot!r})"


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
        _check_positive(
            accel_psd=accel_psd,
            meas_sigma_rad=meas_sigma_rad,
            init_rate_sigma_rad_s=init_rate_sigma_rad_s,
            gate=gate,
        )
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
        (p0, p1), (v0, v1) = self._pos, self._vel
        pos = [p0 + dt * v0, p1 + dt * v1]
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
        return _estimate_from_blocks(float(t_s), np.array(pos), np.array(vel), cov)

    def update(self, omega: ArrayLike, t_s: float, sigma_rad: float | None = None) -> bool:
        """Fuse a measurement taken at ``t_s``; False if it was rejected.

        Measurements older than the filter's time are rejected (they would need a
        re-run of the history); the first measurement initialises the filter.
        """
        if isinstance(omega, np.ndarray) and omega.shape == (2,):
            z0, z1 = omega.tolist()
        else:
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


class SmoothedAccelerationKalman(ConstantVelocityKalman):
    """The constant-velocity filter, with the target's acceleration in its predictions.

    The filter itself is :class:`ConstantVelocityKalman` (white-noise acceleration
    ``accel_psd``: robust to a target that changes speed at random or at once). Its rate
    estimates make a second, slower estimate: the acceleration ``â``, the rate's change
    per second smoothed over ``smoothing_s`` (per update, ``â ← â + b (Δv/Δt − â)`` with
    ``b = 1 − exp(−Δt / smoothing_s)``). A prediction ``τ`` past the last measurement adds
    what that acceleration does over ``τ`` (at most :attr:`accel_horizon_s`, as for
    :class:`ConstantAccelerationKalman`; beyond it the rate is held):
    ``Ω + Ω̇ τ + ½ â τ²`` and the rate ``Ω̇ + â τ``.

    Between frames and over the latency (at 30 fps, up to ~55 ms) a turning target moves
    away from the constant-velocity line by ``½ a τ²``; the acceleration smoothed over a
    few frames cancels that for a target that turns steadily (a sinusoid, a figure eight)
    and averages to little for one whose acceleration is noise (a random walk). It does not
    feed back into the filter, so the filter's response to a step in speed is the
    constant-velocity one. The covariance is the constant-velocity filter's. :attr:`x` is
    ``(φ, ψ, φ̇, ψ̇, φ̈, ψ̈)``, the last two ``â``.
    """

    #: How long past the last measurement a prediction applies the acceleration, s: the
    #: longest gap of a running camera (30 fps: 20 ms latency + a 33 ms frame period);
    #: a target hidden longer is coasted on the rate (a guessed acceleration held over a
    #: half-second occlusion lands far from where the target comes back).
    accel_horizon_s = 0.06

    def __init__(self, smoothing_s: float = 0.15, **kwargs: float) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        _check_positive(smoothing_s=smoothing_s)
        self.smoothing_s = float(smoothing_s)
        self._acc = [0.0, 0.0]

    @property
    def x(self) -> FloatArray:
        """The state ``(φ, ψ, φ̇, ψ̇)`` and the smoothed acceleration ``(φ̈, ψ̈)``."""
        return np.array([*self._pos, *self._vel, *self._acc])

    @x.setter
    def x(self, value: ArrayLike) -> None:
        v = [float(e) for e in np.asarray(value, dtype=float).ravel()]
        self._pos, self._vel = v[0:2], v[2:4]
        self._acc = v[4:6] if len(v) >= 6 else [0.0, 0.0]

    def reset(self, omega: ArrayLike, t_s: float, sigma_rad: float | None = None) -> None:
        super().reset(omega, t_s, sigma_rad)
        self._acc = [0.0, 0.0]

    def _restarted(self) -> bool:
        """Whether the filter holds one measurement only (its rate still the prior's: zero
        rate, the initial rate variance, no angle-rate correlation). Read from the state,
        so that a restored filter knows it too."""
        prior = self.p_rate**2
        for _, p01, p11 in self._p:  # noqa: SIM110 - a loop: all() of a generator costs more
            if not (p01 == 0.0 and p11 == prior):
                return False
        return True

    def update(self, omega: ArrayLike, t_s: float, sigma_rad: float | None = None) -> bool:
        """Fuse a measurement (see :meth:`ConstantVelocityKalman.update`) and smooth the
        rate's change into the acceleration."""
        t_prev, v_prev = self.t_s, list(self._vel)
        first_rate = t_prev is not None and self._restarted()
        if not super().update(omega, t_s, sigma_rad):
            return False
        if t_prev is None or self.t_s is None or self.t_s <= t_prev or self._restarted():
            return True  # the first measurement, or a restart
        if first_rate:  # the first rate comes from nothing: that change is no acceleration
            return True
        dt = self.t_s - t_prev
        b = 1.0 - math.exp(-dt / self.smoothing_s)
        rates = zip(self._acc, self._vel, v_prev, strict=True)
        self._acc = [a + b * ((v - vp) / dt - a) for a, v, vp in rates]
        return True

    def predict(self, t_s: float) -> Estimate:
        """The constant-velocity prediction plus the smoothed acceleration's share."""
        if self.t_s is None:
            raise RuntimeError("the filter has no measurement yet")
        dt = t_s - self.t_s
        pos, vel, cov = self._propagate(dt)
        if dt > 0.0:
            tau = min(dt, self.accel_horizon_s)
            shift = 0.5 * tau * tau + tau * (dt - tau)
            (a0, a1) = self._acc
            pos = [pos[0] + a0 * shift, pos[1] + a1 * shift]
            vel = [vel[0] + a0 * tau, vel[1] + a1 * tau]
        return _estimate_from_blocks(float(t_s), np.array(pos), np.array(vel), cov)


#: The slots' own setters (``Estimate`` refuses attribute assignment): a filter's
#: per-tick prediction is built through them, at about half the cost of ``__init__``.
_NEW_OBJECT = object.__new__
_SET_SLOTS = tuple(
    getattr(Estimate, n).__set__ for n in ("t_s", "omega", "omega_dot", "_cov", "_blocks")
)


def _estimate_from_blocks(
    t_s: float,
    omega: FloatArray,
    omega_dot: FloatArray,
    blocks: list[tuple[float, float, float]],
) -> Estimate:
    """``Estimate(t_s, omega, omega_dot, blocks=blocks)``, without the call of ``__init__``."""
    est: Estimate = _NEW_OBJECT(Estimate)
    s_t, s_omega, s_omega_dot, s_cov, s_blocks = _SET_SLOTS
    s_t(est, t_s)
    s_omega(est, omega)
    s_omega_dot(est, omega_dot)
    s_cov(est, None)
    s_blocks(est, blocks)
    return est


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


_Cov3 = tuple[float, float, float, float, float, float]  # (p00, p01, p02, p11, p12, p22)
_State3 = tuple[float, float, float]


class ConstantAccelerationKalman(ConstantVelocityKalman):
    """Kalman filter of the angles with a constant-acceleration motion model.

    Per axis the state is ``(angle, rate, acceleration)`` with white-noise jerk of spectral
    density ``jerk_psd`` (rad²/s⁵, the filter's ``q``): a target that turns or speeds up
    is followed without the rate lag of the constant-velocity model. The constant-velocity
    filter is its special case (no acceleration state); this one keeps its interface
    (``update``, ``predict``, ``reset``, gating, ``q``/``r``), so the loop takes either.
    The prediction uses the acceleration (``Ω(t) = Ω + Ω̇ Δt + ½ Ω̈ Δt²``) and its
    ``Estimate`` carries the rate at ``t``. A prediction further than
    :attr:`accel_horizon_s` past the last measurement (a target hidden, coasting) applies
    the acceleration for that long only and then keeps the rate: a quadratic extrapolated
    over a half-second occlusion lands far from where a target reappears. :attr:`x` and
    :attr:`P` are the six-state ``(φ, ψ, φ̇, ψ̇, φ̈, ψ̈)`` and its covariance.
    """

    #: How long past the last measurement a prediction applies the acceleration, s
    #: (longer than the loop's horizon at 30 fps: latency + a frame period ≈ 55 ms).
    accel_horizon_s = 0.1

    def __init__(
        self,
        jerk_psd: float = 400.0,
        meas_sigma_rad: float = 2e-3,
        init_rate_sigma_rad_s: float = 1.0,
        init_accel_sigma_rad_s2: float = 5.0,
        gate: float = 5.0,
        max_rejections: int = 3,
    ) -> None:
        _check_positive(
            jerk_psd=jerk_psd,
            meas_sigma_rad=meas_sigma_rad,
            init_rate_sigma_rad_s=init_rate_sigma_rad_s,
            init_accel_sigma_rad_s2=init_accel_sigma_rad_s2,
            gate=gate,
        )
        self.q = float(jerk_psd)
        self.r = float(meas_sigma_rad)
        self.p_rate = float(init_rate_sigma_rad_s)
        self.p_accel = float(init_accel_sigma_rad_s2)
        self.gate = float(gate)
        self.max_rejections = int(max_rejections)
        # per axis: (angle, rate, acceleration) and the covariance's upper triangle
        # (p00, p01, p02, p11, p12, p22)
        self._s3 = [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
        self._c3 = [(1.0, 0.0, 0.0, 1.0, 0.0, 1.0)] * 2
        self.t_s: float | None = None
        self.rejected = 0
        self.rejections_total = 0

    @property
    def x(self) -> FloatArray:
        """The state ``(φ, ψ, φ̇, ψ̇, φ̈, ψ̈)`` at :attr:`t_s`."""
        (a0, v0, c0), (a1, v1, c1) = self._s3
        return np.array([a0, a1, v0, v1, c0, c1])

    @x.setter
    def x(self, value: ArrayLike) -> None:
        v = [float(e) for e in np.asarray(value, dtype=float).ravel()]
        self._s3 = [(v[0], v[2], v[4]), (v[1], v[3], v[5])]

    @property
    def P(self) -> FloatArray:
        """The covariance (6×6, state order ``(φ, ψ, φ̇, ψ̇, φ̈, ψ̈)``) at :attr:`t_s`; the
        axes are independent (only the per-axis blocks of a matrix set here are used)."""
        m = np.zeros((6, 6))
        for i in (0, 1):
            idx = [i, i + 2, i + 4]
            m[np.ix_(idx, idx)] = self.axis(i)[1]
        return m

    @P.setter
    def P(self, value: ArrayLike) -> None:
        m = np.asarray(value, dtype=float).reshape(6, 6)
        self._c3 = [
            (m[i, i], m[i, i + 2], m[i, i + 4], m[i + 2, i + 2], m[i + 2, i + 4], m[i + 4, i + 4])
            for i in (0, 1)
        ]

    def axis(self, i: int) -> tuple[FloatArray, FloatArray]:
        """Axis ``i``'s state ``(angle, rate, acceleration)`` and its 3×3 covariance."""
        p00, p01, p02, p11, p12, p22 = self._c3[i]
        cov = np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])
        return np.array(self._s3[i]), cov

    def reset(self, omega: ArrayLike, t_s: float, sigma_rad: float | None = None) -> None:
        """Start from a measurement with unknown rate and acceleration."""
        z = np.asarray(omega, dtype=float)
        s = self.r if sigma_rad is None else sigma_rad
        self._s3 = [(float(z[0]), 0.0, 0.0), (float(z[1]), 0.0, 0.0)]
        cov = (s * s, 0.0, 0.0, self.p_rate**2, 0.0, self.p_accel**2)
        self._c3 = [cov, cov]
        self.t_s = float(t_s)
        self.rejected = 0

    def _propagate_axes(self, dt: float) -> tuple[list[_State3], list[_Cov3]]:
        """``x' = F x``, ``P' = F P Fᵀ + Q`` per axis (white-noise jerk)."""
        q = self.q
        h = 0.5 * dt * dt
        d2, d3, d4, d5 = dt * dt, dt**3, dt**4, dt**5
        states = [(a + dt * v + h * c, v + dt * c, c) for a, v, c in self._s3]
        covs = []
        for p00, p01, p02, p11, p12, p22 in self._c3:
            # F P: rows r0 = p0 + dt p1 + h p2, r1 = p1 + dt p2, r2 = p2
            a00 = p00 + dt * p01 + h * p02
            a01 = p01 + dt * p11 + h * p12
            a02 = p02 + dt * p12 + h * p22
            a11 = p11 + dt * p12
            a12 = p12 + dt * p22
            # (F P) Fᵀ
            covs.append(
                (
                    a00 + dt * a01 + h * a02 + q * d5 / 20.0,
                    a01 + dt * a02 + q * d4 / 8.0,
                    a02 + q * d3 / 6.0,
                    a11 + dt * a12 + q * d3 / 3.0,
                    a12 + q * d2 / 2.0,
                    p22 + q * dt,
                )
            )
        return states, covs

    def predict(self, t_s: float) -> Estimate:
        """The state predicted to ``t_s`` (the filter itself is not changed)."""
        if self.t_s is None:
            raise RuntimeError("the filter has no measurement yet")
        dt = t_s - self.t_s
        states, covs = self._propagate_axes(dt)
        if dt > self.accel_horizon_s:  # coasting: the acceleration acts for the horizon only
            held, _ = self._propagate_axes(self.accel_horizon_s)
            rest = dt - self.accel_horizon_s
            states = [(a + rest * v, v, c) for a, v, c in held]
        blocks = [(c[0], c[1], c[3]) for c in covs]
        return Estimate(
            float(t_s),
            np.array((states[0][0], states[1][0])),
            np.array((states[0][1], states[1][1])),
            blocks=blocks,
        )

    def update(self, omega: ArrayLike, t_s: float, sigma_rad: float | None = None) -> bool:
        """Fuse a measurement taken at ``t_s``; False if it was rejected (see
        :meth:`ConstantVelocityKalman.update`)."""
        if isinstance(omega, np.ndarray) and omega.shape == (2,):
            z0, z1 = omega.tolist()
        else:
            z0, z1 = (float(v) for v in np.asarray(omega, dtype=float).ravel()[:2])
        if not (math.isfinite(z0) and math.isfinite(z1)):
            return False
        if self.t_s is None:
            self.reset((z0, z1), t_s, sigma_rad)
            return True
        if t_s < self.t_s:
            return False
        states, covs = self._propagate_axes(t_s - self.t_s)
        s = self.r if sigma_rad is None else sigma_rad
        r = s * s
        nu = (z0 - states[0][0], z1 - states[1][0])
        d2 = nu[0] * nu[0] / (covs[0][0] + r) + nu[1] * nu[1] / (covs[1][0] + r)
        if d2 > self.gate**2:
            self.rejected += 1
            self.rejections_total += 1
            if self.rejected >= self.max_rejections:
                self.reset((z0, z1), t_s, sigma_rad)
                return True
            return False
        new_s, new_p = [], []
        for (a, v, c), (p00, p01, p02, p11, p12, p22), n in zip(states, covs, nu, strict=True):
            S = p00 + r
            k0, k1, k2 = p00 / S, p01 / S, p02 / S
            new_s.append((a + k0 * n, v + k1 * n, c + k2 * n))
            # P - K S Kᵀ = P - P[:, 0] P[0, :] / S
            new_p.append(
                (
                    p00 - k0 * p00,
                    p01 - k0 * p01,
                    p02 - k0 * p02,
                    p11 - k1 * p01,
                    p12 - k1 * p02,
                    p22 - k2 * p02,
                )
            )
        self._s3, self._c3 = new_s, new_p
        self.t_s = float(t_s)
        self.rejected = 0
        return True


def _propagate3(x: _State3, p: _Cov3, dt: float, q: float, accel: bool) -> tuple[_State3, _Cov3]:
    """One axis, ``(angle, rate, acceleration)``: the constant-acceleration model
    (white-noise jerk ``q``) or, ``accel`` false, the constant-velocity one (white-noise
    acceleration ``q``; the acceleration state is held at zero with no variance)."""
    a, v, c = x
    p00, p01, p02, p11, p12, p22 = p
    if not accel:
        return (a + dt * v, v, 0.0), (
            p00 + dt * (2.0 * p01 + dt * p11) + q * dt**3 / 3.0,
            p01 + dt * p11 + q * dt * dt / 2.0,
            0.0,
            p11 + q * dt,
            0.0,
            0.0,
        )
    h = 0.5 * dt * dt
    a00 = p00 + dt * p01 + h * p02
    a01 = p01 + dt * p11 + h * p12
    a02 = p02 + dt * p12 + h * p22
    a11 = p11 + dt * p12
    a12 = p12 + dt * p22
    return (a + dt * v + h * c, v + dt * c, c), (
        a00 + dt * a01 + h * a02 + q * dt**5 / 20.0,
        a01 + dt * a02 + q * dt**4 / 8.0,
        a02 + q * dt**3 / 6.0,
        a11 + dt * a12 + q * dt**3 / 3.0,
        a12 + q * dt * dt / 2.0,
        p22 + q * dt,
    )


def _update3(x: _State3, p: _Cov3, z: float, r: float) -> tuple[_State3, _Cov3, float]:
    """Fuse an angle measurement of variance ``r``; also returns its likelihood."""
    p00, p01, p02, p11, p12, p22 = p
    S = p00 + r
    nu = z - x[0]
    k0, k1, k2 = p00 / S, p01 / S, p02 / S
    like = math.exp(-0.5 * nu * nu / S) / math.sqrt(2.0 * math.pi * S)
    return (
        (x[0] + k0 * nu, x[1] + k1 * nu, x[2] + k2 * nu),
        (
            p00 - k0 * p00,
            p01 - k0 * p01,
            p02 - k0 * p02,
            p11 - k1 * p01,
            p12 - k1 * p02,
            p22 - k2 * p02,
        ),
        like,
    )


def _mix(
    weights: tuple[float, float], xs: tuple[_State3, _State3], ps: tuple[_Cov3, _Cov3]
) -> tuple[_State3, _Cov3]:
    """The moment-matched Gaussian of a two-component mixture."""
    w0, w1 = weights
    m = tuple(w0 * u + w1 * v for u, v in zip(xs[0], xs[1], strict=True))
    out = [0.0] * 6
    for w, x, p in ((w0, xs[0], ps[0]), (w1, xs[1], ps[1])):
        d = [x[0] - m[0], x[1] - m[1], x[2] - m[2]]
        spread = (d[0] * d[0], d[0] * d[1], d[0] * d[2], d[1] * d[1], d[1] * d[2], d[2] * d[2])
        for i in range(6):
            out[i] += w * (p[i] + spread[i])
    return (m[0], m[1], m[2]), (out[0], out[1], out[2], out[3], out[4], out[5])


class InteractingMultipleModelKalman(ConstantAccelerationKalman):
    """An interacting-multiple-model filter of the angles: constant velocity and constant
    acceleration, per axis, mixed by how well each explains the measurements.

    A target that moves steadily (or wanders at random) is smoothed by the
    constant-velocity model (``accel_psd``); one that turns smoothly (a sinusoid, a figure
    eight) is followed without lag by the constant-acceleration one (``jerk_psd``). Each
    axis keeps the two models' states and their probabilities (Blom & Bar-Shalom's IMM:
    mixing, model-matched updates, probabilities from the innovations' likelihoods); a
    model changes to the other with probability ``Δt / switch_time_s`` per update. The
    estimate is the models' mixture. :attr:`x` and :attr:`P` are the mixture's, in the
    six-state order of :class:`ConstantAccelerationKalman`.
    """

    def __init__(
        self,
        accel_psd: float = 20.0,
        jerk_psd: float = 400.0,
        meas_sigma_rad: float = 2e-3,
        switch_time_s: float = 0.5,
        init_rate_sigma_rad_s: float = 1.0,
        init_accel_sigma_rad_s2: float = 5.0,
        gate: float = 5.0,
        max_rejections: int = 3,
    ) -> None:
        super().__init__(
            jerk_psd,
            meas_sigma_rad,
            init_rate_sigma_rad_s,
            init_accel_sigma_rad_s2,
            gate,
            max_rejections,
        )
        for name, v in (("accel_psd", accel_psd), ("switch_time_s", switch_time_s)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        self.q_jerk = self.q
        self.q = float(accel_psd)  # the constant-velocity model's, as for that filter
        self.switch_time_s = float(switch_time_s)
        # per axis and model (0: constant velocity, 1: constant acceleration)
        self._ms: list[list[_State3]] = [[(0.0, 0.0, 0.0)] * 2 for _ in range(2)]
        self._mp: list[list[_Cov3]] = [[(1.0, 0.0, 0.0, 1.0, 0.0, 1.0)] * 2 for _ in range(2)]
        self._mu: list[tuple[float, float]] = [(0.5, 0.5), (0.5, 0.5)]

    @property
    def model_probabilities(self) -> list[tuple[float, float]]:
        """Per axis, the probabilities of (constant velocity, constant acceleration)."""
        return list(self._mu)

    def reset(self, omega: ArrayLike, t_s: float, sigma_rad: float | None = None) -> None:
        super().reset(omega, t_s, sigma_rad)
        cv = self._c3[0][:3] + (self._c3[0][3], 0.0, 0.0)
        self._ms = [[self._s3[i], self._s3[i]] for i in (0, 1)]
        self._mp = [[cv, self._c3[i]] for i in (0, 1)]
        self._mu = [(0.5, 0.5), (0.5, 0.5)]

    def _models(self, dt: float) -> list[list[tuple[_State3, _Cov3]]]:
        qs = (self.q, self.q_jerk)
        return [
            [_propagate3(self._ms[i][m], self._mp[i][m], dt, qs[m], m == 1) for m in (0, 1)]
            for i in (0, 1)
        ]

    def _propagate_axes(self, dt: float) -> tuple[list[_State3], list[_Cov3]]:
        """The mixture of the two models' predictions, per axis."""
        out_s, out_p = [], []
        for i, preds in enumerate(self._models(dt)):
            x, p = _mix(self._mu[i], (preds[0][0], preds[1][0]), (preds[0][1], preds[1][1]))
            out_s.append(x)
            out_p.append(p)
        return out_s, out_p

    def update(self, omega: ArrayLike, t_s: float, sigma_rad: float | None = None) -> bool:
        """Fuse a measurement taken at ``t_s``; False if it was rejected (see
        :meth:`ConstantVelocityKalman.update`; the gate is the mixture's)."""
        if isinstance(omega, np.ndarray) and omega.shape == (2,):
            z0, z1 = omega.tolist()
        else:
            z0, z1 = (float(v) for v in np.asarray(omega, dtype=float).ravel()[:2])
        if not (math.isfinite(z0) and math.isfinite(z1)):
            return False
        if self.t_s is None:
            self.reset((z0, z1), t_s, sigma_rad)
            return True
        if t_s < self.t_s:
            return False
        dt = t_s - self.t_s
        s = self.r if sigma_rad is None else sigma_rad
        r = s * s
        zs = (z0, z1)
        sw = min(0.5, dt / self.switch_time_s)
        # mixing: each model starts from the mixture weighted by P(model i before | j now)
        mixed_s: list[list[_State3]] = []
        mixed_p: list[list[_Cov3]] = []
        prior: list[tuple[float, float]] = []
        for i in (0, 1):
            mu0, mu1 = self._mu[i]
            c0 = (1.0 - sw) * mu0 + sw * mu1
            c1 = sw * mu0 + (1.0 - sw) * mu1
            prior.append((c0, c1))
            xs, ps = (self._ms[i][0], self._ms[i][1]), (self._mp[i][0], self._mp[i][1])
            x0, p0 = _mix(((1.0 - sw) * mu0 / c0, sw * mu1 / c0), xs, ps)
            x1, p1 = _mix((sw * mu0 / c1, (1.0 - sw) * mu1 / c1), xs, ps)
            mixed_s.append([x0, x1])
            mixed_p.append([p0, p1])
        qs = (self.q, self.q_jerk)
        preds = [
            [_propagate3(mixed_s[i][m], mixed_p[i][m], dt, qs[m], m == 1) for m in (0, 1)]
            for i in (0, 1)
        ]
        # the gate on the mixture's prediction
        d2 = 0.0
        for i in (0, 1):
            x, p = _mix(
                prior[i], (preds[i][0][0], preds[i][1][0]), (preds[i][0][1], preds[i][1][1])
            )
            nu = zs[i] - x[0]
            d2 += nu * nu / (p[0] + r)
        if d2 > self.gate**2:
            self.rejected += 1
            self.rejections_total += 1
            if self.rejected >= self.max_rejections:
                self.reset((z0, z1), t_s, sigma_rad)
                return True
            return False
        for i in (0, 1):
            upd = [_update3(preds[i][m][0], preds[i][m][1], zs[i], r) for m in (0, 1)]
            w0, w1 = upd[0][2] * prior[i][0], upd[1][2] * prior[i][1]
            total = w0 + w1
            mu = (w0 / total, w1 / total) if total > 0.0 and math.isfinite(total) else prior[i]
            self._ms[i] = [upd[0][0], upd[1][0]]
            self._mp[i] = [upd[0][1], upd[1][1]]
            self._mu[i] = mu
            self._s3[i], self._c3[i] = _mix(mu, (upd[0][0], upd[1][0]), (upd[0][1], upd[1][1]))
        self.t_s = float(t_s)
        self.rejected = 0
        return True

    @ConstantAccelerationKalman.x.setter  # type: ignore[attr-defined]
    def x(self, value: ArrayLike) -> None:
        ConstantAccelerationKalman.x.fset(self, value)  # type: ignore[attr-defined]
        self._ms = [[self._s3[i], self._s3[i]] for i in (0, 1)]

    @ConstantAccelerationKalman.P.setter  # type: ignore[attr-defined]
    def P(self, value: ArrayLike) -> None:
        ConstantAccelerationKalman.P.fset(self, value)  # type: ignore[attr-defined]
        self._mp = [[self._c3[i], self._c3[i]] for i in (0, 1)]


class MotionModel(enum.StrEnum):
    """The target's motion model in the estimator (``estimator.model``)."""

    CONSTANT_VELOCITY = "constant_velocity"  # white-noise acceleration
    CONSTANT_ACCELERATION = "constant_acceleration"  # white-noise jerk
    IMM = "imm"  # both, interacting (the one that explains the measurements dominates)


#: Any of the world-angle filters (each model shares the constant-velocity interface).
Estimator = ConstantVelocityKalman


def make_estimator(
    model: MotionModel | str,
    *,
    accel_psd: float,
    jerk_psd: float,
    meas_sigma_rad: float,
    accel_smoothing_s: float = 0.0,
) -> Estimator:
    """The world-angle filter of ``model``; ``accel_psd`` drives the constant-velocity
    model, ``jerk_psd`` the constant-acceleration one (the IMM filter has both). A
    constant-velocity filter with ``accel_smoothing_s`` > 0 predicts with its smoothed
    acceleration (:class:`SmoothedAccelerationKalman`)."""
    kind = MotionModel(model)
    if kind is MotionModel.CONSTANT_ACCELERATION:
        return ConstantAccelerationKalman(jerk_psd=jerk_psd, meas_sigma_rad=meas_sigma_rad)
    if kind is MotionModel.IMM:
        return InteractingMultipleModelKalman(
            accel_psd=accel_psd, jerk_psd=jerk_psd, meas_sigma_rad=meas_sigma_rad
        )
    if accel_smoothing_s > 0.0:
        return SmoothedAccelerationKalman(
            accel_smoothing_s, accel_psd=accel_psd, meas_sigma_rad=meas_sigma_rad
        )
    return ConstantVelocityKalman(accel_psd=accel_psd, meas_sigma_rad=meas_sigma_rad)


def process_psd(model: MotionModel | str, *, accel_psd: float, jerk_psd: float) -> float:
    """The process-noise density the filter of ``model`` takes as its ``q`` (the IMM
    filter's ``q`` is its constant-velocity model's, ``q_jerk`` the other's)."""
    if MotionModel(model) is MotionModel.CONSTANT_ACCELERATION:
        return jerk_psd
    return accel_psd
