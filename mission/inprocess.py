"""Drive ``RoverSim`` with an autopilot in one process, without sockets.

Every frame's telemetry is handed to the autopilot ``chains`` times (the Unity simulator keeps
3 request/response chains in flight), and each answer goes the way it goes over the wire: the
event is encoded as Socket.IO text (``encode_event``), decoded again (``decode_packet``), parsed
as Unity parses it (``parse_command``, in the simulator's locale) and applied; the last answer
of a frame wins, then the simulator renders the next frame. Time is lock-step and simulated,
so a mission gives the same result on any machine, only faster.

``run_inprocess(autopilot, sim, duration)`` is the loop; ``mission(...)`` builds the world and
the autopilot and runs one. ``python rover_drive.py --sim --in-process`` (``mission.run``) and
``python -m mission.sweep --transport in-process`` drive it.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Callable

from autopilots import skip_insets
from autopilots.registry import create_autopilot
from roversim.simulator import RoverSim, build_world, ground_truth_of
from roversim.wire import decode_packet, encode_event, parse_command

#: the explorer's summary fields that both mission reports (in process and over the wire,
#: ``mission.run``) carry, in this order (None for autopilots without them): the way home,
#: the recoveries, and the fallbacks taken when no frontier was reachable
EXPLORER_REPORT_KEYS = ("go_home_reason", "went_home_at", "home_eta_at_leaving",
                        "home_path_m_at_leaving", "recoveries", "loose_plans", "trail_plans",
                        "home_on_trail", "shadow_plans")

CHAINS = 3


def run_inprocess(autopilot: Any, sim: Any, duration: float, chains: int = CHAINS,
                  fps: float | None = None, stop_when_completed: bool = True,
                  on_frame: Callable[[dict[str, str]], None] | None = None,
                  on_answer: Callable[[Any], None] | None = None,
                  wire_like: bool = False) -> dict:
    """Run ``autopilot`` (any ``autopilots`` plug-in) on ``sim`` (a reset ``RoverSim``) for up
    to ``duration`` simulated seconds; returns the mission report.

    ``now`` given to ``autopilot.step`` is ``sim.frame / fps`` (``fps`` defaults to the
    simulator's), never the wall clock. ``on_frame(telemetry)`` runs once per frame before its
    chains are answered, ``on_answer(autopilot)`` after each answer. With
    ``stop_when_completed`` the run ends as soon as ``autopilot.completed`` is true.

    ``wire_like`` gives the autopilot exactly the telemetries a mission over the wire gives it
    (``roversim.client.SimClient`` with the Udacity starter's server): frame 0 on ``chains - 1``
    chains (the two ``open`` events; the server's connect-time ``data`` only starts the third
    chain from frame 1 on), and the last frame's telemetries, sent before the simulator
    closes, still answered by the autopilot (their answers no longer reach the simulator).
    """
    fps = float(sim.fps if fps is None else fps)
    start = (float(sim.dynamics.x), float(sim.dynamics.y))
    tel = sim.telemetry()
    wall0 = time.perf_counter()
    sent = 0
    completed = False
    answer, command = None, None  # the last answer's text, and the command Unity makes of it
    while sim.time < duration - 1e-9:
        if on_frame is not None:
            on_frame(tel)
        for _ in range(chains - 1 if wire_like and sim.frame == 0 else chains):
            event, payload = autopilot.step(tel, now=sim.frame / fps)
            sent += 1
            # What Unity receives: the event as JSON text, parsed by its own JSON reader (the
            # same text, as a frame's chains often answer, gives the same command).
            text = encode_event(event, payload)
            if text != answer:
                packet = decode_packet(text)
                answer, command = text, parse_command(packet.name, packet.data, sim.locale)
            sim.apply(command)
            if on_answer is not None:
                on_answer(autopilot)
        if stop_when_completed and getattr(autopilot, "completed", False):
            completed = True
            break
        sim.advance()  # sim.step() without its info(), which nobody reads here
        tel = sim.telemetry()
    if wire_like and not completed:
        if on_frame is not None:
            on_frame(tel)
        for _ in range(chains):
            autopilot.step(tel, now=sim.frame / fps)
            sent += 1
            if on_answer is not None:
                on_answer(autopilot)
    wall = time.perf_counter() - wall0
    info = sim.info()
    summary = autopilot.summary()
    dist = math.hypot(info["x"] - start[0], info["y"] - start[1])
    completed = bool(getattr(autopilot, "completed", False))
    return {
        "mapped_percent": summary.get("mapped_percent"),
        "fidelity_percent": summary.get("fidelity_percent"),
        "rocks_located": summary.get("rocks_located"),
        "rocks_collected": info["samples_collected"],
        "samples": sim.initial_sample_count,
        "completed": completed,
        "completed_at": summary.get("completed_at"),
        "returned_home": completed and dist <= 3.0,
        "distance_to_start": round(dist, 2),
        "sim_time": round(sim.time, 2),
        "frames": sim.frame,
        "telemetries_sent": sent,
        "distance_driven": info["distance"],
        "time_stuck": round(info["time_stuck"], 2),
        "collisions": info["collisions"],
        "frozen_forever": info["frozen_forever"],
        "pickups_requested": info["pickups_requested"],
        "bad_frames": summary.get("bad_frames"),
        "wall_time": round(wall, 2),
        "speedup": round(sim.time / wall, 1) if wall > 0 else None,
        "work_ms_median": summary.get("work_ms_median"),
        "work_ms_p99": summary.get("work_ms_p99"),
        "work_cpu_ms_median": summary.get("work_cpu_ms_median"),
        "work_cpu_ms_p99": summary.get("work_cpu_ms_p99"),
        "mode": summary.get("mode"),
        **{key: summary.get(key) for key in EXPLORER_REPORT_KEYS},
    }


def build_mission(autopilot: str = "explorer", seed: int = 0,
                  world: Path | None = None, spawn_points: Path | None = None,
                  generate: int | None = None, fps: float = 30.0,
                  n_samples: int | None = None, time_budget: float | None = None,
                  home_by: float | None = None,
                  start: tuple[float, float] | None = None,
                  insets: bool = False) -> tuple[RoverSim, Any]:
    """The reset simulator and the autopilot of one mission (``mission``'s arguments): the
    world from ``roversim.simulator.build_world``, the autopilot a name or ``module:Class``
    with the options it takes (``fps``, ``time_budget``, ``home_by``), its insets drawn only
    with ``insets`` (``autopilots.skip_insets``). For a caller that runs ``run_inprocess``
    itself (with its own hooks)."""
    w = build_world(world, spawn_points, seed, generate, start)
    kwargs = {} if n_samples is None else {"n_samples": n_samples}
    sim = RoverSim(w, fps=fps, **kwargs)
    sim.reset(seed=seed)
    pilot = create_autopilot(autopilot, ground_truth_of(w), fps=fps, time_budget=time_budget,
                             home_by=home_by)
    if not insets:
        skip_insets(pilot)
    return sim, pilot


def mission(autopilot: str = "explorer", seed: int = 0, duration: float = 900.0,
            world: Path | None = None, spawn_points: Path | None = None,
            generate: int | None = None, chains: int = CHAINS, fps: float = 30.0,
            n_samples: int | None = None, time_budget: float | None = None,
            home_by: float | None = None,
            start: tuple[float, float] | None = None, wire_like: bool = False,
            insets: bool = False) -> dict:
    """Build the mission (``build_mission``), run it in process, return its report
    (``run_inprocess``'s keys plus ``seed``, ``world``, ``autopilot``). The answers' insets
    are drawn only with ``insets`` (nobody sees them here)."""
    sim, pilot = build_mission(autopilot, seed, world, spawn_points, generate, fps, n_samples,
                               time_budget, home_by, start, insets)
    report = run_inprocess(pilot, sim, duration, chains=chains, fps=fps, wire_like=wire_like)
    report.update({"seed": seed, "world": sim.world.name, "autopilot": autopilot})
    sim.close()
    return report
