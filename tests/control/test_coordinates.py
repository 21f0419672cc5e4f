"""World coordinate systems (Sec. 2–3) checked against geometry built in the test.

Each coordinate system is a pencil of surfaces through the viewpoint; a point is the
intersection of one surface of each pencil at range ρ. The tests rebuild that
intersection from rotation matrices (``cos``/``sin``), the pinhole and the unit-sphere
model, and compare with ``T``; ``Γ`` and ``T`` must invert each other; ``J_Γ`` must match
central differences; and the compactness / decoupling verdicts must match what central
differences of the true projection say.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from first_principles import rot_x, rot_y, rot_z
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from foveate.control.cameras import Catadioptric, Perspective
from foveate.control.coordinates import (
    FICK_SPHERICAL,
    PENCILS_OF_PLANES,
    WorldCoordinates,
    check_constraints,
    moving_mapping,
    omni_rotation,
    pencils_of_cones,
    static_mapping,
)

Arr = NDArray[np.float64]
Camera = Perspective | Catadioptric

RNG_SEED = 1998
EXAMPLES = 100  # hypothesis examples per property


# --- first-principles helpers ---------------------------------------------------------


E_X, E_Y, E_Z = np.eye(3)


def pinhole(X: Arr) -> Arr:
    return X[..., :2] / X[..., 2:3]


def sphere_model(X: Arr, l: float, m: float) -> Arr:
    """Unit sphere, ray from ``(0, 0, -l)`` to the plane ``m - l`` beyond it, y flipped."""
    Q = X / np.linalg.norm(X, axis=-1, keepdims=True)
    t = (m - l) / (Q[..., 2] + l)
    return np.stack((t * Q[..., 0], -t * Q[..., 1]), axis=-1)


def sphere_points_on_two_planes(
    n1: Arr, c1: float, n2: Arr, c2: float, accept: Callable[[Arr], bool]
) -> Arr:
    """Unit vectors ``Q`` with ``Q·n1 = c1`` and ``Q·n2 = c2`` that ``accept`` keeps.

    The two planes meet in a line; the line meets the unit sphere in (at most) two
    points. Exactly one of them must be accepted.
    """
    A = np.stack((n1, n2))
    q0 = np.linalg.lstsq(A, np.array([c1, c2]), rcond=None)[0]  # closest point of the line
    d = np.cross(n1, n2)
    d /= np.linalg.norm(d)
    h = math.sqrt(max(0.0, 1.0 - float(q0 @ q0)))
    found = [q for q in (q0 + h * d, q0 - h * d) if accept(q)]
    assert len(found) == 1, f"expected one admissible intersection, got {found}"
    return found[0]


def jacobian_fd(
    f: Callable[[Arr], Arr], x: Arr, h: float = 1e-6, angle_rows: tuple[int, ...] = ()
) -> Arr:
    """Central differences, ``J[i, j] = ∂f_i/∂x_j``; ``angle_rows`` are differenced mod 2π."""
    cols = []
    for j in range(len(x)):
        e = np.zeros_like(x)
        e[j] = h
        diff = f(x + e) - f(x - e)
        for i in angle_rows:
            diff[i] = math.remainder(float(diff[i]), 2 * math.pi)
        cols.append(diff / (2 * h))
    return np.stack(cols, axis=-1)


# --- the pencils, built geometrically ------------------------------------------------


def planes_point(phi: float, psi: float, rho: float) -> Arr:
    """Vertical plane ``Ry(φ){x = 0}`` ∩ horizontal plane ``Rx(ψ){y = 0}``, in front."""
    n1 = rot_y(phi) @ E_X
    n2 = rot_x(psi) @ E_Y
    d = np.cross(n1, n2)
    d /= np.linalg.norm(d)
    return rho * (d if d[2] > 0 else -d)


def cones_point(phi: float, psi: float, rho: float, l: float) -> Arr:
    """Vertical cone ∩ horizontal cone of Sec. 2.4.2.

    The vertical cone with axis ``Ry(φ) e_x`` meets the unit sphere in a circle through
    ``O_c = (0, 0, -l)``; that circle lies in the plane through ``O_c`` normal to the
    axis. Likewise for the horizontal cone with axis ``Rx(ψ) e_y``. Of the two points the
    planes share on the sphere, the visible one (``Z + l > 0``) is the point.
    """
    Oc = np.array([0.0, 0.0, -l])
    a = rot_y(phi) @ E_X
    b = rot_x(psi) @ E_Y
    Q = sphere_points_on_two_planes(a, float(a @ Oc), b, float(b @ Oc), lambda q: q[2] + l > 1e-9)
    return rho * Q


def fick_point(phi: float, psi: float, rho: float) -> Arr:
    """Pan by φ about y after tilting by ψ about x: the ray of a Fick head at (φ, ψ)."""
    return rho * (rot_y(phi) @ rot_x(psi) @ E_Z)


def omni_point(phi: float, psi: float, rho: float, l: float) -> Arr:
    """Eq. 58: the vertical plane that a rotation α = φ brings onto the image's Y axis,
    intersected with Table 4's horizontal cone ψ; in front of the rig (``Y > 0``)."""
    Oc = np.array([0.0, 0.0, -l])
    n1 = rot_z(phi) @ E_X  # after Rz(-φ) the point has x = 0
    b = rot_x(psi) @ E_Y
    Q = sphere_points_on_two_planes(
        n1, 0.0, b, float(b @ Oc), lambda q: q[1] > 1e-9 and q[2] + l > 1e-9
    )
    return rho * Q


