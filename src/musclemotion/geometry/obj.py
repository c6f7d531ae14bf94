"""Wavefront OBJ bone meshes: read ``v``/``f`` lines, triangulate n-gons, smooth normals.

Only geometry is read: ``v x y z`` (extra numbers such as a w or colours are ignored) and
``f`` lines whose corners may be ``i``, ``i/t``, ``i//n`` or ``i/t/n`` (1-based, negative =
relative to the end); every other line (comments, ``vn``, ``vt``, ``o``, ``g``, ``usemtl``,
``s``, ...) is skipped.  Polygons are fan-triangulated.  Coordinates are taken as given
(metres, in the frame the file states; external bone meshes for the anatomy are expected
in the right-side Holzbaur body frame of their bone).
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import MusclemotionError
from .scene import Mesh


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``[V, 3]`` smooth unit vertex normals: the area-weighted sum of the normals of the
    faces around each vertex (faces counter-clockwise seen from outside).  A vertex no
    face uses gets ``(0, 0, 1)``."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    n = np.zeros_like(v)
    if len(f):
        fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])   # 2 x area
        for k in range(3):
            np.add.at(n, f[:, k], fn)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    out = np.where(length > 0, n / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])
    return out


def parse_obj(text: str, file: str | os.PathLike[str] | None = None) -> Mesh:
    """A :class:`Mesh` from OBJ text (see the module docstring).  ``file`` names the
    source in error messages.  Raises :class:`MusclemotionError` (with the line) for a
    malformed ``v``/``f`` line or a face index out of range, and for a file without
    faces."""
    verts: list[list[float]] = []
    tris: list[tuple[int, int, int]] = []
    src = "<string>" if file is None else str(file)
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        tag = parts[0]
        if tag == "v":
            try:
                xyz = [float(t) for t in parts[1:4]]
            except ValueError:
                raise MusclemotionError(f"bad vertex {line!r}", file=src, line=lineno) from None
            if len(xyz) != 3 or not np.all(np.isfinite(xyz)):
                raise MusclemotionError(f"vertex needs three finite numbers: {line!r}",
                                        file=src, line=lineno)
            verts.append(xyz)
        elif tag == "f":
            idx = []
            for corner in parts[1:]:
                head = corner.split("/", 1)[0]
                try:
                    i = int(head)
                except ValueError:
                    raise MusclemotionError(f"bad face corner {corner!r}", file=src,
                                            line=lineno) from None
                if i == 0:
                    raise MusclemotionError("face index 0 (OBJ indices start at 1)",
                                            file=src, line=lineno)
                i = i - 1 if i > 0 else len(verts) + i
                if not 0 <= i < len(verts):
                    raise MusclemotionError(f"face index {head} refers to a vertex not yet "
                                            f"defined (have {len(verts)})", file=src,
                                            line=lineno)
                idx.append(i)
            if len(idx) < 3:
                raise MusclemotionError("face with fewer than 3 corners", file=src,
                                        line=lineno)
            for k in range(1, len(idx) - 1):
                tris.append((idx[0], idx[k], idx[k + 1]))
    if not tris:
        raise MusclemotionError("no faces in the OBJ file", file=src)
    v = np.array(verts, dtype=float)
    f = np.array(tris, dtype=np.int32)
    return Mesh(vertices=v, faces=f, normals=vertex_normals(v, f))


def load_obj(path: str | os.PathLike[str]) -> Mesh:
    """Read an OBJ file into a :class:`Mesh` (vertices as the file gives them, triangles,
    smooth normals).  See :func:`parse_obj`."""
    with open(path, encoding="utf-8", errors="replace") as fh:
        return parse_obj(fh.read(), file=path)


def transform_mesh(mesh: Mesh, rotation: np.ndarray, translation: np.ndarray,
                   scale: float = 1.0) -> Mesh:
    """``mesh`` with vertices ``scale * rotation @ v + translation`` (normals rotated; a
    reflection, ``det(rotation) < 0``, also reverses the face winding)."""
    r = np.asarray(rotation, dtype=float)
    v = scale * mesh.vertices @ r.T + np.asarray(translation, dtype=float)
    f = mesh.faces if np.linalg.det(r) > 0 else mesh.faces[:, ::-1].copy()
    return Mesh(vertices=v, faces=f, normals=vertex_normals(v, f))
