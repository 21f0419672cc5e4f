"""End to end on the simulated rig: the real driver and dynamixel-sdk over the emulator's
pty, the simulated camera rendering from the servos' true pose, the real detector, and
the loop on a simulated clock."""

from __future__ import annotations

import numpy as np
import pytest

from foveate.control.kinematics import RigKind
from foveate.drivers.control_tables import HardwareFault

from .conftest import sim_config

STILL = {"trajectory": "still", "trajectory_params": {"pan_deg": 20.0, "tilt_deg": 12.0}}


def _events(rig) -> list[tuple[str, str]]:
    return [(e.old.value, e.new.value) for e in rig.events]


def _first_after_saccade(rig, rec) -> float:
    ends = [e.t_s for e in rig.events if e.old.value == "SACCADE"]
    assert ends, f"no saccade ended: {_events(rig)}"
    return ends[0]


def test_acquisition_and_first_saccade_land_within_one_pixel(sim_rig) -> None:
    # Ideal follower: within a pixel is the exact controller's claim for a shaft that
    # follows; on the physical plant the P-only servo stops ~3 ticks short against its
    # friction, and the loop's landing correction brings it in (tested below).
    rig, rec = sim_rig(sim_config(sim=STILL, ideal=True))
    rig.loop.run(lambda: False, duration_s=1.2)
    assert ("IDLE", "SACCADE") in _events(rig)
    t_end = _first_after_saccade(rig, rec)
    err = rec.error_px(since_s=t_end)
    assert len(err) > 10
    assert err[0] < 1.0, f"first error after the saccade: {err[0]:.3f} px"
    assert rig.behaviour.saccade_count == 1


@pytest.mark.parametrize("landing", [True, False])
def test_on_the_physical_plant_the_landing_correction_brings_the_saccade_within_a_pixel(
    sim_rig, landing: bool
) -> None:
    # The P-only servo stops ~3 ticks short against its friction; the landing correction
    # (one goal per axis aimed past by the predicted shortfall) lands it. Without it the
    # first error after the saccade is above a pixel, so the claim is the correction's.
    import dataclasses

    rig, rec = sim_rig(sim_config(sim=STILL, tracking={"desired_px": [420.0, 300.0]}))
    if not landing:
        rig.loop.s = dataclasses.replace(rig.loop.s, landing_max_rad=0.0)
    rig.loop.run(lambda: False, duration_s=1.2)
    t_end = _first_after_saccade(rig, rec)
    err = rec.error_px(since_s=t_end)
    assert len(err) > 10
    if landing:
        assert err[0] < 1.0, f"first error after the saccade: {err[0]:.3f} px"
    else:
        assert err[0] > 1.0, f"lands without the correction ({err[0]:.3f} px): test is moot"


def test_saccade_to_a_desired_point_other_than_the_centre(sim_rig) -> None:
    # Ideal follower, as above (the physical plant: the landing test below).
    rig, rec = sim_rig(sim_config(sim=STILL, ideal=True, tracking={"desired_px": [420.0, 300.0]}))
    rig.loop.run(lambda: False, duration_s=1.2)
    t_end = _first_after_saccade(rig, rec)
    err = rec.error_px(since_s=t_end)
    assert np.allclose(rig.desired_px, [420.0, 300.0])
    assert err[0] < 1.0


def test_pursuit_keeps_a_moving_target_near_the_desired_point(sim_rig) -> None:
    sim = {
        "trajectory": "sinusoid",
        "trajectory_params": {"pan_amplitude_deg": 15.0, "frequency_hz": 0.3},
    }
    rig, rec = sim_rig(sim_config(sim=sim))
    rig.loop.run(lambda: False, duration_s=3.0)
    err = rec.error_px(since_s=1.0)
    assert rec.states()[-1] == "PURSUIT"
    assert np.sqrt(np.mean(err**2)) < 3.0, f"rms {np.sqrt(np.mean(err**2)):.2f} px"
    assert err.max() < 8.0


