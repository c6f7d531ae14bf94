"""Render speed with the skin (issue 12, measure 11): ``musclemotion render`` at 1280x720
with every muscle and the skin see-through (opacity 0.35) must run >= 30 fps end to end.

On the longest shared take, CMU 55_27 (5003 mocap frames at 120 fps: 1251 video frames
at 30 fps), or the shipped sample when the shared data is absent.  Printed per line: wall
time, frames per second (wall clock), and CPU milliseconds per frame of this process (all
its threads) plus ffmpeg's where it runs.  The baseline, run in this process on the same
frames, is the same work without the skin layer (bones, muscles, tendons), so each skin
figure is given as a ratio of it: the pre-build (``build_scene``: poses, anatomy, muscle
states, parts and, with the skin, its deformation), ``SceneFrames`` (instance data, camera,
FXAA tiles), the render loop alone (no encoding) and end to end (``render_video`` after
``build_scene``, encoded).  Then the skin's deformation alone beside plain LBS, and a new
``musclemotion render`` process each way (start-up, imports, reading and the cached skin
binding included; the first run fills the disk cache).  After each of the last two, the
goal line: the wall-clock fps, and the whole CPU a frame (this process's threads and
ffmpeg's) as the fps two otherwise idle cores could reach at best, the figure that does
not depend on how loaded the host is.

``--stages`` prints instead where the render loop's CPU goes with the skin: the loop drawn
as it is and with one thing left out (the skin, the floor with its grid and shadow, FXAA,
each group of instanced meshes), interleaved in blocks of frames in one process so that a
loaded machine disturbs every variant alike, as CPU milliseconds a frame (all threads) and
the difference from the full frame; then how the full frame's CPU splits between the
calling thread (Python, Mesa's vertex stage and binning) and llvmpipe's rasteriser threads.

Run: ``.venv/bin/python benchmarks/bench_render_skin.py [--frames N] [--repeat 1] [--stages]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

from bench_render import Clock
from common import SUBDIR, shared_dir

SKIN = ("bones", "muscles", "tendons", "skin")
PLAIN = ("bones", "muscles", "tendons")


def line(label: str, wall: float, n: int, cpu_ms: float, kids_ms: float = 0.0,
         base: float | None = None, kids_name: str = "ffmpeg") -> None:
    extra = f" + {kids_name} {kids_ms:5.1f}" if kids_ms > 0.05 else " " * 15
    ratio = f"   {wall / base:5.2f}x the time without the skin" if base else ""
    print(f"  {label:<34} {wall:7.2f} s {n / wall:6.1f} fps {cpu_ms:6.1f} ms CPU/frame"
          f"{extra}{ratio}", flush=True)


def goal(what: str, wall: float, n: int, cpu_ms: float) -> None:
    """The goal line: wall-clock fps, and the CPU a frame (this process's threads and
    ffmpeg's) turned into the fps two otherwise idle cores could reach at best (the
    work spread perfectly over both): on a loaded host the first says little, the
    second does not depend on the load (only on how the CPU time is spent)."""
    fps = n / wall
    print(f"    {what}: {fps:.1f} fps wall clock (goal 30 fps {'met' if fps >= 30 else 'not met'}"
          f" at load {os.getloadavg()[0]:.1f}); {cpu_ms:.1f} ms CPU a frame in all, at best "
          f"{2000.0 / cpu_ms:.1f} fps on 2 idle cores", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=0, help="video frames (default: all)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per figure (best kept)")
    ap.add_argument("--cli", action=argparse.BooleanOptionalAction, default=True,
                    help="also time `musclemotion render` processes (default on)")
    ap.add_argument("--stages", action="store_true",
                    help="only the render loop's CPU by stage (interleaved variants)")
    args = ap.parse_args()

    from dataclasses import replace

    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.geometry.build import build_scene, layered_muscle_states
    from musclemotion.kinematics import forward_kinematics, resample
    from musclemotion.render.gl import GLRenderer
    from musclemotion.render.video import (
        RenderOptions,
        SceneFrames,
        render_frames,
        render_video,
        video_times,
    )
    from musclemotion.skin import bind_skin, deform_skin, lbs

    folder = shared_dir() / SUBDIR
    asf, amc = folder / "55.asf", folder / "55_27.amc"
    if not amc.exists():
        from musclemotion.sample import sample_paths
        asf, amc = sample_paths()
    skeleton = read_asf(asf)
    motion = read_amc(amc, skeleton)
    times = video_times(motion.duration_s, 30.0)
    if args.frames:
        times = times[:args.frames]
    n = len(times)
    print(f"render with the skin: {amc.name}, {n} video frames at 30 fps, 1280x720, "
          f"best of {args.repeat}, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.1f}")
    bind_skin(skeleton)                                   # fill the caches once
    if args.stages:
        return stages(skeleton, motion, times[:args.frames or 300], amc.stem)
    build_scene(skeleton, motion, layers=SKIN, times_s=times[:2])   # and warm up imports

    def best(fn):
        """(wall s, CPU ms/frame, children's CPU ms/frame) of the fastest run."""
        runs = []
        for _ in range(args.repeat):
            c = Clock()
            fn()
            fps, cpu, kids = c.stop(n)
            runs.append((n / fps, cpu, kids))
        return min(runs)

    base = RenderOptions(width=1280, height=720, skin_opacity=0.35)
    scenes, walls, cpus = {}, {}, {}
    print("pre-build (build_scene):")
    for name, layers in (("without the skin", PLAIN), ("with the skin", SKIN)):
        wall, cpu, _ = best(lambda layers=layers: build_scene(
            skeleton, motion, layers=layers, times_s=times, title=amc.stem))
        walls["build", name] = wall
        line(name, wall, n, cpu, base=walls.get(("build", "without the skin")))
        scenes[name] = build_scene(skeleton, motion, layers=layers, times_s=times,
                                   title=amc.stem)
    print("SceneFrames (instances, camera, FXAA tiles):")
    for name, layers in (("without the skin", PLAIN), ("with the skin", SKIN)):
        opts = replace(base, layers=layers)
        wall, cpu, _ = best(lambda opts=opts, name=name: SceneFrames(scenes[name], opts))
        walls["frames", name] = wall
        line(name, wall, n, cpu, base=walls.get(("frames", "without the skin")))
    print("render loop alone (no encoding):")
    for name, layers in (("without the skin", PLAIN), ("with the skin", SKIN)):
        sf = SceneFrames(scenes[name], replace(base, layers=layers))
        r = GLRenderer(1280, 720, aa="fxaa")
        list(render_frames(sf, [0], r))                    # warm up: shader compile

        def run(sf=sf, r=r):
            for _ in render_frames(sf, range(n), r, channels=4):
                pass
        wall, cpu, _ = best(run)
        r.close()
        walls["render", name] = wall
        line(name, wall, n, cpu, base=walls.get(("render", "without the skin")))
    with tempfile.TemporaryDirectory() as tmp:
        print("end to end (build_scene + render_video, encoded):")
        for name, layers in (("without the skin", PLAIN), ("with the skin", SKIN)):
            opts = replace(base, layers=layers)

            def e2e(layers=layers, opts=opts):
                sc = build_scene(skeleton, motion, layers=layers, times_s=times,
                                 title=amc.stem)
                render_video(sc, os.path.join(tmp, "e2e.mp4"), 30.0, opts, quiet=True)
            wall, cpu, kids = best(e2e)
            walls["e2e", name] = wall
            cpus["e2e", name] = cpu + kids
            line(name, wall, n, cpu, kids, base=walls.get(("e2e", "without the skin")))
        goal("with the skin, end to end in one process", walls["e2e", "with the skin"], n,
             cpus["e2e", "with the skin"])

        poses = resample(forward_kinematics(skeleton, motion, units="m"), times)
        binding = bind_skin(skeleton)
        states = layered_muscle_states(skeleton, poses, times)
        print("the skin's deformation alone (CPU time):")
        t0 = time.process_time()
        lbs(binding, poses)
        plain = time.process_time() - t0
        t0 = time.process_time()
        deform_skin(binding, poses, states=states)
        fast = time.process_time() - t0
        print(f"  plain LBS (float64)                {1000 * plain / n:6.2f} ms/frame")
        print(f"  deform_skin fast                   {1000 * fast / n:6.2f} ms/frame   "
              f"{fast / plain:5.2f}x plain LBS")

        if args.cli:
            exe = os.path.join(os.path.dirname(sys.executable), "musclemotion")
            frames = [] if not args.frames else ["--frames", f"0:{args.frames * 4}"]
            print("musclemotion render (a new process each, --quiet):")
            for name, layers in (("without the skin", PLAIN), ("with the skin", SKIN)):
                cmd = [exe, "render", str(asf), str(amc), "-o", os.path.join(tmp, "c.mp4"),
                       "--quiet", "--layers", ",".join(layers), "--skin-opacity", "0.35",
                       *frames]
                wall, cpu, kids = best(lambda cmd=cmd: subprocess.run(
                    cmd, check=True, stdout=subprocess.DEVNULL))
                walls["cli", name] = wall
                cpus["cli", name] = kids
                line(name, wall, n, 0.0, kids, base=walls.get(("cli", "without the skin")),
                     kids_name="process")
            goal("with the skin, a new musclemotion render process", walls["cli", "with the skin"],
                 n, cpus["cli", "with the skin"])
    return 0


def thread_cpu() -> dict[str, float]:
    """CPU seconds so far of each thread of this process (Linux), by ``name:tid``."""
    out = {}
    tick = os.sysconf("SC_CLK_TCK")
    for tid in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{tid}/stat") as f:
            st = f.read()
        fields = st[st.rindex(")") + 2:].split()
        out[f"{st[st.index('(') + 1:st.rindex(')')]}:{tid}"] = (
            int(fields[11]) + int(fields[12])) / tick
    return out


def stages(skeleton, motion, times, title: str, block: int = 10) -> int:
    """Print the render loop's CPU per frame with the skin, whole and with one stage left
    out (variants interleaved in blocks of ``block`` frames), and its split by thread."""
    from dataclasses import replace

    import numpy as np

    from musclemotion.geometry.build import build_scene
    from musclemotion.render.gl import GLRenderer
    from musclemotion.render.video import RenderOptions, SceneFrames, load_scene

    n = len(times)
    scene = build_scene(skeleton, motion, layers=SKIN, times_s=times, title=title)
    sf = SceneFrames(scene, RenderOptions(width=1280, height=720, skin_opacity=0.35,
                                          layers=SKIN))
    r = GLRenderer(1280, 720, aa="fxaa")
    load_scene(r, sf)
    ov = sf.overlay()
    none = np.zeros((0, 4), np.float32)
    variants = {"the full frame": lambda f: f,
                "without the skin": lambda f: replace(f, skin=None),
                "without the floor (grid, shadow)": lambda f: replace(f, floor_y=None),
                "without FXAA": lambda f: replace(f, aa_tiles=none)}
    for g, (mesh, packed) in enumerate(zip(sf.meshes, sf.packed, strict=True)):
        k = packed.shape[1]
        if k > 1 or mesh.faces.shape[0] * k > 2000:
            variants[f"without mesh {g} ({mesh.faces.shape[0]} tris x {k})"] = (
                lambda f, g=g: replace(f, instances=[a[:0] if j == g else a
                                                     for j, a in enumerate(f.instances)]))
    singles = [g for g, p in enumerate(sf.packed) if p.shape[1] == 1]
    tris = sum(sf.meshes[g].faces.shape[0] for g in singles)
    variants[f"without the {len(singles)} one-off meshes ({tris} tris)"] = (
        lambda f: replace(f, instances=[a[:0] if j in singles else a
                                        for j, a in enumerate(f.instances)]))
    variants["without any mesh"] = lambda f: replace(f, instances=[a[:0] for a in f.instances])
    for fn in variants.values():                          # warm up: shader variants
        r.collect(r.submit(fn(sf.frame(0))), 4)
    cpu = dict.fromkeys(variants, 0.0)
    split: dict[str, float] = {}
    for b0 in range(0, n, block):
        idx = range(b0, min(b0 + block, n))
        for name, fn in variants.items():
            th0 = thread_cpu() if name == "the full frame" else None
            t0 = time.process_time()
            for i in idx:
                img = r.collect(r.submit(fn(sf.frame(i))), 4)
                ov.apply(img, float(scene.times_s[i]), float(scene.frame_numbers[i]))
            cpu[name] += time.process_time() - t0
            if th0 is not None:
                for k, v in thread_cpu().items():
                    split[k.split(":")[0]] = split.get(k.split(":")[0], 0.0) + v - th0.get(k, 0.0)
    r.close()
    print(f"render loop with the skin by stage, {n} frames, blocks of {block} interleaved, "
          f"load average {os.getloadavg()[0]:.1f}:")
    full = cpu["the full frame"] / n
    for name, c in cpu.items():
        print(f"  {name:<44} {1000 * c / n:6.1f} ms CPU/frame  ({1000 * (c / n - full):+6.1f})")
    print("  the full frame by thread (1/100 s ticks): " + ", ".join(
        f"{k} {1000 * v / n:.1f}" for k, v in sorted(split.items()) if v > 0) + " ms/frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
