"""Benchmark of the mock plant: a 2-servo control cycle through dynamixel-sdk over the pty.

One cycle = Fast Sync Read of Present Velocity + Present Position (the 8 bytes at
128..135) of servos 1 and 2, then a Sync Write of both Goal Positions — what the tracking
daemon does every control period. Measured:

1. wire model off: median and p99 round trip of the cycle, and the emulator's CPU time
   per cycle (the ``foveate sim-bus`` process's threads' time on the CPU, in ns, from
   ``/proc/PID/task/*/schedstat``; utime + stime in clock ticks where that is missing; or
   ``time.thread_time`` of the transport thread with ``--in-thread``). The client's
   CPU is not counted. With the physical plant the figure includes the integration of
   the plant time that passes during a cycle, so it grows with the cycle period (a
   loaded machine stretches the cycles);
2. wire model on at 1 Mbps and 4 Mbps (Return Delay Time 0, no USB latency): the median
   cycle, beside the wire-time limit computed by
   :func:`foveate.sim_backend.bus.transaction_time_s`.

The SDK's stock ``PortHandler`` is used as is (it busy-waits on a non-blocking port while
it waits for a reply). Run: ``python benchmarks/bench_plant.py [--cycles N]``. The last
line of the output is one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import dynamixel_sdk as sdk

from foveate.drivers import control_tables as ct
from foveate.drivers.control_tables import BROADCAST_ID
from foveate.drivers.interfaces import MonotonicClock
from foveate.sim_backend import protocol2 as p2
from foveate.sim_backend.bus import Bus, WireTiming, transaction_time_s
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.instructions import Opcode
from foveate.sim_backend.plant import Dynamics
from foveate.sim_backend.transport import PtyBus

MODEL = "XM430-W350"
IDS = (1, 2)
READ_ADDR = 128  # present_velocity (4) + present_position (4)
READ_LEN = 8


class _Emulator:
    """The emulated bus, in a ``foveate sim-bus`` subprocess (default) or a thread."""

    def __init__(
        self, baud: int, wire: bool, *, in_thread: bool, dynamics: Dynamics = Dynamics.PHYSICAL
    ) -> None:
        self._pty: PtyBus | None = None
        self._proc: subprocess.Popen[str] | None = None
        if in_thread:
            bus = Bus(2, MonotonicClock(), timing=WireTiming(wire, baud, 0.0))
            for sid in IDS:
                bus.add(MODEL, sid, dynamics=dynamics)
            self._pty = PtyBus(bus)
            self.path = self._pty.path
        else:
            args = [sys.executable, "-m", "foveate.daemon.cli.main", "sim-bus", "--model", MODEL]
            args += ["--ids", ",".join(map(str, IDS)), "--baud", str(baud)]
            args += ["--dynamics", dynamics.value]
            if wire:
                args.append("--wire-model")
            self._proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
            assert self._proc.stdout is not None
            self.path = self._proc.stdout.readline().strip()
            if not self.path:
                raise SystemExit("foveate sim-bus did not start")

    def cpu_s(self) -> float:
        """CPU time used so far by the emulator (thread, or whole process)."""
        if self._pty is not None:
            return self._pty.cpu_time_s
        assert self._proc is not None
        proc = Path(f"/proc/{self._proc.pid}")
        try:  # nanoseconds on the CPU of each live thread (the emulator's never exit)
            return (
                sum(
                    int((task / "schedstat").read_text().split()[0])
                    for task in (proc / "task").iterdir()
                )
                * 1e-9
            )
        except (OSError, ValueError, IndexError):
            # utime + stime, in clock ticks (10 ms: 5-10 µs per cycle at these cycle counts)
            fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def close(self) -> None:
        if self._pty is not None:
            self._pty.close()
        if self._proc is not None:
            self._proc.send_signal(signal.SIGTERM)
            self._proc.wait(timeout=10)


def _open(emu: _Emulator, baud: int) -> tuple[Any, Any]:
    port = sdk.PortHandler(emu.path)
    port.baudrate = baud
    if not port.openPort():
        raise SystemExit(f"cannot open {emu.path}")
    ph = sdk.PacketHandler(2.0)
    spec = ct.get_model(MODEL)
    for sid in IDS:
        for name, value in (("return_delay_time", 0), ("torque_enable", 1)):
            for _attempt in range(3):  # the stock 34 ms timeout is short on a loaded machine
                result, error = ph.write1ByteTxRx(port, sid, spec.field(name).address, value)
                if result == sdk.COMM_SUCCESS and not error:
                    break
            else:
                raise SystemExit(f"servo {sid}: cannot set {name}: {result} {error}")
    return port, ph


def _cycles(port: Any, ph: Any, n: int) -> list[float]:
    goal = ct.get_model(MODEL).field("goal_position")
    reader = sdk.GroupSyncRead(port, ph, READ_ADDR, READ_LEN)
    writer = sdk.GroupSyncWrite(port, ph, goal.address, goal.size)
    for sid in IDS:
        reader.addParam(sid)
        writer.addParam(sid, list((2048).to_bytes(4, "little")))
    times_s: list[float] = []
    failures = 0
    for i in range(n):
        position = 2048 + (i % 200) - 100
        for sid in IDS:
            writer.changeParam(sid, list(position.to_bytes(4, "little")))
        t0 = time.perf_counter()
        result = reader.fastSyncRead()
        writer.txPacket()
        times_s.append(time.perf_counter() - t0)
        if result != sdk.COMM_SUCCESS:
            failures += 1
    if failures:
        print(f"warning: {failures} of {n} fast sync reads failed", file=sys.stderr)
    return times_s


def _limit_s(baud: int) -> float:
    read_params = p2.make_sync_read_params(READ_ADDR, READ_LEN, IDS)
    read_req = p2.encode_instruction(BROADCAST_ID, Opcode.FAST_SYNC_READ, read_params)
    reply = p2.encode_fast_read_status([(0, sid, bytes(READ_LEN)) for sid in IDS])
    write_params = p2.make_sync_write_params(116, 4, [(sid, bytes(4)) for sid in IDS])
    write_req = p2.encode_instruction(BROADCAST_ID, Opcode.SYNC_WRITE, write_params)
    return transaction_time_s(len(read_req), [len(reply)], baud) + transaction_time_s(
        len(write_req), [], baud
    )


def _run(
    baud: int,
    wire: bool,
    n: int,
    in_thread: bool,
    dynamics: Dynamics = Dynamics.PHYSICAL,
) -> tuple[list[float], float]:
    emu = _Emulator(baud, wire, in_thread=in_thread, dynamics=dynamics)
    try:
        port, ph = _open(emu, baud)
        _cycles(port, ph, min(200, n // 5 + 1))  # warm up
        cpu0 = emu.cpu_s()
        times_s = _cycles(port, ph, n)
        time.sleep(0.05)
        cpu_s = emu.cpu_s() - cpu0
        port.closePort()
    finally:
        emu.close()
    return times_s, cpu_s / n


def _idle_cpu_fraction(seconds: float, in_thread: bool) -> float:
    """CPU of a physical 2-servo emulator with the torque on and no requests, per wall second."""
    emu = _Emulator(1_000_000, False, in_thread=in_thread, dynamics=Dynamics.PHYSICAL)
    try:
        port, ph = _open(emu, 1_000_000)
        goal = ct.get_model(MODEL).field("goal_position").address
        for sid in IDS:  # a goal away from the shaft: the plant has something to integrate
            ph.write4ByteTxRx(port, sid, goal, 2048 + 600)
        cpu0, t0 = emu.cpu_s(), time.monotonic()
        time.sleep(seconds)
        fraction = (emu.cpu_s() - cpu0) / (time.monotonic() - t0)
        port.closePort()
    finally:
        emu.close()
    return fraction


def _plant_time_cost(plant_s: float, request_hz: float, dynamics: Dynamics) -> float:
    """CPU seconds per second of plant time of 2 servos following a 1 Hz sine (simulated clock).

    The goal is written and Present Position read at ``request_hz``: with a cost
    proportional to plant time, the figure does not depend on the request rate.
    """
    clock = SimClock()
    bus = Bus(2, clock)
    servos = [bus.add(MODEL, sid, dynamics=dynamics) for sid in IDS]
    for s in servos:
        s.write_field("torque_enable", 1)
    period = 1.0 / request_hz
    steps = round(plant_s / period)
    cpu0 = time.process_time()
    for k in range(steps):
        clock.advance(period)
        goal = 2048 + round(400 * math.sin(2 * math.pi * k * period))
        for s in servos:
            s.write_field("goal_position", goal)
            s.read_field("present_position")
    return (time.process_time() - cpu0) / plant_s


def _cpu_pairs(pairs: int, n: int, in_thread: bool) -> tuple[list[float], list[float]]:
    """Emulator CPU per cycle, ideal and physical, in ``pairs`` interleaved pairs."""
    ideal: list[float] = []
    physical: list[float] = []
    for k in range(pairs):
        order = (
            (Dynamics.IDEAL, Dynamics.PHYSICAL)
            if k % 2 == 0
            else (Dynamics.PHYSICAL, Dynamics.IDEAL)
        )
        for d in order:
            _, cpu = _run(1_000_000, False, n, in_thread, d)
            (ideal if d is Dynamics.IDEAL else physical).append(cpu)
    return ideal, physical


def _p(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table and the JSON line."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=2000, help="cycles per measurement")
    ap.add_argument(
        "--in-thread",
        action="store_true",
        help="run the emulator in a thread of this process (shares the GIL with the SDK)",
    )
    ap.add_argument("--pairs", type=int, default=5, help="interleaved ideal/physical pairs")
    args = ap.parse_args(argv)
    load_1min = os.getloadavg()[0]  # the machine's load when the benchmark starts

    times_s, cpu_per_cycle_s = _run(1_000_000, False, args.cycles, args.in_thread)
    median_us = statistics.median(times_s) * 1e6
    p99_us = _p(times_s, 0.99) * 1e6
    wire: dict[int, tuple[float, float]] = {}
    for baud in (1_000_000, 4_000_000):
        wt_s, _ = _run(baud, True, max(200, args.cycles // 4), args.in_thread)
        wire[baud] = (statistics.median(wt_s) * 1e6, _limit_s(baud) * 1e6)

    ideal_cpu, phys_cpu = _cpu_pairs(args.pairs, max(200, args.cycles // 2), args.in_thread)
    ratios = [p / i for i, p in zip(ideal_cpu, phys_cpu, strict=True)]
    idle = _idle_cpu_fraction(5.0, args.in_thread)
    cost = {
        (d, hz): _plant_time_cost(5.0, hz, d)
        for d in (Dynamics.IDEAL, Dynamics.PHYSICAL)
        for hz in (50.0, 500.0)
    }
    physics = {
        hz: cost[(Dynamics.PHYSICAL, hz)] - cost[(Dynamics.IDEAL, hz)] for hz in (50.0, 500.0)
    }

    where = "thread" if args.in_thread else "subprocess"
    print(f"mock plant benchmark: {len(IDS)} x {MODEL}, fast sync read 8 B + sync write")
    print(f"emulator in a {where}; {os.cpu_count()} CPUs, load average {load_1min:.1f}")
    print(f"{'measurement':<38}{'value':>12}")
    print(f"{'cycle median (wire model off)':<38}{median_us:>10.0f}us")
    print(f"{'cycle p99 (wire model off)':<38}{p99_us:>10.0f}us")
    print(f"{'emulator CPU per cycle':<38}{cpu_per_cycle_s * 1e6:>10.0f}us")
    for baud, (cyc, lim) in wire.items():
        label = f"{baud // 1_000_000} Mbps"
        print(f"{'cycle median, wire model ' + label:<38}{cyc:>10.0f}us")
        print(f"{'wire-time limit ' + label:<38}{lim:>10.0f}us")
    print(f"{'emulator CPU per cycle, ideal':<38}{statistics.median(ideal_cpu) * 1e6:>10.0f}us")
    print(f"{'emulator CPU per cycle, physical':<38}{statistics.median(phys_cpu) * 1e6:>10.0f}us")
    print(f"{'physical / ideal (median of pairs)':<38}{statistics.median(ratios):>12.2f}")
    print(f"{'CPU, torque on, no requests':<38}{100 * idle:>11.2f}%")
    for hz, frac in physics.items():
        print(f"{f'physics CPU per plant second @{hz:.0f} Hz':<38}{100 * frac:>11.2f}%")
    result = {
        "cpu_us_per_cycle_ideal": round(statistics.median(ideal_cpu) * 1e6, 1),
        "cpu_us_per_cycle_physical": round(statistics.median(phys_cpu) * 1e6, 1),
        "cpu_ratio_physical_to_ideal": round(statistics.median(ratios), 3),
        "cpu_pairs": args.pairs,
        "idle_cpu_fraction_torque_on": round(idle, 5),
        "physics_core_fraction_50hz_requests": round(physics[50.0], 4),
        "physics_core_fraction_500hz_requests": round(physics[500.0], 4),
        "load_1min": round(load_1min, 2),
        "cycle_median_us": round(median_us, 1),
        "cycle_p99_us": round(p99_us, 1),
        "cpu_us_per_cycle": round(cpu_per_cycle_s * 1e6, 1),
        "wire_1M_cycle_us": round(wire[1_000_000][0], 1),
        "wire_1M_limit_us": round(wire[1_000_000][1], 1),
        "wire_4M_cycle_us": round(wire[4_000_000][0], 1),
        "wire_4M_limit_us": round(wire[4_000_000][1], 1),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
