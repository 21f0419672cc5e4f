"""A :class:`~foveate.drivers.interfaces.FrameSource` on OpenCV's ``cv2.VideoCapture``.

:class:`OpenCVCamera` opens a V4L2 device (an index or a ``/dev/videoN`` path), a video
file, a GStreamer pipeline (any string containing ``!``) or a URL (``rtsp://…``,
``http://…``). A background thread grabs frames and keeps only the newest one:
:meth:`OpenCVCamera.latest` hands out the newest frame not returned before, so a slow
consumer sees gaps in ``Frame.seq`` and the ``dropped`` counter grows.

Timestamps are ``time.monotonic()`` taken right after ``grab()`` returns, minus
``latency_s`` (the delay from mid-exposure to the end of ``grab()``; measure it for your
camera). For video files ``clock="file"`` gives a synthetic clock instead: frame ``k``
is stamped ``t0 + k / fps`` with the file's frame rate.

When the device goes away (``grab()`` fails, the device file or video file is removed)
the thread releases it and reopens it with exponential backoff (``backoff_initial_s``
doubling to ``backoff_max_s``), logging one warning per outage and one message when the
source is back. Sequence numbers keep counting across reconnects.

With ``expect_size_px`` set, a frame of another size (a camera that came back from an
outage in another mode, another camera on the same node) is refused: it never reaches
:meth:`OpenCVCamera.latest`, one error naming both sizes is logged per episode, and
:attr:`OpenCVCamera.size_error` says so until a frame of the expected size arrives
(:class:`FrameSizeCheck`, shared with the ZeroMQ source).

Frames a device drops inside its driver (V4L2 buffer overruns) are invisible to OpenCV
and therefore to the counters here; ``dropped`` counts frames that reached this object
and were replaced by a newer one before anyone took them.
"""

from __future__ import annotations

import enum
import logging
import math
import os
import re
import sys
import threading
import time
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from foveate.control.errors import FoveateError
from foveate.drivers.interfaces import Frame

logger = logging.getLogger(__name__)

__all__ = ["CameraError", "FrameSizeCheck", "OpenCVCamera", "SourceKind"]

_URL_RE = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*://")
_CATCH_UP_LIMIT_S = 1.0
"""A paced playback that falls further behind its deadlines than this restarts its
schedule from now instead of bursting to catch up."""


class CameraError(FoveateError, ConnectionError):
    """A camera source that could not be opened (names the source)."""


class FrameSizeCheck:
    """Refuses frames whose size is not the expected ``(width_px, height_px)``.

    :meth:`accept` is called by a source's receiving thread for every frame; a refused
    frame is counted (:attr:`refused`) and the first one of an episode logs an error
    naming the source and both sizes. :attr:`error` holds that message until a frame of
    the expected size arrives. Thread-safe for one writer and any readers.
    """

    def __init__(self, source: str, expect_size_px: tuple[int, int] | None) -> None:
        if expect_size_px is not None:
            w, h = expect_size_px
            if isinstance(w, bool) or isinstance(h, bool) or int(w) <= 0 or int(h) <= 0:
                raise ValueError(
                    f"expect_size_px must be two positive ints, got {expect_size_px!r}"
                )
            expect_size_px = (int(w), int(h))
        self.source = source
        self.expect_size_px = expect_size_px
        self.refused = 0
        self.error: str | None = None

    def accept(self, width_px: int, height_px: int) -> bool:
        """True for a frame of the expected size (or when no size is expected)."""
        want = self.expect_size_px
        if want is None:
            return True
        if (width_px, height_px) == want:
            if self.error is not None:
                logger.info("camera %s: frames are %d×%d px again", self.source, *want)
                self.error = None
            return True
        self.refused += 1
        if self.error is None:
            self.error = (
                f"camera {self.source} delivers {width_px}×{height_px} px frames, expected "
                f"{want[0]}×{want[1]} px (the configured camera size, which its calibration "
                "is for); its frames are refused until the size is right"
            )
            logger.error("%s", self.error)
        return False


class SizeCheckedSource:
    """What a frame source with a :class:`FrameSizeCheck` (``_size``) reports of it."""

    _size: FrameSizeCheck

    @property
    def size_error(self) -> str | None:
        """Why frames are being refused (their size is not ``expect_size_px``), else None."""
        return self._size.error

    @property
    def refused(self) -> int:
        """Frames refused because their size was not ``expect_size_px``."""
        return self._size.refused


