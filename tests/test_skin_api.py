"""The skin's contract with the outputs: shapes, dtypes, bind transforms and LBS exactly
as glTF plays it (checked against a plain per-vertex loop)."""

from __future__ import annotations

import numpy as np
import pytest

from musclemotion.kinematics import forward_kinematics
from musclemotion.skin import SkinBinding, SkinFrames, bind_skin, deform_skin, load_template
from skin_poses import sample_take


@pytest.fixture(scope="module")
def sample():
    return sample_take()


@pytest.fixture(scope="module")
def binding(sample) -> SkinBinding:
    return bind_skin(sample[0])


def test_binding_fields(sample, binding):
    sk, _ = sample
    b = binding
    tpl = load_template()
    v = len(tpl.vertices_m)
    j = len(b.joint_names)
    assert j == 31
    assert b.joints.shape == (v, 4) and b.joints.dtype == np.uint16
    assert int(b.joints.max()) < j
    assert b.weights.shape == (v, 4) and b.weights.dtype == np.float32
    np.testing.assert_allclose(b.weights.sum(axis=1), 1.0, atol=1e-6)
    assert b.bind_vertices_m.shape == (v, 3) and b.bind_vertices_m.dtype == np.float64
    assert b.faces.dtype == np.int32 and b.faces.shape == tpl.faces.shape
    names = sk.joint_names
    assert [names[i] for i in b.joint_index] == list(b.joint_names)
    bp = b.bind_poses
    for k, i in enumerate(b.joint_index):
        np.testing.assert_allclose(b.bind_globals[k, :3, :3], bp.rotations[0, i], atol=1e-12)
        np.testing.assert_allclose(b.bind_globals[k, :3, 3], bp.starts[0, i], atol=1e-12)
        np.testing.assert_allclose(b.inverse_bind[k] @ b.bind_globals[k], np.eye(4),
                                   atol=1e-10)
    # counter-clockwise outward: positive enclosed volume
    x = b.bind_vertices_m
    f = b.faces
    vol = np.einsum("ij,ij->i", x[f[:, 0]], np.cross(x[f[:, 1]], x[f[:, 2]])).sum() / 6
    assert vol > 0.03


def test_bind_pose_bones_follow_the_template(sample, binding):
    """Each ASF bone at bind points along its template segment, with the subject's length."""
    from musclemotion.kinematics import rest_pose
    from musclemotion.skin import bind_pose
    sk, _ = sample
    bp, t_start, t_end, names = bind_pose(sk)
    rest = rest_pose(sk, units="m")
    for i, n in enumerate(names):
        if n == "root":
            continue
        j = bp.index(n)
        d = bp.ends[0, j] - bp.starts[0, j]
        u = t_end[i] - t_start[i]
        assert np.dot(d, u) / np.linalg.norm(d) / np.linalg.norm(u) > 1 - 1e-9, n
        np.testing.assert_allclose(np.linalg.norm(d),
                                   np.linalg.norm(rest.ends[0, j] - rest.starts[0, j]))
        # a bone starts where its parent ends
        np.testing.assert_allclose(bp.starts[0, j], bp.ends[0, bp.parents[j]])


def test_lbs_matches_a_per_vertex_loop(sample, binding):
    sk, motion = sample
    poses = forward_kinematics(sk, motion.select(slice(0, 400, 97)), units="m")
    out = deform_skin(binding, poses)
    assert isinstance(out, SkinFrames)
    f, v = poses.n_frames, binding.n_vertices
    for arr in (out.vertices_m, out.lbs_vertices_m, out.normals):
        assert arr.shape == (f, v, 3) and arr.dtype == np.float32
    assert out.correction_mm.shape == (f, v)
    rng = np.random.default_rng(1)
    for t in range(f):
        for vi in rng.choice(v, 40, replace=False):
            acc = np.zeros(3)
            xb = np.append(binding.bind_vertices_m[vi], 1.0)
            for k in range(4):
                jj = int(binding.joints[vi, k])
                i = int(binding.joint_index[jj])
                g = np.eye(4)
                g[:3, :3] = poses.rotations[t, i]
                g[:3, 3] = poses.starts[t, i]
                acc += float(binding.weights[vi, k]) * (g @ binding.inverse_bind[jj] @ xb)[:3]
            np.testing.assert_allclose(out.lbs_vertices_m[t, vi], acc, atol=2e-6)
    n = np.linalg.norm(out.normals, axis=-1)
    np.testing.assert_allclose(n, 1.0, atol=1e-4)


