"""``SimClient``: run a :class:`~roversim.simulator.RoverSim` as a Socket.IO client exactly like the
Unity simulator's ``SocketIOComponent`` + ``CommandServer`` (``../shared/docs/unity-simulator.md``
sections 0 and 2), over a raw websocket.

Protocol as Unity does it:

* connect to ``ws://HOST:PORT/socket.io/?EIO=4&transport=websocket`` (no polling handshake),
  retrying until ``connect_timeout`` (Unity retries forever);
* never send ``40`` (Socket.IO CONNECT); events are ``42["telemetry",{...}]``;
* answer a server ping ``2`` with ``3``; send an own ping ``2`` every 25 s (pongs ignored);
* ignore ``40``, ``41``, ACKs, binary frames and events on other namespaces;
* ``open`` fires twice per connection (websocket OnOpen, then the Engine.IO OPEN packet), each
  emitting one telemetry;
* every handled ``data``/``manual``/``pickup``/``fixed_turn`` emits exactly one telemetry; a
  handler that throws (:class:`~roversim.wire.UnityHandlerError`) emits none (counted, logged);
  unknown events (``get_samples``) are ignored without a reply.

Two paces. ``pace="lockstep"`` (the default) is deterministic lock-step (our choice; Unity's
real frame pacing is wall-clock): the simulation
advances one frame once every outstanding telemetry has been answered, and the events handled
meanwhile each get one telemetry of the *next* frame. From frame 1 on the first telemetry of a
frame can go out at once and the others as soon as it is answered (``predict``; by
default all together): the server sees the same messages in the same order either
way, and the client renders the next frame ahead while the server works on the others. Events beyond the outstanding count (the Udacity starter's connect-time ``data``)
are handled in the current frame; in frame 0 the client waits until ``connect_events`` such
extra events arrived or ``connect_grace`` s of wall time passed, so the starter server yields
3 chains per frame as with the real simulator.

``pace="realtime"`` is Unity's pacing (:meth:`SimClient.run`, ``_run_realtime``): the simulated
clock follows the wall clock, ``speed`` simulated seconds per wall-clock second; frame n is
due at wall time ``t0 + n / (fps * speed)`` and the physics steps every frame (``1/fps`` s of
simulated time, as in lock-step), late or not, while only the frames that go out in a
telemetry are rendered. Each chain sends its next telemetry, of the frame current then, as
soon as its answer arrived, and that answer's command applies to the frame current when it
arrives; a chain whose answer comes back while its telemetry's frame is still current waits
for the next frame (Unity emits at most one telemetry per chain per rendered frame, from its
main loop). A slow autopilot misses frames, as in Unity.

Answers are paired with telemetries in order (one connection, answered in order); the first
``connect_events`` handled events are taken as the server's connect-time events (the starter's
``data``), not answers. The report's ``answer_latency_ms_p50``/``_p99`` (sending a telemetry to
handling its answer), ``telemetries_per_frame`` (answers per simulated frame, mean) and
``frames_unanswered`` (frames during which no answer arrived) come from that pairing, at
either pace.

Transport: ``websocket-client`` does the opening handshake; the frames are then read and
written here (:class:`_RawWebSocket`, RFC 6455 with :func:`~roversim.wire.ws_client_frame` /
:class:`~roversim.wire.WsFrameReader`): the telemetries of a frame go out masked (a fresh key
per frame) in a single ``send``, and a ``recv`` takes whatever has arrived, so the ~60 kB
replies cost one or two system calls instead of a dozen (same bytes on the wire).

The report's ``timing_ms_per_frame`` says where the wall time went, per simulated frame:
``dynamics`` (physics and game logic), ``render`` (camera + JPEG), ``telemetry`` (numbers,
base64, JSON), ``callback`` (progress / recording), ``send``, ``wait`` (blocked until the
server's answers arrive: the server's time plus the transport), ``receive`` (reading and
unframing), ``handle`` (packet and command parsing, applying commands) and ``other``.
"""
from __future__ import annotations

import array
import collections
import datetime as _dt
import logging
import math
import select
import socket
import struct
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import websocket

from .simulator import RoverSim
from .wire import (WS_BINARY, WS_CLOSE, WS_CONT, WS_PING, WS_PONG, WS_TEXT, UnityHandlerError,
                   WsFrameReader, client_url, decode_packet, encode_event, parse_command,
                   ws_client_frame)

logger = logging.getLogger(__name__)

__all__ = ["SimClient"]

#: ``on_frame(telemetry, info)``; at ``pace="realtime"`` ``telemetry`` is None (the frames
#: nobody is sent are not rendered)
FrameCallback = Callable[[dict[str, str] | None, dict[str, Any]], None]

PACES = ("lockstep", "realtime")  #: see the module docstring


