"""``musclemotion render``: an H.264 video (``-o OUT.mp4``) or a PNG still (``-o OUT.png
--frame N``) of the layered body, drawn headless (EGL, Mesa's software OpenGL).

The video's frames sample the take at the video's frame times (``--fps``, default 30),
interpolating poses, so the video lasts as long as the take (or the ``--frames`` range).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import MusclemotionError
from .common import (
    add_frame_arg,
    add_output_arg,
    add_scene_args,
    frames_type,
    load_bone_meshes,
    load_inputs,
    opacity_type,
    positive_type,
    prepare_output,
    wrote,
)

VIDEO_SUFFIXES = (".mp4",)
STILL_SUFFIXES = (".png",)


def _size(text: str) -> int:
    if not text.strip().isdigit() or not 16 <= int(text) <= 8192:
        raise argparse.ArgumentTypeError(f"expected a size in pixels 16..8192, got {text!r}")
    return int(text)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``render`` sub-command."""
    from ..render.camera import CAMERAS
    from ..render.colours import COLOR_BY
    from ..render.gl import AA_MODES

    p = sub.add_parser(
        "render", help="render a video (.mp4) or a still (.png) of the layered body",
        description="Render the layered body headless: -o OUT.mp4 for an H.264 video of the "
                    "take (or --frames A:B), -o OUT.png --frame N for one frame.")
    p.add_argument("skeleton", metavar="SKELETON.asf", help="Acclaim skeleton file")
    p.add_argument("motion", metavar="MOTION.amc", help="Acclaim motion file")
    add_output_arg(p, help="output: .mp4 (video) or .png (still)")
    p.add_argument("--frames", type=frames_type, default=None, metavar="A:B",
                   help="0-based, half-open range of mocap frames to render (video)")
    add_frame_arg(p)
    p.add_argument("--fps", type=positive_type, default=30.0,
                   help="video frames per second (default 30)")
    p.add_argument("--motion-fps", type=positive_type, default=None, metavar="FPS",
                   help="frames per second of the motion capture (default 120, as CMU)")
    p.add_argument("--scale", type=positive_type, default=None, metavar="M_PER_UNIT",
                   help="metres per ASF length unit (default: from :units)")
    p.add_argument("--skip-unknown-bones", action="store_true",
                   help="skip AMC lines of bones the skeleton lacks (with a warning)")
    p.add_argument("--width", type=_size, default=1280, help="pixels (default 1280)")
    p.add_argument("--height", type=_size, default=720, help="pixels (default 720)")
    p.add_argument("--camera", choices=CAMERAS, default="follow",
                   help="camera preset (default follow)")
    add_scene_args(p, what="draw")
    p.add_argument("--color-by", choices=COLOR_BY, default="anatomy",
                   help="colour muscles by tissue, activation or strain, or the skin by "
                        "its correction over plain skinning, mm (default anatomy)")
    p.add_argument("--skin-opacity", type=opacity_type, default=1.0, metavar="ALPHA",
                   help="opacity of the skin layer in (0, 1]: 1 opaque (default), less "
                        "see-through over the muscles, e.g. 0.35")
    p.add_argument("--overlay", action=argparse.BooleanOptionalAction, default=True,
                   help="draw the take name, time and frame (default on)")
    p.add_argument("--aa", choices=AA_MODES, default="fxaa",
                   help="anti-aliasing (default fxaa)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``musclemotion render``; returns the exit status."""
    out = Path(args.output)
    suffix = out.suffix.lower()
    if suffix not in VIDEO_SUFFIXES + STILL_SUFFIXES:
        raise MusclemotionError("output must end in .mp4 (video) or .png (still)", file=out)
    still = suffix in STILL_SUFFIXES
    if not still and args.frame is not None:
        raise MusclemotionError("--frame N is for a .png still; use --frames A:B for a video",
                                file=out)
    ns = argparse.Namespace(**vars(args))
    ns.fps = args.motion_fps
    inputs = load_inputs(ns)
    prepare_output(out, *inputs.paths)
    if not still and (args.width % 2 or args.height % 2):
        raise MusclemotionError(f"video width and height must be even (H.264 yuv420p), got "
                                f"{args.width}x{args.height}", file=out)

    from ..geometry.build import build_scene
    from ..render.gl import GLRenderer
    from ..render.video import RenderOptions, SceneFrames, render_frames, video_times

    options = RenderOptions(width=args.width, height=args.height, camera=args.camera,
                            layers=tuple(args.layers), color_by=args.color_by,
                            overlay=args.overlay, aa=args.aa,
                            skin_opacity=args.skin_opacity)
    bone_meshes = load_bone_meshes(args)
    renderer = GLRenderer(args.width, args.height, aa=args.aa)   # fails early without EGL
    try:
        title = Path(inputs.motion_path or "").stem
        if still:
            frame = inputs.frame_index(0 if args.frame is None else args.frame)
            motion = inputs.motion
            scene = build_scene(inputs.skeleton, motion, layers=options.layers,
                                frames=slice(frame, frame + 1), title=title,
                                bone_meshes=bone_meshes, skin_quality=args.skin_quality)
            options = _with_offset(options, frame / motion.fps)
            img = next(iter(render_frames(SceneFrames(scene, options), [0], renderer)))
            from PIL import Image

            from ..atomic import atomic_path
            with atomic_path(out) as tmp:
                Image.fromarray(img).save(tmp, format="PNG")
        else:
            motion = inputs.selected()
            start = inputs.frames.start or 0
            times = video_times(motion.n_frames / motion.fps, args.fps)
            scene = build_scene(inputs.skeleton, motion, layers=options.layers,
                                times_s=times, title=title, bone_meshes=bone_meshes,
                                skin_quality=args.skin_quality)
            options = _with_offset(options, start / motion.fps)
            from ..render.video import render_video
            render_video(scene, out, args.fps, options, quiet=args.quiet, renderer=renderer)
    finally:
        renderer.close()
    wrote(out)
    return 0


def _with_offset(options, offset_s: float):
    from dataclasses import replace
    return replace(options, time_offset_s=float(offset_s))
