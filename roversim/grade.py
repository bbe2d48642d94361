"""``python -m roversim --grade OUT_DIR``: the simulator as a grader of any RoboND solution.

The simulator drives a solution's server unchanged, as the Unity simulator does, and scores what
the solution *shows*: once per simulated second it reads the world-map inset of the solution's
last answer (``inset_image1``, the starter's layout: ``formats.inset``), recovers the cells drawn
navigable and the samples marked located, and scores them against the world's ground truth with
Udacity's formulas (``formats.scoring``). Rocks collected, distance, time stuck and the distance
from the start come from the simulator itself. Nothing here knows the autopilot side.

Per seed, OUT_DIR (or OUT_DIR/seed<N> with several seeds) gets ``grade.json`` (below,
:func:`grade_run`), ``card.png`` (``roversim.card``), ``inset.png`` (the last map inset as
received) and the server's logs when it started one; with several seeds ``summary.json``.
``--record DIR`` records each run (``DIR/seed<N>`` with several seeds). Time is simulated
seconds; positions metres in the world frame (1 px of the map = 1 m).
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from formats import scoring
from formats.inset import InsetReading, InsetUnreadable, decode_inset_image, read_map_inset

logger = logging.getLogger(__name__)

#: Where ``--grade --legacy`` finds the shim it puts on the server's PYTHONPATH.
LEGACY_SHIM = Path(__file__).resolve().parents[1] / "legacy" / "shim"


@dataclasses.dataclass
class GradeSettings:
    """What every seed of a grading shares (units: simulated s, wall s for the timeouts)."""

    out_dir: Path
    duration: float = 600.0
    fps: float = 30.0
    pace: str = "realtime"
    speed: float = 1.0
    host: str = "127.0.0.1"
    port: int = 4567
    server: str | None = None  # the command that starts the solution's server
    cwd: Path | None = None
    server_timeout: float = 60.0
    legacy: bool = False
    record: Path | None = None  # --record DIR: a recording per seed (DIR/seed<N> with several)
    connect_timeout: float = 30.0
    stall_timeout: float = 10.0
    locale: str = "en-US"
    separator: str = ";"
    progress: bool = True
    world_arg: str | None = None  # --world as given (for the grade's facts)


def parse_seeds(text: str) -> list[int]:
    """``"0-4"``, ``"0,2,5"``, ``"3"`` (or a mix, ``"0-2,7"``) -> the seeds, in order, once each."""
    seeds: list[int] = []
    for part in str(text).replace(" ", ",").split(","):
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            values = range(int(lo), int(hi) + 1) if sep else [int(lo)]
        except ValueError:
            raise ValueError(f"--seeds {text!r}: use N, N-M or N,M,...") from None
        if sep and int(hi) < int(lo):
            raise ValueError(f"--seeds {text!r}: {part} is an empty range")
        seeds.extend(v for v in values if v not in seeds)
    if not seeds:
        raise ValueError(f"--seeds {text!r} names no seed")
    return seeds


def grading_world(world: Path | None, spawn_points: Path | None, start: Sequence[float] | None,
                  generate: int | None, seed: int = 0):
    """The world to grade on: ``roversim.simulator.build_world``'s, and on Udacity's map
    (recognised by its fingerprint) the real simulator's 33 spawn points unless
    ``spawn_points`` is given (its start is the real one already)."""
    from .simulator import UDACITY_SPAWN_POINTS, build_world

    built = build_world(world, spawn_points, seed=seed, generate=generate, start=start)
    if world is not None and spawn_points is None and is_udacity(built):
        built = dataclasses.replace(built, spawn_points=np.array(UDACITY_SPAWN_POINTS, float))
    return built


def is_udacity(world: Any) -> bool:
    """Whether ``World.from_map_bw`` recognised Udacity's map by its fingerprint (it names it so)."""
    return getattr(world, "name", "") == "udacity map_bw"