def test_lbs_at_the_bind_pose_is_the_bind_mesh(binding):
    out = deform_skin(binding, binding.bind_poses)
    np.testing.assert_allclose(out.lbs_vertices_m[0], binding.bind_vertices_m, atol=1e-6)


def test_bad_quality_raises(binding):
    from musclemotion.errors import MusclemotionError
    with pytest.raises(MusclemotionError):
        deform_skin(binding, binding.bind_poses, quality="best")


def test_disk_cache_key_follows_the_muscle_table(tmp_path):
    """A binding cached over another muscle table (or code) is never read back: the key's
    digest changes with any data or source file's contents."""
    from musclemotion.skin.bind import tree_digest
    (tmp_path / "data").mkdir()
    table = tmp_path / "data" / "muscles.toml"
    table.write_text("[arm]\n")
    (tmp_path / "fit.py").write_text("x = 1\n")
    before = tree_digest(tmp_path)
    assert tree_digest(tmp_path) == before
    table.write_text("[arm]\n[leg]\n")
    after = tree_digest(tmp_path)
    assert after != before
    (tmp_path / "fit.py").write_text("x = 2\n")
    assert tree_digest(tmp_path) not in (before, after)


def test_build_scene_reuses_the_subjects_cached_binding(sample, binding):
    """A scene with the skin takes the subject's cached binding (the one ``bind_skin``
    keeps in memory and on disk), not a cold bind of several seconds per call."""
    from musclemotion.geometry.build import build_scene
    sk, motion = sample
    scene = build_scene(sk, motion, layers=("skin",), frames=slice(0, 3))
    assert scene.skin_binding is binding
    again = build_scene(sk, motion, layers=("bones", "skin"), frames=slice(3, 6))
    assert again.skin_binding is binding


