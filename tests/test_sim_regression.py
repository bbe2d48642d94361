"""Byte-for-byte regression of the simulator: the telemetry strings and the trajectory for a
fixed command script must not change when the simulator is made faster.

The digests were computed with the simulator as of commit 4e3dcd4 (before the closed-loop speed
work). The default world's were recomputed once, on purpose, for issue #14's terrain: a wall met
obliquely is slid along its true tangent (not only the x/y axes), deep spawn channels leave
turning room, and the grown floor keeps a core of thin walls; the flat world's (no walls) did
not change, which shows that the rest of the simulator did not. The camera image is left out (it belongs to the renderer), the inputs the renderer gets
(pose, attitude, samples) are in. The script drives into walls, slides, reverses, turns in
place, brakes, uses a fixed turn and picks up, on the default world and on a flat one, in the
three cultures the wire format supports.
"""
from __future__ import annotations

import hashlib
import math
import random

import pytest

from roversim.simulator import RoverSim
from roversim.wire import encode_event
from roversim.world import World

FRAMES = 2400

#: (world, locale, separator) -> (telemetry digest, trajectory digest)
EXPECTED = {
    ("default", "en-US", ";"): (
        "5a3a25114a8890c29ccd4bbda9ca2e8e7e482e12079e958d906caf8c3a2f78a2",
        "029bdf213f5876559ac60e9d57cad6ef062340e40c316fb20a0e7ea5557a6b51"),
    ("default", "de-DE", ";"): (
        "ee92bdb646ac075bf302c62efeef38b57bed17e1ac52fcc30c298ba2fb8d1af6",
        "029bdf213f5876559ac60e9d57cad6ef062340e40c316fb20a0e7ea5557a6b51"),
    ("default", "fr-FR", ","): (
        "ab375d92c2ba70c0996d4e033a235da3d5d7ddf7022424929968025566225a15",
        "029bdf213f5876559ac60e9d57cad6ef062340e40c316fb20a0e7ea5557a6b51"),
    ("flat", "en-US", ";"): (
        "ffd968c7033bc1b3ed290245f042f1fdda533fb53468bb3a66fd3310b3e2869a",
        "35f90182cfa4d028fc741f4dc8aed2b0cb6e7ca1c57878cddebd6fdbbad00bf5"),
}


def script(seed: int = 7):
    """A deterministic command per frame: (throttle, brake, steer) or an event name."""
    rng = random.Random(seed)
    out = []
    while len(out) < FRAMES:
        kind = rng.random()
        n = rng.randint(10, 120)
        if kind < 0.45:
            cmd = (rng.choice([0.2, 0.5, 1.0, 2.0]), 0.0, rng.uniform(-20, 20))
        elif kind < 0.6:
            cmd = (rng.choice([-0.2, -1.0]), 0.0, rng.uniform(-15, 15))
        elif kind < 0.7:
            cmd = (0.0, rng.choice([1.0, 10.0]), 0.0)
        elif kind < 0.8:
            cmd = (0.0, 0.0, rng.choice([-15.0, 15.0]))
        elif kind < 0.85:
            cmd = (rng.choice([1234.5, -0.00001, 0.123456]), 0.0, 0.0)
        elif kind < 0.9:
            out.append("fixed_turn")
            cmd = (0.0, 0.0, 0.0)
        else:
            cmd = (0.0, 0.0, rng.uniform(-15, 15))
        out.extend([cmd] * n)
    return out[:FRAMES]


def run(world_name: str, locale: str, separator: str) -> tuple[str, str]:
    world = World.default() if world_name == "default" else World.flat()
    sim = RoverSim(world, renderer=False, locale=locale, separator=separator)
    sim.reset(seed=5, yaw=33.0)
    tel_hash, traj_hash = hashlib.sha256(), hashlib.sha256()
    for i, cmd in enumerate(script()):
        if cmd == "fixed_turn":
            sim.fixed_turn(90.0, 0.0)
            continue
        if i == 1200:  # a real pickup: put a sample 0.8 m ahead (sample 0 is solid: it is
            d = sim.dynamics  # reached in place), then ask for it while near
            s = sim.samples[0]
            s.x = d.x + 0.8 * math.cos(math.radians(d.yaw))
            s.y = d.y + 0.8 * math.sin(math.radians(d.yaw))
            sim._update_obstacles()
            sim._update_near()
        if i == 1201:
            sim.pickup()
        sim.command = cmd if not sim.dynamics.fixed_turn_active else sim.command
        sim.step()
        tel_hash.update(encode_event("telemetry", sim.telemetry()).encode("utf-8"))
        d = sim.dynamics
        traj_hash.update(repr((d.x, d.y, d.yaw, d.v, d.pitch, d.roll, d.yaw_rate, sim.near,
                               sim.picking_up, sim._render_samples())).encode())
    return tel_hash.hexdigest(), traj_hash.hexdigest()


@pytest.mark.parametrize("key", list(EXPECTED), ids=lambda k: "-".join(k))
def test_telemetry_and_trajectory_unchanged(key):
    assert run(*key) == EXPECTED[key]


if __name__ == "__main__":  # print the digests (PYTHONPATH=. python tests/test_sim_regression.py)
    for key in EXPECTED:
        print(key, run(*key))
