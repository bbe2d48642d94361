"""Unit tests for supporting_functions.py: telemetry parsing, scoring, recordings."""
from __future__ import annotations

import base64
import datetime as dt
import math

import cv2
import numpy as np
import pytest

from conftest import requires_udacity, udacity_dir
from formats.recording import LOG_HEADER, RecordingWriter, dotnet_float, read_recording
from supporting_functions import (
    TELEMETRY_KEYS, RoverState, TelemetryError, create_output_images, load_ground_truth,
    map_statistics, map_view, parse_float, parse_number_list, parse_telemetry, update_rover,
)

NBSP, NNBSP = "\u00a0", "\u202f"


# --------------------------------------------------------------------------- #
# parse_float
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("text, decimals, expected", [
    ("1,234.5000", None, 1234.5),  # en-US
    ("1,234.5000", 4, 1234.5),
    ("1.234,5000", None, 1234.5),  # de-DE
    ("1.234,5000", 4, 1234.5),
    (f"1{NNBSP}234,5000", None, 1234.5),  # fr-FR (.NET 5+)
    (f"1{NNBSP}234,5000", 4, 1234.5),
    (f"1{NBSP}234,5000", 4, 1234.5),  # fr-FR (older)
    ("1,234,567.0000", 4, 1234567.0),
    ("1.234.567,0000", 4, 1234567.0),
    ("-1.234,5000", 4, -1234.5),
    ("0,2000", None, 0.2),
    ("0,2000", 4, 0.2),
    ("-3,2500", 4, -3.25),
    ("0.2", None, 0.2),
    ("0.2", 4, 0.2),
    ("99.6700", 4, 99.67),
    ("360.0000", 4, 360.0),
    ("2.093137E-07", None, 2.093137e-07),
    ("2.093137E-07", 4, 2.093137e-07),
    ("56.82555", None, 56.82555),
    ("  5.0000 ", 4, 5.0),
    ("6", None, 6.0),
    ("97,44", 2, 97.44),
    ("104.56", 2, 104.56),
    ("1.234,56", 2, 1234.56),
    ("-0,50", 2, -0.5),
])
def test_parse_float(text, decimals, expected):
    assert parse_float(text, decimals) == pytest.approx(expected, rel=1e-12, abs=0)


def test_parse_float_group_separator_without_decimals():
    # With a known number of decimals, a lone separator followed by three
    # digits groups thousands; without, the last separator is the decimal point.
    assert parse_float("1,234", 4) == 1234.0
    assert parse_float("1,234") == 1.234


def test_parse_float_negative_zero():
    for text in ("-0,0000", "-0.0000", "0,0000"):
        value = parse_float(text, 4)
        assert value == 0.0
    assert parse_float("-0,0000") == 0.0


def test_parse_float_non_finite():
    assert math.isnan(parse_float("NaN"))
    assert math.isnan(parse_float("NaN", 4))
    assert parse_float("Infinity") == math.inf
    assert parse_float("-Infinity") == -math.inf
    assert parse_float("\u221e") == math.inf
    assert parse_float("-\u221e") == -math.inf


@pytest.mark.parametrize("text", ["", "   ", "abc", "1.2.3x", "--1", "0,2000m", "1 2 a", "E5"])
def test_parse_float_rejects_garbage(text):
    with pytest.raises(ValueError):
        parse_float(text)
    with pytest.raises(ValueError):
        parse_float(text, 4)


def test_parse_float_rejects_non_strings():
    with pytest.raises(ValueError):
        parse_float(1.5)
    with pytest.raises(ValueError):
        parse_float(None)


def test_parse_float_comma_culture_scientific():
    assert parse_float("2,093137E-07") == pytest.approx(2.093137e-07)


# --------------------------------------------------------------------------- #
# parse_number_list
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("text, decimals, expected", [
    ("99.6700;85.5890", 4, [99.67, 85.589]),
    ("99,6700;85,5890", 4, [99.67, 85.589]),  # ';' separator, comma culture
    ("99.6700,85.5890", 4, [99.67, 85.589]),  # old ',' separator
    ("99,6700,85,5890", 4, [99.67, 85.589]),  # ',' separator AND comma culture
    ("-1,5000,85,5890", 4, [-1.5, 85.589]),
    ("97,44,104,56", 2, [97.44, 104.56]),
    ("97,44,104,56,3,00", 2, [97.44, 104.56, 3.0]),
    ("97.44;104.56;1.50", 2, [97.44, 104.56, 1.5]),
    ("97.44,104.56", 2, [97.44, 104.56]),
    ("97.44", 2, [97.44]),
    ("1.234,5000;2,0000", 4, [1234.5, 2.0]),
    ("", 2, []),
    ("  ", 4, []),
])
def test_parse_number_list(text, decimals, expected):
    assert parse_number_list(text, decimals) == pytest.approx(expected, rel=1e-12)


