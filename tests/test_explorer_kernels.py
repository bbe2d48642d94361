"""The explorer's fast paths (issue #17): each compiled kernel of explorer.kernels, and each
shortcut of the per-frame bookkeeping, equals, bit for bit, the formula it replaced (kept here as
the reference)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import perception
from explorer import ground, kernels, mapping, planning
from supporting_functions import WORLD_SIZE


# --------------------------------------------------------------------------- references
def reference_hits(rays: np.ndarray, camera, pitch: float, roll: float):
    """``GroundProjection._hits`` as it was in NumPy."""
    cam = camera.with_pose(pitch, -roll)
    d = rays @ cam.rotation()
    o = cam.camera_position()
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(d[:, 2] < -1e-9, -o[2] / d[:, 2], np.nan)
    x, y = o[0] + s * d[:, 0], o[1] + s * d[:, 1]
    return x, y, np.hypot(x - o[0], y - o[1])


def reference_votes(grid: mapping.EvidenceGrid, x, y, c, s, reach, gx, gy, dist, nav, obstacles):
    """The votes of ``EvidenceGrid.update`` as they were in NumPy, into ``grid``'s arrays."""
    keep = dist <= reach
    wx = x + c * gx[keep] - s * gy[keep]
    wy = y + s * gx[keep] + c * gy[keep]
    d = dist[keep]
    pixels = grid.projection.pixels[keep]
    shaded = np.zeros(d.size, bool)  # obstacle pixels beyond the nearest of their bearing
    unclear = np.zeros(d.size, bool)  # pixels too far beyond it for plain view
    if grid.shadow_margin < math.inf:
        bearing = np.degrees(np.arctan2(gy, gx - grid.projection.camera_x))
        bins = np.nan_to_num((bearing + 180.0) / grid.shadow_bin).astype(np.int64)
        bins = np.clip(bins, 0, None)[keep]
        obs_k = obstacles.ravel()[pixels].astype(bool)
        first = np.full(bins.max(initial=0) + 1, np.inf)
        np.minimum.at(first, bins[obs_k], d[obs_k])
        shaded = first[bins] + grid.shadow_margin < d
        unclear = first[bins] + grid.clear_margin < d
    inside = (wx >= 0) & (wx < grid.size) & (wy >= 0) & (wy < grid.size)
    if not inside.all():
        wx, wy, d, pixels = wx[inside], wy[inside], d[inside], pixels[inside]
        shaded, unclear = shaded[inside], unclear[inside]
    cells = wy.astype(np.int64) * grid.size + wx.astype(np.int64)
    near = d <= grid.near_range
    n = grid.size * grid.size
    shape = (grid.size, grid.size)
    grid.seen += np.bincount(cells, minlength=n).reshape(shape)
    grid.seen_near += np.bincount(cells[near], minlength=n).reshape(shape)
    grid.seen_close += np.bincount(cells[d <= grid.close_range], minlength=n).reshape(shape)
    grid.seen_clear += np.bincount(cells[(d <= grid.close_range) & ~unclear],
                                   minlength=n).reshape(shape)
    nav_px = nav.ravel()[pixels].astype(bool)
    obs_px = obstacles.ravel()[pixels].astype(bool)
    obs_weight = np.minimum(1.0, (grid.obstacle_range / np.maximum(d[obs_px], 1e-3)) ** 2)
    grid.nav += np.bincount(cells[nav_px], minlength=n).reshape(shape)
    grid.obs += np.bincount(cells[obs_px], weights=obs_weight, minlength=n).reshape(shape)
    grid.obs_shadowed += np.bincount(cells[obs_px & shaded], weights=obs_weight[shaded[obs_px]],
                                     minlength=n).reshape(shape)
    halves = (2 * wy).astype(np.int64) * (2 * grid.size) + (2 * wx).astype(np.int64)
    h, half_shape = 4 * n, (2 * grid.size, 2 * grid.size)
    grid.half_nav += np.bincount(halves[nav_px], minlength=h).reshape(half_shape)
    grid.half_obs += np.bincount(halves[obs_px], weights=obs_weight, minlength=h).reshape(half_shape)


def reference_navigable_by(nav, obs, min_pixels, ratio):
    return (nav >= min_pixels) & (nav >= ratio * (nav + obs))


