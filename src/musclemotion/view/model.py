"""What the viewer shows, as plain numpy (no viser): parts grouped into instanced meshes,
per-frame instance transforms, muscle curves for the plot, camera presets and projection.

Everything here is computed for all frames at once when the viewer starts, so a frame
change only slices arrays.  World frame as in :mod:`musclemotion.geometry.scene`:
metres, Y up, right-handed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.scene import Mesh, Part, Scene

#: RGB colour per tissue (0-255)
TISSUE_COLOURS: dict[str, tuple[int, int, int]] = {
    "stick": (70, 110, 170),
    "bone": (226, 215, 190),
    "muscle": (182, 58, 58),
    "tendon": (236, 232, 214),
}
#: colour of the selected muscle's parts
HIGHLIGHT_COLOUR = (255, 205, 0)

MuscleKey = tuple[str, str]

#: what the muscles' colour can show
COLOUR_BY = ("tissue", "activation", "strain")
#: strain shown at full colour (shortening blue, stretching red), dimensionless
STRAIN_FULL_SCALE = 0.15
_ACT_LOW, _ACT_HIGH = np.array([236, 205, 205.0]), np.array([150, 0, 20.0])
_STRAIN_NEG, _STRAIN_MID, _STRAIN_POS = (np.array([40, 90, 210.0]), np.array([235, 230, 225.0]),
                                         np.array([205, 30, 30.0]))


def value_colours(values: np.ndarray, by: str) -> np.ndarray:
    """RGB (uint8, shape ``values.shape + (3,)``) for per-part values: ``"activation"``
    (0..1, clipped) from pale pink to deep red; ``"strain"`` (``length / rest - 1``)
    from blue (shortened by :data:`STRAIN_FULL_SCALE` or more) through off-white (rest
    length) to red (stretched).  NaN values give grey."""
    v = np.asarray(values, dtype=float)
    if by == "activation":
        a = np.clip(v, 0.0, 1.0)[..., None]
        rgb = _ACT_LOW + a * (_ACT_HIGH - _ACT_LOW)
    elif by == "strain":
        x = np.clip(v / STRAIN_FULL_SCALE, -1.0, 1.0)[..., None]
        rgb = np.where(x < 0, _STRAIN_MID + (-x) * (_STRAIN_NEG - _STRAIN_MID),
                       _STRAIN_MID + x * (_STRAIN_POS - _STRAIN_MID))
    else:
        raise ValueError(f"cannot colour by {by!r}")
    rgb = np.where(np.isnan(v)[..., None], 160.0, rgb)
    return np.round(rgb).astype(np.uint8)


def matrices_to_wxyz(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[..., 4]`` (w, x, y, z), w >= 0, of rotation matrices ``[..., 3, 3]``.

    Shepperd's method, vectorised: for each matrix the largest of (w, x, y, z) is found
    from the trace and diagonal and the others from the off-diagonal sums, so the result
    is accurate for every rotation (also near 180 degrees).
    """
    m = np.asarray(rotation, dtype=float)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    cand = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                     1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=-1)
    k = np.argmax(cand, axis=-1)
    s = np.sqrt(np.maximum(cand[np.arange(len(k)), k], 1e-300))  # = 4 |q_k| / 2 ... 2|q_k|
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s21, s02, s10 = m[:, 2, 1] + m[:, 1, 2], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 0] + m[:, 0, 1]
    q = np.empty((len(k), 4))
    rows = [np.stack([s * s, d21, d02, d10], -1),      # w largest
            np.stack([d21, s * s, s10, s02], -1),      # x largest
            np.stack([d02, s10, s * s, s21], -1),      # y largest
            np.stack([d10, s02, s21, s * s], -1)]      # z largest
    for i in range(4):
        sel = k == i
        q[sel] = rows[i][sel] / (2.0 * s[sel, None])
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q.reshape(*shape, 4)


#: segment names (without the l/r or left/right prefix) that make up an arm
ARM_SEGMENTS = ("clavicle", "scapula", "humerus", "radius", "ulna", "wrist", "hand",
                "fingers", "thumb")


