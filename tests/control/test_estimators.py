"""The constant-velocity Kalman filter, checked against the motion it models."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.control.estimators import (
    ConstantAccelerationKalman,
    ConstantVelocityKalman,
    Estimate,
    InteractingMultipleModelKalman,
    MotionModel,
    SmoothedAccelerationKalman,
    make_estimator,
)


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


def _textbook_ca_axis(zs, ts, q, r, p_rate, p_accel):
    """One axis of the constant-acceleration filter in matrix form; Q integrated from its
    definition ``∫ e^{Aτ} G q Gᵀ e^{Aᵀτ} dτ`` (white jerk into the third state)."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    G = np.array([[0.0], [0.0], [1.0]])

    def phi(t):  # e^{At}: A is nilpotent
        return np.eye(3) + A * t + A @ A * t * t / 2.0

    def Q(dt):  # the integrand is a polynomial of degree 4: Gauss-Legendre is exact
        nodes, weights = np.polynomial.legendre.leggauss(4)
        taus = 0.5 * dt * (nodes + 1.0)
        return (
            sum(w * phi(u) @ G @ G.T @ phi(u).T for u, w in zip(taus, weights, strict=True))
            * q
            * dt
            / 2
        )

    x = np.array([zs[0], 0.0, 0.0])
    P = np.diag([r * r, p_rate**2, p_accel**2])
    H = np.array([[1.0, 0.0, 0.0]])
    out = [(x.copy(), P.copy())]
    for z, t0, t1 in zip(zs[1:], ts[:-1], ts[1:], strict=True):
        F = phi(t1 - t0)
        x, P = F @ x, F @ P @ F.T + Q(t1 - t0)
        S = float((H @ P @ H.T)[0, 0]) + r * r
        K = P @ H.T / S
        x = x + (K * (z - x[0])).ravel()
        P = (np.eye(3) - K @ H) @ P
        out.append((x.copy(), P.copy()))
    return out


def test_the_constant_acceleration_filter_is_the_textbook_filter() -> None:
    rng = np.random.default_rng(3)
    q, r, p_rate, p_accel = 500.0, 1e-3, 1.0, 5.0
    ts = np.cumsum(rng.uniform(0.01, 0.03, 120))
    truth = np.stack([0.3 * np.sin(1.3 * ts), 0.2 * np.cos(0.7 * ts)], axis=-1)
    zs = truth + rng.normal(0, r, truth.shape)
    kf = ConstantAccelerationKalman(
        jerk_psd=q, meas_sigma_rad=r, init_rate_sigma_rad_s=p_rate, init_accel_sigma_rad_s2=p_accel
    )
    for axis in (0, 1):
        ref = _textbook_ca_axis(zs[:, axis], ts, q, r, p_rate, p_accel)
        kf.t_s = None
        for z, t, (x, P) in zip(zs, ts, ref, strict=True):
            assert kf.update(z, t)
            got_x, got_P = kf.axis(axis)
            np.testing.assert_allclose(got_x, x, rtol=1e-6, atol=1e-9)
            np.testing.assert_allclose(got_P, P, rtol=1e-5, atol=1e-12)


def test_constant_acceleration_has_no_lag_where_constant_velocity_lags() -> None:
    """A target accelerating uniformly: the constant-acceleration model predicts it without
    bias; the constant-velocity one trails (its rate lags by about a·τ)."""
    accel = np.array([2.0, -1.0])  # rad/s²
    cv = ConstantVelocityKalman(accel_psd=20.0, meas_sigma_rad=1e-4)
    ca = ConstantAccelerationKalman(jerk_psd=400.0, meas_sigma_rad=1e-4)
    dt = 1 / 60
    for k in range(120):
        t = k * dt
        z = 0.5 * accel * t * t
        cv.update(z, t)
        ca.update(z, t)
    t_end = 119 * dt + 0.03
    want = 0.5 * accel * t_end**2
    assert np.allclose(ca.predict(t_end).omega, want, atol=1e-5)
    assert np.allclose(ca.predict(t_end).omega_dot, accel * t_end, atol=1e-3)
    assert np.max(np.abs(cv.predict(t_end).omega_dot - accel * t_end)) > 0.05