# --- strategies -----------------------------------------------------------------------

half_open = st.floats(-1.45, 1.45)
ranges = st.floats(0.01, 100.0)
ls = st.floats(0.0, 1.0)


@st.composite
def visible_cone_point(draw: st.DrawFn, l: float) -> Arr:
    theta = draw(st.floats(0.0, 2 * math.pi))
    z = draw(st.floats(max(-l + 0.05, -0.95), 0.999))
    s = math.sqrt(1 - z * z)
    return draw(ranges) * np.array([s * math.cos(theta), s * math.sin(theta), z])


# --- Γ, T, J_Γ: pencils of planes (Table 1) -------------------------------------------


@settings(max_examples=EXAMPLES, deadline=None)
@given(half_open, half_open, ranges)
def test_planes_T_is_the_intersection_of_the_two_planes(phi: float, psi: float, rho: float) -> None:
    X = PENCILS_OF_PLANES.T(np.array([phi, psi, rho]))
    np.testing.assert_allclose(X, planes_point(phi, psi, rho), rtol=1e-9, atol=1e-12 * rho)
    np.testing.assert_allclose(PENCILS_OF_PLANES.gamma(X), [phi, psi, rho], rtol=1e-9, atol=1e-9)


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.floats(-20, 20), st.floats(-20, 20), st.floats(0.05, 20))
def test_planes_gamma_of_a_front_point(X0: float, Y0: float, Z0: float) -> None:
    X = np.array([X0, Y0, Z0])
    Om = PENCILS_OF_PLANES.gamma(X)
    np.testing.assert_allclose(planes_point(*Om), X, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(PENCILS_OF_PLANES.T(Om), X, rtol=1e-9, atol=1e-9)
    J = PENCILS_OF_PLANES.jacobian_gamma(X)
    np.testing.assert_allclose(J, jacobian_fd(PENCILS_OF_PLANES.gamma, X), rtol=1e-5, atol=1e-7)


def test_planes_image_of_T_is_decoupled_tangents() -> None:
    """First principles: the plane Ry(φ){x=0} images to the column x = tan φ, and the
    plane Rx(ψ){y=0} to the row y = -tan ψ (y down, ψ up)."""
    rng = np.random.default_rng(RNG_SEED)
    Om = np.column_stack([rng.uniform(-1.4, 1.4, 200), rng.uniform(-1.4, 1.4, 200)])
    Om = np.column_stack([Om, rng.uniform(0.1, 10, 200)])
    X = PENCILS_OF_PLANES.T(Om)
    x = pinhole(X)
    col = np.array([pinhole(rot_y(p) @ np.array([0.0, 0.0, 1.0]))[0] for p in Om[:, 0]])
    row = np.array([pinhole(rot_x(q) @ np.array([0.0, 0.0, 1.0]))[1] for q in Om[:, 1]])
    np.testing.assert_allclose(x[:, 0], col, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(x[:, 1], row, rtol=1e-9, atol=1e-12)


# --- pencils of cones (Table 4 / Eq. 22) ----------------------------------------------


@settings(max_examples=EXAMPLES, deadline=None)
@given(half_open, half_open, ranges, ls)
def test_cones_T_is_the_intersection_of_the_two_cones(
    phi: float, psi: float, rho: float, l: float
) -> None:
    coords = pencils_of_cones(l)
    X = coords.T(np.array([phi, psi, rho]))
    np.testing.assert_allclose(X, cones_point(phi, psi, rho, l), rtol=1e-7, atol=1e-9 * rho)
    np.testing.assert_allclose(coords.gamma(X), [phi, psi, rho], rtol=1e-7, atol=1e-8)


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.data(), ls)
def test_cones_gamma_T_and_jacobian(data: st.DataObject, l: float) -> None:
    X = data.draw(visible_cone_point(l))
    coords = pencils_of_cones(l)
    Om = coords.gamma(X)
    assert np.all(np.abs(Om[:2]) < math.pi / 2)
    np.testing.assert_allclose(coords.T(Om), X, rtol=1e-7, atol=1e-9 * float(np.linalg.norm(X)))
    r = float(np.linalg.norm(X))
    J = coords.jacobian_gamma(X)
    J_fd = jacobian_fd(coords.gamma, X, h=1e-6 * r)
    np.testing.assert_allclose(J, J_fd, rtol=1e-4, atol=1e-6 / r)


@pytest.mark.parametrize("l", [0.0, 0.35, 0.8, 1.0])
def test_cone_lines_image_to_image_lines(l: float) -> None:
    """Fixed φ images to one vertical line of the catadioptric image, fixed ψ to one
    horizontal line (unit-sphere model), whatever ρ."""
    m = l + 0.7
    rng = np.random.default_rng(RNG_SEED)
    coords = pencils_of_cones(l)
    for phi in rng.uniform(-1.3, 1.3, 5):
        psi = rng.uniform(-1.3, 1.3, 50)
        rho = rng.uniform(0.1, 10, 50)
        x = sphere_model(coords.T(np.column_stack([np.full(50, phi), psi, rho])), l, m)
        assert np.ptp(x[:, 0]) < 1e-9 * (1 + np.abs(x[:, 0]).max())
        assert np.ptp(x[:, 1]) > 0.1
    for psi in rng.uniform(-1.3, 1.3, 5):
        phi_s = rng.uniform(-1.3, 1.3, 50)
        rho = rng.uniform(0.1, 10, 50)
        x = sphere_model(coords.T(np.column_stack([phi_s, np.full(50, psi), rho])), l, m)
        assert np.ptp(x[:, 1]) < 1e-9 * (1 + np.abs(x[:, 1]).max())


def test_cones_with_l_zero_are_the_pencils_of_planes() -> None:
    rng = np.random.default_rng(RNG_SEED)
    X = rng.uniform(-3, 3, (100, 3))
    X[:, 2] = rng.uniform(0.1, 3, 100)
    cones = pencils_of_cones(0.0)
    np.testing.assert_allclose(cones.gamma(X), PENCILS_OF_PLANES.gamma(X), rtol=1e-12)
    Om = PENCILS_OF_PLANES.gamma(X)
    np.testing.assert_allclose(cones.T(Om), PENCILS_OF_PLANES.T(Om), rtol=1e-10, atol=1e-12)


# --- Fick spherical (Eq. 47) ----------------------------------------------------------


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.floats(-3.1, 3.1), st.floats(-1.55, 1.55), ranges)
def test_fick_T_is_pan_after_tilt(phi: float, psi: float, rho: float) -> None:
    Om = np.array([phi, psi, rho])
    X = FICK_SPHERICAL.T(Om)
    np.testing.assert_allclose(X, fick_point(phi, psi, rho), rtol=1e-9, atol=1e-12 * rho)
    np.testing.assert_allclose(FICK_SPHERICAL.gamma(X), Om, rtol=1e-9, atol=1e-9)


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.floats(-20, 20), st.floats(-20, 20), st.floats(-20, 20))
def test_fick_gamma_and_jacobian(X0: float, Y0: float, Z0: float) -> None:
    X = np.array([X0, Y0, Z0])
    if math.hypot(X0, Z0) < 0.05:
        return  # the pan axis, where φ is undefined
    Om = FICK_SPHERICAL.gamma(X)
    assert abs(Om[0]) <= math.pi and abs(Om[1]) <= math.pi / 2
    np.testing.assert_allclose(fick_point(*Om), X, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(FICK_SPHERICAL.T(Om), X, rtol=1e-9, atol=1e-9)
    r = float(np.linalg.norm(X))
    J_fd = jacobian_fd(FICK_SPHERICAL.gamma, X, h=1e-6 * r, angle_rows=(0,))
    np.testing.assert_allclose(FICK_SPHERICAL.jacobian_gamma(X), J_fd, rtol=1e-4, atol=1e-6 / r)


# --- omni rotation (Eq. 58 / Table 7) -------------------------------------------------


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.floats(-1.45, 1.45), st.floats(-1.45, -0.01), ranges, ls)
def test_omni_T_is_the_plane_cone_intersection(
    phi: float, psi: float, rho: float, l: float
) -> None:
    coords = omni_rotation(l)
    X = coords.T(np.array([phi, psi, rho]))
    np.testing.assert_allclose(X, omni_point(phi, psi, rho, l), rtol=1e-7, atol=1e-9 * rho)
    np.testing.assert_allclose(coords.gamma(X), [phi, psi, rho], rtol=1e-7, atol=1e-8)


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.data(), ls)
def test_omni_gamma_T_and_jacobian(data: st.DataObject, l: float) -> None:
    X = data.draw(visible_cone_point(l))
    if X[1] < 0.02 * np.linalg.norm(X):
        X = X * np.array([1.0, -1.0, 1.0])  # in front of the rig: Y > 0
    if X[1] < 0.02 * np.linalg.norm(X):
        return
    coords = omni_rotation(l)
    Om = coords.gamma(X)
    np.testing.assert_allclose(coords.T(Om), X, rtol=1e-7, atol=1e-9 * float(np.linalg.norm(X)))
    r = float(np.linalg.norm(X))
    J_fd = jacobian_fd(coords.gamma, X, h=1e-6 * r)
    np.testing.assert_allclose(coords.jacobian_gamma(X), J_fd, rtol=1e-4, atol=1e-6 / r)


