"""The joint correction of ``quality="high"``: volume restoration at the limb joints.

This is not (yet) the implicit skinning of Vaillant et al. 2013 that the design proposes;
it is the simpler closed-form fix for LBS's joint collapse.  Per limb joint J (shoulder,
elbow, wrist, hip, knee, ankle, each side; its centre c = the start of its child bone) the
region is the skin within ``r_J`` (:data:`JOINTS`) of c at bind, with a smooth falloff
``w = (1 - (d / r_J)^2)^2`` (d = bind distance to c).  Per frame, the fan volume of the
region's faces from c(t), ``V(t)``, is brought back to its bind value ``V0`` by moving
the region along the vertex normals by ``delta * w``, with ``delta = (V0 - V) / sum_v(w_v
a_v)`` (``a_v`` a third of the area of the faces round v: dV / d delta), two Newton steps,
``|delta|`` at most :data:`MAX_DELTA_M`.  Vectorised over vertices and frames (the loop
runs over the joints and the two steps)."""

from __future__ import annotations

import numpy as np

from ..kinematics.poses import Poses

#: child bone (without the side letter) whose start is the joint centre -> region radius m
JOINTS = {"humerus": 0.12, "radius": 0.10, "wrist": 0.06, "femur": 0.12, "tibia": 0.10,
          "foot": 0.08}
MAX_DELTA_M = 0.03


def _setup(binding) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray, float]]:
    """Per joint: (Poses joint index, region vertices, their falloff, region faces, V0)."""
    cached = binding.info.get("_volume_joints")
    if cached is not None:
        return cached
    from .measures import fan_volume
    x = binding.bind_vertices_m
    f = binding.faces
    bind = binding.bind_poses
    out = []
    for side in "lr":
        for bone, r in JOINTS.items():
            name = side + bone
            if name not in bind.joint_names:
                continue
            j = bind.index(name)
            c = bind.starts[0, j]
            d = np.linalg.norm(x - c, axis=1)
            verts = np.flatnonzero(d < r)
            if len(verts) < 10:
                continue
            w = (1.0 - (d[verts] / r) ** 2) ** 2
            inside = np.zeros(len(x), dtype=bool)
            inside[verts] = True
            faces = np.flatnonzero(inside[f].all(axis=1))
            out.append((j, verts, w, faces, fan_volume(x, f, faces, c)))
    binding.info["_volume_joints"] = out
    return out


def _fan(x: np.ndarray, f: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``[F]`` fan volumes of the faces ``f`` of ``x [F, V, 3]`` from ``c [F, 3]``."""
    a, b, d = (x[:, f[:, k]] - c[:, None] for k in range(3))
    return np.einsum("fti,fti->f", a, np.cross(b, d)) / 6.0


def joint_correction(binding, poses: Poses, x: np.ndarray) -> np.ndarray:
    """``[F, V, 3]`` the skin ``x`` with each limb joint's region volume restored."""
    from .deform import vertex_normals
    poses = poses.in_metres()
    x = np.array(x, dtype=float)
    faces = binding.faces
    joints = _setup(binding)
    for _ in range(2):
        n_all = vertex_normals(binding, x)
        for j, verts, w, fsel, v0 in joints:
            c = poses.starts[:, j]
            f = faces[fsel]
            p0, p1, p2 = (x[:, f[:, k]] for k in range(3))
            area = np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=-1) / 3.0    # [F, T]
            # dV / d delta = sum_v w_v a_v = sum over faces of area/3 times its corners' w
            wv = np.zeros(len(x[0]))
            wv[verts] = w
            gain = area @ wv[f].sum(axis=1)
            delta = (v0 - _fan(x, f, c)) / np.maximum(gain, 1e-12)
            delta = np.clip(delta, -MAX_DELTA_M, MAX_DELTA_M)
            x[:, verts] += (delta[:, None] * w)[..., None] * n_all[:, verts]
    return x
