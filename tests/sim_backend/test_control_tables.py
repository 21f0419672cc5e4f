"""Structure and behaviour of the control tables in ``foveate.drivers.control_tables``."""

from __future__ import annotations

import dataclasses
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.drivers.control_tables import (
    MODELS,
    Field,
    ModelSpec,
    UnknownFieldError,
    UnknownModelError,
    get_model,
    model_by_number,
)

REQUIRED = ("XM430-W350", "XL430-W250", "XM540-W270", "XL330-M288", "MX-28(2.0)", "AX-12A", "MX-28")
ALL = sorted(MODELS)
P2 = [n for n in ALL if MODELS[n].protocol == 2]
P1 = [n for n in ALL if MODELS[n].protocol == 1]

# Canonical names the emulator relies on, with the area and access they must have.
P2_CANONICAL = {
    "model_number": ("EEPROM", "R"),
    "model_information": ("EEPROM", "R"),
    "firmware_version": ("EEPROM", "R"),
    "id": ("EEPROM", "RW"),
    "baud_rate": ("EEPROM", "RW"),
    "return_delay_time": ("EEPROM", "RW"),
    "drive_mode": ("EEPROM", "RW"),
    "operating_mode": ("EEPROM", "RW"),
    "secondary_id": ("EEPROM", "RW"),
    "protocol_type": ("EEPROM", "RW"),
    "homing_offset": ("EEPROM", "RW"),
    "moving_threshold": ("EEPROM", "RW"),
    "temperature_limit": ("EEPROM", "RW"),
    "max_voltage_limit": ("EEPROM", "RW"),
    "min_voltage_limit": ("EEPROM", "RW"),
    "pwm_limit": ("EEPROM", "RW"),
    "velocity_limit": ("EEPROM", "RW"),
    "max_position_limit": ("EEPROM", "RW"),
    "min_position_limit": ("EEPROM", "RW"),
    "shutdown": ("EEPROM", "RW"),
    "torque_enable": ("RAM", "RW"),
    "led": ("RAM", "RW"),
    "status_return_level": ("RAM", "RW"),
    "registered_instruction": ("RAM", "R"),
    "hardware_error_status": ("RAM", "R"),
    "velocity_i_gain": ("RAM", "RW"),
    "velocity_p_gain": ("RAM", "RW"),
    "position_d_gain": ("RAM", "RW"),
    "position_i_gain": ("RAM", "RW"),
    "position_p_gain": ("RAM", "RW"),
    "feedforward_2nd_gain": ("RAM", "RW"),
    "feedforward_1st_gain": ("RAM", "RW"),
    "bus_watchdog": ("RAM", "RW"),
    "goal_pwm": ("RAM", "RW"),
    "goal_velocity": ("RAM", "RW"),
    "profile_acceleration": ("RAM", "RW"),
    "profile_velocity": ("RAM", "RW"),
    "goal_position": ("RAM", "RW"),
    "realtime_tick": ("RAM", "R"),
    "moving": ("RAM", "R"),
    "moving_status": ("RAM", "R"),
    "present_pwm": ("RAM", "R"),
    "present_velocity": ("RAM", "R"),
    "present_position": ("RAM", "R"),
    "velocity_trajectory": ("RAM", "R"),
    "position_trajectory": ("RAM", "R"),
    "present_input_voltage": ("RAM", "R"),
    "present_temperature": ("RAM", "R"),
    "indirect_address_1": ("RAM", "RW"),
    "indirect_data_1": ("RAM", "RW"),
}
P1_CANONICAL = {
    "model_number": ("EEPROM", "R"),
    "firmware_version": ("EEPROM", "R"),
    "id": ("EEPROM", "RW"),
    "baud_rate": ("EEPROM", "RW"),
    "return_delay_time": ("EEPROM", "RW"),
    "cw_angle_limit": ("EEPROM", "RW"),
    "ccw_angle_limit": ("EEPROM", "RW"),
    "temperature_limit": ("EEPROM", "RW"),
    "min_voltage_limit": ("EEPROM", "RW"),
    "max_voltage_limit": ("EEPROM", "RW"),
    "max_torque": ("EEPROM", "RW"),
    "status_return_level": ("EEPROM", "RW"),
    "alarm_led": ("EEPROM", "RW"),
    "shutdown": ("EEPROM", "RW"),
    "torque_enable": ("RAM", "RW"),
    "led": ("RAM", "RW"),
    "goal_position": ("RAM", "RW"),
    "moving_speed": ("RAM", "RW"),
    "torque_limit": ("RAM", "RW"),
    "present_position": ("RAM", "R"),
    "present_speed": ("RAM", "R"),
    "present_load": ("RAM", "R"),
    "present_voltage": ("RAM", "R"),
    "present_temperature": ("RAM", "R"),
    "registered": ("RAM", "R"),
    "moving": ("RAM", "R"),
    "lock": ("RAM", "RW"),
    "punch": ("RAM", "RW"),
}
P2_SIGNED = (
    "homing_offset",
    "bus_watchdog",
    "goal_pwm",
    "goal_velocity",
    "goal_position",
    "present_pwm",
    "present_velocity",
    "present_position",
    "velocity_trajectory",
    "position_trajectory",
)
PRESENT_VALUES_P2 = (
    "present_pwm",
    "present_velocity",
    "present_position",
    "velocity_trajectory",
    "position_trajectory",
    "present_input_voltage",
    "present_temperature",
)


