"""The viewer in a real browser (Debian Chromium, WebGL on SwiftShader).

One viewer serves the synthetic two-arm scene (sticks, bones, biceps and triceps with
tendons per arm) on a free port for the module; each test loads the page afresh.
Pictures are judged by pixel statistics of the scene alone: the WebGL canvas, shot with
every other element of the page hidden (viser's notices, panel and logo, whatever their
size in this browser), each picture one the page drew after the state it should show was
sent (a WebGL draw-call counter is the page's signal).  In the scene, muscles are the only
strongly red tissue and the highlight the only yellow one, so counting such pixels tells
whether they are drawn.  Screenshots are kept in test-artifacts/.
"""

from __future__ import annotations

import re
import socket
import threading
import time
from io import BytesIO

import numpy as np
import pytest

pytestmark = pytest.mark.browser

viser = pytest.importorskip("viser", reason="viser is not installed (pip install -e '.[view]')")


@pytest.fixture(scope="module")
def viewer():
    from musclemotion.view.server import Viewer
    from musclemotion.view.synthetic import synthetic_scene

    scene, curves = synthetic_scene(n_frames=90, fps=30.0)
    # toon shading: its shaders compile in seconds on SwiftShader, the standard (PBR)
    # ones take 10-15 s; the sample test below keeps the default
    v = Viewer(scene, curves=curves, port=0, material="toon3")
    try:
        yield v
    finally:
        port = v.port
        v.stop()
        # the server is really gone: the port binds again and our threads have ended
        with socket.socket() as s:  # (SO_REUSEADDR: closed connections may be in TIME_WAIT)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", port))
        assert not [t for t in threading.enumerate() if t.name.startswith("musclemotion-view")]


#: limits (s) of the waits: generous, for software WebGL (SwiftShader) on a busy 2-core
#: machine, where a frame can take seconds; a wait ends as soon as its condition holds
PAGE_S = 60.0    # the page's DOM and the server's state
DRAW_S = 180.0   # pictures (the standard PBR shaders alone compile in 10-15 s when idle)
PAGE_MS = int(PAGE_S * 1000)

#: Run in every page before its own scripts: marks each canvas that gets a WebGL context
#: (``data-mm-webgl``: the scene, found by what it is, not where it sits) and counts WebGL
#: draw calls in ``window.__mmDraws`` (the page's own "a frame was drawn" signal).
PAGE_PROBES = """(() => {
  window.__mmDraws = 0;
  const getContext = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (type, ...rest) {
    const ctx = getContext.call(this, type, ...rest);
    if (ctx && String(type).startsWith('webgl')) this.dataset.mmWebgl = '1';
    return ctx;
  };
  for (const C of [window.WebGLRenderingContext, window.WebGL2RenderingContext]) {
    if (!C) continue;
    for (const name of ['drawArrays', 'drawElements', 'drawArraysInstanced',
                        'drawElementsInstanced', 'drawRangeElements']) {
      const draw = C.prototype[name];
      if (typeof draw !== 'function') continue;
      C.prototype[name] = function (...args) { window.__mmDraws++; return draw.apply(this, args); };
    }
  }
})();"""

#: Show only the scene's canvas (every other element hidden, layout unchanged) and return
#: its box; undone by SHOW_ALL.  Overlays (notices, the panel, the logo) are whatever the
#: page draws besides the WebGL canvas, whatever their size or place in this version.
SHOW_SCENE_ONLY = """() => {
  const scene = [...document.querySelectorAll('canvas[data-mm-webgl]')];
  if (scene.length !== 1) return scene.length;
  const style = document.createElement('style');
  style.id = 'mm-scene-only';
  style.textContent = '* { visibility: hidden !important; } ' +
                      'canvas[data-mm-webgl] { visibility: visible !important; }';
  document.head.appendChild(style);
  const r = scene[0].getBoundingClientRect();
  return {x: r.x, y: r.y, width: r.width, height: r.height};
}"""
SHOW_ALL = "() => document.getElementById('mm-scene-only')?.remove()"


