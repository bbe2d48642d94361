"""``formats.recording.read_recording`` on the log variants found in public RoboND recordings.

Every log here is synthetic, written by the test: both list separators, absolute Windows and
Unix paths of the recording machine, header variants (byte-order mark, case and spacing,
reordered and extra columns, an empty trailing column, the header repeated where a second
session was appended, no header at all), and rows whose image is missing (skipped and
counted, not a crash).
"""
from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest

from formats.recording import LOG_HEADER, read_recording

NUMS = ["-3.5", "0.2", "0", "1.25", "101.5", "86.25", "0.75", "57.5", "359.5"]


def jpeg(seed: int) -> bytes:
    img = np.full((160, 320, 3), seed % 256, np.uint8)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return buf.tobytes()


def make_images(folder: Path, *names: str, subdir: str = "IMG") -> None:
    d = folder / subdir if subdir else folder
    d.mkdir(parents=True, exist_ok=True)
    for i, name in enumerate(names):
        (d / name).write_bytes(jpeg(i))


def write(folder: Path, text: str, encoding: str = "utf-8") -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "robot_log.csv").write_text(text, encoding=encoding, newline="")


def values(frame) -> tuple:
    return (frame.steer, frame.throttle, frame.brake, frame.speed, frame.x, frame.y,
            frame.pitch, frame.yaw, frame.roll)


@pytest.mark.parametrize("sep", [";", ","])
def test_both_separators_and_windows_paths(tmp_path: Path, sep: str) -> None:
    make_images(tmp_path, "robocam_2017_05_20_10_00_00_001.jpg", "robocam_2017_05_20_10_00_00_034.jpg")
    rows = [r"C:\Users\someone\Desktop\RoboND-Rover-Project\IMG\robocam_2017_05_20_10_00_00_001.jpg",
            "/home/someone/RoboND/my_dataset/IMG/robocam_2017_05_20_10_00_00_034.jpg"]
    write(tmp_path, sep.join(LOG_HEADER) + "\r\n" + "".join(sep.join([r] + NUMS) + "\r\n" for r in rows))
    frames = read_recording(tmp_path)
    assert [f.image_path for f in frames] == [
        (tmp_path / "IMG" / "robocam_2017_05_20_10_00_00_001.jpg").resolve(),
        (tmp_path / "IMG" / "robocam_2017_05_20_10_00_00_034.jpg").resolve()]
    assert values(frames[0]) == pytest.approx([float(v) for v in NUMS])
    assert frames.separator == sep and frames.rows == 2 and frames.missing_images == 0


def test_comma_decimals_with_semicolons(tmp_path: Path) -> None:
    make_images(tmp_path, "a.jpg")
    write(tmp_path, ";".join(LOG_HEADER) + "\n"
          + "IMG\\a.jpg;-3,5;0,2;0;1,25;101,5;86,25;0,75;57,5;359,5\n")
    (frame,) = read_recording(tmp_path)
    assert values(frame) == pytest.approx([float(v) for v in NUMS])


def test_header_variants(tmp_path: Path) -> None:
    """A byte-order mark, other case and spacing, reordered and extra columns and an empty
    trailing column all read by name."""
    make_images(tmp_path, "a.jpg", "b.jpg")
    header = ["steer angle", "PATH", "Throttle ", "brake", "SPEED", "x position", "Y_POSITION",
              "pitch", "yaw", "roll", "Note", ""]
    row = lambda name: [NUMS[0], name] + NUMS[1:] + ["hello", ""]  # noqa: E731
    write(tmp_path, ";".join(header) + "\n" + "\n".join(";".join(row(n)) for n in ("a.jpg", "b.jpg"))
          + "\n\n", encoding="utf-8-sig")
    frames = read_recording(tmp_path)
    assert [f.image_path.name for f in frames] == ["a.jpg", "b.jpg"]
    assert values(frames[1]) == pytest.approx([float(v) for v in NUMS])


