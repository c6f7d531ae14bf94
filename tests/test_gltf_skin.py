"""The skin in glTF: a mesh skinned to the same joint nodes as the skeleton, its
correction as sparse morph targets with a weights track.

The file is played back by the independent evaluator of ``test_gltf_helpers`` (morph
targets first, then skinning, as the glTF spec orders) and compared with the scene's own
skin.  Skins: the tests' capsule stand-in (``skin_standin.py``, a made-up bulge on the
sample's right arm) and, when installed, the real skin layer (``musclemotion.skin``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import skin_standin
from musclemotion.acclaim import read_amc, read_asf
from musclemotion.export import gltf as gltf_module
from musclemotion.export.gltf import (
    MAX_SKIN_MORPHS,
    MORPH_BUDGET_M,
    SKIN_ENCODE_BUDGET_M,
    SKIN_RMS_BUDGET_M,
    SKIN_VERTEX_BUDGET_M,
    SKIN_VERTEX_CAP_M,
    SkinMorphs,
    encode_skin_targets,
    export_skin_weights,
    quantized_weights,
    rest_corrections,
    skin_morphs,
    write_gltf,
)
from musclemotion.geometry.build import build_scene
from musclemotion.geometry.scene import DEFAULT_LAYERS
from musclemotion.sample import sample_paths
from test_gltf import _report_summary, _validate
from test_gltf_helpers import GltfFile


@pytest.fixture(scope="module")
def sample():
    asf, amc = sample_paths()
    sk = read_asf(asf)
    return sk, read_amc(amc, sk)


@pytest.fixture(scope="module")
def scene(sample):
    """Every 8th frame of the sample (120 frames), the stand-in skin on the right arm."""
    sk, mo = sample
    return skin_standin.with_skin(build_scene(sk, mo, frames=slice(0, None, 8),
                                              layers=DEFAULT_LAYERS))


def play(path, scene):
    """``([F, V, 3] played skin, [F, V, 3] played with the morph weights at zero, file)``
    at the scene's frame times."""
    f = GltfFile(path)
    node = next(i for i, n in enumerate(f.doc.nodes) if n.name == "skin")
    world = f.world_matrices(np.asarray(scene.times_s, dtype=np.float64))
    prim = f.doc.meshes[f.doc.nodes[node].mesh].primitives[0]
    weights = f.weights[node]
    morphed = f.mesh_vertices(node, weights) if prim.targets else None
    played = f.skinned_vertices(node, world, morphed)
    plain = f.skinned_vertices(node, world)
    return played, plain, f, node


def errors_mm(a, b):
    d = 1000.0 * np.linalg.norm(np.asarray(a, float) - np.asarray(b, float), axis=-1)
    return float(np.sqrt(np.mean(d ** 2))), float(d.max())


def test_played_back_skin_matches_ours(scene, tmp_path):
    out = tmp_path / "skin.glb"
    write_gltf(scene, out)
    played, plain, f, node = play(out, scene)
    rms, worst = errors_mm(played, scene.skin.vertices_m)
    corr = float(np.abs(scene.skin.correction_mm).max())
    extras = f.doc.nodes[node].extras
    print(f"stand-in: {extras}; played vs ours RMS {rms:.3f} mm, max {worst:.3f} mm; "
          f"correction up to {corr:.1f} mm")
    assert corr > 8.0                                   # there is a correction to carry
    assert rms <= 0.5 and worst <= 2.0
    assert 1 <= extras["morph_targets"] <= 32
    # skinning alone is exactly our LBS (16-bit weights, float32 numbers)
    assert errors_mm(plain, scene.skin.lbs_vertices_m)[1] < 0.02
    # the same joints: the skin's joints are the skeleton's joint nodes, by name
    skin = f.doc.skins[f.doc.nodes[node].skin]
    assert [f.doc.nodes[j].name for j in skin.joints] == list(scene.skin_binding.joint_names)
    assert set(skin.joints) <= set(f.doc.skins[0].joints)
    # sparse targets over the moving vertices only
    prim = f.doc.meshes[f.doc.nodes[node].mesh].primitives[0]
    acc = f.doc.accessors[prim.targets[0]["POSITION"]]
    assert acc.sparse is not None and acc.bufferView is None
    assert acc.sparse.count < acc.count


