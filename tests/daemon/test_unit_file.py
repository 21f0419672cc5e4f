"""``config/systemd/foveate.service``: required directives; systemd-analyze when present."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parents[2] / "config" / "systemd" / "foveate.service"
EXEC_START = "/usr/local/bin/foveate run --config /etc/foveate/foveate.toml"


def parse_unit(text: str) -> dict[str, dict[str, list[str]]]:
    """Sections of a unit file, each key with all its assignments in order."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] | None = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        assert current is not None, f"assignment outside a section: {raw!r}"
        key, sep, value = line.partition("=")
        assert sep, f"not an assignment: {raw!r}"
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


@pytest.fixture(scope="module")
def unit() -> dict[str, dict[str, list[str]]]:
    return parse_unit(UNIT.read_text(encoding="utf-8"))


REQUIRED_SERVICE = {
    "Type": "notify",
    "NotifyAccess": "main",
    "ExecStart": EXEC_START,
    "ExecReload": "/bin/kill -HUP $MAINPID",
    "WatchdogSec": "2",
    "Restart": "on-failure",
    "TimeoutStopSec": "5",
    "KillSignal": "SIGTERM",
    "DynamicUser": "yes",
    "SupplementaryGroups": "dialout video",
    "DevicePolicy": "closed",
    "ProtectSystem": "strict",
    "ProtectHome": "yes",
    "PrivateTmp": "yes",
    "NoNewPrivileges": "yes",
    "RestrictAddressFamilies": "AF_UNIX AF_INET AF_INET6",
    "IPAddressDeny": "any",
    "IPAddressAllow": "localhost",
    "CapabilityBoundingSet": "CAP_SYS_NICE",
    "AmbientCapabilities": "CAP_SYS_NICE",
    "LimitRTPRIO": "60",
    "ProtectKernelTunables": "yes",
    "ProtectKernelModules": "yes",
    "ProtectKernelLogs": "yes",
    "ProtectControlGroups": "yes",
    "RestrictNamespaces": "yes",
    "LockPersonality": "yes",
    "MemoryDenyWriteExecute": "yes",
    "SystemCallArchitectures": "native",
    "UMask": "0077",
    "RuntimeDirectory": "foveate",
    "StateDirectory": "foveate",
}


def test_required_directives(unit: dict[str, dict[str, list[str]]]) -> None:
    service = unit["Service"]
    for key, want in REQUIRED_SERVICE.items():
        assert key in service, f"[Service] {key}= missing"
        assert service[key][-1] == want, f"[Service] {key}={service[key][-1]!r}, want {want!r}"
    assert {"char-ttyUSB rw", "char-video4linux rw"} <= set(service["DeviceAllow"])
    assert service["SystemCallFilter"][0] == "@system-service"
    # SCHED_FIFO must stay possible: no RestrictRealtime, sched_setscheduler re-allowed.
    assert service.get("RestrictRealtime", ["no"])[-1] == "no"
    assert any("sched_setscheduler" in v.split() for v in service["SystemCallFilter"][1:])
    assert "StartLimitIntervalSec" in unit["Unit"] and "StartLimitBurst" in unit["Unit"]
    assert unit["Install"]["WantedBy"] == ["multi-user.target"]


def _runnable_copy(tmp_path: Path) -> Path:
    """The unit with ExecStart pointing at this interpreter (verify checks it exists)."""
    text = UNIT.read_text(encoding="utf-8")
    exe = f"{shlex.quote(sys.executable)} -m foveate.daemon"
    text = text.replace("ExecStart=/usr/local/bin/foveate ", f"ExecStart={exe} ", 1)
    assert exe in text
    out = tmp_path / "foveate.service"
    out.write_text(text, encoding="utf-8")
    return out


def _analyze() -> str:
    exe = shutil.which("systemd-analyze")
    if exe is None:
        pytest.skip("systemd-analyze is not installed")
    return exe