def _plain_normals(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``[F, V, 3]`` float64 unit area-weighted vertex normals, summed with np.add.at."""
    n = np.zeros_like(x)
    a, b, c = (x[:, faces[:, k]] for k in range(3))
    fn = np.cross(b - a, c - a)
    for k in range(3):
        np.add.at(n, (slice(None), faces[:, k]), fn)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def _plain_one_ring_mean(faces: np.ndarray, n_v: int):
    """The uniform one-ring mean ``[V, V]`` (sparse rows summing to 1), built from the mesh's
    edges alone."""
    from scipy import sparse
    f = faces.astype(np.int64)
    e = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1),
                  axis=0)
    adj = sparse.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]],
                                                   np.r_[e[:, 1], e[:, 0]])),
                            shape=(n_v, n_v)).tocsr()
    return sparse.diags(1.0 / np.asarray(adj.sum(axis=1)).ravel()) @ adj


def _plain_fast_relax(b, poses, x: np.ndarray, x_lbs: np.ndarray, iters: int) -> np.ndarray:
    """Quality "fast"'s relaxation (skin.crease) written out plainly in float64 with a
    one-ring mean built from the edges: the blend mask ``m`` (smoothstep of
    ``(1 - max weight) / BLEND``, MASK_PASSES times the larger of it and its one-ring
    mean), the bind
    Laplacians' normal part ``d0``, turned by each vertex's linearly blended skinning
    rotation and scaled back to ``|d0|``, plus ``L(u - m (u - A^p u))`` of the
    correction ``u = x - x_lbs``; ``iters`` Jacobi steps with ``RELAX_MU m``."""

    from musclemotion.skin import crease as K
    from musclemotion.skin import implicit as I
    n_v = b.n_vertices
    f = b.faces.astype(np.int64)
    a = _plain_one_ring_mean(f, n_v)
    t = np.clip((1.0 - b.weights.astype(float).max(axis=1)) / I.BLEND, 0.0, 1.0)
    m = t * t * (3.0 - 2.0 * t)
    for _ in range(I.MASK_PASSES):
        m = np.maximum(m, a @ m)
    x0 = b.bind_vertices_m
    n0 = _plain_normals(x0[None], b.faces)[0]
    d0 = np.einsum("vi,vi->v", x0 - a @ x0, n0)[:, None] * n0
    rot = b.skinning_matrices(poses)[..., :3][:, b.joints.astype(np.int64)]   # [F, V, 4, 3, 3]
    turned = np.einsum("vk,fvkij,vj->fvi", b.weights.astype(float), rot, d0)
    turned *= (np.linalg.norm(d0, axis=1)[None] / np.maximum(
        np.linalg.norm(turned, axis=-1), 1e-12))[..., None]
    u = x - x_lbs
    low = u.copy()
    for _ in range(K.DETAIL_PASSES):
        low = np.stack([a @ low[k] for k in range(len(low))])
    kept = u - m[None, :, None] * (u - low)
    lap = kept - np.stack([a @ kept[k] for k in range(len(kept))])
    target = turned + lap
    mu = (I.RELAX_MU * m)[None, :, None]
    out = x.copy()
    for _ in range(iters):
        mean = np.stack([a @ out[k] for k in range(len(out))])
        out = out + mu * (mean + target - out)
    return out


def _plain_untangle(b, poses, x: np.ndarray) -> np.ndarray:
    """The untangling of turned-over faces (skin.untangle) written out plainly in float64,
    frame by frame over the whole mesh: a one-ring mean built from the edges, each face's
    reference normal its bind normal turned by the sum of its corners' per-vertex blended
    skinning matrices, face weights ``smoothstep((hi - cos) / (hi - lo))``, a vertex's
    their sum (at most 1), UNTANGLE_RINGS times the larger of it and its one-ring mean,
    zero outside the contact zones; UNTANGLE_ITERS Jacobi steps of ``mu w (A x - x)``."""

    from musclemotion.skin import untangle as U
    from musclemotion.skin.contact import _setup as contact_setup
    n_v = b.n_vertices
    f = b.faces.astype(np.int64)
    a = _plain_one_ring_mean(f, n_v)
    zone = np.zeros(n_v)
    zone[np.concatenate([c.verts for c in contact_setup(b)])] = 1.0
    m = b.skinning_matrices(poses)[..., :3][:, b.joints.astype(np.int64)]   # [F, V, 4, 3, 3]
    blend = np.einsum("vk,fvkij->fvij", b.weights.astype(float), m)
    x0 = b.bind_vertices_m
    n0 = np.cross(x0[f[:, 1]] - x0[f[:, 0]], x0[f[:, 2]] - x0[f[:, 0]])
    n0 /= np.linalg.norm(n0, axis=1, keepdims=True)
    lo, hi = U.UNTANGLE_COS
    out = x.astype(float).copy()
    for t in range(len(out)):
        ref = np.einsum("tij,tj->ti", blend[t][f].sum(axis=1), n0)
        ref /= np.linalg.norm(ref, axis=1, keepdims=True)
        y = out[t]
        for _ in range(U.UNTANGLE_ITERS):
            n = np.cross(y[f[:, 1]] - y[f[:, 0]], y[f[:, 2]] - y[f[:, 0]])
            cos = np.einsum("ti,ti->t", n, ref) / np.linalg.norm(n, axis=1)
            s = np.clip((hi - cos) / (hi - lo), 0.0, 1.0)
            w = np.zeros(n_v)
            for k in range(3):
                np.add.at(w, f[:, k], s * s * (3.0 - 2.0 * s))
            w = np.minimum(w, 1.0) * zone
            for _ in range(U.UNTANGLE_RINGS):
                w = np.maximum(w, a @ w) * zone
            y = y + (U.UNTANGLE_MU * w)[:, None] * (a @ y - y)
        out[t] = y
    return out


def test_untangle_equals_a_plain_float64_computation(sample, binding):
    """skin.untangle at the test poses (elbow 130, knee 120 fold faces over) on the skin
    before fast's volume step, in float32, against :func:`_plain_untangle`: within 10
    micrometres, and it moves the skin by millimetres."""
    from musclemotion.skin.untangle import untangle_folds
    from skin_poses import joint_poses
    poses = joint_poses(sample[0])
    x = deform_skin(binding, poses, volume=False).vertices_m
    ours = untangle_folds(binding, poses, x.copy())
    plain = _plain_untangle(binding, poses, x)
    assert np.linalg.norm(plain - x, axis=-1).max() > 0.002
    print(f"\nuntangle against plain float64: {1e6 * np.abs(ours - plain).max():.1f} um")
    assert np.abs(ours - plain).max() < 1e-5


def _plain_fast_volume(b, poses, x: np.ndarray) -> np.ndarray:
    """Quality "fast"'s volume step written out plainly in float64 (np.add.at normals,
    a loop over the regions): FAST_STEPS Jacobi rounds in which every joint region
    (implicit._setup: its vertices, falloff, own faces and bind fan volume) takes
    ``delta = (V0 - fan) / sum(w |N| / 6)`` from the same skin along the unit normals,
    then one body step over blend_mask * thickness * (1 - the largest falloff)."""
    from musclemotion.skin import implicit as I
    from musclemotion.skin.measures import mesh_volume
    regions, _ = I._setup(b)
    f = b.faces
    x = x.astype(float).copy()

    def raw_normals(y):
        n = np.zeros_like(y)
        a, bb, c = (y[:, f[:, k]] for k in range(3))
        fn = np.cross(bb - a, c - a)
        for k in range(3):
            np.add.at(n, (slice(None), f[:, k]), fn)
        return n, a, fn

    for _ in range(I.FAST_STEPS):
        big_n, p0, fn = raw_normals(x)
        length = np.linalg.norm(big_n, axis=-1)
        move = np.zeros_like(x)
        for r in regions:
            c = poses.starts[:, r.joint][:, None]
            fan = np.einsum("fti,fti->f", p0[:, r.faces] - c, fn[:, r.faces]) / 6
            gain = (r.falloff * length[:, r.verts]).sum(axis=1) / 6
            delta = np.clip((r.v0 - fan) / gain, -I.MAX_DELTA_M, I.MAX_DELTA_M)
            move[:, r.verts] += ((r.falloff * delta[:, None])[..., None]
                                 * big_n[:, r.verts] / length[:, r.verts, None])
        x += move
    w_max = np.zeros(b.n_vertices)
    for r in regions:
        w_max[r.verts] = np.maximum(w_max[r.verts], r.falloff)
    m = I.blend_mask(b) * I._thickness(b) * (1 - w_max)
    big_n, _, _ = raw_normals(x)
    length = np.linalg.norm(big_n, axis=-1)
    v = np.array([mesh_volume(xi, f) for xi in x])
    delta = (mesh_volume(b.bind_vertices_m, f) - v) / ((m * length).sum(axis=1) / 6)
    return x + (m * np.clip(delta, -I.MAX_DELTA_M, I.MAX_DELTA_M)[:, None])[..., None] * (
        big_n / length[..., None])


def test_fast_skin_equals_a_plain_float64_computation_to_display_precision(sample,
                                                                            binding):
    """deform_skin's fast path (LBS as one dense product, the LBS normals of the anchored
    vertices alone, the muscle correction moving only them, the volume step on the
    concatenated regions in float32, float32 storage) against the plain way in float64:
    each vertex's four matrices blended, every vertex's LBS normal, the full [F, V, 3]
    muscle correction, the untangling of turned-over faces (:func:`_plain_untangle`) and
    the volume step region by region (:func:`_plain_fast_volume`),
    normals summed with np.add.at.  LBS within 1 micrometre, the skin within 10 before
    and after the volume step (its corrections run along float32 normals; measured 1.6
    after it), normals within 1e-3 (3e-3 at slivers): a 720p pixel on the body
    is about 2-3 mm, and a normal off by 1e-3 changes diffuse shading by under a third
    of an 8-bit level."""
    from musclemotion.geometry.build import layered_muscle_states
    from musclemotion.skin.fit import muscle_correction
    sk, motion = sample
    poses = forward_kinematics(sk, motion.select(slice(0, 960, 87)), units="m")
    states = layered_muscle_states(sk, poses, poses.times_s)
    out = deform_skin(binding, poses, states=states)
    b = binding
    m = b.skinning_matrices(poses)[:, b.joints.astype(int)]             # [F, V, 4, 3, 4]
    blend = np.einsum("vk,fvkij->fvij", b.weights.astype(float), m)
    x_lbs = np.einsum("fvij,vj->fvi", blend[..., :3], b.bind_vertices_m) + blend[..., 3]
    n_lbs = _plain_normals(x_lbs, b.faces)
    x = x_lbs + muscle_correction(b, poses, states, x_lbs, n_lbs)
    moved = np.linalg.norm(x - x_lbs, axis=-1)
    assert moved.max() > 0.005 and (moved > 1e-4).mean() < 0.2   # a few vertices move
    assert np.abs(out.lbs_vertices_m - x_lbs).max() < 1e-6
    plain = deform_skin(binding, poses, states=states, volume=False)
    assert np.abs(plain.vertices_m - x).max() < 1e-5
    assert np.abs(plain.normals - _plain_normals(x, b.faces)).max() < 1e-3
    x = _plain_fast_volume(b, poses, _plain_untangle(b, poses, x))
    assert np.linalg.norm(x - plain.vertices_m, axis=-1).max() > 0.005   # it moves the skin
    print(f"\nfast against plain float64: {1e6 * np.abs(out.vertices_m - x).max():.1f} um")
    assert np.abs(out.vertices_m - x).max() < 1e-5
    # normals of the skin returned (a micrometre moves a 2 mm face's normal by ~1e-3):
    # within 1e-3 but at slivers, where float32 corners move a 0.3 mm edge's normal by
    # more (on the CACHE_VERSION 17 bind one vertex of 160,560 at 2.2e-3); 3e-3 changes
    # diffuse shading by under an 8-bit level
    off = np.abs(out.normals - _plain_normals(out.vertices_m.astype(float), b.faces)
                 ).max(axis=-1)
    assert off.max() < 3e-3 and np.count_nonzero(off > 1e-3) <= 1e-4 * off.size


def test_fast_relaxation_equals_a_plain_float64_computation(sample, binding):
    """The optional crease relaxation of quality "fast" (skin.crease, off by default),
    8 steps on a few frames of the sample, against :func:`_plain_fast_relax` in float64
    with its own one-ring mean: within 10 micrometres, and it moves the skin."""
    from musclemotion.geometry.build import layered_muscle_states
    from musclemotion.skin import lbs
    from musclemotion.skin.crease import fast_relaxation
    from musclemotion.skin.deform import vertex_normals
    from musclemotion.skin.fit import anchored_vertices, muscle_correction
    sk, motion = sample
    poses = forward_kinematics(sk, motion.select(slice(0, 960, 160)), units="m")
    states = layered_muscle_states(sk, poses, poses.times_s)
    x_lbs = lbs(binding, poses)
    x = x_lbs + muscle_correction(binding, poses, states, x_lbs, vertex_normals(binding, x_lbs))
    ours = fast_relaxation(binding, poses, x.astype(np.float32), x_lbs=x_lbs.astype(np.float32),
                           detail=anchored_vertices(binding, states), iters=8)
    plain = _plain_fast_relax(binding, poses, x, x_lbs, 8)
    assert np.linalg.norm(plain - x, axis=-1).max() > 0.005
    print(f"\nfast relaxation against plain float64: {1e6 * np.abs(ours - plain).max():.1f} um")
    assert np.abs(ours - plain).max() < 1e-5


def _two_spheres(r_a: float, c_b: float, r_b: float):
    """Sphere A (radius ``r_a`` m at the origin) and sphere B (radius ``r_b`` at
    ``(c_b, 0, 0)``) as one outward-wound mesh of two closed parts that overlap."""
    from musclemotion.geometry.primitives import unit_sphere
    s = unit_sphere(32, 48)
    v = np.asarray(s.vertices, dtype=float)
    f = np.asarray(s.faces, dtype=np.int64)
    verts = np.concatenate([v * r_a, v * r_b + [c_b, 0.0, 0.0]])
    return verts, np.concatenate([f, f + len(v)])


@pytest.mark.parametrize("r_b, c_b, exit_m", [(0.010, 0.012, 0.0115), (0.050, 0.055, None)])
def test_a_sheet_folded_into_the_body_is_pushed_out_past_its_far_surface(r_b, c_b, exit_m):
    """Measure 3's folds (the overlap of two toes): a point 0.5 mm outside sphere A but
    inside sphere B, nearest to A's wall, asks that wall out past B's surface beyond it
    (11.5 mm away along +x, analytically) by the clearance; where B's surface lies
    farther than FOLD_EXIT_M (a wall pushed into a whole arm), the point asks nothing."""
    from musclemotion.skin.fit import FOLD_STEP_M, clearance_asks, vertex_faces
    verts, faces = _two_spheres(0.010, c_b, r_b)
    p = np.array([[0.0105, 0.0, 0.0]])
    c = 0.0025
    ask, inside = clearance_asks(p, verts, faces, vertex_faces(faces, len(verts)), c)
    assert inside[0] == 1.0                                   # inside B: a fold, not outside
    moved = np.flatnonzero(np.linalg.norm(ask, axis=1) > 0)
    if exit_m is None:
        assert len(moved) == 0
        return
    assert len(moved) == 3 and np.all(moved < len(verts) // 2)     # A's nearest face
    size = np.linalg.norm(ask[moved], axis=1)
    np.testing.assert_allclose(ask[moved] / size[:, None], [[1.0, 0.0, 0.0]] * 3, atol=0.1)
    want = 0.0005 + exit_m + c                 # to the wall, on to B's surface, then c
    assert np.all(size >= want - 0.0005) and np.all(size <= want + FOLD_STEP_M + 0.0005)


def _box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """An outward-wound triangulated box ``lo .. hi`` (metres): 8 vertices, 12 faces."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    bits = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)])
    verts = lo + bits * (hi - lo)
    faces = []
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        for side in (0, 1):
            quad = [int(np.flatnonzero((bits[:, a] == side) & (bits[:, b] == i)
                                       & (bits[:, c] == j))[0])
                    for i, j in ((0, 0), (1, 0), (1, 1), (0, 1))]
            for tri in ([quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]):
                t = verts[tri]
                out = np.cross(t[1] - t[0], t[2] - t[0]) @ (t.mean(axis=0) - verts.mean(axis=0))
                faces.append(tri if out > 0 else tri[::-1])
    return verts, np.array(faces, dtype=np.int64)


