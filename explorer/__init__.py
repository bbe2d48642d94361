"""The explorer autopilot (``--autopilot explorer``), one algorithm per module.

* :mod:`explorer.mapping`: evidence grid (navigable / obstacle votes per cell, attitude and range
  gates) and the rock catalogue;
* :mod:`explorer.planning`: cost grid with clearance, frontiers, shortest paths (scikit-image
  ``MCP_Geometric``);
* :mod:`explorer.control`: pure pursuit and the speed profile;
* :mod:`explorer.recovery`: stuck detection from the pose and the escalation ladder;
* :mod:`explorer.autopilot`: the state machine, ``ExplorerAutopilot``;
* :mod:`explorer.kernels`: numba kernels of the per-frame hot spots (votes, ground points,
  decisions, floods, the lookahead search), each equal to the NumPy formula it replaced.
"""
