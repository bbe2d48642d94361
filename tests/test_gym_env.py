"""The Gymnasium environment ``roversim/Rover-v0`` (``roversim.gym_env.RoverEnv``)."""
from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import roversim  # noqa: F401  (registers the environment)
from roversim.gym_env import RoverEnv


def act(throttle: float = 0.0, brake: float = 0.0, steer: float = 0.0, pickup: int = 0) -> dict:
    return {"throttle": np.array([throttle], np.float32), "brake": np.array([brake], np.float32),
            "steer": np.array([steer], np.float32), "pickup": pickup}


@pytest.fixture(scope="module")
def env():
    e = gym.make("roversim/Rover-v0", render_mode="rgb_array")
    yield e
    e.close()


def test_passes_gymnasium_env_checker(env) -> None:
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # recommendations (normalised Box ranges), not errors
        check_env(env.unwrapped, skip_render_check=False)


def test_observation_is_the_parsed_telemetry(env) -> None:
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert obs["image"].shape == (160, 320, 3) and obs["image"].dtype == np.uint8
    sim = env.unwrapped.sim
    assert obs["pose"][0] == pytest.approx(sim.dynamics.x, abs=1e-4)
    assert obs["pose"][1] == pytest.approx(sim.dynamics.y, abs=1e-4)
    assert obs["samples_left"] == len(sim.samples) == 6
    frame = env.render()
    assert frame.shape == (160, 320, 3)
    # the image is the decoded JPEG: close to, not equal to, the raw render
    assert 0 < np.abs(frame.astype(int) - sim.render().astype(int)).mean() < 10


def test_reset_with_a_seed_reproduces_the_episode(env) -> None:
    def episode(seed: int) -> tuple[list, list]:
        obs, _ = env.reset(seed=seed)
        poses, rewards = [obs["pose"].copy()], []
        for i in range(40):
            obs, reward, *_ = env.step(act(throttle=0.6, steer=8.0 * math.sin(i / 6)))
            poses.append(obs["pose"].copy())
            rewards.append(reward)
        return poses, rewards

    a, b, c = episode(5), episode(5), episode(6)
    assert all(np.array_equal(p, q) for p, q in zip(a[0], b[0])) and a[1] == b[1]
    assert not all(np.array_equal(p, q) for p, q in zip(a[0], c[0]))  # another start yaw
    assert sum(a[1]) > 0  # driving maps new ground-truth navigable cells


def test_collecting_a_sample_is_rewarded() -> None:
    env = RoverEnv(n_samples=1)
    env.reset(seed=0)
    sim = env.sim
    s = sim.samples[0]
    # put the rover 1.2 m from the sample, facing it (the pickup reach is ~0.6 m from a point
    # 0.84 m ahead of the rover)
    sim.dynamics.reset(s.x - 1.2, s.y, 0.0)
    sim._update_near()
    assert sim.near
    rewards = [env.step(act(pickup=1))[1]]
    for _ in range(int(11 * sim.fps)):
        obs, reward, terminated, truncated, info = env.step(act())
        rewards.append(reward)
    assert info["samples_collected"] == 1 and obs["samples_left"] == 0
    assert max(rewards) >= RoverEnv.SAMPLE_REWARD - 1
    assert not terminated  # collected, but not home
    env.close()


def test_terminated_when_all_collected_at_home_and_truncated_at_the_step_limit() -> None:
    env = RoverEnv(n_samples=0, max_steps=3)
    env.reset(seed=0)
    assert env.step(act())[2] is True  # nothing left to collect, at the start
    env.close()
    env = RoverEnv(max_steps=3)
    env.reset(seed=0)
    results = [env.step(act(throttle=0.2)) for _ in range(3)]
    assert [r[2] for r in results] == [False] * 3 and [r[3] for r in results] == [False, False, True]
    env.close()


def test_unsafe_pickup_freezes_like_unity_and_safe_pickup_ignores_it() -> None:
    for safe, frozen in ((False, True), (True, False)):
        env = RoverEnv(safe_pickup=safe)
        env.reset(seed=1)
        info = env.step(act(pickup=1))[4]
        assert info["frozen_forever"] is frozen
        env.close()


def test_other_world_and_options(tmp_path) -> None:
    from roversim.world import World

    path = tmp_path / "map_bw.png"
    World.generate(7).save_map_bw(path)
    env = gym.make("roversim/Rover-v0", world_map=path, n_samples=3, fps=20)
    obs, _ = env.reset(seed=0)
    assert obs["samples_left"] == 3
    assert env.unwrapped.sim.dt == pytest.approx(1 / 20)
    env.close()


def test_async_vector_env_with_two_envs() -> None:
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make("roversim/Rover-v0")] * 2)
    try:
        obs, _ = envs.reset(seed=[0, 1])
        assert obs["image"].shape == (2, 160, 320, 3)
        actions = {"throttle": np.full((2, 1), 0.5, np.float32), "brake": np.zeros((2, 1), np.float32),
                   "steer": np.zeros((2, 1), np.float32), "pickup": np.zeros(2, np.int64)}
        for _ in range(5):
            obs, rewards, terminated, truncated, _ = envs.step(actions)
        assert rewards.shape == (2,) and not terminated.any()
        assert not np.array_equal(obs["pose"][0], obs["pose"][1])  # different seeds
    finally:
        envs.close()
