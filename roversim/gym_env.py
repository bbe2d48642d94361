"""``RoverEnv``: the headless rover simulator as a real ``gymnasium.Env``.

Registered as ``roversim/Rover-v0`` when ``roversim`` is imported::

    import gymnasium as gym
    import roversim  # registers the environments

    env = gym.make("roversim/Rover-v0", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

The agent sees what an autopilot connected to the simulator sees: every observation is the
simulator's telemetry as Unity sends it (JPEG image, numbers formatted with 4 decimals),
parsed by the autopilot's own parser (``formats.telemetry.parse_telemetry``, shared with the
autopilot side).

Observation (a ``Dict``):

============== ========================== =============================================
key            space                      meaning (units)
============== ========================== =============================================
``image``      Box(0, 255, (160, 320, 3)) camera frame, RGB uint8, decoded from the JPEG
``pose``       Box(3,) float32            x, y (m, world: 1 map px = 1 m), yaw (deg CCW
                                          from +x, 0..360)
``speed``      Box(1,) float32            ground speed (m/s, < 0 reversing)
``attitude``   Box(2,) float32            pitch, roll (deg, 0..360 as Unity reports them;
                                          pitch > 0 nose down, roll > 0 right side up)
``steer``      Box(1,) float32            steering angle applied (deg, + = left)
``near_sample`` Discrete(2)               1 when a sample is within pickup reach
``picking_up`` Discrete(2)                1 while the arm is picking up (10 s)
``samples_left`` Discrete(n + 1)          samples still in the world
============== ========================== =============================================

Action (a ``Dict``), within Unity's limits: ``throttle`` Box(-1, 1) (negative reverses, at
most 2 m/s), ``brake`` Box(0, 10), ``steer`` Box(-15, 15) deg (+ = left), ``pickup``
Discrete(2). A pickup with no sample near freezes the rover for good, as it does in Unity
(``info["frozen_forever"]``); pass ``safe_pickup=True`` to ignore such requests instead.

Reward: the Udacity challenge's own score, per step. The environment maps every frame with a
*mapper* at the reported pose; each ground-truth navigable cell mapped navigable for the first time gives
``+MAP_REWARD``, each non-navigable cell mapped navigable for the first time
``-MAP_REWARD`` (the fidelity the challenge scores), and each collected sample
``+SAMPLE_REWARD``. The mapper is injected (``mapper=``): a function ``(image, x, y, yaw) ->
flat world-cell indices (y * 200 + x) mapped navigable``, or its import path as
``"module:function"``. The default is ``DEFAULT_MAPPER``, the report's perception
(``perception.navigable_cells``: the same thresholds and top-down warp), imported by name when
the environment is built: this package imports nothing of the autopilot side. ``mapper=None``
leaves the mapping reward out (samples only; ``mapped_percent`` stays 0).

Episode end: ``terminated`` once every sample is collected and the rover is within
``HOME_RADIUS`` m of its start; ``truncated`` at ``max_steps`` frames (also settable with
``gymnasium.make(..., max_episode_steps=N)``). ``reset(seed=s)`` reproduces an episode
exactly: the seed sets the sample placement and the start yaw, and the simulator is
deterministic.
"""
from __future__ import annotations

import importlib
import math
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from formats.telemetry import parse_telemetry

from .simulator import RoverSim
from .world import World

__all__ = ["RoverEnv", "DEFAULT_MAPPER"]

#: The reward's default mapper: the report's perception (see the module docstring).
DEFAULT_MAPPER = "perception:navigable_cells"

Mapper = Callable[[np.ndarray, float, float, float], np.ndarray]


def load_mapper(mapper: Mapper | str | None) -> Mapper | None:
    """A mapper given as a callable, as ``"module:function"``, or None."""
    if mapper is None or callable(mapper):
        return mapper
    module, sep, name = str(mapper).partition(":")
    if not sep:
        raise ValueError(f"mapper {mapper!r}: expected a callable or 'module:function'")
    return getattr(importlib.import_module(module), name)