def _wait(cond, timeout_s=PAGE_S, what="condition"):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = cond()
        if isinstance(value, np.ndarray) or value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def _open_page(browser, url):
    """A new 1280x720 page with the probes, console errors collected in
    ``console_errors``, loaded from ``url`` until the frame readout shows."""
    context = browser.new_context(viewport={"width": 1280, "height": 720})
    context.add_init_script(PAGE_PROBES)
    context.set_default_timeout(PAGE_MS)  # playwright's 30 s is short for SwiftShader under load
    page = context.new_page()
    page.console_errors = []
    page.on("console", lambda m: m.type == "error" and page.console_errors.append(m.text))
    page.on("pageerror", lambda e: page.console_errors.append(str(e)))
    page.goto(url)
    page.get_by_text("Frame 1 /").first.wait_for(timeout=PAGE_MS)
    return context, page


def _scene_box(page) -> dict:
    """The scene canvas's box on the page (CSS pixels)."""
    box = page.evaluate(SHOW_SCENE_ONLY)
    page.evaluate(SHOW_ALL)
    assert isinstance(box, dict), f"{box} WebGL canvases on the page, expected 1"
    return box


def _scene_pixels(page, path=None) -> np.ndarray:
    """The scene as RGB ints ``[H, W, 3]`` (CSS pixels): a screenshot of the WebGL canvas
    with everything else on the page hidden for the moment, so no overlay can count.

    (A page screenshot: an element screenshot waits for the canvas to be "stable", which
    takes long on SwiftShader.)
    """
    from PIL import Image

    box = page.evaluate(SHOW_SCENE_ONLY)
    try:
        assert isinstance(box, dict), f"{box} WebGL canvases on the page, expected 1"
        png = page.screenshot(path=None if path is None else str(path), clip=box,
                              timeout=DRAW_S * 1000)  # SwiftShader on a loaded machine
    finally:
        page.evaluate(SHOW_ALL)
    return np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(int)


def _draws(page) -> int:
    return int(page.evaluate("window.__mmDraws"))


def _drawn_scene(page, path=None) -> np.ndarray:
    """The scene's pixels once the page has drawn a frame after this call began (so what
    the page had received by then is in the picture)."""
    n0 = _draws(page)
    _wait(lambda: _draws(page) > n0, DRAW_S, "the page to draw a frame")
    return _scene_pixels(page, path)


def _scene_when(page, ok, what, path=None) -> np.ndarray:
    """The first freshly drawn picture of the scene for which ``ok(pixels)`` holds."""
    return _wait(lambda: (lambda p: p if ok(p) else None)(_drawn_scene(page, path)),
                 DRAW_S, what)


def _settled_scene(page, ok, what, path=None) -> np.ndarray:
    """Like :func:`_scene_when`, and the same picture drawn twice in a row (the page has
    finished drawing the state it was sent)."""
    last: list[np.ndarray] = []

    def settled():
        p = _drawn_scene(page, path)
        same = bool(last) and np.array_equal(p, last[0])
        last[:] = [p]
        return p if same and ok(p) else None

    return _wait(settled, DRAW_S, what)


def _on_scene(page, x: float, y: float) -> bool:
    """Whether a click at page point (x, y) lands on the scene canvas (not on an overlay)."""
    return bool(page.evaluate(
        "([x, y]) => document.elementFromPoint(x, y)?.dataset?.mmWebgl === '1'", [x, y]))


def _red(px: np.ndarray) -> int:
    """Pixels of the muscle colour (shaded): red well above green and blue."""
    r, g, b = px[..., 0], px[..., 1], px[..., 2]
    return int(np.count_nonzero((r > 90) & (r - g > 50) & (r - b > 50) & (g < 200)))


def _yellow_mask(px: np.ndarray) -> np.ndarray:
    """Pixels of the highlight colour: red and green high, blue low."""
    r, g, b = px[..., 0], px[..., 1], px[..., 2]
    return (r > 150) & (g > 110) & (b < 90) & (r - b > 100)


def _yellow(px: np.ndarray) -> int:
    return int(np.count_nonzero(_yellow_mask(px)))


def _client(viewer):
    clients = _wait(lambda: viewer.server.get_clients(), what="the page to connect")
    client = list(clients.values())[-1]
    _wait(lambda: client.camera._state.update_timestamp != 0.0, what="the camera state")
    return client