def test_make_estimator_builds_each_model() -> None:
    cv = make_estimator("constant_velocity", accel_psd=7.0, jerk_psd=9.0, meas_sigma_rad=1e-3)
    ca = make_estimator(
        MotionModel.CONSTANT_ACCELERATION, accel_psd=7.0, jerk_psd=9.0, meas_sigma_rad=1e-3
    )
    assert isinstance(cv, ConstantVelocityKalman) and cv.q == 7.0
    assert isinstance(ca, ConstantAccelerationKalman) and ca.q == 9.0
    imm = make_estimator("imm", accel_psd=7.0, jerk_psd=9.0, meas_sigma_rad=1e-3)
    assert isinstance(imm, InteractingMultipleModelKalman)
    assert (imm.q, imm.q_jerk) == (7.0, 9.0)
    with pytest.raises(ValueError):
        make_estimator("singer", accel_psd=1.0, jerk_psd=1.0, meas_sigma_rad=1e-3)
    with pytest.raises(ValueError, match="jerk_psd"):
        ConstantAccelerationKalman(jerk_psd=0.0)


def test_estimate_covariance_is_built_on_demand_and_read_only() -> None:
    kf = ConstantVelocityKalman()
    kf.update([0.1, 0.2], 0.0)
    est = kf.predict(0.01)
    assert est.cov.shape == (4, 4) and est.cov is est.cov  # built once
    np.testing.assert_allclose(est.cov, kf.predict(0.01).cov)
    with pytest.raises(AttributeError):
        est.t_s = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        Estimate(0.0, np.zeros(2), np.zeros(2))


def test_constant_acceleration_state_round_trips_through_x_and_p() -> None:
    kf = ConstantAccelerationKalman()
    for k in range(30):
        kf.update([0.01 * k * k / 100, -0.02 * k / 10], k / 60)
    other = ConstantAccelerationKalman()
    other.update([0.0, 0.0], 0.0)
    other.x, other.P, other.t_s = kf.x, kf.P, kf.t_s
    assert kf.x.shape == (6,) and kf.P.shape == (6, 6)
    np.testing.assert_array_equal(other.predict(1.0).omega, kf.predict(1.0).omega)
    np.testing.assert_array_equal(other.P, kf.P)
    assert np.all(np.linalg.eigvalsh(kf.P) > 0)


def test_imm_follows_an_accelerating_target_with_the_acceleration_model() -> None:
    """A target accelerating uniformly: only the constant-acceleration model explains it
    (the constant-velocity one trails); the IMM gives it the weight and predicts it
    without the lag."""
    accel = np.array([2.0, -1.0])
    imm = InteractingMultipleModelKalman(accel_psd=5.0, jerk_psd=100.0, meas_sigma_rad=1e-4)
    cv = ConstantVelocityKalman(accel_psd=5.0, meas_sigma_rad=1e-4)
    dt = 1 / 60
    for k in range(120):
        z = 0.5 * accel * (k * dt) ** 2
        imm.update(z, k * dt)
        cv.update(z, k * dt)
    t_end = 119 * dt + 0.03
    for mu_cv, mu_ca in imm.model_probabilities:
        assert mu_ca > 0.9 and abs(mu_cv + mu_ca - 1.0) < 1e-12
    want = accel * t_end
    err_imm = np.max(np.abs(imm.predict(t_end).omega_dot - want))
    err_cv = np.max(np.abs(cv.predict(t_end).omega_dot - want))
    assert err_imm < 0.01 < err_cv


