"""Benchmark: ``musclemotion batch`` over the whole shared ASF/AMC set on a Dask
LocalCluster with 1 and with 2 worker processes (one thread each), beside the same
takes run one after the other in this process (the baseline: the same
``process_take``, no Dask).

Prints, in wall-clock seconds (parallel work cannot be measured in one process's CPU
time): the cluster's start-up, each run (best of ``REPEAT``, a fresh dataset each time),
takes/s and frames/s, the per-take overhead of the 1-worker run against the in-process
baseline, the 2-worker speed-up over 1 worker (the issue's target: >= 1.7x on 2 cores),
and a second run that finds every take done.  The 1-minute load average before and after
is printed too: the machine may be shared, and other jobs take cores from the workers.

Run: ``python benchmarks/bench_batch.py``.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from common import shared_dir

REPEAT = 2
TARGET = 1.7


def main() -> int:
    """Run the benchmark and print the table."""
    from musclemotion.batch import collect_takes, process_take, run_batch, start_client
    from musclemotion.batch.take import BatchOptions

    data = shared_dir() / "data" / "asfamc"
    if not data.is_dir():
        print(f"shared data not found at {data}: nothing to measure")
        return 0
    takes = [t for t in collect_takes([data]) if t.error is None]
    opts = BatchOptions()
    work = Path(tempfile.mkdtemp(prefix="bench_batch."))
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    try:
        # the baseline: every take in this process, one after the other (imports warmed)
        process_take(takes[0], opts, str(work / "warm"), str(work / "tmp"))
        t0, c0 = time.perf_counter(), time.process_time()
        rows = [process_take(t, opts, str(work / "inproc"), str(work / "tmp")) for t in takes]
        inproc, inproc_cpu = time.perf_counter() - t0, time.process_time() - c0
        ok = [r for r in rows if r["status"] == "ok"]
        frames = sum(int(r["frames"]) for r in ok)
        failed = [r["error"] for r in rows if r["status"] != "ok"]
        print(f"{len(takes)} takes ({len(ok)} ok, {frames} frames) of {data}")
        for e in failed:
            print(f"  failed: {e}")
        res: dict[int, float] = {}
        cpu: dict[int, float] = {}
        for n in (1, 2):
            t0 = time.perf_counter()
            client = start_client(n)                 # as `musclemotion batch --workers n`
            client.wait_for_workers(n)
            # every worker imports the pipeline before the clock starts
            run_batch(takes[:n], work / f"warm{n}", opts, client=client, progress=False)
            start = time.perf_counter() - t0
            best, best_cpu = float("inf"), float("inf")
            for k in range(REPEAT):
                ds = work / f"ds{n}-{k}"
                c0 = client.run(time.process_time)
                t0 = time.perf_counter()
                r = run_batch(takes, ds, opts, client=client, progress=False)
                best = min(best, time.perf_counter() - t0)
                c1 = client.run(time.process_time)
                best_cpu = min(best_cpu, sum(c1[w] - c0[w] for w in c1 if w in c0))
                assert r.count("ok") == len(ok), r.summary()
            t0 = time.perf_counter()
            again = run_batch(takes, ds, opts, client=client, progress=False)
            skip = time.perf_counter() - t0
            assert again.count("skipped") == len(ok)
            client.close()
            client.cluster.close()
            res[n], cpu[n] = best, best_cpu
            print(f"{n} worker{'s' if n > 1 else ' '}: start {start:5.2f} s, run {best:6.2f} s "
                  f"= {len(takes) / best:5.2f} takes/s, {frames / best:7.0f} frames/s "
                  f"(workers' CPU {best_cpu:5.2f} s); second run (all skipped) {skip:5.2f} s")
        print(f"in-process, one after the other: {inproc:6.2f} s = "
              f"{len(takes) / inproc:5.2f} takes/s (CPU {inproc_cpu:5.2f} s)")
        over = (res[1] - inproc) / len(takes)
        over_cpu = (cpu[1] - inproc_cpu) / len(takes)
        print(f"per-take overhead of 1 Dask worker over in-process: {over * 1000:+.0f} ms wall "
              f"({res[1] / inproc:.2f}x), {over_cpu * 1000:+.0f} ms of the worker's CPU")
        speed = res[1] / res[2]
        verdict = "meets" if speed >= TARGET else "MISSES"
        print(f"2 workers vs 1: {speed:.2f}x ({verdict} the {TARGET}x target)")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
