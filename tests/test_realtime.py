"""Real-time pacing (``--pace realtime``): the simulated clock follows the wall clock, as in
Unity, and an autopilot that answers slowly sees fewer frames.

* ``SimClient(pace="realtime")`` against the minimal Engine.IO server of ``test_client.py``:
  one that answers every telemetry 100 ms later (the chains concurrently), and one that answers
  at once, at ``speed`` 4;
* ``rover_drive.py --sim --pace realtime --speed 4``: the real server and the report's autopilot;
* the command lines that refuse real time where it cannot be (in process).

Timing checks use ratios, medians and generous bounds: another test run may share the cores.
"""
from __future__ import annotations

import heapq
import json
import statistics
import subprocess
import sys
import threading
import time

import pytest

from conftest import REPO
from roversim.client import SimClient
from test_client import DATA, MiniEngineIOServer, echo_reply, make_client, world  # noqa: F401 (fixture)


class DelayedServer(MiniEngineIOServer):
    """``MiniEngineIOServer`` that answers every telemetry with ``DATA`` ``delay`` s after it
    arrived, each on its own (3 chains in flight get 3 answers per ``delay``), plus the
    starter's connect-time ``data``."""

    def __init__(self, delay: float) -> None:
        self.delay = delay
        self._due: list[tuple[float, int]] = []
        self._seq = 0
        self._cv = threading.Condition()
        self._send_lock = threading.Lock()
        self._stop = False
        send = MiniEngineIOServer._send_frame

        def locked_send(conn, text: str, opcode: int = 1) -> None:
            with self._send_lock:
                send(conn, text, opcode)

        self._send_frame = locked_send  # the serving thread and the answering one both send
        self._answerer = threading.Thread(target=self._answer, daemon=True)
        super().__init__(self._schedule, on_open=[DATA])
        self._answerer.start()

    def _schedule(self, n: int, text: str) -> list[str]:
        if text.startswith('42["telemetry"'):
            with self._cv:
                self._seq += 1
                heapq.heappush(self._due, (time.perf_counter() + self.delay, self._seq))
                self._cv.notify()
        return []

    def _answer(self) -> None:
        while True:
            with self._cv:
                while not self._stop and (not self._due or self._due[0][0] > time.perf_counter()):
                    self._cv.wait(None if not self._due else max(0.0, self._due[0][0] - time.perf_counter()))
                if self._stop:
                    return
                heapq.heappop(self._due)
            try:
                self._send_frame(self.conn, DATA)
            except OSError:
                return

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        super().close()


def run_paced(world, server, duration: float, speed: float, **kw) -> tuple[dict, list, float]:
    """A real-time run against ``server``; the report, (wall s, simulated s) of every frame
    advance (from ``on_frame``) and the wall seconds ``run`` took."""
    client = make_client(world, server.port, pace="realtime", speed=speed, **kw)
    samples: list[tuple[float, float]] = []
    telemetry_args: list = []

    def on_frame(tel, info) -> None:
        samples.append((time.perf_counter(), info["sim_time"]))
        telemetry_args.append(tel)

    t0 = time.perf_counter()
    report = client.run(duration, on_frame=on_frame)
    wall = time.perf_counter() - t0
    server.close()
    assert not server.errors
    assert set(telemetry_args) == {None}  # frames nobody is sent are not rendered
    assert len(samples) == report["frames"]
    return report, samples, wall


