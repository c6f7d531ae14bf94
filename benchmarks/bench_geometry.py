"""Muscle meshes of one frame: batched per shared mesh vs one part at a time.

Run: ``python benchmarks/bench_geometry.py`` (``make bench``).  Uses the longest shared
trial (55_27, 5003 frames) when ../shared is there, else the shipped sample.
Goal (issue 11; issue 3 asked for 2 ms): every muscle mesh of one frame (the whole body's
muscles and tendons) in at most 1 ms.  Times are the best of 50 calls, wall and CPU
(``time.process_time``, less disturbed by other jobs on a shared machine).
"""

from __future__ import annotations

import os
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


GOAL_S = 1e-3


def _best(fn, repeat: int = 50, clock=time.perf_counter) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = clock()
        fn()
        best = min(best, clock() - t)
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
    load0 = os.getloadavg()[0]
    batched = _best(lambda: [b.vertices(frame) for b in batches])
    batched_cpu = _best(lambda: [b.vertices(frame) for b in batches], clock=time.process_time)
    loop = _best(lambda: [p.world_vertices(frame) for p in parts])
    print(f"input: {amc.name} ({scene.n_frames} frames), {len(parts)} muscle/tendon parts, "
          f"{n_vert} vertices a frame")
    print(f"{'build_scene (muscles+tendons, all frames)':45s} {build_s * 1e3:9.1f} ms")
    print(f"{'stack transforms per shared mesh (once)':45s} {stack_s * 1e3:9.1f} ms")
    print(f"{'one frame, batched per shared mesh':45s} {batched * 1e3:9.3f} ms"
          f"   (CPU {batched_cpu * 1e3:.3f} ms)")
    print(f"{'one frame, one part at a time (baseline)':45s} {loop * 1e3:9.3f} ms"
          f"   ratio {loop / batched:.1f}x")
    print(f"load average (1 min) {load0:.2f} before, {os.getloadavg()[0]:.2f} after")
    print(f"goal: at most {GOAL_S * 1e3:.0f} ms a frame -> "
          f"{'met' if batched <= GOAL_S else 'NOT met'}")


if __name__ == "__main__":
    main()
