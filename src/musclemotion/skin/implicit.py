"""The joint correction of ``quality="high"``: Delta Mush (Mancewicz, Derksen, Rijpkema,
Wilson, DigiPro 2014) restricted to the joint regions, not (yet) the implicit skinning
of Vaillant et al. 2013 that the design proposes.

At bind: ``S`` = :data:`ITERATIONS` passes of one-ring averaging (the row-normalised
adjacency ``A``, vertices outside the region held), the smoothed bind mesh ``S(x_bind)``,
and each vertex's detail ``delta = x_bind - S(x_bind)`` in a tangent frame of the smoothed
mesh (its normal, the direction to its first neighbour made tangent, their cross).
Per frame: ``x = S(x) + frame(S(x)) @ delta`` on the region, so the LBS collapse and
creases are smoothed away while the rest shape's detail comes back.  The region:
vertices whose largest weight is below :data:`REGION_MAX_WEIGHT` and whose two largest
are a pair of :data:`LIMB_JOINTS` (elbow, wrist, shoulder, knee, hip, ankle; the hands
and face, which smoothing would flatten, stay out), grown by :data:`REGION_RINGS` rings,
blended in over its border.  Vectorised over vertices and
frames (sparse products on ``[V, F * 3]``)."""

from __future__ import annotations

import numpy as np

from ..kinematics.poses import Poses

ITERATIONS = 12
REGION_MAX_WEIGHT = 0.9
REGION_RINGS = 4
#: the limb joints corrected, as (parent bone, child bone) without the side letter
LIMB_JOINTS = (("humerus", "radius"), ("radius", "wrist"), ("clavicle", "humerus"),
               ("femur", "tibia"), ("hipjoint", "femur"), ("tibia", "foot"))


def _setup(binding):
    """The smoothing operator, region blend and bind deltas (cached on the binding)."""
    cached = binding.info.get("_delta_mush")
    if cached is not None:
        return cached
    from scipy import sparse

    from .fit import adjacency
    n_v = binding.n_vertices
    avg = adjacency(binding.faces, n_v)
    names = binding.joint_names
    pairs = {frozenset((f"{s}{a}", f"{s}{b}")) for s in "lr" for a, b in LIMB_JOINTS}
    top = np.argsort(-binding.weights, axis=1)[:, :2]
    j2 = np.take_along_axis(binding.joints.astype(np.int64), top, axis=1)
    at_joint = np.array([frozenset((names[a], names[b])) in pairs for a, b in j2])
    region = ((binding.weights.max(axis=1) < REGION_MAX_WEIGHT) & at_joint).astype(float)
    for _ in range(REGION_RINGS):
        region = np.maximum(region, (avg @ region > 0).astype(float))
    blend = region.copy()
    for _ in range(2):
        blend = avg @ blend
    blend = np.minimum(blend, region)
    keep = sparse.diags(1.0 - region)
    move = sparse.diags(region)
    step = (keep + move @ avg).tocsr()                      # outside the region: held
    nbr = _first_neighbour(binding.faces, n_v)
    x = binding.bind_vertices_m
    s = _smooth(step, x[None])
    frames = _frames(binding, s, nbr)[0]                    # [V, 3, 3] columns t, b, n
    delta = np.einsum("vji,vj->vi", frames, x - s[0])       # frame^T (x - S x)
    out = {"step": step, "blend": blend, "delta": delta, "nbr": nbr}
    binding.info["_delta_mush"] = out
    return out


def _first_neighbour(faces: np.ndarray, n_v: int) -> np.ndarray:
    """``[V]`` one neighbour of every vertex (the next vertex of its first face)."""
    f = np.asarray(faces, dtype=np.int64)
    nbr = np.full(n_v, -1)
    for k in range(3):
        free = nbr[f[:, k]] < 0
        nbr[f[free, k]] = f[free, (k + 1) % 3]
    return nbr


def _smooth(step, x: np.ndarray) -> np.ndarray:
    """``ITERATIONS`` smoothing passes of ``x [F, V, 3]``."""
    f, v = x.shape[:2]
    flat = np.ascontiguousarray(x.transpose(1, 0, 2)).reshape(v, f * 3)
    for _ in range(ITERATIONS):
        flat = step @ flat
    return flat.reshape(v, f, 3).transpose(1, 0, 2)


def _frames(binding, s: np.ndarray, nbr: np.ndarray) -> np.ndarray:
    """``[F, V, 3, 3]`` tangent frames (columns t, b, n) of the smoothed meshes ``s``."""
    from .deform import vertex_normals
    n = vertex_normals(binding, s)
    t = s[:, nbr] - s
    t -= np.einsum("fvi,fvi->fv", t, n)[..., None] * n
    t /= np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-12)
    b = np.cross(n, t)
    return np.stack([t, b, n], axis=-1)


def joint_correction(binding, poses: Poses, x: np.ndarray) -> np.ndarray:
    """``[F, V, 3]`` the skin ``x`` with the joint regions delta-mushed (module docstring)."""
    d = _setup(binding)
    s = _smooth(d["step"], x)
    fr = _frames(binding, s, d["nbr"])
    mushed = s + np.einsum("fvij,vj->fvi", fr, d["delta"])
    w = d["blend"][None, :, None]
    return (1.0 - w) * x + w * mushed
