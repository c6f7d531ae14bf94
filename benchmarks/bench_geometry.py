"""Muscle meshes of one frame: batched per shared mesh vs one part at a time.

Run: ``python benchmarks/bench_geometry.py`` (``make bench``).  Uses the longest shared
trial (55_27, 5003 frames) when ../shared is there, else the shipped sample.
Goal (issue 3): all muscle meshes of one frame in under 2 ms.
"""

from __future__ import annotations

import time
from pathlib import Path

from common import SUBDIR, shared_dir
from musclemotion.acclaim import read_amc, read_asf
from musclemotion.geometry.build import build_scene
from musclemotion.geometry.scene import instance_batches
from musclemotion.sample import sample_paths


def _inputs() -> tuple[Path, Path]:
    d = shared_dir() / SUBDIR
    if (d / "55_27.amc").exists():
        return d / "55.asf", d / "55_27.amc"
    return sample_paths()


def _best(fn, repeat: int = 50) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    asf, amc = _inputs()
    sk = read_asf(asf)
    mo = read_amc(amc, sk)
    t = time.perf_counter()
    scene = build_scene(sk, mo, layers=("muscles", "tendons"))
    build_s = time.perf_counter() - t
    parts = scene.layer("muscles", "tendons")
    n_vert = sum(len(p.mesh.vertices) for p in parts)
    frame = scene.n_frames // 2
    t = time.perf_counter()
    batches = instance_batches(parts)
    stack_s = time.perf_counter() - t
    batched = _best(lambda: [b.vertices(frame) for b in batches])
    loop = _best(lambda: [p.world_vertices(frame) for p in parts])
    print(f"input: {amc.name} ({scene.n_frames} frames), {len(parts)} muscle/tendon parts, "
          f"{n_vert} vertices a frame")
    print(f"{'build_scene (muscles+tendons, all frames)':45s} {build_s * 1e3:9.1f} ms")
    print(f"{'stack transforms per shared mesh (once)':45s} {stack_s * 1e3:9.1f} ms")
    print(f"{'one frame, batched per shared mesh':45s} {batched * 1e3:9.3f} ms")
    print(f"{'one frame, one part at a time (baseline)':45s} {loop * 1e3:9.3f} ms"
          f"   ratio {loop / batched:.1f}x")
    print(f"goal: < 2 ms a frame -> {'met' if batched < 2e-3 else 'NOT met'}")


if __name__ == "__main__":
    main()
