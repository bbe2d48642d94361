"""Nobody else drives the rover (issue #8, part 2), over real sockets.

The server listens on loopback unless told otherwise, and a connection that
carries an ``Origin`` header (a browser page) is refused unless it comes
from the server's own origin. The Unity client sends no ``Origin``.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest
import websocket

import rover_drive
from conftest import REPO, free_port
from safeguards.server_guard import origin_allowed
from test_rover_drive import ServerProcess, UnityLikeClient, corridor_frame, jpeg_b64, telemetry


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("origin")
    grey = np.zeros((200, 200), np.uint8)
    grey[60:140, 60:140] = 255
    cv2.imwrite(str(cwd / "map_bw.png"), grey)
    proc = ServerProcess(ground_truth=cwd / "map_bw.png", cwd=cwd)
    yield proc
    proc.stop()


def _drives(ws: websocket.WebSocket) -> bool:
    """Whether this connection is driven: connect-time command, then an answer."""
    client = UnityLikeClient.__new__(UnityLikeClient)
    client.ws = ws
    assert ws.recv().startswith("0{")
    client.next_event()
    client.send_event("telemetry", telemetry(jpeg_b64(corridor_frame())))
    name, data = client.next_event()
    ws.close()
    return name == "data" and float(data["throttle"]) > 0


def test_no_origin_is_accepted(server):
    ws = websocket.create_connection(server.url, timeout=10, suppress_origin=True)
    assert _drives(ws)


def test_same_origin_is_accepted(server):
    for origin in (f"http://127.0.0.1:{server.port}", f"http://localhost:{server.port}"):
        host = origin.split("//")[1]
        ws = websocket.create_connection(server.url, timeout=10, origin=origin, host=host)
        assert _drives(ws), origin


@pytest.mark.parametrize("origin, host", [
    ("http://evil.example", None),  # another site
    ("null", None),  # a sandboxed frame or a file:// page
    ("http://127.0.0.1:1", None),  # another port is another origin
    ("https://127.0.0.1:{port}", None),  # another scheme
    ("http://evil.example:{port}", "evil.example:{port}"),  # DNS rebinding
])
def test_other_origins_are_refused(server, origin, host):
    origin = origin.format(port=server.port)
    kwargs = {"host": host.format(port=server.port)} if host else {}
    with pytest.raises(websocket.WebSocketBadStatusException) as refused:
        websocket.create_connection(server.url, timeout=10, origin=origin, **kwargs)
    assert refused.value.status_code == 403
    # the long-polling transport is refused too
    request = urllib.request.Request(
        f"http://127.0.0.1:{server.port}/socket.io/?EIO=4&transport=polling",
        headers={"Origin": origin, **({"Host": kwargs["host"]} if kwargs else {})})
    with pytest.raises(urllib.error.HTTPError) as http:
        urllib.request.urlopen(request, timeout=10)
    assert http.value.code == 403
    assert f"Origin {origin!r}" in server.log()
    assert "Traceback" not in server.log()


def test_origin_rule():
    base = {"HTTP_HOST": "127.0.0.1:4567", "wsgi.url_scheme": "http"}
    assert origin_allowed(base)
    assert origin_allowed({**base, "HTTP_ORIGIN": "http://127.0.0.1:4567"})
    assert origin_allowed({**base, "HTTP_ORIGIN": "HTTP://127.0.0.1:4567"})
    assert origin_allowed({"HTTP_HOST": "[::1]:4567", "HTTP_ORIGIN": "http://[::1]:4567"})
    assert origin_allowed({"HTTP_HOST": "192.168.1.5:4567", "HTTP_ORIGIN": "http://192.168.1.5:4567"})
    for bad in ("", "null", "http://127.0.0.1", "http://127.0.0.1:4567/x", "ws://127.0.0.1:4567"):
        assert not origin_allowed({**base, "HTTP_ORIGIN": bad}), bad
    assert not origin_allowed({"HTTP_HOST": "rover.example:4567",
                               "HTTP_ORIGIN": "http://rover.example:4567"})
    assert not origin_allowed({"HTTP_ORIGIN": "http://127.0.0.1:4567"})  # no Host


def _listening_addresses(port: int) -> set[str]:
    """Local addresses with a socket listening on ``port`` (from /proc/net/tcp*)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:  # LISTEN
                if len(address) == 8:
                    found.add(".".join(str(int(address[i:i + 2], 16)) for i in (6, 4, 2, 0)))
                else:
                    found.add(address)
    return found


def test_listens_on_loopback_by_default(tmp_path):
    assert rover_drive.build_parser().parse_args([]).host == "127.0.0.1"
    assert "0.0.0.0" in rover_drive.build_parser().format_help()
    port = free_port()
    proc = subprocess.Popen([sys.executable, str(REPO / "rover_drive.py"), "--port", str(port)],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})
    try:
        deadline = time.monotonic() + 30
        while not _listening_addresses(port):
            assert proc.poll() is None and time.monotonic() < deadline, "server did not start"
            time.sleep(0.1)
        assert _listening_addresses(port) == {"127.0.0.1"}
    finally:
        proc.terminate()
        proc.wait(20)
