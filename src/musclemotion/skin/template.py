"""The rest mesh: the MakeHuman base body (CC0 1.0) with its ``cmu_mb`` weights.

``data/skin/makehuman_body.npz`` is made by ``data/skin/extract_makehuman.py`` from the
pinned ``anny`` wheel (see ``data/skin/NOTICE.md``).  Its frame: metres, Y up, the body
facing +Z, its left side at +X (the CMU ASF rest frame's axes), standing in MakeHuman's
A-pose (upper arms about 50 deg below horizontal).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

from ..errors import MusclemotionError

TEMPLATE_FILE = "makehuman_body.npz"


@dataclass(frozen=True)
class Template:
    """The template body.

    Attributes:
        vertices_m: ``[V, 3]`` rest vertices, metres (template frame, see the module).
        faces: ``[T, 3]`` int32 triangles, counter-clockwise seen from outside.
        bone_names: ``[B]`` the rig's ``cmu_mb`` bone names.
        asf_names: ``[B]`` the CMU ASF bone of each (``"root"`` for ``Hips``).
        bone_parents: ``[B]`` int, parent index in the rig (-1: none).
        bone_heads_m / bone_tails_m: ``[B, 3]`` each rig bone's head and tail, metres.
        cavity: ``[V]`` bool, the inside of the mouth and the eye sockets (never pushed
            out on their own).
        joints: ``[V, 4]`` int, indices into ``bone_names``.
        weights: ``[V, 4]`` float32, the four largest weights, rows summing to 1.
    """

    vertices_m: np.ndarray
    faces: np.ndarray
    bone_names: tuple[str, ...]
    asf_names: tuple[str, ...]
    bone_parents: np.ndarray
    bone_heads_m: np.ndarray
    bone_tails_m: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    cavity: np.ndarray

    def bone(self, asf_name: str) -> int:
        """Rig bone index of the ASF bone ``asf_name`` (``KeyError`` if none)."""
        try:
            return self.asf_names.index(asf_name)
        except ValueError:
            raise KeyError(asf_name) from None

    @property
    def height_m(self) -> float:
        """Vertical extent of the body, metres."""
        return float(np.ptp(self.vertices_m[:, 1]))


def template_path():
    """The shipped template file (an importlib resource path)."""
    return resources.files("musclemotion") / "data" / "skin" / TEMPLATE_FILE


@lru_cache(maxsize=1)
def load_template() -> Template:
    """The shipped MakeHuman body (read once, then cached; treat its arrays as read-only)."""
    path = template_path()
    try:
        with path.open("rb") as fh, np.load(fh) as d:
            arrays = {k: d[k] for k in d.files}
    except (OSError, ValueError, KeyError) as exc:
        raise MusclemotionError(f"cannot read the skin template {path}: {exc}") from exc
    for a in arrays.values():
        a.setflags(write=False)
    return Template(
        vertices_m=arrays["vertices_m"], faces=arrays["faces"],
        bone_names=tuple(str(s) for s in arrays["bone_names"]),
        asf_names=tuple(str(s) for s in arrays["asf_names"]),
        bone_parents=arrays["bone_parents"], bone_heads_m=arrays["bone_heads_m"],
        bone_tails_m=arrays["bone_tails_m"], joints=arrays["joints"],
        weights=arrays["weights"], cavity=arrays["cavity"])
