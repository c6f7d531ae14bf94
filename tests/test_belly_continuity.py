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

Only the path's ends were the reference at first: the gluteus maximus then
"popped" by 7.3-12.8 mm on 143_35, 55_27, 01_01 and 17_10 while it exceeded its own via
points' second difference by at most 1.3 mm (the pelvic and femoral via points accelerate
more than the origin and insertion in the take's fastest frames: no wrap there wraps),
and the biceps (whose path runs over seven humeral via points) by 3.7-7.2 of its 11.6-14.6
mm on 05_02 and 143_35.

Measured when the bone-fixed points became the reference (mm, the largest excess and its
segment); the causes: sphere = the humeral head wrap flips sides where the via-insertion
leg passes its centre (belly on the path jumps, length continuous); seed = the segment
frame's height axis (the seed's neighbour cross product) turns by 80-175 deg in a frame
where the insertion comes into line with the neighbouring origins (path smooth, the offset
belly moves).

The sphere wrap is eased (``wrapping.SPHERE_EASE``): a leg passing within half
the radius of the centre wraps a sphere shrunk in proportion to its distance, so the path
passes through the head instead of flipping round it; the sample's deltoid 7 went from
34.6 mm to below the sample's other muscles (worst then 3.5 mm, left deltoid 2).

The multi-belly segments' frames are carried from the rest pose on the inner
bone (:func:`musclemotion.muscles.multi_belly.segment_frames`) instead of taking the seed's
neighbour cross product in every frame (which passes through zero and changes sign where
an insertion comes into line with the neighbouring origins): the sample's worst went to
1.1 mm (left deltoid 6) and five takes came under the bound.  The frames themselves are
measured below (:func:`frame_figures`): per frame, how much faster a segment's frame turns
than the fastest bone of its path, and how much further its mesh vertices move than the
path's bone-fixed points.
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

#: takes whose largest excess is measured above the bound (mm, segment, cause; measured
#: with the path's bone-fixed points as the reference, re-measured after the sphere ease and
#: the carried frames; mocap jump frames left out), see the module docstring for the
#: causes.  The sphere ease brought
#: 05_02 (13.6 mm, left deltoid 6) to 3.1 mm and 11_01 (8.8 mm, left deltoid 6) to 2.7 mm;
#: the carried segment frames brought 05_10 (82.1 mm, left deltoid 4) to
#: 3.1, 17_10 (20.6, right deltoid 4) to 2.9, 61_09 (96.0, right deltoid 4) to 3.0, 135_06
#: (17.8, right deltoid 4) to 4.5 and HDM bd rotateArmsBothBackward (30.0, right deltoid 7)
#: to 4.2 mm; 05_02 went from 3.1 to 5.8 mm (right deltoid 7), 11_01 to 2.2
XFAIL = {
    "60_08.amc": "71.0 mm left gluteus_maximus 1 (segment 0's quadrant-constrained pelvic "
                 "cylinder, 85.3 mm before it was eased, no longer the worst; the hip is "
                 "flexed beyond anatomy there; cause of segment 1 not analysed)",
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


def _take_states(asf, amc, allow_nan: bool):
    """A take's motion, anatomy poses and muscle states: ``(motion, anatomy, states)``."""
    sk = read_asf(asf)
    mo = read_amc(amc, sk, allow_nan=allow_nan)
    poses = forward_kinematics(sk, mo, units="m")
    anat = pose_anatomy(sk, poses)
    return mo, anat, layered_muscle_states(sk, poses, poses.times_s, anatomy=anat)


def excess_mm(asf, amc, allow_nan: bool = False, *, ends_only: bool = False
              ) -> tuple[float, tuple]:
    """The largest ``|d2 centre| - max |d2 p|`` over the path's bone-fixed points ``p``
    (``ends_only``: origin and insertion alone), mm scaled to 120 fps, over frames and
    segments of a take, and the segment's key."""
    mo, anat, st = _take_states(asf, amc, allow_nan)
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
    """Measured 1.1 mm (left deltoid 6) with the carried segment frames (3.5 mm, left
    deltoid 2, with the seed's; 34.6 mm before the sphere wrap was eased near its centre,
    the deltoid 7 flip: see :data:`~musclemotion.muscles.wrapping.SPHERE_EASE`)."""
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


# ------------------------------------------------------------ segment frames (carried)
#: deg per frame at 120 fps: how much faster a multi-belly segment's frame may turn than the
#: fastest bone of its path in that frame
TURN_BOUND_DEG = 6.0
#: mm per frame at 120 fps: how much further a segment's mesh vertex may move than the
#: fastest bone-fixed point of its path in that frame
JUMP_BOUND_MM = 15.0

#: takes whose frame figures exceed the bounds with the carried frames
FRAME_XFAIL = {
    "60_08.amc": "24.6 deg and 76.0 mm (left gluteus_medius 0 frame 2938, the hip flexed "
                 "beyond anatomy: the path 5.0 cm against 12.6 at rest, the chord 158 deg "
                 "from its rest direction in the femur's frame, where the carried frame is "
                 "singular; the 76 mm is the right gluteus_maximus 2 path itself, see XFAIL)",
}


def _angles_deg(r: np.ndarray) -> np.ndarray:
    """``[F - 1]`` angles (deg) of the rotations between consecutive frames ``r`` [F, 3, 3]
    (from the trace, independently of the code under test)."""
    tr = np.einsum("fij,fij->f", r[1:], r[:-1])
    return np.degrees(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0)))


