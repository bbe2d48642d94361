"""Benchmark the autopilot: server-side work per telemetry and loopback round trip.

Run on purpose (not a test): ``python benchmarks/bench_server.py``.

1. Work per telemetry, in process: everything ``Autopilot.step`` does for one ``telemetry``
   event (parse, JPEG decode, perception, decision, scoring and both inset JPEGs) over the
   frames of a recording (the real Udacity ``test_dataset`` when ``../shared/udacity`` is
   there, else frames rendered by the headless simulator). Each frame is fed ``--chains``
   times in a row (3, as the simulator's three chains deliver it): the first telemetry of a
   frame is a *distinct* one, the others *repeated*. Prints the median and p95 of the whole
   step and of each stage, for both kinds. The split is measured by wrapping the functions
   ``Autopilot.step`` calls (see ``STAGES``) in a second pass; the totals come from a pass
   without the wrappers.
2. Round trip over loopback: ``rover_drive.py`` in its own process and a client that behaves
   like the Unity simulator (raw websocket, no CONNECT, one telemetry in flight). The
   client's websocket frames are built and masked before the clock starts (Unity masks in
   native code), so the figure is the server's path plus the loopback. Prints median and p95
   for distinct telemetries (every message a new frame) and for each frame sent 3 times.
   ``--profile-server out.prof`` runs that server under cProfile.

Targets (issue #6): median work <= 1.0 ms per distinct and <= 0.25 ms per repeated
telemetry, median round trip <= 1.6 ms.
"""
from __future__ import annotations

import argparse
import base64
import contextlib
import json
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import autopilots.base as base  # noqa: E402
import autopilots.report as report  # noqa: E402
import supporting_functions as sf  # noqa: E402
from autopilots.report import ReportAutopilot as Autopilot  # noqa: E402
from server.startup import tune_malloc  # noqa: E402
from formats.recording import read_recording  # noqa: E402

UDACITY = REPO.parent / "shared" / "udacity"

#: stage -> the functions (module or class, name) whose time is that stage's (those
#: missing from the code under test are skipped). ``parse`` is ``parse_telemetry``
#: without the JPEG decoding inside it.
STAGES = {
    "decode": [(sf, "decode_image")],
    "parse": [(base, "parse_telemetry")],
    "perception": [(base, "segment"), (report, "perception_step")],
    "decision": [(report, "decision_step")],
    "scoring": [(base, "map_statistics")],
    "insets": [(base, "create_output_images"), (base, "encode_jpeg_b64"),
               (sf, "encode_jpeg_b64"), (getattr(sf, "JpegCache", None), "encode")],
}


def telemetry_frames(limit: int) -> tuple[list[dict], np.ndarray, str]:
    """Telemetry dicts (Unity format) and a ground truth to score against."""
    dataset = UDACITY / "test_dataset"
    if (dataset / "robot_log.csv").is_file():
        rows = read_recording(dataset)[:limit]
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


def summary(values: list[float]) -> dict:
    return {"median_ms": round(statistics.median(values), 3), "p95_ms": round(pct(values, 95), 3)}


@contextlib.contextmanager
def stage_clock(spent: dict[str, float], stages: dict | None = None, timer=None):
    """Wrap the ``stages`` functions (default ``STAGES``: stage -> [(module or class, name)])
    so that each call adds its time (ms, on ``timer``, default ``clock``) to ``spent[stage]``;
    a stage's time excludes the stages nested in it."""
    originals = []
    active: list[str] = []  # stages currently running: nested time is counted once

    def wrap(stage, func):
        def timed(*args, **kwargs):
            now = timer or clock
            t0 = now()
            active.append(stage)
            try:
                return func(*args, **kwargs)
            finally:
                active.pop()
                dt = (now() - t0) * 1e3
                spent[stage] += dt
                if active:  # e.g. decode_image inside parse_telemetry
                    spent[active[-1]] -= dt
        return timed

    for stage, funcs in (STAGES if stages is None else stages).items():
        for module, name in funcs:
            func = getattr(module, name, None)
            if func is None:  # not in this version of the code
                continue
            originals.append((module, name, func))
            setattr(module, name, wrap(stage, func))
    try:
        yield
    finally:
        for module, name, func in originals:
            setattr(module, name, func)


#: The in-process timings' clock: wall-clock, or with ``--cpu`` this thread's CPU time with
#: OpenCV on one thread (so that all the work is on this thread's clock): time spent waiting
#: for a busy core does not count, which keeps figures comparable on a shared machine.
clock = time.perf_counter


