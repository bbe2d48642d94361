"""Property-based tests of the telemetry path (issue #8, part 5), with hypothesis.

* Any JSON value in any telemetry field, any field missing, any extra field,
  any JSON value as the whole event: ``Autopilot.step`` returns exactly one
  valid command and never fails internally.
* A valid frame after any sequence of rejected ones is answered exactly as in
  a fresh state (same answer, same rover state and map); only ``frames`` and
  ``bad_frames`` count the rejected ones.
* The parser reads back every value ``roversim.wire`` can emit, in every
  culture it emits (en-US, de-DE, fr-FR) and with both list separators.

Example counts come from the hypothesis profile in ``conftest.py``.
"""
from __future__ import annotations

import base64
import dataclasses
import logging
import math

import numpy as np
from hypothesis import given, strategies as st

from autopilots.report import ReportAutopilot
from roversim import wire
from supporting_functions import (RoverState, TELEMETRY_KEYS, TelemetryError, load_ground_truth,
                                  parse_float, parse_number_list, parse_telemetry)
from test_hostile_input import giant_jpeg_b64
from test_rover_drive import assert_valid_data, corridor_frame, jpeg_b64, telemetry

GROUND_TRUTH = load_ground_truth()
IMAGES = [jpeg_b64(corridor_frame(shift)) for shift in (0, 17)]
VALID = telemetry(IMAGES[0], x=100.0, y=100.0)
OTHER_VALID = telemetry(IMAGES[1], x=101.0, y=99.5, yaw=10.0, speed=0.4)
DELETE = object()


# --------------------------------------------------------------------------- #
# Strategies
# --------------------------------------------------------------------------- #
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12),
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=12)
numberish = st.text(alphabet="0123456789.,;-+eE \u00a0\u202f'NaInfity\u221e", max_size=16)
odd_images = st.sampled_from([
    jpeg_b64(np.zeros((80, 160, 3), np.uint8)),  # a JPEG of the wrong size
    giant_jpeg_b64(40000, 40000),  # a JPEG whose header claims a giant image
    IMAGES[0][:200],  # a truncated JPEG
    IMAGES[1],  # another valid frame
]) | st.binary(max_size=40).map(lambda b: base64.b64encode(b).decode())
field_values = (json_values | numberish | odd_images
                | st.sampled_from(["", "0", "1", "NaN", "1e308", "-Infinity", "99.67;85.589"])
                | st.sampled_from(sorted(VALID)).map(VALID.get))  # another field's value


@st.composite
def mutated(draw) -> object:
    """A telemetry with some fields changed or missing and maybe extra fields."""
    frame = dict(VALID)
    for key, value in draw(st.dictionaries(st.sampled_from(TELEMETRY_KEYS),
                                           st.just(DELETE) | field_values, max_size=4)).items():
        if value is DELETE:
            frame.pop(key)
        else:
            frame[key] = value
    frame.update(draw(st.dictionaries(st.text(max_size=8).filter(lambda k: k not in VALID),
                                      json_values, max_size=3)))
    return frame


any_telemetry = mutated() | json_values


def rejected(data: object) -> bool:
    try:
        parse_telemetry(data)
    except TelemetryError:
        return True
    return False


bad_telemetry = any_telemetry.filter(rejected)


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def _assert_one_valid_command(answer: object) -> None:
    assert isinstance(answer, tuple) and len(answer) == 2
    event, payload = answer
    if event == "pickup":
        assert payload == {}
    else:
        assert event == "data"
        assert_valid_data(payload)


# --------------------------------------------------------------------------- #
# Properties
# --------------------------------------------------------------------------- #
@given(frames=st.lists(any_telemetry, min_size=1, max_size=3), warm=st.booleans())
def test_step_answers_anything_with_one_valid_command(frames, warm):
    autopilot = ReportAutopilot.create(GROUND_TRUTH)
    records = _Records()
    logger = logging.getLogger("autopilots")
    logger.addHandler(records)
    try:
        if warm:
            _assert_one_valid_command(autopilot.step(VALID, now=0.0))
        for i, data in enumerate(frames):
            _assert_one_valid_command(autopilot.step(data, now=1.0 + i))
    finally:
        logger.removeHandler(records)
    # Rejected, not failed: no internal error was caught on the way.
    assert not [r for r in records.records if r.levelno >= logging.ERROR], \
        [r.getMessage()[:300] for r in records.records if r.levelno >= logging.ERROR]
    assert autopilot.frames == len(frames) + warm


def _assert_same_state(a: RoverState, b: RoverState) -> None:
    for field in dataclasses.fields(RoverState):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, tuple) and x and isinstance(x[0], np.ndarray):
            assert len(x) == len(y) and all(np.array_equal(p, q) for p, q in zip(x, y)), field.name
        elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert x is not None and y is not None and np.array_equal(x, y), field.name
        else:
            assert x == y, field.name


