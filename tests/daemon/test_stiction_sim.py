"""The pursuit's stiction compensation end to end on the simulated rig (physical plant:
firmware P-only position loop, motor, friction): a small, steady error that the servo's
friction would keep is closed; on the ideal follower nothing changes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from foveate.daemon.bench.scoreboard import settle_writes

from .conftest import sim_config

#: A still target 2 px from the desired point (f = 400 px): pursuit, no saccade. Without
#: the compensation the tilt stops about a pixel short, where its correction asks for a
#: goal under what breaks the servo free, and stays there.
STILL = {"trajectory": "still", "trajectory_params": {"pan_deg": 0.0, "tilt_deg": 0.0}}
DESIRED = {"desired_px": [320.0, 238.0]}
ON = {"stiction_max_deg": 0.516}


def _run(sim_rig, *, ideal: bool, on: bool):
    loop = ON if on else {}
    # Reply timeouts are real time: generous, as the scoreboard's, on a loaded machine.
    bus = {"latency_ms": 50.0}
    cfg = sim_config(sim=STILL, ideal=ideal, tracking=DESIRED, loop=loop, bus=bus)
    rig, rec = sim_rig(cfg)
    settle_writes(rig)  # reproducible: every command taken in before the clock moves on
    rig.loop.run(lambda: False, duration_s=1.0)
    assert rig.behaviour.saccade_count == 0, "the test wants pursuit only"
    assert not sum(rig.head.errors.values()), "a reply was lost: the run is not the same"
    return rig, rec


@pytest.mark.parametrize("on", [True, False])
def test_on_the_physical_plant_the_compensation_closes_a_static_error(sim_rig, on) -> None:
    rig, rec = _run(sim_rig, ideal=False, on=on)
    late = rec.error_px(since_s=rec.records[-1].t_s - 0.3)
    assert len(late) > 30
    if on:
        assert rig.loop.stiction.boosts > 0
        assert float(np.max(late)) < 0.5, f"error left: {np.max(late):.3f} px"
    else:
        assert float(np.min(late)) > 0.8, f"closes without it ({np.min(late):.3f} px): moot"


def test_on_the_ideal_follower_the_commands_are_the_same(sim_rig) -> None:
    runs = [_run(sim_rig, ideal=True, on=on) for on in (True, False)]
    assert runs[0][0].loop.stiction.boosts == 0
    sent = [[r.command for r in rec.records] for _, rec in runs]
    assert len(sent[0]) == len(sent[1]) > 100
    assert sent[0] == sent[1]
    on, off = runs[0][0].loop.s.stiction, runs[1][0].loop.s.stiction
    assert on.max_rad > 0.0 == off.max_rad
    assert dataclasses.replace(on, max_rad=0.0) == off  # the only difference