def test_parse_number_list_rejects_garbage():
    with pytest.raises(ValueError):
        parse_number_list("1.0;x", 2)
    with pytest.raises(ValueError):
        parse_number_list("1.0;", 2)


def test_parse_number_list_single_comma_decimal_value():
    assert parse_number_list("97,44", 2) == pytest.approx([97.44])


# --------------------------------------------------------------------------- #
# parse_telemetry
# --------------------------------------------------------------------------- #
def camera_rgb() -> np.ndarray:
    rgb = np.zeros((160, 320, 3), np.uint8)
    rgb[:, :160] = (255, 0, 0)  # left half red (RGB)
    rgb[:, 160:] = (0, 0, 255)  # right half blue
    return rgb


def jpeg_b64(rgb: np.ndarray) -> str:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    return base64.b64encode(buf.tobytes()).decode("ascii")


def frame(**overrides) -> dict:
    data = {
        "steering_angle": "-3.2500", "throttle": "0.2000", "brake": "0.0000",
        "speed": "1.2340", "position": "99.6700;85.5890", "pitch": "0.0002",
        "yaw": "56.8256", "roll": "359.9515", "near_sample": "0", "picking_up": "0",
        "sample_count": "6", "samples_x": "97.44;104.56;1.00;2.00;3.00;4.00",
        "samples_y": "10.00;20.00;30.00;40.00;50.00;60.00", "image": jpeg_b64(camera_rgb()),
    }
    data.update(overrides)
    return data


def test_parse_telemetry_valid_frame():
    data = frame()
    assert list(data) == list(TELEMETRY_KEYS)
    t = parse_telemetry(data)
    assert (t.steer, t.throttle, t.brake, t.vel) == (-3.25, 0.2, 0.0, 1.234)
    assert t.pos == pytest.approx((99.67, 85.589))
    assert (t.pitch, t.yaw, t.roll) == pytest.approx((0.0002, 56.8256, 359.9515))
    assert t.near_sample is False and t.picking_up is False
    assert t.sample_count == 6 and isinstance(t.sample_count, int)
    assert t.samples_x == pytest.approx((97.44, 104.56, 1.0, 2.0, 3.0, 4.0))
    assert t.samples_y == pytest.approx((10.0, 20.0, 30.0, 40.0, 50.0, 60.0))
    assert t.img.shape == (160, 320, 3) and t.img.dtype == np.uint8
    # RGB order: the left half is red, the right half blue.
    assert t.img[80, 40, 0] > 200 and t.img[80, 40, 2] < 50
    assert t.img[80, 280, 2] > 200 and t.img[80, 280, 0] < 50
    assert t.jpeg == base64.b64decode(data["image"])


def test_parse_telemetry_comma_culture_and_flags():
    t = parse_telemetry(frame(
        steering_angle="15,0000", throttle="1.234,5000", speed="-0,0000",
        position="99,6700;85,5890", near_sample="1", picking_up="1", sample_count="2",
        samples_x="97,44;104,56", samples_y="1,00;2,50"))
    assert (t.steer, t.throttle, t.vel) == (15.0, 1234.5, 0.0)
    assert t.pos == pytest.approx((99.67, 85.589))
    assert t.near_sample is True and t.picking_up is True
    assert t.samples_x == pytest.approx((97.44, 104.56))
    assert t.samples_y == pytest.approx((1.0, 2.5))


def test_parse_telemetry_old_comma_separator_and_no_samples_left():
    t = parse_telemetry(frame(position="99.6700,85.5890", sample_count="0",
                              samples_x="", samples_y=""))
    assert t.pos == pytest.approx((99.67, 85.589))
    assert t.samples_x == () and t.samples_y == () and t.sample_count == 0


def test_parse_telemetry_one_sample_left_comma_culture():
    t = parse_telemetry(frame(sample_count="1", samples_x="97,44", samples_y="104,56"))
    assert t.samples_x == pytest.approx((97.44,))
    assert t.samples_y == pytest.approx((104.56,))


def problems_of(data) -> list[str]:
    with pytest.raises(TelemetryError) as info:
        parse_telemetry(data)
    assert isinstance(info.value, ValueError)
    assert info.value.problems and str(info.value) == "; ".join(info.value.problems)
    return info.value.problems


def wrong_size_jpeg() -> str:
    return jpeg_b64(np.full((50, 100, 3), 128, np.uint8))


