"""What the dashboard costs the loop, and how fast a state change reaches the page.

One plant process (``foveate sim``) and one daemon (``foveate run``, real clock, 200 Hz) run
throughout. Phases alternate, ``--pairs`` times: *alone* (no dashboard process, no browser)
and *with dashboard* (``foveate dashboard`` and one headless Chromium with three tabs on it,
run as a user's browser: when the bench runs as root, Chromium is started without
CAP_SYS_NICE, which a user's browser does not have either — with it, Chromium raises its
display threads to nice -8, above the loop; ``--browser-sys-nice`` measures that), each
``--phase-s`` long (≥ 10 s, the span of the loop's lateness window); the order inside each
pair alternates too. At the end of each phase the daemon's own ``loop.lateness_p99_us`` and
its CPU time (``/proc/<pid>/stat``) over the phase are read. The ratio is the median over
the pairs of p99(with) / p99(alone).

The change-to-pixels latency: ``pause``/``resume`` are sent from the page; the time from
the daemon's first status message carrying the change (its ``t_mono_ns``, the tick that
published it, on the machine's monotonic clock) until the page shows it (polled through
Selenium every few milliseconds).

Load-insensitive proxies, read over each phase (CPU time from ``/proc``, per cent of one
core): ``browser_cpu_pct`` (every process of the Chromium under chromedriver, summed) and
``browser_cpu_pct_by_type`` (browser, renderer, gpu-process, utility), ``dashboard_cpu_pct``
(the ``foveate dashboard`` process), ``page_renders_per_s`` (the first tab's animation-frame
callbacks per second), ``browser_min_nice`` (the lowest nice value of the browser's threads:
-8 when it could raise its display threads, see ``--browser-sys-nice``),
``daemon_threads_cpu_pct_*`` (each of the daemon's threads by name: ``loop`` is its main
thread) and ``loop_runqueue_wait_pct_*`` (the share of wall time the loop thread spent
runnable but not running, from ``schedstat``: CPU contention) with
``loop_runqueue_wait_us_per_slice_*`` (that wait per time slice), and
``loop_involuntary_switches_per_s_*`` (the loop thread preempted).

``--preview-fps`` and ``--preview-max-width-px`` set the daemon's ``preview.fps`` and
``preview.max_width_px``, to measure what a slower or smaller preview saves the browser.

``--remote-pages`` opens the three pages elsewhere, as it were: ``remote_pages.py`` (three
WebSocket clients in one process that take every message and acknowledge every preview
frame at once, drawing nothing) instead of Chromium, so that the dashboard's cost on this
machine (its server, the preview's encoding, the traffic) is measured without the pages'
rendering, which a browser on another machine does there (``remote_pages_cpu_pct``: the
clients' own CPU, here all the same; no change-to-pixels figure).
``--synthetic-load PCT`` runs neither dashboard nor browser in the *with* phases but
``cpu_load.py``, a process that works through 4 MB of memory in place in 45 bursts a
second for PCT per cent of a core (``synthetic_load_cpu_pct``: what it used): sized as the
browser measured, it tells what this machine does to the loop beside a load of that size
from what the dashboard does. In both variants the ``*_with_dashboard`` keys are the
figures of the *with* phases, with the stand-in in the dashboard's place. The two cannot be
combined.

Last line: one JSON object with the keys ``lateness_p99_us_alone``,
``lateness_p99_us_with_dashboard``, ``lateness_ratio_median``, ``pairs``, ``preview_fps``,
``daemon_cpu_pct_alone``, ``daemon_cpu_pct_with_dashboard``, ``change_to_pixels_ms_median``,
the proxies above, ``ratios`` (each pair's), and the variants' ``remote_pages``,
``remote_pages_cpu_pct``, ``synthetic_load_pct`` and ``synthetic_load_cpu_pct``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import zmq

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "daemon" / "dashboard"))

from conftest import (  # noqa: E402 - the same processes and browser as the browser tests
    Daemon,
    _stop,
    browser_available,
    make_browser,
    start_dashboard,
)


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _schedstat(path: str) -> tuple[float, float, int]:
    """(on-CPU s, runnable-but-waiting s, time slices) of a task, 0 when it is gone."""
    try:
        run_ns, wait_ns, slices = Path(path).read_text().split()[:3]
    except (OSError, ValueError):
        return 0.0, 0.0, 0
    return int(run_ns) / 1e9, int(wait_ns) / 1e9, int(slices)


def _process_cpu_s(pid: int) -> float:
    """On-CPU time of every thread of a process (ns-resolution schedstat), 0 when gone."""
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return 0.0
    return sum(_schedstat(f"/proc/{pid}/task/{t}/schedstat")[0] for t in tids)


def _tasks(pid: int) -> list[str]:
    try:
        return os.listdir(f"/proc/{pid}/task")
    except OSError:
        return []


def _nice(pid: int, tid: str) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()[16])
    except (OSError, ValueError, IndexError):
        return None


def _children(pid: int) -> list[int]:
    """Every descendant of ``pid``."""
    kids: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            ppid = int(Path(f"/proc/{name}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        kids.setdefault(ppid, []).append(int(name))
    out, stack = [], [pid]
    while stack:
        for k in kids.get(stack.pop(), []):
            out.append(k)
            stack.append(k)
    return out


def _chromium_type(pid: int) -> str:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return "gone"
    for arg in cmd.split():
        if arg.startswith("--type="):
            return arg[len("--type=") :]
    return "browser" if "chrom" in cmd.split()[0] else "other"


def _switches(path: str) -> int:
    try:
        for line in Path(path).read_text().splitlines():
            if line.startswith("nonvoluntary_ctxt_switches:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _thread_names(pid: int) -> dict[int, str]:
    """The daemon's Python thread names by native id (``py-spy dump``; {} without it)."""
    if shutil.which("py-spy") is None:
        return {}
    try:
        out = subprocess.run(
            ["py-spy", "dump", "--pid", str(pid)], capture_output=True, text=True, timeout=20
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return {}
    names = {}
    for m in re.finditer(r'^Thread (\d+) \(\w+\): "([^"]+)"', out, re.MULTILINE):
        names[int(m.group(1))] = m.group(2).split("[")[0]
    return names


class _Usage:
    """CPU of the daemon's threads, the dashboard and the browser over one phase."""

    names: dict[int, str] = {}

    def __init__(
        self,
        daemon_pid: int,
        dashboard_pid: int | None,
        driver_pid: int | None,
        stand_in_pid: int | None = None,
    ):
        self.daemon_pid = daemon_pid
        self.dashboard_pid = dashboard_pid
        self.browser = [] if driver_pid is None else _children(driver_pid)
        self.stand_in_pid = stand_in_pid  # the remote pages' or the synthetic load's process
        self.stand_in0 = 0.0 if stand_in_pid is None else _process_cpu_s(stand_in_pid)
        self.t0 = time.monotonic()
        self.threads0 = self._threads()
        self.browser0 = {p: _process_cpu_s(p) for p in self.browser}
        self.dash0 = self._dash()
        self.loop_path = f"/proc/{daemon_pid}/task/{daemon_pid}"
        self.loop0 = _schedstat(f"{self.loop_path}/schedstat")
        self.inv0 = _switches(f"{self.loop_path}/status")

    def _threads(self) -> dict[int, tuple[str, float]]:
        out = {}
        base = f"/proc/{self.daemon_pid}/task"
        for tid in os.listdir(base):
            try:
                comm = Path(f"{base}/{tid}/comm").read_text().strip()
            except OSError:
                continue
            name = "loop" if int(tid) == self.daemon_pid else self.names.get(int(tid), comm)
            out[int(tid)] = (name, _schedstat(f"{base}/{tid}/schedstat")[0])
        return out

    def _dash(self) -> float:
        if self.dashboard_pid is None:
            return 0.0
        return _process_cpu_s(self.dashboard_pid)

    def finish(self) -> dict[str, Any]:
        dt = time.monotonic() - self.t0
        pct = 100.0 / dt
        threads: dict[str, float] = {}
        for tid, (name, cpu) in self._threads().items():
            if tid in self.threads0:
                threads[name] = threads.get(name, 0.0) + (cpu - self.threads0[tid][1]) * pct
        by_type: dict[str, float] = {}
        for p, c0 in self.browser0.items():
            c1 = _process_cpu_s(p)
            if c1:
                kind = _chromium_type(p)
                by_type[kind] = by_type.get(kind, 0.0) + (c1 - c0) * pct
        nices = [_nice(p, t) for p in self.browser0 for t in _tasks(p)]
        run1, wait1, slices1 = _schedstat(f"{self.loop_path}/schedstat")
        run0, wait0, slices0 = self.loop0
        return {
            "threads": {k: round(v, 2) for k, v in sorted(threads.items()) if v >= 0.05},
            "browser": round(sum(by_type.values()), 1),
            "browser_min_nice": min((n for n in nices if n is not None), default=None),
            "browser_by_type": {k: round(v, 1) for k, v in sorted(by_type.items())},
            "dashboard": round((self._dash() - self.dash0) * pct, 1),
            "stand_in": (
                None
                if self.stand_in_pid is None
                else round((_process_cpu_s(self.stand_in_pid) - self.stand_in0) * pct, 1)
            ),
            "loop_wait_pct": round((wait1 - wait0) * pct, 2),
            "loop_wait_us_per_slice": round(1e6 * (wait1 - wait0) / max(1, slices1 - slices0), 1),
            "loop_involuntary_per_s": round(
                (_switches(f"{self.loop_path}/status") - self.inv0) / dt, 1
            ),
        }


def _latest_status(sub: zmq.Socket[Any], timeout_s: float = 3.0) -> dict[str, Any]:
    last: dict[str, Any] = {}
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if sub.poll(100):
            last = json.loads(sub.recv_multipart()[1])
            while sub.poll(0):
                last = json.loads(sub.recv_multipart()[1])
            return last
    raise RuntimeError("no status from the daemon")


def _phase(
    d: Daemon,
    sub: zmq.Socket[Any],
    phase_s: float,
    dashboard_pid: int | None = None,
    driver_pid: int | None = None,
    stand_in_pid: int | None = None,
) -> tuple[float, float, dict[str, Any]]:
    assert d.proc is not None
    _latest_status(sub)
    usage = _Usage(d.proc.pid, dashboard_pid, driver_pid, stand_in_pid)
    c0, t0 = _cpu_s(d.proc.pid), time.monotonic()
    time.sleep(phase_s)
    c1, t1 = _cpu_s(d.proc.pid), time.monotonic()
    use = usage.finish()
    p99 = float(_latest_status(sub)["loop"]["lateness_p99_us"])
    return p99, 100.0 * (c1 - c0) / (t1 - t0), use


def _open_dashboard(d: Daemon, tmp: Path, sys_nice: bool) -> tuple[Any, Any, str]:
    proc, url = start_dashboard(d.endpoints)
    drv = make_browser(tmp, sys_nice=sys_nice)
    drv.get(url)
    for _ in range(2):
        drv.switch_to.new_window("tab")
        drv.get(url)
    drv.switch_to.window(drv.window_handles[0])
    return proc, drv, url


def _start_stand_in(script: str, *args: str) -> subprocess.Popen[str]:
    """One of the stand-ins (``remote_pages.py``, ``cpu_load.py``), once it says ``ready``."""
    child = subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name(script)), *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None
    if child.stdout.readline().strip() != "ready":
        _end(child)
        raise RuntimeError(f"{script} did not get ready")
    return child