def test_coordinate_systems_broadcast() -> None:
    rng = np.random.default_rng(RNG_SEED)
    X = rng.uniform(0.2, 2.0, (3, 4, 3))
    systems: list[WorldCoordinates] = [
        PENCILS_OF_PLANES,
        pencils_of_cones(0.6),
        FICK_SPHERICAL,
        omni_rotation(1.0),
    ]
    for coords in systems:
        assert isinstance(coords.name, str) and coords.name
        Om = coords.gamma(X)
        assert Om.shape == (3, 4, 3)
        assert coords.T(Om).shape == (3, 4, 3)
        assert coords.jacobian_gamma(X).shape == (3, 4, 3, 3)
        np.testing.assert_allclose(coords.T(Om), X, rtol=1e-9)


# --- mappings -------------------------------------------------------------------------


def _omega_grid(n: int, phi: float = 1.0, psi: float = 1.0, psi_max: float | None = None) -> Arr:
    rng = np.random.default_rng(RNG_SEED)
    hi = psi if psi_max is None else psi_max
    return np.column_stack(
        [rng.uniform(-phi, phi, n), rng.uniform(-psi, hi, n), rng.uniform(0.3, 8.0, n)]
    )


def test_moving_mapping_matches_the_camera_moved_by_rotation_matrices() -> None:
    rng = np.random.default_rng(RNG_SEED)
    Om = _omega_grid(60, 0.8, 0.8)
    persp = Perspective()
    cata = Catadioptric.hyperbolic(1.0, 0.3)
    F_pt = moving_mapping(FICK_SPHERICAL, persp, "pan_tilt")
    F_xy = moving_mapping(PENCILS_OF_PLANES, persp, "xy_translation")
    F_z = moving_mapping(omni_rotation(cata.l), cata, "z_rotation")
    Om_z = np.column_stack([Om[:, 0], -np.abs(Om[:, 1]) - 0.05, Om[:, 2]])
    for k in range(len(Om)):
        th = rng.uniform(-0.4, 0.4, 2)
        X = fick_point(*Om[k])
        expected = pinhole(rot_x(-th[1]) @ rot_y(-th[0]) @ X)
        np.testing.assert_allclose(F_pt(Om[k], th), expected, rtol=1e-9, atol=1e-12)
        t = rng.uniform(-1.0, 1.0, 2)
        X = planes_point(*Om[k])
        expected = pinhole(X - np.array([t[0], t[1], 0.0]))
        np.testing.assert_allclose(F_xy(Om[k], t), expected, rtol=1e-9, atol=1e-12)
        a = rng.uniform(-1.0, 1.0)
        X = omni_point(Om_z[k, 0], Om_z[k, 1], Om_z[k, 2], cata.l)
        expected = sphere_model(rot_z(-a) @ X, cata.l, cata.m)
        np.testing.assert_allclose(F_z(Om_z[k], np.array([a])), expected, rtol=1e-8, atol=1e-12)
    # batched evaluation agrees with the pointwise one
    th = rng.uniform(-0.4, 0.4, (len(Om), 2))
    batch = F_pt(Om, th)
    assert batch.shape == (len(Om), 2)
    for k in range(len(Om)):
        np.testing.assert_allclose(batch[k], F_pt(Om[k], th[k]), rtol=1e-12)


