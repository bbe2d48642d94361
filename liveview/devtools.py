"""A minimal Chrome DevTools Protocol client, to drive the live view in a headless Chromium.

Used by ``tests/test_liveview.py`` (the page in a real browser) and
``tools/make_liveview_screenshot.py`` (the README's picture). It speaks the protocol over the
page's websocket with ``websocket-client`` (already a dependency).
"""
from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from typing import Any

__all__ = ["DevTools", "find_chromium", "open_page"]


def find_chromium() -> str | None:
    """The path of Debian's ``chromium`` (or ``chromium-browser``), or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


class DevTools:
    """One page's DevTools websocket: ``call(method, **params)`` and ``evaluate(js)``."""

    def __init__(self, ws_url: str, timeout: float = 30.0) -> None:
        import websocket

        self.ws = websocket.create_connection(ws_url, timeout=timeout, suppress_origin=True)
        self.next_id = 0

    def call(self, method: str, **params: Any) -> dict:
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv())
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (JSON-serialisable)."""
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result["result"].get("value")

    def screenshot(self) -> bytes:
        """A PNG of the page as it is now."""
        import base64

        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        self.ws.close()


def open_page(chromium: str, url: str, devtools_port: int, size: tuple[int, int] = (1280, 800),
              timeout: float = 60.0) -> tuple[subprocess.Popen, DevTools, str]:
    """Start a headless Chromium on ``url``; returns (process, DevTools of the page, profile dir).

    The caller terminates the process and removes the profile directory.
    """
    profile = tempfile.mkdtemp(prefix="chromium-")
    browser = subprocess.Popen(
        [chromium, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-extensions", f"--user-data-dir={profile}",
         f"--remote-debugging-port={devtools_port}", f"--window-size={size[0]},{size[1]}", url],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{devtools_port}/json", timeout=5) as r:
                targets = json.loads(r.read())
            page = next((t for t in targets if t.get("type") == "page"), None)
            if page is not None:
                return browser, DevTools(page["webSocketDebuggerUrl"]), profile
        except OSError:
            pass
        if time.monotonic() > deadline or browser.poll() is not None:
            browser.kill()
            shutil.rmtree(profile, ignore_errors=True)
            raise RuntimeError("chromium did not open the page")
        time.sleep(0.3)
