"""Joint positions (and rotations) of posed skeletons as ``.npz`` and ``.csv`` files.

Joint order everywhere: ``root``, then every bone breadth-first (``Poses.joint_names``).
A joint's position is its bone's END point; the root's is the root position.
"""

from __future__ import annotations

import os

import numpy as np

from ..atomic import atomic_open
from ..errors import MusclemotionError
from ..kinematics.poses import Poses

_NUM = "%.12g"


def poses_in_units(poses: Poses, units: str) -> Poses:
    """``poses`` with lengths in ``units``: ``"m"`` (metres) or ``"asf"`` (ASF units)."""
    if units not in ("m", "asf"):
        raise MusclemotionError(f"units must be 'm' or 'asf', got {units!r}")
    if poses.units == units:
        return poses
    if units == "m":
        return poses.in_metres()
    k = poses.scale_used
    return Poses(poses.joint_names, poses.parents, poses.rotations, poses.axes,
                 np.asarray(poses.starts) / k, np.asarray(poses.ends) / k,
                 poses.frame_numbers, poses.fps, "asf", poses.scale_used, poses.scale_rule)


def write_npz(poses: Poses, path: str | os.PathLike[str], *, units: str = "m",
              compressed: bool = False) -> None:
    """Write ``poses`` to a NumPy ``.npz`` archive atomically (temp file + rename).

    Arrays (readable with ``np.load(path)``, no pickling):

    * ``joint_names``: ``[J]`` str, ``"root"`` then every bone breadth-first;
    * ``positions``: float64 ``[F, J, 3]``, each bone's end point, the root's position,
      in ``units`` (``"m"`` metres, default, or ``"asf"`` the skeleton file's unit);
    * ``rotations``: float64 ``[F, J, 3, 3]`` global rotation of each joint;
    * ``frame_numbers``: int64 ``[F]`` (as in the AMC file);
    * ``fps``: float64 scalar, frames per second; ``units``: str scalar;
    * ``parents``: int64 ``[J]`` parent joint index (-1 for the root);
    * ``metres_per_unit``: float64 scalar, the ASF-unit-to-metre scale used.
    """
    p = poses_in_units(poses, units)
    arrays = {
        "joint_names": np.array(p.joint_names, dtype=str),
        "positions": np.ascontiguousarray(p.ends, dtype=np.float64),
        "rotations": np.ascontiguousarray(p.rotations, dtype=np.float64),
        "frame_numbers": np.asarray(p.frame_numbers, dtype=np.int64),
        "fps": np.float64(p.fps),
        "units": np.array(units),
        "parents": np.asarray(p.parents, dtype=np.int64),
        "metres_per_unit": np.float64(p.scale_used),
    }
    with atomic_open(path, "wb") as fh:
        (np.savez_compressed if compressed else np.savez)(fh, **arrays)


def format_csv(poses: Poses, *, units: str = "m") -> str:
    """CSV text: one row per frame; columns ``frame`` (AMC frame number), ``time_s``
    (seconds from the first frame written) and ``<joint>_x``, ``<joint>_y``,
    ``<joint>_z`` for every joint (root first, then bones breadth-first), positions in
    ``units`` (``"m"`` metres or ``"asf"`` ASF units)."""
    p = poses_in_units(poses, units)
    n_f = p.n_frames
    head = ["frame", "time_s"] + [f"{n}_{a}" for n in p.joint_names for a in "xyz"]
    pos = np.asarray(p.ends, dtype=np.float64).reshape(n_f, -1)
    frames = np.asarray(p.frame_numbers, dtype=np.float64)[:, None]   # exact below 2**53
    cols = np.concatenate([frames, np.arange(n_f)[:, None] / p.fps, pos], axis=1)
    cols[cols == 0] = 0.0                                   # no "-0"
    row = "%d," + ",".join([_NUM] * (cols.shape[1] - 1)) + "\n"
    body = (row * n_f) % tuple(cols.ravel().tolist())       # one formatting pass
    return ",".join(head) + "\n" + body


def write_csv(poses: Poses, path: str | os.PathLike[str], *, units: str = "m") -> None:
    """Write :func:`format_csv` of ``poses`` to ``path`` atomically (temp file + rename).

    Positions are in metres by default (``units="asf"`` for the ASF length unit).
    """
    text = format_csv(poses, units=units)
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)


#: columns of :func:`joint_columns`, in order
JOINT_COLUMNS = ("frame", "time_s", "joint", "x_m", "y_m", "z_m")


def joint_columns(poses: Poses, times_s: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The joint positions as a long table: one row per frame x joint, frame-major
    (every joint of frame 0, then frame 1, ...; joints in ``poses.joint_names`` order).

    Columns (:data:`JOINT_COLUMNS`): ``frame`` (AMC frame number), ``time_s`` (``times_s``,
    default seconds from the first frame of ``poses``), ``joint``, and ``x_m``, ``y_m``,
    ``z_m``: each joint's position (its bone's end point; the root's position) in metres,
    the same numbers as ``positions`` of :func:`write_npz`.
    """
    p = poses_in_units(poses, "m")
    n_f, n_j = p.n_frames, len(p.joint_names)
    t = np.arange(n_f) / p.fps if times_s is None else np.asarray(times_s, dtype=float)
    pos = np.asarray(p.ends, dtype=np.float64).reshape(n_f * n_j, 3)
    return {
        "frame": np.repeat(np.asarray(p.frame_numbers, dtype=np.int64), n_j),
        "time_s": np.repeat(t, n_j),
        "joint": np.tile(np.array(p.joint_names, dtype=object), n_f),
        "x_m": pos[:, 0], "y_m": pos[:, 1], "z_m": pos[:, 2],
    }
