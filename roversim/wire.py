"""The Unity rover simulator's wire format: telemetry strings, JSON, Engine.IO/Socket.IO framing
and the command handlers' parsing semantics.

Everything here follows ``../shared/docs/unity-simulator.md`` sections 0-2 (read from
``CommandServer.cs``, ``SocketIOComponent.cs``, ``JSONObject.cs``):

* Telemetry values are .NET ``N4``/``N2`` strings in the simulator's current culture; the
  ``telemetry`` event is ``42["telemetry",{...}]`` with every value a JSON string, no escaping.
* Incoming commands need JSON *string* values parsed with ``float.Parse`` in the current
  culture; a JSON number, a missing required field, ``"nan"``/``"inf"`` make the Unity
  handler throw, which :func:`parse_command` reports as :class:`UnityHandlerError`.
* Single-precision detail: Unity formats ``float`` (Single) values; .NET Framework/Mono first
  reduce a Single to 7 significant digits, then round to the N4/N2 decimals half away from
  zero. :func:`format_n4` does the same (``1234.5678`` -> ``"1,234.5680"``).

Steering sign: telemetry ``steering_angle`` and the received ``steering_angle`` are
``+`` = left/CCW (telemetry yaw increases). Unity stores ``SteeringAngle = -steering_angle``
internally (``Command.unity_steering_angle``); rover-level code uses ``Command.steer``.
"""
from __future__ import annotations

import base64
import logging
import math
import os
import struct
from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Decimal
from typing import Any, Mapping, Sequence

import numpy as np

logger = logging.getLogger(__name__)

__all__ = [
    "LOCALES", "TELEMETRY_KEYS", "UnityHandlerError", "Command", "JsonNumber",
    "format_n", "format_n4", "format_n2", "telemetry_dict",
    "unity_json", "encode_event", "decode_packet", "parse_unity_json", "parse_float_culture",
    "parse_command", "client_url", "CLIENT_PATH", "Packet",
    "ws_mask", "ws_client_frame", "WsFrameReader", "WS_TEXT", "WS_BINARY", "WS_CONT",
    "WS_CLOSE", "WS_PING", "WS_PONG",
]

#: culture -> (group separator, decimal separator); fr-FR uses U+202F as modern .NET/ICU do
#: (older Mono used U+00A0; parsing accepts both and a plain space).
LOCALES: dict[str, tuple[str, str]] = {
    "en-US": (",", "."),
    "de-DE": (".", ","),
    "fr-FR": ("\u202f", ","),
}
_GROUP_ALIASES = {"\u202f": ("\u202f", "\u00a0", " "), "\u00a0": ("\u00a0", "\u202f", " ")}

#: telemetry keys in Unity's insertion order (CommandServer.EmitTelemetry)
TELEMETRY_KEYS = (
    "steering_angle", "throttle", "brake", "speed", "position", "pitch", "yaw", "roll",
    "near_sample", "picking_up", "sample_count", "samples_x", "samples_y", "image",
)

#: websocket path and query the Unity client connects to (raw websocket, no polling)
CLIENT_PATH = "/socket.io/?EIO=4&transport=websocket"


def client_url(host: str = "127.0.0.1", port: int = 4567) -> str:
    """``ws://HOST:PORT/socket.io/?EIO=4&transport=websocket`` as the Unity client uses."""
    return f"ws://{host}:{port}{CLIENT_PATH}"


class UnityHandlerError(Exception):
    """A Unity event handler would throw here: Unity swallows it and emits NO telemetry."""


# ---------------------------------------------------------------------- number formatting
def _culture(locale: str) -> tuple[str, str]:
    try:
        return LOCALES[locale]
    except KeyError:
        raise ValueError(f"unsupported locale {locale!r}; use one of {sorted(LOCALES)}") from None


