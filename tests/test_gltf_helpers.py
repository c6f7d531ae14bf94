"""Helpers for the glTF tests (no tests here): a hand-built Scene, and an independent
glTF reader/animation sampler/skinning evaluator written from the glTF 2.0 spec.

The evaluator knows nothing of musclemotion.export.gltf: it reads accessors from the
buffer bytes, samples each channel at a time (LINEAR: lerp, slerp for rotations; STEP),
composes node matrices T * R * S down the node tree, and skins vertices as
``sum_k w_k * world(joint_k) @ IBM_k @ v``.
"""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np

from musclemotion.geometry.scene import Mesh, Part, Scene

# ---------------------------------------------------------------------------------------
# a hand-built scene


def rot_xyz(ax: np.ndarray, ay: np.ndarray, az: np.ndarray) -> np.ndarray:
    """``[F, 3, 3]`` = Rz(az) @ Ry(ay) @ Rx(ax) (radians), a closed form."""
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), \
        np.sin(az)
    rx = np.zeros((len(ax), 3, 3))
    rx[:, 0, 0] = 1
    rx[:, 1, 1], rx[:, 1, 2], rx[:, 2, 1], rx[:, 2, 2] = cx, -sx, sx, cx
    ry = np.zeros_like(rx)
    ry[:, 1, 1] = 1
    ry[:, 0, 0], ry[:, 0, 2], ry[:, 2, 0], ry[:, 2, 2] = cy, sy, -sy, cy
    rz = np.zeros_like(rx)
    rz[:, 2, 2] = 1
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1] = cz, -sz, sz, cz
    return rz @ ry @ rx


def uv_sphere(n_lat: int = 8, n_lon: int = 12) -> Mesh:
    """A unit sphere (radius 1), normals = positions."""
    lat = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    ring = np.stack([np.outer(np.sin(lat), np.cos(lon)), np.repeat(np.cos(lat)[:, None],
                     n_lon, 1), np.outer(np.sin(lat), np.sin(lon))], -1).reshape(-1, 3)
    v = np.vstack([[0, 1, 0], ring, [0, -1, 0]])
    faces = []
    for i in range(n_lon):
        j = (i + 1) % n_lon
        faces.append((0, 1 + j, 1 + i))
        last = 1 + (n_lat - 2) * n_lon
        faces.append((len(v) - 1, last + i, last + j))
    for r in range(n_lat - 2):
        for i in range(n_lon):
            j = (i + 1) % n_lon
            a, b = 1 + r * n_lon + i, 1 + r * n_lon + j
            c, d = a + n_lon, b + n_lon
            faces += [(a, b, d), (a, d, c)]
    return Mesh(v, np.array(faces, dtype=np.int32), v.copy())


