"""The Udacity starter's world-map inset (``inset_image1``): how it is drawn, and how to read it
back.

Layout (the starter's ``create_output_images``; ``supporting_functions.map_view`` draws the
same): the world map at 1 px per 1 m cell, the ground truth's size (200 x 200 for Udacity's
map), flipped vertically (north up: image row ``H - 1 - y`` holds world row ``y``); blue = the
navigable evidence scaled to a mean of 255, red = obstacle evidence scaled likewise and hidden
where the navigable evidence is at least as strong, green = the ground truth at half intensity
(127 or 128 on navigable cells); a located sample is a white 4 x 4 square on world cells
``[y - 2, y + 2) x [x - 2, x + 2)`` (its integer position); six lines of white text at the top
left (time, mapped, fidelity, rocks located and collected). It goes out as a JPEG (quality 75,
4:2:0 chroma: colour is sent at half resolution).

:func:`read_map_inset` recovers the cells the inset shows navigable and the samples it marks
located, so that the simulator's grader scores what a solution shows with the starter's
formulas (``formats.scoring``), not what it says. Frames: every array it returns is in the world
frame, ``[y, x]``, 1 m cells.
"""
from __future__ import annotations

import base64
import binascii
import dataclasses
import functools
from typing import Sequence

import cv2
import numpy as np

#: The text: font, scale and thickness of ``cv2.putText``, white.
TEXT_FONT = cv2.FONT_HERSHEY_COMPLEX
TEXT_SCALE = 0.4
TEXT_THICKNESS = 1
TEXT_LINES = 6
#: A located sample's square reaches this many cells from its integer position (the starter's
#: ``rock_size``).
MARKER_HALF = 2
#: The JPEG quality the starter's PIL and this project's encoder use.
JPEG_QUALITY = 75

#: Blue (0..255) from which a cell counts as shown navigable: half of full strength. The
#: report's autopilot draws every navigable cell at 255; the starter's evidence counts are
#: scaled to a mean of 255, so a cell seen less than half as often as the average one is drawn
#: darker than this (and on screen hardly differs from the black around it).
NAVIGABLE_BLUE = 128
#: Blue above this but not above NAVIGABLE_BLUE is a faint cell: counted apart, not navigable.
FAINT_BLUE = 32
#: Green above the half-green ground truth by more than this is white (text or a marker).
WHITE_EXCESS = 50
#: Share of the readable pixels whose green must agree with the half-green ground truth, on the
#: navigable cells and on the others, for the inset to be read as the starter's layout.
MIN_TRUTH_AGREEMENT = 0.95
#: A colour weaker than this share of the other (red vs blue) is the JPEG's bleeding, not drawn.
EXCLUSIVE = 0.5
#: Re-encoding passes that undo the JPEG's colour blur (see ``_refine``).
REFINE_PASSES = 2


def text_origin(line: int) -> tuple[int, int]:
    """Where ``cv2.putText`` starts text line ``line`` (0..5): (x, y) px from the inset's top left."""
    return 0, 10 + 15 * line


#: The widest text each line shows in a run (the starter's format), for the text zone.
_WIDEST_TEXT = ("Time: 9999.9 s", "Mapped: 100.0%", "Fidelity: 100.0%", "Rocks",
                "  Located: 6", "  Collected: 6")


