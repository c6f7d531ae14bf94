"""Delta Mush in the joint regions (Mancewicz, Derksen, Rijpkema, Wilson, DigiPro 2014).

At bind, the skin is smoothed ``k`` times (:data:`ITERATIONS`) and each vertex keeps its
detail ``delta = x_bind - S(x_bind)`` in a tangent frame of the smoothed mesh (normal =
the smoothed mesh's area-weighted vertex normal; tangent = the edge to a fixed neighbour
projected off the normal).  Per frame, the LBS skin is smoothed the same way and the
rotated detail added back: ``x_dm = S(x) + [t b n] delta_local``.  The smoothing removes
the folds, pinches and sharp creases LBS makes where weights blend; the detail, carried by
the smoothed surface's own frame rather than by the blended (shrinking) LBS matrix, keeps
the shape and most of the volume (the candy wrapper at a twist).  No vertex moves further
than :data:`MAX_SHIFT_M`.

Only the joint regions change: with ``mask`` where the weights blend
(:func:`musclemotion.skin.implicit.blend_mask`), the skin is ``x + mask (x_dm - x)``.  Vertices
more than ``k`` rings outside the mask are pinned in the smoothing (their rows are the
identity), so the per-frame work runs on the region only: ``k`` sparse products over a
chunk of frames, one face-normal pass over the region's faces, no Python loop over
vertices or frames.  Smoothing step ``S = (1 - LAMBDA) I + LAMBDA A`` with ``A`` the
row-normalised one-ring average."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: smoothing iterations k and step lambda of ``S = (1 - lambda) I + lambda A``
ITERATIONS = 10
LAMBDA = 0.5
#: no vertex moves further than this (metres) in either smoothing: LBS of a skin whose
#: weights jump between far bones makes spikes (on the sample's pushed-out bind an edge
#: stretched 26x, to 0.62 m), and smoothing would spread them over the neighbourhood
MAX_SHIFT_M = 0.03


@dataclass(frozen=True)
class MushSetup:
    """What the per-frame Delta Mush needs, computed once per binding.

    Attributes:
        rows: ``[R]`` vertices whose smoothed position can differ from their own (the
            region and ``ITERATIONS`` rings round it).
        cols: ``[C]`` those and their one-ring (the columns the smoothing reads).
        step: sparse ``[R, C]`` one smoothing step restricted to ``rows``.
        rows_in_cols: ``[R]`` position of each row vertex in ``cols``.
        active: ``[A]`` vertices with a nonzero mask (a subset of ``rows``).
        active_in_rows: ``[A]`` their position in ``rows``.
        mask: ``[A]`` the mask of the active vertices, in (0, 1].
        neighbour_in_rows: ``[A]`` the neighbour that gives each active vertex's
            tangent, as a position in ``rows``.
        faces: ``[T, 3]`` the faces touching an active vertex, as positions in ``rows``.
        incidence: sparse ``[A, T]`` active vertex x those faces.
        delta_local: ``[A, 3]`` bind detail in the (t, b, n) frame, metres.
    """

    rows: np.ndarray
    cols: np.ndarray
    step: object
    rows_in_cols: np.ndarray
    active: np.ndarray
    active_in_rows: np.ndarray
    mask: np.ndarray
    neighbour_in_rows: np.ndarray
    faces: np.ndarray
    incidence: object
    delta_local: np.ndarray


def _frames(p: np.ndarray, q: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``[..., 3, 3]`` columns (t, b, n) from points ``p``, neighbours ``q``, normals ``n``."""
    e = q - p
    t = e - np.einsum("...i,...i->...", e, n)[..., None] * n
    t /= np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-30)
    return np.stack([t, np.cross(n, t), n], axis=-1)