def unit_cylinder(n: int = 10) -> Mesh:
    """Radius 1 around local y, from y=0 to y=1 (open tube)."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([np.cos(a), np.zeros(n), np.sin(a)], -1)
    v = np.vstack([ring, ring + [0, 1, 0]])
    nrm = np.vstack([ring, ring])
    f = []
    for i in range(n):
        j = (i + 1) % n
        f += [(i, n + j, j), (i, n + i, n + j)]
    return Mesh(v, np.array(f, dtype=np.int32), nrm)


def box(size: tuple[float, float, float]) -> Mesh:
    """An axis-aligned box centred on the origin (8 vertices, corner normals)."""
    s = np.array(size) / 2
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * s
    f = np.array([(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
                  (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)],
                 dtype=np.int32)
    return Mesh(v, f, v / np.linalg.norm(v, axis=1, keepdims=True))


#: joint names and parents of the hand-built skeleton; offsets (metres, rest pose)
NAMES = ("root", "lowerback", "thorax", "rhumerus", "rradius", "lhumerus", "rfemur")
PARENTS = np.array([-1, 0, 1, 2, 3, 2, 0])
OFFSETS = np.array([[0, 0, 0], [0, 0.2, 0], [0, 0.25, 0.02], [-0.3, 0, 0], [-0.25, 0, 0],
                    [0.3, 0, 0], [0.08, -0.45, 0]])


def make_scene(n_frames: int = 24, fps: float = 30.0, seed: int = 0,
               n_muscles: int = 3) -> Scene:
    """A small animated skeleton with a bone, a stick, muscles (one mirrored), a tendon.

    Forward kinematics in closed form: R_j = R_parent @ R_local_j, start_j = end_parent
    (the root's position for its children), end_j = start_j + R_j @ offset_j.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / fps
    n_j = len(NAMES)
    rot = np.zeros((n_frames, n_j, 3, 3))
    starts = np.zeros((n_frames, n_j, 3))
    ends = np.zeros((n_frames, n_j, 3))
    for j in range(n_j):
        amp = rng.uniform(0.2, 1.2, 3)
        freq = rng.uniform(0.3, 2.0, 3)
        ph = rng.uniform(0, 6, 3)
        if NAMES[j] == "lowerback":  # a joint with no rotation channels: constant track
            loc = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
        else:
            loc = rot_xyz(*(amp[k] * np.sin(2 * np.pi * freq[k] * t + ph[k]) for k in range(3)))
        p = PARENTS[j]
        if p < 0:
            rot[:, j] = loc
            starts[:, j] = np.stack([0.5 * t, 0.9 + 0.05 * np.sin(3 * t), -0.2 * t], -1)
            ends[:, j] = starts[:, j]
        else:
            rot[:, j] = rot[:, p] @ loc
            starts[:, j] = ends[:, p]
            ends[:, j] = starts[:, j] + np.einsum("fij,j->fi", rot[:, j], OFFSETS[j])

    sphere, cyl = uv_sphere(), unit_cylinder()
    parts: list[Part] = []
    # a rigid bone on rhumerus: fixed offset (rotation, translation) from the joint frame
    j = NAMES.index("rhumerus")
    q0 = rot_xyz(np.array([0.3]), np.array([-0.2]), np.array([0.5]))[0]
    r_b = rot[:, j] @ q0
    t_b = starts[:, j] + np.einsum("fij,j->fi", rot[:, j], [-0.15, 0.01, 0.0])
    parts.append(Part("bone/rhumerus", "bones", "bone", box((0.28, 0.04, 0.05)), t_b, r_b,
                      np.ones((n_frames, 3)), side="right", joint="rhumerus"))
    # a stick on lhumerus: cylinder from start to end, constant scale
    j = NAMES.index("lhumerus")
    to_x = rot_xyz(np.zeros(1), np.zeros(1), np.array([-np.pi / 2]))[0]  # local y -> x
    parts.append(Part("stick/lhumerus", "skeleton", "stick", cyl, starts[:, j].copy(),
                      rot[:, j] @ to_x, np.tile([0.01, 0.3, 0.01], (n_frames, 1)),
                      side="left", joint="lhumerus"))
    # muscles: bellies along the arm, volume-preserving scale, one mirrored (det -1)
    for m in range(n_muscles):
        side = "right" if m % 2 == 0 else "left"
        hum = NAMES.index("rhumerus" if side == "right" else "lhumerus")
        c = starts[:, hum] + 0.5 * (ends[:, hum] - starts[:, hum]) + 0.01 * m
        stretch = 1 + 0.2 * np.sin(2 * np.pi * (0.5 + 0.1 * m) * t)
        length = 0.12 * stretch
        radius = 0.03 / np.sqrt(stretch)
        scale = np.stack([radius, length, radius * 1.2], -1)
        r = rot[:, hum] @ to_x
        if m >= 1:  # sliding and turning on the bone (muscle 0 only swells)
            c = c + 0.01 * np.sin(5 * t + m)[:, None]
            r = r @ rot_xyz(0.2 * np.sin(3 * t + m), 0 * t, 0.1 * np.cos(2 * t))
        if m == 1:
            r = r @ np.diag([-1.0, 1.0, 1.0])  # improper: a mirrored part
        parts.append(Part(f"muscle/{side}/biceps_{m}/0", "muscles", "muscle", sphere, c, r,
                          scale, side=side, muscle=f"biceps_{m}", segment=0))
    # a tendon: cylinder from the radius end to the muscle, changing length
    rr = NAMES.index("rradius")
    a, b = ends[:, rr], parts[-1].translation
    d = b - a
    length = np.linalg.norm(d, axis=1)
    y = d / length[:, None]
    x = np.cross(y, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    z = np.cross(x, y)
    r_t = np.stack([x, y, z], -1)
    parts.append(Part("tendon/right/biceps_0/distal/0", "tendons", "tendon", cyl, a, r_t,
                      np.stack([np.full(n_frames, 0.004), length, np.full(n_frames, 0.004)],
                               -1), side="right", muscle="biceps_0", segment=0))
    # a short tendon piece (2-3 cm) sweeping around: small enough for int16 rotations
    hum = NAMES.index("rhumerus")
    sweep = rot_xyz(0.8 * np.sin(2 * t), 0.5 * np.cos(3 * t), 0.3 * t)
    parts.append(Part("tendon/right/biceps_0/proximal/0", "tendons", "tendon", cyl,
                      starts[:, hum].copy(), sweep,
                      np.stack([np.full(n_frames, 0.003), 0.025 + 0.005 * np.sin(4 * t),
                                np.full(n_frames, 0.003)], -1),
                      side="right", muscle="biceps_0", segment=0))
    return Scene(parts=tuple(parts), times_s=t, fps=fps, joint_names=NAMES,
                 joint_parents=PARENTS.copy(), joint_positions=ends, joint_starts=starts,
                 joint_rotations=rot, frame_numbers=np.arange(1, n_frames + 1),
                 title="synthetic")


def with_straight_belly(scene: Scene) -> tuple[Scene, Part]:
    """``scene`` plus a belly on a rigid tendon (``muscle/right/straight/0``): its centre a
    fixed point on the right humerus plus, along its own turning axes, a fixed offset
    (the tendon) and a fixed share of its own changing size (its half length)."""
    import dataclasses
    t = scene.times_s
    j = NAMES.index("rhumerus")
    r_j = scene.joint_rotations[:, j]
    anchor = np.array([-0.05, 0.02, 0.01])
    r = r_j @ rot_xyz(0.6 * np.sin(2 * t), 0.3 * np.cos(3 * t), 0.2 * np.sin(t))
    stretch = 1 + 0.25 * np.sin(4 * t)
    scl = np.stack([0.02 / np.sqrt(stretch), 0.025 / np.sqrt(stretch), 0.06 * stretch], -1)
    u, c = np.array([0.0, 0.004, 0.03]), np.array([0.0, 0.0, 1.0])
    centre = (scene.joint_starts[:, j] + np.einsum("fij,j->fi", r_j, anchor)
              + np.einsum("fij,fj->fi", r, u + scl * c))
    belly = Part("muscle/right/straight/0", "muscles", "muscle", uv_sphere(), centre, r, scl,
                 side="right", muscle="straight", segment=0)
    return dataclasses.replace(scene, parts=(*scene.parts, belly)), belly


# ---------------------------------------------------------------------------------------
# an independent glTF evaluator

_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
           5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


class GltfFile:
    """A .glb / .gltf read with pygltflib, with accessors decoded by hand."""

    def __init__(self, path: str | Path) -> None:
        import pygltflib
        self.path = Path(path)
        self.doc = pygltflib.GLTF2().load(str(path))
        buf = self.doc.buffers[0]
        if buf.uri and buf.uri.startswith("data:"):
            self.blob = base64.b64decode(buf.uri.split(",", 1)[1])
        elif buf.uri:
            self.blob = (self.path.parent / buf.uri).read_bytes()
        else:
            self.blob = self.doc.binary_blob()
        self.parent = {c: i for i, n in enumerate(self.doc.nodes) for c in (n.children or [])}

    def accessor(self, index: int) -> np.ndarray:
        """Accessor ``index`` decoded to float64 ``[count, k]`` (MAT4: ``[count, 4, 4]``)."""
        if not hasattr(self, "_cache"):
            self._cache: dict[int, np.ndarray] = {}
        if index not in self._cache:
            self._cache[index] = self._decode(index)
        return self._cache[index]

    def _decode(self, index: int) -> np.ndarray:
        acc = self.doc.accessors[index]
        dt = np.dtype(_DTYPES[acc.componentType])
        k = _NCOMP[acc.type]
        if acc.bufferView is None:               # all zeros, unless sparse says otherwise
            rows = np.zeros((acc.count, k), dt)
        else:
            view = self.doc.bufferViews[acc.bufferView]
            start = (view.byteOffset or 0) + (acc.byteOffset or 0)
            stride = view.byteStride or dt.itemsize * k
            raw = np.frombuffer(self.blob, dtype=np.uint8, count=stride * (acc.count - 1)
                                + dt.itemsize * k, offset=start)
            rows = np.lib.stride_tricks.as_strided(
                raw, (acc.count, dt.itemsize * k), (stride, 1)).copy().view(dt)
        if acc.sparse is not None:               # spec 3.6.2.3: substitute the values
            sp = acc.sparse
            iv = self.doc.bufferViews[sp.indices.bufferView]
            idt = np.dtype(_DTYPES[sp.indices.componentType])
            idx = np.frombuffer(self.blob, idt, sp.count, (iv.byteOffset or 0)
                                + (sp.indices.byteOffset or 0)).astype(np.int64)
            vv = self.doc.bufferViews[sp.values.bufferView]
            vals = np.frombuffer(self.blob, dt, sp.count * k, (vv.byteOffset or 0)
                                 + (sp.values.byteOffset or 0)).reshape(sp.count, k)
            assert np.all(np.diff(idx) > 0), "sparse indices must increase strictly"
            rows = rows.copy()
            rows[idx] = vals
        out = rows.astype(np.float64)
        if acc.normalized:
            out = out / float(np.iinfo(dt).max)
        if acc.type == "MAT4":
            out = out.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major in the file
        return out

    def node_index(self, name: str) -> int:
        hits = [i for i, n in enumerate(self.doc.nodes) if n.name == name]
        assert len(hits) == 1, f"{len(hits)} nodes named {name!r}"
        return hits[0]

    # ---- animation ------------------------------------------------------------------
    def sample(self, times_s: np.ndarray, animation: int = 0) -> list[dict[str, np.ndarray]]:
        """Each node's local translation, rotation (xyzw), scale ``[T, k]`` and morph
        weights ``[T, n]`` at ``times_s`` (the node's defaults where nothing is animated)."""
        times_s = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
        n_t = len(times_s)
        out = []
        for n in self.doc.nodes:
            w = getattr(n, "weights", None)  # pygltflib's Node lacks it: mesh default
            if w is None and n.mesh is not None:
                w = self.doc.meshes[n.mesh].weights
            out.append({
                "translation": np.tile(np.array(n.translation or [0, 0, 0], float), (n_t, 1)),
                "rotation": np.tile(np.array(n.rotation or [0, 0, 0, 1], float), (n_t, 1)),
                "scale": np.tile(np.array(n.scale or [1, 1, 1], float), (n_t, 1)),
                "weights": np.tile(np.array(w or [], float), (n_t, 1))})
        if not self.doc.animations:
            return out
        anim = self.doc.animations[animation]
        for ch in anim.channels:
            s = anim.samplers[ch.sampler]
            key_t = self.accessor(s.input)[:, 0]
            vals = self.accessor(s.output)
            if ch.target.path == "weights":
                vals = vals.reshape(len(key_t), -1)
            out[ch.target.node][ch.target.path] = _interpolate(
                key_t, vals, times_s, s.interpolation, ch.target.path == "rotation")
        return out

    def world_matrices(self, times_s: np.ndarray | float) -> np.ndarray:
        """``[T, N, 4, 4]`` world matrix of every node at each time (``[N, 4, 4]`` for one
        float time); morph weights of the same times are left in ``self.weights``."""
        single = np.ndim(times_s) == 0
        trs = self.sample(times_s)
        self.weights = [x["weights"] for x in trs]
        local = np.stack([_trs_matrix(x["translation"], x["rotation"], x["scale"])
                          for x in trs], axis=1)                          # [T, N, 4, 4]
        world = np.zeros_like(local)
        done = np.zeros(local.shape[1], bool)

        def get(i: int) -> np.ndarray:
            if not done[i]:
                p = self.parent.get(i)
                world[:, i] = local[:, i] if p is None else get(p) @ local[:, i]
                done[i] = True
            return world[:, i]

        for i in range(local.shape[1]):
            get(i)
        if single:
            self.weights = [w[0] for w in self.weights]
            return world[0]
        return world

    def skinned_vertices(self, node: int, world: np.ndarray,
                         vertices: np.ndarray | None = None) -> np.ndarray:
        """World positions of a skinned mesh node's vertices (first primitive), for world
        matrices ``[N, 4, 4]`` (-> ``[V, 3]``) or ``[T, N, 4, 4]`` (-> ``[T, V, 3]``).
        ``vertices``: the mesh's positions to skin (``[V, 3]`` or ``[T, V, 3]``, e.g. after
        its morph targets, :meth:`mesh_vertices`); default its POSITION."""
        n = self.doc.nodes[node]
        skin = self.doc.skins[n.skin]
        prim = self.doc.meshes[n.mesh].primitives[0]
        v = self.accessor(prim.attributes.POSITION) if vertices is None else vertices
        joints = self.accessor(prim.attributes.JOINTS_0).astype(int)
        weights = self.accessor(prim.attributes.WEIGHTS_0)
        ibm = self.accessor(skin.inverseBindMatrices)
        jm = world[..., skin.joints, :, :] @ ibm                 # [..., K, 4, 4]
        vh = np.concatenate([v, np.ones((*v.shape[:-1], 1))], axis=-1)
        out = 0.0
        for k in range(4):
            m = jm[..., joints[:, k], :, :]                       # [..., V, 4, 4]
            out = out + weights[:, k:k + 1] * np.einsum("...vij,...vj->...vi", m, vh)
        return out[..., :3]

    def mesh_vertices(self, node: int, weights: np.ndarray | None = None) -> np.ndarray:
        """Local vertices of a node's mesh (first primitive) with its morph targets applied
        by ``weights`` (``[n]`` -> ``[V, 3]``, ``[T, n]`` -> ``[T, V, 3]``; default: the
        weights of the last :meth:`world_matrices` call)."""
        prim = self.doc.meshes[self.doc.nodes[node].mesh].primitives[0]
        v = self.accessor(prim.attributes.POSITION)
        if not prim.targets:
            return v
        w = self.weights[node] if weights is None else weights
        w = np.asarray(w, dtype=float)
        out = np.broadcast_to(v, (*w.shape[:-1], *v.shape)).copy()
        for k, target in enumerate(prim.targets):
            pos = target["POSITION"] if isinstance(target, dict) else target.POSITION
            out = out + w[..., k, None, None] * self.accessor(pos)
        return out


def _trs_matrix(translation: np.ndarray, rotation: np.ndarray, scale: np.ndarray
                ) -> np.ndarray:
    """``[T, 4, 4]`` = T * R * S, the quaternion used as given (no normalisation: the
    strictest reading; three.js's Matrix4.compose does the same)."""
    x, y, z, w = rotation.T
    r = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)
    m = np.zeros((len(translation), 4, 4))
    m[:, :3, :3] = r * scale[:, None, :]
    m[:, :3, 3] = translation
    m[:, 3, 3] = 1.0
    return m


def _interpolate(key_t: np.ndarray, vals: np.ndarray, t: np.ndarray, mode: str,
                 is_rotation: bool) -> np.ndarray:
    """Sample a channel at times ``t`` ``[T]`` (clamped outside the keys): STEP, or LINEAR
    with slerp for rotations; exactly the key value at a key time."""
    i = np.clip(np.searchsorted(key_t, t, side="right") - 1, 0, len(key_t) - 1)
    if mode == "STEP" or len(key_t) == 1:
        return vals[i]
    assert mode == "LINEAR", mode
    j = np.minimum(i + 1, len(key_t) - 1)
    span = np.where(j > i, key_t[j] - key_t[i], 1.0)
    u = np.clip((t - key_t[i]) / span, 0.0, 1.0)[:, None]
    a, b = vals[i], vals[j]
    if not is_rotation:
        return (1 - u) * a + u * b
    d = np.sum(a * b, axis=1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d)
    th = np.arccos(np.clip(d, -1.0, 1.0))
    sin = np.sin(th)
    small = sin < 1e-6
    wa = np.where(small, 1 - u, np.sin((1 - u) * th) / np.where(small, 1.0, sin))
    wb = np.where(small, u, np.sin(u * th) / np.where(small, 1.0, sin))
    q = wa * a + wb * b
    between = (u > 0) & (u < 1)  # at a key time the key itself, as given
    return np.where(between, q / np.linalg.norm(q, axis=1, keepdims=True), np.where(
        u <= 0, a, b))
