"""Byte-level helpers shared by the ASF and AMC readers: binary detection, decoding,
line-ending normalisation and exact number formatting."""

from __future__ import annotations

import math

import numpy as np

from ..errors import MusclemotionError

#: bytes that may not appear in a text file: C0 controls other than TAB LF VT FF CR, and
#: DEL.  (0x80-0xFF are allowed: Latin-1 / UTF-8 in comments.)
_BINARY_BYTES = bytes([*range(9), *range(14, 32), 127])


def as_bytes(data: bytes | bytearray | memoryview | str) -> bytes:
    """The input as bytes (a ``str`` is UTF-8 encoded, lone surrogates kept)."""
    if isinstance(data, str):
        return data.encode("utf-8", "surrogateescape")
    return bytes(data)


def check_text(data: bytes, source: str) -> None:
    """Raise :class:`MusclemotionError` for an empty or binary input.

    Binary = any byte outside :data:`_TEXT_BYTE`; the error names the line of the first one.
    """
    if not data.strip():
        raise MusclemotionError("empty file", file=source, line=1 if data else None)
    if len(data.translate(None, _BINARY_BYTES)) != len(data):  # C speed, no copy kept
        arr = np.frombuffer(data, dtype=np.uint8)
        bad = np.isin(arr, np.frombuffer(_BINARY_BYTES, dtype=np.uint8))
        pos = int(np.argmax(bad))
        line = data.count(b"\n", 0, pos) + 1
        raise MusclemotionError(
            f"binary data (byte 0x{arr[pos]:02x} at offset {pos}): not an Acclaim text file",
            file=source, line=line)


def normalise_newlines(data: bytes) -> bytes:
    """CRLF and lone CR -> LF (line numbers then count LFs)."""
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    return data


def has_lone_cr(data: bytes) -> bool:
    """True if some CR is not followed by LF (old Mac line endings)."""
    n_cr = data.count(b"\r")
    return n_cr > 0 and n_cr != data.count(b"\r\n")


def decode(data: bytes) -> str:
    """UTF-8 if valid, else Latin-1 (every byte decodes; HDM05 comments are Latin-1)."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def fmt(x: float) -> str:
    """A float written so that reading it back gives the identical double (``repr``)."""
    x = float(x)
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)
