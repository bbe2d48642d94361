"""The soak, scaled to 2 simulated minutes (issue #8, part 3).

``benchmarks/bench_soak.py`` with ``--duration 120``: the server and the
simulator in their own processes over loopback, RSS sampled 60 times (every
2 simulated s, an hour's minutes scaled), and the same targets as the hour:
RSS growth after warm-up within 20 MB/h scaled (floor 1 MB), zero bad
frames, INFO at most once per second, no warnings or errors. About a minute
of wall time.
"""
from __future__ import annotations

import sys

from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))

import bench_soak  # noqa: E402


def test_two_minute_soak(tmp_path):
    result = bench_soak.run_soak(duration=120.0, out_dir=tmp_path)
    failed = [name for name, passed in result["checks"].items() if not passed]
    assert not failed, (failed, result["rss_growth_after_warmup_mb"], result["info_lines"],
                        result["wall_seconds"], result["log_problems"], result["report"])
    assert len(result["samples"]) >= 55
    assert result["frames"] > 10_000 and result["bad_frames"] == 0
