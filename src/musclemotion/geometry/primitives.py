"""Unit primitive meshes, shared by every part that a per-frame TRS scales into shape.

All have smooth (analytic) vertex normals and counter-clockwise faces seen from outside.
Sizes are unit: a part's per-axis scale gives metres.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .scene import Mesh


def _grid_faces(rows: int, cols: int, offset: int = 0, wrap: bool = True) -> np.ndarray:
    """Quads (as two triangles) over a rows x cols vertex grid; columns wrap around."""
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols if wrap else cols - 1), indexing="ij")
    c1 = (c + 1) % cols if wrap else c + 1
    a = offset + r * cols + c
    b = offset + r * cols + c1
    d = offset + (r + 1) * cols + c
    e = offset + (r + 1) * cols + c1
    tri = np.concatenate([np.stack([a, d, b], -1).reshape(-1, 3),
                          np.stack([b, d, e], -1).reshape(-1, 3)])
    return tri.astype(np.int32)


@lru_cache(maxsize=8)
def unit_sphere(rings: int = 16, segments: int = 24) -> Mesh:
    """Sphere of radius 1 at the origin (UV sphere; poles on the z axis, so a belly
    ellipsoid scaled by (b, a, c) keeps its long axis along z)."""
    theta = np.linspace(0.0, np.pi, rings + 1)          # from +z to -z
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    v = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    faces = _grid_faces(rings + 1, segments)
    # drop the degenerate triangles at the poles
    tri = v[faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    faces = faces[area > 1e-12]
    return Mesh(v.astype(np.float32), faces, v.astype(np.float32))


@lru_cache(maxsize=8)
def unit_cylinder(segments: int = 16) -> Mesh:
    """Open tube of radius 1 from z = 0 to z = 1 (a tendon or stick scaled by (r, r, L))."""
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(phi), np.sin(phi)], -1)
    v = np.concatenate([np.column_stack([ring, np.zeros(segments)]),
                        np.column_stack([ring, np.ones(segments)])])
    n = np.column_stack([np.tile(ring, (2, 1)), np.zeros(2 * segments)])
    faces = _grid_faces(2, segments)[:, ::-1]  # rows run up z: reverse to face outward
    return Mesh(v.astype(np.float32), faces, n.astype(np.float32))


@lru_cache(maxsize=8)
def unit_cone(segments: int = 24, rings: int = 4) -> Mesh:
    """Cone with a base of radius 1 at z = 0 and its apex at z = 1 (pectoralis segments,
    scaled by (r, r, l): volume pi r^2 l / 3), with a closed base."""
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    z = np.linspace(0.0, 1.0, rings + 1)
    zz, pp = np.meshgrid(z, phi, indexing="ij")
    rad = 1.0 - zz
    side = np.stack([rad * np.cos(pp), rad * np.sin(pp), zz], -1).reshape(-1, 3)
    # side normal of a cone with slope 1 (radius 1, height 1): (cos, sin, 1)/sqrt(2)
    ns = np.stack([np.cos(pp), np.sin(pp), np.ones_like(pp)], -1).reshape(-1, 3) / np.sqrt(2)
    faces = _grid_faces(rings + 1, segments)[:, ::-1]  # rows run up z: reverse winding
    tri = side[faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    faces = faces[area > 1e-12]
    # base disc: a centre vertex and a ring, facing -z
    base_ring = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(segments)])
    centre_idx = len(side) + segments
    i = np.arange(segments)
    base_faces = np.stack([len(side) + (i + 1) % segments, len(side) + i,
                           np.full(segments, centre_idx)], -1)
    v = np.concatenate([side, base_ring, [[0.0, 0.0, 0.0]]])
    n = np.concatenate([ns, np.tile([0.0, 0.0, -1.0], (segments + 1, 1))])
    return Mesh(v.astype(np.float32), np.concatenate([faces, base_faces]).astype(np.int32),
                n.astype(np.float32))


def frame_from_z(z: np.ndarray, hint: np.ndarray | None = None) -> np.ndarray:
    """Rotation matrices ``[..., 3, 3]`` whose third column is the unit vector along ``z``
    (``[..., 3]``); the first column is as close as possible to ``hint`` (default: the
    world axis least parallel to z, chosen once for all frames so it cannot flip)."""
    z = np.asarray(z, dtype=float)
    zn = z / np.maximum(np.linalg.norm(z, axis=-1, keepdims=True), 1e-300)
    if hint is None:
        mean = np.abs(zn.reshape(-1, 3)).mean(axis=0)
        hint = np.eye(3)[int(np.argmin(mean))]
    hint = np.broadcast_to(hint, zn.shape)
    x = hint - np.sum(hint * zn, axis=-1, keepdims=True) * zn
    bad = np.linalg.norm(x, axis=-1) < 1e-9
    if np.any(bad):
        alt = np.broadcast_to(np.eye(3)[(int(np.argmax(np.abs(hint.reshape(-1, 3)[0]))) + 1) % 3],
                              zn.shape)
        x = np.where(bad[..., None], alt - np.sum(alt * zn, -1, keepdims=True) * zn, x)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(zn, x)
    return np.stack([x, y, zn], axis=-1)
