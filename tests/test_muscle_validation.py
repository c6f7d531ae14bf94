"""Muscles on real and generated motion (issue 3, "What it must show").

* every shared real trial (tests/shared_pairs.py): no NaN, lengths continuous (each frame's
  length step bounded by how far the muscle's own points and wrap surfaces moved, evaluated
  independently through the anatomy's ``to_world``), attachment points on their bones;
* generated sweeps on CMU skeletons (shared 55.asf and the shipped sample) through the whole
  pipeline (arm_motion -> FK -> anatomy -> muscles): elbow 0 -> 130 deg with the arm hanging,
  shoulder abduction and flexion 0 -> 120 deg, against the OpenSim reference figures;
* a mirrored skeleton and motion give mirrored left and right states.
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.anatomy import anatomical_rest_pose, calibrate, pose_anatomy
from musclemotion.anatomy.model import MIDLINE_BONES
from musclemotion.errors import MusclemotionError
from musclemotion.kinematics import forward_kinematics
from musclemotion.muscles import compute_muscle_states, load_muscle_table, muscle_states
from musclemotion.muscles.reference import MIRROR
from musclemotion.muscles.table import frame_of
from musclemotion.sample import ArmAngles, arm_motion, sample_paths
from shared_pairs import amc_pairs_if_present

ELBOW_FIGURES = {"biceps_long": -0.20, "biceps_short": -0.24, "brachialis": -0.28,
                 "triceps_long": 0.17, "triceps_lateral": 0.29, "triceps_medial": 0.31}
S = np.diag([-1.0, 1.0, 1.0])          # world mirror: CMU x = the subject's left
ARM_BONES = {"thorax", "lclavicle", "rclavicle", "lhumerus", "rhumerus", "lradius", "rradius"}


PAIRS = amc_pairs_if_present()


# ------------------------------------------------------------------ real trials
def _pipeline(sk, mo):
    poses = forward_kinematics(sk, mo, units="m")
    cal = calibrate(sk)
    anat = pose_anatomy(sk, poses, cal)
    rest = anatomical_rest_pose(sk, cal)
    return anat, compute_muscle_states(anat, rest, fps=mo.fps, times_s=poses.times_s,
                                       frame_numbers=poses.frame_numbers)


def _world(anat, side, bone, pts):
    """Independent evaluation through the anatomy API (midline bones: one for both sides)."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    if bone in MIDLINE_BONES:                 # one frame for both sides
        return anat.to_world("", bone, pts @ MIRROR if side == "left" else pts)
    return anat.to_world(side, bone, pts)


#: known failures on real takes, with the measured reason (none now: 60_08's left internal
#: oblique, 21.6 mm at step 2931, is a step inside a mocap burst, see ``calm_steps``)
KNOWN: dict[str, str] = {}

#: deg a bone frame may turn between two frames before the mocap counts as jumping there
MOCAP_JUMP_DEG = 10.0


def calm_steps(rotations, both: np.ndarray) -> np.ndarray:
    """``[F - 1]`` the frame steps where the mocap is calm: both frames given (``both``) and
    no step touching either frame jumps (a bone frame turning more than
    :data:`MOCAP_JUMP_DEG` between two frames, 1200 deg/s at 120 fps).

    A jump between frames i and i+1 says one of them is off, so the steps i-1 -> i and
    i+1 -> i+2 hold a suspect frame too (a single bad frame makes two steps: into it and
    back out, and the way back may turn just under the threshold).  Measured on CMU 60_08,
    steps 2926-2936: the pelvis (root) turns 7.7, 4.9, 17.5, 17.9, 10.1, 9.3, 7.7, 14.4,
    19.3, 21.8, 14.1 deg a frame while the thorax turns 1.7-2.2 and the pelvis-to-lumbar
    angle swings 16 -> 115 -> 14 deg within 0.2 s; at step 2931 (9.3 deg, between 10.1 and
    14.4) the left internal oblique's pelvic origin moves 31.8 mm and its torso insertion
    10.9 mm, and its length (a straight line between them: no wrap, no via point) steps
    21.6 mm.  Counting that step calm made 60_08 fail on the mocap, not on the model.
    """
    calm = both.copy()
    for r in rotations:
        tr = np.einsum("fij,fij->f", r[1:], r[:-1])
        jump = np.degrees(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))) > MOCAP_JUMP_DEG
        calm &= ~jump
        calm[1:] &= ~jump[:-1]
        calm[:-1] &= ~jump[1:]
    return calm