# --------------------------------------------------------------------------- #
# One run
# --------------------------------------------------------------------------- #
class _Scorer:
    """The grade's figures over simulated time, from the simulator and the solution's insets."""

    def __init__(self, truth: np.ndarray, samples: list[tuple[float, float]],
                 start: tuple[float, float]) -> None:
        self.truth = truth
        self.samples = samples
        self.start = start
        self.curves: dict[str, list] = {k: [] for k in (
            "t", "mapped_percent", "fidelity_percent", "rocks_located", "rocks_collected",
            "distance_driven", "time_stuck", "distance_from_start")}
        self.first_met: dict[str, float | None] = dict.fromkeys(
            ("mapped_40", "fidelity_60", "located_1", "pass", "all_collected", "challenge"))
        self.reading: InsetReading | None = None
        self.problem: str | None = "no answer with a map inset yet"
        self.unreadable_seconds = 0
        self.problems: dict[str, int] = {}
        self._inset: object = None
        self.last_second = -1

    def read(self, inset: object) -> None:
        """Read a new inset (the same object as the last one is not read again)."""
        if inset is self._inset:
            return
        self._inset = inset
        try:
            self.reading = read_map_inset(inset, self.truth, self.samples)  # type: ignore[arg-type]
            self.problem = None
        except InsetUnreadable as exc:
            self.reading, self.problem = None, str(exc)

    def frame(self, info: dict[str, Any], inset: object) -> None:
        """After every simulated frame: the challenge's time (per frame), the figures (per
        simulated second)."""
        t = float(info["sim_time"])
        home = math.hypot(info["x"] - self.start[0], info["y"] - self.start[1])
        n = len(self.samples)
        if self.first_met["all_collected"] is None and n and info["samples_collected"] >= n:
            self.first_met["all_collected"] = round(t, 2)
        if self.first_met["challenge"] is None and scoring.challenge_met(
                info["samples_collected"], n, home):
            self.first_met["challenge"] = round(t, 2)
        second = int(math.floor(t + 1e-9))
        if second > self.last_second:
            self.last_second = second
            self.sample(t, info, inset)

    def sample(self, t: float, info: dict[str, Any], inset: object) -> None:
        """One point of the curves at simulated time ``t``."""
        self.read(inset)
        mapped = fidelity = located = None
        if self.reading is not None:
            mapped, fidelity = scoring.score_cells(self.reading.navigable, self.truth)
            located = sum(self.reading.located)
            for key, met in (("mapped_40", mapped >= scoring.PASS_MAPPED_PERCENT),
                             ("fidelity_60", fidelity >= scoring.PASS_FIDELITY_PERCENT and mapped > 0),
                             ("located_1", located >= scoring.PASS_ROCKS_LOCATED),
                             ("pass", scoring.passes(mapped, fidelity, located))):
                if met and self.first_met[key] is None:
                    self.first_met[key] = round(t, 2)
        elif t > 0:  # frame 0 has no answer yet
            self.unreadable_seconds += 1
            key = self.problem or "?"
            self.problems[key] = self.problems.get(key, 0) + 1
        c = self.curves
        if c["t"] and c["t"][-1] == round(t, 3):  # the final figures of the last second
            for values in c.values():
                values.pop()
        c["t"].append(round(t, 3))
        c["mapped_percent"].append(mapped)
        c["fidelity_percent"].append(fidelity)
        c["rocks_located"].append(located)
        c["rocks_collected"].append(info["samples_collected"])
        c["distance_driven"].append(round(info["distance"], 2))
        c["time_stuck"].append(round(info["time_stuck"], 2))
        c["distance_from_start"].append(round(math.hypot(info["x"] - self.start[0],
                                                         info["y"] - self.start[1]), 2))


