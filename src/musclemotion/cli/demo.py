"""``musclemotion demo [-o DIR]``: run the pipeline on the shipped sample into DIR
(default ``out/``), printing every file written.

The demo is a list of small steps (:data:`STEPS`), each a function of a
:class:`DemoContext` that writes its files with ``ctx.path(name)`` and reports them with
``ctx.wrote(path)``.  A step whose optional dependency is missing (``ImportError``) is
reported as skipped and the demo goes on.  To add a step: write
``def step_x(ctx: DemoContext) -> None`` and append ``("x", step_x)`` to :data:`STEPS`.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import MusclemotionError
from ..motion import Motion
from ..skeleton import Skeleton
from .common import wrote as _print_wrote


@dataclass
class DemoContext:
    """What every demo step gets: the output folder, the sample's paths, the skeleton and
    motion read from them, and the list of files written so far."""

    out_dir: Path
    skeleton_path: Path
    motion_path: Path
    skeleton: Skeleton
    motion: Motion
    written: list[Path] = field(default_factory=list)
    _poses: dict = field(default_factory=dict, repr=False)

    def path(self, name: str) -> Path:
        """``out_dir / name``."""
        return self.out_dir / name

    def wrote(self, path: Path) -> None:
        """Record and print a written file."""
        self.written.append(Path(path))
        _print_wrote(path)

    def poses(self, units: str = "m"):
        """Forward kinematics of the whole sample motion (cached per ``units``)."""
        if units not in self._poses:
            from ..kinematics import forward_kinematics

            self._poses[units] = forward_kinematics(self.skeleton, self.motion, units=units)
        return self._poses[units]


def step_info(ctx: DemoContext) -> None:
    """``info.json``: what ``musclemotion info --json`` prints for the sample."""
    from ..atomic import atomic_open
    from .info import describe

    info = describe(ctx.skeleton, ctx.motion, skeleton_path=str(ctx.skeleton_path),
                    motion_path=str(ctx.motion_path))
    out = ctx.path("info.json")
    with atomic_open(out, "w", encoding="utf-8") as fh:
        fh.write(json.dumps(info, indent=2) + "\n")
    ctx.wrote(out)


def step_bvh(ctx: DemoContext) -> None:
    """``demo.bvh``: the sample as BVH, metres."""
    from ..export.bvh import write_bvh

    out = ctx.path("demo.bvh")
    write_bvh(ctx.skeleton, ctx.motion, out, units="m")
    ctx.wrote(out)


def step_positions(ctx: DemoContext) -> None:
    """``demo_positions.npz`` and ``demo_positions.csv``: joint positions, metres."""
    from ..export.positions import write_csv, write_npz

    poses = ctx.poses("m")
    for name, writer in (("demo_positions.npz", write_npz), ("demo_positions.csv", write_csv)):
        out = ctx.path(name)
        writer(poses, out)
        ctx.wrote(out)


def step_render(ctx: DemoContext) -> None:
    """``demo.mp4`` (the whole sample, 30 fps, 1280x720), ``demo.png`` (one frame) and
    ``demo_legs.png`` (the same frame from the ``legs`` camera, coloured by activation)."""
    from ..geometry.build import build_scene
    from ..geometry.scene import DEFAULT_LAYERS
    from ..render.video import RenderOptions, render_still, render_video, video_times

    m = ctx.motion
    scene = build_scene(ctx.skeleton, m, times_s=video_times(m.n_frames / m.fps, 30.0),
                        layers=DEFAULT_LAYERS, title=ctx.motion_path.stem)
    out = ctx.path("demo.mp4")
    render_video(scene, out, 30.0, RenderOptions(), quiet=True)
    ctx.wrote(out)
    out = ctx.path("demo.png")
    render_still(scene, out, frame=scene.n_frames // 2, options=RenderOptions())
    ctx.wrote(out)
    out = ctx.path("demo_legs.png")
    render_still(scene, out, frame=scene.n_frames // 2,
                 options=RenderOptions(camera="legs", color_by="activation"))
    ctx.wrote(out)


def step_gltf(ctx: DemoContext) -> None:
    """``demo.glb``: the whole sample as glTF 2.0 (skinned skeleton, bones, muscles,
    tendons, animated; metres, Y up)."""
    from ..export.gltf import write_gltf
    from ..geometry.build import build_scene
    from ..geometry.scene import DEFAULT_LAYERS

    scene = build_scene(ctx.skeleton, ctx.motion, layers=DEFAULT_LAYERS,
                        title=ctx.motion_path.stem)
    out = ctx.path("demo.glb")
    write_gltf(scene, out)
    ctx.wrote(out)


def step_muscles(ctx: DemoContext) -> None:
    """``demo_muscles.csv`` (the muscle table) and ``demo_muscles.png`` (lengths and
    activation over time of the arm muscles), ``demo_muscles_legs.png`` and
    ``demo_muscles_trunk.png`` for the other regions the table has."""
    from ..export.tables import write_muscle_table
    from ..muscles import muscle_states
    from ..muscles.table import REGIONS
    from ..render.plot import plot_muscles

    states = muscle_states(ctx.skeleton, ctx.motion)
    out = ctx.path("demo_muscles.csv")
    write_muscle_table(states, out)
    ctx.wrote(out)
    title = f"{ctx.motion_path.name} on {ctx.skeleton_path.name}"
    for region in REGIONS:
        names = states.muscles_in(region)
        if not names:
            continue
        out = ctx.path("demo_muscles.png" if region == "arms" else f"demo_muscles_{region}.png")
        plot_muscles(states, out, muscles=names, title=f"{title}: {region}")
        ctx.wrote(out)


#: the demo's steps, in order: (name, function)
STEPS: list[tuple[str, Callable[[DemoContext], None]]] = [
    ("info", step_info),
    ("bvh", step_bvh),
    ("positions", step_positions),
    ("muscles", step_muscles),
    ("render", step_render),
    ("gltf", step_gltf),
]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` sub-command."""
    p = sub.add_parser("demo", help="run the pipeline on the shipped sample",
                       description="Convert the shipped sample (skeleton + arm/walk motion) "
                                   "into DIR and print every file written.")
    p.add_argument("-o", "--output", default="out", metavar="DIR",
                   help="output folder (default: out)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run every step of :data:`STEPS`; 0 if each ran or was skipped for a missing
    optional dependency."""
    from ..acclaim import read_amc, read_asf
    from ..sample import sample_paths

    out_dir = Path(args.output)
    if out_dir.exists() and not out_dir.is_dir():
        raise MusclemotionError("demo output must be a folder", file=out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    asf, amc = sample_paths()
    skeleton = read_asf(asf)
    ctx = DemoContext(out_dir, asf, amc, skeleton, read_amc(amc, skeleton))
    print(f"demo: the shipped sample {asf.name} + {amc.name} "
          f"({ctx.motion.n_frames} frames, {ctx.motion.duration_s:.1f} s) -> {out_dir}/")
    skipped = []
    for name, step in STEPS:
        try:
            step(ctx)
        except ImportError as exc:
            skipped.append(name)
            print(f"skipped {name}: needs {exc.name or exc} (not installed or not built yet; "
                  f"pip install -e '.[all]')")
    print(f"demo: {len(ctx.written)} files written to {out_dir}/"
          + (f", skipped: {', '.join(skipped)}" if skipped else ""))
    return 0
