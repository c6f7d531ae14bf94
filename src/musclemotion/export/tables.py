"""The muscle table: one row per frame x side x muscle x segment, as CSV or Parquet.

Columns, in order (:data:`~musclemotion.muscles.states.TABLE_COLUMNS`): ``frame`` (mocap
frame number), ``time_s`` (seconds from the take's first frame), ``side``
(``left``/``right``), ``muscle``, ``region`` (``arms``/``legs``/``trunk``), ``segment``
(0 for fusiform muscles), ``length_m`` (whole musculotendon path), ``belly_length_m``,
``tendon_length_m``, ``strain`` (length / rest length - 1, rest = the anatomical rest
pose), ``radius_a_m``, ``radius_b_m``, ``half_length_m``, ``volume_m3``, ``activation``
(0..1).  Rows are frame-major (every row of frame 0, then frame 1, ...), rows within a
frame in :attr:`MuscleStates.keys` order.  Numbers in CSV have 10 significant digits.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..atomic import atomic_open, atomic_path
from ..errors import MusclemotionError
from ..muscles.states import TABLE_COLUMNS, MuscleStates

#: output suffixes this module writes
SUFFIXES = (".csv", ".parquet")


def check_table_suffix(path: str | os.PathLike[str]) -> str:
    """The suffix of ``path`` if it is one of :data:`SUFFIXES`, else MusclemotionError."""
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise MusclemotionError(f"muscle table must end in {' or '.join(SUFFIXES)}, "
                                f"got {suffix or 'no suffix'}", file=path)
    return suffix


def write_muscle_table(states: MuscleStates, path: str | os.PathLike[str]) -> None:
    """Write ``states`` as a CSV (``.csv``) or Parquet (``.parquet``) table, atomically."""
    suffix = check_table_suffix(path)
    cols = states.to_columns()
    if suffix == ".csv":
        write_csv(cols, path)
    else:
        write_parquet(cols, path)


def write_csv(cols: dict[str, np.ndarray], path: str | os.PathLike[str]) -> None:
    """Columns (:data:`TABLE_COLUMNS`) to CSV with a header line."""
    n = len(cols["frame"])
    text = ("side", "muscle", "region")
    fmt = ",".join("%d" if c in ("frame", "segment") else "%s" if c in text
                   else "%.10g" for c in TABLE_COLUMNS)
    lists = []
    for name in TABLE_COLUMNS:
        v = cols[name]
        if name in ("frame", "segment"):
            lists.append(np.asarray(v, dtype=np.int64).tolist())
        elif name in text:
            lists.append(list(v))
        else:
            lists.append(np.asarray(v, dtype=float).tolist())
    with atomic_open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(TABLE_COLUMNS) + "\n")
        step = 50000
        for a in range(0, n, step):
            chunk = zip(*(c[a:a + step] for c in lists), strict=True)
            fh.write("\n".join([fmt % row for row in chunk]))
            fh.write("\n")


def write_parquet(cols: dict[str, np.ndarray], path: str | os.PathLike[str]) -> None:
    """Columns (:data:`TABLE_COLUMNS`) to Parquet (needs ``pyarrow``: ``pip install
    musclemotion[parquet]``); ints as int64, text as string, numbers as float64."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise MusclemotionError("writing Parquet needs pyarrow (pip install "
                                "'musclemotion[parquet]')", file=path) from None
    arrays = []
    for name in TABLE_COLUMNS:
        v = cols[name]
        if name in ("frame", "segment"):
            arrays.append(pa.array(np.asarray(v, dtype=np.int64)))
        elif name in ("side", "muscle", "region"):
            arrays.append(pa.array(np.asarray(v, dtype=str).tolist(), type=pa.string()))
        else:
            arrays.append(pa.array(np.asarray(v, dtype=float)))
    table = pa.Table.from_arrays(arrays, names=list(TABLE_COLUMNS))
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