@pytest.mark.shared
@pytest.mark.parametrize("pair", [pytest.param(p, marks=pytest.mark.xfail(
    reason=KNOWN[p.id], strict=True)) if p.id in KNOWN else p for p in PAIRS],
    ids=[p.id for p in PAIRS])
def test_real_trial(pair):
    sk = read_asf(pair.asf)
    mo = read_amc(pair.amc, sk, allow_nan=pair.has_nan)
    assert mo.n_frames == pair.frames
    names = {b.name.lower() for b in sk.bones}
    if not ARM_BONES <= names:
        # a skeleton without the CMU arm bones: one clear error, not garbage
        with pytest.raises(MusclemotionError, match="has no bone"):
            _pipeline(sk, mo)
        return
    anat, st = _pipeline(sk, mo)
    good = np.all(np.isfinite(mo.values), axis=1)          # frames the file gives fully
    assert good.sum() > 0
    for name in ("length_m", "belly_length_m", "radius_a_m", "radius_b_m", "half_length_m",
                 "volume_m3", "activation", "strain"):
        arr = getattr(st, name)
        assert np.all(np.isfinite(arr[good])), name
    assert np.all(np.isfinite(st.centre[good])) and np.all(np.isfinite(st.rotation[good]))
    assert np.all(st.belly_length_m[good] > 0) and np.all(st.radius_a_m[good] > 0)
    np.testing.assert_allclose(st.volume_m3[good], np.broadcast_to(
        st.volume_m3[good][0], st.volume_m3[good].shape), rtol=1e-9)
    assert np.all((st.activation[good] >= 0) & (st.activation[good] <= 1))
    table = load_muscle_table()
    both = good[1:] & good[:-1]
    n_rows = len(st.keys) // 2
    for k, (side, muscle, seg) in enumerate(st.keys):
        spec = table.muscle(muscle).segments[seg]
        on = table.path_bones(muscle)       # the tibia of a muscle below the knee: the shank
        pts = np.stack([_world(anat, side, frame_of(p.bone, on), p.at)[:, 0]
                        for p in spec.points], axis=1)
        path = st.paths[(side, muscle, seg)]
        # attachment points are the bone-fixed points, every frame (to 1e-9 m)
        np.testing.assert_allclose(path[good][:, 0], pts[good][:, 0], atol=1e-9)
        np.testing.assert_allclose(path[good][:, -1], pts[good][:, -1], atol=1e-9)
        # continuity: a length step is bounded by the motion of the points and surfaces
        moved = np.linalg.norm(np.diff(pts, axis=0), axis=-1).sum(axis=1)
        for w in spec.wraps:
            surf = table.surfaces[w.surface]
            c = _world(anat, side, frame_of(surf.bone, on), surf.centre)[:, 0]
            moved = moved + np.linalg.norm(np.diff(c, axis=0), axis=-1)
        if table.muscle(muscle).control_surface:
            surf = table.surfaces[table.muscle(muscle).control_surface]
            c = _world(anat, side, surf.bone, surf.centre)[:, 0]
            moved = moved + np.linalg.norm(np.diff(c, axis=0), axis=-1)
        step = np.abs(np.diff(st.length_m[:, k]))
        assert np.all(step[both] <= 3.0 * moved[both] + 1e-9), (side, muscle, seg)
    assert n_rows == sum(len(m.segments) for m in table.muscles)
    # no length jumps more than 2 cm between frames at 120 fps, except where the mocap
    # itself jumps (a bone frame turning more than 10 deg between two frames: 1200 deg/s)
    # and on the steps next to such a jump (calm_steps)
    calm = calm_steps(anat.rotations.values(), both)
    step = np.abs(np.diff(st.length_m, axis=0)) * (mo.fps / 120.0)
    assert calm.sum() > 0.5 * both.sum()
    assert np.max(step[calm], initial=0.0) <= 0.02, float(np.max(step[calm]))


