"""The tracking behaviours as a state machine.

::

    IDLE ──target──▶ SACCADE ──settled──▶ PURSUIT ──no detection──▶ LOST
      ▲                 ▲  └────────────────┘ error > threshold+hysteresis │
      │                 └──────────────── target again ───────────────────┤
      └──────────── lost_action = home ─────────────────────────────────────┘
    any ──servo/bus fault──▶ FAULT (motion stopped first)      any ──shutdown──▶ STOPPED

A saccade is one exact position command; while it runs no other command is sent (but the
loop's bounded landing correction of that goal, see docs/controllers.md), and no new
saccade starts within the inhibition time (as iCub's gaze controller does). Pursuit
sends a velocity command every tick. Hysteresis on the saccade threshold keeps pursuit
from flipping back and forth; every transition is reported as an event.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass


class State(enum.Enum):
    IDLE = "IDLE"
    SACCADE = "SACCADE"
    PURSUIT = "PURSUIT"
    LOST = "LOST"
    FAULT = "FAULT"
    STOPPED = "STOPPED"


class LostAction(enum.StrEnum):
    """What LOST does once the target has been gone for ``lost_timeout_s``."""

    HOLD = "hold"  # stay where the head is
    HOME = "home"  # go to the home pose, then IDLE
    SEARCH = "search"  # sweep around where the target was lost


class Action(enum.Enum):
    """What the loop must do with the head this tick."""

    NONE = "none"  # leave the last command in place (saccade running, or idle)
    SACCADE = "saccade"  # send a position command to the goal
    PURSUIT = "pursuit"  # send the velocity command
    COAST = "coast"  # velocity command from the prediction alone
    HOLD = "hold"  # zero velocity
    HOME = "home"  # position command to the home pose
    SEARCH = "search"  # slow search motion


# The members :meth:`Behaviour.step` and the loop compare with on every tick, as module
# globals: on Python 3.11 a member looked up on its class goes through the slow attribute
# hook of ``EnumType.__getattr__`` (about a microsecond), a global is a cached load.
FAULT, STOPPED, IDLE, SACCADE, PURSUIT, LOST = (
    State.FAULT,
    State.STOPPED,
    State.IDLE,
    State.SACCADE,
    State.PURSUIT,
    State.LOST,
)
A_NONE, A_SACCADE, A_PURSUIT, A_COAST, A_HOLD, A_HOME, A_SEARCH = (
    Action.NONE,
    Action.SACCADE,
    Action.PURSUIT,
    Action.COAST,
    Action.HOLD,
    Action.HOME,
    Action.SEARCH,
)
_HALTED = (FAULT, STOPPED)
_LOST_HOLD, _LOST_HOME = LostAction.HOLD, LostAction.HOME


@dataclass(frozen=True)
class BehaviourConfig:
    saccade_threshold_rad: float
    hysteresis_rad: float
    inhibit_s: float
    settle_s: float
    lost_after_s: float
    coast_s: float
    lost_timeout_s: float
    lost_action: LostAction
    saccades: bool = True


@dataclass(frozen=True)
class Event:
    t_s: float
    old: State
    new: State
    reason: str


class Behaviour:
    """Decides, tick by tick, which action the loop takes."""

    def __init__(self, cfg: BehaviourConfig, on_event: Callable[[Event], None] | None = None):
        self.cfg = cfg
        self.state = State.IDLE
        self.on_event = on_event
        self.since_s = 0.0
        self.last_seen_s: float | None = None
        self.last_saccade_s = -1e9
        self.events: list[Event] = []
        self.saccade_count = 0

    def _go(self, new: State, t_s: float, reason: str) -> None:
        if new is self.state:
            return
        ev = Event(t_s, self.state, new, reason)
        self.state = new
        self.since_s = t_s
        self.events.append(ev)
        if len(self.events) > 1000:
            del self.events[:500]
        if self.on_event is not None:
            self.on_event(ev)

    # -- external transitions --------------------------------------------------------

    def fault(self, t_s: float, reason: str) -> None:
        self._go(State.FAULT, t_s, reason)

    def stop(self, t_s: float, reason: str = "shutdown") -> None:
        self._go(State.STOPPED, t_s, reason)

    def look(self, t_s: float, reason: str) -> None:
        """An operator's saccade (``look_at``) started: SACCADE, whatever the state was."""
        self.last_saccade_s = t_s
        self.saccade_count += 1
        self._go(State.SACCADE, t_s, reason)

    def hold_idle(self, t_s: float, reason: str) -> None:
        """An operator's saccade ended: IDLE, holding until the operator resumes."""
        self._go(State.IDLE, t_s, reason)

    def reset(self, t_s: float, reason: str) -> None:
        """Leave FAULT (or STOPPED) for IDLE, on explicit request."""
        self.last_seen_s = None
        self._go(State.IDLE, t_s, reason)

    # -- the tick --------------------------------------------------------------------

    def step(
        self,
        t_s: float,
        seen: bool,
        error_rad: float | None,
        at_goal: bool,
    ) -> Action:
        """Advance the machine. ``seen``: a fresh detection this tick; ``error_rad``: the
        current angular error (None without an estimate); ``at_goal``: the head has reached
        its saccade goal."""
        c = self.cfg
        if self.state in _HALTED:
            return A_NONE
        if seen:
            self.last_seen_s = t_s
        since_seen = None if self.last_seen_s is None else t_s - self.last_seen_s
        have_target = since_seen is not None and since_seen < c.lost_after_s
        big = (
            error_rad is not None
            and c.saccades
            and error_rad > c.saccade_threshold_rad
            and t_s - self.last_saccade_s >= c.inhibit_s
        )

        if self.state is IDLE:
            if have_target and error_rad is not None:
                if big:
                    return self._saccade(t_s, "target acquired")
                self._go(PURSUIT, t_s, "target acquired near the desired point")
                return A_PURSUIT
            return A_NONE

        if self.state is SACCADE:
            if at_goal or t_s - self.since_s >= c.settle_s:
                self._go(PURSUIT, t_s, "saccade done")
                return A_PURSUIT if have_target else A_COAST
            return A_NONE

        if self.state is PURSUIT:
            if not have_target:
                self._go(LOST, t_s, "no detection")
                return A_COAST
            if (
                big
                and error_rad is not None
                and error_rad > c.saccade_threshold_rad + c.hysteresis_rad
            ):
                return self._saccade(t_s, "error above the saccade threshold")
            return A_PURSUIT

        # LOST
        if have_target and error_rad is not None:
            if big:
                return self._saccade(t_s, "target found again")
            self._go(PURSUIT, t_s, "target found again")
            return A_PURSUIT
        lost_for = t_s - self.since_s
        if lost_for < c.coast_s:
            return A_COAST
        if lost_for < c.coast_s + c.lost_timeout_s or c.lost_action is _LOST_HOLD:
            return A_HOLD
        if c.lost_action is _LOST_HOME:
            self._go(IDLE, t_s, "lost: going home")
            return A_HOME
        return A_SEARCH

    def _saccade(self, t_s: float, reason: str) -> Action:
        self.last_saccade_s = t_s
        self.saccade_count += 1
        self._go(State.SACCADE, t_s, reason)
        return Action.SACCADE
