"""Golden outputs of the report's autopilot, so that optimisations can prove they change nothing.

Two telemetry sequences are played through ``autopilots.report.ReportAutopilot`` (the report's perception
and decision, scoring and both insets), each frame **3 times in a row**, as the simulator's 3
telemetry chains deliver it:

* ``udacity``: the 283 real frames of Udacity's ``test_dataset`` (read from
  ``../shared/udacity``; never copied into the repository), as Unity telemetry strings built
  from ``robot_log.csv``;
* ``mission``: ``tests/fixtures/golden_mission/telemetry.jsonl.gz``, the exact telemetry one
  frame at a time of a headless mission that the report's autopilot drove (recorded once by
  this tool with ``--record``, in process: the same strings and the same 3 chains as over the
  wire).

For every telemetry the golden file keeps the answer's event, the three command strings and
short SHA-1s of both inset images and of the world map after the step; the final world map gets
a full SHA-256. The wall clock never enters: each step is given ``now = frame / fps``.

Usage::

    python tools/make_golden.py              # rewrite tests/fixtures/golden/*.json
    python tools/make_golden.py --record     # also re-record the mission (only on purpose!)
    python tools/make_golden.py --check      # compare with the committed files, exit 1 on a diff
"""
from __future__ import annotations

import argparse
import gzip
import hashlib
import json
import logging
import sys
from pathlib import Path
from typing import Iterator

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

UDACITY = REPO.parent / "shared" / "udacity"
GOLDEN_DIR = REPO / "tests" / "fixtures" / "golden"
MISSION_DIR = REPO / "tests" / "fixtures" / "golden_mission"
MISSION_LOG = MISSION_DIR / "telemetry.jsonl.gz"
CHAINS = 3
FPS = 30.0
# Samples reported in the real frames' telemetry: the first 6 of Udacity's spawn points
# would need the shared data; these are fixed positions inside its map.
UDACITY_SAMPLES = ((97.44, 74.65), (104.56, 80.78), (109.78, 89.84), (113.27, 12.97),
                   (122.28, 51.66), (108.99, 101.96))

log = logging.getLogger("make_golden")


def _short(data: bytes | str) -> str:
    if isinstance(data, str):
        data = data.encode("ascii")
    return hashlib.sha1(data).hexdigest()[:16]


def udacity_telemetry(dataset: Path = UDACITY / "test_dataset") -> Iterator[dict[str, str]]:
    """The real recording as Unity telemetry dicts (en-US, ';' lists), one per frame."""
    from roversim.wire import telemetry_dict
    from formats.recording import read_recording

    for row in read_recording(dataset):
        yield telemetry_dict(steering_angle=row.steer, throttle=row.throttle, brake=row.brake,
                             speed=row.speed, x=row.x, y=row.y, pitch=row.pitch, yaw=row.yaw,
                             roll=row.roll, near_sample=False, picking_up=False,
                             samples=UDACITY_SAMPLES, image_jpeg=row.image_path.read_bytes())


def mission_telemetry(path: Path = MISSION_LOG) -> Iterator[dict[str, str]]:
    """The recorded mission's telemetry dicts, one per frame."""
    with gzip.open(path, "rt", encoding="utf-8") as f:
        for line in f:
            if line.strip():
                yield json.loads(line)


def record_mission(path: Path, duration: float, seed: int) -> dict:
    """Drive ``RoverSim`` (default world) with the report's autopilot, in process, and save
    every frame's telemetry. The answers are applied as the simulator's client applies them:
    parsed like Unity, one after the other (the last one of a frame wins)."""
    from autopilots.report import ReportAutopilot as Autopilot
    from mission.inprocess import run_inprocess
    from roversim.simulator import RoverSim
    from supporting_functions import load_ground_truth, DEFAULT_GROUND_TRUTH

    sim = RoverSim()
    sim.reset(seed=seed)
    autopilot = Autopilot.create(load_ground_truth(DEFAULT_GROUND_TRUTH))
    modes: dict[str, int] = {}
    path.parent.mkdir(parents=True, exist_ok=True)

    def count_mode(pilot) -> None:
        modes[pilot.rover.mode] = modes.get(pilot.rover.mode, 0) + 1

    with gzip.open(path, "wt", encoding="utf-8", compresslevel=9) as f:
        # Each frame's telemetry is saved, then answered CHAINS times as over the wire.
        run_inprocess(autopilot, sim, duration, chains=CHAINS, fps=FPS, stop_when_completed=False,
                      on_frame=lambda tel: f.write(json.dumps(tel, separators=(",", ":")) + "\n"),
                      on_answer=count_mode)
    info = sim.info()
    return {"frames": sim.frame, "modes": modes, "pickups_sent": autopilot.pickups_sent,
            "samples_collected": info["samples_collected"], "seed": seed, "duration": duration}