def test_without_morph_targets_the_correction_is_lost(scene, tmp_path):
    """skin_morphs=0 writes plain skinning: the played skin is then LBS, off by the
    whole correction (so the test above checks the targets, not luck)."""
    out = tmp_path / "plain.glb"
    write_gltf(scene, out, skin_morphs=0)
    played, _, f, node = play(out, scene)
    assert f.doc.nodes[node].extras["morph_targets"] == 0
    assert errors_mm(played, scene.skin.vertices_m)[1] > 8.0
    assert errors_mm(played, scene.skin.lbs_vertices_m)[1] < 0.02


def test_few_targets_bound_the_error_as_reported(scene, tmp_path):
    """With at most 2 targets the error grows, and the file reports it honestly."""
    out = tmp_path / "two.glb"
    write_gltf(scene, out, skin_morphs=2)
    played, _, f, node = play(out, scene)
    extras = f.doc.nodes[node].extras
    assert extras["morph_targets"] <= 2
    rms, worst = errors_mm(played, scene.skin.vertices_m)
    assert worst <= extras["morph_max_error_mm"] * 1.2 + 0.05


def test_rest_corrections_skin_back_to_the_final_surface(scene):
    """d = A^-1 c: skinning x_bind + d gives the final skin (independent per-vertex LBS
    in the stand-in)."""
    b, sk = scene.skin_binding, scene.skin
    d_active, active, clamped = rest_corrections(b, sk, scene.joint_rotations)
    d = np.zeros(sk.vertices_m.shape)
    d[:, active] = d_active
    assert 0 < len(active) < sk.vertices_m.shape[1]       # only where the bulge is
    moved = replace(b, bind_vertices_m=b.bind_vertices_m[None] + d)
    x = np.stack([skin_standin.lbs(replace(moved, bind_vertices_m=moved.bind_vertices_m[k]),
                                   scene.joint_rotations[k:k + 1],
                                   scene.joint_starts[k:k + 1])[0]
                  for k in range(0, scene.n_frames, 10)])
    assert clamped == 0
    assert np.abs(x - sk.vertices_m[::10]).max() < 1e-5


def test_rest_corrections_over_other_weights_skin_back_with_them(scene):
    """Written with other weights (as :func:`export_skin_weights` gives where LBS
    collapses), the rest-space correction is taken over that skinning: skinning
    ``x_bind + d`` with them (the stand-in's independent LBS) gives the final skin."""
    b, sk = scene.skin_binding, scene.skin
    w = np.asarray(b.weights, dtype=np.float64).copy()
    blended = np.flatnonzero(np.count_nonzero(w > 0, axis=1) > 1)[::3]
    w[blended] = 0.5 * w[blended] + 0.5 * np.eye(4)[np.argmax(w[blended], axis=1)]
    d_active, active, clamped = rest_corrections(b, sk, scene.joint_rotations, weights=w,
                                                 starts=scene.joint_starts)
    assert set(blended) <= set(active) and clamped == 0
    d = np.zeros(sk.vertices_m.shape)
    d[:, active] = d_active
    other = replace(b, weights=w.astype(np.float32))
    x = np.stack([skin_standin.lbs(replace(other, bind_vertices_m=b.bind_vertices_m + d[k]),
                                   scene.joint_rotations[k:k + 1],
                                   scene.joint_starts[k:k + 1])[0]
                  for k in range(0, scene.n_frames, 10)])
    assert np.abs(x - sk.vertices_m[::10]).max() < 1e-5


