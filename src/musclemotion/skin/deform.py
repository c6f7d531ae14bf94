"""The skin in every frame: LBS, then the muscle-driven correction, then (quality
``"high"``) the joint regions' and the body's volume restored, then normals.  Vectorised
over vertices and
over chunks of frames (the only loops run over frame chunks, the four influences and the
projection iterations).

LBS is exactly what glTF plays::

    x_lbs = sum_k w_k * G_jk(t) @ inverse_bind_jk @ x_bind,   G_j(t) = [R_j(t) | p_j(t)]

with ``R_j = poses.rotations[:, j]`` and ``p_j = poses.starts[:, j]`` in metres.
"""

from __future__ import annotations

from dataclasses import dataclass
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


def lbs(binding: SkinBinding, poses: Poses) -> np.ndarray:
    """``[F, V, 3]`` float64 linear blend skinning of the bind vertices (see module)."""
    x = binding.bind_vertices_m
    out = np.empty((poses.n_frames, binding.n_vertices, 3))
    for a in range(0, poses.n_frames, _CHUNK):
        m = blend_matrices(binding, poses.select(slice(a, a + _CHUNK)))
        out[a:a + _CHUNK] = np.einsum("fvij,vj->fvi", m[..., :3], x) + m[..., 3]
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


def vertex_normals(binding: SkinBinding, vertices: np.ndarray) -> np.ndarray:
    """``[F, V, 3]`` float32 unit area-weighted vertex normals of ``vertices [F, V, 3]``
    (float32 arithmetic, in chunks of frames that stay in cache)."""
    fa, fb, fc = (np.ascontiguousarray(binding.faces[:, k]) for k in range(3))
    v = np.asarray(vertices, dtype=np.float32)
    n_f, n_v = v.shape[:2]
    inc = _incidence(binding)
    out = np.empty((n_f, n_v, 3), dtype=np.float32)
    step = 8
    for a in range(0, n_f, step):
        vt = np.ascontiguousarray(v[a:a + step].transpose(1, 0, 2))        # [V, f, 3]
        p0 = vt[fa]
        fn = np.cross(vt[fb] - p0, vt[fc] - p0)                             # [T, f, 3]
        n = (inc @ fn.reshape(len(fa), -1)).reshape(n_v, -1, 3)
        n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-30)
        out[a:a + step] = n.transpose(1, 0, 2)
    return out


def deform_skin(binding: SkinBinding, poses: Poses, *, anatomy: Any = None,
                states: Any = None, quality: str = "fast") -> SkinFrames:
    """The skin of ``binding`` in every frame of ``poses`` (forward kinematics of the
    binding's skeleton, any unit).

    Steps: LBS (module docstring) -> the muscle-driven correction (the skin over a belly
    rides on it and bulges with it: :func:`musclemotion.skin.fit.muscle_correction`; needs
    ``states``, the :class:`~musclemotion.muscles.MuscleStates` of these poses, computed
    here from ``anatomy``/``poses`` when not given; skipped when the binding has no
    anchors) -> with ``quality="high"``, each limb joint region's and then the body's
    volume restored along the normals
    (:func:`musclemotion.skin.implicit.joint_correction`) -> normals.
    """
    if quality not in QUALITIES:
        raise MusclemotionError(f"skin quality must be one of {', '.join(QUALITIES)}, "
                                f"got {quality!r}")
    if tuple(poses.joint_names) != tuple(binding.bind_poses.joint_names):
        raise MusclemotionError("poses do not belong to the skin's skeleton "
                                "(joint names differ)")
    poses = poses.in_metres()
    x_lbs = lbs(binding, poses)
    x = x_lbs
    if binding.anchors is not None and len(binding.anchors.vertex):
        from .fit import muscle_correction
        if states is None:
            from ..geometry.build import layered_muscle_states
            states = layered_muscle_states(binding.skeleton, poses, poses.times_s,
                                           anatomy=anatomy)
        n_lbs = vertex_normals(binding, x_lbs)
        x = x_lbs + muscle_correction(binding, poses, states, x_lbs, n_lbs)
    if quality == "high":
        from .implicit import joint_correction
        x = np.concatenate([joint_correction(binding, poses.select(slice(a, a + _CHUNK)),
                                             x[a:a + _CHUNK])
                            for a in range(0, poses.n_frames, _CHUNK)])
    normals = vertex_normals(binding, x)
    return SkinFrames(vertices_m=x.astype(np.float32),
                      lbs_vertices_m=x_lbs.astype(np.float32),
                      normals=normals.astype(np.float32),
                      faces=binding.faces)