def reference_worldmap(nav, obs, min_pixels, ratio, half_nav, half_obs, half_min_pixels,
                       half_ratio, worldmap):
    half_sand = reference_navigable_by(half_nav, half_obs, half_min_pixels, half_ratio)
    size = nav.shape[0]
    mapped = reference_navigable_by(nav, obs, min_pixels, ratio) | \
        (half_sand.reshape(size, 2, size, 2).sum(axis=(1, 3)) >= 2)
    worldmap[:, :, 0] = ((obs >= min_pixels) & ~mapped) * np.float32(255)
    worldmap[:, :, 2] = mapped * np.float32(255)
    worldmap[:, :, 1] = 0


def _random_masks(rng, density: float):
    shape = (perception.IMAGE_HEIGHT, perception.IMAGE_WIDTH)
    nav = (rng.random(shape) < density).astype(np.uint8)
    obs = ((rng.random(shape) < density) & (nav == 0)).astype(np.uint8)
    rock = (rng.random(shape) < density / 10).astype(np.uint8)
    return nav, obs, rock


# --------------------------------------------------------------------------- ground
@pytest.mark.parametrize("pitch, roll", [(0.0, 0.0), (1.0, 0.0), (-1.2, 0.3), (0.0, 1.5),
                                         (358.8, 0.7), (12.0, -9.0), (-30.0, 0.0)])
def test_ground_hits_equal_numpy(pitch, roll):
    proj = ground.GroundProjection()
    expected = reference_hits(proj._rays, proj.camera, ground.wrap_degrees(pitch),
                              ground.wrap_degrees(roll))
    got = proj.ground(pitch, roll)
    for a, b in zip(got, expected):
        np.testing.assert_array_equal(a, b)  # NaN where the other has NaN


@pytest.mark.parametrize("within", [0.0, 7.0, 10.0, 24.0])
def test_ground_within_skips_only_distances_beyond_it(within):
    proj = ground.GroundProjection()
    for pitch, roll in [(0.0, 0.0), (0.7, 359.5), (-1.9, 1.2)]:
        x, y, dist = proj.ground(pitch, roll)
        xw, yw, dw = proj.ground(pitch, roll, within=within)
        np.testing.assert_array_equal(xw, x)
        np.testing.assert_array_equal(yw, y)
        skipped = np.isinf(dw)
        assert (dist[skipped] > within).all()
        np.testing.assert_array_equal(dw[~skipped], dist[~skipped])
        assert skipped.sum() >= (dist > within * 1.001).sum()


def test_ground_hits_of_rays_above_the_horizon_are_nan():
    d = np.array([[1.0, 0.0, -0.5], [1.0, 0.0, 0.0], [1.0, 0.0, 0.3], [0.0, 1.0, -1e-10]])
    x, y, dist = kernels.ground_hits(d, 0.4, 0.0, 0.2, math.inf)
    assert np.isfinite(dist[0]) and np.isnan(dist[1:]).all() and np.isnan(x[1:]).all()


