"""A small stand-in for :mod:`musclemotion.skin`, for the outputs' tests only (render,
glTF, viewer): a closed capsule around one arm of the shipped sample skeleton, weighted
to two joints (upper arm and forearm, blended across the elbow), deformed by exactly the
contract's linear blend skinning plus a made-up, smooth, pose-driven bulge along the
normals (so that every output has a non-zero correction to carry).

It follows the contract of ``bind_skin`` / ``deform_skin`` / ``SkinBinding`` /
``SkinFrames`` (same attribute names, shapes and meanings), so the outputs cannot tell it
from the real layer; :func:`install` puts it in ``sys.modules`` as ``musclemotion.skin``
when the real package is not there, for end-to-end CLI tests.
"""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass

import numpy as np

#: the two joints the capsule is weighted to, by default (ASF names of the sample)
ARM_JOINTS = ("rhumerus", "rradius")


@dataclass(frozen=True)
class StandinBinding:
    """Same fields as ``musclemotion.skin.SkinBinding``."""

    joint_names: tuple[str, ...]
    joint_index: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    bind_vertices_m: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray | None
    bind_globals: np.ndarray
    inverse_bind: np.ndarray


@dataclass(frozen=True)
class StandinFrames:
    """Same fields as ``musclemotion.skin.SkinFrames``."""

    vertices_m: np.ndarray
    lbs_vertices_m: np.ndarray
    normals: np.ndarray
    faces: np.ndarray

    @property
    def correction_mm(self) -> np.ndarray:
        """``[F, V]`` signed normal component of final - LBS, millimetres."""
        d = self.vertices_m.astype(np.float64) - self.lbs_vertices_m
        return 1000.0 * np.einsum("fvk,fvk->fv", d, self.normals)


def capsule(radius_m: float, length_m: float, rings: int = 8, shaft: int = 24,
            segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A closed capsule along +z from 0 to ``length_m``: ``[V, 3]`` vertices, ``[T, 3]``
    faces counter-clockwise seen from outside (``rings`` rings per cap, ``shaft`` + 1
    rings along the straight part)."""
    cap = np.linspace(0.0, np.pi / 2, rings + 1)[1:]                 # from the +z pole
    z_top = length_m + radius_m * np.cos(cap)
    rho_top = radius_m * np.sin(cap)
    z_mid = np.linspace(length_m, 0.0, shaft + 1)[1:-1]
    z = np.concatenate([z_top, z_mid, (length_m - z_top)[::-1]])
    rho = np.concatenate([rho_top, np.full(len(z_mid), radius_m), rho_top[::-1]])
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([rho[:, None] * np.cos(phi), rho[:, None] * np.sin(phi),
                     np.repeat(z[:, None], segments, axis=1)], -1).reshape(-1, 3)
    verts = np.vstack([[0, 0, length_m + radius_m], ring, [0, 0, -radius_m]])
    n_r, s = len(z), segments
    idx = 1 + np.arange(n_r * s).reshape(n_r, s)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([np.zeros(s, int), idx[0], nxt[0]], 1)]
    a, b, c, d = idx[:-1], nxt[:-1], idx[1:], nxt[1:]
    faces += [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)]
    last = len(verts) - 1
    faces.append(np.stack([np.full(s, last), nxt[-1], idx[-1]], 1))
    return verts, np.vstack(faces).astype(np.int32)


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``[..., V, 3]`` area-weighted unit vertex normals of ``verts`` ``[..., V, 3]``."""
    from scipy.sparse import coo_matrix
    v = np.asarray(verts, dtype=np.float64)
    a, b, c = (v[..., faces[:, k], :] for k in range(3))
    fn = np.cross(b - a, c - a)                                      # [..., T, 3]
    t = len(faces)
    inc = coo_matrix((np.ones(3 * t), (faces.T.ravel(), np.tile(np.arange(t), 3))),
                     shape=(v.shape[-2], t)).tocsr()
    lead = fn.shape[:-2]
    flat = np.moveaxis(fn, -2, 0).reshape(t, -1)
    out = np.moveaxis((inc @ flat).reshape(v.shape[-2], *lead, 3), 0, -2)
    return out / np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-12)


def bind(joint_names: tuple[str, ...], rotations: np.ndarray, starts: np.ndarray,
         ends: np.ndarray, *, frame: int = 0, joints: tuple[str, str] = ARM_JOINTS,
         radius_m: float = 0.05) -> StandinBinding:
    """A capsule from the start of ``joints[0]`` to the end of ``joints[1]`` at frame
    ``frame`` of the given poses (``[F, J, 3, 3]`` rotations, ``[F, J, 3]`` starts/ends,
    metres), weighted smoothly across the joint between them.  The bind globals are the
    joints' transforms at that frame."""
    ja, jb = (joint_names.index(n) for n in joints)
    p0, pm, p1 = starts[frame, ja], starts[frame, jb], ends[frame, jb]
    length = float(np.linalg.norm(p1 - p0))
    local, faces = capsule(radius_m, length)
    axis = (p1 - p0) / length
    helper = np.eye(3)[np.argmin(np.abs(axis))]
    ux = np.cross(helper, axis)
    ux /= np.linalg.norm(ux)
    frame_r = np.stack([ux, np.cross(axis, ux), axis], axis=1)
    verts = local @ frame_r.T + p0
    t = np.clip(local[:, 2] / length, 0.0, 1.0)
    t_elbow = float(np.dot(pm - p0, axis)) / length
    wb = np.clip((t - t_elbow) / 0.24 + 0.5, 0.0, 1.0)
    wb = wb * wb * (3 - 2 * wb)
    v = len(verts)
    weights = np.zeros((v, 4), np.float32)
    weights[:, 0], weights[:, 1] = 1.0 - wb, wb
    jidx = np.zeros((v, 4), np.uint16)
    jidx[:, 1] = 1
    g = np.tile(np.eye(4), (2, 1, 1))
    for k, j in enumerate((ja, jb)):
        g[k, :3, :3], g[k, :3, 3] = rotations[frame, j], starts[frame, j]
    uv = np.stack([np.arctan2(local[:, 1], local[:, 0]) / (2 * np.pi) + 0.5, t], 1)
    return StandinBinding(tuple(joints), np.array([ja, jb]), jidx, weights,
                          verts.astype(np.float64), faces, uv.astype(np.float32), g,
                          np.linalg.inv(g))