class SourceKind(enum.Enum):
    """What an :class:`OpenCVCamera` source string was recognised as."""

    DEVICE = "device"
    FILE = "file"
    GSTREAMER = "gstreamer"
    URL = "url"


class _End(enum.Enum):
    STOPPED = "stopped"
    ENDED = "ended"
    LOST = "lost"
    REWIND = "rewind"


def _classify(source: int | str | os.PathLike[str]) -> tuple[SourceKind, int | str, int]:
    """(kind, argument for VideoCapture, default apiPreference) of a source."""
    if isinstance(source, bool):
        raise ValueError(f"camera source must be an int, a path or a string, got {source!r}")
    linux = sys.platform.startswith("linux")
    if isinstance(source, int):
        if source < 0:
            raise ValueError(f"camera device index must be >= 0, got {source}")
        return SourceKind.DEVICE, source, cv2.CAP_V4L2 if linux else cv2.CAP_ANY
    text = os.fspath(source)
    if not text:
        raise ValueError("camera source must not be empty")
    if text.isdigit():
        return SourceKind.DEVICE, int(text), cv2.CAP_V4L2 if linux else cv2.CAP_ANY
    if "!" in text:
        return SourceKind.GSTREAMER, text, cv2.CAP_GSTREAMER
    if _URL_RE.match(text):
        return SourceKind.URL, text, cv2.CAP_ANY
    if text.startswith("/dev/"):
        return SourceKind.DEVICE, text, cv2.CAP_V4L2 if linux else cv2.CAP_ANY
    return SourceKind.FILE, text, cv2.CAP_ANY


