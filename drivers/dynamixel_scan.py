"""Find the Dynamixel servos on a bus, across protocols and baud rates (``foveate scan``).

For each protocol and baud rate asked for (default: Protocol 2.0 then 1.0, at 57600,
115200, 1000000, 2000000, 3000000, 4000000 and 9600 bps) the scan pings every ID of
``ids`` and, for each servo that answers, reads its model number, firmware version,
baud-rate register, operating mode (Protocol 2.0: the Operating Mode register; 1.0: joint /
wheel / multi-turn from the CW/CCW angle limits) and hardware error state (2.0: the
Hardware Error Status register; 1.0: the error bits of its status packets), decoded into
names.

Discovery on Protocol 2.0 uses one broadcast PING, read with this module's own receive
window instead of the SDK's ``broadcastPing`` (which always waits for ID 252, ~0.8 s at
1 Mbps, ~4.4 s at 9600 bps): servos answer in ID order, and the window covers the
transmission of every status packet up to the highest requested ID plus the SDK's 3 ms
allowance per ID, so ``ids`` 0-20 take ~0.07 s. When the requested IDs are few and high,
individual PINGs are cheaper and are used instead (whichever the estimate says is
shorter). Protocol 1.0 has no broadcast PING, so each ID is pinged on its own. Every wait
uses the :class:`~foveate.drivers.dynamixel_port.PortHandler` packet timeout (transmission
time + twice the USB latency allowance + 2 ms), which blocks without spinning; the
latency allowance is the port's FTDI latency timer when it can be read, else 1 ms.

A servo answers only at its own baud rate, but an emulated bus (or a loopback) answers at
every rate; the same servo (protocol, ID, model number, firmware) found at several rates is
reported once, at the rate its Baud Rate register names if that is one of them, else at
the first rate it answered at. Servos that share an ID but differ in model or firmware
are all reported.

The full default sweep of all 253 IDs takes about 20 s with a 1 ms USB latency timer
(Protocol 2.0: ~0.8 s per rate, ~4.5 s at 9600 bps; Protocol 1.0: ~1 s per rate, ~4 s at
9600 bps); fewer ``bauds`` and ``ids`` shorten it proportionally.

Register addresses and values are read from :mod:`foveate.drivers.control_tables`; for a
model not in the tables, the addresses every model of the protocol shares there are used.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from dynamixel_sdk import COMM_SUCCESS, INST_PING, PacketHandler

from foveate.drivers import control_tables as ct
from foveate.drivers.dynamixel_port import PortError, PortHandler, ftdi_latency_ms
from foveate.drivers.dynamixel_registers import HW_ERROR_BITS, P1_ERROR_BITS

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_BAUDS",
    "DEFAULT_PROTOCOLS",
    "MAX_ID",
    "READ_ATTEMPTS",
    "ServoInfo",
    "dedupe",
    "scan",
]

#: Largest servo ID a scan may ping.
MAX_ID = 252
DEFAULT_BAUDS: tuple[int, ...] = (57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 9600)
DEFAULT_PROTOCOLS: tuple[int, ...] = (2, 1)
#: Attempts at each detail read of a servo that answered PING (a lost reply is retried).
READ_ATTEMPTS = 3

#: The fields the scan reads, as every model of each protocol in the tables has them (used
#: for a model that is not in the tables).
_SHARED: Mapping[int, Mapping[str, ct.Field]] = {
    protocol: {
        name: ct.shared_field((s for s in ct.MODELS.values() if s.protocol == protocol), name)
        for name in names
    }
    for protocol, names in (
        (2, ("firmware_version", "baud_rate", "operating_mode", "hardware_error_status")),
        (1, ("firmware_version", "baud_rate", "cw_angle_limit", "ccw_angle_limit")),
    )
}
#: Protocol 1.0: one read from address 0 through the last field the scan needs.
_P1_BLOCK_LEN = max(f.address + f.size for f in _SHARED[1].values())

_PING_STATUS_LEN = 14  # Protocol 2.0 PING status packet
_HEADER2 = b"\xff\xff\xfd\x00"


@dataclass
class ServoInfo:
    """One servo found by :func:`scan`.

    ``hardware_error``: the Hardware Error Status register (2.0) or the status packets'
    error bits (1.0), None if it could not be read; ``errors``: their names.
    ``baud_register_bps``: the rate the servo's Baud Rate register names (None if it
    could not be read). ``also_answered_bps``: other rates it answered at (emulated buses
    only).
    """

    protocol: int
    id: int
    baud: int
    model_number: int
    model: str
    firmware: int | None = None
    mode: str | None = None
    hardware_error: int | None = None
    errors: list[str] = field(default_factory=list)
    baud_register_bps: int | None = None
    also_answered_bps: list[int] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)


def _mode_label(value: int) -> str:
    try:
        return ct.OperatingMode(value).label
    except ValueError:
        return f"mode {value}"


def _decode_bits(bits: int, names: Mapping[int, str]) -> list[str]:
    return [names.get(b, f"bit{b}") for b in range(8) if bits & (1 << b)]


def _model_name(protocol: int, model_number: int) -> tuple[str, ct.ModelSpec | None]:
    try:
        spec = ct.model_by_number(protocol, model_number)
    except ct.UnknownModelError:
        return f"model {model_number}", None
    return spec.name, spec


def _addr(spec: ct.ModelSpec | None, protocol: int, name: str) -> int:
    """``name``'s address on ``spec``, else the one every model of ``protocol`` shares."""
    if spec is not None:
        try:
            return spec.field(name).address
        except ct.UnknownFieldError:
            pass
    return _SHARED[protocol][name].address


