"""The anatomical model's fixed numbers: joint centres in the Holzbaur-family body frames
(arm) and the LaiUhlrich2022 body frames (pelvis and leg).

Frames (arm26 / TSM2019, RIGHT arm): +x anterior, +y superior, +z lateral (to the right);
metres.  Origins: thorax at the jugular notch, clavicle at the sternoclavicular joint (SC),
scapula at the acromioclavicular joint (AC), humerus at the glenohumeral centre (GH), ulna
at the elbow (humero-ulnar) centre, radius at :data:`RADIUS_IN_ULNA` in the ulna frame.
At the model's anatomical rest pose (arm hanging, elbow straight, palm forward) every body
frame is parallel to the thorax frame.  The left side mirrors the right: a point ``p`` of
the right-side frame is ``diag(1, 1, -1) @ p`` in the left side's (right-handed) frame.

Lower limb (LaiUhlrich2022, RIGHT leg; OpenSim axes +x anterior, +y superior, +z to the
right, metres): pelvis (origin mid-sagittal at about the ASIS level), femur (origin at the
hip centre), patella (moves on splines of the knee angle), tibia (origin near the knee
centre), talus (origin at the ankle centre), calcaneus (OpenSim ``calcn_r``, origin at the
subtalar joint), toes (origin at the MTP joint).  At the model's default pose (standing,
femur vertical, knee straight, foot flat) every leg frame is parallel to the pelvis frame.

The numbers live in ``musclemotion/data/anatomy/model_frames.json`` (arm) and
``lower_limb_frames.json`` (leg, written by ``extract_lower_limb.py``) with their citations.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources

import numpy as np

#: sides, as the tables spell them
SIDES = ("right", "left")
#: the arm bones (one per side)
ARM_BONES = ("clavicle", "scapula", "humerus", "ulna", "radius")
#: the leg bones (one per side)
LEG_BONES = ("femur", "patella", "tibia", "talus", "calcaneus", "toes")
#: bones on the mid-sagittal plane, one frame for both sides (side ``""``)
MIDLINE_BONES = ("thorax", "pelvis", "torso")
#: the anatomical bones with a frame; ``thorax``, ``pelvis`` and ``torso`` have side ``""``
#: (``torso``: gait2392's lumbar body, riding on CMU ``lowerback``; no mesh)
BONES = ("thorax", *ARM_BONES, "pelvis", *LEG_BONES, "torso")
#: second frames of a bone, and the bone each one carries (its shape, scale and points):
#: ``shank`` is the tibia as the mocap shank carries it, without the walker knee's coupled
#: rotation and translation, which the ``tibia`` frame (the knee's geometry) takes
#: (:func:`~musclemotion.anatomy.frames.pose_anatomy`)
FRAMES = {"shank": "tibia"}
#: each bone's parent in the model chain (the bone its proximal joint connects to)
PARENT = {"thorax": "pelvis", "clavicle": "thorax", "scapula": "clavicle",
          "humerus": "scapula", "ulna": "humerus", "radius": "ulna", "pelvis": "",
          "femur": "pelvis", "patella": "femur", "tibia": "femur", "talus": "tibia",
          "calcaneus": "talus", "toes": "calcaneus", "torso": "pelvis"}
#: joint centres :meth:`~musclemotion.anatomy.frames.AnatomyPoses.joint_centre` knows
JOINTS = ("sc", "ac", "gh", "elbow", "wrist", "hip", "knee", "ankle", "subtalar", "mtp")
#: the mirror taking right-side local coordinates to left-side ones (z -> -z)
MIRROR = np.diag([1.0, 1.0, -1.0])


@lru_cache(maxsize=1)
def model_table() -> dict[str, object]:
    """The parsed ``model_frames.json`` (joint centres, metres, and citation)."""
    text = resources.files("musclemotion").joinpath("data/anatomy/model_frames.json").read_text()
    return json.loads(text)


@lru_cache(maxsize=1)
def leg_table() -> dict[str, object]:
    """The parsed ``lower_limb_frames.json`` (LaiUhlrich2022 joints, metres, radians)."""
    text = resources.files("musclemotion").joinpath(
        "data/anatomy/lower_limb_frames.json").read_text()
    return json.loads(text)


def _vec(key: str) -> np.ndarray:
    return np.array(model_table()[key], dtype=float)


def leg(key: str) -> np.ndarray:
    """One entry of :func:`leg_table` as a float array (e.g. ``"hip_in_pelvis"``, metres:
    see that file's notes for every key)."""
    return np.array(leg_table()[key], dtype=float)


def side_of(bone: str, side: str) -> str:
    """The side a ``(side, bone)`` key uses: ``""`` for midline bones, else ``side``."""
    return "" if bone in MIDLINE_BONES else side


def sc_in_thorax() -> np.ndarray:
    """SC joint in the thorax frame, metres (TSM2019 ``sternoclavicular``)."""
    return _vec("sc_in_thorax")


def ac_in_clavicle() -> np.ndarray:
    """AC joint (scapula origin) in the clavicle frame, metres."""
    return _vec("ac_in_clavicle")


def gh_in_scapula() -> np.ndarray:
    """GH centre in the scapula frame, metres (TSM2019 ``GlenoHumeral``)."""
    return _vec("gh_in_scapula")


def elbow_in_humerus() -> np.ndarray:
    """Elbow centre in the humerus frame, metres (arm26 ``r_elbow``); its norm, 0.2907 m,
    is the model's humerus length."""
    return _vec("elbow_in_humerus")


def radius_in_ulna() -> np.ndarray:
    """Radius frame origin in the ulna frame, metres (TSM2019 ``radioulnar``)."""
    return _vec("radius_in_ulna")


def wrist_in_radius() -> np.ndarray:
    """Wrist (radiocarpal) centre in the radius frame, metres (TSM2019 ``rc``)."""
    return _vec("wrist_in_radius")


def wrist_in_ulna() -> np.ndarray:
    """Wrist centre in the ulna frame, metres; its norm, 0.258 m, is the model's forearm
    length (elbow to wrist)."""
    return radius_in_ulna() + wrist_in_radius()


def gh_in_thorax() -> np.ndarray:
    """GH centre in the thorax frame at the rest pose (all frames parallel), metres."""
    return sc_in_thorax() + ac_in_clavicle() + gh_in_scapula()


def arm26_base_to_scapula(points_base: np.ndarray) -> np.ndarray:
    """Points of arm26's fused ``base`` body (thorax + scapula) in our scapula frame.

    arm26's base is the thorax frame with the shoulder girdle at its neutral, so the
    frames are parallel; the translation makes arm26's shoulder centre coincide with our
    GH centre.  ``points_base`` ``[..., 3]`` metres -> ``[..., 3]`` metres.
    """
    p = np.asarray(points_base, dtype=float)
    return p - _vec("arm26_shoulder_in_base") + gh_in_scapula()


def holzbaur_point(body: str, muscle_key: str, point: np.ndarray) -> tuple[str, np.ndarray]:
    """A path point of arm26 or TSM2019 (``body`` as the source model names it) as
    ``(our bone, point in its frame)``, metres: arm26's ``base`` goes to the scapula
    frame, ``r_humerus`` is our humerus, ``r_ulna_radius_hand`` our ulna -- or our radius
    for the biceps, which inserts on the radial tuberosity.  TSM2019 bodies are ours."""
    p = np.asarray(point, dtype=float)
    if body == "base":
        return "scapula", arm26_base_to_scapula(p)
    if body == "r_humerus":
        return "humerus", p
    if body == "r_ulna_radius_hand":
        if muscle_key.startswith("biceps"):
            return "radius", p - radius_in_ulna()
        return "ulna", p
    return body, p


def humerus_length_m() -> float:
    """The model's humerus length |GH -> elbow|, metres (0.2907)."""
    return float(np.linalg.norm(elbow_in_humerus()))


def forearm_length_m() -> float:
    """The model's forearm length |elbow -> wrist|, metres (0.258)."""
    return float(np.linalg.norm(wrist_in_ulna()))


# ------------------------------------------------------------------ lower limb
def femur_length_m() -> float:
    """The model's femur length |hip -> knee centre|, metres (0.4096)."""
    return float(np.linalg.norm(leg("knee_in_femur")))


def tibia_vector() -> np.ndarray:
    """Knee centre -> ankle centre in the tibia frame, metres (knee angle 0)."""
    return leg("ankle_in_tibia") - leg("knee_in_tibia")


def foot_vector() -> np.ndarray:
    """Ankle centre -> MTP joint in the talus frame (subtalar angle 0), metres: the
    direction CMU's ``foot`` bone runs (ankle -> ball of the foot)."""
    return leg("subtalar_in_talus") + leg("mtp_in_calcaneus")


def tibia_in_femur() -> np.ndarray:
    """Tibia origin in the femur frame at knee angle 0 (walker knee), metres."""
    return leg("knee_in_femur") - leg("knee_in_tibia") + knee_translation(np.zeros(1))[0] \
        @ leg("knee_offset_rotation").T


def knee_translation(knee_rad: np.ndarray) -> np.ndarray:
    """``[F, 3]`` the walker knee's translation functions of the knee angle ``[F]`` (rad),
    along the knee offset frame's axes, metres (add ``knee_offset_rotation @ t`` to the
    tibia origin in the femur frame)."""
    q = np.asarray(knee_rad, dtype=float)
    return np.stack([np.polyval(c, q) for c in leg_table()["knee_translation_poly"]], axis=-1)


def _fmm_coefficients(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray]:
    """Cubic spline coefficients ``(b, c, d)`` as OpenSim's ``SimmSpline`` computes them
    (Forsythe, Malcolm & Moler 1977 ``spline``: end conditions match the third derivative
    of the cubics through the first and last four knots; at least 4 knots)."""
    n = len(x)
    h = np.diff(x)
    slope = np.diff(y) / h
    diag = np.empty(n)
    c = np.empty(n)
    diag[1:-1] = 2.0 * (h[:-1] + h[1:])
    diag[0], diag[-1] = -h[0], -h[-1]
    c[1:-1] = np.diff(slope)
    c0 = c[2] / (x[3] - x[1]) - c[1] / (x[2] - x[0])
    cn = c[-2] / (x[-1] - x[-3]) - c[-3] / (x[-2] - x[-4])
    c[0] = c0 * h[0] ** 2 / (x[3] - x[0])
    c[-1] = -cn * h[-1] ** 2 / (x[-1] - x[-4])
    for i in range(1, n):                      # tridiagonal elimination (13 knots)
        t = h[i - 1] / diag[i - 1]
        diag[i] -= t * h[i - 1]
        c[i] -= t * c[i - 1]
    c[-1] /= diag[-1]
    for i in range(n - 2, -1, -1):
        c[i] = (c[i] - h[i] * c[i + 1]) / diag[i]
    b = np.empty(n)
    d = np.empty(n)
    b[-1] = slope[-1] + h[-1] * (c[-2] + 2.0 * c[-1])
    b[:-1] = slope - h * (c[1:] + 2.0 * c[:-1])
    d[:-1] = (c[1:] - c[:-1]) / h
    d[-1] = d[-2]
    return b, 3.0 * c, d


def simm_spline(knots: np.ndarray, values: np.ndarray, x: np.ndarray) -> np.ndarray:
    """OpenSim ``SimmSpline`` through ``(knots, values)`` evaluated at ``x`` (any shape);
    outside the knots it continues along the end tangents (as OpenSim does)."""
    k = np.asarray(knots, dtype=float)
    v = np.asarray(values, dtype=float)
    b, c, d = _fmm_coefficients(k, v)
    xs = np.asarray(x, dtype=float)
    i = np.clip(np.searchsorted(k, xs, side="right") - 1, 0, len(k) - 2)
    t = xs - k[i]
    inner = v[i] + t * (b[i] + t * (c[i] + t * d[i]))
    lo = v[0] + b[0] * (xs - k[0])
    hi = v[-1] + b[-1] * (xs - k[-1])
    return np.where(xs < k[0], lo, np.where(xs > k[-1], hi, inner))


def patella_in_femur(knee_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Patella frame in the femur frame at knee angles ``[F]`` (rad): origin ``[F, 3]``
    metres and rotation ``[F, 3, 3]`` (about z), from the LaiUhlrich2022 patellofemoral
    splines (knee_angle_r_beta = knee_angle_r, the model's coupler)."""
    t = leg_table()
    q = np.asarray(knee_rad, dtype=float)
    k = np.array(t["patella_knots_rad"])
    o = np.stack([simm_spline(k, t["patella_translation_x_m"], q),
                  simm_spline(k, t["patella_translation_y_m"], q),
                  np.full(q.shape, float(t["patella_translation_z_m"]))], axis=-1)
    o = o + leg("patella_in_femur")
    a = simm_spline(k, t["patella_rotation_z_rad"], q)
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((*q.shape, 3, 3))
    r[..., 0, 0], r[..., 0, 1], r[..., 1, 0], r[..., 1, 1] = c, -s, s, c
    r[..., 2, 2] = 1.0
    return o, r


def lumbar_in_pelvis() -> np.ndarray:
    """gait2392's lumbar (back) joint in our pelvis frame, metres: the origin of the
    ``torso`` frame (gait2392's torso body, parallel to the pelvis at rest, scaled as the
    pelvis).  gait2392 gives (-0.1007, 0.0815, 0) in its pelvis, carried into ours by the
    fit of data/muscles/trunk_from_models.py."""
    return _vec("lumbar_in_pelvis")


def model_rest_frames() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{bone: (origin [3], rotation [3, 3])}`` of the pelvis and the right leg at the
    model's rest pose (standing, knee straight, foot flat), in the thorax frame, metres
    (the pelvis placed by the ``pelvis_in_thorax_estimate``; every frame parallel)."""
    eye = np.eye(3)
    o_p = leg("pelvis_in_thorax_estimate")
    o_f = o_p + leg("hip_in_pelvis")
    o_pat, r_pat = patella_in_femur(np.zeros(1))
    o_t = o_f + tibia_in_femur()
    o_a = o_t + leg("ankle_in_tibia")
    o_c = o_a + leg("subtalar_in_talus")
    return {"pelvis": (o_p, eye), "torso": (o_p + lumbar_in_pelvis(), eye),
            "femur": (o_f, eye), "patella": (o_f + o_pat[0], r_pat[0]),
            "tibia": (o_t, eye), "talus": (o_a, eye), "calcaneus": (o_c, eye),
            "toes": (o_c + leg("mtp_in_calcaneus"), eye)}
