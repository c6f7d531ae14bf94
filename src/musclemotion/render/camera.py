"""Cameras that frame the subject over a whole take, all frames at once.

A camera path is an eye and a target per frame (metres, world frame, Y up), a vertical
field of view (degrees) and near/far planes (metres).  The subject's root trajectory is
smoothed over the whole take with a Gaussian (``scipy.ndimage.gaussian_filter1d``,
vectorised), so the camera follows without jitter as the root moves.

Presets (``--camera``):

* ``follow``: a three-quarter view from the subject's front-left, following.
* ``front``, ``side``: the subject's mean front / left side, following.
* ``orbit``: circles the subject once every :data:`ORBIT_PERIOD_S` seconds.
* ``left-arm``, ``right-arm``: close on that arm, from its side and a little in front.
* ``left-leg``, ``right-leg``: close on that leg (hip to toes), from its side and a little
  in front; ``legs``: both legs from the front-left three-quarter view.

"Front" is the subject's mean facing direction over the take: the horizontal direction
``left x up`` where ``left`` runs from the right hip (or shoulder) to the left one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MusclemotionError
from ..geometry.scene import Scene

#: ``--camera`` choices
CAMERAS = ("follow", "front", "side", "orbit", "left-arm", "right-arm", "legs", "left-leg",
           "right-leg")
#: seconds per revolution of the ``orbit`` camera
ORBIT_PERIOD_S = 12.0
#: Gaussian sigma of the root smoothing, seconds (body cameras / arm cameras)
SMOOTH_BODY_S = 0.6
SMOOTH_ARM_S = 0.35
UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class CameraPath:
    """Eye and target per frame.

    Attributes:
        eye: ``[F, 3]`` camera position, metres.
        target: ``[F, 3]`` point looked at, metres.
        fov_y_deg: vertical field of view, degrees.
        near, far: clip distances, metres.
        floor_y: height of the floor plane, metres (lowest joint over the take).
    """

    eye: np.ndarray
    target: np.ndarray
    fov_y_deg: float
    near: float
    far: float
    floor_y: float

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.eye.shape[0])


def smooth(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 (frames) with ``sigma_frames`` frames.

    The ends are extended by point reflection (``2 x[0] - x[k]``), so a trajectory that
    is linear in time (steady walking) comes back unchanged, right up to the first and
    last frames: the camera does not lag at the start or overshoot at the end.
    Returns a float copy.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if sigma_frames <= 0 or n < 2:
        return x.copy()
    from scipy.ndimage import gaussian_filter1d
    pad = min(n - 1, int(np.ceil(4 * sigma_frames)))
    head = 2 * x[:1] - x[pad:0:-1]
    tail = 2 * x[-1:] - x[-2:-pad - 2:-1]
    padded = np.concatenate([head, x, tail], axis=0)
    return gaussian_filter1d(padded, sigma_frames, axis=0, mode="nearest")[pad:pad + n]


def envelope(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    """A smooth upper envelope of ``x`` ``[F]``: the maximum over +-3 sigma frames, then
    :func:`smooth` -- at least 99.7 % of ``x`` at every frame, without jitter."""
    x = np.asarray(x, dtype=float)
    if sigma_frames <= 0 or x.shape[0] < 2:
        return x.copy()
    from scipy.ndimage import maximum_filter1d
    width = 2 * int(np.ceil(3 * sigma_frames)) + 1
    return smooth(maximum_filter1d(x, width, mode="nearest"), sigma_frames)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = UP) -> np.ndarray:
    """World-to-camera (view) matrices ``[F, 4, 4]`` for eyes and targets ``[F, 3]``
    (OpenGL convention: the camera looks down its -z axis, y up)."""
    eye = np.atleast_2d(np.asarray(eye, dtype=float))
    target = np.atleast_2d(np.asarray(target, dtype=float))
    f = target - eye
    f /= np.maximum(np.linalg.norm(f, axis=-1, keepdims=True), 1e-12)
    s = np.cross(f, up)
    bad = np.linalg.norm(s, axis=-1) < 1e-9            # looking straight up or down
    s[bad] = np.array([1.0, 0.0, 0.0])
    s /= np.linalg.norm(s, axis=-1, keepdims=True)
    u = np.cross(s, f)
    m = np.zeros((eye.shape[0], 4, 4))
    m[:, 0, :3], m[:, 1, :3], m[:, 2, :3] = s, u, -f
    m[:, 0, 3] = -np.sum(s * eye, axis=-1)
    m[:, 1, 3] = -np.sum(u * eye, axis=-1)
    m[:, 2, 3] = np.sum(f * eye, axis=-1)
    m[:, 3, 3] = 1.0
    return m


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL perspective projection ``[4, 4]`` (``aspect`` = width / height)."""
    t = 1.0 / np.tan(np.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = t / aspect
    m[1, 1] = t
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def sample_rate(scene: Scene) -> float:
    """Frames per second of the scene's samples (from ``times_s``; ``scene.fps`` if one
    frame)."""
    t = np.asarray(scene.times_s, dtype=float)
    if t.shape[0] < 2:
        return float(scene.fps)
    dt = float(np.median(np.diff(t)))
    return 1.0 / dt if dt > 0 else float(scene.fps)



def facing(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """The subject's mean horizontal (forward, left) unit vectors over the take.

    ``left`` is the mean of left-minus-right hip and shoulder positions (joints named
    ``lfemur``/``rfemur``, ``lhumerus``/``rhumerus`` or ``lhipjoint``/``rhipjoint``, their
    starts), flattened to the floor; without such joints, the root's rotation applied to
    +x.  ``forward = left x up``.
    """
    lat = np.zeros(3)
    for a, b in (("lfemur", "rfemur"), ("lhumerus", "rhumerus"), ("lhipjoint", "rhipjoint")):
        i, j = scene.joint_index(a), scene.joint_index(b)
        if i is not None and j is not None:
            lat += (scene.joint_starts[:, i] - scene.joint_starts[:, j]).mean(axis=0)
    lat[1] = 0.0
    if np.linalg.norm(lat) < 1e-9:
        lat = (scene.joint_rotations[:, 0] @ np.array([1.0, 0.0, 0.0])).mean(axis=0)
        lat[1] = 0.0
    if np.linalg.norm(lat) < 1e-9:
        lat = np.array([1.0, 0.0, 0.0])
    left = lat / np.linalg.norm(lat)
    fwd = np.cross(left, UP)
    return fwd / np.linalg.norm(fwd), left


#: per limb, the CMU joints whose (start, end) points frame it: (joint, "start"/"end")
_LIMB_JOINTS = {"arm": (("humerus", "start"), ("humerus", "end"), ("radius", "end")),
                "leg": (("femur", "start"), ("femur", "end"), ("tibia", "end"),
                        ("foot", "end"), ("toes", "end"))}
#: the scene's regions (muscle parts) that stand for a limb when its joints are not named
_LIMB_REGION = {"arm": "arms", "leg": "legs"}


def _limb_points(scene: Scene, side: str, limb: str = "arm") -> np.ndarray:
    """``[F, K, 3]`` points of one arm or leg: its joints when named as in CMU (arm:
    ``lhumerus`` start/end, ``lradius`` end; leg: ``lfemur`` start/end, ``ltibia``,
    ``lfoot``, ``ltoes`` ends; a missing foot or toes is skipped), else that side's
    muscle parts of the limb's region (or, for the arm, its muscle and bone parts)."""
    p = side[0]
    pts = []
    for joint, end in _LIMB_JOINTS[limb]:
        j = scene.joint_index(f"{p}{joint}")
        if j is not None:
            pts.append((scene.joint_starts if end == "start" else scene.joint_positions)[:, j])
        elif joint not in ("foot", "toes"):
            pts = []
            break
    if pts:
        return np.stack(pts, axis=1)
    region = _LIMB_REGION[limb]
    parts = [q for q in scene.parts if q.side == side and q.layer in ("muscles", "bones")
             and (q.region == region or (limb == "arm" and not q.region))]
    if not parts:
        names = "/".join(f"{p}{j}" for j, _ in _LIMB_JOINTS[limb][:3])
        raise MusclemotionError(f"the {side}-{limb} camera needs the {side} {limb} "
                                f"({names} joints or {side} {region} parts)")
    return np.stack([q.translation for q in parts], axis=1)


def camera_path(scene: Scene, preset: str = "follow", aspect: float = 16 / 9,
                fov_y_deg: float = 30.0, margin: float = 1.25) -> CameraPath:
    """The camera for ``preset`` (one of :data:`CAMERAS`) over every frame of ``scene``.

    The distance follows the pose smoothly: per frame, the subject's height (floor to
    crown) and width (joint extent about the smoothed centre), each through
    :func:`envelope` (so the zoom widens before a wide pose, never during it), times
    ``margin``, fit the view of ``fov_y_deg`` degrees at ``aspect`` (width / height).
    The eye sits a little above the target, looking 8 degrees down.
    """
    if preset not in CAMERAS:
        raise MusclemotionError(f"unknown camera {preset!r}; choose from {', '.join(CAMERAS)}")
    pos = np.concatenate([scene.joint_positions, scene.joint_starts], axis=1)  # [F, 2J, 3]
    n = pos.shape[0]
    floor_y = float(pos[..., 1].min()) - 0.02   # toe joints sit above the sole
    fwd, left = facing(scene)
    tan_y = np.tan(np.radians(fov_y_deg) / 2.0)
    rate = sample_rate(scene)
    if preset in ("left-arm", "right-arm", "left-leg", "right-leg", "legs"):
        if preset == "legs":
            pts = np.concatenate([_limb_points(scene, s, "leg") for s in ("left", "right")],
                                 axis=1)
            direction = np.cos(np.radians(35)) * fwd + np.sin(np.radians(35)) * left
        else:
            side, limb = preset.split("-")
            pts = _limb_points(scene, side, limb)
            lateral = left if side == "left" else -left
            az = np.radians(30.0)
            direction = np.cos(az) * lateral + np.sin(az) * fwd
        centre = smooth(pts.mean(axis=1), SMOOTH_ARM_S * rate)
        reach = np.linalg.norm(pts - centre[:, None], axis=-1).max(axis=1) + 0.12
        radius = envelope(reach, SMOOTH_ARM_S * rate)
    else:
        centre = smooth(scene.joint_positions[:, 0], SMOOTH_BODY_S * rate)
        top = envelope(pos[..., 1].max(axis=1) + 0.12, SMOOTH_BODY_S * rate)  # crown
        centre[:, 1] = 0.5 * (floor_y + top)
        half_h = 0.5 * (top - floor_y)
        half_w = np.linalg.norm((pos - centre[:, None])[..., [0, 2]], axis=-1).max(axis=1)
        radius = np.maximum(half_h, envelope(half_w, SMOOTH_BODY_S * rate) / aspect)
        direction = {"follow": np.cos(np.radians(35)) * fwd + np.sin(np.radians(35)) * left,
                     "front": fwd, "side": left, "orbit": fwd}[preset]
    dist = margin * radius / tan_y                      # [F]: zooms smoothly with the pose
    elev = np.radians(8.0)
    if preset == "orbit":
        times = np.asarray(scene.times_s, dtype=float)
        ang = 2.0 * np.pi * (times - times[0]) / ORBIT_PERIOD_S
        base = np.arctan2(direction[0], direction[2])
        dirs = np.stack([np.sin(base + ang), np.zeros(n), np.cos(base + ang)], axis=-1)
    else:
        dirs = np.broadcast_to(direction, (n, 3))
    horiz = dirs * np.cos(elev)
    eye = centre + dist[:, None] * (horiz + UP * np.sin(elev))
    near = max(0.05, float(np.min(dist - 4.0 * radius))) * 0.5
    return CameraPath(eye=eye, target=centre, fov_y_deg=float(fov_y_deg), near=near,
                      far=float(dist.max()) + 60.0, floor_y=floor_y)
