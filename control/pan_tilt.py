"""Active tracking with a perspective camera on a Fick pan-tilt head (Sec. 3.4–3.5).

Conventions (docs/paper.md): camera frame x right, y down, z forward; normalized image
coordinates ``x = (x_i, y_i)`` (``K = I``); head pose ``theta = (α_p, α_t)`` with the
world → camera rotation ``R(Θ) = Rx(-α_t) Ry(-α_p)`` (Eq. 45); target world angles
``omega = (φ, ψ)`` of Eq. 47, ``φ = atan2(X, Z)`` (right positive) and
``ψ = atan(-Y / sqrt(X² + Z²))`` (up positive). The angular tracking error is
``Δ = Ω̂ - Θ`` (Eq. 48).

Every function broadcasts over leading dimensions (``(..., 2)`` arrays) and has a fast
path for a single point. The one singular configuration is the image row through the pan
axis, ``y_i sin α_t + cos α_t = 0`` (:func:`singularity_margin`): there the velocity laws
need unbounded pan rates and raise :class:`SingularityError`; the position laws use
``atan2`` and stay exact on both sides of it, failing only for a target on the pan axis
itself, where pan is undefined.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from foveate.control._backend import (
    FloatArray,
    M,
    any_true,
    blocked,
    pack,
    pack_matrix,
    pairs,
    wrap_angle,
)
from foveate.control.errors import FoveateError

DEFAULT_EPS = 1e-9


class SingularityError(FoveateError, ValueError):
    """A law was evaluated on (or within ``eps`` of) a singular configuration."""


# --- component forms ---------------------------------------------------------------


def _error(ns: Any, x: Any, y: Any, at: Any) -> tuple[Any, Any, Any]:
    """(δ_p, ψ, pan-axis distance) from Eq. 49; δ_p is exact for any |δ_p| (atan2),
    in (-π, π]."""
    s, c = ns.sin(at), ns.cos(at)
    den = y * s + c
    q = ns.hypot(x, den)
    return _half_open(ns, ns.atan2(x, den)), -ns.atan2(y * c - s, q), q


def _half_open(ns: Any, a: Any) -> Any:
    """Map atan2's -π (from a -0.0 numerator) to +π."""
    if ns is M:
        return math.pi if a == -math.pi else a
    return np.where(a == -np.pi, np.pi, a)


def _jacobians(ns: Any, x: Any, y: Any, at: Any) -> tuple[Any, ...]:
    """Entries of J_F^Ω (Eq. 50) and J_F^Θ (Eq. 51), row-major.

    On the pan axis itself (``x = 0`` and ``y sin α_t + cos α_t = 0``) J_F^Ω is undefined
    (φ is); its entries are then returned as 0 and the laws refuse the point through the
    singular J_F^Θ.
    """
    s, c = ns.sin(at), ns.cos(at)
    den = y * s + c
    n2 = 1.0 + x * x + y * y
    q = ns.hypot(x, den)
    if ns is M:
        q_inv = 1.0 / q if q > 0 else 0.0
    else:
        q_inv = np.divide(1.0, q, out=np.zeros_like(q), where=q > 0)
    a = y * s + (1.0 + x * x) * c
    b = (y * c - s) * x
    jo = (a, -x * s * n2 * q_inv, b, -den * n2 * q_inv)
    jt = (-a, x * y, -b, 1.0 + y * y)
    return jo + jt


def _j_theta(ns: Any, x: Any, y: Any, at: Any) -> tuple[Any, Any, Any, Any]:
    """Entries of J_F^Θ (Eq. 51), row-major (all the velocity command needs)."""
    s, c = ns.sin(at), ns.cos(at)
    return -(y * s + (1.0 + x * x) * c), x * y, -(y * c - s) * x, 1.0 + y * y


