"""``python -m mission.sweep``: missions over worlds and seeds, in parallel, with one report.

Each run is the mission of ``python rover_drive.py --sim`` (``mission.run``), in a fresh process
of its own (``--backend local``, the default) or in a Ray task (``--backend ray``, on a local Ray
or on a cluster: ``mission.ray_backend``): over the wire (the server in that process on its own free port, ``python -m
roversim`` in another, real sockets) or in process (the same telemetries and answers without
sockets: the same figures). Time is lock-step, so the figures of a run do not depend on
``--jobs`` or on the machine; only the wall-clock time does. ``--pace realtime --speed K``
runs every mission on the wall clock instead, as Unity (over the wire only): a slow autopilot
misses frames, and the figures then depend on the machine and on ``--jobs``.

Examples::

    python -m mission.sweep --autopilot explorer --seeds 0-9 --duration 900
    python -m mission.sweep --world my_map.png --spawn-points my_spawns.json --seeds 0,2,5
    python -m mission.sweep --generate 11 23 --seeds 0 1 2 --autopilot mypkg.mod:MyAutopilot
    python -m mission.sweep --worlds default --seeds 0 3 --transport both   # wire vs in process
    python -m mission.sweep --worlds default --seeds 0-3 --pace realtime --speed 4   # as Unity
    python -m mission.sweep --backend ray --address auto --seeds 0-99   # on a Ray cluster

Shows one progress bar over all runs (simulated seconds done / total) and a line per run as it
finishes, then the table of runs, the mean / worst table per world and the sweep's speed.
``--out results.json`` keeps every run's report (plus its world, seed and transport) and the
tables' figures; ``results.csv`` beside it has one row per run.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import json
import logging
import math
import multiprocessing
import os
import statistics
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

from autopilots.registry import AUTOPILOT_HELP, DEFAULT_AUTOPILOT, autopilot_class
from mission.task import init_worker, run_one
from roversim.client import add_pace_options, pace_argv, pace_errors

log = logging.getLogger("mission.sweep")

REPO = Path(__file__).resolve().parents[1]
UDACITY = REPO.parent / "shared" / "udacity"
TRANSPORTS = ("wire", "in-process")
#: Report keys that measure the machine, not the mission: they may differ between two runs of
#: the same mission (and between the transports).
MACHINE_KEYS = ("wall_time", "speedup", "sim_timing_ms_per_frame", "cpu_ms_per_frame", "snapshot",
                "in_process", "work_ms_median", "work_ms_p99", "work_cpu_ms_median",
                "work_cpu_ms_p99", "transport", "run_wall_time", "host", "project", "insets",
                # answers and latencies: measured on the wire only (and at real time they
                # measure the machine); the lock-step frames are answered either way
                "telemetries_per_frame", "frames_unanswered", "answer_latency_ms_p50",
                "answer_latency_ms_p99", "clock_rate")


@dataclass(frozen=True)
class WorldSpec:
    """One world of the sweep: ``label`` names it in the tables; ``argv`` are its
    ``rover_drive.py --sim`` options (``--world``/``--spawn-points``/``--start`` or
    ``--generate``)."""

    label: str
    argv: tuple[str, ...] = ()


@dataclass
class Run:
    """One mission of the sweep."""

    index: int
    world: WorldSpec
    seed: int
    transport: str
    argv: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- #
# Options
# --------------------------------------------------------------------------- #
def parse_seeds(values: Sequence[str]) -> list[int]:
    """``["0-9"]``, ``["0,2,5"]`` or ``["0", "1", "2"]`` (mixed too) -> list of seeds, in order."""
    seeds: list[int] = []
    for value in values:
        for part in str(value).split(","):
            part = part.strip()
            if not part:
                continue
            head, dash, tail = part.partition("-")
            if dash and head:
                a, b = int(head), int(tail)
                if b < a:
                    raise ValueError(f"empty seed range {part!r}")
                seeds.extend(range(a, b + 1))
            else:
                seeds.append(int(part))
    if not seeds:
        raise ValueError("no seeds given")
    return seeds


class _WorldFile(argparse.Action):
    """``--world PNG [PNG ...]``: each a world; ``--spawn-points`` / ``--start`` after it
    apply to the last one."""

    def __call__(self, parser, namespace, values, option_string=None):
        worlds = list(getattr(namespace, "world_files", None) or [])
        if option_string == "--world":
            worlds += [{"map": Path(v)} for v in values]
        elif not worlds:
            parser.error(f"{option_string} applies to the --world before it; give --world first")
        elif option_string == "--spawn-points":
            worlds[-1]["spawn_points"] = Path(values)
        else:
            worlds[-1]["start"] = [float(v) for v in values]
        namespace.world_files = worlds


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m mission.sweep",
        description="Missions over worlds and seeds, several at a time, with one progress bar, "
                    "a table of runs, mean/worst per world, results.json and results.csv.",
        epilog="Worlds: any mix of --worlds, --world and --generate (default: --worlds default "
               "udacity). Each run is 'python rover_drive.py --sim' in a fresh process "
               "(--backend local) or a Ray task (--backend ray).")
    p.add_argument("--autopilot", default=DEFAULT_AUTOPILOT, metavar="NAME|module:Class",
                   help=AUTOPILOT_HELP)
    p.add_argument("--worlds", nargs="+", default=None, choices=["default", "udacity"],
                   help="named worlds: 'default' (the project's generated world) and 'udacity' "
                        "(Udacity's map_bw.png with the real simulator's 33 spawn points, read "
                        "from --udacity-dir)")
    p.add_argument("--world", nargs="+", action=_WorldFile, dest="world_files", metavar="PNG",
                   help="a map_bw.png of your own (200x200, white = navigable); repeatable")
    p.add_argument("--spawn-points", action=_WorldFile, dest="world_files", metavar="JSON",
                   help="[[x, y], ...] rock spawn points of the --world just before (default: "
                        "derived from its map)")
    p.add_argument("--start", nargs=2, action=_WorldFile, dest="world_files", metavar=("X", "Y"),
                   help="start position (m) in the --world just before (default: Udacity's real "
                        "start on its map, else the most open cell near the centre)")
    p.add_argument("--generate", nargs="+", type=int, default=[], metavar="N",
                   help="generated worlds World.generate(N), one per N")
    p.add_argument("--udacity-dir", type=Path, default=UDACITY, metavar="DIR",
                   help="Udacity's data for --worlds udacity: calibration_images/map_bw.png and "
                        "spawn_points.json (default: %(default)s)")
    p.add_argument("--seeds", nargs="+", default=["0"], metavar="SEEDS",
                   help="mission seeds (sample placement and start yaw): '0-9', '0,2,5' or "
                        "'0 1 2' (default: 0)")
    p.add_argument("--duration", type=float, default=600.0, metavar="S",
                   help="simulated seconds per mission at most (default: %(default)s); an "
                        "autopilot that reports completion ends its mission earlier")
    p.add_argument("--fps", type=float, default=30.0,
                   help="simulated frames per second (default: %(default)s)")
    p.add_argument("--time-budget", type=float, default=None, metavar="S",
                   help="for autopilots that take one (the explorer): simulated seconds after "
                        "which it heads home")
    p.add_argument("--home-by", type=float, default=None, metavar="S",
                   help="for autopilots that take one (the explorer): simulated seconds by "
                        "which it should be home (it leaves when its estimate of the trip home "
                        "says so; default: no deadline)")
    p.add_argument("--transport", choices=[*TRANSPORTS, "both"], default=None,
                   help="in-process (the default in lock-step): no sockets, the figures of the "
                        "wire mission, faster; wire (the default and the only one with --pace "
                        "realtime): real sockets, the simulator in its own process, as with "
                        "Unity; both: every run both ways, their speeds printed and their "
                        "figures compared")
    add_pace_options(p)  # realtime: every mission on the wall clock (wire only); its figures then
    # depend on the machine and on --jobs
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="missions at the same time, each in its own processes (default: the "
                        "number of cores, %(default)s); with --backend ray, the CPUs of the "
                        "local Ray it starts (a cluster joined with --address has its own); the "
                        "figures do not depend on it")
    p.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="where the missions run: local (default), a fresh process per mission "
                        "on this machine; ray, one Ray task per mission (num_cpus=1), on a "
                        "local Ray started for the sweep or on the cluster --address names "
                        "(pip install -r requirements-ray.txt; README, 'Sweeps on a cluster')")
    p.add_argument("--address", default=None, metavar="auto|HOST:PORT",
                   help="with --backend ray: join a running Ray cluster ('auto': the one 'ray "
                        "start --head' runs on this machine; HOST:PORT: its head) instead of "
                        "starting a local Ray")
    p.add_argument("--ship-project", action=argparse.BooleanOptionalAction, default=None,
                   help="with --backend ray: send the project to the workers as the job's "
                        "working_dir (default: with --address only; a local Ray's workers run "
                        "this checkout in place)")
    p.add_argument("--draw-insets", action="store_true",
                   help="in process: draw and encode every answer's insets although nobody sees "
                        "them (by default the in-process missions skip them: the same figures, "
                        "faster); for checking exactly that")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (the line per finished run is still printed)")
    p.add_argument("--out", type=Path, default=None, metavar="results.json",
                   help="write every run's report and the tables' figures as JSON here, and "
                        "one row per run as CSV beside it (same name, .csv)")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="log the sweep's own progress (the missions stay quiet)")
    return p


def world_specs(args: argparse.Namespace, parser: argparse.ArgumentParser | None = None
                ) -> list[WorldSpec]:
    """The worlds of the sweep, in the order given (named worlds, files, generated)."""
    fail = parser.error if parser is not None else _raise
    worlds: list[WorldSpec] = []
    named = args.worlds
    if named is None and not args.world_files and not args.generate:
        named = ["default", "udacity"]
    for name in named or []:
        if name == "default":
            worlds.append(WorldSpec("default"))
        else:
            truth = args.udacity_dir / "calibration_images" / "map_bw.png"
            spawns = args.udacity_dir / "spawn_points.json"
            if not (truth.is_file() and spawns.is_file()):
                fail(f"the udacity world needs {truth} and {spawns} (--udacity-dir); or sweep "
                     "--worlds default")
            worlds.append(WorldSpec("udacity", ("--world", str(truth), "--spawn-points",
                                                str(spawns))))
    labels = [Path(w["map"]).stem for w in args.world_files or []]
    for w, label in zip(args.world_files or [], labels):
        for key in ("map", "spawn_points"):
            if key in w and not Path(w[key]).is_file():
                fail(f"--{key.replace('_', '-') if key != 'map' else 'world'}: no such file: {w[key]}")
        if labels.count(label) > 1:  # two maps called map_bw.png: their folders tell them apart
            label = str(Path(w["map"]).parent.name + "/" + Path(w["map"]).name)
        argv = ["--world", str(w["map"])]
        if "spawn_points" in w:
            argv += ["--spawn-points", str(w["spawn_points"])]
        if "start" in w:
            argv += ["--start", *(repr(v) for v in w["start"])]
        worlds.append(WorldSpec(label, tuple(argv)))
    for n in args.generate:
        worlds.append(WorldSpec(f"generate:{n}", ("--generate", str(n))))
    if len({w.label for w in worlds}) != len(worlds):
        fail("a world is given twice")
    return worlds


def _raise(message: str):
    raise ValueError(message)


def transport_of(args: argparse.Namespace) -> str:
    """``--transport``, or its default: wire at ``--pace realtime``, else in-process."""
    if args.transport is not None:
        return args.transport
    return "wire" if getattr(args, "pace", "lockstep") == "realtime" else "in-process"


def plan_runs(args: argparse.Namespace, worlds: list[WorldSpec]) -> list[Run]:
    """Every (transport, world, seed) run, with its ``rover_drive.py --sim`` command line."""
    transport = transport_of(args)
    transports = list(TRANSPORTS) if transport == "both" else [transport]
    runs: list[Run] = []
    for transport in transports:
        for world in worlds:
            for seed in parse_seeds(args.seeds):
                argv = ["--sim", "--no-progress", "--autopilot", args.autopilot,
                        "--duration", repr(args.duration), "--seed", str(seed),
                        "--fps", repr(args.fps), *world.argv]
                if args.time_budget is not None:
                    argv += ["--time-budget", repr(args.time_budget)]
                if args.home_by is not None:
                    argv += ["--home-by", repr(args.home_by)]
                argv += pace_argv(args)
                if transport == "in-process":
                    argv.append("--in-process")
                if args.draw_insets:
                    argv.append("--draw-insets")
                runs.append(Run(len(runs), world, seed, transport, argv))
    return runs


# --------------------------------------------------------------------------- #
# The backends: where the missions run
# --------------------------------------------------------------------------- #
class LocalBackend:
    """``--backend local``: each mission in a fresh process of this machine, ``jobs`` at a time
    (``with LocalBackend(jobs) as backend``)."""

    name = "local"

    def __init__(self, jobs: int) -> None:
        self.jobs = jobs
        self.cpus = jobs
        self._ctx = multiprocessing.get_context("spawn")  # a clean interpreter per mission
        self.queue: Any = None

    def __enter__(self) -> "LocalBackend":
        self.queue = self._ctx.Queue()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.queue.close()

    def results(self, runs: Sequence[Run]) -> Iterator[tuple[Run, dict | BaseException]]:
        """Submit every run; yield ``(run, report or exception)`` as each finishes.

        A mission whose process dies (a crash, a kill) breaks the pool, and with it every run
        still in it. Those runs are tried again once, one at a time, so that only the one that
        dies again is reported failed ("its process died")."""
        broken: list[Run] = []
        for run, result in self._pool(runs, self.jobs):
            if isinstance(result, BrokenProcessPool):
                broken.append(run)
            else:
                yield run, result
        for run in sorted(broken, key=lambda r: r.index):  # each alone, in a pool of its own
            for run, result in self._pool([run], 1):
                if isinstance(result, BrokenProcessPool):
                    result = RuntimeError(f"its process died, on its retry alone too ({result})")
                yield run, result

    def _pool(self, runs: Sequence[Run], jobs: int) -> Iterator[tuple[Run, dict | BaseException]]:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=self._ctx,
                                 initializer=init_worker, initargs=(self.queue,),
                                 max_tasks_per_child=1) as pool:
            futures: dict[Future, Run] = {pool.submit(run_one, r.index, r.argv): r for r in runs}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    exc = fut.exception()
                    yield futures[fut], fut.result() if exc is None else exc


def open_backend(args: argparse.Namespace, jobs: int) -> Any:
    """The backend ``--backend`` names (not yet entered); SystemExit(2) when Ray is missing."""
    if args.backend == "local":
        return LocalBackend(jobs)
    try:
        from mission.ray_backend import RayBackend
    except ImportError as exc:
        log.error("--backend ray needs Ray (%s): pip install -r requirements-ray.txt", exc)
        raise SystemExit(2) from exc
    return RayBackend(jobs, address=args.address, ship_project=args.ship_project,
                      verbose=args.verbose)


def cpus(count: int) -> str:
    return f"{count} CPU" + ("" if count == 1 else "s")


def failure_report(exc: BaseException, pace: str, speed: float | None) -> dict:
    """The report of a run that failed: its error's first line and its detail."""
    text = str(exc).strip()
    return {"error": text.splitlines()[0] if text else type(exc).__name__,
            "error_detail": text[-2000:], "pace": pace, "speed": speed}


