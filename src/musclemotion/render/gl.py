"""Offscreen OpenGL renderer (moderngl, EGL, Mesa's software rasteriser) behind a small
interface: load meshes once, then draw a frame from per-instance transforms and colours.

The renderer knows nothing about scenes or cameras; :mod:`musclemotion.render.video`
turns a :class:`~musclemotion.geometry.scene.Scene` into :class:`FrameInput` objects.

* One draw call per distinct mesh: every instance carries its rotation (3 columns), its
  translation (metres), its per-axis scale and an sRGB colour + specular strength, packed
  as :data:`INSTANCE_FLOATS` float32 numbers (see :func:`pack_instances`).
* Smooth vertex normals, transformed by ``R diag(1/s)`` (correct under per-axis scale).
* Three-point lighting fixed to the camera (key upper left, fill right, rim behind), a
  sky/ground ambient term (shading in linear light, gamma 2 encoding: cheap on a CPU),
  a floor with an anti-aliased grid (one-pixel lines drawn as two-pixel quads whose
  coverage falls off across them) and soft contact shadows: Gaussian blobs under
  points such as the joints, fainter and wider with height, summed into a small texture
  each frame (on the CPU: a separable product, see :func:`shadow_texels`) and multiplied
  onto the floor.
* Anti-aliasing: ``"fxaa"`` (a post pass, cheap, run only over the tiles that hold the
  body's edges: texture fetches are what costs on a CPU), ``"msaa"`` (4 samples), ``"none"``.
  The scene is drawn upside down (projection y negated, front faces clockwise) so that
  the rows read back come top first, without a flip pass; ``"none"`` reads the scene
  framebuffer directly.

moderngl is imported inside :func:`open_context`, never at module import.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import MusclemotionError
from ..geometry.scene import Mesh
from .colours import BACKGROUND, FLOOR, SKIN_CORRECTION_MAP

#: float32 numbers per instance: rotation columns (9), translation (3), scale (3), rgba (4)
INSTANCE_FLOATS = 19
#: the most shadow casters drawn
MAX_CASTERS = 256
#: texels along each side of the contact-shadow texture (it covers the casters' reach)
SHADOW_TEXELS = 128
#: a blob ends where its shadow strength falls below this (about a third of a grey level
#: of darkening), so the texture and the quad drawn over the floor cover no more floor
#: than the shadow visibly does: blending pixels is what the shadow costs on a CPU
SHADOW_MIN = 1.0 / 256.0
#: half the side of the floor square drawn around the subject, metres
FLOOR_HALF_M = 12.0
#: floor grid: minor lines every GRID_STEP_M, major every 2 steps; also the tessellation
GRID_STEP_M = 0.5
#: size of the floor's triangles and of the grid lines' pieces (the fog is per vertex)
FLOOR_CELL_M = 2.0
#: how much grid lines darken the floor (minor, major)
GRID_DARKEN = (0.35 * 0.35, 0.35 * 0.6)
#: anti-aliasing modes
AA_MODES = ("fxaa", "msaa", "none")
#: system packages that provide EGL and Mesa's software OpenGL (Debian/Ubuntu names)
GL_PACKAGES = "libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri"


def open_context():  # -> moderngl.Context (moderngl is imported lazily)
    """A standalone headless OpenGL 3.3+ context through EGL.

    The backend is ``$MUSCLEMOTION_GL_BACKEND`` if set (default ``"egl"``; any other value
    is passed to moderngl, which lets tests force a failure).  Raises
    :class:`MusclemotionError` with one line naming the system packages to install when
    no context can be made.
    """
    backend = os.environ.get("MUSCLEMOTION_GL_BACKEND", "egl")
    try:
        import moderngl
    except ImportError as exc:
        raise MusclemotionError(
            f"rendering needs moderngl ({exc}); install it with: pip install "
            "'musclemotion[render]'") from None
    try:
        return moderngl.create_standalone_context(backend=backend, require=330)
    except Exception as exc:  # glcontext raises several types; all mean "no EGL here"
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise MusclemotionError(
            f"cannot start headless OpenGL (EGL backend {backend!r}: {reason}); install the "
            f"system packages {GL_PACKAGES} (e.g. sudo apt-get install {GL_PACKAGES})"
        ) from None


def pack_instances(rotation: np.ndarray, translation: np.ndarray, scale: np.ndarray,
                   colour: np.ndarray) -> np.ndarray:
    """Pack instance data ``[..., N, ...]`` into ``[..., N, 19]`` float32.

    ``rotation`` ``[..., N, 3, 3]`` (local -> world), ``translation`` ``[..., N, 3]``
    metres, ``scale`` ``[..., N, 3]``, ``colour`` ``[..., N, 4]`` (sRGB + specular).
    """
    lead = translation.shape[:-1]
    out = np.empty((*lead, INSTANCE_FLOATS), dtype=np.float32)
    out[..., 0:9] = np.swapaxes(rotation, -1, -2).reshape(*lead, 9)   # columns of R
    out[..., 9:12] = translation
    out[..., 12:15] = scale
    out[..., 15:19] = colour
    return out


@dataclass
class FrameInput:
    """Everything the renderer needs for one frame.

    Attributes:
        view: ``[4, 4]`` world-to-camera matrix.
        proj: ``[4, 4]`` projection matrix.
        instances: one ``[N_g, 19]`` float32 array per loaded mesh, in load order.
        floor_y: floor height, metres (``None``: no floor).
        floor_centre: ``(x, z)`` of the floor patch centre, metres.
        casters: ``[K, 4]`` shadow casters: x, y, z (metres) and blob radius (metres).
        aa_tiles: ``[K, 4]`` pixel rectangles (x0, y0, x1, y1; rows from the top, x1 and
            y1 exclusive) that together hold every mesh edge; FXAA runs only there (it
            is the most expensive pass on a CPU).  ``None``: the whole image.
        skin: the deforming skin this frame (after :meth:`GLRenderer.load_skin`), or
            ``None``.
    """

    view: np.ndarray
    proj: np.ndarray
    instances: Sequence[np.ndarray]
    floor_y: float | None = None
    floor_centre: tuple[float, float] = (0.0, 0.0)
    casters: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    aa_tiles: np.ndarray | None = None
    skin: SkinInput | None = None


@dataclass
class SkinInput:
    """The skin in one frame: ``positions`` and ``normals`` ``[V, 3]`` float32 (world,
    metres; unit normals), ``correction`` ``[V]`` float32 (mm, for the colour map, or
    ``None``: one colour), ``colour`` sRGB + specular strength, ``opacity`` in (0, 1]
    (1: opaque; less: blended over what is behind, only the nearest skin surface shows),
    ``correction_half_mm``: the colour map's half range."""

    positions: np.ndarray
    normals: np.ndarray
    correction: np.ndarray | None = None
    colour: tuple[float, float, float, float] = (0.87, 0.72, 0.62, 0.15)
    opacity: float = 1.0
    correction_half_mm: float = 1.0


