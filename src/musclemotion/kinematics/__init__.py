"""Kinematics: Euler helpers, forward kinematics (ASF + AMC -> posed joints), resampling.

Public API: :func:`euler_matrices`, :func:`forward_kinematics`, :func:`rest_pose`,
:func:`resample` and the :class:`Poses` container.
"""

from .forward import forward_kinematics, rest_pose
from .poses import Poses
from .resample import resample
from .rotations import elementary_matrices, euler_matrices, matrices_to_euler

__all__ = ["Poses", "elementary_matrices", "euler_matrices", "forward_kinematics",
           "matrices_to_euler", "resample", "rest_pose"]
