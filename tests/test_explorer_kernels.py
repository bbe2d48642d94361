"""explorer.kernels (issue #17): each compiled kernel equals, bit for bit, the NumPy formula it
replaced (kept here as the reference)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import perception
from explorer import ground, kernels, mapping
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
    inside = (wx >= 0) & (wx < grid.size) & (wy >= 0) & (wy < grid.size)
    if not inside.all():
        wx, wy, d, pixels = wx[inside], wy[inside], d[inside], pixels[inside]
    cells = wy.astype(np.int64) * grid.size + wx.astype(np.int64)
    near = d <= grid.near_range
    n = grid.size * grid.size
    shape = (grid.size, grid.size)
    grid.seen += np.bincount(cells, minlength=n).reshape(shape)
    grid.seen_near += np.bincount(cells[near], minlength=n).reshape(shape)
    grid.seen_close += np.bincount(cells[d <= grid.close_range], minlength=n).reshape(shape)
    nav_px = nav.ravel()[pixels].astype(bool)
    obs_px = obstacles.ravel()[pixels].astype(bool)
    obs_weight = np.minimum(1.0, (grid.obstacle_range / np.maximum(d[obs_px], 1e-3)) ** 2)
    grid.nav += np.bincount(cells[nav_px], minlength=n).reshape(shape)
    grid.obs += np.bincount(cells[obs_px], weights=obs_weight, minlength=n).reshape(shape)


def reference_navigable_by(nav, obs, min_pixels, ratio):
    return (nav >= min_pixels) & (nav >= ratio * (nav + obs))


def reference_worldmap(nav, obs, min_pixels, ratio, worldmap):
    mapped = reference_navigable_by(nav, obs, min_pixels, ratio)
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


def test_ground_hits_of_rays_above_the_horizon_are_nan():
    d = np.array([[1.0, 0.0, -0.5], [1.0, 0.0, 0.0], [1.0, 0.0, 0.3], [0.0, 1.0, -1e-10]])
    x, y, dist = kernels.ground_hits(d, 0.4, 0.0, 0.2)
    assert np.isfinite(dist[0]) and np.isnan(dist[1:]).all() and np.isnan(x[1:]).all()


# --------------------------------------------------------------------------- votes
@pytest.mark.parametrize("density", [0.0, 0.05, 0.5, 1.0])
def test_update_votes_equal_numpy_over_frames(density):
    rng = np.random.default_rng(int(density * 100))
    grid = mapping.EvidenceGrid()
    ref = mapping.EvidenceGrid()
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
        for name in ("seen", "seen_near", "seen_close", "nav", "obs"):
            np.testing.assert_array_equal(getattr(grid, name), getattr(ref, name), err_msg=name)
    assert not grid._scratch.any()


def test_update_votes_with_the_standard_projection_and_bool_masks():
    rng = np.random.default_rng(5)
    grid = mapping.EvidenceGrid(projection=ground.StandardProjection())
    ref = mapping.EvidenceGrid(projection=ground.StandardProjection())
    for k in range(5):
        nav, obs, rock = _random_masks(rng, 0.3)
        grid.update((60.0 + k, 70.0), 40.0 * k, 0.0, 0.0, nav.astype(bool), obs.astype(bool), rock)
        gx, gy, dist = ref.projection.ground()
        c, s = math.cos(math.radians(40.0 * k)), math.sin(math.radians(40.0 * k))
        reference_votes(ref, 60.0 + k, 70.0, c, s, ref.max_range, gx, gy, dist, nav, obs)
    for name in ("seen", "seen_near", "seen_close", "nav", "obs"):
        np.testing.assert_array_equal(getattr(grid, name), getattr(ref, name), err_msg=name)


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
def _vote_grids(rng):
    """Random float32 vote grids with many ties of the rules (small integer votes)."""
    nav = rng.integers(0, 60, (WORLD_SIZE, WORLD_SIZE)).astype(np.float32)
    obs = rng.integers(0, 60, (WORLD_SIZE, WORLD_SIZE)).astype(np.float32)
    obs[::3] += rng.random((len(obs[::3]), WORLD_SIZE)).astype(np.float32) * 7
    nav[::7] = 20.0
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
    kernels.write_worldmap(nav, obs, float(min_pixels), ratio, got)
    reference_worldmap(nav, obs, min_pixels, ratio, expected)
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
    reference_worldmap(grid.nav, grid.obs, grid.min_pixels, grid.map_ratio, expected)
    for rock in grid.rocks.rocks:
        if rock.sightings >= 2 and rock.state != "abandoned":
            expected[min(max(int(rock.y), 0), 199), min(max(int(rock.x), 0), 199), 1] = 255
    np.testing.assert_array_equal(worldmap, expected)

