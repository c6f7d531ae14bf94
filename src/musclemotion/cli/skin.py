"""``musclemotion skin SKELETON.asf MOTION.amc -o OUT.obj|OUT.ply|OUT.npz [--frame N |
--frames A:B] [--skin-quality fast|high]``: the posed skin (metres, Y up).

OBJ and PLY hold one frame (``--frame N``, 0-based, default 0); NPZ holds every selected
frame (``--frames A:B``, default all): ``vertices_m``, ``lbs_vertices_m``, ``normals``
``[F, V, 3]``, ``correction_mm [F, V]`` (the muscle-driven and joint correction along the
normal), ``faces``, ``frame_numbers``, ``times_s``.  Muscle activation is estimated over
the whole selected take, as every other command does."""

from __future__ import annotations

import argparse

from .common import (
    add_frame_arg,
    add_input_args,
    add_output_arg,
    load_inputs,
    prepare_output,
    wrote,
)
from .muscles import activation_overrides, add_activation_arg


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``skin`` sub-command."""
    p = sub.add_parser("skin", help="the posed skin as OBJ, PLY or NPZ",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_input_args(p)
    add_frame_arg(p)
    add_output_arg(p, help="output mesh, .obj or .ply (one frame) or .npz (frames)")
    p.add_argument("--skin-quality", choices=("fast", "high"), default="fast",
                   help="fast: LBS + muscle bulge; high: also the joint and contact "
                        "correction (slower)")
    add_activation_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write the posed skin."""
    import numpy as np

    from ..errors import MusclemotionError
    from ..geometry.build import layered_muscle_states
    from ..kinematics import forward_kinematics
    from ..skin import bind_skin, deform_skin
    from ..skin.io import check_skin_suffix, write_skin_npz, write_skin_obj, write_skin_ply

    suffix = check_skin_suffix(args.output)
    if args.frame is not None and args.frames is not None:
        raise MusclemotionError("give --frame N or --frames A:B, not both")
    overrides = activation_overrides(args)
    inputs = load_inputs(args)
    out = prepare_output(args.output, *inputs.paths)
    motion = inputs.selected()
    if suffix in (".obj", ".ply"):
        if args.frames is not None and motion.n_frames != 1:
            raise MusclemotionError(f"{suffix} holds one frame but --frames selects "
                                    f"{motion.n_frames}; use --frame N or an .npz output",
                                    file=str(out))
        keep = np.array([inputs.frame_index(args.frame or 0) if args.frames is None else 0])
    else:
        keep = np.arange(motion.n_frames)
    poses = forward_kinematics(inputs.skeleton, motion, units="m")
    binding = bind_skin(inputs.skeleton)
    states = layered_muscle_states(inputs.skeleton, poses, poses.times_s,
                                   activation=overrides)
    frames = deform_skin(binding, poses.select(keep), states=states.select(keep),
                         quality=args.skin_quality)
    if suffix == ".npz":
        write_skin_npz(out, frames, poses.frame_numbers[keep], poses.times_s[keep])
    elif suffix == ".obj":
        write_skin_obj(out, frames.vertices_m[0], frames.normals[0], frames.faces)
    else:
        write_skin_ply(out, frames.vertices_m[0], frames.normals[0], frames.faces)
    wrote(out)
    return 0
