"""Per-frame enclosure (issue 12, measure 2): the skin pushed out over the bones and
muscle bellies wherever LBS lets them out.

LBS folds the skin where the parts under it do not fold: with the arms raised the
shoulder's skin, blended between clavicle, thorax and humerus, sinks into the deltoid
segments, the acromion and the scapula (25 mm on the sample), and the wrist's skin
drops onto the styloids.  The bind's push-out cannot see that, so per frame the skin is
pushed out of simple proxies riding the parts:

* every muscle row is its own ellipsoid (the muscle states' centre, frame and semi-axes,
  exactly what the scene draws), or its cone (pectoralis, trapezius, ...);
* every bone mesh is covered by spheres, one per :data:`BONE_VOXEL_M` cube of its
  vertices (centre their mean, radius the farthest of them), riding its anatomical frame
  or mocap joint.

At bind (built once per binding and kept on it, :func:`enclosure_proxies`) each proxy
takes the skin vertices of its own part of the body and of the part that part hangs
from (:func:`~musclemotion.skin.fit.reach_mask`, :data:`OWN_WEIGHT`; a bone's spheres
also those of the parts its bone hangs, :data:`BONE_CHILDREN`: the wrist's faces,
stretched from 25 to 120 mm between forearm and hand corners, cross the radius and
ulna) within :data:`NEAR_M` (bones :data:`NEAR_BONE_M`) of it: the skin that sinks onto
a deltoid segment as the arm rises lay up to 12 cm from it at bind and rides the
clavicle.  Each pair gets its room: the
inflation ``delta`` of the proxy's semi-axes that puts the bind skin on its surface,
capped at :data:`CLEARANCE_M` (so the bind skin is never moved).  Per frame skin inside
its proxy inflated by its room moves out along its normal to the inflated surface
(closed form: the ray's exit from an ellipsoid), the largest push of its proxies; the
push is continuous in the pose (zero on the surface) and at most :data:`KAPPA` (bones
:data:`KAPPA_BONE`) times how deep the skin is, so nothing pops.

Faces are pushed, not only vertices (:func:`face_pushes`): the skin's edges are up to
75 mm long (120 mm at a bent wrist), a deltoid segment a few cm across, so a belly or a
bone pokes through a face whose corners all lie outside it.  An ellipsoid or a sphere
tests the face's point nearest its centre in its unit-sphere space (exact: an affine
map keeps a triangle a triangle) and, where that point is inside the face, pushes the
face's plane clear of it; a cone tests the face's centroid and edge midpoints; the
face's three corners take the push.  Bone spheres push their vertices too
(:func:`pair_pushes`).  Vectorised over pairs and frames (muscle proxies are
transformed one at a time, a hundred or so batched products).  :func:`deform_skin
<musclemotion.skin.deform.deform_skin>` pushes last, after the volume step, so that
step does not pull the pushed skin back in.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..kinematics.poses import Poses

#: what the push leaves between a proxy's surface and the skin's vertices (metres)
CLEARANCE_M = 0.002
#: a proxy pushes the skin vertices of its part within this distance of it at bind
NEAR_M = 0.14
#: bone spheres push only the skin vertices and faces this near them at bind
NEAR_BONE_M = 0.05
#: a proxy pushes skin with at least this weight on its own part (its home joint's group)
#: and the part that hangs it
OWN_WEIGHT = 0.05
#: a vertex keeps its this many nearest spheres of each bone (at bind)
SPHERE_RANK = 4
#: bone meshes are covered by one sphere per cube of this side of their vertices
BONE_VOXEL_M = 0.02
#: a pair pushes at most this many times the vertex's depth in its proxy (2 left the
#: anterior deltoids out under the clavicle skin)
KAPPA = 6.0
#: :data:`KAPPA` of the bone spheres
#: :data:`KAPPA` of the bone spheres (6 let the stretched wrist faces pop, 3.7x LBS)
KAPPA_BONE = 3.0
#: a bone's spheres push the skin of the parts its bone hangs too (its children)
BONE_CHILDREN = True
#: pushes saturate smoothly at this length, ``L tanh(s / L)``
PUSH_SATURATION_M = 0.025
#: max-then-mean passes that spread a frame's pushes over the skin
SPREAD_RINGS = 2
#: bisection steps of a ray's exit from a cone
CONE_STEPS = 18
#: barycentric points of a face tested against a cone: its centroid and edge midpoints
FACE_SAMPLES = np.array([[1 / 3, 1 / 3, 1 / 3], [0.5, 0.5, 0.0], [0.0, 0.5, 0.5],
                         [0.5, 0.0, 0.5]])
#: bisection steps of a pushed point's depth in its proxy, per frame (its range is a few
#: cm: 20 steps resolve it to a tenth of a micrometre)
DEPTH_STEPS = 20
#: bisection steps of a pair's room at bind
ROOM_STEPS = 24


@dataclass(frozen=True)
class EnclosureProxies:
    """The proxies of one binding and their (proxy, vertex) pairs (module docstring).

    Muscle proxies ``M``: ``row_keys [M]`` the muscle rows ``(side, muscle, segment)``,
    ``cone [M]`` whether each is a cone.  Bone spheres ``B``: ``sphere_source [B]`` into
    ``sources`` (an anatomical bone key ``(side, bone)``, ``source_is_anatomy``, or
    ``("", joint name)`` of a mocap bone), ``sphere_local [B, 3]`` the centre in that
    frame (metres), ``sphere_radius [B]``.  Pairs ``P`` sorted by vertex: ``pair_proxy
    [P]`` (muscle proxies first, then spheres), ``pair_vertex [P]``, ``pair_room [P]``
    metres; ``vertices [U]`` the vertices of the pairs and faces (sorted),
    ``pair_slot [P]`` each pair's vertex in ``vertices``.  The vertex
    pairs are the cones' and the bone spheres'; every muscle pushes (proxy, face) pairs
    (:func:`face_pushes`): ``face_proxy [Q]``, ``face_corner [Q, 3]`` into the corner
    pairs ``(corner_proxy [C], corner_vertex [C])``, ``face_room [Q]`` metres,
    ``face_slot [Q, 3]`` the corners in ``vertices``;
    ``face_skin [Q]`` the face in ``skin_faces`` (the skin's faces that have pairs)."""

    row_keys: tuple[tuple[str, str, int], ...]
    cone: np.ndarray
    sources: tuple[tuple[str, str], ...]
    source_is_anatomy: np.ndarray
    sphere_source: np.ndarray
    sphere_local: np.ndarray
    sphere_radius: np.ndarray
    pair_proxy: np.ndarray
    pair_vertex: np.ndarray
    pair_room: np.ndarray
    vertices: np.ndarray
    pair_slot: np.ndarray
    corner_proxy: np.ndarray
    corner_vertex: np.ndarray
    face_proxy: np.ndarray
    face_corner: np.ndarray
    face_room: np.ndarray
    face_slot: np.ndarray
    skin_faces: np.ndarray
    face_skin: np.ndarray

    @property
    def n_muscle(self) -> int:
        """Number of muscle proxies M."""
        return len(self.row_keys)


def _bone_spheres(local: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """Spheres ``(centres [S, 3], radii [S])`` covering the points ``local [N, 3]``: one
    per ``voxel`` cube, centred on its points' mean, reaching the farthest of them."""
    cell = np.floor(local / voxel).astype(np.int64)
    _, inv = np.unique(cell, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n = np.bincount(inv)
    c = np.stack([np.bincount(inv, weights=local[:, i]) for i in range(3)], axis=1) / n[:, None]
    d = np.linalg.norm(local - c[inv], axis=1)
    r = np.zeros(len(n))
    np.maximum.at(r, inv, d)
    return c, np.maximum(r, 0.25 * voxel)


def _inside(y: np.ndarray, semi: np.ndarray, cone: np.ndarray, delta: np.ndarray
            ) -> np.ndarray:
    """Whether the points ``y [..., 3]`` (metres, in their proxies' frames) lie inside
    the proxies (semi-axes ``semi [..., 3]``: an ellipsoid's, or a cone's base radii
    and length) inflated by ``delta [...]``: the ellipsoid of semi-axes ``semi + delta``;
    the cone of base radii ``semi[:2] + delta`` and length ``semi[2] + delta``, its base
    moved ``delta`` down (its apex at ``semi[2]``)."""
    s = semi + delta[..., None]
    qx, qy, qz = y[..., 0] / s[..., 0], y[..., 1] / s[..., 1], y[..., 2] / s[..., 2]
    ell = qx * qx + qy * qy + qz * qz < 1.0
    rad = np.sqrt(qx * qx + qy * qy)
    con = (rad + np.maximum(y[..., 2], 0.0) / s[..., 2] < 1.0) & (y[..., 2] > -delta)
    return np.where(cone, con, ell)


def _inflation(y: np.ndarray, semi: np.ndarray, cone: np.ndarray, hi: float,
               steps: int = 40) -> np.ndarray:
    """``[P]`` the inflation ``delta`` of the proxies (:func:`_inside`) that puts the
    points ``y [P, 3]`` (in their frames) on their surfaces, by ``steps`` bisections in
    ``(-0.9 min semi, hi]`` (``hi`` where the point is farther)."""
    lo = -0.9 * semi.min(axis=1)
    up = np.full(len(y), hi)
    for _ in range(steps):
        mid = 0.5 * (lo + up)
        inside = _inside(y, semi, cone, mid)
        up = np.where(inside, mid, up)
        lo = np.where(inside, lo, mid)
    return 0.5 * (lo + up)


def closest_to_origin(a: np.ndarray, b: np.ndarray, c: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """``(point [..., 3], barycentric [..., 3])``: the point of each triangle ``(a, b,
    c)`` (``[..., 3]`` each) nearest the origin (Ericson, *Real-Time Collision
    Detection* 5.1.5, its Voronoi regions resolved with ``np.where`` in its order)."""
    ab, ac = b - a, c - a

    def dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.einsum("...i,...i->...", u, v)
    d1, d2 = -dot(ab, a), -dot(ac, a)
    d3, d4 = -dot(ab, b), -dot(ac, b)
    d5, d6 = -dot(ab, c), -dot(ac, c)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    tiny = 1e-300
    # interior first, then each region overriding in the reverse of Ericson's order
    den = va + vb + vc
    den = np.where(np.abs(den) < tiny, tiny, den)
    v, w = vb / den, vc / den
    u = 1.0 - v - w
    bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    t = (d4 - d3) / np.maximum((d4 - d3) + (d5 - d6), tiny)
    u, v, w = np.where(bc, 0.0, u), np.where(bc, 1.0 - t, v), np.where(bc, t, w)
    ac_ = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    t = d2 / np.where(ac_, np.maximum(d2 - d6, tiny), 1.0)
    u, v, w = np.where(ac_, 1.0 - t, u), np.where(ac_, 0.0, v), np.where(ac_, t, w)
    rc = (d6 >= 0) & (d5 <= d6)
    u, v, w = np.where(rc, 0.0, u), np.where(rc, 0.0, v), np.where(rc, 1.0, w)
    ab_ = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    t = d1 / np.where(ab_, np.maximum(d1 - d3, tiny), 1.0)
    u, v, w = np.where(ab_, 1.0 - t, u), np.where(ab_, t, v), np.where(ab_, 0.0, w)
    rb = (d3 >= 0) & (d4 <= d3)
    u, v, w = np.where(rb, 0.0, u), np.where(rb, 1.0, v), np.where(rb, 0.0, w)
    ra = (d1 <= 0) & (d2 <= 0)
    u, v, w = np.where(ra, 1.0, u), np.where(ra, 0.0, v), np.where(ra, 0.0, w)
    bary = np.stack([u, v, w], axis=-1)
    return u[..., None] * a + v[..., None] * b + w[..., None] * c, bary


def _face_inflation(y: np.ndarray, semi: np.ndarray, hi: float) -> np.ndarray:
    """``[Q]`` the inflation ``delta`` of the ellipsoids of semi-axes ``semi [Q, 3]``
    that puts the triangles ``y [Q, 3, 3]`` (corners in their frames) on their surfaces
    (the largest inflation that leaves the triangle outside, by :data:`ROOM_STEPS`
    bisections in ``(-0.9 min semi, hi]``)."""
    lo = -0.9 * semi.min(axis=1)
    up = np.full(len(y), hi)
    for _ in range(ROOM_STEPS):
        mid = 0.5 * (lo + up)
        q = y / (semi + mid[:, None])[:, None, :]
        cp, _ = closest_to_origin(q[:, 0], q[:, 1], q[:, 2])
        inside = np.einsum("qi,qi->q", cp, cp) < 1.0
        up = np.where(inside, mid, up)
        lo = np.where(inside, lo, mid)
    return lo


def _muscle_frames(states: Any, rows: np.ndarray, cone: np.ndarray,
                   frames: slice = slice(None)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(centre [F, M, 3], rotation [F, M, 3, 3], semi [F, M, 3])`` of the muscle proxies
    on the rows ``rows [M]`` of ``states`` in ``frames``: a belly's centre, frame and
    semi-axes ``(b, a, c)``; a cone's base centre, frame and ``(b, a, 2 c)``."""
    semi = np.stack([states.radius_b_m[frames][:, rows], states.radius_a_m[frames][:, rows],
                     states.half_length_m[frames][:, rows] * np.where(cone, 2.0, 1.0)],
                    axis=-1)
    return states.centre[frames][:, rows], states.rotation[frames][:, rows], semi


def _source_frames(proxies: EnclosureProxies, poses: Poses, anatomy: Any
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``(origin [F, S, 3], rotation [F, S, 3, 3])`` of every bone source."""
    n_f = poses.n_frames
    org = np.empty((n_f, len(proxies.sources), 3))
    rot = np.empty((n_f, len(proxies.sources), 3, 3))
    for i, (key, is_anat) in enumerate(zip(proxies.sources, proxies.source_is_anatomy,
                                           strict=True)):
        if is_anat:
            org[:, i] = anatomy.origins[key]
            rot[:, i] = anatomy.rotations[key]
        else:
            j = poses.index(key[1])
            org[:, i] = poses.starts[:, j]
            rot[:, i] = poses.axes[:, j]
    return org, rot


def enclosure_proxies(binding: Any) -> EnclosureProxies | None:
    """The proxies of ``binding`` (module docstring), built on first use and kept on its
    ``info`` dict; ``None`` when the skeleton has no anatomy the proxies ride on."""
    if "_enclosure" in binding.info:
        return binding.info["_enclosure"]
    try:
        proxies = _build(binding)
    except (KeyError, ValueError):
        proxies = None
    binding.info["_enclosure"] = proxies
    return proxies


def _build(binding: Any) -> EnclosureProxies | None:
    from scipy.spatial import cKDTree

    from ..anatomy import anatomical_rest_pose, calibrate, pose_anatomy
    from ..geometry.bones import bone_parts
    from ..muscles import compute_muscle_states
    from .bind import _skin_parents, girth_parts
    from .fit import group_weights, home_joints, reach_mask

    sk, bind = binding.skeleton, binding.bind_poses
    cal = binding.calibration if binding.calibration is not None else calibrate(sk)
    anat = pose_anatomy(sk, bind, cal)
    verts = np.asarray(binding.bind_vertices_m, dtype=float)
    names = tuple(binding.joint_names)
    # ---- muscle proxies: every row of the muscle states at bind
    try:
        st = compute_muscle_states(anat, anatomical_rest_pose(sk, cal), binding.table,
                                   fps=bind.fps, times_s=bind.times_s,
                                   frame_numbers=bind.frame_numbers)
        keys = tuple(tuple(k) for k in st.keys)
        cone = np.array([k == "multi_attachment" for k in st.kinds], dtype=bool)
    except KeyError:
        st, keys, cone = None, (), np.zeros(0, dtype=bool)
    # ---- bone spheres: every rigid bone (anatomical frames and mocap joints)
    sources, is_anat, s_src, s_loc, s_rad, s_joint = [], [], [], [], [], []
    for p in bone_parts(sk, bind, anat):
        bone = p.name.rsplit("/", 1)[-1]
        key = (p.side, bone)
        if key in anat.origins:
            src, a, joint = key, True, cal.mounts[key].joint
        elif p.joint and not p.name.startswith("bone/spine/"):
            src, a, joint = ("", p.joint), False, p.joint
        else:
            continue
        c, r = _bone_spheres(np.asarray(p.mesh.vertices, dtype=float), BONE_VOXEL_M)
        sources.append(src)
        is_anat.append(a)
        s_src.append(np.full(len(c), len(sources) - 1))
        s_loc.append(c)
        s_rad.append(r)
        # the skin joint the bone rides on (its mocap joint or nearest ancestor in the skin)
        j = bind.index(joint)
        while j >= 0 and bind.joint_names[j] not in names:
            j = int(bind.parents[j])
        s_joint.append(np.full(len(c), names.index(bind.joint_names[j]) if j >= 0 else -1))
    cat = (lambda xs, shape, dt=float:   # noqa: E731
           np.concatenate(xs) if xs else np.zeros(shape, dtype=dt))
    s_src_a = cat(s_src, 0, np.int64)
    s_loc_a = cat(s_loc, (0, 3))
    s_rad_a = cat(s_rad, 0)
    s_joint_a = cat(s_joint, 0, np.int64)
    # ---- every proxy at bind: centre, frame, semi-axes, cone
    n_m, n_b = len(keys), len(s_rad_a)
    cen = np.zeros((n_m + n_b, 3))
    rot = np.tile(np.eye(3), (n_m + n_b, 1, 1))
    semi = np.zeros((n_m + n_b, 3))
    is_cone = np.concatenate([cone, np.zeros(n_b, dtype=bool)])
    if n_m:
        c, r, s = _muscle_frames(st, np.arange(n_m), cone)
        cen[:n_m], rot[:n_m], semi[:n_m] = c[0], r[0], s[0]
    proxies = EnclosureProxies(
        row_keys=keys, cone=cone, sources=tuple(sources),
        source_is_anatomy=np.array(is_anat, dtype=bool), sphere_source=s_src_a,
        sphere_local=s_loc_a, sphere_radius=s_rad_a, pair_proxy=np.zeros(0, np.int64),
        pair_vertex=np.zeros(0, np.int64), pair_room=np.zeros(0),
        vertices=np.zeros(0, np.int64),
        pair_slot=np.zeros(0, np.int64), corner_proxy=np.zeros(0, np.int64),
        corner_vertex=np.zeros(0, np.int64), skin_faces=np.zeros(0, np.int64),
        face_skin=np.zeros(0, np.int64),
        face_proxy=np.zeros(0, np.int64), face_corner=np.zeros((0, 3), np.int64),
        face_room=np.zeros(0), face_slot=np.zeros((0, 3), np.int64))
    if n_b:
        org, srot = _source_frames(proxies, bind, anat)
        cen[n_m:] = org[0, s_src_a] + np.einsum("sij,sj->si", srot[0, s_src_a], s_loc_a)
        semi[n_m:] = s_rad_a[:, None]
    # a cone's bounding sphere about its base centre: its length or its base radius
    bound = np.where(is_cone, np.maximum(semi[:, 2], semi[:, :2].max(axis=1)),
                     semi.max(axis=1))
    # ---- reach: each proxy pushes the skin of its own part of the body only
    g_start, g_end, group = girth_parts(bind, names)
    parents = _skin_parents(bind, names)
    rigid = np.concatenate([np.full(n_m, -1), s_joint_a]).astype(np.int64)
    probe = cen.copy()
    if n_m:                                       # a cone's home: at its middle
        probe[:n_m] += np.where(cone[:, None], 0.5 * semi[:n_m, 2:3] * rot[:n_m, :, 2], 0.0)
    home = home_joints(probe, verts, binding.joints, binding.weights, g_start, g_end,
                       group, rigid=rigid, parents=parents)
    ok = reach_mask(binding.joints, binding.weights, parents, group)
    # ---- pairs: the vertices of its part within NEAR_M of each proxy at bind
    near = cKDTree(verts).query_ball_point(cen, bound + NEAR_M)
    p_idx = np.repeat(np.arange(len(cen)), [len(a) for a in near])
    v_idx = np.concatenate([np.asarray(a, dtype=np.int64) for a in near]) if len(near) \
        else np.zeros(0, np.int64)
    keep = ok[home[p_idx], v_idx]
    # a proxy pushes only skin that rides its own part or the part that part hangs from
    # (at least OWN_WEIGHT on them): the upper arm's brachialis never pushes the
    # forearm's skin in a bent elbow's crease, but the deltoid pushes the shoulder's
    # skin that rides the clavicle alone, which sinks onto it as the arm rises
    gw = group_weights(binding.joints, binding.weights, group)                # [V, J]
    hp = home[p_idx]
    par = parents[hp]
    own = gw[v_idx, group[hp]]
    own = own + np.where(par >= 0, gw[v_idx, group[np.maximum(par, 0)]], 0.0)
    if BONE_CHILDREN:      # a bone's spheres also push the skin of the parts it hangs
        ch = np.zeros((len(parents), len(parents)))
        for j, pj in enumerate(parents):
            if pj >= 0 and group[j] != group[pj]:
                ch[group[pj], group[j]] = 1.0
        own = own + np.where(p_idx >= n_m, np.einsum("pj,pj->p", gw[v_idx], ch[group[hp]]),
                             0.0)
    keep &= own >= OWN_WEIGHT
    p_idx, v_idx = p_idx[keep], v_idx[keep]
    n_v = len(verts)
    allowed = np.sort(p_idx * n_v + v_idx)          # the skin each proxy may move
    y = np.einsum("pji,pj->pi", rot[p_idx], verts[v_idx] - cen[p_idx])
    delta = _inflation(y, semi[p_idx], is_cone[p_idx], NEAR_M + 1e-3)
    near_m = np.where(p_idx < n_m, NEAR_M, NEAR_BONE_M)
    keep = (delta < near_m) & (delta > 0.0)
    p_idx, v_idx, delta = p_idx[keep], v_idx[keep], delta[keep]
    # a vertex keeps only its SPHERE_RANK nearest spheres of each bone
    group_key = np.where(p_idx < n_m, -1 - p_idx,
                         s_src_a[np.maximum(p_idx - n_m, 0)]) + 0 * v_idx
    o = np.lexsort((delta, group_key, v_idx))
    gk, vk = group_key[o], v_idx[o]
    first = np.r_[True, (gk[1:] != gk[:-1]) | (vk[1:] != vk[:-1])]
    start = np.maximum.accumulate(np.where(first, np.arange(len(o)), 0))
    rank = np.empty(len(o), dtype=np.int64)
    rank[o] = np.arange(len(o)) - start
    keep = (p_idx < n_m) | (rank < SPHERE_RANK)
    p_idx, v_idx, delta = p_idx[keep], v_idx[keep], delta[keep]
    # ---- faces: an ellipsoid or a sphere meets the skin between its vertices too (the
    # skin's edges are up to 75 mm long, the deltoid's segments a few cm across), so it
    # pushes the faces round its vertices, those whose three corners it may move (bone
    # spheres too: the wrist's faces stretch to 120 mm across the radius and ulna)
    ell = ~is_cone[p_idx] & (p_idx < n_m)
    fp, fq = _face_pairs(binding.faces, n_v, p_idx, v_idx, allowed)
    corners = binding.faces[fq].astype(np.int64)                       # [Q, 3]
    ckey, cinv = np.unique(fp[:, None] * n_v + corners, return_inverse=True)
    c_prox, c_vert = ckey // n_v, ckey % n_v
    face_corner = cinv.reshape(-1, 3)
    yc = np.einsum("cji,cj->ci", rot[c_prox], verts[c_vert] - cen[c_prox])
    yf = yc[face_corner]                                              # [Q, 3, 3]
    f_delta = _face_inflation(yf, semi[fp], NEAR_M + 1e-3)
    fc_ = is_cone[fp]
    if fc_.any():          # a cone's faces: their sample points' (a cone is no ellipsoid)
        pts = np.einsum("sk,qki->qsi", FACE_SAMPLES, yf[fc_])
        n_s = len(FACE_SAMPLES)
        d = _inflation(pts.reshape(-1, 3), np.repeat(semi[fp[fc_]], n_s, axis=0),
                       np.ones(len(pts) * n_s, dtype=bool), NEAR_M + 1e-3)
        f_delta[fc_] = d.reshape(-1, n_s).min(axis=1)
    f_near = np.where(fp < n_m, NEAR_M, NEAR_BONE_M)
    keep = (f_delta < f_near) & (f_delta > 0.0)
    fp, fq, face_corner, f_delta = fp[keep], fq[keep], face_corner[keep], f_delta[keep]
    skin_faces, face_skin = np.unique(fq, return_inverse=True)
    used = np.unique(face_corner)
    remap = np.full(len(ckey), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    face_corner = remap[face_corner]
    c_prox, c_vert, yc = c_prox[used], c_vert[used], yc[used]
    # ---- the cones' vertex pairs
    cone_pair = ~ell
    p_idx, v_idx, delta = p_idx[cone_pair], v_idx[cone_pair], delta[cone_pair]
    order = np.lexsort((p_idx, v_idx))
    p_idx, v_idx, delta = p_idx[order], v_idx[order], delta[order]
    room = np.minimum(delta, CLEARANCE_M)
    uniq = np.union1d(v_idx, c_vert)
    slot = np.searchsorted(uniq, v_idx)
    return replace(proxies, pair_proxy=p_idx, pair_vertex=v_idx, pair_room=room,
                   vertices=uniq, pair_slot=slot,
                   corner_proxy=c_prox, corner_vertex=c_vert,
                   skin_faces=skin_faces, face_skin=face_skin.reshape(-1), face_proxy=fp,
                   face_corner=face_corner, face_room=np.minimum(f_delta, CLEARANCE_M),
                   face_slot=np.searchsorted(uniq, c_vert[face_corner]))


def _face_pairs(faces: np.ndarray, n_v: int, p_idx: np.ndarray, v_idx: np.ndarray,
                allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(proxy [Q], face [Q])``: the distinct faces round the (proxy, vertex) pairs
    ``(p_idx, v_idx)`` whose three corners' keys ``proxy * n_v + vertex`` are all in
    the sorted ``allowed``."""
    from scipy import sparse
    f = np.asarray(faces, dtype=np.int64)
    inc = sparse.csr_matrix((np.ones(f.size), (f.reshape(-1), np.repeat(np.arange(len(f)), 3))),
                            shape=(n_v, len(f)))
    cnt = np.diff(inc.indptr)[v_idx]
    fp = np.repeat(p_idx, cnt)
    starts = np.repeat(inc.indptr[v_idx] - np.cumsum(np.r_[0, cnt[:-1]]), cnt)
    fq = inc.indices[np.arange(len(fp)) + starts] if len(fp) else np.zeros(0, np.int64)
    key = np.unique(fp * len(f) + fq)
    fp, fq = key // len(f), key % len(f)
    k = fp[:, None] * n_v + f[fq]
    pos = np.minimum(np.searchsorted(allowed, k), max(len(allowed) - 1, 0))
    ok = (allowed[pos] == k).all(axis=1) if len(allowed) else np.zeros(len(fp), bool)
    return fp[ok], fq[ok]


def _proxy_frames(pr: EnclosureProxies, poses: Poses, states: Any, anatomy: Any
                  ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
    """``(centre [F, N, 3], rotation [F, M, 3, 3] or None, semi [F, N, 3], known [N])``
    of every proxy (muscles then bone spheres) in ``poses``; ``known``: ``states`` has
    the proxy's muscle row (a proxy whose row they lack asks nothing)."""
    n_f, n_m = poses.n_frames, pr.n_muscle
    cen = np.zeros((n_f, n_m + len(pr.sphere_radius), 3))
    semi = np.zeros_like(cen)
    rot = None
    known = np.ones(n_m + len(pr.sphere_radius), dtype=bool)
    if n_m:
        rows = np.full(n_m, -1)
        if states is not None:
            keymap = {tuple(k): i for i, k in enumerate(states.keys)}
            rows = np.array([keymap.get(k, -1) for k in pr.row_keys])
        known[:n_m] = rows >= 0
        if known[:n_m].any():
            c, rot, sm = _muscle_frames(states, np.maximum(rows, 0), pr.cone)
            cen[:, :n_m], semi[:, :n_m] = c, sm
    if len(pr.sphere_radius):
        org, srot = _source_frames(pr, poses, anatomy)
        src = pr.sphere_source
        cen[:, n_m:] = org[:, src] + np.einsum("fsij,sj->fsi", srot[:, src], pr.sphere_local)
        semi[:, n_m:] = pr.sphere_radius[:, None]
    return cen, rot, semi, known


def _local(pr: EnclosureProxies, proxy: np.ndarray, x: np.ndarray, cen: np.ndarray,
           rot: np.ndarray | None, live: np.ndarray) -> np.ndarray:
    """``[F, P, 3]`` the points ``x [F, P, 3]`` in the frames of their proxies
    ``proxy [P]`` (a sphere's frame: the world's axes about its centre).  Muscle proxies
    are taken one at a time (a hundred or so; one batched product over the frames each),
    which is several times cheaper than gathering a rotation per pair."""
    y = np.ascontiguousarray(x, dtype=np.float64)
    bone = proxy >= pr.n_muscle
    if bone.any():
        y[:, bone] -= cen[:, proxy[bone]]
    mus = np.flatnonzero(~bone)
    if not len(mus):
        return y
    order = mus[np.argsort(proxy[mus], kind="stable")]
    ps = proxy[order]
    cut = np.flatnonzero(np.r_[True, ps[1:] != ps[:-1], True])
    for a, b in zip(cut[:-1], cut[1:], strict=True):
        p = int(ps[a])
        idx = order[a:b]
        sl = slice(int(idx[0]), int(idx[0]) + len(idx)) \
            if idx[-1] - idx[0] == len(idx) - 1 else idx
        d = y[:, sl] - cen[:, p, None, :]
        y[:, sl] = d @ rot[:, p] if rot is not None and live[idx[0]] else d
    return y


def _take(a: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """``a[i, j]`` for ``a [F, N, 3]`` and broadcasting index arrays ``i``, ``j``, as one
    flat ``np.take`` (``[..., 3]``)."""
    return np.take(a.reshape(-1, a.shape[-1]), i * a.shape[1] + j, axis=0)


def _saturated(out: np.ndarray) -> np.ndarray:
    """Pushes ``out`` (metres) saturating smoothly at :data:`PUSH_SATURATION_M` (a proxy
    sliding fast into the skin sideways, as the chest cones into the armpit, asked for
    up to 90 mm in 5 frames)."""
    return PUSH_SATURATION_M * np.tanh(out / PUSH_SATURATION_M)


def pair_pushes(binding: Any, poses: Poses, states: Any, anatomy: Any, x: np.ndarray,
                normals_at: np.ndarray, frames: tuple | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(frame [A], pair [A], push [A])`` metres: the pushes the (proxy, vertex) pairs
    of the cones and bone spheres ask for (module docstring) along the normals
    ``normals_at [F, U, 3]`` (unit, at ``vertices``) of the skin ``x [F, V, 3]``, where
    they ask for any; ``poses`` in metres, ``states`` their muscle states, ``anatomy`` their
    :class:`~musclemotion.anatomy.AnatomyPoses`; ``frames``: :func:`_proxy_frames`
    already computed."""
    pr: EnclosureProxies = binding.info["_enclosure"]
    n_f, n_m = poses.n_frames, pr.n_muscle
    n_p = len(pr.pair_proxy)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if not n_p:
        return empty
    cen, rot, semi, known = frames or _proxy_frames(pr, poses, states, anatomy)
    is_cone = np.concatenate([pr.cone, np.zeros(len(pr.sphere_radius), dtype=bool)])
    live = known[pr.pair_proxy]
    y = _local(pr, pr.pair_proxy, x[:, pr.pair_vertex], cen, rot, live)
    room = np.broadcast_to(pr.pair_room, (n_f, n_p))
    inside = _inside(y, semi[:, pr.pair_proxy], is_cone[pr.pair_proxy], room) & live
    fi, pi = np.nonzero(inside)
    if not len(fi):
        return empty
    prox = pr.pair_proxy[pi]
    nv = np.asarray(normals_at[fi, pr.pair_slot[pi]], dtype=np.float64)   # [A, 3]
    mus = prox < n_m
    if rot is not None and mus.any():
        nv[mus] = np.einsum("aji,aj->ai", rot[fi[mus], prox[mus]], nv[mus])
    ya, sa, ra, ca = y[fi, pi], semi[fi, prox], pr.pair_room[pi], is_cone[prox]
    out = np.zeros(len(fi))
    e = ~ca
    inv = 1.0 / (sa[e] + ra[e, None])
    out[e] = _exit(ya[e] * inv, nv[e] * inv)
    if ca.any():
        out[ca] = _cone_exit(ya[ca], nv[ca], sa[ca], ra[ca])
    # never more than KAPPA times how deep the vertex is in the proxy (a ray grazing a
    # long proxy exits far away: the skin there slid along it, not into it)
    depth = ra - _inflation(ya, sa, ca, float(ra.max()) + 1e-3, DEPTH_STEPS)
    out = np.minimum(out, np.where(prox < n_m, KAPPA, KAPPA_BONE) * np.maximum(depth, 0.0))
    return fi, pi, _saturated(out)


def face_pushes(binding: Any, poses: Poses, states: Any, anatomy: Any, x: np.ndarray,
                normals_at: np.ndarray, frames: tuple | None = None, prefilter: bool = True
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(frame [A], face pair [A], push [A])`` metres: the pushes the (proxy, face)
    pairs of the ellipsoids and spheres ask for, where they ask for any.  A face inside
    its proxy inflated by its room has its point nearest the proxy's centre (in the
    proxy's unit-sphere space, where the face is still a triangle) inside; that point
    moves out along the face's normal there (its corners' normals blended) to the
    inflated surface (closed form, :func:`_exit`), at most :data:`KAPPA` times its depth
    (``(1 - |q|) min(semi + room)``, exact for a sphere), saturating; its three corners
    take that push.  Only faces whose corners all lie within ``1 + `` their longest edge
    over the proxy's smallest semi-axis of its centre (unit-sphere space inflated by
    :data:`CLEARANCE_M`) can meet it, and only they are tested (``prefilter=False``:
    every face, for the tests)."""
    pr: EnclosureProxies = binding.info["_enclosure"]
    n_m = pr.n_muscle
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if not len(pr.face_proxy):
        return empty
    cen, rot, semi, known = frames or _proxy_frames(pr, poses, states, anatomy)
    live_c = known[pr.corner_proxy]
    yc = _local(pr, pr.corner_proxy, x[:, pr.corner_vertex], cen, rot, live_c)  # [F, C, 3]
    qc = yc * (1.0 / (semi + CLEARANCE_M))[:, pr.corner_proxy]
    r = np.sqrt(np.einsum("fci,fci->fc", qc, qc)).astype(np.float32)
    r[:, ~live_c] = np.inf
    fc = pr.face_corner
    # every point of a triangle lies within its longest edge of each corner, and the
    # proxy's unit-sphere space shrinks no length by less than its smallest semi-axis
    tri = np.asarray(x[:, binding.faces[pr.skin_faces]], dtype=np.float32)  # [F, S, 3, 3]
    edge = np.sqrt(np.max(np.stack([np.einsum("fsi,fsi->fs", d, d) for d in
                                    (tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 1],
                                     tri[:, :, 0] - tri[:, :, 2])]), axis=0))
    shrink = (1.0 / (semi.min(axis=2) + CLEARANCE_M)).astype(np.float32)    # [F, N]
    far = np.maximum(np.maximum(r[:, fc[:, 0]], r[:, fc[:, 1]]), r[:, fc[:, 2]])  # [F, Q]
    cand = far - edge[:, pr.face_skin] * shrink[:, pr.face_proxy] < 1.0
    if not prefilter:
        cand = np.isfinite(far)
    fi, qi = np.nonzero(cand)
    if not len(fi):
        return empty
    cone = pr.cone[np.minimum(pr.face_proxy[qi], max(n_m - 1, 0))] & (pr.face_proxy[qi] < n_m)
    if cone.any():
        ci = np.flatnonzero(cone)
        cone_out = _cone_face_pushes(pr, fi[ci], qi[ci], yc, semi, rot, normals_at)
        keep = ~cone
        fi, qi = fi[keep], qi[keep]
    else:
        cone_out = empty
    prox = pr.face_proxy[qi]
    # flat takes: several times faster than fancy indexing with two index arrays
    s = _take(semi, fi, prox) + pr.face_room[qi, None]                       # [A, 3]
    corners = _take(yc, fi[:, None], fc[qi]) / s[:, None, :]                 # [A, 3, 3]
    cp, bary = closest_to_origin(corners[:, 0], corners[:, 1], corners[:, 2])
    r2 = np.einsum("ai,ai->a", cp, cp)
    inside = r2 < 1.0
    fi, qi, prox, s, cp, bary, r2 = (fi[inside], qi[inside], prox[inside], s[inside],
                                     cp[inside], bary[inside], r2[inside])
    if not len(fi):
        return cone_out
    nv = np.einsum("ak,aki->ai", bary, np.asarray(normals_at[fi[:, None], pr.face_slot[qi]],
                                                  dtype=np.float64))
    nv /= np.maximum(np.linalg.norm(nv, axis=1), 1e-12)[:, None]
    mus = prox < n_m
    if rot is not None and mus.any():
        nv[mus] = np.einsum("aji,aj->ai", rot[fi[mus], prox[mus]], nv[mus])
    d = nv / s
    out = _exit(cp, d)
    # where the nearest point is inside the face, the face's plane (at ``|cp|`` from the
    # centre in unit-sphere space, its normal ``cp / |cp|``) must leave the sphere: moved
    # by ``t d`` it lies at ``|cp| + t d.cp / |cp|``; the ray's exit from ``cp`` alone
    # leaves a face tilted to ``d`` cutting the sphere
    h = np.sqrt(r2)
    dm = np.einsum("ai,ai->a", d, cp) / np.maximum(h, 1e-12)
    interior = (bary > 1e-6).all(axis=1) & (dm > 1e-9)
    out = np.where(interior, np.maximum(out, (1.0 - h) / np.where(interior, dm, 1.0)), out)
    depth = (1.0 - np.sqrt(r2)) * s.min(axis=1)
    out = np.minimum(out, np.where(prox < n_m, KAPPA, KAPPA_BONE) * depth)
    return (np.concatenate([fi, cone_out[0]]), np.concatenate([qi, cone_out[1]]),
            np.concatenate([_saturated(out), cone_out[2]]))


def _cone_face_pushes(pr: EnclosureProxies, fi: np.ndarray, qi: np.ndarray, yc: np.ndarray,
                      semi: np.ndarray, rot: np.ndarray | None, normals_at: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`face_pushes` for the candidate (cone, face) pairs ``(fi, qi)``: a face's
    :data:`FACE_SAMPLES` points (in the cone's frame, from its corners ``yc``) tested
    against the inflated cone, the push the largest of theirs (each along the normal
    blended at the sample, to the cone's surface by :func:`_cone_exit`, at most
    :data:`KAPPA` times its depth)."""
    prox = pr.face_proxy[qi]
    room = pr.face_room[qi]
    n_s = len(FACE_SAMPLES)
    pts = np.einsum("sk,aki->asi", FACE_SAMPLES, _take(yc, fi[:, None], pr.face_corner[qi]))
    sa = np.repeat(_take(semi, fi, prox), n_s, axis=0)
    ra = np.repeat(room, n_s)
    pts = pts.reshape(-1, 3)
    ones = np.ones(len(pts), dtype=bool)
    inside = _inside(pts, sa, ones, ra)
    k = np.flatnonzero(inside)
    out = np.zeros(len(pts))
    if len(k):
        a = k // n_s
        nv = np.einsum("ak,aki->ai", FACE_SAMPLES[k % n_s],
                       np.asarray(normals_at[fi[a, None], pr.face_slot[qi[a]]], dtype=np.float64))
        nv /= np.maximum(np.linalg.norm(nv, axis=1), 1e-12)[:, None]
        if rot is not None:
            nv = np.einsum("aji,aj->ai", rot[fi[a], prox[a]], nv)
        e = _cone_exit(pts[k], nv, sa[k], ra[k])
        depth = ra[k] - _inflation(pts[k], sa[k], ones[k], float(ra.max()) + 1e-3,
                                 DEPTH_STEPS)
        out[k] = np.minimum(e, KAPPA * np.maximum(depth, 0.0))
    push = out.reshape(-1, n_s).max(axis=1)
    hit = push > 0.0
    return fi[hit], qi[hit], _saturated(push[hit])


def enclosure_push(binding: Any, poses: Poses, states: Any, anatomy: Any, x: np.ndarray,
                   normals_at: np.ndarray) -> np.ndarray:
    """``[F, U]`` metres: how far each vertex of ``enclosure_proxies(binding).vertices``
    moves out along its normal: the largest push of its vertex pairs
    (:func:`pair_pushes`) and of the faces round it (:func:`face_pushes`)."""
    pr: EnclosureProxies = binding.info["_enclosure"]
    n_f, n_u = poses.n_frames, len(pr.vertices)
    frames = _proxy_frames(pr, poses, states, anatomy)
    push = np.zeros(n_f * n_u)
    fi, pi, val = pair_pushes(binding, poses, states, anatomy, x, normals_at, frames)
    np.maximum.at(push, fi * n_u + pr.pair_slot[pi], val)
    fi, qi, val = face_pushes(binding, poses, states, anatomy, x, normals_at, frames)
    np.maximum.at(push, (fi[:, None] * n_u + pr.face_slot[qi]).reshape(-1), np.repeat(val, 3))
    return push.reshape(n_f, n_u)


def _exit(q: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``[...]`` the smallest ``s >= 0`` with ``|q + s d| >= 1`` (0 where ``|q| >= 1``):
    the ray's exit from the unit sphere."""
    a = np.einsum("...i,...i->...", d, d)
    b = np.einsum("...i,...i->...", q, d)
    c = np.einsum("...i,...i->...", q, q) - 1.0
    disc = np.maximum(b * b - a * c, 0.0)
    s = (np.sqrt(disc) - b) / np.maximum(a, 1e-30)
    return np.where(c < 0.0, np.maximum(s, 0.0), 0.0)


def _cone_exit(y: np.ndarray, d: np.ndarray, semi: np.ndarray, room: np.ndarray
               ) -> np.ndarray:
    """``[...]`` the ray ``y + s d``'s exit (``s >= 0``, metres) from the cone of
    :func:`_inside` inflated by ``room`` (0 where ``y`` is outside it), by
    :data:`CONE_STEPS` bisections up to the cone's size (the cone is convex)."""
    cone = np.ones(y.shape[:-1], dtype=bool)
    inside = _inside(y, semi, cone, room)
    out = np.zeros(y.shape[:-1])
    if not inside.any():
        return out
    y, d, semi, room = y[inside], d[inside], semi[inside], room[inside]
    lo = np.zeros(len(y))
    hi = 2.0 * (semi.max(axis=1) + room) + 1e-3
    ones = np.ones(len(y), dtype=bool)
    for _ in range(CONE_STEPS):
        mid = 0.5 * (lo + hi)
        inn = _inside(y + mid[:, None] * d, semi, ones, room)
        lo = np.where(inn, mid, lo)
        hi = np.where(inn, hi, mid)
    out[inside] = hi
    return out


def spread_push(binding: Any, push: np.ndarray) -> np.ndarray:
    """``[F, U]`` the pushes ``push [F, U]`` of the proxies' vertices spread over their
    neighbours among them by :data:`SPREAD_RINGS` max-then-mean passes (never below
    what was asked), so a pushed patch meets the skin round it without a crease."""
    pr: EnclosureProxies = binding.info["_enclosure"]
    avg = binding.info.get("_enclosure_avg")
    if avg is None:
        from .fit import adjacency
        u = pr.vertices
        sub = adjacency(binding.faces, binding.n_vertices).tocsr()[u][:, u]
        # the mean over all one-ring neighbours, those outside the set counting as 0
        avg = sub.astype(np.float64).tocsr()
        binding.info["_enclosure_avg"] = avg
    d = np.ascontiguousarray(push.T)                                   # [U, F]
    p0 = d
    for _ in range(SPREAD_RINGS):
        d = np.maximum(p0, avg @ d)
    return d.T
