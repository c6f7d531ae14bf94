"""glTF 2.0 export of a :class:`~musclemotion.geometry.scene.Scene`: the animated skeleton
as a skin, the bones skinned rigidly to it, and every muscle and tendon part as its own
node animated by translation / rotation / scale tracks.

What the file holds (metres, seconds, Y up, right-handed, as the scene):

* **Skeleton** -- one joint node per scene joint (``"root"`` and one per ASF bone, named
  as in the ASF file).  ASF bone *i* rotates about its *start* (its parent's end), so its
  node sits at the bone's start with the bone's global rotation: world matrix
  ``[R_i | start_i]``.  Its local TRS is ``R_p^T R_i`` and ``R_p^T (start_i - start_p)``
  relative to its parent *p* (the root: its rotation and position).  A bone whose end
  point is not the start of a child gets an extra end node ``"<bone>_end"`` (like a BVH
  End Site), so every scene joint position is the origin of a node.  All these nodes are
  the joints of one skin.  The skin's **rest (bind) pose** is the ASF rest pose: every
  joint rotation the identity, every local offset its first-frame value (the root at its
  first-frame position); the inverse bind matrices are its inverses.
* **Animation** -- one animation (named after the scene title, else ``"motion"``) with
  a shared time accessor (the scene's ``times_s``, seconds), a rotation track per
  joint, a translation track on the root (and on any joint whose offset changes, e.g. an
  ``l`` channel), and translation / rotation / scale tracks on every animated part node.
  Keys are the exported frames themselves (LINEAR; part tracks may drop the frames
  their neighbours interpolate within budget, see below), so sampling at a key time
  gives that frame exactly (to float32; the key times are float32 seconds too, so a
  client asking for ``f / fps`` in float64 may land up to one float32 step, ~0.5 us at
  8 s, past the key).  Tracks whose value never changes are dropped
  (``keep_constant_tracks=False``) -- the node's default TRS carries the value.  Node
  defaults are the **first frame**, so a viewer that does not play the animation shows
  frame 0 consistently for all parts.
* **Rigid parts** (``part.joint`` set: bones, sticks) whose transform is a fixed offset
  from their joint's node (checked over all frames to 1e-6 m) are skinned to that joint
  with weight 1 (their vertices in the bind pose).  Otherwise they are animated like
  muscles.
* **Muscle and tendon parts** -- one node each, named after the part with ``/`` written
  ``-`` (``"muscle-right-biceps_long-0"``: three.js strips ``/`` from names), with the
  part's name, layer, tissue, side, muscle, segment and (body) region in the node's
  ``extras``.  Parts with the same mesh share one glTF mesh (unit spheres, cylinders,
  cones).  A rotation
  with determinant -1 (a mirrored part) is written as a rotation and a negative x scale;
  a frame whose "rotation" is not orthonormal (a zero-length tendon piece) as an
  orthonormal rotation with scale 0 on the collapsed axes (same vertices).
* **Small files** -- a part hangs under the joint node (if any) in whose frame its
  translation and/or rotation is constant (a tendon anchored on a bone), so those tracks
  are dropped; a part whose translation its rotation and scale carry from a point fixed on
  a bone (a straight belly on a rigid tendon: ``t = o_j + R_j (p + Q (u + S c))``,
  :func:`_pivot_fit`) hangs there as a pivot node (rotation track) over a scale node
  (its scale) over its mesh node (the part's name and extras, at ``c``), with no
  translation track; any other changing translation is carried by morph targets
  (:func:`_translation_morph`): a ``"<part>-move"`` node at a constant point of the frame
  where the translation stays nearest one (rotation and scale) over the mesh node
  at a constant offset, its mesh displaced by up to three targets of one constant int8
  displacement along a mesh axis each (shared by every mesh of as many vertices), with
  16-bit weights (6 bytes a frame, not 12); a scale that changes on one or two axes only
  (a tendon's length) is a morph-target weight (2 bytes a frame, not 12; node ``weights``
  hold the first frame; every weight is in [0, 1], as Blender keeps shape keys there); any
  other changing scale (a belly's, on all three axes) rides on stretch targets
  (:func:`_scale_morph`): the node's scale stays at the smallest ``b`` and one target per
  group of axes that stretch alike adds ``G (v . e_a) e_a`` (``G`` one of
  :data:`SCALE_MORPH_GAINS`, shared by every part of that mesh), with NORMAL deltas that
  keep the played-back normals within :data:`SCALE_MORPH_NORMAL_DEG` of a scale track's
  (exact for up to two groups; else the part keeps its scale track) and 16-bit weights
  ``(s / b - 1) / G`` (on a pivot, the offset the scale moves rides on constant
  displacement targets as a translation does; every target of such a mesh has NORMAL
  deltas, zero where it only moves it); a part's rotations are normalized int16 (8
  bytes, not 16) when that moves none of its vertices by more than ``quantize_m``
  (default :data:`QUANTIZE_BUDGET_M`, 8e-6 m) in any frame (measured on every vertex;
  each frame's budget less that frame's weight rounding), even for a client that uses
  the quaternion without renormalising; identical tracks share one accessor and
  sampler. Joint rotations, and those of animated bones other parts hang under, are
  always float32 (an animated bone no
  other part is fixed on, e.g. a vertebra, is treated as a part). A part's tracks keep
  only the frames LINEAR playback needs (:func:`_thin_part_tracks`): the rotation (int16
  rounding included) may move a vertex by :data:`ROTATION_SHARE` of ``quantize_m`` less
  the 16-bit weights' rounding that frame (taken first; float32 weights, and no
  translation morph, when it would take more than :data:`MORPH_SHARE`), translation,
  weights and scale share the rest of each frame's budget, each track with its own key
  times (identical key times share one accessor) when that saves bytes; a rigid bone's
  joints and weights share one view per joint. (At 120 fps and 1e-5 m, translations of a
  moving body keep nearly every frame; slow or resampled tracks lose most.)
* **Skin** (the ``skin`` layer, when the scene has one) -- one mesh skinned to the SAME
  joint nodes with its own glTF ``skin`` (the binding's joints in its order, its inverse
  bind matrices; the joint node's world matrix is the contract's ``G_j = [R_j | start_j]``,
  so a client's skinning is exactly our LBS): POSITION = the bind vertices, NORMAL (bind
  normals), TEXCOORD_0 (the template's UVs, v flipped to glTF's top-left origin),
  JOINTS_0 (unsigned byte, or short past 255 joints), WEIGHTS_0 (normalized unsigned
  short, each row summing to exactly 65535).  The muscle- and joint-driven correction
  (final minus LBS) is carried by a few morph targets and a LINEAR ``weights`` track:
  taken to rest space through the inverse of each vertex's blended LBS matrix (clamped:
  where that matrix is ill-conditioned, the heaviest joint's rotation is used instead;
  never more than :data:`MAX_REST_CORRECTION_M`), then truncated by SVD to the smallest
  number of targets (at most ``skin_morphs``) whose largest rest-space error is within
  :data:`MORPH_BUDGET_M`; each vertex then keeps only the targets it needs to stay within
  :data:`SKIN_VERTEX_BUDGET_M`, raised to what all of them leave at the worst vertex (at
  most :data:`SKIN_VERTEX_CAP_M`), or what all of them leave there, the RMS over every
  skin vertex and frame within :data:`SKIN_RMS_BUDGET_M` (:func:`_sparse_supports`, over
  orthonormal weights).  Targets are normalized int8 / int16
  (``KHR_mesh_quantization``; each scaled to a largest component of 1, its weights
  carrying the scale), sparse over the vertices that keep them and where they move by
  more than a threshold (:func:`encode_skin_targets`: the stored targets, the weights'
  16-bit rounding and the thinned weights track change the played rest-space skin by at
  most :data:`SKIN_ENCODE_BUDGET_M`, measured); the weights track is normalized uint16
  (core glTF) when that fits.  Morph targets come before skinning in a
  client (as the spec orders), so it plays ``LBS(x_bind + sum_k w_k(t) T_k)``; the node's
  ``extras`` hold the count, the measured rest-space error (largest and RMS) of the
  truncation and of the storing, and the clamped vertices.
* **Materials** -- one PBR metallic-roughness material per tissue (bone ivory, muscle
  red, tendon white, stick grey, skin).
* Normals are normalized int8 (``KHR_mesh_quantization``, declared required; 4 bytes a
  vertex instead of 12, within 0.4 degrees); node defaults and accessor bounds are
  written as the shortest decimals of their float32 values, samplers omit the default
  ``LINEAR``.  Everything else is float32; one buffer.

Formats: ``.glb`` is binary (one file); ``.gltf`` is JSON with the buffer embedded as a
base64 data URI (one file, about a third larger).  The file is written atomically.
"""

from __future__ import annotations

import base64
import functools
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..atomic import atomic_path
from ..errors import MusclemotionError
from ..geometry.scene import LAYERS, Part, Scene

#: base colour (linear RGBA) and roughness of each tissue's material
TISSUE_MATERIALS: dict[str, tuple[tuple[float, float, float, float], float]] = {
    "stick": ((0.35, 0.35, 0.38, 1.0), 0.7),
    "bone": ((0.87, 0.80, 0.62, 1.0), 0.6),
    "muscle": ((0.62, 0.07, 0.06, 1.0), 0.5),
    "tendon": ((0.92, 0.91, 0.86, 1.0), 0.4),
    "skin": ((0.73, 0.48, 0.36, 1.0), 0.55),
}

#: a rigid part is skinned when its offset from its joint varies by at most this (metres)
RIGID_TOLERANCE_M = 1e-6
#: a track is dropped as constant when it varies by at most this (metres / unit quaternion)
CONSTANT_TOLERANCE = 1e-9

#: default budget (metres) for storing a part's rotations as int16: 8e-6 m of the 1e-5 m
#: the export promises; the rest (measured at most ~1e-6 m on real takes) is float32
#: rounding of the node chain
QUANTIZE_BUDGET_M = 8e-6
#: the share of that budget a part's rotation may take (int16 rounding and dropped keys);
#: its translation and scale tracks share what it leaves
ROTATION_SHARE = 0.9

#: the most of the budget the 16-bit rounding of a part's morph weights may take (else its
#: weights are float32, and a translation is not made a morph)
MORPH_SHARE = 0.25

#: the skin's morph targets: the largest rest-space error (metres) the SVD truncation
#: may leave (a client's float32 and 16-bit weights add a little more)
MORPH_BUDGET_M = 1.0e-3
#: default and largest number of skin morph targets: the sample's closer bind (909 of 13380
#: skin vertices anchored to muscles) leaves 3.9 mm at 32 targets, 2.2 at 40, 0.71 at 64
#: (1000 frames, fast); with ``--skin-quality high`` (7,296 vertices moved) 2.49 mm at
#: 64, 1.32 at 80, 0.85 at 96, 0.39 at 128 (rest space).  Stored sparse as int8 / int16
#: (:func:`encode_skin_targets`) a tail target costs a few kB; 128 influences stay well
#: within WebGL 2's minimum of 256 vertex uniform vectors (three.js keeps one a target)
MAX_SKIN_MORPHS = 128
#: a vertex whose blended LBS matrix has a condition number above this is taken to rest
#: space by its heaviest joint's rotation instead (the blend nearly collapses there)
MAX_LBS_CONDITION = 10.0
#: a vertex whose blended LBS matrix ever has a Frobenius condition number above this
#: (3 for a rotation) is written with its weights moved towards its heaviest joint
#: (:func:`export_skin_weights`), so that the correction skins back from rest space
#: (CMU 05_02's armpits: the humerus half turned against the thorax, singular values
#: down to 0.03, 44 mm of the correction across them out of reach: played back 27.7 mm
#: off at the fallback below; 30 re-weights 3 vertices and leaves 12 vertex-frames
#: longer than :data:`MAX_REST_CORRECTION_M`, 8.9 mm off; 10 re-weights 19, none left in
#: fast, but 56 in high, whose correction is longer, 28.2 mm off; 5 re-weights 61 and
#: leaves none in either: high played back within 1.47 mm)
EXPORT_MAX_CONDITION = 5.0
#: a rest-space correction is never longer than this (metres; the sample's real skin
#: needs more than 0.1 m under the armpit, where LBS shrinks what the correction restores)
MAX_REST_CORRECTION_M = 0.25
#: a vertex whose correction never exceeds this (metres) is left out of the targets
MORPH_ACTIVE_M = 1e-5
#: each skin vertex keeps only the morph targets it needs (:func:`_sparse_supports`): its
#: rest-space error may reach this (metres, in every frame), or what all the targets leave
#: there when that is more (CMU 05_02, 1000 frames, fast: 3.64 MB of targets at every
#: vertex they move by 0.1 mm or more, 0.55 MB so; high 5.73 -> 2.01 MB; the played-back
#: RMS rises from 0.02 to about 0.2 mm, the largest error stays the truncation's)
SKIN_VERTEX_BUDGET_M = 1.0e-3
#: ... raised to what all the targets leave at the worst vertex (the file's largest error
#: is that anyway), up to this (metres: 2 mm, measure 12's largest error, less
#: :data:`SKIN_ENCODE_BUDGET_M` and 0.2 mm for a client's float32 and our own storing
#: rounding).  CMU 05_02, 1000 frames, high (127 targets leave 1.54 mm at the worst
#: vertex): 2.01 MB of targets at 1 mm, 1.50 MB so (tau not refined); fast (1.32 mm)
#: 0.54 -> 0.39 MB (tau refined, as is the 1.44 MB high reaches so)
SKIN_VERTEX_CAP_M = 1.6e-3
#: ... and the root mean square of those errors over every skin vertex and frame (as
#: measure 12 takes it) may reach this (metres): else the vertex budget is cut until it
#: does
SKIN_RMS_BUDGET_M = 0.3e-3
#: the most (metres, rest space, any vertex in any frame) that storing the skin's targets
#: as normalized int8 / int16 over the vertices where they matter
#: (:func:`encode_skin_targets`), rounding their weights to 16 bits and thinning their
#: weights track may move a played vertex on top of the truncation (:data:`MORPH_BUDGET_M`,
#: :func:`_sparse_supports`); up to three quarters of it go to the targets, what they
#: leave to the weights (CMU 05_02, 1000 frames, fast: 0.061 mm to the targets, 0.099 mm
#: to the 16-bit rounding, measured over every frame and vertex: 1e-4 m left the weights
#: float32, 0.26 MB more)
SKIN_ENCODE_BUDGET_M = 2.0e-4

#: bisection steps (in log space) refining the storing threshold ``tau`` of
#: :func:`encode_skin_targets` between the halving's last two values
TAU_REFINE_STEPS = 3

_FLOAT, _BYTE, _UBYTE, _SHORT, _USHORT, _UINT = 5126, 5120, 5121, 5122, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def write_gltf(scene: Scene, path: str | os.PathLike[str], *,
               layers: Sequence[str] | None = None,
               keep_constant_tracks: bool = False,
               quantize_m: float | None = QUANTIZE_BUDGET_M,
               skin_morphs: int = MAX_SKIN_MORPHS) -> None:
    """Write ``scene`` to ``path`` (``.glb`` binary, or ``.gltf`` with embedded buffer).

    ``layers``: which layers' parts to include (names from
    :data:`~musclemotion.geometry.scene.LAYERS`; ``None`` = all).  The skeleton skin and
    its animation are always written.  ``keep_constant_tracks``: write a track even when
    its value never changes.  ``quantize_m``: a part's rotation track is stored as
    normalized int16 (8 instead of 16 bytes a frame) when that moves none of its vertices
    by more than this many metres in any frame; ``None`` keeps every rotation float32.
    ``skin_morphs``: at most this many morph targets for the skin's correction (0: none,
    plain skinning; 8 suits clients that morph only the glTF minimum of 8 attributes).
    Raises :class:`~musclemotion.errors.MusclemotionError` for
    an unknown suffix or layer, non-finite numbers, or times that do not increase.
    """
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in (".glb", ".gltf"):
        raise MusclemotionError(f"glTF output must end in .glb or .gltf, not {suffix!r}",
                                file=path)
    gltf = _build(scene, layers, keep_constant_tracks, path, quantize_m=quantize_m,
                  skin_morphs=skin_morphs)
    with atomic_path(path) as tmp:
        if suffix == ".glb":
            gltf.save_binary(str(tmp))
        else:
            gltf.save_json(str(tmp))


def scene_to_gltf(scene: Scene, *, layers: Sequence[str] | None = None,
                  keep_constant_tracks: bool = False,
                  quantize_m: float | None = QUANTIZE_BUDGET_M,
                  embed: bool = False, skin_morphs: int = MAX_SKIN_MORPHS) -> object:
    """The ``pygltflib.GLTF2`` document :func:`write_gltf` writes (buffer as binary blob,
    or as a base64 data URI when ``embed``)."""
    return _build(scene, layers, keep_constant_tracks, None, embed=embed,
                  quantize_m=quantize_m, skin_morphs=skin_morphs)


