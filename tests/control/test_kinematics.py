"""The loop's rig adapters (``foveate.control.kinematics``) against first principles.

Pan-tilt: the Fick head ``R(Θ) = Rx(-α_t) Ry(-α_p)`` (built here from ``cos``/``sin``),
target direction ``Ry(φ) Rx(ψ) e_z``, pinhole image ``(x/z, y/z)``.
Omni: the platform at ``α`` sees the world through ``Rz(-α)``; the image is the unified
catadioptric map ``x_i = (m-l) X / (Z + l r)``, ``y_i = -(m-l) Y / (Z + l r)``; world
angles are Eq. 58's ``φ = atan(-X / Y)``, ``ψ = atan(-Y / (Z + l r))`` in front (``Y > 0``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from first_principles import fick, rot_x, rot_y, rot_z
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from foveate.control.cameras import Catadioptric
from foveate.control.kinematics import Kinematics, OmniKinematics, PanTiltKinematics

Arr = NDArray[np.float64]

RNG_SEED = 4711
EXAMPLES = 150
H = 1e-5  # central-difference step

PT = PanTiltKinematics()

# --- first principles: pan-tilt -------------------------------------------------------


def direction(omega: Arr) -> Arr:
    return rot_y(float(omega[0])) @ rot_x(float(omega[1])) @ np.array([0.0, 0.0, 1.0])


def pinhole(omega: Arr, theta: Arr) -> Arr:
    c = fick(theta) @ direction(omega)
    if c[2] <= 0:
        return np.array([np.nan, np.nan])
    return c[:2] / c[2]


def pt_angles(x: Arr, theta: Arr) -> Arr:
    w = fick(theta).T @ np.array([x[0], x[1], 1.0])
    return np.array([math.atan2(w[0], w[2]), math.atan(-w[1] / math.hypot(w[0], w[2]))])


# --- first principles: omni -----------------------------------------------------------

CAMERAS = [Catadioptric.parabolic(0.5), Catadioptric.hyperbolic(1.0, 0.3)]


def cata(cam: Catadioptric, p: Arr) -> Arr:
    r = float(np.linalg.norm(p))
    den = p[2] + cam.l * r
    return np.array([(cam.m - cam.l) * p[0] / den, -(cam.m - cam.l) * p[1] / den])


def omni_image(cam: Catadioptric, P: Arr, alpha: float) -> Arr:
    return cata(cam, rot_z(-alpha) @ P)


def eq58(cam: Catadioptric, P: Arr) -> Arr:
    r = float(np.linalg.norm(P))
    return np.array([math.atan(-P[0] / P[1]), math.atan(-P[1] / (P[2] + cam.l * r))])


def random_world_point(rng: np.random.Generator) -> Arr:
    """A point in front of the omni rig (Y > 0), visible (Z + l r > 0 for these)."""
    return np.array([rng.uniform(-2, 2), rng.uniform(0.3, 3), rng.uniform(-0.5, 2)])


# --- pan-tilt ---------------------------------------------------------------------------


def test_pan_tilt_has_two_axes_and_satisfies_the_protocol() -> None:
    kin: Kinematics = PT
    assert kin.n_axes == 2


def test_pan_tilt_image_point_is_the_pinhole_projection() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(300):
        q = np.array([rng.uniform(-3, 3), rng.uniform(-1.2, 1.2)])
        omega = q + rng.uniform(-0.7, 0.7, 2)
        np.testing.assert_allclose(PT.image_point(omega, q), pinhole(omega, q), atol=1e-12)


def test_pan_tilt_target_behind_the_camera_has_no_image() -> None:
    x = PT.image_point(np.array([math.pi, 0.0]), np.zeros(2))
    assert not np.all(np.isfinite(x))


def test_pan_tilt_target_angles_back_project_the_image_point() -> None:
    rng = np.random.default_rng(RNG_SEED + 1)
    for _ in range(300):
        q = np.array([rng.uniform(-1, 1), rng.uniform(-1.2, 1.2)])
        x = rng.uniform(-0.8, 0.8, 2)
        got = PT.target_angles(x, q)
        want = pt_angles(x, q)
        assert got[1] == pytest.approx(want[1], abs=1e-12)
        # φ on the branch nearest the pan angle (the same direction as atan2's).
        assert math.remainder(got[0] - want[0], 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        assert abs(got[0] - q[0]) <= math.pi


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(
    st.floats(-3.0, 3.0),
    st.floats(-1.2, 1.2),
    st.floats(-0.9, 0.9),
    st.floats(-0.9, 0.9),
)
def test_pan_tilt_round_trip(pan: float, tilt: float, xi: float, yi: float) -> None:
    q = np.array([pan, tilt])
    x = np.array([xi, yi])
    omega = PT.target_angles(x, q)
    np.testing.assert_allclose(PT.image_point(omega, q), x, atol=1e-9)
    np.testing.assert_allclose(pinhole(omega, q), x, atol=1e-9)
    np.testing.assert_allclose(PT.target_angles(PT.image_point(omega, q), q), omega, atol=1e-9)


def test_pan_tilt_pose_for_puts_the_target_on_the_desired_point() -> None:
    rng = np.random.default_rng(RNG_SEED + 2)
    for _ in range(300):
        q = np.array([rng.uniform(-2, 2), rng.uniform(-0.8, 0.8)])
        omega = q + np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.4, 0.4)])
        for x_d in (np.zeros(2), rng.uniform(-0.3, 0.3, 2)):
            pose = PT.pose_for(omega, q, x_d)
            np.testing.assert_allclose(pinhole(omega, pose), x_d, atol=1e-9)
            assert abs(pose[0] - q[0]) <= math.pi + 1e-12


def test_pan_tilt_pose_for_the_centre_is_the_target_direction() -> None:
    q = np.array([4 * math.pi + 0.2, 0.1])  # two turns around
    pose = PT.pose_for(np.array([0.5, -0.3]), q, np.zeros(2))
    np.testing.assert_allclose(pose, [4 * math.pi + 0.5, -0.3], atol=1e-12)


def test_pan_tilt_pose_for_picks_the_tilt_nearest_the_head() -> None:
    """Two poses image a target at an off-centre x_d; the one nearest the current tilt."""
    omega, x_d = np.array([0.0, 0.2]), np.array([0.0, 0.3])
    for tilt in (0.0, 0.5):
        pose = PT.pose_for(omega, np.array([0.0, tilt]), x_d)
        np.testing.assert_allclose(pinhole(omega, pose), x_d, atol=1e-9)
    near = PT.pose_for(omega, np.zeros(2), x_d)
    assert abs(near[1] - (0.2 + math.atan(0.3))) < 1e-9


def image_rate(omega: Arr, omega_dot: Arr, q: Arr, q_dot: Arr) -> Arr:
    plus = pinhole(omega + H * omega_dot, q + H * q_dot)
    minus = pinhole(omega - H * omega_dot, q - H * q_dot)
    return (plus - minus) / (2 * H)


def test_pan_tilt_pursuit_zeroes_the_image_velocity_at_any_pose() -> None:
    rng = np.random.default_rng(RNG_SEED + 3)
    for _ in range(300):
        q = np.array([rng.uniform(-2, 2), rng.uniform(-1.0, 1.0)])
        omega = q + rng.uniform(-0.5, 0.5, 2)
        omega_dot = rng.uniform(-2, 2, 2)
        v = PT.pursuit(omega, omega_dot, q)
        np.testing.assert_allclose(image_rate(omega, omega_dot, q, v), 0.0, atol=1e-6)


def test_pan_tilt_pursuit_of_a_target_behind_is_zero() -> None:
    v = PT.pursuit(np.array([math.pi, 0.0]), np.array([1.0, 1.0]), np.zeros(2))
    np.testing.assert_array_equal(v, np.zeros(2))


def test_pan_tilt_decoupled_error_is_exact_at_zero_tilt_on_the_horizon() -> None:
    q = np.array([0.4, 0.0])
    x, x_d = np.array([0.3, 0.0]), np.array([-0.1, 0.0])
    pose = q + PT.decoupled_error(x, x_d, q)
    np.testing.assert_allclose(pinhole(pt_angles(x, q), pose), x_d, atol=1e-12)
    # ... and misses off the horizon at large tilt.
    q2 = np.array([0.4, 1.0])
    pose2 = q2 + PT.decoupled_error(x, x_d, q2)
    assert np.linalg.norm(pinhole(pt_angles(x, q2), pose2) - x_d) > 0.05


def test_pan_tilt_decoupled_rate_is_exact_at_the_image_centre() -> None:
    rng = np.random.default_rng(RNG_SEED + 4)
    for _ in range(50):
        q = np.array([rng.uniform(-1, 1), rng.uniform(-1.2, 1.2)])
        omega_dot = rng.uniform(-1, 1, 2)
        x_dot = image_rate(q.copy(), omega_dot, q, np.zeros(2))  # a still camera
        np.testing.assert_allclose(PT.decoupled_rate(x_dot, q), omega_dot, atol=1e-6)


# --- omni -------------------------------------------------------------------------------


@pytest.mark.parametrize("cam", CAMERAS)
def test_omni_image_point_is_the_catadioptric_projection(cam: Catadioptric) -> None:
    kin = OmniKinematics(cam)
    assert kin.n_axes == 1
    rng = np.random.default_rng(RNG_SEED + 5)
    for _ in range(200):
        P = random_world_point(rng)
        alpha = rng.uniform(-1.2, 1.2)
        got = kin.image_point(eq58(cam, P), np.array([alpha]))
        np.testing.assert_allclose(got, omni_image(cam, P, alpha), atol=1e-10)


@pytest.mark.parametrize("cam", CAMERAS)
def test_omni_target_angles_are_eq58(cam: Catadioptric) -> None:
    kin = OmniKinematics(cam)
    rng = np.random.default_rng(RNG_SEED + 6)
    for _ in range(200):
        P = random_world_point(rng)
        alpha = rng.uniform(-1.2, 1.2)
        x = omni_image(cam, P, alpha)
        np.testing.assert_allclose(
            kin.target_angles(x, np.array([alpha])), eq58(cam, P), atol=1e-10
        )


@pytest.mark.parametrize("cam", CAMERAS)
def test_omni_round_trip(cam: Catadioptric) -> None:
    kin = OmniKinematics(cam)
    rng = np.random.default_rng(RNG_SEED + 7)
    for _ in range(200):
        q = np.array([rng.uniform(-3, 3)])
        x = np.array([rng.uniform(-0.8, 0.8), rng.uniform(-0.9, -0.05)])
        omega = kin.target_angles(x, q)
        np.testing.assert_allclose(kin.image_point(omega, q), x, atol=1e-10)


@pytest.mark.parametrize("cam", CAMERAS)
def test_omni_pose_for_puts_the_target_on_the_front_y_axis(cam: Catadioptric) -> None:
    kin = OmniKinematics(cam)
    rng = np.random.default_rng(RNG_SEED + 8)
    for _ in range(200):
        P = random_world_point(rng)
        q = np.array([rng.uniform(-1.2, 1.2) + 2 * math.pi * rng.integers(-2, 3)])
        pose = kin.pose_for(eq58(cam, P), q, np.zeros(2))
        x = omni_image(cam, P, float(pose[0]))
        assert x[0] == pytest.approx(0.0, abs=1e-10)
        assert x[1] < 0  # in front of the rig, not behind
        assert abs(pose[0] - q[0]) <= math.pi + 1e-12  # the nearest turn


@pytest.mark.parametrize("cam", CAMERAS)
def test_omni_pursuit_at_the_goal_holds_the_target_on_the_y_axis(cam: Catadioptric) -> None:
    kin = OmniKinematics(cam)
    rng = np.random.default_rng(RNG_SEED + 9)
    for _ in range(100):
        P, P_dot = random_world_point(rng), rng.uniform(-1, 1, 3)
        omega = eq58(cam, P)
        omega_dot = (eq58(cam, P + H * P_dot) - eq58(cam, P - H * P_dot)) / (2 * H)
        q = kin.pose_for(omega, np.zeros(1), np.zeros(2))
        v = float(kin.pursuit(omega, omega_dot, q)[0])
        alpha = float(q[0])
        x_rate = (
            omni_image(cam, P + H * P_dot, alpha + H * v)
            - omni_image(cam, P - H * P_dot, alpha - H * v)
        ) / (2 * H)
        assert x_rate[0] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("cam", CAMERAS)
def test_omni_decoupled_error_is_the_angular_error(cam: Catadioptric) -> None:
    kin = OmniKinematics(cam)
    rng = np.random.default_rng(RNG_SEED + 10)
    for _ in range(100):
        P = random_world_point(rng)
        alpha = rng.uniform(-1.2, 1.2)
        x = omni_image(cam, P, alpha)
        err = float(kin.decoupled_error(x, np.zeros(2), np.array([alpha]))[0])
        x_new = omni_image(cam, P, alpha + err)
        assert x_new[0] == pytest.approx(0.0, abs=1e-10) and x_new[1] < 0
    np.testing.assert_array_equal(kin.decoupled_rate(np.array([0.3, 0.1]), np.zeros(1)), [0.0])


def test_omni_pursuit_holds_x_i_still_off_the_goal_pose() -> None:
    cam = CAMERAS[0]
    kin = OmniKinematics(cam)
    rng = np.random.default_rng(RNG_SEED + 11)
    for _ in range(20):
        P, P_dot = random_world_point(rng), rng.uniform(-1, 1, 3)
        omega = eq58(cam, P)
        omega_dot = (eq58(cam, P + H * P_dot) - eq58(cam, P - H * P_dot)) / (2 * H)
        alpha = float(kin.pose_for(omega, np.zeros(1), np.zeros(2))[0]) + 0.3
        v = float(kin.pursuit(omega, omega_dot, np.array([alpha]))[0])
        x_rate = (
            omni_image(cam, P + H * P_dot, alpha + H * v)
            - omni_image(cam, P - H * P_dot, alpha - H * v)
        ) / (2 * H)
        assert x_rate[0] == pytest.approx(0.0, abs=1e-6)


# --- the single-point path of the pan-tilt adapter: the laws' own values -------------

_angle = st.one_of(
    st.floats(-4.0, 4.0, allow_nan=False),
    st.sampled_from([0.0, -0.0, math.pi / 2, -math.pi / 2, math.pi, math.nan, math.inf]),
)


def _outcome(fn: object, *args: object) -> object:
    try:
        out = fn(*args)  # type: ignore[operator]
    except Exception as exc:  # noqa: BLE001 - the same failure is part of "the same result"
        return type(exc)
    arr = np.asarray(out)
    return arr.dtype, arr.shape, arr.tobytes()  # bit for bit (NaN and -0.0 included)


@settings(max_examples=500, deadline=None)
@given(w=st.lists(_angle, min_size=6, max_size=6))
def test_pan_tilt_single_point_is_the_laws(w: list[float]) -> None:
    from foveate.control import pan_tilt

    kin = PanTiltKinematics()
    omega, omega_dot, q = np.array(w[0:2]), np.array(w[2:4]), np.array(w[4:6])
    assert _outcome(kin.pursuit, omega, omega_dot, q) == _outcome(
        pan_tilt.target_pursuit_velocity, omega, omega_dot, q
    )
    assert _outcome(kin.pose_for, omega, q, np.zeros(2)) == _outcome(
        pan_tilt.pose_for_target, omega, q
    )
    x = np.array(w[0:2]) * 0.5  # an image point
    assert _outcome(kin.target_angles, x, q) == _outcome(pan_tilt.target_angles, x, q)


def test_pan_tilt_other_inputs_take_the_laws_own_dispatch() -> None:
    kin = PanTiltKinematics()
    omega, omega_dot, q = [0.3, 0.1], np.array([0.5, -0.2], dtype=np.float32), (0.28, 0.12)
    from foveate.control import pan_tilt

    assert np.array_equal(
        kin.pursuit(omega, omega_dot, q),  # type: ignore[arg-type]
        pan_tilt.target_pursuit_velocity(omega, omega_dot, q),
    )
    many = np.array([[0.3, 0.1], [0.2, -0.4]])
    assert kin.pose_for(many, many, np.zeros(2)).shape == (2, 2)
