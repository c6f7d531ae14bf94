"""Bones as geometry: procedural but recognisable meshes, sized to the subject.

Two families:

* **Anatomical bones** (:func:`bone_meshes`): thorax (rib cage and sternum), clavicle,
  scapula, humerus, ulna and radius of each side, in the anatomical frames of
  :mod:`musclemotion.anatomy` (so muscle attachment points line up): a part's world
  vertices are ``AnatomyPoses.origin + AnatomyPoses.rotation @ v``.  The long bones and
  the rib cage are generalised cylinders whose cross-section radius profile along the bone
  (``data/anatomy/bone_profiles.json``) was measured from the DAS3 bone meshes converted
  into our frames (:func:`measure_das3_profiles`), so tuberosities, the humeral head,
  condyles and the olecranon are where the real bone has them.  The scapula is built from
  landmarks (blade, spine, acromion, coracoid, glenoid, infraglenoid tubercle) placed at
  the attachment sites of the Holzbaur-family models.
  Any other anatomical bone (the leg's pelvis, femur, patella, tibia, talus, calcaneus,
  toes) is built from its entry in the profile table (``pieces``: ellipsoids and tubes
  placed at the model's landmarks), so a new bone needs only a table entry.
* **Mocap bones** (:func:`mocap_bone_meshes`): pelvis, femur, tibia and fibula, foot,
  skull and the cervical column, each in its ASF bone's local axis frame (a part's world
  vertices are ``poses.starts[:, j] + poses.axes[:, j] @ v``), sized by the bone lengths,
  drawn only where no anatomical bone rides on that mocap bone;
  vertebrae of the smooth spine (:func:`vertebra_meshes`) ride on
  :func:`musclemotion.anatomy.spine_frames`.

World and model frames are metres, Y up; faces counter-clockwise seen from outside;
smooth (area-weighted) vertex normals.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from ..anatomy import model as anat_model
from ..anatomy.calibration import Calibration
from ..errors import MusclemotionError
from ..skeleton import Skeleton
from .obj import transform_mesh, vertex_normals
from .scene import Mesh

MIRROR = anat_model.MIRROR


# ------------------------------------------------------------------ mesh helpers
def merge_meshes(meshes: list[Mesh]) -> Mesh:
    """One mesh holding all ``meshes`` (normals kept per part)."""
    verts, faces, norms, off = [], [], [], 0
    for m in meshes:
        verts.append(np.asarray(m.vertices, dtype=float))
        faces.append(np.asarray(m.faces, dtype=np.int64) + off)
        norms.append(np.asarray(m.normals, dtype=float))
        off += len(m.vertices)
    return Mesh(np.concatenate(verts), np.concatenate(faces).astype(np.int32),
                np.concatenate(norms))


def _orient_outward(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Faces flipped if the closed surface has negative signed volume."""
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum()
    return f if vol >= 0 else f[:, ::-1].copy()


def _mesh(v: np.ndarray, f: np.ndarray) -> Mesh:
    f = _orient_outward(v, np.asarray(f, dtype=np.int64))
    return Mesh(np.asarray(v, dtype=float), f.astype(np.int32), vertex_normals(v, f))


def _ring_faces(n_rings: int, k: int) -> list[np.ndarray]:
    r, c = np.meshgrid(np.arange(n_rings - 1), np.arange(k), indexing="ij")
    a = r * k + c
    b = r * k + (c + 1) % k
    d = (r + 1) * k + c
    e = (r + 1) * k + (c + 1) % k
    return [np.stack([a, b, e], -1).reshape(-1, 3), np.stack([a, e, d], -1).reshape(-1, 3)]


def _closed_rings(rings: np.ndarray, bottom: np.ndarray, top: np.ndarray) -> Mesh:
    """A closed surface through ``rings`` ``[N, K, 3]`` with pole vertices at both ends."""
    n, k = rings.shape[:2]
    v = np.concatenate([rings.reshape(-1, 3), bottom[None], top[None]])
    faces = _ring_faces(n, k)
    i = np.arange(k)
    faces.append(np.stack([np.full(k, n * k), (i + 1) % k, i], -1))
    faces.append(np.stack([np.full(k, n * k + 1), (n - 1) * k + i,
                           (n - 1) * k + (i + 1) % k], -1))
    return _mesh(v, np.concatenate(faces))


