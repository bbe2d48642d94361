"""Tests of roversim.camera: the pinhole model and the ray-marching renderer."""

from __future__ import annotations

import csv
import importlib.util
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from roversim.camera import STANDARD, UNITY, CameraModel, Renderer, encode_jpeg
from roversim.world import World

REPO = Path(__file__).resolve().parents[1]
UDACITY = Path(__file__).resolve().parents[2] / "shared" / "udacity"
STANDARD_SRC = np.array([[14, 140], [301, 140], [200, 96], [118, 96]], float)


class GeometryRenderer(Renderer):
    """No sand fringe: geometry tests look at the bare wall foot."""

    FRINGE_DEPTH = 0.0


def needs_real_data() -> None:
    if not (UDACITY / "test_dataset" / "robot_log.csv").exists():
        pytest.skip(f"real Udacity data not available at {UDACITY}")


def is_ground(rgb: np.ndarray) -> np.ndarray:
    return (rgb > 160).all(axis=-1)  # the autopilot's navigable threshold


def gold_mask(rgb: np.ndarray) -> np.ndarray:
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    return cv2.inRange(hsv, (0, 100, 110), (70, 255, 255)) > 0  # the autopilot's rock threshold


@pytest.fixture(scope="module")
def flat() -> World:
    return World.flat()


@pytest.fixture(scope="module")
def flat_renderer(flat: World) -> Renderer:
    return GeometryRenderer(flat)


def wall_world(x_wall: int) -> World:
    """Open floor with a straight 20 m wall filling every cell with col >= x_wall."""
    nav = np.zeros((200, 200), bool)
    nav[5:195, 5:x_wall] = True
    height = np.where(nav, 0.0, 20.0).astype(np.float32)
    return World(nav, height, np.array([[50.0, 100.0]]), (50.0, 100.0), 0.0)


# ------------------------------------------------------------------ CameraModel
def test_presets() -> None:
    assert UNITY.focal_px == pytest.approx(114.25) and (UNITY.cx, UNITY.cy) == (159.5, 79.5)
    assert (UNITY.width, UNITY.height) == (320, 160)
    assert UNITY.cam_height_m == pytest.approx(0.2146) and UNITY.cam_forward_m == pytest.approx(0.4287)
    assert CameraModel.UNITY is UNITY and CameraModel.STANDARD is STANDARD
    assert STANDARD.focal_px == pytest.approx(114.79) and STANDARD.mount_pitch_deg == pytest.approx(0.55)


def test_project_ground_point_and_rays() -> None:
    x = UNITY.cam_forward_m + 1.0
    u, v = UNITY.project(np.array([[x, 0.0, 0.0], [x, 0.5, 0.0]]))
    assert u[0] == pytest.approx(159.5) and v[0] == pytest.approx(79.5 + 114.25 * 0.2146)
    assert u[1] == pytest.approx(159.5 - 114.25 * 0.5)  # left of the axis = smaller column
    rays = UNITY.pixel_rays()
    assert rays.shape == (160, 320, 3)
    lut = UNITY.ground_lut()
    assert np.all(np.isnan(lut[:80, :, 0])) and not np.any(np.isnan(lut[80:, :, 0]))
    # ground_lut and project are inverse to each other
    for r, c in ((100, 30), (150, 300), (85, 160)):
        gx, gy = lut[r, c]
        pu, pv = UNITY.project(np.array([[gx, gy, 0.0]]))
        assert (pu[0], pv[0]) == pytest.approx((c, r), abs=1e-6)


def test_standard_preset_reprojects_the_standard_src_points() -> None:
    # the standard warp maps src to a 1 m square from x = 0.6 to 1.6 m, y = +-0.5 m
    square = np.array([[0.6, 0.5, 0], [0.6, -0.5, 0], [1.6, -0.5, 0], [1.6, 0.5, 0]])
    u, v = STANDARD.project(square)
    # <= 0.054 px with the fitted 0.02 deg yaw ([cm] 2b); the preset has no yaw: ~0.1 px
    assert np.abs(np.stack([u, v], 1) - STANDARD_SRC).max() < 0.15


