"""The report's autopilot (Shane Reynolds' "Search and Sample Return"): the default plug-in.

Each telemetry goes through ``perception_step`` (perspective warp, colour thresholds, the
blind-spot cone, rover -> world mapping, polar coordinates; ``perception.py``) and
``decision_step`` (the forward / rocking / stop / stuck state machine; ``decision.py``), on the
starter's ``RoverState``. Its answers are guarded byte for byte by ``tests/test_golden.py``.
"""
from __future__ import annotations

import base64
import time

import cv2
import numpy as np

from decision import decision_step
from perception import perception_step

from .base import Frame, RoverAutopilot
from supporting_functions import Telemetry


class ReportAutopilot(RoverAutopilot):
    """``--autopilot report``: the report's perception and decision, constant for constant."""

    # A repeat of the frame at the same pose (the simulator's other chains): perception applies
    # the same world cells again, which leaves the navigable and rock channels as they were
    # (only obstacle evidence grows), so the scores are the last ones.
    repeat_keeps_scores = True
    # Neither perception_step nor decision_step reads rover.samples_located.
    reads_samples_located = False

    def drive(self, telemetry: Telemetry, frame: Frame) -> None:
        """``perception_step`` (with the frame's cached segmentation), then ``decision_step``."""
        perception_step(self.rover, segmentation=frame.segmentation)
        decision_step(self.rover)


def warm_up(ground_truth: np.ndarray, autopilot: type | None = None) -> float:
    """Run an autopilot (default: the report's) on a synthetic frame a few times, so that the
    compiled kernels it uses (compiled/kernels.py, and e.g. the explorer's explorer/kernels.py)
    are compiled or loaded from numba's disk cache now rather than in the first telemetry;
    returns the seconds it took. Only module-level caches that check their inputs are touched."""
    t0 = time.perf_counter()
    frame = np.zeros((160, 320, 3), np.uint8)
    frame[80:, :] = (180, 170, 160)  # some navigable ground
    frame[100:110, 150:160] = (200, 170, 20)  # and a gold rock
    ok, jpeg = cv2.imencode(".jpg", frame)
    data = {"steering_angle": "0", "throttle": "0", "brake": "0", "speed": "0",
            "position": "100;100", "pitch": "0", "yaw": "0", "roll": "0", "near_sample": "0",
            "picking_up": "0", "sample_count": "1", "samples_x": "101", "samples_y": "100",
            "image": base64.b64encode(jpeg.tobytes()).decode("ascii")}
    pilot = (autopilot or ReportAutopilot).create(ground_truth, name="warm-up")
    pilot.step(data, now=0.0)
    pilot.step(data, now=0.0)  # the repeated-telemetry path too
    for k in range(1, 4):  # new frames: mapping, planning and path following
        pilot.step({**data, "position": f"{100 + 0.1 * k};100", "speed": "0.5"}, now=0.0)
    return time.perf_counter() - t0
