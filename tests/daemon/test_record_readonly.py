"""A recording directory that cannot be written: a clear error naming the directory, and
the loop goes on tracking.

The tests run as root, for whom ``chmod`` does not refuse writes; a read-only file system
does (EROFS, for root too). So the daemon runs in a private mount namespace
(``unshare --mount``) where its recording directory is a tmpfs mounted read-only — or
remounted read-only in the middle of a recording, through ``nsenter`` into that
namespace. Nothing is mounted in the test's own namespace, so nothing can be left behind.
Where mount namespaces are not allowed the mount tests skip; the in-process test of a
directory whose parent is a regular file (ENOTDIR, whoever runs it) always runs.
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from foveate.daemon.bench.faults import _free_port, _Plant
from foveate.daemon.bench.hotplug import _Observer, _until
from foveate.daemon.bench.processes import stop_process
from foveate.daemon.io.commands import send_request


def _namespaces_work() -> str | None:
    """None when this process may mount a tmpfs in a private mount namespace."""
    try:
        proc = subprocess.run(
            ["unshare", "--mount", "--propagation", "private", "sh", "-c",
             "mount -t tmpfs -o ro,size=64k tmpfs /mnt && ! touch /mnt/x 2>/dev/null"],
            capture_output=True, text=True, timeout=10,
        )  # fmt: skip
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"unshare is not usable: {exc}"
    if proc.returncode != 0:
        return f"no private mount namespace with a read-only tmpfs: {proc.stderr.strip()}"
    return None


needs_mounts = pytest.mark.skipif(
    _namespaces_work() is not None,
    reason="needs `unshare --mount` and tmpfs mounts (root with CAP_SYS_ADMIN)",
)


def _tracking(statuses: list[dict[str, Any]]) -> bool:
    """The loop ticked on through these statuses, following the target, never in FAULT."""
    states = {m["state"] for m in statuses}
    ticks = [m["loop"]["ticks"] for m in statuses]
    return (
        len(statuses) >= 5
        and "PURSUIT" in states
        and states <= {"PURSUIT", "SACCADE"}
        and ticks == sorted(ticks)
        and ticks[-1] > ticks[0]
    )


class _Bench:
    """``foveate sim`` and a daemon against it, the daemon in its own mount namespace
    where ``rec`` is a tmpfs mounted with ``mount_opts``."""

    def __init__(self, tmp: Path, mount_opts: str, record: str) -> None:
        self.tmp = tmp
        self.plant = _Plant(tmp)
        self.port = _free_port()
        self.rec = tmp / "rec"
        self.rec.mkdir()
        self.commands = f"ipc://{tmp}/commands"
        self.log = tmp / "daemon.log"
        cfg = tmp / "hw.toml"
        cfg.write_text(
            f"[rig]\nsimulated = false\n[bus]\nport = '{self.plant.link}'\nlatency_ms = 20.0\n"
            f"[camera]\nsource = 'zmq+{self.plant.frames}'\n"
            f"[status]\nendpoint = 'tcp://127.0.0.1:{self.port}'\n"
            f"[commands]\nendpoint = '{self.commands}'\nreply_timeout_s = 3.0\n"
            "[preview]\nendpoint = 'tcp://127.0.0.1:*'\n"
            f"[record]\ndir = '{self.rec}'\nframes = false\nmin_free_mb = 0\n{record}"
        )
        run = shlex.join([sys.executable, "-m", "foveate.daemon", "run", "--config", str(cfg)])
        mount = f"mount -t tmpfs -o {mount_opts},size=8m tmpfs {shlex.quote(str(self.rec))}"
        script = f"{mount} && exec {run}"
        self.logf = open(self.log, "w")  # noqa: SIM115 - closed in close()
        self.daemon = subprocess.Popen(
            ["unshare", "--mount", "--propagation", "private", "sh", "-c", script],
            stdout=subprocess.DEVNULL, stderr=self.logf,
        )  # fmt: skip
        self.obs = _Observer(self.port)

    def command(self, cmd: str, **args: Any) -> dict[str, Any]:
        payload = json.dumps({"id": 1, "cmd": cmd, **args}).encode()
        reply = send_request(self.commands, payload, expect_id=1, timeout_s=5.0)
        assert reply is not None, f"no reply to {cmd}"
        return reply

    def tracking_since(self, t0: float, timeout_s: float = 30.0) -> bool:
        return _until(lambda: self.obs.first_state("PURSUIT", t0) is not None, timeout_s, 0.05)

    def close(self) -> None:
        self.obs.close()
        stop_process(self.daemon)
        self.logf.close()
        self.plant.close()


@pytest.fixture
def bench_dir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="foveate-rorec-") as d:
        yield Path(d)


@needs_mounts
def test_a_read_only_record_dir_is_named_and_tracking_goes_on(bench_dir: Path) -> None:
    b = _Bench(bench_dir, "ro", "enabled = true\n")  # recording from start-up: refused
    try:
        assert b.tracking_since(0.0, 60.0), b.log.read_text()
        log = b.log.read_text()
        assert "recording not started" in log and str(b.rec) in log, log
        assert "Read-only file system" in log, log
        reply = b.command("record_start", name="later.mcap")
        assert reply["ok"] is False
        assert f"in the directory {b.rec}" in reply["error"], reply
        assert "Read-only file system" in reply["error"], reply
        t = time.monotonic()
        time.sleep(1.0)
        after = b.obs.statuses(t, time.monotonic())
        assert _tracking(after)  # the loop goes on
        assert after[-1]["record"]["active"] is False
        assert b.daemon.poll() is None
    finally:
        b.close()


@needs_mounts
def test_a_record_dir_turning_read_only_stops_the_recording_not_the_loop(
    bench_dir: Path,
) -> None:
    b = _Bench(bench_dir, "rw", "enabled = true\nname = 'run.mcap'\nrotate_s = 1.0\n")
    try:
        assert b.tracking_since(0.0, 60.0), b.log.read_text()
        assert _until(lambda: bool(b.obs.statuses(0.0, time.monotonic())), 10.0)
        assert b.obs.statuses(0.0, time.monotonic())[-1]["record"]["active"] is True
        # The directory goes read-only under the running recording: a read-only file
        # system mounted over it (a remount is refused while the file is open for
        # writing). The open file writes on; the next rotation cannot create its file.
        remount = subprocess.run(
            ["nsenter", "--target", str(b.daemon.pid), "--mount",
             "mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(b.rec)],
            capture_output=True, text=True, timeout=10,
        )  # fmt: skip
        assert remount.returncode == 0, remount.stderr
        t_ro = time.monotonic()

        def stopped() -> list[dict[str, Any]]:
            return [m for t, m in b.obs.events() if t >= t_ro and m["kind"] == "record_stopped"]

        assert _until(lambda: bool(stopped()), 10.0, 0.05)
        reason = stopped()[0]["reason"]
        assert str(b.rec) in reason and "Read-only file system" in reason, reason
        t = time.monotonic()
        time.sleep(1.0)
        after = b.obs.statuses(t, time.monotonic())
        assert _tracking(after)
        assert after[-1]["record"]["active"] is False
        assert b.daemon.poll() is None
    finally:
        b.close()


def test_a_record_dir_under_a_regular_file_is_refused_naming_it(tmp_path: Path) -> None:
    """``record.dir`` below a regular file (ENOTDIR — refused whoever runs it): the start-up
    recording and ``record_start`` fail with the directory named; the loop runs."""
    from foveate.daemon.app.service import CommandError, Daemon

    from .conftest import sim_config

    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file")
    rec_dir = blocker / "rec"
    cfg = sim_config(
        record={"enabled": True, "dir": str(rec_dir), "frames": False, "min_free_mb": 0.0},
        status={"endpoint": "tcp://127.0.0.1:*"},
        commands={"endpoint": "tcp://127.0.0.1:*"},
        preview={"endpoint": "tcp://127.0.0.1:*"},
    )
    daemon = Daemon(cfg)
    daemon.start()
    try:
        assert daemon.recorder is None  # not started, and the daemon is up
        with pytest.raises(CommandError, match=f"recording directory {rec_dir}"):
            daemon.record_start(None)
        with pytest.raises(CommandError, match=f"the directory {rec_dir} does not exist"):
            daemon.record_start("named.mcap")
        ticks = daemon.rig.loop.stats.ticks
        daemon.run(duration_s=0.5)
        assert daemon.rig.loop.stats.ticks > ticks + 50  # the loop goes on
        assert daemon.rig.behaviour.state.value != "FAULT"
    finally:
        daemon.shutdown()
