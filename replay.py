"""Replay a recording through the perception pipeline and score the world map.

A recording is the simulator's training-mode format: ``robot_log.csv``
(``Path;SteerAngle;Throttle;Brake;Speed;X_Position;Y_Position;Pitch;Yaw;Roll``,
';' or ',' separated) and the camera frames in ``IMG/``. Every frame is run
through ``perception_step`` at its logged pose, exactly as the live autopilot
does, and the resulting world map is scored against the ground truth like
the Udacity starter scores it.

Usage::

    python replay.py ../shared/udacity/test_dataset \\
        --ground-truth ../shared/udacity/calibration_images/map_bw.png \\
        --video out/test_mapping.mp4 --snapshot out/map.png

Prints one JSON object: frames, mapped_percent, fidelity_percent,
rocks_located (against the recording's ``samples.json`` or ``--samples``, when
known) and rock_detections (rock blobs on the map).
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import cv2
import numpy as np

from perception import perception_step, perspect_transform, segment
from safeguards.ground_truth_check import check_recording, default_ground_truth_path, misfit_message
from formats.recording import (VideoWriter, compose_video_frame, iter_recording_images,
                                read_recording)
from server.startup import tune_malloc
from supporting_functions import (DEFAULT_GROUND_TRUTH, RoverState, load_ground_truth,
                                  map_statistics, map_view)

log = logging.getLogger("replay")


def load_samples(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read sample positions: a JSON list of [x, y] in metres (ValueError otherwise)."""
    data = json.loads(Path(path).read_text())
    if not isinstance(data, list) or not all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(v, (int, float)) for v in p)
            for p in data):
        raise ValueError(f"{path}: expected a JSON list of [x, y] pairs")
    points = np.asarray(data, dtype=float).reshape(-1, 2)
    return points[:, 0], points[:, 1]


def recorded_telemetry(frame, samples: tuple | None) -> dict[str, str]:
    """The telemetry Unity would have sent for a recorded frame: its pose, speed, commands and
    JPEG, the samples still to find (``samples``: x and y arrays, m), in Unity's format."""
    from roversim.wire import telemetry_dict

    points = [] if samples is None else [(float(x), float(y)) for x, y in zip(*samples)]
    return telemetry_dict(steering_angle=frame.steer, throttle=frame.throttle, brake=frame.brake,
                          speed=frame.speed, x=frame.x, y=frame.y, pitch=frame.pitch,
                          yaw=frame.yaw, roll=frame.roll, near_sample=False, picking_up=False,
                          samples=points, image_jpeg=frame.image_path.read_bytes())


def count_rock_blobs(worldmap: np.ndarray) -> int:
    """Connected groups (8-neighbour) of rock cells on the world map."""
    rock = (worldmap[:, :, 1] > 0).astype(np.uint8)
    return cv2.connectedComponents(rock, connectivity=8)[0] - 1


