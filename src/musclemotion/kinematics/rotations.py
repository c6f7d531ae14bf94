"""Batched rotation helpers (Euler angles -> matrices), all frames at once.

Conventions: matrices act on column vectors (``v' = R @ v``); angles are radians.
"""

from __future__ import annotations

import numpy as np

_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def _check_axes(axes: str) -> str:
    axes = axes.lower()
    bad = [a for a in axes if a not in _AXIS_INDEX]
    if bad:
        raise ValueError(f"axes must be letters x, y, z, got {axes!r}")
    return axes


def elementary_matrices(angles_rad: np.ndarray, axis: str) -> np.ndarray:
    """Rotation matrices about one coordinate axis ``"x"``, ``"y"`` or ``"z"``.

    ``angles_rad``: any shape ``[...]`` (radians). Returns ``[..., 3, 3]`` with the
    right-hand rule (a positive angle about z turns +x towards +y).
    """
    a = np.asarray(angles_rad, dtype=float)
    i = _AXIS_INDEX[_check_axes(axis)]
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((*a.shape, 3, 3))
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., j, k] = -s
    out[..., k, j] = s
    return out


def _rotate_left(m: np.ndarray, axis: int, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``E(axis, angle) @ m`` by row operations (E only mixes two rows)."""
    j, k = (axis + 1) % 3, (axis + 2) % 3
    rj = m[..., j, :]
    rk = m[..., k, :]
    c = c[..., None]
    s = s[..., None]
    out = m.copy()
    out[..., j, :] = c * rj - s * rk
    out[..., k, :] = s * rj + c * rk
    return out


def euler_matrices(angles_rad: np.ndarray, axes: str) -> np.ndarray:
    """Compose rotations about coordinate axes, the FIRST listed applied FIRST.

    ``angles_rad``: ``[..., n]`` radians, one per letter of ``axes``; ``axes``: ``n``
    letters from ``x``, ``y``, ``z`` (any length >= 0, repeats allowed, case-insensitive).
    For column vectors the result is ``R = R_last @ ... @ R_first`` (``"xyz"`` gives
    ``Rz @ Ry @ Rx``).  Returns ``[..., 3, 3]``; ``n == 0`` gives identities.
    """
    axes = _check_axes(axes)
    a = np.asarray(angles_rad, dtype=float)
    if a.ndim == 0 or a.shape[-1] != len(axes):
        raise ValueError(f"angles have shape {a.shape}, expected [..., {len(axes)}] for "
                         f"axes {axes!r}")
    lead = a.shape[:-1]
    if not axes:
        return np.broadcast_to(np.eye(3), (*lead, 3, 3)).copy()
    out = elementary_matrices(a[..., 0], axes[0])
    if len(axes) > 1:
        c, s = np.cos(a[..., 1:]), np.sin(a[..., 1:])
        for n, ax in enumerate(axes[1:]):
            out = _rotate_left(out, _AXIS_INDEX[ax], c[..., n], s[..., n])
    return out


def matrices_to_euler(matrices: np.ndarray, axes: str) -> np.ndarray:
    """Inverse of :func:`euler_matrices` for three distinct axes (e.g. ``"xyz"``).

    ``matrices``: ``[..., 3, 3]`` rotations. Returns ``[..., 3]`` radians ``a`` with
    ``euler_matrices(a, axes) == matrices`` (to rounding; at gimbal lock one angle is
    chosen and the rotation is still reproduced).
    """
    from scipy.spatial.transform import Rotation

    axes = _check_axes(axes)
    if len(axes) != 3 or len(set(axes)) != 3:
        raise ValueError(f"need three distinct axes, got {axes!r}")
    m = np.asarray(matrices, dtype=float)
    lead = m.shape[:-2]
    flat = m.reshape(-1, 3, 3)
    if flat.shape[0] == 0:
        return np.zeros((*lead, 3))
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: still exact rotation
        # scipy extrinsic lower-case "xyz": about fixed x first, then y, then z = Rz Ry Rx.
        ang = Rotation.from_matrix(flat).as_euler(axes)
    return ang.reshape(*lead, 3)
