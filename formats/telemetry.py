"""The simulator's telemetry, as the Unity simulator sends it and an autopilot reads it.

Every value of a ``telemetry`` event is a string: numbers in .NET "N4"/"N2" format under the
simulator's culture (en-US "1,234.5000", de-DE "1.234,5000", fr-FR "1 234,5000"), lists joined
by ';' (builds since 2017-05-30) or ',' (older builds), the camera frame as a base64 JPEG.
``parse_telemetry`` is a strict, locale-proof parser: it raises ``TelemetryError`` listing every
problem, so that the caller can answer with a safe command and keep its map.

Units: positions in metres (world frame, 1 map cell = 1 m), yaw/pitch/roll in degrees as the
simulator reports them (yaw CCW from +x, pitch/roll 0..360), speed in m/s (signed), steering
in degrees (+ = left).

This module is shared by the autopilot side (``supporting_functions``, the server) and the
simulator side (``roversim.gym_env`` reads its observations with it); it imports neither.
"""
from __future__ import annotations

import base64
import dataclasses
import math
import re
from typing import Sequence

import cv2
import numpy as np

from formats.telemetry_limits import check_coordinates, check_field_size, image_dimensions, short_repr

IMAGE_SHAPE = (160, 320, 3)  # camera frame rows, columns, RGB

TELEMETRY_KEYS = (
    "steering_angle", "throttle", "brake", "speed", "position", "pitch", "yaw",
    "roll", "near_sample", "picking_up", "sample_count", "samples_x",
    "samples_y", "image",
)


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
# A plain number such as "0.2000", "-12.5" or "6": every branch of parse_float gives
# float(text) for it, so it takes a shortcut (most telemetry values look like this).
_SIMPLE_NUMBER = re.compile(r"[+-]?[0-9]+(?:\.[0-9]+)?")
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
    if _SIMPLE_NUMBER.fullmatch(text):
        return float(text)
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


# OpenCV >= 4.10 decodes straight to RGB: the same pixels as decoding to BGR and swapping.
_IMREAD_RGB = getattr(cv2, "IMREAD_COLOR_RGB", None)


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
        img = cv2.imdecode(np.frombuffer(raw, np.uint8), _IMREAD_RGB or cv2.IMREAD_COLOR)
    except cv2.error:
        img = None
    if img is None:
        raise ValueError(f"image is not a JPEG/PNG ({len(raw)} bytes)")
    if img.shape != IMAGE_SHAPE:
        raise ValueError(f"image is {img.shape[1]}x{img.shape[0]}, expected 320x160")
    return (img if _IMREAD_RGB else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)), raw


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
