"""A whole database into one dataset, one Dask task per take.

:func:`run_batch` starts a ``LocalCluster`` (worker processes with one thread each, no
dashboard unless asked) or connects to a running scheduler, submits
:func:`~.take.process_take` once per take under a key holding the run's id, gathers the
rows as takes finish (a progress bar over takes), and writes ``DATASET/takes.parquet``
and ``DATASET/manifest.json``.  A worker that dies in the middle of a take is replaced
and the take run again (Dask retries a task whose worker died, up to
``distributed.scheduler.allowed-failures`` times); a take that still cannot finish is a
failed row, and the other takes go on.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..atomic import atomic_open, atomic_path
from ..errors import MusclemotionError
from .inputs import TakeInput
from .take import KINDS, BatchOptions, process_take

MANIFEST_VERSION = 1
#: the user's own setting, if any, of what Dask sets for its workers (see start_client)
_USER_MALLOC_TRIM = os.environ.get("MALLOC_TRIM_THRESHOLD_")
TAKES_COLUMNS = ("subject", "take", "asf", "amc", "asf_sha256", "amc_sha256", "frames",
                 "fps", "duration_s", "status", "error", "seconds", "skipped", "options")


@dataclass
class BatchResult:
    """The rows of this run's takes (as :func:`~.take.process_take` returns them), the
    run's id and its wall time in seconds."""

    rows: list[dict[str, object]]
    run_id: str
    seconds: float

    def count(self, what: str) -> int:
        """``"ok"`` (computed now), ``"skipped"`` (already done) or ``"failed"`` takes."""
        if what == "skipped":
            return sum(bool(r["skipped"]) for r in self.rows)
        if what == "ok":
            return sum(r["status"] == "ok" and not r["skipped"] for r in self.rows)
        return sum(r["status"] == what for r in self.rows)

    def summary(self) -> str:
        """``N takes: A ok, B failed, C skipped (already done) in S s``."""
        return (f"{len(self.rows)} takes: {self.count('ok')} ok, {self.count('failed')} "
                f"failed, {self.count('skipped')} skipped (already done) in "
                f"{self.seconds:.1f} s")


def _duplicates(takes: Sequence[TakeInput]) -> list[TakeInput]:
    """Takes whose (subject, take) repeats an earlier one's are failed takes."""
    first: dict[tuple[str, str], str] = {}
    out = []
    for t in takes:
        key = (str(t.subject), t.take)
        if key in first and t.error is None:
            t = TakeInput(t.subject, t.take, t.amc, t.asf,
                          f"take {t.take} of subject {t.subject} is already {first[key]}")
        first.setdefault(key, t.amc)
        out.append(t)
    return out


