"""The host scheduler's latency requests for one thread: the EEVDF slice, the timer slack.

Linux 6.12 and newer schedule normal (``SCHED_OTHER``) threads by EEVDF: each thread has
a *slice*, the time it may run before its virtual deadline passes (by default
``sched_base_slice``, 0.75-3 ms). A thread woken with a shorter slice than the one running
gets the earlier deadline and preempts it at once, instead of waiting up to a whole slice
for the CPU. That is what a control loop that sleeps to absolute deadlines needs on a busy
machine; it asks for no privilege, and it does not give the thread more CPU than its nice
value does (only sooner).

The request is ``sched_setattr(2)`` with ``sched_runtime`` = the slice, for the calling
thread; the kernel keeps it within 100 µs-100 ms, and with ``SCHED_FLAG_RESET_ON_FORK`` the
threads that thread starts get the default slice (a recorder started from the loop thread
does not compete with it as its equal). Older kernels accept the call and ignore the field:
:func:`set_thread_slice_us` reads it back and says so.
"""

from __future__ import annotations

import ctypes
import enum
import functools
import os
import platform
from typing import NamedTuple

__all__ = [
    "SliceOutcome",
    "SliceResult",
    "set_thread_slice_us",
    "thread_slice_us",
    "set_thread_timer_slack_ns",
    "SLICE_MIN_US",
    "SLICE_MAX_US",
]

SLICE_MIN_US = 100.0
SLICE_MAX_US = 100_000.0
_SCHED_FLAG_RESET_ON_FORK = 0x01

# (sched_setattr, sched_getattr) by machine: x86_64, i386, the generic table (arm64,
# riscv64, loongarch64) and 32-bit ARM.
_SYSCALLS = {
    "x86_64": (314, 315),
    "amd64": (314, 315),
    "i386": (351, 352),
    "i686": (351, 352),
    "aarch64": (274, 275),
    "arm64": (274, 275),
    "riscv64": (274, 275),
    "loongarch64": (274, 275),
    "armv7l": (380, 381),
    "armv6l": (380, 381),
    "armv8l": (380, 381),
}


class SliceOutcome(enum.Enum):
    """What became of a slice request."""

    APPLIED = "applied"  # the kernel holds the requested slice (read back)
    IGNORED = "ignored"  # the call worked, the kernel keeps no slice (before Linux 6.12)
    UNSUPPORTED = "unsupported"  # not Linux, an unknown machine, or the call failed
    DEFAULT = "default"  # nothing asked (0): the kernel's own slice


class SliceResult(NamedTuple):
    """What :func:`set_thread_slice_us` did: its outcome, the slice the kernel holds now and
    why, when it was not applied."""

    outcome: SliceOutcome
    slice_us: float  # what the kernel holds now (0 when unknown or the default)
    detail: str


class _SchedAttr(ctypes.Structure):
    _fields_ = [
        ("size", ctypes.c_uint32),
        ("sched_policy", ctypes.c_uint32),
        ("sched_flags", ctypes.c_uint64),
        ("sched_nice", ctypes.c_int32),
        ("sched_priority", ctypes.c_uint32),
        ("sched_runtime", ctypes.c_uint64),
        ("sched_deadline", ctypes.c_uint64),
        ("sched_period", ctypes.c_uint64),
        ("sched_util_min", ctypes.c_uint32),
        ("sched_util_max", ctypes.c_uint32),
    ]


@functools.cache
def _libc() -> ctypes.CDLL | None:
    """The C library, from the process's own symbols (no ``find_library``: it runs
    ``ldconfig`` in a subprocess), once."""
    if os.uname().sysname != "Linux":
        return None
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


def _numbers() -> tuple[int, int] | None:
    machine = platform.machine().lower()
    if ctypes.sizeof(ctypes.c_void_p) == 4:  # a 32-bit userland on a 64-bit kernel
        machine = {"aarch64": "armv7l", "arm64": "armv7l", "x86_64": "i386"}.get(machine, machine)
    return _SYSCALLS.get(machine)


def _get(libc: ctypes.CDLL, nr_get: int) -> _SchedAttr | None:
    attr = _SchedAttr()
    if libc.syscall(nr_get, 0, ctypes.byref(attr), ctypes.sizeof(_SchedAttr), 0) != 0:
        return None
    return attr


def thread_slice_us() -> float | None:
    """The calling thread's slice as the kernel reports it (µs: the one asked for, else the
    kernel's default; 0 on kernels that keep none), or None where it cannot be read."""
    libc, nrs = _libc(), _numbers()
    if libc is None or nrs is None:
        return None
    attr = _get(libc, nrs[1])
    return None if attr is None else attr.sched_runtime / 1000.0


def set_thread_slice_us(slice_us: float) -> SliceResult:
    """Ask for a slice of ``slice_us`` for the calling thread, keeping its policy and nice
    value; 0 (or less) asks nothing, and other values are kept within the kernel's 100 µs to
    100 ms. Threads and processes the thread starts later get the kernel's default slice
    again (reset on fork). Never raises: the result says what happened."""
    if not slice_us > 0:
        return SliceResult(SliceOutcome.DEFAULT, 0.0, "the kernel's default slice")
    slice_us = min(max(float(slice_us), SLICE_MIN_US), SLICE_MAX_US)
    libc, nrs = _libc(), _numbers()
    if libc is None or nrs is None:
        return SliceResult(
            SliceOutcome.UNSUPPORTED, 0.0, f"no sched_setattr on {platform.machine()}"
        )
    nr_set, nr_get = nrs
    attr = _get(libc, nr_get)
    if attr is None:
        err = ctypes.get_errno()
        return SliceResult(SliceOutcome.UNSUPPORTED, 0.0, f"sched_getattr: {os.strerror(err)}")
    if attr.sched_policy not in (os.SCHED_OTHER, getattr(os, "SCHED_BATCH", 3)):
        # SCHED_FIFO/RR threads preempt normal ones anyway; leave them as they are.
        return SliceResult(SliceOutcome.IGNORED, 0.0, "the thread is not SCHED_OTHER")
    attr.size = ctypes.sizeof(_SchedAttr)
    attr.sched_flags = _SCHED_FLAG_RESET_ON_FORK  # the thread's own, not its children's
    attr.sched_runtime = int(round(slice_us * 1000.0))
    if libc.syscall(nr_set, 0, ctypes.byref(attr), 0) != 0:
        err = ctypes.get_errno()
        return SliceResult(SliceOutcome.UNSUPPORTED, 0.0, f"sched_setattr: {os.strerror(err)}")
    held = _get(libc, nr_get)
    if held is None or held.sched_runtime == 0:
        return SliceResult(
            SliceOutcome.IGNORED, 0.0, "this kernel keeps no slice for normal threads"
        )
    return SliceResult(SliceOutcome.APPLIED, held.sched_runtime / 1000.0, "")


def set_thread_timer_slack_ns(slack_ns: int = 1000) -> bool:
    """Set the calling thread's timer slack (Linux; default 50 µs), so that a sleep to a
    deadline ends at it rather than up to 50 µs after it; whether it was set."""
    libc = _libc()
    if libc is None:
        return False
    pr_set_timerslack = 29
    return bool(libc.prctl(pr_set_timerslack, int(slack_ns), 0, 0, 0) == 0)
