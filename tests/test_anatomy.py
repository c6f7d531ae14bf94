"""Anatomical frames on the mocap bones: calibration, alignment, mirroring, rigidity.

References are independent of the code under test: bone lengths straight from the ASF
numbers, joint positions from forward kinematics, closed-form rotations, and copies of
a skeleton re-posed or mirrored by hand.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from kin_reference import shared_pairs_if_present
from musclemotion.anatomy import (
    ARM_BONES,
    BONES,
    SIDES,
    anatomical_rest_pose,
    calibrate,
    pose_anatomy,
)
from musclemotion.anatomy import model as anat_model
from musclemotion.errors import MusclemotionError
from musclemotion.kinematics import forward_kinematics, matrices_to_euler, rest_pose
from musclemotion.kinematics.forward import axis_matrices
from musclemotion.kinematics.poses import Poses
from musclemotion.motion import Motion
from musclemotion.skeleton import Skeleton, scale_to_metres

CMU_BONES = ("thorax", "lclavicle", "rclavicle", "lhumerus", "rhumerus", "lradius", "rradius")
S = np.diag([-1.0, 1.0, 1.0])          # world mirror: CMU x = subject's left
D = np.diag([1.0, 1.0, -1.0])          # local mirror of the anatomical frames


PAIRS = shared_pairs_if_present()


def _read(asf, amc=None):
    acclaim = pytest.importorskip("musclemotion.acclaim")
    sk = acclaim.read_asf(asf)
    mo = acclaim.read_amc(amc, sk, allow_nan=True) if amc is not None else None
    return sk, mo


@pytest.fixture(scope="module")
def cmu55(asfamc_dir):
    sk, mo = _read(asfamc_dir / "cmu-via-cyrochak-CSCI-4611/55.asf",
                   asfamc_dir / "cmu-via-cyrochak-CSCI-4611/55_27.amc")
    return sk, mo.select(slice(0, 5003, 7))


def _has_cmu_arms(sk: Skeleton) -> bool:
    names = {n.lower() for n in sk.bone_names}
    return all(b in names for b in CMU_BONES)


# ------------------------------------------------------------------ real trials
@pytest.mark.shared
@pytest.mark.parametrize("pair", PAIRS or [None],
                         ids=[f"{a.stem}+{b.stem}" for a, b in PAIRS] or ["no-shared-data"])
def test_frames_orthonormal_right_handed_on_shared_trial(pair):
    if pair is None:
        pytest.skip("no shared ASF/AMC pairs")
    sk, mo = _read(*pair)
    if not _has_cmu_arms(sk):
        with pytest.raises(MusclemotionError, match="has no bone"):
            calibrate(sk)
        return
    poses = forward_kinematics(sk, mo, units="m")
    anat = pose_anatomy(sk, poses, scapulohumeral_rhythm=True)
    ok = np.all(np.isfinite(poses.rotations), axis=(1, 2, 3))
    assert ok.sum() > 0
    for side in SIDES:
        for bone in BONES:
            r = anat.rotation(side, bone)[ok]
            o = anat.origin(side, bone)[ok]
            assert np.isfinite(r).all() and np.isfinite(o).all()
            np.testing.assert_allclose(np.swapaxes(r, 1, 2) @ r,
                                       np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
            np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)
    # the joints land on the mocap joints in every frame
    for side in SIDES:
        p = side[0]
        hum, rad, clav = (poses.index(sk.bone(p + n).name) for n in
                          ("humerus", "radius", "clavicle"))
        np.testing.assert_allclose(anat.joint_centre(side, "elbow")[ok],
                                   poses.ends[ok, hum], atol=1e-9)
        np.testing.assert_allclose(anat.to_world(side, "humerus",
                                                 anat_model.elbow_in_humerus())[ok],
                                   poses.ends[ok, hum], atol=1e-9)
        np.testing.assert_allclose(anat.origin(side, "humerus")[ok], poses.ends[ok, clav],
                                   atol=1e-9)
        np.testing.assert_allclose(anat.origin(side, "ulna")[ok], poses.starts[ok, rad],
                                   atol=1e-9)


# ------------------------------------------------------------------ calibration
@pytest.mark.shared
def test_rest_pose_lengths_are_the_subjects_bones(cmu55):
    sk, _ = cmu55
    k = scale_to_metres(sk)[0]
    rest = anatomical_rest_pose(sk)
    for side in SIDES:
        p = side[0]
        hum = sk.bone(p + "humerus").length * k
        fore = (sk.bone(p + "radius").length + sk.bone(p + "wrist").length) * k
        gh = rest.joint_centre(side, "gh")[0]
        el = rest.joint_centre(side, "elbow")[0]
        wr = rest.joint_centre(side, "wrist")[0]
        assert np.linalg.norm(el - gh) == pytest.approx(hum, rel=1e-12)
        assert np.linalg.norm(wr - el) == pytest.approx(fore, rel=1e-12)
        cal = rest.calibration
        assert cal.scale(side, "humerus") == pytest.approx(hum / 0.29072537, rel=1e-6)
        # arms hang: the humerus axis makes the model's small angle with the thorax's -y
        e = anat_model.elbow_in_humerus()
        want = np.degrees(np.arccos(-e[1] / np.linalg.norm(e)))
        down = -rest.rotation("", "thorax")[0][:, 1]
        got = np.degrees(np.arccos(np.dot(el - gh, down) / np.linalg.norm(el - gh)))
        assert got == pytest.approx(want, abs=1e-9)
        # all arm frames parallel to the thorax at rest (humerus, ulna, radius)
        for bone in ("humerus", "ulna", "radius"):
            np.testing.assert_allclose(rest.rotation(side, bone), rest.rotation("", "thorax"),
                                       atol=1e-12)
    # shoulders at the subject's clavicle ends
    rp = rest_pose(sk, units="m")
    for side in SIDES:
        j = rp.index(sk.bone(side[0] + "clavicle").name)
        np.testing.assert_allclose(rest.joint_centre(side, "gh")[0], rp.ends[0, j], atol=1e-12)


@pytest.mark.shared
def test_cmu_thorax_frame_faces_forward(cmu55):
    """CMU: x = subject's left, y up, z forward; the anatomical thorax at rest is
    x anterior (+z world), y superior (+y), z to the subject's right (-x world)."""
    sk, _ = cmu55
    a = anatomical_rest_pose(sk).rotation("", "thorax")[0]
    want = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], dtype=float)
    assert np.degrees(np.arccos((np.trace(a.T @ want) - 1) / 2)) < 5.0


