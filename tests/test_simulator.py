"""Tests for roversim.simulator.RoverSim (game logic: samples, near_sample, pickup, telemetry)."""
from __future__ import annotations

import base64
import math

import numpy as np
import pytest

from roversim.simulator import RoverSim
from roversim.wire import TELEMETRY_KEYS, parse_command
from roversim.world import World


@pytest.fixture(scope="module")
def world() -> World:
    return World.default()


def make(world: World, **kw) -> RoverSim:
    kw.setdefault("renderer", False)
    return RoverSim(world, **kw)


def place_sample_ahead(sim: RoverSim, dist: float) -> None:
    """Move the first sample to ``dist`` m ahead of the rover origin (on the heading line)."""
    d = sim.dynamics
    s = sim.samples[0]
    s.x = d.x + dist * math.cos(math.radians(d.yaw))
    s.y = d.y + dist * math.sin(math.radians(d.yaw))
    sim._update_obstacles()
    sim._update_near()


def test_reset_determinism_and_distinct_spawn_points(world):
    a, b = make(world), make(world)
    ta, ia = a.reset(seed=3)
    tb, ib = b.reset(seed=3)
    assert ta == tb and ia["yaw"] == ib["yaw"]
    pts = [(s.x, s.y) for s in a.samples]
    assert len(pts) == 6 and len(set(pts)) == 6
    spawn = {tuple(p) for p in np.asarray(world.spawn_points).tolist()}
    assert set(pts) <= spawn
    assert all(0.13 <= s.diameter <= 0.20 for s in a.samples)
    tc, _ = a.reset(seed=4)
    assert (tc["samples_x"], tc["yaw"]) != (ta["samples_x"], ta["yaw"])
    assert ia["x"] == world.start_pos[0] and ia["y"] == world.start_pos[1]
    _, iy = a.reset(seed=3, yaw=12.5)
    assert iy["yaw"] == 12.5


def test_telemetry_keys_order_and_values(world):
    sim = RoverSim(world)  # the real renderer
    tel, info = sim.reset(seed=1, yaw=90.0)
    assert tuple(tel) == TELEMETRY_KEYS
    assert tel["sample_count"] == "6" and tel["samples_x"].count(";") == 5
    assert tel["yaw"] == "90.0000" and tel["speed"] == "0.0000"
    jpeg = base64.b64decode(tel["image"])
    assert jpeg[:2] == b"\xff\xd8" and len(jpeg) > 1000
    assert sim.render().shape == (160, 320, 3)
    tel, _ = sim.step(1.0, 0.0, 20.0)
    assert tel["throttle"] == "1.0000" and tel["steering_angle"] == "15.0000"
    sim.close()


def test_locale_and_separator_reach_telemetry(world):
    sim = make(world, locale="de-DE", separator=",")
    tel, _ = sim.reset(seed=1)
    x, y = world.start_pos
    assert tel["position"] == f"{x:.4f}".replace(".", ",") + "," + f"{y:.4f}".replace(".", ",")


def test_commands_are_sticky(world):
    sim = make(world)
    sim.reset(seed=1, yaw=0.0)
    sim.step(0.5, 0.0, 0.0)
    for _ in range(10):
        tel, _ = sim.step()
    assert tel["throttle"] == "0.5000"
    sim.apply(parse_command("data", {"steering_angle": "0", "throttle": "0", "brake": "1"}))
    tel, _ = sim.step()
    assert tel["throttle"] == "0.0000" and tel["brake"] == "1.0000"


def test_near_sample_rule(world):
    sim = make(world)
    sim.reset(seed=2, yaw=0.0)
    r = sim.samples[0].diameter / 2
    place_sample_ahead(sim, RoverSim.NEAR_OFFSET + 0.5 + r - 0.02)
    assert sim.near
    place_sample_ahead(sim, RoverSim.NEAR_OFFSET + 0.5 + r + 0.02)
    assert not sim.near
    place_sample_ahead(sim, 0.843)
    tel, _ = sim.step()
    assert tel["near_sample"] == "1"
    # sideways offset counts as well (horizontal distance to the capsule axis)
    d = sim.dynamics
    s = sim.samples[0]
    s.x, s.y = d.x + 0.843, d.y + 0.62
    tel, _ = sim.step()
    assert tel["near_sample"] == "0"