# ----------------------------------------------------------------------------------------
# building blocks


class _Buffer:
    """Collects binary chunks, buffer views and accessors of one glTF buffer."""

    def __init__(self, gltf: object) -> None:
        self.gltf = gltf
        self.chunks: list[bytes] = []
        self.size = 0
        self.shared: dict[tuple[bytes, str, int, bool, bool], int] = {}
        self.pool: int | None = None
        self.pool_start = 0

    def _pad(self) -> None:
        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad

    def start_pool(self) -> None:
        """From now on, accessors without a target share one buffer view (animation data:
        one view instead of one per accessor keeps the JSON small)."""
        import pygltflib as g
        self._pad()
        self.gltf.bufferViews.append(g.BufferView(buffer=0, byteOffset=self.size,
                                                  byteLength=0))
        self.pool, self.pool_start = len(self.gltf.bufferViews) - 1, self.size

    def view(self, data: bytes, target: int | None = None) -> int:
        import pygltflib as g
        self._pad()
        self.gltf.bufferViews.append(g.BufferView(buffer=0, byteOffset=self.size,
                                                  byteLength=len(data), target=target))
        self.chunks.append(data)
        self.size += len(data)
        return len(self.gltf.bufferViews) - 1

    def accessor(self, array: np.ndarray, kind: str, *, target: int | None = None,
                 minmax: bool = False, component: int = _FLOAT, normalized: bool = False,
                 shared: bool = False) -> int:
        """Add ``array`` ([N] or [N, k]) as one accessor of type ``kind`` (SCALAR, VEC3...).

        ``shared``: reuse an identical accessor added before with ``shared`` (animation
        outputs: e.g. the three triceps heads share their distal tendon pieces)."""
        import pygltflib as g
        dtype = {_FLOAT: np.float32, _UBYTE: np.uint8, _USHORT: np.uint16,
                 _UINT: np.uint32, _SHORT: np.int16}[component]
        a = np.ascontiguousarray(array, dtype=dtype)
        data = a.tobytes()
        key = (data, kind, component, normalized, minmax)
        if shared and key in self.shared:
            return self.shared[key]
        count = a.shape[0]
        flat = a.reshape(count, -1)
        if self.pool is not None and target is None:  # inside the pooled view
            self._pad()
            view, offset = self.pool, self.size - self.pool_start
            self.chunks.append(data)
            self.size += len(data)
            self.gltf.bufferViews[view].byteLength = self.size - self.pool_start
        else:
            view, offset = self.view(data, target), 0
        acc = g.Accessor(bufferView=view, byteOffset=offset or None, componentType=component,
                         count=count, type=kind, normalized=True if normalized else None)
        if minmax:
            acc.min = _short(flat.min(axis=0), dtype)
            acc.max = _short(flat.max(axis=0), dtype)
        self.gltf.accessors.append(acc)
        if shared:
            self.shared[key] = len(self.gltf.accessors) - 1
        return len(self.gltf.accessors) - 1

    def normals(self, n: np.ndarray) -> int:
        """Unit normals ``[V, 3]`` as a NORMAL accessor of normalized int8 (KHR_mesh_
        quantization: 4 bytes a vertex, padded, instead of 12; within half a step, 1/254,
        of each component, about 0.4 degrees)."""
        return self.int8_vectors(n)

    def int8_vectors(self, n: np.ndarray) -> int:
        """Vectors ``[V, 3]`` with components in ``[-1, 1]`` (normals, morph normal
        deltas) as a vertex accessor of normalized int8, rounded to nearest
        (KHR_mesh_quantization)."""
        import pygltflib as g
        q = np.zeros((len(n), 4), np.int8)
        q[:, :3] = np.clip(np.round(np.asarray(n, np.float64) * 127.0), -127, 127)
        view = self.view(q.tobytes(), _ARRAY_BUFFER)
        self.gltf.bufferViews[view].byteStride = 4
        self.gltf.accessors.append(g.Accessor(bufferView=view, componentType=_BYTE,
                                              count=len(n), type="VEC3", normalized=True))
        for ext in ("extensionsUsed", "extensionsRequired"):
            if "KHR_mesh_quantization" not in getattr(self.gltf, ext):
                getattr(self.gltf, ext).append("KHR_mesh_quantization")
        return len(self.gltf.accessors) - 1

    def blob(self) -> bytes:
        data = b"".join(self.chunks)
        return data + b"\0" * ((-len(data)) % 4)


@dataclass
class _Track:
    """One node's animated property over all frames."""

    node: int
    path: str           # "translation" | "rotation" | "scale" | "weights"
    values: np.ndarray  # [F, 3], [F, 4] (rotation: float, or int16 normalized), [F, k]
    keys: np.ndarray | None = None  # the frames kept as keys (None: every frame)


@functools.lru_cache(maxsize=1)
def _node_with_weights() -> type:
    """pygltflib's Node plus the glTF ``weights`` property it lacks (a node's default
    morph weights: here the first frame's, so a viewer not playing shows frame 0)."""
    import dataclasses

    import pygltflib as g
    from dataclasses_json import dataclass_json

    @dataclass_json
    @dataclasses.dataclass
    class NodeWithWeights(g.Node):
        weights: list[float] | None = None

    return NodeWithWeights


def _quats(rot: np.ndarray) -> np.ndarray:
    """``[F, ..., 3, 3]`` rotation matrices -> ``[F, ..., 4]`` unit quaternions (x, y, z, w),
    signs chosen so consecutive frames are on the same hemisphere (smooth slerp)."""
    from scipy.spatial.transform import Rotation
    shape = rot.shape[:-2]
    q = Rotation.from_matrix(rot.reshape(-1, 3, 3)).as_quat().reshape(*shape, 4)
    if q.shape[0] > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
        q[1:] *= flips[..., None]
    return q


def _short(values, dtype: type = np.float32) -> list[float] | list[int]:
    """``values`` as JSON numbers: float32 in the shortest decimal that reads back as the
    same float32 (about 9 digits instead of 17: a client stores them as float32 anyway),
    integers as ints."""
    a = np.asarray(values).astype(dtype)
    if np.issubdtype(dtype, np.integer):
        return [int(x) for x in a]
    return [float(np.format_float_positional(x, unique=True, trim="-")) if abs(x) >= 1e-4
            or x == 0 else float(np.format_float_scientific(x, unique=True, trim="-"))
            for x in a]


def _is_constant(values: np.ndarray, tol: float = CONSTANT_TOLERANCE) -> bool:
    return bool(np.all(np.abs(values - values[:1]) <= tol))


def _node_name(name: str, used: set[str]) -> str:
    base = name.replace("/", "-")
    for ch in ".:[]":
        base = base.replace(ch, "_")
    out, k = base, 1
    while out in used:
        k += 1
        out = f"{base}~{k}"
    used.add(out)
    return out


def _check_finite(name: str, *arrays: np.ndarray, path: str | None = None) -> None:
    for a in arrays:
        if not np.all(np.isfinite(a)):
            raise MusclemotionError(f"{name}: non-finite numbers, cannot export to glTF",
                                    file=path)


def _unit_normals(n: np.ndarray) -> np.ndarray:
    n = np.asarray(n, dtype=np.float64)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    bad = length[:, 0] < 1e-12
    n = n / np.where(length < 1e-12, 1.0, length)
    n[bad] = (0.0, 1.0, 0.0)
    return n


# ----------------------------------------------------------------------------------------
# the document


