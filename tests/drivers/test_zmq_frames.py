"""Frames over ZeroMQ: publisher → source over ipc:// and tcp://, newest-only, bad input."""

from __future__ import annotations

import gc
import json
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import zmq
from polling import wait_until

from foveate.drivers.interfaces import Frame, FrameSource
from foveate.drivers.zmq_frames import (
    DEFAULT_TOPIC,
    FrameTransportError,
    ZmqFramePublisher,
    ZmqFrameSource,
    decode_frame,
    encode_frame,
)

TIMEOUT_S = 10.0
RNG = np.random.default_rng(1234)


def _image(seq: int, shape: tuple[int, ...] = (24, 32, 3), dtype: str = "uint8") -> np.ndarray:
    rng = np.random.default_rng(seq)
    return rng.integers(0, 250, size=shape).astype(dtype)


def _frame(seq: int, **kw: object) -> Frame:
    return Frame(image=_image(seq, **kw), t_capture_s=1000.0 + 0.01 * seq, seq=seq)  # type: ignore[arg-type]


def _sync(send: Callable[[int], object], source: ZmqFrameSource, start_seq: int = 0) -> int:
    """Send frames until one arrives (PUB/SUB drops everything before the subscription
    reaches the publisher); returns the next unused seq."""
    seq = start_seq
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        send(seq)
        seq += 1
        if source.latest(0.02) is not None:
            while source.latest(0.05) is not None:  # let stragglers in, then consume
                pass
            return seq
    raise AssertionError("no frame arrived")


@pytest.fixture
def ipc_endpoint(tmp_path: Path) -> str:
    path = tmp_path / "f.ipc"
    if len(str(path)) > 100:  # ipc paths are limited to ~107 bytes
        pytest.skip("tmp path too long for ipc://")
    return f"ipc://{path}"


@pytest.fixture
def closing() -> Iterator[list[ZmqFramePublisher | ZmqFrameSource]]:
    objs: list[ZmqFramePublisher | ZmqFrameSource] = []
    yield objs
    for obj in reversed(objs):
        obj.close()


def _pair(
    endpoint: str,
    closing: list[ZmqFramePublisher | ZmqFrameSource],
    *,
    pub_binds: bool = True,
    **pub_kw: object,
) -> tuple[ZmqFramePublisher, ZmqFrameSource]:
    if pub_binds:
        pub = ZmqFramePublisher(endpoint, bind=True, **pub_kw)  # type: ignore[arg-type]
        closing.append(pub)
        src = ZmqFrameSource(pub.endpoint)
        closing.append(src)
        src.start()
    else:
        src = ZmqFrameSource(endpoint, bind=True)
        closing.append(src)
        src.start()
        pub = ZmqFramePublisher(src.endpoint, bind=False, **pub_kw)  # type: ignore[arg-type]
        closing.append(pub)
    return pub, src


def _lockstep(pub: ZmqFramePublisher, src: ZmqFrameSource, seqs: range, **kw: object) -> None:
    kept: list[tuple[Frame, Frame]] = []
    for seq in seqs:
        sent = _frame(seq, **kw)
        assert pub.send(sent)
        got = src.latest(TIMEOUT_S)
        assert got is not None
        assert got.seq == seq
        assert got.t_capture_s == sent.t_capture_s
        assert got.image.dtype == sent.image.dtype
        np.testing.assert_array_equal(got.image, sent.image)
        # A raw image is read where ZeroMQ received it, read-only: nobody can change it
        # under another reader of the frame.
        assert not got.image.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            got.image.flat[0] = 0
        kept.append((sent, got))
    gc.collect()
    for sent, got in kept:  # each image outlives the messages received after it
        np.testing.assert_array_equal(got.image, sent.image)


def test_source_is_a_frame_source() -> None:
    assert isinstance(ZmqFrameSource("tcp://127.0.0.1:5999"), FrameSource)


# VGA frames too: libzmq receives a large message into a buffer of its own, a small one
# into a buffer it shares between messages
@pytest.mark.parametrize("shape", [(24, 32, 3), (480, 640, 3)], ids=["small", "vga"])
def test_ipc_frames_arrive_with_seq_and_time(
    ipc_endpoint: str,
    closing: list[ZmqFramePublisher | ZmqFrameSource],
    shape: tuple[int, ...],
) -> None:
    pub, src = _pair(ipc_endpoint, closing)
    first = _sync(lambda s: pub.send(_frame(s, shape=shape)), src)
    _lockstep(pub, src, range(first, first + 20), shape=shape)


