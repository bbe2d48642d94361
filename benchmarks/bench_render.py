"""Benchmark the headless camera: ms per ``Renderer.render()`` and ``render_jpeg()``, set-up
time, and how faithfully the frames segment compared with Udacity's real frames.

Timing: poses follow a deterministic wall-bouncing drive (0.2 m steps) through the default
world, with small body pitch/roll oscillations (like the real log: pitch -0.6..+1.35 deg, roll
within +-1.5 deg), so the rotation-homography path is timed too.

Fidelity (needs ``../shared/udacity``; skipped with a message without it): every real
``test_dataset`` frame (283) is rendered at its logged pose on Udacity's ``map_bw.png`` with the
simulator's conventions (``roversim.realdata.render_logged``: JPEG round trip, the renderer
gets -roll); the autopilot's warped navigable and obstacle masks (``perception.segment``) of
the real and the rendered frame are compared inside the field of view (``perception.FOV_MASK``)
and the per-frame IoU medians are printed.

``--reference old_camera.py`` loads another version of ``roversim/camera.py`` (e.g.
``git show main:roversim/camera.py > /tmp/camera_main.py``) and measures it in the same run:
timing interleaved pose by pose (same machine load), pixel differences of ``render()`` on the
benchmark poses, and its IoU medians.

A script run on purpose, not a test: ``python benchmarks/bench_render.py``.
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import math
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Callable, Sequence

t_import = time.perf_counter()
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from roversim import camera  # noqa: E402

IMPORT_MS = 1e3 * (time.perf_counter() - t_import)

from roversim.realdata import load_real_frame, mask_iou, read_robot_log, render_logged  # noqa: E402
from roversim.world import World  # noqa: E402

log = logging.getLogger("bench_render")

Pose = tuple[float, float, float, float, float]


def drive_path(world: World, n: int, step: float = 0.2) -> list[Pose]:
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


def time_calls(fns: Sequence[Callable], poses: Sequence[Pose], rounds: int = 1,  # type: ignore[type-arg]
               clock: Callable[[], float] = time.perf_counter) -> np.ndarray:
    """ms per call, (rounds, len(fns), len(poses)); the functions are interleaved pose by pose
    so that they share the machine's load."""
    out = np.zeros((rounds, len(fns), len(poses)))
    for r in range(rounds):
        for j, p in enumerate(poses):
            for i, fn in enumerate(fns):
                t0 = clock()
                fn(*p)
                out[r, i, j] = clock() - t0
    return 1e3 * out


