"""Recordings in the simulator's training-mode format, and videos.

* ``RecordingWriter``: ``robot_log.csv`` (``Path;SteerAngle;...;Roll``, values as C#
  ``float.ToString()``) plus one JPEG per row, as the simulator's training mode and the Udacity
  starter's ``drive_rover.py image_folder`` write them; used by ``rover_drive.py DIR`` and by
  the headless simulator's ``--record``.
* ``read_recording`` / ``iter_recording_images``: read such a recording back (``replay.py``,
  the golden test, the benchmarks); numbers parsed with the telemetry's locale-proof
  ``supporting_functions.parse_float``.
* ``compose_video_frame`` / ``VideoWriter``: the camera | warped / vision | map video.

Units as in the telemetry: metres, m/s, degrees (pitch/roll 0..360 as Unity reports them).
"""
from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import math
import os
from pathlib import Path
from typing import Iterator, Sequence

import cv2
import numpy as np

from formats.telemetry import parse_float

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
