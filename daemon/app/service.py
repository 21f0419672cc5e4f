"""The running daemon: the rig, its status stream, and the operations on it.

:class:`Daemon` owns a composed rig and runs its loop. Operations that change the running
system (pause, a new controller, a new desired point, home, torque off, a servo reboot, a
config reload, new limits) may be requested from any thread — the command channel, a
signal handler — through :meth:`Daemon.call`: they are queued and executed by the loop
thread between two ticks, in its slack time, so they never race with a tick. Each returns
a JSON-ready result or raises :class:`CommandError` (a ``ValueError``) with a message for
the operator.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import queue
import socket
import sys
import threading
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import numpy as np
import zmq

from foveate.control.errors import FoveateError
from foveate.daemon.config.schema import Config, ConfigError, load
from foveate.daemon.core.behaviour import State

log = logging.getLogger(__name__)


class CommandError(FoveateError, ValueError):
    """A command was refused; the message says why."""


class Daemon:
    """See the module docstring. ``config_path`` is what ``reload`` re-reads."""

    def __init__(
        self, cfg: Config, *, config_path: str | None = None, record_path: str | None = None
    ) -> None:
        self.cfg = cfg
        self.record_path = record_path
        self.recorder: Any = None
        self.config_path = config_path
        self.rig: Any = None
        self.publisher: Any = None
        self.reporter: Any = None
        self._queue: queue.SimpleQueue[tuple[Callable[[], Any], Future[Any]]] = queue.SimpleQueue()
        self.stop_event = threading.Event()
        self._loop_thread: int | None = None
        self.context: Any = None
        self.curve: Any = None
        self._torque_off = False
        self._head_stopped = False
        self.preview: Any = None
        self.link: Any = None  # the bus reconnect state machine (a Reconnector)
        self._resume_clears_fault = False
        self._next_ram_check_s = -math.inf
        self._camera_size_error: str | None = None
        self._switch_interval_s: float | None = None  # the interpreter's, before start

    # -- life cycle ------------------------------------------------------------------------

    def start(self) -> None:
        """Bind the status stream and build (connect) the rig. Raises ConfigError."""
        from foveate.daemon.app.rig import build
        from foveate.daemon.io.preview import PreviewPublisher
        from foveate.daemon.io.reporter import StatusReporter
        from foveate.daemon.io.security import CurveServer
        from foveate.daemon.io.status import StatusPublisher

        cfg = self.cfg
        self.context = zmq.Context()
        try:
            self.curve = CurveServer.from_config(cfg.security, self.context)
            self.publisher = StatusPublisher(
                cfg.status.endpoint,
                hwm=cfg.status.hwm,
                context=self.context,
                curve=self.curve,
                threaded=cfg.status.send_thread,
                thread_nice=cfg.status.send_nice,
            )
        except BaseException:
            self._close_zmq()
            raise
        try:
            self.rig = build(cfg)
        except BaseException:
            self.publisher.close()
            self._close_zmq()
            raise
        self.reporter = StatusReporter(
            self.rig.loop,
            self.publisher,
            controller=cfg.tracking.controller,
            rig=cfg.rig.kind,
            desired_px=self.rig.desired_px,
            rate_hz=cfg.status.rate_hz,
            snapshot_s=cfg.status.snapshot_s,
            rig_name=cfg.rig.name or socket.gethostname(),
        )
        self.rig.loop.on_tick = self._on_tick
        self.rig.behaviour.on_event = self.reporter.on_event
        from foveate.daemon.core.reconnect import Reconnector

        self.link = Reconnector(self.rig.head)
        self.reporter.link = self.link
        p = cfg.preview
        try:
            self.preview = PreviewPublisher(
                p.endpoint,
                fps=p.fps,
                jpeg_quality=p.jpeg_quality,
                max_width_px=p.max_width_px,
                context=self.context,
                curve=self.curve,
                overlay=self._preview_overlay,
                after_ticks=True,
            )
        except BaseException:
            self.rig.close()
            self.rig = None
            self.publisher.close()
            self._close_zmq()
            raise
        self.rig.perception.frame_hooks.append(self.preview.offer)
        self.reporter.tap = self._record_status_message
        self.reporter.record_status = self._record_status
        self.rig.perception.frame_hooks.append(self._record_frame)
        if self.record_path is not None or cfg.record.enabled:
            try:
                if self.record_path is not None:
                    self._start_recording(Path(self.record_path))
                else:
                    self.record_start(None)
            except (CommandError, OSError) as exc:
                log.error("recording not started: %s", exc)
                self._event("record_error", error=str(exc))
        # A thread running Python hands the interpreter to the loop thread within this.
        if self._switch_interval_s is None:
            self._switch_interval_s = sys.getswitchinterval()
        sys.setswitchinterval(cfg.loop.gil_switch_interval_us * 1e-6)

    # -- recording -----------------------------------------------------------------------

    def _on_tick(self, rec: Any) -> None:
        self.reporter.on_tick(rec)
        recorder = self.recorder
        if recorder is not None and recorder.active:
            pose = None
            if rec.frame is not None:
                pose = self.rig.loop.history.at(rec.frame.t_capture_s)
            recorder.tick(rec, pose)
        if self.preview is not None:
            self.preview.after_tick()  # its encoder runs while the loop sleeps

    def _record_frame(self, frame: Any, observation: Any = None) -> None:
        recorder = self.recorder
        if recorder is not None:
            recorder.frame(frame)

    def _record_status_message(self, topic: str, msg: dict[str, Any]) -> None:
        from foveate.daemon.io.recorder import Topic

        recorder = self.recorder
        if recorder is not None and recorder.active:
            t = self.rig.clock.now_s()
            recorder.message(Topic.STATUS if topic == "status" else Topic.EVENT, t, msg)

    def record_command(self, request: dict[str, Any], reply: dict[str, Any]) -> None:
        """The command channel's tap: every request and its reply (any thread)."""
        from foveate.daemon.io.recorder import Topic

        recorder = self.recorder
        if recorder is not None and recorder.active and self.rig is not None:
            recorder.message(
                Topic.COMMAND, self.rig.clock.now_s(), {"request": request, "reply": reply}
            )

    def _record_status(self) -> dict[str, Any]:
        r = self.recorder
        if r is None:
            return {"active": False, "dropped": 0, "written": 0, "file": None}
        return {
            "active": bool(r.active),
            "dropped": int(r.dropped),
            "written": int(r.written),
            "file": str(r.files[-1]) if r.files else None,
        }

    def record_dir(self) -> Path:
        from foveate.daemon.io.recorder import default_dir

        return Path(self.cfg.record.dir) if self.cfg.record.dir else default_dir()

    def record_start(self, name: str | None = None) -> dict[str, Any]:
        """Start recording into ``record.dir`` (``name`` relative to it)."""
        from foveate.daemon.io.recorder import RecordPathError, resolve_name

        if self.recorder is not None and self.recorder.active:
            raise CommandError(f"already recording to {self.recorder.files[-1]}")
        base = self.record_dir()
        try:
            path = resolve_name(base, name or self.cfg.record.name)
        except RecordPathError as exc:
            raise CommandError(str(exc)) from exc
        if name is None:
            try:
                base.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise CommandError(
                    f"cannot create the recording directory {base} (record.dir): {exc.strerror}"
                ) from exc
        return self._start_recording(path)

    def _start_recording(self, path: Path) -> dict[str, Any]:
        from foveate.daemon.core.loop_state import snapshot
        from foveate.daemon.io.recorder import Recorder, RecordPathError, recorder_options

        r = self.cfg.record
        rig = self.rig
        recorder = Recorder(
            path,
            snapshot_fn=lambda: snapshot(rig.loop),
            config_fn=lambda: config_dict(self.cfg),
            block=rig.clock.simulated,
            **recorder_options(r),
        )
        try:
            recorder.start(rig.clock.now_s())
        except RecordPathError as exc:
            raise CommandError(str(exc)) from exc
        self.recorder = recorder
        self._event("record_start", path=str(path))
        return {"recording": str(path)}

    def record_stop(self) -> dict[str, Any]:
        """Stop recording: what is queued is written and the file finished."""
        recorder = self.recorder
        if recorder is None or not recorder.files:
            raise CommandError("not recording")
        was_active = recorder.active
        self._event("record_stop", path=str(recorder.files[-1]))
        summary: dict[str, Any] = recorder.stop()
        self.recorder = None
        summary["was_active"] = was_active
        return summary

    def _check_recorder(self) -> None:
        recorder = self.recorder
        if recorder is None:
            return
        reason = recorder.take_stop_reason()
        if reason is not None:
            self._event("record_stopped", reason=reason, dropped=recorder.dropped)

    def _preview_overlay(self) -> dict[str, Any]:
        """The predicted target point, the desired point and the state, for the preview
        (called on the preview thread; reads the loop's last record, computes nothing of
        the loop's)."""
        rig = self.rig
        if rig is None:
            return {}
        rec = rig.loop.last_record
        predicted = None
        if rec is not None and rec.estimate is not None:
            try:
                x = rig.loop.kin.image_point(rec.estimate.omega, rec.q)
                if np.all(np.isfinite(x)):
                    predicted = np.asarray(rig.camera.to_pixels(x), dtype=float).tolist()
            except ValueError:
                predicted = None
        return {
            "predicted_px": predicted,
            "desired_px": np.asarray(self.reporter.desired_px, dtype=float).tolist(),
            "state": rig.behaviour.state.value,
        }

    def run(
        self,
        *,
        duration_s: float | None = None,
        on_slack: Callable[[float], None] | None = None,
    ) -> None:
        """Run the loop until :attr:`stop_event` is set (or ``duration_s``)."""
        self._loop_thread = threading.get_ident()

        def slack(s: float) -> None:
            for step in (self._link_step, self._servo_step, self._camera_step):
                try:
                    step()
                except Exception:  # noqa: BLE001 - between ticks, never end the loop
                    log.exception("%s failed", step.__name__)
            self._drain()
            self._check_recorder()
            if on_slack is not None:
                on_slack(s)

        self.rig.loop.run(self.stop_event.is_set, duration_s=duration_s, on_slack=slack)

    def _link_step(self) -> None:
        """Between ticks: lost bus → event; returned bus → reconnected, then back to
        where it was (``bus.reconnect``) or FAULT until ``resume``."""
        from foveate.daemon.core.reconnect import LinkEvent

        link, loop = self.link, self.rig.loop
        if link is None:
            return
        link.torque_on = not self._torque_off
        event = link.step(loop.clock.now_s())
        if event is None:
            return
        if event is LinkEvent.LOST:
            self._resume_clears_fault = False
            self._event(
                event.value,
                reason=loop.fault_reason,
                port=self.cfg.bus.port,
                next_attempt_s=link.backoff_s(),  # a flapping cable waits longer
            )
        elif event is LinkEvent.FAILED:
            loop.fault_reason = f"bus reconnect failed: {link.message}"
            self._event(event.value, reason=link.message, next_attempt_s=link.backoff_s())
        else:
            self._event(event.value, port=self.cfg.bus.port, attempts=link.attempts)
            if not self.cfg.bus.reconnect:
                loop.fault_reason = "bus reconnected: send resume to continue"
                self._resume_clears_fault = True
                return
            self._after_reconnect()

    def _camera_step(self) -> None:
        """Between ticks: frames refused for their size (``camera.error``) → one event when
        that starts (naming both sizes) and one when the size is right again."""
        error = getattr(self.rig.perception.source, "size_error", None)
        if error != self._camera_size_error:
            self._camera_size_error = error
            if error is not None:
                self._event("camera_wrong_size", error=error)
            else:
                self._event("camera_size_ok")

    def _servo_step(self) -> None:
        """Between ticks: a servo that lost its RAM while silent (a power cycle) is
        reconfigured; a FAULT from a servo's alert gets a reason naming the servo."""
        from foveate.daemon.core.loop import ALERT_REASON, FaultCause

        loop, head = self.rig.loop, self.rig.head
        if not getattr(head, "connected", True) or not hasattr(head, "lost_ram"):
            return
        now = loop.clock.now_s()
        if loop.bus_recovered and now >= self._next_ram_check_s:
            try:
                ids = head.lost_ram(torque_expected=not self._torque_off)
                if ids:
                    self._event("servo_power_cycled", ids=ids)
                    head.configure(ids, torque_on=not self._torque_off)
                    if loop.fault_kind is FaultCause.READ_FAILURES:
                        loop.clear_fault()
                loop.bus_recovered = False  # checked; a failed check is retried next slack
            except (ConnectionError, ValueError) as exc:
                self._next_ram_check_s = now + 0.05  # retried, not on every slack
                log.warning("checking the servos after bus failures: %s", exc)
        if loop.fault_kind is FaultCause.ALERT and loop.fault_reason == ALERT_REASON:
            try:
                loop.fault_reason = self._describe_alert()
            except (ConnectionError, ValueError) as exc:
                loop.fault_reason = f"{ALERT_REASON}; could not read the servos: {exc}"
            self._event("fault", reason=loop.fault_reason)

    def _describe_alert(self) -> str:
        from foveate.daemon.core.loop import ALERT_REASON

        head = self.rig.head
        faults = head.faults()
        volts = head.input_voltages_v()
        parts = []
        for sid, fault in faults:
            text = f"servo id {sid}: {fault.value}"
            if fault.value == "input_voltage" and sid in volts:
                v, lo, hi = volts[sid]
                text += f" (input {v:.1f} V, allowed [{lo:.1f}, {hi:.1f}] V)"
            parts.append(text)
        return "; ".join(parts) or ALERT_REASON

    def _clear_alert(self) -> None:
        """On resume after an alert: only input-voltage errors, the voltage back in range:
        reboot those servos (which clears the latch) and leave FAULT."""
        head = self.rig.head
        faults = head.faults()
        other = [(sid, f) for sid, f in faults if f.value != "input_voltage"]
        if other:
            raise CommandError(
                "; ".join(f"servo id {sid}: {f.value}" for sid, f in other)
                + ": reboot the servo (reboot_servo) after dealing with the cause"
            )
        volts = head.input_voltages_v()
        for sid in sorted({sid for sid, _ in faults}):
            v, lo, hi = volts[sid]
            if not lo <= v <= hi:
                raise CommandError(
                    f"servo id {sid}: input voltage {v:.1f} V is still outside "
                    f"[{lo:.1f}, {hi:.1f}] V"
                )
            head.reboot(sid)
        self.rig.loop.clear_fault()
        self._event("fault_cleared", ids=sorted({sid for sid, _ in faults}))

    def _after_reconnect(self) -> None:
        loop = self.rig.loop
        if loop.behaviour.state is State.FAULT:
            loop.clear_fault()
        self._resume_clears_fault = False
        if self.cfg.bus.home_after_reconnect and not self._torque_off:
            self.rig.head.command_position(loop.s.home_rad)

    def stop_head(self, torque_off: bool = False) -> None:
        """Stop the head (hold, or torque off) and confirm it stands still."""
        if self.rig is None or self._head_stopped:
            return
        self._head_stopped = True
        self.rig.loop.stop(torque_off=torque_off)
        stopped = torque_off or self.rig.head.wait_stopped()
        if not stopped:
            log.warning("the head did not report standing still after the stop command")
        self.reporter.publish_event("stopped", reason="shutdown", confirmed=stopped)

    def shutdown(self, torque_off: bool = False) -> None:
        """Stop the head, then release everything (idempotent). Sockets other parts opened
        in :attr:`context` (the command channel) must be closed before."""
        if self.rig is None:
            return
        try:
            self.stop_head(torque_off)
        finally:
            if self.recorder is not None:
                try:
                    self.recorder.stop()
                except Exception:  # noqa: BLE001 - never keep the rig from closing
                    log.exception("finishing the recording failed")
                self.recorder = None
            self.rig.close(torque_off=torque_off)
            if self.preview is not None:
                self.preview.close()
                self.preview = None
            self.publisher.close()
            self._close_zmq()
            self.rig = None
            self._fail_pending()
            if self._switch_interval_s is not None:
                sys.setswitchinterval(self._switch_interval_s)
                self._switch_interval_s = None

    def _close_zmq(self) -> None:
        if self.curve is not None:
            self.curve.close()
            self.curve = None
        if self.context is not None:
            self.context.term()
            self.context = None

    # -- command execution ---------------------------------------------------------------

    def call(self, fn: Callable[[], Any], timeout_s: float = 1.0) -> Any:
        """Run ``fn`` on the loop thread between ticks and return its result.

        Before the loop runs, requests wait in the queue; after it stopped they fail.
        """
        if threading.get_ident() == self._loop_thread:
            return fn()
        fut: Future[Any] = Future()
        self._queue.put((fn, fut))
        return fut.result(timeout=timeout_s)

    def _drain(self) -> None:
        while True:
            try:
                fn, fut = self._queue.get_nowait()
            except queue.Empty:
                return
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn())
            except Exception as exc:  # noqa: BLE001 - the caller gets it
                fut.set_exception(exc)

    def _fail_pending(self) -> None:
        while True:
            try:
                _fn, fut = self._queue.get_nowait()
            except queue.Empty:
                return
            if fut.set_running_or_notify_cancel():
                fut.set_exception(CommandError("the daemon is shutting down"))

    # -- operations (run on the loop thread through call()) ----------------------------

    def status(self) -> dict[str, Any]:
        last = self.reporter.last
        return dict(last) if last is not None else {"state": self.rig.behaviour.state.value}

    def pause(self) -> dict[str, Any]:
        self.rig.loop.paused = True
        self.rig.head.stop()
        self._event("paused")
        return {"paused": True}

    def resume(self) -> dict[str, Any]:
        from foveate.daemon.core.loop import FaultCause

        if self.rig.loop.fault_kind is FaultCause.ALERT and hasattr(self.rig.head, "faults"):
            self._clear_alert()
        if self._resume_clears_fault and self.link is not None and self.link.link.connected:
            self._after_reconnect()
        if self._torque_off:
            self.rig.head.torque(True)  # holds where it is (goal = present position)
            self._torque_off = False
        self.rig.loop.paused = False
        self._event("resumed")
        return {"paused": False}

    def set_controller(self, name: str) -> dict[str, Any]:
        rig = self.rig
        if name == "oracle" and rig.truth is None:
            raise CommandError("'oracle' needs the true target: simulated rigs only")
        try:
            ctrl = rig.make_controller(name)
        except ValueError as exc:
            raise CommandError(str(exc)) from exc
        rig.controller = rig.loop.controller = ctrl
        rig.behaviour.cfg = dataclasses.replace(rig.behaviour.cfg, saccades=ctrl.saccades)
        self.reporter.controller = name
        self._event("controller", controller=name)
        return {"controller": name}

    def set_desired(
        self,
        u_px: float | None = None,
        v_px: float | None = None,
        x: float | None = None,
        y: float | None = None,
    ) -> dict[str, Any]:
        cam = self.rig.camera
        if u_px is not None and v_px is not None and x is None and y is None:
            px = np.array([u_px, v_px], dtype=float)
            w, h = self.cfg.camera.width_px, self.cfg.camera.height_px
            if not (0 <= px[0] < w and 0 <= px[1] < h):
                raise CommandError(f"desired point {px.tolist()} is outside the {w}x{h} image")
            norm = cam.to_normalized(px)
        elif x is not None and y is not None and u_px is None and v_px is None:
            norm = np.array([x, y], dtype=float)
            px = cam.to_pixels(norm)
        else:
            raise CommandError("give either u_px and v_px (pixels) or x and y (normalized)")
        if not np.all(np.isfinite(norm)) or not np.all(np.isfinite(px)):
            raise CommandError("the desired point must be finite")
        self.rig.loop.x_d = norm
        self.rig.desired_px = px
        self.reporter.desired_px = px
        self._event("desired", desired_px=px.tolist())
        return {"desired_px": px.tolist(), "desired_norm": norm.tolist()}

    def look_at(self, u_px: float, v_px: float, frame_seq: int | None = None) -> dict[str, Any]:
        """Pause tracking and make the exact saccade (Table 6) that brings the ray of pixel
        ``(u_px, v_px)`` — of the full-resolution frame as captured, distorted — onto the
        desired point, using the head pose at the exposure of frame ``frame_seq`` (default:
        the newest pose). SACCADE, then IDLE until ``resume``."""
        rig, loop = self.rig, self.rig.loop
        state = rig.behaviour.state
        if state is State.FAULT:
            raise CommandError("the head is in FAULT: clear it first (reboot_servo), then look")
        if state is State.STOPPED:
            raise CommandError("the daemon is stopping: look_at refused")
        w, h = self.cfg.camera.width_px, self.cfg.camera.height_px
        px = np.array([u_px, v_px], dtype=float)
        if not np.all(np.isfinite(px)) or not (0 <= px[0] < w and 0 <= px[1] < h):
            raise CommandError(f"look_at point {px.tolist()} is outside the {w}x{h} image")
        if frame_seq is None:
            t_exp = loop.history.newest_s
            if t_exp is None:
                raise CommandError("no head pose read yet: look_at refused")
        else:
            t_frame = rig.perception.capture_time(int(frame_seq))
            span = rig.perception.seq_span()
            if t_frame is None:
                if span is not None and frame_seq > span[1]:
                    raise CommandError(
                        f"frame_seq {frame_seq} has not been captured yet (newest {span[1]})"
                    )
                raise CommandError(
                    f"frame_seq {frame_seq} is older than the pose history "
                    f"(oldest frame remembered: {None if span is None else span[0]})"
                )
            t_exp = t_frame
        pose = loop.history.at(t_exp)
        if pose is None:
            oldest = loop.history.oldest_s
            age = None if oldest is None else loop.clock.now_s() - oldest
            raise CommandError(
                f"frame_seq {frame_seq} is older than the pose history "
                f"({age if age is None else round(age, 3)} s kept)"
            )
        q_exp = pose[0]
        q_now = loop.history.held(loop.clock.now_s())
        try:
            x = np.asarray(rig.camera.to_normalized(px), dtype=float)
            omega = loop.kin.target_angles(x, q_exp)
            goal = loop.kin.pose_for(omega, q_now, loop.x_d)
        except ValueError as exc:
            raise CommandError(f"no saccade for that point: {exc}") from exc
        if not np.all(np.isfinite(goal)):
            raise CommandError("no saccade for that point: the exact law has no solution there")
        command = loop.look_at(goal)
        result = {
            "u_px": float(px[0]),
            "v_px": float(px[1]),
            "frame_seq": frame_seq,
            "q_exposure_rad": np.asarray(q_exp).tolist(),
            "omega_rad": np.asarray(omega).tolist(),
            "goal_rad": np.asarray(goal).tolist(),
            "q_rad": command["q_rad"],
            "clamped": command["clamped"],
            "paused": True,
        }
        self._event("look_at", **result)
        return result

    def home(self) -> dict[str, Any]:
        if self.rig.behaviour.state is State.FAULT:
            raise CommandError("the head is in FAULT: clear it first (reboot_servo)")
        rep = self.rig.head.command_position(self.rig.loop.s.home_rad)
        self.rig.loop.paused = True
        self._event("home")
        return {"q_rad": rep.sent.tolist(), "paused": True}

    def torque_off(self) -> dict[str, Any]:
        self.rig.loop.paused = True
        self.rig.head.torque(False)
        self._torque_off = True
        self._event("torque_off")
        return {"torque": False, "paused": True}

    def reboot_servo(self, servo_id: int) -> dict[str, Any]:
        head = self.rig.head
        if servo_id not in head.ids:
            raise CommandError(f"servo id {servo_id} is not part of this head ({head.ids})")
        head.reboot(servo_id)
        self.rig.loop.clear_fault()
        self._event("reboot", id=servo_id)
        return {"rebooted": servo_id, "faults": [f"{i}:{f.value}" for i, f in head.faults()]}

    def set_limits(
        self,
        axis: str,
        min_deg: float | None = None,
        max_deg: float | None = None,
        max_velocity_deg_s: float | None = None,
    ) -> dict[str, Any]:
        head = self.rig.head
        names = [a.cfg.name for a in head.axes]
        if axis not in names:
            raise CommandError(f"unknown axis {axis!r}; axes: {names}")
        i = names.index(axis)
        bounds = self.cfg.axes[i]
        ax = head.axes[i].cfg
        lo = math.degrees(ax.min_rad) if min_deg is None else float(min_deg)
        hi = math.degrees(ax.max_rad) if max_deg is None else float(max_deg)
        vmax = (
            math.degrees(ax.max_velocity_rad_s)
            if max_velocity_deg_s is None
            else float(max_velocity_deg_s)
        )
        if not (bounds.min_deg <= lo < hi <= bounds.max_deg):
            raise CommandError(
                f"{axis}: limits must satisfy {bounds.min_deg} <= min_deg < max_deg <= "
                f"{bounds.max_deg} (the configured bounds), got [{lo}, {hi}]"
            )
        if not 0 < vmax <= bounds.max_velocity_deg_s:
            raise CommandError(
                f"{axis}: max_velocity_deg_s must be in (0, {bounds.max_velocity_deg_s}]"
            )
        head.axes[i].cfg = dataclasses.replace(
            ax,
            min_rad=math.radians(lo),
            max_rad=math.radians(hi),
            max_velocity_rad_s=math.radians(vmax),
        )
        self._event("limits", axis=axis, min_deg=lo, max_deg=hi, max_velocity_deg_s=vmax)
        return {"axis": axis, "min_deg": lo, "max_deg": hi, "max_velocity_deg_s": vmax}

    def reload(self, path: str | None = None) -> dict[str, Any]:
        """Re-read the config; apply what can change while running (tracking, estimator,
        status rate); refuse a bad file or a change that needs a restart."""
        source = path or self.config_path
        if source is None:
            raise CommandError("no config file to reload (started with the built-in default)")
        try:
            new = load(source)
        except ConfigError as exc:
            raise CommandError(f"config rejected, the old one keeps running: {exc}") from exc
        live = ("tracking", "estimator")
        restart = [
            f.name
            for f in dataclasses.fields(Config)
            if f.name not in live + ("status",)
            and getattr(new, f.name) != getattr(self.cfg, f.name)
        ]
        if restart:
            raise CommandError(
                f"config rejected, the old one keeps running: changing {', '.join(restart)} "
                "needs a restart"
            )
        old = self.cfg
        self.cfg = new
        try:
            self._apply_live(new)
        except BaseException as exc:
            self.cfg = old
            self._apply_live(old)
            if isinstance(exc, CommandError):
                raise
            raise CommandError(f"config rejected, the old one keeps running: {exc}") from exc
        self._event("reload", path=str(source))
        if self.recorder is not None and self.recorder.active:
            from foveate.daemon.io.recorder import Topic

            self.recorder.message(
                Topic.CONFIG,
                self.rig.clock.now_s(),
                {"reason": "reload", "config": config_dict(new)},
            )
        return {"reloaded": str(source)}

    def _apply_live(self, cfg: Config) -> None:
        """Apply the keys that may change while running: tracking, estimator, status rate."""
        rig = self.rig
        try:
            rig.apply(cfg)
        except ValueError as exc:
            raise CommandError(f"config rejected, the old one keeps running: {exc}") from exc
        self.reporter.controller = cfg.tracking.controller
        self.reporter.desired_px = rig.desired_px
        self.reporter.period_s = 1.0 / cfg.status.rate_hz
        self.reporter.snapshot_s = cfg.status.snapshot_s
        self._event("controller", controller=cfg.tracking.controller)
        self._event("desired", desired_px=rig.desired_px.tolist())

    def _event(self, kind: str, **fields: Any) -> None:
        if self.reporter is not None:
            self.reporter.publish_event(kind, **fields)
        log.info("%s %s", kind, fields or "")


def config_dict(cfg: Config) -> dict[str, Any]:
    """The effective configuration as a JSON-ready dict (enums as their values)."""
    from foveate.daemon.io.recorder import jsonable

    out: dict[str, Any] = jsonable(dataclasses.asdict(cfg))
    return out
