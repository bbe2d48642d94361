"""Oversized and hostile input over real sockets (issue #8, part 1).

One server process serves all the cases in turn over one Unity-like
connection: before each bad message a good frame is driven normally, the bad
message gets exactly one safe answer (throttle 0, steer 0, brake on) and the
next good frame is driven normally again, so a second answer to the bad
message, a missing answer or a dead connection all fail. Messages above
``MAX_MESSAGE_BYTES`` close the connection with a log line; the next
connection is served.
"""
from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
import websocket

from safeguards.server_guard import MAX_MESSAGE_BYTES
from formats.telemetry_limits import image_dimensions
from test_rover_drive import (ServerProcess, UnityLikeClient, assert_valid_data, corridor_frame,
                              jpeg_b64, telemetry)

GOOD_IMAGE = jpeg_b64(corridor_frame())


def giant_jpeg_b64(width: int, height: int) -> str:
    """A real 320x160 JPEG whose frame header claims ``width`` x ``height``."""
    raw = bytearray(base64.b64decode(GOOD_IMAGE))
    i = 2
    while raw[i + 1] not in (0xC0, 0xC1, 0xC2):
        i += 2 + struct.unpack(">H", raw[i + 2:i + 4])[0]
    raw[i + 5:i + 9] = struct.pack(">HH", height, width)
    return base64.b64encode(bytes(raw)).decode()


def giant_png_b64(width: int, height: int) -> str:
    ok, png = cv2.imencode(".png", np.zeros((160, 320, 3), np.uint8))
    raw = bytearray(png.tobytes())
    raw[16:24] = struct.pack(">II", width, height)
    return base64.b64encode(bytes(raw)).decode()


def event(data: object) -> str:
    return "42" + json.dumps(["telemetry", data])


def _good() -> dict[str, str]:
    return telemetry(GOOD_IMAGE)


def deep(n: int) -> str:
    return "[" * n + "]" * n


#: name -> the raw websocket message (str: a text frame; bytes: text frame
#: with these exact bytes; ("binary", bytes): a binary frame).
HOSTILE: dict[str, object] = {
    "5 MB string in a number field": event({**_good(), "speed": "1" * 5_000_000}),
    "5 MB of junk as the image": event({**_good(), "image": "A" * 5_000_000}),
    "message of 16 MB": event({**_good(), "pitch": "x" * (MAX_MESSAGE_BYTES - 30_000)}),
    "extra field of 8 MB": event({**_good(), "junk": "y" * 8_000_000}),
    "400-digit number": event({**_good(), "yaw": "9" * 400}),
    "1e308 everywhere": event({**_good(), **{k: "1e308" for k in ("speed", "pitch", "roll")},
                               "position": "1e308;-1e308"}),
    "number as a JSON number": event({**_good(), "speed": 1e308}),
    "100000 samples": event({**_good(), "samples_x": ";".join(["1.00"] * 100_000),
                             "samples_y": ";".join(["1.00"] * 100_000)}),
    "list of a million numbers": event({**_good(), "speed": list(range(1_000_000))}),
    "sample_count 10**400": event({**_good(), "sample_count": "1" + "0" * 400}),
    "nesting 500 deep in a field": event({**_good()}).replace('"speed": "0.0000"',
                                                            '"speed": ' + deep(500)),
    "nesting 100000 deep": '42["telemetry",' + deep(100_000) + "]",
    "dict nesting 100000 deep": '42["telemetry",' + '{"a":' * 100_000 + "1" + "}" * 100_000 + "]",
    "truncated JSON": event(_good())[:-10],
    "raw control bytes in a string": event(_good()).replace('"0.0000"', '"\x00\x01\x1b"', 1),
    "invalid UTF-8 in a string": event(_good()).encode().replace(b'"0.0000"', b'"\xff\xfe\xc3"', 1),
    "invalid UTF-8 in the image": event(_good()).encode().replace(b'"/9j/', b'"\xc0\xaf/9j/', 1),
    "lone surrogate escape": event(_good()).replace('"0.0000"', '"\\ud800"', 1),
    "binary frame of junk": ("binary", bytes(range(256)) * 64),
    "binary frame that looks like an event": ("binary", event(_good()).encode()),
    "not an Engine.IO packet": "hello",
    "empty message": "",
    "Engine.IO base64 junk": "b!!!",
    "binary event header": '451-["telemetry",{"_placeholder":true,"num":0}]',
    "event is not a list": '42{"telemetry": 1}',
    "event list is empty": "42[]",
    "event name is a number": "42[7, {}]",
    "telemetry without data": '42["telemetry"]',
    "telemetry data is a list": event([1, 2, 3]),
    "JPEG of the wrong size": event({**_good(), "image": jpeg_b64(np.zeros((480, 640, 3), np.uint8))}),
    "JPEG claiming 60000x60000": event({**_good(), "image": giant_jpeg_b64(60000, 60000)}),
    "PNG claiming 100000x100000": event({**_good(), "image": giant_png_b64(100000, 100000)}),
    "image is a PNG header only": event({**_good(), "image": base64.b64encode(
        b"\x89PNG\r\n\x1a\n").decode()}),
    "all fields missing, 1000 extra": event({f"k{i}": "0" for i in range(1000)}),
}


