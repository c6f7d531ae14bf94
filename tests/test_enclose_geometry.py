"""The enclosure push's geometry (:mod:`musclemotion.skin.enclose`) against brute force."""

from __future__ import annotations

import numpy as np

from musclemotion.skin.enclose import closest_to_origin


def test_closest_point_of_a_triangle_matches_dense_sampling():
    """Ericson's closest point, vectorised with ``np.where``, against the nearest of a
    dense barycentric grid on each of 400 random triangles (in every Voronoi region:
    triangles round, beside and far from the origin)."""
    rng = np.random.default_rng(7)
    a, b, c = (rng.normal(size=(400, 3)) * 0.6 + rng.normal(size=(400, 1)) for _ in range(3))
    cp, bary = closest_to_origin(a, b, c)
    n = 120
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = i + j <= n
    u, v = i[keep] / n, j[keep] / n
    w = 1.0 - u - v
    pts = (u[None, :, None] * a[:, None] + v[None, :, None] * b[:, None]
           + w[None, :, None] * c[:, None])                              # [T, S, 3]
    brute = np.linalg.norm(pts, axis=2).min(axis=1)
    got = np.linalg.norm(cp, axis=1)
    edge = np.max([np.linalg.norm(a - b, axis=1), np.linalg.norm(b - c, axis=1),
                   np.linalg.norm(c - a, axis=1)], axis=0)
    assert np.all(got <= brute + 1e-12)                 # never farther than a sample
    assert np.all(got >= brute - edge / n)              # and within the grid's spacing
    # the barycentric coordinates are a point of the triangle, and give the point
    assert np.all(bary >= -1e-12) and np.allclose(bary.sum(axis=1), 1.0)
    assert np.allclose(np.einsum("tk,tki->ti", bary, np.stack([a, b, c], axis=1)), cp)
