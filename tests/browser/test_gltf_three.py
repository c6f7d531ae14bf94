"""three.js's GLTFLoader loads and plays our glTF in headless Chromium.

The page (tests/js/gltf_three.html) and three.js (tests/js/node_modules/three, from
``npm ci --prefix tests/js``) are served with the file by a local http.server on
127.0.0.1; the page samples node world positions and a skinned vertex with an
AnimationMixer, which must match the Scene written; a screenshot goes to
test-artifacts/gltf_three.png.
"""

from __future__ import annotations

import contextlib
import functools
import http.server
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

TESTS = Path(__file__).resolve().parents[1]
JS = TESTS / "js"
THREE = JS / "node_modules" / "three"
sys.path.insert(0, str(TESTS))

from musclemotion.export.gltf import write_gltf  # noqa: E402
from test_gltf_helpers import GltfFile, make_scene, with_straight_belly  # noqa: E402

pytestmark = pytest.mark.browser


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args: object) -> None:  # keep the test output clean
        pass


@contextlib.contextmanager
def _serve(folder: Path) -> Iterator[str]:
    """Serve ``folder`` on 127.0.0.1 at a free port; yields the base URL."""
    handler = functools.partial(_Quiet, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_three_gltfloader_loads_and_plays(page, artifacts_dir, tmp_path, suffix):
    if not (THREE / "build" / "three.module.js").is_file():
        pytest.skip("tests/js/node_modules/three missing: run `npm ci --prefix tests/js` "
                    "(.ci/run does)")
    scene, _ = with_straight_belly(make_scene(n_frames=48, fps=24.0))
    write_gltf(scene, tmp_path / f"model{suffix}")
    (tmp_path / "three").symlink_to(THREE, target_is_directory=True)
    (tmp_path / "index.html").write_bytes((JS / "gltf_three.html").read_bytes())

    frames = [0, 7, 23, 47]
    times = ",".join(repr(float(scene.times_s[f])) for f in frames)
    joints = ["root", "rhumerus", "rradius", "rradius_end"]
    muscle = "muscle-left-biceps_1-0"
    # a skinned bone, a tendon whose length is a morph weight, one with int16 rotations,
    # a belly on a pivot and a scale node, a sliding belly whose translation is morph
    # weights (both bellies' scale: stretch targets with normal deltas)
    meshes = ["bone-rhumerus", "tendon-right-biceps_0-distal-0",
              "tendon-right-biceps_0-proximal-0", "muscle-right-straight-0", muscle]
    with _serve(tmp_path) as base:
        page.goto(f"{base}/index.html?model=model{suffix}&times={times}"
                  f"&nodes={','.join(joints)}&verts={','.join(meshes)}"
                  "&step=0.25")
        # (generous: SwiftShader on a busy machine)
        page.wait_for_function("window.result !== null", timeout=180_000)
        result = page.evaluate("window.result")
        page.screenshot(path=str(artifacts_dir / f"gltf_three{suffix.replace('.', '_')}.png"))

    assert "error" not in result, result
    assert page.console_errors == []
    # the clip: its duration is the last frame's time; one track per animated property
    assert result["duration"] == pytest.approx(scene.times_s[-1], abs=1e-6)
    assert result["name"] == "synthetic"
    tracks = set(result["tracks"])
    for name in ("root", "rhumerus", "rradius", "thorax"):
        assert f"{name}.quaternion" in tracks
    assert "root.position" in tracks
    # (its changing scale too: stretch targets, no scale track)
    assert {f"{muscle}-move.quaternion", f"{muscle}.morphTargetInfluences"} <= tracks
    assert f"{muscle}-move.scale" not in tracks
    assert result["skinnedMeshes"] == 2 and result["meshes"] == len(scene.parts)

    # three.js's sampled poses are ours, frame by frame
    j_index = {n: i for i, n in enumerate(scene.joint_names)}
    for f, got in zip(frames, result["samples"], strict=True):
        for name in ("root", "rhumerus", "rradius"):
            np.testing.assert_allclose(got[name], scene.joint_starts[f, j_index[name]],
                                       atol=1e-5)
        np.testing.assert_allclose(got["rradius_end"],
                                   scene.joint_positions[f, j_index["rradius"]], atol=1e-5)
        for name in meshes:
            part = next(p for p in scene.parts if p.name.replace("/", "-") == name)
            np.testing.assert_allclose(got[name], part.world_vertices(f)[[0, -1]], atol=1e-5)

    # advancing the mixer moves a joint (0.25 s at 24 fps = frame 6)
    moved = np.linalg.norm(np.subtract(result["after"]["rradius"], result["before"]["rradius"]))
    expected = np.linalg.norm(scene.joint_starts[6, j_index["rradius"]]
                              - scene.joint_starts[0, j_index["rradius"]])
    assert moved == pytest.approx(expected, abs=1e-5) and moved > 1e-3
    # the body was drawn (pixels other than the blue background), muscles in red
    print(f"drawn {result['drawnFraction']:.1%}, red {result['redFraction']:.1%}")
    assert result["drawnFraction"] > 0.01 and result["redFraction"] > 0.002


def _play_skin(page, folder: Path, times_s: np.ndarray, picked: list[int],
               screenshot: Path) -> dict:
    """Play ``skin.glb`` and ``plain.glb`` in ``folder`` in three.js at ``times_s``
    (seconds) and sample the skin's vertices ``picked``: the page's result per file."""
    stamp = ",".join(repr(float(t)) for t in times_s)
    got = {}
    with _serve(folder) as base:
        for name in ("skin.glb", "plain.glb"):
            page.goto(f"{base}/index.html?model={name}&times={stamp}"
                      f"&verts=skin:{':'.join(map(str, picked))}")
            page.wait_for_function("window.result !== null", timeout=120_000)
            got[name] = page.evaluate("window.result")
            assert "error" not in got[name], got[name]
        page.screenshot(path=str(screenshot))
    assert page.console_errors == []
    return got


def test_three_plays_the_skin_with_its_morph_targets(page, artifacts_dir, tmp_path):
    """The skin (the tests' capsule stand-in on the sample's right arm): three.js morphs
    it (the weights track) and skins it to the same joints; its most bulging vertices
    land on our skin's within 2 mm, and off it by the bulge with the morphs left out."""
    if not (THREE / "build" / "three.module.js").is_file():
        pytest.skip("tests/js/node_modules/three missing: run `npm ci --prefix tests/js` "
                    "(.ci/run does)")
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
    corr = np.abs(scene.skin.correction_mm)
    bent = int(np.argmax(corr.max(axis=1)))
    picked = [int(v) for v in np.argsort(corr[bent])[-3:]] + [0]
    assert corr[bent, picked[:3]].min() > 5.0
    (tmp_path / "three").symlink_to(THREE, target_is_directory=True)
    (tmp_path / "index.html").write_bytes((JS / "gltf_three.html").read_bytes())
    for name, morphs in (("skin.glb", 32), ("plain.glb", 0)):
        write_gltf(scene, tmp_path / name, skin_morphs=morphs)
    frames = [0, bent]
    got = _play_skin(page, tmp_path, scene.times_s[frames], picked,
                     artifacts_dir / "gltf_three_skin.png")
    assert "skin.morphTargetInfluences" in got["skin.glb"]["tracks"]
    for f, sample in zip(frames, got["skin.glb"]["samples"], strict=True):
        want = scene.skin.vertices_m[f, picked]
        np.testing.assert_allclose(sample["skin"], want, atol=2e-3)
    plain = np.asarray(got["plain.glb"]["samples"][1]["skin"])
    off = np.linalg.norm(plain[:3] - scene.skin.vertices_m[bent, picked[:3]], axis=1)
    assert off.min() > 4e-3


def test_three_plays_the_real_skin_with_every_morph_target(page, artifacts_dir, tmp_path):
    """The real skin (the shipped sample's bind) with as many morph targets as the
    exporter keeps by default (up to ``MAX_SKIN_MORPHS``, 50 measured, int8 / int16): three.js
    plays them all (its morph texture), so the vertices the correction moves most land on our
    skin's within 2 mm, and off it by more than 4 mm with the morphs left out."""
    if not (THREE / "build" / "three.module.js").is_file():
        pytest.skip("tests/js/node_modules/three missing: run `npm ci --prefix tests/js` "
                    "(.ci/run does)")
    try:
        import musclemotion.skin  # noqa: F401
    except ImportError:
        pytest.skip("the skin layer (musclemotion.skin) is not installed")
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.export.gltf import MAX_SKIN_MORPHS
    from musclemotion.geometry.build import build_scene
    from musclemotion.geometry.scene import DEFAULT_LAYERS
    from musclemotion.sample import sample_paths
    asf, amc = sample_paths()
    sk = read_asf(asf)
    mo = read_amc(amc, sk)
    times = np.linspace(0.0, (mo.n_frames - 1) / mo.fps, 200)
    scene = build_scene(sk, mo, times_s=times, layers=(*DEFAULT_LAYERS, "skin"))
    corr = np.abs(scene.skin.correction_mm)
    bent = int(np.argmax(corr.max(axis=1)))
    picked = [int(v) for v in np.argsort(corr[bent])[-3:]] + [0]
    assert corr[bent, picked[:3]].min() > 10.0
    (tmp_path / "three").symlink_to(THREE, target_is_directory=True)
    (tmp_path / "index.html").write_bytes((JS / "gltf_three.html").read_bytes())
    write_gltf(scene, tmp_path / "skin.glb")
    write_gltf(scene, tmp_path / "plain.glb", skin_morphs=0)
    node = next(n for n in GltfFile(tmp_path / "skin.glb").doc.nodes if n.name == "skin")
    n_targets = node.extras["morph_targets"]
    print(f"\nreal skin in three.js: {n_targets} morph targets (cap {MAX_SKIN_MORPHS})")
    assert n_targets > 32            # more than the exporter's old cap (three.js r187 morphs
                                     # through a texture, not 8 attributes a draw)
    frames = [0, bent]
    got = _play_skin(page, tmp_path, scene.times_s[frames], picked,
                     artifacts_dir / "gltf_three_real_skin.png")
    for f, sample in zip(frames, got["skin.glb"]["samples"], strict=True):
        np.testing.assert_allclose(sample["skin"], scene.skin.vertices_m[f, picked],
                                   atol=2e-3)
    plain = np.asarray(got["plain.glb"]["samples"][1]["skin"])
    off = np.linalg.norm(plain[:3] - scene.skin.vertices_m[bent, picked[:3]], axis=1)
    assert off.min() > 4e-3
