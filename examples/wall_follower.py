"""An example plug-in autopilot: follow the left wall, seen with the report's perception.

Run it with ``python rover_drive.py --sim --autopilot examples.wall_follower:WallFollower``
(or ``--autopilot examples/wall_follower.py:WallFollower``, or against Unity without ``--sim``).

A plug-in subclasses ``autopilots.RoverAutopilot`` and writes only ``drive``: by then ``step``
has parsed the telemetry into ``self.rover`` (the starter's ``RoverState``) and segmented the
camera image (``frame.segmentation``); ``drive`` sets ``rover.throttle``, ``rover.brake`` and
``rover.steer`` (degrees, positive = left). Answering the simulator, picking up samples when
``rover.send_pickup`` is set, scoring the map and drawing the insets are done for it.
"""
import numpy as np

from autopilots import RoverAutopilot
from perception import perception_step


class WallFollower(RoverAutopilot):
    """Keep a little left of the open ground (so along the left wall); turn right in place when
    the ground ahead runs out."""

    def drive(self, telemetry, frame):
        # The report's perception: updates rover.worldmap (the scored map), the vision inset
        # and the navigable pixels' polar coordinates, rover.nav_dists / rover.nav_angles.
        rover = perception_step(self.rover, segmentation=frame.segmentation)
        if rover.nav_angles is None or len(rover.nav_angles) < 50:
            # A wall ahead: brake until stopped, then turn right in place.
            rover.throttle = 0.0
            rover.brake = rover.brake_set if rover.vel > 0.2 else 0.0
            rover.steer = -15.0
            return
        rover.throttle = 0.2 if rover.vel < 1.5 else 0.0
        rover.brake = 0.0
        rover.steer = float(np.clip(np.degrees(np.mean(rover.nav_angles)) + 8.0, -15.0, 15.0))
