"""The volume correction of quality "high": each limb joint region's volume, then the
whole body's, brought back to bind by moving the skin along its normals (after Rohmer,
Hahmann, Cani 2009, "Exact volume preserving skinning with shape control", the closed-form
step without their shape-control field).

This is not (yet) the implicit skinning of Vaillant et al. 2013 that the design proposes.

Joint regions.  Per limb joint J (shoulder, elbow, wrist, hip, knee, ankle, each side; its
centre c = the start of its child bone) the region is the skin of the joint's two sides
(the parent bone, and the child bone with everything below it:
:func:`musclemotion.skin.measures.joint_segments`) within ``r_J`` (:data:`JOINTS`) of c at
bind, with the falloff ``w = share (1 - (d / r_J)^2)^2`` (``d`` the bind distance to c,
``share`` the vertex's weight on the two sides), so skin of another body part that lies
within ``r_J`` (the trunk's flank at the shoulder, the other thigh at the knee) neither
counts nor moves.  Per frame, the fan volume of the region's faces from c(t), ``V(t)``,
returns to its bind value ``V0`` by moving the region along the vertex normals by
``delta * w`` with ``delta = (V0 - V) / sum_v(w_v a_v)`` (``a_v`` a third of the area
of the faces round v: dV / d delta), ``|delta|`` at most :data:`MAX_DELTA_M`.

Whole body.  Then the closed skin's volume returns to bind the same way, moving only the
skin where bones blend (:func:`blend_mask`: 0 where one bone holds at least ``1 - BLEND``
of the weight, 1 where the weights blend, smoothstep, spread by :data:`MASK_PASSES`
one-ring maxima), where LBS makes and loses volume, each vertex in proportion to its
distance from its bone (:func:`_thickness`: a radial scaling of the part, so the trunk
takes more than a finger).

``steps`` rounds of both (quality "high": three, the normals recomputed each round).
Vectorised over vertices and frames (the loops run over the joints and the steps)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kinematics.poses import Poses

#: child bone (without the side letter) whose start is the joint centre -> region radius m
JOINTS = {"humerus": 0.12, "radius": 0.10, "wrist": 0.06, "femur": 0.12, "tibia": 0.10,
          "foot": 0.08}
MAX_DELTA_M = 0.06
#: a vertex blends when no bone holds more than ``1 - BLEND`` of its weight
BLEND = 0.15
#: one-ring maxima that spread the blend mask
MASK_PASSES = 3


@dataclass(frozen=True)
class _Region:
    joint: int            # Poses index of the child bone (its start is the centre)
    verts: np.ndarray     # [U] region vertices
    falloff: np.ndarray   # [U] w of each
    faces: np.ndarray     # [T_r] region faces (indices into the binding's faces)
    corner_w: np.ndarray  # [T_r] sum of the falloff over each region face's corners
    v0: float             # bind fan volume, m^3


def blend_mask(binding) -> np.ndarray:
    """``[V]`` in [0, 1]: where the skin's weights blend (module docstring)."""
    from .fit import adjacency
    wmax = binding.weights.astype(float).max(axis=1)
    s = np.clip((1.0 - wmax) / BLEND, 0.0, 1.0)
    m = s * s * (3.0 - 2.0 * s)
    a = adjacency(binding.faces, binding.n_vertices)
    for _ in range(MASK_PASSES):
        m = np.maximum(m, a @ m)
    return m


def _thickness(binding) -> np.ndarray:
    """``[V]`` each bind vertex's distance (m) to the bone segment of its largest weight
    over the largest such distance: the local radius of the body part, so a volume
    correction moves a thick trunk more than a thin finger (a radial scaling)."""
    bind = binding.bind_poses
    j = binding.joint_index[binding.joints[np.arange(binding.n_vertices),
                                           np.argmax(binding.weights, axis=1)]]
    a, b = bind.starts[0, j], bind.ends[0, j]
    x = binding.bind_vertices_m
    ab = b - a
    t = np.clip(np.einsum("vi,vi->v", x - a, ab) / np.maximum(
        np.einsum("vi,vi->v", ab, ab), 1e-12), 0.0, 1.0)
    d = np.linalg.norm(x - a - t[:, None] * ab, axis=1)
    return d / max(float(d.max()), 1e-9)


def _side_share(binding, side: np.ndarray) -> np.ndarray:
    """``[V]`` each vertex's weight on the Poses joints ``side [J_poses]`` (bool)."""
    on = side[binding.joint_index][binding.joints.astype(np.int64)]          # [V, 4]
    return (binding.weights.astype(float) * on).sum(axis=1)


