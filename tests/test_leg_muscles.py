"""Leg muscles in model space: the LaiUhlrich2022 leg (:class:`ReferenceLeg`) posed by its
OpenSim coordinates, the table's leg entries on it against OpenSim 4.6 musculotendon
lengths and moment arms (shared/data/anatomy/reference), the generator script, and the
wrapping features the legs need (quadrant-constrained and finite cylinders, several
cylinders on one leg), checked against closed forms.
"""

from __future__ import annotations

import csv
import importlib.util
import math
from functools import cache
from importlib import resources

import numpy as np
import pytest

from musclemotion.errors import MusclemotionError
from musclemotion.muscles import compute_muscle_states, load_muscle_table
from musclemotion.muscles.reference import (
    LEG_BODIES,
    MIRROR,
    ReferenceArm,
    ReferenceLeg,
    fmm_spline,
)
from musclemotion.muscles.states import LEG_MUSCLES
from musclemotion.muscles.table import parse_muscle_table
from musclemotion.muscles.wrapping import wrap_cylinder

#: our multi-belly leg muscles: their LaiUhlrich2022 parts, segment by segment
PARTS = {"gluteus_maximus": ("gluteus_maximus_1", "gluteus_maximus_2", "gluteus_maximus_3"),
         "gluteus_medius": ("gluteus_medius_1", "gluteus_medius_2", "gluteus_medius_3"),
         "adductor_magnus": ("adductor_magnus_proximal", "adductor_magnus_middle",
                             "adductor_magnus_distal", "adductor_magnus_ischial")}
#: sweep -> ReferenceLeg arguments for the swept angle (deg, as the reference files name it)
SWEEPS = {"hip_flexion": lambda a: {"hip_flexion_deg": a},
          "hip_abduction": lambda a: {"hip_adduction_deg": -a},
          "knee_flexion": lambda a: {"knee_deg": a},
          "knee_flexion_hip90": lambda a: {"knee_deg": a, "hip_flexion_deg": 90.0},
          "ankle_dorsiflexion": lambda a: {"ankle_deg": a}}
#: the gastrocnemii run over two cylinders at once; OpenSim's own length curve is irregular
#: there at knee 0-45 deg (its -dL/dtheta of the lateral head drops to -0.2 mm at 15 deg
#: between 12 and 14 mm), and its wrap at knee 0 is 5.5 mm shorter than the geodesic over the
#: shank cylinder alone: the residual (at most 9 mm, at knee 0) is stated, not hidden
DOUBLE_WRAP = ("gastrocnemius_medial", "gastrocnemius_lateral")
LENGTH_TOL_M = 0.6e-3
DOUBLE_WRAP_TOL_M = 9.5e-3


def _rows(anatomy_dir, sweep):
    path = anatomy_dir / "reference" / f"lower_limb_{sweep}.csv"
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(line for line in fh if not line.startswith("#"))
                if r["source_model"] == "laiuhlrich2022"]
    col = next(k for k in rows[0] if k.endswith("_deg"))
    ref: dict[str, dict[float, tuple[float, float, float]]] = {}
    for r in rows:
        ref.setdefault(r["muscle_key"], {})[float(r[col])] = (
            float(r["mt_length_m"]), float(r["minus_dL_dtheta_m"]), float(r["moment_arm_m"]))
    return np.array(sorted({float(r[col]) for r in rows})), ref


@cache
def _ours(sweep: str, angles: tuple[float, ...]):
    st = compute_muscle_states(ReferenceLeg(**SWEEPS[sweep](np.array(angles))), ReferenceLeg(),
                               load_muscle_table(), wrap_samples=12)
    return st


def _pairs():
    for m in LEG_MUSCLES:
        for seg, key in enumerate(PARTS.get(m, (m,))):
            yield m, seg, key


def _zero_index(sweep, ang):
    return 0 if sweep == "knee_flexion_hip90" else int(np.argmin(np.abs(ang)))