@pytest.mark.shared
def test_elbow_flexion_is_about_anatomical_z_and_moves_forearm_forward(cmu55):
    sk, _ = cmu55
    ang = np.linspace(0.0, 130.0, 14)
    mo = Motion(np.column_stack([ang, ang]), (("rradius", "rx"), ("lradius", "rx")),
                np.arange(len(ang)))
    anat = pose_anatomy(sk, forward_kinematics(sk, mo, units="m"))
    for side in SIDES:
        rel = np.swapaxes(anat.rotation(side, "humerus"), 1, 2) @ anat.rotation(side, "ulna")
        step = rel[1:] @ np.swapaxes(rel[:-1], 1, 2)     # between samples, humerus frame
        from scipy.spatial.transform import Rotation
        rv = Rotation.from_matrix(step).as_rotvec()
        # the hinge in the humerus frame: along +z (flexion positive), within 5 degrees
        cosang = rv[:, 2] / np.linalg.norm(rv, axis=1)
        assert np.all(cosang > np.cos(np.radians(5.0)))
        w = anat.to_local(side, "humerus", anat.joint_centre(side, "wrist"))
        assert w[-1, 0] > w[0, 0] + 0.15                 # the wrist comes forward


# ------------------------------------------------------------------ alignment
def _rotate_bones(sk: Skeleton, names: set[str], g: np.ndarray) -> Skeleton:
    """A copy whose rest directions and axis frames of ``names`` are turned by ``g``."""
    cm = axis_matrices(sk)
    bones = []
    for i, b in enumerate(sk.bones):
        if b.name in names:
            order = b.axis_order.lower()
            ang = matrices_to_euler(g @ cm[i], order)
            xyz = np.empty(3)
            for k, a in enumerate(order):
                xyz["xyz".index(a)] = np.degrees(ang[k])
            b = replace(b, direction=g @ b.direction, axis=xyz, direction_as_written=None)
        bones.append(b)
    return replace(sk, bones=tuple(bones))


