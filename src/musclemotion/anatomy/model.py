"""The anatomical model's fixed numbers: joint centres in the Holzbaur-family body frames.

Frames (arm26 / TSM2019, RIGHT arm): +x anterior, +y superior, +z lateral (to the right);
metres.  Origins: thorax at the jugular notch, clavicle at the sternoclavicular joint (SC),
scapula at the acromioclavicular joint (AC), humerus at the glenohumeral centre (GH), ulna
at the elbow (humero-ulnar) centre, radius at :data:`RADIUS_IN_ULNA` in the ulna frame.
At the model's anatomical rest pose (arm hanging, elbow straight, palm forward) every body
frame is parallel to the thorax frame.  The left side mirrors the right: a point ``p`` of
the right-side frame is ``diag(1, 1, -1) @ p`` in the left side's (right-handed) frame.

The numbers live in ``musclemotion/data/anatomy/model_frames.json`` with their citation.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources

import numpy as np

#: sides, as the tables spell them
SIDES = ("right", "left")
#: the anatomical bones with a frame; ``thorax`` has side ``""``
BONES = ("thorax", "clavicle", "scapula", "humerus", "ulna", "radius")
#: the arm bones (one per side)
ARM_BONES = BONES[1:]
#: joint centres :meth:`~musclemotion.anatomy.frames.AnatomyPoses.joint_centre` knows
JOINTS = ("sc", "ac", "gh", "elbow", "wrist")
#: the mirror taking right-side local coordinates to left-side ones (z -> -z)
MIRROR = np.diag([1.0, 1.0, -1.0])


@lru_cache(maxsize=1)
def model_table() -> dict[str, object]:
    """The parsed ``model_frames.json`` (joint centres, metres, and citation)."""
    text = resources.files("musclemotion").joinpath("data/anatomy/model_frames.json").read_text()
    return json.loads(text)


def _vec(key: str) -> np.ndarray:
    return np.array(model_table()[key], dtype=float)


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
