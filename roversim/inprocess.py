"""Drive ``RoverSim`` with an autopilot in one process, without sockets.

Every frame's telemetry is handed to the autopilot ``chains`` times (the Unity simulator keeps
3 request/response chains in flight), and each answer goes the way it goes over the wire: the
event is encoded as Socket.IO text (``encode_event``), decoded again (``decode_packet``), parsed
as Unity parses it (``parse_command``, in the simulator's locale) and applied; the last answer
of a frame wins, then the simulator renders the next frame. Time is lock-step and simulated,
so a mission gives the same result on any machine, only faster.

Usage::

    python -m roversim.inprocess --autopilot explorer --seed 0 --duration 900
    python -m roversim.inprocess --world ../shared/udacity/calibration_images/map_bw.png \\
        --spawn-points ../shared/udacity/spawn_points.json --seeds 0-9 --jobs 2
    python -m roversim.inprocess --generate 7 --seeds 0-4      # World.generate(7)
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .wire import decode_packet, encode_event, parse_command

log = logging.getLogger("roversim.inprocess")

CHAINS = 3


def run_inprocess(autopilot: Any, sim: Any, duration: float, chains: int = CHAINS,
                  fps: float | None = None, stop_when_completed: bool = True,
                  on_frame: Callable[[dict[str, str]], None] | None = None,
                  on_answer: Callable[[Any], None] | None = None,
                  wire_like: bool = False) -> dict:
    """Run ``autopilot`` (a ``rover_drive.Autopilot``) on ``sim`` (a reset ``RoverSim``) for up
    to ``duration`` simulated seconds; returns the mission report.

    ``now`` given to ``autopilot.step`` is ``sim.frame / fps`` (``fps`` defaults to the
    simulator's), never the wall clock. ``on_frame(telemetry)`` runs once per frame before its
    chains are answered, ``on_answer(autopilot)`` after each answer. With
    ``stop_when_completed`` the run ends as soon as ``autopilot.completed`` is true.

    ``wire_like`` gives the autopilot exactly the telemetries a mission over the wire gives it
    (``roversim.client.SimClient`` with the Udacity starter's server): frame 0 on ``chains - 1``
    chains (the two ``open`` events; the server's connect-time ``data`` only starts the third
    chain from frame 1 on), and the last frame's telemetries, sent before the simulator
    closes, still answered by the autopilot (their answers no longer reach the simulator).
    """
    fps = float(sim.fps if fps is None else fps)
    start = (float(sim.dynamics.x), float(sim.dynamics.y))
    tel = sim.telemetry()
    wall0 = time.perf_counter()
    sent = 0
    completed = False
    while sim.time < duration - 1e-9:
        if on_frame is not None:
            on_frame(tel)
        for _ in range(chains - 1 if wire_like and sim.frame == 0 else chains):
            event, payload = autopilot.step(tel, now=sim.frame / fps)
            sent += 1
            # What Unity receives: the event as JSON text, parsed by its own JSON reader.
            packet = decode_packet(encode_event(event, payload))
            sim.apply(parse_command(packet.name, packet.data, sim.locale))
            if on_answer is not None:
                on_answer(autopilot)
        if stop_when_completed and getattr(autopilot, "completed", False):
            completed = True
            break
        tel, _ = sim.step()
    if wire_like and not completed:
        if on_frame is not None:
            on_frame(tel)
        for _ in range(chains):
            autopilot.step(tel, now=sim.frame / fps)
            sent += 1
            if on_answer is not None:
                on_answer(autopilot)
    wall = time.perf_counter() - wall0
    info = sim.info()
    summary = autopilot.summary()
    dist = math.hypot(info["x"] - start[0], info["y"] - start[1])
    completed = bool(getattr(autopilot, "completed", False))
    return {
        "mapped_percent": summary.get("mapped_percent"),
        "fidelity_percent": summary.get("fidelity_percent"),
        "rocks_located": summary.get("rocks_located"),
        "rocks_collected": info["samples_collected"],
        "samples": sim.initial_sample_count,
        "completed": completed,
        "completed_at": summary.get("completed_at"),
        "returned_home": completed and dist <= 3.0,
        "distance_to_start": round(dist, 2),
        "sim_time": round(sim.time, 2),
        "frames": sim.frame,
        "telemetries_sent": sent,
        "distance_driven": info["distance"],
        "time_stuck": round(info["time_stuck"], 2),
        "collisions": info["collisions"],
        "frozen_forever": info["frozen_forever"],
        "pickups_requested": info["pickups_requested"],
        "wall_time": round(wall, 2),
        "speedup": round(sim.time / wall, 1) if wall > 0 else None,
        "work_ms_median": summary.get("work_ms_median"),
        "work_ms_p99": summary.get("work_ms_p99"),
        "work_cpu_ms_median": summary.get("work_cpu_ms_median"),
        "work_cpu_ms_p99": summary.get("work_cpu_ms_p99"),
        "mode": summary.get("mode"),
        "go_home_reason": summary.get("go_home_reason"),
        "recoveries": summary.get("recoveries"),
    }


# --------------------------------------------------------------------------- #
# Worlds and one mission
# --------------------------------------------------------------------------- #
def build_world(world: Path | None = None, spawn_points: Path | None = None, seed: int = 0,
                generate: int | None = None, start: tuple[float, float] | None = None):
    """The world as ``python -m roversim`` builds it: ``World.from_map_bw(world, spawn_points,
    seed=seed, start_pos=start)`` for a map file, ``World.generate(generate)`` for a generated
    seed, else ``World.default()`` (from the set-up cache). ``start`` (x, y m) is only used with
    a map file."""
    from .simulator import _cached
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


def mission(autopilot: str = "explorer", seed: int = 0, duration: float = 900.0,
            world: Path | None = None, spawn_points: Path | None = None,
            generate: int | None = None, chains: int = CHAINS, fps: float = 30.0,
            n_samples: int | None = None, options: dict | None = None,
            start: tuple[float, float] | None = None) -> dict:
    """Build the world and the autopilot, run one mission, return its report."""
    from rover_drive import autopilot_class

    from .simulator import RoverSim

    w = build_world(world, spawn_points, seed, generate, start)
    kwargs = {} if n_samples is None else {"n_samples": n_samples}
    sim = RoverSim(w, fps=fps, **kwargs)
    sim.reset(seed=seed)
    cls = autopilot_class(autopilot)
    extra = dict(options or {})
    if autopilot != "report":
        extra.setdefault("fps", fps)
    pilot = cls.create(ground_truth_of(w), **extra) if extra else cls.create(ground_truth_of(w))
    report = run_inprocess(pilot, sim, duration, chains=chains, fps=fps)
    report.update({"seed": seed, "world": w.name, "autopilot": autopilot})
    sim.close()
    return report


def _mission_kwargs(args: argparse.Namespace, seed: int) -> dict:
    options = {}
    if args.time_budget is not None:
        options["time_budget"] = args.time_budget
    return dict(autopilot=args.autopilot, seed=seed, duration=args.duration, world=args.world,
                spawn_points=args.spawn_points, generate=args.generate, chains=args.chains,
                fps=args.fps, n_samples=args.samples, options=options, start=args.start)


def _run(kwargs: dict) -> dict:
    logging.getLogger("rover_drive").setLevel(logging.WARNING)
    return mission(**kwargs)


def parse_seeds(text: str) -> list[int]:
    """'0-9' or '0,3,5' or '4' -> list of ints."""
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out.extend(range(int(a), int(b) + 1))
        elif part.strip():
            out.append(int(part))
    return out


COLUMNS = ("seed", "mapped_percent", "fidelity_percent", "rocks_located", "rocks_collected",
           "completed", "completed_at", "returned_home", "distance_to_start", "time_stuck",
           "work_ms_median", "work_ms_p99", "wall_time", "speedup")


def table(reports: list[dict]) -> str:
    """A plain-text table of mission reports with mean and worst rows."""
    head = ["seed", "mapped", "fid", "loc", "coll", "done", "at_s", "home", "dist", "stuck_s",
            "ms_med", "ms_p99", "wall_s", "x"]
    rows = [[str(r.get(c)) for c in COLUMNS] for r in reports]
    if len(reports) > 1:
        def vals(key):
            return [float(r[key]) for r in reports if r.get(key) is not None]

        def mean(key):
            v = vals(key)
            return f"{np.mean(v):.1f}" if v else "-"

        n = len(reports)
        rows.append(["mean", mean("mapped_percent"), mean("fidelity_percent"), mean("rocks_located"),
                     mean("rocks_collected"), f"{sum(bool(r['completed']) for r in reports)}/{n}",
                     mean("completed_at"), f"{sum(bool(r['returned_home']) for r in reports)}/{n}",
                     mean("distance_to_start"), mean("time_stuck"), mean("work_ms_median"),
                     mean("work_ms_p99"), mean("wall_time"), mean("speedup")])
        full = sum(r["rocks_collected"] == r["samples"] for r in reports)
        at = vals("completed_at")
        rows.append(["worst", f"{min(vals('mapped_percent')):.1f}", f"{min(vals('fidelity_percent')):.1f}",
                     f"{min(vals('rocks_located')):.0f}", f"{min(vals('rocks_collected')):.0f}",
                     f"all:{full}/{n}", f"{max(at):.1f}" if at else "-", "", 
                     f"{max(vals('distance_to_start')):.1f}", f"{max(vals('time_stuck')):.1f}",
                     f"{max(vals('work_ms_median')):.2f}", f"{max(vals('work_ms_p99')):.2f}", "", ""])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m roversim.inprocess", description=__doc__.split("\n")[0])
    p.add_argument("--autopilot", default="explorer", help="rover_drive.AUTOPILOTS name (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="sample placement / start yaw seed (default %(default)s)")
    p.add_argument("--seeds", default=None, help="sweep over seeds, e.g. 0-9 or 0,2,5")
    p.add_argument("--jobs", type=int, default=1, help="processes for a sweep (default %(default)s)")
    p.add_argument("--duration", type=float, default=900.0, help="simulated seconds at most (default %(default)s)")
    p.add_argument("--world", type=Path, default=None, help="map_bw.png of the world (default: World.default())")
    p.add_argument("--spawn-points", type=Path, default=None, help="JSON [[x, y], ...] for --world")
    p.add_argument("--start", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="start position (m) for --world (default: the map's real or most open one)")
    p.add_argument("--generate", type=int, default=None, help="drive World.generate(N) instead")
    p.add_argument("--samples", type=int, default=None, help="number of samples (default 6)")
    p.add_argument("--chains", type=int, default=CHAINS, help="telemetries per frame (default %(default)s)")
    p.add_argument("--fps", type=float, default=30.0, help="simulated frames per second (default %(default)s)")
    p.add_argument("--time-budget", type=float, default=None, help="explorer: go home after this many s")
    p.add_argument("--json", type=Path, default=None, help="also write the reports here")
    p.add_argument("-v", "--verbose", action="store_true", help="log the autopilot's events")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="%(name)s: %(message)s")
    logging.getLogger("rover_drive").setLevel(logging.WARNING)
    seeds = parse_seeds(args.seeds) if args.seeds else [args.seed]
    jobs = [_mission_kwargs(args, s) for s in seeds]
    if args.jobs > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            reports = list(pool.map(_run, jobs))
    else:
        reports = [_run(j) for j in jobs]
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(reports, indent=1) + "\n")
    if len(reports) == 1:
        print(json.dumps(reports[0], indent=1))
    print(table(reports), file=sys.stderr if len(reports) == 1 else sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
