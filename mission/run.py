"""The one-command mission: the autopilot server drives the headless simulator.

This module owns the mission: its options (``build_parser``: the server's plus the mission's)
and its run. ``python rover_drive.py --sim`` (see ``--sim --help``) hands its command line to
``main`` here; the server (``server.RoverServer``) knows nothing of missions (completion
is this module's ``CompletionHook`` observer), and the simulator knows nothing of the
autopilot. It runs like this: the autopilot
server (``server.RoverServer``, eventlet) listens on a free loopback
port in this process, and the simulator runs as its own process,
``python -m roversim``, connecting to it exactly as the Unity simulator
would. The simulator prints one JSON line of progress per simulated second;
the server holds the map. At the end the two are merged into one report:

    mapped %, fidelity %, rocks located, rocks collected, simulated time,
    distance driven, time stuck, distance from start at the end, ...

printed as a table and as JSON (``--report out.json``), with the final
world-map snapshot in ``--snapshots DIR`` (default ``runs/sim``) and, with
``--video out.mp4``, a video of camera | vision image / map.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import resource
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from autopilots import skip_insets
from autopilots.registry import autopilot_class, autopilot_options, create_autopilot
from roversim.simulator import build_world, ground_truth_of
from server import RoverServer, save_snapshot, start_up
from roversim.client import add_pace_options, pace_argv, pace_errors
from server.options import build_parser as server_parser

from .inprocess import EXPLORER_REPORT_KEYS

log = logging.getLogger("mission")

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUTPUT = Path("runs") / "sim"

#: Called with every progress line of the simulator (one a simulated second: ``sim_time``,
#: ``frames``, ``distance``, ...), e.g. by ``python -m mission.sweep`` to drive one
#: progress bar over missions running in other processes.
progress_listeners: list[Callable[[dict], None]] = []


def world_ground_truth(world_path: Path | None, generate: int | None = None,
                       world: Any = None) -> np.ndarray:
    """The ground truth the mission is scored against: the world's own map (a ``--world``
    file, ``World.generate(N)``'s map -- of ``world`` when it is already built -- or the default
    world's ``calibration_images/map_bw.png``)."""
    from supporting_functions import DEFAULT_GROUND_TRUTH, load_ground_truth

    if world_path is None and generate is not None:
        return ground_truth_of(world if world is not None else build_world(generate=generate))
    return load_ground_truth(world_path or DEFAULT_GROUND_TRUTH)


def pace_speed(args: argparse.Namespace) -> float | None:
    """Simulated seconds per wall-clock second at ``--pace realtime`` (``--speed``, default 1);
    None in lock-step."""
    if getattr(args, "pace", "lockstep") != "realtime":
        return None
    return 1.0 if args.speed is None else float(args.speed)


def sim_command(port: int, args: argparse.Namespace, report_path: Path) -> list[str]:
    """The ``python -m roversim`` command line for this mission."""
    cmd = [sys.executable, "-m", "roversim", "--host", "127.0.0.1", "--port", str(port),
           "--seed", str(args.seed), "--fps", str(args.fps), "--duration", str(args.duration),
           "--report", str(report_path), "--progress"]
    for flag, value in (("--world", args.world), ("--spawn-points", args.spawn_points),
                        ("--generate", args.generate), ("--yaw", args.yaw),
                        ("--record", args.record)):
        if value is not None:
            cmd += [flag, str(value)]
    if args.start is not None:
        cmd += ["--start", *(str(v) for v in args.start)]
    cmd += pace_argv(args)  # lock-step (the default) passes nothing: its command is unchanged
    if args.verbose:
        cmd.append("-v")
    return cmd


