"""Muscle paths over wrap surfaces, and arc-length helpers on polylines, all frames at once.

Every function takes frame-major arrays (``[F, 3]`` points, metres) and loops over nothing
but fixed small sample counts.  A wrapped leg from P to Q is returned as the ``n`` points
strictly between P and Q: the two tangent points and, between them, ``n - 2`` vertices of the
polygon *circumscribed* about the arc (every edge tangent to the surface, so the polyline
never enters it; it is longer than the arc by about ``x^2/3`` of the arc, ``x`` = half the
angle step: 1.6 % of the wrapped part for a 150 deg wrap with n = 8).  When the straight leg
clears the surface the ``n`` points lie evenly on the straight segment, so a path always has
the same number of points and its length is continuous when wrapping starts or stops (the
arc shrinks to a point on the straight line).

Frames of surfaces come in as world images of their local axes (``ex``, ``ey``, ``ez``); only
dot products with them are used, so a mirrored (left-side) frame works unchanged.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def dot(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``a . b`` along the last axis (length 3, broadcasting), written into ``out`` when
    given: three products of strided coordinate views summed in place, about 3 times
    faster than ``np.einsum("ni,ni->n")`` on ``[N, 3]`` batches and 10 times faster than
    ``np.sum(a * b, axis=-1)`` (no reduction over a 3-long axis)."""
    out = np.multiply(a[..., 0], b[..., 0], out=out)
    out += a[..., 1] * b[..., 1]
    out += a[..., 2] * b[..., 2]
    return out


def _norm(v: np.ndarray) -> np.ndarray:
    """Euclidean norm along the last axis (a new array)."""
    n = dot(v, v)
    return np.sqrt(n, out=n)


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` normalised along its last axis (zero vectors stay zero)."""
    n = _norm(v)
    return v / np.maximum(n, _EPS, out=n)[..., None]


def _arc(phi: np.ndarray, n: int, cos0: np.ndarray, sin0: np.ndarray,
         sign: np.ndarray | float = 1.0) -> tuple[list[int], np.ndarray, list[tuple]]:
    """For arcs of angle ``phi`` [W] from angle beta0 (given as ``cos0``, ``sin0`` [W]),
    turning the way ``sign`` (+1/-1, [W] or scalar), sampled by ``n`` points (tangent point,
    n - 2 vertices of the circumscribed polygon at (i - 1/2) / (n - 2) of the arc, tangent
    point): the polygon length to each point in units of ``tan(step / 2)`` times the
    radius (``j`` [n] integers), that tangent ``tan(step / 2)`` [W], and per point
    ``(cos beta, sin beta, radius factor)`` (factor 1 at the tangent points, 1/cos(step/2)
    between).  The angles are stepped by rotations of half and whole steps (complex
    products), so the arc costs two trigonometric calls on [W] instead of two on [W, n];
    the rounding this adds stays below 1e-15 of the radius."""
    m = max(n - 2, 1)
    j = ([0] + [2 * i - 1 for i in range(1, m + 1)] + [2 * m])[:n]
    half = 0.5 * phi / m
    ch, sh = np.cos(half), np.sin(half)
    sec = 1.0 / ch
    sh_s = sign * sh                                   # rotation by half a step, signed
    turn = {1: (ch, sh_s), 2: (ch * ch - sh * sh, 2.0 * sh_s * ch)}
    points = []
    c, sn = cos0, sin0
    for k in range(n):                                 # over the samples, not frames
        if k:
            rc, rs = turn[j[k] - j[k - 1]]
            c, sn = c * rc - sn * rs, sn * rc + c * rs
        points.append((c, sn, 1.0 if k in (0, n - 1) else sec))
    return j, sh / ch, points


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` along the last axis (broadcasting), faster than ``np.cross`` on batches."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def coords(v: np.ndarray) -> list[np.ndarray]:
    """The three coordinate views ``v[..., i]`` of vectors ``v`` [..., 3]."""
    return [v[..., i] for i in range(3)]


def unit_coords(v: list[np.ndarray]) -> list[np.ndarray]:
    """Vectors given as three coordinate arrays, normalised (zero vectors stay zero)."""
    n = v[0] * v[0]
    n += v[1] * v[1]
    n += v[2] * v[2]
    np.sqrt(n, out=n)
    np.maximum(n, _EPS, out=n)
    return [c / n for c in v]


