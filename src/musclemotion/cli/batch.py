"""``musclemotion batch INPUT... -o DATASET/ [--what muscles,joints] [--frames A:B]
[--fps F] [--workers N | --scheduler tcp://HOST:8786]``: many takes into one
hive-partitioned Parquet dataset, one Dask task per take.

INPUT: folders (searched recursively; an AMC pairs with its subject's ``SS.asf`` in the
CMU layout, else with the only ASF beside it), ``.amc`` files, or list files (one
``MOTION.amc`` or ``SKELETON.asf MOTION.amc`` a line).  Writes
``DATASET/muscles/subject=7/07_01.parquet`` (the ``muscles`` table plus ``take``),
``DATASET/joints/subject=7/07_01.parquet`` (positions per joint and frame, metres),
``DATASET/takes.parquet`` (one row per take, ok or failed with its error) and
``DATASET/manifest.json``.  A second run skips takes already done with the same input
sha256 and options.  Exit 0 when no take failed, 1 when some did (see takes.parquet),
2 on bad arguments.
"""

from __future__ import annotations

import argparse

from .common import frames_type, positive_type


def _what(text: str) -> tuple[str, ...]:
    from ..batch import KINDS

    names = tuple(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))
    if not names or any(n not in KINDS for n in names):
        raise argparse.ArgumentTypeError(f"--what takes a comma-separated list of "
                                         f"{','.join(KINDS)}, got {text!r}")
    return names


def _workers(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"--workers takes a whole number >= 1, got {text!r}")
    return int(text)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``batch`` sub-command."""
    p = sub.add_parser("batch", help="many takes into one Parquet dataset (on Dask)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="folder, .amc file or list file")
    p.add_argument("-o", "--output", required=True, metavar="DATASET",
                   help="the dataset folder (made if missing)")
    p.add_argument("--what", type=_what, default=("muscles", "joints"), metavar="LIST",
                   help="tables to write: muscles,joints (default both)")
    p.add_argument("--frames", type=frames_type, default=None, metavar="A:B",
                   help="0-based, half-open frame range of every take, e.g. 0:120")
    p.add_argument("--fps", type=positive_type, default=None,
                   help="frames per second of the motions (default 120, as CMU)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_workers, default=None, metavar="N",
                       help="worker processes of the local cluster (default: the CPUs)")
    where.add_argument("--scheduler", metavar="tcp://HOST:8786", default=None,
                       help="run on this Dask cluster instead of a local one")
    p.add_argument("--dashboard", action="store_true",
                   help="serve the local cluster's Dask dashboard (on :8787)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the batch; print the summary line (and each failed take's error)."""
    import sys
    from pathlib import Path

    from ..atomic import check_not_input
    from ..batch import BatchOptions, collect_takes, run_batch
    from ..errors import MusclemotionError

    takes = collect_takes(args.inputs)
    if not takes:
        raise MusclemotionError(f"no .amc files in {' '.join(args.inputs)}")
    out = Path(args.output)
    for t in takes:
        check_not_input(out, t.amc, *(p for p in (t.asf,) if p))
    frames = None if args.frames is None else (args.frames.start, args.frames.stop)
    options = BatchOptions(what=args.what, frames=frames, fps=args.fps)
    result = run_batch(takes, out, options, workers=args.workers, scheduler=args.scheduler,
                       dashboard=args.dashboard, progress=not args.no_progress)
    for r in result.rows:
        if r["status"] == "failed":
            print(r["error"], file=sys.stderr)
    print(f"batch: {result.summary()} -> {out}")
    return 1 if result.count("failed") else 0
