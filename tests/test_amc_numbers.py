"""The bulk number conversion of the AMC reader (``_text.decimal_tokens``) against Python's
own ``float()``, bit for bit (so ``-0.0`` and the last ulp count): random and edge-case
tokens, AMC texts with unusual numbers, and every shared AMC file."""

from __future__ import annotations

import re

import numpy as np
import pytest

from musclemotion.acclaim import parse_amc, parse_asf, read_amc, read_asf
from musclemotion.acclaim._text import decimal_tokens
from musclemotion.errors import MusclemotionError
from shared_pairs import amc_pairs

EDGE = ["0", "-0", "+0", "-0.0", "0.", ".0", "-.0", "+.5", "5.", "-162.982", "0.842207",
        "999999999999999", "-999999999999999", "9007199254740993", "123456789012345.6",
        "0.000000000000001", "0.0000000000000001", "1.7976931348623157", "1e22", "1e23",
        "1e-22", "1e-23", "123456789012345e7", "-1.86982e-014", "-8.94531e-016", "1E+05",
        "-.5E+3", "1.e5", "7e0", "7e-0", "1e+-5", "5e", "e5", ".e5", ".", "-", "+", "+-1",
        "1-2", "1..2", "1.2.3", "1e5e5", "1e5.5", "1_0", "inf", "-inf", "nan", "0x10",
        "1,5", "12345678901234567890", "1e1000", "4.9e-324", "2.2250738585072014e-308"]


def _float_or_none(tok: str) -> float | None:
    try:
        return float(tok)
    except ValueError:
        return None


def _check(tokens: list[str], width: int = 16) -> np.ndarray:
    """Run decimal_tokens on the tokens joined by mixed whitespace; every handled token
    must equal float(token) bit for bit.  Returns the handled mask."""
    seps = [" ", "\t", "\n", "\r\n", "  "]
    text = "".join(t + seps[i % len(seps)] for i, t in enumerate(tokens)).encode()
    starts, pos = [], 0
    for i, t in enumerate(tokens):
        starts.append(pos)
        pos += len(t) + len(seps[i % len(seps)])
    values, ok = decimal_tokens(text, np.array(starts), width)
    for t, v, o in zip(tokens, values, ok, strict=True):
        if o:
            ref = _float_or_none(t)
            assert ref is not None, f"{t!r} accepted but float() rejects it"
            assert np.float64(ref).view(np.int64) == np.float64(v).view(np.int64), (t, v, ref)
    return ok


def test_edge_tokens():
    ok = _check(EDGE)
    handled = {t for t, o in zip(EDGE, ok, strict=True) if o}
    # the plain CMU shapes must take the fast path (else the reader is slow, not wrong)
    assert {"-162.982", "0.842207", "-1.86982e-014", "-0", "5.", "+.5", "1e22"} <= handled
    assert not handled & {"1_0", "inf", "nan", "1-2", "5e", ".", "-", "0x10", "1e5e5"}


def test_random_tokens():
    rng = np.random.default_rng(7)
    toks = []
    for _ in range(20000):
        nd = int(rng.integers(1, 18))
        s = "".join(rng.choice(list("0123456789"), nd))
        if rng.random() < 0.8:
            p = int(rng.integers(0, nd + 1))
            s = s[:p] + "." + s[p:]
        s = str(rng.choice(["", "-", "+"])) + s
        if rng.random() < 0.3:
            s += str(rng.choice(["e", "E"])) + str(rng.choice(["", "-", "+"])) + "".join(
                rng.choice(list("0123456789"), int(rng.integers(0, 4))))
        toks.append(s)
    ok = _check(toks, width=24)
    assert ok.mean() > 0.5


_PLAIN = re.compile(r"([+-]?)(\d*)\.?(\d*)(?:[eE]([+-]?\d{1,3}))?")


