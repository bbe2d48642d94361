"""Perception: camera frame -> navigable/obstacle/rock maps, world map, polar view.

The pipeline is the one in Shane Reynolds' "Search and Sample Return" report
(sections 2.2 and 2.3.1, Listings 2-10):

1. ``perspect_transform``: warp the 320x160 camera frame to a top-down view in
   which 10 px = 1 m and the rover sits at the bottom centre.
2. Segmentation of the warped frame: navigable = RGB > (165, 165, 165); gold
   rock = HSV in [0, 100, 110]..[70, 255, 255]; obstacle candidates =
   NOT (RGB > (135, 135, 135)).
3. The blind-spot cone: the *unwarped* frame is thresholded for navigable
   terrain, inverted, warped with the same matrix and inverted again: that is
   1 outside the camera's view (and on warped navigable terrain). Obstacle
   candidates inside it are removed, and so are rock pixels:
   obstacles = clip(obstacles_temp - (cone AND obstacles_temp) - rock, 0, 1).
   (Listing 4 is garbled at this line; this reading matches the report's text.)
4. ``rover_coords`` -> ``pix_to_world`` (rotate by yaw, scale by 10 px/m,
   translate by the rover position, clip to the 200 m world) and the world-map
   update of Listing 10.
5. Polar coordinates of the navigable pixels (``nav_dists``, ``nav_angles``)
   and the rock trigger that switches the rover into "rocking" mode.

Frames: image pixels (row, col) with row 0 at the top; rover frame x forward,
y left, in warped pixels (10 px = 1 m) unless said otherwise; world frame
x, y in metres = map cells, yaw in degrees CCW from +x.
"""
from __future__ import annotations

import argparse
import functools
import logging
from pathlib import Path

import cv2
import numpy as np

from compiled import kernels
from supporting_functions import RoverState, WORLD_SIZE

log = logging.getLogger(__name__)

# Calibration (report Table 2 / Listing 1): the four corners of a 1 m grid
# square in the camera frame, and where they go in the top-down view.
IMAGE_HEIGHT, IMAGE_WIDTH = 160, 320
DST_SIZE = 5  # half the side of the 1 m square in the top-down view, px
BOTTOM_OFFSET = 6  # px between the image bottom and the square's near edge
SCALE = 2 * DST_SIZE  # top-down pixels per metre
SOURCE = np.float32([[14, 140], [301, 140], [200, 96], [118, 96]])
DESTINATION = np.float32([
    [IMAGE_WIDTH / 2 - DST_SIZE, IMAGE_HEIGHT - BOTTOM_OFFSET],
    [IMAGE_WIDTH / 2 + DST_SIZE, IMAGE_HEIGHT - BOTTOM_OFFSET],
    [IMAGE_WIDTH / 2 + DST_SIZE, IMAGE_HEIGHT - 2 * DST_SIZE - BOTTOM_OFFSET],
    [IMAGE_WIDTH / 2 - DST_SIZE, IMAGE_HEIGHT - 2 * DST_SIZE - BOTTOM_OFFSET],
])

NAV_THRESH = (165, 165, 165)  # RGB above this: navigable terrain
OBSTACLE_THRESH = (135, 135, 135)  # RGB not above this: obstacle candidate
ROCK_HSV_LOWER = np.array([0, 100, 110])  # OpenCV HSV (H 0..180, S/V 0..255)
ROCK_HSV_UPPER = np.array([70, 255, 255])
_ROCK_LOWER = ROCK_HSV_LOWER.astype(np.int64)  # for kernels.segment_warped
_ROCK_UPPER = ROCK_HSV_UPPER.astype(np.int64)
ROCK_TRIGGER_PIXELS = 20  # more rock pixels than this: go rocking
# Both thresholds are the same for R, G and B (segment() uses a per-byte threshold then).
_GREY_THRESH = len(set(NAV_THRESH)) == 1 and len(set(OBSTACLE_THRESH)) == 1


@functools.lru_cache(maxsize=8)
def _warp_matrix(src: bytes, dst: bytes) -> np.ndarray:
    return cv2.getPerspectiveTransform(np.frombuffer(src, np.float32).reshape(4, 2),
                                       np.frombuffer(dst, np.float32).reshape(4, 2))


def warp_matrix(src: np.ndarray = SOURCE, dst: np.ndarray = DESTINATION) -> np.ndarray:
    """The 3x3 perspective matrix from ``src`` to ``dst`` (computed once per pair)."""
    return _warp_matrix(np.float32(src).tobytes(), np.float32(dst).tobytes())


