"""What the benchmarks share: where the shared data set is, and CPU-time best-of-N.

The benchmarks run as scripts (``python benchmarks/bench_x.py``), so this folder is on
``sys.path`` and they import it as ``common``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: the folder of the longest shared trial, 55_27.amc (5003 frames) with 55.asf
SUBDIR = "data/asfamc/cmu-via-cyrochak-CSCI-4611"


def shared_dir() -> Path:
    """$MUSCLEMOTION_SHARED or ../shared beside the repository (as tests/conftest.py)."""
    env = os.environ.get("MUSCLEMOTION_SHARED")
    return Path(env) if env else REPO.parent / "shared"


def cpu_times(fn: Callable[[], object], repeat: int) -> tuple[list[float], object]:
    """CPU times of this process over ``repeat`` calls (seconds, sorted; CPU rather than
    wall time, so that other jobs on a shared machine disturb it less), and the result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        times.append(time.process_time() - t0)
    return sorted(times), out


def best_time(fn: Callable[[], object], repeat: int) -> tuple[float, object]:
    """Smallest CPU time of this process over ``repeat`` calls (seconds), and the result."""
    times, out = cpu_times(fn, repeat)
    return times[0], out
