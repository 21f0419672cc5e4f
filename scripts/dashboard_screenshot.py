"""Save ``docs/figures/dashboard.png``: the dashboard tracking the simulated ball.

Runs the plant, the daemon and the dashboard as the browser tests do, opens the page in
headless Chromium, waits for pursuit and 30 s of plots... or ``--settle-s``, and saves
the screenshot.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "daemon" / "dashboard"))

from conftest import Daemon, _stop, make_browser, start_dashboard, wait_js  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures" / "dashboard.png"))
    ap.add_argument("--settle-s", type=float, default=15.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="foveate-shot-"))
    d = Daemon(tmp)
    try:
        d.start_sim()
        d.start()
        proc, url = start_dashboard(d.endpoints)
        drv = make_browser(tmp / "chromium")
        try:
            drv.set_window_size(1300, 1050)
            drv.get(url)
            wait_js(drv, "window.foveate.lastState === 'PURSUIT' && window.foveate.frameSeq", 60)
            time.sleep(args.settle_s)
            drv.save_screenshot(args.out)
        finally:
            drv.quit()
            _stop(proc)
    finally:
        d.stop()
        shutil.rmtree(tmp, ignore_errors=True)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
