"""Replaying a recording through the daemon's own loop, offline.

No estimator or controller logic lives here: the recorded ticks drive the *same*
:class:`~foveate.daemon.core.loop.TrackingLoop`, composed from the recorded configuration
(optionally changed with ``--set`` and another controller) with

- :class:`ReplayHead`: returns the recorded head state of each tick and accepts commands,
  clamping them exactly as the Dynamixel head does (:mod:`foveate.drivers.limits`);
- :class:`ReplayFrames` + :class:`RecordedDetector` behind the real
  :class:`~foveate.daemon.core.perception.Perception`: the recorded detection of each
  frame is handed out at the tick that took it (or, with ``redetect``, the recorded JPEG
  frame goes through the configured detector);
- a :class:`~foveate.sim_backend.clock.SimClock` set to each recorded tick time.

The loop starts from the file's ``/foveate/state`` snapshot. Mid-run changes take effect
from the first tick after they were made: the commands ``set_controller``, ``set_desired`` and
``set_limits`` (from ``/foveate/command``) and every ``reload`` (the configuration it put
into effect, from ``/foveate/config``; applied as the daemon applies it, with
:func:`~foveate.daemon.app.rig.apply_live`, and with ``--set`` and ``--controller`` kept on
top). A rotated recording replays as one run
(:func:`~foveate.daemon.io.recording.read_run`). With the recorded controller and
configuration the replayed commands equal the recorded ones (to rounding: the JSON
floats round-trip exactly), which is what makes a replay with other settings trustworthy.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from foveate.control.errors import FoveateError
from foveate.control.estimators import ConstantVelocityKalman
from foveate.control.types import FloatArray
from foveate.daemon.app.rig import (
    apply_live,
    axis_configs,
    behaviour_config,
    camera_model,
    controller_for,
    derive,
    detector,
    estimator_for,
    kinematics_for,
    loop_settings,
    set_pose_filter,
    size_range_for,
)
from foveate.daemon.config.schema import Config, ConfigError, from_dict
from foveate.daemon.core.behaviour import Behaviour
from foveate.daemon.core.loop import CommandMode, TrackingLoop
from foveate.daemon.core.loop_state import LoopStateError, restore
from foveate.daemon.core.perception import Perception
from foveate.daemon.io.recording import Recording
from foveate.drivers.dynamixel_head import AxisConfig
from foveate.drivers.interfaces import CommandReport, Frame, HeadState, Observation
from foveate.drivers.limits import clamp_positions, clamp_velocity
from foveate.sim_backend.clock import SimClock

log = logging.getLogger(__name__)

#: Sections and keys ``--set`` may change: what a replay can re-decide. The rig, its axes,
#: camera and bus are what was recorded.
SETTABLE = ("tracking.", "estimator.", "loop.command_lead_s", "loop.stale_frame_periods")


#: Hue units (OpenCV's 0..179) by which ``--redetect`` widens the blob detector's hue box
#: on each side. JPEG moves the hue of saturated pixels by a few units, enough to carry a
#: pure red (hue 0) across the wrap to 175..179: with the configured box ``[0, 10]`` the
#: mask of a recorded disc is full of holes and fails the circularity gate on most frames.
REDETECT_HUE_MARGIN = 8


def widen_hue(low: int, high: int, margin: int) -> tuple[int, int]:
    """The hue range ``[low, high]`` (wrapping past 179 when ``low > high``) grown by
    ``margin`` on each side; the whole circle ``(0, 179)`` when that covers it."""
    covered = (high - low) % 180 + 1
    if covered + 2 * margin >= 180:
        return 0, 179
    return (low - margin) % 180, (high + margin) % 180


def redetect_config(cfg: Config) -> Config:
    """The configuration whose detector ``--redetect`` runs on recorded (JPEG) frames."""
    d = cfg.detector
    if d.kind != "blob":
        return cfg
    lo, hi = widen_hue(int(d.hsv_low[0]), int(d.hsv_high[0]), REDETECT_HUE_MARGIN)
    det = dataclasses.replace(
        d, hsv_low=[lo, *list(d.hsv_low)[1:]], hsv_high=[hi, *list(d.hsv_high)[1:]]
    )
    return dataclasses.replace(cfg, detector=det)


class ReplayError(FoveateError, ValueError):
    """A replay that cannot run as asked; the message says why."""


class ReplayHead:
    """A head that reads back recorded states and clamps commands like the real one."""

    def __init__(self, axes: list[AxisConfig], pursuit_lead_s: float) -> None:
        self.axes = axes
        self.lead_s = pursuit_lead_s
        self.ids = [a.id for a in axes]
        n = len(axes)
        self._state = HeadState(np.zeros(n), np.zeros(n), 0.0, False)
        self._last_q = np.zeros(n)
        self.lo = np.array([a.min_rad for a in axes])
        self.hi = np.array([a.max_rad for a in axes])
        self.vmax = np.array([a.max_velocity_rad_s for a in axes])

    @property
    def n_axes(self) -> int:
        return len(self.axes)

    def set_state(self, state: HeadState) -> None:
        self._state = state

    def read_state(self) -> HeadState:
        if self._state.fresh:
            self._last_q = self._state.positions_rad
        return self._state

    def command_velocity(self, velocities_rad_s: FloatArray) -> CommandReport:
        vc, _goal, clamped, bad = clamp_velocity(
            velocities_rad_s, self._last_q, self.vmax, self.lo, self.hi, self.lead_s
        )
        return CommandReport(vc, tuple(clamped), not bad)

    def command_position(
        self, positions_rad: FloatArray, max_velocity_rad_s: float | None = None
    ) -> CommandReport:
        q = np.asarray(positions_rad, dtype=float)
        bad = ~np.isfinite(q)
        q = np.where(bad, self._last_q, q)
        out, clamped = clamp_positions(q, self.lo, self.hi)
        return CommandReport(out, tuple(clamped), not bool(np.any(bad)))

    def arm(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def wait_stopped(self, timeout_s: float = 0.3) -> bool:
        return True

    def torque(self, enabled: bool) -> None:
        pass

    def close(self) -> None:
        pass


class ReplayFrames:
    """A frame source handing out, once, the frame set for the current tick."""

    def __init__(self) -> None:
        self.pending: Frame | None = None

    def start(self) -> None:
        pass

    def latest(self, timeout_s: float = 0.0) -> Frame | None:
        frame, self.pending = self.pending, None
        return frame

    def close(self) -> None:
        pass

    @property
    def dropped(self) -> int:
        return 0


class RecordedDetector:
    """Returns the recorded observation of the frame being handed out."""

    def __init__(self) -> None:
        self.observation: Observation | None = None

    def detect(self, frame: Frame) -> Observation | None:
        return self.observation


def _observation(d: dict[str, Any] | None) -> Observation | None:
    if d is None:
        return None
    return Observation(
        np.asarray(d["centroid_px"], dtype=float),
        np.asarray(d["x_norm"], dtype=float),
        float(d["size_px"]),
        float(d["confidence"]),
        float(d["t_capture_s"]),
        int(d["seq"]),
    )


def _head_state(d: dict[str, Any]) -> HeadState:
    return HeadState(
        np.asarray(d["positions_rad"], dtype=float),
        np.asarray(d["velocities_rad_s"], dtype=float),
        float(d["t_s"]),
        bool(d["fresh"]),
        bool(d["alert"]),
        d["error"],
    )


def parse_sets(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings (dotted keys; TOML values, else a string) into a dict."""
    out: dict[str, Any] = {}
    for item in items:
        k, sep, v = item.partition("=")
        k = k.strip()
        if not sep or "." not in k:
            raise ReplayError(f"--set {item!r}: expected SECTION.KEY=VALUE")
        if not k.startswith(SETTABLE):
            raise ReplayError(
                f"--set {k}: a replay keeps the recorded rig; settable: "
                + ", ".join(s.rstrip(".") + ("*" if s.endswith(".") else "") for s in SETTABLE)
            )
        try:
            out[k] = tomllib.loads(f"v = {v}")["v"]
        except tomllib.TOMLDecodeError:
            out[k] = v
    return out