@pytest.fixture(scope="module")
def live_page(browser, viewer, artifacts_dir):
    """The viewer's page, loaded once for the module (the first WebGL frames take many
    seconds on SwiftShader), with console errors collected in ``console_errors``."""
    t0 = time.monotonic()
    context, page = _open_page(browser, viewer.url)
    _scene_when(page, lambda p: _red(p) > 200, "the muscles to be drawn")
    print(f"page loaded and drawn after {time.monotonic() - t0:.1f} s")
    try:
        yield page
    finally:
        context.close()


def _reset(page, viewer, frame, name, artifacts_dir):
    """Paused at ``frame``, nothing selected, every layer on; wait until the page shows
    it; return the scene's pixels (kept as ``viewer-NAME.png``)."""
    viewer.pause()
    viewer.select(None)
    for layer in ("skeleton", "bones", "muscles", "tendons"):
        viewer.set_layer_visible(layer, True)
    viewer.set_frame(frame)
    page.get_by_text(f"Frame {frame + 1} /").first.wait_for(timeout=PAGE_MS)
    return _settled_scene(page, lambda p: _red(p) > 200 and _yellow(p) == 0,
                          "the reset picture", artifacts_dir / f"viewer-{name}.png")


def _frame_readout(page) -> int:
    text = page.get_by_text(re.compile(r"Frame \d+ / \d+")).first.inner_text()
    return int(re.search(r"Frame (\d+) /", text).group(1))


def test_page_shows_the_body(live_page, viewer, artifacts_dir):
    page = live_page
    px = _reset(page, viewer, 0, "initial", artifacts_dir)
    # not blank: many distinct colours, a spread of brightness, and muscle-red pixels
    assert px.std() > 8.0
    assert len(np.unique(px.reshape(-1, 3), axis=0)) > 200
    assert _red(px) > 1000
    assert not [e for e in page.console_errors if "WebGL" not in e and "favicon" not in e]


def test_play_advances_the_frame_readout(live_page, viewer, artifacts_dir):
    page = live_page
    before = _reset(page, viewer, 0, "before-play", artifacts_dir)
    assert _frame_readout(page) == 1
    page.get_by_role("button", name="Play").click()
    _wait(lambda: _frame_readout(page) > 5, what="the frame readout to advance")
    assert viewer.playing
    page.get_by_role("button", name="Pause").click()
    _wait(lambda: not viewer.playing, what="pause")
    # the page catches up with the frame playback stopped at, and stays there
    _wait(lambda: _frame_readout(page) == viewer.frame + 1,
          what=f"the readout to show the paused frame {viewer.frame + 1}")
    shown = _frame_readout(page)
    assert shown == viewer.frame + 1 > 5
    time.sleep(1.0)
    assert _frame_readout(page) == shown  # paused: it stays
    # the arms moved: the picture differs from frame 1
    after = _settled_scene(page, lambda p: True, "the paused frame to be drawn",
                           artifacts_dir / "viewer-after-play.png")
    assert np.abs(after - before).sum(axis=-1).astype(bool).mean() > 0.002


def test_select_from_list_shows_plot_and_highlight(live_page, viewer, artifacts_dir):
    page = live_page
    px0 = _reset(page, viewer, 30, "before-select", artifacts_dir)
    assert _yellow(px0) == 0
    # the dropdown (a combobox opening a list of options), found by its label
    select = page.get_by_role("combobox", name="Muscle", exact=True)
    assert select.input_value() == "(none)"
    select.click()
    page.get_by_role("option", name="right biceps_long").click()
    _wait(lambda: viewer.selected == ("right", "biceps_long"), what="the selection")
    page.get_by_text("Selected: right biceps_long").wait_for(timeout=PAGE_MS)
    plot = page.locator(".uplot")
    plot.first.wait_for(state="visible", timeout=PAGE_MS)
    assert plot.first.bounding_box()["height"] > 50
    for series in ("length (cm)", "strain", "activation"):
        assert page.locator(".uplot .u-legend").first.get_by_text(series).count() >= 1
    page.screenshot(path=str(artifacts_dir / "viewer-selected-list-page.png"))
    px = _scene_when(page, lambda p: _yellow(p) > 200, "the highlight",
                     artifacts_dir / "viewer-selected-list.png")
    assert _yellow(px) > 200


