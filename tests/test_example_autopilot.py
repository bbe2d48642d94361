"""The example plug-in autopilot (``examples/wall_follower.py``): found by the registry by module
and by file, drives a mission in process and from the command line, and is the code the README
shows. Also: the registry's errors for a bad ``--autopilot``."""
from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from conftest import REPO

from autopilots.registry import autopilot_class

SPEC = "examples.wall_follower:WallFollower"
EXAMPLE = REPO / "examples" / "wall_follower.py"


def test_the_registry_finds_the_example_by_module_and_by_file():
    from autopilots import RoverAutopilot
    from examples.wall_follower import WallFollower

    assert autopilot_class(SPEC) is WallFollower
    assert issubclass(WallFollower, RoverAutopilot)
    by_file = autopilot_class(f"{EXAMPLE}:WallFollower")
    assert by_file.__name__ == "WallFollower" and issubclass(by_file, RoverAutopilot)
    assert by_file.__module__ in ("wall_follower", "examples.wall_follower")


def test_the_example_drives_and_maps_in_process(monkeypatch):
    import mission.inprocess as inprocess
    from mission.inprocess import mission

    pilots = []
    create = inprocess.create_autopilot

    def capture(*args, **kwargs):  # to see the autopilot's own counters after the mission
        pilots.append(create(*args, **kwargs))
        return pilots[-1]

    monkeypatch.setattr(inprocess, "create_autopilot", capture)
    report = mission(SPEC, seed=0, duration=20.0, wire_like=True)
    assert report["autopilot"] == SPEC
    assert report["sim_time"] == pytest.approx(20.0)
    assert report["distance_driven"] > 2.0, report
    assert report["mapped_percent"] > 0.5, report
    assert report["fidelity_percent"] > 50, report
    (pilot,) = pilots
    assert type(pilot).__name__ == "WallFollower"
    assert pilot.bad_frames == 0 and report.get("bad_frames", 0) == 0, report
    assert pilot.frames == report["telemetries_sent"] > 0


def test_the_example_drives_from_the_command_line(tmp_path):
    result = subprocess.run(
        [sys.executable, "rover_drive.py", "--sim", "--in-process", "--duration", "10",
         "--no-progress", "--autopilot", SPEC, "--snapshots", str(tmp_path)],
        cwd=REPO, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout)
    assert report["autopilot"] == SPEC
    assert report["distance_driven"] > 0, report
    assert report["bad_frames"] == 0, report
    assert (tmp_path / "map.png").is_file()


class NotAnAutopilot:
    """Has create and summary, but no step."""

    @classmethod
    def create(cls, ground_truth, name="rover", **options):
        return cls()

    def summary(self):
        return {}


@pytest.mark.parametrize("spec, message", [
    ("examples.wall_follower:Nope", "'examples.wall_follower' has no 'Nope'"),
    ("no_such_module_xyz:Foo", "cannot import the autopilot module 'no_such_module_xyz'"),
    ("test_example_autopilot:NotAnAutopilot", "lacks step"),
    ("examples.wall_follower:np", "is not a class"),
    ("no-such-name", "unknown autopilot 'no-such-name'"),
])
def test_a_bad_autopilot_spec_is_a_clear_error(spec, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        autopilot_class(spec)


def test_a_bad_autopilot_file_is_a_clear_error(tmp_path):
    plugin = tmp_path / "my_broken_plugin.py"
    plugin.write_text("class Half:\n    def step(self, data, now=None):\n        pass\n")
    with pytest.raises(ValueError, match="lacks create, summary"):
        autopilot_class(f"{plugin}:Half")
    with pytest.raises(ValueError, match="not found"):
        autopilot_class(f"{tmp_path / 'missing.py'}:Half")


def test_the_readme_shows_the_example_verbatim():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    between = re.search(r"<!-- example-autopilot -->(.*?)<!-- /example-autopilot -->", readme, re.S)
    assert between is not None, "README lacks the example autopilot between its markers"
    block = re.fullmatch(r"\s*```python\n(.*?)```\s*", between.group(1), re.S)
    assert block is not None, ("README's example autopilot markers must hold one ```python "
                               "fence and nothing else")

    def lines(text: str) -> list[str]:
        return [line.rstrip() for line in text.strip("\n").splitlines()]

    assert lines(block.group(1)) == lines(EXAMPLE.read_text(encoding="utf-8")), (
        "README's example autopilot differs from examples/wall_follower.py: paste the file "
        "between the markers again")
