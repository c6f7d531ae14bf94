"""Quality "high"'s contact at bending joints, after implicit skinning (Vaillant et al.
2013): per-part fields of the bind skin, composed, and the skin kept out of the
composition.

Per contact joint (:data:`CONTACT_JOINTS`: elbow and knee, each side; centre ``c`` the
start of the child bone) the two sides are the parent part ``A`` (the upper arm, the
thigh) and the child part ``B`` (the forearm, the calf).  Each part has a field of its
bind skin in its bone's bind frame: ``d_P(q) = max(rho - R_P(t, theta), caps)`` with
``t`` along the bone, ``theta`` round it, ``rho`` the distance from its axis, ``R_P`` a
height field of the part's bind skin (bins of :data:`BIN_M` by :data:`N_THETA`,
splatted bilinearly, holes filled, smoothed) and the caps planes through ``c`` square to
the bone (``A`` ends there, ``B`` starts there): about a signed distance in metres,
negative inside.  A posed point is taken into each part's bind frame by the inverse of
that bone's skinning matrix, so the fields move rigidly with the bones.

The composition is a smooth union ``f = smin(d_A, d_B; k)`` (polynomial smooth minimum,
fillet width ``k`` :data:`FILLET_M`).  Each vertex compares it with its own part's
field ``f_own = s_A d_A + s_B d_B`` (its weight shares on the two sides): it must keep
``f >= f_own(x_in) - (f_own - f)_bind`` (``x_in`` where it came in, the second term its
bind excess, so the bind pose moves nothing) and is moved along ``grad f`` by Newton
steps where it does not.  So only the composition moves the skin: the bulge and the
thinning of the muscle correction, which are the vertex's own part's, stay; but a vertex
already inside its own part's field is held at that depth, so the pocket where the
crease's two sides pass through each other is narrowed, not removed.  The step fades in
with the bend over bind (:data:`GATE_DEG`; the sample's bind has its elbows bent 47
degrees).  Then a few damped Jacobi steps relax the moved skin (weighted by how far it
moved, spread over two rings) tangentially (the normal component of the step to the
one-ring mean removed), each followed by the contact again, so the skin it crowded
spreads and its triangles do not fold.

Tried and left out (more new sharp edges at the test poses): the same union with the
skin pushed to its iso-surface (``f >= 0``) near the other part, a hard contact (each
vertex kept on its side of ``d_A = d_B``, the pocket collapsed to a sheet, whose apex
then folds sharply), and any of these after the last volume steps.

The size of each push is continuous in the pose (max, smooth minimum, smoothstep fades);
its direction switches where a cap takes over from a part's side (the sample's largest
second difference in quality "high" went from 1.15x to 1.45x plain LBS's; blending the
two gradients over 10 mm of their difference gave 1.49x).  Vectorised
over vertices and frames (loops over the contact joints, the two parts, the four bins of
a splat and the Newton and relaxation steps)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kinematics.poses import Poses

#: child bone (no side letter) whose start is the contact joint's centre ->
#: (the parent part's field length before the centre, the child's after it,
#:  the bind distance from the centre within which the skin takes part), m
CONTACT_JOINTS = {"radius": (0.22, 0.20, 0.15), "tibia": (0.28, 0.25, 0.20)}
#: bins of the height fields along the bone (m) and round it
BIN_M = 0.015
N_THETA = 24
#: smoothing passes of the height fields
FIELD_PASSES = 2
#: width of the smooth union's fillet, m
FILLET_M = 0.03
#: Newton steps onto the iso-surface, tangential relaxation steps and their damping,
#: rings of the relaxation round the moved skin
NEWTON = 2
#: bend over bind (degrees) where the contact starts and where it acts fully
GATE_DEG = (10.0, 40.0)
#: displacement (mm) by the contact at which a vertex relaxes fully
RELAX_MM = 2.0
CONTACT_RELAX = 8
CONTACT_MU = 0.5


@dataclass(frozen=True)
class _Part:
    bone: int             # binding joint index (its skinning matrix)
    origin: np.ndarray    # [3] bind: t = 0 (the joint centre)
    frame: np.ndarray     # [3, 3] rows: the bone axis (away from the centre), u, w
    t_max: float          # the field's length from the centre, m
    radius: np.ndarray    # [n_t, N_THETA] height field R (m), bin i at t = i * BIN_M


@dataclass(frozen=True)
class _Contact:
    parts: tuple          # (A, B) _Part
    verts: np.ndarray     # [U] the skin that takes part
    share: np.ndarray     # [U] its share on A of its weight on the two sides
    fade: np.ndarray      # [U] 1 near the centre, 0 at the reach (smooth)
    excess0: np.ndarray   # [U] f_own - f at bind, m
    bones: tuple = ()     # (parent, child) Poses indices
    bend0: float = 0.0    # bind angle between the two bones, degrees


def _smoothstep(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def _frame(axis: np.ndarray) -> np.ndarray:
    axis = axis / max(float(np.linalg.norm(axis)), 1e-12)
    u = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    return np.stack([axis, u, np.cross(axis, u)])


def _coords(part: _Part, q: np.ndarray):
    """``t`` (m), continuous bins along and round the axis, ``rho`` (m) and the unit
    radial direction of the bind-space points ``q [..., 3]``."""
    r = q - part.origin
    t = r @ part.frame[0]
    a, b = r @ part.frame[1], r @ part.frame[2]
    rho = np.sqrt(a * a + b * b)
    radial = (a[..., None] * part.frame[1] + b[..., None] * part.frame[2]) / np.maximum(
        rho, 1e-9)[..., None]
    fth = (np.arctan2(b, a) / (2.0 * np.pi)) % 1.0 * N_THETA
    return t, t / BIN_M, fth, rho, radial


def _height_field(part: _Part, q: np.ndarray, w: np.ndarray, n_t: int) -> np.ndarray:
    """``[n_t, N_THETA]`` the weighted mean radius of the bind points ``q [U, 3]``
    (weights ``w``), bilinearly splatted, holes filled from their neighbours, smoothed."""
    _, ft, fth, rho, _ = _coords(part, q)
    num = np.zeros(n_t * N_THETA)
    den = np.zeros(n_t * N_THETA)
    i0, k0 = np.floor(ft).astype(np.int64), np.floor(fth).astype(np.int64)
    for di, wi in ((0, 1.0 - (ft - i0)), (1, ft - i0)):
        for dk, wk in ((0, 1.0 - (fth - k0)), (1, fth - k0)):
            i = i0 + di
            ok = (i >= 0) & (i < n_t)
            idx = np.clip(i, 0, n_t - 1) * N_THETA + (k0 + dk) % N_THETA
            num += np.bincount(idx, wi * wk * w * ok * rho, n_t * N_THETA)
            den += np.bincount(idx, wi * wk * w * ok, n_t * N_THETA)
    num, den = num.reshape(n_t, N_THETA), den.reshape(n_t, N_THETA)
    filled = den > 1e-6
    r = np.where(filled, num / np.maximum(den, 1e-12), 0.0)
    for _ in range(4 * n_t):                   # fill holes from their filled neighbours
        if filled.all() or not filled.any():
            break
        rp, fp = np.pad(r, ((1, 1), (0, 0)), mode="edge"), np.pad(filled, ((1, 1), (0, 0)))
        nb = [np.roll(r, 1, 1), np.roll(r, -1, 1), rp[:-2], rp[2:]]
        ok = [np.roll(filled, 1, 1), np.roll(filled, -1, 1), fp[:-2], fp[2:]]
        cnt = sum(o.astype(float) for o in ok)
        mean = sum(v * o for v, o in zip(nb, ok, strict=True)) / np.maximum(cnt, 1.0)
        grow = ~filled & (cnt > 0)
        r = np.where(grow, mean, r)
        filled = filled | grow
    for _ in range(FIELD_PASSES):
        r = 0.5 * r + 0.25 * (np.roll(r, 1, axis=1) + np.roll(r, -1, axis=1))
        r[1:-1] = 0.5 * r[1:-1] + 0.25 * (r[:-2] + r[2:])
    return r


def _read(part: _Part, ft: np.ndarray, fth: np.ndarray) -> np.ndarray:
    """The height field read bilinearly (clamped along the axis)."""
    n_t = part.radius.shape[0]
    ft = np.clip(ft, 0.0, n_t - 1.000001)
    i0, k0 = np.floor(ft).astype(np.int64), np.floor(fth).astype(np.int64)
    flat = part.radius.reshape(-1)
    out = np.zeros(ft.shape)
    for di, wi in ((0, 1.0 - (ft - i0)), (1, ft - i0)):
        for dk, wk in ((0, 1.0 - (fth - k0)), (1, fth - k0)):
            out += wi * wk * flat[(i0 + di) * N_THETA + (k0 + dk) % N_THETA]
    return out


def _field(part: _Part, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The part's field (m, negative inside) at bind-space points ``q [..., 3]`` and its
    unit gradient (bind space): the radial term's, or a cap's where that is larger."""
    t, ft, fth, rho, radial = _coords(part, q)
    d_side = rho - _read(part, ft, fth)
    d_cap0, d_cap1 = -t, t - part.t_max
    d = np.maximum(d_side, np.maximum(d_cap0, d_cap1))
    grad = np.where((d_side >= d_cap0)[..., None] & (d_side >= d_cap1)[..., None], radial,
                    np.where((d_cap0 >= d_cap1)[..., None], -part.frame[0], part.frame[0]))
    return d, grad


