"""Generate the project's own recorded-frames fixture, ``tests/fixtures/sim_run``.

It is a real run: ``rover_drive.py --sim`` drives the headless simulator on
the default world for a few simulated seconds with ``--record``, so the
folder holds a Udacity training-mode recording (``robot_log.csv`` + ``IMG/``)
plus ``map_bw.png`` and ``samples.json``, and ``expected.json``: the mission's
own mapped/fidelity figures, which replaying the recording must reproduce.

Usage: ``python tools/make_fixture.py [--duration 3] [--seed 4] [--out DIR]``
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "tests" / "fixtures" / "sim_run"


def make_fixture(out: Path, duration: float, seed: int) -> dict:
    """Record a short mission into ``out`` (replaced); returns its report."""
    if out.exists():
        shutil.rmtree(out)
    with tempfile.TemporaryDirectory() as tmp:
        report_path = Path(tmp) / "report.json"
        subprocess.run([sys.executable, str(REPO / "rover_drive.py"), "--sim", "--no-progress",
                        "--duration", str(duration), "--seed", str(seed),
                        "--record", str(out), "--snapshots", str(Path(tmp) / "snap"),
                        "--report", str(report_path)],
                       check=True, cwd=REPO, stdout=subprocess.DEVNULL)
        report = json.loads(report_path.read_text())
    expected = {key: report[key] for key in ("mapped_percent", "fidelity_percent", "frames",
                                             "seed", "sim_time")}
    (out / "expected.json").write_text(json.dumps(expected, indent=2) + "\n")
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=3.0,
                        help="simulated seconds to record (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=4, help="mission seed (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help="output folder, replaced (default: %(default)s)")
    args = parser.parse_args()
    report = make_fixture(args.out, args.duration, args.seed)
    size = sum(p.stat().st_size for p in args.out.rglob("*") if p.is_file())
    print(f"{args.out}: {report['frames']} frames, {size / 1e6:.2f} MB, mapped "
          f"{report['mapped_percent']} % at {report['fidelity_percent']} % fidelity")


if __name__ == "__main__":
    main()
