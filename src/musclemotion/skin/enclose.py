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
takes the skin vertices of its own part of the body (:func:`~musclemotion.skin.fit.
reach_mask`) within :data:`NEAR_M` of it, and each (proxy, vertex) pair its room: the
inflation ``delta`` of the proxy's semi-axes that puts the bind vertex on its surface,
capped at :data:`CLEARANCE_M` (so the bind skin is never moved).  Per frame a vertex
inside its proxy inflated by its room moves out along its normal to the inflated surface
(closed form: the ray's exit from an ellipsoid), the largest push of its proxies; the
push is continuous in the pose (zero on the surface), so nothing pops.  Vectorised over
pairs and frames.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..kinematics.poses import Poses

#: what the push leaves between a proxy's surface and the skin's vertices (metres)
CLEARANCE_M = 0.002
#: a proxy pushes the skin vertices of its part within this distance of it at bind
NEAR_M = 0.08
#: bone spheres push only the skin vertices this near them at bind
NEAR_BONE_M = 0.03
#: a proxy pushes skin with at least this weight on its own part (its home joint's group)
OWN_WEIGHT = 0.05
#: a vertex keeps its this many nearest spheres of each bone (at bind)
SPHERE_RANK = 4
#: bone meshes are covered by one sphere per cube of this side of their vertices
BONE_VOXEL_M = 0.02
#: a pair pushes at most this many times the vertex's depth in its proxy
KAPPA = 2.0
#: pushes saturate smoothly at this length, ``L tanh(s / L)``
PUSH_SATURATION_M = 0.025
#: max-then-mean passes that spread a frame's pushes over the skin
SPREAD_RINGS = 2
#: bisection steps of a ray's exit from a cone
CONE_STEPS = 18


@dataclass(frozen=True)
class EnclosureProxies:
    """The proxies of one binding and their (proxy, vertex) pairs (module docstring).

    Muscle proxies ``M``: ``row_keys [M]`` the muscle rows ``(side, muscle, segment)``,
    ``cone [M]`` whether each is a cone.  Bone spheres ``B``: ``sphere_source [B]`` into
    ``sources`` (an anatomical bone key ``(side, bone)``, ``source_is_anatomy``, or
    ``("", joint name)`` of a mocap bone), ``sphere_local [B, 3]`` the centre in that
    frame (metres), ``sphere_radius [B]``.  Pairs ``P`` sorted by vertex: ``pair_proxy
    [P]`` (muscle proxies first, then spheres), ``pair_vertex [P]``, ``pair_room [P]``
    metres; ``vertices [U]`` the vertices of the pairs (sorted), ``starts [U]`` each
    one's first pair, ``pair_slot [P]`` each pair's vertex in ``vertices``."""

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
    starts: np.ndarray
    pair_slot: np.ndarray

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


def _inflation(y: np.ndarray, semi: np.ndarray, cone: np.ndarray, hi: float) -> np.ndarray:
    """``[P]`` the inflation ``delta`` of the proxies (:func:`_inside`) that puts the
    points ``y [P, 3]`` (in their frames) on their surfaces, by bisection in
    ``(-0.9 min semi, hi]`` (``hi`` where the point is farther)."""
    lo = -0.9 * semi.min(axis=1)
    up = np.full(len(y), hi)
    for _ in range(40):
        mid = 0.5 * (lo + up)
        inside = _inside(y, semi, cone, mid)
        up = np.where(inside, mid, up)
        lo = np.where(inside, lo, mid)
    return 0.5 * (lo + up)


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
        vertices=np.zeros(0, np.int64), starts=np.zeros(0, np.int64),
        pair_slot=np.zeros(0, np.int64))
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
    # a proxy pushes only skin that rides its own part (at least OWN_WEIGHT on it): the
    # upper arm's brachialis never pushes the forearm's skin in a bent elbow's crease
    gw = group_weights(binding.joints, binding.weights, group)                # [V, J]
    keep &= gw[v_idx, group[home[p_idx]]] >= OWN_WEIGHT
    p_idx, v_idx = p_idx[keep], v_idx[keep]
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
    order = np.lexsort((p_idx, v_idx))
    p_idx, v_idx, delta = p_idx[order], v_idx[order], delta[order]
    room = np.minimum(delta, CLEARANCE_M)
    uniq, first, slot = np.unique(v_idx, return_index=True, return_inverse=True)
    return replace(proxies, pair_proxy=p_idx, pair_vertex=v_idx, pair_room=room,
                   vertices=uniq, starts=first, pair_slot=slot.reshape(-1))


def pair_pushes(binding: Any, poses: Poses, states: Any, anatomy: Any, x: np.ndarray,
                normals_at: np.ndarray) -> np.ndarray:
    """``[F, P]`` metres: the push each (proxy, vertex) pair asks for (module docstring)
    along the normals ``normals_at [F, U, 3]`` (unit, at ``vertices``) of the skin
    ``x [F, V, 3]``; ``poses`` in metres, ``states`` their muscle states (a proxy whose
    row they lack asks nothing), ``anatomy`` their
    :class:`~musclemotion.anatomy.AnatomyPoses`."""
    pr: EnclosureProxies = binding.info["_enclosure"]
    n_f, n_m = poses.n_frames, pr.n_muscle
    n_p = len(pr.pair_proxy)
    push = np.zeros((n_f, n_p))
    cen = np.zeros((n_f, n_m + len(pr.sphere_radius), 3))
    semi = np.zeros_like(cen)
    rot = None
    known = np.ones(n_m + len(pr.sphere_radius), dtype=bool)
    is_cone = np.concatenate([pr.cone, np.zeros(len(pr.sphere_radius), dtype=bool)])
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
    live = known[pr.pair_proxy]
    xv = np.asarray(x[:, pr.pair_vertex], dtype=np.float64)               # [F, P, 3]
    y = xv - cen[:, pr.pair_proxy]
    is_m = pr.pair_proxy < n_m
    if rot is not None:
        m = np.flatnonzero(is_m & live)
        y[:, m] = np.einsum("fpji,fpj->fpi", rot[:, pr.pair_proxy[m]], y[:, m])
    room = np.broadcast_to(pr.pair_room, (n_f, n_p))
    inside = _inside(y, semi[:, pr.pair_proxy], is_cone[pr.pair_proxy], room) & live
    fi, pi = np.nonzero(inside)
    if not len(fi):
        return push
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
    depth = ra - _inflation(ya, sa, ca, float(ra.max()) + 1e-3)
    out = np.minimum(out, KAPPA * np.maximum(depth, 0.0))
    # saturating smoothly at PUSH_SATURATION_M (a proxy sliding fast into the skin
    # sideways, as the chest cones into the armpit, asked for up to 90 mm in 5 frames)
    push[fi, pi] = PUSH_SATURATION_M * np.tanh(out / PUSH_SATURATION_M)
    return push


def enclosure_push(binding: Any, poses: Poses, states: Any, anatomy: Any, x: np.ndarray,
                   normals_at: np.ndarray) -> np.ndarray:
    """``[F, U]`` metres: how far each vertex of ``enclosure_proxies(binding).vertices``
    moves out along its normal: the largest push of its pairs (:func:`pair_pushes`)."""
    pr: EnclosureProxies = binding.info["_enclosure"]
    return np.maximum.reduceat(pair_pushes(binding, poses, states, anatomy, x, normals_at),
                               pr.starts, axis=1)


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