def format_n(value: float, decimals: int, locale: str = "en-US", single: bool = True) -> str:
    """.NET ``ToString("N<decimals>")`` of a C# ``float`` (``single=True``) or ``double``.

    Group separators every 3 integer digits, the culture's decimal separator, rounding half
    away from zero after reducing a Single to 7 significant digits (9 would be .NET Core 3+;
    Unity 5.6's Mono behaves like .NET Framework). Negative values that round to zero print
    without a sign (``"0.0000"``, the documented *probable* Mono behaviour). Non-finite values
    print as the culture's NaN/Infinity symbols.

    Integer arithmetic on the 7 (15) significant digits, the same strings as the Decimal
    reference :func:`_format_n_decimal` (which handles magnitudes of 1e15 and more) at a
    fraction of the cost: ~25 numbers go into every telemetry.
    """
    group, dec = _culture(locale)
    v = float(value)
    if v != v:
        return "NaN"
    if not -1e15 < v < 1e15:  # infinities, and what the Decimal context may reject
        return _format_n_decimal(value, decimals, locale, single)
    if single:
        v = _F32.unpack(_F32.pack(v))[0]  # float(np.float32(v)): round to nearest even
        text = f"{v:.6e}"  # 7 significant digits
        sig = 7
    else:
        text = f"{v:.14e}"  # 15 significant digits
        sig = 15
    neg = text[0] == "-"
    mant, _, exp = (text[1:] if neg else text).partition("e")
    digits = int(mant.replace(".", "", 1))
    scale = int(exp) - (sig - 1) + decimals  # value = digits * 10**(scale - decimals)
    if scale >= 0:
        q = digits * _POW10[scale]
    elif -scale > sig:  # below half a unit of the last decimal: digits < 10**sig
        q = 0
    else:
        d = _POW10[-scale]
        q = (2 * digits + d) // (2 * d)  # half away from zero (digits >= 0)
    if decimals:
        one = _POW10[decimals]
        int_part, frac = divmod(q, one)
        out = f"{int_part:,}"
        if group != ",":
            out = out.replace(",", group)
        out += dec + f"{frac:0{decimals}d}"
    else:
        out = f"{q:,}"
        if group != ",":
            out = out.replace(",", group)
    if neg and q != 0:
        out = "-" + out
    return out


_F32 = struct.Struct("f")
_POW10 = [10 ** i for i in range(40)]


def _format_n_decimal(value: float, decimals: int, locale: str = "en-US", single: bool = True) -> str:
    """The reference implementation of :func:`format_n` (Decimal arithmetic); used for
    magnitudes of 1e15 and more, where it also raises as it always did."""
    group, dec = _culture(locale)
    v = float(value)
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "Infinity" if v > 0 else "-Infinity"
    if single:
        v = float(np.float32(v))
        if math.isinf(v):
            return "Infinity" if value > 0 else "-Infinity"
        digits = Decimal(f"{v:.6e}")  # 7 significant digits
    else:
        digits = Decimal(f"{v:.14e}")  # 15 significant digits (.NET Framework double "R"-less)
    q = digits.quantize(Decimal(1).scaleb(-decimals), rounding=ROUND_HALF_UP)
    neg = q < 0
    q = abs(q)
    text = f"{q:f}"
    int_part, _, frac = text.partition(".")
    groups = []
    while len(int_part) > 3:
        groups.insert(0, int_part[-3:])
        int_part = int_part[:-3]
    groups.insert(0, int_part)
    out = group.join(groups)
    if decimals:
        out += dec + frac
    if neg and q != 0:
        out = "-" + out
    return out


def format_n4(value: float, locale: str = "en-US") -> str:
    """.NET ``N4`` of a float in ``locale``: ``1234.5`` -> ``"1,234.5000"`` (en-US),
    ``"1.234,5000"`` (de-DE), ``"1\u202f234,5000"`` (fr-FR); ``-0.00001`` -> ``"0.0000"``."""
    return format_n(value, 4, locale)


def format_n2(value: float, locale: str = "en-US") -> str:
    """.NET ``N2`` of a float in ``locale`` (used for samples_x / samples_y)."""
    return format_n(value, 2, locale)


_FORMATTED: dict[tuple[float, int, str], str] = {}
_SAMPLE_LISTS: dict[tuple, tuple[str, str]] = {}


def _format_cached(value: float, decimals: int, locale: str) -> str:
    """:func:`format_n` of a Single, memoised: the echoed commands, a level attitude and a
    rover at rest repeat the same values frame after frame."""
    key = (value, decimals, locale)
    text = _FORMATTED.get(key)
    if text is None:
        if len(_FORMATTED) > 4096:
            _FORMATTED.clear()
        text = _FORMATTED[key] = format_n(value, decimals, locale)
    return text


def _wrap360(angle: float) -> float:
    return angle % 360.0


