"""Building a rig from its configuration: the composition root.

:func:`build` turns a validated :class:`~foveate.daemon.config.Config` into running parts:
the clock, the head (a Dynamixel head over ``dynamixel-sdk``), the camera and detector, the
estimator, controller, behaviour and loop. For a simulated rig it also starts the mock
plant — the emulated Dynamixel bus on a real pseudo-terminal, which the head opens like a
USB adapter — and the simulated camera, which renders frames from the emulated servos'
true pose.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from foveate.control.cameras import CameraModel, Catadioptric, Perspective
from foveate.control.estimators import Estimator, make_estimator, process_psd
from foveate.control.kinematics import Kinematics, OmniKinematics, PanTiltKinematics, RigKind
from foveate.control.mount import CameraMount, MountError, RangeSource, SizeRange
from foveate.control.pose_filter import FilteredPoseHistory, QuantizedPoseFilter
from foveate.control.pose_history import PoseHistory
from foveate.control.types import FloatArray
from foveate.daemon.config.schema import Config, ConfigError
from foveate.daemon.core.behaviour import Behaviour, BehaviourConfig, Event
from foveate.daemon.core.controllers import Controller, Truth, make_controller
from foveate.daemon.core.detection_process import ProcessDetector
from foveate.daemon.core.loop import LoopSettings, TrackingLoop
from foveate.daemon.core.perception import Perception
from foveate.daemon.core.stiction import StictionSettings
from foveate.drivers.detectors import make_detector
from foveate.drivers.dynamixel_head import AxisConfig, BusConfig, DynamixelHead
from foveate.drivers.interfaces import Clock, Detector, FrameSource

if TYPE_CHECKING:
    from foveate.sim_backend.payload import Payload
    from foveate.sim_backend.sim_camera import SimCamera

log = logging.getLogger(__name__)

Camera = Perspective | Catadioptric


def camera_model(cfg: Config) -> Camera:
    """The camera model of the config (calibration file, or focal length + distortion)."""
    c = cfg.camera
    if c.calibration:
        from foveate.drivers.calibration import load_calibration

        try:
            loaded = load_calibration(c.calibration)
        except ValueError as exc:
            hint = ""
            if not Path(c.calibration).exists():
                hint = (
                    "; make it with `foveate calibrate camera --config CONFIG --out "
                    f"{c.calibration}` (README: Bringing up a new rig)"
                )
            raise ConfigError("camera.calibration", f"{exc}{hint}") from exc
        if loaded.image_size is not None and tuple(loaded.image_size) != (c.width_px, c.height_px):
            w, h = loaded.image_size
            raise ConfigError(
                "camera.calibration",
                f"{c.calibration}: calibrated for {w}x{h} px images, but the camera is "
                f"{c.width_px}x{c.height_px} (camera.width_px, camera.height_px); "
                "recalibrate at this resolution",
            )
        return loaded.camera
    K = np.array(
        [
            [c.focal_px, 0.0, (c.width_px - 1) / 2.0],
            [0.0, c.focal_px, (c.height_px - 1) / 2.0],
            [0.0, 0.0, 1.0],
        ]
    )
    if c.model is CameraModel.PERSPECTIVE:
        return Perspective(K, c.distortion)
    if c.model is CameraModel.PARABOLIC:
        return Catadioptric.parabolic(c.mirror_p, K)
    if c.model is CameraModel.HYPERBOLIC:
        return Catadioptric.hyperbolic(c.mirror_d, c.mirror_p, K)
    return Catadioptric.elliptical(c.mirror_d, c.mirror_p, K)


def axis_configs(cfg: Config) -> list[AxisConfig]:
    return [
        AxisConfig(
            name=a.name,
            id=a.id,
            model=a.model,
            min_rad=math.radians(a.min_deg),
            max_rad=math.radians(a.max_deg),
            max_velocity_rad_s=math.radians(a.max_velocity_deg_s),
            max_acceleration_rad_s2=math.radians(a.max_acceleration_deg_s2),
            zero_offset_rad=math.radians(a.zero_offset_deg),
            direction=a.direction,
            gear_ratio=a.gear_ratio,
            velocity_feedforward_gain=(
                a.velocity_feedforward_gain if a.velocity_feedforward_gain >= 0 else None
            ),
            position_i_gain=a.position_i_gain if a.position_i_gain >= 0 else None,
        )
        for a in cfg.axes
    ]


def detector_params(cfg: Config) -> tuple[str, dict[str, Any]]:
    """The detector's kind and constructor parameters (for ``make_detector``)."""
    d = cfg.detector
    if d.kind == "blob":
        return "blob", {
            "hsv_low": d.hsv_low,
            "hsv_high": d.hsv_high,
            "min_area_px": d.min_area_px,
            "max_area_px": d.max_area_px,
            "min_circularity": d.min_circularity,
        }
    return "marker", {"dictionary": d.dictionary, "marker_id": d.marker_id}