def test_trailing_separators_and_repeated_header(tmp_path: Path) -> None:
    """Rows ending in the separator, and a second session appended with its own header."""
    make_images(tmp_path, "a.jpg", "b.jpg", "c.jpg")
    head = ",".join(LOG_HEADER) + "\n"
    write(tmp_path, head + ",".join(["IMG/a.jpg"] + NUMS) + ",\n"
          + head + ",".join(["IMG/b.jpg"] + NUMS) + "\n"
          + "   \n" + ",".join(["IMG/c.jpg"] + NUMS) + ",,\n")
    frames = read_recording(tmp_path)
    assert [f.image_path.name for f in frames] == ["a.jpg", "b.jpg", "c.jpg"]
    assert frames.rows == 3


def test_no_header_line(tmp_path: Path) -> None:
    make_images(tmp_path, "a.jpg", "b.jpg")
    write(tmp_path, "".join(";".join([f"D:\\run\\IMG\\{n}"] + NUMS) + "\n" for n in ("a.jpg", "b.jpg")))
    frames = read_recording(tmp_path)
    assert [f.image_path.name for f in frames] == ["a.jpg", "b.jpg"]
    assert values(frames[0]) == pytest.approx([float(v) for v in NUMS])


def test_images_beside_the_log_in_other_case_and_the_log_path_itself(tmp_path: Path) -> None:
    make_images(tmp_path, "robocam_A.JPG", subdir="img")
    make_images(tmp_path, "flat.jpg", subdir="")
    write(tmp_path, ";".join(LOG_HEADER) + "\n"
          + ";".join([r"C:\rec\IMG\robocam_a.jpg"] + NUMS) + "\n"
          + ";".join(["/elsewhere/flat.jpg"] + NUMS) + "\n")
    frames = read_recording(tmp_path / "robot_log.csv")  # the log itself, not its folder
    assert [f.image_path for f in frames] == [(tmp_path / "img" / "robocam_A.JPG").resolve(),
                                              (tmp_path / "flat.jpg").resolve()]


def test_rows_with_missing_images_are_skipped_and_counted(tmp_path: Path, caplog) -> None:
    make_images(tmp_path, "a.jpg", "c.jpg")
    names = ["a.jpg", "gone_1.jpg", "c.jpg", "gone_2.jpg", "gone_3.jpg"]
    write(tmp_path, ";".join(LOG_HEADER) + "\n"
          + "".join(";".join([f"C:\\rec\\IMG\\{n}"] + NUMS) + "\n" for n in names))
    with caplog.at_level(logging.WARNING, logger="formats.recording"):
        frames = read_recording(tmp_path)
    assert [f.image_path.name for f in frames] == ["a.jpg", "c.jpg"]
    assert (frames.rows, frames.missing_images) == (5, 3)
    assert frames.missing_examples[0] == (3, "C:\\rec\\IMG\\gone_1.jpg")
    assert [line for line, _ in frames.missing_examples] == [3, 5, 6]
    (record,) = [r for r in caplog.records if r.name == "formats.recording"]
    assert "3 of 5 rows skipped" in record.getMessage() and "gone_1.jpg" in record.getMessage()


def test_no_image_found_at_all_is_an_error(tmp_path: Path) -> None:
    write(tmp_path, ";".join(LOG_HEADER) + "\n"
          + "".join(";".join([f"IMG/{n}.jpg"] + NUMS) + "\n" for n in ("x", "y")))
    with pytest.raises(FileNotFoundError, match=r"robot_log\.csv:2: image IMG/x\.jpg not found"):
        read_recording(tmp_path)


def test_empty_log_and_malformed_rows(tmp_path: Path) -> None:
    write(tmp_path, "")
    assert read_recording(tmp_path) == []
    make_images(tmp_path, "a.jpg")
    write(tmp_path, ";".join(LOG_HEADER) + "\n" + ";".join(["a.jpg"] + NUMS[:5]) + "\n")
    with pytest.raises(ValueError, match=r"robot_log\.csv:2: 6 fields, expected 10"):
        read_recording(tmp_path)
    write(tmp_path, "Path;SteerAngle;Throttle\na.jpg;0;0\n")
    with pytest.raises(ValueError, match="header lacks Brake"):
        read_recording(tmp_path)
