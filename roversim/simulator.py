"""``RoverSim``: the Udacity rover simulator's game logic, one rendered frame per ``step``.

Gymnasium classic-control style (cf. ``cartpole.py``): constants at the top, ``reset`` /
``step`` / ``render`` / ``close``, no hidden globals. The wire protocol lives in
:mod:`roversim.wire`, the physics in :mod:`roversim.dynamics`, the socket client in
:mod:`roversim.client`.

Observation: the ``telemetry`` dict exactly as Unity sends it (:data:`roversim.wire.TELEMETRY_KEYS`,
all values strings; see ``../shared/docs/unity-simulator.md`` section 1), plus an ``info``
dict with ground truth (metres, m/s, degrees, seconds; world frame 1 px = 1 m,
``map[row=y, col=x]``, yaw CCW from +x).

Action: ``step(throttle, brake, steer)``; ``steer`` in degrees, + = left/CCW (the received
``steering_angle``; Unity stores its negation). Values are sticky like Unity's
``RobotRemoteControl`` (``None`` keeps the previous one); not clamped except steer to +-15.
``pickup()`` and ``fixed_turn(angle, time)`` imitate the ``pickup`` / ``fixed_turn`` events.
"""
from __future__ import annotations

import hashlib
import logging
import math
import os
import pickle
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np

from .dynamics import RoverDynamics
from .wire import Command, telemetry_dict

logger = logging.getLogger(__name__)

__all__ = ["RoverSim", "Sample", "cache_dir"]

T = TypeVar("T")
CACHE_FILES = 8  #: set-up results kept in the cache directory (the newest)


def cache_dir() -> Path | None:
    """Where set-up results are cached between runs (None = no caching).

    ``$ROVERSIM_CACHE`` names the directory; ``0``/``off`` there turns caching off. Default:
    ``$XDG_CACHE_HOME/roversim`` or ``~/.cache/roversim``.
    """
    env = os.environ.get("ROVERSIM_CACHE", "")
    if env.lower() in ("0", "off", "no", "none"):
        return None
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "roversim"


def _source_digest() -> bytes:
    """The code the cached set-up results come from, and the libraries that computed them."""
    import cv2

    h = hashlib.sha256()
    for name in ("camera.py", "raymarch.py", "world.py", "simulator.py"):
        h.update((Path(__file__).with_name(name)).read_bytes())
    h.update(f"{sys.version_info[:2]} {np.__version__} {cv2.__version__}".encode())
    return h.digest()


def _cached(kind: str, key: tuple, build: Callable[[], T]) -> T:
    """``build()``, or its result from an earlier run with the same world, arguments and code.

    The key covers the world's whole content, ``key``, the source of ``camera.py``,
    ``raymarch.py``, ``world.py`` and this file, and the NumPy / OpenCV versions, so a cached result is what
    ``build()`` would return now. Any failure to read or write the cache just builds.
    """
    folder = cache_dir()
    if folder is None:
        return build()
    try:
        h = hashlib.sha256(_source_digest())
        h.update(kind.encode())
        h.update(pickle.dumps(key, protocol=5))
        path = folder / f"{kind}-{h.hexdigest()[:32]}.pickle"
    except Exception as exc:  # e.g. an unpicklable key
        logger.debug("%s not cacheable (%s)", kind, exc)
        return build()
    try:
        with open(path, "rb") as f:
            value = pickle.load(f)
        os.utime(path)  # recently used: kept by the eviction below
        logger.debug("%s loaded from %s", kind, path)
        return value
    except FileNotFoundError:
        pass
    except Exception as exc:  # unreadable or truncated: build it again (and replace it)
        logger.debug("%s cache entry %s not usable (%s); building", kind, path, exc)
    value = build()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{kind}-", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            pickle.dump(value, f, protocol=5)
        os.replace(tmp, path)  # atomic: parallel runs may write the same entry
        old = sorted(folder.glob("*.pickle"), key=lambda p: p.stat().st_mtime, reverse=True)
        for stale in old[CACHE_FILES:]:
            stale.unlink(missing_ok=True)
    except Exception as exc:
        logger.debug("cannot cache %s in %s: %s", kind, folder, exc)
    return value


