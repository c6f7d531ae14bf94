"""The browser itself works: WebGL on Chromium's software renderer draws pixels."""

from __future__ import annotations

HTML = """<canvas id=c width=64 height=64></canvas><script>
const gl = document.getElementById('c').getContext('webgl');
window.hasGL = !!gl;
if (gl) { gl.clearColor(1, 0, 0, 1); gl.clear(gl.COLOR_BUFFER_BIT);
  const px = new Uint8Array(4); gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
  window.px = Array.from(px); }
</script>"""


def test_webgl_clears_to_red(page):
    page.set_content(HTML)
    assert page.evaluate("window.hasGL") is True
    assert page.evaluate("window.px") == [255, 0, 0, 255]
