"""BVH export: the ASF skeleton and AMC motion as a Biovision hierarchy, exactly.

Mapping (ASF bones are segments; BVH joints are points with a rotation):

* The BVH ``ROOT`` is the ASF root: ``OFFSET 0 0 0`` and six channels
  ``Xposition Yposition Zposition Zrotation Yrotation Xrotation`` holding its world
  position (``root.position`` + translation channels) and its rotation.
* ASF bone i becomes the BVH joint of the same name placed at the bone's START (its
  parent's end) and carrying the bone's rotation.  A BVH joint's ``OFFSET`` is measured
  from its parent joint, which sits at the parent bone's start, so the OFFSET of bone i's
  joint is the parent bone's rest vector ``direction * length`` (zero for children of
  the root, and for children of zero-length bones).  Bone i's END is therefore where its
  children's joints sit; a leaf bone gets an ``End Site`` at ``direction * length``.
  Siblings share one offset, as in the ASF.
* Every bone joint has ``Zrotation Yrotation Xrotation`` channels (degrees; the BVH rule
  is that the listed order composes as ``Rz @ Ry @ Rx``, the first listed outermost):
  the joint's rotation relative to its parent joint, ``R_parent^T @ R`` from our forward
  kinematics, decomposed exactly (to rounding).  A BVH reader composing
  ``world = world_parent @ T(offset) @ rotation`` then reproduces our FK positions.
* Bones with translation or ``l`` channels (rare, never in CMU files): their children's
  joints (or, for a leaf, an extra joint ``<name>_end``) get ``OFFSET 0 0 0`` and
  ``Xposition Yposition Zposition`` channels holding the per-frame offset in the
  parent joint's frame, so readers that add position channels to the OFFSET and readers
  that replace it agree.
* Lengths are metres (``units="m"``, the skeleton's :func:`scale_to_metres`) or ASF
  units (``units="asf"``); ``Frame Time`` is ``1 / fps`` seconds.
"""

from __future__ import annotations

import os

import numpy as np

from ..atomic import atomic_open
from ..errors import MusclemotionError
from ..motion import Motion
from ..skeleton import Skeleton

_NUM = "%.12g"


def _fmt3(v: np.ndarray) -> str:
    return " ".join(_NUM % float(x) for x in v)


