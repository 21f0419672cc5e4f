"""A camera that comes back at another resolution: its frames are refused, not detected,
with a message naming both sizes — for a video source read by OpenCV and for the ZeroMQ
frame source."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from foveate.drivers.camera import FrameSizeCheck, OpenCVCamera
from foveate.drivers.interfaces import Frame
from foveate.drivers.zmq_frames import ZmqFramePublisher, ZmqFrameSource

TIMEOUT_S = 10.0  # generous: the machine is busy


def _until(pred: Callable[[], bool], timeout_s: float = TIMEOUT_S) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


def _video(path: Path, size: tuple[int, int], n_frames: int = 10, fps: float = 100.0) -> Path:
    """An MJPG clip of ``size`` (width, height), written with OpenCV's VideoWriter."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, size)
    assert writer.isOpened()
    for i in range(n_frames):
        writer.write(np.full((size[1], size[0], 3), 20 * i % 256, np.uint8))
    writer.release()
    return path


def test_size_check_refuses_counts_and_recovers(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="foveate.drivers.camera")
    check = FrameSizeCheck("cam0", (640, 480))
    assert check.accept(640, 480) and check.error is None
    assert not check.accept(320, 240)
    assert not check.accept(320, 240)
    assert check.refused == 2
    assert check.error is not None
    assert "320×240" in check.error and "640×480" in check.error and "cam0" in check.error
    errors = [r for r in caplog.records if r.levelno == logging.ERROR]
    assert len(errors) == 1  # once per episode, not per frame
    assert check.accept(640, 480) and check.error is None
    assert FrameSizeCheck("any", None).accept(1, 1)
    with pytest.raises(ValueError, match="positive"):
        FrameSizeCheck("bad", (0, 480))


def test_video_source_back_at_another_size_is_refused(tmp_path: Path) -> None:
    """The source goes away and comes back as a 32×24 clip where 64×48 is expected: no
    frame of the wrong size is handed out, ``size_error`` names both; the right size
    again is accepted."""
    live = _video(tmp_path / "live.avi", (64, 48))
    cam = OpenCVCamera(
        live,
        loop=True,
        pace=True,
        backoff_initial_s=0.02,
        backoff_max_s=0.1,
        expect_size_px=(64, 48),
    )
    try:
        cam.start()
        first = cam.latest(TIMEOUT_S)
        assert first is not None and first.image.shape[:2] == (48, 64)
        assert cam.size_error is None
        live.rename(tmp_path / "gone.avi")  # unplugged ...
        assert _until(lambda: not cam.is_open)
        _video(tmp_path / "small.avi", (32, 24)).rename(live)  # ... back in another mode
        assert _until(lambda: cam.refused > 5)
        err = cam.size_error
        assert err is not None and "32×24" in err and "64×48" in err and "live.avi" in err
        while cam.latest(0.0) is not None:  # frames read before the swap
            pass
        got = [cam.latest(0.05) for _ in range(10)]
        assert all(f is None for f in got), [f.image.shape for f in got if f is not None]
        live.unlink()
        (tmp_path / "gone.avi").rename(live)  # the right camera again
        assert _until(lambda: cam.size_error is None)
        frame = cam.latest(TIMEOUT_S)
        assert frame is not None and frame.image.shape[:2] == (48, 64)
    finally:
        cam.close()


def test_video_source_without_an_expected_size_takes_any(tmp_path: Path) -> None:
    cam = OpenCVCamera(_video(tmp_path / "small.avi", (32, 24)), pace=False)
    try:
        cam.start()
        frame = cam.latest(TIMEOUT_S)
        assert frame is not None and frame.image.shape[:2] == (24, 32)
        assert cam.size_error is None and cam.refused == 0
    finally:
        cam.close()


def _frame(seq: int, size: tuple[int, int]) -> Frame:
    return Frame(np.full((size[1], size[0], 3), seq % 256, np.uint8), time.monotonic(), seq)


def test_zmq_source_back_at_another_size_is_refused(tmp_path: Path) -> None:
    """The publisher's endpoint goes away (``camera_unplug``) and comes back sending 32×24
    frames where 64×48 is expected: refused before decoding, named in ``size_error``."""
    endpoint = f"ipc://{tmp_path}/frames"
    src = ZmqFrameSource(endpoint, expect_size_px=(64, 48))
    pub = ZmqFramePublisher(endpoint)
    seq = 0
    try:
        src.start()

        def send_until(size: tuple[int, int], pred: Callable[[], bool]) -> bool:
            nonlocal seq
            end = time.monotonic() + TIMEOUT_S
            while time.monotonic() < end:
                pub.send(_frame(seq, size))
                seq += 1
                if pred():
                    return True
                time.sleep(0.01)
            return False

        got: list[Frame] = []

        def took_one() -> bool:
            frame = src.latest(0.0)
            if frame is not None:
                got.append(frame)
            return bool(got)

        assert send_until((64, 48), took_one)
        assert got[0].image.shape[:2] == (48, 64)
        pub.close()  # the camera and its endpoint go away
        while src.latest(0.2) is not None:  # good frames still in flight
            pass
        pub = ZmqFramePublisher(endpoint)  # and come back at another size
        assert send_until((32, 24), lambda: src.refused >= 20)
        assert src.latest(0.05) is None
        err = src.size_error
        assert err is not None and "32×24" in err and "64×48" in err and endpoint in err
        assert src.malformed == 0  # a valid frame of the wrong size, not a broken message
        assert send_until((64, 48), lambda: src.size_error is None)
        frame = src.latest(TIMEOUT_S)
        assert frame is not None and frame.image.shape[:2] == (48, 64)
    finally:
        pub.close()
        src.close()
