"""OpenCVCamera on synthetic video files: newest-frame semantics, clocks, loops, reconnects."""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from polling import wait_until

from foveate.drivers import camera as camera_module
from foveate.drivers.camera import CameraError, OpenCVCamera, SourceKind
from foveate.drivers.interfaces import Frame, FrameSource

BLOCK_PX = 16
COLS, ROWS = 4, 2  # 8 bits: frame indices 0..255
WIDTH_PX, HEIGHT_PX = COLS * BLOCK_PX, ROWS * BLOCK_PX
TIMEOUT_S = 10.0  # generous: the machine is busy


def _encode(index: int) -> np.ndarray:
    """A BGR frame whose 16x16 blocks spell ``index`` in binary (robust to MJPG)."""
    img = np.zeros((HEIGHT_PX, WIDTH_PX, 3), np.uint8)
    for bit in range(COLS * ROWS):
        if index >> bit & 1:
            r, c = divmod(bit, COLS)
            img[r * BLOCK_PX : (r + 1) * BLOCK_PX, c * BLOCK_PX : (c + 1) * BLOCK_PX] = 255
    return img


def _decode(img: np.ndarray) -> int:
    index = 0
    for bit in range(COLS * ROWS):
        r, c = divmod(bit, COLS)
        block = img[r * BLOCK_PX : (r + 1) * BLOCK_PX, c * BLOCK_PX : (c + 1) * BLOCK_PX]
        if block.mean() > 127:
            index |= 1 << bit
    return index


def _write_video(path: Path, n_frames: int, fps: float) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, (WIDTH_PX, HEIGHT_PX))
    assert writer.isOpened()
    for i in range(n_frames):
        writer.write(_encode(i))
    writer.release()
    return path


def _drain(cam: OpenCVCamera) -> list[Frame]:
    out = []
    while (frame := cam.latest(TIMEOUT_S)) is not None:
        out.append(frame)
    return out


@pytest.fixture
def video(tmp_path: Path) -> Path:
    return _write_video(tmp_path / "clip.avi", 30, 100.0)


@pytest.fixture
def cameras() -> Iterator[list[OpenCVCamera]]:
    made: list[OpenCVCamera] = []
    yield made
    for cam in made:
        cam.close()


def test_encoding_survives_mjpg(video: Path) -> None:
    cap = cv2.VideoCapture(str(video))
    indices = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        indices.append(_decode(img))
    cap.release()
    assert indices == list(range(30))


def test_is_a_frame_source(video: Path) -> None:
    assert isinstance(OpenCVCamera(video), FrameSource)


@pytest.mark.parametrize(
    ("source", "kind"),
    [
        (0, SourceKind.DEVICE),
        ("2", SourceKind.DEVICE),
        ("/dev/video3", SourceKind.DEVICE),
        ("videotestsrc ! videoconvert ! appsink", SourceKind.GSTREAMER),
        ("rtsp://127.0.0.1:8554/cam", SourceKind.URL),
        ("http://cam.local/stream.mjpg", SourceKind.URL),
        ("clips/run1.avi", SourceKind.FILE),
        (Path("clips/run1.mp4"), SourceKind.FILE),
    ],
)
def test_source_kind(source: int | str | Path, kind: SourceKind) -> None:
    assert OpenCVCamera(source).kind is kind


def test_bad_arguments_raise_value_error(video: Path) -> None:
    with pytest.raises(ValueError, match="clock"):
        OpenCVCamera(0, clock="file")
    with pytest.raises(ValueError, match="backoff"):
        OpenCVCamera(video, backoff_initial_s=2.0, backoff_max_s=1.0)
    with pytest.raises(ValueError, match="width_px"):
        OpenCVCamera(0, width_px=0)
    with pytest.raises(ValueError, match="index"):
        OpenCVCamera(-1)


