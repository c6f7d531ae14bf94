"""The interactive browser viewer: a viser server showing a
:class:`~musclemotion.geometry.scene.Scene` animated, with a timeline, layer toggles,
muscle selection (click or list) with a length/strain/activation plot, and camera presets.

Every part is drawn through an instanced ("batched") mesh per group of parts sharing a
mesh (:func:`~musclemotion.view.model.group_parts`); a frame change sends, per visible
group, its instance positions, rotations and (if they change) per-axis scales, all
precomputed for every frame when the viewer starts.

viser is imported inside :class:`Viewer` only (``pip install musclemotion[view]``).
"""

from __future__ import annotations

import contextlib
import errno
import socket
import threading
import time
from collections.abc import Mapping

import numpy as np

from ..errors import MusclemotionError
from ..geometry.scene import LAYERS, Scene
from ..muscles.table import REGIONS
from .model import (
    CAMERA_PRESETS,
    COLOUR_BY,
    HIGHLIGHT_COLOUR,
    STRAIN_FULL_SCALE,
    MuscleCurve,
    MuscleKey,
    PartGroup,
    camera_preset,
    curves_from_scene,
    group_parts,
    plot_indices,
    value_colours,
)

#: how often the playback thread advances the picture, per second
PLAYBACK_HZ = 30.0
#: how often the plot's time cursor follows playback, per second
CURSOR_HZ = 8.0
NO_MUSCLE = "(none)"
SIDES = ("left", "right")


def check_port_free(host: str, port: int) -> None:
    """Raise :class:`MusclemotionError` if ``host:port`` cannot be bound (in use, or the
    address is not this machine's).  Port 0 (any free port) always passes."""
    if port == 0:
        return
    if not 0 < port < 65536:
        raise MusclemotionError(f"port {port} is out of range (1-65535)")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise MusclemotionError(f"cannot resolve host {host!r}: {exc.strerror}") from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        # asyncio's server sets SO_REUSEADDR too, so a port in TIME_WAIT counts as free.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise MusclemotionError(f"port {port} on {host} is already in use; "
                                        "choose another with --port") from None
            raise MusclemotionError(f"cannot listen on {host}:{port}: "
                                    f"{exc.strerror or exc}") from None


