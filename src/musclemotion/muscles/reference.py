"""A minimal Holzbaur-frame arm, posed by joint angles: the model the muscle table's numbers
belong to, and an independent reference for tests (not the subject's anatomy).

Bones at rest are parallel to the thorax, as in OpenSim Arm26 (README of the anatomy data):
SC joint at (0.006325, 0.00693, 0.025464) in the thorax, AC at (-0.0143, 0.0201, 0.1355) in
the clavicle, GH at (-0.00955, -0.034001, 0.008997) in the scapula, elbow at (0.0061,
-0.2904, -0.0123) in the humerus, radius origin at (0.0004, -0.0115, 0.020) in the ulna.
The world frame is the thorax frame (x anterior, y up, z to the right); the left side is
the mirror image through the mid-sagittal plane (z -> -z).

Shoulder: ``R = Rz(flexion) @ Rx(-abduction) @ Ry(rotation)`` about the GH centre; elbow:
flexion about Arm26's elbow axis (0.0494, 0.0366, 0.99810825) in the humerus frame.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .table import MIDLINE_BONES

SC = np.array([0.006325, 0.00693, 0.025464])
AC_IN_CLAVICLE = np.array([-0.0143, 0.0201, 0.1355])
GH_IN_SCAPULA = np.array([-0.00955, -0.034001, 0.008997])
ELBOW_IN_HUMERUS = np.array([0.0061, -0.2904, -0.0123])
RADIUS_IN_ULNA = np.array([0.0004, -0.0115, 0.020])
ELBOW_AXIS = np.array([0.0494, 0.0366, 0.99810825])
MIRROR = np.diag([1.0, 1.0, -1.0])


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return Rotation.from_rotvec(np.asarray(angle)[:, None] * axis[None, :]).as_matrix()


class _PosedModel:
    """Bone frames of a model posed over F frames: ``rotation`` / ``origin`` per (side,
    bone); a mid-line bone (thorax, pelvis) is kept once, under side ``"right"``."""

    rotation: dict[tuple[str, str], np.ndarray]
    origin: dict[tuple[str, str], np.ndarray]

    def _setup(self, right: tuple, left: tuple | None, fps: float
               ) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...], int]:
        """Angle arrays of both sides (left = right unless given) and the frame count;
        sets the timing and empty frame dictionaries."""
        r = tuple(np.atleast_1d(np.asarray(a, dtype=float)) for a in right)
        lft = r if left is None else tuple(np.atleast_1d(np.asarray(a, dtype=float))
                                           for a in left)
        f = max(len(a) for a in (*r, *lft))
        self.fps = float(fps)
        self.n_frames = f
        self.times_s = np.arange(f) / self.fps
        self.frame_numbers = np.arange(1, f + 1)
        self.rotation = {}
        self.origin = {}
        return r, lft, f

    def _store(self, side: str, frames: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """Keep the right-side ``frames`` {bone: (R [F, 3, 3], o [F, 3])} for ``side``
        (left: the mirror image)."""
        for bone, (r, o) in frames.items():
            if bone in MIDLINE_BONES:
                if side == "right":
                    self.rotation[(side, bone)] = np.array(r)
                    self.origin[(side, bone)] = np.array(o)
                continue
            if side == "left":
                r, o = MIRROR @ r @ MIRROR, o @ MIRROR
            self.rotation[(side, bone)] = np.array(r)
            self.origin[(side, bone)] = np.array(o)

    def to_world(self, side: str, bone: str, points: np.ndarray) -> np.ndarray:
        """World positions ``[F, P, 3]`` (metres) of ``points`` [P, 3] given in the right-side
        frame of ``bone`` (mirrored for the left side; the thorax and the pelvis, one bone
        for both sides, are never mirrored, as in :class:`musclemotion.anatomy.AnatomyPoses`)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        if bone in MIDLINE_BONES or side == "":   # one bone for both sides, never mirrored
            side = "right"
        if side == "left":
            pts = pts @ MIRROR
        r, o = self.rotation[(side, bone)], self.origin[(side, bone)]
        return np.einsum("fij,pj->fpi", r, pts) + o[:, None, :]


