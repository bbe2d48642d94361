"""Shared test helpers: repo on sys.path, the real Udacity data, free ports."""
from __future__ import annotations

import socket
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

UDACITY = REPO.parent / "shared" / "udacity"


def udacity_dir() -> Path:
    """The real Udacity data (read-only, never copied into the repo)."""
    return UDACITY


requires_udacity = pytest.mark.skipif(
    not (UDACITY / "test_dataset" / "robot_log.csv").is_file(),
    reason=f"real Udacity data not found at {UDACITY} (../shared/udacity beside the repo)")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# Property-based tests (hypothesis): modest example counts so that the suite stays fast on 2
# cores; no deadline (the machine is shared: a slow example is not a failure). Select another
# profile with HYPOTHESIS_PROFILE=thorough for a longer search.
try:
    from hypothesis import HealthCheck, settings
except ImportError:  # only tests/test_properties.py needs it
    pass
else:
    settings.register_profile("ci", max_examples=40, deadline=None,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.register_profile("thorough", max_examples=1000, deadline=None,
                              suppress_health_check=[HealthCheck.too_slow])
    import os as _os
    settings.load_profile(_os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def square_map_png(folder: Path, lo: int = 60, hi: int = 140) -> Path:
    """A 200x200 ``map_bw.png`` in ``folder``: navigable (white) on [lo, hi) x [lo, hi)."""
    grey = np.zeros((200, 200), np.uint8)
    grey[lo:hi, lo:hi] = 255
    path = Path(folder) / "map_bw.png"
    cv2.imwrite(str(path), grey)
    return path


@pytest.fixture(scope="module")
def ground_truth_png(tmp_path_factory) -> Path:
    """A square world's ground truth for server tests (navigable 60..140 m)."""
    return square_map_png(tmp_path_factory.mktemp("truth"))
