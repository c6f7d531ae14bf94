"""Multi-belly muscles (the deltoid, the gluteals, the adductor magnus): fusiform segments
side by side, oriented as in the seed (Scheepers et al. 1997) at rest and carried on a bone
from there.

The seed's frame of segment i with first attachment point ``P1_i`` (origin) and second
``P2_i`` (insertion): z runs from ``P1_i`` to ``P2_i``; y is the cross product of the
vectors from the first points of the neighbouring segments to the second point of this
segment, ``(P2_i - P1_{i-1}) x (P2_i - P1_{i+1})``, where at either end of the row the
missing neighbour's vector is this segment's own ``P2_i - P1_i``; x is perpendicular to z
and y.  We keep y perpendicular to z (its component along z removed) and take x = y x z so
the frame is a rotation (the seed's x = z x y up to sign; the belly is symmetric about it).
The sign of y is fixed in the rest pose so that y points away from the muscle's inner point
(the humeral head for the deltoid).

The seed's y is used in the rest pose only.  Posed, it degenerates wherever a segment's
insertion comes into line with its neighbours' origins (the cross product of two nearly
parallel vectors passes through zero and changes sign): on real takes the deltoid's frames
turned by 18-176 deg between two frames while its bones turned by 0.4-8 deg
(:func:`seed_segment_frames`, kept for comparison).  Instead, :func:`segment_frames` carries
the rest y on the muscle's inner bone (the humerus for the deltoid, the femur for the hip
muscles: the bone the segments lie on) and turns it by the smallest rotation taking the
segment's carried rest axis onto its current axis (:func:`_carried_y`).  That is
continuous in the pose, equal to the seed's y at rest, and singular only where a segment's
axis points opposite to its rest direction in the inner bone's frame (the deltoid's chord
stays within about 90 deg of it; a hip flexed far beyond anatomy comes near it).
"""

from __future__ import annotations

import numpy as np

from .wrapping import cross, cross_coords, frame_columns, orthonormal_frame, unit_coords


def seed_height_vectors(first: np.ndarray, second: np.ndarray,
                        own: np.ndarray | None = None) -> np.ndarray:
    """Unnormalised seed y vectors ``[F, S, 3]`` of S segments from their first and second
    attachment points ``[F, S, 3]`` (metres; segments ordered side by side); ``own``:
    ``second - first`` when the caller has it already."""
    own = second - first if own is None else own
    prev = np.concatenate([own[:, :1], second[:, 1:] - first[:, :-1]], axis=1)
    nxt = np.concatenate([second[:, :-1] - first[:, 1:], own[:, -1:]], axis=1)
    return cross(prev, nxt)


def seed_segment_frames(first: np.ndarray, second: np.ndarray, sign: np.ndarray, *,
                        out: np.ndarray | None = None) -> np.ndarray:
    """``[F, S, 3, 3]`` rotations (columns x, y, z) of S segments with the seed's y in every
    frame (the frames used before the carried ones, which flip where the seed degenerates;
    kept as the seed's reference);
    ``sign`` [S] (+1/-1) orients each seed y vector (see :func:`outward_signs`).
    ``out``: an array to write the frames into (e.g. a view of a larger one)."""
    own = second - first
    y = seed_height_vectors(first, second, own)
    y *= np.asarray(sign, dtype=float)[None, :, None]
    return orthonormal_frame(own, y, out)


def _carried(local: np.ndarray, carrier: np.ndarray) -> list[np.ndarray]:
    """The three world coordinates ``[F, S]`` of vectors ``local`` [S, 3] given in a bone's
    coordinates, whose unit vectors' images are ``carrier`` [3, F, 3]."""
    return [carrier[0, :, i, None] * local[:, 0] + carrier[1, :, i, None] * local[:, 1]
            + carrier[2, :, i, None] * local[:, 2] for i in range(3)]


def _carried_y(zu: list[np.ndarray], z_rest: np.ndarray, y_rest: np.ndarray,
               carrier: np.ndarray, carrier_rest: np.ndarray) -> list[np.ndarray]:
    """Height (y) vectors perpendicular to the segments' unit axes ``zu`` (three ``[F, S]``
    coordinate arrays), carried from the rest pose on one bone; returns their three
    coordinates (not normalised).

    ``z_rest`` and ``y_rest`` [S, 3]: each segment's axis and height vector at rest
    (``y_rest`` perpendicular to ``z_rest``); ``carrier`` [3, F, 3]: the images in world of
    the bone's three unit vectors per frame (the linear part of its map to world, a scaled
    rotation, mirrored on the left side); ``carrier_rest`` [3, 3]: the same at rest.  The
    rest vectors ride on the bone, then the carried y is turned by the smallest rotation
    taking the carried rest axis ``zr`` onto the current axis ``zu`` (both unit):
    ``y = yr - (yr . zu) / (1 + zr . zu) (zr + zu)``, exactly perpendicular to ``zu``.
    Continuous in the pose except at ``zr . zu = -1``; equal to ``y_rest`` (up to length)
    at rest.  Directions only: lengths in any unit."""
    # the rest vectors in the bone's coordinates: M_rest x = v, the columns of M_rest the
    # images of the unit vectors
    local = np.linalg.solve(np.asarray(carrier_rest, dtype=float).T,
                            np.concatenate([z_rest, y_rest], axis=0).T).T      # [2S, 3]
    s_n = len(z_rest)
    zr = unit_coords(_carried(local[:s_n], carrier))
    yr = _carried(local[s_n:], carrier)
    c = zr[0] * zu[0] + zr[1] * zu[1] + zr[2] * zu[2]
    c += 1.0
    np.maximum(c, 1e-9, out=c)
    k = yr[0] * zu[0] + yr[1] * zu[1] + yr[2] * zu[2]
    k /= c
    return [yr[i] - k * (zr[i] + zu[i]) for i in range(3)]


def segment_frames(first: np.ndarray, second: np.ndarray, rest_first: np.ndarray,
                   rest_second: np.ndarray, sign: np.ndarray, carrier: np.ndarray,
                   carrier_rest: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
    """``[F, S, 3, 3]`` rotations (columns x, y, z) of S segments with first and second
    attachment points ``first``, ``second`` [F, S, 3] (metres): z along ``second - first``,
    y the seed's y of the rest points ``rest_first``, ``rest_second`` [S, 3] oriented by
    ``sign`` [S] (:func:`outward_signs`) and carried on the inner bone (``carrier``
    [3, F, 3], ``carrier_rest`` [3, 3]: see :func:`_carried_y`); x = y x z.
    ``out``: an array to write the frames into (e.g. a view of a larger one).  Computed
    per coordinate on ``[F, S]`` arrays."""
    y_rest = seed_height_vectors(rest_first[None], rest_second[None])[0]
    y_rest *= np.asarray(sign, dtype=float)[:, None]
    zu = unit_coords([second[..., i] - first[..., i] for i in range(3)])
    y = unit_coords(_carried_y(zu, rest_second - rest_first, y_rest, carrier, carrier_rest))
    return frame_columns(cross_coords(y, zu), y, zu, out)


def outward_signs(first: np.ndarray, second: np.ndarray, centres: np.ndarray,
                  inner: np.ndarray) -> np.ndarray:
    """``[S]`` signs making each seed y vector point away from ``inner`` (e.g. the GH centre)
    at the belly centres, judged on frame 0 of the given (rest) points ``[F, S, 3]``."""
    y = seed_height_vectors(first[:1], second[:1])[0]
    away = centres[0] - inner[0][None, :]
    s = np.sign(np.sum(y * away, axis=-1))
    return np.where(s == 0, 1.0, s)
