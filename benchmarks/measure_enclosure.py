"""Measure 2 per frame with and without the enclosure push (issue 12): the worst frame's
share of bone and muscle mesh vertices inside the skin (winding number, libigl), how far
the farthest lies outside, what is outside there, and the CPU time of the skin a frame.

    python benchmarks/measure_enclosure.py [sample] [05_02] [07_05] [135_06]

Frames: every 8th of the sample, about 40 of each shared take (every ``n // 40``-th).
Needs the dev extra (libigl) and, for the CMU takes, the shared data set."""

from __future__ import annotations

import sys
import time

import numpy as np

from common import shared_dir
from musclemotion.acclaim import read_amc, read_asf
from musclemotion.geometry.build import build_scene
from musclemotion.kinematics import forward_kinematics
from musclemotion.sample import sample_paths
from musclemotion.skin import bind_skin, deform_skin

#: the shared takes of tests/test_skin_measures.py's SHARED_TAKES, with their ASF files
TAKES = {"05_02": ("cmu-via-cyrochak-CSCI-4611/05.asf", "cmu-via-cyrochak-CSCI-4611/05_02.amc"),
         "07_05": ("cmu-via-Visdoom-mocapPlayer/07-walk.asf",
                   "cmu-via-Visdoom-mocapPlayer/07_05-walk.amc"),
         "135_06": ("cmu-via-Visdoom-mocapPlayer/135-martialArts.asf",
                    "cmu-via-Visdoom-mocapPlayer/135_06-martialArts.amc")}


def worst_frame(scene, out, binding) -> str:
    """Measure 2 per frame over ``out``'s frames, and what is outside in the worst."""
    import igl
    faces = np.ascontiguousarray(out.faces, dtype=np.int64)
    parts = [p for p in scene.parts if p.layer in ("bones", "muscles")]
    worst, far, wt = 1.0, 0.0, 0
    for t in range(out.n_frames):
        q = np.concatenate([p.world_vertices(t) for p in parts])
        v = np.ascontiguousarray(out.vertices_m[t], dtype=np.float64)
        o = igl.fast_winding_number(v, faces, q) < 0.5
        if o.any():
            far = max(far, 1000 * float(igl.signed_distance(q[o], v, faces)[0].max()))
        if 1 - o.mean() < worst:
            worst, wt = 1 - o.mean(), t
    q = np.concatenate([p.world_vertices(wt) for p in parts])
    names = np.concatenate([[p.name] * len(p.world_vertices(wt)) for p in parts])
    o = igl.fast_winding_number(np.ascontiguousarray(out.vertices_m[wt], dtype=np.float64),
                                faces, q) < 0.5
    u, c = np.unique(names[o], return_counts=True)
    top = ", ".join(f"{u[i]} {c[i]}" for i in np.argsort(-c)[:5])
    return f"worst {100 * worst:.3f}% inside (frame {wt}), {far:.1f} mm out; there: {top}"


def main() -> int:
    names = sys.argv[1:] or ["sample", *TAKES]
    for name in names:
        if name == "sample":
            asf, amc = sample_paths()
        else:
            base = shared_dir() / "data" / "asfamc"
            asf, amc = (base / p for p in TAKES[name])
        sk = read_asf(asf)
        motion = read_amc(amc, sk, skip_unknown_bones=True)
        step = 8 if name == "sample" else max(1, motion.n_frames // 40)
        m = motion.select(np.arange(0, motion.n_frames, step))
        scene = build_scene(sk, m, layers=("bones", "muscles"))
        poses = forward_kinematics(sk, m, units="m")
        binding = bind_skin(sk)
        for enclose in (False, True):
            deform_skin(binding, poses.select(slice(0, 2)),
                        states=scene.muscle_states.select(slice(0, 2)), enclose=enclose)
            t0 = time.process_time()
            out = deform_skin(binding, poses, states=scene.muscle_states, enclose=enclose)
            ms = 1000 * (time.process_time() - t0) / poses.n_frames
            print(f"{name} (every {step}th frame, {poses.n_frames}) enclose={enclose}: "
                  f"{worst_frame(scene, out, binding)}; {ms:.2f} ms CPU a frame", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
