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
    if push != "radial":
        return push_aside_of_ellipsoid(origin, insertion, t, centre, axes, radii)
    chord = np.multiply.outer(t, insertion - origin)          # [n, ..., F, 3]: one pass each
    chord += origin
    return push_out_of_ellipsoid(np.moveaxis(chord, 0, -2), centre, axes, radii)


def _apply(m: np.ndarray, v: np.ndarray, transpose: bool) -> np.ndarray:
    """``m @ v`` (or ``m^T @ v``) for ``m`` [F, 3, 3] and ``v`` [..., F, P, 3], as three
    broadcast multiply-adds (einsum with these leading axes takes a slow path)."""
    mt = np.swapaxes(m, 1, 2) if transpose else m
    out = v[..., 0, None] * mt[:, None, :, 0]
    out += v[..., 1, None] * mt[:, None, :, 1]
    out += v[..., 2, None] * mt[:, None, :, 2]
    return out


def push_aside_of_ellipsoid(origin: np.ndarray, insertion: np.ndarray, t: np.ndarray,
                            centre: np.ndarray, axes: np.ndarray, radii: np.ndarray
                            ) -> np.ndarray:
    """``[..., F, n, 3]``: the points at fractions ``t`` [n] of the chords ``origin`` ->
    ``insertion`` [..., F, 3], those inside the ellipsoid moved onto its surface along
    one direction per chord (see :func:`control_points`, ``push="side"``)."""
    ends = np.stack([origin, insertion], axis=-2) - centre[:, None, :]   # [..., F, 2, 3]
    loc = _apply(axes, ends, transpose=True) / radii[:, None, :]        # unit-sphere coords
    a, ab = loc[..., 0, :], loc[..., 1, :] - loc[..., 0, :]
    s = np.clip(-np.einsum("...i,...i->...", a, ab)
                / np.maximum(np.einsum("...i,...i->...", ab, ab), 1e-24), 0.0, 1.0)
    m = a + s[..., None] * ab                                   # nearest chord point
    mn = np.linalg.norm(m, axis=-1, keepdims=True)
    # a chord through the centre itself: go round on the side of its perpendicular that
    # points towards +x of the ellipsoid (anterior for the thorax)
    alt = np.cross(ab, np.cross(np.array([1.0, 0.0, 0.0]), ab))
    alt /= np.maximum(np.linalg.norm(alt, axis=-1, keepdims=True), 1e-12)
    d = np.where(mn > 1e-9, m / np.maximum(mn, 1e-12), alt)[..., None, :]   # [..., F, 1, 3]
    u = a[..., None, :] + t[:, None] * ab[..., None, :]          # [..., F, n, 3] chord
    ud = np.einsum("...i,...i->...", u, d)
    uu = np.einsum("...i,...i->...", u, u)
    step = np.where(uu < 1.0, -ud + np.sqrt(np.maximum(ud * ud - uu + 1.0, 0.0)), 0.0)
    u += step[..., None] * d                                     # on the sphere, or as was
    u *= radii[:, None, :]
    out = _apply(axes, u, transpose=False)
    out += centre[:, None, :]
    return out
