"""Rendering speed at 1280x720: end to end (pose, meshes, render, encode) beside the
renderer alone and the encoder alone, for the full body with every muscle.

Run: ``.venv/bin/python benchmarks/bench_render.py [--seconds 4] [--width 1280 --height 720]``.
Prints frames per second (wall clock) and CPU milliseconds per frame (all threads of this
process; ffmpeg runs in its own process, so its CPU is not in that figure).  The goal is
end-to-end >= 30 fps on 2 cores; the baseline beside it is the same rendering and
encoding done one after the other (1 / (1/render fps + 1/encode fps)).  The machine's
load average is printed first: other processes on the 2 cores slow every figure.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time


def _clock():
    return time.perf_counter(), time.process_time()


def _report(label: str, n: int, t0: tuple[float, float]) -> float:
    wall = time.perf_counter() - t0[0]
    cpu = time.process_time() - t0[1]
    fps = n / wall
    print(f"  {label:<46} {fps:7.1f} fps   {1000 * cpu / n:7.1f} ms CPU/frame")
    return fps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=4.0, help="seconds of the take (30 fps)")
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    args = ap.parse_args()

    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.geometry.build import build_scene
    from musclemotion.render.gl import GLRenderer
    from musclemotion.render.video import (
        RenderOptions,
        SceneFrames,
        VideoWriter,
        render_frames,
        render_video,
        video_times,
    )
    from musclemotion.sample import sample_paths

    asf, amc = sample_paths()
    skeleton = read_asf(asf)
    motion = read_amc(amc, skeleton)
    fps = 30.0
    seconds = min(args.seconds, motion.duration_s)
    times = video_times(seconds, fps)
    n = len(times)
    print(f"render benchmark: {args.width}x{args.height}, {n} frames ({seconds:g} s at "
          f"{fps:g} fps) of the sample, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")

    def full_scene():
        """build_scene with every layer; the bone meshes added here while build_scene
        does not make the "bones" layer yet (so the benchmark draws the full body)."""
        sc = build_scene(skeleton, motion, times_s=times)
        if not any(p.layer == "bones" for p in sc.parts):
            from dataclasses import replace

            from musclemotion.geometry.bones import bone_parts
            from musclemotion.kinematics import forward_kinematics, resample
            poses = resample(forward_kinematics(skeleton, motion, units="m"), times)
            sc = replace(sc, parts=tuple(bone_parts(skeleton, poses)) + sc.parts)
        return sc

    t0 = _clock()
    scene = full_scene()
    _report("pose + meshes (build_scene, all layers)", n, t0)
    counts = {}
    for p in scene.parts:
        counts[p.layer] = counts.get(p.layer, 0) + 1
    print(f"  scene: {len(scene.parts)} parts {counts}")

    base = RenderOptions(width=args.width, height=args.height)
    frames = {}
    t0 = _clock()
    for aa in ("none", "fxaa", "msaa"):
        frames[aa] = SceneFrames(scene, RenderOptions(**{**base.__dict__, "aa": aa}))
    _report("camera + instance packing (x3)", 3 * n, t0)
    tris = sum(m.faces.shape[0] * g.shape[1]
               for m, g in zip(frames["none"].meshes, frames["none"].packed, strict=True))
    print(f"  {len(frames['none'].meshes)} meshes (draw calls), {tris} triangles per frame")

    print("renderer alone (no overlay work beyond the caption, no encoding):")
    result = {}
    for aa in ("none", "fxaa", "msaa"):
        r = GLRenderer(args.width, args.height, aa=aa)
        list(render_frames(frames[aa], [0], r))            # warm up: shader compile
        t0 = _clock()
        for _ in render_frames(frames[aa], range(n), r):
            pass
        result[aa] = _report(f"render, aa={aa}", n, t0)
        r.close()

    imgs = list(render_frames(frames["fxaa"], range(min(n, 30))))
    with tempfile.TemporaryDirectory() as tmp:
        print("encoder alone (ffmpeg libx264 veryfast, yuv420p, fed from memory):")
        t0 = _clock()
        w = VideoWriter(os.path.join(tmp, "enc.mp4"), args.width, args.height, fps)
        for k in range(n):
            w.write(imgs[k % len(imgs)])
        w.close()
        enc = _report("encode (CPU column: this process only)", n, t0)

        # baseline: the same work one after the other (render every frame, then encode)
        seq = 1.0 / (1.0 / result["none"] + 1.0 / enc)
        seq_fxaa = 1.0 / (1.0 / result["fxaa"] + 1.0 / enc)
        print(f"baseline, render then encode one after the other: {seq:.1f} fps (aa=none), "
              f"{seq_fxaa:.1f} fps (aa=fxaa)")

        print("end to end (render_video: build_scene + render + encode overlapped):")
        for aa in ("fxaa", "none"):
            t0 = _clock()
            sc = full_scene()
            render_video(sc, os.path.join(tmp, f"e2e_{aa}.mp4"), fps,
                         RenderOptions(**{**base.__dict__, "aa": aa}), quiet=True)
            e2e = _report(f"end to end, aa={aa}", n, t0)
            base_aa = seq_fxaa if aa == "fxaa" else seq
            print(f"    = {e2e / base_aa:4.2f}x its sequential baseline; goal 30 fps "
                  f"({'met' if e2e >= 30 else 'not met'})")
    print(f"summary: render none/fxaa/msaa {result['none']:.1f}/{result['fxaa']:.1f}/"
          f"{result['msaa']:.1f} fps, encode {enc:.1f} fps, baseline {seq:.1f} fps")



if __name__ == "__main__":
    main()
