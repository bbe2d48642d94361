"""Rover state, the starter's update and output images, and map scoring.

This module keeps the Udacity starter's name and role (``update_rover`` and
``create_output_images`` live here) and adds what the starter did loosely:

* ``RoverState``: the whole state of one rover, created per connection.
* ``map_statistics``: the starter's scoring (mapped %, fidelity %, rocks
  located) as a function of the world map and the ground truth; its formulas are
  ``formats.scoring``'s, which the simulator's grader uses too.
* ``map_view`` and ``create_output_images``: the map and vision insets.

The telemetry parser (``parse_telemetry``, ``Telemetry``, ``TelemetryError``, a strict,
locale-proof reader of the simulator's strings) lives in ``formats.telemetry``, shared with the
simulator, and is re-exported here. Recordings (``robot_log.csv`` + images) and videos live in
``formats.recording``.

Frames and units: world map 200 x 200 cells of 1 m, indexed
``worldmap[y, x, channel]``; positions in metres; yaw, pitch and roll in degrees
as the simulator reports them (yaw CCW from +x, pitch/roll 0..360).
"""
from __future__ import annotations

import base64
import dataclasses
import functools
import os
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from compiled import kernels

# The telemetry format and its parser live in formats.telemetry (shared with the simulator);
# they are re-exported here, where the starter's users look for them.
from formats.scoring import LOCATED_WITHIN_M2, located_samples, mapped_and_fidelity
from formats.telemetry import (IMAGE_SHAPE, TELEMETRY_KEYS, Telemetry, TelemetryError,  # noqa: F401
                               decode_image, parse_float, parse_number_list, parse_telemetry)

WORLD_SIZE = 200  # world map side, cells of 1 m
REPO_DIR = Path(__file__).resolve().parent
DEFAULT_GROUND_TRUTH = REPO_DIR / "calibration_images" / "map_bw.png"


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


def _channel(image: np.ndarray, index: int) -> np.ndarray:
    """A contiguous copy of one channel of an (H, W, C) array (OpenCV's copy when it can)."""
    if image.flags.c_contiguous and image.dtype in (np.uint8, np.float32, np.float64):
        return cv2.extractChannel(image, index)
    return np.ascontiguousarray(image[:, :, index])


def _count_nonzero(a: np.ndarray) -> int:
    """``np.count_nonzero`` (NaN counts, -0.0 does not), with OpenCV for 2-D arrays."""
    if a.ndim == 2 and a.dtype in (np.uint8, np.float32, np.float64) and a.flags.c_contiguous:
        return cv2.countNonZero(a)
    return int(np.count_nonzero(a))


def map_statistics(worldmap: np.ndarray, ground_truth: np.ndarray,
                   samples_pos: tuple[Sequence[float], Sequence[float]] | None) -> MapStats:
    """Score a world map as the Udacity starter does (rounded to 0.1 %).

    A sample counts as located when any rock cell (green > 0) lies within
    3 m of its position (the positions the first telemetry reported).
    """
    if _is_world_map(worldmap) and _is_ground_truth_for(ground_truth, worldmap):
        return _map_statistics_compiled(worldmap, ground_truth, samples_pos)
    return _map_statistics(_channel(worldmap, 2), _channel(worldmap, 1), _channel(ground_truth, 1),
                           samples_pos)


def _is_world_map(a: np.ndarray) -> bool:
    """A (H, W, 3) float32 array, like ``RoverState.worldmap``: what the kernels take."""
    return isinstance(a, np.ndarray) and a.dtype == np.float32 and a.ndim == 3 and a.shape[2] == 3


def _is_ground_truth_for(truth: np.ndarray, worldmap: np.ndarray) -> bool:
    """A (H, W, 3) uint8 array of the world map's size, like ``load_ground_truth``'s."""
    return isinstance(truth, np.ndarray) and truth.dtype == np.uint8 and truth.ndim == 3 \
        and truth.shape == worldmap.shape


