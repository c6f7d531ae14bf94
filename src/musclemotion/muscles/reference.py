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

import numpy as np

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


class ReferenceArm:
    """Both arms of the Holzbaur model posed over F frames (angles in degrees, [F] arrays
    or scalars; the left arm takes the same anatomical angles unless given its own).

    Offers the part of the anatomy interface the muscles use: ``to_world(side, bone,
    points[P, 3]) -> [F, P, 3]`` (the pelvis and leg bones stand still at the model's rest,
    :class:`ModelRestBody`, so trunk lines to the pelvis follow the thorax alone),
    ``rotation``/``origin`` per (side, bone), ``n_frames``.
    """

    def __init__(self, abduction_deg: np.ndarray | float = 0.0,
                 flexion_deg: np.ndarray | float = 0.0,
                 elbow_deg: np.ndarray | float = 0.0, rotation_deg: np.ndarray | float = 0.0,
                 *, left: tuple[np.ndarray | float, ...] | None = None,
                 fps: float = 120.0) -> None:
        right = tuple(np.atleast_1d(np.asarray(a, dtype=float))
                      for a in (abduction_deg, flexion_deg, elbow_deg, rotation_deg))
        lft = right if left is None else tuple(np.atleast_1d(np.asarray(a, dtype=float))
                                               for a in left)
        f = max(len(a) for a in (*right, *lft))
        self.fps = float(fps)
        self.n_frames = f
        self.times_s = np.arange(f) / self.fps
        self.frame_numbers = np.arange(1, f + 1)
        self.rotation: dict[tuple[str, str], np.ndarray] = {}
        self.origin: dict[tuple[str, str], np.ndarray] = {}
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
            for bone, (r, o) in frames.items():
                if side == "left":
                    r, o = MIRROR @ r @ MIRROR, o @ MIRROR
                self.rotation[(side, bone)] = np.array(r)
                self.origin[(side, bone)] = np.array(o)

    def to_world(self, side: str, bone: str, points: np.ndarray) -> np.ndarray:
        """World positions ``[F, P, 3]`` (metres) of ``points`` [P, 3] given in the right-side
        frame of ``bone`` (mirrored for the left side; the thorax, one bone for both sides,
        is never mirrored, as in :class:`musclemotion.anatomy.AnatomyPoses`)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        if bone == "thorax" or side == "":   # one thorax for both sides, never mirrored
            side = "right"
        if (side, bone) not in self.rotation:   # pelvis and legs: the model's, at rest
            rest = ModelRestBody().to_world(side, bone, pts)
            return np.broadcast_to(rest, (self.n_frames, *rest.shape[1:])).copy()
        if side == "left":
            pts = pts @ MIRROR
        r, o = self.rotation[(side, bone)], self.origin[(side, bone)]
        return np.einsum("fij,pj->fpi", r, pts) + o[:, None, :]

    def joint_centre(self, side: str, joint: str) -> np.ndarray:
        """``[F, 3]`` centre of ``"sc"``, ``"ac"``, ``"gh"`` or ``"elbow"``."""
        bone = {"sc": "clavicle", "ac": "scapula", "gh": "humerus", "elbow": "ulna"}[joint]
        return self.origin[(side, bone)].copy()


class ModelRestBody:
    """The whole model at its rest pose, one frame: the arms as :class:`ReferenceArm` at
    rest, the pelvis and legs at the LaiUhlrich2022 default pose placed below the thorax
    (:func:`musclemotion.anatomy.model.model_rest_frames`; every frame parallel to the
    thorax).  The muscle table's sizes belong to this body: it gives each row's model
    rest length.  Same ``to_world`` interface as :class:`ReferenceArm`."""

    def __init__(self) -> None:
        from ..anatomy.model import MIDLINE_BONES, model_rest_frames

        self._arm = ReferenceArm()
        self._legs = model_rest_frames()
        self._midline = MIDLINE_BONES
        self.n_frames = 1
        self.fps = self._arm.fps
        self.times_s = self._arm.times_s
        self.frame_numbers = self._arm.frame_numbers

    def to_world(self, side: str, bone: str, points: np.ndarray) -> np.ndarray:
        """World positions ``[1, P, 3]`` (metres) of ``points`` [P, 3] in the right-side
        frame of ``bone`` (mirrored for the left side; midline bones never mirrored)."""
        if bone not in self._legs:
            return self._arm.to_world(side, bone, points)
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        o, r = self._legs[bone]
        out = pts @ r.T + o
        if side == "left" and bone not in self._midline:
            out = (pts @ MIRROR) @ (MIRROR @ r @ MIRROR).T + o @ MIRROR
        return out[None]
