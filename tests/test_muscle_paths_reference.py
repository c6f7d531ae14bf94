"""The batched muscle paths against a slow reference built here, row by row.

:func:`~musclemotion.muscles.compute_muscle_states` builds each muscle's paths for all its
segments at once in one point-major buffer: the bone points banked and mapped once per bone,
the wraps and the fans' control points writing their samples straight into the buffer,
legs shared between muscles wrapped once, arc lengths and points along the paths one pass
per path point, frames computed per coordinate.  The reference below does none of that:
one row (side, muscle, segment) at a time, every table point through ``to_world``, every
surface from its world centre and axis ends, each wrap on its own ``[F]`` arrays (frame-major,
no buffer), the pieces concatenated, lengths from ``np.linalg.norm``, points along the path
by ``searchsorted``.  The two must agree to 1e-12 m (paths, lengths, rest lengths, belly
centres) and 1e-9 (frame columns), on the shipped sample and on the bench's real take
(CMU 55_27, all 5003 frames).

The geometry of one wrap (``_wrap_leg``: cylinder, sphere, ellipsoid) is shared with the
model on purpose; it is checked against closed forms in test_muscles and test_leg_muscles,
and here each sample of a wrapped arc against its angle and radius evaluated directly
(the model steps the angles by rotations instead of calling cos and sin per sample).
"""

from __future__ import annotations

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.anatomy import anatomical_rest_pose, calibrate, pose_anatomy
from musclemotion.kinematics import forward_kinematics
from musclemotion.muscles import compute_muscle_states, load_muscle_table
from musclemotion.muscles.compute import _CHAIN_ITERATIONS, _compiled, _leg_points, _wrap_leg
from musclemotion.muscles.multi_attachment import control_points
from musclemotion.muscles.reference import MIRROR
from musclemotion.muscles.table import MIDLINE_BONES
from musclemotion.muscles.wrapping import wrap_cylinder, wrap_sphere

WRAP_SAMPLES = 6


#: the bones from the tibia down: a muscle whose points and wrap surfaces lie on these alone
#: does not cross the knee, and its tibial points and surfaces ride on the anatomy's shank
#: (the tibia without the walker knee's coupling)
SHANK_BONES = {"tibia", "talus", "calcaneus", "toes"}


def _frame(table, muscle, bone: str) -> str:
    """The frame ``muscle``'s point (or surface) on ``bone`` rides on."""
    on = {p.bone for sg in muscle.segments for p in sg.points}
    on |= {table.surfaces[w.surface].bone for sg in muscle.segments for w in sg.wraps}
    return "shank" if bone == "tibia" and on <= SHANK_BONES else bone


def _world(anat, side: str, bone: str, at) -> np.ndarray:
    """``[F, 3]`` world metres of one right-side model point on ``bone``."""
    p = np.asarray(at, dtype=float).reshape(1, 3)
    if bone in MIDLINE_BONES:                     # one frame for both sides: mirror left
        return anat.to_world("", bone, p @ MIRROR if side == "left" else p)[:, 0]
    return anat.to_world(side, bone, p)[:, 0]


