"""A camera that comes back from ``camera_unplug`` at another resolution, with the daemon
as a process against ``foveate sim``: its frames are refused (``camera.state`` is
``wrong_size``, ``camera.error`` and an event name both sizes), nothing is tracked from
them, and tracking resumes once the camera is back at the configured size."""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import pytest

from foveate.daemon.bench.faults import _free_port, _Plant, _wait_state
from foveate.daemon.bench.hotplug import _Observer, _until
from foveate.daemon.bench.processes import stop_process
from foveate.sim_backend.bus_cli import main as cli_main
from foveate.sim_backend.control_server import control_request


def test_camera_back_at_another_size_is_refused_and_nothing_is_driven(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with tempfile.TemporaryDirectory(prefix="foveate-camsize-") as d:
        plant = _Plant(Path(d))
        daemon = obs = None
        try:
            port = _free_port()
            daemon = plant.daemon(port, status_extra="[tracking]\nlost_action = 'hold'\n")
            obs = _Observer(port)
            assert _wait_state(port, "PURSUIT", 60.0)
            argv = ["sim-fault", "--control", str(plant.control), "camera-unplug"]
            assert cli_main([*argv, "--for", "0.5", "--width-px", "320", "--height-px", "240"]) == 0
            assert json.loads(capsys.readouterr().out)["size_px"] == [320, 240]
            t0 = time.monotonic()

            def wrong_size() -> list[dict]:
                return [
                    m for m in obs.statuses(t0, time.monotonic())
                    if m["camera"]["state"] == "wrong_size"
                ]  # fmt: skip

            assert _until(lambda: bool(wrong_size()), 15.0, 0.05)
            t_refused = time.monotonic()
            err = wrong_size()[0]["camera"]["error"]
            assert "320×240" in err and "640×480" in err, err
            # Three seconds of the wrong size: never tracked, the frame count frozen, the
            # head held still (lost_action = hold).
            time.sleep(3.0)
            t_end = time.monotonic()
            refused = [m for m in obs.statuses(t_refused, t_end)]
            assert refused and all(m["camera"]["state"] == "wrong_size" for m in refused)
            chased = [m for m in refused if m["state"] in ("PURSUIT", "SACCADE")]
            assert not chased, [  # what was tracked, and on which frame
                (m["t_mono_ns"], m["seq"], m["state"], m["camera"]) for m in chased[:5]
            ]
            assert refused[-1]["camera"]["frames"] == refused[0]["camera"]["frames"]
            assert max(plant.speeds()) < 0.01
            events = [m for t, m in obs.events() if t >= t0]
            kinds = [m["kind"] for m in events]
            assert "camera_wrong_size" in kinds
            ev = events[kinds.index("camera_wrong_size")]
            assert "320×240" in ev["error"] and "640×480" in ev["error"]
            # The camera at its own size again: frames accepted, tracking resumes.
            control_request(plant.control, {"cmd": "camera_unplug", "for_s": 0.2})
            t_back = time.monotonic()
            assert _until(lambda: obs.first_state("PURSUIT", t_back) is not None, 20.0, 0.05)
            t_tracked = obs.first_state("PURSUIT", t_back)
            assert t_tracked is not None

            def ok() -> list[dict]:
                return [
                    m for m in obs.statuses(t_tracked, time.monotonic())
                    if m["camera"]["error"] is None and m["camera"]["state"] == "ok"
                ]  # fmt: skip

            # The camera is "ok" while its newest frame is younger than three frame periods
            # (a status of a busy host may say "stale"); the size error never comes back.
            assert _until(lambda: bool(ok()), 10.0, 0.05)
            back = obs.statuses(t_tracked, time.monotonic())
            assert all(m["camera"]["error"] is None for m in back), [m["camera"] for m in back]
            assert "camera_size_ok" in [m["kind"] for t, m in obs.events() if t >= t_back]
            assert daemon.poll() is None
        finally:
            if obs is not None:
                obs.close()
            if daemon is not None:
                stop_process(daemon)
            plant.close()
