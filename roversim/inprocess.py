"""Moved: the in-process mission is ``mission.inprocess`` and the sweep ``python -m mission.sweep``.

The simulator knows nothing of the autopilot, so the loop that ties the two together left
``roversim``. This stub only says where things went.
"""
import sys

MESSAGE = ("roversim.inprocess has moved: run sweeps with 'python -m mission.sweep' (the same "
           "options: --autopilot, --world, --generate, --seeds, --jobs, ...); the API is "
           "mission.inprocess.run_inprocess / mission")

if __name__ == "__main__":
    sys.exit(MESSAGE)
raise ImportError(MESSAGE)
