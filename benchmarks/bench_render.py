"""Benchmark the headless camera: ms per ``Renderer.render()`` and ``render_jpeg()``, set-up
time, and how faithfully the frames segment compared with Udacity's real frames.

Timing: poses follow a deterministic wall-bouncing drive (0.2 m steps) through the default
world, with small body pitch/roll oscillations (like the real log: pitch -0.6..+1.35 deg, roll
within +-1.5 deg), so the rotation-homography path is timed too. ``--no-timing`` skips it.

Fidelity (needs ``../shared/udacity``; skipped with a message without it): every real
``test_dataset`` frame (283) is rendered at its logged pose on Udacity's ``map_bw.png`` with
its 33 spawn points (``udacity_world``: the world roversim drives as Udacity's) and with the
simulator's conventions (``roversim.realdata.render_logged``: JPEG round trip, the renderer
gets -roll); the autopilot's warped navigable and obstacle masks (``perception.segment``) of
the real and the rendered frame are compared inside the field of view (``perception.FOV_MASK``)
and the per-frame IoU medians are printed.

Per recording (``--recordings DIR [DIR ...]``: recording folders, or folders of them; real
Unity training-mode recordings, read by ``formats.recording.read_recording``): Udacity's
``test_dataset`` first, then each recording gets a row with its frames, logged x/y ranges,
the same two IoU medians and the world-map **cell agreement**: the report's perception
(``perception_step``, as ``replay.py`` runs it) builds one world map from the real frames
and one from the rendered frames at the logged poses, and the agreement is the share of the
cells mapped by either (navigable or obstacle) on which both say the same
(``recording_fidelity``, ``cell_agreement``). ``--out results.json`` writes every figure,
per-frame IoUs included.

``--reference old_camera.py`` loads another version of ``roversim/camera.py`` (e.g.
``git show main:roversim/camera.py > /tmp/camera_main.py``) and measures it in the same run:
timing interleaved pose by pose (same machine load), pixel differences of ``render()`` on the
benchmark poses, its IoU medians and its per-recording table.

A script run on purpose, not a test: ``python benchmarks/bench_render.py
[--no-timing --recordings /path/to/recordings --out results.json]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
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


def udacity_world(udacity: Path) -> World:
    """Udacity's map as roversim drives it (``--worlds udacity``, ``tools/make_sim_vs_real.py``):
    ``map_bw.png`` with the real simulator's 33 spawn points when ``spawn_points.json`` is there
    (a spawn point deep in a black area gets its floor channel, ``World.from_map_bw``)."""
    spawn = udacity / "spawn_points.json"
    return World.from_map_bw(udacity / "calibration_images" / "map_bw.png",
                             spawn if spawn.is_file() else None)


def fidelity(renderer_cls: type, udacity: Path) -> tuple[float, float, int]:
    """Median per-frame IoU (navigable, obstacle) of the real test_dataset frames and the frames
    ``renderer_cls`` renders at their logged poses on Udacity's map, inside the field of view."""
    import perception  # the autopilot's segmentation (repository root)

    world = udacity_world(udacity)
    r = renderer_cls(world)
    ious_nav, ious_obs = [], []
    for frame in read_robot_log(udacity / "test_dataset" / "robot_log.csv"):
        _, nav_real, obs_real, _ = perception.segment(load_real_frame(frame))
        _, nav_sim, obs_sim, _ = perception.segment(render_logged(r, frame))
        ious_nav.append(mask_iou(nav_real, nav_sim, perception.FOV_MASK))
        ious_obs.append(mask_iou(obs_real, obs_sim, perception.FOV_MASK))
    return float(np.nanmedian(ious_nav)), float(np.nanmedian(ious_obs)), len(ious_nav)


