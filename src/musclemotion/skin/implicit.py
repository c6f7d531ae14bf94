"""The joint correction.  Quality "fast" takes the closed-form volume steps below
(:func:`fast_volume_correction`: three region rounds along unit normals, one body step)
after an optional relaxation (:mod:`musclemotion.skin.crease`, off by default); quality
"high" takes these passes:

1. Relaxation (:func:`relax_to_rest_laplacians`).  Where the skin's weights blend
   (:func:`blend_mask`) its vertices take a few damped Jacobi steps towards the bind
   skin's Laplacian coordinates (``x - mean of the one ring``) turned by each vertex's
   blended bone rotation: the equation of Laplacian surface editing (Sorkine et al.
   2004) with the rotations taken from the skinning.  The creases that LBS and the
   muscle correction fold into a bending joint are its high frequencies and go; the low
   frequencies stay (the relaxation stops long before it converges).

2. Volume (after Rohmer, Hahmann, Cani 2009, "Exact volume preserving skinning with
   shape control", the closed-form step without their shape-control field): each limb
   joint region's volume, then the whole body's, brought back to bind.

3. Contact (:func:`musclemotion.skin.contact.contact_correction`, with :data:`CONTACT`):
   at the elbows and knees the skin is kept out of the smooth union of the two sides'
   bind-skin fields, after implicit skinning (Vaillant et al. 2013), and relaxed
   tangentially where it moved.

4. New creases (:func:`relax_new_creases`): the same relaxation again, weighted per
   frame by how far each edge's dihedral angle has grown over bind (the folds the
   volume step leaves, the candy wrapper of a twisted wrist), the elbows' and knees'
   turned-over faces smoothed out (:mod:`musclemotion.skin.untangle`), then a few more
   volume steps.

The contact does not remove the pocket where the crease's two sides pass through each
other (vertices already inside their own side's field are held at that depth).

Joint regions.  Per limb joint J (shoulder, elbow, wrist, hip, knee, ankle, each side; its
centre c = the start of its child bone) the region is the skin of the joint's two sides
(the parent bone, and the child bone with everything below it:
:func:`musclemotion.skin.measures.joint_segments`) within ``r_J`` (:data:`JOINTS`) of c at
bind; it moves with the falloff ``w = share (1 - (d / R_J)^2)^2`` (``d`` the bind distance
to c, ``share`` the vertex's weight on the two sides, ``R_J = r_J`` times
:data:`FALLOFF_SCALE`, 1 but at the knee and shoulder), so skin of another body part
that lies within ``r_J`` (the trunk's flank at the shoulder, the other thigh at the knee) neither
counts nor moves.  Per frame, the fan volume of the region's faces from c(t), ``V(t)``,
returns to its bind value ``V0`` by moving the region along the vertex normals by
``delta * w`` with ``delta = (V0 - V) / sum_v(w_v n_v . N_v / 3)`` (``N_v`` the
area-weighted normal: dV / d delta), ``|delta|`` at most :data:`MAX_DELTA_M`.  Quality
"high" moves along normals smoothed by :data:`NORMAL_PASSES` one-ring means: the raw
normals of a crease fold, and moving along them folds it further.

Whole body.  Then the closed skin's volume returns to bind the same way, moving only the
skin where bones blend (:func:`blend_mask`: 0 where one bone holds at least ``1 - BLEND``
of the weight, 1 where the weights blend, smoothstep, spread by :data:`MASK_PASSES`
one-ring maxima), where LBS makes and loses volume.  Quality "high" moves it along the
vertex's offsets from its bones blended by its weights (:func:`_radial`: a radial
scaling of the part, so the trunk takes more than a finger, with directions as smooth
as the weights); the plain variant along the normals in proportion to the distance from
the bone (:func:`_thickness`).

:data:`VOLUME_STEPS` rounds of both.  Vectorised over vertices and frames (the loops run
over the joints, the four influences, the relaxation steps and the volume steps)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kinematics.poses import Poses

#: child bone (without the side letter) whose start is the joint centre -> region radius m
JOINTS = {"humerus": 0.12, "radius": 0.10, "wrist": 0.06, "femur": 0.12, "tibia": 0.10,
          "foot": 0.08}
#: child bone -> radius of its region's falloff over ``r_J`` (default 1): the volume step
#: moves the skin within ``scale * r_J`` (its volume is still that of the faces within
#: ``r_J``).  The knee's region has 24 mm edges and its signed volume must come back
#: from -78% after the relaxation (LBS -43%): a bump of that size over 10 cm folded its
#: coarse skin (116 new sharp edges at 120 deg); spread over 16 cm, 47 (before
#: :func:`relax_new_creases`; region volume +7.1% of rest).  The shoulder's region is
#: taken at bind, arm in the A-pose; the arm hanging (the rest pose) and abducted brings
#: other armpit skin within ``r_J`` (measure 5's region at rest shares 136 of its 201
#: faces with the one at bind), and the relaxation takes that skin in (-34% of bind at
#: rest) where a 12 cm falloff does not reach: on the slimmer, closer bind (skin fit
#: CACHE_VERSION 12) the shoulder went +28.3% at 100 deg abduction (LBS +13.7%).
#: Spread over 19 cm as the knee's, -5.2% (+10.2/+2.2/0.0/-3.3/-4.5% at scale
#: 1.1/1.2/1.3/1.4/1.5), its new sharp edges 15 -> 14.  Widening every joint's falloff
#: (on the earlier bind) left the elbow's sharp edges as they were and moved its region
#: +8.4% off rest.
FALLOFF_SCALE = {"tibia": 1.6, "humerus": 1.6}
MAX_DELTA_M = 0.06
#: a vertex blends when no bone holds more than ``1 - BLEND`` of its weight
BLEND = 0.15
#: one-ring maxima that spread the blend mask
MASK_PASSES = 3
#: damped Jacobi steps of the relaxation towards the rest Laplacians, and their damping
RELAX_ITERS = 10
RELAX_MU = 0.8
#: the relaxation of new creases after the volume step: its damped Jacobi steps, the
#: dihedral excess over bind (degrees) where a crease starts and where it weighs fully,
#: and the volume steps after it
CREASE_ITERS = 10
CREASE_DEG = (5.0, 25.0)
CREASE_VOLUME_STEPS = 4
#: volume steps of quality "high" and the one-ring means that smooth their normals
VOLUME_STEPS = 6
NORMAL_PASSES = 8
#: largest scale of the radial body step per step (a fraction of the radial offsets)
MAX_BODY_SCALE = 0.5
#: the contact step at the elbows and knees (:mod:`musclemotion.skin.contact`)
CONTACT = True


@dataclass(frozen=True)
class _Region:
    joint: int            # Poses index of the child bone (its start is the centre)
    verts: np.ndarray     # [U] region vertices
    falloff: np.ndarray   # [U] w of each
    faces: np.ndarray     # [T_r] region faces (indices into the binding's faces)
    corner_w: np.ndarray  # [T_r] sum of the falloff over each region face's corners
    v0: float             # bind fan volume, m^3


def blend_mask(binding) -> np.ndarray:
    """``[V]`` in [0, 1]: where the skin's weights blend (module docstring)."""
    from .fit import adjacency
    wmax = binding.weights.astype(float).max(axis=1)
    s = np.clip((1.0 - wmax) / BLEND, 0.0, 1.0)
    m = s * s * (3.0 - 2.0 * s)
    a = adjacency(binding.faces, binding.n_vertices)
    for _ in range(MASK_PASSES):
        m = np.maximum(m, a @ m)
    return m


