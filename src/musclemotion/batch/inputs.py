"""Which takes a batch runs: folders, files and list files -> (skeleton, motion) pairs.

* A folder is searched recursively for ``.amc`` files.
* An ``.amc`` file pairs with a skeleton in its folder: its subject's ``SS.asf`` when the
  name is CMU's ``SS_TT.amc`` (or starts so, like ``07_01-walk.amc``: then also an ASF
  named ``SS-...``), else the ASF whose name begins the motion's followed by ``_``, ``-``
  or ``.`` (HDM05: ``HDM_bd.asf`` for ``HDM_bd_throwBasketball_001_120.amc``), else the
  only ``.asf`` beside it.  A take with no such skeleton is
  kept as a failed take (its error says why), not dropped.
* Any other file is a list file: one take a line, either ``MOTION.amc`` (paired as above)
  or ``SKELETON.asf MOTION.amc``; relative paths are from the list's folder; blank lines
  and lines starting with ``#`` are skipped.

Each take gets a subject (the partition of the dataset: the CMU subject number without
zero-padding, ``7``, or else the skeleton's file name) and a take name (the motion's file
name without ``.amc``).
"""

from __future__ import annotations

import os
import re
import shlex
from dataclasses import dataclass
from pathlib import Path

from ..errors import MusclemotionError

_CMU = re.compile(r"^(\d+)_(\d+)")
_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


@dataclass(frozen=True)
class TakeInput:
    """One take of a batch: paths (absolute), the dataset's subject value (``int`` for a
    CMU subject, else text) and the take's name; ``error`` when it has no skeleton."""

    subject: int | str
    take: str
    amc: str
    asf: str | None
    error: str | None = None


def _subject_of(amc: Path, asf: Path | None) -> int | str:
    m = _CMU.match(amc.stem)
    if m:
        return int(m.group(1))
    name = asf.stem if asf is not None else amc.parent.name
    return _SAFE.sub("_", name) or "unknown"


def skeleton_for(amc: Path) -> tuple[Path | None, str | None]:
    """The skeleton an AMC pairs with (see the module docstring), or ``(None, reason)``."""
    folder = amc.parent
    asfs = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".asf" and p.is_file())
    m = _CMU.match(amc.stem)
    if m:
        ss = m.group(1)
        for p in asfs:
            if p.stem == ss or p.stem.lower() == f"{int(ss):02d}":
                return p, None
        named = [p for p in asfs if re.match(rf"^0*{int(ss)}(?!\d)", p.stem)]
        if len(named) == 1:
            return named[0], None
    # HDM05 and the like: the ASF whose name starts the motion's (HDM_bd.asf for
    # HDM_bd_throwBasketball_001_120.amc), the longest if several
    prefixed = [p for p in asfs if amc.stem.startswith(p.stem)
                and amc.stem[len(p.stem):len(p.stem) + 1] in ("_", "-", ".")]
    if prefixed:
        return max(prefixed, key=lambda p: len(p.stem)), None
    if len(asfs) == 1:
        return asfs[0], None
    if not asfs:
        return None, "no skeleton (.asf) beside this motion"
    want = f" and none named {m.group(1)}.asf" if m else ""
    return None, (f"no skeleton to pair with: {len(asfs)} .asf files beside this motion"
                  f"{want} (name the pair in a list file)")


def _take(amc: Path, asf: Path | None = None) -> TakeInput:
    amc = amc.absolute()
    error = None
    if asf is None:
        asf, error = skeleton_for(amc)
    else:
        asf = asf.absolute()
    return TakeInput(_subject_of(amc, asf), amc.stem, str(amc),
                     None if asf is None else str(asf), error)


def _read_list(path: Path) -> list[TakeInput]:
    out = []
    text = path.read_text(encoding="utf-8", errors="replace")
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        try:
            parts = shlex.split(line)
        except ValueError as exc:
            raise MusclemotionError(f"cannot split the line ({exc})", file=path,
                                    line=lineno) from None
        paths = [Path(p) if Path(p).is_absolute() else path.parent / p for p in parts]
        if len(paths) == 1 and paths[0].suffix.lower() == ".amc":
            amc, asf = paths[0], None
        elif (len(paths) == 2 and paths[0].suffix.lower() == ".asf"
              and paths[1].suffix.lower() == ".amc"):
            asf, amc = paths
        else:
            raise MusclemotionError("expected MOTION.amc or SKELETON.asf MOTION.amc",
                                    file=path, line=lineno)
        for p in (amc, asf):
            if p is not None and not p.is_file():
                raise MusclemotionError(f"no such file: {p}", file=path, line=lineno)
        out.append(_take(amc, asf))
    return out


def collect_takes(inputs: list[str | os.PathLike[str]]) -> list[TakeInput]:
    """The takes of ``inputs`` (folders, ``.amc`` files, list files), each once, in the
    order found (folders sorted).  Raises :class:`MusclemotionError` for a path that is
    not there or a bad list line."""
    takes: list[TakeInput] = []
    seen: set[str] = set()

    def add(t: TakeInput) -> None:
        if t.amc not in seen:
            seen.add(t.amc)
            takes.append(t)

    for item in inputs:
        p = Path(item)
        if p.is_dir():
            for amc in sorted(q for q in p.rglob("*") if q.suffix.lower() == ".amc"
                              and q.is_file()):
                add(_take(amc))
        elif p.is_file() and p.suffix.lower() == ".amc":
            add(_take(p))
        elif p.is_file():
            for t in _read_list(p):
                add(t)
        else:
            raise MusclemotionError("no such file or folder", file=p)
    return takes