def _setup(binding) -> list[_Contact]:
    """The contact joints of ``binding`` and their part fields (cached on its info
    dict)."""
    cached = binding.info.get("_contacts")
    if cached is not None:
        return cached
    from .measures import joint_segments
    bind = binding.bind_poses
    x = binding.bind_vertices_m
    w = binding.weights.astype(float)
    pj = binding.joint_index[binding.joints.astype(np.int64)]               # [V, 4]
    out = []
    for side in "lr":
        for bone, (len_a, len_b, reach) in CONTACT_JOINTS.items():
            name = side + bone
            if name not in bind.joint_names:
                continue
            j = bind.index(name)
            p = int(bind.parents[j])
            if p < 0 or p not in binding.joint_index or j not in binding.joint_index:
                continue
            below = joint_segments(bind.parents, j)
            below[p] = False
            share_a = (w * (pj == p)).sum(axis=1)
            share_b = (w * below[pj]).sum(axis=1)
            c = bind.starts[0, j]
            parts = []
            for bone_j, axis, length, share in (
                    (p, bind.starts[0, p] - c, len_a, share_a),
                    (j, bind.ends[0, j] - c, len_b, share_b)):
                n_t = int(np.ceil(length / BIN_M)) + 1
                part = _Part(int(np.flatnonzero(binding.joint_index == bone_j)[0]), c,
                             _frame(axis), length, np.zeros((n_t, N_THETA)))
                t = (x - c) @ part.frame[0]
                sel = np.flatnonzero((share > 0.5) & (t > -BIN_M) & (t < length + BIN_M))
                radius = _height_field(part, x[sel], _smoothstep((share[sel] - 0.5) / 0.4),
                                       n_t)
                parts.append(_Part(part.bone, c, part.frame, length, radius))
            d = np.linalg.norm(x - c, axis=1)
            verts = np.flatnonzero((d < reach) & (share_a + share_b > 0.5))
            if len(verts) == 0:
                continue
            tot = share_a[verts] + share_b[verts]
            s = share_a[verts] / tot
            fade = _smoothstep((reach - d[verts]) / (0.3 * reach)) * _smoothstep(
                (tot - 0.5) / 0.4)
            ct = _Contact(tuple(parts), verts, s, fade, np.zeros(len(verts)))
            f, _, own = _compose(ct, x[verts][None], None, bind_space=True)
            out.append(_Contact(ct.parts, verts, s, fade,
                                (own - f)[0], (p, j),
                                float(_bend(bind, p, j)[0])))
    binding.info["_contacts"] = out
    return out


