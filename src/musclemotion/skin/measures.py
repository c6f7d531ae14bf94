"""Numbers the skin is judged by (issue 12's measures), numpy only: closed-mesh volume,
the joint-region fan volume, inverted triangles, new sharp edges, second differences.
The winding-number measures (enclosure, self-interpenetration) need libigl and live in
the tests and benchmarks.  Lengths in metres unless a name says otherwise."""

from __future__ import annotations

import numpy as np


def mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Enclosed volume (m^3) of a closed mesh, ``[V, 3]`` -> scalar or ``[F, V, 3]`` ->
    ``[F]`` (divergence theorem; faces counter-clockwise outward)."""
    v = np.asarray(vertices, dtype=float)
    a, b, c = (v[..., faces[:, k], :] for k in range(3))
    return np.einsum("...ti,...ti->...", a, np.cross(b, c)) / 6.0


def region_faces(vertices: np.ndarray, faces: np.ndarray, centre: np.ndarray,
                 radius_m: float) -> np.ndarray:
    """Indices of the faces whose centroid lies within ``radius_m`` of ``centre``."""
    cen = np.asarray(vertices)[faces].mean(axis=1)
    return np.flatnonzero(np.linalg.norm(cen - centre, axis=1) < radius_m)


def joint_segments(parents: np.ndarray, joint: int) -> np.ndarray:
    """``[J]`` bool: the two sides of the joint at the start of bone ``joint``: its parent
    bone and ``joint`` with everything below it (``parents [J]``, -1 at the root)."""
    parents = np.asarray(parents)
    side = np.zeros(len(parents), dtype=bool)
    side[joint] = True
    for _ in range(len(parents)):               # depth-bounded closure, no recursion
        grown = side | ((parents >= 0) & side[np.maximum(parents, 0)])
        if (grown == side).all():
            break
        side = grown
    if parents[joint] >= 0:
        side[parents[joint]] = True
    return side


def joint_region_faces(vertices: np.ndarray, faces: np.ndarray, centre: np.ndarray,
                       radius_m: float, face_segment: np.ndarray) -> np.ndarray:
    """Measure 5's region: the faces whose centroid lies within ``radius_m`` of the joint
    centre and whose dominant bone is one of the joint's two sides (``face_segment [T]``
    bool, e.g. ``joint_segments(...)[face_joint]``).

    The design's region (:func:`region_faces`, every face within ``r``) also takes skin
    of other body parts that happens to lie within ``r``: the trunk's flank, the neck and
    the clavicle's top at the shoulder with the arm hanging, the other thigh at the knee.
    Those faces face the joint centre from outside the limb, so their fan volumes are
    negative and cancel the limb's, and the region's rest volume becomes a small
    difference of large ones (on the pushed-out sample the knee's came out negative).
    Keeping the joint's own skin measures what measure 5 is about, the collapse of the
    skin round the joint."""
    sel = region_faces(vertices, faces, centre, radius_m)
    return sel[np.asarray(face_segment)[sel]]


def fan_volume(vertices: np.ndarray, faces: np.ndarray, sel: np.ndarray,
               centre: np.ndarray) -> float:
    """Signed volume (m^3) of the fan of triangles from ``centre`` to the faces ``sel``."""
    v = np.asarray(vertices, dtype=float) - centre
    f = faces[sel]
    return float(np.einsum("ti,ti->", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])) / 6.0)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``[..., T, 3]`` unit face normals."""
    v = np.asarray(vertices, dtype=float)
    a, b, c = (v[..., faces[:, k], :] for k in range(3))
    n = np.cross(b - a, c - a)
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-30)


def dominant_face_joint(joints: np.ndarray, weights: np.ndarray, faces: np.ndarray,
                        n_joints: int) -> np.ndarray:
    """``[T]`` the joint with the largest summed weight over each face's three vertices."""
    n_v = len(joints)
    dense = np.zeros((n_v, n_joints))
    np.add.at(dense, (np.repeat(np.arange(n_v), joints.shape[1]), joints.reshape(-1)),
              weights.reshape(-1))
    return np.argmax(dense[faces].sum(axis=1), axis=1)


def inverted_faces(rest_vertices: np.ndarray, posed_vertices: np.ndarray, faces: np.ndarray,
                   face_rotation: np.ndarray) -> np.ndarray:
    """Boolean ``[T]``: the posed normal points against the rest normal carried by the
    face's dominant bone (``face_rotation [T, 3, 3]``)."""
    n0 = face_normals(rest_vertices, faces)
    n1 = face_normals(posed_vertices, faces)
    return np.einsum("ti,ti->t", n1, np.einsum("tij,tj->ti", face_rotation, n0)) < 0


def edge_faces(faces: np.ndarray) -> np.ndarray:
    """``[E, 2]`` the two faces of every edge of a closed manifold mesh."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.sort(e, axis=1)
    face = np.tile(np.arange(len(f)), 3)
    order = np.lexsort((key[:, 1], key[:, 0]))
    face = face[order]
    return face.reshape(-1, 2)


def dihedral_deg(vertices: np.ndarray, faces: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """``[..., E]`` angle between the normals of each edge's two faces, degrees (0 = flat)."""
    n = face_normals(vertices, faces)
    cos = np.einsum("...ei,...ei->...e", n[..., pairs[:, 0], :], n[..., pairs[:, 1], :])
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def new_sharp_edges(rest_vertices: np.ndarray, posed_vertices: np.ndarray,
                    faces: np.ndarray, *, sharp_deg: float = 30.0,
                    increase_deg: float = 20.0) -> int:
    """Edges with a dihedral angle above ``sharp_deg`` and ``increase_deg`` above rest."""
    pairs = edge_faces(faces)
    d0 = dihedral_deg(rest_vertices, faces, pairs)
    d1 = dihedral_deg(posed_vertices, faces, pairs)
    return int(np.count_nonzero((d1 > sharp_deg) & (d1 > d0 + increase_deg)))


def max_second_difference(vertices: np.ndarray) -> float:
    """Largest ``|x[t+1] - 2 x[t] + x[t-1]|`` over vertices and frames (metres)."""
    v = np.asarray(vertices, dtype=float)
    if v.shape[0] < 3:
        return 0.0
    d2 = v[2:] - 2.0 * v[1:-1] + v[:-2]
    return float(np.sqrt(np.einsum("fvi,fvi->fv", d2, d2)).max())
