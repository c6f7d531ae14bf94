"""Muscle paths over wrap surfaces, and arc-length helpers on polylines, all frames at once.

Every function takes frame-major arrays (``[F, 3]`` points, metres) and loops over nothing
but fixed small sample counts.  A wrapped leg from P to Q is returned as the ``n`` points
strictly between P and Q (the two tangent points and the arc between them); when the
straight leg clears the surface, the ``n`` points lie evenly on the straight segment, so a
path always has the same number of points and its length is continuous when wrapping starts
or stops (the arc shrinks to a point on the straight line).

Frames of surfaces come in as world images of their local axes (``ex``, ``ey``, ``ez``); only
dot products with them are used, so a mirrored (left-side) frame works unchanged.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` normalised along its last axis (zero vectors stay zero)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, _EPS)


def _straight(p: np.ndarray, q: np.ndarray, n: int) -> np.ndarray:
    t = np.arange(1, n + 1) / (n + 1)
    return p[:, None, :] + t[None, :, None] * (q - p)[:, None, :]


def wrap_sphere(p: np.ndarray, q: np.ndarray, centre: np.ndarray, radius: np.ndarray | float,
                n: int = 9) -> np.ndarray:
    """The shortest path from ``p`` to ``q`` [F, 3] around a sphere (``centre`` [F, 3],
    ``radius`` metres, scalar or [F]): ``[F, n, 3]`` points between p and q.

    The path lies in the plane through the centre, p and q: tangent line, great-circle arc,
    tangent line.  A point inside the sphere is treated as lying on it.
    """
    r = np.broadcast_to(np.asarray(radius, dtype=float), p.shape[:1])
    rp, rq = p - centre, q - centre
    dp, dq = np.linalg.norm(rp, axis=-1), np.linalg.norm(rq, axis=-1)
    e1 = rp / np.maximum(dp, _EPS)[:, None]
    perp = rq - np.sum(rq * e1, axis=-1, keepdims=True) * e1
    pn = np.linalg.norm(perp, axis=-1)
    # degenerate (q on the line through p and the centre): any perpendicular will do
    alt = np.cross(e1, np.array([0.0, 0.0, 1.0]))
    alt2 = np.cross(e1, np.array([1.0, 0.0, 0.0]))
    alt = np.where((np.linalg.norm(alt, axis=-1) > 1e-6)[:, None], alt, alt2)
    e2 = np.where((pn > 1e-12)[:, None], perp / np.maximum(pn, _EPS)[:, None], unit(alt))
    theta_q = np.arctan2(pn, np.sum(rq * e1, axis=-1))
    ap = np.arccos(np.clip(r / np.maximum(dp, _EPS), -1.0, 1.0))
    aq = np.arccos(np.clip(r / np.maximum(dq, _EPS), -1.0, 1.0))
    phi = theta_q - ap - aq
    wrapped = phi > 0
    k = np.arange(n) / max(n - 1, 1)
    beta = ap[:, None] + np.maximum(phi, 0.0)[:, None] * k[None, :]
    arc = centre[:, None, :] + r[:, None, None] * (np.cos(beta)[..., None] * e1[:, None, :]
                                                   + np.sin(beta)[..., None] * e2[:, None, :])
    return np.where(wrapped[:, None, None], arc, _straight(p, q, n))


def wrap_cylinder(p: np.ndarray, q: np.ndarray, centre: np.ndarray, ex: np.ndarray,
                  ey: np.ndarray, ez: np.ndarray, radius: np.ndarray | float,
                  direction: int = 0, n: int = 9) -> np.ndarray:
    """The path from ``p`` to ``q`` [F, 3] around an infinite cylinder whose axis runs along
    ``ez`` through ``centre`` (``ex``, ``ey``, ``ez`` [F, 3] unit local axes in world,
    ``radius`` metres): ``[F, n, 3]`` points between p and q.

    In the cylinder's x-y plane the path is tangent line, arc, tangent line; along the axis
    it rises linearly with the in-plane length (a helix on the surface: the geodesic).
    ``direction`` +1 forces the way round counter-clockwise from ex towards ey, -1 clockwise,
    0 takes the shorter way.  The path wraps only when the straight leg would cut the
    cylinder (seen along the axis); points inside the cylinder are treated as on it.
    """
    r = np.broadcast_to(np.asarray(radius, dtype=float), p.shape[:1])
    rp, rq = p - centre, q - centre
    px, py, hp = (np.sum(rp * e, axis=-1) for e in (ex, ey, ez))
    qx, qy, hq = (np.sum(rq * e, axis=-1) for e in (ex, ey, ez))
    dp, dq = np.hypot(px, py), np.hypot(qx, qy)
    tp_ang, tq_ang = np.arctan2(py, px), np.arctan2(qy, qx)
    ap = np.arccos(np.clip(r / np.maximum(dp, _EPS), -1.0, 1.0))
    aq = np.arccos(np.clip(r / np.maximum(dq, _EPS), -1.0, 1.0))
    if direction == 0:
        ccw = np.mod(tq_ang - tp_ang, 2 * np.pi)
        s = np.where(ccw <= np.pi, 1.0, -1.0)
    else:
        s = np.full(p.shape[0], float(np.sign(direction)))
    delta = np.mod(s * (tq_ang - tp_ang), 2 * np.pi)
    phi = delta - ap - aq
    short_side = delta <= np.pi
    wrapped = np.where(short_side, phi > 0, (2 * np.pi - delta) > ap + aq)
    phi = np.maximum(phi, 0.0)
    tl_p = np.sqrt(np.maximum(dp ** 2 - r ** 2, 0.0))
    tl_q = np.sqrt(np.maximum(dq ** 2 - r ** 2, 0.0))
    total = np.maximum(tl_p + r * phi + tl_q, _EPS)
    k = np.arange(n) / max(n - 1, 1)
    beta = (tp_ang + s * ap)[:, None] + (s * phi)[:, None] * k[None, :]
    along = (tl_p[:, None] + (r * phi)[:, None] * k[None, :]) / total[:, None]
    h = hp[:, None] + (hq - hp)[:, None] * along
    arc = (centre[:, None, :] + (r[:, None] * np.cos(beta))[..., None] * ex[:, None, :]
           + (r[:, None] * np.sin(beta))[..., None] * ey[:, None, :]
           + h[..., None] * ez[:, None, :])
    return np.where(wrapped[:, None, None], arc, _straight(p, q, n))


def push_out_of_ellipsoid(x: np.ndarray, centre: np.ndarray, axes: np.ndarray,
                          radii: np.ndarray) -> np.ndarray:
    """Points ``x`` [F, ..., 3] moved radially (in the ellipsoid's normalised coordinates)
    onto the surface of an ellipsoid when they lie inside it; points outside stay.

    ``centre`` [F, 3]; ``axes`` [F, 3, 3] columns = unit local axes in world; ``radii`` [F, 3]
    semi-axes in metres."""
    shape = x.shape
    xf = x.reshape(shape[0], -1, 3)
    loc = np.einsum("fpi,fij->fpj", xf - centre[:, None, :], axes) / radii[:, None, :]
    rho = np.linalg.norm(loc, axis=-1, keepdims=True)
    loc = np.where(rho < 1.0, loc / np.maximum(rho, _EPS), loc)
    out = centre[:, None, :] + np.einsum("fij,fpj->fpi", axes, loc * radii[:, None, :])
    return out.reshape(shape)


def cumulative_length(path: np.ndarray) -> np.ndarray:
    """``[F, P]`` arc length from the first point of each polyline ``path`` [F, P, 3]."""
    seg = np.linalg.norm(np.diff(path, axis=1), axis=-1)
    return np.concatenate([np.zeros((path.shape[0], 1)), np.cumsum(seg, axis=1)], axis=1)


def points_at(path: np.ndarray, cum: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s`` [F, n] (metres from the start) on polylines ``path``
    [F, P, 3] with cumulative lengths ``cum`` [F, P]: ``[F, n, 3]`` (clamped to the ends)."""
    p = path.shape[1]
    idx = np.sum(cum[:, None, :] <= s[:, :, None], axis=2) - 1
    idx = np.clip(idx, 0, p - 2)
    c0 = np.take_along_axis(cum, idx, axis=1)
    c1 = np.take_along_axis(cum, idx + 1, axis=1)
    t = np.clip((s - c0) / np.maximum(c1 - c0, _EPS), 0.0, 1.0)
    x0 = np.take_along_axis(path, idx[..., None], axis=1)
    x1 = np.take_along_axis(path, (idx + 1)[..., None], axis=1)
    return x0 + t[..., None] * (x1 - x0)


def sub_polyline(path: np.ndarray, cum: np.ndarray, s0: np.ndarray, s1: np.ndarray,
                 n: int) -> np.ndarray:
    """The part of each polyline between arc lengths ``s0`` and ``s1`` [F], resampled at ``n``
    evenly spaced arc lengths (ends included): ``[F, n, 3]``."""
    t = np.linspace(0.0, 1.0, n)
    s = s0[:, None] + (s1 - s0)[:, None] * t[None, :]
    return points_at(path, cum, s)
