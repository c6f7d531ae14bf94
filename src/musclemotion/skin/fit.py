"""What the skin is fitted over: bone and muscle meshes at the bind pose, the push-out
that puts them all inside the skin, and the muscle anchors that make it bulge.

Girth fit (at bind, before the push-out; :func:`girth_fit`).  The template's limbs and
trunk are thinner than our bones and muscles (its trunk up to 9 cm inside the ribcage),
so each part's cross-sections are first scaled about its bone's axis (the three spine
joints one trunk), per bin along the axis and sector round it, by what its inner points
need, blended across joints by the weights.  Each point belongs to one part
(:func:`home_joints`) and, in the push-out, asks only the skin of that part and its
neighbours (:func:`reach_mask`), so one limb never pushes another's skin.

Push-out (at bind, once per subject).  First the trunk is centred front to back on
the ribcage (:func:`centre_trunk`), then the girth fit.  Inner points = every vertex
of the bone and muscle meshes at the bind pose, and those of the ASF rest pose
carried back to bind space through the LBS matrix of their nearest skin vertex
(:func:`pulled_back`), so the skin encloses them skinned to that pose too.  Each inner
point q asks the skin vertex v of its part nearest to it (unit normal n; the mouth and
eye sockets and two rings round them are never asked) for a push ``c - (v - q) . n``
when that is positive and q lies near v's normal line, with ``c`` the
clearance plus a margin (1.5 mm and a quarter of v's mean edge length) for the surface
between vertices.  The push field is the largest ask per vertex, spread over its
neighbours by :data:`SPREAD_RINGS` max-then-mean passes (smooth, never smaller than
asked), capped per pass and applied along the normals of a smoothed copy of the skin;
this repeats, with fresh normals, until no vertex is asked to move (a vertex whose ask
stops shrinking is stuck and asks no more).  Then up to :data:`EXACT_PASSES` exact
passes (:func:`clearance_asks`): each point's distance to the surface itself (its nearest
face, :func:`surface_depth`); a point on the face's inner side less than the clearance
(+ 0.5 mm) from it moves the face's vertices away from itself by what is missing, one on
its outer side, or by the skin's pseudo-normal where its nearest point is on an edge or a
corner, and outside the skin (winding number) moves them out past itself, and one
beside a sheet folded into the body (inside by its winding number, less than the
clearance from the sheet) moves the sheet out past the body's surface beyond itself
when that lies within :data:`FOLD_EXIT_M` along the sheet's normal or one of its
corners' (the shortest; found by the ray's crossings of the skin, :func:`ray_exit`),
else, when the sheet is another part's skin (the A-pose arm's inner
skin buried in the trunk at the armpit; or the point's own part's where the point is a
muscle's, or the sheet is the mouth's or an eye's socket) and a place the clearance
asks for behind it (less at most 0.4 mm) keeps the clearance from every inner point,
pulls the sheet back from itself, else asks nothing.  The cap on the push
(``max_push_m``, on all a vertex travels) stops a vertex going out, not back, so a
sheet pushed to the cap and buried can still be pulled back.  The nearest face is
searched among those round the point's nearest vertices and samples of the long faces
(:func:`surface_depth` with ``fine``).  The passes stop when no vertex is asked to move
more than :data:`EXACT_TOL_M`.  A vertex
moved by a rigid bone part blends its weights towards that bone's joint (fully at 5 mm),
so skin a bone pushed rides on it.

Muscle anchors ("sticky", after Scheepers et al. 1997 and Maya Muscle).  A skin vertex v
over a belly m (an ellipsoid with centre c, frame R, semi-axes s = (b, a, c_len) at bind)
is tied to the belly surface point along its own direction: ``u = s^-1 R^T (v - c)``,
``p0 = c + R (s * u/|u|)``, with weight ``alpha = 1 - smoothstep(h; 16 mm, 35 mm)``
(h = |v - p0|, zero unless v is outside the belly and faces the same way as the belly
surface there), the alphas of one vertex scaled to sum to at most 1.  Per frame::

    x += sum_m alpha_vm L tanh([(p_m(t) - M_v(t) p0_vm) . n_v] / L) n_v

with ``p_m(t) = c_m(t) + R_m(t) (s_m(t) * u_hat)`` the belly point now, ``M_v(t)`` the
vertex's LBS matrix (so a point riding rigidly on the bone asks for nothing) and ``n_v``
its LBS normal: the skin over a belly follows its surface out and in, normal only,
saturating smoothly at ``L`` (:data:`ANCHOR_SATURATION_M`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..kinematics.poses import Poses
from ..skeleton import Skeleton

#: an inner point asks its nearest skin vertex only if it lies within this distance (plus
#: half its depth) of the vertex's normal line
SIDE_M = 0.008
#: at most this many exact passes (surface depth) after the push-out (8 left CMU subject
#: 05's skull 5 mm outside at the face; 24 left the sample's overlapping toes with folds
#: under 2 mm, which took 37 passes to push out)
EXACT_PASSES = 48
#: the exact passes stop when no vertex is asked to move more than this (of the 0.5 mm
#: they ask beyond the clearance): asks of micrometres went on to the last pass
EXACT_TOL_M = 1e-5
#: max-then-mean passes that spread each pass's push over the skin (15 before the girth
#: fit: a stuck point then inflated a whole limb)
SPREAD_RINGS = 5
#: a vertex whose ask shrinks by less than STUCK_M over STUCK_ITER push passes stops asking
STUCK_M = 0.001
STUCK_ITER = 3
#: extra push beyond the clearance, for the surface between vertices
MARGIN_M = 0.0015
#: anchor weight falls from 1 to 0 between these heights above the belly surface (20 and
#: 45 mm before: once the skin fitted close, 1339 vertices took anchors, and 32 glTF morph
#: targets missed the correction by up to 3.7 mm)
ANCHOR_NEAR_M = 0.016
ANCHOR_FAR_M = 0.035
#: an anchor follows its belly point smoothly saturated at this distance, ``L tanh(d / L)``
#: (a deltoid belly of the sample jumps 23 mm in one frame 37 mm out: the skin followed
#: it and popped, 3.6x LBS's largest second difference; 2.0x at 50 mm, and the biceps
#: skin still follows 0.76 of its belly)
ANCHOR_SATURATION_M = 0.05
#: muscle kinds whose bellies take anchors: the fusiform ones.  Cones are not anchored, nor
#: the segments of multi-belly fans (deltoid, pectoral, ...), which slide over the shoulder
#: and hip under skin that moves with another bone: followed, the sample's skin popped
#: (a deltoid segment jumps 23 mm in a frame; 3.6x LBS) and glTF missed by 5.8 mm
ELLIPSOID_KINDS = ("fusiform",)


@dataclass(frozen=True)
class InnerParts:
    """Bone and muscle mesh vertices at the bind pose.

    ``points`` ``[N, 3]`` world metres; ``joint`` ``[N]`` the skin-joint name index the
    point rides on rigidly (-1 for muscles and non-rigid parts); ``part`` ``[N]`` the
    part's number in ``names``; ``states`` the muscle states at bind (one frame) or
    ``None``."""

    points: np.ndarray
    joint_name: tuple[str, ...]
    joint: np.ndarray
    part: np.ndarray
    names: tuple[str, ...]
    layer: tuple[str, ...]
    states: Any


def inner_parts(skeleton: Skeleton, bind: Poses, *, table: Any = None,
                calibration: Any = None) -> InnerParts:
    """Every bone and muscle mesh of ``skeleton`` posed at ``bind`` (one frame, metres)."""
    from ..anatomy import anatomical_rest_pose, calibrate, pose_anatomy
    from ..geometry.bones import bone_parts
    from ..geometry.build import muscle_parts
    from ..muscles import compute_muscle_states

    cal = calibration if calibration is not None else calibrate(skeleton)
    anatomy = pose_anatomy(skeleton, bind, cal)
    parts = list(bone_parts(skeleton, bind, anatomy))
    states = None
    try:
        states = compute_muscle_states(anatomy, anatomical_rest_pose(skeleton, cal), table,
                                       fps=bind.fps, times_s=bind.times_s,
                                       frame_numbers=bind.frame_numbers)
    except KeyError:
        states = None                                   # a skeleton without arms
    if states is not None:
        parts += muscle_parts(states, ("muscles",), bind)
    pts, joint, part, names, layers = [], [], [], [], []
    jnames = tuple(bind.joint_names)
    for i, p in enumerate(parts):
        w = p.world_vertices(0)
        pts.append(w)
        j = jnames.index(p.joint) if p.joint in jnames else -1
        joint.append(np.full(len(w), j))
        part.append(np.full(len(w), i))
        names.append(p.name)
        layers.append(p.layer)
    return InnerParts(points=np.concatenate(pts), joint_name=jnames,
                      joint=np.concatenate(joint), part=np.concatenate(part),
                      names=tuple(names), layer=tuple(layers), states=states)


def adjacency(faces: np.ndarray, n_vertices: int):
    """Row-normalised sparse ``[V, V]`` one-ring averaging matrix."""
    from scipy import sparse
    f = np.asarray(faces, dtype=np.int64)
    i = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    j = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    a = sparse.csr_matrix((np.ones(len(i)), (i, j)), shape=(n_vertices, n_vertices))
    a.data[:] = 1.0
    deg = np.asarray(a.sum(axis=1)).ravel()
    return sparse.diags(1.0 / np.maximum(deg, 1.0)) @ a


def _normals(v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    from ..geometry.obj import vertex_normals
    return vertex_normals(v, faces)


@dataclass(frozen=True)
class Reach:
    """Which skin vertices an inner point may ask: ``home [P]`` each point's skin joint
    (the bone axis nearest to it, :func:`home_joints`), ``ok [J, V]`` the vertices joint
    j's points may ask (:func:`reach_mask`), ``own [J, V]`` (optional) the vertices that
    are mostly of j's part or its neighbours' (:func:`reach_mask` at weight 0.5), ``loose
    [P]`` (optional) the points riding on no one bone (muscles')."""

    home: np.ndarray
    ok: np.ndarray
    own: np.ndarray | None = None
    loose: np.ndarray | None = None

    def subset(self, keep: np.ndarray) -> Reach:
        return Reach(home=self.home[keep], ok=self.ok, own=self.own,
                     loose=self.loose[keep] if self.loose is not None else None)


#: a point's home is one of the parts its this many nearest skin vertices belong to
HOME_CANDIDATES = 12
#: how much a point beyond a part's ends counts against it (per median radius)
HOME_BEYOND = 4.0


def home_joints(points: np.ndarray, verts: np.ndarray, joints: np.ndarray,
                weights: np.ndarray, starts: np.ndarray, ends: np.ndarray,
                group: np.ndarray, rigid: np.ndarray | None = None,
                parents: np.ndarray | None = None) -> np.ndarray:
    """``[P]`` the part (``group``, :func:`dominant`) whose skin encloses each point
    best.  Per part (the segment ``starts``/``ends`` ``[J, 3]`` of its joint): the
    point's distance from the axis over the skin's outer radius in that direction
    (:func:`_girth_grid`), plus :data:`HOME_BEYOND` times how far beyond the part's ends
    it lies over its median radius; the smallest among the parts of the point's
    :data:`HOME_CANDIDATES` nearest skin vertices wins.  (The nearest axis alone sent
    the chest muscles under the A-pose arm to the upper arm.)"""
    from scipy.spatial import cKDTree
    grid = _girth_grid(verts, joints, weights, starts, ends, group)
    dom = dominant(joints, weights, group)
    _, near = cKDTree(verts).query(points, k=HOME_CANDIDATES)
    cand = np.zeros((len(points), len(starts)), dtype=bool)
    cand[np.arange(len(points))[:, None], dom[near]] = True
    if rigid is not None and parents is not None:
        # a bone's points: its own joint's part or its parent's, never a neighbour limb's
        on = rigid >= 0
        cand[on] = False
        r = rigid[on]
        cand[np.flatnonzero(on), group[r]] = True
        par = parents[r]
        has = par >= 0
        cand[np.flatnonzero(on)[has], group[par[has]]] = True
    best = np.full(len(points), np.inf)
    home = dom[near[:, 0]]
    for j in range(len(starts)):
        if not np.isfinite(grid.r_med[j]) or not cand[:, j].any():
            continue
        jj = np.full(len(points), j)
        a, _, r, th = grid.coords(points, jj)
        beyond = np.maximum(np.maximum(grid.lo[j] - a, a - grid.lo[j] - grid.span[j]), 0.0)
        score = r / grid.r_out[grid.cell(a, th, jj)] + HOME_BEYOND * beyond / grid.r_med[j]
        better = cand[:, j] & (score < best)
        best[better] = score[better]
        home[better] = j
    return home


def reach_mask(joints: np.ndarray, weights: np.ndarray, parents: np.ndarray,
               group: np.ndarray, min_weight: float = 0.1) -> np.ndarray:
    """``[J, V]``: vertex v may be asked by the points of joint j when its weights on j,
    j's parent and j's children (``parents [J]`` in the same numbering, -1 for none)
    sum to at least ``min_weight``, joints taken by their part ``group [J]``: a point of
    the left thigh never pushes the right thigh's skin, nor a rib the inside of the arm."""
    n_j = len(parents)
    dense = group_weights(joints, weights, group)
    near = np.eye(n_j, dtype=bool)
    for j, p in enumerate(parents):
        if p >= 0:
            near[group[j], group[p]] = near[group[p], group[j]] = True
    return (near.astype(float) @ dense.T) >= min_weight


def nearest_allowed(v: np.ndarray, points: np.ndarray, askable: np.ndarray | None,
                    reach: Reach | None) -> np.ndarray:
    """``[P]`` the nearest ``askable`` skin vertex to each point, among those its
    ``reach`` allows (all askable ones where it allows none)."""
    from scipy.spatial import cKDTree
    base = askable if askable is not None else np.ones(len(v), dtype=bool)
    ids = np.flatnonzero(base)
    _, near = cKDTree(v[ids]).query(points)
    near = ids[near]
    if reach is None:
        return near
    for j in np.unique(reach.home):
        sel = np.flatnonzero(reach.home == j)
        ids_j = np.flatnonzero(base & reach.ok[j])
        if len(ids_j):
            near[sel] = ids_j[cKDTree(v[ids_j]).query(points[sel])[1]]
    return near


def push_asks(v: np.ndarray, n: np.ndarray, points: np.ndarray, c: float | np.ndarray,
              askable: np.ndarray | None = None, *, depths: bool = False,
              side_m: float | None = SIDE_M, reach: Reach | None = None
              ) -> tuple[np.ndarray, ...]:
    """Per skin vertex, the push ``[V]`` (metres, >= 0) the inner points nearest to it ask
    for (``c - depth``, depth = how far the point lies inside along the vertex normal),
    and the index of the point asking most (-1 if none).  Only ``askable`` vertices
    (default all) are asked, and with ``side_m`` only by points near their normal line;
    with ``reach`` only vertices of the point's own part of the body
    (:func:`nearest_allowed`)."""
    near = nearest_allowed(v, points, askable, reach)
    rel = v[near] - points
    depth = np.einsum("pi,pi->p", rel, n[near])
    # only a point lying along the vertex's normal line asks (one off to the side of a
    # rim, e.g. behind an eyelid, says nothing about which way the skin should go)
    side2 = np.einsum("pi,pi->p", rel, rel) - depth * depth
    c_near = np.asarray(c)[near] if np.ndim(c) else c
    ask = c_near - depth
    if side_m is not None:
        ask = np.where(side2 <= side_m ** 2 + 0.25 * depth * depth, ask, 0.0)
    push = np.zeros(len(v))
    np.maximum.at(push, near, ask)
    who = np.full(len(v), -1)
    hit = ask > 0
    order = np.argsort(ask[hit])                       # the largest ask written last
    who[near[hit][order]] = np.flatnonzero(hit)[order]
    return (push, who, depth) if depths else (push, who)


def pulled_back(skeleton: Skeleton, binding_like: Any, verts: np.ndarray,
                poses: Poses, *, table: Any = None, calibration: Any = None) -> InnerParts:
    """The inner points of ``skeleton`` at ``poses`` (one frame) carried back to bind space
    through the LBS matrix of the skin vertex nearest to each (``binding_like``: a
    :class:`~musclemotion.skin.bind.SkinBinding` of ``verts``), so that a push-out at bind
    also encloses them once skinned to that pose."""
    from scipy.spatial import cKDTree

    from .deform import blend_matrices
    inner = inner_parts(skeleton, poses, table=table, calibration=calibration)
    m = blend_matrices(binding_like, poses)[0]                        # [V, 3, 4]
    posed = np.einsum("vij,vj->vi", m[..., :3], verts) + m[..., 3]
    _, near = cKDTree(posed).query(inner.points)
    a = m[near]
    back = np.einsum("pji,pj->pi", np.linalg.inv(a[..., :3]).transpose(0, 2, 1),
                     inner.points - a[..., 3])
    return InnerParts(points=back, joint_name=inner.joint_name, joint=inner.joint,
                      part=inner.part, names=inner.names, layer=inner.layer, states=None)


def merged(*parts: InnerParts) -> InnerParts:
    """Inner points of several poses as one set (the first one's states)."""
    off = np.cumsum([0] + [len(p.names) for p in parts[:-1]])
    return InnerParts(points=np.concatenate([p.points for p in parts]),
                      joint_name=parts[0].joint_name,
                      joint=np.concatenate([p.joint for p in parts]),
                      part=np.concatenate([p.part + o for p, o in zip(parts, off, strict=True)]),
                      names=tuple(n for p in parts for n in p.names),
                      layer=tuple(lay for p in parts for lay in p.layer),
                      states=parts[0].states)


#: the skin joints that move together when the trunk is centred on the ribcage (the lower
#: back too: without it the erector spinae and the lower ribs stayed within 0.1 mm of the
#: skin's back, the push-out stopped at its cap there)
TRUNK_GROUP = ("lowerback", "upperback", "thorax", "lowerneck")


def centre_trunk(verts: np.ndarray, joints: np.ndarray, weights: np.ndarray,
                 names: tuple[str, ...], inner: InnerParts) -> tuple[np.ndarray, dict]:
    """Shift the trunk (lower back up) and the base of the neck front to back (z) so the
    thorax's skin is centred on the ribcage (``bone/thorax``): mocap spines run at different
    depths in the trunk than the template's.  Each vertex moves by the shift times its weight on
    :data:`TRUNK_GROUP`, so the hips and shoulders blend in."""
    if "bone/thorax" not in inner.names or "thorax" not in names:
        return verts, {"trunk_shift_mm": 0.0}
    rib = inner.points[inner.part == inner.names.index("bone/thorax")]
    j = names.index("thorax")
    dom = joints[np.arange(len(joints)), np.argmax(weights, axis=1)].astype(np.int64)
    lo, hi = np.percentile(rib[:, 1], [10, 90])
    sel = (dom == j) & (np.abs(verts[:, 0]) < 0.1) & (verts[:, 1] > lo) & (verts[:, 1] < hi)
    if sel.sum() < 20:
        return verts, {"trunk_shift_mm": 0.0}
    s_lo, s_hi = np.percentile(verts[sel, 2], [2, 98])
    r_lo, r_hi = np.percentile(rib[:, 2], [2, 98])
    shift = (r_lo + r_hi) / 2 - (s_lo + s_hi) / 2
    group = np.isin(np.arange(len(names)), [names.index(n) for n in TRUNK_GROUP if n in names])
    share = (weights * group[joints.astype(np.int64)]).sum(axis=1)
    out = verts.copy()
    out[:, 2] += share * shift
    return out, {"trunk_shift_mm": float(shift * 1000.0)}


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
                         ) -> np.ndarray:
    """``[..., 3]`` the closest point to ``p`` on each triangle ``(a, b, c)`` (all
    ``[..., 3]``, broadcast), by the Voronoi regions of its vertices, edges and face
    (Ericson, *Real-Time Collision Detection*, 5.1.5), vectorised."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("...i,...i->...", ab, ap)
    d2 = np.einsum("...i,...i->...", ac, ap)
    bp = p - b
    d3 = np.einsum("...i,...i->...", ab, bp)
    d4 = np.einsum("...i,...i->...", ac, bp)
    cp = p - c
    d5 = np.einsum("...i,...i->...", ab, cp)
    d6 = np.einsum("...i,...i->...", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v = vb * denom
        w = vc * denom
        out = a + ab * v[..., None] + ac * w[..., None]                 # inside the face
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    out = np.where(e_bc[..., None], b + (c - b) * t_bc[..., None], out)
    out = np.where(e_ac[..., None], a + ac * t_ac[..., None], out)
    out = np.where(e_ab[..., None], a + ab * t_ab[..., None], out)
    out = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, out)
    return out


def vertex_faces(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """``[V, K]`` the faces round each vertex, padded with -1."""
    f = np.asarray(faces, dtype=np.int64)
    vert = f.ravel()
    face = np.repeat(np.arange(len(f)), 3)
    order = np.argsort(vert, kind="stable")
    vert, face = vert[order], face[order]
    count = np.bincount(vert, minlength=n_vertices)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    rank = np.arange(len(vert)) - start[vert]
    out = np.full((n_vertices, int(count.max())), -1, dtype=np.int64)
    out[vert, rank] = face
    return out


#: two candidate faces' nearest points this close (metres) are one point: an edge or a
#: corner the faces share (:func:`_pseudo_normal`)
SAME_POINT_M = 1e-8


def _pseudo_normal(q: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray,
                   cand: np.ndarray, valid: np.ndarray, best: np.ndarray) -> np.ndarray:
    """``[P, 3]`` the (unnormalised) pseudo-normal of the skin at each point's nearest
    surface point (Baerentzen & Aanaes 2005), from its candidate faces ``cand [P, C]``
    (``valid``; corners ``a, b, c`` and nearest points ``q`` ``[P, C, 3]``) and the
    nearest one ``best [P]``: the sum of the unit normals of the distinct faces sharing
    that point, each weighted by its angle there when the point is a corner.  On a face's
    inside it is the face normal; on an edge or a corner the side of the nearest face's
    plane alone may be the wrong side of the skin (CMU subject 09's skull, 3-10 mm out
    in the mouth's socket, was taken as that far inside, next to the fold of the socket
    at the midline, and asked nothing)."""
    rows = np.arange(len(q))
    qb = q[rows, best]                                                     # [P, 3]
    same = valid & (np.einsum("pci,pci->pc", q - qb[:, None], q - qb[:, None])
                    <= SAME_POINT_M ** 2)
    # each face once (a face is listed round each of its vertices)
    order = np.argsort(cand, axis=1)
    sc = np.take_along_axis(cand, order, axis=1)
    first = np.ones_like(sc, dtype=bool)
    first[:, 1:] = sc[:, 1:] != sc[:, :-1]
    once = np.zeros_like(first)
    np.put_along_axis(once, order, first, axis=1)
    same &= once
    fn = np.cross(b - a, c - a)
    fn /= np.maximum(np.linalg.norm(fn, axis=-1, keepdims=True), 1e-30)
    # the angle at the corner the point is at (1 where it is on an edge or inside)
    weight = np.ones(same.shape)
    for x, y, z in ((a, b, c), (b, c, a), (c, a, b)):
        at = np.einsum("pci,pci->pc", q - x, q - x) <= SAME_POINT_M ** 2
        e1, e2 = y - x, z - x
        cos = np.einsum("pci,pci->pc", e1, e2) / np.maximum(
            np.linalg.norm(e1, axis=-1) * np.linalg.norm(e2, axis=-1), 1e-30)
        weight = np.where(at, np.arccos(np.clip(cos, -1.0, 1.0)), weight)
    pn = np.einsum("pc,pci->pi", np.where(same, weight, 0.0), fn)
    own = fn[rows, best]
    flat = np.einsum("pi,pi->p", pn, pn) < 1e-12
    return np.where(flat[:, None], own, pn)


#: in :func:`surface_depth` with ``fine``, faces with an edge longer than this many times
#: the median edge are sampled on a grid this fine (in median edges), so a point's nearest
#: face is found among those round its nearest samples even where its vertices are far
#: (CMU subject 07's overlapping toes stretched faces to 45 mm edges on a 6.6 mm mesh: the
#: faces round the 16 nearest vertices lay 5-9 mm from three points that were 0.1-0.9 mm
#: from such a face, and the exact passes never saw them)
FINE_FACE_EDGES = 4.0
#: whether the exact passes search the nearest face finely: off, as measured (on, CMU 05
#: kept 6 points under 2 mm, min 0.09 mm, and 135 one at 1.91 mm; off, 7 at min 0.46 mm
#: and none; 07 and the sample alike)
EXACT_FINE = False


def face_samples(v: np.ndarray, faces: np.ndarray, spacing: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Points ``[S, 3]`` on each face whose longest edge exceeds ``spacing`` (metres),
    on a barycentric grid with that spacing or finer (its corners, the vertices, left
    out), and the face ``[S]`` of each."""
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    n_sub = np.ceil(longest / spacing).astype(np.int64)
    pts, owner = [np.zeros((0, 3))], [np.zeros(0, dtype=np.int64)]
    for n in np.unique(n_sub[n_sub > 1]):                 # a few grid sizes, not faces
        ids = np.flatnonzero(n_sub == n)
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = (i + j <= n) & ~(((i == 0) | (i == n)) & ((j == 0) | (j == n))) \
            & ~((i == 0) & (j == 0))
        keep &= ~((i + j == n) & ((i == 0) | (j == 0)))
        b = np.stack([i[keep], j[keep]], axis=1) / n                   # [G, 2]
        t = tri[ids]
        grid = t[:, None, 0] + b[None, :, :1] * (t[:, None, 1] - t[:, None, 0]) \
            + b[None, :, 1:] * (t[:, None, 2] - t[:, None, 0])
        pts.append(grid.reshape(-1, 3))
        owner.append(np.repeat(ids, len(b)))
    return np.concatenate(pts), np.concatenate(owner)