# --------------------------------------------------------------------------- votes
@pytest.mark.parametrize("shadow_margin", [math.inf, 1.0, 0.3])
@pytest.mark.parametrize("density", [0.0, 0.05, 0.5, 1.0])
def test_update_votes_equal_numpy_over_frames(density, shadow_margin):
    rng = np.random.default_rng(int(density * 100))
    grid = mapping.EvidenceGrid(shadow_margin=shadow_margin)
    ref = mapping.EvidenceGrid(shadow_margin=shadow_margin)
    # poses inside the map, at its edges (part of the view off the map) and tilted
    poses = [((100.3, 80.7), 0.0, 0.0, 0.0), ((1.2, 0.4), 225.0, 0.5, 359.6),
             ((199.6, 150.0), 10.0, 359.0, 0.8), ((50.0, 199.9), 90.0, 1.9, 0.0),
             ((120.0, 120.0), 33.3, 0.0, 0.0)] + \
        [((float(rng.uniform(0, 200)), float(rng.uniform(0, 200))), float(rng.uniform(0, 360)),
          float(rng.uniform(-1.5, 1.5)) % 360, float(rng.uniform(-1.5, 1.5)) % 360)
         for _ in range(20)]
    poses += poses[-3:]  # the same pose again: votes accumulate on the same cells
    for pos, yaw, pitch, roll in poses:
        nav, obs, rock = _random_masks(rng, density)
        assert grid.update(pos, yaw, pitch, roll, nav, obs, rock)
        gx, gy, dist = ref.projection.ground(pitch, roll)
        tilt = max(abs(ground.wrap_degrees(pitch)), abs(ground.wrap_degrees(roll)))
        reach = min(ref.max_range, ref.tilt_range / tilt if tilt > 0 else math.inf)
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        reference_votes(ref, pos[0], pos[1], c, s, reach, gx, gy, dist, nav, obs)
        for name in ("seen", "seen_near", "seen_close", "seen_clear", "nav", "obs", "obs_shadowed",
                     "half_nav", "half_obs"):
            np.testing.assert_array_equal(getattr(grid, name), getattr(ref, name), err_msg=name)
    assert not grid._scratch.any() and not grid._half_scratch.any()
    if shadow_margin < math.inf:  # the shadows' working space left as it was
        space = grid._bins[3]
        assert np.isposinf(space).all()
        if 0 < density < 1:  # (at density 1 every pixel is navigable: no obstacle pixels)
            assert 0 < grid.obs_shadowed.sum() < grid.obs.sum()
            assert 0 < grid.seen_clear.sum() < grid.seen_close.sum()
    else:
        assert not grid.obs_shadowed.any()
        np.testing.assert_array_equal(grid.seen_clear, grid.seen_close)
    if density:  # every navigable vote in one of the cell's four sub-cells
        np.testing.assert_allclose(grid.half_nav.reshape(WORLD_SIZE, 2, WORLD_SIZE, 2).sum(axis=(1, 3)),
                                   grid.nav)


def test_update_votes_with_the_standard_projection_and_bool_masks():
    rng = np.random.default_rng(5)
    grid = mapping.EvidenceGrid(projection=ground.StandardProjection(), shadow_margin=1.0)
    ref = mapping.EvidenceGrid(projection=ground.StandardProjection(), shadow_margin=1.0)
    for k in range(5):
        nav, obs, rock = _random_masks(rng, 0.3)
        grid.update((60.0 + k, 70.0), 40.0 * k, 0.0, 0.0, nav.astype(bool), obs.astype(bool), rock)
        gx, gy, dist = ref.projection.ground()
        c, s = math.cos(math.radians(40.0 * k)), math.sin(math.radians(40.0 * k))
        reference_votes(ref, 60.0 + k, 70.0, c, s, ref.max_range, gx, gy, dist, nav, obs)
    for name in ("seen", "seen_near", "seen_close", "seen_clear", "nav", "obs", "obs_shadowed",
                 "half_nav", "half_obs"):
        np.testing.assert_array_equal(getattr(grid, name), getattr(ref, name), err_msg=name)
    assert grid.obs_shadowed.any()


@pytest.mark.parametrize("density", [0.0, 0.0005, 0.01, 0.3])
def test_nearest_rock_pixel_equals_numpy(density):
    rng = np.random.default_rng(11)
    proj = ground.GroundProjection()
    for pitch in (0.0, 0.8, -1.1):
        _, _, dist = proj.ground(pitch, 0.0)
        _, _, rock = _random_masks(rng, density * 10)
        in_zone = rock.ravel()[proj.pixels].astype(bool) & (dist <= 7.0)
        count, i = kernels.nearest_rock_pixel(rock.ravel(), proj.pixels, dist, 7.0)
        assert count == int(np.count_nonzero(in_zone))
        if count:
            idx = np.flatnonzero(in_zone)
            assert i == idx[int(np.argmin(dist[idx]))]
        else:
            assert i == -1


# --------------------------------------------------------------------------- decisions
def _vote_grids(rng, size=WORLD_SIZE, tie=20.0):
    """Random float32 vote grids with many ties of the rules (small integer votes)."""
    nav = rng.integers(0, 60, (size, size)).astype(np.float32)
    obs = rng.integers(0, 60, (size, size)).astype(np.float32)
    obs[::3] += rng.random((len(obs[::3]), size)).astype(np.float32) * 7
    nav[::7] = tie
    return nav, obs


