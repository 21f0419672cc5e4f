"""Faults on the wire of the emulated Dynamixel bus.

A :class:`WireFaults` object sits between the bus dispatch (which produces the status
packets the firmware would send) and the transport (which writes them to the host). Each
fault targets one servo (``servo_id``) or the whole bus (``servo_id=None``) and fires on
every matching reply, on a seeded random fraction of them (``probability``), and/or on the
next ``count`` of them. Fault kinds:

``drop``
    the reply is lost (the host never sees it).
``corrupt``
    the last byte of the reply (CRC high byte in Protocol 2.0, checksum in 1.0) is
    inverted, so the host's integrity check fails.
``truncate``
    only the first ``truncate_to`` bytes of the reply arrive (default: half of it).
``delay``
    the reply arrives ``delay_s`` later than it would.
``duplicate``
    the reply arrives twice.
``offline``
    the servo is off the bus: it neither receives instructions nor answers. In a
    chained reply (sync read, bulk read, fast sync read) the servos after it stay silent
    too, because each of them waits for its predecessor's status packet. This kind is
    evaluated per instruction packet addressed to the servo (not per reply).

Faults are plain data (:meth:`WireFault.from_dict` / :meth:`WireFault.to_dict`) so that the
control interface can script them from another process.
"""

from __future__ import annotations

import enum
import logging
import random
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from foveate.control.errors import FoveateError

logger = logging.getLogger(__name__)

__all__ = [
    "FaultKind",
    "Reply",
    "WireFault",
    "WireFaultError",
    "WireFaults",
]


@dataclass(frozen=True)
class Reply:
    """One status packet as it leaves the emulated bus.

    ``delay_s`` is the time between the previous event on the wire seen by the host (the
    end of the request for the first reply, the delivery of the previous reply for the
    following ones) and the delivery of this reply. It is 0 when the wire-time model is
    off, unless a ``delay`` fault adds to it.
    """

    data: bytes
    delay_s: float = 0.0
    source_id: int | None = None

    def __init__(self, data: bytes, delay_s: float = 0.0, source_id: int | None = None) -> None:
        # built for every reply: fills the instance dictionary at once (the generated
        # __init__ of a frozen dataclass calls object.__setattr__ per field)
        self.__dict__.update(data=data, delay_s=delay_s, source_id=source_id)


class WireFaultError(FoveateError, ValueError):
    """A wire fault specification is invalid (names the offending key or value)."""


class FaultKind(enum.Enum):
    """What a wire fault does to a reply."""

    DROP = "drop"
    CORRUPT = "corrupt"
    TRUNCATE = "truncate"
    DELAY = "delay"
    DUPLICATE = "duplicate"
    OFFLINE = "offline"


