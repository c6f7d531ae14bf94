"""DAS3 body frames -> our (Holzbaur-family) body frames.

DAS3 (Dynamic Arm Simulator 3) expresses its points and bone meshes in its own body frames
(thorax: +x lateral, +y superior, +z posterior; the arm bodies rotated differently again).
``data/anatomy/das3_to_holzbaur.json`` holds, per bone, an affine map
``p_ours = matrix @ p_das3 + translation_m`` (metres) fitted as that file's ``method``
says; the scapula and thorax maps are approximate.  The muscle table may use this to bring
DAS3 attachment points into our frames.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources

import numpy as np

from ..errors import MusclemotionError
from .model import BONES

#: DAS3 body names of our bones
DAS3_BODIES = {"thorax": "thorax", "clavicle": "clavicle_r", "scapula": "scapula_r",
               "humerus": "humerus_r", "ulna": "ulna_r", "radius": "radius_r"}
#: the shared DAS3 mesh files of our bones
DAS3_MESHES = {"thorax": "das3_ground_ribs.obj", "clavicle": "das3_rclavicle.obj",
               "scapula": "das3_rscapula.obj", "humerus": "das3_rhumerus.obj",
               "ulna": "das3_rulna.obj", "radius": "das3_rradius.obj"}


@lru_cache(maxsize=1)
def registration_table() -> dict[str, object]:
    """The parsed ``das3_to_holzbaur.json``."""
    text = resources.files("musclemotion").joinpath(
        "data/anatomy/das3_to_holzbaur.json").read_text()
    return json.loads(text)


def das3_affine(bone: str) -> tuple[np.ndarray, np.ndarray]:
    """``(matrix [3, 3], translation [3] metres)`` of the DAS3 -> ours map of ``bone``."""
    if bone not in BONES:
        raise MusclemotionError(f"unknown anatomical bone {bone!r}")
    entry = registration_table()["bones"][bone]
    return np.array(entry["matrix"], dtype=float), np.array(entry["translation_m"], dtype=float)


def das3_to_holzbaur(bone: str, points: np.ndarray) -> np.ndarray:
    """Points ``[..., 3]`` in DAS3's frame of ``bone`` (metres) -> our right-side frame."""
    m, t = das3_affine(bone)
    return np.asarray(points, dtype=float) @ m.T + t
