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
  one shared time accessor (the scene's ``times_s``, seconds), a rotation track per
  joint, a translation track on the root (and on any joint whose offset changes, e.g. an
  ``l`` channel), and translation / rotation / scale tracks on every animated part node.
  Keys are the exported frames themselves (LINEAR), so sampling at a frame time gives
  that frame exactly (to float32; the key times are float32 seconds too, so a client
  asking for ``f / fps`` in float64 may land up to one float32 step, ~0.5 us at 8 s, past
  the key).  Tracks whose value never changes are dropped
  (``keep_constant_tracks=False``) -- the node's default TRS carries the value.  Node
  defaults are the **first frame**, so a viewer that does not play the animation shows
  frame 0 consistently for all parts.
* **Rigid parts** (``part.joint`` set: bones, sticks) whose transform is a fixed offset
  from their joint's node (checked over all frames to 1e-6 m) are skinned to that joint
  with weight 1 (their vertices in the bind pose).  Otherwise they are animated like
  muscles.
* **Muscle and tendon parts** -- one node each, named after the part with ``/`` written
  ``-`` (``"muscle-right-biceps_long-0"``: three.js strips ``/`` from names), with the
  part's name, layer, tissue, side, muscle and segment in the node's ``extras``.  Parts
  with the same mesh share one glTF mesh (unit spheres, cylinders, cones).  A rotation
  with determinant -1 (a mirrored part) is written as a rotation and a negative x scale.
* **Materials** -- one PBR metallic-roughness material per tissue (bone ivory, muscle
  red, tendon white, stick grey).
* Every number is float32; one buffer.

Formats: ``.glb`` is binary (one file); ``.gltf`` is JSON with the buffer embedded as a
base64 data URI (one file, about a third larger).  The file is written atomically.
"""

from __future__ import annotations

import base64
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
}

#: a rigid part is skinned when its offset from its joint varies by at most this (metres)
RIGID_TOLERANCE_M = 1e-6
#: a track is dropped as constant when it varies by at most this (metres / unit quaternion)
CONSTANT_TOLERANCE = 1e-9

_FLOAT, _UBYTE, _USHORT, _UINT = 5126, 5121, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def write_gltf(scene: Scene, path: str | os.PathLike[str], *,
               layers: Sequence[str] | None = None,
               keep_constant_tracks: bool = False) -> None:
    """Write ``scene`` to ``path`` (``.glb`` binary, or ``.gltf`` with embedded buffer).

    ``layers``: which layers' parts to include (names from
    :data:`~musclemotion.geometry.scene.LAYERS`; ``None`` = all).  The skeleton skin and
    its animation are always written.  ``keep_constant_tracks``: write a track even when
    its value never changes.  Raises :class:`~musclemotion.errors.MusclemotionError` for
    an unknown suffix or layer, non-finite numbers, or times that do not increase.
    """
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in (".glb", ".gltf"):
        raise MusclemotionError(f"glTF output must end in .glb or .gltf, not {suffix!r}",
                                file=path)
    gltf = _build(scene, layers, keep_constant_tracks, path)
    with atomic_path(path) as tmp:
        if suffix == ".glb":
            gltf.save_binary(str(tmp))
        else:
            gltf.save_json(str(tmp))


def scene_to_gltf(scene: Scene, *, layers: Sequence[str] | None = None,
                  keep_constant_tracks: bool = False, embed: bool = False) -> object:
    """The ``pygltflib.GLTF2`` document :func:`write_gltf` writes (buffer as binary blob,
    or as a base64 data URI when ``embed``)."""
    g = _build(scene, layers, keep_constant_tracks, None, embed=embed)
    return g


# ----------------------------------------------------------------------------------------
# building blocks


class _Buffer:
    """Collects binary chunks, buffer views and accessors of one glTF buffer."""

    def __init__(self, gltf: object) -> None:
        self.gltf = gltf
        self.chunks: list[bytes] = []
        self.size = 0

    def view(self, data: bytes, target: int | None = None) -> int:
        import pygltflib as g
        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        self.gltf.bufferViews.append(g.BufferView(buffer=0, byteOffset=self.size,
                                                  byteLength=len(data), target=target))
        self.chunks.append(data)
        self.size += len(data)
        return len(self.gltf.bufferViews) - 1

    def accessor(self, array: np.ndarray, kind: str, *, target: int | None = None,
                 minmax: bool = False, component: int = _FLOAT) -> int:
        """Add ``array`` ([N] or [N, k]) as one accessor of type ``kind`` (SCALAR, VEC3...)."""
        import pygltflib as g
        dtype = {_FLOAT: np.float32, _UBYTE: np.uint8, _USHORT: np.uint16,
                 _UINT: np.uint32}[component]
        a = np.ascontiguousarray(array, dtype=dtype)
        count = a.shape[0]
        flat = a.reshape(count, -1)
        view = self.view(a.tobytes(), target)
        acc = g.Accessor(bufferView=view, byteOffset=0, componentType=component,
                         count=count, type=kind)
        if minmax:
            acc.min = [float(x) for x in flat.min(axis=0)]
            acc.max = [float(x) for x in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def blob(self) -> bytes:
        data = b"".join(self.chunks)
        return data + b"\0" * ((-len(data)) % 4)


@dataclass
class _Track:
    """One node's animated property over all frames."""

    node: int
    path: str           # "translation" | "rotation" | "scale"
    values: np.ndarray  # [F, 3] or [F, 4]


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


