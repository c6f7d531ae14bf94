"""``musclemotion plot SKELETON.asf MOTION.amc -o OUT.png [--muscles M ...]
[--region arms|legs|trunk ...] [--frames A:B] [--activation MUSCLE=VALUE ...]``: muscle
lengths, length change and activation over time (PNG, SVG or PDF by the suffix)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import MusclemotionError
from ..muscles.states import MUSCLE_NAMES
from .common import add_input_args, add_output_arg, load_inputs, prepare_output, wrote
from .muscles import (
    activation_overrides,
    add_activation_arg,
    add_region_arg,
    region_table,
    states_for,
)


def _muscle_list(values: list[str], known: tuple[str, ...], regions: list[str]) -> list[str]:
    """``--muscles`` checked against the muscles ``known`` (those of ``--region``)."""
    names = [n for v in values for n in v.replace(",", " ").split()]
    unknown = [n for n in names if n not in known]
    if unknown:
        where = f" in region {', '.join(regions)}" if regions else ""
        raise MusclemotionError(f"--muscles: unknown muscle(s) {', '.join(unknown)}{where}; "
                                f"choose from {', '.join(known)}")
    return names


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``plot`` sub-command."""
    p = sub.add_parser("plot", help="plot muscle lengths and activation over time",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_input_args(p)
    add_output_arg(p, help="output figure, .png, .svg or .pdf")
    p.add_argument("--muscles", nargs="+", default=[], metavar="MUSCLE",
                   help=f"muscles to show (default all, or all of --region): "
                        f"{', '.join(MUSCLE_NAMES)}")
    add_region_arg(p)
    add_activation_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Draw the plot."""
    from ..render.plot import check_plot_suffix, plot_muscles

    check_plot_suffix(args.output)
    table = region_table(args)
    muscles = _muscle_list(args.muscles, table.names, args.region)
    if muscles:                                 # compute only what is drawn
        table = table.only(muscles)
    overrides = activation_overrides(args)
    inputs = load_inputs(args)
    out = prepare_output(args.output, *inputs.paths)
    states = states_for(inputs, overrides, table)
    title = f"{Path(inputs.motion_path).name} on {Path(inputs.skeleton_path).name}"
    plot_muscles(states, out, muscles=muscles or None, title=title)
    wrote(out)
    return 0
