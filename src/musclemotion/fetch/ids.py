"""CMU take and subject ids, and where their files sit in the site's layout.

A subject id is a whole number (``7``, ``07``, ``135``); a take id is ``SS_TT`` (``02_01``,
``135_06``).  The site writes the subject with at least two digits and the take number with
two: ``subjects/07/07.asf``, ``subjects/07/07_01.amc``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..errors import MusclemotionError

_TAKE = re.compile(r"^(\d{1,4})_(\d{1,3})$")
_SUBJECT = re.compile(r"^\d{1,4}$")


def subject_dir(subject: int) -> str:
    """``7`` -> ``"07"``: the subject as the site writes it (at least two digits)."""
    return f"{subject:02d}"


def asf_path(subject: int) -> str:
    """The skeleton's path relative to the site's root: ``subjects/07/07.asf``."""
    s = subject_dir(subject)
    return f"subjects/{s}/{s}.asf"


def amc_path(subject: int, take: int) -> str:
    """A take's path relative to the site's root: ``subjects/07/07_01.amc``."""
    s = subject_dir(subject)
    return f"subjects/{s}/{s}_{take:02d}.amc"


def take_name(subject: int, take: int) -> str:
    """``(2, 1)`` -> ``"02_01"``."""
    return f"{subject_dir(subject)}_{take:02d}"


@dataclass(frozen=True)
class FetchId:
    """One id on the command line: a subject (``take is None``: the skeleton and every
    take) or one take of a subject (its AMC and the subject's skeleton)."""

    subject: int
    take: int | None = None

    def __str__(self) -> str:
        return subject_dir(self.subject) if self.take is None else take_name(self.subject,
                                                                             self.take)


def parse_id(text: str) -> FetchId:
    """``"02_01"`` -> take 1 of subject 2; ``"07"`` or ``"7"`` -> subject 7.

    Raises :class:`MusclemotionError` for anything else (numbers must be >= 1).
    """
    t = text.strip()
    m = _TAKE.match(t)
    if m:
        subject, take = int(m.group(1)), int(m.group(2))
        if subject >= 1 and take >= 1:
            return FetchId(subject, take)
    elif _SUBJECT.match(t) and int(t) >= 1:
        return FetchId(int(t))
    raise MusclemotionError(f"not a CMU id: {text!r} (a subject like 07, or a take like "
                            f"02_01)")


#: ``SS_TT.amc`` (any case), the name of a take's file in a subject's folder
TAKE_FILE = re.compile(r"^(\d{1,4})_(\d{1,3})\.amc$", re.IGNORECASE)


def takes_in_names(names: list[str], subject: int) -> list[int]:
    """The take numbers of ``subject`` among file names (``07_01.amc``, ...), sorted."""
    found = set()
    for n in names:
        m = TAKE_FILE.match(n.rsplit("/", 1)[-1])
        if m and int(m.group(1)) == subject:
            found.add(int(m.group(2)))
    return sorted(found)