# ------------------------------------------------------------------ the leg model
def test_fmm_spline_interpolates_and_reproduces_cubics():
    """SimmSpline's end conditions (third derivative of the end cubics) make it exact for
    any cubic; between knots of other data it passes through every knot."""
    x = np.array([0.0, 0.3, 0.5, 1.1, 1.4, 2.0])
    cubic = np.poly1d([0.7, -1.3, 0.4, 2.0])
    t = np.linspace(-0.2, 2.2, 97)
    np.testing.assert_allclose(fmm_spline(x, cubic(x), t), cubic(t), atol=1e-12)
    y = np.sin(3 * x)
    np.testing.assert_allclose(fmm_spline(x, y, x), y, atol=1e-14)
    assert abs(fmm_spline(x, y, np.array([0.8]))[0] - np.sin(2.4)) < 0.05


@pytest.mark.shared
def test_reference_leg_default_pose_is_opensims(anatomy_dir):
    """Body origins and rotations at the default pose as OpenSim measured them
    (body_frames_default_pose.csv; ground -> our pelvis-fixed world)."""
    with open(anatomy_dir / "lower_limb" / "body_frames_default_pose.csv", newline="") as fh:
        rows = {r["body"]: r for r in csv.DictReader(fh) if r["source_model"] == "laiuhlrich2022"}
    pelvis = np.array(rows["pelvis"]["origin_in_ground_m"].split(), dtype=float)
    leg = ReferenceLeg()
    for bone, body in LEG_BODIES.items():
        want_o = np.array(rows[body]["origin_in_ground_m"].split(), dtype=float) - pelvis
        want_r = np.array(rows[body]["R_ground_body_rowmajor"].split(), dtype=float).reshape(3, 3)
        key = ("right", bone)
        np.testing.assert_allclose(leg.origin[key][0], want_o, atol=2e-6, err_msg=bone)
        np.testing.assert_allclose(leg.rotation[key][0], want_r, atol=2e-6, err_msg=bone)


def test_reference_leg_joints_move_as_their_axes():
    """Hip flexion turns the femur about the pelvis z axis at the hip centre; the ankle turns
    the talus about the model's ankle axis; the left leg is the mirror image."""
    a = np.array([0.0, 30.0, 90.0])
    leg = ReferenceLeg(hip_flexion_deg=a, ankle_deg=a)
    hip = leg.origin[("right", "femur")]
    np.testing.assert_allclose(hip, np.broadcast_to(hip[0], hip.shape), atol=1e-12)
    r = leg.rotation[("right", "femur")]
    for k, ang in enumerate(np.deg2rad(a)):
        c, s = math.cos(ang), math.sin(ang)
        np.testing.assert_allclose(r[k], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-12)
    rel = np.einsum("fji,fjk->fik", leg.rotation[("right", "tibia")],
                    leg.rotation[("right", "talus")])
    axis = np.array([-0.105014, -0.174022, 0.979126])
    np.testing.assert_allclose(rel @ axis, np.broadcast_to(axis, (3, 3)), atol=1e-5)
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    np.testing.assert_allclose(np.degrees(np.arccos(cos)), a, atol=1e-3)  # 6-digit matrices
    pts = np.array([[0.01, -0.2, 0.03]])
    np.testing.assert_allclose(leg.to_world("left", "tibia", pts),
                               leg.to_world("right", "tibia", pts) @ MIRROR, atol=1e-12)
    np.testing.assert_allclose(leg.to_world("left", "pelvis", pts),
                               leg.to_world("right", "pelvis", pts), atol=0)