def replay_config(
    rec: Recording,
    sets: dict[str, Any],
    controller: str | None,
    recorded: dict[str, Any] | None = None,
) -> Config:
    """The recorded configuration (the file's first, or ``recorded``: one a reload put
    into effect) with ``sets`` (and ``controller``) applied, validated."""
    base = rec.config if recorded is None else recorded
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for k, v in sets.items():
        section, name = k.split(".", 1)
        data.setdefault(section, {})[name] = v
    if controller is not None:
        data.setdefault("tracking", {})["controller"] = controller
    try:
        return from_dict(data)
    except ConfigError as exc:
        raise ReplayError(f"{rec.path}: {exc}") from exc


@dataclass
class ReplayResult:
    """What the replayed loop did, tick by tick, and the open-loop figures."""

    controller: str
    recorded_controller: str
    ticks: int = 0
    t_s: list[float] = field(default_factory=list)
    commands: list[dict[str, Any]] = field(default_factory=list)
    states: list[str] = field(default_factory=list)
    command_diff_rad_s: list[float] = field(default_factory=list)  # per velocity tick, norm
    position_diff_rad: list[float] = field(default_factory=list)
    mode_mismatches: int = 0
    changes_applied: list[str] = field(default_factory=list)  # "cmd@t_s"
    frames_in: int = 0  # frames handed to the perception
    frames_detected: int = 0  # of which the target was found
    prediction_px: list[float] = field(default_factory=list)
    wall_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        def rms(v: list[float]) -> float | None:
            return float(math.sqrt(np.mean(np.square(v)))) if v else None

        return {
            "ticks": self.ticks,
            "controller": self.controller,
            "recorded_controller": self.recorded_controller,
            "prediction_rms_px": rms(self.prediction_px),
            "prediction_frames": len(self.prediction_px),
            "command_diff_rms_rad_s": rms(self.command_diff_rad_s),
            "command_diff_max_rad_s": max(self.command_diff_rad_s, default=None),
            "position_diff_max_rad": max(self.position_diff_rad, default=None),
            "mode_mismatches": self.mode_mismatches,
            "changes_applied": self.changes_applied,
            "frames_in": self.frames_in,
            "frames_detected": self.frames_detected,
            "wall_s": round(self.wall_s, 3),
        }