def _retry(read: Callable[..., tuple[Any, int, int]], *args: Any) -> tuple[Any, int, int]:
    """``read(*args)`` of a servo that has just answered PING, up to :data:`READ_ATTEMPTS`."""
    for _ in range(READ_ATTEMPTS - 1):
        data, res, err = read(*args)
        if res == COMM_SUCCESS:
            return data, res, err
    return read(*args)


def _close(a: int, b: int) -> bool:
    return abs(a - b) <= 0.03 * max(a, b)


# --------------------------------------------------------------------------- Protocol 2.0


def _p2_broadcast_window_ms(port: PortHandler, max_id: int) -> float:
    n = max_id + 1
    tx_ms = port.tx_time_per_byte * (10 + _PING_STATUS_LEN * n)
    return tx_ms + 3.0 * n + 2.0 * port.latency_ms + port.margin_ms


def _p2_unicast_cost_ms(port: PortHandler) -> float:
    return port.tx_time_per_byte * (10 + _PING_STATUS_LEN) + 2.0 * port.latency_ms + port.margin_ms


def _p2_broadcast_ping(
    port: PortHandler, ph: Any, wanted: set[int], window_ms: float
) -> dict[int, tuple[int, int, int]]:
    """Broadcast PING; ``{id: (model number, firmware, error byte)}`` of ``wanted`` ids."""
    port.clearPort()
    tx = [0] * 10
    tx[4], tx[5], tx[6], tx[7] = ct.BROADCAST_ID, 3, 0, INST_PING
    result = ph.txPacket(port, tx)
    port.is_using = False
    if result != COMM_SUCCESS:
        log.warning("%s: broadcast ping not sent: %s", port.port_name, ph.getTxRxResult(result))
        return {}
    port.setPacketTimeoutMillis(window_ms)
    buf = bytearray()
    found: dict[int, tuple[int, int, int]] = {}
    while not port.isPacketTimeout():
        buf += bytes(port.readPort(4096))
        found.update(_parse_ping_statuses(ph, buf))
        if wanted and wanted.issubset(found):
            break
    return {i: v for i, v in found.items() if i in wanted}


