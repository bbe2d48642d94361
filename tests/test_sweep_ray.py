"""``python -m mission.sweep --backend ray``: the same figures as ``--backend local`` on a local
Ray, a mission that raises or a worker that dies reported as failed while the sweep completes,
and a mission's files sent along as contents (``mission.task.pack``)."""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import pytest

from conftest import REPO
from mission import sweep, task

requires_ray = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None,
    reason="Ray is not installed (optional: pip install -r requirements-ray.txt; .ci/run installs it)")
# The suite runs on two pytest-xdist workers (pytest.ini); each test here starts a local Ray of its
# own, so they all run on one worker, one after the other, rather than two Rays at once.
pytestmark = pytest.mark.xdist_group("ray")


def run_sweep(tmp_path, *args: str, name: str, returncode: int = 0) -> tuple[dict, str, str]:
    out = tmp_path / f"{name}.json"
    done = subprocess.run([sys.executable, "-m", "mission.sweep", "--no-progress",
                           "--out", str(out), *args],
                          cwd=REPO, capture_output=True, text=True, timeout=900)
    assert done.returncode == returncode, done.stdout[-3000:] + done.stderr[-3000:]
    return json.loads(out.read_text()), done.stdout, done.stderr


def figures_by_run(result: dict) -> dict:
    return {(r["world"], r["seed"]): sweep.mission_figures(r) for r in result["runs"]}


@requires_ray
def test_ray_backend_gives_the_figures_of_the_local_backend(tmp_path):
    """2 seeds x 20 simulated s: a local Ray with one CPU (one worker runs both missions, one
    after the other) gives the figures of two local processes at once."""
    common = ("--worlds", "default", "--seeds", "0,1", "--duration", "20")
    local, _, _ = run_sweep(tmp_path, *common, "--jobs", "2", name="local")
    ray, stdout, stderr = run_sweep(tmp_path, *common, "--jobs", "1", "--backend", "ray", name="ray")
    assert ray["sweep"]["backend"] == "ray" and local["sweep"]["backend"] == "local"
    assert ray["sweep"]["cpus"] == 1  # the local Ray got --jobs CPUs, and used no more: the
    # missions ran one after the other (a task waiting on Ray would lend its CPU to the next)
    assert sum(r["run_wall_time"] for r in ray["runs"]) <= ray["sweep"]["wall_time"]
    assert figures_by_run(ray) == figures_by_run(local)
    assert all(r["completed"] and r["sim_time"] == 20.0 for r in ray["runs"])
    assert ray["summary"] == local["summary"] or all(  # the summary's speed-ups differ
        {k: v for k, v in ray["summary"][g].items() if k != "speedup"}
        == {k: v for k, v in local["summary"][g].items() if k != "speedup"} for g in local["summary"])
    # The same line per run and tables as the local backend, and a quiet Ray.
    assert stdout.count("default    seed ") == 2 and "on 1 CPU of Ray" in stdout
    assert "Ray" not in stderr and "WARNING" not in stderr, stderr[-2000:]
    # Without --ship-project a local Ray's workers run this checkout in place.
    assert {r["project"] for r in ray["runs"]} == {str(REPO)}


@requires_ray
def test_ray_backend_ships_the_project_and_the_files_a_mission_names(tmp_path):
    """With ``--ship-project`` the workers run a copy of the project Ray unpacked (as on a
    cluster); the world file and the autopilot file travel as contents."""
    from conftest import square_map_png

    world = square_map_png(tmp_path)
    plugin = tmp_path / "plugin_autopilot.py"
    plugin.write_text((REPO / "examples" / "wall_follower.py").read_text())
    common = ("--world", str(world), "--seeds", "2", "--duration", "3", "--jobs", "1",
              "--autopilot", f"{plugin}:WallFollower")
    local, _, _ = run_sweep(tmp_path, *common, name="local")
    ray, _, _ = run_sweep(tmp_path, *common, "--backend", "ray", "--ship-project", name="ray")
    assert figures_by_run(ray) == figures_by_run(local)
    assert ray["runs"][0]["completed"] and ray["runs"][0]["world"] == "map_bw"
    assert ray["runs"][0]["project"] != str(REPO)  # Ray's copy of the project


def failing_plugin(tmp_path, action: str, first_other: bool) -> str:
    """An autopilot file whose ``create`` does ``action`` on the default world on every try,
    and on any other world on its first try if ``first_other``; each try is logged in
    ``tries.txt``."""
    plugin = tmp_path / "failing.py"
    plugin.write_text(f'''
import os
from pathlib import Path

import numpy as np

from autopilots.report import ReportAutopilot
from supporting_functions import DEFAULT_GROUND_TRUTH, load_ground_truth

FOLDER = Path({str(tmp_path)!r})


class Failing(ReportAutopilot):
    @classmethod
    def create(cls, ground_truth, name="rover", **options):
        world = "default" if np.array_equal(
            ground_truth, load_ground_truth(DEFAULT_GROUND_TRUTH)) else "other"
        with (FOLDER / "tries.txt").open("a") as f:
            f.write(world + "\\n")
        first = not (FOLDER / f"tried-{{world}}").exists()
        (FOLDER / f"tried-{{world}}").touch()
        if world == "default" or ({first_other} and first):
            {action}
        return super().create(ground_truth, name, **options)
''')
    return f"{plugin}:Failing"