@dataclass
class WireFault:
    """One scripted fault; see the module documentation for the kinds.

    ``count`` is the number of times the fault may still fire (``None``: unlimited);
    ``probability`` the chance that it fires on a matching reply.
    """

    kind: FaultKind
    servo_id: int | None = None
    count: int | None = None
    probability: float = 1.0
    delay_s: float = 0.0
    truncate_to: int | None = None
    fired: int = field(default=0, compare=False)

    def __post_init__(self) -> None:
        if not 0.0 <= self.probability <= 1.0:
            raise WireFaultError(f"wire fault probability {self.probability} not in [0, 1]")
        if self.count is not None and self.count < 0:
            raise WireFaultError(f"wire fault count {self.count} must be >= 0")
        if self.servo_id is not None and not 0 <= self.servo_id <= 252:
            raise WireFaultError(f"wire fault servo id {self.servo_id} not in 0..252")
        if self.delay_s < 0.0:
            raise WireFaultError(f"wire fault delay_s {self.delay_s} must be >= 0")
        if self.truncate_to is not None and self.truncate_to < 0:
            raise WireFaultError(f"wire fault truncate_to {self.truncate_to} must be >= 0")

    @property
    def exhausted(self) -> bool:
        """True once a counted fault has fired ``count`` times."""
        return self.count is not None and self.count <= 0

    def matches(self, servo_ids: Sequence[int | None]) -> bool:
        """Whether this fault targets a reply coming from any of ``servo_ids``."""
        return self.servo_id is None or self.servo_id in servo_ids

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any]) -> WireFault:
        """Build a fault from ``{"kind": "drop", "id": 1, "count": 2, ...}``.

        Keys: ``kind`` (required; one of the :class:`FaultKind` values), ``id`` (servo id,
        omitted or null for the whole bus), ``count``, ``probability``, ``delay_s``,
        ``truncate_to``.
        """
        allowed = {"kind", "id", "count", "probability", "delay_s", "truncate_to"}
        unknown = set(spec) - allowed
        if unknown:
            raise WireFaultError(
                f"unknown wire fault key(s) {sorted(unknown)}; allowed: {sorted(allowed)}"
            )
        if "kind" not in spec:
            raise WireFaultError("wire fault spec needs a 'kind'")
        try:
            kind = FaultKind(str(spec["kind"]).lower())
        except ValueError:
            names = [k.value for k in FaultKind]
            raise WireFaultError(
                f"unknown wire fault kind {spec['kind']!r}; allowed: {names}"
            ) from None
        try:
            servo_id = None if spec.get("id") is None else int(spec["id"])
            count = None if spec.get("count") is None else int(spec["count"])
            probability = float(spec.get("probability", 1.0))
            delay_s = float(spec.get("delay_s", 0.0))
            truncate_to = None if spec.get("truncate_to") is None else int(spec["truncate_to"])
        except (TypeError, ValueError) as exc:
            raise WireFaultError(f"bad wire fault value in {dict(spec)!r}: {exc}") from None
        return cls(
            kind=kind,
            servo_id=servo_id,
            count=count,
            probability=probability,
            delay_s=delay_s,
            truncate_to=truncate_to,
        )

    def to_dict(self) -> dict[str, Any]:
        """The inverse of :meth:`from_dict` (plus the number of times it ``fired``)."""
        return {
            "kind": self.kind.value,
            "id": self.servo_id,
            "count": self.count,
            "probability": self.probability,
            "delay_s": self.delay_s,
            "truncate_to": self.truncate_to,
            "fired": self.fired,
        }


