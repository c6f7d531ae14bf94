"""Muscles of both arms and both legs (Scheepers 1996/97), driven by the anatomical bone
frames (a leg muscle gets rows where the anatomy poses the leg bones).

* :func:`load_muscle_table` -- the data (``data/muscles/muscles.toml``).
* :func:`compute_muscle_states` -- states from posed anatomy + the rest pose.
* :func:`muscle_states` -- convenience: skeleton + motion -> states (FK, anatomy, muscles).
* :class:`MuscleStates` -- the result, all frames at once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .compute import compute_muscle_states
from .states import MUSCLE_NAMES, TABLE_COLUMNS, MuscleStates
from .table import MuscleTable, load_muscle_table

if TYPE_CHECKING:
    from ..motion import Motion
    from ..skeleton import Skeleton

__all__ = ["MUSCLE_NAMES", "TABLE_COLUMNS", "MuscleStates", "MuscleTable",
           "compute_muscle_states", "load_muscle_table", "muscle_states"]


def muscle_states(skeleton: Skeleton, motion: Motion, *, frames: slice | None = None,
                  activation: dict[str, float] | None = None,
                  table: MuscleTable | None = None) -> MuscleStates:
    """Muscle states of ``motion`` (a :class:`~musclemotion.motion.Motion`) on ``skeleton``
    (a :class:`~musclemotion.skeleton.Skeleton`): forward kinematics in metres, anatomy
    calibrated to the subject (no scapulohumeral rhythm: the scapula rides on the mocap
    clavicle), the subject's anatomical rest pose, then :func:`compute_muscle_states`.
    ``frames``: a 0-based slice of frames to keep (``times_s`` then count from the take's
    first frame); ``activation``: overrides as in :func:`compute_muscle_states`; the feet
    for the gait cues are the mocap's ankle, ball and toe tip
    (:func:`~musclemotion.muscles.gait.feet_from_poses`)."""
    import numpy as np

    from ..anatomy import anatomical_rest_pose, calibrate, pose_anatomy
    from ..kinematics.forward import forward_kinematics
    from .gait import feet_from_poses

    times = np.arange(motion.n_frames) / motion.fps
    if frames is not None:
        times = times[frames]
        motion = motion.select(frames)
    poses = forward_kinematics(skeleton, motion, units="m")
    calibration = calibrate(skeleton)
    anatomy = pose_anatomy(skeleton, poses, calibration)
    rest = anatomical_rest_pose(skeleton, calibration)
    return compute_muscle_states(anatomy, rest, table, activation=activation, fps=motion.fps,
                                 times_s=times, frame_numbers=poses.frame_numbers,
                                 feet=feet_from_poses(poses))