@pytest.mark.parametrize("min_pixels, ratio", [(20.0, 0.4), (20.0, 0.25), (20.1, 0.3), (0.0, 0.0),
                                               (20, 1.0)])
def test_navigable_by_and_worldmap_equal_numpy(min_pixels, ratio):
    rng = np.random.default_rng(3)
    nav, obs = _vote_grids(rng)
    np.testing.assert_array_equal(kernels.navigable_by(nav, obs, float(min_pixels), ratio),
                                  reference_navigable_by(nav, obs, min_pixels, ratio))
    got = np.full((WORLD_SIZE, WORLD_SIZE, 3), 7.0, np.float32)
    expected = np.full((WORLD_SIZE, WORLD_SIZE, 3), 7.0, np.float32)
    half_nav, half_obs = _vote_grids(rng, 2 * WORLD_SIZE, tie=5.0)
    half_nav /= 6  # sparser than the cells: some sub-cells pass, some do not
    for half_min, half_ratio in ((5.0, 0.15), (min_pixels, ratio)):
        kernels.write_worldmap(nav, obs, float(min_pixels), ratio, half_nav, half_obs, half_min,
                               half_ratio, got)
        reference_worldmap(nav, obs, min_pixels, ratio, half_nav, half_obs, half_min, half_ratio,
                           expected)
        np.testing.assert_array_equal(got, expected)


def test_grid_decisions_equal_numpy_after_a_mission_like_run():
    rng = np.random.default_rng(8)
    grid = mapping.EvidenceGrid()
    for k in range(30):
        nav, obs, rock = _random_masks(rng, 0.4)
        grid.update((100.0 + 0.3 * k, 100.0), 3.0 * k, 0.2, 0.1, nav, obs, rock, tick=k)
    np.testing.assert_array_equal(
        grid.navigable, reference_navigable_by(grid.nav, grid.obs, grid.min_pixels, grid.nav_ratio))
    worldmap = np.zeros((WORLD_SIZE, WORLD_SIZE, 3), np.float32)
    expected = np.zeros_like(worldmap)
    grid.write_worldmap(worldmap)
    reference_worldmap(grid.nav, grid.obs, grid.min_pixels, grid.map_ratio, grid.half_nav,
                       grid.half_obs, grid.half_min_pixels, grid.half_ratio, expected)
    for rock in grid.rocks.rocks:
        if rock.sightings >= 2 and rock.state != "abandoned":
            expected[min(max(int(rock.y), 0), 199), min(max(int(rock.x), 0), 199), 1] = 255
    np.testing.assert_array_equal(worldmap, expected)


# --------------------------------------------------------------------------- planning
def reference_unknown_behind(cells, unknown, radius):
    """``planning.unknown_behind`` as it was (SciPy dilations on a window round the cluster)."""
    from scipy import ndimage

    r = int(math.ceil(radius))
    y0, x0 = np.maximum(cells.min(axis=0) - r - 1, 0)
    y1, x1 = np.minimum(cells.max(axis=0) + r + 2, unknown.shape)
    window = unknown[y0:y1, x0:x1]
    seed = np.zeros_like(window)
    seed[cells[:, 0] - y0, cells[:, 1] - x0] = True
    reached = ndimage.binary_dilation(seed, structure=planning.EIGHT) & window
    if r > 1 and reached.any():
        reached = ndimage.binary_dilation(reached, structure=planning.EIGHT, iterations=r - 1,
                                          mask=window)
    return int(np.count_nonzero(reached))


def reference_cost_grid(navigable, blocked=None, safe_clearance=3.0, clearance_weight=3.0,
                        force_free=None):
    """``planning.cost_grid`` as it was (the whole map)."""
    from scipy import ndimage

    free = navigable.copy() if blocked is None else navigable & ~blocked
    if force_free is not None:
        fx, fy = force_free
        if 0 <= fy < free.shape[0] and 0 <= fx < free.shape[1]:
            free[fy, fx] = True
    clearance = ndimage.distance_transform_edt(free)
    shortfall = np.maximum(0.0, safe_clearance - clearance)
    return free, clearance, np.where(free, 1.0 + clearance_weight * shortfall ** 2, np.inf)