def test_systemd_analyze_verify(tmp_path: Path) -> None:
    exe = _analyze()
    unit_file = _runnable_copy(tmp_path)
    proc = subprocess.run(
        [exe, "verify", "--man=no", str(unit_file)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    ours = [line for line in proc.stderr.splitlines() if "foveate.service" in line]
    assert proc.returncode == 0 and not ours, proc.stdout + proc.stderr


def test_systemd_analyze_security_score(tmp_path: Path) -> None:
    exe = _analyze()
    unit_file = _runnable_copy(tmp_path)
    proc = subprocess.run(
        [exe, "security", "--offline=yes", "--no-pager", str(unit_file)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    if "--offline" in proc.stderr and "unrecognized" in proc.stderr:
        pytest.skip("this systemd-analyze has no --offline (systemd < 250)")
    m = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", proc.stdout)
    assert m, proc.stdout + proc.stderr
    assert float(m.group(1)) <= 3.0, proc.stdout


# --- the dashboard's unit ----------------------------------------------------------------

DASHBOARD_UNIT = UNIT.with_name("foveate-dashboard.service")
DASHBOARD_EXEC = "/usr/local/bin/foveate dashboard --config /etc/foveate/foveate.toml"
#: Hardened like the daemon's unit (its sandbox directives), and more: no devices at all,
#: no capabilities, no real-time scheduling.
DASHBOARD_REQUIRED = {
    key: REQUIRED_SERVICE[key]
    for key in (
        "Restart", "TimeoutStopSec", "KillSignal", "DynamicUser", "DevicePolicy",
        "ProtectSystem", "ProtectHome", "PrivateTmp", "NoNewPrivileges",
        "RestrictAddressFamilies", "IPAddressDeny", "IPAddressAllow",
        "ProtectKernelTunables", "ProtectKernelModules", "ProtectKernelLogs",
        "ProtectControlGroups", "RestrictNamespaces", "LockPersonality",
        "MemoryDenyWriteExecute", "SystemCallArchitectures", "UMask",
    )
} | {
    "ExecStart": DASHBOARD_EXEC,
    "PrivateDevices": "yes",
    "CapabilityBoundingSet": "",
    "AmbientCapabilities": "",
    "RestrictRealtime": "yes",
}  # fmt: skip


def test_dashboard_unit_is_hardened_like_the_daemons() -> None:
    unit = parse_unit(DASHBOARD_UNIT.read_text(encoding="utf-8"))
    service = unit["Service"]
    for key, want in DASHBOARD_REQUIRED.items():
        assert key in service, f"[Service] {key}= missing"
        assert service[key][-1] == want, f"[Service] {key}={service[key][-1]!r}, want {want!r}"
    assert service["SystemCallFilter"][0] == "@system-service"
    assert "DeviceAllow" not in service
    assert unit["Install"]["WantedBy"] == ["multi-user.target"]


def _dashboard_copy(tmp_path: Path) -> Path:
    text = DASHBOARD_UNIT.read_text(encoding="utf-8")
    exe = f"{shlex.quote(sys.executable)} -m foveate.daemon"
    text = text.replace("\nExecStart=/usr/local/bin/foveate ", f"\nExecStart={exe} ", 1)
    assert exe in text
    out = tmp_path / "foveate-dashboard.service"
    out.write_text(text, encoding="utf-8")
    return out


def test_dashboard_unit_systemd_analyze(tmp_path: Path) -> None:
    exe = _analyze()
    unit_file = _dashboard_copy(tmp_path)
    proc = subprocess.run(
        [exe, "verify", "--man=no", str(unit_file)], capture_output=True, text=True, timeout=60
    )
    ours = [line for line in proc.stderr.splitlines() if "foveate-dashboard.service" in line]
    assert proc.returncode == 0 and not ours, proc.stdout + proc.stderr
    proc = subprocess.run(
        [exe, "security", "--offline=yes", "--no-pager", str(unit_file)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    if "--offline" in proc.stderr and "unrecognized" in proc.stderr:
        pytest.skip("this systemd-analyze has no --offline (systemd < 250)")
    m = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", proc.stdout)
    assert m, proc.stdout + proc.stderr
    assert float(m.group(1)) <= 3.0, proc.stdout
