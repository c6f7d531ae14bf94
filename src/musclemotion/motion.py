"""Motion (what an AMC file holds): every frame's channel values as one array.

Like ``scipy.spatial.transform.Rotation`` holds N rotations, a :class:`Motion` holds all F
frames: ``values[F, C]`` with a fixed channel layout (``channels[c] = (bone, dof)``).
Values are kept as the file gives them: angles in :attr:`Motion.angle_unit`, translations
and ``l`` in ASF length units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputWarning


@dataclass(frozen=True)
class Motion:
    """All frames of a motion.

    Attributes:
        values: ``[F, C]`` float64 channel values, frame-major.
        channels: ``C`` pairs ``(bone_name, dof)``; the root's dofs are its ``order``
            tokens, lower-case (``"tx"``, ..., ``"rz"``); other bones use their ``dof``
            tokens (under ``:FORCE-ALL-JOINTS-BE-3DOF``, the ``dof`` tokens followed by the
            rotations among ``rx ry rz`` they lack, as mocapPlayer reads them; such a
            bone's rotation is ``Rz @ Ry @ Rx`` whatever the channels' order, see
            :mod:`musclemotion.acclaim.amc`).
        frame_numbers: ``[F]`` int64 frame numbers as written in the file.
        angle_unit: ``"deg"`` or ``"rad"``.
        fps: frames per second (CMU: 120).
        bone_order: bone names in the order the file's first frame lists them (for writing).
        fully_specified, force_all_3dof: the AMC header keywords.
        header: comment lines (without ``#``) before the first keyword, for writing back.
        warnings: things kept but worth telling the user (frame gaps, skipped bones, ...).
        source: path of the file read, if any.
    """

    values: np.ndarray
    channels: tuple[tuple[str, str], ...]
    frame_numbers: np.ndarray
    angle_unit: str = "deg"
    fps: float = 120.0
    bone_order: tuple[str, ...] = ()
    fully_specified: bool = True
    force_all_3dof: bool = False
    header: tuple[str, ...] = ()
    warnings: tuple[InputWarning, ...] = field(default=())
    source: str | None = None

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.values.shape[0])

    @property
    def duration_s(self) -> float:
        """Duration in seconds, ``F / fps`` (the time the take covers)."""
        return self.n_frames / self.fps

    @property
    def times_s(self) -> np.ndarray:
        """``[F]`` time of each frame in seconds, the first frame at 0."""
        return np.arange(self.n_frames) / self.fps

    def columns(self, bone: str) -> np.ndarray:
        """Column indices of ``bone``'s channels, in channel order (empty if none)."""
        return np.array([i for i, (b, _) in enumerate(self.channels) if b == bone], dtype=int)

    def dofs(self, bone: str) -> tuple[str, ...]:
        """The dof names of ``bone``'s channels, in order."""
        return tuple(d for b, d in self.channels if b == bone)

    def bone_values(self, bone: str) -> np.ndarray:
        """``[F, n]`` values of ``bone``'s channels (a copy)."""
        return self.values[:, self.columns(bone)]

    def select(self, frames: slice) -> Motion:
        """A motion with only ``frames`` (a slice of 0-based frame indices)."""
        return Motion(
            values=self.values[frames], channels=self.channels,
            frame_numbers=self.frame_numbers[frames], angle_unit=self.angle_unit,
            fps=self.fps, bone_order=self.bone_order, fully_specified=self.fully_specified,
            force_all_3dof=self.force_all_3dof, header=self.header, warnings=self.warnings,
            source=self.source)

    def with_fps(self, fps: float) -> Motion:
        """The same motion labelled with another frame rate (frames per second)."""
        from dataclasses import replace
        return replace(self, fps=float(fps))
