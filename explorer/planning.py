"""Planning on the rover's own map: cost grid with clearance, frontiers, shortest paths.

Cost grid. A cell is *free* if the evidence grid decided it navigable and recovery has not
marked it blocked. Its clearance ``c`` is its Euclidean distance (m, cell centres) to the
nearest non-free cell (``scipy.ndimage.distance_transform_edt``): 1 next to a wall. The cost of
a metre of travel through a free cell is

    cost = 1 + clearance_weight * max(0, safe_clearance - c)^2

so paths keep to the middle of corridors and only cut corners where there is room; non-free
cells are impassable (``inf``).

Shortest paths. ``skimage.graph.MCP_Geometric`` (Dijkstra on the 8-connected grid, each move
costing its length times the mean cost of its two cells) gives the cumulative cost from the
rover's cell to every cell in one pass; paths to any end cell are then a ``traceback``.

Frontiers. A frontier cell is a free cell with an 8-neighbour the camera has not yet covered
(``EvidenceGrid.known``): where driving can still reveal map. Frontier cells are grouped into
8-connected clusters (``scipy.ndimage.label``); each cluster's goal is its cheapest reachable
cell, and the chosen cluster minimises

    score = path_cost - gain_weight * min(size, gain_cap)

(cheap to reach and large), excluding cells already given up (``exhausted``).

Area behind a frontier. A small frontier may open onto a large unseen region (a narrow
corridor mouth), so whether a frontier still pays for its trip is judged by the unknown area
behind it, not by its own size: ``unknown_behind`` floods from the cluster through unknown
cells, at most ``radius`` m (8-connected steps), and counts the cells reached (m^2).

Frames: world cells, 1 cell = 1 m, arrays ``grid[y, x]``; a cell's centre is (x + 0.5, y + 0.5).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import ndimage
from skimage.graph import MCP_Geometric

from .kernels import unknown_reached

EIGHT = np.ones((3, 3), bool)


@dataclasses.dataclass
class CostGrid:
    """Free cells, their clearance (m) and the travel cost per metre (``inf`` = impassable).

    ``window`` (rows, columns slices, or None when no cell is free) holds every free cell with
    a border of one cell (clipped to the map): outside it the clearance is 0 and the cost
    ``inf``, so the distance transform, the shortest paths and the frontier search are worked
    on it alone (the map is mostly unknown, and only free cells count)."""

    free: np.ndarray
    clearance: np.ndarray
    cost: np.ndarray
    window: tuple[slice, slice] | None = None


def free_window(free: np.ndarray) -> tuple[slice, slice] | None:
    """The bounding box of the True cells of ``free`` (bool ``[y, x]``) grown by one cell on
    each side and clipped to the array, as (rows, columns) slices; None when there are none.

    Every cell of its border ring inside the array is False, so the nearest False cell of any
    True cell (or of any cell's 3 x 3 neighbourhood) lies in the window."""
    rows = np.flatnonzero(free.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(free.any(axis=0))
    return (slice(max(int(rows[0]) - 1, 0), int(rows[-1]) + 2),
            slice(max(int(cols[0]) - 1, 0), int(cols[-1]) + 2))


def cost_grid(navigable: np.ndarray, blocked: np.ndarray | None = None,
              safe_clearance: float = 3.0, clearance_weight: float = 3.0,
              force_free: tuple[int, int] | None = None) -> CostGrid:
    """The cost grid of a map: ``navigable`` and ``blocked`` are bool ``[y, x]``.

    ``force_free`` (x, y) is a cell made free whatever the map says (the rover's own cell, which
    the camera never sees under it).
    """
    free = navigable.copy() if blocked is None else navigable & ~blocked
    if force_free is not None:
        fx, fy = force_free
        if 0 <= fy < free.shape[0] and 0 <= fx < free.shape[1]:
            free[fy, fx] = True
    clearance = np.zeros(free.shape)
    cost = np.full(free.shape, np.inf)
    window = free_window(free)
    if window is not None:  # the same values as over the whole map (see ``free_window``)
        inside = free[window]
        clearance[window] = ndimage.distance_transform_edt(inside)
        shortfall = np.maximum(0.0, safe_clearance - clearance[window])
        cost[window] = np.where(inside, 1.0 + clearance_weight * shortfall ** 2, np.inf)
    return CostGrid(free, clearance, cost, window)


def frontier_cells(free: np.ndarray, known: np.ndarray,
                   window: tuple[slice, slice] | None = None) -> np.ndarray:
    """bool ``[y, x]``: free cells with an unknown 8-neighbour (cells off the map are known).

    ``window`` (``CostGrid.window``): worked there only, where all the free cells and their
    neighbours are."""
    if window is None:
        window = (slice(None), slice(None))
    out = np.zeros(free.shape, bool)
    unknown = ~known[window]
    near_unknown = ndimage.binary_dilation(unknown, structure=EIGHT, border_value=0)
    out[window] = free[window] & near_unknown
    return out


@dataclasses.dataclass
class Frontier:
    """One cluster of frontier cells: ``cells`` (N, 2) as (y, x), its goal cell and path cost."""

    cells: np.ndarray
    goal: tuple[int, int]  # (x, y)
    cost: float
    score: float
    behind: int | None = None  # unknown cells behind it (``unknown_behind``), when asked for

    @property
    def size(self) -> int:
        return len(self.cells)


def frontier_clusters(frontier: np.ndarray, costs: np.ndarray, gain_weight: float = 1.0,
                      gain_cap: int = 30, exhausted: np.ndarray | None = None,
                      min_size: int = 1, pose: tuple[float, float, float] | None = None,
                      turn_weight: float = 0.0, unknown: np.ndarray | None = None,
                      behind_radius: float = 6.0, min_behind: int | None = None,
                      window: tuple[slice, slice] | None = None) -> list[Frontier]:
    """Reachable frontier clusters, best first.

    ``costs`` is the cumulative path cost from the rover (``inf`` = unreachable);
    ``exhausted`` (bool ``[y, x]``) cells never count as frontier. With ``pose`` (x, y m, yaw
    deg) a goal at bearing ``b`` from the heading costs ``turn_weight * |b| / 180`` more (turning
    round is slow: in place at 45 deg/s, and the way back is usually mapped already).
    With ``unknown`` (bool ``[y, x]``, cells not yet covered) each cluster's ``behind`` is the
    unknown area behind it within ``behind_radius`` m (``unknown_behind``), and a cluster
    smaller than ``min_size`` is still offered when ``min_behind`` or more unknown cells lie
    behind it (a narrow corridor mouth). ``window`` (rows, columns slices, e.g.
    ``CostGrid.window``) holds every frontier cell: the clusters are searched there only (the
    same clusters, numbered in the same raster order).
    """
    if exhausted is not None:
        frontier = frontier & ~exhausted
    y0, x0 = (0, 0) if window is None else (window[0].start, window[1].start)
    labels, n = ndimage.label(frontier if window is None else frontier[window], structure=EIGHT)
    if n == 0:
        return []
    ys, xs = np.nonzero(labels)
    lab = labels[ys, xs]
    ys, xs = ys + y0, xs + x0
    c = costs[ys, xs]
    order = np.lexsort((c, lab))  # by label, then cost
    ys, xs, lab, c = ys[order], xs[order], lab[order], c[order]
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
    ends = np.r_[starts[1:], len(lab)]
    out = []
    for s, e in zip(starts, ends):
        size = int(e - s)
        if not np.isfinite(c[s]):
            continue
        cells = np.stack([ys[s:e], xs[s:e]], axis=1)
        behind = None if unknown is None else unknown_behind(cells, unknown, behind_radius)
        if size < min_size and (behind is None or min_behind is None or behind < min_behind):
            continue
        score = float(c[s]) - gain_weight * min(size, gain_cap)
        if pose is not None and turn_weight:
            bearing = np.degrees(np.arctan2(ys[s] + 0.5 - pose[1], xs[s] + 0.5 - pose[0])) - pose[2]
            score += turn_weight * abs((bearing + 180.0) % 360.0 - 180.0) / 180.0
        out.append(Frontier(cells, (int(xs[s]), int(ys[s])), float(c[s]), score, behind))
    out.sort(key=lambda f: f.score)
    return out


def unknown_behind(cells: np.ndarray, unknown: np.ndarray, radius: float = 6.0) -> int:
    """Unknown cells (m^2) reachable from frontier ``cells`` ((N, 2) as (y, x)) through
    ``unknown`` cells (bool ``[y, x]``) in at most ``radius`` 8-connected steps: a cheap, bounded
    estimate of the unseen area a visit to the frontier may reveal. Worked round the cluster
    only, so it costs little whatever the map's size."""
    # A breadth-first flood: the first step leaves the frontier (free cells) for its unknown
    # neighbours, each later one goes on through unknown cells (the binary dilation of the
    # cluster, then ``r - 1`` dilations masked by ``unknown``).
    steps = max(int(math.ceil(radius)), 1)
    return int(unknown_reached(np.ascontiguousarray(cells[:, 0]), np.ascontiguousarray(cells[:, 1]),
                               np.ascontiguousarray(unknown, dtype=bool), steps))


class PathPlanner:
    """Cumulative costs from one start cell over a cost grid, and paths from them.

    ``plan(grid, start)`` runs one Dijkstra pass (``MCP_Geometric.find_costs``); afterwards
    ``cost_to(cell)`` and ``path_to(cell)`` are cheap. Cells are (x, y).
    """

    def __init__(self) -> None:
        self.start: tuple[int, int] | None = None
        self.costs: np.ndarray | None = None
        self._mcp: MCP_Geometric | None = None
        self._origin = (0, 0)  # (row, column) of the cell the search's array starts at

    def plan(self, grid: CostGrid, start: tuple[int, int]) -> np.ndarray:
        """Cumulative cost (m, weighted) from ``start`` (x, y) to every cell; ``inf`` if none.

        The search runs on ``grid.window`` when the start is in it: every cell outside has
        cost ``inf``, which Dijkstra never enters, so the costs and paths are those of the
        whole map (the same pushes and pops in the same order)."""
        self.start = start
        rows, cols = grid.window or (slice(0, grid.cost.shape[0]), slice(0, grid.cost.shape[1]))
        if not (rows.start <= start[1] < rows.stop and cols.start <= start[0] < cols.stop):
            rows, cols = slice(0, grid.cost.shape[0]), slice(0, grid.cost.shape[1])
        self._origin = (rows.start, cols.start)
        self._mcp = MCP_Geometric(grid.cost[rows, cols], fully_connected=True)
        costs, _ = self._mcp.find_costs([(start[1] - rows.start, start[0] - cols.start)])
        self.costs = np.full(grid.cost.shape, np.inf)
        self.costs[rows, cols] = costs
        return self.costs

    def cost_to(self, cell: tuple[int, int]) -> float:
        x, y = cell
        if self.costs is None or not (0 <= y < self.costs.shape[0] and 0 <= x < self.costs.shape[1]):
            return float("inf")
        return float(self.costs[y, x])

    def path_to(self, cell: tuple[int, int]) -> np.ndarray | None:
        """World points (N, 2) in metres (cell centres) from the start to ``cell``, or None
        when no path exists."""
        if not np.isfinite(self.cost_to(cell)):
            return None
        r0, c0 = self._origin
        rc = np.asarray(self._mcp.traceback((cell[1] - r0, cell[0] - c0)), float) + (r0, c0)
        return smooth_path(rc[:, ::-1] + 0.5)

    def best_cell_near(self, x: float, y: float, radius: float, free: np.ndarray,
                       sight: np.ndarray | None = None, sight_slack: float = 1.0,
                       room: np.ndarray | None = None, room_weight: float = 4.0,
                       avoid: list[tuple[int, int]] | None = None) -> tuple[int, int] | None:
        """The cheapest reachable free cell within ``radius`` m of world point (x, y), with the
        distance to the point counted too (cost + 2 * distance), or None.

        With ``sight`` (bool ``[y, x]``, True = blocks the view, e.g. decided obstacle) only
        cells with a clear straight line to the point count, up to ``sight_slack`` m short of it
        (the point's own surroundings may be mixed): the last metres to a rock are driven
        straight at it. With ``room`` (clearance, m, ``[y, x]``) a cell with more free space
        round it scores better, by ``room_weight`` per metre up to 2 m (an approach with room
        to turn and back out); cells within 1.5 m of an ``avoid`` cell (x, y) do not count
        (an approach that failed before)."""
        if self.costs is None:
            return None
        r = int(np.ceil(radius))
        cx, cy = int(x), int(y)
        y0, y1 = max(cy - r, 0), min(cy + r + 1, free.shape[0])
        x0, x1 = max(cx - r, 0), min(cx + r + 1, free.shape[1])
        if y0 >= y1 or x0 >= x1:
            return None
        yy, xx = np.mgrid[y0:y1, x0:x1]
        d = np.hypot(xx + 0.5 - x, yy + 0.5 - y)
        score = self.costs[y0:y1, x0:x1] + 2.0 * d
        ok = (d <= radius) & free[y0:y1, x0:x1]
        if room is not None:
            score = score - room_weight * np.minimum(room[y0:y1, x0:x1], 2.0)
        for ax, ay in avoid or ():
            ok &= np.hypot(xx - ax, yy - ay) > 1.5
        if sight is not None and ok.any():
            ok[ok] = line_of_sight(xx[ok] + 0.5, yy[ok] + 0.5, x, y, sight, sight_slack)
        score = np.where(ok, score, np.inf)
        i = int(np.argmin(score))
        if not np.isfinite(score.flat[i]):
            return None
        return int(xx.flat[i]), int(yy.flat[i])


def path_left(path: np.ndarray | None, pose: tuple[float, float, float]) -> float:
    """Length (m) of ``path`` (world points, m) from its point nearest the rover to its end;
    ``inf`` without a path."""
    if path is None or len(path) == 0:
        return math.inf
    return length_from(path, nearest_point(path, pose))


def nearest_point(path: np.ndarray, pose: tuple[float, float, float]) -> int:
    """Index of the point of ``path`` (world points, m, at least one) nearest the rover at
    ``pose`` (x, y m, ...); the first of them on a tie."""
    return int(np.argmin(np.hypot(path[:, 0] - pose[0], path[:, 1] - pose[1])))


def length_from(path: np.ndarray, i: int) -> float:
    """Length (m) of ``path`` (world points, m) from its point ``i`` to its end."""
    rest = path[i:]
    return float(np.hypot(*np.diff(rest, axis=0).T).sum()) if len(rest) > 1 else 0.0


def line_of_sight(xs: np.ndarray, ys: np.ndarray, x: float, y: float, blocks: np.ndarray,
                  slack: float = 0.0, step: float = 0.25) -> np.ndarray:
    """bool per start point (``xs``, ``ys``, m): whether the straight line to (x, y) crosses no
    cell of ``blocks`` (bool ``[y, x]``), sampled every ``step`` m and ignoring its last
    ``slack`` m."""
    dx, dy = x - xs, y - ys
    length = np.hypot(dx, dy)
    n = int(np.ceil(max(float(length.max(initial=0.0)), step) / step)) + 1
    t = np.linspace(0.0, 1.0, n)[None, :]
    keep = t * length[:, None] <= np.maximum(length[:, None] - slack, 0.0)
    px = (xs[:, None] + t * dx[:, None]).astype(int)
    py = (ys[:, None] + t * dy[:, None]).astype(int)
    inside = (px >= 0) & (px < blocks.shape[1]) & (py >= 0) & (py < blocks.shape[0])
    hit = np.zeros(px.shape, bool)
    hit[inside] = blocks[py[inside], px[inside]]
    return ~(hit & keep).any(axis=1)


def smooth_path(path: np.ndarray, window: int = 5, passes: int = 2) -> np.ndarray:
    """Moving-average smoothing of a grid path (world points, m), ends kept: the 8-connected
    staircase becomes a curve that pure pursuit can follow without zigzagging."""
    if len(path) < 3:
        return path
    out = path.copy()
    half = window // 2
    for _ in range(passes):
        padded = np.vstack([np.repeat(out[:1], half, 0), out, np.repeat(out[-1:], half, 0)])
        kernel = np.ones(window) / window
        sm = np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in (0, 1)], axis=1)
        sm[0], sm[-1] = path[0], path[-1]
        out = sm
    return out


