"""``foveate scan`` against emulated buses on a pseudo-terminal."""

from __future__ import annotations

import json
import random
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from dynamixel_sdk import PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from foveate.daemon.cli import main as cli
from foveate.daemon.cli import scan as scan_cli
from foveate.drivers import control_tables as ct
from foveate.drivers import dynamixel_scan
from foveate.drivers.control_tables import HardwareFault
from foveate.sim_backend import protocol2 as p2
from foveate.sim_backend.bus import Bus
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.transport import PtyBus

P2_SERVOS = {1: "XM430-W350", 2: "XL430-W250", 7: "MX-28(2.0)"}


@pytest.fixture
def with_scan(monkeypatch: pytest.MonkeyPatch) -> None:
    """``scan`` is registered in the ``foveate`` command line."""
    assert ("scan", "foveate.daemon.cli.scan") in cli.SUBCOMMANDS


@pytest.fixture
def p2_bus() -> Iterator[tuple[Bus, PtyBus]]:
    """Mixed Protocol 2.0 models configured for 1 Mbps; id 7 in velocity mode, id 2 hot."""
    bus = Bus(2, SimClock())
    for sid, model in P2_SERVOS.items():
        bus.add(model, sid).write_field("baud_rate", 3)  # 3: 1 Mbps
    bus.servo(7).write_field("operating_mode", 1)
    bus.servo(2).inject_hardware_fault(HardwareFault.OVERHEATING)
    with PtyBus(bus) as pty:
        yield bus, pty


@pytest.fixture
def p1_bus() -> Iterator[tuple[Bus, PtyBus]]:
    """An AX-12A (id 3) configured for 57600 bps (register 34: 57143 bps)."""
    bus = Bus(1, SimClock())
    bus.add("AX-12A", 3).write_field("baud_rate", 34)
    with PtyBus(bus) as pty:
        yield bus, pty


#: Generous USB latency allowance: the emulator's thread may be slow on a loaded machine.
LATENCY_MS = 25.0