def detector(cfg: Config, cam: Camera) -> Detector:
    kind, params = detector_params(cfg)
    try:
        return make_detector(kind, cam, **params)
    except ValueError as exc:
        raise ConfigError(f"detector.{getattr(exc, 'name', 'kind')}", str(exc)) from exc


def perception_detector(cfg: Config, cam: Camera, det: Detector, clock: Clock) -> Detector:
    """What perception runs: ``det`` itself on a simulated clock (in the loop thread, for
    determinism) or with ``detector.process = false``; else the same detector built in a
    process of its own (``det`` validated its parameters, and stands in if no process can
    start)."""
    if clock.simulated or not cfg.detector.process:
        return det
    kind, params = detector_params(cfg)
    return ProcessDetector(
        functools.partial(make_detector, kind, cam, **params),
        fallback=det,
        slice_us=cfg.detector.sched_slice_us,
    )


@dataclass
class SimParts:
    """The mock plant of a simulated rig."""

    bus: Any
    pty: Any
    camera: Any
    trajectory: Any
    true_pose: Any


@dataclass
class Rig:
    """A composed rig; :meth:`close` releases everything (head stopped first)."""

    config: Config
    clock: Clock
    head: DynamixelHead
    camera: Camera
    source: FrameSource
    perception: Perception
    kinematics: Kinematics
    controller: Controller
    behaviour: Behaviour
    loop: TrackingLoop
    desired_px: FloatArray
    sim: SimParts | None = None
    events: list[Event] = field(default_factory=list)

    truth: Truth | None = None

    def make_controller(self, name: str, cfg: Config | None = None) -> Controller:
        """A controller of kind ``name`` with the gains of ``cfg`` (default: the current)."""
        cfg = cfg or self.config
        return controller_for(name, cfg, self.kinematics, derive(cfg, self.camera), self.truth)

    def apply(self, cfg: Config) -> None:
        """Apply the live keys of ``cfg`` (tracking, estimator) to the running parts.

        The values derived from them come from :func:`derive`, as at start-up.
        """
        controller, d = apply_live(
            cfg, self.camera, self.loop, self.behaviour, self.truth, previous=self.config
        )
        self.config = cfg
        self.controller = controller
        self.desired_px = d.desired_px

    def close(self, torque_off: bool = False) -> None:
        try:
            self.head.close(torque_off=torque_off)
        finally:
            try:
                self.perception.close()
            finally:
                if self.sim is not None:
                    self.sim.pty.close()


def estimator_for(cfg: Config, meas_sigma_rad: float) -> Estimator:
    """The target filter of ``cfg.estimator``, with measurement noise ``meas_sigma_rad``."""
    e = cfg.estimator
    return make_estimator(
        e.model,
        accel_psd=e.accel_psd,
        jerk_psd=e.jerk_psd,
        meas_sigma_rad=meas_sigma_rad,
        accel_smoothing_s=e.accel_smoothing_s,
    )