def _fits(value: int, size: int, signed: bool) -> bool:
    bits = 8 * size
    if signed:
        return -(1 << (bits - 1)) <= value < (1 << (bits - 1))
    return 0 <= value < (1 << bits)


def test_all_required_models_present_and_keyed_by_name() -> None:
    assert set(REQUIRED) <= set(MODELS)
    for name, spec in MODELS.items():
        assert spec.name == name


@pytest.mark.parametrize("name", ALL)
def test_fields_sorted_and_not_overlapping(name: str) -> None:
    fields = MODELS[name].fields
    assert [f.address for f in fields] == sorted(f.address for f in fields)
    for prev, nxt in zip(fields, fields[1:], strict=False):
        assert prev.address + prev.size <= nxt.address, (prev.name, nxt.name)


@pytest.mark.parametrize("name", ALL)
def test_field_attributes_are_well_formed(name: str) -> None:
    names = [f.name for f in MODELS[name].fields]
    assert len(names) == len(set(names))
    for f in MODELS[name].fields:
        assert re.fullmatch(r"[a-z][a-z0-9_]*", f.name), f.name
        assert f.size in (1, 2, 4), f.name
        assert f.access in ("R", "RW"), f.name
        assert f.area in ("EEPROM", "RAM"), f.name
        assert f.address >= 0


@pytest.mark.parametrize("name", ALL)
def test_eeprom_before_ram(name: str) -> None:
    spec = MODELS[name]
    areas = [f.area for f in spec.fields]
    first_ram = areas.index("RAM")
    assert all(a == "EEPROM" for a in areas[:first_ram])
    assert all(a == "RAM" for a in areas[first_ram:])
    boundary = 64 if spec.protocol == 2 else 24
    for f in spec.fields:
        if f.area == "EEPROM":
            assert f.address + f.size <= boundary, f.name
        else:
            assert f.address >= boundary, f.name


@pytest.mark.parametrize("name", ALL)
def test_defaults_and_bounds_consistent(name: str) -> None:
    for f in MODELS[name].fields:
        if f.minimum is not None and f.maximum is not None:
            assert f.minimum <= f.maximum, f.name
        for value in (f.default, f.minimum, f.maximum):
            if value is not None:
                assert _fits(value, f.size, f.signed), (f.name, value)
        if f.default is not None:
            if f.minimum is not None:
                assert f.default >= f.minimum, f.name
            if f.maximum is not None:
                assert f.default <= f.maximum, f.name
        if f.minimum is not None and f.minimum < 0:
            assert f.signed, f.name