# ----------------------------------------------------------------------------- recordings
def map_classes(worldmap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(navigable, obstacle) cells of the report's world map (Listing 10 keeps them apart:
    a navigable sighting clears the obstacle evidence and an obstacle one the navigable)."""
    nav = worldmap[:, :, 2] > 0
    return nav, (worldmap[:, :, 0] > 0) & ~nav


def cell_agreement(real_map: np.ndarray, sim_map: np.ndarray) -> tuple[float, int]:
    """(% of the cells mapped by either world map on which both say the same, navigable or
    obstacle; the number of those cells). A cell only one map has counts as a disagreement.
    NaN when neither maps anything."""
    real_nav, real_obs = map_classes(real_map)
    sim_nav, sim_obs = map_classes(sim_map)
    either = real_nav | real_obs | sim_nav | sim_obs
    agree = (real_nav & sim_nav) | (real_obs & sim_obs)
    n = int(np.count_nonzero(either))
    return (100.0 * int(np.count_nonzero(agree)) / n if n else float("nan")), n


def find_recordings(paths: Sequence[Path]) -> list[Path]:
    """Recording folders (holding ``robot_log.csv``): each path itself, or the folders right
    inside it that hold one (sorted by name)."""
    found = []
    for path in paths:
        if (path / "robot_log.csv").is_file():
            found.append(path)
            continue
        inside = sorted(p for p in path.iterdir() if (p / "robot_log.csv").is_file()) if path.is_dir() else []
        if not inside:
            raise FileNotFoundError(f"{path}: no robot_log.csv in it nor in a folder inside it")
        found.extend(inside)
    return found


#: deg: a frame with |pitch| or |roll| above this is "tilted" (the explorer's level gate): the
#: rover is on a slope (often climbing a wall foot), whose height the log does not give
LEVEL_DEG = 2.0


def recording_fidelity(folder: Path, renderer: object, ground_truth: np.ndarray | None = None,
                       name: str | None = None) -> dict:
    """How alike one real recording and roversim's frames at its logged poses are.

    Every frame of ``folder`` (``formats.recording.read_recording``: any log variant; rows
    whose image is missing are skipped and counted) is rendered by ``renderer`` at its logged
    pose with the simulator's conventions (``roversim.realdata.render_logged``: JPEG round
    trip, -roll). Both frames are segmented by the autopilot (``perception.segment``):

    * ``nav_iou`` / ``obs_iou``: median per-frame IoU of the warped navigable / obstacle masks
      inside the field of view (``perception.FOV_MASK``), as for the test_dataset figure;
    * ``cell_agreement``: two world maps are built by the report's perception at the logged
      poses (``perception_step``, as ``replay.py`` does), one from the real frames and one
      from the rendered ones; the % of cells mapped by either on which both agree
      (navigable vs obstacle; ``cell_agreement()``).

    Also returned: ``frames``, ``skipped`` (rows without an image), ``x`` / ``y`` (logged
    ranges, m), the cells each map has navigable / obstacle, the cells navigable in the
    rendered map but obstacle in the real one (``sim_nav_real_obs``: sand where Unity shows
    rock) and the reverse, the per-frame IoUs, and with ``ground_truth`` (the starter's
    (200, 200, 3) map) each map's fidelity (% of its navigable cells navigable there).
    Diagnostics: ``tilted_percent`` (frames with |pitch| or |roll| > ``LEVEL_DEG``: on a slope
    whose height the log does not give), the IoU medians over the level frames only
    (``nav_iou_level``, ``obs_iou_level``), and ``nav_pixels_percent``: the navigable pixels
    of either frame (field of view, all frames) split into navigable in both, navigable in
    the rendered frame only while the real one says obstacle / neither (mid-grey: too dark
    for sand, too bright for rock), and the reverse.
    """
    import perception  # the autopilot's segmentation and mapping (repository root)
    from formats.recording import iter_recording_images, read_recording
    from roversim.realdata import LoggedFrame
    from supporting_functions import RoverState, map_statistics

    frames = read_recording(folder)
    real, sim = RoverState(), RoverState()
    ious_nav, ious_obs, tilted = [], [], []
    fov = perception.FOV_MASK != 0
    # navigable pixels (in the field of view) that only one frame has, by what the other says
    pixels = dict.fromkeys(("nav_both", "sim_nav_real_obs", "sim_nav_real_neither",
                            "real_nav_sim_obs", "real_nav_sim_neither"), 0)
    for i, (row, image) in enumerate(iter_recording_images(frames)):
        logged = LoggedFrame.from_log(i, row.image_path, row.x, row.y, row.pitch, row.yaw, row.roll)
        seg_real = perception.segment(image)
        seg_sim = perception.segment(render_logged(renderer, logged))
        ious_nav.append(mask_iou(seg_real[1], seg_sim[1], perception.FOV_MASK))
        ious_obs.append(mask_iou(seg_real[2], seg_sim[2], perception.FOV_MASK))
        tilted.append(max(abs(logged.pitch_deg), abs(logged.roll_deg)) > LEVEL_DEG)
        (rn, ro), (sn, so) = ((m[1].view(bool) & fov, m[2].view(bool) & fov) for m in (seg_real, seg_sim))
        pixels["nav_both"] += int(np.count_nonzero(rn & sn))
        pixels["sim_nav_real_obs"] += int(np.count_nonzero(sn & ro))
        pixels["sim_nav_real_neither"] += int(np.count_nonzero(sn & ~rn & ~ro))
        pixels["real_nav_sim_obs"] += int(np.count_nonzero(rn & so))
        pixels["real_nav_sim_neither"] += int(np.count_nonzero(rn & ~sn & ~so))
        for rover, seg in ((real, seg_real), (sim, seg_sim)):
            rover.img, rover.pos, rover.yaw = image, (row.x, row.y), row.yaw
            perception.perception_step(rover, seg)
    agreement, cells = cell_agreement(real.worldmap, sim.worldmap)
    (real_nav, real_obs), (sim_nav, sim_obs) = map_classes(real.worldmap), map_classes(sim.worldmap)
    xs, ys = [f.x for f in frames], [f.y for f in frames]
    level = ~np.array(tilted, bool)
    nav_union = sum(pixels.values())  # the five kinds split the navigable pixels of either frame
    out = {
        "name": name or folder.name, "path": str(folder), "frames": len(frames),
        "skipped": frames.missing_images,
        "x": [min(xs), max(xs)] if frames else None, "y": [min(ys), max(ys)] if frames else None,
        "nav_iou": float(np.nanmedian(ious_nav)) if frames else float("nan"),
        "obs_iou": float(np.nanmedian(ious_obs)) if frames else float("nan"),
        "cell_agreement": agreement, "cells": cells,
        "real_nav_cells": int(real_nav.sum()), "sim_nav_cells": int(sim_nav.sum()),
        "real_obs_cells": int(real_obs.sum()), "sim_obs_cells": int(sim_obs.sum()),
        "sim_nav_real_obs": int((sim_nav & real_obs).sum()),
        "real_nav_sim_obs": int((real_nav & sim_obs).sum()),
        "tilted_percent": 100.0 * float(np.mean(tilted)) if frames else float("nan"),
        "nav_iou_level": float(np.nanmedian(np.array(ious_nav)[level])) if level.any() else float("nan"),
        "obs_iou_level": float(np.nanmedian(np.array(ious_obs)[level])) if level.any() else float("nan"),
        "nav_pixels_percent": {k: 100.0 * v / max(nav_union, 1) for k, v in pixels.items()},
        "per_frame_nav_iou": [round(v, 4) for v in ious_nav],
        "per_frame_obs_iou": [round(v, 4) for v in ious_obs],
    }
    if ground_truth is not None:
        out["real_map_fidelity"] = map_statistics(real.worldmap, ground_truth, None).fidelity
        out["sim_map_fidelity"] = map_statistics(sim.worldmap, ground_truth, None).fidelity
    return out


def _range(r: list[float] | None) -> str:
    return "-" if r is None else f"{r[0]:.1f}..{r[1]:.1f}"


def recording_table(rows: Sequence[dict]) -> str:
    """The per-recording rows as a text table."""
    head = (f"{'recording':<52} {'frames':>6} {'x (m)':>12} {'y (m)':>12} {'nav IoU':>7} "
            f"{'obs IoU':>7} {'cells agree':>11} {'cells':>5} {'tilted':>6} {'level nav/obs':>13} "
            f"{'map fid. real/sim':>17}")
    lines = [head, "-" * len(head)]
    for r in rows:
        fid = (f"{r['real_map_fidelity']:.1f}/{r['sim_map_fidelity']:.1f}"
               if "real_map_fidelity" in r else "-")
        lines.append(f"{r['name'][:52]:<52} {r['frames']:>6} {_range(r['x']):>12} {_range(r['y']):>12} "
                     f"{r['nav_iou']:>7.3f} {r['obs_iou']:>7.3f} {r['cell_agreement']:>10.1f}% "
                     f"{r['cells']:>5} {r['tilted_percent']:>5.1f}% "
                     f"{r['nav_iou_level']:>6.3f}/{r['obs_iou_level']:.3f} {fid:>17}")
    return "\n".join(lines)


def recordings_fidelity(classes: dict[str, type], udacity: Path, folders: Sequence[Path],
                        progress: bool = True) -> dict[str, list[dict]]:
    """``recording_fidelity`` of Udacity's test_dataset (first, when found) and of every
    folder, on Udacity's map (``udacity_world``), for each renderer class; logs a table per
    class and returns {class name: rows}."""
    from supporting_functions import load_ground_truth

    map_bw = udacity / "calibration_images" / "map_bw.png"
    if not map_bw.is_file():
        raise FileNotFoundError(f"Udacity's map_bw.png not found in {udacity} (--udacity)")
    world = udacity_world(udacity)
    truth = load_ground_truth(map_bw)
    todo = [(f"udacity/test_dataset", udacity / "test_dataset")] \
        if (udacity / "test_dataset" / "robot_log.csv").is_file() else []
    todo += [(f.name, f) for f in folders]
    results = {}
    for label, cls in classes.items():
        renderer = cls(world)
        rows = []
        for name, folder in todo:
            t0 = time.perf_counter()
            row = recording_fidelity(folder, renderer, truth, name)
            if progress:
                log.info("[%s] %s: %d frames in %.0f s: IoU %.3f / %.3f, cells %.1f %%", label, name,
                         row["frames"], time.perf_counter() - t0, row["nav_iou"], row["obs_iou"],
                         row["cell_agreement"])
            rows.append(row)
        log.info("[%s] per recording, on %s (%s):\n%s", label, world.name, map_bw, recording_table(rows))
        results[label] = rows
    return results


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
    parser.add_argument("--recordings", type=Path, nargs="+", default=None, metavar="DIR",
                        help="real Unity recordings (a folder with robot_log.csv + IMG/, or a folder of "
                             "such folders): per recording, the IoU medians and the world-map cell "
                             "agreement on Udacity's map, Udacity's test_dataset first")
    parser.add_argument("--no-timing", action="store_true", help="skip the timing (e.g. with --recordings)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write the figures (timing, fidelity, per-recording rows) to this JSON file")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    classes = {"new": camera.Renderer}
    if args.reference:
        classes["reference"] = load_reference(args.reference).Renderer
    folders = find_recordings(args.recordings) if args.recordings else []
    results: dict = {"timing": {}, "fidelity": {}, "recordings": {}}
    if not args.no_timing:
        results["timing"] = timing(args, classes)
    if not args.no_fidelity:
        if not (args.udacity / "test_dataset" / "robot_log.csv").exists():
            log.info("fidelity: skipped, real Udacity data not found in %s", args.udacity)
        else:
            for name, cls in classes.items():
                nav, obs, n = fidelity(cls, args.udacity)
                log.info("[%s] fidelity over %d real frames: median IoU navigable %.3f, obstacle %.3f",
                         name, n, nav, obs)
                results["fidelity"][name] = {"frames": n, "nav_iou": nav, "obs_iou": obs}
    if folders:
        results["recordings"] = recordings_fidelity(classes, args.udacity, folders)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1, allow_nan=True) + "\n")
        log.info("wrote %s", args.out)


def timing(args: argparse.Namespace, classes: dict[str, type]) -> dict:
    """The timing part: set-up, render() and render_jpeg() (and the level path) per class;
    returns the figures (ms)."""
    log.info("import roversim.camera: %.0f ms; timing with the %s clock", IMPORT_MS, args.clock)
    if args.map:
        world = World.from_map_bw(args.map)
    else:
        world = World.default() if args.seed is None else World.generate(args.seed)
    renderers = {}
    figures: dict = {"world": world.name, "import_ms": IMPORT_MS}
    poses = drive_path(world, args.poses)
    for name, cls in classes.items():
        r, ms = set_up(cls, world)
        t0 = time.perf_counter()
        r.render(*poses[0])  # warm up (with a compiled kernel: its first call)
        first = 1e3 * (time.perf_counter() - t0)
        log.info("[%s] Renderer(%s) set up in %.0f ms, first render() %.1f ms", name, world.name, ms, first)
        renderers[name] = r
        figures[name] = {"set_up_ms": ms, "first_render_ms": first}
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
            figures[name][label] = {"median_ms": float(np.median(every)), "p95_ms": float(np.percentile(every, 95)),
                                    "best_median_ms": float(np.median(best))}
    if "reference" in renderers:
        new, ref = renderers["new"], renderers["reference"]
        diff = np.stack([np.abs(new.render(*p).astype(np.int16) - ref.render(*p).astype(np.int16))
                         for p in poses])
        log.info("render() new vs reference over %d poses: mean |diff| %.3f, p99 %.0f, max %d (0..255); "
                 "%.3f %% of values differ by more than 8", len(poses), diff.mean(), np.percentile(diff, 99),
                 diff.max(), 100 * (diff > 8).mean())
    return figures


if __name__ == "__main__":
    main()