def perspect_transform(img: np.ndarray, src: np.ndarray = SOURCE,
                       dst: np.ndarray = DESTINATION) -> np.ndarray:
    """Warp a camera image to the top-down view (report Listing 2).

    The output has the input's size; cells the camera cannot see are 0.
    The matrix is cached, not recomputed per frame.
    """
    return cv2.warpPerspective(img, warp_matrix(src, dst), (img.shape[1], img.shape[0]))


# The camera's field of view in the top-down frame: 1 where the warp has data.
FOV_MASK = perspect_transform(np.ones((IMAGE_HEIGHT, IMAGE_WIDTH), np.uint8))
FOV_MASK.setflags(write=False)


def color_thresh(img: np.ndarray, rgb_thresh: tuple[int, int, int] = (160, 160, 160)) -> np.ndarray:
    """1 where every channel of ``img`` is strictly above ``rgb_thresh``, else 0 (uint8)."""
    lower = tuple(int(t) + 1 for t in rgb_thresh)
    if max(lower) > 255:
        return np.zeros(img.shape[:2], np.uint8)
    mask = cv2.inRange(img, lower, (255, 255, 255))  # 255 where all channels > thresh
    mask &= 1
    return mask


def rock_thresh(warped: np.ndarray) -> np.ndarray:
    """1 where the warped RGB image is gold in HSV (report section 2.2.3), else 0."""
    hsv = cv2.cvtColor(warped, cv2.COLOR_RGB2HSV)
    mask = cv2.inRange(hsv, ROCK_HSV_LOWER, ROCK_HSV_UPPER)  # 255 inside the range, else 0
    mask &= 1
    return mask


