"""Locomotion cues (musclemotion.muscles.gait): foot contact on synthetic feet with known
contact and on real CMU walks against an independent event detector, gait-cycle phase,
activity windows and the activation they add."""

from __future__ import annotations

import numpy as np
import pytest

from musclemotion.errors import MusclemotionError
from musclemotion.muscles import gait
from musclemotion.muscles.activation import estimate_activation, locomotion_activation

#: the muscle names issue 11 fixes for the leg and trunk muscles (the table's contract)
CONTRACT = {
    "rectus_femoris", "vastus_lateralis", "vastus_medialis", "vastus_intermedius",
    "biceps_femoris_long", "biceps_femoris_short", "semitendinosus", "semimembranosus",
    "gastrocnemius_medial", "gastrocnemius_lateral", "soleus", "tibialis_anterior",
    "tibialis_posterior", "peroneus_longus", "sartorius", "gracilis", "iliacus", "psoas",
    "tensor_fasciae_latae", "adductor_longus", "adductor_brevis", "gluteus_maximus",
    "gluteus_medius", "adductor_magnus", "latissimus_dorsi", "trapezius",
    "serratus_anterior", "erector_spinae", "external_oblique", "internal_oblique",
    "rectus_abdominis"}

#: foot points in the foot's own frame (forward, up), metres: ankle, ball, toe tip
FOOT = np.array([[0.0, 0.08], [0.13, 0.02], [0.18, 0.0]])


def synthetic_foot(fps=120.0, period_s=1.1, stance=0.6, stride_m=1.4, cycles=4,
                   start_s=0.3, lift_m=0.1, heading_rad=0.4, floor_m=0.25, noise_m=0.001,
                   seed=0):
    """``points [F, 3, 3]`` and the true ``contact [F]`` of a foot that stands still in
    stance and swings forward one stride (smooth start and stop, lifted ``lift_m``) in
    swing, on a floor at height ``floor_m``; standing still before ``start_s`` and after
    the last cycle."""
    rng = np.random.default_rng(seed)
    n = int(round((start_s + cycles * period_s + 0.4) * fps))
    t = np.arange(n) / fps
    u = (t - start_s) / period_s                       # cycles since the first strike
    k = np.clip(np.floor(u), 0, cycles)
    s = u - k
    swing = (u >= 0) & (u < cycles) & (s >= stance)
    w = np.where(swing, (s - stance) / (1 - stance), 0.0)      # 0..1 through the swing
    x = stride_m * (np.where(u < 0, 0, k) + np.where(swing, 0.5 - 0.5 * np.cos(np.pi * w),
                                                     0.0))
    x = np.where(u >= cycles, stride_m * cycles, x)
    y = floor_m + np.where(swing, lift_m * np.sin(np.pi * w), 0.0)
    fwd = np.array([np.sin(heading_rad), 0.0, np.cos(heading_rad)])
    pts = (x[:, None, None] * fwd + FOOT[None, :, 0, None] * fwd
           + (y[:, None] + FOOT[None, :, 1])[..., None] * np.array([0.0, 1.0, 0.0]))
    pts += rng.normal(scale=noise_m, size=pts.shape)
    return pts, ~swing, stride_m / period_s


def _events(mask):
    d = np.diff(mask.astype(np.int8))
    return np.flatnonzero(d == 1) + 1, np.flatnonzero(d == -1) + 1


@pytest.mark.parametrize("fps, period_s, stance", [(120.0, 1.1, 0.6), (60.0, 0.9, 0.55),
                                                  (120.0, 1.4, 0.65)])
