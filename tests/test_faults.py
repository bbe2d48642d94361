"""Faults in the middle of a mission, end to end over real sockets (issue #8, part 4).

Real processes, real signals, real file systems: a simulator killed with
SIGKILL, SIGTERM and SIGKILL while snapshots are written every 10 ms, a
snapshot folder that a file stands in for, a full file system (a small tmpfs
when this user may mount one, else a file-size limit set with prlimit), two
simulators at once, and a recording folder that cannot be created.
"""
from __future__ import annotations

import errno
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from autopilots.report import ReportAutopilot
from server import save_snapshot
from conftest import REPO, square_map_png
from supporting_functions import load_ground_truth
from test_rover_drive import ServerProcess, UnityLikeClient, corridor_frame, jpeg_b64, telemetry

TESTS = Path(__file__).resolve().parent
IMAGES = [jpeg_b64(corridor_frame(shift)) for shift in range(0, 30, 3)]


@pytest.fixture(scope="module")
def truth(tmp_path_factory) -> Path:
    return square_map_png(tmp_path_factory.mktemp("truth"), 40, 160)


def frame(i: int, x0: float = 100.0, y0: float = 100.0, yaw: float = 0.0) -> dict[str, str]:
    return telemetry(IMAGES[i % len(IMAGES)], x=x0 + 0.05 * i, y=y0, yaw=yaw)


def drive(client: UnityLikeClient, n: int, start: int = 0, **pose) -> None:
    for i in range(start, start + n):
        client.send_event("telemetry", frame(i, **pose))
        name, data = client.next_event()
        assert name == "data" and float(data["throttle"]) > 0, (i, data)


