"""Arm motions from anatomical angles, for any CMU-style skeleton.

:func:`arm_motion` turns shoulder abduction/flexion, humeral rotation and elbow flexion
(degrees, per frame) into the AMC channel values of the ``*humerus`` and ``*radius``
bones, by inverse kinematics of the rotations (exact, not fitted):

1. The *hanging reference* of an arm: humerus along -y (straight down), elbow straight,
   palm forward, so that the elbow flexion axis is the lateral axis -x (a positive
   rotation about -x swings the forearm forward and up).  ``R0`` rotates the
   skeleton's rest pose of the arm into it: it maps the rest humerus ``direction`` to
   -y and the radius's rest flexion axis (its local x axis, the only rotation CMU's
   ``radius`` has) to -x.  This fixes the humeral twist so elbow flexion is a pure
   ``rx`` of the radius, positive = flexion (as CMU's limits ``(-10 170)`` expect).
2. Anatomical shoulder rotation, in the thorax frame (x = subject's left, y up,
   z forward; the ASF rest frame of CMU data), applied to the hanging arm in this
   order: humeral rotation about the long axis, then abduction about the forward axis
   (raising the arm sideways in the frontal plane), then flexion about the lateral
   axis (raising it forward in the sagittal plane)::

       A = Rot(-x, flexion) @ Rot(s z, abduction) @ Rot(-s y, humeral_rotation)

   with ``s = +1`` for the left arm and ``-1`` for the right (the left mirrors the
   right).  Positive humeral rotation is *internal* (with the elbow at 90 deg the hand
   swings towards the belly).
3. Desired global rotations: humerus ``T A R0``, radius ``T A R0 Rot(a, elbow)`` with
   ``a`` the radius's rest x axis, which ``R0`` maps to -x (exactly when the skeleton's
   elbow axis is perpendicular to its humerus, as in our sample; real CMU files are off
   by up to ~0.005 deg); ``T`` = the thorax's rotation, which cancels as every other
   bone is at zero.  Local
   dof rotation ``M = C^-1 R_parent^-1 R C`` (``C`` = the bone's ``axis`` matrix),
   decomposed into the bone's own ``dof`` order with scipy; angles are unwrapped along
   the frames so they do not jump by 360 deg.

Every other channel is zero (root rotation zero; root translation as given).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MusclemotionError
from ..kinematics.forward import axis_matrices
from ..kinematics.rotations import elementary_matrices, euler_matrices, matrices_to_euler
from ..motion import Motion
from ..skeleton import Skeleton

_ROT = ("rx", "ry", "rz")
#: largest angle (radians) by which a bone's dofs may miss the wanted rotation
_EXACT_RAD = 1e-6


@dataclass(frozen=True)
class ArmAngles:
    """Anatomical angles of one arm, degrees, each a scalar or an ``[F]`` array.

    All zero = arm hanging at the side, elbow straight, palm forward.

    Attributes:
        shoulder_abduction_deg: raises the arm sideways in the frontal plane
            (90 = horizontal, lateral).
        shoulder_flexion_deg: raises the arm forward in the sagittal plane
            (90 = horizontal, forward), applied after abduction.
        elbow_flexion_deg: brings the forearm forward and up (90 = forearm
            perpendicular to the humerus, pointing forward when the arm hangs).
        humeral_rotation_deg: rotation about the humerus' long axis, positive internal.
        forearm_pronation_deg: forearm twist about its long axis, positive = pronation
            (0 = palm forward with the arm hanging); set on the ``{l,r}wrist`` bone,
            whose ``ry`` carries the twist in CMU skeletons.
    """

    shoulder_abduction_deg: np.ndarray | float = 0.0
    shoulder_flexion_deg: np.ndarray | float = 0.0
    elbow_flexion_deg: np.ndarray | float = 0.0
    humeral_rotation_deg: np.ndarray | float = 0.0
    forearm_pronation_deg: np.ndarray | float = 0.0

    def arrays(self, n_frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The four angles broadcast to ``[n_frames]``, radians (abd, flex, elbow, rot)."""
        out = []
        for v in (self.shoulder_abduction_deg, self.shoulder_flexion_deg,
                  self.elbow_flexion_deg, self.humeral_rotation_deg):
            a = np.asarray(v, dtype=float)
            if a.ndim > 1:
                raise ValueError(f"arm angles must be scalars or [F] arrays, got {a.shape}")
            out.append(np.deg2rad(np.broadcast_to(a, (n_frames,))))
        return out[0], out[1], out[2], out[3]

    def n_frames(self) -> int:
        """The frame count these angles imply (1 if all are scalars)."""
        sizes = {np.asarray(v).size for v in (self.shoulder_abduction_deg,
                                              self.shoulder_flexion_deg,
                                              self.elbow_flexion_deg,
                                              self.humeral_rotation_deg,
                                              self.forearm_pronation_deg)
                 if np.asarray(v).ndim == 1}
        if len(sizes) > 1:
            raise ValueError(f"arm angle arrays have different lengths {sorted(sizes)}")
        return sizes.pop() if sizes else 1


