"""Compiled (numba) kernels for the explorer's per-frame hot spots (issue #17).

Each kernel replaces a chain of NumPy calls of ``explorer.mapping`` / ``explorer.ground`` /
``explorer.planning`` and gives *exactly* their result, in the style of ``compiled.kernels``:
the same IEEE float64 / float32 operations on the same operands in the same order (numba
without ``fastmath``), float32 where NumPy computes in float32 (a Python float meeting a
float32 array is cast to float32 first, NEP 50), the same truncation toward zero.
``tests/test_explorer_kernels.py`` checks each against the NumPy formula it replaces.

Compiled on first call and cached on disk (``compiled.kernels.compiled``).

Frames and units: world cells (x, y), 1 cell = 1 m, arrays ``[y, x]``; rover frame x forward,
y left (m) from the logged position; yaw as ``cos``/``sin`` of the world heading.
"""
from __future__ import annotations

import math

import numpy as np

from compiled.kernels import compiled


#: ``ground_hits`` takes a point for farther than ``within`` when its squared distance, as
#: float64 computes it, exceeds (within * WITHIN_MARGIN)^2: then the true distance and
#: ``hypot``'s (within 1 ulp) both exceed ``within`` (the sum of squares is off by ~1e-16).
WITHIN_MARGIN = 1.0 + 1e-9


@compiled()
def ground_hits(d, o_x, o_y, o_z, within):
    """Where the rays ``d`` (N, 3) float64, in the rover's level frame (x forward, y left,
    z up), from the camera centre ``(o_x, o_y, o_z)`` m meet the flat ground z = 0.

    Returns (x, y, dist) float64 (N,): the hit point (m, x forward, y left of the logged
    position) and its horizontal distance from the camera (m); NaN for rays at or above the
    horizon (``d_z >= -1e-9``). NumPy's ``s = where(d_z < -1e-9, -o_z / d_z, nan)``,
    ``x = o_x + s * d_x``, ``y = o_y + s * d_y``, ``hypot(x - o_x, y - o_y)``, except that a
    distance clearly over ``within`` m (see ``WITHIN_MARGIN``) is ``inf``: its ``hypot``, the
    costly part, is skipped.
    """
    n = d.shape[0]
    xs = np.empty(n)
    ys = np.empty(n)
    dist = np.empty(n)
    limit = within * WITHIN_MARGIN
    limit2 = limit * limit
    for i in range(n):  # without branches (SIMD): the hit points, NaN above the horizon
        dz = d[i, 2]
        down = dz < -1e-9
        s = -o_z / (dz if down else -1.0)  # (no division by zero: numba would raise)
        xs[i] = o_x + s * d[i, 0] if down else np.nan
        ys[i] = o_y + s * d[i, 1] if down else np.nan
    for i in range(n):  # NaN points give NaN (hypot of NaN)
        a = xs[i] - o_x
        b = ys[i] - o_y
        dist[i] = np.inf if a * a + b * b > limit2 else math.hypot(a, b)
    return xs, ys, dist


@compiled()
def nearest_rock_pixel(rock, pixels, dist, rock_range):
    """(count, index) of the ground points ``i`` whose top-down pixel ``pixels[i]`` is in the
    flat rock mask ``rock`` (nonzero) and whose distance ``dist[i]`` (m) is at most
    ``rock_range``: how many there are and the first of the nearest (-1 when none), as
    ``np.count_nonzero(in_zone)`` and ``idx[argmin(dist[idx])]``."""
    count = 0
    best = -1
    for i in range(pixels.size):
        d = dist[i]
        if rock[pixels[i]] != 0 and d <= rock_range:
            if count == 0 or d < dist[best]:
                best = i
            count += 1
    return count, best


