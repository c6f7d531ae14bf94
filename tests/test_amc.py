"""AMC reader and check_limits: hand-written texts for every header keyword, quirk and
rejection (file, line, message), and every shared AMC compared with a slow per-line
reference reader written from the spec."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from musclemotion.acclaim import check_limits, parse_amc, parse_asf, read_amc, read_asf
from musclemotion.errors import MusclemotionError
from shared_pairs import amc_pairs

ASF = """\
:version 1.10
:name mini
:units
  mass 1.0
  length 1.0
  angle deg
:root
  order TX TY TZ RX RY RZ
  axis XYZ
  position 0 0 0
  orientation 0 0 0
:bonedata
  begin
    name lowerback
    direction 0 1 0
    length 2
    axis 0 0 0 XYZ
    dof rx ry rz
    limits (-20 20) (-30 30) (-40 40)
  end
  begin
    name lhand
    direction 1 0 0
    length 1
    axis 0 0 0 XYZ
    dof rz rx
    limits (-10 10) (-inf inf)
  end
  begin
    name dummy
    direction 1 0 0
    length 1
    axis 0 0 0 XYZ
  end
  begin
    name slider
    direction 0 0 1
    length 1
    axis 0 0 0 XYZ
    dof tx l
    limits (0 1) (0 2)
  end
:hierarchy
  begin
    root lowerback dummy
    lowerback lhand
    dummy slider
  end
"""

AMC = """\
# a comment in the header
#!OML:ASF mini.asf
:FULLY-SPECIFIED
:DEGREES
1
root 1.5 2.5 3.5 10 20 30
lowerback 1 2 3
lhand 4 5
slider 0.5 1.5
2
root 1.6 2.6 3.6 11 21 31
lowerback 1.1 2.1 3.1
lhand 4.1 5.1
slider 0.6 1.6
3
root 1.7 2.7 3.7 12 22 32
lowerback 1.2 2.2 3.2
lhand 4.2 5.2
slider 0.7 1.7
"""


@pytest.fixture(scope="module")
def sk():
    return parse_asf(ASF, source="mini.asf")


def reference_amc(text: str, skeleton) -> tuple[list[int], dict[tuple[str, str], list[float]]]:
    """Slow reader straight from the spec: a frame number alone on a line, then
    ``bone v...`` lines whose values follow the bone's dof line (root: its order line);
    under :FORCE-ALL-JOINTS-BE-3DOF a bone also carries its missing rotations (appended
    in x, y, z order, as mocapPlayer does).  ``#`` lines are comments."""
    dofs = {"root": [t.lower() for t in skeleton.root.order]}
    force = ":FORCE-ALL-JOINTS-BE-3DOF" in text.upper()
    for b in skeleton.bones:
        if b.dof:
            d = list(b.dof)
            if force:
                d += [r for r in ("rx", "ry", "rz") if r not in d]
            dofs[b.name] = d
    frames: list[int] = []
    chan: dict[tuple[str, str], list[float]] = {}
    for line in text.replace("\r\n", "\n").replace("\r", "\n").split("\n"):
        toks = line.split()
        if not toks or toks[0].startswith(("#", ":")):
            continue
        if len(toks) == 1 and toks[0].isdigit():
            frames.append(int(toks[0]))
            continue
        name = toks[0]
        for dof, v in zip(dofs[name], toks[1:], strict=True):
            chan.setdefault((name, dof), []).append(float(v))
    return frames, chan


def assert_matches_reference(motion, text, skeleton):
    frames, chan = reference_amc(text, skeleton)
    np.testing.assert_array_equal(motion.frame_numbers, frames)
    assert motion.frame_numbers.dtype == np.int64
    assert set(motion.channels) == set(chan)
    for c, key in enumerate(motion.channels):
        np.testing.assert_array_equal(motion.values[:, c], chan[key], err_msg=str(key))


