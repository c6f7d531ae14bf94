"""Headless rendering: stills, frame differences, determinism, video round trip, the
EGL-missing message.

Pixels are located with a pinhole projection written here from the camera's eye, target
and field of view (independent of the renderer's matrices), so a wrong transform,
flip or framing makes these tests fail.
"""

from __future__ import annotations

import numpy as np
import pytest

from musclemotion.errors import MusclemotionError
from musclemotion.render.colours import BACKGROUND
from musclemotion.render.gl import GL_PACKAGES, GLRenderer, open_context
from musclemotion.render.synthetic import JOINTS, arm_curl_scene
from musclemotion.render.video import (
    RenderOptions,
    SceneFrames,
    render_frames,
    render_image,
    render_still,
    render_video,
)

W, H = 320, 240


def project(point: np.ndarray, eye: np.ndarray, target: np.ndarray, fov_y_deg: float,
            width: int = W, height: int = H) -> tuple[float, float]:
    """Pixel (column, row from the top) of a world point seen by a pinhole camera."""
    f = target - eye
    f = f / np.linalg.norm(f)
    r = np.cross(f, [0.0, 1.0, 0.0])
    r = r / np.linalg.norm(r)
    u = np.cross(r, f)
    d = point - eye
    x, y, z = d @ r, d @ u, d @ f
    t = np.tan(np.radians(fov_y_deg) / 2)
    ndc_x = x / (z * t * width / height)
    ndc_y = y / (z * t)
    return (ndc_x + 1) / 2 * width, (1 - ndc_y) / 2 * height


def window(img: np.ndarray, col: float, row: float, half: int = 3) -> np.ndarray:
    """Pixels ``[k, 3]`` (int) in a square of side 2*half+1 around (col, row)."""
    c, r = int(round(col)), int(round(row))
    return img[max(r - half, 0):r + half + 1, max(c - half, 0):c + half + 1].reshape(-1, 3)\
        .astype(int)


def is_muscle_red(px: np.ndarray) -> np.ndarray:
    return (px[:, 0] > 70) & (px[:, 0] > 1.7 * px[:, 1]) & (px[:, 0] > 1.7 * px[:, 2])


def is_ivory(px: np.ndarray) -> np.ndarray:
    r, g, b = px[:, 0], px[:, 1], px[:, 2]
    return (r > 140) & (g > 130) & (r >= b + 12) & (np.abs(r - g) < 30)


@pytest.fixture(scope="module")
def scene():
    return arm_curl_scene(n_frames=41, fps=30.0, curl_deg=130.0)


@pytest.fixture(scope="module")
def renderer():
    r = GLRenderer(W, H, aa="fxaa")
    yield r
    r.close()


def joint(scene, name: str, frame: int, end: bool = True) -> np.ndarray:
    j = JOINTS.index(name)
    return (scene.joint_positions if end else scene.joint_starts)[frame, j]


def test_still_shows_body_muscles_and_bones(scene, renderer, tmp_path):
    opts = RenderOptions(width=W, height=H, camera="front", overlay=False)
    path = tmp_path / "still.png"
    img = render_still(scene, path, frame=0, options=opts)
    from PIL import Image
    assert np.array_equal(np.asarray(Image.open(path).convert("RGB")), img)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8

    # the body: where the image differs from the same view with no parts at all
    from dataclasses import replace
    empty = render_image(replace(scene, parts=()), 0, opts)
    body = np.abs(img.astype(int) - empty.astype(int)).max(axis=-1) > 25
    assert body.sum() > 0.01 * W * H
    rows, cols = np.nonzero(body)
    assert rows.min() > 2 and rows.max() < H - 3 and cols.min() > 2 and cols.max() < W - 3
    # the top-left corner is sky
    assert np.abs(img[:5, :5].reshape(-1, 3) / 255.0 - BACKGROUND).max() < 0.03

    cam = SceneFrames(scene, opts).camera
    eye, tgt = cam.eye[0], cam.target[0]
    for name in JOINTS:   # every joint projects inside the body's bounding box
        c, r = project(joint(scene, name, 0), eye, tgt, opts.fov_y_deg)
        assert cols.min() - 4 <= c <= cols.max() + 4 and rows.min() - 4 <= r <= rows.max() + 4
    # muscle red at the biceps belly of each arm (in front of the humerus, facing us)
    for side in ("left", "right"):
        part = next(p for p in scene.parts if p.name == f"muscle/{side}/biceps/0")
        c, r = project(part.translation[0], eye, tgt, opts.fov_y_deg)
        assert is_muscle_red(window(img, c, r, 1)).mean() > 0.6, side
    # ivory bone at the skull and the pelvis
    for name in ("bone/skull", "bone/pelvis"):
        part = next(p for p in scene.parts if p.name == name)
        centre = part.translation[0] + (0 if name.endswith("skull") else
                                         0.5 * part.scale[0, 2] * part.rotation[0, :, 2])
        c, r = project(centre, eye, tgt, opts.fov_y_deg)
        assert is_ivory(window(img, c, r, 1)).mean() > 0.5, name


