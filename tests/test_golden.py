"""Golden test: the report's autopilot answers every telemetry byte-for-byte as it did.

The golden files (``tests/fixtures/golden/*.json``) were made by ``tools/make_golden.py`` from
the code before any optimisation: for every telemetry (each frame 3 times, as the simulator's 3
chains deliver it) the event, the three command strings, SHA-1s of both inset JPEGs and of the
world map, and the final world map's SHA-256. Any change to perception, decision, scoring,
insets or caching that alters a single byte of an answer fails here, with the first telemetry
that differs.
"""
from __future__ import annotations

import json

import pytest

from conftest import requires_udacity

from tools.make_golden import GOLDEN_DIR, _short, golden_of, sequences


def _check(name: str) -> None:
    telemetry, truth = sequences()[name]
    expected = json.loads((GOLDEN_DIR / f"{name}.json").read_text())
    got = golden_of(telemetry(), truth)
    assert got["telemetries"] == expected["telemetries"]
    for i, (a, b) in enumerate(zip(got["steps"], expected["steps"])):
        assert a == b, (f"{name}: telemetry {i} (frame {i // got['chains']}) differs:\n"
                        f"  now:    {a}\n  golden: {b}")
    for key in ("final_worldmap_sha256", "summary", "bad_frames", "pickups_sent", "frames"):
        assert got[key] == expected[key], key


def test_golden_recorded_mission() -> None:
    """1200 frames of a headless mission (forward, rocking, stuck, 3 pickups sent)."""
    expected = json.loads((GOLDEN_DIR / "mission.json").read_text())
    modes = {row.rsplit(" ", 1)[1] for row in expected["steps"]}
    assert {"forward", "rocking", "stuck"} <= modes and expected["pickups_sent"] > 0
    _check("mission")


def test_golden_recorded_mission_without_the_insets() -> None:
    """An autopilot told that nobody sees its insets (``autopilots.skip_insets``, as an
    in-process mission nobody watches) answers every telemetry of the golden mission with the
    golden command and leaves the golden map and figures; only its insets are empty."""
    telemetry, truth = sequences()["mission"]
    expected = json.loads((GOLDEN_DIR / "mission.json").read_text())
    got = golden_of(telemetry(), truth, insets=False)
    assert got["telemetries"] == expected["telemetries"]
    empty = _short("")
    for i, (a, b) in enumerate(zip(got["steps"], expected["steps"])):
        a, b = a.split(" "), b.split(" ")
        if a[0] == "data":  # event, throttle, brake, steer, map inset, vision inset, map, mode
            assert a[4:6] == [empty, empty] and empty not in b[4:6], i
            a, b = a[:4] + a[6:], b[:4] + b[6:]
        assert a == b, f"telemetry {i} (frame {i // got['chains']}) differs: {a} != {b}"
    for key in ("final_worldmap_sha256", "summary", "bad_frames", "pickups_sent", "frames"):
        assert got[key] == expected[key], key


@requires_udacity
def test_golden_real_frames() -> None:
    """The 283 real test_dataset frames."""
    _check("udacity")

