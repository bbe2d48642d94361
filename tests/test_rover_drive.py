"""rover_drive.py: the autopilot's answers, and the server over real sockets.

The protocol tests run the server in its own process and talk to it with a
raw websocket client that behaves like the Unity simulator's: it connects to
``/socket.io/?EIO=4&transport=websocket``, never sends a Socket.IO CONNECT,
sends every value as a string and sends one telemetry per reply.

``ROVER_TEST_PYTHON`` names the interpreter that runs the server under test
(default: this one), e.g. a virtualenv with the fallback stack
python-socketio 4.6.1 + python-engineio 3.13.2.
"""
from __future__ import annotations

import base64
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import websocket

from conftest import REPO, free_port
from autopilots import autopilot_class
from autopilots import command_value
from autopilots.report import ReportAutopilot
from autopilots.report import warm_up
from server import compat
from supporting_functions import JpegCache
import autopilots.base as autopilot_base
import autopilots.report as report_autopilot
from formats.recording import read_recording


# --------------------------------------------------------------------------- #
# Synthetic frames: bright sand below, dark wall above (what the camera sees
# in an open corridor).
# --------------------------------------------------------------------------- #
def corridor_frame(shift: int = 0) -> np.ndarray:
    img = np.zeros((160, 320, 3), np.uint8)
    img[:] = (40, 28, 22)
    img[90:, :] = (230, 210, 195)
    img[90:, :40 + shift] = (40, 28, 22)
    return img


def jpeg_b64(rgb: np.ndarray) -> str:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    return base64.b64encode(buf.tobytes()).decode()


def telemetry(image_b64: str, x: float = 100.0, y: float = 100.0, yaw: float = 0.0,
              speed: float = 0.0, near: int = 0, picking: int = 0) -> dict[str, str]:
    """A telemetry frame exactly as Unity writes it (every value a string)."""
    return {"steering_angle": "0.0000", "throttle": "0.0000", "brake": "0.0000",
            "speed": f"{speed:.4f}", "position": f"{x:.4f};{y:.4f}", "pitch": "0.0000",
            "yaw": f"{yaw:.4f}", "roll": "0.0000", "near_sample": str(near),
            "picking_up": str(picking), "sample_count": "6",
            "samples_x": "97.44;104.56;109.78;113.27;122.28;108.99",
            "samples_y": "74.65;80.78;89.84;12.97;51.66;101.96", "image": image_b64}


@pytest.fixture()
def autopilot(ground_truth_png) -> ReportAutopilot:
    from supporting_functions import load_ground_truth

    return ReportAutopilot.create(load_ground_truth(ground_truth_png))


def assert_valid_data(payload: dict) -> None:
    assert set(payload) == {"throttle", "brake", "steering_angle", "inset_image1", "inset_image2"}
    for key in ("throttle", "brake", "steering_angle"):
        assert isinstance(payload[key], str), key
        value = float(payload[key])  # what Unity's float.Parse accepts (invariant)
        assert math.isfinite(value) and "e" not in payload[key].lower(), payload[key]


# --------------------------------------------------------------------------- #
# In-process: Autopilot.step
# --------------------------------------------------------------------------- #
def test_command_values_are_plain_decimal_strings():
    assert command_value(0.2) == "0.2"
    assert command_value(-15) == "-15"
    assert command_value(1e-7) == "0"
    assert command_value(float("nan")) == "0"
    assert command_value(float("inf")) == "0"
    assert command_value(-1e-9) == "0"
    assert command_value(12345.5) == "12345.5"


def test_good_frame_gets_data_with_insets(autopilot):
    event, payload = autopilot.step(telemetry(jpeg_b64(corridor_frame())))
    assert event == "data"
    assert_valid_data(payload)
    assert float(payload["throttle"]) == pytest.approx(autopilot.rover.throttle_set)
    for key, shape in (("inset_image1", (200, 200, 3)), ("inset_image2", (160, 320, 3))):
        img = cv2.imdecode(np.frombuffer(base64.b64decode(payload[key]), np.uint8), 1)
        assert img.shape == shape
    assert autopilot.rover.worldmap[:, :, 2].sum() > 0