def grade_run(world: Any, seed: int, settings: GradeSettings, out_dir: Path,
              record_dir: Path | None = None) -> dict[str, Any]:
    """Grade one seed: start the server (``settings.server``) or use the one on the port, drive
    ``settings.duration`` simulated s, stop the server; write ``grade.json``, ``card.png`` and
    ``inset.png`` into ``out_dir`` and return the grade; ``record_dir``: a Udacity training-mode
    recording of the run goes there.

    Raises ``server_process.ServerFailed`` when the server cannot be started and
    ConnectionError when nothing answers on the port.
    """
    from .client import SimClient
    from .server_process import ServerProcess
    from .simulator import RoverSim

    out_dir.mkdir(parents=True, exist_ok=True)
    sim = RoverSim(world, fps=settings.fps, locale=settings.locale, separator=settings.separator)
    sim.reset(seed=seed)
    start = (float(sim.dynamics.x), float(sim.dynamics.y))
    samples = [(s.x, s.y) for s in sim.samples]
    truth = np.asarray(world.nav, dtype=bool)
    scorer = _Scorer(truth, samples, start)
    server = None
    client = SimClient(sim, settings.host, settings.port, connect_timeout=settings.connect_timeout,
                       stall_timeout=settings.stall_timeout, pace=settings.pace,
                       speed=settings.speed)
    bar = None
    try:
        if settings.server:
            server = ServerProcess(settings.server, settings.cwd, settings.port, out_dir,
                                   host=settings.host,
                                   python_path=[LEGACY_SHIM] if settings.legacy else ())
            server.start(settings.server_timeout)  # raises ServerFailed (it is stopped then)
        client.connect()
        bar = _progress_bar(settings, seed)

        def on_frame(_telemetry: Any, info: dict[str, Any]) -> None:
            before = scorer.last_second
            scorer.frame(info, client.map_inset)
            if bar is not None and scorer.last_second > before:
                bar.update(scorer.last_second - bar.n)
                bar.set_postfix_str(_progress_text(scorer), refresh=False)

        report = client.run(settings.duration, on_frame=on_frame, record_dir=record_dir)
        info = sim.info()
        scorer.sample(float(info["sim_time"]), info, client.map_inset)  # the final figures
    finally:
        if bar is not None:
            bar.close()
        if server is not None:
            server.stop()
        sim.close()
    grade = _grade(world, seed, settings, report, scorer, client, server)
    _write_outputs(grade, scorer, truth, out_dir)
    return grade


def _progress_bar(settings: GradeSettings, seed: int):
    if not settings.progress:
        return None
    from tqdm import tqdm

    return tqdm(total=int(settings.duration), unit="s", desc=f"grading seed {seed}",
                file=sys.stderr, leave=False, dynamic_ncols=True)


def _progress_text(scorer: _Scorer) -> str:
    c = scorer.curves
    if c["mapped_percent"] and c["mapped_percent"][-1] is not None:
        return (f"mapped {c['mapped_percent'][-1]:.1f} % at {c['fidelity_percent'][-1]:.1f} %, "
                f"rocks {c['rocks_located'][-1]}/{c['rocks_collected'][-1]}")
    return "map inset unreadable" if scorer.problem else ""


def _grade(world: Any, seed: int, settings: GradeSettings, report: dict[str, Any],
           scorer: _Scorer, client: Any, server: Any) -> dict[str, Any]:
    """The grade (``grade.json``): JSON-ready, simulated s and m."""
    reading = scorer.reading
    c = scorer.curves
    mapped, fidelity, located = (c["mapped_percent"][-1], c["fidelity_percent"][-1],
                                 c["rocks_located"][-1])
    n = len(scorer.samples)
    home = c["distance_from_start"][-1]
    collected = report["samples_collected"]
    readable = reading is not None
    failure = None
    if not report["completed"]:
        failure = {"at_s": report["sim_time"], "reason": report["stop_reason"]}
        if server is not None:
            facts = server.facts()
            if facts["died"]:
                failure["reason"] = (f"the server died (exit code {facts['exit_code']}) at "
                                     f"{report['sim_time']:.1f} s ({report['stop_reason']})")
            failure["last_traceback"] = facts["last_traceback"]
            failure["stderr_tail"] = facts["stderr_tail"]
    passed_at = scorer.first_met["pass"]
    verdict = {
        "passed": passed_at is not None,
        "passed_at_s": passed_at,
        "challenge": scorer.first_met["challenge"] is not None,
        "challenge_at_s": scorer.first_met["challenge"],
        "first_met_s": dict(scorer.first_met),
        "rubric": (f">= {scoring.PASS_MAPPED_PERCENT:g} % mapped at >= "
                   f"{scoring.PASS_FIDELITY_PERCENT:g} % fidelity, >= "
                   f"{scoring.PASS_ROCKS_LOCATED} rock located"),
        "challenge_rule": (f"all {n} samples collected and back within "
                           f"{scoring.HOME_WITHIN_M:g} m of the start"),
    }
    if not readable and passed_at is None:
        verdict["passed"] = None  # not judged: the map could not be read
    return {
        "grader": "python -m roversim --grade",
        "world": getattr(world, "name", ""),
        "world_map": settings.world_arg,
        "seed": seed,
        "start": [round(v, 3) for v in scorer.start],
        "samples": [[round(x, 3), round(y, 3)] for x, y in scorer.samples],
        "pace": settings.pace,
        "speed": settings.speed if settings.pace == "realtime" else None,
        "fps": settings.fps,
        "duration_s": settings.duration,
        "simulated_s": report["sim_time"],
        "completed": report["completed"],
        "failure": failure,
        "frames": report["frames_rendered"],
        "frames_answered": report["frames_rendered"] - report["frames_unanswered"],
        "frames_unanswered": report["frames_unanswered"],
        "answers": report["answers"],
        "answers_per_frame": report["telemetries_per_frame"],
        "answer_latency_ms_p50": report["answer_latency_ms_p50"],
        "answer_latency_ms_p99": report["answer_latency_ms_p99"],
        "handler_errors": report["handler_errors"],
        "map": {
            "readable": readable,
            "problem": None if readable else f"could not read the map inset: {scorer.problem}",
            "mapped_percent": mapped,
            "fidelity_percent": fidelity,
            "rocks_located": located,
            "cells_shown_navigable": int(np.count_nonzero(reading.navigable)) if readable else None,
            "cells_hidden": int(np.count_nonzero(reading.hidden)) if readable else None,
            "cells_faint": reading.faint if readable else None,
            "truth_agreement": reading.truth_agreement if readable else None,
            "insets_received": client.map_insets,
            "seconds_unreadable": scorer.unreadable_seconds,
            "problems": scorer.problems,
        },
        "rocks": {"samples": n, "located": located, "collected": collected},
        "drive": {
            "distance_driven_m": report["distance_driven"],
            "time_stuck_s": round(report["time_stuck"], 2),
            "distance_from_start_m": home,
            "collisions": report["collisions"],
            "pickups_requested": report["pickups_requested"],
            "frozen_forever": report["frozen_forever"],
        },
        "verdict": verdict,
        "server": server.facts() if server is not None else None,
        "legacy_shim": settings.legacy,
        "curves": c,
    }