class WireFaults:
    """The set of active wire faults of one bus, with a seeded random source.

    Thread-safe: the control interface adds and clears faults while the transport thread
    applies them.
    """

    def __init__(self, seed: int = 0) -> None:
        self._faults: list[WireFault] = []
        self._rng = random.Random(seed)
        self._lock = threading.Lock()

    def add(self, fault: WireFault | Mapping[str, Any]) -> WireFault:
        """Activate a fault (a :class:`WireFault` or its dict form); returns it."""
        wf = fault if isinstance(fault, WireFault) else WireFault.from_dict(fault)
        with self._lock:
            self._faults.append(wf)
        logger.info("wire fault added: %s", wf.to_dict())
        return wf

    def drop(
        self, servo_id: int | None = None, *, count: int | None = None, probability: float = 1.0
    ) -> WireFault:
        """Shorthand: lose replies."""
        return self.add(WireFault(FaultKind.DROP, servo_id, count, probability))

    def corrupt(
        self, servo_id: int | None = None, *, count: int | None = None, probability: float = 1.0
    ) -> WireFault:
        """Shorthand: break the CRC / checksum of replies."""
        return self.add(WireFault(FaultKind.CORRUPT, servo_id, count, probability))

    def truncate(
        self,
        servo_id: int | None = None,
        *,
        count: int | None = None,
        probability: float = 1.0,
        truncate_to: int | None = None,
    ) -> WireFault:
        """Shorthand: cut replies short (to ``truncate_to`` bytes, default half)."""
        return self.add(
            WireFault(FaultKind.TRUNCATE, servo_id, count, probability, truncate_to=truncate_to)
        )

    def delay(
        self,
        servo_id: int | None = None,
        *,
        delay_s: float,
        count: int | None = None,
        probability: float = 1.0,
    ) -> WireFault:
        """Shorthand: deliver replies ``delay_s`` late."""
        return self.add(WireFault(FaultKind.DELAY, servo_id, count, probability, delay_s=delay_s))

    def duplicate(
        self, servo_id: int | None = None, *, count: int | None = None, probability: float = 1.0
    ) -> WireFault:
        """Shorthand: deliver replies twice."""
        return self.add(WireFault(FaultKind.DUPLICATE, servo_id, count, probability))

    def offline(self, servo_id: int, *, count: int | None = None) -> WireFault:
        """Shorthand: take a servo off the bus (for ``count`` instruction packets)."""
        return self.add(WireFault(FaultKind.OFFLINE, servo_id, count))

    def clear(self, servo_id: int | None = None, kind: FaultKind | str | None = None) -> int:
        """Remove faults (all, or those of one servo and/or kind); returns how many."""
        k = FaultKind(kind) if isinstance(kind, str) else kind
        with self._lock:
            keep = [
                f
                for f in self._faults
                if not ((servo_id is None or f.servo_id == servo_id) and (k is None or f.kind is k))
            ]
            removed = len(self._faults) - len(keep)
            self._faults = keep
        return removed

    def active(self) -> list[WireFault]:
        """A snapshot (copies) of the faults still able to fire."""
        with self._lock:
            return [replace(f) for f in self._faults if not f.exhausted]

    def __bool__(self) -> bool:
        with self._lock:
            return any(not f.exhausted for f in self._faults)

    def _fires(self, f: WireFault) -> bool:
        # caller holds the lock
        if f.exhausted:
            return False
        if f.probability < 1.0 and self._rng.random() >= f.probability:
            return False
        f.fired += 1
        if f.count is not None:
            f.count -= 1
        return True

    def is_offline(self, servo_id: int) -> bool:
        """Whether ``servo_id`` is off the bus for the current instruction packet.

        Call once per instruction packet addressed to (or involving) the servo; a counted
        ``offline`` fault is consumed by the call.
        """
        with self._lock:
            if not self._faults:
                return False
            return any(
                self._fires(f)
                for f in self._faults
                if f.kind is FaultKind.OFFLINE and f.servo_id == servo_id
            )

    def apply(self, reply: Reply, servo_ids: Sequence[int | None] | None = None) -> list[Reply]:
        """The replies that reach the host in place of ``reply``.

        ``servo_ids`` are the servos that contributed to the reply (several for a fast
        sync / bulk read packet); default ``[reply.source_id]``.
        """
        ids: Sequence[int | None] = [reply.source_id] if servo_ids is None else servo_ids
        with self._lock:
            if not self._faults:
                return [reply]
            data = reply.data
            delay_s = reply.delay_s
            copies = 1
            for f in self._faults:
                if f.kind is FaultKind.OFFLINE or not f.matches(ids):
                    continue
                if not self._fires(f):
                    continue
                if f.kind is FaultKind.DROP:
                    logger.debug("wire fault: drop reply from %s", ids)
                    return []
                if f.kind is FaultKind.CORRUPT and data:
                    data = data[:-1] + bytes([data[-1] ^ 0xFF])
                elif f.kind is FaultKind.TRUNCATE:
                    n = len(data) // 2 if f.truncate_to is None else f.truncate_to
                    data = data[: min(n, len(data))]
                elif f.kind is FaultKind.DELAY:
                    delay_s += f.delay_s
                elif f.kind is FaultKind.DUPLICATE:
                    copies += 1
            self._faults = [f for f in self._faults if not f.exhausted]
        first = Reply(data, delay_s, reply.source_id)
        return [first] + [Reply(data, 0.0, reply.source_id) for _ in range(copies - 1)]
