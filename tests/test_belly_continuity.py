"""Belly centres move with their bones: no frame-to-frame pop (the wrap-side flip).

A belly centre lies on its musculotendon path between the path's two bone-fixed ends, so
its second difference in time (mm per frame squared) follows theirs; what the path adds
(its wrap sliding over a surface, the belly shifting along it) is smooth.  A wrap that flips
to the other side of a sphere moves the centre by up to the sphere's diameter (54 mm for
the humeral head) in one frame while the length stays continuous.  The bound: per frame
and segment, |d2 centre| - max(|d2 origin|, |d2 insertion|) <= 6 mm at 120 fps (scaled by
(120 / fps)^2); on the sample, every muscle but the flipping deltoid segment stays below
3.5 mm (the flip: 34.6 mm).

Measured with ``main`` at 31bdebb (mm, the largest excess over the ends and its segment):
the sample 34.6 (deltoid 7, frames 578/602); the shared takes in ``XFAIL`` below.
"""

from __future__ import annotations

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.errors import MusclemotionError
from musclemotion.geometry.build import layered_muscle_states
from musclemotion.kinematics import forward_kinematics
from musclemotion.sample import sample_paths
from shared_pairs import amc_pairs_if_present

#: mm per frame^2 at 120 fps: the largest second difference a belly centre may add to its
#: path ends'
BOUND_MM = 6.0

#: takes whose largest excess is measured above the bound (mm, segment), with main 31bdebb
XFAIL = {
    "05_02.amc": "49.6 mm right deltoid 6",
    "05_10.amc": "82.1 mm left deltoid 4",
    "143_35.amc": "12.4 mm right gluteus_maximus 2",
    "17_10.amc": "20.6 mm right deltoid 4",
    "55_27.amc": "8.3 mm left gluteus_maximus 2",
    "60_08.amc": "172.2 mm right gluteus_maximus 2 (deltoid 47.7)",
    "61_09.amc": "96.0 mm right deltoid 4",
    "09_06-run.amc": "7.8 mm right deltoid 1",
    "135_06-martialArts.amc": "82.8 mm left deltoid 7",
    "01_01.amc": "10.0 mm right gluteus_maximus 2",
    "11_01.amc": "8.8 mm left deltoid 6",
    "HDM_bd_rotateArmsBothBackward1Reps_001_120.amc": "30.0 mm right deltoid 7",
}


def excess_mm(asf, amc, allow_nan: bool = False) -> tuple[float, tuple]:
    """The largest ``|d2 centre| - max(|d2 origin|, |d2 insertion|)`` (mm, scaled to
    120 fps) over frames and segments of a take, and the segment's key."""
    sk = read_asf(asf)
    mo = read_amc(amc, sk, allow_nan=allow_nan)
    poses = forward_kinematics(sk, mo, units="m")
    st = layered_muscle_states(sk, poses, poses.times_s)

    def d2(x: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.diff(x, 2, axis=0), axis=-1)

    c = d2(st.centre)
    ends = np.stack([np.maximum(d2(st.paths[k][:, 0]), d2(st.paths[k][:, -1]))
                     for k in st.keys], axis=1)
    ex = (c - ends) * 1000.0 * (120.0 / mo.fps) ** 2
    worst = np.nanmax(ex, axis=0)
    k = int(np.nanargmax(worst))
    return float(worst[k]), st.keys[k]


@pytest.mark.xfail(strict=True, reason="measured 34.6 mm (deltoid 7 flips over the humeral "
                   "head sphere: its via-insertion leg passes 0.5 mm from the centre); "
                   "target 6 mm")
def test_sample_bellies_do_not_pop():
    ex, key = excess_mm(*sample_paths())
    assert ex <= BOUND_MM, (ex, key)


def test_bound_catches_a_flip():
    """The measure is not blind: the sample's deltoid 7 flip is far above the bound."""
    ex, key = excess_mm(*sample_paths())
    assert key[1:] == ("deltoid", 7) and ex > 5 * BOUND_MM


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
