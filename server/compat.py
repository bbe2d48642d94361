"""Socket.IO compatibility with the Unity simulator's client, and the websocket speed-ups.

The simulator connects to ``ws://127.0.0.1:4567/socket.io/?EIO=4&transport=websocket`` but never
sends the Socket.IO CONNECT packet, so a stock python-socketio 5 server drops all its events
("not connected to namespace /"). ``CompatServer`` joins the default namespace as soon as the
Engine.IO connection opens, as python-socketio 4 did; a client that does send CONNECT is not
connected twice. ``check_socketio_versions`` refuses version pairs known not to work.

Speed: ``FastJSONPacket`` encodes the answers with orjson when that gives the standard library's
exact text, and ``speed_up_eventlet_websocket`` replaces eventlet's byte-by-byte unmasking of
client frames with an equivalent big-integer XOR (``fast_apply_mask``).
"""
from __future__ import annotations

import logging
from importlib import metadata

from safeguards.server_guard import UndecodableMessage, guarded_packet_class

log = logging.getLogger("server")


def _version(package: str) -> tuple[int, ...]:
    try:
        text = metadata.version(package)
    except metadata.PackageNotFoundError:
        return ()
    return tuple(int(p) for p in text.split(".")[:3] if p.isdigit())


def check_socketio_versions() -> str | None:
    """Return why the installed python-socketio/engineio cannot serve the simulator.

    Known good: python-socketio 5 + python-engineio 4 with ``CompatServer``
    (the pinned versions), and python-socketio 4.6.1 + python-engineio
    3.13.2. python-engineio 3.14 and later 3.x reject the simulator's
    ``EIO=4`` URL; python-socketio 4 with engineio 4, or 5 with engineio 3,
    do not work together at all. Returns None when the versions are usable.
    """
    sio, eio = _version("python-socketio"), _version("python-engineio")
    if not sio or not eio:
        return "python-socketio and python-engineio must be installed (pip install -r requirements.txt)"
    if sio[0] >= 5:
        if eio[0] != 4:
            return (f"python-socketio {'.'.join(map(str, sio))} needs python-engineio 4, "
                    f"found {'.'.join(map(str, eio))}")
        return None
    if sio[0] == 4:
        if eio[0] != 3:
            return "python-socketio 4 needs python-engineio 3 (known good: 3.13.2)"
        if eio[:2] >= (3, 14):
            return (f"python-engineio {'.'.join(map(str, eio))} rejects the simulator's EIO=4 "
                    "URL; install python-engineio==3.13.2 or use the pinned requirements")
        return None
    return f"python-socketio {'.'.join(map(str, sio))} is too old; use the pinned requirements"


def make_socketio_server(**kwargs):
    """A python-socketio server that accepts the Unity simulator's client.

    With python-socketio 5 this is ``CompatServer`` (below); python-socketio
    4 connects the default namespace on its own.
    """
    import socketio

    if _version("python-socketio")[0] >= 5:
        return CompatServer(serializer=FastJSONPacket, **kwargs)
    return socketio.Server(**kwargs)


