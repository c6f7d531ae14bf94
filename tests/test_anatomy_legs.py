"""Lower-limb frames on the mocap bones (pelvis, femur, patella, tibia, talus, calcaneus,
toes) and the leg sweep generator.

References are independent of the code under test: joint positions from forward
kinematics, bone lengths from the ASF numbers, the knee angle from scipy's quaternion of
the relative rotation, the hip angles from scipy's Euler decomposition, the patella
positions from the spline KNOTS (which the spline must pass through), copies of a
skeleton re-posed or mirrored by hand.  Every check runs on the shipped sample and, when
present, on the shared CMU/HDM05 takes.
"""

from __future__ import annotations

import csv
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kin_reference import shared_pairs_if_present
from musclemotion import acclaim
from musclemotion.anatomy import (
    LEG_BONES,
    SIDES,
    anatomical_rest_pose,
    calibrate,
    knee_flexion_rad,
    pose_anatomy,
)
from musclemotion.anatomy import model as M
from musclemotion.errors import MusclemotionError
from musclemotion.kinematics import forward_kinematics, rest_pose
from musclemotion.sample import LegAngles, leg_motion, sample_paths
from musclemotion.skeleton import scale_to_metres
from test_anatomy import (
    D,
    S,
    _assert_same_anatomy,
    _mirror_motion,
    _mirror_skeleton,
    _reposed,
    _rotate_bones,
)

PAIRS = shared_pairs_if_present()
LEG_PARTS = ("femur", "tibia", "foot", "toes")


def _has_body(sk) -> bool:
    names = {n.lower() for n in sk.bone_names}
    return {"thorax", "rclavicle", "rhumerus", "rradius", "rfemur", "rfoot"} <= names


def _mocap_tibia(anat, poses, side: str) -> np.ndarray:
    """The tibia frame as its mount carries it on the mocap bone (before the coupled turn)."""
    m = anat.calibration.mount(side, "tibia")
    return poses.rotations[:, poses.index(m.joint)] @ m.rotation


def _knee_reference(anat, side: str, r_tibia: np.ndarray) -> np.ndarray:
    """Knee angle from scipy's quaternion of the femur -> tibia rotation (twist about the
    model's knee axis)."""
    rel = np.swapaxes(anat.rotation(side, "femur"), 1, 2) @ r_tibia
    if side == "left":
        rel = D @ rel @ D
    ok = np.isfinite(rel).all(axis=(1, 2))
    q = np.full((len(rel), 4), np.nan)
    q[ok] = Rotation.from_matrix(rel[ok]).as_quat()
    q = q * np.where(q[:, 3:4] < 0, -1.0, 1.0)
    return 2.0 * np.arctan2(q[:, :3] @ M.leg("knee_axis_in_femur"), q[:, 3])