def _build(scene: Scene, layers: Sequence[str] | None, keep_constant: bool,
           path: str | None, *, embed: bool | None = None,
           quantize_m: float | None = QUANTIZE_BUDGET_M,
           skin_morphs: int = MAX_SKIN_MORPHS) -> object:
    import pygltflib as g

    from .. import __version__

    if layers is None:
        layers = LAYERS
    for name in layers:
        if name not in LAYERS:
            raise MusclemotionError(f"unknown layer {name!r} (layers: {', '.join(LAYERS)})",
                                    file=path)
    n_frames = scene.n_frames
    times = np.asarray(scene.times_s, dtype=np.float64)
    if n_frames < 1:
        raise MusclemotionError("the scene has no frames", file=path)
    if n_frames > 1 and not np.all(np.diff(times.astype(np.float32)) > 0):
        raise MusclemotionError("frame times must increase (in float32 seconds)", file=path)
    _check_finite("joints", scene.joint_starts, scene.joint_positions, scene.joint_rotations,
                  times, path=path)

    gltf = g.GLTF2(asset=g.Asset(version="2.0", generator=f"musclemotion {__version__}"))
    buf = _Buffer(gltf)
    used_names: set[str] = set()
    tracks: list[_Track] = []

    def add_track(node: int, prop: str, values: np.ndarray,
                  keys: np.ndarray | None = None) -> None:
        if keep_constant or n_frames > 1 and not _is_constant(values.astype(np.float64)):
            tracks.append(_Track(node, prop, values, keys))

    # ---- skeleton: joint nodes at each bone's start, with its global rotation ----------
    names = tuple(scene.joint_names)
    parents = np.asarray(scene.joint_parents, dtype=int)
    n_joints = len(names)
    if (n_joints == 0 or parents.shape != (n_joints,) or np.any(parents >= n_joints)
            or not np.any(parents < 0)):
        raise MusclemotionError("the scene's joint hierarchy has no root", file=path)
    rot_g = np.asarray(scene.joint_rotations, dtype=np.float64)   # [F, J, 3, 3]
    starts = np.asarray(scene.joint_starts, dtype=np.float64)     # [F, J, 3]
    ends = np.asarray(scene.joint_positions, dtype=np.float64)    # [F, J, 3]
    par = np.where(parents < 0, 0, parents)
    is_root = parents < 0
    rot_p = np.where(is_root[None, :, None, None], np.eye(3), rot_g[:, par])
    start_p = np.where(is_root[None, :, None], 0.0, starts[:, par])
    local_r = np.einsum("fjik,fjil->fjkl", rot_p, rot_g)          # R_p^T R_j
    local_t = np.einsum("fjik,fji->fjk", rot_p, starts - start_p)  # R_p^T (s_j - s_p)
    local_q = _quats(local_r)

    joint_nodes: list[int] = []
    rest_local_t: list[np.ndarray] = []
    node_parent: dict[int, int] = {}
    for j in range(n_joints):
        node = g.Node(name=_node_name(names[j], used_names),
                      translation=[float(x) for x in local_t[0, j]],
                      rotation=[float(x) for x in local_q[0, j]])
        gltf.nodes.append(node)
        idx = len(gltf.nodes) - 1
        joint_nodes.append(idx)
        rest_local_t.append(local_t[0, j])
        if parents[j] >= 0:  # joint j is node j, so a parent after its child is fine
            gltf.nodes[parents[j]].children.append(idx)
            node_parent[idx] = int(parents[j])
        add_track(idx, "rotation", local_q[:, j])
        add_track(idx, "translation", local_t[:, j])

    # end nodes where a joint's position is not the start of one of its children
    end_nodes: list[int] = []
    end_of: list[int] = []
    for j in range(n_joints):
        kids = np.flatnonzero(parents == j)
        if any(np.allclose(starts[:, k], ends[:, j], rtol=0, atol=1e-9) for k in kids):
            continue
        off = np.einsum("fik,fi->fk", rot_g[:, j], ends[:, j] - starts[:, j])
        node = g.Node(name=_node_name(f"{names[j]}_end", used_names),
                      translation=[float(x) for x in off[0]])
        gltf.nodes.append(node)
        idx = len(gltf.nodes) - 1
        gltf.nodes[joint_nodes[j]].children.append(idx)
        node_parent[idx] = joint_nodes[j]
        end_nodes.append(idx)
        end_of.append(j)
        rest_local_t.append(off[0])
        add_track(idx, "translation", off)

    skin_joints = joint_nodes + end_nodes
    # bind pose = ASF rest pose: identity rotations, first-frame offsets
    rest_of = dict(zip(skin_joints, rest_local_t, strict=True))
    bind_t: dict[int, np.ndarray] = {}

    def bind_translation(node: int) -> np.ndarray:
        if node not in bind_t:
            up = node_parent.get(node)
            bind_t[node] = rest_of[node] + (bind_translation(up) if up is not None else 0.0)
        return bind_t[node]

    for node in skin_joints:
        bind_translation(node)
    ibm = np.zeros((len(skin_joints), 4, 4))
    ibm[:] = np.eye(4)
    for k, node in enumerate(skin_joints):
        ibm[k, :3, 3] = -bind_t[node]
    ibm_acc = buf.accessor(ibm.transpose(0, 2, 1).reshape(-1, 16), "MAT4")  # column-major
    scene_roots = [joint_nodes[j] for j in range(n_joints) if parents[j] < 0]
    gltf.skins.append(g.Skin(name="skeleton", joints=skin_joints, skeleton=scene_roots[0],
                             inverseBindMatrices=ibm_acc))

    # ---- materials ---------------------------------------------------------------------
    material_of: dict[str, int] = {}

    def material(tissue: str) -> int:
        if tissue not in material_of:
            colour, rough = TISSUE_MATERIALS.get(tissue, ((0.6, 0.6, 0.6, 1.0), 0.6))
            gltf.materials.append(g.Material(
                name=tissue, pbrMetallicRoughness=g.PbrMetallicRoughness(
                    baseColorFactor=list(colour), metallicFactor=0.0, roughnessFactor=rough)))
            material_of[tissue] = len(gltf.materials) - 1
        return material_of[tissue]

    def indices(faces: np.ndarray, n_vertices: int) -> int:
        comp = _USHORT if n_vertices < 65535 else _UINT
        return buf.accessor(np.asarray(faces).reshape(-1), "SCALAR",
                            target=_ELEMENT_ARRAY_BUFFER, component=comp)

    # ---- parts ---------------------------------------------------------------------------
    parts = [p for p in scene.parts if p.layer in layers]
    mesh_cache: dict[tuple, int] = {}
    base_cache: dict[tuple, tuple[int, int, int, list[int]]] = {}
    stretch_cache: dict[tuple, tuple[int, int]] = {}    # a scale morph's targets
    # accessors whose rows are all one value (translation morph targets, a rigid bone's
    # joints and weights): per value one view, as long as the largest accessor on it,
    # written after the parts
    const_accessors: dict[tuple, list[int]] = {}
    const_rows: dict[tuple, int] = {}
    const_of: dict[tuple, int] = {}

    def constant_rows(row: tuple[int, ...], component: int, normalized: bool, count: int,
                      minmax: bool) -> int:
        """The accessor of ``count`` vertex attribute rows all equal to ``row`` (4 bytes
        a row: VEC3 or VEC4 of (unsigned) bytes)."""
        key = (row, component)                  # normalized or not: the same bytes
        if (key, normalized, count) not in const_of:
            gltf.accessors.append(g.Accessor(
                bufferView=0, componentType=component, count=count,
                type="VEC3" if len(row) == 3 else "VEC4",
                normalized=True if normalized else None,  # bounds of ints: raw values
                min=list(row) if minmax else None, max=list(row) if minmax else None))
            const_of[key, normalized, count] = len(gltf.accessors) - 1
            const_accessors.setdefault(key, []).append(len(gltf.accessors) - 1)
            const_rows[key] = max(const_rows.get(key, 0), count)
        return const_of[key, normalized, count]

    def step_target(axis: int, step: int, count: int) -> int:
        """The accessor of ``count`` vertices all displaced by step ``step`` (mesh units)
        along ``axis``: int8, ``KHR_mesh_quantization``."""
        c, normalized = MORPH_STEPS[step]
        row = [0, 0, 0]
        row[axis] = c
        return constant_rows(tuple(row), _BYTE, normalized, count, True)
    group_nodes: dict[str, int] = {}
    skinned_roots: list[int] = []
    joint_index = {n: i for i, n in enumerate(names)}
    jcomp = _UBYTE if len(skin_joints) < 256 else _USHORT
    # animated bone nodes other parts may hang under: node index, world rotation [F, 3, 3]
    # and translation [F, 3]
    frame_nodes: list[int] = []
    frame_rot: list[np.ndarray] = []
    frame_t: list[np.ndarray] = []
    # their tracks, written float32 and thinned only if no part hangs under them:
    # (node, its first track's index, local translation, rotation, quaternions, scale,
    # vertices)
    frame_data: list[tuple] = []

    anchoring = _anchoring_bones(parts) if n_frames > 1 else set()
    for part in parts:
        _check_finite(part.name, part.translation, part.rotation, part.scale,
                      part.mesh.vertices, path=path)
        extras = {"part": part.name, "layer": part.layer, "tissue": part.tissue,
                  "side": part.side, "muscle": part.muscle, "segment": int(part.segment)}
        if part.joint:
            extras["joint"] = part.joint
        if part.region:
            extras["region"] = part.region
        verts = np.asarray(part.mesh.vertices, dtype=np.float64)
        faces = np.asarray(part.mesh.faces)
        if len(verts) == 0 or len(faces) == 0:
            continue
        rigid = _rigid_offset(part, rot_g, starts, joint_index, verts)
        if rigid is not None:
            j, lin, off = rigid
            bind_v = verts @ lin.T + off + bind_t[joint_nodes[j]]
            bind_n = _unit_normals(np.asarray(part.mesh.normals) @ np.linalg.inv(lin))
            if np.linalg.det(lin) < 0:
                faces = faces[:, ::-1]
            attrs = g.Attributes(
                POSITION=buf.accessor(bind_v, "VEC3", target=_ARRAY_BUFFER, minmax=True),
                NORMAL=buf.normals(bind_n),
                JOINTS_0=(constant_rows((j, 0, 0, 0), _UBYTE, False, len(verts), False)
                          if jcomp == _UBYTE else
                          buf.accessor(np.tile([j, 0, 0, 0], (len(verts), 1)), "VEC4",
                                       target=_ARRAY_BUFFER, component=jcomp)),
                WEIGHTS_0=constant_rows((255, 0, 0, 0), _UBYTE, True, len(verts),
                                        False))  # 1.0 exactly, shared by every bone
            gltf.meshes.append(g.Mesh(name=part.name, primitives=[g.Primitive(
                attributes=attrs, indices=indices(faces, len(verts)),
                material=material(part.tissue))]))
            gltf.nodes.append(g.Node(name=_node_name(part.name, used_names),
                                     mesh=len(gltf.meshes) - 1, skin=0, extras=extras))
            skinned_roots.append(len(gltf.nodes) - 1)
            continue

        # animated part: node TRS = the part's own translation, rotation, scale
        rot, scl = _rotation_and_scale(part, path)
        mirrored = np.linalg.det(rot) < 0
        if np.any(mirrored):
            rot[mirrored] = rot[mirrored] * np.array([-1.0, 1.0, 1.0])  # R @ diag(-1, 1, 1)
            scl[mirrored, 0] *= -1.0
        t = np.asarray(part.translation, dtype=np.float64)
        # an animated bone (e.g. a tibia that slides on the walker knee) is a frame other
        # parts may hang under; its rotation stays float32 so theirs stays exact
        # (only one some other part is fixed on: else it is a part like the others)
        is_frame = (part.layer == "bones" and not np.any(mirrored)
                    and np.allclose(scl, 1.0, rtol=0.0, atol=1e-12)
                    and part.name in anchoring)
        world_rot, world_t = rot.copy(), t.copy()
        extra = (np.stack(frame_rot, axis=1), np.stack(frame_t, axis=1)) if frame_rot \
            else None
        parent, rot, t = _best_parent(rot, t, rot_g, starts, extra)
        thin = quantize_m is not None and n_frames > 1 and not is_frame
        # a scale changing on one or two axes only (a tendon's length) -> morph targets
        axes = _morph_axes(scl, part.mesh.normals) if n_frames > 1 else ()
        node_scale = scl[0].copy()
        if axes:
            node_scale[list(axes)] = scl[:, list(axes)].max(axis=0)
        # a part whose centre rides on a point of a bone (a straight belly): a pivot
        # node there carries the rotation, a child the scale, no translation track
        pivot = (_pivot_fit(world_rot, scl, world_t, rot_g, starts, verts, extra)
                 if thin and not axes and not _is_constant(t) else None)
        # any other changing scale (a belly's) -> morph targets with normal deltas under
        # a constant node scale; on a pivot, the share of the scale that moves the mesh
        # node's offset c, (s / b - 1) c, rides on constant-displacement targets
        smorph = (_scale_morph(scl, part.mesh.normals)
                  if thin and not axes and not _is_constant(scl) else None)
        c_steps: tuple[np.ndarray, tuple[int, ...], tuple[int, ...]] | None = None
        c_still = 0.0
        if smorph is not None and pivot is not None:
            d_c = (scl / smorph.base - 1.0) * pivot[4]
            still = 1e-10 / np.abs(smorph.base)          # (metres, through the node scale)
            c_steps = _morph_steps(d_c, still)
            if c_steps is None:
                smorph = None
            else:
                c_still = float(np.linalg.norm(np.where(
                    np.isin(np.arange(3), c_steps[1]), 0.0, np.ptp(d_c, axis=0) / 2)
                    * np.abs(smorph.base)))
        if smorph is not None:
            node_scale = smorph.base.copy()
        fixed_scale = bool(axes) or smorph is not None    # the node's scale is constant
        node_s = np.broadcast_to(node_scale, scl.shape) if fixed_scale else scl
        # else a changing translation -> morph targets of constant displacements
        move = None
        if thin and pivot is None and not _is_constant(t):
            move = _translation_morph(
                world_rot, world_t, node_s, rot_g, starts, extra,
                only=parent if _is_constant(rot.reshape(n_frames, -1)) else None)
            if move is not None:
                gain = np.stack([_step_value(s) * np.abs(node_s[:, a])
                                 for a, s in zip(move.axes, move.steps, strict=True)], 1)
                if (_rounding_error(move.weights, _axis_gain(gain, [(a,) for a in move.axes]))
                        .max() > MORPH_SHARE * quantize_m):
                    move = None
        shift = np.zeros(3)
        offset: np.ndarray | None = None
        budget = quantize_m
        if pivot is not None:
            parent, rot, p_local, offset, shift, residual = pivot
            t = np.broadcast_to(p_local, t.shape)
            budget = quantize_m - residual - c_still
        if move is not None:
            parent, rot, offset = move.parent, move.rot, move.offset
            t = np.broadcast_to(move.centre, t.shape)
        if parent >= n_joints:                       # under an animated bone's node
            parent_node = frame_nodes[parent - n_joints]
        else:
            parent_node = parent                     # joint j is node j (or -1: none)
        reach_v = verts + shift                      # the vertices about the pivot
        # morph weights in [0, 1] (Blender clamps shape keys to [0, 1] beyond the first
        # frame's): the scale's (a tendon's s / top, a belly's (s / b - 1) / G), then the
        # translation's (or a pivot's offset's); w_gain: metres a unit weight moves a
        # vertex along each mesh axis
        w_cols: list[np.ndarray] = []
        w_gain: list[np.ndarray] = []
        extent = np.abs(verts).max(axis=0)
        for a in axes:
            top = node_scale[a]
            w_cols.append(scl[:, a] / top)
            w_gain.append(np.zeros((n_frames, 3)))
            w_gain[-1][:, a] = top * extent[a]
        if smorph is not None:
            for grp, gain_g, w in zip(smorph.groups, smorph.gains, smorph.weights.T,
                                      strict=True):
                w_cols.append(w)
                w_gain.append(np.zeros((n_frames, 3)))
                w_gain[-1][:, list(grp)] = gain_g * np.abs(node_scale[list(grp)]) \
                    * extent[list(grp)]
        steps: tuple[tuple[int, int], ...] = ()
        mesh_offset = shift
        if move is not None:
            steps = tuple(zip(move.axes, move.steps, strict=True))
            for a, s, w in zip(move.axes, move.steps, move.weights.T, strict=True):
                w_cols.append(w)
                w_gain.append(np.zeros((n_frames, 3)))
                w_gain[-1][:, a] = _step_value(s) * np.abs(node_s[:, a])
        elif c_steps is not None:
            c_base, c_axes, c_idx = c_steps
            steps = tuple(zip(c_axes, c_idx, strict=True))
            mesh_offset = shift + c_base
            for a, s in steps:
                w_cols.append((d_c[:, a] - c_base[a]) / _step_value(s))
                w_gain.append(np.zeros((n_frames, 3)))
                w_gain[-1][:, a] = _step_value(s) * abs(node_scale[a])
        weights = np.stack(w_cols, axis=1) if w_cols else None
        gains = np.stack(w_gain, axis=1) if w_gain else None
        # 16-bit weights' rounding comes off the budget first (the rotation gets its share
        # of the rest); float32 weights when it would take more than MORPH_SHARE
        reserve: float | np.ndarray = 0.0
        w_int16 = False
        if weights is not None and thin:
            reserve = _rounding_error(weights, gains)                    # [F] metres
            w_int16 = float(reserve.max()) <= MORPH_SHARE * budget
            reserve = reserve if w_int16 else 0.0
        q = _quats(rot)
        q_out: np.ndarray = q
        if thin:
            q16 = _quantized_rotations(q, rot, scl, reach_v,
                                       ROTATION_SHARE * (budget - reserve), offset)
            if q16 is not None:
                q_out = q16
        key = (verts.astype(np.float32).tobytes(), faces.astype(np.int64).tobytes(),
               np.asarray(part.mesh.normals, dtype=np.float32).tobytes(), part.tissue, axes)
        if key not in base_cache:      # positions, normals, indices, scale targets
            base = verts.copy()
            base[:, list(axes)] = 0.0
            scale_targets = []
            for a in axes:
                delta = np.zeros_like(verts)
                delta[:, a] = verts[:, a]
                scale_targets.append(buf.accessor(delta, "VEC3", target=_ARRAY_BUFFER,
                                                  minmax=True))
            base_cache[key] = (
                buf.accessor(base, "VEC3", target=_ARRAY_BUFFER, minmax=True),
                buf.normals(_unit_normals(part.mesh.normals)),
                indices(faces, len(verts)), scale_targets)
        spec = smorph.spec if smorph is not None else ()
        if (key, spec, steps) not in mesh_cache:
            pos, nrm, ind, scale_targets = base_cache[key]
            targets = [g.Attributes(POSITION=acc) for acc in scale_targets]
            if spec:        # stretch targets (shared by every part of that mesh and gain)
                deltas = _scale_morph_normals(part.mesh.normals, smorph.groups,
                                              smorph.gains)
                for k, (grp, gain_g) in enumerate(spec):
                    if (key, grp, gain_g) not in stretch_cache:
                        d = np.zeros_like(verts)
                        d[:, list(grp)] = gain_g * verts[:, list(grp)]
                        stretch_cache[key, grp, gain_g] = (
                            buf.accessor(d, "VEC3", target=_ARRAY_BUFFER, minmax=True),
                            buf.int8_vectors(deltas[k]))
                    p_acc, n_acc = stretch_cache[key, grp, gain_g]
                    targets.append(g.Attributes(POSITION=p_acc, NORMAL=n_acc))
            # with normal deltas in some target every target has one (three.js takes a
            # missing one's place with the base normals)
            zero = (constant_rows((0, 0, 0), _BYTE, True, len(verts), False)
                    if spec and steps else None)
            targets += [g.Attributes(POSITION=step_target(a, s, len(verts)), NORMAL=zero)
                        for a, s in steps]
            gltf.meshes.append(g.Mesh(
                name=f"{part.tissue}-mesh-{len(mesh_cache)}",
                primitives=[g.Primitive(attributes=g.Attributes(POSITION=pos, NORMAL=nrm),
                                        indices=ind, material=material(part.tissue),
                                        targets=targets or None)]))
            mesh_cache[key, spec, steps] = len(gltf.meshes) - 1
        mesh_index = mesh_cache[key, spec, steps]
        name = _node_name(part.name, used_names)
        if move is not None:   # node (translation, rotation, scale) -> mesh at the base
            gltf.nodes.append(_node_with_weights()(
                name=name, mesh=mesh_index, translation=[float(x) for x in move.base],
                extras=extras, weights=[float(x) for x in weights[0]]))
            idx = len(gltf.nodes) - 1
            gltf.nodes.append(g.Node(name=_node_name(f"{name}-move", used_names),
                                     translation=[float(x) for x in t[0]],
                                     rotation=[float(x) for x in q[0]],
                                     scale=[float(x) for x in node_scale], children=[idx]))
            top_node = scale_node = len(gltf.nodes) - 1
        elif pivot is None:
            gltf.nodes.append(_node_with_weights()(
                name=name, mesh=mesh_index,
                translation=[float(x) for x in t[0]], rotation=[float(x) for x in q[0]],
                scale=[float(x) for x in node_scale], extras=extras,
                weights=None if weights is None else [float(x) for x in weights[0]]))
            idx = top_node = scale_node = len(gltf.nodes) - 1
        else:   # pivot (translation, rotation) -> scale node (offset, scale) -> mesh
            gltf.nodes.append(_node_with_weights()(
                name=name, mesh=mesh_index, translation=[float(x) for x in mesh_offset],
                extras=extras,
                weights=None if weights is None else [float(x) for x in weights[0]]))
            idx = len(gltf.nodes) - 1
            gltf.nodes.append(g.Node(name=_node_name(f"{name}-scale", used_names),
                                     translation=[float(x) for x in offset],
                                     scale=[float(x) for x in node_scale], children=[idx]))
            scale_node = len(gltf.nodes) - 1
            gltf.nodes.append(g.Node(name=_node_name(f"{name}-pivot", used_names),
                                     translation=[float(x) for x in t[0]],
                                     rotation=[float(x) for x in q[0]],
                                     children=[scale_node]))
            top_node = len(gltf.nodes) - 1
        keys: dict[str, np.ndarray | None] = dict.fromkeys(("t", "r", "s", "w"))
        if thin:
            keys, weights = _thin_part_tracks(
                times, t, rot, q_out, scl, reach_v, budget, offset, weights=weights,
                w_gain=gains, node_scl=None if fixed_scale else scl, reserve=reserve,
                w_int16=w_int16,
                morph_d=None if move is None else move.d)
        first_track = len(tracks)
        add_track(top_node, "translation", t, keys["t"])
        add_track(top_node, "rotation", q_out, keys["r"])
        if not fixed_scale:
            add_track(scale_node, "scale", scl, keys["s"])
        if weights is not None:
            add_track(idx, "weights", weights, keys["w"])
        if is_frame:
            frame_nodes.append(idx)
            frame_rot.append(world_rot)
            frame_t.append(world_t)
            frame_data.append((idx, first_track, t, rot, q, scl, verts))
        idx = top_node
        if parent_node >= 0:
            gltf.nodes[parent_node].children.append(idx)
            if parent < n_joints:
                extras["parent_joint"] = names[parent]
            else:
                extras["parent_part"] = gltf.nodes[parent_node].extras["part"]
            continue
        if part.layer not in group_nodes:
            gltf.nodes.append(g.Node(name=_node_name(f"layer-{part.layer}", used_names)))
            group_nodes[part.layer] = len(gltf.nodes) - 1
        gltf.nodes[group_nodes[part.layer]].children.append(idx)

    # the constant rows' views (4 bytes a row), each as long as its longest accessor
    for (row, component), count in const_rows.items():
        data = np.zeros((count, 4), np.int8 if component == _BYTE else np.uint8)
        data[:, :len(row)] = row
        view = buf.view(data.tobytes(), _ARRAY_BUFFER)
        gltf.bufferViews[view].byteStride = 4
        for acc in const_accessors[row, component]:
            gltf.accessors[acc].bufferView = view

    # an animated bone no part hangs under needs no exact frame: int16 and thinned too
    if quantize_m is not None and n_frames > 1:
        for idx, first, t, rot, q, scl, verts in frame_data:
            if gltf.nodes[idx].children:
                continue
            q_out = _quantized_rotations(q, rot, scl, verts, ROTATION_SHARE * quantize_m)
            q_out = q if q_out is None else q_out
            keys, _ = _thin_part_tracks(times, t, rot, q_out, scl, verts, quantize_m,
                                        node_scl=scl)
            mine = [k for k in range(first, len(tracks)) if tracks[k].node == idx]
            for k in mine:
                tr = tracks[k]
                kind = {"translation": "t", "rotation": "r", "scale": "s"}[tr.path]
                tracks[k] = _Track(idx, tr.path, q_out if kind == "r" else tr.values,
                                   keys[kind])

    if "skin" in layers and scene.skin is not None and scene.skin_binding is not None:
        skinned_roots.append(_skin_node(
            gltf, buf, scene, joint_nodes, scene_roots[0], material("skin"), indices,
            add_track, _node_name("skin", used_names), skin_morphs, path))

    scene_roots += skinned_roots + list(group_nodes.values())

    # ---- animation ----------------------------------------------------------------------
    if tracks:
        buf.start_pool()
        t32 = times.astype(np.float32)
        time_acc = buf.accessor(t32, "SCALAR", minmax=True, shared=True)
        anim = g.Animation(name=scene.title or "motion")
        sampler_of: dict[tuple[int, int], int] = {}
        for tr in tracks:
            values, inp = tr.values, time_acc
            if tr.keys is not None and len(tr.keys) < n_frames:  # thinned: its own keys
                values = values[tr.keys]
                inp = buf.accessor(t32[tr.keys], "SCALAR", minmax=True, shared=True)
            if tr.path == "weights":
                comp = {np.dtype(np.uint16): _USHORT, np.dtype(np.int16): _SHORT}.get(
                    values.dtype, _FLOAT)
                out = buf.accessor(values.reshape(-1), "SCALAR", shared=True,
                                   component=comp, normalized=comp != _FLOAT)
            elif values.dtype == np.int16:
                out = buf.accessor(values, "VEC4", component=_SHORT, normalized=True,
                                   shared=True)
            else:
                out = buf.accessor(values, "VEC4" if tr.path == "rotation" else "VEC3",
                                   shared=True)
            if (inp, out) not in sampler_of:  # identical tracks share one sampler
                anim.samplers.append(g.AnimationSampler(  # LINEAR: the default, omitted
                    input=inp, output=out, interpolation=None))
                sampler_of[inp, out] = len(anim.samplers) - 1
            anim.channels.append(g.AnimationChannel(
                sampler=sampler_of[inp, out],
                target=g.AnimationChannelTarget(node=tr.node, path=tr.path)))
        gltf.animations.append(anim)

    for node in gltf.nodes:   # float32 defaults in their shortest decimal form
        for field in ("translation", "rotation", "scale", "weights"):
            value = getattr(node, field, None)
            if value is not None:
                setattr(node, field, _short(value))
    gltf.scenes.append(g.Scene(name=scene.title or "musclemotion", nodes=scene_roots,
                               extras={"fps": float(scene.fps), "frames": n_frames,
                                       "first_frame": float(scene.frame_numbers[0])}))
    gltf.scene = 0

    blob = buf.blob()
    if embed is None:
        embed = path is not None and path.lower().endswith(".gltf")
    if embed:
        uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")
        gltf.buffers.append(g.Buffer(byteLength=len(blob), uri=uri))
    else:
        gltf.buffers.append(g.Buffer(byteLength=len(blob)))
        gltf.set_binary_blob(blob)
    return gltf


