"""Rover state, telemetry parsing, map scoring and recordings.

This module keeps the Udacity starter's name and role (``update_rover`` and
``create_output_images`` live here) and adds what the starter did loosely:

* ``RoverState``: the whole state of one rover, created per connection.
* ``parse_telemetry``: a strict, locale-proof parser of the simulator's
  telemetry (every value arrives as a string in .NET "N4"/"N2" format).
  It raises ``TelemetryError`` listing every problem, so the caller can answer
  with a safe command and keep the map.
* ``map_statistics``: the starter's scoring (mapped %, fidelity %, rocks
  located) as a function of the world map and the ground truth.
* ``RecordingWriter`` / ``read_recording``: the simulator's training-mode
  format (``robot_log.csv`` + images), used by ``rover_drive.py``, the headless
  simulator and ``replay.py``.

Frames and units: world map 200 x 200 cells of 1 m, indexed
``worldmap[y, x, channel]``; positions in metres; yaw, pitch and roll in degrees
as the simulator reports them (yaw CCW from +x, pitch/roll 0..360).
"""
from __future__ import annotations

import base64
import csv
import dataclasses
import datetime as _dt
import math
import os
import re
from pathlib import Path
from typing import Iterator, Sequence

import cv2
import numpy as np

from telemetry_limits import check_coordinates, check_field_size, image_dimensions, short_repr

WORLD_SIZE = 200  # world map side, cells of 1 m
IMAGE_SHAPE = (160, 320, 3)  # camera frame rows, columns, RGB
REPO_DIR = Path(__file__).resolve().parent
DEFAULT_GROUND_TRUTH = REPO_DIR / "calibration_images" / "map_bw.png"

TELEMETRY_KEYS = (
    "steering_angle", "throttle", "brake", "speed", "position", "pitch", "yaw",
    "roll", "near_sample", "picking_up", "sample_count", "samples_x",
    "samples_y", "image",
)


def tune_malloc() -> bool:
    """Stop glibc from returning freed frame-sized arrays to the OS every frame.

    Each camera frame allocates and frees arrays of a few hundred kB. With
    glibc's defaults they are unmapped (or trimmed off the heap) on free and
    page-faulted back in on the next frame, which makes the perception step
    about 3x slower. Raising the mmap and trim thresholds keeps that memory
    in the process (a few MB). Call once at program start; a no-op (False)
    where glibc's ``mallopt`` is not available.
    """
    import ctypes
    import ctypes.util

    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, 32 << 20)) and bool(mallopt(M_TRIM_THRESHOLD, 128 << 20))


# --------------------------------------------------------------------------- #
# Rover state
# --------------------------------------------------------------------------- #
@dataclasses.dataclass
class RoverState:
    """Everything the autopilot knows about one rover (one connection).

    Fields are the Udacity starter's, plus the report's ``vel_count``,
    ``stuck_count``, ``rock_spot_count``, ``rock_dists`` and ``rock_angles``.

    Units: ``pos`` (x, y) in metres; ``yaw``/``pitch``/``roll`` in degrees;
    ``vel`` in m/s (signed); ``steer`` in degrees (+ = left, clipped to
    +/-15); ``throttle`` and ``brake`` as the simulator takes them.
    ``nav_angles``/``rock_angles`` are radians in the rover frame
    (0 = straight ahead, + = left); ``nav_dists``/``rock_dists`` in warped
    pixels (10 px = 1 m).
    """

    start_time: float | None = None  # wall-clock time of the first telemetry
    total_time: float | None = None  # seconds since start_time
    img: np.ndarray | None = None  # last camera frame, RGB (160, 320, 3)
    pos: tuple[float, float] | None = None
    yaw: float | None = None
    pitch: float | None = None
    roll: float | None = None
    vel: float | None = None
    steer: float = 0.0
    throttle: float = 0.0
    brake: float = 0.0
    nav_angles: np.ndarray | None = None
    nav_dists: np.ndarray | None = None
    ground_truth: np.ndarray | None = None  # (200, 200, 3) uint8, green = navigable
    mode: str = "forward"  # forward | rocking | stop | stuck
    throttle_set: float = 0.2
    brake_set: float = 10.0
    stop_forward: int = 50  # fewer navigable pixels than this: stop
    go_forward: int = 500  # at least this many navigable pixels: go again
    max_vel: float = 2.0  # m/s
    vision_image: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros(IMAGE_SHAPE, dtype=np.uint8))
    # Red: obstacle evidence (+2 per sighting); green: rock; blue: navigable.
    worldmap: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros((WORLD_SIZE, WORLD_SIZE, 3), dtype=np.float32))
    samples_pos: tuple[np.ndarray, np.ndarray] | None = None  # initial sample x, y (m)
    samples_to_find: int = 0
    samples_located: int = 0
    samples_collected: int = 0
    near_sample: bool = False
    picking_up: bool = False
    send_pickup: bool = False
    # The report's additions.
    vel_count: int = 0  # frames spent (almost) motionless while throttling
    stuck_count: int = 0  # frames spent reversing in 'stuck' mode
    rock_spot_count: int = 0  # frames since the rock was last seen
    rock_dists: np.ndarray | None = None
    rock_angles: np.ndarray | float | None = None
    sample_count: int = 0  # samples remaining, as last reported


