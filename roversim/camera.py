"""The rover's front camera: pinhole model (``CameraModel``) and a height-field ray-marching
renderer (``Renderer``) that imitates the Unity simulator's RecordCam frames.

Sources (cited as [cm] = ../shared/docs/camera-model.md, [us] = unity-simulator.md):

* Geometry ([cm] "Key numbers", [us] 5): 320x160 px, vertical FOV 70 deg -> f = 114.25 px,
  principal point at index (159.5, 79.5), camera 0.2146 m above the ground and 0.4287 m ahead
  of the logged rover position, level mount, near clip 0.1 m.
* Appearance ([cm] 3, measured on the 283 test_dataset frames): sand median RGB 238/216/202,
  brighter towards the rover and the centre columns; dark reddish-brown walls with the measured
  brightness shares; warm grey sky with a vertical gradient; gold samples ~(147, 122, 3) with a
  thin dark outline; fog ExponentialSquared density 0.005, colour (0.545, 0.489, 0.448) ([us] 5).
* Encoding: JPEG quality 75, 4:2:0 chroma subsampling ([cm] "Image pipeline").

Frames and signs:

* World: metres, 1 map px = 1 m, yaw CCW from +x in degrees (telemetry convention).
* Rover frame: x forward, y left, z up, origin at the logged rover position on the ground.
  ``CameraModel.project`` takes points in the rover's *level* (yaw-aligned) frame; body pitch and
  roll only rotate the view about the camera centre.
* Pitch > 0 = nose down, roll > 0 = right side down, as Unity reports them ([cm] conventions).
  A nose-down pitch moves image content *up*: the horizon row decreases by 1.99 px per degree
  ([cm] "Key numbers": horizon 78.75 at 0.38 deg nose down vs 79.50 level).
* Images are RGB (``render``); ``render_jpeg`` returns JPEG bytes (encoded from BGR for cv2).

Rendering design (everything pose-independent is precomputed in ``Renderer.__init__``):

1. The scene is rendered for a *level* camera on a canvas ``MARGIN`` px larger on every side.
   With a level camera every image column is a vertical plane through the camera, so one 2D ray
   per column is marched through a 0.125 m resampling of the world's height field, at optical
   depths growing geometrically by ``DEPTH_RATIO`` from the 0.1 m near clip to ``MAX_DEPTH``.
2. The running maximum of the top-elevation tangent ``(H - h_cam) / z`` along each column is
   non-decreasing, so each pixel row shows the first sample whose running top edge covers it,
   and one pass along the ray finds them all. Floor hits (height 0) are placed analytically,
   ``z = h_cam / -t``. The compiled kernel ``roversim.raymarch.render_level_canvas`` does this
   column by column, stops each march once the column's top row is covered and sphere-traces
   the open floor near the camera; ``_render_level_numpy`` is the same maths vectorised over
   all (sample, column) pairs, kept as the kernel's test reference.
3. Body pitch/roll: the level canvas is warped with the rotation homography ``K R K_canvas^-1``
   (``cv2.warpPerspective``). This is exact for a rotation about the camera centre; the true
   camera centre moves only ~7 mm per degree of pitch (0.43 m lever arm), which is ignored.
   Only the canvas pixels the warp reads are rendered (``_bounds``).
4. Textures are functions of world position only (no per-frame noise), so a static rover
   renders byte-identical frames.
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import ClassVar, Iterable, Sequence

import cv2
import numpy as np

from roversim.raymarch import draw_sample_patch, render_level_canvas, tilt_bounds
from formats.camera import (ROVER_TO_CV, STANDARD, STANDARD_ORIGIN_AHEAD_M, UNITY,  # noqa: F401 (re-exported)
                            CameraModel, rot_x, rot_y)
from roversim.world import World, edt

log = logging.getLogger(__name__)

__all__ = ["CameraModel", "Renderer", "UNITY", "STANDARD", "STANDARD_ORIGIN_AHEAD_M", "encode_jpeg"]

def encode_jpeg(rgb: np.ndarray, quality: int = 75) -> bytes:
    """JPEG bytes of an RGB image, quality 75 and 4:2:0 chroma subsampling like Unity's
    ``EncodeToJPG`` ([cm] "Image pipeline"). 4:2:0 is also libjpeg's default where
    ``IMWRITE_JPEG_SAMPLING_FACTOR`` does not exist (OpenCV < 4.5.5)."""
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    if hasattr(cv2, "IMWRITE_JPEG_SAMPLING_FACTOR"):
        params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:  # pragma: no cover
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def _periodic_noise(rng: np.random.Generator, n: int, sigma_u: float, sigma_v: float | None = None) -> np.ndarray:
    """Seamlessly tiling (n, n) Gaussian-filtered white noise, zero mean, unit std (float32).
    ``sigma_u``/``sigma_v`` are the filter widths (px) along columns/rows."""
    sigma_v = sigma_u if sigma_v is None else sigma_v
    w = rng.standard_normal((n, n))
    fu = np.fft.rfftfreq(n)[None, :]
    fv = np.fft.fftfreq(n)[:, None]
    g = np.exp(-2 * np.pi ** 2 * ((fu * sigma_u) ** 2 + (fv * sigma_v) ** 2))
    out = np.fft.irfft2(np.fft.rfft2(w) * g, s=(n, n))
    out -= out.mean()
    return (out / out.std()).astype(np.float32)


def _lut(points: Sequence[tuple[float, tuple[float, float, float]]]) -> np.ndarray:
    """(256, 3) float32 colour table interpolated through ``(intensity, rgb)`` knots."""
    xs = np.array([p[0] for p in points], float)
    rgb = np.array([p[1] for p in points], float)
    i = np.arange(256, dtype=float)
    return np.stack([np.interp(i, xs, rgb[:, k]) for k in range(3)], -1).astype(np.float32)


class Renderer:
    """Headless RecordCam: renders 160x320 RGB frames of a ``World`` from a rover pose.

    Args:
        world: the world to render.
        camera: camera preset (``UNITY`` or ``STANDARD``); its body pitch/roll are ignored
            (pass them to ``render``).
        style: ``'test_dataset'`` (the look of the test run, default) or ``'calibration'``
            (greyer walls and brighter ground, like the calibration images, [cm] 3).
        seed: seed of the textures (deterministic).
        grid: draw the simulator's 1 m floor grid (``Grid_v2``: dark 1 cm lines at
            x, y = 0.5 + k metres, [us] 6) on the floor.

    ``render`` only reads the renderer's tables and the compiled kernel releases the GIL, so
    threads may share a Renderer; ``_render_level_numpy`` (the test reference) reuses a scratch
    buffer and is not thread-safe. Set-up takes ~0.6-1 s (fields at 0.125 m over the whole
    world, textures, loading the cached kernel); the first Renderer on a machine also compiles
    the kernel once (~10 s, then cached in ``roversim/__pycache__``).
    """

    FINE: ClassVar[int] = 8  # height-field resampling (cells per metre)
    OUTLINE_SMOOTH: ClassVar[float] = 0.4  # m, blur of the floor outline (rounds the 1 m staircase)
    MARGIN: ClassVar[int] = 12  # px of extra level canvas on every side (covers |roll| <~ 4 deg)
    CLEAR_MARGIN: ClassVar[float] = 0.01  # m kept from walls when sphere-tracing the floor
    WARP_PAD: ClassVar[int] = 1  # px rendered beyond the canvas area a tilted frame maps to (bilinear taps)
    DEPTH_RATIO: ClassVar[float] = 1.02  # geometric step of the march depths (2 %)
    MAX_DEPTH: ClassVar[float] = 160.0  # m, optical depth of the last march sample
    FLOOR_GROW: ClassVar[float] = 0.7  # m, the visible floor reaches this far past the nav edge
    SPAWN_CLEAR: ClassVar[float] = 0.6  # m, floor radius kept around every spawn point
    # m: a spawn point deeper in black cells than the grown floor reaches is joined to the floor
    # by a channel of this half-width, with a disc of this radius at its end: the rover's
    # turning disc (RoverDynamics footprint reach 0.72 m) plus a margin
    SPAWN_TURN_ROOM: ClassVar[float] = 0.9
    # m: the floor grows into black cells by FLOOR_GROW but leaves every black region a core
    # this thick (a wall between two canyons, the pinch between two staircase blocks)
    WALL_CORE: ClassVar[float] = 0.8
    FOOT_RAMP: ClassVar[float] = 1.0  # m over which wall heights fade in beyond the floor edge
    # fog ([us] 5): ExponentialSquared, density 0.005, colour (0.545, 0.489, 0.448)
    FOG_DENSITY: ClassVar[float] = 0.005
    FOG_RGB: ClassVar[tuple[float, float, float]] = (0.545 * 255, 0.489 * 255, 0.448 * 255)
    FOG_LEVELS: ClassVar[int] = 48  # fog factor quantisation in the colour table
    FOG_MAX: ClassVar[float] = 0.5  # largest fog factor in the table (0.47 at MAX_DEPTH)
    # sky ([cm] 3): median 121/112/107 at rows 0-9 rising to 155/146/139 at rows 50-59
    SKY_TOP: ClassVar[tuple[float, float, float]] = (121.0, 112.0, 107.0)
    SKY_LOW: ClassVar[tuple[float, float, float]] = (155.0, 146.0, 139.0)
    # sand ([cm] 3): median RGB 238/216/202; mean grey per 8-row band from row 80 and per
    # 32-px column band (rows >= 120)
    SAND_RGB: ClassVar[tuple[float, float, float]] = (238.0, 216.0, 202.0)
    SAND_ROW_GREY: ClassVar[tuple[float, ...]] = (201, 208, 212, 215, 218, 221, 225, 227, 229, 230)
    SAND_COL_GREY: ClassVar[tuple[float, ...]] = (225, 227, 230, 232, 233, 230, 227, 223, 219, 217)
    SAND_GAIN: ClassVar[dict] = {"test_dataset": 1.015, "calibration": 1.08}  # calibration: 249/229/214
    FRINGE_DEPTH: ClassVar[float] = 0.85  # darkening of sand right at a wall foot (fraction)
    FRINGE_WIDTH: ClassVar[float] = 0.5  # m, e-folding width of that darkening ([cm] 3, frame 240)
    # walls ([cm] 3): median RGB per brightness class (intensity ~ luma)
    ROCK_KNOTS: ClassVar[dict] = {
        "test_dataset": ((0, (2, 1, 1)), (8, (12, 7, 5)), (23, (32, 21, 17)), (38, (49, 35, 30)),
                         (56, (70, 51, 44)), (98, (113, 94, 85)), (255, (255, 235, 225))),
        "calibration": ((0, (2, 2, 2)), (29, (33, 29, 26)), (100, (105, 96, 90)), (255, (255, 245, 235))),
    }
    ROCK_GAIN: ClassVar[float] = 50.0  # wall intensity of a fully sunlit face with mean texture
    ROCK_TEXTURE: ClassVar[tuple[float, float, float]] = (0.15, 0.12, 0.20)  # log-contrast per octave
    ROCK_ALBEDO: ClassVar[float] = 0.2  # log-contrast of metre-scale albedo blotches
    ROCK_AMBIENT: ClassVar[float] = 0.04  # share of ROCK_GAIN on faces turned away from the sun
    ROCK_LAMBERT_EXP: ClassVar[float] = 0.8  # < 1 brightens oblique faces
    SUN_DIR: ClassVar[tuple[float, float, float]] = (-0.65, -0.55, 0.30)  # towards the sun (world)
    # gold samples ([cm] 3): hue 46-52 deg, S ~250, V 135-180, median RGB (147, 122, 3)
    GOLD_RGB: ClassVar[tuple[float, float, float]] = (147.0, 122.0, 3.0)
    SAMPLE_HEIGHT_RATIO: ClassVar[float] = 0.9  # height / width (example_rock1: 18 x 17 px)
    OUTLINE_RGB: ClassVar[tuple[float, float, float]] = (20.0, 20.0, 30.0)
    GRID_LINE_WIDTH: ClassVar[float] = 0.01  # m ([cm] 4: 1 cm lines reproduce example_grid1)
    GRID_LINE_INTENSITY: ClassVar[float] = 38.0  # sand-table intensity of a line (RGB ~41/37/35)
    _TEX_ONE: ClassVar[float] = 64.0  # uint8 textures store value * 64

    def __init__(self, world: World, camera: CameraModel = UNITY, style: str = "test_dataset",
                 seed: int = 0, grid: bool = False) -> None:
        if style not in ("test_dataset", "calibration"):
            raise ValueError(f"unknown style {style!r}")
        self.world = world
        self.camera = replace(camera, body_pitch_deg=0.0, body_roll_deg=0.0)
        self.style = style
        self.grid = grid
        rng = np.random.default_rng(seed)
        cam = self.camera
        m = self.MARGIN
        f = cam.focal_px
        self._cw, self._ch = cam.width + 2 * m, cam.height + 2 * m  # level canvas size
        self._ccx, self._ccy = cam.cx + m, cam.cy + m
        self._K_canvas = np.array([[f, 0, self._ccx], [0, f, self._ccy], [0, 0, 1.0]])
        self._K_canvas_inv = np.linalg.inv(self._K_canvas)
        self._K = cam.K
        self._mount = rot_y(cam.mount_pitch_deg)
        self._hc = np.float32(cam.cam_height_m)
        self._col = np.arange(self._cw, dtype=np.int32)
        # per canvas column: lateral slope (left / forward) of the column's vertical plane
        self._k = ((self._ccx - np.arange(self._cw)) / f).astype(np.float32)
        # march depths along the optical axis, from the near clip
        n = int(math.ceil(math.log(self.MAX_DEPTH / cam.near_m) / math.log(self.DEPTH_RATIO))) + 1
        self._n = n
        self._z = (cam.near_m * self.DEPTH_RATIO ** np.arange(n)).astype(np.float32)
        self._zF = (self._z * self.FINE).astype(np.float32)
        self._invz_f = (f / self._z).astype(np.float32)[:, None]  # focal / depth
        # pixels are processed as [j, column] with j = bottom-up canvas row: tangent ascending
        canvas_row = self._ch - 1 - np.arange(self._ch)
        self._t = ((self._ccy - canvas_row) / f).astype(np.float32)
        self._jh = int((self._t < 0).sum())  # rows j < jh look below the horizon
        self._zg = (cam.cam_height_m / -self._t[:self._jh]).astype(np.float32)  # floor depth per row
        self._build_fields(rng)
        self._build_tables(rng)
        self._gold_rgb = np.array(self.GOLD_RGB, np.float64)  # for raymarch.draw_sample_patch
        self._outline_rgb = np.array(self.OUTLINE_RGB, np.float64)
        self._build_kernel_args()

    # ------------------------------------------------------------ precompute
    @classmethod
    def floor(cls, world: World) -> tuple[np.ndarray, np.ndarray]:
        """The terrain at FINE cells per metre: (floor mask, heights in m before crags).

        The floor is ``world.fine_floor`` with this renderer's constants; wall heights are the
        world's, bilinear, faded in (smoothstep) over FOOT_RAMP beyond the floor edge so the
        wall rises from the floor instead of starting with a step ([cm] 3, frame 240); boulders
        keep their height. The dynamics collide with the same terrain (``RoverSim``).
        """
        F = cls.FINE
        s = world.SIZE * F
        nav, d_floor = world.fine_floor(F, cls.OUTLINE_SMOOTH, cls.FLOOR_GROW, cls.SPAWN_CLEAR,
                                        cls.SPAWN_TURN_ROOM, cls.WALL_CORE)
        h = cv2.resize(world.height, (s, s), interpolation=cv2.INTER_LINEAR)
        rocks = world.fine_boulders(F)
        ramp = np.clip((d_floor - cls.FLOOR_GROW) / cls.FOOT_RAMP, 0.0, 1.0)
        # The core the growth left in a thin wall (World.fine_floor's wall_core) lies within
        # FLOOR_GROW of the old floor: it rises from the new floor edge instead, to full height at
        # its middle (WALL_CORE / 2 in), so that it stands
        # (the camera sees a wall there, and the rover cannot climb it) rather than lying flat.
        core = ~nav & ~rocks & (d_floor <= cls.FLOOR_GROW)
        if core.any():
            d_edge = edt(~nav) / F
            ramp = np.where(core, np.clip(d_edge / (cls.WALL_CORE / 2), 0.0, 1.0), ramp)  # steep
        ramp = np.where(rocks, 1.0, ramp * ramp * (3.0 - 2.0 * ramp))
        return nav, np.where(nav, 0.0, h * ramp).astype(np.float32)

    def _build_fields(self, rng: np.random.Generator) -> None:
        """Resample the world's 1 m height field at FINE cells per metre (``floor``: rounded
        floor outlines grown by FLOOR_GROW -- the real floor reaches up to 0.8 m into black map
        cells: 13 % of the logged test_dataset poses are there -- and around the spawn points,
        bilinear heights faded in over FOOT_RAMP), slight crags; wall shading (Lambert, fixed
        sun) and the sand fringe at wall feet (not around boulders)."""
        F = self.FINE
        s = self.world.SIZE * F
        self._fw = s
        nav, h = self.floor(self.world)  # the terrain the dynamics collide with
        crag = cv2.GaussianBlur(rng.standard_normal((s, s)).astype(np.float32), (0, 0), 0.75 * F)
        crag /= crag.std()
        h = h * (1.0 + 0.03 * crag)
        h = np.where(nav, 0.0, np.maximum(h, 0.02)).astype(np.float32)
        self._fine_h = np.ascontiguousarray(h).ravel()
        # floor clearance (m): every point closer than this to a cell's centre area is floor
        # (distance to the nearest non-floor cell centre, less a cell diagonal and CLEAR_MARGIN)
        dist = edt(h == 0) / F
        self._clear = (dist - (math.sqrt(2.0) / F + self.CLEAR_MARGIN)).astype(np.float32).ravel()
        # wall shading: Lambert on the smoothed height field, times soft albedo blotches
        hs = cv2.GaussianBlur(h, (0, 0), 1.0 * F)  # 1 m: hides the facets of the bilinear 1 m field
        gx = cv2.Sobel(hs, cv2.CV_32F, 1, 0, ksize=3) * (F / 8.0)
        gy = cv2.Sobel(hs, cv2.CV_32F, 0, 1, ksize=3) * (F / 8.0)
        sun = np.array(self.SUN_DIR, np.float32)
        sun /= np.linalg.norm(sun)
        lam = np.clip((-gx * sun[0] - gy * sun[1] + sun[2]) / np.sqrt(gx * gx + gy * gy + 1.0), 0.0, 1.0)
        albedo = cv2.GaussianBlur(rng.standard_normal((s, s)).astype(np.float32), (0, 0), 2.0 * F)
        albedo = np.exp(self.ROCK_ALBEDO * albedo / albedo.std())
        shade = albedo * (self.ROCK_AMBIENT + (1 - self.ROCK_AMBIENT) * lam ** self.ROCK_LAMBERT_EXP) * (self.ROCK_GAIN / self._TEX_ONE)
        self._shade = np.where(nav, -1.0, shade).astype(np.float32).ravel()  # < 0 marks the floor
        # sand fringe next to walls, not boulders (sampled bilinearly: smooth near the rover).
        # It is the shade of Unity's wall feet, terrain sloping up; its obstacle rocks stand on
        # flat sand. Real recordings passing Udacity's boulders from within 4 m (fluke777,
        # AaronWzh, tzyhpcom: 39 cells beside one) show that sand as sand (median share of
        # navigable votes per cell 0.75-0.94); with the fringe around boulders too, the frames
        # rendered at their poses gave 0.44-0.50 (README, "The renderer's fidelity").
        d_wall = edt(nav | self.world.fine_boulders(F)) / F
        fringe = 1.0 - self.FRINGE_DEPTH * np.exp(-np.maximum(d_wall - 0.5 / F, 0.0) / self.FRINGE_WIDTH)
        # stored at 0.25 m (bilinear keeps it smooth; 1/4 of the memory of the fine grid)
        self._fringe_scale = 4
        fringe = cv2.resize(fringe.astype(np.float32), (self.world.SIZE * 4,) * 2, interpolation=cv2.INTER_AREA)
        self._fringe = _pack_quads(fringe)
        self._fringe_w = fringe.shape[1]
        self._scratch = np.empty((self._n, self._cw), np.float32)

    def _build_tables(self, rng: np.random.Generator) -> None:
        """Colour table, per-row / per-sample table offsets, screen-space sand brightness and
        the periodic world-space textures (with blurred 'mip' levels against aliasing)."""
        cam = self.camera
        m, f = self.MARGIN, cam.focal_px
        nf = self.FOG_LEVELS
        # colour table: [material (sand, rock)][fog level][intensity 0..255] + sky rows
        sand_luma = 0.299 * self.SAND_RGB[0] + 0.587 * self.SAND_RGB[1] + 0.114 * self.SAND_RGB[2]
        sand = np.clip(np.arange(256)[:, None] * (np.array(self.SAND_RGB) / sand_luma), 0, 255)
        rock = _lut(self.ROCK_KNOTS[self.style])
        fog = (np.arange(nf) * (self.FOG_MAX / (nf - 1)))[:, None, None]
        base = np.stack([sand, rock])[:, None]  # (2, 1, 256, 3)
        lut = base + fog[None] * (np.array(self.FOG_RGB) - base)  # (2, nf, 256, 3)
        t_top, t_low = (cam.cy - 4.5) / f, (cam.cy - 54.5) / f
        a = np.clip((self._t - t_low) / (t_top - t_low), 0.0, 1.25)[:, None]
        sky = (1 - a) * np.array(self.SKY_LOW) + a * np.array(self.SKY_TOP)  # per row j
        self._lut = np.clip(np.concatenate([lut.reshape(-1, 3), sky]) + 0.5, 0, 255).astype(np.uint8)
        self._sky_idx = (2 * nf * 256 + np.arange(self._ch)).astype(np.int32)

        def fog_level(z: np.ndarray) -> np.ndarray:
            fz = 1.0 - np.exp(-(self.FOG_DENSITY * z) ** 2)
            return np.round(np.clip(fz, 0, self.FOG_MAX) / self.FOG_MAX * (nf - 1)).astype(np.int32)

        # periodic textures, uint8 = value * _TEX_ONE, stacked blurred levels
        self._tn, self._ts = 512, np.float32(25.0)  # sand: 4 cm texels, 20.48 m period
        blot = _periodic_noise(rng, self._tn, 20.0)  # ~0.8 m soft blotches
        streak = _periodic_noise(rng, self._tn, 3.0, 1.0)
        bright = np.maximum(_periodic_noise(rng, self._tn, 30.0) - 0.9, 0.0)
        sand_tex = 1.0 + 0.03 * blot + 0.015 * streak + 0.10 * bright
        sand_sig = (0.0, 1.5, 4.0, 10.0)
        self._sand_tex = _mip_stack(sand_tex, sand_sig, self._TEX_ONE)
        self._rn, self._rs = 512, np.float32(20.0)  # rock: 5 cm texels, 25.6 m period
        r1 = _periodic_noise(rng, self._rn, 1.2, 4.0)  # vertical-ish striations
        r2 = _periodic_noise(rng, self._rn, 6.0)
        r3 = _periodic_noise(rng, self._rn, 24.0, 16.0)
        a1, a2, a3 = self.ROCK_TEXTURE
        rock_tex = np.exp(a1 * r1 + a2 * r2 + a3 * r3)
        rock_tex /= rock_tex.mean()
        rock_sig = (0.0, 1.0, 3.0, 8.0)
        self._rock_tex = _mip_stack(rock_tex, rock_sig, self._TEX_ONE)
        # per-row tables for the floor slab (rows j < jh)
        zg = self._zg.astype(float)
        foot = np.maximum(zg * zg / (f * cam.cam_height_m), zg / f)  # m per px
        lvl = np.searchsorted(np.array(sand_sig[1:]) * 0.04 * 2, foot)
        lvl = np.maximum(lvl, np.where(zg < 0.8, 1, 0))  # magnified: blur instead of blocky texels
        self._sand_lvl = (lvl * self._tn * self._tn).astype(np.int32)[:, None]
        self._sand_off = (fog_level(zg) * 256).astype(np.int32)[:, None]
        rows = self._ch - 1 - np.arange(self._jh) - m  # output-image row of j
        cols = np.arange(self._cw) - m
        g_row = np.interp(rows, 80 + 8 * np.arange(10) + 3.5, self.SAND_ROW_GREY)
        g_col = np.interp(cols, 32 * np.arange(10) + 15.5, self.SAND_COL_GREY) / np.mean(self.SAND_COL_GREY)
        gain = self.SAND_GAIN[self.style] / self._TEX_ONE
        self._sand_base = (gain * g_row[:, None] * g_col[None, :]).astype(np.float32)
        # per-sample tables for walls
        zs = self._z.astype(float)
        lvl = np.searchsorted(np.array(rock_sig[1:]) * 0.05 * 2, zs / f)
        lvl = np.maximum(lvl, np.select([zs < 1.0, zs < 2.5], [2, 1], 0))  # magnified: blur
        self._rock_lvl = (lvl * self._rn * self._rn).astype(np.int32)
        self._rock_off = ((nf + fog_level(zs)) * 256).astype(np.int32)

    def _build_kernel_args(self) -> None:
        """Pack the tables for ``roversim.raymarch.render_level_canvas`` (documented there) and
        run it (and ``tilt_bounds``) once, so that compiling (first use on a machine) or loading
        the cached machine code happens here, not in the first frame."""
        cw, ch, m = self._cw, self._ch, self.MARGIN
        if len(self._lut) > np.iinfo(np.int16).max + 1:  # the kernel keeps colour indices as int16
            raise ValueError(f"colour table too large for the kernel: {len(self._lut)} rows (FOG_LEVELS?)")
        lut = self._lut.astype(np.uint32)
        self._lut32 = lut[:, 0] | (lut[:, 1] << 8) | (lut[:, 2] << 16)  # one load per pixel
        self._full_bounds = (0, cw, np.zeros(cw, np.int64), np.full(cw, ch, np.int64))
        self._crop_lo = np.full(cw, m, np.int64)  # the level frame: canvas rows m .. m + height - 1
        self._crop_hi = np.full(cw, ch - m, np.int64)
        f_over_z = np.ascontiguousarray(self._invz_f.ravel())
        key_offset = np.float32(ch - self._ccy)

        def key(top: np.ndarray) -> np.ndarray:  # rows covered by a top edge (px), as the kernel
            return np.clip(top + key_offset, 0, ch).astype(np.int32)

        floor_top = (np.float32(0.0) - self._hc) * f_over_z  # top edge of floor samples (px)
        floor_key = key(floor_top)
        floor_last = np.full(ch + 1, -1, np.int32)
        np.maximum.at(floor_last, floor_key, np.arange(self._n, dtype=np.int32))
        peak_key = key((self._fine_h.max() - self._hc) * f_over_z)
        ray_len = np.sqrt(1.0 + self._k.astype(float) ** 2).astype(np.float32)
        self._march = (self._z, self._zF, f_over_z, key_offset, peak_key, floor_top, floor_key, floor_last,
                       ray_len, np.float32(1.0 / math.log(self.DEPTH_RATIO)))
        self._rows = (self._t, self._jh, self._zg)
        self._terrain = (self._fine_h, self._shade, self._clear, self._fw, np.float32(self.FINE), self._hc)
        self._rock = (self._rock_tex, self._rn, self._rs, self._rock_lvl, self._rock_off)
        self._sand = (self._sand_tex, self._tn, self._ts, np.ascontiguousarray(self._sand_lvl.ravel()),
                      np.ascontiguousarray(self._sand_off.ravel()), np.ascontiguousarray(self._sand_base),
                      self._fringe.view(np.float32).reshape(-1, 4), self._fringe_w, np.float32(self._fringe_scale))
        self._grid_static = (bool(self.grid), np.float32(self.GRID_LINE_INTENSITY),
                             np.float32(self.GRID_LINE_WIDTH / 2))
        x, y = self.world.start_pos
        self._render_level(x, y, 0.0, need_depth=True, bounds=self._bounds(self._homography(0.5, 0.5)))

    # ---------------------------------------------------------------- render
    def render(self, x: float, y: float, yaw_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0,
               samples: Iterable[tuple[float, float, float]] = ()) -> np.ndarray:
        """Render the camera frame at rover pose ``(x, y)`` (m, the logged rover position),
        ``yaw_deg`` (CCW from +x), body ``pitch_deg`` (nose down > 0) and ``roll_deg`` (right
        side down > 0). ``samples`` are gold rock samples ``(x, y, diameter_m)`` standing on the
        ground. Returns a (160, 320, 3) uint8 RGB image.
        """
        samples = list(samples)
        cam, m = self.camera, self.MARGIN
        pitch = cam.mount_pitch_deg + pitch_deg
        level = abs(pitch) < 1e-6 and abs(roll_deg) < 1e-6
        hom = None if level else self._homography(pitch_deg, roll_deg)
        canvas, zbuf = self._render_level(x, y, yaw_deg, need_depth=bool(samples), bounds=self._bounds(hom))
        if samples:
            cam_xy = self._camera_xy(x, y, yaw_deg)
            for sx, sy, diam in samples:
                self._draw_sample(canvas, zbuf, cam_xy, yaw_deg, float(sx), float(sy), float(diam))
        if hom is None:
            return np.ascontiguousarray(canvas[m:m + cam.height, m:m + cam.width])
        return cv2.warpPerspective(canvas, hom, (cam.width, cam.height), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_REPLICATE)

    def _homography(self, pitch_deg: float, roll_deg: float) -> np.ndarray:
        """3x3 map from level-canvas pixels to output pixels of the camera tilted by body
        ``pitch_deg`` / ``roll_deg``: ``K R K_canvas^-1`` (a rotation about the camera centre)."""
        return self._K @ self._level_to_tilted(pitch_deg, roll_deg) @ self._K_canvas_inv

    def _level_to_tilted(self, pitch_deg: float, roll_deg: float) -> np.ndarray:
        """R: level-camera frame -> tilted-camera frame (both OpenCV axes), as
        ``CameraModel.with_pose(pitch_deg, roll_deg).rotation() @ ROVER_TO_CV.T`` without the copies."""
        r_body = rot_y(pitch_deg) @ rot_x(roll_deg) @ self._mount
        return ROVER_TO_CV @ r_body.T @ ROVER_TO_CV.T

    def _bounds(self, hom: np.ndarray | None) -> tuple[int, int, np.ndarray, np.ndarray]:
        """The canvas pixels the output reads, as kernel bounds ``(col_lo, col_hi, row_lo,
        row_hi)`` (columns, then bottom-up rows per column, half-open).

        Level camera (``hom`` None): the centre crop. Tilted: the output rectangle mapped into
        the canvas by ``hom^-1`` is a convex quadrilateral; per column, the rows between the
        images of the output's top and bottom edges (straight lines, as a homography keeps
        lines), widened by WARP_PAD px for the bilinear taps.
        """
        cam, m, ch, cw = self.camera, self.MARGIN, self._ch, self._cw
        if hom is None:
            return m, m + cam.width, self._crop_lo, self._crop_hi
        inv = np.linalg.inv(hom)  # (a rotation's inverse would do, but this stays exact for any hom)
        return tilt_bounds(inv, cam.width, cam.height, cw, ch, self.WARP_PAD)

    def render_jpeg(self, x: float, y: float, yaw_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0,
                    samples: Iterable[tuple[float, float, float]] = ()) -> bytes:
        """``render`` encoded as JPEG (quality 75, 4:2:0), like the simulator's telemetry image."""
        return encode_jpeg(self.render(x, y, yaw_deg, pitch_deg, roll_deg, samples))

    def _camera_xy(self, x: float, y: float, yaw_deg: float) -> tuple[float, float]:
        """World (x, y) of the camera centre for a rover at (x, y, yaw)."""
        a = math.radians(yaw_deg)
        c, s = math.cos(a), math.sin(a)
        fw, rt = self.camera.cam_forward_m, self.camera.cam_right_m
        return x + c * fw + s * rt, y + s * fw - c * rt

    def _render_level(self, x: float, y: float, yaw_deg: float, need_depth: bool = False,
                      bounds: tuple[int, int, np.ndarray, np.ndarray] | None = None,
                      ) -> tuple[np.ndarray, np.ndarray | None]:
        """Level-camera canvas (ch, cw, 3) uint8 RGB and (if asked) its depth buffer (m, inf =
        sky), rendered by the compiled per-column kernel (``roversim.raymarch``). ``bounds``
        (see ``_bounds``) restricts the pixels rendered, the others are undefined; default: all."""
        F = self.FINE
        cx, cy = self._camera_xy(x, y, yaw_deg)
        a = math.radians(yaw_deg)
        c, s = np.float32(math.cos(a)), np.float32(math.sin(a))
        A = c - s * self._k  # world dx per metre of optical depth, per column
        B = s + c * self._k  # world dy per metre of optical depth, per column
        pose = (np.float32(cx), np.float32(cy), np.float32(cx * F), np.float32(cy * F), A, B)
        f = self.camera.focal_px
        grid = self._grid_static + (np.float32(abs(s) / f), np.float32(abs(c) / f),
                                    np.float32(f * self.camera.cam_height_m))
        canvas = np.empty((self._ch, self._cw, 3), np.uint8)
        # pixels outside ``bounds`` are not rendered: depth 0 there, so that no sample is drawn on them
        zbuf = np.zeros((self._ch, self._cw) if need_depth else (1, 1), np.float32)
        render_level_canvas(canvas, zbuf, need_depth, pose, self._full_bounds if bounds is None else bounds,
                            self._march, self._rows, self._terrain, self._rock, self._sand, grid, self._sky_idx,
                            self._lut32)
        return canvas, (zbuf if need_depth else None)

    def _render_level_numpy(self, x: float, y: float, yaw_deg: float,
                            need_depth: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """``_render_level`` in vectorised NumPy over (sample, column) and pixels: the reference
        the compiled kernel is tested against (same float32 operations, ~3x slower)."""
        F, W, n, cw, ch, jh = self.FINE, self._fw, self._n, self._cw, self._ch, self._jh
        cx, cy = self._camera_xy(x, y, yaw_deg)
        a = math.radians(yaw_deg)
        c, s = np.float32(math.cos(a)), np.float32(math.sin(a))
        A = c - s * self._k  # world dx per metre of optical depth, per column
        B = s + c * self._k  # world dy per metre of optical depth, per column
        # 1. march [sample i, column]: fine-grid cell, top-elevation tangent, running maximum
        fx = np.multiply.outer(self._zF, A)
        fx += np.float32(cx * F)
        np.clip(fx, 0, W - 1, out=fx)
        fy = np.multiply.outer(self._zF, B)
        fy += np.float32(cy * F)
        np.clip(fy, 0, W - 1, out=fy)
        cell = fy.astype(np.int32)
        cell *= W
        cell += fx.astype(np.int32)
        tan = np.take(self._fine_h, cell, mode="clip")
        tan -= self._hc
        tan *= self._invz_f  # = focal * tangent: image rows above the principal row
        tan = _running_max(tan, self._scratch)
        # 2. number of pixel rows (bottom-up) each sample covers -> first sample of each pixel
        tan += np.float32(ch - self._ccy)
        np.clip(tan, 0, ch, out=tan)
        key = tan.astype(np.int32)
        key *= cw
        key += self._col
        hist = np.bincount(key.ravel(), minlength=(ch + 1) * cw).reshape(ch + 1, cw)
        hit = np.cumsum(hist[:ch], axis=0)  # [j, col]: index of the first sample with row > j
        sky = hit >= n
        hl = np.minimum(hit, n - 1)
        # 3. walls: shade of the hit cell, texture in (along-wall, elevation) coordinates
        zw = np.take(self._z, hl, mode="clip")
        wx = zw * A + np.float32(cx)
        wy = zw * B + np.float32(cy)
        cell_hit = np.clip(wy * np.float32(F), 0, W - 1).astype(np.int32)
        cell_hit *= W
        cell_hit += np.clip(wx * np.float32(F), 0, W - 1).astype(np.int32)
        shade = np.take(self._shade, cell_hit, mode="clip")  # < 0: floor
        elev = zw * self._t[:, None] + self._hc
        along = wx * np.float32(0.8) + wy * np.float32(0.6)
        rm = self._rn - 1
        ri = (elev * self._rs).astype(np.int32) & rm
        ri *= self._rn
        ri += (along * self._rs).astype(np.int32) & rm
        ri += np.take(self._rock_lvl, hl, mode="clip")
        rock = np.take(self._rock_tex, ri, mode="clip") * shade
        np.clip(rock, 0, 255, out=rock)
        idx = rock.astype(np.int32)
        idx += np.take(self._rock_off, hl, mode="clip")
        # 4. floor slab (rows below the horizon): analytic floor points
        ground = (shade[:jh] < 0) | sky[:jh]
        zg = self._zg[:, None]
        gx = zg * A + np.float32(cx)
        gy = zg * B + np.float32(cy)
        tm = self._tn - 1
        ti = (gy * self._ts).astype(np.int32) & tm
        ti *= self._tn
        ti += (gx * self._ts).astype(np.int32) & tm
        ti += self._sand_lvl
        sand = np.take(self._sand_tex, ti, mode="clip") * self._sand_base
        sand *= self._bilinear(self._fringe, gx, gy)
        if self.grid:
            cover = self._grid_cover(gx, gy, A, B, c, s)
            sand += cover * (np.float32(self.GRID_LINE_INTENSITY) - sand)
        np.clip(sand, 0, 255, out=sand)
        sand_idx = sand.astype(np.int32)
        sand_idx += self._sand_off
        idx[:jh] = np.where(ground, sand_idx, idx[:jh])
        idx[jh:] = np.where(sky[jh:], self._sky_idx[jh:, None], idx[jh:])
        canvas = np.take(self._lut, idx[::-1], axis=0)  # top-down rows
        if not need_depth:
            return canvas, None
        z = np.where(sky, np.float32(np.inf), zw)
        z[:jh] = np.where(ground, zg, z[:jh])
        return canvas, np.ascontiguousarray(z[::-1])

    def _bilinear(self, field: np.ndarray, wx: np.ndarray, wy: np.ndarray) -> np.ndarray:
        """Bilinear lookup at world points (m) of a fine-grid field packed by ``_pack_quads``."""
        F, W = self._fringe_scale, self._fringe_w
        fx = wx * np.float32(F) - np.float32(0.5)
        np.clip(fx, 0, W - 1.001, out=fx)
        fy = wy * np.float32(F) - np.float32(0.5)
        np.clip(fy, 0, W - 1.001, out=fy)
        ix = fx.astype(np.int32)
        iy = fy.astype(np.int32)
        fx -= ix
        fy -= iy
        iy *= W
        iy += ix
        q = np.take(field, iy, mode="clip").view(np.float32).reshape(*iy.shape, 4)  # f00 f01 f10 f11
        f00, f01, f10, f11 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        top = f00 + fx * (f01 - f00)
        bot = f10 + fx * (f11 - f10)
        return top + fy * (bot - top)

    def _grid_cover(self, gx: np.ndarray, gy: np.ndarray, A: np.ndarray, B: np.ndarray,
                    c: float, s: float) -> np.ndarray:
        """Anti-aliased coverage (0..1) of the floor grid lines at x, y = 0.5 + k (m).

        The pixel footprint of a world coordinate is |d/du| + |d/dv| of the analytic floor
        mapping, e.g. for x: z |sin yaw| / f across columns and |A| z^2 / (f h) across rows.
        """
        f, h = self.camera.focal_px, self.camera.cam_height_m
        z = self._zg[:, None]
        zz = z * z / np.float32(f * h)
        fpx = z * np.float32(abs(s) / f) + np.abs(A) * zz + np.float32(1e-4)
        fpy = z * np.float32(abs(c) / f) + np.abs(B) * zz + np.float32(1e-4)
        half = np.float32(self.GRID_LINE_WIDTH / 2)
        dx = np.abs(gx - np.float32(0.5) - np.round(gx - np.float32(0.5)))
        dy = np.abs(gy - np.float32(0.5) - np.round(gy - np.float32(0.5)))
        # box-filter coverage: overlap of the pixel footprint [d -+ fp/2] with the line [-+ half]
        fpx *= np.float32(0.5)
        fpy *= np.float32(0.5)
        cov_x = np.maximum(np.minimum(dx + fpx, half) - np.maximum(dx - fpx, -half), 0) / (2 * fpx)
        cov_y = np.maximum(np.minimum(dy + fpy, half) - np.maximum(dy - fpy, -half), 0) / (2 * fpy)
        return np.maximum(cov_x, cov_y)

    def _draw_sample(self, canvas: np.ndarray, zbuf: np.ndarray, cam_xy: tuple[float, float], yaw_deg: float,
                     sx: float, sy: float, diam: float) -> None:
        """Draw a gold rock (a lumpy ellipsoid ``diam`` wide and SAMPLE_HEIGHT_RATIO ``diam`` tall resting on
        the floor, lit from above) with a thin dark outline into the level canvas, depth-tested
        against ``zbuf`` (optical depth of the rock centre): projected by ``_sample_patch``,
        drawn by the compiled ``raymarch.draw_sample_patch``."""
        patch = self._sample_patch(cam_xy, yaw_deg, sx, sy, diam)
        if patch is not None:
            draw_sample_patch(canvas, zbuf, *patch, self._gold_rgb, self._outline_rgb)

    def _sample_patch(self, cam_xy: tuple[float, float], yaw_deg: float, sx: float, sy: float,
                      diam: float) -> tuple | None:
        """Where the sample at world (sx, sy) (m), ``diam`` wide, lies in the level canvas seen from
        the camera at ``cam_xy`` with ``yaw_deg``: ``(u_lo, u_hi, v_lo, v_hi, u0, v0, ru, rv, depth,
        phase)`` (the canvas pixels to test, inclusive; the image centre and radii, px; its optical
        depth, m, float32; the phase of its lumps, rad), or None behind the camera or off the canvas."""
        a = math.radians(yaw_deg)
        dx, dy = sx - cam_xy[0], sy - cam_xy[1]
        fwd = math.cos(a) * dx + math.sin(a) * dy
        left = -math.sin(a) * dx + math.cos(a) * dy
        if fwd < self.camera.near_m + diam / 2:
            return None
        f = self.camera.focal_px
        rx, rz = diam / 2, self.SAMPLE_HEIGHT_RATIO * diam / 2
        u0 = self._ccx - f * left / fwd
        v0 = self._ccy + f * (self.camera.cam_height_m - rz) / fwd
        ru, rv = f * rx / fwd, f * rz / fwd
        u_lo, u_hi = int(math.floor(u0 - 1.3 * ru)) - 2, int(math.ceil(u0 + 1.3 * ru)) + 2
        v_lo, v_hi = int(math.floor(v0 - 1.3 * rv)) - 2, int(math.ceil(v0 + 1.3 * rv)) + 2
        u_lo, v_lo = max(u_lo, 0), max(v_lo, 0)
        u_hi, v_hi = min(u_hi, self._cw - 1), min(v_hi, self._ch - 1)
        if u_lo > u_hi or v_lo > v_hi:
            return None
        phase = (sx * 12.9898 + sy * 78.233) % (2 * math.pi)  # lumps: a function of the position
        return u_lo, u_hi, v_lo, v_hi, u0, v0, ru, rv, np.float32(fwd), phase


def _running_max(a: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """Running maximum along axis 0 by a doubling (Hillis-Steele) scan: log2(n) vectorised
    ``np.maximum`` calls, ~3x faster than ``np.maximum.accumulate(axis=0)`` here. Uses and may
    return ``scratch`` (same shape) instead of ``a``."""
    x, y = a, scratch
    k, n = 1, a.shape[0]
    while k < n:
        y[:k] = x[:k]
        np.maximum(x[k:], x[:-k], out=y[k:])
        x, y = y, x
        k *= 2
    return x


def _pack_quads(field: np.ndarray) -> np.ndarray:
    """Flattened (h*w,) complex128 view holding (f[r,c], f[r,c+1], f[r+1,c], f[r+1,c+1]) per
    cell, so a bilinear lookup needs one gather."""
    right = np.concatenate([field[:, 1:], field[:, -1:]], axis=1)
    down = np.concatenate([field[1:], field[-1:]], axis=0)
    diag = np.concatenate([right[1:], right[-1:]], axis=0)
    quad = np.stack([field, right, down, diag], axis=-1).astype(np.float32)
    return np.ascontiguousarray(quad).reshape(-1).view(np.complex128)


def _mip_stack(tex: np.ndarray, sigmas: Sequence[float], one: float) -> np.ndarray:
    """Flattened stack of periodic Gaussian blurs of ``tex`` (uint8, value * ``one``)."""
    n = tex.shape[0]
    spec = np.fft.rfft2(tex)
    fu = np.fft.rfftfreq(n)[None, :]
    fv = np.fft.fftfreq(n)[:, None]
    levels = []
    for sg in sigmas:
        g = np.exp(-2 * np.pi ** 2 * (fu ** 2 + fv ** 2) * sg ** 2)
        levels.append(np.fft.irfft2(spec * g, s=(n, n)))
    return np.clip(np.round(np.stack(levels) * one), 0, 255).astype(np.uint8).ravel()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Render one camera frame of a rover world and time the renderer.")
    parser.add_argument("--map", type=Path, default=None,
                        help="Udacity-format map_bw.png to render (default: the project's default world)")
    parser.add_argument("--pose", type=float, nargs=3, metavar=("X", "Y", "YAW"), default=None,
                        help="rover pose in metres / degrees CCW from +x (default: the world's start, yaw 0)")
    parser.add_argument("--pitch", type=float, default=0.0, help="body pitch in degrees, nose down > 0")
    parser.add_argument("--roll", type=float, default=0.0, help="body roll in degrees, right side down > 0")
    parser.add_argument("--camera", choices=("unity", "standard"), default="unity", help="camera preset")
    parser.add_argument("--style", choices=("test_dataset", "calibration"), default="test_dataset",
                        help="appearance preset")
    parser.add_argument("--grid", action="store_true", help="draw the 1 m floor grid")
    parser.add_argument("--sample", type=float, nargs=3, action="append", default=[],
                        metavar=("X", "Y", "DIAM"), help="add a gold sample (repeatable)")
    parser.add_argument("--out", type=Path, default=Path("frame.jpg"), help="output image (.jpg or .png)")
    parser.add_argument("--repeat", type=int, default=50, help="renders to time")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    world = World.from_map_bw(args.map) if args.map else World.default()
    t0 = time.perf_counter()
    r = Renderer(world, UNITY if args.camera == "unity" else STANDARD, style=args.style, grid=args.grid)
    log.info("renderer set up in %.0f ms", 1e3 * (time.perf_counter() - t0))
    x, y, yaw = args.pose if args.pose else (*world.start_pos, world.start_yaw or 0.0)
    times = []
    for _ in range(max(args.repeat, 1)):
        t0 = time.perf_counter()
        img = r.render(x, y, yaw, args.pitch, args.roll, args.sample)
        times.append(time.perf_counter() - t0)
    log.info("render(): median %.2f ms over %d frames", 1e3 * float(np.median(times)), len(times))
    if args.out.suffix.lower() == ".jpg":
        args.out.write_bytes(encode_jpeg(img))
    else:
        cv2.imwrite(str(args.out), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    log.info("wrote %s", args.out)


if __name__ == "__main__":
    main()