def surface_depth(points: np.ndarray, v: np.ndarray, faces: np.ndarray,
                  vf: np.ndarray, k: int = 6, closest: bool = False, fine: bool = False,
                  pseudo: bool = False) -> tuple[np.ndarray, ...]:
    """Signed depth ``[P]`` of each point below the skin surface (positive inside) and the
    face ``[P]`` nearest to it, searched among the faces round its ``k`` nearest
    vertices; the sign is the side of that face's plane, seen from the nearest point.
    With ``fine``, long faces are sampled too (:data:`FINE_FACE_EDGES`,
    :func:`face_samples`) and the ``k`` nearest of vertices and samples give the faces
    searched.  With ``closest``, also that nearest point ``[P, 3]``; with ``pseudo``, also
    ``[P]`` (bool) where the skin's pseudo-normal there (:func:`_pseudo_normal`) puts the
    point on the other side than the face's plane does (the nearest point on an edge or
    a corner)."""
    from scipy.spatial import cKDTree
    table = vf
    sites = v
    if fine:
        f64 = np.asarray(faces, dtype=np.int64)
        edge = np.linalg.norm(v[f64] - v[np.roll(f64, 1, axis=1)], axis=2)
        extra, owner = face_samples(v, faces, FINE_FACE_EDGES * float(np.median(edge)))
        if len(extra):
            pad = np.full((len(extra), vf.shape[1]), -1, dtype=np.int64)
            pad[:, 0] = owner
            table = np.concatenate([vf, pad])
            sites = np.concatenate([v, extra])
    _, near = cKDTree(sites).query(points, k=k)
    cand = table[near].reshape(len(points), -1)                          # [P, k * K]
    valid = cand >= 0
    cf = np.asarray(faces, dtype=np.int64)[np.maximum(cand, 0)]          # [P, C, 3]
    a, b, c = v[cf[..., 0]], v[cf[..., 1]], v[cf[..., 2]]
    q = closest_on_triangles(points[:, None, :], a, b, c)
    d2 = np.where(valid, np.einsum("pci,pci->pc", q - points[:, None], q - points[:, None]),
                  np.inf)
    best = np.argmin(d2, axis=1)
    rows = np.arange(len(points))
    fn = np.cross(b - a, c - a)[rows, best]
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    rel = q[rows, best] - points
    dist = np.sqrt(d2[rows, best])
    sign = np.where(np.einsum("pi,pi->p", rel, fn) >= 0, 1.0, -1.0)
    out = (sign * dist, cand[rows, best])
    if closest:
        out += (q[rows, best],)
    if pseudo:
        pn = _pseudo_normal(q, a, b, c, cand, valid, best)
        out += ((np.einsum("pi,pi->p", rel, pn) >= 0) != (sign > 0),)
    return out


