"""Rig bring-up: collect board views with the head, calibrate the camera and the head.

``foveate calibrate camera`` and ``foveate calibrate head`` run this. The head moves
through a grid of poses inside its configured limits at reduced speed
(:data:`MOVE_SPEED_RAD_S`), and at each pose, once the head has settled, the encoders are
read and a frame is taken: from the configured camera, or on a simulated rig from a
:class:`~foveate.sim_backend.board_view.BoardScene` — a board placed in the simulated
world, seen through the true (imperfect) lens and mount from the servos' true pose. The
head is stopped at the end and on any failure (Ctrl-C included).
"""

from __future__ import annotations

import logging
import math
import tomllib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from foveate.control.cameras import CameraModel, Perspective
from foveate.control.errors import FoveateError
from foveate.control.head_calibration import HeadFit, HeadView, corrected_axis, solve_head
from foveate.control.mount import CameraMount
from foveate.control.types import FloatArray
from foveate.daemon.app.rig import Rig, build, camera_model, sim_lens
from foveate.daemon.config.schema import Config, ConfigError
from foveate.daemon.config.toml_out import dumps
from foveate.drivers.charuco import (
    BoardError,
    BoardNotFoundError,
    BoardSpec,
    BoardView,
    CameraFit,
    ViewSelector,
    board_image,
    board_pose,
    calibrate_camera,
    detect_board,
)

log = logging.getLogger(__name__)

#: Calibration moves run at most this fast.
MOVE_SPEED_RAD_S = math.radians(60.0)
#: A pose counts as reached within this of the goal, or after :data:`SETTLE_TIMEOUT_S`.
SETTLE_TOLERANCE_RAD = math.radians(0.3)
SETTLE_TIMEOUT_S = 4.0
#: Where the simulated board stands for each calibration (distance, pan, tilt).
SIM_BOARD_CAMERA = (0.33, 0.0, 0.0)
SIM_BOARD_HEAD = (0.45, math.radians(10.0), math.radians(5.0))

Progress = Callable[[str], None]


class CalibrationMoveError(FoveateError, RuntimeError):
    """The head stopped answering during a calibration move (it is stopped)."""


def board_spec(cfg: Config, text: str | None = None) -> BoardSpec:
    """The board of ``[calibration.board]``, with ``--board`` keys over it."""
    b = cfg.calibration.board
    try:
        base = BoardSpec(
            b.squares_x, b.squares_y, b.square_mm / 1000, b.marker_mm / 1000, b.dictionary
        )
    except BoardError as exc:
        raise ConfigError("calibration.board", str(exc)) from exc
    return BoardSpec.parse(text, base) if text else base


def require_perspective(cfg: Config) -> None:
    """Refuse a catadioptric camera: its calibration is out of scope."""
    if cfg.camera.model is not CameraModel.PERSPECTIVE:
        raise ConfigError(
            "camera.model",
            f"{cfg.camera.model.value!r}: foveate calibrates perspective cameras only; "
            "calibrate a catadioptric camera with OpenCV's omnidir module",
        )


def pose_grid(
    cfg: Config, centre: tuple[float, float], half_span_rad: tuple[float, float], n: int = 5
) -> list[FloatArray]:
    """An ``n`` × ``n`` grid of (pan, tilt) around ``centre``, inside the axes' limits."""
    lims = [(math.radians(a.min_deg), math.radians(a.max_deg)) for a in cfg.axes]
    out = []
    for i, t in enumerate(np.linspace(-half_span_rad[1], half_span_rad[1], n)):
        pans = np.linspace(-half_span_rad[0], half_span_rad[0], n)
        for p in pans if i % 2 == 0 else pans[::-1]:  # serpentine: short moves
            q = np.array([centre[0] + p, centre[1] + t])
            if all(lo <= v <= hi for v, (lo, hi) in zip(q, lims, strict=True)):
                out.append(q)
    return out