@requires_ray
def test_a_mission_that_raises_is_reported_failed_and_the_sweep_completes(tmp_path):
    autopilot = failing_plugin(tmp_path, 'raise RuntimeError(f"boom at create on {world}")',
                               first_other=False)
    result, stdout, _ = run_sweep(tmp_path, "--worlds", "default", "--generate", "5", "--seeds", "0",
                                  "--duration", "2", "--backend", "ray", "--autopilot", autopilot,
                                  name="raises", returncode=1)
    default, other = result["runs"]
    assert default["world"] == "default" and "boom at create on default" in default["error"]
    assert "boom at create on default" in default["error_detail"]
    assert "default    seed 0   in-process FAILED: RuntimeError: boom at create on default" in stdout
    assert "error" not in other and other["completed"] and other["sim_time"] == 2.0
    # A mission that raises is not run again (it would raise again): one try each.
    assert sorted((tmp_path / "tries.txt").read_text().split()) == ["default", "other"]
    assert "1 (1 failed)" in stdout  # the summary table still comes


@requires_ray
def test_a_worker_that_dies_is_retried_once_then_reported_failed(tmp_path):
    autopilot = failing_plugin(tmp_path, "os._exit(3)", first_other=True)
    result, stdout, _ = run_sweep(tmp_path, "--worlds", "default", "--generate", "5", "--seeds", "0",
                                  "--duration", "2", "--backend", "ray", "--autopilot", autopilot,
                                  name="dies", returncode=1)
    default, other = result["runs"]
    # the default world's worker died on both tries: reported failed; the other world's died
    # on its first try only, and its second try ran the mission
    assert "worker died" in default["error"].lower(), default["error"]
    assert "error" not in other and other["completed"] and other["sim_time"] == 2.0
    assert sorted((tmp_path / "tries.txt").read_text().split()) == ["default"] * 2 + ["other"] * 2
    assert "default    seed 0   in-process FAILED" in stdout and "generate:5 seed 0" in stdout


def test_a_missions_files_travel_as_contents(tmp_path):
    """``pack`` keeps the contents of the files a command line names; ``unpack`` writes them
    elsewhere and the mission runs from there alone (the originals are gone)."""
    from conftest import square_map_png

    source = tmp_path / "source"
    source.mkdir()
    world = square_map_png(source)
    spawns = source / "spawns.json"
    spawns.write_text(json.dumps([[70.0, 70.0], [130.0, 130.0], [70.0, 130.0]]))
    plugin = source / "my_pilot.py"
    plugin.write_text((REPO / "examples" / "wall_follower.py").read_text())
    argv = ["--sim", "--no-progress", "--autopilot", f"{plugin}:WallFollower", "--duration", "2",
            "--seed", "1", "--world", str(world), "--spawn-points", str(spawns), "--in-process"]
    expected = task.run_one(0, argv)
    packed = task.pack(argv)
    assert set(packed.files) == {"world.png", "spawn-points.json", "my_pilot.py"}
    assert packed.files["world.png"] == world.read_bytes()
    assert not any(str(source) in a for a in packed.argv)  # no path of this machine is left
    for path in (world, spawns, plugin):
        path.unlink()
    worker = tmp_path / "worker"
    worker.mkdir()
    unpacked = task.unpack(packed, worker)
    assert unpacked[unpacked.index("--world") + 1] == str(worker / "world.png")
    assert unpacked[unpacked.index("--autopilot") + 1] == f"{worker / 'my_pilot.py'}:WallFollower"
    got = task.run_one(0, unpacked)

    def figures(report: dict) -> dict:  # without the paths of the world and the autopilot
        return {k: v for k, v in sweep.mission_figures(report).items()
                if k not in ("world", "autopilot")}

    assert figures(got) == figures(expected) and got["completed"]
    assert task.pack(["--sim", "--autopilot", "explorer", "--generate", "3"]).files == {}


def test_ray_options_need_the_ray_backend():
    done = subprocess.run([sys.executable, "-m", "mission.sweep", "--worlds", "default",
                           "--address", "auto"], cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2 and "--backend ray" in done.stderr


def test_a_local_mission_whose_process_dies_is_retried_alone_then_reported_failed(tmp_path):
    """--backend local: a mission's process that dies breaks the process pool and every run in
    it; those are retried once, one at a time, so only the one that dies again fails."""
    autopilot = failing_plugin(tmp_path, "os._exit(3)", first_other=False)
    result, stdout, _ = run_sweep(tmp_path, "--worlds", "default", "--generate", "5", "--seeds", "0",
                                  "--duration", "2", "--backend", "local", "--jobs", "2",
                                  "--autopilot", autopilot, name="dies-local", returncode=1)
    default, other = result["runs"]
    assert "process died" in default["error"], default["error"]
    assert "error" not in other and other["completed"] and other["sim_time"] == 2.0
    tries = (tmp_path / "tries.txt").read_text().split()
    assert tries.count("default") == 2 and tries.count("other") in (1, 2)  # 2: taken down with it
    assert "default    seed 0   in-process FAILED" in stdout