_MESH_VS = """
#version 330
uniform mat4 u_view;
uniform mat4 u_proj;
in vec3 in_pos;
in vec3 in_normal;
in vec3 i_r0; in vec3 i_r1; in vec3 i_r2;
in vec3 i_t; in vec3 i_s; in vec4 i_col;
out vec3 v_pos;      // view space
out vec3 v_normal;   // view space
out vec3 v_wnormal;  // world space
out vec4 v_col;
void main() {
    mat3 R = mat3(i_r0, i_r1, i_r2);
    vec3 s = sign(i_s) * max(abs(i_s), vec3(1e-6));
    vec3 w = R * (i_s * in_pos) + i_t;
    vec3 n = normalize(R * (in_normal / s));
    vec4 pv = u_view * vec4(w, 1.0);
    v_pos = pv.xyz;
    v_normal = mat3(u_view) * n;
    v_wnormal = n;
    v_col = vec4(i_col.rgb * i_col.rgb, i_col.a);   // sRGB -> linear (gamma 2)
    gl_Position = u_proj * pv;
}
"""

_MESH_FS = """
#version 330
in vec3 v_pos;
in vec3 v_normal;
in vec3 v_wnormal;
in vec4 v_col;
out vec4 f_col;
const vec3 KEY_DIR = normalize(vec3(-0.55, 0.65, 0.55));
const vec3 FILL_DIR = normalize(vec3(0.75, 0.05, 0.55));
const vec3 RIM_DIR = normalize(vec3(0.25, 0.45, -0.85));
void main() {
    vec3 n = normalize(v_normal);
    vec3 wn = normalize(v_wnormal);
    if (!gl_FrontFacing) { n = -n; wn = -wn; }
    vec3 V = normalize(-v_pos);
    vec3 albedo = v_col.rgb;
    float spec_k = v_col.a;
    float key = max(dot(n, KEY_DIR), 0.0);
    float fill = max(dot(n, FILL_DIR), 0.0);
    float edge = 1.0 - max(dot(n, V), 0.0);
    float rim = edge * edge * edge * max(dot(n, RIM_DIR) + 0.4, 0.0);
    float hemi = 0.5 + 0.5 * wn.y;
    vec3 ambient = mix(vec3(0.10, 0.09, 0.08), vec3(0.20, 0.21, 0.24), hemi);
    vec3 H = normalize(KEY_DIR + V);
    float spec = pow(max(dot(n, H), 0.0), 40.0) * spec_k * step(0.0, dot(n, KEY_DIR));
    vec3 lin = albedo * (ambient + 1.05 * key * vec3(1.0, 0.97, 0.92)
                         + 0.35 * fill * vec3(0.85, 0.90, 1.0))
             + 0.55 * rim * vec3(1.0) + spec * vec3(1.0, 0.98, 0.95);
    f_col = vec4(sqrt(clamp(lin, 0.0, 1.0)), 1.0);
}
"""

#: the skin: per-vertex world positions and normals (a dynamic buffer each frame), one
#: colour, or a diverging colour map of the per-vertex correction (mm); same shading as
#: the meshes (_MESH_FS with the skin's opacity as alpha)
_SKIN_VS = """
#version 330
uniform mat4 u_view;
uniform mat4 u_proj;
uniform vec4 u_col;             // sRGB + specular
uniform float u_half_mm;        // > 0: colour by the correction over -u_half_mm..u_half_mm
uniform vec3 u_map_lo; uniform vec3 u_map_mid; uniform vec3 u_map_hi;   // sRGB
in vec3 in_pos;
in vec3 in_normal;
in float in_corr;
out vec3 v_pos;
out vec3 v_normal;
out vec3 v_wnormal;
out vec4 v_col;
void main() {
    vec4 pv = u_view * vec4(in_pos, 1.0);
    v_pos = pv.xyz;
    v_normal = mat3(u_view) * in_normal;
    v_wnormal = in_normal;
    vec3 c = u_col.rgb;
    if (u_half_mm > 0.0) {
        float x = clamp(in_corr / u_half_mm, -1.0, 1.0);
        c = x < 0.0 ? mix(u_map_mid, u_map_lo, -x) : mix(u_map_mid, u_map_hi, x);
    }
    v_col = vec4(c * c, u_col.a);
    gl_Position = u_proj * pv;
}
"""
#: the skin's depth-only pass (see-through mode): positions only, no shading
_DEPTH_VS = """
#version 330
uniform mat4 u_view;
uniform mat4 u_proj;
in vec3 in_pos;
void main() { gl_Position = u_proj * (u_view * vec4(in_pos, 1.0)); }
"""
_DEPTH_FS = """
#version 330
out vec4 f_col;
void main() { f_col = vec4(0.0); }
"""
_SKIN_FS = (_MESH_FS.replace("out vec4 f_col;", "out vec4 f_col;\nuniform float u_alpha;")
            .replace("clamp(lin, 0.0, 1.0)), 1.0)", "clamp(lin, 0.0, 1.0)), u_alpha)"))

