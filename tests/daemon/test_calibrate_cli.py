"""``foveate calibrate``: the board, bad input, the calibrated config, the config keys."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from foveate.control.head_calibration import HeadFit
from foveate.daemon.app.calibration import calibrated_config, pose_grid
from foveate.daemon.cli.main import main
from foveate.daemon.config import schema
from foveate.daemon.config.schema import EX_CONFIG, ConfigError
from foveate.daemon.config.toml_out import dumps

ROOT = Path(__file__).resolve().parents[2]


def test_board_is_written_at_its_true_size(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "board.png"
    rc = main(
        [
            "calibrate",
            "board",
            "--out",
            str(out),
            "--dpi",
            "100",
            "--board",
            "square_mm=20,marker_mm=15",
        ]
    )
    assert rc == 0
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    # 7 squares of 20 mm at 100 dpi, plus 1 cm margins
    assert img.shape[1] == pytest.approx((140 + 20) / 25.4 * 100, abs=2)
    assert "a square measures 20 mm" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["board", "--board", "squares_x=x"], "not key=number"),
        (["board", "--board", "marker_mm=90"], "must be positive and below square_mm"),
        (["board", "--dpi", "5"], "--dpi: 5 is out of range"),
    ],
)
def test_bad_board_input_exits_78(
    tmp_path: Path, capsys: pytest.CaptureFixture, argv: list[str], message: str
) -> None:
    rc = main(["calibrate", *argv, "--out", str(tmp_path / "b.png")])
    assert rc == EX_CONFIG
    assert message in capsys.readouterr().err
    assert not (tmp_path / "b.png").exists()


def test_a_catadioptric_camera_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = main(
        ["calibrate", "head", "--config", str(ROOT / "config/sim-omni.toml"), "--out", "x.toml"]
    )
    assert rc == EX_CONFIG
    assert "perspective cameras only" in capsys.readouterr().err


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[camera.mount]\nrpy_deg = [50.0, 0.0, 0.0]\n", "camera.mount.rpy_deg[0]"),
        ("[camera.mount]\noffset_mm = [0.0, 0.0]\n", "camera.mount.offset_mm"),
        ("[camera.mount]\ncolour = 1\n", "camera.mount.colour"),
        ("[sim.lens]\nk1 = 5.0\n", "sim.lens.k1"),
        ("[sim.mount]\ntilt_zero_deg = 'a'\n", "sim.mount.tilt_zero_deg"),
        (
            "[calibration.board]\nsquare_mm = 10.0\nmarker_mm = 12.0\n",
            "calibration.board.marker_mm",
        ),
        ("[tracking]\ntarget_distance_m = -1.0\n", "tracking.target_distance_m"),
    ],
)
def test_bad_calibration_keys_name_the_full_key(tmp_path: Path, text: str, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        schema.load(_write(tmp_path, text))
    assert err.value.key == key


def test_a_range_inside_the_camera_offset_is_refused(tmp_path: Path) -> None:
    from foveate.control.cameras import Perspective
    from foveate.daemon.app.rig import derive

    cfg = schema.load(
        _write(
            tmp_path,
            "[camera.mount]\noffset_mm = [0, 0, 80]\n[tracking]\ntarget_distance_m = 0.05\n",
        )
    )
    with pytest.raises(ConfigError) as err:
        derive(cfg, Perspective.from_focal(400.0))
    assert err.value.key == "tracking.target_distance_m"


def test_toml_writer_round_trips_a_config() -> None:
    doc = tomllib.loads((ROOT / "config/sim-imperfect.toml").read_text())
    doc["sim"]["trajectory_params"] = {"angles_deg": [[1.0, 2.0]], "name": 'a "b"'}
    assert tomllib.loads(dumps(doc, "header\nline")) == doc


def test_calibrated_config_sets_the_calibrated_keys(tmp_path: Path) -> None:
    src = ROOT / "config/sim-imperfect.toml"
    cfg = schema.load(src)
    fit = HeadFit(
        tilt_offset_rad=math.radians(0.5),
        roll_rad=math.radians(1.25),
        yaw_rad=math.radians(-2.5),
        offset_m=np.array([0.015, -0.02, 0.025]),
        rms_px=0.3,
        max_px=0.8,
        std={},
        solved=["tilt_offset", "roll", "yaw", "offset"],
        fixed={},
        board_rotation=np.eye(3),
        board_translation=np.zeros(3),
        views=20,
    )
    out = tmp_path / "c2.toml"
    out.write_text(calibrated_config(src, fit, cfg))
    c2 = schema.load(out)
    assert c2.axes[1].zero_offset_deg == pytest.approx(0.5)
    assert c2.axes[0].zero_offset_deg == 0.0  # the pan zero is fixed by convention
    assert c2.camera.mount.rpy_deg == pytest.approx([1.25, 0.0, -2.5])
    assert c2.camera.mount.offset_mm == pytest.approx([15.0, -20.0, 25.0])
    assert c2.sim == cfg.sim and c2.camera.width_px == cfg.camera.width_px


def test_calibration_poses_stay_inside_the_limits() -> None:
    cfg = schema.load_default()
    poses = pose_grid(cfg, (0.0, 0.0), (math.radians(100), math.radians(80)), 5)
    lim = [(math.radians(a.min_deg), math.radians(a.max_deg)) for a in cfg.axes]
    assert poses and all(lo <= q[i] <= hi for q in poses for i, (lo, hi) in enumerate(lim))


def test_bench_config_file_keys_win_over_the_scenario(tmp_path: Path) -> None:
    from foveate.daemon.bench.scoreboard import SCENARIOS, _config

    scen = SCENARIOS["saccade-grid"]
    rig = ROOT / "config/sim-imperfect.toml"
    cfg = _config(scen, scen.variants[0], "exact", 1, rig)
    assert cfg.sim.mount.tilt_zero_deg == -1.5 and cfg.sim.lens.k1 == -0.2
    assert cfg.sim.trajectory == "saccade_targets"  # the file does not set it
    assert cfg.tracking.saccade_settle_s == 0.4  # the file's own value
    assert cfg.axes[1].home_deg == 23.0 and cfg.axes[1].max_deg == 89.0
    p = _write(tmp_path, rig.read_text().replace("disc_radius_m = 0.08", "disc_radius_m = 0.1"))
    assert _config(scen, scen.variants[0], "exact", 1, p).camera.disc_radius_m == 0.1


def test_a_calibration_file_of_another_size_is_refused(tmp_path: Path) -> None:
    from foveate.control.cameras import Perspective
    from foveate.daemon.app.rig import camera_model
    from foveate.drivers.calibration import save_camera

    f = tmp_path / "camera.yaml"
    save_camera(f, Perspective.from_focal(400.0, 319.5, 239.5), (1280, 720))
    cfg = schema.load(_write(tmp_path, f'[camera]\ncalibration = "{f}"\n'))
    with pytest.raises(ConfigError, match="calibrated for 1280x720 px images") as err:
        camera_model(cfg)
    assert err.value.key == "camera.calibration" and str(f) in str(err.value)


def test_camera_from_a_folder_of_images(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from foveate.control.cameras import Perspective
    from foveate.control.rotations import Rx, Ry
    from foveate.drivers.calibration import load_calibration
    from foveate.drivers.charuco import BoardSpec, board_image
    from foveate.sim_backend.board_view import BoardScene, facing_board_pose

    spec = BoardSpec(7, 5, 0.03, 0.022)
    true = Perspective(np.array([[330.0, 0, 205.0], [0, 330.0, 148.0], [0, 0, 1]]))
    folder = tmp_path / "views"
    folder.mkdir()
    R, t = facing_board_pose(0.28, 0.0, 0.0, spec.size_m)
    centre = R @ np.array([0.105, 0.075, 0.0]) + t
    n = 0
    for turn in (np.eye(3), Ry(0.6), Rx(-0.6), Ry(-0.6)):
        R2 = turn @ R
        t2 = centre - R2 @ np.array([0.105, 0.075, 0.0])
        img = board_image(spec, 330.0 / 0.28)
        scene = BoardScene(true, (400, 300), img, spec.size_m, R2, t2, noise_sigma=1.0)
        for p in np.radians([-15, 15]):
            cv2.imwrite(str(folder / f"v{n:02d}.png"), scene.render((p, 0.1)))
            n += 1
    (folder / "notes.txt").write_text("not an image")
    out = tmp_path / "camera.yaml"
    board = "squares_x=7,squares_y=5,square_mm=30,marker_mm=22"
    argv = ["calibrate", "camera", "--images", str(folder), "--board", board, "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "RMS reprojection error" in text and "fx = " in text
    loaded = load_calibration(out)
    assert loaded.image_size == (400, 300)
    assert loaded.camera.K[0, 0] == pytest.approx(330.0, rel=0.05)
    # the same views with a board of another spec: nothing found, nothing written
    other = tmp_path / "other.yaml"
    argv = ["calibrate", "camera", "--images", str(folder), "--board", "dictionary=DICT_5X5_50"]
    assert main([*argv, "--out", str(other)]) == 65
    assert "no view showed the board" in capsys.readouterr().err
    assert not other.exists()


def test_bench_refuses_a_bad_rig_config(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    p = _write(tmp_path, "[camera.mount]\nrpy_deg = [1.0, 2.0]\n")
    assert main(["bench", "--config", str(p), "--scenario", "saccade-grid"]) == EX_CONFIG
    assert "camera.mount.rpy_deg" in capsys.readouterr().err


def test_a_head_that_stops_answering_ends_the_calibration_moves() -> None:
    from types import SimpleNamespace

    from foveate.daemon.app.calibration import CalibrationMoveError, Station
    from foveate.drivers.interfaces import HeadState
    from foveate.sim_backend.clock import SimClock

    clock = SimClock()
    sent = []
    head = SimpleNamespace(
        command_position=lambda q, v: sent.append((q, v)),
        read_state=lambda: HeadState(np.zeros(2), np.zeros(2), clock.now_s(), fresh=False),
    )
    station = Station(SimpleNamespace(head=head, clock=clock, sim=None), lambda: None)
    with pytest.raises(CalibrationMoveError, match="did not report its position"):
        list(station.views([np.array([0.2, 0.1])]))
    # the move was asked at the reduced calibration speed
    assert sent and sent[0][1] == pytest.approx(math.radians(60.0))


def test_a_missing_calibration_file_says_how_to_make_it(tmp_path: Path) -> None:
    from foveate.daemon.app.rig import camera_model

    missing = tmp_path / "camera.yaml"
    cfg = schema.load(_write(tmp_path, f'[camera]\ncalibration = "{missing}"\n'))
    with pytest.raises(ConfigError, match="no such calibration file.*foveate calibrate camera"):
        camera_model(cfg)