try:
    import socketio as _socketio

    class CompatServer(_socketio.Server):
        """python-socketio 5 server that auto-joins "/" like python-socketio 4.

        The Unity client never sends CONNECT ("40"). When its Engine.IO
        connection opens we run the normal connect handling for the default
        namespace ourselves (the server's "40" reply is ignored by that
        client). A modern client that does send CONNECT afterwards is already
        connected, so its packet is not handled twice.

        Known and harmless: python-engineio 4 ignores the client's own
        Engine.IO PING (an EIO 3 habit) instead of answering PONG; the Unity
        client never times out on that (it compares seconds with 60000), and
        it does answer the server's pings, which keep the connection alive.

        A message that is not a usable Socket.IO packet (see
        ``server_guard.guarded_packet_class``) is passed to
        ``on_undecodable(sid, message, exc)`` so that it can be answered:
        the simulator waits for an answer to every telemetry it sends.
        """

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.packet_class = guarded_packet_class(self.packet_class)
            self.on_undecodable = None

        def _handle_eio_message(self, eio_sid, data):
            try:
                if not data and eio_sid not in self._binary_packet:  # never decoded
                    raise UndecodableMessage("empty message")
                return super()._handle_eio_message(eio_sid, data)
            except UndecodableMessage as exc:
                sid = self.manager.sid_from_eio_sid(eio_sid, "/")
                if self.on_undecodable is not None and sid is not None:
                    self.on_undecodable(sid, data, exc)
                else:
                    log.warning("undecodable message from %s ignored: %s", eio_sid, exc)

        def _handle_eio_connect(self, eio_sid, environ):
            result = super()._handle_eio_connect(eio_sid, environ)
            self._handle_connect(eio_sid, "/", None)
            return result

        def _handle_connect(self, eio_sid, namespace, data):
            if (namespace or "/") == "/" and self.manager.sid_from_eio_sid(eio_sid, "/"):
                log.debug("client %s sent CONNECT for '/', already connected", eio_sid)
                return None
            return super()._handle_connect(eio_sid, namespace, data)

    class FastJSONPacket(_socketio.packet.Packet):
        """Socket.IO packet that JSON-encodes events of plain strings with orjson.

        The answer to every telemetry is an event of ~15-30 kB of base64 strings; the
        standard library's encoder escapes it character by character, several times
        slower than orjson. The text sent stays exactly the standard library's
        (``json.dumps(data, separators=(",", ":"))``): the shortcut is taken only for lists
        and dicts of strings (no numbers, whose formatting could differ) and only when
        orjson's output has no backslash (nothing was escaped), no DEL and is ASCII --
        then both libraries write every character as it is. Anything else, and
        decoding, is the standard library's, as before.
        """

        def encode(self):
            if (self.packet_type == _socketio.packet.EVENT and self.id is None
                    and self.namespace in (None, "/") and _orjson is not None
                    and _only_strings(self.data)):
                text = _orjson.dumps(self.data)
                if b"\\" not in text and b"\x7f" not in text and text.isascii():
                    return "2" + text.decode("ascii")
            return super().encode()
except ImportError:  # reported by check_socketio_versions() at startup
    CompatServer = None  # type: ignore[assignment,misc]
    FastJSONPacket = None  # type: ignore[assignment,misc]

try:
    import orjson as _orjson
except ImportError:  # optional: the standard library's encoder is used then
    _orjson = None


def _only_strings(data: object, depth: int = 0) -> bool:
    """Whether ``data`` is str, or a list/dict (str keys) of such, at most 3 levels deep."""
    if isinstance(data, str):
        return True
    if depth > 2:
        return False
    if isinstance(data, list):
        return all(_only_strings(v, depth + 1) for v in data)
    if isinstance(data, dict):
        return all(isinstance(k, str) and _only_strings(v, depth + 1) for k, v in data.items())
    return False


def fast_apply_mask(data: bytes, mask, length: int | None = None, offset: int = 0) -> bytes:
    """RFC 6455 unmasking, as eventlet's ``RFC6455WebSocket._apply_mask``.

    Byte i of the result is ``data[i] ^ mask[(offset + i) % 4]``; done as one
    big-integer XOR instead of a Python loop per byte.
    """
    if length is None:
        length = len(data)
    if length <= 0:
        return b""
    key = bytes(mask[(offset + i) % 4] for i in range(4)) * (length // 4 + 1)
    return (int.from_bytes(data[:length], "big") ^ int.from_bytes(key[:length], "big")
            ).to_bytes(length, "big")


def speed_up_eventlet_websocket() -> None:
    """Make eventlet unmask client frames with ``fast_apply_mask``.

    Every frame a websocket client sends is masked. eventlet 0.41 unmasks it
    one byte at a time in Python, about 5 ms for one 20 kB telemetry message,
    more than all the autopilot's own work. The replacement gives identical
    bytes (tests/test_rover_drive.py checks it against eventlet's). It
    changes a stateless helper of the eventlet module for the whole process,
    which is what an eventlet server wants anyway; idempotent.
    """
    from eventlet import websocket as eventlet_websocket

    eventlet_websocket.RFC6455WebSocket._apply_mask = staticmethod(fast_apply_mask)
