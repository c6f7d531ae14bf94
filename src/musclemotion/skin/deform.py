"""The skin in every frame: LBS, then the muscle-driven correction, then the joint
regions' and the body's volume restored (quality ``"fast"``: closed-form steps alone;
``"high"``: with relaxations), then normals.  Vectorised
over vertices and
over chunks of frames (the only loops run over frame chunks, the four influences and the
projection iterations).

LBS is exactly what glTF plays::

    x_lbs = sum_k w_k * G_jk(t) @ inverse_bind_jk @ x_bind,   G_j(t) = [R_j(t) | p_j(t)]

with ``R_j = poses.rotations[:, j]`` and ``p_j = poses.starts[:, j]`` in metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..errors import MusclemotionError
from ..kinematics.poses import Poses
from .bind import SkinBinding

QUALITIES = ("fast", "high")
#: frames per chunk of the batched products (bounds the temporary memory)
_CHUNK = 64


@dataclass(frozen=True)
class SkinFrames:
    """The posed skin in every frame.

    Attributes:
        vertices_m: ``[F, V, 3]`` float32 world metres, the final skin.
        lbs_vertices_m: ``[F, V, 3]`` float32, plain linear blend skinning.
        normals: ``[F, V, 3]`` float32 unit vertex normals of the final skin.
        faces: ``[T, 3]`` int32, counter-clockwise seen from outside.
    """

    vertices_m: np.ndarray
    lbs_vertices_m: np.ndarray
    normals: np.ndarray
    faces: np.ndarray

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.vertices_m.shape[0])

    @property
    def correction_mm(self) -> np.ndarray:
        """``[F, V]`` float32 signed normal component of final - LBS, millimetres."""
        d = self.vertices_m - self.lbs_vertices_m
        return (np.einsum("fvi,fvi->fv", d, self.normals) * 1000.0).astype(np.float32)


def _weight_matrix(binding: SkinBinding):
    """Sparse ``[V, J]`` skinning weights (cached on the binding's info dict)."""
    from scipy import sparse
    w = binding.info.get("_weight_matrix")
    if w is None:
        n_v = binding.n_vertices
        rows = np.repeat(np.arange(n_v), binding.joints.shape[1])
        w = sparse.csr_matrix((binding.weights.reshape(-1).astype(float),
                               (rows, binding.joints.reshape(-1).astype(np.int64))),
                              shape=(n_v, len(binding.joint_names)))
        binding.info["_weight_matrix"] = w
    return w


def blend_matrices(binding: SkinBinding, poses: Poses) -> np.ndarray:
    """``[F, V, 3, 4]`` each vertex's blended LBS matrix ``sum_k w_k G_jk inverse_bind_jk``."""
    m = binding.skinning_matrices(poses)                          # [F, J, 3, 4]
    f, j = m.shape[:2]
    w = _weight_matrix(binding)
    flat = np.ascontiguousarray(m.transpose(1, 0, 2, 3)).reshape(j, f * 12)
    out = (w @ flat).reshape(binding.n_vertices, f, 3, 4)
    return out.transpose(1, 0, 2, 3)


def blend_matrices_of(binding: SkinBinding, poses: Poses, vertices: np.ndarray
                      ) -> np.ndarray:
    """``[F, U, 3, 4]`` the blended LBS matrices of the vertices ``vertices [U]`` only."""
    m = binding.skinning_matrices(poses)
    f, j = m.shape[:2]
    w = _weight_matrix(binding)[vertices]
    flat = np.ascontiguousarray(m.transpose(1, 0, 2, 3)).reshape(j, f * 12)
    return (w @ flat).reshape(len(vertices), f, 3, 4).transpose(1, 0, 2, 3)


def _lbs_basis(binding: SkinBinding) -> np.ndarray:
    """``[J * 4, V]`` float64 ``w_vj * (x_v, 1)_a`` at row ``4 j + a`` (cached on the
    binding's info dict): LBS is then one dense product with the skinning matrices."""
    y = binding.info.get("_lbs_basis")
    if y is None:
        w = _weight_matrix(binding).toarray()                          # [V, J]
        xh = np.concatenate([binding.bind_vertices_m,
                             np.ones((binding.n_vertices, 1))], axis=1)  # [V, 4]
        y = np.ascontiguousarray((w.T[:, None, :] * xh.T[None]).reshape(-1, binding.n_vertices))
        binding.info["_lbs_basis"] = y
    return y


def lbs(binding: SkinBinding, poses: Poses, dtype: Any = np.float64,
        vertices: np.ndarray | None = None) -> np.ndarray:
    """``[F, V, 3]`` linear blend skinning of the bind vertices (see module), computed in
    float64 and stored as ``dtype``; ``[F, U, 3]`` of the vertices ``vertices [U]`` only.

    ``x_v = sum_j sum_a M_j[:, a] * (w_vj (x_v, 1)_a)``: per chunk of frames one dense
    product ``[3 f, 4 J] @ [4 J, V]`` (:func:`_lbs_basis`; BLAS, several times faster
    than blending each vertex's four matrices, though most weights are zero), the same
    sums as blending the matrices, up to float64 rounding."""
    y = _lbs_basis(binding)
    if vertices is not None:
        y = np.ascontiguousarray(y[:, vertices])
    n_f, n_v = poses.n_frames, y.shape[1]
    out = np.empty((n_f, n_v, 3), dtype=dtype)
    for a in range(0, n_f, _CHUNK):
        m = binding.skinning_matrices(poses.select(slice(a, a + _CHUNK)))   # [f, J, 3, 4]
        f = m.shape[0]
        mm = np.ascontiguousarray(m.transpose(0, 2, 1, 3)).reshape(3 * f, -1)  # [3f, 4J]
        out[a:a + f] = (mm @ y).reshape(f, 3, n_v).transpose(0, 2, 1)
    return out


def _incidence(binding: SkinBinding):
    """Sparse ``[V, T]`` vertex-face incidence (cached)."""
    from scipy import sparse
    inc = binding.info.get("_incidence")
    if inc is None:
        f = binding.faces.astype(np.int64)
        t = len(f)
        inc = sparse.csr_matrix((np.ones(3 * t, dtype=np.float32),
                                 (f.reshape(-1), np.repeat(np.arange(t), 3))),
                                shape=(binding.n_vertices, t))
        binding.info["_incidence"] = inc
    return inc


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (3), as ``np.cross`` computes it, without its
    temporaries."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.result_type(a, b))
    np.subtract(a[..., 1] * b[..., 2], a[..., 2] * b[..., 1], out=out[..., 0])
    np.subtract(a[..., 2] * b[..., 0], a[..., 0] * b[..., 2], out=out[..., 1])
    np.subtract(a[..., 0] * b[..., 1], a[..., 1] * b[..., 0], out=out[..., 2])
    return out


def _normalise(n: np.ndarray) -> np.ndarray:
    """``n`` (last axis 3) divided in place by its length (at least 1e-30), the length
    summed as ``np.linalg.norm`` sums it."""
    length = np.sqrt(n[..., 0] * n[..., 0] + n[..., 1] * n[..., 1] + n[..., 2] * n[..., 2])
    n /= np.maximum(length, 1e-30)[..., None]
    return n


def vertex_normals(binding: SkinBinding, vertices: np.ndarray,
                   only: np.ndarray | None = None) -> np.ndarray:
    """``[F, V, 3]`` float32 unit area-weighted vertex normals of ``vertices [F, V, 3]``
    (float32 arithmetic, in chunks of frames that stay in cache), or ``[F, U, 3]`` those
    of the vertices ``only [U]`` (from their faces alone; the same sums, so the same
    values as the full computation's at those vertices)."""
    inc = _incidence(binding)
    faces = binding.faces
    if only is not None:
        inc = inc[np.asarray(only)]
        used = np.unique(inc.indices)          # the faces around those vertices, in order
        inc = inc[:, used]
        ring, faces = np.unique(faces[used], return_inverse=True)   # their corners
        faces = faces.reshape(-1, 3)
        vertices = np.asarray(vertices)[:, ring]
    v = np.asarray(vertices, dtype=np.float32)
    n_f, n_v = v.shape[0], inc.shape[0]
    fa, fb, fc = (np.ascontiguousarray(faces[:, k]) for k in range(3))
    out = np.empty((n_f, n_v, 3), dtype=np.float32)
    step = 16
    for a in range(0, n_f, step):
        vt = np.ascontiguousarray(v[a:a + step].transpose(1, 0, 2))        # [V, f, 3]
        p0 = vt[fa]
        fn = _cross(vt[fb] - p0, vt[fc] - p0)                               # [T, f, 3]
        n = (inc @ fn.reshape(len(fa), -1)).reshape(n_v, -1, 3)
        out[a:a + step] = _normalise(n).transpose(1, 0, 2)
    return out


def _enclosed(binding: SkinBinding, poses: Poses, states: Any, anatomy: Any,
              x: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(x, normals)``: the skin ``x [F, V, 3]`` (changed in place) with its vertices
    pushed out of the bone and muscle proxies (:mod:`musclemotion.skin.enclose`) along
    its unit vertex normals ``normals [F, V, 3]``, per chunk of frames, and the normals
    recomputed (in place) round the vertices that moved."""
    from .enclose import enclosure_proxies, enclosure_push, spread_push
    pr = enclosure_proxies(binding)
    if pr is None or not len(pr.vertices):
        return x, normals
    if states is None:
        from ..geometry.build import layered_muscle_states
        states = layered_muscle_states(binding.skeleton, poses, poses.times_s,
                                       anatomy=anatomy)
    if anatomy is None:
        from ..anatomy import pose_anatomy
        anatomy = pose_anatomy(binding.skeleton, poses, binding.calibration)
    ring = binding.info.get("_enclosure_ring")
    if ring is None:        # the vertices whose normals a push of the proxies' may change
        inc = _incidence(binding)
        ring = np.unique(binding.faces[np.unique(inc[pr.vertices].indices)])
        binding.info["_enclosure_ring"] = ring
    for a in range(0, poses.n_frames, _CHUNK):
        sl = slice(a, a + _CHUNK)
        n_at = np.asarray(normals[sl, pr.vertices])                         # [f, U, 3]
        anat = SimpleNamespace(origins={k: v[sl] for k, v in anatomy.origins.items()},
                               rotations={k: v[sl] for k, v in anatomy.rotations.items()})
        push = spread_push(binding, enclosure_push(binding, poses.select(sl),
                                                   states.select(sl), anat, x[sl], n_at))
        if not push.any():
            continue
        x[sl, pr.vertices] += (push[..., None] * n_at).astype(x.dtype)
        normals[sl, ring] = vertex_normals(binding, x[sl], only=ring)
    return x, normals


def deform_skin(binding: SkinBinding, poses: Poses, *, anatomy: Any = None,
                states: Any = None, quality: str = "fast", enclose: bool = False,
                volume: bool = True) -> SkinFrames:
    """The skin of ``binding`` in every frame of ``poses`` (forward kinematics of the
    binding's skeleton, any unit).

    Steps: LBS (module docstring) -> the muscle-driven correction (the skin over a belly
    rides on it and bulges with it: :func:`musclemotion.skin.fit.muscle_correction`; needs
    ``states``, the :class:`~musclemotion.muscles.MuscleStates` of these poses, computed
    here from ``anatomy``/``poses`` when not given; skipped when the binding has no
    anchors) -> each limb joint
    region's and then the body's volume restored towards bind: quality ``"fast"`` (with
    ``volume``, the default) by three closed-form region steps and one body step
    (:func:`musclemotion.skin.implicit.fast_volume_correction`), after an optional
    relaxation of the blended skin (:func:`musclemotion.skin.crease.fast_relaxation`,
    off by default: :data:`musclemotion.skin.crease.FAST_RELAX_ITERS`) and the elbows' and
    knees' turned-over faces smoothed out (:mod:`musclemotion.skin.untangle`),
    ``"high"`` with relaxations and smoothed directions
    (:func:`musclemotion.skin.implicit.joint_correction`) -> normals -> with ``enclose``
    (off by default: several times fast's CPU a frame, beyond its budget, and glTF plays
    without it; only bindings pushed out over their bones and muscles, those with
    anchors), last, the skin's faces and vertices pushed out along its normals wherever
    a bone or muscle proxy got out of it (:mod:`musclemotion.skin.enclose`; after the
    volume step, which would pull them back in), and the normals recomputed round the
    proxies' vertices.  ``volume=False``
    skips fast's relaxation and volume step (plain LBS plus the muscle correction).
    """
    if quality not in QUALITIES:
        raise MusclemotionError(f"skin quality must be one of {', '.join(QUALITIES)}, "
                                f"got {quality!r}")
    if tuple(poses.joint_names) != tuple(binding.bind_poses.joint_names):
        raise MusclemotionError("poses do not belong to the skin's skeleton "
                                "(joint names differ)")
    poses = poses.in_metres()
    high = quality == "high"
    # fast: LBS kept as float32 (what is returned; each value rounded from the same
    # float64 sums); high: float64 until its volume correction is done, as it needs
    x_lbs = lbs(binding, poses, dtype=np.float64 if high else np.float32)
    x = x_lbs
    vert = None
    if binding.anchors is not None and len(binding.anchors.vertex):
        from .fit import anchored_vertices, muscle_offsets
        if states is None:
            from ..geometry.build import layered_muscle_states
            states = layered_muscle_states(binding.skeleton, poses, poses.times_s,
                                           anatomy=anatomy)
        vert = anchored_vertices(binding, states)
        if len(vert):      # only the anchored vertices move: their LBS normals alone
            n_at = vertex_normals(binding, x_lbs, only=vert)              # [F, U, 3]
            base = x_lbs[:, vert] if high else lbs(binding, poses, vertices=vert)
            x = x_lbs.copy()
            x[:, vert] = base + muscle_offsets(binding, poses, states, n_at)[..., None] * n_at
    if high:
        from .implicit import joint_correction
        x = np.concatenate([joint_correction(binding, poses.select(slice(a, a + _CHUNK)),
                                             x[a:a + _CHUNK])
                            for a in range(0, poses.n_frames, _CHUNK)])
        normals = vertex_normals(binding, x)
    elif volume:
        from .crease import FAST_RELAX_ITERS, fast_relaxation
        from .implicit import fast_volume_correction
        if FAST_RELAX_ITERS > 0:
            x = fast_relaxation(binding, poses, x.copy() if x is x_lbs else x, x_lbs=x_lbs,
                                detail=vert if x is not x_lbs else None)
        from .untangle import UNTANGLE_ITERS, untangle_folds
        if UNTANGLE_ITERS > 0:
            x = untangle_folds(binding, poses, x.copy() if x is x_lbs else x)
        x, normals = fast_volume_correction(binding, poses, x,
                                            out=None if x is x_lbs else x)
    else:
        normals = vertex_normals(binding, x)
    if enclose and binding.anchors is not None:
        if x is x_lbs:
            x = x_lbs.copy()
        x, normals = _enclosed(binding, poses, states, anatomy, x, normals)
    return SkinFrames(vertices_m=x.astype(np.float32, copy=False),
                      lbs_vertices_m=x_lbs.astype(np.float32, copy=False),
                      normals=normals, faces=binding.faces)
