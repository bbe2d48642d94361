"""End to end: the autopilot drives the headless simulator over real sockets.

* ``rover_drive.py --sim``: the one-command mission (server in-process, the
  simulator as its own process), its report, snapshot, video and recording.
* ``python -m roversim`` on its own against ``rover_drive.py`` in another
  process.
* The committed fixture ``tests/fixtures/sim_run`` (made by
  ``tools/make_fixture.py`` from a real ``--record`` run) replays to the
  figures the live run had.
* The Udacity pass bar on the default world (slow-ish: about a minute).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from conftest import REPO
from test_rover_drive import ServerProcess

import replay
from supporting_functions import load_ground_truth

FIXTURE = REPO / "tests" / "fixtures" / "sim_run"

# The pass bar run: default world, this seed, at most this much simulated time.
PASS_SEED = 1
PASS_SECONDS = 360


def run_mission(tmp_path: Path, *args: str, timeout: float = 600) -> tuple[dict, str]:
    report_path = tmp_path / "report.json"
    done = subprocess.run(
        [sys.executable, str(REPO / "rover_drive.py"), "--sim", "--no-progress",
         "--snapshots", str(tmp_path / "snap"), "--report", str(report_path), *args],
        cwd=tmp_path, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(report_path.read_text())
    assert json.loads(done.stdout) == report  # the JSON on stdout is the report
    return report, done.stderr


def test_short_mission_report_recording_and_video(tmp_path):
    record, video = tmp_path / "rec", tmp_path / "mission.mp4"
    report, stderr = run_mission(tmp_path, "--duration", "2", "--seed", "1",
                                 "--record", str(record), "--video", str(video))
    for key in ("mapped_percent", "fidelity_percent", "rocks_located", "rocks_collected",
                "sim_time", "distance_driven", "time_stuck", "distance_from_start"):
        assert key in report, key
    assert report["completed"] and report["sim_time"] == pytest.approx(2.0)
    assert report["frames"] == 60
    # 2 telemetries on open, then 3 chains (2 + the server's connect-time data)
    assert report["telemetries_sent"] == 2 + 3 * 60
    assert report["bad_frames"] == 0 and not report["frozen_forever"]
    assert report["distance_driven"] > 0.3  # it moved
    assert 0 < report["mapped_percent"] <= 100 and report["fidelity_percent"] > 50
    assert "mission report" in stderr and "fidelity" in stderr
    snap = cv2.imread(report["snapshot"])
    assert snap.shape == (200, 200, 3)
    capture = cv2.VideoCapture(str(video))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == 61  # frame 0 + 60 steps
    assert capture.read()[1].shape == (360, 640, 3)
    # The recording replays to the figures the live server had.
    figures, _ = replay.replay(record, load_ground_truth(record / "map_bw.png"),
                               replay.load_samples(record / "samples.json"), progress=False)
    assert figures["frames"] == 61
    assert figures["mapped_percent"] == report["mapped_percent"]
    assert figures["fidelity_percent"] == report["fidelity_percent"]


def test_committed_fixture_replays_to_its_recorded_figures():
    if not (FIXTURE / "robot_log.csv").is_file():
        pytest.fail("tests/fixtures/sim_run is missing: run tools/make_fixture.py")
    expected = json.loads((FIXTURE / "expected.json").read_text())
    done = subprocess.run([sys.executable, str(REPO / "replay.py"), str(FIXTURE), "--no-progress"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    assert figures["frames"] == expected["frames"] + 1
    assert figures["mapped_percent"] == expected["mapped_percent"]
    assert figures["fidelity_percent"] == expected["fidelity_percent"]
    assert figures["ground_truth"].endswith("map_bw.png")


def test_simulator_alone_against_a_server_in_another_process(tmp_path):
    server = ServerProcess(ground_truth=REPO / "calibration_images" / "map_bw.png", cwd=tmp_path)
    try:
        done = subprocess.run([sys.executable, "-m", "roversim", "--port", str(server.port),
                               "--duration", "1", "--seed", "2", "--report",
                               str(tmp_path / "sim.json")],
                              cwd=REPO, capture_output=True, text=True, timeout=120)
    finally:
        server.stop()
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "sim.json").read_text())
    assert report["completed"] and report["frames"] == 30
    assert report["telemetries_sent"] == 2 + 3 * 30
    assert report["replies"] == report["telemetries_sent"] + 1 - 3  # last frame's 3 unanswered
    assert report["handler_errors"] == 0


def test_simulator_reports_connection_failure(tmp_path):
    from conftest import free_port

    done = subprocess.run([sys.executable, "-m", "roversim", "--port", str(free_port()),
                           "--duration", "1", "--connect-timeout", "1"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "could not connect" in done.stderr


def test_mission_reaches_the_udacity_pass_bar(tmp_path):
    """At least 40 % mapped at 60 % fidelity and one rock located, on the
    default world with a fixed seed, within PASS_SECONDS simulated seconds. In process: the wire
    mission's figures (``test_in_process_mission_gives_the_wire_missions_figures``), 3x faster."""
    report, _ = run_mission(tmp_path, "--duration", str(PASS_SECONDS), "--seed", str(PASS_SEED),
                            "--in-process")
    assert report["in_process"]
    assert report["mapped_percent"] >= 40, report
    assert report["fidelity_percent"] >= 60, report
    assert report["rocks_located"] >= 1, report
    assert report["passes_udacity_bar"]