#: Commands of the command channel that change how the loop decides; replay applies them.
APPLIED_COMMANDS = ("set_controller", "set_desired", "set_limits")
#: A reload, as replay applies it: its configuration from ``/foveate/config``.
RELOAD = "reload"


@dataclass(frozen=True)
class _Change:
    t_s: float
    request: dict[str, Any]
    result: dict[str, Any]
    #: A reload's time is taken on the loop thread between two ticks, no earlier than the
    #: earlier tick's time (equal on a simulated clock): it applies from the first tick
    #: strictly after it. A command's time is that of its reply: from the tick at or after.
    strict: bool = False

    def due(self, tick_t_s: float) -> bool:
        return self.t_s < tick_t_s if self.strict else self.t_s <= tick_t_s


def _changes(rec: Recording) -> list[_Change]:
    """The successful mid-run changes of ``rec`` (commands and reloads), in time order."""
    out = []
    for t, msg in rec.commands:
        request, reply = msg.get("request") or {}, msg.get("reply") or {}
        if request.get("cmd") in APPLIED_COMMANDS and reply.get("ok"):
            out.append(_Change(float(t), request, reply.get("result") or {}))
    for t, config in rec.reloads:
        out.append(_Change(float(t), {"cmd": RELOAD}, {"config": config}, strict=True))
    out.sort(key=lambda c: c.t_s)
    return out


