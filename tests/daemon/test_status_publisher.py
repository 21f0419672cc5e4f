"""The status publisher: queued sends from its thread, bounded queue, one serialization
per message, a clean close."""

from __future__ import annotations

import json
import threading
import time

import pytest
import zmq

from foveate.daemon.io.status import StatusPublisher


def _sub(endpoint: str) -> tuple[zmq.Context, zmq.Socket]:
    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, b"")
    sub.connect(endpoint)
    return ctx, sub


def _recv_all(sub: zmq.Socket, n: int, timeout_s: float = 5.0) -> list[tuple[str, dict]]:
    out = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        if sub.poll(50):
            topic, data = sub.recv_multipart()
            out.append((topic.decode(), json.loads(data)))
    return out


@pytest.mark.parametrize("threaded", [False, True])
def test_messages_arrive_in_order(threaded: bool) -> None:
    pub = StatusPublisher("tcp://127.0.0.1:*", threaded=threaded)
    ctx, sub = _sub(pub.endpoint)
    try:
        deadline = time.monotonic() + 5.0
        got: list[tuple[str, dict]] = []
        while not got and time.monotonic() < deadline:  # slow joiner: wait until connected
            pub.publish("status", {"seq": -1})
            got = _recv_all(sub, 1, 0.1)
        for i in range(50):
            assert pub.publish("status", {"seq": i, "x": [1.0, float("nan")]})
        msgs = [m for t, m in _recv_all(sub, 60, 2.0) if m["seq"] >= 0]
        assert [m["seq"] for m in msgs] == list(range(50))
        assert msgs[0]["x"] == [1.0, None]
    finally:
        sub.close(linger=0)
        ctx.term()
        pub.close()


def test_the_same_payload_is_serialized_once(monkeypatch: pytest.MonkeyPatch) -> None:
    import foveate.daemon.io.status as status_mod

    calls = []
    real = status_mod.encode

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(status_mod, "encode", counting)
    pub = StatusPublisher("tcp://127.0.0.1:*", threaded=True)
    try:
        msg = {"seq": 1}
        pub.publish("status", msg)
        pub.publish("snapshot", msg)
        pub.publish("event", {"kind": "x"})
        assert pub.flush(2.0)
        assert len(calls) == 2
    finally:
        pub.close()


def test_a_full_queue_drops_and_counts_without_blocking() -> None:
    pub = StatusPublisher("tcp://127.0.0.1:*", threaded=True, queue_len=4)
    gate = threading.Event()
    real = pub._send

    def slow(topic, payload):  # the publisher thread is stuck
        gate.wait(5.0)
        return real(topic, payload)

    pub._send = slow  # type: ignore[method-assign]
    try:
        pub.publish("status", {"seq": 0})
        time.sleep(0.1)  # the thread took it and is stuck in _send
        t0 = time.perf_counter()
        ok = [pub.publish("status", {"seq": i}) for i in range(1, 20)]
        assert time.perf_counter() - t0 < 0.5  # never waits for the thread
        assert ok[:4] == [True] * 4 and not any(ok[4:])
        assert pub.dropped == 15
    finally:
        gate.set()
        pub.close()


def test_close_stops_the_thread() -> None:
    before = threading.active_count()
    pub = StatusPublisher("tcp://127.0.0.1:*", threaded=True)
    assert pub.threaded and threading.active_count() == before + 1
    pub.publish("status", {"seq": 0})
    pub.close()
    assert threading.active_count() == before
    assert not pub.publish("status", {"seq": 1})  # after close: dropped, not raised


def _nice(tid: int) -> int:
    from pathlib import Path

    fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[16])


def test_thread_nice_lowers_the_publisher_and_zmq_io_threads() -> None:
    import os
    from pathlib import Path

    pub = StatusPublisher("tcp://127.0.0.1:*", threaded=True, thread_nice=7)
    try:
        pub.publish("status", {"seq": 0})
        assert pub.flush(2.0)
        assert pub._thread is not None
        deadline = time.monotonic() + 2.0
        while pub._thread.native_id is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert _nice(pub._thread.native_id) == 7
        io = [
            int(t)
            for t in os.listdir("/proc/self/task")
            if Path(f"/proc/self/task/{t}/comm").read_text().startswith("ZMQbg/IO")
        ]
        assert io and any(_nice(t) == 7 for t in io)
        assert _nice(threading.get_native_id()) == 0  # the caller (the loop) keeps its own
    finally:
        pub.close()


def test_messages_are_plain_json_with_non_finite_values_as_null() -> None:
    import json

    import numpy as np

    from foveate.daemon.io.status import encode

    msg = {"a": np.array([1.5, np.nan]), "b": float("inf"), 3: np.int64(7), "c": (1, 2)}
    assert json.loads(encode(msg)) == {"a": [1.5, None], "b": None, "3": 7, "c": [1, 2]}
    odd = {"a": np.arange(6.0).reshape(2, 3)[:, 1]}  # not contiguous: orjson refuses it
    assert json.loads(encode(odd)) == {"a": [1.0, 4.0]}
