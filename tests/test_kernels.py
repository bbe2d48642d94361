"""Each compiled kernel (compiled/kernels.py) equals the NumPy formula it replaces, bit for bit."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from compiled import kernels
import perception
from perception import pix_to_world, rover_coords, segment
from supporting_functions import WORLD_SIZE

from test_perception import POSES, sample_images

EDGE_POSES = POSES + [(100.0, 100.0, 90.0), (100.0, 100.0, 359.99), (0.3, 100.0, 180.0),
                      (199.9, 199.9, 45.0), (2.0, 198.0, 135.0), (100.0, 0.0, 270.0)]


def numpy_unique_cells(mask: np.ndarray, pose) -> np.ndarray:
    """rover_coords + pix_to_world of a mask, as sorted unique flat cells."""
    x, y = pix_to_world(*rover_coords(mask), *pose, WORLD_SIZE, 10)
    return np.unique(y * WORLD_SIZE + x)


def kernel_cells(masks, pose):
    cos, sin = perception._yaw_cos_sin(pose[2])
    return kernels.support_cells(*(np.ascontiguousarray(m).ravel() for m in masks),
                                 perception._SUPPORT_INDEX, perception._SUPPORT_X,
                                 perception._SUPPORT_Y, cos, sin, float(pose[0]),
                                 float(pose[1]), 10.0, WORLD_SIZE)


def random_masks(rng, density):
    return [((rng.random(perception.SUPPORT.shape) < density) & perception.SUPPORT)
            .astype(np.uint8) for _ in range(3)]


def test_support_cells_equal_pix_to_world_on_real_frames():
    rng = np.random.default_rng(21)
    for img in sample_images()[::2]:
        masks = segment(img)[1:]
        for pose in EDGE_POSES[:8] + [tuple(rng.uniform([0, 0, 0], [200, 200, 360]))]:
            for got, mask in zip(kernel_cells(masks, pose), masks):
                assert got.dtype == np.int64
                np.testing.assert_array_equal(got, numpy_unique_cells(mask, pose))


@pytest.mark.parametrize("density", [0.0, 0.001, 0.3, 1.0])
def test_support_cells_equal_pix_to_world_on_random_masks_and_edge_poses(density):
    rng = np.random.default_rng(22)
    poses = EDGE_POSES + [tuple(rng.uniform([-20, -20, 0], [220, 220, 360])) for _ in range(60)]
    for pose in poses:
        masks = random_masks(rng, density)
        for got, mask in zip(kernel_cells(masks, pose), masks):
            np.testing.assert_array_equal(got, numpy_unique_cells(mask, pose))


def test_support_cells_of_empty_masks_are_empty():
    empty = np.zeros(perception.SUPPORT.shape, np.uint8)
    for got in kernel_cells([empty] * 3, (100.0, 100.0, 0.0)):
        assert got.size == 0 and got.dtype == np.int64


def numpy_update(worldmap, nav, obstacle, rock):
    cells = worldmap.reshape(-1, 3)
    cells[obstacle, 0] += 2
    cells[nav, 0] = 0
    cells[rock, 1] = 255
    cells[obstacle, 2] = 0
    cells[nav, 2] = 255


def test_update_unique_cells_equals_listing_10():
    rng = np.random.default_rng(23)
    for trial in range(40):
        worldmap = np.zeros((200, 200, 3), np.float32)
        worldmap[..., 0] = rng.integers(0, 3, (200, 200)) * rng.choice([2.0, 16777216.0, 0.5])
        worldmap[..., 1:] = rng.choice([0, 255, 17.5], (200, 200, 2))
        expected = worldmap.copy()
        lists = [np.unique(rng.integers(0, 40000, rng.integers(0, 3000))) for _ in range(3)]
        for _ in range(3):  # repeated telemetries
            kernels.update_unique_cells(worldmap.reshape(-1, 3), *lists)
            numpy_update(expected, *lists)
            np.testing.assert_array_equal(worldmap, expected)


# --------------------------------------------------------------------------- #
# Scoring and the map inset
# --------------------------------------------------------------------------- #
import supporting_functions as sf  # noqa: E402
from test_supporting_functions import (random_rover, reference_map_statistics,  # noqa: E402
                                       reference_map_view)


def numpy_scores(worldmap, truth, samples_pos):
    """map_statistics' plain NumPy path (``_map_statistics``)."""
    stats = sf._map_statistics(np.ascontiguousarray(worldmap[:, :, 2]),
                               np.ascontiguousarray(worldmap[:, :, 1]),
                               np.ascontiguousarray(truth[:, :, 1]), samples_pos)
    return stats.mapped, stats.fidelity, stats.located, stats.located_mask