@given(bad=st.lists(bad_telemetry, min_size=1, max_size=4), warm=st.booleans())
def test_valid_frame_after_bad_ones_is_processed_as_in_a_fresh_state(bad, warm):
    tried = ReportAutopilot.create(GROUND_TRUTH)
    fresh = ReportAutopilot.create(GROUND_TRUTH)
    if warm:  # the same history of good frames before, for both
        assert tried.step(OTHER_VALID, now=0.0) == fresh.step(OTHER_VALID, now=0.0)
    for data in bad:
        event, payload = tried.step(data, now=1.0)
        assert event == "data" and payload["throttle"] == "0" and payload["steering_angle"] == "0"
    assert tried.step(VALID, now=2.0) == fresh.step(VALID, now=2.0)
    _assert_same_state(tried.rover, fresh.rover)
    assert tried.stats == fresh.stats and tried.pickups_sent == fresh.pickups_sent
    assert tried.telemetry is not None and fresh.telemetry is not None
    # Only the counters meant to count saw the rejected frames.
    assert tried.frames == fresh.frames + len(bad)
    assert tried.bad_frames == fresh.bad_frames + len(bad) == len(bad)


def _expected(text_en_us: str) -> float:
    """What a .NET number in en-US means, read without our parser."""
    return float(text_en_us.replace(",", ""))


locales = st.sampled_from(sorted(wire.LOCALES))
#: Every finite value wire.format_n can format: from about 1e24 on, its
#: Decimal quantize raises InvalidOperation (28 digits of precision), so it
#: cannot emit them at all (noted in issue #8's report; wire.py is not ours).
finite32 = st.floats(-2.0 ** 72, 2.0 ** 72, width=32)  # 4.7e21


@given(value=finite32 | st.sampled_from([math.nan, math.inf, -math.inf]), locale=locales,
       decimals=st.sampled_from([2, 4]))
def test_parse_float_reads_every_number_wire_emits(value, locale, decimals):
    text = wire.format_n(value, decimals, locale)
    got = parse_float(text, decimals)
    if math.isnan(value):
        assert math.isnan(got)
    elif math.isinf(value):
        assert got == value
    else:
        assert got == _expected(wire.format_n(value, decimals, "en-US")), text


#: Positions and samples: the world is 200 m square, positions beyond 10 km
#: are rejected; thousands have group separators ("1.234,5000" in de-DE).
world = st.floats(-9999.0, 9999.0, allow_nan=False, width=32)


@given(locale=locales, separator=st.sampled_from([";", ","]),
       numbers=st.lists(finite32, min_size=6, max_size=6), xy=st.tuples(world, world),
       samples=st.lists(st.tuples(world, world), max_size=8),
       near=st.booleans(), picking=st.booleans())
def test_parse_telemetry_reads_back_every_frame_wire_emits(locale, separator, numbers, xy,
                                                           samples, near, picking):
    steer, throttle, brake, speed, pitch, yaw = numbers
    data = wire.telemetry_dict(steering_angle=steer, throttle=throttle, brake=brake,
                               speed=speed, x=xy[0], y=xy[1], pitch=pitch, yaw=yaw, roll=yaw,
                               near_sample=near, picking_up=picking, samples=samples,
                               image_jpeg=base64.b64decode(IMAGES[0]),
                               separator=separator, locale=locale)
    english = wire.telemetry_dict(steering_angle=steer, throttle=throttle, brake=brake,
                                  speed=speed, x=xy[0], y=xy[1], pitch=pitch, yaw=yaw, roll=yaw,
                                  near_sample=near, picking_up=picking, samples=samples,
                                  image_jpeg=b"", separator=";", locale="en-US")
    t = parse_telemetry(data)
    for key, value in (("steering_angle", t.steer), ("throttle", t.throttle),
                       ("brake", t.brake), ("speed", t.vel), ("pitch", t.pitch),
                       ("yaw", t.yaw), ("roll", t.roll)):
        assert value == _expected(english[key]), (key, data[key])
    assert t.pos == tuple(_expected(v) for v in english["position"].split(";")), data["position"]
    assert t.near_sample == near and t.picking_up == picking
    assert t.sample_count == len(samples)
    for key, got in (("samples_x", t.samples_x), ("samples_y", t.samples_y)):
        want = tuple(_expected(v) for v in english[key].split(";")) if samples else ()
        assert got == want, (key, data[key])
    assert t.jpeg == base64.b64decode(IMAGES[0]) and t.img.shape == (160, 320, 3)


@given(values=st.lists(finite32, min_size=1, max_size=6), locale=locales)
def test_number_lists_read_back_at_any_size(values, locale):
    text = ";".join(wire.format_n2(v, locale) for v in values)
    assert parse_number_list(text, 2) == [_expected(wire.format_n2(v, "en-US")) for v in values]
    text = ",".join(wire.format_n2(v, locale) for v in values)  # builds before 2017-05-30
    assert parse_number_list(text, 2) == [_expected(wire.format_n2(v, "en-US")) for v in values]
