"""Path following: pure pursuit steering, speed from curvature and clearance, smooth braking.

Pure pursuit. Find the path point closest to the rover, then the first point at least
``L`` m farther along the path (the lookahead point; ``L`` grows with speed). In the rover frame
(x forward, y left) that point is at distance ``L`` and bearing ``alpha``; the arc through it
has curvature

    kappa = 2 sin(alpha) / L                       (1/m, + = left)

and a bicycle of wheelbase ``B`` (0.722 m) drives it with the front wheel angle
``delta = atan(kappa * B)``. The simulator turns the front wheels by
``Lerp(15, 5, v / 5) * steer / 15`` degrees (less at speed), so the command is

    steer = delta / (Lerp(15, 5, v / 5) / 15)      (deg, clipped to +/-15)

When the lookahead point is more than ``turn_in_place_angle`` off the nose the rover stops and
turns in place (throttle 0, brake 0, full steer: 45 deg/s in the simulator).

Speed. The target speed is the smallest of: ``max_speed``; a curvature limit
``sqrt(max_lateral_accel / |kappa|)``; a clearance limit (slow near walls); and a braking limit
``sqrt(2 * decel * d)`` for a stop ``d`` m ahead (the path's end or a sharp turn). Throttle and
brake are a proportional law on the speed error: brake only when clearly too fast, never a
negative throttle (which would also cap the forward speed at 2 m/s in the simulator). The
throttle goes up to ``throttle_max`` 3: Unity does not clamp it (each wheel's motor torque is
25 N m times the throttle), so 3 gives ~2.7 m/s^2 from rest against ~0.87 at 1, and a rover
that stops for every turn in place loses ~0.7 s to each start instead of ~2.3 s. The tyres hold
it: 3 asks each wheel for ~500 N, about a quarter of its load (they slip above ~1 g).

Frames: world x, y in metres, yaw in degrees CCW from +x; rover frame x forward, y left;
steer in degrees, + = left.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .kernels import pursuit_points

WHEELBASE = 0.722  # m
MAX_STEER = 15.0  # deg


def wheel_gain(speed: float) -> float:
    """Front wheel degrees per degree of steering command at ``speed`` m/s (the simulator's
    ``Lerp(15, 5, v/5) / 15``)."""
    t = min(1.0, max(0.0, 1.0 - abs(speed) / 5.0))
    return (5.0 + 10.0 * t) / 15.0


def to_rover_frame(pose: tuple[float, float, float], point: tuple[float, float]) -> tuple[float, float]:
    """World point (m) -> rover frame (x forward, y left, m) for ``pose`` = (x, y, yaw deg)."""
    x, y, yaw = pose
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    dx, dy = point[0] - x, point[1] - y
    return c * dx + s * dy, -s * dx + c * dy


def clamp(value: float, low: float, high: float) -> float:
    """``value`` clipped to [``low``, ``high``]: ``float(np.clip(value, low, high))`` for one
    number (NaN stays NaN), without NumPy's per-call cost."""
    return float(min(max(value, low), high))


def steer_for_curvature(kappa: float, speed: float) -> float:
    """Steering command (deg, +/-15) that drives curvature ``kappa`` (1/m, + left) at ``speed``."""
    delta = math.degrees(math.atan(kappa * WHEELBASE))
    return clamp(delta / wheel_gain(speed), -MAX_STEER, MAX_STEER)


@dataclasses.dataclass
class Command:
    """One drive command: throttle, brake (simulator units) and steer (deg, + left)."""

    throttle: float = 0.0
    brake: float = 0.0
    steer: float = 0.0
    turning_in_place: bool = False


