"""The simulated camera: rendered targets found by the real detectors where the camera model
puts them, from the true pose; frame timing on a simulated clock; determinism; faults."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.control import omni, pan_tilt
from foveate.control.cameras import Catadioptric, Perspective
from foveate.drivers.blob_detector import ColorBlobDetector
from foveate.drivers.interfaces import Frame, FrameSource, MonotonicClock
from foveate.drivers.marker_detector import MarkerDetector
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.sim_camera import (
    OLD_TIMESTAMP_OFFSET_S,
    SimCamera,
    SimCameraConfig,
    SimCameraError,
    TruePose,
)
from foveate.sim_backend.world import FastCrossing, Still, Trajectory, make_trajectory

RED_LOW, RED_HIGH = (170, 120, 70), (10, 255, 255)
K_PERSPECTIVE = np.array([[520.0, 0.0, 318.0], [0.0, 515.0, 243.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.22, 0.06, 0.0015, -0.001, 0.0])
K_OMNI = np.array([[200.0, 0.0, 320.0], [0.0, 200.0, 240.0], [0.0, 0.0, 1.0]])


class Fixed(Trajectory):
    """A target at a fixed world point."""

    def __init__(self, p: np.ndarray) -> None:
        self.p = np.asarray(p, dtype=float)

    def position(self, t_s: float) -> np.ndarray:
        return self.p.copy()


def fixed_pose(*angles: float) -> Callable[[float], np.ndarray]:
    pose = np.array(angles, dtype=float)
    return lambda t_s: pose


def perspective_camera(
    trajectory: Trajectory, theta: tuple[float, float], **cfg: object
) -> SimCamera[Frame]:
    cam = Perspective(K_PERSPECTIVE, DIST)
    return SimCamera(
        cam,
        "pan_tilt",
        fixed_pose(*theta),
        trajectory,
        SimClock(),
        SimCameraConfig(**cfg),  # type: ignore[arg-type]
    )


def omni_camera(trajectory: Trajectory, alpha: float, **cfg: object) -> SimCamera[Frame]:
    cam = Catadioptric.parabolic(0.5, K_OMNI)
    return SimCamera(
        cam,
        "omni",
        fixed_pose(alpha),
        trajectory,
        SimClock(),
        SimCameraConfig(**cfg),  # type: ignore[arg-type]
    )


# --- the target lands where the camera model says ----------------------------------------


@pytest.mark.parametrize(
    ("pan_deg", "tilt_deg", "theta"),
    [(0.0, 0.0, (0.0, 0.0)), (12.0, -6.0, (0.05, -0.1)), (-25.0, 14.0, (-0.2, 0.1))],
)
def test_disc_found_at_the_distorted_projection(
    pan_deg: float, tilt_deg: float, theta: tuple[float, float]
) -> None:
    sc = perspective_camera(Still(pan_deg, tilt_deg, 2.0), theta)
    detector = ColorBlobDetector(sc.camera, RED_LOW, RED_HIGH)
    for k in range(3):
        frame = sc.render(k / 30.0, k)
        truth = sc.truth(frame.t_capture_s)
        assert truth.visible and truth.target_px is not None
        obs = detector.detect(frame)
        assert obs is not None
        assert np.linalg.norm(obs.centroid_px - truth.target_px) < 0.3
        # the distortion is really applied: the ideal pinhole pixel is elsewhere
        ideal = K_PERSPECTIVE[:2, :2] @ truth.x_norm + K_PERSPECTIVE[:2, 2]
        np.testing.assert_allclose(sc.camera.to_pixels(truth.x_norm), truth.target_px)
        if np.linalg.norm(truth.x_norm) > 0.15:
            assert np.linalg.norm(ideal - truth.target_px) > 0.3
        np.testing.assert_allclose(obs.x_norm, truth.x_norm, atol=0.3 / 515)


def test_disc_size_is_the_projected_sphere() -> None:
    sc = perspective_camera(Still(0.0, 0.0, 1.5), (0.0, 0.0), disc_radius_m=0.06, noise_sigma=0)
    sc_far = perspective_camera(Still(0.0, 0.0, 3.0), (0.0, 0.0), disc_radius_m=0.06, noise_sigma=0)
    detector = ColorBlobDetector(sc.camera, RED_LOW, RED_HIGH)
    f = math.sqrt(520.0 * 515.0)
    for camera, d in ((sc, 1.5), (sc_far, 3.0)):
        obs = detector.detect(camera.render(0.0, 0))
        assert obs is not None
        expected_diameter = 2 * f * 0.06 / math.sqrt(d * d - 0.06**2)
        assert obs.size_px == pytest.approx(expected_diameter, rel=0.03)


@pytest.mark.parametrize("alpha", [0.0, 0.4, -0.7])
def test_disc_found_in_the_catadioptric_image(alpha: float) -> None:
    p = np.array([-0.4, 1.0, 0.9])  # in front of the rig (Y > 0)
    sc = omni_camera(Fixed(p), alpha, disc_radius_m=0.05)
    detector = ColorBlobDetector(sc.camera, RED_LOW, RED_HIGH)
    frame = sc.render(0.0, 0)
    truth = sc.truth(frame.t_capture_s)
    obs = detector.detect(frame)
    assert obs is not None and truth.target_px is not None
    assert np.linalg.norm(obs.centroid_px - truth.target_px) < 0.3
    # the image point is the rig's F(Ω, α) (Table 7) of the target's Eq. 58 angles
    np.testing.assert_allclose(
        omni.image_point(truth.omega, alpha, sc.camera), obs.x_norm, atol=0.3 / 200
    )


@pytest.mark.parametrize(
    ("pan_deg", "tilt_deg", "theta"), [(0.0, 0.0, (0.0, 0.0)), (10.0, 8.0, (-0.05, 0.2))]
)
def test_marker_found_at_the_distorted_projection(
    pan_deg: float, tilt_deg: float, theta: tuple[float, float]
) -> None:
    sc = perspective_camera(Still(pan_deg, tilt_deg, 2.0), theta, target="marker", marker_id=7)
    detector = MarkerDetector(sc.camera, "DICT_4X4_50", 7)
    frame = sc.render(0.0, 0)
    truth = sc.truth(frame.t_capture_s)
    obs = detector.detect(frame)
    assert obs is not None and truth.target_px is not None
    assert np.linalg.norm(obs.centroid_px - truth.target_px) < 0.3
    # a different id is not what was drawn
    assert MarkerDetector(sc.camera, "DICT_4X4_50", 8).detect(frame) is None


@pytest.mark.parametrize("alpha", [0.0, 0.5])
def test_marker_found_in_the_catadioptric_image(alpha: float) -> None:
    p = np.array([0.3, 1.0, 0.9])
    sc = omni_camera(Fixed(p), alpha, target="marker", marker_size_m=0.25, marker_id=3)
    detector = MarkerDetector(sc.camera, "DICT_4X4_50", 3)
    frame = sc.render(0.0, 0)
    truth = sc.truth(frame.t_capture_s)
    obs = detector.detect(frame)
    assert obs is not None and truth.target_px is not None
    assert np.linalg.norm(obs.centroid_px - truth.target_px) < 0.3


@pytest.mark.parametrize(
    ("rig", "target"), [("pan_tilt", "disc"), ("pan_tilt", "marker"), ("omni", "disc")]
)
def test_random_placements_are_found_within_a_third_of_a_pixel(rig: str, target: str) -> None:
    # (omni markers of ~20 px side: the marker detector's corners are sometimes ~0.5 px off,
    # although the drawn marker is consistent; see the fixed omni marker cases above)
    rng = np.random.default_rng(17)
    if rig == "pan_tilt":
        sc = perspective_camera(Still(), (0.0, 0.0), target=target)
    else:
        sc = omni_camera(Still(), 0.0, target=target, marker_size_m=0.25)
    detector: ColorBlobDetector | MarkerDetector = (
        ColorBlobDetector(sc.camera, RED_LOW, RED_HIGH)
        if target == "disc"
        else MarkerDetector(sc.camera, "DICT_4X4_50", 0)
    )
    for k in range(8):
        if rig == "pan_tilt":
            theta = rng.uniform(-0.3, 0.3, 2)
            pan, tilt = np.degrees(theta) + rng.uniform(-20, 20, 2) * [1.0, 0.7]
            sc.trajectory = Still(float(pan), float(tilt), float(rng.uniform(1.2, 4.0)))
        else:
            theta = rng.uniform(-1.0, 1.0, 1)
            phi, elevation = theta[0] + rng.uniform(-0.6, 0.6), rng.uniform(0.5, 1.2)
            direction = [
                -math.sin(phi) * math.cos(elevation),
                math.cos(phi) * math.cos(elevation),
                math.sin(elevation),
            ]
            sc.trajectory = Fixed(rng.uniform(1.0, 1.6) * np.array(direction))
        sc.pose_at = fixed_pose(*theta)
        frame = sc.render(k / 30.0, k)
        truth = sc.truth(frame.t_capture_s)
        assert truth.visible and truth.target_px is not None
        obs = detector.detect(frame)
        assert obs is not None, (k, truth)
        assert np.linalg.norm(obs.centroid_px - truth.target_px) < 0.3


def test_the_pose_moves_the_image_point_as_the_law_predicts() -> None:
    target = Still(10.0, 5.0, 2.5)
    omega = target.angles(0.0)
    seen = []
    for theta in ((0.0, 0.0), (0.15, -0.05), (-0.1, 0.2)):
        sc = perspective_camera(target, theta)
        detector = ColorBlobDetector(sc.camera, RED_LOW, RED_HIGH)
        obs = detector.detect(sc.render(0.0, 0))
        assert obs is not None
        np.testing.assert_allclose(
            obs.x_norm, pan_tilt.image_point(omega, np.array(theta)), atol=0.3 / 515
        )
        seen.append(obs.x_norm)
    assert np.linalg.norm(seen[0] - seen[1]) > 0.1 and np.linalg.norm(seen[0] - seen[2]) > 0.1


def test_the_pose_is_taken_at_mid_exposure() -> None:
    clock = SimClock()
    asked: list[float] = []

    def pose_at(t_s: float) -> np.ndarray:
        asked.append(t_s)
        return np.array([0.3 * t_s, 0.0])  # panning at 0.3 rad/s

    cfg = SimCameraConfig(exposure_s=0.02, latency_s=0.05)
    sc = SimCamera(Perspective.from_focal(500, 320, 240), "pan_tilt", pose_at, Still(), clock, cfg)
    frame = sc.render(1.0)
    assert frame.seq == 30 and frame.t_capture_s == pytest.approx(1.01)
    assert asked and all(t == pytest.approx(1.01) for t in asked)
    truth = sc.truth(1.01)
    np.testing.assert_allclose(truth.theta, [0.303, 0.0])
    np.testing.assert_allclose(
        truth.x_norm, pan_tilt.image_point(np.zeros(2), truth.theta), atol=1e-12
    )


def test_motion_blur_averages_over_the_exposure() -> None:
    cfg = {"exposure_s": 1.0 / 60, "noise_sigma": 0.0}
    fast = FastCrossing(rate_deg_s=120.0, tilt_deg=0.0, start_pan_deg=-20, end_pan_deg=20)
    sharp = perspective_camera(fast, (0.0, 0.0), **cfg)
    blurred = perspective_camera(fast, (0.0, 0.0), motion_blur=True, blur_samples=9, **cfg)
    detector = ColorBlobDetector(sharp.camera, RED_LOW, RED_HIGH, max_aspect=4.0)
    t0 = 10.0 / 60
    a, b = sharp.render(t0, 10), blurred.render(t0, 10)
    assert not np.array_equal(a.image, b.image)
    oa, ob = detector.detect(a), detector.detect(b)
    assert oa is not None and ob is not None
    truth = sharp.truth(a.t_capture_s)
    assert truth.target_px is not None
    # symmetric smear about the mid-exposure position, longer along the motion
    assert np.linalg.norm(ob.centroid_px - truth.target_px) < 0.5
    mask_a = (a.image[..., 2] > 200) & (a.image[..., 0] < 60)
    mask_b = (b.image[..., 2].astype(int) - b.image[..., 0] > 60).astype(bool)
    width_a = np.ptp(np.nonzero(mask_a.any(axis=0))[0])
    width_b = np.ptp(np.nonzero(mask_b.any(axis=0))[0])
    assert width_b > width_a + 5


def test_occluded_or_behind_targets_are_not_drawn() -> None:
    hidden = make_trajectory("occlusion", inner={"kind": "still"}, hidden_s=[(0.0, 1.0)])
    sc = perspective_camera(hidden, (0.0, 0.0))
    detector = ColorBlobDetector(sc.camera, RED_LOW, RED_HIGH)
    assert detector.detect(sc.render(0.5)) is None
    assert not sc.truth(0.5).visible
    assert detector.detect(sc.render(1.5)) is not None and sc.truth(1.5).visible
    behind = perspective_camera(Still(180.0, 0.0, 2.0), (0.0, 0.0))
    t = behind.truth(0.0)
    assert not t.visible and t.target_px is None and t.x_norm is None
    assert detector.detect(behind.render(0.0)) is None
    # in front but outside the field: projected, not visible
    aside = perspective_camera(Still(70.0, 0.0, 2.0), (0.0, 0.0))
    t = aside.truth(0.0)
    assert not t.visible and t.target_px is not None and t.target_px[0] > 640


def test_truth_reports_world_angles_and_rates() -> None:
    tr = make_trajectory("sinusoid", pan_amplitude_deg=15, frequency_hz=0.5, tilt_deg=5)
    sc = perspective_camera(tr, (0.1, 0.0))
    t = sc.truth(0.3)
    np.testing.assert_allclose(t.omega, tr.angles(0.3))
    np.testing.assert_allclose(t.omega_dot, tr.angular_velocity(0.3))
    np.testing.assert_allclose(t.theta, [0.1, 0.0])
    assert t.distance_m == pytest.approx(2.0)
    # omni: Eq. 58 angles, rates by differences
    p0, v = np.array([0.2, 1.0, 0.8]), np.array([0.1, 0.0, 0.0])

    class Moving(Trajectory):
        def position(self, t_s: float) -> np.ndarray:
            return p0 + v * t_s

    so = omni_camera(Moving(), 0.2)
    to = so.truth(1.0)
    p = p0 + v
    r = np.linalg.norm(p)
    np.testing.assert_allclose(to.omega, [math.atan(-p[0] / p[1]), math.atan(-p[1] / (p[2] + r))])
    h = 1e-3
    om = [so.truth(1.0 + s * h).omega for s in (-1, 1)]
    np.testing.assert_allclose(to.omega_dot, (om[1] - om[0]) / (2 * h), atol=1e-6)


# --- determinism and noise ------------------------------------------------------------------


def test_same_seed_same_frames_and_noise_differs_per_frame() -> None:
    tr = make_trajectory("figure_eight")
    a = perspective_camera(tr, (0.0, 0.0), background_seed=5)
    b = perspective_camera(tr, (0.0, 0.0), background_seed=5)
    c = perspective_camera(tr, (0.0, 0.0), background_seed=6)
    for k in (0, 1, 17):
        fa, fb = a.render(k / 30, k), b.render(k / 30, k)
        assert fa.image.dtype == np.uint8 and fa.image.shape == (480, 640, 3)
        np.testing.assert_array_equal(fa.image, fb.image)
        np.testing.assert_array_equal(fa.image, a.render(k / 30, k).image)
        assert not np.array_equal(fa.image, c.render(k / 30, k).image)
    # the noise changes from frame to frame, at about the configured level
    still = perspective_camera(Still(), (0.0, 0.0), noise_sigma=3.0)
    frames = [still.render(k / 30, k).image.astype(float) for k in range(8)]
    spread = np.std(np.stack(frames), axis=0).mean()
    assert 1.5 < spread < 4.5
    quiet = perspective_camera(Still(), (0.0, 0.0), noise_sigma=0.0)
    np.testing.assert_array_equal(quiet.render(0.0, 0).image, quiet.render(1.0, 30).image)


def test_background_does_not_look_like_the_target() -> None:
    sc = perspective_camera(Still(180.0, 0.0, 2.0), (0.0, 0.0), background_seed=11)
    image = sc.render(0.0, 0).image
    smooth = cv2.blur(image, (9, 9)).astype(float)
    assert smooth.std() > 3.0  # textured, not just noise
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    assert np.percentile(hsv[..., 1], 99) < 40  # nearly grey
    detector = ColorBlobDetector(sc.camera, RED_LOW, RED_HIGH)
    assert detector.detect(sc.render(0.0, 0)) is None
    assert MarkerDetector(sc.camera, "DICT_4X4_50", 0).detect(sc.render(0.0, 0)) is None


def test_dropout_removes_the_target_from_some_frames() -> None:
    always = perspective_camera(Still(), (0.0, 0.0), dropout_probability=1.0)
    detector = ColorBlobDetector(always.camera, RED_LOW, RED_HIGH)
    assert all(detector.detect(always.render(k / 30, k)) is None for k in range(5))
    half = perspective_camera(Still(), (0.0, 0.0), dropout_probability=0.5)
    found = [detector.detect(half.render(k / 30, k)) is not None for k in range(60)]
    assert 15 < sum(found) < 45
    again = perspective_camera(Still(), (0.0, 0.0), dropout_probability=0.5)
    assert found == [detector.detect(again.render(k / 30, k)) is not None for k in range(60)]


def test_rendering_is_cheap() -> None:
    sc = perspective_camera(make_trajectory("sinusoid"), (0.0, 0.0))
    sc.render(0.0, 0)
    t0 = time.process_time()
    for k in range(40):
        sc.render(k / 30, k)
    per_frame_s = (time.process_time() - t0) / 40
    assert per_frame_s < 0.010  # ~1 ms on an idle machine; generous for a busy one


# --- frame timing -------------------------------------------------------------------------


def timed_camera(clock: SimClock, **cfg: object) -> SimCamera:
    return SimCamera(
        Perspective.from_focal(500, 320, 240),
        "pan_tilt",
        fixed_pose(0.0, 0.0),
        Still(),
        clock,
        SimCameraConfig(**cfg),  # type: ignore[arg-type]
    )


def test_latency_newest_only_dropped_and_seq() -> None:
    clock = SimClock(0.0)
    sc = timed_camera(clock, fps=50.0, exposure_s=0.004, latency_s=0.03)
    assert isinstance(sc, FrameSource)
    sc.start()
    assert sc.latest() is None  # frame 0 is not out yet
    clock.set(0.0299)
    assert sc.latest() is None
    clock.set(0.03)
    f0 = sc.latest()
    assert f0 is not None and f0.seq == 0 and f0.t_capture_s == pytest.approx(0.002)
    assert isinstance(f0, Frame)
    assert sc.latest() is None  # not returned twice
    clock.set(0.03 + 3 / 50 + 0.001)  # frames 1, 2, 3 are out: only 3 is returned
    f3 = sc.latest()
    assert f3 is not None and f3.seq == 3 and f3.t_capture_s == pytest.approx(3 / 50 + 0.002)
    assert sc.dropped == 2
    clock.advance(1 / 50)
    f4 = sc.latest()
    assert f4 is not None and f4.seq == 4 and sc.dropped == 2
    # stamped at mid-exposure, handed out no earlier than the latency after exposure
    assert f4.t_capture_s - 0.002 + 0.03 <= clock.now_s()
    sc.close()
    clock.advance(1.0)
    assert sc.latest() is None


def test_first_frame_is_the_first_exposure_after_start() -> None:
    clock = SimClock(10.013)
    sc = timed_camera(clock, fps=100.0, exposure_s=0.002, latency_s=0.005)
    sc.start()
    clock.advance(1.0)
    f = sc.latest()
    assert f is not None and f.seq == round((11.013 - 0.005) * 100 - 0.5)
    assert sc.dropped == f.seq - 1002  # frame 1002 (10.02 s) is the first produced


def test_latest_waits_for_the_next_frame() -> None:
    clock = SimClock(0.0)
    sc = timed_camera(clock, fps=20.0, exposure_s=0.01, latency_s=0.02)
    f = sc.latest(timeout_s=1.0)  # starts the camera and waits (advances simulated time)
    assert f is not None and f.seq == 0 and clock.now_s() == pytest.approx(0.02)
    assert sc.latest(timeout_s=0.01) is None and clock.now_s() == pytest.approx(0.03)
    f = sc.latest(timeout_s=1.0)
    assert f is not None and f.seq == 1 and clock.now_s() == pytest.approx(0.07)


def test_latest_on_the_real_clock() -> None:
    clock = MonotonicClock()
    sc = SimCamera(
        Perspective.from_focal(500, 320, 240),
        "pan_tilt",
        fixed_pose(0.0, 0.0),
        Still(),
        clock,
        SimCameraConfig(fps=100.0, exposure_s=0.002, latency_s=0.005),
    )
    sc.start()
    seqs = []
    deadline = time.monotonic() + 5.0
    while len(seqs) < 3 and time.monotonic() < deadline:
        f = sc.latest(timeout_s=0.5)
        if f is not None:
            assert f.t_capture_s + 0.005 - 0.001 <= clock.now_s()
            seqs.append(f.seq)
    assert len(seqs) == 3 and seqs == sorted(set(seqs))


def test_true_pose_interpolates_the_past_and_samples_the_present() -> None:
    now = [np.array([0.0, 0.0])]
    pose = TruePose(lambda: now[0], horizon_s=1.0)
    np.testing.assert_allclose(pose.at(0.0), [0.0, 0.0])  # nothing recorded: the present
    pose.record(0.0)
    now[0] = np.array([0.1, -0.2])
    pose.record(0.1)
    np.testing.assert_allclose(pose.at(0.05), [0.05, -0.1])
    np.testing.assert_allclose(pose.at(-1.0), [0.0, 0.0])  # held at the oldest
    now[0] = np.array([0.3, 0.0])
    np.testing.assert_allclose(pose.at(5.0), [0.3, 0.0])  # at/after the newest: now
    for k in range(2, 40):
        now[0] = np.array([k * 0.1, 0.0])
        pose.record(k * 0.1)
    np.testing.assert_allclose(pose.at(3.85), [3.85, 0.0])
    oldest = pose.at(0.0)  # samples more than horizon_s before the newest are forgotten
    assert 3.9 - 1.0 - 0.05 < oldest[0] < 3.9 - 1.0 + 0.05 and oldest[1] == 0.0


# --- injected faults ----------------------------------------------------------------------


def test_freeze_delivers_nothing_then_resumes() -> None:
    clock = SimClock(0.0)
    sc = timed_camera(clock, fps=10.0, exposure_s=0.01, latency_s=0.05)
    sc.start()
    clock.set(0.05)
    assert sc.latest() is not None
    sc.inject("freeze", 0.5)
    for _ in range(4):
        clock.advance(0.1)
        assert sc.latest() is None
    clock.set(0.65)  # the freeze ended at 0.55; frames 5 and 6 are out
    f = sc.latest()
    assert f is not None and f.seq == 6
    # frames 1-4, due during the freeze, were never produced; frame 5 was, and was missed
    assert sc.dropped == 1


def test_repeat_sends_the_same_frame_again() -> None:
    clock = SimClock(0.0)
    sc = timed_camera(clock, fps=10.0, exposure_s=0.01, latency_s=0.05)
    sc.start()
    clock.set(0.05)
    first = sc.latest()
    assert first is not None
    sc.inject("repeat", 0.25)
    clock.advance(0.1)
    again = sc.latest()
    assert again is not None and again.seq == first.seq and again.t_capture_s == first.t_capture_s
    assert again.image is first.image
    clock.advance(0.1)
    assert sc.latest() is first
    clock.advance(0.1)
    fresh = sc.latest()
    assert fresh is not None and fresh.seq == 3


def test_old_timestamps_are_stamped_in_the_past() -> None:
    clock = SimClock(0.0)
    sc = timed_camera(clock, fps=10.0, exposure_s=0.01, latency_s=0.05)
    sc.start()
    sc.inject("old_timestamps", 0.2, start_s=0.1)
    clock.set(0.05)
    f0 = sc.latest()
    assert f0 is not None and f0.t_capture_s == pytest.approx(0.005)
    clock.set(0.15)
    f1 = sc.latest()
    assert f1 is not None and f1.t_capture_s == pytest.approx(0.105 - OLD_TIMESTAMP_OFFSET_S)
    clock.set(0.35)
    f3 = sc.latest()
    assert f3 is not None and f3.t_capture_s == pytest.approx(0.305)
    sc.inject("old_timestamps", 1.0)
    sc.clear_injections()
    clock.advance(0.1)
    f4 = sc.latest()
    assert f4 is not None and f4.t_capture_s == pytest.approx(0.405)


def test_bad_injections_and_arguments_are_refused() -> None:
    sc = timed_camera(SimClock())
    with pytest.raises(SimCameraError, match=r"inject kind='stutter'.*freeze, repeat"):
        sc.inject("stutter", 1.0)
    with pytest.raises(ValueError, match="duration_s"):
        sc.inject("freeze", 0.0)
    with pytest.raises(SimCameraError, match="timeout_s"):
        sc.latest(timeout_s=-1.0)
    with pytest.raises(SimCameraError, match="rig='gimbal'"):
        SimCamera(Perspective(), "gimbal", fixed_pose(0, 0), Still(), SimClock())
    bad_pose = SimCamera(Perspective(), "pan_tilt", fixed_pose(0.0), Still(), SimClock())
    with pytest.raises(SimCameraError, match="pan_tilt.*2 finite joint angle"):
        bad_pose.render(0.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("width_px", 0),
        ("fps", 0.0),
        ("exposure_s", 0.5),
        ("latency_s", 0.001),
        ("noise_sigma", -1.0),
        ("target", "sphere"),
        ("disc_radius_m", 0.0),
        ("disc_bgr", (0, 0, 300)),
        ("marker_id", 50),
        ("dictionary", "DICT_NOPE"),
        ("background_seed", -3),
        ("dropout_probability", 1.5),
        ("blur_samples", 0),
        ("marker_quiet_zone_modules", -1.0),
    ],
)
def test_config_validation_names_the_field(field: str, value: object) -> None:
    with pytest.raises(SimCameraError, match=rf"{field}="):
        SimCameraConfig(**{field: value})  # type: ignore[arg-type]


def test_world_time_starts_with_the_camera() -> None:
    clock = SimClock(100.0)
    crossing = FastCrossing()  # crosses during its first 4/3 s
    cam = Perspective.from_focal(500, 320, 240)
    sc = SimCamera(cam, "pan_tilt", fixed_pose(0.0, 0.0), crossing, clock)
    assert sc.world_t0_s == 100.0
    t = sc.truth(100.5)
    np.testing.assert_allclose(t.omega, crossing.angles(0.5))
    assert t.omega_dot[0] == pytest.approx(math.radians(60.0))
    absolute = SimCamera(cam, "pan_tilt", fixed_pose(0.0, 0.0), crossing, clock, world_t0_s=0.0)
    np.testing.assert_allclose(absolute.truth(100.5).omega, crossing.angles(100.5))
    assert absolute.truth(100.5).omega_dot[0] == 0.0


@settings(max_examples=60, deadline=None)
@given(
    st.floats(5.0, 120.0),
    st.floats(0.0, 0.05),
    st.lists(st.floats(0.0, 0.2), min_size=1, max_size=25),
)
def test_every_produced_frame_is_returned_or_dropped(
    fps: float, extra_latency_s: float, steps_s: list[float]
) -> None:
    clock = SimClock(0.0)
    exposure_s = 0.5 / fps
    cfg = {"fps": fps, "exposure_s": exposure_s, "latency_s": exposure_s + extra_latency_s}
    sc = timed_camera(clock, width_px=64, height_px=48, noise_sigma=0.0, **cfg)
    sc.start()
    returned: list[int] = []
    for dt in steps_s:
        clock.advance(dt)
        f = sc.latest()
        newest = math.floor((clock.now_s() - cfg["latency_s"]) * fps + 1e-9)
        if f is not None:
            assert f.seq == newest  # always the newest available
            assert f.t_capture_s == pytest.approx(f.seq / fps + exposure_s / 2)
            returned.append(f.seq)
    assert returned == sorted(set(returned))
    produced = max(-1, math.floor((clock.now_s() - cfg["latency_s"]) * fps + 1e-9)) + 1
    if returned:
        assert sc.dropped + len(returned) == returned[-1] + 1
    assert sc.dropped + len(returned) <= produced


def test_a_mounted_camera_sees_through_its_rotation_and_offset() -> None:
    """The truth and the rendered disc follow ``C.T (R(Θ) P − o)`` (rotation matrices)."""
    from foveate.control.mount import camera_axes
    from foveate.control.rotations import fick_rotation

    rpy, offset = np.radians([2.0, -1.5, 3.0]), np.array([0.03, -0.02, 0.05])
    target = Still(8.0, 4.0, 1.5)
    theta = np.array([0.1, 0.05])
    sc = SimCamera(
        Perspective(K_PERSPECTIVE, DIST),
        "pan_tilt",
        fixed_pose(*theta),
        target,
        SimClock(),
        SimCameraConfig(mount_rpy_rad=tuple(rpy), mount_offset_m=tuple(offset)),
    )
    P = target.position(0.0)
    p_cam = camera_axes(rpy).T @ (fick_rotation(theta) @ P - offset)
    truth = sc.truth(0.0)
    np.testing.assert_allclose(truth.x_norm, p_cam[:2] / p_cam[2], atol=1e-12)
    obs = ColorBlobDetector(sc.camera, RED_LOW, RED_HIGH).detect(sc.render(0.0, 0))
    assert obs is not None and np.linalg.norm(obs.centroid_px - truth.target_px) < 0.3
    # without the mount the target is elsewhere: the mount is really applied
    plain = perspective_camera(target, (0.1, 0.05)).truth(0.0)
    assert np.linalg.norm(plain.target_px - truth.target_px) > 20
    with pytest.raises(SimCameraError, match="mount_rpy_rad"):
        SimCameraConfig(mount_rpy_rad=(1.0, 0.0, 0.0))
