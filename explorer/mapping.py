"""Evidence-grid mapping: per-cell counts of navigable and obstacle observations.

The report's world map (Listing 10) overwrites: one obstacle sighting erases a navigable cell and
the next navigable sighting restores it, so the map ends up as whatever the last (often pitched,
far-away) view said. Here every camera pixel that falls on a world cell is a *vote*:

    nav[y, x]  += number of navigable pixels of this frame on cell (x, y)
    obs[y, x]  += number of obstacle pixels of this frame on cell (x, y)
    seen[y, x] += number of pixels of this frame (in the camera's view and range) on the cell

and a cell is decided by the balance of all its votes:

    navigable  <=> nav >= min_pixels  and  nav >= nav_ratio * (nav + obs)
    obstacle   <=> obs >= min_pixels  and  not navigable

Each top-down pixel is put where it really lies on the ground (``explorer.ground``: the Unity
camera's geometry with the body's pitch and roll), not where the standard warp's 10 px per metre
would put it (a metre short at 5 m, which drew walls over the sand in front of them).

Only trustworthy pixels vote:

* **attitude gate**: the ground points assume flat ground under a body whose attitude the
  telemetry gives; a pitched body usually means uneven ground, where 1 deg of error moves a
  pixel 5 m away by about 2 m. Frames with |pitch| or |roll| above ``max_tilt`` (deg, the
  telemetry's 0..360 values are wrapped to -180..180 first) are not used at all, and a tilted
  frame's pixels vote only within ``tilt_range / tilt`` m;
* **range gate**: only pixels within ``max_range`` m of the camera (and inside its field of view,
  ``perception.FOV_MASK``) vote: near pixels are many and accurate, far ones few and smeared.

The top-down view has 10 px per standard metre, so a fully seen cell gets on the order of 100
pixel votes per frame (fewer far away, where the true ground is stretched); ``min_pixels`` is
therefore "a part of a cell seen once".

Rocks come from the camera's rock mask: the nearest rock pixel of a frame (the foot of the rock,
which is on the ground) is a rock sighting in world metres; sightings within
``merge_radius`` m of a known rock refine it, weighted by 1 / (0.3 + d)^2 for a sighting from
d m away (see :class:`RockCatalog`).

Frames: rover frame x forward, y left, metres from the logged position (``explorer.ground``);
world frame x, y in metres, 1 cell = 1 m, arrays indexed ``grid[y, x]``; yaw in degrees CCW from
+x.
"""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

import perception
from supporting_functions import WORLD_SIZE

from .ground import GroundProjection, wrap_degrees
from .kernels import add_votes, navigable_by, nearest_rock_pixel, write_worldmap


def _flat_mask(mask: np.ndarray) -> np.ndarray:
    """A top-down mask ((160, 320), 0/1, any dtype) as a flat contiguous uint8 array (a view
    when it is one). The kernels index it without bounds checks: its size is checked here."""
    flat = np.ascontiguousarray(mask).reshape(-1)
    if flat.size != perception.IMAGE_HEIGHT * perception.IMAGE_WIDTH:
        raise ValueError(f"a top-down mask of shape {np.shape(mask)}, not "
                         f"({perception.IMAGE_HEIGHT}, {perception.IMAGE_WIDTH})")
    return flat if flat.dtype == np.uint8 else (flat != 0).view(np.uint8)


def is_level(pitch: float, roll: float, max_tilt: float) -> bool:
    """Whether the body is level enough to map from: |pitch|, |roll| <= max_tilt.

    ``pitch`` and ``roll`` are degrees in any wrap (359.8 is -0.2).
    """
    return abs(wrap_degrees(pitch)) <= max_tilt and abs(wrap_degrees(roll)) <= max_tilt


@dataclasses.dataclass
class Rock:
    """A rock sample seen by the camera: position (m, world frame) and bookkeeping."""

    x: float
    y: float
    sightings: int = 1
    weight: float = 1.0  # sum of the sightings' weights (closer = heavier)
    last_seen: int = 0  # tick of the last sighting
    state: str = "pending"  # pending | collected | abandoned
    attempts: int = 0  # approaches given up so far
    last_xy: tuple[float, float] | None = None  # position of the latest sighting, m
    last_range: float = float("inf")  # its distance from the rover, m
    cell: tuple[int, int] | None = None  # (x, y) the current approach ends at
    approaches: list = dataclasses.field(default_factory=list)  # cells of approaches given up

    CONFIRMED: ClassVar[int] = 2  # sightings that confirm a rock (one may be a glint)

    @property
    def confirmed(self) -> bool:
        """Seen ``CONFIRMED`` times or more: on the world map, and tried again once given up."""
        return self.sightings >= self.CONFIRMED

    def distance(self, x: float, y: float) -> float:
        return math.hypot(self.x - x, self.y - y)