# ------------------------------------------------------------------ lengths vs OpenSim
@pytest.mark.shared
@pytest.mark.parametrize("sweep", list(SWEEPS))
def test_leg_lengths_follow_opensim(anatomy_dir, sweep):
    """Every leg muscle (segment) over every reference sweep: our musculotendon length
    within 0.6 mm of OpenSim's (the gastrocnemii, over two cylinders: 9.5 mm), and the
    relative length change over the sweep within +-10% of OpenSim's (gastrocnemii +-30%)
    where OpenSim's changes by more than 1%."""
    ang, ref = _rows(anatomy_dir, sweep)
    st = _ours(sweep, tuple(ang))
    i0 = _zero_index(sweep, ang)
    bad = []
    for m, seg, key in _pairs():
        ours = st.length_m[:, st.row("right", m, seg)]
        theirs = np.array([ref[key][a][0] for a in ang])
        tol = DOUBLE_WRAP_TOL_M if m in DOUBLE_WRAP else LENGTH_TOL_M
        err = float(np.max(np.abs(ours - theirs)))
        if err > tol:
            bad.append((key, "length", round(err * 1000, 2)))
        c_ours, c_theirs = ours[-1] / ours[i0] - 1, theirs[-1] / theirs[i0] - 1
        c_first = ours[0] / ours[i0] - 1, theirs[0] / theirs[i0] - 1
        rel = 0.30 if m in DOUBLE_WRAP else 0.10
        for o, t in ((c_ours, c_theirs), c_first):
            if abs(t) > 0.01 and abs(o - t) > rel * abs(t):
                bad.append((key, "change", round(o, 4), round(t, 4)))
    assert not bad, bad
    # the left leg is the mirror image: the same lengths
    np.testing.assert_allclose(st.length_m[:, st.rows("left")], st.length_m[:, st.rows("right")],
                               atol=1e-12)


@pytest.mark.shared
@pytest.mark.parametrize("sweep", list(SWEEPS))
def test_leg_moment_arms_follow_opensim(anatomy_dir, sweep):
    """-dL/dtheta at a quarter, half and three quarters of each sweep (central differences
    of our lengths, +-0.5 deg) within +-30% of OpenSim's ``minus_dL_dtheta_m`` (or 1.5 mm,
    for moment arms near zero).  The gastrocnemii at knee 30 deg, where OpenSim's length
    derivative (14.6 mm) and its ``computeMomentArm`` (22.8 mm) disagree over the double
    wrap (reference README), are held to the latter."""
    ang, ref = _rows(anatomy_dir, sweep)
    picks = [ang[len(ang) // 4], ang[len(ang) // 2], ang[3 * len(ang) // 4]]
    h = 0.5
    at = tuple(np.ravel([[a - h, a + h] for a in picks]))
    st = _ours(sweep, at)
    bad = []
    for m, seg, key in _pairs():
        length = st.length_m[:, st.row("right", m, seg)].reshape(-1, 2)
        ours = -(length[:, 1] - length[:, 0]) / math.radians(2 * h)
        for a, o in zip(picks, ours, strict=True):
            _, t, arm = ref[key][a]
            if m in DOUBLE_WRAP and abs(arm - t) > 0.3 * abs(arm):
                t = arm
            if abs(o - t) > max(0.30 * abs(t), 1.5e-3):
                bad.append((key, a, round(o * 1000, 2), round(t * 1000, 2)))
    assert not bad, bad


def test_leg_volumes_are_constant_and_sized_for_the_model():
    """In model space (rest pose = the model's default) each leg row's volume is the table's
    volume exactly, every frame."""
    table = load_muscle_table()
    st = compute_muscle_states(ReferenceLeg(knee_deg=np.linspace(0, 120, 7),
                                            hip_flexion_deg=np.linspace(-20, 100, 7)),
                               ReferenceLeg(), table)
    for k, (_, m, seg) in enumerate(st.keys):
        want = table.muscle(m).segments[seg].volume_m3
        np.testing.assert_allclose(st.volume_m3[:, k], want, rtol=1e-9)
    assert set(st.muscles) == set(LEG_MUSCLES)


def _toml():
    try:
        import tomllib
    except ModuleNotFoundError:     # Python 3.10
        import tomli as tomllib
    path = resources.files("musclemotion").joinpath("data/muscles/muscles.toml")
    return tomllib.loads(path.read_text(encoding="utf-8"))


def test_leg_bellies_have_their_estimated_rest_lengths_and_plausible_widths():
    """At the model's rest pose each leg belly is as long as the table's
    ``belly_length_estimate_m`` (Ward et al. 2009 muscle lengths; scaled by our path over
    OpenSim's default length, 2% for the gastrocnemii), shorter than its path; no rest belly
    is wider than 12 cm (semi-axes <= 6 cm; OpenSim's tendon slack split gave the soleus a
    20 cm wide, 4 cm long belly); and a belly on a path over the patella ends before the
    path's first point on the patella (the quadriceps tendon's insertion)."""
    raw = {m["name"]: m for m in _toml()["muscle"] if m.get("region") == "legs"}
    table = load_muscle_table()
    st = compute_muscle_states(ReferenceLeg(), ReferenceLeg(), table, sides=("right",),
                               wrap_samples=12)
    rest = ReferenceLeg()
    for name in LEG_MUSCLES:
        spec = table.muscle(name)
        for seg, sg in enumerate(raw[name]["segment"]):
            k = st.row("right", name, seg)
            belly, path_len = st.belly_length_m[0, k], st.length_m[0, k]
            want = sg["belly_length_estimate_m"]
            mt = sg.get("model_default_length_m", raw[name].get("model_default_length_m"))
            assert belly == pytest.approx(want * path_len / mt, rel=1e-5), (name, seg)
            assert abs(belly / want - 1) < 0.025 and belly < 0.9 * path_len, (name, seg)
            assert max(st.radius_a_m[0, k], st.radius_b_m[0, k]) <= 0.06, (name, seg)
            pts = sg["points"]
            if not any(p["bone"] == "patella" for p in pts):
                continue
            first = next(p for p in pts if p["bone"] == "patella")
            at = rest.to_world("right", "patella", np.array([first["at"]]))[0, 0]
            path = st.paths[("right", name, seg)][0]
            arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0),
                                                                  axis=1))])
            v = int(np.argmin(np.linalg.norm(path - at, axis=1)))
            assert np.linalg.norm(path[v] - at) < 1e-9
            prox = spec.proximal_tendon_share * st.tendon_length_m[0, k]
            assert prox + belly <= arc[v] + 1e-4, name          # 0.1 mm