def _reposed(poses: Poses, names: set[str], g: np.ndarray) -> Poses:
    """The same posed world geometry for a skeleton whose ``names`` rest is turned by g."""
    rot = poses.rotations.copy()
    for j, n in enumerate(poses.joint_names):
        if n in names:
            rot[:, j] = rot[:, j] @ g.T
    return replace(poses, rotations=rot)


def _assert_same_anatomy(a, b, atol=1e-9):
    for side in SIDES:
        for bone in BONES:
            np.testing.assert_allclose(a.origin(side, bone), b.origin(side, bone), atol=atol)
            np.testing.assert_allclose(a.rotation(side, bone), b.rotation(side, bone),
                                       atol=atol)


def _rz(deg):
    t = np.radians(deg)
    return np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1.0]])


@pytest.mark.shared
def test_arms_down_rest_pose_gives_same_anatomy(cmu55):
    """A copy of the skeleton whose rest pose has the arms hanging (not a T-pose), posed
    into the same world geometry, gives the same anatomical frames."""
    sk, mo = cmu55
    poses = forward_kinematics(sk, mo, units="m")
    ref = pose_anatomy(sk, poses)
    sk2, poses2 = sk, poses
    for side, deg in (("r", 90.0), ("l", -90.0)):
        names = {side + n for n in ("humerus", "radius", "wrist", "hand", "fingers", "thumb")}
        g = _rz(deg)                      # about world z (anterior): arm lateral -> down
        sk2 = _rotate_bones(sk2, names, g)
        poses2 = _reposed(poses2, names, g)
    rp = rest_pose(sk2, units="m")
    hum = rp.index("rhumerus")
    assert (rp.ends[0, hum] - rp.starts[0, hum])[1] < -0.3     # really hangs down
    # the re-posed copy reproduces the world geometry (sanity of the construction)
    p2 = replace(poses, rotations=poses2.rotations)
    _assert_same_anatomy(pose_anatomy(sk2, p2), ref)


@pytest.mark.shared
def test_rotated_skeleton_gives_same_anatomy(cmu55):
    sk, mo = cmu55
    poses = forward_kinematics(sk, mo, units="m")
    ref = pose_anatomy(sk, poses, scapulohumeral_rhythm=True)
    from scipy.spatial.transform import Rotation
    g = Rotation.from_rotvec([0.3, -1.1, 0.4]).as_matrix()
    names = set(sk.bone_names)
    sk2 = _rotate_bones(sk, names, g)
    poses2 = _reposed(poses, names | {"root"}, g)
    _assert_same_anatomy(pose_anatomy(sk2, poses2, scapulohumeral_rhythm=True), ref)


# ------------------------------------------------------------------ mirroring
def _swap(name: str) -> str:
    if name.startswith("lower"):          # lowerback, lowerneck: midline bones
        return name
    if name.startswith("l"):
        return "r" + name[1:]
    if name.startswith("r") and name != "root":
        return "l" + name[1:]
    return name