@pytest.mark.parametrize("mutate, field", [
    (lambda t: t.pop("speed"), "speed"),
    (lambda t: t.update(speed="nan"), "speed"),
    (lambda t: t.update(position="99.67"), "position"),
    (lambda t: t.update(yaw="north"), "yaw"),
    (lambda t: t.update(image="bm90IGEganBlZw=="), "image"),
    (lambda t: t.update(image=jpeg_b64(np.zeros((50, 100, 3), np.uint8))), "image"),
    (lambda t: t.update(speed=1.5), "speed"),  # a JSON number, not a string
])
def test_bad_frame_gets_safe_command_and_keeps_map(autopilot, mutate, field, caplog):
    autopilot.step(telemetry(jpeg_b64(corridor_frame())))
    before = autopilot.rover.worldmap.copy()
    bad = telemetry(jpeg_b64(corridor_frame()))
    mutate(bad)
    event, payload = autopilot.step(bad)
    assert event == "data"
    assert payload["throttle"] == "0" and payload["steering_angle"] == "0"
    assert float(payload["brake"]) == autopilot.rover.brake_set
    assert np.array_equal(autopilot.rover.worldmap, before)
    assert autopilot.bad_frames == 1
    assert any(field in r.getMessage() for r in caplog.records if r.levelname == "WARNING")
    # and the next good frame is driven normally
    event, payload = autopilot.step(telemetry(jpeg_b64(corridor_frame())))
    assert event == "data" and float(payload["throttle"]) > 0


def test_non_dict_telemetry_is_safe(autopilot):
    for data in (None, "42", [1, 2], 7):
        event, payload = autopilot.step(data)
        assert event == "data" and payload["throttle"] == "0"


def test_internal_error_is_answered_safely(autopilot, monkeypatch):
    def boom(rover):
        raise RuntimeError("bug")
    monkeypatch.setattr(report_autopilot, "perception_step", boom)
    event, payload = autopilot.step(telemetry(jpeg_b64(corridor_frame())))
    assert event == "data" and payload["throttle"] == "0"


def test_pickup_only_near_a_sample_at_rest(autopilot):
    img = jpeg_b64(corridor_frame())
    assert autopilot.step(telemetry(img, near=1, speed=0.5))[0] == "data"  # moving
    assert autopilot.step(telemetry(img, near=1, picking=1))[0] == "data"  # busy
    assert autopilot.step(telemetry(img, near=0))[0] == "data"  # nothing near
    assert autopilot.step(telemetry(img, near=1))[0] == "pickup"
    # picking up: the next frames never request it again
    assert autopilot.step(telemetry(img, near=1, picking=1))[0] == "data"
    assert autopilot.step(telemetry(img, near=0, picking=0))[0] == "data"
    assert autopilot.pickups_sent == 1


def test_version_check_refuses_known_bad_combinations(monkeypatch):
    versions = {}
    monkeypatch.setattr(compat, "_version", lambda p: versions[p])
    cases = [((5, 19, 0), (4, 15, 3), None), ((4, 6, 1), (3, 13, 2), None),
             ((4, 6, 1), (3, 14, 0), "EIO=4"), ((4, 6, 1), (3, 17, 0), "EIO=4"),
             ((5, 0, 0), (3, 13, 2), "engineio 4"), ((4, 6, 1), (4, 0, 0), "engineio 3"),
             ((3, 1, 0), (3, 1, 0), "too old")]
    for sio, eio, expected in cases:
        versions.update({"python-socketio": sio, "python-engineio": eio})
        problem = compat.check_socketio_versions()
        if expected is None:
            assert problem is None, (sio, eio, problem)
        else:
            assert problem and expected in problem, (sio, eio, problem)
    assert compat.check_socketio_versions.__doc__


# --------------------------------------------------------------------------- #
# Over real sockets, with a Unity-like raw websocket client
# --------------------------------------------------------------------------- #
class ServerProcess:
    def __init__(self, *args: str, ground_truth: Path, cwd: Path):
        self.port = free_port()
        self.log_path = cwd / "server.log"
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(
            [os.environ.get("ROVER_TEST_PYTHON", sys.executable), str(REPO / "rover_drive.py"), "--host", "127.0.0.1",
             "--port", str(self.port), "--ground-truth", str(ground_truth), *args],
            cwd=cwd, stdout=self._log, stderr=subprocess.STDOUT)
        self.url = f"ws://127.0.0.1:{self.port}/socket.io/?EIO=4&transport=websocket"
        deadline = time.monotonic() + 30
        while True:
            try:
                websocket.create_connection(f"ws://127.0.0.1:{self.port}/socket.io/?EIO=4"
                                            "&transport=websocket", timeout=2).close()
                break
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("server did not start:\n" + self.log_path.read_text())
                time.sleep(0.1)

    def stop(self, sig=signal.SIGTERM) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def log(self) -> str:
        return self.log_path.read_text()