def clock_drift(samples: list[tuple[float, float]], speed: float) -> float:
    """Relative drift of the simulated clock against the wall clock: how much the (robust, median)
    offset wall - sim / speed of the last fifth of the frames moved from the first fifth's,
    per wall second elapsed between them."""
    n = max(3, len(samples) // 5)
    first, last = samples[:n], samples[-n:]
    off0 = statistics.median(t - s / speed for t, s in first)
    off1 = statistics.median(t - s / speed for t, s in last)
    elapsed = statistics.median(t for t, _ in last) - statistics.median(t for t, _ in first)
    return (off1 - off0) / elapsed


def test_a_server_answering_in_100_ms_gets_what_its_latency_allows(world):
    server = DelayedServer(0.1)
    report, samples, wall = run_paced(world, server, 3.0, 1.0)
    assert report["completed"] and report["pace"] == "realtime" and report["speed"] == 1.0
    assert report["frames"] == report["frames_rendered"] == 90
    # the simulated clock follows the wall clock within 2 % (medians: a frame advanced late on
    # a loaded machine is an outlier, not a drift)
    assert abs(clock_drift(samples, 1.0)) < 0.02
    assert report["clock_rate"] == pytest.approx(1.0, rel=0.05)  # up to the last frame's advance
    assert report["sim_time"] / wall == pytest.approx(1.0, rel=0.1)  # incl. connect and close
    # 3 chains, each answered 100 ms later: ~30 answers per wall second, ~1 per frame at 30 fps,
    # in bursts of 3 (the chains go together), so most frames get none
    rate = report["answers"] / report["clock_wall_time"]
    assert 20 <= rate <= 31, rate
    assert 0.65 <= report["telemetries_per_frame"] <= 1.05
    assert report["frames_unanswered"] > 0.5 * report["frames"]
    assert 100 <= report["answer_latency_ms_p50"] < 160
    assert report["answer_latency_ms_p99"] >= report["answer_latency_ms_p50"]
    # every answer started the next telemetry of its chain at once: 3 chains in flight
    assert report["telemetries_sent"] - report["answers"] == 3
    assert report["frames_seen"] < report["frames"]


def test_a_fast_server_at_speed_4_is_answered_on_most_frames(world):
    server = MiniEngineIOServer(echo_reply, on_open=[DATA])
    report, samples, wall = run_paced(world, server, 8.0, 4.0)
    assert report["completed"] and report["frames"] == 240
    # 120 frames due per wall second: on a loaded 2-core machine the client falls behind more
    # (the 2 % bound is the 100 ms server's, at speed 1)
    assert abs(clock_drift(samples, 4.0)) < 0.05
    assert report["clock_rate"] == pytest.approx(4.0, rel=0.05)
    assert report["sim_time"] / wall == pytest.approx(4.0, rel=0.15)
    answered = report["frames"] - report["frames_unanswered"]
    assert answered >= 0.5 * report["frames"]
    # at most one telemetry per chain per frame (as Unity): a fast server does not spin
    assert report["telemetries_per_frame"] <= 3.0
    assert report["telemetries_sent"] <= 3 * (report["frames"] + 1)


@pytest.mark.parametrize("chains", [1, 2])
def test_fewer_chains_send_fewer_telemetries(world, chains):
    """``chains=1`` / ``2``: the other chains end (the second 'open', the connect-time data),
    so at most that many telemetries are ever in flight, and a 100 ms server answers about
    ``chains`` times per 100 ms."""
    server = DelayedServer(0.1)
    report, _, _ = run_paced(world, server, 3.0, 1.0, chains=chains)
    assert report["completed"] and report["chains"] == chains
    assert report["telemetries_sent"] - report["answers"] == chains  # in flight at the end
    assert report["chains_ended"] == 3 - chains
    rate = report["answers"] / report["clock_wall_time"]
    assert 0.6 * 10 * chains <= rate <= 10.5 * chains, rate
    assert report["telemetries_per_frame"] <= chains / 3 + 0.05


def test_chains_other_than_3_are_real_time_only(world):
    with pytest.raises(ValueError):
        make_client(world, 1, chains=2)  # lock-step
    with pytest.raises(ValueError):
        make_client(world, 1, pace="realtime", chains=4)
    assert make_client(world, 1, pace="realtime", chains=1).chains == 1


def test_the_physics_steps_every_frame_as_in_lockstep(world):
    """The same command from frame 0 on (the connect-time data, then every answer): real time
    and lock-step drive the very same trajectory, frame for frame."""
    server = MiniEngineIOServer(echo_reply, on_open=[DATA])
    lockstep = make_client(world, server.port).run(1.5)
    server.close()
    server = MiniEngineIOServer(echo_reply, on_open=[DATA])
    realtime, _, _ = run_paced(world, server, 1.5, 1.0)
    assert lockstep["pace"] == "lockstep" and lockstep["speed"] is None
    assert realtime["frames"] == lockstep["frames"] == 45
    assert realtime["final_pose"] == lockstep["final_pose"]
    assert realtime["distance_driven"] == lockstep["distance_driven"]


def test_lockstep_reports_every_frame_answered(world):
    server = MiniEngineIOServer(echo_reply, on_open=[DATA])
    client = make_client(world, server.port)
    report = client.run(1.0)
    server.close()
    assert report["pace"] == "lockstep" and report["frames_rendered"] == 30
    assert report["frames_unanswered"] == 0
    # frame 0 on the two 'open' chains, then 3; the last frame's telemetries go unanswered
    assert report["answers"] == 2 + 3 * 29
    assert report["telemetries_per_frame"] == pytest.approx((2 + 3 * 29) / 30, abs=1e-4)
    assert report["answer_latency_ms_p50"] is not None and report["clock_rate"] is None


def test_bad_pace_or_speed_is_refused(world):
    with pytest.raises(ValueError):
        make_client(world, 1, pace="unity")
    with pytest.raises(ValueError):
        make_client(world, 1, pace="realtime", speed=0)
    assert make_client(world, 1).pace == "lockstep"


def test_rover_drive_sim_realtime_speed_4(tmp_path):
    report_path = tmp_path / "report.json"
    done = subprocess.run(
        [sys.executable, str(REPO / "rover_drive.py"), "--sim", "--no-progress", "--pace",
         "realtime", "--speed", "4", "--chains", "2", "--duration", "8", "--snapshots",
         str(tmp_path / "snap"), "--report", str(report_path)],
        cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(report_path.read_text())
    assert report["pace"] == "realtime" and report["speed"] == 4.0
    assert report["chains"] == 2  # passed on to the simulator
    assert report["completed"] and report["sim_time"] == pytest.approx(8.0)
    assert report["frames_rendered"] == report["frames"] == 240
    # the simulator's own clock: simulated over wall time from its frame 0 to its last frame
    assert report["clock_rate"] == pytest.approx(4.0, rel=0.15)
    assert report["telemetries_per_frame"] > 0
    assert 0 <= report["frames_unanswered"] < report["frames"]
    assert report["answer_latency_ms_p50"] > 0
    # the mission's speed-up also counts the start-up of both processes: below the clock's
    assert 0 < report["speedup"] <= 4.0 * 1.15
    assert "frames answered" in done.stderr and "realtime" in done.stderr


def test_realtime_is_refused_in_process_and_speed_without_it(tmp_path):
    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True,
                              timeout=120)

    done = run(str(REPO / "rover_drive.py"), "--sim", "--pace", "realtime", "--in-process",
               "--duration", "1", "--snapshots", str(tmp_path))
    assert done.returncode == 2 and "--in-process" in done.stderr and "realtime" in done.stderr
    done = run(str(REPO / "rover_drive.py"), "--sim", "--speed", "4", "--duration", "1",
               "--snapshots", str(tmp_path))
    assert done.returncode == 2 and "--pace realtime" in done.stderr
    for transport in ("in-process", "both"):
        done = run("-m", "mission.sweep", "--pace", "realtime", "--transport", transport,
                   "--worlds", "default", "--duration", "1")
        assert done.returncode == 2, done.stderr
        assert "--pace realtime" in done.stderr and "--transport wire" in done.stderr
    done = run("-m", "roversim", "--speed", "2", "--duration", "1")
    assert done.returncode == 3 and "--pace realtime" in done.stderr
    done = run("-m", "roversim", "--chains", "2", "--duration", "1")
    assert done.returncode == 3 and "--chains" in done.stderr and "--pace realtime" in done.stderr


def test_sweep_plans_wire_runs_with_the_pace():
    from mission import sweep

    parser = sweep.build_parser()
    args = parser.parse_args(["--worlds", "default", "--pace", "realtime", "--speed", "4",
                              "--seeds", "0"])
    runs = sweep.plan_runs(args, sweep.world_specs(args, parser))
    assert [r.transport for r in runs] == ["wire"]  # the default at real time
    assert runs[0].argv[-4:] == ["--pace", "realtime", "--speed", "4.0"]
    args = parser.parse_args(["--worlds", "default", "--pace", "realtime", "--chains", "1"])
    assert sweep.plan_runs(args, sweep.world_specs(args, parser))[0].argv[-6:] == \
        ["--pace", "realtime", "--speed", "1.0", "--chains", "1"]
    lock = parser.parse_args(["--worlds", "default", "--seeds", "0"])
    runs = sweep.plan_runs(lock, sweep.world_specs(lock, parser))
    assert [r.transport for r in runs] == ["in-process"] and "--pace" not in runs[0].argv
    table = sweep.runs_table([{"world": "default", "seed": 0, "transport": "wire",
                               "pace": "realtime", "speed": 4.0, "frames": 240,
                               "frames_rendered": 240, "frames_unanswered": 60,
                               "telemetries_per_frame": 1.5, "answer_latency_ms_p50": 8.0,
                               "answer_latency_ms_p99": 30.0}])
    assert "answered%" in table and "75.0" in table