def test_an_anatomy_of_the_arms_gets_the_arm_muscles_only():
    table = load_muscle_table()
    st = compute_muscle_states(ReferenceArm(), ReferenceArm(), table)
    # and the trunk fans, which hang on the thorax, clavicle, scapula and humerus only
    fans = {"trapezius", "latissimus_dorsi", "serratus_anterior"}
    assert set(st.muscles) == set(table.region("arms")) | fans
    assert len(table.region("legs")) == len(LEG_MUSCLES)


@pytest.mark.shared
def test_shipped_leg_data_is_what_the_script_gives(anatomy_dir):
    """The LEGS section of muscles.toml and laiuhlrich2022_leg.json are reproducible from the
    shared data by ``data/muscles/build_leg_muscles.py``."""
    path = resources.files("musclemotion").joinpath("data/muscles/build_leg_muscles.py")
    spec = importlib.util.spec_from_file_location("build_leg_muscles", str(path))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    shipped = mod.TOML.read_text(encoding="utf-8")
    assert mod.merged_toml(shipped, mod.leg_section(anatomy_dir)) == shipped
    assert mod.LEG_JSON.read_text(encoding="utf-8") == mod.model_json_text(anatomy_dir)


# ------------------------------------------------------------------ wrapping features
def _flat(p, q):
    f = len(p)
    z = np.zeros((f, 3))
    ex = np.broadcast_to([1.0, 0.0, 0.0], (f, 3))
    ey = np.broadcast_to([0.0, 1.0, 0.0], (f, 3))
    ez = np.broadcast_to([0.0, 0.0, 1.0], (f, 3))
    return z, ex, ey, ez


def _length(p, arc, q):
    full = np.concatenate([p[:, None], arc, q[:, None]], axis=1)
    return np.linalg.norm(np.diff(full, axis=1), axis=-1).sum(axis=1)


def _closed_form(p, q, r, arc):
    """Tangent lengths + arc (radians) for points in the plane of a unit-axis cylinder."""
    return (math.sqrt(np.dot(p, p) - r * r) + math.sqrt(np.dot(q, q) - r * r) + r * arc)


