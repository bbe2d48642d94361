"""Side-by-side picture of real test_dataset frames and frames rendered at the same logged poses.

Reads the real Udacity data from ``../shared/udacity`` (beside the repository) at run time and
renders the real ground truth (``World.from_map_bw`` on the real ``map_bw.png``) with the
default ``Renderer`` (UNITY camera, test_dataset style, JPEG q75 4:2:0) at the logged poses, with
the simulator's sign conventions (``roversim.realdata.render_logged``). Each row shows: real
frame | rendered frame | the autopilot's segmentation of both (navigable RGB > 160 in blue,
obstacle RGB < 135 in red, gold rock HSV [0,100,110]..[70,255,255] in yellow).

Run from the repository root: ``python tools/make_sim_vs_real.py`` (writes docs/sim_vs_real.png).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from roversim.camera import Renderer  # noqa: E402
from roversim.realdata import load_real_frame, read_robot_log, render_logged  # noqa: E402
from roversim.world import World  # noqa: E402

log = logging.getLogger("make_sim_vs_real")

DEFAULT_FRAMES = (0, 60, 127, 132, 160, 200, 240, 270)
# a sample is visible at the left wall foot in frames 127-133 (camera-model.md section 3);
# its spawn point is the nearest one to those poses, so it is rendered there too
SAMPLE_FRAMES = range(120, 140)


def segment(rgb: np.ndarray) -> np.ndarray:
    """The autopilot's colour thresholds as a false-colour RGB image."""
    out = np.zeros_like(rgb)
    out[(rgb > 160).all(axis=2)] = (40, 90, 255)
    out[(rgb < 135).all(axis=2)] = (200, 40, 40)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    out[cv2.inRange(hsv, (0, 100, 110), (70, 255, 255)) > 0] = (255, 230, 0)
    return out


def _label(img: np.ndarray, text: str) -> np.ndarray:
    img = img.copy()
    cv2.putText(img, text, (4, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Render real test_dataset poses and compare with the real frames.")
    parser.add_argument("--udacity", type=Path, default=ROOT.parent / "shared" / "udacity",
                        help="directory with the real Udacity data (default: ../shared/udacity)")
    parser.add_argument("--frames", type=int, nargs="+", default=list(DEFAULT_FRAMES),
                        help="test_dataset frame indices (rows of robot_log.csv) to show")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "sim_vs_real.png", help="output PNG")
    parser.add_argument("--no-segmentation", action="store_true", help="omit the threshold columns")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    if not (args.udacity / "test_dataset" / "robot_log.csv").exists():
        parser.error(f"real data not found in {args.udacity}")
    world = World.from_map_bw(args.udacity / "calibration_images" / "map_bw.png",
                              args.udacity / "spawn_points.json")
    renderer = Renderer(world)
    frames = read_robot_log(args.udacity / "test_dataset" / "robot_log.csv")
    # the sample seen in frames 127-133: nearest spawn point to those camera positions
    cam = np.array([[frames[i].x, frames[i].y] for i in (127, 133)]).mean(axis=0)
    spawn = world.spawn_points[np.argmin(np.hypot(*(world.spawn_points - cam).T))]
    lines = []
    for i in args.frames:
        samples = [(spawn[0], spawn[1], 0.15)] if i in SAMPLE_FRAMES else []
        real = load_real_frame(frames[i])
        sim = render_logged(renderer, frames[i], samples)
        tiles = [_label(real, f"real #{i}"), _label(sim, "roversim")]
        if not args.no_segmentation:
            tiles += [_label(segment(real), "real thresholds"), _label(segment(sim), "sim thresholds")]
        lines.append(np.hstack([np.pad(t, ((2, 2), (2, 2), (0, 0))) for t in tiles]))
    picture = np.vstack(lines)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    log.info("wrote %s (%dx%d), sample at spawn point (%.2f, %.2f)", args.out, picture.shape[1],
             picture.shape[0], *spawn)


if __name__ == "__main__":
    main()