def run_scan(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(["scan", *argv, "--latency-ms", str(LATENCY_MS)])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_mixed_protocol2_bus_is_listed_with_models_modes_and_faults(
    with_scan: None, p2_bus: tuple[Bus, PtyBus], capsys: pytest.CaptureFixture[str]
) -> None:
    bus, pty = p2_bus
    code, out, _ = run_scan(
        capsys, pty.path, "--protocol", "2", "--baud", "1000000", "--ids", "0-10", "--json"
    )
    assert code == 0
    doc = json.loads(out)
    assert (doc["port"], doc["protocols"], doc["bauds"]) == (pty.path, [2], [1_000_000])
    servos = {s["id"]: s for s in doc["servos"]}
    assert set(servos) == set(P2_SERVOS)
    for sid, model in P2_SERVOS.items():
        s = servos[sid]
        spec = bus.servo(sid).model
        assert (s["model"], s["model_number"], s["firmware"]) == (
            model,
            spec.model_number,
            spec.firmware_version,
        )
        assert (s["protocol"], s["baud"], s["baud_register_bps"]) == (2, 1_000_000, 1_000_000)
    assert servos[1]["mode"] == "position"
    assert servos[7]["mode"] == "velocity"
    assert servos[2]["hardware_error"] == HardwareFault.OVERHEATING.value
    assert servos[2]["errors"] == ["overheating"]
    assert servos[1]["errors"] == [] and servos[7]["errors"] == []


def test_a_bus_answering_at_every_rate_is_reported_once_at_its_register_rate(
    with_scan: None, p2_bus: tuple[Bus, PtyBus], capsys: pytest.CaptureFixture[str]
) -> None:
    _, pty = p2_bus
    # both protocols: the Protocol 1.0 pings must find nothing on a 2.0 bus
    code, out, _ = run_scan(capsys, pty.path, "--baud", "57600,1000000", "--ids", "0-8", "--json")
    assert code == 0
    servos = json.loads(out)["servos"]
    assert sorted(s["id"] for s in servos) == sorted(P2_SERVOS)  # no duplicates
    for s in servos:
        assert s["protocol"] == 2
        assert s["baud"] == 1_000_000
        assert s["also_answered_bps"] == [57600]


def test_protocol1_ax12a_wheel_mode_and_decoded_error_bits(
    with_scan: None, p1_bus: tuple[Bus, PtyBus], capsys: pytest.CaptureFixture[str]
) -> None:
    bus, pty = p1_bus
    servo = bus.servo(3)
    servo.write_field("cw_angle_limit", 0)
    servo.write_field("ccw_angle_limit", 0)
    servo.inject_hardware_fault(HardwareFault.OVERLOAD)
    code, out, _ = run_scan(capsys, pty.path, "--baud", "1000000,57600", "--ids", "0-5")
    assert code == 0
    lines = out.strip().splitlines()
    assert lines[0].split()[:4] == ["PROTOCOL", "BAUD", "ID", "MODEL"]
    assert len(lines) == 2  # header + one servo, found at two rates, reported once
    cells = lines[1].split()
    assert cells[:6] == ["1.0", "57600", "3", "AX-12A", "12", str(servo.model.firmware_version)]
    assert cells[6] == "wheel"
    assert cells[7] == "overload"


def test_protocol1_joint_mode_without_errors(
    with_scan: None, p1_bus: tuple[Bus, PtyBus], capsys: pytest.CaptureFixture[str]
) -> None:
    _, pty = p1_bus
    code, out, _ = run_scan(
        capsys, pty.path, "--protocol", "1", "--baud", "57600", "--ids", "3", "--json"
    )
    assert code == 0
    (servo,) = json.loads(out)["servos"]
    assert (servo["id"], servo["mode"], servo["errors"], servo["hardware_error"]) == (
        3,
        "joint",
        [],
        0,
    )
    assert servo["baud_register_bps"] == 57143


def test_no_servo_in_the_id_range_exits_1(
    with_scan: None, p2_bus: tuple[Bus, PtyBus], capsys: pytest.CaptureFixture[str]
) -> None:
    _, pty = p2_bus
    code, out, err = run_scan(
        capsys, pty.path, "--protocol", "2", "--baud", "1000000", "--ids", "8-12"
    )
    assert code == scan_cli.EX_NOT_FOUND
    assert out == ""
    assert "no servos found" in err and pty.path in err


def test_high_sparse_ids_use_individual_pings(p2_bus: tuple[Bus, PtyBus]) -> None:
    bus, pty = p2_bus
    bus.add("XM430-W350", 240)
    found = dynamixel_scan.scan(
        pty.path, protocols=(2,), bauds=(1_000_000,), ids=[7, 239, 240], latency_ms=LATENCY_MS
    )
    assert [(s.id, s.model) for s in found] == [(7, "MX-28(2.0)"), (240, "XM430-W350")]


def test_port_that_cannot_be_opened_exits_69(
    with_scan: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = str(tmp_path / "ttyUSB-missing")
    code, out, err = run_scan(capsys, missing, "--baud", "57600")
    assert code == scan_cli.EX_UNAVAILABLE
    assert out == ""
    assert missing in err


def test_bad_ids_are_rejected_by_the_parser(
    with_scan: None, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["scan", "/dev/null", "--ids", "5-300"])
    assert exc.value.code == 2
    assert "5-300" in capsys.readouterr().err


def _as_ranges(ids: list[int]) -> str:
    parts, start = [], None
    for i, v in enumerate(ids):
        if start is None:
            start = v
        if i + 1 == len(ids) or ids[i + 1] != v + 1:
            parts.append(str(v) if start == v else f"{start}-{v}")
            start = None
    return ",".join(parts)


@settings(max_examples=200, deadline=None)
@given(st.sets(st.integers(0, dynamixel_scan.MAX_ID), min_size=1))
def test_parse_ids_round_trips_ranges(ids: set[int]) -> None:
    assert scan_cli.parse_ids(_as_ranges(sorted(ids))) == sorted(ids)


@pytest.mark.parametrize("text", ["", "x", "3-1", "253", "-1", "1-2-3"])
def test_parse_ids_rejects(text: str) -> None:
    with pytest.raises(ValueError):
        scan_cli.parse_ids(text)


def test_parse_bauds_keeps_order_and_drops_duplicates() -> None:
    assert scan_cli.parse_bauds("1000000, 57600,1000000") == [1_000_000, 57600]
    for bad in ("", "fast", "0"):
        with pytest.raises(ValueError):
            scan_cli.parse_bauds(bad)


def test_register_baud_rates() -> None:
    assert ct.baud_rate_bps(2, 3) == 1_000_000
    assert ct.baud_rate_bps(2, 99) is None
    assert ct.baud_rate_bps(1, 1) == 1_000_000
    assert ct.baud_rate_bps(1, 207) == 9615
    assert ct.baud_rate_bps(1, 252) == 3_000_000


def test_ping_status_parser_skips_garbage_and_bad_crc() -> None:
    ph: Any = PacketHandler(2.0)
    rng = random.Random(7)
    good_a = p2.encode_status(4, 0, bytes([0xFC, 0x03, 48]))
    good_b = p2.encode_status(9, 0x80, bytes([0x1E, 0x00, 45]))
    bad = bytearray(p2.encode_status(5, 0, bytes([0xFC, 0x03, 48])))
    bad[-1] ^= 0xFF
    noise = bytes(rng.randrange(256) for _ in range(13))
    buf = bytearray(noise + good_a + bytes(bad) + noise + good_b + good_a[:6])
    found = dynamixel_scan._parse_ping_statuses(ph, buf)
    assert found == {4: (1020, 48, 0), 9: (30, 45, 0x80)}


def test_progress_is_reported_per_protocol_and_rate(p1_bus: tuple[Bus, PtyBus]) -> None:
    _, pty = p1_bus
    calls: list[tuple[int, int]] = []
    found = dynamixel_scan.scan(
        pty.path,
        bauds=(57600, 1_000_000),
        ids=[2, 3],
        latency_ms=LATENCY_MS,
        progress=lambda protocol, baud: calls.append((protocol, baud)),
    )
    assert calls == [(2, 57600), (2, 1_000_000), (1, 57600), (1, 1_000_000)]
    assert [(s.protocol, s.id, s.baud) for s in found] == [(1, 3, 57600)]


def test_table_names_unknown_models_by_number() -> None:
    name, spec = dynamixel_scan._model_name(2, 4242)
    assert (name, spec) == ("model 4242", None)
    rows = [
        dynamixel_scan.ServoInfo(protocol=2, id=5, baud=57600, model_number=4242, model=name),
        dynamixel_scan.ServoInfo(
            protocol=2, id=6, baud=57600, model_number=1020, model="XM430-W350", hardware_error=0
        ),
        dynamixel_scan.ServoInfo(
            protocol=1,
            id=12,
            baud=1_000_000,
            model_number=12,
            model="AX-12A",
            firmware=24,
            mode="joint",
            hardware_error=0x24,
            errors=["overheating", "overload"],
        ),
    ]
    lines = scan_cli.format_table(rows).splitlines()
    assert len(lines) == 4
    assert lines[1].split() == ["2.0", "57600", "5", "model", "4242", "4242", "?", "?", "?"]
    assert lines[2].split()[-1] == "-"  # read and clear
    assert lines[3].endswith("joint  overheating, overload")
    # aligned columns: every row starts its MODEL cell where the header does
    col = lines[0].index("MODEL")
    assert lines[1][col:].startswith("model 4242") and lines[3][col:].startswith("AX-12A")