@dataclass
class Station:
    """A rig ready to collect views (see the module docstring)."""

    rig: Rig
    grab: Callable[[], np.ndarray | None]

    def views(self, poses: Sequence[FloatArray]) -> Iterator[tuple[FloatArray, np.ndarray | None]]:
        """Move to each pose; yield the encoders' joint angles and the image there."""
        rig = self.rig
        for goal in poses:
            rig.head.command_position(np.asarray(goal, dtype=float), MOVE_SPEED_RAD_S)
            deadline = rig.clock.now_s() + SETTLE_TIMEOUT_S
            while True:
                rig.clock.sleep_until(rig.clock.now_s() + 0.02)
                state = rig.head.read_state()
                if rig.sim is not None:
                    rig.sim.true_pose.record(rig.clock.now_s())
                near = np.max(np.abs(state.positions_rad - goal)) < SETTLE_TOLERANCE_RAD
                slow = np.max(np.abs(state.velocities_rad_s)) < 0.01
                if state.fresh and near and slow:
                    break
                if rig.clock.now_s() > deadline:
                    if not state.fresh:
                        raise CalibrationMoveError(
                            f"the head did not report its position for {SETTLE_TIMEOUT_S} s "
                            f"({getattr(state, 'error', None)}); stopped"
                        )
                    log.warning("pose %s not reached within %s s", goal, SETTLE_TIMEOUT_S)
                    break
            rig.clock.sleep_until(rig.clock.now_s() + 0.1)  # let the image settle
            state = rig.head.read_state()
            if rig.sim is not None:
                rig.sim.true_pose.record(rig.clock.now_s())
            yield np.asarray(state.positions_rad, dtype=float), self.grab()

    def close(self) -> None:
        self.rig.close()


def open_station(cfg: Config, spec: BoardSpec, board_at: tuple[float, float, float]) -> Station:
    """Build the rig of ``cfg``; on a simulated rig, place the board at ``board_at``
    (distance, pan, tilt from the axes' intersection) in the simulated world."""
    import dataclasses

    # the head holds each pose while a frame is taken and processed (which can take longer
    # than the bus watchdog's period); closing the station stops it
    cfg = dataclasses.replace(cfg, bus=dataclasses.replace(cfg.bus, watchdog_ms=0))
    scene = None
    if cfg.rig.simulated:
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, realtime=False))
        scene = _sim_scene(cfg, spec, board_at)  # before the rig: it takes a while
    rig = build(cfg)
    if scene is not None and rig.sim is not None:
        sim, board = rig.sim, scene

        def grab() -> np.ndarray | None:
            return board.render(sim.true_pose.at(rig.clock.now_s()))

    else:
        source = rig.source

        def grab() -> np.ndarray | None:
            frame = source.latest(timeout_s=1.0)
            return None if frame is None else np.asarray(frame.image)

    return Station(rig, grab)


def _sim_scene(cfg: Config, spec: BoardSpec, board_at: tuple[float, float, float]) -> Any:
    from foveate.sim_backend.board_view import BoardScene, facing_board_pose

    lens = sim_lens(cfg, camera_model(cfg))
    assert isinstance(lens, Perspective)
    distance, pan, tilt = board_at
    R_wb, t_wb = facing_board_pose(distance, pan, tilt, spec.size_m)
    m = cfg.sim.mount
    mount = CameraMount(np.radians(m.camera_rpy_deg), np.asarray(m.camera_offset_mm) / 1000.0)
    return BoardScene(
        lens,
        (cfg.camera.width_px, cfg.camera.height_px),
        board_image(spec, float(lens.K[0, 0]) / distance),
        spec.size_m,
        R_wb,
        t_wb,
        mount,
        cfg.camera.noise_sigma,
        cfg.sim.seed,
    )


def camera_from_images(
    folder: Path, spec: BoardSpec, progress: Progress = log.info
) -> tuple[CameraFit, ViewSelector]:
    """Calibrate from the images (``*.png``, ``*.jpg``, ``*.jpeg``, ``*.bmp``) in ``folder``."""
    files = sorted(
        p for p in Path(folder).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp")
    )
    if not files:
        raise ConfigError("--images", f"{folder}: no .png/.jpg/.bmp images")
    selector: ViewSelector | None = None
    for p in files:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if img is None:
            progress(f"{p.name}: not an image, skipped")
            continue
        if selector is None:
            selector = ViewSelector((img.shape[1], img.shape[0]))
        elif (img.shape[1], img.shape[0]) != selector.image_size:
            raise ConfigError(
                "--images", f"{p}: {img.shape[1]}x{img.shape[0]} differs from the first"
            )
        kept = selector.offer(detect_board(img, spec))
        what = "kept" if kept else "no board / rejected"
        progress(f"{p.name}: {what}; coverage {selector.coverage:.0%}")
    assert selector is not None
    return _fit(selector, spec), selector