def arm_of(part: Part) -> str:
    """``"left"``/``"right"`` if ``part`` belongs to that arm (every muscle and tendon of
    the arms region -- or without a region --, and skeleton/bone parts of the shoulder
    girdle, arm and hand), else ``""``."""
    if not part.side:
        return ""
    if part.muscle or part.layer in ("muscles", "tendons"):
        return part.side if part.region in ("", "arms") else ""
    for token in (part.joint, *part.name.lower().split("/")):
        low = token.lower()
        for prefix in ("left", "right", "l", "r"):
            if low.startswith(prefix) and low[len(prefix):].lstrip("_") in ARM_SEGMENTS:
                return part.side
        if low in ARM_SEGMENTS:
            return part.side
    return ""


@dataclass(frozen=True)
class PartGroup:
    """Parts that share one mesh, a layer and an arm: drawn as one instanced mesh.

    ``side`` is the arm the parts belong to (:func:`arm_of`: ``"left"``, ``"right"``, or
    ``""`` for parts on no arm, such as the legs), which the "Left arm"/"Right arm"
    toggles hide; ``region`` the parts' body region (muscles and tendons: ``"arms"``,
    ``"legs"``, ``"trunk"``; ``""`` for the rest), which the region toggles hide.

    ``positions`` ``[F, N, 3]`` metres, ``wxyzs`` ``[F, N, 4]``, ``scales`` ``[F, N, 3]``
    (float32, ready to send); ``animated_scale`` is False when no scale changes over the
    frames (rigid bones), so only positions and rotations need sending.  ``colours``
    ``[N, 3]`` uint8 tissue colours; ``values`` per name (``"activation"``, ``"strain"``)
    ``[F, N]`` from the parts' values (NaN for parts without), only names some part has.
    """

    name: str
    layer: str
    side: str
    mesh: Mesh
    parts: tuple[Part, ...]
    positions: np.ndarray
    wxyzs: np.ndarray
    scales: np.ndarray
    colours: np.ndarray
    animated_scale: bool
    values: dict[str, np.ndarray]
    region: str = ""

    def muscle_keys(self) -> tuple[MuscleKey | None, ...]:
        """Per instance, ``(side, muscle)`` for muscle/tendon parts, else ``None``."""
        return tuple((p.side, p.muscle) if p.muscle else None for p in self.parts)


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in text) or "none"


def group_parts(scene: Scene) -> list[PartGroup]:
    """Group ``scene.parts`` by (layer, arm (:func:`arm_of`), region, mesh object) into
    instanced meshes.

    Parts built from the same primitive (every stick, every ellipsoid belly) share a
    :class:`Mesh` object; each group becomes one batched mesh with one instance per part,
    so a frame change costs a few messages per group, not per part.
    """
    order: list[tuple[str, str, str, int]] = []
    members: dict[tuple[str, str, str, int], list[Part]] = {}
    for p in scene.parts:
        key = (p.layer, arm_of(p), p.region, id(p.mesh))
        if key not in members:
            order.append(key)
            members[key] = []
        members[key].append(p)
    groups = []
    for n, key in enumerate(order):
        parts = members[key]
        layer, side, region, _ = key
        pos = np.stack([p.translation for p in parts], axis=1).astype(np.float32)
        rot = np.stack([p.rotation for p in parts], axis=1)
        scl = np.stack([p.scale for p in parts], axis=1).astype(np.float32)
        colours = np.array([TISSUE_COLOURS.get(p.tissue, (160, 160, 160)) for p in parts],
                           dtype=np.uint8)
        animated = bool(np.ptp(scl, axis=0).max(initial=0.0) > 0.0)
        values = {}
        for vname in ("activation", "strain"):
            if any(vname in p.values for p in parts):
                nan = np.full(scene.n_frames, np.nan)
                values[vname] = np.stack([np.asarray(p.values.get(vname, nan), float)
                                          for p in parts], axis=1)
        groups.append(PartGroup(
            name=f"/body/{layer}/{_slug(side)}/{n}", layer=layer, side=side,
            mesh=parts[0].mesh, parts=tuple(parts), positions=pos,
            wxyzs=matrices_to_wxyz(rot).astype(np.float32), scales=scl, colours=colours,
            animated_scale=animated, values=values, region=region))
    return groups