def telemetry_dict(
    *,
    steering_angle: float,
    throttle: float,
    brake: float,
    speed: float,
    x: float,
    y: float,
    pitch: float,
    yaw: float,
    roll: float,
    near_sample: bool,
    picking_up: bool,
    samples: Sequence[tuple[float, float]] = (),
    image_jpeg: bytes = b"",
    separator: str = ";",
    locale: str = "en-US",
) -> dict[str, str]:
    """The ``telemetry`` event data exactly as Unity's ``EmitTelemetry`` builds it.

    Args (units as in the telemetry): ``steering_angle`` deg (+ = left; clamped to +-15 here as
    Unity's ``SteerAngle``), ``throttle``/``brake`` (echoed, not clamped), ``speed`` m/s signed,
    ``x``/``y`` m, ``pitch``/``yaw``/``roll`` deg (wrapped into [0, 360) like
    ``localEulerAngles``), ``samples`` the *remaining* samples' (x, y) m in Unity order,
    ``image_jpeg`` the JPEG bytes (base64-encoded here).

    Returns a dict whose key order is :data:`TELEMETRY_KEYS`; every value is a ``str``.
    """
    n4 = lambda v: _format_cached(v, 4, locale)  # noqa: E731
    steer = max(-15.0, min(15.0, float(steering_angle)))
    samples = tuple((s[0], s[1]) for s in samples)
    key = (samples, separator, locale)
    lists = _SAMPLE_LISTS.get(key)
    if lists is None:  # the samples change a few times per mission
        if len(_SAMPLE_LISTS) > 64:
            _SAMPLE_LISTS.clear()
        lists = _SAMPLE_LISTS[key] = (separator.join(format_n2(s[0], locale) for s in samples),
                                      separator.join(format_n2(s[1], locale) for s in samples))
    return {
        "steering_angle": n4(steer),
        "throttle": n4(throttle),
        "brake": n4(brake),
        "speed": n4(speed),
        "position": n4(x) + separator + n4(y),
        "pitch": n4(_wrap360(pitch)),
        "yaw": n4(_wrap360(yaw)),
        "roll": n4(_wrap360(roll)),
        "near_sample": "1" if near_sample else "0",
        "picking_up": "1" if picking_up else "0",
        "sample_count": str(len(samples)),
        "samples_x": lists[0],
        "samples_y": lists[1],
        "image": base64.b64encode(image_jpeg).decode("ascii"),
    }


# ---------------------------------------------------------------------- JSON like JSONObject
def unity_json(data: Mapping[str, str]) -> str:
    """``new JSONObject(Dictionary<string,string>).Print()``: ``{"k":"v",...}``, no spaces, the
    strings written raw (no escaping, as Unity does; values here never contain quotes)."""
    return "{" + ",".join(f'"{k}":"{v}"' for k, v in data.items()) + "}"


class JsonNumber(str):
    """A JSON number as Unity's JSONObject sees it: ``.str`` is null (``float.Parse`` throws)."""


class _RawParser:
    """Minimal JSONObject-style parser: strings are taken raw (no unescaping), numbers are kept
    as :class:`JsonNumber`, ``true``/``false``/``null`` as Python values."""

    def __init__(self, text: str) -> None:
        self.s = text
        self.i = 0

    def ws(self) -> None:
        while self.i < len(self.s) and self.s[self.i] in " \t\r\n":
            self.i += 1

    def value(self) -> Any:
        self.ws()
        if self.i >= len(self.s):
            raise ValueError("unexpected end of JSON")
        c = self.s[self.i]
        if c == "{":
            self.i += 1
            out: dict[str, Any] = {}
            self.ws()
            if self.s[self.i : self.i + 1] == "}":
                self.i += 1
                return out
            while True:
                self.ws()
                key = self.value()
                if not isinstance(key, str) or isinstance(key, JsonNumber):
                    raise ValueError("object key must be a string")
                self.ws()
                if self.s[self.i : self.i + 1] != ":":
                    raise ValueError("expected ':'")
                self.i += 1
                out[key] = self.value()
                self.ws()
                c = self.s[self.i : self.i + 1]
                self.i += 1
                if c == "}":
                    return out
                if c != ",":
                    raise ValueError("expected ',' or '}'")
        if c == "[":
            self.i += 1
            arr: list[Any] = []
            self.ws()
            if self.s[self.i : self.i + 1] == "]":
                self.i += 1
                return arr
            while True:
                arr.append(self.value())
                self.ws()
                c = self.s[self.i : self.i + 1]
                self.i += 1
                if c == "]":
                    return arr
                if c != ",":
                    raise ValueError("expected ',' or ']'")
        if c == '"':
            # The closing quote is the next '"' not escaped by an odd number of
            # backslashes (str.find: the insets are ~30 kB of base64 each).
            j = self.i + 1
            while True:
                j = self.s.find('"', j)
                if j < 0:
                    raise ValueError("unterminated string")
                k = j - 1
                while k > self.i and self.s[k] == "\\":
                    k -= 1
                if (j - 1 - k) % 2 == 0:
                    break
                j += 1
            raw = self.s[self.i + 1 : j]
            self.i = j + 1
            return raw
        for word, val in (("true", True), ("false", False), ("null", None)):
            if self.s.startswith(word, self.i):
                self.i += len(word)
                return val
        j = self.i
        while j < len(self.s) and self.s[j] in "+-0123456789.eE":
            j += 1
        if j == self.i:
            raise ValueError(f"unexpected character {c!r}")
        num = JsonNumber(self.s[self.i : j])
        self.i = j
        return num


