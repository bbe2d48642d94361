"""roversim: a headless imitation of the Udacity "Search and Sample Return" Unity rover simulator.

It provides the world (ground truth map + height field, ``roversim.world``), a ray-marching camera
renderer that produces frames like the Unity RecordCam (``roversim.camera``), rover dynamics,
the Socket.IO wire protocol and a simulator server, so the autopilot can be tested without Unity.
Submodules are imported explicitly (``from roversim.world import World``); nothing heavy is
imported here.
"""