# --------------------------------------------------------------------------- #
# The sweep
# --------------------------------------------------------------------------- #
def sweep(runs: list[Run], duration: float, jobs: int, progress: bool = True,
          pace: str = "lockstep", speed: float | None = None,
          backend: Any = None) -> tuple[list[dict], float]:
    """Run ``runs`` on ``backend`` (an entered ``LocalBackend`` or ``RayBackend``; default: a
    ``LocalBackend(jobs)``); returns their reports (in the order of ``runs``; a failed run's
    report has ``error``) and the wall-clock seconds. ``pace``/``speed`` are recorded in a
    failed run's report (a finished one has its own)."""
    if backend is None:
        with LocalBackend(jobs) as local:
            return sweep(runs, duration, jobs, progress, pace, speed, local)
    from tqdm import tqdm

    queue = backend.queue
    done_sim = [0.0] * len(runs)
    where = f"{jobs} jobs" if backend.name == "local" else f"ray, {cpus(backend.cpus)}"
    bar = tqdm(total=len(runs) * duration, unit="sim s", desc=f"sweep ({where})",
               disable=not progress, file=sys.stderr,
               bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]{postfix}")
    stop = threading.Event()

    def follow() -> None:  # progress lines of every running mission
        while not stop.is_set():
            try:
                index, sim_time = queue.get(timeout=0.1)
            except Exception:  # queue.Empty, or the queue closed at the end
                continue
            done_sim[index] = max(done_sim[index], min(sim_time, duration))
            bar.n = sum(done_sim)
            bar.refresh()

    follower = threading.Thread(target=follow, daemon=True)
    follower.start()
    reports: list[dict] = [{} for _ in runs]
    started = time.monotonic()
    finished_count = 0
    try:
        for run, result in backend.results(runs):
            # the sweep goes on after a failed run; the run is reported failed
            report = result if isinstance(result, dict) else failure_report(result, pace, speed)
            report.update({"world": run.world.label, "seed": run.seed, "transport": run.transport})
            reports[run.index] = report
            done_sim[run.index] = duration
            finished_count += 1
            bar.n = sum(done_sim)
            bar.set_postfix_str(f"{finished_count}/{len(runs)} runs", refresh=True)
            tqdm.write(run_line(report), file=sys.stdout)
            sys.stdout.flush()
    finally:
        wall = time.monotonic() - started
        stop.set()
        follower.join(timeout=1.0)
        bar.close()
    return reports, wall