def _apply_change(
    request: dict[str, Any],
    result: dict[str, Any],
    *,
    loop: TrackingLoop,
    head: ReplayHead,
    behaviour: Behaviour,
    make_controller: Any,
    fixed_controller: bool,
    reload: Any,
) -> bool:
    """Apply one recorded change to the replayed loop; False when it is not applied (a
    controller switch when the replay was given its own controller)."""
    cmd = request["cmd"]
    if cmd == RELOAD:
        reload(result["config"])
    elif cmd == "set_controller":
        if fixed_controller:
            return False
        ctrl = make_controller(str(result["controller"]))
        loop.controller = ctrl
        behaviour.cfg = dataclasses.replace(behaviour.cfg, saccades=ctrl.saccades)
    elif cmd == "set_desired":
        loop.x_d = np.asarray(result["desired_norm"], dtype=float)
    elif cmd == "set_limits":
        names = [a.name for a in head.axes]
        i = names.index(str(result["axis"]))
        head.lo[i] = math.radians(float(result["min_deg"]))
        head.hi[i] = math.radians(float(result["max_deg"]))
        head.vmax[i] = math.radians(float(result["max_velocity_deg_s"]))
    return True


def _command_values(cmd: dict[str, Any]) -> FloatArray | None:
    for key in ("q_dot_rad_s", "q_rad"):
        if key in cmd:
            return np.asarray(cmd[key], dtype=float)
    return None


def replay(
    rec: Recording,
    *,
    controller: str | None = None,
    sets: dict[str, Any] | None = None,
    redetect: bool = False,
) -> ReplayResult:
    """Run ``rec`` through the loop (see the module docstring)."""
    recorded = from_dict(rec.config)
    cfg = replay_config(rec, sets or {}, controller)
    name = str(cfg.tracking.controller)
    if name == "oracle":
        raise ReplayError(f"{rec.path}: 'oracle' needs the true target, which a recording lacks")
    n_axes = len(cfg.axes)
    first_head = rec.ticks[0].get("head")
    if first_head is None or len(first_head["positions_rad"]) != n_axes:
        raise ReplayError(
            f"{rec.path}: the ticks do not match a {cfg.rig.kind} rig of {n_axes} axes"
        )
    cam = camera_model(cfg)
    d = derive(cfg, cam)
    kin = kinematics_for(cfg, cam, d)
    ctrl = controller_for(name, cfg, kin, d, None)
    behaviour = Behaviour(behaviour_config(cfg, ctrl.saccades))
    kf = estimator_for(cfg, d.meas_sigma_rad)
    head = ReplayHead(axis_configs(cfg), cfg.bus.pursuit_lead_s)
    frames = ReplayFrames()
    recorded_det = RecordedDetector()
    det = detector(redetect_config(cfg), cam) if redetect else recorded_det
    perception = Perception(frames, det, threaded=False)
    clock = SimClock(float(rec.ticks[0]["t_s"]))
    loop = TrackingLoop(
        head=head,
        perception=perception,
        kinematics=kin,
        controller=ctrl,
        behaviour=behaviour,
        estimator=kf,
        clock=clock,
        settings=loop_settings(cfg, d),
        size_range=size_range_for(cfg, d),
        range_source=d.range_source,
    )
    set_pose_filter(loop, cfg.estimator.pose_filter_gain)
    if rec.states:
        try:
            restore(loop, rec.states[0][1])
        except LoopStateError as exc:
            raise ReplayError(f"{rec.path}: {exc}") from exc
    images: dict[int, int] = {}
    if redetect:
        if not rec.frames:
            raise ReplayError(f"{rec.path}: --redetect needs recorded frames (record.frames)")
        images = {round(t * 1e4): i for i, (t, _id, _data) in enumerate(rec.frames)}
    out = ReplayResult(name, str(recorded.tracking.controller))
    changes = _changes(rec)
    next_change = 0
    live = [(cfg, d)]  # the configuration in effect (after the last reload) and its values

    def make_controller(c: str) -> Any:
        now_cfg, now_d = live[-1]
        return controller_for(c, now_cfg, kin, now_d, None)

    def reload(config: dict[str, Any]) -> None:
        new = replay_config(rec, sets or {}, controller, recorded=config)
        _ctrl, new_d = apply_live(new, cam, loop, behaviour, None, previous=live[-1][0])
        live.append((new, new_d))

    probe = estimator_for(cfg, kf.r)
    t_wall = time.perf_counter()
    for tick in rec.ticks:
        clock.set(max(clock.now_s(), float(tick["t_s"])))
        head.set_state(_head_state(tick["head"]))
        # a change made between two ticks takes effect from the next one
        while next_change < len(changes) and changes[next_change].due(float(tick["t_s"])):
            change = changes[next_change]
            next_change += 1
            if _apply_change(
                change.request,
                change.result,
                loop=loop,
                head=head,
                behaviour=behaviour,
                make_controller=make_controller,
                fixed_controller=controller is not None,
                reload=reload,
            ):
                out.changes_applied.append(f"{change.request['cmd']}@{change.t_s:.3f}")
        f = tick.get("frame")
        if f is not None:
            if redetect:
                i = images.get(round(float(f["t_capture_s"]) * 1e4))
                if i is not None:
                    image = _full_size(rec.frame_image(i), cfg)
                    frames.pending = Frame(image, float(f["t_capture_s"]), f["seq"])
            else:
                recorded_det.observation = _observation(f["observation"])
                frames.pending = Frame(np.empty((0, 0, 3), np.uint8), f["t_capture_s"], f["seq"])
        loop.paused = bool(tick.get("paused", False))
        used = loop.stats.frames_used
        probe.x, probe.P, probe.t_s = kf.x.copy(), kf.P.copy(), kf.t_s
        given = frames.pending is not None
        r = loop.tick()
        if given and r.frame is not None:
            out.frames_in += 1
            out.frames_detected += r.frame.observation is not None
        if loop.stats.frames_used > used and probe.t_s is not None and loop._x_t is not None:
            out.prediction_px.append(_prediction_px(probe, loop, cam))
        out.ticks += 1
        out.t_s.append(r.t_s)
        out.states.append(r.state.name)
        out.commands.append(r.command)
        _compare(out, r.command, tick["command"])
    out.wall_s = time.perf_counter() - t_wall
    return out