def test_static_mapping_is_the_camera_applied_to_T() -> None:
    Om = _omega_grid(100, 1.2, 1.2)
    for l, m in [(0.0, 1.0), (0.5, 1.7), (1.0, 2.0)]:
        cam = Catadioptric(l, m)
        F = static_mapping(pencils_of_cones(l), cam)
        X = np.array([cones_point(o[0], o[1], o[2], l) for o in Om])
        np.testing.assert_allclose(F(Om), sphere_model(X, l, m), rtol=1e-7, atol=1e-10)
    F = static_mapping(PENCILS_OF_PLANES, Perspective())
    X = np.array([planes_point(*o) for o in Om])
    np.testing.assert_allclose(F(Om), pinhole(X), rtol=1e-9)


def _fd_partials(F: Callable[..., Arr], Om: Arr, *theta: Arr, h: float = 1e-6) -> Arr:
    """(n, 2, 3) central differences of F in φ, ψ, ρ."""
    out = []
    for j in range(3):
        e = np.zeros(3)
        e[j] = h * (Om[:, 2:3].mean() if j == 2 else 1.0)
        out.append((F(Om + e, *theta) - F(Om - e, *theta)) / (2 * e[j]))
    return np.stack(out, axis=-1)


def test_tables_1_and_4_are_compact_and_decoupled() -> None:
    Om = _omega_grid(200, 1.3, 1.3)
    cases: list[tuple[WorldCoordinates, Camera]] = [(PENCILS_OF_PLANES, Perspective())]
    cases += [(pencils_of_cones(c.l), c) for c in _catadioptric_cameras()]
    for coords, cam in cases:
        F = static_mapping(coords, cam)
        report = check_constraints(F, Om)
        assert report.compact, coords.name
        assert report.decoupled, coords.name
        assert max(report.max_abs_h_rho, report.max_abs_g_rho) < 1e-6
        assert max(report.max_abs_h_psi, report.max_abs_g_phi) < 1e-6
        d = _fd_partials(F, Om)  # independent check of the verdict
        assert np.abs(d[:, :, 2]).max() < 1e-6 and np.abs(d[:, 0, 1]).max() < 1e-6


