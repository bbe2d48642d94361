"""replay.py on Udacity's real recording, and its outputs and errors."""
from __future__ import annotations

import json
import subprocess
import sys

import cv2
import pytest

from conftest import REPO, UDACITY, requires_udacity

import replay
from supporting_functions import load_ground_truth


@requires_udacity
def test_real_test_dataset_maps_enough_at_high_fidelity():
    truth = load_ground_truth(UDACITY / "calibration_images" / "map_bw.png")
    samples = replay.load_samples(UDACITY / "spawn_points.json")
    report, rover = replay.replay(UDACITY / "test_dataset", truth, samples, progress=False)
    assert report["frames"] == 283
    # The report's pipeline (Listing 10 lets obstacles erase navigable cells):
    # about 19 % mapped at 88 % fidelity on this recording.
    assert report["mapped_percent"] >= 15
    assert report["fidelity_percent"] >= 80
    # The rock seen in frames 127-133 lies at a spawn point.
    assert report["rocks_located"] >= 1 and report["rock_detections"] >= 1
    assert rover.mode == "rocking"


@requires_udacity
def test_cli_writes_json_video_and_snapshot(tmp_path):
    video, snapshot = tmp_path / "test_mapping.mp4", tmp_path / "map.png"
    done = subprocess.run(
        [sys.executable, str(REPO / "replay.py"), str(UDACITY / "test_dataset"),
         "--ground-truth", str(UDACITY / "calibration_images" / "map_bw.png"),
         "--video", str(video), "--snapshot", str(snapshot), "--no-progress"],
        capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["frames"] == 283 and report["rocks_located"] is None  # no sample positions
    capture = cv2.VideoCapture(str(video))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == 283
    ok, frame = capture.read()
    assert ok and frame.shape == (360, 640, 3)
    assert cv2.imread(str(snapshot)).shape == (200, 200, 3)


def test_cli_reports_a_missing_dataset(tmp_path):
    done = subprocess.run([sys.executable, str(REPO / "replay.py"), str(tmp_path / "nope")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "no robot_log.csv" in done.stderr


def test_cli_reports_a_missing_image(tmp_path):
    (tmp_path / "robot_log.csv").write_text(
        "Path;SteerAngle;Throttle;Brake;Speed;X_Position;Y_Position;Pitch;Yaw;Roll\n"
        "IMG/gone.jpg;0;0;0;0;100;100;0;0;0\n")
    done = subprocess.run([sys.executable, str(REPO / "replay.py"), str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "gone.jpg" in done.stderr


@pytest.mark.parametrize("bad", ["[[1, 2], [3]]", "{}", "not json"])
def test_bad_samples_file_is_an_error(tmp_path, bad):
    path = tmp_path / "samples.json"
    path.write_text(bad)
    with pytest.raises(ValueError):
        replay.load_samples(path)


def test_a_plug_in_autopilot_replays_each_frame_as_unitys_telemetry():
    """A plug-in gets every recorded frame through ``step`` at its logged pose: the report's
    autopilot run that way builds exactly the map of the built-in replay."""
    dataset = REPO / "tests" / "fixtures" / "sim_run"
    truth = load_ground_truth(dataset / "map_bw.png")
    samples = replay.load_samples(dataset / "samples.json")
    built_in, rover = replay.replay(dataset, truth, samples, progress=False)
    plugged, pilot_rover = replay.replay(dataset, truth, samples, progress=False,
                                         autopilot="autopilots.report:ReportAutopilot")
    assert plugged == built_in and built_in["mapped_percent"] > 0
    assert (pilot_rover.worldmap == rover.worldmap).all()
    assert pilot_rover.samples_to_find == len(samples[0])  # the samples reached the telemetry


def test_cli_refuses_an_unknown_autopilot(tmp_path):
    done = subprocess.run([sys.executable, str(REPO / "replay.py"),
                           str(REPO / "tests" / "fixtures" / "sim_run"), "--no-progress",
                           "--autopilot", "no_such_module_xyz:Pilot"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "no_such_module_xyz" in done.stderr
