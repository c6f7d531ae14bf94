"""A batch task that kills its own worker process in the middle of a take, the first time
only (a marker file remembers): for tests/test_batch.py.  Shipped to the workers by value
(cloudpickle), so the workers need not import this file."""

from __future__ import annotations

import os
from pathlib import Path


def crash_once_take(take, options, dataset, tmp_dir, *, marker: str):  # noqa: ANN001, ANN201
    """:func:`musclemotion.batch.process_take`, except that the first call of all (across
    processes: ``marker`` is created) dies with ``os._exit`` right after the take's first
    output file was renamed into the dataset -- half a take published."""
    from musclemotion.batch import take as take_module

    real = take_module._publish

    def publish_then_die(tmp: Path, final: Path) -> None:
        real(tmp, final)
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return
        os.write(fd, f"{take.take}\n".encode())
        os.close(fd)
        os._exit(1)

    take_module._publish = publish_then_die
    try:
        return take_module.process_take(take, options, dataset, tmp_dir)
    finally:
        take_module._publish = real
