"""Udacity's real ``test_dataset`` next to roversim: logged poses, frames rendered at them, and
how alike the two segment.

The real data lives outside the repository (``../shared/udacity``: ``test_dataset/robot_log.csv``
+ ``IMG/``, ``calibration_images/map_bw.png``) and is read at run time, never copied.

Pose conventions (the same as ``RoverSim.render``): the log's ``Pitch``/``Roll`` are Unity's
``localEulerAngles`` (0..360 deg) and are made signed here; pitch > 0 = nose down is also the
renderer's sign, but the log's roll > 0 = right side *up* while ``Renderer.render`` takes
roll > 0 = right side *down*, so the renderer gets ``-roll`` (``RoverSim._renderer_roll``).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import cv2
import numpy as np

if TYPE_CHECKING:  # the camera (and its compiled kernel) is only needed to render
    from roversim.camera import Renderer

__all__ = ["LoggedFrame", "read_robot_log", "load_real_frame", "render_logged", "mask_iou"]


def _signed_deg(a: float) -> float:
    """Unity's 0..360 Euler angle as a signed angle in (-180, 180] degrees."""
    return a - 360.0 if a > 180.0 else a


@dataclass(frozen=True)
class LoggedFrame:
    """One row of ``robot_log.csv``.

    Attributes:
        index: row number (0 = first frame).
        image: path of the camera JPEG.
        x, y: logged rover position (m, world frame).
        yaw_deg: CCW from +x (deg).
        pitch_deg: body pitch (deg, signed, > 0 = nose down).
        roll_deg: body roll (deg, signed, Unity / log sign: > 0 = right side up).
    """

    index: int
    image: Path
    x: float
    y: float
    yaw_deg: float
    pitch_deg: float
    roll_deg: float

    @classmethod
    def from_log(cls, index: int, image: str | Path, x: float, y: float, pitch: float, yaw: float,
                 roll: float) -> "LoggedFrame":
        """A frame from a log row's values as Unity writes them (pitch/roll 0..360 deg), e.g.
        a ``formats.recording.RecordedFrame``'s."""
        return cls(index, Path(image), float(x), float(y), float(yaw), _signed_deg(float(pitch)),
                   _signed_deg(float(roll)))


def read_robot_log(log_path: str | Path) -> list[LoggedFrame]:
    """The rows of a Udacity ``robot_log.csv`` (``;``-separated, training-mode format); image
    paths are resolved to ``IMG/<name>`` beside the log."""
    log_path = Path(log_path)
    with open(log_path, newline="") as fh:
        rows = list(csv.reader(fh, delimiter=";"))[1:]
    frames = []
    for i, row in enumerate(rows):
        x, y, pitch, yaw, roll = (float(row[k]) for k in (5, 6, 7, 8, 9))
        frames.append(LoggedFrame.from_log(i, log_path.parent / "IMG" / Path(row[0].replace("\\", "/")).name,
                                           x, y, pitch, yaw, roll))
    return frames


def load_real_frame(frame: LoggedFrame) -> np.ndarray:
    """The logged camera frame as (160, 320, 3) uint8 RGB."""
    bgr = cv2.imread(str(frame.image), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(frame.image)
    return np.ascontiguousarray(bgr[..., ::-1])


def render_logged(renderer: "Renderer", frame: LoggedFrame,
                  samples: Iterable[tuple[float, float, float]] = (), jpeg: bool = True) -> np.ndarray:
    """``renderer``'s frame (RGB uint8) at the logged pose of ``frame``, with the simulator's
    sign conventions (the renderer gets ``-roll``). With ``jpeg`` (default) the frame goes
    through the simulator's JPEG q75 round trip, like the telemetry image the autopilot sees.
    ``samples`` are gold rocks ``(x, y, diameter_m)``."""
    args = (frame.x, frame.y, frame.yaw_deg, frame.pitch_deg, -frame.roll_deg, list(samples))
    if not jpeg:
        return renderer.render(*args)
    buf = np.frombuffer(renderer.render_jpeg(*args), np.uint8)
    return np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])


def mask_iou(a: np.ndarray, b: np.ndarray, within: np.ndarray | None = None) -> float:
    """Intersection over union of two binary masks (nonzero = set), counted only where
    ``within`` is nonzero (default: everywhere). NaN when both masks are empty there."""
    a, b = np.asarray(a) != 0, np.asarray(b) != 0
    if within is not None:
        w = np.asarray(within) != 0
        a, b = a & w, b & w
    union = int(np.count_nonzero(a | b))
    if union == 0:
        return float("nan")
    return float(np.count_nonzero(a & b)) / union
