"""Each compiled kernel (kernels.py) equals the NumPy formula it replaces, bit for bit."""
from __future__ import annotations

import numpy as np
import pytest

import kernels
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