def test_basic(sk):
    m = parse_amc(AMC, sk, source="mini.amc", fps=60)
    assert m.source == "mini.amc" and m.fps == 60.0 and m.angle_unit == "deg"
    assert m.fully_specified and not m.force_all_3dof
    assert m.header == (" a comment in the header", "!OML:ASF mini.asf")
    assert m.channels == (("root", "tx"), ("root", "ty"), ("root", "tz"), ("root", "rx"),
                          ("root", "ry"), ("root", "rz"), ("lowerback", "rx"),
                          ("lowerback", "ry"), ("lowerback", "rz"), ("lhand", "rz"),
                          ("lhand", "rx"), ("slider", "tx"), ("slider", "l"))
    assert m.bone_order == ("root", "lowerback", "lhand", "slider")
    np.testing.assert_array_equal(m.values[1], [1.6, 2.6, 3.6, 11, 21, 31, 1.1, 2.1, 3.1,
                                                4.1, 5.1, 0.6, 1.6])
    assert_matches_reference(m, AMC, sk)
    assert m.warnings == ()


def _frames(text: str) -> list[list[str]]:
    body = text.split(":DEGREES\n")[1].strip("\n").split("\n")
    out: list[list[str]] = []
    for ln in body:
        if ln.strip().isdigit():
            out.append([ln])
        else:
            out[-1].append(ln)
    return out


def test_bone_order_within_frames_and_comments_anywhere(sk):
    head = AMC.split("1\nroot")[0]
    frames = _frames(AMC)
    shuffled = []
    for k, fr in enumerate(frames):
        bones = fr[1:]
        bones = bones[k % len(bones):] + bones[:k % len(bones)]  # a different order each frame
        shuffled += [fr[0], "# comment inside a frame", *bones, "  # indented comment", ""]
    text = head + "\n".join(shuffled) + "\n"
    m = parse_amc(text, sk)
    ref = parse_amc(AMC, sk)
    np.testing.assert_array_equal(m.values, ref.values)
    assert m.bone_order == ("root", "lowerback", "lhand", "slider")
    assert parse_amc(text.replace("# comment inside", "#comment inside"), sk).n_frames == 3


def _restyle(text: str, ending: str) -> bytes:
    lines = text.split("\n")
    if ending == "mixed":
        return "".join(ln + ("\r\n" if k % 3 else "\n") for k, ln in enumerate(lines)).encode()
    if ending == "tabs":
        return "\n".join("\t" + ln.replace(" ", "\t \t") + "  " for ln in lines).encode()
    return ending.join(lines).encode()


@pytest.mark.parametrize("ending", ["\r\n", "\r", "mixed", "tabs"])
def test_line_endings_and_whitespace(sk, ending):
    m = parse_amc(_restyle(AMC, ending), sk)
    np.testing.assert_array_equal(m.values, parse_amc(AMC, sk).values)
    bad = _restyle(AMC.replace("lhand 4.1 5.1", "lhand 4.1 5.x"), ending)
    with pytest.raises(MusclemotionError) as info:
        parse_amc(bad, sk)
    assert info.value.line == AMC.split("\n").index("lhand 4.1 5.1") + 1


def test_angle_units(sk):
    assert parse_amc(AMC.replace(":DEGREES", ":RADIANS"), sk).angle_unit == "rad"
    no_unit = AMC.replace(":DEGREES\n", "")
    assert parse_amc(no_unit, sk).angle_unit == "deg"
    sk_rad = parse_asf(ASF.replace("angle deg", "angle rad"))
    assert parse_amc(no_unit, sk_rad).angle_unit == "rad"
    assert parse_amc(AMC, sk_rad).angle_unit == "deg"  # the AMC keyword wins
    m = parse_amc(AMC.replace(":DEGREES", ":degrees"), sk)  # keywords case-insensitive
    assert m.angle_unit == "deg"


def test_gap_warning_and_big_angles(sk):
    text = AMC.replace("\n3\n", "\n7\n").replace("root 1.6 2.6 3.6 11 21 31",
                                                 "root 1.6 2.6 3.6 -725.5 1080.81 361")
    m = parse_amc(text, sk, source="g.amc")
    np.testing.assert_array_equal(m.frame_numbers, [1, 2, 7])
    np.testing.assert_array_equal(m.values[1, 3:6], [-725.5, 1080.81, 361])
    assert len(m.warnings) == 1
    w = m.warnings[0]
    assert "gap" in w.message and "2 -> 7" in w.message
    assert w.file == "g.amc" and w.line == text.split("\n").index("7") + 1


