"""Multi-attachment muscles (the pectoralis major): cones from a broad origin that narrow
towards one insertion, with control points between (Scheepers et al. 1997).

Each segment is a cone of volume v and length ``l`` = the sum of distances between its
consecutive attachment and control points, so its base radius is ``r = sqrt(3 v / (l pi))``
(``v = pi r^2 l / 3`` exactly).  Orientation: z from the origin to the insertion;
x = z x (vector from the joint the muscle crosses, the GH centre, to that joint's parent,
the AC joint); y = z x x.  Lengths in metres.
"""

from __future__ import annotations

import numpy as np

from .wrapping import cross, push_out_of_ellipsoid, stack_columns, unit


def cone_radius(volume_m3: np.ndarray, length_m: np.ndarray) -> np.ndarray:
    """Base radius (m) of a cone of volume ``volume_m3`` and length ``length_m``."""
    return np.sqrt(3.0 * np.asarray(volume_m3) / (np.asarray(length_m) * np.pi))


def cone_frames(origin: np.ndarray, insertion: np.ndarray, joint: np.ndarray,
                parent: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
    """``[F, S, 3, 3]`` rotations (columns x, y, z) of S cones from ``origin`` to
    ``insertion`` [F, S, 3]; ``joint`` and ``parent`` [F, 3] (GH and AC centres).
    ``out``: an array to write the frames into (e.g. a view of a larger one)."""
    z = unit(insertion - origin)
    ref = (parent - joint)[:, None, :]
    x = unit(cross(z, np.broadcast_to(ref, z.shape)))
    return stack_columns(x, cross(z, x), z, out)


def control_points(origin: np.ndarray, insertion: np.ndarray, n: int, centre: np.ndarray,
                   axes: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """``[..., F, n, 3]`` control points: the chord points at ``k/(n+1)`` from ``origin`` to
    ``insertion`` [..., F, 3], pushed out of the (thorax) ellipsoid ``centre`` [F, 3],
    ``axes`` [F, 3, 3], ``radii`` [F, 3] when they fall inside it, so the cone lies on the
    chest."""
    t = np.arange(1, n + 1) / (n + 1)
    chord = np.multiply.outer(t, insertion - origin)          # [n, ..., F, 3]: one pass each
    chord += origin
    return push_out_of_ellipsoid(np.moveaxis(chord, 0, -2), centre, axes, radii)