@pytest.mark.parametrize("key, value", [
    ("speed", "fast"), ("speed", "nan"), ("speed", "NaN"), ("speed", "Infinity"),
    ("yaw", ""), ("position", "99.6700"), ("position", "1.0;nan"),
    ("near_sample", "2"), ("picking_up", "yes"), ("sample_count", "1.5"),
    ("sample_count", "-1"), ("samples_x", "1.00;x"),
    ("image", base64.b64encode(b"not a jpeg at all").decode()), ("image", ""),
])
def test_parse_telemetry_bad_field_is_named(key, value):
    problems = problems_of(frame(**{key: value}))
    assert len(problems) == 1
    assert problems[0].startswith(f"{key}:"), problems


def test_parse_telemetry_wrong_image_size():
    problems = problems_of(frame(image=wrong_size_jpeg()))
    assert len(problems) == 1 and problems[0].startswith("image:")
    assert "100x50" in problems[0]


@pytest.mark.parametrize("key", TELEMETRY_KEYS)
def test_parse_telemetry_missing_key_is_named(key):
    data = frame()
    del data[key]
    problems = problems_of(data)
    assert problems == [f"{key}: missing"]


def test_parse_telemetry_lists_every_problem():
    data = frame(speed="fast", yaw="x")
    del data["roll"]
    problems = problems_of(data)
    assert [p.split(":")[0] for p in problems] == ["speed", "yaw", "roll"]


@pytest.mark.parametrize("data", [None, [], "telemetry", 42, ["speed", "1.0"]])
def test_parse_telemetry_non_dict(data):
    problems = problems_of(data)
    assert len(problems) == 1 and "expected an object" in problems[0]


def test_parse_telemetry_mismatched_sample_lists():
    problems = problems_of(frame(samples_x="1.00;2.00", samples_y="3.00"))
    assert len(problems) == 1
    assert problems[0].startswith("samples_x/samples_y")
    assert "2 x values" in problems[0] and "1 y values" in problems[0]


# --------------------------------------------------------------------------- #
# update_rover
# --------------------------------------------------------------------------- #
def test_update_rover_first_and_later_frames():
    rover = RoverState()
    # First frame (e.g. after a reconnect): 5 samples left, all count as "to find".
    first = frame(sample_count="5", samples_x="97.44;104.56;1.00;2.00;3.00",
                  samples_y="10.00;20.00;30.00;40.00;50.00")
    update_rover(rover, parse_telemetry(first), now=1000.0)
    assert rover.start_time == 1000.0 and rover.total_time == 0.0
    assert rover.samples_to_find == 5 and rover.samples_collected == 0
    np.testing.assert_allclose(rover.samples_pos[0], [97.44, 104.56, 1, 2, 3])
    np.testing.assert_allclose(rover.samples_pos[1], [10, 20, 30, 40, 50])
    assert rover.vel == 1.234 and rover.pos == pytest.approx((99.67, 85.589))
    assert rover.yaw == pytest.approx(56.8256) and rover.steer == -3.25
    assert rover.img.shape == (160, 320, 3)

    later = parse_telemetry(frame(sample_count="3", samples_x="1.00;2.00;3.00",
                                  samples_y="30.00;40.00;50.00", speed="0.0000",
                                  near_sample="1", yaw="90.0000"))
    update_rover(rover, later, now=1012.5)
    assert rover.start_time == 1000.0 and rover.total_time == 12.5
    assert rover.samples_to_find == 5
    assert rover.samples_collected == 2  # 5 initial - 3 remaining
    assert rover.sample_count == 3
    assert len(rover.samples_pos[0]) == 5  # the initial positions are kept
    assert rover.vel == 0.0 and rover.near_sample is True and rover.yaw == 90.0


# --------------------------------------------------------------------------- #
# Ground truth and scoring
# --------------------------------------------------------------------------- #
def test_load_ground_truth(tmp_path):
    grey = np.zeros((200, 200), np.uint8)
    grey[10:20, 30:40] = 255
    grey[50, 60] = 200  # > 127: navigable
    grey[70, 80] = 127  # not > 127
    path = tmp_path / "map_bw.png"
    assert cv2.imwrite(str(path), grey)
    truth = load_ground_truth(path)
    assert truth.shape == (200, 200, 3) and truth.dtype == np.uint8
    assert not truth[:, :, 0].any() and not truth[:, :, 2].any()
    assert np.count_nonzero(truth[:, :, 1]) == 101
    assert truth[15, 35, 1] == 255 and truth[50, 60, 1] == 255
    assert truth[70, 80, 1] == 0 and truth[35, 15, 1] == 0  # indexed [y, x]


def test_load_ground_truth_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_ground_truth(tmp_path / "nope.png")
    path = tmp_path / "small.png"
    cv2.imwrite(str(path), np.zeros((100, 200), np.uint8))
    with pytest.raises(ValueError):
        load_ground_truth(path)


