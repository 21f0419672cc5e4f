"""The rig's kinematics for the loop: image point ↔ world angles ↔ joint commands.

Thin adapters over :mod:`foveate.control.pan_tilt` and :mod:`foveate.control.omni`, so
the loop and the controllers are the same for both rigs. World angles ``Ω = (φ, ψ)`` are
what the estimator tracks; joints ``q`` are what the head is commanded in.
"""

from __future__ import annotations

import enum
import math
from typing import Protocol

import numpy as np

from foveate.control import omni, pan_tilt
from foveate.control.cameras import Catadioptric
from foveate.control.mount import CameraMount
from foveate.control.types import FloatArray


class RigKind(enum.StrEnum):
    """The rigs foveate drives (``rig.kind``)."""

    PAN_TILT = "pan_tilt"  # a Fick head, Sec. 3.5: joints (α_p, α_t)
    OMNI = "omni"  # a camera rotating about its axis, Sec. 3.6: joint α


class Kinematics(Protocol):
    """What the loop needs to know about a rig."""

    n_axes: int
    range_m: float | None  # the target's distance from the axes' intersection, if known

    def target_angles(self, x: FloatArray, q: FloatArray) -> FloatArray:
        """World angles of a target seen at ``x`` (normalized) from joint pose ``q``."""

    def image_point(self, omega: FloatArray, q: FloatArray) -> FloatArray:
        """Where a target at ``omega`` appears from pose ``q``."""

    def pose_for(self, omega: FloatArray, q: FloatArray, x_d: FloatArray) -> FloatArray:
        """The pose that images ``omega`` at ``x_d`` (exact position command)."""

    def pursuit(self, omega: FloatArray, omega_dot: FloatArray, q: FloatArray) -> FloatArray:
        """Joint velocity that keeps a target moving at ``omega_dot`` still in the image."""

    def decoupled_error(self, x: FloatArray, x_d: FloatArray, q: FloatArray) -> FloatArray:
        """The classical small-angle joint error of an image point (Eq. 53, 56)."""

    def decoupled_rate(self, x_dot: FloatArray, q: FloatArray) -> FloatArray:
        """The classical joint rate of an image velocity (Eq. 56)."""


_PAIR = (2,)
_F64 = np.dtype(np.float64)


def is_pair(a: object) -> bool:
    """Whether ``a`` is one point: a float64 array of shape (2,) (what the laws' own
    dispatch turns into its two Python floats, ``a.tolist()``)."""
    return type(a) is np.ndarray and a.shape == _PAIR and a.dtype is _F64


def _is_centre(x_d: FloatArray) -> bool:
    """Whether the desired image point is the image centre (a pair's two floats compared
    directly: a numpy reduction on two elements costs many times more)."""
    if isinstance(x_d, np.ndarray) and x_d.shape == (2,):
        a, b = x_d.tolist()
        return a == 0.0 and b == 0.0
    return not np.any(x_d)


class PanTiltKinematics:
    """Fick pan-tilt head with a perspective camera (Sec. 3.4–3.5).

    With a :class:`~foveate.control.mount.CameraMount` the camera is rotated (and offset)
    from the tilt link: image points are mapped to the ideal link camera of the paper
    (:meth:`CameraMount.camera_to_link`) before the laws are applied, and back for
    :meth:`image_point`, so the laws stay exact. ``range_m`` (the target's distance from
    the axes' intersection, or None) removes the parallax of an offset optical centre; the
    loop updates it when the range comes from the target's size. Pursuit rates need no
    mapping: a target still in the link camera is still in the camera rigidly fixed to it.
    """

    n_axes = 2

    def __init__(self, mount: CameraMount | None = None, range_m: float | None = None) -> None:
        self.mount = None if mount is None or mount.is_identity else mount
        self.range_m = range_m

    def _to_link(self, x: FloatArray) -> FloatArray:
        if self.mount is None:
            return x
        return self.mount.camera_to_link(x, self.range_m)

    def target_angles(self, x: FloatArray, q: FloatArray) -> FloatArray:
        x = self._to_link(x)
        if is_pair(x) and is_pair(q):  # the loop's case: on the floats
            xi, yi = x.tolist()
            ap, at = q.tolist()
            return np.array(pan_tilt.target_angles_of_floats(xi, yi, ap, at))
        return pan_tilt.target_angles(x, q)

    def image_point(self, omega: FloatArray, q: FloatArray) -> FloatArray:
        x = pan_tilt.image_point(omega, q)
        if self.mount is None:
            return x
        return self.mount.link_to_camera(x, self.range_m)

    def pose_for(self, omega: FloatArray, q: FloatArray, x_d: FloatArray) -> FloatArray:
        if self.mount is None and _is_centre(x_d):
            if is_pair(omega) and is_pair(q):  # the loop's case: on the floats
                phi, psi = omega.tolist()
                return np.array(pan_tilt.pose_for_target_of_floats(phi, psi, q.tolist()[0]))
            return pan_tilt.pose_for_target(omega, q)
        return pan_tilt.pose_for_target(omega, q, self._to_link(x_d))

    def pursuit(self, omega: FloatArray, omega_dot: FloatArray, q: FloatArray) -> FloatArray:
        if is_pair(omega) and is_pair(omega_dot) and is_pair(q):  # the loop's case
            return np.array(self.pursuit_floats(omega, omega_dot, q))
        return pan_tilt.target_pursuit_velocity(omega, omega_dot, q)

    def pursuit_floats(
        self, omega: FloatArray, omega_dot: FloatArray, q: FloatArray
    ) -> list[float]:
        """:meth:`pursuit` of one point (float64 arrays of shape (2,)) as its two Python
        floats, ``pursuit(...).tolist()`` without the array in between."""
        phi, psi = omega.tolist()
        op, ot = omega_dot.tolist()
        ap, at = q.tolist()
        return list(pan_tilt.target_pursuit_velocity_of_floats(phi, psi, ap, at, op, ot))

    def decoupled_error(self, x: FloatArray, x_d: FloatArray, q: FloatArray) -> FloatArray:
        x, x_d = self._to_link(x), self._to_link(x_d)
        return np.array(
            [math.atan(x[0]) - math.atan(x_d[0]), -(math.atan(x[1]) - math.atan(x_d[1]))]
        )

    def decoupled_rate(self, x_dot: FloatArray, q: FloatArray) -> FloatArray:
        return pan_tilt.decoupled_velocity_command(x_dot, q, np.zeros(2))


