"""Synthetic test poses for the skin measures (issue 12): the sample skeleton with its arms
hanging (rest), the right elbow at 130 deg, the right shoulder abducted 100 deg, the
right knee at 120 deg and the right wrist twisted 90 deg, one frame each; and the sample
take, read once for every skin test module."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.kinematics import forward_kinematics
from musclemotion.motion import Motion
from musclemotion.sample import sample_paths
from musclemotion.sample.arm import ArmAngles, arm_motion

#: pose name -> (frame index, joint whose start is the region centre, region radius m)
POSES = {
    "elbow130": (1, "rradius", 0.10),
    "shoulder100": (2, "rhumerus", 0.12),
    "knee120": (3, "rtibia", 0.10),
    "twist90": (4, "rwrist", 0.06),
}


def joint_motion(skeleton) -> Motion:
    """Five frames: rest, elbow 130, shoulder abduction 100, knee 120, wrist twist 90."""
    right = ArmAngles(elbow_flexion_deg=np.array([0.0, 130.0, 0.0, 0.0, 0.0]),
                      shoulder_abduction_deg=np.array([0.0, 0.0, 100.0, 0.0, 0.0]))
    m = arm_motion(skeleton, right=right)
    values = m.values.copy()
    col = {c: i for i, c in enumerate(m.channels)}
    values[3, col["rtibia", "rx"]] = 120.0
    values[4, col["rwrist", "ry"]] = -90.0
    return Motion(values=values, channels=m.channels, frame_numbers=m.frame_numbers,
                  angle_unit=m.angle_unit, fps=m.fps, bone_order=m.bone_order,
                  fully_specified=True)


def joint_poses(skeleton):
    """Forward kinematics (metres) of :func:`joint_motion`."""
    return forward_kinematics(skeleton, joint_motion(skeleton), units="m")


@lru_cache(maxsize=1)
def sample_take():
    """The shipped sample's skeleton and motion (read once)."""
    asf, amc = sample_paths()
    sk = read_asf(asf)
    return sk, read_amc(amc, sk)
