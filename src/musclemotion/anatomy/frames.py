"""Anatomical bone frames on the posed mocap skeleton, every frame at once.

:func:`pose_anatomy` gives, for every ``(side, bone)`` of :data:`~.model.BONES`, the
origin ``[F, 3]`` (world metres) and rotation ``[F, 3, 3]`` (columns = the anatomical
x anterior, y superior, z axes in world) of the Holzbaur-family body frame, riding on
its mocap bone as :mod:`~musclemotion.anatomy.calibration` fixed it:

* thorax on the ASF ``thorax`` bone;
* clavicle and scapula (CMU has no scapula) on ``rclavicle``/``lclavicle``, whose end is
  the shoulder joint (GH); with ``scapulohumeral_rhythm=True`` the scapula also turns
  upward by one third of the humeral elevation (1 deg scapular upward rotation per
  2 deg glenohumeral), about the axis through GH along the scapula's x (anterior) axis,
  so the glenoid stays at the mocap shoulder (the acromion then leaves the clavicle's
  lateral end by up to ~2 cm at full elevation: the clavicle keeps riding on the mocap);
* humerus on ``rhumerus`` (origin at GH = the bone's start);
* ulna on ``rradius`` (origin at the elbow = the bone's start); radius = the ulna frame
  plus the model's fixed offset, rolled about the forearm by the mocap's forearm twist
  (pronation/supination): CMU's ``rwrist`` (child of ``rradius``, dof ``ry``) turns
  about the forearm's long axis, and the radius turns with it by the same angle
  (:func:`forearm_twist_rad`) about the line from its head (the radius origin) to the
  wrist centre, so it carries the biceps insertion while the wrist -- and with it the
  hand, which rides on ``rwrist`` -- stays where the mocap puts it (the anatomical axis
  runs to the ulnar head, ~2 cm medial of that wrist centre: a simplification);
* with CMU-style legs (LaiUhlrich2022 frames, :mod:`~musclemotion.anatomy.model`): pelvis
  on ``root`` (hip centres at the ends of ``lhipjoint``/``rhipjoint``), femur on
  ``rfemur`` (origin at the hip centre), tibia on ``rtibia``, talus and calcaneus on
  ``rfoot``, toes on ``rtoes``.  The knee angle (:func:`knee_flexion_rad`: the twist of the
  tibia relative to the femur about the model's knee axis) drives the patella along the
  model's patellofemoral splines (so the quadriceps run over it) and the walker knee's
  tibia translation (up to ~7 mm at 120 deg), and turns the tibia about its own knee ->
  ankle line by the walker knee's coupled internal rotation (``rotation3``, 15 deg at 115
  deg flexion; the mocap's 1-dof knee has none), so knee and ankle stay on the mocap
  joints; the model's coupled adduction (``rotation2``, < 2 deg) is not applied.  That
  coupling fills in the knee's dofs the mocap lacks, so only the geometry crossing the
  knee takes it: the ``tibia`` frame (the bone's mesh and the tibial points of every
  muscle crossing the knee).  The second frame ``shank`` (:data:`~.model.FRAMES`) is the
  tibia as the mocap bone carries it (the walker knee's translation at 0 deg as a fixed
  offset, < 0.1 mm; at the rest pose the two are the same): the muscles crossing only the
  ankle ride on it and on the mocap foot (the talus and calcaneus), so on a real take
  their lengths follow the recorded ankle alone, as in OpenSim, where the foot turns with
  the tibia -- bending the knee alone leaves them as they are.

Points of a bone are given in the RIGHT-side frame (model size, metres); on the left they
are mirrored (z -> -z) before the left frame (right-handed, columns x anterior,
y superior, z = x cross y) carries them into the world, scaled by the calibration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import MusclemotionError
from ..kinematics.poses import Poses
from ..skeleton import Skeleton
from . import model
from .calibration import Calibration, axis_angle, bone_key, calibrate
from .model import MIRROR, SIDES

_JOINT_BONE = {"sc": ("clavicle", None), "ac": ("scapula", None),
               "gh": ("humerus", None), "elbow": ("ulna", None),
               "wrist": ("radius", model.wrist_in_radius),
               "hip": ("femur", None), "knee": ("femur", lambda: model.leg("knee_in_femur")),
               "ankle": ("talus", None), "subtalar": ("calcaneus", None),
               "mtp": ("toes", None)}


@dataclass(frozen=True)
class AnatomyPoses:
    """Anatomical frames of every bone in every frame.

    Attributes:
        origins: ``{(side, bone): [F, 3]}`` world metres (thorax: side ``""``); with legs
            also the second frame ``(side, "shank")`` (the module docstring).
        rotations: ``{(side, bone): [F, 3, 3]}`` columns = anatomical x, y, z in world.
        scales: ``{(side, bone): float}`` model-to-subject scale.
        times_s: ``[F]`` seconds from the first frame.
        frame_numbers: ``[F]`` mocap frame numbers.
        calibration: the :class:`Calibration` used.
        knee_rad: ``{side: [F]}`` knee angles (radians) that placed the patella and the
            coupled tibial rotation (empty without legs); see :func:`knee_flexion_rad`.
    """

    origins: dict[tuple[str, str], np.ndarray]
    rotations: dict[tuple[str, str], np.ndarray]
    scales: dict[tuple[str, str], float]
    times_s: np.ndarray
    frame_numbers: np.ndarray
    calibration: Calibration
    knee_rad: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.times_s.shape[0])

    def origin(self, side: str, bone: str) -> np.ndarray:
        """``[F, 3]`` origin of ``bone``'s frame, world metres."""
        return self.origins[bone_key(side, bone)]

    def rotation(self, side: str, bone: str) -> np.ndarray:
        """``[F, 3, 3]`` rotation of ``bone``'s frame (columns = its axes in world)."""
        return self.rotations[bone_key(side, bone)]

    def scale(self, side: str, bone: str) -> float:
        """Model-to-subject scale of ``bone`` on ``side``."""
        return self.scales[bone_key(side, bone)]

    def to_world(self, side: str, bone: str, points: np.ndarray) -> np.ndarray:
        """Points in the RIGHT-side Holzbaur frame of ``bone`` (metres, model size) to world.

        Some bones are shaped first (:meth:`~musclemotion.anatomy.calibration.BoneMount.shape`):
        the forearm bones taper (near the elbow the humerus scale, at the wrist the
        forearm's), the tibia (the femur's scale at the knee, its own at the ankle), the
        talus and calcaneus (the tibia's at the ankle, the foot's at the MTP); the pelvis
        spreads (each hemipelvis carried so its hip centre is the mocap's).

        ``points`` ``[P, 3]`` -> ``[F, P, 3]`` world metres; a single point ``[3]`` gives
        ``[F, 3]``.  Left side: mirrored z -> -z in the local frame, then carried by the
        (right-handed) left frame; all sides scaled by the calibration scale.
        """
        key = bone_key(side, bone)
        mount = self.calibration.mounts.get(_mount_key(key))
        p = np.asarray(points, dtype=float)
        single = p.ndim == 1
        p2 = mount.shape(p.reshape(-1, 3)) if mount is not None else p.reshape(-1, 3)
        if key[0] == "left":
            p2 = p2 @ MIRROR
        out = (self.origins[key][:, None, :]
               + self.scales[key] * np.einsum("fij,pj->fpi", self.rotations[key], p2))
        return out[:, 0] if single else out

    def to_local(self, side: str, bone: str, points_world: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_world`: ``[F, P, 3]`` (or ``[F, 3]``) world metres to the
        right-side model frame of ``bone`` (metres, model size)."""
        key = bone_key(side, bone)
        w = np.asarray(points_world, dtype=float)
        single = w.ndim == 2
        w3 = w[:, None, :] if single else w
        rel = w3 - self.origins[key][:, None, :]
        p = np.einsum("fji,fpj->fpi", self.rotations[key], rel) / self.scales[key]
        if key[0] == "left":
            p = p @ MIRROR
        mount = self.calibration.mounts.get(_mount_key(key))
        if mount is not None:
            p = mount.unshape(p)
        return p[:, 0] if single else p

    def joint_centre(self, side: str, name: str) -> np.ndarray:
        """``[F, 3]`` world metres of joint ``name`` (one of :data:`~.model.JOINTS`: ``sc``,
        ``ac``, ``gh``, ``elbow``, ``wrist``, ``hip``, ``knee`` (the femur's knee centre,
        at the mocap knee), ``ankle``, ``subtalar``, ``mtp``) on ``side``."""
        if name not in _JOINT_BONE:
            raise MusclemotionError(f"unknown joint {name!r} (expected one of "
                                    f"{', '.join(model.JOINTS)})")
        bone, point = _JOINT_BONE[name]
        if point is None:
            return self.origin(side, bone)
        return self.to_world(side, bone, point())


def _mount_key(key: tuple[str, str]) -> tuple[str, str]:
    """The calibration mount whose shape a frame's points take: a second frame
    (:data:`~.model.FRAMES`) takes its bone's."""
    return (key[0], model.FRAMES.get(key[1], key[1]))


def _check_poses(skeleton: Skeleton, poses: Poses) -> None:
    if tuple(poses.joint_names) != tuple(skeleton.joint_names):
        raise MusclemotionError("poses do not belong to this skeleton (joint names differ)",
                                file=skeleton.source)


def pose_anatomy(skeleton: Skeleton, poses: Poses, calibration: Calibration | None = None,
                 *, scapulohumeral_rhythm: bool = False) -> AnatomyPoses:
    """Anatomical frames of thorax, clavicles, scapulae, humeri, ulnae and radii (and, for a
    skeleton with legs, pelvis, femora, patellae, tibiae, tali, calcanei and toes) in every
    frame of ``poses`` (forward kinematics of ``skeleton``; any length unit).

    ``calibration`` defaults to :func:`calibrate(skeleton) <calibrate>`.  All frames at
    once (the only loop runs over the bones).  See the module docstring for the rules.
    """
    _check_poses(skeleton, poses)
    poses = poses.in_metres()
    cal = calibration if calibration is not None else calibrate(skeleton)
    names = tuple(poses.joint_names)
    origins: dict[tuple[str, str], np.ndarray] = {}
    rotations: dict[tuple[str, str], np.ndarray] = {}
    scales: dict[tuple[str, str], float] = {}
    for key, m in cal.mounts.items():
        j = names.index(m.joint)
        r_j = poses.rotations[:, j]
        rotations[key] = r_j @ m.rotation
        origins[key] = poses.starts[:, j] + r_j @ m.offset_m
        scales[key] = m.scale
    _roll_radii(skeleton, poses, cal, rotations)
    if scapulohumeral_rhythm:
        _apply_rhythm(origins, rotations, scales)
    knee = _apply_knee(origins, rotations, scales, cal) if cal.has_legs else {}
    return AnatomyPoses(origins=origins, rotations=rotations, scales=scales,
                        times_s=poses.times_s,
                        frame_numbers=np.asarray(poses.frame_numbers), calibration=cal,
                        knee_rad=knee)


def forearm_twist_rad(skeleton: Skeleton, poses: Poses, side: str) -> np.ndarray | None:
    """``[F]`` forearm twist of ``side`` (radians, in (-pi, pi]; 0 at the ASF rest pose):
    the turn of the mocap wrist bone relative to the radius bone about the wrist bone's
    rest direction (the twist part of their relative rotation), signed about the
    direction elbow -> wrist.  ``None`` when no ``rwrist``/``lwrist`` continues
    ``rradius``/``lradius``."""
    from ..kinematics import rest_pose

    names = [n.lower() for n in poses.joint_names]
    p = "r" if side == "right" else "l"
    if p + "radius" not in names or p + "wrist" not in names:
        return None
    jr, jw = names.index(p + "radius"), names.index(p + "wrist")
    if int(poses.parents[jw]) != jr:
        return None
    rest = rest_pose(skeleton)
    r0, w0 = rest.rotations[0, jr], rest.rotations[0, jw]
    d = rest.ends[0, jw] - rest.starts[0, jw]
    if np.linalg.norm(d) < 1e-12:
        return None
    a = r0.T @ (d / np.linalg.norm(d))                 # twist axis in the radius bone
    rel = np.einsum("fji,fjk->fik", poses.rotations[:, jr], poses.rotations[:, jw])
    delta = rel @ (r0.T @ w0).T                         # [F, 3, 3] in the radius bone
    # twist of delta about a: with the quaternion (w, v) of delta, 2 atan2(v . a, w);
    # 4 w v = (R32 - R23, R13 - R31, R21 - R12) and 4 w^2 = 1 + trace
    v = np.stack([delta[:, 2, 1] - delta[:, 1, 2], delta[:, 0, 2] - delta[:, 2, 0],
                  delta[:, 1, 0] - delta[:, 0, 1]], axis=1)
    phi = 2.0 * np.arctan2(v @ a, 1.0 + np.trace(delta, axis1=1, axis2=2))
    return np.mod(phi + np.pi, 2.0 * np.pi) - np.pi


def _roll_radii(skeleton: Skeleton, poses: Poses, cal: Calibration,
                rotations: dict) -> None:
    """Turn each radius frame by its forearm twist about the axis from its origin to the
    wrist centre (in place; the origin lies on the axis and stays)."""
    for side in SIDES:
        key = (side, "radius")
        if key not in rotations:
            continue
        phi = forearm_twist_rad(skeleton, poses, side)
        if phi is None:
            continue
        axis = cal.mounts[key].shape(model.wrist_in_radius())
        if side == "left":
            axis = MIRROR @ axis
        rotations[key] = rotations[key] @ axis_angle(axis, phi)


def humeral_elevation_rad(anat: AnatomyPoses, side: str) -> np.ndarray:
    """``[F]`` angle between the humerus long axis (GH -> elbow) and the thorax's down
    direction (-y), radians: 0 with the arm hanging straight down along the thorax."""
    return _elevation(anat.rotations, side)


def _elevation(rotations: dict[tuple[str, str], np.ndarray], side: str) -> np.ndarray:
    e = model.elbow_in_humerus()
    e = e / np.linalg.norm(e)
    if side == "left":
        e = MIRROR @ e
    w = rotations[(side, "humerus")] @ e
    down = -rotations[("", "thorax")][:, :, 1]
    return np.arccos(np.clip(np.einsum("fi,fi->f", w, down), -1.0, 1.0))


def _apply_rhythm(origins: dict, rotations: dict, scales: dict) -> None:
    """Scapular upward rotation = (humeral elevation - its value at rest) / 3, about the
    axis through GH along the scapula's x axis (in place)."""
    e = model.elbow_in_humerus()
    rest_elev = float(np.arccos(np.clip(-e[1] / np.linalg.norm(e), -1.0, 1.0)))
    gh = model.gh_in_scapula()
    for side in SIDES:
        phi = np.maximum(_elevation(rotations, side) - rest_elev, 0.0) / 3.0
        key = (side, "scapula")
        r = rotations[key]
        d = MIRROR if side == "left" else np.eye(3)
        gh_w = origins[key] + scales[key] * r @ (d @ gh)
        # right side: glenoid (+z) turns up = rotation by -phi about local x; left mirrors
        sign = -1.0 if side == "right" else 1.0
        local = axis_angle(np.array([1.0, 0.0, 0.0]), sign * phi)
        r_new = r @ local
        rotations[key] = r_new
        origins[key] = gh_w - scales[key] * r_new @ (d @ gh)


def tibial_rotation_rad(knee_rad: np.ndarray) -> np.ndarray:
    """``[F]`` the walker knee's coupled internal rotation of the tibia at knee angles
    ``[F]`` (rad): its ``rotation3`` polynomial, less its value at 0 (0.26 rad at 2 rad)."""
    c = model.leg_table()["knee_rotation3_poly"]
    return np.polyval(c, knee_rad) - np.polyval(c, 0.0)


def knee_flexion_rad(anat: AnatomyPoses, side: str) -> np.ndarray:
    """``[F]`` knee angle, radians: the twist of the mocap-borne tibia frame relative to the
    femur frame about the model's knee flexion axis (LaiUhlrich2022 walker knee,
    rotation1; positive = flexion, 0 at the anatomical rest pose), as
    :func:`pose_anatomy` measured it before turning the tibia by the coupled rotation."""
    if side in anat.knee_rad:
        return anat.knee_rad[side]
    return _knee_angle(anat.rotations, side)


def _knee_angle(rotations: dict[tuple[str, str], np.ndarray], side: str) -> np.ndarray:
    return knee_angle_rad(rotations[(side, "femur")], rotations[(side, "tibia")], side)


def knee_angle_rad(r_femur: np.ndarray, r_tibia: np.ndarray, side: str) -> np.ndarray:
    """``[F]`` knee angle (radians, flexion positive) between femur and tibia frames
    ``[F, 3, 3]`` (world) of ``side``: the twist of the relative rotation about the
    model's knee axis (the swing about the other axes is ignored)."""
    rel = np.swapaxes(r_femur, -1, -2) @ r_tibia
    if side == "left":                   # in right-side terms: D rel D
        rel = MIRROR @ rel @ MIRROR
    # swing-twist: with the quaternion (w, v), w >= 0, the twist about a is
    # 2 atan2(v.a, w) = 2 atan2(s.a, 1 + trace), s = the skew part (4 w v)
    s = np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                  rel[:, 1, 0] - rel[:, 0, 1]], axis=-1)
    tr = np.trace(rel, axis1=1, axis2=2)
    ang = 2.0 * np.arctan2(s @ model.leg("knee_axis_in_femur"), 1.0 + tr)
    return (ang + np.pi) % (2.0 * np.pi) - np.pi


def _apply_knee(origins: dict, rotations: dict, scales: dict,
                cal: Calibration) -> dict[str, np.ndarray]:
    """Patella, the walker knee's coupled tibial rotation and its tibia translation from
    the knee angle (in place; the angle is taken before the tibia turns: the turn about
    the tibia's long axis changes it by the small misalignment of the two axes only);
    the shank keeps the tibia's frame as the mocap carries it.  Returns the knee angles
    ``{side: [F]}``."""
    r_off = model.leg("knee_offset_rotation")
    knee = {}
    p_knee = model.leg("knee_in_tibia")
    up = -model.tibia_vector()            # ankle -> knee: about it, + = internal rotation
    shift0 = model.knee_translation(np.zeros(1))[0]
    for side in SIDES:
        q = knee[side] = _knee_angle(rotations, side)
        d = MIRROR if side == "left" else np.eye(3)
        r_f, o_f, s_f = rotations[(side, "femur")], origins[(side, "femur")], \
            scales[(side, "femur")]
        # the tibia turns about its own knee -> ankle line by the model's coupled axial
        # rotation (knee and ankle stay on the mocap joints)
        r_t, o_t, s_t = rotations[(side, "tibia")], origins[(side, "tibia")], \
            scales[(side, "tibia")]
        # the shank: the tibia as the mocap bone carries it, with the knee's translation
        # at 0 deg as a fixed offset (so it is the tibia at the rest pose)
        rotations[(side, "shank")] = r_t
        origins[(side, "shank")] = o_t + s_f * r_t @ (d @ r_off @ shift0)
        scales[(side, "shank")] = s_t
        k_local = d @ cal.mounts[(side, "tibia")].shape(p_knee)
        knee_w = o_t + s_t * r_t @ k_local
        r_t = r_t @ (d @ axis_angle(up, tibial_rotation_rad(q)) @ d)
        rotations[(side, "tibia")] = r_t
        origins[(side, "tibia")] = knee_w - s_t * r_t @ k_local
        o_pat, r_pat = model.patella_in_femur(q)
        origins[(side, "patella")] = o_f + s_f * np.einsum("fij,fj->fi", r_f, o_pat @ d)
        rotations[(side, "patella")] = r_f @ (d @ r_pat @ d)
        shift = model.knee_translation(q) @ (d @ r_off).T                # [F, 3] femur
        origins[(side, "tibia")] = origins[(side, "tibia")] + s_f * np.einsum(
            "fij,fj->fi", r_f, shift)
    return knee


def anatomical_rest_pose(skeleton: Skeleton, calibration: Calibration | None = None
                         ) -> AnatomyPoses:
    """The subject's anatomical rest pose (one frame): thorax and shoulder girdle as in the
    ASF rest pose, arms hanging with elbows straight and palms forward (humerus, ulna and
    radius frames parallel to the thorax frame, as the model's rest pose), legs as the
    LaiUhlrich2022 default pose (femur vertical, knee straight, foot flat: every leg frame
    parallel to the pelvis, which keeps its ASF rest orientation), joints at the subject's
    scaled positions.  Muscle strain is measured against this pose."""
    cal = calibration if calibration is not None else calibrate(skeleton)
    origins = {k: m.rest_origin_m[None].copy() for k, m in cal.mounts.items()}
    rotations = {k: m.rest_rotation[None].copy() for k, m in cal.mounts.items()}
    scales = {k: m.scale for k, m in cal.mounts.items()}
    for frame, bone in model.FRAMES.items():           # at rest the same as their bone's
        for side in SIDES:
            if (side, bone) in origins:
                origins[(side, frame)] = origins[(side, bone)].copy()
                rotations[(side, frame)] = rotations[(side, bone)].copy()
                scales[(side, frame)] = scales[(side, bone)]
    return AnatomyPoses(origins=origins, rotations=rotations, scales=scales,
                        times_s=np.zeros(1), frame_numbers=np.ones(1, dtype=np.int64),
                        calibration=cal)
