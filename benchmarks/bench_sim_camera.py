"""CPU of one simulated camera frame: what the mock plant spends per frame it publishes.

The camera of the default simulated config (640 × 480, a disc on the ``figure_eight``
trajectory, 60 fps, the default lens) renders frames from a head that moves (a smooth
pan-tilt motion), then the plant's publisher hands each to ZeroMQ, as ``foveate sim``
does. Measured per frame, with :func:`time.thread_time` (this thread's CPU only):

- ``render_cpu_median_us`` / ``render_cpu_p99_us``: :meth:`SimCamera.render_image`, the
  camera alone in the process;
- ``publish_cpu_median_us``: :meth:`ZmqFramePublisher.send` to a subscribed
  :class:`ZmqFrameSource` over ipc, in a second pass over the same frames (ZeroMQ's I/O
  threads and the source's thread are not counted);
- ``stages_cpu_median_us``: the render's parts (the noisy background's copy, the
  target's placement, its drawing; their meters, four CPU clock reads, are in the
  render's figure);

the frames paced at the camera's rate (the default: a frame every 1/fps s, so that each
starts with the caches as the plant leaves them) or back to back (``--no-paced``). The
marker target gets the same figures under ``marker``; a paced run also renders the disc's
frames back to back (``disc_back_to_back``: warm caches).

Baseline in the same run: the disc's coverage (:func:`~foveate.sim_backend.targets.
disc_coverage`, one run of inside samples per row of samples) against testing every
sample of the supersampled grid (the definition; the same counts), interleaved:
``coverage_cpu_us`` of both and ``coverage_ratio``, the median of ``--pairs`` ratios.

Run: ``python benchmarks/bench_sim_camera.py [--frames N] [--no-paced] [--pairs N]``; the
last line is one JSON object.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from foveate.daemon.app.rig import camera_model, sim_lens
from foveate.daemon.config.schema import load_default
from foveate.drivers.interfaces import Frame
from foveate.drivers.zmq_frames import ZmqFramePublisher, ZmqFrameSource
from foveate.sim_backend import targets
from foveate.sim_backend.clock import SimClock
from foveate.sim_backend.sim_camera import SimCamera, SimCameraConfig
from foveate.sim_backend.world import make_trajectory


def _camera(target: str, fps: float) -> SimCamera:
    cfg = load_default()
    c = cfg.camera
    config = SimCameraConfig(
        width_px=c.width_px,
        height_px=c.height_px,
        fps=fps,
        exposure_s=c.exposure_s,
        latency_s=c.latency_s,
        noise_sigma=c.noise_sigma,
        target=target,
        disc_radius_m=c.disc_radius_m,
        marker_size_m=c.marker_size_m,
        background_seed=cfg.sim.seed,
    )

    def pose_at(t_s: float) -> np.ndarray:  # the head following the target, roughly
        return np.array([0.3 * math.sin(0.9 * t_s), 0.1 * math.cos(1.3 * t_s)])

    lens = sim_lens(cfg, camera_model(cfg))
    trajectory = make_trajectory("figure_eight")
    return SimCamera(lens, cfg.rig.kind, pose_at, trajectory, SimClock(), config)


class _Stages:
    """CPU of the render's parts, by wrapping the camera's methods on the instance."""

    def __init__(self, camera: SimCamera) -> None:
        self.cpu_s: dict[str, list[float]] = {"placement": [], "draw": []}
        for name in self.cpu_s:
            setattr(camera, f"_{name}", self._wrap(name, getattr(camera, f"_{name}")))

    def _wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any) -> Any:
            c0 = time.thread_time()
            try:
                return fn(*args)
            finally:
                self.cpu_s[name].append(time.thread_time() - c0)

        return timed


def _pace(fps: float, paced: bool) -> Iterator[int]:
    """Frame indices, each at its frame time when ``paced``."""
    t0 = time.monotonic()
    k = 0
    while True:
        if paced:
            time.sleep(max(0.0, t0 + k / fps - time.monotonic()))
        yield k
        k += 1


def _renders(target: str, n: int, fps: float, paced: bool) -> dict[str, Any]:
    """CPU of ``n`` renders, and of the render's parts (the camera alone in this process)."""
    camera = _camera(target, fps)
    render_s: list[float] = []
    copy_s: list[float] = []
    stages = _Stages(camera)
    bank = camera._bank[0]
    for k in itertools.islice(_pace(fps, paced), n):
        c0 = time.thread_time()
        camera.render_image(k / fps, k)
        render_s.append(time.thread_time() - c0)
        if k % 10 == 0:  # the background's copy alone, now and then
            c0 = time.thread_time()
            bank.copy()
            copy_s.append(time.thread_time() - c0)
    us = 1e6
    return {
        "render_cpu_median_us": round(statistics.median(render_s) * us, 1),
        "render_cpu_p99_us": round(float(np.percentile(render_s, 99)) * us, 1),
        "stages_cpu_median_us": {
            "background_copy": round(statistics.median(copy_s) * us, 1),
            **{k: round(statistics.median(v) * us, 1) for k, v in stages.cpu_s.items()},
        },
    }


