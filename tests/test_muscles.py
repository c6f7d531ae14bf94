"""Muscle model: closed forms, slow per-frame references, the OpenSim reference figures on
the Holzbaur arm, volume conservation, orientation, wrapping and mirroring.

The Holzbaur arm (:class:`ReferenceArm`) is posed by joint angles with the OpenSim Arm26
joint axes; it is the model the table's points come from, so the elbow figures compare the
table + path model against the figures the issue quotes from the OpenSim models.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from musclemotion.errors import MusclemotionError
from musclemotion.muscles import TABLE_COLUMNS, compute_muscle_states, load_muscle_table
from musclemotion.muscles import activation as act_mod
from musclemotion.muscles.fusiform import semi_axes
from musclemotion.muscles.reference import MIRROR, ReferenceArm
from musclemotion.muscles.table import parse_muscle_table
from musclemotion.muscles.wrapping import (
    SPHERE_EASE,
    cumulative_length,
    points_at,
    push_out_of_ellipsoid,
    wrap_cylinder,
    wrap_sphere,
)

REST = ReferenceArm()
#: arm26 "base" -> our scapula frame (table header): - GH in base + GH in scapula
ARM26_BASE_SHIFT = -np.array([-0.017545, -0.007, 0.170]) + np.array([-0.00955, -0.034001,
                                                                     0.008997])
RNG = np.random.default_rng(7)

#: OpenSim reference: relative musculotendon length change, elbow 0 -> 130 deg (issue 3)
ELBOW_FIGURES = {"biceps_long": -0.20, "biceps_short": -0.24, "brachialis": -0.28,
                 "triceps_long": 0.17, "triceps_lateral": 0.29, "triceps_medial": 0.31}


def states_of(arm: ReferenceArm, **kw):
    return compute_muscle_states(arm, REST, **kw)


def change(st, side, muscle, seg=0):
    k = st.row(side, muscle, seg)
    return st.length_m[-1, k] / st.length_m[0, k] - 1.0


# ------------------------------------------------------------------ closed forms
def test_semi_axes_keep_volume_and_ratio():
    v = RNG.uniform(1e-5, 1e-3, 50)
    r = RNG.uniform(0.3, 2.0, 50)
    length = RNG.uniform(0.02, 0.3, 50)
    a, b, c = semi_axes(v, r, length)
    np.testing.assert_allclose(4 / 3 * np.pi * a * b * c, v, rtol=1e-12)
    np.testing.assert_allclose(a / b, r, rtol=1e-12)
    np.testing.assert_allclose(c, length / 2, rtol=1e-15)


def _random_frame(n):
    q, _ = np.linalg.qr(RNG.normal(size=(n, 3, 3)))
    return q


def test_sphere_wrap_matches_closed_form():
    n = 200
    f = 40
    centre = RNG.normal(size=(f, 3))
    rad = RNG.uniform(0.01, 0.05, f)
    d = rad * RNG.uniform(1.2, 3.0, f)
    theta = RNG.uniform(0.5, 3.0, f)
    basis = _random_frame(f)
    e1, e2 = basis[:, :, 0], basis[:, :, 1]
    p = centre + d[:, None] * e1
    q = centre + d[:, None] * (np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2)
    inner = wrap_sphere(p, q, centre, rad, n, ease=0.0)
    path = np.concatenate([p[:, None], inner, q[:, None]], axis=1)
    length = cumulative_length(path)[:, -1]
    alpha = np.arccos(rad / d)
    wraps = theta > 2 * alpha
    closed = np.where(wraps, 2 * np.sqrt(d ** 2 - rad ** 2) + rad * (theta - 2 * alpha),
                      np.linalg.norm(q - p, axis=1))
    np.testing.assert_allclose(length, closed, rtol=2e-5)   # polygon excess ~ (phi/2n)^2 / 3
    assert wraps.any() and (~wraps).any()
    # tangent points lie on the sphere, and no point of the path is inside it
    dist = np.linalg.norm(inner - centre[:, None], axis=-1)
    np.testing.assert_allclose(dist[wraps][:, [0, -1]], np.broadcast_to(
        rad[wraps, None], (wraps.sum(), 2)), rtol=1e-9)
    fine = _densify(path)
    assert np.all(np.linalg.norm(fine - centre[:, None], axis=-1) >= rad[:, None] * (1 - 1e-4))


def test_sphere_wrap_eases_through_the_centre_instead_of_flipping():
    """A leg swept across the centre of a sphere: the shortest way (``ease=0``) flips to
    the opposite side (its arc's midpoint jumps by about the diameter in one step); eased,
    the arc shrinks onto the straight leg, every step moves it by at most the leg's step
    over ``SPHERE_EASE`` (plus the polygon's excess), and legs clear of the eased band keep
    the exact shortest path."""
    rad, k = 0.027, 401
    off = np.linspace(-0.02, 0.02, k)                  # the leg's signed distance, m
    centre = np.zeros((k, 3))
    p = np.stack([np.full(k, -0.05), off, np.zeros(k)], axis=1)
    q = np.stack([np.full(k, 0.05), off + 0.004, np.zeros(k)], axis=1)
    exact = wrap_sphere(p, q, centre, rad, 9, ease=0.0)
    eased = wrap_sphere(p, q, centre, rad, 9)
    mid_exact, mid_eased = exact[:, 4], eased[:, 4]
    step = np.linalg.norm(np.diff(p, axis=0), axis=-1).max()
    assert np.linalg.norm(np.diff(mid_exact, axis=0), axis=-1).max() > 1.5 * rad
    assert np.linalg.norm(np.diff(mid_eased, axis=0), axis=-1).max() <= (
        1.2 * step / SPHERE_EASE)
    # the leg's distance from the centre (from its nearest point, an independent formula)
    dist = np.abs(off + 0.002) / np.sqrt(1 + (0.004 / 0.1) ** 2)
    clear = dist > SPHERE_EASE * rad * 1.01
    assert clear.any() and (~clear).any()
    np.testing.assert_allclose(eased[clear], exact[clear], atol=1e-12)
    # inside the band the arc keeps to a sphere of radius dist / SPHERE_EASE
    band = (dist < SPHERE_EASE * rad * 0.99) & (dist > 1e-4)
    r_in = np.linalg.norm(eased[band][:, [0, -1]], axis=-1)
    np.testing.assert_allclose(r_in, np.broadcast_to((dist[band] / SPHERE_EASE)[:, None],
                                                     r_in.shape), rtol=1e-6)
    with pytest.raises(ValueError):
        wrap_sphere(p, q, centre, rad, 9, ease=1.0)


def _densify(path, k=20):
    t = np.linspace(0, 1, k, endpoint=False)
    a, b = path[:, :-1], path[:, 1:]
    return (a[:, :, None] + t[None, None, :, None] * (b - a)[:, :, None]).reshape(
        path.shape[0], -1, 3)


def test_cylinder_wrap_is_the_geodesic_and_respects_direction():
    f = 30
    n = 400
    frames = _random_frame(f)
    ex, ey, ez = frames[:, :, 0], frames[:, :, 1], frames[:, :, 2]
    c = RNG.normal(size=(f, 3))
    rad = 0.016
    dp, dq = RNG.uniform(0.0165, 0.025, f), RNG.uniform(0.0165, 0.025, f)
    ang = RNG.uniform(2.2, 3.0, f)            # counter-clockwise separation, < pi
    hp, hq = RNG.uniform(-0.02, 0.02, f), RNG.uniform(-0.02, 0.02, f)
    p = c + dp[:, None] * ex + hp[:, None] * ez
    q = c + dq[:, None] * (np.cos(ang)[:, None] * ex + np.sin(ang)[:, None] * ey) \
        + hq[:, None] * ez
    a_p, a_q = np.arccos(rad / dp), np.arccos(rad / dq)
    assert np.all(ang > a_p + a_q)            # all of them wrap
    for direction, sweep in ((1, ang), (0, ang), (-1, 2 * np.pi - ang)):
        inner = wrap_cylinder(p, q, c, ex, ey, ez, rad, direction, n)
        path = np.concatenate([p[:, None], inner, q[:, None]], axis=1)
        planar = np.sqrt(dp ** 2 - rad ** 2) + rad * (sweep - a_p - a_q) + np.sqrt(
            dq ** 2 - rad ** 2)
        closed = np.sqrt(planar ** 2 + (hq - hp) ** 2)   # unrolled cylinder: straight line
        np.testing.assert_allclose(cumulative_length(path)[:, -1], closed, rtol=1e-5)
        # which side: the arc's midpoint angle lies inside the swept interval
        mid = inner[:, n // 2] - c
        mid_ang = np.arctan2(np.sum(mid * ey, 1), np.sum(mid * ex, 1))
        if direction >= 0:
            assert np.all(np.sin(mid_ang) > 0)      # counter-clockwise from ex: upper half
        else:
            assert np.all(np.sin(mid_ang) < 0)


def test_cylinder_leg_that_clears_stays_straight():
    f = 10
    c = np.zeros((f, 3))
    ex, ey, ez = (np.tile(v, (f, 1)) for v in np.eye(3))
    p = np.tile([0.05, 0.03, 0.0], (f, 1))
    q = np.tile([-0.05, 0.03, 0.01], (f, 1))     # passes 3 cm above, radius 1.6 cm
    inner = wrap_cylinder(p, q, c, ex, ey, ez, 0.016, 1, 5)
    path = np.concatenate([p[:, None], inner, q[:, None]], axis=1)
    np.testing.assert_allclose(cumulative_length(path)[:, -1], np.linalg.norm(q - p, axis=1))


def test_push_out_of_ellipsoid():
    f = 20
    axes = _random_frame(f)
    radii = RNG.uniform(0.05, 0.2, (f, 3))
    c = RNG.normal(size=(f, 3))
    loc = RNG.normal(size=(f, 4, 3))
    loc[:, :2] *= 0.3 / np.linalg.norm(loc[:, :2], axis=-1, keepdims=True)   # inside
    loc[:, 2:] *= 1.5 / np.linalg.norm(loc[:, 2:], axis=-1, keepdims=True)   # outside
    x = c[:, None] + np.einsum("fij,fpj->fpi", axes, loc * radii[:, None])
    y = push_out_of_ellipsoid(x, c, axes, radii)
    back = np.einsum("fji,fpj->fpi", axes, y - c[:, None]) / radii[:, None]
    np.testing.assert_allclose(np.linalg.norm(back[:, :2], axis=-1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(y[:, 2:], x[:, 2:], atol=1e-15)
    # moved radially in normalised coordinates
    cosang = np.sum(back[:, :2] * loc[:, :2], -1) / np.linalg.norm(loc[:, :2], axis=-1)
    np.testing.assert_allclose(cosang, 1.0, rtol=1e-12)


def test_points_at_matches_a_per_frame_loop():
    f, p = 12, 7
    path = np.cumsum(RNG.normal(size=(f, p, 3)), axis=1)
    cum = cumulative_length(path)
    s = RNG.uniform(-0.5, 1.1, (f, 5)) * cum[:, -1:]
    got = points_at(path, cum, s)
    for i in range(f):
        for j in range(5):
            target = min(max(s[i, j], 0.0), cum[i, -1])
            walked = 0.0
            for a, b in zip(path[i, :-1], path[i, 1:], strict=True):
                seg = float(np.linalg.norm(b - a))
                if walked + seg >= target - 1e-15:
                    ref = a + (b - a) * ((target - walked) / seg)
                    break
                walked += seg
            np.testing.assert_allclose(got[i, j], ref, atol=1e-12)


# ------------------------------------------------------------------ the OpenSim figures
def test_rest_lengths_match_the_opensim_default_lengths(anatomy_dir):
    """Our paths on the Holzbaur arm at rest vs the MT lengths arm26 reports at its default
    pose (muscle_parameters.csv), within 1 % plus, where the table moved the origin to
    TSM2019's, the distance it moved (a path changes by at most its end's displacement)."""
    import csv

    ref = {r["muscle_key"]: float(r["mt_length_at_model_default_pose_m"])
           for r in csv.DictReader(open(anatomy_dir / "muscle_parameters.csv"))
           if r["source_model"] == "arm26"}
    first = {}
    for r in csv.DictReader(open(anatomy_dir / "muscle_path_points.csv")):
        if r["source_model"] == "arm26" and r["point_index"] == "0":
            p = np.array([float(r["x_m"]), float(r["y_m"]), float(r["z_m"])])
            first[r["muscle_key"]] = p + ARM26_BASE_SHIFT if r["body"] == "base" else p
    table = load_muscle_table()
    st = states_of(REST)
    for muscle in ("brachialis", "biceps_short", "triceps_long", "triceps_lateral",
                   "triceps_medial", "biceps_long"):
        k = st.row("right", muscle)
        moved = np.linalg.norm(table.muscle(muscle).segments[0].points[0].at - first[muscle])
        assert abs(st.length_m[0, k] - ref[muscle]) <= 0.01 * ref[muscle] + moved, muscle


def test_elbow_sweep_matches_opensim_figures():
    st = states_of(ReferenceArm(elbow_deg=np.linspace(0, 130, 131)))
    for muscle, fig in ELBOW_FIGURES.items():
        for side in ("right", "left"):
            got = change(st, side, muscle)
            assert np.sign(got) == np.sign(fig), (muscle, got)
            assert abs(got - fig) <= 0.3 * abs(fig), (muscle, got, fig)


def test_shoulder_sweeps_sign_and_rough_size():
    sweep = np.linspace(0, 120, 121)
    abd = states_of(ReferenceArm(abduction_deg=sweep))
    flex = states_of(ReferenceArm(flexion_deg=sweep))
    middle, anterior, posterior = 4, 0, 7          # pure TSM2019 M, A, P segments
    for side in ("right", "left"):
        checks = [(change(abd, side, "deltoid", middle), -0.35),
                  (change(flex, side, "deltoid", anterior), -0.33),
                  (change(flex, side, "deltoid", posterior), 0.25)]
        for got, fig in checks:
            assert np.sign(got) == np.sign(fig) and 0.5 * abs(fig) <= abs(got) <= 1.5 * abs(fig)
        for seg in (3, 5):                          # sternal and costal parts
            assert 0.20 <= change(abd, side, "pectoralis_major", seg) <= 0.45


# ------------------------------------------------------------------ invariants
def _mixed_motion(f=240):
    t = np.linspace(0, 1, f)
    return ReferenceArm(abduction_deg=60 + 55 * np.sin(5 * t), flexion_deg=40 * np.sin(3 * t),
                        elbow_deg=70 + 65 * np.sin(7 * t), rotation_deg=30 * np.sin(4 * t),
                        left=(50 * t, 100 * t, 140 * t, -20 * t))


def test_volume_constant_every_frame_every_row():
    st = states_of(_mixed_motion(), activation={"biceps_long": np.linspace(0, 1, 240)})
    v0 = st.volume_m3[0]
    assert np.max(np.abs(st.volume_m3 / v0 - 1)) < 1e-9
    # and the shapes really have that volume
    a, b, c = st.radius_a_m, st.radius_b_m, st.half_length_m
    cone = np.array([k == "multi_attachment" for k in st.kinds])
    ell = 4 / 3 * np.pi * a * b * c
    con = np.pi * a ** 2 * (2 * c) / 3
    shape_v = np.where(cone[None], con, ell)
    assert np.max(np.abs(shape_v / v0 - 1)) < 1e-9
    np.testing.assert_array_equal(a[:, cone], b[:, cone])
    # belly + tendon = musculotendon length
    np.testing.assert_allclose(st.belly_length_m + st.tendon_length_m, st.length_m, rtol=1e-12)
    np.testing.assert_allclose(st.strain, st.length_m / st.rest_length_m - 1, rtol=1e-12)
    assert np.all(np.isfinite(st.centre)) and np.all(np.isfinite(st.rotation))


def test_rotations_are_rotations():
    st = states_of(_mixed_motion())
    r = st.rotation
    np.testing.assert_allclose(np.einsum("fkji,fkjl->fkil", r, r),
                               np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)


def test_height_axis_outward_and_never_flips():
    st = states_of(_mixed_motion())
    for side in ("right", "left"):
        anterior = _mixed_motion().to_world(side, "humerus", np.array([[0, 0, 0], [1.0, 0, 0]]))
        ant = anterior[:, 1] - anterior[:, 0]
        for muscle, sign in (("biceps_long", 1), ("biceps_short", 1), ("brachialis", 1),
                             ("triceps_long", -1), ("triceps_lateral", -1),
                             ("triceps_medial", -1)):
            y = st.rotation[:, st.row(side, muscle), :, 1]
            assert np.all(sign * np.sum(y * ant, -1) > 0.5), (side, muscle)
            assert np.all(np.sum(y[1:] * y[:-1], -1) > 0.95)
        # deltoid: the carried y never flips (it turns smoothly with the arm)
        for s in range(8):
            y = st.rotation[:, st.row(side, "deltoid", s), :, 1]
            assert np.all(np.sum(y[1:] * y[:-1], -1) > 0.9)


def test_deltoid_height_axis_outward_at_rest():
    """The seed's y (sign fixed at rest) points away from the humeral head at rest.  (Posed,
    it is carried on the humerus, which does not keep it outward either: on CMU 05_10
    4% of the deltoid's segment frames point it inwards, 5.5% with the seed's y in every
    frame; an ellipsoid is the same for y and -y.)"""
    st = states_of(REST)
    for side in ("right", "left"):
        gh = REST.joint_centre(side, "gh")
        for s in range(8):
            k = st.row(side, "deltoid", s)
            away = st.centre[:, k] - gh
            cos = np.sum(st.rotation[:, k, :, 1] * away, -1) / np.linalg.norm(away, axis=-1)
            assert np.all(cos > 0.5), (side, s)


def test_triceps_never_cuts_through_the_elbow():
    elbow = np.linspace(0, 150, 301)
    arm = ReferenceArm(elbow_deg=elbow)
    st = states_of(arm)
    table = load_muscle_table()
    cyl = table.surfaces["elbow_cylinder"]
    for side in ("right", "left"):
        pts = arm.to_world(side, "humerus", np.array([cyl.centre, cyl.centre + cyl.axes[:, 2]]))
        c, u = pts[:, 0], pts[:, 1] - pts[:, 0]
        for muscle in ("triceps_long", "triceps_lateral", "triceps_medial"):
            k = st.row(side, muscle)
            fine = _densify(st.paths[(side, muscle, 0)], 50)
            rel = fine - c[:, None]
            radial = rel - np.sum(rel * u[:, None], -1, keepdims=True) * u[:, None]
            assert np.min(np.linalg.norm(radial, axis=-1)) >= cyl.radii_m[0] * (1 - 1e-6)
            ins = st.paths[(side, muscle, 0)][:, -1]
            step = np.abs(np.diff(st.length_m[:, k]))
            # continuity: the length moves no more than its moving end does
            assert np.all(step <= np.linalg.norm(np.diff(ins, axis=0), axis=-1) + 1e-12)
            assert np.all(np.diff(st.length_m[:, k]) > 0)     # lengthens all the way


def _leg_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance (m) of ``c`` from the segments ``a`` -> ``b`` [F, 3]."""
    d = b - a
    t = np.clip(np.einsum("fi,fi->f", c - a, d) / np.einsum("fi,fi->f", d, d), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * d - c, axis=-1)


