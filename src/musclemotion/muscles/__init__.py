"""Muscles of both arms (Scheepers 1996/97), driven by the anatomical bone frames.

* :func:`load_muscle_table` -- the data (``data/muscles/muscles.toml``).
* :func:`compute_muscle_states` -- states from posed anatomy + the rest pose.
* :func:`muscle_states` -- convenience: skeleton + motion -> states (FK, anatomy, muscles).
* :class:`MuscleStates` -- the result, all frames at once.
"""

from __future__ import annotations

from .compute import compute_muscle_states
from .states import MUSCLE_NAMES, TABLE_COLUMNS, MuscleStates
from .table import MuscleTable, load_muscle_table

__all__ = ["MUSCLE_NAMES", "TABLE_COLUMNS", "MuscleStates", "MuscleTable",
           "compute_muscle_states", "load_muscle_table", "muscle_states"]


def muscle_states(skeleton, motion, *, frames: slice | None = None,  # noqa: ANN001
                  activation: dict[str, float] | None = None,
                  table: MuscleTable | None = None) -> MuscleStates:
    """Muscle states of ``motion`` (a :class:`~musclemotion.motion.Motion`) on ``skeleton``
    (a :class:`~musclemotion.skeleton.Skeleton`): forward kinematics in metres, anatomy
    calibrated to the subject, the subject's anatomical rest pose, then
    :func:`compute_muscle_states`.  ``frames``: a 0-based slice of frames to keep."""
    from ..anatomy import anatomical_rest_pose, calibrate, pose_anatomy
    from ..kinematics.forward import forward_kinematics

    if frames is not None:
        motion = motion.select(frames)
    poses = forward_kinematics(skeleton, motion, units="m")
    calibration = calibrate(skeleton)
    anatomy = pose_anatomy(skeleton, poses, calibration)
    rest = anatomical_rest_pose(skeleton, calibration)
    return compute_muscle_states(anatomy, rest, table, activation=activation, fps=motion.fps,
                                 times_s=poses.times_s, frame_numbers=poses.frame_numbers)