def test_file_frames_carry_their_index_as_seq_and_end(
    video: Path, cameras: list[OpenCVCamera]
) -> None:
    cam = OpenCVCamera(video, pace=True)
    cameras.append(cam)
    t_start = time.monotonic()
    cam.start()
    frames = _drain(cam)
    t_end = time.monotonic()
    assert cam.ended
    assert frames, "no frames read"
    seqs = [f.seq for f in frames]
    assert seqs == sorted(set(seqs))
    assert all(_decode(f.image) == f.seq for f in frames)
    assert frames[-1].seq == 29
    assert cam.produced == 30
    assert len(frames) + cam.dropped == 30
    times = [f.t_capture_s for f in frames]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))
    assert t_start <= times[0] and times[-1] <= t_end
    # paced at 100 fps with absolute deadlines from the open: frame 29 is due 0.29 s later
    assert times[-1] - t_start >= 0.29 - 1e-6
    assert cam.latest(0.5) is None


def test_latency_offset_is_subtracted(video: Path, cameras: list[OpenCVCamera]) -> None:
    cam = OpenCVCamera(video, pace=False, latency_s=3.0)
    cameras.append(cam)
    t_before = time.monotonic()
    cam.start()
    frame = cam.latest(TIMEOUT_S)
    assert frame is not None
    assert t_before - 3.0 <= frame.t_capture_s <= time.monotonic() - 3.0


def test_synthetic_file_clock(video: Path, cameras: list[OpenCVCamera]) -> None:
    cam = OpenCVCamera(video, clock="file", pace=False, loop=True)
    cameras.append(cam)
    cam.start()
    frames: list[Frame] = []
    while not frames or frames[-1].seq < 75:
        frame = cam.latest(TIMEOUT_S)
        assert frame is not None
        frames.append(frame)
    first = frames[0]
    for f in frames:
        assert f.t_capture_s - first.t_capture_s == pytest.approx((f.seq - first.seq) / 100.0)
    assert cam.source_fps == pytest.approx(100.0)


def test_slow_consumer_sees_gaps_and_dropped_grows(
    tmp_path: Path, cameras: list[OpenCVCamera]
) -> None:
    path = _write_video(tmp_path / "clip60.avi", 60, 100.0)
    cam = OpenCVCamera(path, pace=True)  # 0.6 s of playback
    cameras.append(cam)
    cam.start()
    first = cam.latest(TIMEOUT_S)
    assert first is not None and first.seq < 59
    assert wait_until(lambda: cam.ended, TIMEOUT_S)  # the rest of the file was read meanwhile
    last = cam.latest()
    assert last is not None and last.seq == 59 and _decode(last.image) == 59
    assert cam.latest() is None
    # every frame but the two this consumer took was dropped
    assert cam.dropped == 60 - 2
    assert cam.produced == 60


def test_loop_restarts_the_file_and_seq_keeps_counting(
    tmp_path: Path, cameras: list[OpenCVCamera]
) -> None:
    path = _write_video(tmp_path / "short.avi", 10, 200.0)
    cam = OpenCVCamera(path, loop=True, pace=False)
    cameras.append(cam)
    cam.start()
    seen: list[Frame] = []
    while not seen or seen[-1].seq < 45:
        frame = cam.latest(TIMEOUT_S)
        assert frame is not None
        seen.append(frame)
    assert all(_decode(f.image) == f.seq % 10 for f in seen)
    assert all(b.seq > a.seq for a, b in zip(seen, seen[1:], strict=False))
    assert not cam.ended
    assert cam.reconnects == 0


def test_close_joins_and_is_idempotent_and_restartable(
    video: Path, cameras: list[OpenCVCamera]
) -> None:
    cam = OpenCVCamera(video, loop=True)
    cameras.append(cam)
    cam.start()
    cam.start()  # idempotent
    frame = cam.latest(TIMEOUT_S)
    assert frame is not None and cam.is_open
    cam.close()
    assert not cam.is_open
    cam.latest()  # a frame captured before close may still be pending
    t0 = time.monotonic()
    assert cam.latest(5.0) is None  # closed: returns at once
    assert time.monotonic() - t0 < 2.0
    cam.close()
    produced = cam.produced
    cam.start()
    again = cam.latest(TIMEOUT_S)
    assert again is not None and again.seq >= produced


