"""Configuration: TOML files loaded into frozen dataclasses and validated key by key.

Every key is declared once, as a dataclass field with its type, its allowed values and a
one-line description (``field(metadata=...)`` through :func:`key`); loading, validation,
error messages and the key reference in ``docs/config.md`` all come from that declaration.
A bad value raises :class:`ConfigError` naming the key, the value and what is allowed;
nothing is started before the whole file has been validated.

Units are in the key names: degrees and pixels at this edge (``_deg``, ``_px``), converted
to radians by the code that uses them.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

from foveate.control.cameras import CameraModel
from foveate.control.errors import FoveateError
from foveate.control.estimators import MotionModel
from foveate.control.kinematics import RigKind
from foveate.daemon.core.behaviour import LostAction
from foveate.daemon.core.controllers import ControllerKind
from foveate.sim_backend.plant import Dynamics

#: Exit status for a configuration error (EX_CONFIG from sysexits.h).
EX_CONFIG = 78


class StopAction(enum.StrEnum):
    """What the daemon does to the head when it is stopped (``service.on_stop``)."""

    HOLD = "hold"  # stopped, torque on: the head holds its pose
    TORQUE_OFF = "torque_off"  # stopped, then torque off


class ChunkCompression(enum.StrEnum):
    """How a recording's MCAP chunks are compressed (``record.compression``)."""

    ZSTD = "zstd"  # smallest files (about half of lz4's), a little more CPU
    LZ4 = "lz4"  # cheapest compression
    NONE = "none"  # no compression: the largest files


