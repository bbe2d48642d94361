"""Does the ground truth fit the world being driven?

Mapped and fidelity percentages are scored against a ground-truth
``map_bw.png``. The default is the ground truth of the project's own
generated world, so a run in the Unity simulator (Udacity's world) scored
against it gives silently wrong figures (seen: 3.2 % mapped at 39.1 %
fidelity). Two signals need nothing but the rover's own telemetry:

* **The start.** The Unity simulator always starts the rover at
  (99.67, 85.589) (``../shared/docs/unity-simulator.md`` section 6). A first
  pose there with a ground truth that is not Udacity's map (recognised by a
  fingerprint, as ``roversim.world`` does) means Unity against the wrong map.
* **The rover stands on obstacles.** Of the distinct 1 m cells the rover has
  stood on, a rover on the right map stands on navigable ones (Udacity's
  test_dataset: 10 of 55 cells are obstacle on Udacity's map, near walls);
  when at least ``MIN_CELLS`` have been visited and half or more are
  obstacle (or off the map), the map is another world's (the same
  test_dataset against the default map: 51 of 55).

``GroundTruthCheck`` watches one rover's poses and reports a misfit once.
The user can set the ground truth once for all runs with the environment
variable ``ROVER_GROUND_TRUTH`` (beside ``--ground-truth``).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import cv2
import numpy as np

#: The environment variable naming the ground truth when --ground-truth is not given.
ENV_VAR = "ROVER_GROUND_TRUTH"
#: Where the Unity simulator starts every run, and how close counts as there (m).
UNITY_START = (99.67, 85.589)
START_TOLERANCE = 0.5
#: Distinct cells visited before the obstacle signal is trusted, and its threshold.
MIN_CELLS = 20
OBSTACLE_SHARE = 0.5
#: The recording's note of its ground truth, beside robot_log.csv.
NOTE_NAME = "ground_truth.json"

# SHA-1 of np.packbits(navigable) of Udacity's map_bw.png, as roversim.world keeps it
# (a fingerprint, not the data).
UDACITY_MAP_SHA1 = "b9b7dcb6b15d1629fa50e939e88dc5f7a717b765"

FIX = (f"score against the map of the world you drive: --ground-truth path/to/map_bw.png "
       f"(with the Unity simulator, Udacity's calibration_images/map_bw.png), or set it once "
       f"for all runs: export {ENV_VAR}=path/to/map_bw.png")


def fingerprint(ground_truth: np.ndarray) -> str:
    """SHA-1 of the packed navigable mask of a (200, 200, 3) ground truth."""
    return hashlib.sha1(np.packbits(ground_truth[:, :, 1] > 0).tobytes()).hexdigest()


def is_udacity_map(ground_truth: np.ndarray) -> bool:
    return fingerprint(ground_truth) == UDACITY_MAP_SHA1


def default_ground_truth_path(default: Path) -> Path:
    """``$ROVER_GROUND_TRUTH`` if set (and not empty), else ``default``."""
    value = os.environ.get(ENV_VAR, "").strip()
    return Path(value).expanduser() if value else default


class GroundTruthCheck:
    """Watches one rover's poses; ``observe`` returns the reason of a misfit, once."""

    def __init__(self, ground_truth: np.ndarray) -> None:
        self.navigable = ground_truth[:, :, 1] > 0
        self.udacity = is_udacity_map(ground_truth)
        self.poses = 0
        self.cells: set[tuple[int, int]] = set()
        self.obstacle_cells = 0
        self.misfit: str | None = None  # why the ground truth does not fit, once found

    def observe(self, pos: tuple[float, float]) -> str | None:
        """Take one accepted pose; the misfit's reason the first time one is found, else None."""
        if self.misfit is not None:
            return None
        self.poses += 1
        x, y = pos
        if self.poses == 1 and not self.udacity and \
                math.hypot(x - UNITY_START[0], y - UNITY_START[1]) <= START_TOLERANCE:
            self.misfit = (f"the rover starts at ({x:.2f}, {y:.2f}), where the Unity simulator "
                           "always starts, but the ground truth is not Udacity's map")
            return self.misfit
        cell = (math.floor(x), math.floor(y))
        if cell in self.cells:
            return None
        self.cells.add(cell)
        rows, cols = self.navigable.shape
        if not (0 <= cell[0] < cols and 0 <= cell[1] < rows and self.navigable[cell[1], cell[0]]):
            self.obstacle_cells += 1
        n = len(self.cells)
        if n >= MIN_CELLS and self.obstacle_cells >= OBSTACLE_SHARE * n:
            self.misfit = (f"{self.obstacle_cells} of the {n} cells the rover has stood on are "
                           "obstacles (or off the map) in the ground truth")
            return self.misfit
        return None


def misfit_message(source: object, reason: str) -> str:
    return (f"the ground truth {source} does not fit the world being driven: {reason}; the "
            f"mapped and fidelity figures are scored against the wrong map. Fix: {FIX}")


def annotate_inset(inset_b64: str) -> str:
    """The map inset (base64 JPEG) with a red warning banner at its bottom."""
    import base64

    from supporting_functions import encode_jpeg_b64

    bgr = cv2.imdecode(np.frombuffer(base64.b64decode(inset_b64), np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        return inset_b64
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    h = rgb.shape[0]
    rgb[h - 34:, :] = (170, 0, 0)
    for i, text in enumerate(("WRONG GROUND TRUTH?", "scores are wrong: see log")):
        cv2.putText(rgb, text, (3, h - 21 + 14 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.38,
                    (255, 255, 255), 1)
    return encode_jpeg_b64(rgb)


def write_note(folder: Path, source: Path | None, ground_truth: np.ndarray,
               misfit: str | None = None) -> Path:
    """Write ``folder/ground_truth.json``: which ground truth a recording was scored against."""
    note = {"ground_truth": str(Path(source).resolve()) if source is not None else None,
            "navigable_sha1": fingerprint(ground_truth),
            "udacity_map": is_udacity_map(ground_truth),
            "fits_world": None if misfit is None else False,
            "misfit": misfit}
    path = folder / NOTE_NAME
    tmp = folder / f".{NOTE_NAME}.tmp"
    tmp.write_text(json.dumps(note, indent=2) + "\n")
    os.replace(tmp, path)
    return path


def read_note(folder: Path) -> dict | None:
    """The recording's ``ground_truth.json``, or None if it has none (or an unreadable one)."""
    try:
        return json.loads((folder / NOTE_NAME).read_text())
    except (OSError, ValueError):
        return None


def check_recording(folder: Path, ground_truth: np.ndarray) -> str | None:
    """Why ``ground_truth`` does not fit the recording's poses, or None if it seems to."""
    from formats.recording import read_recording

    check = GroundTruthCheck(ground_truth)
    for row in read_recording(folder):
        if check.observe((row.x, row.y)) is not None:
            break
    return check.misfit
