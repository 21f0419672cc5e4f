"""``foveate calibrate board|camera|head``: rig bring-up (see README, "Bringing up a rig").

The work is :mod:`foveate.daemon.app.calibration` (collecting views),
:mod:`foveate.drivers.charuco` (the board, OpenCV's camera calibration) and
:mod:`foveate.control.head_calibration` (the head's least squares).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import cv2

from foveate.control.errors import FoveateError
from foveate.daemon.config import schema as config_mod
from foveate.daemon.config.schema import EX_CONFIG, ConfigError

EX_SOFTWARE = 70
EX_DATAERR = 65


def add_parser(sub: Any) -> None:
    p = sub.add_parser("calibrate", help="make the board, calibrate the camera and the head")
    csub = p.add_subparsers(dest="what", required=True)
    b = csub.add_parser("board", help="write a printable ChArUco board at its true size")
    b.add_argument("--out", required=True, help="image file to write (.png)")
    b.add_argument("--dpi", type=int, default=300)
    b.add_argument("--config", help="config whose [calibration.board] to use")
    b.add_argument("--board", help="board keys, e.g. squares_x=7,squares_y=5,square_mm=40")
    c = csub.add_parser("camera", help="intrinsics and distortion from a ChArUco board")
    c.add_argument("--config", help="the rig's config (default: the built-in simulated rig)")
    c.add_argument("--images", metavar="DIR", help="calibrate from these images, not live")
    c.add_argument("--board", help="board keys over [calibration.board]")
    c.add_argument("--out", required=True, help="calibration file to write (.yaml)")
    h = csub.add_parser("head", help="encoder zeros and the camera's mount on the head")
    h.add_argument("--config", required=True, help="the rig's config (with camera.calibration)")
    h.add_argument("--board", help="board keys over [calibration.board]")
    h.add_argument("--out", required=True, help="the calibrated copy of the config to write")
    p.set_defaults(func=cmd_calibrate)


def _load(path: str | None) -> config_mod.Config:
    return config_mod.load(path) if path else config_mod.load_default()


def _say(text: str) -> None:
    sys.stderr.write(f"\r{text}\033[K")
    sys.stderr.flush()


def cmd_calibrate(args: argparse.Namespace) -> int:
    from foveate.daemon.app import calibration as cal
    from foveate.drivers.charuco import BoardError, BoardNotFoundError, CameraCalibrationError

    try:
        cfg = _load(args.config)
        spec = cal.board_spec(cfg, args.board)
        if args.what == "board":
            return _board(spec, args)
        if args.what == "camera":
            return _camera(cfg, spec, args)
        return _head(cfg, spec, args)
    except ConfigError as exc:
        print(f"foveate calibrate: {exc}", file=sys.stderr)
        return EX_CONFIG
    except BoardError as exc:
        print(f"foveate calibrate: {exc}", file=sys.stderr)
        return EX_CONFIG
    except (BoardNotFoundError, CameraCalibrationError) as exc:
        print(f"foveate calibrate: {exc}", file=sys.stderr)
        return EX_DATAERR
    except KeyboardInterrupt:
        print("\nfoveate calibrate: interrupted; the head was stopped", file=sys.stderr)
        return 130
    except FoveateError as exc:
        print(f"foveate calibrate: {exc}", file=sys.stderr)
        return EX_DATAERR


def _board(spec: Any, args: argparse.Namespace) -> int:
    from foveate.drivers.charuco import printable_board

    if not 72 <= args.dpi <= 2400:
        raise ConfigError("--dpi", f"{args.dpi} is out of range; expected 72 to 2400")
    img = printable_board(spec, args.dpi)
    if not cv2.imwrite(args.out, img, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise ConfigError("--out", f"{args.out}: cannot write the image (use .png)")
    w_mm = spec.squares_x * spec.square_m * 1000
    h_mm = spec.squares_y * spec.square_m * 1000
    print(f"wrote {args.out}: {spec.describe()}, {w_mm:g} x {h_mm:g} mm at {args.dpi} dpi")
    print(
        f"print at 100 % (no scaling) and check that a square measures {spec.square_m * 1000:g} mm"
    )
    return 0


def _camera(cfg: config_mod.Config, spec: Any, args: argparse.Namespace) -> int:
    from foveate.daemon.app import calibration as cal
    from foveate.drivers.calibration import save_camera

    if args.images:
        fit, sel = cal.camera_from_images(Path(args.images), spec, _say)
    else:
        fit, sel = cal.camera_live(cfg, spec, _say)
    sys.stderr.write("\n")
    if fit.image_size != (cfg.camera.width_px, cfg.camera.height_px) and not args.images:
        raise ConfigError("camera.width_px", f"frames are {fit.image_size}, config differs")
    save_camera(args.out, fit.camera, fit.image_size)
    K, D = fit.camera.K, fit.camera.dist
    s = fit.std
    print(
        f"wrote {args.out} from {fit.views} views ({sel.rejected_blurred} blurred and "
        f"{sel.rejected_duplicate} duplicate views rejected; coverage {sel.coverage:.0%})"
    )
    print(f"RMS reprojection error {fit.rms_px:.3f} px (good: below 0.5 px)")
    print(f"fx = {K[0, 0]:.2f} ± {s['fx']:.2f} px   fy = {K[1, 1]:.2f} ± {s['fy']:.2f} px")
    print(f"cx = {K[0, 2]:.2f} ± {s['cx']:.2f} px   cy = {K[1, 2]:.2f} ± {s['cy']:.2f} px")
    print(
        f"k1 = {D[0]:.4f} ± {s['k1']:.4f}   k2 = {D[1]:.4f} ± {s['k2']:.4f}   "
        f"p1 = {D[2]:.5f} ± {s['p1']:.5f}   p2 = {D[3]:.5f} ± {s['p2']:.5f}"
    )
    print(f'set camera.calibration = "{Path(args.out).resolve()}" in the config')
    return 0


def _head(cfg: config_mod.Config, spec: Any, args: argparse.Namespace) -> int:
    from foveate.daemon.app import calibration as cal

    if not cfg.camera.calibration:
        print(
            "foveate calibrate: warning: camera.calibration is not set; using the nominal "
            "camera (run `foveate calibrate camera` first)",
            file=sys.stderr,
        )
    fit = cal.head_live(cfg, spec, _say)
    sys.stderr.write("\n")
    text = cal.calibrated_config(Path(args.config), fit, cfg)
    out = Path(args.out)
    out.write_text(text, encoding="utf-8")
    config_mod.load(out)  # what we wrote must load
    s = fit.std
    print(
        f"wrote {out} from {fit.views} views: residual RMS {fit.rms_px:.3f} px, "
        f"max {fit.max_px:.3f} px"
    )
    print("solved:")
    for a in (a for a in cfg.axes if a.name in fit.reversed):
        print(
            f"  the {a.name} axis turns the wrong way: direction {a.direction:+d} -> "
            f"{-a.direction:+d}  -> axes {a.name} direction"
        )
    print(
        f"  tilt offset (tilt zero + camera pitch) {math.degrees(fit.tilt_offset_rad):+.4f}° "
        f"± {math.degrees(s['tilt_offset_rad']):.4f}°  -> axes tilt zero_offset_deg"
    )
    print(
        f"  camera roll {math.degrees(fit.roll_rad):+.4f}° ± {math.degrees(s['roll_rad']):.4f}°"
        f", yaw {math.degrees(fit.yaw_rad):+.4f}° ± {math.degrees(s['yaw_rad']):.4f}°"
        "  -> camera.mount.rpy_deg"
    )
    if "offset" in fit.solved:
        o = fit.offset_m * 1000
        print(
            f"  camera offset [{o[0]:.1f}, {o[1]:.1f}, {o[2]:.1f}] mm "
            f"± {1000 * s['offset_m']:.1f} mm  -> camera.mount.offset_mm"
        )
    print("fixed:")
    for name, why in fit.fixed.items():
        print(f"  {name}: {why}")
    return 0