def _map_statistics_compiled(worldmap: np.ndarray, truth: np.ndarray, samples_pos) -> MapStats:
    """``_map_statistics`` in one compiled pass over the maps (``kernels.map_scores``)."""
    samples = list(zip(*samples_pos)) if samples_pos is not None else []
    sx, sy = (np.array([p[i] for p in samples], dtype=float) for i in (0, 1))
    good, total, truth_count, found = kernels.map_scores(worldmap, truth, sx, sy,
                                                         LOCATED_WITHIN_M2)
    mapped, fidelity = mapped_and_fidelity(good, total, truth_count)
    located = tuple(bool(v) for v in found) if samples_pos is not None else ()
    return MapStats(mapped, fidelity, sum(located), located)


def _map_statistics(nav_raw: np.ndarray, rock_raw: np.ndarray, truth_raw: np.ndarray,
                    samples_pos) -> MapStats:
    """``map_statistics`` of the (200, 200) navigable, rock and ground-truth channels."""
    nav = nav_raw > 0
    truth = truth_raw > 0
    good = np.count_nonzero(nav & truth)
    mapped, fidelity = mapped_and_fidelity(good, np.count_nonzero(nav), np.count_nonzero(truth))
    located: tuple[bool, ...] = ()
    if samples_pos is not None:
        located = located_samples(rock_raw > 0, list(zip(*samples_pos)))
    return MapStats(mapped, fidelity, sum(located), located)


def encode_jpeg_b64(rgb: np.ndarray, quality: int = 75) -> str:
    """Encode an RGB uint8 image as a base64 JPEG string."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return base64.b64encode(buf).decode("ascii")


class JpegCache:
    """``encode_jpeg_b64`` that reuses the last JPEG for a byte-for-byte identical image.

    JPEG encoding is deterministic, so an image equal to the one last encoded (same
    shape, dtype and every byte) gets the same string back without encoding again.
    ``encode`` keeps a reference to the image it encoded: pass one that nobody
    modifies afterwards, or ``copy=True``.
    """

    def __init__(self, quality: int = 75):
        self.quality = quality
        self._image: np.ndarray | None = None
        self._b64 = ""
        self.encoded = 0  # images actually encoded
        self.reused = 0

    def encode(self, rgb: np.ndarray, copy: bool = False) -> str:
        last = self._image
        if last is not None and last.shape == rgb.shape and last.dtype == rgb.dtype and (
                cv2.norm(last, rgb, cv2.NORM_INF) == 0):
            self.reused += 1
            return self._b64
        self._b64 = encode_jpeg_b64(rgb, self.quality)
        self._image = rgb.copy() if copy else rgb
        self.encoded += 1
        return self._b64


def _scale_mean_to_255(channel: np.ndarray) -> None:
    """Scale a map channel in place so that the mean of its nonzero cells is 255."""
    count = _count_nonzero(channel)
    if count:
        channel *= 255.0 * count / channel.sum(dtype=np.float64)


# The last navigable channel map_view() scaled, with its results: (raw, scaled, uint8). On a
# repeated telemetry that channel is unchanged (only obstacle evidence grows), and equal
# values give equal results. Only the obstacle channel is recomputed then.
_last_navigable: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


def _scaled_navigable(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(scaled float channel, clipped uint8 channel) of the map's navigable channel, read-only.

    Reuses the last result when ``raw`` holds the same values (NORM_INF of the
    difference is 0: every value equal; a NaN anywhere never matches).
    """
    global _last_navigable
    last = _last_navigable
    if last is not None and last[0].shape == raw.shape and last[0].dtype == raw.dtype and (
            cv2.norm(last[0], raw, cv2.NORM_INF) == 0):
        return last[1], last[2]
    scaled = raw.copy()
    _scale_mean_to_255(scaled)
    blue = np.clip(scaled, 0, 255).astype(np.uint8)
    for a in (raw, scaled, blue):
        a.setflags(write=False)
    _last_navigable = (raw, scaled, blue)
    return scaled, blue


