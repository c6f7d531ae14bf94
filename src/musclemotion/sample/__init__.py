"""The project's own sample (a CMU-compatible skeleton and a generated arm/walk motion),
:func:`arm_motion` and :func:`leg_motion`, which pose the arms and the legs of any
CMU-style skeleton from anatomical angles.

The shipped files live in ``musclemotion/data/sample/`` (:func:`sample_paths`); they are
written by ``python -m musclemotion.sample.generate``.
"""

from __future__ import annotations

from pathlib import Path

from .arm import ArmAngles, arm_motion
from .legs import LegAngles, leg_motion

__all__ = ["ArmAngles", "LegAngles", "arm_motion", "leg_motion", "sample_dir", "sample_paths"]


def sample_dir() -> Path:
    """Folder of the shipped sample files (``musclemotion/data/sample``)."""
    return Path(__file__).resolve().parents[1] / "data" / "sample"


def sample_paths() -> tuple[Path, Path]:
    """``(skeleton.asf, motion.amc)`` of the shipped sample."""
    d = sample_dir()
    return d / "skeleton.asf", d / "motion.amc"