def _should_take(tok: str, width: int) -> bool:
    """The documented fast-path rule, written independently: plain decimal, shorter than
    the (8-rounded) width, <= 15 mantissa digits, decimal exponent within +-22."""
    m = _PLAIN.fullmatch(tok)
    if not m or len(tok) >= -(-width // 8) * 8:
        return False
    whole, frac, exp = m.group(2), m.group(3), m.group(4)
    digits = whole + frac
    if not digits or len(digits) > 15 or tok.count(".") > 1:
        return False
    e10 = (int(exp) if exp else 0) - len(frac)
    return -22 <= e10 <= 22


def test_which_tokens_take_the_fast_path():
    """Tokens of all lengths, shuffled (so the short ones end early and the long ones are
    read on alone): handled exactly when the documented rule says."""
    rng = np.random.default_rng(11)
    toks = []
    for _ in range(30000):
        nd = int(rng.integers(1, 20))
        s = "".join(rng.choice(list("0123456789"), nd))
        p = int(rng.integers(0, nd + 1))
        s = s[:p] + "." + s[p:] if rng.random() < 0.8 else s
        s = str(rng.choice(["", "-", "+"])) + s
        if rng.random() < 0.2:
            s += "e" + str(rng.choice(["", "-", "+"])) + str(int(rng.integers(0, 40)))
        toks.append(s)
    for width in (8, 16, 24):
        ok = _check(toks, width)
        expect = np.array([_should_take(t, width) for t in toks])
        bad = np.flatnonzero(ok != expect)
        assert len(bad) == 0, [(toks[i], bool(ok[i])) for i in bad[:5]]


def test_end_of_data_and_no_whitespace_after():
    values, ok = decimal_tokens(b"1.5 -2.25", np.array([0, 4]))
    assert ok.all() and values.tolist() == [1.5, -2.25]


SK = parse_asf("""\
:version 1.10
:name n
:units
  length 1.0
  angle deg
:root
  order TX TY TZ RX RY RZ
  axis XYZ
  position 0 0 0
  orientation 0 0 0
:bonedata
  begin
    name a_b
    direction 0 1 0
    length 2
    axis 0 0 0 XYZ
    dof rx ry rz
  end
:hierarchy
  begin
    root a_b
  end
""", source="n.asf")


def _amc(values: list[str]) -> str:
    frames = []
    for f in range(0, len(values), 9):
        v = values[f:f + 9]
        frames.append(f"{f // 9 + 1}\nroot {' '.join(v[:6])}\na_b {' '.join(v[6:])}\n")
    return ":DEGREES\n" + "".join(frames)


def test_unusual_numbers_in_a_file_equal_float():
    vals = ["-0", "1E+05", "+.5", "5.", "0.1000000000000000055511151231257827",
            "-8.94531e-016", "1e-300", "123456789012345678", "-0.8817320000000001",
            "1e22", "1e23", "2.5", "-7", "3.0e+2", "4.9e-324", "12.5", "1.0", "2"]
    m = parse_amc(_amc(vals), SK)
    ref = np.array([float(v) for v in vals]).reshape(2, 9)
    np.testing.assert_array_equal(m.values.view(np.int64), ref.view(np.int64))


@pytest.mark.parametrize("bad", ["1_0", "0x10", "1-2", "5e", "1e5e5"])
def test_bad_numbers_rejected(bad):
    vals = ["1"] * 18
    vals[10] = bad
    with pytest.raises(MusclemotionError, match="is not a number") as ei:
        parse_amc(_amc(vals), SK, source="x.amc")
    assert ei.value.line == 6 and bad in str(ei.value)  # frame 2, root line


def test_every_shared_amc_bit_exact(asfamc_dir):
    """Every value of every shared AMC equals float() of its token, bit for bit
    (reference: the tokens of each bone line in file order, frame after frame)."""
    pairs = amc_pairs(asfamc_dir)
    assert len(pairs) >= 30
    for p in pairs:
        skel = read_asf(p.asf)
        m = read_amc(p.amc, skel, allow_nan=p.has_nan)
        col = {}
        for c, (bone, _) in enumerate(m.channels):
            col.setdefault(bone, []).append(c)
        lower = {b.lower(): b for b in col}
        ref = np.full(m.values.shape, np.nan)
        f = -1
        text = p.amc.read_bytes().decode("latin-1").replace("\r\n", "\n").replace("\r", "\n")
        for line in text.split("\n"):
            toks = line.split()
            if not toks or toks[0].startswith(("#", ":")):
                continue
            if len(toks) == 1 and toks[0].isdigit():
                f += 1
                continue
            bone = lower.get(toks[0].lower())
            if f >= 0 and bone is not None:
                ref[f, col[bone]] = [float(t) for t in toks[1:]]
        got, want = m.values.view(np.int64), ref.view(np.int64)
        same = (got == want) | (np.isnan(m.values) & np.isnan(ref))
        assert same.all(), (p.id, np.argwhere(~same)[:3])
