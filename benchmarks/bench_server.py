"""Benchmark the autopilot: server-side work per telemetry and loopback round trip.

Run on purpose (not a test): ``python benchmarks/bench_server.py``.

1. Work per telemetry, in process: parse + JPEG decode, perception, decision,
   scoring and both inset JPEGs -- everything ``Autopilot.step`` does for one
   ``telemetry`` event -- over the frames of a recording (the real Udacity
   ``test_dataset`` when ``../shared/udacity`` is there, else frames rendered
   by the headless simulator). Prints the median and p95 per stage.
2. Round trip over loopback: ``rover_drive.py`` in its own process, a client
   that behaves like the Unity simulator (raw websocket, no CONNECT) sends a
   telemetry and waits for the reply, one at a time. Prints median and p95.

Targets (issue #2): median work <= 2 ms, median round trip <= 4 ms.
"""
from __future__ import annotations

import argparse
import base64
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import decision  # noqa: E402
import perception  # noqa: E402
import supporting_functions as sf  # noqa: E402
from rover_drive import Autopilot  # noqa: E402

UDACITY = REPO.parent / "shared" / "udacity"


def telemetry_frames(limit: int) -> tuple[list[dict], np.ndarray, str]:
    """Telemetry dicts (Unity format) and a ground truth to score against."""
    dataset = UDACITY / "test_dataset"
    if (dataset / "robot_log.csv").is_file():
        rows = sf.read_recording(dataset)[:limit]
        truth = sf.load_ground_truth(UDACITY / "calibration_images" / "map_bw.png")
        images = [r.image_path.read_bytes() for r in rows]
        source = f"{dataset} ({len(rows)} real frames)"
    else:  # the headless simulator's telemetry is already in Unity's format
        from roversim.simulator import RoverSim

        sim = RoverSim()
        sim.reset(seed=0)
        frames = [sim.step(0.5, 0, 3.0)[0] for _ in range(limit)]
        return frames, sf.load_ground_truth(sf.DEFAULT_GROUND_TRUTH), \
            f"headless simulator ({limit} rendered frames)"
    frames = []
    for r, jpeg in zip(rows, images):
        frames.append({
            "steering_angle": f"{r.steer:.4f}", "throttle": f"{r.throttle:.4f}",
            "brake": f"{r.brake:.4f}", "speed": f"{r.speed:.4f}",
            "position": f"{r.x:.4f};{r.y:.4f}", "pitch": f"{r.pitch:.4f}",
            "yaw": f"{r.yaw:.4f}", "roll": f"{r.roll:.4f}", "near_sample": "0",
            "picking_up": "0", "sample_count": "6",
            "samples_x": "97.44;104.56;109.78;113.27;122.28;108.99",
            "samples_y": "74.65;80.78;89.84;12.97;51.66;101.96",
            "image": base64.b64encode(jpeg).decode()})
    return frames, truth, source


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q))


def bench_work(frames: list[dict], truth: np.ndarray, repeats: int) -> dict:
    stages = {k: [] for k in ("parse+decode", "perception", "decision", "scoring",
                              "insets", "total (Autopilot.step)")}
    rover = sf.RoverState(ground_truth=truth)
    for _ in range(repeats):
        for data in frames:
            t0 = time.perf_counter()
            tel = sf.parse_telemetry(data)
            sf.update_rover(rover, tel, time.time())
            t1 = time.perf_counter()
            perception.perception_step(rover)
            t2 = time.perf_counter()
            decision.decision_step(rover)
            t3 = time.perf_counter()
            stats = sf.map_statistics(rover.worldmap, rover.ground_truth, rover.samples_pos)
            t4 = time.perf_counter()
            sf.create_output_images(rover, stats)
            t5 = time.perf_counter()
            for key, a, b in zip(stages, (t0, t1, t2, t3, t4), (t1, t2, t3, t4, t5)):
                stages[key].append((b - a) * 1e3)
    autopilot = Autopilot.create(truth)
    for _ in range(repeats):
        for data in frames:
            t0 = time.perf_counter()
            autopilot.step(data)
            stages["total (Autopilot.step)"].append((time.perf_counter() - t0) * 1e3)
    return {k: {"median_ms": round(statistics.median(v), 3), "p95_ms": round(pct(v, 95), 3)}
            for k, v in stages.items()}


def bench_round_trip(frames: list[dict], truth_png: Path, count: int) -> dict:
    import websocket

    sys.path.insert(0, str(REPO / "tests"))
    from conftest import free_port

    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        log = open(Path(tmp) / "server.log", "w")
        proc = subprocess.Popen([sys.executable, str(REPO / "rover_drive.py"), "--host",
                                 "127.0.0.1", "--port", str(port), "--ground-truth",
                                 str(truth_png)], stdout=log, stderr=subprocess.STDOUT)
        try:
            url = f"ws://127.0.0.1:{port}/socket.io/?EIO=4&transport=websocket"
            deadline = time.monotonic() + 30
            while True:
                try:
                    ws = websocket.create_connection(url, timeout=10, skip_utf8_validation=True)
                    break
                except OSError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.1)
            ws.recv()  # OPEN

            def reply() -> str:
                while True:
                    m = ws.recv()
                    if m.startswith("42"):
                        return m
                    if m == "2":
                        ws.send("3")

            reply()  # the connect-time command
            times = []
            messages = ["42" + json.dumps(["telemetry", f]) for f in frames]
            for i in range(count):
                t0 = time.perf_counter()
                ws.send(messages[i % len(messages)])
                reply()
                times.append((time.perf_counter() - t0) * 1e3)
            ws.close()
        finally:
            proc.terminate()
            proc.wait(20)
            log.close()
    warm = times[20:]
    return {"median_ms": round(statistics.median(warm), 3), "p95_ms": round(pct(warm, 95), 3),
            "messages": len(warm)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=283,
                        help="frames of the recording to use (default: %(default)s)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="passes over the frames for the in-process timing (default: %(default)s)")
    parser.add_argument("--round-trips", type=int, default=600,
                        help="telemetry/reply pairs over loopback (default: %(default)s)")
    args = parser.parse_args()
    sf.tune_malloc()  # as rover_drive.main() does
    frames, truth, source = telemetry_frames(args.frames)
    print(f"frames: {source}")
    work = bench_work(frames, truth, args.repeats)
    for stage, figures in work.items():
        print(f"  {stage:24s} median {figures['median_ms']:.3f} ms   p95 {figures['p95_ms']:.3f} ms")
    with tempfile.TemporaryDirectory() as tmp:
        import cv2

        truth_png = Path(tmp) / "map_bw.png"
        cv2.imwrite(str(truth_png), truth[:, :, 1])
        rtt = bench_round_trip(frames, truth_png, args.round_trips)
    print(f"  round trip over loopback  median {rtt['median_ms']:.3f} ms   p95 {rtt['p95_ms']:.3f} ms"
          f"   ({rtt['messages']} messages)")
    print(json.dumps({"work": work, "round_trip": rtt}))


if __name__ == "__main__":
    main()