def parse_unity_json(text: str) -> Any:
    """Parse JSON the way Unity's JSONObject keeps it (raw strings, numbers as JsonNumber).

    (:mod:`json`'s C parser is no faster here: it copies the ~55 kB of inset strings character
    by character, where the raw parser finds their ends with ``str.find``.)
    """
    p = _RawParser(text)
    v = p.value()
    p.ws()
    if p.i != len(p.s):
        raise ValueError("trailing characters after JSON")
    return v


# ---------------------------------------------------------------------- Engine.IO / Socket.IO
def encode_event(name: str, data: Mapping[str, str] | None = None) -> str:
    """A Socket.IO EVENT on namespace ``/`` as Unity's ``Emit``: ``42["name",{...}]``."""
    if data is None:
        return f'42["{name}"]'
    return f'42["{name}",{unity_json(data)}]'


@dataclass
class Packet:
    """A decoded Engine.IO text packet as the Unity client sees it.

    ``kind``: ``"open"`` (EIO 0), ``"close"`` (1), ``"ping"`` (2), ``"pong"`` (3),
    ``"event"`` (Socket.IO 2 on ``/``), ``"ignored"`` (CONNECT 40, DISCONNECT 41, ACKs, errors,
    binary, events on other namespaces, noop, upgrade), ``"invalid"`` (unparseable).
    ``name``/``data`` for events (data: dict or None); ``raw`` the original text.
    """

    kind: str
    raw: str
    name: str | None = None
    data: dict[str, Any] | None = None
    detail: str = ""


def decode_packet(text: str) -> Packet:
    """Decode an Engine.IO text frame (protocol 4; Unity's Decoder + Parser)."""
    if not text:
        return Packet("invalid", text, detail="empty frame")
    t = text[0]
    if t == "0":
        return Packet("open", text)
    if t == "1":
        return Packet("close", text)
    if t == "2":
        return Packet("ping", text)
    if t == "3":
        return Packet("pong", text)
    if t in "56":
        return Packet("ignored", text, detail="upgrade/noop")
    if t != "4":
        return Packet("invalid", text, detail="unknown Engine.IO type")
    body = text[1:]
    if not body:
        return Packet("invalid", text, detail="empty message")
    st = body[0]
    if st != "2":
        names = {"0": "CONNECT", "1": "DISCONNECT", "3": "ACK", "4": "ERROR", "5": "BINARY_EVENT", "6": "BINARY_ACK"}
        return Packet("ignored", text, detail=names.get(st, "unknown Socket.IO type"))
    rest = body[1:]
    if rest.startswith("/"):
        ns, _, rest = rest.partition(",")
        if ns != "/":
            return Packet("ignored", text, detail=f"namespace {ns}")
    i = 0
    while i < len(rest) and rest[i].isdigit():
        i += 1  # ack id: the event is still dispatched (no ack is sent back)
    try:
        arr = parse_unity_json(rest[i:])
    except ValueError as exc:
        return Packet("invalid", text, detail=f"bad JSON: {exc}")
    if not isinstance(arr, list) or not arr or not isinstance(arr[0], str) or isinstance(arr[0], JsonNumber):
        return Packet("invalid", text, detail="event is not [\"name\", ...]")
    data = arr[1] if len(arr) > 1 else None
    if data is not None and not isinstance(data, dict):
        return Packet("invalid", text, name=arr[0], detail="event data is not a JSON object")
    return Packet("event", text, name=arr[0], data=data)