class RockCatalog:
    """The rocks seen so far, merged by position."""

    def __init__(self, merge_radius: float = 2.5, distinct_range: float = 4.0,
                 distinct_offset: float = 1.0) -> None:
        self.merge_radius = merge_radius
        # a sighting from within distinct_range m that lands over distinct_offset m from a
        # collected rock is another rock (near sightings are good to ~0.3 m)
        self.distinct_range = distinct_range
        self.distinct_offset = distinct_offset
        self.rocks: list[Rock] = []

    def add(self, x: float, y: float, tick: int, weight: float = 1.0,
            distance: float = float("inf")) -> Rock:
        """Record a sighting at world (x, y) m, made from ``distance`` m away; returns the (new
        or refined) rock. Sightings are averaged with their ``weight`` (near ones weigh more)."""
        best = None
        for rock in self.rocks:
            d = rock.distance(x, y)
            if d <= self.merge_radius and (best is None or d < best.distance(x, y)):
                best = rock
        if best is None:
            best = Rock(x, y, last_seen=tick, weight=weight, last_xy=(x, y), last_range=distance)
            self.rocks.append(best)
            return best
        if best.state == "collected":
            # A rock we already carry cannot be seen there, unless a close, clear sighting
            # puts another rock beside it (two samples a couple of metres apart).
            if distance > self.distinct_range or best.distance(x, y) <= self.distinct_offset:
                return best
            best = Rock(x, y, last_seen=tick, weight=weight, last_xy=(x, y), last_range=distance)
            self.rocks.append(best)
            return best
        total = best.weight + weight
        best.x = (best.x * best.weight + x * weight) / total
        best.y = (best.y * best.weight + y * weight) / total
        best.weight = total
        best.sightings += 1
        best.last_seen = tick
        best.last_xy, best.last_range = (x, y), distance
        return best

    def pending(self, min_sightings: int = Rock.CONFIRMED) -> list[Rock]:
        """Rocks seen at least ``min_sightings`` times and neither collected nor abandoned."""
        return [r for r in self.rocks if r.state == "pending" and r.sightings >= min_sightings]

    def nearest(self, x: float, y: float, states: tuple[str, ...] = ("pending",)) -> Rock | None:
        candidates = [r for r in self.rocks if r.state in states]
        return min(candidates, key=lambda r: r.distance(x, y)) if candidates else None