def _open_remote_pages(d: Daemon) -> tuple[Any, subprocess.Popen[str]]:
    """The dashboard with three pages that render elsewhere (``remote_pages.py``)."""
    proc, url = start_dashboard(d.endpoints)
    try:
        return proc, _start_stand_in("remote_pages.py", url, "--pages", "3")
    except RuntimeError:
        _stop(proc)
        raise


def _page_frames(pages: subprocess.Popen[str]) -> list[int]:
    """The frames each remote page has taken so far."""
    assert pages.stdin is not None and pages.stdout is not None
    pages.stdin.write("count\n")
    pages.stdin.flush()
    line = pages.stdout.readline()
    if not line:
        raise RuntimeError("the remote pages stopped")
    return list(json.loads(line)["frames"])


def _end(child: subprocess.Popen[str]) -> None:
    """End a stand-in (its standard input closed, then killed if it does not go)."""
    try:
        child.communicate(input="", timeout=10)
    except (subprocess.TimeoutExpired, OSError, ValueError):
        child.kill()
        child.wait()


def _wait_js(drv: Any, expr: str, timeout_s: float = 10.0) -> float:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if drv.execute_script(f"return !!({expr});"):
            return time.monotonic()
        time.sleep(0.002)
    raise RuntimeError(f"timed out waiting for {expr}")