def _normals(s: MushSetup, x: np.ndarray) -> np.ndarray:
    """``[F, A, 3]`` unit normals at the active vertices of ``x [F, R, 3]`` (row space)."""
    p0, p1, p2 = (x[:, s.faces[:, k]] for k in range(3))
    fn = np.cross(p1 - p0, p2 - p0)                                    # [F, T, 3]
    f, t = fn.shape[:2]
    n = (s.incidence @ fn.transpose(1, 0, 2).reshape(t, -1)).reshape(-1, f, 3)
    n = n.transpose(1, 0, 2)
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-30)


def _smooth(s: MushSetup, x: np.ndarray) -> np.ndarray:
    """``[F, R, 3]`` the rows of ``S^k x`` for ``x [F, V, 3]`` (pinned outside ``rows``)."""
    f = x.shape[0]
    full = np.ascontiguousarray(x[:, s.cols].transpose(1, 0, 2)).reshape(len(s.cols), -1)
    for _ in range(ITERATIONS):
        full[s.rows_in_cols] = s.step @ full
    return full[s.rows_in_cols].reshape(len(s.rows), f, 3).transpose(1, 0, 2)


def setup(binding) -> MushSetup | None:
    """The :class:`MushSetup` of ``binding`` (cached on its info dict); ``None`` when no
    vertex blends."""
    from scipy import sparse

    from .fit import adjacency
    from .implicit import blend_mask
    if "_mush" in binding.info:
        return binding.info["_mush"]
    n_v = binding.n_vertices
    mask = blend_mask(binding)
    active = np.flatnonzero(mask > 1e-6)
    if len(active) == 0:
        binding.info["_mush"] = None
        return None
    a = adjacency(binding.faces, n_v).tocsr()
    reach = np.zeros(n_v, dtype=bool)
    reach[active] = True
    for _ in range(ITERATIONS):
        reach |= (a @ reach.astype(float)) > 0
    rows = np.flatnonzero(reach)
    cols_mask = reach | ((a @ reach.astype(float)) > 0)
    cols = np.flatnonzero(cols_mask)
    pos = np.full(n_v, -1, dtype=np.int64)
    pos[cols] = np.arange(len(cols))
    ident = sparse.eye(n_v, format="csr")
    step = ((1.0 - LAMBDA) * ident + LAMBDA * a)[rows][:, cols].tocsr()
    rpos = np.full(n_v, -1, dtype=np.int64)
    rpos[rows] = np.arange(len(rows))
    # the tangent neighbour: the first one-ring neighbour of each active vertex
    nb = a[active].tocsr()
    neighbour = nb.indices[nb.indptr[:-1]]
    f = binding.faces.astype(np.int64)
    is_active = np.zeros(n_v, dtype=bool)
    is_active[active] = True
    fsel = np.flatnonzero(is_active[f].any(axis=1))
    faces_r = rpos[f[fsel]]
    apos = np.full(n_v, -1, dtype=np.int64)
    apos[active] = np.arange(len(active))
    corner = f[fsel].reshape(-1)
    keep = apos[corner] >= 0
    inc = sparse.csr_matrix((np.ones(int(keep.sum())),
                             (apos[corner][keep], np.repeat(np.arange(len(fsel)), 3)[keep])),
                            shape=(len(active), len(fsel)))
    s = MushSetup(rows=rows, cols=cols, step=step, rows_in_cols=pos[rows], active=active,
                  active_in_rows=rpos[active], mask=mask[active],
                  neighbour_in_rows=rpos[neighbour], faces=faces_r, incidence=inc,
                  delta_local=np.zeros((len(active), 3)))
    x = binding.bind_vertices_m[None]
    sm = _smooth(s, x)
    fr = _frames(sm[:, s.active_in_rows], sm[:, s.neighbour_in_rows], _normals(s, sm))[0]
    delta = binding.bind_vertices_m[active] - sm[0, s.active_in_rows]
    s = MushSetup(**{**s.__dict__, "delta_local": np.einsum("aji,aj->ai", fr, delta)})
    binding.info["_mush"] = s
    return s


