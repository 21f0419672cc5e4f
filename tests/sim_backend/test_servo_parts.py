"""Each part of the emulated firmware on its own, without an EmulatedServo."""

from __future__ import annotations

import math

import pytest

from foveate.drivers.control_tables import ErrorNumber, HardwareFault, get_model
from foveate.sim_backend.encoder import Encoder
from foveate.sim_backend.firmware_errors import ServoError
from foveate.sim_backend.framing import Corrupt, CorruptReason
from foveate.sim_backend.instructions import PROTOCOL1, Opcode, instruction_names
from foveate.sim_backend.modes import JointMode, protocol1_mode
from foveate.sim_backend.motion import ProfileType, hold, plan_velocity
from foveate.sim_backend.planning import STEP_ACCELERATION_RAD_S2, plan_protocol2
from foveate.sim_backend.plant import (
    THERMAL_RISE_AT_STALL_C,
    IdealFollower,
    motor_current_a,
    motor_for,
    shaft_torque_nm,
    thermal_equilibrium_c,
)
from foveate.sim_backend.protections import (
    OVERLOAD_DETECT_S,
    BusWatchdog,
    ErrorLatch,
    OverloadDetector,
)
from foveate.sim_backend.registers import RegisterFile
from foveate.sim_backend.write_rules import WriteContext, validate_write

X = get_model("XM430-W350")
AX = get_model("AX-12A")
_CTX = WriteContext(
    watchdog_error=False, hardware_error_bits=0, shutdown_latched=False, multi_turn_capable=False
)


# -- registers ------------------------------------------------------------------------


def test_register_file_starts_at_defaults_and_round_trips() -> None:
    regs = RegisterFile(X)
    assert regs.get("model_number") == X.model_number
    assert regs.get("operating_mode") == 3
    regs.set("goal_position", -5)
    assert regs.get("goal_position") == -5
    f = X.field("goal_position")
    assert regs.read(f.address, f.size) == (-5).to_bytes(4, "little", signed=True)


def test_register_file_decodes_whole_fields_and_refuses_partial_ones() -> None:
    regs = RegisterFile(X)
    f = X.field("goal_position")
    assert regs.decode_write(f.address, (100).to_bytes(4, "little")) == {"goal_position": 100}
    with pytest.raises(ServoError) as exc:
        regs.decode_write(f.address, b"\x01\x02")
    assert exc.value.kind is ErrorNumber.DATA_LENGTH
    with pytest.raises(ServoError) as exc:
        regs.read(X.table_size - 1, 2)
    assert exc.value.kind is ErrorNumber.ACCESS


def test_register_file_indirect_data_reads_through_its_address() -> None:
    regs = RegisterFile(X)
    regs.set("indirect_address_1", X.field("id").address)
    data = X.field("indirect_data_1")
    assert regs.read(data.address, 1) == bytes((regs.get("id"),))
    assert regs.decode_write(data.address, b"\x07") == {"id": 7}


def test_register_file_access_rules() -> None:
    regs = RegisterFile(X)
    with pytest.raises(ServoError, match="read-only"):
        regs.check_access({"present_position": 0}, None)
    with pytest.raises(ServoError, match="EEPROM and torque is on"):
        regs.check_access({"operating_mode": 1}, "torque is on")
    regs.check_access({"operating_mode": 1}, None)


# -- write rules ----------------------------------------------------------------------


def test_write_rules_goal_position_against_the_limits_of_the_same_block() -> None:
    regs = RegisterFile(X)
    regs.set("max_position_limit", 3000)
    with pytest.raises(ServoError) as exc:
        validate_write(regs, {"goal_position": 3500}, _CTX)
    assert exc.value.kind is ErrorNumber.DATA_LIMIT
    validate_write(regs, {"goal_position": 2000}, _CTX)


def test_write_rules_goals_refused_after_a_watchdog_error() -> None:
    regs = RegisterFile(X)
    ctx = WriteContext(
        watchdog_error=True, hardware_error_bits=0, shutdown_latched=False, multi_turn_capable=False
    )
    with pytest.raises(ServoError) as exc:
        validate_write(regs, {"goal_velocity": 0}, ctx)
    assert exc.value.kind is ErrorNumber.DATA_RANGE


def test_write_rules_protocol1_angle_limits() -> None:
    regs = RegisterFile(AX)
    regs.set("cw_angle_limit", 100)
    with pytest.raises(ServoError) as exc:
        validate_write(regs, {"goal_position": 50}, _CTX)
    assert exc.value.kind is ErrorNumber.DATA_LIMIT


def test_protocol1_mode_from_the_angle_limits() -> None:
    assert protocol1_mode(0, 0, multi_turn_capable=True) is JointMode.WHEEL
    assert protocol1_mode(4095, 4095, multi_turn_capable=True) is JointMode.MULTI_TURN
    assert protocol1_mode(4095, 4095, multi_turn_capable=False) is JointMode.JOINT


