"""ASF/AMC writers: read -> write -> read reproduces every number of every shared file
(1e-12 relative; repr-exact writing makes it bit-exact) and every field of the model."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from musclemotion.acclaim import (
    format_amc,
    format_asf,
    parse_amc,
    parse_asf,
    read_amc,
    read_asf,
    write_amc,
    write_asf,
)
from musclemotion.errors import MusclemotionError
from shared_pairs import amc_pairs, asf_files

RTOL = 1e-12


def _close(a, b, what):
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    assert a.shape == b.shape, what
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=0, equal_nan=True, err_msg=what)


def assert_same_skeleton(a, b):
    assert a.name == b.name and a.version == b.version
    assert a.units == b.units
    assert a.documentation == b.documentation and a.skin == b.skin
    assert a.hierarchy == b.hierarchy
    assert a.root.order == b.root.order and a.root.axis == b.root.axis
    _close(a.root.position, b.root.position, "root position")
    _close(a.root.orientation, b.root.orientation, "root orientation")
    assert a.bone_names == b.bone_names
    np.testing.assert_array_equal(a.parents, b.parents)
    for x, y in zip(a.bones, b.bones, strict=True):
        assert (x.id, x.axis_order, x.dof) == (y.id, y.axis_order, y.dof), x.name
        for field in ("direction", "direction_as_written", "axis", "limits"):
            _close(getattr(x, field), getattr(y, field), f"{x.name} {field}")
        _close(x.length, y.length, f"{x.name} length")
        assert (x.bodymass, x.cofmass) == (y.bodymass, y.cofmass)


def assert_same_motion(a, b):
    assert a.channels == b.channels
    np.testing.assert_array_equal(a.frame_numbers, b.frame_numbers)
    _close(a.values, b.values, "values")
    assert (a.angle_unit, a.bone_order, a.header) == (b.angle_unit, b.bone_order, b.header)
    assert (a.fully_specified, a.force_all_3dof) == (b.fully_specified, b.force_all_3dof)


def test_every_shared_asf_round_trips(asfamc_dir):
    for path in asf_files(asfamc_dir):
        sk = read_asf(path)
        again = parse_asf(format_asf(sk))
        assert_same_skeleton(sk, again)
        # and the text is a fixed point after one pass
        assert format_asf(again) == format_asf(sk)


def test_every_shared_amc_round_trips(asfamc_dir):
    for p in amc_pairs(asfamc_dir):
        sk = read_asf(p.asf)
        m = read_amc(p.amc, sk, allow_nan=p.has_nan)
        again = parse_amc(format_amc(m, sk), sk, allow_nan=p.has_nan)
        assert_same_motion(m, again)
        # bit-exact, not just within tolerance: the writer uses repr
        assert np.array_equal(m.values, again.values, equal_nan=True), p.id


SPEC_LIKE = """\
:version 1.10
:name spec_like
:units
  angle rad
  mass 2.5
  acme_unit 7
:documentation
  line one
    # indented line two
:root
  order rz ry rx tz ty tx
  axis zyx
  position 1.5 2.5 3.5
  orientation 0 0 0.25
:bonedata
  begin
    id 9
    name a
    direction 0 3 4
    length 5
    axis 0.1 0.2 0.30000000000000004 ZXY
    dof tx l rz
    limits (-inf inf) (0.5 4.5) (-0.1 1e-300)
    bodymass 10.0
    cofmass 0.3333333333333333
  end
  begin
    name b
    direction 1 0 0
    length 0
    axis 0 0 0 XYZ
  end
:hierarchy
  begin
    a b
    root a
  end
:skin box.obj
"""


def test_every_field_of_a_spec_like_skeleton(tmp_path: Path):
    sk = parse_asf(SPEC_LIKE)
    out = tmp_path / "s.asf"
    write_asf(sk, out)
    again = read_asf(out)
    assert_same_skeleton(sk, again)
    a = again.bone("a")
    np.testing.assert_array_equal(a.direction_as_written, [0, 3, 4])
    np.testing.assert_array_equal(a.direction, [0, 0.6, 0.8])
    assert a.limits[2, 1] == 1e-300 and a.cofmass == 0.3333333333333333
    assert again.units.extra == (("acme_unit", "7"),)
    assert [p.name for p in tmp_path.iterdir()] == ["s.asf"]  # no temporary left behind


def test_write_amc_file_and_force_3dof(tmp_path: Path, asfamc_dir):
    (p,) = [q for q in amc_pairs(asfamc_dir) if q.has_nan]  # FORCE-ALL-JOINTS-BE-3DOF + nan
    sk = read_asf(p.asf)
    m = read_amc(p.amc, sk, allow_nan=True)
    out = tmp_path / "m.amc"
    write_amc(m, sk, out)
    again = read_amc(out, sk, allow_nan=True)
    assert again.force_all_3dof and again.header == m.header
    assert_same_motion(m, again)
    assert [q.name for q in tmp_path.iterdir()] == ["m.amc"]


def test_selected_frames_and_radians_round_trip(asfamc_dir):
    p = amc_pairs(asfamc_dir)[0]
    sk = read_asf(p.asf)
    m = read_amc(p.amc, sk)
    part = replace(m.select(slice(10, 20)), angle_unit="rad",
                   values=np.deg2rad(m.values[10:20]))
    again = parse_amc(format_amc(part, sk), sk)
    assert again.angle_unit == "rad"
    assert_same_motion(part, again)
    np.testing.assert_array_equal(again.frame_numbers, m.frame_numbers[10:20])


def test_motion_built_in_code_uses_the_default_bone_order():
    sk = parse_asf(SPEC_LIKE)
    chans = (("root", "rz"), ("root", "ry"), ("root", "rx"), ("root", "tz"), ("root", "ty"),
             ("root", "tx"), ("a", "tx"), ("a", "l"), ("a", "rz"))
    from musclemotion.motion import Motion
    values = np.arange(18, dtype=np.float64).reshape(2, 9) / 7
    m = Motion(values=values, channels=chans, frame_numbers=np.array([5, 6]),
               angle_unit="rad")
    again = parse_amc(format_amc(m, sk), sk)
    assert again.channels == chans and again.bone_order == ("root", "a")
    np.testing.assert_array_equal(again.values, values)


def test_failed_write_leaves_nothing(tmp_path: Path):
    sk = parse_asf(SPEC_LIKE)
    from musclemotion.motion import Motion
    m = Motion(values=np.zeros((1, 9)), channels=(("root", "rz"),) * 6 + (("a", "tx"),) * 3,
               frame_numbers=np.array([1]), bone_order=("root",))
    out = tmp_path / "x.amc"
    with pytest.raises(MusclemotionError, match="bone_order"):
        write_amc(m, sk, out)
    assert list(tmp_path.iterdir()) == []