def test_deltoid_passes_over_the_humeral_head():
    """Every deltoid path keeps outside the humeral head sphere, except where one of its
    straight legs passes within SPHERE_EASE of the radius from the centre: there it keeps
    outside the eased sphere, radius (leg distance) / SPHERE_EASE.  The price of not
    flipping: on these sweeps a leg passes 1.1 mm from the centre and its path 24.9 mm into
    the 27.2 mm head (measured; none went in before the ease)."""
    sweep = np.linspace(0, 120, 61)
    table = load_muscle_table()
    sph = table.surfaces["humeral_head_sphere"]
    for arm in (ReferenceArm(abduction_deg=sweep), ReferenceArm(flexion_deg=sweep),
                _mixed_motion()):
        st = states_of(arm)
        for side in ("right", "left"):
            c = arm.to_world(side, "humerus", sph.centre[None])[:, 0]
            for s in range(8):
                pts = [arm.to_world(side, pt.bone, np.asarray(pt.at)[None])[:, 0]
                       for pt in table.muscle("deltoid").segments[s].points]
                leg = np.minimum.reduce([_leg_distance(a, b, c)
                                         for a, b in zip(pts[:-1], pts[1:], strict=True)])
                ends = np.min([np.linalg.norm(x - c, axis=-1) for x in pts], axis=0)
                allowed = np.minimum.reduce([np.full(len(c), sph.radii_m[0]), ends,
                                             leg / SPHERE_EASE])
                fine = _densify(st.paths[(side, "deltoid", s)], 30)
                d = np.linalg.norm(fine - c[:, None], axis=-1).min(axis=1)
                assert np.all(d >= allowed * (1 - 1e-6)), (side, s)
                clear = leg >= SPHERE_EASE * sph.radii_m[0]
                assert np.all(d[clear] >= sph.radii_m[0] * (1 - 1e-6)), (side, s)