def apply_live(
    cfg: Config,
    cam: Camera,
    loop: TrackingLoop,
    behaviour: Behaviour,
    truth: Truth | None,
    *,
    previous: Config | None = None,
) -> tuple[Controller, Derived]:
    """The live keys of ``cfg`` (tracking, estimator) applied to a running loop: a reload
    (:meth:`Rig.apply`) and its replay alike. Returns the new controller and the values
    derived from ``cfg``. The filter is rebuilt (its state started afresh) when the motion
    model or its jerk density differs from ``previous`` (or ``previous`` is unknown);
    otherwise only its noise densities change."""
    d = derive(cfg, cam)
    controller = controller_for(cfg.tracking.controller, cfg, loop.kin, d, truth)
    loop.controller = controller
    behaviour.cfg = behaviour_config(cfg, controller.saccades)
    loop.x_d = d.x_d
    e = cfg.estimator
    if previous is None or (e.model, e.jerk_psd, e.accel_smoothing_s) != (
        previous.estimator.model,
        previous.estimator.jerk_psd,
        previous.estimator.accel_smoothing_s,
    ):  # a new filter, started afresh
        loop.kf = estimator_for(cfg, d.meas_sigma_rad)
    loop.kf.q = process_psd(e.model, accel_psd=e.accel_psd, jerk_psd=e.jerk_psd)
    loop.kf.r = d.meas_sigma_rad
    set_pose_filter(loop, e.pose_filter_gain)
    if d.range_source is RangeSource.CONFIG:
        loop.kin.range_m = d.range_m
    loop.s = dataclasses.replace(loop.s, meas_sigma_rad=d.meas_sigma_rad)
    return controller, d


def set_pose_filter(loop: TrackingLoop, gain: float) -> None:
    """The loop's pose history fuses the encoder readings with the servos' velocities at
    ``gain`` (``estimator.pose_filter_gain``; 1: the readings as they are). A new gain
    keeps the history's samples; switching the filter on or off starts a new history."""
    hist = loop.history
    if isinstance(hist, FilteredPoseHistory):
        if gain >= 1.0:
            loop.history = PoseHistory()
        else:
            hist.pose_filter.gain = float(gain)
    elif gain < 1.0:
        loop.history = FilteredPoseHistory(QuantizedPoseFilter(gain))


def sim_lens(cfg: Config, cam: Camera) -> Camera:
    """The simulated camera's true lens: ``[sim.lens]`` over the camera section's nominal
    values (the daemon knows it only through calibration). A catadioptric camera, or a
    config that sets none of ``[sim.lens]``, is rendered with the camera section's model
    (as the daemon sees it without a calibration file)."""
    lens, c = cfg.sim.lens, cfg.camera
    if c.model is not CameraModel.PERSPECTIVE:
        return cam
    nominal = camera_model(dataclasses.replace(cfg, camera=dataclasses.replace(c, calibration="")))
    if lens == type(lens)():
        return nominal
    f = lens.focal_px or c.focal_px
    K = np.array(
        [
            [f, 0.0, lens.cx_px or (c.width_px - 1) / 2.0],
            [0.0, f, lens.cy_px or (c.height_px - 1) / 2.0],
            [0.0, 0.0, 1.0],
        ]
    )
    coeffs = [lens.k1, lens.k2, lens.p1, lens.p2]
    dist = [*coeffs, 0.0] if any(coeffs) else list(c.distortion)
    return Perspective(K, dist)


def true_direction(cfg: Config, axis: AxisConfig) -> int:
    """The simulated axis's true direction: ``[sim.mount]``'s, or the configured one."""
    d = {"pan": cfg.sim.mount.pan_direction, "tilt": cfg.sim.mount.tilt_direction}
    return d.get(axis.name, 0) or axis.direction


def axis_payload(cfg: Config, axis: AxisConfig) -> Payload:
    """What one simulated axis carries, from ``[sim.payload]``.

    Tilt carries the camera: a point mass at ``camera_com_mm`` from its axis (servo angle 0
    = camera level; ``direction = -1`` mirrors the lever along the optical axis), its arm
    the distance of the centre of mass from the axis in the vertical plane. Pan (and the
    omni rig's rotation) carries ``pan_inertia_kgm2`` about a vertical axis: no gravity.
    """
    from foveate.sim_backend.payload import Payload

    p = cfg.sim.payload
    if axis.name != "tilt":
        return Payload(inertia_kgm2=p.pan_inertia_kgm2)
    x_m, _, z_m = (c / 1000.0 for c in p.camera_com_mm)
    x_m *= true_direction(cfg, axis)
    arm_m = math.hypot(x_m, z_m)
    if arm_m == 0.0:
        return Payload(inertia_kgm2=0.0)
    return Payload(mass_kg=p.camera_mass_kg, arm_m=arm_m, phase_rad=math.atan2(x_m, -z_m))


