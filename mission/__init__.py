"""Missions: what ties an autopilot to the simulator.

* ``run``: the one-command mission, ``python rover_drive.py --sim`` (the server drives
  ``python -m roversim`` over real sockets, or ``--in-process`` without them).
* ``inprocess``: the in-process loop (``run_inprocess``) and one in-process mission
  (``mission``).
* ``sweep``: ``python -m mission.sweep``, missions over worlds and seeds, in parallel, on this
  machine (``--backend local``) or on Ray (``--backend ray``: ``ray_backend``, optional).
* ``task``: one mission of a sweep in its worker (``run_one``), and the files it takes along.

It imports the server, the autopilots and the simulator; none of them imports it.
"""