def test_each_frame_is_stamped_on_arrival(
    ipc_endpoint: str, closing: list[ZmqFramePublisher | ZmqFrameSource]
) -> None:
    pub, src = _pair(ipc_endpoint, closing)
    seq = _sync(lambda s: pub.send(_frame(s)), src)
    t_sent = time.monotonic()
    assert pub.send(_frame(seq))
    got = src.latest(TIMEOUT_S)
    t_got = time.monotonic()
    assert got is not None and got.seq == seq
    t_arrival = src.arrival_s(seq)
    assert t_arrival is not None and t_sent <= t_arrival <= t_got
    assert src.arrival_s(seq + 1) is None  # not received


@pytest.mark.parametrize("pub_binds", [True, False], ids=["pub-binds", "source-binds"])
def test_tcp_frames_arrive_with_seq_and_time(
    closing: list[ZmqFramePublisher | ZmqFrameSource], pub_binds: bool
) -> None:
    pub, src = _pair("tcp://127.0.0.1:*", closing, pub_binds=pub_binds)
    bound = pub.endpoint if pub_binds else src.endpoint
    assert bound.startswith("tcp://127.0.0.1:") and not bound.endswith(":*")
    assert int(bound.rsplit(":", 1)[1]) > 0
    first = _sync(lambda s: pub.send(_frame(s, shape=(10, 12), dtype="uint16")), src)
    _lockstep(pub, src, range(first, first + 20), shape=(10, 12), dtype="uint16")


def test_jpeg_encoding_round_trip(closing: list[ZmqFramePublisher | ZmqFrameSource]) -> None:
    pub, src = _pair("tcp://127.0.0.1:*", closing, encoding="jpeg", jpeg_quality=95)
    smooth = np.tile(np.linspace(0, 255, 64, dtype=np.uint8), (48, 1))
    color = np.dstack([smooth, smooth[::-1], np.full_like(smooth, 90)])
    for image in (smooth, color):
        first = _sync(lambda s, im=image: pub.send(Frame(im, 5.0 + s, s)), src)  # type: ignore[misc]
        assert pub.send(Frame(image, 99.5, first))
        got = src.latest(TIMEOUT_S)
        assert got is not None and got.seq == first and got.t_capture_s == 99.5
        assert got.image.shape == image.shape and got.image.dtype == np.uint8
        assert np.abs(got.image.astype(int) - image.astype(int)).mean() < 3.0


def test_newest_only_for_a_slow_consumer(
    closing: list[ZmqFramePublisher | ZmqFrameSource],
) -> None:
    pub = ZmqFramePublisher("tcp://127.0.0.1:*", sndhwm=200)
    closing.append(pub)
    src = ZmqFrameSource(pub.endpoint, rcvhwm=200)
    closing.append(src)
    src.start()
    first = _sync(lambda s: pub.send(_frame(s)), src)
    received0, dropped0 = src.received, src.dropped
    accepted = [s for s in range(first, first + 60) if pub.send(_frame(s))]
    assert len(accepted) >= 10
    assert wait_until(lambda: src.received - received0 == len(accepted), TIMEOUT_S)
    taken: list[Frame] = []
    while not taken or taken[-1].seq != accepted[-1]:
        frame = src.latest(TIMEOUT_S)
        assert frame is not None
        taken.append(frame)
    assert len(taken) <= 2  # one burst: at most the frame being delivered and the newest
    assert src.dropped - dropped0 == accepted[-1] - first + 1 - len(taken)
    np.testing.assert_array_equal(taken[-1].image, _image(accepted[-1]))
    assert src.latest(0.1) is None


def test_publisher_counts_refused_frames(ipc_endpoint: str) -> None:
    with ZmqFramePublisher(ipc_endpoint, sndhwm=1) as pub:
        ctx = zmq.Context()
        sub = ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.RCVHWM, 1)
        sub.setsockopt(zmq.SUBSCRIBE, b"")
        sub.connect(pub.endpoint)
        try:
            seq = 0
            deadline = time.monotonic() + TIMEOUT_S
            while not sub.poll(10):  # until the subscription is in place
                pub.send(_frame(seq))
                seq += 1
                assert time.monotonic() < deadline
            big = Frame(np.zeros((256, 256, 3), np.uint8), 0.0, 0)
            results = [pub.send(big) for _ in range(400)]  # 78 MB to a reader that never reads
            assert not all(results)
            assert pub.dropped == results.count(False)
            assert pub.sent == seq + results.count(True)
        finally:
            sub.close(linger=0)
            ctx.term()


