"""SimClient's prediction (the first telemetry of a frame goes out alone, the others once it
is answered, the next frame rendered ahead meanwhile) changes nothing the server sees: the
same telemetries, byte for byte, in the same order, with commands that differ between the
chains of a frame (so some predictions miss), pickups and a 3-chain start."""
from __future__ import annotations

import math

import pytest
from test_client import MiniEngineIOServer, make_client

from roversim.simulator import RoverSim
from roversim.world import World


@pytest.fixture(scope="module")
def world() -> World:
    return World.default()


def varied_reply(n: int, text: str) -> list[str]:
    """A command per telemetry index: mostly the same for the chains of a frame, sometimes
    not; a pickup now and then."""
    if not text.startswith('42["telemetry"'):
        return []
    if n % 97 == 0:
        return ['42["pickup"]']
    frame = n // 3
    steer = round(15 * math.sin(frame / 7.0), 3)
    if n % 11 == 0:
        steer = -steer  # this chain disagrees: the prediction made after it misses
    throttle = "0.6" if (frame // 40) % 3 else "-0.3"
    return [f'42["data",{{"throttle":"{throttle}","brake":"0","steering_angle":"{steer}"}}]']


def run(world, predict: bool) -> tuple[list[str], dict, RoverSim]:
    server = MiniEngineIOServer(varied_reply, on_open=['42["data",{"throttle":"0","brake":"0","steering_angle":"0"}]'])
    client = make_client(world, server.port, connect_events=1, renderer=None, predict=predict)
    report = client.run(4.0)
    server.close()
    assert not server.errors
    return [t for t in server.received if t.startswith("42")], report, client.sim


def test_prediction_changes_nothing_the_server_sees(world):
    plain, rep_plain, sim_plain = run(world, predict=False)
    fast, rep_fast, sim_fast = run(world, predict=True)
    assert rep_plain["completed"] and rep_fast["completed"] and rep_fast["frames"] == 120
    assert rep_plain["telemetries_sent"] == rep_fast["telemetries_sent"] == 2 + 3 * 120
    assert fast == plain  # every telemetry, image included, in the same order
    assert sim_fast.info() == sim_plain.info()
    used, rendered = rep_fast["predicted_frames"]["used"], rep_fast["predicted_frames"]["rendered"]
    assert (rep_plain["predicted_frames"]["rendered"], rep_plain["predicted_frames"]["used"]) == (0, 0)
    assert 0.5 * 119 < used < rendered <= 119  # most hit; the disagreeing chains make some miss


def test_auto_prediction_switches_ways_and_changes_nothing(world, monkeypatch):
    from roversim.client import SimClient

    monkeypatch.setattr(SimClient, "PREDICT_BLOCK", 10)
    monkeypatch.setattr(SimClient, "PREDICT_EXPLORE", 2)
    plain, rep_plain, sim_plain = run(world, predict=False)
    auto, rep_auto, sim_auto = run(world, predict="auto")
    assert auto == plain and sim_auto.info() == sim_plain.info()
    p = rep_auto["predicted_frames"]
    assert p["mode"] == "auto" and 0 < p["frames"] < 119  # both ways were used
    assert p["block_ms_per_frame"]["on"] > 0 and p["block_ms_per_frame"]["off"] > 0


def test_predict_restores_the_state(world):
    sim = RoverSim(world)
    sim.reset(seed=4)
    sim.command = (0.8, 0.0, 7.5)
    for _ in range(5):
        sim.advance()
    before = dict(vars(sim)), dict(vars(sim.dynamics))
    assert sim.predict()
    after = dict(vars(sim)), dict(vars(sim.dynamics))
    changed = {k for k in before[0] if before[0][k] is not after[0][k]} - {"_predicted", "predictions"}
    assert not changed and all(before[1][k] is after[1][k] for k in before[1])
    predicted = sim._predicted[1]
    sim.advance()
    assert sim.image_jpeg() == predicted and sim.predictions_used == 1
    fresh = RoverSim(world, renderer=sim.renderer)
    fresh.reset(seed=4)
    fresh.command = (0.8, 0.0, 7.5)
    for _ in range(6):
        fresh.advance()
    assert fresh.image_jpeg() == predicted  # what rendering the frame itself gives


def test_unanswered_first_telemetry_does_not_hold_back_the_others(world):
    """A server that never answers some telemetry: the frame's other telemetries still go out
    (after HOLD_TIMEOUT), so the server gets what it gets without prediction; lock-step then
    waits for the lost answer in both cases, until the stall timeout."""
    def reply(n: int, text: str) -> list[str]:
        if not text.startswith('42["telemetry"'):
            return []
        return [] if n == 5 else ['42["data",{"throttle":"0.5","brake":"0","steering_angle":"0"}]']

    results = []
    for predict in (False, True):
        server = MiniEngineIOServer(reply)
        client = make_client(world, server.port, connect_events=0, predict=predict, stall_timeout=2.0)
        report = client.run(0.5)
        server.close()
        results.append((report["completed"], report["frames"], report["telemetries_sent"],
                        [t for t in server.received if t.startswith("42")]))
    assert results[0] == results[1]
    completed, frames, sent, received = results[0]
    assert not completed and frames == 2 and sent == 6  # T5, the first of frame 2, is never answered...
    assert len(received) == 6  # ... and T6 went out all the same
