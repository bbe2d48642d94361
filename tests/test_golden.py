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

from tools.make_golden import GOLDEN_DIR, golden_of, sequences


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


@requires_udacity
def test_golden_real_frames() -> None:
    """The 283 real test_dataset frames."""
    _check("udacity")