def _random_map(rng, shape=(60, 80), blobs=12):
    """A map of a few rectangular free areas and corridors, some touching the map's edges."""
    nav = np.zeros(shape, bool)
    for _ in range(blobs):
        y, x = rng.integers(0, shape[0]), rng.integers(0, shape[1])
        nav[y:y + rng.integers(1, 15), x:x + rng.integers(1, 15)] = True
    nav &= rng.random(shape) > 0.05  # some holes
    return nav


@pytest.mark.parametrize("seed", range(6))
def test_unknown_reached_equals_the_dilations(seed):
    rng = np.random.default_rng(seed)
    unknown = rng.random((50, 70)) < (0.3 + 0.1 * seed)
    for radius in (0.0, 1.0, 2.5, 6.0, 100.0):
        for _ in range(10):
            y, x = rng.integers(0, 50), rng.integers(0, 70)
            cells = np.unique(np.stack([np.clip(y + rng.integers(-3, 4, 6), 0, 49),
                                        np.clip(x + rng.integers(-3, 4, 6), 0, 69)], 1), axis=0)
            assert planning.unknown_behind(cells, unknown, radius) == \
                reference_unknown_behind(cells, unknown, radius), (radius, cells)


@pytest.mark.parametrize("seed", range(8))
def test_windowed_cost_grid_and_plan_equal_the_whole_map(seed):
    from skimage.graph import MCP_Geometric

    rng = np.random.default_rng(seed)
    nav = _random_map(rng)
    blocked = rng.random(nav.shape) < 0.02
    ys, xs = np.nonzero(nav & ~blocked)
    start = (int(xs[0]), int(ys[0])) if len(xs) else (3, 3)
    if seed == 7:
        nav[:] = False  # nothing free but the forced cell
    grid = planning.cost_grid(nav, blocked, force_free=start)
    free, clearance, cost = reference_cost_grid(nav, blocked, force_free=start)
    np.testing.assert_array_equal(grid.free, free)
    np.testing.assert_array_equal(grid.clearance, clearance)
    np.testing.assert_array_equal(grid.cost, cost)
    planner = planning.PathPlanner()
    costs = planner.plan(grid, start)
    mcp = MCP_Geometric(cost, fully_connected=True)
    expected, _ = mcp.find_costs([(start[1], start[0])])
    np.testing.assert_array_equal(costs, expected)
    known = rng.random(nav.shape) < 0.6
    np.testing.assert_array_equal(planning.frontier_cells(grid.free, known, grid.window),
                                  planning.frontier_cells(grid.free, known))
    from scipy import ndimage
    np.testing.assert_array_equal(
        planning.frontier_cells(grid.free, known),
        grid.free & ndimage.binary_dilation(~known, structure=planning.EIGHT, border_value=0))
    for y, x in zip(*np.nonzero(np.isfinite(expected))):
        path = planner.path_to((int(x), int(y)))
        rc = np.asarray(mcp.traceback((y, x)), float)
        np.testing.assert_array_equal(path, planning.smooth_path(rc[:, ::-1] + 0.5))
    # the frontier search on the window finds the same clusters, in the same order
    cells = planning.frontier_cells(grid.free, known, grid.window)
    options = dict(pose=(start[0] + 0.3, start[1] + 0.6, 40.0), turn_weight=10.0, min_size=3,
                   unknown=~known, min_behind=25)
    whole = planning.frontier_clusters(cells, costs, **options)
    windowed = planning.frontier_clusters(cells, costs, window=grid.window, **options)
    assert [(f.goal, f.cost, f.score, f.behind) for f in windowed] == \
        [(f.goal, f.cost, f.score, f.behind) for f in whole]
    for a, b in zip(windowed, whole):
        np.testing.assert_array_equal(a.cells, b.cells)


