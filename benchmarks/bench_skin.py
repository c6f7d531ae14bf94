"""Skin speed (issue 12, measure 11): ms per frame of the skin beside plain LBS, on the
shipped sample (960 frames, 13,380 vertices), CPU time best of N in this process.

Rows: plain LBS (the baseline, what glTF plays); LBS + normals; ``deform_skin`` fast
(LBS + muscle correction + volume step + normals, the muscle states given, as the
renderer has them) and the same without its volume step (``volume=False``);
the same with the muscle states computed inside; with the opt-in enclosure push
(``enclose=True``); quality "high"; a cold and a cached bind.  Targets: fast <= 8 ms
a frame, high <= 40 ms a frame on 2 cores."""

from __future__ import annotations

import os
import sys
import time

from common import best_time
from musclemotion.acclaim import read_amc, read_asf
from musclemotion.geometry.build import layered_muscle_states
from musclemotion.kinematics import forward_kinematics
from musclemotion.sample import sample_paths
from musclemotion.skin import bind as bind_module
from musclemotion.skin import bind_skin, deform_skin, lbs, vertex_normals


def main() -> int:
    repeat = int(os.environ.get("BENCH_REPEAT", "3"))
    asf, amc = sample_paths()
    sk = read_asf(asf)
    poses = forward_kinematics(sk, read_amc(amc, sk), units="m")
    f = poses.n_frames
    t0 = time.perf_counter()
    binding = bind_skin(sk)
    first = time.perf_counter() - t0
    bind_module._CACHE.clear()
    cached, _ = best_time(lambda: bind_skin(sk), 1)
    states = layered_muscle_states(sk, poses, poses.times_s)
    print(f"skin: {binding.n_vertices} vertices, {len(binding.faces)} triangles, {f} frames; "
          f"bind {first:.2f} s wall (first call this run; cold if the disk cache was empty), "
          f"{1000 * cached:.0f} ms CPU from the cache")

    base, _ = best_time(lambda: lbs(binding, poses), repeat)
    rows = [("plain LBS (baseline)", base)]
    t, _ = best_time(lambda: vertex_normals(binding, lbs(binding, poses)), repeat)
    rows.append(("LBS + normals", t))
    t, _ = best_time(lambda: deform_skin(binding, poses, states=states), repeat)
    rows.append(("fast: LBS + muscle + volume + normals", t))
    t, _ = best_time(lambda: deform_skin(binding, poses, states=states, volume=False), repeat)
    rows.append(("fast without the volume step", t))
    t, _ = best_time(lambda: deform_skin(binding, poses), 1)
    rows.append(("fast, muscle states computed inside", t))
    t, _ = best_time(lambda: deform_skin(binding, poses, states=states, enclose=True), 1)
    rows.append(("fast with the enclosure push (opt-in)", t))
    sub = poses.select(slice(0, 120))
    t, _ = best_time(lambda: deform_skin(binding, sub, states=states.select(slice(0, 120)),
                                         quality="high"), 1)
    rows.append(("high (120 frames)", t * f / 120))
    for name, sec in rows:
        print(f"  {name:42s} {1000 * sec / f:7.2f} ms/frame   {sec / base:6.2f}x LBS")
    return 0


if __name__ == "__main__":
    sys.exit(main())
