"""Videos and stills of a :class:`~musclemotion.geometry.scene.Scene`.

:class:`SceneFrames` turns a scene into per-frame renderer inputs (all frames' instance
data packed at once, grouped by mesh so each mesh is one instanced draw call);
:func:`render_video` draws every frame and encodes it with ffmpeg (imageio-ffmpeg's
libx264, yuv420p, ``+faststart``: plays in browsers) in a separate process fed through a
pipe and ffmpeg's bounded input queue, so rendering and encoding overlap (see
:class:`VideoWriter`); :func:`render_still` writes one PNG.
Outputs go through :func:`musclemotion.atomic.atomic_path` (temp file, renamed when
complete).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from ..atomic import atomic_path
from ..errors import MusclemotionError
from ..geometry.scene import LAYERS, Mesh, Part, Scene
from .camera import camera_path, look_at, perspective
from .colours import (
    TISSUE_COLOURS,
    TISSUE_SPECULAR,
    correction_range_mm,
    part_colours,
    strain_range,
)
from .gl import FrameInput, GLRenderer, SkinInput, pack_instances
from .overlay import Overlay

#: radius of the soft shadow blob under each joint, metres
SHADOW_RADIUS_M = 0.07
#: side of the square tiles FXAA is run over (where the body is), pixels
AA_TILE_PX = 16
#: how much lower ffmpeg's scheduling priority is than the renderer's (``nice -n``)
ENCODER_NICENESS = 19


@dataclass(frozen=True)
class RenderOptions:
    """How to draw: image size (pixels), camera preset (:data:`~.camera.CAMERAS`), layers,
    colouring (:data:`~.colours.COLOR_BY`), caption overlay, anti-aliasing
    (:data:`~.gl.AA_MODES`), vertical field of view (degrees)."""

    width: int = 1280
    height: int = 720
    camera: str = "follow"
    layers: tuple[str, ...] = LAYERS
    color_by: str = "anatomy"
    overlay: bool = True
    aa: str = "fxaa"
    fov_y_deg: float = 30.0
    #: added to ``scene.times_s`` in the caption (seconds of the take before frame 0)
    time_offset_s: float = 0.0
    #: mesh detail: "full", "low" (the shared unit sphere drawn with fewer triangles, big
    #: bone meshes simplified: triangles are what a CPU rasteriser pays for) or "auto"
    #: (low except arm close-ups)
    detail: str = "auto"
    #: the skin's opacity in (0, 1]: 1 opaque (the parts it encloses are then not drawn),
    #: less see-through over the muscles
    skin_opacity: float = 1.0


class SceneFrames:
    """Per-frame :class:`~musclemotion.render.gl.FrameInput` for a scene.

    Attributes:
        parts: the drawn parts (those on ``options.layers``; none under an opaque skin).
        meshes: the distinct meshes (by identity), in first-use order.
        packed: per mesh, ``[F, N_g, 19]`` float32 instance data for all frames.
        camera: the :class:`~musclemotion.render.camera.CameraPath`.
        views: ``[F, 4, 4]`` view matrices; ``proj``: ``[4, 4]`` projection.
        casters: ``[F, J, 4]`` contact-shadow casters (joint positions, metres, and blob
            radius).
        aa_tiles: per frame, ``[K, 4]`` float32 pixel rectangles FXAA runs over.
        legend: ``None`` or (value name, low, high) of the colour scale.
        skin: the scene's skin when it is drawn (``"skin"`` in ``options.layers`` and
            the scene has one), else ``None``; ``skin_correction``: its ``[F, V]``
            float32 correction (mm) when colouring by it.
    """

    def __init__(self, scene: Scene, options: RenderOptions = RenderOptions()) -> None:
        self.scene, self.options = scene, options
        self.parts: tuple[Part, ...] = tuple(p for p in scene.parts if p.layer in options.layers)
        f = scene.n_frames
        if f == 0:
            raise MusclemotionError("nothing to render: the scene has no frames")
        if not 0.0 < options.skin_opacity <= 1.0:
            raise MusclemotionError(f"skin opacity must be in (0, 1], got "
                                    f"{options.skin_opacity:g}")
        self.skin = scene.skin if "skin" in options.layers else None
        #: the skin as drawn: the full mesh, or at low detail a vertex-clustered one
        self.skin_lod: SkinLod | None = None
        if self.skin is not None and (options.detail == "low" or (
                options.detail == "auto" and not options.camera.endswith("-arm"))):
            binding = scene.skin_binding
            bind_v = (binding.bind_vertices_m if binding is not None
                      else self.skin.vertices_m[0])
            self.skin_lod = SkinLod(np.asarray(bind_v), self.skin.faces, LOW_SKIN_CELL_M)
        if self.skin is not None and options.skin_opacity >= 1.0:
            # an opaque skin hides what it encloses (every part layer): not drawn at all,
            # which saves rasterising them (a CPU rasteriser pays for hidden triangles)
            self.parts = ()
        self.skin_correction: np.ndarray | None = None
        if self.skin is not None and self.skin.vertices_m.shape[0] != f:
            raise MusclemotionError("the scene's skin has a different number of frames")
        if options.color_by == "skin-correction" and self.skin is not None:
            self.skin_correction = np.ascontiguousarray(self.skin.correction_mm,
                                                        dtype=np.float32)
        half = None
        if options.color_by == "strain":
            half = strain_range(self.parts)
        colours = part_colours(self.parts, f, options.color_by, half)
        groups: dict[int, list[int]] = {}
        meshes: list[Mesh] = []
        for i, p in enumerate(self.parts):
            key = id(p.mesh)
            if key not in groups:
                groups[key] = []
                meshes.append(p.mesh)
            groups[key].append(i)
        if options.detail == "low" or (options.detail == "auto"
                                       and not options.camera.endswith("-arm")):
            meshes = [_coarser(m) for m in meshes]
        self.meshes = meshes
        self.packed: list[np.ndarray] = []
        for idx in groups.values():
            sel = [self.parts[i] for i in idx]
            self.packed.append(pack_instances(
                np.stack([p.rotation for p in sel], axis=1),
                np.stack([p.translation for p in sel], axis=1),
                np.stack([p.scale for p in sel], axis=1),
                colours[:, idx]))
        aspect = options.width / options.height
        self.camera = camera_path(scene, options.camera, aspect, options.fov_y_deg)
        self.views = look_at(self.camera.eye, self.camera.target)
        self.proj = perspective(options.fov_y_deg, aspect, self.camera.near, self.camera.far)
        casters = np.empty((f, scene.joint_positions.shape[1], 4), np.float32)
        casters[..., :3] = scene.joint_positions
        casters[..., 3] = SHADOW_RADIUS_M
        self.casters = casters
        self.aa_tiles = self._aa_tiles()
        self.legend: tuple[str, float, float] | None = None
        if options.color_by == "activation":
            self.legend = ("activation", 0.0, 1.0)
        elif options.color_by == "strain":
            self.legend = ("strain", -float(half), float(half))
        self.correction_half_mm = 1.0
        if self.skin_correction is not None:
            self.correction_half_mm = correction_range_mm(self.skin_correction)
            self.legend = ("skin-correction", -self.correction_half_mm,
                           self.correction_half_mm)

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return self.scene.n_frames

    def _aa_tiles(self, margin_m: float = 0.02, chunk: int = 64) -> list[np.ndarray]:
        """Per frame, ``[K, 4]`` float32 pixel rectangles (x0, y0, x1, y1; rows from the
        top) where FXAA runs: runs along a row of the :data:`AA_TILE_PX` square tiles that
        any part's box (the 8 corners of its local mesh box, moved and scaled per frame)
        or joint touches once projected, grown by ``margin_m`` metres and 2 pixels, or
        that the drawn skin covers (:meth:`_skin_rects`).  Vectorised over frames (in
        chunks of ``chunk`` frames to bound memory)."""
        s, o = self.scene, self.options
        n, tile = s.n_frames, AA_TILE_PX
        focal = 0.5 * o.height / np.tan(np.radians(o.fov_y_deg) / 2)
        bits = (np.arange(8)[:, None] >> np.arange(3)) & 1                  # [8, 3]
        boxes = {}
        for p in self.parts:                      # the corners of each mesh's local box
            if id(p.mesh) not in boxes:
                v = np.asarray(p.mesh.vertices, dtype=float)
                boxes[id(p.mesh)] = np.where(bits, v.max(axis=0), v.min(axis=0))
        corners = np.stack([boxes[id(p.mesh)] for p in self.parts]) if self.parts else None
        skin_groups = self._skin_groups()
        nx, ny = -(-o.width // tile), -(-o.height // tile)
        found = []                                      # (frame, row, first, end) of runs
        for f0 in range(0, n, chunk):
            sl = slice(f0, min(f0 + chunk, n))
            joints = np.concatenate([s.joint_positions[sl], s.joint_starts[sl]], axis=1)
            pts = [joints[:, :, None]]                                       # [f, J, 1, 3]
            if corners is not None:
                sc = np.stack([p.scale[sl] for p in self.parts], axis=1)     # [f, P, 3]
                rot = np.stack([p.rotation[sl] for p in self.parts], axis=1)
                t = np.stack([p.translation[sl] for p in self.parts], axis=1)
                w = (sc[:, :, None] * corners) @ np.swapaxes(rot, -1, -2)   # R (s * c)
                pts.append(w + t[:, :, None])                                # [f, P, 8, 3]
            v = self.views[sl]
            rects = []
            for q in pts:
                x, y, depth = self._project(q.reshape(q.shape[0], -1, 3), v, focal)
                x, y, depth = (a.reshape(q.shape[:-1]) for a in (x, y, depth))
                grow = (focal * margin_m / depth + 2.0).max(axis=-1)
                rects.append(np.stack([x.min(-1) - grow, y.min(-1) - grow,
                                       x.max(-1) + grow, y.max(-1) + grow], axis=-1))
            if skin_groups is not None:
                rects.append(self._skin_rects(sl, skin_groups, focal))
            r = np.concatenate(rects, axis=1)                                # [f, Q, 4]
            hit = covered_tiles(r, nx, ny, tile)                             # [f, ny, nx]
            pad = np.zeros((*hit.shape[:2], 1), bool)
            step = np.diff(np.concatenate([pad, hit, pad], axis=2).astype(np.int8), axis=2)
            ff, yy, x0 = np.nonzero(step == 1)
            x1 = np.nonzero(step == -1)[2]                   # same order: one end per start
            found.append((ff + f0, yy, x0, x1))
        ff, yy, x0, x1 = (np.concatenate(c) for c in zip(*found, strict=True))
        out = np.stack([x0 * tile, yy * tile, x1 * tile, (yy + 1) * tile], axis=1)
        out = np.minimum(out, [o.width, o.height, o.width, o.height]).astype(np.float32)
        return np.split(out, np.cumsum(np.bincount(ff, minlength=n))[:-1])

    def _project(self, points: np.ndarray, views: np.ndarray, focal: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel x, y (rows from the top) and depth (metres, at least the near plane) of
        ``points`` ``[f, N, 3]`` (world, metres) seen through ``views`` ``[f, 4, 4]``."""
        o = self.options
        p = np.asarray(points, dtype=float)
        v = np.asarray(views, dtype=float)[:, None]                         # [f, 1, 4, 4]
        cam = [p[..., 0] * v[..., k, 0] + p[..., 1] * v[..., k, 1] + p[..., 2] * v[..., k, 2]
               + v[..., k, 3] for k in range(3)]      # per component: no batched 3x3 matmul
        depth = np.maximum(-cam[2], self.camera.near)
        return (0.5 * o.width + focal * cam[0] / depth,
                0.5 * o.height - focal * cam[1] / depth, depth)

    def _skin_groups(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The drawn skin's vertices (its lighter level of detail where there is one) in
        groups, one per joint: a vertex goes to its heaviest joint's group (for a cluster,
        its first member's), and each group also takes every vertex of each triangle with
        a vertex in it, so that every triangle lies inside the screen box of some group's
        vertices.  Returns (vertex indices ``[M]`` sorted by group, each group's first
        position in them ``[G]``), or ``None`` without a drawn skin.  Without its binding
        (no weights) the skin is one group."""
        skin, b = self.skin, self.scene.skin_binding
        if skin is None:
            return None
        v = skin.vertices_m.shape[1]
        group = np.zeros(v, dtype=np.int64)
        if b is not None:
            heavy = np.asarray(b.joints)[np.arange(v), np.argmax(b.weights, axis=1)]
            group = np.asarray(b.joint_index)[heavy.astype(int)]          # scene joint [V]
        faces = np.asarray(skin.faces)
        if self.skin_lod is not None:
            m = self.skin_lod.mean.tocsr()
            group = group[m.indices[m.indptr[:-1]]]        # a cluster's first member's
            faces = self.skin_lod.faces
        faces = np.asarray(faces, dtype=np.int64)
        n = int(faces.max()) + 1 if faces.size else 1
        key = np.unique(np.tile(group[faces], (1, 3)).ravel() * n      # (group, vertex)
                        + np.repeat(faces, 3, axis=1).ravel())
        grp = key // n
        return key % n, np.concatenate([[0], np.nonzero(np.diff(grp))[0] + 1])

    def _skin_rects(self, sl: slice, groups: tuple[np.ndarray, np.ndarray],
                    focal: float, grow_px: float = 3.0) -> np.ndarray:
        """``[f, G, 4]`` pixel rectangles: per frame of ``sl``, each skin group's screen
        box (its drawn vertices projected, see :meth:`_skin_groups`), grown by ``grow_px``
        pixels (FXAA reads one pixel around the pixel it writes).  The triangles drawn lie
        inside their vertices' box, so these hold every skin pixel; per frame, so they
        follow the pose (boxes over the whole take were a quarter larger on CMU 55_27)."""
        order, starts = groups
        x = np.asarray(self.skin.vertices_m[sl])                              # [f, V, 3]
        if self.skin_lod is not None:                  # the clusters, every frame at once
            f, v = x.shape[:2]
            flat = x.transpose(1, 0, 2).reshape(v, 3 * f)
            x = (self.skin_lod.mean @ flat).reshape(-1, f, 3).transpose(1, 0, 2)
        px, py, _ = self._project(x, self.views[sl], focal)    # each vertex once, then
        px, py = px[:, order], py[:, order]                    # gathered by group
        return np.stack([np.minimum.reduceat(px, starts, axis=1) - grow_px,
                         np.minimum.reduceat(py, starts, axis=1) - grow_px,
                         np.maximum.reduceat(px, starts, axis=1) + grow_px,
                         np.maximum.reduceat(py, starts, axis=1) + grow_px], axis=-1)

    def frame(self, i: int) -> FrameInput:
        """The renderer input for frame index ``i``."""
        t = self.camera.target[i]
        skin = None
        if self.skin is not None:
            o = self.options
            pos, nrm = self.skin.vertices_m[i], self.skin.normals[i]
            corr = None if self.skin_correction is None else self.skin_correction[i]
            if self.skin_lod is not None:
                pos, nrm, corr = self.skin_lod.apply(pos, nrm, corr)
            skin = SkinInput(pos, nrm, corr, (*TISSUE_COLOURS["skin"], TISSUE_SPECULAR["skin"]),
                             o.skin_opacity, self.correction_half_mm)
        return FrameInput(view=self.views[i], proj=self.proj,
                          instances=[g[i] for g in self.packed],
                          floor_y=self.camera.floor_y, floor_centre=(float(t[0]), float(t[2])),
                          casters=self.casters[i], aa_tiles=self.aa_tiles[i], skin=skin)

    def overlay(self) -> Overlay:
        """The :class:`Overlay` for these options (caption only if ``options.overlay``)."""
        o = self.options
        return Overlay(o.width, o.height, _take_name(self.scene.title), legend=self.legend,
                       caption=o.overlay)


def covered_tiles(rects: np.ndarray, nx: int, ny: int, tile: int) -> np.ndarray:
    """``[F, ny, nx]`` bool: the square tiles of side ``tile`` pixels (tile ``(i, k)``
    spans columns ``[k*tile, (k+1)*tile)`` and rows ``[i*tile, (i+1)*tile)``) that any of
    the rectangles ``rects [F, Q, 4]`` (x0, y0, x1, y1 pixels, float) overlaps: a tile
    is hit when ``k*tile + tile > x0`` and ``k*tile < x1`` (rows alike).

    Each rectangle's range of tiles is found by bisection on the tile edges (the same
    comparisons), then marked with +-1 at its four corners of a per-frame difference grid
    whose 2-D prefix sum counts the rectangles over every tile: O(F Q + F ny nx), exact
    (integer counts), vectorised over frames and rectangles."""
    r = np.asarray(rects, dtype=float)
    f, q = r.shape[:2]
    ex, ey = np.arange(nx) * tile, np.arange(ny) * tile
    x_lo = np.searchsorted(ex + tile, r[..., 0], side="right")    # first k: k*t + t > x0
    x_hi = np.searchsorted(ex, r[..., 2], side="left")            # k < x_hi: k*t < x1
    y_lo = np.searchsorted(ey + tile, r[..., 1], side="right")
    y_hi = np.searchsorted(ey, r[..., 3], side="left")
    ok = (x_lo < x_hi) & (y_lo < y_hi)                               # [F, Q], NaN: not ok
    frame = np.broadcast_to(np.arange(f)[:, None], (f, q))[ok] * ((ny + 1) * (nx + 1))
    x_lo, x_hi, y_lo, y_hi = x_lo[ok], x_hi[ok], y_lo[ok], y_hi[ok]
    idx = np.concatenate([frame + y_lo * (nx + 1) + x_lo, frame + y_lo * (nx + 1) + x_hi,
                          frame + y_hi * (nx + 1) + x_lo, frame + y_hi * (nx + 1) + x_hi])
    sign = np.repeat(np.array([1.0, -1.0, -1.0, 1.0]), len(frame))
    grid = np.bincount(idx, weights=sign, minlength=f * (ny + 1) * (nx + 1))
    grid = grid.reshape(f, ny + 1, nx + 1).cumsum(axis=1).cumsum(axis=2)
    return grid[:, :ny, :nx] > 0.5                   # whole counts, summed exactly


#: rings and segments of the coarser unit sphere drawn at ``detail="low"``.  The poles
#: are on a belly's long axis, so the segments go round its short cross-section (a few
#: pixels in a whole-body view: 12 segments leave a chord error of 0.034 of that radius,
#: 0.3 px for a 10 px radius) and the rings along its length, where the tips need them
LOW_SPHERE = (10, 12)
#: segments of the tendon (and stick) tube drawn at ``detail="low"`` (a tendon is 7 mm
#: across, 2-3 px in a whole-body view at 720 rows: 8 segments are exact to 0.1 px)
LOW_TUBE = 8
#: segments and rings of the pectoral cone drawn at ``detail="low"``: its side is straight
#: along a generator and its normals do not change along one, so one ring of triangles
#: draws the same surface as four (only the normal interpolation near the apex differs)
LOW_CONE = (24, 1)


#: meshes with more triangles than this are simplified at ``detail="low"``
LOW_MAX_TRIANGLES = 600
#: cell size of that simplification, metres (about 2 pixels for a whole body at 720 rows)
LOW_CELL_M = 0.006


def _coarser(mesh: Mesh) -> Mesh:
    """The mesh to draw for ``mesh`` at low detail: a coarser tessellation of the shared
    unit sphere, tube and cone (same surfaces, smooth normals; triangles are what a CPU
    rasteriser pays for, about 0.15-0.2 us each); a big fixed-size mesh (bone meshes, in
    metres) simplified by :func:`cluster_vertices`; any other mesh unchanged."""
    from ..geometry.primitives import unit_cone, unit_cylinder, unit_sphere
    if mesh is unit_sphere():
        return unit_sphere(*LOW_SPHERE)
    if mesh is unit_cylinder():
        return unit_cylinder(LOW_TUBE)
    if mesh is unit_cone():
        return unit_cone(*LOW_CONE)
    if mesh.faces.shape[0] > LOW_MAX_TRIANGLES:
        small = cluster_vertices(mesh, LOW_CELL_M)
        if small.faces.shape[0] >= 0.2 * mesh.faces.shape[0]:   # keep it recognisable
            return small
    return mesh


#: cell size of the skin's simplification at ``detail="low"``, metres (its 13k vertices
#: are ~7 mm apart: a third of the triangles are left, each a few pixels at 720 rows)
LOW_SKIN_CELL_M = 0.015


class SkinLod:
    """A deforming mesh drawn simplified by vertex clustering: the clusters are made once
    from the bind vertices (cells of ``cell_m`` metres), then every frame a cluster's
    position, normal and correction are the means of its members' (sparse averaging:
    about 0.3 ms a frame for 13k vertices).  ``faces`` ``[T', 3]`` over ``n_vertices``."""

    def __init__(self, bind_vertices: np.ndarray, faces: np.ndarray, cell_m: float) -> None:
        from scipy.sparse import csr_matrix
        v = np.asarray(bind_vertices, dtype=float)
        key = np.floor(v / cell_m).astype(np.int64)
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.ravel()
        m = int(inv.max()) + 1
        count = np.bincount(inv, minlength=m).astype(np.float32)
        self.mean = csr_matrix((1.0 / count[inv], (inv, np.arange(len(v)))), shape=(m, len(v)),
                               dtype=np.float32)
        f = inv[np.asarray(faces)]
        keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
        self.faces = np.ascontiguousarray(f[keep], dtype=np.int32)
        self.n_vertices = m

    def apply(self, positions: np.ndarray, normals: np.ndarray,
              correction: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """The clusters' ``[V', 3]`` positions and unit normals (and ``[V']``
        correction) from the full mesh's in one frame."""
        p = self.mean @ np.asarray(positions, dtype=np.float32)
        n = self.mean @ np.asarray(normals, dtype=np.float32)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        c = None if correction is None else self.mean @ np.asarray(correction, np.float32)
        return p, n, c


def cluster_vertices(mesh: Mesh, cell_m: float) -> Mesh:
    """Simplify ``mesh`` by vertex clustering: vertices in the same ``cell_m``-sized grid
    cell (local units, metres for bone meshes) merge into their mean (normals: the
    normalised mean), triangles that collapse are dropped.  Vectorised."""
    v = np.asarray(mesh.vertices, dtype=float)
    key = np.floor(v / cell_m).astype(np.int64)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    m = int(inv.max()) + 1
    cnt = np.bincount(inv, minlength=m).astype(float)
    nv = np.stack([np.bincount(inv, v[:, k], m) for k in range(3)], axis=1) / cnt[:, None]
    nn = np.stack([np.bincount(inv, np.asarray(mesh.normals, float)[:, k], m)
                   for k in range(3)], axis=1)
    nn /= np.maximum(np.linalg.norm(nn, axis=1, keepdims=True), 1e-12)
    f = inv[np.asarray(mesh.faces)]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return Mesh(nv.astype(np.float32), f[keep].astype(np.int32), nn.astype(np.float32))


def _take_name(title: str) -> str:
    base = os.path.basename(title)
    stem, ext = os.path.splitext(base)
    return stem if ext.lower() in (".amc", ".asf", ".bvh") else base


class Progress:
    """A one-line progress bar on stderr (``\\r`` updates on a terminal, a line every 10 %
    otherwise); silent when ``quiet``."""

    def __init__(self, total: int, label: str = "render", quiet: bool = False,
                 stream=None) -> None:
        self.total, self.label, self.quiet = max(total, 1), label, quiet
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self._last = -1.0
        self._last_decile = -1

    def update(self, done: int) -> None:
        """Report ``done`` frames finished."""
        if self.quiet:
            return
        now = time.perf_counter()
        frac = done / self.total
        if self.tty:
            if now - self._last < 0.2 and done < self.total:
                return
            self._last = now
            bar = "#" * int(30 * frac)
            rate = done / max(now - self.t0, 1e-9)
            self.stream.write(f"\r{self.label} [{bar:<30}] {done}/{self.total} frames "
                              f"{rate:5.1f} fps")
            if done >= self.total:
                self.stream.write("\n")
            self.stream.flush()
        else:
            decile = int(10 * frac)
            if decile > self._last_decile:
                self._last_decile = decile
                rate = done / max(now - self.t0, 1e-9)
                self.stream.write(f"{self.label}: {done}/{self.total} frames "
                                  f"({rate:.1f} fps)\n")
                self.stream.flush()


class VideoWriter:
    """H.264 (libx264, yuv420p, ``+faststart``) encoder: an ffmpeg process (the binary in
    imageio-ffmpeg's wheel) fed raw RGB (``channels=3``) or RGBA (``channels=4``, alpha
    ignored: Mesa reads RGBA back four times faster than RGB) frames through a pipe.

    Encoding overlaps rendering because ffmpeg runs in its own process: its demuxer
    thread drains the pipe (enlarged to 1 MiB where Linux allows) into a bounded packet
    queue while its encoder threads work, so ``write`` returns after a memory copy unless
    ffmpeg falls behind (then it blocks: the queue is bounded).  Frames are written from
    the calling thread on purpose: moderngl keeps the GIL while it renders, so a Python
    writer thread would only run between frames.  ffmpeg runs at a lower priority
    (``niceness``, through the ``nice`` command where there is one; 0 turns it off): the
    renderer, whose frames wait on its slowest rasteriser thread, keeps the cores and the
    encoder fills the time it leaves idle (which the bounded queue guarantees: a renderer
    that gets ahead blocks in ``write``).  Errors from ffmpeg are raised as
    :class:`MusclemotionError` by ``write`` or ``close``.
    """

    def __init__(self, path: str | os.PathLike[str], width: int, height: int, fps: float, *,
                 crf: int = 20, preset: str = "veryfast", channels: int = 3,
                 niceness: int = ENCODER_NICENESS) -> None:
        if width % 2 or height % 2:
            raise MusclemotionError(f"video size must be even for yuv420p, got {width}x{height}")
        if channels not in (3, 4):
            raise MusclemotionError("channels must be 3 (RGB frames) or 4 (RGBA, alpha ignored)")
        self.channels = channels
        import shutil
        import subprocess
        import tempfile

        import imageio_ffmpeg
        self.width, self.height, self.path = int(width), int(height), str(path)
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-v", "error", "-f", "rawvideo",
               "-pix_fmt", ("rgb24", "rgba")[channels - 3], "-s",
               f"{self.width}x{self.height}", "-r", f"{fps:.6g}", "-i", "-", "-an",
               "-c:v", "libx264", "-preset", preset, "-crf", str(crf), "-pix_fmt", "yuv420p",
               "-movflags", "+faststart", self.path]
        nice = shutil.which("nice") if niceness else None
        if nice:      # every ffmpeg thread starts at the lower priority
            cmd = [nice, "-n", str(int(niceness)), *cmd]
        self._log = tempfile.TemporaryFile()
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                      stderr=self._log)
        with contextlib.suppress(Exception):   # Linux: a 1 MiB pipe, fewer wake-ups
            import fcntl
            fcntl.fcntl(self._proc.stdin.fileno(), 1031, 1 << 20)   # F_SETPIPE_SZ
        self.frames = 0

    def _fail(self, what: str) -> MusclemotionError:
        self._log.seek(0)
        text = " ".join(self._log.read().decode("utf-8", "replace").split())[-300:]
        return MusclemotionError(f"video encoder (ffmpeg) failed {what}: {text or 'no message'}",
                                 file=self.path)

    def write(self, frame: np.ndarray) -> None:
        """Send one ``[H, W, channels]`` uint8 frame (RGB or RGBA, rows top first)."""
        shape = (self.height, self.width, self.channels)
        if frame.shape != shape or frame.dtype != np.uint8:
            raise MusclemotionError(f"frame must be uint8 {list(shape)}", file=self.path)
        try:
            self._proc.stdin.write(memoryview(np.ascontiguousarray(frame)).cast("B"))
        except (BrokenPipeError, OSError):
            self._proc.wait()
            raise self._fail(f"at frame {self.frames}") from None
        self.frames += 1

    def close(self) -> None:
        """Finish: close the pipe and wait for ffmpeg to write the file."""
        with contextlib.suppress(BrokenPipeError, OSError):
            self._proc.stdin.close()
        rc = self._proc.wait()
        try:
            if rc != 0:
                raise self._fail(f"with exit status {rc}")
        finally:
            self._log.close()

    def abort(self) -> None:
        """Stop ffmpeg without finishing the file (after an error)."""
        with contextlib.suppress(Exception):
            self._proc.kill()
        with contextlib.suppress(Exception):
            self._proc.stdin.close()
        with contextlib.suppress(Exception):
            self._proc.wait()
        self._log.close()


