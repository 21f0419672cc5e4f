"""The firmware model against the e-manual's register semantics and basic kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.drivers.control_tables import ErrorNumber, HardwareFault, ModelSpec, get_model
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.firmware_errors import (
    ServoError,
    UnsupportedFaultError,
    protocol1_error_bit,
)
from foveate.sim_backend.planning import STEP_ACCELERATION_RAD_S2
from foveate.sim_backend.plant import (
    COAST_DECELERATION_RAD_S2,
    THERMAL_RISE_AT_STALL_C,
    THERMAL_TIME_CONSTANT_S,
    Dynamics,
    MotorParams,
)
from foveate.sim_backend.protections import OVERLOAD_DETECT_S
from foveate.sim_backend.servo import REBOOT_DURATION_S, EmulatedServo

X = "XM430-W350"
RPM = 2 * math.pi / 60
X_VEL_UNIT = 0.229 * RPM  # rad/s per LSB
X_ACC_UNIT = 214.577 * 2 * math.pi / 3600  # rad/s^2 per LSB
X_TICK = 2 * math.pi / 4096  # rad per tick


class Servo:
    """Test helper: named register access on an EmulatedServo with a SimClock.

    These tests check the firmware's semantics and its profile generator exactly (the
    setpoint trajectory to the tick), so they run on the ideal follower, whose shaft *is*
    the setpoint; the physical plant is tested in ``test_physical_plant.py``.
    """

    def __init__(
        self,
        model: str = X,
        *,
        seed: int = 0,
        angle_rad: float = 0.0,
        dynamics: Dynamics = Dynamics.IDEAL,
    ) -> None:
        self.clock = SimClock()
        self.model: ModelSpec = get_model(model)
        self.s = EmulatedServo(
            self.model, 1, self.clock, seed=seed, initial_angle_rad=angle_rad, dynamics=dynamics
        )

    def rd(self, name: str) -> int:
        f = self.model.field(name)
        return int.from_bytes(self.s.read(f.address, f.size), "little", signed=f.signed)

    def wr(self, name: str, value: int) -> None:
        f = self.model.field(name)
        self.s.write(f.address, value.to_bytes(f.size, "little", signed=f.signed))

    def wr_block(self, values: dict[str, int]) -> None:
        """One WRITE covering the named fields (in address order, gaps filled from memory)."""
        fields = sorted((self.model.field(n) for n in values), key=lambda f: f.address)
        start = fields[0].address
        end = fields[-1].address + fields[-1].size
        block = bytearray(self.s.read(start, end - start))
        for f in fields:
            block[f.address - start : f.address - start + f.size] = values[f.name].to_bytes(
                f.size, "little", signed=f.signed
            )
        self.s.write(start, bytes(block))

    def kind(self, name: str, value: int) -> ErrorNumber:
        with pytest.raises(ServoError) as info:
            self.wr(name, value)
        return info.value.kind

    def at(self, t_s: float) -> None:
        self.clock.set(t_s)

    def sample_angles(self, t_end_s: float, dt_s: float) -> np.ndarray:
        out = []
        t = self.clock.now_s()
        while t < t_end_s:
            t += dt_s
            self.clock.set(t)
            out.append(self.s.output_angle_rad())
        return np.array(out)


# --------------------------------------------------------------------- memory


def test_defaults_and_ping() -> None:
    x = Servo()
    assert x.s.ping() == (x.model.model_number, x.model.firmware_version)
    assert x.rd("model_number") == x.model.model_number
    assert x.rd("firmware_version") == x.model.firmware_version
    assert x.s.id == 1
    assert x.s.protocol == 2
    assert x.rd("present_position") == 2048  # angle 0 is the centre tick
    assert x.rd("goal_position") == 2048  # initialised from the present position
    assert x.rd("torque_enable") == 0
    assert x.rd("velocity_limit") == x.model.field("velocity_limit").default
    assert x.s.return_delay_s == pytest.approx(2e-6 * x.rd("return_delay_time"))
    assert x.rd("return_delay_time") == x.model.field("return_delay_time").default
    assert x.s.status_return_level == 2
    assert x.rd("present_input_voltage") == 120
    assert not x.s.alert


def test_read_rules() -> None:
    x = Servo()
    size = x.model.table_size
    gap = next(a for a in range(size) if x.model.covering(a) is None)
    assert x.s.read(gap, 1) == b"\x00"
    assert len(x.s.read(0, size)) == size  # whole table, gaps included
    with pytest.raises(ServoError) as info:
        x.s.read(size - 1, 2)
    assert info.value.kind is ErrorNumber.ACCESS
    # One byte of a 4-byte field is the low byte.
    f = x.model.field("present_position")
    assert x.s.read(f.address, 1) == bytes([2048 & 0xFF])


def test_write_error_kinds() -> None:
    x = Servo()
    assert x.kind("present_position", 5) is ErrorNumber.ACCESS  # read-only
    gap = next(a for a in range(x.model.table_size) if x.model.covering(a) is None)
    with pytest.raises(ServoError) as info:
        x.s.write(gap, b"\x01")
    assert info.value.kind is ErrorNumber.ACCESS
    f = x.model.field("goal_position")
    with pytest.raises(ServoError) as info:
        x.s.write(f.address, b"\x00\x08")  # 2 of 4 bytes
    assert info.value.kind is ErrorNumber.DATA_LENGTH
    with pytest.raises(ServoError) as info:
        x.s.write(f.address + 1, b"\x00\x08\x00\x00")  # straddles into the next field
    assert info.value.kind is ErrorNumber.DATA_LENGTH
    assert x.kind("velocity_limit", 5000) is ErrorNumber.DATA_RANGE
    assert x.kind("operating_mode", 2) is ErrorNumber.DATA_RANGE
    assert x.kind("torque_enable", 2) is ErrorNumber.DATA_RANGE
    assert x.kind("bus_watchdog", -1) is ErrorNumber.DATA_RANGE
    vlim = x.rd("velocity_limit")
    assert x.kind("goal_velocity", vlim + 1) is ErrorNumber.DATA_LIMIT
    assert x.kind("goal_velocity", -vlim - 1) is ErrorNumber.DATA_LIMIT
    x.wr("goal_velocity", -vlim)
    assert x.kind("goal_pwm", x.rd("pwm_limit") + 1) is ErrorNumber.DATA_LIMIT
    assert x.kind("goal_current", -x.rd("current_limit") - 1) is ErrorNumber.DATA_LIMIT
    x.wr("max_position_limit", 3000)
    x.wr("min_position_limit", 1000)
    assert x.kind("goal_position", 3001) is ErrorNumber.DATA_LIMIT
    assert x.kind("goal_position", 999) is ErrorNumber.DATA_LIMIT
    x.wr("goal_position", 3000)
    # Extended position mode: limits do not apply, the documented range does.
    x.wr("operating_mode", 4)
    x.wr("goal_position", 100_000)
    assert x.kind("goal_position", 2_000_000) is ErrorNumber.DATA_RANGE
    with pytest.raises(ServoError) as info:
        x.s.write(x.model.table_size - 1, b"\x00\x00")
    assert info.value.kind is ErrorNumber.ACCESS


def test_block_write_is_atomic() -> None:
    x = Servo()
    x.wr("velocity_limit", 100)
    before = x.s.read(100, 20)
    with pytest.raises(ServoError) as info:
        x.wr_block({"goal_velocity": 150, "profile_acceleration": 10, "profile_velocity": 20})
    assert info.value.kind is ErrorNumber.DATA_LIMIT
    assert x.s.read(100, 20) == before
    x.wr_block({"goal_velocity": 50, "profile_acceleration": 10, "profile_velocity": 20})
    assert (x.rd("goal_velocity"), x.rd("profile_acceleration"), x.rd("profile_velocity")) == (
        50,
        10,
        20,
    )
    # Limits are checked against the values of the same block.
    x.wr_block({"velocity_limit": 300, "max_position_limit": 4095})
    assert x.rd("velocity_limit") == 300


def test_eeprom_locked_while_torque_on() -> None:
    x = Servo()
    x.wr("torque_enable", 1)
    assert x.kind("operating_mode", 1) is ErrorNumber.ACCESS
    assert x.kind("id", 7) is ErrorNumber.ACCESS
    x.wr("led", 1)  # RAM is fine
    x.wr("torque_enable", 0)
    x.wr("operating_mode", 1)
    x.wr("id", 7)
    assert x.s.id == 7


def test_indirect_addressing() -> None:
    x = Servo(angle_rad=0.3)
    pp = x.model.field("present_position")
    gp = x.model.field("goal_position")
    for i in range(4):
        x.wr(f"indirect_address_{i + 1}", pp.address + i)
    for i in range(4):
        x.wr(f"indirect_address_{i + 5}", gp.address + i)
    d1 = x.model.field("indirect_data_1")
    assert x.s.read(d1.address, 4) == x.s.read(pp.address, 4)
    x.wr("torque_enable", 1)
    x.s.write(d1.address + 4, (2500).to_bytes(4, "little"))
    assert x.rd("goal_position") == 2500
    with pytest.raises(ServoError) as info:
        x.s.write(d1.address + 4, (5000).to_bytes(4, "little"))
    assert info.value.kind is ErrorNumber.DATA_LIMIT


# --------------------------------------------------------------------- motion


def _position_move(x: Servo, goal: int, prof_v: int, prof_a: int) -> None:
    x.wr("profile_velocity", prof_v)
    x.wr("profile_acceleration", prof_a)
    x.wr("torque_enable", 1)
    x.wr("goal_position", goal)


def test_position_profile_kinematics() -> None:
    x = Servo()
    prof_v, prof_a, goal = 80, 15, 3500
    _position_move(x, goal, prof_v, prof_a)
    dt = 2e-3
    ps = np.concatenate([[0.0], x.sample_angles(2.0, dt)])
    v = np.diff(ps) / dt
    a = np.diff(ps, 2) / dt**2
    v_max, a_max = prof_v * X_VEL_UNIT, prof_a * X_ACC_UNIT
    assert v.max() <= v_max * (1 + 1e-9)
    assert v.max() == pytest.approx(v_max, rel=1e-3)
    assert np.abs(a).max() <= a_max * (1 + 1e-6)
    dist = (goal - 2048) * X_TICK
    assert ps[-1] == pytest.approx(dist, abs=1e-12)
    assert x.rd("present_position") == goal
    # The profile ends at the analytic trapezoid time D/v + v/a.
    t_end = dist / v_max + v_max / a_max
    reached = np.flatnonzero(np.abs(ps - dist) < 1e-12)
    assert reached[0] * dt == pytest.approx(t_end, abs=2 * dt)


def test_moving_and_moving_status() -> None:
    x = Servo()
    _position_move(x, 3000, 50, 10)
    x.at(0.3)
    status = x.rd("moving_status")
    assert status & 0x02  # profile ongoing
    assert not status & 0x01
    assert (status >> 4) & 0x3 == 3  # trapezoidal
    assert x.rd("moving") == 1
    x.at(10.0)
    status = x.rd("moving_status")
    assert status & 0x01 and not status & 0x02
    assert x.rd("moving") == 0
    x.wr("profile_velocity", 0)
    x.wr("goal_position", 1000)
    assert (x.rd("moving_status") >> 4) & 0x3 == 0  # step
    x.wr("profile_velocity", 30)
    x.wr("profile_acceleration", 0)
    x.wr("goal_position", 2000)
    assert (x.rd("moving_status") >> 4) & 0x3 == 1  # rectangular
    x.at(20.0)  # at rest at 2000
    x.wr("profile_acceleration", 5)
    x.wr("goal_position", 2010)
    assert (x.rd("moving_status") >> 4) & 0x3 == 2  # triangular: tiny move


def test_velocity_override_is_continuous() -> None:
    x = Servo()
    _position_move(x, 3500, 100, 20)
    dt = 1e-3
    first = x.sample_angles(0.6, dt)
    x.wr("goal_position", 1200)  # reverse while at speed
    second = x.sample_angles(4.0, dt)
    ps = np.concatenate([[0.0], first, second])
    v = np.diff(ps) / dt
    a = np.diff(ps, 2) / dt**2
    assert np.abs(a).max() <= 20 * X_ACC_UNIT * (1 + 1e-6)
    assert np.abs(v).max() <= 100 * X_VEL_UNIT * (1 + 1e-9)
    assert x.rd("present_position") == 1200


def test_time_based_profile_arrives_on_time() -> None:
    x = Servo()
    x.wr("drive_mode", 0x04)
    _position_move(x, 3000, 1500, 300)  # t3 = 1.5 s, t1 = 0.3 s
    x.at(1.45)
    assert x.rd("present_position") < 3000 - 2
    x.at(1.5)
    assert x.rd("present_position") == 3000
    assert x.s.output_angle_rad() == pytest.approx((3000 - 2048) * X_TICK, abs=1e-12)


def test_lazy_advance_is_exact() -> None:
    a, b = Servo(), Servo()
    for x in (a, b):
        x.wr("operating_mode", 1)
        x.wr("profile_acceleration", 30)
        x.wr("torque_enable", 1)
        x.wr("goal_velocity", 120)
        x.s.set_environment(load_torque_nm=1.0)
    a.at(10.0)
    for i in range(1, 1001):
        b.at(i * 0.01)
        b.s.advance()
    assert a.s.output_angle_rad() == pytest.approx(b.s.output_angle_rad(), rel=1e-12)
    assert a.s.temperature_c == pytest.approx(b.s.temperature_c, rel=1e-9)


def test_velocity_mode_ramp() -> None:
    x = Servo()
    x.wr("operating_mode", 1)
    x.wr("profile_acceleration", 10)
    x.wr("torque_enable", 1)
    x.wr("goal_velocity", 150)
    t_ramp = 150 * X_VEL_UNIT / (10 * X_ACC_UNIT)
    x.at(t_ramp / 2)
    assert x.s.output_velocity_rad_s() == pytest.approx(75 * X_VEL_UNIT, rel=1e-9)
    assert x.rd("present_velocity") == 75
    x.at(t_ramp + 0.5)
    assert x.rd("present_velocity") == 150
    y = Servo()
    y.wr("operating_mode", 1)
    y.wr("drive_mode", 0x01)
    y.wr("torque_enable", 1)
    y.wr("goal_velocity", 150)
    y.at(1.0)
    assert y.rd("present_velocity") == 150
    assert y.s.output_velocity_rad_s() == pytest.approx(-150 * X_VEL_UNIT)
    # Present current is proportional to the acceleration (zero once the ramp is over).
    assert abs(x.rd("present_current")) <= 1


def test_step_profile_uses_velocity_limit() -> None:
    x = Servo()
    _position_move(x, 4000, 0, 0)
    dt = 1e-3
    ps = np.concatenate([[0.0], x.sample_angles(1.0, dt)])
    v = np.diff(ps) / dt
    v_lim = x.rd("velocity_limit") * X_VEL_UNIT
    assert v.max() == pytest.approx(v_lim, rel=1e-3)
    assert v.max() <= v_lim * (1 + 1e-9)
    assert np.abs(np.diff(ps, 2) / dt**2).max() <= STEP_ACCELERATION_RAD_S2 * (1 + 1e-6)
    assert x.rd("present_position") == 4000


def test_present_current_follows_load_and_acceleration() -> None:
    x = Servo()
    x.wr("torque_enable", 1)
    motor = MotorParams(4.1, 2.3, 46.0, 0.012)  # XM430-W350 figures used by the model
    unit_a = 2.69e-3
    x.s.set_environment(load_torque_nm=1.0)
    expected = 1.0 / motor.torque_constant_nm_a / unit_a
    assert abs(x.rd("present_current") - expected) <= 1.5
    x.s.set_environment(load_torque_nm=0.0)
    _position_move(x, 3500, 100, 40)
    x.at(0.05)  # accelerating at the profile acceleration
    expected = motor.inertia_kg_m2 * 40 * X_ACC_UNIT / motor.torque_constant_nm_a / unit_a
    assert abs(x.rd("present_current") - expected) <= 1.5
    x.wr("torque_enable", 0)
    assert x.rd("present_current") == 0


def test_reverse_drive_mode_and_homing_offset() -> None:
    x = Servo()
    x.wr("drive_mode", 0x01)
    _position_move(x, 3000, 0, 0)
    x.at(3.0)
    assert x.rd("present_position") == 3000
    assert x.s.output_angle_rad() == pytest.approx(-(3000 - 2048) * X_TICK, abs=1e-12)
    y = Servo()
    y.wr("homing_offset", 1000)
    assert y.rd("present_position") == 3048
    _position_move(y, 3048, 0, 0)
    y.at(1.0)
    assert y.s.output_angle_rad() == pytest.approx(0.0, abs=1e-12)
    y.wr("goal_position", 1000)
    y.at(3.0)
    assert y.s.output_angle_rad() == pytest.approx(-2048 * X_TICK, abs=1e-12)


@pytest.mark.parametrize("angle", [0.0, 0.0004, -0.0011, 1.23456, -3.0, 2.99])
def test_position_quantisation(angle: float) -> None:
    x = Servo(angle_rad=angle)
    assert x.rd("present_position") == math.floor(2048 + angle / X_TICK + 0.5)


def test_extended_position_multi_turn_and_clear() -> None:
    x = Servo()
    x.wr("operating_mode", 4)
    _position_move(x, 2048 + 3 * 4096 + 100, 0, 0)
    x.at(5.0)
    assert x.rd("present_position") == 2048 + 3 * 4096 + 100
    angle = x.s.output_angle_rad()
    assert angle == pytest.approx((3 * 4096 + 100) * X_TICK)
    with pytest.raises(ServoError) as info:
        x.s.clear(b"\x01\x00\x00\x00\x00")
    assert info.value.kind is ErrorNumber.DATA_RANGE
    x.s.clear(bytes([0x01, 0x44, 0x58, 0x4C, 0x22]))
    assert 0 <= x.rd("present_position") < 4096
    assert x.rd("present_position") == (2048 + 100) % 4096
    assert x.s.output_angle_rad() == angle  # the shaft does not move
    x.at(6.0)
    assert x.s.output_angle_rad() == angle
    x.wr("goal_position", 0)
    x.at(6.01)
    with pytest.raises(ServoError) as info:
        x.s.clear(bytes([0x01, 0x44, 0x58, 0x4C, 0x22]))
    assert info.value.kind is ErrorNumber.RESULT_FAIL


def test_current_and_pwm_modes() -> None:
    x = Servo()
    x.wr("operating_mode", 16)
    x.wr("torque_enable", 1)
    x.wr("goal_pwm", x.rd("pwm_limit") // 2)
    x.at(2.0)
    v_lim = x.rd("velocity_limit") * X_VEL_UNIT
    assert x.s.output_velocity_rad_s() == pytest.approx(v_lim * (x.rd("pwm_limit") // 2) / 885)
    y = Servo()
    y.wr("operating_mode", 0)
    y.wr("torque_enable", 1)
    y.wr("goal_current", -y.rd("current_limit"))
    y.at(2.0)
    assert y.s.output_velocity_rad_s() == pytest.approx(-y.rd("velocity_limit") * X_VEL_UNIT)


def test_torque_off_goal_accepted_no_motion_and_coast() -> None:
    x = Servo()
    x.wr("goal_position", 3000)
    x.at(2.0)
    assert x.s.output_angle_rad() == 0.0
    x.wr("operating_mode", 1)
    x.wr("torque_enable", 1)
    x.wr("goal_velocity", 100)
    x.at(3.0)
    v0 = x.s.output_velocity_rad_s()
    assert v0 == pytest.approx(100 * X_VEL_UNIT)
    x.wr("torque_enable", 0)
    x.at(3.0 + 0.5 * v0 / COAST_DECELERATION_RAD_S2)
    assert x.s.output_velocity_rad_s() == pytest.approx(v0 / 2)
    x.at(3.0 + v0 / COAST_DECELERATION_RAD_S2 + 0.01)
    rest = x.s.output_angle_rad()
    assert x.s.output_velocity_rad_s() == 0.0
    x.at(10.0)
    assert x.s.output_angle_rad() == rest


def test_torque_on_by_goal_update() -> None:
    x = Servo()
    x.wr("drive_mode", 0x08)
    x.wr("goal_position", 2500)
    assert x.rd("torque_enable") == 1
    x.at(5.0)
    assert x.rd("present_position") == 2500


def test_acceleration_limit_mx28_2() -> None:
    x = Servo("MX-28(2.0)")
    x.wr("acceleration_limit", 100)
    lim = x.rd("acceleration_limit")
    x.wr("profile_acceleration", lim)
    assert x.kind("profile_acceleration", lim + 1) is ErrorNumber.DATA_LIMIT


# --------------------------------------------------------------------- watchdog


def test_bus_watchdog() -> None:
    x = Servo()
    x.wr("operating_mode", 1)
    x.wr("torque_enable", 1)
    x.wr("goal_velocity", 100)
    x.wr("bus_watchdog", 10)  # 200 ms
    t0 = x.clock.now_s()
    # Packets keep it alive.
    for i in range(1, 11):
        x.at(t0 + 0.15 * i)
        x.s.note_packet()
    assert x.rd("bus_watchdog") == 10
    t_last = x.clock.now_s()
    x.at(t_last + 0.199)
    assert x.rd("bus_watchdog") == 10
    assert not x.s.watchdog_error
    x.at(t_last + 0.201)
    assert x.s.watchdog_error
    assert x.rd("bus_watchdog") == -1
    x.at(t_last + 0.5)
    assert x.s.output_velocity_rad_s() == 0.0
    held = x.s.output_angle_rad()
    for name in ("goal_velocity", "goal_position", "goal_pwm", "goal_current"):
        assert x.kind(name, 0) is ErrorNumber.DATA_RANGE
    x.wr("bus_watchdog", 5)  # not 0: stays in error
    assert x.rd("bus_watchdog") == -1
    x.at(t_last + 1.0)
    assert x.s.output_angle_rad() == held
    x.wr("bus_watchdog", 0)
    assert x.rd("bus_watchdog") == 0
    x.wr("goal_velocity", 50)
    x.at(t_last + 3.0)
    assert x.rd("present_velocity") == 50


def test_bus_watchdog_inactive_with_torque_off() -> None:
    x = Servo()
    x.wr("bus_watchdog", 1)
    x.at(5.0)
    assert x.rd("bus_watchdog") == 1
    x.wr("torque_enable", 1)
    x.at(5.019)
    assert x.rd("bus_watchdog") == 1
    x.at(5.021)
    assert x.rd("bus_watchdog") == -1


# --------------------------------------------------------------------- hardware errors


@pytest.mark.parametrize("shutdown", [None, 0x3D])
@pytest.mark.parametrize("fault", list(HardwareFault))
def test_hardware_fault_latch_and_reboot(fault: HardwareFault, shutdown: int | None) -> None:
    x = Servo()
    if shutdown is not None:
        x.wr("shutdown", shutdown)  # every fault shuts down
    x.wr("moving_threshold", 20)  # EEPROM: survives the reboot
    x.wr("profile_velocity", 77)  # RAM: back to default after the reboot
    x.wr("torque_enable", 1)
    x.at(1.0)
    x.s.inject_hardware_fault(fault)
    assert x.rd("hardware_error_status") == fault.value
    assert x.s.alert
    shuts_down = bool(x.rd("shutdown") & fault.value)
    assert shuts_down or shutdown is None
    assert x.rd("torque_enable") == (0 if shuts_down else 1)
    if shuts_down:
        with pytest.raises(ServoError) as info:
            x.wr("torque_enable", 1)
        assert info.value.kind is ErrorNumber.RESULT_FAIL
    x.at(2.0)
    assert x.rd("hardware_error_status") == fault.value  # latched
    x.s.reboot()
    assert x.s.busy_until_s == pytest.approx(2.0 + REBOOT_DURATION_S)
    assert not x.s.alert
    assert x.rd("hardware_error_status") == 0
    assert x.rd("torque_enable") == 0
    assert x.rd("profile_velocity") == x.model.field("profile_velocity").default
    assert x.rd("moving_threshold") == 20
    assert x.rd("realtime_tick") == 0
    x.wr("torque_enable", 1)


def test_shutdown_mask_all_bits() -> None:
    x = Servo()
    x.wr("shutdown", 0x3D)
    x.wr("torque_enable", 1)
    x.s.inject_hardware_fault(HardwareFault.INPUT_VOLTAGE)
    assert x.rd("torque_enable") == 0


def test_overheating_reached_physically() -> None:
    x = Servo()
    x.wr("temperature_limit", 40)
    x.wr("torque_enable", 1)
    load = 3.0
    x.s.set_environment(load_torque_nm=load, ambient_temperature_c=25.0)
    motor = MotorParams(4.1, 2.3, 46.0, 0.012)  # XM430-W350 figures used by the model
    current = load / motor.torque_constant_nm_a
    target = 25.0 + THERMAL_RISE_AT_STALL_C * (current / motor.stall_current_a) ** 2
    t_cross = THERMAL_TIME_CONSTANT_S * math.log((target - 25.0) / (target - 40.0))
    x.at(t_cross - 0.5)
    assert not x.s.alert
    assert x.rd("present_temperature") in (39, 40)
    x.at(t_cross + 0.5)
    assert x.rd("hardware_error_status") == HardwareFault.OVERHEATING.value
    assert x.rd("torque_enable") == 0
    x.at(t_cross + 600.0)
    assert x.s.temperature_c < 30.0  # cools down with the torque off
    # A hot environment keeps it above the limit: after a reboot the error comes back.
    x.s.set_environment(ambient_temperature_c=60.0)
    x.at(t_cross + 1200.0)
    assert x.s.temperature_c > 40.0
    x.s.reboot()
    x.at(t_cross + 1200.1)
    assert x.rd("hardware_error_status") == HardwareFault.OVERHEATING.value
    x.s.set_environment(ambient_temperature_c=25.0)
    x.at(t_cross + 2400.0)
    x.s.reboot()
    x.at(t_cross + 2400.1)
    assert not x.s.alert


def test_input_voltage_and_overload_from_environment() -> None:
    x = Servo()
    x.wr("torque_enable", 1)
    x.s.set_environment(input_voltage_v=8.0)
    assert x.rd("present_input_voltage") == 80
    assert x.rd("hardware_error_status") == HardwareFault.INPUT_VOLTAGE.value
    assert x.rd("torque_enable") == 1  # not in the default shutdown mask
    y = Servo()
    y.wr("torque_enable", 1)
    y.at(1.0)
    y.s.set_environment(load_torque_nm=6.0)
    y.at(1.0 + OVERLOAD_DETECT_S - 0.01)
    assert not y.s.alert
    y.at(1.0 + OVERLOAD_DETECT_S + 0.01)
    assert y.rd("hardware_error_status") == HardwareFault.OVERLOAD.value
    assert y.rd("torque_enable") == 0


# --------------------------------------------------------------------- instructions


@pytest.mark.parametrize(
    ("mode", "keeps_id", "keeps_baud"),
    [(0xFF, False, False), (0x01, True, False), (0x02, True, True)],
)
def test_factory_reset_modes(mode: int, keeps_id: bool, keeps_baud: bool) -> None:
    x = Servo()
    x.wr("id", 9)
    x.wr("baud_rate", 3)
    x.wr("moving_threshold", 33)
    x.wr("led", 1)
    x.s.factory_reset(mode)
    assert x.s.id == (9 if keeps_id else x.model.field("id").default)
    assert x.rd("baud_rate") == (3 if keeps_baud else x.model.field("baud_rate").default)
    assert x.rd("moving_threshold") == x.model.field("moving_threshold").default
    assert x.rd("led") == 0
    assert x.s.busy_until_s > x.clock.now_s()


def test_factory_reset_bad_mode() -> None:
    x = Servo()
    with pytest.raises(ServoError) as info:
        x.s.factory_reset(0x03)
    assert info.value.kind is ErrorNumber.DATA_RANGE


def test_reg_write_and_action() -> None:
    x = Servo()
    x.wr("torque_enable", 1)
    gp = x.model.field("goal_position")
    x.s.reg_write(gp.address, (3000).to_bytes(4, "little"))
    assert x.rd("registered_instruction") == 1
    assert x.rd("goal_position") == 2048
    x.at(1.0)
    assert x.rd("present_position") == 2048
    x.s.action()
    assert x.rd("registered_instruction") == 0
    assert x.rd("goal_position") == 3000
    x.at(5.0)
    assert x.rd("present_position") == 3000
    with pytest.raises(ServoError) as info:
        x.s.action()
    assert info.value.kind is ErrorNumber.INSTRUCTION
    with pytest.raises(ServoError) as info:
        x.s.reg_write(x.model.field("present_position").address, b"\x00\x00\x00\x00")
    assert info.value.kind is ErrorNumber.ACCESS


def test_startup_configuration_torque_on() -> None:
    x = Servo(angle_rad=0.5)
    x.wr("startup_configuration", 1)
    x.s.reboot()
    assert x.rd("torque_enable") == 1
    x.at(2.0)
    assert x.s.output_angle_rad() == pytest.approx(0.5, abs=X_TICK)


def test_named_field_helpers() -> None:
    x = Servo()
    x.s.write_field("goal_velocity", -50)
    assert x.rd("goal_velocity") == -50
    assert x.s.read_field("goal_velocity") == -50
    with pytest.raises(ServoError):
        x.s.write_field("present_position", 1)
    with pytest.raises(KeyError):
        x.s.read_field("no_such_register")


def test_realtime_tick_wraps() -> None:
    x = Servo()
    x.at(40.0)
    assert x.rd("realtime_tick") == 40_000 % 32_768


def test_determinism_with_seed() -> None:
    def run(seed: int) -> list[int]:
        x = Servo(seed=seed)
        x.wr("operating_mode", 1)
        x.wr("profile_acceleration", 5)
        x.wr("torque_enable", 1)
        x.wr("goal_velocity", 200)
        x.s.set_environment(load_torque_nm=0.7)
        out = []
        for i in range(50):
            x.at(i * 0.05)
            out += [x.rd("present_current"), x.rd("present_position"), x.rd("present_temperature")]
        return out

    assert run(3) == run(3)
    assert run(3) != run(4)  # the measurement noise depends on the seed


# --------------------------------------------------------------------- protocol 1.0


def test_ax12_joint_mode() -> None:
    x = Servo("AX-12A")
    assert x.rd("present_position") == 512
    assert x.s.protocol == 2 - 1
    x.wr("moving_speed", 200)
    x.wr("goal_position", 812)  # turns the torque on, as AX firmware does
    assert x.rd("torque_enable") == 1
    x.at(0.2)
    assert x.rd("moving") == 1
    speed = x.rd("present_speed")
    assert speed & 0x3FF == 200 and not speed & 0x400
    x.at(5.0)
    assert x.rd("present_position") == 812
    assert x.s.output_angle_rad() == pytest.approx(math.radians(300 * 300 / 1024))
    x.wr("torque_enable", 0)
    x.wr("ccw_angle_limit", 700)
    assert x.kind("goal_position", 701) is ErrorNumber.DATA_LIMIT
    assert protocol1_error_bit(ErrorNumber.DATA_LIMIT) == 0x02
    assert x.kind("goal_position", 1024) is ErrorNumber.DATA_RANGE
    assert x.kind("moving_speed", 1024) is ErrorNumber.DATA_RANGE  # joint mode: 0..1023


def test_ax12_wheel_mode() -> None:
    x = Servo("AX-12A")
    x.wr("ccw_angle_limit", 0)
    x.wr("torque_enable", 1)
    x.wr("moving_speed", 0x400 | 300)  # CW, 300 units
    x.at(1.0)
    assert x.s.output_velocity_rad_s() == pytest.approx(-300 * 0.111 * RPM)
    speed = x.rd("present_speed")
    assert speed == 0x400 | 300
    x.at(20.0)
    assert 0 <= x.rd("present_position") <= 1023
    x.wr("moving_speed", 100)
    x.at(21.0)
    assert x.rd("present_speed") == 100


def test_ax12_lock_and_errors() -> None:
    x = Servo("AX-12A")
    x.wr("lock", 1)
    assert x.kind("id", 5) is ErrorNumber.ACCESS
    assert x.kind("lock", 0) is ErrorNumber.ACCESS
    x.wr("torque_enable", 1)
    x.s.inject_hardware_fault(HardwareFault.OVERLOAD)
    assert x.s.protocol1_error_bits() == 0x20
    assert x.rd("torque_enable") == 0
    with pytest.raises(UnsupportedFaultError):
        x.s.inject_hardware_fault(HardwareFault.MOTOR_ENCODER)
    x.s.reboot()
    assert x.s.protocol1_error_bits() == 0
    x.wr("id", 5)  # Lock is RAM: cleared by the reboot
    assert x.s.id == 5


def test_mx28_protocol1_multi_turn() -> None:
    x = Servo("MX-28")
    x.wr("cw_angle_limit", 4095)
    x.wr("ccw_angle_limit", 4095)
    x.wr("goal_position", 2048 + 8000)
    x.at(10.0)
    assert x.rd("present_position") == 2048 + 8000
    assert x.s.output_angle_rad() == pytest.approx(8000 * X_TICK)


# --------------------------------------------------------------------- properties


@settings(max_examples=150, deadline=None)
@given(
    moves=st.lists(
        st.tuples(
            st.integers(min_value=1000, max_value=3000),
            st.floats(min_value=0.0, max_value=0.8),
        ),
        min_size=1,
        max_size=6,
    ),
    prof_v=st.integers(min_value=0, max_value=200),
    prof_a=st.integers(min_value=0, max_value=100),
    time_based=st.booleans(),
)
def test_random_goals_stay_within_limits(
    moves: list[tuple[int, float]], prof_v: int, prof_a: int, time_based: bool
) -> None:
    x = Servo()
    x.wr("min_position_limit", 1000)
    x.wr("max_position_limit", 3000)
    if time_based:  # profile velocity/acceleration are then times in ms
        x.wr("drive_mode", 0x04)
        prof_v *= 10
    x.wr("profile_velocity", prof_v)
    x.wr("profile_acceleration", prof_a)
    x.wr("torque_enable", 1)
    v_reg = x.rd("velocity_limit") if time_based else min(prof_v or 10**9, x.rd("velocity_limit"))
    v_cap = v_reg * X_VEL_UNIT
    dt = 0.01
    lo_rad, hi_rad = (1000 - 2048) * X_TICK, (3000 - 2048) * X_TICK
    prev = x.s.output_angle_rad()
    for goal, gap_s in moves:
        x.wr("goal_position", goal)
        t_end = x.clock.now_s() + gap_s
        while x.clock.now_s() < t_end:
            x.clock.advance(dt)
            angle = x.s.output_angle_rad()
            assert lo_rad - 1e-9 <= angle <= hi_rad + 1e-9
            assert 1000 <= x.rd("present_position") <= 3000
            assert abs(x.s.output_velocity_rad_s()) <= v_cap * (1 + 1e-9)
            assert abs(angle - prev) <= v_cap * dt * (1 + 1e-9) + 1e-12
            prev = angle
    x.clock.advance(3600.0)  # lazy physics: a long jump is cheap and exact
    assert x.rd("present_position") == moves[-1][0]