def _mirror_skeleton(sk: Skeleton) -> Skeleton:
    bones = []
    for b in sk.bones:
        ax = np.asarray(b.axis, dtype=float) * [1.0, -1.0, -1.0]   # S Rx(a) S = Rx(a), etc.
        bones.append(replace(b, name=_swap(b.name), direction=S @ b.direction, axis=ax,
                             direction_as_written=None))
    root = replace(sk.root, position=S @ np.asarray(sk.root.position, dtype=float),
                   orientation=np.asarray(sk.root.orientation, dtype=float) * [1, -1, -1])
    return replace(sk, bones=tuple(bones), root=root)


def _mirror_motion(mo: Motion) -> Motion:
    sign = np.array([-1.0 if d in ("tx", "ry", "rz") else 1.0 for _, d in mo.channels])
    ch = tuple((_swap(b), d) for b, d in mo.channels)
    return replace(mo, values=mo.values * sign, channels=ch,
                   bone_order=tuple(_swap(b) for b in mo.bone_order))


@pytest.mark.shared
def test_mirrored_motion_gives_mirrored_frames(cmu55):
    sk, mo = cmu55
    sk_m, mo_m = _mirror_skeleton(sk), _mirror_motion(mo)
    p, pm = forward_kinematics(sk, mo, units="m"), forward_kinematics(sk_m, mo_m, units="m")
    # the construction mirrors the world (independent check of the mirrored copy)
    jl, jr = p.index("lhumerus"), pm.index("rhumerus")
    np.testing.assert_allclose(pm.ends[:, jr], p.ends[:, jl] @ S, atol=1e-9)
    a, am = pose_anatomy(sk, p, scapulohumeral_rhythm=True), pose_anatomy(
        sk_m, pm, scapulohumeral_rhythm=True)
    other = {"right": "left", "left": "right", "": ""}
    for side in ("", *SIDES):
        for bone in (("thorax",) if side == "" else ARM_BONES):
            np.testing.assert_allclose(am.origin(side, bone),
                                       a.origin(other[side], bone) @ S, atol=1e-9)
            np.testing.assert_allclose(am.rotation(side, bone),
                                       S @ a.rotation(other[side], bone) @ D, atol=1e-9)
            pts = np.array([[0.01, -0.1, 0.02], [-0.03, 0.01, 0.05]])
            # an arm point keeps its right-side coordinates; a thorax point mirrors
            src = pts @ D if side == "" else pts
            np.testing.assert_allclose(am.to_world(side, bone, pts),
                                       a.to_world(other[side], bone, src) @ S, atol=1e-9)


# ------------------------------------------------------------------ rigidity, API
@pytest.mark.shared
def test_attachment_points_ride_rigidly_on_their_bones(cmu55):
    sk, mo = cmu55
    poses = forward_kinematics(sk, mo, units="m")
    anat = pose_anatomy(sk, poses, scapulohumeral_rhythm=False)
    pts = np.array([[0.0068, -0.1739, -0.0036], [0.0213, 0.0179, 0.0103],
                    [-0.0219, 0.0105, -0.0008]])
    mount = {"humerus": "humerus", "ulna": "radius", "radius": "radius",
             "clavicle": "clavicle", "scapula": "clavicle"}
    for side in SIDES:
        for bone, mocap in mount.items():
            w = anat.to_world(side, bone, pts)                         # [F, P, 3]
            o = anat.origin(side, bone)
            dist = np.linalg.norm(w - o[:, None], axis=-1)
            np.testing.assert_allclose(dist, np.broadcast_to(dist[0], dist.shape), atol=1e-12)
            pair = np.linalg.norm(w[:, 0] - w[:, 2], axis=-1)
            np.testing.assert_allclose(pair, pair[0], atol=1e-12)
            # fixed in the mocap bone's own axis frame, too (not the radius: it rolls
            # about the forearm with the wrist's twist, tests/test_forearm_twist.py)
            if bone == "radius":
                continue
            j = poses.index(sk.bone(side[0] + mocap).name)
            loc = np.einsum("fji,fpj->fpi", poses.axes[:, j], w - poses.starts[:, j, None])
            np.testing.assert_allclose(loc, np.broadcast_to(loc[0], loc.shape), atol=1e-9)
            np.testing.assert_allclose(anat.to_local(side, bone, w),
                                       np.broadcast_to(pts, w.shape), atol=1e-12)
        # model-size distances scale with the calibration
        w = anat.to_world(side, "humerus", pts)
        s = anat.scale(side, "humerus")
        assert np.linalg.norm(w[0, 0] - w[0, 1]) == pytest.approx(
            s * np.linalg.norm(pts[0] - pts[1]), rel=1e-12)


