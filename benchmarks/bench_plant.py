"""Benchmark of the mock plant: a 2-servo control cycle through dynamixel-sdk over the pty.

One cycle = Fast Sync Read of Present Velocity + Present Position (the 8 bytes at
128..135) of servos 1 and 2, then a Sync Write of both Goal Positions — what the tracking
daemon does every control period. Measured:

1. wire model off: median and p99 round trip of the cycle, and the emulator's CPU time
   per cycle (utime + stime of the ``foveate sim-bus`` process from ``/proc``, or
   ``time.thread_time`` of the transport thread with ``--in-thread``);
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
from foveate.sim_backend.instructions import Opcode
from foveate.sim_backend.transport import PtyBus

MODEL = "XM430-W350"
IDS = (1, 2)
READ_ADDR = 128  # present_velocity (4) + present_position (4)
READ_LEN = 8


class _Emulator:
    """The emulated bus, in a ``foveate sim-bus`` subprocess (default) or a thread."""

    def __init__(self, baud: int, wire: bool, *, in_thread: bool) -> None:
        self._pty: PtyBus | None = None
        self._proc: subprocess.Popen[str] | None = None
        if in_thread:
            bus = Bus(2, MonotonicClock(), timing=WireTiming(wire, baud, 0.0))
            for sid in IDS:
                bus.add(MODEL, sid)
            self._pty = PtyBus(bus)
            self.path = self._pty.path
        else:
            args = [sys.executable, "-m", "foveate.daemon.cli.main", "sim-bus", "--model", MODEL]
            args += ["--ids", ",".join(map(str, IDS)), "--baud", str(baud)]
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
        fields = Path(f"/proc/{self._proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        ticks = int(fields[11]) + int(fields[12])  # utime + stime
        return ticks / os.sysconf("SC_CLK_TCK")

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
            result, error = ph.write1ByteTxRx(port, sid, spec.field(name).address, value)
            if result != sdk.COMM_SUCCESS or error:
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


def _run(baud: int, wire: bool, n: int, in_thread: bool) -> tuple[list[float], float]:
    emu = _Emulator(baud, wire, in_thread=in_thread)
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
    args = ap.parse_args(argv)
    load_1min = os.getloadavg()[0]  # the machine's load when the benchmark starts

    times_s, cpu_per_cycle_s = _run(1_000_000, False, args.cycles, args.in_thread)
    median_us = statistics.median(times_s) * 1e6
    p99_us = _p(times_s, 0.99) * 1e6
    wire: dict[int, tuple[float, float]] = {}
    for baud in (1_000_000, 4_000_000):
        wt_s, _ = _run(baud, True, max(200, args.cycles // 4), args.in_thread)
        wire[baud] = (statistics.median(wt_s) * 1e6, _limit_s(baud) * 1e6)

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
    result = {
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
