"""Positions export (.npz, .csv): read back and compared with forward kinematics."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from musclemotion.errors import MusclemotionError
from musclemotion.export.positions import write_csv, write_npz
from musclemotion.kinematics import forward_kinematics
from musclemotion.skeleton import Skeleton, Units
from test_kinematics import random_motion, random_skeleton


@pytest.fixture()
def posed():
    rng = np.random.default_rng(0)
    sk = random_skeleton(rng, n_bones=7)
    sk = Skeleton(sk.name, sk.bones, sk.parents, root=sk.root, units=Units(length=0.45))
    mo = random_motion(rng, sk, n_frames=13)
    mo = type(mo)(mo.values, mo.channels, np.arange(101, 114), fps=60.0)
    return sk, mo


@pytest.mark.parametrize("units", ["m", "asf"])
@pytest.mark.parametrize("given", ["m", "asf"])
def test_npz_round_trip(tmp_path, posed, units, given):
    sk, mo = posed
    p = forward_kinematics(sk, mo, units=given)
    out = tmp_path / "p.npz"
    write_npz(p, out, units=units)
    asf = forward_kinematics(sk, mo, units="asf")
    k = 0.0254 / 0.45 if units == "m" else 1.0
    with np.load(out, allow_pickle=False) as z:
        assert list(z["joint_names"]) == ["root", *[b.name for b in sk.bones]]
        assert z["positions"].dtype == np.float64 and z["positions"].shape == (13, 8, 3)
        np.testing.assert_allclose(z["positions"], asf.ends * k, rtol=1e-14, atol=1e-14)
        # positions are bone END points: bone i's start is its parent's entry
        np.testing.assert_allclose(z["positions"][:, z["parents"][1:]],
                                   asf.starts[:, 1:] * k, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(z["rotations"], asf.rotations, atol=0)
        assert z["frame_numbers"].dtype == np.int64
        np.testing.assert_array_equal(z["frame_numbers"], np.arange(101, 114))
        assert float(z["fps"]) == 60.0 and str(z["units"]) == units
        assert float(z["metres_per_unit"]) == pytest.approx(0.0254 / 0.45)


def test_npz_compressed_and_any_suffix(tmp_path, posed):
    sk, mo = posed
    p = forward_kinematics(sk, mo)
    out = tmp_path / "p.data"
    write_npz(p, out, compressed=True)
    assert out.exists() and not (tmp_path / "p.data.npz").exists()
    with np.load(out) as z:
        np.testing.assert_allclose(z["positions"], p.in_metres().ends, rtol=1e-15)
    assert [f.name for f in tmp_path.iterdir()] == ["p.data"]


@pytest.mark.parametrize("units", ["m", "asf"])
def test_csv_round_trip(tmp_path, posed, units):
    sk, mo = posed
    p = forward_kinematics(sk, mo, units="asf")
    out = tmp_path / "p.csv"
    write_csv(p, out, units=units)
    with open(out, newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], np.array(rows[1:], dtype=float)
    want_head = ["frame", "time_s"] + [f"{n}_{a}" for n in p.joint_names for a in "xyz"]
    assert head == want_head
    assert body.shape == (13, 2 + 8 * 3)
    np.testing.assert_array_equal(body[:, 0], np.arange(101, 114))
    np.testing.assert_allclose(body[:, 1], np.arange(13) / 60.0, rtol=1e-11, atol=1e-15)
    k = 0.0254 / 0.45 if units == "m" else 1.0
    np.testing.assert_allclose(body[:, 2:].reshape(13, 8, 3), p.ends * k, rtol=1e-11,
                               atol=1e-12)


def test_bad_units_and_atomic(tmp_path, posed):
    sk, mo = posed
    p = forward_kinematics(sk, mo)
    with pytest.raises(MusclemotionError):
        write_csv(p, tmp_path / "x.csv", units="cm")
    with pytest.raises(MusclemotionError):
        write_npz(p, tmp_path / "x.npz", units="inch")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(MusclemotionError):
        write_csv(p, tmp_path / "missing" / "x.csv")


@pytest.mark.shared
def test_shared_file_round_trip(tmp_path, asfamc_dir):
    acclaim = pytest.importorskip("musclemotion.acclaim")
    d = asfamc_dir / "cmu-via-cyrochak-CSCI-4611"
    if not (d / "05_02.amc").is_file():
        pytest.skip(f"{d / '05_02.amc'} not found")
    sk = acclaim.read_asf(d / "05.asf")
    mo = acclaim.read_amc(d / "05_02.amc", sk)
    p = forward_kinematics(sk, mo, units="m")
    write_npz(p, tmp_path / "a.npz")
    write_csv(p, tmp_path / "a.csv")
    with np.load(tmp_path / "a.npz") as z:
        np.testing.assert_array_equal(z["positions"], p.ends)
        np.testing.assert_array_equal(z["frame_numbers"], mo.frame_numbers)
        assert float(z["fps"]) == 120.0
    body = np.loadtxt(tmp_path / "a.csv", delimiter=",", skiprows=1)
    assert body.shape == (mo.n_frames, 2 + 3 * len(p.joint_names))
    np.testing.assert_allclose(body[:, 2:].reshape(p.ends.shape), p.ends, rtol=1e-11,
                               atol=1e-12)
