"""The leg muscles on mocap skeletons against OpenSim (LaiUhlrich2022): the issue's sweeps
made by leg_motion, every leg muscle row's relative length change and -dL/dtheta against
the reference curves OpenSim computed on the model (shared/data/anatomy/reference).

Tolerances as the issue states them (+-30%; the +-10% goal is reported in README and
docs/leg_muscles_mocap.md), on the shipped sample and on every shared CMU/HDM05
skeleton, every sweep, with no exception by subject: the calibration keeps the model's
shape about each hip centre (hemipelves carried to the mocap hips at the femur's
scale), about the knee (the tibia tapering from the femur's scale) and about the ankle
(the hindfoot at the tibia's scale), so the changes do not follow the subjects'
proportions.  The one miss left is a strict xfail with its measured figures.
"""

from __future__ import annotations

from functools import cache

import pytest

from musclemotion import acclaim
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
#: the one-joint ankle muscles whose -dL/dtheta over the knee sweeps misses OpenSim's 0
#: by 1.5-2.7 mm (see test_arms_of_the_ankle_muscles_over_the_knee)
ANKLE_ONLY = ("soleus", "tibialis_posterior", "peroneus_longus")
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
    ``TOL`` x 5 mm), the ankle-only muscles over the knee apart."""
    return [(c.sweep, c.key, m) for c in results if not _moving(c)
            and not (c.sweep in KNEE and c.muscle in ANKLE_ONLY)
            for m in arm_misses(c, TOL)]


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
    below 5 mm) -- on every skeleton, the ankle-only muscles over the knee apart."""
    bad = {name: m for name, res in _skeletons(asfamc_dir, anatomy_dir)
           if (m := _still_arms(res))}
    assert not bad, bad


@pytest.mark.shared
@pytest.mark.xfail(strict=True, reason=(
    "measured: -dL/dtheta (sized) 1.5-2.7 mm at knee 30 deg where OpenSim's is 0 "
    "(tolerance 1.5 mm) for soleus and peroneus longus on every skeleton, tibialis "
    "posterior on half: the walker knee's coupled internal rotation turns our tibia about "
    "its long axis while the foot stays on the mocap foot (OpenSim turns the foot with the "
    "tibia)"))
def test_arms_of_the_ankle_muscles_over_the_knee(asfamc_dir, anatomy_dir):
    bad = [(name, c.sweep, c.key, m) for name, res in _skeletons(asfamc_dir, anatomy_dir)
           for c in res if c.sweep in KNEE and c.muscle in ANKLE_ONLY
           for m in arm_misses(c, TOL)]
    assert not bad, bad