def delta_mush(binding, x: np.ndarray) -> np.ndarray:
    """``[F, V, 3]`` the skin ``x [F, V, 3]`` with its joint regions Delta-Mushed."""
    s = setup(binding)
    out = np.array(x, dtype=float)
    if s is None:
        return out
    sm = _smooth(s, out)
    fr = _frames(sm[:, s.active_in_rows], sm[:, s.neighbour_in_rows], _normals(s, sm))
    dm = sm[:, s.active_in_rows] + np.einsum("faij,aj->fai", fr, s.delta_local)
    xa = out[:, s.active]
    out[:, s.active] = xa + _bounded(s.mask[:, None] * (dm - xa))
    return out


def _bounded(d: np.ndarray) -> np.ndarray:
    """``d [..., 3]`` with every vector no longer than :data:`MAX_SHIFT_M`."""
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    return d * np.minimum(1.0, MAX_SHIFT_M / np.maximum(n, 1e-30))


#: crease smoothing: an edge is flagged when its dihedral angle exceeds its bind angle by
#: this much (degrees), the flags spread over CREASE_RINGS one-ring averages, then
#: CREASE_PASSES Laplacian steps of size LAMBDA weighted by them
CREASE_DEG = 10.0
CREASE_RINGS = 2
CREASE_PASSES = 6


def _crease_setup(binding) -> tuple[np.ndarray, np.ndarray, object]:
    """Edge face pairs ``[E, 2]``, the cosine of each edge's bind dihedral angle plus
    :data:`CREASE_DEG` (-1 past 180 deg), the one-ring average."""
    cached = binding.info.get("_creases")
    if cached is None:
        from .fit import adjacency
        from .measures import dihedral_deg, edge_faces
        pairs = edge_faces(binding.faces)
        d0 = dihedral_deg(binding.bind_vertices_m, binding.faces, pairs) + CREASE_DEG
        cached = (pairs, np.where(d0 < 180.0, np.cos(np.radians(np.minimum(d0, 180.0))),
                                  -1.0),
                  adjacency(binding.faces, binding.n_vertices).tocsr())
        binding.info["_creases"] = cached
    return cached


def smooth_creases(binding, x: np.ndarray) -> np.ndarray:
    """``[F, V, 3]`` the skin ``x`` with its new creases smoothed (the final pass of
    Vaillant et al. 2013, with the flags taken from the dihedral angles): per frame, the
    corners of the faces of every edge whose dihedral angle exceeds its bind angle by
    :data:`CREASE_DEG` are flagged, the flags spread by :data:`CREASE_RINGS` one-ring
    averages (weights ``mu`` in [0, 1]), then ``x <- x + LAMBDA mu (A x - x)``
    :data:`CREASE_PASSES` times (``A`` the one-ring average); no vertex moves further
    than :data:`MAX_SHIFT_M`."""
    from .implicit import face_cross
    pairs, cos_limit, a = _crease_setup(binding)
    faces = binding.faces
    out = np.array(x, dtype=float)
    n_f, n_v = out.shape[:2]
    n = face_cross(out.astype(np.float32), faces)[1]
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-30)
    cos = np.einsum("fei,fei->fe", n[:, pairs[:, 0]], n[:, pairs[:, 1]])
    flagged = cos < cos_limit                                                 # [F, E]
    mu = np.zeros((n_v, n_f))
    for k in range(2):
        corners = faces[pairs[:, k]]                                          # [E, 3]
        for c in range(3):
            np.maximum.at(mu, (np.broadcast_to(corners[:, c], flagged.shape)[flagged],
                               np.nonzero(flagged)[0]), 1.0)
    for _ in range(CREASE_RINGS):
        mu = np.maximum(mu, a @ mu)
    if not mu.any():
        return out
    w = (LAMBDA * mu)[..., None]                                              # [V, F, 1]
    p = np.ascontiguousarray(out.transpose(1, 0, 2))                         # [V, F, 3]
    p0 = p.copy()
    for _ in range(CREASE_PASSES):
        avg = (a @ p.reshape(n_v, -1)).reshape(p.shape)
        p += w * (avg - p)
    return (p0 + _bounded(p - p0)).transpose(1, 0, 2)