def load_scene(renderer: GLRenderer, frames: SceneFrames) -> None:
    """Give ``renderer`` the meshes of ``frames`` and, when it has a skin, the skin's
    triangles (its lighter level of detail where there is one) for per-frame vertices."""
    renderer.load_meshes(frames.meshes)
    if frames.skin is not None:
        lod = frames.skin_lod
        if lod is not None:
            renderer.load_skin(lod.faces, lod.n_vertices)
        else:
            renderer.load_skin(frames.skin.faces, frames.skin.vertices_m.shape[1])


def render_frames(frames: SceneFrames, indices: Iterable[int] | None = None,
                  renderer: GLRenderer | None = None, *,
                  channels: int = 3) -> Iterable[np.ndarray]:
    """Yield ``[H, W, channels]`` uint8 images of ``frames`` (all, or ``indices``), overlay
    drawn: RGB, or RGBA (alpha 255) with ``channels=4``.

    ``renderer``: an open renderer of the right size (one is made and closed otherwise).
    """
    o = frames.options
    own = renderer is None
    r = renderer if renderer is not None else GLRenderer(o.width, o.height, aa=o.aa)
    try:
        load_scene(r, frames)
        ov = frames.overlay()
        scene = frames.scene
        for i in (range(frames.n_frames) if indices is None else indices):
            img = r.draw(frames.frame(i), channels)
            yield ov.apply(img, float(scene.times_s[i]) + o.time_offset_s,
                           float(scene.frame_numbers[i]))
    finally:
        if own:
            r.close()