class ReferenceArm(_PosedModel):
    """Both arms of the Holzbaur model posed over F frames (angles in degrees, [F] arrays
    or scalars; the left arm takes the same anatomical angles unless given its own).

    Offers the part of the anatomy interface the muscles use: ``to_world(side, bone,
    points[P, 3]) -> [F, P, 3]``, ``rotation``/``origin`` per (side, bone), ``n_frames``.
    """

    def __init__(self, abduction_deg: np.ndarray | float = 0.0,
                 flexion_deg: np.ndarray | float = 0.0,
                 elbow_deg: np.ndarray | float = 0.0, rotation_deg: np.ndarray | float = 0.0,
                 *, left: tuple[np.ndarray | float, ...] | None = None,
                 fps: float = 120.0) -> None:
        right, lft, f = self._setup((abduction_deg, flexion_deg, elbow_deg, rotation_deg),
                                    left, fps)
        for side, ang in (("right", right), ("left", lft)):
            abd, flex, elb, rot = (np.broadcast_to(a, (f,)) for a in ang)
            eye = np.broadcast_to(np.eye(3), (f, 3, 3))
            r_sh = (_axis_angle([0, 0, 1], np.deg2rad(flex))
                    @ _axis_angle([1, 0, 0], -np.deg2rad(abd))
                    @ _axis_angle([0, 1, 0], np.deg2rad(rot)))
            r_el = r_sh @ _axis_angle(ELBOW_AXIS, np.deg2rad(elb))
            o_cl = np.broadcast_to(SC, (f, 3))
            o_sc = o_cl + AC_IN_CLAVICLE
            o_hu = o_sc + GH_IN_SCAPULA
            o_ul = o_hu + r_sh @ ELBOW_IN_HUMERUS
            o_ra = o_ul + r_el @ RADIUS_IN_ULNA
            frames = {"thorax": (eye, np.zeros((f, 3))), "clavicle": (eye, o_cl),
                      "scapula": (eye, o_sc), "humerus": (r_sh, o_hu), "ulna": (r_el, o_ul),
                      "radius": (r_el, o_ra)}
            self._store(side, frames)

    def joint_centre(self, side: str, joint: str) -> np.ndarray:
        """``[F, 3]`` centre of ``"sc"``, ``"ac"``, ``"gh"`` or ``"elbow"``."""
        bone = {"sc": "clavicle", "ac": "scapula", "gh": "humerus", "elbow": "ulna"}[joint]
        return self.origin[(side, bone)].copy()


# ---------------------------------------------------------------- the LaiUhlrich2022 leg
#: our leg bone -> the LaiUhlrich2022 (OpenSim) body whose frame it is
LEG_BODIES = {"pelvis": "pelvis", "femur": "femur_r", "patella": "patella_r",
              "tibia": "tibia_r", "talus": "talus_r", "calcaneus": "calcn_r", "toes": "toes_r"}
#: the leg model's coordinates (OpenSim names without ``_r``), as ReferenceLeg's arguments
LEG_COORDINATES = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle",
                   "ankle_angle", "subtalar_angle", "mtp_angle")
LEG_MODEL = Path(__file__).resolve().parents[1] / "data" / "anatomy" / "laiuhlrich2022_leg.json"