@pytest.mark.parametrize("corners", [True, False])
def test_a_folded_sheet_leaves_the_shortest_way_along_its_corners_normals(corners, monkeypatch):
    """A cube A's +x wall folded into a slab B that runs on 90 mm along +x but ends 12-17
    mm off across it (the sample's left forefoot: a toe's wall swept across the foot,
    its face's normal leaving 39-41 mm away): a point 0.5 mm outside the wall, inside B,
    asks the wall out along the normal of one of its corners within FOLD_MIN_COS of the
    face's, by the way to the wall along it, on to B's surface (the exit along that
    direction, analytically) and the clearance; with the face's normal only (no corner
    within the cosine), nothing (the exit past FOLD_EXIT_M)."""
    from musclemotion.skin import fit
    from musclemotion.skin.fit import FOLD_STEP_M, clearance_asks, vertex_faces
    if not corners:
        monkeypatch.setattr(fit, "FOLD_MIN_COS", 1.01)
    va, fa = _box([-0.01] * 3, [0.01] * 3)
    lo_b, hi_b = np.array([0.005, -0.015, -0.015]), np.array([0.1, 0.015, 0.015])
    vb, fb = _box(lo_b, hi_b)
    verts, faces = np.concatenate([va, vb]), np.concatenate([fa, fb + len(va)])
    p = np.array([[0.0105, 0.003, -0.002]])
    c = 0.0025
    ask, inside = clearance_asks(p, verts, faces, vertex_faces(faces, len(verts)), c)
    assert inside[0] == 1.0                                   # inside B: a fold
    moved = np.flatnonzero(np.linalg.norm(ask, axis=1) > 0)
    if not corners:
        assert len(moved) == 0
        return
    assert len(moved) == 3 and np.all(moved < len(va))          # A's +x wall
    assert np.allclose(va[moved, 0], 0.01)
    size = np.linalg.norm(ask[moved], axis=1)
    d = ask[moved[0]] / size[0]
    np.testing.assert_allclose(ask[moved] / size[:, None], [d] * 3, atol=1e-9)
    cos = d[0]                                               # the wall's normal is +x
    assert fit.FOLD_MIN_COS <= cos < 0.99                    # a corner's, not the face's
    with np.errstate(divide="ignore"):
        t = np.where(d > 0, (hi_b - p[0]) / d, np.where(d < 0, (lo_b - p[0]) / d, np.inf))
    t_exit = float(t.min())                                  # B's surface along d
    assert t_exit < fit.FOLD_EXIT_M < (hi_b[0] - p[0, 0])
    want = 0.0005 / cos + np.ceil(t_exit / FOLD_STEP_M - 1e-9) * FOLD_STEP_M + c
    np.testing.assert_allclose(size, want, atol=1e-6)


