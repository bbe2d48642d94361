"""What stands between the network and the autopilot server.

* ``harden_eventlet_websocket``: a whole websocket *message* (not just one
  frame) is limited to ``MAX_MESSAGE_BYTES``; above it the connection is
  closed (1009) with a clear log line, before the rest is read. Invalid UTF-8
  in a text frame becomes U+FFFD instead of closing the connection (RFC 6455
  says fail; the simulator would stall for good), so the frame reaches the
  telemetry parser and gets a safe answer like any other bad frame; a text
  message that is not an Engine.IO packet is passed on as an Engine.IO
  message (python-engineio would drop the connection).
* ``GuardedPacket``: a Socket.IO packet that cannot be decoded (bad JSON,
  nesting deeper than the JSON parser allows, a binary frame, a binary event
  whose attachments would swallow the next telemetries, an event that is not
  ``["name", ...]``) raises ``UndecodableMessage``, which
  ``CompatServer`` turns into a safe answer instead of a logged handler error
  and a stalled simulator.
* ``OriginGuard``: WSGI middleware that refuses a request carrying an
  ``Origin`` header unless it is the server's own origin (a browser page on
  another site must not drive the rover nor read its camera). The Unity
  client sends no ``Origin``. A same-origin request must also name the host
  by an IP address or ``localhost``: a page on ``http://evil.example:4567``
  whose name was re-bound to 127.0.0.1 (DNS rebinding) is same-origin by
  name but refused here.
"""
from __future__ import annotations

import ipaddress
import logging
import urllib.parse
from typing import Callable, Iterable

log = logging.getLogger("server")

#: The largest websocket message (one telemetry event) the server reads.
#: Up to it, any message gets exactly one answer; above it the connection is
#: closed. A real telemetry is ~20-30 kB.
MAX_MESSAGE_BYTES = 16 * 1024 * 1024

_ENGINEIO_TYPES = frozenset("0123456")  # open, close, ping, pong, message, upgrade, noop


# --------------------------------------------------------------------------- #
# eventlet websocket
# --------------------------------------------------------------------------- #
def harden_eventlet_websocket() -> None:
    """Limit whole messages, log closes for protocol errors, accept bad UTF-8.

    Changes eventlet's ``RFC6455WebSocket`` for the whole process (as
    ``server.compat.speed_up_eventlet_websocket`` does); idempotent. The limit
    of a message is the server's ``max_frame_length``, which python-engineio
    sets to its ``max_http_buffer_size``.
    """
    import codecs

    from eventlet import websocket as ew

    cls = ew.RFC6455WebSocket
    if getattr(cls, "_rover_hardened", False):
        return

    class LenientUTF8Decoder:
        """Incremental UTF-8 decoding with U+FFFD for invalid bytes."""

        def __init__(self) -> None:
            self.decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")

        def reset(self) -> None:
            self.decoder.reset()

        def decode(self, data: bytes, final: bool = False) -> str:
            return self.decoder.decode(data, final)

    message_push = cls.Message.push

    def push(self, data, final=False):
        # eventlet checks each frame's length, not the sum of a fragmented
        # message's frames: without this, fragments pile up without bound.
        self._rover_size = getattr(self, "_rover_size", 0) + len(data)
        if self._rover_size > self.max_frame_length:
            raise ew.FailedConnectionError(
                1009, f"Incoming message of more than {self.max_frame_length} bytes "
                      "is above the length limit")
        return message_push(self, data, final)

    recv_frame = cls._recv_frame

    def _recv_frame(self, message=None):
        try:
            return recv_frame(self, message)
        except ew.FailedConnectionError as exc:
            peer = self.environ.get("REMOTE_ADDR", "?") if self.environ else "?"
            log.error("closing the connection from %s (websocket status %d): %s%s", peer,
                      exc.status, exc.message,
                      " (the server reads messages of up to %d bytes)" % self.max_frame_length
                      if exc.status == 1009 else "")
            raise

    wait = cls.wait

    def wait_for_message(self):
        # python-engineio drops the connection on a text message that is not
        # an Engine.IO packet ("" or not starting with a packet type 0-6):
        # make it an Engine.IO MESSAGE, which Socket.IO then fails to decode
        # and the server answers (see GuardedPacket).
        message = wait(self)
        if isinstance(message, str) and message[:1] not in _ENGINEIO_TYPES:
            return "4" + message
        return message

    cls.UTF8Decoder = LenientUTF8Decoder
    cls.wait = wait_for_message
    cls.Message.push = push
    cls._recv_frame = _recv_frame
    cls._rover_hardened = True


# --------------------------------------------------------------------------- #
# Socket.IO packets
# --------------------------------------------------------------------------- #
class UndecodableMessage(ValueError):
    """A message that is not a usable Socket.IO packet."""


def guarded_packet_class(base: type) -> type:
    """A subclass of the Socket.IO ``Packet`` class whose decoding raises only ``UndecodableMessage``."""
    from socketio import packet as sio_packet

    class GuardedPacket(base):
        def decode(self, encoded_packet):
            try:
                result = super().decode(encoded_packet)
            except Exception as exc:  # ValueError, RecursionError, TypeError, ...
                raise UndecodableMessage(f"{type(exc).__name__}: {exc}"[:200]) from None
            if self.packet_type in (sio_packet.BINARY_EVENT, sio_packet.BINARY_ACK):
                # Its attachments would be the next messages: a telemetry
                # taken as one would never be answered.
                raise UndecodableMessage("binary events are not accepted")
            if self.packet_type == sio_packet.EVENT and not (
                    isinstance(self.data, list) and self.data and isinstance(self.data[0], str)):
                raise UndecodableMessage("an event must be a JSON list [name, data...]")
            return result

    GuardedPacket.__name__ = GuardedPacket.__qualname__ = f"Guarded{base.__name__}"
    return GuardedPacket


# --------------------------------------------------------------------------- #
# Origin
# --------------------------------------------------------------------------- #
def _literal_or_localhost(host: str) -> bool:
    host = host.strip("[]").lower()
    if host == "localhost":
        return True
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def origin_allowed(environ: dict) -> bool:
    """Whether a request may connect: no ``Origin`` header, or the server's own origin."""
    origin = environ.get("HTTP_ORIGIN")
    if origin is None:
        return True
    host = environ.get("HTTP_HOST", "")
    scheme = environ.get("wsgi.url_scheme", "http")
    if not host or origin.lower() != f"{scheme}://{host}".lower():
        return False
    hostname = urllib.parse.urlsplit(origin).hostname or ""
    return _literal_or_localhost(hostname)


class OriginGuard:
    """WSGI middleware: 403 for a cross-origin request, logged once per origin (up to 20)."""

    def __init__(self, app: Callable) -> None:
        self.app = app
        self.refused: dict[str, int] = {}

    def __call__(self, environ: dict, start_response: Callable) -> Iterable[bytes]:
        if origin_allowed(environ):
            return self.app(environ, start_response)
        origin = str(environ.get("HTTP_ORIGIN"))[:200]
        if origin in self.refused:
            self.refused[origin] += 1
        elif len(self.refused) < 20:  # bounded: a page may try many origins
            self.refused[origin] = 1
            log.warning("refused a connection from %s with Origin %r (host %r): only the "
                        "simulator (no Origin) or this server's own origin may connect",
                        environ.get("REMOTE_ADDR", "?"), origin, environ.get("HTTP_HOST"))
        body = b"cross-origin connections are not accepted\n"
        start_response("403 Forbidden", [("Content-Type", "text/plain"),
                                         ("Content-Length", str(len(body)))])
        return [body]
