"""The viewer in a real browser (Debian Chromium, WebGL on SwiftShader).

One viewer serves the synthetic two-arm scene (sticks, bones, biceps and triceps with
tendons per arm) on a free port for the module; each test loads the page afresh.
Pictures are judged by pixel statistics of the canvas: muscles are the only strongly red
tissue and the highlight the only yellow one, so counting such pixels tells whether they
are drawn.  Screenshots are kept in test-artifacts/.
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


def _wait(cond, timeout_s=20.0, what="condition"):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = cond()
        if isinstance(value, np.ndarray) or value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


#: (width, height) in pixels of the canvas corners viser draws its overlays in
OVERLAY_TOP_LEFT = (330, 170)
OVERLAY_BOTTOM_LEFT = (100, 100)
#: where the control panel starts, as a fraction of the canvas width
PANEL_LEFT = 0.72


def _canvas_pixels(page, path=None) -> np.ndarray:
    """The canvas as RGB ints ``[H, W, 3]``, with viser's overlays blanked.

    A page screenshot clipped to the canvas (an element screenshot waits for the
    continuously redrawn canvas to be "stable", which takes long on SwiftShader).
    """
    from PIL import Image

    box = page.locator("canvas").first.bounding_box()
    png = page.screenshot(path=None if path is None else str(path), clip=box)
    px = np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(int)
    # the statistics ignore viser's overlays: the orange "software WebGL" notice (top
    # left), the axes gizmo with its yellow centre (bottom left) and the control panel
    # (the right quarter)
    px[:OVERLAY_TOP_LEFT[1], :OVERLAY_TOP_LEFT[0]] = 255
    px[-OVERLAY_BOTTOM_LEFT[1]:, :OVERLAY_BOTTOM_LEFT[0]] = 255
    px[:, int(px.shape[1] * PANEL_LEFT):] = 255
    return px


def _red(px: np.ndarray) -> int:
    """Pixels of the muscle colour (shaded): red well above green and blue."""
    r, g, b = px[..., 0], px[..., 1], px[..., 2]
    return int(np.count_nonzero((r > 90) & (r - g > 50) & (r - b > 50) & (g < 200)))


def _yellow(px: np.ndarray) -> int:
    """Pixels of the highlight colour: red and green high, blue low."""
    r, g, b = px[..., 0], px[..., 1], px[..., 2]
    return int(np.count_nonzero((r > 150) & (g > 110) & (b < 90) & (r - b > 100)))


def _client(viewer):
    clients = _wait(lambda: viewer.server.get_clients(), what="the page to connect")
    client = list(clients.values())[-1]
    _wait(lambda: client.camera._state.update_timestamp != 0.0, what="the camera state")
    return client


@pytest.fixture(scope="module")
def live_page(browser, viewer, artifacts_dir):
    """The viewer's page, loaded once for the module (the first WebGL frames take many
    seconds on SwiftShader), with console errors collected in ``console_errors``."""
    context = browser.new_context(viewport={"width": 1280, "height": 720})
    page = context.new_page()
    page.console_errors = []
    page.on("console", lambda m: m.type == "error" and page.console_errors.append(m.text))
    page.on("pageerror", lambda e: page.console_errors.append(str(e)))
    t0 = time.monotonic()
    page.goto(viewer.url)
    page.wait_for_selector("canvas", timeout=20_000)
    page.get_by_text("Frame 1 /").first.wait_for(timeout=20_000)
    _wait(lambda: (lambda p: p if _red(p) > 200 else None)(_canvas_pixels(page)),
          timeout_s=60.0, what="the muscles to be drawn")
    print(f"page loaded and drawn after {time.monotonic() - t0:.1f} s")
    try:
        yield page
    finally:
        context.close()


def _reset(page, viewer, frame, name, artifacts_dir):
    """Paused at ``frame``, nothing selected, every layer on; wait until the page shows
    it; return the canvas pixels (kept as ``viewer-NAME.png``)."""
    viewer.pause()
    viewer.select(None)
    for layer in ("skeleton", "bones", "muscles", "tendons"):
        viewer.set_layer_visible(layer, True)
    viewer.set_frame(frame)
    page.get_by_text(f"Frame {frame + 1} /").first.wait_for(timeout=10_000)
    time.sleep(1.0)  # let the renderer draw the new state (a few frames a second here)
    return _wait(lambda: (lambda p: p if _red(p) > 200 and _yellow(p) == 0 else None)(
        _canvas_pixels(page, artifacts_dir / f"viewer-{name}.png")),
        what="the reset picture")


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
    _reset(page, viewer, 0, "before-play", artifacts_dir)
    assert _frame_readout(page) == 1
    before = _canvas_pixels(page)
    page.get_by_role("button", name="Play").click()
    _wait(lambda: _frame_readout(page) > 5, what="the frame readout to advance")
    assert viewer.playing
    page.get_by_role("button", name="Pause").click()
    _wait(lambda: not viewer.playing, what="pause")
    shown = _frame_readout(page)
    assert shown == viewer.frame + 1 > 5
    time.sleep(0.5)
    assert _frame_readout(page) == shown  # paused: it stays
    # the arms moved: the picture differs from frame 1
    after = _canvas_pixels(page, artifacts_dir / "viewer-after-play.png")
    assert np.abs(after - before).sum(axis=-1).astype(bool).mean() > 0.002


def test_select_from_list_shows_plot_and_highlight(live_page, viewer, artifacts_dir):
    page = live_page
    px0 = _reset(page, viewer, 30, "before-select", artifacts_dir)
    assert _yellow(px0) == 0
    # the dropdown is a Mantine select (an input opening a list of options)
    # (the muscle list comes first; the "Colour" choice is further down)
    select = page.locator("input.mantine-Select-input:visible").first
    assert select.input_value() == "(none)"
    select.click()
    page.get_by_role("option", name="right biceps_long").click()
    _wait(lambda: viewer.selected == ("right", "biceps_long"), what="the selection")
    page.get_by_text("Selected: right biceps_long").wait_for(timeout=10_000)
    plot = page.locator(".uplot")
    plot.first.wait_for(state="visible", timeout=10_000)
    assert plot.first.bounding_box()["height"] > 50
    for series in ("length (cm)", "strain", "activation"):
        assert page.locator(".uplot .u-legend").first.get_by_text(series).count() >= 1
    page.screenshot(path=str(artifacts_dir / "viewer-selected-list-page.png"))
    px = _wait(lambda: (lambda p: p if _yellow(p) > 200 else None)(_canvas_pixels(page)),
               what="the highlight")
    _canvas_pixels(page, artifacts_dir / "viewer-selected-list.png")
    assert _yellow(px) > 200


def test_click_on_a_muscle_selects_it(live_page, viewer, artifacts_dir):
    page = live_page
    _reset(page, viewer, 0, "before-click", artifacts_dir)
    client = _client(viewer)
    key = ("left", "biceps_long")
    uv = viewer.screen_positions(key, client.camera)[0]
    box = page.locator("canvas").first.bounding_box()
    x, y = box["x"] + uv[0] * box["width"], box["y"] + uv[1] * box["height"]
    assert 0 < uv[0] < 1 and 0 < uv[1] < 1
    page.mouse.click(x, y)
    _wait(lambda: viewer.selected == key, what=f"a click at ({x:.0f}, {y:.0f}) to select {key}")
    page.get_by_text("Selected: left biceps_long").wait_for(timeout=10_000)
    page.locator(".uplot").first.wait_for(state="visible", timeout=10_000)
    px = _wait(lambda: (lambda p: p if _yellow(p) > 200 else None)(_canvas_pixels(page)),
               what="the highlight")
    page.screenshot(path=str(artifacts_dir / "viewer-selected-click-page.png"))
    # the highlight is where we clicked
    ys, xs = np.nonzero((px[..., 0] > 150) & (px[..., 1] > 110) & (px[..., 2] < 90))
    cx, cy = uv[0] * px.shape[1], uv[1] * px.shape[0]
    assert np.min(np.hypot(xs - cx, ys - cy)) < 10


def test_toggling_muscles_off_changes_the_picture(live_page, viewer, artifacts_dir):
    page = live_page
    on = _reset(page, viewer, 0, "muscles-on", artifacts_dir)
    assert _red(on) > 1000
    page.get_by_role("checkbox", name="Muscles").click()
    _wait(lambda: not viewer._layer_boxes["muscles"].value, what="the muscles checkbox")
    off = _wait(lambda: (lambda p: p if _red(p) < 50 else None)(_canvas_pixels(page)),
                what="the muscles to disappear")
    _canvas_pixels(page, artifacts_dir / "viewer-muscles-off.png")
    assert _red(off) < 50
    assert np.abs(off - on).sum(axis=-1).astype(bool).mean() > 0.005
    page.get_by_role("checkbox", name="Muscles").click()
    _wait(lambda: (lambda p: p if _red(p) > 1000 else None)(_canvas_pixels(page)),
          what="the muscles to come back")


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
        name = artifacts_dir / f"viewer-camera-{preset}.png"
        previous = _wait(lambda prev=previous, name=name: (lambda p: p if np.abs(
            p - prev).sum(axis=-1).astype(bool).mean() > 0.01 else None)(
            _canvas_pixels(page, name)), what=f"the {preset} view to be drawn")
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


def test_sample_take_click_on_a_real_muscle(browser, sample_viewer, artifacts_dir):
    """The real pipeline's scene: drawn, and a click on the muscle nearest the camera
    (its centre projected with the page's own camera) selects it and plots it."""
    v = sample_viewer
    context = browser.new_context(viewport={"width": 1280, "height": 720})
    page = context.new_page()
    try:
        page.goto(v.url)
        page.get_by_text("Frame 1 /").first.wait_for(timeout=20_000)
        px = _wait(lambda: (lambda p: p if _red(p) > 500 else None)(_canvas_pixels(page)),
                   timeout_s=60.0, what="the sample's muscles to be drawn")
        _canvas_pixels(page, artifacts_dir / "viewer-sample.png")
        assert len(np.unique(px.reshape(-1, 3), axis=0)) > 200
        client = _client(v)
        time.sleep(1.0)  # the front preset for a new page has been applied
        cam_pos = np.asarray(client.camera.position)
        best = None
        for key in v.curves:
            uv = v.screen_positions(key, client.camera)
            centres = [p.translation[0] for p in v.scene.layer("muscles")
                       if (p.side, p.muscle) == key]
            for (u, w), c in zip(uv, centres, strict=True):
                inside = 0.05 < u < PANEL_LEFT - 0.05 and 0.05 < w < 0.95
                dist = float(np.linalg.norm(c - cam_pos))
                if inside and (best is None or dist < best[0]):
                    best = (dist, key, u, w)
        assert best is not None, "no muscle in view"
        _, key, u, w = best
        box = page.locator("canvas").first.bounding_box()
        page.mouse.click(box["x"] + u * box["width"], box["y"] + w * box["height"])
        _wait(lambda: v.selected is not None, what=f"a click on {key} to select a muscle")
        assert v.selected == key
        page.get_by_text(f"Selected: {key[0]} {key[1]}").wait_for(timeout=10_000)
        page.locator(".uplot").first.wait_for(state="visible", timeout=10_000)
        time.sleep(1.0)
        page.screenshot(path=str(artifacts_dir / "viewer-sample-selected-page.png"))
    finally:
        context.close()


def test_colour_by_strain_recolours_the_muscles(live_page, viewer, artifacts_dir):
    page = live_page
    on = _reset(page, viewer, 30, "colour-tissue", artifacts_dir)
    colour = page.locator("input.mantine-Select-input:visible").nth(1)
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

    px = _wait(lambda: (lambda p: p if blue(p) > blue(on) + 1000 else None)(
        _canvas_pixels(page, artifacts_dir / "viewer-colour-strain.png")),
        what="the shortened biceps in blue")
    assert _red(px) < _red(on)  # the biceps are no longer muscle-red
    colour.click()
    page.get_by_role("option", name="tissue", exact=True).click()
    _wait(lambda: viewer._colour_by.value == "tissue", what="colour by tissue")
