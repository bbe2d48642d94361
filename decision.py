"""Decision: the report's four-mode state machine (section 2.3.2, Listings 11-15).

Modes, with the constants of ``RoverState`` (``throttle_set`` 0.2,
``brake_set`` 10, ``stop_forward`` 50, ``go_forward`` 500, ``max_vel`` 2 m/s):

* **forward**: throttle ``throttle_set`` while below ``max_vel`` (else
  coast), no brake, steering smoothed as
  ``(2 * steer + clip(mean nav angle, +/-15)) / 3`` degrees. Fewer than
  ``stop_forward`` navigable pixels: brake, steer 0, go to **stop**. Throttling
  while ``|vel| < 0.05`` for more than 400 frames: go to **stuck**;
  ``|vel| > 0.08`` resets that count.
* **rocking** (entered from perception when more than 20 rock pixels are
  seen): creep at throttle 0.1 below 0.5 m/s (coast above), steer at the
  mean rock angle clipped to +/-15, brake ``brake_set`` when ``near_sample``;
  the same 400-frame stuck check; more than 200 frames without seeing the
  rock: back to **forward**.
* **stuck**: reverse at throttle -0.1, steer 0, no brake, for 300 frames,
  then **forward**.
* **stop**: brake while ``vel > 0.2``; once slower, release the brake and
  turn in place at steer -15 until at least ``go_forward`` navigable pixels
  are seen, then throttle, steer at the clipped mean nav angle, **forward**.

Pickup is the Udacity starter's rule: ``send_pickup`` only when
``near_sample`` is set, the speed is exactly 0 and no pickup is under way.
The simulator freezes for good on a ``pickup`` with no sample near, so
nothing else ever requests one.

Where the report's listings are garbled or silent, and how they are read here:

1. Listing 11 lost its indentation. The reading used: the ``|vel| > 0.08``
   reset runs first in every forward frame; the ``|vel| < 0.05`` count sits
   inside the "below ``max_vel``, throttle" branch; ``brake = 0`` and the
   steering update run for every frame with enough navigable terrain, also in
   the frame that switches to **stuck** (so that frame's steer is
   ``(2*0 + clip(mean))/3``, literally as listed).
2. Listing 14 (rocking): the 200-frame give-up check comes first; the steer
   and ``near_sample`` lines belong to the "still rocking" branch. When the
   rock is out of sight perception sets ``rock_angles = 0``, so the rover
   steers straight.
3. Listing 15 (stuck): the ``stuck_count > 300`` exit is inside the stuck
   branch (its comment says the behaviour "only needs to occur for 300
   processed frames"); at top level it would never run while stuck.
4. Listing 16 (stop): the two "vel <= 0.2" sub-cases are independent ``if``s
   as listed (not ``if``/``else``), which is equivalent.
5. The report does not show what happens when there is no vision data yet
   (``nav_angles is None``): the starter's default is used (throttle
   ``throttle_set``, steer 0, brake 0).
6. A mean over no pixels (``nav_angles`` empty) is undefined; it is taken as
   0 degrees so that no NaN steering can ever be produced.
7. The report's table says the speed is capped at 2 m/s; that is
   ``max_vel``, the starter's value, not a simulator limit.

All angles here are degrees (+ = left); speeds m/s; counts are frames, i.e.
telemetry messages processed (the simulator sends several per rendered
frame, so 400 frames is a few seconds, as in the real simulator).
"""
from __future__ import annotations

import numpy as np

from compiled import kernels
from supporting_functions import RoverState

STUCK_FRAMES = 400  # frames nearly motionless before declaring 'stuck'
STUCK_SPEED = 0.05  # m/s, below this counts as motionless
MOVING_SPEED = 0.08  # m/s, above this resets the motionless count
REVERSE_FRAMES = 300  # frames spent reversing when stuck
REVERSE_THROTTLE = -0.1
ROCK_LOST_FRAMES = 200  # frames without the rock before giving up
ROCK_CREEP_THROTTLE = 0.1
ROCK_CREEP_SPEED = 0.5  # m/s
STOP_SPEED = 0.2  # m/s, brake above this in 'stop'
MAX_STEER = 15.0  # degrees
TURN_STEER = -15.0  # degrees, turning in place (clockwise) in 'stop'