def test_force_all_joints_3dof(sk):
    text = AMC.replace(":DEGREES", ":FORCE-ALL-JOINTS-BE-3DOF\n:DEGREES")
    text = text.replace("lhand 4 5\n", "lhand 4 5 6\n")
    text = text.replace("lhand 4.1 5.1", "lhand 4.1 5.1 6.1")
    text = text.replace("lhand 4.2 5.2", "lhand 4.2 5.2 6.2")
    text = text.replace("slider 0.5 1.5", "slider 0.5 1.5 7 8 9")
    text = text.replace("slider 0.6 1.6", "slider 0.6 1.6 7 8 9")
    text = text.replace("slider 0.7 1.7", "slider 0.7 1.7 7 8 9")
    m = parse_amc(text, sk)
    assert m.force_all_3dof
    assert m.dofs("lhand") == ("rz", "rx", "ry")
    assert m.dofs("slider") == ("tx", "l", "rx", "ry", "rz")
    assert m.dofs("lowerback") == ("rx", "ry", "rz")
    np.testing.assert_array_equal(m.bone_values("lhand")[:, 2], [6, 6.1, 6.2])
    assert_matches_reference(m, text, sk)
    with pytest.raises(MusclemotionError, match="too few values for bone 'lhand'"):
        parse_amc(AMC.replace(":DEGREES", ":FORCE-ALL-JOINTS-BE-3DOF\n:DEGREES"), sk)


# ---------------------------------------------------------------- rejections, with line
def _expect(text: str | bytes, skeleton, line: int | None, *phrases: str, **kw):
    with pytest.raises(MusclemotionError) as info:
        parse_amc(text, skeleton, source="bad.amc", **kw)
    err = info.value
    assert err.file == "bad.amc"
    assert err.line == line, err.one_line()
    for p in phrases:
        assert p in err.message, err.message
    return err


def _line(text: str, exact: str, nth: int = 1) -> int:
    return [k + 1 for k, ln in enumerate(text.split("\n")) if ln == exact][nth - 1]


def test_reject_unknown_bone_and_skip_it(sk):
    text = AMC.replace("lhand 4.1 5.1", "lhand 4.1 5.1\nrwing 1 2 3")
    _expect(text, sk, _line(text, "rwing 1 2 3"), "'rwing'", "not in the skeleton")
    m = parse_amc(text, sk, skip_unknown_bones=True, source="s.amc")
    np.testing.assert_array_equal(m.values, parse_amc(AMC, sk).values)
    assert len(m.warnings) == 1 and "rwing" in m.warnings[0].message
    assert m.warnings[0].line == _line(text, "rwing 1 2 3")
    # a bone without dofs may be listed with no values, but not with values
    assert parse_amc(AMC.replace("lhand 4 5", "lhand 4 5\ndummy"), sk).n_frames == 3
    text = AMC.replace("lhand 4 5", "lhand 4 5\ndummy 1")
    _expect(text, sk, _line(text, "dummy 1"), "'dummy'", "no dof")


def test_reject_missing_and_duplicate_bone(sk):
    text = AMC.replace("lhand 4.1 5.1\n", "")
    _expect(text, sk, _line(text, "2"), "frame 2", "'lhand'")
    text = AMC.replace("lhand 4.1 5.1\n", "lhand 4.1 5.1\nlhand 4.1 5.1\n")
    _expect(text, sk, _line(text, "lhand 4.1 5.1", 2), "'lhand'", "twice", "frame 2")


@pytest.mark.parametrize("old,new,phrase", [
    ("lowerback 1.1 2.1 3.1", "lowerback 1.1 2.1", "too few values for bone 'lowerback'"),
    ("lowerback 1.1 2.1 3.1", "lowerback 1.1 2.1 3.1 4.1", "too many values"),
    ("root 1.7 2.7 3.7 12 22 32", "root 1.7 2.7 3.7 12 22", "too few values for bone 'root'"),
    ("slider 0.6 1.6", "slider 0.6 1,6", "'1,6' is not a number"),
    ("slider 0.6 1.6", "slider 0.6 1_6", "'1_6' is not a number"),
    ("lhand 4.2 5.2", "lhand 4.2 0x10", "'0x10' is not a number"),
    ("lhand 4.2 5.2", "lhand nan 5.2", "NaN"),
    ("lhand 4.2 5.2", "lhand 4.2 inf", "infinite"),
    ("lhand 4.2 5.2", "lhand 4.2 -1e999", "infinite or overflows"),
    ("lhand 4.2 5.2", "lhand 4.2 :DEGREES", "not a number"),
])
def test_reject_values(sk, old, new, phrase):
    text = AMC.replace(old, new)
    _expect(text, sk, _line(text, new), phrase)


