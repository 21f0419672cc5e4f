"""Transports that put an emulated bus behind a serial device.

:class:`PtyBus`
    a pseudo-terminal: any serial client (pyserial, the ROBOTIS SDK's
    ``PortHandler(path)``, ``minicom``) opens :attr:`PtyBus.path` (or the stable symlink
    given as ``link=``) and talks to the emulated servos. A background thread waits on the
    master side with :func:`select.select` (no busy wait), feeds the received bytes to the
    bus and writes each reply at its absolute monotonic deadline (the delays of the
    wire-time model and of ``delay`` wire faults). :meth:`PtyBus.unplug` models a USB
    adapter pulled out for a while: the pty is closed (a client's descriptor then fails
    with EIO) and the symlink removed; later a new pty appears and the link points to it.

:class:`SimSerial`
    an in-process, pyserial-compatible port over the same bus core, for fast tests: no
    thread, no file descriptor. ``serial.serial_for_url("foveate-sim://NAME")`` returns one
    connected to the bus registered as ``NAME`` with :func:`register_bus`.

Both only need an object with ``feed(data: bytes) -> list[Reply]`` (a
:class:`foveate.sim_backend.bus.Bus`).
"""

from __future__ import annotations

import contextlib
import errno
import heapq
import logging
import os
import select
import sys
import threading
import time
import tty
import types
from pathlib import Path
from typing import Any, Protocol

import serial

from foveate.control.errors import FoveateError
from foveate.drivers.control_tables import MessageKeyError
from foveate.drivers.scheduling import set_thread_slice_us, set_thread_timer_slack_ns
from foveate.sim_backend.wire_faults import Reply

logger = logging.getLogger(__name__)

__all__ = [
    "URL_SCHEME",
    "BusRegistryError",
    "ByteBus",
    "PtyBus",
    "SimSerial",
    "TransportError",
    "get_bus",
    "register_bus",
    "registered_buses",
    "unregister_bus",
]

#: URL scheme of the in-process transport: ``foveate-sim://NAME``.
URL_SCHEME = "foveate-sim"

_READ_CHUNK = 4096


class ByteBus(Protocol):
    """What a transport needs from a bus: bytes in, timed replies out."""

    def feed(self, data: bytes) -> list[Reply]:
        """Consume request bytes; return the replies they provoke."""
        ...


class TransportError(FoveateError, OSError):
    """The transport could not be set up (pty, symlink) or is closed."""


class BusRegistryError(MessageKeyError):
    """No bus registered under a ``foveate-sim://`` name, or the name is taken."""


# --------------------------------------------------------------------------- pty