def test_arm_curl_frames_differ_where_the_forearm_is(scene, renderer):
    opts = RenderOptions(width=W, height=H, camera="side", overlay=False)
    frames = SceneFrames(scene, opts)
    a, b = (im.astype(int) for im in render_frames(frames, [0, 20], renderer))
    changed = np.abs(a - b).max(axis=-1) > 30
    eye, tgt = frames.camera.eye[0], frames.camera.target[0]
    assert np.allclose(frames.camera.eye[20], eye)       # the subject stands still
    for k in (0, 20):   # the left forearm's middle, in each frame, is where pixels changed
        mid = 0.5 * (joint(scene, "lradius", k, end=False) + joint(scene, "lradius", k))
        c, r = project(mid, eye, tgt, opts.fov_y_deg)
        assert changed[int(r) - 2:int(r) + 3, int(c) - 2:int(c) + 3].any(), k
    # the legs and the head do not move
    for name in ("lfemur", "head"):
        mid = 0.5 * (joint(scene, name, 0, end=False) + joint(scene, name, 0))
        c, r = project(mid, eye, tgt, opts.fov_y_deg)
        assert not changed[int(r) - 3:int(r) + 4, int(c) - 3:int(c) + 4].any(), name
    assert 0.002 * W * H < changed.sum() < 0.2 * W * H


def test_rgba_frames_are_the_rgb_frames_with_opaque_alpha(scene, renderer):
    frames = SceneFrames(scene, RenderOptions(width=W, height=H, camera="follow"))
    rgb = next(iter(render_frames(frames, [20], renderer)))
    rgba = next(iter(render_frames(frames, [20], renderer, channels=4)))
    assert rgba.shape == (H, W, 4)
    assert np.array_equal(rgba[..., :3], rgb)
    assert (rgba[..., 3] == 255).all()


def test_same_input_same_image(scene):
    opts = RenderOptions(width=W, height=H, camera="follow", color_by="activation")
    one = render_image(scene, 13, opts)
    two = render_image(scene, 13, opts)         # a fresh renderer and context
    assert np.array_equal(one, two)
    other = render_image(scene, 14, opts)
    assert not np.array_equal(one, other)


@pytest.mark.parametrize("aa", ["none", "msaa"])
def test_anti_aliasing_modes_agree_away_from_edges(scene, aa):
    base = RenderOptions(width=W, height=H, camera="front", overlay=False)
    from dataclasses import replace
    ref = render_image(scene, 20, base).astype(int)
    img = render_image(scene, 20, replace(base, aa=aa)).astype(int)
    diff = np.abs(ref - img).max(axis=-1)
    assert np.median(diff) <= 2               # same picture ...
    assert (diff > 40).mean() < 0.02          # ... differing only along edges