# --------------------------------------------------------------------------- #
# Telemetry parsing
# --------------------------------------------------------------------------- #
class TelemetryError(ValueError):
    """A telemetry frame that cannot be used; ``problems`` says why."""

    def __init__(self, problems: Sequence[str]):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


# Characters .NET cultures use to group thousands besides '.' and ','.
_GROUP_SPACES = dict.fromkeys(map(ord, " \u00a0\u202f\u2009'\u2019_"), None)
_PLAIN_FLOAT = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_COMMA_SCIENTIFIC = re.compile(r"[+-]?\d+,\d+[eE][+-]?\d+")
_SEPARATED = re.compile(r"[+-]?\d[\d.,]*")
_NON_FINITE = {"nan": math.nan, "infinity": math.inf, "+infinity": math.inf,
               "-infinity": -math.inf, "inf": math.inf, "-inf": -math.inf,
               "\u221e": math.inf, "-\u221e": -math.inf, "+\u221e": math.inf}


def parse_float(text: str, decimals: int | None = None) -> float:
    """Parse a number the simulator formatted with .NET under any culture.

    ``decimals`` is how many fraction digits the format writes (4 for "N4",
    2 for "N2"): a separator followed by exactly that many digits at the end is
    the decimal point and every other '.', ',' or space is a group separator.
    So "1,234.5000" (en-US), "1.234,5000" (de-DE), "1 234,5000" (fr-FR) and
    "0,2000" all parse right, and so do plain "0.2" and "2.093137E-07".
    Returns nan/inf for .NET's "NaN"/"Infinity"/"∞"; raises ValueError for
    anything else that is not a number.
    """
    if not isinstance(text, str):
        raise ValueError(f"expected a string, got {type(text).__name__}")
    s = text.strip().translate(_GROUP_SPACES)
    if not s:
        raise ValueError("empty value")
    if s.lower() in _NON_FINITE:
        return _NON_FINITE[s.lower()]
    if decimals is not None:
        m = re.fullmatch(r"([+-]?\d[\d.,]*)[.,](\d{%d})" % decimals, s)
        if m:
            return float(re.sub(r"[.,]", "", m.group(1)) + "." + m.group(2))
    if _PLAIN_FLOAT.fullmatch(s):
        return float(s)
    if _COMMA_SCIENTIFIC.fullmatch(s):  # "2,093137E-07" from a comma-decimal culture
        return float(s.replace(",", "."))
    if _SEPARATED.fullmatch(s):
        # The last separator is the decimal point, the others group digits.
        head, sep, tail = s.rpartition("," if s.rfind(",") > s.rfind(".") else ".")
        if decimals is not None and len(tail) == 3:  # "1,234": a group separator
            return float(re.sub(r"[.,]", "", s))
        return float(re.sub(r"[.,]", "", head) + "." + tail)
    raise ValueError(f"not a number: {text!r}")


