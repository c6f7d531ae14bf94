"""Quality "fast"'s crease relaxation, off by default (:data:`FAST_RELAX_ITERS`, which
says why): before its closed-form volume step
(:func:`musclemotion.skin.implicit.fast_volume_correction`), the skin where its weights
blend takes a few damped Jacobi steps towards the bind skin's Laplacian coordinates'
normal part turned by each vertex's blended bone rotation, the relaxation quality
"high" starts with (:func:`musclemotion.skin.implicit.relax_to_rest_laplacians`: the
equation of Laplacian surface editing, Sorkine et al. 2004, with the rotations taken
from the skinning), here in float32, on the blended vertices and their one ring only,
in chunks of frames, and keeping the muscle correction's low frequencies.

Why: LBS and the muscle correction fold a bending joint's skin into creases, and the
volume step, which moves the joint regions along their raw vertex normals, sharpens
them: at the test poses (elbow 130, shoulder abduction 100, knee 120, wrist twist
90 deg) measure 8's new sharp edges went from 65/33/62/96 under plain LBS to
120/37/72/96 with the muscle correction and 137/41/75/115 after the volume step.  The
relaxation takes the creases' high frequencies out first, so the volume step moves a
smoother skin along smoother normals (and restores the region volume the relaxation
loses, the knee's most).

The muscle correction is kept where the weights do not blend, and its low frequencies
where they do: relaxed towards the rest Laplacians alone, the bulge over a contracting
biceps flattened (measure 9's ratio 0.81 -> 0.57 with 8 steps).  So the target adds the
Laplacian of that correction ``u`` with its rough part taken out where the weights
blend, ``L(u - m (u - S^p u))`` (``m`` the blend mask, ``S`` the one-ring mean, ``p``
:data:`DETAIL_PASSES`): the relaxation's fixed point relaxes the skin less that field
and adds it back.  What it takes out is the correction's rough part in the blended
skin, the folds it pushes along LBS's folded normals into a crease (all of it, ``u``
kept whole: 127 new sharp edges at elbow 130 instead of 53; uniformly low-passed, the
biceps' ratio fell to 0.69 at 4 passes, 0.63 at 8).  Vectorised over vertices and
frames (the loops run over chunks of frames and the steps)."""

from __future__ import annotations

import numpy as np

from ..kinematics.poses import Poses

#: damped Jacobi steps of quality "fast"'s relaxation (0: none, the default).  At 8 the
#: test poses' new sharp edges went 137/41/75/115 -> 74/17/69/37 and the elbow's inverted
#: triangles 6 outside / 47 inside contact -> 7 / 28, the biceps bulge ratio 0.81 -> 0.94
#: and the sample's worst enclosure frame 98.97% / 14.6 mm -> 99.35% / 12.3 mm, for about
#: 1.1 ms a frame (3.7 -> 4.8 ms at load 15-20); but the triceps half of measure 9 failed:
#: the skin over its peak, where the weights blend fully, moved in 0.28 mm against the
#: 1.59 mm asked (4.05 without), so it is off until that is solved
FAST_RELAX_ITERS = 0
#: one-ring means that low-pass the muscle correction the relaxation keeps where the
#: weights blend
DETAIL_PASSES = 4


def _fast_relax_setup(binding) -> tuple:
    """``(verts [U], ring [R], at [U], a_ring, d_rest [U, 3], mu [U, 1], keep)``
    cached on the binding: the relaxed vertices
    (:func:`musclemotion.skin.implicit._rest_laplacians`), the sorted union of them and
    their one ring, their positions in it, the one-ring mean rows of the relaxed
    vertices over the ring (sparse float32 ``[U, R]``), their rest Laplacians' normal
    part (m), their step weights, their skinning weights (sparse ``[U, J]``), and
    ``keep = ((I - A)(I - M (I - A^p)))[verts]`` (sparse CSC ``[U, V]``, ``M`` the blend
    mask on the diagonal, ``p``
    :data:`DETAIL_PASSES`): the Laplacian at the relaxed vertices of a field with its
    rough part taken out where the weights blend."""
    cached = binding.info.get("_fast_relax")
    if cached is not None and cached[-1] == DETAIL_PASSES:
        return cached[:-1]
    from scipy import sparse

    from .implicit import _rest_laplacians, blend_mask
    a, d0, verts, mu = _rest_laplacians(binding)
    av = a[verts].tocsr()
    ring = np.unique(np.concatenate([verts, av.indices]))
    at = np.searchsorted(ring, verts)
    eye = sparse.identity(binding.n_vertices, format="csr")
    low = eye
    for _ in range(DETAIL_PASSES):
        low = low @ a
    keep = (eye[verts] - av) @ (eye - sparse.diags(blend_mask(binding)) @ (eye - low))
    from .deform import _weight_matrix
    out = (verts, ring, at, av[:, ring].astype(np.float32).tocsr(),
           np.ascontiguousarray(d0[verts], dtype=np.float32), mu.astype(np.float32)[:, None],
           _weight_matrix(binding)[verts].astype(np.float32).tocsr(),
           keep.astype(np.float32).tocsc())
    binding.info["_fast_relax"] = out + (DETAIL_PASSES,)
    return out


