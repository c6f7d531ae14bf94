"""The download cache: files laid out like the site, and an index of their checksums.

``ROOT/subjects/07/07.asf``, ``ROOT/subjects/07/07_01.amc``, ... and ``ROOT/index.json``:
``{"files": {"subjects/07/07.asf": {"sha256": ..., "size": ..., "source": ...}}}``.
A file is recorded only after it was parsed with our reader, so every file the index
names is whole.  ROOT is, in order: the ``--to`` folder, ``$MUSCLEMOTION_CACHE``, or
``musclemotion/cmu`` in the user's cache folder (``$XDG_CACHE_HOME``, else ``~/.cache``
on Linux; ``~/Library/Caches`` on macOS; ``%LOCALAPPDATA%`` on Windows).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

from ..atomic import atomic_open
from ..errors import MusclemotionError

INDEX_NAME = "index.json"


def user_cache_root() -> Path:
    """The user's cache folder for this project's CMU files (see the module's docstring)."""
    env = os.environ.get("MUSCLEMOTION_CACHE")
    if env:
        return Path(env)
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "musclemotion" / "cmu"


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class Cache:
    """The cache folder ``root`` and its index (read on creation, written by
    :meth:`record`)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        self.index_path = self.root / INDEX_NAME
        self.files: dict[str, dict[str, object]] = {}
        #: take numbers of each subject, as the source listed them (subject dir -> list)
        self.subject_takes: dict[str, list[int]] = {}
        if self.index_path.exists():
            try:
                data = json.loads(self.index_path.read_text(encoding="utf-8"))
                self.files = dict(data["files"])
                self.subject_takes = {k: [int(t) for t in v]
                                      for k, v in data.get("subject_takes", {}).items()}
            except (ValueError, KeyError, TypeError) as exc:
                raise MusclemotionError(f"cache index is not readable ({exc}); delete it "
                                        f"to start the cache afresh",
                                        file=self.index_path) from None

    def path(self, rel: str) -> Path:
        """Where the site's file ``rel`` (``subjects/07/07.asf``) sits in the cache."""
        return self.root / rel

    def cached(self, rel: str) -> bool:
        """Whether ``rel`` is in the cache and unchanged since it was recorded.

        A file on disk that the index does not know is not trusted (``False``: fetched
        again); a recorded file whose size or sha256 differs raises
        :class:`MusclemotionError` (someone changed it; nothing is overwritten silently).
        """
        p = self.path(rel)
        entry = self.files.get(rel)
        if entry is None or not p.is_file():
            return False
        size = p.stat().st_size
        digest = sha256_file(p) if size == entry.get("size") else None
        if digest != entry.get("sha256"):
            raise MusclemotionError(
                f"checksum changed since it was cached (sha256 {entry.get('sha256')}, "
                f"{entry.get('size')} bytes, now {size} bytes); delete the file to fetch "
                f"it again", file=p)
        return True

    def record(self, rel: str, *, source: str) -> dict[str, object]:
        """Add the file now at :meth:`path` of ``rel`` to the index (and write the index)."""
        p = self.path(rel)
        entry: dict[str, object] = {"sha256": sha256_file(p), "size": p.stat().st_size,
                                    "source": source}
        self.files[rel] = entry
        self.save()
        return entry

    def record_takes(self, subject_dir: str, takes: list[int]) -> None:
        """Remember the take numbers of a subject (so a second fetch of the subject asks
        the source nothing)."""
        self.subject_takes[subject_dir] = sorted(takes)
        self.save()

    def save(self) -> None:
        """Write the index (atomically)."""
        self.root.mkdir(parents=True, exist_ok=True)
        data = {"version": 1, "files": dict(sorted(self.files.items())),
                "subject_takes": dict(sorted(self.subject_takes.items()))}
        with atomic_open(self.index_path, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=1)
            fh.write("\n")
