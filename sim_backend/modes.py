"""The servo's control modes, as the registers select them.

Protocol 2.0: the Operating Mode register
(:class:`~foveate.drivers.control_tables.OperatingMode`). Protocol 1.0 has no
such register: the CW/CCW Angle Limits select wheel, joint or multi-turn mode
(:func:`protocol1_mode`).
"""

from __future__ import annotations

import enum
import logging

from foveate.drivers.control_tables import OperatingMode

logger = logging.getLogger(__name__)

__all__ = ["POSITION_MODES", "JointMode", "protocol1_mode"]

#: Operating modes that follow Goal Position.
POSITION_MODES = frozenset(
    {OperatingMode.POSITION, OperatingMode.EXTENDED_POSITION, OperatingMode.CURRENT_BASED_POSITION}
)


class JointMode(enum.Enum):
    """Protocol 1.0 control mode, from the angle limits."""

    WHEEL = "wheel"
    JOINT = "joint"
    MULTI_TURN = "multi"


def protocol1_mode(cw_limit: int, ccw_limit: int, *, multi_turn_capable: bool) -> JointMode:
    """Both limits 0: wheel; both 4095 on a model with multi-turn (MX): multi-turn; else joint."""
    if cw_limit == 0 and ccw_limit == 0:
        return JointMode.WHEEL
    if multi_turn_capable and cw_limit == 4095 and ccw_limit == 4095:
        return JointMode.MULTI_TURN
    return JointMode.JOINT
