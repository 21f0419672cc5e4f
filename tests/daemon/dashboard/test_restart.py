"""The daemon restarting under an open page (a real browser): while it is down the page
says "no daemon at tcp://…" and a click is refused at once, not kept for later; when the
daemon is back the page reconnects by itself, and nothing moves that the user did not ask
for (no command reaches the new daemon: it tracks, unpaused, with no home or pause)."""

from __future__ import annotations

import contextlib
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from .conftest import Daemon, Stream, _stop, start_dashboard, wait_js


@pytest.fixture
def own_rig() -> Iterator[Daemon]:
    """A plant and daemon of this test only (the test stops and restarts the daemon)."""
    tmp = Path(tempfile.mkdtemp(prefix="foveate-dash-restart-"))
    d = Daemon(tmp)
    try:
        d.start_sim()
        d.start()
        s = Stream(d.endpoints["status"])
        try:
            s.wait(lambda t, m: t == "status" and m["state"] == "PURSUIT", 60.0)
        finally:
            s.close()
        yield d
    finally:
        d.stop()
        shutil.rmtree(tmp, ignore_errors=True)


def test_the_page_survives_a_daemon_restart_and_sends_nothing_by_itself(
    own_rig: Daemon, browser
) -> None:
    rig = own_rig
    dash, url = start_dashboard(rig.endpoints)
    try:
        browser.get(url)
        wait_js(browser, "window.foveate.connected && window.foveate.frameSeq !== null")
        assert rig.proc is not None
        _stop(rig.proc)  # the daemon goes away (its unit restarting, say)
        status = rig.endpoints["status"]
        wait_js(
            browser,
            f"!window.foveate.connected && "
            f"document.getElementById('conn').textContent === 'no daemon at {status}'",
            20.0,
        )
        frames_down = browser.execute_script("return window.foveate.frames")
        # The user clicks while there is no daemon: refused now, with the reason ...
        for button in ("btn-home", "btn-pause"):
            n = browser.execute_script("return window.foveate.replies.length")
            t_click = time.monotonic()
            browser.find_element("id", button).click()
            r = wait_js(
                browser, f"window.foveate.replies.length > {n} && window.foveate.replies[{n}]"
            )
            assert r["ok"] is False and rig.endpoints["commands"] in r["error"], r
            assert time.monotonic() - t_click < 3.0  # not after a 5 s timeout
        # ... and not delivered to the daemon that comes back later.
        rig.start()
        stream = Stream(status)
        try:
            first = stream.wait(lambda t, m: t == "status", 60.0)
            wait_js(browser, "window.foveate.connected", 20.0)
            assert browser.find_element("id", "conn").text == "connected"
            wait_js(browser, f"window.foveate.frames > {frames_down + 5}", 20.0)  # images again
            t_end = time.monotonic() + 4.0
            seen: list[tuple[str, dict]] = []
            while time.monotonic() < t_end:  # everything the new daemon publishes
                with contextlib.suppress(AssertionError):
                    stream.wait(lambda t, m: seen.append((t, m)) is None and False, 0.2)
            kinds = [m.get("kind") for t, m in seen if t == "event"]
            assert "home" not in kinds and "paused" not in kinds, kinds
            statuses = [first] + [m for t, m in seen if t == "status"]
            assert all(not m["paused"] for m in statuses)
            states = [m["state"] for m in statuses]
            assert "PURSUIT" in states and "FAULT" not in states, states  # tracking again
            severe = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
            assert severe == [], severe
        finally:
            stream.close()
    finally:
        _stop(dash)
