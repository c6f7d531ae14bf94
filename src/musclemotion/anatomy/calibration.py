"""Calibration of the anatomical model to one subject (one ASF skeleton).

Two steps, as the source presentation names them:

1. **Scale** each segment by the subject's bone length over the model's (isotropic, per
   segment and side):

   * humerus: subject ``|GH -> elbow|`` (the ``rhumerus`` bone) over 0.2907 m;
   * forearm (ulna, radius): subject elbow -> wrist over 0.258 m.  CMU splits the
     forearm into ``rradius`` and ``rwrist`` (whose only dof, ``ry``, is the forearm
     twist), so the subject's wrist is the END of ``rwrist`` when that bone exists and
     continues ``rradius``; otherwise the end of ``rradius``.  The forearm *tapers*
     (:meth:`BoneMount.shape`): its scale runs from the humerus scale at the elbow to
     this one at the wrist.  CMU's elbow centre splits the arm unevenly (forearm /
     humerus scale 0.75 to 1.30 over the shared skeletons, against 0.89 +- ~0.05 in
     adults), so a forearm scaled as a whole put the elbow muscles' insertions 3-5 cm
     from the elbow too far or too near for the humerus they belong to: relative
     length changes over elbow flexion were up to 24 % off OpenSim's; with the taper
     all six elbow muscles are within 9 % on every shared skeleton;
   * shoulder girdle (clavicle, scapula): the subject's jugular notch -> GH distance over
     the model's (0.171 m); CMU's ``rclavicle`` runs from the neck base to the shoulder
     joint, so GH is that bone's end;
   * thorax: half the subject's GH-to-GH width over the model's (0.170 m);
   * legs (LaiUhlrich2022 frames, :func:`_leg_mounts`): pelvis at the femur's scale with
     each hemipelvis carried so its hip centre is the mocap's (a *spread*: CMU hip widths
     are 0.77-1.38 of the model's where femurs are 0.85-1.07); femur, tibia and foot by
     their bones, the tibia *tapering* from the femur's scale at the knee and the hindfoot
     from the tibia's at the ankle (to the foot's at the ball), so the muscles keep the
     model's lever arms about each joint for the segments they run along.

2. **Align** the model's rest pose (arms hanging, elbows straight, palms forward; every
   body frame parallel to the thorax frame) with the ASF rest pose, which is read from
   the subject's ``direction`` vectors -- never assumed (CMU stands in a T-pose):

   * thorax: y = the ``thorax`` bone's direction, z = from the left to the right GH
     (made perpendicular to y), x = y x z (anterior);
   * girdle: the minimal rotation (in the plane of the two) taking the model's
     jugular-notch -> GH vector onto the subject's;
   * humerus: the minimal rotation taking the model's GH -> elbow axis onto the
     ``rhumerus`` direction, then a twist about that axis (the smallest one, within
     +-90 deg) that makes the model's elbow flexion axis (its z) parallel to the
     subject's elbow hinge (the single rotation axis of ``rradius``; skipped when that
     bone has no or several rotation dofs);
   * ulna/radius: the minimal rotation taking the model's elbow -> wrist axis, carried by
     the humerus alignment, onto the subject's forearm direction.

   Each anatomical frame is then fixed to its mocap bone (``R_bone @ K``, origin at a
   fixed offset in the bone's frame), so it rides on the bone in every frame.  Every
   step is a geometric construction from the rest directions, so a rotated or
   re-posed (arms-down) copy of a skeleton gives the same anatomy in the same posed
   frames, and a mirrored skeleton gives mirrored frames.

Residual problems (as the presentation names them): mocap markers sit on the skin, not
on bone, so the estimated joint centres (and the bone lengths that scale the model) carry
skin-motion and marker-placement error of a centimetre or more; the CMU clavicle pivots
at the neck base rather than at the SC joint, so the anatomical SC joint slides over the
thorax by up to ~2 cm when the clavicle elevates (GH is kept exactly at the mocap
shoulder, which matters more for the shoulder muscles); the hands are coarse (a few
rigid segments); forearm pronation/supination rolls the radius about an axis from its
head to the wrist centre (:mod:`~musclemotion.anatomy.frames`), not the anatomical
radial-head-to-ulnar-head axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import MusclemotionError
from ..skeleton import Skeleton
from . import model
from .model import MIRROR, SIDES

_PREFIX = {"right": "r", "left": "l"}


def minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (about ``a x b``) taking direction ``a`` onto direction ``b``.

    ``a``, ``b``: ``[3]`` (any non-zero length). Returns ``[3, 3]``. For opposite vectors
    a half turn about an axis perpendicular to ``a`` is returned.
    """
    a = np.asarray(a, dtype=float) / np.linalg.norm(a)
    b = np.asarray(b, dtype=float) / np.linalg.norm(b)
    v = np.cross(a, b)
    s = float(np.linalg.norm(v))
    c = float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return axis_angle(perp, np.pi)
    return axis_angle(v, float(np.arctan2(s, c)))


