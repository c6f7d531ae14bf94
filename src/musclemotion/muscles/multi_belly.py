"""Multi-belly muscles (the deltoid): fusiform segments side by side, oriented as in the seed
(Scheepers et al. 1997).

For segment i with first attachment point ``P1_i`` (origin) and second ``P2_i`` (insertion):
z runs from ``P1_i`` to ``P2_i``; y is the cross product of the vectors from the first points of
the neighbouring segments to the second point of this segment,
``(P2_i - P1_{i-1}) x (P2_i - P1_{i+1})``, where at either end of the row the missing
neighbour's vector is this segment's own ``P2_i - P1_i``; x is perpendicular to z and y.
We keep y perpendicular to z (its component along z removed) and take x = y x z so the frame
is a rotation (the seed's x = z x y up to sign; the belly is symmetric about it).  The sign
of y is fixed once, in the rest pose, so that y points away from the humeral head; it is
then kept for every frame.
"""

from __future__ import annotations

import numpy as np

from .wrapping import cross, orthonormal_frame


def seed_height_vectors(first: np.ndarray, second: np.ndarray,
                        own: np.ndarray | None = None) -> np.ndarray:
    """Unnormalised seed y vectors ``[F, S, 3]`` of S segments from their first and second
    attachment points ``[F, S, 3]`` (segments ordered side by side); ``own``: ``second -
    first`` when the caller has it already."""
    own = second - first if own is None else own
    prev = np.concatenate([own[:, :1], second[:, 1:] - first[:, :-1]], axis=1)
    nxt = np.concatenate([second[:, :-1] - first[:, 1:], own[:, -1:]], axis=1)
    return cross(prev, nxt)


def segment_frames(first: np.ndarray, second: np.ndarray, sign: np.ndarray, *,
                   out: np.ndarray | None = None) -> np.ndarray:
    """``[F, S, 3, 3]`` rotations (columns x, y, z) of S segments; ``sign`` [S] (+1/-1)
    orients each seed y vector (chosen in the rest pose, see :func:`outward_signs`).
    ``out``: an array to write the frames into (e.g. a view of a larger one)."""
    own = second - first
    y = seed_height_vectors(first, second, own)
    y *= np.asarray(sign, dtype=float)[None, :, None]
    return orthonormal_frame(own, y, out)


def outward_signs(first: np.ndarray, second: np.ndarray, centres: np.ndarray,
                  inner: np.ndarray) -> np.ndarray:
    """``[S]`` signs making each seed y vector point away from ``inner`` (e.g. the GH centre)
    at the belly centres, judged on frame 0 of the given (rest) points ``[F, S, 3]``."""
    y = seed_height_vectors(first[:1], second[:1])[0]
    away = centres[0] - inner[0][None, :]
    s = np.sign(np.sum(y * away, axis=-1))
    return np.where(s == 0, 1.0, s)