# -- encoder and planning -------------------------------------------------------------


def test_encoder_ticks_and_angles_are_inverse() -> None:
    regs = RegisterFile(X)
    enc = Encoder(regs)
    assert enc.raw_ticks(0.0) == 2048
    assert enc.raw_ticks(math.pi / 2) == pytest.approx(2048 + 1024)
    regs.set("drive_mode", 1)  # reverse
    assert enc.raw_ticks(math.pi / 2) == pytest.approx(2048 - 1024)
    assert enc.angle_of(enc.raw_ticks(0.3)) == pytest.approx(0.3)


def test_planning_profile_velocity_zero_is_a_step_at_the_velocity_limit() -> None:
    regs = RegisterFile(X)
    regs.set("goal_position", 3072)
    traj, kind = plan_protocol2(regs, Encoder(regs), motor_for(X.name), 0.0, 0.0, 0.0)
    assert kind is ProfileType.STEP
    assert traj.goal_rad == pytest.approx(math.pi / 2)
    v_max = max(abs(traj.state_at(t / 100).velocity_rad_s) for t in range(200))
    v_lim = 200 * 0.229 * 2 * math.pi / 60
    assert v_max == pytest.approx(v_lim, rel=1e-6)
    assert traj.state_at(0.0).acceleration_rad_s2 == pytest.approx(STEP_ACCELERATION_RAD_S2)


# -- plant ----------------------------------------------------------------------------


def test_plant_physics_from_first_principles() -> None:
    m = motor_for(X.name)
    assert shaft_torque_nm(m, 10.0, 0.5) == pytest.approx(m.inertia_kg_m2 * 10.0 + 0.5)
    assert motor_current_a(m, m.stall_torque_nm) == pytest.approx(m.stall_current_a)
    t_stall = thermal_equilibrium_c(m, 25.0, m.stall_current_a)
    assert t_stall == pytest.approx(25.0 + THERMAL_RISE_AT_STALL_C)


def test_ideal_follower_tracks_the_setpoint_and_heats_under_load() -> None:
    plant = IdealFollower(motor_for(X.name), 0.0, 0.0)
    plant.command(plan_velocity(0.0, 0.0, 0.0, 1.0, 10.0))
    assert plant.state_at(0.05).velocity_rad_s == pytest.approx(0.5)
    assert plant.ongoing(0.05) and not plant.ongoing(1.0)
    plant.command(hold(1.0, 0.0))
    plant.load_nm = plant.motor.stall_torque_nm
    assert plant.advance_temperature(1.0, 11.0, True, None) is None
    assert plant.temperature_c > 25.0
    t_cross = plant.advance_temperature(11.0, 1e4, True, 30.0)
    assert t_cross is not None and 11.0 < t_cross < 1e4
    assert plant.temperature_c >= 30.0


# -- protections ----------------------------------------------------------------------


def test_error_latch_and_shutdown_mask() -> None:
    latch = ErrorLatch()
    latch.latch(HardwareFault.OVERHEATING)
    assert latch.has(HardwareFault.OVERHEATING)
    assert latch.shutdown_latched(0x04) and not latch.shutdown_latched(0x01)
    assert latch.protocol1_bits() == 0x04
    latch.clear()
    assert latch.bits == 0


def test_overload_detector_is_due_after_the_detect_time() -> None:
    det = OverloadDetector()
    det.update(1.0, True)
    det.update(1.5, True)  # still the first onset
    assert det.due_s() == pytest.approx(1.0 + OVERLOAD_DETECT_S)
    det.update(1.7, False)
    assert det.due_s() is None


def test_bus_watchdog_expiry_needs_torque_and_a_value() -> None:
    wd = BusWatchdog(0.0)
    assert wd.expiry_s(0, True) is None
    assert wd.expiry_s(5, False) is None
    wd.restart(1.0)
    assert wd.expiry_s(5, True) == pytest.approx(1.1)
    wd.expire()
    assert wd.expiry_s(5, True) is None
    wd.clear()
    assert not wd.error


# -- instruction set and framing ------------------------------------------------------


def test_one_instruction_set_for_both_protocols() -> None:
    assert Opcode.FACTORY_RESET in PROTOCOL1
    assert instruction_names(PROTOCOL1, 1)[0x06] == "RESET"
    assert Opcode.REBOOT not in PROTOCOL1


def test_corrupt_reason_keeps_its_wire_strings() -> None:
    assert Corrupt(CorruptReason.CRC, 1, 2).reason == "crc"
    assert CorruptReason("checksum") is CorruptReason.CHECKSUM
