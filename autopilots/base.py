"""The autopilot plug-in protocol, and the base of autopilots built on the starter's state.

An autopilot answers one rover's telemetry. The server (``server.RoverServer``, one autopilot per
connection), the missions and the sweeps (``mission``) use only this protocol (``Autopilot``):

* ``create(ground_truth, name="rover", **options)`` (class method): a new autopilot for one rover;
  ``ground_truth`` is the (200, 200, 3) uint8 map it is scored against (green = navigable), and
  ``options`` are those named in the class's ``OPTIONS`` (``fps``, ``time_budget``,
  ``home_by``).
* ``step(data, now=None) -> (event, payload)``: answer one ``telemetry`` event's data (a dict of
  strings, as the simulator sends it) with ``("data", {"throttle", "brake", "steering_angle",
  "inset_image1", "inset_image2"})`` (every value a string: ``data_payload``) or
  ``("pickup", {})``. It must never raise: anything unusable gets ``safe_command()``. ``now`` is
  the simulated time in seconds when a simulator in this process knows it, else None; telemetry
  carries no clock, so no decision may depend on the wall clock.
* ``summary() -> dict``: JSON-ready figures; missions read ``mapped_percent``,
  ``fidelity_percent``, ``rocks_located``, ``rocks_collected``, ``bad_frames``,
  ``pickups_sent`` and ``mode`` when present, and ``completed_at``, ``returned_home`` and
  ``work_*`` of autopilots that report them.
* ``completed`` (property): True once the autopilot considers its mission done (the mission then
  ends); ``view_overlay()`` (optional): extra drawing for the live view.
* ``insets`` (optional attribute, default True): whether ``data`` answers carry the two inset
  images. A mission whose answers nobody shows (in process, without live view, video or
  recording) sets it False through ``skip_insets``; the answers then carry empty insets and
  nothing else may change: the same commands, map and figures.
* ``name``, ``frames`` (telemetries answered) and ``bad_frames``: for the logs.

``RoverAutopilot`` implements all of it on the Udacity starter's ``RoverState``: a subclass only
writes ``drive(telemetry, frame)``. The report's autopilot (``autopilots.report``) and the
explorer (``explorer.autopilot``) are two such plug-ins; ``autopilots.registry`` finds them, and
anyone's, by name or by import path (``--autopilot mypkg.mymodule:MyAutopilot``).
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from typing import Any, ClassVar

import numpy as np

from perception import segment
from supporting_functions import (JpegCache, MapStats, RoverState, Telemetry, TelemetryError, create_output_images,
                                  encode_jpeg_b64, map_statistics, parse_telemetry, update_rover)

log = logging.getLogger("autopilots")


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
# The protocol
# --------------------------------------------------------------------------- #
class Autopilot:
    """The plug-in protocol (see the module docstring). Subclass it, or write a class with the
    same members: the registry checks for ``create``, ``step`` and ``summary``."""

    #: Command-line options the autopilot takes as keyword arguments of ``create``: ``fps``
    #: (simulated frames per second, to turn frames into seconds), ``time_budget`` and
    #: ``home_by`` (simulated seconds). Missions pass only these.
    OPTIONS: ClassVar[tuple[str, ...]] = ()
    name: str = "rover"
    frames: int = 0
    bad_frames: int = 0
    #: Whether ``data`` answers carry the insets (see the module docstring, ``skip_insets``).
    insets: bool = True

    @classmethod
    def create(cls, ground_truth: np.ndarray, name: str = "rover", **options: Any) -> "Autopilot":
        raise NotImplementedError

    def step(self, data: object, now: float | None = None) -> tuple[str, dict[str, str]]:
        raise NotImplementedError

    def summary(self) -> dict:
        return {"frames": self.frames, "bad_frames": self.bad_frames}

    @property
    def completed(self) -> bool:
        """Whether the autopilot considers its mission done (the report's never is)."""
        return False

    def safe_command(self) -> tuple[str, dict[str, str]]:
        """Throttle 0, brake on, steer 0: the answer to anything unusable."""
        return "data", data_payload(0, 10, 0)

    def view_overlay(self) -> dict:
        """Extra drawing for the live view (``{"path": [[x, y], ...], "target": [x, y]}``)."""
        return {}


def skip_insets(autopilot: Any) -> bool:
    """Tell ``autopilot`` that nobody looks at its insets (no Unity, live view, video or
    recording): it may answer with empty ones. Returns whether it takes the hint (an autopilot
    without the ``insets`` attribute keeps drawing them)."""
    if not hasattr(autopilot, "insets"):
        return False
    autopilot.insets = False
    return True


# --------------------------------------------------------------------------- #
# Autopilots on the starter's rover state
# --------------------------------------------------------------------------- #
@dataclasses.dataclass
class Frame:
    """A distinct camera frame: (base64, rgb, jpeg), ``segment()`` of it, the vision inset."""

    decoded: tuple[str, np.ndarray, bytes]
    segmentation: tuple
    vision_b64: str | None = None


@dataclasses.dataclass
class RoverAutopilot(Autopilot):
    """The starter's kind of autopilot: a ``RoverState`` per rover, updated from each telemetry.

    ``step`` does everything but the driving: it parses the telemetry (a bad one gets
    ``safe_command``), copies it into ``rover`` (``update_rover``), segments each distinct
    camera frame once (``perception.segment``; the frame's repeated telemetries reuse it),
    calls ``drive``, sends ``pickup`` when ``rover.send_pickup`` is set and a sample is near
    (the starter's rule), and scores the map and draws the two insets
    (``create_output_images``). With ``insets`` False it draws nothing and scores the map only
    for ``rover.samples_located`` (unless ``reads_samples_located`` is False) and when ``stats``
    is read. A subclass implements ``drive``.
    """

    rover: RoverState
    name: str = "rover"
    frames: int = 0
    bad_frames: int = 0
    pickups_sent: int = 0
    # The scores of the map (``stats``), and whether a drive may have changed the map since.
    _stats: MapStats | None = dataclasses.field(default=None, repr=False)
    _stats_stale: bool = dataclasses.field(default=False, repr=False)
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
    #: A subclass sets it when a ``drive`` on the same frame at the same pose as the drive
    #: before leaves the scored channels of the map (navigable and rock) as they were: then
    #: ``stats`` scored right after that drive are kept instead of scoring the map again.
    repeat_keeps_scores: ClassVar[bool] = False
    #: Whether ``drive`` reads ``rover.samples_located`` (the starter keeps it with its
    #: insets' scores, one telemetry late). A subclass that never reads it sets False: then,
    #: while nobody looks at the insets, the map is scored only when ``stats`` is read (the
    #: rate log, the summary, a live view), not on every telemetry. Neither built-in reads it.
    reads_samples_located: ClassVar[bool] = True
    # The last drive's frame and pose (a drive on the same ones is a repeat).
    _last_drive: "tuple[Frame, tuple] | None" = dataclasses.field(default=None, repr=False)
    _fps_frames: int = 0
    _fps_t0: float = dataclasses.field(default_factory=time.monotonic)

    @property
    def stats(self) -> MapStats | None:
        """``map_statistics`` of ``rover.worldmap`` as the last drive left it (None before the
        first answer): scored when read, once per change of the map."""
        if self._stats_stale:
            Rover = self.rover
            self._stats = map_statistics(Rover.worldmap, Rover.ground_truth, Rover.samples_pos)
            self._stats_stale = False
        return self._stats

    @classmethod
    def create(cls, ground_truth: np.ndarray, name: str = "rover", **options: Any) -> "RoverAutopilot":
        return cls(RoverState(ground_truth=ground_truth), name=name, **options)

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
            drive = (last, (Rover.pos, Rover.yaw))
            repeat = self._last_drive is not None and self._last_drive[0] is last \
                and self._last_drive[1] == drive[1]
            self._last_drive = drive
            if not (repeat and self.repeat_keeps_scores):
                self._stats_stale = True  # this drive may change the map: scored when read
            self.drive(telemetry, last)
            pickup = Rover.send_pickup and telemetry.near_sample and not telemetry.picking_up
            Rover.send_pickup = False
            if pickup:
                self.pickups_sent += 1
                self.telemetry = telemetry
                log.info("%s: picking up the sample near (%.1f, %.1f)", self.name, *Rover.pos)
                return "pickup", {}
            if self.insets:
                if last.vision_b64 is None:  # the vision image depends on the segmentation alone
                    last.vision_b64 = encode_jpeg_b64(Rover.vision_image)
                inset1, inset2 = create_output_images(Rover, self.stats, vision_b64=last.vision_b64,
                                                      map_jpeg=self.map_jpeg)
            else:  # nobody sees them: no map view, no JPEGs (create_output_images' side effect only)
                inset1 = inset2 = ""
                if self.reads_samples_located:
                    Rover.samples_located = self.stats.located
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
        """Drive on one accepted telemetry, already copied into ``rover``.

        Set ``rover.throttle``, ``brake``, ``steer`` and ``send_pickup``; keep ``rover.worldmap``
        in the starter's format (red obstacle, green rock, blue navigable evidence), so that
        scoring, the map inset and snapshots work unchanged. ``frame.segmentation`` is
        ``perception.segment`` of the camera image (warped, navigable, obstacles, rocks).
        """
        raise NotImplementedError(f"{type(self).__name__} must implement drive()")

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
