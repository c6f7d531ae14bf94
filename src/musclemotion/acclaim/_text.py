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
    if not data or data.isspace():  # (no stripped copy of the whole file)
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



#: exact powers of ten as doubles (10**k is exact in float64 up to k = 22)
_POW10 = 10.0 ** np.arange(23)
_SIGN = np.array([1.0, -1.0])
_SIGN_INT = np.array([1, -1], dtype=np.int32)


def token_columns(data: bytes, starts: np.ndarray, width: int) -> np.ndarray:
    """``[width, len(starts)]`` uint8: column ``j`` holds the ``width`` bytes of ``data``
    from offset ``starts[j]`` on (``\\0`` past the end), gathered 8 bytes at a time.
    ``data`` may already end with ``8 * ceil(width / 8) + 8`` zero bytes (then it is not
    copied).

    ``width`` is rounded up to a multiple of 8.  The bytes after a token's end (the next
    tokens) are left in: mask them with the first byte <= 32.
    """
    n_words = max(1, -(-width // 8))
    pad = bytes(8 * n_words + 8)
    # a caller gathering often pads once (the padding zeros end every token)
    padded = data if data.endswith(pad) else data + pad
    # every byte offset as the start of an (unaligned) 8-byte word: one 1-D gather per word
    words = np.ndarray(shape=(len(padded) - 7,), dtype=np.uint64, buffer=padded,
                       strides=(1,))
    starts = np.asarray(starts, dtype=np.intp)
    gathered = np.empty((n_words, len(starts)), dtype=np.uint64)
    for w in range(n_words):
        gathered[w] = words[starts + 8 * w if w else starts]
    # [words, tokens, 8 bytes] -> [words, 8 bytes, tokens] = [width, tokens]
    cols = gathered.view(np.uint8).reshape(n_words, len(starts), 8).transpose(0, 2, 1)
    return np.ascontiguousarray(cols).reshape(8 * n_words, len(starts))


def _mantissa64(mat: np.ndarray) -> np.ndarray:
    """The mantissa digits (those before any ``e``) of the tokens in the columns of
    ``mat`` (as :func:`token_columns` gives) as int64, by Horner's rule."""
    n = mat.shape[1]
    past = np.zeros(n, dtype=bool)
    seen_e = np.zeros(n, dtype=bool)
    mant = np.zeros(n, dtype=np.int64)
    for b in mat:
        past |= b <= 32
        digit = ((b - 48) < 10) & ~past & ~seen_e
        mant = np.where(digit, mant * 10 + (b - 48), mant)
        seen_e |= (b | 32) == 101
    return mant


def decimal_tokens(data: bytes, starts: np.ndarray, width: int = 16
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Convert the plain decimal tokens starting at byte offsets ``starts`` of ``data``,
    all at once, exactly as ``float()`` would.

    A token (ended by a byte <= 32 or the end of ``data``) is handled when it reads
    ``[+-]digits[.digits][(e|E)[+-]digits]`` (the digits on one side of the point may be
    missing, not both), is shorter than ``width`` bytes (rounded up to a multiple of 8), has
    at most 15 mantissa digits and at most 3 exponent digits, and its decimal exponent
    ``E`` (the exponent minus the digits after the point) is within +-22.  Then the mantissa
    digits form an integer ``m < 2**53`` and ``m * 10**E`` (``E >= 0``) or ``m / 10**-E``
    is one correctly rounded IEEE operation on two exact doubles, i.e. the double nearest
    to the decimal, which is what ``float()`` returns (Clinger's fast path); ``-`` negates
    (``-0`` gives ``-0.0``).

    Returns ``(values, ok)``: float64 values (0.0 where not handled) and the bool mask of
    handled tokens; the caller converts the others (``inf``/``nan``, long numbers, bad
    tokens) another way.  Vectorised over tokens; the only loop is over the ``width`` byte
    positions.
    """
    mat = token_columns(data, starts, width)  # [W, N]
    n = mat.shape[1]
    neg = mat[0] == 45  # '-'
    full = [np.zeros(n, dtype=bool),  # past: at or after the token's end
            np.ones(n, dtype=bool),  # legal
            np.zeros(n, dtype=bool),  # seen_dot
            np.zeros(n, dtype=bool),  # seen_e
            np.zeros(n, dtype=bool),  # prev_e: the previous byte was the 'e'
            np.zeros(n, dtype=bool),  # exp_neg
            np.zeros(n, dtype=np.uint8),  # n_dot
            np.zeros(n, dtype=np.uint8),  # n_e
            np.zeros(n, dtype=np.uint8),  # n_dig: mantissa digits
            np.zeros(n, dtype=np.uint8),  # n_frac: mantissa digits after the point
            np.zeros(n, dtype=np.uint8),  # n_edig: exponent digits
            np.zeros(n, dtype=np.int32),  # expo
            np.zeros(n, dtype=np.int32)]  # mant: exact up to 9 digits; longer redone below
    state = full
    cols = None  # the columns still being read, once the finished ones are dropped
    any_e = False
    # one pass over the W byte rows (not over tokens); digits by Horner's rule.  Only
    # plain (unmasked) ufuncs: a digit multiplies by 10 and adds itself, any other byte
    # multiplies by 1 and adds 0, so a finished token (its bytes zeroed) no longer
    # changes; when few tokens are left, the rest of the loop runs on those alone.
    for c in range(mat.shape[0]):
        (past, legal, seen_dot, seen_e, prev_e, exp_neg, n_dot, n_e, n_dig, n_frac, n_edig,
         expo, mant) = state
        b = mat[c] if cols is None else mat[c, cols]
        past |= b <= 32
        alive = len(past) - np.count_nonzero(past)
        if alive == 0:
            break
        if 8 * alive < len(past):  # drop the finished tokens from the state
            if cols is not None:  # (their last state back into the full arrays)
                for a_full, a in zip(full, state, strict=True):
                    a_full[cols] = a
            keep = np.flatnonzero(~past)
            cols = keep if cols is None else cols[keep]
            state = [a[keep] for a in state]
            (past, legal, seen_dot, seen_e, prev_e, exp_neg, n_dot, n_e, n_dig, n_frac,
             n_edig, expo, mant) = state
            b = b[keep]
        b *= ~past
        val = b - 48  # uint8 wrap-around: '0'..'9' -> 0..9, all else >= 10
        digit = val < 10
        dot = b == 46
        is_e = (b | 32) == 101  # 'e' or 'E'
        signed = (b == 45) | (b == 43)
        legal &= digit | dot | is_e | signed | (b == 0)
        if c:  # a sign only first or right after the 'e'
            legal &= ~signed | prev_e
        n_dot += dot.view(np.uint8)
        seen_dot |= dot
        if any_e:
            legal &= ~(dot & seen_e)
            exp_neg |= prev_e & (b == 45)
            m_dig = (digit & ~seen_e).view(np.uint8)
            e_dig = (digit & seen_e).view(np.uint8)
            n_edig += e_dig
            expo *= 1 + 9 * e_dig
            expo += val * e_dig
        else:
            m_dig = digit.view(np.uint8)
        n_dig += m_dig
        n_frac += m_dig & seen_dot.view(np.uint8)
        mant *= 1 + 9 * m_dig
        mant += val * m_dig
        if is_e.any():
            any_e = True
            n_e += is_e.view(np.uint8)
            seen_e |= is_e
        prev_e[...] = is_e
    if cols is not None:  # the last state of the tokens read to the end
        for a_full, a in zip(full, state, strict=True):
            a_full[cols] = a
    (past, legal, seen_dot, seen_e, prev_e, exp_neg, n_dot, n_e, n_dig, n_frac, n_edig,
     expo, mant) = full
    illegal = ~legal
    mant = mant.astype(np.int64)
    long = np.flatnonzero(legal & (n_dig > 9) & (n_dig <= 15))
    if len(long):
        mant[long] = _mantissa64(mat[:, long])
    # complete, legal, one point at most, one 'e' at most with digits on both sides
    ok = (past & ~illegal & (n_dig > 0) & (n_dig <= 15) & (n_dot <= 1) & (n_e <= 1)
          & (seen_e == (n_edig > 0)) & (n_edig <= 3))
    expo *= _SIGN_INT[exp_neg.view(np.uint8)]
    e10 = expo - n_frac  # value = mant * 10**e10
    ok &= (e10 >= -22) & (e10 <= 22)
    all_ok = bool(ok.all())
    if not all_ok:
        e10[~ok] = 0
    m = mant.astype(np.float64)
    up = e10 > 0
    values = m / _POW10[-np.minimum(e10, 0)]
    if up.any():
        values[up] = m[up] * _POW10[e10[up]]
    values *= _SIGN[neg.view(np.uint8)]
    if not all_ok:
        values[~ok] = 0.0
    return values, ok
