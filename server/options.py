"""The server's command-line options: ``python rover_drive.py`` takes them, and the mission
(``python rover_drive.py --sim``, ``mission/run.py``) adds its own to them."""
from __future__ import annotations

import argparse
from pathlib import Path

from autopilots.registry import AUTOPILOT_HELP, DEFAULT_AUTOPILOT
from safeguards import ground_truth_check
from supporting_functions import DEFAULT_GROUND_TRUTH

DEFAULT_HOST = "127.0.0.1"  # loopback: nobody else drives the rover
DEFAULT_PORT = 4567


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description="Autopilot server for the Udacity rover simulator (Autonomous Mode). "
                    "Start it, then choose Autonomous Mode in the simulator; or run a "
                    "headless mission with --sim.")
    parser.add_argument("image_folder", nargs="?", type=Path, default=None,
                        help="save every camera frame here (as the Udacity starter does) "
                             "plus robot_log.csv in the training-mode format, for replay.py")
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help="address to listen on (default: %(default)s, loopback only: "
                             "the simulator on this machine connects there and nobody else "
                             "can). To drive a simulator on another machine use --host "
                             "0.0.0.0 (all interfaces): anyone who can reach the port can "
                             "then drive the rover")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help="TCP port (default: %(default)s, the simulator's)")
    parser.add_argument("--ground-truth", type=Path,
                        default=ground_truth_check.default_ground_truth_path(DEFAULT_GROUND_TRUTH),
                        help="map_bw.png to score mapping against (default: $%s if set, "
                             "else the project's generated world, calibration_images/map_bw.png;"
                             " now: %%(default)s). With the Unity simulator use Udacity's "
                             "calibration_images/map_bw.png, or set it once: export "
                             "%s=path/to/map_bw.png. A ground truth that does not fit the world "
                             "driven is reported in the log and in the map inset"
                             % (ground_truth_check.ENV_VAR, ground_truth_check.ENV_VAR))
    parser.add_argument("--snapshots", type=Path, default=None, metavar="DIR",
                        help="write map.png, worldmap.npy and stats.json here (atomically), "
                             "every --snapshot-every seconds and on disconnect/Ctrl-C/SIGTERM")
    parser.add_argument("--snapshot-every", type=float, default=None, metavar="SECONDS",
                        help="period of the snapshots in wall-clock seconds (default: only "
                             "on disconnect and shutdown)")
    parser.add_argument("--autopilot", default=DEFAULT_AUTOPILOT, metavar="NAME|module:Class",
                        help=AUTOPILOT_HELP)
    parser.add_argument("--time-budget", type=float, default=None, metavar="SECONDS",
                        help="explorer: simulated seconds after which it stops exploring and "
                             "drives home (default: 750); it counts frames, never the wall clock")
    parser.add_argument("--home-by", type=float, default=None, metavar="SECONDS",
                        help="explorer: simulated seconds by which it should be home: it stops "
                             "exploring (or does not begin a rock) once its estimate of the "
                             "trip home says so (default: no deadline, only --time-budget)")
    parser.add_argument("--frame-rate", type=float, default=30.0, metavar="FPS",
                        help="explorer, with Unity: the simulator's frames per second, which "
                             "turns its frame count into simulated seconds (default: "
                             "%(default)s; --sim uses --fps)")
    parser.add_argument("--view", action="store_true",
                        help="serve a live view (camera, vision image, world map with the "
                             "track, figures) in the browser on loopback; the URL is logged")
    parser.add_argument("--view-port", type=int, default=4568, metavar="PORT",
                        help="port of the live view on 127.0.0.1 (default: %(default)s; 0 = "
                             "any free port)")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="log every frame (mode, pose, commands) and the protocol")
    parser.add_argument("--sim", action="store_true",
                        help="run a headless mission instead: this server on a free loopback "
                             "port drives roversim, no Unity needed (mission/run.py owns "
                             "the mission; 'python rover_drive.py --sim --help' lists its "
                             "options)")
    return parser
