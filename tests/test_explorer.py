"""The explorer autopilot (issue #7): mapping, planning, control, recovery, decisions, missions."""
from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import UDACITY, requires_udacity

import perception
from explorer import control, ground, mapping, planning, recovery
from explorer.autopilot import ExplorerAutopilot, FrameClock
from explorer.control import PurePursuit
from supporting_functions import WORLD_SIZE, map_statistics


# --------------------------------------------------------------------------- mapping
def _masks(kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Top-down masks (nav, obstacles, rock) where every pixel in view is ``kind``."""
    fov = (perception.FOV_MASK > 0).astype(np.uint8)
    zero = np.zeros_like(fov)
    return {"nav": (fov, zero, zero), "obs": (zero, fov, zero)}[kind]


def _grid(**options) -> mapping.EvidenceGrid:
    """An evidence grid with the report's own geometry (10 top-down px per metre from the
    logged position), so that the cells these tests expect are easy to read."""
    return mapping.EvidenceGrid(projection=ground.StandardProjection(), **options)


def _topdown_pixel(point: tuple[float, float], pitch: float = 0.0, roll: float = 0.0) -> tuple[int, int]:
    """(row, col) of the top-down pixel that shows rover-frame ground point ``point`` (m from
    the logged position) with the Unity camera at body ``pitch``/``roll`` (telemetry signs)."""
    from formats.camera import UNITY

    u, v = UNITY.with_pose(pitch, -roll).project(np.array([[point[0], point[1], 0.0]]))
    q = perception.warp_matrix() @ np.array([u[0], v[0], 1.0])
    return int(round(q[1] / q[2])), int(round(q[0] / q[2]))


@pytest.mark.parametrize("pitch, roll", [(0.0, 0.0), (1.0, 0.0), (-1.2, 0.0), (0.0, 1.5), (358.8, 0.7),
                                         (3.5, 0.0), (356.5, 1.0)])  # ... and hard acceleration's
def test_ground_projection_puts_pixels_where_the_unity_camera_saw_them(pitch, roll):
    proj = ground.GroundProjection()
    checked = 0
    for point in [(1.5, 0.0), (3.0, 1.0), (5.0, -2.0), (7.0, 2.5)]:
        row, col = _topdown_pixel(point, pitch, roll)
        if abs(ground.wrap_degrees(pitch)) > 2.0 and not (0 <= row < perception.IMAGE_HEIGHT):
            continue  # pitched 3.5 deg one way, 5 m and farther lie past the warp's horizon
        checked += 1
        i = np.searchsorted(proj.pixels, row * perception.IMAGE_WIDTH + col)
        gx, gy, dist = proj.ground(pitch, roll)
        # one top-down pixel is 0.1 standard m, several true cm far away
        tol = 0.06 + 0.012 * point[0] ** 2
        assert abs(gx[i] - point[0]) < tol and abs(gy[i] - point[1]) < tol, (point, gx[i], gy[i])
        assert dist[i] == pytest.approx(math.hypot(point[0] - proj.camera_x, point[1]), abs=tol)
    assert checked >= 2  # the near points are always in view


def test_ground_projection_corrects_the_standard_warp():
    """The standard warp draws a ground point 5 m ahead at about 4 m ([cm] table)."""
    row, col = _topdown_pixel((5.0, 0.0))
    assert (perception.IMAGE_HEIGHT - row) / perception.SCALE == pytest.approx(4.0, abs=0.15)
    row, col = _topdown_pixel((5.5, 0.3))
    grid = mapping.EvidenceGrid(tilt_range=1e9)
    nav, obs, rock = _masks("nav")
    one = np.zeros_like(nav)
    one[row, col] = 1
    grid.update((100.0, 100.0), 0.0, 0.0, 0.0, one, obs, rock)
    ys, xs = np.nonzero(grid.nav)
    assert list(zip(xs, ys)) == [(105, 100)]


def test_level_gate_wraps_0_360():
    assert mapping.is_level(359.7, 0.2, 0.5)
    assert mapping.is_level(0.3, 359.6, 0.5)
    assert not mapping.is_level(358.0, 0.0, 0.5)
    assert not mapping.is_level(0.0, 1.2, 0.5)
    assert mapping.wrap_degrees(359.0) == pytest.approx(-1.0)


def test_evidence_grid_votes_and_decides_by_balance():
    grid = _grid(nav_ratio=0.6)
    nav, obs, rock = _masks("nav")
    assert grid.update((100.0, 100.0), 0.0, 0.0, 0.0, nav, obs, rock)
    assert grid.navigable[100, 103] and not grid.obstacle[100, 103]
    assert not grid.navigable[100, 97]  # behind the rover: never in view
    # One obstacle view against one navigable view: a 0.5 share, below nav_ratio 0.6.
    grid.update((100.0, 100.0), 0.0, 0.0, 0.0, *_masks("obs"))
    assert not grid.navigable[100, 103] and grid.obstacle[100, 103]
    # Counts, not Listing 10's overwrite: two more navigable views give 3 of 4 and win again,
    # and the last view alone does not decide.
    grid.update((100.0, 100.0), 0.0, 0.0, 0.0, *_masks("nav"))
    grid.update((100.0, 100.0), 0.0, 0.0, 0.0, *_masks("nav"))
    grid.update((100.0, 100.0), 0.0, 0.0, 0.0, *_masks("obs"))
    assert grid.navigable[100, 103]  # 3 of 5
    assert grid.nav[100, 103] == pytest.approx(3 * grid.obs[100, 103] / 2, rel=1e-3)


def test_glimpsed_sand_in_the_shadow_of_a_nearer_obstacle_is_unknown_to_the_search():
    """The flat-ground projection puts a boulder's face on the ground behind it: on
    generate(11), seed 0, a passage between boulders got thousands of obstacle votes that way and
    was taken for known wall; the sixth sample and 436 m^2 behind it were never found (issue
    #16). Obstacle pixels more than shadow_margin m beyond the nearest obstacle pixel of their
    bearing are counted in obs_shadowed as well; sand glimpsed there is known by the plain rule
    (exploring is unchanged), not with shadows (the search for a missing sample). A wall's
    interior, in shadow too but with no sand votes, stays known; no shadows with margin inf."""
    def frame(grid, sand_behind: bool):
        gx, gy, dist = grid.projection.ground()
        px = grid.projection.pixels
        flat = np.zeros(perception.FOV_MASK.size, np.uint8)
        nav, face = flat.copy(), flat.copy()
        nav[px[gx < 3.0]] = 1  # floor up to 3 m
        face[px[(gx >= 3.0) & (gx < 7.0)]] = 1  # a boulder at 3 m, its face beyond
        if sand_behind:  # sand glimpsed past it (the passage), at 5-6 m, on some bearings
            glimpse = (gx >= 5.0) & (gx < 6.0) & (np.abs(gy) < 0.2)
            nav[px[glimpse]], face[px[glimpse]] = 1, 0
        shape = perception.FOV_MASK.shape
        return nav.reshape(shape), face.reshape(shape), flat.reshape(shape)

    shaded, plain, wall = _grid(shadow_margin=1.0), _grid(shadow_margin=math.inf), _grid()
    for _ in range(12):
        for grid, sand in ((shaded, True), (plain, True), (wall, False)):
            grid.update((100.0, 100.0), 0.0, 0.0, 0.0, *frame(grid, sand))
    assert shaded.obs[100, 103] > 0 and shaded.obs_shadowed[100, 103] == 0  # the foot, in view
    assert shaded.obs_shadowed[100, 105] == shaded.obs[100, 105] > 0  # the face, as ground
    assert np.array_equal(shaded.obs, plain.obs) and np.array_equal(shaded.nav, plain.nav)
    assert not plain.obs_shadowed.any()
    assert shaded.nav[100, 105] >= shaded.glimpse_pixels and not shaded.navigable[100, 105]
    assert shaded.known(glimpse=False)[100, 105]
    assert plain.known(glimpse=False, shadows=True)[100, 105]
    assert not shaded.known(glimpse=False, shadows=True)[100, 105]  # sand in a shadow
    assert wall.known(shadows=True)[100, 105]  # shadow, no sand: a wall's interior


def test_the_ground_just_behind_a_boulders_foot_is_not_in_plain_view():
    """A sample in a notch right behind a boulder was never seen yet counted as in plain view:
    on generate(5151), seed 6, its cell had 572 plain-view pixels, all from the boulder's face
    that the flat-ground projection lays on the ground behind the foot, within the 1 m shadow
    margin, so the search never took the notch for a pocket and came home with 5 of 6 (issue
    #16). Plain view (``seen_clear``) stops ``clear_margin`` m past the nearest obstacle pixel
    of a bearing: the foot is in view, the face behind it is not."""
    def frame(grid):
        gx, _, _ = grid.projection.ground()
        px = grid.projection.pixels
        flat = np.zeros(perception.FOV_MASK.size, np.uint8)
        nav, face = flat.copy(), flat.copy()
        nav[px[gx < 2.3]] = 1  # floor up to 2.3 m
        face[px[(gx >= 2.3) & (gx < 6.0)]] = 1  # a boulder's foot at 2.3 m, its face beyond
        shape = perception.FOV_MASK.shape
        return nav.reshape(shape), face.reshape(shape), flat.reshape(shape)

    assert _grid().clear_margin == _grid().shadow_margin == 1.0  # by default, the shadow's margin
    # 3 deg bearing bins: at 2.3 m, wider than the 0.1 m between these pixels, so every bin
    # holds a pixel of the foot
    margin, tight = _grid(shadow_bin=3.0), _grid(shadow_bin=3.0, clear_margin=0.3)
    for grid in (margin, tight):
        for _ in range(12):
            grid.update((100.0, 100.0), 0.0, 0.0, 0.0, *frame(grid))
    # the foot's cell (2-3 m: floor and foot) in plain view on both rules
    assert tight.seen_clear[100, 102] > 0 and margin.seen_clear[100, 102] > 0
    # 0.7-1.7 m past the foot: seen from close, in plain view only within the shadow's margin
    assert tight.seen_close[100, 103] == margin.seen_close[100, 103] > 0
    assert margin.seen_clear[100, 103] > 0 and tight.seen_clear[100, 103] == 0
    # the rest of the votes do not depend on it
    for name in ("seen", "seen_close", "nav", "obs", "obs_shadowed"):
        assert np.array_equal(getattr(margin, name), getattr(tight, name)), name


def test_a_sample_glimpsed_past_rock_range_is_a_far_sighting_not_a_rock():
    """generate(1013), seed 0 came home with 5 of 6: the camera showed the lost sample's gold
    in 75 frames from 7.4-11.5 m, never 3 pixels of it within ``rock_range`` (7 m), so it was
    never catalogued (issue #16). With ``far_range`` such a frame is a far sighting, kept apart
    from the rocks (its range is only good to a few metres); without it, nothing. A sample
    within ``rock_range`` is a rock, not a far sighting."""
    def frame(point: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        nav = (perception.FOV_MASK > 0).astype(np.uint8)
        rock = np.zeros_like(nav)
        row, col = _topdown_pixel(point)
        rock[row - 1:row + 2, col - 1:col + 2] = 1  # a few pixels: a sample's foot and face
        return nav, np.zeros_like(nav), rock

    off, on = mapping.EvidenceGrid(), mapping.EvidenceGrid(far_range=14.0)
    for grid in (off, on):
        grid.update((100.0, 100.0), 0.0, 0.0, 0.0, *frame((10.0, 1.0)), tick=3)
    assert not off.rocks.rocks and not off.far_rocks.rocks
    assert not on.rocks.rocks and len(on.far_rocks.rocks) == 1
    far = on.far_rocks.rocks[0]
    assert far.distance(110.0, 101.0) < 0.7 and 9.0 < far.last_range < 10.5
    near = mapping.EvidenceGrid(far_range=14.0)
    near.update((100.0, 100.0), 0.0, 0.0, 0.0, *frame((5.0, 1.0)), tick=3)
    assert len(near.rocks.rocks) == 1 and not near.far_rocks.rocks
    # the votes do not depend on it
    for name in ("seen", "seen_near", "nav", "obs", "obs_shadowed", "seen_clear"):
        assert np.array_equal(getattr(off, name), getattr(on, name)), name


def test_the_reported_map_takes_wall_foot_sand_that_planning_keeps_clear_of():
    """A cell with 1 navigable view in 3 (sand half in a wall's shade): navigable on the world
    map reported and scored (map_ratio 0.25), not for planning (nav_ratio 0.4)."""
    grid = _grid()
    grid.update((100.0, 100.0), 0.0, 0.0, 0.0, *_masks("nav"))
    for _ in range(2):
        grid.update((100.0, 100.0), 0.0, 0.0, 0.0, *_masks("obs"))
    assert not grid.navigable[100, 103] and grid.obstacle[100, 103]
    worldmap = np.zeros((WORLD_SIZE, WORLD_SIZE, 3), np.float32)
    grid.write_worldmap(worldmap)
    assert worldmap[100, 103, 2] == 255 and worldmap[100, 103, 0] == 0
    for _ in range(5):  # 1 in 8 (in every sub-cell too): an obstacle on both
        grid.update((100.0, 100.0), 0.0, 0.0, 0.0, *_masks("obs"))
    grid.write_worldmap(worldmap)
    assert worldmap[100, 103, 2] == 0 and worldmap[100, 103, 0] == 255


def test_the_reported_map_takes_a_cell_half_sand_beside_a_thin_wall():
    """A cell whose far half lies in the dark sand at a thin wall's foot (seen as obstacle):
    10 % of its votes navigable, under map_ratio. Two of its half-metre sub-cells mostly sand
    make it navigable on the world map (half the cell is floor); one does not."""
    grid = _grid()
    worldmap = np.zeros((WORLD_SIZE, WORLD_SIZE, 3), np.float32)
    grid.nav[100, 103], grid.obs[100, 103] = 100, 900
    grid.half_nav[200, 206], grid.half_obs[200, 206] = 50, 100  # the near half: sand
    grid.half_obs[200:202, 207] = 350  # the far half: the dark foot
    grid.write_worldmap(worldmap)
    assert worldmap[100, 103, 2] == 0 and worldmap[100, 103, 0] == 255  # one sub-cell of four
    grid.half_nav[201, 206], grid.half_obs[201, 206] = 50, 100
    grid.write_worldmap(worldmap)
    assert worldmap[100, 103, 2] == 255 and worldmap[100, 103, 0] == 0
    assert not grid.navigable[100, 103] and not grid.navigable_loose[100, 103]  # planning: no
    grid.half_obs[201, 206] = 300  # 14 % sand: under half_ratio
    grid.write_worldmap(worldmap)
    assert worldmap[100, 103, 2] == 0


def test_known_from_7_m_but_glimpsed_sand_only_from_close():
    """A plain wall (obstacle votes only) seen from within near_range (7 m) is known; a cell
    with some sand votes, too few to decide it navigable (a side passage seen past a bend; on the
    default world, seed 1, one led to a sample), is known only once seen from within 4 m."""
    grid = _grid()
    assert grid.near_range == 7.0 and grid.close_range == 4.0
    grid.seen_near[10, 10:13] = 500  # all three seen from 5-7 m, none from close
    grid.obs[10, 10:13] = 500
    grid.nav[10, 11] = 40  # sand glimpsed: 40 of 540 votes, not navigable
    grid.nav[10, 12] = 1000  # enough sand: navigable
    assert not grid.navigable[10, 11] and grid.navigable[10, 12]
    known = grid.known()
    assert known[10, 10] and not known[10, 11] and known[10, 12]
    grid.seen_close[10, 11] = 60  # looked at from close: nothing more to learn
    assert grid.known()[10, 11]
    assert not grid.known()[20, 20]  # never seen


def test_evidence_grid_rejects_tilted_frames():
    grid = _grid(max_tilt=1.0)
    nav, obs, rock = _masks("nav")
    assert not grid.update((100.0, 100.0), 0.0, 1.5, 0.0, nav, obs, rock)
    assert not grid.update((100.0, 100.0), 0.0, 0.0, 358.0, nav, obs, rock)
    assert grid.nav.sum() == 0 and grid.frames_rejected == 2
    assert grid.update((100.0, 100.0), 0.0, 359.5, 0.3, nav, obs, rock)


def test_evidence_grid_maps_the_pitch_of_hard_acceleration():
    """Throttle 3 from rest pitches the body 3-4 deg on flat ground (issue #16): those frames
    vote, out to tilt_range / tilt m; 5 deg (a wall foot climbed) does not."""
    grid = mapping.EvidenceGrid()
    nav, obs, rock = _masks("nav")
    assert grid.update((100.0, 100.0), 0.0, 3.5, 0.0, nav, obs, rock)
    assert grid.navigable[100, 102]
    assert not grid.update((100.0, 100.0), 0.0, 5.0, 0.0, nav, obs, rock)
    assert grid.frames_rejected == 1


def test_evidence_grid_range_gate_and_tilt_range():
    grid = _grid(max_range=5.0, tilt_range=1e9)
    nav, obs, rock = _masks("nav")
    grid.update((100.0, 100.0), 0.0, 0.0, 0.0, nav, obs, rock)
    assert grid.navigable[100, 103] and grid.nav[100, 107] == 0  # 7 m ahead: out of range
    # Tilted, the usable range shrinks: tilt_range / tilt = 2 m at 1 degree.
    grid = _grid(max_range=5.0, tilt_range=2.0, max_tilt=2.0)
    grid.update((100.0, 100.0), 0.0, 1.0, 0.0, nav, obs, rock)
    assert grid.nav[100, 101] > 0 and grid.nav[100, 103] == 0


def test_far_obstacle_pixels_weigh_less():
    grid = _grid(obstacle_range=4.0)
    nav, obs, rock = _masks("obs")
    grid.update((100.0, 100.0), 0.0, 0.0, 0.0, nav, obs, rock)
    near, far = grid.obs[100, 102], grid.obs[100, 108]
    assert near > 50 and 0 < far < 0.4 * near


def test_rocks_from_the_rock_mask_merge_and_write_to_the_worldmap():
    grid = _grid()
    nav, obs, _ = _masks("nav")
    rock = np.zeros_like(nav)
    # a rock 3 m ahead, 1 m to the left: rover-frame pixel x = 30, y = 10
    row, col = perception.IMAGE_HEIGHT - 30, perception.IMAGE_WIDTH // 2 - 10
    rock[row - 2:row + 1, col - 1:col + 2] = 1
    for tick in range(2):
        grid.update((50.0, 60.0), 90.0, 0.0, 0.0, nav, obs, rock, tick)
    assert len(grid.rocks.rocks) == 1
    r = grid.rocks.rocks[0]
    # yaw 90: forward is +y, left is -x
    assert r.sightings == 2 and abs(r.x - 49.0) < 0.4 and abs(r.y - 63.1) < 0.4
    worldmap = np.zeros((WORLD_SIZE, WORLD_SIZE, 3), np.float32)
    grid.write_worldmap(worldmap)
    assert worldmap[63, 48:50, 1].max() == 255 and worldmap[:, :, 2].max() == 255
    assert worldmap[:, :, 2].dtype == np.float32


def test_rocks_are_placed_with_the_true_camera_geometry():
    grid = mapping.EvidenceGrid()
    nav, obs, _ = _masks("nav")
    rock = np.zeros_like(nav)
    row, col = _topdown_pixel((4.0, 1.0), pitch=0.6)  # the rock's foot, 4 m ahead, 1 m left
    rock[row - 1:row + 1, col - 1:col + 2] = 1
    for tick in range(2):
        grid.update((50.0, 60.0), 90.0, 0.6, 0.0, nav, obs, rock, tick)
    r = grid.rocks.rocks[0]
    assert abs(r.x - 49.0) < 0.3 and abs(r.y - 64.1) < 0.3  # yaw 90: forward +y, left -x


@requires_udacity
def test_real_frames_replay_reaches_the_bar():
    """Issue #7: >= 95 % fidelity at >= 14 % mapped on Udacity's real test_dataset."""
    import replay
    from supporting_functions import load_ground_truth

    truth = load_ground_truth(UDACITY / "calibration_images" / "map_bw.png")
    samples = replay.load_samples(UDACITY / "spawn_points.json")
    report, _ = replay.replay(UDACITY / "test_dataset", truth, samples, progress=False,
                              autopilot="explorer")
    assert report["fidelity_percent"] >= 95.0
    assert report["mapped_percent"] >= 14.0
    assert report["rocks_located"] >= 1


# --------------------------------------------------------------------------- planning
def _corridor() -> np.ndarray:
    nav = np.zeros((20, 30), bool)
    nav[2:8, 2:28] = True
    nav[8:18, 20:26] = True
    return nav


def test_cost_grid_clearance_and_impassable():
    grid = planning.cost_grid(_corridor())
    assert np.isinf(grid.cost[0, 0]) and np.isinf(grid.cost[10, 5])
    assert grid.clearance[2, 10] == 1 and grid.clearance[4, 10] == 3
    assert grid.cost[2, 10] > grid.cost[4, 10] == 1.0


def test_planner_finds_a_path_and_reports_none_without_one():
    nav = _corridor()
    planner = planning.PathPlanner()
    planner.plan(planning.cost_grid(nav), (3, 4))
    path = planner.path_to((22, 16))
    assert path is not None and np.allclose(path[0], (3.5, 4.5)) and np.allclose(path[-1], (22.5, 16.5))
    cells = path.astype(int)
    assert nav[cells[:, 1], cells[:, 0]].all()
    # Cut the branch off: no path.
    nav[9, :] = False
    planner.plan(planning.cost_grid(nav), (3, 4))
    assert planner.path_to((22, 16)) is None and math.isinf(planner.cost_to((22, 16)))


def test_planner_keeps_to_the_middle():
    nav = np.zeros((12, 40), bool)
    nav[1:11, 1:39] = True
    planner = planning.PathPlanner()
    planner.plan(planning.cost_grid(nav), (3, 2))
    path = planner.path_to((36, 2))  # both ends near the lower wall
    assert path[:, 1].max() > 3.5  # it swings away from the wall on the way


def test_frontier_extraction_and_choice():
    nav = _corridor()
    known = np.ones_like(nav)
    known[14:20, 18:28] = False  # the branch's end is unexplored
    known[0:10, 0:2] = False  # a tiny unknown patch by the start
    grid = planning.cost_grid(nav)
    cells = planning.frontier_cells(grid.free, known)
    assert cells[13, 22] and cells[2, 2] and not cells[5, 10]
    costs = planning.PathPlanner().plan(grid, (10, 4))
    fronts = planning.frontier_clusters(cells, costs, gain_weight=1.0)
    assert len(fronts) == 2
    assert fronts[0].size > fronts[1].size  # the big far one wins on gain
    assert nav[fronts[0].goal[1], fronts[0].goal[0]]
    # Exhausted cells are left out; an unreachable cluster is not offered.
    none = planning.frontier_clusters(cells, np.full(nav.shape, np.inf))
    assert none == []


def test_line_of_sight_and_a_rock_cell_with_a_clear_view():
    blocks = np.zeros((20, 20), bool)
    blocks[8:12, 10] = True  # a boulder between (5, 10) and the rock at (14.5, 10.5)
    ok = planning.line_of_sight(np.array([5.5, 14.5]), np.array([10.5, 5.5]), 14.5, 10.5, blocks)
    assert list(ok) == [False, True]
    # the last metre (the rock's own cell) may be mixed
    blocks[10, 14] = True
    assert planning.line_of_sight(np.array([14.5]), np.array([5.5]), 14.5, 10.5, blocks, slack=1.0)[0]
    # A wall just west of the rock: the cheapest cell near it (west of the wall) has no view.
    blocks = np.zeros((20, 20), bool)
    blocks[6:15, 12] = True
    free = ~blocks
    free[10, 14] = False  # the rock's cell
    planner = planning.PathPlanner()
    planner.plan(planning.cost_grid(free), (5, 10))

    def view(cell):
        return planning.line_of_sight(np.array([cell[0] + 0.5]), np.array([cell[1] + 0.5]),
                                      14.5, 10.5, blocks, 1.0)[0]

    plain = planner.best_cell_near(14.5, 10.5, 5.0, free)
    seen = planner.best_cell_near(14.5, 10.5, 5.0, free, sight=blocks, sight_slack=1.0)
    assert plain[0] < 12 and not view(plain)
    assert seen is not None and view(seen)


def test_path_blocked():
    path = np.array([[1.5, 1.5], [2.5, 1.5], [3.5, 1.5]])
    free = np.ones((4, 5), bool)
    assert not planning.path_blocked(path, free)
    free[1, 3] = False
    assert planning.path_blocked(path, free)


# --------------------------------------------------------------------------- control
def test_steer_for_curvature_accounts_for_the_speed_dependent_wheel_angle():
    assert control.wheel_gain(0.0) == pytest.approx(1.0)
    assert control.wheel_gain(5.0) == pytest.approx(1 / 3)
    slow, fast = control.steer_for_curvature(0.1, 0.0), control.steer_for_curvature(0.1, 4.0)
    assert 0 < slow < fast <= 15.0
    assert control.steer_for_curvature(-10.0, 2.0) == -15.0


def test_pure_pursuit_steers_towards_the_path_and_turns_in_place_when_behind():
    path = np.array([[x, 5.0] for x in np.arange(0, 20, 0.5)])
    pp = PurePursuit()
    cmd = pp.command((0.0, 4.3, 0.0), 1.0, path)  # path is to the left
    assert cmd.steer > 0 and not cmd.turning_in_place and -15 <= cmd.steer <= 15
    pp.reset()
    cmd = pp.command((0.0, 5.0, 180.0), 0.0, path)  # facing away, stopped
    assert cmd.turning_in_place and cmd.throttle == 0 and cmd.brake == 0 and abs(cmd.steer) == 15
    pp.reset()
    cmd = pp.command((0.0, 5.0, 180.0), 2.0, path)  # facing away at speed: brake first
    assert cmd.brake > 0 and cmd.throttle == 0


def test_pure_pursuit_accelerates_with_more_than_throttle_1():
    """Unity does not clamp the throttle: from rest on a long straight path the follower asks
    for more than 1 (up to throttle_max), and nearly none once at its target speed."""
    path = np.array([[x, 0.0] for x in np.arange(0, 40, 0.5)])
    pp = PurePursuit()
    start = pp.command((0.0, 0.0, 0.0), 0.0, path)
    assert 1.0 < start.throttle <= pp.throttle_max and start.brake == 0
    pp.reset()
    cruising = pp.command((5.0, 0.0, 0.0), pp.max_speed, path)
    assert cruising.throttle < 0.5 and cruising.brake == 0


def test_pure_pursuit_brakes_before_the_end_of_the_path():
    path = np.array([[x, 0.0] for x in np.arange(0, 6, 0.5)])
    pp = PurePursuit()
    far = pp.target_speed(0.0, 5.0, 20.0, (math.inf, 0.0))
    near = pp.target_speed(0.0, 5.0, 0.5, (math.inf, 0.0))
    turn = pp.target_speed(0.0, 5.0, 20.0, (1.0, 90.0))
    assert far > turn and far > near and near <= math.sqrt(2 * pp.decel * 0.5) + 0.2 + 1e-9
    cmd = pp.command((5.0, 0.0, 0.0), 2.5, path)
    assert cmd.brake > 0 and cmd.throttle == 0


def test_control_demo_follows_an_l_path(capsys):
    control.main()
    assert "arrived" in capsys.readouterr().out


# --------------------------------------------------------------------------- recovery
def test_stuck_detector_uses_the_pose_not_the_speed():
    det = recovery.StuckDetector(window=10, min_progress=0.3, min_turn=10.0)
    assert not any(det.update((5.0, 5.0, 0.0), True) for _ in range(9))
    assert det.update((5.0, 5.0, 0.0), True)
    det.reset()
    assert not any(det.update((5.0 + 0.1 * i, 5.0, 0.0), True) for i in range(20))  # moving
    det.reset()
    assert not any(det.update((5.0, 5.0, 3.0 * i), True) for i in range(20))  # turning in place
    det.reset()
    assert not any(det.update((5.0, 5.0, 0.0), False) for _ in range(20))  # stopped on purpose


def test_recovery_escalates_reverse_turn_mark_abandon():
    rec = recovery.Recovery(fps=10, reverse_s=1.0, turn_s=1.0)
    pose = (10.0, 10.0, 0.0)
    names = []
    tick = 0
    for _ in range(4):
        names.append(rec.start(tick, pose, wanted_steer=5.0))
        cmd = rec.command(tick)
        if names[-1] == "reverse":
            assert cmd.throttle < 0 and cmd.steer == -15  # back up, wheels turned away
        if names[-1] == "turn":
            assert cmd.throttle == 0 and cmd.brake == 0 and cmd.steer == 15  # in place
        while rec.command(tick) is not None:
            tick += 1
    assert names == ["reverse", "turn", "mark", "abandon"]
    # After giving up, the ladder starts again with the sides swapped (a wedged rover).
    rec.restart()
    assert rec.start(tick, pose, wanted_steer=5.0) == "reverse" and rec.command(tick).steer == 15
    while rec.command(tick) is not None:
        tick += 1
    assert rec.start(tick, pose, wanted_steer=5.0) == "turn" and rec.command(tick).steer == -15
    while rec.command(tick) is not None:
        tick += 1
    rec.progress((13.0, 10.0, 0.0))
    assert rec.level == 0 and rec.cycle == 0  # progress resets the ladder


def test_cells_ahead_are_in_front():
    cells = recovery.cells_ahead((10.5, 10.5, 90.0))
    ys = [c[1] for c in cells]
    assert min(ys) >= 10 and max(ys) <= 12 and (10, 11) in cells


def test_stuck_autopilot_marks_blocking_cells_and_abandons_its_rock():
    pilot = _pilot()
    pilot.mode = "approach"
    pilot.target_rock = pilot.grid.rocks.add(20.0, 10.0, 0)
    pose = (10.5, 10.5, 0.0)
    steps = [pilot._stuck(100 + 200 * i, pose) for i in range(4)]
    assert pilot.recovery.history == ["reverse", "turn", "mark", "abandon"]
    assert steps[0].throttle < 0
    assert pilot.blocked_until[10, 11] > 100  # the cell ahead
    assert pilot.blocked_until[10, 10] < 0  # never the rover's own cell
    assert pilot.grid.rocks.rocks[0].state == "abandoned" and pilot.mode == "explore"


# --------------------------------------------------------------------------- decisions
def _pilot(**options) -> ExplorerAutopilot:
    truth = np.zeros((WORLD_SIZE, WORLD_SIZE, 3), np.uint8)
    pilot = ExplorerAutopilot.create(truth, **options)
    pilot.rover.pos, pilot.rover.yaw, pilot.rover.vel = (10.5, 10.5), 0.0, 0.0
    pilot.start_pose = (10.5, 10.5, 0.0)
    return pilot


def test_frame_clock_counts_frames_not_telemetries():
    clock = FrameClock(chains=3)
    ticks = 0
    for _frame in range(10):  # 10 moving frames, 3 chains each
        ticks += clock.update(True)
        ticks += clock.update(False)
        ticks += clock.update(False)
    assert ticks == 10 and clock.chains == 3
    for _ in range(30):  # standing still: identical frames, 3 telemetries each
        ticks += clock.update(False)
    assert ticks == 20
    one = FrameClock(chains=3)
    for _ in range(40):  # one chain: every telemetry is a new frame
        one.update(True)
    assert one.tick == 39 and one.chains == 1


def test_frame_clock_when_slow_answers_give_moving_frames_fewer_telemetries():
    """On Unity's clock a slow autopilot's moving frames get 1, 2 or 3 telemetries, but standing
    still its repeats are answered at once and every chain sends each identical frame (at most
    one telemetry per chain per frame): 60 of them are 20 frames. Counting repeats by the
    median run (2 here), as before, made 30 (issue #16: the clock ran fast at --speed 4)."""
    clock = FrameClock(chains=3)
    for i in range(60):  # moving frames, 1, 2, 3, 1, 2, 3, ... telemetries each
        clock.update(True)
        for _ in range(i % 3):
            clock.update(False)
    assert clock.tick == 59 and clock.chains == 3
    t0 = clock.tick
    for _ in range(60):
        clock.update(False)
    assert clock.tick - t0 == 20
    assert clock.ticks_from == {"new": 59, "repeats": 20}


def test_pickup_only_when_near_and_stopped_and_not_picking_up():
    pilot = _pilot()
    pilot.rover.near_sample, pilot.rover.vel = True, 1.0
    cmd, pickup = pilot._decide(10, (10.5, 10.5, 0.0))
    assert not pickup and cmd.brake > 0 and cmd.throttle == 0  # moving: brake first
    pilot.rover.vel = 0.0
    cmd, pickup = pilot._decide(11, (10.5, 10.5, 0.0))
    assert pickup and pilot.mode == "pickup"
    cmd, pickup = pilot._decide(12, (10.5, 10.5, 0.0))
    assert not pickup  # not again at once
    pilot.rover.picking_up = True
    cmd, pickup = pilot._decide(20, (10.5, 10.5, 0.0))
    assert not pickup and cmd.throttle == 0
    pilot.rover.near_sample = False
    cmd, pickup = pilot._decide(30, (10.5, 10.5, 0.0))
    assert not pickup


def test_pickup_done_marks_the_rock_collected():
    pilot = _pilot()
    rock = pilot.grid.rocks.add(11.3, 10.5, 0)
    twin = pilot.grid.rocks.add(14.0, 10.5, 0)  # a second, offset estimate of the same rock
    assert twin is not rock
    pilot.target_rock, pilot.mode = rock, "approach"
    pilot.rover.picking_up = True
    pilot._decide(1, (10.5, 10.5, 0.0))
    pilot.rover.picking_up = False
    pilot._decide(2, (10.5, 10.5, 0.0))
    assert rock.state == "collected" and twin.state == "collected" and pilot.mode == "explore"


def test_goes_home_when_no_frontier_is_left_and_completes_there():
    pilot = _pilot()
    pilot.rover.sample_count = 0
    # A fully known little room around the start: navigable and seen from near.
    pilot.grid.nav[5:16, 5:16] = 1000
    pilot.grid.seen_near[:, :] = 1000
    pilot.grid._navigable = pilot.grid._obstacle = None
    pilot._plan(5, (12.5, 10.5, 0.0))
    assert pilot.mode == "home" and pilot.frontiers_exhausted
    assert pilot.go_home_reason.startswith("all samples collected")
    pilot.rover.pos = (10.9, 10.4)
    cmd, _ = pilot._decide(40, (10.9, 10.4, 0.0))
    assert pilot.completed and pilot.completed_at == pytest.approx(pilot.sim_time)
    assert cmd.brake > 0
    summary = pilot.summary()
    assert summary["completed"] and summary["returned_home"] and summary["distance_to_start"] < 3


def test_a_second_round_looks_closer_at_glimpsed_sand_that_pays_for_its_trip():
    """With every sample in, the first round takes every cell seen from 7 m for known; once
    its frontiers run out, glimpsed sand (a side passage seen past a bend) is unknown again: a
    glimpsed passage with 25 m^2 or more behind its mouth is visited, a glimpsed nook is not
    (the rover goes home). With a sample missing, glimpsed sand is unknown from the start and
    the nook is visited (a sample may lie there)."""
    def room(samples_left: int, rows: int) -> ExplorerAutopilot:
        pilot = _pilot()
        pilot.rover.sample_count = samples_left
        g = pilot.grid
        g.nav[5:16, 5:14] = 1000
        g.seen_near[:, :] = 1000  # all seen from within 7 m: nothing unknown in round 1
        g.nav[5:5 + rows, 14:18], g.obs[5:5 + rows, 14:18] = 40, 500  # sand glimpsed east
        g._navigable = g._navigable_loose = g._obstacle = None
        return pilot

    def cells(pilot):
        return planning.frontier_cells(pilot._grid_costs.free, pilot.grid.known(glimpse=False))

    passage = room(0, rows=11)
    assert not passage.grid.known()[8, 15] and passage.grid.known(glimpse=False)[8, 15]
    passage._plan(5, (10.5, 10.5, 0.0))
    assert not cells(passage).any()  # round 1: no frontier
    assert passage.close_looks_at is not None and passage.mode == "explore"
    assert passage.goal is not None and passage.goal[0] == 13  # beside the glimpsed passage
    nook = room(0, rows=2)
    nook._plan(5, (10.5, 10.5, 0.0))
    assert nook.close_looks_at is not None and nook.mode == "home"
    missing = room(1, rows=2)
    missing._plan(5, (10.5, 10.5, 0.0))
    assert missing.close_looks_at is None  # no first round: the glimpse rule holds already
    assert missing.mode == "explore" and missing.goal is not None and missing.goal[0] == 13
    assert 4 <= missing.goal[1] <= 7  # next to the nook (rows 5-6)


def test_pays_first_round_skips_a_far_frontier_that_cannot_pay_for_its_trip():
    """``pays_first_round`` (off by default, issue #16): with every sample in, the first round
    too visits only frontiers that pay for their trip (``pays``). A corridor 31 m east ends at
    52 m^2 unseen: with ``area_per_metre`` 1.0 that does not pay (25 + 1.0 per unit of path
    cost, over 31 here), with 0.1 it does; a sample missing, it is visited whatever it pays."""
    def room(samples_left: int, **options) -> ExplorerAutopilot:
        pilot = _pilot(**options)
        pilot.rover.sample_count = samples_left
        g = pilot.grid
        g.nav[5:16, 5:14] = 1000  # a room around the start
        g.nav[9:12, 14:45] = 1000  # a corridor east, to x 44
        g.seen_near[:, :] = 1000
        g.seen_near[4:17, 45:49] = 0  # 52 cells unseen past its end
        g._navigable = g._navigable_loose = g._obstacle = None
        return pilot

    strict = dict(pays_first_round=True, area_per_metre=1.0)
    for samples_left, options in ((0, {}), (0, dict(area_per_metre=1.0)),
                                  (0, dict(pays_first_round=True)), (1, strict)):
        pilot = room(samples_left, **options)
        pilot._plan(5, (10.5, 10.5, 0.0))
        assert pilot.mode == "explore" and pilot.goal == (44, 10), (samples_left, options)
    pilot = room(0, **strict)
    pilot._plan(5, (10.5, 10.5, 0.0))
    assert pilot.mode == "home" and pilot.go_home_reason.startswith("all samples collected")


def test_goes_home_when_exploring_no_longer_grows_the_map_and_every_sample_is_in():
    def room(samples_left: int, nook_rows: int = 2) -> ExplorerAutopilot:
        pilot = _pilot(stale_after=20.0, stale_gain=0.01, stale_area=25, fps=30.0)
        pilot.rover.sample_count = samples_left
        pilot.grid.nav[5:16, 5:14] = 1000
        pilot.grid.seen_near[:, :] = 1000
        pilot.grid.seen_near[5:5 + nook_rows, 14:18] = 0  # a nook east of the room stays unseen
        pilot.grid._navigable = pilot.grid._obstacle = None
        return pilot

    def grow(pilot):
        pilot.grid.nav[4, 5:14] = 1000  # 9 new cells of 99: the map grew by more than 1 %
        pilot.grid._navigable = pilot.grid._obstacle = None

    pilot = room(0)
    pilot._plan(5, (10.5, 10.5, 0.0))
    assert pilot.mode == "explore" and pilot.goal is not None
    grow(pilot)
    pilot._plan(5 + 15 * 30, (10.5, 10.5, 0.0))
    pilot._plan(5 + 30 * 30, (10.5, 10.5, 0.0))  # 15 s since that gain: still exploring
    assert pilot.mode == "explore"
    pilot._plan(5 + 36 * 30, (10.5, 10.5, 0.0))  # 21 s without 1 % more map
    assert pilot.mode == "home" and "unchanged" in pilot.go_home_reason
    # A sample still out there: the rover keeps exploring (to find it), and the time spent
    # fetching it does not count once it is in.
    pilot = room(1)
    for t in (5, 5 + 30 * 30, 5 + 60 * 30):
        pilot._plan(t, (10.5, 10.5, 0.0))
    assert pilot.mode == "explore"
    pilot.rover.sample_count = 0
    pilot._plan(5 + 61 * 30, (10.5, 10.5, 0.0))
    assert pilot.mode == "explore"
    pilot._plan(5 + 82 * 30, (10.5, 10.5, 0.0))
    assert pilot.mode == "home"
    # A frontier with a large unseen area behind it (a whole side of the room): keep exploring.
    pilot = room(0, nook_rows=11)
    for t in (5, 5 + 30 * 30, 5 + 60 * 30):
        pilot._plan(t, (10.5, 10.5, 0.0))
    assert pilot.mode == "explore"


def test_searches_the_wall_feet_for_missing_samples_once_the_map_is_done():
    pilot = _pilot()
    pilot.rover.sample_count = 1  # one sample missing, none seen
    pilot.grid.nav[5:16, 5:16] = 1000  # a fully known room
    pilot.grid.seen_near[:, :] = 1000
    pilot.grid.seen_close[:, :] = 1000
    pilot.grid.seen_close[5:16, 15:17] = 0  # its east wall foot never looked at from close
    pilot.grid._navigable = pilot.grid._obstacle = None
    pilot._plan(5, (8.5, 10.5, 0.0))
    assert pilot.mode == "explore" and pilot.searching and pilot.path is not None
    assert pilot.goal[0] >= 14  # beside the east wall
    pilot.grid.seen_close[:, :] = 1000  # looked at: nothing left to search
    pilot._plan(6, (8.5, 10.5, 0.0))
    assert pilot.mode == "home" and pilot.go_home_reason == "no frontier left, searched"
    assert pilot.summary()["searched"]


def test_the_search_goes_first_to_sand_glimpsed_in_a_shadow_with_ground_unseen_behind():
    """generate(11), seed 0 (issue #16): a sample missing, the map explored, the wall feet
    searched for 220 s all over the map while the passage to the missing region lay behind
    boulders, its sand glimpsed in their shadow. The search goes there first, even past a
    nearer wall foot not yet looked at from close; sand in a shadow with nothing unseen behind
    it (a nook) is not worth it, and the wall feet are next."""
    def room(behind: bool) -> ExplorerAutopilot:
        pilot = _pilot()
        pilot.rover.sample_count = 1
        g = pilot.grid
        g.nav[5:16, 5:16] = 1000  # a fully known room
        g.seen_near[:, :] = g.seen_close[:, :] = 1000
        g.seen_close[5:16, 4] = 0  # its west wall foot, nearer, never looked at from close
        g.nav[9:12, 16], g.obs[9:12, 16] = 300, 3000  # east: sand glimpsed in a boulder's shadow
        g.obs_shadowed[9:12, 16] = 2900
        if behind:
            g.seen_near[2:30, 17:40] = 0  # and beyond it ground never seen
        g._navigable = g._navigable_loose = g._obstacle = None
        return pilot

    pilot = room(behind=True)
    pilot._plan(5, (7.5, 10.5, 0.0))
    assert pilot.mode == "explore" and pilot.searching and pilot.path is not None
    assert pilot.goal[0] == 15 and 8 <= pilot.goal[1] <= 12  # at the shadowed sand, east
    nook = room(behind=False)
    nook._plan(5, (7.5, 10.5, 0.0))
    assert nook.searching and nook.goal[0] <= 6  # the west wall foot


def test_walled_in_on_the_map_it_plans_out_through_the_cells_it_drove_through():
    """generate(777), seed 6 (issue #16): stuck by a wall at 173 s in a corner it had reached
    past cells decided obstacle, no frontier reachable on either map rule, the explorer took
    the map for explored, searched and went home at 199 s with 40 % mapped. Once the looser
    rule has nothing reachable either, plans pass through the cells driven through (the way
    it came), and the frontier beyond is explored."""
    def walled(trail: bool) -> ExplorerAutopilot:
        pilot = _pilot()
        pilot.rover.sample_count = 5
        g = pilot.grid
        g.nav[2:19, 2:41] = 1000  # open ground; beyond x = 40 nothing seen: a frontier
        g.seen_near[:, :41] = g.seen_close[:, :41] = g.seen_clear[:, :41] = 1000
        ring = np.zeros_like(g.nav, bool)
        ring[7:14, 7:14] = True
        ring[8:13, 8:13] = False  # a 5 x 5 room round the rover, its walls decided obstacle
        g.nav[ring], g.obs[ring] = 0, 1000
        g._navigable = g._navigable_loose = g._obstacle = None
        if trail:
            pilot.trail[10, 10:17] = True  # it came in from the east, through (13, 10)
        return pilot

    pose = (10.5, 10.5, 0.0)
    for trail in (True, False):
        pilot = walled(trail)
        for tick in range(5, 5 + 20 * 6, 6):  # back-offs, the looser rule, back-offs again
            pilot._plan(tick, pose)
            if pilot.goal is not None or pilot.mode == "home":
                break
        if trail:
            assert pilot.trail_plans == 1 and pilot.loose_plans == 1
            assert pilot.mode == "explore" and not pilot.searching and pilot.goal[0] >= 38
            assert (13, 10) in {(int(x), int(y)) for x, y in pilot.path}
        else:  # nothing to plan through: the map looks explored (the search finds no way out)
            assert pilot.trail_plans == 1 and pilot.goal is None


def test_with_every_sample_in_a_passage_behind_a_shadowed_mouth_is_explored_last():
    """generate(4567), seed 7 (issue #16) went home at 538 s with 94.0 % mapped: two narrow side
    passages unseen, their mouths "known" from the faces of the walls in front of them
    (obstacle votes from the shadow of nearer obstacles, over glimpsed sand). With every sample
    in and no frontier left, such shadowed sand is explored last when the unknown area behind
    it pays for the trip (``shadow_last``); off, or with nothing behind the mouth (a wall's
    foot), the rover goes home."""
    def room(shadow_last: bool, depth: int) -> ExplorerAutopilot:
        pilot = _pilot(shadow_last=shadow_last)
        pilot.rover.sample_count = 0
        g = pilot.grid
        g.nav[5:16, 5:30] = 1000  # a room, seen from close everywhere
        g.seen_near[:, :] = g.seen_close[:, :] = g.seen_clear[:, :] = 1000
        g.obs[16:40, 5:30] = 3000  # its north wall, seen
        g.obs[16:18, 10:13] = 1000  # the mouth: glimpsed sand under obstacle votes ...
        g.obs_shadowed[16:18, 10:13] = 900  # ... from the shadow of nearer obstacles
        g.nav[16:18, 10:13] = 100
        g.obs[18:18 + depth, 10:13] = 0  # beyond it, never seen: the passage
        g.seen_near[18:18 + depth, 10:13] = g.seen_close[18:18 + depth, 10:13] = 0
        g._navigable = g._navigable_loose = g._obstacle = None
        return pilot

    pose = (20.5, 10.5, 0.0)
    on = room(True, depth=15)
    assert on.grid.known()[16, 11] and not on.grid.known(shadows=True)[16, 11]
    on._plan(5, pose)
    assert on.close_looks_at is not None  # the second round began: no frontier left there
    assert on.mode == "explore" and on.shadow_plans == 1
    assert 9 <= on.goal[0] <= 13 and on.goal[1] == 15  # beside the mouth
    for pilot in (room(False, depth=15), room(True, depth=0)):
        pilot._plan(5, pose)
        assert pilot.mode == "home" and pilot.shadow_plans == 0
        assert pilot.go_home_reason == "all samples collected, no frontier left"


def test_a_pocket_close_by_in_explored_ground_is_looked_into_while_exploring():
    """``pocket_detour`` (off by default): with a sample missing, a pocket of glimpsed sand no
    frame showed in plain view (a notch at the north wall), beside a cell within
    ``pocket_detour`` of path cost and ``pocket_settled`` m or more from every frontier, is looked into before the frontier
    (generate(1013), seeds 0 and 3: the notch's sample otherwise waits for the search after the
    map is done, found at 745 s or never). Off, or with a frontier beside the pocket (the
    ground there still being explored), the frontier comes first."""
    def room(east: int, detour: float | None) -> ExplorerAutopilot:
        pilot = _pilot(pocket_detour=detour)
        pilot.rover.sample_count = 1
        g = pilot.grid
        g.nav[5:16, 5:east] = 1000  # known ground; beyond x = east, nothing seen: a frontier
        g.seen_near[:, :east] = g.seen_close[:, :east] = g.seen_clear[:, :east] = 1000
        g.obs[16:19, 9:12] = 3000  # north of it, the notch: obstacle votes, from shadows
        g.obs_shadowed[16:19, 9:12] = 2900
        g.seen_clear[16:19, 9:12] = 0  # seen from close, never in plain view
        g.nav[17, 10] = 30  # sand glimpsed at its back
        g._navigable = g._navigable_loose = g._obstacle = None
        return pilot

    pose = (10.5, 13.5, 0.0)  # 2 m from the notch's mouth, path cost 11 (cells by a wall cost more)
    on = room(east=40, detour=12.0)
    on._plan(5, pose)
    assert on.mode == "explore" and not on.searching and on.path is not None
    assert 9 <= on.goal[0] <= 11 and on.goal[1] == 15  # beside the notch
    assert on._pocket_look == (on.goal, (10.5, 17.5))
    off = room(east=40, detour=None)
    off._plan(5, pose)
    assert off.goal[0] >= 30  # the frontier at x = 39
    near = room(east=40, detour=10.0)  # the notch's mouth past pocket_detour: the frontier
    near._plan(5, pose)
    assert near.goal[0] >= 30
    unsettled = room(east=16, detour=12.0)  # the frontier (x = 15) within 6 m of the notch
    unsettled._plan(5, pose)
    assert unsettled.goal[0] == 15


def test_the_search_looks_into_a_pocket_of_sand_no_frame_showed_in_plain_view():
    """generate(1013), seeds 0, 5 and 7 (issue #16): a sample lost in a notch between two
    boulders at a wall foot, its cells seen from close only from the sides, past the boulders'
    faces (``seen_clear`` 0 there, ``seen_close`` thousands), so the wall-feet search passed
    it by. The search goes to the free cell beside such a pocket of glimpsed sand, before any
    wall foot, and on arrival turns to look into it. No sand glimpsed there (a boulder's
    interior), or the pocket sealed off by a foot seen in plain view (a wall's interior), and
    the search has nothing to look into: home."""
    def room(sand: float = 30.0, sealed: bool = False) -> ExplorerAutopilot:
        pilot = _pilot(fps=10.0)
        pilot.rover.sample_count = 1
        g = pilot.grid
        g.nav[5:16, 5:16] = 1000  # a fully known room
        g.seen_near[:, :] = g.seen_close[:, :] = g.seen_clear[:, :] = 1000
        g.obs[9:12, 16:19] = 3000  # east of it, the notch: obstacle votes, from shadows
        g.obs_shadowed[9:12, 16:19] = 2900
        g.seen_clear[9:12, 16 + sealed:19] = 0  # seen from close, never in plain view
        g.nav[10, 17] = sand  # sand glimpsed at its back
        g._navigable = g._navigable_loose = g._obstacle = None
        return pilot

    pilot = room()
    pilot._plan(5, (7.5, 10.5, 90.0))
    assert pilot.mode == "explore" and pilot.searching and pilot.path is not None
    assert pilot.goal[0] >= 14 and 8 <= pilot.goal[1] <= 12  # beside the notch
    assert pilot._pocket_look[0] == pilot.goal
    assert pilot._pocket_look[1] == (17.5, 10.5)  # the sand glimpsed at the notch's back
    goal = pilot.goal
    pilot.grid.seen_clear[10, 17] = 1000  # glanced at on the way: the goal is kept
    pilot._plan(6, (12.5, 10.5, 0.0))
    assert pilot.goal == goal and pilot.searching
    gx, gy = pilot.goal
    pilot.goal_since, pilot.last_plan = 5, 10 ** 9  # no replanning here
    pilot._decide(6, (gx + 0.5, gy + 0.5, 90.0))  # arrived heading north, the notch east
    assert pilot.look is not None and pilot.pocket_looks == 1
    assert abs(ground.wrap_degrees(pilot.look[0])) < 45.0  # to look east, into the notch
    assert pilot.summary()["pocket_looks"] == 1
    for bare in (room(sand=0.0), room(sealed=True)):
        bare._plan(5, (7.5, 10.5, 90.0))
        assert not bare._pocket_cells(bare._grid_costs)[1].any()
        assert bare.mode == "home" and bare.go_home_reason == "no frontier left, searched"


def test_pocket_view_looks_into_a_notch_from_where_the_camera_sees_its_sand():
    """``pocket_view`` (off by default, issue #16): generate(2718), seed 5 lost a sample in a
    notch that opens east, looked at from the cheapest cell beside it, 3.4 m south, where its
    side wall hid it. With ``pocket_view`` the look is from the reachable free cell that sees
    the most of the pocket's hidden sand 1.5-4 m away along a line through free cells; a
    boulder on that line hides it."""
    def room(boulder: bool = False, **options) -> ExplorerAutopilot:
        pilot = _pilot(fps=10.0, **options)
        pilot.rover.sample_count = 1
        g = pilot.grid
        g.nav[5:16, 5:16] = 1000  # a fully known room
        g.seen_near[:, :] = g.seen_close[:, :] = g.seen_clear[:, :] = 1000
        g.obs[5:16, 16:19] = 3000  # its east wall, seen in plain view...
        g.seen_clear[12, 16] = 0  # ...but for a notch one cell deep, never in plain view,
        g.nav[12, 16] = 30  # with sand glimpsed in it
        if boulder:  # a boulder west of the notch, all along the room's middle rows
            g.nav[10:15, 13], g.obs[10:15, 13] = 0, 3000
        g._navigable = g._navigable_loose = g._obstacle = None
        return pilot

    plain = room()
    plain._plan(5, (7.5, 6.5, 90.0))
    assert plain.searching and plain._pocket_look == (plain.goal, (16.5, 12.5))
    assert max(abs(plain.goal[0] - 16), abs(plain.goal[1] - 12)) == 1  # right beside it
    viewed = room(pocket_view=True)
    viewed._plan(5, (7.5, 6.5, 90.0))
    assert viewed.searching and viewed._pocket_look == (viewed.goal, (16.5, 12.5))
    gx, gy = viewed.goal
    assert 1.5 <= math.hypot(16 - gx, 12 - gy) <= 4.0
    assert viewed._grid_costs.free[gy, gx]

    def in_sight(pilot, x: int, y: int) -> bool:  # the notch from cell (x, y)
        blocks = ~(pilot._grid_costs.free | pilot._pocket_cells(pilot._grid_costs)[2])
        return bool(planning.line_of_sight(np.array([x + 0.5]), np.array([y + 0.5]),
                                           16.5, 12.5, blocks)[0])

    assert in_sight(viewed, gx, gy)
    hidden = room(boulder=True, pocket_view=True)
    hidden._plan(5, (7.5, 6.5, 90.0))
    hx, hy = hidden.goal
    assert hx > 13  # not from behind the boulder
    assert in_sight(hidden, hx, hy) and not in_sight(hidden, 12, 12)


def test_a_far_sighting_is_looked_at_from_close_then_done():
    """A far sighting (``EvidenceGrid.far_rocks``) while a sample is missing: the rover drives
    to a free cell within ``far_look`` - 1.5 m of it and faces it there (as into a pocket);
    once it has looked from within ``far_look`` m, or a rock is catalogued near it, it is done
    (the search of the wall feet goes on). While frontiers remain, one farther than
    ``far_detour`` of path cost waits."""
    def room(**options) -> ExplorerAutopilot:
        pilot = _pilot(fps=10.0, **options)
        pilot.rover.sample_count = 1
        g = pilot.grid
        g.nav[5:16, 5:26] = 1000  # a fully known room, 21 m east-west
        g.seen_near[:, :] = g.seen_close[:, :] = g.seen_clear[:, :] = 1000
        g._navigable = g._navigable_loose = g._obstacle = None
        g.far_rocks.add(24.0, 12.0, tick=0, distance=11.0)  # glimpsed at the room's east end
        return pilot

    pilot = room()
    pilot._plan(5, (7.5, 8.5, 0.0))
    far = pilot.grid.far_rocks.rocks[0]
    assert pilot._pocket_look == (pilot.goal, (far.x, far.y)) and pilot.far_trips == 1
    assert far.distance(pilot.goal[0] + 0.5, pilot.goal[1] + 0.5) <= pilot.far_look - 1.5
    assert not pilot.searching
    pilot._plan(10, (7.5, 8.5, 0.0))  # the same trip: not a second attempt
    assert far.attempts == 1 and pilot.far_trips == 1
    # arrived and facing it: done, and the search goes on without it
    gx, gy = pilot.goal
    pilot._plan(15, (gx + 0.5, gy + 0.5, math.degrees(math.atan2(far.y - gy - 0.5, far.x - gx - 0.5))))
    assert far.state == "abandoned"
    assert pilot._pocket_look is None or pilot._pocket_look[1] != (far.x, far.y)
    # a rock catalogued beside it explains it
    explained = room()
    explained.grid.rocks.add(22.5, 12.5, tick=0, distance=3.0)
    explained.grid.rocks.rocks[0].state = "collected"
    explained._plan(5, (7.5, 8.5, 0.0))
    assert explained.grid.far_rocks.rocks[0].state == "abandoned" and explained.far_trips == 0
    # while exploring, too far a detour waits
    waiting = room(far_detour=5.0)
    waiting.grid.seen_near[:, 40:] = 0  # unknown ground east of a passage: a frontier
    waiting.grid.nav[10:12, 26:40] = 1000
    waiting.grid._navigable = waiting.grid._navigable_loose = waiting.grid._obstacle = None
    waiting._plan(5, (7.5, 8.5, 0.0))
    assert waiting.far_trips == 0 and waiting.goal is not None and waiting.goal[0] >= 38
    assert waiting.grid.far_rocks.rocks[0].state == "pending"


def test_no_way_home_clears_the_blocked_marks_then_gets_as_close_as_the_map_allows():
    pilot = _pilot()
    pilot.start_pose = (30.5, 10.5, 0.0)
    pilot.grid.nav[5:16, 5:16] = 1000  # a room; the start lies 15 m east, beyond its wall
    pilot.grid.seen_near[:, :] = 1000
    pilot.grid._navigable = pilot.grid._obstacle = None
    pilot.mode = "home"
    pilot.blocked_until[:, 12] = 10 ** 6  # marks from getting unstuck, sealing the room's east part
    pilot._plan(5, (8.5, 10.5, 0.0))
    assert (pilot.blocked_until <= 5).all()  # the marks were cleared
    assert pilot.path is not None and pilot.goal == (15, 10)  # the room cell nearest the start
    assert np.allclose(pilot.path[-1], pilot.start_pose[:2])  # and then straight on


def test_no_way_home_on_the_map_goes_back_the_way_the_rover_came():
    """generate(6120), seed 1: the last sample lay in a nook the rover reached straight past
    cells decided obstacle; from there the map had no way home, and driving straight at the
    start ran it into the wall for the 200 s left. The cells it drove through are a way back."""
    def nook(trail: bool) -> ExplorerAutopilot:
        pilot = _pilot()
        g = pilot.grid
        g.nav[5:16, 5:16] = 1000  # a room with the start (10.5, 10.5) in it
        g.nav[8:13, 25:29] = 1000  # a nook 10 m east, walled off on the map
        g.seen_near[:, :] = 1000
        g.obs[:, 16:25] = 1000  # between them: decided obstacle
        g._navigable = g._navigable_loose = g._obstacle = None
        if trail:  # the rover drove in along row 10
            pilot.trail[10, 10:27] = True
        pilot.mode = "home"
        pilot._plan(5, (26.5, 10.5, 180.0))
        return pilot

    came = nook(trail=True)
    assert came.home_on_trail and came.path is not None
    assert np.allclose(came.path[-1], (10.5, 10.5))  # a path to the start itself...
    assert (np.abs(came.path[:, 1] - 10.5) < 1.0).all()  # ... back along the way in
    lost = nook(trail=False)  # no trail: as close as the map allows, then straight on
    assert lost.goal == (25, 10)


def test_the_trail_is_the_cells_the_rover_has_been_in():
    from autopilots import Frame

    pilot = _pilot()
    pilot.rover.pitch, pilot.rover.roll = 0.0, 0.0
    img = np.zeros((160, 320, 3), np.uint8)
    frame = Frame(("", img, b""), perception.segment(img))
    for x in (10.5, 11.2, 12.1):
        pilot.rover.pos = (x, 20.7)
        pilot.drive(None, frame)
    assert {(int(x), int(y)) for y, x in zip(*np.nonzero(pilot.trail))} == {(10, 20), (11, 20), (12, 20)}


def test_a_rover_walled_in_on_its_map_frees_the_cells_around_it():
    pilot = _pilot()
    pilot.start_pose = (10.5, 10.5, 0.0)
    pilot.grid.nav[5:16, 5:16] = 1000
    pilot.grid.seen_near[:, :] = 1000
    pilot.grid.obs[15:20, 15:20] = 1000  # it cut a corner: it stands on cells decided obstacle
    pilot.grid.nav[15:20, 15:20] = 0
    pilot.grid._navigable = pilot.grid._obstacle = None
    pilot.mode = "home"
    pilot._plan(5, (17.5, 17.5, 0.0))
    assert pilot.path is not None and np.allclose(pilot.path[-1], (10.5, 10.5))


def test_a_pocket_cut_off_on_the_map_plans_on_the_looser_rule_not_home():
    # generate(777) seed 2 went home at 596 s with 75 % mapped: the rover stood in a pocket
    # whose 3-cell passage north, driven through before, had fallen to 33-35 % navigable votes
    # (the planning rule needs 40 %), and a whole branch lay beyond it.
    def pocket(blocked: bool) -> ExplorerAutopilot:
        pilot = _pilot(loose_for=30.0, fps=30.0)
        pilot.rover.sample_count = 0
        g = pilot.grid
        g.seen_near[:, :] = 1000
        g.nav[5:12, 5:16] = 1000  # the pocket the rover stands in, fully seen
        g.nav[12:14, 9:12] = 340  # the passage: navigable by the map's rule, not the planner's
        g.obs[12:14, 9:12] = 660
        g.seen_close[12:14, 9:12] = 1000  # and looked at from close
        g.nav[14:24, 5:16] = 1000  # the region beyond, its north side still unseen
        g.seen_near[24:40, 0:30] = 0
        g._navigable = g._obstacle = None
        if blocked:  # and marks from getting unstuck at the pocket's other side
            pilot.blocked_until[8, 5:16] = 10 ** 6
        return pilot

    for blocked in (False, True):
        pilot = pocket(blocked)
        assert not pilot.grid.navigable[12:14, 9:12].any()
        assert pilot.grid.navigable_loose[12:14, 9:12].all()
        pilot.unreachable_plans = pilot.unreachable_patience  # backing off did not help
        pilot._plan(5, (10.5, 6.5, 90.0))
        assert pilot.mode == "explore" and pilot.loose_plans == 1
        assert pilot.path is not None and pilot.goal[1] >= 19  # through the passage, north
        assert (pilot.blocked_until <= 5).all()
        # the looser rule holds for loose_for s of plans, then the planner's rule is back
        pilot._plan(5 + 29 * 30, (10.5, 6.5, 90.0))
        assert pilot.mode == "explore" and pilot.loose_plans == 1 and pilot.path is not None
        assert pilot.summary()["loose_plans"] == 1
    # Nothing beyond the pocket: still out of reach on the looser rule, so home.
    pilot = pocket(False)
    pilot.grid.seen_near[:, :] = 1000
    pilot.unreachable_plans = pilot.unreachable_patience
    pilot._plan(5, (10.5, 6.5, 90.0))
    assert pilot.mode == "home"


def test_goes_home_at_the_time_budget():
    pilot = _pilot(time_budget=10.0, fps=30.0)
    pilot.clock.tick = 301
    pilot._decide(301, (20.0, 10.5, 0.0))
    assert pilot.mode == "home" and pilot.go_home_reason == "time budget"


def _corridor_pilot(**options) -> ExplorerAutopilot:
    """A pilot 35 m east of its start in a known corridor (y 9-13, x 5-60) whose east end has
    not been seen from near: a frontier is left."""
    pilot = _pilot(**options)
    pilot.rover.sample_count = 1
    pilot.grid.nav[9:14, 5:60] = 1000
    pilot.grid.seen_near[:, :] = 1000
    pilot.grid.seen_near[9:14, 52:60] = 0
    pilot.grid._navigable = pilot.grid._obstacle = None
    pilot.rover.pos = (45.5, 11.5)
    return pilot


def test_goes_home_when_the_trip_home_would_end_after_the_deadline():
    """Home by a deadline: the trip home is estimated at every plan from the path to the
    start, and the rover leaves once it would no longer be home by ``home_by``."""
    pilot = _corridor_pilot(home_by=100.0, fps=30.0)
    pose = (45.5, 11.5, 0.0)
    pilot._plan(5, pose)
    assert pilot.mode == "explore" and pilot.path is not None
    # far from the budget the path's cost (weighted metres) bounds the trip: no path traced
    cost = pilot.planner.cost_to((10, 10))
    assert pilot.home_path_m == cost >= 35.0
    assert pilot.home_eta == pytest.approx(cost / pilot.home_speed + pilot.home_margin)
    pilot.clock.tick = 85 * 30  # near it, the path home is traced: 35 m of corridor
    pilot._plan(pilot.clock.tick, pose)
    assert 34.5 <= pilot.home_path_m <= 36.5 and pilot.home_path_m <= cost
    assert pilot.home_eta == pytest.approx(pilot.home_path_m / pilot.home_speed + pilot.home_margin)
    leave = pilot.home_by - pilot.home_eta  # s
    pilot.clock.tick = int((leave - 1.0) * 30)
    pilot._decide(pilot.clock.tick, pose)
    assert pilot.mode == "explore"
    pilot.clock.tick = int((leave + 0.1) * 30) + 1
    pilot._decide(pilot.clock.tick, pose)
    assert pilot.mode == "home" and pilot.go_home_reason.startswith("home due")
    assert pilot.went_home_at == pytest.approx(pilot.sim_time)
    summary = pilot.summary()
    assert summary["went_home_at"] < pilot.home_by
    assert summary["home_eta_at_leaving"] == pytest.approx(pilot.home_eta, abs=0.01)


def test_a_rock_is_approached_only_while_its_trip_and_pickup_fit_before_home():
    pilot = _corridor_pilot(home_by=100.0, fps=30.0)
    rock = pilot.grid.rocks.add(49.5, 11.5, 0, distance=2.0)  # 4 m ahead
    rock.sightings = 3
    pose = (45.5, 11.5, 0.0)
    pilot._plan(5, pose)
    assert pilot.mode == "approach" and pilot.target_rock is rock
    assert 0.0 < pilot._rock_eta < 5.0
    need = pilot.home_eta + pilot._rock_eta + pilot.pickup_seconds
    pilot.clock.tick = int((pilot.home_by - need - 1.0) * 30)  # it still fits
    pilot.approach_since = pilot.clock.tick  # (not the approach's timeout)
    pilot._decide(pilot.clock.tick, pose)
    assert pilot.mode == "approach" and pilot.target_rock is rock
    pilot.clock.tick = int((pilot.home_by - need + 1.0) * 30)  # it no longer does
    pilot.approach_since = pilot.clock.tick
    pilot._decide(pilot.clock.tick, pose)
    assert pilot.mode == "home" and pilot.target_rock is None
    assert pilot.went_home_at < pilot.home_by - pilot.home_eta  # earlier than exploring


def test_a_rock_seen_once_is_approached_but_not_retried_unless_seen_again():
    """A rock at the edge of the view is often in one frame only (World.generate(6) with one
    sample 7 m off the start's heading, throttle 3): it is approached at once; given up, it is
    tried again only once a second sighting confirms it."""
    pilot = _corridor_pilot(fps=30.0)
    rock = pilot.grid.rocks.add(49.5, 11.5, 0, distance=6.9)  # 4 m ahead, seen once
    assert rock.sightings == 1
    pose = (45.5, 11.5, 0.0)
    pilot._plan(5, pose)
    assert pilot.mode == "approach" and pilot.target_rock is rock
    rock.state, rock.attempts = "abandoned", 1
    assert not [r for r in pilot.grid.rocks.rocks if r.state == "pending"]
    pilot._plan(6, pose)
    assert rock.state == "abandoned" and pilot.target_rock is not rock  # no retry
    rock.sightings = 2
    pilot._plan(7, pose)
    assert rock.state == "pending"  # confirmed: tried again


def test_without_a_deadline_the_trip_home_is_not_estimated():
    """``home_by`` is off by default: the explorer explores until ``time_budget``."""
    pilot = _corridor_pilot(time_budget=100.0, fps=30.0)
    pose = (45.5, 11.5, 0.0)
    pilot._plan(5, pose)
    pilot.clock.tick = 99 * 30
    pilot._decide(pilot.clock.tick, pose)
    assert pilot.mode == "explore" and pilot.home_eta is None
    pilot.clock.tick = 100 * 30 + 1
    pilot._decide(pilot.clock.tick, pose)
    assert pilot.mode == "home" and pilot.go_home_reason == "time budget"


def test_frontier_left_means_exploring_not_home():
    pilot = _pilot()
    pilot.rover.sample_count = 0
    pilot.grid.nav[5:16, 5:14] = 1000
    pilot.grid.seen_near[:, :] = 1000
    pilot.grid.seen_near[5:16, 14:18] = 0  # east of the room: not seen closely yet
    pilot.grid._navigable = pilot.grid._obstacle = None
    pilot._plan(5, (10.5, 10.5, 0.0))
    assert pilot.mode == "explore" and pilot.path is not None and pilot.goal[0] >= 12


# --------------------------------------------------------------------------- missions
def test_small_mission_completes_with_every_sample_and_home():
    """End to end, in process, over the wire format (3 chains per frame): World.generate(6)
    with one sample 10 m from the start and a 45 s budget; ~60 simulated s, ~15 s of CPU."""
    from mission.inprocess import mission

    report = mission("explorer", seed=0, duration=150.0, n_samples=1, generate=6,
                     time_budget=45.0)
    assert report["rocks_collected"] == 1 and report["rocks_located"] == 1, report
    assert report["completed"] and report["returned_home"], report
    assert report["completed_at"] < 150 and report["distance_to_start"] <= 3.0
    assert not report["frozen_forever"] and report["pickups_requested"] == 1
    assert report["fidelity_percent"] >= 95


def test_repeated_telemetries_of_a_frame_get_the_same_answer_and_one_pickup():
    import base64

    import cv2

    from autopilots import Frame
    from roversim.wire import telemetry_dict
    from supporting_functions import parse_telemetry, update_rover

    pilot = _pilot()
    img = np.full((160, 320, 3), 200, np.uint8)
    ok, jpeg = cv2.imencode(".jpg", img)
    tel = telemetry_dict(steering_angle=0, throttle=0, brake=0, speed=0, x=10.5, y=10.5, pitch=0,
                         yaw=0, roll=0, near_sample=True, picking_up=False, samples=[(11.3, 10.5)],
                         image_jpeg=jpeg.tobytes())
    answers = []
    for _ in range(3):  # one frame on 3 chains, as the simulator sends it
        answers.append(pilot.step(tel, now=0.0))
    assert [a[0] for a in answers] == ["pickup", "data", "data"]
    assert pilot.clock.tick == 0 and pilot.pickups_sent == 1


def test_run_inprocess_answers_every_chain_and_stops_when_completed():
    from mission.inprocess import run_inprocess
    from roversim.simulator import RoverSim
    from roversim.world import World

    class Pilot:
        completed = False
        calls = 0

        def step(self, tel, now):
            self.calls += 1
            self.completed = self.calls >= 3 * 10  # done after 10 frames
            return "data", {"throttle": "0.5", "brake": "0", "steering_angle": "0",
                            "inset_image1": "", "inset_image2": ""}

        def summary(self):
            return {"mapped_percent": 1.0, "completed_at": 0.3}

    sim = RoverSim(World.flat(), renderer=False)
    sim.reset(seed=0)
    pilot = Pilot()
    report = run_inprocess(pilot, sim, duration=5.0, chains=3)
    assert pilot.calls == 30 and sim.frame == 9  # stopped before stepping past frame 10
    assert report["completed"] and report["frames"] == 9 and report["mapped_percent"] == 1.0
    assert sim.command[0] == 0.5  # the answers reached the simulator through the wire format


def test_rock_catalog_trusts_near_sightings_and_merges_duplicates():
    cat = mapping.RockCatalog(merge_radius=2.5)
    far = cat.add(10.0, 10.0, 0, weight=1.0 / (0.3 + 7.0) ** 2, distance=7.0)
    near = cat.add(11.5, 10.0, 1, weight=1.0 / (0.3 + 1.0) ** 2, distance=1.0)
    assert near is far and len(cat.rocks) == 1
    assert far.x > 11.4 and far.sightings == 2 and far.last_xy == (11.5, 10.0)
    other = cat.add(20.0, 10.0, 2)
    assert other is not far and len(cat.pending(min_sightings=1)) == 2
    far.state = "collected"
    assert cat.add(11.4, 10.1, 3) is far and far.sightings == 2  # a carried rock learns nothing


# --------------------------------------------------------------------------- issue #16
def test_unknown_behind_counts_the_unseen_area_past_a_small_frontier():
    """A 2-cell corridor mouth opening onto a large unseen region is worth more than a 2-cell
    pocket, though both frontiers are the same size."""
    unknown = np.zeros((40, 40), bool)
    unknown[10:30, 12:40] = True  # a big unseen region east of x = 12
    mouth = np.array([[14, 11], [15, 11]])  # (y, x) free cells at its edge
    assert planning.unknown_behind(mouth, unknown, radius=6.0) == 12 * 6 + 6 * 0  # 10..20 x 12..17
    pocket = np.zeros_like(unknown)
    pocket[14:16, 12:14] = True
    assert planning.unknown_behind(mouth, pocket, radius=6.0) == 4
    # bounded: a larger radius sees more of the big region, never more than is unknown
    assert planning.unknown_behind(mouth, unknown, radius=10.0) > 72
    assert planning.unknown_behind(mouth, unknown, radius=100.0) == int(unknown.sum())


def test_a_region_behind_a_small_frontier_keeps_the_rover_exploring():
    """The early stop of issue #16: only a 2-cell frontier is left, but a whole region lies
    behind it; the map has not grown for longer than stale_after. Exploring must go on."""
    pilot = _pilot(stale_after=20.0, stale_gain=0.01, stale_area=25, fps=30.0)
    pilot.rover.sample_count = 0
    pilot.grid.nav[5:16, 5:14] = 1000  # a known room
    pilot.grid.nav[10:12, 14] = 1000  # its 2-cell-wide exit east
    pilot.grid.seen_near[:, :] = 1000
    pilot.grid.seen_near[2:30, 15:40] = 0  # beyond the exit: a large region never seen
    pilot.grid._navigable = pilot.grid._obstacle = None
    for t in (5, 5 + 30 * 30, 5 + 60 * 30):  # a minute without growth
        pilot._plan(t, (10.5, 10.5, 0.0))
    assert pilot.mode == "explore" and pilot.goal is not None and pilot.goal[0] >= 13
    # The same exit with only a pocket behind it: stale, home.
    pilot = _pilot(stale_after=20.0, stale_gain=0.01, stale_area=25, fps=30.0)
    pilot.rover.sample_count = 0
    pilot.grid.nav[5:16, 5:14] = 1000
    pilot.grid.nav[10:12, 14] = 1000
    pilot.grid.seen_near[:, :] = 1000
    pilot.grid.seen_near[10:12, 15:17] = 0
    pilot.grid._navigable = pilot.grid._obstacle = None
    pilot._plan(5, (10.5, 10.5, 0.0))
    assert pilot.mode == "home"  # a 2-cell frontier with a pocket behind it: not worth a trip


def test_a_region_at_the_end_of_a_narrow_passage_counts_behind_its_mouth():
    """generate(3301), seed 4: a 389 m^2 region lay 6 m down a 2 m passage whose mouth was the
    only frontier left; the area behind the mouth, flooded 6 m, was the passage's own cells, so
    the mouth never paid and the rover went home at 84.6 % mapped. The flood must reach past
    such a passage (and still tell a dead-end passage from one with a region at its end)."""
    def world(region: bool) -> ExplorerAutopilot:
        pilot = _pilot(stale_area=25)
        pilot.rover.sample_count = 0
        g = pilot.grid
        g.nav[5:16, 5:14] = 1000  # a known room
        g.nav[10:12, 14] = 1000  # its 2-cell exit east
        g.seen_near[:, :] = 1000  # everything else seen: wall
        g.seen_near[10:12, 15:21] = 0  # a 2 m passage, 6 m long, never seen
        if region:
            g.seen_near[2:30, 21:40] = 0  # ... opening onto a large unseen region
        g._navigable = g._navigable_loose = g._obstacle = None
        return pilot

    deep = world(region=True)
    deep._plan(5, (10.5, 10.5, 0.0))
    assert deep.mode == "explore" and deep.goal is not None and deep.goal[0] == 14
    dead_end = world(region=False)
    dead_end._plan(5, (10.5, 10.5, 0.0))
    assert dead_end.mode == "home"  # 12 m^2 of passage alone: not worth a trip


def test_a_long_trip_to_a_frontier_is_not_given_up_while_it_makes_progress():
    """The frontier timeout counts time without progress along the path, not time since the
    goal was chosen (issue #16: a 60 s trip to a corridor mouth was given up at 40 s)."""
    pilot = _pilot(goal_timeout=10.0, fps=10.0)
    pilot.goal, pilot.goal_since, pilot.mode = (80, 10), 0, "explore"
    pilot.path = np.stack([np.linspace(10.5, 80.5, 141), np.full(141, 10.5)], axis=1)
    pilot.last_plan = 10 ** 9  # no replanning in this test
    for tick in range(0, 400, 5):  # 40 s at 1 m/s: four timeouts long, always progressing
        x = 10.5 + tick / 10.0
        pilot.rover.pos, pilot.rover.vel = (x, 10.5), 1.0
        pilot._decide(tick, (x, 10.5, 0.0))
        assert not pilot.exhausted[10, 80], tick
    for tick in range(400, 400 + 120, 5):  # then it stops moving: given up after 10 s
        pilot._decide(tick, (50.5, 10.5, 0.0))
    assert pilot.exhausted[10, 80] and pilot.goal != (80, 10)


def test_a_frontier_reached_with_its_unknown_off_the_nose_is_looked_at_before_it_is_given_up():
    """The camera looks where the rover drives: on the default world (seed 0) a side passage
    whose mouth the path ran along was marked explored unseen, 89 m^2 of it never mapped (issue
    #16). With look_angle 40: reached heading north with the unknown west, the rover turns in
    place left until the unknown is within look_done_angle, then gives the frontier up; reached
    facing it, at once. With looks off (the default), at once."""
    def corridor(yaw: float, look_angle: float | None = 40.0) -> ExplorerAutopilot:
        pilot = _pilot(fps=10.0, look_angle=look_angle)
        g = pilot.grid
        g.nav[5:40, 10:14] = 1000  # a corridor north, known
        g.seen_near[:, :] = 1000
        g.seen_near[19:24, 3:10] = 0  # a side passage west of it, at y 19-23, never seen
        g._navigable = g._navigable_loose = g._obstacle = None
        pilot.rover.sample_count = 0
        pilot._known = g.known(glimpse=False)
        pilot._grid_costs = planning.cost_grid(g.navigable)
        pilot.mode, pilot.goal, pilot.goal_since = "explore", (10, 21), 0
        pilot.path = np.array([[11.5, 10.5], [11.0, 16.0], [10.5, 21.5]])
        pilot.last_plan = 10 ** 9  # no replanning in this test
        pilot.rover.pos, pilot.rover.yaw = (10.8, 21.2), yaw
        return pilot

    pilot = corridor(90.0)
    cmd, _ = pilot._decide(100, (10.8, 21.2, 90.0))
    assert pilot.look is not None and pilot.looks == 1 and not pilot.exhausted[21, 10]
    assert 150.0 < pilot.look[0] < 210.0  # towards the passage, west
    assert pilot.summary()["frontier_looks"] == 1
    yaw, tick, steers = 90.0, 101, []
    while pilot.look is not None and tick < 200:
        cmd, _ = pilot._decide(tick, (10.8, 21.2, yaw))
        if pilot.look is not None:
            assert cmd.turning_in_place and cmd.throttle == 0.0
            steers.append(cmd.steer)
        yaw, tick = yaw + 5.0, tick + 1
    assert steers and all(s > 0 for s in steers)  # left, the short way round
    assert pilot.look is None and pilot.exhausted[21, 10] and pilot.goal is None
    assert abs(yaw - 5.0 - 180.0) <= 2 * pilot.look_done_angle  # stopped facing the passage
    facing = corridor(180.0)
    facing._decide(100, (10.8, 21.2, 180.0))
    assert facing.look is None and facing.looks == 0 and facing.exhausted[21, 10]
    off = corridor(90.0, look_angle=None)  # the default: no looks
    off._decide(100, (10.8, 21.2, 90.0))
    assert off.look is None and off.looks == 0 and off.exhausted[21, 10]
    assert ExplorerAutopilot.look_angle is None
    # Timed out on the way (not reached): given up without a look.
    late = corridor(90.0)
    late.goal_since, late._goal_left = -10 ** 6, 0.0  # no progress for ever
    late._decide(100, (10.8, 15.0, 90.0))
    assert late.look is None and late.exhausted[21, 10]


def _rocks_pilot(samples):
    pilot = _pilot()
    pilot._samples_seen = list(samples)
    return pilot


def test_the_pickup_credits_the_rock_whose_marker_vanished_not_the_nearest():
    """Two samples 2 m apart: the rover stands nearer the second when the first is picked up
    (the rock it collected is the one that left the telemetry's list)."""
    a, b = (20.0, 10.0), (22.0, 10.0)
    pilot = _rocks_pilot([a, b, (60.0, 60.0)])
    rock_a = pilot.grid.rocks.add(*a, 0, distance=1.0)
    pilot.grid.rocks.merge_radius = 1.0
    rock_b = pilot.grid.rocks.add(*b, 0, distance=1.0)
    assert rock_a is not rock_b
    pilot.rover.picking_up = True
    pilot._decide(1, (21.6, 10.0, 0.0))
    pilot._samples_seen = [b, (60.0, 60.0)]  # a vanished when the pickup ended
    pilot.rover.picking_up = False
    pilot._decide(2, (21.6, 10.0, 0.0))
    assert rock_a.state == "collected" and rock_b.state == "pending"
    # without a sample list, the nearest rock within 3 m (here: wrongly b) is credited
    pilot = _rocks_pilot([])
    pilot._samples_seen = None
    pilot.grid.rocks.merge_radius = 1.0
    rock_a, rock_b = pilot.grid.rocks.add(*a, 0), pilot.grid.rocks.add(*b, 0)
    pilot.rover.picking_up = True
    pilot._decide(1, (21.6, 10.0, 0.0))
    pilot.rover.picking_up = False
    pilot._decide(2, (21.6, 10.0, 0.0))
    assert rock_b.state == "collected"


def test_a_second_rock_beside_a_collected_one_is_a_new_rock():
    cat = mapping.RockCatalog(merge_radius=2.5)
    first = cat.add(20.0, 10.0, 0, distance=1.0)
    first.state = "collected"
    assert cat.add(20.3, 10.0, 5, distance=1.5) is first  # the rock in the bed: ignored
    assert cat.add(22.0, 10.0, 6, distance=8.0) is first  # far sighting: too vague to tell
    second = cat.add(22.0, 10.0, 7, distance=2.0)  # near and 2 m off: another rock
    assert second is not first and second.state == "pending" and len(cat.rocks) == 2


def test_a_rock_given_up_is_tried_again_from_the_roomiest_other_side():
    """A rock seen is never given up while time remains: after an approach fails, the next one
    ends at another cell, with more free space round it."""
    pilot = _pilot()
    pilot.rover.sample_count = 1
    pilot.grid.nav[5:16, 5:30] = 1000  # a known room, 11 x 25 m
    pilot.grid.seen_near[:, :] = 1000
    pilot.grid.seen_close[:, :] = 1000
    pilot.grid._navigable = pilot.grid._obstacle = None
    rock = pilot.grid.rocks.add(17.5, 6.0, 0, distance=2.0)  # by the south wall
    rock.sightings = 3
    pilot._plan(5, (10.5, 10.5, 0.0))
    assert pilot.mode == "approach" and pilot.target_rock is rock
    first = rock.cell
    for attempt in range(1, pilot.rock_attempts):
        pilot._abandon_rock("timeout")
        assert rock.state == "abandoned" and rock.approaches[-1] == rock.cell
        pilot._plan(5 + attempt, (10.5, 10.5, 0.0))  # no frontier left: the rock again
        pilot._plan(6 + attempt, (10.5, 10.5, 0.0))
        assert pilot.mode == "approach" and pilot.target_rock is rock, attempt
        assert all(math.dist(rock.cell, c) > 1.5 for c in rock.approaches), attempt
    clearance = pilot._grid_costs.clearance
    assert clearance[rock.cell[1], rock.cell[0]] >= clearance[first[1], first[0]]
    # out of time: not tried again
    pilot._abandon_rock("timeout")
    pilot.clock.tick = int(pilot.time_budget * pilot.fps) + 1
    pilot._plan(10 ** 5, (10.5, 10.5, 0.0))
    assert pilot.target_rock is None


@pytest.mark.parametrize("every", [1, 2, 3])
def test_the_explorer_clock_counts_frames_it_never_saw(every):
    """On Unity's clock a slow autopilot sees only every n-th frame (the simulator sends the
    newest one when an answer arrives). The explorer's simulated time must still follow the
    simulator's while it drives (issue #16): 40 simulated s on the default world, the autopilot
    answering 1 frame in ``every`` (3 chains each), the commands held in between; a frame that
    repeats the pose of the last one answered is answered at once (a repeat costs nothing), on
    every chain, as Unity's chains then send every frame."""
    from autopilots.registry import create_autopilot
    from roversim.simulator import RoverSim, build_world, ground_truth_of
    from roversim.wire import decode_packet, encode_event, parse_command

    world = build_world()
    sim = RoverSim(world)
    sim.reset(seed=0)
    pilot = create_autopilot("explorer", ground_truth_of(world))
    tel = sim.telemetry()
    last_pose = None
    while sim.time < 40.0:
        pose = (sim.dynamics.x, sim.dynamics.y, sim.dynamics.yaw)
        if sim.frame % every == 0 or pose == last_pose:
            last_pose = pose
            for _ in range(3):
                event, payload = pilot.step(tel, now=None)
                packet = decode_packet(encode_event(event, payload))
                sim.apply(parse_command(packet.name, packet.data, sim.locale))
        tel, _ = sim.step()
    sim.close()
    seen = sim.frame // every
    assert pilot.clock.tick >= 0.9 * (sim.frame - every), (pilot.clock.tick, sim.frame, seen)
    assert pilot.clock.tick <= 1.1 * sim.frame, (pilot.clock.tick, sim.frame)
    assert pilot.summary()["mapped_percent"] > 3.0  # it drove and mapped meanwhile