def test_target_loss_goes_lost_then_holds(sim_rig) -> None:
    sim = {
        "trajectory": "occlusion",
        "trajectory_params": {
            "inner": {"kind": "still", "pan_deg": 5.0, "tilt_deg": 3.0},
            "hidden_s": [[1.0, 4.0]],
        },
    }
    rig, rec = sim_rig(sim_config(sim=sim, tracking={"lost_action": "hold"}))
    rig.loop.run(lambda: False, duration_s=2.5)
    assert ("PURSUIT", "LOST") in _events(rig) or ("SACCADE", "LOST") in _events(rig)
    assert rec.states()[-1] == "LOST"
    # After the coast time the head holds still.
    late = [r for r in rec.records if r.t_s > 1.0 + 0.15 + 0.3 + 0.1]
    assert late and all(np.max(np.abs(r.q_dot)) < 0.03 for r in late[-50:])  # hold creep
    # And the target is picked up again when it reappears.
    rig.loop.run(lambda: False, duration_s=2.0)
    assert rec.states()[-1] in ("PURSUIT", "SACCADE")


def test_servo_fault_stops_motion_first(sim_rig) -> None:
    sim = {
        "trajectory": "sinusoid",
        "trajectory_params": {"pan_amplitude_deg": 20.0, "frequency_hz": 0.4},
    }
    # Ideal follower: on the physical plant the hold's trajectory, which ran ahead of the
    # lagging shaft, comes back at the slowest profile speed (0.024 rad/s): a slow creep.
    rig, rec = sim_rig(sim_config(sim=sim, ideal=True))
    rig.loop.run(lambda: False, duration_s=1.0)
    assert rec.states()[-1] == "PURSUIT"
    rig.sim.bus.servo(2).inject_hardware_fault(HardwareFault.OVERLOAD)
    rig.loop.run(lambda: False, duration_s=0.5)
    assert rec.states()[-1] == "FAULT"
    assert "alert" in (rig.loop.fault_reason or "")
    # The pan servo (healthy) was stopped; the faulted one lost torque by itself.
    assert abs(rig.sim.bus.servo(1).output_velocity_rad_s()) < 0.01
    assert abs(rig.sim.bus.servo(2).output_velocity_rad_s()) < 0.05
    assert rec.records[-1].command["mode"] == "stop"


@pytest.mark.parametrize("kind", ["freeze", "old_timestamps"])
def test_stale_frames_never_drive_motion(sim_rig, kind: str) -> None:
    sim = {
        "trajectory": "sinusoid",
        "trajectory_params": {"pan_amplitude_deg": 20.0, "frequency_hz": 0.4},
    }
    rig, rec = sim_rig(sim_config(sim=sim, tracking={"lost_action": "hold", "coast_s": 0.0}))
    rig.loop.run(lambda: False, duration_s=1.0)
    rig.sim.camera.inject(kind, 2.0)
    rig.loop.run(lambda: False, duration_s=1.0)
    assert rec.states()[-1] == "LOST"
    # Holding: the servo settles on the held goal at most at its slowest profile speed
    # (one unit, 0.229 rpm = 0.024 rad/s); nothing faster is commanded from stale frames.
    late = [r for r in rec.records if r.t_s > 1.0 + 0.5]
    assert all(np.max(np.abs(r.q_dot)) < 0.03 for r in late[-40:])
    if kind == "old_timestamps":
        assert rig.loop.stats.stale_frames > 0


def test_status_messages_follow_the_schema(sim_rig) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    from foveate.daemon.io.reporter import StatusReporter
    from foveate.daemon.io.status import schema

    rig, rec = sim_rig(sim_config(sim=STILL))
    reporter = StatusReporter(
        rig.loop,
        None,
        controller="exact",
        rig=RigKind.PAN_TILT,
        desired_px=rig.desired_px,
        rate_hz=50.0,
        snapshot_s=1.0,
    )
    msgs = []

    def on_tick(r):
        rec(r)
        reporter.on_tick(r)
        if reporter.last is not None and (not msgs or msgs[-1] is not reporter.last):
            msgs.append(reporter.last)

    rig.loop.on_tick = on_tick
    rig.loop.run(lambda: False, duration_s=1.0)
    validator = jsonschema.Draft202012Validator(schema())
    assert len(msgs) > 10
    for m in msgs:
        validator.validate(m)
    assert {m["state"] for m in msgs} >= {"SACCADE", "PURSUIT"}
    assert msgs[-1]["error_px"] is not None and msgs[-1]["error_px"] < 2.0
    # A message that breaks the schema is caught (the check can fail).
    bad = dict(msgs[-1], state="DANCING")
    with pytest.raises(jsonschema.ValidationError):
        validator.validate(bad)


