"""Fetch CMU takes by id into a local cache laid out like the site.

:func:`fetch` takes ids (``02_01`` a take with its subject's skeleton, ``07`` a subject's
skeleton and every take) and a source (:class:`~.sources.HttpSource` for the site or a
mirror, :class:`~.sources.ZipSource` for ``allasfamc.zip``), and fills a
:class:`~.cache.Cache`.  A file already cached (and unchanged: its size and sha256 match
the index) is not fetched again.  A download goes to a temporary name beside its place,
is parsed with our ASF/AMC reader, and only then renamed into place and recorded, so a
half or broken download never enters the cache.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import MusclemotionError
from .cache import Cache, sha256_file, user_cache_root
from .ids import FetchId, amc_path, asf_path, parse_id, subject_dir, take_name
from .sources import CMU_BASE_URL, USER_AGENT, HttpSource, NotFound, ZipSource

#: the acknowledgement the CMU site asks every user of its data to give
CMU_ACKNOWLEDGEMENT = ("The data used in this project was obtained from mocap.cs.cmu.edu. "
                       "The database was created with funding from NSF EIA-0196217.")

__all__ = ["CMU_ACKNOWLEDGEMENT", "CMU_BASE_URL", "USER_AGENT", "Cache", "FetchId",
           "FetchReport", "FetchedFile", "HttpSource", "ZipSource", "fetch", "parse_id",
           "sha256_file", "user_cache_root"]


@dataclass(frozen=True)
class FetchedFile:
    """One file of a fetch: its path in the site's layout, in the cache, and whether it
    was ``"fetched"`` now or already ``"cached"``."""

    rel: str
    path: Path
    status: str
    size: int


@dataclass
class FetchReport:
    """What :func:`fetch` did: every file (in order, each once) and the takes it covers."""

    root: Path
    files: list[FetchedFile] = field(default_factory=list)
    takes: list[str] = field(default_factory=list)

    def count(self, status: str) -> int:
        """How many files have ``status`` (``"fetched"`` or ``"cached"``)."""
        return sum(f.status == status for f in self.files)


class _Fetcher:
    def __init__(self, cache: Cache, source: HttpSource | ZipSource,
                 progress: Callable[[int], None] | None,
                 on_file: Callable[[FetchedFile], None] | None) -> None:
        self.cache, self.source = cache, source
        self.progress, self.on_file = progress, on_file
        self.report = FetchReport(cache.root)
        self._seen: set[str] = set()
        self._skeletons: dict[int, object] = {}

    def _file(self, rel: str, check: Callable[[Path], object]) -> object:
        """Make ``rel`` present in the cache; returns ``check``'s result on the file."""
        from ..atomic import atomic_path

        target = self.cache.path(rel)
        if self.cache.cached(rel):
            status = "cached"
            result = check(target) if rel.endswith(".asf") else None
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            where = self.source.describe(rel)
            with atomic_path(target) as tmp:
                self.source.download(rel, tmp, self.progress)
                try:
                    result = check(tmp)
                except MusclemotionError as exc:
                    at = f" at line {exc.line}" if exc.line else ""
                    raise MusclemotionError(f"the download is not a valid file, not kept "
                                            f"({exc.message}{at})", file=where) from None
            self.cache.record(rel, source=where)
            status = "fetched"
        if rel not in self._seen:
            self._seen.add(rel)
            f = FetchedFile(rel, target, status, target.stat().st_size)
            self.report.files.append(f)
            if self.on_file is not None:
                self.on_file(f)
        return result

    def skeleton(self, subject: int):  # noqa: ANN201 (a Skeleton)
        from ..acclaim import read_asf

        if subject not in self._skeletons:
            rel = asf_path(subject)
            try:
                self._skeletons[subject] = self._file(rel, read_asf)
            except NotFound:
                raise MusclemotionError(f"unknown subject {subject_dir(subject)} (not found)",
                                        file=self.source.describe(rel)) from None
        return self._skeletons[subject]

    def take(self, subject: int, take: int) -> None:
        from ..acclaim import read_amc

        skeleton = self.skeleton(subject)
        rel = amc_path(subject, take)
        self._file(rel, lambda p: read_amc(p, skeleton))
        name = take_name(subject, take)
        if name not in self.report.takes:
            self.report.takes.append(name)

    def subject(self, subject: int) -> None:
        self.skeleton(subject)
        sdir = subject_dir(subject)
        takes = self.cache.subject_takes.get(sdir) or self.source.list_takes(subject)
        if takes is None:                  # no listing: take 01, 02, ... up to a 404
            takes, t = [], 1
            while True:
                try:
                    self.take(subject, t)
                except NotFound:
                    break
                takes.append(t)
                t += 1
            if not takes:
                raise MusclemotionError(f"subject {sdir} has no takes (no {sdir}_01.amc)",
                                        file=self.source.describe(amc_path(subject, 1)))
        for t in takes:
            try:
                self.take(subject, t)
            except NotFound:
                raise MusclemotionError(f"take {take_name(subject, t)} listed for subject "
                                        f"{sdir} is not there (not found)",
                                        file=self.source.describe(amc_path(subject, t))
                                        ) from None
        self.cache.record_takes(sdir, takes)


def fetch(ids: Iterable[str | FetchId], *, root: str | os.PathLike[str] | None = None,
          source: HttpSource | ZipSource | None = None,
          progress: Callable[[int], None] | None = None,
          on_file: Callable[[FetchedFile], None] | None = None) -> FetchReport:
    """Fetch ``ids`` (strings as :func:`~.ids.parse_id` reads them, or :class:`FetchId`)
    into the cache at ``root`` (default :func:`~.cache.user_cache_root`) from ``source``
    (default the CMU site).  ``progress(n_bytes)`` is called as bytes arrive;
    ``on_file`` once per file.  Raises :class:`MusclemotionError`: an unknown take or
    subject, no network, a cached file whose checksum changed, a download that does not
    parse."""
    wanted = [i if isinstance(i, FetchId) else parse_id(i) for i in ids]
    cache = Cache(user_cache_root() if root is None else root)
    own = source is None
    src = HttpSource() if source is None else source
    job = _Fetcher(cache, src, progress, on_file)
    try:
        for fid in wanted:
            if fid.take is None:
                job.subject(fid.subject)
                continue
            try:
                job.take(fid.subject, fid.take)
            except NotFound:
                raise MusclemotionError(f"unknown take {fid} (not found)",
                                        file=src.describe(amc_path(fid.subject, fid.take))
                                        ) from None
    finally:
        if own:
            src.close()
    return job.report
