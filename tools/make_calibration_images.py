"""Write the project's own calibration images, rendered in the default world.

* ``calibration_images/map_bw.png``: the default world's ground truth (Udacity format).
* ``calibration_images/example_grid1.jpg``: the simulator's 1 m floor grid seen from a rover
  posed like in the real example_grid1 (camera-model.md section 1): the standard perspective
  source points [[14,140],[301,140],[200,96],[118,96]] are the corners of one 1 m square whose
  near edge is the first visible transverse line. The pose (body pitch, camera position,
  small yaw) is solved here by Gauss-Newton so that the projected square corners land on
  those points; the result is a body pitch of ~0.56 deg nose down (the real frames: 0.4-0.55).
* ``calibration_images/example_rock1.jpg``: a 0.125 m gold sample 0.79 m ahead of the camera,
  near the image centre (real example_rock1: cols 152-169, rows 93-109).

Output is deterministic. Run from the repository root: ``python tools/make_calibration_images.py``.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from roversim.camera import UNITY, CameraModel, Renderer, encode_jpeg  # noqa: E402
from roversim.world import World  # noqa: E402

log = logging.getLogger("make_calibration_images")

#: The standard perspective-transform source points (camera-model.md section 1).
STANDARD_SRC = np.array([[14, 140], [301, 140], [200, 96], [118, 96]], float)
ROCK_DIAMETER = 0.125  # m (camera-model.md section 3: example_rock1 is ~0.12-0.13 m across)
ROCK_DISTANCE = 0.79  # m from the camera (same source)
CALIBRATION_PITCH = 0.5  # deg nose down for the rock frame (real frames: 0.4-0.55)


def _grid_corners(cell: tuple[int, int], axis_yaw: float) -> np.ndarray:
    """World corners (near-left, near-right, far-right, far-left) of the 1 m grid square
    ahead of the camera, for a rover heading along ``axis_yaw`` (a multiple of 90 deg).
    Grid lines lie at x, y = 0.5 + k; ``cell`` is the integer centre of the square."""
    a = math.radians(axis_yaw)
    fwd = np.array([round(math.cos(a)), round(math.sin(a))], float)
    left = np.array([-fwd[1], fwd[0]])
    c = np.array(cell, float)
    near = c - 0.5 * fwd
    far = c + 0.5 * fwd
    return np.array([near + 0.5 * left, near - 0.5 * left, far - 0.5 * left, far + 0.5 * left])


def _project_world(cam: CameraModel, rover: np.ndarray, yaw_deg: float, pts: np.ndarray) -> np.ndarray:
    """Pixel (u, v) of world ground points for a rover at ``rover`` (x, y) heading ``yaw_deg``."""
    a = math.radians(yaw_deg)
    d = pts - rover
    fwd = math.cos(a) * d[:, 0] + math.sin(a) * d[:, 1]
    left = -math.sin(a) * d[:, 0] + math.cos(a) * d[:, 1]
    u, v = cam.project(np.c_[fwd, left, np.zeros(len(pts))])
    return np.stack([u, v], 1)


def solve_grid_pose(cell: tuple[int, int], axis_yaw: float, camera: CameraModel = UNITY) -> tuple[float, float, float, float]:
    """Rover (x, y, yaw_deg, pitch_deg) that puts the square's corners on STANDARD_SRC."""
    corners = _grid_corners(cell, axis_yaw)
    a = math.radians(axis_yaw)
    fwd = np.array([math.cos(a), math.sin(a)])
    # start: near line 0.396 m ahead of the camera (camera-model.md "Key numbers")
    start = np.array(cell, float) - (0.5 + 0.396 + camera.cam_forward_m) * fwd
    par = np.array([start[0], start[1], axis_yaw, 0.5])

    def resid(p: np.ndarray) -> np.ndarray:
        cam = camera.with_pose(pitch_deg=p[3])
        return (_project_world(cam, p[:2], p[2], corners) - STANDARD_SRC).ravel()

    for _ in range(30):  # Gauss-Newton with a numeric Jacobian
        r = resid(par)
        jac = np.stack([(resid(par + dp) - r) / 1e-6 for dp in np.eye(4) * 1e-6], 1)
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        par = par + step
        if np.abs(step).max() < 1e-10:
            break
    err = np.abs(resid(par)).max()
    log.info("grid pose: rover (%.4f, %.4f) yaw %.3f deg, pitch %.3f deg; max corner error %.2f px",
             par[0], par[1], par[2], par[3], err)
    return float(par[0]), float(par[1]), float(par[2]), float(par[3])


def _free_distance(world: World, x: float, y: float, yaw_deg: float, limit: float = 40.0) -> float:
    a = math.radians(yaw_deg)
    for d in np.arange(0.0, limit, 0.25):
        if not world.is_navigable(x + d * math.cos(a), y + d * math.sin(a)):
            return float(d)
    return limit


def make(out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    world = World.default()
    world.save_map_bw(out_dir / "map_bw.png")
    x0, y0 = world.start_pos
    # grid: the axis direction with the most free floor ahead, square ~1.5 m ahead of the start
    axis = max((0.0, 90.0, 180.0, 270.0), key=lambda yaw: _free_distance(world, x0, y0, yaw))
    a = math.radians(axis)
    cell = (int(round(x0 + 1.5 * math.cos(a))), int(round(y0 + 1.5 * math.sin(a))))
    gx, gy, gyaw, gpitch = solve_grid_pose(cell, axis)
    grid = Renderer(world, UNITY, style="calibration", grid=True)
    (out_dir / "example_grid1.jpg").write_bytes(encode_jpeg(grid.render(gx, gy, gyaw, gpitch)))
    # rock: facing a wall 6-20 m away if possible, sample 0.79 m ahead of the camera
    yaws = np.arange(0.0, 360.0, 10.0)
    dists = np.array([_free_distance(world, x0, y0, float(yw)) for yw in yaws])
    ok = (dists >= 6) & (dists <= 20)
    ryaw = float(yaws[np.argmax(np.where(ok, -dists, -1e9))] if ok.any() else yaws[np.argmax(dists)])
    ra = math.radians(ryaw)
    ahead = UNITY.cam_forward_m + ROCK_DISTANCE
    sample = (x0 + ahead * math.cos(ra), y0 + ahead * math.sin(ra), ROCK_DIAMETER)
    calib = Renderer(world, UNITY, style="calibration")
    img = calib.render(x0, y0, ryaw, CALIBRATION_PITCH, 0.0, [sample])
    (out_dir / "example_rock1.jpg").write_bytes(encode_jpeg(img))
    log.info("rock frame: rover (%.2f, %.2f) yaw %.0f, sample at (%.3f, %.3f)", x0, y0, ryaw, *sample[:2])
    log.info("wrote %s/{map_bw.png,example_grid1.jpg,example_rock1.jpg}", out_dir)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "calibration_images",
                        help="output directory (default: <repo>/calibration_images)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    make(args.out)


if __name__ == "__main__":
    main()