class EvidenceGrid:
    """Navigable / obstacle / seen pixel counts per world cell, and the decisions they give.

    ``max_range``: m, pixels farther from the rover do not vote. ``max_tilt``: deg, the attitude
    gate, and ``tilt_range``: m at 1 deg of tilt (see the module docstring; 4 and 12, from 2 and
    6 before issue #16's harder acceleration, whose nose-down pitch of 3-4 deg on flat ground
    the projection follows: on Udacity's real test_dataset 21.2 % mapped at 95.9 % fidelity
    against 18.1 / 95.5 %). ``nav_ratio``: share of the navigable votes among (navigable +
    obstacle) votes that makes a cell navigable for planning; ``map_ratio`` (lower): the share
    that makes it navigable on the world map reported and scored (the sand at a wall foot is
    often half in the wall's shade; planning keeps the stricter rule, so paths keep their
    clearance). ``min_pixels``: votes needed before a cell is decided either way.
    ``rock_range``: m, rock pixels farther than this are not used for ``rocks``.
    ``far_range`` (None, the default: off): m, a frame with no sighting within ``rock_range``
    but ``rock_min_pixels`` rock pixels within this is a far sighting, kept apart in
    ``far_rocks`` (merged within ``far_merge`` m): a sample glimpsed past ``rock_range``, its
    bearing good, its range to a few metres (a pixel is ~0.5 deg, half the camera's 1 deg of
    depression to a point 12 m away), something to drive closer to, not a rock to collect. ``seen_near`` / ``seen_close``
    count the pixels from within ``near_range`` / ``close_range`` m (what is known closely
    enough to stop exploring it / to have looked for samples there). ``glimpse_pixels``: a cell
    not navigable with this many navigable votes or more (sand glimpsed, e.g. a passage seen
    past a bend) is known only once seen from within ``close_range`` (``known``).

    ``obs_shadowed``: the part of ``obs`` from obstacle pixels more than ``shadow_margin`` m
    beyond the nearest obstacle pixel of their bearing (``shadow_bin`` deg bins) in their
    frame: in its shadow, so the flat-ground projection put its face there (``known``).
    ``seen_clear``: the pixels from within ``close_range`` m not in such a shadow (the cell in
    plain view from close: a sample there would have been seen; the search's pockets).

    ``half_nav`` / ``half_obs`` hold the same votes per half-metre sub-cell ((2 size, 2 size),
    ``[y, x]``), for the world map only: a cell is navigable there too when two of its four
    sub-cells have ``half_min_pixels`` navigable votes and ``half_ratio`` of their votes
    navigable. Half the cell is sand: a cell beside a thin wall, whose other half lies in the
    dark sand of the wall's foot, seen as obstacle by the colour threshold.
    """

    def __init__(self, size: int = WORLD_SIZE, max_range: float = 10.0, max_tilt: float = 4.0,
                 nav_ratio: float = 0.4, min_pixels: float = 20.0, rock_range: float = 7.0,
                 map_ratio: float = 0.25,
                 rock_max_tilt: float = 2.0, rock_min_pixels: int = 3,
                 tilt_range: float = 12.0, obstacle_range: float = 4.0,
                 near_range: float = 7.0, close_range: float = 4.0, glimpse_pixels: float = 30.0,
                 half_min_pixels: float = 5.0, half_ratio: float = 0.15,
                 shadow_margin: float = 1.0, shadow_bin: float = 1.0,
                 clear_margin: float | None = None,
                 far_range: float | None = None, far_merge: float = 4.0,
                 projection=None) -> None:
        self.size = size
        self.max_range = max_range
        self.max_tilt = max_tilt
        self.nav_ratio = nav_ratio
        self.map_ratio = min(map_ratio, nav_ratio)
        self.min_pixels = min_pixels
        self.rock_range = rock_range
        self.rock_max_tilt = rock_max_tilt
        self.rock_min_pixels = rock_min_pixels
        self.tilt_range = tilt_range
        self.obstacle_range = obstacle_range
        self.near_range = near_range
        self.close_range = close_range
        self.glimpse_pixels = glimpse_pixels
        self.half_min_pixels = half_min_pixels
        self.half_ratio = half_ratio
        self.shadow_margin = shadow_margin
        self.shadow_bin = shadow_bin
        self.clear_margin = shadow_margin if clear_margin is None else clear_margin
        self._bins: tuple | None = None  # (gx, gy, bins, working space) of the last ground points
        # Where the top-down pixels lie on the ground: the Unity camera's true geometry, for the
        # body's attitude (explorer.ground), not the standard warp's 10 px per metre.
        self.projection = GroundProjection() if projection is None else projection
        self.nav = np.zeros((size, size), np.float32)
        self.obs = np.zeros((size, size), np.float32)
        self.seen = np.zeros((size, size), np.float32)
        self.seen_near = np.zeros((size, size), np.float32)
        self.seen_close = np.zeros((size, size), np.float32)
        self.obs_shadowed = np.zeros((size, size), np.float32)
        self.seen_clear = np.zeros((size, size), np.float32)
        self.half_nav = np.zeros((2 * size, 2 * size), np.float32)
        self.half_obs = np.zeros((2 * size, 2 * size), np.float32)
        self.rocks = RockCatalog()
        self.far_range = far_range
        self.far_rocks = RockCatalog(merge_radius=far_merge)  # far sightings (see far_range)
        self.frames_used = 0
        self.frames_rejected = 0
        self._navigable: np.ndarray | None = None
        self._navigable_loose: np.ndarray | None = None
        self._obstacle: np.ndarray | None = None
        # working space of ``add_votes``: a frame's per-cell sums (left zero) and touched cells
        self._scratch = np.zeros((7, size * size))
        self._touched = np.empty(len(self.projection.pixels), np.int64)
        self._half_scratch = np.zeros((3, 4 * size * size))
        self._half_touched = np.empty(len(self.projection.pixels), np.int64)

    # ------------------------------------------------------------------ updates
    def update(self, pos: tuple[float, float], yaw: float, pitch: float, roll: float,
               nav: np.ndarray, obstacles: np.ndarray, rock: np.ndarray, tick: int = 0) -> bool:
        """Add one camera frame's votes (masks in the report's top-down frame, 0/1 uint8).

        ``pos`` m and ``yaw`` deg are the world pose; ``pitch``/``roll`` deg (any wrap).
        Returns whether the frame passed the attitude gate and voted.
        """
        x, y = float(pos[0]), float(pos[1])
        # no decision here looks at a ground point farther than both ranges
        gx, gy, dist = self.projection.ground(pitch, roll,
                                              within=max(self.max_range, self.rock_range))
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        if is_level(pitch, roll, self.rock_max_tilt):
            if not self._add_rock(x, y, c, s, gx, gy, dist, rock, tick, self.rock_range, self.rocks) \
                    and self.far_range is not None and self.far_range > self.rock_range \
                    and rock.any():
                fx, fy, fdist = self.projection.ground(pitch, roll, within=self.far_range)
                self._add_rock(x, y, c, s, fx, fy, fdist, rock, tick, self.far_range, self.far_rocks)
        if not is_level(pitch, roll, self.max_tilt):
            self.frames_rejected += 1
            return False
        tilt = max(abs(wrap_degrees(pitch)), abs(wrap_degrees(roll)))
        reach = min(self.max_range, self.tilt_range / tilt if tilt > 0 else math.inf)
        # Per ground point within ``reach`` m (NaN: no ground) that lands on the map, its cell
        # gets +1 seen (+1 seen_near, seen_close within near_range, close_range m), +1
        # navigable when the pixel is, and an obstacle pixel's weight: far obstacle pixels are
        # often floor (darker with distance, or hidden behind a wall), so they weigh
        # (obstacle_range / d)^2 beyond obstacle_range; far navigable pixels are rarely wrong
        # and weigh 1. (The votes of a frame are summed per cell, then added to the grid.) The
        # navigable and obstacle votes go to the half-metre sub-cells' grids too.
        add_votes(gx, gy, dist, self.projection.pixels, _flat_mask(nav), _flat_mask(obstacles),
                  x, y, c, s, float(reach), self.size, float(self.near_range),
                  float(self.close_range), float(self.obstacle_range),
                  self.seen, self.seen_near, self.seen_close, self.nav, self.obs,
                  self._scratch, self._touched,
                  self.half_nav, self.half_obs, self._half_scratch, self._half_touched,
                  *self._shadow_bins(gx, gy), self.obs_shadowed, self.seen_clear,
                  float(self.clear_margin))
        self.frames_used += 1
        self._navigable = self._navigable_loose = self._obstacle = None
        return True

    def _shadow_bins(self, gx: np.ndarray, gy: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``add_votes``' shadow arguments for ground points ``gx``, ``gy`` (m, rover frame):
        each point's bearing bin (``shadow_bin`` deg wide) from the camera, the bins' working
        space, the margin."""
        if self._bins is None or self._bins[0] is not gx or self._bins[1] is not gy:
            if self.shadow_margin < math.inf:
                bearing = np.degrees(np.arctan2(gy, gx - self.projection.camera_x))
                bins = np.nan_to_num((bearing + 180.0) / self.shadow_bin).astype(np.int64)
                bins = np.clip(bins, 0, None)
            else:
                bins = np.zeros(len(gx), np.int64)
            space = np.full(int(bins.max(initial=0)) + 1, np.inf)
            self._bins = (gx, gy, bins, space)
        return self._bins[2], self._bins[3], float(self.shadow_margin)

    def _add_rock(self, x: float, y: float, c: float, s: float, gx: np.ndarray, gy: np.ndarray,
                  dist: np.ndarray, rock: np.ndarray, tick: int, within: float,
                  catalog: RockCatalog) -> bool:
        """The frame's sighting into ``catalog`` when it has ``rock_min_pixels`` rock pixels
        within ``within`` m (the nearest of them: the rock's foot); returns whether it had."""
        count, i = nearest_rock_pixel(_flat_mask(rock), self.projection.pixels, dist, float(within))
        if count < self.rock_min_pixels or i < 0:
            return False
        # The nearest pixel is the rock's foot; its centre is a little farther (~0.08 m).
        d = float(dist[i])
        k = (d + 0.08) / d if d > 0 else 1.0
        ox = self.projection.camera_x  # the camera is this far ahead of the logged position
        fx, fy = ox + (float(gx[i]) - ox) * k, float(gy[i]) * k
        wx, wy = x + c * fx - s * fy, y + s * fx + c * fy
        # The ground point's error grows with distance squared (pitch): weigh by 1 / d^2.
        catalog.add(wx, wy, tick, weight=1.0 / (0.3 + d) ** 2, distance=d)
        return True

    # ------------------------------------------------------------------ decisions
    @property
    def navigable(self) -> np.ndarray:
        """bool (size, size) ``[y, x]``: cells decided navigable."""
        if self._navigable is None:
            self._navigable = self._navigable_by(self.nav_ratio)
        return self._navigable

    def _navigable_by(self, ratio: float) -> np.ndarray:
        """Cells with ``min_pixels`` navigable votes or more, at least ``ratio`` of all votes."""
        return navigable_by(self.nav, self.obs, float(self.min_pixels), float(ratio))

    @property
    def navigable_loose(self) -> np.ndarray:
        """bool (size, size) ``[y, x]``: cells navigable by the world map's looser rule
        (``map_ratio`` of the votes navigable): a superset of ``navigable``."""
        if self._navigable_loose is None:
            self._navigable_loose = self._navigable_by(self.map_ratio)
        return self._navigable_loose

    @property
    def obstacle(self) -> np.ndarray:
        """bool (size, size) ``[y, x]``: cells decided obstacle (enough votes, not navigable)."""
        if self._obstacle is None:
            self._obstacle = (self.obs >= self.min_pixels) & ~self.navigable
        return self._obstacle

    def known(self, min_seen: float = 60.0, min_close: float = 50.0,
              glimpse: bool = True, shadows: bool = False) -> np.ndarray:
        """Cells with nothing more to learn: decided navigable (navigable pixels are right at
        any range), or covered with ``min_seen`` pixels from within ``near_range`` m. Far
        obstacle pixels are often floor hidden behind a bend or darkened by distance, so a cell
        with ``glimpse_pixels`` navigable votes or more (sand glimpsed, not enough to decide it)
        needs ``min_close`` pixels from within ``close_range`` m too: a side passage seen
        obliquely from the corridor is looked at from close, a plain wall (no sand votes) is
        known from ``near_range``. With ``glimpse`` False, glimpsed sand is known from
        ``near_range`` like the rest. With ``shadows``, glimpsed sand not navigable whose
        obstacle votes came mostly from the shadow of a nearer obstacle (``obs_shadowed``: the
        faces of boulders in front of a passage) is not known either, from however close it
        was seen (a wall's interior, also in shadow, has no sand votes: it stays known)."""
        seen = self.seen_near >= min_seen
        if glimpse:
            seen &= ~((self.nav >= self.glimpse_pixels) & (self.seen_close < min_close))
        if shadows:
            seen &= ~((self.obs_shadowed > 0.5 * self.obs) & (self.nav >= self.glimpse_pixels))
        return self.navigable | seen

    def write_worldmap(self, worldmap: np.ndarray) -> None:
        """Write the decisions into the starter's world map, in place.

        ``worldmap`` is (size, size, 3) float32 ``[y, x, (obstacle, rock, navigable)]``: 255 on
        obstacle / rock / navigable cells (navigable by ``map_ratio``, or half the cell sand on
        the half-metre grids), 0 elsewhere (scored by
        ``supporting_functions.map_statistics``, drawn by ``map_view``).
        """
        write_worldmap(self.nav, self.obs, float(self.min_pixels), float(self.map_ratio),
                       self.half_nav, self.half_obs, float(self.half_min_pixels),
                       float(self.half_ratio), worldmap)
        for rock in self.rocks.rocks:
            if rock.confirmed and rock.state != "abandoned":
                cx = min(max(int(rock.x), 0), self.size - 1)
                cy = min(max(int(rock.y), 0), self.size - 1)
                worldmap[cy, cx, 1] = 255


def main() -> None:
    """Map Udacity's real test_dataset with the evidence grid and print the scores."""
    import argparse
    from pathlib import Path

    from formats.recording import iter_recording_images, read_recording
    from supporting_functions import load_ground_truth, map_statistics

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("dataset", type=Path, nargs="?",
                        default=Path(__file__).resolve().parents[1].parent / "shared" / "udacity" / "test_dataset")
    args = parser.parse_args()
    truth = load_ground_truth(args.dataset.parent / "calibration_images" / "map_bw.png")
    grid = EvidenceGrid()
    frames = read_recording(args.dataset)
    for tick, (row, image) in enumerate(iter_recording_images(frames)):
        _, nav, obs, rock = perception.segment(image)
        grid.update((row.x, row.y), row.yaw, row.pitch, row.roll, nav, obs, rock, tick)
    worldmap = np.zeros((WORLD_SIZE, WORLD_SIZE, 3), np.float32)
    grid.write_worldmap(worldmap)
    stats = map_statistics(worldmap, truth, None)
    print(f"{len(frames)} frames, {grid.frames_used} used: mapped {stats.mapped} %, "
          f"fidelity {stats.fidelity} %, rocks seen {len(grid.rocks.rocks)}")


if __name__ == "__main__":
    main()