def map_view(Rover: RoverState, stats: MapStats | None = None) -> np.ndarray:
    """The starter's map inset as an RGB uint8 image, north up, with scores.

    Obstacle evidence is normalised to a mean of 255 and hidden where the
    navigable channel is at least as strong; the ground truth is overlaid at
    half intensity in green; located samples are marked white.
    """
    worldmap = Rover.worldmap
    if stats is None:
        stats = map_statistics(worldmap, Rover.ground_truth, Rover.samples_pos)
    view = _plot_map_compiled(worldmap, Rover.ground_truth) \
        if _is_world_map(worldmap) and _is_ground_truth_for(Rover.ground_truth, worldmap) else None
    if view is None:  # any other map, or non-finite values: NumPy and OpenCV
        navigable, blue = _scaled_navigable(_channel(worldmap, 2))
        obstacle = _channel(worldmap, 0)
        _scale_mean_to_255(obstacle)
        np.putmask(obstacle, navigable >= obstacle, 0)  # obstacle[navigable >= obstacle] = 0
        red = np.clip(obstacle, 0, 255, out=obstacle).astype(np.uint8)
        plotmap = cv2.merge((red, np.zeros_like(red), blue))
        view = cv2.flip(cv2.addWeighted(plotmap, 1.0, Rover.ground_truth, 0.5, 0), 0)
    if Rover.samples_pos is not None:
        rows = view.shape[0]
        for (sx, sy), found in zip(zip(*Rover.samples_pos), stats.located_mask):
            if found:  # view[max(y - 2, 0):y + 2, max(x - 2, 0):x + 2] = 255 before the flip
                x, y = int(sx), int(sy)
                start, stop, _ = slice(max(y - 2, 0), y + 2).indices(rows)
                if stop > start:
                    view[rows - stop:rows - start, max(x - 2, 0):x + 2] = 255
    lines = (f"Time: {Rover.total_time or 0.0:.1f} s", f"Mapped: {stats.mapped}%",
             f"Fidelity: {stats.fidelity}%", "Rocks",
             f"  Located: {stats.located}", f"  Collected: {Rover.samples_collected}")
    for i, text in enumerate(lines):
        _put_text(view, i, text, (0, 10 + 15 * i))
    return view


def _addweighted_table() -> np.ndarray:
    """(256, 256) uint8: ``cv2.addWeighted(p, 1.0, g, 0.5, 0)`` at [p, g], by OpenCV itself."""
    p, g = np.meshgrid(np.arange(256, dtype=np.uint8), np.arange(256, dtype=np.uint8),
                       indexing="ij")
    table = cv2.addWeighted(np.ascontiguousarray(p), 1.0, np.ascontiguousarray(g), 0.5, 0)
    table.setflags(write=False)
    return table


#: The map inset's blend of the plot map (weight 1) with the ground truth (weight 0.5).
MAP_BLEND = _addweighted_table()

# The last navigable channel map_view() normalised, with its results: (channel, scaled
# channel or None when it failed). A repeated telemetry leaves that channel unchanged (only
# obstacle evidence grows): equal values, equal sum, equal result.
_last_navigable_scaled: tuple[np.ndarray, np.ndarray | None] | None = None


def _normalised(channel: np.ndarray, count: int, out: np.ndarray) -> np.ndarray | None:
    """``_scale_mean_to_255`` of a contiguous float32 channel with ``count`` nonzero values,
    into ``out`` (may be ``channel``): the float64 sum is NumPy's (pairwise summation), the
    factor the same expression, the product ``kernels.scale_channel``. None when the sum is
    not finite or is zero with nonzero values (NumPy's inf/NaN arithmetic decides then)."""
    if not count:
        if out is not channel:
            out[...] = channel
        return out
    total = channel.sum(dtype=np.float64)
    if not (np.isfinite(total) and total != 0):
        return None
    kernels.scale_channel(channel, float(255.0 * count / total), out)
    return out


