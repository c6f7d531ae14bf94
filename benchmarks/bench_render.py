"""Rendering speed at 1280x720: end to end (pose, meshes, render, encode) beside the
renderer alone and the encoder alone, for the full body with every muscle.

Run: ``.venv/bin/python benchmarks/bench_render.py [--seconds 8] [--repeat 3]``
(default: the whole 8 s sample take; a 2 s clip, where set-up weighs more, and a cold
``musclemotion render`` process, start-up and imports included, are measured too).
Each figure is the best of ``--repeat`` runs (other processes on the 2 cores only ever
slow a run down).  Printed per line: frames per second (wall clock), and CPU
milliseconds per frame of this process (all its threads, e.g. Mesa's rasteriser
threads) plus, where ffmpeg runs, ffmpeg's own CPU.  The last column turns the total CPU
per frame into the frame rate 2 otherwise idle cores could reach if the work overlapped
perfectly (an estimate, independent of the machine's load).  The baseline is the same
work done one step after the other: building the scene, rendering, encoding
(1 / (1/build fps + 1/render fps + 1/encode fps)).
Goal: end to end >= 30 fps on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time


class Clock:
    """Wall time, this process's CPU time and its finished children's (ffmpeg) CPU time."""

    def __init__(self) -> None:
        self.t = time.perf_counter()
        self.cpu = time.process_time()
        self.kids = self._kids()

    @staticmethod
    def _kids() -> float:
        r = resource.getrusage(resource.RUSAGE_CHILDREN)
        return r.ru_utime + r.ru_stime

    def stop(self, n: int) -> tuple[float, float, float]:
        """(fps, ms CPU/frame here, ms CPU/frame in children) for ``n`` frames."""
        wall = time.perf_counter() - self.t
        return (n / wall, 1000 * (time.process_time() - self.cpu) / n,
                1000 * (self._kids() - self.kids) / n)


def best(fn, repeat: int) -> tuple[float, float, float]:
    """The run with the highest fps of ``repeat`` runs of ``fn() -> (fps, cpu, kids)``."""
    return max((fn() for _ in range(repeat)), key=lambda r: r[0])


def line(label: str, r: tuple[float, float, float], kids_name: str = "ffmpeg") -> float:
    fps, cpu, kids = r
    total = cpu + kids
    extra = f" + {kids_name} {kids:5.1f}" if kids > 0.05 else " " * 15
    print(f"  {label:<40} {fps:6.1f} fps  {cpu:5.1f} ms CPU{extra}"
          f"   -> {2000.0 / total:5.1f} fps on 2 idle cores")
    return fps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0,
                    help="seconds of the sample take (30 fps; it lasts 8 s)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per figure (best is kept)")
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    args = ap.parse_args()

    from dataclasses import replace

    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.geometry.build import build_scene
    from musclemotion.geometry.scene import DEFAULT_LAYERS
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
    times = video_times(min(args.seconds, motion.duration_s), fps)
    n = len(times)
    print(f"render benchmark: {args.width}x{args.height}, {n} frames of the sample at "
          f"{fps:g} fps, best of {args.repeat}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}")

    def full_scene():
        """build_scene with the layers `musclemotion render` draws by default: the full
        body with every muscle (bones, muscles, tendons; the stick skeleton is extra)."""
        return build_scene(skeleton, motion, times_s=times, layers=DEFAULT_LAYERS)

    def run_build():
        c = Clock()
        full_scene()
        return c.stop(n)

    build_fps = line("pose + meshes (build_scene, default layers)", best(run_build, args.repeat))
    scene = full_scene()
    counts: dict[str, int] = {}
    for p in scene.parts:
        counts[p.layer] = counts.get(p.layer, 0) + 1
    base = RenderOptions(width=args.width, height=args.height)
    frames = {aa: SceneFrames(scene, replace(base, aa=aa)) for aa in ("none", "fxaa", "msaa")}
    tris = sum(m.faces.shape[0] * g.shape[1]
               for m, g in zip(frames["none"].meshes, frames["none"].packed, strict=True))
    print(f"  scene: {len(scene.parts)} parts {counts}; drawn as "
          f"{len(frames['none'].meshes)} instanced meshes, {tris} triangles per frame")

    # the same take with the arm muscles alone (the table before the legs and trunk)
    from musclemotion.muscles import load_muscle_table
    table = load_muscle_table()
    arms = table.only(table.in_regions(["arms"]))
    if arms.names != table.names:
        def run_build_arms():
            c = Clock()
            build_scene(skeleton, motion, times_s=times, layers=DEFAULT_LAYERS, muscles=arms)
            return c.stop(n)
        arm_fps = line("pose + meshes, arm muscles only", best(run_build_arms, args.repeat))
        print(f"    every muscle ({len(table.names)}) costs {arm_fps / build_fps:4.2f}x the "
              f"arm muscles' ({len(arms.names)}) build time")
        arm_scene = build_scene(skeleton, motion, times_s=times, layers=DEFAULT_LAYERS,
                                muscles=arms)
        arm_frames = SceneFrames(arm_scene, replace(base, aa="fxaa"))
        r = GLRenderer(args.width, args.height, aa="fxaa")
        list(render_frames(arm_frames, [0], r))

        def run_render_arms():
            c = Clock()
            for _ in render_frames(arm_frames, range(n), r, channels=4):
                pass
            return c.stop(n)
        arm_render = best(run_render_arms, args.repeat)
        r.close()
        line(f"render, aa=fxaa, arm muscles only ({len(arm_scene.parts)} parts)", arm_render)

    print("renderer alone (caption overlay, no encoding):")
    result = {}
    for aa in ("none", "fxaa", "msaa"):
        r = GLRenderer(args.width, args.height, aa=aa)
        list(render_frames(frames[aa], [0], r))            # warm up: shader compile

        def run_render(aa=aa, r=r):
            c = Clock()
            for _ in render_frames(frames[aa], range(n), r, channels=4):
                pass
            return c.stop(n)
        result[aa] = line(f"render, aa={aa}", best(run_render, args.repeat))
        r.close()

    imgs = list(render_frames(frames["fxaa"], range(min(n, 30)), channels=4))
    with tempfile.TemporaryDirectory() as tmp:
        print("encoder alone (ffmpeg libx264 veryfast, RGBA in, yuv420p, frames from memory):")

        def run_encode():
            c = Clock()
            w = VideoWriter(os.path.join(tmp, "enc.mp4"), args.width, args.height, fps,
                            channels=4)
            for k in range(n):
                w.write(imgs[k % len(imgs)])
            w.close()
            return c.stop(n)
        enc = line("encode", best(run_encode, args.repeat))
        seq = {aa: 1.0 / (1.0 / build_fps + 1.0 / result[aa] + 1.0 / enc)
               for aa in ("none", "fxaa")}
        print(f"baseline, build, render, encode one after the other: {seq['none']:.1f} fps "
              f"(aa=none), {seq['fxaa']:.1f} fps (aa=fxaa)")

        print(f"end to end (render_video: build_scene + render + encode, overlapped), "
              f"{n} frames:")
        for aa in ("fxaa", "none"):
            def run_e2e(aa=aa, clip=times):
                c = Clock()
                scene = build_scene(skeleton, motion, times_s=clip, layers=DEFAULT_LAYERS)
                render_video(scene, os.path.join(tmp, f"e2e_{aa}.mp4"), fps,
                             replace(base, aa=aa), quiet=True)
                return c.stop(len(clip))
            e2e = line(f"end to end, aa={aa}", best(run_e2e, args.repeat))
            print(f"    = {e2e / seq[aa]:4.2f}x its one-after-the-other baseline; goal 30 fps "
                  f"here: {'met' if e2e >= 30 else 'not met'}")
        short = times[:60]
        e2e = line(f"end to end, aa=fxaa, a {len(short) / fps:g} s clip",
                   best(lambda: run_e2e("fxaa", short), args.repeat))
        print(f"    (set-up weighs more in a short clip); goal 30 fps here: "
              f"{'met' if e2e >= 30 else 'not met'}")

        import subprocess
        import sys
        exe = os.path.join(os.path.dirname(sys.executable), "musclemotion")  # the venv's
        cmd = [exe, "render", str(asf), str(amc), "-o",
               os.path.join(tmp, "cli.mp4"), "--quiet", "--width", str(args.width),
               "--height", str(args.height), "--fps", f"{fps:g}"]
        frames_cli = len(video_times(motion.duration_s, fps))

        def run_cli():
            c = Clock()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            return c.stop(frames_cli)
        e2e = line(f"musclemotion render ({frames_cli} frames)", best(run_cli, args.repeat),
                   kids_name="process")
        print(f"    (a new process: start-up, imports and reading included); goal 30 fps "
              f"here: {'met' if e2e >= 30 else 'not met'}")


if __name__ == "__main__":
    main()