def sim_plant(
    cfg: Config, clock: Clock, cam: Camera, axes: list[AxisConfig], link: str | None = None
) -> SimParts:
    """The mock plant of a simulated config: emulated bus on a pty, and the camera."""
    from foveate.sim_backend.bus import Bus, WireTiming
    from foveate.sim_backend.sim_camera import SimCamera, SimCameraConfig, TruePose
    from foveate.sim_backend.transport import PtyBus
    from foveate.sim_backend.world import make_trajectory

    timing = WireTiming(enabled=True, baud=cfg.bus.baudrate) if cfg.bus.wire_model else None
    bus = Bus(cfg.bus.protocol, clock, timing=timing)
    servos = [
        bus.add(
            a.model,
            a.id,
            seed=cfg.sim.seed + a.id,
            dynamics=cfg.sim.dynamics,
            payload=axis_payload(cfg, a),
        )
        for a in axes
    ]

    m = cfg.sim.mount
    true_zero = {"pan": m.pan_zero_deg, "tilt": m.tilt_zero_deg, "rotation": 0.0}
    true_dir = [true_direction(cfg, a) for a in axes]

    def sample() -> FloatArray:
        return np.array(
            [
                math.radians(true_zero[a.name]) + d * s.output_angle_rad() / a.gear_ratio
                for a, d, s in zip(axes, true_dir, servos, strict=True)
            ]
        )

    true_pose = TruePose(sample)
    try:
        trajectory = make_trajectory(cfg.sim.trajectory, **cfg.sim.trajectory_params)
    except (TypeError, ValueError) as exc:
        raise ConfigError("sim.trajectory_params", str(exc)) from exc
    c = cfg.camera
    sim_cfg = SimCameraConfig(
        width_px=c.width_px,
        height_px=c.height_px,
        fps=c.fps,
        exposure_s=c.exposure_s,
        latency_s=c.latency_s,
        noise_sigma=c.noise_sigma,
        target=c.target,
        disc_radius_m=c.disc_radius_m,
        marker_size_m=c.marker_size_m,
        marker_id=cfg.detector.marker_id,
        dictionary=cfg.detector.dictionary,
        background_seed=cfg.sim.seed,
        mount_rpy_rad=tuple(math.radians(v) for v in m.camera_rpy_deg),  # type: ignore[arg-type]
        mount_offset_m=tuple(v / 1000.0 for v in m.camera_offset_mm),  # type: ignore[arg-type]
    )
    camera = SimCamera(sim_lens(cfg, cam), cfg.rig.kind, true_pose.at, trajectory, clock, sim_cfg)
    pty = PtyBus(bus, link=link, slice_us=cfg.sim.bus_slice_us)
    return SimParts(bus, pty, camera, trajectory, true_pose)


def behaviour_config(cfg: Config, saccades: bool) -> BehaviourConfig:
    """The behaviour's settings from ``[tracking]``."""
    t = cfg.tracking
    return BehaviourConfig(
        saccade_threshold_rad=math.radians(t.saccade_threshold_deg),
        hysteresis_rad=math.radians(t.saccade_hysteresis_deg),
        inhibit_s=t.saccade_inhibit_s,
        settle_s=t.saccade_settle_s,
        lost_after_s=t.lost_after_s,
        coast_s=t.coast_s,
        lost_timeout_s=t.lost_timeout_s,
        lost_action=t.lost_action,
        saccades=saccades,
    )


@dataclass(frozen=True)
class Derived:
    """The values computed from the config's live keys: here only, for start-up and reload.

    ``px_per_rad`` is the image scale near the axis: ``K[0,0]`` for a perspective camera,
    ``K[0,0]·(m−l)`` for a catadioptric one (Eq. 54), which turns the pixel keys
    (``deadband_px``, ``meas_sigma_px``) into angles.
    """

    px_per_rad: float
    deadband_rad: float
    meas_sigma_rad: float
    desired_px: FloatArray
    x_d: FloatArray
    home_rad: FloatArray
    stale_s: float
    rearm_after_late_s: float
    mount: CameraMount | None = None
    range_m: float | None = None
    range_source: RangeSource = RangeSource.NONE


