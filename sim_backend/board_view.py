"""A flat calibration board placed in the simulated world, seen by the simulated camera.

:class:`BoardScene` renders what the camera on the (imperfect) head sees of a planar board
— any image of it, e.g. a ChArUco board drawn by OpenCV — through the camera's true lens
(distortion included) and true mount, by ray casting: every pixel's ray (undistorted once
and cached) is intersected with the board's plane and the board's image is sampled there
(``cv2.remap``, bilinear: draw the board image at about the resolution the camera sees it
with, so that sampling it stays smooth). Seeded noise
in grey levels is added per view.

The board's frame: origin at the board image's top-left corner, x along its rows, y down
its columns, z into the board (away from a viewer who sees it the right way round);
``R_wb`` and ``t_wb`` place it in the world (the pan-tilt world of
:mod:`foveate.sim_backend.world`).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike

from foveate.control.cameras import Perspective
from foveate.control.mount import CameraMount
from foveate.control.rotations import Rx, Ry, fick_rotation
from foveate.control.types import FloatArray

__all__ = ["BoardScene", "facing_board_pose"]

_WALL_GREY = 140.0
#: The lens's blur, in pixels of the board's image.
BLUR_SIGMA_BOARD_PX = 0.7


def facing_board_pose(
    distance_m: float, pan_rad: float, tilt_rad: float, size_m: tuple[float, float]
) -> tuple[FloatArray, FloatArray]:
    """``(R_wb, t_wb)`` of a board centred at ``distance_m`` in the direction (pan, tilt)
    from the axes' intersection, facing it (upright, readable by a camera looking at it)."""
    R_wb = Ry(pan_rad) @ Rx(-tilt_rad)  # board axes = a camera's axes looking that way
    centre = R_wb @ np.array([0.0, 0.0, distance_m])
    t_wb = centre - R_wb @ np.array([0.5 * size_m[0], 0.5 * size_m[1], 0.0])
    return R_wb, t_wb


class BoardScene:
    """Renders the board at ``(R_wb, t_wb)`` from head pose ``theta`` (see the module doc).

    ``board_image`` is a grey uint8 image of the board spanning ``size_m`` (width,
    height); ``camera`` the true lens; ``mount`` the camera's true mount on the tilt link.
    """

    def __init__(
        self,
        camera: Perspective,
        image_size: tuple[int, int],
        board_image: np.ndarray,
        size_m: tuple[float, float],
        R_wb: ArrayLike,
        t_wb: ArrayLike,
        mount: CameraMount | None = None,
        noise_sigma: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.camera = camera
        self.image_size = image_size
        # a lens does not image a step as a step: blur the board slightly (about one pixel
        # where the board's image matches the camera's resolution), which also keeps the
        # bilinear sampling free of aliasing
        self.board = cv2.GaussianBlur(
            np.asarray(board_image, dtype=np.float32), (0, 0), BLUR_SIGMA_BOARD_PX
        )
        self.size_m = size_m
        self.R_wb = np.asarray(R_wb, dtype=float)
        self.t_wb = np.asarray(t_wb, dtype=float)
        self.mount = mount or CameraMount()
        self.noise_sigma = float(noise_sigma)
        self.seed = seed
        w, h = image_size
        u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        x = camera.to_normalized(np.stack((u, v), axis=-1))
        rays = np.concatenate((x, np.ones(x.shape[:-1] + (1,))), axis=-1)
        self._rays_c = rays.reshape(-1, 3)  # camera-frame rays, one per pixel
        self._views = 0

    def render(self, theta: ArrayLike) -> np.ndarray:
        """The grey uint8 image the camera sees from joint angles ``theta = (α_p, α_t)``."""
        R = fick_rotation(np.asarray(theta, dtype=float)[:2])  # world → link
        R_wc = R.T @ self.mount.R_cl.T  # camera → world (directions)
        centre = R.T @ self.mount.offset_m
        d = self._rays_c @ R_wc.T
        n = self.R_wb[:, 2]
        den = d @ n
        safe = np.where(np.abs(den) > 1e-12, den, np.nan)
        lam = np.nan_to_num(((self.t_wb - centre) @ n) / safe, nan=-1.0)
        p = centre + lam[:, None] * d
        b = (p - self.t_wb) @ self.R_wb  # board coordinates
        bh, bw = self.board.shape[:2]
        sx, sy = bw / self.size_m[0], bh / self.size_m[1]
        w, h = self.image_size
        map_x = np.where(lam > 0, b[:, 0] * sx - 0.5, -10).reshape(h, w).astype(np.float32)
        map_y = np.where(lam > 0, b[:, 1] * sy - 0.5, -10).reshape(h, w).astype(np.float32)
        img = cv2.remap(
            self.board,
            map_x,
            map_y,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=_WALL_GREY,
        )
        if self.noise_sigma > 0:
            rng = np.random.default_rng([self.seed, self._views])
            img = img + np.asarray(rng.normal(0.0, self.noise_sigma, img.shape), np.float32)
        self._views += 1
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)