def format_bvh(skeleton: Skeleton, motion: Motion, *, units: str = "m",
               frames: slice | None = None) -> str:
    """The BVH text for ``skeleton`` posed by ``motion`` (see the module docstring).

    ``frames``: a slice of 0-based frame indices (``None`` = all; a step k writes every
    k-th frame with ``Frame Time`` k / fps).  Raises
    :class:`MusclemotionError` for bad ``units``, an empty selection, or anything
    :func:`~musclemotion.kinematics.forward_kinematics` rejects.
    """
    from ..kinematics import forward_kinematics, matrices_to_euler

    if units not in ("m", "asf"):
        raise MusclemotionError(f"units must be 'm' or 'asf', got {units!r}")
    fps = float(motion.fps)
    if frames is not None:
        if frames.step is not None and frames.step < 1:
            raise MusclemotionError(f"frames must run forwards (step >= 1), got {frames}")
        motion = motion.select(frames)
        if frames.step not in (None, 1):
            fps /= frames.step                            # every k-th frame: fps / k
    if motion.n_frames == 0:
        raise MusclemotionError("no frames to write", file=motion.source)
    if not fps > 0:
        raise MusclemotionError(f"frame rate must be positive, got {fps}")
    poses = forward_kinematics(skeleton, motion, units=units)
    bad = ~np.all(np.isfinite(np.asarray(poses.ends)), axis=(1, 2))
    if bad.any():
        nums = np.asarray(motion.frame_numbers)[bad]
        raise MusclemotionError(
            f"{int(bad.sum())} frame(s) have values that are not finite (first: frame "
            f"{int(nums[0])}); BVH cannot hold them", file=motion.source)
    n_f = poses.n_frames
    bones = skeleton.bones
    par = [int(p) for p in skeleton.parents]
    children: dict[int, list[int]] = {-1: []}
    for i, p in enumerate(par):
        children.setdefault(p, []).append(i)
    scale = poses.scale_used if units == "m" else 1.0
    moving = {b.name for b in bones} & {
        bone for bone, d in motion.channels if d.lower() in ("tx", "ty", "tz", "l")}
    rot = np.asarray(poses.rotations)

    lines = ["HIERARCHY"]
    columns: list[np.ndarray] = []          # per-frame channel blocks, in file order

    def local_euler_deg(j: int, pj: int) -> np.ndarray:
        q = np.swapaxes(rot[:, pj], -1, -2) @ rot[:, j]
        xyz = np.rad2deg(matrices_to_euler(q, "xyz"))     # q = Rz(z) Ry(y) Rx(x)
        return xyz[:, ::-1]                               # Zrotation Yrotation Xrotation

    def moving_offset(i: int) -> np.ndarray:
        """[F, 3] end of bone i minus its start, in bone i's joint frame."""
        j = i + 1
        v = np.asarray(poses.ends[:, j] - poses.starts[:, j])
        return (np.swapaxes(rot[:, j], -1, -2) @ v[..., None])[..., 0]

    def emit_joint(i: int, depth: int) -> None:
        ind = "  " * depth
        b = bones[i]
        p = par[i]
        j, pj = i + 1, p + 1
        parent_moving = p >= 0 and bones[p].name in moving
        lines.append(f"{ind}JOINT {b.name}")
        lines.append(f"{ind}{{")
        if parent_moving:
            lines.append(f"{ind}  OFFSET 0 0 0")
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition "
                         f"Zrotation Yrotation Xrotation")
            columns.append(moving_offset(p))
        else:
            off = (np.asarray(bones[p].direction) * bones[p].length * scale
                   if p >= 0 else np.zeros(3))
            lines.append(f"{ind}  OFFSET {_fmt3(off)}")
            lines.append(f"{ind}  CHANNELS 3 Zrotation Yrotation Xrotation")
        columns.append(local_euler_deg(j, pj))
        kids = children.get(i, [])
        for k in kids:
            emit_joint(k, depth + 1)
        if not kids:
            if b.name in moving:
                lines.append(f"{ind}  JOINT {b.name}_end")
                lines.append(f"{ind}  {{")
                lines.append(f"{ind}    OFFSET 0 0 0")
                lines.append(f"{ind}    CHANNELS 6 Xposition Yposition Zposition "
                             f"Zrotation Yrotation Xrotation")
                columns.append(moving_offset(i))
                columns.append(np.zeros((n_f, 3)))
                lines.extend([f"{ind}    End Site", f"{ind}    {{",
                              f"{ind}      OFFSET 0 0 0", f"{ind}    }}", f"{ind}  }}"])
            else:
                end = np.asarray(b.direction) * b.length * scale
                lines.extend([f"{ind}  End Site", f"{ind}  {{",
                              f"{ind}    OFFSET {_fmt3(end)}", f"{ind}  }}"])
        lines.append(f"{ind}}}")

    lines.append("ROOT root")
    lines.append("{")
    lines.append("  OFFSET 0 0 0")
    lines.append("  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
    columns.append(np.asarray(poses.ends[:, 0]))
    xyz = np.rad2deg(matrices_to_euler(rot[:, 0], "xyz"))
    columns.append(xyz[:, ::-1])
    for k in children.get(-1, []):
        emit_joint(k, 1)
    if not children.get(-1):
        lines += ["  End Site", "  {", "    OFFSET 0 0 0", "  }"]
    lines.append("}")
    lines.append("MOTION")
    lines.append(f"Frames: {n_f}")
    lines.append(f"Frame Time: {1.0 / fps!r}")
    data = np.ascontiguousarray(np.concatenate(columns, axis=1))
    data[data == 0] = 0.0                                 # no "-0" in the file
    row = " ".join([_NUM] * data.shape[1]) + "\n"
    body = (row * n_f) % tuple(data.ravel().tolist())     # one formatting pass, no loop
    return "\n".join(lines) + "\n" + body


def write_bvh(skeleton: Skeleton, motion: Motion, path: str | os.PathLike[str], *,
              units: str = "m", frames: slice | None = None) -> None:
    """Write ``skeleton`` + ``motion`` as BVH to ``path`` atomically (temp file + rename).

    ``units``: ``"m"`` (metres, default) or ``"asf"`` (the file's length unit);
    ``frames``: slice of 0-based frame indices.  See :func:`format_bvh` and the module
    docstring for the exact mapping.
    """
    text = format_bvh(skeleton, motion, units=units, frames=frames)
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)