def test_pickup_timing_and_flags(world):
    fps = 30
    sim = make(world, fps=fps)
    sim.reset(seed=5, yaw=0.0)
    place_sample_ahead(sim, 0.9)
    picked = sim.samples[0]
    tel, _ = sim.step(0.0, 0.0, 0.0)
    assert tel["near_sample"] == "1" and tel["sample_count"] == "6"
    t0 = sim.time
    assert sim.apply(parse_command("pickup", None))
    tel, _ = sim.step(1.0, 0.0, 10.0)  # the reply to 'pickup' already reads picking_up=1
    assert tel["picking_up"] == "1" and tel["speed"] == "0.0000"
    assert tel["throttle"] == "0.0000"  # Move is ignored during the pickup
    seq = []
    while sim.time < t0 + 10.0 + 0.2:
        tel, info = sim.step()
        seq.append((round(sim.time - t0, 4), tel["picking_up"], tel["sample_count"], tel["near_sample"]))
    removal = next(s for s in seq if s[2] == "5")
    assert removal[0] == pytest.approx(10.0, abs=0.5 / fps)
    assert removal[1] == "1" and removal[3] == "0"  # removed, picking_up still 1 in that frame
    i = seq.index(removal)
    assert seq[i + 1][1] == "0"  # one frame later picking_up = 0
    assert all(s[1] == "1" and s[2] == "6" for s in seq[:i])
    assert picked not in sim.samples
    assert f"{picked.x:.2f}" not in tel["samples_x"].split(";")
    assert info["samples_collected"] == 1 and not info["frozen_forever"]
    for _ in range(30):
        tel, info = sim.step()
    assert float(tel["speed"]) > 0.1  # the sticky throttle applies again


def test_pickup_without_near_sample_freezes_forever(world, caplog):
    sim = make(world)
    sim.reset(seed=6, yaw=0.0)
    assert not sim.near
    sim.step(1.0, 0.0, 0.0)
    sim.step()
    sim.pickup()
    assert "frozen" in caplog.text
    for _ in range(int(30 * 15)):
        tel, info = sim.step(1.0, 0.0, 0.0)
    assert tel["picking_up"] == "1" and tel["speed"] == "0.0000" and tel["sample_count"] == "6"
    assert info["frozen_forever"] and info["warnings"]


def test_samples_are_solid(world):
    sim = make(world)
    sim.reset(seed=7, yaw=0.0)
    place_sample_ahead(sim, 2.0)
    x0 = sim.dynamics.x
    for _ in range(90):
        _, info = sim.step(1.0, 0.0, 0.0)
    assert sim.dynamics.x < x0 + 2.0 - RoverSim.NEAR_OFFSET * 0.5
    assert info["collisions"] >= 1 and info["speed"] == 0.0
    assert info["time_stuck"] > 0.5


def test_fixed_turn_via_command(world):
    sim = make(world)
    sim.reset(seed=1, yaw=100.0)
    sim.apply(parse_command("fixed_turn", {"angle": "45", "time": "0"}))
    sim.apply(parse_command("data", {"steering_angle": "0", "throttle": "1"}))  # ignored during the turn
    for _ in range(45):
        tel, info = sim.step()
    assert info["yaw"] == pytest.approx(55.0)
    assert not info["fixed_turn"] and tel["speed"] == "0.0000"


def test_info_ground_truth(world):
    sim = make(world)
    sim.reset(seed=1, yaw=None)
    for _ in range(60):
        _, info = sim.step(1.0, 0.0, 0.0)
    for key in ("x", "y", "yaw", "speed", "samples_remaining", "samples_collected", "picking_up",
                "frozen_forever", "collisions", "distance", "time_stuck", "sim_time"):
        assert key in info
    assert info["sim_time"] == pytest.approx(2.0)
    assert info["distance"] > 0.5 or info["collisions"] > 0


def test_time_stuck_counts_commanded_motion_that_neither_moves_nor_turns(world):
    """Honest 'time stuck': a turn in place that turns is not stuck, one whose yaw does not
    change is (the report's rover wedged in a channel, steering -15 at zero throttle), and so is
    throttle that does not move the rover; no command, no stuck time."""
    sim = make(world)
    sim.reset(seed=7, yaw=0.0)
    for _ in range(30):
        _, info = sim.step(0.0, 0.0, 15.0)  # a free turn in place
    assert info["yaw"] != 0.0 and info["time_stuck"] == 0.0
    for _ in range(30):
        _, info = sim.step(0.0, 10.0, 0.0)  # braked, nothing commanded
    assert info["time_stuck"] == 0.0

    real_step = sim.dynamics.step

    def wedged(throttle, brake, steer, dt):  # the body cannot move: it is put back each frame
        d = sim.dynamics
        pose = (d.x, d.y, d.yaw)
        result = real_step(throttle, brake, steer, dt)
        d.x, d.y, d.yaw = pose
        d.v = 0.0
        return result

    sim.dynamics.step = wedged
    for _ in range(30):
        _, info = sim.step(0.0, 0.0, -15.0)  # commands a turn in place, the yaw does not move
    assert info["time_stuck"] == pytest.approx(30 * sim.dt)
    for _ in range(30):
        _, info = sim.step(0.5, 0.0, 0.0)  # throttle, no motion
    assert info["time_stuck"] == pytest.approx(60 * sim.dt)