def test_never_opening_source_raises_camera_error_naming_it(tmp_path: Path) -> None:
    missing = tmp_path / "no_such_clip.avi"
    cam = OpenCVCamera(missing, wait_open_s=0.3)
    t0 = time.monotonic()
    with pytest.raises(CameraError, match="no_such_clip.avi") as info:
        cam.start()
    assert time.monotonic() - t0 >= 0.3
    assert isinstance(info.value, ConnectionError)
    assert not cam.is_open
    assert cam.latest(1.0) is None


def test_unopenable_gstreamer_pipeline_raises() -> None:
    cam = OpenCVCamera("nosuchelement0 ! appsink", wait_open_s=0.3)
    with pytest.raises(CameraError, match="nosuchelement0"):
        cam.start()


def test_source_appearing_later_is_picked_up_with_one_warning(
    tmp_path: Path, cameras: list[OpenCVCamera], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.DEBUG, logger="foveate.drivers.camera")
    target = tmp_path / "late.avi"
    cam = OpenCVCamera(target, wait_open_s=0, backoff_initial_s=0.02, backoff_max_s=0.2)
    cameras.append(cam)
    cam.start()
    assert cam.latest(0.4) is None
    assert not cam.is_open
    staged = _write_video(tmp_path / "staging.avi", 10, 100.0)
    os.replace(staged, target)  # the file appears atomically
    frame = cam.latest(TIMEOUT_S)
    assert frame is not None and _decode(frame.image) == frame.seq < 10  # from its start
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "late.avi" in warnings[0].getMessage()
    attempts = [r for r in caplog.records if "open attempt" in r.getMessage()]
    assert len(attempts) >= 1  # retried several times, logged once
    assert cam.reconnects == 0  # first open, not a reconnect