def test_contact_of_a_synthetic_foot(fps, period_s, stance):
    pts, truth, speed = synthetic_foot(fps, period_s, stance)
    got = gait.foot_contact(pts, fps)
    # the swing starts and ends slowly: allow the detected edges 40 ms of play
    tol = int(np.ceil(0.04 * fps))
    on_t, off_t = _events(truth)
    on_g, off_g = _events(got)
    assert len(on_g) == len(on_t) and len(off_g) == len(off_t)
    assert np.abs(on_g - on_t).max() <= tol and np.abs(off_g - off_t).max() <= tol
    assert np.mean(got == truth) > 0.95
    g = gait.gait_cycles(got, pts, fps)
    np.testing.assert_array_equal(g.strikes, on_g)
    inside = np.isfinite(g.phase)
    # every frame between the first and the last strike lies in a cycle
    assert inside[on_g[0]:on_g[-1]].all() and not inside[:on_g[0]].any()
    assert not inside[on_g[-1]:].any()
    # phase: 0 at a strike, rising by 1 / cycle length per frame
    np.testing.assert_array_equal(g.phase[on_g[:-1]], 0.0)
    d = np.diff(g.phase[on_g[0]:on_g[1]])
    np.testing.assert_allclose(d, 1.0 / (on_g[1] - on_g[0]))
    # stride speed = stride / cycle time, to the detection's play
    assert np.nanmax(np.abs(g.speed_mps - speed)) < 0.05 * speed


def test_standing_and_shuffling_are_not_gait():
    fps = 120.0
    pts, _, _ = synthetic_foot(fps, cycles=0)          # standing only
    g = gait.gait_of(pts, fps)
    assert g.stance.all() and np.isnan(g.phase).all()
    # steps every 0.25 s are too quick for a gait cycle: no phase, no gait activation
    pts, _, _ = synthetic_foot(fps, period_s=0.3, stride_m=0.1, lift_m=0.03, cycles=8)
    g = gait.gait_of(pts, fps)
    assert np.isnan(g.phase).all()
    keys = (("right", "soleus", 0),)
    base = np.full((len(g.phase), 1), 0.05)
    out = locomotion_activation(base, keys, feet={"right": pts}, fps=fps)
    np.testing.assert_array_equal(out, base)


def test_bad_foot_points():
    with pytest.raises(MusclemotionError, match="foot points"):
        gait.foot_contact(np.zeros((10, 3)), 120.0)


def _zeni_events(ankle, toe, root, fps):
    """Foot strikes and toe-offs by Zeni, Richards & Higginson 2008 (Gait Posture 27:710),
    frame by frame: a strike where the ankle is furthest ahead of the pelvis along the
    direction of travel, a toe-off where the toe tip is furthest behind it (local extrema
    over +-0.15 s)."""
    d = root[-1] - root[0]
    d[1] = 0.0
    d /= np.linalg.norm(d)
    heel = [(float(np.dot(ankle[f] - root[f], d))) for f in range(len(root))]
    toes = [(float(np.dot(toe[f] - root[f], d))) for f in range(len(root))]
    w = int(0.15 * fps)
    strikes, offs = [], []
    for f in range(w, len(root) - w):
        if heel[f] == max(heel[f - w:f + w + 1]):
            strikes.append(f)
        if toes[f] == min(toes[f - w:f + w + 1]):
            offs.append(f)
    return np.array(strikes), np.array(offs)


WALKS = [("cmu-via-Visdoom-mocapPlayer/07-walk.asf", "cmu-via-Visdoom-mocapPlayer/07_01-walk.amc"),
         ("cmu-via-Visdoom-mocapPlayer/07-walk.asf", "cmu-via-Visdoom-mocapPlayer/07_05-walk.amc"),
         ("cmu-via-FZzzz-AMCParser/walk.asf", "cmu-via-Visdoom-mocapPlayer/02_01_walk.amc")]