def test_imm_prefers_constant_velocity_for_a_target_at_rest() -> None:
    """A still target: both models explain it, the tighter one (constant velocity at low
    acceleration noise) wins, and the probabilities stay a distribution."""
    imm = InteractingMultipleModelKalman(accel_psd=0.01, jerk_psd=1e4, meas_sigma_rad=1e-3)
    rng = np.random.default_rng(2)
    for k in range(300):
        imm.update(np.array([0.2, -0.1]) + rng.normal(0, 1e-3, 2), k / 60)
    for mu_cv, mu_ca in imm.model_probabilities:
        assert mu_cv > 0.5 and abs(mu_cv + mu_ca - 1.0) < 1e-12
    est = imm.predict(300 / 60)
    assert np.allclose(est.omega, [0.2, -0.1], atol=3e-3)
    assert np.all(np.linalg.eigvalsh(imm.P) > 0)


def test_imm_gates_outliers_and_reacquires() -> None:
    imm = InteractingMultipleModelKalman(meas_sigma_rad=1e-3)
    for k in range(100):
        imm.update([0.0, 0.0], k / 60)
    t = 99 / 60
    assert not imm.update([0.5, 0.5], t + 0.01)
    assert not imm.update([0.5, 0.5], t + 0.02)
    assert imm.update([0.5, 0.5], t + 0.03)
    assert np.allclose(imm.predict(t + 0.03).omega, [0.5, 0.5])


def test_a_coasting_prediction_keeps_the_rate_after_the_acceleration_horizon() -> None:
    accel = np.array([2.0, -1.0])
    for kf in (
        ConstantAccelerationKalman(jerk_psd=100.0, meas_sigma_rad=1e-4),
        InteractingMultipleModelKalman(accel_psd=5.0, jerk_psd=100.0, meas_sigma_rad=1e-4),
    ):
        for k in range(120):
            kf.update(0.5 * accel * (k / 60) ** 2, k / 60)
        t0, h = kf.t_s, kf.accel_horizon_s
        near, at_h, far = kf.predict(t0 + 0.05), kf.predict(t0 + h), kf.predict(t0 + 0.5)
        assert np.allclose(near.omega, 0.5 * accel * (t0 + 0.05) ** 2, atol=1e-4)
        np.testing.assert_allclose(far.omega, at_h.omega + (0.5 - h) * at_h.omega_dot)
        assert far.cov[0, 0] > at_h.cov[0, 0]


# -- the constant-velocity filter with a smoothed acceleration in its predictions --------