def add_pace_options(parser: Any, who: str = "the autopilot") -> None:
    """``--pace`` and ``--speed``, as every command that runs the simulator takes them."""
    parser.add_argument("--pace", choices=PACES, default="lockstep",
                        help=f"lockstep (default): a frame advances once every outstanding "
                             f"telemetry is answered (deterministic, as fast as {who} answers); "
                             f"realtime: the simulated clock follows the wall clock as in Unity, "
                             f"each chain sends the newest frame as soon as its answer arrived, "
                             f"and a slow {who.split()[-1]} misses frames")
    parser.add_argument("--speed", type=float, default=None, metavar="K",
                        help="with --pace realtime: simulated seconds per wall-clock second "
                             "(default 1, as Unity; e.g. 4 for a fast Unity-like check)")
    parser.add_argument("--chains", type=int, choices=(1, 2, 3), default=None, metavar="N",
                        help="with --pace realtime: telemetry chains that run at once (default 3, "
                             "as Unity with the starter server: 'open' twice and the server's "
                             "connect-time data); 1 or 2 end the others, as a server that sends "
                             "no connect-time data (2) would see")


def pace_errors(args: Any) -> str | None:
    """What is wrong with ``--pace`` / ``--speed`` / ``--chains`` together, or None."""
    realtime = getattr(args, "pace", "lockstep") == "realtime"
    if args.speed is not None and not realtime:
        return "--speed sets the real-time clock: use it with --pace realtime"
    if args.speed is not None and not (math.isfinite(args.speed) and args.speed > 0):
        return "--speed must be a positive number of simulated seconds per wall second"
    if getattr(args, "chains", None) is not None and not realtime:
        return "--chains is a real-time option: use it with --pace realtime (lock-step runs 3)"
    return None


def pace_argv(args: Any) -> list[str]:
    """The pace options to pass on to the next command down (none in lock-step)."""
    if getattr(args, "pace", "lockstep") != "realtime":
        return []
    out = ["--pace", "realtime", "--speed", repr(1.0 if args.speed is None else float(args.speed))]
    if getattr(args, "chains", None) is not None:
        out += ["--chains", str(args.chains)]
    return out

#: phases of ``timing_ms_per_frame`` in the report (see the module docstring)
PHASES = ("dynamics", "render", "telemetry", "callback", "send", "wait", "receive", "handle", "predict",
          "other")


class _Closed(Exception):
    """The server closed the websocket (close frame or end of stream)."""


class _RawWebSocket:
    """The client side of an open websocket, frames read and written directly on the socket.

    ``sock`` is the connected socket after the opening handshake (nothing read beyond it).
    Text messages come back as ``str``, binary ones as ``bytes``; pings are answered with a
    pong, pongs dropped, fragmented messages reassembled. ``waited`` accumulates the seconds
    spent blocked waiting for data (the other side's time).
    """

    RECV_SIZE = 1 << 18
    SEND_TIMEOUT = 10.0  #: s
    SEND_BUFFER = 1 << 19  #: bytes of socket send buffer asked for

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        sock.setblocking(False)
        try:  # a frame's telemetries (~80 kB) fit: the write does not wait for the server to read
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.SEND_BUFFER)
        except OSError:  # pragma: no cover - capped by the system; the default works too
            pass
        self.reader = WsFrameReader()
        self._poll = select.poll()
        self._poll.register(sock, select.POLLIN)
        self._rbuf = bytearray(self.RECV_SIZE)  # recv_into: no 256 kB allocation per call
        self._rview = memoryview(self._rbuf)
        self._fragments: list[bytes] = []
        self._fragment_opcode = WS_TEXT
        self.waited = 0.0

    # ------------------------------------------------------------------ writing
    def send_text(self, text: str, copies: int = 1) -> None:
        """Send ``text`` as ``copies`` masked frames (a fresh mask key each), in one write."""
        payload = text.encode("utf-8")
        self._sendall(b"".join(ws_client_frame(payload, WS_TEXT) for _ in range(copies)))

    def send_frame(self, payload: bytes, opcode: int) -> None:
        self._sendall(ws_client_frame(payload, opcode))

    def _sendall(self, data: bytes) -> None:
        """Write all of ``data``; TimeoutError if the peer takes nothing for SEND_TIMEOUT s."""
        view = memoryview(data)
        while view:
            try:
                n = self.sock.send(view)
            except BlockingIOError:
                if not select.select([], [self.sock], [], self.SEND_TIMEOUT)[1]:
                    raise TimeoutError(f"the server took no data for {self.SEND_TIMEOUT:g} s") from None
                continue
            view = view[n:]

    # ------------------------------------------------------------------ reading
    def _fill(self, timeout: float) -> bool:
        """Read what has arrived, waiting up to ``timeout`` s; False on timeout."""
        try:
            n = self.sock.recv_into(self._rbuf)
        except BlockingIOError:
            t0 = time.perf_counter()
            ready = self._poll.poll(max(0.0, timeout) * 1000.0)
            self.waited += time.perf_counter() - t0
            if not ready:
                return False
            try:
                n = self.sock.recv_into(self._rbuf)
            except BlockingIOError:  # pragma: no cover - spurious wake-up
                return False
        if not n:
            raise _Closed("connection closed")
        self.reader.feed(self._rview[:n])
        return True

    def recv(self, timeout: float) -> str | bytes | None:
        """The next message (None if none completed within ``timeout`` s).

        Raises :class:`_Closed` on a close frame or the end of the stream, OSError on errors.
        """
        deadline = None
        while True:
            frame = self.reader.frame()
            if frame is None:
                if deadline is None:
                    deadline = time.monotonic() + timeout
                    left = timeout
                else:
                    left = deadline - time.monotonic()
                if not self._fill(left):
                    return None
                continue
            fin, opcode, payload = frame
            if opcode == WS_PING:
                self.send_frame(payload, WS_PONG)
                continue
            if opcode == WS_PONG:
                continue
            if opcode == WS_CLOSE:
                code = struct.unpack("!H", payload[:2])[0] if len(payload) >= 2 else None
                raise _Closed(f"close frame{'' if code is None else f' {code}'}")
            if opcode == WS_CONT:
                self._fragments.append(payload)
                if not fin:
                    continue
                payload = b"".join(self._fragments)
                self._fragments = []
                opcode = self._fragment_opcode
            elif not fin:
                self._fragments = [payload]
                self._fragment_opcode = opcode
                continue
            if opcode == WS_TEXT:
                return payload.decode("utf-8", "replace")
            if opcode == WS_BINARY:
                return payload
            # unknown opcodes are ignored

    def close(self, timeout: float = 1.0) -> None:
        """Send a close frame, wait up to ``timeout`` s for the server's, close the socket."""
        try:
            self.send_frame(struct.pack("!H", 1000), WS_CLOSE)
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                if self.recv(deadline - time.monotonic()) is None:
                    break
        except (_Closed, OSError):
            pass
        finally:
            try:
                self.sock.close()
            except OSError:  # pragma: no cover
                pass