def cross_coords(a: list[np.ndarray], b: list[np.ndarray]) -> list[np.ndarray]:
    """``a x b`` of vectors given as three coordinate arrays (broadcasting)."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def frame_columns(x: list[np.ndarray], y: list[np.ndarray], z: list[np.ndarray],
                  out: np.ndarray | None = None) -> np.ndarray:
    """``[..., 3, 3]`` matrices with columns ``x``, ``y``, ``z`` (each three coordinate
    arrays [...]), written into ``out`` when given."""
    if out is None:
        out = np.empty((*np.broadcast_shapes(*(c.shape for c in (*x, *y, *z))), 3, 3))
    for j, col in enumerate((x, y, z)):
        for i in range(3):
            out[..., i, j] = col[i]
    return out


def orthonormal_frame(z_vec: np.ndarray, y_vec: np.ndarray,
                      out: np.ndarray | None = None) -> np.ndarray:
    """``[..., 3, 3]`` rotations (columns x, y, z): z along ``z_vec`` [..., 3], y the part of
    ``y_vec`` [..., 3] perpendicular to z, x = y x z; written into ``out`` when given.
    Computed per coordinate (no ``[..., 3]`` temporaries, no reduction over the 3-axis)."""
    z = unit_coords(coords(z_vec))
    v = coords(y_vec)
    d = v[0] * z[0]
    d += v[1] * z[1]
    d += v[2] * z[2]
    y = unit_coords([v[i] - d * z[i] for i in range(3)])
    return frame_columns(cross_coords(y, z), y, z, out)


def _straight_block(p: np.ndarray, q: np.ndarray, n: int,
                    out: np.ndarray | None = None) -> np.ndarray:
    """``[n, F, 3]`` (sample-major, C order) points at ``k / (n + 1)``, k = 1..n, on the
    segments p -> q [F, 3], written into ``out`` when given."""
    t = np.arange(1, n + 1) / (n + 1)
    out = np.multiply.outer(t, q - p, out=out)
    out += p
    return out


def _result(out: np.ndarray, given: bool) -> np.ndarray:
    """A wrap's ``[n, F, 3]`` sample-major block as returned: itself when the caller gave
    the buffer (``out=``), else the frame-major view ``[F, n, 3]``."""
    return out if given else out.transpose(1, 0, 2)


#: a sphere wrap whose straight leg passes within ``SPHERE_EASE`` times the radius of the
#: centre wraps a sphere shrunk in proportion to that distance (radius ``d / SPHERE_EASE``
#: for a leg at distance ``d``), down to the straight leg through the centre.  The shortest
#: way round flips to the opposite side where the leg crosses the centre (the belly then
#: jumps by up to the diameter in a frame, the length staying continuous); shrunk, the path
#: passes through the sphere there instead, continuously: a leg moving ``x`` per frame past
#: the centre moves its arc by about ``x / SPHERE_EASE``.  Measured on the humeral head
#: (27 mm): legs move at most 3.3 mm per frame within 6 mm of its centre on the shared takes.
SPHERE_EASE = 0.5


def wrap_sphere(p: np.ndarray, q: np.ndarray, centre: np.ndarray, radius: np.ndarray | float,
                n: int = 9, *, lazy: bool = False, ease: float | None = None,
                out: np.ndarray | None = None) -> np.ndarray | None:
    """The shortest path from ``p`` to ``q`` [F, 3] around a sphere (``centre`` [F, 3],
    ``radius`` metres, scalar or [F]; eased where the leg passes near the centre, see
    ``ease``): ``[F, n, 3]`` points between p and q.

    The path lies in the plane through the centre, p and q: tangent line, great-circle arc
    (as a circumscribed polygon, see the module docstring), tangent line.  If an end lies
    inside the sphere, the sphere shrinks to pass through it (so the length stays
    continuous; this happens when a subject's scapula is scaled much smaller than its
    humerus).  ``ease`` (a fraction of the radius; ``None`` = :data:`SPHERE_EASE` as it is
    at the call; 0 = none):
    a straight leg passing within ``ease`` times the radius of the centre wraps a sphere of
    radius (its distance from the centre) / ``ease`` instead, so the path does not flip to
    the opposite side in one frame where the leg crosses the centre (it passes through the
    sphere there).  ``lazy=True``: return ``None`` when the leg wraps in no frame (no points
    needed between p and q).  ``out``: an ``[n, F, 3]`` buffer (sample-major, e.g. rows of a
    point-major path buffer) to write the points into and return instead (untouched when
    ``lazy`` and the leg wraps in no frame).
    """
    if ease is None:
        ease = SPHERE_EASE
    if not 0.0 <= ease < 1.0:
        raise ValueError(f"ease must lie in [0, 1), got {ease}")
    given = out is not None
    r = np.broadcast_to(np.asarray(radius, dtype=float), p.shape[:1])
    rp, rq = p - centre, q - centre
    dp = _norm(rp)
    dq = _norm(rq)
    r = np.minimum(r, np.minimum(dp, dq))      # an end inside: shrink to pass through it
    # quick rejection: the straight leg stays clear of the sphere in every frame.  First a
    # cheap bound: every point x of the leg has |x - p| + |x - q| = |q - p|, so its distance
    # from the centre is at least (dp + dq - |q - p|) / 2; legs whose bound clears r by a
    # margin far above rounding (1e-9 r + 1e-12 m) cannot pass the exact test below.
    d = q - p
    bound = dp + dq
    bound -= _norm(d)
    maybe = np.flatnonzero(bound < 2.0 * (1.0 + 1e-9) * r + 2e-12)
    if len(maybe) > 0.75 * len(bound):          # the bound rejects too few to gather
        maybe = np.arange(len(bound))
        rp_m, d_m, r_m = rp, d, r
    else:
        rp_m, d_m, r_m = rp[maybe], d[maybe], r[maybe]
    t = np.negative(dot(rp_m, d_m))             # in place from here: fewer temporaries
    t /= np.maximum(dot(d_m, d_m), _EPS)
    np.clip(t, 0.0, 1.0, out=t)
    near = d_m * t[:, None]
    near += rp_m
    hit = np.flatnonzero(dot(near, near) < r_m * r_m)
    cand = maybe[hit]
    if len(cand) == 0:
        return None if lazy else _result(_straight_block(p, q, n, out), given)
    rp, rq, dp, dq, r = rp[cand], rq[cand], dp[cand], dq[cand], r[cand]
    # the leg passing near the centre: the sphere shrinks with the leg's distance from it
    # (to nothing on the centre, where the shortest way flips sides), see SPHERE_EASE
    if ease > 0:
        r = np.minimum(r, _norm(near[hit]) / ease)
    e1 = rp / np.maximum(dp, _EPS)[:, None]
    perp = rq - dot(rq, e1)[:, None] * e1
    pn = _norm(perp)
    e2 = perp / np.maximum(pn, _EPS)[:, None]
    bad = np.flatnonzero(pn <= 1e-12)
    if len(bad):        # q on the line through p and the centre: any perpendicular will do
        alt = np.cross(e1[bad], np.array([0.0, 0.0, 1.0]))
        alt2 = np.cross(e1[bad], np.array([1.0, 0.0, 0.0]))
        alt = np.where((np.linalg.norm(alt, axis=-1) > 1e-6)[:, None], alt, alt2)
        e2[bad] = unit(alt)
    theta_q = np.arctan2(pn, dot(rq, e1))
    ap = np.arccos(np.clip(r / np.maximum(dp, _EPS), -1.0, 1.0))
    aq = np.arccos(np.clip(r / np.maximum(dq, _EPS), -1.0, 1.0))
    phi = np.maximum(theta_q - ap - aq, 0.0)
    out = _straight_block(p, q, n, out)                   # [n, F, 3]
    # a candidate whose arc is empty (phi = 0) lies on the straight line anyway
    wrap = np.flatnonzero(phi > 0)
    if len(wrap):
        rows = cand[wrap]
        phi, ap, r, e1, e2 = phi[wrap], ap[wrap], r[wrap], e1[wrap], e2[wrap]
        _, _, arc = _arc(phi, n, np.cos(ap), np.sin(ap))
        blk = np.empty((n, len(rows), 3))                 # c + a e1 + b e2 per sample
        c_rows = centre[rows]
        for k, (ck, sk, rad) in enumerate(arc):
            rr = r * rad
            np.multiply((rr * ck)[:, None], e1, out=blk[k])
            blk[k] += c_rows
            blk[k] += (rr * sk)[:, None] * e2
        out[:, rows] = blk
    return _result(out, given)


def wrap_cylinder(p: np.ndarray, q: np.ndarray, centre: np.ndarray, ex: np.ndarray,
                  ey: np.ndarray, ez: np.ndarray, radius: np.ndarray | float,
                  direction: int = 0, n: int = 9, *, lazy: bool = False,
                  quadrant: tuple[int, int] | None = None,
                  length_m: float = np.inf, ease: bool = True,
                  out: np.ndarray | None = None) -> np.ndarray | None:
    """The path from ``p`` to ``q`` [F, 3] around an infinite cylinder whose axis runs along
    ``ez`` through ``centre`` (``ex``, ``ey``, ``ez`` [F, 3] unit local axes in world,
    ``radius`` metres): ``[F, n, 3]`` points between p and q.

    In the cylinder's x-y plane the path is tangent line, arc, tangent line; along the axis
    it rises linearly with the in-plane length (a helix on the surface: the geodesic).
    ``direction`` +1 forces the way round counter-clockwise from ex towards ey, -1 clockwise,
    0 takes the shorter way.  The path wraps only when the straight leg would cut the
    cylinder (seen along the axis); if an end lies inside the cylinder, the radius shrinks
    to pass through it (continuous length).  ``lazy=True``: return ``None`` when the leg
    wraps in no frame.

    ``quadrant`` ``(axis, sign)`` (instead of ``direction``) follows OpenSim's constrained
    WrapCylinder: the path keeps to the half of the cylinder where local coordinate
    ``axis`` (0 = x, 1 = y) has sign ``sign``.  Seen along the axis it wraps when the
    straight leg cuts the circle, or when the ends lie on opposite sides of that plane and
    the leg passes the circle on the wrong half, or when neither end lies on the right
    half; the way round is the one whose tangent points lie on the right half (OpenSim's
    choice among the four tangent points), the arc possibly longer than half a turn.
    ``length_m``: the cylinder's length; as in OpenSim no wrap when both tangent points lie
    beyond its ends.

    OpenSim's quadrant rule is a set of sign decisions (which half each end, the straight
    leg's nearest point and each of the four tangent points lie on; whether the leg cuts the
    circle); where one flips, the chosen path can switch between the shortest way and a
    wrap round the far side (up to a full turn), and the length jumps.  ``ease=True`` (the
    default) keeps the rule's path wherever it is the unconstrained shortest (see
    ``direction=0``) or every decision is clear by a distance (m: in-plane coordinates, or
    the radius times the sines of the tangent angles) of at least its excess length over
    the shortest divided by :data:`EASE_SLOPE`, and nearer a flip blends it point by point
    towards the shortest path, reaching it at the flip: the length is then continuous in
    the ends, though steep in places (see :func:`_ease_rows`).  ``ease=False``: OpenSim's
    rule as is.

    ``out``: an ``[n, F, 3]`` buffer (sample-major) to write the points into and return
    instead (untouched when ``lazy`` and the leg wraps in no frame).
    """
    given = out is not None
    r = np.broadcast_to(np.asarray(radius, dtype=float), p.shape[:1])
    rp, rq = p - centre, q - centre
    px, py, hp = (dot(rp, e) for e in (ex, ey, ez))
    qx, qy, hq = (dot(rq, e) for e in (ex, ey, ez))
    dp, dq = np.sqrt(px * px + py * py), np.sqrt(qx * qx + qy * qy)
    r = np.minimum(r, np.minimum(dp, dq))      # an end inside: shrink to pass through it
    tp_ang, tq_ang = np.arctan2(py, px), np.arctan2(qy, qx)
    ap = np.arccos(np.clip(r / np.maximum(dp, _EPS), -1.0, 1.0))
    aq = np.arccos(np.clip(r / np.maximum(dq, _EPS), -1.0, 1.0))
    easing = None
    if quadrant is not None:
        s, wrapped, margin = _quadrant_side(px, py, qx, qy, tp_ang, tq_ang, ap, aq, r,
                                            quadrant, margins=True)
        delta = np.mod(s * (tq_ang - tp_ang), 2 * np.pi)
        raw = delta - ap - aq
        phi = np.mod(raw, 2 * np.pi)
        if ease:
            easing = _ease_rows(px, py, qx, qy, wrapped, s, raw, tp_ang, tq_ang, ap, aq, dp,
                                dq, r, margin)
    else:
        if direction == 0:
            ccw = np.mod(tq_ang - tp_ang, 2 * np.pi)
            s = np.where(ccw <= np.pi, 1.0, -1.0)
        else:
            s = np.full(p.shape[0], float(np.sign(direction)))
        delta = np.mod(s * (tq_ang - tp_ang), 2 * np.pi)
        phi = delta - ap - aq
        short_side = delta <= np.pi
        wrapped = np.where(short_side, phi > 0, (2 * np.pi - delta) > ap + aq)
    w = np.flatnonzero(wrapped)
    if len(w) and np.isfinite(length_m):      # both tangent points beyond the ends: no wrap
        pw, rw = np.maximum(phi[w], 0.0), r[w]
        tl_p = np.sqrt(np.maximum(dp[w] ** 2 - rw ** 2, 0.0))
        tl_q = np.sqrt(np.maximum(dq[w] ** 2 - rw ** 2, 0.0))
        total = np.maximum(tl_p + rw * pw + tl_q, _EPS)
        h1 = hp[w] + (hq - hp)[w] * tl_p / total
        h2 = hp[w] + (hq - hp)[w] * (tl_p + rw * pw) / total
        half = 0.5 * length_m
        w = w[(np.abs(h1) <= half) | (np.abs(h2) <= half)]
    if easing is not None and len(easing[0]) and len(w):
        return _eased(p, q, centre, ex, ey, ez, radius, n, quadrant, length_m, out, easing)
    if len(w) == 0:
        return None if lazy else _result(_straight_block(p, q, n, out), given)
    every = len(w) == len(p)
    if every:                           # every frame wraps: views, not gathered copies
        w = slice(None)
    phi, r, s, ap = np.maximum(phi[w], 0.0), r[w], s[w], ap[w]
    tl_p = np.sqrt(np.maximum(dp[w] ** 2 - r ** 2, 0.0))
    tl_q = np.sqrt(np.maximum(dq[w] ** 2 - r ** 2, 0.0))
    # the first tangent point's angle tp + s ap from the in-plane coordinates, without
    # trigonometry: cos tp = px / dp, sin tp = py / dp, cos ap = r / dp, sin ap = tl_p / dp
    px_w, py_w = px[w], py[w]
    inv = 1.0 / np.maximum(px_w * px_w + py_w * py_w, _EPS * _EPS)
    s_tl = s * tl_p
    cos0 = (px_w * r - py_w * s_tl) * inv
    sin0 = (py_w * r + px_w * s_tl) * inv
    j, tan_half, arc = _arc(phi, n, cos0, sin0, s)
    total = np.maximum(tl_p + r * (j[-1] * tan_half) + tl_q, _EPS)
    hp_w, dh = hp[w], (hq - hp)[w]
    ex_w, ey_w, ez_w, c_w = ex[w], ey[w], ez[w], centre[w]
    # [n, W, 3], sample-major, summed in the order c + a ex + b ey + h ez (every frame
    # wrapping: straight into the result)
    blk = out if every and given else np.empty((n, len(phi), 3))
    tmp = np.empty((len(phi), 3))
    r_tan = r * tan_half
    for k, (ck, sk, rad) in enumerate(arc):            # over the samples, not frames
        rr = r * rad
        h = r_tan * j[k]
        h += tl_p
        h /= total
        h *= dh
        h += hp_w
        o = blk[k]
        np.multiply((rr * ck)[:, None], ex_w, out=o)
        o += c_w
        np.multiply((rr * sk)[:, None], ey_w, out=tmp)
        o += tmp
        np.multiply(h[:, None], ez_w, out=tmp)
        o += tmp
    if every:                           # no straight samples to keep
        return _result(blk, given)
    out = _straight_block(p, q, n, out)                   # [n, F, 3]; w rows replaced
    out[:, w] = blk
    return _result(out, given)


def _quadrant_side(px: np.ndarray, py: np.ndarray, qx: np.ndarray, qy: np.ndarray,
                   tp_ang: np.ndarray, tq_ang: np.ndarray, ap: np.ndarray, aq: np.ndarray,
                   r: np.ndarray, quadrant: tuple[int, int], margins: bool = False
                   ) -> tuple[np.ndarray, ...]:
    """For a quadrant-constrained cylinder wrap (see :func:`wrap_cylinder`), seen along the
    axis: the way round ``s`` [F] (+1 counter-clockwise) and whether the leg wraps [F];
    ``margins=True`` adds how clear the result is [F] (dimensionless, 0 wherever the way
    round or whether the leg wraps flips, continuous in the ends): the rule's decisions as
    signed distances from their flips (the ends', the nearest point's and the cut's in
    units of ``r``; the four tangent points' cos or sin; the tie's arc difference in
    radians) combined as the rule combines them (and = min, or = max)."""
    axis, sign = quadrant
    pa, qa = (px, qx) if axis == 0 else (py, qy)
    dx, dy = qx - px, qy - py
    t = -(px * dx + py * dy) / np.maximum(dx * dx + dy * dy, _EPS)
    nx, ny = px + t * dx, py + t * dy
    cuts = (nx * nx + ny * ny < r * r) & (t > 0.0) & (t < 1.0)
    near_a = nx if axis == 0 else ny
    def on_side(x: np.ndarray) -> np.ndarray:          # DSIGN(x) == sign, no float temporary
        return x >= 0.0 if sign > 0 else ~(x >= 0.0)

    p_on, q_on = on_side(pa), on_side(qa)
    wrong_half = (p_on != q_on) & ~on_side(near_a)
    wrapped = cuts | wrong_half
    wrapped |= ~(p_on | q_on)                          # neither end on the right half
    trig = np.cos if axis == 0 else np.sin

    def on(angle: np.ndarray) -> np.ndarray:
        return on_side(trig(angle))

    a1, b1 = on(tp_ang + ap), on(tp_ang - ap)          # P's ccw / cw tangent point
    a2, b2 = on(tq_ang + aq), on(tq_ang - aq)          # Q's cw / ccw tangent point
    ccw = np.where(a1 & b1, ~a2, a1 | (~b1 & ~a2 & b2))
    tie = np.flatnonzero(~(a1 | b1 | a2 | b2))         # no tangent point on the right half
    if len(tie):
        ta, tb = tp_ang[tie], tq_ang[tie]
        alpha = np.abs(np.angle(np.exp(1j * ((tb - aq[tie]) - (ta + ap[tie])))))
        beta = np.abs(np.angle(np.exp(1j * ((tb + aq[tie]) - (ta - ap[tie])))))
        ccw[tie] = alpha > beta
    if not margins:
        return np.where(ccw, 1.0, -1.0), wrapped
    # how clear the result is: every sign decision as a signed distance from its flip (in
    # units of r, > 0 = true), combined as the decisions are (and = min, or = max, not =
    # minus; an if-then-else also keeps its value while both branches agree), so the
    # result's margin is continuous in the ends and 0 wherever the way round or whether
    # the leg wraps flips
    inv_r = 1.0 / np.maximum(r, _EPS)
    sg = 1.0 if sign > 0 else -1.0
    rho_p, rho_q, rho_n = sg * pa * inv_r, sg * qa * inv_r, sg * near_a * inv_r
    tc = np.clip(t, 0.0, 1.0)                          # the segment's point nearest the axis
    sx, sy = px + tc * dx, py + tc * dy
    rho_cut = (r - np.sqrt(sx * sx + sy * sy)) * inv_r
    rho_xor = np.maximum(np.minimum(rho_p, -rho_q), np.minimum(-rho_p, rho_q))
    rho_wrapped = np.maximum(rho_cut, np.maximum(np.minimum(rho_xor, -rho_n),
                                                 np.minimum(-rho_p, -rho_q)))
    # a tangent point's coordinate (r trig), scaled by sin^2 of its tangent angle (the
    # tangent length over the distance, squared): the tangent point turns as 1 / tangent
    # length as its end moves, the scaled margin at a bounded rate
    wp, wq = np.sin(ap) ** 2, np.sin(aq) ** 2
    ra1, rb1 = sg * trig(tp_ang + ap) * wp, sg * trig(tp_ang - ap) * wp
    ra2, rb2 = sg * trig(tq_ang + aq) * wq, sg * trig(tq_ang - aq) * wq

    def ite(c: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.maximum(np.maximum(np.minimum(c, x), np.minimum(-c, y)), np.minimum(x, y))

    rest = np.maximum(ra1, np.minimum(-rb1, np.minimum(-ra2, rb2)))
    rho_ccw = ite(np.minimum(ra1, rb1), -ra2, rest)
    any_on = np.maximum(np.maximum(ra1, rb1), np.maximum(ra2, rb2))
    alpha = np.abs(np.angle(np.exp(1j * ((tq_ang - aq) - (tp_ang + ap)))))
    beta = np.abs(np.angle(np.exp(1j * ((tq_ang + aq) - (tp_ang - ap)))))
    rho_ccw = ite(any_on, rho_ccw, alpha - beta)
    m = np.abs(rho_wrapped)
    np.minimum(m, np.where(wrapped, np.abs(rho_ccw), np.inf), out=m)
    return np.where(ccw, 1.0, -1.0), wrapped, m


#: how steeply (length per distance) a constrained wrap that is longer than the shortest
#: path by an excess E (m, in the plane) is blended in: fully kept where every decision of
#: the rule is clear by E / EASE_SLOPE (m; see :func:`_quadrant_side`).  6 keeps OpenSim's
#: long way round in test_leg_muscles' closed-form case (margin 0.645 r, excess 2.67 r)
EASE_SLOPE = 6.0


def _ease_rows(px: np.ndarray, py: np.ndarray, qx: np.ndarray, qy: np.ndarray,
               wrapped: np.ndarray, s: np.ndarray, raw: np.ndarray, tp_ang: np.ndarray,
               tq_ang: np.ndarray, ap: np.ndarray, aq: np.ndarray, dp: np.ndarray,
               dq: np.ndarray, r: np.ndarray, margin: np.ndarray
               ) -> tuple[np.ndarray, ...]:
    """Frames [R] where a quadrant-constrained wrap is blended towards the shortest path,
    the weight [R] in [0, 1) of the constrained path there, the fraction [R] of the way
    from p to q of the straight leg's point nearest the axis (seen along it) and whether
    the shortest path wraps [R].

    The constrained path is kept (weight 1) where it is the shortest path (both straight, or
    both wrapped the same way round), and where every decision of the rule is clear by a
    distance ``c`` (m: ``margin`` from :func:`_quadrant_side` times ``r``, and the arc
    angle ``raw`` = delta - ap - aq, which the rule reads modulo a full turn, times ``r``)
    of at least its in-plane excess length ``E`` over the shortest path divided by
    ``EASE_SLOPE``.  Below, the weight is smoothstep(EASE_SLOPE c / E): 0 at every flip of
    the rule, where the result is the shortest path (continuous).  The slope is not
    bounded: the blended polyline's length moves with the distance between the two paths'
    samples, which can far exceed E (measured in tests/test_quadrant_ease.py: up to 805
    times the end's step where the two ways round are of similar length).  Wrapping far
    beyond anatomy (an excess of many radii) yields the shortest path; wraps whose
    decisions are clear keep OpenSim's rule exactly."""
    ccw = np.mod(tq_ang - tp_ang, 2 * np.pi)
    s0 = np.where(ccw <= np.pi, 1.0, -1.0)
    phi0 = np.mod(s0 * (tq_ang - tp_ang), 2 * np.pi) - ap - aq
    short_wraps = phi0 > 0
    far = wrapped & ~(short_wraps & (s == s0))
    rows = np.flatnonzero(far)
    if len(rows) == 0:
        return rows, np.empty(0)
    rr = r[rows]
    tl = np.sqrt(np.maximum(dp[rows] ** 2 - rr ** 2, 0.0))
    tl += np.sqrt(np.maximum(dq[rows] ** 2 - rr ** 2, 0.0))
    chord = np.hypot((qx - px)[rows], (qy - py)[rows])
    short = np.where(short_wraps[rows], tl + rr * np.maximum(phi0[rows], 0.0), chord)
    excess = tl + rr * np.mod(raw[rows], 2 * np.pi) - short
    clear = np.minimum(margin[rows], np.abs(raw[rows]))
    clear *= EASE_SLOPE * rr
    m = np.divide(clear, excess, out=np.ones_like(clear), where=excess > 0)
    np.clip(m, 0.0, 1.0, out=m)
    wt = m * m * (3.0 - 2.0 * m)
    keep = wt < 1.0
    rows = rows[keep]
    dx, dy = (qx - px)[rows], (qy - py)[rows]
    t = -(px[rows] * dx + py[rows] * dy) / np.maximum(dx * dx + dy * dy, _EPS)
    return rows, wt[keep], np.clip(t, 0.0, 1.0), short_wraps[rows]


def _eased(p: np.ndarray, q: np.ndarray, centre: np.ndarray, ex: np.ndarray, ey: np.ndarray,
           ez: np.ndarray, radius: np.ndarray | float, n: int, quadrant: tuple[int, int],
           length_m: float, out: np.ndarray | None,
           easing: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """:func:`wrap_cylinder`'s constrained path with the frames of ``easing`` (from
    :func:`_ease_rows`) blended point by point towards the shortest path."""
    rows, wt, t_near, short_wraps = easing
    got = wrap_cylinder(p, q, centre, ex, ey, ez, radius, 0, n, quadrant=quadrant,
                        length_m=length_m, ease=False, out=out)
    r = np.broadcast_to(np.asarray(radius, dtype=float), p.shape[:1])[rows]
    pr, qr = p[rows], q[rows]
    # the shortest path (of an infinite cylinder: no switch at the ends) with its samples
    # where they gather as its arc shrinks to nothing: a straight leg's samples all at its
    # point nearest the axis, so the samples move continuously when it starts to wrap
    short = np.empty((n, len(rows), 3))
    short[:] = pr + t_near[:, None] * (qr - pr)
    k = np.flatnonzero(short_wraps)
    if len(k):
        short[:, k] = wrap_cylinder(pr[k], qr[k], centre[rows][k], ex[rows][k], ey[rows][k],
                                    ez[rows][k], r[k], 0, n).transpose(1, 0, 2)
    blk = got if out is not None else got.transpose(1, 0, 2)           # [n, F, 3] view
    mix = blk[:, rows]
    mix -= short
    mix *= wt[:, None]
    mix += short
    blk[:, rows] = mix
    return got


def push_out_of_ellipsoid(x: np.ndarray, centre: np.ndarray, axes: np.ndarray,
                          radii: np.ndarray) -> np.ndarray:
    """Points ``x`` [..., F, P, 3] moved radially (in the ellipsoid's normalised coordinates)
    onto the surface of an ellipsoid when they lie inside it; points outside stay.

    ``centre`` [F, 3]; ``axes`` [F, 3, 3] columns = unit local axes in world; ``radii`` [F, 3]
    semi-axes in metres (leading axes of ``x`` before F broadcast over them)."""
    d = x - centre[:, None, :]
    loc = np.einsum("...fpi,fij->...fpj", d, axes, optimize=True) / radii[:, None, :]
    rho = np.sqrt(np.einsum("...i,...i->...", loc, loc))[..., None]
    inside = np.nonzero(rho[..., 0] < 1.0)
    if len(inside[0]) == 0:
        return x
    # only the points inside move (the others are returned as given, not round-tripped
    # through the ellipsoid's frame)
    fr = inside[-2]                                           # frame of each inside point
    on = loc[inside] / np.maximum(rho[inside], _EPS) * radii[fr]        # [M, 3]
    out = x.copy()
    out[inside] = centre[fr] + np.einsum("mij,mj->mi", axes[fr], on)
    return out


def path_lengths(path: np.ndarray) -> np.ndarray:
    """``[P, N]`` arc length from the first point of each of N polylines given point-major,
    ``path`` [P, N, 3] (one contiguous pass per point: the layout the muscle paths are
    built in)."""
    p_n, n_b = path.shape[:2]
    cum = np.empty((p_n, n_b))
    if p_n * n_b == 0:
        return cum
    cum[0] = 0.0
    d = np.empty((n_b, 3))
    for j in range(1, p_n):                      # over the points of a path, not frames
        np.subtract(path[j], path[j - 1], out=d)
        seg = cum[j]
        dot(d, d, out=seg)
        np.sqrt(seg, out=seg)
        seg += cum[j - 1]
    return cum


def cumulative_length(path: np.ndarray) -> np.ndarray:
    """``[F, P]`` arc length from the first point of each polyline ``path`` [F, P, 3]
    (:func:`path_lengths` of the point-major view)."""
    return path_lengths(path.transpose(1, 0, 2)).T


def points_along(path: np.ndarray, cum: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s`` [m, N] (metres from the start) on N polylines given
    point-major, ``path`` [P, N, 3] with cumulative lengths ``cum`` [P, N]
    (:func:`path_lengths`): ``[m, N, 3]`` (clamped to the ends)."""
    p_n, n_b = cum.shape
    base = np.zeros(s.shape, dtype=np.intp)      # segment holding each s: 0 .. P - 2
    for j in range(1, p_n - 1):
        base += cum[j] <= s
    base *= n_b
    base += np.arange(n_b)                       # flat index of the segment's first point
    flat_c = cum.reshape(-1)
    c0 = np.take(flat_c, base)
    base += n_b
    c1 = np.take(flat_c, base)
    c1 -= c0
    np.maximum(c1, _EPS, out=c1)
    t = s - c0
    t /= c1
    np.clip(t, 0.0, 1.0, out=t)
    rows = path.reshape(-1, 3)
    out = np.take(rows, base, axis=0)                     # [m, N, 3]
    base -= n_b
    a0 = np.take(rows, base, axis=0)
    out -= a0
    out *= t[..., None]
    out += a0
    return out


def points_at(path: np.ndarray, cum: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s`` [F, n] (metres from the start) on polylines ``path``
    [F, P, 3] with cumulative lengths ``cum`` [F, P]: ``[F, n, 3]`` (clamped to the ends;
    :func:`points_along` of the point-major views)."""
    return points_along(path.transpose(1, 0, 2), cum.T, s.T).transpose(1, 0, 2)


def sub_polyline(path: np.ndarray, cum: np.ndarray, s0: np.ndarray, s1: np.ndarray,
                 n: int) -> np.ndarray:
    """The part of each polyline between arc lengths ``s0`` and ``s1`` [F], resampled at ``n``
    evenly spaced arc lengths (ends included): ``[F, n, 3]``."""
    t = np.linspace(0.0, 1.0, n)
    s = s0[:, None] + (s1 - s0)[:, None] * t[None, :]
    return points_at(path, cum, s)
