"""The renderer's inner loop, compiled with Numba: one height-field ray march per canvas column.

``Renderer`` (``roversim.camera``) precomputes every pose-independent table and calls
:func:`render_level_canvas` once per frame. The kernel computes what the vectorised NumPy
reference ``Renderer._render_level_numpy`` computes, with the same float32 operations in the
same order, but column by column and only as far as each column needs:

* With a level camera every canvas column is a vertical plane through the camera holding one
  2D ray. Along it the optical depth grows geometrically, ``z_i = near * DEPTH_RATIO ** i`` (m).
* Sample ``i`` lies in the fine height-field cell under ``(cam_x + z_i A, cam_y + z_i B)``
  (world m; ``A``, ``B`` = world dx, dy per metre of optical depth in that column). Its top
  edge is ``f (H_i - h_cam) / z_i`` px above the principal row; the running maximum ``M_i`` of
  that along the ray occludes everything behind it.
* Bottom-up canvas row ``j`` shows the first sample whose running top edge covers it: with
  ``key_i = floor(M_i + ch - ccy)`` (clipped to 0..ch) rows ``j < key_i`` are covered. Keys
  never decrease, so the first sample of row ``j`` is one after the last sample with
  ``key <= j``: the march records ``last[key_i] = i`` (no branch per pixel) and a running
  maximum over ``last`` gives every row's sample.
* The march of a column stops as soon as its highest wanted row is covered, or when not even
  the highest terrain point could cover more rows further out (``peak_key``).
* Near the camera the ray usually crosses open floor, where 2 % depth steps are dense
  (half of all samples lie within 2 m). There it is *sphere-traced*: the clearance field says
  how far around a cell everything is floor, so whole runs of samples are known to be floor
  (height 0) without reading them; their keys are tabulated (``floor_key``, ``floor_last``).
* Rows below the horizon whose first sample is floor (or sky) show the floor, placed
  analytically at depth ``h_cam / -t_j``; rows whose first sample is a wall cell get the
  wall's shade and texture there; rows above every sample are sky. "Floor" is the march's own
  test of the sample's cell; the NumPy reference looks the cell up again from the depth in
  metres, which can only differ for a point within float32 rounding of a cell edge.

Wall and sky pixels are shaded column by column into colour-table indices (int16); floor
pixels are shaded afterwards row by row (a row of floor has one depth: a loop without branches
over contiguous rows, ~16 % faster than shading them in the column walk), as the colours are
written into the canvas. LLVM vectorises that loop only where it emits gathers for every texel
lookup; for rocketlake it emits none (gathers are tuned off there), so it runs scalar. Canvas frame: the level camera's image ``MARGIN`` px larger
on every side, row 0 at the top; world metres, 1 map px = 1 m. ``cache=True``: compiled once per machine into ``__pycache__`` beside this file
(or ``NUMBA_CACHE_DIR``); later imports load the machine code. ``error_model="numpy"``: no
division here can be by zero (every divisor is a positive length or depth), so the checks that
would raise ZeroDivisionError are left out (~8 % faster); see ``_FAST`` for the fast-math
flags (~6 %).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["render_level_canvas", "tilt_bounds", "MIN_SKIP"]

#: the wall texture's along-wall axis: world direction (0.8, 0.6)
ALONG_X = np.float32(0.8)
ALONG_Y = np.float32(0.6)
#: the grid lines lie at x, y = GRID_PHASE + k (m)
GRID_PHASE = np.float32(0.5)
#: largest colour-table intensity
MAX_INTENSITY = np.float32(255.0)
#: sphere-trace the floor only while a step skips at least this many samples (a step costs a log)
MIN_SKIP = 8
#: LLVM fast-math flags that cannot change a result here: no value is ever NaN ("nnan") and
#: the sign of a zero never matters ("nsz": it is only clamped, truncated or multiplied). No
#: contraction into FMAs and no reassociation, which would change float32 roundings.
_FAST = {"nnan", "nsz"}
_F0 = np.float32(0.0)
_F2 = np.float32(2.0)
#: colour index of a floor pixel before step 3 shades it (colour-table rows are >= 0)
FLOOR = -1


@njit(cache=True, nogil=True, error_model="numpy")
def tilt_bounds(inv: np.ndarray, width: int, height: int, cw: int, ch: int, pad: int) -> tuple:
    """The canvas pixels a tilted frame reads, as ``render_level_canvas`` bounds.

    ``inv`` (3x3) maps output pixels (width x height) to level-canvas pixels (cw x ch). The
    output rectangle maps to a convex quadrilateral; per canvas column the rows between the
    images of the output's top and bottom edges (straight lines: a homography keeps lines),
    widened by ``pad`` px for the bilinear taps, clipped to the canvas. Returns ``(col_lo,
    col_hi, row_lo, row_hi)``: columns, then bottom-up rows per column, half-open.
    """
    w1, h1 = float(width - 1), float(height - 1)
    xs = np.empty(4)
    ys = np.empty(4)
    for k, (u, v) in enumerate(((0.0, 0.0), (w1, 0.0), (0.0, h1), (w1, h1))):  # tl, tr, bl, br
        d = inv[2, 0] * u + inv[2, 1] * v + inv[2, 2]
        xs[k] = (inv[0, 0] * u + inv[0, 1] * v + inv[0, 2]) / d
        ys[k] = (inv[1, 0] * u + inv[1, 1] * v + inv[1, 2]) / d
    col_lo = max(int(np.floor(min(xs[0], xs[2]))) - pad, 0)
    col_hi = min(int(np.ceil(max(xs[1], xs[3]))) + pad + 1, cw)
    slope_top = (ys[1] - ys[0]) / (xs[1] - xs[0])
    slope_bot = (ys[3] - ys[2]) / (xs[3] - xs[2])
    row_lo = np.empty(cw, np.int64)
    row_hi = np.empty(cw, np.int64)
    for c in range(cw):
        y_top = ys[0] + (c - xs[0]) * slope_top  # top-down canvas rows
        y_bot = ys[2] + (c - xs[2]) * slope_bot
        y0 = min(max(int(np.floor(y_top)) - pad, 0), ch - 1)
        y1 = min(max(int(np.ceil(y_bot)) + pad, 0), ch - 1)
        row_lo[c] = ch - 1 - y1
        row_hi[c] = ch - y0
    return col_lo, col_hi, row_lo, row_hi


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _bilinear(quads: np.ndarray, width: int, scale: np.float32, wx: np.float32, wy: np.float32) -> np.float32:
    """Bilinear lookup of a square field ``width`` cells wide, ``scale`` cells per metre, at the
    world point (wx, wy) (m); cell centres at (k + 0.5) / scale, clamped to the field. ``quads``
    (width^2, 4) holds each cell's (f[r, c], f[r, c+1], f[r+1, c], f[r+1, c+1]): one load."""
    hi = np.float32(width - 1.001)
    fx = min(max(wx * scale - np.float32(0.5), _F0), hi)
    fy = min(max(wy * scale - np.float32(0.5), _F0), hi)
    ix = np.int32(fx)
    iy = np.int32(fy)
    fx = fx - np.float32(ix)
    fy = fy - np.float32(iy)
    q = iy * width + ix
    f00, f01, f10, f11 = quads[q, 0], quads[q, 1], quads[q, 2], quads[q, 3]
    top = f00 + fx * (f01 - f00)
    bot = f10 + fx * (f11 - f10)
    return top + fy * (bot - top)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _line_cover(w: np.float32, half_footprint: np.float32, half_width: np.float32) -> np.float32:
    """Box-filter coverage (0..1) of the grid line nearest to world coordinate ``w`` (m): the
    overlap of the pixel footprint ``w -+ half_footprint`` with the line ``-+ half_width``."""
    d = abs(w - GRID_PHASE - np.rint(w - GRID_PHASE))
    overlap = min(d + half_footprint, half_width) - max(d - half_footprint, -half_width)
    return max(overlap, _F0) / (_F2 * half_footprint)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def render_level_canvas(canvas: np.ndarray, zbuf: np.ndarray, need_depth: bool, pose: tuple,
                        bounds: tuple, march: tuple, rows: tuple, terrain: tuple, rock: tuple,
                        sand: tuple, grid: tuple, sky_idx: np.ndarray, lut: np.ndarray) -> None:
    """Render (part of) the level camera's canvas in place.

    Args:
        canvas: (ch, cw, 3) uint8 RGB output, row 0 at the top.
        zbuf: (ch, cw) float32 optical depth (m; inf = sky), written only if ``need_depth``.
        pose: ``(cam_x, cam_y, cam_xF, cam_yF, A, B)``: camera centre (world m, and in fine
            cells) and, per canvas column (cw,), the world dx, dy per metre of optical depth.
        bounds: ``(col_lo, col_hi, row_lo, row_hi)``: render columns ``col_lo <= c < col_hi``
            and in each the bottom-up rows ``row_lo[c] <= j < row_hi[c]``; other pixels are
            left untouched.
        march: ``(z, zF, f_over_z, key_offset, peak_key, floor_top, floor_key, floor_last,
            ray_len, inv_log_ratio)``: sample depths (n,) in m and in fine cells, focal / depth
            (px/m), ``ch - ccy`` (px), per sample the highest key any terrain could give, the
            top edge (px) and key of floor, per key the last floor sample with it (ch + 1,),
            per column the world distance per metre of depth ``sqrt(1 + k^2)`` (cw,),
            ``1 / ln(DEPTH_RATIO)``.
        rows: ``(t, jh, zg)``: elevation tangent of every bottom-up row (ch,), the number of
            rows below the horizon and their floor depths (jh,) (m).
        terrain: ``(fine_h, shade, clear, fine_w, fine, h_cam)``: flattened (fine_w, fine_w)
            heights (m), wall shade (< 0 = floor) and floor clearance (m: every point closer
            than this to the cell is floor; <= 0 elsewhere) at ``fine`` cells per metre; the
            camera height (m).
        rock: ``(tex, n, scale, lvl, off)``: wall texture levels (flattened uint8, n x n
            texels each, ``scale`` texels per metre), per-sample level and colour-table offsets.
        sand: ``(tex, n, scale, lvl, off, base, fringe, fringe_w, fringe_scale)``: floor
            texture levels, per-row level and colour-table offsets, screen-space brightness
            (jh, cw) (row-major, as step 3 walks), and the darkening next to walls
            (``_bilinear`` quads, fringe_w cells wide, fringe_scale cells per metre).
        grid: ``(on, intensity, half_width, sx, cy, fh)``: draw the 1 m floor grid, the lines'
            sand intensity and half width (m), and for the pixel footprints ``|sin yaw| / f``,
            ``|cos yaw| / f`` (1/px) and ``f h_cam`` (px m).
        sky_idx: (ch,) colour-table row of the sky per bottom-up row; lut: (N,) uint32 colour
            table, RGB packed as ``R | G << 8 | B << 16``, N <= 2^15 (indices are kept as int16).
    """
    cam_x, cam_y, cam_xF, cam_yF, A, B = pose
    col_lo, col_hi, row_lo, row_hi = bounds
    z, zF, f_over_z, key_offset, peak_key, floor_top, floor_key, floor_last, ray_len, inv_log_ratio = march
    t, jh, zg = rows
    fine_h, shade, clear, fine_w, fine, h_cam = terrain
    rock_tex, rock_n, rock_scale, rock_lvl, rock_off = rock
    sand_tex, sand_n, sand_scale, sand_lvl, sand_off, sand_base, fringe, fringe_w, fringe_scale = sand
    grid_on, grid_intensity, grid_half, grid_sx, grid_cy, grid_fh = grid
    ch = canvas.shape[0]
    n = z.shape[0]
    ch_f = np.float32(ch)
    last_cell = np.float32(fine_w - 1)
    rock_mask, sand_mask = rock_n - 1, sand_n - 1
    last = np.empty(ch + 1, np.int32)  # per key: the last sample with that key (-1: none)
    hits = np.empty(ch, np.int32)  # per bottom-up row: its first sample (n = none: sky)
    floor = np.zeros(n + 1, np.bool_)  # per sample marched in this column: its cell is floor
    colour = np.empty((ch, canvas.shape[1]), np.int16)  # [row, column]: colour-table row (< 2^15)
    floor_lo = np.full(jh, canvas.shape[1], np.int64)  # per bottom-up floor row: its floor columns
    floor_hi = np.zeros(jh, np.int64)  # ... floor_lo <= col < floor_hi (a superset)
    for col in range(col_lo, col_hi):
        a, b = A[col], B[col]
        j_lo, j_hi = row_lo[col], row_hi[col]
        # 1a. the open floor around the camera: sphere-trace the clearance field
        i = 0
        while i < n:
            fx = min(max(zF[i] * a + cam_xF, _F0), last_cell)
            fy = min(max(zF[i] * b + cam_yF, _F0), last_cell)
            free = clear[np.int32(fy) * fine_w + np.int32(fx)]  # m of floor all around
            if free <= _F0:
                break
            z_far = z[i] + free / ray_len[col]  # samples up to this depth are floor
            i_far = min(np.int32(np.log(z_far / z[0]) * inv_log_ratio), n - 1)
            while i_far > i and z[i_far] > z_far:
                i_far -= 1
            if i_far - i < MIN_SKIP:
                break
            i = i_far + 1
        last[:] = -1
        run_max = np.float32(-np.inf)
        key = 0
        if i > 0:  # samples 0 .. i-1 are floor: their running top edge and keys are tabulated
            key = floor_key[i - 1]
            last[:key] = floor_last[:key]
            last[key] = i - 1
            floor[:i] = True
            run_max = floor_top[i - 1]
        # 1b. march on until the highest wanted row is covered
        while i < n:
            fx = min(max(zF[i] * a + cam_xF, _F0), last_cell)
            fy = min(max(zF[i] * b + cam_yF, _F0), last_cell)
            height = fine_h[np.int32(fy) * fine_w + np.int32(fx)]
            floor[i] = height == _F0
            top = (height - h_cam) * f_over_z[i]
            run_max = max(run_max, top)  # px above the principal row, occluding all behind
            key = np.int32(min(max(run_max + key_offset, _F0), ch_f))
            last[key] = i
            i += 1
            if key >= j_hi or key >= peak_key[i - 1]:
                break  # all wanted rows covered, or no later sample can cover more
        last[key] = n - 1  # the samples not marched cover no more rows than the last one
        latest = -1
        for j in range(j_hi):
            latest = max(latest, last[j])
            hits[j] = latest + 1  # one after the last sample that does not cover row j
        # 2. shade the rows: floor, wall or sky
        hl_cached = -1
        for j in range(j_lo, j_hi):
            i = hits[j]
            sky = i >= n
            hl = min(i, n - 1)
            on_floor = j < jh and (sky or floor[i])
            if not on_floor and hl != hl_cached:  # a new wall sample: its world point and shade
                hl_cached = hl
                zw = z[hl]
                wx = zw * a + cam_x
                wy = zw * b + cam_y
                cell = (np.int32(min(max(wy * fine, _F0), last_cell)) * fine_w
                        + np.int32(min(max(wx * fine, _F0), last_cell)))
                s_hit = shade[cell]
                along = np.int32((wx * ALONG_X + wy * ALONG_Y) * rock_scale) & rock_mask
            if on_floor:  # shaded row by row in step 3, at its analytic depth
                depth = zg[j]
                idx = FLOOR
                floor_lo[j] = min(floor_lo[j], col)
                floor_hi[j] = max(floor_hi[j], col + 1)
            elif sky:
                depth = np.float32(np.inf)
                idx = sky_idx[j]
            else:  # wall: texture in (along-wall, elevation) coordinates
                depth = zw
                elev = zw * t[j] + h_cam
                ri = (np.int32(elev * rock_scale) & rock_mask) * rock_n + along + rock_lvl[hl]
                val = np.float32(rock_tex[ri]) * s_hit
                idx = np.int32(min(max(val, _F0), MAX_INTENSITY)) + rock_off[hl]
            colour[ch - 1 - j, col] = idx
            if need_depth:
                zbuf[ch - 1 - j, col] = depth
    # 3. the floor, row by row: one analytic depth per row, a loop over its columns without
    # branches (see the module docstring); then the colours from the table, row by row
    shade_row = np.empty(canvas.shape[1], np.int16)
    for row in range(ch):
        j = ch - 1 - row
        if j < jh and floor_lo[j] < floor_hi[j]:
            depth = zg[j]
            lvl_j, off_j = sand_lvl[j], sand_off[j]
            zz = depth * depth / grid_fh  # m per px across rows, over |A| or |B|
            hx0 = depth * grid_sx
            hy0 = depth * grid_cy
            for col in range(floor_lo[j], floor_hi[j]):
                a, b = A[col], B[col]
                gx = depth * a + cam_x
                gy = depth * b + cam_y
                ti = ((np.int32(gy * sand_scale) & sand_mask) * sand_n
                      + (np.int32(gx * sand_scale) & sand_mask) + lvl_j)
                val = np.float32(sand_tex[ti]) * sand_base[j, col]
                val *= _bilinear(fringe, fringe_w, fringe_scale, gx, gy)
                if grid_on:
                    half_x = (hx0 + abs(a) * zz + np.float32(1e-4)) * np.float32(0.5)
                    half_y = (hy0 + abs(b) * zz + np.float32(1e-4)) * np.float32(0.5)
                    cover = max(_line_cover(gx, half_x, grid_half), _line_cover(gy, half_y, grid_half))
                    val += cover * (grid_intensity - val)
                shade_row[col] = np.int16(np.int32(min(max(val, _F0), MAX_INTENSITY)) + off_j)
        for col in range(col_lo, col_hi):
            if row_lo[col] <= j < row_hi[col]:
                idx = colour[row, col]
                if idx == FLOOR:
                    idx = shade_row[col]
                rgb = lut[idx]  # one load: 0x00BBGGRR
                canvas[row, col, 0] = rgb & 0xFF
                canvas[row, col, 1] = (rgb >> 8) & 0xFF
                canvas[row, col, 2] = rgb >> 16


