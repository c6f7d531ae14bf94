"""``musclemotion fetch ID... [--to DIR] [--base-url URL | --zip allasfamc.zip]``: CMU takes
by id into a local cache laid out like the site (``DIR/subjects/07/07_01.amc``).

``02_01`` fetches that take and its subject's skeleton (``02.asf``); ``07`` fetches the
skeleton and every take of subject 7.  Files already cached are not fetched again; every
file is parsed before it is kept and recorded with its sha256 and size in
``DIR/index.json``.  The cache is ``--to DIR``, else ``$MUSCLEMOTION_CACHE``, else
``musclemotion/cmu`` in the user's cache folder (``$XDG_CACHE_HOME`` or ``~/.cache``).
"""

from __future__ import annotations

import argparse
import sys

from .common import positive_type


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``fetch`` sub-command."""
    p = sub.add_parser("fetch", help="fetch CMU takes (or whole subjects) by id into a cache",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("ids", nargs="+", metavar="ID",
                   help="a take (02_01: the take and its subject's skeleton) or a subject "
                        "(07: the skeleton and every take)")
    p.add_argument("--to", metavar="DIR", default=None,
                   help="cache folder (default $MUSCLEMOTION_CACHE or the user cache)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--base-url", metavar="URL", default=None,
                     help="a mirror of the site (default http://mocap.cs.cmu.edu/)")
    src.add_argument("--zip", metavar="allasfamc.zip", default=None,
                     help="take the files from the all-in-one ASF/AMC archive instead")
    p.add_argument("--pause", type=float, default=0.5, metavar="S",
                   help="seconds between two requests to the site (default 0.5)")
    p.add_argument("--retries", type=int, default=4, metavar="N",
                   help="retries of a request after a transient error (default 4)")
    p.add_argument("--backoff", type=positive_type, default=1.0, metavar="S",
                   help="first retry's wait in seconds, doubled for each next (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Fetch the ids; print each file, a summary and the CMU acknowledgement."""
    from ..errors import MusclemotionError
    from ..fetch import CMU_ACKNOWLEDGEMENT, CMU_BASE_URL, HttpSource, ZipSource, fetch
    from ..fetch.ids import parse_id

    ids = [parse_id(t) for t in args.ids]           # bad ids fail before any request
    if args.pause < 0 or args.retries < 0:
        raise MusclemotionError("--pause and --retries must be >= 0")
    if args.zip is not None:
        source = ZipSource(args.zip)
    else:
        source = HttpSource(args.base_url or CMU_BASE_URL, pause_s=args.pause,
                            retries=args.retries, backoff_s=args.backoff)
    bar = None
    if not args.no_progress:
        try:
            from tqdm import tqdm
            bar = tqdm(unit="B", unit_scale=True, desc="fetch", leave=False, disable=None,
                       file=sys.stderr)
        except ImportError:
            bar = None

    def on_file(f) -> None:  # noqa: ANN001 (FetchedFile)
        line = f"{f.status} {f.path} ({f.size} bytes)"
        if bar is not None:
            bar.write(line, file=sys.stdout)
        else:
            print(line, flush=True)

    try:
        report = fetch(ids, root=args.to, source=source,
                       progress=None if bar is None else bar.update, on_file=on_file)
    finally:
        source.close()
        if bar is not None:
            bar.close()
    print(f"{len(report.takes)} takes, {len(report.files)} files in {report.root} "
          f"({report.count('fetched')} fetched, {report.count('cached')} already cached)")
    print(CMU_ACKNOWLEDGEMENT)
    return 0
