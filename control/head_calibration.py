"""Head calibration: the tilt zero and the camera's mount, by least squares over board views.

The head moves through poses while the camera watches a board fixed somewhere in the
world. Each view gives the board's corners in pixels (``image_px``) with their board
coordinates (``object_m``) and the joint angles the encoders report with the current
config (``q_rad``). The model of a corner ``X`` (board frame) seen at joint angles ``q``::

    P_w = R_b X + t_b                           the board in the world (unknown, 6)
    P_l = R(q_p, q_t + τ) P_w                   Eq. 45, tilt zero off by τ (unknown)
    P_c = C(roll, 0, yaw).T (P_l - o)           the camera's mount (unknown roll, yaw, o)
    px  = camera.to_pixels(camera.project(P_c))

and the solver (Levenberg–Marquardt, numerical Jacobian) minimises the reprojection error
over every corner of every view. Observability, and what is fixed instead:

* a pan zero error only turns the world about the pan axis, which the board's unknown
  bearing absorbs: the pan zero stays at the config's value (the convention, or the
  reference direction the user set);
* a tilt zero error and a camera pitch are one rotation about the tilt axis (exactly so
  when written as :func:`foveate.control.mount.absorb_pitch` does): their sum ``τ`` is
  solved and the pitch is fixed at 0;
* roll and yaw are identified by views at several tilts;
* the offset ``o`` is solved when the views determine it (its standard deviation below
  :data:`OFFSET_STD_MAX_M`, which needs a near board and a spread of poses); otherwise it
  is fixed at 0.

Pure numpy: the board's first pose (the solver's starting point) comes from the caller,
typically from ``cv2.solvePnP`` on one view.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from foveate.control.cameras import Perspective
from foveate.control.errors import FoveateError
from foveate.control.mount import link_to_camera_rotation
from foveate.control.rotations import fick_rotation
from foveate.control.types import FloatArray

#: The offset is solved only if its standard deviation (each axis) is below this.
OFFSET_STD_MAX_M = 0.002
#: Views needed, and the spread of pan and tilt angles they must have.
MIN_VIEWS = 6
MIN_SPREAD_RAD = math.radians(10.0)
#: A flipped axis explains the views this much better before the tool calls it reversed.
FLIP_RATIO = 3.0
#: Zero and mount errors larger than this are not errors but a reversed axis.
MAX_ANGLE_RAD = math.radians(30.0)


class HeadCalibrationError(FoveateError, ValueError):
    """The views cannot calibrate the head (too few, degenerate, or an axis reversed)."""


@dataclass(frozen=True)
class HeadView:
    """One view: joint angles ``q_rad`` (encoders, current config), the board's corners
    ``object_m`` ``(N, 3)`` and where they were seen, ``image_px`` ``(N, 2)``."""

    q_rad: FloatArray
    object_m: FloatArray
    image_px: FloatArray


@dataclass(frozen=True)
class HeadFit:
    """The solution: ``tilt_offset_rad`` (the tilt joint is ``±q_tilt + tilt_offset_rad``:
    add it to the tilt axis's zero offset, see :func:`corrected_axis`),
    ``roll_rad``, ``yaw_rad`` (the mount, pitch 0), ``offset_m`` (zeros when fixed), the
    residuals in pixels, standard deviations, and which parameters were solved or fixed
    (with why)."""

    tilt_offset_rad: float
    roll_rad: float
    yaw_rad: float
    offset_m: FloatArray
    rms_px: float
    max_px: float
    std: dict[str, float]
    solved: list[str]
    fixed: dict[str, str]
    board_rotation: FloatArray
    board_translation: FloatArray
    views: int
    residuals_px: FloatArray = field(repr=False, default_factory=lambda: np.zeros(0))
    #: Axes that turn opposite to their configured ``direction`` (the fit is for them
    #: reversed: the joint angle is ``-q`` of the encoders' ``q``, plus the offset).
    reversed: tuple[str, ...] = ()


def rotvec_to_matrix(r: FloatArray) -> FloatArray:
    """Rodrigues' formula: the rotation by ``|r|`` about ``r``."""
    theta = float(np.linalg.norm(r))
    if theta < 1e-15:
        return np.eye(3)
    k = r / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * Kx + (1 - math.cos(theta)) * (Kx @ Kx)


def matrix_to_rotvec(R: FloatArray) -> FloatArray:
    """The rotation vector of ``R`` (inverse of :func:`rotvec_to_matrix`, angle < π)."""
    c = (np.trace(R) - 1.0) / 2.0
    theta = math.acos(max(-1.0, min(1.0, c)))
    if theta < 1e-12:
        return np.zeros(3)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return theta / (2 * math.sin(theta)) * w


def _project(camera: Perspective, P_c: FloatArray) -> FloatArray:
    z = np.where(P_c[:, 2] > 1e-6, P_c[:, 2], 1e-6)
    x = P_c[:, :2] / z[:, None]
    return np.asarray(camera.to_pixels(x), dtype=float)


def _residuals(
    p: FloatArray, views: Sequence[HeadView], camera: Perspective, sign: FloatArray
) -> FloatArray:
    R_b = rotvec_to_matrix(p[0:3])
    t_b = p[3:6]
    tau, roll, yaw = p[6], p[7], p[8]
    o = p[9:12]
    R_cl = link_to_camera_rotation(np.array([roll, 0.0, yaw]))
    out = []
    for v in views:
        q = sign * v.q_rad
        R = fick_rotation(np.array([q[0], q[1] + tau]))
        P_w = v.object_m @ R_b.T + t_b
        P_c = (P_w @ R.T - o) @ R_cl.T
        out.append((_project(camera, P_c) - v.image_px).ravel())
    return np.concatenate(out)


def _lm(
    f: Callable[[FloatArray], FloatArray], p0: FloatArray, free: FloatArray, iters: int = 60
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Levenberg–Marquardt over the ``free`` parameters; ``(p, residuals, J)``."""
    p = p0.copy()
    r = f(p)
    lam = 1e-3
    idx = np.flatnonzero(free)
    J = np.zeros((r.size, idx.size))
    for _ in range(iters):
        for j, i in enumerate(idx):
            h = 1e-7 * max(1.0, abs(p[i]))
            dp = p.copy()
            dp[i] += h
            J[:, j] = (f(dp) - r) / h
        g = J.T @ r
        A = J.T @ J
        improved = False
        for _ in range(10):
            step = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -g)
            trial = p.copy()
            trial[idx] += step
            r_trial = f(trial)
            if r_trial @ r_trial < r @ r:
                p, r = trial, r_trial
                lam = max(lam / 3, 1e-9)
                improved = True
                break
            lam *= 4
        if not improved or np.max(np.abs(step)) < 1e-12:
            break
    return p, r, J


def _plausible(p: FloatArray) -> bool:
    """Small tilt offset, roll and yaw (within :data:`MAX_ANGLE_RAD`) and a small offset."""
    angles = np.abs(np.remainder(p[6:9] + math.pi, 2 * math.pi) - math.pi)
    return bool(np.all(angles < MAX_ANGLE_RAD) and np.all(np.abs(p[9:12]) < 0.5))


def check_views(views: Sequence[HeadView]) -> None:
    """Refuse views that cannot calibrate: too few, or without a spread of pan and tilt."""
    if len(views) < MIN_VIEWS:
        raise HeadCalibrationError(
            f"only {len(views)} poses saw the board; need at least {MIN_VIEWS} "
            "(place the board so the head's pose grid keeps it in view)"
        )
    q = np.array([v.q_rad for v in views])
    for i, name in enumerate(("pan", "tilt")):
        spread = float(np.ptp(q[:, i]))
        if spread < MIN_SPREAD_RAD:
            raise HeadCalibrationError(
                f"degenerate poses: the {name} angles of the views with the board span "
                f"{math.degrees(spread):.1f}°; need {math.degrees(MIN_SPREAD_RAD):.0f}° or more"
            )


def solve_head(
    views: Sequence[HeadView],
    camera: Perspective,
    board_in_camera: tuple[FloatArray, FloatArray],
    *,
    solve_offset: bool | None = None,
    directions_checked: bool = True,
    fix_directions: bool = True,
) -> HeadFit:
    """Solve for the tilt offset, roll, yaw (and offset, when observable).

    ``board_in_camera``: the board's pose ``(R, t)`` in the camera frame in the first view
    (e.g. from ``solvePnP``): the starting point, taking the mount as perfect.
    ``solve_offset`` None decides by observability. With ``directions_checked`` the fit
    is repeated with each axis (and both) turned the other way; when that explains the
    views much better, the axis's ``direction`` is wrong: with ``fix_directions`` the fit
    is the reversed one and names the axes in :attr:`HeadFit.reversed`, else the
    calibration is refused with a message naming the axis.
    """
    check_views(views)
    R_cb, t_cb = (np.asarray(a, dtype=float) for a in board_in_camera)

    def start(sign: FloatArray) -> FloatArray:
        R0 = fick_rotation(sign * views[0].q_rad).T  # link → world
        return np.concatenate([matrix_to_rotvec(R0 @ R_cb), R0 @ t_cb.ravel(), np.zeros(6)])

    sign = np.ones(2)
    free = np.ones(12, bool)
    free[9:12] = solve_offset is not False
    p, r, J = _lm(lambda q: _residuals(q, views, camera, sign), start(sign), free)
    if directions_checked:
        # A reversed pan is a 180° turn of the link about the tilt axis (a tilt offset near
        # 180°), a reversed tilt one about the pan axis (a yaw near 180°): a fit is a head
        # only with small offsets. The flipped fits say which axis is reversed.
        rms = math.sqrt(float(r @ r) / r.size)
        plausible = _plausible(p)
        best: tuple[float, FloatArray] | None = None
        for flip in ([-1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]):
            s_f = np.array(flip)

            def flipped(q: FloatArray, s: FloatArray = s_f) -> FloatArray:
                return _residuals(q, views, camera, s)

            p_f, r_f, _ = _lm(flipped, start(s_f), free, 30)
            rms_f = math.sqrt(float(r_f @ r_f) / r_f.size)
            better = _plausible(p_f) and (not plausible or rms_f * FLIP_RATIO < rms)
            if better and (best is None or rms_f < best[0]):
                best = (rms_f, s_f)
        if best is not None:
            names = _reversed_names(best[1])
            if not fix_directions:
                axis = " and the ".join(names)
                raise HeadCalibrationError(
                    f"the {axis} axis turns the wrong way (the views fit a head with it "
                    f"reversed: {best[0]:.2f} px RMS); flip the sign of direction in the "
                    f"[[axes]] table named {names[0]!r} and run again"
                )
            sign = best[1]
            p, r, J = _lm(lambda q: _residuals(q, views, camera, sign), start(sign), free)
        elif not plausible:
            raise HeadCalibrationError(
                "the views fit no head with small zero and mount errors (tilt offset "
                f"{math.degrees(p[6]):.1f}°, roll {math.degrees(p[7]):.1f}°, yaw "
                f"{math.degrees(p[8]):.1f}°): check the axes' ids, direction and the board"
            )
    dof = max(1, r.size - int(free.sum()))
    sigma2 = float(r @ r) / dof
    try:
        cov = np.linalg.inv(J.T @ J) * sigma2
        std_free = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        std_free = np.full(int(free.sum()), np.inf)
    std = np.full(12, 0.0)
    std[np.flatnonzero(free)] = std_free
    fixed = {
        "pan_zero": "the board's unknown bearing absorbs it (kept at the config's value)",
        "pitch": "one rotation with the tilt zero: solved as their sum, the tilt offset",
    }
    if solve_offset is None and np.max(std[9:12]) > OFFSET_STD_MAX_M:
        fixed["offset"] = (
            f"not observable from these views (std {1000 * np.max(std[9:12]):.1f} mm): fixed at 0"
        )
        free[9:12] = False
        p[9:12] = 0.0
        p, r, J = _lm(lambda q: _residuals(q, views, camera, sign), p, free)
        std[9:12] = 0.0
    elif solve_offset is False:
        fixed["offset"] = "fixed at 0 (asked)"
    solved = ["tilt_offset", "roll", "yaw"] + ([] if "offset" in fixed else ["offset"])
    err = np.hypot(r[0::2], r[1::2])
    return HeadFit(
        tilt_offset_rad=float(p[6]),
        roll_rad=float(p[7]),
        yaw_rad=float(p[8]),
        offset_m=p[9:12].copy(),
        rms_px=float(np.sqrt(np.mean(err**2))),
        max_px=float(err.max()),
        std={
            "tilt_offset_rad": float(std[6]),
            "roll_rad": float(std[7]),
            "yaw_rad": float(std[8]),
            "offset_m": float(np.max(std[9:12])),
        },
        solved=solved,
        fixed=fixed,
        board_rotation=rotvec_to_matrix(p[0:3]),
        board_translation=p[3:6].copy(),
        views=len(views),
        residuals_px=err,
        reversed=_reversed_names(sign),
    )


def _reversed_names(sign: FloatArray) -> tuple[str, ...]:
    return tuple(n for n, s in zip(("pan", "tilt"), sign, strict=True) if s < 0)


def corrected_axis(
    name: str, zero_offset_rad: float, direction: int, fit: HeadFit
) -> tuple[float, int]:
    """An axis's calibrated ``(zero_offset_rad, direction)`` from its configured ones.

    The fit models the joint as ``s·q + c`` of the encoders' ``q = zero + direction·servo``
    (``s = -1`` for a reversed axis): that is ``(s·zero + c) + (s·direction)·servo``. For the
    tilt ``c`` is the solved tilt offset; for the pan it is not observable (the board's
    bearing absorbs it) and the pan's zero stays the configured one, by convention.
    """
    s = -1 if name in fit.reversed else 1
    if name == "tilt":
        return s * zero_offset_rad + fit.tilt_offset_rad, s * direction
    return zero_offset_rad, s * direction