def _solve(ns: Any, jt: tuple[Any, Any, Any, Any], r0: Any, r1: Any, eps: float) -> Any:
    """Solve J_F^Θ v = r in closed form, refusing the singular row."""
    a, b, c, d = jt
    det = a * d - b * c
    # det = -(1 + x² + y²)(y sin α_t + cos α_t): small exactly on the singular row.
    if any_true(ns, abs(det) < eps * (abs(a * d) + abs(b * c) + 1.0)):
        raise SingularityError(
            "image point on the singular row y*sin(alpha_t) + cos(alpha_t) = 0 "
            "(the row through the pan axis): the pan rate is unbounded"
        )
    return (d * r0 - b * r1) / det, (a * r1 - c * r0) / det


# --- public API ----------------------------------------------------------------------


def singularity_margin(x: ArrayLike, theta: ArrayLike) -> Any:
    """``y_i sin α_t + cos α_t``: zero on the image row through the pan axis."""
    ns, (xi, yi, _ap, at) = pairs(x, theta)
    return yi * ns.sin(at) + ns.cos(at)


def _image(ns: Any, phi: Any, psi: Any, ap: Any, at: Any) -> tuple[Any, Any]:
    """Components of Table 5's ``F(Ω, Θ)``; NaN where the target is behind the camera."""
    d = phi - ap
    cps, sps = ns.cos(psi), ns.sin(psi)
    cd = ns.cos(d)
    st, ct = ns.sin(at), ns.cos(at)
    z = cps * ct * cd + sps * st
    if ns is M:
        if z <= 0:
            return math.nan, math.nan
    else:
        z = np.where(z > 0, z, np.nan)
    return cps * ns.sin(d) / z, (cps * st * cd - sps * ct) / z


@blocked
def image_point(omega: ArrayLike, theta: ArrayLike) -> FloatArray:
    """Image point of a target at world angles ``omega`` seen from pose ``theta``.

    Table 5's ``F(Ω, Θ)`` (with the corrected sign of ``F_y``); NaN where the target is
    behind the camera.
    """
    ns, (phi, psi, ap, at) = pairs(omega, theta)
    return pack(ns, *_image(ns, phi, psi, ap, at))


@blocked
def angular_error(x: ArrayLike, theta: ArrayLike) -> FloatArray:
    """Angular tracking error ``Δ = (φ - α_p, ψ - α_t)`` of an image point (Eq. 48–49).

    ``δ_p`` lies in ``(-π, π]``.
    """
    ns, (xi, yi, _ap, at) = pairs(x, theta)
    dp, psi, _q = _error(ns, xi, yi, at)
    return pack(ns, dp, psi - at)


@blocked
def target_angles(x: ArrayLike, theta: ArrayLike) -> FloatArray:
    """World angles ``Ω̂ = (φ, ψ)`` of the target seen at ``x`` from pose ``theta`` (Eq. 49).

    ``φ`` is returned on the branch nearest the current pan angle (``φ = α_p + δ_p``).
    """
    ns, (xi, yi, ap, at) = pairs(x, theta)
    dp, psi, _q = _error(ns, xi, yi, at)
    return pack(ns, ap + dp, psi)


@blocked
def position_command(
    x: ArrayLike, theta: ArrayLike, x_d: ArrayLike | None = None, *, eps: float = DEFAULT_EPS
) -> FloatArray:
    """Exact saccade command (Table 6): the pose that puts the target at ``x_d``.

    With ``x_d = None`` (the image centre) this is ``Θ_c = Θ + Δ``. For another desired
    image point it is Eq. 33, ``θ(x_d, ω(x, Θ))``, solved in closed form
    (:func:`pose_for_target`). Raises :class:`SingularityError` for a target on the pan
    axis, and ``ValueError`` if no pose images the target at ``x_d``.
    """
    ns, (xi, yi, ap, at) = pairs(x, theta)
    dp, psi, q = _error(ns, xi, yi, at)
    if any_true(ns, q < eps):
        raise SingularityError("target direction is parallel to the pan axis: pan is undefined")
    if x_d is None:
        return pack(ns, ap + dp, psi)
    return _pose_for(ns, ap + dp, psi, x_d, ap, at)