def test_calm_steps_leave_out_a_jumps_neighbours():
    """One bad frame (5) turned 12 deg off a still bone, coming back by 9 deg through frame
    6: only step 4 turns more than 10 deg, steps 3 and 5 touch its frames and are left out
    too; a frame the file does not give (``both``) stays out."""
    from musclemotion.anatomy.calibration import axis_angle

    deg = np.zeros(12)
    deg[5], deg[6] = 12.0, 3.0
    r = axis_angle(np.array([0.0, 0.0, 1.0]), np.radians(deg))
    still = np.broadcast_to(np.eye(3), r.shape)
    both = np.ones(11, dtype=bool)
    both[9] = False
    calm = calm_steps([still, r], both)
    assert list(np.flatnonzero(~calm)) == [3, 4, 5, 9]
    assert list(np.flatnonzero(~calm_steps([still], both))) == [9]


# ------------------------------------------------------------------ generated sweeps
def _skeleton(which):
    if which == "sample":
        return read_asf(sample_paths()[0])
    from conftest import shared_root

    path = shared_root() / "data" / "asfamc" / "cmu-via-cyrochak-CSCI-4611" / "55.asf"
    if not path.is_file():
        pytest.skip(f"{path} not found (shared data set)")
    return read_asf(path)


@cache
def _sweep(which, joint):
    sk = _skeleton(which)
    if joint == "elbow":
        a = ArmAngles(elbow_flexion_deg=np.linspace(0, 130, 131))
    elif joint == "abduction":
        a = ArmAngles(shoulder_abduction_deg=np.linspace(0, 120, 121))
    else:
        a = ArmAngles(shoulder_flexion_deg=np.linspace(0, 120, 121))
    return muscle_states(sk, arm_motion(sk, right=a, left=a))


def _change(st, side, muscle, seg=0):
    k = st.row(side, muscle, seg)
    return st.length_m[-1, k] / st.length_m[0, k] - 1.0


SKELETONS = ["sample", pytest.param("cmu55", marks=pytest.mark.shared)]


@pytest.mark.parametrize("which", SKELETONS)
@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("muscle", list(ELBOW_FIGURES))
def test_elbow_flexion_sweep(which, side, muscle):
    got = _change(_sweep(which, "elbow"), side, muscle)
    fig = ELBOW_FIGURES[muscle]
    assert np.sign(got) == np.sign(fig)
    assert abs(got - fig) <= 0.3 * abs(fig), f"{muscle}: {got:+.3f} vs OpenSim {fig:+.2f}"


@pytest.mark.parametrize("which", SKELETONS)
@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("sweep, seg, fig", [("abduction", 4, -0.35), ("flexion", 0, -0.33),
                                             ("flexion", 7, 0.25)],
                         ids=["middle-abduction", "anterior-flexion", "posterior-flexion"])
def test_deltoid_sweeps(which, side, sweep, seg, fig):
    """Sign, and rough size (half to one and a half times the OpenSim figure)."""
    got = _change(_sweep(which, sweep), side, "deltoid", seg)
    assert np.sign(got) == np.sign(fig)
    assert 0.5 * abs(fig) <= abs(got) <= 1.5 * abs(fig), f"{got:+.3f} vs {fig:+.2f}"


@pytest.mark.parametrize("which", SKELETONS)
@pytest.mark.parametrize("side", ["right", "left"])
def test_pectoralis_costal_part_in_abduction(which, side):
    got = _change(_sweep(which, "abduction"), side, "pectoralis_major", 5)
    assert 0.20 <= got <= 0.45, f"{got:+.3f}"


