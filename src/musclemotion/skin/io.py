"""Writing posed skins: OBJ and PLY (one frame), NPZ (any number of frames)."""

from __future__ import annotations

import os

import numpy as np

from ..atomic import atomic_open
from ..errors import MusclemotionError
from .deform import SkinFrames

SUFFIXES = (".obj", ".ply", ".npz")


def check_skin_suffix(path: str | os.PathLike[str]) -> str:
    """The output's suffix, one of :data:`SUFFIXES`; :class:`MusclemotionError` otherwise."""
    suffix = os.path.splitext(os.fspath(path))[1].lower()
    if suffix not in SUFFIXES:
        raise MusclemotionError(f"skin output must end in {', '.join(SUFFIXES)}, "
                                f"not {suffix or 'nothing'}", file=os.fspath(path))
    return suffix


def write_skin_obj(path: str | os.PathLike[str], vertices_m: np.ndarray, normals: np.ndarray,
                   faces: np.ndarray) -> None:
    """One posed skin as Wavefront OBJ (metres, ``v``/``vn`` per vertex, ``f a//a ...``)."""
    v = np.asarray(vertices_m, dtype=float)
    n = np.asarray(normals, dtype=float)
    f = np.asarray(faces, dtype=np.int64) + 1
    lines = ["# musclemotion skin (metres, Y up)"]
    lines += [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v]
    lines += [f"vn {a:.5f} {b:.5f} {c:.5f}" for a, b, c in n]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in f]
    with atomic_open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")


def write_skin_ply(path: str | os.PathLike[str], vertices_m: np.ndarray, normals: np.ndarray,
                   faces: np.ndarray) -> None:
    """One posed skin as binary little-endian PLY (float32 x y z nx ny nz; int32 faces)."""
    v = np.hstack([np.asarray(vertices_m), np.asarray(normals)]).astype("<f4")
    f = np.asarray(faces, dtype="<i4")
    head = ("ply\nformat binary_little_endian 1.0\ncomment musclemotion skin, metres, Y up\n"
            f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
            "property float nx\nproperty float ny\nproperty float nz\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    rec = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rec["n"] = 3
    rec["i"] = f
    with atomic_open(path, "wb") as fh:
        fh.write(head.encode("ascii"))
        fh.write(v.tobytes())
        fh.write(rec.tobytes())


def write_skin_npz(path: str | os.PathLike[str], frames: SkinFrames,
                   frame_numbers: np.ndarray, times_s: np.ndarray) -> None:
    """Every frame: ``vertices_m``/``lbs_vertices_m``/``normals`` ``[F, V, 3]`` float32,
    ``correction_mm [F, V]``, ``faces [T, 3]``, ``frame_numbers [F]``, ``times_s [F]``."""
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(fh, vertices_m=frames.vertices_m,
                            lbs_vertices_m=frames.lbs_vertices_m, normals=frames.normals,
                            correction_mm=frames.correction_mm, faces=frames.faces,
                            frame_numbers=np.asarray(frame_numbers),
                            times_s=np.asarray(times_s, dtype=float))