def test_horizon_moves_1_99_px_per_degree() -> None:
    assert UNITY.horizon_row() == pytest.approx(79.5)
    # nose down (pitch > 0) moves the image content, and the horizon, up (camera-model.md:
    # horizon row 78.75 at 0.38 deg nose down)
    assert UNITY.with_pose(pitch_deg=1.0).horizon_row() == pytest.approx(79.5 - 1.994, abs=0.01)
    assert UNITY.with_pose(pitch_deg=-1.0).horizon_row() == pytest.approx(79.5 + 1.994, abs=0.01)


# --------------------------------------------------------------------- Renderer
@pytest.mark.parametrize("distance", [1.5, 3.0, 6.0])
def test_wall_foot_row_matches_pinhole(distance: float) -> None:
    world = wall_world(120)
    r = GeometryRenderer(world)
    foot_x = 120 + Renderer.FLOOR_GROW  # visible foot of the wall
    rover_x = foot_x - distance - UNITY.cam_forward_m
    img = r.render(rover_x, 100.0, 0.0)
    v_foot = UNITY.cy + UNITY.focal_px * UNITY.cam_height_m / distance
    for col in (100, 160, 220):
        ground = is_ground(img[:, col])
        lowest_wall = int(np.nonzero(~ground)[0].max())
        assert abs((lowest_wall + 0.5) - v_foot) <= 1.0, (col, lowest_wall, v_foot)
        assert ground[lowest_wall + 1:].all()
    # the top of the 20 m wall: far above the top image row at this range
    assert not is_ground(img[:10]).any()


def test_sand_is_darkened_at_a_wall_foot_not_beside_a_boulder() -> None:
    """The fringe is the shade of Unity's wall feet; its obstacle rocks stand on plain sand
    (real recordings that pass Udacity's boulders show the sand beside them as sand)."""
    wall = wall_world(120)
    nav = wall.nav.copy()
    boulders = np.zeros_like(nav)
    boulders[98:103, 100:102] = True  # a 2 m x 5 m rock, its face at x = 100, 1.5 m high
    nav &= ~boulders
    height = np.where(boulders, 1.5, wall.height).astype(np.float32)
    rock_world = World(nav, height, wall.spawn_points, wall.start_pos, 0.0, boulders)
    col = 160  # straight ahead
    for world, foot_x, darkened in ((wall, 120 + Renderer.FLOOR_GROW, True),
                                    (rock_world, 100.0, False)):
        img = Renderer(world).render(foot_x - 2.0 - UNITY.cam_forward_m, 100.5, 0.0)
        # the rows of the sand 0.1-0.3 m in front of the foot (2 m from the camera)
        rows = [int(UNITY.cy + UNITY.focal_px * UNITY.cam_height_m / d) for d in (1.72, 1.8, 1.88)]
        ground = is_ground(img[rows, col])
        assert (not ground.any()) if darkened else ground.all(), (world.name, rows, img[rows, col])


def test_nothing_above_the_horizon_is_ground(flat_renderer: Renderer) -> None:
    for yaw in (0.0, 77.0, 200.0):
        img = flat_renderer.render(100.0, 100.0, yaw)
        rows = np.nonzero(is_ground(img).any(axis=1))[0]
        assert rows.min() >= 80  # horizon at row 79.5
        assert is_ground(img[82:]).all()  # and the open floor below it is all navigable
    img = flat_renderer.render(100.0, 100.0, 0.0, pitch_deg=1.0)
    assert np.nonzero(is_ground(img).any(axis=1))[0].min() >= 77


