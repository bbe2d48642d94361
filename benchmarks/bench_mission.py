"""Benchmark the in-process mission, the unit of every sweep: real time per core and its split.

Run on purpose (not a test)::

    python benchmarks/bench_mission.py                        # report's autopilot and explorer
    python benchmarks/bench_mission.py --autopilot report --duration 120 --repeat 5
    python benchmarks/bench_mission.py --draw-insets          # as before issue #17: every inset

Each repetition runs the mission of ``python -m mission.sweep`` (``mission.inprocess.mission``,
the wire's telemetries, 3 chains) in this process, twice:

1. unwrapped, for the totals: simulated seconds per CPU second of this process (**real time
   per core**: what one core of a sweep gives, whatever else the machine runs) and per
   wall-clock second;
2. with every stage's functions wrapped (``STAGES``), for the split: CPU ms per simulated frame
   of the renderer (ray march, colours, camera JPEG), the dynamics, the simulator's telemetry
   strings, the answers' Socket.IO round trip and Unity-like parsing (``wire``), the
   autopilot's telemetry parse and JPEG decode, its segmentation, its ``drive`` (the report's
   perception and decision, the explorer's mapping and planning), the scoring, the inset
   encoding (map view and both JPEGs), and ``other``: the rest of the loop (total minus the
   stages; the wrappers' own cost lands here and in the stages).

The missions run as a sweep's do (``mission.task``: OpenCV on one thread, glibc's allocator
tuned). Prints the medians over ``--repeat`` runs per autopilot and, with ``--out``, writes them as JSON.
The figures of every run are printed too: they are the same in each repetition (lock-step).
The benchmark runs on older checkouts as well (copy it there): a stage or option the code does
not have is left out, so ``before`` and ``after`` are measured with the same script.
"""
from __future__ import annotations

import argparse
import inspect
import json
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

import autopilots.base as base  # noqa: E402
import mission.inprocess as inprocess  # noqa: E402
try:
    import mission.task as task  # noqa: E402
except ImportError:  # a checkout before issue #17
    task = None
import roversim.camera as camera  # noqa: E402
import roversim.simulator as simulator  # noqa: E402
from autopilots.registry import autopilot_class  # noqa: E402
from bench_server import stage_clock  # noqa: E402
from server.startup import tune_malloc  # noqa: E402

#: Groups of the split as the README's speed table shows them.
GROUPS = {"renderer": ("renderer",), "dynamics": ("dynamics",),
          "autopilot perception/decision": ("decode", "segment", "drive", "scoring"),
          "inset encoding": ("insets",), "other": ("telemetry", "wire", "other")}


def stages(autopilot: str) -> dict[str, list]:
    """stage -> [(module or class, function name)] whose CPU time is that stage's."""
    return {
        "renderer": [(camera.Renderer, "render_jpeg")],
        "dynamics": [(simulator.RoverSim, "advance")],
        "telemetry": [(simulator, "telemetry_dict")],
        "wire": [(inprocess, "encode_event"), (inprocess, "decode_packet"),
                 (inprocess, "parse_command"), (simulator.RoverSim, "apply")],
        "decode": [(base, "parse_telemetry")],
        "segment": [(base, "segment")],
        "drive": [(autopilot_class(autopilot), "drive")],
        "scoring": [(base, "map_statistics")],
        "insets": [(base, "create_output_images"), (base, "encode_jpeg_b64")],
    }


def run(autopilot: str, args: argparse.Namespace) -> dict:
    """One mission, unwrapped: its report plus CPU and wall seconds."""
    options = dict(seed=args.seed, duration=args.duration, world=args.world,
                   spawn_points=args.spawn_points, generate=args.generate, wire_like=True)
    if "insets" in inspect.signature(inprocess.mission).parameters:  # code after issue #17
        options["insets"] = args.draw_insets
    cpu0, wall0 = time.process_time(), time.perf_counter()
    report = inprocess.mission(autopilot, **options)
    report["cpu_s"] = time.process_time() - cpu0
    report["total_wall_s"] = time.perf_counter() - wall0
    return report