def _skin_node(gltf, buf: _Buffer, scene: Scene, joint_nodes: list[int], root: int,
               material: int, indices, add_track, name: str, max_morphs: int,
               path: str | None) -> int:
    """Add the skin mesh, its glTF skin and its morph targets; returns its node."""
    import pygltflib as g
    b, sk = scene.skin_binding, scene.skin
    names = list(scene.joint_names)
    missing = [n for n in b.joint_names if n not in names]
    if missing:
        raise MusclemotionError(f"skin: joints {', '.join(missing)} are not in the scene",
                                file=path)
    bind_v = np.asarray(b.bind_vertices_m, dtype=np.float64)
    faces = np.asarray(b.faces)
    _check_finite("skin", bind_v, sk.vertices_m, b.inverse_bind, path=path)
    ibm = np.asarray(b.inverse_bind, dtype=np.float64)
    gltf.skins.append(g.Skin(
        name="skin", joints=[joint_nodes[names.index(n)] for n in b.joint_names],
        skeleton=root,
        inverseBindMatrices=buf.accessor(ibm.transpose(0, 2, 1).reshape(-1, 16), "MAT4")))
    n_j = len(b.joint_names)
    w_file = export_skin_weights(b, scene.joint_rotations) if scene.n_frames > 1 \
        else np.asarray(b.weights, dtype=np.float64)
    qw = quantized_weights(w_file)
    joints = np.where(qw > 0, np.asarray(b.joints), 0)     # unused slots name joint 0
    attrs = g.Attributes(
        POSITION=buf.accessor(bind_v, "VEC3", target=_ARRAY_BUFFER, minmax=True),
        NORMAL=buf.normals(_unit_normals(_area_normals(bind_v, faces))),
        JOINTS_0=buf.accessor(joints, "VEC4", target=_ARRAY_BUFFER,
                              component=_UBYTE if n_j < 256 else _USHORT),
        WEIGHTS_0=buf.accessor(qw, "VEC4", target=_ARRAY_BUFFER, component=_USHORT,
                               normalized=True))
    if b.uvs is not None:
        uv = np.asarray(b.uvs, dtype=np.float64)
        attrs.TEXCOORD_0 = buf.accessor(np.column_stack([uv[:, 0], 1.0 - uv[:, 1]]), "VEC2",
                                        target=_ARRAY_BUFFER)
    extras = {"layer": "skin", "tissue": "skin", "morph_targets": 0}
    targets, weights, weight_keys = [], None, None
    if max_morphs > 0 and scene.n_frames > 1:
        # one target is kept for the weights' offsets (encode_skin_targets); should
        # copies of a target still take the file past max_morphs, fewer components
        cap = max(max_morphs - 1, 1)
        while True:
            morphs = skin_morphs(b, sk, scene.joint_rotations, max_morphs=cap,
                                 weights=w_file, starts=scene.joint_starts)
            enc = (encode_skin_targets(morphs, len(bind_v), np.asarray(scene.times_s))
                   if morphs.n_targets else None)
            over = 0 if enc is None else len(enc.targets) - max_morphs
            if over <= 0 or cap <= 1:
                break
            cap = max(cap - over, 1)
        reweighted = int(np.count_nonzero(np.any(w_file != b.weights, axis=1)))
        extras.update(morph_targets=morphs.n_targets, morph_components=morphs.n_targets,
                      reweighted_vertices=reweighted,
                      morph_max_error_mm=round(1000.0 * morphs.max_error_m, 4),
                      morph_clamped_vertices=morphs.clamped)
        if enc is not None and len(enc.targets) > max_morphs:
            enc = None                  # (max_morphs 1 and an offset: nothing fits)
            extras.update(morph_targets=0, morph_max_error_mm=None)
        if enc is not None:
            extras.update(morph_targets=len(enc.targets),
                          morph_rms_error_mm=round(1000.0 * morphs.rms_error_m, 4),
                          morph_encoding_error_mm=round(1000.0 * enc.error_m, 4))
            for target in enc.targets:
                targets.append(g.Attributes(POSITION=_stored_target(gltf, buf, target,
                                                                    len(bind_v))))
            weights, weight_keys = enc.weights, enc.keys
    gltf.meshes.append(g.Mesh(name="skin", primitives=[g.Primitive(
        attributes=attrs, indices=indices(faces, len(bind_v)), material=material,
        targets=targets or None)]))
    gltf.nodes.append(_node_with_weights()(
        name=name, mesh=len(gltf.meshes) - 1, skin=len(gltf.skins) - 1, extras=extras,
        weights=None if weights is None else [float(x) for x in weights[0]]))
    node = len(gltf.nodes) - 1
    if weights is not None:
        add_track(node, "weights", _uint16_weights(weights) if enc.uint16 else weights,
                  None if weight_keys is None or len(weight_keys) == len(weights)
                  else weight_keys)
    return node