def test_quadrant_wrap_goes_round_the_named_half_even_the_long_way():
    """OpenSim's quadrant rule: the leg from (-3, 2) to (3, 2) clears a unit circle on +y;
    constrained to -y it wraps round the -y half (an arc of 99.6 deg), constrained to +y it
    does not wrap; a leg cutting the circle wraps over the named half."""
    p, q = np.array([[-3.0, 2.0, 0.0]]), np.array([[3.0, 2.0, 0.0]])
    c, ex, ey, ez = _flat(p, q)
    n = 400
    arc = wrap_cylinder(p, q, c, ex, ey, ez, 1.0, n=n, quadrant=(1, -1))
    a = math.acos(1 / math.sqrt(13))
    phi = 2 * math.pi - (math.atan2(2, -3) - math.atan2(2, 3)) - 2 * a      # via -y
    want = _closed_form(p[0], q[0], 1.0, phi)
    assert abs(_length(p, arc, q)[0] - want) < 2e-4
    assert np.all(arc[0, 1:-1, 1] < 0)                            # on the -y half
    straight = wrap_cylinder(p, q, c, ex, ey, ez, 1.0, n=n, quadrant=(1, 1))
    np.testing.assert_allclose(_length(p, straight, q), [6.0], atol=1e-12)
    p2, q2 = np.array([[-3.0, 0.5, 0.0]]), np.array([[3.0, 0.5, 0.0]])
    down = wrap_cylinder(p2, q2, c, ex, ey, ez, 1.0, n=n, quadrant=(1, -1))
    up = wrap_cylinder(p2, q2, c, ex, ey, ez, 1.0, n=n, quadrant=(1, 1))
    assert np.all(down[0, 1:-1, 1] < 0) and np.all(up[0, 1:-1, 1] > 0)
    assert _length(p2, down, q2)[0] > _length(p2, up, q2)[0]      # the far half is longer


def test_finite_cylinder_stops_wrapping_beyond_its_ends():
    """As OpenSim: no wrap when both tangent points lie beyond the ends of the cylinder."""
    c = np.zeros((2, 3))
    ex = np.broadcast_to([1.0, 0.0, 0.0], (2, 3))
    ey = np.broadcast_to([0.0, 1.0, 0.0], (2, 3))
    ez = np.broadcast_to([0.0, 0.0, 1.0], (2, 3))
    p = np.array([[-3.0, 0.2, 0.0], [-3.0, 0.2, 1.0]])
    q = np.array([[3.0, 0.2, 0.0], [3.0, 0.2, 1.0]])
    arc = wrap_cylinder(p, q, c, ex, ey, ez, 1.0, 1, 12, length_m=0.5)
    lengths = _length(p, arc, q)
    assert lengths[0] > 6.05                                      # within: wraps
    np.testing.assert_allclose(lengths[1], 6.0, atol=1e-12)        # beyond the end: straight
    unbounded = wrap_cylinder(p, q, c, ex, ey, ez, 1.0, 1, 12)
    np.testing.assert_allclose(_length(p, unbounded, q), lengths[0], atol=1e-12)


def test_two_cylinders_on_one_leg_give_the_shortest_path_over_both():
    """Over two unit cylinders at x = 0 and x = 4 from (-3, 0) to (7, 0), both on their +y
    halves: tangent, arc, the straight top line, arc, tangent = 10.3363 m (closed form)."""
    text = '''
[surface.a]
type = "cylinder"
bone = "femur"
centre = [0.0, 0.0, 0.0]
radius_m = 1.0
[surface.b]
type = "cylinder"
bone = "femur"
centre = [4.0, 0.0, 0.0]
radius_m = 1.0
[[muscle]]
name = "vastus_lateralis"
kind = "fusiform"
region = "legs"
outward = { bone = "femur", vector = [0.0, 1.0, 0.0] }
[[muscle.segment]]
volume_m3 = 1e-4
tendon_fraction = 0.2
points = [{ bone = "femur", at = [-3.0, 0.0, 0.0], role = "origin" },
          { bone = "femur", at = [7.0, 0.0, 0.0], role = "insertion" }]
wraps = [{ surface = "a", leg = 0, quadrant = "+y" }, { surface = "b", leg = 0, quadrant = "+y" }]
'''
    table = parse_muscle_table(text)
    st = compute_muscle_states(ReferenceLeg(), ReferenceLeg(), table, sides=("right",),
                               wrap_samples=200)
    a = math.acos(1 / 3)
    want = 2 * (math.sqrt(8) + (math.pi / 2 - a)) + 4
    assert abs(st.length_m[0, 0] - want) < 2e-4
    femur_y = ReferenceLeg().origin[("right", "femur")][0, 1]
    assert np.all(st.paths[("right", "vastus_lateralis", 0)][0, :, 1] - femur_y >= -1e-12)


