"""Scalar / array dispatch for the closed-form laws.

The laws are written once, on components, against a tiny math namespace. A single point
(the tracking loop's case) is evaluated with :mod:`math` on Python floats, which is an
order of magnitude faster than numpy on length-2 arrays; anything larger is evaluated with
numpy, broadcasting over leading dimensions.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.types import FloatArray

#: Scalar namespace (Python floats).
M = SimpleNamespace(
    sin=math.sin,
    cos=math.cos,
    tan=math.tan,
    atan=math.atan,
    atan2=math.atan2,
    sqrt=math.sqrt,
    hypot=math.hypot,
)
#: Array namespace (numpy, broadcasting).
N = SimpleNamespace(
    sin=np.sin,
    cos=np.cos,
    tan=np.tan,
    atan=np.arctan,
    atan2=np.arctan2,
    sqrt=np.sqrt,
    hypot=lambda a, b: np.sqrt(a * a + b * b),  # 2-3x faster than np.hypot; inputs are O(1)
)


_PAIR = (2,)
_F64 = np.dtype(np.float64)


def pairs(*args: ArrayLike) -> tuple[Any, tuple[Any, ...]]:
    """Split ``(..., 2)`` arguments into components.

    Returns ``(namespace, components)`` where components are ``a0, a1, b0, b1, …``.
    When every argument is a single pair, the components are Python floats and the
    namespace is :data:`M`; otherwise they are broadcast numpy arrays and the namespace
    is :data:`N`.
    """
    out: list[Any] = []
    for a in args:
        # The loop's case, a float64 array of one pair: its two Python floats in one call
        # (the same values ``float(a[0]), float(a[1])`` give).
        if type(a) is not np.ndarray or a.shape != _PAIR or a.dtype is not _F64:
            break
        out += a.tolist()
    else:
        return M, tuple(out)
    arrays = [np.asarray(a, dtype=float) for a in args]
    for a in arrays:
        if a.ndim == 0 or a.shape[-1] != 2:
            raise ValueError(f"expected an array of shape (..., 2), got shape {a.shape}")
    if all(a.ndim == 1 for a in arrays):
        out = []
        for a in arrays:
            out += [float(a[0]), float(a[1])]
        return M, tuple(out)
    comps: list[FloatArray] = []
    for a in arrays:
        comps += [np.ascontiguousarray(a[..., 0]), np.ascontiguousarray(a[..., 1])]
    return N, tuple(np.broadcast_arrays(*comps))


def pack(ns: Any, a: Any, b: Any) -> FloatArray:
    """Stack two components into a ``(..., 2)`` array."""
    if ns is M:
        return np.array((a, b))
    return np.stack(np.broadcast_arrays(np.asarray(a, dtype=float), b), axis=-1)


def pack_matrix(ns: Any, a: Any, b: Any, c: Any, d: Any) -> FloatArray:
    """Stack four components into ``(..., 2, 2)`` matrices ``[[a, b], [c, d]]``."""
    if ns is M:
        return np.array(((a, b), (c, d)))
    a, b, c, d = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (a, b, c, d)))
    return np.stack((np.stack((a, b), axis=-1), np.stack((c, d), axis=-1)), axis=-2)


def any_true(ns: Any, mask: Any) -> bool:
    """``True`` if a scalar or array condition holds anywhere."""
    return bool(mask) if ns is M else bool(np.any(mask))


def wrap_angle(a: Any) -> Any:
    """Wrap angles to ``(-pi, pi]`` (scalar or array)."""
    if isinstance(a, float):
        r = math.remainder(a, 2.0 * math.pi)
        return math.pi if r == -math.pi else r
    w = np.remainder(np.asarray(a) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


#: Points per block when a law is evaluated on a large array (keeps temporaries in cache).
BLOCK_POINTS = 32_768

F = TypeVar("F", bound=Callable[..., Any])


def blocked(fn: F) -> F:
    """Evaluate a law of ``(..., 2)`` arguments block by block on large inputs.

    Every positional argument (``None`` excepted) must be a ``(..., 2)`` array; they are
    broadcast together, flattened and processed :data:`BLOCK_POINTS` points at a time, and
    the result is reshaped back. Numerically identical to one call; several times faster
    on millions of points, whose temporaries would otherwise not fit in the cache.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        for a in args:
            if a is not None and getattr(a, "ndim", 0) != 1:
                break
        else:
            return fn(*args, **kwargs)  # the single-point fast path
        arrays = [None if a is None else np.asarray(a, dtype=float) for a in args]
        present = [a for a in arrays if a is not None]
        if not present or all(a.ndim <= 1 for a in present) or any(a.ndim == 0 for a in present):
            return fn(*args, **kwargs)
        lead = np.broadcast_shapes(*(a.shape[:-1] for a in present))
        n = math.prod(lead)
        if n <= BLOCK_POINTS:
            return fn(*arrays, **kwargs)
        flat = [
            None if a is None else np.broadcast_to(a, lead + a.shape[-1:]).reshape(n, -1)
            for a in arrays
        ]
        parts = [
            fn(*(None if f is None else f[i : i + BLOCK_POINTS] for f in flat), **kwargs)
            for i in range(0, n, BLOCK_POINTS)
        ]
        out = np.concatenate(parts)
        return out.reshape(lead + out.shape[1:])

    return wrapper  # type: ignore[return-value]
