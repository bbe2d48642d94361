"""How well a frontier's "behind" tells unseen floor from a wall's interior (issue #16).

Run on purpose (not a test)::

    python benchmarks/explorer_behind.py --generate 829 6120 3301 --seeds 0-3 --jobs 2
    python benchmarks/explorer_behind.py --worlds default --seeds 0 --every 1

Once every sample is in, the explorer keeps exploring for the map alone, and its stopping
rule (``ExplorerAutopilot.pays``) asks of each frontier cluster whether the unknown area
behind it pays for the trip. That area is a bounded flood through unknown cells
(``planning.unknown_behind``, ``behind_radius`` steps), and it cannot tell unseen floor from
the interior of a wall nobody looked at from close (README: "Only frontiers that pay, from the
first round"). This script measures each estimate of "behind" against the ground truth: every
``--every`` simulated seconds of that tail it takes the frontier clusters the explorer would
choose among (``ExplorerAutopilot.frontiers`` on its last plan's map: ``_known``, the
planner's costs, the cells given up) and floods behind each one, through

* ``plain``: every unknown cell (the explorer's own estimate: it must equal the cluster's
  ``behind``);
* ``obstacle-free``: only the unknown cells with no more obstacle votes than navigable ones
  (``EvidenceGrid.obs <= nav``: a wall's face seen from afar puts obstacle votes on the ground
  behind its foot, an unseen floor round a bend gets none or sand);
* ``unshadowed-free``: the same, not counting the obstacle votes cast in the shadow of a nearer
  obstacle (``EvidenceGrid.obs_shadowed``: a face's pixels projected past its foot).

Each cluster at each sampled instant is one "cluster-plan". It counts as *floor* when at least
``REAL_FLOOR`` of the cells its plain flood reaches are navigable in the ground truth, and as
*wall* when fewer than ``WALL_FLOOR`` are. For each estimate the script prints the share of
floor and of wall cluster-plans it puts at ``stale_area`` m^2 or more (what a frontier needs
to pay before its path cost), and the ground truth's floor among the cells it reaches. A
better estimate keeps the first share near 1 and the second near 0. ``--set`` as in
``benchmarks/explorer_time.py``.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.explorer_time import (add_mission_arguments, explorer_mission,  # noqa: E402
                                      parse_seeds, quiet_worker, worlds_and_settings)
from explorer.planning import EIGHT  # noqa: E402

REAL_FLOOR = 10  # ground-truth floor cells behind a cluster that make it a "floor" one ...
WALL_FLOOR = 3  # ... and fewer than this a "wall" one
ESTIMATES = ("plain", "obstacle-free", "unshadowed-free")


def flood(cells: np.ndarray, through: np.ndarray, steps: int) -> np.ndarray:
    """bool ``[y, x]``: the cells of ``through`` reached from ``cells`` ((N, 2) as (y, x)) in at
    most ``steps`` 8-connected steps through ``through`` cells (``planning.unknown_behind``'s
    flood, as a mask: its count with ``through`` the unknown cells)."""
    seed = np.zeros(through.shape, bool)
    seed[cells[:, 0], cells[:, 1]] = True
    reached = ndimage.binary_dilation(seed, EIGHT) & through
    if steps > 1 and reached.any():
        reached = ndimage.binary_dilation(reached, EIGHT, iterations=steps - 1, mask=through)
    return reached


def behind_masks(pilot: Any, unknown: np.ndarray) -> dict[str, np.ndarray]:
    """The cells each estimate may flood through (``ESTIMATES``), bool ``[y, x]``."""
    grid = pilot.grid
    unshadowed = grid.obs - grid.obs_shadowed  # obstacle votes not cast past a nearer obstacle's face
    return {"plain": unknown, "obstacle-free": unknown & (grid.obs <= grid.nav),
            "unshadowed-free": unknown & (unshadowed <= grid.nav)}


def cluster_plans(pilot: Any, truth: np.ndarray, t: float) -> list[dict]:
    """One row per frontier cluster the explorer ``pilot`` would choose among now (its last
    plan's map), with each estimate's area (m^2) and ground-truth floor behind it."""
    known, grid, costs = pilot._known, pilot._grid_costs, pilot.planner.costs
    if known is None or grid is None or costs is None:
        return []
    unknown = ~known
    rover = pilot.rover
    _, fronts = pilot.frontiers(grid, costs, known, (float(rover.pos[0]), float(rover.pos[1]), float(rover.yaw)))
    steps = max(int(math.ceil(pilot.behind_radius)), 1)
    masks = behind_masks(pilot, unknown)
    rows = []
    for f in fronts:
        ys, xs = f.cells[:, 0], f.cells[:, 1]
        y0, x0 = max(int(ys.min()) - steps - 1, 0), max(int(xs.min()) - steps - 1, 0)
        win = (slice(y0, int(ys.max()) + steps + 2), slice(x0, int(xs.max()) + steps + 2))
        local = f.cells - (y0, x0)
        row = {"t": round(t, 1), "size": f.size, "cost": round(f.cost, 1), "behind": f.behind}
        for name in ESTIMATES:
            reached = flood(local, masks[name][win], steps)
            row[name] = int(np.count_nonzero(reached))
            row[f"{name} floor"] = int(np.count_nonzero(reached & truth[win]))
        rows.append(row)
    return rows


def tail_rows(world: str, seed: int, duration: float, every: float,
              settings: dict[str, Any], n_samples: int | None = None) -> dict:
    """Run one mission; every ``every`` s once every sample is in, the cluster-plans
    (``cluster_plans``). Returns the world, seed, completed time, mapped % and the rows."""
    from mission.inprocess import run_inprocess

    options = {} if n_samples is None else {"n_samples": n_samples}
    sim, pilot = explorer_mission(world, seed, settings, **options)
    truth = np.asarray(sim.world.nav, bool)
    rows: list[dict] = []
    last = [-math.inf]

    def on_frame(_telemetry) -> None:
        if pilot.rover.sample_count != 0 or pilot.mode != "explore" or sim.time - last[0] < every:
            return
        last[0] = sim.time
        rows.extend(cluster_plans(pilot, truth, sim.time))

    report = run_inprocess(pilot, sim, duration, fps=sim.fps, on_frame=on_frame)
    sim.close()
    return {"world": world, "seed": seed, "completed_at": report["completed_at"],
            "mapped_percent": report["mapped_percent"], "stale_area": pilot.stale_area,
            "rows": rows}


def summarise(rows: list[dict], area: float) -> dict[str, dict[str, float | None]]:
    """Per estimate: the share of floor and of wall cluster-plans (see the module docstring)
    it puts at ``area`` m^2 or more, and the ground truth's floor among the cells it reaches."""
    floor = [r for r in rows if r["plain floor"] >= REAL_FLOOR]
    wall = [r for r in rows if r["plain floor"] < WALL_FLOOR]
    out = {}
    for name in ESTIMATES:
        reached = sum(r[name] for r in rows)
        out[name] = {
            "floor passed": statistics.mean(r[name] >= area for r in floor) if floor else None,
            "wall passed": statistics.mean(r[name] >= area for r in wall) if wall else None,
            "floor share": sum(r[f"{name} floor"] for r in rows) / reached if reached else None,
        }
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_mission_arguments(p)
    p.add_argument("--every", type=float, default=2.0,
                   help="simulated seconds between two looks at the frontiers (default: 2)")
    p.add_argument("--out", type=Path, help="write every run's cluster-plans here (JSON)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING)
    worlds, settings = worlds_and_settings(p, args)
    jobs = [(w, s, args.duration, args.every, settings) for w in worlds for s in parse_seeds([args.seeds])]
    with ProcessPoolExecutor(max(1, args.jobs), initializer=quiet_worker,
                             initargs=(args.verbose,)) as pool:
        runs = list(pool.map(tail_rows, *zip(*jobs)))
    for r in runs:
        print(f"{r['world']:14s} seed {r['seed']:2d}: done at {r['completed_at']} s, mapped "
              f"{r['mapped_percent']:.1f} %, {len(r['rows'])} cluster-plans in the tail")
    rows = [row for r in runs for row in r["rows"]]
    area = runs[0]["stale_area"] if runs else 25
    floor = sum(r["plain floor"] >= REAL_FLOOR for r in rows)
    wall = sum(r["plain floor"] < WALL_FLOOR for r in rows)
    print(f"{len(rows)} cluster-plans: {floor} floor (>= {REAL_FLOOR} floor cells behind), "
          f"{wall} wall (< {WALL_FLOOR}); at >= {area} m^2:")
    for name, figures in summarise(rows, area).items():
        shown = ", ".join(f"{k} {'-' if v is None else f'{v:.2f}'}" for k, v in figures.items())
        print(f"  {name:15s} {shown}")
    if args.out:
        args.out.write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