@dataclasses.dataclass
class PurePursuit:
    """Pure pursuit path follower with a speed profile.

    Units: m, m/s, m/s^2, degrees. ``lookahead`` = ``min_lookahead + lookahead_gain * speed``.
    """

    min_lookahead: float = 1.6
    lookahead_gain: float = 0.6
    max_lookahead: float = 4.0
    # the speed profile's limits (issue #16's tuning, README "Exploring faster": 3.0, 2.0 and
    # 2.0 here against 2.5, 1.2 and 1.2 before cut a mission on generated worlds by ~5 %)
    max_speed: float = 4.0
    max_lateral_accel: float = 3.0
    decel: float = 2.0  # m/s^2 planned for braking ahead of stops and turns (brake 1 gives 3.6)
    wall_speed: float = 1.8  # m/s at 1 m of clearance ...
    wall_speed_gain: float = 2.0  # ... plus this per metre of clearance beyond 1 m
    turn_in_place_angle: float = 55.0  # deg
    turn_done_angle: float = 20.0  # deg: resume driving once the point is this close to the nose
    throttle_max: float = 3.0  # 1 before issue #16's acceleration (README "Accelerating harder")
    speed_gain: float = 1.0  # throttle per m/s of speed error (0.6 then)
    brake_gain: float = 1.0  # brake per m/s of overspeed
    _index: int = 0
    _turning: bool = False
    # (path, i, path length from point i to the end m, turn_ahead(path, i)) of the last point
    # nearest the rover: they depend on the path and i only, and i moves every few frames
    _ahead: tuple | None = dataclasses.field(default=None, repr=False, compare=False)

    def reset(self) -> None:
        self._index = 0
        self._turning = False
        self._ahead = None

    def _path_ahead(self, path: np.ndarray, i: int) -> tuple[float, tuple[float, float]]:
        """(length m of ``path`` from its point ``i`` to its end, ``turn_ahead(path, i)``),
        computed once per (path, i)."""
        ahead = self._ahead
        if ahead is None or ahead[0] is not path or ahead[1] != i:
            seg = np.hypot(*np.diff(path[i:], axis=0).T) if len(path) - i > 1 else np.zeros(0)
            length = float(np.cumsum(seg)[-1]) if len(seg) else 0.0
            ahead = self._ahead = (path, i, length, self.turn_ahead(path, i))
        return ahead[2], ahead[3]

    def lookahead_point(self, pose: tuple[float, float, float], path: np.ndarray,
                        speed: float) -> tuple[np.ndarray, int, float]:
        """(lookahead point, index of the closest path point, remaining path length m)."""
        x, y, _ = pose
        # the closest point among the next 40 from the last one, then the first point at least
        # L from the rover beyond it
        lo = min(self._index, len(path) - 1)
        hi = min(len(path), lo + 40)
        L = min(self.max_lookahead, self.min_lookahead + self.lookahead_gain * abs(speed))
        i, j = pursuit_points(path, lo, hi, float(x), float(y), float(L))
        self._index = i
        remaining = self._path_ahead(path, i)[0] + math.hypot(path[i, 0] - x, path[i, 1] - y)
        return path[j], i, remaining

    def turn_ahead(self, path: np.ndarray, i: int, horizon: float = 6.0) -> tuple[float, float]:
        """(distance m to the sharpest heading change within ``horizon`` m of path point ``i``,
        that change in degrees)."""
        seg = np.diff(path[i:], axis=0)
        if len(seg) < 3:
            return math.inf, 0.0
        length = np.hypot(seg[:, 0], seg[:, 1])
        along = np.cumsum(length)
        n = int(np.searchsorted(along, horizon)) + 1
        heading = np.degrees(np.arctan2(seg[:n, 1], seg[:n, 0]))
        # heading change over ~2 m windows (cells make 45-degree zigzags)
        k = 3
        if len(heading) <= k:
            return math.inf, 0.0
        change = np.abs((heading[k:] - heading[:-k] + 180.0) % 360.0 - 180.0)
        j = int(np.argmax(change))
        return float(along[j]), float(change[j])

    def target_speed(self, kappa: float, clearance: float, stop_distance: float,
                     turn: tuple[float, float]) -> float:
        """The speed profile (m/s): see the module docstring."""
        v = self.max_speed
        if abs(kappa) > 1e-6:
            v = min(v, math.sqrt(self.max_lateral_accel / abs(kappa)))
        v = min(v, self.wall_speed + self.wall_speed_gain * max(0.0, clearance - 1.0))
        v = min(v, math.sqrt(2.0 * self.decel * max(0.0, stop_distance)) + 0.2)
        dist, change = turn
        if change > 50.0:  # a sharp turn: arrive slowly
            v = min(v, 0.8 + math.sqrt(2.0 * self.decel * dist))
        return max(0.0, v)

    def speed_command(self, speed: float, target: float) -> tuple[float, float]:
        """(throttle, brake) for the current and target speed (m/s)."""
        err = target - speed
        if err >= -0.15:
            throttle = clamp(self.speed_gain * err + 0.08 * target, 0.0, self.throttle_max)
            return (throttle if target > 0.05 else 0.0), (0.0 if target > 0.05 or speed < 0.05 else 1.0)
        return 0.0, clamp(self.brake_gain * -err, 0.1, 3.0)

    def command(self, pose: tuple[float, float, float], speed: float, path: np.ndarray,
                clearance: float = 3.0, stop_at_end: bool = True) -> Command:
        """The command that follows ``path`` (world points, m) from ``pose`` (x, y, yaw)."""
        point, i, remaining = self.lookahead_point(pose, path, speed)
        px, py = to_rover_frame(pose, point)
        alpha = math.degrees(math.atan2(py, px))
        limit = self.turn_done_angle if self._turning else self.turn_in_place_angle
        if abs(alpha) > limit:
            self._turning = True
            if abs(speed) > 0.3:  # too fast to turn in place: brake first
                return Command(0.0, 1.5, 0.0, True)
            return Command(0.0, 0.0, math.copysign(MAX_STEER, alpha), True)
        self._turning = False
        L = max(math.hypot(px, py), 0.5)
        kappa = 2.0 * math.sin(math.radians(alpha)) / L
        steer = steer_for_curvature(kappa, speed)
        stop = remaining if stop_at_end else math.inf
        target = self.target_speed(kappa, clearance, stop, self._path_ahead(path, i)[1])
        throttle, brake = self.speed_command(speed, target)
        return Command(throttle, brake, steer)


