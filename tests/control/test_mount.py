"""The camera mount against first principles: rotation matrices and the pinhole projection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.control.kinematics import PanTiltKinematics
from foveate.control.mount import (
    CameraMount,
    MountError,
    SizeRange,
    absorb_pitch,
    camera_axes,
    range_from_size,
    rpy_of,
)
from foveate.control.rotations import Rx, Ry, Rz, fick_rotation
from foveate.sim_backend.world import world_angles

small = st.floats(-0.3, 0.3)


def _project(p: np.ndarray) -> np.ndarray:
    return p[:2] / p[2]


def _rig(seed: int) -> tuple[CameraMount, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    mount = CameraMount(rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.03, 0.03, 3))
    q = rng.uniform([-1.0, -0.6], [1.0, 0.6])
    # a world point in front of the camera, 0.5 .. 5 m from the axes
    direction = fick_rotation(q).T @ np.array([*rng.uniform(-0.5, 0.5, 2), 1.0])
    P = direction / np.linalg.norm(direction) * rng.uniform(0.5, 5.0)
    return mount, q, P


def _seen(mount: CameraMount, q: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The real camera's normalized point of world point P: C.T (R(Θ) P − o), projected."""
    C = camera_axes(mount.rpy_rad)
    return _project(C.T @ (fick_rotation(q) @ P - mount.offset_m))


def test_camera_axes_are_the_stated_intrinsic_rotations() -> None:
    r, p, y = 0.1, -0.2, 0.3
    np.testing.assert_allclose(camera_axes([r, p, y]), Rz(r) @ Rx(p) @ Ry(y), atol=1e-15)
    # a pure roll turns the camera's x axis towards the link's y (down): about the optical axis
    np.testing.assert_allclose(camera_axes([0.5, 0, 0])[:, 2], [0, 0, 1], atol=1e-15)


@given(small, small, small)
@settings(max_examples=60, deadline=None)
def test_rpy_of_inverts_camera_axes(r: float, p: float, y: float) -> None:
    np.testing.assert_allclose(rpy_of(camera_axes([r, p, y])), [r, p, y], atol=1e-12)


@given(small, small, small)
@settings(max_examples=60, deadline=None)
def test_absorb_pitch_is_the_same_camera_seen_from_a_further_tilted_link(
    r: float, p: float, y: float
) -> None:
    rpy2, tau = absorb_pitch([r, p, y])
    assert rpy2[1] == 0.0
    # C = Rx(τ) C': for every tilt, the camera's orientation in the world is the same
    for tilt in (-0.5, 0.0, 0.7):
        world_true = Rx(tilt) @ camera_axes([r, p, y])
        world_cal = Rx(tilt + tau) @ camera_axes(rpy2)
        np.testing.assert_allclose(world_true, world_cal, atol=1e-12)


def test_a_pure_pitch_is_a_tilt_offset() -> None:
    rpy2, tau = absorb_pitch([0.0, 0.03, 0.0])
    assert tau == pytest.approx(0.03, abs=1e-15)
    np.testing.assert_allclose(rpy2, 0.0, atol=1e-15)


@pytest.mark.parametrize("seed", range(20))
def test_camera_to_link_with_range_is_the_direction_from_the_axes(seed: int) -> None:
    mount, q, P = _rig(seed)
    x = _seen(mount, q, P)
    np.testing.assert_allclose(
        mount.camera_to_link(x, float(np.linalg.norm(P))),
        _project(fick_rotation(q) @ P),
        atol=1e-12,
    )
    np.testing.assert_allclose(
        mount.link_to_camera(_project(fick_rotation(q) @ P), float(np.linalg.norm(P))),
        x,
        atol=1e-12,
    )


@pytest.mark.parametrize("seed", range(20))
def test_mounted_kinematics_are_exact_with_the_range(seed: int) -> None:
    mount, q, P = _rig(seed)
    kin = PanTiltKinematics(mount, float(np.linalg.norm(P)))
    x = _seen(mount, q, P)
    omega = kin.target_angles(x, q)
    np.testing.assert_allclose(omega, world_angles(P), atol=1e-12)
    np.testing.assert_allclose(kin.image_point(omega, q), x, atol=1e-12)
    for x_d in (np.zeros(2), np.array([0.05, -0.03])):
        goal = kin.pose_for(omega, q, x_d)
        np.testing.assert_allclose(_seen(mount, goal, P), x_d, atol=1e-11)


def test_without_range_only_the_parallax_is_left() -> None:
    mount = CameraMount(np.radians([1.0, 2.0, -1.5]), np.array([0.015, -0.02, 0.025]))
    q = np.array([0.2, 0.1])
    errs = []
    for d in (1.0, 3.0, 30.0, 3000.0):
        P = fick_rotation(q).T @ np.array([0.3 * d, -0.2 * d, d])
        kin = PanTiltKinematics(mount, None)
        goal = kin.pose_for(kin.target_angles(_seen(mount, q, P), q), q, np.zeros(2))
        errs.append(float(np.linalg.norm(_seen(mount, goal, P))))
    # the residual is the parallax of the camera's move (the offset swings with the head):
    # it vanishes with the distance, as 1/d
    assert errs[0] > errs[1] > errs[2] > errs[3]
    assert errs[0] > 1e-4
    assert errs[1] == pytest.approx(errs[0] / 3.0, rel=0.1)
    assert errs[3] == pytest.approx(errs[0] / 3000.0, rel=0.1)


def test_identity_mount_leaves_the_paper_s_kinematics() -> None:
    kin = PanTiltKinematics(CameraMount(), 2.0)
    assert kin.mount is None
    x, q = np.array([0.3, -0.2]), np.array([0.4, 0.3])
    from foveate.control import pan_tilt

    np.testing.assert_array_equal(kin.target_angles(x, q), pan_tilt.target_angles(x, q))


def test_bad_mounts_and_ranges_are_refused() -> None:
    with pytest.raises(MountError):
        CameraMount(np.array([math.nan, 0, 0]))
    with pytest.raises(MountError):
        CameraMount(np.radians([50.0, 0, 0]))
    m = CameraMount(np.zeros(3), np.array([0.0, 0.0, 0.1]))
    with pytest.raises(MountError, match="inside the camera offset"):
        m.camera_to_link(np.zeros(2), 0.05)


@pytest.mark.parametrize("d", [0.5, 2.0, 7.0])
def test_range_from_size_inverts_the_sphere_s_image(d: float) -> None:
    f, radius = 400.0, 0.08
    size_px = 2 * f * math.tan(math.asin(radius / d))  # the sphere's image on the axis
    assert range_from_size(size_px, 2 * radius, f) == pytest.approx(d, rel=1e-12)
    assert range_from_size(0.0, 0.16, f) is None


def test_size_range_is_the_distance_from_the_axes() -> None:
    mount = CameraMount(np.zeros(3), np.array([0.0, 0.0, 0.05]))
    sr = SizeRange(0.16, 400.0, mount, smoothing=1.0)
    size_px = 2 * 400.0 * math.tan(math.asin(0.08 / 2.0))
    # 2 m from the optical centre along the axis, which is 5 cm in front of the axes
    assert sr.update(np.zeros(2), size_px) == pytest.approx(2.05, rel=1e-9)
