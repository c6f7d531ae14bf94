"""Belly centres move with their bones: no frame-to-frame pop (the wrap-side flip).

A belly centre lies on its musculotendon path, whose bone-fixed points (origin, via points,
insertion) each move with a bone; a point at a fixed share of a straight piece between two
of them has a second difference in time that is the same share of theirs, so what the path
adds beyond the largest of theirs (its wrap sliding over a surface, the belly shifting along
it) is smooth.  A wrap that flips to the other side of a sphere moves the centre by up to
the sphere's diameter (54 mm for the humeral head) in one frame while the length stays
continuous.  The bound: per frame and segment, |d2 centre| - max over the path's bone-fixed
points |d2 point| <= 6 mm at 120 fps (scaled by (120 / fps)^2); on the sample, every muscle
stays below 3.5 mm (34.6 mm for deltoid 7 before the sphere ease, see below).

Only the path's ends were the reference until branch bellypop: the gluteus maximus then
"popped" by 7.3-12.8 mm on 143_35, 55_27, 01_01 and 17_10 while it exceeded its own via
points' second difference by at most 1.3 mm (the pelvic and femoral via points accelerate
more than the origin and insertion in the take's fastest frames: no wrap there wraps),
and the biceps (whose path runs over seven humeral via points) by 3.7-7.2 of its 11.6-14.6
mm on 05_02 and 143_35.

Measured on branch bellypop (mm, the largest excess and its segment); the causes:
sphere = the humeral head wrap flips sides where the via-insertion leg passes its centre
(belly on the path jumps, length continuous); seed = the segment frame's height axis (the
seed's neighbour cross product) turns by 80-175 deg in a frame where the insertion comes
into line with the neighbouring origins (path smooth, the offset belly moves).

Branch wrapflip eases the sphere wrap (``wrapping.SPHERE_EASE``): a leg passing within half
the radius of the centre wraps a sphere shrunk in proportion to its distance, so the path
passes through the head instead of flipping round it; the sample's deltoid 7 went from
34.6 mm to below the sample's other muscles (worst now 3.5 mm, left deltoid 2).
"""

from __future__ import annotations

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.anatomy import pose_anatomy
from musclemotion.errors import MusclemotionError
from musclemotion.geometry.build import layered_muscle_states
from musclemotion.kinematics import forward_kinematics
from musclemotion.muscles import load_muscle_table, wrapping
from musclemotion.muscles.reference import MIRROR
from musclemotion.muscles.table import MIDLINE_BONES
from musclemotion.sample import sample_paths
from shared_pairs import amc_pairs_if_present

#: mm per frame^2 at 120 fps: the largest second difference a belly centre may add to its
#: path ends'
BOUND_MM = 6.0
#: deg a bone frame may turn between two frames before the mocap counts as jumping there
MOCAP_JUMP_DEG = 10.0

#: takes whose largest excess is measured above the bound (mm, segment, cause; branch
#: bellypop, re-measured on branch wrapflip; mocap jump frames left out), see the module
#: docstring for the causes.  The sphere ease (branch wrapflip) brought 05_02 (13.6 mm,
#: left deltoid 6) to 3.1 mm and 11_01 (8.8 mm, left deltoid 6) to 2.7 mm
XFAIL = {
    "05_10.amc": "82.1 mm left deltoid 4 (seed: 144 deg in a frame; right deltoid 7 22.8, "
                 "seed too: its path's midpoint 2.0 mm, the belly frame turns 70 deg)",
    "17_10.amc": "20.6 mm right deltoid 4 (seed: 43 deg in a frame)",
    "60_08.amc": "71.0 mm left gluteus_maximus 1 (segment 0's quadrant-constrained pelvic "
                 "cylinder, 85.3 mm before it was eased, no longer the worst; the hip is "
                 "flexed beyond anatomy there; cause of segment 1 not analysed)",
    "61_09.amc": "96.0 mm right deltoid 4 (seed: 175 deg in a frame; right deltoid 6: 39.3 "
                 "sphere, 18.3 with the ease, now seed: path midpoint 0.5 mm, 59 deg)",
    "135_06-martialArts.amc": "17.8 mm right deltoid 4 (seed: path midpoint 1.5 mm, the "
                              "belly frame turns 18 deg; 82.8 mm left deltoid 7, sphere, "
                              "before the sphere ease)",
    "HDM_bd_rotateArmsBothBackward1Reps_001_120.amc": "30.0 mm right deltoid 7 (seed: 83 deg "
                                                      "in a frame)",
}