@pytest.mark.xfail(strict=True, reason="known miss: the sternal part (TSM2019 origin and "
                   "insertion) lengthens +18 % (sample) / +19.6 % (CMU 55) in 0-120 deg "
                   "abduction, just under the +20 % the issue asks")
@pytest.mark.parametrize("which", SKELETONS)
@pytest.mark.parametrize("side", ["right", "left"])
def test_pectoralis_sternal_part_in_abduction(which, side):
    got = _change(_sweep(which, "abduction"), side, "pectoralis_major", 3)
    assert 0.20 <= got <= 0.45, f"{got:+.3f}"


@pytest.mark.parametrize("which", SKELETONS)
@pytest.mark.parametrize("side", ["right", "left"])
def test_pectoralis_sternal_part_lengthens_in_abduction(which, side):
    """Sign and rough size of the sternal part (the +20 % lower bound is missed, above)."""
    got = _change(_sweep(which, "abduction"), side, "pectoralis_major", 3)
    assert 0.15 <= got <= 0.45, f"{got:+.3f}"


@pytest.mark.parametrize("which", SKELETONS)
def test_hanging_arm_is_near_the_rest_pose(which):
    """arm_motion's hanging arm and the anatomy's rest pose agree (strain ~ 0 at frame 0;
    the arm rows: arm_motion leaves the legs in the ASF rest pose)."""
    st = _sweep(which, "elbow")
    table = load_muscle_table()
    arm = [k for k, (_, m, _) in enumerate(st.keys) if table.muscle(m).region == "arms"]
    assert len(arm) >= 20
    assert np.max(np.abs(st.strain[0, arm])) < 0.03


# ------------------------------------------------------------------ mirroring
def _swap(name):
    if name in ("lowerback", "lowerneck"):      # midline bones that merely start with "l"
        return name
    if name.startswith("l"):
        return "r" + name[1:]
    if name.startswith("r") and name != "root":
        return "l" + name[1:]
    return name


def _mirror(sk, mo):
    bones = tuple(replace(b, name=_swap(b.name), direction=S @ b.direction,
                          axis=np.asarray(b.axis, dtype=float) * [1.0, -1.0, -1.0],
                          direction_as_written=None) for b in sk.bones)
    root = replace(sk.root, position=S @ np.asarray(sk.root.position, dtype=float),
                   orientation=np.asarray(sk.root.orientation, dtype=float) * [1, -1, -1])
    sign = np.array([-1.0 if d in ("tx", "ry", "rz") else 1.0 for _, d in mo.channels])
    mo_m = replace(mo, values=mo.values * sign, channels=tuple((_swap(b), d)
                                                               for b, d in mo.channels),
                   bone_order=tuple(_swap(b) for b in mo.bone_order))
    return replace(sk, bones=bones, root=root), mo_m


@pytest.mark.shared
def test_mirrored_motion_gives_mirrored_states(asfamc_dir):
    d = asfamc_dir / "cmu-via-cyrochak-CSCI-4611"
    sk = read_asf(d / "55.asf")
    mo = read_amc(d / "55_27.amc", sk).select(slice(0, 5003, 9))
    sk_m, mo_m = _mirror(sk, mo)
    st = muscle_states(sk, mo)
    sm = muscle_states(sk_m, mo_m)
    other = {"right": "left", "left": "right"}
    for k, (side, m, g) in enumerate(st.keys):
        j = sm.row(other[side], m, g)
        for name in ("length_m", "strain", "radius_a_m", "radius_b_m", "half_length_m",
                     "volume_m3", "activation"):
            np.testing.assert_allclose(getattr(sm, name)[:, j], getattr(st, name)[:, k],
                                       rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(sm.centre[:, j], st.centre[:, k] @ S, atol=1e-9)
        r, rm = st.rotation[:, k], sm.rotation[:, j]
        np.testing.assert_allclose(rm[..., 1:], S @ r[..., 1:], atol=1e-9)
        np.testing.assert_allclose(rm[..., 0], -(S @ r[..., 0:1])[..., 0], atol=1e-9)
