"""ASF reader: every spec feature and real-file quirk on hand-written texts, every rejection
with its file and line, and every shared ASF checked against an independent naive reading."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from musclemotion.acclaim import parse_asf, read_asf
from musclemotion.errors import MusclemotionError
from shared_pairs import PAIRS, amc_pairs, asf_files

# A skeleton using most of the spec: mixed-case keywords, units in odd order with mass
# missing, documentation with a '#' and blank line, root order permuted and axis ZYX,
# parentheses and commas, limits over several lines with inf, bodymass/cofmass, a vendor
# keyword, hierarchy children before parents, a skin section.
SPEC = """\
# comment line at the top
:VERSION 1.10
:Name test_skeleton
:units
  angle rad
  length 2.54
  vendor_unit 7
:documentation
  Free text, kept verbatim.
    # even this line, and the blank one below

:root
  Order rz ry rx tz ty tx
  axis zyx
  position 1.5, 2.5, 3.5
  orientation (0 0 0.25)
:bonedata
  BEGIN
    id 7
    name h_waist
    direction 0.0 1.0 0.0
    length 3.0
    axis 0.0 1.5707963 0.0 zyx
    DOF tx ty tz rx ry rz l
    limits (-inf inf)
           (-inf inf)
           (-inf inf) (-3, 3)
           (0 3.14)
           (-1.5 1.5)
           (0.5 4.5)
    bodymass 10.0
    cofmass 1.0 end
    acme_stiffness 12 13
  END
  begin
    id 3
    name h_torso
    direction 0 2 0
    length 2.5
    axis 0 0 0 XYZ
    dof rx
    limits (-2.0 1.0)
  end
  begin
    name h_head
    direction 0 1 0
    length 0
    axis 0 0 0 yxz
  end
:hierarchy
  begin
    h_torso h_head
    root h_waist
    h_waist h_torso
  end
:skin box.obj
      hi_res.obj
:acme_vendor stuff
  ignored 1 2 3
