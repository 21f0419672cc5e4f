"""Cost of recording: CPU and loop lateness with and without it, file sizes, replay speed.

Interleaved pairs of real-clock runs of the simulated rig at 200 Hz (camera 60 fps,
frames recorded at 15 fps): the CPU and lateness-p99 ratios are medians over the pairs.
Last line: one JSON object.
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
from foveate.daemon.config.schema import load_default
from foveate.daemon.core.loop_state import snapshot
from foveate.daemon.io.recorder import Recorder
from foveate.daemon.io.recording import read

PAIRS = int(sys.argv[1]) if len(sys.argv) > 1 else 5
RUN_S = float(sys.argv[2]) if len(sys.argv) > 2 else 4.0


def one_run(path: Path | None, frames: bool = True) -> tuple[float, float, int, float]:
    cfg = load_default()
    cfg = dataclasses.replace(cfg, record=dataclasses.replace(cfg.record, frames=frames))
    rig = build(cfg)
    rec = None
    if path is not None:
        rec = Recorder(
            path,
            snapshot_fn=lambda: snapshot(rig.loop),
            config_fn=lambda: config_dict(cfg),
            frames=frames,
            frame_fps=cfg.record.frame_fps,
            jpeg_quality=cfg.record.jpeg_quality,
        )
        rig.perception.on_frame = rec.frame

        def on_tick(r: object) -> None:
            fr = r.frame  # type: ignore[attr-defined]
            pose = None if fr is None else rig.loop.history.at(fr.t_capture_s)
            rec.tick(r, pose)  # type: ignore[arg-type]

        rig.loop.on_tick = on_tick
        rec.start(rig.clock.now_s())
    try:
        c0, w0 = time.process_time(), time.monotonic()
        rig.loop.run(lambda: False, duration_s=RUN_S)
        cpu = 100.0 * (time.process_time() - c0) / (time.monotonic() - w0)
        late = np.fromiter(rig.loop.stats.lateness_s, float)
        p99 = float(np.percentile(late, 99) * 1e6) if late.size else 0.0
    finally:
        dropped = 0
        if rec is not None:
            rec.stop()
            dropped = rec.dropped
        rig.close()
    size_mb = path.stat().st_size / 1e6 if path is not None else 0.0
    return cpu, p99, dropped, size_mb


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench_record_"))
    cpu_wo, cpu_w, late_wo, late_w, ratios_cpu, ratios_late = [], [], [], [], [], []
    dropped, sizes = 0, []
    for i in range(PAIRS):
        a = one_run(None)
        b = one_run(tmp / f"with-{i}.mcap")
        cpu_wo.append(a[0])
        cpu_w.append(b[0])
        late_wo.append(a[1])
        late_w.append(b[1])
        ratios_cpu.append(b[0] - a[0])
        ratios_late.append(b[1] / a[1] if a[1] > 0 else float("nan"))
        dropped += b[2]
        sizes.append(b[3])
        print(f"pair {i}: cpu {a[0]:.1f}% -> {b[0]:.1f}%, p99 late {a[1]:.0f} -> {b[1]:.0f} µs")
    nf = one_run(tmp / "noframes.mcap", frames=False)
    rec = read(tmp / "with-0.mcap")
    t0 = time.perf_counter()
    replay(rec)
    replay_s = time.perf_counter() - t0
    per_min = 60.0 / RUN_S
    doc = {
        "cpu_pct_without": round(statistics.median(cpu_wo), 2),
        "cpu_pct_with": round(statistics.median(cpu_w), 2),
        "cpu_pp_added_median": round(statistics.median(ratios_cpu), 2),
        "lateness_p99_us_without": round(statistics.median(late_wo), 1),
        "lateness_p99_us_with": round(statistics.median(late_w), 1),
        "lateness_p99_ratio_median": round(statistics.median(ratios_late), 3),
        "mb_per_min_with_frames": round(statistics.median(sizes) * per_min, 2),
        "mb_per_min_without_frames": round(nf[3] * per_min, 2),
        "replay_s_per_recorded_min": round(replay_s * 60.0 / max(rec.duration_s, 1e-9), 2),
        "dropped": dropped,
        "pairs": PAIRS,
        "run_s": RUN_S,
    }
    print(json.dumps(doc))


if __name__ == "__main__":
    main()
