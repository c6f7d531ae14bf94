"""The six elbow muscles on every shared CMU-style skeleton against OpenSim (issue 11).

* relative length change over elbow flexion 0 -> 130 deg (arm hanging) within +-10 % of
  arm26's (``reference/muscle_lengths_elbow_flexion.csv``) on the sample and on EVERY
  shared ASF that has the arm bones, both sides;
* moment arms ``-dL/dtheta`` (central differences of our lengths over the same sweep,
  divided by the subject's humerus scale so they compare with the model-sized reference)
  at 30, 90 and 120 deg within +-30 % of ``minus_dL_dtheta_m``
  (``reference/moment_arms_elbow_flexion.csv``); the biceps' peak lies near 90-110 deg
  as the reference's (100 deg);
* the forearm taper that makes this hold when CMU splits the arm unevenly between
  humerus and forearm (``BoneMount.shape``): exact inverse, the wrist where the subject's
  is, uniform when both scales agree, ``to_world``/``to_local`` and the muscles' banked
  points consistent with it.
"""

from __future__ import annotations

import csv
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from musclemotion.acclaim import read_asf
from musclemotion.anatomy import anatomical_rest_pose, calibrate, model
from musclemotion.errors import MusclemotionError
from musclemotion.muscles import muscle_states
from musclemotion.sample import ArmAngles, arm_motion, sample_paths

ELBOW = ("biceps_long", "biceps_short", "brachialis", "triceps_long", "triceps_lateral",
         "triceps_medial")
ANGLES_DEG = (30, 90, 120)


def _shared_asfs() -> list[Path]:
    from conftest import shared_root
    from shared_pairs import asf_files

    d = shared_root() / "data" / "asfamc"
    return asf_files(d) if (d / "MANIFEST.tsv").is_file() else []


SKELETONS = [pytest.param(None, id="sample")] + [
    pytest.param(p, id=f"{p.parent.name[:14]}/{p.name}", marks=pytest.mark.shared)
    for p in _shared_asfs()]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith("#")))


@cache
def _reference(anatomy_dir: Path, name: str, column: str) -> dict[str, dict[float, float]]:
    out: dict[str, dict[float, float]] = {}
    for r in _rows(anatomy_dir / "reference" / name):
        if r["source_model"] == "arm26":
            out.setdefault(r["muscle_key"], {})[float(r["elbow_flexion_deg"])] = float(r[column])
    return out


@cache
def _sweep(path: Path | None):
    sk = read_asf(path if path is not None else sample_paths()[0])
    names = {b.name.lower() for b in sk.bones}
    if not {"thorax", "rclavicle", "lclavicle", "rhumerus", "lhumerus", "rradius",
            "lradius"} <= names:
        with pytest.raises(MusclemotionError, match="has no bone"):
            calibrate(sk)
        pytest.skip(f"{path.name}: no CMU arm bones (rejected with a clear error)")
    a = ArmAngles(elbow_flexion_deg=np.linspace(0.0, 130.0, 131))
    return sk, calibrate(sk), muscle_states(sk, arm_motion(sk, right=a, left=a))


@pytest.mark.parametrize("path", SKELETONS)
def test_elbow_muscles_within_ten_percent(path, anatomy_dir):
    ref = _reference(anatomy_dir, "muscle_lengths_elbow_flexion.csv", "mt_length_m")
    _, _, st = _sweep(path)
    bad = []
    for side in ("right", "left"):
        for m in ELBOW:
            k = st.row(side, m, 0)
            got = st.length_m[-1, k] / st.length_m[0, k] - 1.0
            fig = ref[m][130.0] / ref[m][0.0] - 1.0
            if not abs(got - fig) <= 0.10 * abs(fig):
                bad.append(f"{side} {m}: {got:+.3f} vs OpenSim {fig:+.3f}")
    assert not bad, "; ".join(bad)