def _percentile(values: Sequence[float], q: float) -> float | None:
    """The ``q``-th percentile of ``values`` (linear interpolation, as NumPy's default);
    None when there are none."""
    if not values:
        return None
    s = sorted(values)
    pos = (len(s) - 1) * q / 100.0
    lo = int(math.floor(pos))
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def _ms(seconds: float | None, digits: int = 3) -> float | None:
    return None if seconds is None else round(seconds * 1e3, digits)


def _recording_writer(folder: str | Path, separator: str) -> Any:
    from formats.recording import RecordingWriter

    return RecordingWriter(folder, separator=separator)


def record_frame(writer: Any, sim: Any, start_stamp: _dt.datetime) -> None:
    """Write ``sim``'s current frame (its JPEG and pose, the inputs it applied) as one
    recording row, stamped ``start_stamp`` + the simulated time."""
    d = sim.dynamics
    th, br, st = sim.applied
    writer.write(
        sim.image_jpeg(), st, th, br, d.speed, d.x, d.y, d.pitch_unity, d.yaw, d.roll_unity,
        start_stamp + _dt.timedelta(seconds=sim.time),
    )


def _write_recording_extras(folder: Path, sim: Any) -> None:
    """Beside the Udacity files, what ``replay.py`` needs to score the run:
    ``map_bw.png`` (the world's ground truth) and ``samples.json`` (the
    samples' [x, y] positions at the start)."""
    import json

    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / "map_bw.png"), sim.world.map_bw())
    (folder / "samples.json").write_text(json.dumps([[s.x, s.y] for s in sim.samples]) + "\n")


