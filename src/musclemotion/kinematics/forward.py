"""Forward kinematics: an ASF skeleton posed by an AMC motion, every frame at once.

Order of operations (Acclaim ASF/AMC v1.10, as the CMU/USC ``mocapPlayer`` does it):

* **Root** (joint 0): position ``p = root.position + (tx, ty, tz)`` (its translation
  channels; missing ones are 0); rotation ``R_root = E(orientation) @ E(rx, ry, rz)``
  where both are composed in ``root.axis`` order (``"XYZ"``: about X first, i.e.
  ``Rz @ Ry @ Rx``), whatever order the ``order`` line lists the channels in.  The
  root's start and end are both ``p``.
* **Bone** i with parent P (the root or a bone), breadth-first from the root:
  ``C`` = rotation of its ``axis`` angles composed in its axis order;
  ``M`` = rotation of the frame's rotation channels composed in the order the motion
  lists them (the ``dof`` line's order; first listed applied first), except in a motion
  read from a ``:FORCE-ALL-JOINTS-BE-3DOF`` file (:attr:`Motion.force_all_3dof`): there
  every bone's ``rx``, ``ry``, ``rz`` are composed in fixed x, y, z order
  (``M = Rz @ Ry @ Rx``) whatever their order in the channels, as ``mocapPlayer``, the
  writer of such files, composes them;
  global rotation ``R = R_P @ C @ M @ C^-1``;
  start = P's end; end = start + ``R @ (direction * (length + l))`` + ``R_P @ C @ t``,
  where ``l`` is the bone's ``l`` channel (movement along the bone, ASF length units,
  0 if absent) and ``t = (tx, ty, tz)`` its translation channels (0 if absent),
  expressed in the bone's axis frame at the parent's pose.  Translations move the end
  point (and so every descendant); the start stays at the parent's end.
* ``axes = R @ C``: the bone's local axis frame in world coordinates (root: ``R``).

Angles are converted from :attr:`Motion.angle_unit` (channels) and
:attr:`Units.angle` (``axis``, root ``orientation``).  Lengths come out in ASF units
(``units="asf"``) or metres (``units="m"``, times :func:`scale_to_metres`).
Vectorised over frames: the only Python loops run over bones and hierarchy levels.
"""

from __future__ import annotations

import numpy as np

from ..errors import MusclemotionError
from ..motion import Motion
from ..skeleton import Skeleton, scale_to_metres
from .poses import Poses
from .rotations import elementary_matrices

_ROT = ("rx", "ry", "rz")
_TRANS = ("tx", "ty", "tz")


def _to_rad(values: np.ndarray, unit: str) -> np.ndarray:
    unit = unit.lower()
    if unit.startswith("deg"):
        return np.deg2rad(values)
    if unit.startswith("rad"):
        return np.asarray(values, dtype=float)
    raise MusclemotionError(f"unknown angle unit {unit!r} (expected deg or rad)")


def _right_rotate(a: np.ndarray, axis: str, cs: np.ndarray, sn: np.ndarray,
                  tmp_q: np.ndarray, tmp_r: np.ndarray) -> None:
    """In place ``A <- A @ E(axis, angle)`` for ``a`` stored as ``[3 column, 3 row, F]``.

    ``E`` only mixes two columns: ``q' = q cos + r sin``, ``r' = r cos - q sin``.
    """
    k = "xyz".index(axis)
    q, r = (k + 1) % 3, (k + 2) % 3
    np.multiply(a[q], sn, out=tmp_q)
    np.multiply(a[r], sn, out=tmp_r)
    a[q] *= cs
    a[q] += tmp_r
    a[r] *= cs
    a[r] -= tmp_q


def joint_parents(skeleton: Skeleton) -> np.ndarray:
    """``[J]`` parent joint index of every joint (root -1; bone i is joint i + 1)."""
    par = np.asarray(skeleton.parents, dtype=np.int64)
    return np.concatenate([[-1], par + 1]).astype(np.int64)


def bone_depths(skeleton: Skeleton) -> np.ndarray:
    """``[B]`` depth of each bone below the root (children of the root: 1)."""
    par = np.asarray(skeleton.parents, dtype=np.int64)
    depth = np.zeros(len(par), dtype=np.int64)
    for i, p in enumerate(par):  # breadth-first: parents come first
        if p >= i:
            raise MusclemotionError(
                f"skeleton bones are not in breadth-first order (bone {i} has parent {p})",
                file=skeleton.source)
        depth[i] = 1 if p < 0 else depth[p] + 1
    return depth


