"""``musclemotion muscles SKELETON.asf MOTION.amc -o OUT.csv|OUT.parquet [--frames A:B]
[--region arms|legs|trunk ...] [--activation MUSCLE=VALUE ...]``: the muscle table, one row
per frame x side x muscle x segment (columns in :mod:`musclemotion.export.tables`)."""

from __future__ import annotations

import argparse

from ..muscles.states import MUSCLE_NAMES
from ..muscles.table import REGIONS
from .common import add_input_args, add_output_arg, load_inputs, prepare_output, wrote


def add_activation_arg(parser: argparse.ArgumentParser) -> None:
    """Add ``--activation MUSCLE=VALUE`` (repeatable; ``left:``/``right:`` prefix for one
    side)."""
    parser.add_argument("--activation", action="append", default=[], metavar="MUSCLE=VALUE",
                        help="fix a muscle's activation (0..1) instead of estimating it from "
                             "the motion, e.g. biceps_long=0.8 or left:deltoid=0.3; "
                             f"muscles: {', '.join(MUSCLE_NAMES)}")


def add_region_arg(parser: argparse.ArgumentParser) -> None:
    """Add ``--region REGION ...`` (``arms``, ``legs``, ``trunk``; commas or spaces)."""
    parser.add_argument("--region", nargs="+", default=[], metavar="REGION",
                        help="only the muscles of these body regions (default all): "
                             f"{', '.join(REGIONS)}")


def region_table(args: argparse.Namespace):  # noqa: ANN201 (MuscleTable)
    """The package's muscle table, restricted to ``--region`` when given (an error if the
    regions hold no muscle of the table)."""
    from ..errors import MusclemotionError
    from ..muscles import load_muscle_table

    table = load_muscle_table()
    regions = [r for v in getattr(args, "region", []) for r in v.replace(",", " ").split()]
    if not regions:
        return table
    names = table.in_regions(regions)
    if not names:
        present = sorted({m.region for m in table.muscles})
        raise MusclemotionError(f"--region {' '.join(regions)}: the muscle table has no "
                                f"muscle there (regions present: {', '.join(present)})")
    return table.only(names)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``muscles`` sub-command."""
    p = sub.add_parser("muscles", help="muscle lengths, shapes and activation as a table",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_input_args(p)
    add_output_arg(p, help="output table, .csv or .parquet")
    add_region_arg(p)
    add_activation_arg(p)
    p.set_defaults(func=run)


def activation_overrides(args: argparse.Namespace) -> dict[str, float]:
    """The ``--activation`` options, checked."""
    from ..muscles import load_muscle_table
    from ..muscles.activation import parse_activation_options

    return parse_activation_options(args.activation, load_muscle_table().names)


def states_for(inputs, overrides: dict[str, float], table=None):  # noqa: ANN001
    """Muscle states of ``inputs`` (a ``cli.common.Inputs``; ``--frames`` applied; times
    from the take's start) for the muscles of ``table`` (default: the package's)."""
    from ..muscles import muscle_states

    inputs.selected()                                  # fails early on an empty --frames
    if table is not None:                              # overrides of muscles left out
        overrides = {k: v for k, v in overrides.items()
                     if k.split(":", 1)[-1] in table.names}
    return muscle_states(inputs.skeleton, inputs.motion, frames=inputs.frames,
                         activation=overrides, table=table)


def run(args: argparse.Namespace) -> int:
    """Write the muscle table."""
    from ..export.tables import check_table_suffix, write_muscle_table

    check_table_suffix(args.output)
    overrides = activation_overrides(args)
    table = region_table(args)
    inputs = load_inputs(args)
    out = prepare_output(args.output, *inputs.paths)
    states = states_for(inputs, overrides, table)
    write_muscle_table(states, out)
    wrote(out)
    return 0