@compiled()
def add_votes(gx, gy, dist, pixels, nav, obstacles, x, y, c, s, reach, size,
              near_range, close_range, obstacle_range,
              seen, seen_near, seen_close, nav_votes, obs_votes, scratch, touched,
              half_nav, half_obs, half_scratch, half_touched, bins, shadow, shadow_margin,
              obs_shadowed, seen_clear, clear_margin):
    """One frame's votes into the evidence grid, in place (``EvidenceGrid.update``).

    Ground points ``gx``, ``gy`` (m, rover frame, x forward, y left), ``dist`` (m from the
    camera) of the top-down pixels ``pixels`` (flat indices into the masks ``nav`` and
    ``obstacles``, flat uint8, nonzero = in the mask); rover at world (``x``, ``y``) m with
    heading ``c`` = cos(yaw), ``s`` = sin(yaw). A point votes when ``dist <= reach`` (NaN
    never) and its world point x + c gx - s gy, y + s gx + c gy lies on the ``size`` x
    ``size`` map: +1 ``seen``, +1 ``seen_near`` within ``near_range`` m, +1 ``seen_close``
    within ``close_range`` m, +1 ``nav_votes`` when navigable, and when an obstacle
    ``obs_votes`` + min(1, (obstacle_range / max(dist, 1e-3))^2).

    As NumPy's ``grid += np.bincount(cells, weights, minlength)``: each cell's votes of the
    frame are summed in float64 in pixel order (``scratch``, (7, size * size) float64, all
    zero, left zero), then added once to the float32 grids (``float32(float64(grid) +
    sum)``). ``touched`` (int64, at least ``pixels.size`` long) is working space. The grids
    are (size, size) float32 ``[y, x]``. Returns the number of voting pixels.

    The same navigable and obstacle votes go, summed the same way, to the half-metre grids
    ``half_nav`` and ``half_obs`` ((2 size, 2 size) float32 ``[y, x]``: sub-cell
    (int(2 wx), int(2 wy))), with ``half_scratch`` ((3, 4 size * size) float64, all zero, left
    zero: per sub-cell count, navigable, obstacle) and ``half_touched`` (as ``touched``).

    Shadows: ``bins`` (int64 per pixel) is the pixel's bearing bin from the camera, ``shadow``
    (float64 per bin, all ``inf``, left ``inf``) working space. An obstacle pixel more than
    ``shadow_margin`` m beyond the nearest obstacle pixel of its bin (within ``reach``) lies in
    that obstacle's shadow: the flat-ground projection puts the obstacle's face on ground it
    hides (a wall's interior, or a passage behind a boulder). Its weight goes to
    ``obs_shadowed`` too (a (size, size) float32 grid, summed like the others; scratch row 5).
    A pixel of any class within ``close_range`` m and no farther than ``clear_margin`` m
    beyond the nearest obstacle pixel of its bin adds +1 to ``seen_clear`` (scratch row 6):
    its cell was in plain view from close, not behind an obstacle's face. ``shadow_margin``
    ``inf``: no shadows (``seen_clear`` counts as ``seen_close``).
    """
    shadows = shadow_margin < np.inf
    if shadows:
        for i in range(pixels.size):
            d = dist[i]
            if d <= reach and obstacles[pixels[i]] != 0 and d < shadow[bins[i]]:
                shadow[bins[i]] = d
    n_touched = 0
    n_half = 0
    voters = 0
    for i in range(pixels.size):
        d = dist[i]
        if not d <= reach:
            continue
        wx = x + c * gx[i] - s * gy[i]
        wy = y + s * gx[i] + c * gy[i]
        if not (wx >= 0 and wx < size and wy >= 0 and wy < size):
            continue
        cell = np.int64(wy) * size + np.int64(wx)
        half = np.int64(2.0 * wy) * (2 * size) + np.int64(2.0 * wx)
        voters += 1
        if scratch[0, cell] == 0.0:
            touched[n_touched] = cell
            n_touched += 1
        scratch[0, cell] += 1.0
        if half_scratch[0, half] == 0.0:
            half_touched[n_half] = half
            n_half += 1
        half_scratch[0, half] += 1.0
        if d <= near_range:
            scratch[1, cell] += 1.0
        shaded = shadows and d > shadow[bins[i]] + shadow_margin
        if d <= close_range:
            scratch[2, cell] += 1.0
            if not (shadows and d > shadow[bins[i]] + clear_margin):
                scratch[6, cell] += 1.0
        p = pixels[i]
        if nav[p] != 0:
            scratch[3, cell] += 1.0
            half_scratch[1, half] += 1.0
        if obstacles[p] != 0:
            q = obstacle_range / max(d, 1e-3)
            w = min(1.0, q * q)
            scratch[4, cell] += w
            half_scratch[2, half] += w
            if shaded:
                scratch[5, cell] += w
    for k in range(n_half):
        half = half_touched[k]
        hy = half // (2 * size)
        hx = half - hy * (2 * size)
        half_nav[hy, hx] = np.float32(np.float64(half_nav[hy, hx]) + half_scratch[1, half])
        half_obs[hy, hx] = np.float32(np.float64(half_obs[hy, hx]) + half_scratch[2, half])
        for j in range(3):
            half_scratch[j, half] = 0.0
    for k in range(n_touched):
        cell = touched[k]
        cy = cell // size
        cx = cell - cy * size
        seen[cy, cx] = np.float32(np.float64(seen[cy, cx]) + scratch[0, cell])
        seen_near[cy, cx] = np.float32(np.float64(seen_near[cy, cx]) + scratch[1, cell])
        seen_close[cy, cx] = np.float32(np.float64(seen_close[cy, cx]) + scratch[2, cell])
        nav_votes[cy, cx] = np.float32(np.float64(nav_votes[cy, cx]) + scratch[3, cell])
        obs_votes[cy, cx] = np.float32(np.float64(obs_votes[cy, cx]) + scratch[4, cell])
        obs_shadowed[cy, cx] = np.float32(np.float64(obs_shadowed[cy, cx]) + scratch[5, cell])
        seen_clear[cy, cx] = np.float32(np.float64(seen_clear[cy, cx]) + scratch[6, cell])
        for j in range(7):
            scratch[j, cell] = 0.0
    if shadows:
        shadow[:] = np.inf
    return voters


