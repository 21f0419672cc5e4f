"""Failure paths of the loop and the head: stalls, port errors, write failures, reboots,
live reloads and the search sweep, on the simulated rig."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from foveate.drivers.dynamixel_port import PortError

from .conftest import sim_config

STILL = {
    "trajectory": "sinusoid",
    "trajectory_params": {"pan_amplitude_deg": 10.0, "frequency_hz": 0.3},
}


def test_a_stall_longer_than_the_watchdog_is_recovered(sim_rig) -> None:
    rig, rec = sim_rig(sim_config(sim=STILL))
    stalled = []

    def on_tick(r) -> None:
        rec(r)
        if r.t_s > 1.0 and not stalled:
            stalled.append(r.t_s)
            rig.clock.advance(0.3)  # nothing reaches the servos for 300 ms: watchdog expires

    rig.loop.on_tick = on_tick
    rig.loop.run(lambda: False, duration_s=3.0)
    assert rig.head.watchdog_expired() == []
    err = rec.error_px(since_s=2.2)
    assert np.sqrt(np.mean(err**2)) < 3.0
    assert rec.states()[-1] == "PURSUIT"


def test_a_transient_port_error_does_not_jam_the_bus(sim_rig) -> None:
    rig, rec = sim_rig(sim_config(sim=STILL))
    rig.loop.run(lambda: False, duration_s=0.5)
    port = rig.head.port
    real = port.readPort
    calls = [0]

    def flaky(length: int) -> bytes:
        calls[0] += 1
        if calls[0] == 1:
            port.is_using = True
            raise PortError("device reports readiness to read but returned no data")
        return real(length)

    port.readPort = flaky
    rig.loop.run(lambda: False, duration_s=0.5)
    assert rec.states()[-1] == "PURSUIT"
    assert rig.loop.stats.bus_read_failures <= 2


def test_a_failed_goal_write_enters_fault_with_the_head_stopped(sim_rig) -> None:
    rig, rec = sim_rig(sim_config(sim=STILL))
    rig.loop.run(lambda: False, duration_s=0.8)
    port = rig.head.port
    real = port.writePort
    broken = [True]

    def fail_sync_write(packet):  # the goal sync write fails once, reads keep working
        if broken[0] and len(packet) > 20:
            broken[0] = False
            raise PortError("write failed: EIO")
        return real(packet)

    port.writePort = fail_sync_write
    rig.loop.run(lambda: False, duration_s=0.3)
    assert rec.states()[-1] == "FAULT"
    assert "bus write failed" in (rig.loop.fault_reason or "")
    assert abs(rig.sim.bus.servo(1).output_velocity_rad_s()) < 0.05


def test_rebooting_one_servo_keeps_the_other_axis_powered(sim_rig) -> None:
    rig, _ = sim_rig(sim_config(sim=STILL))
    rig.loop.run(lambda: False, duration_s=0.3)
    writes = []
    real = rig.head._write

    def spy(sid, name, value):
        writes.append((sid, name, value))
        real(sid, name, value)

    rig.head._write = spy
    import threading
    import time

    stop = threading.Event()

    def tick() -> None:
        while not stop.is_set():
            rig.clock.advance(0.01)
            time.sleep(0.001)

    t = threading.Thread(target=tick, daemon=True)
    t.start()
    try:
        rig.head.reboot(2, wait_s=5.0)
    finally:
        stop.set()
        t.join()
    assert (1, "torque_enable", 0) not in writes
    assert (2, "torque_enable", 1) in writes
    assert rig.head.watchdog_expired() == []


def test_reload_applies_the_tracking_keys(tmp_path) -> None:
    from pathlib import Path

    from foveate.daemon.app.service import Daemon
    from foveate.daemon.config import schema as config_mod

    base = (Path(__file__).resolve().parents[2] / "config" / "default.toml").read_text()
    base = (
        base.replace("realtime = true", "realtime = false").replace(
            'endpoint = "tcp://127.0.0.1:7710"', 'endpoint = "tcp://127.0.0.1:*"'
        )
        + "\n[commands]\nendpoint = 'tcp://127.0.0.1:*'\n"
        + "\n[preview]\nendpoint = 'tcp://127.0.0.1:*'\n"
    )
    path = tmp_path / "rig.toml"
    path.write_text(base)
    daemon = Daemon(config_mod.load(path), config_path=str(path))
    daemon.start()
    try:
        path.write_text(
            base.replace(
                'controller = "exact"',
                'controller = "exact"\nlost_action = "search"\n'
                "saccade_threshold_deg = 9.0\ndesired_px = [400.0, 260.0]",
            ).replace("[estimator]\n", "[estimator]\naccel_psd = 3.0\n")
        )
        daemon.reload()
        rig = daemon.rig
        assert rig.behaviour.cfg.lost_action == "search"
        assert np.isclose(rig.behaviour.cfg.saccade_threshold_rad, np.radians(9.0))
        assert np.allclose(rig.desired_px, [400.0, 260.0])
        assert rig.loop.kf.q == 3.0
    finally:
        daemon.shutdown()


def test_a_desired_point_outside_the_image_is_refused_at_start_and_on_reload(tmp_path) -> None:
    from pathlib import Path

    from foveate.daemon.app.service import CommandError, Daemon
    from foveate.daemon.config import schema as config_mod

    base = (Path(__file__).resolve().parents[2] / "config" / "default.toml").read_text()
    base = (
        base.replace("realtime = true", "realtime = false").replace(
            'endpoint = "tcp://127.0.0.1:7710"', 'endpoint = "tcp://127.0.0.1:*"'
        )
        + "\n[commands]\nendpoint = 'tcp://127.0.0.1:*'\n"
    )
    bad = base.replace('controller = "exact"', 'controller = "exact"\ndesired_px = [9999.0, -50.0]')
    path = tmp_path / "rig.toml"
    path.write_text(bad)
    with pytest.raises(config_mod.ConfigError, match=r"tracking\.desired_px.*outside"):
        Daemon(config_mod.load(path), config_path=str(path)).start()
    path.write_text(base)
    daemon = Daemon(config_mod.load(path), config_path=str(path))
    daemon.start()
    try:
        before = daemon.rig.desired_px.copy(), daemon.rig.loop.x_d.copy()
        path.write_text(bad)
        with pytest.raises(CommandError, match="old one keeps running.*desired_px"):
            daemon.reload()
        assert np.array_equal(daemon.rig.desired_px, before[0])
        assert np.array_equal(daemon.rig.loop.x_d, before[1])
        assert daemon.cfg.tracking.desired_px == []
    finally:
        daemon.shutdown()


def test_reload_of_a_catadioptric_rig_keeps_the_derived_angles(tmp_path) -> None:
    """Deadband and measurement sigma are pixels over the angular scale K[0,0]·(m−l) of
    the mirror (Eq. 54), at start-up and after a reload alike."""
    from pathlib import Path

    from foveate.daemon.app.service import Daemon
    from foveate.daemon.config import schema as config_mod

    text = (Path(__file__).resolve().parents[2] / "config" / "sim-omni.toml").read_text()
    text = text.replace("mirror_p = 0.5", "mirror_p = 1.5")  # m - l = 2p: a scale of 3
    text += (
        "\n[status]\nendpoint = 'tcp://127.0.0.1:*'\n\n[commands]\nendpoint = 'tcp://127.0.0.1:*'\n"
        "\n[preview]\nendpoint = 'tcp://127.0.0.1:*'\n"
    )
    path = tmp_path / "omni.toml"
    path.write_text(text)
    cfg = config_mod.load(path)
    daemon = Daemon(cfg, config_path=str(path))
    daemon.start()
    try:
        rig = daemon.rig
        cam = rig.camera
        px_per_rad = cam.K[0, 0] * (cam.m - cam.l)
        assert abs(cam.m - cam.l - 3.0) < 1e-12  # the scale matters on this rig
        deadband = cfg.tracking.deadband_px / px_per_rad
        sigma = cfg.estimator.meas_sigma_px / px_per_rad
        before = (rig.loop.controller.deadband_rad, rig.loop.kf.r, rig.loop.s.meas_sigma_rad)
        assert np.allclose(before, [deadband, sigma, sigma], rtol=1e-12)
        daemon.reload()
        after = (rig.loop.controller.deadband_rad, rig.loop.kf.r, rig.loop.s.meas_sigma_rad)
        assert after == before
    finally:
        daemon.shutdown()


def test_search_sweeps_both_sides_of_where_it_started(sim_rig) -> None:
    sim = {
        "trajectory": "occlusion",
        "trajectory_params": {
            "inner": {"kind": "still", "pan_deg": 5.0},
            "hidden_s": [[0.8, 60.0]],
        },
    }
    rig, rec = sim_rig(
        # Ideal follower: the sweep's reach is checked against the commanded range.
        sim_config(
            ideal=True,
            sim=sim,
            tracking={"lost_action": "search", "lost_timeout_s": 0.2, "coast_s": 0.1},
        )
    )
    rig.loop.run(lambda: False, duration_s=12.0)
    pans = np.degrees([r.q[0] for r in rec.records if r.action.value == "search"])
    assert len(pans) > 100
    start = pans[0]
    amp = np.degrees(rig.loop.s.search_amplitude_rad)
    assert pans.max() > start + 0.8 * amp and pans.min() < start - 0.8 * amp
    assert pans.max() < start + 1.2 * amp and pans.min() > start - 1.2 * amp
    assert dataclasses.is_dataclass(rig.loop.s)
