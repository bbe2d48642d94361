"""Tests for roversim.wire: Unity-exact telemetry strings, JSON framing and handler semantics."""
from __future__ import annotations

import base64

import pytest

from roversim.wire import (
    TELEMETRY_KEYS, UnityHandlerError, client_url, decode_packet, encode_event, format_n2,
    format_n4, parse_command, parse_float_culture, parse_unity_json, telemetry_dict, unity_json,
)

NNBSP = "\u202f"


@pytest.mark.parametrize(
    "value, locale, expected",
    [
        (1234.5, "en-US", "1,234.5000"),
        (1234.5, "de-DE", "1.234,5000"),
        (1234.5, "fr-FR", f"1{NNBSP}234,5000"),
        (1234567.0, "en-US", "1,234,567.0000"),
        (99.66999, "en-US", "99.6700"),
        (85.58897, "de-DE", "85,5890"),
        (-3.25, "fr-FR", "-3,2500"),
        (-0.00001, "en-US", "0.0000"),
        (-0.0, "de-DE", "0,0000"),
        (0.00005, "en-US", "0.0001"),  # half away from zero
        (359.99999, "en-US", "360.0000"),
        (1234.5678, "en-US", "1,234.5680"),  # Single -> 7 significant digits first
        (5.0, "en-US", "5.0000"),
    ],
)
def test_format_n4(value, locale, expected):
    assert format_n4(value, locale) == expected


def test_format_n2():
    assert format_n2(97.44) == "97.44"
    assert format_n2(104.555, "de-DE") == "104,56"
    assert format_n2(1000.0, "fr-FR") == f"1{NNBSP}000,00"
    assert format_n2(-0.001) == "0.00"


STATE = dict(
    steering_angle=-20.0, throttle=1234.5, brake=0.0, speed=1.5, x=99.66999, y=85.58897,
    pitch=-0.5, yaw=56.82555, roll=1.25, near_sample=True, picking_up=False,
    samples=[(97.44, 74.65), (104.56, 80.78)], image_jpeg=b"\xff\xd8jpeg\xff\xd9",
)


def test_telemetry_en_us_semicolon_byte_for_byte():
    tel = telemetry_dict(**STATE)
    assert tuple(tel) == TELEMETRY_KEYS
    assert all(isinstance(v, str) for v in tel.values())
    assert tel == {
        "steering_angle": "-15.0000",
        "throttle": "1,234.5000",
        "brake": "0.0000",
        "speed": "1.5000",
        "position": "99.6700;85.5890",
        "pitch": "359.5000",
        "yaw": "56.8256",
        "roll": "1.2500",
        "near_sample": "1",
        "picking_up": "0",
        "sample_count": "2",
        "samples_x": "97.44;104.56",
        "samples_y": "74.65;80.78",
        "image": base64.b64encode(b"\xff\xd8jpeg\xff\xd9").decode(),
    }
    frame = encode_event("telemetry", tel)
    assert frame.startswith('42["telemetry",{"steering_angle":"-15.0000","throttle":"1,234.5000",')
    assert frame.endswith('"image":"' + tel["image"] + '"}]')
    assert '"position":"99.6700;85.5890","pitch":"359.5000"' in frame


def test_telemetry_de_de_comma_separator():
    tel = telemetry_dict(**STATE, separator=",", locale="de-DE")
    assert tel["throttle"] == "1.234,5000"
    assert tel["position"] == "99,6700,85,5890"  # old builds' ',' with a comma culture: ambiguous, as Unity
    assert tel["samples_x"] == "97,44,104,56"
    assert tel["pitch"] == "359,5000"


def test_telemetry_fr_fr_and_no_samples():
    tel = telemetry_dict(**{**STATE, "samples": []}, locale="fr-FR")
    assert tel["throttle"] == f"1{NNBSP}234,5000"
    assert tel["position"] == "99,6700;85,5890"
    assert tel["sample_count"] == "0"
    assert tel["samples_x"] == "" and tel["samples_y"] == ""


def test_unity_json_and_event_framing():
    assert unity_json({"a": "1", "b": "x y"}) == '{"a":"1","b":"x y"}'
    assert encode_event("telemetry", {"speed": "0.0000"}) == '42["telemetry",{"speed":"0.0000"}]'
    assert client_url("127.0.0.1", 4567) == "ws://127.0.0.1:4567/socket.io/?EIO=4&transport=websocket"