def _surface(anat, side: str, s, frame: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World centre [F, 3], unit axes [F, 3, 3] (columns) and radii [F, 3] of a surface on
    ``frame``."""
    c = _world(anat, side, frame, s.centre)
    vecs = np.stack([_world(anat, side, frame, s.centre + s.axes[:, j] * s.radii_m[j]) - c
                     for j in range(3)], axis=-1)
    radii = np.linalg.norm(vecs, axis=1)
    return c, vecs / radii[:, None, :], radii


def _leg(comp, wr, surf, p, q, *, lazy: bool) -> np.ndarray | None:
    """``[F, n, 3]`` points of one leg over one surface, or None (lazy, no wrap)."""
    n = _leg_points(comp, wr, WRAP_SAMPLES)
    out = _wrap_leg(comp, wr, surf, p, q, WRAP_SAMPLES, lazy=lazy,
                    out=np.empty((n, len(p), 3)))
    return None if out is None else np.moveaxis(out, 0, 1)


def _reference_paths(anat, table, side: str, muscle) -> list[np.ndarray]:
    """Per segment, its path ``[F, P, 3]``, built alone (see the module docstring); a leg
    that wraps in no frame of any segment of the muscle has no points between its ends."""
    comp = _compiled(table)
    segs = muscle.segments
    pts = [[_world(anat, side, _frame(table, muscle, p.bone), p.at) for p in sg.points]
           for sg in segs]

    def surf(name):
        s = table.surfaces[name]
        return _surface(anat, side, s, _frame(table, muscle, s.bone))

    if muscle.kind == "multi_attachment" and muscle.control_points > 0:
        c, ax, radii = surf(muscle.control_surface)
        return [np.concatenate([p[0][:, None],
                                control_points(p[0], p[-1], muscle.control_points, c, ax,
                                               radii, muscle.control_push),
                                p[-1][:, None]], axis=1) for p in pts]
    pieces: list[list[np.ndarray]] = [[p[0][:, None]] for p in pts]
    for leg in range(len(pts[0]) - 1):
        wraps = [[w for w in sg.wraps if w.leg == leg] for sg in segs]
        if len(wraps[0]) == 1:
            arcs = [_leg(comp, w[0], surf(w[0].surface), p[leg], p[leg + 1], lazy=True)
                    for w, p in zip(wraps, pts, strict=True)]
            if any(a is not None for a in arcs):          # then every segment has points
                arcs = [_leg(comp, w[0], surf(w[0].surface), p[leg], p[leg + 1], lazy=False)
                        for w, p in zip(wraps, pts, strict=True)]
                for pc, a in zip(pieces, arcs, strict=True):
                    pc.append(a)
        elif wraps[0]:                                    # several surfaces in turn
            for pc, w, p in zip(pieces, wraps, pts, strict=True):
                a, b = p[leg], p[leg + 1]
                arcs = [None] + [_leg(comp, wk, surf(wk.surface), a, b, lazy=False)
                                 for wk in w[1:]]
                for _ in range(_CHAIN_ITERATIONS):
                    for k, wk in enumerate(w):
                        start = a if k == 0 else arcs[k - 1][:, -1]
                        end = b if k + 1 == len(w) else arcs[k + 1][:, 0]
                        arcs[k] = _leg(comp, wk, surf(wk.surface), start, end, lazy=False)
                pc.extend(arcs)
        for pc, p in zip(pieces, pts, strict=True):
            pc.append(p[leg + 1][:, None])
    return [np.concatenate(pc, axis=1) for pc in pieces]


def _length(path: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(path, axis=1), axis=-1).sum(axis=1)


def _point_at(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``[F, 3]`` points at arc length ``s`` [F] along ``path`` [F, P, 3] (clamped), found by
    one ``searchsorted`` over all frames' cumulative lengths laid end to end."""
    f, p = path.shape[:2]
    seg = np.linalg.norm(np.diff(path, axis=1), axis=-1)
    cum = np.concatenate([np.zeros((f, 1)), np.cumsum(seg, axis=1)], axis=1)
    s = np.clip(s, 0.0, cum[:, -1])
    gap = cum[:, -1].max() + 1.0                      # frames laid end to end
    flat = (cum + gap * np.arange(f)[:, None]).ravel()
    i = np.searchsorted(flat, s + gap * np.arange(f), side="right") - 1
    j = np.clip(i - np.arange(f) * p, 0, p - 2)
    rows = np.arange(f)
    a, b = path[rows, j], path[rows, j + 1]
    t = np.clip((s - cum[rows, j]) / np.maximum(seg[rows, j], 1e-300), 0.0, 1.0)
    return a + t[:, None] * (b - a)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _polygon(phi: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample of arcs of angle ``phi`` [W] (module docstring of ``wrapping``): the
    fraction of the arc [W, n], the radius factor [W, n] and the polygon length from the
    first tangent point in radii [W, n], each evaluated directly."""
    m = n - 2
    frac = np.concatenate([[0.0], (np.arange(1, m + 1) - 0.5) / m, [1.0]])
    half = phi / (2 * m)
    radius = np.ones((len(phi), n))
    radius[:, 1:-1] = 1.0 / np.cos(half)[:, None]
    steps = np.concatenate([[0.0], 2 * np.arange(1, m + 1) - 1, [2 * m]])
    return np.broadcast_to(frac, radius.shape), radius, steps * np.tan(half)[:, None]


@pytest.mark.parametrize("n", [3, 6, 9, 400])
def test_arc_samples_match_their_angles_evaluated_directly(n):
    rng = np.random.default_rng(n)
    f = 200
    frames = np.linalg.qr(rng.normal(size=(f, 3, 3)))[0]
    ex, ey, ez = frames[:, :, 0], frames[:, :, 1], frames[:, :, 2]
    c = rng.normal(size=(f, 3))
    r = rng.uniform(0.005, 0.05, f)
    dp, dq = r * rng.uniform(1.01, 3.0, f), r * rng.uniform(1.01, 3.0, f)
    tp, sep = rng.uniform(-np.pi, np.pi, f), rng.uniform(2.0, 3.1, f)
    hp, hq = rng.uniform(-0.05, 0.05, f), rng.uniform(-0.05, 0.05, f)
    ap, aq = np.arccos(r / dp), np.arccos(r / dq)
    keep = sep > ap + aq + 0.05                          # these wrap, counter-clockwise
    tq = tp + sep

    def at(d, ang, h):
        return c + d[:, None] * (np.cos(ang)[:, None] * ex + np.sin(ang)[:, None] * ey) \
            + h[:, None] * ez

    got = wrap_cylinder(at(dp, tp, hp), at(dq, tq, hq), c, ex, ey, ez, r, 1, n)[keep]
    phi = (sep - ap - aq)[keep]
    frac, rad, poly = _polygon(phi, n)
    beta = (tp + ap)[keep, None] + phi[:, None] * frac
    tl_p, tl_q = np.sqrt(dp ** 2 - r ** 2)[keep], np.sqrt(dq ** 2 - r ** 2)[keep]
    rk = r[keep]
    total = tl_p + rk * poly[:, -1] + tl_q
    h = hp[keep, None] + (hq - hp)[keep, None] * (tl_p[:, None] + rk[:, None] * poly) \
        / total[:, None]
    rr = rk[:, None] * rad
    want = (c[keep, None] + (rr * np.cos(beta))[..., None] * ex[keep, None]
            + (rr * np.sin(beta))[..., None] * ey[keep, None] + h[..., None] * ez[keep, None])
    assert keep.sum() > 100
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)

    # the sphere: in the plane of p, q and the centre, from the tangent point nearest p
    e1, e2 = ex, ey
    dist = r * rng.uniform(1.05, 3.0, f)
    theta = rng.uniform(2.0, 3.1, f)
    p = c + dist[:, None] * e1
    q = c + dist[:, None] * (np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2)
    alpha = np.arccos(r / dist)
    keep = theta > 2 * alpha + 0.05
    got = wrap_sphere(p, q, c, r, n, ease=0.0)[keep]
    phi = (theta - 2 * alpha)[keep]
    frac, rad, _ = _polygon(phi, n)
    beta = alpha[keep, None] + phi[:, None] * frac
    rr = r[keep, None] * rad
    want = (c[keep, None] + (rr * np.cos(beta))[..., None] * e1[keep, None]
            + (rr * np.sin(beta))[..., None] * e2[keep, None])
    assert keep.sum() > 100
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def _check(anat, rest, frames: int) -> None:
    table = load_muscle_table()
    st = compute_muscle_states(anat, rest, table, wrap_samples=WRAP_SAMPLES)
    assert st.n_frames == frames
    specs = {m.name: m for m in table.muscles}
    checked = 0
    for side in ("right", "left"):
        for name in st.muscles:
            m = specs[name]
            paths = _reference_paths(anat, table, side, m)
            rest_paths = _reference_paths(rest, table, side, m)
            for sg, path, rest_path in zip(m.segments, paths, rest_paths, strict=True):
                k = st.row(side, name, sg.index)
                got = st.paths[(side, name, sg.index)]
                assert got.shape == path.shape, (side, name, sg.index)
                np.testing.assert_allclose(got, path, rtol=0, atol=1e-12)
                np.testing.assert_allclose(st.length_m[:, k], _length(path), rtol=0, atol=1e-12)
                np.testing.assert_allclose(st.rest_length_m[k], _length(rest_path)[0], rtol=0,
                                           atol=1e-12)
                rot = st.rotation[:, k]
                if m.kind == "multi_attachment":          # cone: base at the origin
                    np.testing.assert_allclose(st.centre[:, k], path[:, 0], rtol=0, atol=1e-12)
                    z = _unit(path[:, -1] - path[:, 0])
                    ref = _world(anat, side, "scapula", [0, 0, 0]) - _world(
                        anat, side, "humerus", [0, 0, 0])
                    x = _unit(np.cross(z, ref))
                    np.testing.assert_allclose(rot, np.stack([x, np.cross(z, x), z], -1),
                                               rtol=0, atol=1e-9)
                    # the drawn cone's tip is the insertion, however the path bends
                    tip = st.centre[:, k] + 2.0 * st.half_length_m[:, k, None] * rot[:, :, 2]
                    np.testing.assert_allclose(tip, path[:, -1], rtol=0, atol=1e-9)
                    checked += 1
                    continue
                prox = m.proximal_tendon_share * st.tendon_length_m[:, k]
                dist = st.tendon_length_m[:, k] - prox
                mid = _point_at(path, prox + 0.5 * st.belly_length_m[:, k])
                mid += (m.belly_offset * st.radius_a_m[:, k])[:, None] * rot[:, :, 1]
                np.testing.assert_allclose(st.centre[:, k], mid, rtol=0, atol=1e-12)
                if m.kind == "fusiform":
                    z = _unit(_point_at(path, st.length_m[:, k] - dist) - _point_at(path, prox))
                    ob = _frame(table, m, m.outward_bone)
                    out = (_world(anat, side, ob, m.outward_vector)
                           - _world(anat, side, ob, [0, 0, 0]))
                    y = _unit(out - np.sum(out * z, axis=1, keepdims=True) * z)
                    want = np.stack([np.cross(y, z), y, z], axis=-1)
                else:                                     # multi-belly: z from the ends
                    want, rot = _unit(path[:, -1] - path[:, 0]), rot[:, :, 2]
                np.testing.assert_allclose(rot, want, rtol=0, atol=1e-9)
                checked += 1
    assert checked == st.n_rows


def _posed(asf, amc):
    sk = read_asf(asf)
    cal = calibrate(sk)
    anat = pose_anatomy(sk, forward_kinematics(sk, read_amc(amc, sk), units="m"), cal)
    return anat, anatomical_rest_pose(sk, cal)


def test_batched_paths_match_the_per_row_reference_on_the_sample():
    from musclemotion.sample import sample_paths

    asf, amc = sample_paths()[:2]
    anat, rest = _posed(asf, amc)
    _check(anat, rest, anat.n_frames)


def test_batched_paths_match_the_per_row_reference_on_a_real_take(asfamc_dir):
    d = asfamc_dir / "cmu-via-cyrochak-CSCI-4611"
    if not (d / "55_27.amc").is_file():
        pytest.skip(f"{d / '55_27.amc'} not found")
    anat, rest = _posed(d / "55.asf", d / "55_27.amc")
    _check(anat, rest, 5003)