def test_allow_nan(sk):
    text = AMC.replace("lhand 4.1 5.1", "lhand nan 5.1")
    m = parse_amc(text, sk, allow_nan=True)
    assert np.isnan(m.values[1, 9]) and np.isnan(m.values).sum() == 1
    text = AMC.replace("lhand 4.1 5.1", "lhand nan inf")
    _expect(text, sk, _line(text, "lhand nan inf"), "infinite", allow_nan=True)


def test_reject_structure(sk):
    text = AMC.replace(":DEGREES\n1\n", ":DEGREES\nroot 1 2 3 4 5 6\n1\n")
    _expect(text, sk, _line(text, "root 1 2 3 4 5 6"), "before the first frame")
    text = AMC.replace("\n3\n", "\n2\n")
    _expect(text, sk, _line(text, "2", 2), "does not increase")
    text = AMC.replace("\n3\n", "\n1\n")
    _expect(text, sk, _line(text, "1", 2), "does not increase")
    text = AMC.split("1\nroot")[0]
    _expect(text, sk, text.count("\n"), "no frames")
    _expect(b"", sk, None, "empty")
    _expect(b":FULLY-SPECIFIED\n1\nroot \x00\x00\xff\x10", sk, 3, "binary")
    text = AMC.replace("\n2\n", "\n2 extra\n")
    _expect(text, sk, _line(text, "2 extra"), "'2'", "alone on its line")
    text = AMC.replace("lhand 4.1 5.1", ":RADIANS")
    _expect(text, sk, _line(text, ":RADIANS"), "keywords belong in the header")
    text = AMC.replace(":DEGREES", ":DEGREES\n:RADIANS")
    _expect(text, sk, _line(text, ":RADIANS"), "both :DEGREES and :RADIANS")


# ---------------------------------------------------------------- the shared files
def test_every_shared_amc(asfamc_dir):
    pairs = amc_pairs(asfamc_dir)
    assert len(pairs) >= 30
    for p in pairs:
        skel = read_asf(p.asf)
        m = read_amc(p.amc, skel, allow_nan=p.has_nan)
        assert m.n_frames == p.frames, p.id
        assert m.source == str(p.amc) and m.fps == 120.0
        text = p.amc.read_bytes().decode("latin-1")
        frames, chan = reference_amc(text, skel)
        np.testing.assert_array_equal(m.frame_numbers, frames)
        assert set(m.channels) == set(chan), p.id
        for c, key in enumerate(m.channels):
            np.testing.assert_array_equal(m.values[:, c], chan[key], err_msg=f"{p.id} {key}")


def test_nan_file_rejected_then_allowed(asfamc_dir):
    (p,) = [q for q in amc_pairs(asfamc_dir) if q.has_nan]
    skel = read_asf(p.asf)
    lines = p.amc.read_text(encoding="latin-1").splitlines()
    first_nan = next(k + 1 for k, ln in enumerate(lines) if "nan" in ln.split())
    with pytest.raises(MusclemotionError) as info:
        read_amc(p.amc, skel)
    assert info.value.line == first_nan and info.value.file == str(p.amc)
    m = read_amc(p.amc, skel, allow_nan=True)
    n_nan_tokens = sum(ln.split().count("nan") for ln in lines)
    assert np.isnan(m.values).sum() == n_nan_tokens > 0


