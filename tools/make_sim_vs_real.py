"""Side-by-side picture of real test_dataset frames and frames rendered at the same logged poses.

Reads the real Udacity data from ``../shared/udacity`` (beside the repository) at run time and
renders the real ground truth (``World.from_map_bw`` on the real ``map_bw.png``) with the
default ``Renderer`` (UNITY camera, test_dataset style, JPEG q75 4:2:0) at the logged poses, with
the simulator's sign conventions (``roversim.realdata.render_logged``). Each row shows: real
frame | rendered frame | the autopilot's segmentation of both (navigable RGB > 160 in blue,
obstacle RGB < 135 in red, gold rock HSV [0,100,110]..[70,255,255] in yellow).

Run from the repository root: ``python tools/make_sim_vs_real.py`` (writes docs/sim_vs_real.png).

Any other real recording (a folder with ``robot_log.csv`` + ``IMG/``, read by
``formats.recording.read_recording``) with ``--recording DIR``; ``--worst N`` shows its N
frames of lowest navigable IoU (at least 10 frames apart) instead of ``--frames``, each row
labelled with its frame index, pose and IoUs:
``python tools/make_sim_vs_real.py --recording DIR --worst 6 --out /tmp/worst.png``.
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
from roversim.realdata import LoggedFrame, load_real_frame, mask_iou, read_robot_log, render_logged  # noqa: E402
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


def recording_frames(folder: Path) -> list[LoggedFrame]:
    """Every frame of a recording in any log variant (``formats.recording.read_recording``)."""
    from formats.recording import read_recording

    return [LoggedFrame.from_log(i, f.image_path, f.x, f.y, f.pitch, f.yaw, f.roll)
            for i, f in enumerate(read_recording(folder))]


def frame_ious(renderer: Renderer, frame: LoggedFrame) -> tuple[float, float]:
    """The autopilot's navigable and obstacle mask IoU of the real and the rendered frame."""
    import perception

    _, nav_r, obs_r, _ = perception.segment(load_real_frame(frame))
    _, nav_s, obs_s, _ = perception.segment(render_logged(renderer, frame))
    return (mask_iou(nav_r, nav_s, perception.FOV_MASK), mask_iou(obs_r, obs_s, perception.FOV_MASK))


def worst_frames(renderer: Renderer, frames: list[LoggedFrame], n: int, gap: int = 10) -> list[int]:
    """The ``n`` frames of lowest navigable IoU, at least ``gap`` frames apart."""
    nav = np.array([frame_ious(renderer, f)[0] for f in frames])
    chosen: list[int] = []
    for i in np.argsort(np.nan_to_num(nav, nan=2.0)):
        if len(chosen) == n:
            break
        if all(abs(int(i) - j) >= gap for j in chosen):
            chosen.append(int(i))
    return sorted(chosen)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Render real test_dataset poses and compare with the real frames.")
    parser.add_argument("--udacity", type=Path, default=ROOT.parent / "shared" / "udacity",
                        help="directory with the real Udacity data (default: ../shared/udacity)")
    parser.add_argument("--recording", type=Path, default=None,
                        help="another real recording folder (robot_log.csv + IMG/) instead of test_dataset")
    parser.add_argument("--frames", type=int, nargs="+", default=None,
                        help="frame indices (rows of robot_log.csv) to show (default: test_dataset's "
                             "%s)" % " ".join(map(str, DEFAULT_FRAMES)))
    parser.add_argument("--worst", type=int, default=None, metavar="N",
                        help="show the N frames of lowest navigable IoU instead")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "sim_vs_real.png", help="output PNG")
    parser.add_argument("--no-segmentation", action="store_true", help="omit the threshold columns")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    if not (args.udacity / "calibration_images" / "map_bw.png").exists():
        parser.error(f"real data not found in {args.udacity}")
    world = World.from_map_bw(args.udacity / "calibration_images" / "map_bw.png",
                              args.udacity / "spawn_points.json")
    renderer = Renderer(world)
    if args.recording is None:
        frames = read_robot_log(args.udacity / "test_dataset" / "robot_log.csv")
        # the sample seen in frames 127-133: nearest spawn point to those camera positions
        cam = np.array([[frames[i].x, frames[i].y] for i in (127, 133)]).mean(axis=0)
        spawn = world.spawn_points[np.argmin(np.hypot(*(world.spawn_points - cam).T))]
        sample_frames = SAMPLE_FRAMES
    else:
        frames = recording_frames(args.recording)
        spawn, sample_frames = None, range(0)
    if args.worst:
        indices = worst_frames(renderer, frames, args.worst)
    else:
        indices = args.frames or (list(DEFAULT_FRAMES) if args.recording is None else
                                  list(np.linspace(0, len(frames) - 1, 8).astype(int)))
    lines = []
    for i in indices:
        samples = [(spawn[0], spawn[1], 0.15)] if i in sample_frames else []
        f = frames[i]
        real = load_real_frame(f)
        sim = render_logged(renderer, f, samples)
        label = f"real #{i}"
        if args.recording is not None:
            nav, obs = frame_ious(renderer, f)
            label = f"#{i} ({f.x:.1f}, {f.y:.1f}) yaw {f.yaw_deg:.0f} IoU {nav:.2f}/{obs:.2f}"
        tiles = [_label(real, label), _label(sim, "roversim")]
        if not args.no_segmentation:
            tiles += [_label(segment(real), "real thresholds"), _label(segment(sim), "sim thresholds")]
        lines.append(np.hstack([np.pad(t, ((2, 2), (2, 2), (0, 0))) for t in tiles]))
    picture = np.vstack(lines)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    log.info("wrote %s (%dx%d), frames %s", args.out, picture.shape[1], picture.shape[0],
             " ".join(map(str, indices)))


if __name__ == "__main__":
    main()
