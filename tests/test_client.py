"""Tests for roversim.client.SimClient against a minimal Engine.IO 4 websocket server written here
with the standard library (socket + RFC 6455 handshake/frames), so every byte the client sends
can be checked."""
from __future__ import annotations

import base64
import hashlib
import json
import socket
import struct
import threading
import time
from typing import Callable

import pytest

from roversim.client import SimClient
from roversim.simulator import RoverSim
from roversim.world import World

GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"


class MiniEngineIOServer:
    """One-connection websocket server speaking Engine.IO 4 text frames.

    ``reply(n, packet)`` is called for every text frame received (n = index of telemetry
    received so far, 1-based) and returns a list of frames to send back.
    """

    def __init__(self, reply: Callable[[int, str], list[str]], on_open: list[str] | None = None,
                 send_open_packet: bool = True, ping_after: int | None = None) -> None:
        self.reply = reply
        self.on_open = on_open or []
        self.send_open_packet = send_open_packet
        self.ping_after = ping_after
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(1)
        self.port = self.sock.getsockname()[1]
        self.request_line = ""
        self.received: list[str] = []
        self.telemetry = 0
        self.pong_received = False
        self.errors: list[BaseException] = []
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    # --- frame codec
    @staticmethod
    def _send_frame(conn: socket.socket, text: str, opcode: int = 1) -> None:
        data = text.encode()
        n = len(data)
        head = bytes([0x80 | opcode])
        if n < 126:
            head += bytes([n])
        elif n < 65536:
            head += bytes([126]) + struct.pack("!H", n)
        else:
            head += bytes([127]) + struct.pack("!Q", n)
        conn.sendall(head + data)

    @staticmethod
    def _recv_exact(conn: socket.socket, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = conn.recv(n - len(buf))
            if not chunk:
                raise ConnectionError("closed")
            buf += chunk
        return buf

    def _recv_frame(self, conn: socket.socket) -> tuple[int, bytes]:
        b1, b2 = self._recv_exact(conn, 2)
        opcode = b1 & 0x0F
        assert b2 & 0x80, "client frames must be masked"
        n = b2 & 0x7F
        if n == 126:
            n = struct.unpack("!H", self._recv_exact(conn, 2))[0]
        elif n == 127:
            n = struct.unpack("!Q", self._recv_exact(conn, 8))[0]
        mask = self._recv_exact(conn, 4)
        payload = bytearray(self._recv_exact(conn, n))
        for i in range(n):
            payload[i] ^= mask[i % 4]
        return opcode, bytes(payload)

    def _serve(self) -> None:
        try:
            conn, _ = self.sock.accept()
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.conn = conn
            req = b""
            while b"\r\n\r\n" not in req:
                req += conn.recv(4096)
            lines = req.decode().split("\r\n")
            self.request_line = lines[0]
            headers = {k.strip().lower(): v.strip() for k, v in (l.split(":", 1) for l in lines[1:] if ":" in l)}
            accept = base64.b64encode(hashlib.sha1((headers["sec-websocket-key"] + GUID).encode()).digest()).decode()
            conn.sendall((
                "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                f"Sec-WebSocket-Accept: {accept}\r\n\r\n").encode())
            if self.send_open_packet:
                self._send_frame(conn, '0{"sid":"abc","upgrades":[],"pingInterval":25000,"pingTimeout":20000,"maxPayload":1000000}')
            for f in self.on_open:
                self._send_frame(conn, f)
            while True:
                opcode, payload = self._recv_frame(conn)
                if opcode == 8:
                    self._send_frame(conn, "", opcode=8)
                    return
                if opcode != 1:
                    continue
                text = payload.decode()
                self.received.append(text)
                if text == "3":
                    self.pong_received = True
                    continue
                if text.startswith('42["telemetry"'):
                    self.telemetry += 1
                    if self.ping_after is not None and self.telemetry == self.ping_after:
                        self._send_frame(conn, "2")
                for f in self.reply(self.telemetry, text):
                    self._send_frame(conn, f)
        except (ConnectionError, OSError):
            pass
        except BaseException as exc:  # pragma: no cover - surfaced by the tests
            self.errors.append(exc)

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:
            pass
        self.sock.close()


DATA = '42["data",{"throttle":"1","brake":"0","steering_angle":"0"}]'


def echo_reply(n: int, text: str) -> list[str]:
    return [DATA] if text.startswith('42["telemetry"') else []


@pytest.fixture(scope="module")
def world() -> World:
    return World.default()


def make_client(world: World, port: int, **kw) -> SimClient:
    sim = RoverSim(world, fps=30, renderer=kw.pop("renderer", False))
    sim.reset(seed=1, yaw=0.0)
    kw.setdefault("connect_timeout", 5.0)
    kw.setdefault("stall_timeout", 1.0)
    kw.setdefault("connect_grace", 0.2)
    return SimClient(sim, "127.0.0.1", port, **kw)


def telemetry_frames(server: MiniEngineIOServer) -> list[dict]:
    out = []
    for t in server.received:
        if t.startswith('42["telemetry",'):
            out.append(json.loads(t[2:])[1])
    return out


def test_url_no_connect_packet_two_open_telemetries_and_lockstep(world):
    server = MiniEngineIOServer(echo_reply)
    client = make_client(world, server.port, connect_events=0)
    rep = client.run(1.0)
    server.close()
    assert not server.errors
    assert server.request_line == "GET /socket.io/?EIO=4&transport=websocket HTTP/1.1"
    assert not any(t.startswith("40") for t in server.received)
    tels = telemetry_frames(server)
    # 2 telemetries of frame 0 (open twice), then 2 chains: 2 telemetries per frame for 30 frames
    assert tels[0] == tels[1]
    assert tels[0]["throttle"] == "0.0000" and tels[0]["speed"] == "0.0000"
    assert rep["completed"] and rep["frames"] == 30
    assert rep["telemetries_sent"] == 2 + 2 * 30 == len(tels)
    assert rep["replies"] == rep["telemetries_sent"] - 2 or rep["replies"] == rep["telemetries_sent"]
    assert tels[2]["throttle"] == "1.0000"  # the reply's command shows in the next frame
    assert float(tels[-1]["speed"]) > 0.5
    assert all(t.startswith('42["telemetry",{"steering_angle":"') for t in server.received if t.startswith("42"))


def test_connect_time_data_gives_three_chains(world):
    server = MiniEngineIOServer(echo_reply, on_open=[DATA, '42["get_samples"]'])
    client = make_client(world, server.port, connect_events=1)
    rep = client.run(0.5)
    server.close()
    assert rep["completed"] and rep["frames"] == 15
    assert rep["telemetries_sent"] == 2 + 3 * 15
    assert rep["ignored_events"] == {"get_samples": 1}


def test_json_number_command_stalls_chain_and_is_reported(world):
    bad = '42["data",{"throttle":0.2,"brake":"0","steering_angle":"0"}]'

    def reply(n: int, text: str) -> list[str]:
        if not text.startswith('42["telemetry"'):
            return []
        return [bad] if n >= 4 else [DATA]

    server = MiniEngineIOServer(reply)
    client = make_client(world, server.port, connect_events=0, stall_timeout=0.5)
    t0 = time.monotonic()
    rep = client.run(10.0)
    server.close()
    assert time.monotonic() - t0 < 5
    assert not rep["completed"] and rep["stalled"]
    assert rep["handler_errors"] == 2  # both chains died on the JSON number
    # T1,T2 (frame 0) -> 2 data; T3,T4 (frame 1) -> data + bad; T5 (frame 2) -> bad; then nothing
    assert rep["telemetries_sent"] == 5  # no telemetry after a throwing handler
    assert rep["frames"] == 2


def test_server_ping_is_answered(world):
    server = MiniEngineIOServer(echo_reply, ping_after=3)
    client = make_client(world, server.port, connect_events=0)
    rep = client.run(0.5)
    time.sleep(0.05)
    server.close()
    assert server.pong_received
    assert rep["pings_answered"] == 1


def test_server_disconnect_is_reported(world):
    def reply(n: int, text: str) -> list[str]:
        if n >= 6:
            raise ConnectionError("drop")
        return [DATA] if text.startswith('42["telemetry"') else []

    server = MiniEngineIOServer(reply)
    client = make_client(world, server.port, connect_events=0, stall_timeout=3.0)
    t0 = time.monotonic()
    # the server thread returns on ConnectionError; close its socket so the client sees EOF
    def closer():
        while server.telemetry < 6:
            time.sleep(0.01)
        time.sleep(0.05)
        server.conn.close()

    threading.Thread(target=closer, daemon=True).start()
    rep = client.run(10.0)
    server.close()
    assert rep["disconnected"] and not rep["completed"]
    assert time.monotonic() - t0 < 3.0


def test_connection_failure_raises_after_retries(world):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens here
    client = make_client(world, port, connect_timeout=0.6, retry_interval=0.2)
    t0 = time.monotonic()
    with pytest.raises(ConnectionError):
        client.connect()
    assert 0.3 < time.monotonic() - t0 < 3.0


def test_with_real_renderer_images_are_sent(world):
    server = MiniEngineIOServer(echo_reply)
    client = make_client(world, server.port, connect_events=0, renderer=None)
    rep = client.run(0.2)
    server.close()
    tels = telemetry_frames(server)
    assert rep["completed"] and len(base64.b64decode(tels[-1]["image"])) > 1000


def test_record_dir_and_on_frame(world, tmp_path):
    server = MiniEngineIOServer(echo_reply)
    client = make_client(world, server.port, connect_events=0)
    frames = []
    rep = client.run(0.3, on_frame=lambda tel, info: frames.append((tel["speed"], info["frame"])), record_dir=tmp_path / "rec")
    server.close()
    assert rep["completed"] and [f for _, f in frames] == list(range(1, 10))
    lines = (tmp_path / "rec" / "robot_log.csv").read_text().splitlines()
    assert lines[0].startswith("Path;SteerAngle;Throttle;Brake;Speed")
    assert len(lines) == 1 + 10  # frame 0 (what the autopilot sees first) + 9 steps
    assert len(list((tmp_path / "rec" / "IMG").glob("robocam_*.jpg"))) == 10
