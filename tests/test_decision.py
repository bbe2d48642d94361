"""Unit tests for decision.py: the report's four-mode state machine at its thresholds.

RoverState defaults: throttle_set 0.2, brake_set 10, stop_forward 50,
go_forward 500, max_vel 2.0. Angles passed in as radians, steer is degrees.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from decision import decision_step, mean_angle_deg
from supporting_functions import RoverState


def deg(*values) -> np.ndarray:
    return np.radians(np.array(values, dtype=float))


def nav(n: int, angle_deg: float = 0.0) -> np.ndarray:
    return np.full(n, math.radians(angle_deg))


def rover(mode="forward", vel=1.0, n_nav=100, angle=0.0, **kw) -> RoverState:
    r = RoverState(mode=mode, vel=vel, nav_angles=nav(n_nav, angle), nav_dists=np.ones(n_nav))
    for k, v in kw.items():
        assert hasattr(r, k), k
        setattr(r, k, v)
    return r


def test_mean_angle_deg():
    assert mean_angle_deg(deg(10, 20)) == pytest.approx(15.0)
    assert mean_angle_deg(deg(5, 10)) == pytest.approx(7.5)
    assert mean_angle_deg(deg(40)) == 15.0
    assert mean_angle_deg(deg(-40, -50)) == -15.0
    assert mean_angle_deg([]) == 0.0
    assert mean_angle_deg(0) == 0.0


# --------------------------------------------------------------------------- #
# forward
# --------------------------------------------------------------------------- #
def test_forward_with_50_nav_pixels_stays_forward():
    r = decision_step(rover(n_nav=50, vel=1.0))
    assert r.mode == "forward"
    assert (r.throttle, r.brake) == (0.2, 0)


def test_forward_with_49_nav_pixels_stops():
    r = decision_step(rover(n_nav=49, vel=1.0, steer=9.0, throttle=0.2))
    assert r.mode == "stop"
    assert (r.throttle, r.brake, r.steer) == (0, 10.0, 0)


def test_forward_throttles_below_max_vel():
    r = decision_step(rover(vel=1.99, brake=10.0))
    assert (r.throttle, r.brake) == (0.2, 0)


def test_forward_coasts_at_max_vel():
    r = decision_step(rover(vel=2.0, throttle=0.2))
    assert (r.throttle, r.brake) == (0, 0)
    assert r.mode == "forward"
    r = decision_step(rover(vel=2.5, throttle=0.2))
    assert r.throttle == 0


@pytest.mark.parametrize("prior, angles, expected", [
    (0.0, (9.0,), 3.0),  # (2*0 + 9) / 3
    (6.0, (30.0,), 9.0),  # (12 + clip(30) = 15) / 3
    (-3.0, (-60.0,), -7.0),  # (-6 - 15) / 3
    (3.0, (0.0, 18.0), 5.0),  # mean 9: (6 + 9) / 3
    (15.0, (15.0,), 15.0),
])
def test_forward_steering_smoothing(prior, angles, expected):
    r = rover(vel=1.0, steer=prior)
    r.nav_angles = np.repeat(deg(*angles), 60)
    decision_step(r)
    assert r.steer == pytest.approx(expected)


def test_forward_steering_converges_over_frames():
    r = rover(vel=1.0, angle=12.0, steer=0.0)
    steers = []
    for _ in range(3):
        decision_step(r)
        steers.append(r.steer)
    # 12/3 = 4, (8 + 12)/3 = 6.667, (13.333 + 12)/3 = 8.444
    assert steers == pytest.approx([4.0, 20 / 3, 76 / 9])


@pytest.mark.parametrize("vel, expected", [
    (0.04, 8), (0.0, 8), (-0.049, 8),  # motionless while throttling: +1
    (0.05, 7), (0.06, 7), (-0.05, 7),  # neither counts nor resets
    (0.08, 7), (-0.08, 7),  # 0.08 exactly does not reset
    (0.0801, 0), (-0.09, 0), (1.5, 0),  # moving: reset
])
def test_forward_vel_count(vel, expected):
    r = decision_step(rover(vel=vel, vel_count=7))
    assert r.vel_count == expected
    assert r.mode == "forward"


def test_forward_vel_count_does_not_count_while_coasting():
    r = decision_step(rover(vel=0.0, vel_count=7, max_vel=0.0))
    assert r.throttle == 0
    assert r.vel_count == 7


def test_forward_vel_count_not_counted_when_stopping():
    r = decision_step(rover(vel=0.0, vel_count=7, n_nav=10))
    assert r.mode == "stop" and r.vel_count == 7


def test_forward_400_motionless_frames_still_forward_401st_stuck():
    r = rover(vel=0.0, vel_count=399, stuck_count=17, steer=6.0, angle=9.0)
    decision_step(r)
    assert r.vel_count == 400 and r.mode == "forward" and r.throttle == 0.2
    decision_step(r)
    assert r.mode == "stuck"
    assert r.vel_count == 0 and r.stuck_count == 0
    assert (r.throttle, r.brake) == (0, 0)
    # decision.py reading 1: steer is reset, then smoothed once: (2*0 + 9)/3.
    assert r.steer == pytest.approx(3.0)


def test_forward_full_run_to_stuck():
    r = rover(vel=0.0, angle=0.0)
    for i in range(1, 401):
        decision_step(r)
        assert r.mode == "forward", i
        assert r.vel_count == i
    decision_step(r)
    assert r.mode == "stuck" and r.vel_count == 0


def test_moving_frame_resets_the_stuck_countdown():
    r = rover(vel=0.0, vel_count=399)
    r.vel = 0.1
    decision_step(r)
    assert r.vel_count == 0
    r.vel = 0.0
    decision_step(r)
    assert r.vel_count == 1 and r.mode == "forward"


# --------------------------------------------------------------------------- #
# rocking
# --------------------------------------------------------------------------- #
def rocking(vel=0.2, rock_deg=(5.0, 10.0), **kw) -> RoverState:
    r = rover(mode="rocking", vel=vel, **kw)
    r.rock_angles = deg(*rock_deg) if rock_deg is not None else 0
    return r


def test_rocking_creeps_below_half_a_metre_per_second():
    r = decision_step(rocking(vel=0.49, brake=10.0))
    assert (r.throttle, r.brake) == (0.1, 0)
    assert r.steer == pytest.approx(7.5)
    assert r.mode == "rocking"


def test_rocking_coasts_at_half_a_metre_per_second():
    r = decision_step(rocking(vel=0.5, throttle=0.1))
    assert r.throttle == 0
    assert r.brake == 0
    assert r.steer == pytest.approx(7.5)
    assert r.mode == "rocking"


@pytest.mark.parametrize("rock_deg, expected", [((30.0, 40.0), 15.0), ((-20.0,), -15.0),
                                                 ((-4.0, 2.0), -1.0)])
def test_rocking_steers_at_the_clipped_mean_rock_angle(rock_deg, expected):
    r = decision_step(rocking(rock_deg=rock_deg, steer=-7.0))
    assert r.steer == pytest.approx(expected)  # no smoothing


def test_rocking_rock_angles_zero_steers_straight():
    r = decision_step(rocking(rock_deg=None, steer=12.0))
    assert r.steer == 0


def test_rocking_brakes_near_sample():
    r = decision_step(rocking(vel=0.3, near_sample=True))
    assert (r.throttle, r.brake) == (0, 10.0)
    assert r.mode == "rocking"
    assert r.steer == pytest.approx(7.5)


def test_rocking_gives_up_after_200_frames_without_the_rock():
    r = decision_step(rocking(rock_spot_count=200))
    assert r.mode == "rocking"
    r = decision_step(rocking(rock_spot_count=201))
    assert r.mode == "forward"


def test_rocking_stuck_check():
    r = decision_step(rocking(vel=0.0, vel_count=400, stuck_count=3))
    assert r.mode == "stuck"
    assert r.vel_count == 0 and r.stuck_count == 0
    r = decision_step(rocking(vel=0.0, vel_count=399))
    assert r.mode == "rocking" and r.vel_count == 400
    r = decision_step(rocking(vel=0.3, vel_count=399))
    assert r.mode == "rocking" and r.vel_count == 0  # moving resets


# --------------------------------------------------------------------------- #
# stuck
# --------------------------------------------------------------------------- #
def test_stuck_reverses_for_300_frames_then_forward():
    r = rover(mode="stuck", vel=0.0, stuck_count=0, steer=10.0, brake=10.0, throttle=0.2)
    for i in range(1, 301):
        decision_step(r)
        assert r.mode == "stuck", i
        assert (r.throttle, r.steer, r.brake) == (-0.1, 0, 0)
        assert r.stuck_count == i
    decision_step(r)
    assert r.mode == "forward"
    assert r.stuck_count == 0
    assert r.steer == 0


def test_stuck_ignores_navigable_pixels():
    r = decision_step(rover(mode="stuck", vel=0.0, n_nav=0, stuck_count=5))
    assert r.mode == "stuck" and r.stuck_count == 6 and r.throttle == -0.1


# --------------------------------------------------------------------------- #
# stop
# --------------------------------------------------------------------------- #
def test_stop_brakes_above_0_2():
    r = decision_step(rover(mode="stop", vel=0.21, n_nav=1000, throttle=0.2, steer=5.0))
    assert (r.throttle, r.brake, r.steer) == (0, 10.0, 0)
    assert r.mode == "stop"


def test_stop_turns_in_place_at_0_2_with_too_little_terrain():
    r = decision_step(rover(mode="stop", vel=0.2, n_nav=499, brake=10.0))
    assert (r.throttle, r.brake, r.steer) == (0, 0, -15.0)
    assert r.mode == "stop"
    r = decision_step(rover(mode="stop", vel=-0.3, n_nav=0, brake=10.0))
    assert (r.throttle, r.brake, r.steer) == (0, 0, -15.0)


@pytest.mark.parametrize("angle, expected", [(9.0, 9.0), (30.0, 15.0), (-45.0, -15.0)])
def test_stop_goes_forward_with_500_pixels(angle, expected):
    r = decision_step(rover(mode="stop", vel=0.0, n_nav=500, angle=angle, brake=10.0, steer=-15.0))
    assert r.mode == "forward"
    assert (r.throttle, r.brake) == (0.2, 0)
    assert r.steer == pytest.approx(expected)  # clipped mean, not smoothed


def test_stop_full_cycle():
    r = rover(mode="forward", vel=1.0, n_nav=10)
    decision_step(r)
    assert r.mode == "stop"
    r.vel = 0.5
    decision_step(r)
    assert r.brake == 10.0 and r.mode == "stop"
    r.vel = 0.0
    decision_step(r)
    assert r.steer == -15.0 and r.mode == "stop"
    r.nav_angles = nav(600, 3.0)
    decision_step(r)
    assert r.mode == "forward" and r.steer == pytest.approx(3.0)


# --------------------------------------------------------------------------- #
# No vision yet, empty vision
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("mode", ["forward", "stop", "rocking", "stuck"])
def test_no_vision_data_uses_the_starter_default(mode):
    r = RoverState(mode=mode, vel=0.0, steer=7.0, brake=10.0, throttle=0.0)
    decision_step(r)
    assert (r.throttle, r.steer, r.brake) == (0.2, 0, 0)
    assert r.mode == mode


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_empty_nav_angles_never_produce_nan_steer():
    r = rover(mode="forward", vel=1.0, n_nav=0, steer=4.0)
    decision_step(r)
    assert r.mode == "stop" and r.steer == 0
    decision_step(r)  # still braking (vel 1.0)
    r.vel = 0.0
    decision_step(r)
    assert r.steer == -15.0
    # With thresholds of 0 the forward and stop branches take the mean of nothing.
    r = rover(mode="forward", vel=1.0, n_nav=0, steer=6.0, stop_forward=0)
    decision_step(r)
    assert math.isfinite(r.steer) and r.steer == pytest.approx(4.0)  # (12 + 0) / 3
    r = rover(mode="stop", vel=0.0, n_nav=0, go_forward=0)
    decision_step(r)
    assert r.mode == "forward" and r.steer == 0.0 and math.isfinite(r.steer)
    r = rocking(rock_deg=())
    decision_step(r)
    assert r.steer == 0.0


# --------------------------------------------------------------------------- #
# Pickup
# --------------------------------------------------------------------------- #
def test_pickup_when_near_sample_and_stopped():
    r = decision_step(rocking(vel=0.0, near_sample=True, picking_up=False))
    assert r.send_pickup is True
    assert r.brake == 10.0


@pytest.mark.parametrize("near_sample, vel, picking_up", [
    (False, 0.0, False), (True, 0.01, False), (True, -0.01, False), (True, 0.0, True)])
def test_no_pickup_unless_all_conditions(near_sample, vel, picking_up):
    for mode in ("rocking", "forward", "stop"):
        r = rocking(vel=vel, near_sample=near_sample, picking_up=picking_up)
        r.mode = mode
        decision_step(r)
        assert r.send_pickup is False, mode


def test_pickup_in_any_mode():
    for mode in ("forward", "stop", "stuck"):
        r = rover(mode=mode, vel=0.0, near_sample=True)
        decision_step(r)
        assert r.send_pickup is True, mode