# The floor is geometry, not a per-pixel procedure: on Mesa's software rasteriser a
# full-screen grid shader (derivatives, smoothsteps) and a shadow-texture fetch for every
# floor pixel cost more than the whole body.  So the floor patch is a tessellated grid whose
# fog is computed per vertex (cells of GRID_STEP_M, fine for a smooth fade), the grid lines
# are thin anti-aliased quads blended over it (_GRID_VS), and the contact shadow is a small
# quad over the shadow texture's rectangle that multiplies what is beneath it.
_FLOOR_VS = """
#version 330
uniform mat4 u_view;
uniform mat4 u_proj;
uniform vec2 u_origin;          // the patch's origin on the floor, snapped to the grid
uniform vec2 u_centre;          // the subject: fog grows with the distance from it
uniform float u_floor_y;
uniform float u_half;
uniform vec3 u_floor_col;
uniform vec3 u_bg_col;
uniform float u_darken;         // 0 for the floor, > 0 for grid lines
in vec2 in_xz;
out vec3 v_col;
void main() {
    vec2 p = u_origin + in_xz;
    float fog = smoothstep(0.35 * u_half, 0.95 * u_half, length(p - u_centre));
    vec3 col = u_floor_col * u_floor_col * (1.0 - u_darken);
    v_col = sqrt(mix(col, u_bg_col * u_bg_col, fog));
    gl_Position = u_proj * (u_view * vec4(p.x, u_floor_y, p.y, 1.0));
}
"""
_FLOOR_FS = """
#version 330
in vec3 v_col;
out vec4 f_col;
void main() { f_col = vec4(v_col, 1.0); }
"""
#: grid lines: each segment a thin screen-space quad (two pixels across) whose coverage
#: falls off linearly from its centre line, blended over the floor: a one-pixel line
#: anti-aliased by a box filter (GL lines are aliased, and FXAA runs only near the body)
_GRID_VS = """
#version 330
uniform mat4 u_view;
uniform mat4 u_proj;
uniform vec2 u_origin;
uniform vec2 u_centre;
uniform float u_floor_y;
uniform float u_half;
uniform vec3 u_floor_col;
uniform vec3 u_bg_col;
uniform float u_darken;
uniform vec2 u_size;            // image size, pixels
in vec4 in_seg;                 // x0, z0, x1, z1 from u_origin, metres
in vec2 in_corner;              // (end 0|1, side -1|1) of this vertex of the quad
out vec3 v_col;
noperspective out float v_across;   // pixels from the line's centre
vec4 clip_of(vec2 p) { return u_proj * (u_view * vec4(p.x, u_floor_y, p.y, 1.0)); }
void main() {
    vec2 a = u_origin + in_seg.xy, b = u_origin + in_seg.zw;
    vec4 ca = clip_of(a), cb = clip_of(b);
    const float W_MIN = 1e-3;   // keep both ends in front of the camera: cut the segment
    // the segment's point nearest the subject: beyond 0.9 u_half the fog (> 0.97) leaves
    // the line less than a grey level of contrast, so it is not drawn
    vec2 ab = b - a;
    vec2 near_p = a + clamp(dot(u_centre - a, ab) / max(dot(ab, ab), 1e-12), 0.0, 1.0) * ab;
    if ((ca.w < W_MIN && cb.w < W_MIN) || length(near_p - u_centre) > 0.9 * u_half) {
        gl_Position = vec4(0.0, 0.0, 2.0, 1.0);         // beyond the far plane: dropped
        v_col = vec3(0.0); v_across = 0.0;
        return;
    }
    if (ca.w < W_MIN) {
        float t = (W_MIN - ca.w) / (cb.w - ca.w);
        a = mix(a, b, t); ca = mix(ca, cb, t);
    }
    if (cb.w < W_MIN) {
        float t = (W_MIN - cb.w) / (ca.w - cb.w);
        b = mix(b, a, t); cb = mix(cb, ca, t);
    }
    vec2 half_size = 0.5 * u_size;
    vec2 d = (cb.xy / cb.w - ca.xy / ca.w) * half_size;              // pixels
    float len = length(d);
    vec2 n = len > 1e-6 ? vec2(-d.y, d.x) / len : vec2(0.0, 1.0);
    bool at_b = in_corner.x > 0.5;
    float side = in_corner.y;
    vec4 c = at_b ? cb : ca;
    vec2 p = at_b ? b : a;
    c.xy += side * n / half_size * c.w;                             // one pixel out
    v_across = side;
    float fog = smoothstep(0.35 * u_half, 0.95 * u_half, length(p - u_centre));
    vec3 col = u_floor_col * u_floor_col * (1.0 - u_darken);
    v_col = sqrt(mix(col, u_bg_col * u_bg_col, fog));
    gl_Position = c;
}
"""
_GRID_FS = """
#version 330
in vec3 v_col;
noperspective in float v_across;
out vec4 f_col;
void main() { f_col = vec4(v_col, clamp(1.0 - abs(v_across), 0.0, 1.0)); }
"""

