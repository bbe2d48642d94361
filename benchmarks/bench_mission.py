"""Mission figures of the faithful autopilot, and the closed-loop speed.

Run on purpose (not a test), e.g.::

    python benchmarks/bench_mission.py                       # 5 seeds x 2 worlds x 600 s
    python benchmarks/bench_mission.py --seeds 0 1 --duration 120 --worlds default

Each run is ``rover_drive.py --sim`` (server in-process, simulator in its
own process, real sockets, deterministic lock-step). Worlds: ``default``
(the project's generated world) and ``udacity`` (Udacity's real
``map_bw.png`` with the real simulator's 33 spawn points, read from
``../shared/udacity``). Prints one line per run, then mean and worst per
world, and the speed of the closed loop (simulated / wall-clock seconds).
Writes everything as JSON with ``--out``.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
UDACITY = REPO.parent / "shared" / "udacity"
METRICS = ("mapped_percent", "fidelity_percent", "rocks_located", "rocks_collected",
           "distance_driven", "time_stuck", "distance_from_start", "speedup")


def world_args(world: str) -> list[str]:
    if world == "default":
        return []
    if world == "udacity":
        return ["--world", str(UDACITY / "calibration_images" / "map_bw.png"),
                "--spawn-points", str(UDACITY / "spawn_points.json")]
    raise ValueError(world)


def run(world: str, seed: int, duration: float, fps: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        report_path = Path(tmp) / "report.json"
        subprocess.run([sys.executable, str(REPO / "rover_drive.py"), "--sim", "--no-progress",
                        "--duration", str(duration), "--seed", str(seed), "--fps", str(fps),
                        "--snapshots", tmp, "--report", str(report_path), *world_args(world)],
                       check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return json.loads(report_path.read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--worlds", nargs="+", default=["default", "udacity"],
                        choices=["default", "udacity"], help="worlds to run (default: both)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4],
                        help="mission seeds (default: 0 1 2 3 4)")
    parser.add_argument("--duration", type=float, default=600.0,
                        help="simulated seconds per mission (default: %(default)s)")
    parser.add_argument("--fps", type=float, default=30.0,
                        help="simulated frames per second (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=None, help="write all reports as JSON here")
    args = parser.parse_args()
    if "udacity" in args.worlds and not (UDACITY / "spawn_points.json").is_file():
        parser.error(f"the udacity world needs {UDACITY}")
    results: dict[str, list[dict]] = {}
    for world in args.worlds:
        for seed in args.seeds:
            report = run(world, seed, args.duration, args.fps)
            results.setdefault(world, []).append(report)
            print(f"{world:8s} seed {seed}: mapped {report['mapped_percent']:5.1f} %  fidelity "
                  f"{report['fidelity_percent']:5.1f} %  located {report['rocks_located']}  "
                  f"collected {report['rocks_collected']}  driven {report['distance_driven']:6.1f} m  "
                  f"stuck {report['time_stuck']:5.1f} s  from start "
                  f"{report['distance_from_start']:5.1f} m  {report['speedup']:.2f}x real time"
                  + ("  PASS" if report["passes_udacity_bar"] else ""), flush=True)
    summary = {}
    for world, reports in results.items():
        summary[world] = {}
        for metric in METRICS:
            values = [r[metric] for r in reports]
            worst = max(values) if metric == "time_stuck" else min(values)
            summary[world][metric] = {"mean": round(statistics.fmean(values), 2), "worst": worst}
        summary[world]["passes"] = sum(r["passes_udacity_bar"] for r in reports)
        s = summary[world]
        print(f"{world}: mean/worst mapped {s['mapped_percent']['mean']}/{s['mapped_percent']['worst']} %, "
              f"fidelity {s['fidelity_percent']['mean']}/{s['fidelity_percent']['worst']} %, "
              f"located {s['rocks_located']['mean']}/{s['rocks_located']['worst']}, "
              f"collected {s['rocks_collected']['mean']}/{s['rocks_collected']['worst']}, "
              f"speed {s['speedup']['mean']}/{s['speedup']['worst']}x real time, "
              f"passes {s['passes']}/{len(results[world])}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"summary": summary, "runs": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
