"""Planar rover dynamics imitating the Udacity Unity rover (``RoverController.cs`` + PhysX).

Frames and units (the same as the simulator's telemetry):

* World: metres, 1 map pixel = 1 m, ``nav[row=y, col=x]``; ``x`` = Unity x, ``y`` = Unity z.
* ``yaw``: degrees, counter-clockwise from +x seen from above (telemetry ``yaw``); heading vector
  ``(cos yaw, sin yaw)``.
* ``steer``: rover-level steering input in degrees, ``+`` = left / CCW (telemetry yaw increases
  when driving forward). This is the *received* ``steering_angle``; Unity stores its negation
  internally and the clamp to +-15 happens here.
* ``v``: signed ground speed along the body's forward axis, m/s (negative when reversing).
* ``pitch``/``roll``: body attitude in signed degrees, ``pitch > 0`` = nose down and
  ``roll > 0`` = right side up / left side down (Unity ``localEulerAngles.x`` / ``.z``; the
  0..360 telemetry values are :attr:`RoverDynamics.pitch_unity` / :attr:`roll_unity`).
  The roll sign was checked against ``test_dataset/robot_log.csv``: in a left turn (yaw
  increasing) the log's roll is positive, and the rover leans *into* turns because the
  prefab's centre of mass is 1 m below the root (``centerOfMass = (0,-1,0)``); likewise it
  pitches nose-down (pitch > 0) under traction.

Model (facts in ``../shared/docs/unity-simulator.md`` section 3, fitted numbers below):

* Longitudinal: ``a = MOTOR_ACCEL*throttle - DRAG*v - ROLL_DECEL*sign(v) - TURN_DRAG*|v*yaw_rate|``
  (= 0.87 - 0.06 v m/s^2 at throttle 1 when driving straight; the facts file's
  ``0.9*throttle - 0.07*v`` summary is the same line within the log's scatter)
  with braking as a Coulomb-like deceleration ``BRAKE_DECEL*brake`` that never reverses the
  motion. ``MOTOR_ACCEL`` = 4 wheels * 25 N m / 0.1485 m / 750 kg = 0.898 m/s^2 per unit
  throttle; ``BRAKE_DECEL`` = 4 * 100 N m / 0.1485 m / 750 kg = 3.59 m/s^2 per unit brake.
  Traction or braking demands above the tyre grip (mu 1.0 * g) lock / spin the wheels and
  fall to the sliding friction (asymptote 0.5 * g).
* Speed cap as Unity's ``FixedUpdate``: at the start of each 0.02 s step ``|v|`` is clamped to
  5 m/s (throttle >= 0) or 2 m/s (throttle < 0, *also forward*), and the step's acceleration is
  integrated afterwards, so at the cap the reported speed reads ~5.01 m/s like the real log.
* Steering: bicycle model, wheelbase 0.722 m, front wheel angle
  ``Lerp(5, 15, 1 - v/5) * clamp(steer, +-15)/15`` degrees (``Mathf.Lerp`` clamps t to [0,1];
  ``v`` signed, so reversing uses 15 deg), doubled when throttle < 0.
* In-place turn: when ``steer != 0``, ``throttle == 0``, ``brake == 0`` and ``v^2 < 0.1`` the
  body is rotated directly at ``steer/15 * 45`` deg/s.
* Collisions: the footprint rectangle (``FOOTPRINT_*``) is sampled at points; a substep's move
  (translation and/or rotation) is taken only if it does not increase the number of sample
  points that lie in blocked cells (non-navigable ``nav`` cells, outside the map, or inside a
  circular obstacle such as a rock sample). A rejected move sets ``v = 0`` (the rover stops
  dead; throttling into a wall keeps it stuck, reversing away is accepted). An oblique contact
  slides: the move's part along the wall's tangent (the wall's normal is the gradient of the
  floor's smoothed signed distance field at the touching points, so a rounded or slanting rock
  face is met like a smooth mesh, not as a 1 m staircase) is taken, pushed out by up to
  ``SLIDE_PUSH`` where the wall bulges, when it keeps at least ``MIN_SLIDE`` of the move; the
  move's x-only and y-only parts are the fallback for axis-aligned cell walls. A rotation that
  would hit is still taken if it fits after a push of up to 2 * ``ROTATION_PUSH`` away from the
  touched cells (PhysX depenetration), so the rover can turn in place off a wall.
* Attitude: pitch and roll are damped springs (integrated in the same 0.02 s substeps) driven
  by the longitudinal tyre force and the lateral acceleration (see ``PITCH_*``/``ROLL_*``).
* Kinematic states: while ``frozen`` (pickup) nothing moves; during a fixed turn the yaw moves
  with ``Mathf.MoveTowardsAngle`` semantics and the body does not collide (kinematic).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass


import numpy as np
# imported with the module, not on the first contact: a long-running simulator's memory then
# does not grow mid-run by the library's size (benchmarks/bench_soak.py)
from scipy import ndimage

logger = logging.getLogger(__name__)

__all__ = ["RoverDynamics", "StepResult", "move_towards_angle"]


def _delta_angle(current: float, target: float) -> float:
    """Unity ``Mathf.DeltaAngle``: shortest signed difference target - current, degrees."""
    d = (target - current) % 360.0
    if d > 180.0:
        d -= 360.0
    return d


def move_towards_angle(current: float, target: float, max_delta: float) -> float:
    """Unity ``Mathf.MoveTowardsAngle`` (a negative ``max_delta`` moves *away*, never ending)."""
    delta = _delta_angle(current, target)
    if -max_delta < delta < max_delta:
        return target
    target = current + delta
    if abs(target - current) <= max_delta:
        return target
    return current + math.copysign(1.0, target - current) * max_delta


@dataclass
class StepResult:
    """What happened during one :meth:`RoverDynamics.step` call (one frame)."""

    distance: float = 0.0  #: path length driven, m
    collisions: int = 0  #: rejected substep moves (wall/obstacle contacts)
    collision_started: bool = False  #: a contact began in this frame (was free before)
    fixed_turn_finished: bool = False


@dataclass
class _FixedTurn:
    target_yaw: float  # telemetry yaw, degrees
    rate: float  # deg/s; may be negative (moves away forever, as Unity)


class RoverDynamics:
    """Planar rigid-body rover with bicycle steering, speed caps, collisions and attitude springs.

    Observation (attributes): ``x``, ``y`` (m, world frame), ``yaw`` (deg CCW from +x, 0..360),
    ``v`` (signed m/s), ``pitch``, ``roll`` (signed deg, pitch>0 nose down, roll>0 right side
    up), ``frozen`` (kinematic pickup), ``fixed_turn_active``.

    Action (:meth:`step`): ``throttle`` (unitless, not clamped, negative = reverse), ``brake``
    (unitless, not clamped, >= 0 expected), ``steer`` (deg, + = left/CCW, clamped to +-15),
    ``dt`` (s, one rendered frame; integrated in ``FIXED_DT`` substeps).
    """

    # --- Unity / prefab constants -------------------------------------------------------
    FIXED_DT = 0.02  #: s, Unity fixed timestep (ProjectSettings/TimeManager)
    MAX_SPEED = 5.0  #: m/s, moveSpeed (throttle >= 0)
    MAX_REVERSE_SPEED = 2.0  #: m/s, maxReverseSpeed (throttle < 0, forward or backward)
    MAX_STEER = 15.0  #: deg, maxSteering (input clamp)
    WHEEL_ANGLE_LOW_SPEED = 15.0  #: deg, front wheel angle at full input and v = 0
    WHEEL_ANGLE_HIGH_SPEED = 5.0  #: deg, front wheel angle at full input and v = 5
    WHEELBASE = 0.722  #: m, wheel z +0.386 / -0.336
    TURN_IN_PLACE_RATE = 45.0  #: deg/s at |steer| = 15 (hRotateSpeed)
    TURN_IN_PLACE_MAX_SPEED2 = 0.1  #: m^2/s^2, in-place turning needs v^2 below this
    SPEED_ZERO = 0.01  #: m/s, reported speed is forced to 0 below this
    GRAVITY = 9.81  #: m/s^2

    # --- longitudinal model (fitted to test_dataset/robot_log.csv, see module docstring) ----
    MOTOR_ACCEL = 0.898  #: m/s^2 per unit throttle (4*25 N m / 0.1485 m / 750 kg)
    BRAKE_DECEL = 3.59  #: m/s^2 per unit brake (4*100 N m / 0.1485 m / 750 kg)
    GRIP_ACCEL = 9.81  #: m/s^2, forward friction extremum 1.0 * g: above it the wheels slip
    SLIDE_ACCEL = 4.905  #: m/s^2, forward friction asymptote 0.5 * g (spinning/locked wheels)
    # Fitted by replaying robot_log.csv's commands open-loop (grid search on the speed rms):
    # speed rms 0.016 m/s, max 0.10 m/s over the 283 rows (coasting: -0.32 m/s^2 at 4.9 m/s vs
    # the log's -0.28; throttle 1 from rest 0.87 m/s^2, 0.57 m/s^2 at 5 m/s straight).
    DRAG = 0.06  #: 1/s, speed-proportional loss (wheel damping + tyre losses)
    ROLL_DECEL = 0.025  #: m/s^2, constant rolling resistance (also lets a coasting rover stop)
    MOTOR_SPEED_LOSS = 0.0  #: 1/s per unit |throttle| (extra loss under power; the fit gives 0)
    TURN_DRAG = 0.06  #: extra decel per m/s^2 of lateral acceleration (log: slower gain in turns)

    # --- attitude springs, fitted by replaying robot_log.csv's commands open-loop (grid search
    # on the rms error over all 283 rows): pitch rms 0.31 deg (log p5/p50/p95 while v > 1 m/s:
    # -0.63/+0.32/+1.35; model -0.20/+0.58/+1.23), roll rms 0.58 deg (log -1.20/0.00/+1.61;
    # model -1.47/0.00/+1.46; most of the residual is one bump at t = 12 s the flat model lacks).
    PITCH_PER_ACCEL = 1.5  #: deg nose-down per m/s^2 of longitudinal tyre force / mass
    PITCH_PER_LAT = 0.35  #: deg nose-up per m/s^2 of |lateral acceleration| (log: ~0 deg in turns)
    PITCH_OMEGA = 5.7  #: rad/s natural frequency (log: ~1.1 s period)
    PITCH_ZETA = 0.7  #: damping ratio
    ROLL_PER_LAT = 0.5  #: deg (right side up) per m/s^2 of leftward lateral acceleration
    ROLL_OMEGA = 5.0  #: rad/s
    ROLL_ZETA = 0.6  #: damping ratio

    # --- footprint (rover frame: +forward, +left), from the wheel positions -------------
    FOOTPRINT_FRONT = 0.535  #: m ahead of the origin (front axle 0.386 + wheel radius 0.149)
    FOOTPRINT_REAR = 0.485  #: m behind the origin (rear axle 0.336 + 0.149)
    FOOTPRINT_HALF_WIDTH = 0.475  #: m (track 0.792 / 2 + half a wheel width)
    FOOTPRINT_SPACING = 0.2  #: m, max spacing of the collision sample points
    ROTATION_PUSH = 0.02  #: m, push away from a wall that lets a blocked rotation happen
    MIN_SLIDE = 0.25  #: a blocked move slides along the wall if at least this part of it is tangential
    SLIDE_PUSH = (0.0, 0.01, 0.02)  #: m pushed out along the wall's normal while sliding (depenetration)
    NORMAL_SMOOTH = 0.25  #: m, smoothing of the signed distance field whose gradient is the wall normal
    NORMAL_WINDOW = 2.0  #: m each side of the rover: where that field is computed, on contact

    def __init__(
        self,
        nav: np.ndarray | None = None,
        x: float = 0.0,
        y: float = 0.0,
        yaw: float = 0.0,
        cells_per_m: int = 1,
    ) -> None:
        """``nav``: bool array [row=y, col=x] of ``cells_per_m`` cells per metre, True =
        floor the rover can drive on (None = no walls at all)."""
        self.nav = None if nav is None else np.asarray(nav, dtype=bool)
        self.cells_per_m = cells_per_m
        self.obstacles: list[tuple[float, float, float]] = []  #: solid circles (x, y, radius) m
        self._footprint = self._make_footprint()
        self._footprint_xy = (self._footprint[:, 0].copy(), self._footprint[:, 1].copy())
        # farthest footprint point from the origin, plus a margin for rounding
        self._footprint_reach = float(np.hypot(self._footprint[:, 0], self._footprint[:, 1]).max()) + 0.01
        self._overlap_memo: tuple | None = None
        if self.nav is not None and self.nav.size:
            # Once now, so that SciPy's first-call allocations come with the set-up, not with the
            # first contact mid-run (a long-running simulator's memory stays flat).
            self._normals_near(float(x), float(y))
        self.reset(x, y, yaw)

    # ------------------------------------------------------------------ state
    def reset(self, x: float, y: float, yaw: float) -> None:
        """Put the rover at rest, level, at (x, y) m with heading ``yaw`` degrees."""
        self.x = float(x)
        self.y = float(y)
        self.yaw = float(yaw) % 360.0
        self.v = 0.0
        self.yaw_rate = 0.0  # deg/s, last substep
        self.accel = 0.0  # m/s^2, last substep (actual)
        self.pitch = 0.0
        self.pitch_rate = 0.0
        self.roll = 0.0
        self.roll_rate = 0.0
        self.frozen = False
        self._fixed_turn: _FixedTurn | None = None
        self.in_contact = False
        self.time = 0.0  # s of simulated physics time
        self._accum = 0.0  # s not yet consumed by a FIXED_DT substep

    @property
    def speed(self) -> float:
        """Signed speed as telemetry reports it: 0 when |v| < 0.01 or kinematic."""
        if self.frozen or self._fixed_turn is not None or abs(self.v) < self.SPEED_ZERO:
            return 0.0
        return self.v

    @property
    def pitch_unity(self) -> float:
        """Pitch as ``localEulerAngles.x``, degrees in [0, 360)."""
        return self.pitch % 360.0

    @property
    def roll_unity(self) -> float:
        """Roll as ``localEulerAngles.z``, degrees in [0, 360)."""
        return self.roll % 360.0

    @property
    def fixed_turn_active(self) -> bool:
        return self._fixed_turn is not None

    @property
    def kinematic(self) -> bool:
        return self.frozen or self._fixed_turn is not None

    # ------------------------------------------------------------------ fixed turn
    def start_fixed_turn(self, angle: float, time: float = 0.0) -> bool:
        """Unity ``RoverController.FixedTurn``: rotate by ``angle`` degrees *clockwise*
        (telemetry yaw decreases for angle > 0) in ``time`` s (0 = at 45 deg/s).

        Starts only if the reported speed is 0 and no fixed turn runs; returns whether it
        started. As in Unity a rate of ``angle/time`` < 0 moves away from the target forever.
        Deviation: ``angle == 0`` is a no-op here (Unity would divide 0 by 0 and get NaN).
        """
        if self._fixed_turn is not None or self.frozen or self.speed != 0.0:
            return False
        if angle == 0.0:
            return False
        if time == 0.0:
            time = angle / self.TURN_IN_PLACE_RATE
        rate = angle / time
        self._fixed_turn = _FixedTurn(target_yaw=(self.yaw - angle) % 360.0, rate=rate)
        self.v = 0.0
        return True

    # ------------------------------------------------------------------ collisions
    def _make_footprint(self) -> np.ndarray:
        """Sample points (forward, left) on the footprint rectangle's perimeter + centre line."""
        f, r, w, s = self.FOOTPRINT_FRONT, self.FOOTPRINT_REAR, self.FOOTPRINT_HALF_WIDTH, self.FOOTPRINT_SPACING
        nx = int(math.ceil((f + r) / s)) + 1
        ny = int(math.ceil(2 * w / s)) + 1
        xs = np.linspace(-r, f, nx)
        ys = np.linspace(-w, w, ny)
        pts = [(xx, -w) for xx in xs] + [(xx, w) for xx in xs] + [(xx, 0.0) for xx in xs]
        pts += [(-r, yy) for yy in ys[1:-1]] + [(f, yy) for yy in ys[1:-1]]
        return np.unique(np.array(pts, dtype=float), axis=0)

    def footprint_points(self, x: float | None = None, y: float | None = None, yaw: float | None = None) -> np.ndarray:
        """World (x, y) of the footprint sample points for a pose (default: current)."""
        x = self.x if x is None else x
        y = self.y if y is None else y
        yaw = self.yaw if yaw is None else yaw
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        fx, fy = self._footprint_xy
        out = np.empty((len(fx), 2))
        out[:, 0] = x + c * fx - s * fy
        out[:, 1] = y + s * fx + c * fy
        return out

    def _blocked(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Footprint sample points for a pose and which of them are in blocked space."""
        pts = self.footprint_points(x, y, yaw)
        px, py = pts[:, 0], pts[:, 1]
        if self.nav is not None:
            h, w = self.nav.shape
            col = np.floor(px * self.cells_per_m).astype(int)
            row = np.floor(py * self.cells_per_m).astype(int)
            inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
            if inside.all():
                blocked = ~self.nav[row, col]
            else:
                blocked = ~inside
                blocked[inside] |= ~self.nav[row[inside], col[inside]]
        else:
            blocked = np.zeros(len(pts), dtype=bool)
        reach = self._footprint_reach
        for ox, oy, orad in self.obstacles:
            # no footprint point can be within orad of an obstacle this far away
            if abs(ox - x) > reach + orad or abs(oy - y) > reach + orad:
                continue
            blocked |= (px - ox) ** 2 + (py - oy) ** 2 < orad * orad
        return pts, blocked

    def overlap(self, x: float, y: float, yaw: float) -> int:
        """Number of footprint sample points inside blocked space for a pose."""
        key = (x, y, yaw, self.cells_per_m, tuple(self.obstacles))
        if self._overlap_memo is not None and self._overlap_memo[0] == key and self._overlap_memo[1] is self.nav:
            return self._overlap_memo[2]  # a substep asks again for the pose the last one took
        n = int(self._blocked(x, y, yaw)[1].sum())
        self._overlap_memo = (key, self.nav, n)
        return n

    def _blocked_centroid(self, x: float, y: float, yaw: float) -> tuple[float, float] | None:
        pts, blocked = self._blocked(x, y, yaw)
        if not blocked.any():
            return None
        c = pts[blocked].mean(axis=0)
        return float(c[0]), float(c[1])

    def _normals_near(self, x: float, y: float) -> tuple[int, int, np.ndarray, np.ndarray]:
        """The wall normal field in a window of ``NORMAL_WINDOW`` m around (x, y): the gradient
        of the floor's signed distance (m; > 0 on the floor) smoothed by ``NORMAL_SMOOTH``, which
        points out of the walls into the floor. Computed on the window alone (a few hundred
        microseconds, on contact only, nothing kept): the distance to a wall farther
        than the window is cut short, but at the contact the nearest wall is the one touched.
        Returns (row0, col0, gx, gy) with the window's first row and column in ``nav`` cells."""
        n = int(self.NORMAL_WINDOW * self.cells_per_m)
        h, w = self.nav.shape
        r0 = min(max(int(y * self.cells_per_m) - n, 0), max(h - 2 * n, 0))
        c0 = min(max(int(x * self.cells_per_m) - n, 0), max(w - 2 * n, 0))
        win = self.nav[r0:r0 + 2 * n + 4, c0:c0 + 2 * n + 4]
        inside = ndimage.distance_transform_edt(win) if win.any() else np.zeros(win.shape)
        outside = ndimage.distance_transform_edt(~win) if not win.all() else np.zeros(win.shape)
        sdf = ndimage.gaussian_filter(((inside - outside) / self.cells_per_m).astype(np.float32),
                                      self.NORMAL_SMOOTH * self.cells_per_m)
        gy, gx = np.gradient(sdf)
        return r0, c0, gx, gy

    def wall_normal(self, x: float, y: float, yaw: float) -> tuple[float, float] | None:
        """Unit normal (pointing into the floor) of the walls the footprint touches at a pose,
        or None when it touches nothing on the floor map (obstacles only, or no contact)."""
        if self.nav is None:
            return None
        pts, blocked = self._blocked(x, y, yaw)
        if not blocked.any():
            return None
        r0, c0, gx, gy = self._normals_near(x, y)
        h, w = gx.shape
        col = np.clip(np.floor(pts[blocked, 0] * self.cells_per_m).astype(int) - c0, 0, w - 1)
        row = np.clip(np.floor(pts[blocked, 1] * self.cells_per_m).astype(int) - r0, 0, h - 1)
        nx, ny = float(gx[row, col].sum()), float(gy[row, col].sum())
        n = math.hypot(nx, ny)
        if n < 1e-9:
            return None
        return nx / n, ny / n

    def _slide(self, new_x: float, new_y: float, new_yaw: float,
               old_ov: int) -> tuple[float, float, float] | None:
        """Where a blocked move slides to along the wall, or None.

        Tries the move's part along the touched wall's tangent (``wall_normal``), pushed out
        along the normal by ``SLIDE_PUSH`` where needed, then the x-only and y-only parts (the
        tangent of axis-aligned cell walls). Returns (x, y, kept fraction of the speed): the
        longest free one that keeps at least ``MIN_SLIDE`` of the move; a head-on contact
        keeps nothing and stops the rover.
        """
        dx, dy = new_x - self.x, new_y - self.y
        full = math.hypot(dx, dy)
        if full < 1e-12:
            return None
        best = None
        normal = self.wall_normal(new_x, new_y, new_yaw)
        if normal is not None:
            nx, ny = normal
            into = dx * nx + dy * ny
            if into < 0.0:
                tx, ty = dx - into * nx, dy - into * ny
                part = math.hypot(tx, ty)
                if part / full >= self.MIN_SLIDE:
                    for push in self.SLIDE_PUSH:
                        cx, cy = self.x + tx + push * nx, self.y + ty + push * ny
                        if self.overlap(cx, cy, new_yaw) <= old_ov:
                            best = (cx, cy, part)
                            break
        for cx, cy, part in ((new_x, self.y, abs(dx)), (self.x, new_y, abs(dy))):
            if part / full >= self.MIN_SLIDE and (best is None or part > best[2]) \
                    and self.overlap(cx, cy, new_yaw) <= old_ov:
                best = (cx, cy, part)
        if best is None:
            return None
        return best[0], best[1], best[2] / full

    def _fit_rotation(self, new_yaw: float, old_ov: int) -> tuple[float, float] | None:
        """Position at which the rotation to ``new_yaw`` is accepted, or None (deterministic)."""
        if self.overlap(self.x, self.y, new_yaw) <= old_ov:
            return self.x, self.y
        c = self._blocked_centroid(self.x, self.y, new_yaw)
        if c is None:  # pragma: no cover - overlap > 0 implies blocked points
            return None
        dx, dy = self.x - c[0], self.y - c[1]
        n = math.hypot(dx, dy)
        if n < 1e-9:
            return None
        for push in (self.ROTATION_PUSH, 2 * self.ROTATION_PUSH):
            px, py = self.x + push * dx / n, self.y + push * dy / n
            if self.overlap(px, py, new_yaw) <= old_ov:
                return px, py
        return None

    # ------------------------------------------------------------------ physics
    def wheel_angle(self, steer: float, throttle: float) -> float:
        """Front wheel angle in degrees (+ = left) for a steering input and the current speed."""
        inp = max(-self.MAX_STEER, min(self.MAX_STEER, steer)) / self.MAX_STEER
        t = min(1.0, max(0.0, 1.0 - self.speed / self.MAX_SPEED))
        ang = (self.WHEEL_ANGLE_HIGH_SPEED + (self.WHEEL_ANGLE_LOW_SPEED - self.WHEEL_ANGLE_HIGH_SPEED) * t) * inp
        return 2.0 * ang if throttle < 0 else ang

    def _limited(self, demand: float) -> float:
        """Tyre grip limit: above mu*g the wheels spin/lock and only sliding friction remains."""
        return demand if abs(demand) <= self.GRIP_ACCEL else math.copysign(self.SLIDE_ACCEL, demand)

    def _substep(self, throttle: float, brake: float, steer: float, dt: float, res: StepResult) -> None:
        if self.frozen:
            self.v = 0.0
            self.accel = 0.0
            self.yaw_rate = 0.0
            return
        if self._fixed_turn is not None:
            ft = self._fixed_turn
            new = move_towards_angle(self.yaw, ft.target_yaw, ft.rate * dt)
            self.yaw_rate = _delta_angle(self.yaw, new) / dt
            self.yaw = new % 360.0
            self.v = 0.0
            if new == ft.target_yaw:
                self._fixed_turn = None
                res.fixed_turn_finished = True
            self._attitude(0.0, 0.0, dt)
            return

        steer = max(-self.MAX_STEER, min(self.MAX_STEER, steer))
        # speed cap at the start of FixedUpdate (before this step's forces are integrated)
        max_speed = self.MAX_SPEED if throttle >= 0 else self.MAX_REVERSE_SPEED
        if abs(self.v) > max_speed:
            self.v = math.copysign(max_speed, self.v)

        in_place = steer != 0.0 and throttle == 0.0 and brake == 0.0 and self.v * self.v < self.TURN_IN_PLACE_MAX_SPEED2
        v0 = self.v
        lat = abs(v0 * math.radians(self.yaw_rate))
        drive = self._limited(self.MOTOR_ACCEL * throttle)
        resist = self.DRAG * v0 + self.MOTOR_SPEED_LOSS * abs(throttle) * v0 + self.TURN_DRAG * lat * math.copysign(1.0, v0)
        if v0 != 0.0:
            resist += math.copysign(self.ROLL_DECEL, v0)
        v_trial = v0 + (drive - resist) * dt
        if v0 != 0.0 and v_trial * v0 < 0.0 and drive == 0.0:
            v_trial = 0.0  # resistances stop the rover, never reverse it
        braking = self._limited(self.BRAKE_DECEL * max(0.0, brake)) * dt
        if braking > 0.0:
            v_trial = 0.0 if abs(v_trial) <= braking else v_trial - math.copysign(braking, v_trial)
        if abs(v_trial) < 1e-6:
            v_trial = 0.0

        if in_place:
            yaw_rate = steer / self.MAX_STEER * self.TURN_IN_PLACE_RATE
        else:
            yaw_rate = math.degrees(v_trial * math.tan(math.radians(self.wheel_angle(steer, throttle))) / self.WHEELBASE)

        new_yaw = (self.yaw + yaw_rate * dt) % 360.0
        mid = math.radians(self.yaw + 0.5 * yaw_rate * dt)
        new_x = self.x + v_trial * math.cos(mid) * dt
        new_y = self.y + v_trial * math.sin(mid) * dt

        moved = v_trial != 0.0 or yaw_rate != 0.0
        if moved and (self.nav is not None or self.obstacles):
            old_ov = self.overlap(self.x, self.y, self.yaw)
            if self.overlap(new_x, new_y, new_yaw) > old_ov:
                res.collisions += 1
                if not self.in_contact:
                    res.collision_started = True
                self.in_contact = True
                slide = self._slide(new_x, new_y, new_yaw, old_ov)
                if slide is not None:
                    # Oblique contact: the body keeps the part of its motion along the
                    # wall, as PhysX resolves a contact along its normal; the wheels keep
                    # their speed (friction aside), so the rover works its way along.
                    new_x, new_y, _ = slide
                else:
                    # Blocked: the translation is not taken (v -> 0). The rotation alone is
                    # kept if it fits, or if it fits after a small push away from the touched
                    # cells (PhysX depenetration lets a rover scrape round while turning).
                    rot = self._fit_rotation(new_yaw, old_ov) if yaw_rate != 0.0 else None
                    if rot is not None:
                        new_x, new_y = rot
                    else:
                        new_x, new_y, new_yaw = self.x, self.y, self.yaw
                        yaw_rate = 0.0
                    v_trial = 0.0
            else:
                self.in_contact = False
        res.distance += math.hypot(new_x - self.x, new_y - self.y)
        self.accel = (v_trial - v0) / dt
        self.x, self.y, self.yaw, self.v, self.yaw_rate = new_x, new_y, new_yaw, v_trial, yaw_rate
        # longitudinal tyre force / mass (includes the part the speed cap throws away)
        long_force = drive - (self.DRAG + self.MOTOR_SPEED_LOSS * abs(throttle)) * v0
        if braking > 0.0 and v0 != 0.0:
            long_force -= math.copysign(braking / dt, v0)
        if self.in_contact:
            long_force = 0.0
        self._attitude(long_force, v_trial * math.radians(yaw_rate), dt)

    def _attitude(self, long_accel: float, lat_accel: float, dt: float) -> None:
        """Damped springs for pitch (deg, nose down +) and roll (deg, right side up +)."""
        p_target = self.PITCH_PER_ACCEL * long_accel - self.PITCH_PER_LAT * abs(lat_accel)
        r_target = self.ROLL_PER_LAT * lat_accel
        w, z = self.PITCH_OMEGA, self.PITCH_ZETA
        self.pitch_rate += (w * w * (p_target - self.pitch) - 2 * z * w * self.pitch_rate) * dt
        self.pitch += self.pitch_rate * dt
        w, z = self.ROLL_OMEGA, self.ROLL_ZETA
        self.roll_rate += (w * w * (r_target - self.roll) - 2 * z * w * self.roll_rate) * dt
        self.roll += self.roll_rate * dt
        if abs(self.pitch) < 1e-7 and abs(self.pitch_rate) < 1e-7:
            self.pitch = self.pitch_rate = 0.0
        if abs(self.roll) < 1e-7 and abs(self.roll_rate) < 1e-7:
            self.roll = self.roll_rate = 0.0

    def step(self, throttle: float, brake: float, steer: float, dt: float) -> StepResult:
        """Advance ``dt`` seconds with sticky inputs, in ``FIXED_DT`` substeps.

        Substeps are taken on a fixed 0.02 s grid like Unity: a frame of 1/30 s runs one or
        two physics steps depending on the accumulated time.
        """
        res = StepResult()
        if not all(math.isfinite(v) for v in (throttle, brake, steer)):
            raise ValueError("non-finite rover input")
        self._accum += dt
        while self._accum >= self.FIXED_DT - 1e-9:
            self._accum -= self.FIXED_DT
            self._substep(float(throttle), float(brake), float(steer), self.FIXED_DT, res)
            self.time += self.FIXED_DT
        return res
