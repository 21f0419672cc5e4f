"""Shared helpers for the daemon tests: simulated rigs on a simulated clock."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from foveate.daemon.config import schema as config_mod
from foveate.daemon.config.schema import Config
from foveate.daemon.io.reporter import image_error_px
from foveate.sim_backend.plant import Dynamics


def sim_config(
    base: str | None = None, *, ideal: bool = False, **sections: dict[str, Any]
) -> Config:
    """A simulated rig (default: the embedded one; or a config file) in simulated time,
    with per-section overrides; ``ideal=True``: servos on the ideal follower instead of the
    physical plant (for the claims that hold only for a shaft that follows exactly)."""
    cfg = config_mod.load(base) if base else config_mod.load_default()
    dynamics = Dynamics.IDEAL if ideal else cfg.sim.dynamics
    cfg = dataclasses.replace(
        cfg, sim=dataclasses.replace(cfg.sim, realtime=False, dynamics=dynamics)
    )
    for name, values in sections.items():
        section = getattr(cfg, name)
        cfg = dataclasses.replace(cfg, **{name: dataclasses.replace(section, **values)})
    return cfg


class Recorder:
    """Collects tick records and the ground truth at each tick."""

    def __init__(self, rig: Any) -> None:
        self.rig = rig
        self.records: list[Any] = []
        self.truth: list[Any] = []

    def __call__(self, rec: Any) -> None:
        self.records.append(rec)
        self.truth.append(self.rig.sim.camera.truth(rec.t_s))

    def error_px(self, since_s: float = 0.0) -> np.ndarray:
        """True distance of the target from the desired point, per tick (visible ticks)."""
        out = []
        for rec, tr in zip(self.records, self.truth, strict=True):
            if rec.t_s >= since_s and tr.visible and tr.target_px is not None:
                out.append(
                    image_error_px(self.rig.config.rig.kind, tr.target_px, self.rig.desired_px)
                )
        return np.array(out)

    def states(self) -> list[str]:
        return [r.state.value for r in self.records]


@pytest.fixture
def sim_rig() -> Iterator[Any]:
    """A factory of simulated rigs, all closed at the end of the test."""
    from foveate.daemon.app.rig import build

    rigs: list[Any] = []

    def make(cfg: Config) -> tuple[Any, Recorder]:
        rig = build(cfg)
        rigs.append(rig)
        rec = Recorder(rig)
        rig.loop.on_tick = rec
        return rig, rec

    yield make
    for rig in rigs:
        rig.close()
