"""A simulated rig with its tilt servo mounted reversed, end to end: `foveate calibrate head`
finds the axis, writes its ``direction`` and zero, and the exact saccade then lands."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from foveate.control.cameras import Perspective
from foveate.control.mount import absorb_pitch
from foveate.daemon.app.rig import camera_model, sim_lens
from foveate.daemon.bench.scoreboard import SCENARIOS, _config, run_once
from foveate.daemon.cli.main import main
from foveate.daemon.config import schema
from foveate.drivers.calibration import save_camera

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "config" / "sim-imperfect.toml"
# saccade-grid variants: home tilt 0°, target 30° / 60° away in pan and tilt
VARIANTS = [
    i
    for i, v in enumerate(SCENARIOS["saccade-grid"].variants)
    if v["axes_home"]["tilt"] == 0.0
    and v["sim"]["trajectory_params"]["angles_deg"][0] in ([30.0, 60.0], [-30.0, -60.0])
]


def _rig(tmp_path: Path, reversed_tilt: bool) -> Path:
    """The imperfect rig, camera calibrated (its true lens), tilt optionally reversed."""
    cfg = schema.load(RIG)
    lens = sim_lens(cfg, camera_model(cfg))
    assert isinstance(lens, Perspective)
    cam = tmp_path / "camera.yaml"
    save_camera(cam, lens, (cfg.camera.width_px, cfg.camera.height_px))
    text = RIG.read_text().replace('source = "sim"\n', f'source = "sim"\ncalibration = "{cam}"\n')
    if reversed_tilt:
        text = text.replace("[sim.mount]", "[sim.mount]\ntilt_direction = -1", 1)
    path = tmp_path / "rig.toml"
    path.write_text(text)
    return path


def _residuals(rig_file: Path) -> list[float | None]:
    scen = SCENARIOS["saccade-grid"]
    out = []
    for i in VARIANTS:
        r = run_once(_config(scen, scen.variants[i], "exact", 1, rig_file), scen.duration_s)
        out.append(r.saccade_residual_px)
    return out


@pytest.mark.slow
def test_a_reversed_tilt_is_found_written_and_the_saccade_lands(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    assert len(VARIANTS) == 2
    rig = _rig(tmp_path, reversed_tilt=True)
    assert schema.load(rig).axes[1].direction == 1  # the daemon believes +1; the truth is -1
    before = _residuals(rig)
    # uncalibrated, the head turns the wrong way in tilt: the target is lost or far off
    assert all(r is None or r > 50.0 for r in before), before

    out = tmp_path / "rig-calibrated.toml"
    assert main(["calibrate", "head", "--config", str(rig), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "the tilt axis turns the wrong way: direction +1 -> -1" in said
    c2 = schema.load(out)
    pan, tilt = c2.axes
    assert tilt.direction == -1 and pan.direction == 1
    m = schema.load(rig).sim.mount
    _rpy, tau = absorb_pitch(np.radians(m.camera_rpy_deg))
    assert tilt.zero_offset_deg == pytest.approx(m.tilt_zero_deg + math.degrees(tau), abs=0.05)
    assert pan.zero_offset_deg == 0.0  # fixed by convention

    ranged = tmp_path / "rig-calibrated-range.toml"
    ranged.write_text(
        out.read_text().replace("[tracking]\n", "[tracking]\ntarget_distance_m = 3.0\n")
    )
    after = _residuals(ranged)
    assert all(r is not None and r <= 2.0 for r in after), after


def test_a_rig_with_no_reversed_axis_keeps_its_directions(tmp_path: Path) -> None:
    from foveate.control.head_calibration import HeadFit
    from foveate.daemon.app.calibration import calibrated_config

    rig = _rig(tmp_path, reversed_tilt=False)
    cfg = schema.load(rig)
    fit = HeadFit(
        math.radians(0.5), 0.0, 0.0, np.zeros(3), 0.1, 0.2, {}, [], {}, np.eye(3), np.zeros(3), 20
    )
    text = calibrated_config(rig, fit, cfg)
    assert "direction" not in text
    flipped = HeadFit(
        math.radians(0.5),
        0.0,
        0.0,
        np.zeros(3),
        0.1,
        0.2,
        {},
        [],
        {},
        np.eye(3),
        np.zeros(3),
        20,
        reversed=("tilt",),
    )
    out = tmp_path / "c2.toml"
    out.write_text(calibrated_config(rig, flipped, cfg))
    tilt = schema.load(out).axes[1]
    assert tilt.direction == -1 and tilt.zero_offset_deg == pytest.approx(0.5)
