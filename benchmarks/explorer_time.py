"""Where an explorer mission's simulated time goes, and what changing its parameters does to it.

Run on purpose (not a test)::

    python benchmarks/explorer_time.py --generate 11 --seeds 0-3
    python benchmarks/explorer_time.py --generate 11 777 4242 --seeds 0-3 --jobs 2 \\
        --set turn_weight=10 --set follower.decel=1.2     # the values before issue #16's tuning
    python benchmarks/explorer_time.py --worlds udacity --seeds 0

Each run is the in-process mission of ``python -m mission.sweep`` (``mission.inprocess``: the
same world, seed, 3 chains and lock-step clock, so the figures do not depend on the machine).
Once per simulated frame the rover's state is put in one bucket of each of two splits (the
frame's 1/fps s):

* by the explorer's mode: ``explore``, ``approach`` (driving to a rock), ``pickup`` (stopping
  by a sample and the arm's 10 s), ``home``, ``done``;
* by motion, pickups apart: ``turn in place`` (the command of the frame before: throttle 0
  with full steer, or the brake before it), then the rover's speed: ``< 0.3``, ``0.3-1.5``,
  ``1.5-2.5``, ``2.5-3.5``, ``>= 3.5`` m/s.

A third split takes the turns in place apart by what asked for them (``ExplorerAutopilot.asked_by``
and its goal's age, when the turn began): ``new goal`` (the path follower, begun within
``NEW_GOAL_SECONDS`` of a new goal: the first one after none, or one over 3 m from the last),
``path`` (the path follower
otherwise: a bend sharper than the rover can drive), ``look`` (at a frontier reached),
``pocket look``, ``approach`` (a rock's final metres), ``recovery``; with the seconds, the turns
begun (``turn_starts``).

``--set NAME=VALUE`` sets an explorer option before the mission (``ExplorerAutopilot``'s
fields, e.g. ``turn_weight``), as ``follower.NAME`` one of the path follower's
(``explorer.control.PurePursuit``: ``decel``, ``wall_speed_gain``, ...), as ``grid.NAME`` one
of the evidence grid's (``explorer.mapping.EvidenceGrid``: ``shadow_margin``, ...); VALUE is
read as a Python literal. Prints a line per run and the means per world; ``--out`` writes every
run's report and splits as JSON.
"""
from __future__ import annotations

import argparse
import ast
import collections
import json
import logging
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mission.sweep import UDACITY, parse_seeds  # noqa: E402

SPEED_BANDS = ((0.3, "< 0.3"), (1.5, "0.3-1.5"), (2.5, "1.5-2.5"), (3.5, "2.5-3.5"),
               (float("inf"), ">= 3.5"))
MODES = ("explore", "approach", "pickup", "home", "done")
MOTIONS = ("turn in place",) + tuple(label for _, label in SPEED_BANDS)
TURN_CAUSES = ("new goal", "path", "look", "pocket look", "approach", "recovery")
NEW_GOAL_SECONDS = 1.0  # a turn in place begun this soon after a new goal is the new goal's


def parse_setting(text: str) -> tuple[str, Any]:
    """``"follower.decel=2.0"`` -> ``("follower.decel", 2.0)``; the value as a Python literal
    (a bare word stays a string)."""
    name, eq, value = text.partition("=")
    if not eq or not name.strip():
        raise argparse.ArgumentTypeError(f"--set wants NAME=VALUE, got {text!r}")
    try:
        parsed = ast.literal_eval(value.strip())
    except (ValueError, SyntaxError):
        parsed = value.strip()
    return name.strip(), parsed


#: ``--set`` prefixes: the part of the explorer an option belongs to (none: the explorer's own)
PARTS = ("follower", "grid")


def option_target(name: str) -> tuple[str, str]:
    """``"follower.decel"`` -> ``("follower", "decel")`` (the path follower's),
    ``"grid.shadow_margin"`` -> ``("grid", "shadow_margin")`` (the evidence grid's),
    ``"turn_weight"`` -> ``("", "turn_weight")`` (the explorer's)."""
    part, dot, attr = name.partition(".")
    return (part, attr) if dot and part in PARTS else ("", name)


def option_names(part: str) -> set[str]:
    """The options of the explorer (``part`` ""), its path follower ("follower": the
    ``PurePursuit`` fields) or its evidence grid ("grid": ``EvidenceGrid``'s keyword
    arguments)."""
    import dataclasses
    import inspect

    from explorer.autopilot import ExplorerAutopilot
    from explorer.control import PurePursuit
    from explorer.mapping import EvidenceGrid

    if part == "grid":
        return set(inspect.signature(EvidenceGrid).parameters) - {"size", "projection"}
    cls = PurePursuit if part == "follower" else ExplorerAutopilot
    return {f.name for f in dataclasses.fields(cls) if not f.name.startswith("_")}