@pytest.mark.parametrize("asf, amc", WALKS)
def test_contact_on_real_walks_matches_zeni_events(shared_dir, asf, amc):
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.kinematics import forward_kinematics

    root_dir = shared_dir / "asfamc"
    if not (root_dir / asf).exists() or not (root_dir / amc).exists():
        pytest.skip(f"{asf} / {amc} not in the shared data")
    sk = read_asf(root_dir / asf)
    mo = read_amc(root_dir / amc, sk)
    poses = forward_kinematics(sk, mo, units="m")
    feet = gait.feet_from_poses(poses)
    assert set(feet) == {"left", "right"}
    tol = int(0.1 * mo.fps)
    matched = 0
    for side, pts in feet.items():
        g = gait.gait_of(pts, mo.fps)
        on, off = _events(g.stance)
        z_on, z_off = _zeni_events(pts[:, 0], pts[:, 2], poses.ends[:, 0], mo.fps)
        for ours, theirs in ((on, z_on), (off, z_off)):
            assert len(theirs) >= 1
            n = len(pts)
            for e in theirs[(theirs > 0.2 * mo.fps) & (theirs < n - 0.2 * mo.fps)]:
                # every Zeni event (not at the take's ends) has one of ours within 0.1 s
                assert np.abs(ours - e).min() <= tol, (side, e, ours)
                matched += 1
            inner = ours[(ours > theirs.min() - tol) & (ours < theirs.max() + tol)]
            for e in inner:              # and ours between them are Zeni's too
                assert np.abs(theirs - e).min() <= tol, (side, e, theirs)
        # mid-stance of a detected cycle: the foot is slow, mid-swing it is fast
        speed = np.linalg.norm(np.gradient(pts[:, 1], 1 / mo.fps, axis=0), axis=-1)
        assert np.median(speed[g.stance]) < 0.3 < np.median(speed[~g.stance])
    assert matched >= 6
    # a walk: stride speeds of 0.6-2 m/s
    for pts in feet.values():
        v = gait.gait_of(pts, mo.fps).speed_mps
        assert np.isfinite(v).any() and 0.6 < np.nanmedian(v) < 2.0


def _slow_profile(phase, windows, ramp):
    """window_profile one sample at a time, from its definition."""
    out = []
    for p in phase:
        if not np.isfinite(p):
            out.append(0.0)
            continue
        best = 0.0
        for a, b in windows:
            for q in (p - 1, p, p + 1):
                inside = min(q - a, b - q)
                w = min(max(0.5 + inside / ramp, 0.0), 1.0)
                best = max(best, 0.5 - 0.5 * np.cos(np.pi * w))
        out.append(best)
    return np.array(out)