PARITY_KEYS = ("mapped_percent", "fidelity_percent", "rocks_located", "rocks_collected", "frames",
               "telemetries_sent", "distance_driven", "distance_from_start", "bad_frames",
               "pickups_sent", "final_mode", "sim_time")


def test_in_process_mission_gives_the_wire_missions_figures(tmp_path):
    """--in-process: the same telemetries, chains and answers as over real sockets."""
    args = ("--duration", "8", "--seed", "3")
    (tmp_path / "wire").mkdir()
    (tmp_path / "local").mkdir()
    wire, _ = run_mission(tmp_path / "wire", *args)
    local, _ = run_mission(tmp_path / "local", *args, "--in-process")
    assert local["in_process"] and not wire["in_process"]
    assert {k: local[k] for k in PARITY_KEYS} == {k: wire[k] for k in PARITY_KEYS}
    assert local["time_stuck"] == pytest.approx(wire["time_stuck"])
    assert wire["telemetries_sent"] == 2 + 3 * 240


def test_explorer_mission_ends_when_the_explorer_completes(tmp_path):
    """With a 20 s time budget the explorer heads home, stops there and reports completion;
    the wire mission ends at that moment, not at --duration."""
    report, stderr = run_mission(tmp_path, "--autopilot", "explorer", "--time-budget", "20",
                                 "--duration", "120", "--seed", "2")
    assert report["mission_completed"] and report["completed"] and report["returned_home"]
    assert report["go_home_reason"] == "time budget" and report["went_home_at"] >= 20
    assert 20 <= report["completed_at"] < 120
    # the fallbacks for no frontier reachable, reported (none taken on this open ground)
    assert (report["loose_plans"], report["trail_plans"], report["home_on_trail"],
            report["shadow_plans"]) == (0, 0, False, 0)


def test_explorer_with_a_deadline_is_home_by_it(tmp_path):
    """``--home-by 20``: the explorer leaves when its estimate of the trip home says so and is
    home by 20 s (the same mission as above)."""
    report, stderr = run_mission(tmp_path, "--autopilot", "explorer", "--home-by", "20",
                                 "--duration", "120", "--seed", "2")
    assert report["mission_completed"] and report["completed"] and report["returned_home"]
    assert report["go_home_reason"].startswith("home due by 20 s")
    assert report["went_home_at"] + report["home_eta_at_leaving"] == pytest.approx(20, abs=0.5)
    assert report["went_home_at"] < report["completed_at"] <= 20
    assert report["sim_time"] == pytest.approx(report["completed_at"], abs=0.5)
    assert report["distance_from_start"] <= 3.0
    assert "mission completed at" in stderr and report["warnings"] == []


def test_no_ground_truth_warning_in_sim_where_the_truth_is_the_world(tmp_path):
    """A world of our own that starts where Unity always starts (99.67, 85.589): a server facing
    Unity would warn that its map is not Udacity's; in --sim the ground truth is the world
    driven, so there is nothing to warn about."""
    from conftest import square_map_png

    world = square_map_png(tmp_path)
    report, stderr = run_mission(tmp_path, "--world", str(world), "--start", "99.67", "85.589",
                                 "--duration", "2")
    assert report["completed"] and report["warnings"] == []
    assert "ground truth" not in stderr.lower() and "Udacity's map" not in stderr
