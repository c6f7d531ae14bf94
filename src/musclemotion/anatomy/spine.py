"""The spine as a smooth column of vertebrae on CMU's segmented back.

CMU's ``lowerback``, ``upperback`` and ``thorax`` each rotate rigidly, so a spine drawn on
them kinks at two points.  As the source presentation fixed it, each segment's joint
rotation is spread over the vertebrae along that segment in proportion to height: with
``L_k`` the rotation of segment k relative to its parent and ``f_k(u)`` rising linearly
from 0 to 1 over segment k's share of the rest-pose height ``u`` (0 at the pelvis, 1 at
the top of the thorax), a vertebra at height ``u`` turns by
``R(u) = R_base @ L_1^f_1(u) @ L_2^f_2(u) @ L_3^f_3(u)``.  At the top, ``R(1)`` is the
mocap thorax rotation exactly, so the thorax keeps the orientation the mocap gives it.
Positions are integrated along the rest-pose spine with these rotations, and the
difference between the integrated top and the mocap thorax end is spread linearly over
the height, so the top lands where the mocap put it (the shoulders stay where they were
recorded) and positions stay continuous.

The same construction serves the neck (``bones=("lowerneck", "upperneck")``, base =
thorax).  All frames at once; the only loops run over bones and vertebrae.
"""

from __future__ import annotations

import numpy as np

from ..errors import MusclemotionError
from ..kinematics.poses import Poses
from ..skeleton import Skeleton
from .calibration import axis_angle

#: CMU's thoracolumbar chain, bottom to top
SPINE_BONES = ("lowerback", "upperback", "thorax")
#: CMU's neck chain
NECK_BONES = ("lowerneck", "upperneck")


def _rotvec(m: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(m.reshape(-1, 3, 3)).as_rotvec().reshape(*m.shape[:-2], 3)


def _from_rotvec(v: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    return Rotation.from_rotvec(v.reshape(-1, 3)).as_matrix().reshape(*v.shape[:-1], 3, 3)


def spine_heights(n_vertebrae: int) -> np.ndarray:
    """``[V]`` rest-pose height fraction of each vertebra centre, ``(v + 0.5) / V``,
    except the top one, which sits at 1 (the top of the chain)."""
    u = (np.arange(n_vertebrae) + 0.5) / n_vertebrae
    u[-1] = 1.0
    return u


def spine_frames(skeleton: Skeleton, poses: Poses, n_vertebrae: int = 17, *,
                 bones: tuple[str, ...] = SPINE_BONES) -> tuple[np.ndarray, np.ndarray]:
    """Smooth vertebra frames along the chain ``bones`` (default lowerback, upperback,
    thorax: 17 vertebrae, L5 to T1).

    Returns ``origins`` ``[F, V, 3]`` (world metres; vertebra v at rest-pose height
    fraction :func:`spine_heights` ``[v]`` along the chain; the last one at the chain's
    top, i.e. the mocap end of the last bone) and ``rotations`` ``[F, V, 3, 3]``: the
    global rotation of each vertebra (the mocap's convention, rest pose -> pose: the
    last vertebra's equals the last bone's rotation ``poses.rotations``).
    """
    if n_vertebrae < 2:
        raise MusclemotionError(f"n_vertebrae must be at least 2, got {n_vertebrae}")
    poses = poses.in_metres()
    idx = []
    for name in bones:
        try:
            idx.append(skeleton.index(name) + 1)
        except KeyError:
            raise MusclemotionError(f"skeleton {skeleton.name!r} has no bone {name!r} for "
                                    f"the spine", file=skeleton.source) from None
    for a, b in zip(idx[:-1], idx[1:], strict=False):
        if poses.parents[b] != a:
            raise MusclemotionError(f"spine bones {bones} are not a parent-child chain",
                                    file=skeleton.source)
    base_j = int(poses.parents[idx[0]])
    rot = poses.rotations
    lengths = np.array([skeleton.bones[j - 1].length for j in idx], dtype=float)
    dirs = np.stack([np.asarray(skeleton.bones[j - 1].direction, dtype=float) for j in idx])
    if lengths.sum() <= 0:
        raise MusclemotionError("spine bones have zero total length", file=skeleton.source)
    bounds = np.concatenate([[0.0], np.cumsum(lengths)]) / lengths.sum()   # [K+1]

    # relative rotations of each segment, as rotation vectors [F, K, 3]
    parents_r = np.concatenate([rot[:, [base_j]], rot[:, idx[:-1]]], axis=1)
    rel = np.swapaxes(parents_r, -1, -2) @ rot[:, idx]
    rv = _rotvec(rel)

    angle = np.linalg.norm(rv, axis=-1)                              # [F, K]
    axis = rv / np.where(angle > 1e-12, angle, 1.0)[..., None]
    axis[angle <= 1e-12] = (0.0, 0.0, 1.0)

    def rot_at(u: np.ndarray) -> np.ndarray:
        """[F, U, 3, 3] rotation at heights u [U]: parent of the segment holding u, times
        that segment's rotation raised to the fraction of it below u."""
        k = np.clip(np.searchsorted(bounds, u, side="right") - 1, 0, len(idx) - 1)
        f = np.clip((u - bounds[k]) / (bounds[k + 1] - bounds[k]), 0.0, 1.0)     # [U]
        part = axis_angle(axis[:, k], angle[:, k] * f[None])                     # [F, U]
        return parents_r[:, k] @ part

    # positions: exact integral of the rotated rest tangent, segment by segment:
    # int_0^b exp(f theta K) df = b I + (1 - cos b theta)/theta K + (b - sin(b theta)/theta) K^2
    u_v = spine_heights(n_vertebrae)
    u_all = np.concatenate([u_v, [1.0]])
    tangents = dirs * (lengths * poses.scale_used)[:, None]            # [K, 3] metres
    pos = np.broadcast_to(poses.starts[:, idx[0]][:, None], (rot.shape[0], len(u_all), 3)).copy()
    for k in range(len(idx)):
        f = np.clip((u_all - bounds[k]) / (bounds[k + 1] - bounds[k]), 0.0, 1.0)  # [U]
        th = angle[:, k][:, None]                                                # [F, 1]
        safe = np.where(th > 1e-9, th, 1.0)
        c1 = np.where(th > 1e-9, (1.0 - np.cos(f * th)) / safe, 0.5 * f * f * th)
        c2 = np.where(th > 1e-9, f - np.sin(f * th) / safe, f ** 3 * th * th / 6.0)
        ax = axis[:, k]                                                          # [F, 3]
        t = tangents[k]
        kt = np.cross(ax, t)                                                     # K t
        kkt = np.cross(ax, kt)                                                   # K^2 t
        local = (f[None, :, None] * t + c1[..., None] * kt[:, None]
                 + c2[..., None] * kkt[:, None])                                 # [F, U, 3]
        pos += np.einsum("fij,fuj->fui", parents_r[:, k], local)
    err = poses.ends[:, idx[-1]] - pos[:, -1]                            # [F, 3]
    pos = pos[:, :-1] + u_v[None, :, None] * err[:, None, :]
    return pos, rot_at(u_v)