def test_window_profile():
    ph = np.concatenate([np.linspace(0, 0.999, 1000), [np.nan]])
    for windows in (((0.1, 0.5),), ((0.9, 1.2),), ((0.5, 0.65), (0.95, 1.1))):
        got = gait.window_profile(ph, windows)
        np.testing.assert_allclose(got, _slow_profile(ph, windows, gait.RAMP), atol=1e-12)
    got = gait.window_profile(np.array([0.3, 0.7, 0.1, 0.95, 0.05, 0.5]), ((0.9, 1.2),))
    np.testing.assert_allclose(got, [0.0, 0.0, 1.0, 1.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(gait.window_profile(np.array([0.1, 0.5]), ((0.1, 0.5),)),
                               [0.5, 0.5])             # half way up on each edge


def test_shipped_windows_name_contract_muscles():
    from musclemotion.muscles import load_muscle_table

    w = gait.default_gait_windows()
    assert set(w.windows) <= CONTRACT
    # and the table has them all, as leg or trunk muscles (a misspelt name would never act)
    table = load_muscle_table()
    assert set(w.windows) <= set(table.names)
    assert all(table.muscle(m).region in ("legs", "trunk") for m in w.windows)
    assert {"soleus", "tibialis_anterior", "gluteus_medius", "vastus_lateralis",
            "biceps_femoris_long"} <= set(w.windows)
    # the calf muscles work in stance, the tibialis anterior in swing
    mid_stance, mid_swing = np.array([0.3]), np.array([0.8])
    for m in ("soleus", "gastrocnemius_medial"):
        assert gait.window_profile(mid_stance, w.windows[m])[0] == 1.0
        assert gait.window_profile(mid_swing, w.windows[m])[0] == 0.0
    assert gait.window_profile(mid_swing, w.windows["tibialis_anterior"])[0] == 1.0
    assert gait.window_profile(mid_stance, w.windows["tibialis_anterior"])[0] == 0.0


@pytest.mark.parametrize("text, needle", [
    ("[muscle.soleus]\nwindows = [[0.5, 0.2]]\n", "each window"),
    ("[muscle.soleus]\nwindows = [[0.1, 0.5]]\npeak = 2\n", "peak in"),
    ("[muscle.soleus]\nwindows = [[0.1, \"x\"]]\n", "pairs of numbers"),
])
def test_bad_window_tables_say_where(text, needle):
    with pytest.raises(MusclemotionError) as exc:
        gait.parse_gait_windows("# windows\n" + text, "g.toml")
    assert needle in str(exc.value) and exc.value.line == 2


def test_locomotion_activation_follows_the_gait():
    fps = 120.0
    right, truth, speed = synthetic_foot(fps, seed=1)
    f = len(right)
    left = synthetic_foot(fps, start_s=0.85, seed=2)[0][:f]     # half a cycle later
    keys = (("right", "soleus", 0), ("right", "tibialis_anterior", 0),
            ("left", "soleus", 0), ("right", "biceps_long", 0))
    strain = np.zeros((f, len(keys)))
    base = estimate_activation(strain, fps)
    out = locomotion_activation(base, keys, feet={"right": right, "left": left}, fps=fps)
    np.testing.assert_array_equal(out[:, 3], base[:, 3])        # an arm muscle: unchanged
    assert np.all(out >= base)
    g = gait.gait_of(right, fps)
    level = gait.gait_level(speed)
    mid_stance = np.isfinite(g.phase) & (np.abs(g.phase - 0.3) < 0.05)
    mid_swing = np.isfinite(g.phase) & (np.abs(g.phase - 0.8) < 0.05)
    peak = gait.default_gait_windows().peak
    np.testing.assert_allclose(out[mid_stance, 0], level * peak["soleus"], rtol=0.03)
    np.testing.assert_allclose(out[mid_swing, 0], base[mid_swing, 0])
    np.testing.assert_allclose(out[mid_swing, 1], level * peak["tibialis_anterior"],
                               rtol=0.03)
    # each side follows its own foot: the left soleus is half a cycle out of step
    assert np.corrcoef(out[:, 0], out[:, 2])[0, 1] < 0
    # before the first strike and without feet: no gait activity
    np.testing.assert_array_equal(out[:g.strikes[0], 0], base[:g.strikes[0], 0])
    np.testing.assert_array_equal(locomotion_activation(base, keys, fps=fps), base)


def test_leg_muscles_of_a_real_walk_work_in_their_phases(shared_dir):
    """End to end on CMU 07_01 (a walk): the muscle states' soleus works in mid stance,
    the tibialis anterior in mid swing, each side following its own foot (phases from
    the foot contact computed here)."""
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.kinematics import forward_kinematics
    from musclemotion.muscles import load_muscle_table, muscle_states

    if not {"soleus", "tibialis_anterior"} <= set(load_muscle_table().names):
        pytest.fail("the muscle table has no soleus / tibialis anterior (leg muscles)")
    asf, amc = WALKS[0]
    root_dir = shared_dir / "asfamc"
    if not (root_dir / amc).exists():
        pytest.skip(f"{amc} not in the shared data")
    sk = read_asf(root_dir / asf)
    mo = read_amc(root_dir / amc, sk)
    st = muscle_states(sk, mo)
    feet = gait.feet_from_poses(forward_kinematics(sk, mo, units="m"))
    for side, pts in feet.items():
        ph = gait.gait_of(pts, mo.fps).phase
        stance = np.isfinite(ph) & (np.abs(ph - 0.3) < 0.1)
        swing = np.isfinite(ph) & (np.abs(ph - 0.8) < 0.1)
        assert stance.sum() > 10 and swing.sum() > 10
        sol = st.activation[:, st.row(side, "soleus")]
        ta = st.activation[:, st.row(side, "tibialis_anterior")]
        assert sol[stance].mean() > sol[swing].mean() + 0.15
        assert ta[swing].mean() > ta[stance].mean() + 0.1
