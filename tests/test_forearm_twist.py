"""Forearm pronation/supination: the radius rolls about the forearm with the mocap wrist's
twist (issue 11), carrying the biceps insertion; zero twist changes nothing."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.anatomy import calibrate, pose_anatomy
from musclemotion.anatomy.frames import forearm_twist_rad
from musclemotion.kinematics import forward_kinematics
from musclemotion.muscles import load_muscle_table, muscle_states
from musclemotion.sample import ArmAngles, arm_motion, sample_paths

PRONATION_DEG = np.array([0.0, 35.0, -70.0, 150.0])


def _skeletons():
    out = [pytest.param(None, id="sample")]
    from conftest import shared_root

    p = shared_root() / "data" / "asfamc" / "cmu-via-cyrochak-CSCI-4611" / "55.asf"
    out.append(pytest.param(p, id="cmu55", marks=pytest.mark.shared))
    return out


def _read(path):
    if path is None:
        return read_asf(sample_paths()[0])
    if not path.is_file():
        pytest.skip(f"{path} not found (shared data set)")
    return read_asf(path)


def _posed(sk, pronation_deg, elbow_deg=90.0):
    a = ArmAngles(elbow_flexion_deg=elbow_deg, humeral_rotation_deg=20.0,
                  shoulder_abduction_deg=30.0, forearm_pronation_deg=pronation_deg)
    mo = arm_motion(sk, right=a, left=a)
    poses = forward_kinematics(sk, mo, units="m")
    return poses, pose_anatomy(sk, poses, calibrate(sk))


def _signed_angle(a, b, axis):
    return np.arctan2(np.einsum("fi,fi->f", np.cross(a, b), axis),
                      np.einsum("fi,fi->f", a, b))


@pytest.mark.parametrize("path", _skeletons())
def test_twist_turns_the_biceps_insertion_about_the_forearm(path):
    sk = _read(path)
    n = len(PRONATION_DEG)
    _, flat = _posed(sk, np.zeros(n))
    _, anat = _posed(sk, PRONATION_DEG)
    ins = load_muscle_table().muscle("biceps_long").segments[0].points[-1]
    assert ins.bone == "radius"
    for side, sign in (("right", -1.0), ("left", 1.0)):
        o = flat.origin(side, "radius")
        wrist = flat.joint_centre(side, "wrist")
        u = (wrist - o) / np.linalg.norm(wrist - o, axis=1, keepdims=True)
        p0 = flat.to_world(side, "radius", ins.at) - o
        p1 = anat.to_world(side, "radius", ins.at) - o
        along0, along1 = np.einsum("fi,fi->f", p0, u), np.einsum("fi,fi->f", p1, u)
        np.testing.assert_allclose(along1, along0, atol=1e-12)
        q0, q1 = p0 - along0[:, None] * u, p1 - along1[:, None] * u
        np.testing.assert_allclose(np.linalg.norm(q1, axis=1), np.linalg.norm(q0, axis=1),
                                   atol=1e-12)
        assert np.linalg.norm(q0, axis=1).min() > 2e-3         # off the axis: it can move
        # closed form: pronation p turns the right radius by -p about elbow -> wrist
        # (+p about the proximal direction), the left by +p (mirror image)
        want = np.deg2rad(sign * PRONATION_DEG)
        got = _signed_angle(q0, q1, u)
        np.testing.assert_allclose(np.mod(got - want + np.pi, 2 * np.pi) - np.pi, 0.0,
                                   atol=1e-9)
        # the wrist, the ulna and the radius origin do not move
        np.testing.assert_allclose(anat.joint_centre(side, "wrist"), wrist, atol=1e-12)
        np.testing.assert_allclose(anat.rotation(side, "ulna"), flat.rotation(side, "ulna"),
                                   atol=1e-12)
        np.testing.assert_allclose(anat.origin(side, "radius"), o, atol=1e-12)


@pytest.mark.parametrize("path", _skeletons())
def test_zero_twist_changes_nothing(path):
    sk = _read(path)
    poses, anat = _posed(sk, 0.0)
    cal = anat.calibration
    names = tuple(poses.joint_names)
    for side in ("right", "left"):
        m = cal.mount(side, "radius")
        j = names.index(m.joint)
        r = poses.rotations[:, j]
        np.testing.assert_array_equal(forearm_twist_rad(sk, poses, side), 0.0)
        # the radius is the ulna frame plus the model's fixed offset, as it always was
        np.testing.assert_allclose(anat.rotation(side, "radius"), r @ m.rotation, atol=1e-15)
        np.testing.assert_allclose(anat.rotation(side, "radius"), anat.rotation(side, "ulna"),
                                   atol=1e-15)
        np.testing.assert_allclose(anat.origin(side, "radius"),
                                   poses.starts[:, j] + r @ m.offset_m, atol=1e-15)


def test_twist_lengthens_the_biceps_in_pronation():
    """Pronation winds the radial tuberosity away, as in the anatomy: the biceps lengthens
    on both sides (mirror images alike), the brachialis (on the ulna) does not change."""
    sk = read_asf(sample_paths()[0])
    a = ArmAngles(elbow_flexion_deg=90.0, forearm_pronation_deg=np.array([0.0, 60.0]))
    st = muscle_states(sk, arm_motion(sk, right=a, left=a))
    for side in ("right", "left"):
        b = st.length_m[:, st.row(side, "biceps_long", 0)]
        assert b[1] > b[0] + 1e-3
        br = st.length_m[:, st.row(side, "brachialis", 0)]
        assert br[1] == pytest.approx(br[0], abs=1e-12)
    np.testing.assert_allclose(st.length_m[:, st.row("left", "biceps_long", 0)],
                               st.length_m[:, st.row("right", "biceps_long", 0)], rtol=1e-9)


@pytest.mark.shared
def test_twist_is_the_wrist_channel_on_a_real_take(asfamc_dir):
    """On CMU 55_27 the twist read from the posed bones equals the AMC's ``wrist ry``
    (one dof about an axis along the bone), up to its sign convention."""
    d = asfamc_dir / "cmu-via-cyrochak-CSCI-4611"
    sk = read_asf(d / "55.asf")
    mo = read_amc(d / "55_27.amc", sk).select(slice(0, 5003, 7))
    poses = forward_kinematics(sk, mo, units="m")
    col = {c: i for i, c in enumerate(mo.channels)}
    for side, bone in (("right", "rwrist"), ("left", "lwrist")):
        ry = np.deg2rad(mo.values[:, col[bone, "ry"]])
        assert np.ptp(ry) > np.deg2rad(20.0)                  # the take twists its forearms
        got = forearm_twist_rad(sk, poses, side)
        w = sk.bone(bone)
        from musclemotion.kinematics.forward import axis_matrices

        e = axis_matrices(sk)[sk.index(bone)][:, 1]
        sign = np.sign(e @ np.asarray(w.direction, dtype=float))
        err = np.mod(got - sign * ry + np.pi, 2 * np.pi) - np.pi
        assert np.abs(err).max() < np.deg2rad(0.01)


def test_the_sample_motion_twists_its_forearms():
    sk = read_asf(sample_paths()[0])
    mo = read_amc(sample_paths()[1], sk)
    poses = forward_kinematics(sk, mo, units="m")
    for side in ("right", "left"):
        tw = np.rad2deg(forearm_twist_rad(sk, poses, side))
        sign = -1.0 if side == "right" else 1.0               # + pronation -> this sign
        assert sign * tw.max() == pytest.approx(80.0, abs=0.01) or \
            sign * tw.min() == pytest.approx(80.0, abs=0.01)


def test_no_wrist_bone_means_no_twist():
    sk = read_asf(sample_paths()[0])
    mo = arm_motion(sk, right=ArmAngles(elbow_flexion_deg=45.0))
    poses = forward_kinematics(sk, mo, units="m")
    assert forearm_twist_rad(replace(sk), poses, "right") is not None
    bones = tuple(replace(b, name="rcarpus") if b.name == "rwrist" else b for b in sk.bones)
    sk2 = replace(sk, bones=bones)
    poses2 = replace(poses, joint_names=tuple("rcarpus" if n == "rwrist" else n
                                              for n in poses.joint_names))
    assert forearm_twist_rad(sk2, poses2, "right") is None
