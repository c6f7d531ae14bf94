"""Motion outside the ASF ``limits``: kept, and reported (never rejected)."""

from __future__ import annotations

import numpy as np

from ..errors import InputWarning
from ..motion import Motion
from ..skeleton import Skeleton

_ROT = ("rx", "ry", "rz")


def limit_bounds(skeleton: Skeleton, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper ASF limit of every motion channel, ``[C]`` each, in the motion's
    units (rotation limits converted deg<->rad when the AMC and ASF angle units differ).

    Channels without a limit (the root, rotations added by ``:FORCE-ALL-JOINTS-BE-3DOF``,
    bones the skeleton lacks) get ``-inf``/``+inf``.
    """
    n = len(motion.channels)
    lo = np.full(n, -np.inf)
    hi = np.full(n, np.inf)
    factor = 1.0
    if skeleton.units.angle != motion.angle_unit:
        factor = np.pi / 180 if skeleton.units.angle == "deg" else 180 / np.pi
    by_name = {b.name: b for b in skeleton.bones}
    for c, (bone, dof) in enumerate(motion.channels):
        b = by_name.get(bone)
        if b is None or dof not in b.dof:
            continue
        k = b.dof.index(dof)
        f = factor if dof in _ROT else 1.0
        lo[c], hi[c] = b.limits[k, 0] * f, b.limits[k, 1] * f
    return lo, hi


def check_limits(skeleton: Skeleton, motion: Motion) -> tuple[InputWarning, ...]:
    """One warning per bone/dof whose values leave the ASF limits in some frame.

    Each names the count of frames outside, the limits and the worst value (furthest
    outside, in the motion's angle unit or ASF length units) with its frame number.
    Vectorised over frames (one comparison of the whole ``values[F, C]`` array).  NaN
    values are not counted.
    """
    if motion.n_frames == 0 or not motion.channels:
        return ()
    lo, hi = limit_bounds(skeleton, motion)
    v = motion.values
    with np.errstate(invalid="ignore"):
        excess = np.maximum(lo[None, :] - v, v - hi[None, :])  # > 0 outside
        outside = excess > 0
    counts = outside.sum(axis=0)
    out: list[InputWarning] = []
    for c in np.flatnonzero(counts):
        worst = int(np.nanargmax(np.where(outside[:, c], excess[:, c], -np.inf)))
        bone, dof = motion.channels[c]
        unit = motion.angle_unit if dof in _ROT else "ASF length units"
        out.append(InputWarning(
            f"{bone} {dof}: {counts[c]} of {motion.n_frames} frames outside the ASF limits "
            f"[{lo[c]:g}, {hi[c]:g}] {unit} (worst {v[worst, c]:g} at frame "
            f"{motion.frame_numbers[worst]})", file=motion.source))
    return tuple(out)