def _raw_pub(endpoint: str) -> tuple[zmq.Context[zmq.Socket[bytes]], zmq.Socket[bytes]]:
    ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    sock = ctx.socket(zmq.PUB)
    sock.setsockopt(zmq.LINGER, 0)
    sock.bind(endpoint)
    return ctx, sock


def _valid(seq: int) -> list[bytes]:
    header, payload = encode_frame(_frame(seq))
    return [DEFAULT_TOPIC, header, bytes(payload)]


def _header(**changes: object) -> bytes:
    header = {"seq": 5, "t_capture_s": 1.0, "shape": [2, 3], "dtype": "uint8", "encoding": "raw"}
    header.update(changes)
    return json.dumps(header).encode()


MALFORMED: list[list[bytes]] = [
    [DEFAULT_TOPIC, _header()],  # two parts
    [DEFAULT_TOPIC, _header(), bytes(6), b"extra"],  # four parts
    [DEFAULT_TOPIC, b"{not json", bytes(6)],
    [DEFAULT_TOPIC, b"[1, 2]", bytes(6)],
    [DEFAULT_TOPIC, b"\xff\xfe", bytes(6)],
    [DEFAULT_TOPIC, _header(), bytes(5)],  # wrong byte size
    [DEFAULT_TOPIC, _header(), bytes(7)],
    [DEFAULT_TOPIC, _header(dtype="object"), bytes(6)],
    [DEFAULT_TOPIC, _header(shape=[2, -3]), bytes(6)],
    [DEFAULT_TOPIC, _header(shape="2x3"), bytes(6)],
    [DEFAULT_TOPIC, _header(seq="five"), bytes(6)],
    [DEFAULT_TOPIC, _header(seq=None), bytes(6)],
    [DEFAULT_TOPIC, _header(t_capture_s="now"), bytes(6)],
    [DEFAULT_TOPIC, _header(encoding="png"), bytes(6)],
    [DEFAULT_TOPIC, _header(encoding="jpeg"), b"not a jpeg at all"],
    [DEFAULT_TOPIC, _header(shape=[100000, 100000, 3]), bytes(6)],
]


def test_malformed_messages_are_dropped_and_counted(
    ipc_endpoint: str, closing: list[ZmqFramePublisher | ZmqFrameSource]
) -> None:
    ctx, sock = _raw_pub(ipc_endpoint)
    try:
        src = ZmqFrameSource(ipc_endpoint)
        closing.append(src)
        src.start()
        seq = _sync(lambda s: sock.send_multipart(_valid(s)), src)
        assert src.malformed == 0
        for message in MALFORMED:
            sock.send_multipart(message)
        sock.send_multipart([b"frames-other", *_valid(seq)[1:]])  # other topic: ignored
        sock.send_multipart(_valid(seq + 1))
        got = src.latest(TIMEOUT_S)  # messages on one socket arrive in order
        assert got is not None and got.seq == seq + 1
        assert src.malformed == len(MALFORMED)
        # and the source keeps working
        sock.send_multipart(_valid(seq + 2))
        got = src.latest(TIMEOUT_S)
        assert got is not None and got.seq == seq + 2
        np.testing.assert_array_equal(got.image, _image(seq + 2))
        assert src.malformed == len(MALFORMED)
    finally:
        sock.close(linger=0)
        ctx.term()


@pytest.mark.parametrize("dtype", ["uint8", "uint16", "int16", "float32", "float64", "bool"])
def test_encode_decode_round_trip(dtype: str) -> None:
    image = (RNG.normal(size=(5, 7)) * 100).astype(dtype)
    frame = Frame(image, 12.25, 42)
    out = decode_frame(*(bytes(p) for p in encode_frame(frame)))
    assert out.seq == 42 and out.t_capture_s == 12.25
    assert out.image.dtype == image.dtype
    np.testing.assert_array_equal(out.image, image)
    with pytest.raises(ValueError, match="read-only"):  # a view of the payload, no copy
        out.image[0, 0] = out.image[0, 1]


def test_decode_frame_rejects_malformed() -> None:
    with pytest.raises(ValueError, match="bytes"):
        decode_frame(_header(), bytes(5))
    with pytest.raises(ValueError, match="JSON"):
        decode_frame(b"nope", bytes(6))


def test_big_endian_image_is_sent_in_native_order() -> None:
    image = np.arange(12, dtype=">u2").reshape(3, 4)
    out = decode_frame(*(bytes(p) for p in encode_frame(Frame(image, 0.0, 0))))
    np.testing.assert_array_equal(out.image, image)


