"""``python -m roversim --grade``: the inset reader, the grading of real servers (this project's
``rover_drive.py`` and a starter-style fixture solution), failures, clean-up and the legacy shim."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import REPO, free_port
from formats import scoring
from formats.inset import InsetUnreadable, marker_cells, read_map_inset
from roversim.card import card_lines
from roversim.grade import parse_seeds
from roversim.simulator import build_world, ground_truth_of
from supporting_functions import RoverState, create_output_images, map_statistics

FIXTURE = REPO / "tests" / "fixtures" / "starter_solution"
GROUND_TRUTH = REPO / "calibration_images" / "map_bw.png"


# --------------------------------------------------------------------------- #
# The inset reader, on insets create_output_images draws
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def world():
    return build_world()


def _rover(world, seed: int) -> RoverState:
    """A rover whose map claims navigable the ground truth round a few places (binary, as the
    report's perception draws it), plus a rim of wrong cells, obstacles beside them and rocks at
    three samples."""
    rng = np.random.default_rng(seed)
    rover = RoverState(ground_truth=ground_truth_of(world))
    truth = world.nav
    ys, xs = np.nonzero(truth)
    yy, xx = np.mgrid[:200, :200]
    claimed = np.zeros((200, 200), bool)
    for i in rng.choice(len(xs), 4, replace=False):
        claimed |= (yy - ys[i]) ** 2 + (xx - xs[i]) ** 2 < rng.uniform(300, 900)
    right = claimed & truth
    # wrong: a cell's rim into the walls beside what is claimed (as a perception's error)
    wrong = (cv2.dilate(right.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0) & ~truth
    nav = right | wrong
    near = cv2.dilate(nav.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    obstacle = near & ~nav
    rover.worldmap[nav, 2] = 255
    # obstacle evidence grows smoothly away from the ground seen (+2 per sighting)
    evidence = cv2.GaussianBlur(rng.uniform(2, 40, (200, 200)).astype(np.float32), (0, 0), 4)
    rover.worldmap[obstacle, 0] = evidence[obstacle]
    spawn = world.spawn_points[rng.choice(len(world.spawn_points), 6, replace=False)]
    rover.samples_pos = (spawn[:, 0], spawn[:, 1])
    for x, y in spawn[:3]:
        rover.worldmap[int(y) + 1, int(x), 1] = 255
    rover.samples_collected = 1
    rover.total_time = 123.4
    return rover


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reader_recovers_the_cells_and_rocks_the_report_draws(world, seed):
    rover = _rover(world, seed)
    stats = map_statistics(rover.worldmap, rover.ground_truth, rover.samples_pos)
    inset, _ = create_output_images(rover)
    samples = list(zip(*rover.samples_pos))
    reading = read_map_inset(inset, world.nav, samples)
    actual = rover.worldmap[:, :, 2] > 0
    assert reading.located == stats.located_mask
    assert sum(reading.located) == 3
    mapped, fidelity = scoring.score_cells(reading.navigable, world.nav)
    assert abs(mapped - stats.mapped) <= 1.0 and abs(fidelity - stats.fidelity) <= 1.5
    # the JPEG blurs colour at red/blue borders: cells there may flip (blobs of 17-30 m: up to
    # 13 % of them), but right and wrong ones alike, so the scores hold
    assert np.count_nonzero(reading.navigable != actual) <= 0.15 * np.count_nonzero(actual)
    assert reading.truth_agreement > 0.99


def test_reader_is_exact_on_a_lossless_inset(world):
    """Without the JPEG the reading is the map itself, the text's and markers' cells aside."""
    from supporting_functions import map_view
    import base64

    rover = _rover(world, 3)
    view = map_view(rover)
    ok, png = cv2.imencode(".png", cv2.cvtColor(view, cv2.COLOR_RGB2BGR))
    reading = read_map_inset(base64.b64encode(png.tobytes()).decode(), world.nav,
                             list(zip(*rover.samples_pos)))
    actual = rover.worldmap[:, :, 2] > 0
    readable = ~reading.hidden
    assert np.array_equal(reading.navigable[readable], actual[readable])
    assert reading.hidden.any() and reading.hidden.mean() < 0.05
    for (x, y), found in zip(zip(*rover.samples_pos), reading.located):
        if found:  # the marker's cells are hidden (their colour is white)
            assert reading.hidden[marker_cells(x, y, (200, 200))].all()


def _jpeg_b64(rgb: np.ndarray) -> str:
    import base64

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return base64.b64encode(buf.tobytes()).decode()


def test_reader_refuses_layouts_it_cannot_read(world):
    rover = _rover(world, 0)
    samples = list(zip(*rover.samples_pos))
    view = __import__("supporting_functions").map_view(rover)
    own = np.zeros((200, 200, 3), np.uint8)
    own[(rover.worldmap[:, :, 2] > 0)[::-1]] = 255  # a layout of its own: white map, no truth
    other = build_world(generate=11)
    cases = {
        "": "no map inset sent",
        "not base64 at all!": "not",
        _jpeg_b64(own): "no half-green ground truth is drawn",
        _jpeg_b64(np.ascontiguousarray(view[::-1])): "without the starter's vertical flip",
        _jpeg_b64(cv2.resize(view, (400, 400))): "the map inset is 400x400 px",
    }
    for inset, message in cases.items():
        with pytest.raises(InsetUnreadable, match=message):
            read_map_inset(inset, world.nav, samples)
    with pytest.raises(InsetUnreadable, match="another map is drawn"):
        read_map_inset(_jpeg_b64(view), other.nav, samples)


def test_parse_seeds():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0,2,5") == [0, 2, 5]
    assert parse_seeds("3") == [3]
    assert parse_seeds("0-2,1,7") == [0, 1, 2, 7]
    for bad in ("", "a", "4-2"):
        with pytest.raises(ValueError):
            parse_seeds(bad)


# --------------------------------------------------------------------------- #
# Grading real servers
# --------------------------------------------------------------------------- #
def grade(out: Path, *extra: str, timeout: float = 400) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "roversim", "--grade", str(out), "--no-progress",
                           *extra], cwd=REPO, capture_output=True, text=True, timeout=timeout)


def fixture_server(*flags: str) -> list[str]:
    command = (f"{sys.executable} drive_rover.py --port {{port}} --ground-truth {GROUND_TRUTH} "
               + " ".join(flags))
    return ["--server", command, "--cwd", str(FIXTURE), "--port", str(free_port())]


def card_description(path: Path) -> str:
    from PIL import Image

    with Image.open(path) as image:
        return image.info["Description"]


def test_grading_the_report_server_agrees_with_its_own_figures(tmp_path):
    """rover_drive.py (the report's autopilot) as an external server, lock-step, 120 s: the
    grade, read off its inset, agrees with the server's own scoring of its map."""
    snap = tmp_path / "snap"
    out = tmp_path / "grade"
    run = grade(out, "--server", f"{sys.executable} rover_drive.py --port {{port}} --snapshots {snap}",
                "--port", str(free_port()), "--pace", "lockstep", "--duration", "120")
    assert run.returncode == 0, run.stderr
    g = json.loads((out / "grade.json").read_text())
    own = json.loads((snap / "stats.json").read_text())
    assert g["map"]["readable"] and g["pace"] == "lockstep" and g["completed"]
    assert abs(g["map"]["mapped_percent"] - own["mapped_percent"]) <= 1.5, (g["map"], own)
    assert abs(g["map"]["fidelity_percent"] - own["fidelity_percent"]) <= 1.5, (g["map"], own)
    assert g["map"]["rocks_located"] == own["rocks_located"]
    assert g["rocks"]["collected"] == own["rocks_collected"]
    assert g["frames"] == 3600 and g["frames_answered"] == 3600
    assert g["curves"]["t"][0] < 1 and g["curves"]["t"][-1] == 120 and len(g["curves"]["t"]) == 121
    assert g["verdict"]["passed"] == (scoring.passes(g["map"]["mapped_percent"],
                                                     g["map"]["fidelity_percent"],
                                                     g["map"]["rocks_located"]))
    lines = run.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("seed 0: ") and "lockstep" in lines[0]
    # the card shows the grade's figures
    head, text = card_lines(g)
    assert card_description(out / "card.png") == "\n".join(text)
    assert f"mapped {g['map']['mapped_percent']:.1f} %" in text[0]
    assert f"frames answered {g['frames_answered']} of {g['frames']}" in text[3]
    assert g["server"]["exit_code"] is not None and not g["server"]["died"]


def test_grading_at_real_time(tmp_path):
    snap = tmp_path / "snap"
    run = grade(tmp_path / "g", "--server",
                f"{sys.executable} rover_drive.py --port {{port}} --snapshots {snap}",
                "--port", str(free_port()), "--speed", "4", "--duration", "40")
    assert run.returncode == 0, run.stderr
    g = json.loads((tmp_path / "g" / "grade.json").read_text())
    own = json.loads((snap / "stats.json").read_text())
    assert g["pace"] == "realtime" and g["speed"] == 4
    assert 0 < g["frames_answered"] <= g["frames"] == 1200
    assert g["map"]["readable"] and g["map"]["mapped_percent"] > 0
    assert abs(g["map"]["mapped_percent"] - own["mapped_percent"]) <= 1.5, (g["map"], own)
    assert "realtime x4" in run.stdout


def test_a_starter_style_solution_over_two_seeds(tmp_path):
    run = grade(tmp_path, *fixture_server(), "--pace", "lockstep", "--duration", "6",
                "--seeds", "0-1")
    assert run.returncode == 0, run.stderr
    grades = [json.loads((tmp_path / f"seed{s}" / "grade.json").read_text()) for s in (0, 1)]
    assert [g["seed"] for g in grades] == [0, 1]
    assert grades[0]["samples"] != grades[1]["samples"]
    assert grades[0]["server"]["pid"] != grades[1]["server"]["pid"]  # a fresh server per seed
    for g in grades:
        assert g["map"]["readable"], g["map"]
        assert g["map"]["mapped_percent"] > 0 and g["map"]["truth_agreement"] > 0.98
        assert (tmp_path / f"seed{g['seed']}" / "card.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["seeds"] == [0, 1] and len(run.stdout.strip().splitlines()) == 3


def test_a_solution_that_crashes_gets_its_traceback_in_the_grade(tmp_path):
    run = grade(tmp_path, *fixture_server("--variant crash10"), "--pace", "lockstep",
                "--duration", "20", "--stall-timeout", "3")
    assert run.returncode == 1, run.stderr
    g = json.loads((tmp_path / "grade.json").read_text())
    assert not g["completed"] and g["simulated_s"] < 20
    assert "stalled" in g["failure"]["reason"]
    assert any("fixture: crashed on frame" in line for line in g["failure"]["last_traceback"])
    assert "ended early" in run.stdout
    assert any("crashed on frame" in line for line in card_description(tmp_path / "card.png").splitlines())


@pytest.mark.parametrize("variant, problem", [
    ("nomap", "could not read the map inset: no map inset sent"),
    ("ownlayout", "could not read the map inset: the map inset is not the starter's layout"),
])
def test_a_solution_without_the_starters_map_is_not_graded(tmp_path, variant, problem):
    run = grade(tmp_path, *fixture_server(f"--variant {variant}"), "--pace", "lockstep",
                "--duration", "4")
    assert run.returncode == 0, run.stderr
    g = json.loads((tmp_path / "grade.json").read_text())
    assert g["map"]["problem"].startswith(problem)
    assert g["map"]["mapped_percent"] is None and g["verdict"]["passed"] is None
    assert "NOT GRADED" in run.stdout and problem in run.stdout


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by its parent) is gone too
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_the_server_and_its_children_are_stopped(tmp_path):
    pidfile = tmp_path / "pids"
    run = grade(tmp_path / "g", *fixture_server(f"--spawn-child {pidfile}"), "--pace", "lockstep",
                "--duration", "2")
    assert run.returncode == 0, run.stderr
    pids = [int(p) for p in pidfile.read_text().split()]
    assert len(pids) == 2
    deadline = time.monotonic() + 5
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids)


def test_a_server_that_never_listens_is_stopped_with_a_clear_error(tmp_path):
    pidfile = tmp_path / "pid"
    command = (f"{sys.executable} -c \"import os, sys, time; open('{pidfile}', 'w').write(str(os.getpid())); "
               "print('warming up', file=sys.stderr, flush=True); time.sleep(120)\"")
    run = grade(tmp_path / "g", "--server", command, "--port", str(free_port()),
                "--server-timeout", "3")
    assert run.returncode == 2
    assert "NOT GRADED" in run.stdout
    g = json.loads((tmp_path / "g" / "grade.json").read_text())
    assert "did not listen on port" in g["error"] and "warming up" in g["error"]
    assert not _alive(int(pidfile.read_text()))


def test_a_server_that_dies_at_start_up_is_reported_with_its_stderr(tmp_path):
    command = f"{sys.executable} -c \"import numpy; numpy.float\""
    run = grade(tmp_path, "--server", command, "--port", str(free_port()))
    assert run.returncode == 2
    error = json.loads((tmp_path / "grade.json").read_text())["error"]
    assert "exited with code 1 before it listened" in error
    assert "AttributeError" in error and "float" in error
    assert "AttributeError" in run.stderr


def test_a_taken_port_is_refused(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        run = grade(tmp_path, "--server", f"{sys.executable} -c pass", "--port", str(port))
    assert run.returncode == 2
    assert "already in use" in json.loads((tmp_path / "grade.json").read_text())["error"]


def test_no_server_on_the_port(tmp_path):
    run = grade(tmp_path, "--port", str(free_port()), "--connect-timeout", "1")
    assert run.returncode == 2 and "no server on port" in run.stdout


def test_grading_options_need_grade(tmp_path):
    run = subprocess.run([sys.executable, "-m", "roversim", "--server", "x"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 3 and "--grade" in run.stderr


# --------------------------------------------------------------------------- #
# The legacy shim
# --------------------------------------------------------------------------- #
LEGACY_MODULE = """
import cv2, numpy as np
a = np.zeros((20, 60, 3), dtype=np.float32)
cv2.putText(a, "Hi 7", (0, 12), cv2.FONT_HERSHEY_COMPLEX, 0.4, (255, 255, 255), 1)
b = np.zeros((20, 60, 3), dtype=np.uint8)
cv2.putText(b, "Hi 7", (0, 12), cv2.FONT_HERSHEY_COMPLEX, 0.4, (255, 255, 255), 1)
assert a.dtype == np.float32 and a.max() > 200 and np.array_equal(a, b.astype(np.float32))
print(np.float(3), np.int(2.7), np.float is float, np.int is int)
"""


def test_the_legacy_shim_restores_the_aliases_and_float_text(tmp_path):
    module = tmp_path / "legacy_module.py"
    module.write_text(LEGACY_MODULE)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    without = subprocess.run([sys.executable, str(module)], capture_output=True, text=True, env=env)
    assert without.returncode != 0 and "putText" in without.stderr
    env["PYTHONPATH"] = str(REPO / "legacy" / "shim")
    shimmed = subprocess.run([sys.executable, str(module)], capture_output=True, text=True, env=env)
    assert shimmed.returncode == 0, shimmed.stderr
    assert shimmed.stdout.split() == ["3.0", "2", "True", "True"]