def path_blocked(path: np.ndarray, free: np.ndarray, skip: int = 1) -> bool:
    """Whether any cell of ``path`` (world points, m) after the first ``skip`` is not free."""
    cells = path[skip:].astype(int)
    if len(cells) == 0:
        return False
    return not bool(free[cells[:, 1], cells[:, 0]].all())


def main() -> None:
    """Plan on a small hand-made map: print the frontiers and the path to the best one."""
    nav = np.zeros((20, 30), bool)
    nav[2:8, 2:28] = True  # a corridor
    nav[8:18, 20:26] = True  # a branch going down
    known = nav.copy()
    known[:, :] = True
    known[14:20, 18:28] = False  # the end of the branch is unexplored
    grid = cost_grid(nav)
    planner = PathPlanner()
    costs = planner.plan(grid, (3, 4))
    fronts = frontier_clusters(frontier_cells(grid.free, known), costs)
    for f in fronts:
        print(f"frontier of {f.size} cells, goal {f.goal}, cost {f.cost:.1f}, score {f.score:.1f}")
    path = planner.path_to(fronts[0].goal)
    canvas = np.where(nav, ".", "#").astype("<U1")
    canvas[~known & nav] = "?"
    for px, py in path.astype(int):
        canvas[py, px] = "*"
    print("\n".join("".join(row) for row in canvas))


if __name__ == "__main__":
    main()
