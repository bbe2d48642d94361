"""Benchmark the sweep's backends: ``--backend ray`` against ``--backend local``, 2 jobs against 1.

Run on purpose (not a test)::

    python benchmarks/bench_sweep.py                          # 8 missions x 120 s, 3 rounds
    python benchmarks/bench_sweep.py --seeds 0-7 --duration 60 --rounds 5

Each round runs the same sweep (``python -m mission.sweep --worlds default --seeds ...``) as
``--backend local --jobs 2``, ``--backend ray --jobs 2`` (a local Ray with 2 CPUs) and, unless
``--no-serial``, ``--backend local --jobs 1`` and ``--backend ray --jobs 1``, one after the other
(the order turns each round, so that a change in the machine's load hits each one), each a
process of its own. Per configuration it prints the medians of the command's whole wall time
(the Ray backend's start and stop included), of the sweep's own wall time (from the first
mission submitted to the last report), of the backend's start-up, of the missions' CPU time
per simulated frame and of the load average while it ran, then the ratios the targets speak
of, and whether every configuration gave every run the same figures. On a machine that other
work keeps busy the wall times measure that work as much as the sweep: the missions' CPU time
per frame shows what the backend itself costs them.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mission.sweep import mission_figures  # noqa: E402

CONFIGS = {"local, 2 jobs": ("local", 2), "ray, 2 CPUs": ("ray", 2),
           "local, 1 job": ("local", 1), "ray, 1 CPU": ("ray", 1)}


def run(config: str, args: argparse.Namespace, out: Path) -> dict:
    backend, jobs = CONFIGS[config]
    cmd = [sys.executable, "-m", "mission.sweep", "--no-progress", "--worlds", "default",
           "--seeds", args.seeds, "--duration", repr(args.duration), "--autopilot", args.autopilot,
           "--backend", backend, "--jobs", str(jobs), "--out", str(out)]
    load0 = os.getloadavg()[0]
    t0 = time.monotonic()
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    total = time.monotonic() - t0
    if done.returncode != 0:
        raise SystemExit(f"{config}: exit code {done.returncode}\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    result = json.loads(out.read_text())
    cpu = [r["cpu_ms_per_frame"]["in_process"] for r in result["runs"]]
    return {"command_s": total, "sweep_s": result["sweep"]["wall_time"],
            "start_s": result["sweep"].get("backend_start", 0.0),
            # CPU ms per simulated frame of each mission (median): what a mission costs its
            # core, which the machine's other load hardly moves
            "cpu_ms_per_frame": statistics.median(cpu),
            "load": round((load0 + os.getloadavg()[0]) / 2, 1),
            "figures": [mission_figures(r) for r in result["runs"]]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python benchmarks/bench_sweep.py",
                                description="Wall time of one sweep on each backend and job count "
                                            "(medians over --rounds), and whether the figures agree.")
    p.add_argument("--seeds", default="0-7", help="the sweep's seeds (default: %(default)s: 8 missions)")
    p.add_argument("--duration", type=float, default=120.0, metavar="S",
                   help="simulated seconds per mission (default: %(default)s)")
    p.add_argument("--autopilot", default="report", help="(default: %(default)s)")
    p.add_argument("--rounds", type=int, default=3, help="rounds (default: %(default)s)")
    p.add_argument("--no-serial", action="store_true", help="leave out the 1-job configurations")
    p.add_argument("--out", type=Path, default=None, metavar="JSON", help="also write the figures here")
    args = p.parse_args(argv)
    configs = list(CONFIGS)[:2] if args.no_serial else list(CONFIGS)
    times: dict[str, list[dict]] = {c: [] for c in configs}
    figures = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for config in configs[r % len(configs):] + configs[:r % len(configs)]:
                got = run(config, args, Path(tmp) / "results.json")
                figures.append(got.pop("figures"))
                times[config].append(got)
                print(f"round {r + 1} {config:14s} command {got['command_s']:6.1f} s  sweep "
                      f"{got['sweep_s']:6.1f} s  backend start {got['start_s']:4.1f} s  CPU "
                      f"{got['cpu_ms_per_frame']:.2f} ms per frame  load {got['load']}", flush=True)
    medians = {c: {k: round(statistics.median(t[k] for t in v), 2) for k in v[0]}
               for c, v in times.items()}
    print("\nmedians over", args.rounds, "rounds")
    for config, m in medians.items():
        print(f"  {config:14s} command {m['command_s']:6.1f} s  sweep {m['sweep_s']:6.1f} s  "
              f"backend start {m['start_s']:4.1f} s  CPU {m['cpu_ms_per_frame']:.2f} ms per frame  "
              f"load {m['load']}")
    ratios = {"ray / local, 2 jobs, command": medians["ray, 2 CPUs"]["command_s"] / medians["local, 2 jobs"]["command_s"],
              "ray / local, 2 jobs, sweep": medians["ray, 2 CPUs"]["sweep_s"] / medians["local, 2 jobs"]["sweep_s"]}
    if not args.no_serial:
        for backend, two, one in (("local", "local, 2 jobs", "local, 1 job"), ("ray", "ray, 2 CPUs", "ray, 1 CPU")):
            ratios[f"{backend}: 1 job / 2 jobs, command"] = medians[one]["command_s"] / medians[two]["command_s"]
            ratios[f"{backend}: 1 job / 2 jobs, sweep"] = medians[one]["sweep_s"] / medians[two]["sweep_s"]
    for name, value in ratios.items():
        print(f"  {name:36s} {value:.3f}")
    identical = all(f == figures[0] for f in figures)
    print(f"figures of every run: {'identical' if identical else 'DIFFERENT'} in all "
          f"{len(figures)} sweeps")
    if args.out is not None:
        args.out.write_text(json.dumps({"medians": medians, "ratios": ratios, "rounds": times,
                                        "identical": identical}, indent=2) + "\n")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