def derive(cfg: Config, cam: Camera) -> Derived:
    """The derived values of ``cfg`` for the camera model ``cam``.

    Raises :class:`ConfigError` for a desired point outside the image or one the camera
    model cannot see, at start-up and on reload alike.
    """
    scale = cam.m - cam.l if isinstance(cam, Catadioptric) else 1.0
    px_per_rad = float(cam.K[0, 0] * scale)
    t = cfg.tracking
    desired_px = (
        np.array(t.desired_px, dtype=float)
        if t.desired_px
        else np.array([cam.K[0, 2], cam.K[1, 2]], dtype=float)
    )
    w, h = cfg.camera.width_px, cfg.camera.height_px
    if not (0 <= desired_px[0] < w and 0 <= desired_px[1] < h):
        raise ConfigError(
            "tracking.desired_px",
            f"{desired_px.tolist()} is outside the {w}x{h} image; expected 0 <= u < {w}, "
            f"0 <= v < {h}",
        )
    x_d = np.asarray(cam.to_normalized(desired_px), dtype=float)
    if not np.all(np.isfinite(x_d)):
        raise ConfigError(
            "tracking.desired_px", f"{desired_px.tolist()} is not a point the camera images"
        )
    m = cfg.camera.mount
    try:
        mount = CameraMount(np.radians(m.rpy_deg), np.asarray(m.offset_mm, dtype=float) / 1000.0)
    except MountError as exc:
        raise ConfigError("camera.mount.rpy_deg", str(exc)) from exc
    if t.target_distance_m > 0:
        offset = float(np.linalg.norm(mount.offset_m))
        if t.target_distance_m <= offset:
            raise ConfigError(
                "tracking.target_distance_m",
                f"{t.target_distance_m} m is inside the camera offset ({offset:.3f} m)",
            )
        source = RangeSource.CONFIG
    elif cfg.detector.target_size_m > 0:
        source = RangeSource.SIZE
    else:
        source = RangeSource.NONE
    return Derived(
        px_per_rad=px_per_rad,
        deadband_rad=t.deadband_px / px_per_rad,
        meas_sigma_rad=cfg.estimator.meas_sigma_px / px_per_rad,
        desired_px=desired_px,
        x_d=x_d,
        home_rad=np.array([math.radians(a.home_deg) for a in cfg.axes]),
        stale_s=cfg.loop.stale_frame_periods / cfg.camera.fps,
        rearm_after_late_s=max(0.005, cfg.bus.watchdog_ms / 2000.0),
        mount=None if mount.is_identity else mount,
        range_m=t.target_distance_m if source is RangeSource.CONFIG else None,
        range_source=source,
    )


def loop_settings(cfg: Config, d: Derived) -> LoopSettings:
    """The loop's settings from the config (and its derived values)."""
    return LoopSettings(
        rate_hz=cfg.loop.rate_hz,
        stale_s=d.stale_s,
        command_lead_s=cfg.loop.command_lead_s,
        x_d=d.x_d,
        home_rad=d.home_rad,
        meas_sigma_rad=d.meas_sigma_rad,
        sched_fifo_priority=cfg.loop.sched_fifo_priority,
        sched_slice_us=cfg.loop.sched_slice_us,
        rearm_after_late_s=d.rearm_after_late_s,
        wake_on_detection=cfg.loop.wake_on_detection,
        stiction=StictionSettings(
            max_rad=math.radians(cfg.loop.stiction_max_deg), lead_s=cfg.bus.pursuit_lead_s
        ),
    )


def size_range_for(cfg: Config, d: Derived) -> SizeRange | None:
    """The range estimate from the target's known size, when that is the range's source."""
    if d.range_source is not RangeSource.SIZE:
        return None
    return SizeRange(cfg.detector.target_size_m, d.px_per_rad, d.mount)


def kinematics_for(cfg: Config, cam: Camera, d: Derived | None = None) -> Kinematics:
    """The rig adapter of ``cfg`` (the omni rig needs a catadioptric camera); the pan-tilt
    head with the camera's mount and the target's range of ``d`` (default: derived)."""
    if cfg.rig.kind is RigKind.PAN_TILT:
        d = d if d is not None else derive(cfg, cam)
        return PanTiltKinematics(d.mount, d.range_m)
    if not isinstance(cam, Catadioptric):
        raise ConfigError("camera.model", "the omni rig needs a catadioptric camera")
    return OmniKinematics(cam)