class ConfigError(FoveateError, ValueError):
    """A configuration value is missing, unknown or out of range; names the key."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key


def key(
    default: Any,
    doc: str,
    *,
    min: float | None = None,  # noqa: A002 - reads naturally at the declarations
    max: float | None = None,  # noqa: A002
    choices: Sequence[Any] | None = None,
    length: int | None = None,
) -> Any:
    """Declare a config key: default, one-line doc and constraints.

    An enum default makes the key take the enum's values (its choices).
    """
    if isinstance(default, enum.Enum) and choices is None:
        choices = tuple(m.value for m in type(default))
    meta = {"doc": doc, "min": min, "max": max, "choices": choices, "length": length}
    if isinstance(default, list | dict):
        factory: Callable[[], Any] = lambda: type(default)(default)  # noqa: E731
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


# --- sections ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RigConfig:
    kind: RigKind = key(RigKind.PAN_TILT, "rig kinematics")
    simulated: bool = key(
        True, "run against the emulated bus and the simulated camera instead of hardware"
    )
    name: str = key(
        "", "the rig's name, shown in the status snapshot and the dashboard (empty: host name)"
    )


@dataclass(frozen=True)
class BusSection:
    port: str = key(
        "sim",
        "serial port path or pyserial URL (socket://host:port); 'sim' starts the emulator",
    )
    baudrate: int = key(1_000_000, "bus baud rate", min=9600, max=4_500_000)
    protocol: int = key(2, "Dynamixel protocol version", choices=(1, 2))
    return_delay_time_us: int = key(0, "servo Return Delay Time written at setup", min=0, max=508)
    watchdog_ms: int = key(
        100,
        "Bus Watchdog: servos stop by themselves this long after the last packet "
        "(0 disables; Protocol 2.0 only)",
        min=0,
        max=2540,
    )
    latency_ms: float = key(1.0, "USB adapter latency allowance in reply timeouts", min=0, max=50)
    retries: int = key(1, "retries of a failed bus read within one cycle", min=0, max=5)
    pursuit_lead_s: float = key(
        0.02, "pursuit goal lead: goal = position + velocity * lead", min=0.001, max=0.2
    )
    wire_model: bool = key(False, "simulated bus only: model wire time at the baud rate")
    reconnect: bool = key(
        True,
        "when a vanished bus port returns, reconnect and resume on its own "
        "(false: stay in FAULT until the resume command)",
    )
    home_after_reconnect: bool = key(False, "home the head after the bus reconnected")


@dataclass(frozen=True)
class AxisSection:
    name: str = key("pan", "axis name", choices=("pan", "tilt", "rotation"))
    id: int = key(1, "servo id", min=0, max=252)
    model: str = key(
        "XM430-W350",
        "servo model",
        choices=(
            "XM430-W350",
            "XL430-W250",
            "XM540-W270",
            "XL330-M288",
            "MX-28(2.0)",
            "AX-12A",
            "MX-28",
        ),
    )
    min_deg: float = key(-150.0, "joint lower limit", min=-180, max=180)
    max_deg: float = key(150.0, "joint upper limit", min=-180, max=180)
    max_velocity_deg_s: float = key(360.0, "joint velocity limit", min=1, max=3000)
    max_acceleration_deg_s2: float = key(
        5000.0, "joint acceleration for saccades (servo profile)", min=10, max=100000
    )
    zero_offset_deg: float = key(0.0, "joint angle at the servo's centre tick", min=-180, max=180)
    direction: int = key(1, "+1 or -1: joint angle sign relative to servo ticks", choices=(1, -1))
    gear_ratio: float = key(1.0, "servo revolutions per joint revolution", min=0.01, max=100)
    home_deg: float = key(0.0, "home position of the joint", min=-180, max=180)
    velocity_feedforward_gain: int = key(
        -1,
        "Feedforward 1st Gain written at start-up (Protocol 2.0; -1 leaves the servo's own): "
        "the position loop's velocity feedforward, which removes the lag of its P term at "
        "speed. On the emulator 4*885/(0.652*no-load speed in rad/s) cancels it (XM430-W350 "
        "at 12 V: 1127; the simulated configs set 1100, and without it every controller "
        "tracks ~5x worse there); not checked on a real servo, so a hardware config sets it "
        "only once measured on its servos (docs/controllers.md)",
        min=-1,
        max=16383,
    )
    position_i_gain: int = key(
        -1,
        "Position I Gain written at start-up (Protocol 2.0; -1 leaves the servo's): removes "
        "the steady error a P-only loop keeps against the gearbox friction",
        min=-1,
        max=16383,
    )


@dataclass(frozen=True)
class CameraMountSection:
    rpy_deg: list[float] = key(
        [0.0, 0.0, 0.0],
        "camera rotation relative to the tilt link: roll, pitch, yaw about the camera's z, x, "
        "y axes in that order (written by `foveate calibrate head`)",
        length=3,
        min=-45,
        max=45,
    )
    offset_mm: list[float] = key(
        [0.0, 0.0, 0.0],
        "optical centre relative to the axes' intersection, in the tilt link's frame "
        "(x right, y down, z forward)",
        length=3,
        min=-1000,
        max=1000,
    )


@dataclass(frozen=True)
class CameraSection:
    source: str = key(
        "sim",
        "'sim', a device index, /dev/videoN, a video file, a GStreamer pipeline, "
        "a URL, or zmq+tcp://host:port / zmq+ipc://path for a ZMQ frame stream",
    )
    width_px: int = key(640, "frame width", min=16, max=8192)
    height_px: int = key(480, "frame height", min=16, max=8192)
    fps: float = key(60.0, "frame rate", min=1, max=1000)
    focal_px: float = key(
        225.0,
        "focal length when no calibration file is given (the paper's k*f = 225)",
        min=1,
        max=100000,
    )
    calibration: str = key("", "OpenCV calibration file (camera_matrix, distortion_coefficients)")
    distortion: list[float] = key(
        [0.0, 0.0, 0.0, 0.0, 0.0], "k1 k2 p1 p2 k3 when no calibration file is given", length=5
    )
    model: CameraModel = key(CameraModel.PERSPECTIVE, "camera model")
    mirror_p: float = key(0.5, "catadioptric mirror latus-rectum parameter p", min=1e-6, max=100)
    mirror_d: float = key(1.0, "catadioptric mirror foci distance d", min=1e-6, max=100)
    exposure_s: float = key(0.004, "exposure time (simulated camera)", min=0, max=1)
    latency_s: float = key(0.008, "exposure-to-frame latency", min=0, max=1)
    noise_sigma: float = key(2.0, "simulated camera: pixel noise in grey levels", min=0, max=64)
    target: str = key(
        "disc", "simulated camera: what the target looks like", choices=("disc", "marker")
    )
    disc_radius_m: float = key(
        0.05, "simulated camera: radius of the target sphere", min=0.001, max=10
    )
    marker_size_m: float = key(
        0.15, "simulated camera: side of the target marker", min=0.001, max=10
    )
    mount: CameraMountSection = field(default_factory=CameraMountSection)


@dataclass(frozen=True)
class DetectorSection:
    kind: str = key("blob", "detector", choices=("blob", "marker"))
    hsv_low: list[int] = key([0, 120, 80], "blob: lower HSV bound (OpenCV ranges)", length=3)
    hsv_high: list[int] = key([10, 255, 255], "blob: upper HSV bound", length=3)
    min_area_px: float = key(12.0, "blob: minimum area", min=1, max=1e7)
    max_area_px: float = key(200000.0, "blob: maximum area", min=1, max=1e8)
    min_circularity: float = key(0.5, "blob: minimum circularity (1 = disc)", min=0, max=1)
    dictionary: str = key("DICT_4X4_50", "marker: ArUco/AprilTag dictionary")
    marker_id: int = key(0, "marker: id of the target marker", min=0, max=100000)
    target_size_m: float = key(
        0.0,
        "the target's true size (disc diameter or marker side) for its range; 0 = unknown",
        min=0,
        max=100,
    )
    process: bool = key(
        True,
        "on the real clock, detect in a process of its own (frames in shared memory), so "
        "that detection never holds the interpreter the loop thread needs",
    )
    sched_slice_us: float = key(
        0.0,
        "the detection process's scheduler slice (as loop.sched_slice_us): a short one has "
        "a frame detected as soon as it is handed over, also on a busy host (0 = the "
        "kernel's default)",
        min=0,
        max=100000,
    )


@dataclass(frozen=True)
class LoopSection:
    rate_hz: float = key(200.0, "servo loop rate", min=10, max=2000)
    sched_fifo_priority: int = key(
        0, "SCHED_FIFO priority for the loop thread (0 = normal scheduling)", min=0, max=99
    )
    sched_slice_us: float = key(
        100.0,
        "the loop thread's scheduler slice (Linux 6.12+, EEVDF; no privilege needed): woken at "
        "its deadline, a thread with a shorter slice than the one running takes the CPU at "
        "once instead of after the other's slice (0 = the kernel's default, 0.75-3 ms)",
        min=0,
        max=100000,
    )
    gil_switch_interval_us: float = key(
        500.0,
        "while the daemon runs, the interpreter's switch interval (sys.setswitchinterval): "
        "the longest a thread running Python keeps the loop thread waiting at its deadline "
        "(CPython's own default: 5000)",
        min=50,
        max=100000,
    )
    wake_on_detection: bool = key(
        True,
        "a detection that lands between two ticks brings the next tick forward, so that its "
        "command goes out at once instead of at the next deadline (the rate stays the same; "
        "real clock only)",
    )
    stale_frame_periods: float = key(
        3.0, "a detection older than this many frame periods never drives motion", min=1, max=30
    )
    command_lead_s: float = key(
        0.002,
        "estimates are predicted this far ahead, to when the command takes effect",
        min=0,
        max=0.2,
    )
    stiction_max_deg: float = key(
        0.0,
        "pursuit on an axis held by static friction short of its last goal: the new goal is "
        "aimed this far past the correction's (0 = off; the emulated "
        "XM430-W350: 0.516, six ticks; see docs/controllers.md, 'Breaking the static "
        "friction in pursuit')",
        min=0,
        max=2,
    )


@dataclass(frozen=True)
class TrackingSection:
    controller: ControllerKind = key(ControllerKind.EXACT, "control law")
    desired_px: list[float] = key(
        [], "desired image point (u, v); empty = the principal point", length=None
    )
    saccade_threshold_deg: float = key(
        4.0, "angular error that triggers a saccade", min=0.1, max=90
    )
    saccade_hysteresis_deg: float = key(
        1.5, "pursuit continues until the error exceeds threshold + hysteresis", min=0, max=30
    )
    saccade_inhibit_s: float = key(
        0.12, "no new saccade for this long after one starts", min=0, max=5
    )
    saccade_settle_s: float = key(
        0.5,
        "a saccade ends when the head is at its goal, or after this (longer than the servo's "
        "largest move: 60 deg on an XM430-W350, 4.8 rad/s no-load at 12 V, takes ~0.3 s)",
        min=0.01,
        max=5,
    )
    pursuit_position_gain: float = key(48.0, "pursuit position correction, 1/s", min=0, max=200)
    decoupled_position_gain: float = key(
        32.0, "the same for the decoupled controller (tuned on its own)", min=0, max=200
    )
    deadband_px: float = key(0.3, "errors below this are not corrected", min=0, max=50)
    lost_after_s: float = key(0.15, "no detection for this long: LOST", min=0.01, max=10)
    coast_s: float = key(0.3, "LOST: keep following the estimate for this long", min=0, max=10)
    lost_action: LostAction = key(LostAction.HOME, "LOST after the timeout")
    lost_timeout_s: float = key(2.0, "LOST: hold this long before lost_action", min=0, max=600)
    pid_kp: float = key(
        64.0, "pixel-pid: proportional gain, (rad/s) per normalized unit", min=0, max=1000
    )
    pid_ki: float = key(4.8, "pixel-pid: integral gain, per second", min=0, max=1000)
    pid_kd: float = key(0.333, "pixel-pid: derivative gain, seconds", min=0, max=1000)
    target_distance_m: float = key(
        0.0,
        "the target's fixed distance from the axes' intersection, for the parallax of an "
        "offset camera; 0 = unknown (then detector.target_size_m, if set)",
        min=0,
        max=1e6,
    )


@dataclass(frozen=True)
class EstimatorSection:
    model: MotionModel = key(
        MotionModel.CONSTANT_VELOCITY,
        "the target's motion model: constant velocity, constant acceleration, or both "
        "interacting (imm); tuned in docs/controllers.md",
    )
    accel_psd: float = key(
        20.0,
        "Kalman acceleration noise density (constant_velocity, imm), rad^2/s^3",
        min=1e-6,
        max=1e6,
    )
    jerk_psd: float = key(
        100.0,
        "Kalman jerk noise density (constant_acceleration, imm), rad^2/s^5",
        min=1e-6,
        max=1e9,
    )
    meas_sigma_px: float = key(0.5, "detection noise, pixels", min=1e-3, max=100)
    accel_smoothing_s: float = key(
        0.15,
        "constant_velocity: predictions also apply the estimated rate's change, smoothed "
        "over this time (0 = plain constant-velocity predictions)",
        min=0,
        max=10,
    )
    pose_filter_gain: float = key(
        1.0,
        "weight of each encoder position reading in the head pose at exposure time, the "
        "rest from integrating the servos' Present Velocity (sub-tick pose); 1 = the "
        "readings as they are. Simulated rigs: 0.05 (docs/controllers.md)",
        min=0.001,
        max=1,
    )


@dataclass(frozen=True)
class StatusSection:
    endpoint: str = key("tcp://127.0.0.1:7710", "ZMQ PUB endpoint of the status stream")
    rate_hz: float = key(20.0, "status messages per second", min=0.1, max=1000)
    snapshot_s: float = key(1.0, "full snapshot period for late joiners", min=0.1, max=60)
    hwm: int = key(100, "send high-water mark (messages beyond it are dropped)", min=1, max=100000)
    send_thread: bool = key(
        True, "serialize and send from a publisher thread; the loop thread only queues"
    )
    send_nice: int = key(
        10,
        "nice value of the publisher thread and the ZMQ I/O threads (0: as the loop)",
        min=0,
        max=19,
    )


@dataclass(frozen=True)
class CommandsSection:
    endpoint: str = key("tcp://127.0.0.1:7711", "ZMQ ROUTER endpoint of the command channel")
    max_request_bytes: int = key(
        65536, "larger requests are refused with an error reply", min=64, max=16_777_216
    )
    reply_timeout_s: float = key(
        0.5,
        "a command not executed within this time is answered with an error",
        min=0.01,
        max=30,
    )


@dataclass(frozen=True)
class PreviewSection:
    endpoint: str = key(
        "tcp://127.0.0.1:7712",
        "ZMQ XPUB endpoint of the preview stream (JPEG frames, encoded only while subscribed)",
    )
    fps: float = key(15.0, "preview frames per second at most", min=0.5, max=120)
    jpeg_quality: int = key(70, "JPEG quality of the preview frames", min=10, max=100)
    max_width_px: int = key(640, "preview frames wider than this are scaled down", min=64, max=8192)


@dataclass(frozen=True)
class SecuritySection:
    curve_secret_key_file: str = key(
        "",
        "CURVE server secret key file (made by `foveate keys`); needed for any "
        "non-loopback endpoint",
    )
    curve_allowed_clients_dir: str = key(
        "", "directory of allowed clients' public key files (*.key), checked through ZAP"
    )


@dataclass(frozen=True)
class ServiceSection:
    on_stop: StopAction = key(StopAction.HOLD, "what SIGTERM does to the head before exiting")
    notify: bool = key(True, "speak the systemd notify protocol when NOTIFY_SOCKET is set")


@dataclass(frozen=True)
class SimMountSection:
    pan_zero_deg: float = key(
        0.0,
        "the pan servo's true zero offset (convention of axes.zero_offset_deg)",
        min=-30,
        max=30,
    )
    tilt_zero_deg: float = key(0.0, "the tilt servo's true zero offset", min=-30, max=30)
    camera_rpy_deg: list[float] = key(
        [0.0, 0.0, 0.0],
        "the camera's true rotation on the tilt link (as camera.mount.rpy_deg)",
        length=3,
        min=-30,
        max=30,
    )
    camera_offset_mm: list[float] = key(
        [0.0, 0.0, 0.0],
        "the optical centre's true offset from the axes' intersection (link frame)",
        length=3,
        min=-500,
        max=500,
    )
    pan_direction: int = key(
        0,
        "the pan servo's true direction (+1 or -1, as axes.direction; 0: the configured one); "
        "the opposite of axes.direction is an axis mounted reversed",
        choices=(0, 1, -1),
    )
    tilt_direction: int = key(
        0, "the tilt servo's true direction (as sim.mount.pan_direction)", choices=(0, 1, -1)
    )


@dataclass(frozen=True)
class SimPayloadSection:
    """What the simulated head carries (a small USB camera on a bracket by default)."""

    camera_mass_kg: float = key(
        0.08, "mass the tilt axis carries: camera and bracket", min=0.0, max=5.0
    )
    camera_com_mm: list[float] = key(
        [20.0, 0.0, 25.0],
        "centre of mass of camera + bracket from the tilt axis at tilt 0: x along the optical "
        "axis, y along the tilt axis, z up; gravity acts on tilt when (x, z) is off the axis",
        min=-500.0,
        max=500.0,
        length=3,
    )
    pan_inertia_kgm2: float = key(
        2.0e-4,
        "inertia of everything the pan axis carries (tilt servo, brackets, camera) about it",
        min=0.0,
        max=1.0,
    )


@dataclass(frozen=True)
class SimLensSection:
    focal_px: float = key(0.0, "the true focal length; 0 = camera.focal_px", min=0, max=100000)
    cx_px: float = key(0.0, "the true principal point x; 0 = the image centre", min=0, max=8192)
    cy_px: float = key(0.0, "the true principal point y; 0 = the image centre", min=0, max=8192)
    k1: float = key(0.0, "true radial distortion k1 (all four 0: camera.distortion)", min=-2, max=2)
    k2: float = key(0.0, "true radial distortion k2", min=-2, max=2)
    p1: float = key(0.0, "true tangential distortion p1", min=-0.1, max=0.1)
    p2: float = key(0.0, "true tangential distortion p2", min=-0.1, max=0.1)


@dataclass(frozen=True)
class BoardSection:
    squares_x: int = key(7, "ChArUco board: squares across", min=3, max=40)
    squares_y: int = key(5, "ChArUco board: squares down", min=3, max=40)
    square_mm: float = key(40.0, "side of a chessboard square", min=1, max=1000)
    marker_mm: float = key(30.0, "side of an ArUco marker (less than square_mm)", min=0.5, max=1000)
    dictionary: str = key("DICT_4X4_50", "ArUco dictionary of the board's markers")


@dataclass(frozen=True)
class CalibrationSection:
    board: BoardSection = field(default_factory=BoardSection)


@dataclass(frozen=True)
class SimSection:
    trajectory: str = key("figure_eight", "simulated target trajectory (sim_backend.world kinds)")
    trajectory_params: dict[str, Any] = key({}, "parameters of the trajectory")
    seed: int = key(1, "random seed of the simulation", min=0, max=2**63 - 1)
    realtime: bool = key(True, "run on the real clock (False: simulated time, as fast as possible)")
    mount: SimMountSection = field(default_factory=SimMountSection)
    lens: SimLensSection = field(default_factory=SimLensSection)
    dynamics: Dynamics = key(
        Dynamics.PHYSICAL,
        "emulated servos: physical (firmware loop, motor, friction, payload) or ideal "
        "(the shaft follows the profile exactly)",
    )
    payload: SimPayloadSection = field(default_factory=SimPayloadSection)
    bus_slice_us: float = key(
        100.0,
        "the emulated bus thread's scheduler slice (as loop.sched_slice_us), so that it "
        "answers a request as soon as it is in, as a servo does, also on a busy host "
        "(0 = the kernel's default)",
        min=0,
        max=100000,
    )


@dataclass(frozen=True)
class RecordSection:
    enabled: bool = key(False, "record from start-up (MCAP; see docs/recording.md)")
    dir: str = key(
        "",
        "directory of the recordings; empty = the service's state directory "
        "($STATE_DIRECTORY, else ~/.local/state/foveate)",
    )
    name: str = key(
        "foveate-%Y%m%d-%H%M%S.mcap",
        "file name pattern (strftime codes); relative to dir",
    )
    frames: bool = key(True, "record camera frames as JPEG (foxglove.CompressedImage)")
    frame_fps: float = key(15.0, "recorded frames per second at most", min=0.1, max=240)
    jpeg_quality: int = key(80, "JPEG quality of recorded frames", min=10, max=100)
    frame_max_width_px: int = key(
        0,
        "recorded frames wider than this are shrunk to it (aspect kept; 0 = full size)",
        min=0,
        max=16384,
    )
    compression: ChunkCompression = key(ChunkCompression.ZSTD, "compression of the MCAP chunks")
    rotate_mb: float = key(512.0, "start a new file after this many MB (0 = never)", min=0, max=1e6)
    rotate_s: float = key(
        600.0, "start a new file after this many seconds (0 = never)", min=0, max=86400 * 7
    )
    min_free_mb: float = key(
        200.0, "recording stops with an event when the disk has less free space", min=0, max=1e7
    )
    queue_size: int = key(
        4096,
        "messages waiting for the writer thread; beyond it they are dropped",
        min=16,
        max=1_000_000,
    )
    encoder_nice: int = key(
        10,
        "nice value of the thread that encodes the recorded frames as JPEG (0: as the loop)",
        min=0,
        max=19,
    )


@dataclass(frozen=True)
class Config:
    """The whole daemon configuration."""

    rig: RigConfig = field(default_factory=RigConfig)
    bus: BusSection = field(default_factory=BusSection)
    axes: tuple[AxisSection, ...] = field(
        default_factory=lambda: (
            AxisSection(name="pan", id=1),
            AxisSection(name="tilt", id=2, min_deg=-75.0, max_deg=75.0),
        )
    )
    camera: CameraSection = field(default_factory=CameraSection)
    detector: DetectorSection = field(default_factory=DetectorSection)
    loop: LoopSection = field(default_factory=LoopSection)
    tracking: TrackingSection = field(default_factory=TrackingSection)
    estimator: EstimatorSection = field(default_factory=EstimatorSection)
    status: StatusSection = field(default_factory=StatusSection)
    commands: CommandsSection = field(default_factory=CommandsSection)
    preview: PreviewSection = field(default_factory=PreviewSection)
    security: SecuritySection = field(default_factory=SecuritySection)
    service: ServiceSection = field(default_factory=ServiceSection)
    sim: SimSection = field(default_factory=SimSection)
    record: RecordSection = field(default_factory=RecordSection)
    calibration: CalibrationSection = field(default_factory=CalibrationSection)


SECTIONS: dict[str, type] = {
    "rig": RigConfig,
    "bus": BusSection,
    "camera": CameraSection,
    "detector": DetectorSection,
    "loop": LoopSection,
    "tracking": TrackingSection,
    "estimator": EstimatorSection,
    "status": StatusSection,
    "commands": CommandsSection,
    "preview": PreviewSection,
    "security": SecuritySection,
    "service": ServiceSection,
    "sim": SimSection,
    "record": RecordSection,
    "calibration": CalibrationSection,
}

T = TypeVar("T")


# --- validation ---------------------------------------------------------------------------


_TYPE_NAMES = {int: "integer", float: "number", str: "string", bool: "boolean"}


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def _allowed(meta: Mapping[str, Any], typ: Any) -> str:
    if meta.get("choices") is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta.get("min"), meta.get("max")
    origin = get_origin(typ)
    if origin is list:
        (item,) = get_args(typ)
        n = meta.get("length")
        inner = _TYPE_NAMES.get(item, "value")
        return f"a list of {n} {inner}s" if n else f"a list of {inner}s"
    if origin is dict:
        return "a table"
    name = _TYPE_NAMES.get(typ, getattr(typ, "__name__", str(typ)))
    if lo is not None and hi is not None:
        return f"{_article(name)} {name} from {lo} to {hi}"
    return f"{_article(name)} {name}"


def _is_enum(typ: Any) -> bool:
    return isinstance(typ, type) and issubclass(typ, enum.Enum)


def _check_scalar(path: str, value: Any, typ: Any, meta: Mapping[str, Any]) -> Any:
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"{value!r} is not allowed; expected true or false")
        return value
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"{value!r} is not allowed; expected {_allowed(meta, int)}")
    elif typ is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(path, f"{value!r} is not allowed; expected {_allowed(meta, float)}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(path, f"{value!r} is not allowed; expected a finite number")
    elif (typ is str or _is_enum(typ)) and not isinstance(value, str):
        raise ConfigError(path, f"{value!r} is not allowed; expected {_allowed(meta, str)}")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(path, f"{value!r} is not allowed; expected {_allowed(meta, typ)}")
    if _is_enum(typ):
        return typ(value)
    lo, hi = meta.get("min"), meta.get("max")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(path, f"{value!r} is out of range; expected {_allowed(meta, typ)}")
    return value


def _check_value(path: str, value: Any, typ: Any, meta: Mapping[str, Any]) -> Any:
    if meta.get("nested"):
        return _build(typ, value, path)
    origin = get_origin(typ)
    if origin is list:
        (item,) = get_args(typ)
        if not isinstance(value, list):
            raise ConfigError(path, f"{value!r} is not allowed; expected {_allowed(meta, typ)}")
        n = meta.get("length")
        if n is not None and len(value) != n:
            raise ConfigError(path, f"{value!r} has {len(value)} entries; expected {n}")
        sub = {k: v for k, v in meta.items() if k != "choices"}
        return [_check_scalar(f"{path}[{i}]", v, item, sub) for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(path, f"{value!r} is not allowed; expected a table")
        return dict(value)
    return _check_scalar(path, value, typ, meta)


def _build(cls: type[T], data: Any, path: str) -> T:
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected a table, got {data!r}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"{path}.{unknown[0]}",
            f"unknown key; allowed keys of [{path}]: {', '.join(sorted(fields))}",
        )
    values = {}
    for name, value in data.items():
        if dataclasses.is_dataclass(hints[name]):
            values[name] = _build(hints[name], value, f"{path}.{name}")
            continue
        values[name] = _check_value(f"{path}.{name}", value, hints[name], fields[name].metadata)
    return cls(**values)


def from_dict(data: Mapping[str, Any]) -> Config:
    """Validate a parsed TOML document into a :class:`Config` (raises :class:`ConfigError`)."""
    allowed = set(SECTIONS) | {"axes"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(unknown[0], f"unknown section; allowed: {', '.join(sorted(allowed))}")
    sections: dict[str, Any] = {}
    for name, cls in SECTIONS.items():
        if name in data:
            sections[name] = _build(cls, data[name], name)
    if "axes" in data:
        raw = data["axes"]
        if not isinstance(raw, list) or not raw:
            raise ConfigError("axes", "expected a non-empty array of [[axes]] tables")
        sections["axes"] = tuple(_build(AxisSection, a, f"axes[{i}]") for i, a in enumerate(raw))
    cfg = Config(**sections)
    _cross_check(cfg)
    return cfg


def _cross_check(cfg: Config) -> None:
    """Constraints between keys."""
    want = {"pan_tilt": ("pan", "tilt"), "omni": ("rotation",)}[cfg.rig.kind]
    names = tuple(a.name for a in cfg.axes)
    if names != want:
        raise ConfigError(
            "axes",
            f"a {cfg.rig.kind} rig needs axes named {list(want)} in that order, got {list(names)}",
        )
    ids = [a.id for a in cfg.axes]
    if len(set(ids)) != len(ids):
        raise ConfigError("axes", f"servo ids must be unique, got {ids}")
    for i, a in enumerate(cfg.axes):
        if not a.min_deg < a.max_deg:
            raise ConfigError(
                f"axes[{i}].min_deg", f"{a.min_deg} must be below max_deg ({a.max_deg})"
            )
        if not a.min_deg <= a.home_deg <= a.max_deg:
            raise ConfigError(f"axes[{i}].home_deg", f"{a.home_deg} is outside [min_deg, max_deg]")
        p1 = a.model in ("AX-12A", "MX-28")
        if (cfg.bus.protocol == 1) != p1:
            raise ConfigError(
                f"axes[{i}].model",
                f"{a.model!r} does not speak bus.protocol = {cfg.bus.protocol}",
            )
    families = {a.model in ("AX-12A",) for a in cfg.axes}, {a.model == "MX-28" for a in cfg.axes}
    if cfg.bus.protocol == 1 and any(len(f) > 1 for f in families):
        raise ConfigError("axes", "one head cannot mix AX-12A and MX-28 servos")
    if cfg.tracking.desired_px and len(cfg.tracking.desired_px) != 2:
        raise ConfigError("tracking.desired_px", "expected [] or [u, v]")
    cam = cfg.camera
    if cfg.rig.simulated and cam.source == "sim":
        if cam.exposure_s > 1.0 / cam.fps:
            raise ConfigError(
                "camera.exposure_s", f"{cam.exposure_s} exceeds the frame period 1/fps"
            )
        if cam.latency_s < cam.exposure_s:
            raise ConfigError(
                "camera.latency_s",
                f"{cam.latency_s} is shorter than the exposure ({cam.exposure_s}); latency "
                "runs from the start of exposure",
            )
    b = cfg.calibration.board
    if not b.marker_mm < b.square_mm:
        raise ConfigError(
            "calibration.board.marker_mm",
            f"{b.marker_mm} must be below square_mm ({b.square_mm})",
        )
    if cfg.rig.kind is RigKind.OMNI and cfg.camera.model is CameraModel.PERSPECTIVE:
        raise ConfigError("camera.model", "the omni rig needs a catadioptric camera model")
    if cfg.tracking.controller is ControllerKind.ORACLE and not cfg.rig.simulated:
        raise ConfigError(
            "tracking.controller", "'oracle' needs the true target: simulated rigs only"
        )


def load(path: str | Path) -> Config:
    """Read and validate a TOML config file (raises :class:`ConfigError`)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(p), f"cannot read the config file: {exc.strerror}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(p), f"not valid TOML: {exc}") from exc
    return from_dict(data)


