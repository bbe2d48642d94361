"""The live browser view (``--view``): its API during a mission, a browser that never reads,
and the page in a real headless Chromium (Debian's ``chromium``, installed by ``.ci/run``).

The browser test drives the page through the Chrome DevTools Protocol over a websocket
(``websocket-client``, already a dependency): it checks that the camera, vision and map images
load and that the figures change while a short mission runs, and saves a screenshot as a test
artifact (``$ROVER_TEST_ARTIFACTS``, default ``test-artifacts/``).
"""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import REPO, free_port
from liveview.devtools import find_chromium, open_page

ARTIFACTS = Path(os.environ.get("ROVER_TEST_ARTIFACTS", REPO / "test-artifacts"))
CHROMIUM = find_chromium()


def get(url: str, timeout: float = 5.0) -> bytes:
    with urllib.request.urlopen(url, timeout=timeout) as response:
        return response.read()


def wait_for_state(base: str, seq_above: int = 0, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        try:
            state = json.loads(get(base + "api/state"))
            if state.get("rover") and state["seq"] > seq_above:
                return state
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise AssertionError(f"no live state from {base} within {timeout} s")
        time.sleep(0.2)


def start_mission(tmp_path: Path, view_port: int, duration: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(REPO / "rover_drive.py"), "--sim", "--no-progress", "--view",
         "--view-port", str(view_port), "--duration", str(duration), "--seed", "1",
         "--snapshots", str(tmp_path / "snap"), "--report", str(tmp_path / "report.json")],
        cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_view_api_and_a_browser_that_never_reads(tmp_path):
    """Images and figures are served while the mission runs; sockets that request and never
    read do not slow or stall it: the mission still completes all its frames."""
    port = free_port()
    proc = start_mission(tmp_path, port, duration=20)
    base = f"http://127.0.0.1:{port}/"
    stalled = []
    try:
        first = wait_for_state(base)
        for _ in range(5):  # clients that ask and then never read their answers
            s = socket.create_connection(("127.0.0.1", port))
            s.sendall(b"GET /api/map.png HTTP/1.1\r\nHost: x\r\n\r\n" * 50)
            stalled.append(s)
        for headers in ({"Host": "rebound.example:80"}, {"Origin": "http://evil.example"}):
            request = urllib.request.Request(base + "api/state", headers=headers)
            with pytest.raises(urllib.error.HTTPError) as refused:
                urllib.request.urlopen(request, timeout=5)
            assert refused.value.code == 403
        html = get(base).decode()
        assert "/static/view.js" in html and "<canvas" in html
        assert b"fetch(" in get(base + "static/view.js")  # served by the project, no CDN
        assert "http" not in html.replace("http-equiv", "")
        camera = cv2.imdecode(np.frombuffer(get(base + "api/camera.jpg"), np.uint8), cv2.IMREAD_COLOR)
        vision = cv2.imdecode(np.frombuffer(get(base + "api/vision.jpg"), np.uint8), cv2.IMREAD_COLOR)
        worldmap = cv2.imdecode(np.frombuffer(get(base + "api/map.png"), np.uint8), cv2.IMREAD_COLOR)
        assert camera.shape == vision.shape == (160, 320, 3) and worldmap.shape == (200, 200, 3)
        later = wait_for_state(base, seq_above=first["seq"] + 30)
        assert later["telemetries"] > first["telemetries"] and later["track_len"] >= first["track_len"]
        assert set(later) >= {"time", "mapped", "fidelity", "located", "collected", "mode", "speed",
                              "throttle", "brake", "steer", "fps", "pose", "track", "samples"}
        assert proc.wait(300) == 0, proc.stderr.read()[-2000:]
    finally:
        for s in stalled:
            s.close()
        stop(proc)
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["frames"] == 600 and report["completed"]


@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("CI"),
                    reason="chromium not installed (apt-get install chromium; .ci/run does)")
def test_page_in_a_real_browser(tmp_path):
    assert CHROMIUM, "CI must have Debian's chromium (installed by .ci/run)"
    port, devtools_port = free_port(), free_port()
    proc = start_mission(tmp_path, port, duration=120)
    browser = profile = None
    try:
        wait_for_state(f"http://127.0.0.1:{port}/")
        browser, tools, profile = open_page(CHROMIUM, f"http://127.0.0.1:{port}/", devtools_port)
        try:
            def figures() -> dict:
                return tools.evaluate("""({
                    time: document.getElementById('time').textContent,
                    telemetries: document.getElementById('telemetries').textContent,
                    mapped: document.getElementById('mapped').textContent,
                    camera: document.getElementById('camera').naturalWidth,
                    vision: document.getElementById('vision').naturalWidth,
                    map: mapImage.naturalWidth,
                    rover: document.getElementById('rover').textContent})""")

            deadline = time.monotonic() + 60
            first = figures()
            while not (first and first["camera"] and first["vision"] and first["map"]):
                assert time.monotonic() < deadline, f"images did not load: {first}"
                time.sleep(0.3)
                first = figures()
            assert first["camera"] == first["vision"] == 320 and first["map"] == 200
            time.sleep(2.0)
            second = figures()
            assert second["telemetries"] != first["telemetries"], (first, second)
            assert second["rover"] == "rover"
            # the canvas shows the map (not just black)
            lit = tools.evaluate("""(() => { const c = document.getElementById('map');
                const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
                let n = 0; for (let i = 0; i < d.length; i += 4) if (d[i] + d[i+1] + d[i+2] > 60) n++;
                return n; })()""")
            assert lit > 500
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            (ARTIFACTS / "liveview.png").write_bytes(tools.screenshot())
        finally:
            tools.close()
    finally:
        if browser is not None:
            browser.terminate()
            browser.wait(20)
        stop(proc)
        if profile is not None:
            shutil.rmtree(profile, ignore_errors=True)