class RoverEnv(gym.Env):
    """The Udacity rover simulator (headless ``RoverSim``), one step per rendered frame.

    Args:
        world_map: a Udacity-format ``map_bw.png`` to drive (default: the project's generated
            world, whose ground truth is ``calibration_images/map_bw.png``).
        spawn_points: JSON list of ``[x, y]`` sample spawn points for ``world_map``
            (default: derived from the map).
        n_samples: samples placed per episode (Unity: 6).
        fps: simulated frames per second; one ``step`` is ``1 / fps`` s.
        max_steps: frames before the episode is truncated (default 900 s worth).
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns the camera frame).
        safe_pickup: ignore a pickup request with no sample near (Unity freezes the rover).
        mapper: the reward's mapping function, or its ``"module:function"`` path (default:
            the report's perception, ``DEFAULT_MAPPER``; None: no mapping reward).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    MAP_REWARD = 0.01  #: per ground-truth navigable cell newly mapped (minus for a wrong one)
    SAMPLE_REWARD = 10.0  #: per sample collected
    HOME_RADIUS = 3.0  #: m from the start pose that counts as home
    MAX_THROTTLE = 1.0
    MAX_BRAKE = 10.0
    MAX_STEER = 15.0  #: deg, Unity's maxSteering
    MAX_SPEED = 5.0  #: m/s, Unity's moveSpeed

    def __init__(self, world_map: str | Path | None = None, spawn_points: str | Path | None = None,
                 n_samples: int = RoverSim.N_SAMPLES, fps: float = RoverSim.FPS,
                 max_steps: int | None = None, render_mode: str | None = None,
                 safe_pickup: bool = False, mapper: Mapper | str | None = DEFAULT_MAPPER) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.mapper = load_mapper(mapper)
        self.world = (World.from_map_bw(world_map, spawn_points) if world_map is not None
                      else World.default())
        self.sim = RoverSim(self.world, fps=fps, n_samples=n_samples)
        self.n_samples = self.sim.n_samples
        self.max_steps = int(max_steps) if max_steps is not None else int(round(900 * fps))
        self.safe_pickup = safe_pickup
        self.metadata = {**self.metadata, "render_fps": fps}
        self._truth = self.world.nav.ravel()
        n = len(self.world.spawn_points)
        f32 = np.float32
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0, 255, (160, 320, 3), np.uint8),
            "pose": spaces.Box(np.array([0, 0, 0], f32), np.array([200, 200, 360], f32), dtype=f32),
            "speed": spaces.Box(-self.MAX_SPEED - 1, self.MAX_SPEED + 1, (1,), f32),
            "attitude": spaces.Box(0, 360, (2,), f32),
            "steer": spaces.Box(-self.MAX_STEER, self.MAX_STEER, (1,), f32),
            "near_sample": spaces.Discrete(2),
            "picking_up": spaces.Discrete(2),
            "samples_left": spaces.Discrete(min(self.n_samples, n) + 1),
        })
        self.action_space = spaces.Dict({
            "throttle": spaces.Box(-self.MAX_THROTTLE, self.MAX_THROTTLE, (1,), f32),
            "brake": spaces.Box(0, self.MAX_BRAKE, (1,), f32),
            "steer": spaces.Box(-self.MAX_STEER, self.MAX_STEER, (1,), f32),
            "pickup": spaces.Discrete(2),
        })
        self._mapped = np.zeros(self._truth.size, bool)
        self._steps = 0
        self._start = (0.0, 0.0)
        self._last_image: np.ndarray | None = None

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start an episode. ``options={"yaw": deg}`` fixes the start yaw."""
        super().reset(seed=seed)
        if seed is None:  # a fresh episode from the environment's own generator
            seed = int(self.np_random.integers(2 ** 31))
        yaw = None if options is None else options.get("yaw")
        telemetry, info = self.sim.reset(seed=seed, yaw=yaw)
        self._mapped[:] = False
        self._steps = 0
        self._start = (info["x"], info["y"])
        obs = self._observe(telemetry)
        self._map_frame(obs)
        return obs, self._info(info)

    def step(self, action: dict[str, Any]) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Apply ``action`` for one frame (1 / fps s); returns the Gymnasium 5-tuple."""
        throttle = float(np.clip(np.asarray(action["throttle"]).reshape(-1)[0],
                                 -self.MAX_THROTTLE, self.MAX_THROTTLE))
        brake = float(np.clip(np.asarray(action["brake"]).reshape(-1)[0], 0, self.MAX_BRAKE))
        steer = float(np.clip(np.asarray(action["steer"]).reshape(-1)[0],
                              -self.MAX_STEER, self.MAX_STEER))
        if int(action.get("pickup", 0)) and (self.sim.near or not self.safe_pickup):
            self.sim.pickup()
        collected = self.sim.samples_collected
        telemetry, info = self.sim.step(throttle, brake, steer)
        self._steps += 1
        obs = self._observe(telemetry)
        reward = self._map_frame(obs) + self.SAMPLE_REWARD * (self.sim.samples_collected - collected)
        home = math.hypot(info["x"] - self._start[0], info["y"] - self._start[1]) <= self.HOME_RADIUS
        terminated = not self.sim.samples and home
        truncated = not terminated and self._steps >= self.max_steps
        return obs, float(reward), bool(terminated), bool(truncated), self._info(info)

    def render(self) -> np.ndarray | None:
        """The current camera frame (RGB uint8, 160x320) for ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            return None
        return self._last_image.copy() if self._last_image is not None else self.sim.render()

    def close(self) -> None:
        self.sim.close()

    # ------------------------------------------------------------------ internals
    def _observe(self, telemetry: dict[str, str]) -> dict[str, Any]:
        """The observation from Unity's telemetry strings, parsed like the autopilot parses them."""
        t = parse_telemetry(telemetry)
        self._last_image = t.img
        f32 = np.float32
        return {
            "image": t.img,
            "pose": np.array([t.pos[0], t.pos[1], t.yaw], f32),
            "speed": np.array([t.vel], f32),
            "attitude": np.array([t.pitch, t.roll], f32),
            "steer": np.array([t.steer], f32),
            "near_sample": int(t.near_sample),
            "picking_up": int(t.picking_up),
            "samples_left": int(t.sample_count),
        }

    def _map_frame(self, obs: dict[str, Any]) -> float:
        """Map the frame with the mapper; the mapping reward of the new cells."""
        if self.mapper is None:
            return 0.0
        x, y, yaw = (float(v) for v in obs["pose"])
        cells = np.unique(np.asarray(self.mapper(obs["image"], x, y, yaw), np.int64))
        cells = cells[(cells >= 0) & (cells < self._truth.size)]
        new = cells[~self._mapped[cells]]
        self._mapped[new] = True
        good = int(np.count_nonzero(self._truth[new]))
        return self.MAP_REWARD * (good - (new.size - good))

    def _info(self, info: dict[str, Any]) -> dict[str, Any]:
        mapped = np.count_nonzero(self._mapped & self._truth)
        total = max(int(np.count_nonzero(self._truth)), 1)
        return {"sim_time": info["sim_time"], "frame": info["frame"],
                "samples_collected": info["samples_collected"],
                "frozen_forever": info["frozen_forever"],
                "mapped_percent": 100.0 * int(mapped) / total,
                "fidelity_percent": 100.0 * int(mapped) / max(int(np.count_nonzero(self._mapped)), 1),
                "distance_from_start": math.hypot(info["x"] - self._start[0], info["y"] - self._start[1])}


def main() -> None:
    """Drive a few seconds with a crude wall-avoiding policy and print the returns."""
    import argparse

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default: %(default)s)")
    parser.add_argument("--steps", type=int, default=300, help="frames to drive (default: %(default)s)")
    args = parser.parse_args()
    env = RoverEnv()
    obs, info = env.reset(seed=args.seed)
    total = 0.0
    for _ in range(args.steps):
        action = {"throttle": np.array([0.3], np.float32), "brake": np.array([0.0], np.float32),
                  "steer": np.array([5.0], np.float32), "pickup": 0}
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        if terminated or truncated:
            break
    print(f"return {total:.2f} after {info['frame']} frames, mapped {info['mapped_percent']:.1f} %")
    env.close()


if __name__ == "__main__":
    main()