@pytest.mark.parametrize("path", SKELETONS)
def test_elbow_moment_arms_within_thirty_percent(path, anatomy_dir):
    ref = _reference(anatomy_dir, "moment_arms_elbow_flexion.csv", "minus_dL_dtheta_m")
    _, cal, st = _sweep(path)
    angles = np.linspace(0.0, 130.0, 131)
    bad = []
    for side in ("right", "left"):
        s = cal.scale(side, "humerus")
        for m in ELBOW:
            arm = -np.gradient(st.length_m[:, st.row(side, m, 0)], np.deg2rad(1.0)) / s
            for a in ANGLES_DEG:
                got, want = arm[int(a)], ref[m][float(a)]
                if not abs(got - want) <= 0.30 * abs(want):
                    bad.append(f"{side} {m} at {a} deg: {got * 1e3:+.1f} vs {want * 1e3:+.1f} mm")
        peak = angles[np.argmax(-np.gradient(st.length_m[:, st.row(side, "biceps_long", 0)]))]
        ref_peak = max(ref["biceps_long"], key=ref["biceps_long"].get)
        if not abs(peak - ref_peak) <= 15.0:
            bad.append(f"{side} biceps peak at {peak} deg vs {ref_peak}")
    assert not bad, "; ".join(bad)


# ------------------------------------------------------------------ the taper
def _uneven_skeleton(forearm_factor: float):
    """The sample with its forearm (radius and wrist bones) stretched by a factor."""
    sk = read_asf(sample_paths()[0])
    bones = tuple(replace(b, length=b.length * forearm_factor)
                  if b.name[1:] in ("radius", "wrist") else b for b in sk.bones)
    return replace(sk, bones=bones)


@pytest.mark.parametrize("factor", [0.75, 1.3])
def test_taper_keeps_the_wrist_and_inverts(factor):
    sk = _uneven_skeleton(factor)
    cal = calibrate(sk)
    rest = anatomical_rest_pose(sk, cal)
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.05, 0.05, (50, 3)) + np.linspace(0.0, 1.2, 50)[:, None] \
        * model.wrist_in_ulna()
    for side in ("right", "left"):
        for bone in ("ulna", "radius"):
            mount = cal.mount(side, bone)
            assert mount.near_scale == pytest.approx(cal.scale(side, "humerus"))
            np.testing.assert_allclose(mount.unshape(mount.shape(pts)), pts, atol=1e-12)
            back = rest.to_local(side, bone, rest.to_world(side, bone, pts))
            np.testing.assert_allclose(back[0], pts, atol=1e-12)
        # both forearm bones put the wrist at the subject's (the rest pose's) wrist, and
        # the elbow end takes the humerus scale
        elbow = rest.origin(side, "ulna")[0]
        w_u = rest.to_world(side, "ulna", model.wrist_in_ulna())[0]
        w_r = rest.joint_centre(side, "wrist")[0]
        np.testing.assert_allclose(w_u, w_r, atol=1e-12)
        assert np.linalg.norm(w_u - elbow) == pytest.approx(
            cal.scale(side, "ulna") * model.forearm_length_m(), rel=1e-12)
        near = 1e-3 * model.wrist_in_ulna()
        d = np.linalg.norm(rest.to_world(side, "ulna", near)[0] - elbow)
        assert d == pytest.approx(cal.scale(side, "humerus") * np.linalg.norm(near), rel=1e-3)


def test_taper_is_uniform_when_the_scales_agree():
    cal = calibrate(read_asf(sample_paths()[0]))
    mount = cal.mount("right", "ulna")
    even = replace(mount, near_scale=mount.scale)
    p = np.array([[0.01, -0.2, 0.03], [0.0, -0.05, 0.0]])
    np.testing.assert_allclose(even.shape(p), p, atol=1e-15)
    # and a real taper moves points: the test above can fail
    odd = replace(mount, near_scale=1.3 * mount.scale)
    assert np.abs(odd.shape(p) - p).max() > 1e-3


def test_muscle_ends_follow_the_tapered_forearm():
    """The muscles' banked points go through the same taper as ``to_world``."""
    from musclemotion.anatomy import pose_anatomy
    from musclemotion.kinematics import forward_kinematics
    from musclemotion.muscles import compute_muscle_states, load_muscle_table

    sk = _uneven_skeleton(1.3)
    a = ArmAngles(elbow_flexion_deg=np.array([0.0, 60.0, 120.0]))
    mo = arm_motion(sk, right=a, left=a)
    cal = calibrate(sk)
    anat = pose_anatomy(sk, forward_kinematics(sk, mo, units="m"), cal)
    st = compute_muscle_states(anat, anatomical_rest_pose(sk, cal))
    table = load_muscle_table()
    for side in ("right", "left"):
        for m in ("biceps_long", "brachialis"):
            end = table.muscle(m).segments[0].points[-1]
            want = anat.to_world(side, end.bone, end.at)
            np.testing.assert_allclose(st.paths[(side, m, 0)][:, -1], want, atol=1e-12)
