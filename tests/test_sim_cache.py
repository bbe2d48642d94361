"""The set-up cache of RoverSim (renderer and collision floor): a cached simulator renders and
collides exactly like a freshly built one; a broken cache entry is rebuilt; it can be off."""
from __future__ import annotations

import numpy as np
import pytest

from roversim.camera import Renderer
from roversim.simulator import RoverSim
from roversim.world import World


@pytest.fixture(scope="module")
def world() -> World:
    return World.default()


def test_cached_simulator_is_the_built_one(world, tmp_path, monkeypatch):
    monkeypatch.setenv("ROVERSIM_CACHE", str(tmp_path))
    first = RoverSim(world)  # builds and stores
    files = sorted(p.name.split("-")[0] for p in tmp_path.glob("*.pickle"))
    assert files == ["floor", "renderer"]
    second = RoverSim(world)  # loads
    assert second.renderer.world is world
    fresh = Renderer(world)
    pose = (100.0, 100.0, 30.0, 0.5, 0.2)
    samples = [(101.0, 101.0, 0.2)]
    assert second.renderer.render_jpeg(*pose, samples=samples) == fresh.render_jpeg(*pose, samples=samples)
    assert first.renderer.render_jpeg(*pose) == fresh.render_jpeg(*pose)
    floor, height = Renderer.floor(world)
    assert np.array_equal(second.dynamics.nav, floor | (height <= RoverSim.CLIMBABLE_STEP))
    for sim in (first, second):
        sim.reset(seed=2)
    assert first.telemetry() == second.telemetry()


def test_broken_entry_is_rebuilt_and_cache_can_be_off(world, tmp_path, monkeypatch):
    monkeypatch.setenv("ROVERSIM_CACHE", str(tmp_path))
    RoverSim(world, renderer=False)
    (entry,) = tmp_path.glob("floor-*.pickle")
    entry.write_bytes(b"not a pickle")
    sim = RoverSim(world, renderer=False)
    floor, height = Renderer.floor(world)
    assert np.array_equal(sim.dynamics.nav, floor | (height <= RoverSim.CLIMBABLE_STEP))
    assert entry.read_bytes() != b"not a pickle"  # replaced by the rebuilt one
    off = tmp_path / "off"
    monkeypatch.setenv("ROVERSIM_CACHE", "off")
    RoverSim(world, renderer=False)
    assert not off.exists() and len(list(tmp_path.glob("*.pickle"))) == 1