def _bend(poses: Poses, p: int, j: int) -> np.ndarray:
    """``[F]`` the angle between bones ``p`` and ``j`` (degrees, 0 straight)."""
    a = poses.ends[:, p] - poses.starts[:, p]
    b = poses.ends[:, j] - poses.starts[:, j]
    cos = np.einsum("fi,fi->f", a, b) / np.maximum(
        np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _compose(ct: _Contact, xv: np.ndarray, mats: np.ndarray | None, bind_space: bool = False):
    """The composed field ``f`` ``[F, U]``, its gradient ``[F, U, 3]`` (world) and the
    vertices' own field at the points ``xv [F, U, 3]`` (world; bind space with
    ``bind_space``), ``mats [F, J, 3, 4]`` the skinning matrices."""
    ds, gs = [], []
    for part in ct.parts:
        if bind_space:
            d, g = _field(part, xv)
        else:
            m = mats[:, part.bone]                                          # [F, 3, 4]
            q = np.einsum("fvi,fij->fvj", xv - m[:, None, :, 3], m[:, :, :3])
            d, g = _field(part, q)
            g = np.einsum("fij,fvj->fvi", m[:, :, :3], g)
        ds.append(d)
        gs.append(g)
    d_a, d_b = ds
    k = FILLET_M
    h = np.clip(0.5 + 0.5 * (d_b - d_a) / k, 0.0, 1.0)           # 1: A's field alone
    f = d_b + (d_a - d_b) * h - k * h * (1.0 - h)
    grad = h[..., None] * gs[0] + (1.0 - h)[..., None] * gs[1]
    own = ct.share * d_a + (1.0 - ct.share) * d_b
    return f, grad, own


def _project(ct: _Contact, xv: np.ndarray, mats: np.ndarray, level: np.ndarray
             ) -> np.ndarray:
    """``xv [F, U, 3]`` moved by Newton steps along the composed field's gradient until
    ``f >= level`` (weighted by the fade)."""
    for _ in range(NEWTON):
        f, g, _ = _compose(ct, xv, mats)
        short = np.maximum(level - f, 0.0) * ct.fade
        gg = np.maximum(np.einsum("fvi,fvi->fv", g, g), 0.25)
        xv = xv + (short / gg)[..., None] * g
    return xv


def contact_correction(binding, poses: Poses, x: np.ndarray) -> np.ndarray:
    """``[F, V, 3]`` the skin ``x`` kept out of each contact joint's composed field and
    relaxed tangentially (module docstring).  Only the frames a joint bends in and its
    own vertices with their one ring are touched."""
    from .deform import vertex_normals
    from .fit import adjacency
    contacts = _setup(binding)
    if not contacts:
        return x
    poses = poses.in_metres()
    x = np.array(x, dtype=float)
    mats = binding.skinning_matrices(poses)                                 # [F, J, 3, 4]
    adj = adjacency(binding.faces, binding.n_vertices).tocsr()
    for ct in contacts:
        v = ct.verts
        gate = _smoothstep((_bend(poses, *ct.bones) - ct.bend0 - GATE_DEG[0])
                           / (GATE_DEG[1] - GATE_DEG[0]))                   # [F]
        fr = np.flatnonzero(gate > 0)
        if not len(fr):
            continue
        g = gate[fr][:, None, None]
        m = mats[fr]
        x_in = x[fr][:, v]                                                  # [f, U, 3]
        _, _, own = _compose(ct, x_in, m)
        level = own - ct.excess0
        xv = x_in + g * (_project(ct, x_in, m, level) - x_in)
        if CONTACT_RELAX:
            av = adj[v]
            ring = np.unique(np.concatenate([v, av.indices]))
            at = np.searchsorted(ring, v)
            a_ring = av[:, ring]
            wgt = _smoothstep(np.linalg.norm(xv - x_in, axis=-1) / RELAX_MM * 1000.0).T
            sub = av[:, v]
            for _ in range(2):
                wgt = np.maximum(wgt, sub @ wgt)                            # [U, f]
            mu = (CONTACT_MU * ct.fade[:, None] * wgt * gate[fr][None]).T[..., None]
            xs = x[fr]
            xs[:, v] = xv
            n = vertex_normals(binding, xs, only=v).astype(float)            # [f, U, 3]
            xr = np.ascontiguousarray(xs[:, ring].transpose(1, 0, 2))       # [R, f, 3]
            n_f = len(fr)
            for _ in range(CONTACT_RELAX):
                mean = (a_ring @ xr.reshape(len(ring), -1)).reshape(len(v), n_f, 3)
                cur = xr[at].transpose(1, 0, 2)                              # [f, U, 3]
                step = mean.transpose(1, 0, 2) - cur
                step -= np.einsum("fvi,fvi->fv", step, n)[..., None] * n
                pre = cur + mu * step
                xr[at] = (pre + g * (_project(ct, pre, m, level) - pre)).transpose(1, 0, 2)
            xv = xr[at].transpose(1, 0, 2)
        x[np.ix_(fr, v)] = xv
    return x