def test_leg_table_entries_are_checked():
    base = '''
[surface.s]
type = "sphere"
bone = "femur"
centre = [0.0, 0.0, 0.0]
radius_m = 0.02
[[muscle]]
name = "soleus"
kind = "fusiform"
REGION
[[muscle.segment]]
volume_m3 = 1e-4
tendon_fraction = 0.2
points = [{ bone = "tibia", at = [0.0, -0.1, 0.0] }, { bone = "calcaneus", at = [0.0, 0.0, 0.0] }]
WRAPS
'''
    ok = parse_muscle_table(base.replace("REGION", 'region = "legs"').replace("WRAPS", ""))
    assert ok.muscle("soleus").region == "legs"
    assert ok.bones_of("soleus") == {"tibia", "calcaneus", "humerus"}   # default outward
    with pytest.raises(MusclemotionError, match="region must be one of"):
        parse_muscle_table(base.replace("REGION", 'region = "feet"').replace("WRAPS", ""))
    with pytest.raises(MusclemotionError, match="quadrant must be one of"):
        parse_muscle_table(base.replace("REGION", "").replace(
            "WRAPS", 'wraps = [{ surface = "s", leg = 0, quadrant = "-y" }]'))


def test_an_anatomy_without_any_table_bone_is_an_error():
    class Feet:
        n_frames = 1
        rotation = {("right", "toes"): np.eye(3)[None]}

    table = load_muscle_table().only(["soleus", "brachialis"])
    with pytest.raises(MusclemotionError, match="poses none of the bones"):
        compute_muscle_states(Feet(), Feet(), table)


def test_patella_rides_its_splines_of_the_knee_angle():
    """At the spline knots the patella origin in the femur frame is the joint location plus
    the knot translations exactly, and its rotation about z the knot angle; an explicit
    patella coordinate equal to the knee angle changes nothing (the coupler)."""
    from musclemotion.muscles.reference import leg_body_frames, load_leg_model

    joint = next(j for j in load_leg_model()["joints"] if j["child"] == "patella_r")
    fn = {(a["kind"], tuple(a["axis"])): a["function"] for a in joint["axes"]}
    knots = np.array(fn[("translation", (1.0, 0.0, 0.0))]["x"])
    tx = np.array(fn[("translation", (1.0, 0.0, 0.0))]["y"])
    ty = np.array(fn[("translation", (0.0, 1.0, 0.0))]["y"])
    rz = np.array(fn[("rotation", (0.0, 0.0, 1.0))]["y"])
    fr = leg_body_frames({"knee_angle": knots})
    r_f, o_f = fr["femur"]
    r_p, o_p = fr["patella"]
    local = np.einsum("fji,fj->fi", r_f, o_p - o_f)
    want = np.asarray(joint["parent_location"]) + np.stack(
        [tx, ty, np.full_like(tx, 0.00275)], axis=1)
    np.testing.assert_allclose(local, want, atol=1e-12)
    rel = np.einsum("fji,fjk->fik", r_f, r_p)
    np.testing.assert_allclose(np.arctan2(rel[:, 1, 0], rel[:, 0, 0]), rz, atol=1e-12)
    same = leg_body_frames({"knee_angle": knots, "knee_angle_beta": knots})
    np.testing.assert_allclose(same["patella"][1], o_p, atol=0)


