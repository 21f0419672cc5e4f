"""Pan-tilt tracking laws (Sec. 3.4–3.5) checked against first principles.

Ground truth, built here from ``cos``/``sin``: the Fick head ``R(Θ) = Rx(-α_t) Ry(-α_p)``
maps world to camera coordinates; the target direction at world angles ``(φ, ψ)`` is
``Ry(φ) Rx(ψ) e_z``; the image is the pinhole ``(x/z, y/z)``. Every Jacobian and every
velocity is compared with central differences of that projection, and the control laws
are run in closed loop against it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from first_principles import direction, rot_x
from first_principles import fick as head
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from foveate.control import pan_tilt as pt

Arr = NDArray[np.float64]

RNG_SEED = 1995
EXAMPLES = 100  # hypothesis examples per property
DEG = math.pi / 180


# --- first principles -----------------------------------------------------------------


def world_angles(X: Arr) -> Arr:
    return np.array([math.atan2(X[0], X[2]), math.atan(-X[1] / math.hypot(X[0], X[2]))])


def project(omega: Arr, theta: Arr) -> Arr:
    """True image point (NaN behind the camera)."""
    c = head(theta) @ direction(omega)
    if c[2] <= 0:
        return np.array([np.nan, np.nan])
    return c[:2] / c[2]


def ray_in_world(x: Arr, theta: Arr) -> Arr:
    return head(theta).T @ np.array([x[0], x[1], 1.0])


def wrap(a: float) -> float:
    w = math.remainder(a, 2 * math.pi)
    return math.pi if w == -math.pi else w


def fd(f: Callable[[Arr], Arr], v: Arr, h: float = 1e-6) -> Arr:
    """Central-difference Jacobian ``∂f/∂v``."""
    cols = []
    for j in range(len(v)):
        e = np.zeros(len(v))
        e[j] = h
        cols.append((f(v + e) - f(v - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def motion_fd(omega: Arr, omega_dot: Arr, theta: Arr, theta_dot: Arr, h: float = 1e-6) -> Arr:
    """Image velocity of the true projection, target and camera both moving."""
    plus = project(omega + h * omega_dot, theta + h * theta_dot)
    minus = project(omega - h * omega_dot, theta - h * theta_dot)
    return (plus - minus) / (2 * h)


# --- strategies -----------------------------------------------------------------------

pans = st.floats(-3.0, 3.0)
tilts = st.floats(-1.2, 1.2)
rates = st.floats(-3.0, 3.0)
coords = st.floats(-2.5, 2.5)


@st.composite
def poses(draw: st.DrawFn) -> Arr:
    return np.array([draw(pans), draw(tilts)])


@st.composite
def vec2(draw: st.DrawFn, elem: st.SearchStrategy[float]) -> Arr:
    return np.array([draw(elem), draw(elem)])


@st.composite
def image_and_pose(draw: st.DrawFn, margin: float = 1e-3) -> tuple[Arr, Arr]:
    """An image point off the singular row and the pose it was seen from."""
    x = draw(vec2(coords))
    theta = draw(poses())
    assume(abs(x[1] * math.sin(theta[1]) + math.cos(theta[1])) > margin)
    return x, theta


# --- projection and its inverse ---------------------------------------------------------


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), poses())
def test_image_point_is_the_rotated_pinhole_projection(phi: float, psi: float, th: Arr) -> None:
    om = np.array([phi, psi])
    expected = project(om, th)
    got = pt.image_point(om, th)
    assert got.shape == (2,)
    if np.isnan(expected[0]):
        assert np.all(np.isnan(got)), "behind the camera must be NaN"
    else:
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)
    batch = pt.image_point(np.array([om, om]), np.array([th, th]))
    np.testing.assert_allclose(batch, [got, got], rtol=1e-12, equal_nan=True)


@settings(max_examples=EXAMPLES, deadline=None)
@given(image_and_pose(1e-6))
def test_target_angles_are_the_world_angles_of_the_ray(case: tuple[Arr, Arr]) -> None:
    x, th = case
    om = pt.target_angles(x, th)
    truth = world_angles(ray_in_world(x, th))
    assert math.isclose(wrap(om[0] - truth[0]), 0.0, abs_tol=1e-9)
    assert math.isclose(om[1], truth[1], abs_tol=1e-9)
    # φ on the branch nearest the pan angle
    assert -math.pi - 1e-12 <= om[0] - th[0] <= math.pi + 1e-12  # half-open end: see the wrap test
    np.testing.assert_allclose(project(om, th), x, rtol=1e-8, atol=1e-8)


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), poses())
def test_target_angles_invert_image_point(phi: float, psi: float, th: Arr) -> None:
    om = np.array([phi, psi])
    x = pt.image_point(om, th)
    assume(np.all(np.isfinite(x)) and np.all(np.abs(x) < 1e3))
    assume(abs(pt.singularity_margin(x, th)) > 1e-6)
    back = pt.target_angles(x, th)
    assert math.isclose(wrap(back[0] - phi), 0.0, abs_tol=1e-8)
    assert math.isclose(back[1], psi, abs_tol=1e-8)


@settings(max_examples=EXAMPLES, deadline=None)
@given(image_and_pose(1e-6))
def test_angular_error_is_world_angles_minus_pose(case: tuple[Arr, Arr]) -> None:
    x, th = case
    delta = pt.angular_error(x, th)
    truth = world_angles(ray_in_world(x, th))
    assert -math.pi <= delta[0] <= math.pi  # the half-open end is checked below
    assert math.isclose(delta[0], wrap(truth[0] - th[0]), abs_tol=1e-9) or math.isclose(
        abs(delta[0]), math.pi, abs_tol=1e-9
    )
    assert math.isclose(delta[1], truth[1] - th[1], abs_tol=1e-9)


def test_angular_error_wraps_pan_to_half_open_interval() -> None:
    # a target straight behind, on the far side of the pan axis (y sin α_t + cos α_t < 0,
    # x = ±0): δ_p = ±π must come out as +π, whatever the sign of the zero
    th = np.array([0.0, 1.0])
    for x in (np.array([0.0, -1.0]), np.array([-0.0, -1.0])):
        d = pt.angular_error(x, th)
        assert d[0] == math.pi, f"angular_error({x!r}, {th!r}) gave δ_p = {d[0]!r}"
        d = pt.angular_error(np.array([x, x]), np.array([th, th]))
        assert np.all(d[:, 0] == math.pi), f"batched angular_error gave δ_p = {d[:, 0]!r}"
    # a target far to the side of a camera panned near ±π
    th = np.array([3.1, 0.1])
    x = project(np.array([-3.1, 0.2]), th)
    d = pt.angular_error(x, th)
    assert math.isclose(d[0], wrap(-3.1 - 3.1), abs_tol=1e-9)
    assert -math.pi < d[0] <= math.pi


def test_singularity_margin_is_the_ray_depth_in_the_pan_frame() -> None:
    """``y sin α_t + cos α_t`` is the z component of the ray after undoing the tilt."""
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(100):
        x = rng.uniform(-3, 3, 2)
        th = np.array([rng.uniform(-3, 3), rng.uniform(-1.5, 1.5)])
        pan_frame = rot_x(th[1]) @ np.array([x[0], x[1], 1.0])
        assert math.isclose(float(pt.singularity_margin(x, th)), pan_frame[2], abs_tol=1e-12)


# --- Jacobians and velocities -------------------------------------------------------------


@settings(max_examples=EXAMPLES, deadline=None)
@given(image_and_pose(1e-2))
def test_jacobians_match_finite_differences(case: tuple[Arr, Arr]) -> None:
    x, th = case
    om = world_angles(ray_in_world(x, th))
    J_om, J_th = pt.jacobians(x, th)
    assert J_om.shape == (2, 2) and J_th.shape == (2, 2)
    scale = 1.0 + float(np.abs(x).max()) ** 2
    np.testing.assert_allclose(J_om, fd(lambda o: project(o, th), om), atol=1e-5 * scale**1.5)
    np.testing.assert_allclose(J_th, fd(lambda t: project(om, t), th), atol=1e-5 * scale**1.5)


@settings(max_examples=EXAMPLES, deadline=None)
@given(image_and_pose(1e-2), vec2(rates), vec2(rates))
def test_image_velocity_and_egomotion_match_finite_differences(
    case: tuple[Arr, Arr], om_dot: Arr, th_dot: Arr
) -> None:
    x, th = case
    om = world_angles(ray_in_world(x, th))
    scale = (1.0 + float(np.abs(x).max()) ** 2) ** 1.5
    ego = pt.egomotion(x, th, th_dot)
    np.testing.assert_allclose(ego, motion_fd(om, 0 * om_dot, th, th_dot), atol=2e-5 * scale)
    v = pt.image_velocity(x, th, om_dot, th_dot)
    np.testing.assert_allclose(v, motion_fd(om, om_dot, th, th_dot), atol=2e-5 * scale)


@settings(max_examples=EXAMPLES, deadline=None)
@given(image_and_pose(5e-2), vec2(rates), vec2(rates))
def test_velocity_command_zeroes_the_predicted_image_velocity(
    case: tuple[Arr, Arr], om_dot: Arr, th_dot: Arr
) -> None:
    x, th = case
    assume(np.abs(x).max() < 1.5)
    om = world_angles(ray_in_world(x, th))
    x_dot = motion_fd(om, om_dot, th, th_dot)  # measured, with the egomotion of θ̇
    cmd = pt.velocity_command(x, x_dot, th, th_dot)
    residual = motion_fd(om, om_dot, th, cmd)
    assert np.abs(residual).max() < 1e-5 * (1 + np.abs(x_dot).max())
    # a desired image velocity is produced instead of zero
    want = np.array([0.3, -0.2])
    cmd = pt.velocity_command(x, x_dot, th, th_dot, want)
    np.testing.assert_allclose(
        motion_fd(om, om_dot, th, cmd), want, atol=1e-5 * (1 + abs(x_dot).max())
    )


@settings(max_examples=EXAMPLES, deadline=None)
@given(image_and_pose(5e-2), vec2(rates))
def test_pursuit_velocity_holds_a_moving_target_still(case: tuple[Arr, Arr], om_dot: Arr) -> None:
    x, th = case
    assume(np.abs(x).max() < 1.5)
    om = world_angles(ray_in_world(x, th))
    cmd = pt.pursuit_velocity(x, th, om_dot)
    assert np.abs(motion_fd(om, om_dot, th, cmd)).max() < 1e-5 * (1 + np.abs(om_dot).max())


@settings(max_examples=EXAMPLES, deadline=None)
@given(image_and_pose(5e-2), vec2(rates))
def test_target_pursuit_velocity_holds_a_target_at_its_world_angles_still(
    case: tuple[Arr, Arr], om_dot: Arr
) -> None:
    x, th = case
    assume(np.abs(x).max() < 1.5)
    om = world_angles(ray_in_world(x, th))
    cmd = pt.target_pursuit_velocity(om, om_dot, th)
    assert cmd.shape == (2,)
    assert np.abs(motion_fd(om, om_dot, th, cmd)).max() < 1e-5 * (1 + np.abs(om_dot).max())


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), pans, tilts, rates, rates),
        min_size=1,
        max_size=6,
    )
)
def test_target_pursuit_velocity_is_pursuit_at_the_image_point(
    rows: list[tuple[float, ...]],
) -> None:
    """One pass, single points and batches alike: bit for bit what the two laws give one
    after the other; zero for a target behind the camera."""
    data = np.array(rows)
    om, th, om_dot = data[:, :2], data[:, 2:4], data[:, 4:]
    x = pt.image_point(om, th)
    seen = np.all(np.isfinite(x), axis=-1)
    assume(np.all(np.abs(pt.singularity_margin(np.where(seen[:, None], x, 0.0), th)) > 1e-3))
    batch = pt.target_pursuit_velocity(om, om_dot, th)
    assert batch.shape == om.shape
    for k in range(len(rows)):
        single = pt.target_pursuit_velocity(om[k], om_dot[k], th[k])
        if seen[k]:
            expected = pt.pursuit_velocity(pt.image_point(om[k], th[k]), th[k], om_dot[k])
        else:
            expected = np.zeros(2)
        assert single.tolist() == expected.tolist()
        np.testing.assert_allclose(batch[k], expected, rtol=1e-12, atol=1e-12)


def test_target_pursuit_velocity_behind_the_camera_is_zero() -> None:
    cmd = pt.target_pursuit_velocity(np.array([math.pi, 0.0]), np.array([1.0, -1.0]), np.zeros(2))
    assert cmd.tolist() == [0.0, 0.0]


def test_target_pursuit_velocity_refuses_the_singular_row() -> None:
    th = np.array([0.2, 0.5])
    x = np.array([0.3, -math.cos(0.5) / math.sin(0.5)])
    om = world_angles(ray_in_world(x, th))
    with pytest.raises(pt.SingularityError):
        pt.target_pursuit_velocity(om, np.array([0.1, 0.1]), th)


def test_decoupled_velocity_command_is_the_exact_law_at_the_image_centre() -> None:
    """Eq. 56 is Eq. 41 with the Jacobians taken at ``x = 0``."""
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(50):
        th = np.array([rng.uniform(-3, 3), rng.uniform(-1.2, 1.2)])
        x_dot, th_dot = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        exact = pt.velocity_command(np.zeros(2), x_dot, th, th_dot)
        approx = pt.decoupled_velocity_command(x_dot, th, th_dot)
        np.testing.assert_allclose(approx, exact, rtol=1e-10, atol=1e-12)
        expected = th_dot + np.array([x_dot[0] / math.cos(th[1]), -x_dot[1]])
        np.testing.assert_allclose(approx, expected, rtol=1e-12)


# --- Eq. 52, 53 and the approximation error --------------------------------------------


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.floats(-1.3, 1.3), st.floats(-1.3, 1.3), tilts)
def test_image_point_from_error_is_the_projection_at_pan_zero(
    dp: float, dt: float, at: float
) -> None:
    psi = at + dt
    assume(abs(psi) < math.pi / 2 - 1e-3)
    truth = project(np.array([dp, psi]), np.array([0.0, at]))
    assume(np.all(np.isfinite(truth)) and np.abs(truth).max() < 1e3)
    got = pt.image_point_from_error(np.array([dp, dt]), at)
    np.testing.assert_allclose(got, truth, rtol=1e-8, atol=1e-8)
    same = pt.image_point(np.array([dp, psi]), np.array([0.0, at]))
    np.testing.assert_allclose(got, same, rtol=1e-8, atol=1e-8)
    # and it is independent of the pan angle
    for ap in (-2.0, 0.7):
        np.testing.assert_allclose(
            project(np.array([ap + dp, psi]), np.array([ap, at])), truth, rtol=1e-9, atol=1e-9
        )


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), tilts)
def test_approx_image_point(dp: float, dt: float, at: float) -> None:
    got = pt.approx_image_point(np.array([dp, dt]), at)
    np.testing.assert_allclose(got, [math.cos(at) * math.tan(dp), -math.tan(dt)], rtol=1e-12)


def _E(at: float, dp: float, dt: float) -> Arr:
    d = np.array([dp, dt])
    return pt.image_point_from_error(d, at) - pt.approx_image_point(d, at)


small = st.floats(-0.7, 0.7)


@settings(max_examples=200, deadline=None)
@given(small, small, small)
def test_approximation_error_symmetries(at: float, dp: float, dt: float) -> None:
    """The properties of E = x - x̄ listed in Sec. 3.5.2."""
    tol = 1e-12
    E = _E(at, dp, dt)
    assert abs(_E(0.0, dp, dt)[0]) < tol  # E_x(0, ·, ·) = 0
    assert abs(E[0] + _E(at, -dp, dt)[0]) < tol  # E_x odd in δ_p
    assert abs(E[0] - _E(-at, dp, -dt)[0]) < tol  # E_x(α, δp, δt) = E_x(-α, δp, -δt)
    assert abs(_E(at, 0.0, dt)[1]) < tol  # E_y(α, 0, δt) = 0
    assert abs(_E(at, dp, -at)[1]) < tol  # E_y(α, δp, -α) = 0
    assert abs(E[1] - _E(at, -dp, dt)[1]) < tol  # E_y even in δ_p
    assert abs(E[1] + _E(-at, -dp, -dt)[1]) < tol  # E_y(α, δp, δt) = -E_y(-α, -δp, -δt)


def test_approximation_error_grows_with_tilt_and_error() -> None:
    small_err = max(np.abs(_E(0.4, 2 * DEG, 2 * DEG)))
    big_err = max(np.abs(_E(0.4, 30 * DEG, 20 * DEG)))
    assert big_err > 20 * small_err
    assert max(np.abs(_E(0.05, 20 * DEG, 10 * DEG))) < max(np.abs(_E(0.6, 20 * DEG, 10 * DEG)))


# --- saccades in closed loop ----------------------------------------------------------------


def _saccade_grid(tilt: float, n: int = 25, limit: float = 60 * DEG) -> list[tuple[Arr, Arr]]:
    rng = np.random.default_rng(RNG_SEED)
    cases = []
    for dp in np.linspace(-limit, limit, n):
        for dt in np.linspace(-limit, limit, n):
            psi = tilt + dt
            if abs(psi) >= 89 * DEG:
                continue
            th = np.array([rng.uniform(-math.pi, math.pi), tilt])
            cases.append((np.array([th[0] + dp, psi]), th))
    return cases


@pytest.mark.parametrize("tilt_deg", [-45.0, -23.0, 0.0, 23.0, 45.0])
def test_position_command_centres_the_target_exactly(tilt_deg: float) -> None:
    done = 0
    for om, th in _saccade_grid(tilt_deg * DEG):
        x = project(om, th)
        if not np.all(np.isfinite(x)):
            continue
        cmd = pt.position_command(x, th)
        np.testing.assert_allclose(project(om, cmd), [0.0, 0.0], atol=1e-9)
        np.testing.assert_allclose(cmd, th + pt.angular_error(x, th), atol=1e-12)
        done += 1
    assert done > 400


@pytest.mark.parametrize("x_d", [(0.2, -0.15), (-0.4, 0.3), (0.0, 0.5), (0.6, 0.0)])
def test_position_command_puts_the_target_on_the_desired_point(x_d: tuple[float, float]) -> None:
    want = np.array(x_d)
    done = 0
    for tilt in (-40 * DEG, 0.0, 23 * DEG):
        for om, th in _saccade_grid(tilt, n=9):
            x = project(om, th)
            if not np.all(np.isfinite(x)):
                continue
            # the ray through x_d sweeps world elevations up to asin(reach) as the head
            # tilts: a target higher than that cannot be imaged at x_d from any pose
            reach = math.sqrt((1 + want[1] ** 2) / (1 + want @ want))
            excess = abs(math.sin(om[1])) - reach
            if excess > 1e-9:
                with pytest.raises(ValueError):
                    pt.position_command(x, th, want)
                continue
            if excess > -1e-9:
                continue
            cmd = pt.position_command(x, th, want)
            np.testing.assert_allclose(project(om, cmd), want, atol=1e-9)
            done += 1
    assert done > 150


def test_decoupled_command_leaves_a_residual_that_grows_with_the_error() -> None:
    tilt = 23 * DEG

    def residual(limit: float) -> float:
        worst = 0.0
        for om, th in _saccade_grid(tilt, n=25, limit=limit):
            x = project(om, th)
            if np.all(np.isfinite(x)):
                after = project(om, pt.decoupled_command(x, th))
                worst = max(worst, float(np.linalg.norm(after)))
        return worst

    r = [residual(limit * DEG) for limit in (5, 10, 20, 40, 60)]
    assert r[-1] > 0.05
    assert all(a < b for a, b in zip(r, r[1:], strict=False)), r
    assert r[0] < 0.05 * r[-1]


def test_decoupled_command_formula() -> None:
    rng = np.random.default_rng(RNG_SEED)
    x = rng.uniform(-1, 1, (20, 2))
    th = rng.uniform(-1, 1, (20, 2))
    expected = th + np.column_stack([np.arctan(x[:, 0]), -np.arctan(x[:, 1])])
    np.testing.assert_allclose(pt.decoupled_command(x, th), expected, rtol=1e-12)


# --- smooth pursuit in closed loop -------------------------------------------------------


def _simulate(
    law: Callable[[Arr, Arr, Arr, Arr], Arr],
    om0: Arr,
    om_dot: Arr,
    th0: Arr,
    dt: float = 1e-3,
    steps: int = 1500,
) -> Arr:
    """Euler simulation; the image velocity is measured by backward differences.

    Returns the image trace. The scenarios stay well away from the singular row, where
    holding the image still needs unbounded pan rates.
    """
    th, th_dot = th0.copy(), np.zeros(2)
    x_prev = project(om0, th)
    trace = [x_prev]
    for k in range(1, steps):
        t = k * dt
        x = project(om0 + t * om_dot, th)
        x_dot = (x - x_prev) / dt
        th_dot = law(x, x_dot, th, th_dot)
        th = th + dt * th_dot
        x_prev = x
        trace.append(x)
        assert abs(x[1] * math.sin(th[1]) + math.cos(th[1])) > 0.2
    return np.array(trace)


@pytest.mark.parametrize(
    ("om0", "om_dot", "th0"),
    [
        ((0.25, 0.3), (0.3, -0.2), (0.0, 0.2)),
        ((-0.5, 0.5), (-0.4, 0.2), (0.1, 0.3)),
        ((1.0, -0.4), (0.5, 0.5), (0.7, -0.6)),
    ],
)
def test_velocity_command_keeps_a_moving_target_still(
    om0: tuple[float, float], om_dot: tuple[float, float], th0: tuple[float, float]
) -> None:
    om0_, om_dot_, th0_ = np.array(om0), np.array(om_dot), np.array(th0)
    trace = _simulate(pt.velocity_command, om0_, om_dot_, th0_)
    drift = np.abs(trace[2:] - trace[1]).max()
    assert drift < 2e-3
    still = _simulate(lambda x, v, th, thd: np.zeros(2), om0_, om_dot_, th0_)
    assert np.abs(still[-1] - still[0]).max() > 100 * drift  # the test can fail


def test_pursuit_velocity_keeps_a_moving_target_still() -> None:
    om0, om_dot, th = np.array([0.4, 0.6]), np.array([-0.5, 0.25]), np.array([0.1, 0.3])
    dt = 1e-3
    x0 = project(om0, th)
    worst = 0.0
    for k in range(1, 1500):
        om = om0 + (k - 1) * dt * om_dot
        x = project(om, th)
        th = th + dt * pt.pursuit_velocity(x, th, om_dot)
        worst = max(worst, float(np.abs(project(om0 + k * dt * om_dot, th) - x0).max()))
    assert worst < 2e-3


# --- singularities and finiteness ----------------------------------------------------------


@pytest.mark.parametrize("tilt", [0.3, -0.8, 1.2, -1.4])
@pytest.mark.parametrize("xs", [0.0, 0.4, -1.7], ids=["pan-axis", "x=0.4", "x=-1.7"])
def test_velocity_laws_refuse_the_singular_row(tilt: float, xs: float) -> None:
    th = np.array([0.2, tilt])
    x = np.array([xs, -math.cos(tilt) / math.sin(tilt)])
    assert abs(pt.singularity_margin(x, th)) < 1e-12
    with pytest.raises(pt.SingularityError):
        pt.velocity_command(x, np.array([0.1, 0.0]), th, np.zeros(2))
    with pytest.raises(pt.SingularityError):
        pt.pursuit_velocity(x, th, np.array([0.1, 0.1]))
    # batched, one singular point among regular ones
    xb = np.array([[0.0, 0.0], x, [0.1, 0.1]])
    thb = np.tile(th, (3, 1))
    with pytest.raises(pt.SingularityError):
        pt.velocity_command(xb, np.zeros((3, 2)), thb, np.zeros((3, 2)))
    with pytest.raises(pt.SingularityError):
        pt.pursuit_velocity(xb, thb, np.ones((3, 2)))
    assert issubclass(pt.SingularityError, ValueError)


def test_position_command_refuses_a_target_on_the_pan_axis() -> None:
    for tilt in (0.5, -0.9):
        th = np.array([0.3, tilt])
        x = np.array([0.0, -math.cos(tilt) / math.sin(tilt)])
        # that image point is the pan axis' direction
        ray = ray_in_world(x, th)
        assert math.hypot(ray[0], ray[2]) < 1e-12 * np.linalg.norm(ray)
        with pytest.raises(pt.SingularityError):
            pt.position_command(x, th)


def test_position_command_is_exact_across_the_singular_row() -> None:
    """Off the pan axis the row y sin α_t + cos α_t = 0 is an ordinary target (δ_p = ±90°)."""
    for tilt in (0.5, -0.9):
        th = np.array([0.3, tilt])
        y = -math.cos(tilt) / math.sin(tilt)
        for xs in (-0.5, 0.8):
            for dy in (-1e-3, 0.0, 1e-3):
                x = np.array([xs, y + dy])
                om = world_angles(ray_in_world(x, th))
                cmd = pt.position_command(x, th)
                assert np.all(np.isfinite(cmd))
                np.testing.assert_allclose(project(om, cmd), [0.0, 0.0], atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(image_and_pose(1e-6), vec2(rates), vec2(rates), vec2(rates))
def test_nothing_returns_nan_or_inf_inside_the_domain(
    case: tuple[Arr, Arr], x_dot: Arr, th_dot: Arr, om_dot: Arr
) -> None:
    x, th = case
    outputs = [
        pt.target_angles(x, th),
        pt.angular_error(x, th),
        pt.position_command(x, th),
        pt.decoupled_command(x, th),
        *pt.jacobians(x, th),
        pt.velocity_command(x, x_dot, th, th_dot),
        pt.velocity_command(x, x_dot, th, th_dot, om_dot),
        pt.pursuit_velocity(x, th, om_dot),
        pt.decoupled_velocity_command(x_dot, th, th_dot),
        pt.egomotion(x, th, th_dot),
        pt.image_velocity(x, th, om_dot, th_dot),
        np.asarray(pt.singularity_margin(x, th)),
    ]
    for out in outputs:
        assert np.all(np.isfinite(out))
    om = pt.target_angles(x, th)
    assert np.all(np.isfinite(pt.image_point(om, th)))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(coords, coords, pans, tilts), min_size=2, max_size=6))
def test_batches_agree_with_single_points(rows: list[tuple[float, float, float, float]]) -> None:
    data = np.array(rows)
    x, th = data[:, :2], data[:, 2:]
    assume(np.all(np.abs(x[:, 1] * np.sin(th[:, 1]) + np.cos(th[:, 1])) > 1e-3))
    v = np.full_like(x, 0.2)
    batched = {
        "target_angles": pt.target_angles(x, th),
        "angular_error": pt.angular_error(x, th),
        "position_command": pt.position_command(x, th),
        "velocity_command": pt.velocity_command(x, v, th, v),
        "pursuit_velocity": pt.pursuit_velocity(x, th, v),
        "egomotion": pt.egomotion(x, th, v),
        "jacobians": np.stack(pt.jacobians(x, th), axis=1),
    }
    for k in range(len(x)):
        single = {
            "target_angles": pt.target_angles(x[k], th[k]),
            "angular_error": pt.angular_error(x[k], th[k]),
            "position_command": pt.position_command(x[k], th[k]),
            "velocity_command": pt.velocity_command(x[k], v[k], th[k], v[k]),
            "pursuit_velocity": pt.pursuit_velocity(x[k], th[k], v[k]),
            "egomotion": pt.egomotion(x[k], th[k], v[k]),
            "jacobians": np.stack(pt.jacobians(x[k], th[k]), axis=0),
        }
        for name, value in single.items():
            np.testing.assert_allclose(batched[name][k], value, rtol=1e-9, atol=1e-12, err_msg=name)


def test_desired_point_command_batches_agree_with_single_points() -> None:
    want = np.array([0.25, -0.1])
    cases = [(om, th) for om, th in _saccade_grid(20 * DEG, n=7) if abs(om[1]) < 70 * DEG]
    om = np.array([c[0] for c in cases])
    th = np.array([c[1] for c in cases])
    x = np.array([project(o, t) for o, t in cases])
    batch = pt.position_command(x, th, want)
    assert batch.shape == (len(cases), 2)
    for k in range(len(cases)):
        np.testing.assert_allclose(batch[k], pt.position_command(x[k], th[k], want), atol=1e-12)
        np.testing.assert_allclose(project(om[k], batch[k]), want, atol=1e-9)


def test_error_form_functions_broadcast_over_tilts() -> None:
    rng = np.random.default_rng(RNG_SEED)
    delta = rng.uniform(-0.8, 0.8, (9, 2))
    tilt = rng.uniform(-0.6, 0.6, 9)
    exact = pt.image_point_from_error(delta, tilt)
    approx = pt.approx_image_point(delta, tilt)
    assert exact.shape == (9, 2) and approx.shape == (9, 2)
    for k in range(9):
        np.testing.assert_allclose(exact[k], pt.image_point_from_error(delta[k], tilt[k]))
        np.testing.assert_allclose(approx[k], pt.approx_image_point(delta[k], tilt[k]))
        truth = project(np.array([delta[k, 0], tilt[k] + delta[k, 1]]), np.array([0.0, tilt[k]]))
        np.testing.assert_allclose(exact[k], truth, rtol=1e-9, atol=1e-12)