@pytest.mark.parametrize("seed", range(4))
def test_search_cells_and_has_frontier_on_the_window_equal_the_whole_map(seed):
    from scipy import ndimage

    from explorer.autopilot import ExplorerAutopilot

    rng = np.random.default_rng(seed)
    nav = np.zeros((WORLD_SIZE, WORLD_SIZE), bool)
    nav[40:100, 30:110] = _random_map(rng)
    if seed == 3:
        nav[0:30, 0:10] = True  # free cells on the map's edge
    autopilot = ExplorerAutopilot.create(np.zeros((WORLD_SIZE, WORLD_SIZE, 3), np.uint8))
    autopilot.grid.seen_close[:] = rng.integers(0, 100, nav.shape)
    autopilot.exhausted[:] = rng.random(nav.shape) < 0.05
    grid = planning.cost_grid(nav)
    e = planning.EIGHT
    foot = ~grid.free & ndimage.binary_dilation(grid.free, structure=e) & \
        (autopilot.grid.seen_close < autopilot.search_seen)
    expected = grid.free & ndimage.binary_dilation(foot, structure=e) & ~autopilot.exhausted
    np.testing.assert_array_equal(autopilot._search_cells(grid), expected)
    for min_frontier in (1, 3, 50):
        autopilot.min_frontier = min_frontier
        assert autopilot._has_frontier(expected, grid.window) == autopilot._has_frontier(expected)


def test_plan_from_outside_the_free_cells_searches_the_whole_map():
    nav = np.zeros((20, 30), bool)
    nav[5:10, 5:20] = True
    grid = planning.cost_grid(nav)
    planner = planning.PathPlanner()
    costs = planner.plan(grid, (25, 15))  # a start on no free cell, outside the window
    from skimage.graph import MCP_Geometric

    expected, _ = MCP_Geometric(grid.cost, fully_connected=True).find_costs([(15, 25)])
    np.testing.assert_array_equal(costs, expected)


