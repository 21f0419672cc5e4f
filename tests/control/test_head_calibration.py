"""Head calibration on synthetic views: exact projections of a board's corners (plus noise)
from a head with known zero errors and camera mount."""

from __future__ import annotations

import math

import numpy as np
import pytest

from foveate.control.cameras import Perspective
from foveate.control.head_calibration import (
    HeadCalibrationError,
    HeadView,
    corrected_axis,
    solve_head,
)
from foveate.control.mount import absorb_pitch, camera_axes
from foveate.control.rotations import Rx, Ry, fick_rotation

CAM = Perspective(np.array([[300.0, 0, 320], [0, 300.0, 240], [0, 0, 1]]), [-0.1, 0.01, 0, 0, 0])
RPY = np.radians([1.5, 2.0, -2.5])
OFFSET = np.array([0.015, -0.02, 0.025])
ZERO = np.radians([2.0, -1.5])
GRID = np.stack(np.meshgrid(np.arange(8) * 0.04, np.arange(6) * 0.04), -1).reshape(-1, 2)
BOARD_OBJ = np.column_stack([GRID, np.zeros(len(GRID))])
# the board 0.6 m ahead, facing the head, slightly turned
R_WB = Ry(0.1) @ Rx(-0.05)
T_WB = R_WB @ np.array([-0.14, -0.1, 0.6])


def _views(
    pans_deg: np.ndarray, tilts_deg: np.ndarray, noise_px: float, pan_sign: float = 1.0
) -> list[HeadView]:
    rng = np.random.default_rng(3)
    C = camera_axes(RPY)
    out = []
    for p in np.radians(pans_deg):
        for t in np.radians(tilts_deg):
            q = np.array([p, t])  # what the encoders report with a zero-offset config
            true = np.array([ZERO[0] + pan_sign * p, ZERO[1] + t])
            P_c = (((BOARD_OBJ @ R_WB.T + T_WB) @ fick_rotation(true).T) - OFFSET) @ C
            px = CAM.to_pixels(P_c[:, :2] / P_c[:, 2:3])
            out.append(HeadView(q, BOARD_OBJ, px + rng.normal(0, noise_px, px.shape)))
    return out


def _start(views: list[HeadView]) -> tuple[np.ndarray, np.ndarray]:
    # a rough first pose (the solvePnP a caller would give): the board in the first view's
    # camera frame, mount and zeros ignored, then disturbed
    R0 = fick_rotation(views[0].q_rad)
    return R0 @ R_WB @ Rx(0.03), R0 @ T_WB + 0.02


def test_recovers_the_tilt_offset_roll_yaw_and_offset() -> None:
    views = _views(np.linspace(-20, 20, 5), np.linspace(-15, 15, 4), noise_px=0.1)
    fit = solve_head(views, CAM, _start(views))
    rpy_eq, tau = absorb_pitch(RPY)
    assert math.degrees(abs(fit.tilt_offset_rad - (ZERO[1] + tau))) < 0.02
    assert math.degrees(abs(fit.roll_rad - rpy_eq[0])) < 0.02
    assert math.degrees(abs(fit.yaw_rad - rpy_eq[2])) < 0.02
    offset_eq = camera_axes(rpy_eq) @ camera_axes(RPY).T @ OFFSET
    np.testing.assert_allclose(fit.offset_m, offset_eq, atol=0.002)
    assert fit.rms_px < 0.2
    assert "offset" in fit.solved and "pan_zero" in fit.fixed and "pitch" in fit.fixed


def test_without_noise_the_fit_is_exact() -> None:
    views = _views(np.linspace(-20, 20, 4), np.linspace(-15, 15, 3), noise_px=0.0)
    fit = solve_head(views, CAM, _start(views))
    assert fit.rms_px < 1e-5
    rpy_eq, tau = absorb_pitch(RPY)
    assert fit.tilt_offset_rad == pytest.approx(ZERO[1] + tau, abs=1e-7)


def test_too_few_views_are_refused() -> None:
    views = _views(np.array([0.0, 10.0]), np.array([0.0, 10.0]), 0.1)
    with pytest.raises(HeadCalibrationError, match="only 4 poses saw the board"):
        solve_head(views, CAM, _start(views))


def test_degenerate_poses_are_refused() -> None:
    views = _views(np.linspace(-20, 20, 6), np.array([5.0]), 0.1)
    with pytest.raises(HeadCalibrationError, match="degenerate poses: the tilt angles"):
        solve_head(views, CAM, _start(views))


def test_a_reversed_axis_is_refused_when_asked_with_the_direction_to_set() -> None:
    views = _views(np.linspace(-20, 20, 5), np.linspace(-15, 15, 3), 0.1, pan_sign=-1.0)
    with pytest.raises(HeadCalibrationError, match="the pan axis turns the wrong way.*direction"):
        solve_head(views, CAM, _start(views), fix_directions=False)


def test_a_reversed_pan_is_found_and_the_rest_solved_as_usual() -> None:
    views = _views(np.linspace(-20, 20, 5), np.linspace(-15, 15, 3), 0.1, pan_sign=-1.0)
    fit = solve_head(views, CAM, _start(views))
    assert fit.reversed == ("pan",)
    rpy_eq, tau = absorb_pitch(RPY)
    assert math.degrees(abs(fit.tilt_offset_rad - (ZERO[1] + tau))) < 0.02
    assert math.degrees(abs(fit.roll_rad - rpy_eq[0])) < 0.02
    assert fit.rms_px < 0.2
    # the pan's zero stays the configured one; its direction flips
    assert corrected_axis("pan", 0.1, 1, fit) == (0.1, -1)


def test_a_reversed_tilt_is_found_with_its_zero() -> None:
    # the encoders read q = z + d·s with a configured zero z of 3° and d = +1; the servo's
    # true direction is -1: the true tilt is ZERO + τ - s = (ZERO + τ + z) - q
    z = math.radians(3.0)
    views = _views(np.linspace(-20, 20, 5), np.linspace(-15, 15, 3), 0.1)
    flipped = [HeadView(v.q_rad * [1.0, -1.0] + [0.0, z], v.object_m, v.image_px) for v in views]
    fit = solve_head(flipped, CAM, _start(flipped))
    assert fit.reversed == ("tilt",)
    rpy_eq, tau = absorb_pitch(RPY)
    zero, direction = corrected_axis("tilt", z, 1, fit)
    assert direction == -1
    # calibrated: joint = zero - s must be the true ZERO + τ - s
    assert math.degrees(abs(zero - (ZERO[1] + tau))) < 0.02
    assert math.degrees(abs(fit.yaw_rad - rpy_eq[2])) < 0.02
    with pytest.raises(HeadCalibrationError, match="the tilt axis turns the wrong way"):
        solve_head(flipped, CAM, _start(flipped), fix_directions=False)


def test_a_head_with_no_reversed_axis_keeps_its_directions() -> None:
    views = _views(np.linspace(-20, 20, 5), np.linspace(-15, 15, 3), 0.1)
    fit = solve_head(views, CAM, _start(views))
    assert fit.reversed == ()
    assert corrected_axis("tilt", 0.01, -1, fit) == (0.01 + fit.tilt_offset_rad, -1)