def _bone_points_d2(anat, side: str, points) -> np.ndarray:
    """``[F - 2]`` the largest |second difference| (m per frame^2) over a path's bone-fixed
    points (table points, each through ``to_world``)."""
    best = None
    for pt in points:
        p = np.asarray(pt.at, dtype=float)
        if pt.bone in MIDLINE_BONES:              # one frame for both sides: mirror left
            x = anat.to_world("", pt.bone, p @ MIRROR if side == "left" else p)
        else:
            x = anat.to_world(side, pt.bone, p)
        d = np.linalg.norm(np.diff(x, 2, axis=0), axis=-1)
        best = d if best is None else np.maximum(best, d)
    return best


def excess_mm(asf, amc, allow_nan: bool = False, *, ends_only: bool = False
              ) -> tuple[float, tuple]:
    """The largest ``|d2 centre| - max |d2 p|`` over the path's bone-fixed points ``p``
    (``ends_only``: origin and insertion alone), mm scaled to 120 fps, over frames and
    segments of a take, and the segment's key."""
    sk = read_asf(asf)
    mo = read_amc(amc, sk, allow_nan=allow_nan)
    poses = forward_kinematics(sk, mo, units="m")
    anat = pose_anatomy(sk, poses)
    st = layered_muscle_states(sk, poses, poses.times_s, anatomy=anat)
    table = load_muscle_table()

    def d2(x: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.diff(x, 2, axis=0), axis=-1)

    c = d2(st.centre)
    if ends_only:
        ref = np.stack([np.maximum(d2(st.paths[k][:, 0]), d2(st.paths[k][:, -1]))
                        for k in st.keys], axis=1)
    else:
        ref = np.stack([_bone_points_d2(anat, side, table.muscle(name).segments[i].points)
                        for side, name, i in st.keys], axis=1)
    ex = (c - ref) * 1000.0 * (120.0 / mo.fps) ** 2
    # frames where the mocap itself jumps (a bone frame turning more than 10 deg between two
    # frames, 1200 deg/s, as in test_muscle_validation) are left out
    calm = np.ones(len(c) + 1, dtype=bool)
    for r in anat.rotations.values():
        tr = np.einsum("fij,fij->f", r[1:], r[:-1])
        calm &= np.degrees(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))) <= MOCAP_JUMP_DEG
    ex[~(calm[:-1] & calm[1:])] = -np.inf
    worst = np.nanmax(ex, axis=0)
    k = int(np.nanargmax(worst))
    return float(worst[k]), st.keys[k]


def test_sample_bellies_do_not_pop():
    """Measured 3.5 mm (left deltoid 2) with the sphere wrap eased near its centre (34.6 mm
    before, the deltoid 7 flip: see :data:`~musclemotion.muscles.wrapping.SPHERE_EASE`)."""
    ex, key = excess_mm(*sample_paths())
    assert ex <= BOUND_MM, (ex, key)


def test_bound_catches_a_flip(monkeypatch):
    """The measure is not blind: without the sphere ease the sample's deltoid 7 flips over
    the humeral head sphere (its via-insertion leg passes 0.6 mm from the centre), far
    above the bound (34.6 mm)."""
    monkeypatch.setattr(wrapping, "SPHERE_EASE", 0.0)
    ex, key = excess_mm(*sample_paths())
    assert key[1:] == ("deltoid", 7) and ex > 5 * BOUND_MM, (ex, key)


PAIRS = amc_pairs_if_present()


@pytest.mark.shared
@pytest.mark.parametrize("pair", [pytest.param(p, marks=pytest.mark.xfail(
    reason=f"measured {XFAIL[p.id]}; target {BOUND_MM} mm", strict=True))
    if p.id in XFAIL else p for p in PAIRS], ids=[p.id for p in PAIRS])
def test_shared_bellies_do_not_pop(pair):
    try:
        ex, key = excess_mm(pair.asf, pair.amc, pair.has_nan)
    except MusclemotionError as e:            # skeletons without the bones muscles need
        pytest.skip(f"no muscles: {e}")
    assert ex <= BOUND_MM, (ex, key)


@pytest.mark.shared
def test_path_ends_alone_take_kinematics_for_pops():
    """Why the reference is every bone-fixed point of the path, not its ends alone: on CMU
    55_27 the gluteus maximus exceeds its origin's and insertion's second difference by
    more than the bound (8.3 mm; no wrap of it wraps there) and its via points' by at most
    0.5 mm, and the take keeps within the bound."""
    pair = next((p for p in PAIRS if p.id == "55_27.amc"), None)
    if pair is None:
        pytest.skip("CMU 55_27 not in shared/")
    ends, key = excess_mm(pair.asf, pair.amc, ends_only=True)
    assert key[1] == "gluteus_maximus" and ends > BOUND_MM, (ends, key)
    every, _ = excess_mm(pair.asf, pair.amc)
    assert every <= BOUND_MM, every
