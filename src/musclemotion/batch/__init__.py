"""A whole motion-capture database into one hive-partitioned Parquet dataset, on Dask.

:func:`collect_takes` finds the takes of folders, files and list files;
:func:`run_batch` runs :func:`process_take` (the single-take pipeline: muscle table and
joint positions) once per take on a Dask cluster into ``DATASET/muscles/subject=S/``,
``DATASET/joints/subject=S/``, ``DATASET/takes.parquet`` and ``DATASET/manifest.json``.
"""

from .inputs import TakeInput, collect_takes
from .run import BatchResult, run_batch, start_client
from .take import KINDS, BatchOptions, output_path, process_take

__all__ = ["KINDS", "BatchOptions", "BatchResult", "TakeInput", "collect_takes",
           "output_path", "process_take", "run_batch", "start_client"]