def split(autopilot: str, args: argparse.Namespace) -> tuple[dict, dict[str, float]]:
    """One mission with the stages wrapped: its report and the CPU ms per frame of each."""
    table = stages(autopilot)
    spent = dict.fromkeys(table, 0.0)
    with stage_clock(spent, table, timer=time.process_time):
        report = run(autopilot, args)
    frames = max(1, report["frames"])
    per_frame = {stage: ms / frames for stage, ms in spent.items()}
    per_frame["other"] = report["cpu_s"] * 1e3 / frames - sum(per_frame.values())
    return report, per_frame


def bench(autopilot: str, args: argparse.Namespace) -> dict:
    """Medians over ``args.repeat`` repetitions (the first mission of the process warms up)."""
    run(autopilot, argparse.Namespace(**{**vars(args), "duration": 2.0}))  # kernels, caches
    per_core, per_wall, cpu_frame, splits = [], [], [], []
    figures = None
    for _ in range(args.repeat):
        report = run(autopilot, args)
        per_core.append(report["sim_time"] / report["cpu_s"])
        per_wall.append(report["sim_time"] / report["total_wall_s"])
        cpu_frame.append(report["cpu_s"] * 1e3 / max(1, report["frames"]))
        figures = {k: report[k] for k in ("mapped_percent", "fidelity_percent", "rocks_located",
                                          "rocks_collected", "distance_driven", "frames")}
        if not args.no_split:
            splits.append(split(autopilot, args)[1])
    result = {"autopilot": autopilot, "runs": args.repeat, "figures": figures,
              "real_time_per_core": round(statistics.median(per_core), 2),
              "real_time_wall_clock": round(statistics.median(per_wall), 2),
              "cpu_ms_per_frame": round(statistics.median(cpu_frame), 3)}
    if splits:
        stage_ms = {s: round(statistics.median(d[s] for d in splits), 3) for s in splits[0]}
        result["split_cpu_ms_per_frame"] = stage_ms
        result["groups_cpu_ms_per_frame"] = {
            group: round(sum(stage_ms.get(s, 0.0) for s in members), 3)
            for group, members in GROUPS.items()}
    return result


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python benchmarks/bench_mission.py",
        description="The in-process mission's real time per core (simulated s per CPU s) and "
                    "where its CPU time goes, per autopilot; medians over --repeat runs.")
    p.add_argument("--autopilot", nargs="+", default=["report", "explorer"],
                   metavar="NAME|module:Class", help="autopilots to measure (default: report explorer)")
    p.add_argument("--world", type=Path, default=None, metavar="PNG",
                   help="a map_bw.png to drive (default: the project's default world)")
    p.add_argument("--spawn-points", type=Path, default=None, metavar="JSON",
                   help="rock spawn points of --world")
    p.add_argument("--generate", type=int, default=None, metavar="N",
                   help="the generated world World.generate(N) instead")
    p.add_argument("--seed", type=int, default=0, help="mission seed (default: %(default)s)")
    p.add_argument("--duration", type=float, default=60.0, metavar="S",
                   help="simulated seconds per mission (default: %(default)s)")
    p.add_argument("--repeat", type=int, default=3, metavar="N",
                   help="missions per autopilot; the medians are reported (default: %(default)s)")
    p.add_argument("--draw-insets", action="store_true",
                   help="draw and encode the answers' insets, as every mission did before issue "
                        "#17 (by default an in-process mission skips them: nobody sees them)")
    p.add_argument("--no-split", action="store_true",
                   help="only the totals: no second, wrapped run for the split")
    p.add_argument("--out", type=Path, default=None, metavar="JSON", help="also write the results here")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    tune_malloc()  # as every mission process does (server.startup.start_up)
    if task is not None:  # as a sweep runs its missions since issue #17: OpenCV on one thread
        task.use_one_core()
    results = []
    for autopilot in args.autopilot:
        result = bench(autopilot, args)
        results.append(result)
        print(f"{autopilot}: {result['real_time_per_core']:.2f}x real time per core "
              f"({result['cpu_ms_per_frame']:.2f} CPU ms per frame), "
              f"{result['real_time_wall_clock']:.2f}x wall-clock; figures {result['figures']}")
        for name, key in (("groups", "groups_cpu_ms_per_frame"), ("stages", "split_cpu_ms_per_frame")):
            if key in result:
                print(f"  {name}, CPU ms per frame: " + ", ".join(
                    f"{stage} {ms:.3f}" for stage, ms in result[key].items()))
    if args.out is not None:
        args.out.write_text(json.dumps({"command": sys.argv, "results": results}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