def test_export_weights_move_towards_the_heaviest_joint_where_lbs_collapses():
    """Two joints, a vertex blended 0.55 / 0.45 and one 0.9 / 0.1: as the second joint
    turns half a turn the first vertex's blended matrix nearly collapses (condition
    number far above the bound), so its weights move part of the way to the heavier
    joint, the least eighth that keeps the condition number (numpy's, Frobenius) within
    the bound in every frame; the other vertex keeps its weights."""
    from types import SimpleNamespace
    angles = np.linspace(0.0, np.radians(178.0), 30)
    c, s_ = np.cos(angles), np.sin(angles)
    rot = np.zeros((30, 2, 3, 3))
    rot[:, 0] = np.eye(3)
    rot[:, 1] = np.stack([np.stack([np.ones(30), 0 * c, 0 * c], -1),
                          np.stack([0 * c, c, -s_], -1), np.stack([0 * c, s_, c], -1)], 1)
    b = SimpleNamespace(joint_index=np.array([0, 1]),
                        joints=np.array([[0, 1, 0, 0], [1, 0, 0, 0]]),
                        weights=np.array([[0.55, 0.45, 0, 0], [0.9, 0.1, 0, 0]]),
                        bind_globals=np.tile(np.eye(4), (2, 1, 1)))
    out = export_skin_weights(b, rot, max_condition=10.0)

    def worst_cond(wv):
        a = wv[0] * rot[:, 0] + wv[1] * rot[:, 1]
        return max(np.linalg.cond(x, "fro") for x in a)

    assert worst_cond(b.weights[0]) > 10.0 and worst_cond(b.weights[1]) <= 10.0
    np.testing.assert_array_equal(out[1], b.weights[1])
    share = (out[0, 0] - 0.55) / 0.45
    assert share * 8 == pytest.approx(round(share * 8)) and 0 < share <= 1
    assert worst_cond(out[0]) <= 10.0
    less = (1 - (share - 1 / 8)) * b.weights[0] + (share - 1 / 8) * np.array([1, 0, 0, 0])
    assert worst_cond(less) > 10.0
    assert out[0].sum() == pytest.approx(1.0)


def test_quantized_weights_sum_to_one_exactly():
    rng = np.random.default_rng(1)
    w = rng.dirichlet(np.ones(4), 1000)
    w[::7, 2:] = 0.0
    q = quantized_weights(w)
    assert q.dtype == np.uint16 and np.all(q.astype(int).sum(axis=1) == 65535)
    assert np.abs(q / 65535.0 - w / w.sum(1, keepdims=True)).max() <= 3 / 65535


def test_khronos_validator_reports_no_errors(scene, tmp_path):
    out = tmp_path / "v.glb"
    write_gltf(scene, out)
    report = _validate(out)
    print(_report_summary(report))
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:10]
    assert report["info"]["hasMorphTargets"] is True


@pytest.fixture(scope="module")
def real(sample, tmp_path_factory):
    """1000 frames of the sample with skeleton, muscles and the real skin layer, written
    to glTF: ``(scene, path)``."""
    try:
        import musclemotion.skin  # noqa: F401
    except ImportError:
        pytest.skip("the skin layer (musclemotion.skin) is not installed")
    sk, mo = sample
    times = np.linspace(0.0, (mo.n_frames - 1) / mo.fps, 1000)
    scene = build_scene(sk, mo, times_s=times, layers=(*DEFAULT_LAYERS, "skin"))
    out = tmp_path_factory.mktemp("real") / "real.glb"
    write_gltf(scene, out)
    return scene, out


def test_real_skin_thousand_frames_under_10_mb_and_valid(real):
    """Measure 12's size: 5.96 MB measured on the CACHE_VERSION 17 bind with the vertex
    budget up to the worst vertex's and the storing threshold refined (6.02 before); 6.04 MB on the
    CACHE_VERSION 16 bind (81 int8 / int16
    targets: 80 and the weights' offsets, each vertex keeping only those it needs, 16-bit
    weights; 7.35 MB on the v14 bind when every target was kept wherever it moved a
    vertex by 0.1 mm, with float32 weights; the fast skin's volume step moves 6,617
    vertices: 11.88 MB with float32 targets, 6.70 MB before the step)."""
    _assert_small_and_valid(real[1], "real skin, 1000 frames with skeleton and muscles")