class VideoHook:
    """Writes one video frame per simulated frame: the 3 telemetry chains of a
    frame carry the same image, which the autopilot keeps as one ``last_frame``."""

    def __init__(self, path: Path, fps: float):
        from formats.recording import VideoWriter

        self.writer = VideoWriter(path, fps)
        self._last_frame = None

    def __call__(self, autopilot, data: Any, event: str) -> None:
        from supporting_functions import map_view

        from formats.recording import compose_video_frame

        frame = getattr(autopilot, "last_frame", None)
        if getattr(autopilot, "telemetry", None) is None or frame is self._last_frame:
            return
        self._last_frame = frame
        rover = autopilot.rover
        warped = frame.segmentation[0]
        self.writer.write(compose_video_frame(rover.img, warped, rover.vision_image,
                                              map_view(rover)))

    def close(self) -> None:
        self.writer.close()


def quiet_autopilot_logs() -> None:
    """The per-second status lines of the server and the autopilots: only warnings."""
    for name in ("server", "autopilots", "rover_drive"):
        logging.getLogger(name).setLevel(logging.WARNING)


def _percent(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f} %"


def _or_dash(value: Any) -> str:
    return "-" if value is None else str(value)


def _ms_text(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f} ms"


def format_table(report: dict) -> str:
    """The human-readable summary of a mission report."""
    rows = [
        ("mapped", _percent(report["mapped_percent"])),
        ("fidelity", _percent(report["fidelity_percent"])),
        ("rocks located", f"{_or_dash(report['rocks_located'])} / {report['samples_total']}"),
        ("rocks collected", f"{report['rocks_collected']}"),
        ("simulated time", f"{report['sim_time']:.1f} s"),
        ("distance driven", f"{report['distance_driven']:.1f} m"),
        ("time stuck", f"{report['time_stuck']:.1f} s (commanded to move, neither moving nor "
                       "turning)"),
        ("distance from start", f"{report['distance_from_start']:.1f} m"),
        ("frames / telemetries", f"{report['frames']} / {report['telemetries_sent']}"),
        ("wall time", f"{report['wall_time']:.1f} s ({report['speedup']:.1f}x real time)"),
        ("passes Udacity bar", "yes" if report["passes_udacity_bar"] else "no"),
    ]
    if report.get("pace") == "realtime":  # which frames the autopilot answered
        frames = report.get("frames_rendered") or report["frames"]
        answered = frames - int(report.get("frames_unanswered") or 0)
        rows.insert(-2, ("pace", f"realtime, {report.get('speed') or 1:g}x wall clock "
                                 f"(clock {report.get('clock_rate') or 0:.2f}x)"))
        rows.insert(-2, ("frames answered", f"{answered} / {frames} "
                                            f"({100.0 * answered / max(1, frames):.0f} %)"))
        rows.insert(-2, ("answers per frame",
                         f"{report.get('telemetries_per_frame') or 0:.2f} (latency p50 "
                         f"{_ms_text(report.get('answer_latency_ms_p50'))}, p99 "
                         f"{_ms_text(report.get('answer_latency_ms_p99'))})"))
    if report.get("mission_completed"):
        rows.insert(-1, ("mission completed at", f"{report['completed_at']:.1f} s, "
                                                 f"{'home' if report['returned_home'] else 'not home'}"))
    width = max(len(k) for k, _ in rows)
    lines = [f"  {k.ljust(width)}  {v}" for k, v in rows]
    for warning in report.get("warnings", []):
        lines.append(f"  WARNING: {warning}")
    return "\n".join(["mission report", *lines])


def progress_postfix(stats: Any, collected: int, completed: Any = None,
                     stuck: float | None = None) -> str:
    """The progress bar's figures: the autopilot's scores (``MapStats`` or None), the samples
    collected, the time stuck (s commanded to move without moving) and, once an autopilot
    reports completion, when and whether it is home."""
    text = (f"mapped {stats.mapped:.1f}% fidelity {stats.fidelity:.1f}% located {stats.located} "
            if stats else "") + f"collected {collected}"
    if stuck is not None:
        text += f" stuck {stuck:.0f} s"
    if completed is not None:
        summary = completed.summary()
        text += (f" complete at {summary.get('completed_at') or 0:.0f} s"
                 f"{' home' if summary.get('returned_home') else ''}")
    return text


