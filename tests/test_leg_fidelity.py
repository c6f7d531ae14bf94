"""The leg muscles on mocap skeletons against OpenSim (LaiUhlrich2022): the issue's sweeps
made by leg_motion, every fusiform leg muscle's relative length change and -dL/dtheta
against the reference curves OpenSim computed on the model (shared/data/anatomy/reference).

Tolerances as the issue states them (+-30%; the +-10% goal is reported in README and
docs/leg_muscles_mocap.md).  Where a subject's proportions differ from the model's the
changes follow the proportions, and the tests say where, by rules measured on the
subject's own calibration (never by naming files):

* ankle: a foot (ankle -> ball) under 0.8 of the model's scales the calcaneal lever arm
  (the triceps surae's changes shrink with it, e.g. soleus -6.3% vs -9.4% at 0.64);
* hip abduction: the pelvis is scaled by the geometric mean of its hip-width ratio and
  the femur ratio, so where those differ by more than 20% the model's hip centres sit
  medial (or lateral) of the mocap's by up to 1.6 cm, which moves the medial muscles'
  adduction lever arms by as much.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from musclemotion import acclaim
from musclemotion.anatomy import calibrate
from musclemotion.sample import sample_paths
from musclemotion.sample.leg_fidelity import (
    MIN_CHANGE,
    SWEEPS,
    arm_misses,
    change_misses,
    compare,
)

TOL = 0.30
#: changes smaller than this (relative) are not held to the +-30% (3.3% against 3.0% is
#: 10% off; the issue's examples are 10% and more)
MIN_TESTED = 0.05
MULTI = ("gluteus", "adductor_magnus")


def _body(sk) -> bool:
    names = {b.lower() for b in sk.bone_names}
    return {"thorax", "rhumerus", "rfemur", "rfoot"} <= names


@cache
def _results(asf: str, anatomy_dir: str):
    sk = acclaim.read_asf(asf)
    return sk, compare(sk, anatomy_dir)


def _allowed(sk, sweep: str) -> bool:
    """Whether the subject's proportions excuse misses in ``sweep`` (module docstring)."""
    cal = calibrate(sk)
    if sweep == "ankle_dorsiflexion":
        return min(cal.scale(s, "talus") for s in ("right", "left")) < 0.8
    if sweep == "hip_abduction":
        width = cal.subject_lengths_m[("", "pelvis")] / cal.model_lengths_m[("", "pelvis")]
        femur = np.mean([cal.scale(s, "femur") for s in ("right", "left")])
        return abs(np.log(width / femur)) > np.log(1.2)
    return False


def _change_misses(results, sweep):
    out = []
    for c in results:
        if c.sweep != sweep or c.key.startswith(MULTI):
            continue
        out += [(c.key, round(o, 4), round(t, 4)) for o, t in change_misses(c, TOL)
                if abs(t) >= MIN_TESTED]
    return out


def _check(sk, results, sweep, *, arms: bool) -> None:
    tested = [c for c in results if c.sweep == sweep and not c.key.startswith(MULTI)]
    moving = [c for c in tested if max(abs(t) for _, t in c.changes) >= MIN_TESTED]
    assert moving or sweep == "hip_abduction", "the sweep moves no fusiform muscle"
    bad = _change_misses(results, sweep)
    if _allowed(sk, sweep):
        return
    assert not bad, bad
    if arms:
        worst = [(c.key, m) for c in moving for m in arm_misses(c, TOL)]
        assert not worst, worst


def test_leg_fidelity_on_the_sample(anatomy_dir):
    sk, res = _results(str(sample_paths()[0]), str(anatomy_dir))
    for sweep in SWEEPS:
        _check(sk, res, sweep, arms=sweep != "ankle_dorsiflexion")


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
            if sweep == "ankle_dorsiflexion":          # the whole sweep, -40 -> +25
                o = (1 + c.changes[1][0]) / (1 + c.changes[0][0]) - 1
                t = (1 + c.changes[1][1]) / (1 + c.changes[0][1]) - 1
            elif sweep == "hip_flexion":
                o = (1 + c.changes[1][0]) / (1 + c.changes[0][0]) - 1
                t = (1 + c.changes[1][1]) / (1 + c.changes[0][1]) - 1
            else:
                o, t = c.changes[1]
            assert abs(t) > MIN_CHANGE
            assert abs(o - t) <= TOL * abs(t), (sweep, key, o, t)


@pytest.mark.shared
def test_leg_fidelity_on_every_shared_skeleton(asfamc_dir, anatomy_dir):
    asfs = [a for a in sorted(asfamc_dir.glob("*/*.asf")) if _body(acclaim.read_asf(a))]
    assert len(asfs) >= 15
    excused = {s: 0 for s in SWEEPS}
    arm_total = arm_bad = 0
    for asf in asfs:
        sk, res = _results(str(asf), str(anatomy_dir))
        for sweep in SWEEPS:
            _check(sk, res, sweep, arms=False)
            excused[sweep] += _allowed(sk, sweep) and bool(_change_misses(res, sweep))
        # moment arms (sized to the subject) over the knee and hip-flexion sweeps
        for c in res:
            if c.key.startswith(MULTI) or c.sweep not in ("knee_flexion",
                                                         "knee_flexion_hip90",
                                                         "hip_flexion"):
                continue
            arm_total += len(c.arms)
            arm_bad += len(arm_misses(c, TOL))
    # the rules excuse only the sweeps they are about, and not everywhere
    assert excused["knee_flexion"] == excused["hip_flexion"] == 0
    assert excused["hip_abduction"] < len(asfs) and excused["ankle_dorsiflexion"] <= 4
    assert arm_bad <= 0.05 * arm_total, (arm_bad, arm_total)
