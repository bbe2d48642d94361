"""Tests for roversim.dynamics.RoverDynamics (units: m, s, deg; see the module docstring)."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from roversim.dynamics import RoverDynamics, move_towards_angle
from roversim.world import World

DT = 1 / 30
UDACITY = Path(__file__).resolve().parents[2] / "shared" / "udacity"
LOG = UDACITY / "test_dataset" / "robot_log.csv"


def drive(d: RoverDynamics, throttle: float, brake: float, steer: float, seconds: float) -> None:
    for _ in range(int(round(seconds / DT))):
        d.step(throttle, brake, steer, DT)


def open_floor() -> RoverDynamics:
    return RoverDynamics(World.flat().nav, 100.0, 100.0, 0.0)


def test_top_speed_forward_is_5():
    d = open_floor()
    drive(d, 1.0, 0.0, 0.0, 12.0)
    assert 5.0 <= d.speed <= 5.03  # cap applied before the step's acceleration, like the log's 5.01


def test_reverse_speed_capped_at_2_and_negative():
    d = open_floor()
    d.yaw = 180.0
    drive(d, -1.0, 0.0, 0.0, 6.0)
    assert -2.03 <= d.speed <= -2.0
    assert d.x > 100.0  # reversing while facing -x moves towards +x


def test_negative_throttle_clamps_forward_speed_to_2():
    d = open_floor()
    d.x = 20.0
    drive(d, 1.0, 0.0, 0.0, 10.0)
    assert d.speed > 4.9
    d.step(-0.01, 0.0, 0.0, DT)
    assert d.speed <= 2.01


def test_acceleration_from_rest_about_0_9():
    d = open_floor()
    drive(d, 1.0, 0.0, 0.0, 0.5)
    a = d.speed / 0.5
    assert 0.81 <= a <= 0.9


def test_speed_after_2s_matches_log_band():
    # robot_log.csv: throttle 1 from rest reaches ~1.6-1.7 m/s after 2 s (0.81-0.9 m/s^2 average)
    d = open_floor()
    drive(d, 1.0, 0.0, 0.0, 2.0)
    assert 1.55 <= d.speed <= 1.75


def test_throttle_is_not_clamped_below_the_tyre_grip():
    """Unity's motor torque is 25 N m x throttle per wheel, unclamped: throttle 3 accelerates
    three times as hard as 1 (the explorer's follower uses it), within the tyres' grip."""
    one, three = open_floor(), open_floor()
    drive(one, 1.0, 0.0, 0.0, 0.5)
    drive(three, 3.0, 0.0, 0.0, 0.5)
    assert three.speed / one.speed == pytest.approx(3.0, rel=0.05)
    assert 2.4 <= three.speed / 0.5 <= 2.8


def test_braking_stops_and_never_reverses():
    d = open_floor()
    d.x = 20.0
    drive(d, 1.0, 0.0, 0.0, 4.0)
    v0 = d.speed
    drive(d, 0.0, 1.0, 0.0, 0.5)
    assert v0 - d.speed == pytest.approx(RoverDynamics.BRAKE_DECEL * 0.5, rel=0.1)
    drive(d, 0.0, 1.0, 0.0, 3.0)
    assert d.speed == 0.0 and d.v == 0.0


def test_turn_in_place_rate_and_sign():
    d = open_floor()
    drive(d, 0.0, 0.0, 15.0, 1.0)
    assert d.yaw == pytest.approx(45.0, abs=0.5)  # + steer = left/CCW, yaw increases
    d2 = open_floor()
    drive(d2, 0.0, 0.0, -15.0, 1.0)
    assert d2.yaw == pytest.approx(315.0, abs=0.5)
    assert (d.x, d.y) == (100.0, 100.0)


def test_no_turn_in_place_with_brake_or_throttle_or_zero_steer():
    for th, br, st in ((0.0, 1.0, 15.0), (0.0, 0.0, 0.0)):
        d = open_floor()
        drive(d, th, br, st, 1.0)
        assert d.yaw == 0.0
    d = open_floor()
    drive(d, 0.1, 0.0, 15.0, 1.0)  # motor input: drives a bicycle arc instead (slow)
    assert d.yaw < 20.0


def test_driving_yaw_rate_matches_bicycle_model():
    d = open_floor()
    d.x, d.y = 50.0, 100.0
    drive(d, 1.0, 0.0, 0.0, 6.0)
    v = d.v
    yaw0 = d.yaw
    d.step(1.0, 0.0, -15.0, DT)
    d.step(1.0, 0.0, -15.0, DT)
    wheel = 5.0 + 10.0 * (1 - v / 5)
    expected = math.degrees(v * math.tan(math.radians(wheel)) / 0.722)
    assert d.yaw_rate == pytest.approx(-expected, rel=0.05)  # - steer = right, yaw decreases
    assert (d.yaw - yaw0) % 360 > 180


def test_tiny_speed_reported_as_zero_and_coasting_stops():
    d = open_floor()
    d.v = 0.005
    assert d.speed == 0.0
    d.v = 1.0
    drive(d, 0.0, 0.0, 0.0, 1.0)
    assert 0.9 < d.speed < 1.0  # coasting decelerates slowly
    drive(d, 0.0, 0.0, 0.0, 60.0)
    assert d.speed == 0.0


def _wall_world() -> np.ndarray:
    nav = np.ones((200, 200), bool)
    nav[:, 110:] = False  # wall at x >= 110
    return nav


def test_collision_stops_at_wall_and_stays_stuck_while_throttling():
    d = RoverDynamics(_wall_world(), 100.0, 100.0, 0.0)
    drive(d, 1.0, 0.0, 0.0, 10.0)
    assert d.speed == 0.0
    assert 109.0 < d.x + RoverDynamics.FOOTPRINT_FRONT <= 110.0
    assert d.in_contact
    x = d.x
    drive(d, 1.0, 0.0, 0.0, 2.0)
    assert d.x == x and d.speed == 0.0
    assert d.overlap(d.x, d.y, d.yaw) == 0


def test_oblique_contact_slides_along_the_wall():
    # Heading 30 deg off the wall's tangent (yaw 60 from +x into a wall at x = 110):
    # the rover stays against the wall and works its way along it (+y).
    d = RoverDynamics(_wall_world(), 105.0, 100.0, 60.0)
    drive(d, 0.5, 0.0, 0.0, 20.0)
    assert d.in_contact
    assert d.overlap(d.x, d.y, d.yaw) == 0
    assert d.x > 108.5  # against the wall
    assert d.y > 115.0  # slid along it
    # Head-on (less than MIN_SLIDE of the motion along the wall) it stops dead.
    head_on = RoverDynamics(_wall_world(), 105.0, 100.0, 10.0)
    drive(head_on, 0.5, 0.0, 0.0, 20.0)
    y = head_on.y
    drive(head_on, 0.5, 0.0, 0.0, 5.0)
    assert head_on.y == y and head_on.speed == 0.0


def test_can_reverse_out_of_wall_contact():
    d = RoverDynamics(_wall_world(), 100.0, 100.0, 0.0)
    drive(d, 1.0, 0.0, 0.0, 10.0)
    x = d.x
    drive(d, -1.0, 0.0, 0.0, 2.0)
    assert d.speed < -1.0
    assert d.x < x - 1.0


def test_circular_obstacle_blocks():
    d = open_floor()
    d.obstacles = [(103.0, 100.0, 0.1)]
    drive(d, 1.0, 0.0, 0.0, 5.0)
    assert d.x + RoverDynamics.FOOTPRINT_FRONT < 103.0
    assert d.speed == 0.0


def test_fixed_turn_clockwise_and_move_towards_angle():
    d = open_floor()
    d.yaw = 90.0
    assert d.start_fixed_turn(90.0, 0.0)
    assert d.kinematic
    drive(d, 1.0, 0.0, 0.0, 1.0)
    assert 40.0 < d.yaw < 50.0  # 45 deg/s clockwise: telemetry yaw decreases
    drive(d, 1.0, 0.0, 0.0, 1.5)
    assert d.yaw == pytest.approx(0.0, abs=1e-9) or d.yaw == pytest.approx(360.0)
    assert not d.fixed_turn_active
    assert move_towards_angle(10.0, 20.0, -1.0) == 9.0  # negative rate moves away (never ends)


def test_fixed_turn_needs_zero_speed():
    d = open_floor()
    drive(d, 1.0, 0.0, 0.0, 1.0)
    assert not d.start_fixed_turn(90.0, 0.0)


def test_pitch_zero_at_rest_and_spread_while_driving():
    d = open_floor()
    d.x = 15.0
    drive(d, 0.0, 0.0, 0.0, 1.0)
    assert d.pitch == 0.0 and d.roll == 0.0 and d.pitch_unity == 0.0
    pitches, rolls = [], []
    for k in range(int(20 / DT)):
        t = k * DT
        steer = 15.0 * math.sin(t / 1.5) if t > 6 else 0.0
        d.step(1.0, 0.0, steer, DT)
        if d.speed > 1.0:
            pitches.append(d.pitch)
            rolls.append(d.roll)
    p5, p95 = np.percentile(pitches, [5, 95])
    assert -1.2 < p5 < 0.3 and 0.9 < p95 < 1.8  # log: p5..p95 ~ -0.6..+1.35 deg
    assert max(rolls) > 0.5 and min(rolls) < -0.5
    assert 0 <= d.pitch_unity < 360 and 0 <= d.roll_unity < 360


def test_left_turn_rolls_positive_like_log():
    d = open_floor()
    d.x = 60.0
    drive(d, 1.0, 0.0, 0.0, 4.0)
    drive(d, 1.0, 0.0, 15.0, 2.0)
    assert d.roll > 0.3  # robot_log.csv: left turns (yaw increasing) read roll ~ +1.2 deg


def _load_log():
    rows = list(csv.reader(open(LOG), delimiter=";"))[1:]

    def stamp(r):
        h, m, s, ms = r[0][-16:-4].split("_")
        return int(h) * 3600 + int(m) * 60 + int(s) + int(ms) / 1000

    t = np.array([stamp(r) for r in rows])
    vals = np.array([[float(x) for x in r[1:]] for r in rows])
    return t - t[0], vals


@pytest.mark.skipif(not LOG.exists(), reason="shared Udacity data not available")
def test_replay_of_real_log_speed_and_heading():
    """Feed the log's commands open-loop (held between rows) and compare speed and yaw."""
    t, vals = _load_log()
    steer, thr, brk, speed, x, y, pitch, yaw, roll = vals.T
    d = RoverDynamics(None, x[0], y[0], yaw[0])
    sim_speed = []
    sim_yaw = []
    for i in range(len(t)):
        if i:
            d.step(thr[i - 1], brk[i - 1], steer[i - 1], t[i] - t[i - 1])
        sim_speed.append(d.speed)
        sim_yaw.append(d.yaw)
    sim_speed = np.array(sim_speed)
    err = np.abs(sim_speed - speed)
    assert err.max() < 0.2, err.max()
    assert np.sqrt(np.mean(err**2)) < 0.04  # fitted: 0.016 m/s rms
    dyaw = (np.array(sim_yaw) - yaw + 180) % 360 - 180
    assert np.abs(dyaw).max() < 8.0  # bicycle model: ~5 deg worst drift over 13 s open loop


def test_can_turn_in_place_off_a_wall():
    d = RoverDynamics(_wall_world(), 100.0, 100.0, 0.0)
    drive(d, 1.0, 0.0, 0.0, 10.0)
    assert d.in_contact and d.speed == 0.0
    drive(d, 0.0, 0.0, 15.0, 4.0)  # 180 deg at 45 deg/s, scraping off the wall
    assert d.yaw == pytest.approx(180.0, abs=2.0)
    assert d.overlap(d.x, d.y, d.yaw) == 0
    drive(d, 1.0, 0.0, 0.0, 2.0)
    assert d.speed > 1.0  # drives away


@pytest.mark.skipif(not LOG.exists(), reason="shared Udacity data not available")
def test_replay_of_real_log_attitude():
    """Open-loop replay: pitch/roll follow the log within the fitted rms (deg)."""
    t, vals = _load_log()
    steer, thr, brk, speed, x, y, pitch, yaw, roll = vals.T
    d = RoverDynamics(None, x[0], y[0], yaw[0])
    ps, rs = [], []
    for i in range(len(t)):
        if i:
            d.step(thr[i - 1], brk[i - 1], steer[i - 1], t[i] - t[i - 1])
        ps.append(d.pitch)
        rs.append(d.roll)
    log_p = (pitch + 180) % 360 - 180
    log_r = (roll + 180) % 360 - 180
    assert np.sqrt(np.mean((np.array(ps) - log_p) ** 2)) < 0.4
    assert np.sqrt(np.mean((np.array(rs) - log_r) ** 2)) < 0.7
    moving = speed > 1
    assert np.percentile(np.array(ps)[moving], 95) > 1.0