def test_close_is_clean_and_idempotent(ipc_endpoint: str) -> None:
    pub = ZmqFramePublisher(ipc_endpoint)
    src = ZmqFrameSource(ipc_endpoint)
    src.start()
    src.start()  # idempotent
    _sync(lambda s: pub.send(_frame(s)), src)
    t0 = time.monotonic()
    src.close()
    src.close()
    assert src.latest(5.0) is None  # returns at once once closed
    assert time.monotonic() - t0 < 3.0
    pub.close()
    pub.close()
    with pytest.raises(ValueError, match="closed"):
        pub.send(_frame(0))


def test_shared_context_is_left_open(ipc_endpoint: str) -> None:
    ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    try:
        pub = ZmqFramePublisher(ipc_endpoint, context=ctx)
        src = ZmqFrameSource(ipc_endpoint, context=ctx)
        src.start()
        first = _sync(lambda s: pub.send(_frame(s)), src)
        _lockstep(pub, src, range(first, first + 3))
        src.close()
        pub.close()
        assert not ctx.closed
    finally:
        ctx.term()


def test_endpoint_in_use_raises_transport_error(
    closing: list[ZmqFramePublisher | ZmqFrameSource],
) -> None:
    pub = ZmqFramePublisher("tcp://127.0.0.1:*")
    closing.append(pub)
    with pytest.raises(FrameTransportError, match=pub.endpoint.rsplit(":", 1)[1]) as info:
        ZmqFramePublisher(pub.endpoint)
    assert isinstance(info.value, ConnectionError)
    src = ZmqFrameSource(pub.endpoint, bind=True)
    with pytest.raises(FrameTransportError):
        src.start()
    with pytest.raises(FrameTransportError, match="bogus"):
        ZmqFramePublisher("bogus://x")


def test_bad_arguments_raise_value_error() -> None:
    with pytest.raises(ValueError, match="encoding"):
        ZmqFramePublisher("tcp://127.0.0.1:*", encoding="png")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rcvhwm"):
        ZmqFrameSource("tcp://127.0.0.1:5999", rcvhwm=0)
    with pytest.raises(ValueError, match="jpeg"):
        encode_frame(Frame(np.zeros((4, 4), np.float32), 0.0, 0), "jpeg")


@pytest.mark.parametrize("transport", ["ipc", "tcp"])
def test_a_publisher_that_goes_away_is_reconnected_to(
    transport: str, ipc_endpoint: str, closing: list[ZmqFramePublisher | ZmqFrameSource]
) -> None:
    if transport == "ipc":
        endpoint = ipc_endpoint
    else:
        probe = ZmqFramePublisher("tcp://127.0.0.1:*", bind=True)
        endpoint = probe.endpoint  # a free port, bound again below
        probe.close()
    src = ZmqFrameSource(endpoint)
    closing.append(src)
    src.start()
    assert not src.is_open  # nobody to connect to yet
    pub = ZmqFramePublisher(endpoint, bind=True)
    assert wait_until(lambda: src.is_open, TIMEOUT_S)
    assert wait_until(lambda: pub.send(_frame(1)) and src.latest(0.05) is not None, TIMEOUT_S)
    pub.close()  # the camera's process ends: its endpoint is gone
    assert wait_until(lambda: not src.is_open, TIMEOUT_S)
    assert src.disconnects == 1
    assert src.latest(0.2) is None  # nothing old is delivered while it is away
    pub2 = ZmqFramePublisher(endpoint, bind=True)
    closing.append(pub2)
    t_back = time.monotonic()
    assert wait_until(lambda: src.is_open, TIMEOUT_S)
    # ZeroMQ's retries back off to 0.5 s at most: back well within a second or two.
    assert time.monotonic() - t_back < 3.0
    got: list[Frame] = []

    def frame_through() -> bool:
        pub2.send(_frame(7))
        frame = src.latest(0.05)
        if frame is not None:
            got.append(frame)
        return bool(got)

    assert wait_until(frame_through, TIMEOUT_S)
    assert got[0].seq == 7


def test_a_bound_source_counts_connecting_publishers(
    ipc_endpoint: str, closing: list[ZmqFramePublisher | ZmqFrameSource]
) -> None:
    pub, src = _pair(ipc_endpoint, closing, pub_binds=False)
    assert wait_until(lambda: src.is_open, TIMEOUT_S)
    pub.close()
    assert wait_until(lambda: not src.is_open, TIMEOUT_S)
