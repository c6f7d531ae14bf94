"""Leg motions from anatomical angles, for any CMU-style skeleton.

:func:`leg_motion` turns hip flexion/abduction/rotation, knee flexion and ankle
dorsiflexion (degrees, per frame) into the AMC channel values of the ``*femur``,
``*tibia``, ``*foot`` and ``*toes`` bones by inverting the ASF rotations (local dof
rotation ``M = C^-1 R_parent^-1 R C``, ``C`` = the bone's ``axis`` matrix), so that the
anatomical frames of :func:`musclemotion.anatomy.pose_anatomy` take the angles as the
LaiUhlrich2022 model defines them.  The root and every other channel stay at zero, so
the pelvis keeps its ASF rest orientation; all zero = anatomical standing (femur
vertical, knee straight, foot flat: every leg frame parallel to the pelvis), whatever
the skeleton's rest pose (CMU's femurs point 20 deg outward at rest).

* hip (``femur``, three rotation dofs: exact): the femur frame in the pelvis frame is
  ``Rz(flexion) @ Rx(adduction) @ Ry(rotation)`` (the model's ``hip_r``: body-fixed
  z, x, y; adduction = -abduction; positive rotation = internal), mirrored on the left;
* knee (``tibia``): with one rotation dof (CMU) the dof is solved (Newton, all frames at
  once) so that the knee angle -- the twist of the tibia frame about the model's knee
  axis, :func:`musclemotion.anatomy.knee_flexion_rad` -- equals the wanted flexion to
  1e-10 rad; the knee hinge of the skeleton is within a few degrees of the model's
  axis, so the rest of the relative rotation is the small swing that leaves; with three
  dofs the tibia is turned exactly about the model's knee axis;
* ankle (``foot``): the talus frame should turn by the dorsiflexion about the model's
  (oblique) ankle axis in the tibia frame; with three dofs it does exactly; with two
  (CMU ``rx rz``) the two angles come as close as they can (the smallest residual
  rotation, found by alternating exact one-angle optima from the solution that aims the
  ankle -> ball line exactly): on the shared CMU/HDM05 skeletons the residual is at most
  ~3 deg over -40..25 deg and any hip/knee angle (1 deg at neutral), on the shipped
  sample (whose ``rz`` runs along the foot) ~9 deg;
* toes: the single dof (CMU ``rx``) that best lines the toes bone up with the model's
  toes (+x of the calcaneus frame, i.e. toes straight).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..anatomy import calibrate, knee_angle_rad
from ..anatomy import model as anat_model
from ..errors import MusclemotionError
from ..kinematics import rest_pose
from ..kinematics.forward import axis_matrices
from ..kinematics.rotations import elementary_matrices
from ..motion import Motion
from ..skeleton import Skeleton
from .arm import _axis_angle, blank_values, dof_values, values_motion

_ROT = ("rx", "ry", "rz")
_AXIS = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class LegAngles:
    """Anatomical angles of one leg, degrees, each a scalar or an ``[F]`` array (the
    LaiUhlrich2022 coordinates; all zero = standing, femur vertical, knee straight,
    foot flat).

    Attributes:
        hip_flexion_deg: thigh forward (90 = horizontal).
        hip_abduction_deg: thigh sideways, away from the midline.
        hip_rotation_deg: about the femur, positive internal.
        knee_flexion_deg: shank backward (positive flexion).
        ankle_dorsiflexion_deg: toes up (negative = plantarflexion).
    """

    hip_flexion_deg: np.ndarray | float = 0.0
    hip_abduction_deg: np.ndarray | float = 0.0
    hip_rotation_deg: np.ndarray | float = 0.0
    knee_flexion_deg: np.ndarray | float = 0.0
    ankle_dorsiflexion_deg: np.ndarray | float = 0.0

    def _values(self) -> list[np.ndarray]:
        out = []
        for f in fields(self):
            a = np.asarray(getattr(self, f.name), dtype=float)
            if a.ndim > 1:
                raise ValueError(f"leg angles must be scalars or [F] arrays, got {a.shape}")
            out.append(a)
        return out

    def n_frames(self) -> int:
        """The frame count these angles imply (1 if all are scalars)."""
        sizes = {a.size for a in self._values() if a.ndim == 1}
        if len(sizes) > 1:
            raise ValueError(f"leg angle arrays have different lengths {sorted(sizes)}")
        return sizes.pop() if sizes else 1

    def arrays(self, n_frames: int) -> list[np.ndarray]:
        """The five angles broadcast to ``[n_frames]``, radians, in field order."""
        return [np.deg2rad(np.broadcast_to(a, (n_frames,))) for a in self._values()]


def _unit(v: object) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return a / np.linalg.norm(a)


def _rot_dofs(skeleton: Skeleton, bone: str) -> str:
    b = skeleton.bone(bone)
    return "".join(d[1] for d in b.dof if d in _ROT)


def _local(r_parent: np.ndarray, r_bone: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``M = C^T R_parent^T R C`` for ``[F, 3, 3]`` (or ``[3, 3]``) parent rotations."""
    return c.T @ np.swapaxes(r_parent, -1, -2) @ r_bone @ c


