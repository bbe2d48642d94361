"""Benchmark the headless camera: ms per ``Renderer.render()`` and ``render_jpeg()``.

Poses follow a deterministic wall-bouncing drive (0.2 m steps) through the default world,
with small body pitch/roll oscillations (like the real log: pitch -0.6..+1.35 deg, roll
within +-1.5 deg), so the rotation-homography path is timed too. A script run on purpose,
not a test: ``python benchmarks/bench_render.py``.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from roversim.camera import Renderer  # noqa: E402
from roversim.world import World  # noqa: E402

log = logging.getLogger("bench_render")


def drive_path(world: World, n: int, step: float = 0.2) -> list[tuple[float, float, float, float, float]]:
    """``n`` poses (x, y, yaw, pitch, roll): drive straight, turn 20 deg steps at walls."""
    x, y = world.start_pos
    yaw = 30.0
    poses = []
    for i in range(n):
        for _ in range(18):
            a = math.radians(yaw)
            nx, ny = x + step * math.cos(a), y + step * math.sin(a)
            if world.is_navigable(nx + 1.0 * math.cos(a), ny + 1.0 * math.sin(a)):
                break
            yaw = (yaw + 20.0) % 360.0
        x, y = nx, ny
        poses.append((x, y, yaw, 0.4 + 0.5 * math.sin(i / 7.0), 0.8 * math.sin(i / 11.0)))
    return poses


def time_calls(fn, poses) -> np.ndarray:  # type: ignore[no-untyped-def]
    out = []
    for p in poses:
        t0 = time.perf_counter()
        fn(*p)
        out.append(time.perf_counter() - t0)
    return 1e3 * np.array(out)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Time Renderer.render() and render_jpeg() in the default world.")
    parser.add_argument("--poses", type=int, default=300, help="number of poses along the path (default 300)")
    parser.add_argument("--seed", type=int, default=None, help="world seed (default: the default world)")
    parser.add_argument("--map", type=Path, default=None, help="render this Udacity-format map_bw.png instead")
    parser.add_argument("--level", action="store_true", help="also time with pitch = roll = 0 (no warp)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.map:
        world = World.from_map_bw(args.map)
    else:
        world = World.default() if args.seed is None else World.generate(args.seed)
    t0 = time.perf_counter()
    r = Renderer(world)
    log.info("Renderer(%s) set up in %.0f ms", world.name, 1e3 * (time.perf_counter() - t0))
    poses = drive_path(world, args.poses)
    r.render(*poses[0])  # warm up
    runs = [("render()", r.render), ("render_jpeg()", r.render_jpeg)]
    for name, fn in runs:
        ms = time_calls(fn, poses)
        log.info("%-22s median %.2f ms  p95 %.2f ms  (%d poses)", name, np.median(ms), np.percentile(ms, 95), len(ms))
    if args.level:
        ms = time_calls(r.render, [(x, y, yaw, 0.0, 0.0) for x, y, yaw, _, _ in poses])
        log.info("%-22s median %.2f ms  p95 %.2f ms", "render() level", np.median(ms), np.percentile(ms, 95))


if __name__ == "__main__":
    main()
