"""The leg muscles on mocap skeletons against OpenSim (LaiUhlrich2022): the issue's sweeps
made by leg_motion, every leg muscle row's relative length change and -dL/dtheta against
the reference curves OpenSim computed on the model (shared/data/anatomy/reference).

Tolerances as the issue states them (+-30%; the +-10% goal is reported in README and
docs/leg_muscles_mocap.md), on the shipped sample and on every shared CMU/HDM05
skeleton, every sweep, with no exception by subject: the calibration keeps the model's
shape about each hip centre (hemipelves carried to the mocap hips at the femur's
scale), about the knee (the tibia tapering from the femur's scale) and about the ankle
(the hindfoot at the tibia's scale), so the changes do not follow the subjects'
proportions.  The rows that cross only the ankle (or only the hip) keep their length over
the knee sweeps as OpenSim's do (the walker knee's coupled tibial rotation and translation
move only the geometry that crosses the knee; the ankle's rides on the mocap shank and
foot), also on a real take whose knee alone is moved.
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from musclemotion import acclaim
from musclemotion.anatomy import anatomical_rest_pose, calibrate, pose_anatomy
from musclemotion.kinematics import forward_kinematics
from musclemotion.muscles import compute_muscle_states
from musclemotion.sample import sample_paths
from musclemotion.sample.leg_fidelity import (
    MIN_CHANGE,
    PARTS,
    SWEEPS,
    arm_misses,
    change_misses,
    compare,
    read_reference,
)

TOL = 0.30
#: changes smaller than this (relative) are not held to the +-30% (3.3% against 3.0% is
#: 10% off; the issue's examples are 10% and more)
MIN_TESTED = 0.05
KNEE = ("knee_flexion", "knee_flexion_hip90")


def _body(sk) -> bool:
    names = {b.lower() for b in sk.bone_names}
    return {"thorax", "rhumerus", "rfemur", "rfoot"} <= names


@cache
def _results(asf: str, anatomy_dir: str):
    sk = acclaim.read_asf(asf)
    return sk, compare(sk, anatomy_dir)


def _skeletons(asfamc_dir, anatomy_dir):
    asfs = [a for a in sorted(asfamc_dir.glob("*/*.asf")) if _body(acclaim.read_asf(a))]
    assert len(asfs) >= 15
    return [(a.stem, _results(str(a), str(anatomy_dir))[1]) for a in asfs]


def _moving(c) -> bool:
    return max(abs(t) for _, t in c.changes) >= MIN_TESTED


def _misses(results, sweep):
    """The change misses (+-30%) of every leg row over ``sweep`` and the -dL/dtheta misses
    of the rows it moves."""
    tested = [c for c in results if c.sweep == sweep]
    moving = [c for c in tested if _moving(c)]
    assert moving or sweep == "hip_abduction", "the sweep moves no fusiform muscle"
    changes = [(c.key, round(o, 4), round(t, 4)) for c in tested
               for o, t in change_misses(c, TOL) if abs(t) >= MIN_TESTED]
    arms = [(c.key, m) for c in moving for m in arm_misses(c, TOL)]
    return changes, arms


def _still_arms(results):
    """-dL/dtheta misses of the rows a sweep does not move (OpenSim's arm near 0, held to
    ``TOL`` x 5 mm)."""
    return [(c.sweep, c.key, m) for c in results if not _moving(c)
            for m in arm_misses(c, TOL)]


@cache
def _still_over_the_knee(anatomy_dir: str) -> frozenset[str]:
    """The reference keys whose OpenSim length does not change at all over both knee
    sweeps (the muscles that cross only the hip or only the ankle)."""
    refs = [read_reference(anatomy_dir, s) for s in KNEE]
    return frozenset(k for k in refs[0].length_m
                     if all(np.ptp(r.length_m[k]) < 1e-9 for r in refs))


def test_leg_fidelity_on_the_sample(anatomy_dir):
    _, res = _results(str(sample_paths()[0]), str(anatomy_dir))
    for sweep in SWEEPS:
        assert _misses(res, sweep) == ([], []), sweep


def test_issue_figures_on_the_sample(anatomy_dir):
    """The issue's examples: knee 0 -> 120 deg (rectus femoris +14.6%, vasti +22.5 to
    +24.3%, hamstrings -14 to -21%, gastrocnemii -10%), hip -20 -> 100 (hamstrings +24 to
    +26%, iliacus -37%), ankle (soleus +16%, tibialis anterior -14%), each within +-30%
    of OpenSim's own change over the same sweep (taken from the reference file)."""
    _, res = _results(str(sample_paths()[0]), str(anatomy_dir))
    by = {(c.sweep, c.key): c for c in res}
    for sweep, keys in (("knee_flexion", ("rectus_femoris", "vastus_lateralis",
                                          "vastus_medialis", "vastus_intermedius",
                                          "biceps_femoris_long", "semitendinosus",
                                          "gastrocnemius_medial", "gastrocnemius_lateral")),
                        ("hip_flexion", ("biceps_femoris_long", "semitendinosus", "iliacus")),
                        ("ankle_dorsiflexion", ("soleus", "tibialis_anterior"))):
        for key in keys:
            c = by[(sweep, key)]
            if sweep in ("ankle_dorsiflexion", "hip_flexion"):      # the whole sweep
                o = (1 + c.changes[1][0]) / (1 + c.changes[0][0]) - 1
                t = (1 + c.changes[1][1]) / (1 + c.changes[0][1]) - 1
            else:
                o, t = c.changes[1]
            assert abs(t) > MIN_CHANGE
            assert abs(o - t) <= TOL * abs(t), (sweep, key, o, t)


