"""Entry point of the ``musclemotion`` command.

Each sub-command lives in its own module ``musclemotion.cli.<name>`` with two functions:
``register(subparsers)`` adds its parser (and sets ``func`` to its runner via
``set_defaults``), and the runner takes the parsed ``argparse.Namespace`` and returns an
exit status.  Bad input surfaces as :class:`~musclemotion.errors.MusclemotionError` and is
printed here as one line, ``FILE:LINE: message``, with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from ..errors import MusclemotionError

#: sub-command modules, in the order ``--help`` lists them
COMMAND_MODULES = ("info", "convert", "render", "view", "muscles", "plot", "skin",
                   "fetch", "batch", "demo")
#: sub-commands run with one OpenBLAS thread unless OPENBLAS_NUM_THREADS is set
_ONE_BLAS_THREAD = ("info", "convert")


class OneLineErrorParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr (``musclemotion
    COMMAND: message (see --help)``) with exit status 2, like every other bad input."""

    def error(self, message: str) -> NoReturn:  # noqa: D102
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser(only: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered (or only those in ``only``:
    :func:`main` registers just the one being run, so that start-up imports nothing the
    other sub-commands need)."""
    parser = OneLineErrorParser(
        prog="musclemotion",
        description="Layered anatomical animation (skeleton, bones, muscles) from ASF/AMC.")
    from .. import __version__
    parser.add_argument("--version", action="version", version=f"musclemotion {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES if only is None else only:
        importlib.import_module(f"{__package__}.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok, 2 bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    # a known sub-command first: register only it (faster start-up); otherwise all, so
    # that --help and argparse's errors list every sub-command
    only = (argv[0],) if argv and argv[0] in COMMAND_MODULES else None
    if only is not None and only[0] in _ONE_BLAS_THREAD and "numpy" not in sys.modules:
        # these do no large matrix products: OpenBLAS's worker threads would only cost
        # start-up time (~0.07 s of `import numpy` here); the user's setting wins
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parser = build_parser(only)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage error (one line, see OneLineErrorParser) or --help
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return int(args.func(args) or 0)
    except MusclemotionError as exc:
        print(exc.one_line(), file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"{exc.filename}: no such file", file=sys.stderr)
        return 2
    except IsADirectoryError as exc:
        print(f"{exc.filename}: is a folder, not a file", file=sys.stderr)
        return 2
    except PermissionError as exc:
        print(f"{exc.filename}: permission denied", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader went away (e.g. `musclemotion info ... | head`): not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