@pytest.mark.parametrize("name", P2)
def test_protocol2_canonical_fields(name: str) -> None:
    spec = MODELS[name]
    for field_name, (area, access) in P2_CANONICAL.items():
        f = spec.field(field_name)
        assert (f.area, f.access) == (area, access), field_name
    for field_name in P2_SIGNED:
        assert spec.field(field_name).signed, field_name
    for field_name in PRESENT_VALUES_P2:
        assert spec.field(field_name).default is None, field_name
    # Exactly one of current / load sensing.
    has_current = "present_current" in {f.name for f in spec.fields}
    has_load = "present_load" in {f.name for f in spec.fields}
    assert has_current != has_load
    if has_current:
        assert spec.field("goal_current").area == "RAM"
        assert spec.field("current_limit").area == "EEPROM"


@pytest.mark.parametrize("name", P1)
def test_protocol1_canonical_fields(name: str) -> None:
    spec = MODELS[name]
    for field_name, (area, access) in P1_CANONICAL.items():
        f = spec.field(field_name)
        assert (f.area, f.access) == (area, access), field_name
    for field_name in ("present_position", "present_speed", "present_load", "present_voltage"):
        assert spec.field(field_name).default is None, field_name


@pytest.mark.parametrize("name", ALL)
def test_model_number_register_matches_spec(name: str) -> None:
    spec = MODELS[name]
    assert spec.field("model_number").address == 0
    assert spec.field("model_number").default == spec.model_number
    assert 0 < spec.firmware_version < 256
    assert spec.field("status_return_level").default == 2
    assert spec.field("return_delay_time").default == 250


@pytest.mark.parametrize("name", P2)
def test_goal_bounds_follow_their_limit_registers(name: str) -> None:
    spec = MODELS[name]
    vel_max = spec.field("velocity_limit").maximum
    assert vel_max is not None
    gv = spec.field("goal_velocity")
    assert (gv.minimum, gv.maximum) == (-vel_max, vel_max)
    pwm_max = spec.field("pwm_limit").maximum
    assert pwm_max is not None
    gp = spec.field("goal_pwm")
    assert (gp.minimum, gp.maximum) == (-pwm_max, pwm_max)
    if "goal_current" in {f.name for f in spec.fields}:
        cur_max = spec.field("current_limit").maximum
        assert cur_max is not None
        gc = spec.field("goal_current")
        assert (gc.minimum, gc.maximum) == (-cur_max, cur_max)
    # Position limits span one revolution of the encoder.
    for limit in ("min_position_limit", "max_position_limit"):
        f = spec.field(limit)
        assert (f.minimum, f.maximum) == (0, spec.ticks_per_rev - 1)
    assert spec.field("max_position_limit").default == spec.ticks_per_rev - 1
    # The extended-position bound stored for goal_position contains the one-turn range.
    goal = spec.field("goal_position")
    assert goal.minimum is not None and goal.maximum is not None
    assert goal.minimum < 0 and goal.maximum >= spec.ticks_per_rev - 1


@pytest.mark.parametrize("name", P2)
def test_indirect_addresses_default_to_their_data_bytes(name: str) -> None:
    spec = MODELS[name]
    addresses = [f for f in spec.fields if f.name.startswith("indirect_address_")]
    data = [f for f in spec.fields if f.name.startswith("indirect_data_")]
    assert len(addresses) == len(data) and len(addresses) in (28, 56)
    for a in addresses:
        n = int(a.name.rsplit("_", 1)[1])
        d = spec.field(f"indirect_data_{n}")
        assert a.default == d.address
        assert a.size == 2 and d.size == 1
        assert a.maximum is not None and a.maximum == spec.table_size - 1
        assert a.minimum == 64


@pytest.mark.parametrize("name", ALL)
def test_lookup_methods_agree_with_fields(name: str) -> None:
    spec = MODELS[name]
    owner: dict[int, Field] = {}
    for f in spec.fields:
        assert spec.field(f.name) is f
        assert spec.field_at(f.address) is f
        for a in range(f.address, f.address + f.size):
            owner[a] = f
    for a in range(-2, spec.table_size + 8):
        assert spec.covering(a) is owner.get(a)
        covering = spec.covering(a)
        starts = covering is not None and covering.address == a
        assert (spec.field_at(a) is not None) == starts
    last = spec.fields[-1]
    assert spec.table_size == last.address + last.size
    assert spec.covering(spec.table_size) is None


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(ALL), st.integers(min_value=-10, max_value=700))
def test_covering_contains_address(name: str, address: int) -> None:
    spec = MODELS[name]
    f = spec.covering(address)
    if f is not None:
        assert f.address <= address < f.address + f.size
        assert spec.field_at(f.address) is f
    else:
        assert all(not (g.address <= address < g.address + g.size) for g in spec.fields)