class Viewer:
    """A running viewer of ``scene`` at :attr:`url` (start: the constructor; end:
    :meth:`stop`, or use it as a context manager).

    Args:
        scene: what to show (metres, Y up).
        curves: per ``(side, muscle)`` the plot curves
            (:func:`~musclemotion.view.model.muscle_curves` of the muscle states); default:
            strain and activation from the parts' values, no length.
        host: address to listen on; ``127.0.0.1`` (this machine only) unless told otherwise.
        port: TCP port; 0 picks a free one.  A port in use raises
            :class:`MusclemotionError` (viser itself would silently take the next one).
        title: shown at the top of the control panel (default: ``scene.title``).
        verbose: let viser print its banner.
        material: three.js shading of the parts, ``"standard"`` (physically based) or
            ``"toon3"``/``"toon5"`` (banded; compiles much faster on software WebGL).
        visible_layers: the layers shown at start (the others can be switched on).
    """

    def __init__(self, scene: Scene, *, curves: Mapping[MuscleKey, MuscleCurve] | None = None,
                 host: str = "127.0.0.1", port: int = 8080, title: str | None = None,
                 verbose: bool = False, material: str = "standard",
                 visible_layers: tuple[str, ...] = LAYERS) -> None:
        if scene.n_frames < 1:
            raise MusclemotionError("the scene has no frames to show")
        if material not in ("standard", "toon3", "toon5"):
            raise MusclemotionError(f"unknown material {material!r}")
        check_port_free(host, port)
        import viser

        self.scene = scene
        self._initially_visible = tuple(visible_layers)
        self.groups: list[PartGroup] = group_parts(scene)
        self.curves: dict[MuscleKey, MuscleCurve] = dict(
            curves if curves is not None else curves_from_scene(scene))
        self._lock = threading.RLock()
        self._frame = 0
        self._playing = False
        self._time_s = float(scene.times_s[0])
        self._selected: MuscleKey | None = None
        self._last_cursor = 0.0
        self._stop = threading.Event()
        self._plot_idx = plot_indices(scene.n_frames)
        self._material = material

        label = title if title is not None else (scene.title or "musclemotion")
        self._verbose = verbose
        with self._quiet():
            self.server = viser.ViserServer(host=host, port=port, label=label,
                                            verbose=verbose)
        try:
            if port != 0 and self.server.get_port() != port:
                raise MusclemotionError(f"port {port} on {host} is already in use; "
                                        "choose another with --port")
            self._build()
        except BaseException:
            with self._quiet():
                self.server.stop()
            raise
        self._thread = threading.Thread(target=self._run, name="musclemotion-view-playback",
                                        daemon=True)
        self._thread.start()

    # ----------------------------------------------------------------- public API

    @property
    def host(self) -> str:
        """The address the server listens on."""
        return self.server.get_host()

    @property
    def port(self) -> int:
        """The TCP port the server listens on."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        """``http://HOST:PORT/`` (``localhost`` for the wildcard addresses)."""
        host = self.host
        if host in ("0.0.0.0", "::", ""):
            host = "localhost"
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}/"

    @property
    def frame(self) -> int:
        """The frame index shown (0-based)."""
        return self._frame

    @property
    def playing(self) -> bool:
        """Whether playback runs."""
        return self._playing

    @property
    def selected(self) -> MuscleKey | None:
        """The selected ``(side, muscle)``, or ``None``."""
        return self._selected

    def set_frame(self, frame: int) -> None:
        """Show frame index ``frame`` (clamped to the take)."""
        with self._lock:
            frame = int(np.clip(frame, 0, self.scene.n_frames - 1))
            self._time_s = float(self.scene.times_s[frame])
            self._show(frame, cursor=True)

    def play(self) -> None:
        """Start playback from the current frame (from the start if at the end)."""
        with self._lock:
            if self._frame >= self.scene.n_frames - 1:
                self.set_frame(0)
            self._playing = True
            self._play_button.label = "Pause"
            self._play_button.icon = self._icons.PLAYER_PAUSE

    def pause(self) -> None:
        """Stop playback at the current frame."""
        with self._lock:
            self._playing = False
            self._play_button.label = "Play"
            self._play_button.icon = self._icons.PLAYER_PLAY
            self._update_cursor()

    def select(self, key: MuscleKey | None) -> None:
        """Select muscle ``(side, muscle)`` (``None``: clear): highlight it and plot it."""
        with self._lock:
            if key is not None and key not in self.curves and not self._has_muscle(key):
                raise MusclemotionError(f"no muscle {key[0]} {key[1]} in this scene")
            self._selected = key
            self._send_colours(self._frame)
            label = NO_MUSCLE if key is None else self._label(key)
            if self._muscle_dropdown.value != label:
                self._muscle_dropdown.value = label
            self._update_plot()

    def set_region_visible(self, region: str, visible: bool) -> None:
        """Show or hide the muscles and tendons of a body region (``"arms"``, ``"legs"``,
        ``"trunk"``)."""
        with self._lock:
            if region not in self._region_boxes:
                raise MusclemotionError(f"unknown region {region!r}; choose from "
                                        f"{', '.join(self._region_boxes)}")
            self._region_boxes[region].value = bool(visible)
            self._update_visibility()

    def set_layer_visible(self, layer: str, visible: bool) -> None:
        """Show or hide a layer (one of :data:`~musclemotion.geometry.scene.LAYERS`)."""
        with self._lock:
            self._layer_boxes[layer].value = bool(visible)
            self._update_visibility()

    def screen_positions(self, key: MuscleKey, client_camera: object) -> np.ndarray:
        """``[N, 2]`` normalised screen positions (0..1, top left origin) of the centres
        of muscle ``key``'s parts at the current frame, seen by a viser ``CameraHandle``
        (for tests and scripts that click on a muscle)."""
        from .model import project_points
        pts = np.array([p.translation[self._frame] for p in self.scene.layer("muscles")
                        if (p.side, p.muscle) == key])
        cam = client_camera
        return project_points(pts, np.asarray(cam.position), np.asarray(cam.wxyz),  # type: ignore[attr-defined]
                              float(cam.fov), float(cam.aspect))  # type: ignore[attr-defined]

    def wait(self) -> None:
        """Block until interrupted (Ctrl-C), then stop."""
        try:
            while not self._stop.wait(1.0):
                pass
        finally:
            self.stop()

    def stop(self) -> None:
        """Stop playback and the server; frees the port.  Safe to call twice."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        with self._quiet():
            self.server.stop()

    def _quiet(self) -> contextlib.AbstractContextManager[object]:
        """Silence viser's banners (it prints them whatever ``verbose`` says)."""
        if self._verbose:
            return contextlib.nullcontext()
        import io
        return contextlib.redirect_stdout(io.StringIO())

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ----------------------------------------------------------------- building

    def _has_muscle(self, key: MuscleKey) -> bool:
        return any((p.side, p.muscle) == key for p in self.scene.layer("muscles", "tendons"))

    @staticmethod
    def _label(key: MuscleKey) -> str:
        return f"{key[0]} {key[1]}".strip()

    def _build(self) -> None:
        import viser

        self._icons = viser.Icon
        srv = self.server
        sc = self.scene
        srv.scene.set_up_direction("+y")
        srv.scene.add_light_hemisphere("/light/sky", sky_color=(255, 255, 255),
                                       ground_color=(90, 80, 70), intensity=1.0)
        srv.scene.add_light_directional("/light/key", color=(255, 255, 255), intensity=1.5,
                                        position=(1.0, 3.0, 2.0))
        floor = float(np.min(sc.joint_positions[..., 1])) if sc.joint_positions.size else 0.0
        centre0 = sc.joint_positions[0].mean(axis=0) if sc.joint_positions.size else np.zeros(3)
        srv.scene.add_grid("/floor", width=6.0, height=6.0, plane="xz", cell_size=0.25,
                           section_size=1.0, position=(float(centre0[0]), floor,
                                                       float(centre0[2])),
                           shadow_opacity=0.0)

        self._handles = []
        for g in self.groups:
            h = srv.scene.add_batched_meshes_simple(
                g.name, vertices=g.mesh.vertices, faces=g.mesh.faces,
                batched_wxyzs=g.wxyzs[0], batched_positions=g.positions[0],
                batched_scales=g.scales[0], batched_colors=g.colours, lod="off",
                material=self._material,
                cast_shadow=False, receive_shadow=False)
            if any(k is not None for k in g.muscle_keys()):
                h.on_click(self._make_click_handler(g))
            self._handles.append(h)
        # stick figure from the joints when the scene has no skeleton parts
        self._lines = None
        if not sc.layer("skeleton") and len(sc.joint_names) > 1:
            self._line_joints = np.arange(1, len(sc.joint_names))
            self._lines = srv.scene.add_line_segments(
                "/body/skeleton/lines", points=self._line_points(0),
                colors=(40, 60, 120), line_width=3.0)

        gui = srv.gui
        f = sc.n_frames
        with gui.add_folder("Timeline"):
            self._play_button = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self._play_button.on_click(self._on_play_click)
            self._slider = gui.add_slider("Frame", min=0, max=max(f - 1, 1), step=1,
                                          initial_value=0, disabled=f < 2)
            self._slider.on_update(self._on_slider)
            self._speed = gui.add_slider("Speed", min=0.1, max=4.0, step=0.1,
                                         initial_value=1.0)
            self._loop = gui.add_checkbox("Loop", initial_value=True)
            self._readout = gui.add_markdown(self._readout_text(0))
        with gui.add_folder("Muscle"):
            options = [NO_MUSCLE] + [self._label(k) for k in self.curves]
            self._muscle_dropdown = gui.add_dropdown(
                "Muscle", options=options, initial_value=NO_MUSCLE,
                hint="or click a muscle in the picture")
            self._muscle_dropdown.on_update(self._on_dropdown)
            self._muscle_info = gui.add_markdown("Click a muscle or pick it from the list.")
            t = sc.times_s[self._plot_idx]
            zeros = np.zeros_like(t)
            self._plot = gui.add_uplot(
                data=(t, zeros, zeros, zeros, zeros), series=self._plot_series(),
                scales={"x": {"time": False}, "cm": {"auto": True},
                        "ratio": {"auto": True}, "cursor": {"auto": False, "range": [0, 1]}},
                axes=({"label": "time (s)"}, {"scale": "cm", "label": "length (cm)"},
                      {"scale": "ratio", "side": 1, "label": "strain, activation",
                       "size": 44,
                       "grid": {"show": False}}),
                title="", aspect=1.4, visible=False)
        with gui.add_folder("Layers"):
            self._layer_boxes = {}
            for layer in LAYERS:
                present = bool(sc.layer(layer)) or (layer == "skeleton" and self._lines)
                box = gui.add_checkbox(layer.capitalize(),
                                       initial_value=layer in self._initially_visible,
                                       disabled=not present,
                                       hint=None if present else "not in this scene")
                box.on_update(lambda _e: self._update_visibility())
                self._layer_boxes[layer] = box
            self._colour_by = gui.add_dropdown(
                "Colour", options=list(COLOUR_BY), initial_value="tissue",
                hint="muscles by tissue, activation (0-1: pale to deep red) or strain "
                     f"(blue shortened, red stretched, full at ±{STRAIN_FULL_SCALE:g})")
            self._colour_by.on_update(lambda _e: self._send_colours(self._frame))
            self._side_boxes = {}
            for side in SIDES:
                box = gui.add_checkbox(f"{side.capitalize()} arm", initial_value=True,
                                       hint=f"the {side} side's muscles, tendons and bones")
                box.on_update(lambda _e: self._update_visibility())
                self._side_boxes[side] = box
            self._region_boxes = {}
            present = {g.region for g in self.groups if g.region}
            for region in REGIONS:
                box = gui.add_checkbox(f"{region.capitalize()} muscles", initial_value=True,
                                       disabled=region not in present,
                                       hint=f"the muscles and tendons of the {region}"
                                       if region in present else "not in this scene")
                box.on_update(lambda _e: self._update_visibility())
                self._region_boxes[region] = box
        with gui.add_folder("Camera"):
            self._camera_buttons = gui.add_button_group("View", options=list(CAMERA_PRESETS))
            self._camera_buttons.on_click(self._on_camera)
            self._follow = gui.add_checkbox(
                "Follow", initial_value=True,
                hint="move the camera with the body (horizontally) as the take plays")
            gui.add_markdown("Drag to orbit, scroll to zoom, right-drag to pan.")
        pos, look = camera_preset(sc, 0, "front")
        srv.initial_camera.position = tuple(pos)
        srv.initial_camera.look_at = tuple(look)
        srv.initial_camera.up = (0.0, 1.0, 0.0)
        srv.initial_camera.fov = np.deg2rad(45.0)
        root = sc.joint_positions[:, 0].copy() if sc.joint_positions.size else \
            np.zeros((sc.n_frames, 3))
        root[:, 1] = 0.0
        self._root_xz = root
        srv.on_client_connect(self._on_connect)
        self._update_visibility()

    @staticmethod
    def _plot_series() -> tuple[dict, ...]:
        return ({"label": "time (s)"},
                {"label": "length (cm)", "stroke": "#c0392b", "width": 2, "scale": "cm"},
                {"label": "strain", "stroke": "#2471a3", "width": 2, "scale": "ratio"},
                {"label": "activation", "stroke": "#1e8449", "width": 2, "scale": "ratio"},
                {"label": "now", "stroke": "#444444", "width": 1, "scale": "cursor",
                 "points": {"show": False}})

    def _line_points(self, frame: int) -> np.ndarray:
        j = self._line_joints
        return np.stack([self.scene.joint_starts[frame, j], self.scene.joint_positions[frame, j]],
                        axis=1).astype(np.float32)

    def _readout_text(self, frame: int) -> str:
        sc = self.scene
        t = float(sc.times_s[frame] - sc.times_s[0])
        dur = float(sc.times_s[-1] - sc.times_s[0])
        return (f"**Frame {frame + 1} / {sc.n_frames}** (mocap frame "
                f"{float(sc.frame_numbers[frame]):g})  \n**Time {t:.3f} s** / {dur:.3f} s")

    # ----------------------------------------------------------------- updating

    def _group_visible(self, g: PartGroup) -> bool:
        if not self._layer_boxes[g.layer].value:
            return False
        if g.region in self._region_boxes and not self._region_boxes[g.region].value:
            return False
        return not (g.side in self._side_boxes and not self._side_boxes[g.side].value)

    def _update_visibility(self) -> None:
        with self._lock, self.server.atomic():
            for g, h in zip(self.groups, self._handles, strict=True):
                vis = self._group_visible(g)
                if vis and not h.visible:
                    self._send_group(g, h, self._frame)
                h.visible = vis
            if self._lines is not None:
                self._lines.visible = bool(self._layer_boxes["skeleton"].value)

    @staticmethod
    def _send_group(g: PartGroup, h: object, frame: int) -> None:
        h.batched_positions = g.positions[frame]  # type: ignore[attr-defined]
        h.batched_wxyzs = g.wxyzs[frame]  # type: ignore[attr-defined]
        if g.animated_scale:
            h.batched_scales = g.scales[frame]  # type: ignore[attr-defined]

    def _show(self, frame: int, cursor: bool) -> None:
        """Send frame ``frame`` to the clients (caller holds the lock)."""
        if frame != self._frame:
            if self._follow.value:
                self._follow_body(self._root_xz[frame] - self._root_xz[self._frame])
            with self.server.atomic():
                for g, h in zip(self.groups, self._handles, strict=True):
                    if h.visible:
                        self._send_group(g, h, frame)
                if self._lines is not None and self._lines.visible:
                    self._lines.points = self._line_points(frame)
            if self._colour_by.value != "tissue":
                self._send_colours(frame, animated_only=True)
        self._frame = frame
        if self._slider.value != frame:
            self._slider.value = frame
        self._readout.content = self._readout_text(frame)
        now = time.monotonic()
        if cursor or now - self._last_cursor >= 1.0 / CURSOR_HZ:
            self._update_cursor()

    def _colours(self, g: PartGroup, frame: int) -> np.ndarray:
        """Instance colours of group ``g`` at ``frame``: tissue, or the chosen value's
        colour map for parts that carry it, and the highlight on the selected muscle."""
        by = self._colour_by.value
        colours = g.colours.copy()
        if by in g.values and g.layer == "muscles":  # (tendons keep their colour)
            vals = g.values[by][frame]
            has = np.isfinite(vals)
            colours[has] = value_colours(vals[has], by)
        if self._selected is not None:
            colours[[k == self._selected for k in g.muscle_keys()]] = HIGHLIGHT_COLOUR
        return colours

    def _send_colours(self, frame: int, *, animated_only: bool = False) -> None:
        """Send the colours of the groups with muscles (only those whose colour follows
        the frame, if ``animated_only``)."""
        by = self._colour_by.value
        with self.server.atomic():
            for g, h in zip(self.groups, self._handles, strict=True):
                if not any(k is not None for k in g.muscle_keys()):
                    continue
                if animated_only and (by not in g.values or g.layer != "muscles"):
                    continue
                h.batched_colors = self._colours(g, frame)

    def _follow_body(self, delta: np.ndarray) -> None:
        """Move every client's camera (and its look-at point) by ``delta`` metres."""
        if not np.any(np.abs(delta) > 1e-9):
            return
        for client in self.server.get_clients().values():
            cam = client.camera
            if cam._state.update_timestamp == 0.0:  # its camera is not known yet
                continue
            with contextlib.suppress(Exception):  # a client leaving meanwhile
                cam.position = np.asarray(cam.position) + delta

    def _set_camera(self, client: object, preset: str) -> None:
        pos, look = camera_preset(self.scene, self._frame, preset)
        cam = client.camera  # type: ignore[attr-defined]
        with client.atomic():  # type: ignore[attr-defined]
            cam.up_direction = (0.0, 1.0, 0.0)
            cam.position = tuple(pos)
            cam.look_at = tuple(look)

    def _on_connect(self, client: object) -> None:
        """A new page: look at the body where it is now (front preset), once its camera
        state has arrived."""
        end = time.monotonic() + 10.0
        while client.camera._state.update_timestamp == 0.0:  # type: ignore[attr-defined]
            if time.monotonic() > end or self._stop.is_set():
                return
            time.sleep(0.05)
        with contextlib.suppress(Exception):
            self._set_camera(client, "front")

    def _plot_data(self) -> tuple[np.ndarray, ...]:
        sc = self.scene
        idx = self._plot_idx
        c = self.curves.get(self._selected) if self._selected else None
        t = sc.times_s[idx] - sc.times_s[0]
        if c is None:
            nan = np.full(len(idx), np.nan)
            length, strain, act = nan, nan, nan
        else:
            length, strain, act = c.length_m[idx] * 100.0, c.strain[idx], c.activation[idx]
        # the time cursor: a vertical segment drawn through two samples at the current time
        tc = float(sc.times_s[self._frame] - sc.times_s[0])
        j = int(np.searchsorted(t, tc))
        ins = [tc, tc]
        t2 = np.insert(t, j, ins)

        def at(y: np.ndarray) -> np.ndarray:
            finite = np.isfinite(y)
            v = np.interp(tc, t[finite], y[finite]) if finite.any() else np.nan
            return np.insert(y, j, [v, v])
        cur = np.full(len(t2), np.nan)
        cur[j], cur[j + 1] = 0.0, 1.0
        return (t2, at(length), at(strain), at(act), cur)

    def _update_cursor(self) -> None:
        self._last_cursor = time.monotonic()
        if self._selected is not None:
            self._plot.data = self._plot_data()

    def _update_plot(self) -> None:
        key = self._selected
        if key is None:
            self._plot.visible = False
            self._muscle_info.content = "Click a muscle or pick it from the list."
            return
        c = self.curves.get(key)
        if c is None:
            self._muscle_info.content = f"**{self._label(key)}**: no curves for this muscle."
            self._plot.visible = False
            return
        seg = f" (mean of {c.segments} segments)" if c.segments > 1 else ""
        rng = (f"length {np.nanmin(c.length_m) * 100:.1f}-{np.nanmax(c.length_m) * 100:.1f} cm"
               if np.isfinite(c.length_m).any() else "length unknown")
        self._muscle_info.content = f"**Selected: {c.label}**{seg}  \n{rng}"
        self._plot.title = c.label
        self._plot.data = self._plot_data()
        self._plot.visible = True
        self._last_cursor = time.monotonic()

    # ----------------------------------------------------------------- callbacks

    def _on_play_click(self, _event: object) -> None:
        if self._playing:
            self.pause()
        else:
            self.play()

    def _on_slider(self, event: object) -> None:
        if getattr(event, "client", None) is None:  # set by the server itself
            return
        with self._lock:
            self.set_frame(int(self._slider.value))

    def _on_dropdown(self, event: object) -> None:
        if getattr(event, "client", None) is None:
            return
        value = self._muscle_dropdown.value
        key = None
        for k in self.curves:
            if self._label(k) == value:
                key = k
        self.select(key)

    def _make_click_handler(self, g: PartGroup):  # noqa: ANN202
        keys = g.muscle_keys()

        def on_click(event: object) -> None:
            i = getattr(event, "instance_index", None)
            if i is None or not 0 <= i < len(keys) or keys[i] is None:
                return
            self.select(keys[i])
        return on_click

    def _on_camera(self, event: object) -> None:
        client = getattr(event, "client", None)
        if client is None:
            return
        self._set_camera(client, self._camera_buttons.value)

    def _run(self) -> None:
        """Playback: advance the time by the wall clock times the speed."""
        sc = self.scene
        times = sc.times_s - sc.times_s[0]
        dt_frame = 1.0 / sc.fps if sc.fps > 0 else (float(times[-1]) / max(len(times) - 1, 1))
        end = float(times[-1]) + dt_frame
        last = time.monotonic()
        while not self._stop.wait(1.0 / PLAYBACK_HZ):
            now = time.monotonic()
            dt, last = now - last, now
            if not self._playing:
                continue
            with self._lock:
                if not self._playing:
                    continue
                t = self._time_s - float(sc.times_s[0])
                t += dt * float(self._speed.value)
                finished = False
                if t >= end:
                    if self._loop.value and len(times) > 1:
                        t = t % end
                    else:
                        t = float(times[-1])
                        finished = True
                frame = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0,
                                    len(times) - 1))
                self._time_s = t + float(sc.times_s[0])
                try:
                    self._show(frame, cursor=finished)
                except Exception:  # keep playing; say what went wrong
                    import traceback
                    traceback.print_exc()
                if finished:  # (after the last frame is shown: "not playing" = settled)
                    self.pause()