def _plot_map_compiled(worldmap: np.ndarray, truth: np.ndarray) -> np.ndarray | None:
    """The NumPy/OpenCV part of ``map_view`` (normalisation, mask, clip, blend, flip) with
    the compiled kernels, or None when a channel holds NaN or infinite values (or sums to
    zero with nonzero cells): the NumPy path decides then."""
    global _last_navigable_scaled
    rows, cols = worldmap.shape[:2]
    red = np.empty((rows, cols), np.float32)
    blue = np.empty((rows, cols), np.float32)
    red_count, blue_count = kernels.split_channels(worldmap, red, blue)
    last = _last_navigable_scaled
    if last is not None and last[0].shape == blue.shape and (
            cv2.norm(last[0], blue, cv2.NORM_INF) == 0):
        navigable = last[1]
    else:
        navigable = _normalised(blue, blue_count, np.empty_like(blue))
        _last_navigable_scaled = (blue, navigable)
    obstacle = _normalised(red, red_count, red)
    if navigable is None or obstacle is None:
        return None
    view = np.empty((rows, cols, 3), np.uint8)
    kernels.plot_map(obstacle, navigable, truth, MAP_BLEND, view)
    return view


MAP_FONT, MAP_FONT_SCALE = cv2.FONT_HERSHEY_COMPLEX, 0.4


@functools.lru_cache(maxsize=256)
def _text_box(text: str, origin: tuple[int, int], shape: tuple[int, ...]) -> tuple[slice, slice]:
    """The rows and columns ``cv2.putText`` may change for this line, with a 2 px margin.

    Found by drawing it on black: (OpenCV 5 anti-aliases) a pixel that stays black there
    has zero coverage, and a pixel with zero coverage keeps its colour on any background.
    """
    canvas = np.zeros(shape[:2], np.uint8)
    cv2.putText(canvas, text, origin, MAP_FONT, MAP_FONT_SCALE, 255, 1)
    rows, cols = np.flatnonzero(canvas.any(axis=1)), np.flatnonzero(canvas.any(axis=0))
    if not rows.size:
        return slice(0, 0), slice(0, 0)
    return (slice(max(int(rows[0]) - 2, 0), int(rows[-1]) + 3),
            slice(max(int(cols[0]) - 2, 0), int(cols[-1]) + 3))


# Per text line of the map inset: (text, box, the box before drawing, the box after).
_last_text: dict[int, tuple] = {}


def _put_text(view: np.ndarray, line: int, text: str, origin: tuple[int, int]) -> None:
    """``cv2.putText(view, text, origin, ...)`` in white, reusing the last drawing of this
    line when the text and the pixels under it are the same as then (the result inside
    the box depends on those alone; outside it nothing changes)."""
    box = _text_box(text, origin, view.shape)
    region = view[box]
    last = _last_text.get(line)
    if last is not None and last[0] == text and last[1] == box and last[2].shape == region.shape \
            and cv2.norm(last[2], region, cv2.NORM_INF) == 0:
        region[...] = last[3]
        return
    before = region.copy()
    cv2.putText(view, text, origin, MAP_FONT, MAP_FONT_SCALE, (255, 255, 255), 1)
    _last_text[line] = (text, box, before, region.copy())


def create_output_images(Rover: RoverState, stats: MapStats | None = None,
                         vision_b64: str | None = None,
                         map_jpeg: JpegCache | None = None) -> tuple[str, str]:
    """The two inset images the simulator shows: (map view, vision image).

    Both are base64 JPEG strings; as a side effect ``Rover.samples_located``
    is updated (starter semantics). ``vision_b64`` may pass the encoded
    vision image when the caller knows it is unchanged; ``map_jpeg`` a
    per-connection ``JpegCache`` for the map view.
    """
    if stats is None:
        stats = map_statistics(Rover.worldmap, Rover.ground_truth, Rover.samples_pos)
    Rover.samples_located = stats.located
    view = map_view(Rover, stats)
    return (map_jpeg.encode(view) if map_jpeg is not None else encode_jpeg_b64(view),
            vision_b64 or encode_jpeg_b64(Rover.vision_image))
