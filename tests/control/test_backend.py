"""The scalar / array dispatch of the closed-form laws (``foveate.control._backend``).

A single pair takes the scalar path (Python floats, :data:`M`); its fast conversion of a
float64 array must give exactly the floats of the general conversion, and anything that
is not one pair per argument must take the array path.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.control import pan_tilt as pt
from foveate.control._backend import M, N, blocked, pairs

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
anything = st.floats(allow_nan=True, allow_infinity=True)


def _general(*args: object) -> tuple[float, ...]:
    """The components as the general path converts them: ``float(a[0]), float(a[1])``."""
    out: list[float] = []
    for a in args:
        arr = np.asarray(a, dtype=float)
        out += [float(arr[0]), float(arr[1])]
    return tuple(out)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(anything, anything), min_size=1, max_size=5))
def test_a_float64_pair_per_argument_gives_the_same_floats(
    values: list[tuple[float, float]],
) -> None:
    args = [np.array(v, dtype=float) for v in values]
    ns, comps = pairs(*args)
    assert ns is M
    assert all(type(c) is float for c in comps)
    want = _general(*args)
    assert len(comps) == len(want)
    for got, exp in zip(comps, want, strict=True):
        assert (math.isnan(got) and math.isnan(exp)) or got == exp
        assert math.copysign(1.0, got) == math.copysign(1.0, exp)  # -0.0 stays -0.0


@settings(max_examples=100, deadline=None)
@given(finite, finite, finite, finite)
def test_other_single_pairs_take_the_scalar_path_too(
    a: float, b: float, c: float, d: float
) -> None:
    """Lists, integer arrays, float32 and non-contiguous views: the general conversion."""
    cases = [
        ([a, b], (c, d)),
        (np.array([a, b], dtype=np.float32), np.array([c, d])),
        (np.array([[a, 0.0], [b, 0.0]])[:, 0], np.array([c, d])),
        (np.array([int(a), int(b)]), np.array([c, d])),
    ]
    for x, y in cases:
        ns, comps = pairs(x, y)
        assert ns is M
        assert comps == _general(x, y)
        assert all(type(v) is float for v in comps)


def test_arrays_of_pairs_take_the_array_path() -> None:
    ns, comps = pairs(np.zeros((3, 2)), np.ones(2))
    assert ns is N
    assert [c.shape for c in comps] == [(3,)] * 4
    np.testing.assert_array_equal(comps[2], np.ones(3))


@pytest.mark.parametrize("bad", [np.zeros(3), np.float64(1.0), np.zeros((2, 3))])
def test_a_non_pair_is_refused(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="shape"):
        pairs(np.zeros(2), bad)


def test_blocked_calls_a_single_point_directly() -> None:
    seen: list[tuple[object, ...]] = []

    @blocked
    def law(x: object, y: object = None) -> object:
        seen.append((x, y))
        return x

    x = np.array([0.1, 0.2])
    assert law(x, None) is x  # no conversion, no copy
    assert seen == [(x, None)]


@settings(max_examples=50, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-3, 3), st.floats(-1.2, 1.2)),
        min_size=1,
        max_size=4,
    )
)
def test_the_scalar_path_is_the_array_path(rows: list[tuple[float, float, float, float]]) -> None:
    """The laws on one pair (scalar path, :mod:`math`) and on a batch (array path, numpy)
    agree to round-off (the two libraries' transcendental functions may differ in the last
    bit)."""
    data = np.array(rows)
    x, th = data[:, :2], data[:, 2:]
    batch = pt.target_angles(x, th)
    for k in range(len(rows)):
        np.testing.assert_allclose(pt.target_angles(x[k], th[k]), batch[k], rtol=1e-12, atol=1e-15)
