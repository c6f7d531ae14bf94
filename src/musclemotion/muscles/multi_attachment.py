"""Multi-attachment muscles (the pectoralis major): cones from a broad origin that narrow
towards one insertion, with control points between (Scheepers et al. 1997).

Each segment's length ``l`` (its strain, its belly length in the tables) is the sum of
distances between its consecutive attachment and control points.  It is drawn as a
straight cone of volume v from the origin to the insertion, of length ``d``, the chord
between them, so its base radius is ``r = sqrt(3 v / (d pi))`` (``v = pi r^2 d / 3``
exactly; drawn ``l`` long, a cone whose path bends round the chest overshot its
insertion by ``l - d``, 53-71 mm for the serratus anterior's middle slip), but never
more than ``d / 2`` (:data:`MAX_RADIUS_PER_LENGTH`; then ``v`` is that smaller cone's).
Orientation: z from the origin to the insertion; x = z x (vector from the joint the
muscle crosses, the GH centre, to that joint's parent, the AC joint); y = z x x.
Lengths in metres.
"""

from __future__ import annotations

import numpy as np

from .wrapping import coords, cross_coords, frame_columns, push_out_of_ellipsoid, unit_coords

#: a cone's base radius is at most this times its length (its base no wider than it is
#: long), its volume then less than its own.  Every cone is within it at rest (the
#: serratus anterior's superior slip, the stubbiest, at 0.49), but the A-pose bind turns
#: the clavicle, and the scapula riding on it, 34-47 deg down from the CMU rest pose and
#: shortens that slip to 36-72 % of its rest chord: keeping its volume it widened to a
#: disc 84-130 mm across (r = 0.8-2.3 chords), out through the skin of the neck and the
#: shoulder on CMU subjects 02 and 60 (6.9 mm) and within 0.2-1.0 mm of it on 61 and 90
MAX_RADIUS_PER_LENGTH = 0.5


def cone_radius(volume_m3: np.ndarray, length_m: np.ndarray) -> np.ndarray:
    """Base radius (m) of a cone of volume ``volume_m3`` and length ``length_m``, at most
    :data:`MAX_RADIUS_PER_LENGTH` times the length."""
    length = np.asarray(length_m)
    return np.minimum(np.sqrt(3.0 * np.asarray(volume_m3) / (length * np.pi)),
                      MAX_RADIUS_PER_LENGTH * length)