_FLOOR_SHADOW_VS = """
#version 330
uniform mat4 u_view;
uniform mat4 u_proj;
uniform vec4 u_shadow_rect;     // x0, z0, 1/width, 1/depth of the shadow texture, metres
uniform float u_floor_y;
in vec2 in_xz;                  // the unit quad, -1..1
out vec2 v_st;
out vec2 v_p;
void main() {
    v_st = 0.5 * (in_xz + 1.0);
    v_p = u_shadow_rect.xy + v_st / u_shadow_rect.zw;
    gl_Position = u_proj * (u_view * vec4(v_p.x, u_floor_y, v_p.y, 1.0));
}
"""
_FLOOR_SHADOW_FS = """
#version 330
uniform sampler2D u_shadow;
uniform vec2 u_centre;
uniform float u_half;
in vec2 v_st;
in vec2 v_p;
out vec4 f_col;
void main() {
    float s = min(texture(u_shadow, v_st).r, 1.0);
    float fog = smoothstep(0.35 * u_half, 0.95 * u_half, length(v_p - u_centre));
    // multiplies the (gamma-encoded) floor: sqrt(c k) = sqrt(c) sqrt(k)
    f_col = vec4(vec3(mix(sqrt(1.0 - 0.6 * s), 1.0, fog)), 1.0);
}
"""

#: one quad per instance over a pixel rectangle (FXAA's tiles), a 4-vertex strip
_POST_VS = """
#version 330
uniform vec2 u_px;      // 1 / image size in pixels
in vec4 i_rect;         // x0, y0, x1, y1 in pixels (image rows are GL rows: upside down)
void main() {
    vec2 corner = vec2(gl_VertexID & 1, gl_VertexID >> 1);
    vec2 p = mix(i_rect.xy, i_rect.zw, corner) * u_px;
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
"""

_POST_FS = """
#version 330
uniform sampler2D u_tex;
uniform vec2 u_px;
out vec4 f_col;
const vec3 LUMA = vec3(0.299, 0.587, 0.114);
void main() {
    vec2 v_uv = gl_FragCoord.xy * u_px;   // the same in every tile's quad
    ivec2 ij = ivec2(gl_FragCoord.xy);
    ivec2 top = textureSize(u_tex, 0) - 1;
    vec3 m = texelFetch(u_tex, ij, 0).rgb;
    vec3 nw = texelFetch(u_tex, clamp(ij + ivec2(-1, -1), ivec2(0), top), 0).rgb;
    vec3 ne = texelFetch(u_tex, clamp(ij + ivec2(1, -1), ivec2(0), top), 0).rgb;
    vec3 sw = texelFetch(u_tex, clamp(ij + ivec2(-1, 1), ivec2(0), top), 0).rgb;
    vec3 se = texelFetch(u_tex, clamp(ij + ivec2(1, 1), ivec2(0), top), 0).rgb;
    float lm = dot(m, LUMA), lnw = dot(nw, LUMA), lne = dot(ne, LUMA);
    float lsw = dot(sw, LUMA), lse = dot(se, LUMA);
    float lmin = min(lm, min(min(lnw, lne), min(lsw, lse)));
    float lmax = max(lm, max(max(lnw, lne), max(lsw, lse)));
    if (lmax - lmin < max(0.04, 0.125 * lmax)) { f_col = vec4(m, 1.0); return; }
    vec2 dir = vec2(-((lnw + lne) - (lsw + lse)), (lnw + lsw) - (lne + lse));
    float reduce = max((lnw + lne + lsw + lse) * (0.25 / 8.0), 1.0 / 128.0);
    float rcp = 1.0 / (min(abs(dir.x), abs(dir.y)) + reduce);
    dir = clamp(dir * rcp, vec2(-8.0), vec2(8.0)) * u_px;
    vec3 a = 0.5 * (texture(u_tex, v_uv + dir * (1.0 / 3.0 - 0.5)).rgb
                  + texture(u_tex, v_uv + dir * (2.0 / 3.0 - 0.5)).rgb);
    vec3 b = 0.5 * a + 0.25 * (texture(u_tex, v_uv - 0.5 * dir).rgb
                             + texture(u_tex, v_uv + 0.5 * dir).rgb);
    float lb = dot(b, LUMA);
    f_col = vec4((lb < lmin || lb > lmax) ? a : b, 1.0);
}
"""