class Segmentation(tuple):
    """``segment()``'s result: the tuple (warped, navigable, obstacles, rock), all read-only.

    It also keeps what ``perception_step`` derives from the masks alone (the vision image,
    the polar view, the world cells for the last pose), so that a repeated frame -- the
    simulator sends each one on 3 chains -- reuses them instead of recomputing them. The
    arrays are read-only so that these stay valid.
    """

    def __new__(cls, warped: np.ndarray, nav: np.ndarray, obstacles: np.ndarray,
                rock: np.ndarray, vision_image: np.ndarray | None = None) -> "Segmentation":
        """``vision_image`` may pass the vision image of these masks when already made."""
        for a in (warped, nav, obstacles, rock):
            a.setflags(write=False)
        self = super().__new__(cls, (warped, nav, obstacles, rock))
        if vision_image is not None:
            vision_image.setflags(write=False)
            self.__dict__["vision_image"] = vision_image  # functools.cached_property's slot
        return self

    @functools.cached_property
    def vision_image(self) -> np.ndarray:
        """Obstacles red, rock green, navigable blue: (160, 320, 3) uint8 0/255, read-only."""
        _, nav, obstacles, rock = self
        vision = cv2.merge((obstacles, rock, nav))
        vision *= 255
        vision.setflags(write=False)
        return vision

    @functools.cached_property
    def nav_polar(self) -> tuple[np.ndarray, np.ndarray]:
        """(distances px, angles rad) of the navigable pixels, row-major order, read-only."""
        return _polar_of(self[1])

    @functools.cached_property
    def rock_polar(self) -> tuple[np.ndarray, np.ndarray]:
        """(distances px, angles rad) of the rock pixels, row-major order, read-only."""
        return _polar_of(self[3])

    @functools.cached_property
    def rock_pixels(self) -> int:
        return int(np.count_nonzero(self[3]))

    def world_cells(self, xpos: float, ypos: float, yaw: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The unique flat world cells (``y * 200 + x``, sorted int64) of the (navigable,
        obstacle, rock) pixels at this pose (m, m, degrees): the cells ``rover_coords`` +
        ``pix_to_world`` give for each mask, as a set. The last pose's answer is kept."""
        pose = (xpos, ypos, yaw)
        cached = self.__dict__.get("_cells")
        if cached is not None and cached[0] == pose:
            return cached[1]
        _, nav, obstacles, rock = self
        if not (abs(xpos) < kernels.MAX_POSITION and abs(ypos) < kernels.MAX_POSITION):
            result = tuple(_unique_world_cells(m, pose) for m in (nav, obstacles, rock))
            self.__dict__["_cells"] = (pose, result)
            return result
        cos, sin = _yaw_cos_sin(yaw)
        result = kernels.support_cells(nav.ravel(), obstacles.ravel(), rock.ravel(),
                                       _SUPPORT_INDEX, _SUPPORT_X, _SUPPORT_Y, cos, sin,
                                       float(xpos), float(ypos), float(SCALE), WORLD_SIZE)
        for a in result:
            a.setflags(write=False)
        self.__dict__["_cells"] = (pose, result)
        return result


# The low three bytes of an RGBA pixel read as one uint32, whatever the byte order.
_RGB_BYTES = np.frombuffer(b"\xff\xff\xff\x00", np.uint32)[0]


def _all_above(rgba: np.ndarray, thresh: int) -> np.ndarray:
    """0/1 uint8 (H, W): R, G and B of the RGBA uint8 image are all > ``thresh``.

    ``color_thresh`` of the RGB part, with one per-byte threshold and one uint32 test
    per pixel instead of a 3-channel ``inRange`` (which OpenCV does not vectorise).
    """
    over = cv2.threshold(rgba, thresh, 255, cv2.THRESH_BINARY)[1]  # per byte: 255 if > thresh
    pixels = over.view(np.uint32)[:, :, 0]
    return ((pixels & _RGB_BYTES) == _RGB_BYTES).view(np.uint8)


def segment(img: np.ndarray) -> Segmentation:
    """Report Listing 4: (warped, navigable, obstacles, rock) of a camera frame.

    ``img`` is the RGB camera frame; the masks are uint8 0/1 in the top-down
    frame. The result is a read-only ``Segmentation`` (a 4-tuple).

    Listing 4 step by step: navigable = warped > 165; rock = HSV threshold of the
    warped frame; obstacles_temp = NOT (warped > 135); the blind-spot cone = NOT
    warp(NOT (img > 165)) -- 1 outside the camera's view and on navigable terrain --
    taken AND obstacles_temp; obstacles = clip(obstacles_temp - cone - rock, 0, 1). With
    0/1 masks that is obstacles_temp AND warp(NOT (img > 165)) AND NOT rock (the warp of
    a 0/1 image is 0/1: the bilinear weights sum to one), which is how it is computed.
    The frame and NOT (img > 165) are warped together as one RGBA image: OpenCV warps
    4 channels faster than 3 + 1, and each channel comes out as if warped alone
    (the same sampling and weights per channel; tests/test_perception.py checks it).
    """
    rgba = cv2.cvtColor(img, cv2.COLOR_RGB2RGBA)
    rgba[:, :, 3] = _all_above(rgba, NAV_THRESH[0]) ^ 1 if _GREY_THRESH else \
        color_thresh(img, NAV_THRESH) ^ 1
    warped_rgba = perspect_transform(rgba)
    if _GREY_THRESH:  # the rest in one compiled pass
        shape = warped_rgba.shape[:2]
        warped, vision = np.empty(shape + (3,), np.uint8), np.empty(shape + (3,), np.uint8)
        nav, obstacles, rock = (np.empty(shape, np.uint8) for _ in range(3))
        kernels.segment_warped(warped_rgba, NAV_THRESH[0], OBSTACLE_THRESH[0], _ROCK_LOWER,
                               _ROCK_UPPER, kernels.HSV_SDIV, kernels.HSV_HDIV,
                               warped, nav, obstacles, rock, vision)
        return Segmentation(warped, nav, obstacles, rock, vision_image=vision)
    warped = cv2.cvtColor(warped_rgba, cv2.COLOR_RGBA2RGB)
    in_view = cv2.extractChannel(warped_rgba, 3)  # warp(NOT (img > 165)), 0/1
    if _GREY_THRESH:
        nav = _all_above(warped_rgba, NAV_THRESH[0])
        bright = _all_above(warped_rgba, OBSTACLE_THRESH[0])  # NOT obstacles_temp
    else:
        nav = color_thresh(warped, NAV_THRESH)
        bright = color_thresh(warped, OBSTACLE_THRESH)
    rock = rock_thresh(warped)
    bright |= rock
    bright ^= 1
    obstacles = np.bitwise_and(in_view, bright, out=in_view)
    return Segmentation(warped, nav, obstacles, rock)


def rover_coords(binary_img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nonzero pixels of a top-down image in the rover frame (report Listing 6).

    x forward, y left, in top-down pixels, origin at the bottom centre of the
    image.
    """
    ypos, xpos = binary_img.nonzero()
    x_pixel = -(ypos - binary_img.shape[0]).astype(float)
    y_pixel = -(xpos - binary_img.shape[1] / 2).astype(float)
    return x_pixel, y_pixel


def to_polar_coords(x_pixel: np.ndarray, y_pixel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rover-frame pixels to (distance in px, angle in radians, + = left)."""
    dist = np.sqrt(x_pixel ** 2 + y_pixel ** 2)
    angles = np.arctan2(y_pixel, x_pixel)
    return dist, angles


def rotate_pix(xpix: np.ndarray, ypix: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotate rover-frame pixels by ``yaw`` degrees CCW (report Listing 7)."""
    yaw_rad = yaw * np.pi / 180
    xpix_rotated = xpix * np.cos(yaw_rad) - ypix * np.sin(yaw_rad)
    ypix_rotated = xpix * np.sin(yaw_rad) + ypix * np.cos(yaw_rad)
    return xpix_rotated, ypix_rotated


def translate_pix(xpix_rot: np.ndarray, ypix_rot: np.ndarray, xpos: float, ypos: float,
                  scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Scale rotated pixels to metres (``scale`` px per m) and add the rover position."""
    return xpix_rot / scale + xpos, ypix_rot / scale + ypos


def pix_to_world(xpix: np.ndarray, ypix: np.ndarray, xpos: float, ypos: float, yaw: float,
                 world_size: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Rover-frame pixels to integer world cells, clipped to the map (Listing 9)."""
    xpix_rot, ypix_rot = rotate_pix(xpix, ypix, yaw)
    xpix_tran, ypix_tran = translate_pix(xpix_rot, ypix_rot, xpos, ypos, scale)
    x_pix_world = np.clip(np.int_(xpix_tran), 0, world_size - 1)
    y_pix_world = np.clip(np.int_(ypix_tran), 0, world_size - 1)
    return x_pix_world, y_pix_world


# Every top-down pixel in the rover frame (rover_coords of an all-ones image),
# and the polar coordinates of each: constants of the calibration.
GRID_X, GRID_Y = (a.reshape(IMAGE_HEIGHT, IMAGE_WIDTH)
                  for a in rover_coords(np.ones((IMAGE_HEIGHT, IMAGE_WIDTH), np.uint8)))
GRID_DISTS, GRID_ANGLES = to_polar_coords(GRID_X, GRID_Y)
for _a in (GRID_X, GRID_Y, GRID_DISTS, GRID_ANGLES):
    _a.setflags(write=False)


# The same as columns/rows: x depends only on the row, y only on the column.
_ROW_X = np.ascontiguousarray(GRID_X[:, :1])  # (160, 1)
_COL_Y = np.ascontiguousarray(GRID_Y[:1, :])  # (1, 320)


def world_cells(xpos: float, ypos: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """``pix_to_world`` of every top-down pixel: (x cells, y cells), each (160, 320).

    Mapping the whole grid once (by broadcasting the row and column
    coordinates through ``pix_to_world``) and then picking each mask's pixels
    gives the same cells as ``rover_coords`` + ``pix_to_world`` per mask.
    """
    return pix_to_world(_ROW_X, _COL_Y, xpos, ypos, yaw, WORLD_SIZE, SCALE)


@functools.lru_cache(maxsize=4)  # the simulator repeats each pose (several chains)
def world_cell_index(xpos: float, ypos: float, yaw: float) -> np.ndarray:
    """Flat world-map index (``y * 200 + x``) of every top-down pixel, (160, 320), read-only."""
    x_world, y_world = world_cells(xpos, ypos, yaw)
    cells = y_world * WORLD_SIZE + x_world
    cells.setflags(write=False)
    return cells


def navigable_cells(image: np.ndarray, xpos: float, ypos: float, yaw: float) -> np.ndarray:
    """Flat world-map indices (``y * 200 + x``) of the cells this frame maps navigable at the
    pose (x, y in m, yaw in degrees): ``segment``'s navigable mask through ``world_cell_index``,
    unique. The reward of ``roversim/Rover-v0`` maps with it (``roversim.gym_env``)."""
    nav = segment(image)[1].view(bool)
    return np.unique(world_cell_index(xpos, ypos, yaw)[nav])


# Where a segmentation mask can be nonzero: the top-down pixels the warp draws any
# camera data into (bilinear interpolation is monotone, so a pixel that stays 0 when an
# all-255 frame is warped -- with the 3-channel and with the 1-channel kernel -- is 0 in
# every warp, hence in every mask). About 63 % of the frame; world cells are computed
# for these pixels only.
SUPPORT = (perspect_transform(np.full((IMAGE_HEIGHT, IMAGE_WIDTH, 3), 255, np.uint8)).max(axis=2) > 0) \
    | (perspect_transform(np.full((IMAGE_HEIGHT, IMAGE_WIDTH), 255, np.uint8)) > 0)
SUPPORT.setflags(write=False)
_SUPPORT_INDEX = np.flatnonzero(SUPPORT)  # their flat indices, row-major
_SUPPORT_X = GRID_X[SUPPORT]  # rover-frame x, y (px) of the support pixels, row-major
_SUPPORT_Y = GRID_Y[SUPPORT]


def _polar_of(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``to_polar_coords(*rover_coords(mask))``, from the precomputed grid; read-only."""
    px = mask.view(bool) if mask.dtype == np.uint8 else mask.astype(bool)
    dists, angles = GRID_DISTS[px], GRID_ANGLES[px]
    dists.setflags(write=False)
    angles.setflags(write=False)
    return dists, angles


def _unique_world_cells(mask: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """Sorted unique flat cells of ``rover_coords`` + ``pix_to_world`` of a mask (the plain
    formulas: for poses outside ``support_cells``' range, e.g. not finite)."""
    x, y = pix_to_world(*rover_coords(mask), *pose, WORLD_SIZE, SCALE)
    return np.unique(y * WORLD_SIZE + x)


def _yaw_cos_sin(yaw: float) -> tuple[float, float]:
    """cos and sin of ``yaw`` degrees exactly as ``rotate_pix`` computes them (NumPy)."""
    yaw_rad = yaw * np.pi / 180
    return float(np.cos(yaw_rad)), float(np.sin(yaw_rad))


def _support_world_cells(xpos: float, ypos: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """``pix_to_world(_SUPPORT_X, _SUPPORT_Y, xpos, ypos, yaw, WORLD_SIZE, SCALE)``.

    The same floating-point operations on the same operands, in the same order (so the
    same cells), done in place: the x and y world cells (int64) of the support pixels.
    """
    cos, sin = _yaw_cos_sin(yaw)
    cells = []
    for a, b, sign in ((cos, sin, -1), (sin, cos, 1)):
        rot = _SUPPORT_X * a  # x' = x cos - y sin, y' = x sin + y cos
        term = _SUPPORT_Y * b
        if sign < 0:
            rot -= term
        else:
            rot += term
        rot /= SCALE  # translate_pix
        rot += xpos if sign < 0 else ypos
        cell = rot.astype(np.int_)  # pix_to_world: truncate, then clip to the map
        np.clip(cell, 0, WORLD_SIZE - 1, out=cell)
        cells.append(cell)
    return cells[0], cells[1]


def update_worldmap(worldmap: np.ndarray, nav_xy, obstacle_xy, rock_xy) -> None:
    """Report Listing 10, in place. Each argument is (x_world, y_world) cells.

    Red (0): obstacle evidence, +2 per sighting, reset where navigable is seen.
    Green (1): 255 where a rock is seen. Blue (2): 255 where navigable is seen,
    reset where an obstacle is seen (obstacles come first, navigable wins).
    A cell seen several times in one frame counts once, as with NumPy's
    fancy-index ``+=``.
    """
    size = worldmap.shape[1]
    update_worldmap_cells(worldmap, *(np.asarray(y) * size + np.asarray(x)
                                      for x, y in (nav_xy, obstacle_xy, rock_xy)))


def update_worldmap_cells(worldmap: np.ndarray, nav: np.ndarray, obstacle: np.ndarray,
                          rock: np.ndarray) -> None:
    """``update_worldmap`` with flat cell indices (``y * 200 + x``).

    Each list is reduced to its unique cells first, which is what keeps this
    cheap: a frame has ~20000 obstacle pixels but a few hundred obstacle cells.
    """
    size = worldmap.shape[0] * worldmap.shape[1]

    def unique(flat: np.ndarray) -> np.ndarray:
        seen = np.zeros(size, dtype=bool)
        seen[flat] = True
        return np.flatnonzero(seen)

    _update_unique_cells(worldmap, unique(nav), unique(obstacle), unique(rock))


def _update_unique_cells(worldmap: np.ndarray, nav: np.ndarray, obstacle: np.ndarray,
                         rock: np.ndarray) -> None:
    """``update_worldmap_cells`` for lists that hold each cell at most once."""
    if worldmap.dtype == np.float32 and worldmap.ndim == 3 and worldmap.shape[2] == 3 \
            and worldmap.flags.c_contiguous:  # the RoverState's map: the compiled kernel
        kernels.update_unique_cells(worldmap.reshape(-1, 3), nav, obstacle, rock)
        return
    cells = worldmap.reshape(-1, 3)
    cells[obstacle, 0] += 2
    cells[nav, 0] = 0
    cells[rock, 1] = 255
    cells[obstacle, 2] = 0
    cells[nav, 2] = 255


def perception_step(Rover: RoverState, segmentation: tuple | None = None) -> RoverState:
    """Process ``Rover.img``: update the vision image, world map, polar view and mode.

    Needs ``Rover.img`` (RGB 160x320), ``Rover.pos`` (m) and ``Rover.yaw``
    (degrees). Sets ``vision_image`` (obstacles red, rock green, navigable
    blue), ``worldmap``, ``nav_dists``/``nav_angles`` and, when more than 20
    rock pixels are seen (and the rover is not stuck), ``mode = 'rocking'``
    with the rock's polar coordinates.

    ``segmentation`` may pass ``segment(Rover.img)`` when the caller already
    has it (the server reuses it for repeated identical frames); it is not
    modified. With ``segment()``'s own ``Segmentation`` the per-frame results it
    keeps are reused and ``nav_dists``/``nav_angles``/``rock_*`` are read-only
    arrays shared by the telemetries of that frame.
    """
    if segmentation is None:
        segmentation = segment(Rover.img)
    if isinstance(segmentation, Segmentation):  # segment()'s own: reuse what it keeps
        np.copyto(Rover.vision_image, segmentation.vision_image)
        _update_unique_cells(Rover.worldmap, *segmentation.world_cells(
            Rover.pos[0], Rover.pos[1], Rover.yaw))
        Rover.nav_dists, Rover.nav_angles = segmentation.nav_polar
        rock_pixels, rock_polar = segmentation.rock_pixels, lambda: segmentation.rock_polar
    else:  # any (warped, nav, obstacles, rock) tuple of 0/1 masks
        warped, nav, obstacles, rock = segmentation
        vision = Rover.vision_image
        vision[:, :, 0] = obstacles * 255
        vision[:, :, 1] = rock * 255
        vision[:, :, 2] = nav * 255
        nav_px, obstacle_px, rock_px = (m.view(bool) for m in (nav, obstacles, rock))
        cells = world_cell_index(Rover.pos[0], Rover.pos[1], Rover.yaw)
        update_worldmap_cells(Rover.worldmap, cells[nav_px], cells[obstacle_px], cells[rock_px])
        # Polar coordinates of the navigable pixels (to_polar_coords of
        # rover_coords(nav), precomputed per pixel).
        Rover.nav_dists, Rover.nav_angles = GRID_DISTS[nav_px], GRID_ANGLES[nav_px]
        rock_pixels = np.count_nonzero(rock_px)
        rock_polar = lambda: (GRID_DISTS[rock_px], GRID_ANGLES[rock_px])  # noqa: E731

    if rock_pixels > ROCK_TRIGGER_PIXELS and Rover.mode != "stuck":
        Rover.mode = "rocking"
        Rover.rock_spot_count = 0
        Rover.rock_dists, Rover.rock_angles = rock_polar()
    elif Rover.mode == "rocking":
        # The rock is out of sight: keep rocking, count towards giving up.
        Rover.rock_spot_count += 1
        Rover.rock_angles = 0
    return Rover


def main() -> None:
    """Show the pipeline on one camera image: camera | warped | vision."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("image", type=Path, help="a 320x160 camera frame (JPEG/PNG)")
    parser.add_argument("--out", type=Path, default=Path("perception.png"),
                        help="where to write the side-by-side picture (default: %(default)s)")
    args = parser.parse_args()
    bgr = cv2.imread(str(args.image))
    if bgr is None:
        parser.error(f"cannot read {args.image}")
    rover = RoverState(img=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), pos=(100.0, 100.0), yaw=0.0)
    perception_step(rover)
    warped = perspect_transform(rover.img)
    picture = np.hstack([rover.img, warped, rover.vision_image])
    cv2.imwrite(str(args.out), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    print(f"{args.out}: navigable px {rover.nav_angles.size}, mode {rover.mode}, "
          f"mean nav angle {np.degrees(rover.nav_angles.mean()) if rover.nav_angles.size else 0:.1f} deg")


if __name__ == "__main__":
    main()