def parse_number_list(text: str, decimals: int) -> list[float]:
    """Parse the simulator's separated lists ("x;y", "97.44;104.56", ...).

    The separator is ';' (builds since 2017-05-30) or ',' (older builds). With
    ',' between values *and* a comma-decimal culture ("97,44,104,56") the values
    are re-assembled from the fixed number of fraction digits.
    """
    s = text.strip()
    if not s:
        return []
    if ";" in s:
        parts = s.split(";")
    elif (formatted := _split_formatted(s, decimals)) is not None:
        parts = formatted  # e.g. one de-DE "1.234,56", or en-US "1,234.5000,2.0000"
    elif "," in s and "." not in s and re.fullmatch(
            r"-?\d+,\d{%d}(,-?\d+,\d{%d})*" % (decimals, decimals), s):
        # comma-decimal culture AND ',' between values
        pieces = s.split(",")
        parts = [pieces[i] + "," + pieces[i + 1] for i in range(0, len(pieces), 2)]
    else:
        parts = s.split(",")
    return [parse_float(p, decimals) for p in parts]


def _formatted_number(group: str, decimal: str, decimals: int) -> str:
    return r"-?\d{1,3}(?:%s\d{3})*%s\d{%d}" % (group, re.escape(decimal), decimals)


def _split_formatted(s: str, decimals: int) -> list[str] | None:
    """Split a ','-separated list of .NET ``N<decimals>`` numbers, or None.

    Tried in each culture the simulator may run under (en-US, de-DE, fr-FR
    groups); used only when exactly one reading matches the whole text, so
    group separators can no longer be taken for list separators.
    """
    readings = []
    for group, decimal in ((",", "."), (r"\.", ","), ("[ \u00a0\u202f]", ",")):
        number = _formatted_number(group, decimal, decimals)
        if re.fullmatch(r"%s(?:,%s)*" % (number, number), s):
            readings.append([m.group(0) for m in re.finditer(r"(?:^|(?<=,))" + number + r"(?=,|$)", s)])
    return readings[0] if len(readings) == 1 else None


def _parse_flag(text: str) -> bool:
    value = parse_float(text)
    if value not in (0.0, 1.0):
        raise ValueError(f"expected 0 or 1, got {text!r}")
    return value == 1.0


@dataclasses.dataclass(frozen=True)
class Telemetry:
    """One parsed, validated telemetry frame (units as in ``RoverState``)."""

    steer: float
    throttle: float
    brake: float
    vel: float
    pos: tuple[float, float]
    pitch: float
    yaw: float
    roll: float
    near_sample: bool
    picking_up: bool
    sample_count: int
    samples_x: tuple[float, ...]
    samples_y: tuple[float, ...]
    img: np.ndarray  # RGB (160, 320, 3) uint8
    jpeg: bytes  # the image as received


def decode_image(b64: str) -> tuple[np.ndarray, bytes]:
    """Decode a base64 JPEG/PNG camera frame into an RGB uint8 array."""
    if not isinstance(b64, str) or not b64:
        raise ValueError("image is empty")
    try:
        raw = base64.b64decode(b64, validate=False)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"image is not base64 ({exc})") from None
    if not raw:
        raise ValueError("image is empty after base64 decoding")
    size = image_dimensions(raw)  # checked before decoding: no giant allocation
    if size is None:
        raise ValueError(f"image is not a JPEG/PNG ({len(raw)} bytes)")
    if size != IMAGE_SHAPE[1::-1]:
        raise ValueError(f"image is {size[0]}x{size[1]}, expected 320x160")
    try:
        bgr = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error:
        bgr = None
    if bgr is None:
        raise ValueError(f"image is not a JPEG/PNG ({len(raw)} bytes)")
    if bgr.shape != IMAGE_SHAPE:
        raise ValueError(f"image is {bgr.shape[1]}x{bgr.shape[0]}, expected 320x160")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), raw


