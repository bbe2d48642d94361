"""The rover autopilot server: drive the Udacity rover simulator (Autonomous Mode).

The Unity simulator connects to ``ws://127.0.0.1:4567/socket.io/?EIO=4`` and
sends ``telemetry`` events (camera JPEG, pose, samples; every value a string).
Each one is parsed into the connection's ``RoverState``, run through
``perception_step`` and ``decision_step`` and answered with exactly one event:
``data`` (throttle, brake, steering_angle as JSON strings, plus the map and
vision insets as base64 JPEG) or ``pickup``.

Usage::

    python rover_drive.py                      # serve 127.0.0.1:4567... see --help
    python rover_drive.py runs/today           # also save every frame + robot_log.csv
    python rover_drive.py --snapshots out/ --snapshot-every 10
    python rover_drive.py --sim                # headless mission, no Unity needed

Compatibility with the simulator's Socket.IO client (see ``CompatServer``):
the client speaks Engine.IO on an ``EIO=4`` URL but never sends the Socket.IO
CONNECT packet that python-socketio 5 waits for, so a stock server drops all
its events. ``CompatServer`` joins the default namespace as soon as the
Engine.IO connection opens, as python-socketio 4 did.
"""
from __future__ import annotations

import argparse
import dataclasses
import io
import json
import logging
import math
import os
import signal
import sys
import tempfile
import time
import warnings
from importlib import metadata
from pathlib import Path

import numpy as np

from decision import decision_step
from perception import perception_step, segment
from roversim.recording import RecordingWriter
from supporting_functions import (DEFAULT_GROUND_TRUTH, JpegCache, MapStats, RoverState, Telemetry, TelemetryError, create_output_images,
                                  encode_jpeg_b64, load_ground_truth,
                                  map_statistics, map_view, parse_telemetry, tune_malloc,
                                  update_rover)
from safeguards import ground_truth_check
from safeguards.write_errors import WriteErrors
from safeguards.server_guard import (MAX_MESSAGE_BYTES, OriginGuard, UndecodableMessage,
                          guarded_packet_class, harden_eventlet_websocket)

log = logging.getLogger("rover_drive")
# The issue asks for eventlet (as the starter used); its import-time
# deprecation notice is not news to our users.
warnings.filterwarnings("ignore", message=r"\s*Eventlet is deprecated")

DEFAULT_HOST = "127.0.0.1"  # loopback: nobody else drives the rover
DEFAULT_PORT = 4567


# --------------------------------------------------------------------------- #
# Socket.IO compatibility with the Unity client
# --------------------------------------------------------------------------- #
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


# --------------------------------------------------------------------------- #
# Commands
# --------------------------------------------------------------------------- #
def command_value(value: float) -> str:
    """A command value as the simulator needs it: a plain decimal string.

    Never "nan"/"inf" (Unity's float.Parse rejects them and the lock-step
    chain dies) and never an exponent: non-finite values become "0".
    """
    value = float(value)
    if not math.isfinite(value):
        return "0"
    text = f"{value:.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def data_payload(throttle: float, brake: float, steer: float,
                 inset1: str = "", inset2: str = "") -> dict[str, str]:
    """The ``data`` event: every value a JSON string, as the simulator requires."""
    return {"throttle": command_value(throttle), "brake": command_value(brake),
            "steering_angle": command_value(steer),
            "inset_image1": inset1, "inset_image2": inset2}


# --------------------------------------------------------------------------- #
# Per-connection autopilot
# --------------------------------------------------------------------------- #
@dataclasses.dataclass
class Frame:
    """A distinct camera frame: (base64, rgb, jpeg), ``segment()`` of it, the vision inset."""

    decoded: tuple[str, np.ndarray, bytes]
    segmentation: tuple
    vision_b64: str | None = None


