"""A small hand-built :class:`~musclemotion.geometry.scene.Scene` for tests, benchmarks and
smoke runs of the renderer without mocap: a standing figure curling its left forearm.

Geometry (metres, Y up, the subject faces +z, its left is +x): bones are unit cylinders,
the head a sphere, muscle bellies unit spheres scaled into ellipsoids (volume kept: the
cross-section radius grows as the belly shortens), tendons thin cylinders, legs sticks.
The left elbow flexes from 0 to ``curl_deg`` and back over the take (one cosine cycle);
the biceps' activation follows the flexion.
"""

from __future__ import annotations

import numpy as np

from ..geometry.primitives import frame_from_z, unit_cylinder, unit_sphere
from ..geometry.scene import Part, Scene

JOINTS = ("root", "lfemur", "rfemur", "lowerback", "head", "lhumerus", "lradius",
          "rhumerus", "rradius")
PARENTS = np.array([-1, 0, 0, 0, 3, 3, 5, 3, 7])


def _seg(name: str, layer: str, tissue: str, start: np.ndarray, end: np.ndarray,
         radius: float, mesh=None, **kw) -> Part:
    vec = end - start
    length = np.linalg.norm(vec, axis=-1)
    f = start.shape[0]
    return Part(name=name, layer=layer, tissue=tissue, mesh=mesh or unit_cylinder(),
                translation=start.copy(), rotation=frame_from_z(vec, np.array([1.0, 0, 0])),
                scale=np.column_stack([np.full(f, radius), np.full(f, radius), length]), **kw)


def _belly(name: str, a: np.ndarray, b: np.ndarray, offset: np.ndarray, volume_m3: float,
           activation: np.ndarray, rest_length_m: float, side: str, muscle: str) -> list[Part]:
    """A volume-keeping ellipsoid spanning the middle 70 % of a..b, pushed by ``offset``,
    plus its two tendons to a and b."""
    centre = 0.5 * (a + b) + offset
    vec = b - a
    length = np.linalg.norm(vec, axis=-1)
    half = 0.35 * length
    radius = np.sqrt(volume_m3 / (4.0 / 3.0 * np.pi * half))
    f = a.shape[0]
    rot = frame_from_z(vec, np.array([1.0, 0, 0]))
    strain = length / rest_length_m - 1.0
    values = {"activation": activation, "strain": strain}
    belly = Part(name=f"muscle/{side}/{muscle}/0", layer="muscles", tissue="muscle",
                 mesh=unit_sphere(), translation=centre, rotation=rot,
                 scale=np.column_stack([radius, radius, half]), side=side, muscle=muscle,
                 values=values)
    d = vec / length[:, None]
    ends = (centre - d * half[:, None], centre + d * half[:, None])
    tendons = [_seg(f"tendon/{side}/{muscle}/0/0/0", "tendons", "tendon", a, ends[0],
                    0.004, side=side, muscle=muscle, values=values),
               _seg(f"tendon/{side}/{muscle}/0/1/0", "tendons", "tendon", ends[1], b,
                    0.004, side=side, muscle=muscle, values=values)]
    del f
    return [belly, *tendons]