@requires_udacity
def test_load_real_ground_truth():
    path = udacity_dir() / "calibration_images" / "map_bw.png"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    truth = load_ground_truth(path)
    assert truth.shape == (200, 200, 3)
    assert 1000 < np.count_nonzero(truth[:, :, 1]) < 40000


def truth_100() -> np.ndarray:
    truth = np.zeros((200, 200, 3), np.uint8)
    truth[0:10, 0:10, 1] = 255  # 100 navigable cells
    return truth


def test_map_statistics_mapped_and_fidelity():
    wm = np.zeros((200, 200, 3), np.float32)
    wm[0:5, 0:10, 2] = 255  # 50 good cells
    wm[100:105, 100:110, 2] = 255  # 50 cells outside
    stats = map_statistics(wm, truth_100(), None)
    assert (stats.mapped, stats.fidelity) == (50.0, 50.0)
    assert stats.located == 0 and stats.located_mask == ()

    wm = np.zeros((200, 200, 3), np.float32)
    wm[0:3, 0:10, 2] = 1  # 30 good
    wm[50:51, 0:10, 2] = 1  # 10 bad
    wm[150, 150, 0] = 99  # obstacles do not count
    stats = map_statistics(wm, truth_100(), None)
    assert (stats.mapped, stats.fidelity) == (30.0, 75.0)

    wm = np.zeros((200, 200, 3), np.float32)
    wm[0, 0:1, 2] = 1
    wm[1, 0, 2] = 1
    wm[100, 100, 2] = 1  # 2 good of 3 mapped: 66.666 -> 66.7
    stats = map_statistics(wm, truth_100(), None)
    assert (stats.mapped, stats.fidelity) == (2.0, 66.7)
    assert stats.as_dict() == {"mapped_percent": 2.0, "fidelity_percent": 66.7,
                               "rocks_located": 0}


def test_map_statistics_empty_map():
    stats = map_statistics(np.zeros((200, 200, 3), np.float32), truth_100(), ([10.0], [10.0]))
    assert (stats.mapped, stats.fidelity, stats.located) == (0.0, 0.0, 0)
    assert stats.located_mask == (False,)


def test_map_statistics_located_within_3_m():
    wm = np.zeros((200, 200, 3), np.float32)
    wm[30, 20, 1] = 255  # rock cell at x 20, y 30
    samples = ([22.9, 23.1, 20.0, 100.0], [30.0, 30.0, 27.05, 100.0])
    stats = map_statistics(wm, truth_100(), samples)
    assert stats.located_mask == (True, False, True, False)
    assert stats.located == 2


# --------------------------------------------------------------------------- #
# Map view and output images
# --------------------------------------------------------------------------- #
def view_rover() -> RoverState:
    rover = RoverState()
    rover.ground_truth = np.zeros((200, 200, 3), np.uint8)
    rover.ground_truth[100, 120, 1] = 255
    rover.worldmap[0, 190, 2] = 255  # navigable cell at y = 0
    rover.worldmap[199, 190, 0] = 2  # obstacle cell at y = 199
    rover.worldmap[150, 150, 0] = 2  # obstacle hidden by stronger navigable
    rover.worldmap[150, 150, 2] = 255
    rover.worldmap[60, 50, 1] = 255  # a rock at x 50, y 60
    rover.worldmap[199, 195, 0] = 6  # stronger obstacle evidence
    rover.worldmap[10, 10, 2] = 100  # weaker navigable cell
    rover.samples_pos = (np.array([50.5, 150.0]), np.array([60.2, 20.0]))
    return rover


def test_map_view_is_north_up_with_markers():
    rover = view_rover()
    before = rover.worldmap.copy()
    view = map_view(rover)
    np.testing.assert_array_equal(rover.worldmap, before)  # the map itself is untouched
    assert view.shape == (200, 200, 3) and view.dtype == np.uint8
    # Each channel is scaled so that the mean of its nonzero cells is 255:
    # obstacles (2, 2, 6) x 255/3.333 = 76.5 -> 153, 153, 459 -> 255;
    # navigable (255, 255, 100) x 255/203.33 -> 319.8 -> 255, 125.4 -> 125.
    assert view[199, 190].tolist() == [0, 0, 255]  # y = 0 -> bottom row
    assert view[0, 190].tolist() == [153, 0, 0]  # y = 199 -> top row (obstacle, red)
    assert view[0, 195].tolist() == [255, 0, 0]
    assert view[199 - 10, 10].tolist() == [0, 0, 125]
    assert view[199 - 150, 150].tolist() == [0, 0, 255]  # navigable wins the overlay
    assert view[199 - 100, 120, 1] in (127, 128)  # ground truth at half intensity
    # Located sample (50, 60): a white 4x4 square over map rows 58..61, cols 48..51.
    for y in (58, 61):
        for x in (48, 51):
            assert view[199 - y, x].tolist() == [255, 255, 255], (x, y)
    assert view[199 - 62, 50].tolist() != [255, 255, 255]
    assert view[199 - 60, 52].tolist() != [255, 255, 255]
    # The other sample (150, 20) was not located: no square.
    assert view[199 - 20, 150].tolist() == [0, 0, 0]