def _assert_small_and_valid(out, what: str) -> None:
    """The glTF file ``out`` is at most 10 MB and the validator reports no error."""
    size = out.stat().st_size
    report = _validate(out)
    print(f"{what}: {size / 1e6:.2f} MB; {_report_summary(report)}")
    assert size <= 10e6
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:10]


def _real_played(real):
    scene, out = real
    every = slice(None, None, 25)
    played, _, f, node = play(out, replace(scene, times_s=scene.times_s[every]))
    rms, worst = errors_mm(played, scene.skin.vertices_m[every])
    print(f"real skin played back: {f.doc.nodes[node].extras}; RMS {rms:.3f} mm, "
          f"max {worst:.3f} mm; correction up to "
          f"{np.abs(scene.skin.correction_mm).max():.1f} mm")
    return rms, worst, f.doc.nodes[node].extras


def test_real_skin_plays_back_within_half_a_millimetre_rms(real):
    rms, _, extras = _real_played(real)
    assert extras["morph_targets"] >= 1
    assert rms <= 0.5


def test_real_skin_plays_back_within_2_mm_everywhere(real):
    """Measured with fast's volume step (6,617 vertices move): 0.699 mm max played back
    at these 40 frames (RMS 0.152 mm), 80 int8 / int16 targets and the offsets', each
    vertex keeping those it needs to stay within 1 mm (rest space 1.01 mm, RMS 0.22 mm
    over the moving vertices; CACHE_VERSION 16 bind), on 1000 frames of the sample's real
    skin, whose correction reaches 39.2 mm; 0.542 mm (RMS 0.008 mm) when every target was
    kept wherever it moved a vertex by 0.1 mm; 0.774 mm with 64 float32 targets; before
    the step, on the closer bind (909 vertices anchored), 0.400 mm (RMS 0.004 mm, 60
    targets; 2.74 mm at the old cap of 32)."""
    _, worst, _ = _real_played(real)
    assert worst <= 2.0


def _targets(f, node):
    prim = f.doc.meshes[f.doc.nodes[node].mesh].primitives[0]
    return [f.doc.accessors[t["POSITION"] if isinstance(t, dict) else t.POSITION]
            for t in prim.targets]


def test_stored_targets_play_the_truncated_correction_within_their_budget(scene):
    """int8 / int16 targets over the vertices that matter, with thinned weights, play
    ``sum_k w_k T_k`` (the SVD's targets, float64) in rest space within the reported
    error, itself within the budget: checked by decoding what is stored."""
    b, sk = scene.skin_binding, scene.skin
    morphs = skin_morphs(b, sk, scene.joint_rotations)
    n_v = len(b.bind_vertices_m)
    enc = encode_skin_targets(morphs, n_v, scene.times_s)
    exact = np.zeros((scene.n_frames, n_v, 3))
    exact[:, morphs.active] = np.einsum("fk,kav->fav", morphs.weights, morphs.targets)
    dec = np.stack([t.decoded(n_v) for t in enc.targets])
    t32 = scene.times_s.astype(np.float32).astype(np.float64)
    w = np.stack([np.interp(t32, t32[enc.keys], enc.weights[enc.keys, k].astype(np.float32))
                  for k in range(len(enc.targets))], axis=1)
    played = np.einsum("fk,kvi->fvi", w, dec)
    worst = float(np.linalg.norm(played - exact, axis=-1).max())
    print(f"stand-in: {len(enc.targets)} targets, {sum(t.n_bytes for t in enc.targets)} "
          f"bytes, {len(enc.keys)} of {scene.n_frames} weight keys; played change "
          f"{1000 * worst:.4f} mm (reported {1000 * enc.error_m:.4f})")
    assert worst <= enc.error_m + 1e-7
    assert enc.error_m <= SKIN_ENCODE_BUDGET_M
    # every weight within Blender's default shape-key range (it clamps to it)
    assert enc.weights.min() >= 0.0 and enc.weights.max() <= 1.0
    assert all(t.component in (5120, 5122) for t in enc.targets)
    # fewer bytes than float32 over the moved vertices (12 + 2 bytes each a target)
    assert sum(t.n_bytes for t in enc.targets) < 0.6 * 14 * morphs.targets[:, :, 0].size


