"""``python -m mission.sweep``: one sweep command over named worlds, map files and generated
worlds; the wire and the in-process mission give the same figures, so do one and two jobs, and
``results.json`` / ``results.csv`` keep every run."""
from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from conftest import REPO, square_map_png
from mission import sweep


def run_sweep(tmp_path, *args: str, name: str = "results") -> tuple[dict, str]:
    out = tmp_path / f"{name}.json"
    done = subprocess.run([sys.executable, "-m", "mission.sweep", "--no-progress",
                           "--out", str(out), *args],
                          cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return json.loads(out.read_text()), done.stdout


def test_wire_and_in_process_runs_give_the_same_figures_and_one_job_the_same_as_two(tmp_path):
    both, stdout = run_sweep(tmp_path, "--worlds", "default", "--seeds", "0,3", "--duration", "4",
                             "--transport", "both", "--jobs", "2", name="both")
    runs = both["runs"]
    assert [(r["transport"], r["seed"]) for r in runs] == [
        ("wire", 0), ("wire", 3), ("in-process", 0), ("in-process", 3)]
    assert both["identical_transports"] is True and "figures identical" in stdout
    wire = {r["seed"]: sweep.mission_figures(r) for r in runs if r["transport"] == "wire"}
    inproc = {r["seed"]: sweep.mission_figures(r) for r in runs if r["transport"] == "in-process"}
    assert wire == inproc
    # 2 telemetries in frame 0 (the two 'open' events), 3 in each later one, and the 3 of the
    # frame rendered when the simulator stops
    assert all(r["completed"] and r["frames"] == 120 and r["telemetries_sent"] == 2 + 119 * 3 + 3
               for r in runs)
    assert wire[0]["distance_driven"] != wire[3]["distance_driven"] or \
        wire[0]["mapped_percent"] != wire[3]["mapped_percent"]  # two different missions
    # Today's report keys, plus world, seed and transport, in the JSON and the CSV.
    for key in ("mapped_percent", "fidelity_percent", "rocks_located", "rocks_collected",
                "returned_home", "completed_at", "distance_driven", "speedup", "world", "seed"):
        assert all(key in r for r in runs), key
    rows = list(csv.DictReader((tmp_path / "both.csv").open()))
    assert [(r["transport"], int(r["seed"])) for r in rows] == [
        (r["transport"], r["seed"]) for r in runs]
    assert float(rows[0]["mapped_percent"]) == runs[0]["mapped_percent"]
    # The tables: a row per run, mean/worst per world and transport.
    assert stdout.count("default    seed ") == 4
    assert set(both["summary"]) == {"default (wire)", "default (in-process)"}
    s = both["summary"]["default (in-process)"]
    assert s["runs"] == 2 and s["mapped_percent"]["worst"] == min(
        r["mapped_percent"] for r in inproc.values())

    serial, _ = run_sweep(tmp_path, "--worlds", "default", "--seeds", "0", "3", "--duration", "4",
                          "--jobs", "1", name="serial")
    assert serial["sweep"]["jobs"] == 1 and both["sweep"]["jobs"] == 2
    assert {r["seed"]: sweep.mission_figures(r) for r in serial["runs"]} == inproc


def test_skipping_the_insets_nobody_sees_changes_no_figure(tmp_path):
    """In process nobody sees the insets, so the missions skip them; ``--draw-insets`` draws
    them as the wire mission does: the same figures either way."""
    args = ("--worlds", "default", "--seeds", "0,3", "--duration", "10", "--jobs", "2")
    skipped, _ = run_sweep(tmp_path, *args, name="skipped")
    drawn, _ = run_sweep(tmp_path, *args, "--draw-insets", name="drawn")
    assert [r["insets"] for r in skipped["runs"]] == [False, False]
    assert [r["insets"] for r in drawn["runs"]] == [True, True]
    assert [sweep.mission_figures(r) for r in skipped["runs"]] == \
        [sweep.mission_figures(r) for r in drawn["runs"]]
    assert all(r["completed"] and r["distance_driven"] > 5 for r in skipped["runs"])


def test_the_explorer_without_insets_drives_the_same_mission():
    from mission.inprocess import mission

    drawn = mission("explorer", seed=1, duration=8.0, insets=True, wire_like=True)
    skipped = mission("explorer", seed=1, duration=8.0, wire_like=True)  # the default: skipped
    assert sweep.mission_figures(drawn) == sweep.mission_figures(skipped)
    assert skipped["distance_driven"] > 1.0 and skipped["mapped_percent"] > 1.0


def test_in_process_run_is_the_mission_api_run():
    """A sweep's in-process run is ``mission.inprocess.mission(wire_like=True)``'s mission."""
    from mission.inprocess import mission

    report = sweep.run_one(0, ["--sim", "--no-progress", "--duration", "3", "--seed", "2",
                               "--generate", "5", "--in-process"])
    api = mission("report", seed=2, duration=3.0, generate=5, wire_like=True)
    for key in ("mapped_percent", "fidelity_percent", "rocks_located", "rocks_collected",
                "distance_driven", "frames", "telemetries_sent"):
        assert report[key] == api[key], key


def test_a_map_file_with_its_spawn_points_and_start_and_a_generated_world(tmp_path):
    from roversim.world import World

    square_map = square_map_png(tmp_path)
    world = World.from_map_bw(square_map)
    spawns = tmp_path / "spawns.json"
    spawns.write_text(json.dumps([[float(x), float(y)] for x, y in world.spawn_points[:8]]))
    x, y = world.start_pos
    result, stdout = run_sweep(tmp_path, "--world", str(square_map), "--spawn-points", str(spawns),
                               "--start", str(x), str(y), "--generate", "7", "--seeds", "1",
                               "--duration", "2", "--jobs", "2")
    labels = [r["world"] for r in result["runs"]]
    assert labels == [square_map.stem, "generate:7"]
    assert result["worlds"][0]["argv"][-3:] == ["--start", repr(x), repr(y)]
    assert all(r["completed"] and r["frames"] == 60 for r in result["runs"])
    assert "generate:7" in stdout


def test_seed_lists_and_world_options_are_parsed():
    assert sweep.parse_seeds(["0-3"]) == [0, 1, 2, 3]
    assert sweep.parse_seeds(["0,2,5"]) == [0, 2, 5]
    assert sweep.parse_seeds(["0", "1", "7-8"]) == [0, 1, 7, 8]
    with pytest.raises(ValueError):
        sweep.parse_seeds(["5-3"])
    parser = sweep.build_parser()
    args = parser.parse_args(["--world", "a.png", "b.png", "--spawn-points", "b.json",
                              "--start", "1", "2", "--generate", "3", "4"])
    assert args.world_files == [{"map": sweep.Path("a.png")},
                                {"map": sweep.Path("b.png"), "spawn_points": sweep.Path("b.json"),
                                 "start": [1.0, 2.0]}]
    with pytest.raises(SystemExit):  # --spawn-points before any --world
        parser.parse_args(["--spawn-points", "x.json"])


def test_a_failed_run_is_reported_and_the_sweep_goes_on(tmp_path):
    plugin = tmp_path / "exploding.py"
    plugin.write_text(EXPLODING)
    out = tmp_path / "r.json"
    done = subprocess.run(
        [sys.executable, "-m", "mission.sweep", "--no-progress", "--worlds", "default",
         "--seeds", "0", "--duration", "2", "--autopilot", f"{plugin}:Exploding",
         "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, done.stderr[-2000:]
    report = json.loads(out.read_text())["runs"][0]
    assert "error" in report and "boom at create" in report["error_detail"]
    assert "FAILED" in done.stdout


def test_unknown_autopilot_is_refused_before_any_run():
    done = subprocess.run([sys.executable, "-m", "mission.sweep", "--worlds", "default",
                           "--autopilot", "no_such_module_xyz:Foo"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "no_such_module_xyz" in done.stderr


EXPLODING = '''
class Exploding:
    """An autopilot whose ``create`` fails: the run fails, the sweep reports it."""

    @classmethod
    def create(cls, ground_truth, name="rover", **options):
        raise RuntimeError("boom at create")

    def step(self, data, now=None):
        raise AssertionError

    def summary(self):
        return {}
'''