def fmm_spline(x: np.ndarray, y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """OpenSim ``SimmSpline`` at ``t``: the cubic spline through the knots ``(x, y)`` whose
    third derivative at each end equals that of the cubic through the four end knots
    (Forsythe, Malcolm & Moler 1977); two knots: the straight line; outside the knots the
    end cubic goes on."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    t = np.asarray(t, dtype=float)
    n = len(x)
    if n == 2:
        return y[0] + (y[1] - y[0]) * (t - x[0]) / (x[1] - x[0])
    h = np.diff(x)
    slope = np.diff(y) / h
    # unknowns: second derivatives m[0..n-1]
    a = np.zeros((n, n))
    rhs = np.zeros(n)
    for i in range(1, n - 1):
        a[i, i - 1:i + 2] = h[i - 1], 2 * (h[i - 1] + h[i]), h[i]
        rhs[i] = 6 * (slope[i] - slope[i - 1])

    def third(xs: np.ndarray, ys: np.ndarray) -> float:
        """6 x the third divided difference (the cubic's third derivative)."""
        d = list(ys)
        for k in range(1, 4):
            d = [(d[j + 1] - d[j]) / (xs[j + k] - xs[j]) for j in range(len(d) - 1)]
        return 6.0 * d[0]

    if n > 3:
        a[0, :2] = -1.0 / h[0], 1.0 / h[0]
        rhs[0] = third(x[:4], y[:4])
        a[-1, -2:] = -1.0 / h[-1], 1.0 / h[-1]
        rhs[-1] = third(x[-4:], y[-4:])
    else:                               # three knots: zero third derivative at the ends
        a[0, :2] = -1.0, 1.0
        a[-1, -2:] = -1.0, 1.0
    m = np.linalg.solve(a, rhs)
    i = np.clip(np.searchsorted(x, t, side="right") - 1, 0, n - 2)
    u = t - x[i]
    hi = h[i]
    b = slope[i] - hi * (2 * m[i] + m[i + 1]) / 6.0
    return y[i] + u * (b + u * (m[i] / 2.0 + u * (m[i + 1] - m[i]) / (6.0 * hi)))


def _leg_function(fn: dict, q: np.ndarray) -> np.ndarray:
    """A joint axis function (``linear``, ``constant``, ``polynomial`` with coefficients
    highest order first, ``spline`` = SimmSpline) of the coordinate values ``q`` [F] rad."""
    kind = fn["type"]
    if kind == "linear":
        return fn["slope"] * q + fn["intercept"]
    if kind == "constant":
        return np.full(q.shape, float(fn["value"]))
    if kind == "polynomial":
        return np.polyval(np.asarray(fn["coefficients"], dtype=float), q)
    if kind == "spline":
        return fmm_spline(fn["x"], fn["y"], q)
    raise ValueError(f"unknown joint function {kind!r}")


def load_leg_model(path: str | Path | None = None) -> dict:
    """The leg model's joints (``data/anatomy/laiuhlrich2022_leg.json``, written by
    ``data/muscles/build_leg_muscles.py`` from the LaiUhlrich2022 numbers)."""
    p = Path(path) if path is not None else LEG_MODEL
    return json.loads(p.read_text(encoding="utf-8"))


class ReferenceLeg(_PosedModel):
    """Both legs of the LaiUhlrich2022 model (Rajagopal 2016, Lai 2017, Uhlrich 2022; our
    bones = its body frames, see :data:`LEG_BODIES`) posed by its OpenSim coordinates in
    degrees ([F] arrays or scalars): hip flexion, adduction, rotation; knee angle (the
    walker knee's polynomial rotations and translations, and the patella on its splines of
    the same angle, the model's coupler constraint); ankle, subtalar and MTP angles.  The
    left leg takes the same angles unless given its own (``left`` = a tuple in the order of
    :data:`LEG_COORDINATES`) and is the mirror image (z -> -z).

    The world frame is the pelvis frame (x anterior, y up, z to the right), metres; the
    pelvis is one bone for both sides (side ``""``; kept under ``"right"``).  Offers
    ``to_world``, ``rotation`` / ``origin`` per (side, bone), ``n_frames``, as
    :class:`ReferenceArm`.

    CustomJoint convention (as OpenSim; checked there to 4e-16 for the knee): rotations in
    the order listed, each about its axis in the frame rotated by the previous ones;
    translations along the parent offset frame's axes; child origin in the parent =
    ``p_parent + R_parent t - R_rel p_child``, ``R_rel = R_parent R_joint R_child^T``.
    """

    def __init__(self, hip_flexion_deg: np.ndarray | float = 0.0,
                 hip_adduction_deg: np.ndarray | float = 0.0,
                 hip_rotation_deg: np.ndarray | float = 0.0,
                 knee_deg: np.ndarray | float = 0.0, ankle_deg: np.ndarray | float = 0.0,
                 subtalar_deg: np.ndarray | float = 0.0, mtp_deg: np.ndarray | float = 0.0,
                 *, left: tuple[np.ndarray | float, ...] | None = None,
                 fps: float = 120.0, model: dict | None = None) -> None:
        self.model = model if model is not None else load_leg_model()
        right, lft, f = self._setup((hip_flexion_deg, hip_adduction_deg, hip_rotation_deg,
                                     knee_deg, ankle_deg, subtalar_deg, mtp_deg), left, fps)
        for side, ang in (("right", right), ("left", lft)):
            q = {name: np.deg2rad(np.broadcast_to(a, (f,)))
                 for name, a in zip(LEG_COORDINATES, ang, strict=True)}
            self._store(side, leg_body_frames(q, self.model))


def leg_body_frames(coordinates_rad: dict[str, np.ndarray], model: dict | None = None
                    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Frames of the right leg's bones in the pelvis frame: ``{bone: (R [F, 3, 3] columns =
    the bone's axes, origin [F, 3] metres)}`` for the LaiUhlrich2022 coordinates
    ``coordinates_rad`` (names of :data:`LEG_COORDINATES`, [F] radians; missing ones 0;
    ``knee_angle_beta``, the patella's, defaults to ``knee_angle`` as the model's coupler
    constraint sets it).  ``model``: the joints (default :func:`load_leg_model`).  The
    patella rides its splines of the knee angle; the same function poses the model for
    :class:`ReferenceLeg`."""
    model = model if model is not None else load_leg_model()
    arrays = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in coordinates_rad.items()}
    f = max(len(v) for v in arrays.values()) if arrays else 1
    q = {k: np.broadcast_to(arrays.get(k, np.zeros(1)), (f,)) for k in LEG_COORDINATES}
    q["knee_angle_beta"] = np.broadcast_to(arrays.get("knee_angle_beta", q["knee_angle"]), (f,))
    frames = {"pelvis": (np.broadcast_to(np.eye(3), (f, 3, 3)), np.zeros((f, 3)))}
    for joint in model["joints"]:                       # parents before children
        r_par, o_par = frames[joint["parent"]]
        r_rel, p_rel = _joint_transform(joint, q, f)
        frames[joint["child"]] = (r_par @ r_rel, o_par + np.einsum("fij,fj->fi", r_par, p_rel))
    body_of = {v: k for k, v in LEG_BODIES.items()}
    return {body_of[b]: fr for b, fr in frames.items()}


def _joint_transform(joint: dict, q: dict[str, np.ndarray], f: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``[F, 3, 3]`` of the child body in the parent body and the child origin in
    the parent ``[F, 3]`` for one joint of the leg model (see :class:`ReferenceLeg`)."""
    rp = np.asarray(joint["parent_rotation"], dtype=float)
    rc = np.asarray(joint["child_rotation"], dtype=float)
    r_joint = np.broadcast_to(np.eye(3), (f, 3, 3))
    t = np.zeros((f, 3))
    for ax in joint["axes"]:
        coord = ax.get("coordinate", "")
        val = _leg_function(ax["function"], q[coord] if coord else np.zeros(f))
        axis = np.asarray(ax["axis"], dtype=float)
        if ax["kind"] == "rotation":
            r_joint = r_joint @ _axis_angle(axis, val)
        else:
            t = t + val[:, None] * axis[None, :]
    r_rel = rp @ r_joint @ rc.T
    p = (np.asarray(joint["parent_location"], dtype=float) + t @ rp.T
         - np.einsum("fij,j->fi", r_rel, np.asarray(joint["child_location"], dtype=float)))
    return r_rel, p


class ReferenceBody:
    """The model at rest as one anatomy: :class:`ReferenceArm` for the arm bones and
    :class:`ReferenceLeg` for the leg bones, the pelvis placed below the thorax (and the
    torso on it) by the model's estimate (:meth:`to_world`).  Used for each row's
    model-size length."""

    def __init__(self, arm: ReferenceArm | None = None,
                 leg: ReferenceLeg | None = None) -> None:
        self.arm = arm if arm is not None else ReferenceArm()
        self.leg = leg if leg is not None else ReferenceLeg()
        self.n_frames = self.arm.n_frames

    def to_world(self, side: str, bone: str, points: np.ndarray) -> np.ndarray:
        """As :meth:`ReferenceArm.to_world` / :meth:`ReferenceLeg.to_world` by bone, in the
        thorax's world: the pelvis stands ``pelvis_in_thorax_estimate`` below the thorax
        (frames parallel) and the ``torso`` (gait2392's lumbar body) at the lumbar joint,
        parallel to the pelvis, so the trunk muscles joining pelvis, torso and thorax get
        a model length (the leg muscles' lengths do not change: one shift for them all)."""
        from ..anatomy.model import leg, lumbar_in_pelvis

        below = leg("pelvis_in_thorax_estimate")
        if bone == "torso":
            pts = np.asarray(points, dtype=float).reshape(-1, 3)     # midline: no mirror
            o, r = self.leg.origin[("right", "pelvis")], self.leg.rotation[("right", "pelvis")]
            return (np.einsum("fij,pj->fpi", r, pts + lumbar_in_pelvis())
                    + (o + below)[:, None, :])
        if bone in LEG_BODIES:
            return self.leg.to_world(side, bone, points) + below
        return self.arm.to_world(side, bone, points)