def wait_for(condition, what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def assert_snapshot_readable(folder: Path, prefix: str = "") -> dict:
    worldmap = np.load(folder / f"{prefix}worldmap.npy")
    assert worldmap.shape == (200, 200, 3)
    assert cv2.imread(str(folder / f"{prefix}map.png")).shape == (200, 200, 3)
    return json.loads((folder / f"{prefix}stats.json").read_text())


# --------------------------------------------------------------------------- #
# Simulator killed without a close frame
# --------------------------------------------------------------------------- #
KILLED_CLIENT = """
import sys, time
sys.path[:0] = [{tests!r}, {repo!r}]
from test_faults import UnityLikeClient, drive
client = UnityLikeClient({url!r})
client.next_event()
drive(client, {n})
print("driven", flush=True)
time.sleep(600)
"""


def test_simulator_killed_mid_mission(tmp_path, truth):
    snaps = tmp_path / "snaps"
    server = ServerProcess("--snapshots", str(snaps), ground_truth=truth, cwd=tmp_path)
    try:
        sim = subprocess.Popen(
            [sys.executable, "-c", KILLED_CLIENT.format(tests=str(TESTS), repo=str(REPO),
                                                        url=server.url, n=25)],
            stdout=subprocess.PIPE, text=True)
        try:
            assert sim.stdout.readline().strip() == "driven"
        finally:
            sim.send_signal(signal.SIGKILL)  # no close frame, no goodbye
            sim.wait()
        wait_for(lambda: "rover disconnected after 25 frames" in server.log(), "the disconnect")
        wait_for(lambda: (snaps / "stats.json").exists(), "the snapshot")  # written last
        stats = assert_snapshot_readable(snaps)
        assert stats["frames"] == 25 and stats["bad_frames"] == 0
        # The next connection is a fresh rover, and its own snapshot on disconnect.
        client = UnityLikeClient(server.url)
        client.next_event()
        drive(client, 7, y0=120.0, yaw=90.0)
        client.close()
        wait_for(lambda: (snaps / "rover2_stats.json").exists(), "rover2's snapshot")
        stats2 = assert_snapshot_readable(snaps, "rover2_")
        assert stats2["frames"] == 7 and stats2["position"][1] == pytest.approx(120.0)
    finally:
        assert server.stop() == 0
    assert "Traceback" not in server.log()


# --------------------------------------------------------------------------- #
# Signals while snapshots are written
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_signal_during_snapshot_writes_leaves_readable_files(tmp_path, truth, sig):
    for attempt, delay in enumerate((0.05, 0.13, 0.31)):
        run = tmp_path / f"run{attempt}"
        run.mkdir()
        snaps = run / "snaps"
        server = ServerProcess("--snapshots", str(snaps), "--snapshot-every", "0.01",
                               ground_truth=truth, cwd=run)
        client = UnityLikeClient(server.url)
        client.next_event()
        drive(client, 5)
        wait_for(lambda: (snaps / "stats.json").exists(), "the first snapshot")
        drive(client, 10, start=5)  # snapshots keep being written meanwhile
        time.sleep(delay)
        code = server.stop(sig)
        client.close()
        stats = assert_snapshot_readable(snaps)  # whole files, old or new, never partial
        assert 5 <= stats["frames"] <= 15
        if sig == signal.SIGTERM:
            assert code == 0
            assert stats["frames"] == 15  # the final snapshot on shutdown
            assert not [p for p in snaps.iterdir() if p.name.startswith(".")], "temp files left"
            assert "Traceback" not in server.log()


def test_snapshot_mode_follows_the_umask(tmp_path, truth):
    autopilot = ReportAutopilot.create(load_ground_truth(truth))
    autopilot.step(frame(0))
    old = os.umask(0o022)
    try:
        save_snapshot(autopilot, tmp_path / "a")
        os.umask(0o077)
        save_snapshot(autopilot, tmp_path / "b")
    finally:
        os.umask(old)
    for name in ("map.png", "worldmap.npy", "stats.json"):
        assert (tmp_path / "a" / name).stat().st_mode & 0o777 == 0o644, name
        assert (tmp_path / "b" / name).stat().st_mode & 0o777 == 0o600, name


# --------------------------------------------------------------------------- #
# Unwritable snapshot folder, full file system
# --------------------------------------------------------------------------- #
def test_unwritable_snapshot_folder_is_logged_once_and_retried(tmp_path, truth):
    snaps = tmp_path / "snaps"
    snaps.write_text("a file where the folder should be")
    server = ServerProcess("--snapshots", str(snaps), "--snapshot-every", "0.02",
                           ground_truth=truth, cwd=tmp_path)
    try:
        client = UnityLikeClient(server.url)
        client.next_event()
        drive(client, 10)
        wait_for(lambda: server.log().count("cannot write the snapshot") >= 1, "the error")
        time.sleep(0.3)  # ~15 more failing snapshots
        drive(client, 10, start=10)  # driving goes on
        snaps.unlink()  # the folder can be made now: the next snapshot succeeds
        wait_for(lambda: (snaps / "stats.json").exists(), "a snapshot after the fix")
        client.close()
    finally:
        assert server.stop() == 0
    log = server.log()
    assert log.count("cannot write the snapshot") == 1, log
    assert "EEXIST" in log and "written to" in log and "again" in log
    assert "Traceback" not in log
    assert assert_snapshot_readable(snaps)["frames"] == 20


class FullDisk:
    """A folder on a file system with ``free`` bytes left, or a file-size limit as a stand-in."""

    def __init__(self, root: Path, free: int = 100_000):
        self.folder = root / "disk"
        self.folder.mkdir()
        self.filler = self.folder / "filler"
        self.tmpfs = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs",
                                     str(self.folder)], capture_output=True).returncode == 0
        self.errno = "ENOSPC" if self.tmpfs else "EFBIG"
        if self.tmpfs:
            with open(self.filler, "wb") as f:
                f.write(b"\0" * (2 * 1024 * 1024 - free))
        self.pid: int | None = None

    def limit(self, pid: int) -> None:
        """Without tmpfs: a 300 kB file-size limit on the server (worldmap.npy is 480 kB)."""
        self.pid = pid
        if not self.tmpfs:
            resource.prlimit(pid, resource.RLIMIT_FSIZE, (300_000, resource.RLIM_INFINITY))

    def free_up(self) -> None:
        if self.tmpfs:
            self.filler.unlink()
        else:
            resource.prlimit(self.pid, resource.RLIMIT_FSIZE,
                             (resource.RLIM_INFINITY, resource.RLIM_INFINITY))

    def close(self) -> None:
        if self.tmpfs:
            subprocess.run(["umount", str(self.folder)], check=False)