def _aim_two(p: np.ndarray, w: np.ndarray, order: str) -> np.ndarray:
    """``[F, 2, 2]`` the two solutions ``(a, b)`` of ``R_b(b) @ R_a(a) @ p = w`` (axes
    ``order``, two distinct letters; ``p`` [3], ``w`` [F, 3] unit vectors in the bone's
    axis frame); raises if ``w`` is out of reach."""
    ia, ib = _AXIS[order[0]], _AXIS[order[1]]
    j, k = (ia + 1) % 3, (ia + 2) % 3          # R_a turns the (j, k) plane
    # R_a(a) p = p_a e_a + (c p_j - s p_k) e_j + (s p_j + c p_k) e_k; its b-component
    # (b = j or k) must equal w_b
    amp_c, amp_s = (p[j], -p[k]) if ib == j else (p[k], p[j])
    rad = float(np.hypot(amp_c, amp_s))
    phi = float(np.arctan2(amp_s, amp_c))
    ratio = w[:, ib] / max(rad, 1e-15)
    if np.any(np.abs(ratio) > 1.0 + 1e-9):
        raise MusclemotionError(f"a foot with dofs r{order[0]} r{order[1]} cannot point "
                                "where the ankle angle asks")
    base = np.arccos(np.clip(ratio, -1.0, 1.0))
    out = np.empty((w.shape[0], 2, 2))
    m, n = (ib + 1) % 3, (ib + 2) % 3
    for c, a in enumerate((phi + base, phi - base)):
        q = np.einsum("fij,j->fi", elementary_matrices(a, order[0]), p)
        b = np.arctan2(w[:, n], w[:, m]) - np.arctan2(q[:, n], q[:, m])   # R_b: q -> w
        out[:, c, 0] = (a + np.pi) % (2 * np.pi) - np.pi
        out[:, c, 1] = (b + np.pi) % (2 * np.pi) - np.pi
    return out