def test_decode_packets():
    assert decode_packet("2").kind == "ping"
    assert decode_packet('0{"sid":"x"}').kind == "open"
    assert decode_packet("40").kind == "ignored"
    assert decode_packet('40{"sid":"abc"}').kind == "ignored"
    assert decode_packet("430[]").kind == "ignored"  # ACK
    assert decode_packet('451-["x",{"_placeholder":true,"num":0}]').kind == "ignored"  # binary
    assert decode_packet('42/other,["data",{}]').kind == "ignored"
    p = decode_packet('42["data",{"steering_angle":"1.5","throttle":0.2}]')
    assert p.kind == "event" and p.name == "data"
    assert p.data["steering_angle"] == "1.5"
    assert decode_packet('42["data","text"]').kind == "invalid"  # data must be an object
    p = decode_packet('42["manual"]')
    assert p.kind == "event" and p.data is None


def test_raw_strings_not_unescaped():
    assert parse_unity_json(r'{"a":"x\"y"}') == {"a": r"x\"y"}


def test_parse_data_command_semantics():
    cmd = parse_command("data", parse_unity_json('{"steering_angle":"-15","throttle":"0.2","brake":"0"}'))
    assert (cmd.kind, cmd.steer, cmd.throttle, cmd.brake) == ("data", -15.0, pytest.approx(0.2), 0.0)
    assert cmd.unity_steering_angle == 15.0  # Unity stores -steering_angle
    cmd = parse_command("data", {"steering_angle": "1", "throttle": "1"})
    assert cmd.brake == 0.0  # brake optional


def test_json_number_throws():
    data = parse_unity_json('{"steering_angle":"0","throttle":0.2,"brake":"0"}')
    with pytest.raises(UnityHandlerError):
        parse_command("data", data)
    with pytest.raises(UnityHandlerError):  # a present non-string brake throws too
        parse_command("data", parse_unity_json('{"steering_angle":"0","throttle":"0","brake":1}'))
    with pytest.raises(UnityHandlerError):  # python floats behave like JSON numbers
        parse_command("data", {"steering_angle": 0.0, "throttle": 0.2})


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "", "1e", "1.2.3", "0x10", "1e40"])
def test_unparseable_numbers_throw(bad):
    with pytest.raises(UnityHandlerError):
        parse_command("data", {"steering_angle": bad, "throttle": "0"})


def test_missing_required_fields_throw():
    with pytest.raises(UnityHandlerError):
        parse_command("data", {"throttle": "0"})
    with pytest.raises(UnityHandlerError):
        parse_command("data", None)
    with pytest.raises(UnityHandlerError):
        parse_command("fixed_turn", {"time": "1"})


def test_culture_float_parse():
    assert parse_float_culture("0.2", "de-DE") == 2.0  # '.' is the group separator
    assert parse_float_culture("0,2", "de-DE") == pytest.approx(0.2)
    assert parse_float_culture("1,234.5") == 1234.5
    assert parse_float_culture(" -1.5e2 ") == -150.0
    assert parse_float_culture("0,5", "fr-FR") == 0.5
    assert parse_float_culture(f"1{NNBSP}000,5", "fr-FR") == 1000.5
    assert parse_float_culture("1 000,5", "fr-FR") == 1000.5
    cmd = parse_command("data", {"steering_angle": "0.2", "throttle": "0.2"}, locale="de-DE")
    assert cmd.throttle == 2.0 and cmd.steer == 2.0


def test_other_events():
    assert parse_command("pickup", None).kind == "pickup"
    assert parse_command("manual", {}).kind == "manual"
    ft = parse_command("fixed_turn", {"angle": "90"})
    assert (ft.kind, ft.angle, ft.time) == ("fixed_turn", 90.0, 0.0)
    assert parse_command("fixed_turn", {"angle": "-30", "time": "2"}).time == 2.0
    ign = parse_command("get_samples", None)
    assert ign.kind == "ignored" and not ign.replies
    assert parse_command("data", {"steering_angle": "0", "throttle": "0"}).replies