#: in the exact passes, a point up to this far outside its nearest face's plane asks it
#: out past itself when its winding number says it is outside the skin (6 mm before, with
#: no winding number: CMU subject 05 kept 50 points up to 11.6 mm outside at bind, 2 now)
OUTER_SIDE_M = 0.03


#: in the exact passes, a sheet folded into the body less than the clearance from a point
#: is pushed out past the body's surface beyond the point when that lies within this
#: distance along the sheet's normal (probed by winding number every FOLD_STEP_M): the
#: overlap of two toes pushed out over the toe bones (20 mm: 16 points under 2 mm on the
#: sample), not another limb's skin pushed into an arm
FOLD_EXIT_M = 0.03
FOLD_STEP_M = 0.002
#: a folded sheet's exit is sought along its face's normal and along those of the face's
#: corners (vertex normals) that make at least this cosine with it (60 degrees)
FOLD_MIN_COS = 0.5
#: with ``room`` (:func:`clearance_asks`), the places along a folded sheet's normal are
#: tried this far apart
ROOM_STEP_M = 0.001
#: a buried sheet is pulled back from a point by the clearance asked less one of these
#: (the largest pull whose place keeps the clearance from every inner point is taken)
ROOM_LESS_M = (0.0, 0.0002, 0.0004)