def _fit(selector: ViewSelector, spec: BoardSpec) -> CameraFit:
    if not selector.views:
        raise BoardNotFoundError(
            f"no view showed the board ({spec.describe()}); check the board in view and "
            "its spec ([calibration.board] or --board)"
        )
    return calibrate_camera(selector.views, selector.image_size)


def camera_live(
    cfg: Config, spec: BoardSpec, progress: Progress = log.info, grid: int = 7
) -> tuple[CameraFit, ViewSelector]:
    """Calibrate the configured (or simulated) camera, the head sweeping the board across
    the image."""
    require_perspective(cfg)
    station = open_station(cfg, spec, SIM_BOARD_CAMERA)
    selector = ViewSelector((cfg.camera.width_px, cfg.camera.height_px))
    poses = pose_grid(cfg, (0.0, 0.0), (math.radians(55), math.radians(50)), grid)
    try:
        for i, (_q, image) in enumerate(station.views(poses)):
            view = None if image is None else detect_board(image, spec)
            kept = selector.offer(view)
            progress(
                f"pose {i + 1}/{len(poses)}: "
                + ("no board" if view is None else f"{len(view.ids)} corners")
                + (" kept" if kept else "")
                + f"; coverage {selector.coverage:.0%}"
            )
    finally:
        station.close()
    return _fit(selector, spec), selector


def head_live(
    cfg: Config, spec: BoardSpec, progress: Progress = log.info, grid: int = 5
) -> HeadFit:
    """Calibrate the head of ``cfg`` (its camera model: ``camera.calibration``)."""
    require_perspective(cfg)
    cam = camera_model(cfg)
    assert isinstance(cam, Perspective)
    station = open_station(cfg, spec, SIM_BOARD_HEAD)
    d, pan, tilt = SIM_BOARD_HEAD if cfg.rig.simulated else (0.0, 0.0, 0.0)
    poses = pose_grid(cfg, (pan, tilt), (math.radians(20), math.radians(20)), grid)
    views: list[tuple[FloatArray, BoardView]] = []
    try:
        for i, (q, image) in enumerate(station.views(poses)):
            view = None if image is None else detect_board(image, spec)
            if view is not None:
                views.append((q, view))
            progress(
                f"pose {i + 1}/{len(poses)}: "
                + ("no board" if view is None else f"{len(view.ids)} corners")
            )
    finally:
        station.close()
    if not views:
        raise BoardNotFoundError(
            f"no pose saw the board ({spec.describe()}); check it is in view and its spec"
        )
    first = board_pose(views[0][1], cam)
    if first is None:
        raise BoardNotFoundError("solvePnP failed on the first view of the board")
    R_cb = np.asarray(cv2.Rodrigues(first[0])[0], dtype=float)
    hv = [HeadView(q, v.object_m, v.corners_px) for q, v in views]
    return solve_head(hv, cam, (R_cb, first[1]))


def calibrated_config(path: Path, fit: HeadFit, cfg: Config) -> str:
    """The text of the config at ``path`` with the head calibration's keys set."""
    doc: dict[str, Any] = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    axes = doc.setdefault("axes", [{"name": a.name, "id": a.id} for a in cfg.axes])
    for i, a in enumerate(cfg.axes):
        if i >= len(axes):
            axes.append({"name": a.name, "id": a.id})
        if a.name not in ("pan", "tilt"):
            continue
        zero_rad, direction = corrected_axis(
            a.name, math.radians(a.zero_offset_deg), a.direction, fit
        )
        axes[i]["zero_offset_deg"] = round(math.degrees(zero_rad), 5)
        if direction != a.direction or "direction" in axes[i]:
            axes[i]["direction"] = direction
    camera = doc.setdefault("camera", {})
    camera["mount"] = {
        "rpy_deg": [round(math.degrees(fit.roll_rad), 5), 0.0, round(math.degrees(fit.yaw_rad), 5)],
        "offset_mm": [round(1000.0 * float(v), 3) for v in fit.offset_m],
    }
    header = (
        f"Calibrated copy of {path}, written by `foveate calibrate head`\n"
        f"(axes.zero_offset_deg{', axes.direction' if fit.reversed else ''} and "
        f"[camera.mount]; residual RMS {fit.rms_px:.2f} px).\n"
        "Comments of the original are not carried over."
    )
    return dumps(doc, header)