def _feed(kfs, angle, n=240, dt=1 / 30, sigma=0.0, seed=0):
    """Measurements of ``angle(t)`` (two axes) at 1/dt Hz into every filter of ``kfs``."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        t = k * dt
        z = np.asarray(angle(t)) + rng.normal(0.0, sigma, 2) if sigma else np.asarray(angle(t))
        for kf in kfs:
            kf.update(z, t)
    return (n - 1) * dt


def test_smoothed_acceleration_predicts_a_turning_target() -> None:
    a = np.array([1.5, -0.8])  # rad/s², a target that turns steadily

    def angle(t):
        return np.array([0.1, 0.2]) + np.array([0.3, 0.1]) * t + 0.5 * a * t * t

    cv = ConstantVelocityKalman(accel_psd=20.0, meas_sigma_rad=1e-3)
    sa = SmoothedAccelerationKalman(0.15, accel_psd=20.0, meas_sigma_rad=1e-3)
    t = _feed([cv, sa], angle)
    assert np.allclose(sa.x[4:], a, rtol=0.02)
    tau = 0.05  # latency + frame period at 30 fps
    truth = angle(t + tau)
    err_cv = np.abs(cv.predict(t + tau).omega - truth)
    err_sa = np.abs(sa.predict(t + tau).omega - truth)
    assert np.all(err_sa < 0.3 * err_cv)
    rate_truth = np.array([0.3, 0.1]) + a * (t + tau)
    assert np.all(
        np.abs(sa.predict(t + tau).omega_dot - rate_truth)
        < 0.3 * np.abs(cv.predict(t + tau).omega_dot - rate_truth)
    )


def test_smoothed_acceleration_leaves_the_filter_itself_alone() -> None:
    def angle(t):
        return np.array([0.4 * np.sin(2.0 * t), 0.1 * t])

    cv = ConstantVelocityKalman(accel_psd=20.0, meas_sigma_rad=1e-3)
    sa = SmoothedAccelerationKalman(0.15, accel_psd=20.0, meas_sigma_rad=1e-3)
    _feed([cv, sa], angle, sigma=1e-3, n=100)
    assert np.array_equal(sa.x[:4], cv.x)
    assert np.array_equal(sa.P, cv.P)
    assert sa.predict(sa.t_s).omega.tolist() == cv.predict(cv.t_s).omega.tolist()


def test_steady_motion_has_no_acceleration_and_acquisition_is_not_one() -> None:
    sa = SmoothedAccelerationKalman(0.15, accel_psd=20.0, meas_sigma_rad=1e-3)
    sa.update([0.0, 0.0], 0.0)
    sa.update([0.02, -0.01], 1 / 30)  # the first rate: from nothing to 0.6 rad/s
    assert sa.x[4:].tolist() == [0.0, 0.0]
    _feed([sa], lambda t: np.array([0.6, -0.3]) * t, n=200)
    assert np.all(np.abs(sa.x[4:]) < 1e-3)


def test_the_acceleration_acts_for_the_horizon_only() -> None:
    sa = SmoothedAccelerationKalman(0.15, accel_psd=20.0, meas_sigma_rad=1e-3)
    t = _feed([sa], lambda t: np.array([0.5 * t * t, 0.0]))
    h = sa.accel_horizon_s
    e1, e2, e3 = (sa.predict(t + h + d) for d in (0.1, 0.2, 0.3))
    # beyond the horizon the prediction is a line at the rate reached at the horizon
    assert np.allclose(e3.omega - e2.omega, e2.omega - e1.omega, atol=1e-12)
    assert np.allclose(e1.omega_dot, e3.omega_dot)
    assert np.allclose(e1.omega_dot, sa.x[2:4] + sa.x[4:] * h)
    # a filter restored from its state predicts the same
    copy = SmoothedAccelerationKalman(0.15, accel_psd=20.0, meas_sigma_rad=1e-3)
    copy.x, copy.P, copy.t_s = sa.x, sa.P, sa.t_s
    assert copy.predict(t + 0.04).omega.tolist() == sa.predict(t + 0.04).omega.tolist()


def test_make_estimator_builds_it_when_asked() -> None:
    kw = {"accel_psd": 20.0, "jerk_psd": 100.0, "meas_sigma_rad": 1e-3}
    assert type(make_estimator("constant_velocity", **kw)) is ConstantVelocityKalman
    sa = make_estimator("constant_velocity", accel_smoothing_s=0.2, **kw)
    assert isinstance(sa, SmoothedAccelerationKalman) and sa.smoothing_s == 0.2
    with pytest.raises(ValueError, match="smoothing_s"):
        SmoothedAccelerationKalman(0.0)


def test_a_restored_smoothed_filter_continues_exactly() -> None:
    def angle(t):
        return np.array([0.3 * np.sin(1.5 * t), 0.05 * t * t])

    for n in (1, 2, 60):  # right after acquisition, after the first rate, in pursuit
        sa = SmoothedAccelerationKalman(0.15, accel_psd=20.0, meas_sigma_rad=1e-3)
        _feed([sa], angle, n=n)
        copy = SmoothedAccelerationKalman(0.15, accel_psd=20.0, meas_sigma_rad=1e-3)
        copy.x, copy.P, copy.t_s = sa.x, sa.P, sa.t_s
        for k in range(n, n + 20):
            z = angle(k / 30)
            sa.update(z, k / 30)
            copy.update(z, k / 30)
        assert copy.x.tolist() == sa.x.tolist()
