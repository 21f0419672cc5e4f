"""Benchmark of rig bring-up on the shipped imperfect simulated rig (config/sim-imperfect.toml).

The whole user path, as `foveate calibrate` runs it, with the simulated camera's pixel noise
on: the head sweeps a ChArUco board across the image and OpenCV calibrates the camera
(intrinsics and distortion); with that camera the head watches a fixed board over a pose
grid and the least squares of :mod:`foveate.control.head_calibration` solves the tilt
offset, the camera's roll and yaw (and its offset); the calibrated config is written as
`foveate calibrate head` writes it. Then the scoreboard's saccade-grid scenario (exact
controller) runs on the rig: uncalibrated, calibrated with the target's range known to the
loop (`tracking.target_distance_m`, the trajectory's 3 m), calibrated without range, and
calibrated with the range estimated from the target's size (`detector.target_size_m`).

Errors are against the simulator's truth. The head's are against the rig's exact
equivalent parameters: the true mount written with pitch 0 and the pitch folded into the
tilt zero (:func:`foveate.control.mount.absorb_pitch`); the true nominal roll and yaw differ
from those by second-order terms, also reported. Saccade residuals are the distance (px) of
the target from the desired point on the first frame after each saccade, median and max
over the grid's visible variants.

Run: ``python benchmarks/bench_calibration.py [--out DIR]``. Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "config" / "sim-imperfect.toml"


def _saccades(cfg_path: Path) -> tuple[float, float, int]:
    from foveate.daemon.bench.scoreboard import SCENARIOS, score

    _run, results = score(SCENARIOS["saccade-grid"], "exact", 1, rig_file=cfg_path)
    res = [r.saccade_residual_px for r in results if r.saccade_residual_px is not None]
    return statistics.median(res), max(res), len(res)


def _pair(s: tuple[float, float, int]) -> tuple[float, float]:
    return round(s[0], 3), round(s[1], 3)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="keep the calibration files here (default: a temp dir)")
    args = ap.parse_args(argv)

    from foveate.control.mount import absorb_pitch, camera_axes
    from foveate.daemon.app import calibration as cal
    from foveate.daemon.config import schema
    from foveate.drivers.calibration import save_camera

    out = Path(args.out or tempfile.mkdtemp(prefix="foveate-cal-"))
    out.mkdir(parents=True, exist_ok=True)
    cfg = schema.load(RIG)
    truth_lens = cfg.sim.lens
    spec = cal.board_spec(cfg)
    t0 = time.monotonic()

    fit_c, sel = cal.camera_live(cfg, spec, lambda s: None)
    cam_file = out / "camera.yaml"
    save_camera(cam_file, fit_c.camera, fit_c.image_size)
    K = fit_c.camera.K
    f_true = truth_lens.focal_px
    focal_err_pct = 100 * max(abs(K[0, 0] - f_true), abs(K[1, 1] - f_true)) / f_true
    pp_err_px = max(abs(K[0, 2] - truth_lens.cx_px), abs(K[1, 2] - truth_lens.cy_px))
    t_camera = time.monotonic() - t0

    text = RIG.read_text().replace(
        'source = "sim"\n', f'source = "sim"\ncalibration = "{cam_file}"\n', 1
    )
    c_file = out / "rig.toml"
    c_file.write_text(text)
    cfg_c = schema.load(c_file)
    fit_h = cal.head_live(cfg_c, spec, lambda s: None)
    c2 = out / "rig-calibrated.toml"
    c2.write_text(cal.calibrated_config(c_file, fit_h, cfg_c))
    t_head = time.monotonic() - t0 - t_camera

    m = cfg.sim.mount
    rpy_true = np.radians(m.camera_rpy_deg)
    rpy_eq, tau = absorb_pitch(rpy_true)
    tilt_offset_true = math.radians(m.tilt_zero_deg) + tau
    tilt_err = math.degrees(abs(fit_h.tilt_offset_rad - tilt_offset_true))
    roll_err = math.degrees(abs(fit_h.roll_rad - rpy_eq[0]))
    yaw_err = math.degrees(abs(fit_h.yaw_rad - rpy_eq[2]))
    C, Ceq = camera_axes(rpy_true), camera_axes(rpy_eq)
    # the same optical centre in the calibrated link frame: C_eq C.T o (see absorb_pitch)
    offset_eq = Ceq @ C.T @ (np.asarray(m.camera_offset_mm) / 1000)
    offset_err_mm = float(np.max(np.abs(fit_h.offset_m - offset_eq)) * 1000)

    ranged = out / "rig-calibrated-range.toml"
    ranged.write_text(
        c2.read_text().replace("[tracking]\n", "[tracking]\ntarget_distance_m = 3.0\n", 1)
    )
    assert schema.load(ranged).tracking.target_distance_m == 3.0
    sized = out / "rig-calibrated-size.toml"
    diameter = 2 * cfg.camera.disc_radius_m  # the detector's knowledge of the target
    sized.write_text(
        c2.read_text().replace("[detector]\n", f"[detector]\ntarget_size_m = {diameter}\n", 1)
    )
    assert schema.load(sized).detector.target_size_m == diameter
    sac_u = _saccades(RIG)
    sac_r = _saccades(ranged)
    sac_n = _saccades(c2)
    sac_s = _saccades(sized)

    nominal_roll = round(math.degrees(abs(fit_h.roll_rad - rpy_true[0])), 4)
    nominal_yaw = round(math.degrees(abs(fit_h.yaw_rad - rpy_true[2])), 4)
    rows: list[tuple[str, Any]] = [
        ("camera views kept", fit_c.views),
        ("focal error (worst axis), %", round(focal_err_pct, 3)),
        ("principal point error (worst), px", round(pp_err_px, 3)),
        ("camera reprojection RMS, px", round(fit_c.rms_px, 3)),
        ("head views", fit_h.views),
        ("head residual RMS, px", round(fit_h.rms_px, 3)),
        ("tilt offset error, deg", round(tilt_err, 4)),
        ("roll error, deg", round(roll_err, 4)),
        ("yaw error, deg", round(yaw_err, 4)),
        ("roll, yaw error vs the nominal angles, deg", (nominal_roll, nominal_yaw)),
        ("offset error (worst axis), mm", round(offset_err_mm, 2)),
        ("saccade residual uncalibrated median / max, px", _pair(sac_u)),
        ("saccade residual calibrated + range median / max", _pair(sac_r)),
        ("saccade residual calibrated, no range median / max", _pair(sac_n)),
        ("saccade residual calibrated, range from size", _pair(sac_s)),
        ("visible saccade variants", (sac_u[2], sac_r[2], sac_n[2], sac_s[2])),
        ("camera / head calibration time, s", (round(t_camera, 1), round(t_head, 1))),
    ]
    print(f"calibration benchmark on {RIG.name} (files in {out})")
    for name, v in rows:
        print(f"{name:<52}{v!s:>24}")
    result = {
        "focal_err_pct": round(focal_err_pct, 4),
        "pp_err_px": round(pp_err_px, 3),
        "reproj_rms_px": round(fit_c.rms_px, 3),
        "tilt_offset_err_deg": round(tilt_err, 4),
        "roll_err_deg": round(roll_err, 4),
        "yaw_err_deg": round(yaw_err, 4),
        "saccade_residual_uncalibrated_px": round(sac_u[0], 3),
        "saccade_residual_uncalibrated_max_px": round(sac_u[1], 3),
        "saccade_residual_calibrated_px": round(sac_r[0], 3),
        "saccade_residual_calibrated_max_px": round(sac_r[1], 3),
        "saccade_residual_calibrated_no_range_px": round(sac_n[0], 3),
        "saccade_residual_calibrated_no_range_max_px": round(sac_n[1], 3),
        "saccade_residual_calibrated_size_range_px": round(sac_s[0], 3),
        "saccade_residual_calibrated_size_range_max_px": round(sac_s[1], 3),
        "offset_err_mm": round(offset_err_mm, 2),
        "head_rms_px": round(fit_h.rms_px, 3),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
