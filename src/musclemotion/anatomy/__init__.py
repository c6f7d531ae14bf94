"""Anatomical bone frames on the mocap bones, calibration to the subject, and the spine.

Public API: :func:`calibrate` -> :class:`Calibration`; :func:`pose_anatomy` and
:func:`anatomical_rest_pose` -> :class:`AnatomyPoses` (frames of thorax, clavicle,
scapula, humerus, ulna and radius per side, all frames at once, in the Holzbaur-family
body frames of the right arm, mirrored for the left; with legs also pelvis, femur,
patella, tibia, talus, calcaneus and toes in the LaiUhlrich2022 body frames of the right
leg, mirrored for the left); :func:`knee_flexion_rad`; :func:`spine_frames`.
"""

from .calibration import BoneMount, Calibration, calibrate, minimal_rotation
from .das3 import das3_to_holzbaur
from .frames import (
    AnatomyPoses,
    anatomical_rest_pose,
    humeral_elevation_rad,
    knee_angle_rad,
    knee_flexion_rad,
    pose_anatomy,
)
from .model import ARM_BONES, BONES, JOINTS, LEG_BONES, MIDLINE_BONES, SIDES
from .spine import spine_frames

__all__ = ["ARM_BONES", "BONES", "JOINTS", "LEG_BONES", "MIDLINE_BONES", "SIDES", "AnatomyPoses",
           "BoneMount", "Calibration", "anatomical_rest_pose", "calibrate", "das3_to_holzbaur",
           "humeral_elevation_rad", "knee_angle_rad", "knee_flexion_rad", "minimal_rotation",
           "pose_anatomy", "spine_frames"]