@compiled(inline="always")
def _navigable(nav, obs, min_pixels, ratio):
    """The evidence grid's navigable rule on one cell, in float32 as NumPy computes it:
    ``nav >= min_pixels and nav >= ratio * (nav + obs)`` (``min_pixels`` and ``ratio``
    float32)."""
    return nav >= min_pixels and nav >= ratio * (nav + obs)


@compiled()
def navigable_by(nav_votes, obs_votes, min_pixels, ratio):
    """bool ``[y, x]``: ``EvidenceGrid._navigable_by(ratio)`` of the float32 vote grids
    (``min_pixels`` and ``ratio`` rounded to float32, as NumPy does with Python floats)."""
    m = np.float32(min_pixels)
    r = np.float32(ratio)
    out = np.empty(nav_votes.shape, np.bool_)
    for iy in range(nav_votes.shape[0]):
        for ix in range(nav_votes.shape[1]):
            out[iy, ix] = _navigable(nav_votes[iy, ix], obs_votes[iy, ix], m, r)
    return out


@compiled(inline="always")
def _half_sand(half_nav, half_obs, iy, ix, min_pixels, ratio):
    """Whether at least two of cell (ix, iy)'s four half-metre sub-cells pass the navigable
    rule (``_navigable`` with ``min_pixels``, ``ratio``, float32): half the cell is sand."""
    count = 0
    for dy in range(2):
        for dx in range(2):
            if _navigable(half_nav[2 * iy + dy, 2 * ix + dx], half_obs[2 * iy + dy, 2 * ix + dx],
                          min_pixels, ratio):
                count += 1
    return count >= 2