@pytest.mark.shared
def test_scapulohumeral_rhythm_one_third_of_elevation(cmu55):
    sk, _ = cmu55
    from musclemotion.anatomy import humeral_elevation_rad
    ang = np.linspace(-95.0, 0.0, 8)       # T-pose arm lowered about world z (anterior)
    poses = forward_kinematics(sk, Motion(np.zeros((len(ang), 0)), (), np.arange(len(ang))),
                               units="m")
    j = poses.index("rhumerus")
    rot = poses.rotations.copy()
    rot[:, j] = np.stack([_rz(-a) for a in ang]) @ rot[:, j]
    poses = replace(poses, rotations=rot)
    on = pose_anatomy(sk, poses, scapulohumeral_rhythm=True)
    off = pose_anatomy(sk, poses)
    # elevation from the mocap bone itself (independent of the anatomical frames)
    hum_dir = rot[:, j] @ (poses.ends[0, j] - poses.starts[0, j])
    hum_dir /= np.linalg.norm(hum_dir, axis=1, keepdims=True)
    down = -off.rotation("", "thorax")[:, :, 1]
    el = np.arccos(np.einsum("fi,fi->f", hum_dir, down))
    np.testing.assert_allclose(humeral_elevation_rad(off, "right"), el, atol=1e-9)
    assert el.min() < np.radians(10) and el.max() > np.radians(80)
    rel = np.swapaxes(off.rotation("right", "scapula"), 1, 2) @ on.rotation("right", "scapula")
    got = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    e = anat_model.elbow_in_humerus()
    rest = np.arccos(-e[1] / np.linalg.norm(e))
    np.testing.assert_allclose(got, np.maximum(el - rest, 0) / 3, atol=1e-9)
    # the glenoid (GH on the scapula) stays at the mocap shoulder
    gh_on = on.to_world("right", "scapula", anat_model.gh_in_scapula())
    np.testing.assert_allclose(gh_on, off.origin("right", "humerus"), atol=1e-9)
    # the glenoid turns upward: the scapula's lateral (z) axis rises where the arm is up
    up = off.rotation("", "thorax")[:, :, 1]
    rise = (np.einsum("fi,fi->f", on.rotation("right", "scapula")[:, :, 2], up)
            - np.einsum("fi,fi->f", off.rotation("right", "scapula")[:, :, 2], up))
    assert np.all(rise[got > 0.05] > 0)


def test_bad_side_and_bone_are_errors():
    from musclemotion.anatomy.calibration import bone_key
    with pytest.raises(MusclemotionError, match="unknown anatomical bone"):
        bone_key("right", "fibula")
    with pytest.raises(MusclemotionError, match="unknown side"):
        bone_key("middle", "humerus")
    with pytest.raises(MusclemotionError, match="unknown side"):
        bone_key("", "femur")
    assert bone_key("left", "thorax") == ("", "thorax")
    assert bone_key("right", "pelvis") == ("", "pelvis")
    assert bone_key("left", "femur") == ("left", "femur")


def test_missing_bones_is_an_error():
    from musclemotion.skeleton import Bone
    b = Bone(name="thorax", direction=np.array([0.0, 1.0, 0.0]), length=1.0,
             axis=np.zeros(3))
    sk = Skeleton(name="tiny", bones=(b,), parents=np.array([-1]), source="tiny.asf")
    with pytest.raises(MusclemotionError, match="no bone 'rclavicle'") as info:
        calibrate(sk)
    assert info.value.file == "tiny.asf"