class UnityLikeClient:
    """Speaks to the server as the Unity simulator does."""

    def __init__(self, url: str):
        self.ws = websocket.create_connection(url, timeout=10, skip_utf8_validation=True)
        opening = self.ws.recv()
        assert opening.startswith("0{"), opening  # Engine.IO OPEN

    def send_event(self, name: str, data: dict) -> None:
        self.ws.send("42" + json.dumps([name, data]))

    def next_event(self) -> tuple[str, dict]:
        """The next Socket.IO event, answering pings and skipping "40"."""
        while True:
            message = self.ws.recv()
            if message == "2":
                self.ws.send("3")
            elif message.startswith("42"):
                name, *rest = json.loads(message[2:])
                return name, (rest[0] if rest else {})
            # "40{...}" (CONNECT ack) and anything else: ignored, as by Unity

    def close(self) -> None:
        self.ws.close()


@pytest.fixture()
def frames_b64() -> list[str]:
    return [jpeg_b64(corridor_frame(shift=i % 30)) for i in range(10)]


def test_100_frames_in_100_replies_out(tmp_path, ground_truth_png, frames_b64):
    server = ServerProcess(ground_truth=ground_truth_png, cwd=tmp_path)
    try:
        client = UnityLikeClient(server.url)
        # The starter's connect handler sends one zero command.
        name, data = client.next_event()
        assert name == "data" and data["throttle"] == "0"
        replies = []
        for i in range(100):
            client.send_event("telemetry", telemetry(frames_b64[i % 10], x=100 + 0.05 * i,
                                                     speed=min(i * 0.02, 1.0)))
            replies.append(client.next_event())
        assert len(replies) == 100
        for name, data in replies:
            assert name == "data"
            assert_valid_data(data)
            assert data["inset_image1"] and data["inset_image2"]
        client.close()
    finally:
        assert server.stop() == 0
    assert "Traceback" not in server.log()


def test_bad_frames_over_the_wire_are_answered_safely(tmp_path, ground_truth_png, frames_b64):
    server = ServerProcess(ground_truth=ground_truth_png, cwd=tmp_path)
    try:
        client = UnityLikeClient(server.url)
        client.next_event()  # connect-time command
        good = telemetry(frames_b64[0])
        bads = [{}, {**good, "speed": "nan"}, {**good, "image": "!!"},
                {**good, "position": "1,2,3"}, {**good, "yaw": 12}]
        for bad in bads:
            client.send_event("telemetry", good)
            name, data = client.next_event()
            assert name == "data" and float(data["throttle"]) > 0
            client.send_event("telemetry", bad)
            name, data = client.next_event()
            assert name == "data" and data["throttle"] == "0" and data["steering_angle"] == "0"
            assert float(data["brake"]) > 0
        client.send_event("telemetry", good)  # still alive, map kept
        name, data = client.next_event()
        assert name == "data" and float(data["throttle"]) > 0
        client.close()
    finally:
        server.stop()
    log = server.log()
    assert log.count("bad telemetry") == len(bads)
    assert "Traceback" not in log


def test_recording_and_snapshots(tmp_path, ground_truth_png, frames_b64):
    record, snaps = tmp_path / "run", tmp_path / "snaps"
    server = ServerProcess(str(record), "--snapshots", str(snaps), "--snapshot-every", "0.2",
                           ground_truth=ground_truth_png, cwd=tmp_path)
    try:
        client = UnityLikeClient(server.url)
        client.next_event()
        for i in range(20):
            client.send_event("telemetry", telemetry(frames_b64[i % 10], x=100 + 0.1 * i))
            client.next_event()
            if i == 10:  # a rejected frame is answered but not recorded
                client.send_event("telemetry", {"speed": "nan"})
                assert client.next_event()[1]["throttle"] == "0"
        deadline = time.monotonic() + 10
        while not (snaps / "stats.json").exists() and time.monotonic() < deadline:
            time.sleep(0.05)  # stats.json is written last
        assert (snaps / "map.png").exists(), "periodic snapshot missing"
        # Stop the server while the client is still connected: final snapshot.
        (snaps / "worldmap.npy").unlink()
    finally:
        assert server.stop(signal.SIGTERM) == 0
    worldmap = np.load(snaps / "worldmap.npy")
    assert worldmap.shape == (200, 200, 3) and worldmap[:, :, 2].max() == 255
    stats = json.loads((snaps / "stats.json").read_text())
    assert stats["frames"] == 21 and stats["bad_frames"] == 1
    assert "Traceback" not in server.log()
    assert cv2.imread(str(snaps / "map.png")).shape == (200, 200, 3)
    assert not [p for p in snaps.iterdir() if p.name.startswith(".")], "temp files left"
    frames = read_recording(record)
    assert len(frames) == 20
    assert frames[-1].x == pytest.approx(101.9)
    assert all(f.image_path.parent == record for f in frames)


