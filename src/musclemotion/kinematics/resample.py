"""Poses at arbitrary times (e.g. 120 fps mocap sampled at 25 or 30 fps video frames)."""

from __future__ import annotations

import numpy as np

from ..errors import MusclemotionError
from .poses import Poses


def _slerp_matrices(r0: np.ndarray, r1: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """``r0 @ exp(alpha * log(r0^T r1))`` for stacks ``[..., 3, 3]``; ``alpha [...]``.

    The shortest-arc geodesic between the two rotations (what quaternion slerp gives).
    """
    from scipy.spatial.transform import Rotation

    lead = r0.shape[:-2]
    delta = np.swapaxes(r0, -1, -2) @ r1
    flat = delta.reshape(-1, 3, 3)
    if flat.shape[0] == 0:
        return r0.copy()
    rv = Rotation.from_matrix(flat).as_rotvec() * alpha.reshape(-1, 1)
    step = Rotation.from_rotvec(rv).as_matrix().reshape(*lead, 3, 3)
    return r0 @ step


def sample_positions(times_s: np.ndarray, fps: float, n_frames: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each time (seconds from the first frame) the frames around it and the weight.

    Returns ``(i0, i1, alpha)``: 0-based frame indices ``i0 <= i1 = i0 + 1`` (equal at the
    ends) and ``alpha`` in [0, 1] (0 = frame i0).  Times outside the take are clamped to
    the first/last frame.
    """
    if n_frames < 1:
        raise MusclemotionError("cannot resample poses with no frames")
    x = np.clip(np.asarray(times_s, dtype=float) * float(fps), 0.0, n_frames - 1.0)
    i0 = np.minimum(np.floor(x).astype(np.int64), max(n_frames - 2, 0))
    i1 = np.minimum(i0 + 1, n_frames - 1)
    alpha = np.where(i1 > i0, x - i0, 0.0)
    return i0, i1, alpha


def resample(poses: Poses, times_s: np.ndarray) -> Poses:
    """Poses at the given times (seconds, the first frame at 0), all times at once.

    Rotations (and the bone axis frames) are interpolated per joint along the shortest
    arc (slerp) between the two neighbouring frames; start and end positions linearly.
    Times before 0 or after the last frame give the first/last frame.  The result's
    ``frame_numbers`` are those of the nearest source frame; its ``fps`` is ``1 / step``
    when ``times_s`` is evenly spaced (two or more times), else the source's fps.
    Units are kept (ASF units or metres).
    """
    times = np.asarray(times_s, dtype=float)
    if times.ndim != 1:
        raise MusclemotionError(f"times must be a 1-D array of seconds, got shape "
                                f"{times.shape}")
    if not np.all(np.isfinite(times)):
        raise MusclemotionError("times must be finite numbers of seconds")
    n = poses.n_frames
    i0, i1, alpha = sample_positions(times, poses.fps, n)
    rot = np.asarray(poses.rotations)
    n_j = rot.shape[1]
    a_j = np.broadcast_to(alpha[:, None], (len(times), n_j))
    rotations = _slerp_matrices(rot[i0], rot[i1], a_j)
    # the axis frame is R @ C with C fixed per joint: slerp(R0 C, R1 C) = slerp(R0, R1) C
    cmat = np.swapaxes(rot[0], -1, -2) @ np.asarray(poses.axes[0])
    axes = rotations @ cmat[None]
    w = alpha[:, None, None]
    starts = poses.starts[i0] * (1.0 - w) + poses.starts[i1] * w
    ends = poses.ends[i0] * (1.0 - w) + poses.ends[i1] * w
    nearest = np.where(alpha >= 0.5, i1, i0)
    fps = poses.fps
    if len(times) >= 2:
        steps = np.diff(times)
        if steps[0] > 0 and np.allclose(steps, steps[0], rtol=1e-9, atol=0):
            fps = 1.0 / float(steps[0])
    return Poses(poses.joint_names, poses.parents, rotations, axes, starts, ends,
                 np.asarray(poses.frame_numbers, dtype=np.int64)[nearest], float(fps),
                 poses.units, poses.scale_used, poses.scale_rule)