def summary_line(grade: dict[str, Any], where: Path | None = None) -> str:
    """The one-line summary of a grade (stdout)."""
    from .card import pace_text, verdict_text

    m = grade["map"]
    head, challenge = verdict_text(grade)
    if m["readable"]:
        figures = (f"mapped {m['mapped_percent']:.1f} % at {m['fidelity_percent']:.1f} % fidelity, "
                   f"rocks {m['rocks_located']} located")
    else:
        figures = m["problem"]
    rocks = grade["rocks"]
    pace = pace_text(grade)
    parts = [f"seed {grade['seed']}: {head}", figures,
             f"{rocks['collected']} of {rocks['samples']} collected", challenge,
             f"{grade['simulated_s']:.0f} s {pace}, {grade['frames_answered']} of "
             f"{grade['frames']} frames answered"]
    if grade["failure"]:
        parts.append(f"ended early: {grade['failure']['reason']}")
    if where is not None:
        parts.append(str(where))
    return " | ".join(parts)


def _write_outputs(grade: dict[str, Any], scorer: _Scorer, truth: np.ndarray, out_dir: Path) -> None:
    """grade.json, inset.png (the last inset as received, when it is an image) and card.png."""
    import cv2

    from .card import make_card

    inset_rgb = None
    try:
        inset_rgb = decode_inset_image(scorer._inset)  # type: ignore[arg-type]
    except InsetUnreadable:
        pass
    if inset_rgb is not None:
        cv2.imwrite(str(out_dir / "inset.png"), cv2.cvtColor(inset_rgb, cv2.COLOR_RGB2BGR))
        grade["map"]["inset_image"] = "inset.png"
    grade["card"] = "card.png"
    (out_dir / "grade.json").write_text(json.dumps(grade, indent=2) + "\n")
    make_card(grade, truth, inset_rgb, scorer.reading, out_dir / "card.png")