def bench_work(frames: list[dict], truth: np.ndarray, chains: int, passes: int) -> dict:
    """{"distinct"|"repeated": {"total": ..., stage: ...}} medians/p95 in ms."""
    kinds = ("distinct", "repeated") if chains > 1 else ("distinct",)
    totals = {k: [] for k in kinds}
    for _ in range(passes):
        autopilot = Autopilot.create(truth)
        for f, data in enumerate(frames):
            for c in range(chains):
                t0 = clock()
                autopilot.step(data, now=f / 30.0)
                totals[kinds[min(c, 1)]].append((clock() - t0) * 1e3)
    split = {k: {s: [] for s in STAGES} for k in kinds}
    spent = dict.fromkeys(STAGES, 0.0)
    with stage_clock(spent):
        for _ in range(passes):
            autopilot = Autopilot.create(truth)
            for f, data in enumerate(frames):
                for c in range(chains):
                    for s in spent:
                        spent[s] = 0.0
                    autopilot.step(data, now=f / 30.0)
                    for s, v in spent.items():
                        split[kinds[min(c, 1)]][s].append(v)
    return {k: {"total (Autopilot.step)": summary(totals[k]),
                **{s: summary(v) for s, v in split[k].items()}} for k in kinds}


def _start_server(port: int, truth_png: Path, log, profile: Path | None) -> subprocess.Popen:
    cmd = [sys.executable]
    if profile is not None:
        cmd += ["-m", "cProfile", "-o", str(profile)]
    cmd += [str(REPO / "rover_drive.py"), "--host", "127.0.0.1", "--port", str(port),
            "--ground-truth", str(truth_png)]
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)


def bench_round_trip(frames: list[dict], truth_png: Path, count: int,
                     profile: Path | None = None) -> dict:
    """Round trips (ms), one telemetry in flight: distinct frames, then each frame 3 times."""
    import websocket
    from websocket import ABNF

    sys.path.insert(0, str(REPO / "tests"))
    from conftest import free_port

    port = free_port()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        log = open(Path(tmp) / "server.log", "w")
        proc = _start_server(port, truth_png, log, profile)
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
            # The wire bytes of each telemetry, masked as a client must, ready to send.
            wire = [ABNF.create_frame("42" + json.dumps(["telemetry", f]), ABNF.OPCODE_TEXT)
                    .format() for f in frames]
            for name, sequence in (("distinct", [i % len(wire) for i in range(count)]),
                                   ("each frame 3 times", [i // 3 % len(wire)
                                                           for i in range(count)])):
                times = []
                for i in sequence:
                    t0 = time.perf_counter()
                    ws.sock.sendall(wire[i])
                    reply()
                    times.append((time.perf_counter() - t0) * 1e3)
                warm = times[30:]
                results[name] = {**summary(warm), "messages": len(warm)}
            ws.close()
        finally:
            proc.send_signal(signal.SIGTERM)  # serve() returns: cProfile writes its file
            proc.wait(30)
            log.close()
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=283,
                        help="frames of the recording to use (default: %(default)s)")
    parser.add_argument("--chains", type=int, default=3,
                        help="telemetries per frame, as the simulator's chains (default: %(default)s)")
    parser.add_argument("--passes", type=int, default=2,
                        help="passes over the frames for the in-process timing (default: %(default)s)")
    parser.add_argument("--round-trips", type=int, default=600,
                        help="telemetry/reply pairs over loopback, per kind (default: %(default)s)")
    parser.add_argument("--no-round-trip", action="store_true", help="only the in-process work")
    parser.add_argument("--cpu", action="store_true",
                        help="time the in-process work in CPU time, OpenCV on one thread, instead "
                             "of wall-clock (steadier on a busy machine)")
    parser.add_argument("--profile-server", type=Path, default=None, metavar="PROF",
                        help="run the round trip's server under cProfile, write its stats here")
    args = parser.parse_args()
    global clock
    if args.cpu:
        import cv2

        cv2.setNumThreads(1)
        clock = time.thread_time
    tune_malloc()  # as rover_drive.main() does
    frames, truth, source = telemetry_frames(args.frames)
    print(f"frames: {source}, each fed {args.chains} times; "
          f"{'CPU time, OpenCV on 1 thread' if args.cpu else 'wall-clock'}")
    work = bench_work(frames, truth, args.chains, args.passes)
    for kind, stages in work.items():
        print(f"work per {kind} telemetry")
        for stage, figures in stages.items():
            print(f"  {stage:24s} median {figures['median_ms']:.3f} ms   p95 {figures['p95_ms']:.3f} ms")
    out = {"work": work}
    if not args.no_round_trip:
        import cv2

        with tempfile.TemporaryDirectory() as tmp:
            truth_png = Path(tmp) / "map_bw.png"
            cv2.imwrite(str(truth_png), truth[:, :, 1])
            rtt = bench_round_trip(frames, truth_png, args.round_trips, args.profile_server)
        print("round trip over loopback (one telemetry in flight)")
        for kind, figures in rtt.items():
            print(f"  {kind:24s} median {figures['median_ms']:.3f} ms   p95 {figures['p95_ms']:.3f} ms"
                  f"   ({figures['messages']} messages)")
        out["round_trip"] = rtt
    print(json.dumps(out))


if __name__ == "__main__":
    main()
