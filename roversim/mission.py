"""Moved: the one-command mission is ``mission.run`` (``python rover_drive.py --sim``).

The simulator knows nothing of the autopilot, so the mission that ties the two together left
``roversim``. This stub only says where it went.
"""
import sys

MESSAGE = ("roversim.mission has moved: run 'python rover_drive.py --sim' (or 'python -m "
           "mission.run'); the API is mission.run")

if __name__ == "__main__":
    sys.exit(MESSAGE)
raise ImportError(MESSAGE)