def test_pitch_moves_the_horizon_about_2_px(flat_renderer: Renderer) -> None:
    def first_ground_row(pitch: float) -> float:
        img = flat_renderer.render(100.0, 100.0, 0.0, pitch_deg=pitch)
        grey = img[:, 100:220].mean(axis=(1, 2))
        return float(np.argmax(grey > 170))

    r0, r_down, r_up = first_ground_row(0.0), first_ground_row(1.0), first_ground_row(-1.0)
    assert r_down - r0 == pytest.approx(-2.0, abs=0.75)  # nose down: horizon moves up
    assert r_up - r0 == pytest.approx(2.0, abs=0.75)


def test_roll_tilts_the_horizon(flat_renderer: Renderer) -> None:
    img = flat_renderer.render(100.0, 100.0, 0.0, roll_deg=2.0)
    left = np.argmax(is_ground(img[:, 20]))
    right = np.argmax(is_ground(img[:, 300]))
    # right side down: the horizon drops on the left and rises on the right of the image
    expected = 280 * math.tan(math.radians(2.0))
    assert (left - right) == pytest.approx(expected, abs=1.5)


def test_sample_rendered_where_projected(flat: World, flat_renderer: Renderer) -> None:
    x, y, yaw = 100.0, 100.0, 30.0
    a = math.radians(yaw)
    fwd, left, diam = UNITY.cam_forward_m + 2.0, 0.3, 0.15
    sx = x + fwd * math.cos(a) - left * math.sin(a)
    sy = y + fwd * math.sin(a) + left * math.cos(a)
    img = flat_renderer.render(x, y, yaw, samples=[(sx, sy, diam)])
    mask = gold_mask(img)
    assert 15 <= mask.sum() <= 200
    vs, us = np.nonzero(mask)
    u, v = UNITY.project(np.array([[fwd, left, Renderer.SAMPLE_HEIGHT_RATIO * diam / 2]]))
    assert us.mean() == pytest.approx(u[0], abs=1.5) and vs.mean() == pytest.approx(v[0], abs=1.5)
    # gold like the real samples: median RGB ~ (147, 122, 3)
    med = np.median(img[mask], axis=0)
    assert abs(med[0] - 147) < 30 and abs(med[1] - 122) < 30 and med[2] < 40
    # hidden behind a wall: not drawn
    world = wall_world(110)
    hidden = GeometryRenderer(world).render(100.0, 100.0, 0.0, samples=[(112.0, 100.0, 0.15)])
    assert gold_mask(hidden).sum() == 0
    # nothing gold without samples
    assert gold_mask(flat_renderer.render(x, y, yaw)).sum() == 0


def _line_min(profile: np.ndarray) -> float:
    i = int(np.argmin(profile))
    if 0 < i < len(profile) - 1:
        a, b, c = profile[i - 1], profile[i], profile[i + 1]
        den = a - 2 * b + c
        return i + (0.5 * (a - c) / den if den > 0 else 0.0)
    return float(i)