class SimClient:
    """The simulator as a Socket.IO client of an autopilot server (lock-step, as fast as it
    answers, or real time, as Unity).

    Args:
        sim: the simulator (its ``locale``/``separator`` also select the command culture).
        host, port: the autopilot server (Udacity: 127.0.0.1:4567).
        connect_timeout: s of wall time to keep retrying the first connection.
        retry_interval: s between connection attempts.
        stall_timeout: s of wall time without any message while waiting for answers
            before the run is stopped as stalled.
        ping_interval: s between the client's own Engine.IO pings (Unity: 25).
        connect_grace: s to wait in frame 0 for connect-time events beyond the answers (the
            starter server's connect-time ``data`` comes at once; the wait only keeps a slow
            machine deterministic, and costs this much once with a server that sends none).
        connect_events: extra events expected at connect (Udacity starter: 1 ``data``).
        predict: from frame 1 on, send a frame's first telemetry, and its other ones as soon
            as the first is answered; meanwhile render the next frame ahead with the command
            just received (:meth:`RoverSim.predict`), used only if it is exactly the frame
            the final command gives. The server sees the same messages in the same order and
            answers alike, so the run is the same; its answer to the first telemetry is not
            held back behind the others, and the rendering overlaps its work on them. That
            can pay when a core is free; on a loaded machine the two extra hand-offs per
            frame cost more (measured: 15-30 % slower at load 12-20 on 2 cores), hence off by
            default. ``"auto"`` times the frames both ways in blocks of ``PREDICT_BLOCK`` and
            keeps the faster (trying the other every ``PREDICT_EXPLORE`` blocks); under heavy
            load its measurements are too noisy to choose well. Which way a frame goes never
            changes the run. Lock-step only.
        pace: ``"lockstep"`` (deterministic, as fast as the server answers) or ``"realtime"``
            (the simulated clock follows the wall clock, as Unity; see the module docstring).
        speed: at ``pace="realtime"``, simulated seconds per wall-clock second (> 0; 1 = Unity,
            more = faster Unity-like checks); ignored in lock-step.
    """

    HOLD_TIMEOUT = 0.5  #: s of wall time the other telemetries of a frame wait for the first's answer
    PREDICT_BLOCK = 60  #: frames per measurement block of predict="auto"
    PREDICT_EXPLORE = 5  #: predict="auto" tries the slower way again every this many blocks

    def __init__(
        self,
        sim: RoverSim,
        host: str = "127.0.0.1",
        port: int = 4567,
        connect_timeout: float = 30.0,
        retry_interval: float = 0.5,
        stall_timeout: float = 10.0,
        ping_interval: float = 25.0,
        connect_grace: float = 2.0,
        connect_events: int = 1,
        predict: bool | str = False,
        pace: str = "lockstep",
        speed: float = 1.0,
        chains: int = 3,
    ) -> None:
        self.sim = sim
        self.url = client_url(host, port)
        self.connect_timeout = connect_timeout
        self.retry_interval = retry_interval
        self.stall_timeout = stall_timeout
        self.ping_interval = ping_interval
        self.connect_grace = connect_grace
        self.connect_events = connect_events
        if predict not in (True, False, "auto"):
            raise ValueError(f"predict must be True, False or 'auto', not {predict!r}")
        self.predict = predict
        if pace not in PACES:
            raise ValueError(f"pace must be one of {PACES}, not {pace!r}")
        speed = float(speed)
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a positive number of simulated s per wall s, not {speed!r}")
        self.pace = pace
        self.speed = speed
        if chains not in (1, 2, 3):
            raise ValueError(f"chains must be 1, 2 or 3, not {chains!r}")
        if chains != 3 and pace != "realtime":
            raise ValueError("chains other than 3 are a real-time option (pace='realtime')")
        self.chains = chains
        self.ws: _RawWebSocket | None = None
        self._reset_counters()

    def _reset_counters(self) -> None:
        self.telemetries_sent = 0
        self.chains_ended = 0  # chains not started ('open' #2, answers) because ``chains`` ran
        self.replies = 0  # handled events (data/manual/pickup/fixed_turn)
        self.events_received = 0  # every Socket.IO event, incl. ignored and failing ones
        self.ignored_events: dict[str, int] = {}
        self.handler_errors = 0
        self.handler_error_messages: list[str] = []
        self.pings_answered = 0
        self.invalid_packets = 0
        self.sent_frames: list[str] = []  # for tests / debugging (kept short)
        self.map_inset: object = None  # the last data event's inset_image1 (the world-map inset)
        self.map_insets = 0  # data events received
        self.timing: dict[str, float] = dict.fromkeys(PHASES, 0.0)  # s, see PHASES
        # pairing answers with telemetries (both paces; see the module docstring)
        self._outstanding: collections.deque[tuple[float, int]] = collections.deque()  # (perf_counter s, frame)
        self._connect_extras = max(0, int(self.connect_events))  # connect-time events still expected
        self._answer_frame: int | None = None  # frame of the telemetry the last event answered
        self.answers = 0  # handled events paired with a telemetry
        # s from sending a telemetry to handling its answer; 4 bytes each (a list of floats
        # took 32: a long mission's memory grew by a megabyte every few minutes)
        self.latencies = array.array("f")
        self._answered_frames = 0  # distinct frames during which an answer arrived
        self._last_answered = -1
        self.frames_seen = 0  # distinct frames that went out in a telemetry
        self._last_sent_frame = -1
        # realtime only
        self.frame_lateness = array.array("f")  # s each frame was advanced after its due time
        self.clock_wall_time: float | None = None  # wall s from frame 0 to the last frame

    # ------------------------------------------------------------------ transport
    def connect(self) -> None:
        """Open the websocket, retrying like Unity until ``connect_timeout``; raise ConnectionError."""
        deadline = time.monotonic() + self.connect_timeout
        attempt = 0
        while True:
            attempt += 1
            try:
                # Unity's client does not validate UTF-8 either; websocket-client's
                # pure-Python validation costs ~8 ms per 30 kB reply.
                handshake = websocket.create_connection(self.url, timeout=max(1.0, self.retry_interval),
                                                        skip_utf8_validation=True)
                self._handshake = handshake  # keeps websocket-client's object (and socket) alive
                self.ws = _RawWebSocket(handshake.sock)
                logger.info("connected to %s (attempt %d)", self.url, attempt)
                return
            except (OSError, websocket.WebSocketException) as exc:
                if time.monotonic() + self.retry_interval > deadline:
                    raise ConnectionError(f"could not connect to {self.url} within {self.connect_timeout} s: {exc}") from exc
                logger.debug("connect attempt %d failed: %s", attempt, exc)
                time.sleep(self.retry_interval)

    def _send(self, text: str, copies: int = 1) -> None:
        assert self.ws is not None
        t0 = time.perf_counter()
        self.ws.send_text(text, copies)
        self.timing["send"] += time.perf_counter() - t0
        if text.startswith('42["telemetry"'):
            frame = self.sim.frame
            self._outstanding.extend([(t0, frame)] * copies)
            if frame != self._last_sent_frame:
                self._last_sent_frame = frame
                self.frames_seen += 1
        for _ in range(copies):
            if len(self.sent_frames) < 200:
                self.sent_frames.append(text if len(text) < 300 else text[:300] + "...")

    def _encode_telemetry(self, tel: dict[str, str] | None = None) -> str:
        t0 = time.perf_counter()
        frame = encode_event("telemetry", self.sim.telemetry() if tel is None else tel)
        self.timing["telemetry"] += time.perf_counter() - t0
        return frame

    def _send_telemetry(self, n: int = 1, tel: dict[str, str] | None = None) -> None:
        """Send ``n`` telemetries of the current state (``tel``: already built for it)."""
        if n <= 0:
            return
        self._send(self._encode_telemetry(tel), n)
        self.telemetries_sent += n

    def close(self) -> None:
        """Close the websocket (idempotent)."""
        if self.ws is not None:
            self.ws.close(timeout=1.0)  # waits for the server's close frame
            self.ws = None

    # ------------------------------------------------------------------ main loop
    def _receive(self, timeout: float) -> tuple[str | bytes | None, bool]:
        """The next message within ``timeout`` s (None: none), and whether the server has gone
        (then ``stop_reason`` says so); the time is counted as ``receive``."""
        t0 = time.perf_counter()
        try:
            return self.ws.recv(timeout), False
        except (_Closed, ConnectionError, OSError) as exc:
            self.disconnected = True
            self.stop_reason = f"server disconnected: {exc or 'connection closed'}"
            logger.warning(self.stop_reason)
            return None, True
        finally:
            self.timing["receive"] += time.perf_counter() - t0

    def _keep_alive(self, now: float, next_ping: float, last_msg: float,
                    unanswered: int) -> tuple[float, bool]:
        """Send our own ping when due; (the next ping's time, whether the run has stalled: no
        message for ``stall_timeout`` s). ``now`` and the times are on one clock, in s."""
        if now >= next_ping:
            self._send("2")
            next_ping = now + self.ping_interval
        if now - last_msg > self.stall_timeout:
            self.stalled = True
            self.stop_reason = (f"stalled: no message for {self.stall_timeout:g} s "
                                f"({unanswered} telemetries unanswered, {self.handler_errors} "
                                "handler errors)")
            logger.warning(self.stop_reason)
            return next_ping, True
        return next_ping, False

    def _start_run(self, record_dir: str | Path | None) -> tuple[Any, Any, tuple[float, float], float]:
        """Connect if needed, reset the counters, open the recording: (its writer or None, the
        wall-clock stamp of the start, the start position (m), the monotonic start time)."""
        if self.ws is None:
            self.connect()
        assert self.ws is not None
        self._reset_counters()
        sim = self.sim
        writer = _recording_writer(record_dir, sim.separator) if record_dir else None
        if record_dir:
            _write_recording_extras(Path(record_dir), sim)
        self.stop_reason = "completed"
        self.stalled = False
        self.disconnected = False
        return writer, _dt.datetime.now(), (sim.dynamics.x, sim.dynamics.y), time.monotonic()

    def run(
        self,
        duration_s: float,
        on_frame: FrameCallback | None = None,
        record_dir: str | Path | None = None,
    ) -> dict[str, Any]:
        """Connect (if needed) and drive the simulation for ``duration_s`` s of simulated time.

        ``on_frame(telemetry, info)`` is called after every frame advance. ``record_dir``
        writes a Udacity training-mode recording (``robot_log.csv`` + ``IMG/``) of every frame.
        Returns the report dict (see :meth:`report`). Raises ConnectionError if the first
        connection fails.

        At ``pace="realtime"`` (:meth:`_run_realtime`) ``on_frame`` gets ``telemetry=None``
        (frames are rendered only when sent) and the recording holds every frame that went out
        in a telemetry (the frames the autopilot saw), once each.
        """
        if self.pace == "realtime":
            return self._run_realtime(duration_s, on_frame, record_dir)
        sim = self.sim
        writer, start_stamp, start_xy, wall0 = self._start_run(record_dir)

        pending = 0  # telemetries sent (or held) and not yet answered
        queued = 0  # handled events whose telemetry goes out with the next frame
        held = 0  # telemetries of this frame held until its first one is answered (predict)
        held_text = ""
        held_since = 0.0
        predicting = self.predict is not False  # the way this block of frames goes
        block_t0 = time.perf_counter()
        block_ms: dict[bool, float | None] = {True: None, False: None}  # wall ms per frame
        blocks = 0
        self.predicting_frames = 0
        last_msg = time.monotonic()
        next_ping = time.monotonic() + self.ping_interval
        grace_start: float | None = None

        ws = self.ws
        pc = time.perf_counter
        timing = self.timing
        waited0 = ws.waited
        if writer is not None:  # frame 0 too: the autopilot sees it (twice)
            self._record(writer, start_stamp)
        # 'open' #1: websocket OnOpen
        self._send_telemetry(1)
        pending += 1
        poll = 0.05
        try:
            while sim.time < duration_s - 1e-9:
                # ---- advance when every outstanding telemetry has been answered
                if pending == 0 and queued > 0:
                    ready = True
                    if sim.frame == 0 and self.connect_events > 0:
                        now = time.monotonic()
                        grace_start = now if grace_start is None else grace_start
                        extra = self.replies + self.handler_errors - self.telemetries_sent
                        ready = extra >= self.connect_events or now - grace_start >= self.connect_grace
                    if ready:
                        t0 = pc()
                        if self.predict == "auto" and sim.frame and sim.frame % self.PREDICT_BLOCK == 0:
                            ms = (t0 - block_t0) * 1e3 / self.PREDICT_BLOCK
                            old = block_ms[predicting]
                            block_ms[predicting] = ms if old is None else 0.5 * (old + ms)
                            blocks += 1
                            other = not predicting
                            if block_ms[other] is None or blocks % self.PREDICT_EXPLORE == 0:
                                predicting = other
                            else:
                                predicting = block_ms[True] <= block_ms[False]
                            block_t0 = t0
                        sim.advance()
                        t1 = pc()
                        sim.image_jpeg()  # rendered once per frame, cached for telemetry()
                        t2 = pc()
                        tel = sim.telemetry()
                        t3 = pc()
                        timing["dynamics"] += t1 - t0
                        timing["render"] += t2 - t1
                        timing["telemetry"] += t3 - t2
                        if on_frame is not None:
                            on_frame(tel, sim.info())
                        if writer is not None:
                            self._record(writer, start_stamp)
                        timing["callback"] += pc() - t3
                        if predicting and queued > 1:
                            self.predicting_frames += 1
                            held_text = self._encode_telemetry(tel)
                            self._send(held_text)
                            self.telemetries_sent += 1
                            held = queued - 1
                            held_since = time.monotonic()
                        else:
                            self._send_telemetry(queued, tel)
                        pending, queued = queued, 0
                        last_msg = time.monotonic()
                        continue
                # ---- receive
                now = time.monotonic()
                next_ping, stalled = self._keep_alive(now, next_ping, last_msg, pending)
                if stalled:
                    break
                wait = poll
                if held:
                    # A server that never answers the first telemetry (a broken chain) must not
                    # keep the others from going out: after HOLD_TIMEOUT they go anyway.
                    if now - held_since >= self.HOLD_TIMEOUT:
                        logger.debug("first telemetry of frame %d unanswered; sending the others", sim.frame)
                        self._send(held_text, held)
                        self.telemetries_sent += held
                        held = 0
                    else:
                        wait = min(wait, self.HOLD_TIMEOUT - (now - held_since))
                if grace_start is not None and sim.frame == 0:
                    wait = min(poll, max(0.0, grace_start + self.connect_grace - now) + 1e-3)
                msg, gone = self._receive(max(1e-3, wait))
                if gone:
                    break
                if msg is None or isinstance(msg, bytes):
                    continue  # timeout; binary frames are ignored
                t0 = pc()
                pkt = decode_packet(msg)
                if pkt.kind == "ping":
                    self._send("3" + msg[1:])
                    self.pings_answered += 1
                elif pkt.kind == "open":
                    last_msg = time.monotonic()
                    # 'open' #2: Engine.IO OPEN packet (HandleOpen)
                    self._send_telemetry(1)
                    pending += 1
                elif pkt.kind == "close":
                    self.disconnected = True
                    self.stop_reason = "server closed the Engine.IO session"
                    break
                elif pkt.kind == "event":
                    last_msg = time.monotonic()  # pings do not count as progress
                    self.events_received += 1
                    before = pending
                    pending, queued = self._handle_event(pkt.name or "", pkt.data, pending, queued)
                    if held and pending < before:  # the frame's first telemetry is answered
                        self._send(held_text, held)
                        self.telemetries_sent += held
                        held = 0
                        if pending > 0:
                            t1 = pc()
                            sim.predict()
                            timing["predict"] += pc() - t1
                            t0 += pc() - t1  # not 'handle
                elif pkt.kind == "invalid":
                    self.invalid_packets += 1
                    logger.debug("invalid packet ignored: %s (%s)", msg[:80], pkt.detail)
                else:
                    logger.debug("packet ignored: %s (%s)", msg[:80], pkt.detail)
                timing["handle"] += pc() - t0
        finally:
            if held and not self.disconnected:  # they go out, as without prediction
                try:
                    self._send(held_text, held)
                    self.telemetries_sent += held
                except OSError as exc:  # pragma: no cover - the server just went away
                    logger.debug("could not send the held telemetries: %s", exc)
            if writer is not None:
                writer.close()
            # blocked waiting for the server is not receiving work
            timing["wait"] = ws.waited - waited0
            timing["receive"] -= timing["wait"]
            self.close()
        self.wall_time = time.monotonic() - wall0
        self.predict_ms_per_frame = {"on": block_ms[True], "off": block_ms[False]}
        # sends inside 'handle' (pongs, the 'open' telemetry) are counted as 'send' only
        timing["other"] = max(0.0, self.wall_time - sum(v for k, v in timing.items() if k != "other"))
        return self.report(start_xy)

    def _run_realtime(
        self,
        duration_s: float,
        on_frame: FrameCallback | None = None,
        record_dir: str | Path | None = None,
    ) -> dict[str, Any]:
        """:meth:`run` at ``pace="realtime"``: Unity's pacing (see the module docstring).

        The clock starts when the first telemetry goes out (``open`` #1). Before every message
        is handled and whenever a frame is due, the simulation advances to the frame due at
        that wall time, one physics step per frame however late. Then an answer's command is
        applied to the current frame and its chain's next telemetry goes out at once (or, when
        the frame it answered is still current, as soon as the next frame is due).
        """
        sim = self.sim
        writer, start_stamp, start_xy, wall0 = self._start_run(record_dir)
        self.predicting_frames = 0
        if self.predict is not False:
            logger.debug("predict=%r only applies in lock-step; not used at real time", self.predict)

        ws = self.ws
        pc = time.perf_counter
        timing = self.timing
        waited0 = ws.waited
        rate = sim.fps * self.speed  # frames due per wall-clock second
        end = duration_s - 1e-9  # simulated s
        lateness = self.frame_lateness
        deferred = 0  # chains whose next telemetry waits for the next frame
        deferred_frame = -1  # ... the frame their answers came in
        recorded = -1  # the last frame written to the recording
        sending = 0.0  # s spent in send_current() (counted in its own phases, not 'handle')

        def send_current(n: int = 1) -> None:
            """``n`` telemetries of the current frame (rendered now if it was not yet)."""
            nonlocal recorded, sending
            t1 = pc()
            sim.image_jpeg()
            t2 = pc()
            tel = sim.telemetry()
            t3 = pc()
            timing["render"] += t2 - t1
            timing["telemetry"] += t3 - t2
            if writer is not None and recorded != sim.frame:
                recorded = sim.frame
                self._record(writer, start_stamp)
                timing["callback"] += pc() - t3
            self._send_telemetry(n, tel)
            sending += pc() - t1

        t0 = pc()  # frame n is due at t0 + n / rate
        last_msg = t0
        next_ping = t0 + self.ping_interval

        def catch_up() -> bool:
            """Advance to the frame due now; True once the run's last frame is reached."""
            due = int((pc() - t0) * rate)
            while sim.frame < due and sim.time < end:
                t1 = pc()
                sim.advance()
                t2 = pc()
                timing["dynamics"] += t2 - t1
                lateness.append(t2 - (t0 + sim.frame / rate))
                if on_frame is not None:
                    on_frame(None, sim.info())
                    timing["callback"] += pc() - t2
            if sim.time >= end:
                if self.clock_wall_time is None:
                    self.clock_wall_time = pc() - t0
                return True
            return False

        def room() -> bool:
            """Whether one more chain may run (``chains``: fewer than Unity's 3 ends the rest)."""
            return len(self._outstanding) + deferred < self.chains

        # 'open' #1: websocket OnOpen
        send_current()
        try:
            while True:
                if catch_up():
                    break
                if deferred and sim.frame > deferred_frame:
                    send_current(deferred)
                    deferred = 0
                now = pc()
                next_ping, stalled = self._keep_alive(now, next_ping, last_msg, len(self._outstanding))
                if stalled:
                    break
                wait = t0 + (sim.frame + 1) / rate - now  # until the next frame is due
                msg, gone = self._receive(max(0.0, min(wait, self.stall_timeout)))
                if gone:
                    break
                if msg is None or isinstance(msg, bytes):
                    continue  # a frame is due; binary frames are ignored
                if catch_up():  # the frame current when it arrived
                    break
                t1 = pc()
                sending0 = sending
                pkt = decode_packet(msg)
                if pkt.kind == "ping":
                    self._send("3" + msg[1:])
                    self.pings_answered += 1
                elif pkt.kind == "open":
                    last_msg = pc()
                    # 'open' #2: Engine.IO OPEN packet (HandleOpen)
                    if room():
                        send_current()
                    else:
                        self.chains_ended += 1
                elif pkt.kind == "close":
                    self.disconnected = True
                    self.stop_reason = "server closed the Engine.IO session"
                    break
                elif pkt.kind == "event":
                    last_msg = pc()  # pings do not count as progress
                    self.events_received += 1
                    _, replies = self._handle_event(pkt.name or "", pkt.data, 0, 0)
                    if replies and not room():
                        self.chains_ended += 1  # a chain beyond ``chains``: no telemetry
                    elif replies:
                        if self._answer_frame is not None and self._answer_frame == sim.frame:
                            deferred += 1  # one telemetry per chain per frame, as Unity
                            deferred_frame = sim.frame
                        else:
                            send_current()
                elif pkt.kind == "invalid":
                    self.invalid_packets += 1
                    logger.debug("invalid packet ignored: %s (%s)", msg[:80], pkt.detail)
                else:
                    logger.debug("packet ignored: %s (%s)", msg[:80], pkt.detail)
                timing["handle"] += pc() - t1 - (sending - sending0)
        finally:
            if self.clock_wall_time is None:
                self.clock_wall_time = pc() - t0
            if writer is not None:
                writer.close()
            timing["wait"] = ws.waited - waited0
            timing["receive"] -= timing["wait"]
            self.close()
        self.wall_time = time.monotonic() - wall0
        self.predict_ms_per_frame = {"on": None, "off": None}
        timing["other"] = max(0.0, self.wall_time - sum(v for k, v in timing.items() if k != "other"))
        return self.report(start_xy)

    def _note_answer(self) -> None:
        """A handled event: pair it with the oldest unanswered telemetry (its latency, the
        frame current now counts as answered) unless it is one of the server's connect-time
        events; ``_answer_frame`` = the frame of the telemetry it answers, or None."""
        self._answer_frame = None
        if self._connect_extras > 0:
            self._connect_extras -= 1
            return
        if not self._outstanding:  # more events than telemetries: not an answer
            return
        sent_at, self._answer_frame = self._outstanding.popleft()
        self.latencies.append(time.perf_counter() - sent_at)
        self.answers += 1
        if self.sim.frame != self._last_answered:
            self._last_answered = self.sim.frame
            self._answered_frames += 1

    def _handle_event(self, name: str, data: Any, pending: int, queued: int) -> tuple[int, int]:
        try:
            cmd = parse_command(name, data, self.sim.locale)
        except UnityHandlerError as exc:
            self._note_answer()
            self.handler_errors += 1
            msg = f"handler for {name!r} threw ({exc}); no telemetry is sent for it (the chain stalls, as in Unity)"
            if len(self.handler_error_messages) < 20:
                self.handler_error_messages.append(msg)
            logger.warning(msg)
            return max(0, pending - 1), queued
        if not cmd.replies:
            self.ignored_events[name] = self.ignored_events.get(name, 0) + 1
            logger.debug("event %r ignored (no handler)", name)
            return pending, queued
        self._note_answer()
        self.sim.apply(cmd)
        self.replies += 1
        if name == "data" and isinstance(data, dict):
            self.map_inset = data.get("inset_image1")  # what Unity would show (the grader reads it)
            self.map_insets += 1
        return max(0, pending - 1), queued + 1

    def _record(self, writer: Any, start_stamp: _dt.datetime) -> None:
        record_frame(writer, self.sim, start_stamp)

    # ------------------------------------------------------------------ report
    def report(self, start_xy: tuple[float, float] | None = None) -> dict[str, Any]:
        """Summary of the run (units: s of simulated time unless ``wall``, m).

        Pacing keys: ``pace``, ``speed`` (simulated s per wall s; None in lock-step),
        ``frames_rendered`` (frames simulated), ``frames_seen`` (distinct frames sent in a
        telemetry), ``answers`` and ``telemetries_per_frame`` (answers per simulated frame,
        mean), ``answer_latency_ms_p50``/``_p99`` (ms from sending a telemetry to handling
        its answer), ``frames_unanswered`` (ended frames during which no answer arrived); at
        real time also ``clock_wall_time`` (wall s from frame 0 to the last frame),
        ``clock_rate`` (simulated s per wall s over it, ~``speed``) and
        ``frame_lateness_ms_p99``/``_max`` (how late frames were advanced after their due time).
        """
        sim = self.sim
        info = sim.info()
        sx, sy = start_xy if start_xy is not None else sim.world.start_pos
        realtime = self.pace == "realtime"
        clock = self.clock_wall_time if realtime else None
        # frames 0 .. frame-1 are over; the current one may have had answers too
        answered_ended = self._answered_frames - (1 if self._last_answered == sim.frame else 0)
        rep = {
            "completed": self.stop_reason == "completed",
            "stop_reason": self.stop_reason,
            "sim_time": round(sim.time, 6),
            "frames": sim.frame,
            "fps": sim.fps,
            "telemetries_sent": self.telemetries_sent,
            "chains": self.chains,
            "chains_ended": self.chains_ended,
            "replies": self.replies,
            "events_received": self.events_received,
            "ignored_events": dict(self.ignored_events),
            "handler_errors": self.handler_errors,
            "handler_error_messages": list(self.handler_error_messages),
            "stalled": self.stalled,
            "disconnected": self.disconnected,
            "pings_answered": self.pings_answered,
            "distance_driven": info["distance"],
            "distance_from_start": math.hypot(info["x"] - sx, info["y"] - sy),
            "time_stuck": info["time_stuck"],
            "collisions": info["collisions"],
            "samples_collected": info["samples_collected"],
            "samples_remaining": len(info["samples_remaining"]),
            "pickups_requested": info["pickups_requested"],
            "frozen_forever": info["frozen_forever"],
            "warnings": info["warnings"],
            "final_pose": {"x": info["x"], "y": info["y"], "yaw": info["yaw"]},
            "wall_time": round(getattr(self, "wall_time", 0.0), 3),
            "predicted_frames": {"mode": str(self.predict), "frames": getattr(self, "predicting_frames", 0),
                                 "rendered": sim.predictions, "used": sim.predictions_used,
                                 "block_ms_per_frame": getattr(self, "predict_ms_per_frame", None)},
            "timing_ms_per_frame": {k: round(v * 1e3 / max(1, sim.frame), 4) for k, v in self.timing.items()},
            # pacing (module docstring): both paces; the clock figures at real time only
            "pace": self.pace,
            "speed": self.speed if realtime else None,
            "frames_rendered": sim.frame,
            "frames_seen": self.frames_seen,
            "answers": self.answers,
            "telemetries_per_frame": round(self.answers / max(1, sim.frame), 4),
            "answer_latency_ms_p50": _ms(_percentile(self.latencies, 50)),
            "answer_latency_ms_p99": _ms(_percentile(self.latencies, 99)),
            "frames_unanswered": sim.frame - answered_ended,
            "clock_wall_time": round(clock, 4) if clock is not None else None,
            "clock_rate": round(sim.time / clock, 4) if clock else None,
            "frame_lateness_ms_p99": _ms(_percentile(self.frame_lateness, 99)) if realtime else None,
            "frame_lateness_ms_max": _ms(max(self.frame_lateness, default=0.0)) if realtime else None,
        }
        if rep["frozen_forever"]:
            rep["warnings"] = rep["warnings"] + ["frozen_forever: a pickup without a near sample froze the rover for good"]
        return rep