@pytest.mark.parametrize("behind_m, pulled", [(None, True), (0.003, False)])
def test_a_buried_sheet_with_no_surface_near_beyond_is_pulled_back_where_there_is_room(
        behind_m, pulled):
    """Measure 3 at the armpit: sphere A's wall buried deep in sphere B (B's surface
    farther than FOLD_EXIT_M beyond), a point 0.5 mm outside A's wall: with the inner
    points' tree (``room``) the wall is asked back, away from the point (-x), by what
    the clearance misses, but only when the place it would move to keeps the clearance
    from every inner point; with a point 3 mm behind the wall it asks nothing (pulled
    back it would close that gap)."""
    from scipy.spatial import cKDTree

    from musclemotion.skin.fit import clearance_asks, vertex_faces
    verts, faces = _two_spheres(0.010, 0.055, 0.050)
    p = np.array([[0.0105, 0.0, 0.0]])
    inner = p if behind_m is None else np.concatenate([p, [[0.010 - behind_m, 0.0, 0.0]]])
    c = 0.0025
    ask, inside = clearance_asks(p, verts, faces, vertex_faces(faces, len(verts)), c,
                                 room=cKDTree(inner))
    assert inside[0] == 1.0
    moved = np.flatnonzero(np.linalg.norm(ask, axis=1) > 0)
    if not pulled:
        assert len(moved) == 0
        return
    assert len(moved) == 3 and np.all(moved < len(verts) // 2)       # A's nearest face
    size = np.linalg.norm(ask[moved], axis=1)
    np.testing.assert_allclose(ask[moved] / size[:, None], [[-1.0, 0.0, 0.0]] * 3, atol=0.1)
    np.testing.assert_allclose(size, c - 0.0005, atol=0.0003)        # 2.5 - 0.5 mm


@pytest.mark.parametrize("overlap, loose, sockets, pulled", [
    (False, False, False, False), (True, False, False, False),
    (False, True, False, True), (False, False, True, True)])
def test_a_buried_sheet_of_the_points_own_part_is_pulled_back_only_when_allowed(
        overlap, loose, sockets, pulled):
    """The pull-back of a buried sheet of the point's own part (``reach.own`` all true):
    sphere A's wall buried in sphere B, a bone point 0.5 mm outside A's wall asks
    nothing, also inside two overlapping pieces of skin (a third sphere C round it:
    winding number 2, a toe's wall inside the next toe; pulled back there, CMU 07's
    toes kept 12 points under 2 mm against none), unless the point is a muscle's
    (``reach.loose``) or the wall is a socket's (the mouth's, ``sockets``): then the
    wall is asked back, away from the point (-x)."""
    from scipy.spatial import cKDTree

    from musclemotion.geometry.primitives import unit_sphere
    from musclemotion.skin.fit import Reach, clearance_asks, vertex_faces
    verts, faces = _two_spheres(0.010, 0.055, 0.050)
    n_a = len(verts) // 2
    if overlap:                                  # C: radius 49 mm about (56, 0, 0) mm
        s = unit_sphere(32, 48)
        faces = np.concatenate([faces, np.asarray(s.faces, dtype=np.int64) + len(verts)])
        verts = np.concatenate([verts, np.asarray(s.vertices, dtype=float) * 0.049
                                + [0.056, 0.0, 0.0]])
    p = np.array([[0.0105, 0.0, 0.0]])
    reach = Reach(home=np.array([0]), ok=np.ones((1, len(verts)), dtype=bool),
                  own=np.ones((1, len(verts)), dtype=bool), loose=np.array([loose]))
    sock = np.full(len(verts), sockets)
    ask, inside = clearance_asks(p, verts, faces, vertex_faces(faces, len(verts)), 0.0025,
                                 room=cKDTree(p), reach=reach, sockets=sock)
    assert inside[0] == 1.0
    moved = np.flatnonzero(np.linalg.norm(ask, axis=1) > 0)
    if not pulled:
        assert len(moved) == 0
        return
    assert len(moved) == 3 and np.all(moved < n_a)                     # A's nearest face
    size = np.linalg.norm(ask[moved], axis=1)
    np.testing.assert_allclose(ask[moved] / size[:, None], [[-1.0, 0.0, 0.0]] * 3, atol=0.1)
    np.testing.assert_allclose(size, 0.002, atol=0.0003)             # 2.5 - 0.5 mm


def test_ray_exit_matches_winding_numbers_along_the_ray():
    """:func:`ray_exit` (crossings of the skin) against winding numbers probed along each
    ray (:func:`winding_numbers`, solid angles): two overlapping spheres, rays from
    points inside both, in random directions."""
    from musclemotion.geometry.bones import winding_numbers
    from musclemotion.geometry.scene import Mesh
    from musclemotion.skin.fit import ray_exit
    verts, faces = _two_spheres(0.010, 0.012, 0.010)
    rng = np.random.default_rng(3)
    p = rng.uniform([-0.008, -0.006, -0.006], [0.016, 0.006, 0.006], size=(60, 3))
    mesh = Mesh(vertices=verts, faces=faces, normals=np.zeros_like(verts))
    w0 = winding_numbers(p, mesh)
    p, w0 = p[w0 > 0.5], np.round(w0[w0 > 0.5])
    d = rng.normal(size=(len(p), 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = ray_exit(p, d, 0.03, verts, faces)
    steps = np.arange(1, 61) * 0.0005
    w = winding_numbers((p[:, None] + steps[None, :, None] * d[:, None]).reshape(-1, 3),
                        mesh).reshape(len(p), -1)
    first = steps[np.argmax(w < 0.5, axis=1)]
    assert np.all(np.isfinite(t)) and len(p) > 20
    assert np.all((t <= first + 1e-9) & (t > first - 0.0005 - 1e-9))


def test_surface_depth_fine_finds_a_long_face_far_from_its_vertices():
    """The exact passes' nearest face (:func:`surface_depth` with ``fine``) against a
    brute-force search over every face: a fine sphere (1 cm) and one long face (0.6 m
    edges, as the overlapping toes stretch them) passing 1 mm from points 5 mm off the
    sphere, whose nearest vertices are all the sphere's."""
    from musclemotion.geometry.primitives import unit_sphere
    from musclemotion.skin.fit import closest_on_triangles, surface_depth, vertex_faces
    s = unit_sphere(32, 48)
    v = np.asarray(s.vertices, dtype=float) * 0.01
    f = np.asarray(s.faces, dtype=np.int64)
    big = np.array([[-0.3, 0.016, -0.3], [0.3, 0.016, -0.3], [0.0, 0.016, 0.4]])
    v = np.concatenate([v, big])
    f = np.concatenate([f, [[len(v) - 3, len(v) - 1, len(v) - 2]]])
    rng = np.random.default_rng(5)
    xz = rng.uniform(-0.004, 0.004, size=(20, 2))
    p = np.stack([xz[:, 0], np.full(20, 0.015), xz[:, 1]], axis=1)
    q = closest_on_triangles(p[:, None], v[f[:, 0]][None], v[f[:, 1]][None],
                             v[f[:, 2]][None])
    brute = np.sqrt(((q - p[:, None]) ** 2).sum(-1).min(axis=1))
    vf = vertex_faces(f, len(v))
    coarse, _ = surface_depth(p, v, f, vf, k=16)
    fine, face = surface_depth(p, v, f, vf, k=16, fine=True)
    assert np.all(np.abs(coarse) > brute + 0.003)            # the vertices' faces miss it
    np.testing.assert_allclose(np.abs(fine), brute, atol=1e-9)
    assert np.all(face == len(f) - 1)


def _thin_prism(half_angle_deg: float = 10.0, height: float = 0.05, n_z: int = 6):
    """A closed, outward-wound prism along z whose cross-section is an isosceles triangle
    with a sharp apex (edge along z at x = 0, y = ``height``), its sides split along z."""
    h = height * np.tan(np.radians(half_angle_deg))
    sec = np.array([[-h, 0.0], [h, 0.0], [0.0, height]])
    zs = np.linspace(-0.05, 0.05, n_z + 1)
    v = np.array([[x, y, z] for z in zs for x, y in sec])
    f = []
    for i in range(n_z):
        for a in range(3):
            b = (a + 1) % 3
            p0, p1, q0, q1 = 3 * i + a, 3 * i + b, 3 * (i + 1) + a, 3 * (i + 1) + b
            f += [[p0, q0, p1], [p1, q0, q1]]
    f += [[0, 2, 1], [3 * n_z, 3 * n_z + 1, 3 * n_z + 2]]
    f = np.array(f, dtype=np.int64)
    from musclemotion.geometry.bones import winding_numbers
    from musclemotion.geometry.scene import Mesh
    if winding_numbers(np.array([[0.0, 0.01, 0.0]]), Mesh(vertices=v, faces=f,
                                                          normals=np.zeros_like(v)))[0] < 0:
        f = f[:, ::-1].copy()
    return v, f


def test_surface_depth_pseudo_normal_gives_the_side_at_a_sharp_edge():
    """Beyond a thin wedge's sharp edge the nearest point is on the edge, shared by its
    two faces, and a point there may lie behind the plane of the one taken as nearest:
    ``pseudo`` flags exactly the points whose side by the pseudo-normal differs, so the
    sign flipped there matches the winding number (computed independently) everywhere,
    where the face's plane alone is wrong for some."""
    from musclemotion.geometry.bones import winding_numbers
    from musclemotion.geometry.scene import Mesh
    from musclemotion.skin.fit import surface_depth, vertex_faces
    v, f = _thin_prism()
    rng = np.random.default_rng(3)
    # round the apex edge (x = 0, y = 0.05), 0.5-4 mm from it, at every angle
    th = rng.uniform(0.0, 2 * np.pi, 400)
    r = rng.uniform(0.0005, 0.004, 400)
    p = np.stack([r * np.cos(th), 0.05 + r * np.sin(th), rng.uniform(-0.04, 0.04, 400)], 1)
    depth, _, flip = surface_depth(p, v, f, vertex_faces(f, len(v)), k=16, pseudo=True)
    w = winding_numbers(p, Mesh(vertices=v, faces=f, normals=np.zeros_like(v)))
    inside = w > 0.5
    assert 10 < inside.sum() < 100                         # the wedge is 20 deg wide
    plane = depth >= 0
    assert np.count_nonzero(plane != inside) > 0             # the plane alone: wrong here
    np.testing.assert_array_equal(plane != flip, inside)
