"""``foveate sim``: the simulated rig as a separate process, for a daemon in another one.

It runs the mock plant of a simulated config on the real clock — the emulated Dynamixel
bus on a pseudo-terminal (device path printed as the first line of output, stable
symlink at ``--link``) and the simulated camera, whose frames are published over ZMQ at
``--frames`` — until SIGINT or SIGTERM. A daemon then runs with ``rig.simulated = false``,
``bus.port`` set to the link and ``camera.source = "zmq+<endpoint>"``, exactly as it
would on hardware. ``--control PATH`` serves the emulator's fault-injection socket,
with two more commands only this process can serve: ``unplug_bus`` (the pty closes and
comes back later on another device, the link following it) and ``camera_unplug`` (no
frames and no frame endpoint for a while; with ``width_px`` and ``height_px`` the camera
comes back delivering frames of that size, as a camera re-enumerated in another mode would,
until the next ``camera_unplug``).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Mapping
from typing import Any

from foveate.daemon.config.schema import EX_CONFIG, ConfigError, load, load_default

log = logging.getLogger(__name__)


def add_parser(sub: Any) -> None:
    p = sub.add_parser("sim", help="run the simulated rig (bus on a pty, frames over ZMQ)")
    p.add_argument("--config", metavar="FILE", help="simulated-rig config (default: built in)")
    p.add_argument("--link", metavar="PATH", help="stable symlink to the bus device")
    p.add_argument(
        "--frames",
        metavar="ENDPOINT",
        default="tcp://127.0.0.1:7712",
        help="ZMQ endpoint the frames are published on (default %(default)s)",
    )
    p.add_argument("--control", metavar="PATH", help="Unix socket for fault injection")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.set_defaults(func=cmd_sim)


def cmd_sim(args: argparse.Namespace) -> int:
    from foveate.daemon.app.rig import axis_configs, camera_model, sim_plant
    from foveate.drivers.interfaces import MonotonicClock
    from foveate.drivers.zmq_frames import ZmqFramePublisher
    from foveate.sim_backend.control_server import request_duration_s

    try:
        cfg = load(args.config) if args.config else load_default()
        if not cfg.rig.simulated:
            raise ConfigError("rig.simulated", "foveate sim needs a simulated-rig config")
        clock = MonotonicClock()
        cam = camera_model(cfg)
        plant = sim_plant(cfg, clock, cam, axis_configs(cfg), link=args.link)
    except ConfigError as exc:
        print(f"foveate: config error: {exc}", file=sys.stderr)
        return EX_CONFIG
    stop = threading.Event()
    # (monotonic time the camera comes back, the size it comes back with), set as one by
    # camera_unplug (on the control server's thread) and read once per frame: a frame the
    # loop sends after seeing the camera on has that camera's size, never the size of an
    # unplug that came in meanwhile (a camera sends nothing in its new mode before it
    # has gone away)
    camera_back: list[tuple[float, tuple[int, int] | None]] = [(-math.inf, None)]

    def unplug_bus(request: Mapping[str, Any]) -> dict[str, Any]:
        for_s = request_duration_s(request)
        plant.pty.unplug(for_s)
        return {"ok": True, "for_s": for_s}

    def camera_unplug(request: Mapping[str, Any]) -> dict[str, Any]:
        for_s = request_duration_s(request)
        w, h = request.get("width_px"), request.get("height_px")
        if (w is None) != (h is None):
            raise ValueError("camera_unplug takes both width_px and height_px, or neither")
        size = None
        if w is not None and h is not None:
            size = (int(w), int(h))
            if min(size) <= 0:
                raise ValueError(f"camera_unplug: the size must be positive, got {size}")
        camera_back[0] = (clock.now_s() + for_s, size)
        return {"ok": True, "for_s": for_s, "size_px": size}

    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    control = None
    publisher = None
    try:
        publisher = ZmqFramePublisher(args.frames)
        if args.control:
            from foveate.sim_backend.control_server import ControlServer

            control = ControlServer(
                plant.bus,
                args.control,
                handlers={"unplug_bus": unplug_bus, "camera_unplug": camera_unplug},
            )
        print(plant.pty.device, flush=True)
        log.info("bus on %s, frames on %s", plant.pty.device, args.frames)
        period = 0.002  # true-pose sampling and frame polling, absolute deadlines
        t0 = clock.now_s()
        end = None if args.duration is None else t0 + args.duration
        k = 0
        while not stop.is_set():
            now = clock.now_s()
            if end is not None and now >= end:
                break
            plant.true_pose.record(now)
            off_until_s, size = camera_back[0]
            if now < off_until_s:
                if publisher is not None:  # the device is gone: so is its endpoint
                    publisher.close()
                    publisher = None
                    log.info("camera unplugged")
            else:
                if publisher is None:
                    publisher = ZmqFramePublisher(args.frames)
                    log.info("camera plugged in again")
                frame = plant.camera.latest(0.0)
                if frame is not None:
                    if size is not None:
                        import cv2

                        frame = dataclasses.replace(frame, image=cv2.resize(frame.image, size))
                    publisher.send(frame)
            k += 1
            deadline = t0 + k * period
            if deadline < clock.now_s():
                k = int((clock.now_s() - t0) / period) + 1
                deadline = t0 + k * period
            time.sleep(max(0.0, deadline - clock.now_s()))
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if control is not None:
            control.close()
        if publisher is not None:
            publisher.close()
        plant.pty.close()
    return 0
