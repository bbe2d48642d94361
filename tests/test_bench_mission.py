"""``benchmarks/bench_mission.py --jobs``: missions in parallel processes give the same figures
as one at a time (lock-step is deterministic), and the sweep's JSON keeps every report."""
from __future__ import annotations

import json
import subprocess
import sys

from conftest import REPO

BENCH = REPO / "benchmarks" / "bench_mission.py"
NOT_MISSION = ("wall_time", "speedup", "sim_timing_ms_per_frame", "cpu_ms_per_frame", "snapshot")


def sweep(tmp_path, jobs: int) -> dict:
    out = tmp_path / f"jobs{jobs}.json"
    done = subprocess.run(
        [sys.executable, str(BENCH), "--worlds", "default", "--seeds", "0", "3",
         "--duration", "4", "--jobs", str(jobs), "--no-progress", "--out", str(out)],
        capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "sweep (wire): 2 missions, %d at a time" % jobs in done.stdout
    assert done.stdout.count("default  seed ") == 2  # one line per finished run
    return json.loads(out.read_text())


def figures(result: dict) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in NOT_MISSION} for r in result["runs"]["default"]]


def test_parallel_sweep_gives_the_serial_figures(tmp_path):
    serial, parallel = sweep(tmp_path, 1), sweep(tmp_path, 2)
    assert parallel["sweep"]["jobs"] == 2 and serial["sweep"]["jobs"] == 1
    a, b = figures(serial), figures(parallel)
    assert [r["seed"] for r in a] == [r["seed"] for r in b] == [0, 3]  # the order of --seeds
    assert a == b
    assert all(r["completed"] and r["frames"] == 120 for r in a)
    assert a[0]["distance_driven"] != a[1]["distance_driven"]  # two different missions
    assert serial["summary"] == {**parallel["summary"], "default": {
        **parallel["summary"]["default"], "speedup": serial["summary"]["default"]["speedup"]}}