def _blended_target(binding, poses: Poses, w, d0: np.ndarray) -> np.ndarray:
    """``[U, F, 3]`` float32: the vectors ``d0 [U, 3]`` turned by the linear blend of each
    vertex's bones' skinning rotations (``w`` its weights, sparse ``[U, J]``) and scaled
    back to their own length.  Quality "high" blends the rotations as quaternions
    (:func:`musclemotion.skin.implicit._blended_rotate`); the linear blend differs from it
    only where the bones' rotations differ much, in a vector a few millimetres long, and
    is one sparse product (that took 80% of this relaxation's time)."""
    m = binding.skinning_matrices(poses)[..., :3]                         # [F, J, 3, 3]
    n_f, n_j = m.shape[:2]
    flat = np.ascontiguousarray(m.transpose(1, 0, 2, 3), dtype=np.float32).reshape(n_j, -1)
    rot = (w @ flat).reshape(len(d0), n_f, 3, 3)
    t = np.einsum("ufij,uj->ufi", rot, d0)
    length = np.sqrt(np.einsum("ufi,ufi->uf", t, t))
    t *= (np.sqrt(np.einsum("ui,ui->u", d0, d0))[:, None] / np.maximum(length, 1e-12))[..., None]
    return t


def fast_relaxation(binding, poses: Poses, x: np.ndarray, *,
                    x_lbs: np.ndarray | None = None, detail: np.ndarray | None = None,
                    iters: int | None = None, chunk: int = 32) -> np.ndarray:
    """``x [F, V, 3]`` (float32, metres) relaxed in place where the skin's weights blend
    (module docstring); returns ``x``.

    ``iters`` (default :data:`FAST_RELAX_ITERS`) damped Jacobi steps
    ``x <- x + mu (A x + R delta0 + L u' - x)`` over the blended vertices, their
    one ring held: ``A`` the uniform one-ring mean, ``L = I - A``, ``delta0`` the bind
    skin's Laplacian coordinates' normal part, ``R`` each vertex's blended rotation,
    ``mu`` :data:`musclemotion.skin.implicit.RELAX_MU` times the blend mask ``m``, and
    ``u`` the correction ``x - x_lbs`` at the vertices ``detail [W]`` (the muscle
    correction's; zero elsewhere, and everywhere without ``x_lbs``), taken as
    ``u - m (u - S^p u)`` (``S`` the one-ring mean, ``p`` :data:`DETAIL_PASSES`).  In
    chunks of ``chunk`` frames, vertex-major."""
    iters = FAST_RELAX_ITERS if iters is None else iters
    if iters <= 0:
        return x
    verts, ring, at, a_ring, d0, mu, w, keep = _fast_relax_setup(binding)
    if not len(verts):
        return x
    poses = poses.in_metres()
    n_u, n_r = len(verts), len(ring)
    with_detail = x_lbs is not None and detail is not None and len(detail) > 0
    if with_detail:
        keep = keep[:, detail].tocsr()                                       # [U, W]
    for a in range(0, x.shape[0], chunk):
        sl = slice(a, a + chunk)
        target = _blended_target(binding, poses.select(sl), w, d0)           # [U, f, 3]
        f = target.shape[1]
        target = target.reshape(n_u, -1)
        if with_detail:
            u = x[sl][:, detail] - x_lbs[sl][:, detail]                       # [f, W, 3]
            target += keep @ np.ascontiguousarray(
                u.transpose(1, 0, 2), dtype=np.float32).reshape(len(detail), -1)
        xr = np.ascontiguousarray(x[sl][:, ring].transpose(1, 0, 2)).reshape(n_r, -1)
        cur = xr[at]
        for _ in range(iters):
            cur += mu * (a_ring @ xr + target - cur)
            xr[at] = cur
        x[sl, verts] = cur.reshape(n_u, f, 3).transpose(1, 0, 2)
    return x