def parse_telemetry(data: object, decoded: tuple[str, np.ndarray, bytes] | None = None) -> Telemetry:
    """Validate a ``telemetry`` event's data and convert it to numbers.

    Raises ``TelemetryError`` naming every missing or bad field; speeds,
    angles and positions must be finite. ``decoded`` may hold
    ``(image_b64, rgb, jpeg)`` of an earlier frame: when this frame's image
    string is the same, it is not decoded again.
    """
    if not isinstance(data, dict):
        raise TelemetryError([f"telemetry data is {type(data).__name__}, expected an object"])
    problems: list[str] = []
    values: dict[str, object] = {}

    def field(key: str, parse) -> None:
        if key not in data:
            problems.append(f"{key}: missing")
            return
        try:
            check_field_size(key, data[key])
            value = parse(data[key])
        except Exception as exc:  # any malformed value is a problem to report
            raw = data[key]
            shown = (short_repr(raw) if key != "image" or not isinstance(raw, str)
                     else f"<{len(raw)} chars>")
            problems.append(f"{key}: {short_repr(str(exc))[1:-1]} (got {shown[:60]})")
            return
        values[key] = value

    def finite(decimals: int):
        def parse(text: str) -> float:
            value = parse_float(text, decimals)
            if not math.isfinite(value):
                raise ValueError("not finite")
            return value
        return parse

    def position(text: str) -> tuple[float, float]:
        xy = parse_number_list(text, 4)
        if len(xy) != 2 or not all(map(math.isfinite, xy)):
            raise ValueError("expected two finite numbers")
        check_coordinates(xy)
        return xy[0], xy[1]

    def count(text: str) -> int:
        value = parse_float(text)
        if not value.is_integer() or value < 0:
            raise ValueError("expected a whole number >= 0")
        return int(value)

    for key in ("steering_angle", "throttle", "brake", "speed", "pitch", "yaw", "roll"):
        field(key, finite(4))
    field("position", position)
    field("near_sample", _parse_flag)
    field("picking_up", _parse_flag)
    field("sample_count", count)
    field("samples_x", lambda t: tuple(parse_number_list(t, 2)))
    field("samples_y", lambda t: tuple(parse_number_list(t, 2)))
    if decoded is not None and isinstance(data.get("image"), str) and data["image"] == decoded[0]:
        values["image"] = decoded[1], decoded[2]
    else:
        field("image", decode_image)
    if "samples_x" in values and "samples_y" in values and \
            len(values["samples_x"]) != len(values["samples_y"]):
        problems.append(f"samples_x/samples_y: {len(values['samples_x'])} x values "
                        f"but {len(values['samples_y'])} y values")
    if problems:
        raise TelemetryError(problems)
    img, jpeg = values["image"]
    return Telemetry(
        steer=values["steering_angle"], throttle=values["throttle"],
        brake=values["brake"], vel=values["speed"], pos=values["position"],
        pitch=values["pitch"], yaw=values["yaw"], roll=values["roll"],
        near_sample=values["near_sample"], picking_up=values["picking_up"],
        sample_count=values["sample_count"], samples_x=values["samples_x"],
        samples_y=values["samples_y"], img=img, jpeg=jpeg)


def update_rover(Rover: RoverState, telemetry: Telemetry, now: float) -> RoverState:
    """Copy a parsed telemetry frame into the rover state (starter semantics).

    The first frame fixes ``start_time``, the initial sample positions
    (``samples_pos``, used to score located rocks) and ``samples_to_find``;
    ``samples_collected`` is initial minus remaining. ``now`` is wall-clock
    seconds (``time.time()``).
    """
    if Rover.start_time is None:
        Rover.start_time = now
        Rover.total_time = 0.0
        Rover.samples_pos = (np.asarray(telemetry.samples_x, dtype=float),
                             np.asarray(telemetry.samples_y, dtype=float))
        Rover.samples_to_find = telemetry.sample_count
    else:
        Rover.total_time = now - Rover.start_time
    Rover.vel = telemetry.vel
    Rover.pos = telemetry.pos
    Rover.yaw = telemetry.yaw
    Rover.pitch = telemetry.pitch
    Rover.roll = telemetry.roll
    Rover.throttle = telemetry.throttle
    Rover.brake = telemetry.brake
    Rover.steer = telemetry.steer
    Rover.near_sample = telemetry.near_sample
    Rover.picking_up = telemetry.picking_up
    Rover.sample_count = telemetry.sample_count
    Rover.samples_collected = Rover.samples_to_find - telemetry.sample_count
    Rover.img = telemetry.img
    return Rover


# --------------------------------------------------------------------------- #
# Ground truth and scoring
# --------------------------------------------------------------------------- #
def load_ground_truth(path: str | os.PathLike = DEFAULT_GROUND_TRUTH) -> np.ndarray:
    """Read a Udacity ``map_bw.png`` as the starter's 3-channel ground truth.

    Returns (200, 200, 3) uint8 with green = 255 on navigable cells (white in
    the PNG), indexed ``[y, x]`` like the world map.
    """
    grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if grey is None:
        raise FileNotFoundError(f"cannot read ground-truth map {path}")
    if grey.shape != (WORLD_SIZE, WORLD_SIZE):
        raise ValueError(f"ground-truth map {path} is {grey.shape}, expected 200x200")
    truth = np.zeros((WORLD_SIZE, WORLD_SIZE, 3), dtype=np.uint8)
    truth[:, :, 1] = np.where(grey > 127, 255, 0)
    return truth


