"""Folded faces at the elbows and knees smoothed out (both qualities; measure 6).

A bending elbow or knee folds its inner skin into a crease, and LBS, the muscle
correction and the contact push turn some of the crease's faces over: their normals
point against the way their bones carry them (at elbow 130 deg on the sample, 6 + 45
faces with quality "fast", 3 + 16 with "high", inverted against the rest frame's
normals carried by the dominant bone).  This step smooths them out: in the contact
zone of each elbow and knee (the skin within reach of the joint centre,
:func:`musclemotion.skin.contact._setup`), each face's normal ``n`` is compared with its
bind normal turned by the sum of its corners' blended skinning rotations (``n_ref``,
unit); a face weighs in with ``s = smoothstep((hi - n . n_ref) / (hi - lo))``
(:data:`UNTANGLE_COS` ``(lo, hi)``: 0 for a face turned less than about 80 deg from
where its bones carry it, 1 for one turned past about 100 deg), a vertex with the sum of
its faces' weights (at most 1), spread by :data:`UNTANGLE_RINGS` steps
``w <- max(w, A w)`` (``A`` the uniform one-ring mean), and
:data:`UNTANGLE_ITERS` damped Jacobi steps ``x <- x + mu w (A x - x)`` (``mu``
:data:`UNTANGLE_MU`) move the zone's vertices towards their one-ring means, the weights
taken afresh at every step.  The weights are continuous in the pose (no switching), so
nothing pops; where no face is turned, nothing moves.  It runs before the volume step
(fast) or before the last volume steps (high), which give back the volume it takes.

Measured at the test poses (the sample, CACHE_VERSION 17 bind): fast, inverted at elbow
130 6 / 45 -> 4 / 26 (outside / inside contact), new sharp edges elbow 137 -> 80, knee
81 -> 55; high 3 / 16 -> 3 / 9, its sharp edges within one of before.  The steps are
small and many: in the sample the straightened elbows' outer skin, folded by LBS (the
bind's elbows are bent 47 deg), is smoothed by up to 19 mm, and 20 steps of 0.5 made
fast's largest second difference 1.71x plain LBS's (1.00x without the step), 24 of 0.35
1.19x, at about the same figures above; the weights held from the first step instead
of taken afresh, 4.4x (the smoothing goes on where the faces have already come
back).  Vectorised over the zone's vertices and frames (the
loops run over chunks of frames, the steps and the spreading rings)."""

from __future__ import annotations

import numpy as np

from ..kinematics.poses import Poses

#: damped Jacobi steps (0: off), their damping, the spreading rings of the weights and
#: the cosine of a face's turn from its carried bind normal where its weight is 1 and 0
UNTANGLE_ITERS = 24
UNTANGLE_MU = 0.35
UNTANGLE_RINGS = 3
UNTANGLE_COS = (-0.2, 0.2)


def _setup(binding) -> tuple | None:
    """``(verts [Z], ring [R], at [Z], corners [T_z, 3], inc, a_ring, a_zone, n0, w_face)``
    cached on the binding, or ``None`` without contact joints: the contact zones' vertices
    (sorted), the sorted union of them, their one ring and their faces' corners, their
    positions in it, the zone faces' corners as positions in the ring, the sparse
    ``[Z, T_z]`` incidence of the zone vertices on those faces, the one-ring mean rows of
    the zone vertices over the ring (``[Z, R]``) and over the zone (``[Z, Z]``), the
    faces' unit bind normals ``[T_z, 3]`` and the sum of their corners' skinning weights
    (sparse ``[T_z, J]``)."""
    if "_untangle" in binding.info:
        return binding.info["_untangle"]
    from scipy import sparse

    from .contact import _setup as contact_setup
    from .deform import _weight_matrix
    from .fit import adjacency
    from .measures import face_normals
    contacts = contact_setup(binding)
    out = None
    if contacts:
        verts = np.unique(np.concatenate([c.verts for c in contacts]))
        f = binding.faces.astype(np.int64)
        zone = np.zeros(binding.n_vertices, dtype=bool)
        zone[verts] = True
        fz = np.flatnonzero(zone[f].any(axis=1))
        a = adjacency(f, binding.n_vertices).tocsr()
        av = a[verts]
        ring = np.unique(np.concatenate([verts, av.indices, f[fz].reshape(-1)]))
        at = np.searchsorted(ring, verts)
        corners = np.searchsorted(ring, f[fz])
        local = np.full(binding.n_vertices, -1)
        local[verts] = np.arange(len(verts))
        rows = local[f[fz]].reshape(-1)
        cols = np.repeat(np.arange(len(fz)), 3)
        keep = rows >= 0
        inc = sparse.csr_matrix((np.ones(int(keep.sum()), dtype=np.float32),
                                 (rows[keep], cols[keep])), shape=(len(verts), len(fz)))
        w = _weight_matrix(binding)
        w_face = (w[f[fz, 0]] + w[f[fz, 1]] + w[f[fz, 2]]).tocsr()
        out = (verts, ring, at, corners, inc, av[:, ring].astype(np.float32).tocsr(),
               av[:, verts].astype(np.float32).tocsr(),
               face_normals(binding.bind_vertices_m, f[fz]), w_face)
    binding.info["_untangle"] = out
    return out