def _thickness(binding) -> np.ndarray:
    """``[V]`` each bind vertex's distance (m) to the bone segment of its largest weight
    over the largest such distance: the local radius of the body part, so a volume
    correction moves a thick trunk more than a thin finger (a radial scaling)."""
    bind = binding.bind_poses
    j = binding.joint_index[binding.joints[np.arange(binding.n_vertices),
                                           np.argmax(binding.weights, axis=1)]]
    a, b = bind.starts[0, j], bind.ends[0, j]
    x = binding.bind_vertices_m
    ab = b - a
    t = np.clip(np.einsum("vi,vi->v", x - a, ab) / np.maximum(
        np.einsum("vi,vi->v", ab, ab), 1e-12), 0.0, 1.0)
    d = np.linalg.norm(x - a - t[:, None] * ab, axis=1)
    return d / max(float(d.max()), 1e-9)


def _side_share(binding, side: np.ndarray) -> np.ndarray:
    """``[V]`` each vertex's weight on the Poses joints ``side [J_poses]`` (bool)."""
    on = side[binding.joint_index][binding.joints.astype(np.int64)]          # [V, 4]
    return (binding.weights.astype(float) * on).sum(axis=1)


def _setup(binding) -> tuple[list[_Region], np.ndarray]:
    """The joint regions and the whole-body mask (cached on the binding's info dict)."""
    cached = binding.info.get("_volume_regions")
    if cached is not None:
        return cached
    from .measures import fan_volume, joint_segments
    x = binding.bind_vertices_m
    f = binding.faces
    bind = binding.bind_poses
    regions = []
    for side in "lr":
        for bone, r in JOINTS.items():
            name = side + bone
            if name not in bind.joint_names:
                continue
            j = bind.index(name)
            c = bind.starts[0, j]
            share = _side_share(binding, joint_segments(bind.parents, j))
            d = np.linalg.norm(x - c, axis=1)
            reach = r * FALLOFF_SCALE.get(bone, 1.0)
            verts = np.flatnonzero((d < reach) & (share > 0.0))
            if np.count_nonzero((d < r) & (share > 0.0)) < 10:
                continue
            w = share[verts] * (1.0 - (d[verts] / reach) ** 2) ** 2
            own = (d < r) & (share >= 0.5)
            fsel = np.flatnonzero(own[f].all(axis=1))
            if len(fsel) == 0:
                continue
            wv = np.zeros(len(x))
            wv[verts] = w
            regions.append(_Region(j, verts, w, fsel, wv[f[fsel]].sum(axis=1),
                                   fan_volume(x, f, fsel, c)))
    out = (regions, blend_mask(binding) * _thickness(binding))
    binding.info["_volume_regions"] = out
    return out