@dataclasses.dataclass(frozen=True)
class MapStats:
    """The starter's scores of a world map against the ground truth."""

    mapped: float  # % of ground-truth navigable cells mapped as navigable
    fidelity: float  # % of cells mapped navigable that are navigable
    located: int  # initial samples with a rock detection within 3 m
    located_mask: tuple[bool, ...]  # per initial sample

    def as_dict(self) -> dict:
        return {"mapped_percent": self.mapped, "fidelity_percent": self.fidelity,
                "rocks_located": self.located}


def map_statistics(worldmap: np.ndarray, ground_truth: np.ndarray,
                   samples_pos: tuple[Sequence[float], Sequence[float]] | None) -> MapStats:
    """Score a world map as the Udacity starter does (rounded to 0.1 %).

    A sample counts as located when any rock cell (green > 0) lies within
    3 m of its position (the positions the first telemetry reported).
    """
    nav = worldmap[:, :, 2] > 0
    truth = ground_truth[:, :, 1] > 0
    good = np.count_nonzero(nav & truth)
    total = np.count_nonzero(nav)
    mapped = round(100.0 * int(good) / max(int(np.count_nonzero(truth)), 1), 1)
    fidelity = round(100.0 * int(good) / int(total), 1) if total else 0.0
    located = []
    rock_y, rock_x = np.nonzero(worldmap[:, :, 1] > 0)  # (a strided nonzero is slow)
    if samples_pos is not None:
        for sx, sy in zip(*samples_pos):
            located.append(bool(rock_x.size) and bool(
                np.min((sx - rock_x) ** 2 + (sy - rock_y) ** 2) < 9.0))
    return MapStats(mapped, fidelity, sum(located), tuple(located))


