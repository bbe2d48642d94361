"""Deprecated: mission sweeps are ``python -m mission.sweep`` (one command for every world).

This wrapper forwards its options there, over the wire as it always ran (``--transport wire``
unless another is given); ``--seeds 0 1 2``, ``--worlds``, ``--jobs``, ``--autopilot``,
``--duration``, ``--fps``, ``--no-progress`` and ``--out`` mean what they meant.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mission import sweep  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    print("benchmarks/bench_mission.py is deprecated: use 'python -m mission.sweep' "
          "(the same options, and --world/--generate)", file=sys.stderr)
    return sweep.main(["--transport", "wire", *argv])


if __name__ == "__main__":
    sys.exit(main())