def _full_size(image: np.ndarray, cfg: Config) -> np.ndarray:
    """A recorded frame at the camera's resolution (``record.frame_max_width_px`` may have
    shrunk it), so that the detector's pixels are the camera model's."""
    import cv2

    size = (int(cfg.camera.width_px), int(cfg.camera.height_px))
    if (image.shape[1], image.shape[0]) == size:
        return image
    return cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)


def _prediction_px(probe: ConstantVelocityKalman, loop: TrackingLoop, cam: Any) -> float:
    """Image distance between where the estimate (before this frame) put the target at
    the frame's exposure and where the detector found it."""
    assert loop._x_t is not None and loop._q_at_x is not None and loop._x is not None
    omega = probe.predict(loop._x_t).omega
    try:
        x_pred = loop.kin.image_point(omega, loop._q_at_x)
    except ValueError:
        return math.nan
    d = np.asarray(cam.to_pixels(x_pred)) - np.asarray(cam.to_pixels(loop._x))
    return float(np.hypot(*d[:2]))


def _compare(out: ReplayResult, got: dict[str, Any], want: dict[str, Any]) -> None:
    gm, wm = CommandMode(got["mode"]), CommandMode(want["mode"])
    if gm is not wm:
        out.mode_mismatches += 1
        return
    a, b = _command_values(got), _command_values(want)
    if a is None or b is None:
        return
    diff = float(np.max(np.abs(a - b)))
    if gm is CommandMode.VELOCITY:
        out.command_diff_rad_s.append(diff)
    else:
        out.position_diff_rad.append(diff)