def cone_frames(origin: np.ndarray, insertion: np.ndarray, joint: np.ndarray,
                parent: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
    """``[F, S, 3, 3]`` rotations (columns x, y, z) of S cones from ``origin`` to
    ``insertion`` [F, S, 3]; ``joint`` and ``parent`` [F, 3] (GH and AC centres).
    ``out``: an array to write the frames into (e.g. a view of a larger one)."""
    z = unit_coords(coords(insertion - origin))
    ref = coords((parent - joint)[:, None, :])
    x = unit_coords(cross_coords(z, ref))
    return frame_columns(x, cross_coords(z, x), z, out)


def control_points(origin: np.ndarray, insertion: np.ndarray, n: int, centre: np.ndarray,
                   axes: np.ndarray, radii: np.ndarray, push: str = "radial",
                   out: np.ndarray | None = None) -> np.ndarray:
    """``[..., F, n, 3]`` control points: the chord points at ``k/(n+1)`` from ``origin`` to
    ``insertion`` [..., F, 3], pushed out of the (thorax) ellipsoid ``centre`` [F, 3],
    ``axes`` [F, 3, 3], ``radii`` [F, 3] when they fall inside it, so the cone lies on the
    chest.

    ``push``: ``"radial"`` moves each point away from the centre (the pectoralis);
    ``"side"`` moves every point of a chord the same way, away from the chord's point
    nearest the centre (in the ellipsoid's unit-sphere coordinates), so a chord that
    passes near the centre goes round one side instead of zig-zagging through it (the
    trunk fans, whose chords cross the chest from the spine or the ribs).

    ``out``: an ``[n, ..., F, 3]`` buffer (sample-major, e.g. rows of a point-major path
    buffer) to write the points into and return instead."""
    t = np.arange(1, n + 1) / (n + 1)
    if push != "radial":
        blk = push_aside_of_ellipsoid(origin, insertion, t, centre, axes, radii, out)
        return blk if out is not None else np.moveaxis(blk, 0, -2)
    chord = np.multiply.outer(t, insertion - origin)          # [n, ..., F, 3]: one pass each
    chord += origin
    pts = push_out_of_ellipsoid(np.moveaxis(chord, 0, -2), centre, axes, radii)
    if out is None:
        return pts
    out[...] = np.moveaxis(pts, -2, 0)
    return out


def push_aside_of_ellipsoid(origin: np.ndarray, insertion: np.ndarray, t: np.ndarray,
                            centre: np.ndarray, axes: np.ndarray, radii: np.ndarray,
                            out: np.ndarray | None = None) -> np.ndarray:
    """``[n, ..., F, 3]`` (sample-major): the points at fractions ``t`` [n] of the chords
    ``origin`` -> ``insertion`` [..., F, 3], those inside the ellipsoid moved onto its
    surface along one direction per chord (see :func:`control_points`, ``push="side"``);
    written into ``out`` when given.

    Computed per coordinate on ``[..., F]`` arrays (the ellipsoid's frame applied as
    three multiply-adds per axis), so no step gathers or reshapes ``[..., 3]`` rows."""
    shape = np.broadcast_shapes(origin.shape, insertion.shape)
    if out is None:
        out = np.empty((len(t), *shape))

    # the frame's entries, centre and radii as contiguous [F] arrays (read many times)
    ax = [[np.ascontiguousarray(axes[:, i, k]) for k in range(3)] for i in range(3)]
    cen = [np.ascontiguousarray(centre[:, i]) for i in range(3)]
    rad = [np.ascontiguousarray(radii[:, k]) for k in range(3)]

    def local(x: np.ndarray) -> list[np.ndarray]:        # unit-sphere coordinates, [..., F]
        d = [x[..., i] - cen[i] for i in range(3)]
        return [(d[0] * ax[0][k] + d[1] * ax[1][k] + d[2] * ax[2][k]) / rad[k]
                for k in range(3)]

    a, b = local(origin), local(insertion)
    ab = [b[k] - a[k] for k in range(3)]
    s = -(a[0] * ab[0] + a[1] * ab[1] + a[2] * ab[2])
    s /= np.maximum(ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2], 1e-24)
    np.clip(s, 0.0, 1.0, out=s)
    m = [a[k] + s * ab[k] for k in range(3)]                  # nearest chord point
    mn = np.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])
    # a chord through the centre itself: go round on the side of its perpendicular that
    # points towards +x of the ellipsoid (anterior for the thorax): ab x (x x ab)
    alt = [ab[1] * ab[1] + ab[2] * ab[2], -ab[0] * ab[1], -ab[0] * ab[2]]
    alt_n = np.maximum(np.sqrt(alt[0] * alt[0] + alt[1] * alt[1] + alt[2] * alt[2]), 1e-12)
    far = mn > 1e-9
    mn = np.maximum(mn, 1e-12)
    d = [np.where(far, m[k] / mn, alt[k] / alt_n) for k in range(3)]
    for i, ti in enumerate(t):                                 # over the n points, not frames
        u = [a[k] + ti * ab[k] for k in range(3)]
        ud = u[0] * d[0] + u[1] * d[1] + u[2] * d[2]
        uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
        root = ud * ud - uu + 1.0
        np.maximum(root, 0.0, out=root)
        np.sqrt(root, out=root)
        root -= ud
        step = np.where(uu < 1.0, root, 0.0)                   # on the sphere, or as was
        u = [(u[k] + step * d[k]) * rad[k] for k in range(3)]
        o = out[i]
        for j in range(3):
            w = u[0] * ax[j][0]
            w += u[1] * ax[j][1]
            w += u[2] * ax[j][2]
            w += cen[j]
            o[..., j] = w
    return out