def _change_to_pixels_ms(drv: Any, sub: zmq.Socket[Any], n: int) -> list[float]:
    out = []
    _wait_js(drv, "window.foveate.connected && window.foveate.lastState")
    for i in range(n):
        paused = i % 2 == 0
        while sub.poll(0):
            sub.recv_multipart()
        drv.execute_script(f"window.foveate.send('{'pause' if paused else 'resume'}')")
        flag = "!document.getElementById('paused-flag').hidden"
        t_page = _wait_js(drv, flag if paused else f"!({flag})")
        t_pub = None
        while sub.poll(1000):
            msg = json.loads(sub.recv_multipart()[1])
            if msg.get("paused") is paused:
                t_pub = msg["t_mono_ns"] / 1e9
                break
        if t_pub is not None:
            out.append((t_page - t_pub) * 1e3)
        time.sleep(0.3)
    drv.execute_script("window.foveate.send('resume')")
    return out


def _median(phases: list[tuple[float, float, dict[str, Any]]], key: str) -> float:
    return round(statistics.median(p[2][key] for p in phases), 2)


def _median_dict(phases: list[tuple[float, float, dict[str, Any]]], key: str) -> dict[str, float]:
    names = sorted({n for p in phases for n in p[2][key]})
    return {n: round(statistics.median(p[2][key].get(n, 0.0) for p in phases), 2) for n in names}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--phase-s", type=float, default=10.0)
    ap.add_argument("--changes", type=int, default=20)
    ap.add_argument(
        "--sched-fifo",
        type=int,
        default=0,
        metavar="PRIO",
        help="loop.sched_fifo_priority of the daemon (needs root or CAP_SYS_NICE)",
    )
    ap.add_argument(
        "--browser-sys-nice",
        action="store_true",
        help="let Chromium keep CAP_SYS_NICE when run as root: it then raises its display "
        "threads to nice -8, above the loop (a user's browser cannot)",
    )
    stand_in = ap.add_mutually_exclusive_group()
    stand_in.add_argument(
        "--remote-pages",
        action="store_true",
        help="the three pages render elsewhere: WebSocket clients that take and acknowledge "
        "every frame (remote_pages.py) instead of Chromium, so that what the dashboard costs "
        "this machine is measured without the pages' rendering (no change-to-pixels figure)",
    )
    stand_in.add_argument(
        "--synthetic-load",
        type=float,
        default=None,
        metavar="PCT",
        help="instead of the dashboard and its browser, a process that is neither "
        "(cpu_load.py: bursts over a few MB of memory, 45 a second) using PCT per cent of a "
        "core: what the loop's lateness does beside any load of that size here",
    )
    ap.add_argument(
        "--preview-fps",
        type=float,
        default=None,
        metavar="HZ",
        help="preview.fps of the daemon (default: the config's)",
    )
    ap.add_argument(
        "--preview-max-width-px",
        type=int,
        default=None,
        metavar="PX",
        help="preview.max_width_px of the daemon (default: the config's): what a smaller "
        "preview saves the browser",
    )
    ap.add_argument(
        "--slice-us",
        type=float,
        default=None,
        metavar="US",
        help="loop.sched_slice_us of the daemon (default: the config's)",
    )
    ap.add_argument(
        "--wake-on-detection",
        choices=("true", "false"),
        default=None,
        help="loop.wake_on_detection of the daemon (default: the config's)",
    )
    args = ap.parse_args()
    if args.synthetic_load is not None and not 0 < args.synthetic_load <= 100:
        ap.error(f"--synthetic-load {args.synthetic_load}: a share of one core, in (0, 100]")
    stand_in_only = args.remote_pages or args.synthetic_load is not None
    why = None if stand_in_only else browser_available()
    if why is not None:
        print(f"bench_dashboard: no browser ({why}); apt-get install chromium chromium-driver")
        return 1
    tmp = Path(tempfile.mkdtemp(prefix="foveate-bench-dash-"))
    extra = ""  # after the [preview] endpoint of the test daemon's config
    if args.preview_fps is not None:
        extra += f"fps = {args.preview_fps}\n"
    if args.preview_max_width_px is not None:
        extra += f"max_width_px = {args.preview_max_width_px}\n"
    extra += f"[loop]\nsched_fifo_priority = {args.sched_fifo}\n"
    if args.slice_us is not None:
        extra += f"sched_slice_us = {args.slice_us}\n"
    if args.wake_on_detection is not None:
        extra += f"wake_on_detection = {args.wake_on_detection}\n"
    d = Daemon(tmp, extra)
    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, b"status")
    alone: list[tuple[float, float, dict[str, Any]]] = []
    withd: list[tuple[float, float, dict[str, Any]]] = []
    fps: list[float] = []
    changes: list[float] = []
    try:
        d.start_sim()
        d.start()
        sub.connect(d.endpoints["status"])
        _latest_status(sub, 30.0)
        time.sleep(2.0)
        _Usage.names = _thread_names(d.proc.pid)
        for k in range(args.pairs):
            order = ("alone", "with") if k % 2 == 0 else ("with", "alone")
            for which in order:
                if which == "alone":
                    alone.append(_phase(d, sub, args.phase_s))
                    print(f"pair {k}: alone p99 {alone[-1][0]:.0f} us cpu {alone[-1][1]:.0f} %"
                          f" {json.dumps(alone[-1][2])}")  # fmt: skip
                    continue
                if args.synthetic_load is not None:
                    load = _start_stand_in("cpu_load.py", "--pct", str(args.synthetic_load))
                    try:
                        withd.append(_phase(d, sub, args.phase_s, None, None, load.pid))
                    finally:
                        _end(load)
                    print(f"pair {k}: load  p99 {withd[-1][0]:.0f} us cpu {withd[-1][1]:.0f} %"
                          f" {json.dumps(withd[-1][2])}")  # fmt: skip
                    continue
                if args.remote_pages:
                    proc, pages = _open_remote_pages(d)
                    try:
                        n0, t0 = _page_frames(pages), time.monotonic()
                        withd.append(_phase(d, sub, args.phase_s, proc.pid, None, pages.pid))
                        n1, t1 = _page_frames(pages), time.monotonic()
                        taken = [b - a for a, b in zip(n0, n1, strict=True)]
                        fps.append(statistics.median(taken) / (t1 - t0))
                    finally:
                        _end(pages)
                        _stop(proc)
                    print(f"pair {k}: with  p99 {withd[-1][0]:.0f} us cpu {withd[-1][1]:.0f} %"
                          f" preview {fps[-1]:.1f} fps {json.dumps(withd[-1][2])}")  # fmt: skip
                    continue
                proc, drv, _url = _open_dashboard(d, tmp / f"chromium-{k}", args.browser_sys_nice)
                try:
                    _wait_js(drv, "window.foveate.frameSeq")
                    js = "return [window.foveate.frames, window.foveate.renders]"
                    (f0, r0), t0 = drv.execute_script(js), time.monotonic()
                    withd.append(_phase(d, sub, args.phase_s, proc.pid, drv.service.process.pid))
                    (f1, r1), t1 = drv.execute_script(js), time.monotonic()
                    fps.append((f1 - f0) / (t1 - t0))
                    if r0 is not None and r1 is not None:
                        withd[-1][2]["renders_per_s"] = round((r1 - r0) / (t1 - t0), 1)
                    if k == 0:
                        changes = _change_to_pixels_ms(drv, sub, args.changes)
                finally:
                    drv.quit()
                    _stop(proc)
                print(f"pair {k}: with  p99 {withd[-1][0]:.0f} us cpu {withd[-1][1]:.0f} %"
                      f" preview {fps[-1]:.1f} fps {json.dumps(withd[-1][2])}")  # fmt: skip
    finally:
        sub.close(linger=0)
        ctx.term()
        d.stop()
    ratios = [w[0] / a[0] for a, w in zip(alone, withd, strict=True) if a[0] > 0]
    result = {
        "lateness_p99_us_alone": round(statistics.median(a[0] for a in alone), 1),
        "lateness_p99_us_with_dashboard": round(statistics.median(w[0] for w in withd), 1),
        "lateness_ratio_median": round(statistics.median(ratios), 3),
        "pairs": len(ratios),
        "preview_fps": round(statistics.median(fps), 2) if fps else None,
        "daemon_cpu_pct_alone": round(statistics.median(a[1] for a in alone), 1),
        "daemon_cpu_pct_with_dashboard": round(statistics.median(w[1] for w in withd), 1),
        "change_to_pixels_ms_median": round(statistics.median(changes), 1) if changes else None,
        "sched_fifo_priority": args.sched_fifo,
        "sched_slice_us": args.slice_us,
        "wake_on_detection": args.wake_on_detection,
        "preview_max_width_px": args.preview_max_width_px,
        "preview_fps_config": args.preview_fps,
        "ratios": [round(r, 3) for r in ratios],
        "browser_sys_nice": args.browser_sys_nice,
        "remote_pages": args.remote_pages,
        "remote_pages_cpu_pct": _median(withd, "stand_in") if args.remote_pages else None,
        "synthetic_load_pct": args.synthetic_load,
        "synthetic_load_cpu_pct": (
            _median(withd, "stand_in") if args.synthetic_load is not None else None
        ),
        "browser_min_nice": min(
            (w[2]["browser_min_nice"] for w in withd if w[2]["browser_min_nice"] is not None),
            default=None,
        ),
        "browser_cpu_pct": _median(withd, "browser"),
        "browser_cpu_pct_by_type": _median_dict(withd, "browser_by_type"),
        "dashboard_cpu_pct": _median(withd, "dashboard"),
        "page_renders_per_s": (
            _median(withd, "renders_per_s") if all("renders_per_s" in w[2] for w in withd) else None
        ),
        "daemon_threads_cpu_pct_alone": _median_dict(alone, "threads"),
        "daemon_threads_cpu_pct_with_dashboard": _median_dict(withd, "threads"),
        "loop_runqueue_wait_pct_alone": _median(alone, "loop_wait_pct"),
        "loop_runqueue_wait_pct_with_dashboard": _median(withd, "loop_wait_pct"),
        "loop_runqueue_wait_us_per_slice_alone": _median(alone, "loop_wait_us_per_slice"),
        "loop_runqueue_wait_us_per_slice_with_dashboard": _median(withd, "loop_wait_us_per_slice"),
        "loop_involuntary_switches_per_s_alone": _median(alone, "loop_involuntary_per_s"),
        "loop_involuntary_switches_per_s_with_dashboard": _median(withd, "loop_involuntary_per_s"),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
