"""The constant-velocity Kalman filter, checked against the motion it models."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.control.estimators import ConstantVelocityKalman


def _track(kf: ConstantVelocityKalman, omega0, rate, sigma, n=400, dt=1 / 60, seed=0):
    rng = np.random.default_rng(seed)
    for k in range(n):
        t = k * dt
        z = np.asarray(omega0) + np.asarray(rate) * t + rng.normal(0, sigma, 2)
        kf.update(z, t)
    return (n - 1) * dt


def test_converges_to_the_true_rate_and_position() -> None:
    kf = ConstantVelocityKalman(accel_psd=0.01, meas_sigma_rad=2e-3)
    rate = np.array([0.5, -0.2])
    t_end = _track(kf, [0.1, 0.2], rate, 2e-3)
    est = kf.predict(t_end)
    assert np.allclose(est.omega_dot, rate, atol=0.02)
    assert np.allclose(est.omega, [0.1, 0.2] + rate * t_end, atol=2e-3)
    # Filtering beats the raw measurement noise on position.
    assert np.sqrt(est.cov[0, 0]) < 2e-3


def test_prediction_is_linear_extrapolation_and_does_not_mutate() -> None:
    kf = ConstantVelocityKalman()
    _track(kf, [0.0, 0.0], [1.0, 0.5], 1e-4, n=100)
    e0 = kf.predict(kf.t_s)
    e1 = kf.predict(kf.t_s + 0.1)
    assert np.allclose(e1.omega, e0.omega + 0.1 * e0.omega_dot, atol=1e-12)
    assert kf.predict(kf.t_s).t_s == e0.t_s
    # Uncertainty grows with the prediction horizon.
    assert e1.cov[0, 0] > e0.cov[0, 0]


def test_outliers_are_gated_and_a_real_jump_is_reacquired() -> None:
    kf = ConstantVelocityKalman(meas_sigma_rad=1e-3, max_rejections=3)
    t = _track(kf, [0.0, 0.0], [0.0, 0.0], 1e-3, n=100)
    assert not kf.update([0.5, 0.5], t + 0.01)
    assert kf.rejections_total == 1
    # The target really moved: after three rejections the filter restarts there.
    assert not kf.update([0.5, 0.5], t + 0.02)
    assert kf.update([0.5, 0.5], t + 0.03)
    assert np.allclose(kf.predict(t + 0.03).omega, [0.5, 0.5])


def test_rejects_old_and_non_finite_measurements() -> None:
    kf = ConstantVelocityKalman()
    kf.update([0.0, 0.0], 1.0)
    assert not kf.update([0.0, 0.0], 0.5)
    assert not kf.update([np.nan, 0.0], 2.0)
    with pytest.raises(RuntimeError):
        ConstantVelocityKalman().predict(0.0)
    with pytest.raises(ValueError, match="accel_psd"):
        ConstantVelocityKalman(accel_psd=-1.0)


@settings(max_examples=50, deadline=None)
@given(
    st.floats(-2, 2),
    st.floats(-2, 2),
    st.floats(1e-4, 1e-2),
    st.integers(0, 2**16),
)
def test_covariance_stays_symmetric_positive_definite(rp, rt, sigma, seed) -> None:
    kf = ConstantVelocityKalman(meas_sigma_rad=sigma)
    _track(kf, [0.0, 0.0], [rp, rt], sigma, n=60, seed=seed)
    P = kf.P
    assert np.allclose(P, P.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(P) > 0)


def _textbook_kalman(zs, ts, q, r, p_rate, gate):
    """The 4-state filter in matrix form, as written in any textbook (F, Q, H, R, Joseph)."""
    x = P = t_prev = None
    out = []
    H = np.hstack([np.eye(2), np.zeros((2, 2))])
    R = np.eye(2) * r * r
    for z, t in zip(zs, ts, strict=True):
        z = np.asarray(z, float)
        if x is None:
            x = np.array([z[0], z[1], 0.0, 0.0])
            P = np.diag([r * r, r * r, p_rate**2, p_rate**2])
            t_prev = t
            out.append((True, x.copy(), P.copy()))
            continue
        dt = t - t_prev
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        G = np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]) * q
        Q = np.zeros((4, 4))
        Q[np.ix_([0, 2], [0, 2])] = G
        Q[np.ix_([1, 3], [1, 3])] = G
        xp, Pp = F @ x, F @ P @ F.T + Q
        S = H @ Pp @ H.T + R
        nu = z - H @ xp
        if nu @ np.linalg.solve(S, nu) > gate**2:
            out.append((False, None, None))
            continue
        K = Pp @ H.T @ np.linalg.inv(S)
        x = xp + K @ nu
        A = np.eye(4) - K @ H
        P = A @ Pp @ A.T + K @ R @ K.T
        t_prev = t
        out.append((True, x.copy(), P.copy()))
    return out


def test_the_per_axis_filter_is_the_textbook_four_state_filter() -> None:
    rng = np.random.default_rng(7)
    q, r, p_rate, gate = 20.0, 1.5e-3, 1.0, 5.0
    ts = np.cumsum(rng.uniform(0.01, 0.03, 300))
    truth = np.stack([0.3 * np.sin(1.3 * ts), 0.2 * np.cos(0.7 * ts)], axis=-1)
    zs = truth + rng.normal(0, r, truth.shape)
    zs[150] += 0.5  # one outlier, gated out by both
    kf = ConstantVelocityKalman(
        accel_psd=q, meas_sigma_rad=r, init_rate_sigma_rad_s=p_rate, gate=gate
    )
    ref = _textbook_kalman(zs, ts, q, r, p_rate, gate)
    accepted = 0
    for z, t, (ok, x, P) in zip(zs, ts, ref, strict=True):
        assert kf.update(z, t) == ok
        if ok:
            accepted += 1
            np.testing.assert_allclose(kf.x, x, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(kf.P, P, rtol=1e-9, atol=1e-15)
    assert accepted == len(ts) - 1