@compiled()
def write_worldmap(nav_votes, obs_votes, min_pixels, ratio, half_nav, half_obs, half_min_pixels,
                   half_ratio, worldmap):
    """The world map's channels from the vote grids, in place (``EvidenceGrid.write_worldmap``
    without the rocks): ``worldmap[y, x]`` (float32) = (255 if obstacle, 0, 255 if navigable).
    Navigable: by ``ratio`` (``_navigable``), or half the cell sand on the half-metre grids
    (``_half_sand`` with ``half_min_pixels``, ``half_ratio``); obstacle: ``obs >= min_pixels``
    and not navigable."""
    m = np.float32(min_pixels)
    r = np.float32(ratio)
    hm = np.float32(half_min_pixels)
    hr = np.float32(half_ratio)
    full = np.float32(255.0)
    zero = np.float32(0.0)
    for iy in range(nav_votes.shape[0]):
        for ix in range(nav_votes.shape[1]):
            nv = nav_votes[iy, ix]
            ov = obs_votes[iy, ix]
            mapped = _navigable(nv, ov, m, r) or _half_sand(half_nav, half_obs, iy, ix, hm, hr)
            worldmap[iy, ix, 0] = full if (ov >= m and not mapped) else zero
            worldmap[iy, ix, 1] = zero
            worldmap[iy, ix, 2] = full if mapped else zero


@compiled()
def unknown_reached(cell_ys, cell_xs, unknown, steps):
    """Cells of ``unknown`` (bool ``[y, x]``) reached from the cells (``cell_ys``,
    ``cell_xs``) (int, in the array, each once) in at most ``steps`` (>= 1) 8-connected steps
    through ``unknown`` cells, the start cells counted when unknown: breadth-first, one level
    per step. Equals ``count_nonzero`` of ``binary_dilation(seed, EIGHT) & unknown`` followed
    by ``steps - 1`` iterations of ``binary_dilation(..., EIGHT, mask=unknown)``."""
    h, w = unknown.shape
    visited = np.zeros((h, w), np.bool_)
    queue_y = np.empty(h * w, np.int64)
    queue_x = np.empty(h * w, np.int64)
    tail = 0
    count = 0
    for k in range(cell_ys.size):
        cy, cx = cell_ys[k], cell_xs[k]
        if not visited[cy, cx]:
            visited[cy, cx] = True
            queue_y[tail] = cy
            queue_x[tail] = cx
            tail += 1
            if unknown[cy, cx]:
                count += 1
    head = 0
    for _ in range(steps):
        level_end = tail
        while head < level_end:
            cy, cx = queue_y[head], queue_x[head]
            head += 1
            for ny in range(max(cy - 1, 0), min(cy + 2, h)):
                for nx in range(max(cx - 1, 0), min(cx + 2, w)):
                    if unknown[ny, nx] and not visited[ny, nx]:
                        visited[ny, nx] = True
                        queue_y[tail] = ny
                        queue_x[tail] = nx
                        tail += 1
                        count += 1
        if head == tail:
            break
    return count


@compiled()
def pursuit_points(path, lo, hi, x, y, lookahead):
    """(i, j) for pure pursuit on ``path`` ((N, 2) float64 world points, m) from the rover at
    (``x``, ``y``) m: ``i`` the point nearest the rover among ``lo..hi-1`` (the first of them,
    as ``lo + argmin(hypot(...))``, NaN first as NumPy's ``argmin``), ``j`` the first point
    from ``i`` on at least ``lookahead`` m from the rover (the last point when none is)."""
    best = lo
    best_d = math.hypot(path[lo, 0] - x, path[lo, 1] - y)
    if not math.isnan(best_d):
        for k in range(lo + 1, hi):
            d = math.hypot(path[k, 0] - x, path[k, 1] - y)
            if math.isnan(d):
                best = k
                break
            if d < best_d:
                best = k
                best_d = d
    n = path.shape[0]
    for k in range(best, n):
        if math.hypot(path[k, 0] - x, path[k, 1] - y) >= lookahead:
            return best, k
    return best, n - 1
