"""The head's pose over time (``foveate.control.pose_history``): the pose at a frame's
exposure time, interpolated from timestamped encoder samples."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.control.pose_history import PoseHistory

EXAMPLES = 200


def filled(
    times: list[float], horizon_s: float = 10.0, max_extrapolation_s: float = 0.05
) -> PoseHistory:
    """Samples of q(t) = (t, -2t), q̇ = (1, -2)."""
    h = PoseHistory(horizon_s=horizon_s, max_extrapolation_s=max_extrapolation_s)
    for t in times:
        h.add(t, [t, -2 * t], [1.0, -2.0])
    return h


def test_empty_history() -> None:
    h = PoseHistory()
    assert len(h) == 0 and h.oldest_s is None and h.newest_s is None
    assert h.at(0.0) is None
    with pytest.raises(LookupError):
        h.held(0.0)


def test_interpolates_between_samples_at_the_exposure_time() -> None:
    h = PoseHistory()
    h.add(1.0, [0.0, 1.0], [0.0, 0.0])
    h.add(1.1, [0.2, 0.8], [2.0, -2.0])
    h.add(1.3, [0.2, 0.2], [0.0, 0.0])
    out = h.at(1.025)
    assert out is not None
    q, v = out
    np.testing.assert_allclose(q, [0.05, 0.95], atol=1e-12)
    np.testing.assert_allclose(v, [0.5, -0.5], atol=1e-12)
    out = h.at(1.2)
    assert out is not None
    np.testing.assert_allclose(out[0], [0.2, 0.5], atol=1e-12)
    np.testing.assert_allclose(out[1], [1.0, -1.0], atol=1e-12)
    # Exactly on a sample: that sample.
    for t, q_want in ((1.0, [0.0, 1.0]), (1.1, [0.2, 0.8]), (1.3, [0.2, 0.2])):
        out = h.at(t)
        assert out is not None
        np.testing.assert_allclose(out[0], q_want, atol=1e-12)


def test_extrapolates_a_little_beyond_the_newest_sample_with_its_rate() -> None:
    # Binary fractions, so that "at the limit" is exact.
    h = filled([1.0, 1.0625, 1.125], max_extrapolation_s=0.0625)
    out = h.at(1.125 + 0.03125)
    assert out is not None
    np.testing.assert_allclose(out[0], [1.15625, -2.3125], atol=1e-12)
    np.testing.assert_allclose(out[1], [1.0, -2.0])
    assert h.at(1.1875) is not None  # at the limit
    assert h.at(1.1875 + 1e-9) is None  # beyond it


def test_no_extrapolation_when_the_limit_is_zero() -> None:
    h = filled([1.0, 2.0], max_extrapolation_s=0.0)
    assert h.at(2.0) is not None
    assert h.at(2.0 + 1e-9) is None


def test_none_before_the_oldest_sample() -> None:
    h = filled([1.0, 1.5])
    assert h.at(1.0 - 1e-9) is None
    assert h.at(0.0) is None
    assert h.at(1.0) is not None


def test_a_single_sample() -> None:
    h = PoseHistory()
    h.add(5.0, [0.1, 0.2], [1.0, 0.0])
    out = h.at(5.0)
    assert out is not None
    np.testing.assert_allclose(out[0], [0.1, 0.2])
    out = h.at(5.01)
    assert out is not None
    np.testing.assert_allclose(out[0], [0.11, 0.2])
    assert h.at(4.99) is None
    np.testing.assert_allclose(h.held(0.0), [0.1, 0.2])
    np.testing.assert_allclose(h.held(100.0), [0.1, 0.2])


def test_default_rate_is_zero() -> None:
    h = PoseHistory()
    h.add(1.0, [0.3])
    out = h.at(1.04)
    assert out is not None
    np.testing.assert_array_equal(out[0], [0.3])
    np.testing.assert_array_equal(out[1], [0.0])


def test_forgets_samples_beyond_the_horizon() -> None:
    h = PoseHistory(horizon_s=1.0)
    for k in range(31):
        h.add(k * 0.1, [k * 0.1])
    assert h.newest_s == pytest.approx(3.0)
    # Kept: samples not older than newest - horizon.
    assert h.oldest_s is not None and 2.0 - 1e-9 <= h.oldest_s <= 2.0 + 1e-9
    assert len(h) in (10, 11)
    assert h.at(1.9) is None
    out = h.at(2.05)
    assert out is not None
    np.testing.assert_allclose(out[0], [2.05], atol=1e-12)


def test_a_sample_exactly_at_the_horizon_is_kept() -> None:
    h = PoseHistory(horizon_s=0.5)
    h.add(1.0, [1.0])
    h.add(1.5, [2.0])
    assert h.oldest_s == 1.0 and len(h) == 2
    h.add(1.5 + 1e-9, [2.0])
    assert h.oldest_s == 1.5


def test_out_of_order_and_repeated_samples_are_ignored() -> None:
    h = PoseHistory()
    h.add(1.0, [0.0])
    h.add(2.0, [1.0])
    h.add(1.5, [100.0])  # older than the newest: ignored
    h.add(2.0, [-100.0])  # not newer: ignored
    assert len(h) == 2 and h.newest_s == 2.0
    out = h.at(1.5)
    assert out is not None
    np.testing.assert_allclose(out[0], [0.5])
    out = h.at(2.0)
    assert out is not None
    np.testing.assert_allclose(out[0], [1.0])


def test_held_interpolates_inside_and_holds_outside() -> None:
    h = filled([1.0, 1.1, 1.2])
    np.testing.assert_allclose(h.held(1.05), [1.05, -2.1], atol=1e-12)
    np.testing.assert_allclose(h.held(0.5), [1.0, -2.0])  # before: the oldest pose
    np.testing.assert_allclose(h.held(9.0), [1.2, -2.4])  # after: the newest, no rate
    np.testing.assert_allclose(h.held(1.2), [1.2, -2.4])


def test_returned_poses_are_copies() -> None:
    h = PoseHistory()
    src = np.array([0.1, 0.2])
    h.add(1.0, src, [0.0, 0.0])
    h.add(2.0, [0.3, 0.4])
    src[:] = 9.0  # the caller's array is not kept
    for t in (1.0, 1.5, 2.0):
        out = h.at(t)
        assert out is not None
        out[0][:] = -1.0
        out[1][:] = -1.0
        h.held(t)[:] = -1.0
    out = h.at(1.0)
    assert out is not None
    np.testing.assert_allclose(out[0], [0.1, 0.2])
    np.testing.assert_allclose(h.held(5.0), [0.3, 0.4])
    np.testing.assert_allclose(h.held(0.0), [0.1, 0.2])


@pytest.mark.parametrize(("horizon", "extra"), [(0.0, 0.05), (-1.0, 0.05), (1.0, -0.01)])
def test_invalid_parameters(horizon: float, extra: float) -> None:
    with pytest.raises(ValueError):
        PoseHistory(horizon_s=horizon, max_extrapolation_s=extra)


def test_a_writer_and_readers_on_other_threads() -> None:
    h = PoseHistory(horizon_s=0.05)
    errors: list[str] = []
    stop = threading.Event()

    def reader() -> None:
        while not stop.is_set():
            newest = h.newest_s
            if newest is None:
                continue
            out = h.at(newest - 0.01)
            if out is not None and not np.allclose(out[0], [newest - 0.01], atol=1e-6):
                errors.append(f"{newest}: {out[0]}")

    threads = [threading.Thread(target=reader) for _ in range(2)]
    for th in threads:
        th.start()
    try:
        for k in range(5000):
            t = k * 1e-3
            h.add(t, [t])
    finally:
        stop.set()
        for th in threads:
            th.join()
    assert errors == []


# --- properties -----------------------------------------------------------------------


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(
    st.lists(st.floats(0.0, 100.0), min_size=2, max_size=40, unique=True),
    st.floats(-5.0, 5.0),
    st.floats(-5.0, 5.0),
    st.floats(0.0, 1.0),
)
def test_samples_of_a_line_interpolate_to_the_line(
    times: list[float], a: float, b: float, frac: float
) -> None:
    times = sorted(times)
    h = PoseHistory(horizon_s=1000.0)
    for t in times:
        h.add(t, [a + b * t], [b])
    t_q = times[0] + frac * (times[-1] - times[0])
    out = h.at(t_q)
    assert out is not None
    assert out[0][0] == pytest.approx(a + b * t_q, abs=1e-9)
    assert out[1][0] == pytest.approx(b, abs=1e-12)
    assert h.held(t_q)[0] == pytest.approx(a + b * t_q, abs=1e-9)


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(
    st.lists(st.floats(0.0, 10.0), min_size=1, max_size=30),
    st.floats(-1.0, 12.0),
)
def test_never_answers_outside_the_span_plus_extrapolation(times: list[float], t_q: float) -> None:
    h = PoseHistory(horizon_s=1000.0, max_extrapolation_s=0.05)
    for t in times:  # in any order: out-of-order ones are dropped
        h.add(t, [t])
    kept = sorted({t for i, t in enumerate(times) if all(t > u for u in times[:i])})
    assert h.oldest_s == kept[0] and h.newest_s == kept[-1] and len(h) == len(kept)
    out = h.at(t_q)
    inside = kept[0] <= t_q <= kept[-1] + 0.05
    assert (out is not None) == inside
    if out is not None and t_q <= kept[-1]:
        lo, hi = min(kept[0], kept[-1]), kept[-1]
        assert lo - 1e-9 <= out[0][0] <= hi + 1e-9  # a convex combination of samples


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-5, 5), st.floats(-5, 5)),
        min_size=2,
        max_size=8,
    ),
    st.floats(0.0, 1.0),
)
def test_interpolation_is_the_array_formula_exactly(
    rows: list[tuple[float, float, float, float]], frac: float
) -> None:
    """The pose between samples is ``(1 - w) q_lo + w q_hi`` and beyond the newest
    ``q + v dt``, to the last bit of the array arithmetic (on each axis's floats)."""
    h = PoseHistory(max_extrapolation_s=0.05)
    for k, (a, b, va, vb) in enumerate(rows):
        h.add(0.01 * k, [a, b], [va, vb])
    span = 0.01 * (len(rows) - 1)
    t = frac * span
    q, v = h.at(t)  # type: ignore[misc]
    lo = min(int(t / 0.01), len(rows) - 2)
    while lo + 1 < len(rows) - 1 and 0.01 * (lo + 1) <= t:
        lo += 1
    while lo > 0 and 0.01 * lo > t:
        lo -= 1
    samples = h.samples()
    (t0, q0, v0), (t1, q1, v1) = samples[lo], samples[lo + 1]
    if t >= samples[-1][0]:
        tn, qn, vn = samples[-1]
        assert q.tolist() == (qn + vn * (t - tn)).tolist()
        assert v.tolist() == vn.tolist()
    else:
        w = (t - t0) / (t1 - t0)
        assert q.tolist() == ((1.0 - w) * q0 + w * q1).tolist()
        assert v.tolist() == ((1.0 - w) * v0 + w * v1).tolist()
        assert h.held(t).tolist() == q.tolist()
    t_ex = span + 0.03
    q_ex, v_ex = h.at(t_ex)  # type: ignore[misc]
    tn, qn, vn = samples[-1]
    assert q_ex.tolist() == (qn + vn * (t_ex - tn)).tolist()
    assert v_ex.tolist() == vn.tolist()