def _reference_normals(binding, poses: Poses, n0: np.ndarray, w_face) -> np.ndarray:
    """``[T_z, F, 3]`` float32 unit: the bind normals ``n0 [T_z, 3]`` turned by the sum of
    the faces' corners' blended skinning rotations (``w_face`` their summed weights)."""
    m = binding.skinning_matrices(poses)[..., :3]                         # [F, J, 3, 3]
    n_f, n_j = m.shape[:2]
    flat = np.ascontiguousarray(m.transpose(1, 0, 2, 3)).reshape(n_j, -1)
    rot = (w_face @ flat).reshape(len(n0), n_f, 3, 3)
    t = np.einsum("tfij,tj->tfi", rot, n0)
    t /= np.maximum(np.sqrt(np.einsum("tfi,tfi->tf", t, t)), 1e-12)[..., None]
    return t.astype(np.float32)


def untangle_folds(binding, poses: Poses, x: np.ndarray, *, iters: int | None = None,
                   chunk: int = 32) -> np.ndarray:
    """``x [F, V, 3]`` (metres, float32 or float64) with the turned-over faces of the
    elbows' and knees' contact zones smoothed out in place (module docstring); returns
    ``x``.  ``iters`` defaults to :data:`UNTANGLE_ITERS`.  In chunks of ``chunk`` frames,
    vertex-major, in the dtype of ``x``."""
    from .deform import _cross
    iters = UNTANGLE_ITERS if iters is None else iters
    st = _setup(binding) if iters > 0 else None
    if st is None:
        return x
    verts, ring, at, corners, inc, a_ring, a_zone, n0, w_face = st
    poses = poses.in_metres()
    lo, hi = UNTANGLE_COS
    c0, c1, c2 = (np.ascontiguousarray(corners[:, k]) for k in range(3))
    n_r, n_z = len(ring), len(verts)
    for a in range(0, x.shape[0], chunk):
        sl = slice(a, a + chunk)
        ref = _reference_normals(binding, poses.select(sl), n0, w_face)    # [T_z, f, 3]
        frames = np.arange(a, a + ref.shape[1])
        xr = np.ascontiguousarray(x[sl][:, ring].transpose(1, 0, 2))       # [R, f, 3]
        for step in range(iters):
            p0 = xr[c0]
            n = _cross(xr[c1] - p0, xr[c2] - p0)                            # [T_z, f, 3]
            length = np.sqrt(np.einsum("tfi,tfi->tf", n, n))
            cos = np.einsum("tfi,tfi->tf", n, ref) / np.maximum(length, 1e-30)
            s = np.clip((hi - cos) / (hi - lo), 0.0, 1.0)
            w = np.minimum(inc @ (s * s * (3.0 - 2.0 * s)), 1.0)            # [Z, f]
            if step == 0:          # the frames with a turned face alone go on
                live = w.any(axis=0)
                if not live.any():
                    break
                if not live.all():
                    frames, ref, w = frames[live], ref[:, live], w[:, live]
                    xr = np.ascontiguousarray(xr[:, live])
            f = len(frames)
            for _ in range(UNTANGLE_RINGS):
                w = np.maximum(w, a_zone @ w)
            mean = (a_ring @ xr.reshape(n_r, -1)).reshape(n_z, f, 3)
            cur = xr[at]
            xr[at] = cur + (UNTANGLE_MU * w)[..., None].astype(xr.dtype) * (mean - cur)
        else:
            x[frames[:, None], verts[None]] = xr[at].transpose(1, 0, 2)
    return x