def _check_riding(sk, poses, anat) -> None:
    """Every leg frame orthonormal, right-handed, rigid on its mocap bone; its joints at
    the mocap joints (the tibia shifted by the walker knee's translation)."""
    ok = np.all(np.isfinite(poses.rotations), axis=(1, 2, 3))
    assert ok.sum() > 0
    cal = anat.calibration
    for side in ("", *SIDES):
        for bone in (("pelvis",) if side == "" else LEG_BONES):
            r, o = anat.rotation(side, bone)[ok], anat.origin(side, bone)[ok]
            assert np.isfinite(r).all() and np.isfinite(o).all()
            np.testing.assert_allclose(np.swapaxes(r, 1, 2) @ r,
                                       np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
            np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)
            if bone in ("patella", "tibia"):
                continue
            j = poses.index(cal.mount(side, bone).joint)
            k = np.swapaxes(poses.rotations[ok, j], 1, 2) @ r       # fixed on the bone
            np.testing.assert_allclose(k, np.broadcast_to(k[0], k.shape), atol=1e-9)
    for side in SIDES:
        p = side[0]
        jf, jt, ja = (poses.index(sk.bone(p + n).name) for n in ("femur", "tibia", "foot"))
        np.testing.assert_allclose(anat.joint_centre(side, "hip")[ok], poses.starts[ok, jf],
                                   atol=1e-9)
        jh = poses.index(sk.bone(p + "hipjoint").name)
        np.testing.assert_allclose(anat.joint_centre(side, "hip")[ok], poses.ends[ok, jh],
                                   atol=1e-9)
        np.testing.assert_allclose(anat.joint_centre(side, "knee")[ok], poses.ends[ok, jf],
                                   atol=1e-9)
        # the tibia: the mocap's turned about its knee -> ankle line by the walker knee's
        # coupled rotation; its own knee and ankle points: the mocap's plus the knee shift
        r_mo = _mocap_tibia(anat, poses, side)
        q = _knee_reference(anat, side, r_mo)[ok]
        r_mo = r_mo[ok]
        c3 = M.leg_table()["knee_rotation3_poly"]
        up = -(M.leg("ankle_in_tibia") - M.leg("knee_in_tibia"))
        turn = Rotation.from_rotvec((np.polyval(c3, q) - np.polyval(c3, 0.0))[:, None]
                                    * (up / np.linalg.norm(up))).as_matrix()
        dm = D if side == "left" else np.eye(3)
        np.testing.assert_allclose(anat.rotation(side, "tibia")[ok], r_mo @ (dm @ turn @ dm),
                                   atol=1e-9)
        t = np.stack([np.polyval(c, q) for c in M.leg_table()["knee_translation_poly"]], -1)
        shift = anat.scale(side, "femur") * np.einsum(
            "fij,fj->fi", anat.rotation(side, "femur")[ok],
            t @ (dm @ M.leg("knee_offset_rotation")).T)
        assert np.abs(shift).max() < 0.012
        np.testing.assert_allclose(anat.to_world(side, "tibia", M.leg("knee_in_tibia"))[ok],
                                   poses.starts[ok, jt] + shift, atol=1e-9)
        np.testing.assert_allclose(anat.to_world(side, "tibia", M.leg("ankle_in_tibia"))[ok],
                                   poses.ends[ok, jt] + shift, atol=1e-9)
        # the shank (the geometry crossing only the ankle): the mocap's tibia frame, its
        # knee and ankle points at the mocap's but for the knee's translation at 0 deg,
        # fixed in the shank (< 0.1 mm)
        np.testing.assert_allclose(anat.rotation(side, "shank")[ok], r_mo, atol=1e-9)
        t0 = np.array([np.polyval(c, 0.0) for c in M.leg_table()["knee_translation_poly"]])
        assert np.linalg.norm(t0) < 1e-4
        shift0 = anat.scale(side, "femur") * r_mo @ (dm @ M.leg("knee_offset_rotation") @ t0)
        np.testing.assert_allclose(anat.to_world(side, "shank", M.leg("knee_in_tibia"))[ok],
                                   poses.starts[ok, jt] + shift0, atol=1e-9)
        np.testing.assert_allclose(anat.to_world(side, "shank", M.leg("ankle_in_tibia"))[ok],
                                   poses.ends[ok, jt] + shift0, atol=1e-9)
        np.testing.assert_allclose(anat.joint_centre(side, "ankle")[ok], poses.starts[ok, ja],
                                   atol=1e-9)
        mtp = anat.to_world(side, "calcaneus", M.leg("mtp_in_calcaneus"))[ok]
        np.testing.assert_allclose(mtp, poses.ends[ok, ja], atol=1e-9)
        np.testing.assert_allclose(anat.joint_centre(side, "mtp")[ok], poses.ends[ok, ja],
                                   atol=1e-9)
        np.testing.assert_allclose(knee_flexion_rad(anat, side)[ok], q, atol=1e-9)


def _sample():
    asf, amc = sample_paths()
    sk = acclaim.read_asf(asf)
    return sk, acclaim.read_amc(amc, sk)


def _shared(pair):
    sk = acclaim.read_asf(pair[0])
    return sk, acclaim.read_amc(pair[1], sk, allow_nan=True)


@pytest.fixture(scope="module")
def cmu55(asfamc_dir):
    sk = acclaim.read_asf(asfamc_dir / "cmu-via-cyrochak-CSCI-4611/55.asf")
    mo = acclaim.read_amc(asfamc_dir / "cmu-via-cyrochak-CSCI-4611/55_27.amc", sk)
    return sk, mo.select(slice(0, 5003, 7))


