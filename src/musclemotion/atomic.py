"""Write output files atomically: to a temporary file beside the target, renamed when
complete, so a failure never leaves a partial output and never touches an input."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import MusclemotionError


def check_not_input(output: str | os.PathLike[str], *inputs: str | os.PathLike[str]) -> None:
    """Raise :class:`MusclemotionError` if ``output`` is the same file as one of ``inputs``."""
    out = Path(output)
    for inp in inputs:
        p = Path(inp)
        same = out.resolve() == p.resolve()
        if not same and out.exists() and p.exists():
            with contextlib.suppress(OSError):
                same = os.path.samefile(out, p)
        if same:
            raise MusclemotionError(f"refusing to overwrite the input file {inp}", file=output)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path in ``target``'s folder; rename it to ``target`` on success.

    The temporary file keeps ``target``'s suffix (so libraries that choose a format from
    the name still work). On any exception the temporary file is removed and ``target``
    is left as it was.
    """
    target = Path(target)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise MusclemotionError(f"output folder {folder} does not exist", file=target)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=f".part{target.suffix}",
                               dir=folder)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp makes the file private (0600); give it the mode a plain open() would
        os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


@contextlib.contextmanager
def atomic_open(target: str | os.PathLike[str], mode: str = "w",
                **kwargs: object) -> Iterator[object]:
    """Open a temporary file for writing (``mode`` "w" or "wb"), renamed to ``target`` on
    success; see :func:`atomic_path`."""
    with atomic_path(target) as tmp, open(tmp, mode, **kwargs) as fh:  # noqa: SIM117
        yield fh
