"""Recording a run as MCAP, off the loop thread.

The loop thread (and the perception and command threads) only *enqueue*: a tuple on a
bounded queue, never waiting for the disk; when the queue is full the message is dropped
and counted (:attr:`Recorder.dropped`, ``record.dropped`` in the status). A writer thread,
woken by the loop's ticks (its work then runs while the loop sleeps), turns the queued
items into JSON and writes them into a chunked MCAP file, closing a chunk at least every
:data:`FLUSH_S` so that a file whose writer was killed (SIGKILL, power loss) is readable
with ``mcap``'s ``NonSeekingReader`` up to the last flushed chunk. Frames are encoded as
JPEG by a second thread at a lower priority (``record.encoder_nice``), which hands the
bytes to the writer through the same queue.

Topics: ``/foveate/tick``, ``/foveate/detection``, ``/foveate/camera/compressed``
(``foxglove.CompressedImage``), ``/foveate/status``, ``/foveate/event``,
``/foveate/command``, ``/foveate/config``, ``/foveate/state``. Every file starts with the
configuration and the loop's state, so that a replay can start from any file (see
:mod:`foveate.daemon.core.loop_state`).

Errors that happen in the writer (disk full, below ``record.min_free_mb``, the directory
gone) stop the recording, never the daemon: :meth:`Recorder.take_stop_reason` hands the
reason to the loop thread, which publishes the event.
"""

from __future__ import annotations

import base64
import contextlib
import enum
import json
import logging
import math
import os
import queue
import shutil
import threading
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from foveate.control.errors import FoveateError
from foveate.daemon.config.schema import ChunkCompression, RecordSection
from foveate.daemon.core.loop import TickRecord
from foveate.drivers.interfaces import Frame, Observation

log = logging.getLogger(__name__)

#: A chunk is closed and flushed to the OS at least this often, seconds.
FLUSH_S = 0.5
#: The writer thread drains the queue this often, seconds (0: wake for every message).
#: Waking once per message (~300/s) cost more CPU, in thread switches and GIL hand-overs
#: with the loop thread, than writing the messages did. The drain is started by the first
#: tick this long after the last one (see :meth:`Recorder.tick`), so that the writer's
#: Python work runs while the loop thread sleeps until its next deadline rather than at
#: a random moment, when the loop thread, waking, would wait for the interpreter.
BATCH_S = 0.05
#: Frames waiting for the JPEG thread at most (half a second at 15 frames/s): at its lower
#: priority it falls behind while the machine is overloaded (at a load average of 15 on
#: two cores, 34 messages were dropped in 40 s of recording with a queue of two frames).
FRAME_QUEUE = 8
#: How often the writer checks the free disk space, seconds.
FREE_CHECK_S = 1.0
#: The MCAP profile string of our files.
PROFILE = "foveate"


class Topic(enum.StrEnum):
    """The channels of a recording."""

    TICK = "/foveate/tick"
    DETECTION = "/foveate/detection"
    CAMERA = "/foveate/camera/compressed"
    STATUS = "/foveate/status"
    EVENT = "/foveate/event"
    COMMAND = "/foveate/command"
    CONFIG = "/foveate/config"
    STATE = "/foveate/state"


#: The JSON Schema name of each topic.
SCHEMA_NAMES: dict[Topic, str] = {
    Topic.TICK: "foveate.tick/1",
    Topic.DETECTION: "foveate.detection/1",
    Topic.CAMERA: "foxglove.CompressedImage",
    Topic.STATUS: "foveate.status/1",
    Topic.EVENT: "foveate.event/1",
    Topic.COMMAND: "foveate.command/1",
    Topic.CONFIG: "foveate.config/1",
    Topic.STATE: "foveate.loop_state/1",
}


class RecordPathError(FoveateError, OSError):
    """A recording cannot be created there (name refused, directory missing or read-only)."""


def schemas() -> dict[str, Any]:
    """The JSON Schemas of the recording's channels, by schema name."""
    from foveate.daemon.io.status import schema as status_schema

    text = resources.files("foveate.daemon.io").joinpath("record.schema.json").read_text("utf-8")
    out: dict[str, Any] = json.loads(text)
    out["foveate.status/1"] = status_schema()
    return out


