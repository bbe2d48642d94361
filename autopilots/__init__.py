"""Autopilots: the plug-in protocol, the registry, and the report's autopilot.

* ``base``: the protocol (``Autopilot``), the starter-state base ``RoverAutopilot`` and the
  command helpers (``data_payload``, ``command_value``, ``skip_insets``).
* ``registry``: ``--autopilot NAME|module:Class|file.py:Class``.
* ``report``: the report's autopilot (perception + decision), the default.

The explorer autopilot is a plug-in of its own package, ``explorer``. Autopilots import the
pipeline (``perception``, ``decision``, ``supporting_functions``) and ``formats``; never the
server, the missions, the CLI or the simulator.
"""
from .base import (Autopilot, Frame, RoverAutopilot, command_value, data_payload,  # noqa: F401
                   skip_insets)
from .registry import AUTOPILOTS, DEFAULT_AUTOPILOT, autopilot_class, autopilot_options  # noqa: F401