def test_map_scores_equal_numpy_on_random_maps_and_edge_samples():
    rng = np.random.default_rng(31)
    for trial in range(30):
        rover = random_rover(rng)
        wm = rover.worldmap
        if trial % 3 == 0:
            wm[..., 1] = 0  # no rock cell
        rock_y, rock_x = np.nonzero(wm[..., 1] > 0)
        sx, sy = list(rng.uniform(-5, 205, 4)), list(rng.uniform(-5, 205, 4))
        if rock_x.size:  # exactly 3 m away (not located) and just inside
            sx += [rock_x[0] + 3.0, rock_x[0] + 2.999999, float("nan"), float(rock_x[0])]
            sy += [float(rock_y[0]), float(rock_y[0]), float(rock_y[0]), float("inf")]
        for samples in ((sx, sy), None, ([], [])):
            got = sf.map_statistics(wm, rover.ground_truth, samples)
            assert (got.mapped, got.fidelity, got.located, got.located_mask) == \
                numpy_scores(wm, rover.ground_truth, samples)
            if samples is not None and not any(map(np.isnan, sx)):
                assert (got.mapped, got.fidelity, got.located, got.located_mask) == \
                    reference_map_statistics(wm, rover.ground_truth, samples)


def test_map_scores_of_an_empty_map():
    wm = np.zeros((200, 200, 3), np.float32)
    truth = np.zeros((200, 200, 3), np.uint8)
    got = sf.map_statistics(wm, truth, ([50.0], [50.0]))
    assert (got.mapped, got.fidelity, got.located, got.located_mask) == (0.0, 0.0, 0, (False,))


def test_blend_table_is_opencv_addweighted():
    p = np.repeat(np.arange(256, dtype=np.uint8), 256).reshape(256, 256)
    g = np.ascontiguousarray(p.T)
    for a, b in ((p, g), (np.dstack([p, p, g]), np.dstack([g, p, g]))):
        expected = cv2.addWeighted(a, 1.0, b, 0.5, 0)
        np.testing.assert_array_equal(sf.MAP_BLEND[a, b], expected)


def test_scale_channel_equals_numpy_in_place_multiply():
    rng = np.random.default_rng(32)
    for _ in range(20):
        channel = (rng.integers(0, 5000, (200, 200)) * rng.choice([2, 0.5, 1e-3])).astype(np.float32)
        count = np.count_nonzero(channel)
        scale = 255.0 * count / channel.sum(dtype=np.float64)
        expected = channel.copy()
        expected *= scale
        out = np.empty_like(channel)
        kernels.scale_channel(channel, float(scale), out)
        np.testing.assert_array_equal(out, expected)
        kernels.scale_channel(channel, float(scale), channel)  # in place
        np.testing.assert_array_equal(channel, expected)


def numpy_map_view(rover, stats):
    """map_view's NumPy/OpenCV path (the compiled one switched off)."""
    saved = sf._plot_map_compiled
    sf._plot_map_compiled = lambda worldmap, truth: None
    try:
        return sf.map_view(rover, stats)
    finally:
        sf._plot_map_compiled = saved


def test_map_view_equals_numpy_and_the_first_implementation():
    rng = np.random.default_rng(33)
    for trial in range(16):
        rover = random_rover(rng)
        if trial % 4 == 1:
            rover.worldmap[..., 0] = 0  # no obstacle evidence
        if trial % 4 == 2:
            rover.worldmap[..., 2] = 0  # nothing navigable
        if trial % 4 == 3:  # samples at the map's edges (marks clipped) and beyond
            rover.samples_pos = ([0.5, 199.5, 1.0, -3.0, 250.0], [199.9, 0.2, -1.5, 100.0, 1.0])
            rover.worldmap[::7, ::7, 1] = 255
        rover.ground_truth[..., 0] = rng.integers(0, 256, (200, 200))  # any truth colours
        for _ in range(3):  # repeated views: only the obstacle channel changes
            stats = sf.map_statistics(rover.worldmap, rover.ground_truth, rover.samples_pos)
            got = sf.map_view(rover, stats)
            np.testing.assert_array_equal(got, numpy_map_view(rover, stats))
            np.testing.assert_array_equal(got, reference_map_view(rover, stats))
            rover.worldmap[rng.random((200, 200)) < 0.01, 0] += 2
        rover.worldmap[rng.random((200, 200)) < 0.01, 2] = 255  # a changed navigable channel
        stats = sf.map_statistics(rover.worldmap, rover.ground_truth, rover.samples_pos)
        np.testing.assert_array_equal(sf.map_view(rover, stats), reference_map_view(rover, stats))


def test_map_view_with_non_finite_values_takes_the_numpy_path():
    rng = np.random.default_rng(34)
    rover = random_rover(rng)
    rover.worldmap[3, 4, 0] = np.inf
    assert sf._plot_map_compiled(rover.worldmap, rover.ground_truth) is None
    stats = sf.map_statistics(rover.worldmap, rover.ground_truth, rover.samples_pos)
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal(sf.map_view(rover, stats), numpy_map_view(rover, stats))


def test_segmentation_world_cells_far_outside_the_map_use_the_plain_formulas():
    seg = segment(sample_images()[-1])
    for pose in [(1e12, -1e12, 90.0), (5e9, 50.0, 10.0), (50.0, -2e9, 300.0)]:
        for got, mask in zip(seg.world_cells(*pose), seg[1:]):
            np.testing.assert_array_equal(got, numpy_unique_cells(mask, pose))