def _catadioptric_cameras() -> list[Catadioptric]:
    return [
        Catadioptric.parabolic(0.3),
        Catadioptric.hyperbolic(1.0, 0.25),
        Catadioptric.elliptical(1.0, 0.1),
        Catadioptric.planar(),
    ]


def test_cartesian_like_mapping_is_not_compact() -> None:
    """Sanity of the checker: Cartesian coordinates (Table 2) depend on all three."""
    rng = np.random.default_rng(RNG_SEED)
    X = rng.uniform(-1, 1, (100, 3))
    X[:, 2] = rng.uniform(1, 3, 100)
    cam = Perspective()
    report = check_constraints(lambda o: cam.project(o), X)
    assert not report.compact
    assert not report.decoupled
    assert max(report.max_abs_h_rho, report.max_abs_g_rho) > 1e-2


def test_fick_spherical_static_is_compact_not_decoupled() -> None:
    Om = _omega_grid(200, 1.0, 1.0)
    F = static_mapping(FICK_SPHERICAL, Perspective())
    report = check_constraints(F, Om)
    assert report.compact and not report.decoupled
    assert report.max_abs_g_phi > 1e-2  # y = -tan ψ / cos φ depends on φ


def test_eq47_under_pan_tilt_is_compact_not_decoupled() -> None:
    rng = np.random.default_rng(RNG_SEED)
    Om = _omega_grid(60, 0.7, 0.7)
    th = rng.uniform(-0.5, 0.5, (8, 2))
    F = moving_mapping(FICK_SPHERICAL, Perspective(), "pan_tilt")
    report = check_constraints(F, Om, th)
    assert report.compact
    assert not report.decoupled
    assert max(report.max_abs_h_psi, report.max_abs_g_phi) > 1e-2
    th_all = np.tile(th, (len(Om), 1))
    d = _fd_partials(F, np.repeat(Om, len(th), axis=0), th_all)
    assert np.abs(d[:, :, 2]).max() < 1e-6  # compact: truth
    assert np.abs(d[:, 0, 1]).max() > 1e-2  # coupled: truth