def _setup(binding) -> tuple[list[_Region], np.ndarray]:
    """The joint regions and the whole-body mask (cached on the binding's info dict)."""
    cached = binding.info.get("_volume_regions")
    if cached is not None:
        return cached
    from .measures import fan_volume, joint_segments
    x = binding.bind_vertices_m
    f = binding.faces
    bind = binding.bind_poses
    regions = []
    for side in "lr":
        for bone, r in JOINTS.items():
            name = side + bone
            if name not in bind.joint_names:
                continue
            j = bind.index(name)
            c = bind.starts[0, j]
            share = _side_share(binding, joint_segments(bind.parents, j))
            d = np.linalg.norm(x - c, axis=1)
            verts = np.flatnonzero((d < r) & (share > 0.0))
            if len(verts) < 10:
                continue
            w = share[verts] * (1.0 - (d[verts] / r) ** 2) ** 2
            own = np.zeros(len(x), dtype=bool)
            own[verts[share[verts] >= 0.5]] = True
            fsel = np.flatnonzero(own[f].all(axis=1))
            if len(fsel) == 0:
                continue
            wv = np.zeros(len(x))
            wv[verts] = w
            regions.append(_Region(j, verts, w, fsel, wv[f[fsel]].sum(axis=1),
                                   fan_volume(x, f, fsel, c)))
    out = (regions, blend_mask(binding) * _thickness(binding))
    binding.info["_volume_regions"] = out
    return out


def face_cross(x: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First corners ``[F, T, 3]`` and ``(p1 - p0) x (p2 - p0)`` ``[F, T, 3]`` of the faces
    of ``x [F, V, 3]`` (twice the area times the unit normal)."""
    p0, p1, p2 = (x[:, faces[:, k]] for k in range(3))
    u, v = p1 - p0, p2 - p0
    c = np.empty_like(u)
    c[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    c[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    c[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return p0, c


def volume_correction(binding, poses: Poses, x: np.ndarray, *, steps: int = 2
                      ) -> np.ndarray:
    """``[F, V, 3]`` the skin ``x`` with each limb joint region's volume, then the body's,
    restored to bind (module docstring).  Each step takes the faces' cross products once:
    fan volumes ``sum (p0 - c) . cross / 6``, areas ``|cross| / 2`` and the vertex normals
    (area-weighted) all come from them; the body step predicts the volume the region
    moves added to first order."""
    from .deform import _incidence
    from .measures import mesh_volume
    poses = poses.in_metres()
    x = np.array(x, dtype=float)
    faces = binding.faces
    regions, mask = _setup(binding)
    v_body = mesh_volume(binding.bind_vertices_m, faces)
    mask_corners = mask[faces].sum(axis=1)
    active = np.flatnonzero(mask > 0)
    inc = _incidence(binding)
    n_f, n_v = x.shape[:2]
    for _ in range(steps):
        p0, cr = face_cross(x, faces)                                        # [F, T, 3]
        n_all = (inc @ cr.transpose(1, 0, 2).reshape(len(faces), -1)).reshape(n_v, n_f, 3)
        n_all = n_all.transpose(1, 0, 2)
        n_all /= np.maximum(np.linalg.norm(n_all, axis=-1, keepdims=True), 1e-30)
        third = np.linalg.norm(cr, axis=-1) / 6.0                            # area / 3
        volume = np.einsum("fti,fti->f", p0, cr) / 6.0
        for reg in regions:
            c = poses.starts[:, reg.joint]
            q, k = p0[:, reg.faces] - c[:, None], cr[:, reg.faces]
            fan = np.einsum("fti,fti->f", q, k) / 6.0
            gain = third[:, reg.faces] @ reg.corner_w
            delta = np.clip((reg.v0 - fan) / np.maximum(gain, 1e-12), -MAX_DELTA_M,
                            MAX_DELTA_M)
            x[:, reg.verts] += (delta[:, None] * reg.falloff)[..., None] * n_all[:, reg.verts]
            volume = volume + delta * gain
        gain = third @ mask_corners
        delta = np.clip((v_body - volume) / np.maximum(gain, 1e-12), -MAX_DELTA_M,
                        MAX_DELTA_M)
        x[:, active] += (delta[:, None] * mask[active])[..., None] * n_all[:, active]
    return x


def joint_correction(binding, poses: Poses, x: np.ndarray) -> np.ndarray:
    """``[F, V, 3]`` quality "high"'s joint correction: :func:`volume_correction` with three
    steps, the normals recomputed."""
    return volume_correction(binding, poses, x, steps=3)