# ---------------------------------------------------------------------- float.Parse
_WHITE = "\t\n\v\f\r "


def parse_float_culture(s: str | None, locale: str = "en-US") -> float:
    """C# ``float.Parse(s)`` (NumberStyles.Float | AllowThousands) in ``locale``.

    Leading/trailing white space, a leading sign, group separators anywhere in the integer part
    after the first digit (so de-DE ``"0.2"`` is 2), one decimal separator, an exponent.
    Raises :class:`UnityHandlerError` for ``None`` (a JSON number's ``.str``), empty or malformed
    strings, ``"nan"``/``"inf"`` and values outside the Single range (OverflowException).
    Deviation: .NET would accept the culture's ``"NaN"``/``"Infinity"`` symbols and feed NaN to
    the physics; those are rejected here too.
    """
    if s is None:
        raise UnityHandlerError("float.Parse(null): ArgumentNullException (value is not a JSON string)")
    group, dec = _culture(locale)
    groups = _GROUP_ALIASES.get(group, (group,))
    t = s.strip(_WHITE)
    i, n = 0, len(t)
    sign = ""
    if i < n and t[i] in "+-":
        sign = "-" if t[i] == "-" else ""
        i += 1
    int_digits, frac_digits = [], []
    seen_dec = False
    while i < n:
        c = t[i]
        if "0" <= c <= "9":
            (frac_digits if seen_dec else int_digits).append(c)
            i += 1
        elif not seen_dec and c == dec:
            seen_dec = True
            i += 1
        elif not seen_dec and int_digits and c in groups:
            i += 1
        else:
            break
    if not int_digits and not frac_digits:
        raise UnityHandlerError(f"float.Parse({s!r}): FormatException")
    exp = ""
    if i < n and t[i] in "eE":
        j = i + 1
        esign = ""
        if j < n and t[j] in "+-":
            esign = t[j]
            j += 1
        k = j
        while k < n and "0" <= t[k] <= "9":
            k += 1
        if k > j:
            exp = "e" + esign + t[j:k]
            i = k
    if i != n:
        raise UnityHandlerError(f"float.Parse({s!r}): FormatException")
    value = float(sign + ("".join(int_digits) or "0") + "." + ("".join(frac_digits) or "0") + exp)
    if abs(value) > 3.4028234663852886e38:
        raise UnityHandlerError(f"float.Parse({s!r}): OverflowException")
    return float(np.float32(value))


# ---------------------------------------------------------------------- command handlers
@dataclass
class Command:
    """A parsed incoming event, as the Unity handler would act on it.

    ``kind``: ``"data"``, ``"manual"``, ``"pickup"``, ``"fixed_turn"`` or ``"ignored"``
    (unknown events such as ``get_samples``: no handler, no reply).
    ``steer``: rover-level steering in deg, + = left/CCW (= received ``steering_angle``);
    ``throttle``, ``brake`` (unitless); ``angle`` deg clockwise (+ = telemetry yaw decreases),
    ``time`` s (0 = at 45 deg/s) for ``fixed_turn``.
    """

    kind: str
    steer: float = 0.0
    throttle: float = 0.0
    brake: float = 0.0
    angle: float = 0.0
    time: float = 0.0

    @property
    def unity_steering_angle(self) -> float:
        """What Unity stores in ``SteeringAngle`` (``= -steering_angle``)."""
        return -self.steer

    @property
    def replies(self) -> bool:
        """Whether Unity answers this event with one telemetry."""
        return self.kind != "ignored"


HANDLED_EVENTS = ("open", "data", "manual", "fixed_turn", "pickup")


def _field(data: Mapping[str, Any] | None, key: str, required: bool) -> str | None:
    if data is None or key not in data:
        if required:
            raise UnityHandlerError(f"missing field {key!r}: NullReferenceException")
        return None
    v = data[key]
    if not isinstance(v, str) or isinstance(v, JsonNumber):
        return None  # JSONObject .str is null for numbers, bools, objects -> float.Parse(null)
    return v


