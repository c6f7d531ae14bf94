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
                   axes: np.ndarray, radii: np.ndarray, push: str = "radial") -> np.ndarray:
    """``[..., F, n, 3]`` control points: the chord points at ``k/(n+1)`` from ``origin`` to
    ``insertion`` [..., F, 3], pushed out of the (thorax) ellipsoid ``centre`` [F, 3],
    ``axes`` [F, 3, 3], ``radii`` [F, 3] when they fall inside it, so the cone lies on the
    chest.

    ``push``: ``"radial"`` moves each point away from the centre (the pectoralis);
    ``"side"`` moves every point of a chord the same way, away from the chord's point
    nearest the centre (in the ellipsoid's unit-sphere coordinates), so a chord that
    passes near the centre goes round one side instead of zig-zagging through it (the
    trunk fans, whose chords cross the chest from the spine or the ribs)."""
    t = np.arange(1, n + 1) / (n + 1)
    chord = np.multiply.outer(t, insertion - origin)          # [n, ..., F, 3]: one pass each
    chord += origin
    chord = np.moveaxis(chord, 0, -2)                          # [..., F, n, 3]
    if push == "radial":
        return push_out_of_ellipsoid(chord, centre, axes, radii)
    return push_aside_of_ellipsoid(chord, origin, insertion, centre, axes, radii)


def push_aside_of_ellipsoid(x: np.ndarray, origin: np.ndarray, insertion: np.ndarray,
                            centre: np.ndarray, axes: np.ndarray, radii: np.ndarray
                            ) -> np.ndarray:
    """Points ``x`` [..., F, P, 3] of the chords ``origin`` -> ``insertion`` [..., F, 3]
    moved onto the ellipsoid's surface along one direction per chord (see
    :func:`control_points`, ``push="side"``) when inside it; others stay."""
    def local(v: np.ndarray, extra: str) -> np.ndarray:
        d = v - (centre[:, None, :] if extra else centre)
        sub = "...fpi,fij->...fpj" if extra else "...fi,fij->...fj"
        return np.einsum(sub, d, axes) / (radii[:, None, :] if extra else radii)

    a, b, u = local(origin, ""), local(insertion, ""), local(x, "p")
    ab = b - a
    s = np.clip(-np.einsum("...i,...i->...", a, ab)
                / np.maximum(np.einsum("...i,...i->...", ab, ab), 1e-24), 0.0, 1.0)
    m = a + s[..., None] * ab                                   # nearest chord point
    mn = np.linalg.norm(m, axis=-1, keepdims=True)
    # a chord through the centre itself: go round on the side of its perpendicular that
    # points towards +x of the ellipsoid (anterior for the thorax)
    alt = np.cross(ab, np.cross(np.array([1.0, 0.0, 0.0]), ab))
    alt /= np.maximum(np.linalg.norm(alt, axis=-1, keepdims=True), 1e-12)
    d = np.where(mn > 1e-9, m / np.maximum(mn, 1e-12), alt)[..., None, :]   # [..., F, 1, 3]
    ud = np.einsum("...i,...i->...", u, d)
    uu = np.einsum("...i,...i->...", u, u)
    inside = uu < 1.0
    step = -ud + np.sqrt(np.maximum(ud * ud - uu + 1.0, 0.0))  # u + step d on the sphere
    on = u + np.where(inside, step, 0.0)[..., None] * d
    world = np.einsum("...fpj,fij->...fpi", on * radii[:, None, :], axes) + centre[:, None, :]
    return np.where(inside[..., None], world, x)