def face_cross(x: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First corners ``[F, T, 3]`` and ``(p1 - p0) x (p2 - p0)`` ``[F, T, 3]`` of the faces
    of ``x [F, V, 3]`` (twice the area times the unit normal)."""
    p0, p1, p2 = (x[:, faces[:, k]] for k in range(3))
    u, v = p1 - p0, p2 - p0
    c = np.empty_like(u)
    c[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    c[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    c[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return p0, c


def _radial(binding, poses: Poses, x: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """``[F, U, 3]`` each vertex's (``verts [U]``) offset from its bones' segments,
    blended by its skinning weights (m): a radial direction about the limb that varies
    as smoothly as the weights, for the whole-body volume step."""
    j_all = binding.joint_index[binding.joints[verts].astype(np.int64)]        # [U, 4]
    w_all = binding.weights[verts].astype(float)
    xv = x[:, verts]
    out = np.zeros_like(xv)
    for k in range(j_all.shape[1]):                      # the four influences
        a, e = poses.starts[:, j_all[:, k]], poses.ends[:, j_all[:, k]]
        ab = e - a
        t = np.clip(np.einsum("fvi,fvi->fv", xv - a, ab)
                    / np.maximum(np.einsum("fvi,fvi->fv", ab, ab), 1e-12), 0.0, 1.0)
        out += w_all[:, k][None, :, None] * (xv - a - t[..., None] * ab)
    return out


def _cross_vmajor(xt: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First corners ``[T, F, 3]`` and ``(p1 - p0) x (p2 - p0)`` ``[T, F, 3]`` of the faces
    of ``xt [V, F, 3]`` (vertex-major: each gather takes whole rows of all frames)."""
    p0 = xt[faces[:, 0]]
    u = xt[faces[:, 1]] - p0
    v = xt[faces[:, 2]] - p0
    c = np.empty_like(u)
    c[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    c[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    c[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return p0, c


def volume_correction(binding, poses: Poses, x: np.ndarray, *, steps: int = 2,
                      normal_passes: int = 0, radial_body: bool = False,
                      directions: dict | None = None) -> np.ndarray:
    """``[F, V, 3]`` the skin ``x`` with each limb joint region's volume, then the body's,
    restored to bind (module docstring).  Each step takes the faces' cross products once:
    fan volumes ``sum (p0 - c) . cross / 6`` and the area-weighted vertex normals ``N``
    come from them.  The skin moves along the unit normals, or, with ``normal_passes``,
    along normals averaged over that many one-ring means, taken at the input and kept
    through the steps (a crease's folded normals would steer the step into a sharper
    fold).  A region's ``delta`` divides its volume error by ``sum_v w_v n_v . N_v / 3``,
    the first-order volume change per metre along ``n``, and the body step predicts the
    volume the region moves added the same way.  With ``radial_body`` the body step moves
    the blend mask along :func:`_radial` (taken once, at the input) instead of the
    normals: round a bent joint the normals fold, the weight-blended radial directions
    do not.  ``directions``, a dict, keeps the smoothed normals and radial directions
    taken at this call's input and hands them to a later call given the same dict (for
    the same frames; a second call then costs only its steps).  Computed vertex-major
    (``[V, F, 3]``)."""
    from .deform import _incidence
    from .fit import adjacency
    from .measures import mesh_volume
    poses = poses.in_metres()
    faces = binding.faces
    regions, mask = _setup(binding)
    v_body = mesh_volume(binding.bind_vertices_m, faces)
    inc = _incidence(binding)
    n_f, n_v = x.shape[:2]
    xt = np.array(np.asarray(x, dtype=float).transpose(1, 0, 2), order="C")  # [V, F, 3]
    if radial_body:
        mask = _radial_mask(binding)
    active = np.flatnonzero(mask > 0)
    kept = {} if directions is None else directions
    if radial_body:
        body_dir = kept.get("body_dir")
        if body_dir is None:
            body_dir = (_radial(binding, poses, np.asarray(x, dtype=float), active)
                        * mask[active][None, :, None]).transpose(1, 0, 2)    # [U, F, 3]
            kept["body_dir"] = body_dir
    n = kept.get("n") if normal_passes else None
    for _ in range(steps):
        p0, cr = _cross_vmajor(xt, faces)                                    # [T, F, 3]
        big_n = (inc @ cr.reshape(len(faces), -1)).reshape(n_v, n_f, 3)     # 2 x area x n
        if n is None or not normal_passes:
            n = big_n / np.maximum(np.linalg.norm(big_n, axis=-1, keepdims=True), 1e-30)
            if normal_passes:
                flat = n.reshape(n_v, -1)
                adj = adjacency(faces, n_v)
                for _ in range(normal_passes):
                    flat = adj @ flat
                n = flat.reshape(n_v, n_f, 3)
                n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-30)
                kept["n"] = n
        # first-order volume change of moving each vertex 1 m along n: n . N / 3  [V, F]
        rate = np.einsum("vfi,vfi->vf", n, big_n) / 6.0
        volume = np.einsum("tfi,tfi->f", p0, cr) / 6.0
        for reg in regions:
            c = poses.starts[:, reg.joint]
            fan = np.einsum("tfi,tfi->f", p0[reg.faces] - c, cr[reg.faces]) / 6.0
            gain = reg.falloff @ rate[reg.verts]
            delta = np.clip((reg.v0 - fan) / np.maximum(gain, 1e-12), -MAX_DELTA_M,
                            MAX_DELTA_M)
            xt[reg.verts] += (reg.falloff[:, None] * delta)[..., None] * n[reg.verts]
            volume = volume + delta * gain
        if radial_body:
            gain = np.einsum("vfi,vfi->f", body_dir, big_n[active]) / 6.0
            delta = np.clip((v_body - volume) / np.where(np.abs(gain) > 1e-12, gain, 1e-12),
                            -MAX_BODY_SCALE, MAX_BODY_SCALE)
            xt[active] += delta[None, :, None] * body_dir
        else:
            gain = mask[active] @ rate[active]
            delta = np.clip((v_body - volume) / np.maximum(gain, 1e-12), -MAX_DELTA_M,
                            MAX_DELTA_M)
            xt[active] += (mask[active][:, None] * delta)[..., None] * n[active]
    return xt.transpose(1, 0, 2)


#: volume steps of quality "fast" (:func:`fast_volume_correction`)
FAST_STEPS = 3


@dataclass(frozen=True)
class _Fast:
    """Quality "fast"'s volume step, set up once per binding (:func:`_fast_setup`)."""

    corners: np.ndarray   # [T_u, 3] the faces round any region vertex (vertex indices)
    inc: object           # sparse [U, T_u] incidence of the region vertices on them
    verts: np.ndarray     # [U] the regions' vertices, region after region (may repeat)
    falloff: np.ndarray   # [U] float32 each one's falloff w
    region: np.ndarray    # [U] the region of each
    of_vert: object       # sparse [R, U] float32: which region each vertex is in
    own: np.ndarray       # [T_o] the regions' own faces, indices into ``corners``
    own_region: np.ndarray  # [T_o] the region of each
    of_own: object        # sparse [R, T_o] float32: which region each own face is in
    v0: np.ndarray        # [R] bind fan volumes, m^3
    joints: np.ndarray    # [R] Poses index of each region's centre bone
    moved: np.ndarray     # [W] the distinct region vertices
    scatter: object       # sparse [W, U] float32: sums the regions' moves per vertex
    body: np.ndarray      # [B] the vertices of the body step
    body_w: np.ndarray    # [B] float32 their weight
    body_inc: object      # sparse [B, T] float32 their incidence on all faces
    v_body: float         # bind body volume, m^3


def _fast_setup(binding) -> _Fast:
    """The joint regions (:func:`_setup`) concatenated for quality "fast"'s step and its
    body mask (cached on the binding's info dict): the blend mask times
    :func:`_thickness` times ``1 - w_max``, ``w_max`` the largest region falloff at the
    vertex, so the body step leaves the joint regions' restored volume alone."""
    cached = binding.info.get("_fast_volume")
    if cached is not None:
        return cached
    from scipy import sparse

    from .deform import _incidence
    from .measures import mesh_volume
    regions, _ = _setup(binding)
    inc = _incidence(binding)
    f = binding.faces.astype(np.int64)
    n_v = binding.n_vertices

    def cat(parts: list, dtype: type) -> np.ndarray:
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)

    verts = cat([r.verts for r in regions], np.int64)
    region = cat([np.full(len(r.verts), k) for k, r in enumerate(regions)], np.int64)
    falloff = cat([r.falloff for r in regions], np.float64)
    rows = inc[verts].tocsr()
    used = np.unique(rows.indices)
    own_faces = cat([r.faces for r in regions], np.int64)
    own_region = cat([np.full(len(r.faces), k) for k, r in enumerate(regions)], np.int64)
    n_r, n_u, n_o = len(regions), len(verts), len(own_faces)
    moved, slot = np.unique(verts, return_inverse=True)
    w_max = np.zeros(n_v)
    np.maximum.at(w_max, verts, falloff)
    mask = blend_mask(binding) * _thickness(binding) * (1.0 - w_max)
    body = np.flatnonzero(mask > 0)

    def member(of: np.ndarray, n: int):
        return sparse.csr_matrix((np.ones(n, np.float32), (of, np.arange(n))),
                                 shape=(n_r, n))

    out = _Fast(corners=np.ascontiguousarray(f[used]),
                inc=rows[:, used].astype(np.float32).tocsr(),
                verts=verts,
                falloff=falloff.astype(np.float32),
                region=region, of_vert=member(region, n_u), own=np.searchsorted(used, own_faces),
                own_region=own_region, of_own=member(own_region, n_o),
                v0=np.array([r.v0 for r in regions], dtype=float),
                joints=np.array([r.joint for r in regions], dtype=np.int64),
                moved=moved,
                scatter=sparse.csr_matrix((np.ones(n_u, np.float32), (slot, np.arange(n_u))),
                                          shape=(len(moved), n_u)),
                body=body, body_w=mask[body].astype(np.float32),
                body_inc=inc[body].tocsr(),
                v_body=float(mesh_volume(binding.bind_vertices_m, binding.faces)))
    binding.info["_fast_volume"] = out
    return out


def fast_volume_correction(binding, poses: Poses, x: np.ndarray, *,
                           steps: int = FAST_STEPS, out: np.ndarray | None = None,
                           chunk: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Quality "fast"'s volume step: ``(x [F, V, 3] float32, normals [F, V, 3] float32)``,
    the skin ``x`` with each limb joint region's volume, then the body's, brought back
    towards bind, and the unit area-weighted vertex normals of the result.

    ``steps`` rounds of the joint regions (module docstring), every region at once
    (Jacobi: each takes its ``delta`` from the same skin and the moves of overlapping
    regions add): the region vertices' normals ``N`` and the fan volumes of their own
    faces from their centres, ``delta = (V0 - V) / sum_v(w_v |N_v| / 6)`` along the unit
    normals, clipped to :data:`MAX_DELTA_M`; then one body step along the unit normals
    weighted by the body mask (:func:`_fast_setup`: where the weights blend, scaled by the
    part's thickness, not in the regions), from the closed skin's volume.  No
    relaxation, so it costs three small and two full passes over the faces per frame;
    the normals come from the last.  In float32 about the root joint, in chunks of
    ``chunk`` frames, vertex-major; ``out`` (may be ``x``) takes the result."""
    from .deform import _cross, _incidence, _normalise
    poses = poses.in_metres()
    fs = _fast_setup(binding)
    faces = binding.faces
    fa, fb, fc = (np.ascontiguousarray(faces[:, k]) for k in range(3))
    inc = _incidence(binding)
    ca, cb, cc = (np.ascontiguousarray(fs.corners[:, k]) for k in range(3))
    n_f, n_v = x.shape[:2]
    if out is None:
        out = np.empty((n_f, n_v, 3), dtype=np.float32)
    normals = np.empty((n_f, n_v, 3), dtype=np.float32)
    v0 = fs.v0.astype(np.float32)[:, None]
    w = fs.falloff[:, None]
    for a in range(0, n_f, chunk):
        xt = np.array(x[a:a + chunk].transpose(1, 0, 2), dtype=np.float32, order="C")
        f = xt.shape[1]
        origin = poses.starts[a:a + f, 0].astype(np.float32)              # [f, 3]
        xt -= origin                     # about the root: float32 volumes lose less
        centre = np.ascontiguousarray(
            poses.starts[a:a + f][:, fs.joints].transpose(1, 0, 2) - origin,
            dtype=np.float32)                                             # [R, f, 3]
        for _ in range(steps if len(fs.verts) else 0):
            p0 = xt[ca]
            cr = _cross(xt[cb] - p0, xt[cc] - p0)                          # [T_u, f, 3]
            n = (fs.inc @ cr.reshape(len(ca), -1)).reshape(len(fs.verts), f, 3)
            length = np.sqrt(np.einsum("ufi,ufi->uf", n, n))
            n /= np.maximum(length, 1e-30)[..., None]
            gain = (fs.of_vert @ (w * length)) / 6.0                        # [R, f]
            q = p0[fs.own] - centre[fs.own_region]
            fan = (fs.of_own @ np.einsum("tfi,tfi->tf", q, cr[fs.own])) / 6.0
            delta = np.clip((v0 - fan) / np.maximum(gain, 1e-12), -MAX_DELTA_M, MAX_DELTA_M)
            n *= (w * delta[fs.region])[..., None]
            xt[fs.moved] += (fs.scatter @ n.reshape(len(fs.verts), -1)).reshape(-1, f, 3)
        if len(fs.body):
            p0 = xt[fa]
            cr = _cross(xt[fb] - p0, xt[fc] - p0)                          # [T, f, 3]
            volume = np.einsum("tfi,tfi->f", p0, cr) / 6.0
            n = (fs.body_inc @ cr.reshape(len(fa), -1)).reshape(len(fs.body), f, 3)
            length = np.sqrt(np.einsum("bfi,bfi->bf", n, n))
            gain = fs.body_w @ length / 6.0
            delta = np.clip((np.float32(fs.v_body) - volume) / np.maximum(gain, 1e-12),
                            -MAX_DELTA_M, MAX_DELTA_M).astype(np.float32)
            n *= (fs.body_w[:, None] * delta[None] / np.maximum(length, 1e-30))[..., None]
            xt[fs.body] += n
        p0 = xt[fa]
        nn = (inc @ _cross(xt[fb] - p0, xt[fc] - p0).reshape(len(fa), -1)).reshape(n_v, f, 3)
        normals[a:a + f] = _normalise(nn).transpose(1, 0, 2)
        xt += origin
        out[a:a + f] = xt.transpose(1, 0, 2)
    return out, normals


def _radial_mask(binding) -> np.ndarray:
    """``[V]`` the blend mask of the radial body step (:func:`blend_mask`, cached)."""
    m = binding.info.get("_radial_mask")
    if m is None:
        m = blend_mask(binding)
        binding.info["_radial_mask"] = m
    return m


def _rest_laplacians(binding) -> tuple:
    """The uniform one-ring mean ``A`` (sparse ``[V, V]``), the normal part of the bind
    skin's Laplacian coordinates, ``((x - A x) . n) n`` ``[V, 3]`` (m; ``n`` the unit
    area-weighted bind normal), and the relaxed vertices with their step weights
    (``RELAX_MU`` times :func:`blend_mask`), cached on the binding.

    Only the normal part: the uniform Laplacian's tangential part is the irregular
    spacing of the bind mesh (its edges run from 2 to 40 mm), not its shape.  Turned by
    blended rotations into a bent joint it is no longer consistent with the surface the
    rigid parts bound (the inner side is shorter than at bind), and the relaxation
    buckled the crease into new folds; without it the relaxation evens the spacing
    tangentially and keeps the rest curvature (at the test poses 31/32/116/26 new sharp
    edges after it and the volume step, against 37/46/115/50 with the full coordinates)."""
    cached = binding.info.get("_rest_laplacians")
    if cached is not None:
        return cached
    from .deform import vertex_normals
    from .fit import adjacency
    a = adjacency(binding.faces, binding.n_vertices).tocsr()
    x0 = binding.bind_vertices_m
    n0 = vertex_normals(binding, x0[None])[0].astype(float)
    d0 = x0 - a @ x0
    m = blend_mask(binding)
    verts = np.flatnonzero(m > 0)
    out = (a, np.einsum("vi,vi->v", d0, n0)[:, None] * n0, verts, RELAX_MU * m[verts])
    binding.info["_rest_laplacians"] = out
    return out


def _blended_rotate(binding, poses: Poses, verts: np.ndarray, vec: np.ndarray
                    ) -> np.ndarray:
    """``[F, U, 3]`` the vectors ``vec [U, 3]`` of the vertices ``verts [U]`` turned by each
    vertex's blended rotation: its bones' skinning rotations as unit quaternions, each
    put in the hemisphere of the vertex's first bone, averaged with the skinning weights
    and normalised (the rotation part of dual-quaternion blending)."""
    from ..kinematics.resample import matrix_to_quaternion
    rot = binding.skinning_matrices(poses)[..., :3]                         # [F, J, 3, 3]
    q = matrix_to_quaternion(rot.transpose(2, 3, 0, 1)).transpose(1, 2, 0)        # [F, J, 4]
    qk = q[:, binding.joints[verts].astype(np.int64)]                        # [F, U, 4, 4]
    sign = np.where(np.einsum("fukc,fuc->fuk", qk, qk[:, :, 0]) < 0, -1.0, 1.0)
    w = binding.weights[verts].astype(float)
    qb = np.einsum("fukc,fuk->fuc", qk, sign * w[None])
    qb /= np.maximum(np.linalg.norm(qb, axis=-1, keepdims=True), 1e-12)
    u, s = qb[..., :3], qb[..., 3:]
    t = 2.0 * np.cross(u, vec[None])
    return vec[None] + s * t + np.cross(u, t)


def relax_to_rest_laplacians(binding, poses: Poses, x: np.ndarray, *,
                             iters: int = RELAX_ITERS) -> np.ndarray:
    """``[F, V, 3]`` the skin ``x`` relaxed where its weights blend towards the bind
    skin's Laplacian coordinates turned by each vertex's blended bone rotation
    (:func:`_blended_rotate`): ``iters`` damped Jacobi steps ``x <- x + mu (A x + R delta0 - x)`` of
    ``x - A x = R delta0`` (Laplacian surface editing's equation, Sorkine et al. 2004,
    with the rotations taken from the skinning; ``A`` the one-ring mean, ``mu``
    :data:`RELAX_MU` times :func:`blend_mask`).  A few steps from the skinned skin
    smooth the creases LBS and the corrections fold into it (the high frequencies) and
    leave its low frequencies, so the volume step follows.  Vectorised over vertices and
    frames (sparse products on ``[V, 3F]``)."""
    a, d0, verts, mu = _rest_laplacians(binding)
    n_f, n_v = x.shape[:2]
    target = _blended_rotate(binding, poses, verts, d0[verts])               # [F, U, 3]
    target = np.ascontiguousarray(target.transpose(1, 0, 2)).reshape(len(verts), -1)
    flat = np.array(x.transpose(1, 0, 2), order="C").reshape(n_v, -1)         # a copy
    av = a[verts]
    m = mu[:, None]
    for _ in range(iters):
        flat[verts] += m * (av @ flat + target - flat[verts])
    return flat.reshape(n_v, n_f, 3).transpose(1, 0, 2)


def _crease_setup(binding) -> tuple:
    """Each edge's two faces ``[E, 2]``, its bind dihedral angle ``[E]`` (degrees), the
    sparse ``[U, E]`` incidence of the relaxed vertices (:func:`_rest_laplacians`) on
    the edges, and the one-ring means among them (cached on the binding)."""
    cached = binding.info.get("_crease")
    if cached is not None:
        return cached
    from scipy import sparse

    from .measures import dihedral_deg, edge_faces
    a, _, verts, _ = _rest_laplacians(binding)
    f = binding.faces.astype(np.int64)
    pairs = edge_faces(f)
    d0 = dihedral_deg(binding.bind_vertices_m, f, pairs).astype(np.float32)
    corners = np.concatenate([f[pairs[:, 0]], f[pairs[:, 1]]], axis=1)        # [E, 6]
    local = np.full(binding.n_vertices, -1)
    local[verts] = np.arange(len(verts))
    rows = local[corners].reshape(-1)
    cols = np.repeat(np.arange(len(pairs)), 6)
    keep = rows >= 0
    inc = sparse.csr_matrix((np.ones(int(keep.sum()), dtype=np.float32),
                             (rows[keep], cols[keep])), shape=(len(verts), len(pairs)))
    used = np.flatnonzero(np.asarray(inc.sum(axis=0)).ravel() > 0)
    out = (pairs[used], d0[used], inc[:, used].tocsr(), a[verts][:, verts].tocsr())
    binding.info["_crease"] = out
    return out


def relax_new_creases(binding, poses: Poses, x: np.ndarray, *,
                      iters: int | None = None) -> np.ndarray:
    """``[F, V, 3]`` the skin ``x`` relaxed, like :func:`relax_to_rest_laplacians`, at
    the new creases only: per frame, each edge's dihedral angle above its bind angle by
    more than :data:`CREASE_DEG` ``(lo, hi)`` weighs in with a smoothstep from 0 at
    ``lo`` to 1 at ``hi``; a vertex takes the sum of its edges' weights (the edges of its
    faces), at most 1, spread by one one-ring mean, times :data:`RELAX_MU`, as its
    step weight (continuous in the pose: no switching); ``iters`` (default
    :data:`CREASE_ITERS`) damped Jacobi steps.  Only where the weights blend
    (:func:`blend_mask`).  Vectorised over vertices and frames."""
    from .deform import _cross
    pairs, d0, inc, a_sub = _crease_setup(binding)
    a, d_rest, verts, _ = _rest_laplacians(binding)
    n_f, n_v = x.shape[:2]
    lo, hi = CREASE_DEG
    xt = np.ascontiguousarray(np.asarray(x, dtype=float).transpose(1, 0, 2))  # [V, F, 3]
    faces = binding.faces
    p0 = xt[faces[:, 0]].astype(np.float32)
    fn = _cross(xt[faces[:, 1]].astype(np.float32) - p0,
                xt[faces[:, 2]].astype(np.float32) - p0)                      # [T, F, 3]
    fn /= np.maximum(np.linalg.norm(fn, axis=-1, keepdims=True), 1e-30)
    cos = np.einsum("efi,efi->ef", fn[pairs[:, 0]], fn[pairs[:, 1]])          # [E, F]
    t = (np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) - d0[:, None] - lo) / (hi - lo)
    t = np.clip(t, 0.0, 1.0)
    m = np.minimum(inc @ (t * t * (3.0 - 2.0 * t)), 1.0)                      # [U, F]
    m = np.maximum(m, a_sub @ m)
    act = np.flatnonzero(m.max(axis=1) > 0.0)
    if len(act) == 0:
        return np.asarray(x, dtype=float)
    v_act = verts[act]
    target = _blended_rotate(binding, poses, v_act, d_rest[v_act])          # [F, A, 3]
    target = np.ascontiguousarray(target.transpose(1, 0, 2)).reshape(len(act), -1)
    step = np.repeat(RELAX_MU * m[act].astype(float), 3, axis=1)           # [A, 3F]
    flat = xt.reshape(n_v, -1)
    av = a[v_act]
    for _ in range(CREASE_ITERS if iters is None else iters):
        flat[v_act] += step * (av @ flat + target - flat[v_act])
    return flat.reshape(n_v, n_f, 3).transpose(1, 0, 2)


def joint_correction(binding, poses: Poses, x: np.ndarray) -> np.ndarray:
    """``[F, V, 3]`` quality "high"'s joint correction: :func:`relax_to_rest_laplacians`,
    then :func:`volume_correction` with :data:`VOLUME_STEPS` steps along normals
    smoothed by :data:`NORMAL_PASSES` one-ring means, the body step radial, then the
    contact at elbows and knees (:mod:`musclemotion.skin.contact`, with
    :data:`CONTACT`), then :func:`relax_new_creases`, the elbows' and knees' turned-over
    faces smoothed out (:func:`musclemotion.skin.untangle.untangle_folds`) and
    :data:`CREASE_VOLUME_STEPS` more volume steps along the same directions (none of
    these when :data:`CREASE_ITERS` is 0)."""
    poses = poses.in_metres()
    x = relax_to_rest_laplacians(binding, poses, np.asarray(x, dtype=float))
    directions: dict = {}
    x = volume_correction(binding, poses, x, steps=VOLUME_STEPS,
                          normal_passes=NORMAL_PASSES, radial_body=True,
                          directions=directions)
    if CONTACT:
        from .contact import contact_correction
        x = contact_correction(binding, poses, x)
    if not CREASE_ITERS:
        return x
    x = relax_new_creases(binding, poses, x)
    from .untangle import untangle_folds
    x = untangle_folds(binding, poses, x)
    x = volume_correction(binding, poses, x, steps=CREASE_VOLUME_STEPS,
                          normal_passes=NORMAL_PASSES, radial_body=True,
                          directions=directions)
    return x