def frame_figures(asf, amc, allow_nan: bool = False) -> tuple[float, tuple, float, tuple]:
    """The largest per-frame turn of a multi-belly segment's frame beyond the fastest bone
    of its path (deg, scaled to 120 fps), and the largest per-frame move of a vertex of its
    mesh (the unit sphere scaled by (b, a, c) in its frame, as the renderer draws it) beyond
    that of the fastest bone-fixed point of its path (mm, 120 fps), over a take's calm
    frames (no bone turning more than :data:`MOCAP_JUMP_DEG`), with their segments."""
    from musclemotion.geometry.primitives import unit_sphere

    mo, anat, st = _take_states(asf, amc, allow_nan)
    table = load_muscle_table()
    steps = {k: _angles_deg(r) for k, r in anat.rotations.items()}
    calm = np.all(np.stack(list(steps.values())) <= MOCAP_JUMP_DEG, axis=0)
    s120 = 120.0 / mo.fps
    unit = unit_sphere().vertices
    turn, jump = (-np.inf, None), (-np.inf, None)
    for k, key in enumerate(st.keys):
        if st.kinds[k] != "multi_belly":
            continue
        side, name, i = key
        bones = table.path_bones(name)
        bone = np.max(np.stack([v for (s, b), v in steps.items()
                                if b in bones and s in (side, "")]), axis=0)
        r = st.rotation[:, k]
        ex = (_angles_deg(r) - bone) * s120
        semi = np.stack([st.radius_b_m[:, k], st.radius_a_m[:, k], st.half_length_m[:, k]], -1)
        v = st.centre[:, k, None] + np.einsum("fij,fvj->fvi", r, unit[None] * semi[:, None])
        move = np.max(np.linalg.norm(np.diff(v, axis=0), axis=-1), axis=1)
        ref = None
        for pt in table.muscle(name).segments[i].points:
            p = np.asarray(pt.at, dtype=float)
            if pt.bone in MIDLINE_BONES:
                x = anat.to_world("", pt.bone, p @ MIRROR if side == "left" else p)
            else:
                x = anat.to_world(side, pt.bone, p)
            d = np.linalg.norm(np.diff(x, axis=0), axis=-1)
            ref = d if ref is None else np.maximum(ref, d)
        exj = (move - ref) * 1000.0 * s120
        ex[~calm], exj[~calm] = -np.inf, -np.inf
        if np.nanmax(ex) > turn[0]:
            turn = (float(np.nanmax(ex)), (key, int(np.nanargmax(ex))))
        if np.nanmax(exj) > jump[0]:
            jump = (float(np.nanmax(exj)), (key, int(np.nanargmax(exj))))
    return turn[0], turn[1], jump[0], jump[1]