def test_fast_websocket_unmasking_matches_eventlet():
    from eventlet import websocket as ew

    original = ew.RFC6455WebSocket.__dict__["_apply_mask"]
    original = getattr(original, "__func__", original)
    if original is compat.fast_apply_mask:  # already swapped in this process
        original = None
    rng = np.random.default_rng(0)
    for n in (0, 1, 3, 4, 5, 17, 1000, 20001):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        mask = tuple(int(v) for v in rng.integers(0, 256, 4))
        for offset in (0, 1, 2, 3, 6):
            expected = bytes(b ^ mask[(offset + i) % 4] for i, b in enumerate(data))
            assert compat.fast_apply_mask(data, mask, length=n, offset=offset) == expected
            if original is not None:
                assert original(data, mask, length=n, offset=offset) == expected
    compat.speed_up_eventlet_websocket()
    assert ew.RFC6455WebSocket._apply_mask(b"\x01\x02", (1, 2, 3, 4)) == b"\x00\x00"


def test_repeated_frames_are_segmented_once_with_the_same_result(autopilot, monkeypatch):
    from perception import perception_step
    from supporting_functions import RoverState, parse_telemetry, update_rover

    calls = []
    real_segment = autopilot_base.segment
    monkeypatch.setattr(autopilot_base, "segment", lambda img: calls.append(1) or real_segment(img))
    frames = [telemetry(jpeg_b64(corridor_frame(shift)), x=100 + shift) for shift in (0, 0, 0, 9)]
    answers = [autopilot.step(t, now=1.0) for t in frames]
    assert len(calls) == 2  # one per distinct image
    # The same frames through the plain pipeline give the same map and commands.
    plain = RoverState(ground_truth=autopilot.rover.ground_truth)
    from decision import decision_step
    for t, (event, payload) in zip(frames, answers):
        update_rover(plain, parse_telemetry(t), 1.0)
        perception_step(plain)
        decision_step(plain)
        plain.send_pickup = False
        assert payload["throttle"] == command_value(plain.throttle)
        assert payload["steering_angle"] == command_value(plain.steer)
    assert np.array_equal(plain.worldmap, autopilot.rover.worldmap)


def test_repeated_telemetry_is_parsed_once_and_a_changed_one_again(autopilot, monkeypatch):
    calls = []
    real_parse = autopilot_base.parse_telemetry
    monkeypatch.setattr(autopilot_base, "parse_telemetry",
                        lambda data, decoded=None: calls.append(1) or real_parse(data, decoded))
    image = jpeg_b64(corridor_frame())
    first = telemetry(image, x=100.0)
    answers = [autopilot.step(dict(first), now=1.0) for _ in range(3)]  # equal, not the same
    assert len(calls) == 1
    assert autopilot.frames == 3 and autopilot.telemetry is not None
    assert answers[0][1]["throttle"] == answers[1][1]["throttle"]
    moved = telemetry(image, x=101.0)
    autopilot.step(moved, now=1.1)
    assert len(calls) == 2 and autopilot.rover.pos == (101.0, 100.0)
    autopilot.step({**moved, "yaw": "nan"}, now=1.2)  # bad: parsed, rejected, not remembered
    assert len(calls) == 3 and autopilot.bad_frames == 1
    autopilot.step(moved, now=1.3)  # equal to the last accepted one: its parse is reused
    assert len(calls) == 3 and autopilot.bad_frames == 1 and autopilot.telemetry is not None


@pytest.mark.parametrize("data", [
    ["data", {"throttle": "0.2", "brake": "0", "steering_angle": "-3.1",
              "inset_image1": "/9j/4AA+QS=", "inset_image2": ""}],
    ["pickup", {}], ["data", {"a": 'say "hi"'}], ["data", {"a": "back\\slash"}],
    ["data", {"a": "line\nbreak\t\x01"}], ["data", {"a": "caf\u00e9 \u221e"}], ["data", {"a": "\x7f"}],
    ["data", {"a": 1.5, "b": 1e16, "c": 1e-05, "d": 2, "e": None, "f": True}],
    ["data", {"a": ["x", {"b": "y"}]}], ["data", {1: "x"}], ["data"], ["data", "text"],
])
def test_fast_json_packet_writes_exactly_the_standard_librarys_text(data):
    if compat.FastJSONPacket is None:
        pytest.skip("python-socketio 4")
    from socketio import packet

    expected = packet.Packet(packet.EVENT, data=data, namespace="/").encode()
    assert compat.FastJSONPacket(packet.EVENT, data=data, namespace="/").encode() == expected
    assert expected == "2" + json.dumps(data, separators=(",", ":"))
    # Decoding is the standard library's.
    decoded = compat.FastJSONPacket(encoded_packet=expected)
    assert decoded.data == json.loads(expected[1:])


