"""The detector in a process of its own, frames handed over in shared memory.

A detector run on a thread of the daemon's own process shares the interpreter with the
loop thread: whatever part of its work holds the interpreter lock (numpy, the detector's
Python, OpenCV calls that keep the lock) delays the loop's wake-up at its deadline.
:class:`ProcessDetector` is a :class:`~foveate.drivers.interfaces.Detector` whose
:meth:`~ProcessDetector.detect` copies the frame into a slot of a shared-memory ring, hands
the slot to a child process over a pipe and waits for the observation with the lock
released; the detector itself runs only in the child.

- The ring has :data:`SLOTS` slots of one frame each, used in turn; it is made for the
  first frame's shape and dtype and made again (a new segment) when they change. The
  caller (the perception thread) keeps only the newest frame, so one frame is in flight
  at a time and none waits in a queue.
- The child's OpenCV uses one thread fewer than there are cores (:func:`cv_threads`),
  so that the detector never occupies every core when the loop thread wakes.
- The child is forked from a fork server (``multiprocessing`` ``forkserver``), started
  once per daemon process with the detectors imported, so starting a detector (or
  restarting one) costs milliseconds and no thread state of the daemon is copied.
- A failure of the detector on a frame comes back as :class:`DetectorProcessError` with
  the child's message (the caller counts it, as for a detector in a thread). A child that
  dies or hangs for :data:`DETECT_TIMEOUT_S` is killed; the next frame starts a new one
  (at most once per :data:`RESTART_BACKOFF_S`), and :attr:`ProcessDetector.restarts`
  counts them.
- :meth:`ProcessDetector.close` stops the child and unlinks every segment; a segment a
  crashed daemon leaves behind is unlinked by ``multiprocessing``'s resource tracker.
- As for any ``multiprocessing`` child, the program's main module must be importable
  without side effects (``if __name__ == "__main__":``); ``foveate`` and
  ``python -m foveate.daemon`` are.
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from multiprocessing import shared_memory
from multiprocessing.connection import Connection
from typing import Any

import cv2
import numpy as np

from foveate.control.errors import FoveateError
from foveate.drivers.interfaces import Detector, Frame, Observation
from foveate.drivers.scheduling import set_thread_slice_us

log = logging.getLogger(__name__)

#: Frame slots in the shared-memory ring.
SLOTS = 2
#: A detection taking longer than this means the child hangs: it is killed.
DETECT_TIMEOUT_S = 2.0
#: How long the child may take to start and build its detector.
START_TIMEOUT_S = 30.0
#: The least time between two starts of the child after a failure.
RESTART_BACKOFF_S = 1.0
#: How often a waiting :meth:`ProcessDetector.detect` checks for :meth:`close`.
_POLL_S = 0.05

_PRELOAD = ["foveate.daemon.core.detection_process", "foveate.drivers.detectors"]


class DetectorProcessError(FoveateError, RuntimeError):
    """The detector process failed on a frame, died, hung, or could not start."""


def _context() -> Any:
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(_PRELOAD)
    return ctx


def cv_threads() -> int:
    """OpenCV's worker threads in the child: one core is always left to the loop (a
    detector whose threads fill every core delays the loop's wake-up by milliseconds)."""
    return max(1, (os.cpu_count() or 2) - 1)


def _serve(conn: Connection, factory: Callable[[], Detector], slice_us: float = 0.0) -> None:
    """The child: build the detector, then detect the frames named on ``conn``."""
    cv2.setNumThreads(cv_threads())
    log.debug("detector process's scheduler slice: %s", set_thread_slice_us(slice_us))
    try:
        detector = factory()
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises it
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", None))
    segment: shared_memory.SharedMemory | None = None
    try:
        while True:
            try:
                msg = conn.recv()
            except EOFError:
                return  # the parent went away
            if msg is None:
                return
            name, offset, shape, dtype, t_capture_s, seq = msg
            try:
                if segment is None or segment.name != name:
                    if segment is not None:
                        segment.close()
                        segment = None
                    segment = shared_memory.SharedMemory(name=name)
                image = np.ndarray(shape, dtype=dtype, buffer=segment.buf, offset=offset)
                obs = detector.detect(Frame(image=image, t_capture_s=t_capture_s, seq=seq))
                del image
                conn.send(("ok", obs))
            except Exception as exc:  # noqa: BLE001 - a detector bug is the caller's to count
                conn.send(("fail", f"{type(exc).__name__}: {exc}"))
    finally:
        if segment is not None:
            segment.close()
        conn.close()