@pytest.mark.shared
@pytest.mark.parametrize("sweep", list(SWEEPS))
def test_leg_fidelity_on_every_shared_skeleton(asfamc_dir, anatomy_dir, sweep):
    """Every leg row's change (fusiform and the multi-belly segments) within +-30% of
    OpenSim's and the -dL/dtheta (sized to the subject) of every row the sweep moves, at
    three angles, on every shared skeleton."""
    bad = {name: m for name, res in _skeletons(asfamc_dir, anatomy_dir)
           if (m := _misses(res, sweep)) != ([], [])}
    assert not bad, bad


@pytest.mark.shared
def test_arms_of_the_rows_a_sweep_does_not_move(asfamc_dir, anatomy_dir):
    """Where OpenSim's change is small, -dL/dtheta stays near OpenSim's (within 1.5 mm
    below 5 mm) -- on every skeleton."""
    bad = {name: m for name, res in _skeletons(asfamc_dir, anatomy_dir)
           if (m := _still_arms(res))}
    assert not bad, bad


def _keep_still(results, still):
    """The rows of ``still`` (reference keys) whose change or -dL/dtheta over a knee sweep
    is not 0 (1e-9 relative, 1e-6 m)."""
    return [(c.sweep, c.key, c.changes, c.arms) for c in results
            if c.sweep in KNEE and c.key in still
            and (max(abs(o) for o, _ in c.changes) > 1e-9
                 or max(abs(o) for _, o, _ in c.arms) > 1e-6)]


def test_rows_opensim_keeps_still_over_the_knee_keep_their_length(anatomy_dir):
    """The muscles crossing only the ankle (soleus, tibialis anterior and posterior,
    peroneus longus) or only the hip keep their length over the knee sweeps, as OpenSim's
    (before: soleus and peroneus longus -dL/dtheta 2.7 and -3.0 mm at knee 30 deg on the
    sample, the walker knee's coupled rotation turning their tibial ends only)."""
    _, res = _results(str(sample_paths()[0]), str(anatomy_dir))
    still = _still_over_the_knee(str(anatomy_dir))
    assert {"soleus", "tibialis_anterior", "tibialis_posterior", "peroneus_longus"} <= still
    tested = [c for c in res if c.sweep in KNEE and c.key in still]
    assert len(tested) >= 2 * 10
    assert _keep_still(res, still) == []


@pytest.mark.shared
def test_rows_opensim_keeps_still_over_the_knee_on_every_shared_skeleton(asfamc_dir,
                                                                         anatomy_dir):
    still = _still_over_the_knee(str(anatomy_dir))
    bad = {name: m for name, res in _skeletons(asfamc_dir, anatomy_dir)
           if (m := _keep_still(res, still))}
    assert not bad, bad


def test_a_real_take_whose_knees_alone_move(anatomy_dir):
    """The shipped take with both knees bent 25 deg further (each tibia's hinge channel
    offset, every other channel as recorded): the rows OpenSim keeps still over the knee
    keep their length in every frame (the foot's pose is the take's), the rows crossing
    the knee change."""
    asf, amc = sample_paths()
    sk = acclaim.read_asf(asf)
    mo = acclaim.read_amc(amc, sk)
    values = mo.values.copy()
    bent = 0
    for c, (bone, dof) in enumerate(mo.channels):
        if bone.lower() in ("rtibia", "ltibia") and dof in ("rx", "ry", "rz"):
            values[:, c] += 25.0 if mo.angle_unit == "deg" else np.radians(25.0)
            bent += 1
    assert bent == 2
    cal = calibrate(sk)
    rest = anatomical_rest_pose(sk, cal)
    states = [compute_muscle_states(pose_anatomy(sk, forward_kinematics(sk, m, units="m"),
                                                 cal), rest)
              for m in (mo, replace(mo, values=values))]
    still = _still_over_the_knee(str(anatomy_dir))
    kept = moved = 0
    for side in ("right", "left"):
        for m in states[0].muscles_in("legs"):
            for seg, key in enumerate(PARTS.get(m, (m,))):
                k = states[0].row(side, m, seg)
                d = np.abs(states[1].length_m[:, k] - states[0].length_m[:, k]).max()
                if key in still:
                    assert d < 1e-9, (side, m, seg, d)
                    kept += 1
                elif key.startswith(("semi", "biceps_femoris", "gastrocnemius", "vastus")):
                    assert d > 5e-3, (side, m, seg, d)
                    moved += 1
    assert kept >= 2 * 10 and moved >= 2 * 7