class GLRenderer:
    """Draws frames of instanced meshes into an offscreen framebuffer.

    Usage: ``r = GLRenderer(1280, 720); r.load_meshes(meshes); img = r.draw(frame)``
    where ``img`` is ``[height, width, 3]`` uint8, rows top first; ``r.close()`` frees
    the context.  ``aa`` is one of :data:`AA_MODES`; ``cull`` skips back faces (half
    the triangles a CPU rasteriser sets up; meshes are closed and counter-clockwise, open
    tubes only lose their inside).
    """

    def __init__(self, width: int, height: int, *, aa: str = "fxaa", cull: bool = True,
                 ctx=None) -> None:
        if aa not in AA_MODES:
            raise MusclemotionError(f"unknown anti-aliasing {aa!r}; choose from "
                                    f"{', '.join(AA_MODES)}")
        if width < 16 or height < 16 or width > 8192 or height > 8192:
            raise MusclemotionError(f"image size {width}x{height} outside 16..8192 pixels")
        self.width, self.height, self.aa, self.cull = int(width), int(height), aa, cull
        self.ctx = ctx if ctx is not None else open_context()
        ctx = self.ctx
        size = (self.width, self.height)
        self._mesh_prog = ctx.program(vertex_shader=_MESH_VS, fragment_shader=_MESH_FS)
        self._floor_prog = ctx.program(vertex_shader=_FLOOR_VS, fragment_shader=_FLOOR_FS)
        self._post_prog = ctx.program(vertex_shader=_POST_VS, fragment_shader=_POST_FS)
        self._colour_tex = ctx.texture(size, 4)
        self._colour_tex.filter = (_linear(), _linear())
        self._colour_tex.repeat_x = self._colour_tex.repeat_y = False
        if aa == "msaa":
            samples = min(4, ctx.max_samples)
            self._scene_fbo = ctx.framebuffer(
                color_attachments=[ctx.renderbuffer(size, 4, samples=samples)],
                depth_attachment=ctx.depth_renderbuffer(size, samples=samples))
            self._resolve_fbo = ctx.framebuffer(color_attachments=[self._colour_tex])
        else:
            self._scene_fbo = ctx.framebuffer(color_attachments=[self._colour_tex],
                                              depth_attachment=ctx.depth_renderbuffer(size))
            self._resolve_fbo = None
        self._out_fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer(size, 4)])
        #: the scene's depth buffer alone, for the see-through skin's depth pre-pass: with
        #: no colour buffer bound llvmpipe skips the colour tiles (0.8-0.9 ms a frame less
        #: on CMU 55_27 at 720p than a colour mask, the same image)
        self._depth_fbo = ctx.framebuffer(depth_attachment=self._scene_fbo.depth_attachment)
        self._tile_cap = 256
        self._tile_buf = ctx.buffer(reserve=16 * self._tile_cap, dynamic=True)
        self._post_vao = ctx.vertex_array(self._post_prog,
                                          [(self._tile_buf, "4f/i", "i_rect")])
        self._post_prog["u_px"].value = (1.0 / self.width, 1.0 / self.height)
        self._post_prog["u_tex"].value = 0
        quad = np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype=np.float32)
        self._floor_vbo = ctx.buffer(quad.tobytes())
        tris, minor, major = _floor_geometry()
        self._grid_prog = ctx.program(vertex_shader=_GRID_VS, fragment_shader=_GRID_FS)
        self._grid_prog["u_size"].value = (float(self.width), float(self.height))
        self._floor_buffers = [ctx.buffer(tris.tobytes())]
        self._floor_vao = ctx.vertex_array(self._floor_prog,
                                           [(self._floor_buffers[0], "2f", "in_xz")])
        self._grid_vaos = []                   # one plain draw (no instancing: Mesa's
        for seg in (minor, major):             # vertex stage pays per instance)
            corner = np.array([[0, -1], [0, 1], [1, -1], [1, 1]], np.float32)
            verts = np.concatenate([np.repeat(seg, 4, axis=0),
                                    np.tile(corner, (len(seg), 1))], axis=1)
            quads = (np.arange(len(seg))[:, None] * 4 + [0, 1, 2, 2, 1, 3]).astype(np.int32)
            vbo, ibo = ctx.buffer(verts.tobytes()), ctx.buffer(quads.tobytes())
            self._floor_buffers += [vbo, ibo]
            self._grid_vaos.append(ctx.vertex_array(
                self._grid_prog, [(vbo, "4f 2f", "in_seg", "in_corner")], index_buffer=ibo,
                index_element_size=4))
        self._floor_shadow_prog = ctx.program(vertex_shader=_FLOOR_SHADOW_VS,
                                              fragment_shader=_FLOOR_SHADOW_FS)
        self._floor_shadow_vao = ctx.vertex_array(self._floor_shadow_prog,
                                                  [(self._floor_vbo, "2f", "in_xz")])
        #: the contact-shadow texture, filled on the CPU each frame (:func:`shadow_texels`)
        self._shadow_tex = ctx.texture((SHADOW_TEXELS, SHADOW_TEXELS), 1, dtype="f2")
        self._shadow_tex.filter = (_linear(), _linear())
        self._shadow_tex.repeat_x = self._shadow_tex.repeat_y = False
        self._floor_shadow_prog["u_shadow"].value = 1
        for prog in (self._floor_prog, self._grid_prog):
            prog["u_floor_col"].value = tuple(FLOOR)
            prog["u_bg_col"].value = tuple(BACKGROUND)
        self._groups: list[list] = []   # (vao, instance buffer, capacity)
        self._mesh_res: list[object] = []
        self._skin_prog = ctx.program(vertex_shader=_SKIN_VS, fragment_shader=_SKIN_FS)
        for name, (_, colour) in zip(("u_map_lo", "u_map_mid", "u_map_hi"),
                                     SKIN_CORRECTION_MAP, strict=True):
            self._skin_prog[name].value = tuple(colour)
        self._depth_prog = ctx.program(vertex_shader=_DEPTH_VS, fragment_shader=_DEPTH_FS)
        self._skin: tuple | None = None     # (vao, position, normal, correction buffers)

    def load_skin(self, faces: np.ndarray, n_vertices: int) -> None:
        """Prepare the skin: ``faces`` ``[T, 3]`` (counter-clockwise seen from outside)
        over ``n_vertices`` vertices whose positions, normals and corrections every
        :attr:`FrameInput.skin` then uploads (dynamic buffers, written each frame)."""
        self._release_skin()
        ctx = self.ctx
        faces = np.ascontiguousarray(faces, dtype=np.int32)
        if faces.ndim != 2 or faces.shape[1] != 3 or (faces.size and (
                faces.min() < 0 or faces.max() >= n_vertices)):
            raise MusclemotionError("skin faces must be [T, 3] indices of its vertices")
        n = int(n_vertices)
        pos = ctx.buffer(reserve=12 * n, dynamic=True)
        nrm = ctx.buffer(reserve=12 * n, dynamic=True)
        corr = ctx.buffer(np.zeros(n, np.float32).tobytes(), dynamic=True)
        ibo = ctx.buffer(faces.tobytes())
        vao = ctx.vertex_array(self._skin_prog, [(pos, "3f", "in_pos"),
                                                 (nrm, "3f", "in_normal"),
                                                 (corr, "1f", "in_corr")],
                               index_buffer=ibo, index_element_size=4)
        depth_vao = ctx.vertex_array(self._depth_prog, [(pos, "3f", "in_pos")],
                                     index_buffer=ibo, index_element_size=4)
        self._skin = (vao, pos, nrm, corr, ibo, depth_vao, n)

    def _draw_skin(self, skin: SkinInput, view: bytes, proj: bytes) -> None:
        """Draw the skin: opaque, or blended over what is drawn (a depth-only pass first,
        so only its nearest surface is blended: no sorting, no order artefacts)."""
        import moderngl
        if self._skin is None:
            raise MusclemotionError("FrameInput.skin needs GLRenderer.load_skin first")
        vao, pos, nrm, corr, _, depth_vao, n = self._skin
        p = np.asarray(skin.positions)
        if p.shape != (n, 3):
            raise MusclemotionError(f"skin positions must be [{n}, 3], got {list(p.shape)}")
        pos.write(np.ascontiguousarray(p, dtype=np.float32))
        nrm.write(np.ascontiguousarray(skin.normals, dtype=np.float32))
        sp = self._skin_prog
        sp["u_view"].write(view)
        sp["u_proj"].write(proj)
        sp["u_col"].value = tuple(float(c) for c in skin.colour)
        half = 0.0
        if skin.correction is not None:
            corr.write(np.ascontiguousarray(skin.correction, dtype=np.float32))
            half = max(float(skin.correction_half_mm), 1e-6)
        sp["u_half_mm"].value = half
        alpha = float(min(max(skin.opacity, 0.0), 1.0))
        sp["u_alpha"].value = alpha
        ctx = self.ctx
        if alpha >= 1.0:
            vao.render(moderngl.TRIANGLES)
            return
        fbo = self._scene_fbo
        dp = self._depth_prog                               # depth of the nearest surface
        dp["u_view"].write(view)                            # only, into the depth buffer
        dp["u_proj"].write(proj)                            # alone (colour left as it is)
        self._depth_fbo.use()
        depth_vao.render(moderngl.TRIANGLES)
        fbo.use()
        ctx.enable(moderngl.BLEND)
        fbo.depth_mask = False
        ctx.depth_func = "<="
        ctx.blend_func = (moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA,
                          moderngl.ZERO, moderngl.ONE)       # the image's alpha stays 1
        vao.render(moderngl.TRIANGLES)
        ctx.disable(moderngl.BLEND)
        ctx.depth_func = "<"
        fbo.depth_mask = True

    def _release_skin(self) -> None:
        if self._skin is not None:
            for r in self._skin[:6]:
                r.release()
            self._skin = None

    def load_meshes(self, meshes: Sequence[Mesh]) -> None:
        """Upload the meshes; :attr:`FrameInput.instances` then follows this order."""
        self._release_meshes()
        ctx = self.ctx
        for mesh in meshes:
            verts = np.hstack([np.asarray(mesh.vertices, np.float32),
                               np.asarray(mesh.normals, np.float32)])
            vbo = ctx.buffer(np.ascontiguousarray(verts).tobytes())
            ibo = ctx.buffer(np.ascontiguousarray(mesh.faces, dtype=np.int32).tobytes())
            inst = ctx.buffer(reserve=INSTANCE_FLOATS * 4 * 16, dynamic=True)
            vao = ctx.vertex_array(
                self._mesh_prog,
                [(vbo, "3f 3f", "in_pos", "in_normal"),
                 (inst, "3f 3f 3f 3f 3f 4f/i", "i_r0", "i_r1", "i_r2", "i_t", "i_s", "i_col")],
                index_buffer=ibo, index_element_size=4)
            self._groups.append([vao, inst, 16])
            self._mesh_res += [vbo, ibo]

    def draw(self, frame: FrameInput, channels: int = 3) -> np.ndarray:
        """Render ``frame``; returns ``[height, width, channels]`` uint8, rows top first:
        RGB (``channels=3``) or RGBA with alpha 255 (``channels=4``: read back four times
        faster by Mesa, which stores RGBA, so videos use it)."""
        return self.collect(self.submit(frame), channels)

    def submit(self, frame: FrameInput) -> bool:
        """Issue every GL command for ``frame`` without reading back; returns the token
        :meth:`collect` needs (whether FXAA ran).  (Two renderers on one
        context can interleave submit/collect; measured here, under load, it gave no
        clear gain, so :func:`~musclemotion.render.video.render_frames` does not.)"""
        import moderngl
        ctx = self.ctx
        if len(frame.instances) != len(self._groups):
            raise MusclemotionError("one instance array per loaded mesh is needed")
        rect = self._draw_shadows(frame) if frame.floor_y is not None else None
        self._scene_fbo.use()
        ctx.viewport = (0, 0, self.width, self.height)
        ctx.clear(*BACKGROUND, 1.0, depth=1.0)
        ctx.disable(moderngl.CULL_FACE)
        ctx.front_face = "cw"                       # the image is drawn upside down
        view = np.ascontiguousarray(frame.view.T, dtype=np.float32).tobytes()  # column-major
        flipped = np.diag([1.0, -1.0, 1.0, 1.0]) @ frame.proj
        proj = np.ascontiguousarray(flipped.T, dtype=np.float32).tobytes()
        if rect is not None:   # the floor is background: drawn first, no depth test/write
            ctx.disable(moderngl.DEPTH_TEST)
            centre = tuple(float(c) for c in frame.floor_centre)
            cell = 2.0 * GRID_STEP_M                   # snapped to major lines: they stay put
            origin = tuple(cell * round(c / cell) for c in centre)
            for prog in (self._floor_prog, self._grid_prog):
                prog["u_view"].write(view)
                prog["u_proj"].write(proj)
                prog["u_centre"].value = centre
                prog["u_origin"].value = origin
                prog["u_floor_y"].value = float(frame.floor_y)
                prog["u_half"].value = FLOOR_HALF_M
            self._floor_prog["u_darken"].value = 0.0
            self._floor_vao.render(moderngl.TRIANGLES)
            ctx.enable(moderngl.BLEND)                 # grid lines over it, anti-aliased
            ctx.blend_func = (moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA,
                              moderngl.ZERO, moderngl.ONE)     # the image's alpha stays 1
            for vao, darken in zip(self._grid_vaos, GRID_DARKEN, strict=True):
                self._grid_prog["u_darken"].value = darken
                vao.render(moderngl.TRIANGLES)
            sp = self._floor_shadow_prog               # the contact shadow multiplies it
            sp["u_view"].write(view)
            sp["u_proj"].write(proj)
            sp["u_shadow_rect"].value = rect
            sp["u_floor_y"].value = float(frame.floor_y)
            sp["u_centre"].value = centre
            sp["u_half"].value = FLOOR_HALF_M
            self._shadow_tex.use(1)
            ctx.blend_func = moderngl.ZERO, moderngl.SRC_COLOR
            self._floor_shadow_vao.render(moderngl.TRIANGLE_STRIP)
            ctx.disable(moderngl.BLEND)
        ctx.enable(moderngl.DEPTH_TEST)
        if self.cull:
            ctx.enable(moderngl.CULL_FACE)
        skin = frame.skin
        if skin is not None and skin.opacity >= 1.0:   # opaque: first, it hides the rest
            self._draw_skin(skin, view, proj)
        mp = self._mesh_prog
        mp["u_view"].write(view)
        mp["u_proj"].write(proj)
        for group, inst in zip(self._groups, frame.instances, strict=True):
            n = int(inst.shape[0])
            if n == 0:
                continue
            vao, buf, cap = group
            if n > cap:
                buf.orphan(INSTANCE_FLOATS * 4 * n)
                group[2] = n
            buf.write(np.ascontiguousarray(inst, dtype=np.float32).tobytes())
            vao.render(moderngl.TRIANGLES, instances=n)
        if skin is not None and skin.opacity < 1.0:    # see-through: over everything
            self._draw_skin(skin, view, proj)
        ctx.disable(moderngl.CULL_FACE)
        if self._resolve_fbo is not None:
            ctx.copy_framebuffer(self._resolve_fbo, self._scene_fbo)
        ctx.disable(moderngl.DEPTH_TEST)
        tiles = self._clip_tiles(frame.aa_tiles) if self.aa == "fxaa" else None
        if tiles is None or not len(tiles):
            return False
        # FXAA: the frame is copied (a memory copy in Mesa), then anti-aliased tile by tile
        ctx.copy_framebuffer(self._out_fbo, self._scene_fbo)
        if len(tiles) > self._tile_cap:
            self._tile_cap = len(tiles)
            self._tile_buf.orphan(16 * self._tile_cap)
        self._tile_buf.write(tiles.tobytes())
        self._out_fbo.use()
        ctx.viewport = (0, 0, self.width, self.height)
        self._colour_tex.use(0)
        self._post_vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=len(tiles))
        return True

    def collect(self, anti_aliased: bool, channels: int = 3) -> np.ndarray:
        """Read back the frame :meth:`submit` issued (``anti_aliased``: what it returned):
        ``[height, width, channels]`` uint8 (``channels`` 3: RGB, 4: RGBA)."""
        if channels not in (3, 4):
            raise MusclemotionError("channels must be 3 (RGB) or 4 (RGBA)")
        src = (self._out_fbo if anti_aliased else
               self._resolve_fbo if self._resolve_fbo is not None else self._scene_fbo)
        buf = bytearray(self.width * self.height * channels)
        src.read_into(buf, components=channels, alignment=1)
        return np.frombuffer(buf, dtype=np.uint8).reshape(self.height, self.width, channels)

    def _clip_tiles(self, tiles) -> np.ndarray:
        """``[K, 4]`` float32 pixel rectangles (x0, y0, x1, y1) clipped to the image, empty
        ones dropped; the whole image when ``tiles`` is None."""
        if tiles is None:
            return np.array([[0, 0, self.width, self.height]], np.float32)
        t = np.asarray(tiles, dtype=np.float32).reshape(-1, 4)
        t = np.clip(t, 0.0, np.array([self.width, self.height] * 2, np.float32))
        t[:, :2], t[:, 2:] = np.floor(t[:, :2]), np.ceil(t[:, 2:])
        return np.ascontiguousarray(t[(t[:, 2] > t[:, 0]) & (t[:, 3] > t[:, 1])])

    def _draw_shadows(self, frame: FrameInput) -> tuple[float, float, float, float]:
        """Fill the shadow texture with the casters' blobs (:func:`shadow_texels`); returns
        the rectangle it covers on the floor as (x0, z0, 1/width, 1/depth), metres."""
        c = np.asarray(frame.casters, dtype=np.float32).reshape(-1, 4)
        reach = shadow_reach(c, float(frame.floor_y))
        seen = reach > 0
        c, reach = c[seen][:MAX_CASTERS], reach[seen][:MAX_CASTERS]
        if len(c):
            lo = (c[:, [0, 2]] - reach[:, None]).min(axis=0)
            hi = (c[:, [0, 2]] + reach[:, None]).max(axis=0)
        else:
            lo = hi = np.zeros(2)
        size = np.maximum(hi - lo, 0.25)                # a rectangle: no floor wasted
        mid = 0.5 * (lo + hi)
        x0, z0 = float(mid[0] - size[0] / 2), float(mid[1] - size[1] / 2)
        rect = (x0, z0, 1.0 / float(size[0]), 1.0 / float(size[1]))
        texels = shadow_texels(c, float(frame.floor_y), rect)
        self._shadow_tex.write(texels.astype(np.float16).tobytes())   # the texture's half floats
        return rect

    def _release_meshes(self) -> None:
        for vao, inst, _ in self._groups:
            vao.release()
            inst.release()
        for r in self._mesh_res:
            r.release()
        self._groups, self._mesh_res = [], []

    def close(self) -> None:
        """Free the GL objects and the context."""
        self._release_meshes()
        self._release_skin()
        self.ctx.release()

    def __enter__(self) -> GLRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def shadow_reach(casters: np.ndarray, floor_y: float) -> np.ndarray:
    """``[K]`` radius (metres, on the floor) of each caster's shadow blob, 0 where it is
    too faint to see.  ``casters`` ``[K, 4]``: x, y, z (metres) and blob radius (metres).

    A caster at height ``h`` above the floor casts ``k exp(-|d|^2)``, ``d`` the distance
    in units of ``r = radius + h / 4`` and ``k = 0.3 exp(-1.8 h)``; it is cut where that
    falls to :data:`SHADOW_MIN`.  (:func:`shadow_texels` computes the same.)"""
    c = np.asarray(casters, dtype=np.float64).reshape(-1, 4)
    h = np.maximum(c[:, 1] - floor_y, 0.0)
    r = c[:, 3] + 0.25 * h
    k = 0.3 * np.exp(-1.8 * h)
    d = np.sqrt(np.maximum(np.log(np.maximum(k, 1e-30) / SHADOW_MIN), 0.0))
    return np.where(r > 0, d * r, 0.0)