class PtyBus:
    """Serve ``bus`` on a pseudo-terminal; see the module documentation.

    ``link``: optional path of a symlink to the slave device, kept for the lifetime of the
    transport (an existing symlink there is replaced; any other file is an error).
    ``slice_us``: the serving thread's scheduler slice (:mod:`foveate.drivers.scheduling`;
    0 = the kernel's default), short so that a request is answered as soon as it is in, as
    a servo answers, even when the host is busy. Use as a context manager, or call
    :meth:`close`.
    """

    def __init__(
        self,
        bus: ByteBus,
        *,
        link: str | os.PathLike[str] | None = None,
        name: str = "pty-bus",
        slice_us: float = 100.0,
    ) -> None:
        self._bus = bus
        self._slice_us = slice_us
        self._master_fd, self._slave_fd = os.openpty()
        try:
            tty.setraw(self._slave_fd)
            os.set_blocking(self._master_fd, False)
            self.path: str = os.ttyname(self._slave_fd)
            self._wake_r, self._wake_w = os.pipe()
        except OSError:
            os.close(self._master_fd)
            os.close(self._slave_fd)
            raise
        self.link: Path | None = None
        if link is not None:
            try:
                self._make_link(Path(link))
            except OSError:
                self._close_fds()
                raise
        self._stop = threading.Event()
        self._cpu_s = 0.0  # the thread's CPU time when it ended (read live while it runs)
        self._cpu_clock: int | None = None  # the thread's CPU-time clock (Linux, POSIX)
        self.bytes_in = 0
        self.bytes_out = 0
        self._error: BaseException | None = None
        self._unplug_s: float | None = None  # requested by unplug(), done by the thread
        self._plugged = threading.Event()
        self._plugged.set()
        self.unplugs = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()
        logger.info("emulated bus on %s%s", self.path, f" (link {self.link})" if link else "")

    # -- public API ----------------------------------------------------------

    @property
    def device(self) -> str:
        """The path clients should open: the symlink if any, else the slave device."""
        return str(self.link) if self.link is not None else self.path

    @property
    def cpu_time_s(self) -> float:
        """CPU time consumed so far by the transport thread.

        Read from the thread's CPU-time clock while it runs (no system call on the
        thread's own path); its final ``time.thread_time()`` once it has stopped.
        """
        clock = self._cpu_clock
        if clock is not None and self._thread.is_alive():
            with contextlib.suppress(OSError):
                return time.clock_gettime(clock)
        return self._cpu_s

    @property
    def running(self) -> bool:
        """True while the transport thread serves the bus."""
        return self._thread.is_alive()

    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the transport thread, if any."""
        return self._error

    @property
    def plugged(self) -> bool:
        """False while an :meth:`unplug` lasts."""
        return self._plugged.is_set()

    def unplug(self, for_s: float) -> None:
        """Pull the adapter out for ``for_s`` seconds (returns at once): the pty closes, so
        a client's descriptor reads EIO, and the link disappears; after ``for_s`` a new
        pty is opened (another device name) and the link points to it."""
        if not 0.0 <= for_s <= 3600.0:
            raise ValueError(f"unplug duration must be within [0, 3600] s, got {for_s}")
        if not self._plugged.is_set():
            raise ValueError("the bus is already unplugged")
        self._plugged.clear()
        self._unplug_s = float(for_s)
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"u")

    def wait_plugged(self, timeout_s: float) -> bool:
        """Wait until the bus is plugged in (True) or ``timeout_s`` passes (False)."""
        return self._plugged.wait(timeout_s)

    def close(self) -> None:
        """Stop the thread (joined), remove the symlink, close the pty. Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")
        self._thread.join()
        self._close_fds()
        if self.link is not None:
            with contextlib.suppress(FileNotFoundError):
                if self.link.is_symlink():
                    self.link.unlink()
        logger.info("emulated bus on %s closed", self.path)

    def __enter__(self) -> PtyBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals -----------------------------------------------------------

    def _make_link(self, link: Path) -> None:
        if link.exists() and not link.is_symlink():
            raise TransportError(errno.EEXIST, f"--link path {link} exists and is not a symlink")
        tmp = link.with_name(f".{link.name}.{os.getpid()}.tmp")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        os.symlink(self.path, tmp)
        os.replace(tmp, link)
        self.link = link

    def _close_fds(self) -> None:
        for fd in (self._master_fd, self._slave_fd, self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    def _do_unplug(self, for_s: float) -> None:
        """On the transport thread: close the pty, wait ``for_s``, open a new one."""
        self.unplugs += 1
        for fd in (self._master_fd, self._slave_fd):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._master_fd = self._slave_fd = -1
        if self.link is not None:
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()
        logger.info("emulated bus unplugged for %.2f s", for_s)
        deadline = time.monotonic() + for_s
        while not self._stop.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            readable, _, _ = select.select([self._wake_r], [], [], remaining)
            if readable:
                with contextlib.suppress(OSError):
                    os.read(self._wake_r, 64)
        if self._stop.is_set():
            return
        self._master_fd, self._slave_fd = os.openpty()
        tty.setraw(self._slave_fd)
        os.set_blocking(self._master_fd, False)
        self.path = os.ttyname(self._slave_fd)
        if self.link is not None:
            self._make_link(self.link)
        self._plugged.set()
        logger.info("emulated bus plugged in again on %s", self.path)

    def _run(self) -> None:
        pending: list[tuple[float, int, bytes]] = []  # (deadline, seq, data) heap
        seq = 0
        # A reply scheduled by the wire-time model leaves at its deadline, not 50 µs late.
        set_thread_timer_slack_ns(1000)
        # Answer as a servo does, as soon as the request is in, also on a busy host.
        res = set_thread_slice_us(self._slice_us)
        logger.debug("emulated bus thread's scheduler slice: %s", res)
        with contextlib.suppress(AttributeError, OSError):  # not on every platform
            self._cpu_clock = time.pthread_getcpuclockid(threading.get_ident())
        stopping = self._stop.is_set
        monotonic = time.monotonic
        wait = select.select
        wake_r = self._wake_r
        try:
            while not stopping():
                if self._unplug_s is not None:
                    for_s, self._unplug_s = self._unplug_s, None
                    pending.clear()  # replies in flight are lost with the cable
                    self._do_unplug(for_s)
                    continue
                master = self._master_fd
                timeout_s: float | None = None
                if pending:
                    timeout_s = max(0.0, pending[0][0] - monotonic())
                readable, _, _ = wait([master, wake_r], [], [], timeout_s)
                if wake_r in readable:
                    with contextlib.suppress(OSError):
                        os.read(wake_r, 64)
                    if stopping():
                        break
                if master in readable:
                    data = self._read_master()
                    if data:
                        t = monotonic()
                        self.bytes_in += len(data)
                        # looked up per chunk: a bench may wrap the bus's feed while it runs
                        for reply in self._bus.feed(data):
                            t += reply.delay_s
                            if not pending and reply.delay_s <= 0.0:
                                self._write_master(reply.data)  # due now, nothing before it
                                continue
                            heapq.heappush(pending, (t, seq, reply.data))
                            seq += 1
                if pending:
                    now = monotonic()
                    while pending and pending[0][0] <= now:
                        _, _, out = heapq.heappop(pending)
                        self._write_master(out)
        except Exception as exc:  # pragma: no cover - reported through .error
            self._error = exc
            logger.exception("pty transport thread stopped")
        finally:
            self._cpu_s = time.thread_time()
            self._cpu_clock = None

    def _read_master(self) -> bytes:
        try:
            return os.read(self._master_fd, _READ_CHUNK)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:  # no slave open: nothing to read
                time.sleep(0.001)
                return b""
            raise

    def _write_master(self, data: bytes) -> None:
        try:  # a reply fits the pty's buffer: one write
            n = os.write(self._master_fd, data)
        except BlockingIOError:
            n = 0
        self.bytes_out += n
        if n == len(data):
            return
        view = memoryview(data)[n:]
        while view and not self._stop.is_set():
            try:
                n = os.write(self._master_fd, view)
            except BlockingIOError:
                select.select([], [self._master_fd], [], 0.05)
                continue
            self.bytes_out += n
            view = view[n:]


# --------------------------------------------------------------------------- registry

_registry: dict[str, ByteBus] = {}
_registry_lock = threading.Lock()


def register_bus(name: str, bus: ByteBus, *, replace: bool = False) -> str:
    """Make ``bus`` reachable as ``foveate-sim://name``; returns that URL."""
    if not name or "/" in name:
        raise BusRegistryError(f"bad in-process bus name {name!r} (non-empty, no '/')")
    with _registry_lock:
        if name in _registry and not replace and _registry[name] is not bus:
            raise BusRegistryError(f"in-process bus name {name!r} is already registered")
        _registry[name] = bus
    _install_url_handler()
    return f"{URL_SCHEME}://{name}"


def unregister_bus(name: str) -> None:
    """Forget the bus registered as ``name`` (no error if absent)."""
    with _registry_lock:
        _registry.pop(name, None)


def get_bus(name: str) -> ByteBus:
    """The bus registered as ``name``; :class:`BusRegistryError` naming the known ones."""
    with _registry_lock:
        try:
            return _registry[name]
        except KeyError:
            raise BusRegistryError(
                f"no in-process bus {name!r}; registered: {sorted(_registry)}"
            ) from None


def registered_buses() -> list[str]:
    """Names of the registered in-process buses."""
    with _registry_lock:
        return sorted(_registry)


# --------------------------------------------------------------------------- in-process


class SimSerial(serial.SerialBase):
    """In-process pyserial port over an emulated bus (see :func:`register_bus`).

    Construct with ``SimSerial("foveate-sim://NAME")``, ``SimSerial(bus=bus)`` or through
    ``serial.serial_for_url``. Replies become readable at their monotonic deadline
    (``delay_s`` of each :class:`Reply`), so a wire-time model or a ``delay`` fault is
    felt by the reader; ``read(size)`` honours :attr:`timeout` like pyserial's.
    """

    is_open: bool

    def __init__(self, *args: Any, bus: ByteBus | None = None, **kwargs: Any) -> None:
        self._bus_obj: ByteBus | None = bus
        self._cond = threading.Condition()
        self._ready = bytearray()
        self._pending: list[tuple[float, int, bytes]] = []
        self._seq = 0
        if bus is not None and not args and "port" not in kwargs:
            kwargs["port"] = f"{URL_SCHEME}://<direct>"
        super().__init__(*args, **kwargs)

    # pyserial hooks -------------------------------------------------------------

    def open(self) -> None:
        """Connect to the bus named by the port URL (or given as ``bus=``)."""
        if self.is_open:
            raise serial.SerialException("Port is already open.")
        if self._port is None:
            raise serial.SerialException("Port must be configured before it can be used.")
        if self._bus_obj is None:
            self._bus_obj = get_bus(self._parse_url(str(self._port)))
        self.is_open = True
        self.reset_input_buffer()

    @staticmethod
    def _parse_url(url: str) -> str:
        prefix = f"{URL_SCHEME}://"
        if not url.lower().startswith(prefix):
            raise serial.SerialException(f"expected a URL of the form {prefix}NAME, got {url!r}")
        name = url[len(prefix) :].split("?", 1)[0]
        if not name:
            raise serial.SerialException(f"no bus name in {url!r}")
        return name

    def from_url(self, url: str) -> str:
        """pyserial hook: return the bus name of ``url``."""
        return self._parse_url(url)

    def _reconfigure_port(self, *args: Any, **kwargs: Any) -> None:
        """Nothing to configure (baud rate etc. are accepted and ignored)."""

    def close(self) -> None:
        """Close the port (pending replies are discarded)."""
        self.is_open = False
        with self._cond:
            self._ready.clear()
            self._pending.clear()
            self._cond.notify_all()

    def _check_open(self) -> None:
        if not self.is_open:
            raise serial.PortNotOpenError()

    def _collect(self, now: float) -> float | None:
        # caller holds the condition; returns the next deadline
        while self._pending and self._pending[0][0] <= now:
            self._ready += heapq.heappop(self._pending)[2]
        return self._pending[0][0] if self._pending else None

    @property
    def in_waiting(self) -> int:
        """Bytes readable now."""
        self._check_open()
        with self._cond:
            self._collect(time.monotonic())
            return len(self._ready)

    @property
    def out_waiting(self) -> int:
        """Always 0: writes are delivered to the bus at once."""
        return 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        """Deliver ``data`` to the bus; its replies are queued at their deadlines."""
        self._check_open()
        assert self._bus_obj is not None
        payload = bytes(data)
        replies = self._bus_obj.feed(payload)
        t = time.monotonic()
        with self._cond:
            for reply in replies:
                t += reply.delay_s
                heapq.heappush(self._pending, (t, self._seq, reply.data))
                self._seq += 1
            self._cond.notify_all()
        return len(payload)

    def read(self, size: int = 1) -> bytes:
        """Read up to ``size`` bytes, waiting at most :attr:`timeout` (None: forever)."""
        self._check_open()
        timeout_s = self._timeout
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            while True:
                now = time.monotonic()
                next_s = self._collect(now)
                if len(self._ready) >= size or not self.is_open:
                    break
                if deadline is not None and now >= deadline:
                    break
                wait_until = next_s
                if deadline is not None:
                    wait_until = deadline if wait_until is None else min(wait_until, deadline)
                self._cond.wait(None if wait_until is None else max(0.0, wait_until - now))
            out = bytes(self._ready[:size])
            del self._ready[:size]
            return out

    def reset_input_buffer(self) -> None:
        """Discard bytes already received (replies still in flight are kept)."""
        with self._cond:
            self._collect(time.monotonic())
            self._ready.clear()

    def reset_output_buffer(self) -> None:
        """Nothing is buffered on output."""

    def flush(self) -> None:
        """Nothing is buffered on output."""

    def _update_dtr_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        """Always True."""
        return True

    @property
    def dsr(self) -> bool:
        """Always True."""
        return True

    @property
    def ri(self) -> bool:
        """Always False."""
        return False

    @property
    def cd(self) -> bool:
        """Always True."""
        return True


_HANDLER_PACKAGE = __name__
_HANDLER_MODULE = f"{__name__}.protocol_{URL_SCHEME}"


def _install_url_handler() -> None:
    """Make ``serial.serial_for_url("foveate-sim://...")`` return a :class:`SimSerial`.

    pyserial imports ``<package>.protocol_<scheme>`` for each package listed in
    ``serial.protocol_handler_packages`` and uses its ``Serial`` class; the handler
    module is registered directly in :data:`sys.modules` (the scheme contains a hyphen).
    """
    if _HANDLER_MODULE not in sys.modules:
        module = types.ModuleType(_HANDLER_MODULE, "pyserial handler for foveate-sim://")
        module.Serial = SimSerial  # type: ignore[attr-defined]
        sys.modules[_HANDLER_MODULE] = module
    if _HANDLER_PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(_HANDLER_PACKAGE)


_install_url_handler()