def test_colour_by_activation_and_legend(scene):
    opts = RenderOptions(width=W, height=H, camera="left-arm", overlay=False,
                         color_by="activation")
    frames = SceneFrames(scene, opts)
    rest, peak = render_frames(frames, [0, 20])
    part = next(p for p in scene.parts if p.name == "muscle/left/biceps/0")
    assert part.values["activation"][0] < 0.05 and part.values["activation"][20] > 0.95
    eye, tgt = frames.camera.eye[0], frames.camera.target[0]
    c0, r0 = project(part.translation[0], eye, tgt, opts.fov_y_deg)
    c1, r1 = project(part.translation[20], frames.camera.eye[20], frames.camera.target[20],
                     opts.fov_y_deg)
    relaxed = window(rest, c0, r0, 1).mean(axis=0)
    active = window(peak, c1, r1, 1).mean(axis=0)
    # relaxed: pale pink (blue well above zero); fully active: orange-yellow (green high)
    assert relaxed[2] > 0.5 * relaxed[0]
    assert active[1] > 0.55 * active[0] and active[2] < 0.45 * active[0]
    # the legend (bottom right) is only there when colouring by a value; where it lies is
    # found from the overlay itself (its size follows the font Pillow ships)
    from dataclasses import replace
    plain = render_image(scene, 20, replace(opts, color_by="anatomy"))
    rows, cols = np.nonzero(_overlay_footprint(frames))
    assert rows.min() > H // 2 and cols.min() > W // 2          # bottom right
    corner = np.s_[rows.min():rows.max() + 1, cols.min():cols.max() + 1]
    assert np.abs(peak[corner].astype(int) - plain[corner].astype(int)).max() > 60


def _overlay_footprint(frames: SceneFrames) -> np.ndarray:
    """``[H, W]`` where the renderer's overlay draws (applied to a mid-grey frame)."""
    grey = np.full((frames.options.height, frames.options.width, 3), 128, np.uint8)
    return (frames.overlay().apply(grey.copy(), 0.0, 1) != grey).any(axis=-1)