def ray_exit(points: np.ndarray, dirs: np.ndarray, length: float, v: np.ndarray,
             faces: np.ndarray, chunk: int = 256) -> np.ndarray:
    """``[P]`` metres along each unit ray ``points + t dirs`` (``t`` in ``(0, length]``)
    where the skin's winding number first falls below 1/2 (inf where it does not),
    counted by the ray's crossings of the outward-wound skin ``v``, ``faces``
    (Moller-Trumbore): each exit takes one off, each entry adds one, and the winding
    number at the point is what the whole ray's crossings take off before it leaves the
    skin (2 inside two overlapping toes).  Only faces whose centroid lies within the
    largest face's reach of the ray's line are tried, so this costs far less than a
    winding number per probe point."""
    out = np.full(len(points), np.inf)
    if not len(points):
        return out
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]
    cen = tri.mean(axis=1)
    rad = float(np.linalg.norm(tri - cen[:, None], axis=2).max())
    pis, fis = [], []
    for s in range(0, len(points), chunk):               # chunks of points, not points
        rel = cen[None] - points[s:s + chunk, None]                      # [C, T, 3]
        along = np.einsum("ctk,ck->ct", rel, dirs[s:s + chunk])
        off2 = np.einsum("ctk,ctk->ct", rel, rel) - along * along
        pi, fi = np.nonzero((along > -rad) & (off2 <= rad * rad))
        pis.append(pi + s)
        fis.append(fi)
    pi, fi = np.concatenate(pis), np.concatenate(fis)
    a, b, c = tri[fi, 0], tri[fi, 1], tri[fi, 2]
    d, o = dirs[pi], points[pi]
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-14
    inv = 1.0 / np.where(ok, det, 1.0)
    sv = o - a
    uu = np.einsum("ij,ij->i", sv, h) * inv
    qv = np.cross(sv, e1)
    vv = np.einsum("ij,ij->i", d, qv) * inv
    t = np.einsum("ij,ij->i", e2, qv) * inv
    hit = ok & (uu >= 0) & (vv >= 0) & (uu + vv <= 1) & (t > 0)
    pi, t, det = pi[hit], t[hit], det[hit]
    sign = np.where(det < 0, -1.0, 1.0)            # det < 0: the face looks along the ray
    start = -np.bincount(pi, weights=sign, minlength=len(points))    # 0 far out
    order = np.lexsort((t, pi))
    pi, t, sign = pi[order], t[order], sign[order]
    cum = np.cumsum(sign)
    first = np.searchsorted(pi, pi)                # each ray's first crossing
    before = np.concatenate([[0.0], cum])[first]
    w = start[pi] + (cum - before)                 # the winding number past each crossing
    below = np.flatnonzero((w < 0.5) & (t <= length))
    if len(below):
        rows, at = np.unique(pi[below], return_index=True)
        out[rows] = t[below[at]]
    return out