def shadow_texels(casters: np.ndarray, floor_y: float,
                  rect: tuple[float, float, float, float],
                  texels: int = SHADOW_TEXELS) -> np.ndarray:
    """The contact-shadow texture: ``[texels, texels]`` float32 shadow strength, rows
    along z (row 0 at ``z0``), columns along x, sampled at the texel centres of
    ``rect`` = (x0, z0, 1/width, 1/depth) metres on the floor.

    Each caster ``[K, 4]`` (x, y, z, blob radius, metres) adds ``k exp(-|d|^2)`` as in
    :func:`shadow_reach`, over the square of half-side ``reach`` around it (where its blob
    has fallen to :data:`SHADOW_MIN` along the axes).  A Gaussian over a square is
    separable, so the sum over casters is one ``[texels, K] @ [K, texels]`` product
    (about 0.1 ms a frame; splatting the blobs as quads into a half-float texture cost
    llvmpipe 1.1-1.3 ms a frame of CPU, and rounded the sum to half floats blob by blob)."""
    c = np.asarray(casters, dtype=np.float32).reshape(-1, 4)
    x0, z0, inv_w, inv_d = (float(v) for v in rect)
    h = np.maximum(c[:, 1] - np.float32(floor_y), np.float32(0.0))
    r = c[:, 3] + np.float32(0.25) * h
    k = np.float32(0.3) * np.exp(np.float32(-1.8) * h)
    d = np.sqrt(np.maximum(np.log(np.maximum(k, np.float32(1e-30)) / np.float32(SHADOW_MIN)),
                           np.float32(0.0)))[:, None]
    r = np.maximum(r, np.float32(1e-9))[:, None]
    t = (np.arange(texels, dtype=np.float32) + np.float32(0.5)) / np.float32(texels)
    ux = (np.float32(x0) + t / np.float32(inv_w) - c[:, 0:1]) / r        # [K, texels]
    uz = (np.float32(z0) + t / np.float32(inv_d) - c[:, 2:3]) / r
    gx = np.where(np.abs(ux) < d, np.exp(-ux * ux), np.float32(0.0))
    gz = np.where(np.abs(uz) < d, np.exp(-uz * uz), np.float32(0.0))
    return np.ascontiguousarray((gz.T * k) @ gx, dtype=np.float32)       # [z, x]


