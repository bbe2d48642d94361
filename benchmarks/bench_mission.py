"""Mission figures of the faithful autopilot, and the closed-loop speed.

Run on purpose (not a test), e.g.::

    python benchmarks/bench_mission.py                       # 5 seeds x 2 worlds x 600 s
    python benchmarks/bench_mission.py --seeds 0 1 --duration 120 --worlds default
    python benchmarks/bench_mission.py --jobs 1              # one mission at a time

Each run is ``rover_drive.py --sim`` (its ``main()``, in a fresh process of its own: the server
in that process on its own free port, the simulator in a process of its own, real sockets,
deterministic lock-step). ``--jobs N`` runs N missions at once (default: one per core); the
figures of every run are the same as in a serial sweep, only the wall-clock time differs.
Worlds: ``default`` (the project's generated world) and ``udacity`` (Udacity's real
``map_bw.png`` with the real simulator's 33 spawn points, read from ``../shared/udacity``).

Shows one progress bar over all runs (simulated seconds done / total), prints one line per run
as it finishes, then mean and worst per world, the speed of the closed loop (simulated /
wall-clock seconds, per mission) and of the whole sweep. Writes everything as JSON with
``--out``.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import multiprocessing
import os
import statistics
import sys
import tempfile
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
UDACITY = REPO.parent / "shared" / "udacity"
METRICS = ("mapped_percent", "fidelity_percent", "rocks_located", "rocks_collected",
           "distance_driven", "time_stuck", "distance_from_start", "speedup")

_progress_queue: Any = None  # in a worker: where its mission's progress goes


def world_args(world: str) -> list[str]:
    """``rover_drive.py --sim`` options for a world name."""
    if world == "default":
        return []
    if world == "udacity":
        return ["--world", str(UDACITY / "calibration_images" / "map_bw.png"),
                "--spawn-points", str(UDACITY / "spawn_points.json")]
    raise ValueError(world)


def _init_worker(queue: Any) -> None:
    global _progress_queue
    _progress_queue = queue


def run(run_id: int, world: str, seed: int, duration: float, fps: float,
        autopilot: str = "report", in_process: bool = False) -> dict:
    """One mission, as ``rover_drive.py --sim`` would run it; returns its report.

    Runs in a worker process: progress lines go to the sweep's queue as
    ``(run_id, sim_time)``; the mission's own table and JSON output are discarded.
    """
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    import rover_drive
    from roversim import mission

    queue = _progress_queue
    if queue is not None:
        mission.progress_listeners.append(
            lambda p: queue.put((run_id, float(p["sim_time"]))) if "sim_time" in p else None)
    with tempfile.TemporaryDirectory() as tmp:
        report_path = Path(tmp) / "report.json"
        argv = ["--sim", "--no-progress", "--duration", str(duration), "--seed", str(seed),
                "--fps", str(fps), "--snapshots", tmp, "--report", str(report_path),
                "--autopilot", autopilot, *world_args(world)]
        if in_process:
            argv.append("--in-process")
        sink = io.StringIO()
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            code = rover_drive.main(argv)
        if not report_path.is_file():
            raise RuntimeError(f"mission {world} seed {seed} failed (exit code {code}):\n"
                               + sink.getvalue()[-2000:])
        report = json.loads(report_path.read_text())
    report["run"] = {"world_name": world, "seed": seed, "exit_code": code,
                     "transport": "in-process" if in_process else "wire"}
    return report


def run_line(world: str, seed: int, report: dict) -> str:
    """The one-line summary of a finished run."""
    return (f"{world:8s} seed {seed}: mapped {report['mapped_percent']:5.1f} %  fidelity "
            f"{report['fidelity_percent']:5.1f} %  located {report['rocks_located']}  "
            f"collected {report['rocks_collected']}  driven {report['distance_driven']:6.1f} m  "
            f"stuck {report['time_stuck']:5.1f} s  from start "
            f"{report['distance_from_start']:5.1f} m  {report['speedup']:.2f}x real time"
            + (f"  (CPU ms/frame: {', '.join(f'{k} {v:.2f}' for k, v in cpu.items())})"
               if (cpu := report.get("cpu_ms_per_frame")) else "")
            + ("  PASS" if report["passes_udacity_bar"] else "")
            + (f"  COMPLETE at {report['completed_at']:.0f} s"
               + (" (home)" if report.get("returned_home") else " (not home)")
               if report.get("mission_completed") else ""))


def sweep(runs: list[tuple[str, int]], duration: float, fps: float, jobs: int,
          progress: bool = True, autopilot: str = "report", in_process: bool = False) -> tuple[dict[str, list[dict]], float]:
    """Run ``runs`` ((world, seed) pairs), ``jobs`` at a time, each in a fresh process.

    Returns the reports per world, in the order of ``runs``, and the wall-clock seconds.
    """
    from tqdm import tqdm

    ctx = multiprocessing.get_context("spawn")  # a clean interpreter per mission
    queue = ctx.Queue()
    done_sim = [0.0] * len(runs)
    bar = tqdm(total=len(runs) * duration, unit="sim s", desc=f"sweep ({jobs} jobs)",
               disable=not progress, file=sys.stderr,
               bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]")
    stop = threading.Event()

    def follow() -> None:  # progress lines of every running mission
        while not stop.is_set():
            try:
                run_id, sim_time = queue.get(timeout=0.1)
            except Exception:  # queue.Empty, or the queue closed at the end
                continue
            done_sim[run_id] = max(done_sim[run_id], min(sim_time, duration))
            bar.n = sum(done_sim)
            bar.refresh()

    follower = threading.Thread(target=follow, daemon=True)
    follower.start()
    reports: list[dict | None] = [None] * len(runs)
    started = time.monotonic()
    try:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker,
                                 initargs=(queue,), max_tasks_per_child=1) as pool:
            futures: dict[Future, int] = {
                pool.submit(run, i, world, seed, duration, fps, autopilot, in_process): i for i, (world, seed) in enumerate(runs)}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    i = futures[fut]
                    world, seed = runs[i]
                    report = fut.result()
                    reports[i] = report
                    done_sim[i] = duration
                    bar.n = sum(done_sim)
                    bar.refresh()
                    tqdm.write(run_line(world, seed, report), file=sys.stdout)
                    sys.stdout.flush()
    finally:
        wall = time.monotonic() - started
        stop.set()
        follower.join(timeout=1.0)
        bar.close()
    results: dict[str, list[dict]] = {}
    for (world, _seed), report in zip(runs, reports):
        results.setdefault(world, []).append(report)
    return results, wall


def summarise(results: dict[str, list[dict]]) -> dict:
    """Mean and worst of every metric per world (worst = max for time stuck, else min)."""
    summary = {}
    for world, reports in results.items():
        summary[world] = {}
        for metric in METRICS:
            values = [r[metric] for r in reports]
            worst = max(values) if metric == "time_stuck" else min(values)
            summary[world][metric] = {"mean": round(statistics.fmean(values), 2), "worst": worst}
        summary[world]["passes"] = sum(r["passes_udacity_bar"] for r in reports)
        # The explorer's challenge (issue #7): every sample collected, back home, and when.
        summary[world]["all_collected"] = sum(
            r["rocks_collected"] >= r["samples_total"] > 0 for r in reports)
        summary[world]["home"] = sum(bool(r.get("returned_home")) for r in reports)
        ends = [r["completed_at"] if r.get("mission_completed") and r.get("completed_at")
                is not None else r["sim_time"] for r in reports]
        summary[world]["completed_by"] = {"mean": round(statistics.fmean(ends), 1),
                                          "worst": max(ends)}
    return summary


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description="Mission figures of the faithful autopilot over worlds and seeds, and the "
        "closed-loop speed; missions run in parallel processes (--jobs).")
    parser.add_argument("--worlds", nargs="+", default=["default", "udacity"],
                        choices=["default", "udacity"],
                        help="worlds to run: the generated default world and/or Udacity's map "
                        "with its 33 spawn points from ../shared/udacity (default: both)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4],
                        help="mission seeds (sample placement and start yaw; default: 0 1 2 3 4)")
    parser.add_argument("--duration", type=float, default=600.0,
                        help="simulated seconds per mission (default: %(default)s)")
    parser.add_argument("--fps", type=float, default=30.0,
                        help="simulated frames per second (default: %(default)s)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                        help="missions run at the same time, each in its own processes with its "
                        "own server and port (default: the number of cores, %(default)s); the "
                        "figures do not depend on it, the wall-clock time does")
    parser.add_argument("--autopilot", choices=["report", "explorer"], default="report",
                        help="the autopilot that drives (default: %(default)s, the report's)")
    parser.add_argument("--transport", choices=["wire", "in-process", "both"], default="wire",
                        help="wire (default): real sockets, the simulator in its own process, "
                        "as with Unity; in-process: rover_drive.py --sim --in-process, the same "
                        "figures without sockets; both: each sweep both ways, their speeds "
                        "printed and their figures compared")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar (the per-run lines are still printed)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write the summary, every run's report and the sweep's timing "
                        "as JSON here")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if "udacity" in args.worlds and not (UDACITY / "spawn_points.json").is_file():
        parser.error(f"the udacity world needs {UDACITY}")
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    runs = [(world, seed) for world in args.worlds for seed in args.seeds]
    jobs = min(args.jobs, len(runs))
    transports = ["wire", "in-process"] if args.transport == "both" else [args.transport]
    sweeps = {}
    for transport in transports:
        results, wall = sweep(runs, args.duration, args.fps, jobs, progress=not args.no_progress,
                              autopilot=args.autopilot, in_process=transport == "in-process")
        summary = summarise(results)
        for world, s in summary.items():
            print(f"{world} ({transport}): mean/worst mapped {s['mapped_percent']['mean']}/"
                  f"{s['mapped_percent']['worst']} %, "
                  f"fidelity {s['fidelity_percent']['mean']}/{s['fidelity_percent']['worst']} %, "
                  f"located {s['rocks_located']['mean']}/{s['rocks_located']['worst']}, "
                  f"collected {s['rocks_collected']['mean']}/{s['rocks_collected']['worst']}, "
                  f"speed {s['speedup']['mean']}/{s['speedup']['worst']}x real time, "
                  f"passes {s['passes']}/{len(results[world])}, 6/6 collected "
                  f"{s['all_collected']}/{len(results[world])}, home {s['home']}/{len(results[world])}, "
                  f"completed by {s['completed_by']['mean']}/{s['completed_by']['worst']} s (mean/worst)")
        sim_seconds = sum(r["sim_time"] for reports in results.values() for r in reports)
        timing = {"jobs": jobs, "runs": len(runs), "wall_time": round(wall, 2),
                  "sim_seconds": round(sim_seconds, 2),
                  "throughput": round(sim_seconds / wall, 2) if wall > 0 else 0.0}
        print(f"sweep ({transport}): {len(runs)} missions, {jobs} at a time, {wall:.1f} s "
              f"wall-clock, {timing['throughput']:.2f} simulated s per wall-clock s")
        sweeps[transport] = {"summary": summary, "runs": results, "sweep": timing}
    if len(sweeps) == 2:
        keys = ("mapped_percent", "fidelity_percent", "rocks_located", "rocks_collected",
                "frames", "telemetries_sent", "distance_driven")
        same = all({k: a[k] for k in keys} == {k: b[k] for k in keys}
                   for world in sweeps["wire"]["runs"]
                   for a, b in zip(sweeps["wire"]["runs"][world], sweeps["in-process"]["runs"][world]))
        ratio = sweeps["wire"]["sweep"]["wall_time"] / max(sweeps["in-process"]["sweep"]["wall_time"], 1e-9)
        print(f"in-process vs wire: {ratio:.2f}x the speed, figures "
              f"{'identical' if same else 'DIFFERENT'}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(sweeps if len(sweeps) > 1 else sweeps[transports[0]],
                                       indent=2) + "\n")
    results = {world: [r for sw in sweeps.values() for r in sw["runs"][world]]
               for world in next(iter(sweeps.values()))["runs"]}
    failed = [r for reports in results.values() for r in reports if not r.get("completed")]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