def clearance_asks(points: np.ndarray, v: np.ndarray, faces: np.ndarray, vf: np.ndarray,
                   clearance_m: float, inside: np.ndarray | None = None,
                   depths: bool = False, room: Any = None, reach: Reach | None = None,
                   sockets: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """``[V, 3]`` metres: how each skin vertex must move so that each of ``points``
    keeps ``clearance_m`` from its nearest face (:func:`surface_depth`); each of the
    three vertices of that face takes the largest ask on it.  Also returns ``inside``
    ``[P]`` (1 inside the skin, 0 outside, nan not known), filled in where it was needed.

    A point on the inner side of its nearest face asks it away from itself (along the
    line from the point to the face's nearest point, which at a toe tip or a heel is not
    the smoothed normal) by what is missing, unless the skin's pseudo-normal there (that
    nearest point on an edge or a corner) says the other side and its winding number
    says outside: then it asks the face out past itself, along that line reversed (CMU
    subject 09's skull in the mouth's socket).  One on its outer side within
    :data:`OUTER_SIDE_M` is either outside the skin (its winding number below 1/2:
    :func:`~musclemotion.geometry.bones.winding_numbers`), and asks the face out along its
    normal past it, or inside all the same: the face is a sheet of skin folded into the
    body.  Where the point is less than the clearance from such a sheet and the body's
    surface beyond it lies within :data:`FOLD_EXIT_M` along the sheet's normal, or along
    the vertex normal of one of the face's corners within :data:`FOLD_MIN_COS` of it
    (the shortest way out taken; its winding number probed every :data:`FOLD_STEP_M`),
    the sheet is asked out that way past that surface by the clearance: the template's
    toes are separate and the toe bones one block, so the toes, pushed out over it,
    overlap one another, and the wall of one toe inside its neighbour passed within
    0.12 mm of the toe bases and metatarsal heads.
    Farther from the surface (a sheet buried in the body) the point asks nothing of the
    sheet, unless ``room`` (a ``cKDTree`` of every inner point) and ``reach`` (with
    ``own``: the points' parts) say the sheet is another part's skin (the A-pose arm's
    inner skin in the trunk at the armpit, within 0.07 mm of the serratus anterior and
    latissimus dorsi of CMU subject 05) and the place the clearance asks for behind it,
    away from the point, is the clearance (less the 0.5 mm asked beyond it) from every
    inner point: then the sheet is pulled back by what is missing, a way that opens the
    gap without closing the one behind.  (Pushed out past the point only, the sheets of
    the point's own part went deeper into the trunk and the toes' walls into the next
    toe: 146 points under 2 mm on the sample against 10; pulled in, away from the point,
    such a sheet met the points on its other side: 161 against 134 in an earlier bind.)
    With ``depths``, also returns each point's signed depth ``[P]`` (metres, positive
    inside its nearest face).  ``sockets`` ``[V]`` (bool, optional): skin vertices (the
    mouth's and eyes' sockets) whose buried sheet is pulled back from a point of its own
    part too, as is any such sheet from a point ``reach.loose`` marks (a muscle's)."""
    from ..geometry.bones import winding_numbers
    from ..geometry.scene import Mesh
    out = np.zeros_like(v)
    inside = np.full(len(points), np.nan) if inside is None else inside.copy()
    if not len(points):
        return (out, inside, np.zeros(0)) if depths else (out, inside)
    depth, face, near, flip = surface_depth(points, v, faces, vf, k=16, closest=True,
                                            fine=EXACT_FINE, pseudo=True)
    dist = np.abs(depth)
    f64 = np.asarray(faces, dtype=np.int64)
    mesh = Mesh(vertices=v, faces=f64, normals=np.zeros_like(v))
    # inside by its nearest face's plane, outside by the skin's pseudo-normal there (the
    # nearest point on an edge or a corner): the winding number says which (reckoned
    # afresh each pass); one outside is asked as any point outside is, out past itself
    amb = np.flatnonzero(flip & (depth >= 0) & (dist < OUTER_SIDE_M))
    if len(amb):
        inside[amb] = winding_numbers(points[amb], mesh, chunk=1024) > 0.5
    amb = amb[inside[amb] == 0]
    depth[amb] = -dist[amb]
    tri = v[f64[face]]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-12)
    away = np.where((dist > 1e-5)[:, None], (near - points) / np.maximum(dist, 1e-12)[:, None],
                    fn)
    outer = (depth < 0) & (dist < OUTER_SIDE_M)
    unknown = np.flatnonzero(outer & np.isnan(inside))
    if len(unknown):
        inside[unknown] = winding_numbers(points[unknown], mesh, chunk=1024) > 0.5
    amt = np.where(depth >= 0, clearance_m - dist, 0.0)
    amt = np.where(outer & (inside == 0), clearance_m + dist, amt)
    fold = np.flatnonzero(outer & (inside == 1) & (dist < clearance_m))
    back = np.zeros(len(points), dtype=bool)
    if len(fold):
        # the first probe every FOLD_STEP_M past the place where the winding number,
        # 1 at the point, falls below 1/2 along the ray (by its crossings of the skin)
        # along the sheet's face normal, and along the vertex normals of its three
        # corners that lean from it by at most FOLD_MIN_COS: the shortest way out past
        # the body's surface is taken (one face of a toe's wall looked straight across
        # the sample's left forefoot, its exit 39-41 mm away, while its corners' normals
        # left through the sole or the instep within 30 mm: the wall, swept medially
        # over the toe bones, stopped 0.5 mm from them; the right foot's did not)
        fn_f = fn[fold]
        vn = _normals(v, f64)
        best_amt = np.full(len(fold), np.inf)
        fold_dir = fn.copy()
        for dk in [fn_f] + [vn[f64[face[fold], k]] for k in range(3)]:
            cos = np.einsum("pi,pi->p", dk, fn_f)
            use = np.flatnonzero(cos >= FOLD_MIN_COS)
            t_exit = np.full(len(fold), np.inf)
            t_exit[use] = ray_exit(points[fold[use]], dk[use], FOLD_EXIT_M, v, f64)
            exit_m = np.ceil(t_exit / FOLD_STEP_M - 1e-9) * FOLD_STEP_M     # inf: none
            # the sheet moves along dk past the point (dist / cos along dk), then out
            a_k = np.where(exit_m <= FOLD_EXIT_M + 1e-9,
                           dist[fold] / np.maximum(cos, 1e-6) + exit_m + clearance_m, np.inf)
            better = a_k < best_amt - 1e-9
            best_amt[better] = a_k[better]
            fold_dir[fold[better]] = dk[better]
        found = np.isfinite(best_amt)
        amt[fold[found]] = best_amt[found]
        # no surface near beyond it (a sheet buried in the body, e.g. the A-pose arm's
        # inner skin inside the trunk at the armpit): the sheet moves back, away from
        # the point, by what is missing
        if room is not None:
            lost = fold[~found]
            # the largest of a few pulls whose place keeps the clearance (less the
            # 0.5 mm asked beyond it) from every inner point: the full one met another
            # point of the same muscle at 1.95 mm on CMU subject 05
            gap = np.zeros(len(lost))
            for less in ROOM_LESS_M:
                g = clearance_m - less - dist[lost]
                target = near[lost] - g[:, None] * fn[lost]
                ok = (g > 0) & (gap == 0) & (room.query(target)[0] >= clearance_m - 0.0005)
                gap[ok] = g[ok]
            free = gap > 0
            if reach is not None and reach.own is not None:
                # only another part's skin moves back (the arm's at the armpit), not the
                # point's own (a toe's wall among the toe bones, which then closed on the
                # bones behind it: 32 points under 2 mm on CMU subject 07 against 2),
                # unless the point is a muscle's (a latissimus dorsi homed to the arm)
                other = ~reach.own[reach.home[lost][:, None], f64[face[lost]]].all(axis=1)
                if reach.loose is not None:
                    other |= reach.loose[lost]
                if sockets is not None:
                    other |= sockets[f64[face[lost]]].all(axis=1)
                free &= other
            amt[lost[free]] = gap[free]
            back[lost[free]] = True

    if not len(fold):
        fold_dir = fn
    direction = np.where((depth >= 0)[:, None], away, np.where(back[:, None], -fn, fold_dir))
    direction[amb] = -away[amb]           # its face's normal looks away from it: past it

    hit = np.flatnonzero(amt > 0)
    order = hit[np.argsort(amt[hit])]                  # the largest ask written last
    for k in range(3):
        out[f64[face[order], k]] = amt[order, None] * direction[order]
    inside[(depth >= 0) & (inside == 0)] = np.nan          # passed: reckon it again
    return (out, inside, depth) if depths else (out, inside)


