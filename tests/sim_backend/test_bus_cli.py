"""``foveate sim-bus``: argument and config validation, and a real run in a subprocess."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import dynamixel_sdk as sdk
import pytest

from foveate.daemon.cli.main import main as foveate_main
from foveate.sim_backend.bus_cli import EX_CONFIG, load_config
from foveate.sim_backend.control_server import control_request

#: The SDK's packet timeout here, ms: the emulator is a process of its own, which a loaded
#: host can keep off the CPU for longer than the SDK's ~34 ms; only the dropped reply
#: below waits for all of it.
PACKET_TIMEOUT_MS = 500.0


class SlackPortHandler(sdk.PortHandler):
    """The SDK's PortHandler with a packet timeout of at least PACKET_TIMEOUT_MS."""

    packet_timeout: float

    def setPacketTimeout(self, packet_length: int) -> None:
        super().setPacketTimeout(packet_length)
        self.packet_timeout = max(self.packet_timeout, PACKET_TIMEOUT_MS)


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        code = foveate_main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["--model", "XM999", "--ids", "1"], ["XM999", "XM430-W350", "AX-12A"]),
        (["--model", "XM430-W350", "--ids", "1,300"], ["300", "0..252"]),
        (["--model", "XM430-W350", "--ids", "a,b"], ["a,b", "0..252"]),
        (["--protocol", "1", "--model", "XM430-W350", "--ids", "1"], ["XM430-W350", "AX-12A"]),
        (
            ["--model", "XM430-W350", "--ids", "1", "--model", "AX-12A", "--ids", "2"],
            ["protocol", "AX-12A", "XM430-W350"],
        ),
        (["--model", "XM430-W350"], ["--ids"]),
        (["--model", "XM430-W350", "--ids", "1,1"], ["id 1 given twice"]),
        (["--model", "XM430-W350", "--ids", "1", "--baud", "12345"], ["12345", "1000000"]),
        ([], ["no servos"]),
    ],
)
def test_bad_arguments_exit_2_with_a_clear_message(
    argv: list[str], needles: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = run_cli(["sim-bus", *argv], capsys)
    assert code == 2
    for needle in needles:
        assert needle in err


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("protocol = 2\nspeed = 3\n[[servos]]\nmodel='XM430-W350'\nids=[1]\n", "speed"),
        ("[[servos]]\nmodel='XM430-W350'\nids=['x']\n", "servos[0].ids"),
        ("[[servos]]\nmodel='NOPE'\nids=[1]\n", "NOPE"),
        ("protocol = 2\n[[servos]]\nmodel='AX-12A'\nids=[1]\n", "AX-12A"),
        ("this is = = not toml", "not valid TOML"),
        ("wire_model = 'yes'\n[[servos]]\nmodel='AX-12A'\nids=[1]\n", "wire_model"),
    ],
)
def test_bad_config_exits_78(
    tmp_path: Path, text: str, needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "bus.toml"
    cfg.write_text(text)
    code, err = run_cli(["sim-bus", "--config", str(cfg)], capsys)
    assert code == EX_CONFIG
    assert needle in err


def test_missing_config_exits_78(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err = run_cli(["sim-bus", "--config", str(tmp_path / "none.toml")], capsys)
    assert code == EX_CONFIG and "none.toml" in err


def test_load_config(tmp_path: Path) -> None:
    cfg = tmp_path / "bus.toml"
    cfg.write_text(
        'baud = 4000000\nwire_model = true\nusb_latency_ms = 1\nlink = "/tmp/x"\n'
        '[[servos]]\nmodel = "XM430-W350"\nids = [1, 2]\n'
        '[[servos]]\nmodel = "XL330-M288"\nids = 3\n'
    )
    loaded = load_config(cfg)
    assert loaded.baud == 4_000_000 and loaded.wire_model and loaded.usb_latency_ms == 1.0
    assert [(g.model, g.ids) for g in loaded.servos] == [
        ("XM430-W350", (1, 2)),
        ("XL330-M288", (3,)),
    ]
    assert loaded.validate() == 2


def _start(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "foveate.daemon.cli.main", "sim-bus", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sim_bus_runs_and_stops_cleanly(tmp_path: Path, sig: signal.Signals) -> None:
    link = tmp_path / "dxl"
    ctl = tmp_path / "ctl.sock"
    cfg = tmp_path / "bus.toml"
    cfg.write_text('[[servos]]\nmodel = "XL330-M288"\nids = [3]\n')
    proc = _start(
        [
            "--model",
            "XM430-W350",
            "--ids",
            "1,2",
            "--config",
            str(cfg),
            "--link",
            str(link),
            "--control",
            str(ctl),
        ]
    )
    try:
        assert proc.stdout is not None
        device = proc.stdout.readline().strip()
        assert device.startswith("/dev/")
        assert os.path.realpath(link) == os.path.realpath(device)
        for _ in range(100):
            if ctl.exists():
                break
            time.sleep(0.02)
        port = SlackPortHandler(str(link))
        assert port.openPort()
        ph = sdk.PacketHandler(2.0)
        try:
            assert ph.ping(port, 1)[:2] == (1020, sdk.COMM_SUCCESS)
            assert ph.ping(port, 3)[:2] == (1200, sdk.COMM_SUCCESS)
            servos = control_request(ctl, {"cmd": "list"})["servos"]
            assert [s["id"] for s in servos] == [1, 2, 3]
            control_request(ctl, {"cmd": "wire", "fault": {"kind": "drop", "id": 2, "count": 1}})
            assert ph.ping(port, 2)[1] == sdk.COMM_RX_TIMEOUT
            assert ph.ping(port, 2)[1] == sdk.COMM_SUCCESS
            control_request(ctl, {"cmd": "inject", "id": 1, "fault": "overheating"})
            assert ph.ping(port, 1)[2] & sdk.ERRBIT_ALERT
        finally:
            port.closePort()
        proc.send_signal(sig)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not link.exists() and not link.is_symlink()
    assert not ctl.exists()