def default_dir() -> Path:
    """The service's state directory: ``$STATE_DIRECTORY`` (systemd), else
    ``$XDG_STATE_HOME/foveate`` or ``~/.local/state/foveate``."""
    state = os.environ.get("STATE_DIRECTORY")
    if state:
        return Path(state.split(":")[0])
    xdg = os.environ.get("XDG_STATE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".local" / "state") / "foveate"


def resolve_name(base_dir: Path, name: str, *, when: float | None = None) -> Path:
    """``name`` (a strftime pattern, relative) under ``base_dir``; absolute paths and
    ``..`` are refused with :class:`RecordPathError`."""
    if not name or name.startswith(("/", "~")) or os.path.isabs(name):
        raise RecordPathError(f"recording name {name!r}: give a name relative to {base_dir}")
    if ".." in Path(name).parts:
        raise RecordPathError(f"recording name {name!r}: '..' is not allowed")
    expanded = time.strftime(name, time.localtime(when))
    if not expanded.endswith(".mcap"):
        expanded += ".mcap"
    return base_dir / expanded


def check_new_file(path: str | Path) -> None:
    """Raise :class:`RecordPathError` unless a recording can be created at ``path``."""
    p = Path(path)
    if p.suffix != ".mcap":
        raise RecordPathError(f"{p}: a recording's name ends in .mcap")
    if not p.parent.is_dir():
        raise RecordPathError(
            f"{p}: the directory {p.parent} does not exist (or is not a directory)"
        )
    if p.exists():
        raise RecordPathError(f"{p}: the file exists already")
    if not os.access(p.parent, os.W_OK):  # also EROFS: a read-only file system, even for root
        raise RecordPathError(f"{p}: the directory {p.parent} is not writable")


def jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return [jsonable(x) for x in v.tolist()]
    if isinstance(v, np.generic):
        return jsonable(v.item())
    if isinstance(v, enum.Enum):
        return v.value if isinstance(v.value, str) else v.name
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [jsonable(x) for x in v]
    return v


_ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def _dumps(payload: Any) -> bytes:
    """Compact JSON of ``payload``: numpy arrays and scalars as lists and numbers,
    non-finite floats as null (orjson does both; :func:`jsonable` is the fallback for what
    it refuses, such as a non-contiguous array)."""
    try:
        return orjson.dumps(payload, option=_ORJSON_OPTIONS)
    except TypeError:
        return orjson.dumps(jsonable(payload))


def recorder_options(section: RecordSection) -> dict[str, Any]:
    """The :class:`Recorder` keyword arguments of a ``[record]`` section."""
    return {
        "frames": section.frames,
        "frame_fps": section.frame_fps,
        "jpeg_quality": section.jpeg_quality,
        "frame_max_width_px": section.frame_max_width_px,
        "compression": section.compression,
        "rotate_mb": section.rotate_mb,
        "rotate_s": section.rotate_s,
        "min_free_mb": section.min_free_mb,
        "queue_size": section.queue_size,
        "encoder_nice": section.encoder_nice,
    }


def _obs(obs: Any) -> dict[str, Any] | None:
    if obs is None:
        return None
    return {
        "centroid_px": obs.centroid_px,
        "x_norm": obs.x_norm,
        "size_px": float(obs.size_px),
        "confidence": float(obs.confidence),
        "t_capture_s": float(obs.t_capture_s),
        "seq": int(obs.seq),
    }


def tick_message(rec: TickRecord) -> dict[str, Any]:
    """The ``/foveate/tick`` payload of one tick."""
    head = rec.head
    frame = rec.frame
    est = rec.estimate
    return {
        "t_s": rec.t_s,
        "state": rec.state.name,
        "action": rec.action.name,
        "paused": rec.paused,
        "lateness_s": rec.lateness_s,
        "head": None
        if head is None
        else {
            "t_s": head.t_s,
            "positions_rad": head.positions_rad,
            "velocities_rad_s": head.velocities_rad_s,
            "fresh": head.fresh,
            "alert": head.alert,
            "error": head.error,
        },
        "command": rec.command,
        "frame": None
        if frame is None
        else {
            "t_capture_s": frame.t_capture_s,
            "seq": frame.seq,
            "detect_s": frame.detect_s,
            "observation": _obs(frame.observation),
        },
        "estimate": None
        if est is None
        else {"t_s": est.t_s, "omega_rad": est.omega, "omega_dot_rad_s": est.omega_dot},
        "observation_px": rec.observation_px,
    }


class Recorder:
    """One recording: a chain of MCAP files (rotated by size or time) and its writer thread.

    ``snapshot_fn`` (the loop's state) and ``config_fn`` (the effective configuration) are
    called on the loop thread, at the start and at each rotation. With ``block=True`` (a
    simulated clock: nothing real-time to protect) a full queue makes the caller wait
    instead of dropping, and the writer drains on a timer.

    ``batch_s``: how often the writer drains its queue (0: for every message);
    ``tick_wake``: that drain is started by :meth:`tick` (else by a timer);
    ``encoder_nice``: the JPEG thread's nice value; ``writer_nice``: the writer thread's
    (0, the loop's priority, by default: it holds the interpreter lock, and lowered it
    would be preempted holding it).
    """

    def __init__(
        self,
        path: Path,
        *,
        snapshot_fn: Callable[[], dict[str, Any]],
        config_fn: Callable[[], dict[str, Any]],
        frames: bool = True,
        frame_fps: float = 15.0,
        jpeg_quality: int = 80,
        frame_max_width_px: int = 0,
        compression: ChunkCompression = ChunkCompression.ZSTD,
        rotate_mb: float = 0.0,
        rotate_s: float = 0.0,
        min_free_mb: float = 0.0,
        queue_size: int = 4096,
        block: bool = False,
        batch_s: float = BATCH_S,
        writer_nice: int = 0,
        tick_wake: bool = True,
        encoder_nice: int = 10,
    ) -> None:
        self.path = Path(path)
        self.snapshot_fn = snapshot_fn
        self.config_fn = config_fn
        self.frames = frames
        self.frame_period_s = 1.0 / frame_fps
        self.jpeg_quality = int(jpeg_quality)
        self.frame_max_width_px = int(frame_max_width_px)
        self.compression = ChunkCompression(compression)
        #: CPU time of the writer thread, seconds (set when it ends).
        self.writer_cpu_s = 0.0
        #: The writer thread's CPU time by kind of work, ``{kind: [count, total_s, max_s]}``
        #: (``tick``, ``json``, ``frame_encode``: JPEG, the interpreter released;
        #: ``frame_pack``: base64, JSON and the MCAP record, the interpreter held;
        #: ``flush``: closing a chunk). ``max_s`` bounds how long one step held the
        #: interpreter when the step does not release it.
        self.cpu_by_kind: dict[str, list[float]] = {}
        #: When a list (benches), the writer appends ``(start, end)`` (``time.monotonic``)
        #: of every drain of the queue: the spans in which it runs Python.
        self.drain_log: list[tuple[float, float]] | None = None
        self.rotate_bytes = int(rotate_mb * 1e6)
        self.rotate_s = float(rotate_s)
        self.min_free_bytes = int(min_free_mb * 1e6)
        self.block = block
        self.batch_s = float(batch_s)
        self.writer_nice = int(writer_nice)
        self.encoder_nice = int(encoder_nice)
        #: Frames waiting for the JPEG encoder thread; beyond, dropped and counted.
        self._frames_q: queue.Queue[Frame | None] = queue.Queue(maxsize=FRAME_QUEUE)
        self._encoder: threading.Thread | None = None
        #: CPU time of the encoder thread, seconds (set when it ends).
        self.encoder_cpu_s = 0.0
        # (a blocking queue is drained on a timer: a tick waiting on it cannot wake the writer)
        self.tick_wake = bool(tick_wake) and self.batch_s > 0 and not block
        self._kick = threading.Event()
        self._next_kick_s = -math.inf
        self._q: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize=queue_size)
        self.dropped = 0
        self.written = 0
        self.files: list[Path] = []
        self.bytes_in_file = 0
        self.active = False
        self._stop_reason: str | None = None
        self._reported = False
        self._next_frame_s = -math.inf
        self._file_t0_s: float | None = None
        self._thread: threading.Thread | None = None
        self._writer: Any = None
        self._stream: Any = None
        self._channels: dict[Topic, int] = {}

    # -- life cycle (caller's thread) -------------------------------------------------

    def start(self, t_s: float) -> None:
        """Create the first file (raises :class:`RecordPathError` naming it) and start the
        writer thread. Call on the loop thread (it takes the first state snapshot)."""
        self._open(self.path)  # errors here reach the caller: nothing was started
        self.active = True
        self._file_t0_s = t_s
        self._head_of_file(t_s, "start")
        self._thread = threading.Thread(target=self._run, name="foveate-recorder", daemon=True)
        self._thread.start()
        if self.frames:
            self._encoder = threading.Thread(
                target=self._run_encoder, name="foveate-recorder-jpeg", daemon=True
            )
            self._encoder.start()

    def stop(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """Write what is queued, finish the file (footer, index) and stop the thread."""
        self._stop_encoder(timeout_s)
        if self.active:
            self._put(("stop",), force=True)
            self._kick.set()
        self.active = False
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            if self._thread.is_alive():
                log.error("recorder thread did not finish within %.1f s", timeout_s)
            self._thread = None
        self._finish()
        return self.summary()

    def summary(self) -> dict[str, Any]:
        return {
            "files": [str(p) for p in self.files],
            "written": self.written,
            "dropped": self.dropped,
            "active": self.active,
        }

    def take_stop_reason(self) -> str | None:
        """Once, the reason the writer stopped by itself (disk full, ...), else None."""
        if self._stop_reason is not None and not self._reported:
            self._reported = True
            return self._stop_reason
        return None

    # -- feeding (any thread; never waits unless ``block``) ----------------------------

    def _put(self, item: tuple[Any, ...], *, force: bool = False) -> None:
        if not self.active and not force:
            return
        try:
            if self.block or force:
                self._q.put(item, timeout=5.0)
            else:
                self._q.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def tick(self, rec: TickRecord, pose: tuple[Any, Any] | None) -> None:
        """One tick (loop thread); ``pose`` is the head pose at the frame's exposure."""
        if not self.active:
            return
        self._maybe_rotate(rec.t_s)
        self._put(("tick", rec, pose))
        if self.tick_wake and rec.t_s >= self._next_kick_s:
            self._next_kick_s = rec.t_s + self.batch_s
            self._kick.set()

    def frame(self, frame: Frame, observation: Observation | None = None) -> None:
        """A camera frame (perception thread; a perception frame hook); decimated to
        ``frame_fps``. The observation is recorded with the tick that uses it."""
        if not self.active or not self.frames:
            return
        t = frame.t_capture_s
        if t + 1e-9 < self._next_frame_s:
            return
        self._next_frame_s = max(self._next_frame_s + self.frame_period_s, t)
        try:
            if self.block:
                self._frames_q.put(frame, timeout=5.0)
            else:
                self._frames_q.put_nowait(frame)
        except queue.Full:
            self.dropped += 1

    def message(self, topic: Topic, t_s: float, payload: dict[str, Any]) -> None:
        """A JSON message on ``topic`` (status, event, command, config)."""
        self._put(("json", topic, t_s, payload))

    def _head_of_file(self, t_s: float, reason: str) -> None:
        self._put(("json", Topic.CONFIG, t_s, {"reason": reason, "config": self.config_fn()}))
        self._put(("json", Topic.STATE, t_s, self.snapshot_fn()))

    def _maybe_rotate(self, t_s: float) -> None:
        by_time = (
            self.rotate_s > 0
            and self._file_t0_s is not None
            and t_s - self._file_t0_s >= self.rotate_s
        )
        by_size = self.rotate_bytes > 0 and self.bytes_in_file >= self.rotate_bytes
        if not (by_time or by_size):
            return
        self._file_t0_s = t_s
        self.bytes_in_file = 0
        self._put(("rotate",))
        self._head_of_file(t_s, "rotation")

    # -- the writer thread --------------------------------------------------------------

    def _open(self, path: Path) -> None:
        from mcap.writer import CompressionType, Writer

        if not path.parent.is_dir():
            raise RecordPathError(
                f"{path}: the directory {path.parent} does not exist (or is not a directory)"
            )
        try:
            stream = open(path, "xb")  # noqa: SIM115 - closed in _finish
        except FileExistsError as exc:
            raise RecordPathError(f"{path}: the file exists already") from exc
        except OSError as exc:
            raise RecordPathError(
                f"{path}: cannot create the recording in the directory {path.parent}: "
                f"{exc.strerror}"
            ) from exc
        try:
            kind = {
                ChunkCompression.ZSTD: CompressionType.ZSTD,
                ChunkCompression.LZ4: CompressionType.LZ4,
                ChunkCompression.NONE: CompressionType.NONE,
            }[self.compression]
            writer = Writer(stream, chunk_size=256 * 1024, compression=kind)
            writer.start(profile=PROFILE, library="foveate")
            all_schemas = schemas()
            self._channels = {}
            for topic, name in SCHEMA_NAMES.items():
                sid = writer.register_schema(
                    name=name, encoding="jsonschema", data=json.dumps(all_schemas[name]).encode()
                )
                self._channels[topic] = writer.register_channel(
                    topic=topic.value, message_encoding="json", schema_id=sid
                )
            writer.flush()
        except OSError as exc:
            stream.close()
            raise RecordPathError(f"{path}: cannot write the recording: {exc.strerror}") from exc
        self._writer, self._stream = writer, stream
        self.files.append(path)
        self.bytes_in_file = 0
        log.info("recording to %s", path)

    def _finish(self) -> None:
        writer, stream = self._writer, self._stream
        self._writer = self._stream = None
        if writer is None:
            return
        try:
            writer.finish()
        except (OSError, ValueError) as exc:
            log.warning("recording %s not finished cleanly: %s", self.files[-1], exc)
        finally:
            try:
                stream.close()
            except OSError as exc:
                log.warning("closing %s: %s", self.files[-1], exc)

    def _next_path(self) -> Path:
        stem, n = self.path.stem, len(self.files)
        return self.path.with_name(f"{stem}.{n:03d}{self.path.suffix}")

    def _run(self) -> None:
        if self.writer_nice > 0:
            from foveate.daemon.io.status import _renice

            _renice(threading.get_native_id(), self.writer_nice)
        try:
            self._loop()
        finally:
            self.writer_cpu_s = time.thread_time()

    def _loop(self) -> None:
        last_flush = last_free = time.monotonic()
        try:
            while True:
                items = self._take()
                t_drain = time.monotonic()
                for item in items:
                    if item[0] == "stop":
                        return
                    self._write(item)
                now = time.monotonic()
                if now - last_flush >= FLUSH_S and self._writer is not None:
                    cpu0 = time.thread_time()
                    self._writer.flush()
                    self._account("flush", cpu0)
                    self.bytes_in_file = self._stream.tell()
                    last_flush = now
                if self.min_free_bytes and now - last_free >= FREE_CHECK_S:
                    last_free = now
                    free = shutil.disk_usage(self.path.parent).free
                    if free < self.min_free_bytes:
                        self._fail(
                            f"{free / 1e6:.0f} MB free on {self.path.parent}, below "
                            f"record.min_free_mb = {self.min_free_bytes / 1e6:g}"
                        )
                        return
                if self.drain_log is not None and items:
                    self.drain_log.append((t_drain, time.monotonic()))
        except OSError as exc:
            self._fail(f"writing {self.files[-1] if self.files else self.path}: {exc}")
        except Exception as exc:  # noqa: BLE001 - the recorder must never take the daemon down
            log.exception("recorder failed")
            self._fail(f"recorder failed: {exc!r}")

    def _take(self) -> list[tuple[Any, ...]]:
        """The next items: with batching, all that arrived during a :attr:`batch_s` sleep."""
        if self.batch_s <= 0:
            try:
                return [self._q.get(timeout=FLUSH_S / 2)]
            except queue.Empty:
                return []
        if self.tick_wake:
            # Woken by a tick (or, with no ticks, after a while: the loop stopped).
            self._kick.wait(timeout=4 * self.batch_s)
            self._kick.clear()
        else:
            time.sleep(self.batch_s)
        items: list[tuple[Any, ...]] = []
        try:
            while True:
                items.append(self._q.get_nowait())
        except queue.Empty:
            pass
        return items

    def _fail(self, reason: str) -> None:
        log.error("recording stopped: %s", reason)
        self._stop_reason = reason
        self.active = False
        with contextlib.suppress(queue.Full):
            self._frames_q.put_nowait(None)  # the encoder thread ends
        self._finish()
        while True:  # release anyone blocked on a full queue
            try:
                self._q.get_nowait()
            except queue.Empty:
                break

    def _add(self, topic: Topic, t_s: float, data: bytes, publish_s: float | None = None) -> None:
        t_ns = max(0, int(t_s * 1e9))
        p_ns = t_ns if publish_s is None else max(0, int(publish_s * 1e9))
        self._writer.add_message(
            channel_id=self._channels[topic], log_time=t_ns, data=data, publish_time=p_ns
        )
        self.written += 1

    def _account(self, kind: str, cpu0_s: float) -> float:
        now = time.thread_time()
        d = now - cpu0_s
        acc = self.cpu_by_kind.get(kind)
        if acc is None:
            self.cpu_by_kind[kind] = [1, d, d]
        else:
            acc[0] += 1
            acc[1] += d
            if d > acc[2]:
                acc[2] = d
        return now

    def _write(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        cpu0 = time.thread_time()
        try:
            self._write_item(kind, item)
        finally:
            self._account("frame_pack" if kind == "jpeg" else kind, cpu0)

    def _write_item(self, kind: str, item: tuple[Any, ...]) -> None:
        if kind == "rotate":
            self._finish()
            self._open(self._next_path())
        elif kind == "tick":
            rec, pose = item[1], item[2]
            self._add(Topic.TICK, rec.t_s, _dumps(tick_message(rec)))
            fr = rec.frame
            if fr is not None:
                det = {
                    "t_s": rec.t_s,
                    "t_capture_s": fr.t_capture_s,
                    "seq": fr.seq,
                    "detect_s": fr.detect_s,
                    "observation": _obs(fr.observation),
                    "pose_rad": None if pose is None else pose[0],
                    "pose_rate_rad_s": None if pose is None else pose[1],
                }
                self._add(Topic.DETECTION, rec.t_s, _dumps(det), fr.t_capture_s)
        elif kind == "jpeg":
            self._write_jpeg(item[1], item[2], item[3])
        elif kind == "json":
            _, topic, t_s, payload = item
            self._add(topic, t_s, _dumps(payload))

    # -- the JPEG encoder thread ----------------------------------------------------------

    def _stop_encoder(self, timeout_s: float) -> None:
        """End the encoder thread once it has handed on the frames it holds."""
        enc, self._encoder = self._encoder, None
        if enc is None:
            return
        with contextlib.suppress(queue.Full):
            self._frames_q.put(None, timeout=timeout_s)
        enc.join(timeout=timeout_s)
        if enc.is_alive():
            log.error("recorder's JPEG thread did not finish within %.1f s", timeout_s)

    def _run_encoder(self) -> None:
        """Encode queued frames as JPEG and queue them for the writer.

        Its own thread, at ``encoder_nice``: the encoding (most of a recording's CPU) runs
        with the interpreter released and, at a lower priority than the loop thread, does
        not keep the loop waiting for a core. The writer thread keeps the default priority:
        it holds the interpreter, and a thread preempted while holding it would keep the
        loop waiting for as long.
        """
        if self.encoder_nice > 0:
            from foveate.daemon.io.status import _renice

            _renice(threading.get_native_id(), self.encoder_nice)
        try:
            while True:
                frame = self._frames_q.get()
                if frame is None or self._stop_reason is not None:
                    return
                jpeg = self._encode(frame)
                if jpeg is not None:
                    self._put(("jpeg", frame.seq, frame.t_capture_s, jpeg))
        except Exception:  # noqa: BLE001 - the recorder must never take the daemon down
            log.exception("recorder's JPEG thread failed; frames are no longer recorded")
        finally:
            self.encoder_cpu_s = time.thread_time()

    def _encode(self, frame: Frame) -> bytes | None:
        import cv2

        cpu0 = time.thread_time()
        # Default 4:2:0 chroma: a third cheaper to encode than 4:4:4. The hue shift that JPEG
        # gives saturated colours is absorbed by replay's detector (``REDETECT_HUE_MARGIN``).
        image = frame.image
        w = image.shape[1]
        if 0 < self.frame_max_width_px < w:
            h = max(1, round(image.shape[0] * self.frame_max_width_px / w))
            image = cv2.resize(image, (self.frame_max_width_px, h), interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        self._account("frame_encode", cpu0)
        if not ok:
            log.warning("frame %d could not be encoded as JPEG", frame.seq)
            return None
        return bytes(buf.tobytes())

    def _write_jpeg(self, seq: int, t_capture_s: float, jpeg: bytes) -> None:
        t = max(0.0, t_capture_s)
        sec = int(t)
        msg = {
            "timestamp": {"sec": sec, "nsec": min(999_999_999, int(round((t - sec) * 1e9)))},
            "frame_id": f"camera/{seq}",
            "data": base64.b64encode(jpeg).decode("ascii"),
            "format": "jpeg",
        }
        self._add(Topic.CAMERA, t_capture_s, orjson.dumps(msg))