# ------------------------------------------------------------------ through the muscles
def _rx(deg):
    t = np.radians(deg)
    return np.array([[1.0, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])


def _arm_posed(sk, elbow_deg, shoulder):
    """FK with the elbows flexed by ``elbow_deg`` (rradius/lradius rx), then each arm turned
    about its GH by the world rotation ``shoulder(side)`` [F, 3, 3] (positions too)."""
    n = len(elbow_deg)
    mo = Motion(np.column_stack([elbow_deg, elbow_deg]), (("rradius", "rx"), ("lradius", "rx")),
                np.arange(n))
    p = forward_kinematics(sk, mo, units="m")
    rot, st, en = p.rotations.copy(), p.starts.copy(), p.ends.copy()
    for s in "rl":
        gh = p.starts[:, p.index(s + "humerus")]
        g = shoulder(s)
        for j, name in enumerate(p.joint_names):
            if name.startswith(s) and name[1:] in ("humerus", "radius", "wrist", "hand",
                                                   "fingers", "thumb"):
                rot[:, j] = g @ rot[:, j]
                st[:, j] = gh + np.einsum("fij,fj->fi", g, st[:, j] - gh)
                en[:, j] = gh + np.einsum("fij,fj->fi", g, en[:, j] - gh)
    return replace(p, rotations=rot, starts=st, ends=en)


@pytest.mark.shared
def test_cmu_sweeps_give_opensim_length_changes(cmu55):
    """Elbow flexion 0-130 deg with the arm hanging, on the calibrated CMU subject, through
    the muscle model: relative length changes within +-30% of the OpenSim figures of the
    issue; shoulder abduction/flexion 0-120 deg: the signs of the reference models."""
    muscles = pytest.importorskip("musclemotion.muscles")
    sk, _ = cmu55
    cal = calibrate(sk)
    rest = anatomical_rest_pose(sk, cal)
    n = 14

    def hang(s):
        return np.broadcast_to(_rz(90.0 if s == "r" else -90.0), (n, 3, 3))

    st = muscles.compute_muscle_states(
        pose_anatomy(sk, _arm_posed(sk, np.linspace(0, 130, n), hang), cal), rest, fps=120.0)
    want = {"biceps_long": -0.20, "biceps_short": -0.24, "brachialis": -0.28,
            "triceps_long": 0.17, "triceps_lateral": 0.29, "triceps_medial": 0.31}
    for k, (side, m, _) in enumerate(st.keys):
        if m in want:
            change = st.length_m[-1, k] / st.length_m[0, k] - 1
            assert change == pytest.approx(want[m], rel=0.3), (side, m, change)
    ang = np.linspace(0, 120, n)

    def abduct(s):
        sign = -1.0 if s == "r" else 1.0
        return np.stack([_rz(sign * a) for a in ang]) @ hang(s)

    def flex(s):
        return np.stack([_rx(-a) for a in ang]) @ hang(s)

    st_a = muscles.compute_muscle_states(
        pose_anatomy(sk, _arm_posed(sk, np.zeros(n), abduct), cal), rest, fps=120.0)
    st_f = muscles.compute_muscle_states(
        pose_anatomy(sk, _arm_posed(sk, np.zeros(n), flex), cal), rest, fps=120.0)

    def change(states, side, m):
        ks = [k for k, key in enumerate(states.keys) if key[:2] == (side, m)]
        return states.length_m[-1, ks] / states.length_m[0, ks] - 1

    for side in SIDES:
        d_abd, p_abd = change(st_a, side, "deltoid"), change(st_a, side, "pectoralis_major")
        d_flex = change(st_f, side, "deltoid")
        assert d_abd[len(d_abd) // 2] < -0.2            # middle deltoid shortens
        assert d_flex[0] < -0.2 and d_flex[-1] > 0.1     # anterior shortens, posterior stretches
        assert np.all(p_abd[2:] > 0.1)                   # sternal/costal pectoralis stretch
