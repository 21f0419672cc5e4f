"""Frames in, observations out: the camera and the detector, off the control loop.

On the real clock a thread waits for frames and runs the detector, keeping only the
newest result; the loop takes it without waiting. On a simulated clock the loop polls
synchronously, so that a run is deterministic. Either way a frame is used at most once,
frames whose sequence number does not advance (a frozen or repeating camera) and frames
stamped earlier than one already used are discarded and counted.

On the real clock the detector is normally a
:class:`~foveate.daemon.core.detection_process.ProcessDetector`: the thread here only
moves frames, and the detection runs in a process of its own, so that it never holds the
interpreter lock the loop thread needs at its deadlines. :meth:`Perception.start` and
:meth:`Perception.close` start and stop that process with the camera.

On the real clock the loop may also wait for a result instead of only for its deadline:
:meth:`Perception.wake_fd` is a file descriptor that becomes readable when a result not
yet taken is posted (:meth:`take` clears it), and :attr:`Perception.posted_s` is when it
was posted (see :mod:`foveate.daemon.core.tick_wait`).

Each result carries the frame's arrival time in the daemon (``t_arrival_s``,
``time.monotonic()``): the frame source's own stamp where it has one (``arrival_s(seq)``,
as :class:`~foveate.drivers.zmq_frames.ZmqFrameSource` has), else the time the source
handed the frame over.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from foveate.daemon.core.detection_process import DetectorProcessError, ProcessDetector
from foveate.drivers.interfaces import Detector, Frame, FrameSource, Observation

log = logging.getLogger(__name__)

#: Frames whose capture time is remembered by sequence number (for ``look_at frame_seq``).
RECENT_FRAMES = 512


@dataclass(frozen=True)
class FrameResult:
    """The outcome of one frame: its time and sequence number, and the target if seen."""

    t_capture_s: float
    seq: int
    observation: Observation | None
    detect_s: float  # detector run time (with the hand-over, for a detector process)
    t_arrival_s: float = math.nan  # monotonic time the frame reached the daemon


class Perception:
    """Runs a detector on a frame source; see the module docstring."""

    def __init__(self, source: FrameSource, detector: Detector, *, threaded: bool) -> None:
        self.source = source
        self.detector = detector
        self.threaded = threaded
        self._lock = threading.Lock()
        self._newest: FrameResult | None = None
        self._last_seq = -1
        self._last_t = float("-inf")
        self.frames = 0
        self.repeated = 0
        self.out_of_order = 0
        self.detector_errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._recent: deque[tuple[int, float]] = deque(maxlen=RECENT_FRAMES)
        #: Called with each detected frame and its observation, on the camera thread (the
        #: loop thread on a simulated clock): each must return at once (the preview
        #: stream and the recorder only hand the frame to their own threads).
        self.frame_hooks: list[Callable[[Frame, Observation | None], None]] = []
        self._arrival: Callable[[int], float | None] | None = getattr(source, "arrival_s", None)
        #: When the wake descriptor last became readable (``time.monotonic()``).
        self.posted_s = -math.inf
        self._wake: tuple[int, int] | None = None  # (read, write) ends of a pipe
        self._signalled = False  # a byte is in the pipe for a result not taken yet

    def wake_fd(self) -> int:
        """A descriptor that is readable while a posted result waits to be taken (made on
        the first call; for ``select``, never to be read by the caller)."""
        with self._lock:
            if self._wake is None:
                r, w = os.pipe()
                for fd in (r, w):
                    os.set_blocking(fd, False)
                self._wake = (r, w)
                if self._newest is not None:
                    self._signal()
            return self._wake[0]

    def _signal(self) -> None:
        """Make the wake descriptor readable, and say when (the lock held)."""
        if self._wake is not None and not self._signalled:
            self._signalled = True
            self.posted_s = time.monotonic()
            os.write(self._wake[1], b"\0")

    def capture_time(self, seq: int) -> float | None:
        """The capture time of recent frame ``seq`` (None if it is not remembered)."""
        with self._lock:
            for s, t in reversed(self._recent):
                if s == seq:
                    return t
                if s < seq:
                    return None
        return None

    def seq_span(self) -> tuple[int, int] | None:
        """The oldest and newest sequence numbers remembered (None before any frame)."""
        with self._lock:
            if not self._recent:
                return None
            return self._recent[0][0], self._recent[-1][0]

    @property
    def last_capture_s(self) -> float:
        """Capture time of the newest frame taken so far (``-inf`` before the first)."""
        return self._last_t

    def start(self) -> None:
        if isinstance(self.detector, ProcessDetector):
            try:
                self.detector.start()
            except DetectorProcessError as exc:
                if self.detector.fallback is None:
                    raise
                log.error("%s: detecting in the daemon's own process instead", exc)
                self.detector = self.detector.fallback
        try:
            self.source.start()
        except BaseException:
            self._close_detector()
            raise
        if self.threaded and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="perception", daemon=True)
            self._thread.start()

    def close(self) -> None:
        self._stop.set()
        try:
            self._close_detector()  # a frame in flight ends at once
            if self._thread is not None:
                self._thread.join(timeout=2.0)
                self._thread = None
        finally:
            self.source.close()
            with self._lock:
                wake, self._wake = self._wake, None
                self._signalled = False
            for fd in wake or ():
                os.close(fd)

    def _close_detector(self) -> None:
        if isinstance(self.detector, ProcessDetector):
            self.detector.close()

    def _process(self, timeout_s: float) -> FrameResult | None:
        frame = self.source.latest(timeout_s)
        if frame is None:
            return None
        t_arrival_s = time.monotonic()
        if self._arrival is not None:
            t_arrival_s = self._arrival(frame.seq) or t_arrival_s
        if frame.seq <= self._last_seq:
            self.repeated += 1
            return None
        if frame.t_capture_s <= self._last_t:
            self.out_of_order += 1
            self._last_seq = frame.seq
            return None
        self._last_seq = frame.seq
        self._last_t = frame.t_capture_s
        self.frames += 1
        t0 = time.perf_counter()
        try:
            obs = self.detector.detect(frame)
        except Exception as exc:  # noqa: BLE001 - a detector bug must not stop tracking
            if self._stop.is_set():
                return None  # closing: the detector process ended mid-frame
            self.detector_errors += 1
            log.warning("detector failed on frame %d: %s", frame.seq, exc)
            obs = None
        detect_s = time.perf_counter() - t0
        res = FrameResult(frame.t_capture_s, frame.seq, obs, detect_s, t_arrival_s)
        with self._lock:
            self._recent.append((frame.seq, frame.t_capture_s))
            if self.threaded:  # posted before the hooks run: the loop may be waiting for it
                self._newest = res
                self._signal()
        for hook in self.frame_hooks:
            try:
                hook(frame, obs)
            except Exception as exc:  # noqa: BLE001 - a hook must not stop tracking
                log.warning("frame hook failed on frame %d: %s", frame.seq, exc)
        return res

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._process(0.1)  # posts its result
            except Exception as exc:  # noqa: BLE001 - keep the camera thread alive
                log.warning("camera: %s", exc)
                self._stop.wait(0.1)

    def take(self) -> FrameResult | None:
        """The newest frame result not taken before, or None."""
        if not self.threaded:
            return self._process(0.0)
        with self._lock:
            res, self._newest = self._newest, None
            if self._signalled:
                self._signalled = False
                assert self._wake is not None
                with contextlib.suppress(BlockingIOError):
                    os.read(self._wake[0], 64)
        return res
