"""``musclemotion view``: serve the layered body, animated, in the browser (viser).

Prints the URL and serves until Ctrl-C.  Listens on 127.0.0.1 (this machine only) unless
``--host`` says otherwise; a port already in use is a one-line error (exit 2).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import add_input_args, add_scene_args, load_bone_meshes, load_inputs


def _port(text: str) -> int:
    t = text.strip()
    if not t.isdigit() or not 0 <= int(t) <= 65535:
        raise argparse.ArgumentTypeError(f"expected a TCP port 0..65535 (0 = any free "
                                         f"port), got {text!r}")
    return int(t)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``view`` sub-command."""
    p = sub.add_parser(
        "view", help="interactive viewer in the browser (timeline, layers, muscle plots)",
        description="Serve the layered body animated in the browser: timeline, layer "
                    "toggles, click a muscle for its length, strain and activation over "
                    "the take, camera presets.  Prints the URL; Ctrl-C stops.")
    add_input_args(p)  # SKELETON MOTION --fps --scale --skip-unknown-bones --frames
    add_scene_args(p, what="show at start (all can be switched on in the page)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only; "
                        "0.0.0.0 for every interface)")
    p.add_argument("--port", type=_port, default=8080,
                   help="TCP port (default 8080; 0 = any free port)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``musclemotion view``; returns the exit status (serves until interrupted)."""
    from ..view.server import check_port_free

    check_port_free(args.host, args.port)  # before the (slow) model building
    inputs = load_inputs(args)
    motion = inputs.selected()
    title = Path(inputs.motion_path or inputs.skeleton_path).stem

    from ..geometry.build import build_scene
    from ..geometry.scene import PART_LAYERS
    from ..view.model import muscle_curves
    from ..view.server import Viewer

    print(f"building {motion.n_frames} frames of {title} ...", file=sys.stderr, flush=True)
    # every part layer is built (each can be switched on in the page); the skin only when
    # --layers asks for it: it costs a deformation per frame and 0.5 MB a frame of memory
    layers = (*PART_LAYERS, "skin") if "skin" in args.layers else PART_LAYERS
    scene = build_scene(inputs.skeleton, motion, layers=layers, title=title,
                        bone_meshes=load_bone_meshes(args),
                        skin_quality=args.skin_quality)
    curves = muscle_curves(scene.muscle_states)
    viewer = Viewer(scene, curves=curves, host=args.host, port=args.port, title=title,
                    visible_layers=tuple(args.layers))
    print(f"musclemotion view: {title}, {scene.n_frames} frames, at {viewer.url} "
          "(Ctrl-C to stop)", flush=True)
    viewer.wait()
    return 0
