"""Examples of plug-in autopilots (``--autopilot examples.wall_follower:WallFollower``)."""
