"""The Udacity simulator's formats, shared by the simulator (``roversim``) and the autopilot side.

* ``telemetry``: the telemetry event's fields and their locale-proof parser.
* ``telemetry_limits``: field sizes, coordinate bounds and image dimensions, checked before
  parsing or decoding.
* ``recording``: training-mode recordings (``robot_log.csv`` + ``IMG/``) and videos.
* ``camera``: the geometry of the simulator's camera (``UNITY``) and of the standard warp's.

It imports nothing of the project outside itself, so both sides may import it.
"""