def replay(dataset: Path, ground_truth: np.ndarray, samples: tuple | None = None,
           video: Path | None = None, video_fps: float = 25.0, snapshot: Path | None = None,
           progress: bool = True, autopilot: str = "report",
           fps: float = 25.0) -> tuple[dict, RoverState]:
    """Run perception over every frame of ``dataset``; return (report, final state).

    ``autopilot`` picks the mapping: ``"report"`` is the report's ``perception_step``
    (Listing 10's world map); ``"explorer"`` is the explorer autopilot's evidence grid
    (``explorer.mapping.EvidenceGrid``) fed with the same segmentation at the logged poses.
    Anything else is a plug-in autopilot (``module:Class`` or ``file.py:Class``, see
    ``autopilots.registry``): every recorded frame is handed to its ``step`` as the telemetry
    Unity would have sent at the logged pose (``now`` = frame / ``fps``), and its
    ``rover.worldmap`` is scored.
    """
    grid = pilot = None
    if autopilot == "explorer":
        from explorer.mapping import EvidenceGrid

        grid = EvidenceGrid()
    elif autopilot != "report":
        from autopilots.registry import create_autopilot

        pilot = create_autopilot(autopilot, ground_truth, name="replay", fps=fps)
        if not isinstance(getattr(pilot, "rover", None), RoverState):
            raise ValueError(f"autopilot {autopilot!r} keeps no RoverState (rover) whose map "
                             "could be scored; subclass autopilots.RoverAutopilot")
    frames = read_recording(dataset)
    if not frames:
        raise ValueError(f"{dataset}/robot_log.csv has no frames")
    rover = RoverState(ground_truth=ground_truth, samples_pos=samples) if pilot is None \
        else pilot.rover
    writer = VideoWriter(video, video_fps) if video else None
    iterator = iter_recording_images(frames)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, total=len(frames), unit="frame", desc="replay")
    try:
        for index, (frame, image) in enumerate(iterator):
            if pilot is not None:
                pilot.step(recorded_telemetry(frame, samples), now=index / fps)
            else:
                rover.img, rover.pos, rover.yaw = image, (frame.x, frame.y), frame.yaw
                rover.pitch, rover.roll, rover.vel = frame.pitch, frame.roll, frame.speed
            if pilot is not None:
                pass  # the autopilot mapped the frame in step()
            elif grid is None:
                perception_step(rover)
            else:
                _, nav, obstacles, rock = segment(image)
                rover.vision_image[:, :, 0] = obstacles * 255
                rover.vision_image[:, :, 1] = rock * 255
                rover.vision_image[:, :, 2] = nav * 255
                grid.update(rover.pos, rover.yaw, rover.pitch, rover.roll, nav, obstacles, rock,
                            tick=grid.frames_used + grid.frames_rejected)
                grid.write_worldmap(rover.worldmap)
            if writer is not None:
                writer.write(compose_video_frame(image, perspect_transform(image),
                                                 rover.vision_image, map_view(rover)))
    finally:
        if writer is not None:
            writer.close()
    stats = map_statistics(rover.worldmap, ground_truth, samples)
    rover.samples_located = stats.located
    report = {"frames": len(frames), **stats.as_dict(),
              "rocks_located": stats.located if samples is not None else None,
              "rock_detections": count_rock_blobs(rover.worldmap)}
    if snapshot:
        snapshot.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(snapshot), cv2.cvtColor(map_view(rover, stats), cv2.COLOR_RGB2BGR))
    return report, rover


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Replay a Udacity-format recording (robot_log.csv + IMG/) through the "
                    "perception pipeline, build the world map and score it.")
    parser.add_argument("dataset", type=Path, help="folder holding robot_log.csv and IMG/")
    parser.add_argument("--ground-truth", type=Path, default=None,
                        help="map_bw.png to score against (default: the recording's own "
                             "map_bw.png if it has one, else ../calibration_images/map_bw.png "
                             "beside it as in Udacity's layout, else $ROVER_GROUND_TRUTH if set, "
                             "else %s); a ground truth that does not fit the recorded poses is "
                             "reported" % DEFAULT_GROUND_TRUTH)
    parser.add_argument("--samples", type=Path, default=None,
                        help="JSON list of [x, y] sample positions for 'rocks located' "
                             "(default: the recording's samples.json, if any)")
    parser.add_argument("--video", type=Path, default=None,
                        help="write an MP4 of camera | warped | vision | map")
    parser.add_argument("--video-fps", type=float, default=25.0,
                        help="frame rate of the video (default: %(default)s, the "
                             "simulator's recording rate)")
    parser.add_argument("--snapshot", type=Path, default=None,
                        help="write the final map view (PNG) here")
    parser.add_argument("--autopilot", default="report", metavar="NAME|module:Class",
                        help="whose mapping: 'report' (Listing 10, default), 'explorer' (the "
                             "explorer autopilot's evidence grid over the logged poses), or a "
                             "plug-in autopilot (module:Class or file.py:Class) that gets every "
                             "frame as a telemetry at its logged pose and whose map is scored")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    tune_malloc()
    truth_path = args.ground_truth
    if truth_path is None:
        own = args.dataset / "map_bw.png"
        # Udacity's layout: test_dataset/ beside calibration_images/map_bw.png
        beside = args.dataset.parent / "calibration_images" / "map_bw.png"
        truth_path = own if own.is_file() else beside if beside.is_file() else \
            default_ground_truth_path(DEFAULT_GROUND_TRUTH)
    samples_path = args.samples or (args.dataset / "samples.json")
    try:
        ground_truth = load_ground_truth(truth_path)
        if (misfit := check_recording(args.dataset, ground_truth)) is not None:
            logging.getLogger("replay").warning("%s", misfit_message(truth_path, misfit))
        samples = load_samples(samples_path) if samples_path.is_file() else None
        report, _ = replay(args.dataset, ground_truth, samples, video=args.video,
                           video_fps=args.video_fps, snapshot=args.snapshot,
                           progress=not args.no_progress and sys.stderr.isatty(),
                           autopilot=args.autopilot, fps=args.video_fps)
    except (OSError, ValueError) as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2
    report["ground_truth"] = str(truth_path)
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