@dataclasses.dataclass
class Autopilot:
    """One rover's autopilot: its state plus bookkeeping for logs and snapshots."""

    rover: RoverState
    name: str = "rover"
    frames: int = 0
    bad_frames: int = 0
    pickups_sent: int = 0
    stats: MapStats | None = None
    # The simulator sends each rendered frame on every chain (3 with Unity):
    # decoding, segmenting and encoding the same image again would give the
    # same result, so the last distinct frame's are kept.
    last_frame: "Frame | None" = None
    # The telemetry just answered, or None if it was rejected (safe command).
    telemetry: "Telemetry | None" = None
    # The last accepted telemetry's data (a copy) and its parse: parse_telemetry is a
    # pure function of the data, so equal data (a repeated telemetry) reuses it.
    _last_data: "dict | None" = dataclasses.field(default=None, repr=False)
    _last_telemetry: "Telemetry | None" = dataclasses.field(default=None, repr=False)
    # The map inset's JPEG: a view equal to the last one encoded is not encoded again. (The
    # vision inset is encoded once per distinct frame already: see Frame.vision_b64.)
    map_jpeg: JpegCache = dataclasses.field(default_factory=JpegCache, repr=False)
    _fps_frames: int = 0
    _fps_t0: float = dataclasses.field(default_factory=time.monotonic)

    @classmethod
    def create(cls, ground_truth: np.ndarray, name: str = "rover") -> "Autopilot":
        return cls(RoverState(ground_truth=ground_truth), name=name)

    def safe_command(self) -> tuple[str, dict[str, str]]:
        """Throttle 0, brake on, steer 0: the answer to anything unusable."""
        return "data", data_payload(0, self.rover.brake_set, 0)

    def step(self, data: object, now: float | None = None) -> tuple[str, dict[str, str]]:
        """Answer one telemetry event: ("data", payload) or ("pickup", {}).

        Never raises: a bad frame is logged and answered with
        ``safe_command``; the state and map are kept.
        """
        Rover = self.rover
        self.frames += 1
        self.telemetry = None
        last = self.last_frame
        try:
            if self._last_data is not None and data == self._last_data:
                telemetry = self._last_telemetry
            else:
                telemetry = parse_telemetry(data, decoded=last.decoded if last else None)
                self._last_data, self._last_telemetry = dict(data), telemetry
        except TelemetryError as exc:
            self.bad_frames += 1
            log.warning("%s: bad telemetry (frame %d), answered with a safe command: %s",
                        self.name, self.frames, exc)
            self._log_rate()
            return self.safe_command()
        try:
            update_rover(Rover, telemetry, time.time() if now is None else now)
            if last is None or telemetry.img is not last.decoded[1]:
                last = self.last_frame = Frame((data["image"], telemetry.img, telemetry.jpeg),
                                                 segment(telemetry.img))
            self.drive(telemetry, last)
            pickup = Rover.send_pickup and telemetry.near_sample and not telemetry.picking_up
            Rover.send_pickup = False
            if pickup:
                self.pickups_sent += 1
                self.telemetry = telemetry
                log.info("%s: picking up the sample near (%.1f, %.1f)", self.name, *Rover.pos)
                return "pickup", {}
            self.stats = map_statistics(Rover.worldmap, Rover.ground_truth, Rover.samples_pos)
            if last.vision_b64 is None:  # the vision image depends on the segmentation alone
                last.vision_b64 = encode_jpeg_b64(Rover.vision_image)
            inset1, inset2 = create_output_images(Rover, self.stats, vision_b64=last.vision_b64,
                                                  map_jpeg=self.map_jpeg)
            self.telemetry = telemetry
            return "data", data_payload(Rover.throttle, Rover.brake, Rover.steer, inset1, inset2)
        except Exception:  # a bug must not stall the simulator
            self.bad_frames += 1
            log.exception("%s: autopilot failed on frame %d; answered with a safe command",
                          self.name, self.frames)
            return self.safe_command()
        finally:
            self._fps_frames += 1
            if log.isEnabledFor(logging.DEBUG) and Rover.pos is not None:
                log.debug("%s: frame %d mode=%s pos=(%.2f, %.2f) yaw=%.1f vel=%.2f "
                          "throttle=%.2f brake=%.1f steer=%.2f nav_px=%d", self.name,
                          self.frames, Rover.mode, *Rover.pos, Rover.yaw, Rover.vel,
                          Rover.throttle, Rover.brake, Rover.steer,
                          0 if Rover.nav_angles is None else len(Rover.nav_angles))
            self._log_rate()

    def drive(self, telemetry: Telemetry, frame: Frame) -> None:
        """Perception and decision for one accepted telemetry, already copied into ``rover``.

        The report's pipeline: ``perception_step`` (with the frame's cached segmentation)
        then ``decision_step``. Another autopilot overrides this; it sets ``rover.throttle``,
        ``brake``, ``steer`` and ``send_pickup``, and keeps ``rover.worldmap`` in the
        starter's format so that scoring and the map inset work unchanged.
        """
        perception_step(self.rover, segmentation=frame.segmentation)
        decision_step(self.rover)

    @property
    def completed(self) -> bool:
        """Whether the autopilot considers its mission done (the report's never is)."""
        return False

    def _log_rate(self) -> None:
        elapsed = time.monotonic() - self._fps_t0
        if elapsed < 1.0:
            return
        Rover, stats = self.rover, self.stats
        if Rover.pos is not None and stats is not None:
            log.info("%s: %.1f fps mode=%s pos=(%.1f, %.1f) yaw=%.0f mapped=%.1f%% "
                     "fidelity=%.1f%% rocks located=%d collected=%d", self.name,
                     self._fps_frames / elapsed, Rover.mode, *Rover.pos, Rover.yaw,
                     stats.mapped, stats.fidelity, stats.located, Rover.samples_collected)
        self._fps_frames, self._fps_t0 = 0, time.monotonic()

    def summary(self) -> dict:
        """Scores and counters, JSON-ready."""
        Rover = self.rover
        stats = self.stats or map_statistics(Rover.worldmap, Rover.ground_truth, Rover.samples_pos)
        return {**stats.as_dict(), "rocks_collected": Rover.samples_collected,
                "frames": self.frames, "bad_frames": self.bad_frames,
                "pickups_sent": self.pickups_sent, "mode": Rover.mode,
                "position": list(Rover.pos) if Rover.pos else None}


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, write) -> None:
    """Write via a temporary file in the same folder, then rename over ``path``.

    The file gets the mode a plain ``open()`` would give (0666 minus the
    umask), not the temporary file's 0600.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_snapshot(autopilot: Autopilot, directory: Path, prefix: str = "") -> Path:
    """Write ``<prefix>map.png`` (the map view), ``<prefix>worldmap.npy`` (raw
    float32 world map, [y, x, (obstacle, rock, navigable)]) and
    ``<prefix>stats.json``, each atomically. Returns the PNG path."""
    import cv2

    directory.mkdir(parents=True, exist_ok=True)
    view = map_view(autopilot.rover)
    ok, png = cv2.imencode(".png", cv2.cvtColor(view, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    png_path = directory / f"{prefix}map.png"
    _atomic_write(png_path, lambda f: f.write(png.tobytes()))
    # Saved to memory first: np.save straight to a file reports a full disk as an
    # OSError without errno ("... requested and ... written"), not as ENOSPC.
    npy = io.BytesIO()
    np.save(npy, autopilot.rover.worldmap)
    _atomic_write(directory / f"{prefix}worldmap.npy", lambda f: f.write(npy.getbuffer()))
    summary = json.dumps(autopilot.summary(), indent=2).encode()
    _atomic_write(directory / f"{prefix}stats.json", lambda f: f.write(summary))
    return png_path


#: ``--autopilot`` choices: name -> "module:class" of an ``Autopilot`` (sub)class.
AUTOPILOTS = {"report": "rover_drive:Autopilot", "explorer": "explorer.autopilot:ExplorerAutopilot"}
DEFAULT_AUTOPILOT = "report"


def warm_up(ground_truth: np.ndarray) -> float:
    """Run the report's pipeline once on a synthetic frame, so that the compiled kernels
    (kernels.py) are compiled or loaded from numba's disk cache now rather than in the
    first telemetry; returns the seconds it took. Only module-level caches that check
    their inputs are touched."""
    import base64

    import cv2

    t0 = time.perf_counter()
    frame = np.zeros((160, 320, 3), np.uint8)
    frame[80:, :] = (180, 170, 160)  # some navigable ground
    frame[100:110, 150:160] = (200, 170, 20)  # and a gold rock
    ok, jpeg = cv2.imencode(".jpg", frame)
    data = {"steering_angle": "0", "throttle": "0", "brake": "0", "speed": "0",
            "position": "100;100", "pitch": "0", "yaw": "0", "roll": "0", "near_sample": "0",
            "picking_up": "0", "sample_count": "1", "samples_x": "101", "samples_y": "100",
            "image": base64.b64encode(jpeg.tobytes()).decode("ascii")}
    autopilot = Autopilot.create(ground_truth, name="warm-up")
    autopilot.step(data, now=0.0)
    autopilot.step(data, now=0.0)  # the repeated-telemetry path too
    return time.perf_counter() - t0


def autopilot_class(name: str = DEFAULT_AUTOPILOT) -> type[Autopilot]:
    """The ``Autopilot`` class registered as ``name`` (ValueError for an unknown name)."""
    import importlib

    try:
        module, cls = AUTOPILOTS[name].split(":")
    except KeyError:
        raise ValueError(f"unknown autopilot {name!r}; choose from {', '.join(AUTOPILOTS)}") from None
    if module == "rover_drive":  # this file, also when it runs as __main__
        return globals()[cls]
    return getattr(importlib.import_module(module), cls)


# --------------------------------------------------------------------------- #
# The server
# --------------------------------------------------------------------------- #
class RoverServer:
    """Socket.IO server (python-socketio + Flask, eventlet) driving simulator rovers.

    One ``Autopilot`` per connection, kept in ``self.autopilots`` by sid.
    """

    def __init__(self, ground_truth: np.ndarray, image_folder: Path | None = None,
                 snapshots: Path | None = None, snapshot_every: float | None = None,
                 autopilot: str = DEFAULT_AUTOPILOT, ground_truth_path: Path | None = None,
                 autopilot_options: dict | None = None):
        from flask import Flask
        import socketio

        self.autopilot_cls = autopilot_class(autopilot)
        self.autopilot_options = dict(autopilot_options or {})
        self.ground_truth = ground_truth
        self.snapshots = snapshots
        self.snapshot_every = snapshot_every
        self.autopilots: dict[str, Autopilot] = {}
        self.finished: list[Autopilot] = []  # disconnected rovers, for reports
        self.connections = 0
        self.rovers = 0  # connections that sent telemetry
        self.recorder = (RecordingWriter(image_folder, image_subdir="", prefix="")
                         if image_folder is not None else None)
        # Whether the ground truth fits the world driven (ground_truth_check.py).
        self.ground_truth_path = ground_truth_path
        self.truth_checks: dict[str, ground_truth_check.GroundTruthCheck] = {}
        self.truth_misfit: str | None = None  # logged once per server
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

    def _driving(self, sid) -> Autopilot:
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
        payload = self._check_ground_truth(sid, autopilot, event, payload)
        self.sio.emit(event, payload, room=sid)
        if self.recorder is not None and event == "data" and autopilot.telemetry is not None:
            self._record(autopilot)
        if self.on_step is not None:
            try:
                self.on_step(autopilot, data, event)
            except Exception:  # an observer must not stall the simulator
                log.exception("on_step observer failed")

    def _check_ground_truth(self, sid, autopilot: Autopilot, event: str,
                            payload: dict[str, str]) -> dict[str, str]:
        """Watch the rover's poses for a ground truth of another world: warn once, mark the inset."""
        try:
            check = self.truth_checks.get(sid)
            if check is None:
                check = self.truth_checks[sid] = ground_truth_check.GroundTruthCheck(
                    self.ground_truth)
            if autopilot.telemetry is not None:
                reason = check.observe(autopilot.telemetry.pos)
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
    def _record(self, autopilot: Autopilot) -> None:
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

    def _snapshot(self, autopilot: Autopilot) -> None:
        if not self.snapshots or autopilot.rover.pos is None:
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
        """Bind the listening socket (raises OSError if the port is taken)."""
        import socket

        import eventlet

        sock = eventlet.listen((host, port))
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


