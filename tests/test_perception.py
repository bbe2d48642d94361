"""Unit tests for perception.py (report sections 2.2 and 2.3.1, Listings 2-10).

Expectations are computed by hand from the calibration (SOURCE -> DESTINATION,
10 px = 1 m, rover at the bottom centre of the 320x160 top-down view) and
from the listings' formulas; OpenCV is only used as an oracle for the
perspective mapping of single points.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

import perception
from conftest import requires_udacity, udacity_dir
from perception import (
    DESTINATION, FOV_MASK, SOURCE, color_thresh, perception_step, perspect_transform,
    pix_to_world, rock_thresh, rotate_pix, rover_coords, segment, to_polar_coords,
    translate_pix, update_worldmap, warp_matrix, world_cells,
)
from supporting_functions import WORLD_SIZE, RoverState

H, W = 160, 320
SAND = (220, 200, 180)  # navigable: every channel > 165
WALL = (36, 24, 20)  # obstacle: every channel <= 135
GOLD = (147, 122, 3)  # a rock sample


def blank(color=(0, 0, 0)) -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    img[:] = color
    return img


def forward_map(col: float, row: float) -> tuple[float, float]:
    """Where the warp sends camera pixel (col, row): (col, row) in the top-down view."""
    out = cv2.perspectiveTransform(np.float32([[[col, row]]]), warp_matrix())
    return float(out[0, 0, 0]), float(out[0, 0, 1])


def inverse_map(col: float, row: float) -> tuple[float, float]:
    """The camera pixel (col, row) a top-down pixel is sampled from."""
    out = cv2.perspectiveTransform(np.float32([[[col, row]]]), np.linalg.inv(warp_matrix()))
    return float(out[0, 0, 0]), float(out[0, 0, 1])


def cells(worldmap: np.ndarray, channel: int) -> set[tuple[int, int]]:
    """The (x, y) world cells whose ``channel`` is nonzero."""
    return {(int(x), int(y)) for y, x in np.argwhere(worldmap[:, :, channel] > 0)}


# --------------------------------------------------------------------------- #
# Perspective transform (Listings 1-2)
# --------------------------------------------------------------------------- #
def test_destination_is_the_1m_square_in_front_of_the_rover():
    # 10 px square, bottom edge 6 px above the image bottom, centred on column 160.
    assert DESTINATION.tolist() == [[155, 154], [165, 154], [165, 144], [155, 144]]
    assert SOURCE.tolist() == [[14, 140], [301, 140], [200, 96], [118, 96]]


def test_matrix_maps_source_points_to_destination():
    m = warp_matrix()
    assert m.shape == (3, 3)
    for (sx, sy), (dx, dy) in zip(SOURCE, DESTINATION):
        hx, hy, hw = m @ np.array([sx, sy, 1.0])
        assert hx / hw == pytest.approx(dx, abs=1e-3)
        assert hy / hw == pytest.approx(dy, abs=1e-3)
    mapped = cv2.perspectiveTransform(SOURCE.reshape(-1, 1, 2), m).reshape(-1, 2)
    np.testing.assert_allclose(mapped, DESTINATION, atol=1e-3)


@pytest.mark.parametrize("i", range(4))
def test_warp_moves_a_bright_blob_from_a_source_point_to_its_destination(i):
    col, row = (int(v) for v in SOURCE[i])
    img = blank()
    img[row - 2:row + 3, col - 2:col + 3] = (255, 200, 100)
    warped = perspect_transform(img)
    assert warped.shape == (H, W, 3) and warped.dtype == np.uint8
    for j, (dcol, drow) in enumerate(DESTINATION.astype(int)):
        expected = (255, 200, 100) if j == i else (0, 0, 0)
        assert tuple(int(v) for v in warped[drow, dcol]) == expected, (i, j)


def test_warp_keeps_single_channel_images_and_size():
    out = perspect_transform(np.full((H, W), 7, np.uint8))
    assert out.shape == (H, W)
    assert out[150, 160] == 7
    assert out[159, 0] == 0  # blind spot


def test_warp_matrix_is_cached():
    assert warp_matrix() is warp_matrix()
    assert warp_matrix(SOURCE.copy(), DESTINATION.copy()) is warp_matrix()
    other = warp_matrix(SOURCE, DESTINATION + np.float32([1, 0]))
    assert other is not warp_matrix()
    assert not np.allclose(other, warp_matrix())


def test_perception_step_does_not_recompute_the_matrix(monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("cv2.getPerspectiveTransform called per frame")

    monkeypatch.setattr(cv2, "getPerspectiveTransform", boom)
    img = blank(WALL)
    img[90:, :] = SAND
    rover = RoverState(img=img, pos=(100.0, 100.0), yaw=0.0)
    perception_step(rover)  # must not raise
    perspect_transform(img)
    assert rover.nav_angles.size > 0


def test_fov_mask_geometry():
    # The camera sees everything up to its horizon at the top of the top-down
    # view (top corners sample camera pixel ~(43, 80), inside the frame); the
    # blind spots are the two triangles at the bottom corners and the strip
    # right in front of the rover, below warped row 154 (camera row 159).
    assert FOV_MASK.shape == (H, W) and FOV_MASK.dtype == np.uint8
    assert set(np.unique(FOV_MASK)) == {0, 1}
    assert FOV_MASK[159, 0] == 0 and FOV_MASK[159, 319] == 0
    assert FOV_MASK[120, 0] == 0 and FOV_MASK[120, 319] == 0
    assert FOV_MASK[154, 160] == 1  # just above the bottom centre
    assert FOV_MASK[150, 160] == 1 and FOV_MASK[144, 155] == 1
    assert FOV_MASK[157, 160] == 0  # closer than the camera's bottom row
    assert FOV_MASK[0, 0] == 1 and FOV_MASK[0, 319] == 1 and FOV_MASK[0, 160] == 1
    with pytest.raises(ValueError):
        FOV_MASK[0, 0] = 0  # read-only constant


# --------------------------------------------------------------------------- #
# Colour thresholds (Listing 3, section 2.2.3)
# --------------------------------------------------------------------------- #
def test_color_thresh_is_strict_per_channel():
    img = np.uint8([[[161, 161, 161], [160, 161, 161], [161, 160, 161], [161, 161, 160],
                     [160, 160, 160], [255, 255, 255], [0, 0, 0], [200, 255, 161]]])
    out = color_thresh(img, (160, 160, 160))
    assert out.dtype == np.uint8
    assert out.tolist() == [[1, 0, 0, 0, 0, 1, 0, 1]]


def test_color_thresh_per_channel_thresholds_and_default():
    img = np.uint8([[[11, 21, 31], [10, 21, 31], [11, 20, 31], [11, 21, 30]]])
    assert color_thresh(img, (10, 20, 30)).tolist() == [[1, 0, 0, 0]]
    assert color_thresh(np.uint8([[[161, 161, 161], [160, 200, 200]]])).tolist() == [[1, 0]]


def test_color_thresh_at_255_is_never_true():
    img = np.full((2, 3, 3), 255, np.uint8)
    assert color_thresh(img, (255, 0, 0)).tolist() == [[0, 0, 0], [0, 0, 0]]


def test_rock_thresh_gold_sand_wall():
    img = np.uint8([[GOLD, (238, 216, 202), WALL, (255, 255, 255), (0, 0, 0)]])
    assert rock_thresh(img).tolist() == [[1, 0, 0, 0, 0]]
    assert rock_thresh(img).dtype == np.uint8


# --------------------------------------------------------------------------- #
# Coordinate transforms (Listings 5-9)
# --------------------------------------------------------------------------- #
def test_rover_coords_of_single_pixels():
    img = np.zeros((H, W), np.uint8)
    img[150, 170] = 1
    x, y = rover_coords(img)
    assert x.tolist() == [10.0] and y.tolist() == [-10.0]
    img[:] = 0
    img[0, 0] = 1
    img[159, 160] = 1
    x, y = rover_coords(img)
    assert x.tolist() == [160.0, 1.0]
    assert y.tolist() == [160.0, 0.0]


def test_to_polar_coords_known_values():
    dist, ang = to_polar_coords(np.array([3.0, 0.0, 10.0, -1.0]), np.array([4.0, 2.0, -10.0, 0.0]))
    np.testing.assert_allclose(dist, [5.0, 2.0, math.sqrt(200), 1.0])
    np.testing.assert_allclose(ang, [math.atan2(4, 3), math.pi / 2, -math.pi / 4, math.pi])


@pytest.mark.parametrize("yaw, point, expected", [
    (90, (1.0, 0.0), (0.0, 1.0)),
    (90, (0.0, 1.0), (-1.0, 0.0)),
    (180, (1.0, 0.0), (-1.0, 0.0)),
    (270, (2.0, 3.0), (3.0, -2.0)),
    (45, (1.0, 1.0), (0.0, math.sqrt(2))),
    (0, (5.0, -7.0), (5.0, -7.0)),
])
def test_rotate_pix(yaw, point, expected):
    xr, yr = rotate_pix(np.array([point[0]]), np.array([point[1]]), yaw)
    assert xr[0] == pytest.approx(expected[0], abs=1e-12)
    assert yr[0] == pytest.approx(expected[1], abs=1e-12)


def test_translate_pix_scales_then_offsets():
    x, y = translate_pix(np.array([10.0, 0.0]), np.array([-20.0, 5.0]), 100.0, 50.0, 10)
    assert x.tolist() == [101.0, 100.0]
    assert y.tolist() == [48.0, 50.5]


def test_pix_to_world_truncates_and_clips():
    xpix = np.array([15.0, 19.9, -2000.0, 2000.0, 0.0])
    ypix = np.array([-5.0, 0.0, 0.0, 0.0, 3000.0])
    x, y = pix_to_world(xpix, ypix, 100.0, 100.0, 0.0, WORLD_SIZE, 10)
    assert x.tolist() == [101, 101, 0, 199, 100]  # 101.5 -> 101, 101.99 -> 101
    assert y.tolist() == [99, 100, 100, 100, 199]  # 99.5 -> 99, 400 -> 199
    assert np.issubdtype(x.dtype, np.integer) and np.issubdtype(y.dtype, np.integer)
    # yaw 90: forward (x) becomes +y in the world, left (y) becomes -x.
    x, y = pix_to_world(np.array([20.0]), np.array([10.0]), 50.0, 60.0, 90.0, WORLD_SIZE, 10)
    assert (int(x[0]), int(y[0])) == (49, 62)


@pytest.mark.parametrize("pose", [(100.0, 100.0, 0.0), (37.3, 150.8, 33.3),
                                  (5.0, 195.0, 271.9), (199.5, 0.5, 359.99),
                                  (120.25, 80.75, 180.0)])
def test_world_cells_equals_rover_coords_plus_pix_to_world(pose):
    xpos, ypos, yaw = pose
    xw, yw = world_cells(xpos, ypos, yaw)
    assert xw.shape == (H, W) and yw.shape == (H, W)
    xp, yp = rover_coords(np.ones((H, W), np.uint8))
    ex, ey = pix_to_world(xp, yp, xpos, ypos, yaw, WORLD_SIZE, 10)
    np.testing.assert_array_equal(xw.ravel(), ex)
    np.testing.assert_array_equal(yw.ravel(), ey)


def test_world_cells_hand_values_at_yaw_0():
    xw, yw = world_cells(100.0, 100.0, 0.0)
    # row 150, col 170 -> 1 m ahead, 1 m right.
    assert (xw[150, 170], yw[150, 170]) == (101, 99)
    # row 0, col 0 -> 16 m ahead, 16 m left.
    assert (xw[0, 0], yw[0, 0]) == (116, 116)


# --------------------------------------------------------------------------- #
# Segmentation (Listing 4)
# --------------------------------------------------------------------------- #
def synthetic_frame() -> np.ndarray:
    """Dark wall above camera row 90 (incl. the far ground), sand below, a gold blob."""
    img = blank(WALL)
    img[90:, :] = SAND
    img[92:100, 140:181] = GOLD
    return img


def test_segment_masks_on_a_synthetic_frame():
    img = synthetic_frame()
    warped, nav, obstacles, rock = segment(img)
    np.testing.assert_array_equal(warped, perspect_transform(img))
    for m in (nav, obstacles, rock):
        assert m.shape == (H, W) and m.dtype == np.uint8
        assert set(np.unique(m)) <= {0, 1}

    # Near ground in front of the rover: sand.
    col, row = inverse_map(160, 152)
    assert row > 110  # sampled from the sand below the blob
    assert (nav[152, 160], obstacles[152, 160], rock[152, 160]) == (1, 0, 0)
    # Far ground (top of the top-down view): the wall colour.
    col, row = inverse_map(160, 10)
    assert row < 90
    assert (nav[10, 160], obstacles[10, 160], rock[10, 160]) == (0, 1, 0)
    # The gold blob's centre: rock, not navigable, and NOT an obstacle even
    # though gold (G = 122) fails the obstacle threshold.
    bcol, brow = (int(round(v)) for v in forward_map(160, 96))
    assert (nav[brow, bcol], obstacles[brow, bcol], rock[brow, bcol]) == (0, 0, 1)
    assert color_thresh(warped, (135, 135, 135))[brow, bcol] == 0  # it was a candidate
    # Bottom corners are the blind spot: warped black, yet no obstacle.
    assert warped[159, 0].tolist() == [0, 0, 0]
    assert obstacles[159, 0] == 0 and obstacles[159, 319] == 0 and obstacles[158, 160] == 0

    assert np.count_nonzero(nav) > 300 and np.count_nonzero(obstacles) > 10000
    assert np.count_nonzero(rock) > 20
    # Invariants: nothing outside the camera's view, no overlaps.
    assert not np.any(obstacles & (FOV_MASK ^ 1))
    assert not np.any(obstacles & nav)
    assert not np.any(obstacles & rock)
    assert not np.any(nav & (FOV_MASK ^ 1))


def test_segment_all_wall_frame_obstacles_are_exactly_the_fov():
    _, nav, obstacles, rock = segment(blank(WALL))
    np.testing.assert_array_equal(obstacles, FOV_MASK)
    assert not nav.any() and not rock.any()


def test_segment_all_sand_frame_has_no_obstacles():
    # obstacles_temp is 1 in the blind spot (black), the cone removes all of it.
    _, nav, obstacles, rock = segment(blank(SAND))
    assert not obstacles.any() and not rock.any()
    assert nav[150, 160] == 1 and nav[0, 0] == 1
    assert nav[159, 0] == 0


def test_segment_mid_grey_is_neither_navigable_nor_obstacle():
    # 150 is above the obstacle threshold and below the navigable one. Only
    # the one-pixel fringe of the camera's view, where the warp blends the
    # grey with the black outside, can fall below 135.
    _, nav, obstacles, rock = segment(blank((150, 150, 150)))
    assert not nav.any() and not rock.any()
    interior = cv2.erode(FOV_MASK, np.ones((3, 3), np.uint8), borderValue=1)
    assert not np.any(obstacles & interior)
    assert np.count_nonzero(obstacles) < 100


# --------------------------------------------------------------------------- #
# World map update (Listing 10)
# --------------------------------------------------------------------------- #
def xy(*points):
    return (np.array([p[0] for p in points], dtype=int), np.array([p[1] for p in points], dtype=int))


def empty():
    return xy()


def new_map() -> np.ndarray:
    return np.zeros((WORLD_SIZE, WORLD_SIZE, 3), np.float32)


def test_update_worldmap_obstacle_counts_once_per_cell_per_frame():
    wm = new_map()
    update_worldmap(wm, empty(), xy((5, 3), (5, 3), (5, 3), (7, 9)), empty())
    assert wm[3, 5, 0] == 2 and wm[9, 7, 0] == 2
    assert np.count_nonzero(wm) == 2
    update_worldmap(wm, empty(), xy((5, 3), (5, 3)), empty())
    assert wm[3, 5, 0] == 4 and wm[9, 7, 0] == 2


def test_update_worldmap_indexes_y_then_x():
    wm = new_map()
    update_worldmap(wm, xy((10, 20)), empty(), empty())
    assert wm[20, 10, 2] == 255 and wm[10, 20, 2] == 0


def test_update_worldmap_navigable_resets_red_and_sets_blue():
    wm = new_map()
    wm[3, 5, 0] = 6
    update_worldmap(wm, xy((5, 3), (5, 3)), empty(), empty())
    assert wm[3, 5].tolist() == [0, 0, 255]


def test_update_worldmap_rock_sets_green():
    wm = new_map()
    wm[8, 4, 0] = 2
    update_worldmap(wm, empty(), empty(), xy((4, 8), (4, 8), (6, 1)))
    assert wm[8, 4].tolist() == [2, 255, 0]
    assert wm[1, 6].tolist() == [0, 255, 0]


def test_update_worldmap_obstacle_resets_blue():
    wm = new_map()
    wm[9, 7, 2] = 255
    update_worldmap(wm, empty(), xy((7, 9)), empty())
    assert wm[9, 7].tolist() == [2, 0, 0]


def test_update_worldmap_navigable_wins_over_obstacle_in_same_frame():
    wm = new_map()
    wm[2, 1, 0] = 10
    update_worldmap(wm, xy((1, 2)), xy((1, 2), (1, 2), (3, 3)), empty())
    assert wm[2, 1].tolist() == [0, 0, 255]
    assert wm[3, 3].tolist() == [2, 0, 0]
    assert np.count_nonzero(wm) == 2


def test_update_worldmap_cells_takes_flat_indices():
    wm = new_map()
    perception.update_worldmap_cells(
        wm, np.array([20 * WORLD_SIZE + 10]), np.array([3 * WORLD_SIZE + 5] * 3),
        np.array([199 * WORLD_SIZE + 199]))
    assert wm[20, 10].tolist() == [0, 0, 255]
    assert wm[3, 5].tolist() == [2, 0, 0]
    assert wm[199, 199].tolist() == [0, 255, 0]
    assert np.count_nonzero(wm) == 3


# --------------------------------------------------------------------------- #
# perception_step
# --------------------------------------------------------------------------- #
# A white 3x3 block in the camera image, and the world cell (x, y) it must
# land in for pos (100, 100). Derivation (for the test itself, below): the
# block centre warps to top-down (col, row); rover frame x = 160 - row,
# y = 160 - col (px); /10 -> metres; yaw 0: (x, y); yaw 90: (-y, x);
# yaw 180: (-x, -y); + pos; truncate.
#   camera (row 90, col 137) -> top-down (col 155.9, row 136.8): x 23.2, y 4.1 px
#   camera (row 90, col 228) -> top-down (col 171.4, row 136.8): x 23.2, y -11.4 px
BLOB_CASES = [
    ((90, 137), 0.0, (102, 100)),
    ((90, 137), 90.0, (99, 102)),
    ((90, 137), 180.0, (97, 99)),
    ((90, 228), 0.0, (102, 98)),
    ((90, 228), 90.0, (101, 102)),
]


@pytest.mark.parametrize("camera_px, yaw, expected_cell", BLOB_CASES)
def test_perception_step_puts_a_white_blob_in_the_right_world_cell(camera_px, yaw, expected_cell):
    r, c = camera_px
    wcol, wrow = forward_map(c, r)
    xr, yr = 160 - wrow, 160 - wcol
    world = {0.0: (xr, yr), 90.0: (-yr, xr), 180.0: (-xr, -yr)}[yaw]
    derived = (int(100 + world[0] / 10), int(100 + world[1] / 10))
    assert derived == expected_cell  # the hand derivation above

    img = blank()
    img[r - 1:r + 2, c - 1:c + 2] = 255
    rover = RoverState(img=img, pos=(100.0, 100.0), yaw=yaw)
    perception_step(rover)
    assert cells(rover.worldmap, 2) == {expected_cell}
    x, y = expected_cell
    assert rover.worldmap[y, x].tolist() == [0, 0, 255]
    assert rover.nav_angles.size > 0 and rover.nav_angles.size == rover.nav_dists.size
    # The navigable pixels are where the block warped to (distance ~ 23-24 px).
    assert np.all(np.abs(rover.nav_dists - math.hypot(xr, yr)) < 3)
    assert rover.mode == "forward"


def test_perception_step_vision_image_and_polar_view(monkeypatch):
    nav = np.zeros((H, W), np.uint8)
    nav[150, 170] = 1
    nav[100:110, 140:150] = 1
    obstacles = np.zeros((H, W), np.uint8)
    obstacles[20:30, 10:20] = 1
    rock = np.zeros((H, W), np.uint8)
    rock[140, 160] = 1
    monkeypatch.setattr(perception, "segment",
                        lambda img: (np.zeros((H, W, 3), np.uint8), nav, obstacles, rock))
    rover = RoverState(img=blank(), pos=(100.0, 100.0), yaw=0.0)
    perception_step(rover)
    assert np.array_equal(rover.vision_image[:, :, 0], obstacles * 255)
    assert np.array_equal(rover.vision_image[:, :, 1], rock * 255)
    assert np.array_equal(rover.vision_image[:, :, 2], nav * 255)
    dists, angles = to_polar_coords(*rover_coords(nav))
    np.testing.assert_allclose(rover.nav_dists, dists)
    np.testing.assert_allclose(rover.nav_angles, angles)
    assert rover.nav_angles.size == 101
    # Pixel (150, 170) is the last one in row-major order: 10 ahead, 10 right.
    assert rover.nav_dists[-1] == pytest.approx(math.sqrt(200))
    assert rover.nav_angles[-1] == pytest.approx(-math.pi / 4)
    # World map: (150, 170) -> cell (101, 99); the obstacle block is far left.
    assert (101, 99) in cells(rover.worldmap, 2)
    assert rover.worldmap[99, 101, 2] == 255
    assert cells(rover.worldmap, 1) == {(102, 100)}  # rock at 2 m ahead
    assert cells(rover.worldmap, 0) == {(113, 114), (114, 114), (113, 115), (114, 115)}
    assert rover.mode == "forward"  # 1 rock pixel: no trigger


def fake_segment(monkeypatch, n_rock: int):
    """Make segment() report ``n_rock`` rock pixels on row 150 from column 150 on."""
    rock = np.zeros((H, W), np.uint8)
    rock[150, 150:150 + n_rock] = 1
    nav = np.zeros((H, W), np.uint8)
    nav[140:150, 150:170] = 1
    monkeypatch.setattr(perception, "segment",
                        lambda img: (np.zeros((H, W, 3), np.uint8), nav, np.zeros((H, W), np.uint8), rock))
    return rock


def run(mode="forward", rock_spot_count=0, rock_angles=None) -> RoverState:
    rover = RoverState(img=blank(), pos=(100.0, 100.0), yaw=0.0, mode=mode)
    rover.rock_spot_count = rock_spot_count
    rover.rock_angles = rock_angles
    return perception_step(rover)


def test_rock_trigger_above_20_pixels(monkeypatch):
    fake_segment(monkeypatch, 21)  # columns 150..170: y = 10 .. -10, x = 10
    rover = run("forward", rock_spot_count=123)
    assert rover.mode == "rocking"
    assert rover.rock_spot_count == 0
    assert len(rover.rock_angles) == 21 and len(rover.rock_dists) == 21
    assert float(np.mean(rover.rock_angles)) == pytest.approx(0.0, abs=1e-12)  # symmetric
    assert float(np.max(rover.rock_angles)) == pytest.approx(math.pi / 4)
    assert float(np.min(rover.rock_dists)) == pytest.approx(10.0)


def test_rock_trigger_from_stop_mode(monkeypatch):
    fake_segment(monkeypatch, 25)
    assert run("stop").mode == "rocking"


def test_rock_trigger_resets_count_when_rocking(monkeypatch):
    fake_segment(monkeypatch, 30)
    rover = run("rocking", rock_spot_count=150)
    assert rover.mode == "rocking" and rover.rock_spot_count == 0
    assert len(rover.rock_angles) == 30


def test_exactly_20_rock_pixels_do_not_trigger(monkeypatch):
    fake_segment(monkeypatch, 20)
    rover = run("forward", rock_spot_count=5)
    assert rover.mode == "forward"
    assert rover.rock_spot_count == 5
    assert rover.rock_angles is None


def test_rock_does_not_override_stuck(monkeypatch):
    fake_segment(monkeypatch, 40)
    rover = run("stuck", rock_spot_count=5)
    assert rover.mode == "stuck"
    assert rover.rock_spot_count == 5
    assert rover.rock_angles is None


@pytest.mark.parametrize("n_rock", [0, 20])
def test_rocking_without_the_rock_counts_and_steers_straight(monkeypatch, n_rock):
    fake_segment(monkeypatch, n_rock)
    rover = run("rocking", rock_spot_count=7, rock_angles=np.array([0.3, 0.4]))
    assert rover.mode == "rocking"
    assert rover.rock_spot_count == 8
    assert np.all(rover.rock_angles == 0) and np.size(rover.rock_angles) == 1
    perception_step(rover)
    assert rover.rock_spot_count == 9


def test_perception_step_real_segmentation_of_a_gold_blob():
    img = blank(SAND)
    img[92:100, 140:181] = GOLD  # about 1.5-2 m ahead, centred
    rover = perception_step(RoverState(img=img, pos=(100.0, 100.0), yaw=0.0))
    assert rover.mode == "rocking"
    assert np.count_nonzero(rover.vision_image[:, :, 1]) > 20
    # The blob is centred on column 160: the rock is straight ahead.
    assert abs(math.degrees(float(np.mean(rover.rock_angles)))) < 3
    rock_cells = cells(rover.worldmap, 1)
    assert rock_cells and all(101 <= x <= 103 and 99 <= y <= 100 for x, y in rock_cells)


def test_perception_step_accumulates_obstacle_evidence_over_frames():
    img = blank(WALL)
    img[90:, :] = SAND
    rover = RoverState(img=img, pos=(100.0, 100.0), yaw=0.0)
    perception_step(rover)
    red_once = rover.worldmap[:, :, 0].copy()
    assert red_once.max() == 2
    perception_step(rover)
    np.testing.assert_array_equal(rover.worldmap[:, :, 0], 2 * red_once)
    # Obstacles are far ahead, navigable near: the cell 1 m ahead is navigable.
    assert rover.worldmap[100, 101].tolist() == [0, 0, 255]


# --------------------------------------------------------------------------- #
# Real Udacity calibration images
# --------------------------------------------------------------------------- #
def load_calibration(name: str) -> np.ndarray:
    path = udacity_dir() / "calibration_images" / name
    if not path.is_file():
        pytest.skip(f"{path} not found")
    bgr = cv2.imread(str(path))
    assert bgr is not None and bgr.shape == (H, W, 3)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


@requires_udacity
def test_real_rock_image_is_detected_straight_ahead():
    rover = RoverState(img=load_calibration("example_rock1.jpg"), pos=(100.0, 100.0), yaw=0.0)
    perception_step(rover)
    assert rover.mode == "rocking"
    assert len(rover.rock_angles) > 20
    assert rover.rock_spot_count == 0
    assert abs(math.degrees(float(np.mean(rover.rock_angles)))) < 5  # near the image centre
    assert 10 < float(np.mean(rover.rock_dists)) < 30  # 1-3 m ahead
    assert rover.nav_angles.size > 500


@requires_udacity
def test_real_grid_image_square_lands_at_destination():
    grey = perspect_transform(load_calibration("example_grid1.jpg")).mean(axis=2)
    # Vertical grid lines of the 1 m square: darkest columns at 155 and 165.
    col_profile = grey[145:154, :].mean(axis=0)
    assert 151 + int(np.argmin(col_profile[151:159])) in (154, 155, 156)
    assert 161 + int(np.argmin(col_profile[161:169])) in (164, 165, 166)
    # Horizontal lines: far edge at row 144, near edge at row 154.
    row_profile = grey[:, 156:165].mean(axis=1)
    assert 140 + int(np.argmin(row_profile[140:150])) in (143, 144, 145)
    assert 150 + int(np.argmin(row_profile[150:155])) in (153, 154)
    # The lines are clearly darker than the inside of the square.
    inside = grey[146:152, 157:163].mean()
    assert col_profile[155] < inside - 30 and col_profile[165] < inside - 30
    assert row_profile[144] < inside - 15 and row_profile[154] < inside - 100


# --------------------------------------------------------------------------- #
# The fast paths compute exactly what the plain formulas compute
# --------------------------------------------------------------------------- #
def listing4_segment(img: np.ndarray):
    """Listing 4 literally (the code before optimising): the reference for ``segment``."""
    warped = perspect_transform(img)
    nav = color_thresh(warped, perception.NAV_THRESH)
    rock = rock_thresh(warped)
    obstacles_temp = np.logical_not(color_thresh(warped, perception.OBSTACLE_THRESH)).astype(np.uint8)
    obstacles_thresh = np.logical_not(color_thresh(img, perception.NAV_THRESH)).astype(np.uint8)
    cone = np.logical_not(perspect_transform(obstacles_thresh)).astype(np.uint8)
    cone = np.logical_and(obstacles_temp, cone).astype(np.uint8)
    obstacles = np.clip(obstacles_temp.astype(int) - cone - rock, 0, 1).astype(np.uint8)
    return warped, nav, obstacles, rock


def sample_images() -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    imgs = [synthetic_frame(), blank(SAND), blank(WALL), blank((255, 255, 255))]
    imgs += [rng.integers(0, 256, (H, W, 3), np.uint8) for _ in range(20)]
    # Smooth random scenes: large areas on both sides of every threshold.
    for _ in range(20):
        small = rng.integers(0, 256, (5, 10, 3), np.uint8)
        imgs.append(cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR))
    frames = udacity_dir() / "test_dataset" / "IMG"
    if frames.is_dir():
        for path in sorted(frames.iterdir())[::10]:
            imgs.append(cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB))
    return imgs


def test_segment_equals_listing_4_literally():
    for img in sample_images():
        got, expected = segment(img), listing4_segment(img)
        for a, b in zip(got, expected):
            assert a.dtype == np.uint8 and a.shape == b.shape
            np.testing.assert_array_equal(a, b)


def test_rgba_warp_gives_each_channel_as_if_warped_alone():
    rng = np.random.default_rng(3)
    for img in sample_images()[:30]:
        alpha = rng.integers(0, 2, (H, W), np.uint8)
        warped = perspect_transform(np.dstack([img, alpha]))
        np.testing.assert_array_equal(warped[:, :, :3], perspect_transform(img))
        np.testing.assert_array_equal(warped[:, :, 3], perspect_transform(alpha))


def test_masks_and_warp_are_zero_outside_the_support():
    outside = ~perception.SUPPORT
    assert 0.5 < perception.SUPPORT.mean() < 0.8
    for img in sample_images():
        warped, nav, obstacles, rock = segment(img)
        assert not warped[outside].any()
        assert not (nav[outside].any() or obstacles[outside].any() or rock[outside].any())


def test_segmentation_is_a_read_only_tuple():
    seg = segment(synthetic_frame())
    assert isinstance(seg, tuple) and len(seg) == 4
    for a in seg:
        with pytest.raises(ValueError):
            a[0, 0] = 1
    with pytest.raises(ValueError):
        seg.nav_polar[1][0] = 1.0


POSES = [(100.0, 100.0, 0.0), (37.3, 150.8, 33.3), (5.0, 195.0, 271.9), (199.5, 0.5, 359.99),
         (120.25, 80.75, 180.0), (-50.0, 300.0, 12.0), (1e6, -1e6, 90.0), (0.0, 0.0, 225.0)]


def test_support_world_cells_equal_pix_to_world():
    rng = np.random.default_rng(5)
    poses = POSES + [tuple(rng.uniform([-10, -10, 0], [210, 210, 360])) for _ in range(300)]
    for pose in poses:
        got = perception._support_world_cells(*pose)
        expected = pix_to_world(perception._SUPPORT_X, perception._SUPPORT_Y, *pose, WORLD_SIZE, 10)
        np.testing.assert_array_equal(got[0], expected[0])
        np.testing.assert_array_equal(got[1], expected[1])


def unique_cells(mask: np.ndarray, pose) -> np.ndarray:
    x, y = pix_to_world(*rover_coords(mask), *pose, WORLD_SIZE, 10)
    return np.unique(y * WORLD_SIZE + x)


def test_segmentation_world_cells_are_the_masks_unique_cells():
    rng = np.random.default_rng(6)
    for img in sample_images()[::3]:
        seg = segment(img)
        for pose in POSES[:5] + [tuple(rng.uniform([0, 0, 0], [200, 200, 360]))]:
            got = seg.world_cells(*pose)
            assert got is seg.world_cells(*pose)  # kept for the repeated telemetry
            for cells_, mask in zip(got, seg[1:]):
                np.testing.assert_array_equal(cells_, unique_cells(mask, pose))


def test_perception_step_with_a_segmentation_equals_the_plain_tuple_path():
    for img in sample_images()[::4]:
        seg = segment(img)
        for pose in POSES[:4]:
            fast = RoverState(img=img, pos=pose[:2], yaw=pose[2])
            plain = RoverState(img=img, pos=pose[:2], yaw=pose[2])
            for _ in range(3):  # repeated telemetries: obstacle evidence grows the same way
                perception_step(fast, segmentation=seg)
                perception_step(plain, segmentation=tuple(seg))
                np.testing.assert_array_equal(fast.worldmap, plain.worldmap)
                np.testing.assert_array_equal(fast.vision_image, plain.vision_image)
                np.testing.assert_array_equal(fast.nav_dists, plain.nav_dists)
                np.testing.assert_array_equal(fast.nav_angles, plain.nav_angles)
                assert fast.mode == plain.mode and fast.rock_spot_count == plain.rock_spot_count
                np.testing.assert_array_equal(np.asarray(fast.rock_angles, float),
                                              np.asarray(plain.rock_angles, float))