def _check_finite(name: str, *arrays: np.ndarray) -> None:
    for a in arrays:
        if not np.all(np.isfinite(a)):
            raise MusclemotionError(f"{name}: non-finite numbers, cannot export to glTF")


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
           path: str | None, *, embed: bool | None = None) -> object:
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
                  times)

    gltf = g.GLTF2(asset=g.Asset(version="2.0", generator=f"musclemotion {__version__}"))
    buf = _Buffer(gltf)
    used_names: set[str] = set()
    tracks: list[_Track] = []

    def add_track(node: int, prop: str, values: np.ndarray) -> None:
        if keep_constant or n_frames > 1 and not _is_constant(values):
            tracks.append(_Track(node, prop, values))

    # ---- skeleton: joint nodes at each bone's start, with its global rotation ----------
    names = tuple(scene.joint_names)
    parents = np.asarray(scene.joint_parents, dtype=int)
    n_joints = len(names)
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

    if n_joints == 0 or np.any(parents >= n_joints) or not np.any(parents < 0):
        raise MusclemotionError("the scene's joint hierarchy has no root", file=path)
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
    mesh_cache: dict[tuple[bytes, bytes, bytes, str], int] = {}
    group_nodes: dict[str, int] = {}
    skinned_roots: list[int] = []
    joint_index = {n: i for i, n in enumerate(names)}
    jcomp = _UBYTE if len(skin_joints) < 256 else _USHORT

    for part in parts:
        _check_finite(part.name, part.translation, part.rotation, part.scale,
                      part.mesh.vertices)
        extras = {"part": part.name, "layer": part.layer, "tissue": part.tissue,
                  "side": part.side, "muscle": part.muscle, "segment": int(part.segment)}
        if part.joint:
            extras["joint"] = part.joint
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
                NORMAL=buf.accessor(bind_n, "VEC3", target=_ARRAY_BUFFER),
                JOINTS_0=buf.accessor(np.tile([j, 0, 0, 0], (len(verts), 1)), "VEC4",
                                      target=_ARRAY_BUFFER, component=jcomp),
                WEIGHTS_0=buf.accessor(np.tile([1.0, 0, 0, 0], (len(verts), 1)), "VEC4",
                                       target=_ARRAY_BUFFER))
            gltf.meshes.append(g.Mesh(name=part.name, primitives=[g.Primitive(
                attributes=attrs, indices=indices(faces, len(verts)),
                material=material(part.tissue))]))
            gltf.nodes.append(g.Node(name=_node_name(part.name, used_names),
                                     mesh=len(gltf.meshes) - 1, skin=0, extras=extras))
            skinned_roots.append(len(gltf.nodes) - 1)
            continue

        # animated part: node TRS = the part's own translation, rotation, scale
        rot = np.array(part.rotation, dtype=np.float64)
        scl = np.array(part.scale, dtype=np.float64)
        mirrored = np.linalg.det(rot) < 0
        if np.any(mirrored):
            rot[mirrored] = rot[mirrored] * np.array([-1.0, 1.0, 1.0])  # R @ diag(-1, 1, 1)
            scl[mirrored, 0] *= -1.0
        t = np.asarray(part.translation, dtype=np.float64)
        parent, rot, t = _best_parent(rot, t, rot_g, starts)
        q = _quats(rot)
        key = (verts.astype(np.float32).tobytes(), faces.astype(np.int64).tobytes(),
               np.asarray(part.mesh.normals, dtype=np.float32).tobytes(), part.tissue)
        if key not in mesh_cache:
            attrs = g.Attributes(
                POSITION=buf.accessor(verts, "VEC3", target=_ARRAY_BUFFER, minmax=True),
                NORMAL=buf.accessor(_unit_normals(part.mesh.normals), "VEC3",
                                    target=_ARRAY_BUFFER))
            gltf.meshes.append(g.Mesh(name=f"{part.tissue}-mesh-{len(mesh_cache)}",
                                      primitives=[g.Primitive(
                                          attributes=attrs,
                                          indices=indices(faces, len(verts)),
                                          material=material(part.tissue))]))
            mesh_cache[key] = len(gltf.meshes) - 1
        gltf.nodes.append(g.Node(name=_node_name(part.name, used_names),
                                 mesh=mesh_cache[key],
                                 translation=[float(x) for x in t[0]],
                                 rotation=[float(x) for x in q[0]],
                                 scale=[float(x) for x in scl[0]], extras=extras))
        idx = len(gltf.nodes) - 1
        add_track(idx, "translation", t)
        add_track(idx, "rotation", q)
        add_track(idx, "scale", scl)
        if parent >= 0:
            gltf.nodes[parent].children.append(idx)  # joint j is node j
            extras["parent_joint"] = names[parent]
            continue
        if part.layer not in group_nodes:
            gltf.nodes.append(g.Node(name=_node_name(f"layer-{part.layer}", used_names)))
            group_nodes[part.layer] = len(gltf.nodes) - 1
        gltf.nodes[group_nodes[part.layer]].children.append(idx)

    scene_roots += skinned_roots + list(group_nodes.values())

    # ---- animation ----------------------------------------------------------------------
    if tracks:
        t32 = times.astype(np.float32)
        time_acc = buf.accessor(t32, "SCALAR", minmax=True)
        anim = g.Animation(name=scene.title or "motion")
        for tr in tracks:
            kind = "VEC4" if tr.path == "rotation" else "VEC3"
            out = buf.accessor(tr.values, kind)
            anim.samplers.append(g.AnimationSampler(input=time_acc, output=out,
                                                    interpolation="LINEAR"))
            anim.channels.append(g.AnimationChannel(
                sampler=len(anim.samplers) - 1,
                target=g.AnimationChannelTarget(node=tr.node, path=tr.path)))
        gltf.animations.append(anim)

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


def _best_parent(rot: np.ndarray, trans: np.ndarray, rot_g: np.ndarray, starts: np.ndarray
                 ) -> tuple[int, np.ndarray, np.ndarray]:
    """Where to hang an animated part so that the fewest bytes of tracks are needed.

    ``rot`` ``[F, 3, 3]`` (proper) and ``trans`` ``[F, 3]`` metres are the part's world
    rotation and translation.  Returns ``(joint, local_rot, local_trans)``: ``joint`` -1
    for the scene root (local = world), else the joint whose node frame makes the part's
    rotation and/or translation constant (e.g. a tendon anchored on a bone: its
    translation is then fixed in that bone's frame and its track is dropped).
    """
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
