"""Viewer speed on the shipped sample take (full body with every muscle and tendon).

Run: ``.venv/bin/python benchmarks/bench_view.py [--frames 200]``.
Prints, beside their baselines:

* start-up: grouping the parts into instanced meshes with every frame's quaternions
  (ours, Shepperd vectorised) beside the same quaternions by scipy's ``Rotation``;
* a frame change on the server (what playback does 30 times a second): our batched
  meshes (a few messages per group) beside the obvious alternative, one viser mesh per
  part with its position, rotation and scale sent per part.  No browser is connected, so
  this is the server's cost of building and queueing the messages.
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200, help="frame changes to time")
    args = ap.parse_args()

    import numpy as np
    from scipy.spatial.transform import Rotation

    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.geometry.build import build_scene
    from musclemotion.sample import sample_paths
    from musclemotion.view.model import group_parts
    from musclemotion.view.server import Viewer

    asf, amc = sample_paths()
    skeleton = read_asf(asf)
    motion = read_amc(amc, skeleton)
    scene = build_scene(skeleton, motion, title="sample")
    f, n = scene.n_frames, len(scene.parts)
    print(f"sample take: {f} frames, {n} parts")

    t0 = time.perf_counter()
    groups = group_parts(scene)
    ours = time.perf_counter() - t0
    rot = np.concatenate([np.stack([p.rotation for p in g.parts], axis=1).reshape(-1, 3, 3)
                          for g in groups])
    # (scipy rejects the degenerate "rotations" of zero-length tendon pieces: skip them)
    rot = rot[np.abs(np.linalg.det(rot) - 1.0) < 1e-6]
    t0 = time.perf_counter()
    Rotation.from_matrix(rot).as_quat()
    base = time.perf_counter() - t0
    print(f"  start-up: group {n} parts into {len(groups)} instanced meshes, all frames "
          f"{1000 * ours:8.1f} ms")
    print(f"  baseline: scipy Rotation.from_matrix().as_quat(), the {len(rot)} proper "
          f"rotations {1000 * base:8.1f} ms")

    v = Viewer(scene, port=0)
    try:
        frames = np.arange(args.frames) % f
        v.set_frame(1)
        t0 = time.perf_counter()
        for i in frames:
            v.set_frame(int(i))
        batched = (time.perf_counter() - t0) / len(frames)

        # baseline: one mesh per part, each moved on its own
        handles = [v.server.scene.add_mesh_simple(
            f"/baseline/{k}", p.mesh.vertices, p.mesh.faces, visible=False)
            for k, p in enumerate(g for grp in groups for g in grp.parts)]
        quats = [g.wxyzs[:, i] for g in groups for i in range(len(g.parts))]
        parts = [p for g in groups for p in g.parts]
        t0 = time.perf_counter()
        for i in frames:
            with v.server.atomic():
                for h, p, q in zip(handles, parts, quats, strict=True):
                    h.position = p.translation[i]
                    h.wxyz = q[i]
                    h.scale = tuple(p.scale[i])
        per_part = (time.perf_counter() - t0) / len(frames)
    finally:
        v.stop()
    print(f"  frame change, batched meshes ({len(groups)} groups)       "
          f"{1000 * batched:8.2f} ms/frame  (budget at 30 fps: 33 ms)")
    print(f"  baseline: one mesh per part ({n} parts)              "
          f"{1000 * per_part:8.2f} ms/frame")


if __name__ == "__main__":
    main()