def parse_command(name: str, data: Mapping[str, Any] | None, locale: str = "en-US") -> Command:
    """Imitate the Unity handler for event ``name`` with data ``data`` (a JSON object as parsed
    by :func:`parse_unity_json`, or ``None``).

    Raises :class:`UnityHandlerError` where Unity's handler throws (then no telemetry is sent):
    ``data`` without string ``steering_angle``/``throttle``, a present non-string ``brake``,
    unparseable numbers; ``fixed_turn`` without string ``angle``. Note a plain Python dict with
    float values behaves like JSON numbers (they throw), since Unity needs strings.
    """
    if name == "data":
        st = _field(data, "steering_angle", True)
        th = _field(data, "throttle", True)
        steer = parse_float_culture(st, locale)
        throttle = parse_float_culture(th, locale)
        brake = 0.0
        if data is not None and "brake" in data:
            brake = parse_float_culture(_field(data, "brake", False), locale)
        return Command("data", steer=steer, throttle=throttle, brake=brake)
    if name == "fixed_turn":
        angle = parse_float_culture(_field(data, "angle", True), locale)
        time = 0.0
        if data is not None and "time" in data:
            time = parse_float_culture(_field(data, "time", False), locale)
        return Command("fixed_turn", angle=angle, time=time)
    if name in ("pickup", "manual", "open"):
        return Command(name)
    return Command("ignored")


# ---------------------------------------------------------------------- RFC 6455 framing
WS_CONT, WS_TEXT, WS_BINARY, WS_CLOSE, WS_PING, WS_PONG = 0x0, 0x1, 0x2, 0x8, 0x9, 0xA


def ws_mask(data: bytes, key: bytes) -> bytes:
    """``data`` XOR the repeated 4-byte ``key`` (RFC 6455 5.3), vectorised with NumPy."""
    n = len(data)
    if n < 32:
        return bytes(b ^ key[i & 3] for i, b in enumerate(data))
    words, tail = divmod(n, 4)
    k = np.frombuffer(key, dtype=np.uint32)[0]
    out = (np.frombuffer(data, dtype=np.uint32, count=words) ^ k).tobytes()
    if tail:
        out += bytes(b ^ key[i] for i, b in enumerate(data[4 * words:]))
    return out


def ws_client_frame(payload: bytes, opcode: int = WS_TEXT, mask_key: bytes | None = None) -> bytes:
    """One final (FIN) client frame: masked, as RFC 6455 requires of a client, with a fresh
    random ``mask_key`` unless one is given."""
    if mask_key is None:
        mask_key = os.urandom(4)
    n = len(payload)
    if n < 126:
        head = struct.pack("!BB", 0x80 | opcode, 0x80 | n)
    elif n < 65536:
        head = struct.pack("!BBH", 0x80 | opcode, 0x80 | 126, n)
    else:
        head = struct.pack("!BBQ", 0x80 | opcode, 0x80 | 127, n)
    return head + mask_key + ws_mask(payload, mask_key)


class WsFrameReader:
    """Incremental RFC 6455 frame parser over a byte buffer (what the socket delivered).

    :meth:`feed` appends bytes; :meth:`frame` returns the next complete frame as
    ``(fin, opcode, payload)`` (unmasked if the peer masked it) or None if more bytes are
    needed. Reassembling fragmented messages is left to the caller.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._pos = 0

    def feed(self, data: bytes | bytearray | memoryview) -> None:
        if self._pos and self._pos == len(self._buf):
            self._buf.clear()
            self._pos = 0
        self._buf += data

    def buffered(self) -> int:
        """Bytes received and not yet returned as frames."""
        return len(self._buf) - self._pos

    def frame(self) -> tuple[bool, int, bytes] | None:
        buf, p = self._buf, self._pos
        avail = len(buf) - p
        if avail < 2:
            return None
        b1, b2 = buf[p], buf[p + 1]
        n = b2 & 0x7F
        i = p + 2
        if n == 126:
            if avail < 4:
                return None
            n = (buf[i] << 8) | buf[i + 1]
            i += 2
        elif n == 127:
            if avail < 10:
                return None
            n = struct.unpack_from("!Q", buf, i)[0]
            i += 8
        key = None
        if b2 & 0x80:
            if len(buf) < i + 4:
                return None
            key = bytes(buf[i:i + 4])
            i += 4
        if len(buf) < i + n:
            return None
        with memoryview(buf) as view:
            payload = bytes(view[i:i + n])  # one copy
        self._pos = i + n
        if self._pos > 1 << 20 and self._pos * 2 > len(buf):  # keep the buffer small
            del buf[:self._pos]
            self._pos = 0
        if key is not None:
            payload = ws_mask(payload, key)
        return bool(b1 & 0x80), b1 & 0x0F, payload