def test_map_view_hides_obstacles_where_navigable_is_as_strong():
    rover = RoverState()
    rover.ground_truth = np.zeros((200, 200, 3), np.uint8)
    rover.worldmap[120, 150, 0] = 2  # both normalise to 255: a tie, navigable shown
    rover.worldmap[120, 150, 2] = 255
    view = map_view(rover)
    assert view[199 - 120, 150].tolist() == [0, 0, 255]


def test_create_output_images():
    rover = view_rover()
    rover.vision_image[:, :, 2] = 200
    map_b64, vision_b64 = create_output_images(rover)
    assert rover.samples_located == 1
    for b64, shape in ((map_b64, (200, 200, 3)), (vision_b64, (160, 320, 3))):
        assert isinstance(b64, str)
        raw = base64.b64decode(b64, validate=True)
        assert raw[:2] == b"\xff\xd8"  # JPEG SOI
        img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == shape
    vision = cv2.imdecode(np.frombuffer(base64.b64decode(vision_b64), np.uint8), cv2.IMREAD_COLOR)
    assert abs(int(vision[80, 160, 0]) - 200) < 10  # BGR: blue stays blue
    assert int(vision[80, 160, 2]) < 10


# --------------------------------------------------------------------------- #
# dotnet_float
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("value, expected", [
    (2.093137e-07, "2.093137E-07"), (99.66999, "99.66999"), (0.0002364085, "0.0002364085"),
    (0, "0"), (0.0, "0"), (1.0, "1"), (1234567.0, "1234567"), (12345678.0, "1.234568E+07"),
    (56.82555, "56.82555"), (-3.5, "-3.5"), (0.1, "0.1"), (359.9515, "359.9515"),
    (1e-10, "1E-10"), (-2.5e-08, "-2.5E-08"), (0.0001, "0.0001"),
    (float("nan"), "NaN"), (float("inf"), "Infinity"), (float("-inf"), "-Infinity"),
])
def test_dotnet_float(value, expected):
    assert dotnet_float(value) == expected


@pytest.mark.parametrize("value, expected", [(1.338899e-05, "1.338899E-05"), (1e-05, "1E-05")])
def test_dotnet_float_exponent_minus_5(value, expected):
    assert dotnet_float(value) == expected


# --------------------------------------------------------------------------- #
# Recordings
# --------------------------------------------------------------------------- #
STAMP = dt.datetime(2017, 5, 2, 11, 16, 21, 421000)
ROW1 = (0.0, 0.0, 1.0, 0.0, 99.66999, 85.58897, 0.0002364085, 56.82555, 2.093137e-07)
ROW2 = (-15.0, 0.2, 0.0, 1.5, 100.25, 86.0, 359.5, 57.0, 0.5)


def jpeg_bytes(value: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.full((160, 320, 3), value, np.uint8))
    assert ok
    return buf.tobytes()


def test_recording_round_trip_udacity_layout(tmp_path):
    folder = tmp_path / "rec"
    j1, j2 = jpeg_bytes(10), jpeg_bytes(200)
    with RecordingWriter(folder) as writer:
        p1 = writer.write(j1, *ROW1, stamp=STAMP)
        p2 = writer.write(j2, *ROW2, stamp=STAMP)  # same millisecond
        assert writer.rows == 2
    assert p1 == folder / "IMG" / "robocam_2017_05_02_11_16_21_421.jpg"
    assert p2 == folder / "IMG" / "robocam_2017_05_02_11_16_21_421_1.jpg"
    assert p1.read_bytes() == j1 and p2.read_bytes() == j2
    lines = (folder / "robot_log.csv").read_text(encoding="utf-8").splitlines()
    assert lines[0] == "Path;SteerAngle;Throttle;Brake;Speed;X_Position;Y_Position;Pitch;Yaw;Roll"
    assert lines[1] == ("IMG/robocam_2017_05_02_11_16_21_421.jpg;0;0;1;0;99.66999;85.58897;"
                        "0.0002364085;56.82555;2.093137E-07")
    assert lines[2] == "IMG/robocam_2017_05_02_11_16_21_421_1.jpg;-15;0.2;0;1.5;100.25;86;359.5;57;0.5"
    assert len(lines) == 3

    frames = read_recording(folder)
    assert len(frames) == 2
    assert frames[0].image_path == p1.resolve() and frames[1].image_path == p2.resolve()
    f = frames[0]
    assert (f.steer, f.throttle, f.brake, f.speed, f.x, f.y, f.pitch, f.yaw, f.roll) == \
        pytest.approx(ROW1, rel=1e-7)
    f = frames[1]
    assert (f.steer, f.throttle, f.brake, f.speed, f.x, f.y, f.pitch, f.yaw, f.roll) == \
        pytest.approx(ROW2, rel=1e-7)