def _axis_angle(axis: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """``[F, 3, 3]`` rotations by ``angle_rad[F]`` about the fixed unit ``axis``."""
    from scipy.spatial.transform import Rotation

    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return Rotation.from_rotvec(angle_rad[:, None] * axis[None, :]).as_matrix()


def _frame_from(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Orthonormal frame (columns) from direction ``u`` and a second direction ``v``."""
    u = u / np.linalg.norm(u)
    v = v - (v @ u) * u
    n = np.linalg.norm(v)
    if n < 1e-9:
        raise ValueError("the two directions are parallel")
    v = v / n
    return np.stack([u, v, np.cross(u, v)], axis=1)


def hanging_reference(skeleton: Skeleton, side: str) -> np.ndarray:
    """``R0`` (3x3): the rotation taking ``side``'s rest arm to the hanging reference.

    It maps the rest direction of ``{l,r}humerus`` to -y and the rest flexion axis of
    ``{l,r}radius`` (its local x axis in the rest pose, made perpendicular to the humerus)
    to -x.  ``side`` is ``"l"`` or ``"r"``.
    """
    hum = skeleton.bone(f"{side}humerus")
    rad_i = skeleton.index(f"{side}radius")
    c_rad = axis_matrices(skeleton)[rad_i]
    try:
        rest = _frame_from(np.asarray(hum.direction, float), c_rad[:, 0])
    except ValueError:
        raise MusclemotionError(
            f"{side}radius rotates about its own length (its axis x is along "
            f"{side}humerus), so elbow flexion cannot be expressed",
            file=skeleton.source, line=skeleton.bone(f"{side}radius").line or None) from None
    target = _frame_from(np.array([0.0, -1.0, 0.0]), np.array([-1.0, 0.0, 0.0]))
    return target @ rest.T


def shoulder_rotation(side: str, abduction_rad: np.ndarray, flexion_rad: np.ndarray,
                      rotation_rad: np.ndarray) -> np.ndarray:
    """``[F, 3, 3]`` anatomical shoulder rotation ``A`` in the thorax frame (see module).

    Angles in radians, ``[F]`` each; ``side`` ``"l"`` or ``"r"``.
    """
    s = 1.0 if side == "l" else -1.0
    flex = elementary_matrices(-flexion_rad, "x")          # Rot(-x, flexion)
    abd = elementary_matrices(s * abduction_rad, "z")       # Rot(s z, abduction)
    rot = elementary_matrices(-s * rotation_rad, "y")       # Rot(-s y, rotation)
    return flex @ abd @ rot


def dof_values(skeleton: Skeleton, bone: str, local: np.ndarray) -> np.ndarray:
    """Channel values ``[F, len(dof)]`` of ``bone`` whose rotation ``C M C^-1`` has
    ``M = local`` (``[F, 3, 3]``), in the bone's ``dof`` order and the skeleton's angle
    unit; translation/``l`` dofs are 0.

    Raises :class:`MusclemotionError` if the bone's rotation dofs cannot reproduce
    ``local`` (to 1e-6 rad), e.g. a 1-dof elbow asked to twist.
    """
    b = skeleton.bone(bone)
    rot = [d for d in b.dof if d in _ROT]
    order = "".join(d[1] for d in rot)
    full = order + "".join(a for a in "xyz" if a not in order)
    if len(set(order)) != len(order):
        raise MusclemotionError(f"bone {bone} repeats a rotation dof ({' '.join(b.dof)})",
                                file=skeleton.source, line=b.line or None)
    ang = matrices_to_euler(local, full)[:, : len(order)]
    ang = np.unwrap(ang, axis=0) if len(ang) else ang
    back = euler_matrices(ang, order)
    # angle of the residual rotation back^T local
    tr = np.einsum("fji,fji->f", back, local)
    err = float(np.max(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0)), initial=0.0))
    if err > _EXACT_RAD:
        raise MusclemotionError(
            f"bone {bone} (dof {' '.join(b.dof) or 'none'}) cannot make the wanted "
            f"rotation: off by {np.rad2deg(err):.3g} deg", file=skeleton.source,
            line=b.line or None)
    if skeleton.units.angle.lower().startswith("deg"):
        ang = np.rad2deg(ang)
    out = np.zeros((local.shape[0], len(b.dof)))
    for k, d in enumerate(rot):
        out[:, b.dof.index(d)] = ang[:, k]
    return out


def motion_channels(skeleton: Skeleton) -> tuple[tuple[str, str], ...]:
    """Every channel of a fully specified motion: the root's ``order`` tokens (lower-case),
    then each bone's dofs, bones in :attr:`Skeleton.bones` order."""
    chans = [("root", t.lower()) for t in skeleton.root.order]
    for b in skeleton.bones:
        chans.extend((b.name, d) for d in b.dof)
    return tuple(chans)


def arm_local_rotations(skeleton: Skeleton, side: str, angles: ArmAngles,
                        n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Local dof rotations ``M`` (``[F, 3, 3]`` each) of ``{side}humerus`` and
    ``{side}radius`` for ``angles`` (every other bone at zero)."""
    abd, flex, elbow, rot = angles.arrays(n_frames)
    cmat = axis_matrices(skeleton)
    ih, ir = skeleton.index(f"{side}humerus"), skeleton.index(f"{side}radius")
    if skeleton.parents[ir] != ih:
        raise MusclemotionError(f"{side}radius is not a child of {side}humerus",
                                file=skeleton.source)
    r0 = hanging_reference(skeleton, side)
    a = shoulder_rotation(side, abd, flex, rot)
    c_h, c_r = cmat[ih], cmat[ir]
    r_hum = a @ r0                                                   # thorax frame
    # the elbow turns about the radius's own rest x axis (R0 maps it to -x, up to the
    # skeleton's own tiny non-orthogonality), so M of the radius is exactly Rx(elbow)
    r_rad = r_hum @ _axis_angle(c_r[:, 0], elbow)
    m_hum = c_h.T @ r_hum @ c_h                                      # R_parent = T
    m_rad = c_r.T @ np.swapaxes(r_hum, -1, -2) @ r_rad @ c_r        # R_parent = humerus
    return m_hum, m_rad


def wrist_twist_values(skeleton: Skeleton, side: str, pronation_deg: np.ndarray
                       ) -> tuple[str, np.ndarray] | None:
    """``(wrist bone, channel values [F, len(dof)])`` that twist ``side``'s forearm by
    ``pronation_deg`` [F] (degrees, + = pronation): a turn of ``{side}wrist`` about its
    rest direction (elbow -> wrist), by ``-pronation`` on the right and ``+pronation`` on
    the left (the right forearm pronates turning counter-clockwise seen from the elbow
    looking towards the hand, i.e. positively about the proximal direction; the left
    mirrors it).  ``None`` when the skeleton has no wrist
    bone continuing ``{side}radius``.  Raises :class:`MusclemotionError` when the wrist's
    dofs cannot turn about its length."""
    try:
        iw, ir = skeleton.index(f"{side}wrist"), skeleton.index(f"{side}radius")
    except KeyError:
        return None
    if skeleton.parents[iw] != ir:
        return None
    b = skeleton.bones[iw]
    d = np.asarray(b.direction, dtype=float)
    ang = np.deg2rad(np.asarray(pronation_deg, dtype=float)) * (-1.0 if side == "r" else 1.0)
    c = axis_matrices(skeleton)[iw]
    rot = [k for k, dof in enumerate(b.dof) if dof in _ROT]
    if len(rot) == 1:           # CMU: one dof (ry), about an axis along the bone to ~1e-3 deg
        e = c[:, "xyz".index(b.dof[rot[0]][1])]
        cos = float(e @ d) / float(np.linalg.norm(d))
        if abs(cos) < np.cos(np.deg2rad(5.0)):
            raise MusclemotionError(f"bone {b.name} turns about an axis "
                                    f"{np.rad2deg(np.arccos(min(abs(cos), 1.0))):.3g} deg "
                                    "off its length: cannot carry the forearm twist",
                                    file=skeleton.source, line=b.line or None)
        out = np.zeros((len(ang), len(b.dof)))
        out[:, rot[0]] = np.sign(cos) * ang
        if skeleton.units.angle.lower().startswith("deg"):
            out = np.rad2deg(out)
        return b.name, out
    local = _axis_angle(c.T @ d, ang)                 # R = R_parent C M C^-1, R_parent = I
    return b.name, dof_values(skeleton, b.name, local)


def arm_motion(skeleton: Skeleton, *, fps: float = 120.0, right: ArmAngles | None = None,
               left: ArmAngles | None = None,
               root_translation: np.ndarray | None = None) -> Motion:
    """A :class:`Motion` that poses both arms of ``skeleton`` at the given anatomical
    angles (degrees, see :class:`ArmAngles` and the module docstring), frame by frame.

    ``right``/``left`` default to hanging arms; ``root_translation`` is ``[F, 3]`` in ASF
    length units (the root's tx, ty, tz channels; default 0).  F comes from the arrays
    given (scalars broadcast; 1 frame if there are none).  Frames are numbered from 1
    at ``fps`` frames per second.  Channels: every dof of the skeleton (fully specified),
    all zero except the humerus and radius rotations, the wrist's twist (when
    ``forearm_pronation_deg`` is not zero) and the root translation.

    Raises :class:`MusclemotionError` if the skeleton lacks ``{l,r}humerus``/``{l,r}radius``
    or their dofs cannot make the rotation.
    """
    right = right or ArmAngles()
    left = left or ArmAngles()
    n, values, col = blank_values(skeleton, (right.n_frames(), left.n_frames()),
                                  root_translation)
    for name in ("lhumerus", "lradius", "rhumerus", "rradius"):
        try:
            skeleton.index(name)
        except KeyError:
            raise MusclemotionError(f"skeleton has no bone {name} (arm_motion needs a "
                                    f"CMU-style arm)", file=skeleton.source) from None
    for side, angles in (("r", right), ("l", left)):
        m_hum, m_rad = arm_local_rotations(skeleton, side, angles, n)
        for bone, m in ((f"{side}humerus", m_hum), (f"{side}radius", m_rad)):
            b = skeleton.bone(bone)
            vals = dof_values(skeleton, b.name, m)
            for k, d in enumerate(b.dof):
                values[:, col[b.name, d]] = vals[:, k]
        pron = np.broadcast_to(np.asarray(angles.forearm_pronation_deg, dtype=float), (n,))
        if np.any(pron != 0.0):
            twist = wrist_twist_values(skeleton, side, pron)
            if twist is None:
                raise MusclemotionError(f"skeleton has no {side}wrist continuing "
                                        f"{side}radius to carry the forearm twist",
                                        file=skeleton.source)
            for k, d in enumerate(skeleton.bone(twist[0]).dof):
                values[:, col[twist[0], d]] = twist[1][:, k]
    return values_motion(skeleton, values, fps)


def blank_values(skeleton: Skeleton, sizes: tuple[int, ...],
                 root_translation: np.ndarray | None
                 ) -> tuple[int, np.ndarray, dict[tuple[str, str], int]]:
    """The frame count F (from the angle sets' ``sizes`` and ``root_translation``
    ``[F, 3]``; 1 broadcasts), ``[F, C]`` zero values of every channel of ``skeleton``
    (:func:`motion_channels`) with the root translation filled in, and each channel's
    column."""
    sizes_set = set(sizes)
    if root_translation is not None:
        root_translation = np.asarray(root_translation, dtype=float)
        if root_translation.ndim != 2 or root_translation.shape[1] != 3:
            raise ValueError(f"root_translation must be [F, 3], got {root_translation.shape}")
        sizes_set.add(root_translation.shape[0])
    sizes_set.discard(1)
    if len(sizes_set) > 1:
        raise ValueError(f"inputs have different frame counts {sorted(sizes_set)}")
    n = sizes_set.pop() if sizes_set else 1
    channels = motion_channels(skeleton)
    values = np.zeros((n, len(channels)))
    col = {c: i for i, c in enumerate(channels)}
    if root_translation is not None:
        for k, t in enumerate(("tx", "ty", "tz")):
            if ("root", t) in col:
                values[:, col["root", t]] = np.broadcast_to(root_translation[:, k], (n,))
    return n, values, col


def values_motion(skeleton: Skeleton, values: np.ndarray, fps: float) -> Motion:
    """A fully specified :class:`Motion` of ``values`` ``[F, C]`` over
    :func:`motion_channels`, frames numbered from 1 at ``fps``."""
    return Motion(values=values, channels=motion_channels(skeleton),
                  frame_numbers=np.arange(1, values.shape[0] + 1, dtype=np.int64),
                  angle_unit="deg" if skeleton.units.angle.lower().startswith("deg")
                  else "rad",
                  fps=float(fps), bone_order=("root", *(b.name for b in skeleton.bones if b.dof)),
                  fully_specified=True)
