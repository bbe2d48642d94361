"""The fast paths of roversim.wire give exactly what the reference implementations give:
N4/N2 formatting (integer arithmetic vs Decimal) and the RFC 6455 framing."""
from __future__ import annotations

import math
import os
import random

import pytest

from roversim.wire import (WS_BINARY, WS_TEXT, WsFrameReader, _format_n_decimal, format_n,
                           telemetry_dict, ws_client_frame, ws_mask)


def values(n: int = 20000, seed: int = 1) -> list[float]:
    rng = random.Random(seed)
    out = [0.0, -0.0, 1e-5, -1e-5, 5e-5, -5e-5, 0.00015, 1.23455, 359.99995, 360.0, 1234.5,
           999.99995, 1e14, -1e14, 9.99999e14, 1e15, 1e20, -1e30, 3.5e38, 1e-40, 123456.789,
           0.5, 2.5, 0.125, 100.03125, float("inf"), float("-inf")]
    for _ in range(n):
        k = rng.random()
        if k < 0.3:
            v = rng.uniform(-400, 400)
        elif k < 0.5:
            v = rng.uniform(-6, 6)
        elif k < 0.6:  # near the rounding ties of 2 and 4 decimals
            v = round(rng.uniform(-400, 400), rng.randint(0, 6)) + rng.choice([0, 5e-5, -5e-5, 5e-3, 5e-7])
        elif k < 0.8:
            v = math.copysign(10 ** rng.uniform(-12, 15), rng.random() - 0.5)
        else:  # binary fractions: exact decimal ties
            v = rng.randint(-10 ** 6, 10 ** 6) / rng.choice([2, 4, 8, 16, 32, 10000, 20000, 200, 100])
        out.append(v)
    return out


def outcome(fn, *args):
    try:
        return fn(*args)
    except Exception as exc:  # huge magnitudes: the Decimal context's InvalidOperation
        return type(exc)


@pytest.mark.parametrize("locale", ["en-US", "de-DE", "fr-FR"])
def test_format_n_matches_the_decimal_reference(locale):
    for v in values():
        for decimals in (4, 2, 0):
            for single in (True, False):
                args = (v, decimals, locale, single)
                assert outcome(format_n, *args) == outcome(_format_n_decimal, *args), args
    assert format_n(float("nan"), 4, locale) == "NaN"


def test_telemetry_dict_caches_give_the_same_strings():
    kw = dict(steering_angle=-3.25, throttle=0.2, brake=0.0, speed=1.23456, x=99.67, y=85.589,
              pitch=359.99, yaw=56.83, roll=0.0, near_sample=False, picking_up=False,
              samples=[(97.44, 74.65), (1234.5, 0.005)], image_jpeg=b"\xff\xd8")
    for locale in ("en-US", "de-DE", "fr-FR"):
        first = telemetry_dict(locale=locale, **kw)
        again = telemetry_dict(locale=locale, **kw)
        assert first == again
        assert first["samples_x"] == ";".join(_format_n_decimal(s[0], 2, locale) for s in kw["samples"])
        assert first["speed"] == _format_n_decimal(1.23456, 4, locale)
    assert telemetry_dict(**{**kw, "samples": []})["samples_x"] == ""


def test_ws_framing_round_trip():
    for n in [0, 1, 5, 31, 32, 33, 125, 126, 127, 65535, 65536, 70001]:
        data, key = os.urandom(n), os.urandom(4)
        assert ws_mask(data, key) == bytes(b ^ key[i % 4] for i, b in enumerate(data))
        frame = ws_client_frame(data, WS_BINARY, key)
        assert frame[1] & 0x80  # a client frame is masked
        reader = WsFrameReader()
        for i in range(0, len(frame), 997):  # arrives in pieces
            assert reader.frame() is None
            reader.feed(frame[i:i + 997])
        assert reader.frame() == (True, WS_BINARY, data)
        assert reader.frame() is None and reader.buffered() == 0
    two = ws_client_frame(b"hello") + ws_client_frame(b"world", WS_TEXT)
    reader = WsFrameReader()
    reader.feed(two)
    assert [reader.frame()[2], reader.frame()[2]] == [b"hello", b"world"]
    assert ws_client_frame(b"x")[2:6] != ws_client_frame(b"x")[2:6]  # a fresh mask per frame
