"""The rover autopilot server: drive the Udacity rover simulator (Autonomous Mode).

The Unity simulator connects to ``ws://127.0.0.1:4567/socket.io/?EIO=4`` and
sends ``telemetry`` events (camera JPEG, pose, samples; every value a string).
Each one is parsed into the connection's ``RoverState``, run through
``perception_step`` and ``decision_step`` and answered with exactly one event:
``data`` (throttle, brake, steering_angle as JSON strings, plus the map and
vision insets as base64 JPEG) or ``pickup``.

Usage::

    python rover_drive.py                      # serve 127.0.0.1:4567... see --help
    python rover_drive.py runs/today           # also save every frame + robot_log.csv
    python rover_drive.py --snapshots out/ --snapshot-every 10
    python rover_drive.py --sim                # headless mission, no Unity needed

This file is the command line only. The server is ``server.RoverServer`` (with the
Socket.IO compatibility layer the simulator's client needs: ``server/compat.py``), the
autopilots are plug-ins (``autopilots/``, ``explorer/``; ``--autopilot module:Class`` takes
anyone's), and ``--sim`` hands the command line to the mission (``mission/run.py``).
"""
from __future__ import annotations

import logging
import sys
import warnings

from autopilots.registry import autopilot_class, autopilot_options
from autopilots.report import warm_up
from safeguards import ground_truth_check
from server import RoverServer, start_up
from server.rover_server import PortInUse
from server.options import DEFAULT_HOST, DEFAULT_PORT, build_parser  # noqa: F401 (re-exported)
from supporting_functions import load_ground_truth

log = logging.getLogger("rover_drive")
# The issue asks for eventlet (as the starter used); its import-time
# deprecation notice is not news to our users.
warnings.filterwarnings("ignore", message=r"\s*Eventlet is deprecated")


def main(argv: list[str] | None = None) -> int:
    """Serve the simulator (or, with ``--sim``, run a headless mission); the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--sim" in argv:  # the headless mission owns its options and its run
        from mission.run import main as mission_main

        return mission_main(argv)
    args = build_parser().parse_args(argv)
    problem = start_up(args.verbose)
    if problem is not None:
        return problem
    try:
        ground_truth = load_ground_truth(args.ground_truth)
    except (OSError, ValueError) as exc:
        log.error("%s", exc)
        return 2
    try:
        cls = autopilot_class(args.autopilot)
    except ValueError as exc:
        log.error("%s", exc)
        return 2
    log.debug("compiled kernels ready in %.2f s", warm_up(ground_truth, cls))
    try:
        server = RoverServer(ground_truth, image_folder=args.image_folder,
                             snapshots=args.snapshots, snapshot_every=args.snapshot_every,
                             autopilot=args.autopilot, ground_truth_path=args.ground_truth,
                             autopilot_options=autopilot_options(cls, args.frame_rate,
                                                                 args.time_budget, args.home_by))
    except OSError as exc:  # the recording folder: found now, not mid-mission
        if args.image_folder is not None:
            log.error("cannot record into %s: %s", args.image_folder, exc)
        else:
            log.error("cannot start the server: %s", exc)
        return 2
    try:
        sock = server.listen(args.host, args.port)
    except PortInUse as exc:
        log.error("%s", exc.strerror)
        server.close()
        return 2
    except OSError as exc:
        log.error("cannot listen on %s:%d: %s", args.host, args.port, exc)
        server.close()
        return 2
    log.info("autopilot listening on %s:%d; choose Autonomous Mode in the simulator",
             args.host, args.port)
    log.info("scoring against %s%s", args.ground_truth,
             " (Udacity's map)" if ground_truth_check.is_udacity_map(ground_truth) else "")
    view = None
    if args.view:
        from liveview import start_view

        view = start_view(server, args.view_port)
    try:
        server.serve(sock)
    finally:
        if view is not None:
            view.stop()
        server.close()
        log.info("stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