def summarise(grades: list[dict[str, Any]]) -> dict[str, Any]:
    """Several seeds' grades in one (``summary.json``): each seed's headline and the means."""
    rows = [{"seed": g["seed"], "passed": g["verdict"]["passed"],
             "passed_at_s": g["verdict"]["passed_at_s"], "challenge": g["verdict"]["challenge"],
             "mapped_percent": g["map"]["mapped_percent"],
             "fidelity_percent": g["map"]["fidelity_percent"],
             "rocks_located": g["map"]["rocks_located"], "rocks_collected": g["rocks"]["collected"],
             "completed": g["completed"], "failure": (g["failure"] or {}).get("reason"),
             "map_problem": g["map"]["problem"]} for g in grades]

    def mean(key: str) -> float | None:
        values = [r[key] for r in rows if r[key] is not None]
        return round(float(np.mean(values)), 2) if values else None

    return {"seeds": [r["seed"] for r in rows], "runs": rows,
            "passed": sum(1 for r in rows if r["passed"]),
            "challenge": sum(1 for r in rows if r["challenge"]),
            "mean": {k: mean(k) for k in ("mapped_percent", "fidelity_percent", "rocks_located",
                                          "rocks_collected")}}


def main(args: Any) -> int:
    """``python -m roversim --grade``: grade every seed; the exit code (0: every run went its
    full duration; 1: a run ended early, e.g. the server died or stalled, its grade says why;
    2: the server could not be started or reached; 3: bad arguments)."""
    from .server_process import ServerFailed

    try:
        seeds = parse_seeds(args.seeds) if args.seeds is not None else [args.seed or 0]
    except ValueError as exc:
        logger.error("%s", exc)
        return 3
    if args.legacy and not args.server:
        logger.error("--legacy puts the shim on the PYTHONPATH of the server --server starts: "
                     "give --server too")
        return 3
    if args.cwd is not None and not args.server:
        logger.error("--cwd is the folder --server runs in: give --server too")
        return 3
    if not args.server and len(seeds) > 1:
        logger.warning("without --server one server gets every seed; a solution that keeps its "
                       "map in a module global carries it from seed to seed")
    settings = GradeSettings(
        out_dir=args.grade, duration=args.duration, fps=args.fps, pace=args.pace,
        speed=1.0 if args.speed is None else args.speed, host=args.host, port=args.port,
        server=args.server, cwd=args.cwd, server_timeout=args.server_timeout, legacy=args.legacy,
        record=args.record, connect_timeout=args.connect_timeout,
        stall_timeout=args.stall_timeout, locale=args.locale, separator=args.separator,
        progress=not args.no_progress, world_arg=str(args.world) if args.world else None)
    try:
        world = grading_world(args.world, args.spawn_points, args.start, args.generate)
    except (OSError, ValueError) as exc:
        logger.error("cannot build the world: %s", exc)
        return 3
    grades = []
    code = 0
    for seed in seeds:
        several = len(seeds) > 1
        out = settings.out_dir / f"seed{seed}" if several else settings.out_dir
        record = settings.record / f"seed{seed}" if several and settings.record else settings.record
        try:
            grade = grade_run(world, seed, settings, out, record)
        except ServerFailed as exc:
            logger.error("seed %d: %s", seed, exc)
            _write_failure(out, seed, settings, str(exc))
            print(f"seed {seed}: NOT GRADED | {exc.summary} | {out}", flush=True)
            code = 2
            continue
        except ConnectionError as exc:
            logger.error("seed %d: %s (is the solution's server running on port %d?)", seed, exc,
                         settings.port)
            _write_failure(out, seed, settings, str(exc))
            print(f"seed {seed}: NOT GRADED | no server on port {settings.port} | {out}", flush=True)
            code = 2
            continue
        grades.append(grade)
        print(summary_line(grade, out / "grade.json"), flush=True)
        if not grade["completed"]:
            code = max(code, 1)
    if len(seeds) > 1 and grades:
        summary = summarise(grades)
        (settings.out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        mean = summary["mean"]
        print(f"{len(grades)} of {len(seeds)} seeds graded: passed {summary['passed']}, "
              f"challenge {summary['challenge']}; mean mapped {mean['mapped_percent']} %, "
              f"fidelity {mean['fidelity_percent']} %, rocks located {mean['rocks_located']}, "
              f"collected {mean['rocks_collected']} | {settings.out_dir / 'summary.json'}",
              flush=True)
    return code


def _write_failure(out: Path, seed: int, settings: GradeSettings, message: str) -> None:
    """grade.json for a seed that could not run at all: no figures, the reason."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "grade.json").write_text(json.dumps({
        "grader": "python -m roversim --grade", "seed": seed, "pace": settings.pace,
        "completed": False, "graded": False, "error": message,
        "server": {"command": settings.server, "cwd": str(settings.cwd) if settings.cwd else None,
                   "port": settings.port}}, indent=2) + "\n")