def autopilot_options(args: argparse.Namespace, fps: float | None = None) -> dict:
    """Keyword options for ``Autopilot.create`` from the command line (the explorer's)."""
    if args.autopilot != "explorer":
        return {}
    options = {"fps": fps if fps is not None else args.frame_rate}
    if args.time_budget is not None:
        options["time_budget"] = args.time_budget
    return options


def start_view(server: RoverServer, port: int):
    """Serve the live browser view of ``server`` on 127.0.0.1:``port`` (``liveview``)."""
    from liveview import LiveView

    view = LiveView(server, port=port)
    view.start()
    return view


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description="Autopilot server for the Udacity rover simulator (Autonomous Mode). "
                    "Start it, then choose Autonomous Mode in the simulator; or run a "
                    "headless mission with --sim.")
    parser.add_argument("image_folder", nargs="?", type=Path, default=None,
                        help="save every camera frame here (as the Udacity starter does) "
                             "plus robot_log.csv in the training-mode format, for replay.py")
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help="address to listen on (default: %(default)s, loopback only: "
                             "the simulator on this machine connects there and nobody else "
                             "can). To drive a simulator on another machine use --host "
                             "0.0.0.0 (all interfaces): anyone who can reach the port can "
                             "then drive the rover")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help="TCP port (default: %(default)s, the simulator's)")
    parser.add_argument("--ground-truth", type=Path,
                        default=ground_truth_check.default_ground_truth_path(DEFAULT_GROUND_TRUTH),
                        help="map_bw.png to score mapping against (default: $%s if set, "
                             "else the project's generated world, calibration_images/map_bw.png;"
                             " now: %%(default)s). With the Unity simulator use Udacity's "
                             "calibration_images/map_bw.png, or set it once: export "
                             "%s=path/to/map_bw.png. A ground truth that does not fit the world "
                             "driven is reported in the log and in the map inset"
                             % (ground_truth_check.ENV_VAR, ground_truth_check.ENV_VAR))
    parser.add_argument("--snapshots", type=Path, default=None, metavar="DIR",
                        help="write map.png, worldmap.npy and stats.json here (atomically), "
                             "every --snapshot-every seconds and on disconnect/Ctrl-C/SIGTERM")
    parser.add_argument("--snapshot-every", type=float, default=None, metavar="SECONDS",
                        help="period of the snapshots in wall-clock seconds (default: only "
                             "on disconnect and shutdown)")
    parser.add_argument("--autopilot", choices=sorted(AUTOPILOTS), default=DEFAULT_AUTOPILOT,
                        help="which autopilot drives: 'report' (default), the report's "
                             "faithful perception and decision; 'explorer', mapping with an "
                             "evidence grid, frontier planning, sample collection and return "
                             "home")
    parser.add_argument("--time-budget", type=float, default=None, metavar="SECONDS",
                        help="explorer: simulated seconds after which it stops exploring and "
                             "drives home (default: 750); it counts frames, never the wall clock")
    parser.add_argument("--frame-rate", type=float, default=30.0, metavar="FPS",
                        help="explorer, with Unity: the simulator's frames per second, which "
                             "turns its frame count into simulated seconds (default: "
                             "%(default)s; --sim uses --fps)")
    parser.add_argument("--view", action="store_true",
                        help="serve a live view (camera, vision image, world map with the "
                             "track, figures) in the browser on loopback; the URL is logged")
    parser.add_argument("--view-port", type=int, default=4568, metavar="PORT",
                        help="port of the live view on 127.0.0.1 (default: %(default)s; 0 = "
                             "any free port)")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="log every frame (mode, pose, commands) and the protocol")
    parser.add_argument("--sim", action="store_true",
                        help="run a headless mission instead: this server on a free loopback "
                             "port drives roversim, no Unity needed (roversim/mission.py owns "
                             "the mission; 'python rover_drive.py --sim --help' lists its "
                             "options)")
    return parser


def setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    for noisy in ("socketio", "engineio", "eventlet.wsgi"):
        logging.getLogger(noisy).setLevel(logging.INFO if verbose else logging.WARNING)


def start_up(verbose: bool) -> int | None:
    """Logging, memory tuning and the python-socketio version check; an exit code on failure."""
    setup_logging(verbose)
    tune_malloc()
    problem = check_socketio_versions()
    if problem:
        log.error("cannot serve the simulator: %s", problem)
        return 2
    return None


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--sim" in argv:  # the headless mission owns its options and its run
        from roversim.mission import main as mission_main

        return mission_main(argv)
    args = build_parser().parse_args(argv)
    problem = start_up(args.verbose)
    if problem is not None:
        return problem
    try:
        ground_truth = load_ground_truth(args.ground_truth)
    except (OSError, ValueError) as exc:
        log.error("%s", exc)
        return 2
    log.debug("compiled kernels ready in %.2f s", warm_up(ground_truth))
    try:
        server = RoverServer(ground_truth, image_folder=args.image_folder,
                             snapshots=args.snapshots, snapshot_every=args.snapshot_every,
                             autopilot=args.autopilot, ground_truth_path=args.ground_truth,
                             autopilot_options=autopilot_options(args))
    except OSError as exc:  # the recording folder: found now, not mid-mission
        if args.image_folder is not None:
            log.error("cannot record into %s: %s", args.image_folder, exc)
        else:
            log.error("cannot start the server: %s", exc)
        return 2
    try:
        sock = server.listen(args.host, args.port)
    except OSError as exc:
        log.error("cannot listen on %s:%d: %s", args.host, args.port, exc)
        return 2
    log.info("autopilot listening on %s:%d; choose Autonomous Mode in the simulator",
             args.host, args.port)
    log.info("scoring against %s%s", args.ground_truth,
             " (Udacity's map)" if ground_truth_check.is_udacity_map(ground_truth) else "")
    view = start_view(server, args.view_port) if args.view else None
    try:
        server.serve(sock)
    finally:
        if view is not None:
            view.stop()
        server.close()
        log.info("stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
