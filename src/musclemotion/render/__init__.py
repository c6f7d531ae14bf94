"""Pictures of the layered body, headless.

* :mod:`.video`: :func:`~.video.render_video` (H.264 MP4), :func:`~.video.render_still`
  (PNG), :func:`~.video.render_image`, :class:`~.video.RenderOptions`,
  :class:`~.video.SceneFrames` (a :class:`~musclemotion.geometry.scene.Scene` as
  per-frame renderer inputs), :class:`~.video.VideoWriter`.
* :mod:`.gl`: the moderngl/EGL offscreen renderer (:class:`~.gl.GLRenderer`,
  :func:`~.gl.open_context`), instanced per mesh.
* :mod:`.camera`: camera presets that follow the subject smoothly, all frames at once.
* :mod:`.colours`: tissue colours and the activation/strain colour maps.
* :mod:`.overlay`: caption (take, time, frame) and legend drawn into frames.
* :mod:`.synthetic`: a small hand-built arm-curl scene for tests and benchmarks.
* :mod:`.plot`: matplotlib figures of muscle lengths, strain and activation.

Nothing here imports moderngl, imageio or Pillow at import time.
"""
