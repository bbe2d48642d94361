"""``roversim.audit``: where the rover, on floor with room for its body, cannot turn in place,
back out or ride along a wall it brushes; the share must not grow (issue #14)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import UDACITY, requires_udacity
from roversim.audit import TerrainAudit, variants
from roversim.world import World

#: The most failures allowed per world (measured with 400 poses: none but grazes, 0-3 % of the
#: brushes on the worlds of the audit; before the wall-tangent slide 5-17 %, and one spawn point
#: of Udacity's without turning room). A brush on a round boulder may still catch: one in a
#: small sample is allowed.
GRAZE_SHARE = 0.05


def check(world: World, poses: int = 300) -> None:
    result = TerrainAudit(world, seed=0).run(poses)
    assert result.poses > poses // 2 and result.back_out_tried > poses // 3
    assert result.graze_tried >= 20  # enough brushes to judge
    failures = result.failures[:5]
    assert result.turn_blocked == 0 and result.back_out_blocked == 0, failures
    assert result.pickup_without_room == 0, failures
    assert result.graze_caught <= max(1, GRAZE_SHARE * result.graze_tried), (result.shares(), failures)


def test_default_world_has_no_traps():
    check(World.default())


def test_a_generated_world_nobody_tuned_on_has_no_traps():
    check(World.generate(777))


@requires_udacity
def test_udacitys_map_and_its_mirror_have_no_traps():
    world = World.from_map_bw(UDACITY / "calibration_images" / "map_bw.png",
                              UDACITY / "spawn_points.json")
    for w in variants(world, mirror=True, transpose=False):
        check(w)


def test_the_audit_finds_a_trap_when_there_is_one():
    """A rover-wide corridor: no room to turn anywhere in it, and a spawn point at its dead end
    that was carved as narrow as the sample disc has no turning room at pickup."""
    nav = np.zeros((World.SIZE, World.SIZE), bool)
    nav[60:140, 60:100] = True  # a room ...
    height = np.where(nav, 0.0, 5.0).astype(np.float32)
    world = World(nav=nav, height=height, spawn_points=np.array([[104.0, 100.0]]),
                  start_pos=(80.0, 100.0), name="room with a deep spawn point")
    audit = TerrainAudit(world, seed=0)
    assert audit.pickup_room() == []  # the deep spot's channel leaves turning room
    # Narrow the carved channel to the sample disc, as before the fix: no turning room.
    from roversim.camera import Renderer

    narrow = world.fine_floor(audit.fine, Renderer.OUTLINE_SMOOTH, Renderer.FLOOR_GROW,
                              Renderer.SPAWN_CLEAR, 0.0, Renderer.WALL_CORE)[0]
    audit.dyn.nav = narrow
    audit.clear = __import__("scipy.ndimage", fromlist=["x"]).distance_transform_edt(narrow) / audit.fine
    failures = audit.pickup_room()
    assert len(failures) == 1 and failures[0].kind == "pickup room"