def axis_angle(axis: np.ndarray, angle_rad: float | np.ndarray) -> np.ndarray:
    """Rotation matrix (or ``[..., 3, 3]`` matrices) of ``angle_rad`` about ``axis``
    (``[3]`` or ``[..., 3]``, any non-zero length), right-hand rule (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k, axis=-1, keepdims=True)
    ang = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(ang)[..., None, None], np.sin(ang)[..., None, None]
    kx = np.zeros((*k.shape[:-1], 3, 3))
    kx[..., 0, 1], kx[..., 0, 2] = -k[..., 2], k[..., 1]
    kx[..., 1, 0], kx[..., 1, 2] = k[..., 2], -k[..., 0]
    kx[..., 2, 0], kx[..., 2, 1] = -k[..., 1], k[..., 0]
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=float) / np.linalg.norm(v)


@dataclass(frozen=True)
class BoneMount:
    """How one anatomical frame rides on a mocap bone.

    In a frame where the mocap joint has global rotation ``R`` and start ``p`` (metres),
    the anatomical frame has rotation ``R @ rotation`` (columns = anatomical x, y, z in
    world) and origin ``p + R @ offset_m``.

    Attributes:
        joint: the ASF bone name the frame rides on (as the skeleton spells it).
        rotation: ``[3, 3]`` fixed rotation K.
        offset_m: ``[3]`` origin offset in the mocap bone's global-rotation frame, metres.
        scale: model-to-subject scale of this bone (subject length / model length).
        mirror: True on the left side (local points are mirrored z -> -z).
        rest_origin_m: ``[3]`` origin at the anatomical rest pose, world metres.
        rest_rotation: ``[3, 3]`` rotation at the anatomical rest pose.
        near_scale: the scale at the frame's origin when the bone is *tapered* (the
            forearm: see :meth:`shape`); ``None`` = uniform ``scale``.
        far_point: ``[3]`` the model point (right-side frame, metres) where a taper
            reaches ``scale`` (the forearm: the wrist; the foot: the MTP).
        taper_origin: ``[3]`` the frame's origin in the taper's frame (the radius in the
            ulna's, the calcaneus in the talus's); ``None`` = the same frame.
        spread_m: a *spread* bone (the pelvis: see :meth:`shape`) moves each half
            (model z > 0 and z < 0) this far outward along z, model metres (negative:
            inward); 0 = none.
        spread_zone_m: half-width of the midline zone over which the spread ramps
            linearly from 0 to ``spread_m``, model metres.
    """

    joint: str
    rotation: np.ndarray
    offset_m: np.ndarray
    scale: float
    mirror: bool
    rest_origin_m: np.ndarray
    rest_rotation: np.ndarray
    near_scale: float | None = None
    far_point: np.ndarray | None = None
    taper_origin: np.ndarray | None = None
    spread_m: float = 0.0
    spread_zone_m: float = 0.0

    @property
    def shaped(self) -> bool:
        """Whether :meth:`shape` is not the identity (a tapered or a spread bone)."""
        return (self.near_scale is not None and self.far_point is not None) \
            or self.spread_m != 0.0

    def _spread(self, p: np.ndarray) -> np.ndarray:
        z = p[..., 2]
        out = np.array(p, dtype=float, copy=True)
        out[..., 2] = z + self.spread_m * np.clip(z / self.spread_zone_m, -1.0, 1.0)
        return out

    def _unspread(self, q: np.ndarray) -> np.ndarray:
        z = q[..., 2]
        w, d = self.spread_zone_m, self.spread_m
        out = np.array(q, dtype=float, copy=True)
        out[..., 2] = np.where(np.abs(z) >= w + d, z - np.sign(z) * d, z * w / (w + d))
        return out

    def _taper(self, p: np.ndarray) -> np.ndarray:
        w = np.asarray(self.far_point, dtype=float)
        t = np.clip(p @ w / float(w @ w), 0.0, 1.0)
        a = self.near_scale / self.scale
        return p * (a + (1.0 - a) * t)[..., None]

    def shape(self, points: np.ndarray) -> np.ndarray:
        """Right-side model points ``[..., 3]`` (metres) as the frame's uniform ``scale``
        must carry them: world = origin + ``scale * R @ shape(p)``.

        Uniform bones: ``p``.  A tapered bone (the forearm) scales each point ``q`` of the
        taper's frame (``q = p + taper_origin``; the ulna's frame for both forearm bones)
        by ``near_scale + (scale - near_scale) * t`` about that frame's origin, ``t`` =
        the point's fraction of the way to ``far_point`` (clipped to 0..1): the elbow's
        neighbourhood takes ``near_scale`` and the wrist lands where ``scale`` puts it.

        A spread bone (the pelvis) moves each point's z by ``spread_m * clip(z /
        spread_zone_m, -1, 1)``: each hemipelvis outside the midline zone is carried
        rigidly (so the model's shape about each hip centre is kept at ``scale``) and
        lands with its hip centre on the subject's; the zone takes up the difference.
        """
        p = np.asarray(points, dtype=float)
        if self.spread_m != 0.0:
            return self._spread(p)
        if self.near_scale is None or self.far_point is None:
            return p
        c = np.zeros(3) if self.taper_origin is None else np.asarray(self.taper_origin)
        return self._taper(p + c) - self._taper(c)

    def unshape(self, points: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`shape` (``[..., 3]`` metres)."""
        q = np.asarray(points, dtype=float)
        if self.spread_m != 0.0:
            return self._unspread(q)
        if self.near_scale is None or self.far_point is None:
            return q
        c = np.zeros(3) if self.taper_origin is None else np.asarray(self.taper_origin)
        q = q + self._taper(c)
        w = np.asarray(self.far_point, dtype=float)
        a = self.near_scale / self.scale
        b = 1.0 - a
        tau = q @ w / float(w @ w)              # = t (a + b t) on 0 <= t <= 1
        if abs(b) < 1e-12:
            t = tau / a
        else:
            t = 2.0 * tau / (a + np.sqrt(np.maximum(a * a + 4.0 * b * tau, 0.0)))
        t = np.where(tau <= 0.0, tau / a, np.where(tau >= 1.0, tau, t))
        f = a + b * np.clip(t, 0.0, 1.0)
        return q / f[..., None] - c


@dataclass(frozen=True)
class Calibration:
    """The anatomical model fitted to one subject.

    Attributes:
        skeleton_name: the ASF ``:name``.
        metres_per_unit: ASF length unit in metres.
        mounts: ``{(side, bone): BoneMount}``; the thorax has side ``""``.
        subject_lengths_m: ``{(side, segment): metres}`` for segments ``"humerus"``,
            ``"forearm"``, ``"girdle"`` (jugular notch -> GH) and ``("", "thorax")``
            (half GH-to-GH width); with legs also ``"femur"`` (hip -> knee), ``"tibia"``
            (knee -> ankle), ``"foot"`` (ankle -> MTP) and ``("", "pelvis")`` (half the
            hip-centre width).
        model_lengths_m: the model's lengths of the same segments, metres.
        alignment_deg: ``{(side, bone): degrees}`` angle of each alignment rotation
            (model rest pose -> ASF rest pose), for reports.
        elbow_twist_deg: ``{side: degrees}`` twist applied to match the elbow hinge
            (0 when the skeleton gives no single hinge axis).
        knee_twist_deg: ``{side: degrees}`` the same for the femur and the knee hinge
            (the single rotation dof of ``rtibia``/``ltibia``); empty without legs.
    """

    skeleton_name: str
    metres_per_unit: float
    mounts: dict[tuple[str, str], BoneMount]
    subject_lengths_m: dict[tuple[str, str], float]
    model_lengths_m: dict[tuple[str, str], float]
    alignment_deg: dict[tuple[str, str], float] = field(default_factory=dict)
    elbow_twist_deg: dict[str, float] = field(default_factory=dict)
    knee_twist_deg: dict[str, float] = field(default_factory=dict)

    @property
    def has_legs(self) -> bool:
        """Whether the lower-limb frames (pelvis, femur, ...) were calibrated."""
        return ("", "pelvis") in self.mounts

    def key(self, side: str, bone: str) -> tuple[str, str]:
        """Normalised ``(side, bone)`` key: the thorax and the pelvis take any side and
        give ``""``."""
        return bone_key(side, bone)

    def mount(self, side: str, bone: str) -> BoneMount:
        """The :class:`BoneMount` of ``(side, bone)``."""
        return self.mounts[self.key(side, bone)]

    def scale(self, side: str, bone: str) -> float:
        """Model-to-subject scale of ``(side, bone)`` (dimensionless)."""
        return self.mount(side, bone).scale


def bone_key(side: str, bone: str) -> tuple[str, str]:
    """``(side, bone)`` checked and normalised (thorax, pelvis -> side ``""``); ``bone`` may
    also be a second frame of a bone (:data:`~.model.FRAMES`, e.g. ``shank``)."""
    if bone not in model.BONES and bone not in model.FRAMES:
        raise MusclemotionError(f"unknown anatomical bone {bone!r} (expected one of "
                                f"{', '.join(model.BONES)})")
    if bone in model.MIDLINE_BONES:
        if side not in ("", "right", "left"):
            raise MusclemotionError(f"unknown side {side!r} (expected right or left)")
        return ("", bone)
    if side not in SIDES:
        raise MusclemotionError(f"unknown side {side!r} for {bone} (expected right or left)")
    return (side, bone)


def _joint(skeleton: Skeleton, name: str) -> tuple[int, str]:
    """Joint index (root 0) and exact bone name of ``name``, or a clear error."""
    try:
        i = skeleton.index(name)
    except KeyError:
        raise MusclemotionError(
            f"skeleton {skeleton.name!r} has no bone {name!r}, which the anatomical model "
            f"needs (CMU/HDM05 names: thorax, lclavicle/rclavicle, lhumerus/rhumerus, "
            f"lradius/rradius)", file=skeleton.source) from None
    return i + 1, skeleton.bones[i].name


def _hinge_axis(skeleton: Skeleton, bone_index: int, axes_rest: np.ndarray) -> np.ndarray | None:
    """World axis of a bone's single rotation dof at rest, or None."""
    rots = [d for d in skeleton.bones[bone_index].dof if d in ("rx", "ry", "rz")]
    if len(rots) != 1:
        return None
    return axes_rest[:, "xyz".index(rots[0][1])]


def _mount(rots: np.ndarray, starts: np.ndarray, j: int, name: str, rot: np.ndarray,
           origin: np.ndarray, scale: float, mirror: bool, rest_o: np.ndarray,
           rest_r: np.ndarray) -> BoneMount:
    """The :class:`BoneMount` putting frame ``(origin, rot)`` (rest pose, world) on joint
    ``j`` of the rest pose ``(rots, starts)``."""
    r_j = rots[j]
    return BoneMount(joint=name, rotation=r_j.T @ rot, offset_m=r_j.T @ (origin - starts[j]),
                     scale=float(scale), mirror=mirror,
                     rest_origin_m=np.array(rest_o, dtype=float),
                     rest_rotation=np.array(rest_r, dtype=float))


def _hinge_twist(u: np.ndarray, dh: np.ndarray, hinge: np.ndarray) -> float:
    """The smallest twist (radians, within +-90 deg) about the unit bone axis ``dh`` that
    makes the model's hinge axis ``u`` (world) parallel to the subject's ``hinge``, both
    taken perpendicular to ``dh``; 0 when either lies along ``dh``."""
    u = u - np.dot(u, dh) * dh
    h = hinge - np.dot(hinge, dh) * dh
    if np.linalg.norm(u) <= 1e-9 or np.linalg.norm(h) <= 1e-9:
        return 0.0
    tw = float(np.arctan2(np.dot(dh, np.cross(u, h)), np.dot(u, h)))
    if tw > np.pi / 2:
        tw -= np.pi
    elif tw < -np.pi / 2:
        tw += np.pi
    return tw


def _angle_deg(q: np.ndarray) -> float:
    """The angle of rotation matrix ``q``, degrees."""
    return float(np.degrees(np.arccos(np.clip((np.trace(q) - 1) / 2, -1, 1))))


def calibrate(skeleton: Skeleton) -> Calibration:
    """Fit the anatomical model to ``skeleton`` (see the module docstring).

    Needs the bones ``thorax``, ``lclavicle``/``rclavicle``, ``lhumerus``/``rhumerus``,
    ``lradius``/``rradius`` (``lwrist``/``rwrist`` optional); raises
    :class:`MusclemotionError` naming a missing one.  Lengths in metres.
    """
    from ..kinematics import rest_pose

    rest = rest_pose(skeleton, units="m")
    rots, starts, ends, axes = (rest.rotations[0], rest.starts[0], rest.ends[0],
                                rest.axes[0])
    j_thorax, n_thorax = _joint(skeleton, "thorax")
    j_clav = {s: _joint(skeleton, _PREFIX[s] + "clavicle") for s in SIDES}
    gh = {s: ends[j_clav[s][0]] for s in SIDES}

    # --- thorax frame at the ASF rest pose, from directions ---
    y = _unit(ends[j_thorax] - starts[j_thorax])
    lat = gh["right"] - gh["left"]
    z = lat - np.dot(lat, y) * y
    if np.linalg.norm(z) < 1e-9:
        raise MusclemotionError("the shoulders (clavicle ends) of the rest pose coincide or "
                                "lie along the thorax: cannot find the body's right",
                                file=skeleton.source)
    z = _unit(z)
    x = np.cross(y, z)
    a_thorax = np.column_stack([x, y, z])
    gh_model = model.gh_in_thorax()
    width = float(np.linalg.norm(lat))
    s_thorax = width / (2.0 * abs(gh_model[2]))
    mid = 0.5 * (gh["right"] + gh["left"])
    o_thorax = mid - s_thorax * a_thorax @ np.array([gh_model[0], gh_model[1], 0.0])

    mounts: dict[tuple[str, str], BoneMount] = {}
    align: dict[tuple[str, str], float] = {}
    twist: dict[str, float] = {}
    subj: dict[tuple[str, str], float] = {("", "thorax"): width / 2.0}
    mod: dict[tuple[str, str], float] = {("", "thorax"): float(abs(gh_model[2]))}

    def mount(key: tuple[str, str], j: int, name: str, rot: np.ndarray, origin: np.ndarray,
              scale: float, mirror: bool, rest_o: np.ndarray, rest_r: np.ndarray,
              near: float | None = None, far: np.ndarray | None = None,
              taper_origin: np.ndarray | None = None) -> None:
        m = _mount(rots, starts, j, name, rot, origin, scale, mirror, rest_o, rest_r)
        if near is not None:
            m = replace(m, near_scale=float(near), far_point=np.array(far, dtype=float),
                        taper_origin=None if taper_origin is None
                        else np.array(taper_origin, dtype=float))
        mounts[key] = m

    mount(("", "thorax"), j_thorax, n_thorax, a_thorax, o_thorax, s_thorax, False,
          o_thorax, a_thorax)
    align[("", "thorax")] = 0.0

    for side in SIDES:
        d = MIRROR if side == "left" else np.eye(3)
        mirror = side == "left"
        jc, nc = j_clav[side]
        jh, nh = _joint(skeleton, _PREFIX[side] + "humerus")
        jr, nr = _joint(skeleton, _PREFIX[side] + "radius")

        # girdle: clavicle + scapula ride on the clavicle bone, GH at its end
        tg_model = a_thorax @ d @ gh_model
        tg_subj = gh[side] - o_thorax
        q_g = minimal_rotation(tg_model, tg_subj)
        s_g = float(np.linalg.norm(tg_subj) / np.linalg.norm(gh_model))
        r_g = q_g @ a_thorax
        o_scap = gh[side] - s_g * r_g @ d @ model.gh_in_scapula()
        o_clav = o_scap - s_g * r_g @ d @ model.ac_in_clavicle()
        mount((side, "clavicle"), jc, nc, r_g, o_clav, s_g, mirror, o_clav, r_g)
        mount((side, "scapula"), jc, nc, r_g, o_scap, s_g, mirror, o_scap, r_g)
        ang_g = _angle_deg(q_g)
        align[(side, "clavicle")] = align[(side, "scapula")] = ang_g
        subj[(side, "girdle")] = float(np.linalg.norm(tg_subj))
        mod[(side, "girdle")] = float(np.linalg.norm(gh_model))

        # humerus: rides on the humerus bone, origin at its start (GH)
        m_h = d @ model.elbow_in_humerus()
        d_h = ends[jh] - starts[jh]
        if np.linalg.norm(d_h) < 1e-9:
            raise MusclemotionError(f"bone {nh} has zero length", file=skeleton.source)
        q_h = minimal_rotation(a_thorax @ m_h, d_h)
        hinge = _hinge_axis(skeleton, jr - 1, axes[jr])
        tw = 0.0
        if hinge is not None:
            dh = _unit(d_h)
            tw = _hinge_twist(q_h @ a_thorax[:, 2], dh, hinge)
            if tw != 0.0:
                q_h = axis_angle(dh, tw) @ q_h
        twist[side] = float(np.degrees(tw))
        r_h = q_h @ a_thorax
        s_h = float(np.linalg.norm(d_h) / np.linalg.norm(m_h))
        mount((side, "humerus"), jh, nh, r_h, starts[jh], s_h, mirror, gh[side], a_thorax)
        align[(side, "humerus")] = _angle_deg(q_h)
        subj[(side, "humerus")] = float(np.linalg.norm(d_h))
        mod[(side, "humerus")] = model.humerus_length_m()

        # forearm: ulna and radius ride on the radius bone, origin at its start (elbow)
        wrist_end = ends[jr]
        try:
            jw, _ = _joint(skeleton, _PREFIX[side] + "wrist")
        except MusclemotionError:
            jw = -1
        if jw > 0 and skeleton.parents[jw - 1] == jr - 1:
            w_dir = ends[jw] - starts[jw]
            r_dir = ends[jr] - starts[jr]
            if np.linalg.norm(w_dir) > 0 and np.dot(_unit(w_dir), _unit(r_dir)) > 0.95:
                wrist_end = ends[jw]
        d_f = wrist_end - starts[jr]
        if np.linalg.norm(d_f) < 1e-9:
            raise MusclemotionError(f"bone {nr} has zero length", file=skeleton.source)
        m_f = d @ model.wrist_in_ulna()
        q_f = minimal_rotation(r_h @ m_f, d_f)
        r_u = q_f @ r_h
        s_f = float(np.linalg.norm(d_f) / np.linalg.norm(m_f))
        elbow_rest = gh[side] + s_h * a_thorax @ m_h
        # the forearm tapers from the humerus scale at the elbow to s_f at the wrist
        mount((side, "ulna"), jr, nr, r_u, starts[jr], s_f, mirror, elbow_rest, a_thorax,
              s_h, model.wrist_in_ulna())
        rad = mounts[(side, "ulna")].shape(model.radius_in_ulna())
        o_rad = starts[jr] + s_f * r_u @ d @ rad
        o_rad_rest = elbow_rest + s_f * a_thorax @ d @ rad
        mount((side, "radius"), jr, nr, r_u, o_rad, s_f, mirror, o_rad_rest, a_thorax,
              s_h, model.wrist_in_ulna(), model.radius_in_ulna())
        ang_f = _angle_deg(q_f @ q_h)
        align[(side, "ulna")] = align[(side, "radius")] = ang_f
        subj[(side, "forearm")] = float(np.linalg.norm(d_f))
        mod[(side, "forearm")] = model.forearm_length_m()

    knee_tw: dict[str, float] = {}
    if _has_legs(skeleton):
        _leg_mounts(skeleton, rest, mounts, align, knee_tw, subj, mod)
    return Calibration(skeleton_name=skeleton.name, metres_per_unit=float(rest.scale_used),
                       mounts=mounts, subject_lengths_m=subj, model_lengths_m=mod,
                       alignment_deg=align, elbow_twist_deg=twist, knee_twist_deg=knee_tw)


#: half-width of the pelvis' midline zone that takes up the hemipelves' spread (model
#: metres; the pubic symphysis: every muscle attachment lies further out)
SPREAD_ZONE_M = 0.008

#: the ASF bones the lower-limb frames ride on (per side, with the side's prefix)
LEG_ASF_BONES = ("hipjoint", "femur", "tibia", "foot")


def _has_legs(skeleton: Skeleton) -> bool:
    """Whether ``skeleton`` has CMU-style legs (``{l,r}hipjoint``, ``femur``, ``tibia``,
    ``foot``; ``toes`` optional)."""
    names = {n.lower() for n in skeleton.bone_names}
    return all(p + b in names for p in "lr" for b in LEG_ASF_BONES)


def _aligned(skeleton: Skeleton, j: int, axes_rest: np.ndarray, model_dir: np.ndarray,
             bone_dir: np.ndarray, model_axis: np.ndarray) -> np.ndarray:
    """The minimal rotation taking ``model_dir`` onto ``bone_dir`` (world, rest pose), then
    the twist about ``bone_dir`` that makes ``model_axis`` (a model axis, world, before the
    rotation) parallel to the nearest of joint ``j``'s rotation-dof axes, so the
    alignment follows the bone's own axes rather than its rest pose alone."""
    q = minimal_rotation(model_dir, bone_dir)
    rots = [d for d in skeleton.bones[j - 1].dof if d in ("rx", "ry", "rz")]
    if not rots:
        return q
    u = q @ model_axis
    dh = _unit(bone_dir)
    cands = [axes_rest[:, "xyz".index(r[1])] for r in rots]
    perp = [c - np.dot(c, dh) * dh for c in cands]
    best = max(range(len(cands)), key=lambda i: abs(np.dot(_unit(u - np.dot(u, dh) * dh),
                                                           perp[i])))
    tw = _hinge_twist(u, dh, cands[best])
    return axis_angle(dh, tw) @ q


def _optional_joint(skeleton: Skeleton, name: str) -> tuple[int, str] | None:
    try:
        return _joint(skeleton, name)
    except MusclemotionError:
        return None


def _leg_mounts(skeleton: Skeleton, rest: object, mounts: dict, align: dict, twist: dict,
                subj: dict, mod: dict) -> None:
    """Pelvis and both legs (in place; see :func:`calibrate` and the frames module).

    * pelvis on the root: z = from the left to the right hip centre (the ends of
      ``lhipjoint``/``rhipjoint``), y = the ``lowerback`` direction (else the root's rest
      y axis) made perpendicular to z, x = y x z; scale = the mean femur length over the
      model's; origin placed so the model's hip centres' midpoint is the subject's; each
      hemipelvis *spread* (:meth:`BoneMount.shape`) along z so that its hip centre is the
      subject's (see the comment in the code);
    * femur on ``{l,r}femur``, origin at the hip centre: the minimal rotation taking the
      model's hip -> knee vector onto the bone's direction, then the twist making the
      model's knee axis parallel to the knee hinge (``tibia``'s single rotation dof);
    * tibia on ``tibia``: the minimal rotation of the model's knee -> ankle vector (carried
      by the femur alignment) onto the bone; the model's knee centre at the bone's start;
      *tapered* (:meth:`BoneMount.shape`) from the femur's scale at the knee to the
      tibia's (knee -> ankle) at the ankle;
    * talus and calcaneus on ``foot``: the minimal rotation of the model's ankle -> MTP
      vector onto the bone (ankle -> ball), then the twist about it making the model's
      mediolateral axis (z) parallel to the nearest of the foot's rotation-dof axes (CMU:
      ``rx``, the hinge the ASF gives; the model's own ankle axis is 10 deg oblique);
      origin of the talus at the bone's start; tapered from the tibia's scale at the
      ankle (the whole hindfoot: the heel lies behind it) to the foot's (ankle -> ball)
      at the MTP;
    * toes on ``toes`` (origin at its start, the MTP; minimal rotation of the toes' +x
      onto its direction, twisted so the model's lateral axis lies along the nearest
      rotation-dof axis; on ``foot`` when there is no toes bone); scaled as the foot;
    * patella: on the femur bone at knee angle 0 (the pose moves it with the knee).
    """
    rots, starts, ends, axes = (rest.rotations[0], rest.starts[0], rest.ends[0],
                                rest.axes[0])
    root = rest.joint_names[0]
    hips = {s: _joint(skeleton, _PREFIX[s] + "hipjoint") for s in SIDES}
    hip = {s: ends[hips[s][0]] for s in SIDES}
    lat = hip["right"] - hip["left"]
    width = float(np.linalg.norm(lat))
    if width < 1e-9:
        raise MusclemotionError("the hip joint centres (ends of lhipjoint/rhipjoint) of the "
                                "rest pose coincide: cannot find the pelvis' right",
                                file=skeleton.source)
    z = lat / width
    back = _optional_joint(skeleton, "lowerback")
    up = ends[back[0]] - starts[back[0]] if back is not None else rots[0][:, 1]
    y = up - np.dot(up, z) * z
    if np.linalg.norm(y) < 1e-9:
        raise MusclemotionError("the lower back runs along the hip axis in the rest pose",
                                file=skeleton.source)
    y = _unit(y)
    a_p = np.column_stack([np.cross(y, z), y, z])
    hip_m = model.leg("hip_in_pelvis")
    # the pelvis: scaled as the femur (the mean of both), each hemipelvis spread along z
    # so that its hip centre lands on the mocap's.  Mocap hip centres are regression
    # estimates: their width is 0.77-1.38 of the model's on the shared CMU/HDM05 subjects
    # while the femur is 0.85-1.07.  Scaling the pelvis by the width put the hamstrings'
    # and glutei's origins too far from the hip for the femur (hip flexion misses at
    # +-30%: 37); by the geometric mean of width and femur, the model's hip centres sat up
    # to 1.6 cm medial of the mocap's, moving the medial muscles' adduction lever arms
    # by as much (40 hip abduction misses; within +-10%: 86/184 fusiform changes);
    # scaling the mediolateral axis by the width (an anisotropic pelvis) widens those
    # lever arms by the width ratio (2 misses, 101/184).  Carrying each hemipelvis rigidly
    # to its mocap hip keeps the model's shape about each hip centre at the femur's scale
    # (no miss, 181/184; at the geometric mean's scale 133/184); the midline zone (the
    # symphysis, the sacrum's middle and the lumbar joint) takes up the difference
    femurs = [_joint(skeleton, _PREFIX[s] + "femur")[0] for s in SIDES]
    s_femur = float(np.mean([np.linalg.norm(ends[j] - starts[j]) for j in femurs])) \
        / model.femur_length_m()
    s_width = width / (2.0 * abs(hip_m[2]))
    s_p = s_femur if s_femur > 0 else s_width
    spread = (s_width / s_p - 1.0) * abs(hip_m[2])
    # narrower than the model: the zone widens so the two halves never cross
    zone = max(SPREAD_ZONE_M, 1.5 * max(-spread, 0.0))
    o_p = 0.5 * (hip["right"] + hip["left"]) - s_p * a_p @ np.array([hip_m[0], hip_m[1], 0.0])
    mounts[("", "pelvis")] = replace(
        _mount(rots, starts, 0, root, a_p, o_p, s_p, False, o_p, a_p),
        spread_m=float(spread), spread_zone_m=float(zone))
    align[("", "pelvis")] = 0.0
    if back is not None:
        # torso (gait2392's lumbar body): parallel to the pelvis at rest, origin at the
        # lumbar joint, scaled as the pelvis, riding on lowerback (the lumbar spine's turn
        # relative to the root is the torso's turn relative to the pelvis)
        o_t = o_p + s_p * a_p @ model.lumbar_in_pelvis()
        mounts[("", "torso")] = _mount(rots, starts, back[0], back[1], a_p, o_t, s_p, False,
                                       o_t, a_p)
        align[("", "torso")] = 0.0
    subj[("", "pelvis")] = width / 2.0
    mod[("", "pelvis")] = float(abs(hip_m[2]))

    knee_m, knee_t = model.leg("knee_in_femur"), model.leg("knee_in_tibia")
    for side in SIDES:
        d = MIRROR if side == "left" else np.eye(3)
        mirror = side == "left"
        p = _PREFIX[side]
        jf, nf = _joint(skeleton, p + "femur")
        jt, nt = _joint(skeleton, p + "tibia")
        ja, na = _joint(skeleton, p + "foot")

        def put(bone: str, j: int, name: str, rot: np.ndarray, origin: np.ndarray,
                scale: float, rest_o: np.ndarray, rest_r: np.ndarray,
                taper: dict | None = None, side: str = side, mirror: bool = mirror) -> None:
            mounts[(side, bone)] = replace(_mount(rots, starts, j, name, rot, origin, scale,
                                                  mirror, rest_o, rest_r), **(taper or {}))

        def bone_vec(j: int, name: str) -> np.ndarray:
            v = ends[j] - starts[j]
            if np.linalg.norm(v) < 1e-9:
                raise MusclemotionError(f"bone {name} has zero length", file=skeleton.source)
            return v

        # femur: origin at the hip centre (the femur bone's start)
        d_f = bone_vec(jf, nf)
        q_f = minimal_rotation(a_p @ d @ knee_m, d_f)
        hinge = _hinge_axis(skeleton, jt - 1, axes[jt])
        tw = 0.0
        if hinge is not None:
            dh = _unit(d_f)
            tw = _hinge_twist(q_f @ a_p @ d @ model.leg("knee_axis_in_femur"), dh, hinge)
            q_f = axis_angle(dh, tw) @ q_f
        twist[side] = float(np.degrees(tw))
        r_f = q_f @ a_p
        s_f = float(np.linalg.norm(d_f) / model.femur_length_m())
        hip_rest = hip[side]                    # the femur starts at the mocap hip centre
        put("femur", jf, nf, r_f, starts[jf], s_f, hip_rest, a_p)
        align[(side, "femur")] = _angle_deg(q_f)
        subj[(side, "femur")] = float(np.linalg.norm(d_f))
        mod[(side, "femur")] = model.femur_length_m()
        o_pat, r_pat = model.patella_in_femur(np.zeros(1))
        r_pat = d @ r_pat[0] @ d
        put("patella", jf, nf, r_f @ r_pat, starts[jf] + s_f * r_f @ d @ o_pat[0], s_f,
            hip_rest + s_f * a_p @ d @ o_pat[0], a_p @ r_pat)

        # tibia: the model's knee centre at the tibia bone's start
        d_t = bone_vec(jt, nt)
        m_t = model.tibia_vector()
        q_t = minimal_rotation(r_f @ d @ m_t, d_t)
        r_t = q_t @ r_f
        s_t = float(np.linalg.norm(d_t) / np.linalg.norm(m_t))
        knee_rest = hip_rest + s_f * a_p @ d @ knee_m
        shift0 = s_f * a_p @ d @ model.leg("knee_offset_rotation") @ model.knee_translation(
            np.zeros(1))[0]
        # the tibia tapers from the femur's scale at the knee to s_t at the ankle (as
        # the forearm from the humerus'): the knee flexors' insertions keep the model's
        # distance from the knee for the femur they run along
        taper = {"near_scale": s_f, "far_point": m_t.copy(), "taper_origin": -knee_t}
        knee_s = replace(_mount(rots, starts, jt, nt, r_t, starts[jt], s_t, mirror,
                                knee_rest, a_p), **taper).shape(knee_t)
        o_t_rest = knee_rest + shift0 - s_t * a_p @ d @ knee_s
        put("tibia", jt, nt, r_t, starts[jt] - s_t * r_t @ d @ knee_s, s_t, o_t_rest, a_p,
            taper)
        align[(side, "tibia")] = _angle_deg(q_t @ q_f)
        subj[(side, "tibia")] = float(np.linalg.norm(d_t))
        mod[(side, "tibia")] = float(np.linalg.norm(m_t))

        # talus and calcaneus on the foot bone (ankle -> ball of the foot)
        d_a = bone_vec(ja, na)
        m_a = model.foot_vector()
        q_a = _aligned(skeleton, ja, axes[ja], r_t @ d @ m_a, d_a, r_t[:, 2])
        r_a = q_a @ r_t
        s_a = float(np.linalg.norm(d_a) / np.linalg.norm(m_a))
        ankle_rest = o_t_rest + s_t * a_p @ d @ mounts[(side, "tibia")].shape(
            model.leg("ankle_in_tibia"))
        sub = model.leg("subtalar_in_talus")
        # the hindfoot takes the tibia's scale, tapering to s_a at the MTP (on the mocap
        # ball): CMU's ankle -> ball is 0.64-1.12 of the model's where the tibia is
        # 0.95-1.25, and a foot scaled as a whole shrank the calcaneal lever arm with it
        # (soleus -6.3% against OpenSim's -9.4% at a foot of 0.64)
        put("talus", ja, na, r_a, starts[ja], s_a, ankle_rest, a_p,
            {"near_scale": s_t, "far_point": m_a.copy()})
        sub_s = mounts[(side, "talus")].shape(sub)
        calc_rest = ankle_rest + s_a * a_p @ d @ sub_s
        put("calcaneus", ja, na, r_a, starts[ja] + s_a * r_a @ d @ sub_s, s_a, calc_rest, a_p,
            {"near_scale": s_t, "far_point": m_a.copy(), "taper_origin": sub.copy()})
        align[(side, "talus")] = align[(side, "calcaneus")] = _angle_deg(q_a @ q_t @ q_f)
        subj[(side, "foot")] = float(np.linalg.norm(d_a))
        mod[(side, "foot")] = float(np.linalg.norm(m_a))

        # toes on the toes bone (origin at the MTP, its start)
        mtp_rest = calc_rest + s_a * a_p @ d @ mounts[(side, "calcaneus")].shape(
            model.leg("mtp_in_calcaneus"))
        toes = _optional_joint(skeleton, p + "toes")
        if toes is not None and skeleton.parents[toes[0] - 1] == ja - 1:
            jo, no = toes
            d_o = ends[jo] - starts[jo]
            q_o = (_aligned(skeleton, jo, axes[jo], r_a @ d @ model.leg("toe_direction_in_toes"),
                            d_o, r_a[:, 2]) if np.linalg.norm(d_o) > 1e-9 else np.eye(3))
            put("toes", jo, no, q_o @ r_a, starts[jo], s_a, mtp_rest, a_p)
            align[(side, "toes")] = _angle_deg(q_o @ q_a @ q_t @ q_f)
        else:
            put("toes", ja, na, r_a, ends[ja], s_a, mtp_rest, a_p)
            align[(side, "toes")] = align[(side, "talus")]
