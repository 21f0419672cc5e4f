"""``foveate bench``: the scoreboard, the fault suite and the real-time runs.

The scenarios and metrics are :mod:`foveate.daemon.bench.scoreboard`; the fault cases
:mod:`foveate.daemon.bench.faults`; the real-clock runs :mod:`foveate.daemon.bench.realtime`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from foveate.control.kinematics import RigKind
from foveate.daemon.bench.scoreboard import (
    CONTROLLERS,
    SCENARIOS,
    RunResult,
    score,
    table,
    write_report,
)
from foveate.daemon.config import schema as config_mod
from foveate.daemon.core.controllers import ControllerKind


def add_parser(sub: Any) -> None:
    p = sub.add_parser("bench", help="the tracking scoreboard on the simulated rig")
    p.add_argument("--scenario", action="append", choices=sorted(SCENARIOS), default=None)
    p.add_argument("--controller", action="append", choices=CONTROLLERS, default=None)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument(
        "--config",
        metavar="FILE",
        help="run the scenarios on this rig config (its keys win over a scenario's)",
    )
    p.add_argument("--json", metavar="FILE", help="write the results as foveate.bench/1 JSON")
    p.add_argument("--report", metavar="DIR", help="write a Markdown report with plots")
    p.add_argument(
        "--record", metavar="DIR", help="record every run as MCAP into DIR (foveate replay/report)"
    )
    p.add_argument("--faults", action="store_true", help="run the fault-injection suite too")
    p.add_argument(
        "--faults-only",
        action="store_true",
        help="no scoreboard: only the fault suite (and --realtime if given)",
    )
    p.add_argument("--short", action="store_true", help="short fault cases (as in the tests)")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="the loop on the real clock at 200 and 500 Hz, 1 and 4 Mbps",
    )
    p.add_argument(
        "--realtime-runs",
        type=int,
        default=3,
        metavar="N",
        help="runs of each real-time configuration, interleaved; each row is their median",
    )
    p.add_argument(
        "--soak",
        type=float,
        metavar="SECONDS",
        help="the daemon against `foveate sim` for SECONDS with a fault every 5 minutes "
        "(the JSON's soak object; no scoreboard unless --scenario is given)",
    )
    p.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    if args.soak is not None and args.soak <= 0:
        print("foveate bench: --soak needs a positive number of seconds", file=sys.stderr)
        return 64
    soak_only = args.soak is not None and not args.scenario
    scenarios = [] if args.faults_only or soak_only else (args.scenario or list(SCENARIOS))
    controllers = args.controller or list(CONTROLLERS)
    runs: list[dict[str, Any]] = []
    traces: dict[tuple[str, str], list[RunResult]] = {}
    total = len(scenarios) * len(controllers)
    t_start = time.monotonic()
    rig_file = Path(args.config) if args.config else None
    rig_kind = None
    if rig_file is not None:
        try:
            rig_kind = config_mod.load(rig_file).rig.kind
        except config_mod.ConfigError as exc:
            print(f"foveate bench: {exc}", file=sys.stderr)
            return config_mod.EX_CONFIG
    for i, (name, ctrl) in enumerate((s, c) for s in scenarios for c in controllers):
        scen = SCENARIOS[name]
        if ctrl == ControllerKind.DECOUPLED and scen.rig is RigKind.OMNI:
            continue  # the decoupled approximation is the pan-tilt one (Eq. 56)
        if rig_kind is not None and scen.rig != rig_kind:
            sys.stderr.write(f"\rskipping {name}: a {scen.rig} scenario on a {rig_kind} rig\n")
            continue
        sys.stderr.write(f"\r[{i + 1}/{total}] {name} × {ctrl} ...\033[K")
        sys.stderr.flush()
        record_dir = None
        if args.record:
            record_dir = Path(args.record)
            record_dir.mkdir(parents=True, exist_ok=True)
        run, results = score(scen, ctrl, args.seed, record_dir=record_dir, rig_file=rig_file)
        runs.append(run)
        traces[(name, ctrl)] = results
    sys.stderr.write(f"\rdone in {time.monotonic() - t_start:.0f} s\033[K\n")
    faults: list[dict[str, Any]] = []
    if args.faults or args.faults_only:
        from foveate.daemon.bench.faults import run_all

        faults = run_all(short=args.short)
        if not args.short:  # process-level, like the signal cases of run_all
            from foveate.daemon.bench import hotplug

            faults += hotplug.run_all()
        for f in faults:
            print(f"fault case {f['name']}: {'passed' if f['passed'] else 'FAILED'}  {f}")
    realtime: list[dict[str, Any]] = []
    if args.realtime:
        from foveate.daemon.bench.realtime import run_all as run_realtime

        realtime = run_realtime(3.0 if args.short else 10.0, runs=max(1, args.realtime_runs))
        for r in realtime:
            print(f"realtime {r['loop_hz_target']:.0f} Hz at {r['baud']} baud: {r}")
    doc: dict[str, Any] = {
        "schema": "foveate.bench/1",
        "runs": runs,
        "realtime": realtime,
        "faults": faults,
    }
    if args.soak is not None:
        from foveate.daemon.bench import soak

        result = soak.run(args.soak)
        result["goals"] = soak.goals(result)
        doc["soak"] = result
        print(f"soak {args.soak:.0f} s: {result}")
    if runs:
        print(table(runs))
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
    if args.report:
        write_report(Path(args.report), doc, traces)
    return 0