def _frame(axis: np.ndarray, ref: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (e1, e2) perpendicular to ``axis``: e1 the part of ``ref`` (default x)
    across it, e2 = axis x e1.  Plain float arithmetic: it is called once per ring of
    every procedural bone, where numpy's per-call overhead on 3-vectors dominated."""
    ax, ay, az = (float(c) for c in axis)
    n = math.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / n, ay / n, az / n
    rx, ry, rz = (1.0, 0.0, 0.0) if ref is None else (float(c) for c in ref)
    d = rx * ax + ry * ay + rz * az
    rx, ry, rz = rx - d * ax, ry - d * ay, rz - d * az
    if math.sqrt(rx * rx + ry * ry + rz * rz) < 1e-6:
        rx, ry, rz = -ay * ax, 1.0 - ay * ay, -ay * az
    m = math.sqrt(rx * rx + ry * ry + rz * rz)
    rx, ry, rz = rx / m, ry / m, rz / m
    return (np.array([rx, ry, rz]),
            np.array([ay * rz - az * ry, az * rx - ax * rz, ax * ry - ay * rx]))


def ellipsoid_mesh(centre: np.ndarray, axes: np.ndarray, rings: int = 10,
                   segments: int = 16) -> Mesh:
    """Ellipsoid ``centre + axes @ unit_sphere``; ``axes`` ``[3, 3]`` columns are the
    semi-axis vectors (metres)."""
    th = np.linspace(0, np.pi, rings + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    unit = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)
    a = np.asarray(axes, dtype=float)
    c = np.asarray(centre, dtype=float)
    rings_v = unit @ a.T + c
    return _closed_rings(rings_v[::-1], c - a[:, 2], c + a[:, 2])


def tube_mesh(points: np.ndarray, radii: np.ndarray, segments: int = 12,
              flatten: np.ndarray | None = None, ref: np.ndarray | None = None) -> Mesh:
    """A closed tube along the polyline ``points`` ``[N, 3]`` with radius ``radii`` ``[N]``
    (metres); ``flatten`` ``[N]`` (default 1) scales the radius along the second frame axis
    (``ref`` made perpendicular to the tube gives the first).  Ends are rounded caps."""
    p = np.asarray(points, dtype=float)
    r = np.broadcast_to(np.asarray(radii, dtype=float), (len(p),))
    fl = np.ones(len(p)) if flatten is None else np.broadcast_to(flatten, (len(p),))
    tang = np.gradient(p, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    ph = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    rings = np.empty((len(p), segments, 3))
    prev = None
    for i in range(len(p)):   # loop over polyline points (geometry build, not per frame)
        e1, e2 = _frame(tang[i], ref if prev is None else prev)
        prev = e1
        rings[i] = (p[i] + r[i] * np.cos(ph)[:, None] * e1
                    + r[i] * fl[i] * np.sin(ph)[:, None] * e2)
    return _closed_rings(rings, p[0] - tang[0] * r[0] * 0.8, p[-1] + tang[-1] * r[-1] * 0.8)


def surface_distance(points: np.ndarray, mesh: Mesh, chunk: int = 2048) -> np.ndarray:
    """``[P]`` distance (metres) from each point to the nearest point of the mesh's
    triangles (closest point on each triangle: face, edge or corner)."""
    q = np.asarray(points, dtype=float).reshape(-1, 3)
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    best = np.full(len(q), np.inf)
    for s in range(0, len(f), chunk):
        tri = v[f[s:s + chunk]]
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        ab, ac = b - a, c - a
        # project onto the plane, clamp barycentrics by solving on the edges if outside
        n = np.cross(ab, ac)
        nn = np.einsum("ij,ij->i", n, n)
        nn = np.where(nn > 0, nn, 1e-300)
        ap = q[:, None] - a[None]                                   # [P, T, 3]
        w_b = np.einsum("ptk,tk->pt", np.cross(ap, ac[None]), n) / nn
        w_c = np.einsum("ptk,tk->pt", np.cross(ab[None], ap), n) / nn
        inside = (w_b >= 0) & (w_c >= 0) & (w_b + w_c <= 1)
        proj = a[None] + w_b[..., None] * ab[None] + w_c[..., None] * ac[None]
        d_in = np.where(inside, np.linalg.norm(q[:, None] - proj, axis=-1), np.inf)
        d_edge = np.full_like(d_in, np.inf)
        for p0, p1 in ((a, b), (b, c), (c, a)):
            e = p1 - p0
            ee = np.einsum("ij,ij->i", e, e)
            t = np.einsum("ptk,tk->pt", q[:, None] - p0[None], e) / np.where(ee > 0, ee, 1.0)
            t = np.clip(t, 0.0, 1.0)
            cp = p0[None] + t[..., None] * e[None]
            d_edge = np.minimum(d_edge, np.linalg.norm(q[:, None] - cp, axis=-1))
        best = np.minimum(best, np.minimum(d_in, d_edge).min(axis=1))
    return best


def winding_numbers(points: np.ndarray, mesh: Mesh, chunk: int = 4096) -> np.ndarray:
    """``[P]`` generalised winding number of a closed, outward-wound mesh at each point
    (solid angles of its triangles over 4 pi, Van Oosterom & Strackee 1983): 1 inside,
    0 outside, 2 where two closed parts overlap."""
    q = np.asarray(points, dtype=float).reshape(-1, 3)
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    total = np.zeros(len(q))
    for s in range(0, len(f), chunk):
        tri = v[f[s:s + chunk]]
        a, b, c = (tri[None, :, i] - q[:, None] for i in range(3))     # [P, T, 3]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        num = np.einsum("ptk,ptk->pt", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ptk,ptk->pt", a, b) * lc
               + np.einsum("ptk,ptk->pt", b, c) * la + np.einsum("ptk,ptk->pt", c, a) * lb)
        total += 2.0 * np.arctan2(num, den).sum(axis=1)
    return total / (4.0 * np.pi)


def closed_parts(mesh: Mesh) -> list[Mesh]:
    """The mesh split into its connected parts (vertices shared by faces), each a mesh."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(mesh.faces, dtype=np.int64)
    n = len(mesh.vertices)
    rows, cols = np.concatenate([f[:, 0], f[:, 1]]), np.concatenate([f[:, 1], f[:, 2]])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    parts = []
    face_label = label[f[:, 0]]
    for lab in np.unique(face_label):
        sub = f[face_label == lab]
        used = np.unique(sub)
        remap = np.full(n, -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        parts.append(Mesh(np.asarray(mesh.vertices)[used], remap[sub].astype(np.int32),
                          np.asarray(mesh.normals)[used]))
    return parts


def depth_inside(points: np.ndarray, parts: list[Mesh]) -> np.ndarray:
    """``[P]`` how deep (metres) each point lies inside a union of closed meshes: the
    largest over the parts holding it (winding number > 1/2) of its distance to that
    part's surface; 0 outside every part.  A lower bound of the depth in the union where
    parts overlap.  Each part is tested only on the points inside its bounding box."""
    q = np.asarray(points, dtype=float).reshape(-1, 3)
    depth = np.zeros(len(q))
    for part in parts:
        v = np.asarray(part.vertices, dtype=float)
        near = np.flatnonzero(np.all((q >= v.min(axis=0)) & (q <= v.max(axis=0)), axis=1))
        if not len(near):
            continue
        inside = near[winding_numbers(q[near], part) > 0.5]
        if len(inside):
            depth[inside] = np.maximum(depth[inside], surface_distance(q[inside], part))
    return depth


def sample_surface(mesh: Mesh, n: int, seed: int = 0) -> np.ndarray:
    """``[n, 3]`` points spread uniformly by area over the mesh (fixed seed)."""
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                axis=1)
    rng = np.random.default_rng(seed)
    tri = rng.choice(len(f), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], -1)
    return np.einsum("nk,nkj->nj", w, v[f[tri]])


# ------------------------------------------------------------------ profiles
def measure_profile(points: np.ndarray, axis: np.ndarray, ref: np.ndarray,
                    n_slices: int = 28, n_angles: int = 24) -> dict[str, object]:
    """Radius profile of a surface sample ``points`` ``[M, 3]`` around ``axis``.

    Slices perpendicular to ``axis`` (through the origin of the coordinates); in slice i
    the centre (middle of the slice's extent) and, for each of ``n_angles`` directions
    measured from ``ref`` (made perpendicular), the largest radius of the samples in that
    angular sector.  Returns a JSON-ready dict (metres)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    e1, e2 = _frame(a, ref)
    p = np.asarray(points, dtype=float)
    t = p @ a
    lo, hi = float(t.min()), float(t.max())
    edges = np.linspace(lo, hi, n_slices + 1)
    mids = 0.5 * (edges[:-1] + edges[1:])
    half = (hi - lo) / n_slices * 0.75
    centres = np.zeros((n_slices, 2))
    radii = np.zeros((n_slices, n_angles))
    uv = np.stack([p @ e1, p @ e2], -1)
    sector = 2 * np.pi / n_angles
    for i, m in enumerate(mids):   # loop over slices of a static mesh (data preparation)
        sel = np.abs(t - m) <= half
        q = uv[sel]
        c = 0.5 * (q.min(0) + q.max(0))
        centres[i] = c
        d = q - c
        ang = np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * np.pi)
        r = np.linalg.norm(d, axis=1)
        k = np.minimum((ang / sector).astype(int), n_angles - 1)
        row = np.zeros(n_angles)
        np.maximum.at(row, k, r)
        if np.any(row == 0):                      # empty sectors: from the neighbours
            good = np.flatnonzero(row > 0)
            row = np.interp(np.arange(n_angles), good, row[good], period=n_angles)
        radii[i] = row
    return {"axis": a.tolist(), "ref": e1.tolist(), "t_m": mids.tolist(),
            "t_ends_m": [lo, hi], "centres_m": centres.tolist(), "radii_m": radii.tolist()}


def _profile_arrays(profile: dict[str, object]) -> tuple[np.ndarray, ...]:
    """A :func:`measure_profile` dict as arrays: axis, ref (e1), axis x ref (e2), heights
    ``t_m`` [N], centre offsets ``[N, 2]`` and radii ``[N, K]`` (metres)."""
    a = np.array(profile["axis"], dtype=float)
    e1 = np.array(profile["ref"], dtype=float)
    return (a, e1, np.cross(a, e1), np.array(profile["t_m"], dtype=float),
            np.array(profile["centres_m"], dtype=float),
            np.array(profile["radii_m"], dtype=float))


def profile_mesh(profile: dict[str, object]) -> Mesh:
    """The closed generalised cylinder a :func:`measure_profile` dict describes."""
    a, e1, e2, t, c, r = _profile_arrays(profile)
    k = r.shape[1]
    ph = (np.arange(k) + 0.5) * 2 * np.pi / k
    dirs = np.cos(ph)[:, None] * e1 + np.sin(ph)[:, None] * e2          # [K, 3]
    centre3 = t[:, None] * a + c[:, :1] * e1 + c[:, 1:] * e2            # [N, 3]
    rings = centre3[:, None] + r[..., None] * dirs[None]
    lo, hi = profile["t_ends_m"]
    bottom = lo * a + c[0, 0] * e1 + c[0, 1] * e2
    top = hi * a + c[-1, 0] * e1 + c[-1, 1] * e2
    return _closed_rings(rings, bottom, top)


@lru_cache(maxsize=1)
def bone_profiles() -> dict[str, object]:
    """The package's bone profile table (``data/anatomy/bone_profiles.json``)."""
    text = resources.files("musclemotion").joinpath("data/anatomy/bone_profiles.json")
    return json.loads(text.read_text())


#: which bones are generalised cylinders, and their slicing axes in our frames
_PROFILE_AXES = {
    "humerus": ("long", 30, 24), "ulna": ("long", 30, 20), "radius": ("long", 28, 20),
    "clavicle": ("long", 24, 16), "thorax": ((0.0, 1.0, 0.0), 40, 48),
}
#: the anatomical bones :func:`model_bone_mesh` builds (thorax and arm)
PROCEDURAL_BONES = ("thorax", "clavicle", "scapula", "humerus", "ulna", "radius")


def das3_bone_mesh(anatomy_dir: str | Path, bone: str) -> Mesh:
    """A shared DAS3 bone mesh, read with :func:`~.obj.load_obj` and converted into our
    right-side frame of ``bone`` (see :mod:`musclemotion.anatomy.das3`)."""
    from ..anatomy.das3 import DAS3_MESHES, das3_affine
    from .obj import load_obj

    m, t = das3_affine(bone)
    mesh = load_obj(Path(anatomy_dir) / "bones" / DAS3_MESHES[bone])
    v = mesh.vertices @ m.T + t
    f = mesh.faces if np.linalg.det(m) > 0 else mesh.faces[:, ::-1].copy()
    return Mesh(v, f, vertex_normals(v, f))


def measure_das3_profiles(anatomy_dir: str | Path) -> dict[str, object]:
    """Measure the profile table from the DAS3 meshes in ``anatomy_dir/bones`` (converted
    into our frames); the result is what ``data/anatomy/bone_profiles.json`` stores."""
    out: dict[str, object] = {
        "description": "Cross-section radius profiles of bones in our right-side "
                       "Holzbaur-family frames (metres), measured by "
                       "musclemotion.geometry.bones.measure_das3_profiles from 40000 "
                       "area-uniform samples of each DAS3 mesh converted with "
                       "data/anatomy/das3_to_holzbaur.json.",
        "citation": "DAS3 bone geometry (dasproject/DAS3 model/Geometry, @85c4518, "
                    "Apache-2.0; Chadwick et al. 2014, IEEE TBME 61:1947).",
        "bones": {}}
    for bone, (axis, n_sl, n_an) in _PROFILE_AXES.items():
        mesh = das3_bone_mesh(anatomy_dir, bone)
        pts = sample_surface(mesh, 40000, seed=1)
        if axis == "long":
            c = pts.mean(0)
            _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
            ax, ref = vt[0], vt[1]
            if bone == "clavicle":
                ax = ax if ax[2] > 0 else -ax
            elif ax[1] < 0:
                ax = -ax
        else:
            ax, ref = np.array(axis), np.array([1.0, 0.0, 0.0])
        prof = measure_profile(pts, ax, ref, n_slices=n_sl, n_angles=n_an)
        prof = {k: (np.round(np.asarray(v, dtype=float), 5).tolist()
                    if k in ("t_m", "centres_m", "radii_m", "t_ends_m")
                    else np.round(np.asarray(v, dtype=float), 6).tolist())
                for k, v in prof.items()}
        out["bones"][bone] = prof
    return out


# ------------------------------------------------------------------ scapula (landmarks)
#: scapula landmarks, right-side scapula frame (origin AC), metres: attachment sites of
#: arm26/TSM2019 (acromion: deltoid middle origin; spine: deltoid posterior origin;
#: supraglenoid tubercle: biceps long origin; coracoid tip: biceps short/coracobrachialis
#: origins; infraglenoid tubercle: triceps long origin; GH from TSM2019) and, for the blade
#: outline, typical proportions (superior angle at T2, inferior angle at T7, medial border
#: ~7-9 cm from the spine, scapular plane ~35 deg from the frontal plane).
SCAPULA_LANDMARKS = {
    "superior_angle": (-0.068, -0.018, -0.082),
    "spine_root": (-0.091, -0.046, -0.086),
    "inferior_angle": (-0.098, -0.160, -0.056),
    "lateral_border": (-0.044, -0.058, -0.020),
    "neck_top": (-0.036, -0.016, -0.036),
    "acromial_angle": (-0.040, 0.000, -0.004),
    "acromion_centre": (-0.018, 0.003, 0.004),
    "glenoid_centre": (-0.0216, -0.034, -0.0118),
    "coracoid_base": (-0.022, -0.016, -0.026),
    "coracoid_knee": (0.000, -0.012, -0.030),
    "coracoid_tip": (0.011, -0.038, -0.025),
    "infraglenoid": (-0.044, -0.047, -0.014),
}


def _plate_mesh(outline: np.ndarray, normal: np.ndarray, thickness: float) -> Mesh:
    """A closed plate: the polygon ``outline`` ``[N, 3]`` (convex-ish, ordered) offset by
    +-thickness/2 along ``normal``, rims rounded by the smooth normals."""
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    c = outline.mean(0)
    # refine the outline into a smooth closed curve (Chaikin, 3 rounds)
    pts = np.asarray(outline, dtype=float)
    for _ in range(3):
        q = np.roll(pts, -1, axis=0)
        pts = np.stack([0.75 * pts + 0.25 * q, 0.25 * pts + 0.75 * q], 1).reshape(-1, 3)
    rings = np.stack([c + (pts - c) * (1.0 - 0.04 * (2 * abs(s)) ** 2) + n * thickness * s
                      for s in (-0.5, -0.35, 0.0, 0.35, 0.5)])   # [5, K, 3] back to front
    return _closed_rings(rings, c - n * thickness * 0.5, c + n * thickness * 0.5)


def scapula_mesh() -> Mesh:
    """The right scapula at model size, in the scapula frame (origin AC): blade, spine,
    acromion, coracoid, glenoid and infraglenoid tubercle."""
    lm = {k: np.array(v) for k, v in SCAPULA_LANDMARKS.items()}
    outline = np.stack([lm["superior_angle"], lm["neck_top"], lm["glenoid_centre"]
                        + (-0.010, -0.004, -0.010), lm["lateral_border"],
                        0.5 * (lm["lateral_border"] + lm["inferior_angle"])
                        + (0.004, 0, 0.006), lm["inferior_angle"],
                        0.5 * (lm["inferior_angle"] + lm["spine_root"]) + (-0.004, 0, -0.004),
                        lm["spine_root"]])
    c = outline.mean(0)
    _, _, vt = np.linalg.svd(outline - c)
    normal = vt[2] if vt[2][0] < 0 else -vt[2]          # posterior-facing
    parts = [_plate_mesh(outline, normal, 0.005)]
    # spine of the scapula: from its root to the acromial angle, rising from the blade
    sp = np.linspace(0, 1, 9)[:, None]
    spine_axis = lm["spine_root"] + sp * (lm["acromial_angle"] - lm["spine_root"])
    spine_axis = spine_axis + normal * (0.004 + 0.006 * sp)      # ridge stands off the blade
    parts.append(tube_mesh(spine_axis, 0.004 + 0.004 * sp[:, 0], segments=10,
                           flatten=np.full(9, 0.6), ref=normal))
    # acromion: flat plate over the shoulder
    ax_ap = lm["acromion_centre"] - lm["acromial_angle"]
    ap = ax_ap / np.linalg.norm(ax_ap)
    up = np.array([0.0, 1.0, 0.0]) - ap[1] * ap
    up /= np.linalg.norm(up)
    side = np.cross(ap, up)
    parts.append(ellipsoid_mesh(lm["acromion_centre"] + 0.004 * ap,
                                np.column_stack([0.014 * side, 0.005 * up, 0.026 * ap])))
    # glenoid: shallow oval facing lateral-anterior
    gn = np.array([0.5, 0.0, 0.866])
    gv = np.array([0.0, 1.0, 0.0])
    parts.append(ellipsoid_mesh(lm["glenoid_centre"] - 0.002 * gn,
                                np.column_stack([0.012 * np.cross(gv, gn), 0.019 * gv,
                                                 0.007 * gn])))
    parts.append(ellipsoid_mesh(lm["infraglenoid"], np.diag([0.007, 0.009, 0.007])))
    cor = np.stack([lm["coracoid_base"], lm["coracoid_knee"], lm["coracoid_tip"]])
    tt = np.linspace(0, 1, 9)
    bez = ((1 - tt) ** 2)[:, None] * cor[0] + (2 * tt * (1 - tt))[:, None] * cor[1] \
        + (tt ** 2)[:, None] * cor[2]
    parts.append(tube_mesh(bez, 0.0065 - 0.0015 * tt, segments=10))
    return merge_meshes(parts)


# ------------------------------------------------------------------ thorax (ribs, sternum)
def sternum_mesh() -> Mesh:
    """Manubrium, body and xiphoid at model size in the thorax frame (origin = jugular
    notch): a flat plate down the front midline, leaning forward as it descends (the
    pectoralis origins of TSM2019 follow its lateral edge)."""
    y = np.array([-0.002, -0.02, -0.045, -0.06, -0.09, -0.12, -0.15, -0.172, -0.19])
    half_w = np.array([0.018, 0.027, 0.022, 0.015, 0.019, 0.021, 0.018, 0.010, 0.005])
    x = 0.006 + 0.36 * (-y)
    pts = np.column_stack([x, y, np.zeros_like(y)])
    return tube_mesh(pts, half_w, segments=14, flatten=np.full(len(y), 0.32),
                     ref=np.array([0.0, 0.0, 1.0]))


def _envelope(profile: dict[str, object], t: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Points ``[N, 3]`` on a profile's surface at heights ``t`` and angles ``phi`` (rad,
    from the profile's ``ref`` towards ``axis x ref``), bilinear in the table."""
    a, e1, e2, ts, c, r = _profile_arrays(profile)
    k = r.shape[1]
    tt = np.clip(t, ts[0], ts[-1])
    i = np.clip(np.searchsorted(ts, tt) - 1, 0, len(ts) - 2)
    w = (tt - ts[i]) / (ts[i + 1] - ts[i])
    u = np.mod(phi / (2 * np.pi) * k - 0.5, k)
    j = np.floor(u).astype(int)
    v = u - j
    j1 = (j + 1) % k
    rad = ((1 - w) * ((1 - v) * r[i, j] + v * r[i, j1])
           + w * ((1 - v) * r[i + 1, j] + v * r[i + 1, j1]))
    cen = (1 - w)[:, None] * c[i] + w[:, None] * c[i + 1]
    d = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    return (t[:, None] * a + cen[:, :1] * e1 + cen[:, 1:] * e2 + rad[:, None] * d)


def rib_meshes() -> list[Mesh]:
    """Twelve pairs of ribs at model size in the thorax frame, laid on the rib-cage
    envelope measured from DAS3 (``bone_profiles.json``): each runs from the spine round
    to the front, dropping as it goes; ribs 1-7 reach the sternum, 8-10 the costal
    margin, 11-12 float."""
    prof = bone_profiles()["bones"]["thorax"]
    out = []
    for i in range(1, 13):
        y_back = 0.040 - 0.0205 * (i - 1)
        drop = 0.045 + 0.004 * i
        front = np.radians(13.0 if i <= 7 else 28.0 if i <= 10 else 100.0)
        for s in (1.0, -1.0):
            # angle from anterior (0) round to posterior (pi) on the +z (s=1) or -z side
            ang = np.linspace(np.pi - np.radians(12.0), front, 22)
            phi = -s * ang              # e2 = y x x = -z: the +z side has negative angles
            frac = (np.pi - ang) / np.pi
            t = y_back - drop * (0.5 - 0.5 * np.cos(np.pi * np.clip(frac * 1.1, 0, 1)))
            pts = _envelope(prof, t, phi)
            centre_line = np.column_stack([np.zeros_like(t), t, np.zeros_like(t)])
            inward = centre_line - pts
            inward[:, 0] += -0.03
            inward /= np.linalg.norm(inward, axis=1, keepdims=True)
            pts = pts + 0.004 * inward
            rad = np.full(len(t), 0.0055 if i > 1 else 0.007)
            out.append(tube_mesh(pts, rad, segments=8, flatten=np.full(len(t), 0.55),
                                 ref=inward[len(t) // 2]))
    return out


def thorax_mesh() -> Mesh:
    """Rib cage (twelve pairs of ribs on the DAS3-measured envelope) and sternum, model
    size, thorax frame (origin at the jugular notch)."""
    return merge_meshes([*rib_meshes(), sternum_mesh()])


def pieces_mesh(pieces: list[dict[str, object]]) -> Mesh:
    """One mesh from a bone table's ``pieces``: ``{"type": "ellipsoid", "centre": [3],
    "axes_m": [3, 3] (columns = semi-axis vectors)}`` and ``{"type": "tube", "points_m":
    [N, 3], "radii_m": [N]}`` (metres, the bone's frame)."""
    meshes = []
    for piece in pieces:
        if piece.get("type") == "ellipsoid":
            meshes.append(ellipsoid_mesh(np.array(piece["centre"], dtype=float),
                                         np.array(piece["axes_m"], dtype=float)))
        elif piece.get("type") == "tube":
            meshes.append(tube_mesh(np.array(piece["points_m"], dtype=float),
                                    np.array(piece["radii_m"], dtype=float), segments=10))
        else:
            raise MusclemotionError(f"bone piece of unknown type {piece.get('type')!r} "
                                    "(expected ellipsoid or tube)")
    return merge_meshes(meshes)


#: anatomical bones built by code rather than from a ``bone_profiles.json`` entry
_BUILT = {"scapula": lambda: scapula_mesh(), "thorax": lambda: thorax_mesh()}


def has_model_mesh(bone: str) -> bool:
    """Whether :func:`model_bone_mesh` can build ``bone``."""
    return bone in _BUILT or bone in bone_profiles()["bones"]


def model_bone_mesh(bone: str) -> Mesh:
    """The right-side mesh of an anatomical ``bone`` at model size, in its frame: the
    scapula and the thorax built from landmarks, every other bone from its entry in
    ``data/anatomy/bone_profiles.json`` (a measured cross-section profile, or ``pieces``),
    so a bone added to the anatomy gets a mesh by adding an entry there."""
    if bone in _BUILT:
        return _BUILT[bone]()
    entry = bone_profiles()["bones"].get(bone)
    if entry is None:
        raise MusclemotionError(f"unknown anatomical bone {bone!r}")
    if "pieces" in entry:
        return pieces_mesh(entry["pieces"])
    return profile_mesh(entry)


def bone_meshes(calibration: Calibration, model_meshes: Mapping[str, Mesh] | None = None
                ) -> dict[tuple[str, str], Mesh]:
    """Anatomical bone meshes sized to the subject, keyed ``(side, bone)`` (thorax, pelvis:
    side ``""``), each in its anatomical frame: world vertices are
    ``anat.origin(side, bone)[f] + anat.rotation(side, bone)[f] @ v`` (metres).  Left
    meshes are the mirrored right ones (winding kept outward).  Every mounted bone that
    has a mesh (:func:`has_model_mesh`, or given) gets one; others are left out.

    ``model_meshes``: external meshes to use instead of the procedural ones, by anatomical
    bone name (``"humerus"``, ...), each given like :func:`model_bone_mesh` -- the RIGHT
    bone at model size in its anatomical (Holzbaur) frame, metres, e.g. from
    :func:`~musclemotion.geometry.obj.load_obj`; they are sized and mirrored the same way.
    """
    out: dict[tuple[str, str], Mesh] = {}
    given = dict(model_meshes or {})
    known = dict.fromkeys([*anat_model.BONES, *(b for _, b in calibration.mounts)])
    unknown = set(given) - set(known)
    if unknown:
        raise MusclemotionError(f"no anatomical bone called {', '.join(sorted(unknown))}; "
                                f"choose from {', '.join(known)}")
    cache = {b: given[b] if b in given else model_bone_mesh(b) for b in known
             if b in given or has_model_mesh(b)}
    for key, mount in calibration.mounts.items():
        side, bone = key
        if bone not in cache:
            continue
        m = cache[bone]
        if mount.shaped:                        # tapered or spread (BoneMount.shape)
            m = Mesh(vertices=mount.shape(m.vertices), faces=m.faces, normals=m.normals)
        r = MIRROR if side == "left" else np.eye(3)
        out[key] = transform_mesh(m, r, np.zeros(3), mount.scale)
    return out


# ------------------------------------------------------------------ mocap bones
def _lathe(length: float, stations: list[tuple[float, float]], segments: int = 14) -> Mesh:
    """A lathe along +y from 0 to ``length``: ``stations`` (fraction, radius m)."""
    fr = np.array([s[0] for s in stations]) * length
    rad = np.array([s[1] for s in stations])
    pts = np.column_stack([np.zeros_like(fr), fr, np.zeros_like(fr)])
    return tube_mesh(pts, rad, segments=segments)


def _along(mesh: Mesh, direction: np.ndarray, side_hint: np.ndarray | None = None) -> Mesh:
    """Rotate a +y-built mesh so +y runs along ``direction`` (x towards ``side_hint``)."""
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    e1, e2 = _frame(d, side_hint if side_hint is not None else np.array([1.0, 0.0, 0.0]))
    rot = np.column_stack([e1, d, -e2]) if np.linalg.det(
        np.column_stack([e1, d, -e2])) > 0 else np.column_stack([e1, d, e2])
    return transform_mesh(mesh, rot, np.zeros(3))


def _femur(length: float, medial: np.ndarray, d: np.ndarray) -> Mesh:
    shaft = _lathe(length, [(0.12, 0.016), (0.25, 0.014), (0.6, 0.013), (0.85, 0.017),
                            (0.95, 0.022)])
    parts = [_along(shaft, d, medial)]
    parts.append(ellipsoid_mesh(0.035 * medial / np.linalg.norm(medial) + 0.0 * d,
                                np.eye(3) * 0.023))                        # head at the hip
    neck = np.stack([0.035 * medial, 0.08 * length * d])
    parts.append(tube_mesh(neck, np.array([0.015, 0.017]), segments=10))
    lat = -medial / np.linalg.norm(medial)
    for s in (1.0, -1.0):
        parts.append(ellipsoid_mesh(0.97 * length * d + s * 0.022 * lat,
                                    np.eye(3) * np.array([0.02, 0.025, 0.028])))
    parts.append(ellipsoid_mesh(0.06 * length * d - 0.03 * medial,
                                np.eye(3) * 0.018))                        # greater trochanter
    return merge_meshes(parts)


def _tibia(length: float, lateral: np.ndarray, d: np.ndarray, fwd: np.ndarray) -> Mesh:
    shaft = _lathe(length, [(0.0, 0.035), (0.06, 0.03), (0.2, 0.017), (0.7, 0.013),
                            (0.95, 0.02), (1.0, 0.018)])
    parts = [_along(shaft, d, lateral)]
    fib = np.stack([0.05 * length * d + 0.03 * lateral - 0.012 * fwd,
                    1.0 * length * d + 0.028 * lateral - 0.008 * fwd])
    parts.append(tube_mesh(np.linspace(fib[0], fib[1], 6), 0.007, segments=8))
    return merge_meshes(parts)


def _foot(length: float, d: np.ndarray, up: np.ndarray) -> Mesh:
    parts = [ellipsoid_mesh(0.45 * length * d, np.column_stack(
        [0.035 * np.cross(up, d), 0.022 * up, 0.55 * length * d]))]
    parts.append(ellipsoid_mesh(-0.15 * length * d - 0.02 * up, np.eye(3) * 0.022))  # heel
    return merge_meshes(parts)


def _pelvis(hips: np.ndarray, up: np.ndarray, fwd: np.ndarray) -> Mesh:
    """Pelvis around the root (origin): iliac wings, sacrum, pubic ring; ``hips`` [2, 3]."""
    lat = hips[0] - hips[1]
    w = np.linalg.norm(lat)
    lat = lat / w
    parts = []
    for s, hip in ((1.0, hips[0]), (-1.0, hips[1])):
        # iliac wing: a broad thin fan above the hip joint, flaring out and forward
        u1 = s * lat + 0.9 * fwd
        u1 = u1 / np.linalg.norm(u1)
        u2 = up + 0.35 * s * lat
        u2 = u2 - np.dot(u2, u1) * u1
        u2 = u2 / np.linalg.norm(u2)
        wing_c = hip + 0.075 * up + 0.015 * s * lat - 0.02 * fwd
        parts.append(ellipsoid_mesh(wing_c, np.column_stack(
            [0.07 * u1, 0.07 * u2, 0.01 * np.cross(u1, u2)]), rings=12, segments=20))
        parts.append(ellipsoid_mesh(hip, np.eye(3) * 0.024))          # acetabulum rim
        # ischium: down and back from the hip joint
        parts.append(tube_mesh(np.stack([hip - 0.01 * up, hip - 0.05 * up - 0.02 * fwd
                                         - 0.01 * s * lat]), np.array([0.014, 0.011]),
                               segments=10))
    ring = np.array([hips[0], 0.5 * (hips[0] + hips[1]) + 0.05 * fwd - 0.03 * up, hips[1]])
    tt = np.linspace(0, 1, 9)
    bez = ((1 - tt) ** 2)[:, None] * ring[0] + (2 * tt * (1 - tt))[:, None] * ring[1] \
        + (tt ** 2)[:, None] * ring[2]
    parts.append(tube_mesh(bez, 0.01, segments=8))
    sacrum = np.stack([0.5 * (hips[0] + hips[1]) + 0.1 * up - 0.06 * fwd,
                       0.5 * (hips[0] + hips[1]) - 0.02 * up - 0.075 * fwd])
    parts.append(tube_mesh(np.linspace(sacrum[0], sacrum[1], 5), np.array(
        [0.04, 0.035, 0.028, 0.02, 0.01]), segments=10, flatten=np.full(5, 0.4), ref=fwd))
    return merge_meshes(parts)


def _skull(length: float, up: np.ndarray, fwd: np.ndarray) -> Mesh:
    lat = np.cross(up, fwd)
    size = max(length, 0.05)
    centre = 0.9 * size * up
    parts = [ellipsoid_mesh(centre, np.column_stack([0.075 * lat, 0.085 * up, 0.095 * fwd]))]
    jaw_pts = np.array([centre + 0.055 * lat - 0.02 * fwd - 0.04 * up,
                        centre + 0.045 * lat + 0.05 * fwd - 0.09 * up,
                        centre + 0.085 * fwd - 0.1 * up,
                        centre - 0.045 * lat + 0.05 * fwd - 0.09 * up,
                        centre - 0.055 * lat - 0.02 * fwd - 0.04 * up])
    parts.append(tube_mesh(jaw_pts, 0.011, segments=8))
    parts.append(ellipsoid_mesh(centre + 0.06 * fwd - 0.04 * up, np.column_stack(
        [0.05 * lat, 0.04 * up, 0.04 * fwd])))                              # face
    return merge_meshes(parts)


def vertebra_mesh(height_m: float, body_radius_m: float = 0.02) -> Mesh:
    """One vertebra around its centre (rest-pose world orientation, +y up, +z forward):
    a body (cylinder-like ellipsoid) and a spinous process pointing backwards."""
    h = max(height_m, 0.005)
    parts = [ellipsoid_mesh(np.zeros(3), np.diag([body_radius_m * 1.2, 0.42 * h,
                                                   body_radius_m]))]
    parts.append(tube_mesh(np.array([[0.0, 0.0, -0.6 * body_radius_m],
                                     [0.0, -0.3 * h, -2.4 * body_radius_m]]),
                           np.array([0.007, 0.004]), segments=8))
    for s in (-1.0, 1.0):
        parts.append(tube_mesh(np.array([[s * 0.3 * body_radius_m, 0.0, -0.8 * body_radius_m],
                                         [s * 1.8 * body_radius_m, 0.05 * h,
                                          -1.3 * body_radius_m]]),
                               np.array([0.005, 0.003]), segments=6))
    return merge_meshes(parts)


def vertebra_meshes(skeleton: Skeleton, n_vertebrae: int = 17) -> list[Mesh]:
    """Meshes of the vertebrae :func:`~musclemotion.anatomy.spine_frames` places (L5 up to
    T1), each around its centre in the rest-pose world orientation: world vertices are
    ``origins[f, v] + rotations[f, v] @ mesh.vertices``.  Sizes follow the spine length;
    lumbar bodies are larger than thoracic ones."""
    from ..anatomy.spine import SPINE_BONES
    from ..skeleton import scale_to_metres
    k = scale_to_metres(skeleton)[0]
    try:
        total = sum(skeleton.bone(b).length for b in SPINE_BONES) * k
    except KeyError as exc:
        raise MusclemotionError(f"skeleton has no spine bone {exc}", file=skeleton.source) from None
    h = total / n_vertebrae
    u = (np.arange(n_vertebrae) + 0.5) / n_vertebrae
    return [vertebra_mesh(h, 0.024 - 0.01 * ui) for ui in u]


def mocap_bone_meshes(skeleton: Skeleton) -> dict[str, Mesh]:
    """Meshes of the bones the anatomical model does not cover, keyed by ASF bone name
    (``"root"`` for the pelvis), each in that bone's local axis frame: world vertices are
    ``poses.starts[f, j] + poses.axes[f, j] @ v`` (metres), the bone starting at 0.

    Covers (when the skeleton has them, CMU/HDM05 names): pelvis (root), femurs, tibiae
    (with fibulae), feet, the skull (head) and neck bones.  Sizes follow the bone lengths;
    radii are typical adult values."""
    from ..kinematics import rest_pose

    rest = rest_pose(skeleton, units="m")
    names = rest.joint_names
    axes, starts, ends = rest.axes[0], rest.starts[0], rest.ends[0]
    up = np.array([0.0, 1.0, 0.0])
    # the body's forward at rest: from the thorax frame when available, else +z
    fwd = np.array([0.0, 0.0, 1.0])
    try:
        from ..anatomy import calibrate
        fwd = calibrate(skeleton).mount("", "thorax").rest_rotation[:, 0]
        fwd = fwd / np.linalg.norm(fwd)
    except MusclemotionError:
        pass
    out: dict[str, Mesh] = {}

    def local(j: int, mesh_world: Mesh) -> Mesh:
        # mesh built in rest-world orientation relative to the bone start -> axis frame
        return transform_mesh(mesh_world, axes[j].T, np.zeros(3))

    def idx(name: str) -> int | None:
        try:
            return skeleton.index(name) + 1
        except KeyError:
            return None

    hips = [idx("lhipjoint"), idx("rhipjoint")]
    if all(h is not None for h in hips):
        hp = np.stack([ends[h] - starts[0] for h in hips])
        out["root"] = local(0, _pelvis(hp, up, fwd))
    for side in ("l", "r"):
        sgn = 1.0 if side == "l" else -1.0
        lateral = np.cross(up, fwd) * -sgn      # CMU: x = subject's left
        lateral = lateral if np.dot(lateral, [sgn, 0, 0]) >= 0 else -lateral
        jf, jt, jfo = idx(side + "femur"), idx(side + "tibia"), idx(side + "foot")
        if jf is not None:
            d = ends[jf] - starts[jf]
            out[names[jf]] = local(jf, _femur(np.linalg.norm(d), -lateral, d / np.linalg.norm(d)))
        if jt is not None:
            d = ends[jt] - starts[jt]
            out[names[jt]] = local(jt, _tibia(np.linalg.norm(d), lateral,
                                              d / np.linalg.norm(d), fwd))
        if jfo is not None:
            d = ends[jfo] - starts[jfo]
            jto = idx(side + "toes")
            if jto is not None:
                d = ends[jto] - starts[jfo]
            out[names[jfo]] = local(jfo, _foot(np.linalg.norm(d), d / np.linalg.norm(d), up))
    jh = idx("head")
    if jh is not None:
        out[names[jh]] = local(jh, _skull(float(np.linalg.norm(ends[jh] - starts[jh])), up,
                                          fwd))
    for neck in ("lowerneck", "upperneck"):
        jn = idx(neck)
        if jn is not None:
            d = ends[jn] - starts[jn]
            n = 3 if neck == "lowerneck" else 4
            h = float(np.linalg.norm(d)) / n
            verts = [transform_mesh(vertebra_mesh(h, 0.011), np.eye(3),
                                    (i + 0.5) / n * d) for i in range(n)]
            out[names[jn]] = local(jn, merge_meshes(verts))
    return out


# ------------------------------------------------------------------ scene parts
def bone_parts(skeleton: Skeleton, poses: object, anatomy: object | None = None, *,
               n_vertebrae: int = 17, model_meshes: Mapping[str, Mesh] | None = None
               ) -> list[object]:
    """The ``"bones"`` layer as :class:`~musclemotion.geometry.scene.Part` objects, all frames.

    ``poses``: forward kinematics of ``skeleton`` (any unit); ``anatomy``: its
    :class:`~musclemotion.anatomy.AnatomyPoses` (computed with the default calibration when
    ``None``).  Parts: ``bone/thorax``, ``bone/<side>/<bone>`` for the anatomical bones
    (rigid on their mocap joint, except a scapula moved by the scapulohumeral rhythm),
    ``bone/<asf bone>`` for the mocap bones (rigid on that joint) and ``bone/spine/<i>`` for
    the vertebrae (on the smooth spine, not rigid to one joint).  Metres.
    ``model_meshes``: external anatomical bone meshes, see :func:`bone_meshes`."""
    from ..anatomy import pose_anatomy, spine_frames
    from .scene import Part

    poses = poses.in_metres()
    anat = anatomy if anatomy is not None else pose_anatomy(skeleton, poses)
    n = poses.n_frames
    ones = np.ones((n, 3))
    parts: list[Part] = []
    meshes = bone_meshes(anat.calibration, model_meshes)
    names = tuple(poses.joint_names)
    for key, mesh in meshes.items():
        side, bone = key
        mount = anat.calibration.mounts[key]
        j = names.index(mount.joint)
        expected = poses.rotations[:, j] @ mount.rotation
        # rigid: rotation and origin fixed to the joint (the walker knee's tibia and the
        # patella translate against their mocap bones)
        origin = poses.starts[:, j] + poses.rotations[:, j] @ mount.offset_m
        rigid = (np.allclose(anat.rotations[key], expected, atol=1e-9)
                 and np.allclose(anat.origins[key], origin, atol=1e-9))
        parts.append(Part(name=f"bone/{side}/{bone}" if side else f"bone/{bone}",
                          layer="bones", tissue="bone", mesh=mesh,
                          translation=anat.origins[key], rotation=anat.rotations[key],
                          scale=ones, side=side, joint=mount.joint if rigid else ""))
    # a mocap bone whose joint carries an anatomical bone mesh (femur on rfemur, the foot
    # bones on rfoot, ...) is not drawn twice; an anatomical pelvis replaces the root's
    covered = {anat.calibration.mounts[key].joint for key in meshes}
    if any(bone == "pelvis" for _, bone in meshes):
        covered.add(names[0])
    for bone, mesh in mocap_bone_meshes(skeleton).items():
        if bone in covered:
            continue
        j = names.index(bone)
        low = bone.lower()
        side = "left" if low.startswith("l") else "right" if low.startswith("r") and \
            low != "root" else ""
        parts.append(Part(name=f"bone/{bone}", layer="bones", tissue="bone", mesh=mesh,
                          translation=poses.starts[:, j], rotation=poses.axes[:, j],
                          scale=ones, side=side, joint=bone))
    try:
        origins, rotations = spine_frames(skeleton, poses, n_vertebrae)
    except MusclemotionError:
        return parts
    for i, mesh in enumerate(vertebra_meshes(skeleton, n_vertebrae)):
        parts.append(Part(name=f"bone/spine/{i}", layer="bones", tissue="bone", mesh=mesh,
                          translation=origins[:, i], rotation=rotations[:, i], scale=ones))
    return parts