def lbs(binding, rotations: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """``[F, V, 3]`` the contract's LBS: sum_k w_k G_jk(t) inverse_bind_jk x_bind."""
    f = rotations.shape[0]
    g = np.tile(np.eye(4), (f, len(binding.joint_names), 1, 1))
    g[:, :, :3, :3] = rotations[:, binding.joint_index]
    g[:, :, :3, 3] = starts[:, binding.joint_index]
    m = g @ binding.inverse_bind                                     # [F, J, 4, 4]
    blend = np.einsum("vk,fvkab->fvab", binding.weights.astype(np.float64),
                      m[:, binding.joints.astype(int)])
    x = np.asarray(binding.bind_vertices_m, dtype=np.float64)
    return np.einsum("fvab,vb->fva", blend[..., :3, :3], x) + blend[..., :3, 3]


def bulge(binding, rotations: np.ndarray, normals: np.ndarray, *, bulge_m: float = 0.012,
          bend: tuple[int, int] | None = None) -> np.ndarray:
    """``[F, V, 3]`` a made-up bulge: ``bulge_m`` times how far two joints are bent
    (``(1 - cos angle) / 2``; ``bend``: their indices into ``rotations``, default the
    binding's first two) times a smooth bump (from the UVs: largest half way along the
    capsule, uneven around it; without UVs a smooth field over the bind positions), along
    ``normals`` ``[F, V, 3]``."""
    ja, jb = bend if bend is not None else binding.joint_index[:2]
    ra, rb = rotations[:, ja], rotations[:, jb]
    cos = np.clip((np.einsum("fij,fij->f", ra, rb) - 1.0) / 2.0, -1.0, 1.0)
    amount = bulge_m * (1.0 - cos) / 2.0                             # [F]
    if binding.uvs is not None:
        u, t = (binding.uvs[:, k].astype(np.float64) for k in range(2))
        bump = np.sin(np.pi * t) ** 2 * (1.0 + 0.5 * np.cos(2 * np.pi * u)) / 1.5   # [V]
    else:
        x, y, z = np.asarray(binding.bind_vertices_m, dtype=np.float64).T
        bump = 0.5 * (1.0 + np.sin(7 * x) * np.sin(5 * y + 1) * np.sin(6 * z + 2))
    return (amount[:, None, None] * bump[None, :, None]) * normals


def deform(binding, rotations: np.ndarray, starts: np.ndarray, *, bulge_m: float = 0.012
           ) -> StandinFrames:
    """LBS, then :func:`bulge` along the LBS normals; normals recomputed on the final
    surface."""
    x_lbs = lbs(binding, rotations, starts)
    n_lbs = vertex_normals(x_lbs, binding.faces)
    final = x_lbs + bulge(binding, rotations, n_lbs, bulge_m=bulge_m)
    return StandinFrames(final.astype(np.float32), x_lbs, vertex_normals(final, binding.faces)
                         .astype(np.float32), binding.faces)


def with_skin(scene, *, joints: tuple[str, str] = ARM_JOINTS, **kw):
    """``scene`` with the stand-in skin on ``joints`` bound at its first frame and
    deformed over all."""
    from dataclasses import replace
    b = bind(scene.joint_names, scene.joint_rotations, scene.joint_starts,
             scene.joint_positions, joints=joints)
    return replace(scene, skin=deform(b, scene.joint_rotations, scene.joint_starts, **kw),
                   skin_binding=b)


def install(monkeypatch) -> None:
    """Make ``musclemotion.skin`` this stand-in for one test (only when the real skin
    layer is not installed), so ``build_scene(layers=(..., "skin"))`` runs end to end."""
    try:
        import musclemotion.skin  # noqa: F401
        return
    except ImportError:
        pass
    mod = types.ModuleType("musclemotion.skin")

    def bind_skin(skeleton, *, table=None, calibration=None):
        from musclemotion.kinematics import rest_pose
        p = rest_pose(skeleton, units="m")
        return bind(p.joint_names, p.rotations, p.starts, p.ends)

    def deform_skin(binding, poses, *, anatomy=None, states=None, quality="fast"):
        return deform(binding, poses.rotations, poses.starts)

    mod.bind_skin, mod.deform_skin = bind_skin, deform_skin
    mod.SkinBinding, mod.SkinFrames = StandinBinding, StandinFrames
    monkeypatch.setitem(sys.modules, "musclemotion.skin", mod)
    import musclemotion
    monkeypatch.setattr(musclemotion, "skin", mod, raising=False)