class OpenCVCamera(SizeCheckedSource):
    """A camera (or video file) read by ``cv2.VideoCapture`` in a background thread.

    Parameters:
        source: device index, ``/dev/videoN``, video file path, GStreamer pipeline
            (contains ``!``; opened with ``cv2.CAP_GSTREAMER``) or URL.
        width_px, height_px, fps, exposure: requested device settings (``CAP_PROP_*``);
            ``exposure`` is in the backend's units (V4L2/UVC: 100 µs) and switches auto
            exposure off. What the device accepted is read back, logged and available
            as :attr:`settings`. Ignored for video files.
        fourcc: requested pixel format of a device, e.g. ``"MJPG"``.
        api_preference: override the ``cv2.CAP_*`` backend chosen from the source kind.
        latency_s: subtracted from the monotonic time taken after ``grab()``.
        clock: ``"monotonic"`` (default) or, for video files, ``"file"`` (synthetic
            timestamps ``t0 + k / fps``).
        loop: restart a video file at its end (otherwise the source ends: :meth:`latest`
            returns the last frame, then None, and :attr:`ended` becomes True).
        pace: play a video file at its frame rate with absolute deadlines; False reads as
            fast as possible.
        file_fps: frame rate to use when the file reports none (or to override it).
        wait_open_s: :meth:`start` waits this long for the source to open and raises
            :class:`CameraError` otherwise; 0 or None returns at once and keeps trying
            in the background.
        backoff_initial_s, backoff_max_s: reconnect delays (doubling, bounded).
        expect_size_px: ``(width, height)`` every frame must have; frames of another size
            are refused (see :class:`FrameSizeCheck`). None accepts any size.
        join_timeout_s: how long :meth:`close` waits for the capture thread.
    """

    def __init__(
        self,
        source: int | str | os.PathLike[str],
        *,
        width_px: int | None = None,
        height_px: int | None = None,
        fps: float | None = None,
        exposure: float | None = None,
        fourcc: str | None = None,
        api_preference: int | None = None,
        latency_s: float = 0.0,
        clock: Literal["monotonic", "file"] = "monotonic",
        loop: bool = False,
        pace: bool = True,
        file_fps: float | None = None,
        wait_open_s: float | None = 5.0,
        backoff_initial_s: float = 0.1,
        backoff_max_s: float = 5.0,
        expect_size_px: tuple[int, int] | None = None,
        join_timeout_s: float = 5.0,
    ) -> None:
        kind, arg, api = _classify(source)
        self._kind = kind
        self._arg = arg
        self._api = api if api_preference is None else int(api_preference)
        self._name = str(arg)
        for label, value in (("width_px", width_px), ("height_px", height_px)):
            if value is not None and value <= 0:
                raise ValueError(f"{label} must be positive, got {value!r}")
        for label, fvalue in (("fps", fps), ("file_fps", file_fps)):
            if fvalue is not None and not (math.isfinite(fvalue) and fvalue > 0):
                raise ValueError(f"{label} must be a positive number, got {fvalue!r}")
        if fourcc is not None and len(fourcc) != 4:
            raise ValueError(f"fourcc must have 4 characters, got {fourcc!r}")
        if clock not in ("monotonic", "file"):
            raise ValueError(f"clock must be 'monotonic' or 'file', got {clock!r}")
        if clock == "file" and kind is not SourceKind.FILE:
            raise ValueError(f"clock='file' needs a video file, {self._name!r} is a {kind.value}")
        if not math.isfinite(latency_s):
            raise ValueError(f"latency_s must be finite, got {latency_s!r}")
        if not (0 < backoff_initial_s <= backoff_max_s):
            raise ValueError(
                f"need 0 < backoff_initial_s <= backoff_max_s, got {backoff_initial_s!r}, "
                f"{backoff_max_s!r}"
            )
        self._width_px = width_px
        self._height_px = height_px
        self._fps = fps
        self._exposure = exposure
        self._fourcc = fourcc
        self._latency_s = float(latency_s)
        self._synthetic = clock == "file"
        self._loop = loop
        self._pace = pace
        self._file_fps = file_fps
        self._wait_open_s = wait_open_s
        self._backoff_initial_s = backoff_initial_s
        self._backoff_max_s = backoff_max_s
        self._join_timeout_s = join_timeout_s
        self._size = FrameSizeCheck(self._name, expect_size_px)

        self._cond = threading.Condition()
        self._lifecycle = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # guarded by _cond
        self._pending: Frame | None = None
        self._next_seq = 0
        self._dropped = 0
        self._opened = False
        self._ever_opened = False
        self._ended = False
        self._thread_done = True
        self._reconnects = 0
        self._settings: dict[str, float] = {}
        self._source_fps: float | None = None
        # playback schedule (capture thread only)
        self._origin_s: float | None = None
        self._k = 0

    # --- public API --------------------------------------------------------------------

    @property
    def source(self) -> str:
        """The source as given (device index, path, pipeline or URL), as text."""
        return self._name

    @property
    def kind(self) -> SourceKind:
        """What the source was recognised as."""
        return self._kind

    @property
    def dropped(self) -> int:
        """Frames captured but replaced by a newer one before :meth:`latest` returned them."""
        with self._cond:
            return self._dropped

    @property
    def produced(self) -> int:
        """Frames captured so far (the next frame gets this ``seq``)."""
        with self._cond:
            return self._next_seq

    @property
    def reconnects(self) -> int:
        """How many times the source came back after an outage."""
        with self._cond:
            return self._reconnects

    @property
    def is_open(self) -> bool:
        """True while the device or file is open and being read."""
        with self._cond:
            return self._opened

    @property
    def ended(self) -> bool:
        """True once a non-looping video file has been read to its end."""
        with self._cond:
            return self._ended

    @property
    def settings(self) -> dict[str, float]:
        """The settings the device reported after the last open (``CAP_PROP_*`` names)."""
        with self._cond:
            return dict(self._settings)

    @property
    def source_fps(self) -> float | None:
        """The frame rate the source reported (for files, the one used for pacing)."""
        with self._cond:
            return self._source_fps

    def start(self) -> None:
        """Start the capture thread (idempotent); wait up to ``wait_open_s`` for the open.

        Raises :class:`CameraError` naming the source when it did not open in time (the
        capture thread is then stopped).
        """
        with self._lifecycle:
            if self._thread is not None and self._thread.is_alive():
                return
            self._stop.clear()
            with self._cond:
                self._ended = False
                self._ever_opened = False
                self._thread_done = False
            self._thread = threading.Thread(
                target=self._run, name=f"camera[{self._name}]", daemon=True
            )
            self._thread.start()
        wait_s = self._wait_open_s
        if not wait_s:
            return
        with self._cond:
            self._cond.wait_for(lambda: self._ever_opened or self._thread_done, wait_s)
            opened = self._ever_opened
        if not opened:
            self.close()
            raise CameraError(
                f"camera source {self._name!r} ({self._kind.value}) did not open within "
                f"{wait_s:g} s"
            )

    def latest(self, timeout_s: float = 0.0) -> Frame | None:
        """The newest frame not returned before, waiting at most ``timeout_s``; else None.

        Returns at once when the source has ended or is closed.
        """
        with self._cond:
            if self._pending is None and timeout_s > 0:
                self._cond.wait_for(
                    lambda: self._pending is not None or self._thread_done,
                    timeout_s,
                )
            frame, self._pending = self._pending, None
            return frame

    def close(self) -> None:
        """Stop the capture thread, join it and release the device (idempotent)."""
        with self._lifecycle:
            self._stop.set()
            with self._cond:
                self._cond.notify_all()
            thread, self._thread = self._thread, None
            if thread is not None and thread is not threading.current_thread():
                thread.join(self._join_timeout_s)
                if thread.is_alive():
                    logger.warning(
                        "camera %s: capture thread did not stop within %.1f s",
                        self._name,
                        self._join_timeout_s,
                    )

    def __enter__(self) -> OpenCVCamera:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"OpenCVCamera({self._name!r}, kind={self._kind.value})"

    # --- capture thread ----------------------------------------------------------------

    def _run(self) -> None:
        backoff_s = self._backoff_initial_s
        outage_since: float | None = None
        attempts = 0
        try:
            while not self._stop.is_set():
                cap = self._open()
                if cap is None:
                    attempts += 1
                    if outage_since is None:
                        outage_since = time.monotonic()
                        logger.warning(
                            "camera %s is not available; retrying every %g..%g s",
                            self._name,
                            self._backoff_initial_s,
                            self._backoff_max_s,
                        )
                    else:
                        logger.debug("camera %s: open attempt %d failed", self._name, attempts)
                    if self._stop.wait(backoff_s):
                        break
                    backoff_s = min(2.0 * backoff_s, self._backoff_max_s)
                    continue
                with self._cond:
                    if outage_since is not None and self._ever_opened:
                        self._reconnects += 1
                        logger.info(
                            "camera %s is back after %.1f s (%d attempts)",
                            self._name,
                            time.monotonic() - outage_since,
                            attempts,
                        )
                    self._opened = True
                    self._ever_opened = True
                    self._cond.notify_all()
                outage_since = None
                attempts = 0
                backoff_s = self._backoff_initial_s
                try:
                    end = self._capture(cap)
                finally:
                    cap.release()
                    with self._cond:
                        self._opened = False
                if end is _End.ENDED:
                    logger.info("camera %s: end of video file", self._name)
                    with self._cond:
                        self._ended = True
                    break
                if end is _End.LOST:
                    outage_since = time.monotonic()
                    logger.warning("camera %s stopped delivering frames; reconnecting", self._name)
                    if self._stop.wait(backoff_s):
                        break
                    backoff_s = min(2.0 * backoff_s, self._backoff_max_s)
        except Exception:
            logger.exception("camera %s: capture thread failed", self._name)
        finally:
            with self._cond:
                self._opened = False
                self._thread_done = True
                self._cond.notify_all()

    def _device_path(self) -> Path | None:
        """The file whose absence means the source is gone (video file or V4L2 node)."""
        if self._kind is SourceKind.FILE:
            return Path(str(self._arg))
        if self._kind is SourceKind.DEVICE and sys.platform.startswith("linux"):
            if isinstance(self._arg, int):
                return Path(f"/dev/video{self._arg}")
            return Path(self._arg)
        return None

    def _open(self) -> Any | None:
        path = self._device_path()
        if path is not None and not path.exists():
            return None  # unplugged or not there yet: do not make OpenCV try (and warn)
        try:
            cap = cv2.VideoCapture(self._arg, self._api)
        except cv2.error as exc:
            logger.debug("camera %s: VideoCapture raised %s", self._name, exc)
            return None
        if not cap.isOpened():
            cap.release()
            return None
        if self._kind is not SourceKind.FILE:
            self._configure(cap)
        fps = self._file_fps
        if fps is None:
            reported = float(cap.get(cv2.CAP_PROP_FPS))
            fps = reported if math.isfinite(reported) and reported > 0 else None
        with self._cond:
            self._source_fps = fps
        return cap

    def _configure(self, cap: Any) -> None:
        requested: dict[str, float] = {}

        def put(name: str, prop: int, value: float) -> None:
            requested[name] = value
            if not cap.set(prop, value):
                logger.debug("camera %s: backend refused %s=%s", self._name, name, value)

        if self._fourcc is not None:
            put("FOURCC", cv2.CAP_PROP_FOURCC, float(cv2.VideoWriter.fourcc(*self._fourcc)))
        if self._width_px is not None:
            put("FRAME_WIDTH", cv2.CAP_PROP_FRAME_WIDTH, float(self._width_px))
        if self._height_px is not None:
            put("FRAME_HEIGHT", cv2.CAP_PROP_FRAME_HEIGHT, float(self._height_px))
        if self._fps is not None:
            put("FPS", cv2.CAP_PROP_FPS, float(self._fps))
        if self._exposure is not None:
            # V4L2 menu: 1 = manual, 3 = aperture priority; DirectShow/others use 0.25.
            manual = 1.0 if cap.getBackendName() == "V4L2" else 0.25
            put("AUTO_EXPOSURE", cv2.CAP_PROP_AUTO_EXPOSURE, manual)
            put("EXPOSURE", cv2.CAP_PROP_EXPOSURE, float(self._exposure))
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1.0)
        props = {
            "FRAME_WIDTH": cv2.CAP_PROP_FRAME_WIDTH,
            "FRAME_HEIGHT": cv2.CAP_PROP_FRAME_HEIGHT,
            "FPS": cv2.CAP_PROP_FPS,
            "AUTO_EXPOSURE": cv2.CAP_PROP_AUTO_EXPOSURE,
            "EXPOSURE": cv2.CAP_PROP_EXPOSURE,
            "FOURCC": cv2.CAP_PROP_FOURCC,
            "BUFFERSIZE": cv2.CAP_PROP_BUFFERSIZE,
        }
        accepted = {name: float(cap.get(prop)) for name, prop in props.items()}
        with self._cond:
            self._settings = accepted
        for name, value in requested.items():
            got = accepted.get(name, math.nan)
            if not math.isclose(got, value, rel_tol=1e-3, abs_tol=1e-6):
                logger.warning(
                    "camera %s: requested %s=%g, device reports %g", self._name, name, value, got
                )
        logger.info(
            "camera %s opened (backend %s): %s",
            self._name,
            cap.getBackendName(),
            ", ".join(f"{k}={v:g}" for k, v in accepted.items()),
        )

    def _period_s(self) -> float | None:
        with self._cond:
            fps = self._source_fps
        return None if fps is None else 1.0 / fps

    def _capture(self, cap: Any) -> _End:
        is_file = self._kind is SourceKind.FILE
        period_s = self._period_s() if is_file else None
        if is_file and (self._pace or self._synthetic) and period_s is None:
            period_s = 1.0 / 30.0
            logger.warning(
                "camera %s: file reports no frame rate; using 30 fps (set file_fps)",
                self._name,
            )
        now_s = time.monotonic()
        if period_s is not None:
            # The schedule survives rewinds. After an outage (next frame more than one
            # period overdue) it restarts from now; it never moves backwards.
            start_s = now_s - self._k * period_s
            if self._origin_s is None or self._origin_s < start_s - period_s:
                self._origin_s = start_s
        frames_in_file = 0
        while not self._stop.is_set():
            if self._pace and period_s is not None and self._origin_s is not None:
                deadline_s = self._origin_s + self._k * period_s
                wait_s = deadline_s - time.monotonic()
                if wait_s > 0:
                    if self._stop.wait(wait_s):
                        return _End.STOPPED
                elif -wait_s > _CATCH_UP_LIMIT_S:
                    self._origin_s -= wait_s
            image: np.ndarray | None = None
            try:
                ok = cap.grab()
                t_s = time.monotonic()
                if ok:
                    ok, image = cap.retrieve()
            except cv2.error as exc:
                logger.debug("camera %s: capture raised %s", self._name, exc)
                ok, t_s = False, time.monotonic()
            if not ok or image is None:
                if not is_file:
                    return _End.LOST
                if not Path(str(self._arg)).is_file() or frames_in_file == 0:
                    return _End.LOST
                return _End.REWIND if self._loop else _End.ENDED
            frames_in_file += 1
            if not self._size.accept(int(image.shape[1]), int(image.shape[0])):
                self._k += 1
                continue
            if self._synthetic and period_s is not None and self._origin_s is not None:
                t_capture_s = self._origin_s + self._k * period_s
            else:
                t_capture_s = t_s - self._latency_s
            self._k += 1
            self._publish(image, t_capture_s)
        return _End.STOPPED

    def _publish(self, image: np.ndarray, t_capture_s: float) -> None:
        with self._cond:
            if self._pending is not None:
                self._dropped += 1
            self._pending = Frame(image=image, t_capture_s=t_capture_s, seq=self._next_seq)
            self._next_seq += 1
            self._cond.notify_all()