# --------------------------------------------------------------------------- #
# Tables
# --------------------------------------------------------------------------- #
def _fmt(value: Any, digits: int = 1) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def all_collected(report: dict) -> bool:
    return report.get("samples_total", 0) > 0 and report.get("rocks_collected", 0) >= report["samples_total"]


def completed_by(report: dict) -> float:
    """When the mission ended: the autopilot's completion time, else the simulated time."""
    if report.get("mission_completed") and report.get("completed_at") is not None:
        return float(report["completed_at"])
    return float(report.get("sim_time", 0.0))


def run_line(report: dict) -> str:
    """The one-line summary of a finished run."""
    head = f"{report['world']:10s} seed {report['seed']:<3} {report['transport']:10s}"
    if "error" in report:
        return f"{head} FAILED: {report['error']}"
    line = (f"{head} mapped {_fmt(report['mapped_percent']):>5} %  fidelity "
            f"{_fmt(report['fidelity_percent']):>5} %  located {_fmt(report['rocks_located'])}  collected "
            f"{report['rocks_collected']}/{report['samples_total']}  driven "
            f"{report['distance_driven']:6.1f} m  stuck {report['time_stuck']:5.1f} s  from start "
            f"{report['distance_from_start']:5.1f} m  {report['speedup']:.2f}x real time")
    if report.get("pace") == "realtime":
        frames = int(report.get("frames_rendered") or report.get("frames") or 0)
        answered = frames - int(report.get("frames_unanswered") or 0)
        line += f"  answered {answered}/{frames} frames"
    if report.get("passes_udacity_bar"):
        line += "  PASS"
    if report.get("mission_completed"):
        line += (f"  COMPLETE at {report['completed_at']:.0f} s"
                 + (" (home)" if report.get("returned_home") else " (not home)"))
    return line


