"""Scores against the right world (issue #8, part 6), with Udacity's real frames.

The real test_dataset poses against the project's default map must be
reported as a misfit (by the start pose, and by the obstacle signal alone);
against Udacity's map they must not. Over real sockets: one warning, the
inset's banner, the recording's ground_truth.json, and ROVER_GROUND_TRUTH.
"""
from __future__ import annotations

import base64
import json
import os
import subprocess
import sys
import time
from itertools import islice
from pathlib import Path

import cv2
import numpy as np
import pytest

from safeguards import ground_truth_check as gtc
from conftest import REPO, UDACITY, free_port, requires_udacity
from formats.recording import read_recording
from supporting_functions import DEFAULT_GROUND_TRUTH, load_ground_truth
from test_rover_drive import ServerProcess, UnityLikeClient

UDACITY_MAP = UDACITY / "calibration_images" / "map_bw.png"
TEST_DATASET = UDACITY / "test_dataset"


def banner(inset_b64: str) -> bool:
    """Whether the map inset carries the red misfit banner at its bottom."""
    bgr = cv2.imdecode(np.frombuffer(base64.b64decode(inset_b64), np.uint8), cv2.IMREAD_COLOR)
    bottom = bgr[-30:, :, ::-1].reshape(-1, 3).astype(int)  # RGB
    red = (bottom[:, 0] > 120) & (bottom[:, 1] < 70) & (bottom[:, 2] < 70)
    return red.mean() > 0.6


@requires_udacity
def test_real_poses_misfit_the_default_map_and_fit_udacitys():
    poses = [(row.x, row.y) for row in read_recording(TEST_DATASET)]
    default, udacity = load_ground_truth(DEFAULT_GROUND_TRUTH), load_ground_truth(UDACITY_MAP)
    assert gtc.is_udacity_map(udacity) and not gtc.is_udacity_map(default)

    check = gtc.GroundTruthCheck(default)
    assert "where the Unity simulator always starts" in check.observe(poses[0])
    assert all(check.observe(p) is None for p in poses[1:])  # reported once

    # the obstacle signal alone: from the first pose away from the start on
    moved = next(i for i, (x, y) in enumerate(poses)
                 if np.hypot(x - gtc.UNITY_START[0], y - gtc.UNITY_START[1]) > 1.0)
    check = gtc.GroundTruthCheck(default)
    reasons = [r for r in map(check.observe, poses[moved:]) if r is not None]
    assert len(reasons) == 1 and "obstacles" in reasons[0], reasons

    check = gtc.GroundTruthCheck(udacity)
    assert [r for r in map(check.observe, poses) if r is not None] == []
    assert len(check.cells) > gtc.MIN_CELLS

    assert gtc.check_recording(TEST_DATASET, default) is not None
    assert gtc.check_recording(TEST_DATASET, udacity) is None


def test_poses_on_navigable_cells_fit():
    default = load_ground_truth(DEFAULT_GROUND_TRUTH)
    rows, cols = np.nonzero(default[:, :, 1])
    check = gtc.GroundTruthCheck(default)
    for r, c in zip(rows[::29], cols[::29]):
        assert check.observe((c + 0.5, r + 0.5)) is None
    assert len(check.cells) > 60


def udacity_frames(n: int):
    from tools.make_golden import udacity_telemetry

    return list(islice(udacity_telemetry(TEST_DATASET), n))


@requires_udacity
@pytest.mark.parametrize("truth", ["default", "udacity"])
def test_over_the_wire_with_real_frames(tmp_path, truth):
    path = DEFAULT_GROUND_TRUTH if truth == "default" else UDACITY_MAP
    record = tmp_path / "run"
    server = ServerProcess(str(record), ground_truth=path, cwd=tmp_path)
    try:
        client = UnityLikeClient(server.url)
        client.next_event()
        answers = []
        for data in udacity_frames(30):
            client.send_event("telemetry", data)
            answers.append(client.next_event())
        client.close()
    finally:
        assert server.stop() == 0
    log = server.log()
    note = json.loads((record / gtc.NOTE_NAME).read_text())
    assert note["ground_truth"] == str(path.resolve())
    assert note["udacity_map"] is (truth == "udacity")
    insets = [data["inset_image1"] for name, data in answers if name == "data"]
    if truth == "default":
        assert log.count("does not fit the world being driven") == 1, log
        assert "ROVER_GROUND_TRUTH" in log and "--ground-truth" in log
        assert all(banner(i) for i in insets)  # from the first frame: the start signal
        assert note["fits_world"] is False and "Unity simulator" in note["misfit"]
    else:
        assert "does not fit" not in log
        assert not any(banner(i) for i in insets)
        assert note["fits_world"] is None and note["misfit"] is None
    assert "Traceback" not in log


@requires_udacity
def test_environment_variable_sets_the_ground_truth(tmp_path):
    port = free_port()
    log_path = tmp_path / "server.log"
    with open(log_path, "w") as log_file:
        proc = subprocess.Popen([sys.executable, str(REPO / "rover_drive.py"), "--port", str(port)],
                                cwd=tmp_path, stdout=log_file, stderr=subprocess.STDOUT,
                                env={**os.environ, gtc.ENV_VAR: str(UDACITY_MAP)})
        try:
            deadline = time.monotonic() + 30
            while "scoring against" not in log_path.read_text():
                assert proc.poll() is None and time.monotonic() < deadline, log_path.read_text()
                time.sleep(0.1)
        finally:
            proc.terminate()
            proc.wait(20)
    assert f"scoring against {UDACITY_MAP} (Udacity's map)" in log_path.read_text()
    import rover_drive

    os.environ[gtc.ENV_VAR] = str(UDACITY_MAP)
    try:
        assert rover_drive.build_parser().parse_args([]).ground_truth == UDACITY_MAP
        assert rover_drive.build_parser().parse_args(
            ["--ground-truth", "x.png"]).ground_truth == Path("x.png")
    finally:
        del os.environ[gtc.ENV_VAR]
    assert rover_drive.build_parser().parse_args([]).ground_truth == DEFAULT_GROUND_TRUTH