def mean_angle_deg(angles) -> float:
    """Mean of angles in radians, as degrees clipped to +/-15 (0 if none)."""
    angles = np.asarray(angles, dtype=float)
    if angles.size == 0:
        return 0.0
    mean = kernels.mean_degrees(angles) if angles.ndim == 1 else np.mean(angles * 180 / np.pi)
    return float(np.clip(mean, -MAX_STEER, MAX_STEER))


def _count_motionless(Rover: RoverState) -> None:
    """The report's stuck hysteresis: called while throttling."""
    if abs(Rover.vel) < STUCK_SPEED:
        Rover.vel_count += 1
        if Rover.vel_count > STUCK_FRAMES:
            Rover.vel_count = 0
            Rover.stuck_count = 0
            Rover.throttle = 0
            Rover.brake = 0
            Rover.steer = 0
            Rover.mode = "stuck"


def decision_step(Rover: RoverState) -> RoverState:
    """Set ``Rover.throttle``, ``brake``, ``steer``, ``mode`` and ``send_pickup``."""
    if Rover.nav_angles is None:
        Rover.throttle = Rover.throttle_set
        Rover.steer = 0
        Rover.brake = 0
    elif Rover.mode == "forward":
        if abs(Rover.vel) > MOVING_SPEED:
            Rover.vel_count = 0
        if len(Rover.nav_angles) >= Rover.stop_forward:
            if Rover.vel < Rover.max_vel:
                Rover.throttle = Rover.throttle_set
                _count_motionless(Rover)
            else:
                Rover.throttle = 0
            Rover.brake = 0
            Rover.steer = (2 * Rover.steer + mean_angle_deg(Rover.nav_angles)) / 3
        else:
            Rover.throttle = 0
            Rover.brake = Rover.brake_set
            Rover.steer = 0
            Rover.mode = "stop"
    elif Rover.mode == "rocking":
        if abs(Rover.vel) > MOVING_SPEED:
            Rover.vel_count = 0
        if Rover.rock_spot_count > ROCK_LOST_FRAMES:
            Rover.mode = "forward"
        else:
            if Rover.vel < ROCK_CREEP_SPEED:
                Rover.throttle = ROCK_CREEP_THROTTLE
                Rover.brake = 0
                _count_motionless(Rover)
            else:
                Rover.throttle = 0
            Rover.steer = mean_angle_deg(Rover.rock_angles)
            if Rover.near_sample:
                Rover.throttle = 0
                Rover.brake = Rover.brake_set
    elif Rover.mode == "stuck":
        Rover.stuck_count += 1
        Rover.steer = 0
        Rover.throttle = REVERSE_THROTTLE
        Rover.brake = 0
        if Rover.stuck_count > REVERSE_FRAMES:
            Rover.stuck_count = 0
            Rover.steer = 0
            Rover.mode = "forward"
    elif Rover.mode == "stop":
        if Rover.vel > STOP_SPEED:
            Rover.throttle = 0
            Rover.brake = Rover.brake_set
            Rover.steer = 0
        else:
            if len(Rover.nav_angles) < Rover.go_forward:
                Rover.throttle = 0
                Rover.brake = 0
                Rover.steer = TURN_STEER
            if len(Rover.nav_angles) >= Rover.go_forward:
                Rover.throttle = Rover.throttle_set
                Rover.brake = 0
                Rover.steer = mean_angle_deg(Rover.nav_angles)
                Rover.mode = "forward"

    if Rover.near_sample and Rover.vel == 0 and not Rover.picking_up:
        Rover.send_pickup = True
    return Rover