RUN_COLUMNS = (  # header, report key (or function), digits
    ("world", "world", 0), ("seed", "seed", 0), ("transport", "transport", 0),
    ("mapped%", "mapped_percent", 1), ("fid%", "fidelity_percent", 1),
    ("located", "rocks_located", 0), ("collected", "rocks_collected", 0),
    ("all", all_collected, 0), ("done", "mission_completed", 0), ("at_s", "completed_at", 1),
    ("home", "returned_home", 0), ("from_start_m", "distance_from_start", 1),
    ("driven_m", "distance_driven", 1), ("stuck_s", "time_stuck", 1),
    ("pass", "passes_udacity_bar", 0), ("ms_med", "work_ms_median", 2),
    ("ms_p99", "work_ms_p99", 2), ("wall_s", "wall_time", 1), ("x_real", "speedup", 1),
)


def answered_percent(report: dict) -> float | None:
    """Share of the simulated frames during which an answer arrived, % (None if unknown)."""
    frames = report.get("frames_rendered") or report.get("frames")
    if not frames or report.get("frames_unanswered") is None:
        return None
    return 100.0 * (frames - report["frames_unanswered"]) / frames


#: extra columns of the run table at ``--pace realtime``: which frames the autopilot answered
REALTIME_COLUMNS = (
    ("speed", "speed", 1), ("chains", "chains", 0), ("frames", "frames_rendered", 0),
    ("unanswered", "frames_unanswered", 0), ("answered%", answered_percent, 1),
    ("ans/frame", "telemetries_per_frame", 2), ("lat_p50", "answer_latency_ms_p50", 1),
    ("lat_p99", "answer_latency_ms_p99", 1),
)