def test_table_7_z_rotation_is_compact_only() -> None:
    rng = np.random.default_rng(RNG_SEED)
    Om = _omega_grid(80, 1.2, 1.3, psi_max=-0.05)
    alpha = rng.uniform(-1.0, 1.0, (6, 1))
    for cam in _catadioptric_cameras()[:3]:
        F = moving_mapping(omni_rotation(cam.l), cam, "z_rotation")
        report = check_constraints(F, Om, alpha)
        assert report.compact, cam
        assert not report.decoupled, cam


@pytest.mark.parametrize("t", [(0.2, 0.0), (0.0, -0.5), (1.0, 1.0), (-0.01, 0.02)])
def test_xy_translation_is_not_compact_for_the_natural_candidates(t: tuple[float, float]) -> None:
    Om = _omega_grid(100, 1.0, 1.0)
    th = np.array([t])
    cata = Catadioptric.hyperbolic(1.0, 0.25)
    cases: list[tuple[WorldCoordinates, Camera]] = [
        (PENCILS_OF_PLANES, Perspective()),
        (FICK_SPHERICAL, Perspective()),
        (pencils_of_cones(cata.l), cata),
    ]
    for coords, cam in cases:
        F = moving_mapping(coords, cam, "xy_translation")
        report = check_constraints(F, Om, th)
        assert not report.compact, coords.name
        assert not report.decoupled, coords.name
        d = _fd_partials(F, Om, np.tile(th, (len(Om), 1)))
        assert np.abs(d[:, :, 2]).max() > 1e-4  # parallax: the image depends on ρ


def test_xy_translation_at_the_origin_is_compact() -> None:
    Om = _omega_grid(100, 1.0, 1.0)
    th = np.zeros((1, 2))
    cata = Catadioptric.hyperbolic(1.0, 0.25)
    cases: list[tuple[WorldCoordinates, Camera]] = [
        (PENCILS_OF_PLANES, Perspective()),
        (pencils_of_cones(cata.l), cata),
    ]
    for coords, cam in cases:
        report = check_constraints(moving_mapping(coords, cam, "xy_translation"), Om, th)
        assert report.compact and report.decoupled
    report = check_constraints(
        moving_mapping(FICK_SPHERICAL, Perspective(), "xy_translation"), Om, th
    )
    assert report.compact and not report.decoupled