@dataclass
class Sample:
    """A rock sample: centre ``(x, y)`` m (the spawn point, reported with N2) and diameter m."""

    x: float
    y: float
    diameter: float


class RoverSim:
    """Headless Udacity rover simulator (game logic + dynamics + camera), frame-stepped.

    Timing: one :meth:`step` = one rendered Unity frame of ``1/fps`` s; the physics runs in
    0.02 s substeps inside it. Samples: ``n_samples`` distinct world spawn points in random
    order (the telemetry order), diameters U(0.13, 0.20) m, solid for the rover until picked.

    ``near_sample`` <=> the horizontal distance from the sample centre to the point
    ``NEAR_OFFSET`` m ahead of the rover origin is below ``NEAR_RADIUS + diameter/2`` (Unity:
    ``OverlapCapsule`` radius 0.5 at rover-local (0, 0.215, 0.843) against the sample collider;
    0.565-0.6 m for 0.13-0.20 m samples). Evaluated every frame, not during a pickup.

    Pickup: freezes the rover (kinematic, speed 0) for ``PICKUP_SECONDS`` of simulated time; in
    the first frame at or after that the sample is removed (``sample_count`` - 1,
    ``near_sample`` = 0) and ``picking_up`` reads 0 from the following frame on. A pickup with
    no sample near freezes the rover for good (``info['frozen_forever']``), as the real sim.
    """

    FPS = 30  #: default rendered frames per second
    N_SAMPLES = 6  #: ObjectiveSpawner.spawnCount
    PICKUP_SECONDS = 10.0  #: s of game time, arm phases 1 + 1.5*4 + 3
    CLIMBABLE_STEP = 0.1  #: m; the wheels (radius 0.149 m) roll over terrain lower than this
    NEAR_OFFSET = 0.843  #: m ahead of the rover origin (capsule base, rover-local z)
    NEAR_RADIUS = 0.5  #: m, capsule radius; + sample radius gives the horizontal reach
    SAMPLE_DIAMETER = (0.13, 0.20)  #: m, uniform
    #: info['time_stuck'] counts every frame in which the rover is commanded to move (throttle,
    #: or a turn in place: steer at zero throttle, brake and speed) and neither moves faster than
    #: STUCK_SPEED (m/s) nor turns faster than STUCK_YAW_RATE (deg/s); not while picking up.
    STUCK_SPEED = 0.05
    STUCK_YAW_RATE = 1.0

    def __init__(
        self,
        world: Any = None,
        fps: float = FPS,
        n_samples: int = N_SAMPLES,
        renderer: Any = None,
        renderer_kwargs: dict[str, Any] | None = None,
        locale: str = "en-US",
        separator: str = ";",
    ) -> None:
        """``world``: a :class:`roversim.world.World` (default ``World.default()``).
        ``renderer``: ``None`` = ``roversim.camera.Renderer(world, **renderer_kwargs)`` (its
        set-up and the collision floor are cached between runs, see :func:`cache_dir`); an object
        with ``render``/``render_jpeg``; or ``False`` = no camera (empty ``image``, for fast tests).
        ``locale``/``separator``: telemetry number culture and list separator.
        """
        if world is None:
            from .world import World

            world = World.default()
        self.world = world
        self.fps = float(fps)
        self.dt = 1.0 / self.fps
        self.n_samples = int(n_samples)
        self.locale = locale
        self.separator = separator
        from .camera import Renderer

        if renderer is None:
            # ~0.5 s of set-up (fields over the whole world, textures), cached between runs
            kwargs = dict(renderer_kwargs or {})
            renderer = _cached("renderer", (world, sorted(kwargs.items())), lambda: Renderer(world, **kwargs))
            renderer.world = world  # the caller's object, not the unpickled copy
        self.renderer = renderer or None
        # Collide with the terrain the camera shows (the floor rounded and reaching a little
        # into black cells as in Unity; wall feet lower than a wheel can climb are floor too),
        # not with the 1 m staircase of the ground truth.
        def collision_floor() -> np.ndarray:
            floor, height = Renderer.floor(world)
            return floor | (height <= self.CLIMBABLE_STEP)

        nav = _cached("floor", (world, self.CLIMBABLE_STEP), collision_floor)
        self.dynamics = RoverDynamics(nav, cells_per_m=Renderer.FINE)
        self.np_random = np.random.default_rng()
        self._image_cache: tuple[int, bytes] | None = None
        self._predicted: tuple[tuple, bytes] | None = None  # (render inputs, JPEG), see predict()
        self.predictions = 0  # frames rendered ahead by predict()
        self.predictions_used = 0  # ... whose image was the one the frame needed
        self.samples: list[Sample] = []
        self.reset()

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, yaw: float | None = None) -> tuple[dict[str, str], dict[str, Any]]:
        """Start a new episode: new samples (seeded), the world's start pose, yaw ``yaw`` deg
        (default: the world's start yaw, else uniform random as in autonomous mode)."""
        self.np_random = np.random.default_rng(seed)
        spawn = np.asarray(self.world.spawn_points, dtype=float).reshape(-1, 2)
        n = min(self.n_samples, len(spawn))
        if n < self.n_samples:
            logger.warning("world has only %d spawn points; using %d samples", len(spawn), n)
        idx = self.np_random.choice(len(spawn), size=n, replace=False) if n else np.zeros(0, int)
        diam = self.np_random.uniform(*self.SAMPLE_DIAMETER, size=n)
        self.samples = [Sample(float(spawn[i, 0]), float(spawn[i, 1]), float(d)) for i, d in zip(idx, diam)]
        self.initial_sample_count = n
        if yaw is None:
            yaw = self.world.start_yaw
        if yaw is None:
            yaw = float(self.np_random.uniform(0.0, 360.0))
        x, y = self.world.start_pos
        self.dynamics.reset(x, y, float(yaw))
        # remote command (sticky, RobotRemoteControl) and the inputs the rover applied (echo)
        self.command = (0.0, 0.0, 0.0)  # throttle, brake, steer
        self.applied = (0.0, 0.0, 0.0)
        self.frame = 0
        self.time = 0.0
        self.near = False
        self.picking_up = False
        self._pickup_sample: Sample | None = None
        self._pickup_start = 0.0
        self._pickup_done_pending = False
        self.frozen_forever = False
        self.pickups_requested = 0
        self.samples_collected = 0
        self.collisions = 0
        self.collision_substeps = 0
        self.distance = 0.0
        self.time_stuck = 0.0
        self.warnings: list[str] = []
        self._image_cache = None
        self._predicted = None
        self.predictions = self.predictions_used = 0
        self._update_obstacles()
        self._update_near()
        return self.telemetry(), self.info()

    # ------------------------------------------------------------------ commands
    def apply(self, cmd: Command) -> bool:
        """Act on a parsed event as Unity's handler would; returns whether it gets a telemetry."""
        if cmd.kind == "data":
            if not self.dynamics.fixed_turn_active:  # data is ignored during a fixed turn
                self.command = (cmd.throttle, cmd.brake, cmd.steer)
        elif cmd.kind == "pickup":
            self.pickup()
        elif cmd.kind == "fixed_turn":
            self.fixed_turn(cmd.angle, cmd.time)
        return cmd.replies

    def pickup(self) -> bool:
        """The ``pickup`` event: start picking up the near sample (if not already picking up).

        Returns True if a sample pickup started. Without a near sample the rover is frozen for
        good (Unity's coroutine throws on a null objective), which is logged and flagged.
        """
        self.pickups_requested += 1
        if self.picking_up:
            return False
        self.picking_up = True
        self.dynamics.frozen = True
        self.dynamics.v = 0.0
        self._pickup_start = self.time
        target = self._near_sample() if self.near else None
        if target is None:
            self.frozen_forever = True
            msg = f"pickup at t={self.time:.2f}s with no sample near: the rover is frozen for good (as in Unity)"
            logger.warning(msg)
            self.warnings.append(msg)
            return False
        self._pickup_sample = target
        self._update_obstacles()
        return True

    def fixed_turn(self, angle: float, time: float = 0.0) -> bool:
        """The ``fixed_turn`` event: turn ``angle`` deg clockwise (telemetry yaw decreases) in
        ``time`` s (0 = 45 deg/s); only if the speed is 0, not picking up and not turning."""
        if self.picking_up:
            return False
        return self.dynamics.start_fixed_turn(float(angle), float(time))

    # ------------------------------------------------------------------ stepping
    def step(
        self, throttle: float | None = None, brake: float | None = None, steer: float | None = None
    ) -> tuple[dict[str, str], dict[str, Any]]:
        """Advance one frame (``1/fps`` s) with the given (sticky) command; see the class doc."""
        self.advance(throttle, brake, steer)
        return self.telemetry(), self.info()

    def advance(self, throttle: float | None = None, brake: float | None = None, steer: float | None = None) -> None:
        """:meth:`step` without building the observation (the client builds the telemetry
        once for all the chains of a frame)."""
        if not self.dynamics.fixed_turn_active:
            th, br, st = self.command
            self.command = (
                th if throttle is None else float(throttle),
                br if brake is None else float(brake),
                st if steer is None else float(steer),
            )
        # Update(): pickup coroutine; LateUpdate(): RobotRemoteControl -> Move/Rotate
        if self.picking_up and self._pickup_done_pending:
            self.picking_up = False
            self._pickup_done_pending = False
        if not self.dynamics.kinematic:
            th, br, st = self.command
            self.applied = (th, br, max(-15.0, min(15.0, st)))
        th, br, st = self.applied
        x0, y0, yaw0 = self.dynamics.x, self.dynamics.y, self.dynamics.yaw
        kinematic = self.dynamics.kinematic
        commanded = th != 0.0 or (st != 0.0 and br == 0.0 and self.dynamics.speed ** 2 < 0.1)
        res = self.dynamics.step(th, br, st, self.dt)
        self.frame += 1
        self.time = self.frame * self.dt
        self.distance += res.distance
        self.collisions += int(res.collision_started)
        self.collision_substeps += res.collisions
        if commanded and not kinematic and not self.dynamics.kinematic and not self.picking_up:
            moved = math.hypot(self.dynamics.x - x0, self.dynamics.y - y0)
            turned = abs((self.dynamics.yaw - yaw0 + 180.0) % 360.0 - 180.0)
            if moved < self.STUCK_SPEED * self.dt and turned < self.STUCK_YAW_RATE * self.dt:
                self.time_stuck += self.dt
        if self.picking_up and self._pickup_sample is not None and self.time >= self._pickup_start + self.PICKUP_SECONDS - 1e-9:
            self.samples = [s for s in self.samples if s is not self._pickup_sample]
            self._pickup_sample = None
            self.samples_collected += 1
            self.near = False
            self.dynamics.frozen = False
            self._pickup_done_pending = True  # picking_up reads 0 one frame later
        self._update_obstacles()
        if not self.picking_up:
            self._update_near()
        self._image_cache = None

    # ------------------------------------------------------------------ queries
    def _near_sample(self) -> Sample | None:
        d = self.dynamics
        yaw = math.radians(d.yaw)
        px = d.x + self.NEAR_OFFSET * math.cos(yaw)
        py = d.y + self.NEAR_OFFSET * math.sin(yaw)
        for s in self.samples:  # the first one found, in spawn order
            if s is self._pickup_sample:
                continue
            if math.hypot(s.x - px, s.y - py) < self.NEAR_RADIUS + s.diameter / 2:
                return s
        return None

    def _update_near(self) -> None:
        self.near = self._near_sample() is not None

    def _update_obstacles(self) -> None:
        self.dynamics.obstacles = [(s.x, s.y, s.diameter / 2) for s in self.samples if s is not self._pickup_sample]

    def _render_samples(self) -> list[tuple[float, float, float]]:
        return [(s.x, s.y, s.diameter) for s in self.samples if s is not self._pickup_sample]

    def _render_inputs(self) -> tuple:
        """Everything ``Renderer.render`` is given for the current state (it depends on nothing
        else): ``(x, y, yaw, pitch, roll, samples)``."""
        d = self.dynamics
        return (d.x, d.y, d.yaw, d.pitch, self._renderer_roll(), tuple(self._render_samples()))

    def image_jpeg(self) -> bytes:
        """The current frame's camera JPEG (q75), rendered once per frame (or ahead of time by
        :meth:`predict`, if its render inputs are exactly this frame's)."""
        if self.renderer is None:
            return b""
        if self._image_cache is None or self._image_cache[0] != self.frame:
            inputs = self._render_inputs()
            predicted, self._predicted = self._predicted, None
            if predicted is not None and predicted[0] == inputs:
                jpeg = predicted[1]
                self.predictions_used += 1
            else:
                x, y, yaw, pitch, roll, samples = inputs
                jpeg = self.renderer.render_jpeg(x, y, yaw, pitch, roll, samples=list(samples))
            self._image_cache = (self.frame, jpeg)
        return self._image_cache[1]

    def predict(self) -> bool:
        """Render ahead the frame :meth:`advance` would give from the current state (the last
        command kept), then put everything back as it was; returns whether it rendered.

        The next :meth:`image_jpeg` uses that JPEG only if the frame's render inputs turn out
        to be exactly the predicted ones (float for float), so the images and everything else
        are the same as without prediction; the simulator client calls this while the
        autopilot still works on the frame's other telemetries (the repeated frames usually
        get the same command).
        """
        if self.renderer is None:
            return False
        d = self.dynamics
        sim_state, dyn_state = self.__dict__.copy(), d.__dict__.copy()
        try:
            self.advance()  # rebinds attributes only: a shallow copy restores everything
            inputs = self._render_inputs()
        finally:
            self.__dict__.clear()
            self.__dict__.update(sim_state)
            d.__dict__.clear()
            d.__dict__.update(dyn_state)
        x, y, yaw, pitch, roll, samples = inputs
        self._predicted = (inputs, self.renderer.render_jpeg(x, y, yaw, pitch, roll, samples=list(samples)))
        self.predictions += 1
        return True

    def render(self) -> np.ndarray:
        """The camera frame (160, 320, 3) uint8 RGB at the current pose."""
        if self.renderer is None:
            return np.zeros((160, 320, 3), np.uint8)
        d = self.dynamics
        return self.renderer.render(d.x, d.y, d.yaw, d.pitch, self._renderer_roll(), samples=self._render_samples())

    def _renderer_roll(self) -> float:
        """Roll for ``Renderer.render``, whose convention is roll > 0 = right side *down*.

        The dynamics (and the telemetry, like Unity's ``localEulerAngles.z`` and
        ``robot_log.csv``: positive in left turns, where the rover leans into the turn because
        its centre of mass is 1 m below the root) use roll > 0 = right side *up*, hence the sign.
        """
        return -self.dynamics.roll

    def telemetry(self) -> dict[str, str]:
        """The ``telemetry`` event data for the current frame (Unity strings)."""
        d = self.dynamics
        th, br, st = self.applied
        return telemetry_dict(
            steering_angle=st, throttle=th, brake=br, speed=d.speed, x=d.x, y=d.y,
            pitch=d.pitch_unity, yaw=d.yaw, roll=d.roll_unity, near_sample=self.near,
            picking_up=self.picking_up, samples=[(s.x, s.y) for s in self.samples],
            image_jpeg=self.image_jpeg(), separator=self.separator, locale=self.locale,
        )

    def info(self) -> dict[str, Any]:
        """Ground truth for the current frame (units: m, m/s, deg, s)."""
        d = self.dynamics
        return {
            "frame": self.frame,
            "sim_time": self.time,
            "x": d.x, "y": d.y, "yaw": d.yaw, "pitch": d.pitch, "roll": d.roll,
            "speed": d.speed, "v": d.v, "yaw_rate": d.yaw_rate,
            "throttle": self.applied[0], "brake": self.applied[1], "steer": self.applied[2],
            "near_sample": self.near,
            "picking_up": self.picking_up,
            "fixed_turn": d.fixed_turn_active,
            "samples_remaining": [(s.x, s.y, s.diameter) for s in self.samples],
            "samples_collected": self.samples_collected,
            "pickups_requested": self.pickups_requested,
            "frozen_forever": self.frozen_forever,
            "collisions": self.collisions,
            "collision_substeps": self.collision_substeps,
            "distance": self.distance,
            "time_stuck": self.time_stuck,
            "warnings": list(self.warnings),
        }

    def close(self) -> None:
        """Release the renderer (if it has a ``close``)."""
        close = getattr(self.renderer, "close", None)
        if callable(close):
            close()
        self.renderer = None