def _seed_frames(monkeypatch) -> None:
    """The frames before the carried ones: the seed's y in every frame."""
    from musclemotion.muscles import multi_belly

    def seed(first, second, rest_first, rest_second, sign, carrier, carrier_rest, *,
             out=None):
        return multi_belly.seed_segment_frames(first, second, sign, out=out)

    monkeypatch.setattr(multi_belly, "segment_frames", seed)


def test_sample_segment_frames_do_not_flip():
    """Measured 0.2 deg and 0.5 mm on the sample (the seed's frames: 19.1 deg, right
    deltoid 2 turning 20.3 deg while its bones turn 1.2, and 18.9 mm)."""
    turn, at, jump, at_j = frame_figures(*sample_paths()[:2])
    assert turn <= TURN_BOUND_DEG, (turn, at)
    assert jump <= JUMP_BOUND_MM, (jump, at_j)


def test_seed_frames_flip_on_the_sample(monkeypatch):
    """The bounds are not blind: the seed's y in every frame fails both on the sample
    (19.1 deg and 18.9 mm, deltoid 2)."""
    _seed_frames(monkeypatch)
    turn, at, jump, at_j = frame_figures(*sample_paths()[:2])
    assert turn > 3 * TURN_BOUND_DEG and at[0][1:] == ("deltoid", 2), (turn, at)
    assert jump > JUMP_BOUND_MM, (jump, at_j)


@pytest.mark.shared
@pytest.mark.parametrize("pair", [pytest.param(p, marks=pytest.mark.xfail(
    reason=f"measured {FRAME_XFAIL[p.id]}; targets {TURN_BOUND_DEG} deg, {JUMP_BOUND_MM} mm",
    strict=True)) if p.id in FRAME_XFAIL else p for p in PAIRS], ids=[p.id for p in PAIRS])
def test_shared_segment_frames_do_not_flip(pair):
    try:
        turn, at, jump, at_j = frame_figures(pair.asf, pair.amc, pair.has_nan)
    except MusclemotionError as e:            # skeletons without the bones muscles need
        pytest.skip(f"no muscles: {e}")
    assert turn <= TURN_BOUND_DEG, (turn, at)
    assert jump <= JUMP_BOUND_MM, (jump, at_j)


#: the seed's frames on the takes the flips were reported on (deg, mm; measured before
#: the frames were carried)
SEED_FLIPS = {"05_10.amc": (142.5, 160.3), "61_09.amc": (172.8, 181.8),
              "135_06-martialArts.amc": (17.5, 20.7)}


@pytest.mark.shared
@pytest.mark.parametrize("name", sorted(SEED_FLIPS))
def test_seed_frames_flip_on_the_reported_takes(name, monkeypatch):
    """The old frames fail the bounds on 05_10, 61_09 and 135_06 (the new pass them, see
    :func:`test_shared_segment_frames_do_not_flip`)."""
    pair = next((p for p in PAIRS if p.id == name), None)
    if pair is None:
        pytest.skip(f"{name} not in shared/")
    _seed_frames(monkeypatch)
    turn, at, jump, at_j = frame_figures(pair.asf, pair.amc, pair.has_nan)
    want_turn, want_jump = SEED_FLIPS[name]
    assert turn == pytest.approx(want_turn, abs=0.5) and turn > TURN_BOUND_DEG, (turn, at)
    assert jump == pytest.approx(want_jump, abs=0.5) and jump > JUMP_BOUND_MM, (jump, at_j)
