"""Terrain traps: where the rover, on floor with room for its body, cannot do what Unity lets it.

In Unity the rover turns in place wherever its body has room, backs out of whatever it drove
into, and a wheel that brushes a rock face rides along it. This audit samples poses on the
collision floor of a world (``RoverSim``'s: the floor the camera shows) and tries, with the
simulator's own dynamics:

* **turn**: from a pose whose turning disc (the footprint's reach plus ``ROOM_MARGIN``) is all
  floor, a turn in place (steer +15, then -15, throttle 0) for ``TURN_SECONDS``: blocked when
  neither direction turns ``TURN_MIN_DEG``.
* **back out**: from the same pose, drive straight ahead (throttle 1) into whatever is there;
  after the contact, reverse (throttle -1) for ``REVERSE_SECONDS``: blocked when the rover
  moves less than ``REVERSE_MIN_M`` (the way back is where it came from).
* **graze**: from a pose near a wall, head ``GRAZE_DEG`` into the wall (its normal from the floor's
  distance field) and drive at throttle 0.5: caught when the rover, once in contact, stops dead
  (moves less than ``GRAZE_MIN_M`` in ``GRAZE_SECONDS``) instead of riding along the wall.
* **pickup room**: every spawn point: whether the poses from which the rover can pick its
  sample up (origin within reach of the sample) include one with room to turn.

Each failure is classified by what blocks it (the nearest blocked cell around the footprint):
``boulder``, ``spawn channel`` (floor carved to reach a spawn point), or ``wall``.

Usage::

    python -m roversim.audit                       # the default world
    python -m roversim.audit --world ../shared/udacity/calibration_images/map_bw.png \\
        --spawn-points ../shared/udacity/spawn_points.json --mirror --poses 400
    python -m roversim.audit --generate 777 4242 --out audit.json

Frames and units: world metres (1 map cell = 1 m), yaw degrees CCW from +x.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from .simulator import RoverSim, build_world
from .world import World

log = logging.getLogger("roversim.audit")


@dataclass
class Failure:
    """One pose at which the rover could not do what it tried (``kind``), and what blocked it."""

    kind: str  # turn | back out | graze | pickup room
    x: float
    y: float
    yaw: float
    blocker: str  # boulder | spawn channel | wall | none
    blocker_xy: tuple[float, float] | None = None
    start: tuple[float, float, float] | None = None  # the sampled pose the manoeuvre began at


@dataclass
class AuditResult:
    """Counts per test, and every failure."""

    world: str
    poses: int = 0
    graze_poses: int = 0
    turn_blocked: int = 0
    back_out_blocked: int = 0
    back_out_tried: int = 0
    graze_caught: int = 0
    graze_tried: int = 0
    spawn_points: int = 0
    pickup_without_room: int = 0
    failures: list[Failure] = field(default_factory=list)

    def shares(self) -> dict[str, float]:
        """Blocked shares in % of the poses tried."""
        def pct(a: int, b: int) -> float:
            return round(100.0 * a / b, 2) if b else 0.0

        return {"turn": pct(self.turn_blocked, self.poses),
                "back_out": pct(self.back_out_blocked, self.back_out_tried),
                "graze": pct(self.graze_caught, self.graze_tried),
                "pickup_room": pct(self.pickup_without_room, self.spawn_points)}

    def blockers(self) -> dict[str, dict[str, int]]:
        """Failures per kind and blocker."""
        out: dict[str, dict[str, int]] = {}
        for f in self.failures:
            out.setdefault(f.kind, {}).setdefault(f.blocker, 0)
            out[f.kind][f.blocker] += 1
        return out


class TerrainAudit:
    """The audit of one world (see the module docstring)."""

    FPS = 30.0
    ROOM_MARGIN = 0.10  #: m beyond the footprint's reach that counts as room to turn
    TURN_SECONDS = 1.0
    TURN_MIN_DEG = 20.0  #: of the 45 deg a free turn in place makes in 1 s
    DRIVE_SECONDS = 6.0  #: at most, straight ahead until a contact
    REVERSE_SECONDS = 1.5
    REVERSE_MIN_M = 0.2
    GRAZE_DEG = 20.0  #: heading into the wall, aimed
    GRAZE_MAX_DEG = 30.0  #: into the wall met at the contact, at most, for a brush
    GRAZE_SECONDS = 3.0
    GRAZE_MIN_M = 0.5
    NEAR_WALL_M = 0.6  #: graze poses: room disc within this much of touching

    def __init__(self, world: World, seed: int = 0) -> None:
        self.world = world
        self.sim = RoverSim(world, fps=self.FPS, n_samples=0, renderer=False)
        self.dyn = self.sim.dynamics
        self.dt = 1.0 / self.FPS
        self.fine = self.dyn.cells_per_m
        floor = self.dyn.nav
        # distance (m) of each floor cell to the nearest blocked cell, and that cell
        self.clear, nearest = ndimage.distance_transform_edt(floor, return_indices=True)
        self.clear = self.clear / self.fine
        self.nearest = nearest
        self.reach = self.dyn._footprint_reach + self.ROOM_MARGIN
        self.rng = np.random.default_rng(seed)
        self._spawn_disc, self._spawn_channel = self._spawn_zones(self._spawn_carving())
        # the walls' normal, pointing into the floor: the gradient of the floor's smoothed
        # signed distance field (its own, so that the audit measures any dynamics alike)
        outside = ndimage.distance_transform_edt(~floor) / self.fine
        sdf = ndimage.gaussian_filter((self.clear - outside).astype(np.float32), 0.3 * self.fine)
        self._grad_y, self._grad_x = np.gradient(sdf)

    # ------------------------------------------------------------------ classification
    def _spawn_carving(self) -> np.ndarray:
        """The floor that only the spawn points' clearing made (discs and channels)."""
        from .camera import Renderer

        args = (self.fine, Renderer.OUTLINE_SMOOTH, Renderer.FLOOR_GROW)
        with_spawns = self.world.fine_floor(*args, Renderer.SPAWN_CLEAR,
                                            getattr(Renderer, "SPAWN_TURN_ROOM", 0.0))[0]
        without = self.world.fine_floor(*args, 0.0)[0]
        return self.dyn.nav & with_spawns & ~without

    def _spawn_zones(self, carved: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Floor cut for the spawn points: the discs round them, and the channels beyond."""
        from .camera import Renderer

        s = self.world.SIZE * self.fine
        centres = np.zeros((s, s), bool)
        for sx, sy in self.world.spawn_points:
            r, c = int(sy * self.fine), int(sx * self.fine)
            if 0 <= r < s and 0 <= c < s:
                centres[r, c] = True
        near = ndimage.distance_transform_edt(~centres) / self.fine <= Renderer.SPAWN_CLEAR + 0.3
        return carved & near, carved & ~near

    def classify(self, x: float, y: float) -> tuple[str, tuple[float, float] | None]:
        """What blocks the rover at (x, y): the nearest blocked cell, and what it is."""
        r, c = int(y * self.fine), int(x * self.fine)
        h, w = self.dyn.nav.shape
        if not (0 <= r < h and 0 <= c < w):
            return "map edge", None
        if not self.dyn.nav[r, c]:
            br, bc = r, c
        else:
            br, bc = int(self.nearest[0][r, c]), int(self.nearest[1][r, c])
        bx, by = (bc + 0.5) / self.fine, (br + 0.5) / self.fine
        if self.world.boulders[min(int(by), 199), min(int(bx), 199)]:
            return "boulder", (bx, by)
        # a blocked cell next to floor that only the spawn clearing made
        window = (slice(max(br - 2, 0), br + 3), slice(max(bc - 2, 0), bc + 3))
        if self._spawn_channel[window].any():
            return "spawn channel", (bx, by)
        if self._spawn_disc[window].any():
            return "spawn disc", (bx, by)
        return "wall", (bx, by)

    # ------------------------------------------------------------------ manoeuvres
    def _run(self, throttle: float, brake: float, steer: float, seconds: float,
             until_contact: bool = False) -> tuple[float, float, bool]:
        """Drive; returns (distance moved, |yaw turned| deg, whether a contact happened)."""
        d = self.dyn
        x0, y0 = d.x, d.y
        turned = 0.0
        contact = False
        for _ in range(int(round(seconds * self.FPS))):
            yaw0 = d.yaw
            res = d.step(throttle, brake, steer, self.dt)
            turned += abs((d.yaw - yaw0 + 180.0) % 360.0 - 180.0)
            contact |= res.collisions > 0
            if until_contact and contact:
                break
        return math.hypot(d.x - x0, d.y - y0), turned, contact

    def _contact_point(self) -> tuple[float, float]:
        """The centroid of the footprint points touching blocked cells (or the origin)."""
        pts, blocked = self.dyn._blocked(self.dyn.x, self.dyn.y, self.dyn.yaw)
        if blocked.any():
            c = pts[blocked].mean(axis=0)
            return float(c[0]), float(c[1])
        ahead = math.radians(self.dyn.yaw)
        return (self.dyn.x + 0.6 * math.cos(ahead), self.dyn.y + 0.6 * math.sin(ahead))

    def turn_test(self, x: float, y: float, yaw: float) -> Failure | None:
        for steer in (15.0, -15.0):
            self.dyn.reset(x, y, yaw)
            _, turned, _ = self._run(0.0, 0.0, steer, self.TURN_SECONDS)
            if turned >= self.TURN_MIN_DEG:
                return None
        blocker, where = self.classify(*self._contact_point())
        return Failure("turn", x, y, yaw, blocker, where)

    def back_out_test(self, x: float, y: float, yaw: float) -> tuple[bool, Failure | None]:
        """(tried: whether a contact was reached, the failure if it could not back out)."""
        self.dyn.reset(x, y, yaw)
        _, _, contact = self._run(1.0, 0.0, 0.0, self.DRIVE_SECONDS, until_contact=True)
        if not contact:
            return False, None
        # stop against it (or after sliding along it), as an autopilot would, then reverse
        for _ in range(int(3 * self.FPS)):
            if abs(self.dyn.v) < 0.01:
                break
            self.dyn.step(0.0, 10.0, 0.0, self.dt)
        cx, cy, cyaw = self.dyn.x, self.dyn.y, self.dyn.yaw
        moved, _, _ = self._run(-1.0, 0.0, 0.0, self.REVERSE_SECONDS)
        if moved >= self.REVERSE_MIN_M:
            return True, None
        self.dyn.reset(cx, cy, cyaw)
        blocker, where = self.classify(*self._contact_point())
        return True, Failure("back out", cx, cy, cyaw, blocker, where, (x, y, yaw))

    def graze_test(self, x: float, y: float) -> tuple[bool, Failure | None]:
        """Head ``GRAZE_DEG`` into the nearest wall and drive; (tried, failure if caught)."""
        r, c = int(y * self.fine), int(x * self.fine)
        # towards the wall: against the clearance's gradient
        normal = math.degrees(math.atan2(-self._grad_y[r, c], -self._grad_x[r, c]))
        side = 1.0 if self.rng.random() < 0.5 else -1.0
        yaw = (normal + side * (90.0 - self.GRAZE_DEG)) % 360.0
        self.dyn.reset(x, y, yaw)
        moved, _, contact = self._run(0.5, 0.0, 0.0, self.GRAZE_SECONDS, until_contact=True)
        if not contact:
            return False, None
        cx, cy, cyaw = self.dyn.x, self.dyn.y, self.dyn.yaw
        # Only a brush counts: the heading within GRAZE_MAX_DEG of the wall met (its normal
        # where the footprint touches it); a steeper contact may stop the rover, as in Unity.
        normal = self._touched_normal(cx + 0.05 * math.cos(math.radians(cyaw)),
                                      cy + 0.05 * math.sin(math.radians(cyaw)), cyaw)
        if normal is None:
            return False, None
        into = -(math.cos(math.radians(cyaw)) * normal[0] + math.sin(math.radians(cyaw)) * normal[1])
        if math.degrees(math.asin(max(-1.0, min(1.0, into)))) > self.GRAZE_MAX_DEG:
            return False, None
        after, _, _ = self._run(0.5, 0.0, 0.0, self.GRAZE_SECONDS)
        if after >= self.GRAZE_MIN_M:
            return True, None
        self.dyn.reset(cx, cy, cyaw)
        blocker, where = self.classify(*self._contact_point())
        return True, Failure("graze", cx, cy, cyaw, blocker, where, (x, y, yaw))

    def _touched_normal(self, x: float, y: float, yaw: float) -> tuple[float, float] | None:
        """The mean wall normal where the footprint at this pose lies in blocked cells."""
        pts, blocked = self.dyn._blocked(x, y, yaw)
        if not blocked.any():
            return None
        h, w = self.dyn.nav.shape
        col = np.clip((pts[blocked, 0] * self.fine).astype(int), 0, w - 1)
        row = np.clip((pts[blocked, 1] * self.fine).astype(int), 0, h - 1)
        nx, ny = float(self._grad_x[row, col].sum()), float(self._grad_y[row, col].sum())
        n = math.hypot(nx, ny)
        return None if n < 1e-9 else (nx / n, ny / n)

    def pickup_room(self) -> list[Failure]:
        """Spawn points from which no pickup pose has room to turn."""
        out = []
        reach = RoverSim.NEAR_OFFSET + RoverSim.NEAR_RADIUS  # origin within this of the sample
        for sx, sy in self.world.spawn_points:
            r0, r1 = int((sy - reach) * self.fine), int((sy + reach) * self.fine) + 1
            c0, c1 = int((sx - reach) * self.fine), int((sx + reach) * self.fine) + 1
            r0, c0 = max(r0, 0), max(c0, 0)
            window = self.clear[r0:r1, c0:c1]
            rows, cols = np.mgrid[r0:r0 + window.shape[0], c0:c0 + window.shape[1]]
            dist = np.hypot((cols + 0.5) / self.fine - sx, (rows + 0.5) / self.fine - sy)
            if not ((window >= self.reach) & (dist <= reach)).any():
                blocker, where = self.classify(float(sx), float(sy))
                out.append(Failure("pickup room", float(sx), float(sy), 0.0, blocker, where))
        return out

    # ------------------------------------------------------------------ the audit
    def sample(self, n: int, near_wall: bool = False) -> np.ndarray:
        """``n`` positions (x, y) with room to turn (near a wall: within ``NEAR_WALL_M``)."""
        ok = self.clear >= self.reach
        if near_wall:
            ok &= self.clear < self.reach + self.NEAR_WALL_M
        rows, cols = np.nonzero(ok)
        if len(rows) == 0:
            return np.zeros((0, 2))
        pick = self.rng.choice(len(rows), size=min(n, len(rows)), replace=False)
        jitter = self.rng.random((len(pick), 2))
        return np.stack([(cols[pick] + jitter[:, 0]) / self.fine,
                         (rows[pick] + jitter[:, 1]) / self.fine], axis=1)

    def run(self, poses: int = 300) -> AuditResult:
        result = AuditResult(world=self.world.name)
        for x, y in self.sample(poses):
            yaw = float(self.rng.uniform(0.0, 360.0))
            result.poses += 1
            failure = self.turn_test(x, y, yaw)
            if failure is not None:
                result.turn_blocked += 1
                result.failures.append(failure)
            tried, failure = self.back_out_test(x, y, yaw)
            result.back_out_tried += tried
            if failure is not None:
                result.back_out_blocked += 1
                result.failures.append(failure)
        for x, y in self.sample(poses, near_wall=True):
            result.graze_poses += 1
            tried, failure = self.graze_test(x, y)
            result.graze_tried += tried
            if failure is not None:
                result.graze_caught += 1
                result.failures.append(failure)
        spawn_failures = self.pickup_room()
        result.spawn_points = len(self.world.spawn_points)
        result.pickup_without_room = len(spawn_failures)
        result.failures += spawn_failures
        return result


def variants(world: World, mirror: bool, transpose: bool) -> list[World]:
    """The world, and its left-right mirror and/or transpose (x <-> y)."""
    out = [world]
    if mirror:
        out.append(World(nav=world.nav[:, ::-1], height=world.height[:, ::-1],
                         spawn_points=np.stack([World.SIZE - world.spawn_points[:, 0],
                                                world.spawn_points[:, 1]], axis=1),
                         start_pos=(World.SIZE - world.start_pos[0], world.start_pos[1]),
                         start_yaw=world.start_yaw, boulders=world.boulders[:, ::-1],
                         name=f"{world.name} (mirrored)"))
    if transpose:
        out.append(World(nav=world.nav.T, height=world.height.T,
                         spawn_points=world.spawn_points[:, ::-1].copy(),
                         start_pos=(world.start_pos[1], world.start_pos[0]),
                         start_yaw=world.start_yaw, boulders=world.boulders.T,
                         name=f"{world.name} (transposed)"))
    return out


def report_lines(result: AuditResult) -> list[str]:
    s = result.shares()
    lines = [f"{result.world}: {result.poses} poses with room to turn, {result.graze_poses} near a wall",
             f"  turn in place blocked   {result.turn_blocked:4d} / {result.poses:<4d} ({s['turn']:.2f} %)",
             f"  back out blocked        {result.back_out_blocked:4d} / {result.back_out_tried:<4d} "
             f"({s['back_out']:.2f} %)",
             f"  caught grazing a wall   {result.graze_caught:4d} / {result.graze_tried:<4d} ({s['graze']:.2f} %)",
             f"  spawn points without turning room at pickup {result.pickup_without_room} / "
             f"{result.spawn_points}"]
    for kind, counts in result.blockers().items():
        lines.append(f"  {kind}: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    for f in result.failures[:8]:
        lines.append(f"    {f.kind} at ({f.x:.2f}, {f.y:.2f}) yaw {f.yaw:.0f}: {f.blocker}"
                     + (f" at ({f.blocker_xy[0]:.2f}, {f.blocker_xy[1]:.2f})" if f.blocker_xy else ""))
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m roversim.audit", description=__doc__.split("\n")[0])
    p.add_argument("--world", type=Path, default=None, help="a map_bw.png (default: the default world)")
    p.add_argument("--spawn-points", type=Path, default=None, help="[[x, y], ...] for --world")
    p.add_argument("--generate", type=int, nargs="+", default=[], metavar="N",
                   help="also audit World.generate(N) for each N")
    p.add_argument("--mirror", action="store_true", help="also audit each world mirrored left-right")
    p.add_argument("--transpose", action="store_true", help="also audit each world transposed (x <-> y)")
    p.add_argument("--poses", type=int, default=300, help="poses per test and world (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the pose sampling (default %(default)s)")
    p.add_argument("--out", type=Path, default=None, help="write the results (with every failure) as JSON")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(name)s: %(message)s")
    worlds = []
    if args.world is not None or not args.generate:
        worlds.append(build_world(args.world, args.spawn_points))
    worlds += [World.generate(n) for n in args.generate]
    results = []
    for base in worlds:
        for world in variants(base, args.mirror, args.transpose):
            log.info("auditing %s", world.name)
            result = TerrainAudit(world, seed=args.seed).run(args.poses)
            results.append(result)
            print("\n".join(report_lines(result)), flush=True)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps([{**asdict(r), "shares": r.shares(), "blockers": r.blockers()}
                                        for r in results], indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
