"""``look_at``: the exact saccade to a clicked pixel, from the pose at that frame's exposure.

Checked against first principles: the ray of the clicked pixel (through the camera model,
distortion included) at the exposure pose must, after the saccade, be imaged at the
desired point — using rotation matrices (Eq. 45: R(Θ) = Rx(-α_t) Ry(-α_p)), not the law.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from foveate.daemon.app.service import CommandError, Daemon
from foveate.daemon.core.behaviour import State

from .conftest import sim_config

STILL = {"trajectory": "still", "trajectory_params": {"pan_deg": 20.0, "tilt_deg": 12.0}}
ANY = "tcp://127.0.0.1:*"


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _R(q: Any) -> np.ndarray:
    """World → camera rotation of the Fick head at pose ``q = (α_p, α_t)``."""
    return _rx(-q[1]) @ _ry(-q[0])


@pytest.fixture
def daemon() -> Iterator[Daemon]:
    cfg = sim_config(
        sim=STILL,
        status={"endpoint": ANY},
        commands={"endpoint": ANY},
        preview={"endpoint": ANY},
        camera={"distortion": [-0.12, 0.03, 0.0, 0.0, 0.0]},
    )
    d = Daemon(cfg)
    d.start()
    yield d
    d.shutdown()


def _run(d: Daemon, duration_s: float, states: list[State] | None = None) -> None:
    if states is not None:
        inner = d.rig.loop.on_tick

        def record(rec: Any) -> None:
            states.append(rec.state)
            inner(rec)

        d.rig.loop.on_tick = record
    try:
        d.run(duration_s=duration_s)
    finally:
        if states is not None:
            d.rig.loop.on_tick = inner


def test_look_at_makes_the_exact_saccade_then_holds_idle_until_resume(daemon: Daemon) -> None:
    _run(daemon, 1.0)
    seq = daemon.rig.perception.seq_span()[1] - 3  # a frame some ticks old
    u, v = 90.0, 400.0
    res = daemon.look_at(u, v, frame_seq=seq)
    assert daemon.rig.behaviour.state is State.SACCADE
    states: list[State] = []
    _run(daemon, 1.0, states)
    assert states[0] is State.SACCADE and states[-1] is State.IDLE
    assert State.PURSUIT not in states  # tracking paused: no acquisition of the ball
    q_exp, goal = np.array(res["q_exposure_rad"]), np.array(res["goal_rad"])
    # The joints went to the goal (sent unclamped here).
    assert res["clamped"] == [False, False]
    q_now = daemon.rig.head.read_state().positions_rad
    assert np.allclose(q_now, goal, atol=math.radians(0.3))
    # First principles: the desired point's ray at the goal is the clicked pixel's ray at
    # the exposure pose.
    x_d = daemon.rig.loop.x_d
    ray_world = _R(goal).T @ np.array([x_d[0], x_d[1], 1.0])
    c = _R(q_exp) @ ray_world
    px = daemon.rig.camera.to_pixels(c[:2] / c[2])
    assert np.allclose(px, [u, v], atol=1e-6)
    # The exposure pose is the history's pose at that frame's capture time.
    t_cap = daemon.rig.perception.capture_time(seq)
    assert t_cap is not None
    # Distortion mattered: ignoring it gives another point.
    pinhole = np.linalg.solve(daemon.rig.camera.K, [u, v, 1.0])[:2]
    assert not np.allclose(c[:2] / c[2], pinhole, atol=1e-3)
    daemon.resume()
    states.clear()
    _run(daemon, 1.5, states)
    assert State.PURSUIT in states


def test_look_at_uses_the_pose_at_the_frame_exposure(daemon: Daemon) -> None:
    # Move the head, so that old frames were taken from another pose.
    _run(daemon, 1.0)
    daemon.pause()
    daemon.rig.head.command_position(np.radians([-25.0, 5.0]))
    _run(daemon, 0.4)
    old_seq = daemon.rig.perception.seq_span()[1]
    t_old = daemon.rig.perception.capture_time(old_seq)
    daemon.rig.head.command_position(np.radians([15.0, -8.0]))
    _run(daemon, 0.15)  # mid-move
    res = daemon.look_at(320.0, 240.0, frame_seq=old_seq)
    want = daemon.rig.loop.history.at(t_old)[0]
    assert np.allclose(res["q_exposure_rad"], want)
    newest = daemon.look_at(320.0, 240.0)
    assert not np.allclose(newest["q_exposure_rad"], want, atol=1e-3)


def test_look_at_refusals(daemon: Daemon) -> None:
    _run(daemon, 0.5)
    with pytest.raises(CommandError, match="outside the 640x480 image"):
        daemon.look_at(640.0, 10.0)
    with pytest.raises(CommandError, match="outside"):
        daemon.look_at(-1.0, 10.0)
    span = daemon.rig.perception.seq_span()
    with pytest.raises(CommandError, match="not been captured yet"):
        daemon.look_at(10.0, 10.0, frame_seq=span[1] + 100)
    with pytest.raises(CommandError, match="older than the pose history"):
        daemon.look_at(10.0, 10.0, frame_seq=max(span[0] - 1, 0) - 1000)
    q_before = daemon.rig.head.read_state().positions_rad
    daemon.rig.loop._enter_fault(daemon.rig.clock.now_s(), "test fault")
    with pytest.raises(CommandError, match="FAULT"):
        daemon.look_at(100.0, 100.0)
    assert np.allclose(daemon.rig.head.read_state().positions_rad, q_before, atol=1e-2)


def test_look_at_is_clamped_to_the_limits() -> None:
    cfg = sim_config(
        sim=STILL,
        status={"endpoint": ANY},
        commands={"endpoint": ANY},
        preview={"endpoint": ANY},
    )
    import dataclasses

    pan = dataclasses.replace(cfg.axes[0], min_deg=-10.0, max_deg=10.0)
    cfg = dataclasses.replace(cfg, axes=(pan, cfg.axes[1]))
    d = Daemon(cfg)
    d.start()
    try:
        _run(d, 0.3)
        res = d.look_at(5.0, 240.0)  # far left: beyond -10° of pan
        assert res["clamped"][0] is True
        assert res["q_rad"][0] == pytest.approx(math.radians(-10.0))
        assert res["goal_rad"][0] < math.radians(-10.0)
    finally:
        d.shutdown()
