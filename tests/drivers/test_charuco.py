"""ChArUco boards and camera calibration through OpenCV, on small rendered views."""

from __future__ import annotations

import math

import numpy as np
import pytest

from foveate.control.cameras import Perspective
from foveate.drivers.charuco import (
    BoardError,
    BoardSpec,
    CameraCalibrationError,
    ViewSelector,
    board_image,
    calibrate_camera,
    detect_board,
    printable_board,
)
from foveate.sim_backend.board_view import BoardScene, facing_board_pose

SPEC = BoardSpec(7, 5, 0.03, 0.022)
TRUE = Perspective(np.array([[330.0, 0, 205.0], [0, 330.0, 148.0], [0, 0, 1]]), [-0.15, 0.02, 0, 0])
SIZE = (400, 300)


def test_parse_takes_the_section_s_keys_over_a_base() -> None:
    b = BoardSpec.parse("squares_x=9, square_mm=50,marker_mm=40", SPEC)
    assert (b.squares_x, b.squares_y, b.square_m, b.marker_m) == (9, 5, 0.05, 0.04)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("squares_x=abc", "not key=number"),
        ("colour=red", "unknown key 'colour'"),
        ("marker_mm=40", "marker_mm=40 must be positive and below square_mm=30"),
        ("dictionary=DICT_NOPE", "not an OpenCV dictionary"),
        ("squares_x=2", "need >= 3x3"),
    ],
)
def test_bad_board_specs_say_what_is_wrong(text: str, match: str) -> None:
    with pytest.raises(BoardError, match=match):
        BoardSpec.parse(text, SPEC)


def test_printable_board_is_at_its_true_size() -> None:
    img = printable_board(SPEC, dpi=200)
    px_per_mm = 200 / 25.4
    margin = round(0.01 * 200 / 0.0254)
    assert img.shape[1] == pytest.approx(210 * px_per_mm + 2 * margin, abs=2)
    # the board itself, detected in its own image at the true scale
    view = detect_board(img, SPEC)
    assert view is not None and len(view.ids) == (7 - 1) * (5 - 1)
    d = np.linalg.norm(view.corners_px[1] - view.corners_px[0])
    assert d == pytest.approx(30 * px_per_mm, rel=0.01)


def test_a_board_of_another_spec_is_not_found() -> None:
    img = board_image(SPEC, 4000.0, margin_px=20)
    assert detect_board(img, BoardSpec(7, 5, 0.03, 0.022, "DICT_5X5_50")) is None


def _scene(turn: np.ndarray, d: float = 0.28) -> BoardScene:
    """The board ``d`` ahead, turned by ``turn`` about its centre (as a user holds it)."""
    R, t = facing_board_pose(d, 0.0, 0.0, SPEC.size_m)
    centre = R @ np.array([0.5 * SPEC.size_m[0], 0.5 * SPEC.size_m[1], 0.0]) + t
    R2 = turn @ R
    t2 = centre - R2 @ np.array([0.5 * SPEC.size_m[0], 0.5 * SPEC.size_m[1], 0.0])
    img = board_image(SPEC, 330.0 / d)
    return BoardScene(TRUE, SIZE, img, SPEC.size_m, R2, t2, noise_sigma=1.0, seed=2)


@pytest.fixture(scope="module")
def views() -> list:
    from foveate.control.rotations import Rx, Ry

    selector = ViewSelector(SIZE)
    for turn in (np.eye(3), Ry(0.6), Rx(-0.6), Ry(-0.6), Rx(0.6)):
        scene = _scene(turn)
        for p in np.radians([-20, 0, 20]):
            for t in np.radians([-14, 14]):
                selector.offer(detect_board(scene.render((p, t)), SPEC))
    # the same view again is a duplicate
    before = selector.rejected_duplicate
    assert not selector.offer(detect_board(scene.render((math.radians(20), 0.24)), SPEC))
    assert selector.rejected_duplicate == before + 1
    return selector.views


def test_calibration_recovers_the_true_lens(views: list) -> None:
    # a short version of the bring-up (few, small views): within a few standard deviations
    assert len(views) >= 20
    fit = calibrate_camera(views, SIZE)
    K = fit.camera.K
    assert K[0, 0] == pytest.approx(330.0, rel=0.025)
    assert K[1, 1] == pytest.approx(330.0, rel=0.025)
    assert abs(K[0, 2] - 205.0) < 5 and abs(K[1, 2] - 148.0) < 5
    assert fit.camera.dist[0] == pytest.approx(-0.15, abs=0.03)
    assert fit.rms_px < 0.5
    assert set(fit.std) >= {"fx", "fy", "cx", "cy", "k1"}


def test_too_few_views_are_refused(views: list) -> None:
    with pytest.raises(CameraCalibrationError, match="need at least 4"):
        calibrate_camera(views[:3], SIZE)


def test_blurred_views_are_rejected(views: list) -> None:
    import cv2

    scene_img = board_image(SPEC, 1200.0, margin_px=30)
    blurred = cv2.GaussianBlur(scene_img, (0, 0), 6)
    sel = ViewSelector((scene_img.shape[1], scene_img.shape[0]))
    view = detect_board(blurred, SPEC)
    if view is not None:  # found, but too soft to calibrate from
        assert not sel.offer(view)
        assert sel.rejected_blurred == 1