def test_overlay_caption_drawn_top_left(scene):
    on = render_image(scene, 5, RenderOptions(width=W, height=H, overlay=True))
    off = render_image(scene, 5, RenderOptions(width=W, height=H, overlay=False))
    d = np.abs(on.astype(int) - off.astype(int)).max(axis=-1)
    # the caption's rows as the overlay lays them out (the font's size, whatever Pillow
    # ships): a top-left box, one line high
    rows, cols = np.nonzero(_overlay_footprint(
        SceneFrames(scene, RenderOptions(width=W, height=H, overlay=True))))
    top, bottom, left = rows.min(), rows.max() + 1, cols.min()
    assert top < 10 and left < 10 and bottom - top < H // 6
    assert d[top:bottom, left:W // 2].max() > 100      # white text on a dark box
    assert d[bottom:].max() == 0 and d[:top].max() == 0 and d[:, :left].max() == 0


@pytest.mark.parametrize("size", [10, 20, 31])
def test_caption_glyphs_match_pillows_own_text(size):
    """The caption's per-character glyph cache lays text out as Pillow does."""
    from musclemotion.render.overlay import GlyphCache, _font, _text_mask
    font = _font(size)
    glyphs = GlyphCache(font)
    for text in ("arm_curls     0.03 s   AMC frame 4", "55_27   41.68 s   AMC frame 5003.5",
                 "Wj|g_Q(  -0.25 .. +0.25"):
        ref, ours = _text_mask(text, font, 4), glyphs.mask(text, 4)
        assert ref.shape == ours.shape
        assert np.abs(ref - ours).max() < 0.1          # Pillow's rounding aside
        assert ref.sum() > 0.5 * size * len(text.replace(" ", ""))   # there is ink


def test_fxaa_brings_edges_closer_to_a_supersampled_render(scene):
    """Anti-aliasing, measured: against the same frame rendered at twice the size and
    averaged over 2x2 pixels (4 samples a pixel), FXAA's pixels along the body's edges
    are much closer than those of the image without anti-aliasing (4x MSAA closer still),
    and the rest of the image stays as it was."""
    base = RenderOptions(width=W, height=H, camera="left-arm", overlay=False, aa="none")
    from dataclasses import replace
    big = render_image(scene, 20, replace(base, width=2 * W, height=2 * H)).astype(float)
    ref = big.reshape(H, 2, W, 2, 3).mean(axis=(1, 3))
    plain = render_image(scene, 20, base).astype(float)
    fxaa = render_image(scene, 20, replace(base, aa="fxaa")).astype(float)
    err_plain = np.abs(plain - ref).max(axis=-1)
    err_fxaa = np.abs(fxaa - ref).max(axis=-1)
    edges = err_plain > 24
    assert edges.sum() > 100
    assert err_fxaa[edges].mean() < 0.75 * err_plain[edges].mean()
    msaa = render_image(scene, 20, replace(base, aa="msaa")).astype(float)
    assert np.abs(msaa - ref).max(axis=-1)[edges].mean() < err_fxaa[edges].mean()
    assert np.median(np.abs(fxaa - plain).max(axis=-1)[~edges]) == 0


def test_video_decodes_to_frames_size_and_fps(scene, tmp_path):
    import imageio.v2 as iio
    opts = RenderOptions(width=W, height=H, camera="side", overlay=False)
    path = tmp_path / "clip.mp4"
    n = render_video(scene, path, fps=24.0, options=opts, quiet=True)
    assert n == scene.n_frames
    assert not list(tmp_path.glob(".clip*"))     # the temporary file was renamed
    reader = iio.get_reader(path, format="ffmpeg")
    meta = reader.get_meta_data()
    frames = [f for f in reader]
    reader.close()
    assert len(frames) == scene.n_frames
    assert frames[0].shape == (H, W, 3)
    assert meta["fps"] == pytest.approx(24.0)
    assert meta["codec"] == "h264"
    # frames come out in order: decoded frame k matches still k, not still 0
    s0, s20 = render_frames(SceneFrames(scene, opts), [0, 20])
    s0, s20, d0, d20 = (x.astype(int) for x in (s0, s20, frames[0], frames[20]))
    assert np.abs(d0 - s0).mean() < 3.0 and np.abs(d20 - s20).mean() < 3.0   # lossy, close
    moved = np.abs(s0 - s20).max(axis=-1) > 40      # where the forearm was or is
    assert moved.sum() > 50
    assert np.abs(d20 - s20)[moved].mean() < 0.3 * np.abs(d20 - s0)[moved].mean()


def test_egl_missing_gives_one_line(monkeypatch):
    monkeypatch.setenv("MUSCLEMOTION_GL_BACKEND", "broken")
    with pytest.raises(MusclemotionError) as info:
        open_context()
    msg = info.value.one_line()
    assert "\n" not in msg and GL_PACKAGES in msg


def test_egl_failure_inside_moderngl_gives_one_line(monkeypatch):
    import moderngl

    def fail(*a, **k):
        raise Exception("eglInitialize failed\n(0x3001)")
    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    with pytest.raises(MusclemotionError) as info:
        GLRenderer(W, H)
    msg = info.value.one_line()
    assert "\n" not in msg and "eglInitialize failed (0x3001)" in msg and GL_PACKAGES in msg


def test_follow_camera_is_smooth_and_keeps_up_with_a_steady_walk():
    from musclemotion.render.camera import camera_path
    fps, n, speed = 30.0, 240, 1.2
    walk = arm_curl_scene(n_frames=n, fps=fps, walk_m_per_s=speed)
    rng = np.random.default_rng(7)
    jitter = rng.normal(0.0, 0.02, (n, 3))          # 2 cm of mocap jitter on the root
    walk.joint_positions[:, 0] += jitter
    cam = camera_path(walk, "follow")
    t = np.arange(n) / fps
    x_true = speed * t                               # where the root really goes
    # keeps up with the walk at every frame, the ends included (no lag, no overshoot)
    assert np.abs(cam.target[:, 0] - x_true).max() < 0.015
    # the eye moves with the target, a fixed offset away
    off = cam.eye - cam.target
    assert np.allclose(off, off[0], atol=1e-9)
    # jitter is gone: frame-to-frame acceleration far below the root's
    acc_root = np.diff(walk.joint_positions[:, 0, 0], 2)
    acc_cam = np.diff(cam.target[:, 0], 2)
    assert np.abs(acc_cam).max() < 0.02 * np.abs(acc_root).max()
    # every joint of every frame inside the view
    for k in range(0, n, 20):
        for j in range(len(JOINTS)):
            c, r = project(walk.joint_positions[k, j], cam.eye[k], cam.target[k],
                           cam.fov_y_deg, 1280, 720)
            assert 0 < c < 1280 and 0 < r < 720


def test_arm_cameras_look_at_their_arm():
    from musclemotion.render.camera import camera_path
    s = arm_curl_scene(n_frames=41, fps=30.0)
    for side in ("left", "right"):
        cam = camera_path(s, f"{side}-arm")
        p = side[0]
        shoulder = s.joint_starts[:, JOINTS.index(f"{p}humerus")]
        wrist = s.joint_positions[:, JOINTS.index(f"{p}radius")]
        # the target is near the arm and the eye on that arm's side (+x is the left)
        mid = 0.5 * (shoulder + wrist)
        assert np.linalg.norm(cam.target - mid, axis=-1).max() < 0.2
        sign = 1 if side == "left" else -1
        assert np.all(sign * (cam.eye[:, 0] - cam.target[:, 0]) > 0.3)
        # closer than the whole-body camera
        body = camera_path(s, "front")
        assert (np.linalg.norm(cam.eye - cam.target, axis=-1).max()
                < 0.6 * np.linalg.norm(body.eye - body.target, axis=-1).min())


def test_orbit_camera_circles_at_the_stated_rate():
    from musclemotion.render.camera import ORBIT_PERIOD_S, camera_path
    s = arm_curl_scene(n_frames=91, fps=30.0)
    cam = camera_path(s, "orbit")
    off = cam.eye - cam.target
    ang = np.unwrap(np.arctan2(off[:, 0], off[:, 2]))
    # closed form: 2 pi t / period, the same horizontal distance and height throughout
    np.testing.assert_allclose(ang - ang[0], 2 * np.pi * s.times_s / ORBIT_PERIOD_S, atol=1e-9)
    horiz = np.linalg.norm(off[:, [0, 2]], axis=1)
    np.testing.assert_allclose(horiz, horiz[0], rtol=1e-9)
    np.testing.assert_allclose(off[:, 1], off[0, 1], rtol=1e-9)


def test_colour_by_strain_shortened_muscle_is_blue(scene):
    opts = RenderOptions(width=W, height=H, camera="left-arm", overlay=False,
                         color_by="strain")
    frames = SceneFrames(scene, opts)
    rest, peak = render_frames(frames, [0, 20])
    part = next(p for p in scene.parts if p.name == "muscle/left/biceps/0")
    strain = part.values["strain"]
    assert strain[20] < -0.05 and strain[0] > strain[20] + 0.1  # curled: biceps shorter
    rgb = {}
    for k, img in ((0, rest), (20, peak)):
        c, r = project(part.translation[k], frames.camera.eye[k], frames.camera.target[k],
                       opts.fov_y_deg)
        rgb[k] = window(img, c, r, 1).mean(axis=0)
    assert rgb[20][2] > rgb[20][0] + 20                          # shortened: blue
    assert rgb[0][2] - rgb[0][0] < rgb[20][2] - rgb[20][0] - 30  # longer: less blue
    assert frames.legend is not None and frames.legend[0] == "strain"
    assert frames.legend[2] >= abs(strain[20]) * 0.5


def test_encoder_failure_is_a_musclemotion_error(tmp_path):
    from musclemotion.render.video import VideoWriter
    w = VideoWriter(tmp_path / "x.notavideoformat", 64, 48, 10.0)   # ffmpeg cannot mux
    frame = np.zeros((48, 64, 3), np.uint8)
    with pytest.raises(MusclemotionError) as info:
        for _ in range(200):
            w.write(frame)
        w.close()
    assert "ffmpeg" in info.value.one_line() and "\n" not in info.value.one_line()
    with pytest.raises(MusclemotionError):
        VideoWriter(tmp_path / "odd.mp4", 63, 48, 10.0)
    with pytest.raises(MusclemotionError):
        VideoWriter(tmp_path / "x.mp4", 64, 48, 10.0, channels=2)
    w = VideoWriter(tmp_path / "rgba.mp4", 64, 48, 10.0, channels=4)
    with pytest.raises(MusclemotionError, match=r"\[48, 64, 4\]"):
        w.write(np.zeros((48, 64, 3), np.uint8))      # RGB into an RGBA writer
    w.abort()


def test_fxaa_tiles_hold_every_body_pixel(scene):
    """FXAA runs only over SceneFrames.aa_tiles: every pixel the body covers (the image
    minus the same view without parts) must lie inside one of them, and they cover much
    less than the image."""
    from dataclasses import replace
    for camera in ("follow", "left-arm"):
        opts = RenderOptions(width=W, height=H, camera=camera, overlay=False, aa="none")
        frames = SceneFrames(scene, opts)
        empty = SceneFrames(replace(scene, parts=()), opts)
        for k in (0, 20):
            full = render_frames(frames, [k]).__next__().astype(int)
            bare = render_frames(empty, [k]).__next__().astype(int)
            body = np.abs(full - bare).max(axis=-1) > 8
            assert body.sum() > 100
            covered = np.zeros_like(body)
            for x0, y0, x1, y1 in frames.aa_tiles[k].astype(int):
                covered[y0:y1, x0:x1] = True
            assert not (body & ~covered).any()
            assert covered.mean() < 0.6


def test_fxaa_over_tiles_equals_fxaa_over_the_whole_image_inside_them(scene, renderer):
    from dataclasses import replace
    frames = SceneFrames(scene, RenderOptions(width=W, height=H, camera="follow",
                                              overlay=False))
    renderer.load_meshes(frames.meshes)
    tiled = renderer.draw(frames.frame(20)).astype(int)
    whole = renderer.draw(replace(frames.frame(20), aa_tiles=None)).astype(int)
    plain = GLRenderer(W, H, aa="none")
    try:
        plain.load_meshes(frames.meshes)
        bare = plain.draw(frames.frame(20)).astype(int)
    finally:
        plain.close()
    inside = np.zeros((H, W), bool)
    for x0, y0, x1, y1 in frames.aa_tiles[20].astype(int):
        inside[y0:y1, x0:x1] = True
    assert np.array_equal(tiled[inside], whole[inside])
    assert np.array_equal(tiled[~inside], bare[~inside])     # untouched outside
    assert (tiled[inside] != bare[inside]).any()              # and FXAA did work inside


def test_cluster_vertices_keeps_the_surface():
    """The low-detail simplification: fewer triangles, every new vertex within a cell of
    the original surface (closed form: the unit sphere's radius is 1)."""
    from musclemotion.geometry.primitives import unit_sphere
    from musclemotion.render.video import cluster_vertices
    fine = unit_sphere(48, 96)
    cell = 0.08
    small = cluster_vertices(fine, cell)
    assert small.faces.shape[0] < 0.5 * fine.faces.shape[0]
    r = np.linalg.norm(small.vertices, axis=1)
    assert np.all(np.abs(r - 1.0) < np.sqrt(3) * cell)
    assert np.allclose(np.linalg.norm(small.normals, axis=1), 1.0, atol=1e-5)
    # normals still point outward (a sphere's normal is its position direction)
    assert np.all(np.sum(small.normals * small.vertices / r[:, None], axis=1) > 0.9)
    assert small.faces.max() < small.vertices.shape[0]


def test_low_detail_primitives_keep_their_surfaces(scene):
    """At low detail the shared unit sphere, tube and cone are drawn with fewer
    triangles: every vertex on the closed-form surface with its analytic normal, the
    sphere's triangles within the chord error 1 - cos(pi / segments) of it, and a still
    of the synthetic scene (bellies, tendons, cylinder bones) drawn at low detail stays
    close to the full-detail one (a flipped winding or a wrong normal would not)."""
    from musclemotion.geometry.primitives import unit_cone, unit_cylinder, unit_sphere
    from musclemotion.render.video import LOW_CONE, LOW_SPHERE, LOW_TUBE, _coarser
    sphere, tube, cone = (_coarser(m) for m in (unit_sphere(), unit_cylinder(), unit_cone()))
    assert sphere.faces.shape[0] < unit_sphere().faces.shape[0]
    assert tube.faces.shape[0] == 2 * LOW_TUBE < unit_cylinder().faces.shape[0]
    assert cone.faces.shape[0] == 2 * LOW_CONE[0] < unit_cone().faces.shape[0]
    assert np.allclose(np.linalg.norm(sphere.vertices, axis=1), 1.0, atol=1e-6)
    assert np.allclose(sphere.normals, sphere.vertices, atol=1e-6)
    corners = sphere.vertices[sphere.faces]                          # [T, 3, 3]
    mid = np.linalg.norm(corners.mean(axis=1), axis=1)               # the centroids
    chord = 1.0 - np.cos(np.pi / min(LOW_SPHERE[0], LOW_SPHERE[1] / 2))
    assert mid.min() > 1.0 - chord
    rt = np.hypot(tube.vertices[:, 0], tube.vertices[:, 1])
    assert np.allclose(rt, 1.0, atol=1e-6) and set(np.round(tube.vertices[:, 2], 6)) == {0, 1}
    side = cone.normals[:, 2] > 0                                    # not the base disc
    rc = np.hypot(cone.vertices[side, 0], cone.vertices[side, 1])
    assert np.allclose(rc, 1.0 - cone.vertices[side, 2], atol=1e-6)  # radius 1 - z
    for m in (sphere, tube, cone):                                   # outward winding
        tri = m.vertices[m.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        assert np.all(np.sum(n * m.normals[m.faces].mean(axis=1), axis=1) > 0)
    opts = RenderOptions(width=W, height=H, overlay=False)
    full = render_image(scene, 20, RenderOptions(width=W, height=H, overlay=False,
                                                 detail="full")).astype(float)
    low = render_image(scene, 20, RenderOptions(width=W, height=H, overlay=False,
                                                detail="low")).astype(float)
    assert opts.detail == "auto"
    psnr = 10 * np.log10(255.0 ** 2 / np.mean((low - full) ** 2))
    assert psnr > 35.0, psnr
    assert np.mean(np.abs(low - full).max(axis=-1) > 16) < 0.01     # a few edge pixels


def test_covered_tiles_matches_a_per_tile_check():
    """covered_tiles (bisection + a difference grid) against each tile tested against
    each rectangle directly, on random rectangles, some on tile edges exactly, some
    empty, outside the image or NaN."""
    from musclemotion.render.video import covered_tiles
    rng = np.random.default_rng(7)
    f, q, nx, ny, tile = 5, 300, 20, 12, 16
    r = np.empty((f, q, 4))
    r[..., 0] = rng.uniform(-60, 360, (f, q))
    r[..., 1] = rng.uniform(-60, 230, (f, q))
    r[..., 2] = r[..., 0] + rng.uniform(-20, 90, (f, q))
    r[..., 3] = r[..., 1] + rng.uniform(-20, 90, (f, q))
    r[:, :80] = np.round(r[:, :80] / tile) * tile
    r[0, 0] = np.nan
    r[1, :] = -100.0                                              # a frame with nothing
    got = covered_tiles(r, nx, ny, tile)
    want = np.zeros((f, ny, nx), bool)
    for k in range(f):
        for x0, y0, x1, y1 in r[k]:
            for i in range(ny):
                for j in range(nx):
                    if j * tile + tile > x0 and j * tile < x1 and \
                            i * tile + tile > y0 and i * tile < y1:
                        want[k, i, j] = True
    assert want.any() and not want[1].any()
    assert np.array_equal(got, want)