def _parse_ping_statuses(ph: Any, buf: bytearray) -> dict[int, tuple[int, int, int]]:
    """Every valid PING status packet in ``buf`` (CRC checked; garbage skipped)."""
    found: dict[int, tuple[int, int, int]] = {}
    i = buf.find(_HEADER2)
    while i >= 0 and i + 7 <= len(buf):
        length = buf[i + 5] | (buf[i + 6] << 8)
        end = i + 7 + length
        if end > len(buf):
            break
        pkt = buf[i:end]
        crc = pkt[-2] | (pkt[-1] << 8)
        if length == 7 and pkt[7] == 0x55 and ph.updateCRC(0, list(pkt), len(pkt) - 2) == crc:
            found[pkt[4]] = (pkt[9] | (pkt[10] << 8), pkt[11], pkt[8])
            i = buf.find(_HEADER2, end)
        else:
            i = buf.find(_HEADER2, i + 1)
    return found


def _p2_details(port: PortHandler, ph: Any, sid: int, baud: int, model_number: int) -> ServoInfo:
    name, spec = _model_name(2, model_number)
    info = ServoInfo(protocol=2, id=sid, baud=baud, model_number=model_number, model=name)
    fw_addr = _addr(spec, 2, "firmware_version")
    baud_addr = _addr(spec, 2, "baud_rate")
    mode_addr = _addr(spec, 2, "operating_mode")
    lo = min(fw_addr, baud_addr, mode_addr)
    hi = max(fw_addr, baud_addr, mode_addr)
    data, res, err = _retry(ph.readTxRx, port, sid, lo, hi - lo + 1)
    if res == COMM_SUCCESS:
        info.firmware = data[fw_addr - lo]
        info.baud_register_bps = ct.baud_rate_bps(2, data[baud_addr - lo])
        info.mode = _mode_label(data[mode_addr - lo])
    else:
        log.info("servo id %d (%s): read failed: %s", sid, name, ph.getTxRxResult(res))
    hw_addr = _addr(spec, 2, "hardware_error_status")
    hw, res, err2 = _retry(ph.read1ByteTxRx, port, sid, hw_addr)
    if res == COMM_SUCCESS:
        info.hardware_error = int(hw)
        info.errors = _decode_bits(int(hw), HW_ERROR_BITS)
    elif (err | err2) & ct.ALERT_BIT:
        info.errors = ["alert"]
    return info


def _scan_p2(port: PortHandler, ph: Any, ids: Sequence[int], baud: int) -> list[ServoInfo]:
    window_ms = _p2_broadcast_window_ms(port, max(ids))
    unicast_ms = _p2_unicast_cost_ms(port) * len(ids)
    models: dict[int, int] = {}
    firmware: dict[int, int] = {}
    if window_ms <= unicast_ms:
        for sid, (model_number, fw, _err) in _p2_broadcast_ping(
            port, ph, set(ids), window_ms
        ).items():
            models[sid] = model_number
            firmware[sid] = fw
    else:
        for sid in ids:
            model_number, res, _err = ph.ping(port, sid)
            if res == COMM_SUCCESS:
                models[sid] = int(model_number)
    out = []
    for sid in sorted(models):
        info = _p2_details(port, ph, sid, baud, models[sid])
        if info.firmware is None:
            info.firmware = firmware.get(sid)
        out.append(info)
    return out


# --------------------------------------------------------------------------- Protocol 1.0


def _p1_value(block: Sequence[int], name: str) -> int:
    """The little-endian value of field ``name`` in the block read from address 0."""
    f = _SHARED[1][name]
    return int.from_bytes(bytes(block[f.address : f.address + f.size]), "little")


def _p1_mode(model_name: str, cw: int, ccw: int) -> str:
    if cw == 0 and ccw == 0:
        return "wheel"
    if model_name.startswith("MX") and cw == 4095 and ccw == 4095:
        return "multi-turn"
    return "joint"


