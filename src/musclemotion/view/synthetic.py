"""A small hand-built :class:`~musclemotion.geometry.scene.Scene` (two arms flexing at the
elbow, with sticks, bones, a biceps and a triceps per arm and their tendons) and its
muscle curves: for trying the viewer without motion capture, and for its tests.
"""

from __future__ import annotations

import numpy as np

from ..geometry.primitives import frame_from_z, unit_cylinder, unit_sphere
from ..geometry.scene import Part, Scene
from .model import MuscleCurve

UPPER_ARM_M = 0.30
FOREARM_M = 0.26
SHOULDER_Y_M = 1.45
SHOULDER_X_M = 0.20
#: elbow flexion range over the take, radians
FLEXION_RAD = (0.15, 1.9)


def _tube(name: str, layer: str, tissue: str, start: np.ndarray, end: np.ndarray,
          radius_m: float, mesh: object, side: str, joint: str = "", muscle: str = "",
          values: dict[str, np.ndarray] | None = None) -> Part:
    vec = end - start
    length = np.linalg.norm(vec, axis=-1)
    f = len(length)
    scale = np.column_stack([np.full(f, radius_m), np.full(f, radius_m), length])
    return Part(name=name, layer=layer, tissue=tissue, mesh=mesh, translation=start.copy(),
                rotation=frame_from_z(vec), scale=scale, side=side, joint=joint,
                muscle=muscle, values=values or {})


def synthetic_scene(n_frames: int = 90, fps: float = 30.0) -> tuple[Scene, dict]:
    """``(scene, curves)``: both elbows flex and extend once over ``n_frames`` frames at
    ``fps``; each biceps/triceps belly is an ellipsoid between its attachments whose
    radii keep its volume (so it thickens as it shortens); ``curves`` maps
    ``(side, muscle)`` to a :class:`~musclemotion.view.model.MuscleCurve` with the
    attachment-to-attachment length (metres), strain against frame 0 and an activation
    that follows the flexion speed."""
    t = np.arange(n_frames) / fps
    phase = 2 * np.pi * np.arange(n_frames) / max(n_frames, 1)
    flex = FLEXION_RAD[0] + (FLEXION_RAD[1] - FLEXION_RAD[0]) * 0.5 * (1 - np.cos(phase))
    down = np.array([0.0, -1.0, 0.0])
    sphere, tube = unit_sphere(), unit_cylinder()
    names = ["root", "thorax"]
    starts = {"root": np.tile([0.0, 1.0, 0.0], (n_frames, 1)),
              "thorax": np.tile([0.0, 1.0, 0.0], (n_frames, 1))}
    ends = {"root": starts["root"], "thorax": np.tile([0.0, SHOULDER_Y_M, 0.0], (n_frames, 1))}
    parts: list[Part] = [
        _tube("stick/thorax", "skeleton", "stick", starts["thorax"], ends["thorax"], 0.012,
              tube, "", joint="thorax")]
    curves: dict[tuple[str, str], MuscleCurve] = {}
    for side, sx in (("left", 1.0), ("right", -1.0)):
        p = side[0]
        shoulder = np.tile([sx * SHOULDER_X_M, SHOULDER_Y_M, 0.0], (n_frames, 1))
        elbow = shoulder + UPPER_ARM_M * down
        fore_dir = np.column_stack([np.zeros(n_frames), -np.cos(flex), np.sin(flex)])
        wrist = elbow + FOREARM_M * fore_dir
        for name, a, b in ((f"{p}humerus", shoulder, elbow), (f"{p}radius", elbow, wrist)):
            names.append(name)
            starts[name], ends[name] = a, b
            parts.append(_tube(f"stick/{name}", "skeleton", "stick", a, b, 0.012, tube,
                               side, joint=name))
            parts.append(_tube(f"bone/{name}", "bones", "bone", a, b, 0.018, tube, side,
                               joint=name))
        front, back = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])
        muscles = {
            "biceps_long": (shoulder + 0.04 * front, elbow + 0.05 * fore_dir + 0.01 * front),
            "triceps_long": (shoulder + 0.05 * down + 0.04 * back,
                             elbow - 0.03 * fore_dir + 0.02 * back),
        }
        for muscle, (origin, insertion) in muscles.items():
            vec = insertion - origin
            length = np.linalg.norm(vec, axis=-1)
            strain = length / length[0] - 1.0
            activation = np.clip(np.abs(np.gradient(flex)) * fps / 3.0, 0.0, 1.0)
            values = {"strain": strain, "activation": activation}
            belly0, belly1 = origin + 0.2 * vec, origin + 0.85 * vec
            c = 0.5 * np.linalg.norm(belly1 - belly0, axis=-1)
            volume = 4.0 / 3.0 * np.pi * 0.02 * 0.02 * c[0]
            r = np.sqrt(3.0 * volume / (4.0 * np.pi * c))
            parts.append(Part(
                name=f"muscle/{side}/{muscle}/0", layer="muscles", tissue="muscle",
                mesh=sphere, translation=0.5 * (belly0 + belly1),
                rotation=frame_from_z(vec), scale=np.column_stack([r, r, c]), side=side,
                muscle=muscle, values=values))
            parts.append(_tube(f"tendon/{side}/{muscle}/0/0/0", "tendons", "tendon", origin,
                               belly0, 0.004, tube, side, muscle=muscle, values=values))
            parts.append(_tube(f"tendon/{side}/{muscle}/0/1/0", "tendons", "tendon", belly1,
                               insertion, 0.004, tube, side, muscle=muscle, values=values))
            curves[(side, muscle)] = MuscleCurve(side, muscle, length, strain, activation, 1)
    j = len(names)
    parent_of = {"root": -1, "thorax": 0, "lhumerus": 1, "lradius": 2, "rhumerus": 1,
                 "rradius": 4}
    scene = Scene(
        parts=tuple(parts), times_s=t, fps=float(fps), joint_names=tuple(names),
        joint_parents=np.array([parent_of[n] for n in names]),
        joint_positions=np.stack([ends[n] for n in names], axis=1),
        joint_starts=np.stack([starts[n] for n in names], axis=1),
        joint_rotations=np.broadcast_to(np.eye(3), (n_frames, j, 3, 3)).copy(),
        frame_numbers=np.arange(1, n_frames + 1), title="synthetic arms")
    return scene, curves
