"""The sub-tick head pose: quantised encoder positions fused with the servos' velocities."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.control.pose_filter import (
    TICK_RAD,
    FilteredPoseHistory,
    QuantizedPoseFilter,
    steady_state_gain,
)

VEL_UNIT_RAD_S = 0.229 * 2.0 * math.pi / 60.0  # one Present Velocity unit (XM430)


def _riccati_gain(q: float, r: float) -> float:
    """The textbook scalar Kalman filter (random walk of variance q, measurement variance r)
    iterated until its gain settles."""
    p, k = r, 1.0
    for _ in range(2_000_000):
        prior = p + q
        k_new = prior / (prior + r)
        p = (1.0 - k_new) * prior
        if abs(k_new - k) < 1e-13 * k_new:
            return k_new
        k = k_new
    raise AssertionError("the Riccati iteration did not settle")


@settings(max_examples=50, deadline=None)
@given(st.floats(1e-6, 1e-2), st.floats(1e-4, 1e-2))
def test_steady_state_gain_is_the_kalman_filters(walk_sigma, quantum) -> None:
    g = steady_state_gain(walk_sigma, quantum)
    assert 0.0 < g < 1.0
    assert g == pytest.approx(_riccati_gain(walk_sigma**2, quantum**2 / 12.0), rel=1e-6)


def test_the_velocity_quantum_gives_a_small_gain() -> None:
    # trapezoid of two readings, each rounded to a velocity unit, over a 5 ms loop period
    walk = VEL_UNIT_RAD_S / math.sqrt(12.0) / math.sqrt(2.0) * 0.005
    assert 0.03 < steady_state_gain(walk) < 0.08


def _shaft(n: int = 2000, dt: float = 0.005):
    """A shaft on a sinusoid (0.3 rad, 0.4 Hz) read as the servo does: the position
    rounded to a tick, the velocity to a Present Velocity unit."""
    t = np.arange(n) * dt + 0.013
    w = 2.0 * math.pi * 0.4
    x = 0.3 * np.sin(w * t) + 0.1
    v = 0.3 * w * np.cos(w * t)
    z = np.round(x / TICK_RAD) * TICK_RAD
    vz = np.round(v / VEL_UNIT_RAD_S) * VEL_UNIT_RAD_S
    return t, x, z, vz


def test_fused_pose_is_finer_than_the_encoder_tick() -> None:
    t, x, z, vz = _shaft()
    f = QuantizedPoseFilter(gain=0.05)
    est = np.array([f.update(ti, [zi], [vi])[0] for ti, zi, vi in zip(t, z, vz, strict=True)])
    raw = np.sqrt(np.mean((z[200:] - x[200:]) ** 2))
    fused = np.sqrt(np.mean((est[200:] - x[200:]) ** 2))
    assert raw == pytest.approx(TICK_RAD / math.sqrt(12.0), rel=0.15)  # rounding: Δ/√12
    assert fused < 0.5 * raw  # 0.37 here: the velocity rounding drifts slowly
    assert f.resets == 0


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-3, 3), st.floats(-5, 5)), min_size=1, max_size=60))
def test_gain_one_hands_the_readings_through(readings) -> None:
    f = QuantizedPoseFilter(gain=1.0)
    for k, (z, v) in enumerate(readings):
        assert f.update(0.005 * (k + 1), [z, -z], [v, 0.0]) == [z, -z]


@settings(max_examples=30, deadline=None)
@given(
    st.floats(0.01, 0.9),
    st.lists(st.tuples(st.floats(-0.02, 0.02), st.floats(-6, 6)), min_size=2, max_size=80),
)
def test_the_estimate_never_strays_from_the_readings(gain, steps) -> None:
    f = QuantizedPoseFilter(gain=gain)
    z = 0.0
    for k, (dz, v) in enumerate(steps):
        z += dz
        (x,) = f.update(0.005 * (k + 1), [z], [v])
        assert abs(x - z) <= f.reset_rad + 1e-12


def test_a_jump_or_a_gap_restarts_at_the_reading() -> None:
    f = QuantizedPoseFilter(gain=0.05)
    f.update(0.0, [0.0], [0.0])
    f.update(0.005, [TICK_RAD], [0.0])
    assert f.update(0.010, [0.1], [0.0]) == [0.1]  # further than reset_rad: restart
    assert f.resets == 1
    assert f.update(0.5, [0.2], [0.0]) == [0.2]  # a gap longer than max_gap_s
    assert f.resets == 2
    assert f.update(
        0.505,
        [0.2],
        [0.0],
    ) == [0.2]  # at rest on the reading: stays


def test_validation() -> None:
    for bad in (0.0, -0.1, 1.5, math.nan):
        with pytest.raises(ValueError, match="gain"):
            QuantizedPoseFilter(gain=bad)
    with pytest.raises(ValueError, match="reset_rad"):
        QuantizedPoseFilter(gain=0.5, reset_rad=0.0)
    with pytest.raises(ValueError, match="walk_sigma"):
        steady_state_gain(-1.0)


def test_history_keeps_the_fused_pose_and_restores_exactly() -> None:
    t, x, z, vz = _shaft(n=400)
    hist = FilteredPoseHistory(QuantizedPoseFilter(gain=0.05), horizon_s=5.0)
    f = QuantizedPoseFilter(gain=0.05)
    for ti, zi, vi in zip(t[:300], z[:300], vz[:300], strict=True):
        hist.add(ti, [zi], [vi])
        f.update(ti, [zi], [vi])
    q_mid, _ = hist.at(0.5 * (t[100] + t[101]))
    s100, s101 = hist.samples()[100][1][0], hist.samples()[101][1][0]
    assert q_mid[0] == pytest.approx(0.5 * (s100 + s101))
    assert hist.samples()[-1][1][0] == pytest.approx(f._x[0])
    # a snapshot put back into a new history continues exactly as the original does
    copy = FilteredPoseHistory(QuantizedPoseFilter(gain=0.05), horizon_s=5.0)
    for ts, q, v in hist.samples():
        copy.restore(ts, q, v)
    for ti, zi, vi in zip(t[300:], z[300:], vz[300:], strict=True):
        hist.add(ti, [zi], [vi])
        copy.add(ti, [zi], [vi])
    assert [s[1][0] for s in copy.samples()] == [s[1][0] for s in hist.samples()]


def test_the_velocities_kept_are_the_readings_of_any_type() -> None:
    # A float64 row is copied, anything else converted: the same float64 values either way,
    # and never the caller's own array.
    from foveate.control.pose_filter import FilteredPoseHistory, QuantizedPoseFilter

    kinds = [
        np.array([0.25, -0.125]),
        np.array([0.25, -0.125], dtype=np.float32),
        [0.25, -0.125],
        np.array([[0.25, -0.125]]),
    ]
    for i, v in enumerate(kinds):
        hist = FilteredPoseHistory(QuantizedPoseFilter(0.5))
        hist.add(1.0, np.array([0.1, 0.2]), v)
        ((_, _, kept),) = hist.samples()
        assert kept.dtype == np.float64 and kept.shape == (2,), i
        assert kept.tolist() == [0.25, -0.125]
        if isinstance(v, np.ndarray):
            assert not np.shares_memory(kept, v)