# --------------------------------------------------------------------------- bookkeeping
def test_frame_clock_chains_equal_the_sorted_runs():
    import collections

    from explorer.autopilot import FrameClock

    rng = np.random.default_rng(2)
    clock = FrameClock(chains=3, history=31)
    runs: collections.deque = collections.deque(maxlen=31)
    run = 0
    for k in range(3000):
        phase = (k // 400) % 3  # 3 chains; 2 chains; standing still (long runs)
        is_new = rng.random() < (0.34, 0.5, 0.05)[phase]
        if is_new or clock.tick < 0:
            if run:
                runs.append(run)
            run = 1
        else:
            run += 1
        expected = clock.chains
        if (is_new or clock.tick < 0) and runs and len(runs) >= FrameClock.LEARN_AFTER:
            ordered = sorted(runs)
            median = ordered[len(ordered) // 2]
            expected = max(1, min(3, max(r for r in ordered if r <= 2 * median)))
        clock.update(is_new)
        assert clock.chains == expected, k
        assert sorted(clock._run_counts.elements()) == sorted(clock._runs)


def test_stuck_detector_shortcut_gives_the_window_rule():
    from explorer.recovery import StuckDetector

    rng = np.random.default_rng(4)
    detector = StuckDetector(window=20)
    poses = []
    x, y, yaw = 50.0, 50.0, 0.0
    for k in range(2000):
        step = (0.0, 0.004, 0.05)[(k // 150) % 3]  # still, creeping about the limit, driving
        x, y, yaw = x + rng.normal(0, step), y + rng.normal(0, step), (yaw + rng.normal(0, 0.3)) % 360
        poses = (poses + [(x, y, yaw)])[-20:]
        got = detector.update((x, y, yaw), True)
        if len(poses) < 20:
            assert not got
            continue
        x0, y0, yaw0 = poses[0]
        xs, ys = np.array([p[0] for p in poses]), np.array([p[1] for p in poses])
        moved = float(np.max(np.hypot(xs - x0, ys - y0)))
        turned = abs((yaw - yaw0 + 180.0) % 360.0 - 180.0)
        assert got == (moved < 0.3 and turned < 12.0), k
        if got:
            detector.reset()
            poses = []


def reference_lookahead(follower, pose, path, speed):
    """``PurePursuit.lookahead_point`` as it was (the path's rest summed every call)."""
    x, y, _ = pose
    lo = min(follower._index, len(path) - 1)
    hi = min(len(path), lo + 40)
    d = np.hypot(path[lo:hi, 0] - x, path[lo:hi, 1] - y)
    i = lo + int(np.argmin(d))
    follower._index = i
    L = min(follower.max_lookahead, follower.min_lookahead + follower.lookahead_gain * abs(speed))
    seg = np.hypot(*np.diff(path[i:], axis=0).T) if len(path) - i > 1 else np.zeros(0)
    along = np.r_[0.0, np.cumsum(seg)]
    remaining = float(along[-1]) + math.hypot(path[i, 0] - x, path[i, 1] - y)
    dist = np.hypot(path[i:, 0] - x, path[i:, 1] - y)
    beyond = np.flatnonzero(dist >= L)
    j = i + int(beyond[0]) if beyond.size else len(path) - 1
    return path[j], i, remaining


def test_follower_and_path_left_caches_give_the_uncached_figures():
    from explorer.autopilot import ExplorerAutopilot
    from explorer.control import PurePursuit

    rng = np.random.default_rng(9)
    autopilot = ExplorerAutopilot.create(np.zeros((WORLD_SIZE, WORLD_SIZE, 3), np.uint8))
    cached, plain = PurePursuit(), PurePursuit()
    for trial in range(6):
        n = int(rng.integers(1, 120))
        path = np.cumsum(rng.normal(0.0, 0.7, (n, 2)), axis=0) + 100.0
        path = planning.smooth_path(path) if trial % 2 else path
        autopilot.path = path
        cached.reset()
        plain.reset()
        x, y = path[0]
        for k in range(150):
            k_along = min(int(k * n / 150), n - 1)
            x, y = path[k_along] + rng.normal(0.0, 0.3, 2)
            pose, speed = (float(x), float(y), float(rng.uniform(0, 360))), float(rng.uniform(0, 4))
            point, i, remaining = cached.lookahead_point(pose, path, speed)
            ref_point, ref_i, ref_remaining = reference_lookahead(plain, pose, path, speed)
            assert i == ref_i and remaining == ref_remaining
            np.testing.assert_array_equal(point, ref_point)
            assert cached._path_ahead(path, i)[1] == plain.turn_ahead(path, i)
            assert autopilot._path_left(pose) == planning.path_left(path, pose)
    assert planning.path_left(None, (0.0, 0.0, 0.0)) == math.inf
    autopilot.path = None
    assert autopilot._path_left((0.0, 0.0, 0.0)) == math.inf


def test_clamp_is_numpy_clip_on_one_number():
    from explorer.control import clamp

    values = [-0.0, 0.0, 1.0, -1.0, 15.0, -15.0, 16.0, 0.1, 1e-300, math.inf, -math.inf]
    for v in values:
        for low, high in [(-15.0, 15.0), (0.0, 1.0), (0.1, 3.0), (0.25, 0.9), (-0.0, 1.0)]:
            a, b = clamp(v, low, high), float(np.clip(v, low, high))
            assert a == b and math.copysign(1.0, a) == math.copysign(1.0, b) and type(a) is float
    assert math.isnan(clamp(math.nan, 0.0, 1.0))


def test_pursuit_points_equal_numpy_with_nan_points():
    rng = np.random.default_rng(12)
    for trial in range(200):
        n = int(rng.integers(1, 60))
        path = rng.uniform(0, 20, (n, 2))
        if trial % 3 == 0:
            path[rng.integers(0, n)] = np.nan
        lo = int(rng.integers(0, n))
        hi = min(n, lo + 40)
        x, y, L = float(rng.uniform(0, 20)), float(rng.uniform(0, 20)), float(rng.uniform(0, 8))
        d = np.hypot(path[lo:hi, 0] - x, path[lo:hi, 1] - y)
        i = lo + int(np.argmin(d))
        beyond = np.flatnonzero(np.hypot(path[i:, 0] - x, path[i:, 1] - y) >= L)
        j = i + int(beyond[0]) if beyond.size else n - 1
        assert kernels.pursuit_points(path, lo, hi, x, y, L) == (i, j), trial


def test_update_refuses_masks_of_another_shape():
    grid = mapping.EvidenceGrid()
    small = np.zeros((80, 160), np.uint8)
    with pytest.raises(ValueError, match="top-down mask"):
        grid.update((100.0, 100.0), 0.0, 0.0, 0.0, small, small, small)
