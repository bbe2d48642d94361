"""Cheap checks that run before a telemetry field is parsed or decoded.

A hostile or corrupted frame must cost no more than a normal one: every
field's size is checked before it is parsed, an image's dimensions are read
from its JPEG/PNG header before anything is decoded (so a small file that
claims 30000x30000 pixels never allocates gigabytes), and values quoted in
log messages are shortened without walking a huge or deeply nested value.

Nothing here changes how a valid frame is parsed.
"""
from __future__ import annotations

import reprlib
import struct

#: The longest base64 image accepted. The simulator sends a 320x160 JPEG at
#: quality 75 (10-20 kB, under 30 kB base64); even an uncompressed 320x160
#: PNG is about 205 kB in base64.
MAX_IMAGE_CHARS = 1 << 20
#: The longest value of any other field: a number is ~10 characters, the
#: sample lists ~10 per sample ("104.56;"), so this leaves room for
#: ~1500 samples.
MAX_FIELD_CHARS = 16 << 10

#: The largest |x| or |y| of a position, in metres. The world is 200 m
#: square; a position 10 km away is corrupt, and 1e308 would overflow the
#: world-map arithmetic (and mark the map's edge cells).
MAX_COORDINATE = 1e4

_short = reprlib.Repr()
_short.maxstring = 60
_short.maxother = 60
_short.maxlevel = 3
_short.maxlist = _short.maxdict = _short.maxtuple = 6


def short_repr(value: object) -> str:
    """An ASCII repr of at most ~60 characters, cheap for huge or nested values."""
    try:
        text = _short.repr(value)
    except Exception:  # a value whose repr fails is reported by its type
        text = f"<{type(value).__name__}>"
    return text.encode("ascii", "backslashreplace").decode("ascii")[:80]


def check_field_size(key: str, value: object) -> None:
    """Raise ValueError for a field value too long to be a real one.

    Only strings are measured; other types are rejected later by the
    field's own parser ("expected a string").
    """
    limit = MAX_IMAGE_CHARS if key == "image" else MAX_FIELD_CHARS
    if isinstance(value, str) and len(value) > limit:
        raise ValueError(f"{len(value)} characters, more than the {limit} accepted")


def check_coordinates(xy) -> None:
    """Raise ValueError for a position coordinate beyond ``MAX_COORDINATE``."""
    if any(abs(v) > MAX_COORDINATE for v in xy):
        raise ValueError(f"a coordinate beyond +-{MAX_COORDINATE:g} m")


# JPEG start-of-frame markers (baseline, extended, progressive, lossless,
# arithmetic): the frame header with the image's height and width.
_SOF_MARKERS = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7,
                          0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def image_dimensions(raw: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's SOF or a PNG's IHDR header, without decoding.

    Returns None when the bytes are neither a JPEG with a frame header nor a
    PNG. Walks the JPEG marker segments (each has a 2-byte length) up to the
    first SOF, so it reads a few hundred bytes of a normal file.
    """
    if raw.startswith(_PNG_SIGNATURE):
        if len(raw) < 24 or raw[12:16] != b"IHDR":
            return None
        width, height = struct.unpack(">II", raw[16:24])
        return width, height
    if not raw.startswith(b"\xff\xd8"):
        return None
    i, n = 2, len(raw)
    while i + 4 <= n:
        if raw[i] != 0xFF:
            return None
        marker = raw[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # standalone markers
            i += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image / start of scan before any SOF
            return None
        (length,) = struct.unpack(">H", raw[i + 2:i + 4])
        if length < 2:
            return None
        if marker in _SOF_MARKERS:
            if i + 9 > n:
                return None
            height, width = struct.unpack(">HH", raw[i + 5:i + 9])
            return width, height
        i += 2 + length
    return None