def pose_for_target(omega: ArrayLike, theta: ArrayLike, x_d: ArrayLike | None = None) -> FloatArray:
    """The head pose that images a target at world angles ``omega`` at ``x_d`` (Eq. 33).

    ``θ(x_d, Ω)``: for ``x_d = None`` (the image centre) simply ``Ω``, on the pan branch
    nearest the current pose ``theta``; otherwise, of the two poses that image the target
    at ``x_d``, the one with the tilt nearest the current tilt.
    """
    ns, (phi, psi, ap, at) = pairs(omega, theta)
    if x_d is None:
        return pack(ns, ap + wrap_angle(phi - ap), psi)
    return _pose_for(ns, phi, psi, x_d, ap, at)


def _pose_for(ns: Any, phi: Any, psi: Any, x_d: ArrayLike, ap: Any, at: Any) -> FloatArray:
    _, (xd, yd) = pairs(x_d)
    if ns is not M:
        xd, yd = np.broadcast_to(xd, np.shape(phi)), np.broadcast_to(yd, np.shape(phi))
    return _pose_for_desired(ns, phi, psi, xd, yd, ap, at)


def _pose_for_desired(
    ns: Any, phi: Any, psi: Any, xd: Any, yd: Any, ap: Any, at: Any
) -> FloatArray:
    """Solve R(Θ) w ∝ (x_d, y_d, 1) for Θ, w the target's world direction."""
    cps = ns.cos(psi)
    wx, wy, wz = cps * ns.sin(phi), -ns.sin(psi), cps * ns.cos(phi)
    n = ns.sqrt(1.0 + xd * xd + yd * yd)
    dx, dy, dz = xd / n, yd / n, 1.0 / n
    # Ry(-α_p) w = Rx(α_t) d. Its y row: dy cos α_t - dz sin α_t = w_y.
    r = ns.hypot(dy, dz)
    ratio = wy / r
    if any_true(ns, abs(ratio) > 1.0 + 1e-12):
        raise ValueError("no head pose images this target at the desired image point")
    ratio = min(1.0, max(-1.0, ratio)) if ns is M else np.clip(ratio, -1.0, 1.0)
    base = ns.atan2(-dz, dy)
    spread = np.arccos(ratio) if ns is not M else float(np.arccos(ratio))
    t1, t2 = base + spread, base - spread
    t1 = at + wrap_angle(t1 - at)
    t2 = at + wrap_angle(t2 - at)
    if ns is M:
        tilt = t1 if abs(t1 - at) <= abs(t2 - at) else t2
    else:
        tilt = np.where(np.abs(t1 - at) <= np.abs(t2 - at), t1, t2)
    zp = ns.sin(tilt) * dy + ns.cos(tilt) * dz
    pan = ns.atan2(wx, wz) - ns.atan2(dx, zp)
    return pack(ns, ap + wrap_angle(pan - ap), tilt)


@blocked
def decoupled_command(x: ArrayLike, theta: ArrayLike) -> FloatArray:
    """Classical approximate saccade command ``Θ + (atan x_i, -atan y_i)`` (Sec. 3.5.1)."""
    ns, (xi, yi, ap, at) = pairs(x, theta)
    return pack(ns, ap + ns.atan(xi), at - ns.atan(yi))