def golden_of(telemetries: Iterator[dict[str, str]], ground_truth, insets: bool = True) -> dict:
    """Play each telemetry ``CHAINS`` times through a fresh ``Autopilot``; hash every answer.
    Without ``insets`` the autopilot is told that nobody sees them (``skip_insets``)."""
    import numpy as np

    from autopilots import skip_insets
    from autopilots.report import ReportAutopilot as Autopilot

    autopilot = Autopilot.create(ground_truth)
    if not insets:
        skip_insets(autopilot)
    rows = []
    frame = -1
    for frame, tel in enumerate(telemetries):
        for _ in range(CHAINS):
            event, payload = autopilot.step(tel, now=frame / FPS)
            worldmap = np.ascontiguousarray(autopilot.rover.worldmap)
            if event == "data":
                rows.append(" ".join([event, payload["throttle"], payload["brake"],
                                      payload["steering_angle"], _short(payload["inset_image1"]),
                                      _short(payload["inset_image2"]), _short(worldmap.tobytes()),
                                      autopilot.rover.mode]))
            else:
                rows.append(" ".join([event, json.dumps(payload), _short(worldmap.tobytes()),
                                      autopilot.rover.mode]))
    final = hashlib.sha256(np.ascontiguousarray(autopilot.rover.worldmap).tobytes()).hexdigest()
    return {"frames": frame + 1, "chains": CHAINS, "telemetries": len(rows),
            "bad_frames": autopilot.bad_frames, "pickups_sent": autopilot.pickups_sent,
            "final_worldmap_sha256": final, "summary": autopilot.summary(), "steps": rows}


def sequences() -> dict[str, tuple]:
    """name -> (telemetry iterator factory, ground truth), for the sequences available here."""
    from supporting_functions import DEFAULT_GROUND_TRUTH, load_ground_truth

    out = {"mission": (mission_telemetry, load_ground_truth(DEFAULT_GROUND_TRUTH))}
    if (UDACITY / "test_dataset" / "robot_log.csv").is_file():
        out["udacity"] = (udacity_telemetry,
                          load_ground_truth(UDACITY / "calibration_images" / "map_bw.png"))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Write (or --check) the report autopilot's "
                                                 "golden outputs in tests/fixtures/golden/.")
    parser.add_argument("--record", action="store_true",
                        help="re-record the golden mission's telemetry first (changes the "
                             "fixture: only when the simulator changed on purpose)")
    parser.add_argument("--duration", type=float, default=40.0,
                        help="simulated seconds of the recorded mission (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=1,
                        help="seed of the recorded mission (default: %(default)s)")
    parser.add_argument("--check", action="store_true",
                        help="compare with the committed golden files instead of writing them")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("rover_drive").setLevel(logging.WARNING)  # no per-second status lines
    from server.startup import tune_malloc

    tune_malloc()
    if args.record:
        info = record_mission(MISSION_LOG, args.duration, args.seed)
        log.info("recorded %s: %s (%.1f MB)", MISSION_LOG, info, MISSION_LOG.stat().st_size / 1e6)
    failed = False
    for name, (telemetry, truth) in sequences().items():
        golden = golden_of(telemetry(), truth)
        path = GOLDEN_DIR / f"{name}.json"
        if args.check:
            expected = json.loads(path.read_text())
            diff = [i for i, (a, b) in enumerate(zip(golden["steps"], expected["steps"])) if a != b]
            same = not diff and {k: v for k, v in golden.items() if k != "steps"} == \
                {k: v for k, v in expected.items() if k != "steps"}
            log.info("%s: %s", name, "identical" if same else
                     f"DIFFERS (first differing telemetry {diff[:1]})")
            failed |= not same
            continue
        GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(golden, indent=0) + "\n")
        log.info("%s: %d telemetries, modes %s -> %s", name, golden["telemetries"],
                 sorted({r.rsplit(" ", 1)[1] for r in golden["steps"]}), path)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
