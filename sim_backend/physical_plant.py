"""A servo that moves like a real one: firmware loop → PWM → DC motor → friction → payload.

:class:`PhysicalPlant` implements :class:`~foveate.sim_backend.plant.Plant`. Each fixed
step of :data:`~foveate.sim_backend.firmware_control.CONTROL_PERIOD_S` (1 ms of plant time)
runs, in the order of BAM's simulator (``bam/simulate.py``)::

    d      = firmware duty (FirmwareController, from the setpoint and the shaft)
    τ_m    = k_t·(d·ρV − k_t·ω)/R           (DcMotor; ρ the drive voltage ratio; d = 0 with
                                             the torque off: the H-bridge shorts the
                                             windings, back-EMF braking)
    τ_e    = −m·g·l·sin(θ) − τ_load         (Payload gravity + set-env load torque)
    J      = J_armature + J_payload
    τ_stop = J·ω/Δt + τ_m + τ_e             (torque that stops the shaft in one step)
    τ_f    = −sign(τ_stop)·min(|τ_stop|, budget(τ_m, τ_e, ω))   (Friction)
    α      = (τ_m + τ_e + τ_f)/J;  ω += α·Δt;  θ += ω·Δt + ½·α·Δt²

Time advances lazily, only when the firmware asks for a state, in whole steps: the cost is
proportional to the plant time that passes, not to the number of requests. A shaft at rest
and held by friction under a constant command (no integral action, setpoint at rest) is
stationary: the steps up to the requested time are skipped in one go. The temperature
follows the same first-order law as :class:`~foveate.sim_backend.plant.IdealFollower`,
driven by the mean of I² over each interval.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from foveate.sim_backend.dc_motor import DcMotor
from foveate.sim_backend.firmware_control import (
    CONTROL_PERIOD_S,
    PWM_FULL_SCALE,
    DriveInputs,
    DriveLaw,
    FirmwareController,
)
from foveate.sim_backend.friction import Friction, friction_torque_nm
from foveate.sim_backend.motion import (
    State,
    Trajectory,
    first_order_crossing_s,
    first_order_value,
    hold,
)
from foveate.sim_backend.payload import GRAVITY_M_S2, Payload
from foveate.sim_backend.plant import (
    AMBIENT_C,
    SUPPLY_V,
    THERMAL_RISE_AT_STALL_C,
    THERMAL_TIME_CONSTANT_S,
    Measured,
    MotorParams,
)
from foveate.sim_backend.servo_physics import ServoPhysics

logger = logging.getLogger(__name__)

__all__ = ["MAX_SPEED_RAD_S", "STALL_FRACTION", "PhysicalPlant"]

#: Fraction of the stall torque above which the motor counts as stalled (overload watch).
STALL_FRACTION = 0.95
#: Speed clamp of the integrator (as BAM's simulator), far above any servo's.
MAX_SPEED_RAD_S = 100.0


class PhysicalPlant:
    """Shaft, motor and load of one servo, integrated on fixed 1 ms steps (module docstring)."""

    def __init__(
        self,
        motor: MotorParams,
        physics: ServoPhysics,
        t0_s: float,
        angle_rad: float,
        *,
        ticks_per_rad: float,
        payload: Payload | None = None,
    ) -> None:
        self.motor = motor
        self.physics = physics
        self.dc: DcMotor = physics.motor
        self.friction: Friction = physics.friction
        self.payload = payload if payload is not None else Payload()
        self.setpoint: Trajectory = hold(t0_s, angle_rad)
        self.inputs = DriveInputs()
        self.controller = FirmwareController(ticks_per_rad)
        self.temperature_c = AMBIENT_C
        self.ambient_c = AMBIENT_C
        self._load_nm = 0.0
        self._voltage_v = SUPPLY_V
        self.position_rad = angle_rad
        self.velocity_rad_s = 0.0
        self.acceleration_rad_s2 = 0.0
        self.duty = 0.0
        self.motor_torque_nm = 0.0
        self.current_a = 0.0
        self.steps = 0
        self._t = t0_s
        self._i2_integral = 0.0
        self._i2_mark_s = t0_s
        self._i2_mark = 0.0
        self._stuck = True
        # (inputs, supply, load, payload, physics, controller, the constants of
        # _position_steps under them): recomputed when one of the six is another object
        self._hoisted: tuple[Any, ...] | None = None

    # ------------------------------------------------------------------ Plant protocol

    @property
    def load_nm(self) -> float:
        """External load torque (``set-env``), from the last step on."""
        return self._load_nm

    @load_nm.setter
    def load_nm(self, value: float) -> None:
        self._load_nm = value
        self._stuck = False  # a shaft held by friction may move under the new load

    @property
    def voltage_v(self) -> float:
        """Supply voltage (``set-env``, ``--volts``), from the last step on."""
        return self._voltage_v

    @voltage_v.setter
    def voltage_v(self, value: float) -> None:
        self._voltage_v = value
        self._stuck = False  # the motor's torque changes with the supply

    def command(self, setpoint: Trajectory) -> None:
        """Use ``setpoint`` as the firmware's profile from now on."""
        self.setpoint = setpoint
        self._stuck = False  # re-decided by the next step under the new command

    def drive(self, inputs: DriveInputs) -> None:
        """The control registers in force from now on; a law change resets the integrators."""
        if inputs.law is not self.inputs.law:
            self.controller.reset()
        self.inputs = inputs
        self._stuck = False

    def state_at(self, t_s: float) -> State:
        """The shaft at ``t_s`` (integrated up to the last whole step before it)."""
        self.advance(t_s)
        return State(self.position_rad, self.velocity_rad_s, self.acceleration_rad_s2)

    def ongoing(self, t_s: float) -> bool:
        """Whether the firmware's profile is still running at ``t_s``."""
        return self.setpoint.ongoing(t_s)

    def torque_nm(self, accel_rad_s2: float, torque_on: bool) -> float:
        """The motor's torque at the last step (``accel_rad_s2`` is not needed: it is simulated)."""
        return self.motor_torque_nm if torque_on else 0.0

    def at_stall(self) -> bool:
        """Whether the motor gave at least :data:`STALL_FRACTION` of its stall torque at the
        last step (full duty against a load it cannot move: what overload protection watches)."""
        volts = self.voltage_v * self.physics.drive_voltage_ratio
        stall = self.dc.stall_torque_nm(volts)
        return stall > 0.0 and abs(self.motor_torque_nm) >= STALL_FRACTION * stall

    def measured(self) -> Measured:
        """Duty, winding current and encoder noise at the last step."""
        return Measured(self.duty, self.current_a, self.physics.position_noise_ticks)

    def advance_temperature(
        self, t_a_s: float, t_b_s: float, torque_on: bool, limit_c: float | None
    ) -> float | None:
        """First-order thermal model over [t_a, t_b] at the interval's mean I²."""
        self.advance(t_b_s)
        span = self._t - self._i2_mark_s
        if span <= 0.0:
            return None
        mean_i2 = (self._i2_integral - self._i2_mark) / span
        self._i2_mark_s, self._i2_mark = self._t, self._i2_integral
        k = THERMAL_RISE_AT_STALL_C / (self.motor.stall_current_a**2)
        target = self.ambient_c + k * mean_i2
        dt = t_b_s - t_a_s
        if limit_c is not None:
            cross = first_order_crossing_s(
                self.temperature_c, target, THERMAL_TIME_CONSTANT_S, limit_c
            )
            if cross is not None and cross <= dt:
                self.temperature_c = max(self.temperature_c, limit_c + 1e-9)
                return t_a_s + cross
        self.temperature_c = first_order_value(
            self.temperature_c, target, THERMAL_TIME_CONSTANT_S, dt
        )
        return None

    # ------------------------------------------------------------------ integration

    def setpoint_state(self, t_s: float) -> State:
        """The firmware's profile (Position/Velocity Trajectory) at ``t_s``."""
        return self.setpoint.state_at(t_s)

    def advance(self, t_s: float) -> None:
        """Integrate whole steps up to ``t_s``."""
        dt = CONTROL_PERIOD_S
        n = int((t_s - self._t) / dt + 1e-9)
        if n <= 0:
            return
        if self._stuck and self._stationary():
            self._t += n * dt
            self._i2_integral += self.current_a * self.current_a * n * dt
            return
        if self.inputs.law is DriveLaw.POSITION:
            self._position_steps(n, dt)
        else:
            for _ in range(n):
                self._step(dt)

    def _stationary(self) -> bool:
        sp = self.setpoint
        if sp.ongoing(self._t) or self.velocity_rad_s != 0.0:
            return False
        s = sp.state_at(self._t)
        if s.velocity_rad_s != 0.0:
            return False
        error = (s.position_rad - self.position_rad) * self.controller.ticks_per_rad
        return self.controller.stationary(self.inputs, error)

    def _step(self, dt: float) -> None:
        t = self._t
        q, w = self.position_rad, self.velocity_rad_s
        volts = self.voltage_v * self.physics.drive_voltage_ratio
        inputs = self.inputs
        if inputs.law is DriveLaw.OFF:
            duty = 0.0
            current = self.dc.current_a(0.0, volts, w)  # windings shorted: back-EMF brake
            tau_m = self.dc.kt_nm_a * current
        else:
            sp = self.setpoint.state_at(t)
            duty = self.controller.duty(
                inputs,
                sp.position_rad,
                sp.velocity_rad_s,
                sp.acceleration_rad_s2,
                q,
                w,
                self.dc,
                volts,
            )
            current = self.dc.current_a(duty, volts, w)
            tau_m = self.dc.kt_nm_a * current
        payload = self.payload
        tau_e = payload.gravity_torque_nm(q) - self.load_nm
        inertia = self.dc.armature_kgm2 + payload.total_inertia_kgm2()
        net = tau_m + tau_e
        stop = inertia / dt * w + net
        budget = self.friction.budget_nm(tau_m, tau_e, w)
        fric = friction_torque_nm(stop, budget)
        self._stuck = fric == -stop
        net += fric
        acc = net / inertia
        if self._stuck:
            w_new = 0.0
            acc = -w / dt
        else:
            w_new = max(-MAX_SPEED_RAD_S, min(MAX_SPEED_RAD_S, w + acc * dt))
        self.position_rad = q + w_new * dt + 0.5 * acc * dt * dt if not self._stuck else q
        self.velocity_rad_s = w_new
        self.acceleration_rad_s2 = acc
        self.duty = duty
        self.motor_torque_nm = tau_m
        self.current_a = current
        self._i2_integral += current * current * dt
        self._t = t + dt
        self.steps += 1

    def _hoist(self) -> tuple[float, ...]:
        """The constants of :meth:`_position_steps` under the present drive inputs, supply,
        load and payload (kept until one of them changes)."""
        inputs = self.inputs
        dc = self.dc
        fr = self.friction
        payload = self.payload
        return (
            self.voltage_v * self.physics.drive_voltage_ratio,
            dc.kt_nm_a,
            dc.resistance_ohm,
            dc.armature_kgm2 + payload.total_inertia_kgm2(),
            -payload.mass_kg * GRAVITY_M_S2 * payload.arm_m,
            payload.phase_rad,
            self.load_nm,
            self.controller.ticks_per_rad,
            CONTROL_PERIOD_S,
            inputs.p_gain / inputs.p_divisor,
            inputs.i_gain / 65536.0,
            inputs.d_gain / 16.0,
            inputs.ff1_gain / 4.0,
            inputs.ff2_gain / 4.0,
            inputs.pwm_limit,
            fr.friction_base,
            fr.friction_viscous,
            fr.friction_stribeck,
            fr.load_friction_motor,
            fr.load_friction_external,
            fr.load_friction_motor_stribeck,
            fr.load_friction_external_stribeck,
            fr.load_friction_motor_quad,
            fr.load_friction_external_quad,
            fr.dtheta_stribeck,
            fr.alpha,
        )

    def _position_steps(self, n: int, dt: float) -> None:
        """``n`` steps of :meth:`_step` under the Position Control law, with every quantity
        that is constant over them hoisted out of the loop. The arithmetic is that of
        :meth:`_step` with :meth:`FirmwareController.duty`, :meth:`DcMotor.current_a`,
        :meth:`Payload.gravity_torque_nm` and :meth:`Friction.budget_nm` written out,
        operation for operation, so the result is bit-identical (tests check it)."""
        ctl = self.controller
        setpoint = self.setpoint
        segments = setpoint.segments
        goal = setpoint.goal_rad
        end_s = setpoint.end_s
        hoisted = self._hoisted
        if (
            hoisted is None
            or hoisted[0] is not self.inputs
            or hoisted[1] is not self._voltage_v
            or hoisted[2] is not self._load_nm
            or hoisted[3] is not self.payload
            or hoisted[4] is not self.physics
            or hoisted[5] is not ctl
        ):
            hoisted = self._hoisted = (
                self.inputs,
                self._voltage_v,
                self._load_nm,
                self.payload,
                self.physics,
                ctl,
                self._hoist(),
            )
        (
            volts,
            kt,
            resistance,
            inertia,
            gravity,
            phase,
            load,
            k,
            ctl_dt,
            kp,
            ki,
            kd,
            kff1,
            kff2,
            lim,
            f_base,
            f_visc,
            f_strib,
            f_lm,
            f_le,
            f_lms,
            f_les,
            f_lmq,
            f_leq,
            f_ds,
            f_alpha,
        ) = hoisted[6]
        exp, sin = math.exp, math.sin
        integral, last_error = ctl.integral, ctl.last_error
        t, q, w = self._t, self.position_rad, self.velocity_rad_s
        i2 = self._i2_integral
        acc = self.acceleration_rad_s2
        duty = self.duty
        tau_m = self.motor_torque_nm
        current = self.current_a
        stuck = self._stuck
        for _ in range(n):
            # setpoint (Trajectory.state_at)
            if goal is not None and t >= end_s:
                sp_p, sp_v, sp_a = goal, 0.0, 0.0
            else:
                for seg in segments:
                    if t < seg.t1_s:
                        break
                else:
                    seg = segments[-1]
                tau = max(0.0, t - seg.t0_s)
                if math.isfinite(seg.duration_s):
                    tau = min(tau, seg.duration_s)
                sp_a = seg.a_rad_s2
                sp_p = seg.p0_rad + seg.v0_rad_s * tau + 0.5 * sp_a * tau * tau
                sp_v = seg.v0_rad_s + sp_a * tau
            # firmware position loop (FirmwareController.duty)
            e = (sp_p - q) * k
            integral += e
            de = e - last_error
            last_error = e
            u = (
                kp * e
                + ki * integral
                + kd * de
                + kff1 * sp_v * k * ctl_dt
                + kff2 * sp_a * k * ctl_dt * ctl_dt
            )
            duty = u / PWM_FULL_SCALE
            if duty > lim:
                duty = lim
            elif duty < -lim:
                duty = -lim
            # motor, payload, friction budget
            current = (duty * volts - kt * w) / resistance
            tau_m = kt * current
            tau_e = gravity * sin(q + phase) - load
            net = tau_m + tau_e
            stop = inertia / dt * w + net
            aw = abs(w)
            s_f = exp(-((aw / f_ds) ** f_alpha))
            tau_g = abs(tau_e * f_le - tau_m * f_lm)
            tau_gs = abs(tau_e * f_les - tau_m * f_lms)
            budget = f_base + tau_g + s_f * (f_strib + tau_gs)
            if (tau_e > 0.0) != (tau_m > 0.0) and tau_e != 0.0 and tau_m != 0.0:
                if abs(tau_e) < abs(tau_m):
                    budget += s_f * f_leq * tau_e * tau_e
                elif abs(tau_e) > abs(tau_m):
                    budget += s_f * f_lmq * tau_m * tau_m
            budget = budget + f_visc * aw
            fric = -budget if stop > budget else budget if stop < -budget else -stop
            stuck = fric == -stop
            net += fric
            acc = net / inertia
            if stuck:
                w_new = 0.0
                acc = -w / dt
            else:
                w_new = max(-MAX_SPEED_RAD_S, min(MAX_SPEED_RAD_S, w + acc * dt))
            if not stuck:
                q = q + w_new * dt + 0.5 * acc * dt * dt
            w = w_new
            i2 += current * current * dt
            t = t + dt
        ctl.integral, ctl.last_error = integral, last_error
        self._t, self.position_rad, self.velocity_rad_s = t, q, w
        self._i2_integral = i2
        self.acceleration_rad_s2 = acc
        self.duty = duty
        self.motor_torque_nm = tau_m
        self.current_a = current
        self._stuck = stuck
        self.steps += n