def _floor_geometry() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The floor patch around its (grid-snapped) origin, metres in (x, z): triangles of a
    grid of FLOOR_CELL_M cells over +-FLOOR_HALF_M (``[6 n, 2]``), and the minor and
    major grid lines (every GRID_STEP_M, majors every second one) as segments one cell
    long (``[m, 4]``: x0, z0, x1, z1), so that the per-vertex fog follows the distance
    closely enough."""
    n = int(round(2 * FLOOR_HALF_M / FLOOR_CELL_M))
    t = np.linspace(-FLOOR_HALF_M, FLOOR_HALF_M, n + 1)
    xx, zz = np.meshgrid(t, t, indexing="ij")
    grid = np.stack([xx, zz], -1)                                    # [n+1, n+1, 2]
    a, b = grid[:-1, :-1], grid[1:, :-1]
    c, d = grid[:-1, 1:], grid[1:, 1:]
    tris = np.stack([a, c, b, b, c, d], axis=2).reshape(-1, 2)
    k = int(round(2 * FLOOR_HALF_M / GRID_STEP_M))
    lines = np.linspace(-FLOOR_HALF_M, FLOOR_HALF_M, k + 1)           # line positions
    major = np.arange(k + 1) % 2 == 0                                 # origin on a major
    out = []
    for sel in (~major, major):
        pos = lines[sel]
        p0, p1 = np.meshgrid(pos, t[:-1], indexing="ij"), np.meshgrid(pos, t[1:],
                                                                       indexing="ij")
        along_z = np.stack([np.stack(p0, -1), np.stack(p1, -1)], axis=2)  # x fixed
        along_x = along_z[..., ::-1]                                      # z fixed
        out.append(np.concatenate([along_z.reshape(-1, 4), along_x.reshape(-1, 4)]))
    return tris.astype(np.float32), out[0].astype(np.float32), out[1].astype(np.float32)


def _linear() -> int:
    import moderngl
    return moderngl.LINEAR
