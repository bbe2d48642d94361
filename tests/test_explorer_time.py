"""``benchmarks/explorer_time.py`` (run on purpose, not here): its splits of a short mission add
up to the mission's time, and ``--set`` reaches the explorer and its path follower."""
from __future__ import annotations

import argparse
import logging

import pytest

from benchmarks import explorer_time


def test_parse_setting_reads_literals_and_rejects_a_bare_name() -> None:
    assert explorer_time.parse_setting("follower.decel=2.5") == ("follower.decel", 2.5)
    assert explorer_time.parse_setting("home_by = None") == ("home_by", None)
    assert explorer_time.parse_setting("name=rover") == ("name", "rover")
    with pytest.raises(argparse.ArgumentTypeError):
        explorer_time.parse_setting("turn_weight")


def test_an_unknown_option_is_an_error() -> None:
    explorer_time.check_settings({"turn_weight": 1.0, "follower.decel": 1.0})
    with pytest.raises(ValueError, match="turn_wieght"):
        explorer_time.check_settings({"turn_wieght": 1.0})
    with pytest.raises(ValueError, match="PurePursuit"):
        explorer_time.check_settings({"follower.nope": 1.0})
    explorer_time.check_settings({"grid.shadow_margin": 1.0, "grid.nav_ratio": 0.4})
    with pytest.raises(ValueError, match="EvidenceGrid"):
        explorer_time.check_settings({"grid.nope": 1.0})
    with pytest.raises(SystemExit):
        explorer_time.main(["--set", "follower.nope=1", "--duration", "1"])


def test_the_splits_add_up_and_a_setting_changes_the_drive() -> None:
    capped = explorer_time.one_mission("default", 0, 20.0, {"follower.max_speed": 1.0})
    assert logging.root.manager.disable == logging.NOTSET  # the caller's logging is left alone
    frame = 1 / 30
    assert sum(capped["modes"].values()) == pytest.approx(capped["sim_time"] - frame, abs=0.2)
    moving = capped["sim_time"] - frame - capped["modes"].get("pickup", 0.0)
    assert sum(capped["motions"].values()) == pytest.approx(moving, abs=0.2)
    # capped at 1 m/s: never in the faster bands; uncapped it gets there within 20 s
    assert not {"1.5-2.5", "2.5-3.5", ">= 3.5"} & set(capped["motions"])
    free = explorer_time.one_mission("default", 0, 20.0, {})
    assert {"1.5-2.5", "2.5-3.5", ">= 3.5"} & set(free["motions"])
    # every second turning in place has its cause, and each cause's turns were begun
    assert free["motions"]["turn in place"] > 0
    assert sum(free["turns"].values()) == pytest.approx(free["motions"]["turn in place"], abs=0.2)
    assert set(free["turn_starts"]) == set(free["turns"]) <= set(explorer_time.TURN_CAUSES)
    # a turn is put down to what began it: no more turns begun than turning frames, and at
    # least one frame of turning per turn begun
    frames = {k: round(v * 30) for k, v in free["turns"].items()}
    assert all(1 <= free["turn_starts"][k] <= frames[k] for k in frames)
    assert free["distance_driven"] > capped["distance_driven"]


def test_a_turn_in_place_is_put_down_to_what_asked_for_it() -> None:
    import numpy as np

    from explorer.autopilot import ExplorerAutopilot

    pilot = ExplorerAutopilot.create(np.zeros((200, 200, 3), np.uint8))
    pilot.clock.tick, pilot.asked_by = 300, "follow"
    pilot.goal_moved_at = 300 - 20  # a new goal 2/3 s ago
    assert explorer_time.turn_cause(pilot) == "new goal"
    pilot.goal_moved_at = 300 - 31  # over NEW_GOAL_SECONDS ago: the path's own bend
    assert explorer_time.turn_cause(pilot) == "path"
    for by in ("look", "pocket look", "approach", "recovery"):
        pilot.asked_by = by
        assert explorer_time.turn_cause(pilot) == by
    # a goal moves when it is the first, or over 3 m from the last; a step along does not
    pilot.goal, pilot.goal_moved_at = None, -1
    pilot._set_path((50, 50), 400)
    assert pilot.goal_moved_at == 400
    pilot._set_path((52, 51), 410)
    assert pilot.goal_moved_at == 400
    pilot._set_path((55, 50), 420)
    assert pilot.goal_moved_at == 420
