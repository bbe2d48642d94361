"""A plug-in that implements the protocol alone (no ``RoverState``): missions run it over the
wire and in process, with figures from the simulator and none made up for its map."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import REPO

BARE = '''
class Bare:
    """Drives a gentle left curve; knows nothing of the starter's state."""
    name = "rover"
    frames = 0
    bad_frames = 0
    completed = False

    @classmethod
    def create(cls, ground_truth, name="rover", **options):
        pilot = cls()
        pilot.name = name
        return pilot

    def step(self, data, now=None):
        self.frames += 1
        return "data", {"throttle": "0.3", "brake": "0", "steering_angle": "2",
                        "inset_image1": "", "inset_image2": ""}

    def summary(self):
        return {"frames": self.frames, "bad_frames": self.bad_frames}
'''


@pytest.mark.parametrize("transport", ["wire", "in-process"])
def test_a_protocol_only_plug_in_drives_a_mission(tmp_path, transport):
    plugin = tmp_path / "bare.py"
    plugin.write_text(BARE)
    cmd = [sys.executable, str(REPO / "rover_drive.py"), "--sim", "--no-progress", "--duration",
           "4", "--autopilot", f"{plugin}:Bare", "--snapshots", str(tmp_path / "out")]
    if transport == "in-process":
        cmd.append("--in-process")
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout)
    assert report["distance_driven"] > 1.0 and report["frames"] == 120
    assert report["mapped_percent"] is None and report["fidelity_percent"] is None
    assert not report["passes_udacity_bar"]
    assert "mapped                -" in done.stderr  # the table says it has no map figure
    # Its summary is the snapshot; there is no map to draw.
    stats = json.loads((tmp_path / "out" / "stats.json").read_text())
    assert stats["frames"] == report["telemetries_sent"] and stats["bad_frames"] == 0
    assert not (tmp_path / "out" / "map.png").exists()