"""


def test_spec_features():
    sk = parse_asf(SPEC, source="spec.asf")
    assert sk.source == "spec.asf"
    assert sk.version == "1.10" and sk.name == "test_skeleton"
    assert sk.units.angle == "rad" and sk.units.length == 2.54 and sk.units.mass == 1.0
    assert sk.units.extra == (("vendor_unit", "7"),)
    assert sk.documentation == ("  Free text, kept verbatim.\n"
                                "    # even this line, and the blank one below\n")
    assert sk.root.order == ("RZ", "RY", "RX", "TZ", "TY", "TX")
    assert sk.root.axis == "ZYX"
    np.testing.assert_array_equal(sk.root.position, [1.5, 2.5, 3.5])
    np.testing.assert_array_equal(sk.root.orientation, [0, 0, 0.25])
    assert sk.bone_names == ("h_waist", "h_torso", "h_head")
    assert sk.parents.tolist() == [-1, 0, 1]
    w = sk.bone("h_waist")
    assert w.id == 7 and w.length == 3.0 and w.axis_order == "ZYX"
    np.testing.assert_array_equal(w.axis, [0.0, 1.5707963, 0.0])
    assert w.dof == ("tx", "ty", "tz", "rx", "ry", "rz", "l")
    np.testing.assert_array_equal(w.limits, [[-np.inf, np.inf]] * 3 + [
        [-3, 3], [0, 3.14], [-1.5, 1.5], [0.5, 4.5]])
    assert w.bodymass == 10.0 and w.cofmass == 1.0
    assert w.line == _line_of(SPEC, "BEGIN")
    t = sk.bone("h_torso")
    np.testing.assert_array_equal(t.direction, [0, 1, 0])  # normalised
    np.testing.assert_array_equal(t.direction_as_written, [0, 2, 0])
    assert t.length == 2.5 and t.id == 3  # ids need not be contiguous or ordered
    h = sk.bone("h_head")
    assert h.length == 0 and h.dof == () and h.limits.shape == (0, 2) and h.id is None
    assert h.axis_order == "YXZ"
    assert sk.hierarchy == (("h_torso", ("h_head",)), ("root", ("h_waist",)),
                            ("h_waist", ("h_torso",)))
    assert sk.skin == ("box.obj", "hi_res.obj")


def test_units_default_and_dof_default_limits():
    text = SPEC.replace(":units\n  angle rad\n  length 2.54\n  vendor_unit 7\n", "")
    text = text.replace("    limits (-2.0 1.0)\n", "")
    sk = parse_asf(text)
    assert (sk.units.mass, sk.units.length, sk.units.angle) == (1.0, 1.0, "deg")
    np.testing.assert_array_equal(sk.bone("h_torso").limits, [[-np.inf, np.inf]])


@pytest.mark.parametrize("ending", ["\n", "\r\n", "\r", "mixed"])
def test_line_endings_tabs_trailing_spaces(ending):
    lines = SPEC.split("\n")
    if ending == "mixed":
        text = "".join(ln + ("\r\n" if k % 2 else "\n") for k, ln in enumerate(lines))
    else:
        text = ending.join(lines)
    text = text.replace("    name h_torso", "\tname\th_torso\t \t")
    sk = parse_asf(text.encode("ascii"))
    ref = parse_asf(SPEC)
    assert sk.bone_names == ref.bone_names
    assert sk.documentation.replace("\r", "") == ref.documentation
    for a, b in zip(sk.bones, ref.bones, strict=True):
        np.testing.assert_array_equal(a.limits, b.limits)
        assert a.line == b.line  # line numbers unaffected by the ending style


def test_latin1_comment_and_exponents():
    text = SPEC.replace("# comment line at the top", "# f\xfcr Bonn \xe9t\xe9")
    text = text.replace("direction 0 1 0\n    length 0", "direction 1.53505e-011 -4.22157e-011 1"
                        "\n    length 0.45e+001")
    sk = parse_asf(text.encode("latin-1"))
    h = sk.bone("h_head")
    assert h.length == 4.5
    np.testing.assert_array_equal(h.direction_as_written, [1.53505e-11, -4.22157e-11, 1.0])


def test_non_unit_direction_is_normalised_length_kept():
    text = SPEC.replace("direction 0.0 1.0 0.0", "direction -18.5 116.2 -38.8")
    w = parse_asf(text).bone("h_waist")
    raw = np.array([-18.5, 116.2, -38.8])
    np.testing.assert_allclose(w.direction, raw / np.sqrt((raw ** 2).sum()), rtol=0, atol=1e-15)
    assert w.length == 3.0
    np.testing.assert_array_equal(w.direction_as_written, raw)


def test_breadth_first_order_any_hierarchy_line_order():
    bones = "".join(f"  begin\n    name {n}\n    direction 1 0 0\n    length 1\n"
                    f"    axis 0 0 0 XYZ\n  end\n" for n in "abcdefg")
    # tree: root -> a, b ; a -> c, d ; b -> e ; d -> f ; e -> g  (lines shuffled)
    hier = "  begin\n    d f\n    e g\n    a c d\n    root a b\n    b e\n  end\n"
    sk = parse_asf(":bonedata\n" + bones + ":hierarchy\n" + hier)
    # independent BFS over the same tree
    kids = {"root": ["a", "b"], "a": ["c", "d"], "b": ["e"], "d": ["f"], "e": ["g"]}
    order, queue = [], ["root"]
    while queue:
        n = queue.pop(0)
        for k in kids.get(n, []):
            order.append(k)
            queue.append(k)
    assert sk.bone_names == tuple(order)
    for i, p in enumerate(sk.parents):
        parent = "root" if p < 0 else sk.bone_names[p]
        assert sk.bone_names[i] in kids[parent]
        assert p < i


# ---------------------------------------------------------------- rejections, with line
def _line_of(text: str, needle: str, nth: int = 1) -> int:
    lines = text.split("\n")
    hits = [k + 1 for k, ln in enumerate(lines) if needle.strip().lower() in ln.lower()]
    return hits[nth - 1]


def _expect(text: str | bytes, line: int | None, *phrases: str) -> MusclemotionError:
    with pytest.raises(MusclemotionError) as info:
        parse_asf(text, source="bad.asf")
    err = info.value
    assert err.file == "bad.asf"
    assert err.line == line, err.one_line()
    for p in phrases:
        assert p in err.message, err.message
    return err


def test_reject_bone_never_closed():
    text = SPEC.replace("    limits (-2.0 1.0)\n  end\n", "    limits (-2.0 1.0)\n")
    _expect(text, _line_of(text, "begin", 2), "h_torso", "never closed")
    text = SPEC.split(":hierarchy")[0].rsplit("  end", 1)[0]
    _expect(text, _line_of(text, "begin", 3), "h_head", "never closed", "end of file")


def test_reject_hierarchy_undefined_bone():
    text = SPEC.replace("h_torso h_head", "h_torso h_neck")
    _expect(text, _line_of(text, "h_torso h_neck"), "'h_neck'", "no bone")


def test_reject_two_parents_and_cycles():
    text = SPEC.replace("    root h_waist\n", "    root h_waist h_head\n")
    _expect(text, _line_of(text, "root h_waist h_head"), "h_head", "two parents")
    # h_torso -> h_head -> h_torso, unreachable from the root
    text = SPEC.replace("    root h_waist\n    h_waist h_torso\n",
                        "    root h_waist\n    h_head h_torso\n")
    _expect(text, _line_of(text, "h_head h_torso"), "h_torso", "cycle")
    text = SPEC.replace("h_torso h_head", "h_torso h_head root")
    _expect(text, _line_of(text, "h_torso h_head root"), "root", "cycle")


def test_reject_duplicate_bone_name():
    text = SPEC.replace("name h_head", "name h_torso")
    _expect(text, _line_of(text, "name h_torso", 2), "duplicate", "h_torso")


@pytest.mark.parametrize("old,new,phrase", [
    ("length 2.5\n", "length 2.5x\n", "'2.5x' is not a number"),
    ("length 2.5\n", "length nan\n", "not a finite number"),
    ("limits (-2.0 1.0)", "limits (-l80 180)", "'-l80' is not a number"),
    ("           (0.5 4.5)", "           (0.5 four)", "'four' is not a number"),
    ("id 3", "id three", "not an integer"),
    ("position 1.5, 2.5, 3.5", "position 1.5 2.5 x", "'x' is not a number"),
])
def test_reject_non_number(old, new, phrase):
    text = SPEC.replace(old, new)
    _expect(text, _line_of(text, new.strip()), phrase)


def test_reject_unknown_dof_and_axis_order():
    text = SPEC.replace("    dof rx\n", "    dof rx rq\n")
    _expect(text, _line_of(text, "dof rx rq"), "unknown channel 'rq'")
    text = SPEC.replace("axis 0 0 0 XYZ", "axis 0 0 0 XYW")
    _expect(text, _line_of(text, "XYW"), "unknown axis order 'XYW'")
    text = SPEC.replace("  axis zyx\n", "  axis zzy\n")
    _expect(text, _line_of(text, "axis zzy"), "unknown axis order")
    text = SPEC.replace("Order rz ry rx tz ty tx", "Order rz ry rx tz ty tw")
    _expect(text, _line_of(text, "tw"), "unknown channel 'tw'")
    text = SPEC.replace("    dof rx\n", "    dof rx rx\n")
    _expect(text, _line_of(text, "dof rx rx"), "twice")


@pytest.mark.parametrize("old,new,phrase", [
    ("direction 0 2 0", "direction 0 2", "needs 3 numbers, found 2"),
    ("direction 0 2 0", "direction 0 2 0 1", "needs 3 numbers, found 4"),
    ("axis 0 0 0 XYZ", "axis 0 0 XYZ", "3 angles and an order"),
    ("position 1.5, 2.5, 3.5", "position 1.5 2.5", "needs 3 numbers"),
    ("length 2.5\n", "length 2.5 3\n", "needs 1 number, found 2"),
])
def test_reject_wrong_count(old, new, phrase):
    text = SPEC.replace(old, new)
    _expect(text, _line_of(text, new), phrase)


def test_reject_limits_count():
    text = SPEC.replace("limits (-2.0 1.0)", "limits (-2.0 1.0) (3 4)")
    _expect(text, _line_of(text, "limits (-2.0 1.0) (3 4)"), "limits need 2 numbers")


def test_reject_missing_bonedata_empty_binary():
    text = SPEC.split(":bonedata")[0]
    _expect(text, text.count("\n") + 1, "no :bonedata")
    _expect(b"", None, "empty")
    _expect(b"  \n\n", 1, "empty")
    _expect(b":version 1.10\n:name x\n\x00\x01\x02\x89PNG", 3, "binary")


def test_reject_no_hierarchy_entry():
    text = SPEC.replace("    h_torso h_head\n", "")
    _expect(text, _line_of(text, "begin", 3), "h_head", "not in :hierarchy")


# ---------------------------------------------------------------- the shared files
def _naive_bones(path: Path) -> dict[str, tuple[list[float], float, list[str]]]:
    """Independent reading of a well-formed ASF: name -> (direction, length, dof) from
    regular expressions over the raw text."""
    text = path.read_bytes().decode("latin-1")
    out = {}
    for block in re.findall(r"(?ms)^\s*begin\s*$(.*?)^\s*end\s*$", text.split(":hierarchy")[0]):
        name = re.search(r"(?m)^\s*name\s+(\S+)", block).group(1)
        d = [float(x) for x in re.search(r"(?m)^\s*direction\s+(.*)$", block).group(1).split()]
        length = float(re.search(r"(?m)^\s*length\s+(\S+)", block).group(1))
        m = re.search(r"(?m)^\s*dof\s+(.*)$", block)
        out[name] = (d, length, m.group(1).split() if m else [])
    return out


def test_every_shared_asf(asfamc_dir):
    files = asf_files(asfamc_dir)
    assert len(files) >= 20
    for path in files:
        sk = read_asf(path)
        assert sk.source == str(path)
        ref = _naive_bones(path)
        assert set(sk.bone_names) == set(ref), path
        for b in sk.bones:
            d, length, dof = ref[b.name]
            np.testing.assert_array_equal(b.direction_as_written, d)
            assert b.length == length and list(b.dof) == dof
            n = np.linalg.norm(d)
            np.testing.assert_allclose(b.direction, np.array(d) / n if n else d, atol=1e-15)
        # parents precede children, and every parent relation is a hierarchy line
        lines = {(p, c) for p, cs in sk.hierarchy for c in cs}
        for i, p in enumerate(sk.parents):
            assert p < i
            assert (("root" if p < 0 else sk.bone_names[p]), sk.bone_names[i]) in lines


def test_cmu_skeletons_have_the_31_joints(asfamc_dir):
    for amc, asf in PAIRS.items():
        if amc.startswith("cmu-"):
            sk = read_asf(asfamc_dir / asf)
            assert len(sk.joint_names) == 31 and sk.units.length == 0.45, asf


def test_nonstandard_direction_file(asfamc_dir):
    sk = read_asf(asfamc_dir / "nonstd-via-UomoCaffeLatte-PyAsfAmc/test.asf")
    head = sk.bone("Head")
    raw = np.array([-18.5, 116.2, -38.8])
    assert head.length == 123.9
    np.testing.assert_array_equal(head.direction_as_written, raw)
    np.testing.assert_allclose(np.linalg.norm(head.direction), 1.0, rtol=1e-15)
    # here the written length equals the vector's norm (to the 4 digits written)
    assert abs(np.linalg.norm(raw) - 123.9) < 0.05


def test_pairing_table_agrees_with_fk_helper(asfamc_dir):
    """tests/shared_pairs.py and tests/kin_reference.shared_pairs pair the same files."""
    kin = pytest.importorskip("kin_reference")
    mine = {(p.asf, p.amc) for p in amc_pairs(asfamc_dir)}
    assert mine == set(kin.shared_pairs(asfamc_dir))