@njit(cache=True, nogil=True, error_model="numpy")
def draw_sample_patch(canvas: np.ndarray, zbuf: np.ndarray, u_lo: int, u_hi: int, v_lo: int, v_hi: int,
                      u0: float, v0: float, ru: float, rv: float, depth: np.float32, phase: float,
                      gold: np.ndarray, outline: np.ndarray) -> None:
    """Draw one gold sample into the canvas pixels ``u_lo..u_hi`` x ``v_lo..v_hi`` (inclusive,
    inside the canvas), depth-tested against ``zbuf`` (m; the sample is at optical ``depth``).

    The sample's image is an ellipse centred at (u0, v0) (px) with radii (ru, rv) (px), its
    outline lumpy (``phase``: 3- and 5-lobed ripples, rad), lit from above; a dark ring one
    pixel wide (``outline``, blended 60 %) when both radii are >= 2 px; a sample smaller than a
    pixel paints the pixel holding its centre. ``gold``, ``outline``: RGB (float64). The pixels
    drawn take ``depth``. Float64 maths, as the NumPy version this replaced (``Renderer._draw_sample``
    before issue #17: it made a dozen temporary arrays per sample).
    """
    su, sv = max(ru, 0.5), max(rv, 0.5)
    rmin = min(ru, rv)
    ring_out = 1.0 + 1.0 / max(rmin, 0.5)
    with_ring = rmin >= 2.0
    nv, nu = v_hi - v_lo + 1, u_hi - u_lo + 1
    kind = np.zeros((nv, nu), np.uint8)  # 1: body, 2: ring
    any_body = False
    for r in range(nv):
        dv = (v_lo + r - v0) / sv
        for c in range(nu):
            if not zbuf[v_lo + r, u_lo + c] > depth:
                continue
            du = (u_lo + c - u0) / su
            th = np.arctan2(dv, du)
            rn = np.hypot(du, dv) / (1.0 + 0.10 * np.sin(3 * th + phase) + 0.06 * np.sin(5 * th + 2 * phase))
            if rn <= 1.0:
                kind[r, c] = 1
                any_body = True
            elif with_ring and rn <= ring_out:
                kind[r, c] = 2
    if not any_body:  # smaller than a pixel: paint the pixel containing the centre
        iu, iv = np.int64(np.round(u0)), np.int64(np.round(v0))
        if 0 <= iv < canvas.shape[0] and 0 <= iu < canvas.shape[1] and zbuf[iv, iu] > depth:
            for k in range(3):
                canvas[iv, iu, k] = np.uint8(gold[k])
        return
    for r in range(nv):
        dv = (v_lo + r - v0) / sv
        for c in range(nu):
            if kind[r, c] == 2:
                for k in range(3):
                    canvas[v_lo + r, u_lo + c, k] = np.uint8(0.4 * canvas[v_lo + r, u_lo + c, k] + 0.6 * outline[k])
            elif kind[r, c] == 1:
                du = (u_lo + c - u0) / su
                light = min(max(1.05 - 0.25 * dv - 0.08 * du, 0.8), 1.25)
                for k in range(3):
                    canvas[v_lo + r, u_lo + c, k] = np.uint8(min(max(gold[k] * light, 0.0), 255.0))
                zbuf[v_lo + r, u_lo + c] = depth
