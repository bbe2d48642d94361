"""``RoverServer``: the Socket.IO server (python-socketio + Flask, eventlet) that drives rovers.

Each connection gets its own autopilot (``autopilots``); every ``telemetry`` event is answered
with exactly one ``data`` or ``pickup`` event, a bad one with a safe command. The server also
records frames (``formats.recording``), writes snapshots (``server.snapshots``) and checks that
the ground truth fits the world driven (``safeguards.ground_truth_check``).
"""
from __future__ import annotations

import json
import logging
import signal
from pathlib import Path
from typing import Any

import numpy as np

from autopilots import DEFAULT_AUTOPILOT, autopilot_class, data_payload
from formats.recording import RecordingWriter
from safeguards import ground_truth_check
from safeguards.server_guard import MAX_MESSAGE_BYTES, OriginGuard, harden_eventlet_websocket
from safeguards.write_errors import WriteErrors

from .compat import make_socketio_server, speed_up_eventlet_websocket
from .snapshots import save_snapshot

log = logging.getLogger("server")


class PortInUse(OSError):
    """The port to listen on is taken by another process."""


class RoverServer:
    """Socket.IO server (python-socketio + Flask, eventlet) driving simulator rovers.

    One autopilot per connection (``autopilot``: a name or import path, ``autopilots.registry``),
    kept in ``self.autopilots`` by sid. It knows nothing of missions: a mission watches it
    through ``on_step``.
    """

    def __init__(self, ground_truth: np.ndarray, image_folder: Path | None = None,
                 snapshots: Path | None = None, snapshot_every: float | None = None,
                 autopilot: str = DEFAULT_AUTOPILOT, ground_truth_path: Path | None = None,
                 autopilot_options: dict | None = None, check_ground_truth: bool = True):
        from flask import Flask
        import socketio

        self.autopilot_cls = autopilot_class(autopilot)  # ValueError for an unknown one
        self.autopilot_options = dict(autopilot_options or {})
        self.ground_truth = ground_truth
        self.snapshots = snapshots
        self.snapshot_every = snapshot_every
        self.autopilots: dict[str, Any] = {}
        self.finished: list[Any] = []  # disconnected rovers, for reports
        self.connections = 0
        self.rovers = 0  # connections that sent telemetry
        self.recorder = (RecordingWriter(image_folder, image_subdir="", prefix="")
                         if image_folder is not None else None)
        # Whether the ground truth fits the world driven (ground_truth_check.py).
        self.ground_truth_path = ground_truth_path
        self.truth_checks: dict[str, ground_truth_check.GroundTruthCheck] = {}
        self.truth_misfit: str | None = None  # logged once per server
        # Off where the ground truth is known to be the world driven (roversim's own map).
        self.check_ground_truth = check_ground_truth
        if image_folder is not None:  # the recording notes what it is scored against
            ground_truth_check.write_note(Path(image_folder), ground_truth_path, ground_truth)
        self.snapshot_errors = WriteErrors("snapshot")
        self.record_errors = WriteErrors("camera frame")
        speed_up_eventlet_websocket()
        harden_eventlet_websocket()
        # cors_allowed_origins=None: engineio's own same-origin check, behind
        # OriginGuard's stricter one (no Origin, or this server's own).
        self.sio = make_socketio_server(async_mode="eventlet", async_handlers=False,
                                        cors_allowed_origins=None,
                                        max_http_buffer_size=MAX_MESSAGE_BYTES)
        self.app = OriginGuard(socketio.WSGIApp(self.sio, Flask(__name__)))
        if hasattr(self.sio, "on_undecodable"):
            self.sio.on_undecodable = self.on_undecodable
        self.sio.on("connect", self.on_connect)
        self.sio.on("disconnect", self.on_disconnect)
        self.sio.on("telemetry", self.on_telemetry)
        self._snapshot_task = None
        self._stop_requested = False
        # Optional observer called after each answered telemetry as
        # on_step(autopilot, data, event), e.g. the mission's video writer.
        self.on_step = None

    # Handlers ------------------------------------------------------------- #
    def on_connect(self, sid, environ, auth=None):
        self.connections += 1
        self.autopilots[sid] = self.autopilot_cls.create(
            self.ground_truth, name=f"connection {self.connections}", **self.autopilot_options)
        log.info("simulator connected from %s (connection %d)", environ.get("REMOTE_ADDR", "?"),
                 self.connections)
        # As the starter: one zero command starts a request/response chain.
        self.sio.emit("data", data_payload(0, 0, 0), room=sid)
        if self.snapshots and self.snapshot_every and self._snapshot_task is None:
            self._snapshot_task = self.sio.start_background_task(self._snapshot_loop)

    def on_disconnect(self, sid, reason=None):
        self.truth_checks.pop(sid, None)
        autopilot = self.autopilots.pop(sid, None)
        if autopilot is None:
            return
        if autopilot.frames == 0:
            log.info("%s closed before sending telemetry", autopilot.name)
            return
        self.finished.append(autopilot)
        log.info("%s disconnected after %d frames (%d bad): %s", autopilot.name,
                 autopilot.frames, autopilot.bad_frames, json.dumps(autopilot.summary()))
        self._snapshot(autopilot)

    def _driving(self, sid) -> Any:
        """The connection's autopilot, named when it starts driving."""
        autopilot = self.autopilots.get(sid)
        if autopilot is None:  # cannot happen with CompatServer; be safe anyway
            autopilot = self.autopilots[sid] = self.autopilot_cls.create(
                self.ground_truth, **self.autopilot_options)
        if autopilot.frames == 0:  # rovers are named in the order they start driving
            self.rovers += 1
            autopilot.name = "rover" if self.rovers == 1 else f"rover{self.rovers}"
        return autopilot

    def on_undecodable(self, sid, message, exc) -> None:
        """Answer a message that is not a Socket.IO event with a safe command."""
        autopilot = self._driving(sid)
        autopilot.frames += 1
        autopilot.bad_frames += 1
        log.warning("%s: undecodable message of %d %s (frame %d), answered with a safe "
                    "command: %s", autopilot.name, len(message),
                    "characters" if isinstance(message, str) else "bytes", autopilot.frames, exc)
        self.sio.emit(*autopilot.safe_command(), room=sid)

    def on_telemetry(self, sid, data=None):
        autopilot = self._driving(sid)
        event, payload = autopilot.step(data)
        if self.check_ground_truth:
            payload = self._check_ground_truth(sid, autopilot, event, payload)
        self.sio.emit(event, payload, room=sid)
        if (self.recorder is not None and event == "data"
                and getattr(autopilot, "telemetry", None) is not None
                and getattr(autopilot, "rover", None) is not None):
            self._record(autopilot)
        if self.on_step is not None:
            try:
                self.on_step(autopilot, data, event)
            except Exception:  # an observer must not stall the simulator
                log.exception("on_step observer failed")

    def _check_ground_truth(self, sid, autopilot: Any, event: str,
                            payload: dict[str, str]) -> dict[str, str]:
        """Watch the rover's poses for a ground truth of another world: warn once, mark the inset."""
        try:
            check = self.truth_checks.get(sid)
            if check is None:
                check = self.truth_checks[sid] = ground_truth_check.GroundTruthCheck(
                    self.ground_truth)
            telemetry = getattr(autopilot, "telemetry", None)
            if telemetry is not None:
                reason = check.observe(telemetry.pos)
                if reason is not None and self.truth_misfit is None:
                    self.truth_misfit = reason
                    log.warning("%s: %s", autopilot.name, ground_truth_check.misfit_message(
                        self.ground_truth_path or "in use", reason))
                    if self.recorder is not None:
                        ground_truth_check.write_note(self.recorder.folder, self.ground_truth_path,
                                                      self.ground_truth, misfit=reason)
            if check.misfit is not None and event == "data" and payload.get("inset_image1"):
                payload = {**payload,
                           "inset_image1": ground_truth_check.annotate_inset(payload["inset_image1"])}
        except Exception:  # a check must not stall the simulator
            log.exception("ground-truth check failed")
        return payload

    # Recording and snapshots ---------------------------------------------- #
    def _record(self, autopilot: Any) -> None:
        """Save the frame just answered: its JPEG as received and the rover's state."""
        Rover = autopilot.rover
        try:
            self.recorder.write(autopilot.telemetry.jpeg, Rover.steer, Rover.throttle,
                                Rover.brake, Rover.vel, Rover.pos[0], Rover.pos[1],
                                Rover.pitch, Rover.yaw, Rover.roll)
        except OSError as exc:
            self.record_errors.failed(exc, self.recorder.folder)
        else:
            self.record_errors.succeeded(self.recorder.folder)

    def _snapshot(self, autopilot: Any) -> None:
        rover = getattr(autopilot, "rover", None)
        if not self.snapshots or (rover is not None and rover.pos is None):
            return
        prefix = "" if autopilot.name == "rover" else f"{autopilot.name}_"
        try:
            path = save_snapshot(autopilot, self.snapshots, prefix)
        except Exception as exc:  # a full disk, an unwritable folder, ...: driving goes on
            self.snapshot_errors.failed(exc, self.snapshots)
        else:
            log.debug("snapshot written: %s", path)
            self.snapshot_errors.succeeded(self.snapshots)

    def _snapshot_loop(self) -> None:
        while True:
            self.sio.sleep(self.snapshot_every)
            for autopilot in list(self.autopilots.values()):
                self._snapshot(autopilot)

    def final_snapshots(self) -> None:
        """Snapshot every rover still connected (on shutdown)."""
        for autopilot in list(self.autopilots.values()):
            self._snapshot(autopilot)

    def close(self) -> None:
        self.final_snapshots()
        if self.recorder is not None:
            self.recorder.close()

    # Serving -------------------------------------------------------------- #
    def listen(self, host: str, port: int):
        """Bind the listening socket; raises ``PortInUse`` (an OSError) if the port is taken.

        Without ``SO_REUSEPORT`` (eventlet sets it by default): with it, a second server on the
        same port would start listening too, and the simulator's connection would go to either.
        """
        import errno
        import socket

        import eventlet

        try:
            sock = eventlet.listen((host, port), reuse_port=False)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise PortInUse(errno.EADDRINUSE, f"port {port} is in use on {host} (another "
                                "server is listening there; stop it or choose --port)") from exc
            raise
        # Replies go out as several writes in a row (3 chains per frame with
        # the simulator): without TCP_NODELAY, Nagle's algorithm holds each
        # last segment until the peer's delayed ACK, ~40 ms. Accepted sockets
        # inherit the option on Linux.
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return sock

    def serve(self, sock, stop_signals=(signal.SIGINT, signal.SIGTERM)) -> None:
        """Serve until one of ``stop_signals`` arrives (Ctrl-C, SIGTERM) or ``stop()``.

        The signal handlers only set a flag; the main greenlet polls it, so a
        signal that lands while a telemetry handler runs cannot be swallowed
        by the web server's own error handling.
        """
        import eventlet
        import eventlet.wsgi

        def request_stop(signum, frame):
            log.info("signal %d received, stopping", signum)
            self._stop_requested = True

        previous = {sig: signal.signal(sig, request_stop) for sig in stop_signals}
        server = eventlet.spawn(eventlet.wsgi.server, sock, self.app,
                                log_output=log.isEnabledFor(logging.DEBUG),
                                log=logging.getLogger("eventlet.wsgi"))
        try:
            while not self._stop_requested and not server.dead:
                eventlet.sleep(0.1)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            server.kill()
            sock.close()

    def stop(self) -> None:
        """Ask ``serve()`` to return (from another greenlet)."""
        self._stop_requested = True
