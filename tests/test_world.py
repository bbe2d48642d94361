"""Tests of roversim.world: the generated default world and loading Udacity maps."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from roversim.world import DEFAULT_SEED, UDACITY_START_POS, World

UDACITY = Path(__file__).resolve().parents[2] / "shared" / "udacity"
REAL_MAP = UDACITY / "calibration_images" / "map_bw.png"
REAL_SPAWN = UDACITY / "spawn_points.json"
SEEDS = (0, 1, 2, 3, DEFAULT_SEED)


def needs_real_data() -> None:
    if not REAL_MAP.exists():
        pytest.skip(f"real Udacity data not available at {UDACITY}")


@pytest.fixture(scope="module")
def worlds() -> dict[int, World]:
    return {s: World.generate(s) for s in SEEDS}


def test_generate_is_deterministic_and_seed_dependent(worlds: dict[int, World]) -> None:
    again = World.generate(3)
    assert np.array_equal(again.nav, worlds[3].nav)
    assert np.array_equal(again.height, worlds[3].height)
    assert np.array_equal(again.spawn_points, worlds[3].spawn_points)
    assert again.start_pos == worlds[3].start_pos
    assert not np.array_equal(worlds[0].nav, worlds[1].nav)
    assert np.array_equal(World.default().nav, worlds[DEFAULT_SEED].nav)


def test_shapes_and_types(worlds: dict[int, World]) -> None:
    w = worlds[0]
    assert w.nav.shape == (200, 200) and w.nav.dtype == bool
    assert w.height.shape == (200, 200) and w.height.dtype == np.float32
    assert w.spawn_points.ndim == 2 and w.spawn_points.shape[1] == 2
    assert w.start_yaw is None  # random, like the simulator's autonomous mode
    with pytest.raises(ValueError):
        w.nav[0, 0] = True  # read-only ("frozen-ish")


@pytest.mark.parametrize("seed", SEEDS)
def test_navigable_area_connected_and_inside(worlds: dict[int, World], seed: int) -> None:
    w = worlds[seed]
    assert 2000 <= w.navigable_area <= 4000
    n, _ = cv2.connectedComponents(w.nav.astype(np.uint8), connectivity=4)
    assert n - 1 == 1
    ys, xs = np.nonzero(w.nav)
    assert xs.min() >= 5 and xs.max() + 1 <= 195 and ys.min() >= 5 and ys.max() + 1 <= 195


@pytest.mark.parametrize("seed", SEEDS)
def test_canyon_widths(worlds: dict[int, World], seed: int) -> None:
    w = worlds[seed]
    clear = cv2.distanceTransform(w.nav.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    ys, xs = np.mgrid[0:200, 0:200]
    sx, sy = w.start_pos
    away = (xs + 0.5 - sx) ** 2 + (ys + 0.5 - sy) ** 2 > 30 ** 2
    # no canyon far from the centre is wider than ~15 m (inscribed radius <= 8 cells)
    assert clear[w.nav & away].max() <= 8.5
    # canyons are at least ~3 m wide: a 3x3 opening keeps almost all of the floor
    opened = cv2.morphologyEx(w.nav.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0
    assert opened.sum() >= 0.9 * w.navigable_area
    # dead ends exist: floor cells with floor on one side only along the skeleton are hard to
    # test directly; instead check that the floor reaches far from the centre in several ways
    assert away[w.nav].sum() > 500


@pytest.mark.parametrize("seed", SEEDS)
def test_spawn_points_at_wall_feet(worlds: dict[int, World], seed: int) -> None:
    w = worlds[seed]
    pts = w.spawn_points
    assert 25 <= len(pts) <= 35
    walls = (~w.nav & ~w.boulders).astype(np.uint8)
    near_wall = cv2.dilate(walls, np.ones((3, 3), np.uint8)) > 0
    for x, y in pts:
        assert w.is_navigable(x, y)
        assert near_wall[int(y), int(x)]
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    d[np.diag_indices(len(pts))] = np.inf
    assert d.min() >= 3.0
    # spread over the map, not clustered at the centre
    assert np.ptp(pts[:, 0]) > 40 or np.ptp(pts[:, 1]) > 40


@pytest.mark.parametrize("seed", SEEDS)
def test_start_in_open_centre(worlds: dict[int, World], seed: int) -> None:
    w = worlds[seed]
    x, y = w.start_pos
    assert w.is_navigable(x, y)
    clear = cv2.distanceTransform(w.nav.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    assert clear[int(y), int(x)] - 0.5 >= 2.0
    assert 5 <= x <= 195 and 5 <= y <= 195


def test_heights_walls_and_boulders(worlds: dict[int, World]) -> None:
    for w in worlds.values():
        assert np.all(w.height[w.nav] == 0)
        walls = ~w.nav & ~w.boulders
        hw = w.height[walls]
        assert hw.min() > 0 and hw.max() <= 40.5
        assert 3.0 <= np.median(hw) <= 40.0
        # rising with the distance from the floor
        d = cv2.distanceTransform((~w.nav & ~w.boulders).astype(np.uint8), cv2.DIST_L2, 5)
        assert np.median(w.height[walls & (d > 10)]) > 2 * np.median(w.height[walls & (d < 3)])
        # boulders: obstacle cells inside the floor area, 0.5-2 m (rounded at the rim)
        assert 30 <= w.boulders.sum() <= 300
        hb = w.height[w.boulders]
        assert hb.min() >= 0.5 * 0.67 - 1e-6 and hb.max() <= 2.0 + 1e-6
        assert not np.any(w.nav & w.boulders)


def test_queries_and_map_roundtrip(tmp_path: Path, worlds: dict[int, World]) -> None:
    w = worlds[0]
    assert not w.is_navigable(-1.0, 100.0) and not w.is_navigable(100.0, 200.0)
    x, y = w.start_pos
    assert w.is_navigable(x, y) and w.height_at(x, y) == 0.0
    bw = w.map_bw()
    assert bw.dtype == np.uint8 and set(np.unique(bw)) <= {0, 255}
    assert np.array_equal(bw > 0, w.nav)
    path = tmp_path / "map_bw.png"
    w.save_map_bw(path)
    loaded = World.from_map_bw(path)
    assert np.array_equal(loaded.nav, w.nav)
    assert loaded.navigable_area == w.navigable_area
    assert loaded.is_navigable(*loaded.start_pos)
    assert len(loaded.spawn_points) >= 25
    # A map with its own start: given in metres, checked against the map.
    own = World.from_map_bw(path, start_pos=(x + 0.25, y))
    assert own.start_pos == (x + 0.25, y)
    with pytest.raises(ValueError, match="not on a navigable cell"):
        World.from_map_bw(path, start_pos=(0.5, 0.5))


def test_mission_start_option_reaches_the_simulator(tmp_path: Path, worlds: dict[int, World]) -> None:
    from mission import run as mission
    from roversim.simulator import build_world

    path = tmp_path / "map_bw.png"
    worlds[0].save_map_bw(path)
    x, y = worlds[0].start_pos
    args = mission.build_parser().parse_args(["--world", str(path), "--start", str(x + 0.5), str(y)])
    cmd = mission.sim_command(4567, args, tmp_path / "report.json")
    assert cmd[cmd.index("--start") + 1:cmd.index("--start") + 3] == [str(x + 0.5), str(y)]
    assert build_world(path, start=tuple(args.start)).start_pos == (x + 0.5, y)


def test_from_real_map() -> None:
    needs_real_data()
    real = cv2.imread(str(REAL_MAP), cv2.IMREAD_GRAYSCALE) > 127
    w = World.from_map_bw(REAL_MAP, REAL_SPAWN)
    assert np.array_equal(w.nav, real)
    assert w.navigable_area == int(real.sum())
    assert w.start_pos == pytest.approx(UDACITY_START_POS)
    spawn = np.array(json.loads(REAL_SPAWN.read_text()), float)
    assert np.allclose(w.spawn_points, spawn)
    assert 20 <= w.boulders.sum() <= 0.1 * w.navigable_area or w.boulders.sum() < 20
    # without a spawn file, points are derived at wall feet
    w2 = World.from_map_bw(REAL_MAP)
    assert 25 <= len(w2.spawn_points) <= 35
    assert all(w2.is_navigable(x, y) for x, y in w2.spawn_points)
    assert np.array_equal(World.from_map_bw(REAL_MAP).height, w2.height)  # deterministic


def test_flat_world() -> None:
    w = World.flat()
    assert w.is_navigable(100, 100) and not w.is_navigable(2, 100)
    assert w.height[0, 0] > 10


def test_committed_ground_truth_is_the_default_world():
    """calibration_images/map_bw.png scores the default world (rover_drive.py,
    the mission): it must be what tools/make_calibration_images.py writes."""
    committed = cv2.imread(str(Path(__file__).resolve().parents[1] / "calibration_images" / "map_bw.png"),
                           cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(committed, World.default().map_bw())


def test_spawn_points_deep_in_black_cells_are_joined_to_the_floor(tmp_path: Path) -> None:
    """Unity's samples are always on reachable floor; the map can put one metres into a wall
    (Udacity's (109.0, 102.0) is 1.8 m in). Such a spot gets a channel to the nearest floor, in
    what the camera sees and what the rover collides with (``fine_floor``)."""
    from scipy import ndimage

    from roversim.camera import Renderer

    img = np.zeros((World.SIZE, World.SIZE), np.uint8)
    img[60:140, 60:100] = 255  # a room; its east wall is 40 m thick
    path, spawn = tmp_path / "map_bw.png", tmp_path / "spawn.json"
    cv2.imwrite(str(path), img)
    spawn.write_text(json.dumps([[104.0, 100.0], [100.5, 80.0]]))  # 4 m into the wall; at its foot
    world = World.from_map_bw(path, spawn, start_pos=(80.0, 100.0))
    fine = 10
    floor, _ = world.fine_floor(fine, Renderer.OUTLINE_SMOOTH, Renderer.FLOOR_GROW, Renderer.SPAWN_CLEAR,
                                Renderer.SPAWN_TURN_ROOM)
    labels, _ = ndimage.label(floor)
    room = labels[100 * fine, 80 * fine]
    assert labels[100 * fine, 104 * fine] == room  # joined to the room's floor
    width = floor[95 * fine:105 * fine, 102 * fine].sum() / fine  # the channel, 2 m from the room
    # wide enough for the rover to turn in place in it (one as narrow as the sample disc trapped it)
    assert 2 * Renderer.SPAWN_TURN_ROOM - 0.2 <= width <= 2 * Renderer.SPAWN_TURN_ROOM + 0.2
    assert not floor[110 * fine, 104 * fine]  # the rest of the wall stays a wall
