"""The Unity simulator's camera geometry: a pinhole ``CameraModel`` and its presets.

``UNITY`` is the simulator's RecordCam ([cm] = ../shared/docs/camera-model.md "Key numbers",
[us] = unity-simulator.md 5): 320x160 px, vertical FOV 70 deg -> f = 114.25 px, principal point
at index (159.5, 79.5), camera 0.2146 m above the ground and 0.4287 m ahead of the logged rover
position, level mount. ``STANDARD`` is the camera for which the standard perspective warp's four
points are metrically exact ([cm] 2b).

Frames and signs: rover frame x forward, y left, z up, origin at the logged rover position on
the ground, metres; ``CameraModel.project`` takes points in the rover's *level* (yaw-aligned)
frame, and body pitch and roll only rotate the view about the camera centre. Pitch > 0 = nose
down, roll > 0 = right side down (the model's convention; Unity reports roll > 0 right side up).

A fact of the simulator, shared by both sides: ``roversim.camera`` renders with it and the
explorer autopilot (``explorer/ground.py``) projects pixels back onto the ground with it. It
imports neither.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

__all__ = ["CameraModel", "UNITY", "STANDARD", "STANDARD_ORIGIN_AHEAD_M", "ROVER_TO_CV", "rot_x", "rot_y"]

#: In the real simulator the standard top-down origin (bottom centre of the standard warp) lies
#: 0.4287 - 0.204 = 0.225 m ahead of the logged rover position ([cm] "Key numbers").
STANDARD_ORIGIN_AHEAD_M = 0.225

# Rover-level frame (x fwd, y left, z up) -> OpenCV camera frame (x right, y down, z forward).
ROVER_TO_CV = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def rot_y(deg: float) -> np.ndarray:
    """Rotation about the rover's y (left) axis; positive tips the nose (x) down."""
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(deg: float) -> np.ndarray:
    """Rotation about the rover's x (forward) axis; positive lifts the left side (right side down)."""
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera on the rover.

    Attributes:
        focal_px: focal length (px), square pixels.
        cx, cy: principal point in index coordinates (px).
        width, height: image size (px).
        cam_height_m: camera centre above the ground (m).
        cam_forward_m: camera centre ahead of the rover reference point (m).
        cam_right_m: camera centre right of the rover reference point (m).
        mount_pitch_deg: fixed down-tilt of the mount (deg, > 0 = looking down).
        body_pitch_deg, body_roll_deg: current body attitude (deg, Unity signs), see ``with_pose``.
        near_m: near clip (m).
    """

    focal_px: float = 114.25
    cx: float = 159.5
    cy: float = 79.5
    width: int = 320
    height: int = 160
    cam_height_m: float = 0.2146
    cam_forward_m: float = 0.4287
    cam_right_m: float = 0.0
    mount_pitch_deg: float = 0.0
    body_pitch_deg: float = 0.0
    body_roll_deg: float = 0.0
    near_m: float = 0.1

    UNITY: ClassVar["CameraModel"]
    STANDARD: ClassVar["CameraModel"]

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.focal_px, 0.0, self.cx], [0.0, self.focal_px, self.cy], [0.0, 0.0, 1.0]])

    @property
    def total_pitch_deg(self) -> float:
        return self.mount_pitch_deg + self.body_pitch_deg

    def with_pose(self, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> "CameraModel":
        """This camera with the body at ``pitch_deg`` (nose down > 0) and ``roll_deg``
        (right side down > 0)."""
        return replace(self, body_pitch_deg=float(pitch_deg), body_roll_deg=float(roll_deg))

    def rotation(self) -> np.ndarray:
        """R (3x3): camera-frame (OpenCV x right, y down, z forward) coordinates of a vector
        given in the rover-level frame, ``v_cam = R @ v_level``."""
        r_body = rot_y(self.body_pitch_deg) @ rot_x(self.body_roll_deg) @ rot_y(self.mount_pitch_deg)
        return ROVER_TO_CV @ r_body.T

    def camera_position(self) -> np.ndarray:
        """Camera centre in the rover-level frame (m)."""
        return np.array([self.cam_forward_m, -self.cam_right_m, self.cam_height_m])

    def project(self, points_rover_frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project rover-level-frame points (N, 3) in metres to pixel index coordinates (u, v).

        Points at or behind the camera plane get NaN.
        """
        p = np.atleast_2d(np.asarray(points_rover_frame, float))
        pc = (p - self.camera_position()) @ self.rotation().T
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(z > 1e-9, self.cx + self.focal_px * pc[:, 0] / z, np.nan)
            v = np.where(z > 1e-9, self.cy + self.focal_px * pc[:, 1] / z, np.nan)
        return u, v

    def pixel_rays(self) -> np.ndarray:
        """Unit rays (height, width, 3) through the pixel centres, in the rover-level frame."""
        u, v = np.meshgrid(np.arange(self.width, dtype=float), np.arange(self.height, dtype=float))
        d = np.stack([(u - self.cx) / self.focal_px, (v - self.cy) / self.focal_px, np.ones_like(u)], -1)
        d = d @ self.rotation()  # R^T applied to row vectors
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def ground_lut(self) -> np.ndarray:
        """Ground hit (height, width, 2) ``(x, y)`` in the rover-level frame (m); NaN where the
        ray does not hit the ground (at or above the horizon)."""
        d = self.pixel_rays()
        o = self.camera_position()
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(d[..., 2] < -1e-9, -o[2] / d[..., 2], np.nan)
        return np.stack([o[0] + s * d[..., 0], o[1] + s * d[..., 1]], -1)

    def horizon_row(self, u: float | None = None) -> float:
        """Image row of the horizon at column ``u`` (default: the principal column)."""
        r = self.rotation()
        # the horizon is the image of the horizontal directions: points with level z = 0
        u = self.cx if u is None else u
        # solve for v such that the ray through (u, v) is horizontal: (R^T d)_z = 0
        a = (u - self.cx) / self.focal_px
        rt = r.T  # level = rt @ cam
        # level_z = rt[2,0]*a + rt[2,1]*b + rt[2,2] = 0
        b = -(rt[2, 0] * a + rt[2, 2]) / rt[2, 1]
        return self.cy + self.focal_px * b


#: The Unity simulator's RecordCam ([cm] "Key numbers", [us] 5).
UNITY = CameraModel()
#: The camera for which the standard src/dst warp is metrically exact ([cm] 2b): f 114.79,
#: pitch 0.55 deg, camera 0.2021 m ahead of and 0.0073 m right of the *standard origin*. The
#: standard origin is the bottom centre of the standard top-down warp; in the real simulator it
#: lies STANDARD_ORIGIN_AHEAD_M = 0.225 m ahead of the logged rover position. With this preset
#: the pose given to ``Renderer.render`` is the standard origin.
STANDARD = CameraModel(focal_px=114.79, cam_forward_m=0.2021, cam_right_m=0.0073, mount_pitch_deg=0.55)
CameraModel.UNITY = UNITY
CameraModel.STANDARD = STANDARD
