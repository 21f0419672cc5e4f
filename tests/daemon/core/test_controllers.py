"""The control laws (``foveate.daemon.core.controllers``) against first principles.

The ground truth is built here (``conftest.project``): the Fick head's world → camera
rotation ``Rx(-α_t) Ry(-α_p)`` and the pinhole. A saccade command is right when the
target, seen from the commanded pose, lands on the desired image point; a pursuit
command is right when, moving the head at the commanded rate while the target moves,
the target's image point stays put (central differences over a small ``dt``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.control.cameras import Catadioptric
from foveate.control.estimators import Estimate
from foveate.control.kinematics import OmniKinematics, PanTiltKinematics
from foveate.daemon.core.controllers import (
    Controller,
    ControllerKind,
    DecoupledController,
    ExactController,
    OracleController,
    OracleUnavailableError,
    PixelPidController,
    TickInput,
    UnknownControllerError,
    make_controller,
)

from .conftest import Arr, back_project, project

RNG_SEED = 20240611
DEG = math.pi / 180
KIN = PanTiltKinematics()
H = 1e-5  # central-difference step, s


def estimate(omega: Arr, omega_dot: Arr | None = None, t_s: float = 1.0) -> Estimate:
    od = np.zeros(2) if omega_dot is None else np.asarray(omega_dot, dtype=float)
    return Estimate(t_s, np.asarray(omega, dtype=float), od, np.eye(4) * 1e-6)


def tick(
    q: Arr,
    *,
    est: Estimate | None = None,
    x: Arr | None = None,
    q_at_x: Arr | None = None,
    x_dot: Arr | None = None,
    q_dot_at_x: Arr | None = None,
    x_d: Arr | None = None,
    q_dot: Arr | None = None,
    t_s: float = 1.0,
    dt_s: float = 0.01,
    new: bool = True,
) -> TickInput:
    n = len(q)
    return TickInput(
        t_s=t_s,
        t_cmd_s=t_s + 0.002,
        q=np.asarray(q, dtype=float),
        q_dot=np.zeros(n) if q_dot is None else np.asarray(q_dot, dtype=float),
        estimate=est,
        x=x,
        q_at_x=q_at_x,
        x_dot=x_dot,
        x_d=np.zeros(2) if x_d is None else np.asarray(x_d, dtype=float),
        dt_s=dt_s,
        new_measurement=new,
        q_dot_at_x=q_dot_at_x,
    )


def image_velocity(omega: Arr, omega_dot: Arr, q: Arr, q_dot: Arr) -> Arr:
    """d/dt of the projection of a target moving at ``omega_dot`` under a head moving at
    ``q_dot``, by central differences."""
    plus = project(omega + H * omega_dot, q + H * q_dot)
    minus = project(omega - H * omega_dot, q - H * q_dot)
    return (plus - minus) / (2 * H)


def random_case(rng: np.random.Generator) -> tuple[Arr, Arr, Arr, Arr]:
    """(omega, omega_dot, q, x_d) with the target in front and a reachable x_d."""
    q = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-0.6, 0.6)])
    omega = q + np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3)])
    omega_dot = rng.uniform(-1.0, 1.0, 2)
    x_d = rng.uniform(-0.25, 0.25, 2)
    return omega, omega_dot, q, x_d


# --- exact ----------------------------------------------------------------------------


def test_exact_saccade_puts_the_target_on_the_desired_point() -> None:
    rng = np.random.default_rng(RNG_SEED)
    ctrl = ExactController(KIN, position_gain=10.0)
    for _ in range(300):
        omega, _od, q, x_d = random_case(rng)
        for xd in (x_d, np.zeros(2)):
            goal = ctrl.saccade(tick(q, est=estimate(omega), x_d=xd))
            assert goal is not None
            np.testing.assert_allclose(project(omega, goal), xd, atol=1e-9)


def test_exact_saccade_to_the_centre_points_the_optical_axis_at_the_target() -> None:
    ctrl = ExactController(KIN, position_gain=10.0)
    omega = np.array([0.7, -0.35])
    goal = ctrl.saccade(tick(np.array([0.1, 0.2]), est=estimate(omega)))
    assert goal is not None
    # The optical axis (camera z) in world coordinates is the target direction.
    from .conftest import direction, head_rotation

    axis = head_rotation(goal).T @ np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(axis, direction(omega), atol=1e-12)


def test_exact_saccade_takes_the_pan_branch_nearest_the_head() -> None:
    ctrl = ExactController(KIN, position_gain=10.0)
    q = np.array([2 * math.pi + 0.1, 0.0])  # the head is one turn around
    goal = ctrl.saccade(tick(q, est=estimate(np.array([0.3, 0.1]))))
    assert goal is not None
    assert abs(goal[0] - q[0]) < 0.3
    np.testing.assert_allclose(project(np.array([0.3, 0.1]), goal), 0.0, atol=1e-9)


def test_exact_without_an_estimate_does_nothing() -> None:
    ctrl = ExactController(KIN, position_gain=10.0)
    inp = tick(np.array([0.2, 0.1]))
    assert ctrl.saccade(inp) is None
    assert ctrl.angular_error(inp) is None
    np.testing.assert_array_equal(ctrl.pursuit(inp), np.zeros(2))


def test_exact_pursuit_holds_the_target_still_in_the_image() -> None:
    rng = np.random.default_rng(RNG_SEED + 1)
    ctrl = ExactController(KIN, position_gain=0.0)
    for _ in range(200):
        omega, omega_dot, q, x_d = random_case(rng)
        inp = tick(q, est=estimate(omega, omega_dot), x_d=x_d)
        goal = ctrl.goal(inp)
        assert goal is not None
        v = ctrl.pursuit(tick(goal, est=estimate(omega, omega_dot), x_d=x_d))
        still = image_velocity(omega, omega_dot, goal, v)
        np.testing.assert_allclose(still, 0.0, atol=1e-7)
        # Not trivially so: with the head standing still the target moves.
        if np.linalg.norm(omega_dot) > 0.1:
            assert np.linalg.norm(image_velocity(omega, omega_dot, goal, np.zeros(2))) > 0.05


def test_exact_pursuit_adds_a_correction_proportional_to_the_pose_error() -> None:
    omega, omega_dot = np.array([0.4, 0.2]), np.array([0.3, -0.2])
    x_d = np.array([0.05, -0.02])
    k = 12.0
    ff_only = ExactController(KIN, position_gain=0.0)
    ctrl = ExactController(KIN, position_gain=k)
    est = estimate(omega, omega_dot)
    goal = ctrl.goal(tick(np.zeros(2), est=est, x_d=x_d))
    assert goal is not None
    offset = np.array([0.03, -0.02])
    q = goal + offset
    v = ctrl.pursuit(tick(q, est=est, x_d=x_d))
    ff = ff_only.pursuit(tick(q, est=est, x_d=x_d))
    np.testing.assert_allclose(v - ff, -k * offset, atol=1e-9)
    # The feedforward is the rate that holds the image still at the goal pose.
    np.testing.assert_allclose(image_velocity(omega, omega_dot, goal, ff), 0.0, atol=1e-7)


def test_the_deadband_zeroes_small_position_corrections_only() -> None:
    omega, omega_dot = np.array([0.2, 0.1]), np.array([0.5, 0.1])
    deadband, k = 0.01, 20.0
    est = estimate(omega, omega_dot)
    ctrl = ExactController(KIN, position_gain=k, deadband_rad=deadband)
    ff_only = ExactController(KIN, position_gain=0.0)
    goal = ctrl.goal(tick(np.zeros(2), est=est))
    assert goal is not None
    for offset, corrected in (
        (np.array([deadband * 0.99, 0.0]), False),
        (np.array([0.0, -deadband * 0.99]), False),
        (np.array([deadband * 0.5, deadband * 0.5]), False),
        (np.array([deadband * 1.01, 0.0]), True),
        (np.array([0.0, -deadband * 1.01]), True),
    ):
        q = goal + offset
        v = ctrl.pursuit(tick(q, est=est))
        ff = ff_only.pursuit(tick(q, est=est))
        if corrected:  # the whole error is corrected, not just what exceeds the band
            np.testing.assert_allclose(v - ff, -k * offset, atol=1e-9)
        else:  # the feedforward still runs
            np.testing.assert_array_equal(v, ff)
            assert np.linalg.norm(v) > 0.1


def test_exact_angular_error_is_the_largest_joint_error_to_the_goal() -> None:
    ctrl = ExactController(KIN, position_gain=1.0)
    omega = np.array([0.5, -0.1])
    assert ctrl.angular_error(tick(omega.copy(), est=estimate(omega))) == pytest.approx(
        0.0, abs=1e-12
    )
    err = ctrl.angular_error(tick(omega + np.array([0.02, -0.05]), est=estimate(omega)))
    assert err == pytest.approx(0.05, abs=1e-12)


# --- decoupled ------------------------------------------------------------------------


def exact_goal_from_image(x: Arr, q: Arr, x_d: Arr | None = None) -> Arr:
    ctrl = ExactController(KIN, position_gain=0.0)
    goal = ctrl.goal(tick(q, est=estimate(back_project(x, q)), x_d=x_d))
    assert goal is not None
    return goal


def test_decoupled_equals_exact_in_the_small_angle_limit() -> None:
    q = np.array([0.3, 0.0])
    dec = DecoupledController(KIN, position_gain=8.0)
    unit = np.array([0.6, -0.8])
    diffs = []
    for eps in (0.04, 0.02, 0.01):
        x = eps * unit
        g_dec = dec.goal(tick(q, x=x, q_at_x=q))
        assert g_dec is not None
        diff = float(np.max(np.abs(g_dec - exact_goal_from_image(x, q))))
        assert diff < eps**3  # third order in the error
        diffs.append(diff)
    assert diffs[0] / diffs[1] == pytest.approx(8.0, rel=0.05)


def test_decoupled_departs_from_exact_at_large_tilt() -> None:
    q = np.array([0.3, 60 * DEG])
    dec = DecoupledController(KIN, position_gain=8.0)
    x = np.array([0.02, 0.0])
    g_dec = dec.goal(tick(q, x=x, q_at_x=q))
    assert g_dec is not None
    g_exact = exact_goal_from_image(x, q)
    np.testing.assert_allclose(project(back_project(x, q), g_exact), 0.0, atol=1e-9)
    # At 60° tilt the pan error is atan(x / cos 60°), twice the decoupled atan(x):
    # a first-order miss, and the decoupled goal leaves the target off-centre.
    assert abs(g_dec[0] - g_exact[0]) > 0.4 * x[0]
    assert np.linalg.norm(project(back_project(x, q), g_dec)) > 0.005


def test_decoupled_goal_uses_the_pose_at_exposure() -> None:
    dec = DecoupledController(KIN, position_gain=8.0)
    x, q_at_x = np.array([0.01, 0.0]), np.array([0.2, 0.0])
    g = dec.goal(tick(np.array([0.5, 0.3]), x=x, q_at_x=q_at_x))
    assert g is not None
    np.testing.assert_allclose(g, q_at_x + np.array([math.atan(0.01), 0.0]), atol=1e-15)


def test_decoupled_honours_the_desired_point() -> None:
    dec = DecoupledController(KIN, position_gain=8.0)
    x_d = np.array([0.1, -0.05])
    q = np.array([0.0, 0.0])
    assert dec.goal(tick(q, x=x_d.copy(), q_at_x=q, x_d=x_d)) == pytest.approx(np.zeros(2))
    # At zero tilt the target on the horizontal row is placed exactly.
    x = np.array([0.3, 0.0])
    g = dec.goal(tick(q, x=x, q_at_x=q, x_d=np.array([0.1, 0.0])))
    assert g is not None
    np.testing.assert_allclose(project(back_project(x, q), g), [0.1, 0.0], atol=1e-12)


def test_decoupled_pursuit_recovers_the_target_rate_at_the_image_centre() -> None:
    """Eq. 56 is exact at the image centre: Ω̇ = Θ̇ + (ẋ / cos α_t, -ẏ)."""
    rng = np.random.default_rng(RNG_SEED + 2)
    dec = DecoupledController(KIN, position_gain=8.0)
    for _ in range(50):
        omega = np.array([rng.uniform(-1, 1), rng.uniform(-1.0, 1.0)])
        q = omega.copy()  # the target at the centre
        omega_dot, q_dot = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        x_dot = image_velocity(omega, omega_dot, q, q_dot)
        v = dec.pursuit(
            tick(q, x=np.zeros(2), q_at_x=q, x_dot=x_dot, q_dot_at_x=q_dot, q_dot=q_dot)
        )
        np.testing.assert_allclose(v, omega_dot, atol=1e-6)
        np.testing.assert_allclose(image_velocity(omega, omega_dot, q, v), 0.0, atol=1e-6)


def test_decoupled_pursuit_correction_and_missing_measurements() -> None:
    k = 8.0
    dec = DecoupledController(KIN, position_gain=k)
    q_at_x = np.array([0.1, 0.0])
    x = np.array([0.05, 0.0])
    q = q_at_x + np.array([0.01, 0.0])
    goal = dec.goal(tick(q, x=x, q_at_x=q_at_x))
    assert goal is not None
    # Without an image rate there is no feedforward: only the correction.
    v = dec.pursuit(tick(q, x=x, q_at_x=q_at_x))
    np.testing.assert_allclose(v, k * (goal - q), atol=1e-12)
    assert dec.goal(tick(q)) is None
    np.testing.assert_array_equal(dec.pursuit(tick(q)), np.zeros(2))


# --- pixel PID ------------------------------------------------------------------------


def test_pixel_pid_terms_against_a_hand_computation() -> None:
    kp, ki, kd, dt = 2.0, 3.0, 0.5, 0.01
    pid = PixelPidController(KIN, kp, ki, kd)
    assert pid.saccades is False
    q = np.zeros(2)
    x_d = np.array([0.02, -0.01])
    # Image errors (x - x_d); the joint error is (e_x, -e_y): image y is down.
    errors = [np.array([0.1, 0.05]), np.array([0.06, 0.07]), np.array([-0.02, 0.07])]
    integral = np.zeros(2)
    prev: Arr | None = None
    for k, e_img in enumerate(errors):
        out = pid.pursuit(tick(q, x=x_d + e_img, x_d=x_d, dt_s=dt, t_s=1.0 + k * dt))
        e = np.array([e_img[0], -e_img[1]])
        # the first measurement starts the integral; then each adds e over the time since
        integral = integral + (0.0 if prev is None else e * dt)
        d = np.zeros(2) if prev is None else (e - prev) / dt
        prev = e
        np.testing.assert_allclose(out, kp * e + ki * integral + kd * d, atol=1e-12)
    # Explicit numbers for the last step, in case the loop above shares a mistake:
    # e = (-0.02, -0.07), ∫ = (0.0004, -0.0014), ė = (-8, 0).
    np.testing.assert_allclose(out, [-0.04 + 0.0012 - 4.0, -0.14 - 0.0042], atol=1e-12)


def test_pixel_pid_holds_its_output_between_frames_and_resets_without_a_target() -> None:
    pid = PixelPidController(KIN, 2.0, 3.0, 0.5)
    q = np.zeros(2)
    first = pid.pursuit(tick(q, x=np.array([0.1, 0.0])))
    held = pid.pursuit(tick(q, x=np.array([0.1, 0.0]), new=False, t_s=1.01))
    np.testing.assert_array_equal(held, first)
    np.testing.assert_array_equal(pid.pursuit(tick(q, t_s=1.02)), np.zeros(2))
    assert pid.integral is None and pid.prev is None
    # After the reset there is no derivative kick from the old error.
    again = pid.pursuit(tick(q, x=np.array([-0.1, 0.0]), t_s=1.03))
    np.testing.assert_allclose(again, [2.0 * -0.1, 0.0], atol=1e-12)


def test_pixel_pid_integral_term_is_bounded() -> None:
    for ki in (1.0, 4.8):
        pid = PixelPidController(KIN, 0.0, ki, 0.0)
        q = np.zeros(2)
        for k in range(2000):
            out = pid.pursuit(tick(q, x=np.array([1.0, 1.0]), t_s=1.0 + k * 0.01))
        bound = PixelPidController.I_MAX_RAD_S
        np.testing.assert_allclose(out, [bound, -bound])
        # and it unwinds at once when the error changes sign (no stored excess)
        out = pid.pursuit(tick(q, x=np.array([-1.0, -1.0]), t_s=1.0 + 2000 * 0.01))
        np.testing.assert_allclose(out, [bound - ki * 0.01, -bound + ki * 0.01])


def test_pixel_pid_angular_error_and_no_goal() -> None:
    pid = PixelPidController(KIN, 2.0, 3.0, 0.5)
    inp = tick(np.zeros(2), x=np.array([0.2, -0.5]), x_d=np.array([0.1, 0.0]))
    assert pid.angular_error(inp) == pytest.approx(math.atan(0.5))
    assert pid.goal(inp) is None and pid.saccade(inp) is None
    assert pid.angular_error(tick(np.zeros(2))) is None


def test_pixel_pid_on_the_omni_rig_turns_toward_the_target() -> None:
    """One axis: a target right of the Y axis (x_i > 0, in front y_i < 0) is at
    δ = atan2(-x_i, -y_i) < 0, so the platform must turn negative."""
    kin = OmniKinematics(Catadioptric.parabolic(0.5))
    pid = PixelPidController(kin, 2.0, 0.0, 0.0)
    out = pid.pursuit(tick(np.zeros(1), x=np.array([0.1, -0.5])))
    assert out.shape == (1,)
    assert out[0] == pytest.approx(-0.2)


def test_pixel_pid_uses_the_time_between_measurements() -> None:
    kp, ki, kd, tick_s = 0.0, 1.0, 1.0, 0.005
    pid = PixelPidController(KIN, kp, ki, kd)
    q = np.zeros(2)
    e1, e2 = np.array([0.1, 0.0]), np.array([0.13, 0.0])
    pid.pursuit(tick(q, x=e1, t_s=1.0, dt_s=tick_s))
    pid.pursuit(tick(q, x=e1, t_s=1.005, dt_s=tick_s, new=False))
    pid.pursuit(tick(q, x=e1, t_s=1.010, dt_s=tick_s, new=False))
    out = pid.pursuit(tick(q, x=e2, t_s=1.015, dt_s=tick_s))  # the next frame, 15 ms on
    frame_s = 0.015
    derivative = (e2[0] - e1[0]) / frame_s  # 2 /s
    # the first measurement starts the integral; the second adds e2 over the 15 ms between
    assert out[0] == pytest.approx(derivative + ki * e2[0] * frame_s, rel=1e-9)


# --- oracle and make_controller ---------------------------------------------------------


def test_oracle_uses_the_true_target_not_the_estimate() -> None:
    true_omega, true_rate = np.array([0.3, -0.2]), np.array([0.4, 0.1])
    calls: list[float] = []

    def truth(t_s: float) -> tuple[Arr, Arr] | None:
        calls.append(t_s)
        return true_omega, true_rate

    oracle = OracleController(KIN, position_gain=0.0, truth=truth)
    wrong = estimate(np.array([-0.5, 0.4]), np.array([-1.0, 0.0]))
    x_d = np.array([0.05, 0.03])
    inp = tick(np.array([0.1, 0.0]), est=wrong, x_d=x_d, t_s=2.0)
    goal = oracle.saccade(inp)
    assert goal is not None
    np.testing.assert_allclose(project(true_omega, goal), x_d, atol=1e-9)
    assert calls[-1] == inp.t_cmd_s  # the truth at the time the command takes effect
    v = oracle.pursuit(tick(goal, est=wrong, x_d=x_d, t_s=2.0))
    np.testing.assert_allclose(image_velocity(true_omega, true_rate, goal, v), 0.0, atol=1e-7)


def test_oracle_falls_back_to_the_estimate_when_the_target_is_not_visible() -> None:
    oracle = OracleController(KIN, position_gain=0.0, truth=lambda t: None)
    omega = np.array([0.2, 0.1])
    goal = oracle.saccade(tick(np.zeros(2), est=estimate(omega)))
    assert goal is not None
    np.testing.assert_allclose(project(omega, goal), 0.0, atol=1e-9)
    assert oracle.saccade(tick(np.zeros(2))) is None


def test_make_controller_builds_each_kind() -> None:
    def truth(t_s: float) -> tuple[Arr, Arr] | None:
        return None

    expected: dict[ControllerKind, type[Controller]] = {
        ControllerKind.EXACT: ExactController,
        ControllerKind.DECOUPLED: DecoupledController,
        ControllerKind.PIXEL_PID: PixelPidController,
        ControllerKind.ORACLE: OracleController,
    }
    for kind, cls in expected.items():
        for name in (kind, kind.value):
            c = make_controller(name, KIN, position_gain=7.0, deadband_rad=0.002, truth=truth)
            assert type(c) is cls and c.name == kind.value
            assert c.kin is KIN
    exact = make_controller("exact", KIN, position_gain=7.0, deadband_rad=0.002)
    assert (exact.k, exact.deadband_rad, exact.saccades) == (7.0, 0.002, True)
    dec = make_controller("decoupled", KIN, position_gain=7.0, decoupled_gain=3.0)
    assert dec.k == 3.0
    assert make_controller("decoupled", KIN, position_gain=7.0).k == 7.0
    pid = make_controller("pixel-pid", KIN, position_gain=7.0, pid=(1.0, 2.0, 3.0))
    assert isinstance(pid, PixelPidController)
    assert (pid.kp, pid.ki, pid.kd, pid.saccades) == (1.0, 2.0, 3.0, False)


def test_make_controller_refuses_unknown_names_and_an_oracle_without_truth() -> None:
    with pytest.raises(UnknownControllerError, match="known: exact, decoupled, pixel-pid"):
        make_controller("pid", KIN, position_gain=1.0)
    with pytest.raises(ValueError):  # also a ValueError, for callers that catch that
        make_controller("Exact", KIN, position_gain=1.0)
    with pytest.raises(OracleUnavailableError):
        make_controller(ControllerKind.ORACLE, KIN, position_gain=1.0)
    with pytest.raises(ValueError):
        make_controller("oracle", KIN, position_gain=1.0, truth=None)


def test_reset_clears_the_pid_state() -> None:
    pid = PixelPidController(KIN, 1.0, 1.0, 1.0)
    pid.pursuit(tick(np.zeros(2), x=np.array([0.1, 0.1])))
    assert pid.integral is not None
    pid.reset()
    assert pid.integral is None and pid.prev is None and pid.out is None


# --- a property -------------------------------------------------------------------------


@settings(max_examples=150, deadline=None, derandomize=True)
@given(
    st.floats(-3.0, 3.0),
    st.floats(-1.0, 1.0),
    st.floats(-0.4, 0.4),
    st.floats(-0.3, 0.3),
    st.floats(-0.2, 0.2),
    st.floats(-0.2, 0.2),
)
def test_exact_saccade_property(
    pan: float, tilt: float, dp: float, dt: float, xd: float, yd: float
) -> None:
    q = np.array([pan, tilt])
    omega = np.array([pan + dp, max(-1.2, min(1.2, tilt + dt))])
    x_d = np.array([xd, yd])
    goal = ExactController(KIN, position_gain=1.0).saccade(tick(q, est=estimate(omega), x_d=x_d))
    assert goal is not None
    np.testing.assert_allclose(project(omega, goal), x_d, atol=1e-9)
    assert abs(goal[0] - q[0]) <= math.pi + 1e-9  # the nearest pan branch


class _ArraysOnly:
    """The pan-tilt kinematics without its single-point float forms (as another rig's
    adapter would be): the controller then goes through the array laws."""

    n_axes = 2
    range_m = None

    def __init__(self) -> None:
        self._kin = PanTiltKinematics()

    def pose_for(self, omega: Arr, q: Arr, x_d: Arr) -> Arr:
        return self._kin.pose_for(omega, q, x_d)

    def pursuit(self, omega: Arr, omega_dot: Arr, q: Arr) -> Arr:
        from foveate.control import pan_tilt

        return pan_tilt.target_pursuit_velocity(omega, omega_dot, q)


@settings(max_examples=300, deadline=None)
@given(
    w=st.lists(st.floats(-1.4, 1.4, allow_nan=False), min_size=6, max_size=6),
    gain=st.floats(0.0, 20.0),
)
def test_exact_pursuit_on_floats_is_the_array_laws(w: list[float], gain: float) -> None:
    fast = ExactController(PanTiltKinematics(), gain)
    slow = ExactController(_ArraysOnly(), gain)  # type: ignore[arg-type]
    inp = tick(w[4:6], est=estimate(w[0:2], w[2:4]))
    outs = []
    for ctrl in (fast, slow):
        try:
            v = ctrl.pursuit(inp)
            outs.append((v.dtype, v.shape, v.tobytes()))
        except ValueError as exc:
            outs.append(type(exc))
    assert outs[0] == outs[1]