def _argmax_trace(z: np.ndarray, axis: str) -> np.ndarray:
    """``[F]`` angle ``t`` about coordinate ``axis`` maximising ``trace(R(t) @ z)``."""
    i = _AXIS[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    return np.arctan2(z[:, j, k] - z[:, k, j], z[:, j, j] + z[:, k, k])


def _closest_two(m_star: np.ndarray, order: str, start: np.ndarray,
                 iterations: int = 60) -> np.ndarray:
    """``[F, 2]`` angles ``(a, b)`` with ``R_b(b) @ R_a(a)`` closest to ``m_star``
    ``[F, 3, 3]`` (largest ``trace(m_star^T R)``, i.e. smallest residual angle), by
    alternating the exact one-angle optimum from ``start`` ``[F, 2]``."""
    a, b = start[:, 0].copy(), start[:, 1].copy()
    mt = np.swapaxes(m_star, -1, -2)
    for _ in range(iterations):
        a = _argmax_trace(mt @ elementary_matrices(b, order[1]), order[0])
        b = _argmax_trace(elementary_matrices(a, order[0]) @ mt, order[1])
    return np.stack([a, b], axis=-1)


def _best_one(p: np.ndarray, w: np.ndarray, axis: str) -> np.ndarray:
    """``[F]`` angle about coordinate ``axis`` turning ``p`` [3] closest to ``w`` [F, 3]."""
    k = np.eye(3)[_AXIS[axis]]
    kp = np.cross(k, p)
    along = np.dot(k, p) * k
    return np.arctan2(w @ kp, w @ (p - along))


def leg_local_rotations(skeleton: Skeleton, side: str, angles: LegAngles,
                        n_frames: int) -> dict[str, np.ndarray]:
    """Local dof rotations of ``{side}femur``, ``tibia``, ``foot`` and (when present)
    ``toes`` for ``angles`` (root and every other bone at zero); ``side`` is ``"l"`` or
    ``"r"``.  Keys are the skeleton's bone names; values ``[F, 3, 3]`` matrices ``M`` for
    bones with three rotation dofs, else ``[F, n]`` angles (radians) in the bone's
    rotation-dof order."""
    hip_f, hip_a, hip_r, knee, ankle = angles.arrays(n_frames)
    cal = calibrate(skeleton)
    if not cal.has_legs:
        raise MusclemotionError("skeleton has no CMU-style legs (lhipjoint/rhipjoint, "
                                "femur, tibia, foot)", file=skeleton.source)
    long = "right" if side == "r" else "left"
    d = anat_model.MIRROR if side == "l" else np.eye(3)
    rest = rest_pose(skeleton, units="m")
    rots = rest.rotations[0]
    cmat = axis_matrices(skeleton)
    names = [skeleton.bone(side + n).name for n in ("femur", "tibia", "foot")]
    idx = [skeleton.index(n) for n in names]
    for child, parent in zip(idx[1:], idx[:-1], strict=True):
        if skeleton.parents[child] != parent:
            raise MusclemotionError(f"{skeleton.bones[child].name} is not a child of "
                                    f"{skeleton.bones[parent].name}", file=skeleton.source)
    i_f, i_t, i_a = idx
    k_p = cal.mount("", "pelvis").rotation
    k_f, k_t, k_a = (cal.mount(long, b).rotation for b in ("femur", "tibia", "talus"))
    out: dict[str, np.ndarray] = {}

    # hip: exact target for the femur frame
    a_p = rots[0] @ k_p                                  # pelvis at the root's rest
    h = (elementary_matrices(hip_f, "z") @ elementary_matrices(-hip_a, "x")
         @ elementary_matrices(hip_r, "y"))
    r_f_anat = a_p @ (d @ h @ d)
    r_fb = r_f_anat @ k_f.T
    r_parent = rots[skeleton.parents[i_f] + 1]           # the hip joint bone, no dofs
    out[names[0]] = _local(r_parent, r_fb, cmat[i_f])

    # knee
    c_t = cmat[i_t]
    dofs = _rot_dofs(skeleton, names[1])
    if len(dofs) == 3:
        r_t_anat = r_f_anat @ (d @ _axis_angle(anat_model.leg("knee_axis_in_femur"), knee)
                               @ d)
        out[names[1]] = _local(r_fb, r_t_anat @ k_t.T, c_t)
    elif len(dofs) == 1:
        def knee_of(alpha: np.ndarray) -> np.ndarray:
            r_tb = r_fb @ c_t @ elementary_matrices(alpha, dofs) @ c_t.T
            return knee_angle_rad(r_f_anat, r_tb @ k_t, long)

        step = 1e-6
        slope0 = float((knee_of(np.full(1, step)) - knee_of(np.full(1, -step)))[0]
                       / (2 * step))
        if abs(slope0) < 0.5:
            raise MusclemotionError(f"{names[1]}'s hinge (r{dofs}) is far from the knee "
                                    "axis: knee flexion cannot be expressed",
                                    file=skeleton.source)
        alpha = knee / slope0
        for _ in range(30):
            err = knee_of(alpha) - knee
            if np.max(np.abs(err), initial=0.0) < 1e-12:
                break
            slope = (knee_of(alpha + step) - knee_of(alpha - step)) / (2 * step)
            alpha = alpha - err / slope
        out[names[1]] = alpha[:, None]
    else:
        raise MusclemotionError(f"{names[1]} needs one or three rotation dofs for the knee",
                                file=skeleton.source)
    r_tb = r_fb @ c_t @ _matrix(out[names[1]], dofs) @ c_t.T
    r_t_anat = r_tb @ k_t

    # ankle: aim the ankle -> ball line
    c_a = cmat[i_a]
    dofs = _rot_dofs(skeleton, names[2])
    ank = d @ _axis_angle(anat_model.leg("ankle_axis_in_tibia"), ankle) @ d
    if len(dofs) == 3:
        out[names[2]] = _local(r_tb, r_t_anat @ ank @ k_a.T, c_a)
    elif len(dofs) == 2:
        fv = d @ anat_model.foot_vector()
        want = np.einsum("fij,fjk,k->fi", r_t_anat, ank, fv / np.linalg.norm(fv))
        # the bone points along R @ direction (R = R_parent C M C^T): aim C^T direction
        # with M onto C^T R_parent^T want
        p = c_a.T @ _unit(skeleton.bones[i_a].direction)
        w = np.einsum("ij,fkj,fk->fi", c_a.T, r_tb, want)
        cands = _aim_two(p, w, dofs)
        # of the two, the one closest to turning the talus exactly about the ankle axis,
        # then the two angles that come closest to that rotation (smallest residual)
        m_star = _local(r_tb, r_t_anat @ ank @ k_a.T, c_a)
        closeness = [np.einsum("fij,fij->f", _matrix(cands[:, c], dofs), m_star)
                     for c in (0, 1)]
        pick = (closeness[1] > closeness[0]).astype(int)
        out[names[2]] = _closest_two(m_star, dofs, cands[np.arange(len(pick)), pick])
    else:
        raise MusclemotionError(f"{names[2]} needs two or three rotation dofs for the ankle",
                                file=skeleton.source)
    r_ab = r_tb @ c_a @ _matrix(out[names[2]], dofs) @ c_a.T

    # toes straight
    try:
        i_o = skeleton.index(side + "toes")
    except KeyError:
        return out
    dofs = _rot_dofs(skeleton, skeleton.bones[i_o].name)
    if skeleton.parents[i_o] != i_a or len(dofs) != 1:
        return out
    c_o = cmat[i_o]
    toe = np.einsum("fij,j->fi", r_ab @ k_a, d @ anat_model.leg("toe_direction_in_toes"))
    if np.linalg.norm(skeleton.bones[i_o].direction) < 1e-12:
        return out
    p = c_o.T @ _unit(skeleton.bones[i_o].direction)
    w = np.einsum("ij,fkj,fk->fi", c_o.T, r_ab, toe)
    out[skeleton.bones[i_o].name] = _best_one(p, w, dofs)[:, None]
    return out


def _matrix(m: np.ndarray, dofs: str) -> np.ndarray:
    """``[F, 3, 3]``: ``m`` itself, or the rotation of angles ``[F, n]`` about ``dofs``
    (the first applied first)."""
    if m.ndim == 3:
        return m
    out = elementary_matrices(m[:, 0], dofs[0])
    for k in range(1, len(dofs)):
        out = elementary_matrices(m[:, k], dofs[k]) @ out
    return out


def _channel_values(skeleton: Skeleton, bone: str, m: np.ndarray) -> np.ndarray:
    """``[F, len(dof)]`` channel values of ``bone`` from :func:`leg_local_rotations`'
    entry ``m`` (matrices: exact Euler decomposition, checked; angles: as given), in the
    skeleton's angle unit."""
    if m.ndim == 3:
        return dof_values(skeleton, bone, m)
    b = skeleton.bone(bone)
    rot = [d for d in b.dof if d in _ROT]
    ang = np.unwrap(m, axis=0)
    if skeleton.units.angle.lower().startswith("deg"):
        ang = np.rad2deg(ang)
    out = np.zeros((m.shape[0], len(b.dof)))
    for k, d in enumerate(rot):
        out[:, b.dof.index(d)] = ang[:, k]
    return out


def leg_motion(skeleton: Skeleton, *, fps: float = 120.0, right: LegAngles | None = None,
               left: LegAngles | None = None,
               root_translation: np.ndarray | None = None) -> Motion:
    """A :class:`Motion` posing both legs of ``skeleton`` at the given anatomical angles
    (degrees, see :class:`LegAngles` and the module docstring), frame by frame.

    ``right``/``left`` default to standing legs; ``root_translation`` is ``[F, 3]`` in ASF
    length units (default 0).  F comes from the arrays given (scalars broadcast).  Frames
    are numbered from 1 at ``fps``.  Channels: every dof of the skeleton (fully
    specified), zero except the femur, tibia, foot and toes rotations and the root
    translation (the arms stay in the skeleton's rest pose).

    Raises :class:`MusclemotionError` if the skeleton has no CMU-style legs or their dofs
    cannot make the rotation.
    """
    right = right or LegAngles()
    left = left or LegAngles()
    n, values, col = blank_values(skeleton, (right.n_frames(), left.n_frames()),
                                  root_translation)
    for side, angles in (("r", right), ("l", left)):
        for bone, m in leg_local_rotations(skeleton, side, angles, n).items():
            vals = _channel_values(skeleton, bone, m)
            for k, dof in enumerate(skeleton.bone(bone).dof):
                values[:, col[bone, dof]] = vals[:, k]
    return values_motion(skeleton, values, fps)
