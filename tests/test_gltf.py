"""glTF export: read back with an independent evaluator, the Khronos validator, sizes.

The evaluator (tests/test_gltf_helpers.py) samples the file's animation and composes
node transforms from the glTF spec; every check compares against the Scene written.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from musclemotion.errors import MusclemotionError
from musclemotion.export.gltf import write_gltf
from test_gltf_helpers import NAMES, GltfFile, make_scene

JS = Path(__file__).resolve().parent / "js"
TOL_M = 1e-5


def _joint_position_nodes(f: GltfFile, scene) -> list[int]:
    """For each scene joint, the node whose origin is its end point (its end node, else
    the node of a child, which starts there)."""
    out = []
    for j, name in enumerate(scene.joint_names):
        end = [i for i, n in enumerate(f.doc.nodes) if n.name == f"{name}_end"]
        if end:
            out.append(end[0])
        else:
            kids = np.flatnonzero(scene.joint_parents == j)
            out.append(f.node_index(scene.joint_names[kids[0]]))
    return out


def _check_round_trip(path: Path, scene, layers=None) -> dict[str, float]:
    """Worst errors (metres) over all frames of joints, muscle centres/axes, vertices."""
    f = GltfFile(path)
    jnodes = [f.node_index(n) for n in scene.joint_names]
    pnodes = _joint_position_nodes(f, scene)
    by_part = {n.extras["part"]: i for i, n in enumerate(f.doc.nodes)
               if isinstance(n.extras, dict) and "part" in n.extras}
    parts = [p for p in scene.parts if layers is None or p.layer in layers]
    assert set(by_part) == {p.name for p in parts}
    worst = dict.fromkeys(("starts", "rotations", "positions", "centres", "axes", "verts"),
                          0.0)
    # at each frame's time as a glTF file can hold it (float32 seconds): between two
    # float32 neighbours a fast joint turns by ~1e-5 rad at 5 s (~1e-6 m at the hand)
    times = scene.times_s.astype(np.float32).astype(np.float64)
    for lo in range(0, len(times), 250):  # chunks of frames, all at once
        sl = slice(lo, lo + 250)
        w = f.world_matrices(times[sl])                                  # [T, N, 4, 4]
        weights = f.weights
        worst["starts"] = max(worst["starts"], np.abs(
            w[:, jnodes][..., :3, 3] - scene.joint_starts[sl]).max())
        worst["rotations"] = max(worst["rotations"], np.abs(
            w[:, jnodes][..., :3, :3] - scene.joint_rotations[sl]).max())
        worst["positions"] = max(worst["positions"], np.abs(
            w[:, pnodes][..., :3, 3] - scene.joint_positions[sl]).max())
        for p in parts:
            i = by_part[p.name]
            want = (np.einsum("fij,fvj->fvi", p.rotation[sl],
                              p.mesh.vertices[None] * p.scale[sl][:, None, :])
                    + p.translation[sl][:, None, :])
            if f.doc.nodes[i].skin is not None:
                got = f.skinned_vertices(i, w)
            else:
                m = w[:, i]
                local = f.mesh_vertices(i, weights[i])
                if local.ndim == 2:
                    local = np.broadcast_to(local, (len(m), *local.shape))
                got = np.einsum("fij,fvj->fvi", m[:, :3, :3], local) + m[:, None, :3, 3]
                # centre and semi-axes (columns of R diag(s): direction times length): the
                # node's matrix, or with morph targets (which move the mesh inside its
                # node) the affine map that takes our mesh onto the played-back vertices
                if f.doc.meshes[f.doc.nodes[i].mesh].primitives[0].targets:
                    v1 = np.column_stack([p.mesh.vertices, np.ones(len(p.mesh.vertices))])
                    coef = np.linalg.pinv(v1) @ got                      # [T, 4, 3]
                    lin, centre = np.swapaxes(coef[:, :3], 1, 2), coef[:, 3]
                else:
                    lin, centre = m[:, :3, :3], m[:, :3, 3]
                worst["centres"] = max(worst["centres"],
                                       np.abs(centre - p.translation[sl]).max())
                # (muscle primitives are unit sized: R diag(s) columns are metres)
                if p.layer == "muscles":
                    axes = p.rotation[sl] * p.scale[sl][:, None, :]
                    worst["axes"] = max(worst["axes"], np.abs(lin - axes).max())
            worst["verts"] = max(worst["verts"], np.abs(got - want).max())
    return worst


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_round_trip_reproduces_every_frame(tmp_path, suffix):
    scene = make_scene(n_frames=30)
    out = tmp_path / f"take{suffix}"
    write_gltf(scene, out)
    worst = _check_round_trip(out, scene)
    print({k: f"{v:.2e}" for k, v in worst.items()})
    for key in ("starts", "positions", "centres", "verts"):
        assert worst[key] < TOL_M, (key, worst[key])
    assert worst["axes"] < TOL_M and worst["rotations"] < 1e-5


def test_structure_skin_tracks_materials(tmp_path):
    scene = make_scene(n_frames=20)
    out = tmp_path / "take.glb"
    write_gltf(scene, out)
    f = GltfFile(out)
    doc = f.doc
    skin = doc.skins[0]
    # one joint node per scene joint, plus end nodes for bones without a child
    leaves = [n for j, n in enumerate(NAMES) if not np.any(scene.joint_parents == j)]
    joint_names = [doc.nodes[i].name for i in skin.joints]
    assert joint_names == list(NAMES) + [f"{n}_end" for n in leaves]
    # inverse bind matrices invert the rest pose: identity rotations, rest offsets summed
    ibm = f.accessor(skin.inverseBindMatrices)
    rest = np.zeros((len(NAMES), 3))
    rest[0] = scene.joint_starts[0, 0]
    for j in range(1, len(NAMES)):
        p = scene.joint_parents[j]
        parent_offset = scene.joint_starts[0, j] - scene.joint_starts[0, p]
        local = scene.joint_rotations[0, p].T @ parent_offset
        rest[j] = rest[p] + local
    np.testing.assert_allclose(ibm[:len(NAMES), :3, :3], np.broadcast_to(np.eye(3),
                               (len(NAMES), 3, 3)), atol=1e-7)
    np.testing.assert_allclose(ibm[:len(NAMES), :3, 3], -rest, atol=1e-6)
    # animation: one shared time input; a rotation track per animated joint, root translation
    anim = doc.animations[0]
    inputs = {s.input for s in anim.samplers}
    assert len(inputs) == 1
    np.testing.assert_allclose(f.accessor(inputs.pop())[:, 0], scene.times_s, atol=1e-6)
    tracked = {(doc.nodes[c.target.node].name, c.target.path) for c in anim.channels}
    for name in NAMES:
        if name != "lowerback":  # it has no rotation of its own: constant, dropped
            assert (name, "rotation") in tracked
    assert ("lowerback", "rotation") not in tracked
    assert ("root", "translation") in tracked
    assert not any(p == "translation" and n in NAMES[1:] for n, p in tracked)
    # muscles: own nodes named after muscle, side, segment; shared unit sphere mesh
    muscles = [n for n in doc.nodes if n.name.startswith("muscle-") and n.mesh is not None]
    assert sorted(n.name for n in muscles) == sorted(
        p.name.replace("/", "-") for p in scene.parts if p.layer == "muscles")
    assert len({doc.meshes[n.mesh].primitives[0].attributes.POSITION for n in muscles}) == 1
    for n in muscles:   # a scale track on its node or the node that moves it, or weights
        assert ((n.name, "scale") in tracked or (f"{n.name}-move", "scale") in tracked
                or (n.name, "weights") in tracked)
    # a belly fixed in its bone's frame (it only swells) hangs under that joint's node,
    # with no translation/rotation tracks; a sliding one carries its translation in morph
    # weights (its node, under a "-move" node that turns and scales it, has no
    # translation track): its mesh has targets of one constant displacement along one
    # axis each
    m0 = f.node_index("muscle-right-biceps_0-0")
    assert m0 in doc.nodes[f.node_index("rhumerus")].children
    assert {("muscle-right-biceps_0-0", "translation"),
            ("muscle-right-biceps_0-0", "rotation")}.isdisjoint(tracked)
    m1 = f.node_index("muscle-left-biceps_1-0")
    move = doc.nodes[f.parent[m1]].name
    assert move == "muscle-left-biceps_1-0-move"
    assert not any(p == "translation" and n in (move, "muscle-left-biceps_1-0")
                   for n, p in tracked)
    assert {(move, "rotation"), ("muscle-left-biceps_1-0", "weights")} <= tracked
    # (its changing scale: on the move node, or stretch targets: see
    # test_belly_scale_rides_on_stretch_targets)
    targets = doc.meshes[doc.nodes[m1].mesh].primitives[0].targets
    moves = [d for d in (f.accessor(t["POSITION"] if isinstance(t, dict) else t.POSITION)
                         for t in targets) if np.all(d == d[:1])]
    assert 1 <= len(moves) <= 3
    for d in moves:
        assert np.count_nonzero(d[0]) == 1
    # bones and sticks are skinned with weight 1 to their joint
    for part in ("bone-rhumerus", "stick-lhumerus"):
        node = doc.nodes[f.node_index(part)]
        assert node.skin == 0 and node.mesh is not None
        prim = doc.meshes[node.mesh].primitives[0]
        np.testing.assert_array_equal(f.accessor(prim.attributes.WEIGHTS_0),
                                      np.tile([1, 0, 0, 0], (len(f.accessor(
                                          prim.attributes.POSITION)), 1)))
        joint = node.extras["joint"]
        assert {doc.nodes[skin.joints[k]].name for k in
                f.accessor(prim.attributes.JOINTS_0)[:, 0].astype(int)} == {joint}
    # materials per tissue, PBR metallic-roughness
    mats = {m.name: m for m in doc.materials}
    assert {"bone", "muscle", "tendon", "stick"} == set(mats)
    red = mats["muscle"].pbrMetallicRoughness.baseColorFactor
    assert red[0] > 2 * red[1] and red[0] > 2 * red[2]
    for m in mats.values():
        assert m.pbrMetallicRoughness.metallicFactor == 0.0


def test_compact_tracks_int16_rotations_morph_lengths_shared(tmp_path):
    """Small parts get int16 rotations (within the budget), a tendon's changing length
    rides on a morph weight, identical tracks share one accessor -- and the geometry is
    still the scene's (within the budget for the int16 part)."""
    from musclemotion.export.gltf import QUANTIZE_BUDGET_M
    scene = make_scene(n_frames=30)
    twin = next(p for p in scene.parts if p.name == "tendon/right/biceps_0/proximal/0")
    scene = dataclasses.replace(scene, parts=(*scene.parts, dataclasses.replace(
        twin, name="tendon/right/biceps_0/proximal/1")))           # an identical twin
    out = tmp_path / "c.glb"
    write_gltf(scene, out)
    f = GltfFile(out)
    doc, anim = f.doc, f.doc.animations[0]

    def channel(node_name, path):
        i = f.node_index(node_name)
        return next(c for c in anim.channels if c.target.node == i and c.target.path == path)

    rot = doc.accessors[anim.samplers[channel("tendon-right-biceps_0-proximal-0",
                                              "rotation").sampler].output]
    assert rot.componentType == 5122 and rot.normalized            # SHORT, normalized
    # under a tight budget the big muscle's int16 rounding moves it too far: float32
    tight = tmp_path / "tight.glb"
    write_gltf(scene, tight, quantize_m=1e-6)
    ft = GltfFile(tight)
    i = ft.node_index("muscle-left-biceps_1-0")
    big = next(ft.doc.accessors[ft.doc.animations[0].samplers[c.sampler].output]
               for c in ft.doc.animations[0].channels
               if c.target.node == i and c.target.path == "rotation")
    assert big.componentType == 5126
    assert _check_round_trip(tight, scene)["verts"] <= 1e-6 + 1e-7
    tendon = f.node_index("tendon-right-biceps_0-distal-0")
    assert doc.meshes[doc.nodes[tendon].mesh].primitives[0].targets
    paths = {c.target.path for c in anim.channels if c.target.node == tendon}
    assert "weights" in paths and "scale" not in paths
    a, b = (channel(f"tendon-right-biceps_0-proximal-{k}", "rotation") for k in (0, 1))
    assert a.sampler == b.sampler
    worst = _check_round_trip(out, scene)
    assert worst["verts"] <= QUANTIZE_BUDGET_M + 1e-7
    # without quantisation every rotation is float32 and the error is float rounding only
    write_gltf(scene, out, quantize_m=None)
    f = GltfFile(out)
    assert all(f.doc.accessors[s.output].componentType == 5126
               for s in f.doc.animations[0].samplers)
    assert _check_round_trip(out, scene)["verts"] < 1e-6