class CompletionHook:
    """Ends the mission when the autopilot reports its mission complete (``completed``).

    It closes that rover's connection, as a Unity user quitting would: the simulator sees the
    server go, stops and writes its report. Chained into the server's ``on_step`` observers.
    """

    def __init__(self, server: Any) -> None:
        self.server = server
        self.previous = server.on_step
        server.on_step = self
        self.autopilot: Any = None

    def __call__(self, autopilot: Any, data: Any, event: str) -> None:
        if self.previous is not None:
            self.previous(autopilot, data, event)
        if self.autopilot is None and autopilot.completed:
            self.autopilot = autopilot
            sid = next((s for s, a in self.server.autopilots.items() if a is autopilot), None)
            log.info("%s reports its mission complete; ending the mission", autopilot.name)
            if sid is not None:  # close the Engine.IO session after this answer has gone out
                sio = self.server.sio
                to_eio = getattr(sio.manager, "eio_sid_from_sid", None)  # python-socketio 5
                eio_sid = to_eio(sid, "/") if to_eio is not None else sid
                sio.start_background_task(sio.eio.disconnect, eio_sid)


def run_mission_inprocess(args: argparse.Namespace) -> dict:
    """``--in-process``: the same mission without sockets, in this process.

    The autopilot gets the very telemetry strings the simulator would send, on the same 3
    chains (``mission.inprocess.run_inprocess(wire_like=True)``), and its answers go through
    the same Socket.IO encoding and Unity-like parsing, so the figures are those of the wire
    mission (``tests/test_mission.py`` checks it); only the sockets and the second process are
    left out.
    """
    import datetime as _dt

    from roversim.client import _recording_writer, _write_recording_extras, record_frame
    from roversim.simulator import RoverSim

    from .inprocess import CHAINS, run_inprocess

    output = Path(args.snapshots or DEFAULT_OUTPUT)
    output.mkdir(parents=True, exist_ok=True)
    world = build_world(args.world, args.spawn_points, seed=args.seed,  # as python -m roversim
                        generate=args.generate, start=args.start)
    sim = RoverSim(world, fps=args.fps)
    sim.reset(seed=args.seed, yaw=args.yaw)
    start = (sim.dynamics.x, sim.dynamics.y)
    autopilot = create_autopilot(args.autopilot, world_ground_truth(args.world, args.generate, world),
                                 fps=args.fps, time_budget=args.time_budget,
                                 home_by=args.home_by)
    if not (args.video or args.record or args.draw_insets):
        skip_insets(autopilot)  # no Unity, no live view: nobody sees the insets
    video = VideoHook(args.video, args.fps) if args.video else None
    writer = None
    if args.record is not None:
        writer = _recording_writer(args.record, sim.separator)
        _write_recording_extras(Path(args.record), sim)
    stamp0 = _dt.datetime.now()
    bar = None
    if not args.no_progress and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=args.duration, unit="sim s", desc="mission (in process)",
                   bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]{postfix}")
    last_second = [-1]

    def on_frame(telemetry: dict) -> None:
        if writer is not None:
            record_frame(writer, sim, stamp0)
        second = int(sim.time + 1e-9)
        if second > last_second[0]:
            last_second[0] = second
            progress = {"sim_time": sim.time, "samples_collected": sim.samples_collected}
            for listener in progress_listeners:
                try:
                    listener(progress)
                except Exception:  # an observer must not stop the mission
                    log.exception("progress listener failed")
            if bar is not None:
                bar.n = min(sim.time, args.duration)
                bar.set_postfix_str(progress_postfix(
                    getattr(autopilot, "stats", None), sim.samples_collected,
                    autopilot if autopilot.completed else None, sim.time_stuck), refresh=True)

    def on_answer(pilot: Any) -> None:
        if video is not None:
            video(pilot, None, "data" if pilot.telemetry is not None else "")

    started = time.monotonic()
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    try:
        result = run_inprocess(autopilot, sim, args.duration, fps=args.fps, on_frame=on_frame,
                               on_answer=on_answer, wire_like=True)
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
        if video is not None:
            video.close()
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    info = sim.info()
    sim_report = {
        "completed": sim.time >= args.duration - 1e-9, "sim_time": round(sim.time, 6),
        "frames": sim.frame, "telemetries_sent": result["telemetries_sent"],
        "distance_driven": info["distance"],
        "distance_from_start": math.hypot(info["x"] - start[0], info["y"] - start[1]),
        "time_stuck": info["time_stuck"], "collisions": info["collisions"],
        "samples_collected": info["samples_collected"],
        "samples_remaining": len(info["samples_remaining"]),
        "frozen_forever": info["frozen_forever"], "warnings": info["warnings"],
        # lock-step in process: every frame answered; the last frame's telemetries (sent as the
        # simulator stops) are answered by the autopilot but reach no simulator
        "pace": "lockstep", "speed": None, "chains": CHAINS, "frames_rendered": sim.frame,
        "telemetries_per_frame": round(
            (result["telemetries_sent"] - (0 if result["completed"] else CHAINS)) / max(1, sim.frame), 4),
        "frames_unanswered": 0, "answer_latency_ms_p50": None, "answer_latency_ms_p99": None}
    sim.close()
    snapshot = save_snapshot(autopilot, output)
    frames = max(sim.frame, 1)
    cpu = (cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime) * 1e3 / frames
    return mission_report(args, autopilot, sim_report, {}, snapshot, time.monotonic() - started,
                          mission_completed=bool(autopilot.completed),
                          cpu_ms_per_frame={"in_process": round(cpu, 3)}, in_process=True)


