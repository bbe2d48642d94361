"""Compiled (numba) kernels for the server's per-telemetry hot spots.

Each kernel replaces a chain of NumPy/OpenCV calls and must give *exactly* their result:
the same IEEE float64/float32 operations on the same operands in the same order (numba
without ``fastmath``: no FMA contraction, no reassociation), the same integer truncation
and clipping. ``tests/test_kernels.py`` checks each kernel against the NumPy formula it
replaces, on real frames and random inputs.

Compiled on first call and cached on disk (``cache=True``): in ``__pycache__`` beside
this file, or, when that is not writable, numba's user-wide cache (``~/.cache/numba``);
``NUMBA_CACHE_DIR`` overrides both. Compiling all kernels takes 3-7 s on the busy
2-core development machine, loading them from the cache about 0.5 s; ``rover_drive``
does either before it listens (``warm_up``), not in the first telemetry.

Frames and units: world map cells are (x, y) in metres, flat index ``y * 200 + x``; the
world map is (200, 200, 3) float32 (red obstacle evidence, green rock, blue navigable);
rover-frame pixel coordinates are in top-down pixels (10 px = 1 m).
"""
from __future__ import annotations

import warnings

import numba
import numpy as np


def compiled(inline: str = "never"):
    """``numba.njit(cache=True, nogil=True)``, without ``fastmath`` (IEEE semantics).

    When numba finds no writable cache directory (it raises at decoration time: the
    source tree and the user-wide cache both read-only, and no ``NUMBA_CACHE_DIR``), the
    kernel is compiled without the disk cache instead: in every process, a few seconds.
    """
    def decorate(func):
        try:
            return numba.njit(cache=True, nogil=True, inline=inline)(func)
        except RuntimeError as exc:  # "cannot cache function ...: no locator available"
            warnings.warn(f"kernels: {exc}; compiling {func.__name__} without a disk cache "
                          f"(set NUMBA_CACHE_DIR to a writable directory)", RuntimeWarning)
            return numba.njit(cache=False, nogil=True, inline=inline)(func)
    return decorate


#: Per support pixel, the bits of ``support_cells``' mask code.
NAV_BIT, OBSTACLE_BIT, ROCK_BIT = 1, 2, 4
#: Listing 10: obstacle evidence per sighting, and the value of a seen navigable/rock cell.
OBSTACLE_STEP = np.float32(2.0)
SEEN = np.float32(255.0)


#: ``support_cells`` needs |position| below this (m): then ``x / scale + pos`` stays far
#: inside int64 and truncate-then-clip equals clip-then-truncate (the caller checks).
MAX_POSITION = 1e9