#: The real simulator's 33 rock-sample spawn points on Udacity's map (x, y m; it picks 6 at
#: random each run). Facts of the simulator, like its start ``world.UDACITY_START_POS``.
UDACITY_SPAWN_POINTS: tuple[tuple[float, float], ...] = (
    (97.44, 74.65), (104.56, 80.78), (109.78, 89.84), (113.27, 12.97), (122.28, 51.66),
    (108.997, 101.96), (144.631, 94.533), (148.776, 109.56), (110.699, 165.008),
    (103.774, 192.692), (76.22, 71.358), (61.86, 105.154), (39.665, 94.298), (21.724, 102.178),
    (12.096, 101.04), (21.69, 94.143), (32.631, 99.635), (62.626, 96.247), (62.705, 88.004),
    (70.31, 87.774), (76.47, 78.364), (82.8, 75.0), (86.03, 83.67), (102.953, 96.36),
    (106.962, 66.13), (106.115, 53.507), (110.14, 36.94), (117.486, 20.447), (125.22, 99.41),
    (127.463, 121.259), (116.034, 131.28), (115.726, 151.234), (102.46, 170.09))


def build_world(world: Path | None = None, spawn_points: Path | None = None, seed: int = 0,
                generate: int | None = None, start: tuple[float, float] | None = None):
    """The world as ``python -m roversim`` builds it: ``World.from_map_bw(world, spawn_points,
    seed=seed, start_pos=start)`` for a map file, ``World.generate(generate)`` for a generated
    seed, else ``World.default()`` (from the set-up cache). ``start`` (x, y m) is only used with
    a map file."""
    from .world import World

    if world is not None:
        return World.from_map_bw(world, spawn_points, seed=seed or 0,
                                 start_pos=None if start is None else tuple(start))
    if generate is not None:
        return World.generate(generate)
    return _cached("world", ("default",), World.default)  # generated: ~0.1 s


def ground_truth_of(world) -> np.ndarray:
    """The starter's (200, 200, 3) ground truth (green = navigable) of a world."""
    truth = np.zeros((*world.nav.shape, 3), np.uint8)
    truth[:, :, 1] = np.where(world.nav, 255, 0)
    return truth