def main() -> None:
    """Follow an L-shaped path with a kinematic bicycle and print the track."""
    path = np.array([[x, 0.0] for x in np.arange(0, 10, 0.5)] +
                    [[10.0, y] for y in np.arange(0, 10, 0.5)])
    follower = PurePursuit()
    x, y, yaw, v, dt = 0.0, -1.0, 0.0, 0.0, 1 / 30
    for step in range(30 * 30):
        cmd = follower.command((x, y, yaw), v, path)
        if cmd.turning_in_place and abs(v) < 0.3 and cmd.throttle == 0 and cmd.brake == 0:
            yaw += cmd.steer / 15 * 45 * dt
            v = 0.0
        else:
            v = max(0.0, v + (0.9 * cmd.throttle - 3.6 * cmd.brake * (v > 0)) * dt)
            delta = math.radians(cmd.steer * wheel_gain(v))
            yaw += math.degrees(v * math.tan(delta) / WHEELBASE) * dt
        x += v * math.cos(math.radians(yaw)) * dt
        y += v * math.sin(math.radians(yaw)) * dt
        if step % 60 == 0:
            print(f"t={step * dt:5.1f}s x={x:5.2f} y={y:5.2f} yaw={yaw:6.1f} v={v:4.2f} "
                  f"steer={cmd.steer:6.2f}")
        if math.hypot(x - path[-1, 0], y - path[-1, 1]) < 0.5 and v < 0.05:
            print(f"arrived at t={step * dt:.1f}s")
            break


if __name__ == "__main__":
    main()
