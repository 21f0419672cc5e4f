"""The small interfaces behind which each hardware role sits: a head, a frame source and
a detector. The daemon composes these; drivers implement them for real hardware and the
simulator implements them for the simulated rig.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from foveate.control.types import FloatArray

# --- time -----------------------------------------------------------------------------


@runtime_checkable
class Clock(Protocol):
    """Monotonic time in seconds (the real clock, or a simulated one in benches).

    ``simulated`` is true for a clock that moves only when told to (a simulated rig in
    simulated time): nothing may then wait for another thread to make progress.
    """

    @property
    def simulated(self) -> bool:
        """Whether time moves only when the program moves it."""

    def now_s(self) -> float:
        """Current time in seconds."""

    def sleep_until(self, t_s: float) -> None:
        """Return once :meth:`now_s` has reached ``t_s``."""


class MonotonicClock:
    """The real clock: :func:`time.monotonic`."""

    simulated = False

    def now_s(self) -> float:
        return time.monotonic()

    def sleep_until(self, t_s: float) -> None:
        remaining_s = t_s - time.monotonic()
        if remaining_s > 0:
            time.sleep(remaining_s)

    def __repr__(self) -> str:
        return "MonotonicClock()"


class BusErrorKind(enum.StrEnum):
    """How a bus transaction failed (the status's ``bus.by_kind`` keys)."""

    TIMEOUT = "timeout"  # no (complete) reply in time
    CORRUPT = "corrupt"  # a reply that failed its checks
    SERVO_ERROR = "servo_error"  # the servo answered with an error in its status
    PORT_GONE = "port_gone"  # the serial port failed or disappeared


# --- camera ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Frame:
    """One camera frame.

    ``t_capture_s`` is the monotonic time (``time.monotonic()`` scale, or the simulated
    clock) at which the frame was exposed (mid-exposure where known); ``seq`` increases by
    one per frame the camera produced, so a gap means frames were dropped.
    """

    image: np.ndarray
    t_capture_s: float
    seq: int


@runtime_checkable
class FrameSource(Protocol):
    """A camera: a background capture that keeps only the newest frame."""

    def start(self) -> None:
        """Open the device and start capturing (idempotent)."""

    def latest(self, timeout_s: float = 0.0) -> Frame | None:
        """The newest frame not returned before, waiting at most ``timeout_s``; else None."""

    def close(self) -> None:
        """Stop capturing and release the device (idempotent)."""

    @property
    def dropped(self) -> int:
        """Frames produced by the camera but never returned by :meth:`latest`."""


# --- detector -------------------------------------------------------------------------


@dataclass(frozen=True)
class Observation:
    """A target seen in a frame.

    ``centroid_px`` is the (sub-pixel) centroid in the distorted image, ``x_norm`` the same
    point in undistorted normalized image coordinates of the camera model, ``size_px`` a
    characteristic size (equivalent diameter or marker side), ``confidence`` in [0, 1].
    """

    centroid_px: FloatArray
    x_norm: FloatArray
    size_px: float
    confidence: float
    t_capture_s: float
    seq: int


@runtime_checkable
class Detector(Protocol):
    """Frame → observation of the target, or None when it is absent."""

    def detect(self, frame: Frame) -> Observation | None:
        """Find the target in ``frame``."""


# --- head -----------------------------------------------------------------------------


class Fault(enum.Enum):
    """Named servo faults (decoded Hardware Error Status / Protocol 1.0 error bits)."""

    INPUT_VOLTAGE = "input_voltage"
    OVERHEATING = "overheating"
    MOTOR_ENCODER = "motor_encoder"
    ELECTRICAL_SHOCK = "electrical_shock"
    OVERLOAD = "overload"
    ANGLE_LIMIT = "angle_limit"
    WATCHDOG = "watchdog"


class HeadState(NamedTuple):
    """Joint state of an N-axis head at monotonic time ``t_s``.

    ``fresh`` is False when the bus read failed and the values are the last known ones;
    ``error`` then says why, and ``error_kind`` is ``PORT_GONE`` when the port vanished
    (its descriptor is then closed). ``alert`` is True when a servo reports
    a latched hardware error (decode it with the head's ``faults()``).

    Immutable; a named tuple rather than a frozen dataclass, whose ``__init__`` costs
    several times as much (one is made every tick).
    """

    positions_rad: FloatArray
    velocities_rad_s: FloatArray
    t_s: float
    fresh: bool
    alert: bool = False
    error: str | None = None
    error_kind: BusErrorKind | None = None


class CommandReport(NamedTuple):
    """What was actually sent: the clamped command and which axes were clamped
    (immutable; a named tuple, as :class:`HeadState`)."""

    sent: FloatArray
    clamped: tuple[bool, ...]
    ok: bool


class Head(Protocol):
    """A head of N servo axes (2 for pan-tilt, 1 for the rotating omni rig)."""

    @property
    def n_axes(self) -> int:
        """Number of axes."""

    def read_state(self) -> HeadState:
        """Positions, velocities and their sample time (one bus transaction)."""

    def command_velocity(self, velocities_rad_s: FloatArray) -> CommandReport:
        """Smooth-pursuit command: joint velocities, clamped to the limits."""

    def command_position(
        self, positions_rad: FloatArray, max_velocity_rad_s: float | None = None
    ) -> CommandReport:
        """Saccade command: joint positions (clamped), reached with the servo's profile."""

    def arm(self) -> None:
        """Arm the head's own safety stop (e.g. the servos' bus watchdog); the loop calls
        it right before its first tick and after the bus recovers from failures."""

    def stop(self) -> None:
        """Zero velocity on every axis (hold position)."""

    def wait_stopped(self, timeout_s: float = 0.3) -> bool:
        """True once every axis reads as standing still (within ``timeout_s``)."""

    def torque(self, enabled: bool) -> None:
        """Torque on or off on every axis."""

    def close(self) -> None:
        """Stop and release the bus."""


class Reconnectable(Protocol):
    """A device whose link can vanish and come back (a USB bus adapter)."""

    @property
    def connected(self) -> bool:
        """False once the link failed and its descriptor was closed."""

    def device_present(self) -> bool:
        """Whether the device path exists again (cheap: no I/O on the link)."""

    def reconnect(self, torque_on: bool) -> None:
        """Open the link again, check what answers and set it up as at start-up; raises
        ``ConnectionError`` or ``ValueError`` (the link closed again) if it cannot."""