def render_still(scene: Scene, path: str | os.PathLike[str], frame: int = 0,
                 options: RenderOptions = RenderOptions()) -> np.ndarray:
    """Render frame index ``frame`` (0-based) of ``scene`` to a PNG at ``path``; returns
    the image ``[H, W, 3]`` uint8."""
    if not 0 <= frame < scene.n_frames:
        raise MusclemotionError(f"frame {frame} outside 0..{scene.n_frames - 1}")
    img = render_image(scene, frame, options)
    from PIL import Image
    with atomic_path(path) as tmp:
        Image.fromarray(img).save(tmp, format="PNG", optimize=False)
    return img


def render_image(scene: Scene, frame: int = 0,
                 options: RenderOptions = RenderOptions()) -> np.ndarray:
    """Frame index ``frame`` of ``scene`` as an ``[H, W, 3]`` uint8 array (no file)."""
    return next(iter(render_frames(SceneFrames(scene, options), [frame])))


def render_video(scene: Scene, path: str | os.PathLike[str], fps: float,
                 options: RenderOptions = RenderOptions(), *, quiet: bool = False,
                 crf: int = 20, preset: str = "veryfast",
                 on_frame: Callable[[int], None] | None = None,
                 renderer: GLRenderer | None = None) -> int:
    """Render every frame of ``scene`` to an H.264 MP4 at ``path``, ``fps`` frames per
    second (the scene's frames are the video's frames: sample the take at the video's
    frame times when building it).  Returns the number of frames written.

    A progress bar goes to stderr unless ``quiet``; ``crf``/``preset`` are libx264's
    quality and speed settings; ``renderer``: an open :class:`GLRenderer` of the right
    size to reuse (it is left open).
    """
    frames = SceneFrames(scene, options)
    n = frames.n_frames
    progress = Progress(n, quiet=quiet)
    with atomic_path(path) as tmp:
        writer = VideoWriter(tmp, options.width, options.height, fps, crf=crf, preset=preset,
                             channels=4)
        try:
            for k, img in enumerate(render_frames(frames, renderer=renderer, channels=4)):
                writer.write(img)
                progress.update(k + 1)
                if on_frame is not None:
                    on_frame(k)
        except BaseException:
            writer.abort()
            raise
        writer.close()
    return n


def video_times(duration_s: float, fps: float, start_s: float = 0.0) -> np.ndarray:
    """Frame times (seconds) of a video at ``fps`` covering ``duration_s`` seconds of a take
    from ``start_s``: ``start_s + k / fps`` for ``k = 0 .. round(duration_s * fps) - 1``
    (at least one frame)."""
    if fps <= 0:
        raise MusclemotionError(f"--fps must be positive, got {fps:g}")
    n = max(1, int(round(duration_s * fps)))
    return start_s + np.arange(n) / float(fps)


__all__ = ("RenderOptions", "SceneFrames", "VideoWriter", "Progress",
                          "render_frames", "render_image", "render_still", "render_video",
                          "video_times")
