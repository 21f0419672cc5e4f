"""``foveate replay PATH.mcap [MORE.mcap ...]``: a recording through the loop again, offline.

See :mod:`foveate.daemon.app.replay`. Several files (a rotated recording: ``run.mcap``,
``run.001.mcap``, …, in any order) replay as one run. Prints the open-loop figures;
``--json OUT`` writes them (keys ``ticks``, ``controller``, ``prediction_rms_px``,
``command_diff_rms_rad_s``, ``recorded_controller``, ``files``, ...). A file that is not a
usable recording exits 65 (EX_DATAERR).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

EX_DATAERR = 65


def add_parser(sub: Any) -> None:
    p = sub.add_parser("replay", help="replay a recording through the loop, offline")
    p.add_argument(
        "file", metavar="PATH.mcap", nargs="+", help="a recording (several: one rotated run)"
    )
    p.add_argument("--controller", help="the controller to replay with (default: the recorded)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change a config key (tracking.*, estimator.*), e.g. tracking.pid_kp=32",
    )
    p.add_argument(
        "--redetect",
        action="store_true",
        help="run the recorded frames through the detector (approximate: JPEG, decimated)",
    )
    p.add_argument("--json", metavar="OUT", help="write the figures as JSON")
    p.set_defaults(func=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    from foveate.daemon.app.replay import ReplayError, parse_sets, replay
    from foveate.daemon.config.schema import ConfigError
    from foveate.daemon.io.recording import RecordingError, read_run

    try:
        sets = parse_sets(args.set)
        rec = read_run(args.file, frames=args.redetect)
        result = replay(rec, controller=args.controller, sets=sets, redetect=args.redetect)
    except (RecordingError, ReplayError, ConfigError) as exc:
        print(f"foveate replay: {exc}", file=sys.stderr)
        return EX_DATAERR
    doc = result.summary()
    doc["file"] = str(rec.path)
    doc["files"] = [str(f) for f in rec.files]
    doc["truncated"] = rec.truncated
    doc["recorded_s"] = round(rec.duration_s, 3)
    for k, v in doc.items():
        print(f"{k}: {v}")
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
    return 0