# --------------------------------------------------------------------------- #
# Segmentation after the warp
# --------------------------------------------------------------------------- #
def every_colour_rgba(alpha_seed: int = 0) -> np.ndarray:
    """(4096, 4096, 4) uint8: every RGB colour once, random 0/1 alpha."""
    r, g, b = np.meshgrid(np.arange(256, dtype=np.uint8), np.arange(256, dtype=np.uint8),
                          np.arange(256, dtype=np.uint8), indexing="ij")
    alpha = np.random.default_rng(alpha_seed).integers(0, 2, r.shape, dtype=np.uint8)
    return np.stack([r, g, b, alpha], axis=-1).reshape(4096, 4096, 4)


def numpy_segment_warped(warped_rgba):
    """segment()'s OpenCV/NumPy steps after the warp (Listing 4 with 0/1 masks)."""
    warped = np.ascontiguousarray(warped_rgba[..., :3])
    nav = perception.color_thresh(warped, perception.NAV_THRESH)
    bright = perception.color_thresh(warped, perception.OBSTACLE_THRESH)
    rock = perception.rock_thresh(warped)
    obstacles = warped_rgba[..., 3] & ((bright | rock) ^ 1)
    vision = np.dstack([obstacles, rock, nav]) * np.uint8(255)
    return warped, nav, obstacles, rock, vision


def kernel_segment_warped(warped_rgba):
    shape = warped_rgba.shape[:2]
    out = [np.empty(shape + (3,), np.uint8)] + [np.empty(shape, np.uint8) for _ in range(3)] \
        + [np.empty(shape + (3,), np.uint8)]
    kernels.segment_warped(warped_rgba, perception.NAV_THRESH[0], perception.OBSTACLE_THRESH[0],
                           perception._ROCK_LOWER, perception._ROCK_UPPER, kernels.HSV_SDIV,
                           kernels.HSV_HDIV, *out)
    return out


def test_segment_warped_equals_opencv_on_every_colour():
    """All 2^24 colours: OpenCV's HSV, inRange and the thresholds, bit for bit."""
    rgba = every_colour_rgba()
    for got, expected in zip(kernel_segment_warped(rgba), numpy_segment_warped(rgba)):
        np.testing.assert_array_equal(got, expected)


def test_segment_warped_on_real_and_random_warped_frames():
    for img in sample_images():
        rgba = cv2.cvtColor(img, cv2.COLOR_RGB2RGBA)
        rgba[..., 3] = perception.color_thresh(img, perception.NAV_THRESH) ^ 1
        warped_rgba = perception.perspect_transform(rgba)
        for got, expected in zip(kernel_segment_warped(warped_rgba),
                                 numpy_segment_warped(warped_rgba)):
            np.testing.assert_array_equal(got, expected)


def test_hsv_tables_give_opencv_hsv_on_every_colour():
    rgb = np.ascontiguousarray(every_colour_rgba()[..., :3])
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).reshape(-1, 3).astype(np.int64)
    c = rgb.reshape(-1, 3).astype(np.int64)
    v, diff = c.max(axis=1), c.max(axis=1) - c.min(axis=1)
    np.testing.assert_array_equal(hsv[:, 2], v)
    s = (diff * kernels.HSV_SDIV[v] + (1 << (kernels.HSV_SHIFT - 1))) >> kernels.HSV_SHIFT
    np.testing.assert_array_equal(hsv[:, 1], s)
    sample = np.random.default_rng(35).choice(c.shape[0], 20000, replace=False)
    for i in sample:  # the hue, through the kernel's own function
        r, g, b = c[i]
        assert kernels.hue_of(r, g, b, v[i], diff[i], kernels.HSV_HDIV) == hsv[i, 0]


# --------------------------------------------------------------------------- #
# Decision: the mean steering angle
# --------------------------------------------------------------------------- #
def test_mean_degrees_equals_numpy_mean_bit_for_bit():
    rng = np.random.default_rng(36)
    sizes = list(range(1, 400)) + list(rng.integers(400, 60000, 150)) + [8192, 8193, 16384, 51200]
    for n in sizes:
        angles = rng.uniform(-np.pi / 2, np.pi / 2, n)
        if n % 3 == 0:
            angles = np.round(angles, 2)  # many equal values
        for a in (angles, angles[::2]) if n > 1 else (angles,):
            expected = np.mean(a * 180 / np.pi)
            got = kernels.mean_degrees(a)
            assert got == expected and np.signbit(got) == np.signbit(expected), n
    for a in (np.array([-0.0]), np.array([-0.0] * 9), np.zeros(300), np.array([1e-300, -1e-300])):
        expected = np.mean(a * 180 / np.pi)
        got = kernels.mean_degrees(a)
        assert got == expected and np.signbit(got) == np.signbit(expected)


def test_mean_angle_deg_of_real_frames_equals_numpy():
    import decision

    for img in sample_images():
        for angles in (segment(img).nav_polar[1], segment(img).rock_polar[1]):
            if angles.size:
                expected = float(np.clip(np.mean(angles * 180 / np.pi), -15, 15))
                assert decision.mean_angle_deg(angles) == expected
    assert decision.mean_angle_deg(0) == 0.0 and decision.mean_angle_deg([]) == 0.0
