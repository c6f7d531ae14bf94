"""External bone meshes (OBJ in the anatomical frames) replace the procedural ones,
sized and mirrored per side, from the API and the command line."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.anatomy import pose_anatomy
from musclemotion.errors import MusclemotionError
from musclemotion.geometry.bones import das3_bone_mesh
from musclemotion.geometry.build import build_scene
from musclemotion.geometry.obj import load_obj
from musclemotion.kinematics import forward_kinematics
from musclemotion.sample import sample_paths


def _write_obj(path, mesh) -> None:
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    path.write_text("# DAS3 humerus in the Holzbaur humerus frame (test file)\n"
                    + "\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def humerus_obj(anatomy_dir, tmp_path_factory):
    path = tmp_path_factory.mktemp("bones") / "humerus.obj"
    _write_obj(path, das3_bone_mesh(anatomy_dir, "humerus"))
    return path


def test_external_humerus_rides_on_both_arms(humerus_obj):
    asf, amc = sample_paths()
    sk = read_asf(asf)
    mo = read_amc(amc, sk).select(slice(300, 310))
    mesh = load_obj(humerus_obj)
    scene = build_scene(sk, mo, layers=("bones",), bone_meshes={"humerus": mesh})
    anat = pose_anatomy(sk, forward_kinematics(sk, mo, units="m"))
    parts = {p.name: p for p in scene.parts}
    for side, mirror in (("right", np.eye(3)), ("left", np.diag([1.0, 1.0, -1.0]))):
        part = parts[f"bone/{side}/humerus"]
        assert len(part.mesh.vertices) == len(mesh.vertices)
        k = anat.calibration.key(side, "humerus")
        s = anat.scales[k]
        local = mesh.vertices.astype(float) @ mirror.T * s
        expected = local @ anat.rotations[k][4].T + anat.origins[k][4]
        np.testing.assert_allclose(part.world_vertices(4), expected, atol=1e-6)
    # the other bones stay procedural
    assert len(parts["bone/right/ulna"].mesh.vertices) != len(mesh.vertices)


def test_unknown_bone_is_refused():
    asf, amc = sample_paths()
    sk = read_asf(asf)
    mo = read_amc(amc, sk).select(slice(0, 2))
    mesh = load_obj  # any object: the name is checked first
    with pytest.raises(MusclemotionError, match="no anatomical bone called spleen"):
        build_scene(sk, mo, layers=("bones",), bone_meshes={"spleen": mesh})


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "musclemotion.cli.main", *args],
                          capture_output=True, text=True, timeout=300)


def test_cli_bone_mesh_option(humerus_obj, tmp_path):
    asf, amc = sample_paths()
    out = tmp_path / "take.glb"
    res = _cli("convert", str(asf), str(amc), "-o", str(out), "--frames", "0:20",
               "--bone-mesh", f"humerus={humerus_obj}")
    assert res.returncode == 0, res.stderr
    import pygltflib
    doc = pygltflib.GLTF2().load(str(out))
    n_verts = len(load_obj(humerus_obj).vertices)
    counts = {doc.accessors[p.attributes.POSITION].count
              for m in doc.meshes for p in m.primitives}
    assert n_verts in counts

    bad = _cli("convert", str(asf), str(amc), "-o", str(tmp_path / "b.glb"),
               "--bone-mesh", f"humerus={tmp_path / 'missing.obj'}")
    assert bad.returncode == 2 and "missing.obj" in bad.stderr
    assert "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "b.glb").exists()