@compiled()
def support_cells(nav, obstacles, rock, support_index, support_x, support_y,
                  cos, sin, xpos, ypos, scale, world_size):
    """The unique flat world cells (sorted int64) of the (navigable, obstacle, rock) pixels.

    ``nav``, ``obstacles``, ``rock``: flat (160 * 320) uint8 masks of the top-down view
    (nonzero = in the mask). ``support_index``: flat indices of the pixels where a mask
    can be nonzero; ``support_x``/``support_y``: their rover-frame coordinates (px,
    float64). ``cos``, ``sin``: of the yaw (computed by the caller as ``pix_to_world``
    does); ``xpos``, ``ypos``: rover position (m, finite, |.| < ``MAX_POSITION``);
    ``scale``: px per m; ``world_size``: cells per side.

    Per pixel exactly ``pix_to_world``: x' = x*cos - y*sin, y' = x*sin + y*cos (each
    product rounded, then the sum), / scale + pos, then NumPy's truncation toward zero
    (``np.int_``) and clip to [0, world_size - 1] -- computed as clip to [0, world_size - 1]
    in float64 then truncation, which is the same for finite values that fit an int64.
    Every support pixel is mapped (a branch-free, vectorised loop); the pixels' mask bits
    are then OR-ed into a window over the cells' bounding box, read row-major.
    """
    n = support_index.size
    cell_x = np.empty(n, np.int32)
    cell_y = np.empty(n, np.int32)
    top = np.float64(world_size - 1)
    for i in range(n):
        x = support_x[i]
        y = support_y[i]
        xw = (x * cos - y * sin) / scale + xpos
        yw = (x * sin + y * cos) / scale + ypos
        xw = 0.0 if xw < 0.0 else xw
        xw = top if xw > top else xw
        yw = 0.0 if yw < 0.0 else yw
        yw = top if yw > top else yw
        cell_x[i] = np.int32(xw)
        cell_y[i] = np.int32(yw)
    x0 = cell_x.min()
    x1 = cell_x.max()
    y0 = cell_y.min()
    y1 = cell_y.max()
    w = x1 - x0 + 1
    h = y1 - y0 + 1
    window = np.zeros(w * h, np.uint8)
    # Neighbouring pixels mostly share a cell (10 x 10 px per cell): OR their bits in a
    # register and write once per run, instead of a read-modify-write per pixel.
    run_key = -1
    run_code = 0
    for i in range(n):
        p = support_index[i]
        code = (NAV_BIT * (nav[p] != 0) | OBSTACLE_BIT * (obstacles[p] != 0)
                | ROCK_BIT * (rock[p] != 0))
        key = (cell_y[i] - y0) * w + (cell_x[i] - x0)
        if key != run_key:
            if run_key >= 0:
                window[run_key] |= run_code
            run_key = key
            run_code = code
        else:
            run_code |= code
    window[run_key] |= run_code
    counts = np.zeros(3, np.int64)
    for k in range(w * h):
        c = window[k]
        counts[0] += (c & NAV_BIT) != 0
        counts[1] += (c & OBSTACLE_BIT) != 0
        counts[2] += (c & ROCK_BIT) != 0
    out_nav = np.empty(counts[0], np.int64)
    out_obs = np.empty(counts[1], np.int64)
    out_rock = np.empty(counts[2], np.int64)
    a = 0
    b = 0
    r = 0
    for k in range(w * h):
        c = window[k]
        if c == 0:
            continue
        cell = np.int64(k // w + y0) * world_size + (k % w + x0)
        if c & NAV_BIT:
            out_nav[a] = cell
            a += 1
        if c & OBSTACLE_BIT:
            out_obs[b] = cell
            b += 1
        if c & ROCK_BIT:
            out_rock[r] = cell
            r += 1
    return out_nav, out_obs, out_rock


@compiled()
def update_unique_cells(cells, nav, obstacle, rock):
    """Report Listing 10 on a (N, 3) float32 view of the world map, in place.

    Each cell list holds a cell at most once. Per cell, in Listing 10's order: obstacle
    evidence +2 (float32), red reset where navigable, green 255 where rock, blue reset
    where obstacle, blue 255 where navigable (navigable wins). Equal to NumPy's
    ``cells[obstacle, 0] += 2; cells[nav, 0] = 0; cells[rock, 1] = 255;
    cells[obstacle, 2] = 0; cells[nav, 2] = 255`` (the five steps touch each cell
    independently).
    """
    for c in obstacle:
        cells[c, 0] += OBSTACLE_STEP
    for c in nav:
        cells[c, 0] = 0
    for c in rock:
        cells[c, 1] = SEEN
    for c in obstacle:
        cells[c, 2] = 0
    for c in nav:
        cells[c, 2] = SEEN


@compiled()
def map_scores(worldmap, ground_truth, samples_x, samples_y, located_within):
    """The counts and located flags of ``supporting_functions.map_statistics``.

    ``worldmap``: (200, 200, 3) float32; ``ground_truth``: (200, 200, >=2) uint8 (green =
    navigable); ``samples_x``/``samples_y``: float64 sample positions (m);
    ``located_within``: squared distance (m^2) under which a rock cell locates a sample.
    Returns (good, total, truth_count, located): navigable cells (blue > 0) that are
    navigable in the truth, navigable cells, truth navigable cells, and per sample whether
    some rock cell (green > 0) at (x, y) has (sx - x)^2 + (sy - y)^2 < located_within --
    NumPy's ``min(d2) < 9.0``: false when a coordinate is NaN (the minimum is NaN then).
    """
    rows, cols = worldmap.shape[0], worldmap.shape[1]
    good = 0
    total = 0
    truth_count = 0
    rock_x = np.empty(rows * cols, np.float64)
    rock_y = np.empty(rows * cols, np.float64)
    rocks = 0
    for y in range(rows):
        for x in range(cols):
            nav = np.int64(worldmap[y, x, 2] > 0)
            truth = np.int64(ground_truth[y, x, 1] > 0)
            total += nav
            truth_count += truth
            good += nav & truth
            if worldmap[y, x, 1] > 0:
                rock_x[rocks] = x
                rock_y[rocks] = y
                rocks += 1
    n = samples_x.size
    located = np.zeros(n, np.bool_)
    for s in range(n):
        sx = samples_x[s]
        sy = samples_y[s]
        if np.isnan(sx) or np.isnan(sy):
            continue
        for k in range(rocks):
            dx = sx - rock_x[k]
            dy = sy - rock_y[k]
            if dx * dx + dy * dy < located_within:
                located[s] = True
                break
    return good, total, truth_count, located


@compiled()
def split_channels(worldmap, red, blue):
    """Copy the obstacle (0) and navigable (2) channels of the (H, W, 3) float32 world map
    into the contiguous (H, W) ``red`` and ``blue``; return their nonzero counts."""
    red_count = 0
    blue_count = 0
    for y in range(worldmap.shape[0]):
        for x in range(worldmap.shape[1]):
            r = worldmap[y, x, 0]
            b = worldmap[y, x, 2]
            red[y, x] = r
            blue[y, x] = b
            red_count += r != 0
            blue_count += b != 0
    return red_count, blue_count


@compiled()
def scale_channel(channel, scale, out):
    """``out = channel * scale`` as NumPy's ``channel *= scale`` computes it for a float32
    array and a float64 scalar: each value widened to float64, multiplied, rounded to
    float32. ``channel`` and ``out`` (any shape, C-contiguous) may be the same array."""
    src = channel.ravel()
    dst = out.ravel()
    for i in range(src.size):
        dst[i] = np.float32(np.float64(src[i]) * scale)


@compiled()
def plot_map(red, blue, ground_truth, blend, view):
    """The map inset's pixels before the sample marks and text, north up, into ``view``.

    ``red``/``blue``: (H, W) float32 obstacle / navigable channels, already normalised
    (``scale_channel``). Per cell as ``map_view`` does it with NumPy: obstacle := 0 where
    navigable >= obstacle, each clipped to [0, 255] and truncated to uint8 (the plot map's
    red and blue; green 0). ``blend[p, g]``: OpenCV's ``addWeighted(p, 1.0, g, 0.5, 0)``
    for every pair of bytes, applied per channel with the ground truth (H, W, 3) uint8.
    ``view`` (H, W, 3) uint8 gets row H - 1 - y for map row y (``cv2.flip(view, 0)``).
    Values must be finite (no NaN: the caller checks the channel sums).
    """
    rows, cols = red.shape[0], red.shape[1]
    zero = np.float32(0)
    top = np.float32(255)
    for y in range(rows):
        out = rows - 1 - y
        for x in range(cols):
            o = red[y, x]
            b = blue[y, x]
            o = zero if b >= o else o
            o = zero if o < zero else o
            o = top if o > top else o
            b = zero if b < zero else b
            b = top if b > top else b
            view[out, x, 0] = blend[np.uint8(o), ground_truth[y, x, 0]]
            view[out, x, 1] = blend[0, ground_truth[y, x, 1]]
            view[out, x, 2] = blend[np.uint8(b), ground_truth[y, x, 2]]


# OpenCV's 8-bit RGB -> HSV (H 0..180): integer arithmetic with 12 fractional bits and
# two division tables (cvRound = round half to even, as Python's round).
HSV_SHIFT = 12
HSV_SDIV = np.array([0] + [round((255 << HSV_SHIFT) / i) for i in range(1, 256)], np.int64)
HSV_HDIV = np.array([0] + [round((180 << HSV_SHIFT) / (6.0 * i)) for i in range(1, 256)],
                    np.int64)
HSV_HUE_RANGE = 180


@compiled(inline="always")
def hue_of(r, g, b, v, diff, hdiv):
    """H (0..180) of one RGB pixel (int64 channels, their max ``v`` and max - min ``diff``)
    exactly as ``cv2.cvtColor(..., COLOR_RGB2HSV)`` gives it for uint8."""
    if v == r:
        h = g - b
    elif v == g:
        h = b - r + 2 * diff
    else:
        h = r - g + 4 * diff
    h = (h * hdiv[diff] + (1 << (HSV_SHIFT - 1))) >> HSV_SHIFT
    if h < 0:
        h += HSV_HUE_RANGE
    return h


#: A pixel whose S can reach 100 has 255 * (max - min) >= 99 * max (from the S formula:
#: S >= 100 needs diff * sdiv[V] >= 407552 with sdiv[V] <= 1044480 / V + 0.5, so
#: 255 * diff / V >= 99.47): ``segment_warped`` tests the exact HSV only for those.
ROCK_CANDIDATE_S = 99


@compiled()
def segment_warped(warped_rgba, nav_thresh, obstacle_thresh, hsv_lower, hsv_upper,
                   sdiv, hdiv, warped, nav, obstacles, rock, vision):
    """``segment()`` after the warp: two passes over the warped RGBA image.

    ``warped_rgba`` (H, W, 4) uint8, C-contiguous: the warped frame and, as alpha, the
    warp of NOT (frame > ``nav_thresh``) (0/1). Writes ``warped`` (H, W, 3) (the RGB
    part); ``nav`` = every channel > ``nav_thresh``; ``rock`` = OpenCV's 8-bit HSV
    (V = max, S = (diff * sdiv[V] + 2^11) >> 12, H likewise with ``hdiv``) within
    [``hsv_lower``, ``hsv_upper``] (inclusive, as ``cv2.inRange``); ``obstacles`` = alpha
    AND NOT (every channel > ``obstacle_thresh`` OR rock) -- all (H, W) uint8 0/1,
    C-contiguous -- and ``vision`` (H, W, 3) = 255 * (obstacles, rock, nav).

    The first pass (vectorised: no table look-ups) does everything for a pixel that is
    not rock and flags the pixels whose HSV could be in range (V >= the lower V bound,
    ``255 * diff >= ROCK_CANDIDATE_S * V``, only if the lower S bound is at least 100);
    the second computes the exact HSV of the flagged pixels (few: gold and other
    saturated colours) and fixes their rock, obstacle and vision values.
    """
    src = warped_rgba.reshape(-1)
    rgb = warped.reshape(-1)
    out_nav = nav.reshape(-1)
    out_obstacles = obstacles.reshape(-1)
    out_rock = rock.reshape(-1)
    out_vision = vision.reshape(-1)
    v_lo = hsv_lower[2]
    s_bound = ROCK_CANDIDATE_S if hsv_lower[1] >= 100 else 0
    candidates = 0
    for i in range(out_nav.size):
        r = np.int64(src[4 * i])
        g = np.int64(src[4 * i + 1])
        b = np.int64(src[4 * i + 2])
        alpha = np.int64(src[4 * i + 3])
        rgb[3 * i] = r
        rgb[3 * i + 1] = g
        rgb[3 * i + 2] = b
        lo = min(r, g, b)
        v = max(r, g, b)
        is_nav = np.int64(lo > nav_thresh)  # every channel above: the smallest is
        bright = np.int64(lo > obstacle_thresh)
        candidate = np.int64((v >= v_lo) & (255 * (v - lo) >= s_bound * v))
        candidates += candidate
        obstacle = alpha & (1 - bright)
        out_nav[i] = is_nav
        out_rock[i] = candidate
        out_obstacles[i] = obstacle
        out_vision[3 * i] = 255 * obstacle
        out_vision[3 * i + 1] = 0
        out_vision[3 * i + 2] = 255 * is_nav
    if candidates == 0:
        return
    h_lo, s_lo = hsv_lower[0], hsv_lower[1]
    h_hi, s_hi, v_hi = hsv_upper[0], hsv_upper[1], hsv_upper[2]
    half = 1 << (HSV_SHIFT - 1)
    for i in range(out_rock.size):
        if out_rock[i] == 0:
            continue
        r = np.int64(rgb[3 * i])
        g = np.int64(rgb[3 * i + 1])
        b = np.int64(rgb[3 * i + 2])
        v = max(r, g, b)
        diff = v - min(r, g, b)
        s = (diff * sdiv[v] + half) >> HSV_SHIFT
        is_rock = (v_lo <= v) & (v <= v_hi) & (s_lo <= s) & (s <= s_hi)
        if is_rock:
            h = hue_of(r, g, b, v, diff, hdiv)
            is_rock = (h_lo <= h) & (h <= h_hi)
        if is_rock:
            out_obstacles[i] = 0
            out_vision[3 * i] = 0
            out_vision[3 * i + 1] = 255
        else:
            out_rock[i] = 0


#: NumPy's pairwise summation: blocks of at most this many values are summed with 8
#: accumulators (numpy/_core/src/umath/loops_utils.h.src).
PAIRWISE_BLOCK = 128


@compiled(inline="always")
def _degrees_block(angles, lo, n):
    """NumPy's ``pairwise_sum`` of a block of n <= ``PAIRWISE_BLOCK`` values of
    ``angles[lo:] * 180 / pi``, each converted as NumPy's ``angles * 180 / np.pi``
    does: (a * 180) / pi. Fewer than 8: in order from 0.0; else 8 accumulators."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += angles[i] * 180 / np.pi
        return res
    r0 = angles[lo] * 180 / np.pi
    r1 = angles[lo + 1] * 180 / np.pi
    r2 = angles[lo + 2] * 180 / np.pi
    r3 = angles[lo + 3] * 180 / np.pi
    r4 = angles[lo + 4] * 180 / np.pi
    r5 = angles[lo + 5] * 180 / np.pi
    r6 = angles[lo + 6] * 180 / np.pi
    r7 = angles[lo + 7] * 180 / np.pi
    i = lo + 8
    end = lo + n - n % 8
    while i < end:
        r0 += angles[i] * 180 / np.pi
        r1 += angles[i + 1] * 180 / np.pi
        r2 += angles[i + 2] * 180 / np.pi
        r3 += angles[i + 3] * 180 / np.pi
        r4 += angles[i + 4] * 180 / np.pi
        r5 += angles[i + 5] * 180 / np.pi
        r6 += angles[i + 6] * 180 / np.pi
        r7 += angles[i + 7] * 180 / np.pi
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < lo + n:
        res += angles[i] * 180 / np.pi
        i += 1
    return res


@compiled()
def _pairwise_degrees(angles):
    """NumPy's pairwise sum of ``angles * 180 / pi``: a block sum for at most
    ``PAIRWISE_BLOCK`` values, else sum(first half) + sum(rest), the half rounded down to
    a multiple of 8. Evaluated with an explicit stack (numba's disk cache does not
    handle recursive functions)."""
    depth = 64  # halving 2^63 values takes fewer levels
    lo_of = np.empty(depth, np.int64)
    n_of = np.empty(depth, np.int64)
    left = np.empty(depth, np.float64)  # a pending node's first-half sum
    stage = np.empty(depth, np.int64)  # 0: first half to do, 1: second half to do
    top = 0
    lo_of[0] = 0
    n_of[0] = angles.size
    stage[0] = 0
    while True:
        lo, n = lo_of[top], n_of[top]
        if n > PAIRWISE_BLOCK:  # an inner node: descend into the half that is next
            half = n // 2
            half -= half % 8
            if stage[top] == 0:
                child_lo, child_n = lo, half
            else:
                child_lo, child_n = lo + half, n - half
            top += 1
            lo_of[top] = child_lo
            n_of[top] = child_n
            stage[top] = 0
            continue
        value = _degrees_block(angles, lo, n)  # a leaf: pass its sum up
        while True:
            if top == 0:  # the node just completed is the root
                return value
            top -= 1  # its parent
            if stage[top] == 0:  # the first half is done: keep it, do the second
                left[top] = value
                stage[top] = 1
                break
            value = left[top] + value  # both halves done: the parent's sum


@compiled()
def mean_degrees(angles):
    """``np.mean(angles * 180 / np.pi)`` of a non-empty 1-D float64 array (radians ->
    the mean in degrees), bit for bit: NumPy's add.reduce of a contiguous float64 array
    is 0.0 + the pairwise sum of all values, then the division by the count."""
    total = 0.0
    total += _pairwise_degrees(angles)
    return total / angles.size