class _Ring:
    """:data:`SLOTS` frame slots of one shape and dtype in one shared-memory segment."""

    def __init__(self, shape: tuple[int, ...], dtype: np.dtype[Any]) -> None:
        self.shape, self.dtype = shape, dtype
        self.slot_bytes = int(math.prod(shape)) * dtype.itemsize
        size = max(1, self.slot_bytes * SLOTS)  # an empty image still needs a segment
        self.segment = shared_memory.SharedMemory(create=True, size=size)
        self.next = 0

    def fits(self, image: np.ndarray) -> bool:
        return image.shape == self.shape and image.dtype == self.dtype

    def put(self, image: np.ndarray) -> int:
        """Copy ``image`` into the next slot; returns the slot's byte offset."""
        offset = self.next * self.slot_bytes
        self.next = (self.next + 1) % SLOTS
        view: np.ndarray = np.ndarray(
            self.shape, dtype=self.dtype, buffer=self.segment.buf, offset=offset
        )
        np.copyto(view, image)
        del view
        return offset

    def release(self) -> None:
        self.segment.close()
        with contextlib.suppress(FileNotFoundError):
            self.segment.unlink()


class ProcessDetector:
    """A detector run in a child process; see the module docstring.

    ``factory()`` builds the detector in the child: it must be picklable (a module-level
    function, or a ``functools.partial`` of one with picklable arguments). ``fallback``
    is what :class:`~foveate.daemon.core.perception.Perception` runs instead when the
    child cannot start (say, a main module that cannot be imported again).
    """

    def __init__(
        self,
        factory: Callable[[], Detector],
        *,
        detect_timeout_s: float = DETECT_TIMEOUT_S,
        start_timeout_s: float = START_TIMEOUT_S,
        fallback: Detector | None = None,
        slice_us: float = 0.0,
    ) -> None:
        self.factory = factory
        #: The child's scheduler slice (:mod:`foveate.drivers.scheduling`; 0: the default).
        self.slice_us = slice_us
        #: The same detector in the daemon's own process, for when no child can start.
        self.fallback = fallback
        self.detect_timeout_s = detect_timeout_s
        self.start_timeout_s = start_timeout_s
        self.restarts = 0
        self._lock = threading.Lock()  # one frame in flight; close waits for it
        self._closing = threading.Event()
        self._proc: Any = None
        self._conn: Connection | None = None
        self._ring: _Ring | None = None
        self._retired: list[_Ring] = []
        self._next_start_s = -math.inf

    @property
    def pid(self) -> int | None:
        """The child's process id (None when none runs)."""
        return None if self._proc is None else int(self._proc.pid)

    @property
    def segments(self) -> list[str]:
        """The names of the shared-memory segments held now."""
        return [r.segment.name for r in (*self._retired, self._ring) if r is not None]

    def start(self) -> None:
        """Start the child and build its detector; raises :class:`DetectorProcessError`
        with the child's message if it cannot (idempotent)."""
        with self._lock:
            self._closing.clear()
            if self._proc is None:
                self._spawn()

    def _spawn(self) -> None:
        ctx = _context()
        parent, child = ctx.Pipe()
        proc = ctx.Process(
            target=_serve,
            args=(child, self.factory, self.slice_us),
            name="foveate-detector",
            daemon=True,
        )
        self._next_start_s = time.monotonic() + RESTART_BACKOFF_S
        proc.start()
        child.close()
        try:
            if not parent.poll(self.start_timeout_s):
                raise DetectorProcessError(
                    f"the detector process did not start within {self.start_timeout_s:g} s"
                )
            kind, detail = parent.recv()
        except (EOFError, OSError) as exc:
            proc.join(1.0)
            parent.close()
            raise DetectorProcessError(
                f"the detector process exited while starting (exit code {proc.exitcode})"
            ) from exc
        except DetectorProcessError:
            proc.kill()
            proc.join(1.0)
            parent.close()
            raise
        if kind != "ready":
            proc.join(1.0)
            parent.close()
            raise DetectorProcessError(f"the detector could not be built: {detail}")
        self._proc, self._conn = proc, parent
        log.info("detector process %d started", proc.pid)

    def detect(self, frame: Frame) -> Observation | None:
        """The child's detection of ``frame``; raises :class:`DetectorProcessError` when
        the child failed on it or is gone (a new child is started on a later frame)."""
        with self._lock:
            if self._closing.is_set():
                raise DetectorProcessError("the detector process is closed")
            if self._proc is None:
                if time.monotonic() < self._next_start_s:
                    raise DetectorProcessError("the detector process is restarting")
                self.restarts += 1
                self._spawn()
            assert self._conn is not None
            image = np.asarray(frame.image)  # copied into the slot whatever its strides
            if self._ring is None or not self._ring.fits(image):
                if self._ring is not None:
                    self._retired.append(self._ring)  # the child may still map it
                self._ring = _Ring(image.shape, image.dtype)
            offset = self._ring.put(image)
            msg = (
                self._ring.segment.name,
                offset,
                image.shape,
                image.dtype.str,
                frame.t_capture_s,
                frame.seq,
            )
            try:
                self._conn.send(msg)
                reply = self._wait()
            except (OSError, EOFError) as exc:
                self._kill(f"the detector process is gone ({exc})")
                raise DetectorProcessError(
                    f"the detector process died on frame {frame.seq}"
                ) from exc
            self._release_retired()
            kind, detail = reply
            if kind == "ok":
                obs: Observation | None = detail
                return obs
            raise DetectorProcessError(str(detail))

    def _wait(self) -> tuple[str, Any]:
        assert self._conn is not None
        deadline = time.monotonic() + self.detect_timeout_s
        while not self._conn.poll(_POLL_S):
            if self._closing.is_set():
                self._kill("closing")
                raise DetectorProcessError("the detector process was closed mid-frame")
            if time.monotonic() >= deadline:
                self._kill(f"no answer within {self.detect_timeout_s:g} s")
                raise DetectorProcessError(
                    f"the detector process hung for {self.detect_timeout_s:g} s: killed"
                )
        reply: tuple[str, Any] = self._conn.recv()
        return reply

    def _release_retired(self) -> None:
        for ring in self._retired:  # the child answered on the new ring: old ones are free
            ring.release()
        self._retired.clear()

    def _kill(self, why: str) -> None:
        proc, conn = self._proc, self._conn
        self._proc = self._conn = None
        if proc is None:
            return
        if why != "closing":
            log.error("detector process %d: %s", proc.pid, why)
        proc.kill()
        proc.join(2.0)
        if conn is not None:
            conn.close()

    def close(self) -> None:
        """Stop the child and unlink the shared memory (idempotent)."""
        self._closing.set()
        with self._lock:
            proc, conn = self._proc, self._conn
            self._proc = self._conn = None
            if proc is not None and conn is not None:
                with contextlib.suppress(OSError):
                    conn.send(None)
                proc.join(2.0)
                if proc.is_alive():
                    log.warning("detector process %d did not stop: killed", proc.pid)
                    proc.kill()
                    proc.join(2.0)
                conn.close()
            for ring in (*self._retired, self._ring):
                if ring is not None:
                    ring.release()
            self._retired.clear()
            self._ring = None

    def __repr__(self) -> str:
        return f"ProcessDetector(pid={self.pid}, restarts={self.restarts})"