@functools.lru_cache(maxsize=8)
def text_zone(shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool in the inset's own orientation (row 0 at the top): the boxes the six text
    lines can cover, 2 px of margin round each. Read-only."""
    zone = np.zeros(shape, bool)
    for line, text in enumerate(_WIDEST_TEXT):
        (width, height), baseline = cv2.getTextSize(text, TEXT_FONT, TEXT_SCALE, TEXT_THICKNESS)
        x, y = text_origin(line)
        zone[max(y - height - 2, 0):y + baseline + 2, max(x - 2, 0):x + width + 2] = True
    zone.setflags(write=False)
    return zone


def marker_cells(x: float, y: float, shape: tuple[int, int]) -> tuple[slice, slice]:
    """(rows, cols) of the world cells a located sample at ``(x, y)`` m is marked on, clipped
    to the map (the starter's ``[y - 2:y + 2, x - 2:x + 2]`` on its integer position)."""
    ix, iy = int(x), int(y)
    rows = slice(*slice(max(iy - MARKER_HALF, 0), iy + MARKER_HALF).indices(shape[0])[:2])
    cols = slice(*slice(max(ix - MARKER_HALF, 0), ix + MARKER_HALF).indices(shape[1])[:2])
    return rows, cols


class InsetUnreadable(ValueError):
    """The inset is not the starter's layout for this world (the message says why)."""


@dataclasses.dataclass(frozen=True)
class InsetReading:
    """What a map inset shows, in the world frame (``[y, x]``, 1 m cells).

    ``navigable``: cells shown navigable; ``hidden``: cells under the text or a marker, whose
    colour is lost (each takes the reading of the nearest readable cell, in ``navigable``);
    ``located``: per sample, whether its marker is drawn; ``truth_agreement``: how well the
    inset's green shows the ground truth (the smaller share of agreeing pixels, on navigable and
    on other cells; 1.0 = exactly); ``faint``: readable cells drawn a faint blue (above
    ``FAINT_BLUE``, not above ``NAVIGABLE_BLUE``), which are not counted navigable.
    """

    navigable: np.ndarray
    hidden: np.ndarray
    located: tuple[bool, ...]
    truth_agreement: float
    faint: int = 0


def decode_inset_image(b64: str) -> np.ndarray:
    """The RGB uint8 image of a base64 JPEG/PNG inset; InsetUnreadable when there is none."""
    return _decode(b64)[0]


def _decode(b64: str) -> tuple[np.ndarray, bool]:
    """(the RGB uint8 image of a base64 inset, whether it is a JPEG)."""
    if not isinstance(b64, str) or not b64.strip():
        raise InsetUnreadable("no map inset sent (inset_image1 is empty)")
    try:
        raw = base64.b64decode(b64, validate=False)
    except (binascii.Error, ValueError) as exc:
        raise InsetUnreadable(f"inset_image1 is not base64 ({exc})") from exc
    bgr = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InsetUnreadable("inset_image1 is not an image JPEG or PNG can decode")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), raw[:2] == b"\xff\xd8"


def read_map_inset(b64: str, truth: np.ndarray,
                   samples: Sequence[tuple[float, float]]) -> InsetReading:
    """Read a starter-layout map inset against the world's ground truth.

    ``truth``: (H, W) bool, navigable cells (``[y, x]``); ``samples``: the samples' (x, y) m as
    the first telemetry reported them (the positions the starter marks). Raises
    InsetUnreadable when the inset is missing, is not an image, has another size, or does not
    show this world's ground truth at half green where the starter draws it (a solution with a
    layout of its own, an unflipped map, or one scored against another map).
    """
    truth = np.asarray(truth, dtype=bool)
    rgb, lossy = _decode(b64)
    if rgb.shape[:2] != truth.shape:
        raise InsetUnreadable(
            f"the map inset is {rgb.shape[1]}x{rgb.shape[0]} px; the starter's is the world "
            f"map, {truth.shape[1]}x{truth.shape[0]}")
    image_truth = truth[::-1]  # the inset's orientation: north up
    green = np.where(image_truth, 127.5, 0.0)
    text = text_zone(truth.shape) & (rgb[..., 1] > green + WHITE_EXCESS)
    world = rgb[::-1]
    located = tuple(_marker_drawn(world, x, y) for x, y in samples)
    hidden_world = text[::-1].copy()
    for (x, y), drawn in zip(samples, located):
        if drawn:
            rows, cols = marker_cells(x, y, truth.shape)
            hidden_world[max(rows.start - 1, 0):rows.stop + 1, max(cols.start - 1, 0):cols.stop + 1] = True
    hidden = hidden_world[::-1]
    readable = ~hidden
    agreement = _agreement(rgb[..., 1], image_truth, readable)
    if agreement < MIN_TRUTH_AGREEMENT:
        raise InsetUnreadable(_why_not_starter(rgb[..., 1], image_truth, readable, agreement))
    blue = (_refine(rgb, green, hidden) if lossy else rgb.astype(np.float64))[..., 2]
    navigable = (blue > NAVIGABLE_BLUE)[::-1]
    faint = int(np.count_nonzero((blue > FAINT_BLUE) & (blue <= NAVIGABLE_BLUE) & readable))
    if hidden_world.any() and not hidden_world.all():
        from scipy import ndimage

        nearest = ndimage.distance_transform_edt(hidden_world, return_distances=False,
                                                 return_indices=True)
        navigable = navigable[nearest[0], nearest[1]]
    return InsetReading(navigable=np.ascontiguousarray(navigable), hidden=hidden_world,
                        located=located, truth_agreement=round(float(agreement), 4), faint=faint)


def _marker_drawn(world_rgb: np.ndarray, x: float, y: float) -> bool:
    """A white square at the sample's cells: their darkest channel is bright on average (the
    JPEG softens a 4 x 4 square's rim, not its core)."""
    rows, cols = marker_cells(x, y, world_rgb.shape[:2])
    square = world_rgb[rows, cols]
    return bool(square.size) and float(square.min(axis=2).mean()) > 180.0


def _agreement(green: np.ndarray, image_truth: np.ndarray, readable: np.ndarray) -> float:
    """How well green marks the ground truth on the readable pixels: the smaller of the share of
    navigable pixels with green above a quarter and the share of the others without (so that
    a map with little navigable ground is not read as agreeing because most of it is dark)."""
    shown = green > 64
    shares = []
    for where, expect in ((image_truth & readable, True), (~image_truth & readable, False)):
        count = np.count_nonzero(where)
        if count:
            shares.append(np.count_nonzero((shown == expect) & where) / count)
    return float(min(shares)) if shares else 0.0


def _why_not_starter(green: np.ndarray, image_truth: np.ndarray, readable: np.ndarray,
                     agreement: float) -> str:
    """The message for an inset whose green is not the ground truth where the starter puts it."""
    lead = (f"the map inset is not the starter's layout: its green agrees with this world's "
            f"ground truth on {100 * agreement:.0f} % of the pixels")
    if _agreement(green, image_truth[::-1], readable) >= MIN_TRUTH_AGREEMENT:
        return lead + " (the map is drawn without the starter's vertical flip)"
    half = np.count_nonzero((green > 96) & (green < 160) & readable)
    if half < 0.2 * np.count_nonzero(image_truth & readable):
        return lead + " (no half-green ground truth is drawn)"
    return lead + (" (another map is drawn: does the solution score against another "
                   "map_bw.png? pass the one it reads with --world)")


def _jpeg_round_trip(rgb: np.ndarray) -> np.ndarray:
    """``rgb`` (float) through the starter's JPEG (quality 75, 4:2:0) and back, as float."""
    bgr = cv2.cvtColor(np.clip(rgb + 0.5, 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise RuntimeError("JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB).astype(np.float64)


def _refine(rgb: np.ndarray, green: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """The drawn image (float RGB) the JPEG most likely came from (a PNG is taken as it is).

    The JPEG keeps brightness per pixel but colour per 2 x 2 block, so a red cell beside a blue
    one comes out purple on both. What is known of the drawn image is put back and the result
    re-encoded: green is the ground truth's half green (outside the text and the markers), and
    a colour under ``EXCLUSIVE`` of the other one (red vs blue) is the JPEG's bleeding (the
    starter draws a cell red, blue, or both when its obstacle evidence is the stronger: pink).
    What the re-encoded image still misses of the received one is added back,
    ``REFINE_PASSES`` times.
    """
    received = rgb.astype(np.float64)
    drawn = received.copy()
    readable = ~hidden

    def project(image: np.ndarray) -> np.ndarray:
        image = np.clip(image, 0, 255)
        image[..., 1] = np.where(readable, green, image[..., 1])
        red, blue = image[..., 0], image[..., 2]
        weak_blue = (blue < EXCLUSIVE * red) & readable
        weak_red = (red < EXCLUSIVE * blue) & readable
        blue[weak_blue] = 0
        red[weak_red] = 0
        return image

    for _ in range(REFINE_PASSES):
        drawn = project(drawn)
        drawn = drawn + (received - _jpeg_round_trip(drawn))
    return project(drawn)
