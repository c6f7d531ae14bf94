"""The ``skin`` layer in the renderer: opaque over the muscles, see-through (only its
nearest surface blended, whatever the triangle order), coloured by its correction with a
legend, inside FXAA's tiles, and from the command line.

The skin here is the tests' stand-in (``tests/skin_standin.py``: a capsule round the
left arm of the synthetic arm-curl scene, the contract's LBS and a made-up bulge), so
these tests check the renderer, not the skin model.  Expected pixels come from renders
without the skin and with it opaque (blending is linear in the stored colours), and from
a pinhole projection written in ``test_render.py``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import skin_standin
from musclemotion.geometry.scene import PART_LAYERS
from musclemotion.render.synthetic import arm_curl_scene
from musclemotion.render.video import RenderOptions, SceneFrames, render_frames
from test_render import H, W, project, window

ARM = ("lhumerus", "lradius")


@pytest.fixture(scope="module")
def scene():
    base = arm_curl_scene(n_frames=41, fps=30.0, curl_deg=130.0)
    b = skin_standin.bind(base.joint_names, base.joint_rotations, base.joint_starts,
                          base.joint_positions, joints=ARM, radius_m=0.08)
    return replace(base, skin=skin_standin.deform(b, base.joint_rotations, base.joint_starts),
                   skin_binding=b)


def draw(scene, frame, **kw):
    opts = RenderOptions(width=W, height=H, overlay=False, **kw)
    frames = SceneFrames(scene, opts)
    return next(iter(render_frames(frames, [frame]))).astype(int), frames


def skin_mask(scene, frame, **kw):
    """Pixels the skin covers: where the opaque skin (drawn alone: it hides the parts)
    changes the empty view, shrunk by two pixels (FXAA and coverage make edges mixed)."""
    from scipy.ndimage import binary_erosion
    with_skin, _ = draw(scene, frame, **kw)
    empty, _ = draw(replace(scene, skin=None), frame, layers=(), **kw)
    without, _ = draw(scene, frame, layers=PART_LAYERS, **kw)
    covered = np.abs(with_skin - empty).max(axis=-1) > 10
    return binary_erosion(covered, iterations=2), with_skin, without


def test_opaque_skin_hides_the_biceps_and_has_skin_colour(scene):
    """Under an opaque skin the parts it encloses are not drawn at all."""
    _, frames = draw(scene, 0, camera="front")
    part = next(p for p in scene.parts if p.name == "muscle/left/biceps/0")
    c, r = project(part.translation[0], frames.camera.eye[0], frames.camera.target[0],
                   frames.options.fov_y_deg)
    img, _ = draw(scene, 0, camera="front")
    bare, _ = draw(scene, 0, camera="front", layers=PART_LAYERS)
    muscle, skin = window(bare, c, r, 1).mean(axis=0), window(img, c, r, 1).mean(axis=0)
    assert muscle[0] > 1.7 * muscle[1]                         # red without the skin
    assert skin[1] > 0.7 * skin[0] and skin[0] > skin[2]       # a skin tone over it
    assert SceneFrames(scene, RenderOptions(width=W, height=H)).parts == ()


@pytest.mark.parametrize("camera", ["front", "side"])
def test_see_through_skin_blends_its_nearest_surface_once(scene, camera):
    """At opacity a, every pixel inside the skin is a * (opaque skin) + (1 - a) * (no
    skin): blending is linear, and only the nearest skin surface may be blended (with
    the forearm folded over the upper arm, drawing every front face would blend twice
    where they overlap)."""
    alpha = 0.4
    frame = 20                                    # the elbow at 130 degrees
    mask, opaque, bare = skin_mask(scene, frame, camera=camera, aa="none")
    seen, _ = draw(scene, frame, camera=camera, aa="none", skin_opacity=alpha)
    expect = alpha * opaque + (1 - alpha) * bare
    mask &= np.abs(seen - bare).max(axis=-1) > 1        # not where a part is in front
    assert mask.sum() > 300
    err = np.abs(seen - expect).max(axis=-1)[mask]
    assert np.percentile(err, 99.5) <= 2.0 and err.max() <= 4.0
    # and the muscles do show through: not the opaque image
    assert np.abs(seen - opaque).max(axis=-1)[mask].mean() > 3


def test_colour_by_skin_correction_and_its_legend(scene):
    corr = scene.skin.correction_mm
    opts = dict(camera="left-arm", color_by="skin-correction", aa="none")
    rest, frames = draw(scene, 0, **opts)
    bent, _ = draw(scene, 20, **opts)
    assert frames.legend is not None and frames.legend[0] == "skin-correction"
    half = frames.legend[2]
    assert half == max(1.0, np.ceil(np.percentile(np.abs(corr), 99))) == -frames.legend[1]
    # the most bulging vertex facing the camera in both frames
    cam, sk = frames.camera, scene.skin
    facing = [np.einsum("vk,vk->v", sk.normals[k], cam.eye[k] - sk.vertices_m[k]) > 0.3
              * np.linalg.norm(cam.eye[k] - sk.vertices_m[k], axis=1) for k in (0, 20)]
    v = int(np.argmax(np.where(facing[0] & facing[1], corr[20], -np.inf)))
    assert corr[20, v] > 0.6 * half and abs(corr[0, v]) < 1e-3      # the stand-in bulges
    # pale grey at rest, orange-red when bent
    for k, img in ((0, rest), (20, bent)):
        c, r = project(sk.vertices_m[k, v], cam.eye[k], cam.target[k],
                       frames.options.fov_y_deg)
        px = window(img, c, r, 1).mean(axis=0)
        if k == 0:
            assert abs(px[0] - px[2]) < 0.25 * px[0]           # grey: no correction
        else:
            assert px[0] > 1.6 * px[2]                         # red: out
    # the legend: bottom right, only when colouring by it
    plain, _ = draw(scene, 20, camera="left-arm", aa="none")
    opts_ov = RenderOptions(width=W, height=H, overlay=True, camera="left-arm",
                            color_by="skin-correction", aa="none")
    with_legend = next(iter(render_frames(SceneFrames(scene, opts_ov), [20]))).astype(int)
    corner = np.s_[H - 25:H - 5, W - 60:W - 5]
    assert np.abs(with_legend[corner] - plain[corner]).max() > 60


@pytest.mark.parametrize("binding", [True, False], ids=["bound", "no-binding"])
def test_fxaa_tiles_hold_every_skin_pixel(scene, binding):
    """FXAA's tiles cover the skin, from its drawn vertices per frame (grouped by joint,
    or as one group when the scene has no binding to group them by)."""
    if not binding:
        scene = replace(scene, skin_binding=None)
    for camera in ("follow", "left-arm"):
        for k in (0, 20):
            opts = dict(camera=camera, aa="none")
            full, frames = draw(scene, k, **opts)
            bare, _ = draw(replace(scene, parts=()), k, layers=("skin",), **opts)
            empty, _ = draw(replace(scene, parts=(), skin=None), k, **opts)
            skin = np.abs(bare - empty).max(axis=-1) > 8
            assert skin.sum() > 100
            covered = np.zeros_like(skin)
            for x0, y0, x1, y1 in frames.aa_tiles[k].astype(int):
                covered[y0:y1, x0:x1] = True
            assert not (skin & ~covered).any()


def test_skin_layer_off_draws_no_skin(scene):
    off, _ = draw(scene, 5, camera="front", layers=PART_LAYERS)
    none, _ = draw(replace(scene, skin=None, skin_binding=None), 5, camera="front")
    assert np.array_equal(off, none)


def test_bad_opacity_is_refused(scene):
    from musclemotion.errors import MusclemotionError
    with pytest.raises(MusclemotionError, match="opacity"):
        SceneFrames(scene, RenderOptions(width=W, height=H, skin_opacity=0.0))


def test_cli_renders_the_skin_see_through(tmp_path, monkeypatch, capsys):
    """``musclemotion render --layers bones,muscles,skin --skin-opacity 0.4`` end to end
    (the stand-in skin when the real layer is not installed)."""
    from musclemotion.cli.main import main
    from musclemotion.sample import sample_paths
    skin_standin.install(monkeypatch)
    asf, amc = sample_paths()
    out = {}
    for name, extra in (("bare", ["--layers", "bones,muscles"]),
                        ("skin", ["--layers", "bones,muscles,skin", "--skin-opacity", "0.4"])):
        out[name] = tmp_path / f"{name}.png"
        rc = main(["render", str(asf), str(amc), "-o", str(out[name]), "--frame", "200",
                   "--width", "320", "--height", "192", "--no-overlay", *extra])
        assert rc == 0
    from PIL import Image
    a, b = (np.asarray(Image.open(out[k]).convert("RGB")).astype(int) for k in out)
    assert (np.abs(a - b).max(axis=-1) > 10).mean() > 0.002     # the skin shows
    rc = main(["render", str(asf), str(amc), "-o", str(tmp_path / "x.png"),
               "--skin-opacity", "1.5"])
    assert rc == 2
    assert "opacity" in capsys.readouterr().err


def test_low_detail_skin_keeps_its_surface(scene):
    """The clustered skin drawn at low detail: fewer triangles, each cluster at the mean
    of its members, every cluster within a cell of the surface it came from, unit
    normals."""
    from musclemotion.render.video import SkinLod
    b, sk = scene.skin_binding, scene.skin
    cell = 0.03
    lod = SkinLod(b.bind_vertices_m, b.faces, cell)
    assert len(lod.faces) < 0.7 * len(b.faces) and lod.n_vertices < len(b.bind_vertices_m)
    p, n, c = lod.apply(sk.vertices_m[20], sk.normals[20], sk.correction_mm[20])
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    from scipy.spatial import cKDTree
    dist, _ = cKDTree(sk.vertices_m[20]).query(p)
    assert dist.max() < 2 * cell
    assert abs(float(c.max()) - float(sk.correction_mm[20].max())) < 0.5 * float(
        sk.correction_mm[20].max())
    assert lod.faces.min() >= 0 and lod.faces.max() < lod.n_vertices