@dataclass(frozen=True)
class MuscleCurve:
    """One muscle's curves over the whole take, for the plot.

    ``length_m``, ``strain``, ``activation``: ``[F]`` (the mean over the muscle's segments
    for multi-segment muscles; NaN where unknown). ``segments`` counts the rows averaged.
    """

    side: str
    muscle: str
    length_m: np.ndarray
    strain: np.ndarray
    activation: np.ndarray
    segments: int

    @property
    def label(self) -> str:
        """``"right biceps_long"``."""
        return f"{self.side} {self.muscle}".strip()


def muscle_curves(states: object) -> dict[MuscleKey, MuscleCurve]:
    """Per ``(side, muscle)``, its curves from a
    :class:`~musclemotion.muscles.states.MuscleStates` (``keys``, ``length_m``, ``strain``,
    ``activation`` ``[F, K]``), averaging the segments of multi-segment muscles."""
    keys = list(states.keys)  # type: ignore[attr-defined]
    out: dict[MuscleKey, MuscleCurve] = {}
    names: list[MuscleKey] = []
    for side, muscle, _seg in keys:
        if (side, muscle) not in names:
            names.append((side, muscle))
    for side, muscle in names:
        cols = [k for k, (s, m, _) in enumerate(keys) if (s, m) == (side, muscle)]
        out[(side, muscle)] = MuscleCurve(
            side, muscle,
            np.asarray(states.length_m, dtype=float)[:, cols].mean(axis=1),  # type: ignore[attr-defined]
            np.asarray(states.strain, dtype=float)[:, cols].mean(axis=1),  # type: ignore[attr-defined]
            np.asarray(states.activation, dtype=float)[:, cols].mean(axis=1),  # type: ignore[attr-defined]
            len(cols))
    return out


def curves_from_scene(scene: Scene) -> dict[MuscleKey, MuscleCurve]:
    """Per ``(side, muscle)`` on the muscles layer, curves from the parts' ``values``
    (``strain``, ``activation``; NaN when a part lacks them).  Length is not carried by
    parts, so it is NaN: pass muscle states to the viewer for the length curve."""
    f = scene.n_frames
    nan = np.full(f, np.nan)
    rows: dict[MuscleKey, list[Part]] = {}
    for p in scene.layer("muscles"):
        if p.muscle:
            rows.setdefault((p.side, p.muscle), []).append(p)
    out = {}
    for (side, muscle), parts in rows.items():
        def mean(name: str, parts: list[Part] = parts) -> np.ndarray:
            vals = [np.asarray(p.values[name], float) for p in parts if name in p.values]
            return np.mean(vals, axis=0) if vals else nan.copy()
        out[(side, muscle)] = MuscleCurve(side, muscle, nan.copy(), mean("strain"),
                                          mean("activation"), len(parts))
    return out


def plot_indices(n_frames: int, max_points: int = 600) -> np.ndarray:
    """Frame indices the plot samples: all frames, or ``max_points`` evenly spread
    (first and last included) for long takes."""
    if n_frames <= max_points:
        return np.arange(n_frames)
    return np.unique(np.round(np.linspace(0, n_frames - 1, max_points)).astype(int))