@pytest.fixture(scope="module", params=["sample", "cmu55"])
def subject(request):
    return _sample() if request.param == "sample" else request.getfixturevalue("cmu55")


# ------------------------------------------------------------------ riding the mocap
def test_leg_frames_ride_the_mocap_on_the_sample():
    sk, mo = _sample()
    poses = forward_kinematics(sk, mo, units="m")
    anat = pose_anatomy(sk, poses)
    _check_riding(sk, poses, anat)
    assert np.ptp(knee_flexion_rad(anat, "right")) > np.radians(20)     # the knee moves


@pytest.mark.shared
@pytest.mark.parametrize("pair", PAIRS or [None],
                         ids=[f"{a.stem}+{b.stem}" for a, b in PAIRS] or ["no-shared-data"])
def test_leg_frames_ride_the_mocap_on_shared_trial(pair):
    if pair is None:
        pytest.skip("no shared ASF/AMC pairs")
    sk, mo = _shared(pair)
    if not _has_body(sk):
        pytest.skip(f"{pair[0].name} has no CMU-style body")
    poses = forward_kinematics(sk, mo, units="m")
    _check_riding(sk, poses, pose_anatomy(sk, poses))


# ------------------------------------------------------------------ calibration
def test_leg_rest_pose_lengths_and_standing_frames(subject):
    sk, _ = subject
    k = scale_to_metres(sk)[0]
    rest = anatomical_rest_pose(sk)
    cal = rest.calibration
    a_p = rest.rotation("", "pelvis")[0]
    for side in SIDES:
        p = side[0]
        hip, knee = rest.joint_centre(side, "hip")[0], rest.joint_centre(side, "knee")[0]
        assert np.linalg.norm(knee - hip) == pytest.approx(sk.bone(p + "femur").length * k,
                                                           rel=1e-12)
        ank = rest.to_world(side, "tibia", M.leg("ankle_in_tibia"))[0]
        kt = rest.to_world(side, "tibia", M.leg("knee_in_tibia"))[0]
        assert np.linalg.norm(ank - kt) == pytest.approx(sk.bone(p + "tibia").length * k,
                                                         rel=1e-12)
        # at rest the shank is the tibia (the knee's coupling is 0 at 0 deg)
        pts = np.array([M.leg("knee_in_tibia"), M.leg("ankle_in_tibia"), [0.03, -0.2, 0.02]])
        np.testing.assert_allclose(rest.to_world(side, "shank", pts),
                                   rest.to_world(side, "tibia", pts), atol=1e-12)
        mtp = rest.joint_centre(side, "mtp")[0]
        assert np.linalg.norm(mtp - rest.joint_centre(side, "ankle")[0]) == pytest.approx(
            sk.bone(p + "foot").length * k, rel=1e-12)
        assert cal.scale(side, "femur") == pytest.approx(
            sk.bone(p + "femur").length * k / 0.40963, rel=1e-4)
        # standing: every leg frame but the patella parallel to the pelvis
        for bone in ("femur", "tibia", "talus", "calcaneus", "toes"):
            np.testing.assert_allclose(rest.rotation(side, bone)[0], a_p, atol=1e-12)
        # the femur hangs at the model's small angle from the pelvis' -y
        e = M.leg("knee_in_femur")
        want = np.degrees(np.arccos(-e[1] / np.linalg.norm(e)))
        got = np.degrees(np.arccos(np.dot(knee - hip, -a_p[:, 1]) / np.linalg.norm(knee - hip)))
        assert got == pytest.approx(want, abs=1e-9)
    # the hip centres at the subject's hip joints (ends of the hip joint bones)
    rp = rest_pose(sk, units="m")
    for side in SIDES:
        j = rp.index(sk.bone(side[0] + "hipjoint").name)
        np.testing.assert_allclose(rest.joint_centre(side, "hip")[0], rp.ends[0, j],
                                   atol=1e-12)


