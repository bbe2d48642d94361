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
import logging
import math
import os
from pathlib import Path
from typing import Iterator, Sequence

import cv2
import numpy as np

from formats.telemetry import parse_float

log = logging.getLogger(__name__)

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


def _column_key(name: str) -> str:
    """A column name as matched: lower case, letters and digits only ("X_Position",
    "x position" and "XPosition" are the same column)."""
    return "".join(ch for ch in name.lower() if ch.isalnum())


_HEADER_KEYS = tuple(_column_key(c) for c in LOG_HEADER)


class Recording(list):
    """``read_recording``'s answer: the frames (a ``list`` of ``RecordedFrame``) and what was
    left out of them.

    Attributes:
        log_path: the ``robot_log.csv`` read.
        rows: data rows in the log (blank lines and repeated header lines not counted).
        missing_images: rows skipped because their image was not found.
        missing_examples: the first few (line number, logged path) of those rows.
        separator: the list separator of the log (';' or ',').
    """

    log_path: Path
    rows: int = 0
    missing_images: int = 0
    missing_examples: tuple[tuple[int, str], ...] = ()
    separator: str = ";"


class _ImageFinder:
    """Where a logged image path is in a recording folder: the path itself (relative to the
    folder), else the file name in ``IMG/``, else beside the log; then the same names without
    regard to case (a log written on Windows may name ``IMG\\Robocam_...JPG``)."""

    def __init__(self, folder: Path):
        self.folder = folder
        self._by_lower: dict[str, Path] | None = None

    def __call__(self, logged: str) -> Path | None:
        name = logged.strip().replace("\\", "/")
        base = name.rsplit("/", 1)[-1]
        if not base:
            return None
        candidates = [self.folder / "IMG" / base, self.folder / base]
        if not name.startswith("/") and ":" not in name:  # a relative path, e.g. IMG/x.jpg
            candidates.insert(0, self.folder / name)
        for c in candidates:
            if c.is_file():
                return c
        if self._by_lower is None:
            self._by_lower = {}
            for d in (self.folder, *(p for p in self.folder.iterdir()
                                     if p.is_dir() and p.name.lower() == "img")):
                for f in d.iterdir():
                    self._by_lower.setdefault(f.name.lower(), f)
        hit = self._by_lower.get(base.lower())
        return hit if hit is not None and hit.is_file() else None


def read_recording(folder: str | os.PathLike) -> Recording:
    """Read a recording: ``folder/robot_log.csv`` (or ``folder`` itself when it is the
    ``.csv`` file) and the images it names.

    Every training-mode log variant seen in the wild reads:

    * ';' or ',' list separators (from the header, else the first row); numbers in any
      culture (``0,2`` with ';', ``2.093137E-07``), via ``parse_float``;
    * header variants: a UTF-8 byte-order mark, any case and spacing of the column names,
      columns in another order or extra ones, an empty trailing column, the header repeated
      where another session was appended to the log, or no header line at all (then the
      columns are ``LOG_HEADER``'s, in its order);
    * image paths as the recording machine wrote them (``../test_dataset/IMG/x.jpg``,
      ``/home/.../IMG/x.jpg``, ``C:\\Users\\...\\IMG\\x.jpg``): resolved to
      ``folder/<path>`` when it is relative and exists, else by file name in ``folder/IMG/``,
      then beside the log, then the same without regard to case.

    A row whose image is not found is skipped; the count is logged (a warning) and kept in
    the answer's ``missing_images``. Raises FileNotFoundError for a missing log or when no
    row's image is found, and ValueError for a malformed row or a header without the
    columns needed.
    """
    folder = Path(folder)
    log_path = folder if folder.suffix.lower() == ".csv" and folder.is_file() else folder / "robot_log.csv"
    folder = log_path.parent
    if not log_path.is_file():
        raise FileNotFoundError(f"no robot_log.csv in {folder}")
    with open(log_path, newline="", encoding="utf-8-sig") as f:
        lines = f.read().splitlines()
    first = next((i for i, line in enumerate(lines) if line.strip()), None)
    out = Recording()
    out.log_path = log_path
    if first is None:
        return out
    head = lines[first]
    separator = ";" if ";" in head else ","
    out.separator = separator
    cells = [c.strip() for c in next(csv.reader([head], delimiter=separator))]
    keys = [_column_key(c) for c in cells]
    has_header = _HEADER_KEYS[0] in keys or sum(k in _HEADER_KEYS for k in keys) >= 3
    if has_header:
        missing = [c for c, k in zip(LOG_HEADER, _HEADER_KEYS) if k not in keys]
        if missing:
            raise ValueError(f"{log_path}: header lacks {', '.join(missing)}")
        index = [keys.index(k) for k in _HEADER_KEYS]
        body_start = first + 1
    else:  # no header: the simulator's column order
        index = list(range(len(LOG_HEADER)))
        keys = list(_HEADER_KEYS)
        body_start = first
    width = len(keys)
    while width > len(LOG_HEADER) and not keys[width - 1]:
        width -= 1  # an empty trailing header column ("...;Roll;")
    find = _ImageFinder(folder)
    frames: list[RecordedFrame] = []
    missing_rows: list[tuple[int, str]] = []
    for offset, row in enumerate(csv.reader(lines[body_start:], delimiter=separator)):
        lineno = body_start + offset + 1
        if not row or not "".join(row).strip():
            continue
        if has_header and _column_key(row[index[0]] if len(row) > index[0] else "") == _HEADER_KEYS[0]:
            continue  # the header again: another session appended to the log
        while len(row) > width and not row[-1].strip():
            row = row[:-1]  # empty trailing fields ("...;0.5;")
        if len(row) != width:
            raise ValueError(f"{log_path}:{lineno}: {len(row)} fields, expected {width}")
        try:
            nums = [parse_float(row[i]) for i in index[1:]]
        except (ValueError, IndexError) as exc:
            raise ValueError(f"{log_path}:{lineno}: {exc}") from None
        out.rows += 1
        logged = row[index[0]]
        image = find(logged)
        if image is None:
            missing_rows.append((lineno, logged.strip()))
            continue
        frames.append(RecordedFrame(image.resolve(), *nums))
    out.extend(frames)
    out.missing_images = len(missing_rows)
    out.missing_examples = tuple(missing_rows[:5])
    if missing_rows:
        lineno, name = missing_rows[0]
        if not frames:
            raise FileNotFoundError(f"{log_path}:{lineno}: image {name} not found, nor the image "
                                    f"of any other row ({out.rows} rows)")
        log.warning("%s: %d of %d rows skipped, their image was not found (first: line %d, %s)",
                    log_path, len(missing_rows), out.rows, lineno, name)
    return out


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
