"""``python -m roversim``: run the headless rover simulator against an autopilot server.

The simulator connects to the autopilot (e.g. ``python rover_drive.py``) like the Unity
simulator in autonomous mode, runs lock-step (``--pace realtime``: on the wall clock, as
Unity, ``--speed`` simulated seconds per wall second) for ``--duration`` simulated seconds and
prints the final report as JSON on stdout. Exit codes: 0 = run completed (even if the rover did
badly), 1 = run ended early (stall / disconnect), 2 = could not connect, 3 = bad arguments.

``python -m roversim --grade OUT_DIR [--server CMD --cwd DIR] [--seeds 0-4]`` grades a RoboND
solution instead (``roversim.grade``): it scores the map inset the solution sends.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
from pathlib import Path
from typing import Any

logger = logging.getLogger("roversim")


def _env_predict() -> str:
    value = os.environ.get("ROVERSIM_PREDICT", "on").strip().lower()
    value = {"1": "on", "yes": "on", "true": "on", "0": "off", "no": "off", "false": "off"}.get(value, value)
    return value if value in ("auto", "on", "off") else "on"


def build_parser() -> argparse.ArgumentParser:
    from .client import add_pace_options

    p = argparse.ArgumentParser(
        prog="python -m roversim",
        description="Headless imitation of the Udacity rover simulator (autonomous mode). It connects "
        "to an autopilot Socket.IO server like Unity does and prints a JSON report when done.",
    )
    p.add_argument("--host", default="127.0.0.1", help="autopilot server host (default %(default)s)")
    p.add_argument("--port", type=int, default=4567, help="autopilot server port (default %(default)s)")
    p.add_argument("--world", type=Path, default=None,
                   help="ground-truth map PNG (Udacity map_bw.png format, 200x200, white = navigable); "
                   "default: the project's generated world (World.default())")
    p.add_argument("--spawn-points", type=Path, default=None,
                   help="JSON list of [x, y] sample spawn points for --world (default: derived from the map)")
    p.add_argument("--generate", type=int, default=None, metavar="N",
                   help="drive the generated world World.generate(N) instead of the default one "
                   "(ignored with --world)")
    p.add_argument("--start", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="start position in metres for --world (default: Udacity's real start on its "
                   "map, else the most open cell near the centre of the navigable area)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed for the sample placement and the random start yaw (default: random)")
    p.add_argument("--yaw", type=float, default=None,
                   help="start yaw in degrees CCW from +x (default: the world's, else random as in Unity)")
    p.add_argument("--fps", type=float, default=30.0, help="rendered frames per simulated second (default %(default)s)")
    p.add_argument("--duration", type=float, default=600.0, help="simulated seconds to run (default %(default)s)")
    p.add_argument("--locale", default="en-US", choices=["en-US", "de-DE", "fr-FR"],
                   help="culture of the telemetry numbers and of float.Parse for commands (default %(default)s)")
    p.add_argument("--separator", default=";", choices=[";", ","],
                   help="list separator in position / samples_x / samples_y (';' = builds after 2017-05-30, "
                   "',' = older builds; default %(default)s)")
    p.add_argument("--record", type=Path, default=None, metavar="DIR",
                   help="write a Udacity training-mode recording (robot_log.csv + IMG/) of every frame to DIR")
    p.add_argument("--report", type=Path, default=None, metavar="FILE", help="also write the final report JSON to FILE")
    p.add_argument("--progress", action="store_true",
                   help="print one JSON line of progress per simulated second on stdout (sim_time, frames, "
                   "distance, samples_collected, pickups, ...)")
    p.add_argument("--connect-timeout", type=float, default=30.0,
                   help="wall-clock seconds to keep retrying the connection, like Unity (default %(default)s)")
    p.add_argument("--stall-timeout", type=float, default=10.0,
                   help="wall-clock seconds without an answer before the run stops as stalled (default %(default)s)")
    p.add_argument("--predict", choices=["auto", "on", "off"],
                   default=_env_predict(),
                   help="on: a frame's first telemetry goes out alone, the others once it is answered, "
                   "and the next frame is rendered ahead meanwhile (less wall time when a core is "
                   "free, more on a loaded machine); off: all at once, rendering when the frame is "
                   "due; auto: time both during the run and keep the faster. The run is the same "
                   "either way. Default: $ROVERSIM_PREDICT (which reaches the simulator of "
                   "rover_drive.py --sim), else on (on the idle 2-core machine a 60 s mission ran "
                   "5.5x real time with it, 4.2x without; two missions at once on 2 cores: the same)")
    add_pace_options(p, who="the server")
    p.set_defaults(pace=None)  # lockstep, or realtime with --grade (resolved in main)
    g = p.add_argument_group(
        "grading (python -m roversim --grade OUT_DIR; README, 'Grade a RoboND solution')",
        "Drive any RoboND solution's server unchanged and score the map inset it sends with "
        "Udacity's formulas: grade.json, card.png and inset.png in OUT_DIR, a one-line "
        "summary on stdout, a progress bar on stderr. --pace defaults to realtime here (a "
        "solution is judged on the frames it can answer, as in Unity); --pace lockstep is "
        "allowed and recorded in the grade. On Udacity's map (--world, recognised by its "
        "fingerprint) the real simulator's 33 spawn points and its start are used. Exit code: "
        "0 every run went its full duration, 1 a run ended early (the grade says why), 2 the "
        "server could not be started or reached, 3 bad arguments.")
    g.add_argument("--grade", type=Path, default=None, metavar="OUT_DIR",
                   help="grade the solution served on --port (or started with --server) and "
                   "write the grade into OUT_DIR")
    g.add_argument("--server", default=None, metavar="COMMAND",
                   help="start the solution's server with this command (e.g. \"python "
                   "drive_rover.py\"), wait until it listens on --port, grade, then stop it and "
                   "every process it started; '{port}' in it is replaced by --port. Its output "
                   "goes to server_stdout.log / server_stderr.log in the grade's folder")
    g.add_argument("--cwd", type=Path, default=None, metavar="DIR",
                   help="folder to run --server in (a solution's code/: the starter reads "
                   "../calibration_images/map_bw.png from there; default: the current folder)")
    g.add_argument("--seeds", default=None, metavar="SEEDS",
                   help="grade several seeds, e.g. 0-4 or 0,2,5: a fresh --server per seed (most "
                   "solutions keep their map in a module global), one subfolder seed<N> each and "
                   "summary.json (default: --seed, else 0)")
    g.add_argument("--server-timeout", type=float, default=60.0, metavar="S",
                   help="wall-clock seconds to wait for --server to listen (default %(default)s)")
    g.add_argument("--legacy", action="store_true",
                   help="put legacy/shim on the server's PYTHONPATH: it restores numpy's removed "
                   "np.float / np.int aliases and lets cv2.putText draw on float images, for "
                   "2017-era solutions on today's numpy and OpenCV; it changes no decision")
    g.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging on stderr (-vv for debug)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, stream=sys.stderr, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.fps <= 0 or args.duration <= 0:
        print("--fps and --duration must be positive", file=sys.stderr)
        return 3
    if args.pace is None:
        args.pace = "realtime" if args.grade is not None else "lockstep"
    if args.grade is None:
        for flag, given in (("--server", args.server), ("--cwd", args.cwd), ("--seeds", args.seeds),
                            ("--legacy", args.legacy)):
            if given:
                print(f"{flag} is a grading option: use it with --grade OUT_DIR", file=sys.stderr)
                return 3
    from .client import pace_errors

    problem = pace_errors(args)
    if problem:
        print(problem, file=sys.stderr)
        return 3
    speed = 1.0 if args.speed is None else args.speed

    if args.grade is not None:
        from .grade import main as grade_main

        return grade_main(args)

    from .client import SimClient
    from .simulator import build_world
    from .simulator import RoverSim

    world = build_world(args.world, args.spawn_points, seed=args.seed, generate=args.generate,
                        start=args.start)
    if args.world is None:
        for given, flag in ((args.spawn_points, "--spawn-points"), (args.start, "--start")):
            if given is not None:
                logger.warning("%s is only used with --world", flag)
    sim = RoverSim(world, fps=args.fps, locale=args.locale, separator=args.separator)
    sim.reset(seed=args.seed, yaw=args.yaw)
    start = (sim.dynamics.x, sim.dynamics.y)
    logger.info("world %s, start (%.2f, %.2f) yaw %.1f, samples %s", getattr(world, "name", "?"),
                start[0], start[1], sim.dynamics.yaw, [(s.x, s.y) for s in sim.samples])

    last_second = [-1]

    def on_frame(tel: dict[str, str] | None, info: dict[str, Any]) -> None:
        sec = int(math.floor(info["sim_time"] + 1e-9))
        if sec > last_second[0]:
            last_second[0] = sec
            print(json.dumps({
                "sim_time": round(info["sim_time"], 3), "frames": info["frame"],
                "x": round(info["x"], 3), "y": round(info["y"], 3), "yaw": round(info["yaw"], 2),
                "speed": round(info["speed"], 3), "distance": round(info["distance"], 3),
                "samples_collected": info["samples_collected"], "pickups": info["pickups_requested"],
                "picking_up": info["picking_up"], "time_stuck": round(info["time_stuck"], 2),
                "collisions": info["collisions"], "frozen_forever": info["frozen_forever"],
            }), flush=True)

    client = SimClient(sim, args.host, args.port, connect_timeout=args.connect_timeout,
                       stall_timeout=args.stall_timeout,
                       predict={"on": True, "off": False}.get(args.predict, "auto"),
                       pace=args.pace, speed=speed, chains=args.chains or 3)
    try:
        client.connect()
    except ConnectionError as exc:
        logger.error("%s", exc)
        print(json.dumps({"completed": False, "stop_reason": f"connection failed: {exc}"}), flush=True)
        return 2
    report = client.run(args.duration, on_frame=on_frame if args.progress else None, record_dir=args.record)
    report["world"] = getattr(world, "name", "")
    report["seed"] = args.seed
    text = json.dumps(report, indent=2)
    if args.report is not None:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(text + "\n")
    print(text, flush=True)
    sim.close()
    return 0 if report["completed"] else 1


if __name__ == "__main__":
    sys.exit(main())