def check_settings(settings: dict[str, Any]) -> None:
    """ValueError for a name that is no option of the explorer (``ExplorerAutopilot``'s
    fields) or, as ``follower.NAME`` / ``grid.NAME``, of its path follower or evidence grid."""
    for name in settings:
        part, attr = option_target(name)
        if attr not in option_names(part):
            owner = {"follower": "PurePursuit", "grid": "EvidenceGrid"}.get(part,
                                                                          "ExplorerAutopilot")
            raise ValueError(f"--set {name}: {owner} has no option {attr!r}")


def apply_settings(pilot: Any, settings: dict[str, Any]) -> None:
    """Set each option (``check_settings``) on the explorer ``pilot``, ``follower.NAME`` on
    its path follower, ``grid.NAME`` on its evidence grid (before its first frame)."""
    check_settings(settings)
    for name, value in settings.items():
        part, attr = option_target(name)
        setattr(getattr(pilot, part) if part else pilot, attr, value)


def motion_of(pilot: Any, speed: float) -> str:
    """The motion bucket of one frame: turning in place (as the last command says), else the
    speed band of ``speed`` (m/s)."""
    if pilot.cmd.turning_in_place:
        return "turn in place"
    for limit, label in SPEED_BANDS:
        if abs(speed) < limit:
            return label
    return SPEED_BANDS[-1][1]


def ordered(counts: collections.Counter) -> list[str]:
    """The causes counted, in ``TURN_CAUSES``' order and then any other (none expected)."""
    return [k for k in TURN_CAUSES if counts[k]] + sorted(set(counts) - set(TURN_CAUSES))


def turn_cause(pilot: Any) -> str:
    """What asked for the turn in place of the explorer ``pilot``'s last command: one of
    ``TURN_CAUSES`` (see the module docstring), else its ``asked_by``."""
    by = pilot.asked_by
    if by == "follow":
        young = pilot.clock.tick - pilot.goal_moved_at <= NEW_GOAL_SECONDS * pilot.fps
        return "new goal" if young else "path"
    return by


def explorer_mission(world: str, seed: int, settings: dict[str, Any], **options: Any) -> tuple[Any, Any]:
    """The reset simulator and the explorer of one in-process mission on ``world``
    (``"default"``, ``"udacity"`` or ``"generate:N"``) with ``settings`` applied
    (``apply_settings``); ``options`` go to ``mission.inprocess.build_mission`` (e.g.
    ``n_samples``)."""
    from mission.inprocess import build_mission

    where: dict[str, Any] = {}
    if world == "udacity":
        where = {"world": UDACITY / "calibration_images" / "map_bw.png",
                 "spawn_points": UDACITY / "spawn_points.json"}
    elif world.startswith("generate:"):
        where = {"generate": int(world.split(":", 1)[1])}
    sim, pilot = build_mission("explorer", seed, **where, **options)
    apply_settings(pilot, settings)
    return sim, pilot


def one_mission(world: str, seed: int, duration: float, settings: dict[str, Any]) -> dict:
    """One explorer mission on ``world`` (``"default"``, ``"udacity"`` or ``"generate:N"``)
    with ``settings`` applied; its report plus ``modes`` and ``motions`` (s per bucket) and
    ``turns`` (s turning in place by cause) and ``turn_starts`` (turns begun by cause) and
    ``all_in_at`` (s when the last sample was in the bed, None if never)."""
    from mission.inprocess import run_inprocess

    sim, pilot = explorer_mission(world, seed, settings)
    frame = 1.0 / sim.fps
    modes: collections.Counter = collections.Counter()
    motions: collections.Counter = collections.Counter()
    turns: collections.Counter = collections.Counter()
    turn_starts: collections.Counter = collections.Counter()
    all_in: list[float] = []
    last_turn = ["", ""]  # the previous frame's turn in place: its cause and asked_by ("" if none)

    def on_frame(_telemetry) -> None:
        if sim.frame == 0:
            return
        modes[pilot.mode] += frame
        cause = ""
        if pilot.mode not in ("pickup", "done"):
            motion = motion_of(pilot, sim.dynamics.v)
            motions[motion] += frame
            if motion == "turn in place":
                # a turn keeps the cause it began with (a new goal's turn may last past
                # NEW_GOAL_SECONDS)
                going_on = last_turn[0] and pilot.asked_by == last_turn[1]
                cause = last_turn[0] if going_on else turn_cause(pilot)
                turns[cause] += frame
                turn_starts[cause] += not going_on
        last_turn[:] = [cause, pilot.asked_by if cause else ""]
        if not all_in and sim.initial_sample_count and \
                sim.samples_collected >= sim.initial_sample_count:
            all_in.append(sim.time)

    report = run_inprocess(pilot, sim, duration, fps=sim.fps, on_frame=on_frame)
    sim.close()
    report.update(world=world, seed=seed, settings=settings,
                  modes={k: round(modes[k], 1) for k in MODES if modes[k]},
                  motions={k: round(motions[k], 1) for k in MOTIONS if motions[k]},
                  turns={k: round(turns[k], 1) for k in ordered(turns)},
                  turn_starts={k: turn_starts[k] for k in ordered(turn_starts)},
                  all_in_at=round(all_in[0], 2) if all_in else None)
    return report


