"""The per-recording part of ``benchmarks/bench_render.py`` (the benchmark itself is run on
purpose, not here): the cell agreement, finding recording folders, and
``recording_fidelity`` on the committed roversim recording ``tests/fixtures/sim_run``, whose
frames roversim rendered itself, so that it must agree with them almost exactly."""
from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from benchmarks import bench_render
from conftest import REPO
from roversim.simulator import RoverSim
from roversim.world import World
from supporting_functions import load_ground_truth

FIXTURE = REPO / "tests" / "fixtures" / "sim_run"


def test_cell_agreement_counts_cells_mapped_by_either() -> None:
    real = np.zeros((200, 200, 3), np.float32)
    sim = np.zeros((200, 200, 3), np.float32)
    real[10, 10:14, 2] = 255  # 4 navigable
    sim[10, 10:13, 2] = 255  # 3 of them navigable too
    sim[10, 13, 0] = 2  # the 4th an obstacle: disagreement
    real[20, 0:5, 0] = 4  # 5 obstacle cells, 4 of them obstacle too
    sim[20, 0:4, 0] = 2
    sim[30, 0, 2] = 255  # a cell only one map has counts against
    agreement, cells = bench_render.cell_agreement(real, sim)
    assert cells == 4 + 5 + 1
    assert agreement == pytest.approx(100.0 * (3 + 4) / 10)
    # a navigable sighting clears obstacle evidence: a cell with both is navigable
    both = np.zeros((200, 200, 3), np.float32)
    both[5, 5] = (6, 0, 255)
    assert bench_render.cell_agreement(both, both) == (100.0, 1)
    assert math.isnan(bench_render.cell_agreement(np.zeros_like(real), np.zeros_like(real))[0])


def test_find_recordings(tmp_path: Path) -> None:
    for name in ("b", "a"):
        (tmp_path / "many" / name).mkdir(parents=True)
        (tmp_path / "many" / name / "robot_log.csv").write_text("Path\n")
    (tmp_path / "many" / "not_one").mkdir()
    (tmp_path / "one").mkdir()
    (tmp_path / "one" / "robot_log.csv").write_text("Path\n")
    found = bench_render.find_recordings([tmp_path / "one", tmp_path / "many"])
    assert found == [tmp_path / "one", tmp_path / "many" / "a", tmp_path / "many" / "b"]
    with pytest.raises(FileNotFoundError, match="no robot_log.csv"):
        bench_render.find_recordings([tmp_path / "many" / "not_one"])


def test_recording_fidelity_on_the_sim_fixture(tmp_path: Path) -> None:
    # a copy whose log names one image that is not there: skipped and counted
    rec = tmp_path / "sim_run"
    shutil.copytree(FIXTURE, rec)
    lines = (rec / "robot_log.csv").read_text().splitlines()
    (rec / "IMG" / Path(lines[5].split(";")[0]).name).unlink()
    renderer = RoverSim(World.default(), n_samples=0).renderer  # the fixture's world (cached set-up)
    row = bench_render.recording_fidelity(rec, renderer, load_ground_truth(rec / "map_bw.png"))
    assert row["name"] == "sim_run"
    assert (row["frames"], row["skipped"]) == (len(lines) - 2, 1)
    assert row["x"][0] <= 98.0 < row["x"][1] and row["y"][0] <= 107.6 < row["y"][1]
    assert len(row["per_frame_nav_iou"]) == row["frames"]
    # roversim's own frames at its own poses: the same masks, the same map
    assert row["nav_iou"] > 0.95 and row["obs_iou"] > 0.95
    assert row["cell_agreement"] > 99.0 and row["cells"] > 300
    assert row["real_map_fidelity"] == pytest.approx(row["sim_map_fidelity"], abs=1.0)
    assert "sim_run" in bench_render.recording_table([row])
