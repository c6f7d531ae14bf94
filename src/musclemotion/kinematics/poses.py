"""Posed skeletons for all frames at once (the output of forward kinematics)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Poses:
    """The skeleton posed in every frame.

    Joint axis J: index 0 is the root, index ``i + 1`` is ``skeleton.bones[i]``
    (breadth-first).  All arrays cover every frame F at once.  Arrays from
    :func:`~musclemotion.kinematics.forward_kinematics` are transposed views of a
    frames-last buffer (not C-contiguous); use ``np.ascontiguousarray`` where a
    library needs contiguous memory.

    Attributes:
        joint_names: ``[J]`` names, ``"root"`` first.
        parents: ``[J]`` int, parent joint index, -1 for the root.
        rotations: ``[F, J, 3, 3]`` global rotation R of each joint (R = R_parent C M C^-1);
            for the root, its rotation channels.
        axes: ``[F, J, 3, 3]`` global orientation of each bone's local axis frame,
            ``R @ C`` (columns = the bone's local x, y, z axes in world coordinates).
        starts: ``[F, J, 3]`` where each bone starts (its parent's end; the root's position).
        ends: ``[F, J, 3]`` where each bone ends (the root: its position).
        units: ``"asf"`` (the file's length unit) or ``"m"``.
        metres_per_unit: scale from ASF units to metres (1 when ``units == "m"`` after
            conversion, the factor used is kept in ``scale_used``).
        scale_used: metres per ASF unit of the skeleton these poses came from.
        scale_rule: how ``scale_used`` was chosen (for telling the user).
        frame_numbers: ``[F]`` int64 frame numbers from the motion.
        fps: frames per second.
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    rotations: np.ndarray
    axes: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    frame_numbers: np.ndarray
    fps: float
    units: str
    scale_used: float
    scale_rule: str = ""

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.ends.shape[0])

    @property
    def positions(self) -> np.ndarray:
        """``[F, J, 3]`` joint positions: each bone's end point, the root's position."""
        return self.ends

    @property
    def times_s(self) -> np.ndarray:
        """``[F]`` seconds from the first frame."""
        return np.arange(self.n_frames) / self.fps

    def index(self, name: str) -> int:
        """Joint index of ``name`` (``"root"`` is 0)."""
        return self.joint_names.index(name)

    def in_metres(self) -> Poses:
        """The same poses with positions in metres (a no-op if they already are)."""
        if self.units == "m":
            return self
        k = self.scale_used
        return Poses(self.joint_names, self.parents, self.rotations, self.axes,
                     self.starts * k, self.ends * k, self.frame_numbers, self.fps, "m",
                     self.scale_used, self.scale_rule)

    def select(self, frames: slice | np.ndarray) -> Poses:
        """Poses of a subset of frames (slice or index array)."""
        return Poses(self.joint_names, self.parents, self.rotations[frames],
                     self.axes[frames], self.starts[frames], self.ends[frames],
                     self.frame_numbers[frames], self.fps, self.units, self.scale_used,
                     self.scale_rule)
