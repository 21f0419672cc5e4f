"""Detectors on rendered frames with known ground truth: colour blob and fiducial marker."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.control.cameras import Catadioptric, Perspective
from foveate.drivers import detectors
from foveate.drivers.blob_detector import ColorBlobDetector
from foveate.drivers.detectors import (
    DetectorFrameError,
    DetectorParameterError,
    UnknownDetectorError,
    detector_kinds,
    make_detector,
    register_detector,
)
from foveate.drivers.interfaces import Detector, Frame
from foveate.drivers.marker_detector import (
    MarkerDetector,
    diagonal_intersection,
    predefined_dictionary,
)
from foveate.sim_backend.targets import (
    TargetRenderError,
    disc_coverage,
    homography_from_corners,
    marker_center_px,
    render_disc,
    render_marker,
)

logger = logging.getLogger(__name__)

CAM = Perspective.from_focal(500.0, 320.0, 240.0)
BLUE_BGR = (200, 70, 30)  # hue ~ 106 (OpenCV scale)
GREEN_BGR = (40, 190, 60)  # hue ~ 62: the wrong-colour distractor
BLUE_LOW, BLUE_HIGH = (95, 120, 70), (120, 255, 255)


def _background(rng: np.random.Generator, h: int = 480, w: int = 640) -> np.ndarray:
    """Low-saturation texture (blurred random grey field) plus per-pixel colour noise."""
    coarse = rng.uniform(60, 190, (h // 16 + 1, w // 16 + 1)).astype(np.float32)
    field = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)[:h, :w]
    tint = 6.0 * rng.standard_normal((h, w, 3), dtype=np.float32)
    return np.clip(field[..., None] + tint, 0, 255).astype(np.uint8)


def _bar(image: np.ndarray, centre: tuple[float, float], length: float, width: float,
         angle_rad: float, bgr: tuple[int, int, int]) -> None:  # fmt: skip
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    half = np.array([[-length, -width], [length, -width], [length, width], [-length, width]]) / 2
    pts = half @ np.array([[c, s], [-s, c]]) + np.array(centre)
    cv2.fillConvexPoly(image, np.round(pts * 16).astype(np.int32), bgr, cv2.LINE_AA, shift=4)


def _with_distractors(image: np.ndarray, bgr: tuple[int, int, int]) -> None:
    """A wrong-colour disc, a same-colour speck below min area and a same-colour bar,
    all on the right of the image (x > 470)."""
    render_disc(image, (545.2, 90.7), 28.0, GREEN_BGR)
    render_disc(image, (540.0, 200.0), 2.2, bgr)
    _bar(image, (545.0, 330.0), 110.0, 14.0, 0.6, bgr)
    _bar(image, (560.0, 430.0), 70.0, 8.0, 0.0, bgr)


def _blob(**kw: object) -> ColorBlobDetector:
    params: dict[str, object] = {
        "min_area_px": 40.0,
        "max_area_px": 20000.0,
        "min_circularity": 0.6,
        "max_aspect": 1.6,
    }
    params.update(kw)
    return ColorBlobDetector(CAM, BLUE_LOW, BLUE_HIGH, **params)  # type: ignore[arg-type]


def _frame(image: np.ndarray, seq: int = 0, t_s: float = 0.0) -> Frame:
    return Frame(image=image, t_capture_s=t_s, seq=seq)


# --- renderers ----------------------------------------------------------------------------


def test_disc_coverage_has_the_disc_area_and_centroid() -> None:
    rows, cols, alpha = disc_coverage((100, 100), (40.37, 51.81), 12.3, supersample=8)
    assert alpha.sum() == pytest.approx(math.pi * 12.3**2, rel=2e-3)
    vs, us = np.mgrid[rows, cols]
    assert (alpha * us).sum() / alpha.sum() == pytest.approx(40.37, abs=0.01)
    assert (alpha * vs).sum() / alpha.sum() == pytest.approx(51.81, abs=0.01)
    assert alpha.max() == 1.0 and alpha.min() == 0.0
    assert np.any((alpha > 0.0) & (alpha < 1.0))  # partially covered edge pixels


def _coverage_by_every_sample(
    shape: tuple[int, int], centre: tuple[float, float], r: float, s: int
) -> np.ndarray:
    """The definition: per pixel, the share of its s × s samples (at the centres of an
    s × s grid over the pixel) within r of the centre, over the whole image."""
    h, w = shape
    offsets = (np.arange(s) + 0.5) / s - 0.5
    xs = (np.arange(w)[:, None] + offsets).ravel() - centre[0]
    ys = (np.arange(h)[:, None] + offsets).ravel() - centre[1]
    inside = ys[:, None] ** 2 + xs[None, :] ** 2 <= r * r
    out: np.ndarray = inside.reshape(h, s, w, s).sum(axis=(1, 3)) / (s * s)
    return out


@settings(max_examples=300, deadline=None)
@given(
    cx=st.floats(-8.0, 48.0),
    cy=st.floats(-8.0, 40.0),
    r=st.floats(0.01, 25.0),
    s=st.integers(1, 12),
    on_lattice=st.booleans(),
)
def test_disc_coverage_counts_exactly_the_samples_inside(
    cx: float, cy: float, r: float, s: int, on_lattice: bool
) -> None:
    if on_lattice:  # centres and radii on the sample lattice put samples on the circle
        cx, cy, r = (round(v * 2 * s) / (2 * s) for v in (cx, cy, r))
        r = max(r, 0.5 / s)
    shape = (33, 41)
    rows, cols, alpha = disc_coverage(shape, (cx, cy), r, supersample=s)
    full = np.zeros(shape)
    full[rows, cols] = alpha
    np.testing.assert_array_equal(full, _coverage_by_every_sample(shape, (cx, cy), r, s))


def test_render_disc_blends_edges_and_clips_at_the_border() -> None:
    img = np.zeros((40, 40, 3), np.uint8)
    render_disc(img, (2.0, 20.0), 10.0, (0, 0, 255))
    reds = img[..., 2]
    assert reds[20, 0] == 255 and reds[20, 11] == 255 and reds[20, 14] == 0
    edge = reds[20, 12]
    assert 60 < edge < 200  # anti-aliased: half the pixel at x = 12 is covered
    assert np.all(img[..., :2] == 0)


def test_render_disc_on_a_grey_image_blends_by_coverage() -> None:
    img = np.full((30, 30), 40, np.uint8)
    render_disc(img, (14.3, 15.6), 6.5, 240)
    rows, cols, alpha = disc_coverage(img.shape, (14.3, 15.6), 6.5)
    expected = np.full((30, 30), 40.0)
    expected[rows, cols] = alpha * 240 + (1 - alpha) * 40
    np.testing.assert_array_equal(img, np.rint(expected).astype(np.uint8))
    assert img[16, 14] == 240 and img[0, 0] == 40


def test_renderers_reject_bad_arguments() -> None:
    img = np.zeros((10, 10, 3), np.uint8)
    with pytest.raises(TargetRenderError, match="radius"):
        render_disc(img, (5, 5), -1.0, (1, 2, 3))
    with pytest.raises(TargetRenderError, match="colour"):
        render_disc(img, (5, 5), 2.0, (1, 2))
    with pytest.raises(TargetRenderError, match="DICT_NOPE"):
        render_marker(img, np.eye(3), 0, "DICT_NOPE")
    with pytest.raises(TargetRenderError, match="marker_id 99"):
        render_marker(img, np.eye(3), 99, "DICT_4X4_50")


# --- colour blob --------------------------------------------------------------------------


def test_blob_centroid_is_subpixel_among_distractors() -> None:
    rng = np.random.default_rng(1234)
    det = _blob()
    errors, size_errors = [], []
    for i in range(30):
        img = _background(rng)
        _with_distractors(img, BLUE_BGR)
        r = float(rng.uniform(4.5, 40.0))
        centre = rng.uniform([r + 5, r + 5], [460 - r, 475 - r])
        render_disc(img, centre, r, BLUE_BGR)
        obs = det.detect(_frame(img, seq=i, t_s=0.1 * i))
        assert obs is not None, f"disc r={r:.1f} at {centre} not found"
        errors.append(float(np.linalg.norm(obs.centroid_px - centre)))
        size_errors.append(abs(obs.size_px - 2 * r) / (2 * r))
        assert obs.seq == i and obs.t_capture_s == pytest.approx(0.1 * i)
        assert 0.8 < obs.confidence <= 1.0
    err = np.array(errors)
    logger.info("blob centroid error: mean %.4f px, max %.4f px", err.mean(), err.max())
    assert err.max() < 0.1, f"centroid error mean {err.mean():.4f} max {err.max():.4f} px"
    assert err.mean() < 0.04, f"centroid error mean {err.mean():.4f} px"
    assert max(size_errors) < 0.05


def test_binary_centroid_would_not_be_subpixel() -> None:
    # The soft weights matter: the plain mask centroid of the same discs is far worse.
    rng = np.random.default_rng(99)
    soft, hard = [], []
    det = _blob(downscale=1)
    for _ in range(20):
        img = _background(rng, 160, 160)
        r = float(rng.uniform(4.0, 9.0))
        centre = rng.uniform(40, 120, 2)
        render_disc(img, centre, r, BLUE_BGR)
        obs = det.detect(_frame(img))
        assert obs is not None
        soft.append(np.linalg.norm(obs.centroid_px - centre))
        mask = cv2.inRange(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), BLUE_LOW, BLUE_HIGH)
        m = cv2.moments(mask, binaryImage=True)
        hard.append(np.linalg.norm(np.array([m["m10"], m["m01"]]) / m["m00"] - centre))
    assert np.mean(soft) < 0.25 * np.mean(hard)


@settings(max_examples=60, deadline=None)
@given(
    cx=st.floats(30.0, 90.0),
    cy=st.floats(30.0, 90.0),
    r=st.floats(4.0, 25.0),
    seed=st.integers(0, 2**16),
)
def test_blob_centroid_property(cx: float, cy: float, r: float, seed: int) -> None:
    img = _background(np.random.default_rng(seed), 120, 120)
    render_disc(img, (cx, cy), r, BLUE_BGR)
    obs = _blob(max_aspect=1.5).detect(_frame(img))
    assert obs is not None
    assert np.linalg.norm(obs.centroid_px - (cx, cy)) < 0.1


def test_each_distractor_alone_is_rejected() -> None:
    rng = np.random.default_rng(5)
    det = _blob()
    img = _background(rng)
    assert det.detect(_frame(img)) is None  # absent target
    _with_distractors(img, BLUE_BGR)
    assert det.detect(_frame(img)) is None
    # the bar is only rejected by the shape gates: relaxing them accepts it
    loose = _blob(min_circularity=0.0, max_aspect=20.0)
    obs = loose.detect(_frame(img))
    assert obs is not None and obs.centroid_px[0] > 470
    # the speck is only rejected by the area gate
    tiny = _blob(min_area_px=5.0, open_kernel_px=0, downscale=1)
    assert tiny.detect(_frame(img)) is not None


def test_red_hue_wraps_around() -> None:
    orange_red, crimson = (20, 60, 220), (60, 20, 220)
    hues = [
        int(cv2.cvtColor(np.array([[c]], np.uint8), cv2.COLOR_BGR2HSV)[0, 0, 0])
        for c in (orange_red, crimson)
    ]
    assert hues[0] < 15 and hues[1] > 165  # both sides of the wrap
    wrapped = ColorBlobDetector(CAM, (165, 120, 70), (12, 255, 255), min_area_px=30)
    upper_only = ColorBlobDetector(CAM, (165, 120, 70), (179, 255, 255), min_area_px=30)
    for colour, upper_sees_it in ((orange_red, False), (crimson, True)):
        img = _background(np.random.default_rng(3))
        render_disc(img, (201.3, 150.6), 15.0, colour)
        obs = wrapped.detect(_frame(img))
        assert obs is not None
        assert np.linalg.norm(obs.centroid_px - (201.3, 150.6)) < 0.1
        assert (upper_only.detect(_frame(img)) is not None) is upper_sees_it


def test_x_norm_undoes_the_lens_distortion() -> None:
    K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
    cam = Perspective(K, dist=(-0.28, 0.09, 0.001, -0.0007, 0.0))
    x_true = np.array([0.36, -0.24])
    uv = cam.to_pixels(x_true)
    img = _background(np.random.default_rng(8))
    render_disc(img, uv, 9.0, BLUE_BGR)
    obs = ColorBlobDetector(cam, BLUE_LOW, BLUE_HIGH, min_area_px=30).detect(_frame(img))
    assert obs is not None
    np.testing.assert_allclose(obs.x_norm, cam.to_normalized(obs.centroid_px), atol=1e-12)
    assert np.linalg.norm(obs.x_norm - x_true) < 0.1 / 600.0 * 1.5
    # and the distortion is not negligible there: the plain K^-1 point is far off
    naive = (obs.centroid_px - K[:2, 2]) / 600.0
    assert np.linalg.norm(naive - x_true) > 50 * np.linalg.norm(obs.x_norm - x_true)


def test_catadioptric_camera_model() -> None:
    cam = Catadioptric.parabolic(0.5, K=np.array([[300.0, 0, 320.0], [0, 300.0, 240.0], [0, 0, 1]]))
    img = _background(np.random.default_rng(9))
    render_disc(img, (400.25, 100.5), 12.0, BLUE_BGR)
    obs = ColorBlobDetector(cam, BLUE_LOW, BLUE_HIGH).detect(_frame(img))
    assert obs is not None
    np.testing.assert_allclose(obs.x_norm, cam.to_normalized(obs.centroid_px))


def test_roi_restricts_the_search_and_keeps_image_coordinates() -> None:
    img = _background(np.random.default_rng(10))
    render_disc(img, (100.4, 300.7), 14.0, BLUE_BGR)
    inside = _blob(roi=(50, 250, 120, 120)).detect(_frame(img))
    assert inside is not None
    assert np.linalg.norm(inside.centroid_px - (100.4, 300.7)) < 0.1
    assert _blob(roi=(300, 0, 300, 200)).detect(_frame(img)) is None
    assert _blob(roi=(700, 500, 10, 10)).detect(_frame(img)) is None  # outside the image


def test_selection_largest_or_nearest_to_the_previous_detection() -> None:
    rng = np.random.default_rng(11)
    small_only = _background(rng)
    render_disc(small_only, (100.0, 100.0), 8.0, BLUE_BGR)
    both = small_only.copy()
    render_disc(both, (400.0, 300.0), 20.0, BLUE_BGR)

    largest = _blob()
    obs = largest.detect(_frame(both))
    assert obs is not None and obs.centroid_px[0] > 300

    nearest = _blob(select="nearest")
    first = nearest.detect(_frame(both))  # no previous detection yet: the largest
    assert first is not None and first.centroid_px[0] > 300
    nearest.reset()
    assert nearest.detect(_frame(small_only)) is not None
    follow = nearest.detect(_frame(both))
    assert follow is not None and follow.centroid_px[0] < 200


def test_blob_at_the_border_and_on_tiny_images() -> None:
    img = _background(np.random.default_rng(12))
    render_disc(img, (4.0, 200.0), 16.0, BLUE_BGR)  # a third of it outside the image
    obs = _blob(min_circularity=0.3).detect(_frame(img))
    assert obs is not None
    # the centroid is that of the visible part
    rows, cols, alpha = disc_coverage(img.shape[:2], (4.0, 200.0), 16.0)
    vs, us = np.mgrid[rows, cols]
    visible = np.array([(alpha * us).sum(), (alpha * vs).sum()]) / alpha.sum()
    assert visible[0] > 6.0
    assert np.linalg.norm(obs.centroid_px - visible) < 0.15
    for shape in ((1, 1, 3), (3, 5, 3), (7, 2, 3)):
        tiny = np.full(shape, 128, np.uint8)
        assert _blob(min_area_px=1.0).detect(_frame(tiny)) is None
        assert MarkerDetector(CAM).detect(_frame(tiny)) is None


def test_blob_rejects_a_grey_frame() -> None:
    with pytest.raises(DetectorFrameError, match="frame 7"):
        _blob().detect(Frame(np.zeros((20, 20), np.uint8), 0.0, 7))
    with pytest.raises(DetectorFrameError, match="uint8"):
        _blob().detect(Frame(np.zeros((20, 20, 3)), 0.0, 1))


@pytest.mark.parametrize(
    ("kw", "text", "key"),
    [
        ({"hsv_low": (180, 0, 0)}, "hsv_low[0] (hue)=180", "hsv_low"),
        ({"hsv_high": (10, 300, 255)}, "hsv_high[1] (saturation)=300", "hsv_high"),
        ({"hsv_low": (10, 200, 0), "hsv_high": (20, 100, 255)}, "saturation low 200", "hsv_low"),
        ({"hsv_low": (1, 2)}, "hsv_low=(1, 2)", "hsv_low"),
        ({"min_area_px": 0}, "min_area_px=0", "min_area_px"),
        ({"min_area_px": 50, "max_area_px": 10}, "max_area_px=10", "max_area_px"),
        ({"min_circularity": 1.5}, "min_circularity=1.5", "min_circularity"),
        ({"max_aspect": 0.5}, "max_aspect=0.5", "max_aspect"),
        ({"roi": (0, 0, -5, 10)}, "roi=(0, 0, -5, 10)", "roi"),
        ({"roi": (0, 0, 5)}, "roi=(0, 0, 5)", "roi"),
        ({"select": "first"}, "select='first'", "select"),
        ({"downscale": 0}, "downscale=0", "downscale"),
        ({"open_kernel_px": 2.5}, "open_kernel_px=2.5", "open_kernel_px"),
        ({"camera": object()}, "camera=", "camera"),
    ],
)
def test_blob_parameter_validation(kw: dict[str, object], text: str, key: str) -> None:
    params: dict[str, object] = {"camera": CAM, "hsv_low": BLUE_LOW, "hsv_high": BLUE_HIGH}
    params.update(kw)
    with pytest.raises(DetectorParameterError) as info:
        make_detector("blob", **params)  # type: ignore[arg-type]
    assert text in str(info.value)
    assert isinstance(info.value, ValueError)
    assert info.value.name == key


# --- markers ------------------------------------------------------------------------------


def _random_marker_homography(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    side = rng.uniform(50.0, 0.45 * min(w, h))
    centre = rng.uniform([0.4 * w, 0.4 * h], [0.6 * w, 0.6 * h])
    ang = rng.uniform(0.0, 2 * math.pi)
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * side / 2
    corners = square @ rot.T + centre + rng.normal(0.0, 0.07 * side, (4, 2))
    return homography_from_corners(corners)


def _marker_errors(
    det: MarkerDetector, dictionary: str, marker_id: int, n: int, seed: int
) -> np.ndarray:
    rng = np.random.default_rng(seed)
    errors = []
    for i in range(n):
        img = _background(rng, 320, 400)
        H = _random_marker_homography(rng, 400, 320)
        render_marker(img, H, marker_id, dictionary)
        obs = det.detect(_frame(img, seq=i))
        assert obs is not None, f"marker {marker_id} of {dictionary} not found (case {i})"
        errors.append(float(np.linalg.norm(obs.centroid_px - marker_center_px(H))))
        corners = np.c_[[[0, 0], [1, 0], [1, 1], [0, 1]], np.ones(4)] @ H.T
        corners = corners[:, :2] / corners[:, 2:]
        true_side = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1).mean()
        assert obs.size_px == pytest.approx(true_side, rel=0.02)
        assert 0.5 < obs.confidence <= 1.0
    return np.array(errors)


@pytest.mark.parametrize(
    ("dictionary", "marker_id"), [("DICT_4X4_50", 7), ("DICT_APRILTAG_36h11", 3)]
)
def test_marker_centre_is_subpixel(dictionary: str, marker_id: int) -> None:
    det = MarkerDetector(CAM, dictionary, marker_id)
    err = _marker_errors(det, dictionary, marker_id, 10, seed=21)
    logger.info("%s centre error: mean %.4f px, max %.4f px", dictionary, err.mean(), err.max())
    assert err.max() < 0.1, f"centre error mean {err.mean():.4f} max {err.max():.4f} px"


def test_edge_refinement_beats_the_corner_refinement_alone() -> None:
    refined = _marker_errors(MarkerDetector(CAM, "DICT_4X4_50", 2), "DICT_4X4_50", 2, 10, 31)
    plain = _marker_errors(
        MarkerDetector(CAM, "DICT_4X4_50", 2, edge_refinement=False), "DICT_4X4_50", 2, 10, 31
    )
    assert plain.max() < 0.3
    assert refined.mean() < 0.5 * plain.mean()


def test_small_markers_stay_subpixel() -> None:
    # 26-40 px markers: OpenCV's refined corners can be off by more than a pixel there
    det = MarkerDetector(CAM, "DICT_4X4_50", 3, track_window=0.0)
    rng = np.random.default_rng(3)
    errors = []
    for _ in range(25):
        img = _background(rng, 160, 200)
        side, ang = rng.uniform(26.0, 40.0), rng.uniform(0.0, 2 * math.pi)
        rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * side / 2
        centre = rng.uniform([80.0, 60.0], [120.0, 100.0])
        H = homography_from_corners(square @ rot.T + centre + rng.normal(0, 0.05 * side, (4, 2)))
        render_marker(img, H, 3, "DICT_4X4_50")
        obs = det.detect(_frame(img))
        assert obs is not None
        errors.append(float(np.linalg.norm(obs.centroid_px - marker_center_px(H))))
    assert max(errors) < 0.1, f"small-marker centre errors up to {max(errors):.3f} px"


def test_marker_wrong_id_and_absent_are_none() -> None:
    rng = np.random.default_rng(41)
    img = _background(rng, 320, 400)
    det5 = MarkerDetector(CAM, "DICT_4X4_50", 5)
    assert det5.detect(_frame(img)) is None
    render_marker(img, _random_marker_homography(rng, 400, 320), 4, "DICT_4X4_50")
    assert det5.detect(_frame(img)) is None
    assert MarkerDetector(CAM, "DICT_4X4_50", 4).detect(_frame(img)) is not None
    # a 4x4 marker is not an AprilTag
    assert MarkerDetector(CAM, "DICT_APRILTAG_36h11", 4).detect(_frame(img)) is None


def test_marker_chooses_by_id_among_several_and_accepts_grey() -> None:
    img = np.full((300, 500), 170, np.uint8)
    H1 = homography_from_corners([[40, 60], [190, 70], [185, 220], [45, 210]])
    H2 = homography_from_corners([[290, 50], [450, 60], [440, 230], [300, 215]])
    render_marker(img, H1, 1, "DICT_4X4_50")
    render_marker(img, H2, 2, "DICT_4X4_50")
    for marker_id, H in ((1, H1), (2, H2)):
        obs = MarkerDetector(CAM, "DICT_4X4_50", marker_id).detect(_frame(img))
        assert obs is not None
        assert np.linalg.norm(obs.centroid_px - marker_center_px(H)) < 0.1
        np.testing.assert_allclose(obs.x_norm, CAM.to_normalized(obs.centroid_px))


def test_marker_tracking_window_gives_the_same_result_and_falls_back() -> None:
    rng = np.random.default_rng(51)
    near = _background(rng, 480, 640)
    far = near.copy()
    H_near = homography_from_corners([[100, 100], [170, 105], [168, 172], [98, 168]])
    H_far = homography_from_corners([[480, 330], [560, 335], [555, 410], [478, 405]])
    render_marker(near, H_near, 9, "DICT_4X4_50")
    render_marker(far, H_far, 9, "DICT_4X4_50")
    tracking = MarkerDetector(CAM, "DICT_4X4_50", 9)
    full = MarkerDetector(CAM, "DICT_4X4_50", 9, track_window=0.0)
    searched: list[tuple[int, ...]] = []
    find = tracking._find

    def spy(image: np.ndarray, seq: int) -> object:
        searched.append(image.shape[:2])
        return find(image, seq)

    tracking._find = spy  # type: ignore[method-assign,assignment]
    first = tracking.detect(_frame(near, 0))
    again = tracking.detect(_frame(near, 1))  # searched in the window around the first
    assert searched[0] == (480, 640) and searched[1][0] < 300 and len(searched) == 2
    reference = full.detect(_frame(near, 1))
    assert first is not None and again is not None and reference is not None
    np.testing.assert_allclose(again.centroid_px, reference.centroid_px, atol=1e-3)
    assert np.linalg.norm(again.centroid_px - marker_center_px(H_near)) < 0.1
    moved = tracking.detect(_frame(far, 2))  # outside the window: whole frame again
    assert moved is not None and searched[-1] == (480, 640) and len(searched) == 4
    assert np.linalg.norm(moved.centroid_px - marker_center_px(H_far)) < 0.1
    assert tracking.detect(_frame(_background(rng, 480, 640), 3)) is None
    with pytest.raises(DetectorParameterError, match="track_window=-1"):
        MarkerDetector(CAM, track_window=-1)


@settings(max_examples=100, deadline=None)
@given(
    corners=st.lists(st.tuples(st.floats(-40, 40), st.floats(-40, 40)), min_size=4, max_size=4),
)
def test_diagonal_intersection_is_the_projective_centre(
    corners: list[tuple[float, float]],
) -> None:
    base = np.array([[100.0, 100.0], [300.0, 100.0], [300.0, 300.0], [100.0, 300.0]])
    quad = base + np.array(corners)
    H = homography_from_corners(quad)
    np.testing.assert_allclose(diagonal_intersection(quad), marker_center_px(H), atol=1e-7)


def test_marker_parameter_validation() -> None:
    with pytest.raises(DetectorParameterError, match="dictionary='DICT_5X5_7'"):
        MarkerDetector(CAM, "DICT_5X5_7")
    with pytest.raises(DetectorParameterError, match="marker_id=50"):
        MarkerDetector(CAM, "DICT_4X4_50", 50)
    with pytest.raises(DetectorParameterError, match="corner_refinement"):
        MarkerDetector(CAM, corner_refinement="best")
    assert predefined_dictionary("apriltag_36h11").markerSize == 6


# --- registry -----------------------------------------------------------------------------


def test_make_detector_kinds() -> None:
    blob = make_detector("blob", CAM, hsv_low=BLUE_LOW, hsv_high=BLUE_HIGH, min_area_px=10)
    marker = make_detector("marker", CAM, dictionary="DICT_APRILTAG_36h11", marker_id=3)
    assert isinstance(blob, ColorBlobDetector) and isinstance(blob, Detector)
    assert isinstance(marker, MarkerDetector) and isinstance(marker, Detector)
    assert {"blob", "marker"} <= set(detector_kinds())


def test_make_detector_errors_name_the_problem() -> None:
    with pytest.raises(UnknownDetectorError) as info:
        make_detector("laser", CAM)
    msg = str(info.value)
    assert "'laser'" in msg and "blob" in msg and "marker" in msg
    assert isinstance(info.value, ValueError) and info.value.name == "kind"
    with pytest.raises(DetectorParameterError, match="min_area") as bad_name:
        make_detector("blob", CAM, hsv_low=BLUE_LOW, hsv_high=BLUE_HIGH, min_area=5)
    assert bad_name.value.name == "min_area" and "min_area_px" in str(bad_name.value)
    with pytest.raises(DetectorParameterError, match="needs parameter.*hsv_high"):
        make_detector("blob", CAM, hsv_low=BLUE_LOW)


def test_register_detector(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(detectors, "_REGISTRY", dict(detectors._REGISTRY))

    class Never:
        def __init__(self, camera: object, *, gain: float = 1.0) -> None:
            self.gain = gain

        def detect(self, frame: Frame) -> None:
            return None

    factory: Callable[..., Detector] = Never
    register_detector("never", factory)
    made = make_detector("never", CAM, gain=2.0)
    assert isinstance(made, Never) and made.gain == 2.0
    assert "never" in detector_kinds()
    with pytest.raises(ValueError, match="already registered"):
        register_detector("never", factory)
    register_detector("never", ColorBlobDetector, replace=True)
    with pytest.raises(DetectorParameterError, match="gain"):
        make_detector("never", CAM, gain=2.0)