def load_reference(path: Path) -> ModuleType:
    """Import another version of ``roversim/camera.py`` under the name ``camera_reference``."""
    spec = importlib.util.spec_from_file_location("camera_reference", path)
    if spec is None or spec.loader is None:
        raise ImportError(path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def set_up(cls: type, world: World) -> tuple[object, float]:
    t0 = time.perf_counter()
    r = cls(world)
    return r, 1e3 * (time.perf_counter() - t0)


def fidelity(renderer_cls: type, udacity: Path) -> tuple[float, float, int]:
    """Median per-frame IoU (navigable, obstacle) of the real test_dataset frames and the frames
    ``renderer_cls`` renders at their logged poses on Udacity's map, inside the field of view."""
    import perception  # the autopilot's segmentation (repository root)

    world = World.from_map_bw(udacity / "calibration_images" / "map_bw.png")
    r = renderer_cls(world)
    ious_nav, ious_obs = [], []
    for frame in read_robot_log(udacity / "test_dataset" / "robot_log.csv"):
        _, nav_real, obs_real, _ = perception.segment(load_real_frame(frame))
        _, nav_sim, obs_sim, _ = perception.segment(render_logged(r, frame))
        ious_nav.append(mask_iou(nav_real, nav_sim, perception.FOV_MASK))
        ious_obs.append(mask_iou(obs_real, obs_sim, perception.FOV_MASK))
    return float(np.nanmedian(ious_nav)), float(np.nanmedian(ious_obs)), len(ious_nav)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Time Renderer.render() and render_jpeg() in the default world "
                                                 "and measure the frames' fidelity to the real test_dataset.")
    parser.add_argument("--poses", type=int, default=300, help="number of poses along the path (default 300)")
    parser.add_argument("--seed", type=int, default=None, help="world seed (default: the default world)")
    parser.add_argument("--map", type=Path, default=None, help="render this Udacity-format map_bw.png instead")
    parser.add_argument("--level", action="store_true", help="also time with pitch = roll = 0 (no warp)")
    parser.add_argument("--rounds", type=int, default=3,
                        help="passes over the poses (default 3); also reported: the median of each pose's "
                             "best pass, which shrugs off other processes' load on a shared machine")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="wall-clock time (default) or this thread's CPU time (ignores time spent "
                             "waiting for a core when other processes load the machine)")
    parser.add_argument("--reference", type=Path, default=None,
                        help="another version of roversim/camera.py to measure alongside")
    parser.add_argument("--udacity", type=Path, default=ROOT.parent / "shared" / "udacity",
                        help="real Udacity data for the fidelity measure (default ../shared/udacity)")
    parser.add_argument("--no-fidelity", action="store_true", help="skip the real-frame IoU measure")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    log.info("import roversim.camera: %.0f ms; timing with the %s clock", IMPORT_MS, args.clock)
    if args.map:
        world = World.from_map_bw(args.map)
    else:
        world = World.default() if args.seed is None else World.generate(args.seed)
    classes = {"new": camera.Renderer}
    if args.reference:
        classes["reference"] = load_reference(args.reference).Renderer
    renderers = {}
    poses = drive_path(world, args.poses)
    for name, cls in classes.items():
        r, ms = set_up(cls, world)
        t0 = time.perf_counter()
        r.render(*poses[0])  # warm up (with a compiled kernel: its first call)
        first = 1e3 * (time.perf_counter() - t0)
        log.info("[%s] Renderer(%s) set up in %.0f ms, first render() %.1f ms", name, world.name, ms, first)
        renderers[name] = r
    names = list(renderers)
    runs = [("render()", [renderers[k].render for k in names]),
            ("render_jpeg()", [renderers[k].render_jpeg for k in names])]
    if args.level:
        runs.append(("render() level", [renderers[k].render for k in names]))
    for label, fns in runs:
        ps = [(x, y, yaw, 0.0, 0.0) for x, y, yaw, _, _ in poses] if label.endswith("level") else poses
        clock = time.perf_counter if args.clock == "wall" else time.thread_time
        ms = time_calls(fns, ps, max(args.rounds, 1), clock)
        for k, name in enumerate(names):
            every, best = ms[:, k].ravel(), ms[:, k].min(axis=0)
            log.info("[%s] %-16s median %.2f ms  p95 %.2f ms  (%d calls); best of %d per pose: median %.2f  p95 %.2f",
                     name, label, np.median(every), np.percentile(every, 95), every.size, ms.shape[0],
                     np.median(best), np.percentile(best, 95))
    if "reference" in renderers:
        new, ref = renderers["new"], renderers["reference"]
        diff = np.stack([np.abs(new.render(*p).astype(np.int16) - ref.render(*p).astype(np.int16))
                         for p in poses])
        log.info("render() new vs reference over %d poses: mean |diff| %.3f, p99 %.0f, max %d (0..255); "
                 "%.3f %% of values differ by more than 8", len(poses), diff.mean(), np.percentile(diff, 99),
                 diff.max(), 100 * (diff > 8).mean())
    if args.no_fidelity:
        return
    if not (args.udacity / "test_dataset" / "robot_log.csv").exists():
        log.info("fidelity: skipped, real Udacity data not found in %s", args.udacity)
        return
    for name, cls in classes.items():
        nav, obs, n = fidelity(cls, args.udacity)
        log.info("[%s] fidelity over %d real frames: median IoU navigable %.3f, obstacle %.3f", name, n, nav, obs)


if __name__ == "__main__":
    main()