def test_normals_are_int8_within_half_a_degree(tmp_path):
    """Normals are normalized int8 (KHR_mesh_quantization, declared required): each
    decoded normal within 0.5 degrees of the part mesh's exact unit normal."""
    scene = make_scene(n_frames=10)
    out = tmp_path / "take.glb"
    write_gltf(scene, out)
    f = GltfFile(out)
    assert "KHR_mesh_quantization" in f.doc.extensionsRequired
    checked = 0
    for part in scene.parts:
        if part.layer != "muscles":
            continue
        prim = f.doc.meshes[f.doc.nodes[f.node_index(part.name.replace("/", "-"))].mesh
                            ].primitives[0]
        acc = f.doc.accessors[prim.attributes.NORMAL]
        assert acc.componentType == 5120 and acc.normalized
        got = f.accessor(prim.attributes.NORMAL)
        exact = np.asarray(part.mesh.normals, float)
        exact /= np.linalg.norm(exact, axis=1, keepdims=True)
        cos = np.sum(got * exact, axis=1) / np.linalg.norm(got, axis=1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.5
        checked += 1
    assert checked


def test_layers_select_parts(tmp_path):
    scene = make_scene(n_frames=10)
    out = tmp_path / "m.glb"
    write_gltf(scene, out, layers=["muscles"])
    worst = _check_round_trip(out, scene, layers=["muscles"])
    assert worst["verts"] < TOL_M
    f = GltfFile(out)
    assert not any(n.name.startswith(("bone-", "tendon-", "stick-")) for n in f.doc.nodes)
    with pytest.raises(MusclemotionError, match="unknown layer"):
        write_gltf(scene, tmp_path / "x.glb", layers=["hair"])


def test_keep_constant_tracks_gives_same_geometry(tmp_path):
    scene = make_scene(n_frames=8)
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    # float rotations in both, so the comparison sees the dropped tracks alone
    write_gltf(scene, a, quantize_m=None)
    write_gltf(scene, b, keep_constant_tracks=True, quantize_m=None)
    fa, fb = GltfFile(a), GltfFile(b)
    assert len(fb.doc.animations[0].channels) > len(fa.doc.animations[0].channels)
    for t in scene.times_s:
        np.testing.assert_allclose(fa.world_matrices(t), fb.world_matrices(t), atol=1e-6)


def test_between_frames_interpolates_smoothly(tmp_path):
    """Quaternion signs are kept continuous: halfway between two frames, each joint's
    rotation is close to both neighbours (a sign flip would swing it through 180 deg)."""
    scene = make_scene(n_frames=60, fps=120.0)
    out = tmp_path / "s.glb"
    write_gltf(scene, out)
    f = GltfFile(out)
    jn = [f.node_index(n) for n in NAMES]
    for fr in range(len(scene.times_s) - 1):
        mid = 0.5 * (scene.times_s[fr] + scene.times_s[fr + 1])
        w = f.world_matrices(mid)[jn, :3, :3]
        step = np.abs(scene.joint_rotations[fr + 1] - scene.joint_rotations[fr]).max()
        assert np.abs(w - scene.joint_rotations[fr]).max() <= step + 1e-6


def test_bad_input_is_a_musclemotion_error_and_leaves_target(tmp_path):
    scene = make_scene(n_frames=5)
    with pytest.raises(MusclemotionError, match=r"\.glb or \.gltf"):
        write_gltf(scene, tmp_path / "x.obj")
    target = tmp_path / "keep.glb"
    target.write_bytes(b"old")
    bad = make_scene(n_frames=5)
    bad.parts[0].translation[2, 1] = np.nan
    with pytest.raises(MusclemotionError, match="non-finite"):
        write_gltf(bad, target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["keep.glb"]  # no temp file left
    with pytest.raises(MusclemotionError, match="does not exist"):
        write_gltf(scene, tmp_path / "no" / "such.glb")


def test_single_frame_has_no_animation_and_is_valid(tmp_path):
    scene = make_scene(n_frames=1)
    out = tmp_path / "one.glb"
    write_gltf(scene, out)
    f = GltfFile(out)
    assert not f.doc.animations
    worst = _check_round_trip(out, scene)
    assert worst["verts"] < TOL_M and worst["positions"] < TOL_M
    assert _validate(out)["issues"]["numErrors"] == 0


# ---------------------------------------------------------------------------------------
# the Khronos glTF validator (node + tests/js/node_modules/gltf-validator)


def _validate(path: Path) -> dict:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (apt-get install nodejs)")
    if not (JS / "node_modules" / "gltf-validator").is_dir():
        pytest.skip("tests/js/node_modules missing: run `npm ci --prefix tests/js` "
                    "(.ci/run does)")
    res = subprocess.run([node, str(JS / "validate.mjs"), str(path)], capture_output=True,
                         text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def _report_summary(report: dict) -> str:
    issues = report["issues"]
    codes = sorted({m["code"] for m in issues["messages"]})
    return (f"errors={issues['numErrors']} warnings={issues['numWarnings']} "
            f"infos={issues['numInfos']} hints={issues['numHints']} codes={codes}")


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_khronos_validator_reports_no_errors(tmp_path, suffix):
    scene = make_scene(n_frames=40)
    out = tmp_path / f"v{suffix}"
    write_gltf(scene, out)
    report = _validate(out)
    print(_report_summary(report))
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:10]
    info = report["info"]
    assert info["animationCount"] == 1 and info["hasSkins"] is True
    assert info["materialCount"] == 4


def test_validator_catches_a_broken_file(tmp_path):
    """The validator run is live: a file with a corrupted quaternion is reported."""
    import pygltflib
    scene = make_scene(n_frames=10)
    out = tmp_path / "ok.gltf"
    write_gltf(scene, out)
    doc = pygltflib.GLTF2().load(str(out))
    doc.nodes[0].rotation = [0.0, 0.0, 0.0, 2.0]  # not a unit quaternion
    broken = tmp_path / "broken.gltf"
    doc.save_json(str(broken))
    assert _validate(broken)["issues"]["numErrors"] >= 1


# ---------------------------------------------------------------------------------------
# size: 1000 frames of a full body with muscles


def _big_scene(n_frames: int = 1000):
    """31 joints (the CMU skeleton's count), 20 rigid bones, and per side 10 fusiform
    muscles (a moving belly, two tendons each anchored on a bone), 4 deltoid segments and
    4 pectoralis cones (anchored on the humerus): 96 parts, all changing every frame."""
    from musclemotion.geometry.scene import Part, Scene
    from test_gltf_helpers import box, rot_xyz, unit_cylinder, uv_sphere
    rng = np.random.default_rng(3)
    n_j = 31
    names = tuple(["root"] + [f"b{i}" for i in range(1, n_j)])
    parents = np.array([-1] + [int(rng.integers(0, i)) for i in range(1, n_j)])
    t = np.arange(n_frames) / 120.0
    loc = rot_xyz(*(np.sin(t[:, None] * rng.uniform(1, 3, (1, n_j)) + k).ravel()
                    for k in range(3))).reshape(n_frames, n_j, 3, 3)
    rot = np.zeros_like(loc)
    starts = np.zeros((n_frames, n_j, 3))
    ends = np.zeros_like(starts)
    offs = rng.normal(0, 0.15, (n_j, 3))
    for j in range(n_j):
        p = parents[j]
        rot[:, j] = loc[:, j] if p < 0 else rot[:, p] @ loc[:, j]
        starts[:, j] = np.stack([t, np.ones_like(t), 0 * t], -1) if p < 0 else ends[:, p]
        ends[:, j] = starts[:, j] + (0 if p < 0 else rot[:, j] @ offs[j])
    sphere, cyl, cone = uv_sphere(12, 16), unit_cylinder(12), unit_cylinder(6)
    ones = np.ones((n_frames, 3))
    parts = [Part(f"bone/b{j}", "bones", "bone", box((0.05, 0.3, 0.05)), starts[:, j],
                  rot[:, j], ones, joint=f"b{j}") for j in range(1, 21)]

    def wobble(k):
        return 1 + 0.1 * np.sin(t[:, None] * (1 + 0.1 * k) + np.arange(3) + k)

    def anchored(j, k):
        return starts[:, j] + np.einsum("fij,j->fi", rot[:, j], offs[(j + k) % n_j] * 0.3)

    k = 0
    for side in ("left", "right"):
        for m in range(10):
            a, b = 1 + (m + k) % (n_j - 1), 1 + (3 * m + k + 5) % (n_j - 1)
            pa, pb = anchored(a, m), anchored(b, m + 1)
            parts.append(Part(f"muscle/{side}/m{m}/0", "muscles", "muscle", sphere,
                              0.5 * (pa + pb), rot[:, a] @ loc[:, b], 0.05 * wobble(k)))
            for end, pt in (("proximal", pa), ("distal", pb)):
                parts.append(Part(f"tendon/{side}/m{m}/{end}/0", "tendons", "tendon", cyl,
                                  pt, rot[:, b] @ loc[:, a], 0.01 * wobble(k + 1)))
            k += 1
        for seg in range(8):
            name = "deltoid" if seg < 4 else "pectoralis"
            hum = 5 + (k % 20)
            parts.append(Part(f"muscle/{side}/{name}/{seg % 4}", "muscles", "muscle", cone,
                              anchored(hum, seg), rot[:, hum] @ loc[:, (hum + 3) % n_j],
                              0.08 * wobble(k + seg)))
    return Scene(tuple(parts), t, 120.0, names, parents, ends, starts, rot,
                 np.arange(n_frames), "big")


def test_thousand_frames_full_body_synthetic_under_5_mb(tmp_path):
    """A synthetic full body (see _big_scene) for 1000 frames stays under 5 MB, and is
    still exact at every frame.  (The real full body is checked in test_gltf_real.py
    once geometry.build has muscles.)"""
    scene = _big_scene(1000)
    out = tmp_path / "big.glb"
    write_gltf(scene, out)
    size = out.stat().st_size
    print(f"1000 frames, 31 joints, {len(scene.parts)} parts: {size / 1e6:.2f} MB")
    assert size < 5e6
    f = GltfFile(out)
    by_part = {n.extras["part"]: i for i, n in enumerate(f.doc.nodes)
               if isinstance(n.extras, dict) and "part" in n.extras}
    for fr in (0, 1, 499, 999):  # spot frames (the evaluator is slow); exactness is above
        w = f.world_matrices(float(scene.times_s[fr]))
        for p in scene.parts:
            i = by_part[p.name]
            got = (f.skinned_vertices(i, w) if f.doc.nodes[i].skin is not None
                   else f.mesh_vertices(i) @ w[i, :3, :3].T + w[i, :3, 3])
            assert np.abs(got - p.world_vertices(fr)).max() < TOL_M


def _write_reproduced(scene, out: Path) -> tuple[GltfFile, dict[str, int]]:
    """Write ``scene``, check every frame within TOL_M; the file and each part's node."""
    write_gltf(scene, out)
    worst = _check_round_trip(out, scene)
    for key in ("starts", "positions", "centres", "axes", "verts"):
        assert worst[key] < TOL_M, (key, worst[key])
    f = GltfFile(out)
    return f, {n.extras["part"]: i for i, n in enumerate(f.doc.nodes)
               if isinstance(n.extras, dict) and "part" in n.extras}


def test_parts_hang_under_an_animated_bone(tmp_path):
    """A bone that slides against its joint (as the tibia on the walker knee) is animated;
    a tendon piece fixed on it hangs under its node with no translation or rotation track
    (only its changing length), and every frame is still reproduced."""
    from musclemotion.geometry.scene import Part
    from test_gltf_helpers import box, rot_xyz, unit_cylinder

    scene = make_scene(n_frames=30)
    n = scene.n_frames
    t = scene.times_s
    j = NAMES.index("rradius")
    slide = 0.01 * np.sin(4 * t)[:, None] * np.array([1.0, 0.5, 0.0])
    r_b = scene.joint_rotations[:, j] @ rot_xyz(np.array([0.2]), np.array([0.1]),
                                                 np.array([0.0]))[0]
    t_b = scene.joint_starts[:, j] + slide
    bone = Part("bone/right/tibia", "bones", "bone", box((0.04, 0.3, 0.04)), t_b, r_b,
                np.ones((n, 3)), side="right")
    local_r = rot_xyz(np.array([0.4]), np.array([-0.3]), np.array([0.2]))[0]
    local_t = np.array([0.01, -0.12, 0.02])
    piece = Part("tendon/right/m0/1/0", "tendons", "tendon", unit_cylinder(),
                 t_b + np.einsum("fij,j->fi", r_b, local_t), r_b @ local_r,
                 np.stack([np.full(n, 0.003), np.full(n, 0.003), 0.05 + 0.01 * np.sin(3 * t)],
                          -1), side="right", muscle="m0")
    scene = dataclasses.replace(scene, parts=(*scene.parts, bone, piece))
    f, idx = _write_reproduced(scene, tmp_path / "slide.glb")
    node = f.doc.nodes[idx[piece.name]]
    assert node.extras.get("parent_part") == bone.name
    assert idx[piece.name] in (f.doc.nodes[idx[bone.name]].children or [])
    paths = {ch.target.path for ch in f.doc.animations[0].channels
             if ch.target.node == idx[piece.name]}
    assert "translation" not in paths and "rotation" not in paths and paths


def test_key_frames_keep_a_kink_and_bound_the_linear_error():
    """Thinning a track: a piecewise linear signal keeps exactly its ends and its kink;
    a curved one is reproduced by LINEAR interpolation (np.interp, independent of the
    exporter's own interpolation) within the budget at every frame, with fewer keys."""
    from musclemotion.export.gltf import _key_frames, _lerp_keys
    n = 200
    times = np.arange(n) / 120.0
    kink = np.where(np.arange(n) < 37, np.arange(n) * 0.01, 0.37 - (np.arange(n) - 37) * 0.002)
    v = kink[:, None]
    keys, worst = _key_frames(n, lambda k: np.abs(_lerp_keys(times, k, v) - v)[:, 0], 1e-6)
    assert keys.tolist() == [0, 37, n - 1] and worst <= 1e-6  # (float32 key times)
    curve = np.sin(times * 3.0)[:, None] * 0.1
    keys, worst = _key_frames(n, lambda k: np.abs(_lerp_keys(times, k, curve) - curve)[:, 0],
                              1e-5)
    assert 2 < len(keys) < n
    t32 = times.astype(np.float32).astype(np.float64)
    played = np.interp(t32, t32[keys], curve[keys, 0])
    assert np.abs(played - curve[:, 0]).max() <= 1e-5
    assert worst == pytest.approx(np.abs(played - curve[:, 0]).max(), abs=1e-12)


def test_straight_belly_hangs_on_a_pivot_without_translation_track(tmp_path):
    """A belly on a rigid tendon -- its centre a fixed point on the humerus plus, along
    its own turning axes, a fixed offset and a fixed share of its own changing size --
    is carried by a pivot (rotation) and a scale node: no translation track anywhere on
    its node chain, and every frame is reproduced; a belly that slides on its bone (not
    of that form) carries its translation in morph weights instead of a track.  A
    vertebra-like animated bone nothing hangs under gets int16 rotations."""
    from musclemotion.geometry.scene import Part
    from test_gltf_helpers import box, rot_xyz, with_straight_belly

    scene, belly = with_straight_belly(make_scene(n_frames=40))
    n, t = scene.n_frames, scene.times_s
    j = NAMES.index("rhumerus")
    k = NAMES.index("thorax")
    wobble = rot_xyz(0.05 * np.sin(5 * t), 0.04 * np.cos(4 * t), 0 * t)
    vertebra = Part("bone/spine-0", "bones", "bone", box((0.03, 0.02, 0.03)),
                    scene.joint_starts[:, k] + 0.01 * np.sin(3 * t)[:, None],
                    scene.joint_rotations[:, k] @ wobble, np.ones((n, 3)), side="")
    scene = dataclasses.replace(scene, parts=(*scene.parts, vertebra))
    f, idx = _write_reproduced(scene, tmp_path / "pivot.glb")
    nodes = f.doc.nodes
    parent_of = {c: i for i, nd in enumerate(nodes) for c in (nd.children or [])}
    chain, i = [], idx[belly.name]
    while i in parent_of and i not in range(len(NAMES)):  # up to its joint node
        chain.append(i)
        i = parent_of[i]
    assert i == j                                          # hangs under the humerus
    channels = f.doc.animations[0].channels
    paths = {(ch.target.node, ch.target.path) for ch in channels}
    assert not any((m, "translation") in paths for m in chain)
    # (the scale: a track on the scale node, or weights of stretch targets on the mesh's)
    assert {p for m, p in paths if m in chain} in ({"rotation", "scale"},
                                                   {"rotation", "weights"})
    slider = idx["muscle/left/biceps_1/0"]
    assert (slider, "translation") not in paths and (slider, "weights") in paths
    v = idx[vertebra.name]
    movers = {v, parent_of[v]}            # its node, or the node that moves it
    rot_acc = next(f.doc.animations[0].samplers[ch.sampler].output for ch in channels
                   if ch.target.node in movers and ch.target.path == "rotation")
    assert f.doc.accessors[rot_acc].componentType == 5122   # normalized int16


def test_rotation_distance_is_the_spectral_norm():
    """The closed form the thinning uses for |R(q1) - R(q2)|_2 equals numpy's SVD-based
    spectral norm of the matrix difference, from tiny to large angles, either sign."""
    from scipy.spatial.transform import Rotation

    from musclemotion.export.gltf import _quat_to_matrix_raw, _rotation_distance
    rng = np.random.default_rng(3)
    q1 = Rotation.random(500, random_state=3).as_quat()
    for size in (1e-7, 1e-3, 0.5, 3.0):
        turn = Rotation.from_rotvec(rng.normal(size=(500, 3)) * size)
        q2 = (Rotation.from_quat(q1) * turn).as_quat() * rng.choice([-1.0, 1.0], (500, 1))
        ref = np.linalg.norm(_quat_to_matrix_raw(q1) - _quat_to_matrix_raw(q2), ord=2,
                             axis=(1, 2))
        np.testing.assert_allclose(_rotation_distance(q1, q2), ref, rtol=1e-6, atol=1e-14)


def _target(t, name: str):
    return t.get(name) if isinstance(t, dict) else getattr(t, name, None)


def test_belly_scale_rides_on_stretch_targets(tmp_path):
    """A belly whose scale changes on all three axes (volume-preserving, as the sample's
    fusiform bellies) has no scale track: its node's scale is constant and its mesh has
    stretch targets (POSITION along one mesh axis, and NORMAL deltas) driven by weights
    in [0, 1]; every target has NORMAL (three.js would otherwise take the base normals
    as a delta); every frame is reproduced, and the normals played back (int8 base plus
    the weighted int8 deltas through the node chain's normal matrix, evaluated here from
    the file) stay within SCALE_MORPH_NORMAL_DEG of the same int8 normals under the
    scene's own transform, and near the exact ones."""
    from musclemotion.export.gltf import SCALE_MORPH_NORMAL_DEG
    from musclemotion.geometry.scene import Part
    from test_gltf_helpers import with_straight_belly
    scene, belly = with_straight_belly(make_scene(n_frames=40))
    # and a belly bulging more one way than the other: three independent stretches
    t = scene.times_s
    sx, sy = 0.03 * (1 + 0.15 * np.sin(3 * t)), 0.02 * (1 + 0.1 * np.cos(2 * t))
    bulge = Part("muscle/left/bulge/0", "muscles", "muscle", belly.mesh, belly.translation
                 + 0.02, belly.rotation, np.stack([sx, sy, 0.03 * 0.02 * 0.1 / (sx * sy)], -1),
                 side="left", muscle="bulge", segment=0)
    scene = dataclasses.replace(scene, parts=(*scene.parts, bulge))
    f, idx = _write_reproduced(scene, tmp_path / "stretch.glb")
    anim = f.doc.animations[0]
    paths = {(c.target.node, c.target.path) for c in anim.channels}
    parent_of = {c: i for i, nd in enumerate(f.doc.nodes) for c in (nd.children or [])}
    checked = 0
    times = scene.times_s.astype(np.float32).astype(np.float64)
    world = f.world_matrices(times)
    for part in scene.parts:
        s = np.asarray(part.scale)
        if part.layer != "muscles" or np.sum(np.ptp(s, axis=0) > 1e-6) < 3:
            continue
        i = idx[part.name]
        chain = [i, parent_of.get(i, -1), parent_of.get(parent_of.get(i, -1), -1)]
        assert not any((m, "scale") in paths for m in chain), part.name
        assert (i, "weights") in paths
        prim = f.doc.meshes[f.doc.nodes[i].mesh].primitives[0]
        assert prim.targets and all(_target(t, "NORMAL") is not None for t in prim.targets)
        stretch = [k for k, t in enumerate(prim.targets)
                   if not np.all((d := f.accessor(_target(t, "POSITION"))) == d[:1])]
        assert len(stretch) == (3 if part is bulge else 2)
        w = f.weights[i]                                                   # [F, k]
        assert w.min() >= 0.0 and w.max() <= 1.0
        n8 = f.accessor(prim.attributes.NORMAL)                           # [V, 3] int8
        dn = np.stack([f.accessor(_target(t, "NORMAL")) for t in prim.targets])
        played = n8[None] + np.einsum("fk,kvi->fvi", w, dn)               # mesh space
        lin = world[:, i, :3, :3]
        played = np.einsum("fji,fvj->fvi", np.linalg.inv(lin), played)   # inverse transpose
        # what a scale track plays: the same int8 normals under R diag(s), and the exact
        track = np.einsum("fij,fvj->fvi", part.rotation, n8[None] / s[:, None, :])
        exact = np.einsum("fij,fvj->fvi", part.rotation,
                          np.asarray(part.mesh.normals)[None] / s[:, None, :])

        def degrees(a, b):
            cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
            return float(np.degrees(np.arccos(np.clip(cos, -1, 1))).max())

        off_track, off_exact = degrees(played, track), degrees(played, exact)
        print(f"{part.name}: {len(stretch)} stretch targets, normals within "
              f"{off_track:.2f} deg of the scale track's, {off_exact:.2f} of the exact")
        assert off_track <= SCALE_MORPH_NORMAL_DEG + 0.01
        assert off_exact <= SCALE_MORPH_NORMAL_DEG + 1.0
        checked += 1
    assert checked >= 3
