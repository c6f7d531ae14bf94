"""Where fetched files come from: the CMU site (or a mirror) over HTTP, or a local
``allasfamc.zip``.

Both give a file by its path in the site's layout (``subjects/07/07_01.amc``) and the takes
of a subject.  Over HTTP a subject's takes come from its folder's index page
(``BASE/subjects/07/``, the links to ``07_TT.amc`` on it, as an Apache, nginx or
``python -m http.server`` listing shows them); when there is no such page the caller tries
``07_01``, ``07_02``, ... until the first 404.  In the zip they are the members under
``subjects/07/``.

Politeness over HTTP: one connection kept open for every request, a pause between
requests (``pause_s``), a User-Agent naming the project, and a few retries with
exponential back-off on transient errors (connection refused/reset/dropped, a body shorter
than its Content-Length, timeouts, HTTP 429 and 5xx).
"""

from __future__ import annotations

import http.client
import os
import re
import socket
import time
import urllib.parse
import zipfile
from collections.abc import Callable
from pathlib import Path

from .. import __version__
from ..errors import MusclemotionError
from .ids import subject_dir, takes_in_names

#: the CMU database's home; files under ``subjects/``
CMU_BASE_URL = "http://mocap.cs.cmu.edu/"
USER_AGENT = (f"musclemotion/{__version__} (mocap research toolkit; fetches single takes "
              f"on a user's request)")
_TRANSIENT_STATUS = (408, 429, 500, 502, 503, 504)

Progress = Callable[[int], None]


class NotFound(Exception):
    """The source has no such file (HTTP 404, no zip member)."""


class _Transient(Exception):
    """A failure worth retrying."""


class HttpSource:
    """Files from ``base_url`` over one kept-open HTTP connection.

    ``retries`` extra attempts after a transient failure, waiting ``backoff_s`` x 2**k
    before the k-th; ``pause_s`` between requests; ``timeout_s`` per socket operation.
    """

    def __init__(self, base_url: str = CMU_BASE_URL, *, pause_s: float = 0.5,
                 retries: int = 4, backoff_s: float = 1.0, timeout_s: float = 30.0) -> None:
        url = urllib.parse.urlsplit(base_url if base_url.endswith("/") else base_url + "/")
        if url.scheme not in ("http", "https") or not url.hostname:
            raise MusclemotionError(f"--base-url must be an http:// or https:// address, "
                                    f"got {base_url!r}")
        self.base_url = urllib.parse.urlunsplit(url)
        self._url = url
        self.pause_s, self.retries = pause_s, retries
        self.backoff_s, self.timeout_s = backoff_s, timeout_s
        self._conn: http.client.HTTPConnection | None = None
        self._last = 0.0
        self.requests = 0

    def describe(self, rel: str) -> str:
        """The address of ``rel``."""
        return self.base_url + rel

    def close(self) -> None:
        """Close the connection (a later request opens a new one)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def _connection(self) -> http.client.HTTPConnection:
        if self._conn is None:
            cls = (http.client.HTTPSConnection if self._url.scheme == "https"
                   else http.client.HTTPConnection)
            self._conn = cls(self._url.hostname, self._url.port, timeout=self.timeout_s)
        return self._conn

    def _get_once(self, rel: str, sink: Callable[[bytes], None]) -> None:
        wait = self._last + self.pause_s - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        self.requests += 1
        try:
            conn = self._connection()
            conn.request("GET", self._url.path + rel,
                         headers={"User-Agent": USER_AGENT, "Connection": "keep-alive"})
            resp = conn.getresponse()
            if resp.status == 404:
                resp.read()
                raise NotFound(rel)
            if resp.status in _TRANSIENT_STATUS:
                resp.read()
                raise _Transient(f"HTTP {resp.status} {resp.reason}")
            if resp.status != 200:
                resp.read()
                raise MusclemotionError(f"HTTP {resp.status} {resp.reason}",
                                        file=self.describe(rel))
            expected = resp.getheader("Content-Length")
            got = 0
            while True:
                block = resp.read(1 << 16)
                if not block:
                    break
                got += len(block)
                sink(block)
            if expected is not None and got != int(expected):
                raise _Transient(f"connection dropped after {got} of {expected} bytes")
            if resp.will_close:
                self.close()
        except (NotFound, MusclemotionError):
            raise
        except _Transient:
            self.close()
            raise
        except (OSError, http.client.HTTPException) as exc:
            self.close()
            raise _Transient(_reason(exc)) from None
        finally:
            self._last = time.monotonic()

    def _get(self, rel: str, start: Callable[[], Callable[[bytes], None]]) -> None:
        """GET ``rel`` with retries; ``start()`` is called before each attempt and gives
        the function that takes the body's blocks."""
        for attempt in range(self.retries + 1):
            try:
                self._get_once(rel, start())
                return
            except _Transient as exc:
                if attempt == self.retries:
                    host = self._url.hostname
                    raise MusclemotionError(
                        f"no network: cannot fetch from {host} after {attempt + 1} "
                        f"attempts ({exc})", file=self.describe(rel)) from None
                time.sleep(self.backoff_s * 2 ** attempt)

    def download(self, rel: str, dest: Path, progress: Progress | None = None) -> None:
        """Write the file ``rel`` to ``dest``; :class:`NotFound` on 404,
        :class:`MusclemotionError` when retries are exhausted."""
        fh = None

        def start() -> Callable[[bytes], None]:
            nonlocal fh
            if fh is not None:
                fh.close()
            fh = open(dest, "wb")  # noqa: SIM115 (closed below, reopened per attempt)

            def sink(block: bytes) -> None:
                fh.write(block)
                if progress is not None:
                    progress(len(block))
            return sink
        try:
            self._get(rel, start)
        finally:
            if fh is not None:
                fh.close()

    def list_takes(self, subject: int) -> list[int] | None:
        """Take numbers linked from the subject's index page, or ``None`` when there is no
        such page (or it links no take): the caller then tries takes in turn."""
        parts: list[bytes] = []

        def start() -> Callable[[bytes], None]:
            parts.clear()                       # a retry starts the page afresh
            return parts.append
        try:
            self._get(f"subjects/{subject_dir(subject)}/", start)
        except NotFound:
            return None
        text = b"".join(parts).decode("utf-8", "replace")
        links = [urllib.parse.unquote(h) for h in re.findall(r'href="([^"]+)"', text, re.I)]
        takes = takes_in_names(links, subject)
        return takes or None