#: Frames that are usable as they are: answered by driving, not with a safe command.
USABLE = {"extra field of 8 MB"}


def _send(client: UnityLikeClient, message: object) -> None:
    if isinstance(message, tuple):
        client.ws.send_binary(message[1])
    elif isinstance(message, bytes):
        client.ws.send(message, opcode=websocket.ABNF.OPCODE_TEXT)
    else:
        client.ws.send(message)


def _peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmHWM")


@pytest.fixture(scope="module")
def server(tmp_path_factory, ground_truth_png):
    proc = ServerProcess(ground_truth=ground_truth_png, cwd=tmp_path_factory.mktemp("hostile"))
    yield proc
    proc.stop()


def test_image_dimensions_from_headers():
    assert image_dimensions(base64.b64decode(GOOD_IMAGE)) == (320, 160)
    assert image_dimensions(base64.b64decode(giant_jpeg_b64(60000, 1234))) == (60000, 1234)
    assert image_dimensions(base64.b64decode(giant_png_b64(7, 9))) == (7, 9)
    for junk in (b"", b"\xff\xd8", b"\xff\xd8\xff\xda\x00\x02", b"GIF89a", b"\xff\xd8\x00\x00"):
        assert image_dimensions(junk) is None


def test_every_hostile_message_gets_exactly_one_safe_answer(server):
    client = UnityLikeClient(server.url)
    client.next_event()  # the connect-time command
    rss_after_warmup = None
    for i, (name, message) in enumerate(HOSTILE.items()):
        client.send_event("telemetry", telemetry(GOOD_IMAGE, x=100 + 0.1 * i))
        event_name, data = client.next_event()
        assert event_name == "data" and float(data["throttle"]) > 0, f"before {name!r}"
        if rss_after_warmup is None:
            rss_after_warmup = _peak_rss_mb(server.proc.pid)
        _send(client, message)
        event_name, data = client.next_event()
        assert event_name == "data", name
        assert_valid_data(data)
        if name not in USABLE:
            assert data["throttle"] == "0" and data["steering_angle"] == "0", name
            assert float(data["brake"]) > 0, name
    client.send_event("telemetry", _good())
    event_name, data = client.next_event()
    assert event_name == "data" and float(data["throttle"]) > 0
    client.close()
    log = server.log()
    assert "Traceback" not in log, log[-3000:]
    assert log.count("bad telemetry") + log.count("undecodable message") >= len(HOSTILE) - 1
    # No decode of a giant image, no copies of copies of the 16 MB message.
    growth = _peak_rss_mb(server.proc.pid) - rss_after_warmup
    assert growth < 400, f"peak RSS grew by {growth:.0f} MB"


CLOSED = (websocket.WebSocketException, OSError)


def _expect_closed(client: UnityLikeClient, send) -> None:
    """``send()`` then read: the server must close the connection, not answer."""
    with pytest.raises(CLOSED):
        send()
        while True:
            client.next_event()


def test_message_above_the_limit_closes_that_connection_only(server):
    client = UnityLikeClient(server.url)
    client.next_event()
    _expect_closed(client, lambda: client.ws.send(
        event({**_good(), "pitch": "x" * (MAX_MESSAGE_BYTES + 1000)})))
    assert "above length limit" in server.log()

    # fragmented: every frame is small, the message is not
    client = UnityLikeClient(server.url)
    client.next_event()
    chunk = b"z" * (1 << 20)

    def fragments() -> None:
        abnf = websocket.ABNF
        client.ws.send_frame(abnf.create_frame(b'42["telemetry",{"a":"', abnf.OPCODE_TEXT, fin=0))
        for _ in range(MAX_MESSAGE_BYTES // len(chunk) + 2):
            client.ws.send_frame(abnf.create_frame(chunk, abnf.OPCODE_CONT, fin=0))
    _expect_closed(client, fragments)
    assert "Incoming message of more than" in server.log()

    # and the server is still up for the next connection
    client = UnityLikeClient(server.url)
    client.next_event()
    client.send_event("telemetry", _good())
    event_name, data = client.next_event()
    assert event_name == "data" and float(data["throttle"]) > 0
    client.close()
    assert "Traceback" not in server.log()