def test_recording_appends_and_keeps_same_millisecond_frames(tmp_path):
    folder = tmp_path / "rec"
    with RecordingWriter(folder) as writer:
        writer.write(jpeg_bytes(1), *ROW1, stamp=STAMP)
    with RecordingWriter(folder) as writer:  # reopened: no second header
        p = writer.write(jpeg_bytes(2), *ROW2, stamp=STAMP)
        p3 = writer.write(jpeg_bytes(3), *ROW2, stamp=STAMP)
    assert p.name == "robocam_2017_05_02_11_16_21_421_1.jpg"
    assert p3.name == "robocam_2017_05_02_11_16_21_421_2.jpg"
    lines = (folder / "robot_log.csv").read_text().splitlines()
    assert sum(line.startswith("Path") for line in lines) == 1
    assert len(read_recording(folder)) == 3


def test_recording_round_trip_flat_starter_layout_with_comma(tmp_path):
    folder = tmp_path / "flat"
    with RecordingWriter(folder, separator=",", image_subdir="", prefix="") as writer:
        path = writer.write(jpeg_bytes(50), *ROW2, stamp=STAMP)
    assert path == folder / "2017_05_02_11_16_21_421.jpg"
    lines = (folder / "robot_log.csv").read_text().splitlines()
    assert lines[0] == ",".join(LOG_HEADER)
    assert lines[1] == "2017_05_02_11_16_21_421.jpg,-15,0.2,0,1.5,100.25,86,359.5,57,0.5"
    frames = read_recording(folder)
    assert len(frames) == 1 and frames[0].image_path == path.resolve()
    assert frames[0].steer == -15.0 and frames[0].x == 100.25


def write_log(folder, rows, sep=";"):
    folder.mkdir(parents=True, exist_ok=True)
    text = sep.join(LOG_HEADER) + "\n" + "".join(sep.join(r) + "\n" for r in rows)
    (folder / "robot_log.csv").write_text(text, encoding="utf-8")


def test_read_recording_resolves_udacity_paths_by_name(tmp_path):
    folder = tmp_path / "my_run"
    (folder / "IMG").mkdir(parents=True)
    (folder / "IMG" / "robocam_a.jpg").write_bytes(jpeg_bytes(1))
    (folder / "IMG" / "robocam_b.jpg").write_bytes(jpeg_bytes(2))
    (folder / "robocam_c.jpg").write_bytes(jpeg_bytes(3))
    nums = ["0", "0,2", "0", "1,5", "99.66999", "85.58897", "0", "56.82555", "2.093137E-07"]
    write_log(folder, [
        ["../test_dataset/IMG/robocam_a.jpg"] + nums,
        ["C:\\Users\\me\\Desktop\\run\\IMG\\robocam_b.jpg"] + nums,
        ["/home/someone/run/robocam_c.jpg"] + nums,
        [""] * 0,  # blank line is skipped
    ])
    frames = read_recording(folder)
    assert [f.image_path.name for f in frames] == ["robocam_a.jpg", "robocam_b.jpg", "robocam_c.jpg"]
    assert frames[0].image_path == (folder / "IMG" / "robocam_a.jpg").resolve()
    assert frames[2].image_path == (folder / "robocam_c.jpg").resolve()
    assert frames[0].throttle == 0.2 and frames[0].speed == 1.5  # comma decimals too
    assert frames[0].roll == pytest.approx(2.093137e-07)


def test_read_recording_missing_log(tmp_path):
    with pytest.raises(FileNotFoundError, match="robot_log.csv"):
        read_recording(tmp_path)


def test_read_recording_missing_image(tmp_path):
    write_log(tmp_path, [["IMG/robocam_gone.jpg"] + ["0"] * 9])
    with pytest.raises(FileNotFoundError) as info:
        read_recording(tmp_path)
    assert "robot_log.csv:2" in str(info.value) and "robocam_gone.jpg" in str(info.value)


