"""The driver's register map agrees with the full control tables of the emulator."""

from __future__ import annotations

import math

import pytest

from foveate.drivers.control_tables import get_model
from foveate.drivers.dynamixel_registers import FAMILIES, family_of


@pytest.mark.parametrize(
    "family, model", [(f, m) for f in FAMILIES for m in f.models], ids=lambda v: str(v)[:24]
)
def test_every_register_matches_the_control_table(family, model) -> None:
    spec = get_model(model)
    assert spec.protocol == family.protocol
    assert spec.model_number == family.models[model]
    assert spec.velocity_unit_rpm == pytest.approx(family.velocity_unit_rpm)
    span_rad = math.radians(spec.position_span_deg)
    assert family.rad_per_tick == pytest.approx(span_rad / spec.ticks_per_rev)
    for name, reg in family.registers.items():
        field = spec.field(name)
        assert (field.address, field.size) == (reg.address, reg.size), name
    if family.bus_watchdog:
        assert spec.field("bus_watchdog").area == "RAM"
    for m in family.fast_sync_read_models:
        assert get_model(m).supports_fast_sync_read, m


def test_unknown_model_names_the_supported_ones() -> None:
    with pytest.raises(ValueError, match="XM430-W350"):
        family_of("XM999")
