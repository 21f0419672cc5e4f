"""Fidelity of the physical plant: BAM's XL330 recordings replayed through ``foveate sim-bus``.

Each log of ``benchmarks/data/bam_xl330/`` (a real XL330-M288 with a 0.49 kg mass on a 0.1 m
arm at 7.4 V, Position P Gain 100/200/400/800, four trajectories) is replayed in real time
against a fresh ``foveate sim-bus --model XL330-M288 --ids 1 --payload 1:MASS:ARM --volts V``
subprocess, through the unmodified ``dynamixel-sdk`` over its pty: the recorded gain is
written, then at each entry's timestamp (absolute deadlines) the torque switch and the goal
position the real servo received, followed by a read of Present Position. The emulated
positions, interpolated at the recorded timestamps, are compared with the measured ones
(mean absolute error per log). The physical parameters were tuned on the kp = 100 and 400
logs only; the kp = 200 and 800 ones are the held-out ("untuned") group.
``ideal_follower_mae_rad_mean`` is the error of a shaft that follows the goal exactly.

Run: ``python benchmarks/bench_plant_fidelity.py [--seconds S] [--logs N] [--kp K ...]``;
the last line of the output is one JSON object.
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import select
import signal
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import dynamixel_sdk as sdk

from foveate.drivers import control_tables as ct
from foveate.sim_backend.bus import Bus
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.payload import Payload
from foveate.sim_backend.plant import Dynamics

DATA = Path(__file__).parent / "data" / "bam_xl330"
MODEL = "XL330-M288"
TUNED_KP = (100, 400)
SID = 1
_TICKS_PER_RAD = 4096 / (2 * math.pi)


class _Port(sdk.PortHandler):  # type: ignore[misc]
    """The stock PortHandler, its packet timeout floored (docs/emulator.md, SDK defect 2).

    ``readPort`` waits on the pty (up to 1 ms) while nothing has arrived instead of polling
    a non-blocking read in a tight loop: the SDK's spinning receive otherwise takes the CPU
    the emulator needs on a loaded machine. The packet handling is the SDK's.
    """

    def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802 - SDK API
        super().setPacketTimeout(packet_length)
        self.packet_timeout = max(self.packet_timeout, 80.0)

    def readPort(self, length: int) -> bytes:  # noqa: N802 - SDK API
        if not self.ser.in_waiting:
            select.select([self.ser.fileno()], [], [], 0.001)
        return bytes(self.ser.read(length))


def load_logs(kps: tuple[int, ...] | None = None) -> list[tuple[str, dict[str, Any]]]:
    """The recordings (file name, log), in file order, optionally only those of gains ``kps``."""
    out = []
    for path in sorted(DATA.glob("*.json")):
        log = json.loads(path.read_text())
        if kps is None or log["kp"] in kps:
            out.append((path.name, log))
    return out


def _ticks(angle_rad: float) -> int:
    return 2048 + round(angle_rad * _TICKS_PER_RAD)


@dataclass
class ReplayStats:
    """How closely one replay kept to the recorded timing."""

    late_s: list[float] = field(default_factory=list)  # goal sent − recorded timestamp
    skipped: int = 0  # entries overtaken while a transaction was late


def replay(
    log: dict[str, Any], seconds: float | None = None, dynamics: str = "physical"
) -> tuple[float, ReplayStats]:
    """Replay one log through a fresh sim-bus: the mean absolute position error [rad]."""
    entries = [e for e in log["entries"] if seconds is None or e["timestamp"] <= seconds]
    payload = f"{SID}:{log['mass']}:{log['length']}"
    args = [sys.executable, "-m", "foveate.daemon.cli.main", "sim-bus", "--model", MODEL]
    args += ["--ids", str(SID), "--payload", payload, "--volts", str(log["vin"])]
    args += ["--dynamics", dynamics]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        if not path:
            raise SystemExit("foveate sim-bus did not start")
        stats = ReplayStats()
        return _drive(path, log, entries, stats), stats
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10)


def _drive(
    path: str, log: dict[str, Any], entries: list[dict[str, Any]], stats: ReplayStats
) -> float:
    spec = ct.get_model(MODEL)
    addr = {n: spec.field(n).address for n in ("torque_enable", "position_p_gain")}
    addr["goal"] = spec.field("goal_position").address
    addr["present"] = spec.field("present_position").address
    port = _Port(path)
    if not port.openPort():
        raise SystemExit(f"cannot open {path}")
    ph = sdk.PacketHandler(2.0)
    try:
        ph.write1ByteTxRx(port, SID, spec.field("return_delay_time").address, 0)
        ph.write2ByteTxRx(port, SID, addr["position_p_gain"], int(log["kp"]))
        # Status Return Level 1: writes are not answered (BAM wrote without waiting too), so
        # a late write status can never be taken for a read's reply (SDK defect 9).
        ph.write1ByteTxOnly(port, SID, spec.field("status_return_level").address, 1)
        torque = False
        times: list[float] = []
        positions: list[float] = []
        stamps = [e["timestamp"] for e in entries]
        done = -1
        t0 = time.monotonic()
        while done < len(entries) - 1:
            # Time-locked: the entry due now is the last one whose timestamp has passed; a
            # replay that fell behind (a slow transaction) skips to it instead of sending
            # the goals late, as the real servo got them at the recorded times.
            now = time.monotonic() - t0
            i = bisect.bisect_right(stamps, now) - 1
            if i <= done:
                time.sleep(stamps[done + 1] - now)
                continue
            stats.skipped += i - done - 1
            done = i
            entry = entries[i]
            stats.late_s.append(now - entry["timestamp"])
            if entry["torque_enable"] != torque:
                torque = bool(entry["torque_enable"])
                ph.write1ByteTxOnly(port, SID, addr["torque_enable"], int(torque))
            if torque:
                ph.write4ByteTxOnly(port, SID, addr["goal"], _ticks(entry["goal_position"]))
            sent = time.monotonic() - t0
            try:
                value, result, _ = ph.read4ByteTxRx(port, SID, addr["present"])
            except IndexError:  # a malformed reply (SDK): skip the sample
                port.clearPort()
                continue
            received = time.monotonic() - t0
            if result == sdk.COMM_SUCCESS:
                signed = value - (1 << 32) if value & 0x80000000 else value
                times.append(0.5 * (sent + received))  # Present Position sampled in between
                positions.append((signed - 2048) / _TICKS_PER_RAD)
    finally:
        port.closePort()
    errors = [abs(_at(times, positions, e["timestamp"]) - e["position"]) for e in entries]
    return statistics.fmean(errors)


def replay_in_process(log: dict[str, Any], seconds: float | None = None) -> float:
    """The same replay on a simulated clock, in-process (no pty, no SDK, no scheduling noise).

    Every entry's torque switch and goal reach the servo exactly at the recorded time and
    Present Position is read right after: the error of the model alone, to compare the pty
    replay with.
    """
    entries = [e for e in log["entries"] if seconds is None or e["timestamp"] <= seconds]
    clock = SimClock()
    bus = Bus(2, clock)
    servo = bus.add(
        MODEL, SID, dynamics=Dynamics.PHYSICAL, payload=Payload.pendulum(log["mass"], log["length"])
    )
    servo.set_environment(input_voltage_v=float(log["vin"]))
    servo.write_field("position_p_gain", int(log["kp"]))
    torque = False
    errors = []
    for entry in entries:
        clock.advance(max(0.0, entry["timestamp"] - clock.now_s()))
        if entry["torque_enable"] != torque:
            torque = bool(entry["torque_enable"])
            servo.write_field("torque_enable", int(torque))
        if torque:
            servo.write_field("goal_position", _ticks(entry["goal_position"]))
        pos = (servo.read_field("present_position") - 2048) / _TICKS_PER_RAD
        errors.append(abs(pos - entry["position"]))
    return statistics.fmean(errors)


def _at(times: list[float], values: list[float], t: float) -> float:
    i = bisect.bisect_left(times, t)
    if i <= 0:
        return values[0]
    if i >= len(times):
        return values[-1]
    t0, t1 = times[i - 1], times[i]
    w = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
    return values[i - 1] + w * (values[i] - values[i - 1])


def ideal_follower_mae_rad(log: dict[str, Any], seconds: float | None = None) -> float:
    """The error of a shaft that is always at the goal (the ideal follower)."""
    entries = [e for e in log["entries"] if seconds is None or e["timestamp"] <= seconds]
    return statistics.fmean(abs(e["goal_position"] - e["position"]) for e in entries)


def _loadavg() -> float | None:
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, help="replay only the first S seconds of each log")
    parser.add_argument("--logs", type=int, help="replay only the first N logs")
    parser.add_argument("--kp", type=int, action="append", help="only the logs of this gain")
    parser.add_argument(
        "--repeats", type=int, default=1, help="replays per log over the pty; the median is kept"
    )
    args = parser.parse_args()
    logs = load_logs(tuple(args.kp) if args.kp else None)[: args.logs]
    rows = []
    for name, log in logs:
        runs = [replay(log, args.seconds) for _ in range(max(1, args.repeats))]
        mae = statistics.median(m for m, _ in runs)
        stats = ReplayStats([x for _, r in runs for x in r.late_s], sum(r.skipped for _, r in runs))
        late_ms = sorted(1e3 * x for x in stats.late_s)
        ideal = ideal_follower_mae_rad(log, args.seconds)
        local = replay_in_process(log, args.seconds)
        tuned = log["kp"] in TUNED_KP
        rows.append(
            {
                "log": name,
                "kp": log["kp"],
                "trajectory": log["trajectory"],
                "tuned": tuned,
                "mae_rad": round(mae, 4),
                "mae_rad_runs": [round(m, 4) for m, _ in runs],
                "in_process_mae_rad": round(local, 4),
                "ideal_mae_rad": round(ideal, 4),
                "late_ms_median": round(statistics.median(late_ms), 2),
                "late_ms_p99": round(late_ms[int(0.99 * (len(late_ms) - 1))], 2),
                "skipped_entries": stats.skipped,
            }
        )
        print(
            f"{name} kp={log['kp']:4d} {log['trajectory']:16s} "
            f"{'tuned  ' if tuned else 'untuned'} mae {mae:.3f} rad "
            f"(in-process {local:.3f}, ideal {ideal:.3f}), "
            f"goal late median {statistics.median(late_ms):.1f} ms, {stats.skipped} skipped",
            flush=True,
        )
    maes = [r["mae_rad"] for r in rows]
    untuned = [r["mae_rad"] for r in rows if not r["tuned"]]
    tuned_maes = [r["mae_rad"] for r in rows if r["tuned"]]
    result = {
        "mae_rad_mean": round(statistics.fmean(maes), 4),
        "mae_rad_max": round(max(maes), 4),
        "mae_rad_mean_untuned": round(statistics.fmean(untuned), 4) if untuned else None,
        "mae_rad_mean_tuned": round(statistics.fmean(tuned_maes), 4) if tuned_maes else None,
        "in_process_mae_rad_mean": round(
            statistics.fmean(r["in_process_mae_rad"] for r in rows), 4
        ),
        "in_process_mae_rad_max": max(r["in_process_mae_rad"] for r in rows),
        "ideal_follower_mae_rad_mean": round(statistics.fmean(r["ideal_mae_rad"] for r in rows), 4),
        "seconds_per_log": args.seconds,
        "repeats": max(1, args.repeats),
        "loadavg_1min": _loadavg(),
        "logs": rows,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