def test_read_recording_malformed_rows(tmp_path):
    (tmp_path / "a.jpg").write_bytes(jpeg_bytes(1))
    write_log(tmp_path, [["a.jpg"] + ["0"] * 9, ["a.jpg", "0", "0"]])
    with pytest.raises(ValueError, match=r"robot_log\.csv:3"):
        read_recording(tmp_path)
    write_log(tmp_path, [["a.jpg"] + ["0"] * 8 + ["abc"]])
    with pytest.raises(ValueError, match=r"robot_log\.csv:2"):
        read_recording(tmp_path)
    (tmp_path / "robot_log.csv").write_text("Path;Steer\na.jpg;0\n")
    with pytest.raises(ValueError, match=r"robot_log\.csv"):
        read_recording(tmp_path)


@requires_udacity
def test_read_real_test_dataset():
    folder = udacity_dir() / "test_dataset"
    frames = read_recording(folder)
    assert len(frames) == 283
    f = frames[0]
    assert f.image_path.name == "robocam_2017_05_02_11_16_21_421.jpg"
    assert f.image_path.is_file()
    assert (f.steer, f.throttle, f.brake, f.speed) == (0, 0, 1, 0)
    assert (f.x, f.y, f.pitch, f.yaw, f.roll) == pytest.approx(
        (99.66999, 85.58897, 0.0002364085, 56.82555, 2.093137e-07))
    assert frames[-1].roll == pytest.approx(359.9515)
    assert all(fr.image_path.parent == folder.resolve() / "IMG" for fr in frames)



# --------------------------------------------------------------------------- #
# The fast paths give what the plain code gives
# --------------------------------------------------------------------------- #
def reference_map_statistics(worldmap, ground_truth, samples_pos):
    """map_statistics as first written (the starter's scoring, one sample at a time)."""
    nav = worldmap[:, :, 2] > 0
    truth = ground_truth[:, :, 1] > 0
    good = np.count_nonzero(nav & truth)
    total = np.count_nonzero(nav)
    mapped = round(100.0 * int(good) / max(int(np.count_nonzero(truth)), 1), 1)
    fidelity = round(100.0 * int(good) / int(total), 1) if total else 0.0
    located = []
    rock_y, rock_x = np.nonzero(worldmap[:, :, 1] > 0)
    if samples_pos is not None:
        for sx, sy in zip(*samples_pos):
            located.append(bool(rock_x.size) and bool(
                np.min((sx - rock_x) ** 2 + (sy - rock_y) ** 2) < 9.0))
    return (mapped, fidelity, sum(located), tuple(located))


def reference_map_view(rover, stats):
    """map_view as first written."""
    worldmap = rover.worldmap
    navigable = np.ascontiguousarray(worldmap[:, :, 2])
    obstacle = np.ascontiguousarray(worldmap[:, :, 0])
    for channel in (obstacle, navigable):
        count = np.count_nonzero(channel)
        if count:
            channel *= 255.0 * count / channel.sum(dtype=np.float64)
    obstacle[navigable >= obstacle] = 0
    plotmap = np.zeros((200, 200, 3), dtype=np.uint8)
    plotmap[:, :, 0] = np.clip(obstacle, 0, 255)
    plotmap[:, :, 2] = np.clip(navigable, 0, 255)
    view = cv2.addWeighted(plotmap, 1.0, rover.ground_truth, 0.5, 0)
    if rover.samples_pos is not None:
        for (sx, sy), found in zip(zip(*rover.samples_pos), stats.located_mask):
            if found:
                x, y = int(sx), int(sy)
                view[max(y - 2, 0):y + 2, max(x - 2, 0):x + 2] = 255
    view = np.ascontiguousarray(np.flipud(view))
    lines = (f"Time: {rover.total_time or 0.0:.1f} s", f"Mapped: {stats.mapped}%",
             f"Fidelity: {stats.fidelity}%", "Rocks",
             f"  Located: {stats.located}", f"  Collected: {rover.samples_collected}")
    for i, text in enumerate(lines):
        cv2.putText(view, text, (0, 10 + 15 * i), cv2.FONT_HERSHEY_COMPLEX, 0.4,
                    (255, 255, 255), 1)
    return view


def random_rover(rng) -> RoverState:
    rover = RoverState(ground_truth=np.zeros((200, 200, 3), np.uint8), total_time=float(rng.uniform(0, 99)))
    rover.ground_truth[rng.random((200, 200)) < 0.3, 1] = 255
    wm = rover.worldmap
    wm[rng.random((200, 200)) < 0.2, 0] = rng.integers(1, 40, 1)[0] * 2
    wm[rng.random((200, 200)) < 0.2, 2] = 255
    wm[rng.random((200, 200)) < 0.05, 2] = rng.uniform(0, 300)  # any value, not just 255
    wm[rng.random((200, 200)) < 0.001, 1] = 255
    rover.samples_pos = (rng.uniform(0, 200, 6), rng.uniform(0, 200, 6))
    return rover


