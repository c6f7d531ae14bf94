"""``musclemotion muscles SKELETON.asf MOTION.amc -o OUT.csv|OUT.parquet [--frames A:B]
[--activation MUSCLE=VALUE ...]``: the muscle table, one row per frame x side x muscle x
segment (columns in :mod:`musclemotion.export.tables`)."""

from __future__ import annotations

import argparse

from ..muscles.states import MUSCLE_NAMES
from .common import add_input_args, add_output_arg, load_inputs, prepare_output, wrote


def add_activation_arg(parser: argparse.ArgumentParser) -> None:
    """Add ``--activation MUSCLE=VALUE`` (repeatable; ``left:``/``right:`` prefix for one
    side)."""
    parser.add_argument("--activation", action="append", default=[], metavar="MUSCLE=VALUE",
                        help="fix a muscle's activation (0..1) instead of estimating it from "
                             "the motion, e.g. biceps_long=0.8 or left:deltoid=0.3; "
                             f"muscles: {', '.join(MUSCLE_NAMES)}")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``muscles`` sub-command."""
    p = sub.add_parser("muscles", help="muscle lengths, shapes and activation as a table",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_input_args(p)
    add_output_arg(p, help="output table, .csv or .parquet")
    add_activation_arg(p)
    p.set_defaults(func=run)


def activation_overrides(args: argparse.Namespace) -> dict[str, float]:
    """The ``--activation`` options, checked."""
    from ..muscles import load_muscle_table
    from ..muscles.activation import parse_activation_options

    return parse_activation_options(args.activation, load_muscle_table().names)


def states_for(inputs, overrides: dict[str, float]):  # noqa: ANN001 (cli.common.Inputs)
    """Muscle states of ``inputs`` (``--frames`` applied; times from the take's start)."""
    from ..muscles import muscle_states

    inputs.selected()                                  # fails early on an empty --frames
    return muscle_states(inputs.skeleton, inputs.motion, frames=inputs.frames,
                         activation=overrides)


def run(args: argparse.Namespace) -> int:
    """Write the muscle table."""
    from ..export.tables import check_table_suffix, write_muscle_table

    check_table_suffix(args.output)
    overrides = activation_overrides(args)
    inputs = load_inputs(args)
    out = prepare_output(args.output, *inputs.paths)
    states = states_for(inputs, overrides)
    write_muscle_table(states, out)
    wrote(out)
    return 0