def test_unknown_field_error_names_model_and_field() -> None:
    spec = get_model("XL430-W250")
    with pytest.raises(UnknownFieldError) as info:
        spec.field("goal_current")  # XL430 has no current sensing
    assert isinstance(info.value, KeyError)
    assert "XL430-W250" in str(info.value) and "goal_current" in str(info.value)


def test_get_model_unknown_lists_known_names() -> None:
    with pytest.raises(UnknownModelError) as info:
        get_model("XM430-W999")
    assert isinstance(info.value, KeyError)
    text = str(info.value)
    assert "XM430-W999" in text
    for name in REQUIRED:
        assert name in text


@pytest.mark.parametrize("name", ALL)
def test_model_by_number_round_trip(name: str) -> None:
    spec = MODELS[name]
    assert model_by_number(spec.protocol, spec.model_number) is spec
    other = 1 if spec.protocol == 2 else 2
    with pytest.raises(UnknownModelError):
        model_by_number(other, spec.model_number)


def test_model_by_number_unknown_names_number_and_protocol() -> None:
    with pytest.raises(UnknownModelError) as info:
        model_by_number(2, 4242)
    assert isinstance(info.value, KeyError)
    assert "4242" in str(info.value) and "protocol 2" in str(info.value)


def test_model_numbers_unique_per_protocol() -> None:
    keys = [(s.protocol, s.model_number) for s in MODELS.values()]
    assert len(keys) == len(set(keys))


def test_specs_are_frozen() -> None:
    spec = get_model("XM430-W350")
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.name = "other"  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.fields[0].address = 5  # type: ignore[misc]


def _spec_with(fields: tuple[Field, ...], name: str = "TEST-1") -> ModelSpec:
    return ModelSpec(
        name=name,
        protocol=2,
        model_number=1,
        firmware_version=1,
        fields=fields,
        ticks_per_rev=4096,
        position_span_deg=360.0,
        velocity_unit_rpm=0.229,
        supports_fast_sync_read=False,
    )


def _fld(name: str, address: int, size: int = 1, area: str = "RAM", **kw: object) -> Field:
    base: dict[str, object] = dict(
        name=name,
        address=address,
        size=size,
        access="RW",
        area=area,
        default=None,
        minimum=None,
        maximum=None,
        unit=None,
        signed=False,
    )
    base.update(kw)
    return Field(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "fields",
    [
        (_fld("a", 0, 2), _fld("b", 1)),  # overlap
        (_fld("a", 4), _fld("b", 0)),  # out of order
        (_fld("a", 0), _fld("a", 1)),  # duplicate name
        (_fld("a", 0, 3),),  # bad size
        (_fld("a", 0, area="RAM"), _fld("b", 1, area="EEPROM")),  # EEPROM after RAM
        (_fld("a", 0, default=5, minimum=0, maximum=4),),  # default out of range
        (_fld("a", 0, default=300),),  # does not fit one byte
        (_fld("a", 0, access="W"),),  # bad access
    ],
)
def test_invalid_tables_are_rejected_with_model_name(fields: tuple[Field, ...]) -> None:
    with pytest.raises(ValueError, match="BAD-MODEL"):
        _spec_with(fields, name="BAD-MODEL")


def test_minimal_valid_table_accepted() -> None:
    spec = _spec_with((_fld("a", 0, 2, area="EEPROM"), _fld("b", 10, 4, signed=True, default=-1)))
    assert spec.table_size == 14
    assert spec.covering(3) is None and spec.covering(13) is spec.field("b")


# Spot values, typed in from the e-manual pages cited (not derived from the module).


