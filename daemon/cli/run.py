"""``foveate run`` and ``foveate check-config``.

``foveate run`` with no arguments runs the daemon on the simulated rig (the embedded
default config): the emulated bus on a pty driven through the real driver, the simulated
camera, the status stream; a one-line live status in the terminal; Ctrl-C (SIGINT) or
SIGTERM stop the servos and exit 0. A bad config exits with status 78 before anything is
started or sent to a bus.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from typing import Any

from foveate.daemon.config.schema import (
    EX_CONFIG,
    Config,
    ConfigError,
    StopAction,
    load,
    load_default,
)

log = logging.getLogger(__name__)


def add_parser(sub: Any) -> None:
    p = sub.add_parser("run", help="run the tracking daemon (default: the simulated rig)")
    p.add_argument("--config", metavar="FILE", help="TOML config (default: the simulated rig)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument(
        "--record",
        metavar="PATH.mcap",
        help="record the run as MCAP to this file (see `foveate replay`, `foveate report`)",
    )
    p.add_argument(
        "--dashboard",
        nargs="?",
        const="127.0.0.1:7720",
        metavar="HOST:PORT",
        help="also start the web dashboard (its own process; default 127.0.0.1:7720)",
    )
    p.set_defaults(func=cmd_run)
    c = sub.add_parser("check-config", help="validate a config file without starting anything")
    c.add_argument("file", metavar="FILE")
    c.set_defaults(func=cmd_check_config)


def load_config(path: str | None) -> Config:
    return load(path) if path else load_default()


def cmd_check_config(args: argparse.Namespace) -> int:
    try:
        cfg = load(args.file)
        _check_runtime(cfg)
    except ConfigError as exc:
        print(f"foveate: {args.file}: {exc}", file=sys.stderr)
        return EX_CONFIG
    print(
        f"{args.file}: OK ({cfg.rig.kind}, {'simulated' if cfg.rig.simulated else 'hardware'},"
        f" controller {cfg.tracking.controller})"
    )
    return 0


def _check_runtime(cfg: Config) -> None:
    """Checks that need more than the schema (endpoints, trajectory names)."""
    from foveate.daemon.io.security import check_security

    check_security(cfg)  # both endpoints, and the CURVE keys when configured
    if cfg.rig.simulated:
        from foveate.sim_backend.world import make_trajectory

        try:
            make_trajectory(cfg.sim.trajectory, **cfg.sim.trajectory_params)
        except (TypeError, ValueError) as exc:
            raise ConfigError("sim.trajectory", str(exc)) from exc


def cmd_run(args: argparse.Namespace) -> int:
    try:
        cfg = load_config(args.config)
        _check_runtime(cfg)
    except ConfigError as exc:
        print(f"foveate: config error: {exc}", file=sys.stderr)
        return EX_CONFIG
    return run(
        cfg,
        duration_s=args.duration,
        live=not args.quiet and sys.stdout.isatty(),
        config_path=args.config,
        record_path=args.record,
        dashboard=args.dashboard,
    )


def start_dashboard(bind: str, status: str, commands: str, preview: str) -> Any:
    """``foveate dashboard`` as a child process for these endpoints; prints its URL."""
    import subprocess

    argv = [sys.executable, "-m", "foveate.daemon", "dashboard", "--bind", bind,
            "--status", status, "--commands", commands, "--preview", preview]  # fmt: skip
    proc = subprocess.Popen(argv)
    print(f"dashboard: http://{bind}/ (process {proc.pid})", flush=True)
    return proc


def run(
    cfg: Config,
    *,
    duration_s: float | None = None,
    live: bool = False,
    config_path: str | None = None,
    record_path: str | None = None,
    dashboard: str | None = None,
) -> int:
    """Start the daemon, run the loop until a signal (or ``duration_s``), stop the head.

    ``record_path``: record the run there (a bad path is reported; tracking goes on)."""
    from foveate.daemon.app.service import CommandError, Daemon
    from foveate.daemon.io.commands import CommandServer
    from foveate.daemon.io.reporter import one_line
    from foveate.daemon.io.systemd import LoopWatchdog, Notifier, watchdog_interval_s

    notifier = Notifier.from_env(enabled=cfg.service.notify)
    if record_path is not None:
        from foveate.daemon.io.recorder import RecordPathError, check_new_file

        try:
            check_new_file(record_path)
        except RecordPathError as exc:
            print(f"foveate: --record: {exc}", file=sys.stderr)
            return 73  # EX_CANTCREAT: nothing was started
    daemon = Daemon(cfg, config_path=config_path, record_path=record_path)

    reload_requested = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        log.info("signal %d: stopping", signum)
        notifier.stopping()
        daemon.stop_event.set()

    def on_hup(_signum: int, _frame: Any) -> None:
        reload_requested.set()  # handled between ticks, never inside one

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    old[signal.SIGHUP] = signal.signal(signal.SIGHUP, on_hup)
    try:
        server = None
        try:
            daemon.start()
            server = CommandServer.from_config(
                daemon, cfg, curve=daemon.curve, context=daemon.context
            )
            server.tap = daemon.record_command
            server.start()
        except ConfigError as exc:
            daemon.shutdown()
            print(f"foveate: config error: {exc}", file=sys.stderr)
            return EX_CONFIG
        dash_proc = None
        if dashboard is not None:
            dash_proc = start_dashboard(
                dashboard, daemon.publisher.endpoint, server.endpoint, daemon.preview.endpoint
            )
        last_line = [0.0]

        def status_line() -> str | None:
            last = daemon.reporter.last
            return None if last is None else one_line(last)

        watchdog = LoopWatchdog(notifier, watchdog_interval_s(), status_fn=status_line)

        def on_slack(_slack: float) -> None:
            watchdog.feed(daemon.rig.loop.stats.ticks)
            if reload_requested.is_set():
                reload_requested.clear()
                notifier.reloading()
                try:
                    log.info("SIGHUP: %s", daemon.reload())
                except CommandError as exc:
                    log.error("SIGHUP: %s", exc)
                notifier.ready()
            rep = daemon.reporter
            if live and rep.last is not None:
                t = daemon.rig.clock.now_s()
                if t - last_line[0] >= 0.2:
                    last_line[0] = t
                    sys.stdout.write("\r" + one_line(rep.last)[:200] + "\033[K")
                    sys.stdout.flush()

        log.info("tracking on %s; status on %s", cfg.rig.kind, daemon.publisher.endpoint)
        notifier.ready(f"tracking on {cfg.rig.kind}; status on {daemon.publisher.endpoint}")
        watchdog.start()
        try:
            daemon.run(duration_s=duration_s, on_slack=on_slack)
        finally:
            watchdog.stop()
            notifier.stopping()
            if live:
                sys.stdout.write("\n")
            torque_off = cfg.service.on_stop is StopAction.TORQUE_OFF
            try:
                daemon.stop_head(torque_off)  # the head first
            finally:
                server.close()  # before the shared ZMQ context goes
                daemon.shutdown(torque_off)
            notifier.close()
            if dash_proc is not None:
                dash_proc.terminate()
                try:
                    dash_proc.wait(timeout=5)
                except Exception:  # noqa: BLE001 - it must not outlive the daemon
                    dash_proc.kill()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0