def push_out_skin(verts: np.ndarray, faces: np.ndarray, joints: np.ndarray,
                  weights: np.ndarray, names: tuple[str, ...], inner: InnerParts,
                  clearance_m: float, max_iter: int = 60, step_m: float = 0.006,
                  max_push_m: float = 0.10,
                  cavity: np.ndarray | None = None, exact: InnerParts | None = None,
                  reach: Reach | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
    """Move skin vertices out until every inner point is at least ``clearance_m`` inside
    (module docstring).  Each pass moves at most ``step_m`` along the normals of a
    smoothed copy of the skin (10 one-ring averaging passes), so the directions stay
    steady and no fold forms; no vertex moves more than ``max_push_m`` in all (where the
    asks do not settle, e.g. at the heels of some CMU subjects, the skin stops there and
    the bone stays outside).  ``exact``: the inner points the exact passes serve (default
    ``inner``).  ``reach`` (of ``inner``'s points): each point asks only the skin of its
    own part of the body (:class:`Reach`).  Returns the new vertices, joints and weights, the push
    ``[V]`` (metres) and figures of the fit."""
    from scipy.spatial import cKDTree

    from .bind import compact_joints
    v = np.array(verts, dtype=float)
    total = np.zeros(len(v))
    rigid_by = np.full(len(v), -1)
    avg = adjacency(faces, len(v))
    # the surface between vertices lies inside them by about a quarter of an edge
    f64 = np.asarray(faces, dtype=np.int64)
    edge = np.linalg.norm(v[f64] - v[np.roll(f64, 1, axis=1)], axis=2)        # [T, 3]
    inc_len = np.bincount(f64.ravel(), weights=edge.ravel(), minlength=len(v))
    inc_n = np.bincount(f64.ravel(), minlength=len(v))
    c = clearance_m + MARGIN_M + 0.25 * inc_len / np.maximum(inc_n, 1)
    iters = 0
    push = np.zeros(len(v))
    pts, pts_joint = inner.points, inner.joint
    reach_all = reach
    askable = None
    if cavity is not None:                  # a cavity and two rings round its rim
        near_cavity = np.asarray(cavity, dtype=float)
        for _ in range(2):
            near_cavity = np.maximum(near_cavity, avg @ near_cavity)
        askable = near_cavity == 0
    history: list[np.ndarray] = []
    stuck = np.zeros(len(v), dtype=bool)
    for iters in range(1, max_iter + 1):  # noqa: B007 - reported below
        vs = v
        for _ in range(10):
            vs = avg @ vs
        n = _normals(vs, faces)
        push, who, depth = push_asks(v, n, pts, c, askable, depths=True, reach=reach)
        if push.max() < 1e-4:
            break
        if iters == 1:                   # the skin only moves out: deep points stay deep
            keep = depth < c.max() + 0.01
            pts, pts_joint = pts[keep], pts_joint[keep]
            reach = reach.subset(keep) if reach is not None else None
            push, who = push_asks(v, n, pts, c, askable, reach=reach)
        # a vertex whose ask has not shrunk by STUCK_M in STUCK_ITER passes is stuck (the
        # point lies where its normal cannot reach, e.g. a bone end under a rim): it asks
        # no more, or its spread would inflate the whole limb pass after pass
        history.append(push.copy())
        if len(history) > STUCK_ITER:
            stuck |= (push > 0) & (push > history.pop(0) - STUCK_M)
        push = np.where(stuck, 0.0, push)
        if push.max() < 1e-4:
            break
        rigid = np.where(who >= 0, pts_joint[np.maximum(who, 0)], -1)
        take = (push > 0) & (rigid >= 0)
        rigid_by[take] = rigid[take]
        d = push
        for _ in range(SPREAD_RINGS):
            d = np.maximum(push, avg @ d)
        d = np.minimum(d, step_m)
        for _ in range(4):
            d = avg @ d
        d = np.minimum(d, np.maximum(max_push_m - total, 0.0))   # a runaway stops here
        v += d[:, None] * n
        total += d
    # exact passes: each point's distance to the surface (faces, not vertices); the
    # vertices of its nearest face are moved away from it by what is missing
    # (:func:`clearance_asks`).  Only the points of ``exact`` (the bind pose's own) ask
    # here: the clearance is measured there
    vf = vertex_faces(faces, len(v))
    exact_pts = (exact if exact is not None else inner).points
    exact_jt = (exact if exact is not None else inner).joint
    room = cKDTree(exact_pts)
    # the exact points come first in ``inner`` (:func:`merged`): their parts
    exact_reach = (Reach(home=reach_all.home[:len(exact_pts)], ok=reach_all.ok,
                         own=reach_all.own, loose=exact_jt < 0)
                   if reach_all is not None and len(reach_all.home) >= len(exact_pts)
                   else None)
    known = np.full(len(exact_pts), np.nan)
    # the mouth's and eyes' sockets: a sheet of theirs buried in the head may be pulled
    # back from a point of the point's own part (the skull, 0.39 mm from one on CMU 18)
    sockets = np.asarray(cavity) > 0 if cavity is not None else None
    # how far each point is known to lie beyond the depth it asks for (the surface moves
    # by at most the largest vertex move of a pass, so a point this far in asks nothing
    # until the moves add up to it: it is not measured again till then)
    slack = np.full(len(exact_pts), -np.inf)
    want = clearance_m + 0.0005
    n_exact = 0
    for n_exact in range(1, EXACT_PASSES + 1):  # noqa: B007 - reported below
        vs = v
        for _ in range(10):
            vs = avg @ vs
        n = _normals(vs, faces)
        _, _, vdepth = push_asks(v, n, exact_pts, c, depths=True, side_m=None)
        sel = (np.abs(vdepth) < 0.02) & (slack <= 0)
        # a point's side (winding number) is reckoned once: the skin moves little here
        ask, known[sel], sdepth = clearance_asks(
            exact_pts[sel], v, faces, vf, want, inside=known[sel], depths=True, room=room,
            reach=exact_reach.subset(sel) if exact_reach is not None else None,
            sockets=sockets)
        slack[sel] = np.where(sdepth >= 0, sdepth - want, -np.inf)
        asked = np.linalg.norm(ask, axis=1) > EXACT_TOL_M
        if not asked.any():
            break
        d = np.where(asked[:, None], ask, 0.0)
        for _ in range(3):
            d = np.where(asked[:, None], ask, avg @ d)
        size = np.linalg.norm(d, axis=1)
        # the cap on the push bounds how far a vertex goes out, not back: a sheet pushed
        # to the cap and buried in the body (the A-pose arm's inner skin in the trunk at
        # the armpit, 100 mm on CMU subjects 05, 18 and 02) may still be pulled back, but
        # what it travels counts against the cap (counted net, sheets went to and fro:
        # CMU 11's neck 126 mm, a point left 1.66 mm from it)
        outward = np.einsum("vi,vi->v", d, n) > 0
        cap = np.where(outward, np.minimum(0.5 * step_m,
                                           np.maximum(max_push_m - total, 0.0)),
                       0.5 * step_m)
        d *= (np.minimum(size, cap) / np.maximum(size, 1e-12))[:, None]
        v += d
        step = np.linalg.norm(d, axis=1)
        total += step
        slack -= step.max()
    # weights: a vertex a rigid bone pushed rides on that bone
    skin_joint = {nm: i for i, nm in enumerate(names)}
    jt = joints.astype(np.int64)
    w = weights.astype(float)
    moved = np.flatnonzero(rigid_by >= 0)
    if len(moved):
        target = np.array([skin_joint.get(inner.joint_name[r], -1) for r in rigid_by[moved]])
        keep = target >= 0
        moved, target = moved[keep], target[keep]
        t = np.clip(total[moved] / 0.005, 0.0, 1.0)
        jt5 = np.concatenate([jt, np.zeros((len(jt), 1), dtype=np.int64)], axis=1)
        w5 = np.concatenate([w, np.zeros((len(w), 1))], axis=1)
        jt5[moved, 4] = target
        w5[moved, :4] *= (1.0 - t)[:, None]
        w5[moved, 4] = t
        joints_out, weights_out = compact_joints(jt5, w5, len(names))
    else:
        joints_out, weights_out = compact_joints(jt, w, len(names))
    n = _normals(v, faces)
    _, idx = cKDTree(v).query(inner.points)
    depth = np.einsum("pi,pi->p", v[idx] - inner.points, n[idx])
    stats = {"push_iterations": iters, "exact_passes": n_exact,
             "stuck_vertices": int(stuck.sum()),
             "last_ask_mm": float(push.max() * 1000.0),
             "pushed_vertices": int((total > 1e-6).sum()),
             "max_push_mm": float(total.max() * 1000.0),
             "min_depth_at_vertices_mm": float(depth.min() * 1000.0),
             "reweighted_vertices": int(len(moved))}
    return v, joints_out, weights_out, total, stats


@dataclass(frozen=True)
class MuscleAnchors:
    """Skin vertices tied to muscle bellies (module docstring), one entry per (vertex,
    belly) pair ``A``: ``vertex [A]``, ``key [A]`` index into ``keys`` (the muscle rows
    ``(side, muscle, segment)``), ``direction [A, 3]`` the unit direction u_hat in the
    belly's scaled frame, ``point_m [A, 3]`` the bind belly point p0 (world), ``alpha [A]``.
    """

    vertex: np.ndarray
    key: np.ndarray
    keys: tuple[tuple[str, str, int], ...]
    direction: np.ndarray
    point_m: np.ndarray
    alpha: np.ndarray


def _smoothstep(x: np.ndarray, a: float, b: float) -> np.ndarray:
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _semi_axes(states: Any, frames: slice | int | None = None) -> np.ndarray:
    """``[F, K, 3]`` (b, a, c): the semi-axes along the belly frame's x, y, z."""
    return np.stack([states.radius_b_m, states.radius_a_m, states.half_length_m], axis=-1)


def anchor_muscles(verts: np.ndarray, faces: np.ndarray, inner: InnerParts
                   ) -> MuscleAnchors | None:
    """The muscle anchors of the bind skin ``verts`` (module docstring)."""
    st = inner.states
    if st is None:
        return None
    n = _normals(verts, faces)
    rows = [k for k, kind in enumerate(st.kinds) if kind in ELLIPSOID_KINDS]
    s_all = _semi_axes(st)[0]
    vs, ks, us, ps, als = [], [], [], [], []
    for k in rows:
        c = st.centre[0, k]
        r = st.rotation[0, k]
        s = s_all[k]
        reach = float(s.max()) + ANCHOR_FAR_M
        near = np.flatnonzero(np.linalg.norm(verts - c, axis=1) < reach)
        if not len(near):
            continue
        q = (verts[near] - c) @ r / s                    # scaled local coordinates
        k0 = np.linalg.norm(q, axis=1)
        u = q / np.maximum(k0, 1e-12)[:, None]
        p0 = c + (u * s) @ r.T
        # outward normal of the ellipsoid at p0: R (u / s), normalised
        nb = (u / s) @ r.T
        nb /= np.linalg.norm(nb, axis=1, keepdims=True)
        h = np.linalg.norm(verts[near] - p0, axis=1)
        facing = np.einsum("ij,ij->i", nb, n[near])
        alpha = (1.0 - _smoothstep(h, ANCHOR_NEAR_M, ANCHOR_FAR_M)) * \
            _smoothstep(facing, 0.3, 0.7)
        alpha[k0 <= 1.0] = 0.0
        keep = alpha > 1e-3
        vs.append(near[keep])
        ks.append(np.full(int(keep.sum()), k))
        us.append(u[keep])
        ps.append(p0[keep])
        als.append(alpha[keep])
    if not vs:
        return None
    vertex = np.concatenate(vs)
    alpha = np.concatenate(als)
    tot = np.bincount(vertex, weights=alpha, minlength=len(verts))
    alpha = alpha / np.maximum(tot[vertex], 1.0)
    return MuscleAnchors(vertex=vertex, key=np.concatenate(ks), keys=tuple(st.keys),
                         direction=np.concatenate(us), point_m=np.concatenate(ps),
                         alpha=alpha)


def _anchor_rows(an: MuscleAnchors, states: Any) -> np.ndarray:
    """``[A]`` each anchor's row in ``states`` (-1 where its muscle row is not there)."""
    keymap = {key: i for i, key in enumerate(states.keys)}
    return np.array([keymap.get(an.keys[k], -1) for k in an.key], dtype=np.int64)


def anchored_vertices(binding: Any, states: Any) -> np.ndarray:
    """``[U]`` the skin vertices (sorted) with an anchor on a muscle row of ``states``:
    the only ones :func:`muscle_offsets` moves."""
    an: MuscleAnchors = binding.anchors
    return np.unique(an.vertex[_anchor_rows(an, states) >= 0])


def muscle_offsets(binding: Any, poses: Poses, states: Any, n_lbs_at: np.ndarray
                   ) -> np.ndarray:
    """``[F, U]`` metres: the muscle-driven displacement (module docstring) along the LBS
    normal of each vertex of :func:`anchored_vertices` (``n_lbs_at [F, U, 3]``: the LBS
    skin's unit normals there); no other vertex moves."""
    from scipy import sparse

    from .deform import blend_matrices_of
    an: MuscleAnchors = binding.anchors
    rows = _anchor_rows(an, states)
    ok = rows >= 0
    vert, rows = an.vertex[ok], rows[ok]
    u, p0, alpha = an.direction[ok], an.point_m[ok], an.alpha[ok]
    uniq, inv = np.unique(vert, return_inverse=True)
    m = blend_matrices_of(binding, poses, uniq)                       # [F, U, 3, 4]
    m = m[:, inv]                                                     # [F, A, 3, 4]
    lbs_p0 = np.einsum("faij,aj->fai", m[..., :3], p0) + m[..., 3]
    s = _semi_axes(states)[:, rows]                                   # [F, A, 3]
    p_now = states.centre[:, rows] + np.einsum("faij,faj->fai", states.rotation[:, rows],
                                               s * u)
    n = n_lbs_at[:, inv]
    follow = np.einsum("fai,fai->fa", p_now - lbs_p0, n)              # [F, A]
    d = alpha * ANCHOR_SATURATION_M * np.tanh(follow / ANCHOR_SATURATION_M)
    gather = sparse.csr_matrix((np.ones(len(vert)), (inv, np.arange(len(vert)))),
                               shape=(len(uniq), len(vert)))
    return (gather @ d.T).T                                           # [F, U]


def muscle_correction(binding: Any, poses: Poses, states: Any, x_lbs: np.ndarray,
                      n_lbs: np.ndarray) -> np.ndarray:
    """``[F, V, 3]`` the muscle-driven displacement of the LBS skin (module docstring):
    :func:`muscle_offsets` along ``n_lbs`` at the anchored vertices, zero elsewhere."""
    out = np.zeros_like(x_lbs)
    vert = anchored_vertices(binding, states)
    if not len(vert):
        return out
    n = n_lbs[:, vert]
    out[:, vert] = muscle_offsets(binding, poses, states, n)[..., None] * n
    return out


#: girth fit grid per segment: bins along the bone axis and round it
GIRTH_AXIAL_BINS = 8
GIRTH_SECTORS = 16
#: the largest cross-section scale the girth fit applies (the push-out does the rest)
GIRTH_MAX_SCALE = 2.0


def _segment_frames(starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, ...]:
    """Unit axis ``u [J, 3]`` of each segment (world +y for a zero-length one, the root)
    and two unit vectors ``e1, e2`` across it."""
    u = ends - starts
    ln = np.linalg.norm(u, axis=1)
    u = np.where(ln[:, None] > 1e-6, u / np.maximum(ln, 1e-12)[:, None], [0.0, 1.0, 0.0])
    ref = np.where((np.abs(u[:, 2]) < 0.9)[:, None], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    e1 = np.cross(u, ref)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return u, e1, np.cross(u, e1)


def dominant(joints: np.ndarray, weights: np.ndarray, group: np.ndarray) -> np.ndarray:
    """``[V]`` each vertex's girth part: ``group`` of the joint with its largest weight
    summed over the group (``group [J]``: each joint's part, e.g. the three spine joints
    one trunk)."""
    return np.argmax(group_weights(joints, weights, group), axis=1)


def group_weights(joints: np.ndarray, weights: np.ndarray, group: np.ndarray) -> np.ndarray:
    """``[V, J]`` each vertex's skin weight summed per part (``group [J]``: each joint's
    part; columns of joints that are not a part's first stay 0)."""
    dense = np.zeros((len(joints), len(group)))
    np.add.at(dense, (np.repeat(np.arange(len(joints)), joints.shape[1]),
                      group[joints.reshape(-1).astype(np.int64)]), weights.reshape(-1))
    return dense


@dataclass(frozen=True)
class _GirthGrid:
    """Cylindrical bins of each segment's skin: ``GIRTH_AXIAL_BINS`` along the axis (the
    span ``lo .. lo + span`` of the vertices the joint dominates) by ``GIRTH_SECTORS``
    round it; ``r_in`` the mean vertex distance from the axis in each bin (an empty bin
    its neighbours', :func:`_fill_empty`), ``r_out`` the largest (the part's largest
    where a bin is empty), ``r_med [J]`` the median."""

    starts: np.ndarray
    u: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    lo: np.ndarray
    span: np.ndarray
    r_in: np.ndarray
    r_out: np.ndarray
    r_med: np.ndarray

    def coords(self, x: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, ...]:
        """Axial place, radial offset ``[P, 3]``, its length and angle in segment j."""
        rel = x - self.starts[j]
        a = np.einsum("pi,pi->p", rel, self.u[j])
        rad = rel - a[:, None] * self.u[j]
        th = np.arctan2(np.einsum("pi,pi->p", rad, self.e2[j]),
                        np.einsum("pi,pi->p", rad, self.e1[j]))
        return a, rad, np.linalg.norm(rad, axis=1), th

    def cell(self, a: np.ndarray, th: np.ndarray, j: np.ndarray) -> np.ndarray:
        nb, ns = GIRTH_AXIAL_BINS, GIRTH_SECTORS
        ia = np.clip(((a - self.lo[j]) / self.span[j] * nb).astype(np.int64), 0, nb - 1)
        it = ((th + np.pi) / (2 * np.pi) * ns).astype(np.int64) % ns
        return (j * nb + ia) * ns + it


def _fill_empty(r: np.ndarray, full: np.ndarray) -> np.ndarray:
    """``[J, A, S]`` bins ``r`` where ``full``; each empty bin takes the mean of its full
    neighbours (round the axis, then along it), repeatedly; inf where none is found."""
    r = np.where(full, r, 0.0)
    full = full.copy()
    for _ in range(GIRTH_SECTORS):
        if full.all():
            break
        tot = np.zeros_like(r)
        cnt = np.zeros_like(r)
        for axis, shift in ((2, 1), (2, -1), (1, 1), (1, -1)):
            rs, fs = np.roll(r, shift, axis=axis), np.roll(full, shift, axis=axis)
            if axis == 1:                                  # no wrap along the axis
                edge = 0 if shift == 1 else -1
                fs[:, edge] = False
            tot += np.where(fs, rs, 0.0)
            cnt += fs
        new = ~full & (cnt > 0)
        r[new] = tot[new] / cnt[new]
        full |= new
    return np.where(full, r, np.inf)


def _girth_grid(verts: np.ndarray, joints: np.ndarray, weights: np.ndarray,
                starts: np.ndarray, ends: np.ndarray, group: np.ndarray) -> _GirthGrid:
    n_j = len(starts)
    u, e1, e2 = _segment_frames(starts, ends)
    dom = dominant(joints, weights, group)
    g = _GirthGrid(starts=starts, u=u, e1=e1, e2=e2, lo=np.zeros(n_j), span=np.ones(n_j),
                   r_in=np.empty(0), r_out=np.empty(0), r_med=np.full(n_j, np.nan))
    a_v, _, r_v, th_v = g.coords(verts, dom)
    lo = np.full(n_j, np.inf)
    hi = np.full(n_j, -np.inf)
    np.minimum.at(lo, dom, a_v)
    np.maximum.at(hi, dom, a_v)
    lo = np.where(np.isfinite(lo), lo, 0.0)
    span = np.maximum(np.where(np.isfinite(hi), hi, 0.0) - lo, 1e-6)
    r_med = np.array([np.median(r_v[dom == j]) if np.any(dom == j) else np.nan
                      for j in range(n_j)])
    g = _GirthGrid(starts=starts, u=u, e1=e1, e2=e2, lo=lo, span=span, r_in=np.empty(0),
                   r_out=np.empty(0), r_med=r_med)
    cells = g.cell(a_v, th_v, dom)
    size = n_j * GIRTH_AXIAL_BINS * GIRTH_SECTORS
    cnt = np.bincount(cells, minlength=size).astype(float)
    r_in = np.bincount(cells, weights=r_v, minlength=size) / np.maximum(cnt, 1.0)
    r_in = _fill_empty(r_in.reshape(n_j, GIRTH_AXIAL_BINS, GIRTH_SECTORS),
                       cnt.reshape(n_j, GIRTH_AXIAL_BINS, GIRTH_SECTORS) > 0).reshape(-1)
    r_out = np.zeros(size)
    np.maximum.at(r_out, cells, r_v)
    r_max = np.zeros(n_j)
    np.maximum.at(r_max, dom, r_v)
    owner = np.repeat(np.arange(n_j), GIRTH_AXIAL_BINS * GIRTH_SECTORS)
    r_out = np.where(r_out > 0, r_out, np.maximum(r_max[owner], 1e-3))
    return _GirthGrid(starts=starts, u=u, e1=e1, e2=e2, lo=lo, span=span, r_in=r_in,
                      r_out=r_out, r_med=r_med)


def girth_fit(verts: np.ndarray, faces: np.ndarray, joints: np.ndarray,
              weights: np.ndarray, starts: np.ndarray, ends: np.ndarray,
              points: np.ndarray, c: float, group: np.ndarray,
              home: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """Scale the skin's cross-sections about each bone's axis so that it encloses the
    inner ``points`` with ``c`` (metres) to spare, before the push-out.

    Each skin vertex belongs to its part (:func:`dominant`; ``group [J]`` each joint's
    part, whose segment ``starts``/``ends`` ``[J, 3]`` world metres at bind is its
    axis), each inner point to its ``home`` segment (default
    :func:`home_joints`).  In a grid of :data:`GIRTH_AXIAL_BINS` bins along the
    segment's axis by :data:`GIRTH_SECTORS` sectors round it, the scale a bin needs is
    ``max (r_point + c) / mean r_vertex`` (distances from the axis), at least 1 and at most
    :data:`GIRTH_MAX_SCALE`; the grid is spread to its neighbours (two means along and
    round the axis).
    A vertex moves by ``sum_k w_k (s_k - 1) r_k``, its radial offset ``r_k`` from each of
    its joints' axes scaled by that segment's grid at its place, the field then averaged
    over one-rings, so the scale blends across joints as the weights do.  Returns the new
    vertices and figures (``girth_max_scale``, ``girth_moved_vertices``)."""
    n_j = len(starts)
    nb, ns = GIRTH_AXIAL_BINS, GIRTH_SECTORS
    jt = joints.astype(np.int64)
    grid = _girth_grid(verts, joints, weights, starts, ends, group)
    if home is None:
        home = home_joints(points, verts, joints, weights, starts, ends, group)
    a_p, _, r_p, th_p = grid.coords(points, home)
    cp = grid.cell(a_p, th_p, home)
    r_skin = grid.r_in
    ok = np.isfinite(r_skin[cp]) & (r_skin[cp] > 0.005)
    need = np.ones(n_j * nb * ns)
    np.maximum.at(need, cp[ok], (r_p[ok] + c) / r_skin[cp[ok]])
    s = np.minimum(need, GIRTH_MAX_SCALE).reshape(n_j, nb, ns)
    # spread to the neighbours by two means only: a 3 x 3 max first carried the ribcage's
    # and scapulae's scale onto the trunk's side and the armpit, whose skin went into
    # the A-pose arm (the sample's bind: 122.8 L and 136 points under 2 mm with it, 106.8 L
    # and 10 without)
    grown = s.copy()
    for _ in range(2):
        pad = np.concatenate([grown[:, :1], grown, grown[:, -1:]], axis=1)
        grown = (pad[:, :-2] + pad[:, 1:-1] + pad[:, 2:]) / 3.0
        grown = (np.roll(grown, 1, axis=2) + grown + np.roll(grown, -1, axis=2)) / 3.0
    grown = np.maximum(grown, s).reshape(-1)
    move = np.zeros_like(verts)
    for k in range(jt.shape[1]):
        j = group[jt[:, k]]
        a, rad, _, th = grid.coords(verts, j)
        move += (weights[:, k] * (grown[grid.cell(a, th, j)] - 1.0))[:, None] * rad
    avg = adjacency(faces, len(verts))
    for _ in range(6):
        move = avg @ move
    out = verts + move
    moved = np.linalg.norm(move, axis=1)
    return out, {"girth_max_scale": float(s.max()),
                 "girth_moved_vertices": int((moved > 1e-4).sum()),
                 "girth_max_move_mm": float(moved.max() * 1000.0)}