def arm_curl_scene(n_frames: int = 60, fps: float = 30.0, curl_deg: float = 130.0,
                   walk_m_per_s: float = 0.0, extra_muscles: int = 0) -> Scene:
    """The figure over ``n_frames`` frames at ``fps`` frames/s.

    ``walk_m_per_s`` moves the whole body along +x (for camera tests);
    ``extra_muscles`` adds that many more bellies (with tendons) per arm, spread around
    the upper arm and forearm, to make a scene as heavy as the full muscle set.
    """
    t = np.arange(n_frames) / fps
    phase = 0.5 - 0.5 * np.cos(2 * np.pi * t / max(t[-1], 1e-9)) if n_frames > 1 else np.zeros(1)
    theta = np.radians(curl_deg) * phase                    # left elbow flexion
    f = n_frames
    shift = np.zeros((f, 3))
    shift[:, 0] = walk_m_per_s * t

    def at(x: float, y: float, z: float) -> np.ndarray:
        return np.array([x, y, z]) + shift

    root = at(0, 1.0, 0)
    hip_l, hip_r = at(0.1, 1.0, 0), at(-0.1, 1.0, 0)
    knee_l, knee_r = at(0.1, 0.05, 0.02), at(-0.1, 0.05, 0.02)
    neck = at(0, 1.45, 0)
    crown = at(0, 1.72, 0)
    sh_l, sh_r = at(0.2, 1.42, 0), at(-0.2, 1.42, 0)
    el_l, el_r = at(0.22, 1.12, 0), at(-0.22, 1.12, 0)
    fore = 0.27
    wr_l = el_l + fore * np.column_stack([np.zeros(f), -np.cos(theta), np.sin(theta)])
    wr_r = at(-0.22, 1.12 - fore, 0.0)
    starts = np.stack([root, hip_l, hip_r, root, neck, sh_l, el_l, sh_r, el_r], axis=1)
    ends = np.stack([root, knee_l, knee_r, neck, crown, el_l, wr_l, el_r, wr_r], axis=1)
    rots = np.broadcast_to(np.eye(3), (f, len(JOINTS), 3, 3)).copy()
    c, s = np.cos(theta), np.sin(theta)
    rots[:, 6] = np.stack([np.stack([np.ones(f), 0 * c, 0 * c], -1),
                           np.stack([0 * c, c, -s], -1),
                           np.stack([0 * c, s, c], -1)], axis=1)
    parts: list[Part] = [
        _seg("stick/lfemur", "skeleton", "stick", hip_l, knee_l, 0.02, side="left",
             joint="lfemur"),
        _seg("stick/rfemur", "skeleton", "stick", hip_r, knee_r, 0.02, side="right",
             joint="rfemur"),
        _seg("bone/spine", "bones", "bone", root, neck, 0.05, joint="lowerback"),
        _seg("bone/shoulders", "bones", "bone", sh_r, sh_l, 0.03, joint="lowerback"),
        _seg("bone/pelvis", "bones", "bone", hip_r, hip_l, 0.04, joint="root"),
        Part(name="bone/skull", layer="bones", tissue="bone", mesh=unit_sphere(),
             translation=at(0, 1.6, 0), rotation=np.broadcast_to(np.eye(3), (f, 3, 3)).copy(),
             scale=np.tile([0.085, 0.11, 0.095], (f, 1)), joint="head"),
    ]
    for side, sh, el, wr in (("left", sh_l, el_l, wr_l), ("right", sh_r, el_r, wr_r)):
        p = side[0]
        parts += [_seg(f"bone/{p}humerus", "bones", "bone", sh, el, 0.022, side=side,
                       joint=f"{p}humerus"),
                  _seg(f"bone/{p}radius", "bones", "bone", el, wr, 0.018, side=side,
                       joint=f"{p}radius")]
        bend = theta if side == "left" else np.zeros(f)
        act = np.clip(bend / np.radians(max(curl_deg, 1e-9)), 0, 1)
        # biceps: shoulder to just below the elbow on the forearm, in front of the humerus
        insert = el + 0.05 * (wr - el) / fore
        front = np.array([0.0, 0.0, 0.045])
        parts += _belly(f"b{p}", sh, insert, front, 1.6e-4, act, 0.33, side, "biceps")
        parts += _belly(f"t{p}", sh, el, -front, 2.2e-4, 0.2 * (1 - act), 0.30, side,
                        "triceps")
        parts += _belly(f"f{p}", el, wr, np.array([0.0, 0.0, 0.0]) + 0.02 * np.cross(
            (wr - el) / fore, [1.0, 0, 0]), 1.2e-4, 0.5 * act, 0.27, side, "brachioradialis")
        for k in range(extra_muscles):
            ang = 2 * np.pi * k / max(extra_muscles, 1)
            off = 0.03 * np.array([np.cos(ang), 0.0, np.sin(ang)])
            a, b = (sh, el) if k % 2 == 0 else (el, wr)
            parts += _belly(f"x{p}{k}", a, b, off, 2e-5, act, 0.3, side, f"extra{k}")
    return Scene(parts=tuple(parts), times_s=t, fps=fps, joint_names=JOINTS,
                 joint_parents=PARENTS, joint_positions=ends, joint_starts=starts,
                 joint_rotations=rots, frame_numbers=np.arange(f, dtype=float),
                 title="arm_curl")