def jacobians(x: ArrayLike, theta: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(J_F^Ω, J_F^Θ)`` in image coordinates (Eq. 50, 51), each ``(..., 2, 2)``.

    ``ẋ = J_F^Ω Ω̇ + J_F^Θ Θ̇`` (Eq. 28) with ``Ω̇ = (φ̇, ψ̇)`` and ``Θ̇ = (α̇_p, α̇_t)``.
    """
    ns, (xi, yi, _ap, at) = pairs(x, theta)
    j = _jacobians(ns, xi, yi, at)
    return pack_matrix(ns, *j[:4]), pack_matrix(ns, *j[4:])


@blocked
def velocity_command(
    x: ArrayLike,
    x_dot: ArrayLike,
    theta: ArrayLike,
    theta_dot: ArrayLike,
    x_d_dot: ArrayLike | None = None,
    *,
    eps: float = DEFAULT_EPS,
) -> FloatArray:
    """Exact velocity command (Table 6, Eq. 41): ``Θ̇_c = Θ̇ + (J_F^Θ)⁻¹ (ẋ_d - ẋ)``.

    ``x_dot`` is the measured image velocity (which includes the egomotion of
    ``theta_dot``); ``x_d_dot`` the desired one (default zero: hold the image still).
    """
    if x_d_dot is None:
        ns, (xi, yi, vx, vy, ap, at, wp, wt) = pairs(x, x_dot, theta, theta_dot)
        r0, r1 = -vx, -vy
    else:
        ns, (xi, yi, vx, vy, ap, at, wp, wt, dx, dy) = pairs(x, x_dot, theta, theta_dot, x_d_dot)
        r0, r1 = dx - vx, dy - vy
    u0, u1 = _solve(ns, _j_theta(ns, xi, yi, at), r0, r1, eps)
    return pack(ns, wp + u0, wt + u1)


def _pursuit(ns: Any, xi: Any, yi: Any, at: Any, op: Any, ot: Any, eps: float) -> Any:
    """Components of Eq. 55 at image point ``(xi, yi)``."""
    j = _jacobians(ns, xi, yi, at)
    r0 = -(j[0] * op + j[1] * ot)
    r1 = -(j[2] * op + j[3] * ot)
    return _solve(ns, j[4:], r0, r1, eps)


@blocked
def pursuit_velocity(
    x: ArrayLike, theta: ArrayLike, omega_dot: ArrayLike, *, eps: float = DEFAULT_EPS
) -> FloatArray:
    """Camera velocity that holds the image point still for a target moving at ``Ω̇``.

    Eq. 55: ``Θ̇_c = -(J_F^Θ)⁻¹ J_F^Ω Ω̇``.
    """
    ns, (xi, yi, _ap, at, op, ot) = pairs(x, theta, omega_dot)
    return pack(ns, *_pursuit(ns, xi, yi, at, op, ot, eps))


@blocked
def target_pursuit_velocity(
    omega: ArrayLike, omega_dot: ArrayLike, theta: ArrayLike, *, eps: float = DEFAULT_EPS
) -> FloatArray:
    """Eq. 55 for a target at world angles ``omega`` moving at ``omega_dot``, seen from
    pose ``theta``: :func:`pursuit_velocity` at the target's :func:`image_point`, in one
    pass; zero where the target is behind the camera (it has no image point there).

    Raises :class:`SingularityError` where the image point is on the singular row.
    """
    ns, (phi, psi, ap, at, op, ot) = pairs(omega, theta, omega_dot)
    xi, yi = _image(ns, phi, psi, ap, at)
    if ns is M:
        if not (math.isfinite(xi) and math.isfinite(yi)):
            return np.zeros(2)
        return pack(ns, *_pursuit(ns, xi, yi, at, op, ot, eps))
    seen = np.isfinite(xi) & np.isfinite(yi)
    u0, u1 = _pursuit(ns, np.where(seen, xi, 0.0), np.where(seen, yi, 0.0), at, op, ot, eps)
    return pack(ns, np.where(seen, u0, 0.0), np.where(seen, u1, 0.0))


def target_angles_of_floats(xi: float, yi: float, ap: float, at: float) -> tuple[float, float]:
    """:func:`target_angles` of one image point and pose given as Python floats: the same
    operations as its single-point path, without the dispatch on the arguments' shapes."""
    dp, psi, _q = _error(M, xi, yi, at)
    return ap + dp, psi


def target_pursuit_velocity_of_floats(
    phi: float, psi: float, ap: float, at: float, op: float, ot: float, eps: float = DEFAULT_EPS
) -> tuple[float, float]:
    """:func:`target_pursuit_velocity` of one point given as Python floats (target angles,
    pose, target rates): the same operations as its single-point path, without the
    dispatch on the arguments' shapes (the tracking loop's case)."""
    xi, yi = _image(M, phi, psi, ap, at)
    if not (math.isfinite(xi) and math.isfinite(yi)):
        return 0.0, 0.0
    u0, u1 = _pursuit(M, xi, yi, at, op, ot, eps)
    return u0, u1


def pose_for_target_of_floats(phi: float, psi: float, ap: float) -> tuple[float, float]:
    """:func:`pose_for_target` for the image centre (``x_d = None``) of one point given as
    Python floats (target angles, current pan): the same operations as its single-point
    path."""
    return ap + wrap_angle(phi - ap), psi


def decoupled_velocity_command(
    x_dot: ArrayLike, theta: ArrayLike, theta_dot: ArrayLike
) -> FloatArray:
    """Classical decoupled velocity command (Eq. 56): ``Θ̇ + (ẋ_i / cos α_t, -ẏ_i)``."""
    ns, (vx, vy, _ap, at, wp, wt) = pairs(x_dot, theta, theta_dot)
    return pack(ns, wp + vx / ns.cos(at), wt - vy)


def egomotion(x: ArrayLike, theta: ArrayLike, theta_dot: ArrayLike) -> FloatArray:
    """Image velocity induced by camera motion, ``J_F^Θ Θ̇`` (Sec. 3.5.3)."""
    ns, (xi, yi, _ap, at, wp, wt) = pairs(x, theta, theta_dot)
    j = _jacobians(ns, xi, yi, at)
    return pack(ns, j[4] * wp + j[5] * wt, j[6] * wp + j[7] * wt)


def image_velocity(
    x: ArrayLike, theta: ArrayLike, omega_dot: ArrayLike, theta_dot: ArrayLike
) -> FloatArray:
    """Image velocity of a target (Eq. 28): ``J_F^Ω Ω̇ + J_F^Θ Θ̇``."""
    ns, (xi, yi, _ap, at, op, ot, wp, wt) = pairs(x, theta, omega_dot, theta_dot)
    j = _jacobians(ns, xi, yi, at)
    return pack(
        ns,
        j[0] * op + j[1] * ot + j[4] * wp + j[5] * wt,
        j[2] * op + j[3] * ot + j[6] * wp + j[7] * wt,
    )


def target_velocity(
    x: ArrayLike,
    x_dot: ArrayLike,
    theta: ArrayLike,
    theta_dot: ArrayLike,
) -> FloatArray:
    """World angular velocity ``Ω̇`` of the target from its image motion (Eq. 34, 39).

    ``Ω̇ = (J_F^Ω)⁻¹ (ẋ - J_F^Θ Θ̇)``: egomotion removed.
    """
    ns, (xi, yi, vx, vy, _ap, at, wp, wt) = pairs(x, x_dot, theta, theta_dot)
    j = _jacobians(ns, xi, yi, at)
    r0 = vx - (j[4] * wp + j[5] * wt)
    r1 = vy - (j[6] * wp + j[7] * wt)
    a, b, c, d = j[:4]
    det = a * d - b * c
    return pack(ns, (d * r0 - b * r1) / det, (a * r1 - c * r0) / det)


def image_point_from_error(delta: ArrayLike, alpha_t: ArrayLike) -> FloatArray:
    """Image point of a target at angular error ``Δ`` with the camera at tilt ``α_t``.

    Eq. 52 (independent of pan).
    """
    at = np.asarray(alpha_t, dtype=float)
    ns, (dp, dt, _, at_) = pairs(delta, np.stack(np.broadcast_arrays(at, at), axis=-1))
    s, c = ns.sin(at_), ns.cos(at_)
    cdp, tdt = ns.cos(dp), ns.tan(dt)
    y = -((s * s * cdp + c * c) * tdt + s * c * (1.0 - cdp)) / (
        (s * s + c * c * cdp) + s * c * (1.0 - cdp) * tdt
    )
    x = (y * s + c) * ns.tan(dp)
    return pack(ns, x, y)


def approx_image_point(delta: ArrayLike, alpha_t: ArrayLike) -> FloatArray:
    """The decoupled approximation ``F̄ = (cos α_t tan δ_p, -tan δ_t)`` (Eq. 53)."""
    at = np.asarray(alpha_t, dtype=float)
    ns, (dp, dt, _, at_) = pairs(delta, np.stack(np.broadcast_arrays(at, at), axis=-1))
    return pack(ns, ns.cos(at_) * ns.tan(dp), -ns.tan(dt))
