"""The per-tick records of the hardware interfaces: fields, defaults, immutability."""

from __future__ import annotations

import numpy as np
import pytest

from foveate.drivers.interfaces import BusErrorKind, CommandReport, HeadState


def test_head_state_fields_and_defaults() -> None:
    q, v = np.array([0.1, -0.2]), np.array([0.0, 0.5])
    s = HeadState(q, v, 12.5, True)
    assert s.positions_rad is q and s.velocities_rad_s is v
    assert (s.t_s, s.fresh, s.alert, s.error, s.error_kind) == (12.5, True, False, None, None)
    failed = HeadState(q, v, 1.0, fresh=False, error="timeout", error_kind=BusErrorKind.TIMEOUT)
    assert not failed.fresh and failed.error == "timeout"
    assert failed.error_kind is BusErrorKind.TIMEOUT


def test_records_cannot_be_changed() -> None:
    s = HeadState(np.zeros(2), np.zeros(2), 0.0, True)
    rep = CommandReport(np.zeros(2), (False, True), True)
    with pytest.raises(AttributeError):
        s.fresh = False  # type: ignore[misc]
    with pytest.raises(AttributeError):
        rep.ok = False  # type: ignore[misc]
    assert rep.clamped == (False, True) and rep.ok