def _publishes(target: str, n: int, fps: float, paced: bool) -> dict[str, Any]:
    """CPU of sending ``n`` rendered frames to a subscribed frame source over ipc."""
    camera = _camera(target, fps)
    cpu_s: list[float] = []
    with tempfile.TemporaryDirectory() as d:
        endpoint = f"ipc://{d}/frames"
        publisher = ZmqFramePublisher(endpoint)
        source = ZmqFrameSource(endpoint)
        try:
            source.start()
            deadline = time.monotonic() + 10.0
            while source.latest(0.02) is None:  # the subscription takes a moment to arrive
                if time.monotonic() > deadline:
                    raise RuntimeError("the frame source never received a frame")
                publisher.send(Frame(camera._bank[0], 0.0, 0))
            for k in itertools.islice(_pace(fps, paced), n):
                frame = Frame(camera.render_image(k / fps, k), k / fps, k + 1)
                c0 = time.thread_time()
                publisher.send(frame)
                cpu_s.append(time.thread_time() - c0)
        finally:
            source.close()
            publisher.close()
    return {"publish_cpu_median_us": round(statistics.median(cpu_s) * 1e6, 1)}


def _frames(target: str, n: int, fps: float, paced: bool) -> dict[str, Any]:
    return {**_renders(target, n, fps, paced), **_publishes(target, n, fps, paced)}


def _every_sample(shape: tuple[int, int], centre: tuple[float, float], r: float, s: int) -> Any:
    """The disc's coverage by testing every sample of the supersampled bounding box."""
    cx, cy = centre
    h, w = shape
    u0, u1 = max(0, math.floor(cx - r - 1)), min(w, math.ceil(cx + r + 2))
    v0, v1 = max(0, math.floor(cy - r - 1)), min(h, math.ceil(cy + r + 2))
    offsets = (np.arange(s) + 0.5) / s - 0.5
    xs = (np.arange(u0, u1)[:, None] + offsets[None, :]).ravel() - cx
    ys = (np.arange(v0, v1)[:, None] + offsets[None, :]).ravel() - cy
    inside = (ys[:, None] ** 2 + xs[None, :] ** 2) <= r * r
    return inside.reshape(v1 - v0, s, u1 - u0, s).mean(axis=(1, 3))


def _coverage(pairs: int, n: int) -> dict[str, Any]:
    """Interleaved pairs: :func:`targets.disc_coverage` against :func:`_every_sample`."""
    rng = np.random.default_rng(7)
    drawn = rng.uniform((20, 20, 8), (60, 60, 12), (n, 3))
    cases = [((float(x), float(y)), float(r)) for x, y, r in drawn]
    for c, r in cases[:5]:  # the same counts, or the comparison means nothing
        ours = targets.disc_coverage((80, 80), c, r, 8)[2]
        assert np.array_equal(ours, _every_sample((80, 80), c, r, 8))

    def timed(fn: Callable[..., Any]) -> float:
        c0 = time.thread_time()
        for c, r in cases:
            fn((80, 80), c, r, 8)
        return (time.thread_time() - c0) / n

    runs: dict[str, list[float]] = {"runs": [], "every_sample": []}
    for i in range(pairs):
        order = (("runs", targets.disc_coverage), ("every_sample", _every_sample))
        for name, fn in order if i % 2 == 0 else order[::-1]:
            runs[name].append(timed(fn))
    ratios = [a / b for a, b in zip(runs["runs"], runs["every_sample"], strict=True)]
    return {
        "coverage_cpu_us": {k: round(statistics.median(v) * 1e6, 1) for k, v in runs.items()},
        "coverage_ratio": round(statistics.median(ratios), 3),
        "coverage_radius_px": "8-12, supersample 8",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="frames per target")
    ap.add_argument("--fps", type=float, default=60.0, help="the camera's rate")
    ap.add_argument("--no-paced", dest="paced", action="store_false", help="back to back")
    ap.add_argument("--pairs", type=int, default=5, help="interleaved coverage pairs")
    args = ap.parse_args()
    out: dict[str, Any] = {"frames": args.frames, "fps": args.fps, "paced": args.paced}
    out["disc"] = _frames("disc", args.frames, args.fps, args.paced)
    out["marker"] = _frames("marker", args.frames, args.fps, args.paced)
    if args.paced:  # the same renders back to back: warm caches
        out["disc_back_to_back"] = _renders("disc", args.frames, args.fps, False)
    out.update(_coverage(max(1, args.pairs), 400))
    d = out["disc"]
    print(
        f"disc frame: render {d['render_cpu_median_us']} µs median "
        f"({d['render_cpu_p99_us']} p99), publish {d['publish_cpu_median_us']} µs; "
        f"stages {d['stages_cpu_median_us']}; marker render "
        f"{out['marker']['render_cpu_median_us']} µs; coverage "
        f"{out['coverage_ratio']} × testing every sample"
    )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
