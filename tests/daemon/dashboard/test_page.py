"""The dashboard in a real browser (headless Chromium) against a running simulated daemon."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from .conftest import Stream, wait_js


def _R(q: Any) -> np.ndarray:
    """World → camera rotation of the Fick head (Eq. 45: Rx(-α_t) Ry(-α_p))."""
    cp, sp, ct, st = math.cos(-q[0]), math.sin(-q[0]), math.cos(-q[1]), math.sin(-q[1])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, ct, -st], [0, st, ct]])
    return rx @ ry


def _reply(browser: Any, rid: int, timeout_s: float = 10.0) -> dict[str, Any]:
    return wait_js(
        browser, f"window.foveate.replies.find(r => r.id === {rid})", timeout_s=timeout_s
    )


def test_page_loads_streams_frames_and_plots(rig, dashboard, browser) -> None:
    browser.get(dashboard)
    wait_js(browser, "window.foveate && window.foveate.connected")
    seq0 = wait_js(browser, "window.foveate.frameSeq")
    seq1 = wait_js(browser, f"window.foveate.frameSeq > {seq0} && window.foveate.frameSeq")
    assert seq1 > seq0
    wait_js(browser, "window.foveate.plotPoints > 20")
    assert browser.find_element("id", "rig-name").text == "bench-rig-7"
    assert rig.endpoints["status"] in browser.find_element("id", "endpoints").text
    assert wait_js(browser, "window.foveate.meta.full_width_px") == 640
    severe = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert severe == [], severe


def test_frames_keep_coming_at_the_preview_rate(rig, dashboard, browser) -> None:
    # The server sends the next frame when the page acknowledges the last drawn one: a
    # page that did not would get one a second (FRAME_ACK_TIMEOUT_S), not 15.
    browser.get(dashboard)
    wait_js(browser, "window.foveate.frameSeq")
    n0, t0 = browser.execute_script("return window.foveate.frames"), time.monotonic()
    time.sleep(3.0)
    n1, t1 = browser.execute_script("return window.foveate.frames"), time.monotonic()
    assert (n1 - n0) / (t1 - t0) > 5.0  # preview.fps 15


def test_each_button_reaches_the_daemon(rig, dashboard, browser) -> None:
    browser.get(dashboard)
    wait_js(browser, "window.foveate.connected && window.foveate.lastState")
    stream = Stream(rig.endpoints["status"])
    try:
        buttons = [
            ("btn-pause", lambda t, m: t == "event" and m["kind"] == "paused"),
            ("btn-resume", lambda t, m: t == "event" and m["kind"] == "resumed"),
            ("btn-controller", lambda t, m: t == "event" and m["kind"] == "controller"),
            ("btn-home", lambda t, m: t == "event" and m["kind"] == "home"),
            ("btn-torque-off", lambda t, m: t == "event" and m["kind"] == "torque_off"),
            ("btn-reboot", lambda t, m: t == "event" and m["kind"] == "reboot"),
            ("btn-resume", lambda t, m: t == "event" and m["kind"] == "resumed"),
        ]
        browser.execute_script("document.getElementById('sel-controller').value = 'decoupled'")
        for button, seen in buttons:
            n = browser.execute_script("return window.foveate.replies.length")
            browser.find_element("id", button).click()
            stream.wait(seen, 30.0)
            last = "window.foveate.replies[window.foveate.replies.length - 1]"
            reply = wait_js(browser, f"window.foveate.replies.length > {n} && {last}")
            assert reply["ok"], (button, reply)
        assert stream.wait(lambda t, m: t == "status")["controller"] == "decoupled"
        browser.execute_script("document.getElementById('sel-controller').value = 'exact'")
        browser.find_element("id", "btn-controller").click()
        stream.wait(lambda t, m: t == "status" and m["controller"] == "exact")
    finally:
        stream.close()


def test_click_makes_the_exact_saccade_to_that_pixel(rig, dashboard, browser) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    browser.get(dashboard)
    wait_js(browser, "window.foveate.frameSeq")
    stream = Stream(rig.endpoints["status"])
    try:
        view = browser.find_element("id", "view")
        w, h = view.size["width"], view.size["height"]
        # Click at 20 % / 75 % of the shown image: captured pixel (128, 360) of 640x480.
        ActionChains(browser).move_to_element_with_offset(
            view, round(0.2 * w - w / 2), round(0.75 * h - h / 2)
        ).click().perform()
        sent = wait_js(browser, "window.foveate.lastLookAt")
        assert abs(sent["u_px"] - 0.2 * 640) < 640 / w + 1
        assert abs(sent["v_px"] - 0.75 * 480) < 480 / h + 1
        reply = _reply(browser, sent["id"])
        assert reply["ok"], reply
        res = reply["result"]
        stream.wait(lambda t, m: t == "status" and m["state"] == "SACCADE", 5.0)

        def settled(t: str, m: dict[str, Any]) -> bool:
            tol = math.radians(0.5)
            return bool(
                t == "status"
                and m["state"] == "IDLE"
                and np.allclose(m["theta_rad"], res["q_rad"], atol=tol)
            )

        idle = stream.wait(settled)
        assert idle["paused"] is True
        # First principles: at the new pose the desired point's ray is the clicked pixel's
        # ray at the exposure pose of the frame that was on screen (pinhole: the
        # simulated camera of this config has no distortion).
        goal = np.array(res["goal_rad"])
        f, cx, cy = 225.0, 319.5, 239.5
        x_d = np.array([(idle["desired_px"][0] - cx) / f, (idle["desired_px"][1] - cy) / f])
        c = _R(res["q_exposure_rad"]) @ _R(goal).T @ np.array([x_d[0], x_d[1], 1.0])
        assert np.allclose([f * c[0] / c[2] + cx, f * c[1] / c[2] + cy],
                           [sent["u_px"], sent["v_px"]], atol=1e-6)  # fmt: skip
        # Joints moved by that law: within the servos' resolution of the goal.
        assert np.allclose(idle["theta_rad"], goal, atol=math.radians(0.5))
        time.sleep(0.5)
        assert stream.wait(lambda t, m: t == "status")["state"] == "IDLE"  # holds: paused
        browser.find_element("id", "btn-resume").click()
        stream.wait(lambda t, m: t == "status" and m["state"] in ("SACCADE", "PURSUIT"))
    finally:
        stream.close()


def test_malformed_messages_are_answered_and_nothing_moves(rig, dashboard, browser) -> None:
    browser.get(dashboard)
    wait_js(browser, "window.foveate.connected")
    browser.execute_script("window.foveate.send('dance')")
    r = wait_js(
        browser, "window.foveate.replies.find(r => !r.ok && /unknown command/.test(r.error))"
    )
    assert "dance" in r["error"]
    browser.execute_script("window.foveate.send('look_at', {u_px: 9999, v_px: 5})")
    r = wait_js(browser, "window.foveate.replies.find(r => !r.ok && /outside/.test(r.error))")
    assert "640x480" in r["error"]
    assert browser.execute_script("return window.foveate.connected")


def test_a_servo_fault_shows_the_banner_and_the_fix_clears_it(rig, dashboard, browser) -> None:
    browser.get(dashboard)
    wait_js(browser, "window.foveate.connected && window.foveate.lastState")
    banner = browser.find_element("id", "fault-banner")
    assert not banner.is_displayed()
    rig.fault(2, "overload")
    wait_js(browser, "window.foveate.lastState === 'FAULT'", 15.0)
    wait_js(browser, "!document.getElementById('fault-banner').hidden")
    assert banner.is_displayed()
    assert browser.find_element("id", "fault-text").text
    browser.execute_script("document.getElementById('reboot-id').value = 2")
    browser.find_element("id", "fault-reboot").click()
    wait_js(browser, "document.getElementById('fault-banner').hidden", 15.0)


def test_the_plots_receive_every_status_sample(rig, dashboard, browser) -> None:
    browser.get(dashboard)
    wait_js(browser, "window.foveate.connected && window.foveate.plotPoints > 0")
    stream = Stream(rig.endpoints["status"])
    try:
        stream.wait(lambda t, m: t == "status")
        first = stream.wait(lambda t, m: t == "status")["t_mono_ns"]
        n = 1
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            stream.wait(lambda t, m: t == "status")
            n += 1
        last = stream.last["t_mono_ns"]
    finally:
        stream.close()
    # The page saw each sample of that span (batched by the server, drawn at a bounded
    # rate): it counts the samples whose time lies in [first, last].
    js = f"window.foveate.samplesBetween({first}, {last})"
    got = wait_js(browser, f"{js} >= {n} && {js}", timeout_s=10.0)
    assert got == n
    assert n > 50  # 50 Hz for 3 s