def body_frame(scene: Scene, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The body's centre, forward and left unit vectors (horizontal) and height at
    ``frame``: centre = mean joint position (metres); left = from the right to the left
    shoulder/hip joints (CMU names, else world +X); forward = left x up (Y up, right-
    handed); height = vertical extent of the joints over the take (metres, at least 0.5)."""
    pts = scene.joint_positions[frame]
    centre = pts.mean(axis=0)
    up = np.array([0.0, 1.0, 0.0])
    left = np.zeros(3)
    for ln, rn in (("lhumerus", "rhumerus"), ("lclavicle", "rclavicle"), ("lfemur", "rfemur"),
                   ("lhipjoint", "rhipjoint")):
        li, ri = scene.joint_index(ln), scene.joint_index(rn)
        if li is not None and ri is not None:
            left += scene.joint_starts[frame, li] - scene.joint_starts[frame, ri]
    left[1] = 0.0
    if np.linalg.norm(left) < 1e-9:
        left = np.array([1.0, 0.0, 0.0])
    left /= np.linalg.norm(left)
    forward = np.cross(left, up)
    height = float(np.ptp(scene.joint_positions[..., 1])) if scene.joint_positions.size else 0.0
    return centre, forward, left, max(height, 0.5)


#: camera preset names, as the page's buttons show them
CAMERA_PRESETS = ("front", "side", "left arm", "right arm", "legs", "left leg", "right leg")


def camera_preset(scene: Scene, frame: int, preset: str) -> tuple[np.ndarray, np.ndarray]:
    """Camera ``(position, look_at)`` in world metres for ``preset`` (one of
    :data:`CAMERA_PRESETS`) at ``frame``: front = in front of the body, side = at its
    right, each arm = in front of and beside that elbow, closer; each leg = in front of
    and beside that knee; legs = in front of the body at knee height, looking at the
    knees (CMU names ``lfemur``/``ltibia``; else a point below the centre)."""
    centre, forward, left, height = body_frame(scene, frame)
    dist = 1.6 * height
    if preset == "front":
        return centre + forward * dist, centre
    if preset == "side":
        return centre - left * dist, centre
    if preset in ("left arm", "right arm"):
        sign = 1.0 if preset.startswith("left") else -1.0
        prefix = "l" if sign > 0 else "r"
        j = scene.joint_index(f"{prefix}humerus", f"{prefix}radius")
        target = scene.joint_positions[frame, j] if j is not None else centre + sign * left * 0.3
        offset = (forward * 0.7 + sign * left * 0.7) * 0.6 * height
        return target + offset + np.array([0.0, 0.1 * height, 0.0]), target
    if preset in ("left leg", "right leg", "legs"):
        knees = [scene.joint_index(f"{p}femur") for p in "lr"]
        if all(j is not None for j in knees):
            pts = scene.joint_positions[frame, knees]               # knee joints [2, 3]
        else:
            pts = np.stack([centre + s * left * 0.1 - np.array([0.0, 0.25 * height, 0.0])
                            for s in (1.0, -1.0)])
        if preset == "legs":
            target = pts.mean(axis=0)
            return target + forward * 0.9 * height + np.array([0.0, 0.05 * height, 0.0]), \
                target
        sign = 1.0 if preset.startswith("left") else -1.0
        target = pts[0 if sign > 0 else 1]
        offset = (forward * 0.7 + sign * left * 0.7) * 0.7 * height
        return target + offset + np.array([0.0, 0.05 * height, 0.0]), target
    raise ValueError(f"unknown camera preset {preset!r}")


def project_points(points: np.ndarray, position: np.ndarray, wxyz: np.ndarray,
                   fov_rad: float, aspect: float) -> np.ndarray:
    """Normalised screen coordinates ``[N, 2]`` (0..1, origin top left, as viser's
    ``screen_pos``) of world ``points`` ``[N, 3]`` seen by a camera at ``position`` with
    orientation ``wxyz`` (OpenCV convention: camera looks along its +z, y down, as viser's
    ``CameraHandle.wxyz``), vertical field of view ``fov_rad`` and width/height ``aspect``.
    Points behind the camera get NaN."""
    w, x, y, z = (float(c) for c in wxyz)
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    cam = (np.asarray(points, float) - position) @ r  # world -> camera: R^T (p - c)
    f = 0.5 / np.tan(fov_rad / 2.0)  # focal length in units of the image height
    with np.errstate(divide="ignore", invalid="ignore"):
        u = 0.5 + f * cam[:, 0] / cam[:, 2] / aspect
        v = 0.5 + f * cam[:, 1] / cam[:, 2]
    out = np.column_stack([u, v])
    out[cam[:, 2] <= 0] = np.nan
    return out
