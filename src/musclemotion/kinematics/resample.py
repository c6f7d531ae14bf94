"""Poses at arbitrary times (e.g. 120 fps mocap sampled at 25 or 30 fps video frames)."""

from __future__ import annotations

import numpy as np

from ..errors import MusclemotionError
from .poses import Poses

# Rotations here are component arrays: ``m[i][k]`` is entry (i, k) of every matrix, an
# array over all samples and joints (contiguous, so each step is a fast elementwise op).

def _mul(a: np.ndarray, b: np.ndarray, *, ta: bool = False) -> np.ndarray:
    """Component-wise product of rotation stacks ``[3, 3, ...]``: ``a @ b`` (``a^T @ b``
    with ``ta``)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    for i in range(3):
        for k in range(3):
            if ta:
                np.multiply(a[0, i], b[0, k], out=out[i, k])
                out[i, k] += a[1, i] * b[1, k]
                out[i, k] += a[2, i] * b[2, k]
            else:
                np.multiply(a[i, 0], b[0, k], out=out[i, k])
                out[i, k] += a[i, 1] * b[1, k]
                out[i, k] += a[i, 2] * b[2, k]
    return out


def matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """Rotations ``[3, 3, ...]`` -> unit quaternions ``[4, ...]`` (x, y, z, w), w >= 0.

    Shepperd's method: of the four algebraically equal formulas use the one with the
    largest pivot, so no case loses precision.
    """
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    k = np.argmax(np.stack([tr, m[0, 0], m[1, 1], m[2, 2]]), axis=0)
    q = np.empty((4, *tr.shape))
    c = [k == n for n in range(4)]
    q[0] = np.select(c, [m[2, 1] - m[1, 2], 1 + m[0, 0] - m[1, 1] - m[2, 2],
                         m[0, 1] + m[1, 0], m[0, 2] + m[2, 0]])
    q[1] = np.select(c, [m[0, 2] - m[2, 0], m[0, 1] + m[1, 0],
                         1 - m[0, 0] + m[1, 1] - m[2, 2], m[1, 2] + m[2, 1]])
    q[2] = np.select(c, [m[1, 0] - m[0, 1], m[0, 2] + m[2, 0], m[1, 2] + m[2, 1],
                         1 - m[0, 0] - m[1, 1] + m[2, 2]])
    q[3] = np.select(c, [1 + tr, m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    q /= np.sqrt((q * q).sum(axis=0))
    q *= np.where(q[3] < 0, -1.0, 1.0)
    return q


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[4, ...]`` (x, y, z, w) -> rotations ``[3, 3, ...]``."""
    x, y, z, w = q
    out = np.empty((3, 3, *q.shape[1:]))
    out[0, 0] = 1 - 2 * (y * y + z * z)
    out[0, 1] = 2 * (x * y - z * w)
    out[0, 2] = 2 * (x * z + y * w)
    out[1, 0] = 2 * (x * y + z * w)
    out[1, 1] = 1 - 2 * (x * x + z * z)
    out[1, 2] = 2 * (y * z - x * w)
    out[2, 0] = 2 * (x * z - y * w)
    out[2, 1] = 2 * (y * z + x * w)
    out[2, 2] = 1 - 2 * (x * x + y * y)
    return out


def _slerp_matrices(r0: np.ndarray, r1: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """``r0 @ exp(alpha * log(r0^T r1))`` for component stacks ``[3, 3, ...]``.

    The shortest-arc geodesic between the two rotations (what quaternion slerp gives):
    the relative rotation's quaternion (w >= 0) is raised to the power ``alpha [...]``.
    """
    q = matrix_to_quaternion(_mul(r0, r1, ta=True))
    v = q[:3]
    s = np.sqrt((v * v).sum(axis=0))                         # sin(theta / 2)
    a_half = alpha * np.arctan2(s, q[3])                     # alpha * theta / 2
    tiny = s < 1e-300
    ratio = np.where(tiny, alpha, np.sin(a_half) / np.where(tiny, 1.0, s))  # -> alpha
    step = np.concatenate([v * ratio, np.cos(a_half)[None]])
    return _mul(r0, _quat_to_matrix(step))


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
    # component-major copies [3, 3, T, J] of the two neighbouring frames
    r0 = np.ascontiguousarray(rot[i0].transpose(2, 3, 0, 1))
    r1 = np.ascontiguousarray(rot[i1].transpose(2, 3, 0, 1))
    rot_c = _slerp_matrices(r0, r1, a_j)
    # the axis frame is R @ C with C fixed per joint: slerp(R0 C, R1 C) = slerp(R0, R1) C
    cmat = np.swapaxes(rot[0], -1, -2) @ np.asarray(poses.axes[0])          # [J, 3, 3]
    axes_c = _mul(rot_c, cmat.transpose(1, 2, 0)[:, :, None, :])
    rotations = rot_c.transpose(2, 3, 0, 1)                  # [T, J, 3, 3] views
    axes = axes_c.transpose(2, 3, 0, 1)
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