def test_map_statistics_and_view_equal_the_first_implementation():
    rng = np.random.default_rng(11)
    for _ in range(12):
        rover = random_rover(rng)
        for _ in range(3):  # repeated views: only the obstacle channel changes between them
            stats = map_statistics(rover.worldmap, rover.ground_truth, rover.samples_pos)
            expected = reference_map_statistics(rover.worldmap, rover.ground_truth, rover.samples_pos)
            assert (stats.mapped, stats.fidelity, stats.located, stats.located_mask) == expected
            np.testing.assert_array_equal(map_view(rover, stats), reference_map_view(rover, stats))
            rover.worldmap[rng.random((200, 200)) < 0.01, 0] += 2
        # A changed navigable channel is not taken from the last view's cache.
        rover.worldmap[rng.random((200, 200)) < 0.01, 2] = 255
        stats = map_statistics(rover.worldmap, rover.ground_truth, rover.samples_pos)
        np.testing.assert_array_equal(map_view(rover, stats), reference_map_view(rover, stats))


def test_jpeg_cache_reencodes_a_changed_image_and_reuses_an_identical_one():
    from supporting_functions import JpegCache, encode_jpeg_b64

    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (200, 200, 3), np.uint8)
    cache = JpegCache()
    first = cache.encode(img, copy=True)
    assert first == encode_jpeg_b64(img) and (cache.encoded, cache.reused) == (1, 0)
    assert cache.encode(img.copy()) == first and (cache.encoded, cache.reused) == (1, 1)
    changed = img.copy()
    changed[199, 199, 2] ^= 1  # one byte: encoded again (JPEG may round it away, though)
    assert cache.encode(changed) == encode_jpeg_b64(changed) and cache.encoded == 2
    changed = changed.copy()  # (the cache keeps the array it encoded, unless copy=True)
    changed[:16, :16] = 255  # a visible change
    second = cache.encode(changed)
    assert second == encode_jpeg_b64(changed) != first and cache.encoded == 3
    img[0, 0, 0] ^= 1  # copy=True: later changes to the caller's array do not matter
    assert cache.encode(changed) == second and cache.reused == 2 and cache.encoded == 3
    assert cache.encode(changed[:100]) == encode_jpeg_b64(changed[:100])  # another shape


@pytest.mark.parametrize("text", ["0", "6", "-0.0000", "0.2000", "+1.5000", "97.44", "104.56",
                                  "359.9999", "007", "12.3", "-2.5", "1.23456", "1000.0000"])
@pytest.mark.parametrize("decimals", [None, 2, 4])
def test_parse_float_shortcut_is_float_of_the_text(text, decimals):
    value = parse_float(text, decimals)
    assert value == float(text) and math.copysign(1, value) == math.copysign(1, float(text))


def test_decode_image_rgb_equals_bgr_swapped():
    from supporting_functions import decode_image

    rng = np.random.default_rng(4)
    rgb = cv2.resize(rng.integers(0, 256, (10, 20, 3), np.uint8), (320, 160))
    for ext in (".jpg", ".png"):
        ok, buf = cv2.imencode(ext, rgb)
        assert ok
        img, raw = decode_image(base64.b64encode(buf.tobytes()).decode())
        expected = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(img, expected)
        assert raw == buf.tobytes()


def test_map_view_text_cache_hits_and_misses_match_put_text():
    from supporting_functions import _text_box

    rng = np.random.default_rng(12)
    rover = random_rover(rng)
    stats = map_statistics(rover.worldmap, rover.ground_truth, rover.samples_pos)
    first = map_view(rover, stats)
    np.testing.assert_array_equal(map_view(rover, stats), first)  # every cache hit
    np.testing.assert_array_equal(first, reference_map_view(rover, stats))
    rover.worldmap[150:199, 0:60, 2] = 255  # new pixels under the text (north-west corner)
    rover.total_time = 1234.5  # and a new first line
    stats = map_statistics(rover.worldmap, rover.ground_truth, rover.samples_pos)
    np.testing.assert_array_equal(map_view(rover, stats), reference_map_view(rover, stats))
    # putText changes nothing outside the line's box, whatever the background.
    for text in ("Time: 88.8 s", "Mapped: 100.0%", "  Collected: 6", "Rocks"):
        rows, cols = _text_box(text, (0, 25), (200, 200, 3))
        for _ in range(5):
            bg = rng.integers(0, 256, (200, 200, 3), np.uint8)
            drawn = bg.copy()
            cv2.putText(drawn, text, (0, 25), cv2.FONT_HERSHEY_COMPLEX, 0.4, (255, 255, 255), 1)
            drawn[rows, cols] = bg[rows, cols]
            np.testing.assert_array_equal(drawn, bg)