def test_grid_corners_on_the_standard_src_points(flat: World) -> None:
    spec = importlib.util.spec_from_file_location("mci", REPO / "tools" / "make_calibration_images.py")
    mci = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mci)  # type: ignore[union-attr]
    gx, gy, gyaw, gpitch = mci.solve_grid_pose((100, 100), 0.0)
    assert 0.3 <= gpitch <= 0.7  # like the real calibration frames (0.4-0.55 deg nose down)
    img = Renderer(flat, UNITY, style="calibration", grid=True).render(gx, gy, gyaw, gpitch)
    bare = Renderer(flat, UNITY, style="calibration", grid=False).render(gx, gy, gyaw, gpitch)
    # line darkness against the same frame without the grid (removes the sand texture)
    grey = 255.0 - (bare.astype(float) - img.astype(float)).mean(axis=2)

    def transverse(cols: range, r0: int, r1: int) -> np.ndarray:
        # column-band averaged profiles (3 px bands): the far line is faint
        pts = [(c, r0 + _line_min(grey[r0:r1, c - 1:c + 2].mean(axis=1))) for c in cols]
        return np.polyfit(*np.array(pts).T, 1)  # row = a * col + b

    def longitudinal(rows: range, p_near: np.ndarray, p_far: np.ndarray) -> np.ndarray:
        pts = []
        for r in rows:
            c_exp = p_near[0] + (p_far[0] - p_near[0]) * (r - p_near[1]) / (p_far[1] - p_near[1])
            c0 = int(round(c_exp)) - 6
            pts.append((r, c0 + _line_min(grey[r, c0:c0 + 13])))
        return np.polyfit(*np.array(pts).T, 1)  # col = a * row + b

    near = transverse(range(40, 280, 4), 133, 148)
    far = transverse(range(136, 184, 2), 91, 101)  # between the converging side lines
    left = longitudinal(range(100, 134), STANDARD_SRC[0], STANDARD_SRC[3])
    right = longitudinal(range(100, 134), STANDARD_SRC[1], STANDARD_SRC[2])

    def cross(t: np.ndarray, l: np.ndarray) -> tuple[float, float]:
        # row = t0 * col + t1 ; col = l0 * row + l1
        row = (t[0] * l[1] + t[1]) / (1 - t[0] * l[0])
        return l[0] * row + l[1], row

    found = np.array([cross(near, left), cross(near, right), cross(far, right), cross(far, left)])
    assert np.abs(found - STANDARD_SRC).max() <= 1.0, found


def test_static_pose_is_byte_identical(flat: World) -> None:
    world = World.default()
    x, y = world.start_pos
    a = Renderer(world)
    b = Renderer(world)
    args = (x, y, 123.0, 0.4, -0.3, [(x + 2.0, y + 0.5, 0.15)])
    assert np.array_equal(a.render(*args), a.render(*args))
    assert a.render_jpeg(*args) == b.render_jpeg(*args)
    img = a.render(x, y, 123.0)
    assert img.shape == (160, 320, 3) and img.dtype == np.uint8
    dec = cv2.imdecode(np.frombuffer(a.render_jpeg(x, y, 123.0), np.uint8), cv2.IMREAD_COLOR)
    assert dec.shape == (160, 320, 3)
    # JPEG of RGB input: red stays red after decoding (cv2 decodes to BGR)
    red = np.zeros((16, 16, 3), np.uint8)
    red[..., 0] = 200
    assert cv2.imdecode(np.frombuffer(encode_jpeg(red), np.uint8), cv2.IMREAD_COLOR)[8, 8, 2] > 150


