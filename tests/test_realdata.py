"""Tests of roversim.realdata: the robot_log reader, rendering at logged poses and mask IoU."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from roversim.camera import Renderer
from roversim.realdata import LoggedFrame, load_real_frame, mask_iou, read_robot_log, render_logged
from roversim.world import World

UDACITY = Path(__file__).resolve().parents[2] / "shared" / "udacity"
HEADER = "Path;SteerAngle;Throttle;Brake;Speed;X_Position;Y_Position;Pitch;Yaw;Roll\n"


def test_mask_iou_on_synthetic_masks() -> None:
    a = np.zeros((10, 10), np.uint8)
    b = np.zeros((10, 10), np.uint8)
    a[:, :6] = 1  # 60 cells
    b[:, 4:] = 1  # 60 cells, 20 shared
    assert mask_iou(a, b) == pytest.approx(20 / 100)
    assert mask_iou(a, a) == 1.0
    assert mask_iou(a, 1 - a) == 0.0
    # only cells inside ``within`` count: the left half holds 50 of a's, 10 of b's, 10 shared
    left = np.zeros((10, 10), bool)
    left[:, :5] = True
    assert mask_iou(a, b, left) == pytest.approx(10 / 50)
    # both empty (inside within): undefined
    assert math.isnan(mask_iou(np.zeros((4, 4)), np.zeros((4, 4))))
    assert math.isnan(mask_iou(a, b, np.zeros((10, 10))))
    # any nonzero value counts as set
    assert mask_iou(a * 255, b.astype(bool)) == pytest.approx(0.2)


def test_read_robot_log_signs_and_paths(tmp_path: Path) -> None:
    (tmp_path / "IMG").mkdir()
    log = tmp_path / "robot_log.csv"
    log.write_text(HEADER
                   + "../test_dataset/IMG/a.jpg;0;0;1;0;99.66999;85.58897;0.0002364085;56.82555;2.093137E-07\n"
                   + "../test_dataset/IMG/b.jpg;0;0.2;0;1.2;100.5;86.0;359.25;60.0;358.5\n"
                   + "C:\\rec\\IMG\\c.jpg;0;0;0;0;101;87;1.5;61;1.25\n")
    frames = read_robot_log(log)
    assert [f.index for f in frames] == [0, 1, 2]
    assert frames[0].image == tmp_path / "IMG" / "a.jpg"
    assert frames[2].image == tmp_path / "IMG" / "c.jpg"  # Windows paths too
    assert (frames[0].x, frames[0].y, frames[0].yaw_deg) == pytest.approx((99.66999, 85.58897, 56.82555))
    # Unity's 0..360 Euler angles become signed
    assert frames[1].pitch_deg == pytest.approx(-0.75) and frames[1].roll_deg == pytest.approx(-1.5)
    assert frames[2].pitch_deg == pytest.approx(1.5) and frames[2].roll_deg == pytest.approx(1.25)


def test_render_logged_uses_the_simulators_conventions() -> None:
    world = World.flat()
    r = Renderer(world)
    frame = LoggedFrame(0, Path("unused.jpg"), 100.0, 100.0, 30.0, pitch_deg=0.6, roll_deg=1.5)
    raw = render_logged(r, frame, jpeg=False)
    # the log's roll > 0 is right side up; the renderer's roll > 0 is right side down
    assert np.array_equal(raw, r.render(100.0, 100.0, 30.0, 0.6, -1.5))
    assert not np.array_equal(raw, r.render(100.0, 100.0, 30.0, 0.6, 1.5))
    # default: the simulator's JPEG round trip, decoded to RGB
    jpg = cv2.imdecode(np.frombuffer(r.render_jpeg(100.0, 100.0, 30.0, 0.6, -1.5), np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(render_logged(r, frame), jpg[..., ::-1])


def test_real_frames_load_as_rgb() -> None:
    log = UDACITY / "test_dataset" / "robot_log.csv"
    if not log.exists():
        pytest.skip(f"real Udacity data not available at {UDACITY}")
    frames = read_robot_log(log)
    assert len(frames) == 283
    img = load_real_frame(frames[0])
    assert img.shape == (160, 320, 3) and img.dtype == np.uint8
    # the sand is warm: red above blue (an RGB, not BGR, image)
    bottom = img[120:].reshape(-1, 3).astype(float).mean(axis=0)
    assert bottom[0] > bottom[2]
