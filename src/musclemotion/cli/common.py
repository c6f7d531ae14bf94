"""Pieces every sub-command shares: the input arguments, frame selection, outputs.

Frame selection is the same everywhere: ``--frames A:B`` picks mocap frames by 0-based
index, half-open like a Python slice (``10:20`` = the 11th to the 20th frame; either end
may be left out: ``:100``, ``50:``), and ``--frame N`` is a 0-based index too.  Frame
*numbers* written in the AMC file are never used for selection.

Typical use in a sub-command::

    def register(sub):
        p = sub.add_parser("mycmd", help="...")
        add_input_args(p)              # SKELETON MOTION --fps --scale --frames
        add_output_arg(p)              # -o OUT
        p.set_defaults(func=run)

    def run(args):
        inputs = load_inputs(args)     # MusclemotionError on bad input -> exit 2
        motion = inputs.selected()     # --frames applied (never empty)
        prepare_output(args.output, *inputs.paths)
        ...
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass, replace
from pathlib import Path

from ..errors import MusclemotionError
from ..motion import Motion
from ..skeleton import Skeleton


def parse_frames(text: str) -> slice:
    """``"A:B"`` (0-based, half-open; either end may be empty) -> ``slice(A, B)``.

    Ends must be whole numbers >= 0 (no negative indices, no step).  Raises
    ``ValueError`` with the reason otherwise.
    """
    s = text.strip()
    if s.count(":") != 1:
        raise ValueError(f"--frames takes A:B (0-based, half-open, e.g. 0:120 or 240:), "
                         f"got {text!r}")
    a_txt, b_txt = (p.strip() for p in s.split(":"))
    ends: list[int | None] = []
    for t in (a_txt, b_txt):
        if t == "":
            ends.append(None)
            continue
        if not t.isdigit():
            raise ValueError(f"--frames ends must be whole numbers >= 0, got {text!r}")
        ends.append(int(t))
    a, b = ends
    if a is not None and b is not None and b <= a:
        raise ValueError(f"--frames {text}: the end must be after the start (half-open A:B)")
    return slice(a, b)


def parse_frame(text: str) -> int:
    """``"N"`` -> ``N`` (a 0-based frame index, >= 0); ``ValueError`` otherwise."""
    t = text.strip()
    if not t.isdigit():
        raise ValueError(f"--frame takes a 0-based frame index (a whole number >= 0), "
                         f"got {text!r}")
    return int(t)


def _argtype(fn, what: str):
    def conv(text: str):
        try:
            return fn(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    conv.__name__ = what
    return conv


def _opacity(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"expected an opacity in (0, 1], got {text!r}") from None
    if not (math.isfinite(v) and 0.0 < v <= 1.0):
        raise ValueError(f"expected an opacity in (0, 1], got {text!r}")
    return v


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"expected a positive number, got {text!r}")
    return v


frames_type = _argtype(parse_frames, "frames")
frame_type = _argtype(parse_frame, "frame")
positive_type = _argtype(_positive, "positive number")
opacity_type = _argtype(_opacity, "opacity")


def add_input_args(parser: argparse.ArgumentParser, *, motion: str = "required",
                   frames: bool = True) -> None:
    """Add ``SKELETON`` (ASF), ``MOTION`` (AMC; ``motion`` = ``"required"``,
    ``"optional"`` or ``"none"``), ``--fps``, ``--scale`` and (if ``frames``) ``--frames``."""
    parser.add_argument("skeleton", metavar="SKELETON.asf", help="Acclaim skeleton file")
    if motion == "required":
        parser.add_argument("motion", metavar="MOTION.amc", help="Acclaim motion file")
    elif motion == "optional":
        parser.add_argument("motion", metavar="MOTION.amc", nargs="?", default=None,
                            help="Acclaim motion file (optional)")
    parser.add_argument("--fps", type=positive_type, default=None,
                        help="frames per second of the motion (default 120, as CMU)")
    parser.add_argument("--scale", type=positive_type, default=None, metavar="M_PER_UNIT",
                        help="metres per ASF length unit (default: from :units, see README)")
    parser.add_argument("--skip-unknown-bones", action="store_true",
                        help="skip AMC lines of bones the skeleton lacks (with a warning)")
    parser.add_argument("--allow-nan", action="store_true",
                        help="let NaN values in the AMC through (rejected by default); "
                             "the frames they touch get NaN positions")
    if frames:
        parser.add_argument("--frames", type=frames_type, default=None, metavar="A:B",
                            help="0-based, half-open frame range, e.g. 0:120 or 240:")


def parse_layers(text: str) -> tuple[str, ...]:
    """``"bones,muscles"`` -> ``("bones", "muscles")``; each must be one of the scene's
    layers (``skeleton, bones, muscles, tendons, skin``)."""
    from ..geometry.scene import LAYERS

    names = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [n for n in names if n not in LAYERS]
    if bad or not names:
        raise ValueError(f"unknown layer in {text!r}: --layers takes a comma-separated "
                         f"list of {', '.join(LAYERS)}")
    return names


def parse_bone_mesh(text: str) -> tuple[str, str]:
    """``"humerus=my_humerus.obj"`` -> ``("humerus", "my_humerus.obj")``."""
    bone, sep, path = text.partition("=")
    if not sep or not bone.strip() or not path.strip():
        raise ValueError(f"expected BONE=FILE.obj, got {text!r}")
    return bone.strip(), path.strip()


def add_scene_args(parser: argparse.ArgumentParser, *, what: str = "draw") -> None:
    """Add ``--layers LIST`` (default: bones, muscles, tendons; the stick ``skeleton`` when
    asked) and ``--bone-mesh BONE=FILE.obj`` (repeatable) for commands that build the
    layered body."""
    from ..geometry.scene import DEFAULT_LAYERS, LAYERS

    parser.add_argument("--layers", type=_argtype(parse_layers, "layer list"),
                        default=DEFAULT_LAYERS, metavar="LIST",
                        help=f"comma-separated layers to {what}, of {','.join(LAYERS)} "
                             f"(default {','.join(DEFAULT_LAYERS)})")
    parser.add_argument("--bone-mesh", type=_argtype(parse_bone_mesh, "BONE=FILE.obj"),
                        action="append", default=[], metavar="BONE=FILE.obj",
                        help="use an OBJ mesh for an anatomical bone (thorax, clavicle, "
                             "scapula, humerus, ulna, radius): the right bone at model "
                             "size in its anatomical frame, metres; sized and mirrored "
                             "per side (repeatable)")
    parser.add_argument("--skin-quality", choices=("fast", "high"), default="fast",
                        help="the skin layer: linear blend skinning and the muscle bulge "
                             "(fast, default), or with the joint and contact correction "
                             "too (high, slower)")


def load_bone_meshes(args: argparse.Namespace) -> dict[str, object]:
    """The ``--bone-mesh`` files read as meshes, by bone name (errors name the file)."""
    from ..geometry.obj import load_obj

    return {bone: load_obj(path) for bone, path in getattr(args, "bone_mesh", None) or ()}


def add_frame_arg(parser: argparse.ArgumentParser, *, default: int | None = None) -> None:
    """Add ``--frame N`` (a 0-based frame index)."""
    parser.add_argument("--frame", type=frame_type, default=default, metavar="N",
                        help="0-based frame index")


def add_output_arg(parser: argparse.ArgumentParser, *, required: bool = True,
                   help: str = "output file") -> None:
    """Add ``-o/--output OUT``."""
    parser.add_argument("-o", "--output", required=required, metavar="OUT", help=help)


@dataclass(frozen=True)
class Inputs:
    """What :func:`load_inputs` read: the skeleton (``--scale`` applied), the whole motion
    (``--fps`` applied; ``None`` when no motion was given) and the ``--frames`` slice."""

    skeleton: Skeleton
    motion: Motion | None
    frames: slice
    skeleton_path: str
    motion_path: str | None

    @property
    def paths(self) -> tuple[str, ...]:
        """The input file paths (for :func:`prepare_output`)."""
        return tuple(p for p in (self.skeleton_path, self.motion_path) if p)

    def selected(self) -> Motion:
        """The motion restricted to ``--frames``; :class:`MusclemotionError` if that
        selects no frame."""
        if self.motion is None:
            raise MusclemotionError("this command needs a motion file", file=self.skeleton_path)
        return select_frames(self.motion, self.frames)

    def frame_index(self, frame: int) -> int:
        """Check a 0-based ``--frame`` against the motion; returns it."""
        if self.motion is None:
            raise MusclemotionError("this command needs a motion file", file=self.skeleton_path)
        return check_frame(self.motion, frame)


def select_frames(motion: Motion, frames: slice | None) -> Motion:
    """``motion`` restricted to ``frames`` (0-based half-open slice; ``None`` = all).

    Raises :class:`MusclemotionError` (naming the motion file) if no frame is selected.
    """
    if frames is None or (frames.start is None and frames.stop is None):
        return motion
    idx = range(motion.n_frames)[frames]
    if len(idx) == 0:
        a = "" if frames.start is None else frames.start
        b = "" if frames.stop is None else frames.stop
        raise MusclemotionError(f"--frames {a}:{b} selects no frames (the motion has "
                                f"{motion.n_frames}, indices 0..{motion.n_frames - 1})",
                                file=motion.source)
    return motion.select(frames)


def check_frame(motion: Motion, frame: int) -> int:
    """Raise :class:`MusclemotionError` unless ``0 <= frame < motion.n_frames``."""
    if not 0 <= frame < motion.n_frames:
        raise MusclemotionError(f"--frame {frame} is outside the motion (0-based indices "
                                f"0..{motion.n_frames - 1})", file=motion.source)
    return frame


def load_inputs(args: argparse.Namespace) -> Inputs:
    """Read ``args.skeleton`` and ``args.motion`` (if any) with ``--scale``, ``--fps``,
    ``--skip-unknown-bones``; keep ``--frames`` for :meth:`Inputs.selected`."""
    from ..acclaim import read_amc, read_asf

    sk_path = os.fspath(args.skeleton)
    skeleton = read_asf(sk_path)
    scale = getattr(args, "scale", None)
    if scale is not None:
        skeleton = replace(skeleton, metres_per_unit=float(scale))
    motion = None
    mo_path = getattr(args, "motion", None)
    if mo_path is not None:
        mo_path = os.fspath(mo_path)
        fps = getattr(args, "fps", None)
        motion = read_amc(mo_path, skeleton,
                          skip_unknown_bones=bool(getattr(args, "skip_unknown_bones", False)),
                          allow_nan=bool(getattr(args, "allow_nan", False)),
                          fps=120.0 if fps is None else float(fps))
    frames = getattr(args, "frames", None) or slice(None)
    return Inputs(skeleton, motion, frames, sk_path, mo_path)


def prepare_output(output: str | os.PathLike[str], *inputs: str | os.PathLike[str]) -> Path:
    """Check an output path before any work: not one of ``inputs``, not a folder, and in a
    folder that exists.  Returns it as a :class:`Path`."""
    from ..atomic import check_not_input

    out = Path(output)
    check_not_input(out, *inputs)
    if out.is_dir():
        raise MusclemotionError("output is a folder, not a file", file=out)
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise MusclemotionError(f"output folder {folder} does not exist", file=out)
    return out


def wrote(path: str | os.PathLike[str]) -> None:
    """Tell the user a file was written: ``wrote PATH (SIZE)`` on stdout."""
    p = Path(path)
    size = p.stat().st_size if p.exists() else 0
    print(f"wrote {p} ({_size(size)})", file=sys.stdout, flush=True)


def _size(n: int) -> str:
    for unit in ("bytes", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n} bytes"  # pragma: no cover