def test_default_world_frames_segment_like_real_frames() -> None:
    world = World.default()
    r = Renderer(world)
    x, y = world.start_pos
    navs = []
    for yaw in range(0, 360, 30):
        img = cv2.imdecode(np.frombuffer(r.render_jpeg(x, y, float(yaw)), np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
        navs.append(is_ground(img).mean())
        assert gold_mask(img).sum() == 0
    assert 0.2 <= np.median(navs) <= 0.55


def test_rendered_frames_resemble_the_real_test_dataset() -> None:
    needs_real_data()
    world = World.from_map_bw(UDACITY / "calibration_images" / "map_bw.png")
    r = Renderer(world)
    with open(UDACITY / "test_dataset" / "robot_log.csv") as fh:
        rows = list(csv.reader(fh, delimiter=";"))[1:]

    def stats(rgb: np.ndarray) -> tuple[float, np.ndarray, float]:
        nav = is_ground(rgb)
        return nav.mean(), rgb[nav], gold_mask(rgb).mean()

    real_nav, sim_nav, real_sand, sim_sand, sim_gold = [], [], [], [], []
    for row in rows[::4]:
        x, y, pitch, yaw, roll = (float(row[i]) for i in (5, 6, 7, 8, 9))
        pitch = pitch - 360 if pitch > 180 else pitch
        roll = roll - 360 if roll > 180 else roll
        real = cv2.imread(str(UDACITY / "test_dataset" / "IMG" / Path(row[0]).name))[..., ::-1]
        sim = cv2.imdecode(np.frombuffer(r.render_jpeg(x, y, yaw, pitch, roll), np.uint8), 1)[..., ::-1]
        n, s, _ = stats(real)
        real_nav.append(n)
        real_sand.append(s)
        n, s, g = stats(sim)
        sim_nav.append(n)
        sim_sand.append(s)
        sim_gold.append(g)
    sand = np.median(np.concatenate(sim_sand), axis=0)
    assert np.abs(sand - np.array([238, 216, 202])).max() <= 15, sand
    assert np.abs(np.median(np.concatenate(real_sand), axis=0) - sand).max() <= 15
    assert np.median(sim_nav) == pytest.approx(np.median(real_nav), abs=0.06)
    assert np.percentile(sim_nav, 90) == pytest.approx(np.percentile(real_nav, 90), abs=0.06)
    assert max(sim_gold) == 0.0  # no false rock detections without samples


# ------------------------------------------------------- compiled kernel vs NumPy
KERNEL_POSES = [(0.0, 0.0, 30.0), (3.5, -2.0, 123.0), (-6.0, 4.0, 250.0), (1.0, 7.5, 310.0)]


@pytest.mark.parametrize("style,grid", [("test_dataset", False), ("calibration", True)])
def test_kernel_matches_the_numpy_reference(style: str, grid: bool) -> None:
    world = World.default()
    r = Renderer(world, style=style, grid=grid)
    x0, y0 = world.start_pos
    for dx, dy, yaw in KERNEL_POSES:
        canvas, z = r._render_level(x0 + dx, y0 + dy, yaw, need_depth=True)
        ref, z_ref = r._render_level_numpy(x0 + dx, y0 + dy, yaw, need_depth=True)
        # the same float32 operations in the same order: identical images and depths
        assert np.array_equal(canvas, ref), (dx, dy, yaw, int((canvas != ref).any(-1).sum()))
        assert np.array_equal(z, z_ref)
    # a flat open floor (sphere-traced almost to the walls) and a wall right ahead
    for world, pose in ((World.flat(), (100.0, 100.0, 77.0)), (wall_world(120), (118.0, 100.0, 0.0))):
        r = Renderer(world, style=style, grid=grid)
        canvas, z = r._render_level(*pose, need_depth=True)
        ref, z_ref = r._render_level_numpy(*pose, need_depth=True)
        assert np.array_equal(canvas, ref) and np.array_equal(z, z_ref)


def test_tilted_frames_read_only_rendered_pixels() -> None:
    world = World.default()
    r = Renderer(world)
    x, y = world.start_pos
    rng = np.random.default_rng(1)
    tilts = [(0.4, 0.8), (-0.6, -1.5), (1.35, 1.6), (0.0, 3.5), (2.0, 0.0)]
    tilts += [(float(p), float(q)) for p, q in zip(rng.uniform(-2.0, 2.0, 12), rng.uniform(-3.5, 3.5, 12))]
    for pitch, roll in tilts:
        hom = r._homography(pitch, roll)
        full, _ = r._render_level(x, y, 140.0)
        bounded = np.zeros_like(full)  # pixels outside the bounds stay 0 here
        col_lo, col_hi, row_lo, row_hi = r._bounds(hom)
        assert 0 <= col_lo < col_hi <= r._cw and (row_lo >= 0).all() and (row_hi <= r._ch).all()
        part, _ = r._render_level(x, y, 140.0, bounds=(col_lo, col_hi, row_lo, row_hi))
        for c in range(col_lo, col_hi):
            rows = slice(r._ch - row_hi[c], r._ch - row_lo[c])  # bottom-up rows -> top-down slice
            bounded[rows, c] = part[rows, c]
        warp = [cv2.warpPerspective(img, hom, (320, 160), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REPLICATE) for img in (full, bounded)]
        assert np.array_equal(warp[0], warp[1]), (pitch, roll)
        assert np.array_equal(r.render(x, y, 140.0, pitch, roll), warp[0])


def _draw_sample_numpy(canvas: np.ndarray, zbuf: np.ndarray, u_lo: int, u_hi: int, v_lo: int, v_hi: int,
                       u0: float, v0: float, ru: float, rv: float, fwd: float, ph: float) -> None:
    """The NumPy drawing ``Renderer._draw_sample`` did before ``raymarch.draw_sample_patch``."""
    uu, vv = np.meshgrid(np.arange(u_lo, u_hi + 1), np.arange(v_lo, v_hi + 1))
    du, dv = (uu - u0) / max(ru, 0.5), (vv - v0) / max(rv, 0.5)
    th = np.arctan2(dv, du)
    rn = np.hypot(du, dv) / (1.0 + 0.10 * np.sin(3 * th + ph) + 0.06 * np.sin(5 * th + 2 * ph))
    visible = zbuf[v_lo:v_hi + 1, u_lo:u_hi + 1] > fwd
    body = (rn <= 1.0) & visible
    ring = (rn > 1.0) & (rn <= 1.0 + 1.0 / max(min(ru, rv), 0.5)) & visible & (min(ru, rv) >= 2.0)
    patch = canvas[v_lo:v_hi + 1, u_lo:u_hi + 1]
    if not body.any():
        iu, iv = int(round(u0)), int(round(v0))
        if 0 <= iv < canvas.shape[0] and 0 <= iu < canvas.shape[1] and zbuf[iv, iu] > fwd:
            canvas[iv, iu] = np.array(Renderer.GOLD_RGB, np.uint8)
        return
    light = np.clip(1.05 - 0.25 * dv - 0.08 * du, 0.8, 1.25)[..., None]
    gold = np.clip(np.array(Renderer.GOLD_RGB) * light, 0, 255).astype(np.uint8)
    patch[ring] = (0.4 * patch[ring] + 0.6 * np.array(Renderer.OUTLINE_RGB)).astype(np.uint8)
    patch[body] = gold[body]
    zbuf[v_lo:v_hi + 1, u_lo:u_hi + 1][body] = fwd


def test_sample_kernel_matches_the_numpy_drawing() -> None:
    """Gold samples from sub-pixel to close-up, half hidden behind walls, at the canvas edges:
    the compiled drawing gives the NumPy drawing's pixels and depths exactly."""
    world = World.default()
    r = Renderer(world)
    rng = np.random.default_rng(7)
    ys, xs = np.nonzero(world.nav)
    drawn = 0
    for _ in range(150):
        i = rng.integers(len(xs))
        x, y, yaw = xs[i] + 0.5, ys[i] + 0.5, float(rng.uniform(0, 360))
        canvas, z = r._render_level(x, y, yaw, need_depth=True)
        bare = canvas.copy()
        cam_xy = r._camera_xy(x, y, yaw)
        dist, ang = rng.uniform(0.6, 40.0), math.radians(yaw + rng.uniform(-50, 50))
        sample = (x + dist * math.cos(ang), y + dist * math.sin(ang), float(rng.uniform(0.15, 0.45)))
        ref_canvas, ref_z = canvas.copy(), z.copy()
        r._draw_sample(canvas, z, cam_xy, yaw, *sample)
        patch = r._sample_patch(cam_xy, yaw, *sample)
        if patch is not None:
            _draw_sample_numpy(ref_canvas, ref_z, *patch)
        assert np.array_equal(canvas, ref_canvas), sample
        assert np.array_equal(z, ref_z), sample
        drawn += int(not np.array_equal(canvas, bare))
    assert drawn >= 30  # enough samples were actually drawn for this to test something