def _scan_p1(port: PortHandler, ph: Any, ids: Sequence[int], baud: int) -> list[ServoInfo]:
    out = []
    for sid in ids:
        model_number, res, err = ph.ping(port, sid)
        if res != COMM_SUCCESS:
            continue
        name, _spec = _model_name(1, int(model_number))
        info = ServoInfo(protocol=1, id=sid, baud=baud, model_number=int(model_number), model=name)
        data, res, err2 = _retry(ph.readTxRx, port, sid, 0, _P1_BLOCK_LEN)
        bits = int(err)
        if res == COMM_SUCCESS:
            bits |= int(err2)
            info.firmware = _p1_value(data, "firmware_version")
            info.baud_register_bps = ct.baud_rate_bps(1, _p1_value(data, "baud_rate"))
            cw = _p1_value(data, "cw_angle_limit")
            info.mode = _p1_mode(name, cw, _p1_value(data, "ccw_angle_limit"))
        else:
            log.info("servo id %d (%s): read failed: %s", sid, name, ph.getTxRxResult(res))
        info.hardware_error = bits
        info.errors = _decode_bits(bits, P1_ERROR_BITS)
        out.append(info)
    return out


# --------------------------------------------------------------------------- the scan


def dedupe(found: Iterable[ServoInfo]) -> list[ServoInfo]:
    """Merge one servo found at several baud rates (see the module documentation)."""
    groups: dict[tuple[int, int, int, int | None], list[ServoInfo]] = {}
    for info in found:
        groups.setdefault((info.protocol, info.id, info.model_number, info.firmware), []).append(
            info
        )
    out = []
    for group in groups.values():
        best = group[0]
        for info in group:
            reg = info.baud_register_bps
            if reg is not None and _close(info.baud, reg):
                best = info
                break
        best.also_answered_bps = [i.baud for i in group if i is not best]
        if best.also_answered_bps:
            log.info(
                "servo id %d (%s) answered at %s bps; reported at %d",
                best.id,
                best.model,
                ", ".join(str(i.baud) for i in group),
                best.baud,
            )
        out.append(best)
    return sorted(out, key=lambda i: (i.protocol, i.baud, i.id))


def scan(
    port_name: str,
    *,
    protocols: Sequence[int] = DEFAULT_PROTOCOLS,
    bauds: Sequence[int] = DEFAULT_BAUDS,
    ids: Sequence[int] = tuple(range(MAX_ID + 1)),
    latency_ms: float | None = None,
    port_factory: Callable[..., PortHandler] = PortHandler,
    progress: Callable[[int, int], None] | None = None,
) -> list[ServoInfo]:
    """Scan ``port_name`` (device path or pyserial URL); the servos found, deduplicated.

    ``latency_ms``: USB latency allowance in every packet timeout (default: the FTDI
    latency timer if readable, else 1 ms). Raises
    :class:`~foveate.drivers.dynamixel_port.PortError` if the port cannot be opened at
    the first baud rate; a later rate the port refuses is skipped with a warning.
    ``progress(protocol, baud)`` is called before each protocol / rate is scanned.
    """
    if not ids:
        raise ValueError("no servo ids to scan")
    if latency_ms is None:
        latency_ms = float(max(1, ftdi_latency_ms(port_name) or 1))
    port = port_factory(port_name, latency_ms=latency_ms)
    found: list[ServoInfo] = []
    opened = False
    try:
        for protocol in protocols:
            ph = PacketHandler(float(protocol))
            for baud in bauds:
                try:
                    port.setBaudRate(baud)
                except PortError:
                    if not opened:
                        raise
                    log.warning("%s: cannot set %d bps; skipped", port_name, baud)
                    continue
                opened = True
                if progress is not None:
                    progress(protocol, baud)
                scanner = _scan_p2 if protocol == 2 else _scan_p1
                hits = scanner(port, ph, ids, baud)
                log.info(
                    "%s: protocol %d at %d bps: ids %s",
                    port_name,
                    protocol,
                    baud,
                    [h.id for h in hits],
                )
                found.extend(hits)
    finally:
        if port.is_open:
            port.closePort()
    return dedupe(found)