def _table(head: Sequence[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(lines)


def runs_table(reports: list[dict]) -> str:
    """Every run, one row (a failed run says so); with real-time runs, the frames answered too
    (``REALTIME_COLUMNS``)."""
    columns = RUN_COLUMNS
    if any(r.get("pace") == "realtime" for r in reports):
        columns = RUN_COLUMNS + REALTIME_COLUMNS
    rows = []
    for r in reports:
        if "error" in r:
            rows.append([r["world"], str(r["seed"]), r["transport"], "FAILED"]
                        + [""] * (len(columns) - 4))
            continue
        rows.append([_fmt(key(r) if callable(key) else r.get(key), digits)
                     for _, key, digits in columns])
    return _table([h for h, _, _ in columns], rows)


def summarise(reports: list[dict]) -> dict:
    """Mean and worst of the figures per (world, transport): worst = min for the scores, max
    for times and distances; counts of passes, 6/6, completions and homecomings."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in reports:
        groups.setdefault((r["world"], r["transport"]), []).append(r)
    summary: dict = {}
    for (world, transport), group in groups.items():
        ok = [r for r in group if "error" not in r]
        s: dict[str, Any] = {"world": world, "transport": transport, "runs": len(group),
                             "failed": len(group) - len(ok)}
        lowest_worst = ("mapped_percent", "fidelity_percent", "rocks_located", "rocks_collected",
                        "speedup")
        highest_worst = ("time_stuck", "distance_from_start", "work_ms_median", "work_ms_p99",
                         "work_cpu_ms_median", "work_cpu_ms_p99", "distance_driven")
        for key in lowest_worst + highest_worst:
            values = [float(r[key]) for r in ok if r.get(key) is not None]
            if not values:
                s[key] = None
                continue
            worst = min(values) if key in lowest_worst else max(values)
            if key == "distance_driven":  # not a fault: the worst is the shortest drive
                worst = min(values)
            s[key] = {"mean": round(statistics.fmean(values), 2), "worst": round(worst, 3)}
        ends = [completed_by(r) for r in ok]
        s["completed_by"] = ({"mean": round(statistics.fmean(ends), 1), "worst": max(ends)}
                             if ends else None)
        s["passes"] = sum(bool(r.get("passes_udacity_bar")) for r in ok)
        s["all_collected"] = sum(all_collected(r) for r in ok)
        s["mission_completed"] = sum(bool(r.get("mission_completed")) for r in ok)
        s["home"] = sum(bool(r.get("returned_home")) for r in ok)
        summary[f"{world} ({transport})"] = s
    return summary


def summary_table(summary: dict) -> str:
    """Mean / worst per world (and transport)."""
    def mw(entry: Any, digits: int = 1) -> str:
        if not entry:
            return "-"
        return f"{entry['mean']:.{digits}f} / {entry['worst']:.{digits}f}"

    head = ["world", "transport", "runs", "mapped% mean/worst", "fid% mean/worst",
            "located", "collected", "6/6", "done", "home", "ends_s mean/worst", "stuck_s",
            "pass", "ms_med max", "ms_p99 max", "x_real mean/worst"]
    rows = []
    for s in summary.values():
        n = s["runs"] - s["failed"]
        rows.append([
            s["world"], s["transport"], f"{s['runs']}" + (f" ({s['failed']} failed)" if s["failed"] else ""),
            mw(s["mapped_percent"]), mw(s["fidelity_percent"]), mw(s["rocks_located"]),
            mw(s["rocks_collected"]), f"{s['all_collected']}/{n}", f"{s['mission_completed']}/{n}",
            f"{s['home']}/{n}", mw(s["completed_by"]), mw(s["time_stuck"]), f"{s['passes']}/{n}",
            _fmt(s["work_ms_median"] and s["work_ms_median"]["worst"], 2),
            _fmt(s["work_ms_p99"] and s["work_ms_p99"]["worst"], 2), mw(s["speedup"])])
    return _table(head, rows)


def compare_transports(reports: list[dict]) -> bool | None:
    """Whether each run's mission figures are the same over the wire and in process (None when
    the sweep ran one transport only)."""
    by = {(r["world"], r["seed"], r["transport"]): r for r in reports}
    pairs = [(by[(w, s, "wire")], by[(w, s, "in-process")]) for (w, s, t) in by
             if t == "wire" and (w, s, "in-process") in by]
    if not pairs:
        return None
    return all("error" not in a and "error" not in b and mission_figures(a) == mission_figures(b)
               for a, b in pairs)


def mission_figures(report: dict) -> dict:
    """A report without the keys that measure the machine (``MACHINE_KEYS``)."""
    return {k: v for k, v in report.items() if k not in MACHINE_KEYS}


def write_csv(path: Path, reports: list[dict]) -> None:
    """One row per run: every scalar report key (lists and dicts as JSON)."""
    keys: list[str] = []
    for r in reports:
        keys += [k for k in r if k not in keys]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        for r in reports:
            writer.writerow({k: json.dumps(v) if isinstance(v, (list, dict)) else v
                             for k, v in r.items()})


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(name)s: %(message)s")
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    if args.backend != "ray" and (args.address is not None or args.ship_project is not None):
        parser.error("--address and --ship-project are options of --backend ray")
    if args.duration <= 0 or args.fps <= 0:
        parser.error("--duration and --fps must be positive")
    if args.pace == "realtime" and args.transport in ("in-process", "both"):
        parser.error(f"--pace realtime runs on the wall clock over real sockets, as Unity: use "
                     f"--transport wire (the default with it), not --transport {args.transport} "
                     "(the in-process mission is lock-step only)")
    problem = pace_errors(args)
    if problem:
        parser.error(problem)
    try:
        parse_seeds(args.seeds)
    except ValueError as exc:
        parser.error(f"--seeds: {exc}")
    try:
        autopilot_class(args.autopilot)  # a typo is reported now, not by every run
    except ValueError as exc:
        parser.error(str(exc))
    worlds = world_specs(args, parser)
    runs = plan_runs(args, worlds)
    jobs = min(args.jobs, len(runs))
    speed = (1.0 if args.speed is None else args.speed) if args.pace == "realtime" else None
    started = time.monotonic()
    with contextlib.ExitStack() as stack:
        try:
            backend = stack.enter_context(open_backend(args, jobs))
        except ConnectionError as exc:  # no Ray cluster at --address
            log.error("--address %s: %s", args.address, exc)
            return 2
        startup = time.monotonic() - started
        log.info("%d runs on the %s backend, %d CPUs (started in %.1f s)", len(runs),
                 backend.name, backend.cpus, startup)
        reports, wall = sweep(runs, args.duration, jobs, progress=not args.no_progress,
                              pace=args.pace, speed=speed, backend=backend)
    total = time.monotonic() - started
    summary = summarise(reports)
    sim_seconds = sum(float(r.get("sim_time", 0.0)) for r in reports)
    timing = {"runs": len(runs), "jobs": jobs, "backend": backend.name, "cpus": backend.cpus,
              "wall_time": round(wall, 2), "backend_start": round(startup, 2),
              "total_wall_time": round(total, 2), "sim_seconds": round(sim_seconds, 2),
              "throughput": round(sim_seconds / wall, 2) if wall > 0 else 0.0}
    print()
    print(runs_table(reports))
    print()
    print(summary_table(summary))
    print()
    at_once = f"{jobs} at a time" if backend.name == "local" else f"on {cpus(backend.cpus)} of Ray"
    print(f"sweep: {len(runs)} missions ({args.autopilot}), {at_once}, {wall:.1f} s wall-clock "
          f"({total:.1f} s with the {backend.name} backend's start and stop), "
          f"{timing['throughput']:.2f} simulated s per wall-clock s")
    identical = compare_transports(reports)
    if identical is not None:
        walls = {t: sum(float(r.get("run_wall_time", 0.0)) for r in reports if r["transport"] == t)
                 for t in TRANSPORTS}
        ratio = walls["wire"] / walls["in-process"] if walls["in-process"] > 0 else math.nan
        print(f"in-process vs wire: {ratio:.2f}x the speed (summed run wall time), figures "
              f"{'identical' if identical else 'DIFFERENT'}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        result = {"command": ["python", "-m", "mission.sweep", *(argv if argv is not None else sys.argv[1:])],
                  "autopilot": args.autopilot, "worlds": [asdict(w) for w in worlds],
                  "seeds": parse_seeds(args.seeds), "duration": args.duration, "fps": args.fps,
                  "pace": args.pace, "speed": speed,
                  "sweep": timing, "identical_transports": identical, "summary": summary,
                  "runs": reports}
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        write_csv(args.out.with_suffix(".csv"), reports)
        print(f"wrote {args.out} and {args.out.with_suffix('.csv')}")
    failed = [r for r in reports if "error" in r or not r.get("completed")]
    if identical is False:
        return 1
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