def encode_jpeg_b64(rgb: np.ndarray, quality: int = 75) -> str:
    """Encode an RGB uint8 image as a base64 JPEG string."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return base64.b64encode(buf.tobytes()).decode("ascii")


def map_view(Rover: RoverState, stats: MapStats | None = None) -> np.ndarray:
    """The starter's map inset as an RGB uint8 image, north up, with scores.

    Obstacle evidence is normalised to a mean of 255 and hidden where the
    navigable channel is at least as strong; the ground truth is overlaid at
    half intensity in green; located samples are marked white.
    """
    worldmap = Rover.worldmap
    if stats is None:
        stats = map_statistics(worldmap, Rover.ground_truth, Rover.samples_pos)
    navigable = np.ascontiguousarray(worldmap[:, :, 2])
    obstacle = np.ascontiguousarray(worldmap[:, :, 0])
    for channel in (obstacle, navigable):  # scale the mean of the nonzero cells to 255
        count = np.count_nonzero(channel)
        if count:
            channel *= 255.0 * count / channel.sum(dtype=np.float64)
    obstacle[navigable >= obstacle] = 0
    plotmap = np.zeros((WORLD_SIZE, WORLD_SIZE, 3), dtype=np.uint8)
    plotmap[:, :, 0] = np.clip(obstacle, 0, 255)
    plotmap[:, :, 2] = np.clip(navigable, 0, 255)
    view = cv2.addWeighted(plotmap, 1.0, Rover.ground_truth, 0.5, 0)
    if Rover.samples_pos is not None:
        for (sx, sy), found in zip(zip(*Rover.samples_pos), stats.located_mask):
            if found:
                x, y = int(sx), int(sy)
                view[max(y - 2, 0):y + 2, max(x - 2, 0):x + 2] = 255
    view = np.ascontiguousarray(np.flipud(view))
    lines = (f"Time: {Rover.total_time or 0.0:.1f} s", f"Mapped: {stats.mapped}%",
             f"Fidelity: {stats.fidelity}%", "Rocks",
             f"  Located: {stats.located}", f"  Collected: {Rover.samples_collected}")
    for i, text in enumerate(lines):  # uint8 image: works with OpenCV 4 and 5
        cv2.putText(view, text, (0, 10 + 15 * i), cv2.FONT_HERSHEY_COMPLEX, 0.4,
                    (255, 255, 255), 1)
    return view


def create_output_images(Rover: RoverState, stats: MapStats | None = None,
                         vision_b64: str | None = None) -> tuple[str, str]:
    """The two inset images the simulator shows: (map view, vision image).

    Both are base64 JPEG strings; as a side effect ``Rover.samples_located``
    is updated (starter semantics). ``vision_b64`` may pass the encoded
    vision image when the caller knows it is unchanged.
    """
    if stats is None:
        stats = map_statistics(Rover.worldmap, Rover.ground_truth, Rover.samples_pos)
    Rover.samples_located = stats.located
    return (encode_jpeg_b64(map_view(Rover, stats)),
            vision_b64 or encode_jpeg_b64(Rover.vision_image))


# --------------------------------------------------------------------------- #
# Recordings in the simulator's training-mode format
# --------------------------------------------------------------------------- #
LOG_HEADER = ("Path", "SteerAngle", "Throttle", "Brake", "Speed", "X_Position",
              "Y_Position", "Pitch", "Yaw", "Roll")


def dotnet_float(value: float) -> str:
    """Format like C# ``float.ToString()`` (7 significant digits, "E-07").

    .NET uses fixed point only when -5 < exponent < 7 (the precision), e.g.
    99.66999 and 0.0002364085, and scientific otherwise: 2.093137E-07,
    1.338899E-05.
    """
    value = float(value)
    if value == 0 or not math.isfinite(value):
        return "0" if value == 0 else ("NaN" if math.isnan(value) else
                                       ("Infinity" if value > 0 else "-Infinity"))
    exponent = math.floor(math.log10(abs(float(f"{value:.6e}"))))
    if -5 < exponent < 7:
        text = f"{value:.{max(6 - exponent, 0)}f}"
        return text.rstrip("0").rstrip(".") if "." in text else text
    mantissa, exp = f"{value:.6E}".split("E")
    mantissa = mantissa.rstrip("0").rstrip(".")
    return f"{mantissa}E{exp[0]}{int(exp[1:]):02d}"


class RecordingWriter:
    """Write a recording that ``replay.py`` and Udacity's notebook can read.

    Layout: ``folder/robot_log.csv`` (header ``Path;SteerAngle;...;Roll``,
    values as C# ``float.ToString()``) and one JPEG per row in
    ``folder/<image_subdir>/<prefix><yyyy_MM_dd_HH_mm_ss_fff>.jpg``. The
    Udacity layout is ``image_subdir='IMG'``, ``prefix='robocam_'``; the
    starter's ``drive_rover.py image_folder`` layout is ``''`` and ``''``.
    Rows are flushed as written, so a killed process loses at most one row.
    """

    def __init__(self, folder: str | os.PathLike, separator: str = ";",
                 image_subdir: str = "IMG", prefix: str = "robocam_"):
        self.folder = Path(folder)
        self.image_dir = self.folder / image_subdir if image_subdir else self.folder
        self.image_dir.mkdir(parents=True, exist_ok=True)
        self.separator = separator
        self.prefix = prefix
        log_path = self.folder / "robot_log.csv"
        new = not log_path.exists() or log_path.stat().st_size == 0
        self._log = open(log_path, "a", newline="", encoding="utf-8")
        if new:
            self._log.write(separator.join(LOG_HEADER) + "\n")
            self._log.flush()
        self._last_name = None
        self.rows = 0

    def write(self, jpeg: bytes, steer: float, throttle: float, brake: float,
              speed: float, x: float, y: float, pitch: float, yaw: float,
              roll: float, stamp: _dt.datetime | None = None) -> Path:
        """Save one frame (JPEG bytes as received) and its log row."""
        stamp = stamp or _dt.datetime.now()
        name = self.prefix + stamp.strftime("%Y_%m_%d_%H_%M_%S_%f")[:-3]
        if name == self._last_name or (self.image_dir / f"{name}.jpg").exists():
            suffix = 1  # several frames in one millisecond: keep them all
            while (self.image_dir / f"{name}_{suffix}.jpg").exists():
                suffix += 1
            name = f"{name}_{suffix}"
        self._last_name = name
        path = self.image_dir / f"{name}.jpg"
        path.write_bytes(jpeg)
        rel = path.relative_to(self.folder).as_posix()
        values = (steer, throttle, brake, speed, x, y, pitch, yaw, roll)
        self._log.write(self.separator.join([rel] + [dotnet_float(v) for v in values]) + "\n")
        self._log.flush()
        self.rows += 1
        return path

    def close(self) -> None:
        self._log.close()

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclasses.dataclass(frozen=True)
class RecordedFrame:
    """One row of a recording (units as in ``RoverState``)."""

    image_path: Path
    steer: float
    throttle: float
    brake: float
    speed: float
    x: float
    y: float
    pitch: float
    yaw: float
    roll: float


def read_recording(folder: str | os.PathLike) -> list[RecordedFrame]:
    """Read ``folder/robot_log.csv`` (';' or ',' separated).

    Image paths are resolved by file name: ``folder/<Path>``, then
    ``folder/IMG/<name>``, then ``folder/<name>`` (Udacity's logs say
    ``../test_dataset/IMG/<name>.jpg`` or an absolute path of the recording
    machine). Raises FileNotFoundError for a missing log or image and
    ValueError for a malformed row.
    """
    folder = Path(folder)
    log_path = folder / "robot_log.csv"
    if not log_path.is_file():
        raise FileNotFoundError(f"no robot_log.csv in {folder}")
    with open(log_path, newline="", encoding="utf-8") as f:
        header = f.readline()
        separator = ";" if ";" in header else ","
        columns = [c.strip() for c in header.strip().split(separator)]
        missing = [c for c in LOG_HEADER if c not in columns]
        if missing:
            raise ValueError(f"{log_path}: header lacks {', '.join(missing)}")
        frames = []
        for lineno, row in enumerate(csv.reader(f, delimiter=separator), start=2):
            if not row or not "".join(row).strip():
                continue
            if len(row) != len(columns):
                raise ValueError(f"{log_path}:{lineno}: {len(row)} fields, expected {len(columns)}")
            rec = dict(zip(columns, row))
            name = rec["Path"].strip().replace("\\", "/")
            candidates = [folder / name, folder / "IMG" / Path(name).name, folder / Path(name).name]
            image = next((c for c in candidates if c.is_file()), None)
            if image is None:
                raise FileNotFoundError(f"{log_path}:{lineno}: image {name} not found")
            try:
                nums = [parse_float(rec[c]) for c in LOG_HEADER[1:]]
            except ValueError as exc:
                raise ValueError(f"{log_path}:{lineno}: {exc}") from None
            frames.append(RecordedFrame(image.resolve(), *nums))
    return frames


def iter_recording_images(frames: Sequence[RecordedFrame]) -> Iterator[tuple[RecordedFrame, np.ndarray]]:
    """Yield (frame, RGB image) for each recorded frame."""
    for frame in frames:
        bgr = cv2.imread(str(frame.image_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"cannot decode {frame.image_path}")
        yield frame, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


# --------------------------------------------------------------------------- #
# Videos
# --------------------------------------------------------------------------- #
def compose_video_frame(camera: np.ndarray, warped: np.ndarray | None,
                        vision: np.ndarray, mapview: np.ndarray) -> np.ndarray:
    """One video frame, RGB 640 x 360: camera | warped on top, vision | map below.

    ``camera``, ``warped`` and ``vision`` are 320x160 RGB; ``mapview`` is the
    200x200 map inset (``map_view``). ``warped`` may be None (black panel).
    """
    frame = np.zeros((360, 640, 3), dtype=np.uint8)
    frame[:160, :320] = camera
    if warped is not None:
        frame[:160, 320:] = warped
    frame[180:340, :320] = vision
    frame[160:360, 380:580] = mapview
    return frame


class VideoWriter:
    """Write RGB frames to an MP4 (mp4v) file with OpenCV."""

    def __init__(self, path: str | os.PathLike, fps: float, size: tuple[int, int] = (640, 360)):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"),
                                       float(fps), size)
        if not self._writer.isOpened():
            raise OSError(f"cannot write video {self.path} (no mp4v encoder in this OpenCV?)")
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        self._writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> None:
        self._writer.release()

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
