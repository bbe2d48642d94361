"""``benchmarks/explorer_behind.py`` (run on purpose, not here): its floods are the explorer's
"behind" and its obstacle-free and unshadowed-free variants, and a short tail's cluster-plans
add up."""
from __future__ import annotations

import types

import numpy as np

from benchmarks import explorer_behind
from explorer.planning import unknown_behind


def test_the_obstacle_free_flood_stops_at_a_wall_face_seen_from_afar() -> None:
    # a frontier cell at (y 5, x 0); unknown to its east; column 3 has obstacle votes (a wall's
    # face projected behind its foot), the cells past it none (the wall's interior)
    unknown = np.zeros((11, 12), bool)
    unknown[:, 1:] = True
    nav = np.zeros(unknown.shape)
    obs = np.zeros(unknown.shape)
    obs[:, 3] = 40.0
    shadowed = np.zeros(unknown.shape)
    pilot = types.SimpleNamespace(grid=types.SimpleNamespace(nav=nav, obs=obs, obs_shadowed=shadowed))
    masks = explorer_behind.behind_masks(pilot, unknown)
    cells = np.array([[5, 0]])
    plain = explorer_behind.flood(cells, masks["plain"], 10)
    free_of_obstacles = explorer_behind.flood(cells, masks["obstacle-free"], 10)
    assert np.count_nonzero(plain) == unknown_behind(cells, unknown, 10.0)
    assert plain[:, 4:].any() and not free_of_obstacles[:, 3:].any()
    assert free_of_obstacles[:, 1:3].all()  # the columns before the face: 2 of 11 cells each
    # cast past a nearer obstacle's face, those votes are no evidence for unshadowed-free
    assert not explorer_behind.flood(cells, masks["unshadowed-free"], 10)[:, 4:].any()
    shadowed[:, 3] = 40.0
    assert explorer_behind.flood(cells, explorer_behind.behind_masks(pilot, unknown)["unshadowed-free"], 10)[:, 4:].any()
    # with sand among the votes past the face the way is open again
    nav[:, 3] = 40.0
    assert explorer_behind.flood(cells, explorer_behind.behind_masks(pilot, unknown)["obstacle-free"], 10)[:, 4:].any()


def test_a_short_tail_gives_cluster_plans_whose_plain_flood_is_the_explorers_behind() -> None:
    # no samples: the tail (every sample in) begins at once
    run = explorer_behind.tail_rows("default", 0, 12.0, 3.0, {}, n_samples=0)
    rows = run["rows"]
    times = sorted({r["t"] for r in rows})
    assert len(times) >= 3 and all(b - a >= 3.0 - 0.05 for a, b in zip(times, times[1:]))
    for r in rows:
        assert r["plain"] == r["behind"]
        assert r["obstacle-free"] <= r["unshadowed-free"] <= r["plain"]
        assert 0 <= r["plain floor"] <= r["plain"] and 0 <= r["obstacle-free floor"] <= r["obstacle-free"]
    figures = explorer_behind.summarise(rows, run["stale_area"])
    assert set(figures) == set(explorer_behind.ESTIMATES)
    share = figures["plain"]["floor share"]
    assert share == sum(r["plain floor"] for r in rows) / sum(r["plain"] for r in rows)
    for f in figures.values():
        assert all(v is None or 0.0 <= v <= 1.0 for v in f.values())