def _xyz_matrix(xyz: np.ndarray, order: str, unit: str) -> np.ndarray:
    """Rotation of angles given as (x, y, z) values, composed in ``order`` (e.g. "ZYX")."""
    order = order.lower()
    ang = _to_rad(np.array([xyz["xyz".index(a)] for a in order], dtype=float), unit)
    out = np.eye(3)
    for a, th in zip(order, ang, strict=True):
        out = elementary_matrices(th, a) @ out
    return out


def axis_matrices(skeleton: Skeleton) -> np.ndarray:
    """``[B, 3, 3]`` the ``C`` matrix of every bone (its ``axis`` in its axis order)."""
    if not skeleton.bones:
        return np.zeros((0, 3, 3))
    out = np.empty((len(skeleton.bones), 3, 3))
    for i, b in enumerate(skeleton.bones):
        out[i] = _xyz_matrix(np.asarray(b.axis, dtype=float), b.axis_order,
                             skeleton.units.angle)
    return out


def _split_channels(skeleton: Skeleton, motion: Motion) -> dict[str, list[tuple[int, str]]]:
    """Columns of each bone (and ``"root"``), validated against the skeleton."""
    names = set(skeleton.bone_names)
    per: dict[str, list[tuple[int, str]]] = {}
    for c, (bone, dof) in enumerate(motion.channels):
        dof = dof.lower()
        if bone != "root" and bone not in names:
            raise MusclemotionError(f"motion has channels for bone {bone!r}, which the "
                                    f"skeleton does not have", file=motion.source)
        if dof not in _ROT + _TRANS + ("l",):
            raise MusclemotionError(f"motion channel {bone} {dof!r} is not a dof "
                                    f"(rx ry rz tx ty tz l)", file=motion.source)
        per.setdefault(bone, []).append((c, dof))
    return per