def quiet_worker(verbose: bool) -> None:
    """A worker process's initializer: its missions' log lines only with ``--verbose``."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING)
    if not verbose:
        logging.disable(logging.WARNING)


def add_mission_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of the explorer benchmarks' missions (read back by ``worlds_and_settings``):
    ``--worlds``, ``--generate``, ``--seeds``, ``--duration``, ``--set``, ``--jobs``,
    ``--verbose``."""
    parser.add_argument("--worlds", nargs="+", default=[], choices=("default", "udacity"),
                        help="named worlds: the project's default world, Udacity's map (read from "
                             f"{UDACITY})")
    parser.add_argument("--generate", nargs="+", type=int, default=[], metavar="N",
                        help="generated worlds World.generate(N)")
    parser.add_argument("--seeds", default="0", help="mission seeds: '0-9', '0,2,5' (default: 0)")
    parser.add_argument("--duration", type=float, default=900.0,
                        help="simulated seconds per mission at most (default: 900)")
    parser.add_argument("--set", dest="settings", action="append", type=parse_setting, default=[],
                        metavar="NAME=VALUE",
                        help="an explorer option (e.g. turn_weight=30) or follower.NAME for the path "
                             "follower's (e.g. follower.decel=2.0) or grid.NAME for the evidence grid's "
                             "(e.g. grid.shadow_margin=1.0); repeatable")
    parser.add_argument("--jobs", type=int, default=1, help="missions at once (default: 1)")
    parser.add_argument("-v", "--verbose", action="store_true", help="log the missions' progress")


def worlds_and_settings(parser: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[list[str], dict[str, Any]]:
    """The worlds (``--worlds`` and ``--generate``, the default world when neither) and the
    checked ``--set`` options of a benchmark's command line; ``parser.error`` on Udacity's map
    without its data or on an unknown option."""
    worlds = list(args.worlds) + [f"generate:{n}" for n in args.generate] or ["default"]
    if "udacity" in worlds and not (UDACITY / "calibration_images" / "map_bw.png").exists():
        parser.error(f"--worlds udacity needs Udacity's data in {UDACITY}")
    settings = dict(args.settings)
    try:
        check_settings(settings)
    except ValueError as exc:
        parser.error(str(exc))
    return worlds, settings


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_mission_arguments(p)
    p.add_argument("--out", type=Path, help="write every run's report and splits here (JSON)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING)
    worlds, settings = worlds_and_settings(p, args)
    jobs = [(w, s, args.duration, settings) for w in worlds for s in parse_seeds([args.seeds])]
    with ProcessPoolExecutor(max(1, args.jobs), initializer=quiet_worker,
                             initargs=(args.verbose,)) as pool:
        runs = list(pool.map(one_mission, *zip(*jobs)))
    for r in runs:
        print(f"{r['world']:14s} seed {r['seed']:2d}: done at {r['completed_at'] or r['sim_time']:6.1f} s, "
              f"mapped {r['mapped_percent']:.1f} %, {r['rocks_collected']}/{r['samples']} "
              f"(all in at {r['all_in_at']} s), home {r['returned_home']}; modes {r['modes']}; "
              f"motion {r['motions']}; turns in place s {r['turns']}, begun {r['turn_starts']}")
    for w in worlds:
        rs = [r for r in runs if r["world"] == w]
        done = [r["completed_at"] or r["sim_time"] for r in rs]
        mean = {k: round(statistics.mean(r["motions"].get(k, 0.0) for r in rs), 1) for k in MOTIONS}
        turn_mean = {k: round(statistics.mean(r["turns"].get(k, 0.0) for r in rs), 1)
                     for k in TURN_CAUSES}
        begun = {k: round(statistics.mean(r["turn_starts"].get(k, 0) for r in rs), 1)
                 for k in TURN_CAUSES}
        print(f"{w}: {len(rs)} run(s), done at mean {statistics.mean(done):.1f} / worst "
              f"{max(done):.1f} s, mapped mean {statistics.mean(r['mapped_percent'] for r in rs):.2f} %, "
              f"all in {sum(r['rocks_collected'] == r['samples'] for r in rs)}/{len(rs)}; "
              f"mean s by motion {mean}; turning in place, mean s by cause {turn_mean}, turns "
              f"begun {begun}")
    if args.out:
        args.out.write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