class OmniKinematics:
    """Platform rotating about Z with a catadioptric camera (Sec. 3.6).

    One joint ``q = (α,)``. World angles ``(φ, ψ)`` are those of Eq. 58; the goal is the
    image's Y axis (``x_i = 0``), so only the x component of ``x_d`` is honoured (zero).
    """

    n_axes = 1

    def __init__(self, camera: Catadioptric) -> None:
        self.camera = camera
        self.range_m: float | None = None  # the laws of a rotation need no range

    def target_angles(self, x: FloatArray, q: FloatArray) -> FloatArray:
        phi = float(q[0]) + float(omni.angular_error(x))
        k = -math.hypot(float(x[0]), float(x[1]))  # front of the rig: tan ψ < 0
        psi = math.atan(k * math.cos(phi) / (self.camera.m - self.camera.l))
        return np.array([phi, psi])

    def image_point(self, omega: FloatArray, q: FloatArray) -> FloatArray:
        return omni.image_point(omega, q[0], self.camera)

    def pose_for(self, omega: FloatArray, q: FloatArray, x_d: FloatArray) -> FloatArray:
        return np.array([float(q[0]) + math.remainder(float(omega[0]) - float(q[0]), 2 * math.pi)])

    def pursuit(self, omega: FloatArray, omega_dot: FloatArray, q: FloatArray) -> FloatArray:
        """The rate that holds ``x_i`` still at pose ``q``.

        With Table 7's ``x_i = k sin δ``, ``y_i = k cos δ``, ``k = (m−l) tan ψ / cos φ`` and
        ``δ = φ − α``: ``∂x_i/∂α = −y_i`` (Eq. 61), so ``ẋ_i = 0`` gives
        ``α̇ = φ̇ (1 + tan φ tan δ) + ψ̇ tan δ / (sin ψ cos ψ)``. At the goal (``δ = 0``,
        where the controllers evaluate it) that is ``α̇ = φ̇``. One joint cannot hold
        ``y_i`` too.
        """
        phi, psi = float(omega[0]), float(omega[1])
        phi_dot, psi_dot = float(omega_dot[0]), float(omega_dot[1])
        delta = phi - float(q[0])
        if delta == 0.0:
            return np.array([phi_dot])
        cos_d, sc = math.cos(delta), math.sin(psi) * math.cos(psi)
        if abs(cos_d) < 1e-12 or abs(sc) < 1e-12:
            return np.array([phi_dot])  # the target is on the image's x axis or centre
        tan_d = math.sin(delta) / cos_d
        return np.array([phi_dot * (1.0 + math.tan(phi) * tan_d) + psi_dot * tan_d / sc])

    def decoupled_error(self, x: FloatArray, x_d: FloatArray, q: FloatArray) -> FloatArray:
        return np.array([float(omni.angular_error(x))])

    def decoupled_rate(self, x_dot: FloatArray, q: FloatArray) -> FloatArray:
        return np.zeros(1)