@pytest.mark.shared
def test_cmu_pelvis_faces_forward_and_femurs_tilt_20_deg_at_rest(cmu55):
    """CMU: x = subject's left, y up, z forward; the pelvis at rest is x anterior (+z),
    y up (+y), z right (-x).  CMU's rest femurs point ~20 deg outward; the model stands
    with vertical femurs, so the femur alignment is ~20 deg."""
    sk, _ = cmu55
    cal = calibrate(sk)
    a = cal.mount("", "pelvis").rest_rotation
    want = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], dtype=float)
    assert np.degrees(np.arccos((np.trace(a.T @ want) - 1) / 2)) < 5.0
    for side in SIDES:
        assert 17.0 < cal.alignment_deg[(side, "femur")] < 24.0
        assert abs(cal.knee_twist_deg[side]) < 5.0


# ------------------------------------------------------------------ alignment
def _rz(deg):
    t = np.radians(deg)
    return np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1.0]])


def test_vertical_leg_rest_pose_gives_same_anatomy(subject):
    """A copy whose rest pose has vertical legs (CMU's 20 deg femur tilt removed, feet
    turned 30 deg), posed into the same world geometry, gives the same frames."""
    sk, mo = subject
    poses = forward_kinematics(sk, mo, units="m")
    ref = pose_anatomy(sk, poses)
    sk2, poses2 = sk, poses
    for side, deg in (("r", 20.0), ("l", -20.0)):
        names = {side + n for n in LEG_PARTS}
        g = _rz(deg)                          # about the forward axis: femur -> vertical
        sk2 = _rotate_bones(sk2, names, g)
        poses2 = _reposed(poses2, names, g)
        turn = Rotation.from_rotvec([0.0, np.radians(30.0), 0.0]).as_matrix()
        feet = {side + "foot", side + "toes"}
        sk2 = _rotate_bones(sk2, feet, turn)
        poses2 = _reposed(poses2, feet, turn)
    _assert_same_anatomy(pose_anatomy(sk2, replace(poses, rotations=poses2.rotations)), ref)


def test_rotated_skeleton_gives_same_leg_anatomy(subject):
    sk, mo = subject
    poses = forward_kinematics(sk, mo, units="m")
    ref = pose_anatomy(sk, poses)
    g = Rotation.from_rotvec([-0.5, 0.8, 0.2]).as_matrix()
    names = set(sk.bone_names)
    _assert_same_anatomy(pose_anatomy(_rotate_bones(sk, names, g),
                              _reposed(poses, names | {"root"}, g)), ref)


def test_mirrored_motion_gives_mirrored_leg_frames(subject):
    sk, mo = subject
    sk_m, mo_m = _mirror_skeleton(sk), _mirror_motion(mo)
    a = pose_anatomy(sk, forward_kinematics(sk, mo, units="m"))
    am = pose_anatomy(sk_m, forward_kinematics(sk_m, mo_m, units="m"))
    other = {"right": "left", "left": "right", "": ""}
    pts = np.array([[0.01, -0.1, 0.02], [-0.03, 0.01, 0.05]])
    for side in ("", *SIDES):
        for bone in (("pelvis",) if side == "" else LEG_BONES):
            np.testing.assert_allclose(am.origin(side, bone),
                                       a.origin(other[side], bone) @ S, atol=1e-9)
            np.testing.assert_allclose(am.rotation(side, bone),
                                       S @ a.rotation(other[side], bone) @ D, atol=1e-9)
            src = pts @ D if side == "" else pts
            np.testing.assert_allclose(am.to_world(side, bone, pts),
                                       a.to_world(other[side], bone, src) @ S, atol=1e-9)
        if side:
            np.testing.assert_allclose(knee_flexion_rad(am, side),
                                       knee_flexion_rad(a, other[side]), atol=1e-9)


def test_skeleton_without_legs_has_no_leg_frames(subject):
    sk, mo = subject
    keep = tuple(b for b in sk.bones if "foot" not in b.name and "toes" not in b.name)
    names = {b.name for b in keep}
    parents = [b for b in keep]
    sk2 = replace(sk, bones=tuple(parents),
                  hierarchy=tuple((p, tuple(c for c in cs if c in names))
                                  for p, cs in sk.hierarchy if p in names or p == "root"))
    cal = calibrate(sk2)
    assert not cal.has_legs and ("", "thorax") in cal.mounts
    assert calibrate(sk).has_legs
    with pytest.raises(MusclemotionError, match="no CMU-style legs"):
        leg_motion(sk2, right=LegAngles(knee_flexion_deg=30.0))