def test_small_targets_are_int8_and_still_vertices_left_out():
    """Three made-up targets over 1000 of 2000 vertices: one moving 50 mm (int16), one
    0.2 mm at most (int8: its rounding is 0.8 um), one that moves only 10 vertices by
    more than a micrometre (sparse over those)."""
    rng = np.random.default_rng(3)
    n_a, n_f = 1000, 50
    targets = rng.normal(size=(3, n_a, 3))
    targets[2, 10:] *= 1e-9
    targets /= np.linalg.norm(targets.reshape(3, -1), axis=1)[:, None, None]
    gains = np.array([0.05, 2e-4, 0.02]) / np.abs(targets).max(axis=(1, 2))
    weights = np.sin(np.linspace(0, 3, n_f))[:, None] * gains[None]
    morphs = SkinMorphs(targets, np.arange(0, 2 * n_a, 2), weights, 0.0, 0)
    enc = encode_skin_targets(morphs, 2 * n_a, np.linspace(0.0, 1.0, n_f))
    big, small, local = enc.targets
    assert big.component == 5122 and small.component == 5120
    assert local.indices is not None and len(local.indices) == 10
    assert np.all(local.indices == np.arange(0, 20, 2))
    assert enc.error_m <= SKIN_ENCODE_BUDGET_M