def default_text() -> str:
    """The embedded default configuration (the simulated pan-tilt rig)."""
    return resources.files("foveate.daemon.config").joinpath("default.toml").read_text("utf-8")


def load_default() -> Config:
    """The embedded default configuration, validated."""
    return from_dict(tomllib.loads(default_text()))


def reference() -> list[tuple[str, str, Any, str]]:
    """Every key as ``(key, allowed, default, doc)``, for the documentation."""
    rows: list[tuple[str, str, Any, str]] = []
    todo: list[tuple[str, Any]] = [*SECTIONS.items(), ("axes[]", AxisSection)]
    while todo:
        section, cls = todo.pop(0)
        hints = get_type_hints(cls)
        nested = []
        for f in dataclasses.fields(cls):
            if dataclasses.is_dataclass(hints[f.name]):
                nested.append((f"{section}.{f.name}", hints[f.name]))
                continue
            if f.default is not dataclasses.MISSING:
                default: Any = f.default.value if isinstance(f.default, enum.Enum) else f.default
            else:
                default = f.default_factory()  # type: ignore[operator]
            rows.append(
                (
                    f"{section}.{f.name}",
                    _allowed(f.metadata, hints[f.name]),
                    default,
                    f.metadata["doc"],
                )
            )
        todo[0:0] = nested
    return rows