# ------------------------------------------------------------------ patella, splines
def test_simm_spline_passes_the_knots_and_reproduces_cubics():
    x = np.array([0.0, 0.3, 0.5, 0.9, 1.4, 2.0])
    y = np.array([0.1, -0.2, 0.4, 0.0, 0.3, 0.8])
    np.testing.assert_allclose(M.simm_spline(x, y, x), y, atol=1e-15)
    xs = np.linspace(-0.2, 2.3, 101)
    cub = 0.3 * xs ** 3 - xs ** 2 + 0.5 * xs - 0.1     # FMM end conditions: exact on cubics
    np.testing.assert_allclose(M.simm_spline(x, 0.3 * x ** 3 - x ** 2 + 0.5 * x - 0.1,
                                             xs[(xs >= 0) & (xs <= 2)]),
                               cub[(xs >= 0) & (xs <= 2)], atol=1e-12)
    # continuous first derivative across knots; linear outside
    h = 1e-7
    for k in x[1:-1]:
        left = (M.simm_spline(x, y, k) - M.simm_spline(x, y, k - h)) / h
        right = (M.simm_spline(x, y, k + h) - M.simm_spline(x, y, k)) / h
        assert left == pytest.approx(right, abs=1e-5)
    out = M.simm_spline(x, y, np.array([-1.0, -0.5]))
    assert out[0] - out[1] == pytest.approx(out[1] - y[0], rel=1e-9)
    slope0 = (M.simm_spline(x, y, h) - y[0]) / h             # along the end tangent
    assert (y[0] - out[1]) / 0.5 == pytest.approx(slope0, abs=1e-5)


def test_patella_rides_the_knot_positions_through_a_knee_sweep(subject):
    sk, _ = subject
    t = M.leg_table()
    knots = np.array(t["patella_knots_rad"])
    mo = leg_motion(sk, right=LegAngles(knee_flexion_deg=np.degrees(knots)),
                    left=LegAngles(knee_flexion_deg=np.degrees(knots)))
    anat = pose_anatomy(sk, forward_kinematics(sk, mo, units="m"))
    want = np.column_stack([t["patella_translation_x_m"], t["patella_translation_y_m"],
                            np.full(len(knots), t["patella_translation_z_m"])])
    want = want + np.array(t["patella_in_femur"])
    for side in SIDES:
        np.testing.assert_allclose(knee_flexion_rad(anat, side), knots, atol=1e-10)
        got = anat.to_local(side, "femur", anat.origin(side, "patella"))
        np.testing.assert_allclose(got, want, atol=1e-9)
        rel = np.swapaxes(anat.rotation(side, "femur"), 1, 2) @ anat.rotation(side, "patella")
        if side == "left":
            rel = D @ rel @ D
        ang = np.arctan2(rel[:, 1, 0], rel[:, 0, 0])
        np.testing.assert_allclose(ang, t["patella_rotation_z_rad"], atol=1e-9)
        # flexed, the patella sits below the femoral condyles and behind where it was
        assert got[-1, 0] < got[0, 0] - 0.05