def forward_kinematics(skeleton: Skeleton, motion: Motion, *, units: str = "asf") -> Poses:
    """Pose ``skeleton`` in every frame of ``motion`` (see the module docstring).

    Returns :class:`Poses` with global ``rotations``/``axes`` ``[F, J, 3, 3]`` and
    ``starts``/``ends`` ``[F, J, 3]``, in ASF length units (``units="asf"``) or metres
    (``units="m"``); joint 0 is the root, joint i + 1 is ``skeleton.bones[i]``.
    Raises :class:`MusclemotionError` for a motion channel naming an unknown bone or dof,
    or an unknown ``units``.
    """
    if units not in ("asf", "m"):
        raise MusclemotionError(f"units must be 'asf' or 'm', got {units!r}")
    vals = np.asarray(motion.values, dtype=float)
    n_frames = vals.shape[0]
    n_bones = len(skeleton.bones)
    n_joints = n_bones + 1
    per = _split_channels(skeleton, motion)

    # --- root ---
    root_ch = {d: c for c, d in per.get("root", [])}
    root = skeleton.root
    pos = np.broadcast_to(np.asarray(root.position, dtype=float), (n_frames, 3)).copy()
    for k, d in enumerate(_TRANS):
        if d in root_ch:
            pos[:, k] += vals[:, root_ch[d]]
    # Storage is component-major, frames last: rotations/axes [J, 3 (column), 3 (row), F],
    # positions [J, 3, F], so each per-bone product is one BLAS call on contiguous rows;
    # the Poses get [F, J, ...] views of it (transposed, not copied).
    rot_s = np.empty((n_joints, 3, 3, n_frames))
    axes_s = np.empty((n_joints, 3, 3, n_frames))
    starts_s = np.empty((n_joints, 3, n_frames))
    ends_s = np.empty((n_joints, 3, n_frames))
    tmp_q = np.empty((3, n_frames))
    tmp_r = np.empty((3, n_frames))
    # root: R = E(orientation) @ E(channels), both in root.axis order (first letter first)
    raxis = root.axis.lower()
    orient = _xyz_matrix(np.asarray(root.orientation, dtype=float), raxis,
                         skeleton.units.angle)
    a = rot_s[0]
    a[...] = orient.T[:, :, None]                           # [column, row] of orient
    for ax in reversed(raxis):
        d = "r" + ax
        if d in root_ch:
            ang = _to_rad(vals[:, root_ch[d]], motion.angle_unit)
            _right_rotate(a, ax, np.cos(ang), np.sin(ang), tmp_q, tmp_r)
    axes_s[0] = a
    starts_s[0] = pos.T
    ends_s[0] = pos.T

    if n_bones:
        # Chain on the axis frames A = R @ C:  A_i = A_p @ (C_p^T C_i) @ M_i, so the only
        # per-frame products are the elementary rotations of M (two-column updates);
        # R_i = A_i @ C_i^T and the end offset A_i @ (C_i^T d l) use constant matrices.
        cmat = axis_matrices(skeleton)                      # [B, 3, 3]
        cpar = np.concatenate([np.eye(3)[None], cmat])      # C of every joint (root: I)
        dirs = np.stack([np.asarray(b.direction, dtype=float) for b in skeleton.bones])
        lengths = np.array([float(b.length) for b in skeleton.bones])
        par_j = joint_parents(skeleton)[1:]
        bone_depths(skeleton)                               # validates breadth-first order
        rot_cols = [c for c, (b, d) in enumerate(motion.channels)
                    if b != "root" and d.lower() in _ROT]
        col_pos = {c: n for n, c in enumerate(rot_cols)}
        ang = _to_rad(vals[:, rot_cols].T, motion.angle_unit)          # [Cr, F]
        cos, sin = np.cos(ang), np.sin(ang)
        eye = np.eye(3)
        for i, b in enumerate(skeleton.bones):
            j, p = i + 1, par_j[i]
            ci = cmat[i]
            a = axes_s[j]                                   # [3 col, 3 row, F], in place
            a2 = a.reshape(3, -1)
            if np.array_equal(cpar[p], ci):                 # same axis frame as the parent
                a[...] = axes_s[p]
            else:
                d_i = cpar[p].T @ ci
                # columns of A_p D_i: column k = sum_m D[m, k] * column m of A_p
                np.matmul(d_i.T, axes_s[p].reshape(3, -1), out=a2)
            chans = per.get(b.name, [])
            if motion.force_all_3dof:                       # x, y, z order: M = Rz Ry Rx
                chans = sorted(chans, key=lambda cd: _ROT.index(cd[1]) if cd[1] in _ROT else -1)
            t = None
            stretch = None
            if any(d in _TRANS for _, d in chans):
                t = np.zeros((3, n_frames))
                base = a.copy()                             # R_p C_i, for translations
            for c, d in reversed(chans):                    # M = E_last ... E_first
                if d in _ROT:
                    _right_rotate(a, d[1], cos[col_pos[c]], sin[col_pos[c]], tmp_q, tmp_r)
                elif d in _TRANS:
                    t[_TRANS.index(d)] += vals[:, c]
                else:
                    stretch = vals[:, c] if stretch is None else stretch + vals[:, c]
            if np.array_equal(ci, eye):
                rot_s[j] = a
            else:
                np.matmul(ci, a2, out=rot_s[j].reshape(3, -1))
            end = ends_s[j]
            np.matmul((ci.T @ (dirs[i] * lengths[i])), a2, out=end.reshape(-1))
            end += ends_s[p]
            if stretch is not None:
                end += ((ci.T @ dirs[i]) @ a2).reshape(3, n_frames) * stretch
            if t is not None:
                end += (base * t[:, None, :]).sum(axis=0)
            starts_s[j] = ends_s[p]

    rotations = rot_s.transpose(3, 0, 2, 1)
    axes_out = axes_s.transpose(3, 0, 2, 1)
    starts = starts_s.transpose(2, 0, 1)
    ends = ends_s.transpose(2, 0, 1)
    scale, rule = scale_to_metres(skeleton)
    if units == "m":
        starts *= scale
        ends *= scale
    return Poses(
        joint_names=skeleton.joint_names, parents=joint_parents(skeleton),
        rotations=rotations, axes=axes_out, starts=starts, ends=ends,
        frame_numbers=np.asarray(motion.frame_numbers, dtype=np.int64),
        fps=float(motion.fps), units=units, scale_used=float(scale), scale_rule=rule)


def zero_motion(skeleton: Skeleton, n_frames: int = 1, *, fps: float = 120.0) -> Motion:
    """A motion of ``n_frames`` frames with no channels (every dof at 0)."""
    return Motion(values=np.zeros((n_frames, 0)), channels=(),
                  frame_numbers=np.arange(1, n_frames + 1, dtype=np.int64),
                  angle_unit=skeleton.units.angle, fps=fps)


def rest_pose(skeleton: Skeleton, *, units: str = "asf") -> Poses:
    """The skeleton with every channel at zero: one frame (frame number 1).

    Each bone's end is its start plus ``direction * length`` (rotated by the root
    ``orientation`` if that is not zero); lengths in ASF units or metres (``units="m"``).
    """
    return forward_kinematics(skeleton, zero_motion(skeleton), units=units)