def test_click_on_a_muscle_selects_it(live_page, viewer, artifacts_dir):
    page = live_page
    _reset(page, viewer, 0, "before-click", artifacts_dir)
    client = _client(viewer)
    key = ("left", "biceps_long")
    uv = viewer.screen_positions(key, client.camera)[0]
    box = _scene_box(page)
    x, y = box["x"] + uv[0] * box["width"], box["y"] + uv[1] * box["height"]
    assert 0 < uv[0] < 1 and 0 < uv[1] < 1
    assert _on_scene(page, x, y), f"({x:.0f}, {y:.0f}) is under an overlay"
    page.mouse.click(x, y)
    # (the page picks what was clicked by drawing: as slow as a frame)
    _wait(lambda: viewer.selected == key, DRAW_S,
          f"a click at ({x:.0f}, {y:.0f}) to select {key}")
    page.get_by_text("Selected: left biceps_long").wait_for(timeout=PAGE_MS)
    page.locator(".uplot").first.wait_for(state="visible", timeout=PAGE_MS)
    px = _scene_when(page, lambda p: _yellow(p) > 200, "the highlight",
                     artifacts_dir / "viewer-selected-click.png")
    page.screenshot(path=str(artifacts_dir / "viewer-selected-click-page.png"))
    # the highlight is where we clicked
    ys, xs = np.nonzero(_yellow_mask(px))
    cx, cy = uv[0] * px.shape[1], uv[1] * px.shape[0]
    assert np.min(np.hypot(xs - cx, ys - cy)) < 10


def test_toggling_muscles_off_changes_the_picture(live_page, viewer, artifacts_dir):
    page = live_page
    on = _reset(page, viewer, 0, "muscles-on", artifacts_dir)
    assert _red(on) > 1000
    page.get_by_role("checkbox", name="Muscles", exact=True).click()
    _wait(lambda: not viewer._layer_boxes["muscles"].value, what="the muscles checkbox")
    off = _scene_when(page, lambda p: _red(p) < 50, "the muscles to disappear",
                      artifacts_dir / "viewer-muscles-off.png")
    assert _red(off) < 50
    assert np.abs(off - on).sum(axis=-1).astype(bool).mean() > 0.005
    page.get_by_role("checkbox", name="Muscles", exact=True).click()
    _scene_when(page, lambda p: _red(p) > 1000, "the muscles to come back")


def test_camera_presets_move_the_camera(live_page, viewer, artifacts_dir):
    from musclemotion.view.model import camera_preset

    page = live_page
    previous = _reset(page, viewer, 0, "before-camera", artifacts_dir)
    client = _client(viewer)
    for preset in ("side", "front"):
        t0 = time.monotonic()
        page.get_by_role("button", name=preset, exact=True).click()
        pos, look = camera_preset(viewer.scene, 0, preset)
        # the click reached the server, which moved this page's camera ...
        # (the page reports its camera back while it moves there: wait for both to settle)
        _wait(lambda pos=pos, look=look: np.allclose(client.camera.position, pos, atol=1e-3)
              and np.allclose(client.camera.look_at, look, atol=1e-3),
              what=f"the {preset} camera")
        # ... and the page shows the body from there (a different picture)
        previous = _scene_when(
            page, lambda p, prev=previous: np.abs(p - prev).sum(axis=-1).astype(bool).mean()
            > 0.01, f"the {preset} view to be drawn", artifacts_dir / f"viewer-camera-{preset}.png")
        print(f"{preset}: {time.monotonic() - t0:.1f} s")


@pytest.fixture(scope="module")
def sample_viewer():
    """The viewer of the shipped sample take, built as ``musclemotion view`` builds it."""
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.geometry.build import build_scene
    from musclemotion.muscles import muscle_states
    from musclemotion.sample import sample_paths
    from musclemotion.view.model import muscle_curves
    from musclemotion.view.server import Viewer

    asf, amc = sample_paths()
    skeleton = read_asf(asf)
    motion = read_amc(amc, skeleton).select(slice(0, 120))
    scene = build_scene(skeleton, motion, title="sample")
    curves = muscle_curves(muscle_states(skeleton, motion))
    v = Viewer(scene, curves=curves, port=0)
    try:
        yield v
    finally:
        v.stop()