def test_lower_limb_table_matches_the_shared_extraction(anatomy_dir):
    rows = {}
    with open(anatomy_dir / "lower_limb" / "joints_and_frames.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            if r["source_model"] == "laiuhlrich2022":
                rows[r["joint"]] = r

    def vec(joint, col):
        return np.array([float(v) for v in rows[joint][col].split()])

    np.testing.assert_allclose(M.leg("hip_in_pelvis"), vec("hip_r", "location_in_parent_m"))
    np.testing.assert_allclose(M.leg("knee_in_femur"),
                               vec("walker_knee_r", "location_in_parent_m"))
    np.testing.assert_allclose(M.leg("ankle_in_tibia"), vec("ankle_r", "location_in_parent_m"))
    np.testing.assert_allclose(M.leg("mtp_in_calcaneus"), vec("mtp_r", "location_in_parent_m"))
    # the model's default-pose body origins from our chain (pelvis at its 0.93 m)
    frames = M.model_rest_frames()
    o_p = frames["pelvis"][0]
    with open(anatomy_dir / "lower_limb" / "body_frames_default_pose.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            if r["source_model"] != "laiuhlrich2022":
                continue
            name = {"calcn_r": "calcaneus"}.get(r["body"], r["body"].removesuffix("_r"))
            o = np.array([float(v) for v in r["origin_in_ground_m"].split()])
            np.testing.assert_allclose(frames[name][0] - o_p, o - [0.0, 0.93, 0.0],
                                       atol=2e-6)


# ------------------------------------------------------------------ leg_motion
def _check_leg_motion(sk, roll_deg: float) -> None:
    n = 9
    ra = LegAngles(np.linspace(-20, 100, n), np.linspace(-20, 40, n), np.linspace(15, -15, n),
                   np.linspace(0, 120, n), np.linspace(-40, 25, n))
    la = LegAngles(np.linspace(30, 0, n), 10.0, -5.0, np.linspace(90, 0, n), 10.0)
    mo = leg_motion(sk, right=ra, left=la)
    poses = forward_kinematics(sk, mo, units="m")
    anat = pose_anatomy(sk, poses)
    for side, ang in (("right", ra), ("left", la)):
        dm = D if side == "left" else np.eye(3)
        rel = dm @ np.swapaxes(anat.rotation("", "pelvis"), 1, 2) @ anat.rotation(
            side, "femur") @ dm
        eul = Rotation.from_matrix(rel).as_euler("ZXY", degrees=True)   # intrinsic z, x, y
        want = np.column_stack([np.broadcast_to(a, (n,)) for a in
                                (ang.hip_flexion_deg, -np.asarray(ang.hip_abduction_deg),
                                 ang.hip_rotation_deg)])
        np.testing.assert_allclose(eul, want, atol=1e-9)
        np.testing.assert_allclose(np.degrees(_knee_reference(anat, side, _mocap_tibia(
                                       anat, poses, side))),
                                   np.broadcast_to(ang.knee_flexion_deg, (n,)), atol=1e-8)
        ank = dm @ Rotation.from_rotvec(
            np.radians(np.broadcast_to(ang.ankle_dorsiflexion_deg, (n,)))[:, None]
            * M.leg("ankle_axis_in_tibia")).as_matrix() @ dm
        target = _mocap_tibia(anat, poses, side) @ ank
        resid = Rotation.from_matrix(np.swapaxes(target, 1, 2) @ anat.rotation(side, "talus"))
        assert np.degrees(resid.magnitude()).max() < roll_deg
    # standing: the femur frames parallel to the pelvis, knees straight
    st = pose_anatomy(sk, forward_kinematics(sk, leg_motion(sk), units="m"))
    for side in SIDES:
        np.testing.assert_allclose(st.rotation(side, "femur"), st.rotation("", "pelvis"),
                                   atol=1e-12)
        np.testing.assert_allclose(knee_flexion_rad(st, side), 0.0, atol=1e-10)


def test_leg_motion_on_the_sample():
    sk, _ = _sample()
    _check_leg_motion(sk, roll_deg=10.0)


@pytest.mark.shared
def test_leg_motion_on_every_shared_skeleton(asfamc_dir):
    asfs = sorted(asfamc_dir.glob("*/*.asf"))
    done = 0
    for asf in asfs:
        sk = acclaim.read_asf(asf)
        if not _has_body(sk):
            continue
        _check_leg_motion(sk, roll_deg=4.0)
        done += 1
    assert done >= 15


# ------------------------------------------------------------------ proportions
def _proportioned(hip: float = 1.0, tibia: float = 1.0, foot: float = 1.0):
    """The sample with its hip joint bones, tibiae or feet stretched by a factor."""
    sk = acclaim.read_asf(sample_paths()[0])
    f = {"hipjoint": hip, "tibia": tibia, "foot": foot}
    bones = tuple(replace(b, length=b.length * f.get(b.name[1:], 1.0)) for b in sk.bones)
    return replace(sk, bones=bones)


@pytest.mark.parametrize("hip", [0.7, 1.0, 1.4])
def test_hemipelves_keep_the_model_shape_about_the_mocap_hips(hip):
    """Whatever the hip width: each hip centre of the pelvis is the mocap's, the pelvis
    scales as the femur, and the pelvis points outside the midline zone keep the model's
    distances (times that scale) from their own hip centre; the map inverts and the two
    halves never cross."""
    sk = _proportioned(hip=hip)
    cal = calibrate(sk)
    rest = anatomical_rest_pose(sk, cal)
    rp = rest_pose(sk, units="m")
    k = scale_to_metres(sk)[0]
    s_f = np.mean([sk.bone(p + "femur").length * k for p in "rl"]) / M.femur_length_m()
    assert cal.scale("", "pelvis") == pytest.approx(s_f, rel=1e-12)
    rng = np.random.default_rng(5)
    hip_m = M.leg("hip_in_pelvis")
    pts = hip_m + rng.uniform(-0.06, 0.06, (200, 3))
    pts = pts[pts[:, 2] > cal.mount("", "pelvis").spread_zone_m]
    for side in SIDES:
        d = D if side == "left" else np.eye(3)
        j = rp.index(sk.bone(side[0] + "hipjoint").name)
        hip_w = rest.to_world("", "pelvis", d @ hip_m)[0]
        np.testing.assert_allclose(hip_w, rp.ends[0, j], atol=1e-12)
        w = rest.to_world("", "pelvis", pts @ d)[0]
        np.testing.assert_allclose(np.linalg.norm(w - hip_w, axis=1),
                                   s_f * np.linalg.norm(pts - hip_m, axis=1), rtol=1e-12)
    mount = cal.mount("", "pelvis")
    line = np.zeros((401, 3))
    line[:, 2] = np.linspace(-0.2, 0.2, 401)
    z = mount.shape(line)[:, 2]
    assert np.all(np.diff(z) > 0)                                  # monotone: no crossing
    np.testing.assert_allclose(mount.unshape(mount.shape(pts)), pts, atol=1e-12)
    np.testing.assert_allclose(mount.unshape(mount.shape(line)), line, atol=1e-12)


@pytest.mark.parametrize("tibia, foot", [(1.25, 1.0), (1.0, 0.65), (0.85, 1.15)])
def test_knee_and_hindfoot_keep_the_model_shape_for_their_neighbours(tibia, foot):
    """The tibia near the knee scales as the femur, the hindfoot (the heel, behind the
    ankle) as the tibia, while the ankle and the MTP stay on the mocap joints."""
    sk = _proportioned(tibia=tibia, foot=foot)
    cal = calibrate(sk)
    rest = anatomical_rest_pose(sk, cal)
    rp = rest_pose(sk, units="m")
    for side in SIDES:
        s_f, s_t = cal.scale(side, "femur"), cal.scale(side, "tibia")
        knee = M.leg("knee_in_tibia")
        near = knee + np.array([0.0, -1e-3, 0.0])
        kw, nw = rest.to_world(side, "tibia", np.stack([knee, near]))[0]
        assert np.linalg.norm(nw - kw) == pytest.approx(s_f * 1e-3, rel=1e-3)
        ja = rp.index(sk.bone(side[0] + "foot").name)
        heel = M.leg("subtalar_in_talus") + np.array([-0.03, 0.0, 0.0])  # behind the ankle
        ankle = rest.joint_centre(side, "ankle")[0]
        hw = rest.to_world(side, "talus", heel)[0]
        assert np.linalg.norm(hw - ankle) == pytest.approx(s_t * np.linalg.norm(heel),
                                                          rel=1e-12)
        assert np.linalg.norm(rest.joint_centre(side, "mtp")[0] - ankle) == pytest.approx(
            np.linalg.norm(rp.ends[0, ja] - rp.starts[0, ja]), rel=1e-12)
        for bone in ("tibia", "talus", "calcaneus"):
            m = cal.mount(side, bone)
            p = np.random.default_rng(2).uniform(-0.1, 0.1, (50, 3))
            np.testing.assert_allclose(m.unshape(m.shape(p)), p, atol=1e-12)
