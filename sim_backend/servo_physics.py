"""Physical parameters of each servo model, with their sources.

BAM-identified models (Rhoban/bam, ``bam/params/<servo>/m6.json``, Apache-2.0): XL330-M288,
MX-64, MX-106, XL-320 — motor (``kt``, ``R``, ``armature``) and friction as identified on
BAM's pendulum bench. The others from their e-manual datasheet (stall torque and no-load
speed at a voltage, :meth:`DcMotor.from_datasheet`), with the armature inertia and the
friction of the BAM model nearest in size, scaled (see ``docs/emulator.md``, "Physical
plant", for each derivation).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from foveate.sim_backend.dc_motor import DcMotor
from foveate.sim_backend.friction import Friction

logger = logging.getLogger(__name__)

__all__ = ["ServoPhysics", "physics_for"]

_RPM = 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class ServoPhysics:
    """Motor, friction and firmware constants of one model.

    ``p_divisor``: Position P Gain divisor of the firmware (e-manual 128; XL330 measured
    256). ``overvoltage_tolerated_v``: highest supply the real servo was observed to keep
    its torque at although above Max Voltage Limit (None: the limit applies as written).
    ``position_noise_ticks``: standard deviation of the encoder noise.
    ``drive_voltage_ratio``: the fraction of the supply the H-bridge delivers at full
    duty (losses in the driver and supply sag; XL330: 0.8, fitted on BAM's kp 100 and 400
    recordings, see ``docs/emulator.md``).
    """

    motor: DcMotor
    friction: Friction
    p_divisor: float = 128.0
    overvoltage_tolerated_v: float | None = None
    position_noise_ticks: float = 0.0
    drive_voltage_ratio: float = 1.0
    source: str = ""


# BAM m6 identifications (bam/params/<servo>/m6.json at Rhoban/bam HEAD).
_XL330_FRICTION = Friction(
    friction_base=0.004771183165566,
    friction_stribeck=0.004676345799486616,
    load_friction_motor=0.2667860954283698,
    load_friction_external=8.515871897059342e-06,
    load_friction_motor_stribeck=1.0722918395099123e-05,
    load_friction_external_stribeck=0.08077928978935671,
    load_friction_motor_quad=0.009972471242139415,
    load_friction_external_quad=0.004902565732332559,
    dtheta_stribeck=2.890372094130307,
    alpha=8.683259907618984,
    friction_viscous=0.005359668274599504,
)
_MX64_FRICTION = Friction(
    friction_base=6.217919698787649e-07,
    friction_stribeck=0.12269525980968875,
    load_friction_motor=0.3114720375111298,
    load_friction_external=2.0462014258729542e-08,
    load_friction_motor_stribeck=0.18774381222411038,
    load_friction_external_stribeck=0.014065853481003015,
    load_friction_motor_quad=0.006908512882777861,
    load_friction_external_quad=0.009999980627672081,
    dtheta_stribeck=2.575277366960116,
    alpha=0.8409018066017007,
    friction_viscous=0.02533701181690149,
)
_MX106_FRICTION = Friction(
    friction_base=1.0232526438525893e-05,
    friction_stribeck=0.12195409579603411,
    load_friction_motor=0.19800553725822115,
    load_friction_external=0.022215529897348624,
    load_friction_motor_stribeck=0.19859970173941574,
    load_friction_external_stribeck=0.08710328264676681,
    load_friction_motor_quad=0.009999930103371748,
    load_friction_external_quad=7.326919843140997e-05,
    dtheta_stribeck=1.7463251741328727,
    alpha=1.142827788004191,
    friction_viscous=0.05071566473605552,
)
_XL320_FRICTION = Friction(
    friction_base=4.333784350288425e-07,
    friction_stribeck=0.016305511369376878,
    load_friction_motor=3.0882140904620497e-06,
    load_friction_external=0.158325301089096,
    load_friction_motor_stribeck=5.965719077390517e-09,
    load_friction_external_stribeck=0.24548304071888186,
    load_friction_motor_quad=0.0036164099909151977,
    load_friction_external_quad=0.00471092869180762,
    dtheta_stribeck=2.3010537332753387,
    alpha=1.7067361543333317,
    friction_viscous=0.007225172246502409,
)
_MX64_STALL_NM = 1.6016832750318712 * 15.0 / 2.3164043271967447  # BAM kt·V/R at 15 V


def _datasheet(
    stall_nm: float,
    no_load_rpm: float,
    volts: float,
    like_armature: float,
    like_stall_nm: float,
    like_friction: Friction,
    source: str,
    **kw: float,
) -> ServoPhysics:
    """A datasheet model: armature and friction of a BAM model scaled by the stall torque ratio."""
    ratio = stall_nm / like_stall_nm
    motor = DcMotor.from_datasheet(stall_nm, no_load_rpm * _RPM, volts, like_armature * ratio)
    return ServoPhysics(motor, like_friction.scaled(ratio), source=source, **kw)


_XL330_STALL_NM_5V = 0.36601349688984386 * 5.0 / 2.8113923539223227

_PHYSICS: dict[str, ServoPhysics] = {
    "XL330-M288": ServoPhysics(
        DcMotor(0.36601349688984386, 2.8113923539223227, 0.0018077432831600838),
        _XL330_FRICTION,
        p_divisor=256.0,
        overvoltage_tolerated_v=7.4,
        position_noise_ticks=0.3,
        drive_voltage_ratio=0.8,
        source="BAM xl330/m6.json; drive voltage ratio fitted on BAM's kp 100/400 logs",
    ),
    "XM430-W350": _datasheet(
        4.1,
        46.0,
        12.0,
        0.012265893049213158,
        _MX64_STALL_NM,
        _MX64_FRICTION,
        "e-manual 4.1 N·m / 46 rpm at 12 V; armature, friction: BAM mx64 scaled",
    ),
    "XL430-W250": _datasheet(
        1.5,
        57.0,
        12.0,
        0.012265893049213158,
        _MX64_STALL_NM,
        _MX64_FRICTION,
        "e-manual 1.5 N·m / 57 rpm at 12 V; armature, friction: BAM mx64 scaled",
    ),
    "XM540-W270": _datasheet(
        10.6,
        30.0,
        12.0,
        0.026016184370993383,
        2.209828156174588 * 15.0 / 2.033661749312417,
        _MX106_FRICTION,
        "e-manual 10.6 N·m / 30 rpm at 12 V; armature, friction: BAM mx106 scaled",
    ),
    "MX-28(2.0)": _datasheet(
        2.5,
        55.0,
        12.0,
        0.012265893049213158,
        _MX64_STALL_NM,
        _MX64_FRICTION,
        "e-manual 2.5 N·m / 55 rpm at 12 V; armature, friction: BAM mx64 scaled",
    ),
    "MX-28": _datasheet(
        2.5,
        55.0,
        12.0,
        0.012265893049213158,
        _MX64_STALL_NM,
        _MX64_FRICTION,
        "e-manual 2.5 N·m / 55 rpm at 12 V; armature, friction: BAM mx64 scaled",
    ),
    "AX-12A": _datasheet(
        1.5,
        59.0,
        12.0,
        0.0011629864934131363,
        1.0088269677439867 * 7.4 / 31.585877261639528,
        _XL320_FRICTION,
        "e-manual 1.5 N·m / 59 rpm at 12 V; armature, friction: BAM xl320 scaled",
    ),
}
_DEFAULT = _PHYSICS["XM430-W350"]


def physics_for(model_name: str) -> ServoPhysics:
    """The physical parameters of a model (those of the XM430-W350 for a model without figures)."""
    return _PHYSICS.get(model_name, _DEFAULT)