def test_tendons_have_their_length_and_end_at_the_belly():
    st = states_of(_mixed_motion())
    table = load_muscle_table()
    for k, key in enumerate(st.keys):
        tend = st.tendons[key]
        if st.kinds[k] == "multi_attachment":
            assert tend == ()
            continue
        prox, dist = tend
        lp = cumulative_length(prox)[:, -1]
        ld = cumulative_length(dist)[:, -1]
        off = table.muscle(key[1]).belly_offset
        if off == 0:
            np.testing.assert_allclose(lp + ld, st.tendon_length_m[:, k], rtol=1e-9,
                                       atol=1e-12)
        else:   # belly ends moved off the path by |off| a: each tendon bridges that much
            slack = 2 * abs(off) * st.radius_a_m[:, k]
            assert np.all(lp + ld >= st.tendon_length_m[:, k] - slack - 1e-12)
            assert np.all(lp + ld <= st.tendon_length_m[:, k] + slack + 1e-12)
        np.testing.assert_allclose(prox[:, 0], st.paths[key][:, 0], atol=1e-12)
        np.testing.assert_allclose(dist[:, -1], st.paths[key][:, -1], atol=1e-12)
        # the belly spans the gap between the tendons: its centre is on the path halfway
        gap = np.linalg.norm(dist[:, 0] - prox[:, -1], axis=-1)
        assert np.all(gap <= st.belly_length_m[:, k] + 1e-12)