def start_client(workers: int | None = None, scheduler: str | None = None,
                 dashboard: bool = False):  # noqa: ANN201 (distributed.Client)
    """A Dask client: on ``scheduler`` (``tcp://HOST:8786``) if given, else on a new
    ``LocalCluster`` of ``workers`` processes (default: the CPUs this process may use)
    with one thread each; the dashboard only when ``dashboard``."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise MusclemotionError("batch needs Dask distributed (pip install "
                                "'musclemotion[batch]')") from None
    if scheduler is not None:
        try:
            return Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise MusclemotionError(f"cannot reach the Dask scheduler at {scheduler} "
                                    f"({exc})") from None
    n = workers or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                    else os.cpu_count() or 1)
    import logging

    import dask

    # Dask starts workers with glibc's MALLOC_TRIM_THRESHOLD_=65536, which keeps malloc
    # mapping and unmapping every large array afresh: ~1.7x the CPU per take here
    # (benchmarks/bench_batch.py); unset unless the user's environment sets it
    # (Dask also leaves it in this process's environment: undone here too, unless it
    # was there when this module was imported)
    spawn_env = {}
    if _USER_MALLOC_TRIM is None:
        os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)
        spawn_env = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}
    # without the dashboard the scheduler still serves a few HTTP routes (health,
    # metrics): on a free port, not on the dashboard's 8787
    with dask.config.set(spawn_env):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":8787" if dashboard else ":0",
                               scheduler_kwargs={"dashboard": dashboard},
                               silence_logs=logging.ERROR)
    return Client(cluster)


def run_batch(takes: Sequence[TakeInput], dataset: str | os.PathLike[str],
              options: BatchOptions = BatchOptions(), *, client=None,  # noqa: ANN001, B008
              workers: int | None = None, scheduler: str | None = None,
              dashboard: bool = False, progress: bool = True,
              task: Callable[..., dict[str, object]] = process_take) -> BatchResult:
    """Run ``takes`` into ``dataset`` (a folder, made if missing) on Dask: ``client`` if
    given, else :func:`start_client` (``workers``, ``scheduler``, ``dashboard``; closed at
    the end).  ``task`` is the function run per take (:func:`~.take.process_take`; tests
    give a wrapper).  Writes ``takes.parquet`` (this run's rows, and earlier runs' rows of
    takes not in this one) and ``manifest.json``."""
    t0 = time.perf_counter()
    root = Path(dataset).absolute()
    if root.exists() and not root.is_dir():
        raise MusclemotionError("the dataset must be a folder", file=root)
    bad = [k for k in options.what if k not in KINDS]
    if bad or not options.what:
        raise MusclemotionError(f"--what takes a comma-separated list of {', '.join(KINDS)}")
    root.mkdir(parents=True, exist_ok=True)
    run_id = time.strftime("%Y%m%dT%H%M%S") + "-" + uuid.uuid4().hex[:8]
    tmp_dir = root.parent / f".{root.name}.tmp" / run_id   # outside the dataset
    takes = _duplicates(takes)
    own = client is None
    if own:
        client = start_client(workers, scheduler, dashboard)
    rows: list[dict[str, object] | None] = [None] * len(takes)
    try:
        from distributed import as_completed

        futures = {}
        # the longest takes first, so that the last ones to finish are short ones
        for i in sorted(range(len(takes)), key=lambda i: -_size(takes[i].amc)):
            t = takes[i]
            key = f"musclemotion-take-{run_id}-{i}-{t.subject}-{t.take}"
            futures[client.submit(task, t, options, str(root), str(tmp_dir), key=key,
                                  pure=False)] = i
        bar = _bar(len(takes), progress)
        try:
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    rows[i] = fut.result()
                except Exception as exc:  # noqa: BLE001 (a worker died too often, ...)
                    from .take import _row

                    why = f"{type(exc).__name__}: {exc}".splitlines()[0]
                    rows[i] = _row(takes[i], error=f"{takes[i].amc}: the task failed "
                                                   f"({why})",
                                   options=json.dumps(options.as_dict(), sort_keys=True))
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
    finally:
        if own:
            cluster = getattr(client, "cluster", None)
            client.close()
            if cluster is not None:
                cluster.close()
        shutil.rmtree(tmp_dir, ignore_errors=True)
        with contextlib.suppress(OSError):
            tmp_dir.parent.rmdir()
    done = [r for r in rows if r is not None]
    _write_takes(root, done)
    _write_manifest(root, options, run_id)
    return BatchResult(done, run_id, time.perf_counter() - t0)


def _size(path: str) -> int:
    try:
        return os.stat(path).st_size
    except OSError:
        return 0


def _bar(total: int, progress: bool):  # noqa: ANN202
    if not progress:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    import sys

    return tqdm(total=total, unit="take", desc="batch", disable=None, file=sys.stderr)


def _write_takes(root: Path, rows: list[dict[str, object]]) -> None:
    """``takes.parquet``: this run's rows, then earlier rows of takes not run now."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = root / "takes.parquet"
    now = {(str(r["subject"]), r["take"]) for r in rows}
    old: list[dict[str, object]] = []
    if path.exists():
        with contextlib.suppress(OSError, pa.ArrowInvalid):
            old = [r for r in pq.read_table(path).to_pylist()
                   if (str(r["subject"]), r["take"]) not in now]
    all_rows = rows + old
    subjects = [r["subject"] for r in all_rows]
    numeric = all(isinstance(s, int) or (isinstance(s, str) and s.isdigit())
                  for s in subjects)
    types = {"subject": pa.int64() if numeric else pa.string(), "frames": pa.int64(),
             "fps": pa.float64(), "duration_s": pa.float64(), "seconds": pa.float64(),
             "skipped": pa.bool_()}
    cols = {}
    for c in TAKES_COLUMNS:
        vals = [r.get(c) for r in all_rows]
        if c == "subject":
            vals = [int(v) if numeric else str(v) for v in vals]
        cols[c] = pa.array(vals, type=types.get(c, pa.string()))
    with atomic_path(path) as tmp:
        pq.write_table(pa.table(cols), tmp)


def _write_manifest(root: Path, options: BatchOptions, run_id: str) -> None:
    """``manifest.json``: version, the options, the run and the tables' schema."""
    from ..export.positions import JOINT_COLUMNS
    from ..muscles.states import TABLE_COLUMNS

    manifest = {
        "version": MANIFEST_VERSION,
        "run_id": run_id,
        "options": options.as_dict(),
        "partitioning": "hive: KIND/subject=S/TAKE.parquet (S not zero-padded)",
        "schema": {
            "muscles": ["subject", "take", *TABLE_COLUMNS],
            "joints": ["subject", "take", *JOINT_COLUMNS],
            "takes": list(TAKES_COLUMNS),
        },
    }
    with atomic_open(root / "manifest.json", "w", encoding="utf-8") as fh:
        json.dump(manifest, fh, indent=1)
        fh.write("\n")