def test_force_3dof_real_file_matches_original_keyframe(asfamc_dir):
    """The re-interpolated 131_04 (written with :FORCE-ALL-JOINTS-BE-3DOF) keeps frame 1 of
    the original: a bone's dof values first, then its missing rotations (zero)."""
    skel = read_asf(asfamc_dir / "cmu-via-Visdoom-mocapPlayer/131-dance.asf")
    orig = read_amc(asfamc_dir / "cmu-via-Visdoom-mocapPlayer/131_04-dance.amc", skel)
    forced = read_amc(asfamc_dir / "cmu-via-shreyabhaumik-CSCI520/131_04-dance-bq-N20.amc",
                      skel, allow_nan=True)
    assert forced.force_all_3dof and not orig.force_all_3dof
    assert forced.dofs("lfoot") == ("rx", "rz", "ry")
    assert forced.dofs("lclavicle") == ("ry", "rz", "rx")
    checked = 0
    for c, key in enumerate(forced.channels):
        v = forced.values[0, c]
        if key in orig.channels:
            assert v == orig.values[0, orig.channels.index(key)], key
            checked += 1
        else:
            assert v == 0.0 or math.isnan(v), key
    assert checked == len(orig.channels)
    assert len(forced.channels) > len(orig.channels)


# ---------------------------------------------------------------- limits
def _slow_limits(skeleton, motion) -> dict[tuple[str, str], tuple[int, float]]:
    """Per frame, per channel: count of values outside the ASF limits and the worst one."""
    out = {}
    for c, (bone, dof) in enumerate(motion.channels):
        if bone == "root":
            continue
        b = skeleton.bone(bone)
        if dof not in b.dof:
            continue
        lo, hi = b.limits[b.dof.index(dof)]
        n, worst, worst_excess = 0, None, 0.0
        for f in range(motion.n_frames):
            v = motion.values[f, c]
            excess = max(lo - v, v - hi)
            if excess > 0:
                n += 1
                if excess > worst_excess:
                    worst, worst_excess = v, excess
        if n:
            out[(bone, dof)] = (n, worst)
    return out


def test_check_limits_mini(sk):
    text = AMC.replace("lowerback 1.1 2.1 3.1", "lowerback 25 2.1 -45").replace(
        "lowerback 1.2 2.2 3.2", "lowerback 21 2.2 3.2").replace("slider 0.7 1.7",
                                                                  "slider 1.5 -1")
    m = parse_amc(text, sk, source="l.amc")
    warns = check_limits(sk, m)
    assert len(warns) == 4  # lowerback rx (2 frames), lowerback rz, slider tx, slider l
    msgs = {w.message.split(":")[0]: w.message for w in warns}
    assert "2 of 3 frames" in msgs["lowerback rx"] and "worst 25 " in msgs["lowerback rx"]
    assert "worst -45 " in msgs["lowerback rz"] and "frame 2" in msgs["lowerback rz"]
    assert "worst 1.5 " in msgs["slider tx"] and "worst -1 " in msgs["slider l"]
    assert all(w.file == "l.amc" for w in warns)
    # the values are kept, not clipped
    assert m.values[1, 6] == 25
    # radians in the AMC against degree limits: 0.4 rad = 22.9 deg > 20
    rad = parse_amc(AMC.replace(":DEGREES", ":RADIANS").replace(
        "lowerback 1 2 3", "lowerback 0.4 0 0").replace("lowerback 1.1 2.1 3.1",
                                                        "lowerback 0.3 0 0").replace(
        "lowerback 1.2 2.2 3.2", "lowerback 0.1 0 0"), sk)
    rad.values[:, 9:] = 0  # only lowerback matters here
    w = [x for x in check_limits(sk, rad) if x.message.startswith("lowerback rx")]
    assert len(w) == 1 and "1 of 3 frames" in w[0].message


def test_check_limits_against_slow_loop(asfamc_dir):
    for p in amc_pairs(asfamc_dir)[:6]:
        skel = read_asf(p.asf)
        m = read_amc(p.amc, skel, allow_nan=p.has_nan)
        ref = _slow_limits(skel, m)
        got = {}
        for w in check_limits(skel, m):
            head, rest = w.message.split(":", 1)
            bone, dof = head.split()
            n = int(rest.split(" of ")[0])
            worst = float(rest.split("(worst ")[1].split()[0])
            got[(bone, dof)] = (n, worst)
        assert set(got) == set(ref), p.id
        for key, (n, worst) in ref.items():
            assert got[key][0] == n
            assert got[key][1] == pytest.approx(worst, rel=1e-5), key  # printed with %g


def test_read_amc_path(tmp_path: Path, sk):
    f = tmp_path / "m.amc"
    f.write_bytes(AMC.encode())
    m = read_amc(f, sk, fps=30)
    assert m.source == str(f) and m.fps == 30.0 and m.n_frames == 3
