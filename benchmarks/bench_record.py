"""Cost of recording: CPU and loop lateness with and without it, file sizes, replay speed.

Interleaved rounds of real-clock runs of the simulated rig at 200 Hz (camera 60 fps,
frames recorded at 15 fps): each round runs once without recording and once with each
variant of the recorder settings (in a rotating order); the CPU added and the lateness-p99
ratio are medians over the rounds of (with - without) and (with / without). The writer
thread's own CPU time is measured too (``writer_cpu_pct``). The top-level keys are those of
the default settings. Last line: one JSON object.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from foveate.daemon.app.replay import replay
from foveate.daemon.app.rig import build
from foveate.daemon.app.service import config_dict
from foveate.daemon.config.schema import ChunkCompression, load_default
from foveate.daemon.core.loop_state import snapshot
from foveate.daemon.io.recorder import Recorder, recorder_options
from foveate.daemon.io.recording import read

PAIRS = int(sys.argv[1]) if len(sys.argv) > 1 else 5
RUN_S = float(sys.argv[2]) if len(sys.argv) > 2 else 4.0


#: Recorder settings measured against no recording: name -> [record] overrides.
VARIANTS: dict[str, dict[str, object]] = {
    "default": {},
    "wake_per_message": {"batch_s": 0.0},
    "no_frames": {"frames": False},
}
#: Measured once (see docs/recording.md); add them back to compare again.
MORE_VARIANTS: dict[str, dict[str, object]] = {
    "lz4": {"compression": ChunkCompression.LZ4},
    "width320": {"frame_max_width_px": 320},
    "q50": {"jpeg_quality": 50},
}
#: Variant keys that are Recorder arguments rather than [record] keys.
RECORDER_ONLY = ("batch_s",)


def one_run(
    path: Path | None, overrides: dict[str, object] | None = None
) -> tuple[float, float, int, float, float]:
    cfg = load_default()
    extra = {k: v for k, v in (overrides or {}).items() if k in RECORDER_ONLY}
    keys = {k: v for k, v in (overrides or {}).items() if k not in RECORDER_ONLY}
    cfg = dataclasses.replace(
        cfg,
        record=dataclasses.replace(cfg.record, **keys),  # type: ignore[arg-type]
    )
    rig = build(cfg)
    rec = None
    if path is not None:
        opts = recorder_options(cfg.record)
        opts.update(rotate_mb=0.0, rotate_s=0.0, min_free_mb=0.0, **extra)
        rec = Recorder(
            path,
            snapshot_fn=lambda: snapshot(rig.loop),
            config_fn=lambda: config_dict(cfg),
            **opts,  # type: ignore[arg-type]
        )
        rig.perception.frame_hooks.append(rec.frame)

        def on_tick(r: object) -> None:
            fr = r.frame  # type: ignore[attr-defined]
            pose = None if fr is None else rig.loop.history.at(fr.t_capture_s)
            rec.tick(r, pose)  # type: ignore[arg-type]

        rig.loop.on_tick = on_tick
        rec.start(rig.clock.now_s())
    try:
        c0, w0 = time.process_time(), time.monotonic()
        rig.loop.run(lambda: False, duration_s=RUN_S)
        wall = time.monotonic() - w0
        cpu = 100.0 * (time.process_time() - c0) / wall
        late = np.fromiter(rig.loop.stats.lateness_s, float)
        p99 = float(np.percentile(late, 99) * 1e6) if late.size else 0.0
    finally:
        dropped, writer_pct = 0, 0.0
        if rec is not None:
            rec.stop()
            dropped = rec.dropped
            writer_pct = 100.0 * rec.writer_cpu_s / wall
        rig.close()
    size_mb = path.stat().st_size / 1e6 if path is not None else 0.0
    return cpu, p99, dropped, size_mb, writer_pct


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench_record_"))
    names = list(VARIANTS)
    cpu_wo: list[float] = []
    late_wo: list[float] = []
    per: dict[str, dict[str, list[float]]] = {
        n: {"cpu": [], "late": [], "added": [], "ratio": [], "size": [], "writer": []}
        for n in names
    }
    dropped = 0
    for i in range(PAIRS):
        a = one_run(None)
        cpu_wo.append(a[0])
        late_wo.append(a[1])
        order = names[i % len(names) :] + names[: i % len(names)]
        for n in order:
            b = one_run(tmp / f"{n}-{i}.mcap", VARIANTS[n])
            v = per[n]
            v["cpu"].append(b[0])
            v["late"].append(b[1])
            v["added"].append(b[0] - a[0])
            v["ratio"].append(b[1] / a[1] if a[1] > 0 else float("nan"))
            v["size"].append(b[3])
            v["writer"].append(b[4])
            dropped += b[2]
            print(
                f"round {i} {n}: cpu {a[0]:.1f}% -> {b[0]:.1f}% (writer {b[4]:.1f}%), "
                f"p99 late {a[1]:.0f} -> {b[1]:.0f} µs"
            )
    rec = read(tmp / "default-0.mcap")
    t0 = time.perf_counter()
    replay(rec)
    replay_s = time.perf_counter() - t0
    per_min = 60.0 / RUN_S

    def med(n: str, k: str, nd: int = 2) -> float:
        return round(statistics.median(per[n][k]), nd)

    variants = {
        n: {
            "cpu_pp_added_median": med(n, "added"),
            "writer_cpu_pct_median": med(n, "writer"),
            "lateness_p99_ratio_median": med(n, "ratio", 3),
            "mb_per_min": round(statistics.median(per[n]["size"]) * per_min, 2),
        }
        for n in names
    }
    doc = {
        "cpu_pct_without": round(statistics.median(cpu_wo), 2),
        "cpu_pct_with": med("default", "cpu"),
        "cpu_pp_added_median": med("default", "added"),
        "writer_cpu_pct_median": med("default", "writer"),
        "lateness_p99_us_without": round(statistics.median(late_wo), 1),
        "lateness_p99_us_with": med("default", "late", 1),
        "lateness_p99_ratio_median": med("default", "ratio", 3),
        "mb_per_min_with_frames": variants["default"]["mb_per_min"],
        "mb_per_min_without_frames": variants["no_frames"]["mb_per_min"],
        "replay_s_per_recorded_min": round(replay_s * 60.0 / max(rec.duration_s, 1e-9), 2),
        "dropped": dropped,
        "variants": variants,
        "pairs": PAIRS,
        "run_s": RUN_S,
        "loadavg": Path("/proc/loadavg").read_text().split()[:3],
    }
    print(json.dumps(doc))


if __name__ == "__main__":
    main()
