"""A flapping USB cable, with the daemon as a process against ``foveate sim``: the bus
unplugged ten times within a minute. Each time the daemon comes back by itself (same
process, back to PURSUIT); the wait before reconnecting doubles up to 5 s; no file
descriptor and no thread is leaked."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from foveate.daemon.bench.faults import _free_port, _Plant, _wait_state
from foveate.daemon.bench.hotplug import _Observer, _until
from foveate.daemon.bench.processes import stop_process
from foveate.daemon.core.reconnect import ReconnectPolicy
from foveate.sim_backend.control_server import control_request

UNPLUGS = 10
AWAY_S = 0.3


def _counts(pid: int) -> tuple[int, int]:
    """(open file descriptors, threads) of process ``pid``."""
    return len(os.listdir(f"/proc/{pid}/fd")), len(os.listdir(f"/proc/{pid}/task"))


def _event(obs: _Observer, kind: str, after: float) -> tuple[float, dict] | None:
    """The first event of ``kind`` that arrived after ``after``."""
    got = [(t, m) for t, m in obs.events() if t >= after and m["kind"] == kind]
    return got[0] if got else None


def test_ten_unplugs_in_a_minute_back_off_to_five_seconds_and_leak_nothing() -> None:
    policy = ReconnectPolicy()  # what the daemon runs with
    with tempfile.TemporaryDirectory(prefix="foveate-flap-") as d:
        plant = _Plant(Path(d))
        daemon = obs = None
        try:
            port = _free_port()
            daemon = plant.daemon(port)
            obs = _Observer(port)
            assert _wait_state(port, "PURSUIT", 60.0)
            time.sleep(0.5)
            fds0, threads0 = _counts(daemon.pid)
            t_first = time.monotonic()
            waits: list[float] = []
            for i in range(UNPLUGS):
                t_unplug = time.monotonic()
                control_request(plant.control, {"cmd": "unplug_bus", "for_s": AWAY_S})

                assert _until(lambda u=t_unplug: _event(obs, "bus_lost", u) is not None, 10.0), i
                _t_lost, lost = _event(obs, "bus_lost", t_unplug)
                waits.append(float(lost["next_attempt_s"]))
                assert _until(lambda u=t_unplug: _event(obs, "bus_restored", u) is not None, 20.0)
                t_restored, _ = _event(obs, "bus_restored", t_unplug)
                # Not before the back-off said (nor before the adapter was back) ...
                assert t_restored - t_unplug >= max(AWAY_S, waits[-1]) - 0.05, (i, waits)
                # ... and tracking again each time, by itself, in the same process.
                assert _until(lambda r=t_restored: obs.first_state("PURSUIT", r) is not None, 15.0)
                assert daemon.poll() is None
            t_last = time.monotonic()
            assert t_last - t_first < policy.flap_window_s  # ten unplugs within a minute
            assert waits[0] == 0.0  # a single unplug is retried as soon as the port is back
            assert all(b >= a for a, b in zip(waits, waits[1:], strict=False)), waits
            assert waits[-1] == policy.max_backoff_s == 5.0, waits
            assert waits[1] == policy.first_backoff_s and waits[2] == 2 * policy.first_backoff_s
            kinds = [m["kind"] for t, m in obs.events() if t >= t_first]
            assert kinds.count("bus_lost") == UNPLUGS and kinds.count("bus_restored") == UNPLUGS
            time.sleep(0.5)
            fds1, threads1 = _counts(daemon.pid)
            assert (fds1, threads1) == (fds0, threads0)
        finally:
            if obs is not None:
                obs.close()
            if daemon is not None:
                stop_process(daemon)
            plant.close()