def controller_for(
    name: str, cfg: Config, kin: Kinematics, d: Derived, truth: Truth | None
) -> Controller:
    """The controller ``name`` with the gains of ``cfg``; the oracle needs ``truth``."""
    t = cfg.tracking
    return make_controller(
        name,
        kin,
        position_gain=t.pursuit_position_gain,
        deadband_rad=d.deadband_rad,
        pid=(t.pid_kp, t.pid_ki, t.pid_kd),
        truth=truth,
        decoupled_gain=t.decoupled_position_gain,
    )


def sim_truth(camera: SimCamera) -> Truth:
    """The oracle's view of a simulated camera: the target's true world angles and rates."""

    def truth(t_s: float) -> tuple[FloatArray, FloatArray] | None:
        tr = camera.truth(t_s)
        if not tr.visible:
            return None
        return np.asarray(tr.omega, dtype=float), np.asarray(tr.omega_dot, dtype=float)

    return truth


def build(cfg: Config, clock: Clock | None = None) -> Rig:
    """Compose and connect a rig (see the module docstring)."""
    if clock is None:
        if cfg.rig.simulated and not cfg.sim.realtime:
            from foveate.sim_backend.clock import SimClock

            clock = SimClock()
        else:
            from foveate.drivers.interfaces import MonotonicClock

            clock = MonotonicClock()
    cam = camera_model(cfg)
    axes = axis_configs(cfg)
    det = detector(cfg, cam)
    sim: SimParts | None = None
    if cfg.rig.simulated:
        sim = sim_plant(cfg, clock, cam, axes)
        port = sim.pty.path
        source: FrameSource = sim.camera
    else:
        port = cfg.bus.port
        source = _real_source(cfg)
    b = cfg.bus
    head = DynamixelHead(
        BusConfig(
            port=port,
            baudrate=b.baudrate,
            protocol=b.protocol,
            return_delay_time_us=b.return_delay_time_us,
            watchdog_ms=b.watchdog_ms if b.protocol == 2 else 0,
            latency_ms=b.latency_ms,
            retries=b.retries,
            pursuit_lead_s=b.pursuit_lead_s,
        ),
        axes,
        clock=clock,
    )
    d = derive(cfg, cam)
    kin = kinematics_for(cfg, cam, d)
    truth = sim_truth(sim.camera) if sim is not None else None
    controller = controller_for(cfg.tracking.controller, cfg, kin, d, truth)
    events: list[Event] = []
    behaviour = Behaviour(behaviour_config(cfg, controller.saccades), on_event=events.append)
    estimator = estimator_for(cfg, d.meas_sigma_rad)
    perception = Perception(
        source, perception_detector(cfg, cam, det, clock), threaded=not clock.simulated
    )
    settings = loop_settings(cfg, d)
    loop = TrackingLoop(
        head=head,
        perception=perception,
        kinematics=kin,
        controller=controller,
        behaviour=behaviour,
        estimator=estimator,
        clock=clock,
        settings=settings,
        before_tick=sim.true_pose.record if sim is not None else None,
        size_range=size_range_for(cfg, d),
        range_source=d.range_source,
    )
    set_pose_filter(loop, cfg.estimator.pose_filter_gain)
    rig = Rig(
        cfg,
        clock,
        head,
        cam,
        source,
        perception,
        kin,
        controller,
        behaviour,
        loop,
        d.desired_px,
        sim,
        events,
        truth,
    )
    try:
        head.connect()
        perception.start()
    except BaseException:
        rig.close()
        raise
    return rig


def _real_source(cfg: Config) -> FrameSource:
    c = cfg.camera
    size = (c.width_px, c.height_px)  # what the camera model (and calibration) is for
    if c.source.startswith("zmq+"):
        from foveate.drivers.zmq_frames import ZmqFrameSource

        return ZmqFrameSource(c.source[len("zmq+") :], expect_size_px=size)
    from foveate.drivers.camera import OpenCVCamera

    src: int | str = int(c.source) if c.source.isdigit() else c.source
    return OpenCVCamera(
        src,
        width_px=c.width_px,
        height_px=c.height_px,
        fps=c.fps,
        latency_s=c.latency_s,
        expect_size_px=size,
    )