def reference_markdown() -> str:
    """``docs/config.md``: every key with what is allowed, its default and its meaning."""
    lines = [
        "# Configuration reference",
        "",
        "foveate reads one TOML file (`foveate run --config FILE`; without it the embedded",
        "default, `config/default.toml`, the simulated pan-tilt rig). Every key is optional",
        "and takes the default below; `[[axes]]` is an array of tables, one per joint",
        "(`pan`, `tilt` for the pan-tilt rig, `rotation` for the omni rig). A bad value",
        "stops the daemon before anything starts, with exit status 78 and a message naming",
        "the key, the value and what is allowed; `foveate check-config FILE` runs the same",
        "validation alone. Shipped examples: `config/*.toml`.",
        "",
        "This file is generated from the declarations in `daemon/config/schema.py`",
        "(`python -m foveate.daemon.config > docs/config.md`).",
        "",
    ]
    section = None
    for key_name, allowed, default, doc in reference():
        sec = key_name.rsplit(".", 1)[0]
        if sec != section:
            section = sec
            title = "[[axes]]" if sec == "axes[]" else f"[{sec}]"
            lines += [
                "",
                f"## `{title}`",
                "",
                "| key | allowed | default | meaning |",
                "|---|---|---|---|",
            ]
        shown = (
            "`"
            + (repr(default) if isinstance(default, str) else str(default)).replace("|", "\\|")
            + "`"
        )
        name = key_name.rsplit(".", 1)[1]
        lines.append(f"| `{name}` | {allowed} | {shown} | {doc} |")
    return "\n".join(lines) + "\n"