@pytest.mark.timeout(1500)  # SwiftShader: over 600 s at load 15 on 2 cores (about 1 min idle)
def test_sample_take_click_on_a_real_muscle(browser, sample_viewer, artifacts_dir):
    """The real pipeline's scene: drawn, and a click on the muscle nearest the camera
    (its centre projected with the page's own camera, at a point where the click reaches
    the scene rather than an overlay) selects it and plots it."""
    from musclemotion.view.model import camera_preset

    v = sample_viewer
    context, page = _open_page(browser, v.url)
    try:
        px = _scene_when(page, lambda p: _red(p) > 500, "the sample's muscles to be drawn",
                         artifacts_dir / "viewer-sample.png")
        assert len(np.unique(px.reshape(-1, 3), axis=0)) > 200
        client = _client(v)
        # the front preset for a new page has been applied
        pos, look = camera_preset(v.scene, v.frame, "front")
        _wait(lambda: np.allclose(client.camera.position, pos, atol=1e-3)
              and np.allclose(client.camera.look_at, look, atol=1e-3), what="the front camera")
        cam_pos = np.asarray(client.camera.position)
        box = _scene_box(page)
        best = None
        for key in v.curves:
            uv = v.screen_positions(key, client.camera)
            centres = [p.translation[0] for p in v.scene.layer("muscles")
                       if (p.side, p.muscle) == key]
            for (u, w), c in zip(uv, centres, strict=True):
                x, y = box["x"] + u * box["width"], box["y"] + w * box["height"]
                inside = 0.02 < u < 0.98 and 0.02 < w < 0.98 and _on_scene(page, x, y)
                dist = float(np.linalg.norm(c - cam_pos))
                if inside and (best is None or dist < best[0]):
                    best = (dist, key, x, y)
        assert best is not None, "no muscle in view"
        _, key, x, y = best
        page.mouse.click(x, y)
        _wait(lambda: v.selected is not None, DRAW_S, f"a click on {key} to select a muscle")
        assert v.selected == key
        page.get_by_text(f"Selected: {key[0]} {key[1]}").wait_for(timeout=PAGE_MS)
        page.locator(".uplot").first.wait_for(state="visible", timeout=PAGE_MS)
        _drawn_scene(page)
        page.screenshot(path=str(artifacts_dir / "viewer-sample-selected-page.png"))
    finally:
        context.close()


def test_colour_by_strain_recolours_the_muscles(live_page, viewer, artifacts_dir):
    page = live_page
    on = _reset(page, viewer, 30, "colour-tissue", artifacts_dir)
    colour = page.get_by_role("combobox", name="Colour", exact=True)
    assert colour.input_value() == "tissue"
    colour.click()
    page.get_by_role("option", name="strain", exact=True).click()
    _wait(lambda: viewer._colour_by.value == "strain", what="colour by strain")
    # at frame 31 the elbows are flexed: the biceps are shortened (blue), the triceps
    # stretched (red)
    biceps = viewer.curves[("left", "biceps_long")].strain[30]
    triceps = viewer.curves[("left", "triceps_long")].strain[30]
    assert biceps < -0.05 and triceps > 0.05

    def blue(px):  # bluish pixels (the sticks are blue too: compare with the tissue picture)
        r, g, b = px[..., 0], px[..., 1], px[..., 2]
        return int(np.count_nonzero((b > 120) & (b - r > 30) & (b - g > 15)))

    px = _scene_when(page, lambda p: blue(p) > blue(on) + 1000, "the shortened biceps in blue",
                     artifacts_dir / "viewer-colour-strain.png")
    assert _red(px) < _red(on)  # the biceps are no longer muscle-red
    colour.click()
    page.get_by_role("option", name="tissue", exact=True).click()
    _wait(lambda: viewer._colour_by.value == "tissue", what="colour by tissue")