def _made_up_correction(seed: int = 5, n_f: int = 200, n_a: int = 600, rank: int = 40):
    """``(m [F, 3A], weights [F, K], targets [K, 3A])``: a made-up rest-space correction
    (metres) of ``rank`` smooth components, each on its own random share of the
    vertices and falling off by 0.83 a component, plus 0.1 mm of noise, truncated by SVD
    to K = rank // 2 (so the truncation leaves more than :data:`SKIN_VERTEX_BUDGET_M` at
    some vertices: 1.44 mm)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_f)
    basis = np.stack([np.sin((k + 1) * np.pi * t + rng.uniform(0, 6)) for k in range(rank)],
                     axis=1)                                                   # [F, r]
    coef = rng.normal(size=(rank, 3 * n_a)) * 0.01 * 0.83 ** np.arange(rank)[:, None]
    coef *= rng.random((rank, n_a)).repeat(3, axis=1) < 0.4
    m = basis @ coef + rng.normal(scale=0.1e-3 / np.sqrt(3), size=(n_f, 3 * n_a))
    u, s, vt = np.linalg.svd(m, full_matrices=False)
    k = rank // 2
    return m, u[:, :k] * s[:k], vt[:k]


def test_sparse_supports_go_up_to_the_worst_vertex_not_beyond():
    """Each vertex keeps only the coefficients it needs: with the budget raised to what
    the truncation leaves at its worst vertex (at most SKIN_VERTEX_CAP_M), the largest
    error is the same as with the fixed budget (the worst vertex sets it either way,
    measured independently) and fewer coefficients are kept (the RMS budget, checked
    below, left out of it)."""
    m, weights, targets = _made_up_correction()
    n_f, n_a = m.shape[0], m.shape[1] // 3
    fixed = gltf_module._sparse_supports(m, weights, targets, cap_m=0.0, rms_m=1.0,
                                         n_vertices=2 * n_a)
    raised = gltf_module._sparse_supports(m, weights, targets, rms_m=1.0,
                                          n_vertices=2 * n_a)
    floor = float(np.linalg.norm((m - weights @ targets).reshape(n_f, n_a, 3),
                                 axis=2).max())
    assert SKIN_VERTEX_BUDGET_M < floor < SKIN_VERTEX_CAP_M       # the case in question
    for out, q, worst, rms in (fixed, raised):
        r = np.linalg.norm((m - q @ out).reshape(n_f, n_a, 3), axis=2)
        assert worst == pytest.approx(float(r.max()), rel=1e-9)
        assert rms == pytest.approx(float(np.sqrt(np.sum(r ** 2) / (n_f * 2 * n_a))),
                                    rel=1e-9)
        assert worst <= floor + 1.1e-5
    kept_fixed = np.count_nonzero(fixed[0])
    kept_raised = np.count_nonzero(raised[0])
    print(f"made up: truncation leaves {1000 * floor:.3f} mm; coefficients kept "
          f"{kept_fixed // 3} at 1 mm, {kept_raised // 3} raised; RMS "
          f"{1000 * fixed[3]:.3f} -> {1000 * raised[3]:.3f} mm")
    assert kept_raised < 0.9 * kept_fixed
    assert raised[2] == pytest.approx(fixed[2], abs=1.1e-5)


def test_sparse_supports_rms_is_over_every_skin_vertex():
    """The RMS budget is measure 12's: over every vertex of the skin and frame, the
    vertices without a correction counting as exact."""
    m, weights, targets = _made_up_correction(seed=6)
    n_a = m.shape[1] // 3
    _, _, _, rms_a = gltf_module._sparse_supports(m, weights, targets, rms_m=1.0)
    _, _, _, rms_all = gltf_module._sparse_supports(m, weights, targets, rms_m=1.0,
                                                    n_vertices=4 * n_a)
    assert rms_all == pytest.approx(rms_a / 2.0, rel=1e-9)
    # within the budget: cut (and so more coefficients kept) when over it
    out, q, _, rms = gltf_module._sparse_supports(m, weights, targets)
    out_free, _, _, rms_free = gltf_module._sparse_supports(m, weights, targets, rms_m=1.0)
    print(f"made up: RMS {1000 * rms_free:.3f} mm free, {1000 * rms:.3f} mm within "
          f"{1000 * SKIN_RMS_BUDGET_M:.1f}")
    assert rms_free > SKIN_RMS_BUDGET_M >= rms
    assert np.count_nonzero(out) > np.count_nonzero(out_free)


def test_refined_tau_stores_fewer_bytes_within_the_same_budget(scene, monkeypatch):
    """Refining the storing threshold between the halving's last two values
    (TAU_REFINE_STEPS) keeps the played change within the budget (measured by decoding
    what is stored) and stores no more bytes than the halving alone."""
    b, sk = scene.skin_binding, scene.skin
    morphs = skin_morphs(b, sk, scene.joint_rotations)
    n_v = len(b.bind_vertices_m)
    exact = np.zeros((scene.n_frames, n_v, 3))
    exact[:, morphs.active] = np.einsum("fk,kav->fav", morphs.weights, morphs.targets)
    sizes = []
    for steps in (0, gltf_module.TAU_REFINE_STEPS):
        monkeypatch.setattr(gltf_module, "TAU_REFINE_STEPS", steps)
        enc = encode_skin_targets(morphs, n_v, scene.times_s)
        dec = np.stack([t.decoded(n_v) for t in enc.targets])
        played = np.einsum("fk,kvi->fvi", enc.weights, dec)          # at the keys' frames
        worst = float(np.linalg.norm(played - exact, axis=-1)[enc.keys].max())
        assert worst <= enc.error_m + 1e-7 and enc.error_m <= SKIN_ENCODE_BUDGET_M
        sizes.append(sum(t.n_bytes for t in enc.targets) + enc.weights.shape[1]
                     * len(enc.keys) * (2 if enc.uint16 else 4))
    print(f"stand-in: {sizes[0]} bytes at the halving's tau, {sizes[1]} refined")
    assert sizes[1] <= sizes[0]


def test_weights_crossing_zero_or_past_one_play_within_zero_and_one():
    """Made-up targets whose weights change sign (the SVD's do) and one whose weight
    reaches 1.6 (a 1.6 m displacement): stored, every weight is in [0, 1] (Blender keeps
    shape keys there), an offset target carries the shifts, and the played rest-space
    displacement is the exact one within the reported error."""
    rng = np.random.default_rng(5)
    n_a, n_f, n_v = 300, 40, 700
    targets = rng.normal(size=(3, n_a, 3))
    targets /= np.abs(targets).max(axis=(1, 2))[:, None, None]
    t = np.linspace(0.0, 2.0 * np.pi, n_f)
    weights = np.column_stack([0.03 * np.sin(t), -0.01 + 0.004 * np.cos(2 * t),
                               0.2 + 1.4 * np.sin(t / 2)])
    active = np.arange(n_a) * 2
    morphs = SkinMorphs(targets, active, weights, 0.0, 0)
    enc = encode_skin_targets(morphs, n_v, np.linspace(0.0, 1.0, n_f))
    assert enc.weights.min() >= 0.0 and enc.weights.max() <= 1.0
    assert len(enc.targets) == 5              # 3, one more copy of the third, the offset
    dec = np.stack([tg.decoded(n_v) for tg in enc.targets])
    w = np.stack([np.interp(np.arange(n_f), enc.keys, enc.weights[enc.keys, k])
                  for k in range(len(enc.targets))], axis=1)
    played = np.einsum("fk,kvi->fvi", w, dec)[:, active]
    exact = np.einsum("fk,kai->fai", weights, targets)
    worst = float(np.linalg.norm(played - exact, axis=-1).max())
    assert worst <= enc.error_m + 1e-7 and enc.error_m <= SKIN_ENCODE_BUDGET_M


@pytest.fixture(scope="module")
def real_high(sample, tmp_path_factory):
    """200 frames of the sample with skeleton, muscles and the real skin in quality
    ``high`` (its joint and contact correction moves most of the skin, not only what
    rides on the bellies), written to glTF: ``(scene, path)``."""
    try:
        import musclemotion.skin  # noqa: F401
    except ImportError:
        pytest.skip("the skin layer (musclemotion.skin) is not installed")
    sk, mo = sample
    times = np.linspace(0.0, (mo.n_frames - 1) / mo.fps, 200)
    scene = build_scene(sk, mo, times_s=times, layers=(*DEFAULT_LAYERS, "skin"),
                        skin_quality="high")
    out = tmp_path_factory.mktemp("high") / "high.glb"
    write_gltf(scene, out)
    return scene, out


def test_high_quality_skin_plays_back_within_budget_and_valid(real_high):
    """``--skin-quality high``: every frame played back (morph targets, then skinning)
    within 0.5 mm RMS and 2 mm of our skin, within what the file reports (truncation
    plus storing, rest space, which skinning does not enlarge), stored as normalized
    int8 / int16 targets; the validator reports no errors."""
    scene, out = real_high
    played, _, f, node = play(out, scene)
    rms, worst = errors_mm(played, scene.skin.vertices_m)
    extras = f.doc.nodes[node].extras
    size = out.stat().st_size
    print(f"high, 200 frames: {size / 1e6:.2f} MB, {extras}; played back RMS {rms:.4f} mm, "
          f"max {worst:.3f} mm; correction up to "
          f"{np.abs(scene.skin.correction_mm).max():.1f} mm")
    assert rms <= 0.5 and worst <= 2.0
    assert worst <= extras["morph_max_error_mm"] + extras["morph_encoding_error_mm"] + 0.02
    accs = _targets(f, node)
    assert {a.componentType for a in accs} <= {5120, 5122}
    assert all(a.normalized for a in accs)
    report = _validate(out)
    print(_report_summary(report))
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:10]


def test_budget_is_what_the_targets_are_cut_to():
    assert 0 < MORPH_BUDGET_M < 2e-3        # leaves room for float32 and weight rounding


def test_cli_convert_writes_the_skin(tmp_path, monkeypatch):
    """``musclemotion convert ... OUT.glb --layers bones,skin --skin-morphs 8`` (the real
    skin layer, or the stand-in when it is not installed)."""
    from musclemotion.cli.main import main
    skin_standin.install(monkeypatch)
    asf, amc = sample_paths()
    out = tmp_path / "cli.glb"
    rc = main(["convert", str(asf), str(amc), "-o", str(out), "--frames", "0:40",
               "--layers", "bones,skin", "--skin-morphs", "8"])
    assert rc == 0
    f = GltfFile(out)
    node = next(n for n in f.doc.nodes if n.name == "skin")
    assert node.extras["morph_targets"] <= 8
    assert len(f.doc.skins) == 2
    assert not any(isinstance(n.extras, dict) and n.extras.get("layer") == "muscles"
                   for n in f.doc.nodes)
    assert main(["convert", str(asf), str(amc), "-o", str(tmp_path / "x.glb"),
                 "--skin-morphs", str(MAX_SKIN_MORPHS + 1)]) == 2


@pytest.fixture(scope="module")
def cmu_skin(asfamc_dir, tmp_path_factory):
    """The first 1000 frames of CMU 05_02 (the dance: arms raised past the head, the
    humerus half a turn against the thorax, where plain LBS collapses the armpit) with
    skeleton, muscles and the real skin (fast), written to glTF: ``(scene, path)``."""
    return _cmu_05_02_glb(asfamc_dir, tmp_path_factory, "fast")


def _cmu_05_02_glb(asfamc_dir, tmp_path_factory, quality: str):
    """CMU 05_02's first 1000 frames with skeleton, muscles and the skin of ``quality``,
    written to glTF (skipped where the skin layer or the take is absent)."""
    try:
        import musclemotion.skin  # noqa: F401
    except ImportError:
        pytest.skip("the skin layer (musclemotion.skin) is not installed")
    d = asfamc_dir / "cmu-via-cyrochak-CSCI-4611"
    if not (d / "05_02.amc").is_file():
        pytest.skip("CMU 05_02 is not in the shared data set")
    sk = read_asf(d / "05.asf")
    scene = build_scene(sk, read_amc(d / "05_02.amc", sk), frames=slice(0, 1000),
                        layers=(*DEFAULT_LAYERS, "skin"), skin_quality=quality)
    out = tmp_path_factory.mktemp(f"cmu_skin_{quality}") / f"05_02_{quality}.glb"
    write_gltf(scene, out)
    return scene, out


def test_cmu_skin_plays_back_within_2_mm_where_lbs_collapses(cmu_skin):
    """Every 5th frame and the frames where the armpits collapse (560-562) played back
    within 0.5 mm RMS and 2 mm: measured RMS 0.243 mm, max 1.34 mm at these frames (0.188
    / 1.30 mm before each vertex's budget went up to the worst vertex's), each
    vertex keeping only the targets it needs (RMS 0.018 mm, max 1.36 mm over all 1000
    frames when every target was kept wherever it moved a vertex by 0.1 mm; re-weighted
    export, 127 targets by reweighted truncation; 27.7 mm at the collapse before the
    re-weighting, 3.3 mm with the plain SVD's 127 targets)."""
    scene, out = cmu_skin
    frames = np.union1d(np.arange(0, scene.n_frames, 5), [560, 561, 562])
    played, _, f, node = play(out, replace(scene, times_s=scene.times_s[frames]))
    rms, worst = errors_mm(played, scene.skin.vertices_m[frames])
    extras = f.doc.nodes[node].extras
    print(f"CMU 05_02 skin played back: {extras}; RMS {rms:.3f} mm, max {worst:.3f} mm")
    assert extras["reweighted_vertices"] > 0 and extras["morph_clamped_vertices"] == 0
    assert rms <= 0.5 and worst <= 2.0


def test_cmu_skin_thousand_frames_under_10_mb_and_valid(cmu_skin):
    """Measure 12's size on a real take with skeleton, muscles and the fast skin: CMU
    05_02's correction is far less low-rank than the sample's (127 targets); each vertex
    keeps only the targets it needs: 9.18 MB measured (9.32 MB before the vertex budget
    went up to the worst vertex's and the storing threshold was refined; the high skin
    10.23 MB, a miss: benchmarks/bench_gltf_skin.py), validator 0 errors (12.67 MB when
    every target was kept wherever it moved a vertex by 0.1 mm, with float32 weights; the
    muscles' animation, within 1e-5 m, is about 6.6 MB of it)."""
    _assert_small_and_valid(cmu_skin[1], "CMU 05_02 with the skin, 1000 frames")