def test_spot_values_xm430_w350() -> None:
    # https://emanual.robotis.com/docs/en/dxl/x/xm430-w350/#control-table
    spec = get_model("XM430-W350")
    assert (spec.protocol, spec.model_number) == (2, 1020)
    expected = {
        "torque_enable": (64, 1),
        "operating_mode": (11, 1),
        "homing_offset": (20, 4),
        "current_limit": (38, 2),
        "velocity_limit": (44, 4),
        "shutdown": (63, 1),
        "bus_watchdog": (98, 1),
        "goal_current": (102, 2),
        "goal_velocity": (104, 4),
        "goal_position": (116, 4),
        "present_current": (126, 2),
        "present_position": (132, 4),
        "present_temperature": (146, 1),
        "indirect_address_1": (168, 2),
        "indirect_data_1": (224, 1),
        "indirect_address_29": (578, 2),
        "indirect_data_56": (661, 1),
    }
    for field_name, (address, size) in expected.items():
        f = spec.field(field_name)
        assert (f.address, f.size) == (address, size), field_name
    assert spec.field("shutdown").default == 52
    assert (spec.field("homing_offset").minimum, spec.field("homing_offset").maximum) == (
        -1044479,
        1044479,
    )
    assert spec.field("bus_watchdog").maximum == 127 and spec.field("bus_watchdog").signed
    assert spec.field("velocity_limit").maximum == 1023
    assert spec.covering(118) is spec.field("goal_position")
    assert spec.field_at(118) is None
    assert spec.covering(66) is None  # reserved bytes 66..67


def test_spot_values_other_protocol2_models() -> None:
    # https://emanual.robotis.com/docs/en/dxl/x/xl430-w250/#control-table
    xl430 = get_model("XL430-W250")
    assert xl430.model_number == 1060
    assert (xl430.field("present_load").address, xl430.field("present_load").size) == (126, 2)
    # https://emanual.robotis.com/docs/en/dxl/x/xm540-w270/#control-table
    xm540 = get_model("XM540-W270")
    assert xm540.model_number == 1120
    assert xm540.field("external_port_mode_1").address == 56
    assert xm540.field("external_port_data_1").address == 152
    # https://emanual.robotis.com/docs/en/dxl/x/xl330-m288/#control-table
    xl330 = get_model("XL330-M288")
    assert xl330.model_number == 1200
    assert xl330.field("pwm_slope").address == 62
    assert xl330.field("velocity_limit").maximum == 2047
    assert xl330.field("shutdown").default == 53
    with pytest.raises(UnknownFieldError):
        xl330.field("indirect_address_29")
    # https://emanual.robotis.com/docs/en/dxl/mx/mx-28-2/#control-table
    mx2 = get_model("MX-28(2.0)")
    assert mx2.model_number == 30
    assert mx2.field("acceleration_limit").address == 40
    assert mx2.field("present_load").address == 126


def test_spot_values_ax12a() -> None:
    # https://emanual.robotis.com/docs/en/dxl/ax/ax-12a/#control-table
    spec = get_model("AX-12A")
    assert (spec.protocol, spec.model_number) == (1, 12)
    expected = {
        "id": (3, 1),
        "cw_angle_limit": (6, 2),
        "ccw_angle_limit": (8, 2),
        "torque_enable": (24, 1),
        "goal_position": (30, 2),
        "moving_speed": (32, 2),
        "torque_limit": (34, 2),
        "present_position": (36, 2),
        "punch": (48, 2),
    }
    for field_name, (address, size) in expected.items():
        f = spec.field(field_name)
        assert (f.address, f.size) == (address, size), field_name
    assert spec.field("ccw_angle_limit").default == 1023
    assert (spec.ticks_per_rev, spec.position_span_deg) == (1024, 300.0)
    assert spec.covering(19) is None  # reserved bytes 19..23


def test_spot_values_mx28_protocol1() -> None:
    # https://emanual.robotis.com/docs/en/dxl/mx/mx-28/#control-table
    spec = get_model("MX-28")
    assert (spec.protocol, spec.model_number) == (1, 29)
    assert spec.field("baud_rate").default == 34
    assert spec.field("ccw_angle_limit").default == 4095
    assert (spec.field("multi_turn_offset").address, spec.field("multi_turn_offset").size) == (
        20,
        2,
    )
    assert spec.field("p_gain").address == 28
    assert spec.field("goal_acceleration").address == 73
    assert spec.table_size == 74
