"""The README's picture of the live view: ``docs/liveview.png``.

Runs a headless explorer mission with ``--view`` (``rover_drive.py --sim``), lets it drive for
``--after`` simulated seconds, opens the page in a headless Chromium (Debian's ``chromium``)
and saves a screenshot of it.

Usage: ``python tools/make_liveview_screenshot.py [--after 240] [--seed 1] [--out docs/liveview.png]``
"""
from __future__ import annotations

import argparse
import json
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from liveview.devtools import find_chromium, open_page  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--after", type=float, default=240.0,
                        help="simulated seconds of driving before the screenshot (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=1, help="mission seed (default: %(default)s)")
    parser.add_argument("--autopilot", default="explorer", choices=["report", "explorer"],
                        help="the autopilot that drives (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "liveview.png",
                        help="where to write the PNG (default: %(default)s)")
    args = parser.parse_args()
    chromium = find_chromium()
    if chromium is None:
        parser.error("needs Debian's chromium (apt-get install chromium)")
    port, devtools = free_port(), free_port()
    with tempfile.TemporaryDirectory() as tmp:
        mission = subprocess.Popen(
            [sys.executable, str(REPO / "rover_drive.py"), "--sim", "--no-progress", "--view",
             "--view-port", str(port), "--autopilot", args.autopilot, "--seed", str(args.seed),
             "--duration", str(args.after + 600), "--snapshots", tmp],
            cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        browser = profile = None
        try:
            deadline = time.monotonic() + 1200
            while True:  # the view's state carries the telemetry count: 3 per simulated frame
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=5) as r:
                        state = json.loads(r.read())
                    if state.get("rover") and state["telemetries"] >= 3 * 30 * args.after:
                        break
                except OSError:
                    pass
                if time.monotonic() > deadline or mission.poll() is not None:
                    raise RuntimeError("the mission ended or stalled before the screenshot")
                time.sleep(0.5)
            browser, tools, profile = open_page(chromium, f"http://127.0.0.1:{port}/", devtools,
                                                size=(1280, 760))
            time.sleep(2.0)  # a few polls: images, track and map drawn
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_bytes(tools.screenshot())
            tools.close()
        finally:
            if browser is not None:
                browser.terminate()
                browser.wait(20)
            if profile is not None:
                shutil.rmtree(profile, ignore_errors=True)
            mission.terminate()
            mission.wait(30)
    print(f"{args.out}: the live view after {args.after:.0f} simulated s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