def test_multi_belly_leg_segments_bulge_away_from_the_hip():
    """Gluteus maximus / medius and adductor magnus segments are oriented from their
    neighbours (the deltoid's rule): rotations, the height axis away from the hip centre
    (their ``inner`` point) in the rest pose, and never flipping over hip flexion and
    abduction sweeps in 5 deg steps."""
    table = load_muscle_table()
    for name in PARTS:
        assert table.muscle(name).inner_bone == "femur"
        assert not table.muscle(name).inner_point.any()
    for leg in (ReferenceLeg(hip_flexion_deg=np.arange(0, 101, 5.0)),
                ReferenceLeg(hip_adduction_deg=-np.arange(0, 41, 5.0))):
        st = compute_muscle_states(leg, ReferenceLeg(), table, sides=("right",))
        hip = leg.origin[("right", "femur")]
        for name in PARTS:
            for k in st.rows("right", name):
                r = st.rotation[:, k]
                np.testing.assert_allclose(np.einsum("fji,fjk->fik", r, r),
                                           np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
                assert np.dot(r[0, :, 1], st.centre[0, k] - hip[0]) > 0, (name, k)
                turn = np.einsum("fi,fi->f", r[1:, :, 1], r[:-1, :, 1])
                # no flip (cos -1); the ischial part of the adductor magnus turns fastest,
                # 32 deg per 5 deg step at hip 80-90 deg, where its neighbours' vectors
                # (whose cross product is its height axis) come close to parallel
                assert np.all(turn > 0.8), (name, k, turn.min())


def _quadrant_side_per_frame(px, py, qx, qy, tp, tq, ap, aq, r, axis, sign):
    """One frame of OpenSim's constrained-cylinder choice, written out with scalars (the
    reference for the vectorised :func:`~musclemotion.muscles.wrapping._quadrant_side`)."""
    def dsign(x):
        return 1.0 if x >= 0.0 else -1.0

    pa, qa = (px, qx) if axis == 0 else (py, qy)
    dx, dy = qx - px, qy - py
    t = -(px * dx + py * dy) / max(dx * dx + dy * dy, 1e-12)
    nx, ny = px + t * dx, py + t * dy
    cuts = nx * nx + ny * ny < r * r and 0.0 < t < 1.0
    near = nx if axis == 0 else ny
    if dsign(pa) == sign or dsign(qa) == sign:
        wrapped = cuts or (dsign(pa) != dsign(qa) and dsign(near) != sign)
    else:
        wrapped = True
    trig = math.cos if axis == 0 else math.sin

    def on(a):
        return dsign(trig(a)) == sign

    a1, b1, a2, b2 = on(tp + ap), on(tp - ap), on(tq + aq), on(tq - aq)
    if a1 and b1:
        ccw = not a2
    elif a1:
        ccw = True
    elif b1:
        ccw = False
    elif a2:
        ccw = False
    elif b2:
        ccw = True
    else:
        def wrapped_angle(x):
            return abs(math.atan2(math.sin(x), math.cos(x)))
        ccw = wrapped_angle((tq - aq) - (tp + ap)) > wrapped_angle((tq + aq) - (tp - ap))
    return (1.0 if ccw else -1.0), wrapped


@pytest.mark.parametrize("axis,sign", [(0, 1), (0, -1), (1, 1), (1, -1)])
def test_quadrant_choice_matches_a_per_frame_reference(axis, sign):
    """The vectorised quadrant rule (way round and whether it wraps) agrees frame by frame
    with the scalar rules, over random ends all round a unit cylinder (every branch,
    including ends with no tangent point on the allowed half)."""
    from musclemotion.muscles.wrapping import _quadrant_side

    rng = np.random.default_rng(11 + axis + sign)
    n = 4000
    px, py, qx, qy = rng.uniform(-3.0, 3.0, (4, n))
    dp, dq = np.hypot(px, py), np.hypot(qx, qy)
    r = np.minimum(1.0, np.minimum(dp, dq))
    tp, tq = np.arctan2(py, px), np.arctan2(qy, qx)
    ap, aq = np.arccos(np.clip(r / dp, -1, 1)), np.arccos(np.clip(r / dq, -1, 1))
    s, wrapped = _quadrant_side(px, py, qx, qy, tp, tq, ap, aq, r, (axis, sign))
    ref = [_quadrant_side_per_frame(*v, axis, sign)
           for v in zip(px, py, qx, qy, tp, tq, ap, aq, r, strict=True)]
    assert np.array_equal(s, [x[0] for x in ref])
    assert np.array_equal(wrapped, [x[1] for x in ref])
    assert 0 < np.count_nonzero(s > 0) < n and 0 < np.count_nonzero(wrapped) < n