def run_mission(args: argparse.Namespace) -> dict:
    """Run one mission; returns the merged report (see the module docstring)."""
    import eventlet
    from eventlet.green import subprocess as green_subprocess

    output = Path(args.snapshots or DEFAULT_OUTPUT)
    output.mkdir(parents=True, exist_ok=True)
    truth = world_ground_truth(args.world, args.generate)
    # The ground truth is the world roversim drives: no misfit check (it is for Unity).
    server = RoverServer(truth, snapshots=output, snapshot_every=args.snapshot_every,
                         autopilot=args.autopilot, check_ground_truth=False,
                         autopilot_options=autopilot_options(autopilot_class(args.autopilot),
                                                             args.fps, args.time_budget,
                                                             args.home_by))
    video = VideoHook(args.video, args.fps) if args.video else None
    if video is not None:
        server.on_step = video
    completion = CompletionHook(server)
    if args.pace == "realtime":  # as a Unity user's server: compiled before the clock runs
        from autopilots.report import warm_up

        log.debug("compiled kernels ready in %.2f s", warm_up(truth, autopilot_class(args.autopilot)))
    sock = server.listen("127.0.0.1", 0)
    port = sock.getsockname()[1]
    wsgi = eventlet.spawn(server.serve, sock, stop_signals=())
    view = None
    if args.view:
        from liveview import start_view

        view = start_view(server, args.view_port)

    report_file = Path(tempfile.mkstemp(prefix="roversim-report-", suffix=".json")[1])
    cmd = sim_command(port, args, report_file)
    log.debug("simulator: %s", " ".join(cmd))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    proc = green_subprocess.Popen(cmd, stdout=green_subprocess.PIPE, env=env, cwd=os.getcwd())

    bar = None
    if not args.no_progress and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=args.duration, unit="sim s", desc="mission",
                   bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]{postfix}")

    interrupted = False
    progress: dict = {}
    started = time.monotonic()
    cpu0 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu1 = None

    def stop_early(signum, frame):
        nonlocal interrupted
        interrupted = True
        log.warning("interrupted: stopping the simulator")
        proc.terminate()

    previous = {s: signal.signal(s, stop_early) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for line in proc.stdout:
            line = line.decode("utf-8", "replace").strip()
            if not line.startswith("{"):
                continue
            try:
                progress = json.loads(line)
            except ValueError:
                continue
            for listener in progress_listeners:
                try:
                    listener(progress)
                except Exception:  # an observer must not stop the mission
                    log.exception("progress listener failed")
            if bar is not None and "sim_time" in progress:
                stats = next(iter(server.autopilots.values()), None)
                stats = getattr(stats, "stats", None)
                bar.n = min(progress["sim_time"], args.duration)
                bar.set_postfix_str(progress_postfix(
                    stats, progress.get("samples_collected", 0), completion.autopilot,
                    progress.get("time_stuck")), refresh=True)
        returncode = proc.wait()
        cpu1 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if bar is not None:
            bar.close()
        # Let the server notice the disconnect, then stop it.
        for _ in range(50):
            if not server.autopilots:
                break
            eventlet.sleep(0.02)
        server.stop()
        wsgi.wait()
        if view is not None:
            view.stop()
        if video is not None:
            video.close()

    try:
        sim_report = json.loads(report_file.read_text()) if report_file.stat().st_size else {}
    except (OSError, ValueError):
        sim_report = {}
    finally:
        report_file.unlink(missing_ok=True)
    rovers = server.finished + list(server.autopilots.values())
    if not rovers:
        raise RuntimeError(f"the simulator never drove (exit code {returncode}); "
                           "run with -v to see its log")
    autopilot = rovers[-1]
    server.close()
    snapshot = save_snapshot(autopilot, output)
    mission_completed = completion.autopilot is not None
    wall = time.monotonic() - started
    return mission_report(args, autopilot, sim_report, progress, snapshot, wall,
                          interrupted=interrupted, returncode=returncode,
                          mission_completed=mission_completed,
                          cpu_ms_per_frame=_cpu_per_frame(cpu0, cpu1,
                                                          int(sim_report.get("frames", 0))))


def mission_report(args: argparse.Namespace, autopilot: Any, sim_report: dict, progress: dict,
                   snapshot: Path, wall: float, interrupted: bool = False,
                   returncode: int | None = 0, mission_completed: bool = False,
                   cpu_ms_per_frame: dict | None = None, in_process: bool = False) -> dict:
    """The mission report: the autopilot's scores merged with the simulator's report
    (``SimClient.report`` keys: sim_time, frames, distance_driven, time_stuck, ...)."""
    summary = autopilot.summary()
    warnings = list(sim_report.get("warnings", []))
    if interrupted:
        warnings.append("mission interrupted before its end")
    if returncode not in (0, None) and not interrupted and not mission_completed:
        warnings.append(f"simulator stopped early: {sim_report.get('stop_reason', returncode)}")
    sim_time = float(sim_report.get("sim_time", progress.get("sim_time", 0.0)))
    report = {
        # None when the autopilot does not score its map (a plug-in without a RoverState)
        "mapped_percent": summary.get("mapped_percent"),
        "fidelity_percent": summary.get("fidelity_percent"),
        "rocks_located": summary.get("rocks_located"),
        "rocks_collected": int(sim_report.get("samples_collected",
                                              summary.get("rocks_collected", 0))),
        "samples_total": samples_total(autopilot, sim_report),
        "sim_time": sim_time,
        "distance_driven": float(sim_report.get("distance_driven", progress.get("distance", 0.0))),
        "time_stuck": float(sim_report.get("time_stuck", progress.get("time_stuck", 0.0))),
        "distance_from_start": float(sim_report.get("distance_from_start", 0.0)),
        "frames": int(sim_report.get("frames", progress.get("frames", 0))),
        "telemetries_sent": int(sim_report.get("telemetries_sent", autopilot.frames)),
        "bad_frames": summary.get("bad_frames", 0),
        "pickups_sent": summary.get("pickups_sent", 0),
        "collisions": sim_report.get("collisions"),
        "frozen_forever": bool(sim_report.get("frozen_forever", False)),
        "final_mode": summary.get("mode"),
        "autopilot": args.autopilot,
        "world": str(args.world or (f"generate:{args.generate}" if args.generate is not None
                                    else "default")),
        "seed": args.seed,
        "fps": args.fps,
        # pacing (roversim.client): lockstep or realtime, and which frames got answers
        "pace": sim_report.get("pace", getattr(args, "pace", "lockstep")),
        "speed": sim_report.get("speed", pace_speed(args)),
        "chains": sim_report.get("chains", 3),
        "frames_rendered": int(sim_report.get("frames_rendered",
                                              sim_report.get("frames", progress.get("frames", 0)))),
        "telemetries_per_frame": sim_report.get("telemetries_per_frame"),
        "frames_unanswered": sim_report.get("frames_unanswered"),
        "answer_latency_ms_p50": sim_report.get("answer_latency_ms_p50"),
        "answer_latency_ms_p99": sim_report.get("answer_latency_ms_p99"),
        # simulated s per wall s from the simulator's frame 0 to its last frame (at real time
        # ~speed; the speedup below also counts the start-up of both processes)
        "clock_rate": sim_report.get("clock_rate"),
        "wall_time": round(wall, 2),
        "speedup": round(sim_time / wall, 2) if wall > 0 else 0.0,
        # where the simulator process's wall time went, ms per frame ("wait" = the server)
        "sim_timing_ms_per_frame": sim_report.get("timing_ms_per_frame"),
        # CPU time (user + system) of this process (the server) and of the simulator, ms per
        # frame: unlike the wall time, hardly affected by other load on the machine
        "cpu_ms_per_frame": cpu_ms_per_frame,
        "in_process": in_process,
        # whether the answers carried the insets (an in-process mission nobody watches skips them)
        "insets": bool(getattr(autopilot, "insets", True)),
        "completed": (bool(sim_report.get("completed", False)) or mission_completed)
        and not interrupted,
        "mission_completed": mission_completed,
        "completed_at": summary.get("completed_at"),
        "returned_home": bool(summary.get("returned_home", False)),
        # the autopilot's own work per telemetry, ms (the explorer measures its drive())
        "work_ms_median": summary.get("work_ms_median"),
        "work_ms_p99": summary.get("work_ms_p99"),
        "work_cpu_ms_median": summary.get("work_cpu_ms_median"),
        "work_cpu_ms_p99": summary.get("work_cpu_ms_p99"),
        **{key: summary.get(key) for key in EXPLORER_REPORT_KEYS},
        "snapshot": str(snapshot),
        "video": str(args.video) if args.video else None,
        "record": str(args.record) if args.record else None,
        "warnings": warnings,
    }
    report["passes_udacity_bar"] = (report["mapped_percent"] is not None
                                    and report["mapped_percent"] >= 40
                                    and (report["fidelity_percent"] or 0) >= 60
                                    and (report["rocks_located"] or 0) >= 1)
    return report


def samples_total(autopilot: Any, sim_report: dict) -> int:
    """The samples in the world: the simulator's count, else the autopilot's first telemetry."""
    if "samples_collected" in sim_report and "samples_remaining" in sim_report:
        return int(sim_report["samples_collected"]) + int(sim_report["samples_remaining"])
    rover = getattr(autopilot, "rover", None)
    return int(getattr(rover, "samples_to_find", 0))


def _cpu_per_frame(before: tuple, after: tuple | None, frames: int) -> dict | None:
    """CPU ms per frame of the server (this process) and of the simulator (the child)."""
    if after is None or frames <= 0:
        return None

    def cpu(r: Any) -> float:
        return r.ru_utime + r.ru_stime

    return {"server": round((cpu(after[0]) - cpu(before[0])) * 1e3 / frames, 3),
            "simulator": round((cpu(after[1]) - cpu(before[1])) * 1e3 / frames, 3)}


def build_parser() -> argparse.ArgumentParser:
    """``rover_drive.py``'s options (the server the mission runs) plus the mission's own."""
    parser = server_parser()
    parser.prog = "rover_drive.py --sim"
    parser.description = ("Headless mission: the autopilot server on a free loopback port drives "
                          "roversim (the Unity simulator's wire protocol, no Unity needed) for "
                          "--duration simulated seconds, then prints the report.")
    sim = parser.add_argument_group(
        "headless mission (--sim): run the autopilot against roversim, no Unity needed")
    sim.add_argument("--duration", type=float, default=600.0,
                     help="simulated seconds of the mission (default: %(default)s)")
    sim.add_argument("--world", type=Path, default=None,
                     help="ground-truth map_bw.png of the world to drive (default: the "
                          "project's generated world, calibration_images/map_bw.png)")
    sim.add_argument("--spawn-points", type=Path, default=None,
                     help="JSON list of [x, y] rock spawn points (default: the world's own)")
    sim.add_argument("--start", type=float, nargs=2, default=None, metavar=("X", "Y"),
                     help="start position in metres for --world (default: Udacity's real start "
                          "on its map, else the most open cell near the centre)")
    sim.add_argument("--generate", type=int, default=None, metavar="N",
                     help="drive the generated world World.generate(N) instead (ignored with "
                          "--world)")
    sim.add_argument("--seed", type=int, default=0,
                     help="seed of the samples and start yaw (default: %(default)s)")
    sim.add_argument("--yaw", type=float, default=None,
                     help="start yaw in degrees (default: random from the seed)")
    sim.add_argument("--fps", type=float, default=30.0,
                     help="simulated frames per second (default: %(default)s)")
    add_pace_options(sim)  # realtime: over the wire only, not with --in-process
    sim.add_argument("--in-process", action="store_true",
                     help="drive the simulator in this process, without sockets: the same "
                          "telemetry strings, 3 chains and answers as over the wire, so the same "
                          "figures, faster (the wire mission, the default, is the one that "
                          "proves Unity compatibility)")
    sim.add_argument("--draw-insets", action="store_true",
                     help="with --in-process: draw and encode the map and vision insets of every "
                          "answer although nobody sees them (by default an in-process mission "
                          "without --video or --record sends empty insets: the same commands and "
                          "figures, faster); for checking exactly that")
    sim.add_argument("--record", type=Path, default=None, metavar="DIR",
                     help="record the run as a Udacity-format recording (robot_log.csv + IMG/)")
    sim.add_argument("--report", type=Path, default=None, metavar="JSON",
                     help="also write the mission report as JSON here")
    sim.add_argument("--video", type=Path, default=None, metavar="MP4",
                     help="write a video of camera, vision image and map")
    sim.add_argument("--no-progress", action="store_true",
                     help="no progress bar (default: shown when stderr is a terminal)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """``python rover_drive.py --sim ...`` (or ``python -m mission.run ...``)."""
    args = build_parser().parse_args(argv)
    problem = start_up(args.verbose)
    if problem is not None:
        return problem
    return run_mission_from_args(args)


def run_mission_from_args(args: argparse.Namespace) -> int:
    """Entry point of ``rover_drive.py --sim``: run, print, write the report."""
    if args.duration <= 0 or args.fps <= 0:
        log.error("--duration and --fps must be positive")
        return 2
    for path, what in ((args.world, "--world"), (args.spawn_points, "--spawn-points")):
        if path is not None and not Path(path).is_file():
            log.error("%s: no such file: %s", what, path)
            return 2
    if not args.verbose:  # the progress bar and the report say it all
        quiet_autopilot_logs()
    if args.in_process and args.view:
        log.error("--view needs the server: it cannot be combined with --in-process")
        return 2
    if args.in_process and args.pace == "realtime":
        log.error("--pace realtime runs on the wall clock over real sockets, as Unity; the "
                  "in-process mission is lock-step only: drop --in-process")
        return 2
    problem = pace_errors(args)
    if problem:
        log.error("%s", problem)
        return 2
    try:
        report = run_mission_inprocess(args) if args.in_process else run_mission(args)
    except (OSError, RuntimeError, ValueError) as exc:  # ValueError: e.g. an unknown autopilot
        log.error("mission failed: %s", exc)
        return 1
    print(format_table(report), file=sys.stderr)
    text = json.dumps(report, indent=2)
    print(text)
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(text + "\n")
    return 0 if report["completed"] else 1


if __name__ == "__main__":
    sys.exit(main())
