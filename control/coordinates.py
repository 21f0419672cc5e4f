"""The paper's world coordinate systems and the compactness / decoupling checker.

A world coordinate system (Sec. 2) is a bijection ``Γ: X_w = (X, Y, Z) → Ω = (φ, ψ, ρ)``
with inverse ``T`` and Jacobian ``J_Γ``. Composed with a camera, ``F = f_i ∘ P ∘ f_h ∘ T``
maps world coordinates to image points (Eq. 2, 27). ``F`` is *compact* when it does not
depend on ρ (Eq. 10) and *decoupled* when, in addition, ``x_i`` depends only on φ and
``y_i`` only on ψ (Eq. 11). :func:`check_constraints` decides both numerically.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from foveate.control.cameras import Camera
from foveate.control.rotations import Rz, fick_rotation
from foveate.control.types import FloatArray

Mapping = Callable[..., FloatArray]


@dataclass(frozen=True)
class WorldCoordinates:
    """A world coordinate system ``(Γ, T, J_Γ)``; points ``(..., 3)`` both ways."""

    name: str
    gamma: Callable[[ArrayLike], FloatArray]
    T: Callable[[ArrayLike], FloatArray]
    jacobian_gamma: Callable[[ArrayLike], FloatArray]


def _xyz(X: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    p = np.asarray(X, dtype=float)
    return p[..., 0], p[..., 1], p[..., 2], np.linalg.norm(p, axis=-1)


def _stack3(*rows: FloatArray) -> FloatArray:
    return np.stack(np.broadcast_arrays(*rows), axis=-1)


def _matrix3(rows: list[list[FloatArray]]) -> FloatArray:
    return np.stack([_stack3(*r) for r in rows], axis=-2)


def _omega(Om: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    o = np.asarray(Om, dtype=float)
    return o[..., 0], o[..., 1], o[..., 2]


# --- Table 1: pencils of planes (perspective camera) ---------------------------------


def _planes_gamma(X: ArrayLike) -> FloatArray:
    x, y, z, r = _xyz(X)
    return _stack3(np.arctan(x / z), np.arctan(-y / z), r)


def _planes_T(Om: ArrayLike) -> FloatArray:
    phi, psi, rho = _omega(Om)
    tp, ts = np.tan(phi), np.tan(psi)
    k = rho / np.sqrt(1.0 + tp**2 + ts**2)
    return _stack3(k * tp, -k * ts, k)


def _planes_J(X: ArrayLike) -> FloatArray:
    x, y, z, r = _xyz(X)
    zero = np.zeros_like(x)
    a, b = x * x + z * z, y * y + z * z
    return _matrix3([[z / a, zero, -x / a], [zero, -z / b, y / b], [x / r, y / r, z / r]])


PENCILS_OF_PLANES = WorldCoordinates(
    "pencils of planes (Table 1)", _planes_gamma, _planes_T, _planes_J
)


# --- Table 4: pencils of cones (central catadioptric camera) ------------------------


def pencils_of_cones(l: float) -> WorldCoordinates:
    """Table 4 / Eq. 22 for a catadioptric camera with mirror parameter ``l``.

    Bijective on the visible points, ``Z + l r > 0``.
    """

    def gamma(X: ArrayLike) -> FloatArray:
        x, y, z, r = _xyz(X)
        w = z + l * r
        return _stack3(np.arctan(x / w), np.arctan(-y / w), r)

    def T(Om: ArrayLike) -> FloatArray:
        phi, psi, rho = _omega(Om)
        t2 = np.tan(phi) ** 2 + np.tan(psi) ** 2
        s = np.sqrt(1.0 + (1.0 - l * l) * t2)
        k = rho / (1.0 + t2)
        return _stack3(k * (l + s) * np.tan(phi), -k * (l + s) * np.tan(psi), k * (s - l * t2))

    def J(X: ArrayLike) -> FloatArray:
        x, y, z, r = _xyz(X)
        w = z + l * r
        wx, wy, wz = l * x / r, l * y / r, 1.0 + l * z / r
        a, b = w * w + x * x, w * w + y * y
        return _matrix3(
            [
                [(w - x * wx) / a, -x * wy / a, -x * wz / a],
                [y * wx / b, (y * wy - w) / b, y * wz / b],
                [x / r, y / r, z / r],
            ]
        )

    return WorldCoordinates(f"pencils of cones (Table 4, l={l:g})", gamma, T, J)


# --- Eq. 47: Fick spherical coordinates (pan-tilt head) ------------------------------


def _fick_gamma(X: ArrayLike) -> FloatArray:
    x, y, z, r = _xyz(X)
    return _stack3(np.arctan2(x, z), np.arctan2(-y, np.hypot(x, z)), r)


def _fick_T(Om: ArrayLike) -> FloatArray:
    phi, psi, rho = _omega(Om)
    return _stack3(
        rho * np.sin(phi) * np.cos(psi), -rho * np.sin(psi), rho * np.cos(phi) * np.cos(psi)
    )


def _fick_J(X: ArrayLike) -> FloatArray:
    x, y, z, r = _xyz(X)
    s2 = x * x + z * z
    s = np.sqrt(s2)
    r2 = r * r
    zero = np.zeros_like(x)
    return _matrix3(
        [
            [z / s2, zero, -x / s2],
            [x * y / (s * r2), -s / r2, y * z / (s * r2)],
            [x / r, y / r, z / r],
        ]
    )


FICK_SPHERICAL = WorldCoordinates("Fick spherical (Eq. 47)", _fick_gamma, _fick_T, _fick_J)


# --- Eq. 58 / Table 7: omnidirectional camera rotating about Z ----------------------


def omni_rotation(l: float) -> WorldCoordinates:
    """Eq. 58 / Table 7 (with the corrected ``T``).

    Bijective for targets in front of the rig (``Y > 0``) that the mirror sees
    (``Z + l r > 0``).
    """

    def gamma(X: ArrayLike) -> FloatArray:
        x, y, z, r = _xyz(X)
        return _stack3(np.arctan(-x / y), np.arctan(-y / (z + l * r)), r)

    def T(Om: ArrayLike) -> FloatArray:
        phi, psi, rho = _omega(Om)
        tp, ts = np.tan(phi), np.tan(psi)
        u = ts * ts * (1.0 + tp * tp)
        q = 1.0 + u
        s = np.sqrt(1.0 + (1.0 - l * l) * u)
        k = rho / q
        return _stack3(k * tp * ts * (l + s), -k * ts * (l + s), k * (s - l * u))

    def J(X: ArrayLike) -> FloatArray:
        x, y, z, r = _xyz(X)
        w = z + l * r
        wx, wy, wz = l * x / r, l * y / r, 1.0 + l * z / r
        a, b = x * x + y * y, w * w + y * y
        zero = np.zeros_like(x)
        return _matrix3(
            [
                [-y / a, x / a, zero],
                [y * wx / b, (y * wy - w) / b, y * wz / b],
                [x / r, y / r, z / r],
            ]
        )

    return WorldCoordinates(f"omni rotation (Eq. 58, l={l:g})", gamma, T, J)


# --- mappings ---------------------------------------------------------------------


Pose = Literal["pan_tilt", "xy_translation", "z_rotation"]


def static_mapping(coords: WorldCoordinates, camera: Camera) -> Callable[[ArrayLike], FloatArray]:
    """``F(Ω) = f_i(P f_h(T(Ω)))`` for a static camera at the origin (Eq. 2)."""

    def F(Om: ArrayLike) -> FloatArray:
        return camera.project(coords.T(Om))

    return F


def moving_mapping(
    coords: WorldCoordinates, camera: Camera, pose: Pose
) -> Callable[[ArrayLike, ArrayLike], FloatArray]:
    """``F(Ω, Θ) = f_i(P(Θ) f_h(T(Ω)))`` (Eq. 27) for one of the paper's platforms.

    ``pose``: ``"pan_tilt"`` (Θ = (α_p, α_t), Eq. 45), ``"xy_translation"``
    (Θ = (t_x, t_y), Eq. 42) or ``"z_rotation"`` (Θ = (α,), Eq. 57).
    """
    if pose not in ("pan_tilt", "xy_translation", "z_rotation"):
        raise ValueError(f"pose must be 'pan_tilt', 'xy_translation' or 'z_rotation', got {pose!r}")

    def F(Om: ArrayLike, Theta: ArrayLike) -> FloatArray:
        X = coords.T(Om)
        th = np.asarray(Theta, dtype=float)
        if pose == "pan_tilt":
            Xc = np.einsum("...ij,...j->...i", fick_rotation(th), X)
        elif pose == "xy_translation":
            t = np.concatenate([th[..., :2], np.zeros_like(th[..., :1])], axis=-1)
            Xc = X - t
        else:
            Xc = np.einsum("...ij,...j->...i", Rz(-th[..., 0]), X)
        return camera.project(Xc)

    return F


@dataclass(frozen=True)
class ConstraintReport:
    """Numerical verdict on Eq. 10 (compactness) and Eq. 11 (decoupling).

    The ``max_abs_*`` values are the largest partial derivatives of ``F = (h, g)`` over the
    samples, relative to the largest derivative with respect to φ and ψ; derivatives with
    respect to ρ are taken in ``log ρ`` so that they are scale-free.
    """

    compact: bool
    decoupled: bool
    max_abs_h_rho: float
    max_abs_g_rho: float
    max_abs_h_psi: float
    max_abs_g_phi: float
    samples: int


def check_constraints(
    F: Mapping,
    omega_samples: ArrayLike,
    theta_samples: ArrayLike | None = None,
    *,
    tol: float = 1e-6,
    step: float = 1e-5,
) -> ConstraintReport:
    """Decide numerically whether ``F`` satisfies the compactness and decoupling constraints.

    ``F(Ω)`` (or ``F(Ω, Θ)`` when ``theta_samples`` is given, evaluated on the product of
    the two sample sets) is differentiated by central differences with respect to φ, ψ and
    log ρ at every sample. Samples where ``F`` is not finite are ignored.
    """
    om = np.asarray(omega_samples, dtype=float).reshape(-1, 3)
    if theta_samples is not None:
        th = np.asarray(theta_samples, dtype=float)
        th = th.reshape(-1, th.shape[-1]) if th.ndim > 1 else th.reshape(-1, 1)
        om_all = np.repeat(om, len(th), axis=0)
        th_all = np.tile(th, (len(om), 1))

        def G(o: FloatArray) -> FloatArray:
            return F(o, th_all)
    else:
        om_all = om

        def G(o: FloatArray) -> FloatArray:
            return F(o)

    derivs = []
    for k in range(3):
        plus, minus = om_all.copy(), om_all.copy()
        if k < 2:
            plus[:, k] += step
            minus[:, k] -= step
            derivs.append((G(plus) - G(minus)) / (2 * step))
        else:
            plus[:, 2] *= np.exp(step)
            minus[:, 2] *= np.exp(-step)
            derivs.append((G(plus) - G(minus)) / (2 * step))
    d = np.stack(derivs, axis=-1)  # (n, 2, 3): rows h, g; columns φ, ψ, log ρ
    ok = np.all(np.isfinite(d), axis=(1, 2))
    d = d[ok]
    if len(d) == 0:
        raise ValueError("F is not finite at any sample")
    scale = float(np.max(np.abs(d[:, :, :2])))
    rel = np.abs(d) / scale
    h_rho, g_rho = float(rel[:, 0, 2].max()), float(rel[:, 1, 2].max())
    h_psi, g_phi = float(rel[:, 0, 1].max()), float(rel[:, 1, 0].max())
    compact = max(h_rho, g_rho) < tol
    decoupled = compact and max(h_psi, g_phi) < tol
    return ConstraintReport(compact, decoupled, h_rho, g_rho, h_psi, g_phi, len(d))