def test_mirrored_motion_gives_mirrored_states():
    a = (np.linspace(0, 90, 50), np.linspace(0, 30, 50), np.linspace(10, 120, 50), 0.0)
    b = (20.0, np.linspace(60, 0, 50), np.linspace(100, 0, 50), np.linspace(0, 30, 50))
    s1 = states_of(ReferenceArm(*a, left=b))
    s2 = states_of(ReferenceArm(*b, left=a))
    other = {"right": "left", "left": "right"}
    for k, (side, m, g) in enumerate(s1.keys):
        j = s2.row(other[side], m, g)
        np.testing.assert_allclose(s2.length_m[:, j], s1.length_m[:, k], rtol=1e-12)
        for name in ("radius_a_m", "radius_b_m", "half_length_m", "activation", "volume_m3"):
            np.testing.assert_allclose(getattr(s2, name)[:, j], getattr(s1, name)[:, k],
                                       rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(s2.centre[:, j], s1.centre[:, k] @ MIRROR, atol=1e-12)
        r1, r2 = s1.rotation[:, k], s2.rotation[:, j]
        np.testing.assert_allclose(r2[..., 1:], MIRROR @ r1[..., 1:], atol=1e-9)
        np.testing.assert_allclose(r2[..., 0], -(r1[..., 0] @ MIRROR), atol=1e-9)


# ------------------------------------------------------------------ activation
def _gauss_slow(x, sigma):
    """Per-frame Gaussian smoothing (truncate 4 sigma, edge values repeated)."""
    rad = int(4 * sigma + 0.5)
    w = np.exp(-0.5 * (np.arange(-rad, rad + 1) / sigma) ** 2)
    w /= w.sum()
    out = np.empty_like(x)
    n = len(x)
    for i in range(n):
        acc = 0.0
        for j, wj in zip(range(-rad, rad + 1), w, strict=True):
            acc += wj * x[min(max(i + j, 0), n - 1)]
        out[i] = acc
    return out


def test_activation_rule_matches_the_documented_formula():
    fps = 120.0
    t = np.arange(300) / fps
    strain = np.stack([-0.3 * np.sin(2 * t) ** 2, 0.1 * np.sin(9 * t), -0.05 * t], axis=1)
    got = act_mod.estimate_activation(strain, fps)
    sigma = act_mod.SMOOTH_S * fps
    for k in range(strain.shape[1]):
        sm = _gauss_slow(strain[:, k], sigma)
        rate = np.empty_like(sm)
        rate[1:-1] = (sm[2:] - sm[:-2]) * fps / 2
        rate[0], rate[-1] = (sm[1] - sm[0]) * fps, (sm[-1] - sm[-2]) * fps
        raw = np.clip(0.05 + 2.0 * np.maximum(0, -strain[:, k])
                      + 0.5 * np.maximum(0, -rate), 0, 1)
        ref = np.clip(_gauss_slow(raw, sigma), 0, 1)
        np.testing.assert_allclose(got[:, k], ref, atol=1e-12)


def test_activation_bulges_at_constant_volume():
    arm = ReferenceArm(elbow_deg=np.linspace(0, 90, 20))
    low = states_of(arm, activation={"biceps_long": 0.0})
    high = states_of(arm, activation={"right:biceps_long": 1.0})
    table = load_muscle_table()
    k = low.row("right", "biceps_long")
    kl = low.row("left", "biceps_long")
    np.testing.assert_array_equal(high.activation[:, k], 1.0)
    assert np.all(high.activation[:, kl] == low.activation[:, kl] * 0 + high.activation[:, kl])
    r0 = table.muscle("biceps_long").height_to_width
    np.testing.assert_allclose(low.radius_a_m[:, k] / low.radius_b_m[:, k], r0, rtol=1e-12)
    np.testing.assert_allclose(high.radius_a_m[:, k] / high.radius_b_m[:, k],
                               r0 * (1 + table.activation_bulge), rtol=1e-12)
    np.testing.assert_allclose(high.volume_m3[:, k], low.volume_m3[:, k], rtol=1e-12)
    np.testing.assert_allclose(high.half_length_m[:, k], low.half_length_m[:, k], rtol=1e-12)


def test_activation_options():
    names = load_muscle_table().names
    got = act_mod.parse_activation_options(["biceps_long=0.8", "left:deltoid=0.25"], names)
    assert got == {"biceps_long": 0.8, "left:deltoid": 0.25}
    for bad in ("biceps=0.5", "biceps_long", "biceps_long=2", "middle:deltoid=0.1",
                "deltoid=x"):
        with pytest.raises(MusclemotionError):
            act_mod.parse_activation_options([bad], names)
    st = states_of(ReferenceArm(elbow_deg=[0.0, 10.0]), activation=got)
    for k, (side, m, _) in enumerate(st.keys):
        if m == "biceps_long":
            assert np.all(st.activation[:, k] == 0.8)
        if m == "deltoid":
            assert np.all(st.activation[:, k] == 0.25) == (side == "left")
    with pytest.raises(MusclemotionError):
        states_of(ReferenceArm(elbow_deg=[0.0, 10.0]), activation={"biceps_long": [0.1]})


# ------------------------------------------------------------------ table and columns
def test_table_against_the_anatomy_data(anatomy_dir):
    """Points and volumes of the shipped table, recomputed from the shared CSVs."""
    import csv

    table = load_muscle_table()
    sigma = table.specific_tension_Pa
    pts = list(csv.DictReader(open(anatomy_dir / "muscle_path_points.csv")))
    par = {(r["source_model"], r["model_muscle"]): r
           for r in csv.DictReader(open(anatomy_dir / "muscle_parameters.csv"))}
    shift = ARM26_BASE_SHIFT
    tsm_origin = {m: np.array([float(r["x_m"]), float(r["y_m"]), float(r["z_m"])])
                  for r in pts for m in ("BIC_long", "BIC_brevis", "TRIlong")
                  if r["source_model"] == "TSM2019" and r["model_muscle"] == m
                  and r["anatomical_role"] == "origin"}
    names = {"brachialis": "BRA", "biceps_long": "BIClong", "biceps_short": "BICshort",
             "triceps_long": "TRIlong", "triceps_lateral": "TRIlat", "triceps_medial": "TRImed"}
    for muscle, model in names.items():
        rows = [r for r in pts if r["source_model"] == "arm26" and r["model_muscle"] == model]
        src = []
        for r in rows:
            p = np.array([float(r["x_m"]), float(r["y_m"]), float(r["z_m"])])
            src.append(p + shift if r["body"] == "base" else p)
        seg = table.muscle(muscle).segments[0]
        got = [p.at for p in seg.points]
        if muscle == "biceps_short":
            src = [src[0]] + src[2:]               # documented: base via point left out
        # documented: scapular origins from TSM2019; biceps insertion on the radius frame
        tsm = {"biceps_long": "BIC_long", "biceps_short": "BIC_brevis",
               "triceps_long": "TRIlong"}.get(muscle)
        if tsm:
            src[0] = tsm_origin[tsm]
            assert seg.points[0].bone == "scapula"
        if muscle.startswith("biceps"):
            src[-1] = src[-1] - np.array([0.000400, -0.011503, 0.019999])
            assert seg.points[-1].bone == "radius"
        np.testing.assert_allclose(np.array(got), np.array(src), atol=5e-7)
        r = par[("arm26", model)]
        v = float(r["max_isometric_force_N"]) / sigma * float(r["optimal_fiber_length_m"])
        assert math.isclose(seg.volume_m3, v, rel_tol=1e-5)
        tf = float(r["tendon_slack_length_m"]) / float(r["mt_length_at_model_default_pose_m"])
        assert math.isclose(seg.tendon_fraction, tf, rel_tol=1e-5)
    for muscle, parts in (("deltoid", ("DeltoideusClavicle_A", "DeltoideusScapula_M",
                                       "DeltoideusScapula_P")),
                          ("pectoralis_major", ("PectoralisMajorClavicle_S",
                                                "PectoralisMajorThorax_M",
                                                "PectoralisMajorThorax_I"))):
        total = sum(float(par[("TSM2019", p)]["max_isometric_force_N"]) / sigma
                    * float(par[("TSM2019", p)]["optimal_fiber_length_m"]) for p in parts)
        got = sum(s.volume_m3 for s in table.muscle(muscle).segments)
        assert math.isclose(got, total, rel_tol=1e-5)
    assert len(table.muscle("deltoid").segments) >= 7
    assert len(table.muscle("pectoralis_major").segments) >= 6


def test_to_columns_layout():
    st = states_of(ReferenceArm(elbow_deg=np.linspace(0, 40, 5)))
    cols = st.to_columns()
    assert tuple(cols) == TABLE_COLUMNS
    f, k = st.length_m.shape
    assert all(len(v) == f * k for v in cols.values())
    for i, j in ((0, 0), (3, 17), (4, k - 1)):
        r = i * k + j
        assert cols["frame"][r] == st.frame_numbers[i]
        assert (cols["side"][r], cols["muscle"][r], cols["segment"][r]) == st.keys[j]
        assert cols["radius_a_m"][r] == st.radius_a_m[i, j]
        assert cols["activation"][r] == st.activation[i, j]


def test_select_keeps_rows_and_lazy_tendons():
    st = states_of(_mixed_motion(60))
    sub = st.select(slice(10, 20))
    assert sub.n_frames == 10 and sub.keys == st.keys
    np.testing.assert_array_equal(sub.length_m, st.length_m[10:20])
    key = ("left", "triceps_long", 0)
    np.testing.assert_array_equal(sub.tendons[key][1], st.tendons[key][1][10:20])
    assert len(sub.tendons) == len(st.keys)


@pytest.mark.parametrize("text, needle", [
    ('[[muscle]]\nname = "biceps"\nkind = "fusiform"\n', "unknown muscle name"),
    ('[[muscle]]\nname = "brachialis"\nkind = "blob"\n', "kind must be"),
    ('[[muscle]]\nname = "brachialis"\nkind = "fusiform"\n[[muscle.segment]]\n'
     'volume_m3 = 1e-4\npoints = [{ bone = "humerus", at = [0, 0, 0] }]\n', "at least"),
    ('[[muscle]\nname = "x"\n', "not valid TOML"),
    ('[[muscle]]\nname = "deltoid"\nkind = "multi_belly"\n[[muscle.segment]]\n'
     'volume_m3 = 1e-4\npoints = [{ bone = "scapula", at = [0, 0, 0] }, '
     '{ bone = "humerus", at = [0, -0.1, 0] }]\n[[muscle.segment]]\nvolume_m3 = 1e-4\n'
     'points = [{ bone = "scapula", at = [0, 0, 0] }, { bone = "scapula", at = [0, 0, 0.01] },'
     ' { bone = "humerus", at = [0, -0.1, 0] }]\n', "same number of points"),
])
def test_bad_tables_say_where(text, needle):
    with pytest.raises(MusclemotionError) as exc:
        parse_muscle_table(text, "bad.toml")
    assert needle in str(exc.value)
    assert exc.value.file == "bad.toml"
    assert exc.value.line is not None


def test_activation_follows_the_time_stamps():
    """A take resampled for video (30 fps) labelled with its source rate (120 fps): the
    rule uses the time stamps, so it equals the rule at 30 fps."""
    t = np.arange(90) / 30.0
    strain = np.stack([-0.2 * np.sin(3 * t) ** 2, 0.05 * np.cos(5 * t)], axis=1)
    got = act_mod.estimate_activation(strain, 120.0, times_s=t)
    np.testing.assert_allclose(got, act_mod.estimate_activation(strain, 30.0), atol=1e-12)
    assert not np.allclose(got, act_mod.estimate_activation(strain, 120.0))


def test_attachment_points_lie_on_the_bone_surfaces(anatomy_dir):
    """Every origin and insertion of the table within 1 cm of its bone's surface: the DAS3
    meshes (shared/data/anatomy/bones) brought into our frames by the anatomy module's
    registration; the surface is sampled at vertices, edge midpoints and face centres, so
    the distance found is an upper bound of the true one."""
    from scipy.spatial import cKDTree

    from musclemotion.anatomy.das3 import DAS3_MESHES, das3_to_holzbaur
    from musclemotion.geometry.obj import load_obj

    trees = {}
    for bone, name in DAS3_MESHES.items():
        mesh = load_obj(anatomy_dir / "bones" / name)
        v = das3_to_holzbaur(bone, mesh.vertices)
        tri = v[mesh.faces]
        samples = np.vstack([v, tri.mean(axis=1), (tri[:, 0] + tri[:, 1]) / 2,
                             (tri[:, 1] + tri[:, 2]) / 2, (tri[:, 2] + tri[:, 0]) / 2])
        trees[bone] = cKDTree(samples)
    far = []
    # the arm muscles only: the DAS3 thorax mesh is the ribs alone (no spine, no costal
    # cartilage) and there is no DAS3 pelvis, so the trunk muscles' spinal and pelvic
    # attachments have no surface here (TSM2019's serratus insertions also lie 2-5 cm
    # off the DAS3 scapula as registered: a known gap, see the trunk section)
    for m in load_muscle_table().muscles:
        if m.region != "arms":
            continue
        for sg in m.segments:
            for p in (sg.points[0], sg.points[-1]):
                d = trees[p.bone].query(p.at)[0]
                if d > 0.01:
                    far.append((m.name, sg.index, p.role, p.bone, round(d * 1000, 1)))
    assert not far, far
