"""The autopilot server: what the Unity simulator (or roversim) connects to.

* ``compat``: the Socket.IO compatibility layer (``CompatServer``, version checks, websocket
  speed-ups, orjson encoding).
* ``rover_server``: ``RoverServer``, one autopilot per connection, recordings, snapshots.
* ``snapshots``: ``save_snapshot`` (map.png, worldmap.npy, stats.json, atomically).
* ``startup``: logging, memory tuning, the version check.

Its defences (message limits, the origin check, write errors, the ground-truth check) are in
``safeguards``. It imports the autopilots, never the missions, the CLI or the simulator.
"""
from .rover_server import RoverServer  # noqa: F401
from .snapshots import save_snapshot  # noqa: F401
from .startup import setup_logging, start_up  # noqa: F401
