"""Blender imports our glTF and plays it as we wrote it (optional: needs ``bpy``).

How to run it: ``bpy`` (Blender as a Python module) must match the Python version --
bpy 4.5 wheels are for Python 3.11, bpy 5.x for 3.13.  In a separate venv::

    python3.11 -m venv /tmp/bpyvenv
    /tmp/bpyvenv/bin/pip install "bpy==4.5.*" numpy scipy pygltflib pytest pytest-timeout
    PYTHONPATH=src /tmp/bpyvenv/bin/python -m pytest tests/test_gltf_blender.py -q

or inside a Blender install whose Python has pytest, numpy, scipy and pygltflib::

    blender -b --python-expr "import sys, pytest; sys.path.insert(0, 'src');
    sys.exit(pytest.main(['tests/test_gltf_blender.py']))"

Without ``bpy`` the test is skipped, saying so.  Blender's importer turns glTF's Y up into
its Z up: glTF (x, y, z) is Blender (x, -z, y).
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import skip_unless_required
from musclemotion.export.gltf import write_gltf
from test_gltf_helpers import GltfFile, make_scene, with_straight_belly

TOL_M = 1e-5  # as the issue asks (Blender keeps float32 and re-keys bones in its own frames)


def _to_blender(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], -1)


def test_blender_imports_skin_muscles_and_animation(tmp_path):
    try:
        import bpy
    except ImportError:
        skip_unless_required("Blender's bpy module is not installed (see this file's "
                             "docstring, or run `make test-blender`)",
                             "MUSCLEMOTION_REQUIRE_BLENDER")
    scene, belly = with_straight_belly(make_scene(n_frames=30, fps=30.0))
    out = tmp_path / "take.glb"
    write_gltf(scene, out)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = 30
    bpy.context.scene.render.fps_base = 1.0
    result = bpy.ops.import_scene.gltf(filepath=str(out))
    assert result == {"FINISHED"}

    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bone_names = {b.name for b in arm.data.bones}
    assert set(scene.joint_names) <= bone_names
    objects = {o.name for o in bpy.data.objects}
    for part in scene.parts:
        assert part.name.replace("/", "-") in objects, part.name
    assert len(bpy.data.actions) >= 1
    start = min(a.frame_range[0] for a in bpy.data.actions)
    end = max(a.frame_range[1] for a in bpy.data.actions)
    assert end - start == pytest.approx(scene.n_frames - 1, abs=1e-3)

    j_index = {n: i for i, n in enumerate(scene.joint_names)}
    muscle = next(p for p in scene.parts if p.name == "muscle/left/biceps_1/0")
    bone = next(p for p in scene.parts if p.name == "bone/rhumerus")
    tendons = [p for p in scene.parts if p.layer == "tendons"]
    depsgraph = bpy.context.evaluated_depsgraph_get()
    for f in (0, 9, 29):
        bpy.context.scene.frame_set(int(round(start)) + f)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for name in ("rhumerus", "rradius", "lhumerus"):
            head = np.array(arm.matrix_world @ arm.pose.bones[name].head)
            np.testing.assert_allclose(head, _to_blender(scene.joint_starts[f, j_index[name]]),
                                       atol=TOL_M)
        # the skinned bone, a tendon whose length is a shape key, one with int16
        # rotations, a belly on a pivot and a scale node, a sliding belly whose
        # translation is shape keys: their evaluated (deformed) vertices are ours, in any
        # order
        for part in (bone, *tendons, belly, muscle):
            ev = bpy.data.objects[part.name.replace("/", "-")].evaluated_get(depsgraph)
            mesh = ev.to_mesh()
            got = np.array([ev.matrix_world @ v.co for v in mesh.vertices])
            ev.to_mesh_clear()
            want = _to_blender(part.world_vertices(f))
            dist = np.linalg.norm(want[:, None] - got[None], axis=-1).min(axis=1)
            print(f"frame {f}: {part.name} vertices within {dist.max():.1e} m")
            assert dist.max() < TOL_M, (part.name, dist.max())


def test_blender_plays_the_skin_with_its_shape_keys(tmp_path):
    """The skin (the tests' capsule stand-in on the sample's right arm, bulging as the
    elbow bends): Blender imports it skinned to the same armature, its morph targets as
    shape keys driven by the weights track, and its evaluated vertices (shape keys, then
    the armature, as glTF orders) are our skin's within 0.5 mm RMS and 2 mm max."""
    try:
        import bpy
    except ImportError:
        skip_unless_required("Blender's bpy module is not installed (see this file's "
                             "docstring, or run `make test-blender`)",
                             "MUSCLEMOTION_REQUIRE_BLENDER")
    from scipy.spatial import cKDTree

    import skin_standin
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.geometry.build import build_scene
    from musclemotion.geometry.scene import DEFAULT_LAYERS
    from musclemotion.render.video import video_times
    from musclemotion.sample import sample_paths
    asf, amc = sample_paths()
    sk = read_asf(asf)
    scene = skin_standin.with_skin(build_scene(sk, read_amc(amc, sk), layers=DEFAULT_LAYERS,
                                               times_s=video_times(3.0, 30.0, 2.0)))
    assert float(np.abs(scene.skin.correction_mm).max()) > 5.0
    out = tmp_path / "skin.glb"
    write_gltf(scene, out)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = 30
    bpy.context.scene.render.fps_base = 1.0
    assert bpy.ops.import_scene.gltf(filepath=str(out)) == {"FINISHED"}
    obj = next(o for o in bpy.data.objects if o.type == "MESH" and o.name.startswith("skin"))
    keys = obj.data.shape_keys
    assert keys is not None and len(keys.key_blocks) >= 2          # Basis + the targets
    assert any(m.type == "ARMATURE" for m in obj.modifiers)
    start = min(a.frame_range[0] for a in bpy.data.actions)
    bent = int(np.argmax(np.abs(scene.skin.correction_mm).max(axis=1)))
    # the file's weights at the frames (our own reading of its track): Blender keeps a
    # shape key within [slider_min, slider_max], so a weight outside [0, 1] would be lost
    gf = GltfFile(out)
    gf.world_matrices(np.asarray(scene.times_s, dtype=np.float64))
    node = next(i for i, n in enumerate(gf.doc.nodes) if n.name == "skin")
    file_w = np.asarray(gf.weights[node])
    assert file_w.min() >= 0.0 and file_w.max() <= 1.0
    extras = gf.doc.nodes[node].extras
    for f in sorted({0, 15, 30, bent, 89}):
        bpy.context.scene.frame_set(int(round(start)) + f)
        played_w = np.array([kb.value for kb in keys.key_blocks[1:]])
        np.testing.assert_allclose(played_w, file_w[f], atol=1e-6)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        ev = obj.evaluated_get(depsgraph)
        mesh = ev.to_mesh()
        got = np.array([ev.matrix_world @ v.co for v in mesh.vertices])
        ev.to_mesh_clear()
        want = _to_blender(scene.skin.vertices_m[f])
        dist, _ = cKDTree(got).query(want)
        print(f"frame {f}: skin RMS {1000 * np.sqrt(np.mean(dist ** 2)):.3f} mm, "
              f"max {1000 * dist.max():.3f} mm")
        assert np.sqrt(np.mean(dist ** 2)) <= 5e-4 and dist.max() <= 2e-3
        # within what the file reports (truncation plus storing, rest space), as our own
        # player of test_gltf_skin is (1.6 mm while negative weights played as 0)
        limit = extras["morph_max_error_mm"] + extras["morph_encoding_error_mm"] + 0.05
        assert 1000 * dist.max() <= limit
    # with the shape keys muted the most bent frame is off by its bulge: they are played
    for kb in keys.key_blocks[1:]:
        kb.mute = True
    bpy.context.scene.frame_set(int(round(start)) + bent)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = ev.to_mesh()
    got = np.array([ev.matrix_world @ v.co for v in mesh.vertices])
    ev.to_mesh_clear()
    dist, _ = cKDTree(got).query(_to_blender(scene.skin.vertices_m[bent]))
    assert dist.max() > 3e-3