def test_a_subclass_overriding_drive_gets_fresh_scores_and_insets(ground_truth_png):
    """The plug-in point: another autopilot's drive() writes the map its own way; scoring and
    the map inset follow the map it wrote (their caches compare contents, not frames)."""
    from supporting_functions import load_ground_truth, map_view

    class Painter(ReportAutopilot):
        def drive(self, telemetry, frame):
            rover = self.rover
            rover.worldmap[100, 60 + self.frames, 2] = 255  # one new navigable cell each time
            rover.throttle, rover.brake, rover.steer = 0.5, 0, 1.0

    assert autopilot_class("report") is ReportAutopilot
    painter = Painter.create(load_ground_truth(ground_truth_png))
    image = jpeg_b64(corridor_frame())
    views = []
    for _ in range(3):  # the same telemetry 3 times, as the chains deliver it
        event, payload = painter.step(telemetry(image), now=1.0)
        assert event == "data" and payload["throttle"] == "0.5" and payload["steering_angle"] == "1"
        expected = JpegCache().encode(map_view(painter.rover, painter.stats))
        assert payload["inset_image1"] == expected
        views.append(payload["inset_image1"])
    assert len(set(views)) == 3 and painter.stats.fidelity == 100.0
    assert not painter.completed


def test_warm_up_runs_the_pipeline():
    from supporting_functions import DEFAULT_GROUND_TRUTH, load_ground_truth

    assert warm_up(load_ground_truth(DEFAULT_GROUND_TRUTH)) >= 0


def test_a_second_server_on_a_taken_port_exits_with_a_clear_error(tmp_path, ground_truth_png):
    """eventlet's listen sets SO_REUSEPORT by default: two servers would both listen and the
    simulator's connection would go to either. The second must refuse instead."""
    first = ServerProcess(ground_truth=ground_truth_png, cwd=tmp_path)
    try:
        second = subprocess.run(
            [sys.executable, str(REPO / "rover_drive.py"), "--host", "127.0.0.1", "--port",
             str(first.port), "--ground-truth", str(ground_truth_png)],
            cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert second.returncode == 2
        assert f"port {first.port} is in use" in second.stderr
        # The first one still serves the simulator.
        client = UnityLikeClient(first.url)
        client.send_event("telemetry", telemetry(jpeg_b64(corridor_frame())))
        client.ws.close()
    finally:
        first.stop()


def test_without_insets_the_map_is_scored_only_when_read_unless_drive_reads_samples_located(
        ground_truth_png, monkeypatch):
    """Nobody sees the insets in a sweep: an autopilot whose drive never reads
    ``rover.samples_located`` has its map scored only when ``stats`` is read (then from the map
    as its last drive left it); one that may read it still gets it on every telemetry."""
    from supporting_functions import load_ground_truth, map_statistics

    calls = []

    def counting(*args):
        calls.append(1)
        return map_statistics(*args)

    monkeypatch.setattr(autopilot_base, "map_statistics", counting)

    class Painter(ReportAutopilot):
        def drive(self, telemetry, frame):
            rover = self.rover
            rover.worldmap[100, 60 + self.frames, 2] = 255  # one new navigable cell each time
            rover.throttle, rover.brake, rover.steer = 0.5, 0, 1.0

    class Reader(Painter):
        reads_samples_located = True

    truth = load_ground_truth(ground_truth_png)
    image = jpeg_b64(corridor_frame())
    for cls, per_telemetry in ((Painter, False), (Reader, True)):
        calls.clear()
        pilot = cls.create(truth)
        pilot.insets = False
        for i in range(5):
            event, payload = pilot.step(telemetry(image, x=99.7 + i), now=1.0 + i)
            assert event == "data" and payload["inset_image1"] == ""
        assert len(calls) == (5 if per_telemetry else 0)
        expected = map_statistics(pilot.rover.worldmap, pilot.rover.ground_truth, pilot.rover.samples_pos)
        assert pilot.stats == expected and pilot.summary()["mapped_percent"] == expected.mapped
        assert len(calls) == (5 if per_telemetry else 1)  # scored once, then kept
        assert pilot.stats == expected and len(calls) == (5 if per_telemetry else 1)
