"""``musclemotion convert SKELETON.asf MOTION.amc -o OUT [--units m|asf] [--frames A:B]
[--fps F] [--scale M]``.

The output kind follows OUT's suffix through :data:`WRITERS`:

* ``.bvh``  BVH (hierarchy with offsets, rotation channels, root translation).
* ``.npz``  joint positions: ``joint_names``, ``positions`` [F, J, 3], ``rotations``
  [F, J, 3, 3], ``frame_numbers``, ``fps``, ``units``.
* ``.csv``  joint positions, one row per frame.
* ``.asf``  the skeleton (as read; ``--frames``/``--units`` do not apply).
* ``.amc``  the motion (the ``--frames`` selected), angles as in the input.
* ``.glb`` / ``.gltf``  glTF 2.0: skinned skeleton, bones, muscles, tendons, animated
  (metres; ``--layers`` chooses; see :mod:`musclemotion.export.gltf`).

``--units m`` (default) writes metres; ``asf`` keeps the file's length unit.

To add a format: write ``def _myformat(job: ConvertJob) -> None`` that writes
``job.output`` atomically, and add ``".ext": _myformat`` to :data:`WRITERS` (extra
options go into :func:`register`, and are read from ``job.args``).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..errors import MusclemotionError
from ..export.gltf import MAX_SKIN_MORPHS
from ..motion import Motion
from ..skeleton import Skeleton
from .common import (
    add_input_args,
    add_output_arg,
    add_scene_args,
    load_bone_meshes,
    load_inputs,
    prepare_output,
    wrote,
)


@dataclass(frozen=True)
class ConvertJob:
    """One conversion: the inputs (``--scale``/``--fps`` applied), the motion already
    cut to ``--frames``, the output path, ``units`` (``"m"`` or ``"asf"``) and the parsed
    arguments (for options a writer adds)."""

    skeleton: Skeleton
    motion: Motion
    output: Path
    units: str
    args: argparse.Namespace

    def poses(self):
        """Forward kinematics of the selected frames in ``units``."""
        from ..kinematics import forward_kinematics

        return forward_kinematics(self.skeleton, self.motion, units=self.units)


def _bvh(job: ConvertJob) -> None:
    from ..export.bvh import write_bvh

    write_bvh(job.skeleton, job.motion, job.output, units=job.units)


def _npz(job: ConvertJob) -> None:
    from ..export.positions import write_npz

    write_npz(job.poses(), job.output, units=job.units)


def _csv(job: ConvertJob) -> None:
    from ..export.positions import write_csv

    write_csv(job.poses(), job.output, units=job.units)


def _asf(job: ConvertJob) -> None:
    from ..acclaim import write_asf

    write_asf(job.skeleton, job.output)


def _amc(job: ConvertJob) -> None:
    from ..acclaim import write_amc

    write_amc(job.motion, job.skeleton, job.output)


def _gltf(job: ConvertJob) -> None:
    """glTF 2.0 (.glb binary, .gltf JSON with embedded buffer): skinned skeleton, bones,
    muscles and tendons animated, and the skin (skinned, with morph targets for its
    correction) when ``--layers`` has it (metres; ``--layers`` picks the layers)."""
    from ..export.gltf import write_gltf
    from ..geometry.build import build_scene

    if job.units != "m":
        raise MusclemotionError("glTF is always in metres: --units asf does not apply",
                                file=job.output)
    layers = tuple(job.args.layers)
    scene = build_scene(job.skeleton, job.motion, layers=layers,
                        bone_meshes=load_bone_meshes(job.args),
                        title=Path(job.args.motion).stem,
                        skin_quality=getattr(job.args, "skin_quality", "fast"))
    write_gltf(scene, job.output, layers=layers,
               skin_morphs=getattr(job.args, "skin_morphs", MAX_SKIN_MORPHS))


#: output suffix (lower-case) -> writer; other modules may add entries
WRITERS: dict[str, Callable[[ConvertJob], None]] = {
    ".bvh": _bvh,
    ".npz": _npz,
    ".csv": _csv,
    ".asf": _asf,
    ".amc": _amc,
    ".glb": _gltf,
    ".gltf": _gltf,
}


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``convert`` sub-command."""
    p = sub.add_parser(
        "convert", help="convert ASF/AMC to BVH, positions (.npz/.csv), ASF/AMC, ...",
        description="Convert a skeleton and motion; the output kind follows OUT's suffix "
                    "(" + ", ".join(sorted(WRITERS)) + ").")
    add_input_args(p)
    add_output_arg(p, help="output file; its suffix chooses the format")
    p.add_argument("--units", choices=("m", "asf"), default="m",
                   help="lengths in metres (default) or in the ASF file's unit")
    add_scene_args(p, what="export (glTF only)")
    p.add_argument("--skin-morphs", type=_morphs, default=MAX_SKIN_MORPHS, metavar="K",
                   help="glTF with the skin layer: at most K morph targets for the skin's "
                        f"correction (0..{MAX_SKIN_MORPHS}, default {MAX_SKIN_MORPHS}; 8 for "
                        "viewers that morph only the glTF minimum of 8 attributes; 0: plain "
                        "skinning)")
    p.set_defaults(func=run)


def _morphs(text: str) -> int:
    if not text.strip().isdigit() or not 0 <= int(text) <= MAX_SKIN_MORPHS:
        raise argparse.ArgumentTypeError(f"expected 0..{MAX_SKIN_MORPHS} morph targets, "
                                         f"got {text!r}")
    return int(text)


def writer_for(output: str | Path) -> Callable[[ConvertJob], None]:
    """The writer for ``output``'s suffix; :class:`MusclemotionError` if none."""
    suffix = Path(output).suffix.lower()
    if suffix not in WRITERS:
        known = ", ".join(sorted(WRITERS))
        raise MusclemotionError(f"unknown output kind {suffix or '(no suffix)'!r} "
                                f"(known: {known})", file=output)
    return WRITERS[suffix]


def run(args: argparse.Namespace) -> int:
    """Run ``convert``; returns 0 (bad input raises MusclemotionError -> exit 2)."""
    writer = writer_for(args.output)
    out = prepare_output(args.output, args.skeleton, args.motion)
    inputs = load_inputs(args)
    motion = inputs.selected()
    try:
        writer(ConvertJob(inputs.skeleton, motion, out, args.units, args))
    except ImportError as exc:
        raise MusclemotionError(
            f"writing {out.suffix} needs the Python package {exc.name or exc}, which is not "
            f"installed (pip install -e '.[all]')", file=out) from None
    wrote(out)
    return 0