class ZipSource:
    """Files from the all-in-one archive (``allasfamc.zip``: ``all_asfamc/subjects/SS/``;
    any folder before ``subjects/`` is accepted)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self._zip = zipfile.ZipFile(self.path)
        except (OSError, zipfile.BadZipFile) as exc:
            raise MusclemotionError(f"not a readable zip archive ({_reason(exc)})",
                                    file=self.path) from None
        self._members: dict[str, str] = {}
        for name in self._zip.namelist():
            i = name.find("subjects/")
            if i >= 0 and not name.endswith("/"):
                self._members.setdefault(name[i:], name)
        self.requests = 0

    def describe(self, rel: str) -> str:
        """``ZIP!member`` of ``rel``."""
        return f"{self.path}!{self._members.get(rel, rel)}"

    def close(self) -> None:
        """Close the archive."""
        self._zip.close()

    def download(self, rel: str, dest: Path, progress: Progress | None = None) -> None:
        """Copy the member of ``rel`` to ``dest`` (its CRC checked); :class:`NotFound`
        when the archive has none."""
        member = self._members.get(rel)
        if member is None:
            raise NotFound(rel)
        self.requests += 1
        try:
            with self._zip.open(member) as src, open(dest, "wb") as out:
                while True:
                    block = src.read(1 << 20)
                    if not block:
                        break
                    out.write(block)
                    if progress is not None:
                        progress(len(block))
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            raise MusclemotionError(f"damaged member {member} ({_reason(exc)})",
                                    file=self.path) from None

    def list_takes(self, subject: int) -> list[int] | None:
        """The subject's takes in the archive (``None`` if it has none)."""
        prefix = f"subjects/{subject_dir(subject)}/"
        return takes_in_names([m for m in self._members if m.startswith(prefix)],
                              subject) or None


def _reason(exc: BaseException) -> str:
    if isinstance(exc, socket.gaierror):
        return f"host name not resolved: {exc.strerror or exc}"
    text = str(exc) or type(exc).__name__
    return text.splitlines()[0] if text else type(exc).__name__


__all__ = ["CMU_BASE_URL", "USER_AGENT", "HttpSource", "NotFound", "ZipSource"]