def test_source_removed_during_playback_reconnects(
    tmp_path: Path, cameras: list[OpenCVCamera], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="foveate.drivers.camera")
    target = _write_video(tmp_path / "live.avi", 10, 200.0)
    cam = OpenCVCamera(target, loop=True, pace=True, backoff_initial_s=0.02, backoff_max_s=0.2)
    cameras.append(cam)
    cam.start()
    before = cam.latest(TIMEOUT_S)
    assert before is not None
    target.rename(tmp_path / "gone.avi")  # the source goes away
    # frames already read keep coming until the file's end; then nothing while it is gone
    assert wait_until(lambda: cam.latest(0.3) is None, TIMEOUT_S)
    assert not cam.is_open
    seq_gone = cam.produced
    (tmp_path / "gone.avi").rename(target)  # and comes back
    after = cam.latest(TIMEOUT_S)
    assert after is not None
    assert after.seq >= seq_gone > before.seq
    assert _decode(after.image) == (after.seq - seq_gone) % 10  # played from its start again
    assert wait_until(lambda: cam.reconnects == 1, TIMEOUT_S)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "live.avi" in warnings[0]  # once per outage
    assert any("is back" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("source", ["/dev/video987", 987])
def test_missing_device_raises_camera_error_naming_it(source: int | str) -> None:
    cam = OpenCVCamera(source, wait_open_s=0.2)
    assert cam.kind is SourceKind.DEVICE
    with pytest.raises(CameraError, match="987"):
        cam.start()


class _FakeDevice:
    """A live camera behind ``cv2.VideoCapture``: frames are handed in by the test, one
    ``"unplug"`` makes ``grab()`` fail, ``opens_refused`` opens fail before it works."""

    def __init__(self) -> None:
        self.items: queue.Queue[int | str] = queue.Queue()
        self.shutdown = threading.Event()
        self.opens_refused = 0
        self.opened = 0
        self.props: dict[int, float] = {cv2.CAP_PROP_FPS: 30.0, cv2.CAP_PROP_EXPOSURE: 50.0}

    def capture(self, arg: object, api: int) -> _FakeCapture:
        return _FakeCapture(self)


class _FakeCapture:
    def __init__(self, device: _FakeDevice) -> None:
        self.device = device
        self.open = device.opens_refused <= 0 and not device.shutdown.is_set()
        device.opens_refused -= 1
        if self.open:
            device.opened += 1
        self.index = -1

    def isOpened(self) -> bool:
        return self.open

    def release(self) -> None:
        self.open = False

    def getBackendName(self) -> str:
        return "V4L2"

    def set(self, prop: int, value: float) -> bool:
        if prop == cv2.CAP_PROP_FRAME_WIDTH:
            value = min(value, 640.0)  # the device clamps the width
        self.device.props[prop] = value
        return True

    def get(self, prop: int) -> float:
        return self.device.props.get(prop, 0.0)

    def grab(self) -> bool:
        while not self.device.shutdown.is_set():
            try:
                item = self.device.items.get(timeout=0.02)
            except queue.Empty:
                continue
            if item == "unplug":
                return False
            self.index = int(item)
            return True
        return False

    def retrieve(self) -> tuple[bool, np.ndarray]:
        return True, _encode(self.index)


@pytest.fixture
def fake_device(
    cameras: list[OpenCVCamera], monkeypatch: pytest.MonkeyPatch
) -> Iterator[_FakeDevice]:
    # requests ``cameras`` so that the device shuts down before the cameras are closed
    device = _FakeDevice()
    monkeypatch.setattr(camera_module.cv2, "VideoCapture", device.capture)
    yield device
    device.shutdown.set()


def test_live_source_settings_are_applied_and_read_back(
    fake_device: _FakeDevice, cameras: list[OpenCVCamera], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="foveate.drivers.camera")
    cam = OpenCVCamera(
        "http://127.0.0.1:1/cam", width_px=1280, height_px=480, fps=60.0, exposure=120.0
    )
    cameras.append(cam)
    cam.start()
    settings = cam.settings
    assert settings["FRAME_WIDTH"] == 640.0  # what the device accepted, not what was asked
    assert settings["FRAME_HEIGHT"] == 480.0
    assert settings["FPS"] == 60.0
    assert settings["AUTO_EXPOSURE"] == 1.0  # V4L2 manual exposure
    assert settings["EXPOSURE"] == 120.0
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "FRAME_WIDTH" in warnings[0]


def test_live_source_timestamps_and_reconnect_after_unplug(
    fake_device: _FakeDevice, cameras: list[OpenCVCamera], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="foveate.drivers.camera")
    cam = OpenCVCamera(
        "rtsp://127.0.0.1:1/cam",
        latency_s=0.01,
        wait_open_s=TIMEOUT_S,
        backoff_initial_s=0.01,
        backoff_max_s=0.04,
    )
    cameras.append(cam)
    cam.start()
    assert fake_device.opened == 1
    for i in range(3):
        t_before = time.monotonic()
        fake_device.items.put(i)
        frame = cam.latest(TIMEOUT_S)
        assert frame is not None and frame.seq == i and _decode(frame.image) == i
        assert t_before - 0.01 <= frame.t_capture_s <= time.monotonic() - 0.01
    fake_device.opens_refused = 3  # after the unplug, the device needs a while to come back
    fake_device.items.put("unplug")
    fake_device.items.put(7)
    frame = cam.latest(TIMEOUT_S)
    assert frame is not None and frame.seq == 3 and _decode(frame.image) == 7
    assert fake_device.opened == 2
    assert cam.reconnects == 1
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1  # one per outage, however many attempts
    assert any(
        "is back" in r.getMessage() and "3 attempts" in r.getMessage() for r in caplog.records
    )