def test_omni_rig_keeps_the_target_on_the_image_axis(sim_rig) -> None:
    from pathlib import Path

    base = str(Path(__file__).resolve().parents[2] / "config" / "sim-omni.toml")
    # Ideal follower (physical plant: 5.7 px rms; its gains are not tuned yet).
    rig, rec = sim_rig(sim_config(base, ideal=True))
    rig.loop.run(lambda: False, duration_s=3.0)
    assert ("IDLE", "SACCADE") in _events(rig)
    err = rec.error_px(since_s=1.0)
    assert len(err) > 100
    assert np.sqrt(np.mean(err**2)) < 3.0, f"rms {np.sqrt(np.mean(err**2)):.2f} px"
    # The platform really turned with the target (amplitude 40 degrees).
    q = np.array([r.q[0] for r in rec.records])
    assert np.ptp(q) > np.radians(20)


def test_marker_target_with_the_aruco_detector(sim_rig) -> None:
    rig, rec = sim_rig(
        # Ideal follower: the first saccade's residual is checked to the pixel.
        sim_config(sim=STILL, ideal=True, camera={"target": "marker"}, detector={"kind": "marker"})
    )
    rig.loop.run(lambda: False, duration_s=1.0)
    t_end = _first_after_saccade(rig, rec)
    err = rec.error_px(since_s=t_end)
    assert err[0] < 1.0 and err[-1] < 1.0


def test_the_loop_tracks_exactly_through_a_known_camera_mount(sim_rig) -> None:
    """An askew, offset camera and a tilt zero error in the plant; the daemon told their
    exact equivalent (pitch folded into the tilt zero) and the target's size: the head
    centres the target as on a perfect rig, and the status says where the range came from."""
    import dataclasses
    import math

    from foveate.control.mount import absorb_pitch, camera_axes
    from foveate.daemon.config.schema import CameraMountSection, SimMountSection
    from foveate.daemon.io.reporter import StatusReporter

    rpy = [1.5, 2.0, -2.5]
    offset = np.array([15.0, -20.0, 25.0])
    rpy_eq, tau = absorb_pitch(np.radians(rpy))
    offset_eq = camera_axes(rpy_eq) @ camera_axes(np.radians(rpy)).T @ offset
    base = sim_config()
    # The ideal follower: on the physical plant the servo stops a few ticks short against
    # friction (2.3 px here), which is the plant's, not the mount's, error.
    cfg = sim_config(
        ideal=True,
        sim={**STILL, "mount": SimMountSection(0.0, -1.5, rpy, offset.tolist())},
        camera={
            "mount": CameraMountSection(
                [float(v) for v in np.degrees(rpy_eq)], [float(v) for v in offset_eq]
            )
        },
        detector={"target_size_m": 2 * base.camera.disc_radius_m},
    )
    tilt = dataclasses.replace(cfg.axes[1], zero_offset_deg=-1.5 + math.degrees(tau))
    cfg = dataclasses.replace(cfg, axes=(cfg.axes[0], tilt))
    rig, rec = sim_rig(cfg)
    reporter = StatusReporter(
        rig.loop,
        None,
        controller="exact",
        rig=RigKind.PAN_TILT,
        desired_px=rig.desired_px,
        rate_hz=50.0,
        snapshot_s=1.0,
    )

    def on_tick(r):
        rec(r)
        reporter.on_tick(r)

    rig.loop.on_tick = on_tick
    rig.loop.run(lambda: False, duration_s=1.2)
    msg = reporter.last
    assert msg is not None and msg["range_source"] == "size"
    distance = rig.sim.camera.truth(rig.clock.now_s()).distance_m
    assert msg["range_m"] == pytest.approx(distance, rel=0.05)
    truth = rig.sim.camera.truth(rig.clock.now_s())
    assert np.linalg.norm(truth.target_px - rig.desired_px) < 1.0