def test_full_disk_is_logged_once_per_kind_and_driving_goes_on(tmp_path, truth):
    disk = FullDisk(tmp_path)
    snaps, record = disk.folder / "snaps", disk.folder / "run"
    try:
        server = ServerProcess(str(record), "--snapshots", str(snaps), "--snapshot-every", "0.02",
                               ground_truth=truth, cwd=tmp_path)
        disk.limit(server.proc.pid)
        try:
            client = UnityLikeClient(server.url)
            client.next_event()
            # every frame is recorded (a few kB each) until the disk is full
            drive(client, 60 if disk.tmpfs else 10)
            wait_for(lambda: "cannot write the snapshot" in server.log(), "the snapshot error")
            drive(client, 20, start=60)
            disk.free_up()
            wait_for(lambda: (snaps / "stats.json").exists(), "a snapshot after freeing space")
            drive(client, 5, start=80)
            client.close()
        finally:
            assert server.stop() == 0
        log = server.log()
        assert log.count("cannot write the snapshot") == 1, log
        if disk.tmpfs:  # the recording filled the disk as well
            assert log.count("cannot write the camera frame") == 1, log
        assert disk.errno in log
        assert "Traceback" not in log
        assert_snapshot_readable(snaps)
    finally:
        disk.close()


# --------------------------------------------------------------------------- #
# Two simulators at once
# --------------------------------------------------------------------------- #
def test_two_simulators_at_once_have_their_own_rover_map_and_files(tmp_path, truth):
    snaps = tmp_path / "snaps"
    server = ServerProcess("--snapshots", str(snaps), ground_truth=truth, cwd=tmp_path)
    poses = [dict(x0=70.0, y0=100.0, yaw=0.0), dict(x0=120.0, y0=60.0, yaw=90.0)]
    counts = [30, 20]
    try:
        clients = [UnityLikeClient(server.url) for _ in poses]
        for client in clients:
            client.next_event()
        for i in range(max(counts)):  # interleaved: both send, then both read
            sending = [k for k in range(2) if i < counts[k]]
            for k in sending:
                clients[k].send_event("telemetry", frame(i, **poses[k]))
            for k in sending:
                name, data = clients[k].next_event()
                assert name == "data" and float(data["throttle"]) > 0
        for client in clients:
            client.close()
        wait_for(lambda: (snaps / "rover2_stats.json").exists() and (snaps / "stats.json").exists(),
                 "both snapshots")
    finally:
        assert server.stop() == 0
    # Each map is exactly what one rover alone makes of its own frames. (Which
    # one is named "rover" depends on whose first frame the server read first.)
    ground_truth = load_ground_truth(truth)
    stats = {prefix: assert_snapshot_readable(snaps, prefix) for prefix in ("", "rover2_")}
    assert sorted(s["frames"] for s in stats.values()) == sorted(counts)
    for prefix, s in stats.items():
        k = counts.index(s["frames"])
        pose, count = poses[k], counts[k]
        assert s["bad_frames"] == 0
        alone = ReportAutopilot.create(ground_truth)
        for i in range(count):
            alone.step(frame(i, **pose))
        assert np.array_equal(np.load(snaps / f"{prefix}worldmap.npy"), alone.rover.worldmap), prefix
    assert "Traceback" not in server.log()


# --------------------------------------------------------------------------- #
# Recording folder that cannot be written
# --------------------------------------------------------------------------- #
def test_unwritable_recording_folder_fails_at_start_up(tmp_path, truth):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    result = subprocess.run(
        [sys.executable, str(REPO / "rover_drive.py"), str(blocker / "run"), "--port", "0",
         "--ground-truth", str(truth)],
        capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert "cannot record into" in result.stderr and str(blocker / "run") in result.stderr
    assert "Traceback" not in result.stderr
    assert os.strerror(errno.ENOTDIR) in result.stderr
