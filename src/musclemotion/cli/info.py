"""``musclemotion info SKELETON.asf [MOTION.amc] [--json] [--fps F] [--scale M]``.

Prints what the files hold: skeleton name, units, the scale to metres and the rule that
chose it, the rest-pose height, every bone with its dofs and length; for a motion the
frame count, frame numbers, fps, duration; and warnings (frame gaps and other reader
warnings, motion outside the ASF limits).  ``--json`` prints the same as one JSON object
(:func:`describe`).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from ..motion import Motion
from ..skeleton import Skeleton, rest_end_points, scale_to_metres
from .common import add_input_args, load_inputs


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``info`` sub-command."""
    p = sub.add_parser("info", help="describe a skeleton (and motion)",
                       description="Describe an ASF skeleton and, if given, an AMC motion: "
                       "units and scale to metres, bones and dofs, frames, fps, "
                       "duration, warnings.")
    add_input_args(p, motion="optional", frames=False)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def describe(skeleton: Skeleton, motion: Motion | None = None, *,
             skeleton_path: str | None = None, motion_path: str | None = None) -> dict:
    """Everything ``info`` reports, as JSON-ready data.

    Keys: ``skeleton`` (path, name, version, units {mass, length, angle},
    ``metres_per_unit``, ``scale_rule``, ``rest_height_m``, ``n_bones``, ``n_joints``,
    ``n_dofs``, ``bones``: [{name, parent, dof, length (ASF units), length_m}]),
    ``motion`` (``None`` or path, ``frames``, ``first_frame_number``,
    ``last_frame_number``, ``fps``, ``duration_s``, ``angle_unit``, ``n_channels``,
    ``fully_specified``), ``warnings`` (list of ``FILE:LINE: message`` strings).
    """
    from ..acclaim import check_limits

    k, rule = scale_to_metres(skeleton)
    ends = np.vstack([np.zeros((1, 3)), rest_end_points(skeleton)])
    height = float(np.ptp(ends[:, 1])) * k if len(ends) else 0.0
    names = skeleton.bone_names
    bones = [{"name": b.name,
              "parent": "root" if skeleton.parents[i] < 0 else names[skeleton.parents[i]],
              "dof": list(b.dof), "length": float(b.length),
              "length_m": float(b.length) * k}
             for i, b in enumerate(skeleton.bones)]
    info: dict = {
        "skeleton": {
            "path": skeleton_path or skeleton.source,
            "name": skeleton.name, "version": skeleton.version,
            "units": {"mass": float(skeleton.units.mass),
                      "length": float(skeleton.units.length),
                      "angle": skeleton.units.angle},
            "metres_per_unit": k, "scale_rule": rule, "rest_height_m": height,
            "n_bones": len(skeleton.bones), "n_joints": len(skeleton.bones) + 1,
            "n_dofs": int(sum(len(b.dof) for b in skeleton.bones)) + len(skeleton.root.order),
            "bones": bones,
        },
        "motion": None,
        "warnings": [],
    }
    if motion is not None:
        fn = motion.frame_numbers
        info["motion"] = {
            "path": motion_path or motion.source,
            "frames": motion.n_frames,
            "first_frame_number": int(fn[0]) if len(fn) else None,
            "last_frame_number": int(fn[-1]) if len(fn) else None,
            "fps": float(motion.fps), "duration_s": float(motion.duration_s),
            "angle_unit": motion.angle_unit, "n_channels": len(motion.channels),
            "fully_specified": motion.fully_specified,
        }
        warnings = [*motion.warnings, *check_limits(skeleton, motion)]
        info["warnings"] = [str(w) for w in warnings]
    return info


def format_text(info: dict) -> str:
    """The human-readable report of :func:`describe`'s data."""
    s = info["skeleton"]
    u = s["units"]
    lines = [
        f"skeleton   {s['path']}",
        f"  name     {s['name']} (ASF {s['version']})",
        f"  units    mass {u['mass']:g}, length {u['length']:g}, angle {u['angle']}",
        f"  scale    {s['metres_per_unit']:.6g} m per ASF unit ({s['scale_rule']}; "
        f"--scale to override)",
        f"  height   {s['rest_height_m']:.3f} m (rest pose, vertical extent of the joints)",
        f"  bones    {s['n_bones']} + root = {s['n_joints']} joints, {s['n_dofs']} channels",
    ]
    width = max((len(b["name"]) for b in s["bones"]), default=4)
    for b in s["bones"]:
        dof = " ".join(b["dof"]) or "-"
        lines.append(f"    {b['name']:<{width}}  {dof:<8}  {b['length_m']:7.3f} m  "
                     f"(parent {b['parent']})")
    m = info["motion"]
    if m is not None:
        lines += [
            f"motion     {m['path']}",
            f"  frames   {m['frames']} (numbers {m['first_frame_number']}.."
            f"{m['last_frame_number']}; select with --frames A:B, 0-based half-open)",
            f"  fps      {m['fps']:g} (--fps to change)",
            f"  duration {m['duration_s']:.3f} s",
            f"  channels {m['n_channels']}, angles in {m['angle_unit']}",
        ]
    w = info["warnings"]
    lines.append(f"warnings   {len(w)}" if w else "warnings   none")
    lines += [f"  {x}" for x in w]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run ``info``; returns 0 (bad input raises MusclemotionError -> exit 2)."""
    inputs = load_inputs(args)
    info = describe(inputs.skeleton, inputs.motion, skeleton_path=inputs.skeleton_path,
                    motion_path=inputs.motion_path)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(format_text(info))
    return 0
