"""Unplugging the bus adapter: the emulated pty closes (EIO on the head's descriptor),
the link vanishes and returns on a new pty; the head and the Reconnector bring it back."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest

from foveate.daemon.core.reconnect import LinkEvent, LinkState, Reconnector, ReconnectPolicy
from foveate.drivers.dynamixel_head import AxisConfig, BusConfig, DynamixelHead
from foveate.drivers.interfaces import BusErrorKind
from foveate.sim_backend.bus import Bus
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.transport import PtyBus

PAN = AxisConfig("pan", 1, "XM430-W350", -2.5, 2.5, 4.0, max_acceleration_rad_s2=40.0)
TILT = AxisConfig("tilt", 2, "XM430-W350", -1.2, 1.2, 4.0, max_acceleration_rad_s2=40.0)


def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def _make(tmp_path: Path, models: dict[int, str] | None = None):
    clock = SimClock()
    bus = Bus(2, clock)
    for a in (PAN, TILT):
        bus.add((models or {}).get(a.id, a.model), a.id)
    pty = PtyBus(bus, link=tmp_path / "bus")
    head = DynamixelHead(
        BusConfig(str(tmp_path / "bus"), latency_ms=20.0), (PAN, TILT), clock=clock
    )
    return clock, bus, pty, head


def _until(pred, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return False


def _reconnect(rc: Reconnector, timeout_s: float = 10.0) -> list[LinkEvent]:
    events: list[LinkEvent] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ev = rc.step(time.monotonic())
        if ev is not None:
            events.append(ev)
        if ev is LinkEvent.RESTORED:
            return events
        time.sleep(0.005)
    return events


def test_unplug_closes_the_descriptor_and_replug_reconnects(tmp_path: Path) -> None:
    clock, bus, pty, head = _make(tmp_path)
    try:
        head.connect()
        rc = Reconnector(head, ReconnectPolicy(poll_s=0.01))
        assert head.read_state().fresh
        pty.unplug(0.3)
        assert _until(lambda: not (tmp_path / "bus").exists())  # the link is gone too
        state = head.read_state()  # EIO on the descriptor
        assert not state.fresh and state.error_kind is BusErrorKind.PORT_GONE
        assert not head.connected  # the descriptor is closed at once
        assert rc.step(time.monotonic()) is LinkEvent.LOST
        assert rc.state is LinkState.WAITING
        # Nothing to try while the device is away.
        assert rc.step(time.monotonic() + 0.02) is None and rc.attempts == 0
        bus.servo(1).write_field("torque_enable", 0)  # what reconnect must restore
        events = _reconnect(rc)
        assert events == [LinkEvent.RESTORED]
        assert pty.unplugs == 1 and (tmp_path / "bus").is_symlink()  # on the new pty
        assert head.connected and head.read_state().fresh
        assert all(bus.servo(i).read_field("torque_enable") == 1 for i in (1, 2))
        assert all(bus.servo(i).read_field("bus_watchdog") > 0 for i in (1, 2))
    finally:
        head.close()
        pty.close()


def test_reconnect_keeps_torque_off_if_it_was_off(tmp_path: Path) -> None:
    clock, bus, pty, head = _make(tmp_path)
    try:
        head.connect()
        head.torque(False)
        rc = Reconnector(head, ReconnectPolicy(poll_s=0.01))
        rc.torque_on = False
        pty.unplug(0.1)
        head.read_state()
        assert _reconnect(rc)[-1] is LinkEvent.RESTORED
        assert all(bus.servo(i).read_field("torque_enable") == 0 for i in (1, 2))
    finally:
        head.close()
        pty.close()


def test_a_device_that_returns_as_something_else_is_refused_and_not_held(
    tmp_path: Path,
) -> None:
    clock, bus, pty, head = _make(tmp_path)
    other = None
    try:
        head.connect()
        rc = Reconnector(head, ReconnectPolicy(poll_s=0.01, first_backoff_s=1.0))
        pty.close()  # the adapter is gone for good...
        head.read_state()
        assert rc.step(time.monotonic()) is LinkEvent.LOST
        quiet = Bus(2, SimClock())  # ...and another serial device takes its name
        other = PtyBus(quiet, link=tmp_path / "bus")
        fds = _fds()
        t0 = time.monotonic()
        ev = None
        while ev is None and time.monotonic() - t0 < 10:
            ev = rc.step(time.monotonic())
            time.sleep(0.005)
        assert ev is LinkEvent.FAILED
        assert rc.message is not None and "id 1" in rc.message
        assert rc.state is LinkState.BACKOFF and not head.connected
        assert _fds() == fds  # the refused device's descriptor is closed again
        # The next attempt waits for its deadline.
        assert rc.step(time.monotonic()) is None
    finally:
        head.close()
        pty.close()
        if other is not None:
            other.close()


def test_a_servo_back_with_another_model_is_not_driven(tmp_path: Path) -> None:
    clock, bus, pty, head = _make(tmp_path)
    try:
        head.connect()
        rc = Reconnector(head, ReconnectPolicy(poll_s=0.01))
        pty.unplug(0.2)
        head.read_state()
        rc.step(time.monotonic())
        bus.remove_servo(2)
        bus.add("XL430-W250", 2)
        ev = None
        deadline = time.monotonic() + 10
        while ev is None and time.monotonic() < deadline:
            ev = rc.step(time.monotonic())
            time.sleep(0.005)
        assert ev is LinkEvent.FAILED
        assert rc.message is not None and "servo id 2" in rc.message
        assert not head.connected  # closed again: nothing is driven through it
        rep = head.read_state()
        assert not rep.fresh and rep.error_kind is BusErrorKind.PORT_GONE
    finally:
        head.close()
        pty.close()


def test_backoff_doubles_up_to_five_seconds_for_a_flapping_cable() -> None:
    class Link:
        connected = True

        def device_present(self) -> bool:
            return True

        def reconnect(self, torque_on: bool) -> None:
            self.connected = True

    link = Link()
    rc = Reconnector(link)
    delays = []
    t = 0.0
    for _ in range(10):  # ten unplugs within a minute
        link.connected = False
        assert rc.step(t) is LinkEvent.LOST
        delays.append(rc.backoff_s())
        while rc.step(t) is not LinkEvent.RESTORED:
            t += 0.01
        t += 1.0
    assert delays[0] == 0.0  # a single unplug is retried as soon as the device is back
    assert all(b >= a for a, b in zip(delays, delays[1:], strict=False))
    assert delays[-1] == 5.0 and max(delays) == 5.0


@pytest.mark.parametrize("unplugs", [10])
def test_ten_unplugs_leak_no_descriptor_and_no_thread(tmp_path: Path, unplugs: int) -> None:
    clock, bus, pty, head = _make(tmp_path)
    try:
        head.connect()
        rc = Reconnector(head, ReconnectPolicy(poll_s=0.01, flap_window_s=0.0))
        fds, threads = _fds(), threading.active_count()
        for _ in range(unplugs):
            pty.unplug(0.05)
            assert _until(lambda: not head.read_state().fresh)
            assert _reconnect(rc)[-1] is LinkEvent.RESTORED
            assert head.read_state().fresh
        assert pty.unplugs == unplugs
        assert _fds() == fds
        assert threading.active_count() == threads
    finally:
        head.close()
        pty.close()