def _stored_target(gltf, buf: _Buffer, target: StoredTarget, n_vertices: int) -> int:
    """Add one skin morph target (:class:`StoredTarget`) as a POSITION accessor of
    normalized int8 / int16 (``KHR_mesh_quantization``): sparse (uint16 / uint32 indices,
    tightly packed values) or dense (rows padded to 4 / 8 bytes); its bounds are the
    stored integers, zero included where a sparse accessor leaves vertices out."""
    import pygltflib as g
    vals = np.asarray(target.values)
    lo, hi = vals.min(axis=0).astype(int), vals.max(axis=0).astype(int)
    if target.indices is not None and len(vals) < n_vertices:
        lo, hi = np.minimum(lo, 0), np.maximum(hi, 0)
    width = 4 if target.component == _BYTE else 8
    if target.indices is None:
        rows = np.zeros((n_vertices, width // vals.itemsize), vals.dtype)
        rows[:, :3] = vals
        view = buf.view(rows.tobytes(), _ARRAY_BUFFER)
        gltf.bufferViews[view].byteStride = width
        acc = g.Accessor(bufferView=view, componentType=target.component,
                         count=n_vertices, type="VEC3", normalized=True)
    else:
        idx_comp = _USHORT if target.indices.dtype == np.uint16 else _UINT
        idx = buf.view(np.ascontiguousarray(target.indices).tobytes())
        val_view = buf.view(np.ascontiguousarray(vals).tobytes())
        acc = g.Accessor(
            byteOffset=None, componentType=target.component, count=n_vertices, type="VEC3",
            normalized=True,
            sparse=g.Sparse(count=len(vals),
                            indices=g.AccessorSparseIndices(bufferView=idx,
                                                            componentType=idx_comp),
                            values=g.AccessorSparseValues(bufferView=val_view)))
    acc.min, acc.max = [int(x) for x in lo], [int(x) for x in hi]
    gltf.accessors.append(acc)
    for ext in ("extensionsUsed", "extensionsRequired"):
        if "KHR_mesh_quantization" not in getattr(gltf, ext):
            getattr(gltf, ext).append("KHR_mesh_quantization")
    return len(gltf.accessors) - 1


def quantized_weights(weights: np.ndarray) -> np.ndarray:
    """``[V, 4]`` float weights (rows summing to 1) as uint16 whose rows sum to exactly
    65535 (rounded, the remainder given to each row's largest weight), as glTF's
    normalized WEIGHTS_0 needs."""
    w = np.clip(np.asarray(weights, dtype=np.float64), 0.0, None)
    w = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
    q = np.round(w * 65535.0).astype(np.int64)
    rows = np.arange(len(q))
    top = np.argmax(q, axis=1)
    q[rows, top] += 65535 - q.sum(axis=1)
    return q.astype(np.uint16)


@dataclass(frozen=True)
class SkinMorphs:
    """The skin's correction as morph targets: ``targets`` ``[K, A, 3]`` metres (rest
    space) on the ``active`` vertices ``[A]``, ``weights`` ``[F, K]`` (a frame plays
    ``x_bind + sum_k weights[f, k] targets[k]`` before skinning), the largest rest-space
    error of the truncation ``max_error_m`` (metres) and the number of ``clamped``
    vertex-frames (ill-conditioned or too long)."""

    targets: np.ndarray
    active: np.ndarray
    weights: np.ndarray
    max_error_m: float
    clamped: int
    rms_error_m: float = 0.0      # root mean square over every skin vertex and frame

    @property
    def n_targets(self) -> int:
        """Number of targets K."""
        return int(self.targets.shape[0])


def _blend_linear(binding, rotations: np.ndarray, weights: np.ndarray, joints: np.ndarray
                  ) -> np.ndarray:
    """``[F, U, 3, 3]`` the linear part ``sum_k w_k R_jk(t) R_jk(bind)^T`` of the blended
    LBS matrices of vertices with ``weights`` / ``joints`` ``[U, 4]``, for ``rotations``
    ``[F, J_all, 3, 3]`` (the scene's joints)."""
    jidx = np.asarray(binding.joint_index)
    bind_r = np.asarray(binding.bind_globals, dtype=np.float64)[:, :3, :3]      # [J, 3, 3]
    lin = np.asarray(rotations[:, jidx], np.float64) @ np.swapaxes(bind_r, -1, -2)
    a = np.zeros((lin.shape[0], len(weights), 3, 3))
    for k in range(joints.shape[1]):
        a += weights[None, :, k, None, None] * lin[:, joints[:, k]]
    return a


def _condition(a: np.ndarray) -> np.ndarray:
    """Frobenius condition numbers ``|a| |a^-1|`` of ``a`` ``[..., 3, 3]`` (inf where
    singular)."""
    inv, det = _inverse3(a)
    cond = np.linalg.norm(a, axis=(-2, -1)) * np.linalg.norm(inv, axis=(-2, -1))
    return np.where(np.abs(det) > 1e-12, cond, np.inf)


def export_skin_weights(binding, rotations: np.ndarray, *,
                        max_condition: float = EXPORT_MAX_CONDITION, chunk: int = 64
                        ) -> np.ndarray:
    """``[V, 4]`` the skin weights to write: the binding's, but where a vertex's blended
    LBS matrix (:func:`_blend_linear`) has a Frobenius condition number above
    ``max_condition`` in some frame of ``rotations`` ``[F, J_all, 3, 3]`` (two of its
    bones about half a turn apart: plain LBS collapses the skin there towards a line, and
    no rest-space displacement reaches the correction across it) its weights move a share
    ``s`` of the way to its heaviest joint, the least of 1/8, 2/8, ... 1 that keeps the
    condition number within ``max_condition`` in every frame.  The file's plain skinning
    then differs from ours at those vertices, and their morph targets carry the
    difference (:func:`rest_corrections`).  Vectorised over vertices; chunks of
    ``chunk`` frames."""
    w = np.asarray(binding.weights, dtype=np.float64)
    joints = np.asarray(binding.joints).astype(int)
    n_f = len(rotations)
    blended = np.flatnonzero(np.count_nonzero(w > 0, axis=1) > 1)
    worst = np.zeros(len(blended))
    for f0 in range(0, n_f, chunk):
        a = _blend_linear(binding, rotations[f0:f0 + chunk], w[blended], joints[blended])
        worst = np.maximum(worst, _condition(a).max(axis=0))
    bad = blended[~(worst <= max_condition)]
    out = w.copy()
    if not len(bad):
        return out
    heavy = np.zeros_like(w[bad])
    heavy[np.arange(len(bad)), np.argmax(w[bad], axis=1)] = 1.0
    share = np.ones(len(bad))                 # at 1 the heaviest joint's rotation: 3
    todo = np.arange(len(bad))
    for s in np.arange(1, 8) / 8.0:           # the least share that keeps it in bounds
        ws = (1.0 - s) * w[bad[todo]] + s * heavy[todo]
        ok = np.ones(len(todo), bool)
        for f0 in range(0, n_f, chunk):
            a = _blend_linear(binding, rotations[f0:f0 + chunk], ws, joints[bad[todo]])
            ok &= _condition(a).max(axis=0) <= max_condition
        share[todo[ok]] = s
        todo = todo[~ok]
        if not len(todo):
            break
    out[bad] = (1.0 - share[:, None]) * w[bad] + share[:, None] * heavy
    return out


def rest_corrections(binding, skin, rotations: np.ndarray, *, chunk: int = 64,
                     weights: np.ndarray | None = None, starts: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, int]:
    """The skin's correction (final - LBS, metres) taken to rest space: ``A_v(t)^-1
    c_v(t)``, ``A_v = sum_k w_k R_jk(t) R_jk(bind)^T`` the linear part of the vertex's
    blended LBS matrix, so that skinning ``x_bind + d`` gives the final skin.  Where
    ``A_v`` is ill-conditioned (Frobenius condition number ``|A| |A^-1|`` above
    3 :data:`MAX_LBS_CONDITION`; a rotation's is 3) the heaviest joint's rotation is
    inverted instead, and no result is longer than :data:`MAX_REST_CORRECTION_M`.

    ``weights`` ``[V, 4]`` (with the binding's joints): the weights the file skins with
    (:func:`export_skin_weights`) when they are not the binding's; where they differ the
    correction is taken over that skinning, for which ``starts`` ``[F, J_all, 3]`` (the
    joints' positions, metres) is needed.

    Returns ``(d [F, A, 3] float32, active [A], clamped)``: only the ``active`` vertices,
    those whose correction ever exceeds :data:`MORPH_ACTIVE_M`, and how many
    vertex-frames were clamped.  Vectorised over vertices (a closed-form 3x3 inverse), in
    chunks of ``chunk`` frames."""
    n_f, n_v = skin.vertices_m.shape[:2]
    w0 = np.asarray(binding.weights, dtype=np.float64)
    w_all = w0 if weights is None else np.asarray(weights, dtype=np.float64)
    changed = np.flatnonzero(np.any(np.abs(w_all - w0) > 0, axis=1))
    if len(changed) and starts is None:
        raise ValueError("rest_corrections: other weights need the joints' starts")
    moved = np.zeros(n_v, bool)
    moved[changed] = True
    for f0 in range(0, n_f, chunk):
        c = skin.vertices_m[f0:f0 + chunk] - skin.lbs_vertices_m[f0:f0 + chunk]
        moved |= (np.abs(c) > 0.5 * MORPH_ACTIVE_M).any(axis=(0, 2))
    active = np.flatnonzero(moved)
    joints = np.asarray(binding.joints).astype(int)[active]
    w = w_all[active]
    dw = (w0 - w_all)[active]
    redo = np.flatnonzero(np.any(dw != 0, axis=1))          # rows of active re-weighted
    if len(redo):
        jidx = np.asarray(binding.joint_index)
        ibm = np.asarray(binding.inverse_bind, dtype=np.float64)
        xh = np.concatenate([np.asarray(binding.bind_vertices_m, np.float64)[active[redo]],
                             np.ones((len(redo), 1))], axis=1)
    bind_r = np.asarray(binding.bind_globals, dtype=np.float64)[:, :3, :3]
    heavy = joints[np.arange(len(w)), np.argmax(w, axis=1)]
    out = np.empty((n_f, len(active), 3), np.float32)
    clamped = 0
    for f0 in range(0, n_f, chunk):
        sl = slice(f0, min(f0 + chunk, n_f))
        lin = (np.asarray(rotations[sl][:, np.asarray(binding.joint_index)], np.float64)
               @ np.swapaxes(bind_r, -1, -2))
        a = np.zeros((lin.shape[0], len(active), 3, 3))
        for k in range(joints.shape[1]):
            a += w[None, :, k, None, None] * lin[:, joints[:, k]]
        c = (np.asarray(skin.vertices_m[sl][:, active], np.float64)
             - np.asarray(skin.lbs_vertices_m[sl][:, active], np.float64))
        if len(redo):                 # ours minus the file's skinning: sum_k dw_k M_k x
            rot = np.asarray(rotations[sl][:, jidx], np.float64)
            m = np.empty((len(rot), len(jidx), 3, 4))
            m[..., :3] = rot @ ibm[:, :3, :3]
            m[..., 3] = (np.einsum("fjab,jb->fja", rot, ibm[:, :3, 3])
                         + np.asarray(starts[sl][:, jidx], np.float64))
            for k in range(joints.shape[1]):
                mk = m[:, joints[redo, k]]                               # [f, R, 3, 4]
                c[:, redo] += dw[redo, k, None] * np.einsum("frab,rb->fra", mk, xh)
        inv, det = _inverse3(a)
        cond = np.linalg.norm(a, axis=(-2, -1)) * np.linalg.norm(inv, axis=(-2, -1))
        bad = ~(np.abs(det) > 1e-12) | ~(cond <= 3.0 * MAX_LBS_CONDITION)
        if np.any(bad):                       # the heaviest joint's rotation: R^-1 = R^T
            inv[bad] = np.swapaxes(lin[:, heavy], -1, -2)[bad]
        d = (inv @ c[..., None])[..., 0]
        length = np.linalg.norm(d, axis=-1, keepdims=True)
        long = length[..., 0] > MAX_REST_CORRECTION_M
        d = np.where(long[..., None], d * (MAX_REST_CORRECTION_M / np.maximum(length, 1e-30)),
                     d)
        clamped += int(np.count_nonzero(bad | long))
        out[sl] = d
    return out, active, clamped


def _inverse3(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``([..., 3, 3] inverse, [...] determinant)`` of ``a`` ``[..., 3, 3]`` in closed
    form (rows of the inverse: cross products of ``a``'s columns over the determinant);
    singular matrices give non-finite rows (callers test the determinant)."""
    c0, c1, c2 = a[..., :, 0], a[..., :, 1], a[..., :, 2]
    r = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=-2)
    det = np.sum(c0 * r[..., 0, :], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return r / det[..., None, None], det


def skin_morphs(binding, skin, rotations: np.ndarray, *, max_morphs: int = MAX_SKIN_MORPHS,
                budget_m: float = MORPH_BUDGET_M, weights: np.ndarray | None = None,
                starts: np.ndarray | None = None, sparse: bool = True) -> SkinMorphs:
    """The skin's correction as at most ``max_morphs`` morph targets: the rest-space
    corrections (:func:`rest_corrections`) of the vertices that ever move more than
    :data:`MORPH_ACTIVE_M`, truncated by SVD to the smallest K whose largest error (over
    vertices and frames, metres) is within ``budget_m`` (or K = ``max_morphs``), found by
    bisection on K (about log2 ``max_morphs`` error evaluations).  ``weights`` /
    ``starts``: the weights the file skins with and the joints' positions
    (:func:`rest_corrections`).  ``sparse``: each vertex then keeps only the targets it
    needs (:func:`_sparse_supports`; the weights become orthonormal), and ``max_error_m``
    / ``rms_error_m`` are what that leaves (the RMS over every skin vertex and
    frame).  (Per
    region SVDs, targets given to the worst region first, did worse on the real skin:
    13 mm against 4.4 mm with 32 targets; its correction is correlated across the
    body.)"""
    d, active, clamped = rest_corrections(binding, skin, rotations, weights=weights,
                                          starts=starts)
    n_f = d.shape[0]
    keep = np.linalg.norm(d, axis=-1).max(axis=0) > MORPH_ACTIVE_M
    d, active = d[:, keep], active[keep]
    empty = SkinMorphs(np.zeros((0, len(active), 3)), active, np.zeros((n_f, 0)), 0.0,
                       clamped)
    if not len(active):
        return empty
    m = d.reshape(n_f, -1).astype(np.float64)                              # [F, 3A]
    u, s, vt = _leading_svd(m, max_morphs)
    k_max = len(s)

    def error(k: int) -> float:
        return _truncation_error(m, u[:, :k] * s[:k], vt[:k])

    # the smallest K within budget, by bisection: the largest error falls with K (each
    # added term removes the residual's largest remaining direction)
    err = error(k_max)
    k = k_max
    if err <= budget_m:
        lo, hi = 0, k_max                        # error(lo) > budget >= error(hi)
        err_lo = error(0)
        if err_lo <= budget_m:
            k, err = 0, err_lo
        else:
            while hi - lo > 1:
                mid = (lo + hi) // 2
                e = error(mid)
                if e <= budget_m:
                    hi, err = mid, e
                else:
                    lo = mid
            k = hi
    if k == 0:
        return SkinMorphs(empty.targets, active, empty.weights, err, clamped)
    targets, weights = vt[:k], u[:, :k] * s[:k]
    if err > budget_m and k == k_max:
        targets, weights, err = _reweighted_truncation(m, k, budget_m, targets, weights,
                                                       err)
    if sparse:
        targets, weights, err, rms = _sparse_supports(
            m, weights, targets, n_vertices=len(binding.bind_vertices_m))
    else:
        rms = float(np.sqrt(np.sum(_residual_norms(m, weights, targets) ** 2)
                            / (n_f * max(len(binding.bind_vertices_m), len(active)))))
    return SkinMorphs(targets.reshape(k, len(active), 3), active, weights, err, clamped,
                      rms)


def _vertex_errors(m: np.ndarray, weights: np.ndarray, coef: np.ndarray,
                   chunk: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """``([A] largest over frames, [A] sum of squares over frames)`` of the per-vertex
    lengths (metres) of ``m - weights @ coef`` (``m`` ``[F, 3A]``, ``weights`` ``[F, K]``,
    ``coef`` ``[K, 3A]``), in chunks of ``chunk`` frames."""
    n_a = m.shape[1] // 3
    worst, squares = np.zeros(n_a), np.zeros(n_a)
    for f0 in range(0, m.shape[0], chunk):
        r = (m[f0:f0 + chunk] - weights[f0:f0 + chunk] @ coef).reshape(-1, n_a, 3)
        e = np.einsum("fvi,fvi->fv", r, r)
        worst = np.maximum(worst, np.sqrt(e.max(axis=0)))
        squares += e.sum(axis=0)
    return worst, squares


def _sparse_supports(m: np.ndarray, weights: np.ndarray, targets: np.ndarray, *,
                     budget_m: float = SKIN_VERTEX_BUDGET_M,
                     rms_m: float = SKIN_RMS_BUDGET_M,
                     cap_m: float = SKIN_VERTEX_CAP_M, n_vertices: int | None = None
                     ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The truncation ``weights @ targets`` (``[F, K]``, ``[K, 3A]``, metres) of ``m``
    ``[F, 3A]`` with each vertex's targets cut to the few it needs: a stored target costs
    bytes at every vertex it keeps (sparse accessors), and most vertices need far fewer
    than K.  The weights are made orthonormal (``weights = Q R``, QR); each vertex takes
    whichever of its coefficients on ``Q`` has the smaller largest error over the frames,
    the truncation's own (``R targets``) or its least squares (``Q^T m``: then dropping a
    coefficient adds exactly its square to the vertex's sum of squares), and keeps its
    largest coefficients (by length over the three axes), the fewest, found by bisection
    for all vertices at once, whose largest error over the frames is within ``budget_m``
    -- raised to what all K leave at the worst vertex, at most ``cap_m``: the file's
    largest error is that anyway -- or within what all K leave there (plus 10 um); none
    when its correction stays within that.  Should the root mean square error over the
    ``n_vertices`` vertices of the skin (default: the A columns of ``m``; the others have
    none) and frames exceed ``rms_m``, the budget is cut (by 0.7 at a time, at most six
    times).  Returns ``(targets with zeros where dropped [K, 3A], Q [F, K], largest
    error, RMS error over the n_vertices)`` (metres)."""
    n_f, n = m.shape
    n_a, k = n // 3, weights.shape[1]
    q, r = np.linalg.qr(weights)
    c_fit, c_ls = r @ targets, q.T @ m
    e_fit, _ = _vertex_errors(m, q, c_fit)
    e_ls, _ = _vertex_errors(m, q, c_ls)
    use_ls = e_ls <= e_fit
    coef = np.where(np.repeat(use_ls, 3)[None], c_ls, c_fit)                  # [K, 3A]
    full = np.minimum(e_fit, e_ls) + 1e-5
    energy = np.einsum("kvi,kvi->kv", coef.reshape(k, n_a, 3), coef.reshape(k, n_a, 3))
    rank = np.empty((k, n_a), np.int64)       # each coefficient's place, largest first
    np.put_along_axis(rank, np.argsort(-energy, axis=0),
                      np.broadcast_to(np.arange(k)[:, None], (k, n_a)), axis=0)
    own = np.zeros(n_a)
    for f0 in range(0, n_f, 128):
        own = np.maximum(own, np.linalg.norm(m[f0:f0 + 128].reshape(-1, n_a, 3),
                                             axis=2).max(axis=0))

    def kept(cols: np.ndarray, n_keep: np.ndarray) -> np.ndarray:
        mask = np.repeat(rank[:, cols] < n_keep[None], 3, axis=1)            # [K, 3c]
        c3 = (3 * cols[:, None] + np.arange(3)).reshape(-1)
        return np.where(mask, coef[:, c3], 0.0), c3

    n_all = n_a if n_vertices is None else max(int(n_vertices), n_a)
    budget_m = max(budget_m, min(float(full.max()) - 1e-5, cap_m))
    for _ in range(7):
        limit = np.maximum(budget_m, full)
        lo, hi = np.full(n_a, -1), np.full(n_a, k)        # error(hi) within the limit
        hi[own <= limit] = 0
        while True:
            todo = np.flatnonzero(hi - lo > 1)
            if not len(todo):
                break
            mid = (lo[todo] + hi[todo]) // 2
            c, c3 = kept(todo, mid)
            ok = _vertex_errors(m[:, c3], q, c)[0] <= limit[todo]
            hi[todo[ok]], lo[todo[~ok]] = mid[ok], mid[~ok]
        out, _ = kept(np.arange(n_a), hi)
        worst, squares = _vertex_errors(m, q, out)
        rms = float(np.sqrt(squares.sum() / (n_f * n_all)))
        if rms <= rms_m:
            break
        budget_m *= 0.7
    return out, q, float(worst.max()), rms


#: rounds of :func:`_reweighted_truncation` (each a Gram eigendecomposition; on CMU
#: 05_02's fast skin, 127 targets: 3.56 mm, then 1.79, 1.73, 1.38 mm after three rounds)
REWEIGHT_ROUNDS = 4


def _reweighted_truncation(m: np.ndarray, k: int, budget_m: float, targets: np.ndarray,
                           weights: np.ndarray, err: float
                           ) -> tuple[np.ndarray, np.ndarray, float]:
    """``k`` targets for ``m`` ``[F, 3A]`` (metres) with a smaller largest error than the
    SVD's when the SVD's ``err`` is over ``budget_m``: the SVD minimises the sum of
    squares, so a few vertices and frames far over budget weigh little in it.  Each of
    :data:`REWEIGHT_ROUNDS` rounds multiplies every vertex's column weight and every
    frame's row weight by ``sqrt(max(1, its largest error / budget))``, takes the leading
    ``k`` right singular vectors of the weighted matrix (back in metres, no longer
    orthonormal) and fits the weights to them by least squares; the round with the
    smallest largest error is kept (the SVD's when none does better).  Returns
    ``(targets [k, 3A], weights [F, k], largest error)``."""
    n_f = m.shape[0]
    col = np.ones(m.shape[1] // 3)
    row = np.ones(n_f)
    t, w = targets, weights
    for _ in range(REWEIGHT_ROUNDS):
        r = _residual_norms(m, w, t)                                           # [F, A]
        col *= np.sqrt(np.maximum(r.max(axis=0) / budget_m, 1.0))
        row *= np.sqrt(np.maximum(r.max(axis=1) / budget_m, 1.0))
        c3 = np.repeat(col, 3)
        _, s, vt = _leading_svd(row[:, None] * m * c3[None], k)
        if len(s) < k:
            break
        t = vt / c3[None]
        w = np.linalg.solve(t @ t.T, t @ m.T).T
        e = float(_residual_norms(m, w, t).max())
        if e < err:
            targets, weights, err = t, w, e
    return targets, weights, err


def _residual_norms(m: np.ndarray, weights: np.ndarray, targets: np.ndarray,
                    chunk: int = 128) -> np.ndarray:
    """``[F, A]`` per-vertex lengths (metres) of ``m - weights @ targets``."""
    out = np.empty((m.shape[0], m.shape[1] // 3))
    for f0 in range(0, m.shape[0], chunk):
        r = (m[f0:f0 + chunk] - weights[f0:f0 + chunk] @ targets).reshape(-1, out.shape[1], 3)
        out[f0:f0 + chunk] = np.sqrt(np.einsum("fvi,fvi->fv", r, r))
    return out


def _leading_svd(m: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``k`` leading singular triplets ``(u [F, k], s [k], vt [k, N])`` of ``m``
    ``[F, N]`` (F frames, N much larger), from the eigenvectors of the ``[F, F]`` Gram
    matrix ``m m^T`` (a few times cheaper than a full SVD when N is tens of thousands).
    Directions whose singular value is below ``1e-6`` of the largest are dropped: the
    Gram matrix squares the condition number, so they would not be accurate."""
    if m.shape[1] <= m.shape[0]:                        # few columns: a plain thin SVD
        u, s, vt = np.linalg.svd(m, full_matrices=False)
        keep = int(np.count_nonzero(s > 1e-6 * max(float(s[0]) if len(s) else 0.0, 1e-300)))
        k = min(k, keep)
        return u[:, :k], s[:k], vt[:k]
    gram = m @ m.T
    w, u = np.linalg.eigh(gram)
    order = np.argsort(w)[::-1]
    s = np.sqrt(np.maximum(w[order], 0.0))
    keep = int(np.count_nonzero(s > 1e-6 * max(float(s[0]) if len(s) else 0.0, 1e-300)))
    k = min(k, keep)
    u = u[:, order[:k]]
    s = s[:k]
    vt = (u.T @ m) / s[:, None]
    return u, s, vt


def _truncation_error(m: np.ndarray, weights: np.ndarray, targets: np.ndarray,
                      chunk: int = 128) -> float:
    """The largest per-vertex length (metres) of ``m - weights @ targets`` over frames
    and vertices; ``m`` ``[F, 3A]``, ``weights`` ``[F, K]``, ``targets`` ``[K, 3A]``,
    in chunks of ``chunk`` frames."""
    worst = 0.0
    for f0 in range(0, m.shape[0], chunk):
        r = m[f0:f0 + chunk] - weights[f0:f0 + chunk] @ targets
        r = r.reshape(len(r), -1, 3)
        worst = max(worst, float(np.sqrt(np.einsum("fvi,fvi->fv", r, r).max())))
    return worst


@dataclass(frozen=True)
class StoredTarget:
    """One skin morph target as written: normalized ``component`` (``5120`` int8 or
    ``5122`` int16) displacements ``values`` ``[n, 3]`` (metres once divided by 127 or
    32767) at the vertices ``indices`` ``[n]`` (a sparse accessor), or at every vertex
    (``indices`` None: a dense one)."""

    component: int
    indices: np.ndarray | None
    values: np.ndarray

    def decoded(self, n_vertices: int) -> np.ndarray:
        """``[n_vertices, 3]`` the displacements (metres) a client reads."""
        out = np.zeros((n_vertices, 3))
        scale = 127.0 if self.component == _BYTE else 32767.0
        rows = slice(None) if self.indices is None else self.indices
        out[rows] = np.maximum(self.values / scale, -1.0)
        return out

    @property
    def n_bytes(self) -> int:
        """Bytes in the buffer (sparse: uint16 or uint32 indices and packed values;
        dense: rows padded to 4 or 8 bytes)."""
        if self.indices is None:
            return len(self.values) * (4 if self.component == _BYTE else 8)
        size = 1 if self.component == _BYTE else 2
        return len(self.values) * 3 * size + self.indices.nbytes


@dataclass(frozen=True)
class EncodedSkinMorphs:
    """The skin's targets as written (:func:`encode_skin_targets`): ``targets`` in the
    order of ``weights`` ``[F, K]`` (what a client's weights track holds, float32),
    ``keys`` the frames the weights track keeps (LINEAR in between), and the most the
    storing moved a played vertex in rest space, ``error_m`` (metres; the targets'
    rounding and dropped vertices, measured over every frame and vertex, plus a bound
    on the thinned weights'); ``uint16``: the weights are written as normalized uint16
    (``weights`` are the values they decode to)."""

    targets: list[StoredTarget]
    weights: np.ndarray
    keys: np.ndarray
    error_m: float
    uint16: bool = False


def encode_skin_targets(morphs: SkinMorphs, n_vertices: int, times_s: np.ndarray, *,
                        budget_m: float = SKIN_ENCODE_BUDGET_M) -> EncodedSkinMorphs:
    """Store ``morphs`` compactly (``KHR_mesh_quantization``): each target is scaled so
    that its largest component is 1 (its weights carry the scale, so they play the same
    displacement), then written as normalized int8 where that target's largest
    displacement in any frame, ``M_k`` metres, rounds to within ``tau`` (``M_k sqrt(3) /
    254``), else int16; a vertex is left out of a target (sparse) where that target never
    moves it by more than ``tau``, or its value rounds to zero; dense when that takes
    fewer bytes.  ``tau`` is the largest of a halving sequence from ``budget_m`` for
    which the measured change of the played rest-space skin (``sum_k w_k(t) (stored_k -
    exact_k)`` over every frame and vertex) stays within three quarters of ``budget_m``
    and the weights can be uint16 (below; the first within that share when no tau of
    eight halvings allows them), then refined by bisection between it and the tau
    before (:data:`TAU_REFINE_STEPS`; CMU 05_02 high, 1000 frames: 1.50 MB of targets
    at the halving's tau, 1.44 MB so).

    Every weight written is in ``[0, 1]``: Blender's importer (4.5) keeps a shape key's
    value within ``[slider_min, slider_max]``, ``[0, 1]`` unless the node's default
    weights or the track's first key lie outside, so a negative weight later in a take
    plays as 0 (measured: 8.3e-3 lost, 1.6 mm, on the tests' stand-in).  Each target's
    sign is chosen so that its weights' offset below zero is the smaller, the weights
    are shifted up by it, and the shifts' sum ``sum_k o_k stored_k`` is one more target
    (stored the same way, int16) whose weight is its scale in every frame; a target whose
    shifted weights would exceed 1 is written as several copies sharing them.

    The weights are then stored as normalized uint16 (``uint16``; ``weights`` holds the
    values they decode to) when that rounding, measured over every frame and vertex, fits
    in what the targets leave of ``budget_m``, else float32; the weights track keeps only
    the frames LINEAR playback needs to stay within the rest of the budget (bounded per
    frame by ``sum_k |dw_k| max_v |stored_kv|``).
    ``times_s`` ``[F]``: the frames' times (seconds)."""
    t_all = np.asarray(morphs.targets, dtype=np.float64)                     # [K, A, 3]
    w_all = np.asarray(morphs.weights, dtype=np.float64)                     # [F, K]
    n_f = len(w_all)
    scale = np.abs(t_all).max(axis=(1, 2)) if t_all.size else np.zeros(len(t_all))
    live = scale > 0
    t_all, w_all, scale = t_all[live], w_all[:, live], scale[live]
    unit = t_all / scale[:, None, None]
    w = w_all * scale                                     # plays w @ unit = w_all @ t_all
    if n_f:                           # each target's sign: the smaller shift below zero
        flip = np.maximum(w.max(axis=0), 0.0) < -np.minimum(w.min(axis=0), 0.0)
        unit[flip], w[:, flip] = -unit[flip], -w[:, flip]
    reach = np.abs(w).max(axis=0) if n_f else np.zeros(len(unit))                # [K]
    moves = reach[:, None] * np.linalg.norm(unit, axis=2)                        # [K, A]
    active = np.asarray(morphs.active)
    idx_type = np.uint16 if n_vertices <= 65536 else np.uint32

    def stored_target(q: np.ndarray, keep: np.ndarray, byte: bool) -> StoredTarget:
        comp, dtype = (_BYTE, np.int8) if byte else (_SHORT, np.int16)
        sparse = StoredTarget(comp, active[keep].astype(idx_type), q[keep].astype(dtype))
        if sparse.n_bytes > n_vertices * (4 if byte else 8):
            full = np.zeros((n_vertices, 3), dtype)
            full[active] = q.astype(dtype)
            sparse = StoredTarget(comp, None, full)
        return sparse

    def store(tau: float) -> tuple[list[StoredTarget], np.ndarray]:
        stored, dec = [], np.zeros_like(unit)
        for k in range(len(unit)):
            byte = reach[k] * np.sqrt(3.0) * 0.5 / 127.0 <= tau
            q_max = 127 if byte else 32767
            q = np.clip(np.round(unit[k] * q_max), -q_max, q_max)
            keep = (moves[k] > tau) & np.any(q != 0, axis=1)
            q[~keep] = 0
            dec[k] = q / q_max
            stored.append(stored_target(q, keep, byte))
        return stored, dec

    def played_change(dec: np.ndarray) -> float:
        err = (dec - unit).reshape(len(unit), -1)
        worst = 0.0
        for f0 in range(0, n_f, 128):
            e = (w[f0:f0 + 128] @ err).reshape(-1, unit.shape[1], 3)
            worst = max(worst, float(np.sqrt(np.max(np.sum(e * e, axis=2)))))
        return worst

    w_all_k = w

    def finish(stored: list[StoredTarget], dec: np.ndarray, change: float) -> tuple:
        """The weights' offsets target, copies and 16-bit rounding for ``stored``:
        ``(stored, dec, w, change, uint16)``."""
        kept = [k for k, t in enumerate(stored) if len(t.values)]  # (a sparse accessor
        stored, dec, w = [stored[k] for k in kept], dec[kept], w_all_k[:, kept]  # needs
        # non-negative weights in [0, 1]: shift each up by its offset below zero; the
        # shifts played in every frame become one more target          (a vertex)
        offset = np.minimum(w.min(axis=0), 0.0) if n_f else np.zeros(w.shape[1])
        w = w - offset
        base = np.einsum("k,kai->ai", offset, dec)
        if np.any(base != 0):
            b_scale = float(np.abs(base).max())
            q = np.clip(np.round(base / b_scale * 32767), -32767, 32767)
            keep = np.any(q != 0, axis=1)
            b_dec = np.where(keep[:, None], q / 32767, 0.0)
            change += float(np.linalg.norm(b_dec * b_scale - base, axis=1).max())
            stored.append(stored_target(q, keep, False))
            dec = np.concatenate([dec, b_dec[None]])
            w = np.column_stack([w, np.full(n_f, b_scale)])
        copies = np.maximum(np.ceil(w.max(axis=0, initial=0.0) - 1e-12), 1).astype(int)
        if np.any(copies > 1):                  # a weight above 1: copies that share it
            rep = np.repeat(np.arange(len(stored)), copies)
            stored, dec, w = [stored[k] for k in rep], dec[rep], w[:, rep] / copies[rep]
        # normalized uint16 weights (2 bytes, not 4) when their rounding, measured over
        # every frame and vertex, fits in what is left (the bound below would be far too
        # loose)
        w16 = _uint16_weights(w) / 65535.0
        rounding = 0.0
        if n_f:
            flat = dec.reshape(len(dec), -1)
            for f0 in range(0, n_f, 128):
                e = ((w16[f0:f0 + 128] - w[f0:f0 + 128]) @ flat).reshape(-1, dec.shape[1],
                                                                        3)
                rounding = max(rounding,
                               float(np.sqrt(np.einsum("fvi,fvi->fv", e, e).max())))
        uint16 = change + rounding <= budget_m
        if uint16:
            w, change = w16, change + rounding
        return stored, dec, w, change, uint16

    share = 0.75 * budget_m

    def attempt(tau: float) -> tuple | None:
        """What storing at ``tau`` gives (:func:`finish`), or None over the share."""
        stored, dec = store(tau)
        change = played_change(dec)
        return finish(stored, dec, change) if change <= share else None

    # the largest tau (halving from budget_m) within the share, with uint16 weights if
    # some tau within eight halvings allows them, else the first within the share
    tau, done, fallback = budget_m, None, None
    for step in range(24):
        cand = attempt(tau)
        if cand is not None and fallback is None:
            fallback = cand, tau
        if cand is not None and cand[4]:
            done = cand
            break
        if fallback is not None and step >= 8:
            break
        tau /= 2.0
    if done is None:
        if fallback is None:                  # (nothing within the share: the last tau)
            stored, dec = store(tau)
            fallback = finish(stored, dec, played_change(dec)), tau
        done, tau = fallback
    elif tau < budget_m:  # refined between it and the tau before, to 2^-TAU_REFINE_STEPS
        lo, hi = tau, 2.0 * tau                                      # of an octave
        for _ in range(TAU_REFINE_STEPS):
            mid = float(np.sqrt(lo * hi))
            cand = attempt(mid)
            if cand is not None and cand[4]:
                lo, done = mid, cand
            else:
                hi = mid
    stored, dec, w, change, uint16 = done
    norms = np.linalg.norm(dec, axis=2).max(axis=1)                              # [K]
    w32 = w.astype(np.float32).astype(np.float64)

    def thinning(keys: np.ndarray) -> np.ndarray:  # against the stored values: w is them
        return np.abs(_lerp_keys(times_s, keys, w32) - w) @ norms

    keys, thin = _key_frames(n_f, thinning, max(budget_m - change, 0.0)) if n_f > 1 \
        else (np.arange(n_f), 0.0)
    return EncodedSkinMorphs(stored, w, keys, change + thin, uint16)


def _area_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``[V, 3]`` area-weighted (not normalized) vertex normals."""
    a, b, c = (verts[faces[:, k]] for k in range(3))
    fn = np.cross(b - a, c - a)
    return np.stack([sum(np.bincount(faces[:, k], fn[:, i], len(verts)) for k in range(3))
                     for i in range(3)], axis=1)


def _rigid_offset(part: Part, rot_g: np.ndarray, starts: np.ndarray,
                  joint_index: dict[str, int], verts: np.ndarray
                  ) -> tuple[int, np.ndarray, np.ndarray] | None:
    """``(joint, A, b)`` when ``part`` is a fixed affine offset ``x -> A x + b`` in its
    joint's frame over all frames (to :data:`RIGID_TOLERANCE_M` on its vertices), else None."""
    if not part.joint or part.joint not in joint_index:
        return None
    j = joint_index[part.joint]
    r = rot_g[:, j]                                               # [F, 3, 3]
    lin = np.einsum("fki,fkl->fil", r, np.asarray(part.rotation, dtype=np.float64))
    lin = lin * np.asarray(part.scale, dtype=np.float64)[:, None, :]  # R_j^T R diag(s)
    off = np.einsum("fki,fk->fi", r, np.asarray(part.translation) - starts[:, j])
    extent = float(np.max(np.linalg.norm(verts, axis=1)))
    dev = (np.linalg.norm(lin - lin[:1], axis=(1, 2)) * extent
           + np.linalg.norm(off - off[:1], axis=1))
    if float(dev.max()) > RIGID_TOLERANCE_M or abs(np.linalg.det(lin[0])) < 1e-12:
        return None
    return j, lin[0], off[0]


def _anchoring_bones(parts: Sequence[Part]) -> set[str]:
    """Names of the bone parts some other part's rotation or translation is constant
    against (to :data:`CONSTANT_TOLERANCE`): the animated bones worth a frame node other
    parts may hang under (:func:`_best_parent`).  A guess that only decides which nodes
    are offered as parents: every part is still checked where it hangs."""
    bones = [p for p in parts if p.layer == "bones"]
    if not bones:
        return set()
    rot_b = np.stack([np.asarray(p.rotation, np.float64) for p in bones], axis=1)
    t_b = np.stack([np.asarray(p.translation, np.float64) for p in bones], axis=1)
    rot_bt = np.swapaxes(rot_b, -1, -2)                                  # [F, B, 3, 3]
    out: set[str] = set()
    for p in parts:
        r = np.asarray(p.rotation, np.float64)
        local_r = rot_bt @ r[:, None]                                    # [F, B, 3, 3]
        local_t = (rot_bt @ (np.asarray(p.translation)[:, None] - t_b)[..., None])[..., 0]
        fixed = ((np.abs(local_r - local_r[:1]).max(axis=(0, 2, 3)) <= CONSTANT_TOLERANCE)
                 | (np.abs(local_t - local_t[:1]).max(axis=(0, 2)) <= CONSTANT_TOLERANCE))
        out.update(b.name for b, ok in zip(bones, fixed, strict=True)
                   if ok and b.name != p.name)
    return out


def _best_parent(rot: np.ndarray, trans: np.ndarray, rot_g: np.ndarray, starts: np.ndarray,
                 extra: tuple[np.ndarray, np.ndarray] | None = None
                 ) -> tuple[int, np.ndarray, np.ndarray]:
    """Where to hang an animated part so that the fewest bytes of tracks are needed.

    ``rot`` ``[F, 3, 3]`` (proper) and ``trans`` ``[F, 3]`` metres are the part's world
    rotation and translation.  Returns ``(joint, local_rot, local_trans)``: ``joint`` -1
    for the scene root (local = world), else the joint whose node frame makes the part's
    rotation and/or translation constant (e.g. a tendon anchored on a bone: its
    translation is then fixed in that bone's frame and its track is dropped).  ``extra``:
    more candidate frames, world rotations ``[F, E, 3, 3]`` and origins ``[F, E, 3]``
    (animated bones), numbered after the J joints (``joint`` J + e).
    """
    if extra is not None:
        rot_g = np.concatenate([rot_g, extra[0]], axis=1)
        starts = np.concatenate([starts, extra[1]], axis=1)
    def cost(r: np.ndarray, t: np.ndarray) -> int:
        return (16 * (not _is_constant(r.reshape(len(r), -1)))
                + 12 * (not _is_constant(t)))

    best = (cost(rot, trans), -1, rot, trans)
    if len(rot) < 2 or best[0] == 0:
        return best[1], best[2], best[3]
    rot_gt = np.swapaxes(rot_g, -1, -2)
    local_r = rot_gt @ rot[:, None]                                     # [F, J, 3, 3] R_j^T R
    local_t = (rot_gt @ (trans[:, None] - starts)[..., None])[..., 0]   # [F, J, 3]
    var_r = np.abs(local_r - local_r[:1]).max(axis=(0, 2, 3))
    var_t = np.abs(local_t - local_t[:1]).max(axis=(0, 2))
    costs = 16 * (var_r > CONSTANT_TOLERANCE) + 12 * (var_t > CONSTANT_TOLERANCE)
    j = int(np.argmin(costs))
    if costs[j] < best[0]:
        best = (int(costs[j]), j, local_r[:, j], local_t[:, j])
    return best[1], best[2], best[3]


#: a part is hung on a pivot (:func:`_pivot_fit`) when that reproduces its translation
#: to this (metres; the residual is taken off the part's budget)
PIVOT_TOLERANCE_M = 1e-8


def _candidate_frames(n: int, rot_g: np.ndarray, starts: np.ndarray,
                      extra: tuple[np.ndarray, np.ndarray] | None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The frames a part may hang in, over ``n`` frames: the world (index 0, identity at
    the origin), then the joints (``rot_g`` ``[F, J, 3, 3]``, origins ``starts``
    ``[F, J, 3]`` metres), then ``extra`` (as for :func:`_best_parent`)."""
    if extra is not None:
        rot_g = np.concatenate([rot_g, extra[0]], axis=1)
        starts = np.concatenate([starts, extra[1]], axis=1)
    rot_g = np.concatenate([np.broadcast_to(np.eye(3), (n, 1, 3, 3)), rot_g], axis=1)
    starts = np.concatenate([np.zeros((n, 1, 3)), starts], axis=1)
    return rot_g, starts


def _pivot_fit(rot: np.ndarray, scl: np.ndarray, trans: np.ndarray, rot_g: np.ndarray,
               starts: np.ndarray, verts: np.ndarray,
               extra: tuple[np.ndarray, np.ndarray] | None = None
               ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float] | None:
    """A frame in which the part's translation is carried by its rotation and scale:
    ``trans = o_j + R_j (p + Q (u + diag(s) c))`` for all frames, with ``Q = R_j^T rot``
    its rotation in joint ``j``'s frame and ``p``, ``u``, ``c`` constant (a belly whose
    centre lies a fixed tendon length plus a fixed share of its own length along its
    axis from a point fixed on a bone).  Then a pivot node at ``p`` under joint ``j``
    carries the rotation, a child at ``u`` the scale, the mesh node sits at ``c`` in
    that, and no translation track is needed.

    ``rot`` ``[F, 3, 3]`` (proper), ``scl`` ``[F, 3]``, ``trans`` ``[F, 3]`` metres: the
    part's world pose; ``extra`` as for :func:`_best_parent` (the world, -1, is a
    candidate too).  Solved by least squares for every candidate at once; of those
    within :data:`PIVOT_TOLERANCE_M` on every frame, the one whose vertices stay nearest
    the pivot.  Returns ``(joint, Q [F, 3, 3], p, u, c, residual metres)`` or None."""
    n = len(rot)
    rot_g, starts = _candidate_frames(n, rot_g, starts, extra)
    rot_gt = np.swapaxes(rot_g, -1, -2)
    q = rot_gt @ rot[:, None]                                          # [F, K, 3, 3]
    b = (rot_gt @ (trans[:, None] - starts)[..., None])[..., 0]        # [F, K, 3]
    eye = np.broadcast_to(np.eye(3), q.shape)
    a = np.concatenate([eye, q, q * scl[:, None, None, :]], axis=-1)  # [F, K, 3, 9]
    a = np.ascontiguousarray(np.swapaxes(a, 0, 1)).reshape(a.shape[1], -1, 9)  # [K, 3F, 9]
    b = np.ascontiguousarray(np.swapaxes(b, 0, 1)).reshape(len(a), -1, 1)     # [K, 3F, 1]
    at = np.swapaxes(a, 1, 2)
    x = np.linalg.pinv(at @ a) @ (at @ b)                              # [K, 9, 1]
    res = np.sqrt(((a @ x - b) ** 2).reshape(len(a), n, 3).sum(axis=2).max(axis=1))
    x = x[..., 0]
    ok = np.flatnonzero(res <= PIVOT_TOLERANCE_M)
    if not len(ok):
        return None
    far = [_reach(verts + x[k, 6:], scl, x[k, 3:6]).max() for k in ok]
    k = int(ok[int(np.argmin(far))])
    return k - 1, q[:, k], x[k, :3], x[k, 3:6], x[k, 6:], float(res[k])


#: the displacements (mesh units) a translation morph target may carry along its axis,
#: as int8 (``KHR_mesh_quantization``): ``(value, normalized)``, c/127 below 1, plain
#: integers from 1 to 64
MORPH_STEPS: tuple[tuple[int, bool], ...] = tuple(
    [(c, True) for c in (1, 2, 4, 8, 16, 32, 64)] + [(c, False) for c in (1, 2, 4, 8, 16,
                                                                          32, 64)])


def _step_value(step: int) -> float:
    """The displacement (mesh units) of :data:`MORPH_STEPS` ``[step]``, as a client
    decodes it."""
    c, normalized = MORPH_STEPS[step]
    return c / 127.0 if normalized else float(c)


@dataclass(frozen=True)
class _TranslationMorph:
    """A part's translation carried by morph targets (see :func:`_translation_morph`)."""

    parent: int          # -1 world, a joint, or J + e (an animated bone)
    rot: np.ndarray      # [F, 3, 3] its rotation in the parent's frame
    centre: np.ndarray   # [3] the node's constant translation (metres, parent frame)
    offset: np.ndarray   # [F, 3] the displacement in the node's rotated frame (metres)
    d: np.ndarray        # [F, 3] the displacement in mesh units (before the node scale)
    base: np.ndarray     # [3] the mesh node's constant offset (mesh units)
    axes: tuple[int, ...]    # the mesh axes that move
    steps: tuple[int, ...]   # each axis's target, an index into MORPH_STEPS

    @property
    def weights(self) -> np.ndarray:
        """``[F, k]`` in ``[0, 1]``: ``d - base`` on each axis over its target's value."""
        return np.stack([(self.d[:, a] - self.base[a]) / _step_value(s)
                         for a, s in zip(self.axes, self.steps, strict=True)], axis=1)


def _translation_morph(rot: np.ndarray, trans: np.ndarray, scale: np.ndarray,
                       rot_g: np.ndarray, starts: np.ndarray,
                       extra: tuple[np.ndarray, np.ndarray] | None = None,
                       only: int | None = None) -> _TranslationMorph | None:
    """A part's changing translation as morph targets: a node at a constant point ``c``
    of a frame (the world, a joint or an animated bone: the one where the translation
    stays closest to a point, or ``only``), its mesh in a child node at a constant offset
    ``b`` (mesh units), displaced by up to three targets of one constant displacement
    each along a mesh axis, whose weights (``(d - b) / value`` in ``[0, 1]``, uint16 when
    that fits) carry ``d = S^-1 Q^T (t - c)`` -- morph targets and the child's offset
    come before the node's transform, so the node's rotation ``Q`` and scale ``S`` turn
    and scale ``d`` back into ``t - c``.  Each axis's target is the smallest of
    :data:`MORPH_STEPS` that holds the span of its ``d``, ``b`` centres it.

    ``rot`` ``[F, 3, 3]`` (proper), ``trans`` ``[F, 3]`` metres: the part's world pose;
    ``scale`` ``[F, 3]`` the node's scale; ``extra`` as for :func:`_best_parent`.  None
    when a scale is 0 or a displacement needs more than the largest step."""
    if np.any(np.abs(scale) < 1e-9):
        return None
    rot_g, starts = _candidate_frames(len(rot), rot_g, starts, extra)
    rot_gt = np.swapaxes(rot_g, -1, -2)
    local_t = (rot_gt @ (trans[:, None] - starts)[..., None])[..., 0]   # [F, K, 3]
    mid = 0.5 * (local_t.min(axis=0) + local_t.max(axis=0))            # [K, 3]
    half = np.linalg.norm(local_t - mid, axis=2).max(axis=0)           # [K] metres
    k = int(np.argmin(half)) if only is None else only + 1
    q = rot_gt[:, k] @ rot                                             # [F, 3, 3]
    offset = np.einsum("fji,fj->fi", q, local_t[:, k] - mid[k])        # Q^T (t - c)
    d = offset / scale
    fit = _morph_steps(d, np.full(3, 1e-12 * max(float(np.abs(d).max()), 1.0)))
    if fit is None:
        return None
    base, axes, steps = fit
    return _TranslationMorph(k - 1, q, mid[k], offset, d, base, axes, steps)


def _morph_steps(d: np.ndarray, still: np.ndarray
                 ) -> tuple[np.ndarray, tuple[int, ...], tuple[int, ...]] | None:
    """A displacement ``d`` ``[F, 3]`` (mesh units) as a constant ``base`` ``[3]`` plus
    one :data:`MORPH_STEPS` target per moving axis (the smallest that holds its span,
    ``base`` centring it), weights ``(d - base) / value`` in ``[0, 1]``: ``(base, axes,
    steps)``, or None when a span needs more than the largest step.  An axis whose span
    is at most ``still[a]`` does not move (``base`` holds its midpoint)."""
    lo, hi = d.min(axis=0), d.max(axis=0)
    span = hi - lo
    values = np.array([_step_value(s) for s in range(len(MORPH_STEPS))])
    axes, steps = [], []
    base = 0.5 * (lo + hi)                   # an axis that does not move: its constant
    for a in range(3):
        if span[a] <= still[a]:
            continue
        fits = np.flatnonzero(values >= span[a])
        if not len(fits):
            return None
        axes.append(a)
        steps.append(int(fits[0]))
        base[a] -= 0.5 * values[fits[0]]
    return base, tuple(axes), tuple(steps)


#: the stretches a scale morph target may carry (the smallest at least the part's
#: largest relative growth ``s_max / s_min - 1`` on its axes): two, so parts share
#: targets (on CMU 05_02, 1000 frames: 7.93 MB with these; 7.94 with 1 alone, whose
#: coarser weights cost int16 rotations, 7.95 with 1/4 and 1, 7.97 with 1/16, 1/4 and 1,
#: whose targets cost more than their finer weights save); a larger growth keeps its
#: scale track (beyond 1 the normal deltas no longer fit normalized int8)
SCALE_MORPH_GAINS = (0.5, 1.0)
#: the most (degrees) a scale morph's linear normal deltas (and their int8 rounding) may
#: turn a played-back normal from the one a scale track plays (the same int8 normal
#: under the true scale); else the part keeps its scale track
SCALE_MORPH_NORMAL_DEG = 2.0


@dataclass(frozen=True)
class _ScaleMorph:
    """A part's changing scale carried by morph targets (see :func:`_scale_morph`)."""

    base: np.ndarray                  # [3] the node's constant scale
    groups: tuple[tuple[int, ...], ...]   # the mesh axes each target stretches
    gains: tuple[float, ...]          # each target's stretch G (of SCALE_MORPH_GAINS)
    weights: np.ndarray               # [F, k] in [0, 1]
    normal_deg: float                 # the largest normal error (degrees)

    @property
    def spec(self) -> tuple:
        return tuple(zip(self.groups, self.gains, strict=True))


def _scale_morph_normals(normals: np.ndarray, groups: Sequence[Sequence[int]],
                         gains: Sequence[float]) -> np.ndarray:
    """``[k, V, 3]`` the NORMAL deltas of scale targets: target ``k`` stretches the mesh
    axes ``groups[k]`` by ``1 + w G`` (``G = gains[k]``); a normal of the stretched mesh
    is ``n / f`` (per axis), the same direction as ``n`` times the other groups'
    stretches on each axis, whose first order in the weights is ``n + sum_k w_k G_k n``
    off the axes of group ``k`` (exact with one or two groups)."""
    n = _unit_normals(normals)
    out = np.empty((len(groups), *n.shape))
    for k, (axes, gain) in enumerate(zip(groups, gains, strict=True)):
        off = np.ones(3)
        off[list(axes)] = 0.0
        out[k] = gain * n * off
    return out


def _scale_morph(scl: np.ndarray, normals: np.ndarray) -> _ScaleMorph | None:
    """A part's changing scale ``scl`` ``[F, 3]`` as morph targets under a constant node
    scale ``b`` (on each changing axis the value of smallest magnitude): the mesh axes
    whose ratio ``s / b`` is the same in every frame form one group, stretched by one
    target ``G (v . e_a) e_a`` on its axes with weight ``(s / b - 1) / G`` in ``[0, 1]``
    -- positions are linear in the scale, so they are reproduced up to the weights'
    rounding -- and NORMAL deltas :func:`_scale_morph_normals`.  None when an axis
    changes sign or reaches 0, a growth needs a gain above the largest of
    :data:`SCALE_MORPH_GAINS`, or the played-back normals (int8 base and deltas, as a
    client decodes them, then the node's normal matrix) turn more than
    :data:`SCALE_MORPH_NORMAL_DEG` in some frame from those a scale track plays (the
    int8 base under the true scale; measured on every vertex)."""
    varying = [a for a in range(3) if not _is_constant(scl[:, a], CONSTANT_TOLERANCE)]
    if not varying:
        return None
    mag = np.abs(scl)
    if np.any(mag[:, varying].min(axis=0) <= 1e-9 * max(float(mag.max()), 1e-300)) \
            or np.any(np.ptp(np.sign(scl[:, varying]), axis=0) != 0):
        return None
    base = scl[0].copy()
    low = np.argmin(mag, axis=0)
    base[varying] = scl[low[varying], varying]
    ratio = scl / base                                                     # >= 1 on varying
    groups: list[list[int]] = []
    for a in varying:
        for g in groups:
            if np.all(np.abs(ratio[:, a] - ratio[:, g[0]]) <= 1e-12):
                g.append(a)
                break
        else:
            groups.append([a])
    gains, cols = [], []
    for g in groups:
        grow = float(ratio[:, g[0]].max() - 1.0)
        fits = [x for x in SCALE_MORPH_GAINS if x >= grow]
        if not fits:
            return None
        gain = float(fits[0])
        gains.append(gain)
        cols.append(np.clip((ratio[:, g[0]] - 1.0) / gain, 0.0, 1.0))
    weights = np.stack(cols, axis=1)
    groups_t = tuple(tuple(g) for g in groups)
    # the normals a client plays back: int8 base plus int8 deltas times the 16-bit
    # weights, through the node's normal matrix diag(1 / b); against the same int8 base
    # through the true scale (what a scale track plays), in chunks of frames
    n8 = np.round(_unit_normals(normals) * 127.0) / 127.0
    deltas = np.round(_scale_morph_normals(normals, groups_t, gains) * 127.0) / 127.0
    w16 = _uint16_weights(weights) / 65535.0
    worst = 1.0
    for lo in range(0, len(scl), 256):
        played = (n8[None] + np.einsum("fk,kvi->fvi", w16[lo:lo + 256], deltas)) / base
        track = n8[None] / scl[lo:lo + 256, None, :]
        cos = np.sum(played * track, axis=2) / (np.linalg.norm(played, axis=2)
                                                * np.linalg.norm(track, axis=2))
        worst = min(worst, float(cos.min()))
    deg = float(np.degrees(np.arccos(np.clip(worst, -1.0, 1.0))))
    if deg > SCALE_MORPH_NORMAL_DEG:
        return None
    return _ScaleMorph(base, groups_t, tuple(gains), weights, deg)


def _rotation_and_scale(part: Part, path: str | None) -> tuple[np.ndarray, np.ndarray]:
    """The part's ``[F, 3, 3]`` rotations and ``[F, 3]`` scales, with frames whose
    "rotation" is not orthonormal (e.g. a tendon piece of zero length, whose frame is
    undefined) rewritten as an orthonormal matrix and scale with the same product
    ``R diag(s)`` -- a collapsed axis gets scale 0 and a direction taken from the nearest
    good frame, so the track stays smooth.  Raises MusclemotionError for a shear."""
    rot = np.array(part.rotation, dtype=np.float64)
    scl = np.array(part.scale, dtype=np.float64)
    n = len(rot)
    err = np.abs(np.swapaxes(rot, -1, -2) @ rot - np.eye(3)).max(axis=(1, 2))
    bad = err > 1e-6
    if not np.any(bad):
        return rot, scl
    lin = rot * scl[:, None, :]                                     # R diag(s) [F, 3, 3]
    # the nearest good frame's rotation (forward fill, then back fill; identity if none)
    idx = np.where(bad, -1, np.arange(n))
    fwd = np.maximum.accumulate(idx)
    back = np.minimum.accumulate(np.where(bad, n, np.arange(n))[::-1])[::-1]
    near = np.where(fwd >= 0, fwd, np.where(back < n, back, -1))
    guide = np.where((near >= 0)[:, None, None], rot[np.maximum(near, 0)], np.eye(3))
    b_lin, b_guide = lin[bad], guide[bad]
    size = np.linalg.norm(b_lin, axis=1)                           # [N, 3] column lengths
    extent = max(float(np.abs(lin).max()), 1e-12)
    live = size > 1e-12 * extent
    cols = np.where(live[:, None, :], b_lin / np.where(live, size, 1.0)[:, None, :], b_guide)
    # Gram-Schmidt with the live columns first (their directions are kept exactly)
    order = np.argsort(~live, axis=1, kind="stable")               # live columns first
    take = np.take_along_axis
    u = take(cols, order[:, None, :], axis=2)
    q0 = u[:, :, 0] / np.linalg.norm(u[:, :, 0], axis=1, keepdims=True)
    q1 = u[:, :, 1] - np.sum(u[:, :, 1] * q0, 1, keepdims=True) * q0
    q1_len = np.linalg.norm(q1, axis=1, keepdims=True)
    alt = np.cross(q0, np.eye(3)[np.argmin(np.abs(q0), axis=1)])
    q1 = np.where(q1_len > 1e-9, q1 / np.maximum(q1_len, 1e-300),
                  alt / np.linalg.norm(alt, axis=1, keepdims=True))
    q2 = np.cross(q0, q1)
    q = np.stack([q0, q1, q2], axis=2)
    sign = np.sign(np.sum(q2 * u[:, :, 2], axis=1))                # keep the third column's
    q[:, :, 2] *= np.where(sign == 0, 1.0, sign)[:, None]          # sense (det may go -1)
    out = np.empty_like(q)
    np.put_along_axis(out, order[:, None, :], q, axis=2)           # back to x, y, z columns
    new_s = np.where(live, size, 0.0)
    if np.abs(out * new_s[:, None, :] - b_lin).max() > 1e-9 * max(extent, 1.0):
        f = int(np.flatnonzero(bad)[0])
        raise MusclemotionError(f"{part.name}: frame {f}: the transform is not a rotation "
                                "and a per-axis scale (it shears); glTF TRS cannot hold it",
                                file=path)
    rot[bad], scl[bad] = out, new_s
    return rot, scl


def _morph_axes(scl: np.ndarray, normals: np.ndarray) -> tuple[int, ...]:
    """Axes along which to carry the scale as morph-target weights instead of a scale
    track: when one or two axes change (the others stay constant), the scale there is
    never negative, and every normal is perpendicular to them -- or the axis only
    collapses to 0 now and then (a zero-length tendon piece) -- so shading under the
    constant node scale is the same wherever the shape is not flat.  ``()`` when a scale
    track is as cheap."""
    varying = tuple(int(a) for a in range(3)
                    if not _is_constant(scl[:, a], CONSTANT_TOLERANCE))
    if not 1 <= len(varying) <= 2:
        return ()
    n = np.asarray(normals, dtype=np.float64)
    for a in varying:
        top = scl[:, a].max()
        if np.any(scl[:, a] < 0) or top <= 0:
            return ()
        on_off = np.all((np.abs(scl[:, a] - top) <= CONSTANT_TOLERANCE * max(top, 1.0))
                        | (scl[:, a] <= CONSTANT_TOLERANCE))
        if np.abs(n[:, a]).max() > 1e-6 and not on_off:
            return ()
    return varying


def _quat_to_matrix_raw(q: np.ndarray) -> np.ndarray:
    """``[..., 4]`` (x, y, z, w) -> ``[..., 3, 3]`` with the unit-quaternion formula applied
    as is (what three.js does with a slightly non-unit quaternion)."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _quantized_rotations(q: np.ndarray, rot: np.ndarray, scl: np.ndarray, verts: np.ndarray,
                         budget_m: float | np.ndarray, offset: np.ndarray | None = None
                         ) -> np.ndarray | None:
    """``[F, 4]`` int16 (normalized) quaternions for ``q``, or None if some vertex would
    move by more than ``budget_m`` metres (or ``[F]``, per frame) in some frame (measured
    on every vertex, the
    stored rotation used un-normalized, the worst a client may do, and normalized).
    Each component is rounded to nearest or one step off, whichever of the 81 choices
    moves the mesh's extreme vertices (the farthest from the node and the extremes along
    each axis) least.
    ``offset`` (metres, ``[3]`` or per frame ``[F, 3]``): the vertices sit at ``offset +
    scl * verts`` in the rotated frame (a pivot's scale node, or a translation morph's
    displacement :func:`_translation_morph`)."""
    lo = np.round(q * 32767.0)
    steps = np.arange(3 ** 4)[:, None] // 3 ** np.arange(4)[None, :] % 3 - 1   # [81, 4]
    cand = np.clip(lo[:, None, :] + steps[None], -32767, 32767)           # [F, 81, 4]
    qc = cand / 32767.0
    raw = _quat_to_matrix_raw(qc) - rot[:, None]                          # [F, 81, 3, 3]
    unit = _quat_to_matrix_raw(qc / np.linalg.norm(qc, axis=-1, keepdims=True)) \
        - rot[:, None]
    x = verts[None, :, :] * scl[:, None, :]                               # [F, V, 3]
    if offset is not None:
        x = x + _per_frame(offset)
    x0 = x[0]
    pick = np.unique(np.concatenate([x0.argmax(axis=0), x0.argmin(axis=0),
                                     [np.argmax(np.linalg.norm(x0, axis=1))]]))
    xp = x[:, pick]                                                       # [F, P, 3]
    xp = np.swapaxes(xp, 1, 2)[:, None]                                  # [F, 1, 3, P]
    err = np.maximum(np.sum((raw @ xp) ** 2, axis=2),
                     np.sum((unit @ xp) ** 2, axis=2)).max(axis=2)        # [F, 81] (m^2)
    best = np.argmin(err, axis=1)
    frames = np.arange(len(q))
    xt = np.swapaxes(x, 1, 2)                                            # [F, 3, V]
    moved = np.maximum(np.sum((raw[frames, best] @ xt) ** 2, axis=1),
                       np.sum((unit[frames, best] @ xt) ** 2, axis=1))    # [F, V] (m^2)
    if np.any(np.sqrt(moved.max(axis=1)) > budget_m):
        return None
    return cand[frames, best].astype(np.int16)


def _reach(verts: np.ndarray, scl: np.ndarray, offset: np.ndarray | None) -> np.ndarray:
    """``[F]`` the farthest any vertex is from the node's origin (metres): vertices at
    ``offset + scl * verts`` (``offset`` ``[3]``, ``[F, 3]`` or None)."""
    v = verts[None, :, :] * scl[:, None, :]
    if offset is not None:
        v = v + _per_frame(offset)
    return np.linalg.norm(v, axis=2).max(axis=1)


def _per_frame(offset: np.ndarray) -> np.ndarray:
    """An offset ``[3]`` or ``[F, 3]`` shaped to add to vertices ``[F, V, 3]``."""
    offset = np.asarray(offset, dtype=np.float64)
    return offset[:, None, :] if offset.ndim == 2 else offset


def _uint16_weights(weights: np.ndarray) -> np.ndarray:
    """Morph weights in ``[0, 1]`` as normalized uint16."""
    return np.round(np.clip(weights, 0.0, 1.0) * 65535.0).astype(np.uint16)


def _rounding_error(weights: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """``[F]`` the most (metres) 16-bit rounding of morph ``weights`` ``[F, k]`` moves a
    vertex in each frame: a unit of weight ``k`` moves it by at most ``gain[:, k, a]``
    metres along mesh axis ``a`` (``gain`` ``[F, k, 3]``, see :func:`_axis_gain`)."""
    dw = np.abs(_uint16_weights(weights) / 65535.0 - weights)                 # [F, k]
    return np.linalg.norm(np.einsum("fk,fka->fa", dw, gain), axis=1)


def _axis_gain(gain: np.ndarray, axes: Sequence[Sequence[int]]) -> np.ndarray:
    """``[F, k, 3]`` per-axis gains (metres a unit weight) of ``k`` weights: weight ``k``
    moves a vertex by at most ``gain[:, k]`` metres (``[F, k]``) along each of the mesh
    axes ``axes[k]``."""
    onto = np.zeros((len(axes), 3))
    for k, a in enumerate(axes):
        onto[k, list(a)] = 1.0
    return np.asarray(gain, dtype=np.float64)[:, :, None] * onto[None]


def _rotation_distance(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """``[F]`` the spectral norm ``|R(q1) - R(q2)|_2`` of unit quaternions ``[F, 4]``: the
    most a unit vector moves, ``2 sin(theta / 2)`` for the angle ``theta`` between them,
    from the chord ``c = |q1 -+ q2|`` (``2 c sqrt(1 - c^2 / 4)``, no cancellation)."""
    c = np.minimum(np.linalg.norm(q1 - q2, axis=-1), np.linalg.norm(q1 + q2, axis=-1))
    return 2.0 * c * np.sqrt(np.maximum(1.0 - 0.25 * c * c, 0.0))


def _key_frames(n: int, error_of, budget: float | np.ndarray, per_frame: bool = False
                ) -> tuple[np.ndarray, float | np.ndarray]:
    """The frames to keep as LINEAR keys of a track over ``n`` frames so that
    ``error_of(keys)`` (``[n]`` per-frame error, metres, of the track interpolated between
    ``keys``) stays within ``budget`` (metres, or ``[n]`` per frame): starting from the
    first and last frame, each segment still over budget gets its worst frame as a new
    key (and, after a few rounds, its midpoint too, so the rounds are O(log n));
    vectorised over frames.  Returns ``(keys, worst error)`` -- the error ``[n]`` of
    every frame when ``per_frame`` -- (a key's own error, its stored value's rounding, is
    not refined away: the error may exceed ``budget`` there)."""
    limit = np.broadcast_to(np.asarray(budget, dtype=np.float64), (n,))
    keys = np.array([0, n - 1]) if n > 1 else np.array([0])
    frames = np.arange(n)
    for round_ in range(64):
        e = error_of(keys)
        over = e - limit
        off_key = np.ones(n, bool)
        off_key[keys] = False
        if n < 3 or not np.any(over[off_key] > 0):
            break
        seg = np.clip(np.searchsorted(keys, frames, side="right") - 1, 0, len(keys) - 2)
        between = over.copy()
        between[keys] = -np.inf                   # a key's own error is its stored value's
        seg_max = np.maximum.reduceat(between, keys[:-1])
        bad = (seg_max[seg] > 0) & (between == seg_max[seg])
        _, first = np.unique(seg[bad], return_index=True)
        new = frames[bad][first]
        if round_ >= 4:
            bad_seg = np.flatnonzero(seg_max > 0)
            new = np.concatenate([new, (keys[bad_seg] + keys[bad_seg + 1]) // 2])
        new = np.setdiff1d(new, keys)
        if not len(new):
            break
        keys = np.union1d(keys, new)
    return keys, (e if per_frame else float(e.max()))


def _between(times: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                           np.ndarray]:
    """For every frame: the key before it, the key after it (indices into ``keys``) and
    the interpolation parameter ``u`` ``[F, 1]``, as a client computes them from float32
    key times."""
    t = times.astype(np.float32).astype(np.float64)
    i = np.clip(np.searchsorted(keys, np.arange(len(t)), side="right") - 1, 0,
                max(len(keys) - 2, 0))
    j = np.minimum(i + 1, len(keys) - 1)
    span = np.where(j > i, t[keys[j]] - t[keys[i]], 1.0)
    u = np.clip((t - t[keys[i]]) / span, 0.0, 1.0)[:, None]
    return keys[i], keys[j], u


def _lerp_keys(times: np.ndarray, keys: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` ``[F, k]`` sampled at every frame from its ``keys`` (LINEAR)."""
    a, b, u = _between(times, keys)
    return (1.0 - u) * values[a] + u * values[b]


def _slerp_keys(times: np.ndarray, keys: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``q`` ``[F, 4]`` sampled at every frame from its ``keys`` by
    shortest-path slerp (glTF LINEAR rotation)."""
    a, b, u = _between(times, keys)
    qa, qb = q[a], q[b]
    d = np.sum(qa * qb, axis=1, keepdims=True)
    qb = np.where(d < 0, -qb, qb)
    th = np.arccos(np.clip(np.abs(d), 0.0, 1.0))
    sin = np.sin(th)
    small = sin < 1e-6
    wa = np.where(small, 1 - u, np.sin((1 - u) * th) / np.where(small, 1.0, sin))
    wb = np.where(small, u, np.sin(u * th) / np.where(small, 1.0, sin))
    out = wa * qa + wb * qb
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _thin_part_tracks(times: np.ndarray, t: np.ndarray, rot: np.ndarray, q_out: np.ndarray,
                      scl: np.ndarray | None, verts: np.ndarray, budget_m: float,
                      offset: np.ndarray | None = None, weights: np.ndarray | None = None,
                      w_gain: np.ndarray | None = None,
                      node_scl: np.ndarray | None = None, morph_d: np.ndarray | None = None,
                      reserve: float | np.ndarray = 0.0, w_int16: bool = False
                      ) -> tuple[dict[str, np.ndarray | None], np.ndarray | None]:
    """Key frames of a part's translation ``"t"``, rotation ``"r"``, scale ``"s"`` and
    morph weights ``"w"`` tracks such that LINEAR playback moves no vertex by more than
    ``budget_m`` metres in any frame, each frame's budget shared in turn: the rotation
    gets :data:`ROTATION_SHARE` of the budget less ``reserve`` (the 16-bit weights'
    rounding that frame, metres, ``[F]`` or a number; its error is its stored value
    against the true ``rot`` ``dM``, bounded by the smaller of ``|dM|_2`` times the
    part's reach and ``sum_i |dM e_i|`` times its extent along axis ``i`` that frame,
    plus the int16 rounding for a client that does not renormalise, times the reach),
    the translation half of what the rotation and ``reserve`` leave, the weights (half
    of the rest when a scale track follows, else all of it -- never less than
    ``reserve``) and the scale what remains (per-axis error times the mesh's extent on
    it).

    ``scl`` ``[F, 3]``: the part's scale (the vertices' size in the rotated frame);
    ``node_scl``: the node's scale track when there is one (None: a constant scale).
    ``weights`` ``[F, k]`` in ``[0, 1]``: the morph weights, a unit of weight ``k``
    moving the vertices by at most ``w_gain[:, k, a]`` metres along mesh axis ``a``
    (``[F, k, 3]``, :func:`_axis_gain`); normalized uint16 when ``w_int16``, else
    float.  ``morph_d`` ``[F, 3]`` (mesh units): a translation morph's displacement,
    which the node scale multiplies too.  ``offset``: as for
    :func:`_quantized_rotations` (a pivot's offset is not scaled: the scale's error
    moves ``verts``, already shifted).  A track keeps every
    frame (None) when its own key times would cost more bytes than the keys it drops.
    Returns ``(keys per track, the weights to write)``."""
    n = len(t)
    reach = _reach(verts, scl, offset)                                             # [F]
    extent = np.abs(verts).max(axis=0)                                           # [3]
    if q_out.dtype == np.int16:
        stored = q_out / 32767.0
        unit = stored / np.linalg.norm(stored, axis=1, keepdims=True)
        raw_dev = np.linalg.norm(_quat_to_matrix_raw(stored) - _quat_to_matrix_raw(unit),
                                 ord=2, axis=(1, 2)).max()
    else:
        unit = q_out.astype(np.float32).astype(np.float64)
        raw_dev = 0.0

    x = verts[None, :, :] * scl[:, None, :]
    if offset is not None:
        x = x + _per_frame(offset)
    span = np.abs(x).max(axis=1)                                          # [F, 3] metres

    q_true = _quats(rot)

    def rot_error(keys: np.ndarray) -> np.ndarray:
        # |dM x| <= min(|dM|_2 |x|, sum_i |dM e_i| |x_i|): the second is far tighter for
        # a thin part (a tendon's twist moves it by its radius, not its length)
        qi = _slerp_keys(times, keys, unit)
        d = _quat_to_matrix_raw(qi) - rot
        cols = np.sum(np.linalg.norm(d, axis=1) * span, axis=1)
        return np.minimum(_rotation_distance(qi, q_true) * reach, cols) + raw_dev * reach

    # per-frame budgets: a frame's errors add up to at most budget_m (the rotation's own
    # int16 rounding at a key is within its share: _quantized_rotations checked it)
    reserve = np.broadcast_to(np.asarray(reserve, dtype=np.float64), (n,))
    keys_r, e_r = _key_frames(n, rot_error, ROTATION_SHARE * (budget_m - reserve),
                              per_frame=True)
    t32 = t.astype(np.float32).astype(np.float64)
    keys_t, e_t = _key_frames(n, lambda k: np.linalg.norm(_lerp_keys(times, k, t32) - t,
                                                          axis=1),
                              np.maximum(budget_m - e_r - reserve, 0.0) / 2, per_frame=True)
    rest = np.maximum(budget_m - e_r - e_t, 0.0)                                   # [F]
    keys_w, e_w, w_size = None, np.zeros(n), 0
    if weights is not None:
        share = np.maximum(rest / 2 if node_scl is not None else rest, reserve)
        exact = weights

        def weight_error(stored: np.ndarray):
            def error_of(keys: np.ndarray) -> np.ndarray:
                d = np.abs(_lerp_keys(times, keys, stored) - exact)               # [F, k]
                return np.linalg.norm(np.einsum("fk,fka->fa", d, w_gain), axis=1)
            return error_of

        if w_int16:
            w16 = _uint16_weights(weights)
            w32, w_size = w16 / 65535.0, 2 * weights.shape[1]
        else:
            w16, w32, w_size = weights, weights.astype(np.float32).astype(np.float64), \
                4 * weights.shape[1]
        keys_w, e_w = _key_frames(n, weight_error(w32), share, per_frame=True)
        weights = w16
    keys_s = None
    if node_scl is not None:
        ext = extent if morph_d is None else extent + np.abs(morph_d)      # [3] or [F, 3]
        s32 = node_scl.astype(np.float32).astype(np.float64)

        def scale_error(keys: np.ndarray) -> np.ndarray:
            return np.linalg.norm((_lerp_keys(times, keys, s32) - node_scl) * ext, axis=1)

        keys_s, _ = _key_frames(n, scale_error, np.maximum(rest - e_w, 0.0))

    def worth(keys: np.ndarray | None, size: int) -> np.ndarray | None:
        return keys if keys is not None and (size + 4) * len(keys) < size * n else None

    return ({"t": worth(keys_t, 12), "r": worth(keys_r, 8 if q_out.dtype == np.int16 else 16),
             "s": worth(keys_s, 12), "w": worth(keys_w, w_size)}, weights)
