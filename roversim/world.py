"""The rover's world: a 200 m x 200 m ground-truth map plus a height field.

Frames and units (same as the Udacity simulator, see ``../shared/docs/unity-simulator.md`` section 6):

* World coordinates are metres, 1 map pixel = 1 m. ``x`` is the telemetry ``position[0]``
  (Unity x), ``y`` is ``position[1]`` (Unity z). Arrays are indexed ``map[row=y, col=x]``:
  cell ``[r, c]`` covers ``x in [c, c+1)``, ``y in [r, r+1)``; its centre is ``(c+0.5, r+0.5)``.
* Yaw is counter-clockwise from +x, in degrees (telemetry convention).
* ``nav`` is the ground truth (``map_bw.png``: white = navigable floor, height 0). Black cells
  are walls/mountains or obstacle rocks ("boulders") standing on the floor.
* ``height`` is metres above the floor: 0 on navigable cells, 0.5-2 m on boulders, and
  ~2-40 m on walls, rising with the distance from the floor (the real terrain peaks at
  ~38.7 m, ../shared/docs/unity-simulator.md section 6).

``World.generate(seed)`` builds the project's own world (an open centre with narrow branching
canyons, like the real map); ``World.from_map_bw(path)`` loads any Udacity-format ground truth.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np
from scipy import ndimage

log = logging.getLogger(__name__)

__all__ = ["World", "DEFAULT_SEED", "UDACITY_START_POS", "UDACITY_TRAINING_YAW"]

#: Seed of the project's default world (``World.default()``).
DEFAULT_SEED = 7

#: Start pose of the real simulator (../shared/docs/unity-simulator.md section 6; = robot_log.csv row 1).
UDACITY_START_POS = (99.67, 85.589)
#: Yaw in training mode; autonomous mode draws a random yaw (Menu.OnModeSelect).
UDACITY_TRAINING_YAW = 56.83

# SHA-1 of np.packbits(nav) of the real Udacity map_bw.png (a fingerprint, not the data).
_UDACITY_MAP_SHA1 = "b9b7dcb6b15d1629fa50e939e88dc5f7a717b765"


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    """Gaussian-blurred white noise with zero mean and unit std (float32)."""
    n = rng.standard_normal(shape).astype(np.float32)
    n = cv2.GaussianBlur(n, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REFLECT)
    n -= n.mean()
    return n / max(float(n.std()), 1e-6)


def _components(mask: np.ndarray, connectivity: int = 4) -> tuple[int, np.ndarray, np.ndarray]:
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=connectivity)
    return n - 1, lab, stats


def _largest_component(mask: np.ndarray) -> np.ndarray:
    """Keep only the largest 4-connected component of ``mask``."""
    n, lab, stats = _components(mask, 4)
    if n <= 1:
        return mask.copy()
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return lab == best


def edt(mask: np.ndarray) -> np.ndarray:
    """Euclidean distance (cells, between cell centres) from each True cell to the nearest
    False cell; 0 on False cells. float32.

    SciPy's exact transform, not OpenCV's ``DIST_MASK_PRECISE``: that one (OpenCV 5.1) returns
    values that differ in the last bit from one call to the next on the same input (half of
    the calls, ~700 cells of Udacity's map), which made worlds, and so lock-step missions,
    differ between runs.
    """
    return ndimage.distance_transform_edt(mask).astype(np.float32)


@dataclass(frozen=True, eq=False)
class World:
    """A 200 m x 200 m rover world (ground truth + height field + sample spawn points).

    Attributes:
        nav: bool (200, 200) ``[row=y, col=x]``, True = navigable floor.
        height: float32 (200, 200), metres above the floor (0 where ``nav``).
        spawn_points: float (N, 2) candidate rock-sample positions ``(x, y)`` in metres.
        start_pos: rover start ``(x, y)`` in metres.
        start_yaw: start yaw in degrees (CCW from +x), or None for a random yaw
            (what the real simulator does in autonomous mode).
        boulders: bool (200, 200), the non-navigable cells that are obstacle rocks on the floor
            (a subset of ``~nav``); the rest of ``~nav`` is walls.
        name: a short description.
    """

    SIZE: ClassVar[int] = 200  # m (= px)
    MARGIN: ClassVar[int] = 5  # m; generated navigable cells stay inside [MARGIN, SIZE - MARGIN]

    # generate(): shape of the world
    CENTRE_RADIUS: ClassVar[tuple[float, float]] = (6.0, 11.0)  # m, semi-axes of the centre blobs
    CANYON_WIDTH: ClassVar[tuple[float, float]] = (4.0, 10.0)  # m, main canyons
    BRANCH_WIDTH: ClassVar[tuple[float, float]] = (3.0, 6.0)  # m, dead-end side branches
    TARGET_AREA: ClassVar[tuple[int, int]] = (2200, 3800)  # m^2 (brief: 2000-4000)
    N_SPAWN: ClassVar[int] = 30
    SPAWN_MIN_SEP: ClassVar[float] = 8.0  # m, preferred spacing of spawn points
    START_CLEARANCE: ClassVar[float] = 2.0  # m, free space around the start cell
    BOULDER_RADIUS: ClassVar[tuple[float, float]] = (0.7, 2.0)  # m
    BOULDER_HEIGHT: ClassVar[tuple[float, float]] = (0.5, 2.0)  # m
    # heights
    WALL_CAP: ClassVar[tuple[float, float]] = (16.0, 7.0)  # m, mean / std of the local peak height
    WALL_CAP_RANGE: ClassVar[tuple[float, float]] = (8.0, 40.0)  # m
    WALL_RISE: ClassVar[float] = 7.0  # m, distance scale of the rise towards the peak height
    WALL_SHAPE: ClassVar[float] = 2.0  # > 1: a gentle foot steepening upwards
    WALL_RIDGE_SLOPE: ClassVar[float] = 0.15  # m per m: keeps rising behind the walls (peaks, V gaps)
    # m: no wall cell is lower (the renderer still fades walls in from the floor edge over its
    # FOOT_RAMP). Without it, a thin wall between two canyons (every cell near the floor edge)
    # was ~0.1 m high: the camera saw the next canyon over it while the rover could not pass.
    WALL_MIN_HEIGHT: ClassVar[float] = 2.0

    nav: np.ndarray
    height: np.ndarray
    spawn_points: np.ndarray
    start_pos: tuple[float, float]
    start_yaw: float | None = None
    boulders: np.ndarray = field(default=None)  # type: ignore[assignment]
    name: str = ""

    def __post_init__(self) -> None:
        nav = np.ascontiguousarray(self.nav, dtype=bool)
        height = np.ascontiguousarray(self.height, dtype=np.float32)
        spawn = np.asarray(self.spawn_points, dtype=float).reshape(-1, 2)
        boulders = np.zeros_like(nav) if self.boulders is None else np.ascontiguousarray(self.boulders, dtype=bool)
        if nav.shape != (self.SIZE, self.SIZE) or height.shape != nav.shape or boulders.shape != nav.shape:
            raise ValueError(f"nav/height/boulders must be {self.SIZE}x{self.SIZE}")
        for name, arr in (("nav", nav), ("height", height), ("spawn_points", spawn), ("boulders", boulders)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "start_pos", (float(self.start_pos[0]), float(self.start_pos[1])))

    # ------------------------------------------------------------------ queries
    @property
    def navigable_area(self) -> int:
        """Number of navigable cells (= m^2)."""
        return int(self.nav.sum())

    def is_navigable(self, x: float, y: float) -> bool:
        """True if world point ``(x, y)`` (m) lies on a navigable cell; False outside the map."""
        if not (0.0 <= x < self.SIZE and 0.0 <= y < self.SIZE):
            return False
        return bool(self.nav[int(y), int(x)])

    @functools.lru_cache(maxsize=4)
    def fine_boulders(self, fine: int) -> np.ndarray:
        """``boulders`` at ``fine`` cells per metre (bool, each 1 m cell a ``fine`` x ``fine``
        block). Cached; read-only."""
        s = self.SIZE * fine
        rocks = cv2.resize(self.boulders.astype(np.uint8), (s, s), interpolation=cv2.INTER_NEAREST) > 0
        rocks.setflags(write=False)
        return rocks

    @functools.lru_cache(maxsize=4)
    def fine_floor(self, fine: int, smooth: float, grow: float, spawn_clear: float,
                   turn_room: float = 0.0, wall_core: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The floor as the rover meets it, at ``fine`` cells per metre: (floor, d_floor).

        The 1 m staircase of ``nav`` is rounded (Gaussian blur of ``smooth`` m), then grown by
        ``grow`` m into black cells (the real floor reaches up to 0.8 m into them: 13 % of the
        logged test_dataset poses are there; boulders keep their size) but never through a wall:
        a black region keeps a core ``wall_core`` m thick (m; 0 = none), so a wall thinner than
        ``2 * grow`` between two floors, or the diagonal pinch between two staircase blocks of
        the map, is not opened into a sand-looking passage narrower than its walls allow; plus
        a disc of
        ``spawn_clear`` m around every spawn point (samples lie up to 2 px into black cells),
        joined to the nearest floor where the grown floor does not reach it: a channel, and a disc
        at its end, of radius ``turn_room`` (m; at least ``spawn_clear``), so that a rover that
        drove in to pick the sample up can turn in place and drive out (Unity's rover turns
        wherever its body has room; a channel as narrow as the sample disc trapped it).
        ``d_floor`` is each cell's distance (m) from the rounded floor before growing. Both the
        renderer (what the camera sees) and the dynamics (what the rover collides with) use it,
        so the rover is stopped where it sees a wall. Cached; read-only arrays.
        """
        s = self.SIZE * fine
        nav = cv2.resize(self.nav.astype(np.float32), (s, s), interpolation=cv2.INTER_NEAREST)
        nav = cv2.GaussianBlur(nav, (0, 0), smooth * fine) > 0.5
        d_floor = edt(~nav) / fine
        rocks = self.fine_boulders(fine)
        grown = d_floor <= grow
        if wall_core > 0:
            # Keep the middle of every black region the growth would eat: its skeleton, where
            # the region is thinner than 2 * grow (deeper skeleton points are not reached),
            # widened to wall_core. Skeleton spurs into rounded corners (closer than
            # wall_core / 2 to the floor) are left out.
            from skimage.morphology import skeletonize

            half = wall_core / 2
            skeleton = skeletonize(~nav) & (d_floor >= half) & (d_floor <= grow + half)
            if skeleton.any():
                near = edt(~skeleton) / fine
                grown &= near > half
        nav |= grown & ~rocks
        spots = np.zeros((s, s), np.uint8)
        near = None
        for sx, sy in self.spawn_points:
            centre = (int(sx * fine), int(sy * fine))
            cv2.circle(spots, centre, int(spawn_clear * fine), 1, -1)
            if not (0 <= centre[0] < s and 0 <= centre[1] < s) or \
                    d_floor[centre[1], centre[0]] <= grow + spawn_clear:
                continue
            # Deeper in a black area than the grown floor reaches (Udacity's (109.0, 102.0) is
            # 1.8 m in): the real terrain has floor there (Unity samples are always reachable), so
            # a floor channel of the same width joins the spot to the nearest floor.
            if near is None:
                _, near = ndimage.distance_transform_edt(~nav, return_indices=True)
            ny, nx = near[0][centre[1], centre[0]], near[1][centre[1], centre[0]]
            room = max(spawn_clear, turn_room)
            cv2.circle(spots, centre, int(room * fine), 1, -1)
            cv2.line(spots, centre, (int(nx), int(ny)), 1, thickness=max(1, int(2 * room * fine)))
        nav |= (spots > 0) & ~rocks
        nav.setflags(write=False)
        d_floor.setflags(write=False)
        return nav, d_floor

    def height_at(self, x: float, y: float) -> float:
        """Height (m) of the cell containing ``(x, y)``; the border cell's height outside the map."""
        c = min(max(int(np.floor(x)), 0), self.SIZE - 1)
        r = min(max(int(np.floor(y)), 0), self.SIZE - 1)
        return float(self.height[r, c])

    def map_bw(self) -> np.ndarray:
        """Ground truth as uint8 (200, 200): 255 = navigable, 0 = obstacle (Udacity format)."""
        return np.where(self.nav, 255, 0).astype(np.uint8)

    def save_map_bw(self, path: str | Path) -> None:
        """Write the ground truth as a grayscale PNG (Udacity ``map_bw.png`` format)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(path), self.map_bw()):
            raise OSError(f"could not write {path}")

    # ------------------------------------------------------------ constructors
    @classmethod
    def default(cls) -> "World":
        """The project's default world, ``generate(DEFAULT_SEED)``."""
        return cls.generate(DEFAULT_SEED)

    @classmethod
    def from_map_bw(
        cls,
        path: str | Path,
        spawn_points_path: str | Path | None = None,
        seed: int = 0,
        start_pos: tuple[float, float] | None = None,
        start_yaw: float | None = None,
    ) -> "World":
        """Load a Udacity-format ground truth PNG (white = navigable, any size-200 grayscale map).

        Heights are derived deterministically from the map and ``seed``. Enclosed black
        components of at most 60 cells are boulders. ``spawn_points_path`` is a JSON list of
        ``[x, y]``; without it spawn points are derived like ``generate()`` does. Without
        ``start_pos`` the real map gets the real start (99.67, 85.589) and any other map the
        most open cell near the centroid of its navigable area.
        """
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise FileNotFoundError(path)
        if img.shape != (cls.SIZE, cls.SIZE):
            raise ValueError(f"{path}: expected {cls.SIZE}x{cls.SIZE}, got {img.shape}")
        nav = img > 127
        rng = np.random.default_rng(seed)
        boulders = cls._enclosed_small(~nav, 60)
        height = cls._heights(nav, boulders, rng)
        is_udacity = hashlib.sha1(np.packbits(nav).tobytes()).hexdigest() == _UDACITY_MAP_SHA1
        if start_pos is None:
            start_pos = UDACITY_START_POS if is_udacity else cls._pick_start(nav, _centroid(nav))
        else:
            sx, sy = (float(v) for v in start_pos)
            if not (0 <= sx < cls.SIZE and 0 <= sy < cls.SIZE and nav[int(sy), int(sx)]):
                raise ValueError(f"{path}: start ({sx:g}, {sy:g}) is not on a navigable cell")
            start_pos = (sx, sy)
        if spawn_points_path is not None:
            spawn = np.asarray(json.loads(Path(spawn_points_path).read_text()), dtype=float).reshape(-1, 2)
        else:
            spawn = cls._derive_spawn_points(nav, ~nav & ~boulders, rng)
        name = "udacity map_bw" if is_udacity else f"map_bw {Path(path).name}"
        return cls(nav, height, spawn, start_pos, start_yaw, boulders, name)

    @classmethod
    def flat(cls, margin: int = MARGIN, wall_height: float = 20.0) -> "World":
        """A flat open floor over ``[margin, SIZE - margin]`` surrounded by ``wall_height`` walls.

        Meant for camera tests and the calibration grid (nothing occludes the floor nearby).
        """
        nav = np.zeros((cls.SIZE, cls.SIZE), bool)
        nav[margin:cls.SIZE - margin, margin:cls.SIZE - margin] = True
        height = np.where(nav, 0.0, wall_height).astype(np.float32)
        c = cls.SIZE / 2
        return cls(nav, height, np.array([[c + 5.0, c]]), (c, c), 0.0, None, "flat")

    @classmethod
    def generate(cls, seed: int = 0) -> "World":
        """The project's own world, deterministic from ``seed``.

        An open centre (a few overlapping ellipses) from which 4-6 canyons (random walks of
        the centre line drawn with ``cv2.line``, 4-10 m wide) branch, with narrower (3-6 m)
        dead-end side branches; 2200-3800 m^2 navigable, one 4-connected component inside
        [5, 195]; ~15 boulders on the floor; ~30 spawn points at wall feet.
        """
        rng = np.random.default_rng(seed)
        for attempt in range(200):
            nav, centre = cls._carve(rng)
            area = int(nav.sum())
            if cls.TARGET_AREA[0] <= area <= cls.TARGET_AREA[1]:
                break
            log.debug("seed %d attempt %d: area %d rejected", seed, attempt, area)
        else:  # pragma: no cover - the loop practically always succeeds
            raise RuntimeError(f"could not generate a world for seed {seed}")
        start = cls._pick_start(nav, centre)
        boulders = cls._place_boulders(nav, rng, start)
        nav = _largest_component(nav & ~boulders)
        boulders &= ~nav
        height = cls._heights(nav, boulders, rng)
        spawn = cls._derive_spawn_points(nav, ~nav & ~boulders, rng)
        return cls(nav, height, spawn, start, None, boulders, f"generated seed {seed}")

    # --------------------------------------------------------------- internals
    @classmethod
    def _carve(cls, rng: np.random.Generator) -> tuple[np.ndarray, tuple[float, float]]:
        """Draw one candidate layout; returns (nav, centre)."""
        s = cls.SIZE
        img = np.zeros((s, s), np.uint8)
        cx, cy = s / 2 + rng.uniform(-10, 10, 2)
        for _ in range(int(rng.integers(3, 6))):
            ox, oy = rng.normal(0.0, 4.0, 2)
            ax = rng.uniform(*cls.CENTRE_RADIUS, 2)
            cv2.ellipse(img, (int(cx + ox), int(cy + oy)), (int(ax[0]), int(ax[1])),
                        float(rng.uniform(0, 180)), 0, 360, 255, -1)
        n_canyons = int(rng.integers(4, 7))
        base = rng.uniform(0, 2 * np.pi)
        for k in range(n_canyons):
            heading = base + 2 * np.pi * k / n_canyons + rng.normal(0, 0.25)
            cls._walk(img, rng, (cx, cy), heading, rng.uniform(55, 100), rng.uniform(*cls.CANYON_WIDTH),
                      cls.CANYON_WIDTH, branch=True)
        nav = img > 0
        m = cls.MARGIN
        nav[:m + 1, :] = nav[s - m - 1:, :] = False
        nav[:, :m + 1] = nav[:, s - m - 1:] = False
        return _largest_component(nav), (float(cx), float(cy))

    @classmethod
    def _walk(cls, img: np.ndarray, rng: np.random.Generator, start: tuple[float, float], heading: float,
              length: float, width: float, width_range: tuple[float, float], branch: bool) -> None:
        """Random walk of a canyon centre line, drawn into ``img`` (in place)."""
        lo, hi = 14.0, cls.SIZE - 14.0
        x, y = start
        travelled = 0.0
        while travelled < length:
            step = rng.uniform(3.0, 6.0)
            heading += rng.normal(0.0, 0.25)
            nx, ny = x + step * np.cos(heading), y + step * np.sin(heading)
            if not (lo <= nx <= hi and lo <= ny <= hi):
                break
            width = float(np.clip(width + rng.normal(0.0, 1.0), *width_range))
            p, q = (int(round(x)), int(round(y))), (int(round(nx)), int(round(ny)))
            cv2.line(img, p, q, 255, thickness=max(int(round(width)), 1))
            cv2.circle(img, q, max(int(round(width / 2)) - 1, 0), 255, -1)
            if branch and travelled > 10 and rng.random() < 0.12:
                side = heading + rng.choice([-1.0, 1.0]) * rng.uniform(0.6, 1.4)
                cls._walk(img, rng, (nx, ny), side, rng.uniform(8, 25), rng.uniform(*cls.BRANCH_WIDTH),
                          cls.BRANCH_WIDTH, branch=False)
            x, y = nx, ny
            travelled += step

    @classmethod
    def _pick_start(cls, nav: np.ndarray, centre: tuple[float, float]) -> tuple[float, float]:
        """The most open navigable cell within 12 m of ``centre`` (cell centre, metres)."""
        clear = edt(nav)
        ys, xs = np.mgrid[0:cls.SIZE, 0:cls.SIZE]
        near = (xs + 0.5 - centre[0]) ** 2 + (ys + 0.5 - centre[1]) ** 2 <= 12.0 ** 2
        score = np.where(nav & near, clear, -1.0)
        if score.max() < 0:
            score = np.where(nav, clear, -1.0)
        r, c = np.unravel_index(int(np.argmax(score)), score.shape)
        if clear[r, c] - 0.5 < cls.START_CLEARANCE:
            log.warning("start cell has only %.1f m clearance", clear[r, c] - 0.5)
        return float(c) + 0.5, float(r) + 0.5

    @classmethod
    def _place_boulders(cls, nav: np.ndarray, rng: np.random.Generator,
                        start: tuple[float, float]) -> np.ndarray:
        """Obstacle rocks on the floor: 2/3 at wall feet, 1/3 in open floor.

        A boulder is kept only if it neither splits the rover-passable floor (nav eroded by
        one cell) into more pieces nor comes within 5 m of the start.
        """
        s = cls.SIZE
        boulders = np.zeros((s, s), bool)
        clear = edt(nav)
        ys, xs = np.mgrid[0:s, 0:s]
        far_from_start = (xs + 0.5 - start[0]) ** 2 + (ys + 0.5 - start[1]) ** 2 > 5.0 ** 2
        foot = np.argwhere(nav & far_from_start & (clear >= 1.5) & (clear <= 3.0))
        open_ = np.argwhere(nav & far_from_start & (clear >= 4.0))
        kernel = np.ones((3, 3), np.uint8)

        def passable_pieces(m: np.ndarray) -> int:
            return _components(cv2.erode(m.astype(np.uint8), kernel) > 0, 8)[0]

        pieces = passable_pieces(nav)
        n_target = int(rng.integers(12, 19))
        placed = 0
        for _ in range(4 * n_target):
            if placed >= n_target:
                break
            pool = foot if (rng.random() < 0.67 or len(open_) == 0) else open_
            if len(pool) == 0:
                break
            r, c = pool[int(rng.integers(len(pool)))]
            rad = rng.uniform(*cls.BOULDER_RADIUS)
            blob = np.zeros((s, s), np.uint8)
            cv2.ellipse(blob, (int(c), int(r)), (max(int(round(rad)), 0), max(int(round(rad * rng.uniform(0.6, 1.0))), 0)),
                        float(rng.uniform(0, 180)), 0, 360, 1, -1)
            cand = (blob > 0) & nav & ~boulders
            if not cand.any():
                continue
            trial = nav & ~boulders & ~cand
            if passable_pieces(trial) > pieces:
                continue
            boulders |= cand
            placed += 1
        return boulders

    @staticmethod
    def _enclosed_small(mask: np.ndarray, max_area: int) -> np.ndarray:
        """Components of ``mask`` (4-connected) not touching the border with <= max_area cells."""
        n, lab, stats = _components(mask, 4)
        out = np.zeros_like(mask)
        h, w = mask.shape
        for i in range(1, n + 1):
            x, y, bw, bh, area = stats[i]
            if area <= max_area and x > 0 and y > 0 and x + bw < w and y + bh < h:
                out |= lab == i
        return out

    @classmethod
    def _heights(cls, nav: np.ndarray, boulders: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Height field (m). Walls rise as ``cap * (1 - exp(-(e / rise) ** WALL_SHAPE))`` with
        the distance ``e`` (m) of the cell centre from the floor edge: a gentle foot (~0.1 m in
        the first wall cell: 13 % of the real logged poses lie up to 0.8 m inside black cells,
        so the real floor reaches past the map edge) steepening into tall walls. The peak height ``cap`` and the ``rise`` are
        modulated by seeded smooth noise (peaks, V-shaped notches); boulders get one height
        each in BOULDER_HEIGHT."""
        s = cls.SIZE
        floor = nav | boulders
        e = np.maximum(edt(~floor) - 0.5, 0.0)  # distance of wall cells from the floor edge
        cap = cls.WALL_CAP[0] + cls.WALL_CAP[1] * _smooth_noise(rng, (s, s), 12.0)
        cap = np.clip(cap, *cls.WALL_CAP_RANGE)
        rise = cls.WALL_RISE * np.exp(0.3 * _smooth_noise(rng, (s, s), 6.0))
        h = cap * (1.0 - np.exp(-((e / rise) ** cls.WALL_SHAPE))) + cls.WALL_RIDGE_SLOPE * e
        h *= 1.0 + 0.10 * _smooth_noise(rng, (s, s), 3.0)  # crags and notches
        h = np.clip(h, cls.WALL_MIN_HEIGHT, cls.WALL_CAP_RANGE[1])
        n, lab, _ = _components(boulders, 8)
        bh = rng.uniform(*cls.BOULDER_HEIGHT, n + 1)
        dome = np.sqrt(np.clip(edt(boulders) / 1.5, 0.45, 1.0))  # rounded: lower at the rim
        h = np.where(boulders, bh[lab] * dome, h)
        return np.where(nav, 0.0, h).astype(np.float32)

    @classmethod
    def _derive_spawn_points(cls, nav: np.ndarray, walls: np.ndarray, rng: np.random.Generator,
                             n: int | None = None) -> np.ndarray:
        """~N_SPAWN points on navigable cells 8-adjacent to walls, greedily spread (Poisson-disk
        style with shuffled candidates, SPAWN_MIN_SEP shrinking if too few fit)."""
        n = cls.N_SPAWN if n is None else n
        near_wall = cv2.dilate(walls.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        cand = np.argwhere(nav & near_wall)[:, ::-1].astype(float) + 0.5  # (x, y) cell centres
        cand = cand[rng.permutation(len(cand))]
        sep = cls.SPAWN_MIN_SEP
        chosen: list[np.ndarray] = []
        while sep >= 2.0:
            chosen = []
            for p in cand:
                if all(np.hypot(*(p - q)) >= sep for q in chosen):
                    chosen.append(p)
                    if len(chosen) >= 4 * n:
                        break
            if len(chosen) >= n:
                break
            sep *= 0.8
        pts = np.array(chosen).reshape(-1, 2)
        if len(pts) > n:  # keep a well-spread subset: farthest-point sampling
            keep = [0]
            dmin = np.hypot(*(pts - pts[0]).T)
            for _ in range(n - 1):
                i = int(np.argmax(dmin))
                keep.append(i)
                dmin = np.minimum(dmin, np.hypot(*(pts - pts[i]).T))
            pts = pts[keep]
        return pts


def _centroid(nav: np.ndarray) -> tuple[float, float]:
    ys, xs = np.nonzero(nav)
    return float(xs.mean()) + 0.5, float(ys.mean()) + 0.5


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Generate or load a rover world and summarise it.")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED,
                        help=f"seed for World.generate (default {DEFAULT_SEED}, the default world)")
    parser.add_argument("--map", type=Path, default=None,
                        help="load this Udacity-format map_bw.png instead of generating a world")
    parser.add_argument("--spawn", type=Path, default=None,
                        help="JSON list of [x, y] spawn points to use with --map")
    parser.add_argument("--save", type=Path, default=None,
                        help="write the ground truth map_bw PNG here")
    parser.add_argument("--preview", type=Path, default=None,
                        help="write a colour preview PNG (heights, spawn points in yellow, start in red)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    world = World.from_map_bw(args.map, args.spawn) if args.map else World.generate(args.seed)
    h = world.height[~world.nav & ~world.boulders]
    log.info("%s: navigable %d m^2, %d spawn points, start %s yaw %s, boulder cells %d, wall height "
             "p5/p50/p95 %.1f/%.1f/%.1f m", world.name, world.navigable_area, len(world.spawn_points),
             world.start_pos, world.start_yaw, int(world.boulders.sum()), *np.percentile(h, [5, 50, 95]))
    if args.save:
        world.save_map_bw(args.save)
        log.info("wrote %s", args.save)
    if args.preview:
        img = cv2.cvtColor((255 - np.clip(world.height / 40.0, 0, 1) * 200).astype(np.uint8), cv2.COLOR_GRAY2BGR)
        img[world.boulders] = (60, 60, 160)
        img = cv2.resize(img, (800, 800), interpolation=cv2.INTER_NEAREST)
        for x, y in world.spawn_points:
            cv2.circle(img, (int(x * 4), int(y * 4)), 5, (0, 215, 255), -1)
        cv2.circle(img, (int(world.start_pos[0] * 4), int(world.start_pos[1] * 4)), 7, (0, 0, 255), -1)
        cv2.imwrite(str(args.preview), img)
        log.info("wrote %s", args.preview)


if __name__ == "__main__":
    main()
