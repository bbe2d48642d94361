"""Where each pixel of the report's top-down view really lies on the ground.

The report's warp (``perception.perspect_transform`` with the standard calibration points) treats
the top-down view as a metric map: 10 px per metre, origin at its bottom centre. That is exact
only for the camera the standard points were measured with. The Unity rover's camera
(``../shared/docs/camera-model.md``, "What this means for the standard warp") differs in two
ways that matter for a map:

* the top-down origin is 0.225 m ahead of the logged rover position;
* the far range is compressed when the rover is level (a ground point 5 m ahead lands at 4.0 m,
  8 m at 5.9 m) and swings with body pitch (8 m lands at 10.7 m at +1 deg, at 4.1 m at -1 deg).

So a wall 5 m away is drawn a metre early, over the sand in front of it, and the map's edges
are wrong by a cell or two. This module undoes the warp instead of trusting it: a top-down
pixel ``(col, row)`` came from the camera pixel ``M^-1 (col, row, 1)`` (``M`` the standard warp
matrix, as ``cv2.warpPerspective`` samples it); the ray through that camera pixel, for the
current body pitch and roll, meets the flat ground at

    p = c + s * d,   s = -c_z / d_z   (d_z < 0: the ray points down)

where ``c`` is the camera centre and ``d`` the ray direction in the rover's level frame (x
forward, y left, z up, origin the logged position). Rays at or above the horizon give no point.

The camera is ``formats.camera.UNITY``: f = 114.25 px, principal point (159.5, 79.5), 0.2146 m
above the ground, 0.4287 m ahead of the logged position ([cm] "Key numbers", measured on Udacity's
calibration images and the Unity prefab, the same for the real simulator and the headless one).

Signs: ``pitch`` > 0 is nose down and ``roll`` > 0 is right side *up*, as the telemetry reports
them (``robot_log.csv`` and Unity's ``localEulerAngles``; the camera model's own roll is the
opposite, see ``roversim.simulator.RoverSim._renderer_roll``).
"""
from __future__ import annotations

import math

import numpy as np

import perception
from formats.camera import UNITY, CameraModel

from .kernels import ground_hits


class GroundProjection:
    """Rover-frame ground points (m) of the top-down pixels, for a given body attitude.

    ``pixels`` are flat indices into the (160, 320) top-down view: the pixels inside the camera's
    field of view whose ground point, with the body level, is within ``max_range`` m of the
    camera. ``ground(pitch, roll)`` gives their (x forward, y left) points in metres from the
    logged rover position and their horizontal distance from the camera (``camera_x`` m ahead
    of the logged position); NaN where the ray does not meet the ground.
    """

    def __init__(self, camera: CameraModel = UNITY, max_range: float = 25.0) -> None:
        self.camera = camera
        self.camera_x = camera.cam_forward_m  # m: the camera centre ahead of the logged position
        h, w = perception.IMAGE_HEIGHT, perception.IMAGE_WIDTH
        rows, cols = np.mgrid[0:h, 0:w]
        src = np.linalg.inv(perception.warp_matrix()) @ np.stack(
            [cols.ravel(), rows.ravel(), np.ones(h * w)]).astype(float)
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = src[0] / src[2], src[1] / src[2]
        # Camera-frame directions (OpenCV: x right, y down, z forward) of those camera pixels.
        rays = np.stack([(u - camera.cx) / camera.focal_px, (v - camera.cy) / camera.focal_px,
                         np.ones_like(u)], axis=1)
        in_view = (perception.FOV_MASK.ravel() > 0) & np.isfinite(rays).all(axis=1)
        self._rays = rays
        _, _, dist = self._hits(np.flatnonzero(in_view), 0.0, 0.0)
        keep = np.flatnonzero(in_view)[np.nan_to_num(dist, nan=np.inf) <= max_range]
        self.pixels = keep
        self._rays = rays[keep]
        self._cache: tuple[tuple[float, float, float], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None

    def _hits(self, index, pitch: float, roll: float, within: float = math.inf):
        cam = self.camera.with_pose(pitch, -roll)  # the camera model's roll > 0 is right side down
        d = self._rays[index] @ cam.rotation()  # R^T applied to row vectors: the level frame
        o = cam.camera_position()
        # s = -o_z / d_z along each ray down to the ground (NaN at or above the horizon), then
        # the hit point o + s d and its horizontal distance from the camera, in one pass.
        return ground_hits(np.ascontiguousarray(d), float(o[0]), float(o[1]), float(o[2]),
                           float(within))

    def ground(self, pitch: float = 0.0, roll: float = 0.0,
               within: float = math.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, distance) of ``pixels``' ground points for body ``pitch``/``roll`` (deg,
        telemetry signs, any wrap): x forward and y left of the logged position (m), distance
        from the camera (m). A distance over ``within`` m may come back as ``inf`` (for a caller
        that only compares distances with ``within`` or less: it skips their square roots).
        Read-only arrays; the last call's are reused."""
        key = (wrap_degrees(pitch), wrap_degrees(roll), float(within))
        if self._cache is None or self._cache[0] != key:
            out = self._hits(slice(None), key[0], key[1], key[2])
            for a in out:
                a.setflags(write=False)
            self._cache = (key, out)
        return self._cache[1]


class StandardProjection:
    """The report's own geometry: top-down pixel ``(x, y)`` / 10 m from the logged position,
    whatever the attitude (``perception.GRID_X/GRID_Y``). For tests and comparisons."""

    def __init__(self, max_range: float = 25.0) -> None:
        d = perception.GRID_DISTS.ravel() / perception.SCALE
        self.pixels = np.flatnonzero((perception.FOV_MASK.ravel() > 0) & (d <= max_range))
        x = perception.GRID_X.ravel()[self.pixels] / perception.SCALE
        y = perception.GRID_Y.ravel()[self.pixels] / perception.SCALE
        self._out = (x, y, np.hypot(x, y))
        self.camera_x = 0.0  # distances are from the top-down origin

    def ground(self, pitch: float = 0.0, roll: float = 0.0,
               within: float = math.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._out


def wrap_degrees(angle: float) -> float:
    """An angle in degrees wrapped to [-180, 180) (telemetry pitch/roll are 0..360)."""
    return (float(angle) + 180.0) % 360.0 - 180.0


def main() -> None:
    """Print where the standard warp puts ground points straight ahead, and where they are."""
    proj = GroundProjection()
    col = perception.IMAGE_WIDTH // 2
    print("standard x (m) -> true x (m) at pitch 0 / +1 / -1 deg")
    for std in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0):
        row = int(round(perception.IMAGE_HEIGHT - std * perception.SCALE))
        flat = row * perception.IMAGE_WIDTH + col
        i = np.searchsorted(proj.pixels, flat)
        if i >= len(proj.pixels) or proj.pixels[i] != flat:
            continue
        xs = [proj.ground(p, 0.0)[0][i] for p in (0.0, 1.0, -1.0)]
        print(f"  {std:4.1f} -> " + " / ".join("-" if math.isnan(x) else f"{x:5.2f}" for x in xs))


if __name__ == "__main__":
    main()
